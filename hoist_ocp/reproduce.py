"""Reproduce the paper's Figs. 2-7 and a summary table of resonance times and peaks."""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .analysis import resonance_time
from .params import load_model
from .profiles import trapezoid_profile
from .outputs import atomic_write, check_directory, replace_directory_files
from .rigid import simulate_rigid_rail
from .simulate import simulate

SWIVELS = (1e-5, 0.0, 0.5, 1.0)
PAPER_SAYS = {
    1e-5: ("10 s", "theta(l) much larger than for lam = 0.5; theta1 almost zero"),
    0.0: ("10 s", "(the paper cannot run lam = 0: its G0 is singular)"),
    0.5: ("23 s", "u1 no different from lam = 1"),
    1.0: ("23 s", "u1 no different from lam = 0.5"),
}


def _peaks(res, eta):
    y1, y2 = res.field("y1", eta), res.field("y2", eta)
    return {
        "resonance": resonance_time(res.t, res.u1, res.params.e_omega / (2 * np.pi)),
        "u1": float(np.abs(res.u1).max()), "theta1": float(np.abs(res.theta1).max()),
        "theta_end": float(np.abs(res.theta_end).max()),
        "y1": float(np.abs(y1).max()), "y2": float(np.abs(y2).max()),
    }


#: The files :func:`reproduce` writes.
REPRODUCE_FILES = ("fig2.png", "fig3.png", "fig4.png", "fig5.png", "fig6.png", "fig7.png", "summary.md")


def reproduce(out: Path, quiet: bool = False, force: bool = False):
    """Write :data:`REPRODUCE_FILES` into ``out``, created if missing (its parent must exist).

    A non-empty ``out`` is used only with ``force``, and only if it holds nothing but these files
    (:func:`hoist_ocp.outputs.check_directory`). The files are written to a temporary directory
    inside ``out`` and moved into place at the end, so a failed run leaves no figure behind."""
    final = check_directory(out, REPRODUCE_FILES, force=force)
    created = not final.exists()
    final.mkdir(exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=".hoist-reproduce-", dir=final))
    try:
        _reproduce_into(stage, quiet)
        replace_directory_files(final, stage)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        if created:
            shutil.rmtree(final, ignore_errors=True)
        raise


def _reproduce_into(out: Path, quiet: bool):
    from .plots import plot_lines, plot_profiles_of_guides

    started = time.perf_counter()

    def say(msg):
        if not quiet:
            print(f"[{time.perf_counter() - started:6.1f} s] {msg}", file=sys.stderr, flush=True)

    eta = np.linspace(0, 1, 201)
    runs, conv = {}, {}
    for lam in SWIVELS:
        p = load_model("paper", lam=lam, basis="paper")
        say(f"paper model (as printed), lam = {lam:g}")
        runs[lam] = simulate(p, trapezoid_profile(p), method="fixed")
    for lam in (0.0, 0.5, 1.0):
        p = load_model("paper", lam=lam, basis="enriched", guide_basis="auto")
        say(f"converged model (enriched basis), lam = {lam:g}")
        conv[lam] = simulate(p, trapezoid_profile(p), method="fixed")

    def guide_fig(name, res, lam):
        shapes = []
        for tq in (22.0, 32.0):
            k = int(np.argmin(np.abs(res.t - tq)))
            shapes += [(res.field("y1", eta)[k], f"y1, t = {tq:g} s"), (res.field("y2", eta)[k], f"y2, t = {tq:g} s")]
        plot_profiles_of_guides(out / name, eta, shapes, f"Guiding cables, λ = {lam:g}")

    r = runs[0.5]
    plot_lines(out / "fig2.png", r.t, [(r.theta_end, "θ(l,t)"), (r.theta1, "θ1")], "time t (s)", "torsion (rad)",
               "Fig. 2: torsional displacements, λ = 0.5")
    guide_fig("fig3.png", r, 0.5)
    r = runs[1e-5]
    plot_lines(out / "fig4.png", r.t, [(r.theta_end, "θ(l,t)"), (r.theta1, "θ1")], "time t (s)", "torsion (rad)",
               "Fig. 4: torsional displacements, λ = 1e-5")
    guide_fig("fig5.png", r, 1e-5)
    plot_lines(out / "fig6.png", runs[0.5].t, [(runs[lam].u1, f"λ = {lam:g}") for lam in (1e-5, 0.5, 1.0)],
               "time t (s)", "bucket displacement u1 (m)", "Fig. 6: longitudinal displacement u1")

    # Fig. 7: the cable-guided model with stiff guides (Tb = 1e8 N, n = 30) against a rigid-rail model
    p7 = load_model("rigid_rail")
    say("rigid-rail limit of the cable-guided model (n = 30)")
    r7 = simulate(p7, trapezoid_profile(p7), method="fixed")
    say("separate rigid-rail model")
    t7, q7, m7 = simulate_rigid_rail(p7, trapezoid_profile(p7))
    mid_cable = r7.field("theta", [0.5])[:, 0]
    mid_rigid = q7[:, m7.n:2 * m7.n] @ m7.theta_basis.values([0.5])[0]
    plot_lines(out / "fig7.png", t7, [(mid_cable, "cable-guided model, Tb = 1e8 N, n = 30"),
                                      (mid_rigid, "rigid-rail model (θ1 ≡ 0)")],
               "time t (s)", "θ(l/2, t) (rad)", "Fig. 7: torsion at the middle of the hoisting cable")
    agreement = float(np.abs(mid_cable - mid_rigid).max() / np.abs(mid_rigid).max())
    peak_ratio = float(np.abs(mid_cable).max() / np.abs(mid_rigid).max())

    lines = ["# Reproduction of the paper's Section 3", "",
             "Paper case: trapezoid profile (2 m/s², 6 m/s, 4 → 244 m), head-sheave excitation 0.003 sin(4πt) m, "
             "a = b = 1 m (assumed), fixed-step Radau IIA at 0.01 s, 50 s.", "",
             "## The paper's model as printed (paper basis, n = 10)", "",
             "| λ | 2 Hz resonance of u1 (s) | paper | max\\|u1\\| (m) | max\\|θ1\\| (rad) | max\\|θ(l,t)\\| (rad) | "
             "max\\|y1\\| (m) | max\\|y2\\| (m) | the paper says |",
             "|---|---|---|---|---|---|---|---|---|"]
    pk = {lam: _peaks(runs[lam], eta) for lam in SWIVELS}
    for lam in SWIVELS:
        k = pk[lam]
        lines.append(f"| {lam:g} | {k['resonance']:.2f} | {PAPER_SAYS[lam][0]} | {k['u1']:.4f} | {k['theta1']:.4g} | "
                     f"{k['theta_end']:.4g} | {k['y1']:.4g} | {k['y2']:.4g} | {PAPER_SAYS[lam][1]} |")
    du = np.abs(runs[0.5].u1 - runs[1.0].u1)
    through = runs[0.5].t <= 25.0
    lines += ["",
              f"* free spinning vs proportional: max|θ(l,t)| is {pk[0.0]['theta_end'] / pk[0.5]['theta_end']:.0f}× larger "
              "(paper: \"much larger\").",
              f"* λ = 0.5 vs λ = 1: u1 differs by at most {100 * du[through].max() / pk[0.5]['u1']:.1f} % of its peak "
              f"through the resonance (t ≤ 25 s), {100 * du.max() / pk[0.5]['u1']:.0f} % over 50 s as the phases drift "
              "(paper: \"no difference\").",
              f"* λ = 1e-5 vs λ = 0 (exact here): max|u1| differs by "
              f"{abs(pk[1e-5]['u1'] - pk[0.0]['u1']) / pk[0.0]['u1']:.1e} relative.", "",
              "## Converged answers (the default model: enriched basis, n = 10)", "",
              "The paper's trial functions have zero slope at the bucket, and the guiding cables' sines give the "
              "sleeve's point-load compliance only as an O(1/n) series, so its n = 10 numbers are not converged. "
              "The default model adds the static shape ξ to u and θ and, to each guiding cable, its exact static "
              "deflection under the sleeve load (a tent with its kink at l/L); its peaks move by < 1 % when every "
              "mode count is doubled (`python scripts/convergence.py`).", "",
              "| λ | 2 Hz resonance of u1 (s) | max\\|u1\\| (m) | max\\|θ1\\| (rad) | max\\|θ(l,t)\\| (rad) | "
              "vs the paper's model: u1 | θ1 | θ(l,t) |", "|---|---|---|---|---|---|---|---|"]

    def change(new, old):
        return f"{100 * (new / old - 1):+.0f} %" if old else "—"

    for lam in (0.0, 0.5, 1.0):
        k = _peaks(conv[lam], eta)
        lines.append(f"| {lam:g} | {k['resonance']:.2f} | {k['u1']:.4f} | {k['theta1']:.4g} | {k['theta_end']:.4g} | "
                     f"{change(k['u1'], pk[lam]['u1'])} | {change(k['theta1'], pk[lam]['theta1'])} | "
                     f"{change(k['theta_end'], pk[lam]['theta_end'])} |")
    lines += ["",
              "## Fig. 7: rigid-rail limit", "",
              f"θ(l/2, t), cable-guided model with Tb = 1e8 N and n = 30 (paper basis) against a separate rigid-rail "
              f"model (θ1 ≡ 0; quarter sines for u, full sines for θ, n = 30): largest difference "
              f"{100 * agreement:.0f} % of the rigid-rail peak; peak ratio {peak_ratio:.3f}. "
              "(Both use the paper's quarter sines for u, which converge slowly.)", "",
              f"Run time: {time.perf_counter() - started:.0f} s."]
    atomic_write(out / "summary.md", lambda fh: fh.write("\n".join(lines) + "\n"), mode="w")
    say("wrote fig2.png ... fig7.png and summary.md")
