"""Simulation results: time series, field reconstruction, saving and loading."""

from __future__ import annotations

import csv
import json
import os
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..model.hoist import MULTIPLIERS, CoordinateLayout, discretisation_for
from ..model.forces import BUCKET_END_WARNING, FORCE_FIELDS, BucketEndWarning, rope_fields
from ..model.modes import Basis, SleeveShape
from ..excitation import excitation_at
from ..outputs import atomic_write
from ..params import HoistParams, ParameterError, check_type, params_from_dict

#: Time series written to .npz and .csv files, with units.
SERIES = (
    ("t", "s", "time"),
    ("l", "m", "hoisting-cable length"),
    ("v", "m/s", "hoisting speed dl/dt"),
    ("a", "m/s^2", "hoisting acceleration"),
    ("u1", "m", "bucket vertical displacement relative to the sheave-driven rigid motion"),
    ("theta1", "rad", "bucket rotation"),
    ("theta_end", "rad", "torsion of the lower end of the hoisting cable, theta(l, t)"),
    ("constraint_residual", "m or rad", "largest violation of the four constraints of Eq. (10)"),
    ("sheave_force", "N", "axial force of the hoisting cable at the head sheave, N(0, t)"),
    ("bucket_force", "N", "axial force of the hoisting cable at the bucket, N(l, t) (quasi-static only in the paper basis)"),
    ("sheave_torque", "N*m", "torque of the hoisting cable at the head sheave, M(0, t)"),
) + tuple((name, unit, meaning) for name, unit, meaning in MULTIPLIERS)


@dataclass
class SimResult:
    """The outcome of :func:`hoist_ocp.simulate`.

    Attributes
    ----------
    t, l, v, a : ndarray
        Time (s), cable length (m), speed (m/s), acceleration (m/s^2).
    q, qd : ndarray, shape (len(t), n_q)
        Generalized coordinates and velocities (blocks named by :class:`CoordinateLayout`).
    multipliers : ndarray, shape (len(t), 4)
        Constraint forces: axial force on the bucket (N), swivel torque (N*m), guide-sleeve
        forces 1 and 2 (N); see :data:`hoist_ocp.model.MULTIPLIERS`.
    constraint_residual : ndarray
        max_i |g_i(q)| of the constraints of Eq. (10) (m or rad).
    params : HoistParams
        The model simulated.
    method : str
        ``"idas"``, ``"nullspace"`` or ``"fixed"``.
    stats : dict
        Solver statistics (steps, wall time, ...).
    """

    t: np.ndarray
    l: np.ndarray
    v: np.ndarray
    a: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    multipliers: np.ndarray
    constraint_residual: np.ndarray
    params: HoistParams
    method: str
    stats: dict = field(default_factory=dict)

    # --- derived series -----------------------------------------------------------------
    @property
    def layout(self) -> CoordinateLayout:
        return discretisation_for(self.params)[2]

    @property
    def cable_basis(self) -> Basis:
        return discretisation_for(self.params)[0]

    @property
    def guide_basis(self) -> Basis:
        return discretisation_for(self.params)[1]

    def _block(self, name):
        return self.q[:, self.layout.blocks[name]]

    @property
    def u1(self) -> np.ndarray:
        return self._block("u1")[:, 0]

    @property
    def theta1(self) -> np.ndarray:
        return self._block("theta1")[:, 0]

    @property
    def theta_end(self) -> np.ndarray:
        return self.field("theta", 1.0)[:, 0]

    @property
    def sheave_force(self) -> np.ndarray:
        """The rope's axial force at the head sheave, N(0, t) (N)."""
        return self.field("axial_force", 0.0)[:, 0]

    @property
    def bucket_force(self) -> np.ndarray:
        """The rope's axial force at the bucket, N(l, t) (N); quasi-static only in the paper basis, silently here."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", BucketEndWarning)
            return self.field("axial_force", 1.0)[:, 0]

    @property
    def sheave_torque(self) -> np.ndarray:
        """The rope's torque at the head sheave, M(0, t) (N*m)."""
        return self.field("torque", 0.0)[:, 0]

    def series(self, name) -> np.ndarray:
        """A named time series of :data:`SERIES`."""
        for i, (mname, _, _) in enumerate(MULTIPLIERS):
            if name == mname:
                return self.multipliers[:, i]
        if name in {s[0] for s in SERIES}:
            return np.asarray(getattr(self, name))
        raise KeyError(f"unknown series {name!r}; known: {', '.join(s[0] for s in SERIES)}")

    def field(self, name: str, x) -> np.ndarray:
        """A field at points x in [0, 1] (dimensionless): array (len(t), len(x)).

        ``"u"`` (m) and ``"theta"`` (rad) of the hoisting cable at xi = x, the position along the
        cable as a fraction of its length l(t) (xi = 0 at the sheave); ``"axial_force"``
        (N, with the static correction) and ``"torque"`` (N*m) of the hoisting cable at xi
        (:func:`hoist_ocp.model.forces.rope_fields`;
        a :class:`~hoist_ocp.model.forces.BucketEndWarning` when asked at xi = 1 of the paper
        basis, which cannot represent the strain there); ``"y1"``, ``"y2"`` (m) of the guiding
        cables at eta = x/L, including the static-correction shape
        (:class:`~hoist_ocp.model.modes.SleeveShape`) where the model has one.
        """
        try:
            x = np.atleast_1d(np.asarray(x, dtype=float))
        except (TypeError, ValueError):
            raise ValueError(f"field: x = {x!r}: expected numbers in [0, 1]") from None
        if x.ndim != 1 or not np.all((x >= 0) & (x <= 1)):  # NaN fails the test too
            raise ValueError(f"field: x = {np.array2string(x, threshold=6)}: points must be numbers in [0, 1]")
        if name in ("u", "theta"):
            return self._block(name) @ self.cable_basis.values(x).T
        if name in FORCE_FIELDS:
            if self.params.basis == "paper" and np.any(x > 1 - 1e-9):
                warnings.warn(BUCKET_END_WARNING, BucketEndWarning, stacklevel=2)
            rigid = self.a + excitation_at(self.params, self.t, self.l, self.v, self.a)[2]  # the static correction's load
            return rope_fields(self.params, self.cable_basis, self._block("u"), self._block("theta"), self.l, x,
                               acceleration=rigid)[name]
        if name not in ("y1", "y2"):
            raise ValueError(f"field {name!r}: allowed values are 'u', 'theta', 'axial_force', 'torque', 'y1', 'y2'")
        out = self._block(name) @ self.guide_basis.values(x).T
        if self.layout.n_static:  # plus the tent of amplitude s1 / s2, its kink at the sleeve l/L
            p = self.params
            tb = p.Tb1 if name == "y1" else p.Tb2
            tent = SleeveShape.values(x[None, :], (self.l / p.L)[:, None], tb, p.rho2 * p.g * p.L, p.L)
            out = out + self._block("s" + name[1]) * tent
        return out

    def peak(self, name: str) -> float:
        return float(np.max(np.abs(self.series(name))))

    # --- files --------------------------------------------------------------------------
    def save(self, path):
        """Save to ``.npz`` or ``.csv``; either is reloaded by :meth:`load`.

        The ``.csv`` has one header row of bare names (:data:`SERIES`, then the coordinates
        ``q0 ...`` and velocities ``qd0 ...``), one row per output time, and a last line
        ``# hoist-ocp result {json}`` with the model, method and units (``numpy.loadtxt`` and
        ``pandas.read_csv(..., comment="#")`` skip it). The file is written to a temporary name
        and renamed, so no half-written file is left.
        """
        writer, mode = self.writer(path)
        atomic_write(path, writer, mode=mode)

    def writer(self, path):
        """``(writer, mode)`` that write this result in the format of ``path``'s suffix to an open
        file (for :func:`hoist_ocp.outputs.commit`)."""
        suffix = Path(path).suffix
        if suffix == ".csv":
            return self._write_csv, "w"
        if suffix == ".npz":
            return self._write_npz, "wb"
        raise ValueError(f"output {str(path)!r}: the suffix must be .npz or .csv")

    def _meta(self) -> str:
        return json.dumps({"params": self.params.as_dict(), "method": self.method, "stats": jsonable(self.stats),
                           "units": {n: u for n, u, _ in SERIES}})

    def _write_npz(self, fh):
        arrays = {name: self.series(name) for name, _, _ in SERIES}
        arrays.update(q=self.q, qd=self.qd, multipliers=self.multipliers, meta=np.array(self._meta()))
        np.savez(fh, **arrays)  # uncompressed: floats compress by ~15 % only, at 40x the time

    def _write_csv(self, fh):
        names = [name for name, _, _ in SERIES]
        nq = self.q.shape[1]
        out = csv.writer(fh)
        # bare names, so the columns match the Python API; units: SERIES and the last line
        out.writerow(names + [f"q{i}" for i in range(nq)] + [f"qd{i}" for i in range(nq)])
        columns = np.column_stack([self.series(name) for name in names] + [self.q, self.qd])
        out.writerows(columns.tolist())
        fh.write(CSV_META_PREFIX + self._meta() + "\n")

    @classmethod
    def load(cls, path) -> "SimResult":
        """Load a result saved by :meth:`save` (``.npz`` or ``.csv``).

        Raises ValueError in one line, naming the file, when it is not such a result: not an
        archive or a truncated one, members missing, of another type, or of shapes that contradict
        each other or the model in the metadata. The members' declared shapes are checked before
        anything is read, so a file never makes this allocate more than its own size allows."""
        check_type(path, (str, os.PathLike), "path", "the path of a result .npz or .csv file")
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"result file {str(path)!r} does not exist or is not a file")
        kind = ".csv" if path.suffix == ".csv" else ".npz"
        try:
            arrays, meta = read_csv_result(path) if kind == ".csv" else read_npz_result(path)
            return cls.from_arrays(arrays, meta)
        except ResultFileError as exc:
            raise ValueError(f"result file {str(path)!r} is not a result saved by hoist_ocp ({kind}): {exc}") from None
        except MemoryError:
            raise
        except Exception as exc:  # whatever a damaged file makes zipfile, zlib, numpy or json raise
            text = str(exc).strip().splitlines()
            detail = f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__
            raise ValueError(f"result file {str(path)!r} is not a result saved by hoist_ocp ({kind}): {detail}") from None

    @classmethod
    def from_arrays(cls, arrays: dict, meta: dict) -> "SimResult":
        """A result from its arrays (:data:`ARRAY_NAMES`) and metadata (``params``, ``method``,
        ``stats``), every shape checked against the others and against the model's coordinates."""
        params = params_from_meta(meta)
        if not all(k in meta for k in ("method", "stats")):
            raise ResultFileError("the metadata lacks method or stats")
        check_shapes({name: np.shape(a) for name, a in arrays.items()}, params)
        if meta["method"] not in RESULT_METHODS:
            raise ResultFileError(f"method {meta['method']!r} is not one of {', '.join(RESULT_METHODS)}")
        return cls(**{name: np.asarray(arrays[name], dtype=float) for name in ARRAY_NAMES}, params=params,
                   method=meta["method"], stats=meta["stats"] if isinstance(meta["stats"], dict) else {})


#: The start of the last line of a result .csv, followed by the JSON metadata.
CSV_META_PREFIX = "# hoist-ocp result "
#: The arrays of a result, as saved (``.npz`` members; the ``.csv`` columns make them up).
ARRAY_NAMES = ("t", "l", "v", "a", "q", "qd", "multipliers", "constraint_residual")
#: The integration paths a result may come from.
RESULT_METHODS = ("idas", "nullspace", "fixed")
#: A saved result's members may declare at most this many times the file's size (plus 1 MiB) in
#: all: the package writes them uncompressed, and floats compress little.
MAX_INFLATION = 20
#: The longest metadata member (bytes).
MAX_META_BYTES = 1 << 22


class ResultFileError(ValueError):
    """A result file's content contradicts itself (the message says how; :meth:`SimResult.load` adds the file)."""


def _first_line(exc) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def check_shapes(shapes: dict, params: HoistParams):
    """Refuse arrays whose shapes contradict each other or the model: ``t`` of N samples, ``l``, ``v``,
    ``a`` and ``constraint_residual`` of N, ``q`` and ``qd`` (N, n_q) with n_q the coordinates of
    ``params``' discretisation, ``multipliers`` (N, 4)."""
    missing = [name for name in ARRAY_NAMES if name not in shapes]
    if missing:
        raise ResultFileError(f"missing array(s) {', '.join(missing)}")
    t = shapes["t"]
    if len(t) != 1 or t[0] < 1:
        raise ResultFileError(f"t has shape {t}: expected (N,) with N >= 1")
    N, n_q = t[0], discretisation_for(params)[2].size
    expected = {"l": (N,), "v": (N,), "a": (N,), "constraint_residual": (N,), "q": (N, n_q), "qd": (N, n_q),
                "multipliers": (N, len(MULTIPLIERS))}
    for name, shape in expected.items():
        if tuple(shapes[name]) != shape:
            raise ResultFileError(f"{name} has shape {tuple(shapes[name])}, expected {shape} (N = {N} samples, "
                                  f"n_q = {n_q} coordinates of the model n = {params.n}, basis {params.basis!r})")


def read_npz_result(path: Path):
    """({name: array}, metadata) of a result ``.npz``: every member's declared shape and type read
    from its header and checked (:func:`check_shapes`, the sizes against the file's) before any
    array is read."""
    with zipfile.ZipFile(path) as zf:
        headers, meta = npz_headers(zf, path, ARRAY_NAMES)
        check_shapes({name: headers[name][0] for name in ARRAY_NAMES}, params_from_meta(meta))
        arrays = {name: np.load(zf.open(name + ".npy"), allow_pickle=False) for name in ARRAY_NAMES}
    return arrays, meta


def npz_headers(zf: zipfile.ZipFile, path: Path, names) -> tuple:
    """({name: (shape, dtype)} of the float64 arrays ``names``, the metadata) of an open ``.npz`` whose
    members are those arrays and ``meta`` (one JSON text), read from the headers alone and checked
    before any array is read: every member present, of its type, and of a size the file can hold
    (at most :data:`MAX_INFLATION` times the file's size in all, each no more than its own bytes).
    Raises :class:`ResultFileError`."""
    budget = MAX_INFLATION * path.stat().st_size + (1 << 20)
    infos = {info.filename: info for info in zf.infolist()}
    if sum(info.file_size for info in infos.values()) > budget:
        raise ResultFileError(f"its members declare {sum(i.file_size for i in infos.values())} bytes, far more "
                              "than the file holds")
    headers = {}
    for name in tuple(names) + ("meta",):
        info = infos.get(name + ".npy")
        if info is None:
            raise ResultFileError(f"missing array {name}")
        with zf.open(info) as fh:
            shape, dtype = _npy_header(fh)
        size = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if size > info.file_size:
            raise ResultFileError(f"{name} declares shape {shape}, more than its {info.file_size} bytes")
        headers[name] = (shape, dtype)
    if headers["meta"][0] != () or headers["meta"][1].kind != "U" or infos["meta.npy"].file_size > MAX_META_BYTES:
        raise ResultFileError("its metadata is not one text")
    for name in names:
        if headers[name][1] != np.float64:
            raise ResultFileError(f"{name} is of type {headers[name][1]}, expected float64")
    meta = json.loads(str(np.load(zf.open(infos["meta.npy"]), allow_pickle=False)))
    headers.pop("meta")
    return headers, meta


def params_from_meta(meta) -> HoistParams:
    if not isinstance(meta, dict) or "params" not in meta:
        raise ResultFileError("the metadata lacks params")
    try:
        return params_from_dict(meta["params"])
    except (ParameterError, TypeError) as exc:
        raise ResultFileError(f"its model is not valid: {_first_line(exc)}") from None


def _npy_header(fh):
    """(shape, dtype) of the ``.npy`` stream ``fh``, its header alone read."""
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
    elif version in ((2, 0), (3, 0)):
        shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
    else:
        raise ResultFileError(f"unknown .npy version {version}")
    return tuple(shape), np.dtype(dtype)


def read_csv_result(path: Path):
    """({name: array}, metadata) of a result ``.csv`` (:meth:`SimResult.save`)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    if len(lines) < 3 or not lines[-1].startswith(CSV_META_PREFIX):
        raise ResultFileError("no header, rows and metadata line")
    meta = json.loads(lines[-1][len(CSV_META_PREFIX):])
    params = params_from_meta(meta)
    header = lines[0].split(",")
    n_q = discretisation_for(params)[2].size
    names = [name for name, _, _ in SERIES]
    wanted = names + [f"q{i}" for i in range(n_q)] + [f"qd{i}" for i in range(n_q)]
    if header != wanted:
        raise ResultFileError(f"its {len(header)} columns are not the {len(wanted)} of the model in its metadata "
                              f"(n = {params.n}, basis {params.basis!r}: {n_q} coordinates)")
    table = np.loadtxt(lines[1:-1], delimiter=",", ndmin=2)
    if table.shape[1] != len(header):
        raise ResultFileError(f"rows of {table.shape[1]} values under {len(header)} columns")
    col = {name: table[:, i] for i, name in enumerate(header)}
    q = table[:, len(names):len(names) + n_q]
    qd = table[:, len(names) + n_q:]
    mult = np.column_stack([col[name] for name, _, _ in MULTIPLIERS])
    arrays = dict(t=col["t"], l=col["l"], v=col["v"], a=col["a"], q=q, qd=qd, multipliers=mult,
                  constraint_residual=col["constraint_residual"])
    return arrays, meta


def jsonable(obj):
    """``obj`` with numpy scalars and arrays as Python numbers and lists, dict keys as strings (for JSON)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj
