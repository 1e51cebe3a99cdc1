"""Figures: simulation time series, Campbell diagram, and the paper's figures (SI units on every axis).

Every ``path`` argument is a file name or an open binary file."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure  # no pyplot: no global figure state, no display needed

from .analysis import rope_design
from .outputs import atomic_write
from .params import FIELDS
from .sweeps import metric_unit


def plain(text) -> str:
    """User text (a scenario's or a profile's name) shown as it is: matplotlib would read ``$...$``
    as mathematics and fail on a stray ``^``."""
    return str(text).replace("$", r"\$")


def _figure(nrows=1, ncols=1, **kw):
    figsize = kw.pop("figsize", (8, 4))
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(nrows, ncols, **kw)


def _save(fig, target):
    """PNG to ``target``: a path (written atomically) or an open binary file."""
    def write(fh):
        fig.savefig(fh, format="png", dpi=110, bbox_inches="tight")

    if hasattr(target, "write"):
        write(target)
    else:
        atomic_write(target, write)


def plot_simulation(res, path):
    """l(t) and v(t), u1, theta1, theta(l, t) and the rope force at the sheave and the bucket of one
    run, stacked over time (zero force marked: below it the real rope is slack)."""
    fig, axes = _figure(5, 1, figsize=(8, 11), sharex=True)
    ax = axes[0]
    ax.plot(res.t, res.l, color="C0")
    ax.set_ylabel("cable length l (m)", color="C0")
    twin = ax.twinx()
    twin.plot(res.t, res.v, color="C1")
    twin.set_ylabel("speed v (m/s)", color="C1")
    for ax, y, label in ((axes[1], res.u1, "bucket u1 (m)"), (axes[2], res.theta1, "bucket θ1 (rad)"),
                         (axes[3], res.theta_end, "cable end θ(l,t) (rad)")):
        ax.plot(res.t, y, lw=0.7)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    ax = axes[4]
    ax.plot(res.t, res.sheave_force / 1e3, lw=0.7, label="at the head sheave, N(0, t)")
    ax.plot(res.t, res.bucket_force / 1e3, lw=0.7, label="at the bucket, N(l, t)")
    ax.axhline(0.0, color="k", lw=0.8, ls=":")
    if res.params.rope == "tension_only":
        _mark_slack(ax, res)
    ax.set_ylabel("rope force (kN)")
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    axes[-1].set_xlabel("time t (s)")
    p = res.params
    rope = "" if p.rope == "linear" else f", rope = {p.rope}"
    axes[0].set_title(f"λ = {p.lam:g}, n = {p.n}, basis = {p.basis}{rope}, method = {res.method}")
    _save(fig, path)


def _mark_slack(ax, res):
    """The tension-only rope's slack intervals shaded on the force axis, and its snap force marked."""
    rope = res.stats.get("rope") or rope_design(res, warn=False)
    for i, r in enumerate(rope["slack_intervals"]):
        ax.axvspan(r["start"], r["end"] + 1e-3, color="C3", alpha=0.25, lw=0, label="slack" if i == 0 else None)
    if rope["slack_intervals"]:
        ax.plot([rope["snap_force_t"]], [rope["snap_force"] / 1e3], "v", color="C3",
                label=f"snap force {rope['snap_force'] / 1e3:.1f} kN")


def plot_campbell(lengths, freqs, families, f_exc, crossings, path, label=None):
    """Natural frequencies against cable length with the excitation frequency across.

    All modes in light grey; the longitudinal (bucket bounce) and torsional families highlighted;
    ``f_exc`` (Hz): the excitation, one value (a line) or one per length (a curve: a turning
    sheave along the profile, labelled ``label``); ``crossings``: {family: [(length m, mode index,
    time s or None, frequency Hz)]}, marked and labelled.
    """
    fig, ax = _figure(figsize=(8, 5))
    for k in range(freqs.shape[1]):
        ax.plot(lengths, freqs[:, k], color="0.85", lw=0.6, zorder=1)
    styles = {"longitudinal": "C0", "torsional": "C2"}
    for name, color in styles.items():
        fam = families.get(name)
        if fam is None:
            continue
        for k in range(min(3, fam.shape[1])):
            ax.plot(lengths, fam[:, k], color=color, lw=1.5 - 0.4 * k,
                    label=f"{name} mode {k + 1}" if k < 2 else None, zorder=2)
    f_exc = np.broadcast_to(np.asarray(f_exc, dtype=float), np.shape(lengths))
    f_top = float(np.nanmax(f_exc)) if np.any(f_exc > 0) else 2.0
    if np.all(f_exc == f_exc[0]):
        ax.axhline(f_exc[0], color="k", ls="--", lw=1, label=plain(label) if label else f"head-sheave excitation {f_exc[0]:g} Hz",
                   zorder=3)
    else:
        ax.plot(lengths, f_exc, color="k", ls="--", lw=1, label=plain(label) if label else "head-sheave excitation",
                zorder=3)
    for name, rows in crossings.items():
        for lc, k, tc, fc in rows:
            if k > 2:
                continue
            ax.plot([lc], [fc], "o", color=styles.get(name, "r"), zorder=4)
            text = f"{lc:.0f} m" + (f"\nt = {tc:.1f} s" if tc is not None else "")
            ax.annotate(text, (lc, fc), textcoords="offset points", xytext=(4, 6), fontsize=8)
    ax.set_xlabel("cable length l (m)")
    ax.set_ylabel("natural frequency (Hz)")
    ax.set_ylim(0, 3 * f_top)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("Campbell diagram (grey: guiding-cable modes and the rest)")
    _save(fig, path)


def plot_lines(path, x, series, xlabel, ylabel, title):
    """Generic line plot: ``series`` is a list of (y, label)."""
    plot_panels(path, x, [(series, title)], xlabel, ylabel)


def plot_panels(path, x, panels, xlabel, ylabel):
    """Line plots stacked over a shared x: ``panels`` is a list of (series, title), series (y, label)."""
    fig, axes = _figure(len(panels), 1, figsize=(8, 4 * len(panels)), sharex=True, squeeze=False)
    for ax, (series, title) in zip(axes[:, 0], panels):
        for y, label in series:
            ax.plot(x, y, lw=0.8, label=label)
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1, 0].set_xlabel(xlabel)
    _save(fig, path)


def plot_profiles_of_guides(path, eta, shapes, title):
    """Lateral displacement of the guiding cables along eta: ``shapes`` list of (y(eta), label)."""
    fig, ax = _figure(figsize=(5, 6))
    for y, label in shapes:
        ax.plot(y, eta, lw=1, label=label)
    ax.invert_yaxis()
    ax.set_xlabel("lateral displacement y (m)")
    ax.set_ylabel("η = x / L (-)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, path)


def plot_profile_comparison(path, runs):
    """l(t), v(t), u1 and theta1 of several verified runs side by side: ``runs`` {label: SimResult}."""
    fig, axes = _figure(4, 1, figsize=(8, 10), sharex=True)
    for label, res in runs.items():
        axes[0].plot(res.t, res.l, lw=1, label=label)
        axes[1].plot(res.t, res.v, lw=1, label=label)
        axes[2].plot(res.t, res.u1, lw=0.8, label=label)
        axes[3].plot(res.t, res.theta1 if res.params.lam > 0 else res.theta_end, lw=0.8, label=label)
    axes[0].set_ylabel("cable length l (m)")
    axes[1].set_ylabel("speed v (m/s)")
    axes[2].set_ylabel("bucket displacement u1 (m)")
    lam0 = next(iter(runs.values())).params.lam == 0
    axes[3].set_ylabel("θ(l, t) (rad)" if lam0 else "bucket torsion θ1 (rad)")
    axes[3].set_xlabel("time t (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    _save(fig, path)


def plot_evaluation(path, evaluation):
    """The evaluated profile's target metrics per scenario as % of each scenario's trapezoid (bars),
    with 100 % (the trapezoid) and 50 % / 20 % marked."""
    import numpy as np

    from .planning.evaluation import TARGET_METRICS

    names = [plain(s.name) for s in evaluation.scenarios]
    fig, ax = _figure(figsize=(max(7.0, 1.1 * len(names) + 2), 4.5))
    width = 0.8 / len(TARGET_METRICS)
    x = np.arange(len(names))
    for k, metric in enumerate(TARGET_METRICS):
        values = [evaluation.percent(s.name, "profile", metric) if metric in evaluation.target_metrics(s)
                  else np.nan for s in evaluation.scenarios]
        ax.bar(x + (k - (len(TARGET_METRICS) - 1) / 2) * width, values, width, label=metric)
    for level, style in ((100, "-"), (50, "--"), (20, ":")):
        ax.axhline(level, color="k", lw=0.8, ls=style)
    ax.set_xticks(x, names, rotation=20, ha="right")
    ax.set_ylabel("% of the scenario's trapezoid (-)")
    value, metric, name = evaluation.worst_target()
    ax.set_title(f"profile of T = {evaluation.options['arrival']:g} s: worst {value:.1f} % ({metric}, {plain(name)})")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, path)


def plot_sweep(rows, names, metric, path):
    """A sweep metric: lines over the one varied field, or a heat map over the first two (the
    maximum over any further varied fields, said in the title).  Failed points are left blank."""
    import math

    import numpy as np

    unit = metric_unit(metric)
    label = f"{metric} ({unit})" if unit != "-" else metric
    failed = sum(r["status"] != "ok" for r in rows)
    note = f"; {failed} failed point(s) left out" if failed else ""
    if len(names) == 1:
        name = names[0]
        ok = sorted((r[name], r[metric]) for r in rows if r["status"] == "ok" and math.isfinite(r[metric]))
        fig, ax = _figure(figsize=(7, 4))
        ax.plot([x for x, _ in ok], [y for _, y in ok], "o-")
        ax.set_xlabel(field_label(name))
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.set_title(f"{metric} over {name}{note}")
        _save(fig, path)
        return
    xs, ys, Z = grid_of(rows, names, metric)
    fig, ax = _figure(figsize=(1.2 * len(xs) + 3, 0.6 * len(ys) + 2.5))
    # cells on an index grid, labelled with the values: uneven or non-numeric steps stay readable
    mesh = ax.pcolormesh(np.arange(len(xs) + 1) - 0.5, np.arange(len(ys) + 1) - 0.5, np.ma.masked_invalid(Z),
                         cmap="viridis", shading="flat")
    fig.colorbar(mesh, ax=ax, label=label)
    ax.set_xticks(range(len(xs)), [f"{x:g}" if isinstance(x, (int, float)) else str(x) for x in xs])
    ax.set_yticks(range(len(ys)), [f"{y:g}" if isinstance(y, (int, float)) else str(y) for y in ys])
    ax.set_xlabel(field_label(names[0]))
    ax.set_ylabel(field_label(names[1]))
    finite = Z[np.isfinite(Z)]
    mid = 0.5 * (finite.min() + finite.max()) if finite.size else 0.0
    for i in range(len(ys)):
        for j in range(len(xs)):
            if np.isfinite(Z[i, j]):
                ax.text(j, i, f"{Z[i, j]:.3g}", ha="center", va="center", fontsize=7,
                        color="white" if Z[i, j] < mid else "black")
    rest = f" (max over {', '.join(names[2:])})" if len(names) > 2 else ""
    ax.set_title(f"{metric}{rest}{note}")
    _save(fig, path)


# ---- a sweep's grid -------------------------------------------------------------------------

def grid_of(rows, names, metric):
    """``(values of names[0], values of names[1], Z)`` with Z[i, j] the metric at those two values,
    the maximum over any further varied fields (NaN where every such point failed)."""
    xs = sorted({r[names[0]] for r in rows}, key=_order)
    ys = sorted({r[names[1]] for r in rows}, key=_order)
    Z = np.full((len(ys), len(xs)), np.nan)
    for r in rows:
        v = r[metric]
        if r["status"] != "ok" or not math.isfinite(v):
            continue
        j, i = xs.index(r[names[0]]), ys.index(r[names[1]])
        Z[i, j] = v if math.isnan(Z[i, j]) else max(Z[i, j], v)
    return xs, ys, Z


def _order(v):
    return (0, v, "") if isinstance(v, (int, float)) else (1, 0, str(v))


def field_label(name):
    """A model field's axis label: its name and unit."""
    unit = FIELDS[name].metadata["unit"]
    return f"{name} ({unit})" if unit != "-" else name
