"""Scenarios: named sets of model-field overrides, the hoist as it may really be (another payload,
a worn swivel, a sheave turning at another speed), for evaluating and planning a profile robustly.

A scenario is written on the command line as ``KEY=VALUE[,KEY=VALUE...]`` (``m=1500,lam=0.25``) and
in a scenario file (TOML, named like a model: ``paper_scenarios`` is ``models/paper_scenarios.toml``)
as one ``[[scenario]]`` table each::

    description = "why these"
    [[scenario]]
    name = "design point"          # optional; default: the overrides themselves
    [[scenario]]
    name = "heavy bucket"
    m = 3000.0

The trip (``l0``, ``l_end``) belongs to the profile, not to a scenario, and the discretisation
(``n``, ``n_guide``, ``basis``, ``guide_basis``) to the model the scenarios are evaluated on: both are
refused in a scenario.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .params import FIELDS, MODELS_DIR, ParameterError, coerce, read_toml

#: Fields a scenario may not override, and why.
FIXED_FIELDS = {"l0": "the trip belongs to the profile", "l_end": "the trip belongs to the profile",
                "n": "the discretisation belongs to the model", "n_guide": "the discretisation belongs to the model",
                "basis": "the discretisation belongs to the model",
                "guide_basis": "the discretisation belongs to the model"}
#: A scenario file's name ends with this (``paper_scenarios.toml``), which keeps it out of the models.
SCENARIO_SUFFIX = "_scenarios"
#: The most scenarios of one evaluation or robust problem.
MAX_SCENARIOS = 64


class ScenarioError(ParameterError):
    """A scenario or scenario file is not usable; the message names the scenario and the field."""


@dataclass(frozen=True)
class Scenario:
    """A name and the model fields it overrides, ``((field, value), ...)`` in a fixed order."""

    name: str
    overrides: tuple = ()

    def apply(self, p):
        """The model ``p`` with this scenario's fields (validated: a value out of range names the scenario)."""
        try:
            return p.replace(**dict(self.overrides))
        except ParameterError as exc:
            raise ScenarioError(f"scenario {self.name!r}: {exc}") from None

    @property
    def label(self) -> str:
        """The overrides as ``KEY=VALUE,...`` ("nominal" for none)."""
        return ",".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.overrides) or "nominal"


def make_scenario(overrides: dict, name: str | None = None, where: str = "scenario") -> Scenario:
    """A :class:`Scenario` from field overrides, each checked (known, allowed, of the field's type)."""
    checked = {}
    for key, value in overrides.items():
        if key not in FIELDS:
            raise ScenarioError(f"{where}: unknown model field {key!r}")
        if key in FIXED_FIELDS:
            raise ScenarioError(f"{where}: {key} cannot vary between scenarios ({FIXED_FIELDS[key]})")
        try:
            checked[key] = coerce(key, value)
        except ParameterError as exc:
            raise ScenarioError(f"{where}: {exc}") from None
    scenario = Scenario(name="", overrides=tuple(sorted(checked.items())))
    return Scenario(name=name if name else scenario.label, overrides=scenario.overrides)


def parse_scenario(text: str) -> Scenario:
    """``KEY=VALUE[,KEY=VALUE...]`` -> :class:`Scenario` (an empty text is the nominal model)."""
    overrides = {}
    for item in (s.strip() for s in str(text).split(",")):
        if not item:
            continue
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key or not value.strip():
            raise ScenarioError(f"scenario {text!r}: {item!r} is not KEY=VALUE")
        if key in overrides:
            raise ScenarioError(f"scenario {text!r}: {key} given twice")
        overrides[key] = value.strip()
    return make_scenario(overrides, where=f"scenario {text!r}")


def scenario_path(name_or_path) -> Path:
    """A scenario-set name (``paper_scenarios``) in ``models/``, or a path to a TOML file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ScenarioError(f"scenario file {str(p)!r} does not exist")
        return p
    candidate = MODELS_DIR / f"{name_or_path}.toml"
    if str(name_or_path).endswith(SCENARIO_SUFFIX) and candidate.is_file():
        return candidate
    known = sorted(x.stem for x in MODELS_DIR.glob(f"*{SCENARIO_SUFFIX}.toml"))
    raise ScenarioError(f"unknown scenario set {str(name_or_path)!r}; known: {', '.join(known)} "
                        "(or a path to a .toml file)")


def load_scenarios(name_or_path) -> list:
    """The scenarios of a scenario file (see the module docstring), in file order."""
    path = scenario_path(name_or_path)
    data = read_toml(path, "scenario file", ScenarioError)
    extra = sorted(set(data) - {"description", "scenario"})
    if extra:
        raise ScenarioError(f"scenario file {str(path)!r}: unknown top-level key {extra[0]!r} "
                            "(allowed: description, [[scenario]] tables)")
    tables = data.get("scenario", [])
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise ScenarioError(f"scenario file {str(path)!r}: needs one or more [[scenario]] tables")
    scenarios = []
    for k, table in enumerate(tables, 1):
        table = dict(table)
        name = table.pop("name", None)
        if name is not None and (not isinstance(name, str) or not name.strip()):
            raise ScenarioError(f"scenario file {str(path)!r}, scenario {k}: name must be a non-empty string")
        scenarios.append(make_scenario(table, name, where=f"scenario file {str(path)!r}, scenario {name or k}"))
    return check_scenarios(scenarios)


def check_scenarios(scenarios) -> list:
    """At least one, at most :data:`MAX_SCENARIOS`, the names distinct."""
    scenarios = list(scenarios)
    if not scenarios:
        raise ScenarioError("no scenarios given")
    if len(scenarios) > MAX_SCENARIOS:
        raise ScenarioError(f"{len(scenarios)} scenarios: at most {MAX_SCENARIOS}")
    names = [s.name for s in scenarios]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ScenarioError(f"scenario name {twice[0]!r} given twice")
    return scenarios
