"""The head-sheave excitation e(t): the paper's fixed sinusoid, or a turning sheave.

The excitation is a rigid vertical shift e of the whole hoisting cable at the head sheave; the
model sees its velocity and acceleration (ė, ë). Two models (the field ``excitation``):

* ``"fixed"`` (the paper's): e = e_amp sin(e_omega t), at every time, the hoist moving or not;
* ``"sheave"``: an eccentric or out-of-round head sheave of diameter D, whose rotation angle is the
  rope paid out over it, ψ = 2 (l(t) - l0) / D + φ0 (φ0 = ``sheave_phase``)::

      e  = e_amp sin ψ,
      ė  = e_amp cos ψ · ψ',                      ψ'  = 2 v / D,
      ë  = e_amp (cos ψ · ψ'' - sin ψ · ψ'^2),     ψ'' = 2 a / D,

  a function of the profile (l, v, a), not of time alone: its frequency is |v| / (π D) (Hz),
  ė = ë = 0 whenever the hoist is at rest. D = 0.955 m gives the paper's 2 Hz at 6 m/s.

A base module: numbers, numpy arrays and CasADi expressions alike; it imports only the parameters and the
profiles (where a profile first reaches a length).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .params import EXCITATIONS, HoistParams
from .profiles import first_reach

__all__ = ["EXCITATIONS", "EXCITATION_TYPES", "FixedExcitation", "SheaveExcitation", "excitation_type", "fixed_terms",
           "sheave_terms", "excitation_at", "excitation_vector", "excitation_frequency", "peak_angular_frequency",
           "symbolic_terms", "frequency_along"]


def fixed_terms(amp, omega, sin_wt, cos_wt):
    """e = amp sin(omega t) and its first two derivatives, from sin(omega t) and cos(omega t)."""
    return amp * sin_wt, amp * omega * cos_wt, -amp * omega**2 * sin_wt


def sheave_terms(amp, diameter, phase0, l0, length, speed, accel, sin=np.sin, cos=np.cos):
    """e, ė, ë of a turning sheave at cable length ``length``, speed and acceleration (module
    docstring); ``sin``/``cos`` those of the argument type (numpy's, or ``casadi.sin``/``cos``)."""
    psi = 2.0 * (length - l0) / diameter + phase0
    rate = 2.0 * speed / diameter
    s, c = sin(psi), cos(psi)
    return amp * s, amp * c * rate, amp * (c * (2.0 * accel / diameter) - s * rate * rate)


class FixedExcitation:
    """``"fixed"``: e = e_amp sin(e_omega t) at every time (the paper's); its runtime vector (e_amp, e_omega)."""

    name = "fixed"
    vector_size = 2

    @staticmethod
    def vector(p: HoistParams) -> np.ndarray:
        return np.array([p.e_amp, p.e_omega])

    @staticmethod
    def terms(exc, t, length, speed, accel, sin=np.sin, cos=np.cos):
        """(e, ė, ë) from the runtime vector ``exc`` at times ``t`` (numbers, arrays or CasADi alike)."""
        return fixed_terms(exc[0], exc[1], sin(exc[1] * t), cos(exc[1] * t))

    @staticmethod
    def frequency(p: HoistParams, speed) -> np.ndarray:
        return np.full(np.shape(speed), p.e_omega / (2.0 * math.pi))

    @staticmethod
    def peak_angular_frequency(p: HoistParams) -> float:
        return p.e_omega

    @classmethod
    def frequency_along(cls, p: HoistParams, profile, lengths) -> np.ndarray:
        return cls.frequency(p, np.zeros(np.shape(lengths)))


class SheaveExcitation:
    """``"sheave"``: a turning head sheave, e = e_amp sin(2 (l - l0) / D + φ0); its runtime vector
    (e_amp, D, φ0, l0)."""

    name = "sheave"
    vector_size = 4

    @staticmethod
    def vector(p: HoistParams) -> np.ndarray:
        return np.array([p.e_amp, p.sheave_diameter, p.sheave_phase, p.l0])

    @staticmethod
    def terms(exc, t, length, speed, accel, sin=np.sin, cos=np.cos):
        return sheave_terms(exc[0], exc[1], exc[2], exc[3], length, speed, accel, sin=sin, cos=cos)

    @staticmethod
    def frequency(p: HoistParams, speed) -> np.ndarray:
        return np.abs(np.asarray(speed, dtype=float)) / (math.pi * p.sheave_diameter)

    @staticmethod
    def peak_angular_frequency(p: HoistParams) -> float:
        return 2.0 * p.v_max / p.sheave_diameter

    @classmethod
    def frequency_along(cls, p: HoistParams, profile, lengths) -> np.ndarray:
        lengths = np.asarray(lengths, dtype=float)
        return cls.frequency(p, first_reach(profile, lengths)[1]).reshape(lengths.shape)


#: The excitation models by the field ``excitation``'s value, each owning its formulas.
EXCITATION_TYPES = {kind.name: kind for kind in (FixedExcitation, SheaveExcitation)}
#: The length of :func:`excitation_vector` per excitation model.
VECTOR_SIZE = {name: kind.vector_size for name, kind in EXCITATION_TYPES.items()}


def excitation_type(kind: str):
    """The excitation model named ``kind`` (:data:`EXCITATION_TYPES`); ValueError for another name."""
    if kind not in EXCITATION_TYPES:
        raise ValueError(f"excitation = {kind!r}: allowed values are {', '.join(map(repr, EXCITATIONS))}")
    return EXCITATION_TYPES[kind]


def excitation_at(p: HoistParams, t, length, speed, accel):
    """(e, ė, ë) of ``p``'s excitation at times ``t`` with the drive (l, v, a) there (arrays)."""
    return excitation_type(p.excitation).terms(excitation_vector(p), *(np.asarray(x, dtype=float) for x in
                                                                      (t, length, speed, accel)))


def excitation_vector(p: HoistParams) -> np.ndarray:
    """The runtime parameters of :func:`symbolic_terms` for ``p``: (e_amp, e_omega) for ``"fixed"``,
    (e_amp, D, φ0, l0) for ``"sheave"``."""
    return excitation_type(p.excitation).vector(p)


def symbolic_terms(kind: str, exc, t, length, speed, accel):
    """(e, ė, ë) as CasADi expressions of the runtime parameters ``exc`` (:func:`excitation_vector`)."""
    return excitation_type(kind).terms(exc, t, length, speed, accel, sin=ca.sin, cos=ca.cos)


def excitation_frequency(p: HoistParams, speed) -> np.ndarray:
    """The excitation's frequency (Hz) at hoisting speed ``speed`` (m/s): e_omega / 2π for
    ``"fixed"``, |v| / (π D) for ``"sheave"``."""
    return excitation_type(p.excitation).frequency(p, speed)


def peak_angular_frequency(p: HoistParams) -> float:
    """The fastest excitation any admissible profile gives (rad/s): e_omega, or 2 v_max / D."""
    return excitation_type(p.excitation).peak_angular_frequency(p)


def frequency_along(p: HoistParams, profile, lengths) -> np.ndarray:
    """The excitation frequency (Hz) when ``profile`` first reaches each of ``lengths`` (m), NaN
    where it never does (the Campbell diagram's excitation curve; a constant for ``"fixed"``)."""
    return excitation_type(p.excitation).frequency_along(p, profile, lengths)
