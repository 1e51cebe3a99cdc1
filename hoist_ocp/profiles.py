"""Hoisting profiles l(t): piecewise polynomials with explicit breakpoints.

A profile is a list of segments [t_k, t_{k+1}] on each of which
``l(t) = sum_j c_kj (t - t_k)**j`` (degree <= 5).  Simulators integrate piecewise
between breakpoints and never step across one, since l(t) is only piecewise smooth
(the trapezoid's acceleration jumps).  After the last breakpoint the cable length is
held at its final value.
"""

from __future__ import annotations

import csv
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .params import HoistParams, check_type

DEGREE = 5  # highest polynomial degree of a segment
#: A profile may exceed the model's v_max and a_max by this fraction (the round-off and the
#: overshoot of a profile file's interpolant) before it is refused.
LIMIT_TOLERANCE = 0.02
#: The most rows of a profile file.
MAX_PROFILE_ROWS = 1_000_000
#: The S-curve's jerk limit when none is given (m/s^3): the comparison profile of verifications,
#: evaluations and sweeps.
SCURVE_JERK = 1.0


def shortest_time_text(t_min: float) -> str:
    """A shortest trip time (s) for an error message: rounded up to the millisecond, so the time the
    message gives is accepted, or in exponent form when it is huge."""
    return f"{math.ceil(t_min * 1000 * (1 - 1e-12)) / 1000:.3f}" if t_min < 1e6 else f"{t_min:.4g}"


class ProfileWarning(UserWarning):
    """A profile was adjusted or differs from the model: it starts at t != 0 (shifted to 0), or
    at a length other than the model's l0."""


class ProfileError(ValueError):
    """A hoisting profile is malformed or leaves the allowed range."""


@dataclass(frozen=True)
class Profile:
    """Piecewise-polynomial cable length l(t).

    Attributes
    ----------
    breaks : ndarray, shape (K + 1,)
        Strictly increasing segment boundaries (s); ``breaks[0]`` is the start, ``breaks[-1]``
        the arrival, after which l is held constant.
    coeffs : ndarray, shape (K, DEGREE + 1)
        ``coeffs[k, j]`` multiplies ``(t - breaks[k])**j`` on segment k (m / s**j).
    name : str
        A label for plots and reports.
    """

    breaks: np.ndarray
    coeffs: np.ndarray
    name: str = "profile"

    def __post_init__(self):
        b = np.asarray(self.breaks, dtype=float)
        c = np.asarray(self.coeffs, dtype=float)
        if b.ndim != 1 or b.size < 2:
            raise ProfileError("breaks: need at least two breakpoints")
        if not np.all(np.diff(b) > 0):
            raise ProfileError("breaks: times must be strictly increasing")
        if c.shape != (b.size - 1, DEGREE + 1):
            raise ProfileError(f"coeffs: expected shape {(b.size - 1, DEGREE + 1)}, got {c.shape}")
        if not (np.all(np.isfinite(b)) and np.all(np.isfinite(c))):
            raise ProfileError("profile contains non-finite values")
        object.__setattr__(self, "breaks", b)
        object.__setattr__(self, "coeffs", c)

    @property
    def arrival(self) -> float:
        """Time at which the motion ends (s)."""
        return float(self.breaks[-1])

    @property
    def l_start(self) -> float:
        return float(self.coeffs[0, 0])

    @property
    def l_final(self) -> float:
        return float(self.evaluate(self.arrival)[0])

    def hold_coeffs(self) -> np.ndarray:
        """Coefficients of the constant segment after arrival."""
        c = np.zeros(DEGREE + 1)
        c[0] = self.l_final
        return c

    def segments_until(self, t_end: float):
        """(t_start, t_stop, coeffs) for each piece covering [breaks[0], t_end], hold included."""
        out = []
        for k in range(len(self.coeffs)):
            t0, t1 = self.breaks[k], self.breaks[k + 1]
            if t0 >= t_end:
                break
            out.append((float(t0), float(min(t1, t_end)), self.coeffs[k]))
        if t_end > self.arrival:
            out.append((self.arrival, float(t_end), self.hold_coeffs()))
        return out

    def evaluate(self, t):
        """l, v, a, jerk at times ``t`` (arrays of the shape of t)."""
        t = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(self.breaks, t, side="right") - 1, 0, len(self.coeffs) - 1)
        tau = t - self.breaks[k]
        c = self.coeffs[k]
        after = t > self.arrival
        out = []
        for order in range(4):
            val = np.zeros_like(tau)
            for j in range(order, DEGREE + 1):
                val = val + c[..., j] * (math.factorial(j) // math.factorial(j - order)) * tau ** (j - order)
            out.append(val)
        if np.any(after):
            out[0] = np.where(after, self.l_final, out[0])
            for i in (1, 2, 3):
                out[i] = np.where(after, 0.0, out[i])
        return tuple(out)

    def samples(self, t_stop: float | None = None, per_piece: int = 8) -> np.ndarray:
        """Times covering every piece up to ``t_stop`` (default: arrival): its ends and
        ``per_piece`` interior points, so that extrema of l, v and a inside a piece are seen."""
        t_stop = self.arrival if t_stop is None else min(max(t_stop, self.breaks[0]), self.arrival)
        b = self.breaks[self.breaks <= t_stop]
        b = np.append(b, t_stop) if b[-1] < t_stop else b
        frac = np.linspace(0.0, 1.0, per_piece + 2)
        return (b[:-1, None] + np.diff(b)[:, None] * frac[None, :]).ravel() if b.size > 1 else b

    def check_within(self, p: HoistParams, t_end: float | None = None):
        """Raise ProfileError if l leaves (0, L), or |v| or |a| exceed the model's v_max, a_max
        by more than :data:`LIMIT_TOLERANCE`, up to ``t_end`` (default: arrival).

        The limits are the winder's: a profile beyond them cannot be driven on this hoist (raise
        ``v_max`` / ``a_max`` in the model if the winder can)."""
        t = self.samples(t_end)
        lv, vv, av = self.evaluate(t)[:3]
        if lv.min() <= 0 or lv.max() >= p.L:
            raise ProfileError(
                f"profile {self.name!r}: cable length ranges over [{lv.min():.6g}, {lv.max():.6g}] m; "
                f"it must stay within (0, L) = (0, {p.L:g}) m"
            )
        for name, values, limit, unit in (("v", vv, p.v_max, "m/s"), ("a", av, p.a_max, "m/s^2")):
            k = int(np.argmax(np.abs(values)))
            if abs(values[k]) > limit * (1 + LIMIT_TOLERANCE):
                raise ProfileError(
                    f"profile {self.name!r}: |{name}| reaches {abs(values[k]):.4g} {unit} at t = {t[k]:.4g} s, "
                    f"above the model's {name}_max = {limit:g} {unit} (by more than {LIMIT_TOLERANCE:.0%}); "
                    f"a profile file's columns must agree with each other, and its samples be dense enough "
                    f"for its interpolant; raise {name}_max if the winder allows")


def from_jerk_segments(l0: float, segments, name: str) -> Profile:
    """Profile from segments ``(duration, a_start, jerk)``: l is cubic on each.

    The acceleration may jump between segments (a trapezoid) or be continuous (an S-curve).
    Zero-length segments are dropped.
    """
    breaks, coeffs = [0.0], []
    lc, vc = float(l0), 0.0
    for duration, a0, jerk in segments:
        if duration <= 1e-12:
            continue
        c = np.zeros(DEGREE + 1)
        c[:4] = (lc, vc, a0 / 2.0, jerk / 6.0)
        coeffs.append(c)
        h = duration
        lc = lc + vc * h + a0 * h**2 / 2 + jerk * h**3 / 6
        vc = vc + a0 * h + jerk * h**2 / 2
        breaks.append(breaks[-1] + h)
    return Profile(np.array(breaks), np.array(coeffs), name)


def _travel(p: HoistParams, l0=None, l_end=None):
    check_type(p, HoistParams, "p", "a HoistParams (hoist_ocp.load_model)")
    for name, value in (("l0", l0), ("l_end", l_end)):
        if value is not None:
            check_type(value, (int, float, np.floating, np.integer), name, "a cable length in m (a number) or None")
    l0 = p.l0 if l0 is None else float(l0)
    l_end = p.l_end if l_end is None else float(l_end)
    distance = abs(l_end - l0)
    if distance == 0:
        raise ProfileError(f"l0 = l_end = {l0!r} m: there is no travel")
    return l0, distance, math.copysign(1.0, l_end - l0)


def trapezoid_profile(p: HoistParams, l0=None, l_end=None) -> Profile:
    """The time-optimal profile for the speed and acceleration limits (the paper's profile).

    Constant acceleration ``a_max`` to ``v_max``, cruise, constant deceleration; triangular
    when the travel is too short to reach ``v_max``. Lowering (l_end > l0) or raising.
    """
    l0, D, sgn = _travel(p, l0, l_end)
    v_peak = min(p.v_max, math.sqrt(D * p.a_max))
    t_acc = v_peak / p.a_max
    t_cruise = (D - v_peak * t_acc) / v_peak
    a = sgn * p.a_max
    return from_jerk_segments(l0, [(t_acc, a, 0.0), (t_cruise, 0.0, 0.0), (t_acc, -a, 0.0)], "trapezoid")


def _scurve_phases(v_peak, a_max, jerk):
    """(t_jerk, t_const_acc) of an acceleration phase from 0 to v_peak."""
    if v_peak >= a_max**2 / jerk:
        return a_max / jerk, v_peak / a_max - a_max / jerk, a_max
    a_peak = math.sqrt(v_peak * jerk)
    return a_peak / jerk, 0.0, a_peak


def _scurve_time(D, v_peak, a_max, jerk):
    tj, ta, _ = _scurve_phases(v_peak, a_max, jerk)
    d_acc = v_peak * (2 * tj + ta) / 2  # the velocity ramp is point-symmetric: mean speed v_peak/2
    if 2 * d_acc > D * (1 + 1e-12):
        return None
    return 2 * (2 * tj + ta) + (D - 2 * d_acc) / v_peak


def scurve_profile(p: HoistParams, jerk_max: float = SCURVE_JERK, duration: float | None = None,
                   l0=None, l_end=None) -> Profile:
    """Jerk-limited (seven-segment) S-curve profile.

    Parameters
    ----------
    jerk_max : float
        Jerk limit (m/s^3).
    duration : float, optional
        Trip time (s). Default: the shortest for the limits ``v_max``, ``a_max``, ``jerk_max``;
        a longer duration lowers the cruise speed. Raises ProfileError if shorter than the minimum.
    """
    if not jerk_max > 0:
        raise ProfileError(f"jerk_max = {jerk_max!r} m/s^3: must be > 0")
    l0, D, sgn = _travel(p, l0, l_end)

    def feasible_time(vp):
        return _scurve_time(D, vp, p.a_max, jerk_max)

    # Largest reachable peak speed: bisection on the distance the two ramps need.
    lo, hi = 0.0, p.v_max
    if feasible_time(hi) is None:
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if feasible_time(mid) is not None else (lo, mid)
        hi = lo
    v_top = hi
    t_min = feasible_time(v_top)
    if duration is None:
        v_peak = v_top
    else:
        if duration < t_min * (1 - 1e-9):
            raise ProfileError(f"duration = {duration!r} s: the shortest S-curve for these limits takes "
                               f"{shortest_time_text(t_min)} s")
        lo, hi = 1e-9, v_top  # trip time decreases as the peak speed rises
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            if feasible_time(mid) > duration:
                lo = mid
            else:
                hi = mid
        v_peak = hi
    tj, ta, ap = _scurve_phases(v_peak, p.a_max, jerk_max)
    t_cruise = (D - v_peak * (2 * tj + ta)) / v_peak
    j, a = sgn * jerk_max, sgn * ap
    segs = [(tj, 0.0, j), (ta, a, 0.0), (tj, a, -j), (t_cruise, 0.0, 0.0),
            (tj, 0.0, -j), (ta, -a, 0.0), (tj, -a, j)]
    return from_jerk_segments(l0, segs, f"scurve(j={jerk_max:g})")


def _hermite_coeffs(h, left, right):
    """Coefficients (in tau) of the polynomial matching value and derivatives at both ends.

    ``left``/``right``: arrays (K, r) of (l, v[, a]); the degree is 2r - 1.
    """
    K, r = left.shape
    deg = 2 * r - 1
    A = np.zeros((K, 2 * r, deg + 1))
    for d in range(r):
        for j in range(d, deg + 1):
            fac = math.factorial(j) / math.factorial(j - d)
            A[:, d, j] = fac * (0.0 if j > d else 1.0)
            A[:, r + d, j] = fac * h ** (j - d)
    rhs = np.concatenate([left, right], axis=1)[..., None]
    sol = np.linalg.solve(A, rhs)[..., 0]
    out = np.zeros((K, DEGREE + 1))
    out[:, : deg + 1] = sol
    return out


def profile_from_csv(path, p: HoistParams | None = None) -> Profile:
    """Read a profile from a CSV file with a header: columns ``t, l`` and optionally ``v, a``
    (s, m, m/s, m/s^2; other columns are ignored; a UTF-8 byte-order mark is allowed).

    With v and a the profile is the quintic Hermite interpolant, with v alone the cubic
    one, with l alone a not-a-knot cubic spline; every sample time is a breakpoint.
    The cable length is held at its last value after the last time. A file whose first time is
    not 0 is shifted to start at 0 (a :class:`ProfileWarning`). When ``p`` is given, the ``v``
    column must agree with the changes of ``l`` (:func:`check_columns`), the profile must keep
    within (0, L) and the model's v_max and a_max (:meth:`Profile.check_within`), and a start
    away from the model's l0 gives a :class:`ProfileWarning`.
    """
    check_type(path, (str, os.PathLike), "path", "the path of a profile .csv file")
    if p is not None:
        check_type(p, HoistParams, "p", "a HoistParams (hoist_ocp.load_model) or None")
    path = Path(path)
    cols = _read_columns(path)
    t, lv = cols["t"], cols["l"]
    where = f"profile file {str(path)!r}"
    if not np.all(np.diff(t) > 0):
        k = int(np.argmax(np.diff(t) <= 0))
        raise ProfileError(f"{where}: time is not increasing at row {k + 2} (t = {float(t[k + 1])!r} s)")
    if p is not None:
        check_columns(cols, p, where)
    h = np.diff(t)
    if "v" in cols:
        node = np.stack([lv, cols["v"]] + ([cols["a"]] if "a" in cols else []), axis=1)
        coeffs = _hermite_coeffs(h, node[:-1], node[1:])
    else:
        from scipy.interpolate import CubicSpline

        spline = CubicSpline(t, lv, bc_type="not-a-knot" if t.size > 3 else "natural")
        coeffs = np.zeros((t.size - 1, DEGREE + 1))
        coeffs[:, :4] = spline.c[::-1].T
    if t[0] != 0:
        warnings.warn(f"{where} starts at t = {float(t[0])!r} s: its times are shifted to start at 0", ProfileWarning,
                      stacklevel=2)
    prof = Profile(t - t[0], coeffs, path.stem)
    if p is not None:
        try:
            prof.check_within(p)
        except ProfileError as exc:
            raise ProfileError(f"{where}: {exc}") from None
        if abs(lv[0] - p.l0) > 1e-6 * max(1.0, p.l0):
            warnings.warn(f"{where} starts at l = {lv[0]:g} m, the model's l0 = {p.l0:g} m: the simulation starts "
                          "from the profile's length", ProfileWarning, stacklevel=2)
    return prof


def _read_columns(path: Path) -> dict:
    """The numeric columns t, l[, v, a] of a profile file, each finite; errors name the file."""
    where = f"profile file {str(path)!r}"
    if path.is_dir():
        raise ProfileError(f"{where} is a directory")
    if not path.exists():
        raise ProfileError(f"{where} does not exist")
    if not path.is_file():
        raise ProfileError(f"{where} is not a regular file")
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            # blank lines and comment lines (``#``: a result file's metadata line) are skipped
            rows = [r for r in csv.reader(fh) if any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ProfileError(f"{where} is not a UTF-8 CSV text file ({type(exc).__name__})") from None
    if not rows:
        raise ProfileError(f"{where} is empty")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in ("t", "l") if c not in header]
    if missing:
        raise ProfileError(f"{where}: missing column(s) {', '.join(missing)} (found: {', '.join(header) or 'none'})")
    body = rows[1:]
    if len(body) < 2:
        raise ProfileError(f"{where}: need at least two rows")
    if len(body) > MAX_PROFILE_ROWS:
        raise ProfileError(f"{where}: {len(body)} rows, more than the {MAX_PROFILE_ROWS} allowed")
    cols = {}
    for name in ("t", "l", "v", "a"):
        if name not in header:
            continue
        j = header.index(name)
        try:
            cols[name] = np.array([float(r[j]) for r in body])
        except (IndexError, ValueError) as exc:
            row = next(k for k, r in enumerate(body, start=2) if not _is_number(r, j))
            raise ProfileError(f"{where}, row {row}: column {name!r} is missing or non-numeric ({exc})") from None
        if not np.all(np.isfinite(cols[name])):
            row = int(np.argmax(~np.isfinite(cols[name]))) + 2
            raise ProfileError(f"{where}, row {row}: column {name!r} is not finite")
    return cols


def _is_number(row, j):
    try:
        float(row[j])
        return True
    except (IndexError, ValueError):
        return False


def check_columns(cols: dict, p: HoistParams, where: str = "profile"):
    """Refuse a ``v`` column that contradicts the changes of ``l``: on each sample interval the mean
    speed Δl / h must match the trapezoidal mean of v (with the ``a`` column's end correction
    h (a_k - a_k+1) / 12 where given) within 2 % of v_max plus h a_max / 4, the most the
    trapezoid rule can be off for an acceleration within ±a_max."""
    if "v" not in cols:
        return
    t, lv, v = cols["t"], cols["l"], cols["v"]
    h = np.diff(t)
    mean_v = 0.5 * (v[:-1] + v[1:])
    if "a" in cols:
        mean_v = mean_v + h * (cols["a"][:-1] - cols["a"][1:]) / 12.0
    miss = np.abs(np.diff(lv) / h - mean_v)
    tol = LIMIT_TOLERANCE * p.v_max + h * p.a_max / 4.0
    k = int(np.argmax(miss - tol))
    if miss[k] > tol[k]:
        raise ProfileError(f"{where}, rows {k + 2}-{k + 3}: the v column (mean {mean_v[k]:.4g} m/s) contradicts the "
                           f"change of l ({np.diff(lv)[k] / h[k]:.4g} m/s over {h[k]:.4g} s)")


def first_reach(profile: Profile, lengths, samples: int = 20001):
    """(times, speeds): when ``profile`` first reaches each of ``lengths`` (m) and its speed then,
    linear between ``samples`` points of [start, arrival]; NaN where it never does."""
    t = np.linspace(profile.breaks[0], profile.arrival, samples)
    lt, vt = profile.evaluate(t)[:2]
    lengths = np.atleast_1d(np.asarray(lengths, dtype=float))
    times, speeds = np.full(lengths.shape, np.nan), np.full(lengths.shape, np.nan)
    for i, lc in enumerate(lengths):
        hit = np.nonzero(np.sign(lt[:-1] - lc) != np.sign(lt[1:] - lc))[0]
        if hit.size:
            j = hit[0]
            times[i] = t[j] + (lc - lt[j]) * (t[j + 1] - t[j]) / (lt[j + 1] - lt[j])
            speeds[i] = vt[j] + (lc - lt[j]) * (vt[j + 1] - vt[j]) / (lt[j + 1] - lt[j])
    return times, speeds


def constant_profile(length: float, duration: float) -> Profile:
    """A cable held at fixed ``length`` (m) for ``duration`` (s): no hoisting motion."""
    c = np.zeros((1, DEGREE + 1))
    c[0, 0] = float(length)
    return Profile(np.array([0.0, float(duration)]), c, f"constant({length:g} m)")
