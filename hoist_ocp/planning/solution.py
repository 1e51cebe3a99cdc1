"""The planner's result: the optimized profile with the internal model's predictions, its table and
CSV file, the whole solution saved and reloaded (``.npz``), and the metrics it predicts."""

from __future__ import annotations

import dataclasses
import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..model.hoist import discretisation_for
from ..outputs import atomic_write
from ..params import HoistParams, ParameterError, check_type, params_from_dict
from ..profiles import Profile, ProfileError
from ..simulation.results import ResultFileError, jsonable, npz_headers
from .problem import OcpOptions, hold_intervals, internal_model_params

#: The ``format`` of a saved solution's metadata.
SOLUTION_FORMAT = "hoist-ocp solution"
#: A scenario's primal values as a warm start takes them (:func:`solution_shapes` gives their shapes).
VALUE_NAMES = ("x_nodes", "x_coll", "x_hold", "x_coll_hold", "l", "v", "a", "j")
#: The predicted series at the interval ends, and over the hold.
PREDICTED_NAMES = ("t", "l", "v", "a", "jerk", "u1", "theta1", "theta_end", "u1_qs")
HOLD_NAMES = ("t", "u1", "theta1", "theta_end", "u1_qs")


@dataclass
class OcpSolution:
    """Result of :func:`optimize_profile` (and of every plan, :func:`hoist_ocp.planning.planner.plan`).

    ``profile`` is usable by :func:`hoist_ocp.simulate`; ``predicted`` holds the internal model's
    time series at the interval boundaries (t, l, v, a, jerk, u1, theta1, theta_end, u1_qs);
    ``stats`` the solver's status, iterations and wall time. A robust solution
    (:func:`hoist_ocp.planning.robust.optimize_robust`) has ``predicted`` for its first scenario and
    ``scenarios`` {name: predicted} for all; ``params`` is then the model the scenarios modify.
    """

    profile: Profile
    predicted: dict
    stats: dict
    options: OcpOptions
    params: HoistParams = field(repr=False)
    scenarios: dict | None = None
    #: the NLP's solution as a warm start takes it (``values`` the first scenario's, unscaled;
    #: ``scenario_values`` every scenario's; ``lam_g`` the multipliers)
    iterate: dict | None = field(default=None, repr=False)


def profile_table(profile: Profile, dt: float = 0.01) -> np.ndarray:
    """Samples (t, l, v, a, jerk) of a profile every ``dt`` seconds and at every breakpoint."""
    t = np.union1d(np.arange(0.0, profile.arrival, dt), profile.breaks)
    t = t[np.concatenate([[True], np.diff(t) > 1e-9])]  # a breakpoint on a sample time up to round-off
    l, v, a, jerk = profile.evaluate(t)  # the jerk of the piece each sample starts ...
    jerk[t >= profile.arrival] = 0.0      # ... and at arrival, at rest
    return np.column_stack([t, l, v, a, jerk])


def profile_csv_writer(profile: Profile, dt: float = 0.01):
    """A writer of :func:`write_profile_csv`'s table to an open text file."""
    table = profile_table(profile, dt)
    return lambda fh: np.savetxt(fh, table, delimiter=",", header="t,l,v,a,jerk", comments="", fmt="%.12g")


def write_profile_csv(path, profile: Profile, dt: float = 0.01):
    """CSV with columns t, l, v, a, jerk (s, m, m/s, m/s^2, m/s^3); ``hoist-ocp simulate --profile`` reads it."""
    atomic_write(path, profile_csv_writer(profile, dt), mode="w")


def predicted_metrics(solution: OcpSolution) -> dict:
    """The metrics the optimizer's internal model predicts (over [0, T], at the interval nodes).

    Residuals: the values at arrival, or the maxima over the hold when the NLP has one
    (``hold`` > 0), which still ends before the metrics' 7 s. The guide force is not predicted.
    """
    pr = solution.predicted
    dyn = np.abs(pr["u1"] - pr["u1_qs"])
    hold = pr.get("hold")
    res_u = np.abs(hold["u1"] - hold["u1_qs"]).max() if hold else 0.0
    res_th = np.abs(hold["theta1"]).max() if hold else 0.0
    return {"peak_theta1": float(np.abs(pr["theta1"]).max()), "peak_theta_end": float(np.abs(pr["theta_end"]).max()),
            "peak_u1_dyn": float(dyn.max()), "residual_u1": float(max(dyn[-1], res_u)),
            "residual_theta1": float(max(abs(pr["theta1"][-1]), res_th)), "peak_guide_force": float("nan"),
            "transit_time": float(pr["t"][-1])}


def solution_writer(solution: OcpSolution):
    """A writer of the whole solution as ``.npz`` to an open binary file (read back by
    :func:`read_solution`): the profile, every scenario's predictions and primal values, the
    multipliers, and as JSON the model, the options, the statistics and the scenarios' names."""
    iterate = solution.iterate or {}
    predictions = list((solution.scenarios or {"": solution.predicted}).values())
    values = iterate.get("scenario_values") or ([iterate["values"]] if iterate.get("values") else [])
    arrays = {"breaks": solution.profile.breaks, "coeffs": solution.profile.coeffs,
              "lam_g": np.asarray(iterate.get("lam_g", np.zeros(0)), dtype=float)}
    for k, predicted in enumerate(predictions):
        arrays.update({f"p{k}_{name}": predicted[name] for name in PREDICTED_NAMES})
        arrays.update({f"p{k}_hold_{name}": predicted["hold"][name] for name in HOLD_NAMES if "hold" in predicted})
    for k, v in enumerate(values):
        arrays.update({f"s{k}_{name}": v[name] for name in VALUE_NAMES})
    meta = {"format": SOLUTION_FORMAT, "params": solution.params.as_dict(),
            "options": dataclasses.asdict(solution.options), "stats": jsonable(solution.stats),
            "scenarios": list(solution.scenarios) if solution.scenarios is not None else None,
            "predictions": len(predictions), "values": len(values), "profile_name": solution.profile.name}
    arrays = {name: np.asarray(a, dtype=float) for name, a in arrays.items()}
    return lambda fh: np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)


def write_solution(path, solution: OcpSolution):
    """Save ``solution`` as ``.npz`` (:func:`solution_writer`); :func:`read_solution` reloads it."""
    atomic_write(path, solution_writer(solution), mode="wb")


def read_solution(path) -> OcpSolution:
    """The :class:`OcpSolution` saved by :func:`write_solution`: a warm start from it starts from its
    primal-dual point. ValueError in one line, naming the file, when it is not such a solution (not
    an archive, members missing or of other shapes than its model and options give, an invalid
    model or options); every member's declared size is checked before it is read."""
    check_type(path, (str, os.PathLike), "path", "the path of a solution .npz file")
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"solution file {str(path)!r} does not exist or is not a file")
    try:
        with zipfile.ZipFile(path) as zf:
            return solution_from_archive(zf, path)
    except (ResultFileError, ProfileError, ParameterError) as exc:
        raise ValueError(f"solution file {str(path)!r} is not a solution saved by hoist_ocp: {exc}") from None
    except MemoryError:
        raise
    except Exception as exc:  # whatever a damaged file makes zipfile, numpy, json or the options raise
        text = str(exc).strip().splitlines()
        detail = f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__
        raise ValueError(f"solution file {str(path)!r} is not a solution saved by hoist_ocp: {detail}") from None


def solution_from_archive(zf: zipfile.ZipFile, path: Path) -> OcpSolution:
    """:func:`read_solution` on an open archive (raises :class:`ResultFileError` and the model's and
    options' own errors)."""
    _, meta = npz_headers(zf, path, ())
    if not isinstance(meta, dict) or meta.get("format") != SOLUTION_FORMAT:
        raise ResultFileError(f"its metadata is not of the format {SOLUTION_FORMAT!r}")
    p, opt = params_from_dict(meta["params"]), OcpOptions(**meta["options"])
    counts = int(meta["predictions"]), int(meta["values"])
    if not 1 <= counts[0] <= 1000 or not 0 <= counts[1] <= counts[0]:
        raise ResultFileError(f"{counts[0]} predictions and {counts[1]} primal values: not a solution's counts")
    expected = solution_shapes(p, opt, *counts)
    headers, _ = npz_headers(zf, path, tuple(expected) + ("breaks", "coeffs", "lam_g"))
    for name, shape in expected.items():
        if headers[name][0] != shape:
            raise ResultFileError(f"{name} has shape {headers[name][0]}, expected {shape} (the options' grid)")
    arrays = {name: np.load(zf.open(name + ".npy"), allow_pickle=False) for name in headers}
    profile = Profile(arrays["breaks"], arrays["coeffs"], str(meta.get("profile_name", "optimized")))
    predictions = [{**{n: arrays[f"p{k}_{n}"] for n in PREDICTED_NAMES},
                    **({"hold": {n: arrays[f"p{k}_hold_{n}"] for n in HOLD_NAMES}} if hold_intervals(opt) else {})}
                   for k in range(counts[0])]
    values = [{n: arrays[f"s{k}_{n}"] for n in VALUE_NAMES} for k in range(counts[1])]
    names = meta.get("scenarios")
    if names is not None and len(names) != counts[0]:
        raise ResultFileError(f"{len(names)} scenario names for {counts[0]} predictions")
    iterate = {"values": values[0], "scenario_values": values, "lam_g": arrays["lam_g"]} if values else None
    return OcpSolution(profile=profile, predicted=predictions[0], stats=meta.get("stats") or {}, options=opt,
                       params=p, scenarios=dict(zip(names, predictions)) if names is not None else None,
                       iterate=iterate)


def solution_shapes(p: HoistParams, opt: OcpOptions, predictions: int, values: int) -> dict:
    """{member: shape} of a saved solution's predictions and primal values on the grid of ``opt``
    (N intervals, degree d, Nh hold intervals) for the internal model of ``p`` (Ni coordinates)."""
    N, d, Nh = opt.intervals, opt.degree, hold_intervals(opt)
    Ni = discretisation_for(internal_model_params(p, opt))[2].size - 4  # less the four constraints
    value_shapes = {"x_nodes": (2 * Ni, N + 1), "x_coll": (d, Ni, N), "x_hold": (2 * Ni, Nh),
                    "x_coll_hold": (d, Ni, Nh), "l": (N + 1,), "v": (N + 1,), "a": (N + 1,), "j": (N,)}
    shapes = {}
    for k in range(predictions):
        shapes.update({f"p{k}_{n}": (N + 1,) for n in PREDICTED_NAMES})
        shapes.update({f"p{k}_hold_{n}": (Nh,) for n in HOLD_NAMES} if Nh else {})
    for k in range(values):
        shapes.update({f"s{k}_{n}": shape for n, shape in value_shapes.items()})
    return shapes
