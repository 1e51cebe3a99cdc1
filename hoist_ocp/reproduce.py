"""Reproduce the paper's Figs. 2-7 and a summary table of resonance times and peaks."""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np

from .analysis import resonance_time
from .outputs import atomic_write, check_directory, staged_directory
from .params import load_model
from .plots import plot_lines, plot_panels, plot_profiles_of_guides
from .profiles import trapezoid_profile
from .simulation import simulate
from .simulation.rigid_rail import simulate_rigid_rail

#: Where the reproduction reports its progress (INFO records).
LOGGER = logging.getLogger("hoist_ocp.reproduce")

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
REPRODUCE_FILES = ("fig2.png", "fig3.png", "fig4.png", "fig5.png", "fig6.png", "fig7.png", "fig7.csv", "summary.md",
                   "summary.json")
#: Fig. 7's curves, theta(l/2, t): column name -> (model, label). The converged pair (the default model
#: with stiff guides against the rigid-rail model, both with xi in their bases, n = FIG7_CONVERGED_MODES)
#: and the printed pair (the paper's bases, n = 30).
FIG7_CURVES = {
    "cable_guided_default": "cable-guided model, Tb = 1e8 N, default basis, n = 12 (converged)",
    "rigid_rail_enriched": "rigid-rail model, quarter sines + ξ, n = 12 (converged)",
    "cable_guided_paper": "cable-guided model, Tb = 1e8 N, paper basis, n = 30 (as printed)",
    "rigid_rail_paper": "rigid-rail model, quarter sines, n = 30 (as printed)",
}
FIG7_CONVERGED_MODES = 12
FIG7_CURVES_CONVERGED = ("cable_guided_default", "rigid_rail_enriched")


def reproduce(out: Path, quiet: bool = False, force: bool = False):
    """Write :data:`REPRODUCE_FILES` into ``out``, created if missing (its parent must exist).

    A non-empty ``out`` is used only with ``force``, and only if it holds nothing but these files
    (:func:`hoist_ocp.outputs.check_directory`). The files are written to a temporary directory
    inside ``out`` and moved into place at the end, so a failed run leaves no figure behind."""
    with staged_directory(check_directory(out, REPRODUCE_FILES, force=force), ".hoist-reproduce-") as stage:
        _reproduce_into(stage, quiet)


def _reproduce_into(out: Path, quiet: bool):
    started = time.perf_counter()

    def say(msg):  # progress as log records (the command line shows them on stderr)
        if not quiet:
            LOGGER.info(f"[{time.perf_counter() - started:6.1f} s] {msg}")

    runs, conv, fig7 = _runs(say)
    _figures(out, runs, fig7)
    numbers = reproduction_numbers(runs, conv, fig7)
    lines = _summary_lines(numbers) + ["", f"Run time: {time.perf_counter() - started:.0f} s."]
    atomic_write(out / "summary.md", lambda fh: fh.write("\n".join(lines) + "\n"), mode="w")
    atomic_write(out / "summary.json", lambda fh: json.dump(numbers, fh, indent=1), mode="w")
    say("wrote fig2.png ... fig7.png, fig7.csv, summary.md and summary.json")


def _runs(say):
    """The paper basis at every swivel of :data:`SWIVELS`, the converged model at 0, 0.5, 1, and
    Fig. 7's curves: (runs, conv, (t, {:data:`FIG7_CURVES` name: theta(l/2, t)}))."""
    runs, conv = {}, {}
    for lam in SWIVELS:
        p = load_model("paper", lam=lam, basis="paper")
        say(f"paper model (as printed), lam = {lam:g}")
        runs[lam] = simulate(p, trapezoid_profile(p), method="fixed")
    for lam in (0.0, 0.5, 1.0):
        p = load_model("paper", lam=lam, basis="enriched", guide_basis="auto")
        say(f"converged model (enriched basis), lam = {lam:g}")
        conv[lam] = simulate(p, trapezoid_profile(p), method="fixed")
    return runs, conv, _fig7_curves(say)


def _fig7_curves(say):
    """Fig. 7: the cable-guided model with stiff guides (Tb = 1e8 N) against the separate rigid-rail
    model, converged (default bases) and as printed (the paper's bases, n = 30)."""
    curves = {}
    for name, basis, n in (("cable_guided_default", "enriched", FIG7_CONVERGED_MODES), ("cable_guided_paper", "paper", 30)):
        p7 = load_model("rigid_rail", basis=basis, n=n, guide_basis="auto")
        say(f"rigid-rail limit of the cable-guided model ({basis} basis, n = {n})")
        r7 = simulate(p7, trapezoid_profile(p7), method="fixed")
        curves[name], t7 = r7.field("theta", [0.5])[:, 0], r7.t
    for name, basis, n in (("rigid_rail_enriched", "enriched", FIG7_CONVERGED_MODES), ("rigid_rail_paper", "paper", 30)):
        p7 = load_model("rigid_rail", n=n)
        say(f"separate rigid-rail model ({basis} basis, n = {n})")
        t_r, q7, m7 = simulate_rigid_rail(p7, trapezoid_profile(p7), basis=basis)
        curves[name] = q7[:, m7.theta_slice] @ m7.theta_basis.values([0.5])[0]
    return t7, {name: curves[name] for name in FIG7_CURVES}


def _figures(out, runs, fig7):
    eta = np.linspace(0, 1, 201)

    def guide_fig(name, res, lam):
        shapes = []
        for tq in (22.0, 32.0):
            k = int(np.argmin(np.abs(res.t - tq)))
            shapes += [(res.field("y1", eta)[k], f"y1, t = {tq:g} s"), (res.field("y2", eta)[k], f"y2, t = {tq:g} s")]
        plot_profiles_of_guides(out / name, eta, shapes, f"Guiding cables, λ = {lam:g}")

    for lam, fig, guides in ((0.5, "fig2.png", "fig3.png"), (1e-5, "fig4.png", "fig5.png")):
        r = runs[lam]
        plot_lines(out / fig, r.t, [(r.theta_end, "θ(l,t)"), (r.theta1, "θ1")], "time t (s)", "torsion (rad)",
                   f"Fig. {fig[3]}: torsional displacements, λ = {lam:g}")
        guide_fig(guides, r, lam)
    plot_lines(out / "fig6.png", runs[0.5].t, [(runs[lam].u1, f"λ = {lam:g}") for lam in (1e-5, 0.5, 1.0)],
               "time t (s)", "bucket displacement u1 (m)", "Fig. 6: longitudinal displacement u1")
    t7, curves = fig7
    pairs = (("Fig. 7, converged: torsion at the middle of the hoisting cable", FIG7_CURVES_CONVERGED),
             ("Fig. 7 as printed (the paper's bases)", [n for n in FIG7_CURVES if n not in FIG7_CURVES_CONVERGED]))
    plot_panels(out / "fig7.png", t7, [([(curves[n], FIG7_CURVES[n]) for n in names], title) for title, names in pairs],
                "time t (s)", "θ(l/2, t) (rad)")
    columns = ["t"] + list(FIG7_CURVES)
    table = np.column_stack([t7] + [curves[name] for name in FIG7_CURVES])
    atomic_write(out / "fig7.csv", lambda fh: np.savetxt(fh, table, delimiter=",", header=",".join(columns),
                                                          comments="", fmt="%.10g"), mode="w")


def reproduction_numbers(runs, conv, fig7) -> dict:
    """What the reproduction compares with the paper's statements: the peaks and the 2 Hz resonance
    time of each run (:func:`_peaks`), and the ratios behind the paper's words: max|θ(l,t)| of the
    free-spinning swivel over λ = 0.5's ("much larger"), the largest |u1| difference of λ = 0.5 and
    λ = 1 through the resonance (t ≤ 25 s) and over 50 s, in % of the λ = 0.5 peak ("no
    difference"), λ = 1e-5 against λ = 0, and Fig. 7's largest difference and peak ratio."""
    eta = np.linspace(0, 1, 201)
    pk = {lam: _peaks(runs[lam], eta) for lam in SWIVELS}
    du = np.abs(runs[0.5].u1 - runs[1.0].u1)
    through = runs[0.5].t <= 25.0
    _, curves = fig7

    def compare(cable, rigid):
        a, b = curves[cable], curves[rigid]
        return float(np.abs(a - b).max() / np.abs(b).max()), float(np.abs(a).max() / np.abs(b).max())

    converged, printed = compare("cable_guided_default", "rigid_rail_enriched"), compare("cable_guided_paper",
                                                                                         "rigid_rail_paper")
    return {
        "paper_basis": {f"{lam:g}": pk[lam] for lam in SWIVELS},
        "converged": {f"{lam:g}": _peaks(conv[lam], eta) for lam in conv},
        "free_over_proportional_theta_end": pk[0.0]["theta_end"] / pk[0.5]["theta_end"],
        "u1_lam05_vs_lam1_through_resonance_pct": float(100 * du[through].max() / pk[0.5]["u1"]),
        "u1_lam05_vs_lam1_50s_pct": float(100 * du.max() / pk[0.5]["u1"]),
        "u1_lam1e-5_vs_lam0_relative": abs(pk[1e-5]["u1"] - pk[0.0]["u1"]) / pk[0.0]["u1"],
        "fig7_largest_difference_of_peak": converged[0], "fig7_peak_ratio": converged[1],
        "fig7_printed_largest_difference_of_peak": printed[0], "fig7_printed_peak_ratio": printed[1],
        "fig7_peaks": {name: float(np.abs(c).max()) for name, c in curves.items()},
    }


def _summary_lines(k: dict) -> list:
    lines = ["# Reproduction of the paper's Section 3", "",
             "Paper case: trapezoid profile (2 m/s², 6 m/s, 4 → 244 m), head-sheave excitation 0.003 sin(4πt) m, "
             "a = b = 1 m (assumed), fixed-step Radau IIA at 0.01 s, 50 s.", "",
             "## The paper's model as printed (paper basis, n = 10)", "",
             "| λ | 2 Hz resonance of u1 (s) | paper | max\\|u1\\| (m) | max\\|θ1\\| (rad) | max\\|θ(l,t)\\| (rad) | "
             "max\\|y1\\| (m) | max\\|y2\\| (m) | the paper says |",
             "|---|---|---|---|---|---|---|---|---|"]
    for lam in SWIVELS:
        r = k["paper_basis"][f"{lam:g}"]
        lines.append(f"| {lam:g} | {r['resonance']:.2f} | {PAPER_SAYS[lam][0]} | {r['u1']:.4f} | {r['theta1']:.4g} | "
                     f"{r['theta_end']:.4g} | {r['y1']:.4g} | {r['y2']:.4g} | {PAPER_SAYS[lam][1]} |")
    lines += ["",
              f"* free spinning vs proportional: max|θ(l,t)| is {k['free_over_proportional_theta_end']:.0f}× larger "
              "(paper: \"much larger\").",
              f"* λ = 0.5 vs λ = 1: u1 differs by at most {k['u1_lam05_vs_lam1_through_resonance_pct']:.1f} % of its "
              f"peak through the resonance (t ≤ 25 s), {k['u1_lam05_vs_lam1_50s_pct']:.0f} % over 50 s as the phases "
              "drift (paper: \"no difference\").",
              f"* λ = 1e-5 vs λ = 0 (exact here): max|u1| differs by {k['u1_lam1e-5_vs_lam0_relative']:.1e} relative.",
              "", "## Converged answers (the default model: enriched basis, n = 10)", "",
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
        c, r = k["converged"][f"{lam:g}"], k["paper_basis"][f"{lam:g}"]
        lines.append(f"| {lam:g} | {c['resonance']:.2f} | {c['u1']:.4f} | {c['theta1']:.4g} | {c['theta_end']:.4g} | "
                     f"{change(c['u1'], r['u1'])} | {change(c['theta1'], r['theta1'])} | "
                     f"{change(c['theta_end'], r['theta_end'])} |")
    pk7 = k["fig7_peaks"]
    lines += ["", "## Fig. 7: rigid-rail limit", "",
              f"θ(l/2, t), the cable-guided model with Tb = 1e8 N against the separate rigid-rail model (θ1 ≡ 0), "
              f"both converged (ξ in the u basis, n = {FIG7_CONVERGED_MODES}): largest difference over the 50 s "
              f"{100 * k['fig7_largest_difference_of_peak']:.2f} % of the rigid-rail peak, peak ratio "
              f"{k['fig7_peak_ratio']:.4f} (peaks {pk7['cable_guided_default']:.4f} and {pk7['rigid_rail_enriched']:.4f} "
              "rad). As printed (the paper's quarter sines for u, whose zero slope at the bucket leaves out the end "
              f"strain, n = 30): {100 * k['fig7_printed_largest_difference_of_peak']:.0f} % apart, peak ratio "
              f"{k['fig7_printed_peak_ratio']:.3f} (peaks {pk7['cable_guided_paper']:.4f} and "
              f"{pk7['rigid_rail_paper']:.4f} rad). Every curve is in fig7.csv."]
    return lines
