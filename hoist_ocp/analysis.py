"""Frozen-length analysis: natural frequencies, mode shapes and the quasi-static response."""

from __future__ import annotations

import numpy as np

from .model import model_for, physical_vector
from .params import HoistParams


def _frozen(p: HoistParams, length: float, a: float = 0.0):
    if not 0 < length < p.L:
        raise ValueError(f"length = {length!r} m: must lie in (0, L) = (0, {p.L:g}) m")
    model = model_for(p)
    out = model.nullspace(length, 0.0, a, 0.0, 0.0, physical_vector(p))
    Phi, MG, KG, FG = (np.asarray(out[i]) for i in (0, 3, 5, 6))
    return model, Phi, MG, KG, FG


def modal_analysis(p: HoistParams, length: float):
    """Natural frequencies and mode shapes of the constrained system frozen at ``length``.

    Solves ``KG phi = omega^2 MG phi`` (Eq. 19 with v = a = 0, no excitation).

    Returns
    -------
    freqs : ndarray
        Natural frequencies (Hz), ascending.
    shapes : ndarray (n_q, n_modes)
        Mode shapes in the full coordinates q (mass-normalised).
    dominant : list of str
        For each mode the block holding most of its kinetic energy
        (``"u"``, ``"theta"``, ``"y1"``, ``"y2"``, ``"u1"``, ``"theta1"``).
    """
    model, Phi, MG, KG, _ = _frozen(p, length)
    KG = 0.5 * (KG + KG.T)  # symmetric at v = 0 up to round-off
    import scipy.linalg  # here, not at import: scipy.linalg takes 0.3 s to import

    w2, vecs = scipy.linalg.eigh(KG, MG)
    freqs = np.sqrt(np.clip(w2, 0.0, None)) / (2 * np.pi)
    shapes = Phi @ vecs
    M = np.asarray(model.matrices(length, 0, 0, 0, 0, physical_vector(p))[0])
    dominant = []
    blocks = model.layout.blocks
    for k in range(shapes.shape[1]):
        s = shapes[:, k]
        energy = {name: float(s[sl] @ M[sl, sl] @ s[sl]) for name, sl in blocks.items()}
        dominant.append(max(energy, key=energy.get))
    return freqs, shapes, dominant


def natural_frequencies(p: HoistParams, length: float) -> np.ndarray:
    """Natural frequencies (Hz, ascending) of the constrained system frozen at ``length`` (m)."""
    return modal_analysis(p, length)[0]


def quasi_static_state(p: HoistParams, length: float, a: float) -> np.ndarray:
    """Static deflection q under a constant hoisting acceleration ``a`` (m/s^2) at ``length``.

    Solves ``KG q_i = FG`` with v = 0; q = 0 is the static state at a = 0, so this is the
    stretch (a < 0, lowering decelerating: longer) caused by the acceleration alone.
    """
    model, Phi, _, KG, FG = _frozen(p, length, a)
    return Phi @ np.linalg.solve(KG, FG[:, 0])


def quasi_static_u1(p: HoistParams, length, a) -> np.ndarray:
    """Quasi-static bucket displacement u1 (m) for cable length ``length`` and acceleration ``a``.

    Vectorised over ``length`` and ``a`` (broadcast). For Q23 = 0 it tends, as n grows, to
    ``-a (m l + rho1 l^2 / 2) / Q1``.
    """
    length, a = np.broadcast_arrays(np.asarray(length, dtype=float), np.asarray(a, dtype=float))
    i_u1 = model_for(p).layout.index("u1")
    out = np.empty(length.shape)
    for idx in np.ndindex(length.shape):
        out[idx] = quasi_static_state(p, float(length[idx]), float(a[idx]))[i_u1]
    return out


def resonance_time(t, y, frequency_hz: float, window: float | None = None) -> float:
    """Time at which the ``frequency_hz`` component of ``y(t)`` peaks.

    Complex demodulation: ``y`` is multiplied by exp(-2 pi i f t) and averaged over a window of
    whole periods (default two), which removes the slowly varying quasi-static part exactly;
    the time of the largest envelope is returned.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if frequency_hz <= 0:
        raise ValueError(f"frequency_hz = {frequency_hz!r}: must be > 0")
    dt = float(np.median(np.diff(t)))
    window = 2.0 / frequency_hz if window is None else window
    k = max(1, int(round(window / dt)))
    z = (y - y.mean()) * np.exp(-2j * np.pi * frequency_hz * t)
    env = np.abs(np.convolve(z, np.ones(k) / k, mode="same"))
    half = k // 2
    env[:half] = 0
    env[len(env) - half:] = 0
    return float(t[int(np.argmax(env))])


def rayleigh_damping(p: HoistParams, zeta: float, f1: float | None = None, f2: float | None = None) -> HoistParams:
    """``p`` with Rayleigh damping C = alpha M + beta K giving damping ratio ``zeta`` at f1 and f2.

    ``alpha = 2 zeta w1 w2 / (w1 + w2)``, ``beta = 2 zeta / (w1 + w2)`` (w = 2 pi f). Between f1
    and f2 the ratio is a little below ``zeta``; above f2 it grows like f, which damps the stiff
    rope modes. Defaults: f1 = the head-sheave excitation frequency, f2 = 10 f1.
    """
    if not zeta >= 0:
        raise ValueError(f"zeta = {zeta!r}: must be >= 0")
    f1 = p.e_omega / (2 * np.pi) if f1 is None else f1
    f1 = 2.0 if not f1 > 0 else f1
    f2 = 10 * f1 if f2 is None else f2
    if not f2 > f1 > 0:
        raise ValueError(f"f1 = {f1!r} Hz, f2 = {f2!r} Hz: need 0 < f1 < f2")
    w1, w2 = 2 * np.pi * f1, 2 * np.pi * f2
    return p.replace(rayleigh_alpha=2 * zeta * w1 * w2 / (w1 + w2), rayleigh_beta=2 * zeta / (w1 + w2))


class ConvergenceWarning(UserWarning):
    """A peak moved by more than the tolerance when the number of modes was raised."""


#: Peaks compared by :func:`check_convergence`: name -> (label, unit).
CONVERGENCE_OUTPUTS = {"u1": ("max|u1|", "m"), "theta1": ("max|theta1|", "rad"),
                       "theta_end": ("max|theta(l,t)|", "rad")}


def check_convergence(p: HoistParams, profile, factors=(1.5, 2.0), tol: float = 0.02, method: str = "fixed",
                      base=None, warn: bool = True, **simulate_options):
    """Rerun with more modes and report how much each peak moved.

    The model is simulated with n, ceil(1.5 n) and 2 n trial functions (guide modes scaled alike
    when set separately). For each output of :data:`CONVERGENCE_OUTPUTS` the relative change of its
    peak from n to the largest n is reported; when it exceeds ``tol`` a :class:`ConvergenceWarning`
    names the output and the n at which it settles (the smallest n whose peak is within ``tol`` of
    the next one's), or says that it had not settled by 2 n.

    Parameters
    ----------
    base : SimResult, optional
        The run at n, if already computed.

    Returns
    -------
    dict with ``"n"`` (the mode counts), ``"peaks"`` {output: [peak per n]}, ``"change"``
    {output: relative change from n to the largest n}, ``"warnings"`` (list of str).
    """
    import math
    import warnings

    from .simulate import simulate

    counts = [p.n] + [int(math.ceil(f * p.n)) for f in factors]
    peaks = {name: [] for name in CONVERGENCE_OUTPUTS}
    for k, n in enumerate(counts):
        if k == 0 and base is not None:
            res = base
        else:
            q = p.replace(n=n, n_guide=int(math.ceil(p.n_guide * n / p.n)) if p.n_guide else 0)
            res = simulate(q, profile, method=method, **simulate_options)
        for name in CONVERGENCE_OUTPUTS:
            peaks[name].append(float(np.max(np.abs(getattr(res, name)))))
    change, messages = {}, []
    for name, values in peaks.items():
        ref = values[-1]
        if ref == 0:
            change[name] = 0.0
            continue
        change[name] = abs(values[0] - ref) / abs(ref)
        if change[name] > tol:
            settled = next((counts[i] for i in range(len(values) - 1)
                            if abs(values[i] - values[i + 1]) <= tol * abs(values[i + 1])), None)
            label, unit = CONVERGENCE_OUTPUTS[name]
            hint = (f"it settles at about n = {settled}" if settled is not None and settled != p.n
                    else f"it has not settled by n = {counts[-1]}; raise n further")
            messages.append(f"{label} moved by {100 * change[name]:.1f} % from n = {p.n} ({values[0]:.4g} {unit}) "
                            f"to n = {counts[-1]} ({ref:.4g} {unit}); {hint}"
                            + ("; the 'enriched' basis converges faster" if p.basis == "paper"
                               else "; guide_basis = 'sine+static' makes the sleeve compliance exact"
                               if name == "theta1" and not p.guide_static else ""))
    if warn:
        for msg in messages:
            warnings.warn(msg, ConvergenceWarning, stacklevel=2)
    return {"n": counts, "peaks": peaks, "change": change, "warnings": messages}
