"""Design sweeps: the profile metrics over a grid of model parameters, in-process, on a local
process pool, or on a ``dask.distributed`` cluster.

A sweep is a :class:`SweepSpec` (the model, the varied fields as :class:`Axis` objects, the
profile and the integration path); its points are the Cartesian product of the axes, numbered
in row-major order (the last axis varies fastest).  Each point is evaluated by
:func:`evaluate_point`, which never raises: a point that fails (a value out of range, a solver
failure) becomes a row with ``status = "failed"`` and the message.  Rows are appended to the
output CSV as points complete, one line per point, flushed and fsynced, so an interrupted
sweep leaves a valid file and ``resume=True`` computes only the points that are not in it yet.

Every worker (process or Dask worker) builds the symbolic model once per distinct
discretisation (mode count, basis) and reuses it: :func:`hoist_ocp.model_for` is cached per
process.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import os
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .outputs import atomic_write
from .parallel import ParallelError, check_workers, run_tasks
from .params import (FIELD_NAMES, HoistParams, InertFieldWarning, ParameterError, check_type, coerce, load_model,
                     warn_inert)
from .planning import AFTER_ARRIVAL, METRICS, optimize_profile, profile_metrics
from .profiles import SCURVE_JERK, scurve_profile, trapezoid_profile
from .simulation import METHODS, simulate

#: Hoisting profiles a sweep can use at every point.
SWEEP_PROFILES = ("trapezoid", "scurve", "optimize")
#: The most points of one sweep (the grid's size is checked before any value is made).
MAX_POINTS = 100_000
#: Point status values.
STATUSES = ("ok", "failed")
METRIC_NAMES = tuple(METRICS)


class SweepError(ValueError):
    """A sweep specification or its output file is not usable (a bad varied field or value, an
    output that holds another sweep)."""


@dataclass(frozen=True)
class Axis:
    """One varied model field and its values (in the field's unit, see :func:`hoist_ocp.describe`)."""

    name: str
    values: tuple

    def __post_init__(self):
        if self.name not in FIELD_NAMES:
            raise SweepError(f"vary {self.name}: unknown model field; known fields: {', '.join(FIELD_NAMES)}")
        if not self.values:
            raise SweepError(f"vary {self.name}: no values")
        bad = [v for v in self.values if isinstance(v, float) and not math.isfinite(v)]
        if bad:
            raise SweepError(f"vary {self.name}: {bad[0]!r} is not a finite number")
        if len(set(self.values)) != len(self.values):
            raise SweepError(f"vary {self.name}: repeated values {list(self.values)}")


def parse_vary(text: str) -> Axis:
    """``NAME=V1,V2,...`` (a list) or ``NAME=START:STOP:COUNT`` (COUNT values, evenly spaced).

    Values are converted to the field's type (a number, an integer, or a choice such as
    ``basis``); whether each point's model is valid is :func:`check_points`' concern.
    """
    if "=" not in text:
        raise SweepError(f"vary {text!r}: expected NAME=V1,V2,... or NAME=START:STOP:COUNT")
    name, spec = (s.strip() for s in text.split("=", 1))
    if name not in FIELD_NAMES:
        raise SweepError(f"vary {name}: unknown model field; known fields: {', '.join(FIELD_NAMES)}")
    try:
        if ":" in spec:
            parts = spec.split(":")
            if len(parts) != 3:
                raise SweepError(f"vary {text!r}: a range is START:STOP:COUNT, e.g. m=1500:2500:5")
            start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
            if not 1 <= count <= MAX_POINTS:
                raise SweepError(f"vary {text!r}: COUNT must be in [1, {MAX_POINTS}]")
            raw = [start] if count == 1 else list(np.linspace(start, stop, count))
            # round-off of linspace would put 1e-13 into printed values: round to 12 digits
            raw = [float(f"{v:.12g}") for v in raw]
        else:
            raw = [s.strip() for s in spec.split(",") if s.strip()]
        values = tuple(coerce(name, v) for v in raw)
    except SweepError:
        raise
    except ParameterError as exc:
        raise SweepError(f"vary {text!r}: {exc}") from None
    except ValueError:
        raise SweepError(f"vary {text!r}: START and STOP must be numbers and COUNT an integer") from None
    return Axis(name, values)


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep computes at each point (everything but where it runs).

    Parameters
    ----------
    model : HoistParams or str
        The model, as every other entry point takes it (``hoist_ocp.load_model``), or a model name in
        ``models/`` or the path of a TOML file.
    axes : tuple of Axis
        The varied fields; the points are their Cartesian product.
    overrides : tuple of (name, value)
        Fixed changes to the model applied at every point before the varied values.
    profile : {"trapezoid", "scurve", "optimize"}
        The hoisting profile at each point, built for that point's limits (v_max, a_max, l0, l_end).
    method : {"idas", "nullspace", "fixed"}
        Integration path of the (verifying) simulation.
    jerk_max : float
        Jerk limit (m/s^3) of the S-curve (``profile="scurve"``). The optimizer plans as ``optimize``
        does, with its own options (:class:`~hoist_ocp.planning.OcpOptions`: a 20 m/s^3 jerk limit).
    duration : float, optional
        Trip time (s) of the S-curve and of the optimized profile; default: the S-curve's shortest
        for its limits, and for the optimizer the trapezoid's trip time + 2 s — chosen on purpose
        instead of ``optimize``'s 45 s, which only the paper's trip can make: the points' trips differ.
    after : float
        Time simulated after arrival (s), the excitation continuing (the metrics' window).
    compiled : bool, optional
        ``compiled`` of :func:`hoist_ocp.simulate` (default None: automatic): one compilation per
        discretisation, cached on disk and shared by the points and the workers.
    """

    model: HoistParams | str = "paper"
    axes: tuple = ()
    overrides: tuple = ()
    profile: str = "trapezoid"
    method: str = "fixed"
    jerk_max: float = SCURVE_JERK
    duration: float | None = None
    after: float = AFTER_ARRIVAL
    compiled: bool | None = None

    def __post_init__(self):
        check_type(self.model, (HoistParams, str, os.PathLike), "model",
                   "a HoistParams (hoist_ocp.load_model), a model name or the path of a .toml file")
        if self.profile not in SWEEP_PROFILES:
            raise SweepError(f"profile = {self.profile!r}: allowed values are {', '.join(map(repr, SWEEP_PROFILES))}")
        if self.method not in METHODS:
            raise SweepError(f"method = {self.method!r}: allowed values are {', '.join(map(repr, METHODS))}")
        if not self.axes:
            raise SweepError("a sweep needs at least one varied field (axes)")
        names = [a.name for a in self.axes]
        if len(set(names)) != len(names):
            raise SweepError(f"vary: a field is varied twice ({', '.join(names)})")
        clash = set(names) & {k for k, _ in self.overrides}
        if clash:
            raise SweepError(f"{', '.join(sorted(clash))}: both varied and set")
        if not self.jerk_max > 0:
            raise SweepError(f"jerk_max = {self.jerk_max!r} m/s^3: must be > 0")
        if self.duration is not None and not self.duration > 0:
            raise SweepError(f"duration = {self.duration!r} s: must be > 0")
        if not self.after >= 0:
            raise SweepError(f"after = {self.after!r} s: must be >= 0")
        if self.compiled and self.method == "nullspace":
            raise SweepError("compiled = True: for the 'fixed' and 'idas' methods only (method = 'nullspace')")

    @classmethod
    def build(cls, model="paper", vary=(), overrides=None, **options) -> "SweepSpec":
        """A spec from plain values: ``vary`` is ``{"lam": [0, 0.5, 1], "m": [1500, 2500]}`` or a
        list of ``--vary`` strings (``["lam=0,0.5,1", "m=1500:2500:5"]``); ``overrides`` a dict of
        fixed model fields; ``options`` the other fields of :class:`SweepSpec`."""
        if isinstance(vary, dict):
            axes = []
            for name, values in vary.items():
                if name not in FIELD_NAMES:
                    raise SweepError(f"vary {name}: unknown model field; known fields: {', '.join(FIELD_NAMES)}")
                try:
                    axes.append(Axis(name, tuple(coerce(name, v) for v in values)))
                except ParameterError as exc:
                    raise SweepError(f"vary {name}: {exc}") from None
        else:
            axes = [parse_vary(v) for v in vary]
        return cls(model=str(model), axes=tuple(axes), overrides=tuple(sorted((overrides or {}).items())), **options)

    @property
    def names(self) -> tuple:
        return tuple(a.name for a in self.axes)

    @property
    def size(self) -> int:
        """The number of points."""
        return math.prod(len(a.values) for a in self.axes)

    def definition(self) -> dict:
        """Everything that decides the sweep's numbers, as plain JSON values: the fixed model
        fields (the model file with the overrides applied), the varied fields and their values,
        the profile and its options, the method and the time after arrival. Stored in the output
        file, so that a resume of a different sweep is refused."""
        fixed = self._fixed_fields()
        return {"model": fixed, "vary": {a.name: list(a.values) for a in self.axes}, "profile": self.profile,
                "method": self.method, "jerk_max": self.jerk_max, "duration": self.duration, "after": self.after}

    def _fixed_fields(self) -> dict:
        """The model's fields but the varied ones, from the first valid point (a varied field may be
        what makes the fixed part valid: a sheave's diameter), else from the fixed part alone."""
        for _, values in self.points():
            try:
                fixed = self.model_at(values).as_dict()
                break
            except ParameterError:
                continue
        else:
            fixed = self.model_at({}).as_dict()
        for name in self.names:
            fixed.pop(name)
        return fixed

    def model_at(self, values: dict):
        """The model of the point ``values`` (a field without effect there is said once, by :func:`sweep`)."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", InertFieldWarning)
            if isinstance(self.model, HoistParams):
                return self.model.replace(**dict(self.overrides), **values)
            return load_model(self.model, **dict(self.overrides), **values)

    def warn_inert(self):
        """One :class:`~hoist_ocp.params.InertFieldWarning` per set or varied field that has no effect
        at the first valid point."""
        for _, values in self.points():
            try:
                p = self.model_at(values)
            except ParameterError:
                continue
            warn_inert(p, [k for k, _ in self.overrides] + list(self.names), "sweep: ")
            return

    def points(self) -> list:
        """``[(index, {name: value})]`` in row-major order (at most :data:`MAX_POINTS`)."""
        if self.size > MAX_POINTS:
            raise SweepError(f"the grid has {self.size} points, more than the {MAX_POINTS} allowed")
        return [(i, dict(zip(self.names, combo)))
                for i, combo in enumerate(itertools.product(*(a.values for a in self.axes)))]

    @property
    def columns(self) -> tuple:
        """The output CSV's columns."""
        return ("point",) + self.names + METRIC_NAMES + ("wall_time", "status", "message")


def _profile_for(spec: SweepSpec, p, warm_start=None):
    """(the point's profile, its OcpSolution or None); ``warm_start``: a neighbour's OcpSolution."""
    if spec.profile == "trapezoid":
        return trapezoid_profile(p), None
    if spec.profile == "scurve":
        return scurve_profile(p, spec.jerk_max, duration=spec.duration), None
    duration = spec.duration if spec.duration is not None else trapezoid_profile(p).arrival + 2.0
    sol = optimize_profile(p, duration, verbose=False, warm_start=warm_start)
    return sol.profile, sol


def nearest_solved(spec: SweepSpec, index: int, solved: dict):
    """The solution in ``solved`` ({point: OcpSolution}) nearest to point ``index`` on the grid (the
    fewest steps along the axes; the latest of equals), or None."""
    if not solved:
        return None
    shape = tuple(len(a.values) for a in spec.axes)
    here = np.array(np.unravel_index(index, shape))
    return min(solved.items(), key=lambda kv: (np.abs(np.array(np.unravel_index(kv[0], shape)) - here).sum(),
                                               -kv[0]))[1]


def check_points(spec: SweepSpec):
    """Raise SweepError, naming the first bad point and its values, if any point's model is
    invalid (a value outside its field's range): bad input, refused before anything runs."""
    for index, values in spec.points():
        try:
            spec.model_at(values)
        except ParameterError as exc:
            shown = ", ".join(f"{k}={v}" for k, v in values.items())
            raise SweepError(f"point {index} ({shown}): {exc}") from None


def evaluate_point(spec: SweepSpec, index: int, values: dict, warm_start=None, keep: bool = False) -> dict:
    """One sweep point: build the model, the profile, simulate to arrival + ``after`` and compute
    the metrics of :func:`hoist_ocp.profile_metrics`.  Never raises (but for KeyboardInterrupt):
    a failure is a row with ``status = "failed"``, NaN metrics and the message. ``warm_start``: a
    neighbour's OcpSolution the optimizer starts from (``profile = "optimize"``); with ``keep`` the
    row holds the point's own under the key ``"solution"`` (not a column)."""
    started = time.perf_counter()
    row = {"point": index, **values}
    try:
        p = spec.model_at(values)
        prof, sol = _profile_for(spec, p, warm_start)
        if keep:
            row["solution"] = sol
        T = float(prof.arrival)
        res = simulate(p, prof, t_end=T + spec.after, method=spec.method, compiled=spec.compiled)
        row.update(profile_metrics(p, res, T))
        row.update(status="ok", message="")
    except Exception as exc:  # a failed point must never stop the sweep
        row.update({m: math.nan for m in METRIC_NAMES})
        text = str(exc).strip().splitlines()
        row.update(status="failed", message=f"{type(exc).__name__}: {text[0] if text else ''}")
    row["wall_time"] = time.perf_counter() - started
    return row


# ---- the output file --------------------------------------------------------------------------


def _format(value) -> str:
    if isinstance(value, float):
        return repr(value)  # round-trips exactly, so results compare bit for bit
    return str(value)


def _line(columns, row) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([_format(row[c]) for c in columns])
    return buf.getvalue()


def _parse(names, rec: dict) -> dict:
    row = {"point": int(rec["point"])}
    for name in names:
        row[name] = coerce(name, rec[name])
    for m in METRIC_NAMES:
        row[m] = float(rec[m])
    row["wall_time"] = float(rec["wall_time"])
    if rec["status"] not in STATUSES:
        raise ValueError(f"status {rec['status']!r}")
    row["status"], row["message"] = rec["status"], rec["message"]
    return row


#: The first line of a sweep file: this prefix, then the sweep's definition as JSON.
DEFINITION_PREFIX = "# hoist-ocp sweep "


def read_definition(path) -> dict | None:
    """The sweep definition stored in the first line of a sweep file, or None if it has none."""
    with open(path, encoding="utf-8", errors="replace") as fh:
        first = fh.readline()
    if not first.startswith(DEFINITION_PREFIX):
        return None
    try:
        return json.loads(first[len(DEFINITION_PREFIX):])
    except json.JSONDecodeError:
        return None


def read_sweep(path, spec: SweepSpec | None = None) -> list:
    """The rows of a sweep CSV, sorted by point (a repeated point: its last row); a torn last line
    (an interrupted write) is ignored. With ``spec``, the file must hold this same sweep: its stored
    definition (:meth:`SweepSpec.definition`) and columns equal to the spec's, and each row's values
    those of its point, so that a resume never mixes two sweeps."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    except UnicodeDecodeError:
        raise SweepError(f"{path}: not a sweep file (not UTF-8 text)") from None
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]  # torn write: that point was not finished
    stored = read_definition(path) if lines else None
    lines = [ln for ln in lines if not ln.startswith("#")]
    reader = csv.DictReader(lines)
    if spec is not None:
        if lines and tuple(reader.fieldnames) != spec.columns:
            raise SweepError(f"{path}: its columns ({', '.join(reader.fieldnames)}) are not this sweep's "
                             f"({', '.join(spec.columns)}); use another output file or the command that wrote it")
        _check_definition(path, stored, spec.definition())
    if not lines:
        return []
    names = spec.names if spec is not None else tuple(c for c in reader.fieldnames if c in FIELD_NAMES)
    expected = dict(spec.points()) if spec is not None else None
    rows = {}
    for k, rec in enumerate(reader, start=2):
        try:
            row = _parse(names, rec)
        except (KeyError, TypeError, ValueError) as exc:
            raise SweepError(f"{path}, line {k}: not a sweep row ({exc})") from None
        if expected is not None:
            want = expected.get(row["point"])
            if want is None or any(row[n] != v for n, v in want.items()):
                got = {n: row[n] for n in names}
                raise SweepError(f"{path}, line {k}: point {row['point']} has {got}, this sweep's point "
                                 f"{row['point']} is {want}; the file was written by another sweep")
        rows[row["point"]] = row
    return [rows[i] for i in sorted(rows)]


def _check_definition(path, stored, wanted):
    if stored is None:
        raise SweepError(f"{path}: holds no sweep definition (not written by this version's sweep), so a resume "
                         "cannot be checked; start a new file")
    for key in wanted:
        if stored.get(key) != wanted[key]:
            if key == "model":
                diff = sorted(k for k in set(stored["model"]) | set(wanted["model"])
                              if stored["model"].get(k) != wanted["model"].get(k))
                what = "model field(s) " + ", ".join(
                    f"{k} ({stored['model'].get(k)!r} in the file, {wanted['model'].get(k)!r} now)" for k in diff[:3])
            else:
                what = f"{key} ({stored.get(key)!r} in the file, {wanted[key]!r} now)"
            raise SweepError(f"{path} holds another sweep: {what} differ; use another output file, or the "
                             "command that wrote it")


class _Appender:
    """Appends one complete line per point and makes it durable before the next. The file is
    created (definition line and header, or the kept rows rewritten) only when the first row
    arrives, so a sweep that fails before any point leaves no file."""

    def __init__(self, path, columns, definition, kept_rows):
        self.path = Path(path)
        self.columns = columns
        self.definition = definition
        self.kept = kept_rows
        self.fh = None

    def _open(self):
        head = DEFINITION_PREFIX + json.dumps(self.definition, allow_nan=False) + "\n" + ",".join(self.columns) + "\n"
        # the kept rows (duplicates and a torn line dropped) rewritten atomically, then appended to
        atomic_write(self.path, lambda fh: fh.write(head + "".join(_line(self.columns, r) for r in self.kept)),
                     mode="w")
        self.fh = open(self.path, "a", newline="")

    def write(self, row):
        if self.fh is None:
            self._open()
        # one write of one whole line: a kill leaves at most a torn last line, which readers skip
        self.fh.write(_line(self.columns, row))
        self.fh.flush()
        os.fsync(self.fh.fileno())

    def close(self):
        if self.fh is not None:
            self.fh.close()


# ---- execution ----------------------------------------------------------------------------------


@dataclass
class SweepResult:
    """Rows of every point (sorted by point), and what this run did."""

    rows: list
    computed: int
    skipped: int
    wall_time: float
    path: Path | None = None
    workers: str = "in-process"
    columns: tuple = field(default=())

    def column(self, name) -> np.ndarray:
        return np.array([r[name] for r in self.rows])


def sweep(spec: SweepSpec, out=None, *, workers: int = 1, scheduler=None, resume: bool = False,
          progress=None, force: bool = False) -> SweepResult:
    """Run a design sweep.

    Parameters
    ----------
    spec : SweepSpec
        What to compute (see :class:`SweepSpec`); ``hoist_ocp.sweeps.parse_vary`` or :meth:`SweepSpec.build` builds it.
    out : path, optional
        CSV the rows are appended to as points complete: a first line ``# hoist-ocp sweep {json}``
        with the sweep's definition (:meth:`SweepSpec.definition`), the header
        (:attr:`SweepSpec.columns`), one row per point. An existing non-empty file is refused
        unless ``resume`` (continue it) or ``force`` (start it anew).
    workers : int
        1: in this process; N > 1: a local pool of N processes.
    scheduler : str or distributed.Client, optional
        Address of a running ``dask.distributed`` scheduler (or a Client): the points run on its
        workers, which need ``hoist_ocp`` installed.  Excludes ``workers > 1``.
    resume : bool
        Keep the rows already in ``out`` (which must hold the same sweep: its definition is
        compared) and compute only the missing points.
    force : bool
        Replace an existing ``out``.
    progress : callable, optional
        ``progress(done, total, row)`` after each point (the package's one progress signature).

    Returns
    -------
    SweepResult
    """
    check_type(spec, SweepSpec, "spec", "a SweepSpec (SweepSpec.build)")
    try:
        check_workers(workers, scheduler)
    except ParallelError as exc:
        raise SweepError(str(exc)) from None
    started = time.perf_counter()
    points = spec.points()
    spec.warn_inert()
    done_rows = []
    path = Path(out) if out is not None else None
    if path is not None:
        if not path.resolve().parent.is_dir():
            raise SweepError(f"out = {str(path)!r}: directory {str(path.parent)!r} does not exist")
        exists = path.exists() and path.stat().st_size > 0
        if exists and not (resume or force):
            raise SweepError(f"{path} exists: resume=True continues it, force=True starts it anew")
        if resume and exists:
            done_rows = read_sweep(path, spec)
    elif resume:
        raise SweepError("resume needs an output file")
    have = {r["point"] for r in done_rows}
    tasks = [(i, v) for i, v in points if i not in have]
    appender = _Appender(path, spec.columns, spec.definition(), done_rows) if path is not None else None
    try:
        if spec.profile == "optimize" and workers == 1 and scheduler is None:
            stream, where = _warm_started(spec, tasks), "in-process, each optimum warm-started from its nearest"
        else:
            stream, where = run_tasks(evaluate_point, [(spec, i, v) for i, v in tasks], workers, scheduler)
    except ParallelError as exc:
        raise SweepError(str(exc)) from None
    new_rows = []
    try:
        for row in stream:
            if appender is not None:
                appender.write(row)
            new_rows.append(row)
            if progress is not None:
                progress(len(have) + len(new_rows), len(points), row)
    finally:
        if appender is not None:
            appender.close()
    rows = sorted(done_rows + new_rows, key=lambda r: r["point"])
    return SweepResult(rows=rows, computed=len(new_rows), skipped=len(have),
                       wall_time=time.perf_counter() - started, path=path, workers=where, columns=spec.columns)


def _warm_started(spec: SweepSpec, tasks):
    """The optimized points in order in this process, each planned from the optimum of its nearest
    solved point (:func:`nearest_solved`; the first from the S-curve)."""
    solved = {}
    for index, values in tasks:
        row = evaluate_point(spec, index, values, nearest_solved(spec, index, solved), keep=True)
        sol = row.pop("solution", None)
        if sol is not None:
            solved[index] = sol
        yield row


def metric_unit(metric: str) -> str:
    if metric not in METRICS:
        raise SweepError(f"metric = {metric!r}: allowed values are {', '.join(map(repr, METRICS))}")
    return METRICS[metric][0]
