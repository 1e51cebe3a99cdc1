"""How fragile is a profile? Its metrics over scenarios, each against that scenario's own trapezoid.

For every scenario (:mod:`hoist_ocp.scenarios`: model-field overrides) the profile, the trapezoid and
the S-curve of the same trip are simulated on the scenario's model (the converged default model
unless told otherwise) and measured by one function (:func:`.metrics.profile_metrics`). Each metric
is given absolute and as a percentage of the same scenario's trapezoid; the worst case over the
scenarios is the largest percentage (the smallest value for :data:`HIGHER_IS_BETTER` metrics).
The scenarios run in this process, on local processes or on a dask cluster
(:func:`hoist_ocp.parallel.run_tasks`).
"""

from __future__ import annotations

import csv
import io
import json
import math
import time
from dataclasses import dataclass

from ..params import HoistParams, check_type
from ..parallel import check_workers, run_tasks
from ..profiles import SCURVE_JERK, Profile, scurve_profile, trapezoid_profile
from ..scenarios import Scenario, check_against, check_scenarios, make_scenario
from .metrics import AFTER_ARRIVAL, METRICS, verify
from .problem import minimum_duration
from ..simulation.core import METHODS, check_run

#: The profiles simulated in every scenario: the one evaluated and the two references.
LABELS = ("profile", "trapezoid", "scurve")
#: Metrics for which larger is better (their worst case is the smallest value).
HIGHER_IS_BETTER = ("min_rope_force", "min_sheave_force")
#: The metrics a robust profile is judged by (as % of the trapezoid): torsion, bounce, residuals.
TARGET_METRICS = ("peak_theta1", "peak_theta_end", "peak_u1_dyn", "residual_u1", "residual_theta1")
#: Metrics that are the same for every profile of one trip, or carry no comparison.
NOT_COMPARED = ("transit_time",)
#: First line of an evaluation CSV: ``# hoist-ocp evaluation {json}`` (the scenarios and options).
HEADER_PREFIX = "# hoist-ocp evaluation "


def reference_profiles(p, profile, comparison_jerk: float = SCURVE_JERK) -> dict:
    """{label: Profile} of :data:`LABELS` for the trip of ``profile`` (its own start and end
    lengths, whatever the model's l0 and l_end) on the model ``p``: the trapezoid (time-optimal for
    v_max, a_max) and the S-curve of jerk ``comparison_jerk`` (m/s^3) lasting as long as ``profile``, or its
    shortest if that is longer."""
    arrival = float(profile.arrival)
    trip = {"l0": profile.l_start, "l_end": profile.l_final}
    if all(abs(trip[k] - getattr(p, k)) <= 1e-9 * max(1.0, abs(getattr(p, k))) for k in trip):
        trip = {"l0": p.l0, "l_end": p.l_end}  # the model's own trip, to the last digit
    s_time = max(arrival, minimum_duration(p, comparison_jerk, **trip))
    return {"profile": profile, "trapezoid": trapezoid_profile(p, **trip),
            "scurve": scurve_profile(p, comparison_jerk, duration=s_time, **trip)}


def evaluate_scenario(p, scenario: Scenario, profile, after: float, comparison_jerk: float, method: str,
                      compiled=None) -> dict:
    """{label: metrics} of the three profiles on ``scenario.apply(p)``, each simulated to its arrival +
    ``after`` s (:func:`.metrics.verify`). Module-level so that process pools and dask can run it."""
    ps = scenario.apply(p)
    started = time.perf_counter()
    runs = verify(ps, reference_profiles(ps, profile, comparison_jerk), after, method, compiled=compiled)
    out = {label: run["metrics"] for label, run in runs.items()}
    return {"scenario": scenario.name, "metrics": out, "wall_time": time.perf_counter() - started}


def table_cell(text: str) -> str:
    """``text`` as one cell of a markdown table: its ``|`` escaped, line breaks as spaces."""
    return " ".join(str(text).splitlines()).replace("|", "\\|")


def percent(value: float, reference: float) -> float:
    """100 value / reference (NaN when the reference is 0)."""
    return 100.0 * value / reference if reference else math.nan


@dataclass
class Evaluation:
    """The metrics of every profile in every scenario (``metrics[scenario name][label][metric]``)."""

    scenarios: list
    metrics: dict
    options: dict
    wall_time: float = math.nan

    def percent(self, scenario: str, label: str, metric: str) -> float:
        """``metric`` of ``label`` in ``scenario`` as % of that scenario's trapezoid."""
        m = self.metrics[scenario]
        return percent(m[label][metric], m["trapezoid"][metric])

    def worst(self, label: str = "profile") -> dict:
        """{metric: (value, scenario)}: the largest % of the trapezoid over the scenarios (for
        :data:`HIGHER_IS_BETTER` metrics, lower bounds such as the smallest rope force, the smallest
        absolute value: a margin is worst where it is least, whatever the trapezoid's there)."""
        out = {}
        for metric in METRICS:
            if metric in NOT_COMPARED:
                continue
            if metric in HIGHER_IS_BETTER:
                pairs = [(self.metrics[s.name][label][metric], s.name) for s in self.scenarios]
                out[metric] = min(pairs)
            else:
                pairs = [(self.percent(s.name, label, metric), s.name) for s in self.scenarios]
                finite = [x for x in pairs if math.isfinite(x[0])]
                out[metric] = max(finite) if finite else (math.nan, "")
        return out

    def worst_target(self, label: str = "profile") -> tuple:
        """(largest % of the trapezoid over :data:`TARGET_METRICS` and the scenarios, metric, scenario);
        the torsion metric that does not apply to a scenario's swivel (theta1 for lam = 0) is left out."""
        best = (-math.inf, "", "")
        for s in self.scenarios:
            for metric in self.target_metrics(s):
                value = self.percent(s.name, label, metric)
                if math.isfinite(value) and value > best[0]:
                    best = (value, metric, s.name)
        return best

    def target_metrics(self, scenario: Scenario) -> tuple:
        """:data:`TARGET_METRICS` that apply to the scenario's swivel: the free-spinning one (lam = 0)
        is judged by theta(l), the others by theta1."""
        lam = dict(scenario.overrides).get("lam", self.options.get("lam"))
        skip = ("peak_theta1", "residual_theta1") if lam == 0 else ("peak_theta_end",)
        return tuple(m for m in TARGET_METRICS if m not in skip)

    def columns(self) -> list:
        compared = [m for m in METRICS if m not in NOT_COMPARED]
        return ["scenario", "overrides", "profile"] + list(METRICS) + [f"{m}_pct" for m in compared]

    def rows(self) -> list:
        """One row per scenario and profile, then one ``worst case`` row per profile."""
        rows = []
        compared = [m for m in METRICS if m not in NOT_COMPARED]
        for s in self.scenarios:
            for label in LABELS:
                row = {"scenario": s.name, "overrides": s.label, "profile": label, **self.metrics[s.name][label]}
                row.update({f"{m}_pct": self.percent(s.name, label, m) for m in compared})
                rows.append(row)
        for label in LABELS:
            worst = self.worst(label)
            row = {"scenario": "worst case", "overrides": "", "profile": label}
            for m in METRICS:
                values = [self.metrics[s.name][label][m] for s in self.scenarios]
                row[m] = min(values) if m in HIGHER_IS_BETTER else max(values)
            # a lower bound's worst case is its smallest value: the row gives that scenario's percentage
            row.update({f"{m}_pct": (worst[m][0] if m not in HIGHER_IS_BETTER
                                     else self.percent(worst[m][1], label, m)) for m in compared})
            rows.append(row)
        return rows

    def csv_writer(self):
        """A writer of the table as CSV (first line :data:`HEADER_PREFIX` + the definition)."""
        def write(fh):
            definition = {"scenarios": [{"name": s.name, "overrides": dict(s.overrides)} for s in self.scenarios],
                          "options": self.options}
            fh.write(HEADER_PREFIX + json.dumps(definition) + "\n")
            writer = csv.DictWriter(fh, fieldnames=self.columns(), lineterminator="\n")
            writer.writeheader()
            for row in self.rows():
                writer.writerow({k: (f"{v:.10g}" if isinstance(v, float) else v) for k, v in row.items()})
        return write

    def markdown(self) -> str:
        """Per scenario, the profile's target metrics as % of the trapezoid (and the S-curve's), the worst case."""
        names = [m for m in TARGET_METRICS] + ["peak_sheave_force", "min_rope_force"]
        lines = ["| scenario | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
        for s in self.scenarios:
            cells = []
            for m in names:
                value = self.metrics[s.name]["profile"][m]
                if m in HIGHER_IS_BETTER or m == "peak_sheave_force":
                    cells.append(f"{value:.4g} N")
                elif m in self.target_metrics(s):
                    cells.append(f"{self.percent(s.name, 'profile', m):.1f} % "
                                 f"(S-curve {self.percent(s.name, 'scurve', m):.0f} %)")
                else:
                    cells.append("—")
            lines.append(f"| {table_cell(s.name)} | " + " | ".join(cells) + " |")
        value, metric, name = self.worst_target()
        force, where = self.worst()["min_rope_force"]
        lines += ["", f"Worst case of the profile: {value:.1f} % of the trapezoid ({metric}, scenario {name!r}); "
                  "percentages are of each scenario's own trapezoid (the S-curve's in brackets). "
                  f"Worst smallest rope force: {force:.4g} N ({where!r})."]
        return "\n".join(lines) + "\n"


def evaluate_profile(p, profile, scenarios=None, *, after: float = AFTER_ARRIVAL,
                     comparison_jerk: float = SCURVE_JERK, method: str = "fixed", workers: int = 1,
                     scheduler=None, progress=None, compiled: bool | None = None) -> Evaluation:
    """Simulate ``profile``, the trapezoid and the S-curve in every scenario and measure them.

    Parameters
    ----------
    p : HoistParams
        The model the scenarios modify (the converged default model for a fair judgement).
    profile : Profile
        The profile evaluated; the trapezoid and the S-curve it is compared with make the same trip
        (its own start and end lengths).
    scenarios : list of Scenario, optional
        Default: the nominal model alone.
    after : float
        Seconds simulated after each profile's arrival (the residual vibration), the excitation continuing.
    comparison_jerk : float
        Jerk of the comparison S-curve (m/s^3; the S-curve's own jerk limit, not the optimizer's).
    workers, scheduler
        As for sweeps: local processes, or a dask scheduler's address.
    progress : callable, optional
        ``progress(done, total, record)`` after each scenario (the one progress signature of the
        package: ``record`` the scenario's result, with its ``"scenario"`` name and ``"wall_time"`` in s).
    compiled : bool, optional
        As for :func:`hoist_ocp.simulate` (None: automatic).
    """
    scenarios = check_evaluation(p, profile, scenarios, after=after, comparison_jerk=comparison_jerk, method=method, workers=workers,
                                 scheduler=scheduler)
    started = time.perf_counter()
    stream, _ = run_tasks(evaluate_scenario, [(p, s, profile, float(after), float(comparison_jerk), method, compiled)
                                              for s in scenarios], workers, scheduler)
    metrics = {}
    for k, record in enumerate(stream, 1):
        metrics[record["scenario"]] = record["metrics"]
        if progress is not None:
            progress(k, len(scenarios), record)
    options = {"after": float(after), "comparison_jerk": float(comparison_jerk), "method": method, "lam": p.lam,
               "arrival": float(profile.arrival)}
    return Evaluation(scenarios=scenarios, metrics=metrics, options=options, wall_time=time.perf_counter() - started)


def check_evaluation(p, profile, scenarios=None, *, after: float = AFTER_ARRIVAL,
                     comparison_jerk: float = SCURVE_JERK, method: str = "fixed", workers: int = 1,
                     scheduler=None) -> list:
    """Everything :func:`evaluate_profile` refuses, checked before any simulation: the arguments'
    types, the scenarios (each applied to ``p``; a field without effect warned once), ``after``,
    ``comparison_jerk``, the method, the profile within every scenario's limits and the comparison
    profiles of its trip, the workers or the scheduler's address. Returns the scenarios (the nominal
    model alone for None)."""
    check_workers(workers, scheduler)
    check_type(p, HoistParams, "p", "a HoistParams (hoist_ocp.load_model)")
    check_type(profile, Profile, "profile", "a Profile (hoist_ocp.trapezoid_profile, profile_from_csv)")
    if scenarios is None:
        scenarios = [make_scenario({}, "nominal")]
    scenarios = check_scenarios(scenarios)
    if method not in METHODS:
        raise ValueError(f"method = {method!r}: allowed values are {', '.join(map(repr, METHODS))}")
    if isinstance(after, bool) or not (isinstance(after, (int, float)) and math.isfinite(after) and after >= 0):
        raise ValueError(f"after = {after!r} s: must be a finite number >= 0")
    if isinstance(comparison_jerk, bool) or not (isinstance(comparison_jerk, (int, float))
                                                 and math.isfinite(comparison_jerk) and comparison_jerk > 0):
        raise ValueError(f"comparison_jerk = {comparison_jerk!r} m/s^3: must be > 0")
    for ps in check_against(p, scenarios):  # each scenario's three runs within the limits of a simulation
        for prof in reference_profiles(ps, profile, float(comparison_jerk)).values():
            check_run(ps, prof, float(prof.arrival) + after, method=method)
    return scenarios


def read_evaluation(path) -> Evaluation:
    """An evaluation CSV written by :meth:`Evaluation.csv_writer`, back as an :class:`Evaluation`."""
    with open(path, encoding="utf-8") as fh:
        first = fh.readline()
        if not first.startswith(HEADER_PREFIX):
            raise ValueError(f"{path}: not a hoist-ocp evaluation (its first line is not {HEADER_PREFIX.strip()!r})")
        definition = json.loads(first[len(HEADER_PREFIX):])
        rows = list(csv.DictReader(io.StringIO(fh.read())))
    scenarios = [make_scenario(s["overrides"], s["name"]) for s in definition["scenarios"]]
    metrics = {s.name: {} for s in scenarios}
    for row in rows:
        if row["scenario"] in metrics:
            metrics[row["scenario"]][row["profile"]] = {m: float(row[m]) for m in METRICS}
    return Evaluation(scenarios=scenarios, metrics=metrics, options=definition["options"])
