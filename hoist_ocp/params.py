"""Model parameters: a frozen, validated dataclass loaded from TOML.

Every field carries its SI unit and meaning in the dataclass metadata, so the
loader, the command line and the documentation all speak from one table.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import os
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

def _models_dir() -> Path:
    """The installed package data ``hoist_ocp.models`` (the tree's top-level ``models/``, shipped
    inside the wheel); in a source checkout or an editable install, that ``models/`` itself."""
    installed = Path(str(importlib.resources.files("hoist_ocp"))) / "models"
    return installed if installed.is_dir() else Path(__file__).resolve().parent.parent / "models"


#: Where the named models (``paper``, ``rigid_rail``, ...) live.
MODELS_DIR = _models_dir()

#: The shortest output step and simulated time span (s): the time grid merges points closer
#: than 1e-9 s, and nothing in a hoist's dynamics is resolved by steps below a microsecond.
MIN_STEP = 1e-6

BASES = ("paper", "enriched", "elements")
#: Guiding-cable trial functions; "auto" follows ``basis`` (paper -> sine, enriched -> sine+static).
GUIDE_BASES = ("auto", "sine", "sine+static")
#: Head-sheave excitation models (:mod:`hoist_ocp.excitation`): the paper's sinusoid in time, or a
#: turning sheave whose angle is the rope paid out over it.
EXCITATIONS = ("fixed", "sheave")
#: The hoisting rope's law (:mod:`hoist_ocp.model.rope`): the paper's linear rope, or one that cannot push.
ROPES = ("linear", "tension_only")
CHOICES = {"basis": BASES, "guide_basis": GUIDE_BASES, "excitation": EXCITATIONS, "rope": ROPES}


class ParameterError(ValueError):
    """A model parameter is missing, unknown or outside its allowed range."""


class InertFieldWarning(UserWarning):
    """A model field was given a value that has no effect in the model as given (a sheave's
    diameter under the fixed excitation, say): the answer is the same as without it."""


#: The largest static strain of the hoisting cable, (m + rho1 l) g / Q1 at the longer of l0, l_end:
#: steel wire ropes break at 1-2 % strain, and the model is linear in small strains.
MAX_STATIC_STRAIN = 0.05


#: The most trial functions per field (hoisting cable, guiding cables): the symbolic model's size
#: grows with n^2 and its construction time faster; n = 60 already takes minutes and gigabytes.
MAX_MODES = 60


def _f(unit, meaning, check="positive", upper=None):
    """A field: unit, meaning, the kind of check, and ``upper = (bound, why)`` for fields whose
    values beyond ``bound`` leave the range where the linear model means anything."""
    if upper is not None:
        meaning = f"{meaning} (at most {upper[0]:g} {unit}: {upper[1]})"
    return field(metadata={"unit": unit, "meaning": meaning, "check": check, "upper": upper})


@dataclass(frozen=True)
class HoistParams:
    """Physical and numerical parameters of the cable-guided hoist (SI units).

    The names follow the paper; see ``describe()`` for units and meanings.
    """

    rho1: float = _f("kg/m", "mass per unit length of the hoisting cable", upper=(1e3, "steel ropes weigh below 100 kg/m"))
    J1: float = _f("kg*m", "polar mass moment of inertia per unit length of the hoisting cable")
    Q1: float = _f("N", "axial stiffness of the hoisting cable")
    Q23: float = _f("N*m", "axial-torsional coupling stiffness (Q2 = Q3)", "nonnegative")
    Q4: float = _f("N*m^2", "torsional stiffness of the hoisting cable")
    m: float = _f("kg", "bucket mass", upper=(1e6, "a thousand tonnes, beyond any skip, bucket or cage"))
    J: float = _f("kg*m^2", "bucket moment of inertia about the shaft axis",
                  upper=(1e7, "a thousand tonnes at a 3 m radius, beyond any conveyance"))
    lam: float = _f("-", "swivel coefficient, theta1 = lam*theta(l): 0 free-spinning, 1 self-locking", "unit")
    l0: float = _f("m", "hoisting-cable length at t = 0")
    l_end: float = _f("m", "hoisting-cable length at arrival")
    v_max: float = _f("m/s", "maximum hoisting speed", upper=(40.0, "beyond any winder or elevator"))
    a_max: float = _f("m/s^2", "maximum hoisting acceleration")
    L: float = _f("m", "length of each guiding cable", upper=(1e4, "the deepest shafts are about 4 km"))
    rho2: float = _f("kg/m", "mass per unit length of a guiding cable", upper=(1e3, "steel ropes weigh below 100 kg/m"))
    Tb1: float = _f("N", "preload of guiding cable 1 at its lower end",
                    upper=(1e8, "beyond any rope's breaking force"))
    Tb2: float = _f("N", "preload of guiding cable 2 at its lower end",
                    upper=(1e8, "beyond any rope's breaking force"))
    a: float = _f("m", "distance from the hoisting cable to guiding cable 1 (not given in the paper)",
                  upper=(50.0, "a shaft is at most about 15 m across"))
    b: float = _f("m", "distance from the hoisting cable to guiding cable 2 (not given in the paper)",
                  upper=(50.0, "a shaft is at most about 15 m across"))
    e_amp: float = _f("m", "head-sheave excitation amplitude (both excitation models)", "nonnegative",
                      upper=(0.1, "an out-of-round sheave's millimetres; the model is linear in small displacements"))
    e_omega: float = _f("rad/s", "head-sheave excitation angular frequency, e(t) = e_amp*sin(e_omega*t) "
                                 "(excitation = 'fixed')", "nonnegative",
                        upper=(1e3, "a sheave's out-of-roundness excites at its turning frequency, a few hertz"))
    excitation: str = _f("-", "excitation model: 'fixed' (the paper's e = e_amp*sin(e_omega*t), at all times) or "
                              "'sheave' (a turning head sheave, e = e_amp*sin(2*(l(t) - l0)/sheave_diameter + "
                              "sheave_phase): frequency |v|/(pi*sheave_diameter), none at rest)", "excitation")
    sheave_diameter: float = _f("m", "head-sheave diameter D (excitation = 'sheave'; 0: not given)", "nonnegative")
    sheave_phase: float = _f("rad", "head-sheave angle at l = l0 (excitation = 'sheave')", "finite")
    g: float = _f("m/s^2", "gravitational acceleration", upper=(100.0, "ten times the Earth's"))
    n: int = _f("-", "number of trial functions per hoisting-cable field", "count",
                upper=(MAX_MODES, "the symbolic model's size grows as n^2"))
    t_end: float = _f("s", "simulated time")
    dt_out: float = _f("s", "output step (at least 1e-6 s)")
    basis: str = _f("-", "trial functions: 'paper' (Eq. 12 as printed), 'enriched' (static shape xi added "
                         "to u and theta) or 'elements' (n finite elements in xi: hat functions, for "
                         "rope = 'tension_only'); guides as guide_basis='auto' selects", "basis")
    n_guide: int = _f("-", "number of sine modes per guiding cable (0: same as n)", "count0",
                      upper=(MAX_MODES, "the symbolic model's size grows as n^2"))
    guide_basis: str = _f("-", "guiding-cable trial functions: 'sine' (Eq. 12), 'sine+static' (plus the exact "
                               "static deflection under the sleeve load, a tent with its kink at l/L), or 'auto' "
                               "(sine for basis='paper', sine+static otherwise)", "guide_basis")
    rayleigh_alpha: float = _f("1/s", "mass-proportional Rayleigh damping coefficient", "nonnegative")
    rayleigh_beta: float = _f("s", "stiffness-proportional Rayleigh damping coefficient", "nonnegative")
    rope_breaking_force: float = _f("N", "minimum breaking force of the hoisting rope, for the safety factor "
                                         "(0: not given)", "nonnegative")
    rope: str = _f("-", "hoisting-rope law: 'linear' (the paper's: the rope can push) or 'tension_only' (the "
                        "axial force is max(0, N): the rope goes slack and snaps taut again; methods 'fixed' and "
                        "'idas'; any basis, 'elements' representing a slack segment element by element)", "rope")

    def __post_init__(self):
        if self.excitation == "sheave" and not (isinstance(self.sheave_diameter, (int, float))
                                                and self.sheave_diameter > 0):
            raise ParameterError(f"sheave_diameter = {self.sheave_diameter!r} m: must be > 0 for excitation = "
                                 "'sheave' (the head sheave's diameter; 0.955 m turns at 2 Hz at 6 m/s)")
        for f in dataclasses.fields(self):
            _check_field(f, getattr(self, f.name))
        if not abs(self.Q23) < math.sqrt(self.Q1 * self.Q4):  # Q1 Q4 > Q23^2, without squaring a huge Q23
            raise ParameterError(
                f"Q23 = {self.Q23!r}: the coupled stiffness is not positive definite; "
                f"need Q1*Q4 > Q23**2, i.e. |Q23| < {math.sqrt(self.Q1 * self.Q4):.6g} N*m"
            )
        if self.a_max >= self.g:
            raise ParameterError(f"a_max = {self.a_max!r} m/s^2: must be below g = {self.g!r} m/s^2 (lowering at g "
                                 "or faster is free fall: the rope goes slack, outside the model)")
        if abs(self.sheave_phase) > 2 * math.pi:  # an angle: the same sheave, without the lost digits
            object.__setattr__(self, "sheave_phase", math.fmod(self.sheave_phase, 2 * math.pi))
        if self.dt_out < MIN_STEP:
            raise ParameterError(f"dt_out = {self.dt_out!r} s: must be >= {MIN_STEP:g} s")
        for name in ("l0", "l_end"):
            value = getattr(self, name)
            if not value < self.L:
                raise ParameterError(
                    f"{name} = {value!r} m: must lie in (0, L) = (0, {self.L!r}) m, "
                    "so that the bucket stays above the guide-cable anchor"
                )
        strain = (self.m + self.rho1 * max(self.l0, self.l_end)) * self.g / self.Q1
        if not strain <= MAX_STATIC_STRAIN:
            raise ParameterError(f"m = {self.m!r} kg, rho1 = {self.rho1!r} kg/m, g = {self.g!r} m/s^2, Q1 = {self.Q1!r} N: the "
                                 "static strain "
                                 f"(m + rho1 l) g / Q1 of the hoisting cable is {strain:.3g}, above "
                                 f"{MAX_STATIC_STRAIN:g} (steel ropes break at 1-2 %; the model is linear in small "
                                 "strains)")

    @property
    def guide_modes(self) -> int:
        """Number of sine modes per guiding cable."""
        return self.n_guide if self.n_guide > 0 else self.n

    @property
    def guide_static(self) -> bool:
        """Whether each guiding cable carries the static-correction (sleeve-load) shape."""
        if self.guide_basis == "auto":
            return self.basis != "paper"
        return self.guide_basis == "sine+static"

    def replace(self, **changes) -> "HoistParams":
        """A copy with some fields changed (validated again)."""
        unknown = set(changes) - set(FIELD_NAMES)
        if unknown:
            raise ParameterError(_unknown_message(sorted(unknown)[0]))
        return dataclasses.replace(self, **{k: coerce(k, v) for k, v in changes.items()})

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


FIELD_NAMES = tuple(f.name for f in dataclasses.fields(HoistParams))
FIELDS = {f.name: f for f in dataclasses.fields(HoistParams)}

#: Defaults for the optional fields; every other field must be given in the TOML file.
OPTIONAL_DEFAULTS = {"basis": "enriched", "guide_basis": "auto", "n_guide": 0,
                     "excitation": "fixed", "sheave_diameter": 0.0, "sheave_phase": 0.0,
                     "rayleigh_alpha": 0.0, "rayleigh_beta": 0.0, "rope_breaking_force": 0.0, "rope": "linear"}


def inert_fields(p: HoistParams) -> dict:
    """{field: why} of the fields whose value has no effect on the model ``p`` as given."""
    if p.excitation == "fixed":
        why = "has no effect with excitation = 'fixed' (set excitation = 'sheave' for a turning sheave)"
        return {"sheave_diameter": why, "sheave_phase": why}
    return {"e_omega": "has no effect with excitation = 'sheave' (its frequency is |v|/(pi*sheave_diameter))"}


def warn_inert(p: HoistParams, names, where: str = ""):
    """An :class:`InertFieldWarning`, one line per field, for each of ``names`` that has no effect on ``p``."""
    inert = inert_fields(p)
    for name in dict.fromkeys(names):  # each field once, in the order given
        if name in inert:
            warnings.warn(f"{where}{name} {inert[name]}", InertFieldWarning, stacklevel=2)


def params_from_dict(values: dict) -> HoistParams:
    """The parameters stored as a dict (:meth:`HoistParams.as_dict`), the optional fields a file
    written before they existed lacks taking their defaults (:data:`OPTIONAL_DEFAULTS`)."""
    return HoistParams(**{**OPTIONAL_DEFAULTS, **values})


def _unknown_message(key):
    return f"unknown model field {key!r}; known fields: {', '.join(FIELD_NAMES)}"


def coerce(name, value):
    """Convert a TOML or command-line value to the field's type, naming the field on failure."""
    f = FIELDS[name]
    check = f.metadata["check"]
    try:
        if check in ("count", "count0"):
            if isinstance(value, bool):
                raise TypeError
            if isinstance(value, str):
                value = value.strip()
                as_float = float(value)
            else:
                as_float = float(value)
            if as_float != int(as_float):
                raise ValueError
            return int(as_float)
        if check in CHOICES:
            return str(value)
        if isinstance(value, bool):
            raise TypeError
        return float(value)
    except (TypeError, ValueError, OverflowError):
        kind = "an integer" if check in ("count", "count0") else "a number"
        raise ParameterError(f"{name} = {value!r}: must be {kind}") from None


def _check_field(f, value):
    check = f.metadata["check"]
    name, unit = f.name, f.metadata["unit"]
    if check in CHOICES:
        if value not in CHOICES[check]:
            raise ParameterError(f"{name} = {value!r}: allowed values are {', '.join(map(repr, CHOICES[check]))}")
        return
    if check in ("count", "count0"):
        lo = 1 if check == "count" else 0
        hi = f.metadata["upper"][0]
        if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
            raise ParameterError(f"{name} = {value!r}: must be an integer >= {lo} and <= {hi} "
                                 f"({f.metadata['upper'][1]})")
        return
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
        raise ParameterError(f"{name} = {value!r}: must be a finite number ({unit})")
    if check == "positive" and not value > 0:
        raise ParameterError(f"{name} = {value!r} {unit}: must be > 0")
    if check == "nonnegative" and not value >= 0:
        raise ParameterError(f"{name} = {value!r} {unit}: must be >= 0")
    if check == "unit" and not 0.0 <= value <= 1.0:
        raise ParameterError(f"{name} = {value!r}: must lie in [0, 1]")
    upper = f.metadata.get("upper")
    if upper is not None and value > upper[0]:
        raise ParameterError(f"{name} = {value!r} {unit}: must be <= {upper[0]:g} {unit} ({upper[1]})")


def model_path(name_or_path) -> Path:
    """Resolve a model name (``"paper"``) or a path to a TOML file."""
    p = Path(name_or_path)
    if p.is_dir():
        raise ParameterError(f"model {str(p)!r} is a directory; give a model name or a .toml file")
    if p.suffix == ".toml" or p.exists():
        if not p.exists():
            raise ParameterError(f"model file {str(p)!r} does not exist")
        if not p.is_file():
            raise ParameterError(f"model file {str(p)!r} is not a regular file")
        return p
    candidate = MODELS_DIR / f"{name_or_path}.toml"
    if str(name_or_path).endswith("_scenarios") and candidate.is_file():
        raise ParameterError(f"{str(name_or_path)!r} is a scenario set, not a model: give it to --scenarios")
    if candidate.is_file():
        return candidate
    known = sorted(x.stem for x in MODELS_DIR.glob("*.toml") if not x.stem.endswith("_scenarios"))
    raise ParameterError(f"unknown model {str(name_or_path)!r}; known models: {', '.join(known)} (or a path to a .toml file)")


def read_toml(path, what: str, error=ParameterError) -> dict:
    """The TOML file ``path`` as a dict; ``error`` (naming ``what`` and the file) if it is not valid TOML."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise error(f"{what} {str(path)!r} is not valid TOML (UTF-8): {exc}") from None


def load_model(name_or_path="paper", **overrides) -> HoistParams:
    """Load a named model or a TOML file, apply keyword overrides and validate.

    Parameters
    ----------
    name_or_path : str or Path
        A name in ``models/`` (``"paper"``, ``"rigid_rail"``) or a path to a ``.toml`` file.
    **overrides
        Field values replacing those of the file, e.g. ``lam=0.0, n=6``.

    Raises
    ------
    ParameterError
        Unknown model or key, missing field, or a value outside its range; the
        message names the field, the value and the allowed range.
    """
    check_type(name_or_path, (str, os.PathLike), "name_or_path", "a model name or the path of a .toml file")
    path = model_path(name_or_path)
    data = read_toml(path, "model file")
    for key in list(data) + list(overrides):
        if key not in FIELDS:
            raise ParameterError(_unknown_message(key))
    values = dict(OPTIONAL_DEFAULTS)
    values.update(data)
    values.update(overrides)
    missing = [k for k in FIELD_NAMES if k not in values]
    if missing:
        raise ParameterError(f"model file {str(path)!r} lacks field(s): {', '.join(missing)}")
    p = HoistParams(**{k: coerce(k, v) for k, v in values.items()})
    # the fields given on purpose: every override, and the optional fields the file sets to a value
    given = [k for k, v in data.items() if k in OPTIONAL_DEFAULTS and v != OPTIONAL_DEFAULTS[k]] + list(overrides)
    warn_inert(p, given)
    return p


def describe() -> list[tuple[str, str, str]]:
    """(name, unit, meaning) for every field, in declaration order."""
    return [(f.name, f.metadata["unit"], f.metadata["meaning"]) for f in dataclasses.fields(HoistParams)]


def check_type(value, types, name: str, expected: str):
    """TypeError in one line, naming the argument ``name`` and what it expects, unless ``value``
    is an instance of ``types`` (the public functions' guard against a wrong argument)."""
    if not isinstance(value, types) or (isinstance(value, bool) and bool not in _as_tuple(types)):
        raise TypeError(f"{name}: expected {expected}, got {type(value).__name__} {_short(value)}")


def _as_tuple(types):
    return types if isinstance(types, tuple) else (types,)


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
