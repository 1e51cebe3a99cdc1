"""Simulation results: time series, field reconstruction, saving and loading."""

from __future__ import annotations

import csv
import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .model import MULTIPLIERS, CoordinateLayout, discretisation_for
from .modes import Basis, SleeveShape
from .params import HoistParams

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

    def series(self, name) -> np.ndarray:
        """A named time series of :data:`SERIES`."""
        for i, (mname, _, _) in enumerate(MULTIPLIERS):
            if name == mname:
                return self.multipliers[:, i]
        if name in {s[0] for s in SERIES}:
            return np.asarray(getattr(self, name))
        raise KeyError(f"unknown series {name!r}; known: {', '.join(s[0] for s in SERIES)}")

    def field(self, name: str, x) -> np.ndarray:
        """A displacement field at points x in [0, 1]: array (len(t), len(x)).

        ``"u"`` (m) and ``"theta"`` (rad) of the hoisting cable at xi = x/l(t);
        ``"y1"``, ``"y2"`` (m) of the guiding cables at eta = x/L, including the static-correction
        shape (:class:`~hoist_ocp.modes.SleeveShape`) where the model has one.
        """
        x = np.atleast_1d(np.asarray(x, dtype=float))
        if np.any((x < 0) | (x > 1)):
            raise ValueError("field: points must lie in [0, 1]")
        if name in ("u", "theta"):
            return self._block(name) @ self.cable_basis.values(x).T
        if name not in ("y1", "y2"):
            raise ValueError(f"field {name!r}: allowed values are 'u', 'theta', 'y1', 'y2'")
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
        """Save to ``.npz`` (everything, reloadable by :meth:`load`) or ``.csv`` (the time series).

        The file is written to a temporary name and renamed, so no half-written file is left.
        """
        path = Path(path)
        if path.suffix == ".csv":
            atomic_write(path, self._write_csv, mode="w")
        elif path.suffix == ".npz":
            atomic_write(path, self._write_npz)
        else:
            raise ValueError(f"output {str(path)!r}: the suffix must be .npz or .csv")

    def _write_npz(self, fh):
        arrays = {name: self.series(name) for name, _, _ in SERIES}
        arrays.update(q=self.q, qd=self.qd, multipliers=self.multipliers,
                      meta=np.array(json.dumps({"params": self.params.as_dict(), "method": self.method,
                                                "stats": _jsonable(self.stats),
                                                "units": {n: u for n, u, _ in SERIES}})))
        np.savez_compressed(fh, **arrays)

    def _write_csv(self, fh):
        names = [name for name, _, _ in SERIES]
        out = csv.writer(fh)
        out.writerow(names)  # bare names, so the columns match the Python API; units: SERIES
        columns = np.column_stack([self.series(name) for name in names])
        out.writerows(columns.tolist())

    @classmethod
    def load(cls, path) -> "SimResult":
        """Load a result saved as ``.npz``."""
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            return cls(t=data["t"], l=data["l"], v=data["v"], a=data["a"], q=data["q"], qd=data["qd"],
                       multipliers=data["multipliers"], constraint_residual=data["constraint_residual"],
                       params=HoistParams(**meta["params"]), method=meta["method"], stats=meta["stats"])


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


def atomic_write(path, writer, mode="wb"):
    """Call ``writer(fileobj)`` on a temporary file beside ``path``, then rename it to ``path``."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise FileNotFoundError(f"output directory {str(directory)!r} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, mode, **({"newline": ""} if "b" not in mode else {})) as fh:
            writer(fh)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
