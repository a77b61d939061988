"""Vehicle control unit: pedal map, derating, anti-jerk, regen blending, energy management.

Parameters: ``vcu.*``. State: the rate-limited and the anti-jerk-filtered torque request.

- Torque request (motor side): pedal map f_T(n_m, alpha) (eq. 5), limited by the top-speed
  limiter; with the pedal released, creep torque at low speed (fading out by creep_speed_kph,
  off while the brake is pressed) and coast regeneration (fading in up to
  coast_regen_full_speed_kph); minus the brake-pedal regeneration request.
- Regeneration blending: the brake demand is met by the motor as far as its generating capacity
  (fading out below regen_min_speed_kph) allows; the friction brakes make up the rest, including
  whatever the motor's torque lag has not yet delivered.
- Derating: the request is limited to what the fuel cell (its present output) and the battery
  (discharge limit, tapered near soc_min) can supply, and the regen to what the battery can take.
- Anti-jerk: torque-rate limit, then a first-order low-pass, then active damping that subtracts
  a gain times the motor-side half-shaft twist rate (omega_m - ratio * omega_wheel).
- Energy management: the fuel cell is asked for the bus demand divided by the DC/DC efficiency
  plus soc_gain * (soc_target - SOC) * max power, between idle and max power; the battery
  covers the rest and every transient. At low load with the battery charged above its target
  the stack stops (fuel-cell intermittent operation) and restarts with demand or low SOC.
"""

from __future__ import annotations

from numba import njit

from sim_core.components._util import clip


@njit(cache=True, inline="always")
def creep_torque(creep_Nm: float, creep_speed_kph: float, v_kph: float, brake: float) -> float:
    """Creep torque (N m) at the motor: full at standstill, 0 at creep speed, off with brake."""
    return creep_torque_k(creep_Nm, 1.0 / creep_speed_kph, v_kph, brake_released(brake))


@njit(cache=True, inline="always")
def brake_released(brake: float) -> float:
    """How far (0..1) the brake pedal is released for creep: 1 at rest, 0 from 5 % pedal."""
    return 1.0 - clip(brake / 0.05, 0.0, 1.0)


@njit(cache=True, inline="always")
def pedal_released(throttle: float) -> float:
    """How far (0..1) the accelerator is released for creep and coast regen: 1 at rest, 0 from
    2 % pedal."""
    return 1.0 - clip(throttle / 0.02, 0.0, 1.0)


@njit(cache=True, inline="always")
def creep_torque_k(
    creep_Nm: float, inv_creep_speed_kph: float, v_kph: float, brake_release: float
) -> float:
    """:func:`creep_torque` from the reciprocal of the creep speed and the brake's
    :func:`brake_released` (both held over a call)."""
    return creep_Nm * clip(1.0 - v_kph * inv_creep_speed_kph, 0.0, 1.0) * brake_release


@njit(cache=True, inline="always")
def coast_regen_torque(coast_Nm: float, full_kph: float, min_kph: float, v_kph: float) -> float:
    """Coast regeneration torque magnitude (N m) at the motor with the pedal released."""
    return coast_regen_torque_k(coast_Nm, min_kph, coast_regen_inv_span(full_kph, min_kph), v_kph)


@njit(cache=True, inline="always")
def coast_regen_inv_span(full_kph: float, min_kph: float) -> float:
    """Reciprocal (h/km) of the speed span over which coast regen fades in."""
    return 1.0 / max(full_kph - min_kph, 0.5)


@njit(cache=True, inline="always")
def coast_regen_torque_k(coast_Nm: float, min_kph: float, inv_span: float, v_kph: float) -> float:
    """:func:`coast_regen_torque` with :func:`coast_regen_inv_span` given."""
    return coast_Nm * clip((v_kph - min_kph) * inv_span, 0.0, 1.0)


@njit(cache=True, inline="always")
def regen_fade(v_kph: float, min_kph: float) -> float:
    """Share (0..1) of regeneration available at this speed: 0 below min, 1 above twice min."""
    return regen_fade_k(v_kph, min_kph, regen_fade_inv_span(min_kph))


@njit(cache=True, inline="always")
def regen_fade_inv_span(min_kph: float) -> float:
    """Reciprocal (h/km) of the speed span over which regeneration fades in."""
    return 1.0 / max(min_kph, 0.5)


@njit(cache=True, inline="always")
def regen_fade_k(v_kph: float, min_kph: float, inv_span: float) -> float:
    """:func:`regen_fade` with :func:`regen_fade_inv_span` given."""
    return clip((v_kph - min_kph) * inv_span, 0.0, 1.0)


@njit(cache=True, inline="always")
def rate_limit(previous: float, request: float, max_step: float) -> float:
    """previous moved towards request by at most max_step."""
    return previous + clip(request - previous, -max_step, max_step)


@njit(cache=True, inline="always")
def fc_power_request(
    p_bus_W: float,
    eta_dcdc: float,
    soc: float,
    soc_target: float,
    soc_gain: float,
    p_idle_W: float,
    p_max_W: float,
) -> float:
    """Net fuel-cell power (W) the energy management asks for while the stack runs. (The bus
    power is scaled by 1 / eta_dcdc, formed apart from it: no division on the way from the
    motor's power.)"""
    p = p_bus_W * (1.0 / eta_dcdc) + soc_gain * (soc_target - soc) * p_max_W
    return clip(p, p_idle_W, p_max_W)


FC_STOP_SOC_MARGIN = 0.05  # stop the stack this far above the SOC target at low load


@njit(cache=True, inline="always")
def fc_run_decision(
    running: bool, p_bus_W: float, soc: float, soc_target: float, p_idle_W: float
) -> bool:
    """Fuel-cell intermittent operation: stop the stack when the bus demand is below idle power
    and the battery is charged above target + margin; restart when the SOC falls to the target
    or the demand exceeds twice the idle power. Hysteresis keeps it from chattering."""
    if running:
        return not (p_bus_W < p_idle_W and soc > soc_target + FC_STOP_SOC_MARGIN)
    return soc < soc_target or p_bus_W > 2.0 * p_idle_W
