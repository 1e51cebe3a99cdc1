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

__all__ = ["EXCITATIONS", "fixed_terms", "sheave_terms", "excitation_at", "excitation_vector",
           "excitation_frequency", "peak_angular_frequency", "symbolic_terms", "frequency_along"]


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


def excitation_at(p: HoistParams, t, length, speed, accel):
    """(e, ė, ë) of ``p``'s excitation at times ``t`` with the drive (l, v, a) there (arrays)."""
    if p.excitation == "sheave":
        return sheave_terms(p.e_amp, p.sheave_diameter, p.sheave_phase, p.l0, np.asarray(length, dtype=float),
                            np.asarray(speed, dtype=float), np.asarray(accel, dtype=float))
    t = np.asarray(t, dtype=float)
    w = p.e_omega
    return fixed_terms(p.e_amp, w, np.sin(w * t), np.cos(w * t))


def excitation_vector(p: HoistParams) -> np.ndarray:
    """The runtime parameters of :func:`symbolic_terms` for ``p``: (e_amp, e_omega) for ``"fixed"``,
    (e_amp, D, φ0, l0) for ``"sheave"``."""
    if p.excitation == "sheave":
        return np.array([p.e_amp, p.sheave_diameter, p.sheave_phase, p.l0])
    return np.array([p.e_amp, p.e_omega])


#: The length of :func:`excitation_vector` per excitation model.
VECTOR_SIZE = {"fixed": 2, "sheave": 4}


def symbolic_terms(kind: str, exc, t, length, speed, accel):
    """(e, ė, ë) as CasADi expressions of the runtime parameters ``exc`` (:func:`excitation_vector`)."""
    if kind == "sheave":
        return sheave_terms(exc[0], exc[1], exc[2], exc[3], length, speed, accel, sin=ca.sin, cos=ca.cos)
    if kind != "fixed":
        raise ValueError(f"excitation = {kind!r}: allowed values are {', '.join(map(repr, EXCITATIONS))}")
    return fixed_terms(exc[0], exc[1], ca.sin(exc[1] * t), ca.cos(exc[1] * t))


def excitation_frequency(p: HoistParams, speed) -> np.ndarray:
    """The excitation's frequency (Hz) at hoisting speed ``speed`` (m/s): e_omega / 2π for
    ``"fixed"``, |v| / (π D) for ``"sheave"``."""
    speed = np.asarray(speed, dtype=float)
    if p.excitation == "sheave":
        return np.abs(speed) / (math.pi * p.sheave_diameter)
    return np.full(speed.shape, p.e_omega / (2.0 * math.pi))


def peak_angular_frequency(p: HoistParams) -> float:
    """The fastest excitation any admissible profile gives (rad/s): e_omega, or 2 v_max / D."""
    return 2.0 * p.v_max / p.sheave_diameter if p.excitation == "sheave" else p.e_omega


def frequency_along(p: HoistParams, profile, lengths) -> np.ndarray:
    """The excitation frequency (Hz) when ``profile`` first reaches each of ``lengths`` (m), NaN
    where it never does (the Campbell diagram's excitation curve; a constant for ``"fixed"``)."""
    lengths = np.asarray(lengths, dtype=float)
    if p.excitation != "sheave":
        return excitation_frequency(p, np.zeros(lengths.shape))
    return excitation_frequency(p, first_reach(profile, lengths)[1]).reshape(lengths.shape)
