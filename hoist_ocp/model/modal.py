"""Frozen-length analysis: natural frequencies, mode shapes and the quasi-static response."""

from __future__ import annotations

import numpy as np

from ..excitation import peak_angular_frequency
from ..params import HoistParams, check_type
from ..profiles import first_reach
from .hoist import model_for, physical_vector


def _frozen(p: HoistParams, length: float, a: float = 0.0):
    check_type(p, HoistParams, "p", "a HoistParams (hoist_ocp.load_model)")
    check_type(length, (int, float, np.floating, np.integer), "length", "a cable length in m (a number)")
    check_type(a, (int, float, np.floating, np.integer), "a", "an acceleration in m/s^2 (a number)")
    if not np.isfinite(a):
        raise ValueError(f"a = {float(a)!r} m/s^2: must be a finite number")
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
    check_type(p, HoistParams, "p", "a HoistParams (hoist_ocp.load_model)")
    try:
        length, a = np.broadcast_arrays(np.asarray(length, dtype=float), np.asarray(a, dtype=float))
    except (TypeError, ValueError):
        raise TypeError("length, a: expected numbers or arrays of numbers that broadcast together") from None
    i_u1 = model_for(p).layout.index("u1")
    out = np.empty(length.shape)
    for idx in np.ndindex(length.shape):
        out[idx] = quasi_static_state(p, float(length[idx]), float(a[idx]))[i_u1]
    return out


def quasi_static_quadratic(p: HoistParams, length, a_max: float) -> np.ndarray:
    """The coefficients (A, B, C) of u1_qs(l, a) = A + B a + C a^2 at each of the cable lengths
    ``length`` (shape (..., 3)): the quadratic through a = -a_max, 0, a_max (:func:`quasi_static_u1`
    is affine in a up to the small dependence of KG on a, which the quadratic follows to about 1e-10
    of u1_qs). Evaluate with :func:`quasi_static_value`."""
    if not a_max > 0:
        raise ValueError(f"a_max = {a_max!r} m/s^2: must be > 0")
    u = quasi_static_u1(p, np.asarray(length, dtype=float)[..., None], a_max * np.array([-1.0, 0.0, 1.0]))
    return np.stack([u[..., 1], (u[..., 2] - u[..., 0]) / (2 * a_max),
                     (u[..., 2] - 2 * u[..., 1] + u[..., 0]) / (2 * a_max**2)], axis=-1)


def quasi_static_value(coefficients, a):
    """u1_qs = A + B a + C a^2 from the coefficients (A, B, C) of :func:`quasi_static_quadratic`
    (indexed along the first axis: arrays, or CasADi vectors)."""
    return coefficients[0] + a * (coefficients[1] + a * coefficients[2])


def rayleigh_damping(p: HoistParams, zeta: float, f1: float | None = None, f2: float | None = None) -> HoistParams:
    """``p`` with Rayleigh damping C = alpha M + beta K giving damping ratio ``zeta`` at f1 and f2.

    ``alpha = 2 zeta w1 w2 / (w1 + w2)``, ``beta = 2 zeta / (w1 + w2)`` (w = 2 pi f). Between f1
    and f2 the ratio is a little below ``zeta``; above f2 it grows like f, which damps the stiff
    rope modes. Defaults: f1 = the head-sheave excitation frequency (a turning sheave's at v_max,
    :func:`hoist_ocp.excitation.peak_angular_frequency`), f2 = 10 f1.
    """
    check_type(p, HoistParams, "p", "a HoistParams (hoist_ocp.load_model)")
    check_type(zeta, (int, float, np.floating), "zeta", "a damping ratio (a number >= 0)")
    if not (zeta >= 0 and np.isfinite(zeta)):
        raise ValueError(f"zeta = {zeta!r}: must be a finite number >= 0")
    f1 = peak_angular_frequency(p) / (2 * np.pi) if f1 is None else f1
    f1 = 2.0 if not f1 > 0 else f1
    f2 = 10 * f1 if f2 is None else f2
    if not f2 > f1 > 0:
        raise ValueError(f"f1 = {f1!r} Hz, f2 = {f2!r} Hz: need 0 < f1 < f2")
    w1, w2 = 2 * np.pi * f1, 2 * np.pi * f2
    return p.replace(rayleigh_alpha=2 * zeta * w1 * w2 / (w1 + w2), rayleigh_beta=2 * zeta / (w1 + w2))


#: The family of each coordinate block: a mode belongs to the family of the block holding most of
#: its kinetic energy.
FAMILIES = {"u": "longitudinal", "u1": "longitudinal", "theta": "torsional", "theta1": "torsional",
            "y1": "guide", "y2": "guide"}


def family_frequencies(p, lengths):
    """All natural frequencies per length, and per family (longitudinal, torsional, guide) the
    family's own frequencies in ascending order (NaN-padded), classified by the block that holds
    most of each mode's kinetic energy."""
    allf, fam = [], {"longitudinal": [], "torsional": [], "guide": []}
    for length in lengths:
        f, _, dominant = modal_analysis(p, float(length))
        allf.append(f)
        for name in fam:
            fam[name].append([fi for fi, d in zip(f, dominant) if FAMILIES[d] == name])
    out = {}
    for name, rows in fam.items():
        width = max((len(r) for r in rows), default=0)
        out[name] = np.array([r + [np.nan] * (width - len(r)) for r in rows]) if width else np.zeros((len(lengths), 0))
    return np.array(allf), out


def excitation_crossings(lengths, freqs, f_exc, profile):
    """(length, mode index, time, frequency) where a natural frequency crosses the excitation's
    ``f_exc`` (Hz: one value, or one per length, e.g. a turning sheave's along the profile); the
    time is the first at which ``profile`` reaches that length (None if it never does)."""
    f_exc = np.broadcast_to(np.asarray(f_exc, dtype=float), np.shape(lengths))
    rows = []
    for k in range(freqs.shape[1]):
        d = freqs[:, k] - f_exc
        for i in np.nonzero(np.sign(d[:-1]) * np.sign(d[1:]) < 0)[0]:
            w = d[i] / (d[i] - d[i + 1])
            rows.append((float(lengths[i] + w * (lengths[i + 1] - lengths[i])), k,
                         float(f_exc[i] + w * (f_exc[i + 1] - f_exc[i]))))
    times = first_reach(profile, [lc for lc, _, _ in rows])[0]
    return [(lc, k, None if np.isnan(tc) else float(tc), fc) for (lc, k, fc), tc in zip(rows, times)]
