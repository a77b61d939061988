"""Reducer (final drive + differential) and compliant half-shafts (driveline shuffle).

Parameters: ``reducer.*``, ``driveline.*``. State: shaft twist (rad) and speeds.
The reducer passes T_m * ratio * eta forward and T_m * ratio / eta when power flows back
(regeneration); the half-shafts are a torsional spring + damper between reducer output and
wheels, so a fast torque step excites the shuffle oscillation drivers feel after tip-in/out.
"""

from __future__ import annotations

from numba import njit


@njit(cache=True, inline="always")
def gear_torque(t_motor: float, w_motor: float, ratio: float, eta: float) -> float:
    """Reducer output torque (N m) for motor torque t_motor at speed w_motor (power-flow aware)."""
    return gear_torque_k(t_motor, w_motor, ratio * eta, ratio / eta)


@njit(cache=True, inline="always")
def gear_torque_k(t_motor: float, w_motor: float, ratio_eta: float, ratio_per_eta: float) -> float:
    """:func:`gear_torque` with the torque factors of both power-flow directions given:
    ``ratio * eta`` (motor driving) and ``ratio / eta`` (power flowing back)."""
    return t_motor * (ratio_eta if t_motor * w_motor >= 0.0 else ratio_per_eta)


@njit(cache=True, inline="always")
def shaft_torque(k: float, c: float, twist: float, w_in: float, w_wheel: float) -> float:
    """Half-shaft torque (N m): k * twist + c * (reducer output speed - wheel speed)."""
    return k * twist + c * (w_in - w_wheel)
