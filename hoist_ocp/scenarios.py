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
refused in a scenario, as are the measurement's settings (``t_end``, ``dt_out``): a scenario changes
the hoist, not how its answer is sampled.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from .params import (FIELDS, MODELS_DIR, HoistParams, ParameterError, check_type, coerce, inert_fields, read_toml,
                     warn_inert)

#: Fields a scenario may not override, and why.
FIXED_FIELDS = {"l0": "the trip belongs to the profile", "l_end": "the trip belongs to the profile",
                "n": "the discretisation belongs to the model", "n_guide": "the discretisation belongs to the model",
                "basis": "the discretisation belongs to the model",
                "guide_basis": "the discretisation belongs to the model",
                "t_end": "a scenario changes the hoist, not the measurement",
                "dt_out": "a scenario changes the hoist, not the measurement"}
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
        check_type(p, HoistParams, "p", "a HoistParams (hoist_ocp.load_model)")
        try:
            return p.replace(**dict(self.overrides))
        except ParameterError as exc:
            raise ScenarioError(f"scenario {self.name!r}: {exc}") from None

    @property
    def label(self) -> str:
        """The overrides as ``KEY=VALUE,...`` ("nominal" for none), each value written so that it reads
        back to itself (two scenarios apart in any digit have different labels)."""
        return ",".join(f"{k}={exact_text(v)}" for k, v in self.overrides) or "nominal"


def exact_text(value) -> str:
    """``value`` as short text that reads back to the same value: ``%g`` where that is exact, else repr."""
    if isinstance(value, float):
        short = f"{value:g}"
        return short if float(short) == value else repr(value)
    return str(value)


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
    check_type(text, str, "text", "a scenario as text KEY=VALUE[,KEY=VALUE...]")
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
    if not str(name_or_path).strip():
        raise ScenarioError("scenario set '': give a name in models/ (e.g. paper_scenarios) or a .toml file")
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise ScenarioError(f"scenario file {str(p)!r} does not exist")
        if not p.is_file():
            raise ScenarioError(f"scenario file {str(p)!r} is not a regular file")
        return p
    candidate = MODELS_DIR / f"{name_or_path}.toml"
    if str(name_or_path).endswith(SCENARIO_SUFFIX) and candidate.is_file():
        return candidate
    known = sorted(x.stem for x in MODELS_DIR.glob(f"*{SCENARIO_SUFFIX}.toml"))
    raise ScenarioError(f"unknown scenario set {str(name_or_path)!r}; known: {', '.join(known)} "
                        "(or a path to a .toml file)")


def load_scenarios(name_or_path) -> list:
    """The scenarios of a scenario file (see the module docstring), in file order."""
    check_type(name_or_path, (str, os.PathLike), "name_or_path", "a scenario-set name or the path of a .toml file")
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
    """A list or tuple of :class:`Scenario`: at least one, at most :data:`MAX_SCENARIOS`, the names distinct."""
    check_type(scenarios, (list, tuple), "scenarios", "a list of Scenario (hoist_ocp.load_scenarios, parse_scenario)")
    for k, s in enumerate(scenarios):
        check_type(s, Scenario, f"scenarios[{k}]", "a Scenario (hoist_ocp.parse_scenario)")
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


def check_against(p, scenarios) -> list:
    """Every scenario applied to ``p`` (a value out of range names its scenario), in order; one
    :class:`~hoist_ocp.params.InertFieldWarning` per field that a scenario changes without effect
    on its model (a sheave's phase under the fixed excitation)."""
    models, inert = [], {}
    for s in scenarios:
        ps = s.apply(p)
        models.append(ps)
        for name, _ in s.overrides:
            if name in inert_fields(ps):
                inert.setdefault(name, ps)
    for name, ps in inert.items():
        warn_inert(ps, [name], "scenarios: ")
    return models
