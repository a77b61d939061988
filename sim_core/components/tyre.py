"""Tyre longitudinal force with relaxation and saturation, and Coulomb friction (brakes, rolling).

Parameters: ``tire.*``. State: longitudinal carcass deflection u (m) of the driven axle.
du/dt = (omega r - v) - |v| u / sigma (relaxation length sigma): in steady state u / sigma is
the slip ratio; at standstill the carcass is a spring, so the model has no singularity at v = 0.
F = mu N tanh((C_x N u / sigma + c du/dt) / (mu N)): linear with slip stiffness C_x N for
small slip, saturating at the friction limit mu N.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def deflection_rate(u: float, slip_velocity: float, v: float, sigma: float) -> float:
    """du/dt (m/s) of the carcass deflection: slip velocity minus relaxation."""
    return deflection_rate_inv(u, slip_velocity, v, 1.0 / sigma)


@njit(cache=True, inline="always")
def deflection_rate_inv(u: float, slip_velocity: float, v: float, inv_sigma: float) -> float:
    """:func:`deflection_rate` with the reciprocal of the relaxation length (1/m) given."""
    return slip_velocity - abs(v) * u * inv_sigma


@njit(cache=True, inline="always")
def force(u: float, u_dot: float, k_t: float, c_t: float, f_max: float) -> float:
    """Longitudinal force (N) from deflection u and its rate; saturates at +-f_max."""
    return f_max * math.tanh((k_t * u + c_t * u_dot) / f_max)


@njit(cache=True, inline="always")
def coulomb_step(vel: float, f_active: float, f_cap: float, mass: float, dt: float) -> float:
    """New velocity under an active force and a Coulomb resistance of capacity f_cap >= 0.

    The resistance opposes motion; where the velocity would cross zero it stops at zero, and at
    rest it holds while |f_active| <= f_cap (static friction), as brakes do. Works for linear
    (N, kg, m/s) and rotational (N m, kg m², rad/s) motion alike.
    """
    return coulomb_step_rate(vel, f_active, f_cap, dt / mass)


@njit(cache=True, inline="always")
def coulomb_step_rate(vel: float, f_active: float, f_cap: float, dt_per_mass: float) -> float:
    """:func:`coulomb_step` with the step per mass ``dt / mass`` given (the kernel forms it
    once per call)."""
    if vel > 0.0:
        vn = vel + (f_active - f_cap) * dt_per_mass
        return vn if vn > 0.0 else 0.0
    if vel < 0.0:
        vn = vel + (f_active + f_cap) * dt_per_mass
        return vn if vn < 0.0 else 0.0
    if abs(f_active) <= f_cap:
        return 0.0
    if f_active > 0.0:
        return (f_active - f_cap) * dt_per_mass
    return (f_active + f_cap) * dt_per_mass
