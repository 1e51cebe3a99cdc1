"""Simulation results: time series, field reconstruction, saving and loading."""

from __future__ import annotations

import csv
import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..model.hoist import MULTIPLIERS, CoordinateLayout, discretisation_for
from ..model.forces import BUCKET_END_WARNING, FORCE_FIELDS, BucketEndWarning, rope_fields
from ..model.modes import Basis, SleeveShape
from ..excitation import excitation_at
from ..outputs import atomic_write
from ..params import HoistParams, params_from_dict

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
        """A field at points x in [0, 1]: array (len(t), len(x)).

        ``"u"`` (m) and ``"theta"`` (rad) of the hoisting cable at xi = x/l(t); ``"axial_force"``
        (N, with the static correction) and ``"torque"`` (N*m) of the hoisting cable at xi
        (:func:`hoist_ocp.model.forces.rope_fields`;
        a :class:`~hoist_ocp.model.forces.BucketEndWarning` when asked at xi = 1 of the paper
        basis, which cannot represent the strain there); ``"y1"``, ``"y2"`` (m) of the guiding
        cables at eta = x/L, including the static-correction shape
        (:class:`~hoist_ocp.model.modes.SleeveShape`) where the model has one.
        """
        x = np.atleast_1d(np.asarray(x, dtype=float))
        if np.any((x < 0) | (x > 1)):
            raise ValueError("field: points must lie in [0, 1]")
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
        return json.dumps({"params": self.params.as_dict(), "method": self.method, "stats": _jsonable(self.stats),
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

        Raises ValueError, naming the file, when it is not such a result."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"result file {str(path)!r} does not exist or is not a file")
        if path.suffix == ".csv":
            return cls._load_csv(path)
        try:
            with np.load(path, allow_pickle=False) as data:
                meta = json.loads(str(data["meta"]))
                return cls(t=data["t"], l=data["l"], v=data["v"], a=data["a"], q=data["q"], qd=data["qd"],
                           multipliers=data["multipliers"], constraint_residual=data["constraint_residual"],
                           params=params_from_dict(meta["params"]), method=meta["method"], stats=meta["stats"])
        except (ValueError, KeyError, OSError, TypeError, EOFError, AttributeError) as exc:
            raise ValueError(f"result file {str(path)!r} is not a result saved by hoist_ocp (.npz): "
                             f"{type(exc).__name__}") from None

    @classmethod
    def _load_csv(cls, path: Path) -> "SimResult":
        bad = f"result file {str(path)!r} is not a result saved by hoist_ocp (.csv)"
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
            meta = json.loads(lines[-1][len(CSV_META_PREFIX):]) if lines[-1].startswith(CSV_META_PREFIX) else None
            header = lines[0].split(",")
            if meta is None:
                raise ValueError("no metadata line")
            table = np.loadtxt(lines[1:-1], delimiter=",", ndmin=2)
            col = {name: table[:, i] for i, name in enumerate(header)}
            nq = sum(1 for h in header if h.startswith("q") and not h.startswith("qd"))
            q = np.column_stack([col[f"q{i}"] for i in range(nq)])
            qd = np.column_stack([col[f"qd{i}"] for i in range(nq)])
            mult = np.column_stack([col[name] for name, _, _ in MULTIPLIERS])
            return cls(t=col["t"], l=col["l"], v=col["v"], a=col["a"], q=q, qd=qd, multipliers=mult,
                       constraint_residual=col["constraint_residual"], params=params_from_dict(meta["params"]),
                       method=meta["method"], stats=meta["stats"])
        except (ValueError, KeyError, IndexError, TypeError, UnicodeDecodeError) as exc:
            raise ValueError(f"{bad}: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from None


#: The start of the last line of a result .csv, followed by the JSON metadata.
CSV_META_PREFIX = "# hoist-ocp result "


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj
