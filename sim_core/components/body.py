"""Vehicle body: road load, axle loads, and sprung-mass heave + pitch on the suspension.

Parameters: ``vehicle.*``, ``body.*``, ``suspension.*``, ``road_load.*``.
State: heave z (m, + up), pitch theta (rad, + nose up) and their rates.
Pitch model: the sprung mass m_s on front/rear springs k_f, k_r and dampers c_f, c_r at
distances a (front) and b (rear) from the CG; the inertial moment m_s a_x h (1 - anti) of the
longitudinal acceleration a_x at CG height h pitches the nose up under traction (squat) and
down under braking (dive); anti-squat/anti-dive take a share of it through the linkages.
"""

from __future__ import annotations

import math

from numba import njit

from sim_core.components._util import clip
from sim_core.layout import G


@njit(cache=True, inline="always")
def aero_force(half_rho_cda: float, v_air: float) -> float:
    """Aerodynamic drag (N, opposing the airspeed v_air = v + head wind)."""
    return half_rho_cda * v_air * abs(v_air)


@njit(cache=True, inline="always")
def front_axle_load(
    mass: float, accel: float, grade: float, wheelbase: float, b_cg: float, h_cg: float
) -> float:
    """Quasi-static front axle load (N) with longitudinal load transfer, limited to 5..95 %."""
    return front_axle_load_sc(mass, accel, math.sin(grade), math.cos(grade), wheelbase, b_cg, h_cg)


@njit(cache=True, inline="always")
def front_axle_load_sc(
    mass: float, accel: float, sin_grade: float, cos_grade: float, wheelbase: float,
    b_cg: float, h_cg: float,
) -> float:  # fmt: skip
    """:func:`front_axle_load` from the sine and cosine of the grade (for a caller that holds
    the grade over many steps and computes them once)."""
    n_total = mass * G * cos_grade
    return front_axle_load_k(
        n_total, n_total * b_cg / wheelbase, mass * h_cg / wheelbase, accel, G * sin_grade
    )


@njit(cache=True, inline="always")
def front_axle_load_k(
    n_total: float, n_front_static: float, transfer: float, accel: float, g_sin_grade: float
) -> float:
    """:func:`front_axle_load` from the constants of a held grade: the total and the static
    front axle load (N), the load transfer per acceleration ``mass * h_cg / wheelbase`` (kg)
    and ``g sin(grade)`` (m/s²)."""
    n_front = n_front_static - (accel + g_sin_grade) * transfer
    return clip(n_front, 0.05 * n_total, 0.95 * n_total)


@njit(cache=True, inline="always")
def pitch_accelerations(
    z: float,
    zd: float,
    th: float,
    thd: float,
    m_pitch: float,
    ms: float,
    iy: float,
    kf: float,
    kr: float,
    cf: float,
    cr: float,
    a_cg: float,
    b_cg: float,
    z_front_road: float,
    z_rear_road: float,
) -> tuple[float, float]:
    """(heave acceleration m/s², pitch acceleration rad/s²) of the sprung mass."""  # fmt: skip
    return pitch_accelerations_inv(
        z, zd, th, thd, m_pitch, 1.0 / ms, 1.0 / iy, kf, kr, cf, cr, a_cg, b_cg, z_front_road,
        z_rear_road,
    )  # fmt: skip


@njit(cache=True, inline="always")
def pitch_accelerations_inv(
    z: float, zd: float, th: float, thd: float, m_pitch: float, inv_ms: float, inv_iy: float,
    kf: float, kr: float, cf: float, cr: float, a_cg: float, b_cg: float, z_front_road: float,
    z_rear_road: float,
) -> tuple[float, float]:  # fmt: skip
    """:func:`pitch_accelerations` with the reciprocals of the sprung mass (1/kg) and of the
    pitch inertia (1/(kg m²)) given."""
    f_front = -kf * (z + a_cg * th - z_front_road) - cf * (zd + a_cg * thd)
    f_rear = -kr * (z - b_cg * th - z_rear_road) - cr * (zd - b_cg * thd)
    return (f_front + f_rear) * inv_ms, (a_cg * f_front - b_cg * f_rear + m_pitch) * inv_iy
