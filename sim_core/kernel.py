"""The compiled vehicle step: one implementation for one driver and for large batches.

``advance(x, p, prow, pedals, env, dt_s, n_steps, rows)`` steps the vehicles ``rows`` (all, or
those still driving) of the state ``x`` (a row each; vehicle i has parameter row ``p[prow[i]]``)
by ``n_steps`` fixed steps of ``dt_s`` with their pedals and environment held over the call. It is
compiled with numba to machine code; the loop over vehicles is a compiled loop, so one vehicle
costs about a microsecond per step and a thousand cost well under a microsecond each, with the
exact same arithmetic per vehicle either way (a batch equals single runs bit for bit).

Physics per step (sign conventions: + forward, + nose up, + discharge, torques + driving):

1. Brake hydraulics: master-cylinder pressure follows the pedal through a first-order lag.
2. Vehicle control unit: pedal map f_T(n_m, alpha) (eq. 5) + creep and coast regen at no pedal,
   brake-pedal regeneration blended with friction brakes, derating to the fuel cell + battery
   power available and the battery charge limit, torque-rate limit, anti-jerk low-pass and
   active damping of the half-shaft twist rate.
3. Motor: first-order torque lag (eq. 6), efficiency map (85-98 %), motoring and generating.
4. Driveline: reducer (ratio, mesh efficiency by power-flow direction), compliant half-shafts
   (stiffness + damping), driven wheels, tyre with longitudinal relaxation and carcass damping,
   force saturating at mu * N; friction brakes and rolling resistance act as Coulomb friction
   that holds the car at standstill exactly (velocity clamped where it would cross zero).
5. Vehicle: longitudinal motion with aero drag (or coast-down coefficients), grade, head wind,
   undriven wheels' inertia; quasi-static load transfer to the axles; sprung-mass heave + pitch
   on front and rear suspension driven by the inertial pitch moment and road heights.
6. Power: energy management requests fuel-cell net power (demand + SOC hold), which follows
   through a lag and rate limits (air supply); the stack current is solved on the rising branch
   of U_cell = U_oc - A asinh(j/2 j0) - j R + B ln(1 - j/j_lim) (eq. 1-2 extended), continuing
   from the last step's operating point, hydrogen by Faraday's law; current-type DC/DC
   V1 I1 Eff = V2 I (eq. 7); the battery (OCV(SOC) - I R0 - sum of RC pairs, eq. 3-4, exact
   exponential update) supplies the rest of the bus power.

7. Conventional powertrain (instead of 2, 3 and 6, chosen per vehicle by its parameter row):
   engine (torque-based pedal-to-load map, manifold filling lag, optional turbo lag, idle-speed
   PI, overrun fuel cut, rev limiter, BSFC fuel map, friction and accessories as Coulomb
   friction on the crank), torque converter (K factor and torque ratio over speed ratio, creep
   at standstill) with a scheduled, slip-controlled lock-up clutch, and an automatic
   transmission (shift schedule with hysteresis and kickdown; clutch-to-clutch shifts with
   fill, torque phase and inertia phase, engine torque cut; clutches lock conserving angular
   momentum). Fuel energy (LHV) is booked with the engine, converter, clutch and gear losses.

Velocities are updated first (semi-implicit Euler), deflections with the new velocities; all
power terms use the mid-step velocities, so the energy accumulators close the balance.

The powertrain is one replaceable part behind a small interface, the chassis is shared:

- :func:`brake_hydraulics` (shared): brake pedal -> master-cylinder pressure -> brake demand.
- :func:`fcv_powertrain_torque`: pedals, brake demand, motor and wheel speeds in -> motor
  torque (at the reducer input) and the friction brake torque still wanted at the wheels out,
  plus its own signals in the state row (VCU, motor).
- :func:`chassis_step` (shared): motor torque and friction brake torque in -> reducer,
  half-shafts, wheels, tyres, brakes, body and pitch advanced one step; returns the mid-step
  motor speed and the motor's mechanical power for the powertrain's energy bookkeeping.
- :func:`fcv_powertrain_energy`: motor electrical power, energy management, fuel cell, DC/DC
  and battery for that step.
- :func:`conventional_powertrain_torque`: the same interface for the conventional powertrain
  (torque at the final-drive input, friction brake torque); :func:`conventional_output_inertia`
  gives the chassis the turbine's (and, locked up, the engine's) inertia through the engaged
  gear (:func:`chassis_step_inertia`); :func:`conventional_powertrain_finish` then advances the
  engine and turbine, books fuel and losses and handles the clutch events.

:func:`advance` composes them per vehicle (a batch may mix powertrains; each row runs exactly
the arithmetic it would run alone); :func:`advance_chassis` runs the shared chassis alone under
an external powertrain's torque (e.g. an FMU stepped from Python).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple, TypeVar

import numpy as np
from numba import njit

from sim_core import layout as L
from sim_core import numba_cache as numba_cache  # before the first njit: the cache's stamp
from sim_core.components import (
    battery,
    body,
    dcdc,
    driveline,
    engine,
    fuel_cell,
    motor,
    torque_converter,
    transmission,
    tyre,
    vcu,
)
from sim_core.components._util import bilerp, clip, lag_factor, lerp_table

if TYPE_CHECKING:
    from numba.core.dispatcher import Dispatcher

_F = TypeVar("_F", bound=Callable[..., object])

FLAG_POWER_LIMIT = 1.0
FLAG_CHARGE_LIMIT = 2.0
FLAG_TYRE_SATURATED = 4.0


# ---- shared: brake hydraulics --------------------------------------------------------------
@njit(cache=True, inline="always")
def brake_hydraulics(q: np.ndarray, s: np.ndarray, brake: float, k_brake: float) -> float:
    """Master-cylinder pressure follows the pedal (first-order lag); returns the wheel brake
    torque demanded by the driver (N m, both axles)."""
    s[L.P_MC] += (brake * q[L.BR_PMAX] - s[L.P_MC]) * k_brake
    return float(s[L.P_MC] * q[L.BR_GAIN])


# ---- fuel cell powertrain, part 1: VCU + motor torque ----------------------------------------
class FcvConstants(NamedTuple):
    """A fuel cell vehicle's constants for one parameter row and time step, formed once per
    call (:func:`fcv_constants`): the exact lag factors and RC decays, and the reciprocals that
    turn the step's quotients by parameters into products."""

    k_motor: float  # motor torque lag factor
    k_fc: float  # fuel cell power lag factor
    k_aj: float  # anti-jerk low-pass factor
    e_rc1: float  # decays of the battery's RC pairs
    e_rc2: float
    e_rc3: float
    inv_tmap_w: float  # 1 / the pedal map's speed range
    inv_creep_v: float  # 1 / creep speed, h/km
    inv_coast_span: float  # vcu.coast_regen_inv_span
    inv_fade_span: float  # vcu.regen_fade_inv_span
    ratio_per_eta: float  # reducer ratio / efficiency (motor torque -> wheel torque, regen)
    eta_per_ratio: float  # ... and back
    inv_wmax: float  # 1 / motor top speed (efficiency map axis)
    inv_tpk: float  # 1 / motor peak torque (efficiency map axis)
    inv_prated: float  # 1 / DC/DC rated power (efficiency table axis)
    half_per_r0: float  # 0.5 / battery R0
    dt_per_q: float  # dt / battery capacity, 1/A
    h2_per_amp: float  # hydrogen flow per stack ampere, kg/(s A)
    stack: fuel_cell.StackConstants


@njit(cache=True, inline="always")
def fcv_constants(q: np.ndarray, dt: float) -> FcvConstants:
    """:class:`FcvConstants` of parameter row ``q`` at time step ``dt`` (the brake's lag factor
    is :func:`lag_factor` of its time constant)."""
    return FcvConstants(
        lag_factor(dt, q[L.MOT_TAU]),
        lag_factor(dt, q[L.FC_TAU]),
        lag_factor(dt, q[L.VCU_AJ_TAU]),
        math.exp(-dt / q[L.RC_TAU1]),
        math.exp(-dt / q[L.RC_TAU1 + 1]),
        math.exp(-dt / q[L.RC_TAU1 + 2]),
        1.0 / (L.TMAP_W_END * q[L.MOT_WMAX]),
        1.0 / q[L.VCU_CREEP_V],
        vcu.coast_regen_inv_span(q[L.VCU_COAST_V], q[L.VCU_REGEN_VMIN]),
        vcu.regen_fade_inv_span(q[L.VCU_REGEN_VMIN]),
        q[L.RATIO] / q[L.ETA_RED],
        q[L.ETA_RED] / q[L.RATIO],
        1.0 / q[L.MOT_WMAX],
        1.0 / q[L.MOT_TPK],
        1.0 / q[L.DC_PRATED],
        0.5 / q[L.BAT_R0],
        dt / q[L.BAT_Q],
        fuel_cell.hydrogen_flow(q[L.FC_N], 1.0),
        fuel_cell.stack_constants(q),
    )


@njit(cache=True, inline="always")
def fcv_powertrain_torque(
    q: np.ndarray, s: np.ndarray, throttle: float, pedal_release: float, brake_release: float,
    tb_demand: float, dt: float, c: FcvConstants,
) -> tuple[float, float]:  # fmt: skip
    """VCU and motor for one step: returns (motor torque N m, friction brake torque N m).

    ``pedal_release`` and ``brake_release`` are :func:`vcu.pedal_released` of the throttle and
    :func:`vcu.brake_released` of the brake pedal (held over a call). Reads the start-of-step
    speeds from the state row; writes the VCU and motor signals.
    """
    v = s[L.V]
    wm = s[L.WM]
    ww = s[L.WW]
    ratio = q[L.RATIO]
    w_max = q[L.MOT_WMAX]
    v_kph = abs(v) * 3.6
    w_abs = abs(wm)
    w_safe = max(w_abs, 1.0)
    inv_w = 1.0 / w_safe
    flags = 0.0

    # torque request: pedal map (eq. 5), limiter, creep / coast regen, brake regen
    t_ped, t_env = motor.torque_map(q, w_abs * c.inv_tmap_w, throttle)
    t_ped *= clip((q[L.VCU_VMAX] - v_kph) / 2.0, 0.0, 1.0)  # top-speed limiter
    no_pedal = pedal_release
    creep = vcu.creep_torque_k(q[L.VCU_CREEP_T], c.inv_creep_v, v_kph, brake_release)
    coast = vcu.coast_regen_torque_k(q[L.VCU_COAST_T], q[L.VCU_REGEN_VMIN], c.inv_coast_span, v_kph)
    regen_env = min(q[L.MOT_RG_T], q[L.MOT_RG_P] * inv_w) if w_abs < w_max else 0.0
    regen_fade = vcu.regen_fade_k(v_kph, q[L.VCU_REGEN_VMIN], c.inv_fade_span)
    regen_wheel_cap = regen_env * c.ratio_per_eta * regen_fade
    regen_brake_req = min(tb_demand, regen_wheel_cap) * c.eta_per_ratio  # at the motor
    coast_req = no_pedal * coast
    t_req = t_ped + no_pedal * creep - coast_req - regen_brake_req

    # derating to the electrical power available now
    soc = s[L.SOC]
    v_bat = s[L.BAT_V]
    # (quotients by numbers known before the step's chain from the last step's battery and
    # DC/DC state reaches them are taken as products with their reciprocals: the divisions then
    # run beside the chain, not in it, and quotients by parameters are formed once per call;
    # the results differ from the quotients by rounding only)
    p_dis = min(q[L.BAT_PDIS], q[L.BAT_IMAX] * v_bat) * clip((soc - q[L.SOC_MIN]) * 20.0, 0.0, 1.0)
    p_chg = min(q[L.BAT_PCHG], q[L.BAT_IMAX] * v_bat) * clip((q[L.SOC_MAX] - soc) * 20.0, 0.0, 1.0)
    p_dc_now = s[L.DC_P2]
    eta_m_now = s[L.ETA_M]
    p_elec_max = max(p_dc_now + p_dis - q[L.AUX], 0.0)
    p_regen_max = max(p_chg - p_dc_now + q[L.AUX], 0.0)
    t_hi = min(t_env, p_elec_max * (eta_m_now * inv_w))
    t_lo = -min(regen_env, p_regen_max * (inv_w / eta_m_now))
    if t_hi < t_env and t_req > t_hi:
        flags += FLAG_POWER_LIMIT
    if -t_lo < regen_env and t_req < t_lo:
        flags += FLAG_CHARGE_LIMIT

    # anti-jerk: rate limit, low-pass, active damping of the shaft twist rate
    t_rl = vcu.rate_limit(s[L.TQ_RL], clip(t_req, t_lo, t_hi), q[L.VCU_RATE] * dt)
    t_aj = s[L.TQ_AJ] + (t_rl - s[L.TQ_AJ]) * c.k_aj
    t_tgt = clip(t_aj - q[L.VCU_AD_K] * (wm - ratio * ww), t_lo, t_hi)

    # motor torque lag (eq. 6)
    t_m = motor.torque_lag(s[L.TQ_M], t_tgt, c.k_motor)

    # friction brakes: the demand minus the brake regen actually delivered
    regen_total_req = coast_req + regen_brake_req
    share = regen_brake_req / regen_total_req if regen_total_req > 1e-9 else 0.0
    regen_brake_wheel = min(max(-t_m, 0.0) * share, regen_brake_req) * c.ratio_per_eta
    tb_fric = max(tb_demand - regen_brake_wheel, 0.0)

    s[L.TQ_REQ] = t_req
    s[L.TQ_RL] = t_rl
    s[L.TQ_AJ] = t_aj
    s[L.TQ_TGT] = t_tgt
    s[L.TQ_M] = t_m
    s[L.TQ_MAX] = t_hi
    s[L.TQ_MIN] = t_lo
    s[L.TB_REGEN] = regen_brake_wheel
    s[L.FLAGS] = flags
    return t_m, tb_fric


# ---- shared chassis --------------------------------------------------------------------------
class ChassisConstants(NamedTuple):
    """The chassis step's constants for one parameter row, time step and grade (all held over
    a call, so :func:`chassis_constants` forms them once per call): every quotient by a
    parameter or by the time step becomes a product, and the divider, the step's slowest unit,
    is left to the quotients of the state."""

    inv_dt: float  # 1 / dt
    inv_ratio: float  # 1 / reducer ratio
    ratio_eta: float  # reducer torque factor, power flowing to the wheels: ratio * eta
    ratio_per_eta: float  # ... flowing back: ratio / eta
    inv_sigma: float  # 1 / tyre relaxation length
    k_t_per_load: float  # tyre carcass stiffness per driven-axle load: C_x / sigma
    u_lim: float  # carcass deflection limit 2 f_max / k_t = 2 mu sigma / C_x
    inv_radius: float  # 1 / wheel radius
    dt_per_jw: float  # dt / driven wheels' inertia
    jw_per_dt: float  # driven wheels' inertia / dt
    dt_per_meq: float  # dt / equivalent mass
    meq_per_dt: float  # equivalent mass / dt
    dt_per_jin: float  # dt / inertia at the reducer input (a conventional car's varies)
    n_total: float  # total axle load on the grade, N
    n_front_static: float  # static front axle load on the grade, N
    transfer: float  # load transfer per acceleration mass * h_cg / wheelbase, kg
    g_sin: float  # g sin(grade), m/s²
    f_grade: float  # grade force mass * g sin(grade), N
    inv_ms: float  # 1 / sprung mass
    inv_iy: float  # 1 / pitch inertia


@njit(cache=True, inline="always")
def chassis_constants(q: np.ndarray, dt: float, sin_g: float, cos_g: float) -> ChassisConstants:
    """:class:`ChassisConstants` of parameter row ``q`` at time step ``dt`` on a grade of this
    sine and cosine."""
    mass = q[L.M]
    sigma = q[L.SIGMA]
    n_total = mass * L.G * cos_g
    return ChassisConstants(
        1.0 / dt,
        1.0 / q[L.RATIO],
        q[L.RATIO] * q[L.ETA_RED],
        q[L.RATIO] / q[L.ETA_RED],
        1.0 / sigma,
        q[L.CX_LOAD] / sigma,
        2.0 * q[L.MU] * sigma / q[L.CX_LOAD],
        1.0 / q[L.R_W],
        dt / q[L.J_W],
        q[L.J_W] / dt,
        dt / q[L.M_EQ],
        q[L.M_EQ] / dt,
        dt / q[L.J_IN],
        n_total,
        n_total * q[L.B_CG] / q[L.L_WB],
        mass * q[L.H_CG] / q[L.L_WB],
        L.G * sin_g,
        mass * L.G * sin_g,
        1.0 / q[L.MS],
        1.0 / q[L.IY],
    )


@njit(cache=True, inline="always")
def chassis_step(
    q: np.ndarray, s: np.ndarray, t_m: float, tb_fric: float, c: ChassisConstants,
    wind: float, zf_road: float, zr_road: float, dt: float,
) -> tuple[float, float]:  # fmt: skip
    """Reducer, half-shafts, wheels, tyres, brakes, body and pitch for one step.

    Inputs: motor torque at the reducer input and the friction brake torque at the wheels (both
    axles, split by the brake bias); the per-call constants ``c`` (:func:`chassis_constants`,
    with the road grade held over the call). Returns (mid-step motor speed rad/s, motor
    mechanical power W) for the powertrain's energy bookkeeping.
    """
    return chassis_step_inertia(q, s, t_m, tb_fric, c, wind, zf_road, zr_road, dt, c.dt_per_jin)


@njit(cache=True, inline="always")
def chassis_step_inertia(
    q: np.ndarray, s: np.ndarray, t_m: float, tb_fric: float, c: ChassisConstants,
    wind: float, zf_road: float, zr_road: float, dt: float, dt_per_jin: float,
) -> tuple[float, float]:  # fmt: skip
    """:func:`chassis_step` with the time step per inertia at the reducer input given for this
    step (the conventional powertrain adds its turbine and, locked up, its engine through the
    gear)."""
    v = s[L.V]
    wm = s[L.WM]
    ww = s[L.WW]
    acc = s[L.ACC]
    radius = q[L.R_W]
    driven_rear = q[L.DRIVEN_REAR] > 0.5

    front = q[L.BR_FRONT]
    tb_driven = tb_fric * ((1.0 - front) if driven_rear else front)
    tb_undriven = tb_fric - tb_driven

    # axle loads, tyre force from the carcass deflection
    n_total = c.n_total
    n_front = body.front_axle_load_k(n_total, c.n_front_static, c.transfer, acc, c.g_sin)
    n_d = (n_total - n_front) if driven_rear else n_front
    k_t = c.k_t_per_load * n_d
    u = s[L.U_T]
    u_dot = tyre.deflection_rate_inv(u, ww * radius - v, v, c.inv_sigma)
    f_max = q[L.MU] * n_d
    f_t = tyre.force(u, u_dot, k_t, q[L.C_T], f_max)
    if abs(f_t) > 0.95 * f_max:
        s[L.FLAGS] += FLAG_TYRE_SATURATED

    # driveline velocities
    w_in = wm * c.inv_ratio
    t_s = driveline.shaft_torque(q[L.K_S], q[L.C_S], s[L.TH_S], w_in, ww)
    t_gear = driveline.gear_torque_k(t_m, wm, c.ratio_eta, c.ratio_per_eta)
    w_in_new = w_in + (t_gear - t_s) * dt_per_jin
    t_wheel = t_s - f_t * radius
    ww_new = tyre.coulomb_step_rate(ww, t_wheel, tb_driven, c.dt_per_jw)
    tb_driven_used = t_wheel - (ww_new - ww) * c.jw_per_dt

    # vehicle longitudinal
    if q[L.RL_ON] > 0.5:
        f_aero = body.aero_force(q[L.RL_F2], v + wind)
        f_visc = q[L.RL_F1] * v
        f_rr_cap = q[L.RL_F0]
    else:
        f_aero = body.aero_force(q[L.HALF_RHO_CDA], v + wind)
        f_visc = 0.0
        f_rr_cap = q[L.F_RR] * n_total
    f_grade = c.f_grade
    f_brake_cap = tb_undriven * c.inv_radius
    f_active = f_t - f_aero - f_visc - f_grade
    f_cap = f_rr_cap + f_brake_cap
    v_new = tyre.coulomb_step_rate(v, f_active, f_cap, c.dt_per_meq)
    f_res_used = f_active - (v_new - v) * c.meq_per_dt  # Coulomb force actually applied
    acc_new = (v_new - v) * c.inv_dt

    # deflections with the new velocities
    th_s_new = s[L.TH_S] + dt * (w_in_new - ww_new)
    u_new = u + dt * tyre.deflection_rate_inv(u, ww_new * radius - v_new, v_new, c.inv_sigma)
    u_new = clip(u_new, -c.u_lim, c.u_lim)

    # mechanical energy terms with mid-step velocities
    wm_new = w_in_new * q[L.RATIO]
    wm_mid = 0.5 * (wm + wm_new)
    w_in_mid = 0.5 * (w_in + w_in_new)
    ww_mid = 0.5 * (ww + ww_new)
    v_mid = 0.5 * (v + v_new)
    p_mech = t_m * wm_mid
    s[L.E_RED] += (p_mech - t_gear * w_in_mid) * dt
    s[L.E_SHAFT] += t_s * (w_in_mid - ww_mid) * dt
    s[L.E_TYRE] += f_t * (ww_mid * radius - v_mid) * dt
    frac_brake = f_brake_cap / f_cap if f_cap > 0.0 else 0.0
    s[L.E_BRAKE] += (tb_driven_used * ww_mid + frac_brake * f_res_used * v_mid) * dt
    s[L.E_ROLL] += ((1.0 - frac_brake) * f_res_used + f_visc) * v_mid * dt
    s[L.E_AERO] += f_aero * v_mid * dt
    s[L.E_GRADE] += f_grade * v_mid * dt

    # sprung mass heave + pitch (semi-implicit Euler)
    anti = q[L.ANTI_SQUAT] if acc_new >= 0.0 else q[L.ANTI_DIVE]
    m_pitch = q[L.MS] * acc_new * q[L.H_CG] * (1.0 - anti)
    zdd, thdd = body.pitch_accelerations_inv(
        s[L.Z], s[L.ZD], s[L.PITCH], s[L.PITCHD], m_pitch,
        c.inv_ms, c.inv_iy, q[L.KF], q[L.KR], q[L.CF], q[L.CR], q[L.A_CG], q[L.B_CG],
        zf_road, zr_road,
    )  # fmt: skip
    s[L.ZD] += dt * zdd
    s[L.PITCHD] += dt * thdd
    s[L.Z] += dt * s[L.ZD]
    s[L.PITCH] += dt * s[L.PITCHD]

    s[L.TIME] += dt
    s[L.DIST] += v_mid * dt
    s[L.JERK] = (acc_new - acc) * c.inv_dt
    s[L.ACC] = acc_new
    s[L.V] = v_new
    s[L.WM] = wm_new
    s[L.WW] = ww_new
    s[L.TH_S] = th_s_new
    s[L.T_S] = t_s
    s[L.U_T] = u_new
    s[L.F_T] = f_t
    s[L.SLIP] = u_new * c.inv_sigma
    s[L.N_D] = n_d
    s[L.TB] = tb_fric
    return wm_mid, p_mech


# ---- fuel cell powertrain, part 2: electrical energy -----------------------------------------
@njit(cache=True, inline="always")
def fcv_powertrain_energy(
    q: np.ndarray, s: np.ndarray, wm_mid: float, p_mech: float, dt: float, c: FcvConstants
) -> None:
    """Motor electrical power, energy management, fuel cell, DC/DC and battery for one step."""
    t_m = s[L.TQ_M]
    soc = s[L.SOC]
    eta_m = bilerp(q, L.EFF0, L.N_EFF_W, L.N_EFF_T, abs(wm_mid) * c.inv_wmax, abs(t_m) * c.inv_tpk)
    p_me = motor.electrical_power(p_mech, eta_m)
    s[L.E_MOT] += (p_me - p_mech) * dt

    # energy management and fuel cell (intermittent operation at low load)
    running = vcu.fc_run_decision(
        s[L.FC_ON] > 0.5, p_me + q[L.AUX], soc, q[L.VCU_SOC_T], q[L.FC_IDLE]
    )
    p_req = 0.0
    if running:
        p_req = vcu.fc_power_request(
            p_me + q[L.AUX], s[L.DC_EFF], soc, q[L.VCU_SOC_T], q[L.VCU_SOC_K],
            q[L.FC_IDLE], q[L.FC_PMAX],
        )  # fmt: skip
    s[L.FC_ON] = 1.0 if running else 0.0
    if running:
        p_net = fuel_cell.power_response(
            s[L.FC_PNET], p_req, c.k_fc, q[L.FC_UP] * dt, q[L.FC_DOWN] * dt
        )
    else:  # stopping: output falls at the fall rate, then the stack and its BoP are off
        p_net = max(s[L.FC_PNET] - q[L.FC_DOWN] * dt, 0.0)
    # the stack current continues from the last step's exact operating point (a third-order
    # step along the polarization curve, 1e-10 of the current; the full solve when the stack
    # starts): the power booked below is exact at the current found, so the energy balance
    # closes as before
    i_fc = fuel_cell.current_from_previous_c(q, c.stack, p_net, s[L.FC_I], s[L.FC_PNET], s[L.FC_V])
    v_fc = fuel_cell.stack_voltage_c(c.stack, i_fc)
    p_stack = v_fc * i_fc
    p_bop = fuel_cell.bop_power(q, i_fc) if i_fc > 0.0 else 0.0
    p_net = p_stack - p_bop  # exact net power at the solved current
    p_h2 = q[L.FC_N] * i_fc * L.E_LHV_V  # hydrogen LHV power
    s[L.E_H2] += p_h2 * dt
    s[L.E_FC] += (p_h2 - p_stack) * dt
    s[L.E_BOP] += p_bop * dt

    # DC/DC, current type (eq. 7)
    p1 = max(p_net, 0.0)
    eta_dc = lerp_table(q, L.DCDC0, L.N_DCDC, p1 * c.inv_prated)  # (see the VCU)
    if p1 > 0.0:
        s[L.DC_EFF] = eta_dc  # the last efficiency under load feeds the next request
    i1 = p1 / v_fc if v_fc > 0.0 else 0.0
    s[L.E_DCDC] += p1 * (1.0 - eta_dc) * dt

    # battery: supplies the rest of the bus power
    p2 = p1 * eta_dc
    p_b = p_me + q[L.AUX] - p2
    ocv = lerp_table(q, L.OCV0, L.N_OCV, soc) * q[L.BAT_NS]
    v_eff = ocv - s[L.VRC1] - s[L.VRC1 + 1] - s[L.VRC1 + 2]
    i_b = battery.terminal_current_k(v_eff, q[L.BAT_R0], c.half_per_r0, p_b)
    v_t = v_eff - i_b * q[L.BAT_R0]
    s[L.E_BCHEM] += ocv * i_b * dt
    s[L.E_BLOSS] += (ocv - v_t) * i_b * dt
    s[L.E_AUX] += q[L.AUX] * dt
    n_rc = int(q[L.BAT_NRC])
    if n_rc > 0:
        s[L.VRC1] = battery.rc_update(s[L.VRC1], i_b, q[L.RC_R1], c.e_rc1)
    if n_rc > 1:
        s[L.VRC1 + 1] = battery.rc_update(s[L.VRC1 + 1], i_b, q[L.RC_R1 + 1], c.e_rc2)
    if n_rc > 2:
        s[L.VRC1 + 2] = battery.rc_update(s[L.VRC1 + 2], i_b, q[L.RC_R1 + 2], c.e_rc3)
    s[L.SOC] = battery.soc_update_rate(soc, i_b, c.dt_per_q)

    s[L.P_ME] = p_me
    s[L.ETA_M] = eta_m
    s[L.FC_PREQ] = p_req
    s[L.FC_PNET] = p_net
    s[L.FC_I] = i_fc
    s[L.FC_V] = v_fc
    s[L.FC_PST] = p_stack
    s[L.BOP] = p_bop
    s[L.H2_FLOW] = i_fc * c.h2_per_amp
    s[L.H2_MASS] += s[L.H2_FLOW] * dt
    s[L.DC_I1] = i1
    s[L.DC_I2] = dcdc.output_current(v_fc, i1, eta_dc, v_t)
    s[L.DC_P2] = p2
    s[L.BAT_V] = v_t
    s[L.BAT_I] = i_b
    s[L.BAT_P] = p_b
    s[L.BAT_OCV] = ocv


# ---- conventional powertrain, part 1: engine, converter and transmission torque --------------
@njit(cache=True, inline="always")
def conventional_powertrain_torque(
    q: np.ndarray, s: np.ndarray, throttle: float, brake: float, tb_demand: float, dt: float,
    k_turbo: float, throttle_prog: float,
) -> tuple[float, float]:  # fmt: skip
    """Engine, torque converter and automatic transmission for one step: returns (torque at
    the final-drive input N m, friction brake torque N m), like :func:`fcv_powertrain_torque`.
    ``throttle_prog`` is the pedal's progression ``throttle ** pedal_progression`` (the pedal
    is held over a call, so it is computed once per call).

    Reads the start-of-step speeds; writes the engine, converter and shift signals. The step's
    speed updates of the engine and turbine follow in :func:`conventional_powertrain_finish`.
    """
    v_kph = abs(s[L.V]) * 3.6
    we = s[L.WE]
    wt = s[L.WT]
    wo = s[L.WM]
    gear = s[L.GEAR]
    w_idle = q[L.E_WIDLE]
    j_e = q[L.E_J]
    j_t = q[L.TC_JT]
    tcc_locked = s[L.TCC_LOCK] > 0.5

    # --- shift control: schedule, then phase changes on the phase timers
    phase = s[L.SH_PHASE]
    if phase == 0.0:
        want = transmission.scheduled_gear(
            q, gear, q[L.TR_N], v_kph, throttle, wo, q[L.KD_PEDAL], q[L.KD_WMAX]
        )
        if want != gear:
            s[L.GEAR_TGT] = want
            s[L.GEAR_FROM] = gear
            s[L.SH_T] = 0.0
            s[L.SH_PT] = 0.0
            phase = 1.0
    upshift = s[L.GEAR_TGT] > s[L.GEAR_FROM]
    r_on = transmission.ratio(q, s[L.GEAR_TGT])
    r_off = transmission.ratio(q, s[L.GEAR_FROM])
    start_inertia = False
    if phase == 1.0 and s[L.SH_PT] >= q[L.TR_FILL]:
        t_up_before = s[L.E_TQ] if tcc_locked else s[L.TC_TT] + s[L.TCC_TQ]
        s[L.SH_PT] = 0.0
        if upshift and t_up_before > 0.0:
            phase = 2.0  # power-on upshift: torque phase first
        else:
            phase = 3.0  # downshift, or coasting upshift: straight to the speed change
            start_inertia = True
    elif phase == 2.0 and s[L.SH_PT] >= q[L.TR_TP]:
        s[L.SH_PT] = 0.0
        if upshift:
            phase = 3.0
            start_inertia = True
        else:  # downshift: the offgoing clutch has handed over, the shift is done
            phase = 0.0
            s[L.SH_LAST] = s[L.SH_T]
    if start_inertia:  # the offgoing clutch opens; torque that moves the turbine in time
        s[L.GB_LOCK] = 0.0
        j_up = j_t + (j_e if tcc_locked else 0.0)
        s[L.SH_REF] = j_up * abs(r_on * wo - wt) / q[L.TR_TIP]

    # --- engine control: pedal -> load demand, governor, idle PI, overrun cut, manifold
    t_indmax, t_fr = engine.full_load(q, q[L.E_WTAB], we)
    t_fric = t_fr + q[L.AUX] / (q[L.E_ACC_ETA] * max(we, w_idle))
    z_load = min(t_fric / t_indmax, 1.0)
    pedal_demand = throttle_prog * clip((q[L.E_VMAX] - v_kph) / 2.0, 0.0, 1.0)
    idle_load, s[L.IDLE_I] = engine.idle_controller(
        we, w_idle, s[L.IDLE_I], q[L.E_KP], q[L.E_KI], q[L.E_BAND], dt
    )
    target = min(engine.load_demand(pedal_demand, z_load) + idle_load, 1.0)
    released = throttle < 0.02
    cut = s[L.FUEL_CUT] > 0.5
    if cut and (not released or we < q[L.E_WRES]):
        cut = False
    elif not cut and released and we > q[L.E_WCUT]:
        cut = True
    if cut:
        target = 0.0  # overrun: throttle closed, no fuel
    load = engine.manifold_lag(s[L.E_LOAD], target, dt, q[L.E_TAU_M], q[L.E_WREF], we, 0.5 * w_idle)
    na_share = 1.0 - q[L.E_BSHARE]
    boost = s[L.E_BOOST] + (max(load - na_share, 0.0) - s[L.E_BOOST]) * k_turbo
    fuelled = 0.0 if cut else (min(load, na_share) + boost) * engine.rev_limiter(
        we, q[L.E_WLIM], q[L.E_WLIM_BAND]
    )  # fmt: skip
    # spark-retard torque cut (same fuel, less torque): through an upshift's inertia phase, and
    # fading out over a downshift's torque phase (softens the lock of the oncoming clutch)
    cut_factor = 1.0
    if phase == 3.0 and upshift:
        cut_factor = 1.0 - q[L.TR_RED]
    elif phase == 2.0 and not upshift:
        cut_factor = 1.0 - q[L.TR_RED] * (1.0 - min(s[L.SH_PT] / q[L.TR_TP], 1.0))
    t_ind = fuelled * t_indmax * cut_factor

    # --- torque converter and lock-up clutch
    t_p, t_t = torque_converter.torques(q, we, wt)
    eng = s[L.TCC_ENG]
    allowed = gear >= q[L.TCC_MIN_GEAR] and throttle < q[L.TCC_REL_PEDAL]
    if eng > 0.0:
        eng = min(eng + dt / q[L.TCC_TENG], 1.0) if allowed and v_kph >= q[L.TCC_OFF_KPH] else 0.0
    elif allowed and v_kph >= q[L.TCC_ON_KPH]:
        eng = dt / q[L.TCC_TENG]
    c_tcc = torque_converter.lockup_capacity(
        eng, q[L.TCC_CMAX], q[L.TCC_SLIP0 + int(gear) - 1], we - wt, q[L.TCC_K], t_ind - t_fric
    )
    if tcc_locked:
        t_up = t_ind - t_fric + t_t - t_p  # engine and turbine turn as one
        tcc_torque = t_ind - t_fric - t_p
    else:
        tcc_torque = c_tcc * torque_converter.sign(we - wt)
        t_up = t_t + tcc_torque

    # --- clutches and gear: torque to the output
    c_on = 0.0
    c_off = 0.0
    if phase == 2.0 and upshift:  # torque phase: the oncoming clutch takes the turbine torque
        frac = min(s[L.SH_PT] / q[L.TR_TP], 1.0)
        c_on = frac * max(t_up, 0.0) * torque_converter.sign(wt - r_on * wo)
    elif phase == 2.0:  # downshift torque phase: the offgoing clutch lets go
        frac = min(s[L.SH_PT] / q[L.TR_TP], 1.0)
        c_off = s[L.SH_REF] * (1.0 - frac) * torque_converter.sign(wt - r_off * wo)
    elif phase == 3.0:  # inertia phase: clutch torque moves the turbine to the new speed
        late = max(s[L.SH_PT] - q[L.TR_TIP], 0.0) / q[L.TR_TIP]
        a = s[L.SH_REF] * (1.0 + late)
        if upshift:
            c_on = max(t_up + a, 0.0) * torque_converter.sign(wt - r_on * wo)
        else:  # the engine flares the turbine up; coasting, or running late, the oncoming helps
            c_off = max(t_up - a, 0.0) * torque_converter.sign(wt - r_off * wo)
            assist = 1.0 if throttle < 0.02 else min(late, 1.0)
            c_on = assist * max(a - t_up, 0.0) * torque_converter.sign(wt - r_on * wo)
    g_locked = s[L.GB_LOCK] > 0.5
    t_out = c_on * r_on + c_off * r_off
    if g_locked:
        t_out += transmission.ratio(q, gear) * (t_up - c_on - c_off)
        eta = q[L.GEFF0 + int(gear) - 1]
    else:
        eta = q[L.GEFF0 + int(s[L.GEAR_TGT]) - 1]
    t_m = transmission.mesh_torque(t_out, wo, eta)

    s[L.SH_PHASE] = phase
    s[L.E_LOAD] = load
    s[L.E_ZLOAD] = z_load
    s[L.E_BOOST] = boost
    s[L.FUEL_CUT] = 1.0 if cut else 0.0
    s[L.E_TIND] = t_ind
    s[L.E_TFRIC] = t_fric
    s[L.E_TMAX] = t_indmax - t_fric
    s[L.FUEL_FLOW] = engine.fuel_flow(q, q[L.E_WTAB], we, fuelled)
    s[L.TC_TP] = t_p
    s[L.TC_TT] = t_t
    s[L.TCC_ENG] = eng
    s[L.TCC_TQ] = tcc_torque
    s[L.CL_ON] = c_on
    s[L.CL_OFF] = c_off
    s[L.TR_TQ] = t_out
    s[L.TQ_M] = t_m
    s[L.FLAGS] = 0.0
    return t_m, tb_demand


@njit(cache=True, inline="always")
def conventional_output_inertia(q: np.ndarray, s: np.ndarray) -> float:
    """Inertia at the reducer output this step: the output's own, plus the turbine (and the
    engine while locked up) through the engaged gear."""
    if s[L.GB_LOCK] < 0.5:
        return float(q[L.J_IN])
    r = transmission.ratio(q, s[L.GEAR]) * q[L.RATIO]
    j_up = q[L.TC_JT] + (q[L.E_J] if s[L.TCC_LOCK] > 0.5 else 0.0)
    return float(q[L.J_IN] + j_up * r * r)


# ---- conventional powertrain, part 2: engine and turbine speeds, clutch events, energy -------
@njit(cache=True, inline="always")
def conventional_powertrain_finish(
    q: np.ndarray, s: np.ndarray, wo0: float, wt0: float, we0: float, dt: float
) -> None:
    """After the chassis step: new turbine and engine speeds, fuel and every energy term, then
    the clutch events (a shift's oncoming clutch or the lock-up clutch locking, lock-up
    letting go) with momentum-conserving locking."""
    wo = s[L.WM]
    wo_mid = 0.5 * (wo0 + wo)
    i_f = q[L.RATIO]
    j_e = q[L.E_J]
    j_t = q[L.TC_JT]
    gear = s[L.GEAR]
    tcc_locked = s[L.TCC_LOCK] > 0.5
    g_locked = s[L.GB_LOCK] > 0.5
    t_ind = s[L.E_TIND]
    t_fric = s[L.E_TFRIC]
    t_p = s[L.TC_TP]
    t_t = s[L.TC_TT]
    c_on = s[L.CL_ON]
    c_off = s[L.CL_OFF]
    r_on = transmission.ratio(q, s[L.GEAR_TGT])
    r_off = transmission.ratio(q, s[L.GEAR_FROM])
    if tcc_locked:
        t_up = t_ind - t_fric + t_t - t_p
        j_up = j_t + j_e
    else:
        t_up = t_t + s[L.TCC_TQ]
        j_up = j_t

    # upstream (turbine [+ engine]) and engine speeds
    free = wt0 + dt * (t_up - c_on - c_off) / j_up
    wu = transmission.ratio(q, gear) * wo if g_locked else free
    wu_mid = 0.5 * (wt0 + wu)
    if tcc_locked:
        we = wu
        fric_used = t_fric
        s[L.TCC_TQ] = t_ind - t_fric - t_p - j_e * (we - we0) / dt  # through the clutch
    else:
        active = t_ind - t_p - s[L.TCC_TQ]
        we = tyre.coulomb_step(we0, active, t_fric, j_e, dt)  # friction holds a stopped engine
        fric_used = active - j_e * (we - we0) / dt
    we_mid = 0.5 * (we0 + we)

    # energy: fuel in, engine, accessories, converter, clutches, gear mesh
    t_acc = q[L.AUX] / (q[L.E_ACC_ETA] * max(we0, q[L.E_WIDLE]))
    acc_used = fric_used * (t_acc / t_fric) if t_fric > 0.0 else 0.0
    p_fuel = s[L.FUEL_FLOW] * q[L.E_LHV]
    s[L.E_FUEL] += p_fuel * dt
    s[L.FUEL_MASS] += s[L.FUEL_FLOW] * dt
    s[L.E_AUX] += acc_used * we_mid * dt
    s[L.E_ENG] += (p_fuel - (t_ind - fric_used + acc_used) * we_mid) * dt
    s[L.E_CONV] += (t_p * we_mid - t_t * wu_mid) * dt
    if not tcc_locked:
        s[L.E_CONV] += s[L.TCC_TQ] * (we_mid - wu_mid) * dt
    s[L.E_CLUTCH] += (c_on * (wu_mid - r_on * wo_mid) + c_off * (wu_mid - r_off * wo_mid)) * dt
    s[L.E_GEAR] += (s[L.TR_TQ] - s[L.TQ_M]) * wo_mid * dt
    s[L.E_TQ] = t_ind - fric_used

    # shift timers, then the oncoming clutch locking at the end of an inertia phase
    phase = s[L.SH_PHASE]
    if phase > 0.0:
        s[L.SH_T] += dt
        s[L.SH_PT] += dt
    if phase == 3.0:
        upshift = s[L.GEAR_TGT] > s[L.GEAR_FROM]
        slip_on = wu - r_on * wo
        if (upshift and slip_on <= 0.0) or (not upshift and slip_on >= 0.0):
            r = r_on * i_f
            j_out = q[L.J_IN]
            w_in = wo / i_f
            w_in_new = transmission.lock_into_output(j_out, w_in, j_up, wu, r)
            s[L.E_CLUTCH] += 0.5 * (
                j_out * w_in * w_in + j_up * wu * wu - (j_out + j_up * r * r) * w_in_new * w_in_new
            )
            wo = w_in_new * i_f
            wu = r * w_in_new
            if tcc_locked:
                we = wu
            s[L.WM] = wo
            s[L.GEAR] = s[L.GEAR_TGT]
            s[L.GB_LOCK] = 1.0
            g_locked = True
            if upshift:
                s[L.SH_PHASE] = 0.0
                s[L.SH_LAST] = s[L.SH_T]
            else:  # downshift: now hand the torque over from the offgoing clutch
                s[L.SH_PHASE] = 2.0
                s[L.SH_PT] = 0.0
                s[L.SH_REF] = abs(c_off)

    # lock-up clutch: let go when it cannot carry the torque, lock when its slip closes
    if tcc_locked:
        cap = torque_converter.lockup_capacity(
            s[L.TCC_ENG], q[L.TCC_CMAX], q[L.TCC_SLIP0 + int(gear) - 1], we0 - wt0, q[L.TCC_K],
            t_ind - t_fric,
        )  # fmt: skip
        if s[L.TCC_ENG] <= 0.0 or abs(s[L.TCC_TQ]) > cap:
            s[L.TCC_LOCK] = 0.0
    elif (
        s[L.TCC_ENG] > 0.0
        and q[L.TCC_SLIP0 + int(s[L.GEAR]) - 1] <= 0.0
        and (we0 - wt0) * (we - wu) <= 0.0
    ):
        if g_locked:  # the engine joins turbine and output
            r = transmission.ratio(q, s[L.GEAR]) * i_f
            j_out = q[L.J_IN] + j_t * r * r
            w_in = wo / i_f
            w_in_new = transmission.lock_into_output(j_out, w_in, j_e, we, r)
            s[L.E_CONV] += 0.5 * (
                j_out * w_in * w_in + j_e * we * we - (j_out + j_e * r * r) * w_in_new * w_in_new
            )
            wo = w_in_new * i_f
            wu = r * w_in_new
            s[L.WM] = wo
        else:  # mid-shift: the engine joins the free turbine
            w = (j_e * we + j_t * wu) / (j_e + j_t)
            s[L.E_CONV] += 0.5 * (j_e * we * we + j_t * wu * wu - (j_e + j_t) * w * w)
            wu = w
        we = wu
        s[L.TCC_LOCK] = 1.0
    s[L.WT] = wu
    s[L.WE] = we
    s[L.TC_SLIP] = we - wu
    s[L.CL_ON] = c_on
    s[L.CL_OFF] = c_off


# ---- composition -----------------------------------------------------------------------------
def _njit_loop(fn: _F) -> Dispatcher[_F]:
    """``njit(cache=True)`` without numba's reference counting (its ``_nrt=False`` option), for
    the stepping loops: they only borrow the caller's arrays (alive for the whole call) and
    allocate nothing, and the atomic increments and decrements of the state and parameter rows
    handed to every inlined component would otherwise be paid on every step (about a tenth of
    its time). Results are unchanged. (The option goes in as a mapping: numba's typed
    signature of ``njit`` does not list it.)
    """
    options: dict[str, Any] = {"_nrt": False}
    compiled: Dispatcher[_F] = njit(cache=True, **options)(fn)
    return compiled


def _njit_loop_fma(fn: _F) -> Dispatcher[_F]:
    """:func:`_njit_loop` with fused multiply-add (``fastmath={"contract"}``, the only fast-math
    flag): ``a * b + c`` is one instruction, rounded once instead of twice (a fuel cell
    vehicle's step takes about 5 % less time). No reassociation, and NaN, infinities and signed
    zeros keep their IEEE meaning; a result moves by rounding only (the fuel cell matrix's
    metrics by under 1e-6 relative).

    For the fuel cell powertrain and the chassis only. The conventional powertrain is compiled
    without it: its clutch and converter logic relies on exact identities (a slip
    ``w_turbine - ratio * w_out`` is exactly 0 while a gear holds the turbine at
    ``ratio * w_out``), which a fused ``w_turbine - ratio * w_out`` no longer keeps.
    """
    options: dict[str, Any] = {"_nrt": False, "fastmath": {"contract"}}
    compiled: Dispatcher[_F] = njit(cache=True, **options)(fn)
    return compiled


@_njit_loop_fma
def advance_fcv(
    q: np.ndarray, s: np.ndarray, pedals: np.ndarray, env: np.ndarray, dt: float, n_steps: int,
    k_brake: float, c: FcvConstants, cc: ChassisConstants,
) -> None:  # fmt: skip
    """Advance one fuel cell vehicle (parameter row ``q``, state row ``s``, its pedals and
    environment rows) by n_steps steps of dt s, with the per-call constants :func:`advance`
    formed: the brake's lag factor, :func:`fcv_constants` and :func:`chassis_constants`."""
    throttle = pedals[0]
    brake = pedals[1]
    pedal_release = vcu.pedal_released(throttle)  # the pedals are held over the call
    brake_release = vcu.brake_released(brake)
    for _ in range(n_steps):
        tb_demand = brake_hydraulics(q, s, brake, k_brake)
        t_m, tb_fric = fcv_powertrain_torque(
            q, s, throttle, pedal_release, brake_release, tb_demand, dt, c
        )
        wm_mid, p_mech = chassis_step(
            q, s, t_m, tb_fric, cc, env[L.WIND], env[L.ZROAD_F], env[L.ZROAD_R], dt
        )
        fcv_powertrain_energy(q, s, wm_mid, p_mech, dt, c)


@_njit_loop
def advance_conventional(
    q: np.ndarray, s: np.ndarray, pedals: np.ndarray, env: np.ndarray, dt: float, n_steps: int,
    k_brake: float, k_turbo: float, cc: ChassisConstants,
) -> None:  # fmt: skip
    """Advance one conventional vehicle like :func:`advance_fcv`; ``k_turbo`` is the turbo's
    lag factor."""
    throttle = pedals[0]
    brake = pedals[1]
    throttle_prog = throttle ** q[L.E_PROG]  # the pedal is held over the call
    for _ in range(n_steps):
        tb_demand = brake_hydraulics(q, s, brake, k_brake)
        t_m, tb_fric = conventional_powertrain_torque(
            q, s, throttle, brake, tb_demand, dt, k_turbo, throttle_prog
        )
        dt_per_jin = dt / conventional_output_inertia(q, s)
        wo0 = s[L.WM]
        wt0 = s[L.WT]
        we0 = s[L.WE]
        chassis_step_inertia(
            q, s, t_m, tb_fric, cc, env[L.WIND], env[L.ZROAD_F], env[L.ZROAD_R], dt, dt_per_jin
        )
        conventional_powertrain_finish(q, s, wo0, wt0, we0, dt)


@njit(cache=True, inline="always")
def _same_grade_until(env: np.ndarray, rows: np.ndarray, start: int, stop: int) -> int:
    """The end of the run of the listed vehicles from ``rows[start]`` (before ``rows[stop]``)
    on the grade of vehicle ``rows[start]``."""
    grade = env[rows[start], L.GRADE]
    end = start + 1
    while end < stop and env[rows[end], L.GRADE] == grade:
        end += 1
    return end


@njit(cache=True, inline="always")
def _chassis_on_grade(q: np.ndarray, dt: float, grade: float) -> ChassisConstants:
    return chassis_constants(q, dt, math.sin(grade), math.cos(grade))


@_njit_loop
def advance(
    x: np.ndarray, p: np.ndarray, prow: np.ndarray, pedals: np.ndarray, env: np.ndarray,
    dt: float, n_steps: int, rows: np.ndarray,
) -> None:  # fmt: skip
    """Advance the vehicles ``rows`` (indices into ``x``, ascending; ``np.arange(n)`` for all)
    of ``x`` (n, N_STATE) in place by n_steps steps of dt s; vehicle i has the parameter row
    ``p[prow[i]]`` and runs its own powertrain (fuel cell or conventional, by that row). The
    others are left untouched.

    The per-call constants (exact lag factors for dt, reciprocals of parameters, the grade's
    sine and cosine: pedals and road are held over the call) are formed once per run of listed
    vehicles on one parameter row and per run of those on one grade: once for the whole batch
    when every vehicle shares one row and one grade.
    """
    n = rows.shape[0]
    k = 0
    while k < n:
        row = prow[rows[k]]
        q = p[row]
        end = k + 1  # the run of listed vehicles on this parameter row
        while end < n and prow[rows[end]] == row:
            end += 1
        k_brake = lag_factor(dt, q[L.BR_TAU])
        j = k
        if q[L.PT_CONV] > 0.5:
            k_turbo = lag_factor(dt, q[L.E_TAU_T])
            while j < end:
                stop = _same_grade_until(env, rows, j, end)
                cc = _chassis_on_grade(q, dt, env[rows[j], L.GRADE])
                for m in range(j, stop):
                    i = rows[m]
                    advance_conventional(
                        q, x[i], pedals[i], env[i], dt, n_steps, k_brake, k_turbo, cc
                    )
                j = stop
        else:
            c = fcv_constants(q, dt)
            while j < end:
                stop = _same_grade_until(env, rows, j, end)
                cc = _chassis_on_grade(q, dt, env[rows[j], L.GRADE])
                for m in range(j, stop):
                    i = rows[m]
                    advance_fcv(q, x[i], pedals[i], env[i], dt, n_steps, k_brake, c, cc)
                j = stop
        k = end


@_njit_loop_fma
def advance_chassis(
    x: np.ndarray, p: np.ndarray, motor_torque: np.ndarray, brake_torque: np.ndarray,
    env: np.ndarray, dt: float, n_steps: int,
) -> None:  # fmt: skip
    """The shared chassis alone under an external powertrain: per vehicle a motor torque (N m,
    at the reducer input) and a friction brake torque (N m at the wheels) held for n_steps.

    The powertrain columns of the state (VCU, motor electrics, fuel cell, battery) are left
    untouched except ``motor_torque_Nm``; the chassis energy accumulators are kept.
    """
    shared = p.shape[0] == 1
    for iv in range(x.shape[0]):
        q = p[0] if shared else p[iv]
        s = x[iv]
        s[L.TQ_M] = motor_torque[iv]
        cc = _chassis_on_grade(q, dt, env[iv, L.GRADE])
        for _ in range(n_steps):
            s[L.FLAGS] = 0.0
            chassis_step(
                q, s, motor_torque[iv], brake_torque[iv], cc, env[iv, L.WIND],
                env[iv, L.ZROAD_F], env[iv, L.ZROAD_R], dt,
            )  # fmt: skip


@njit(cache=True)
def _engine_speed_for(q: np.ndarray, wt: float, t_up: float, lo: float, hi: float,
                      slip_target: float) -> float:  # fmt: skip
    """Engine speed in [lo, hi] balancing the converter (bisection): the open converter's
    turbine torque equal to t_up, or (slip_target > 0) the slip controller's balance
    T_pump + k (slip - slip_target) = 0."""
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        t_p, t_t = torque_converter.torques(q, mid, wt)
        slip_balance = t_p + q[L.TCC_K] * (mid - wt - slip_target)
        f = slip_balance if slip_target > 0.0 else t_t - t_up
        if f > 0.0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


@njit(cache=True)
def settle_conventional(q: np.ndarray, s: np.ndarray, t_m: float) -> None:
    """Steady state of the conventional powertrain under the final-drive input torque t_m that
    the chassis settle found: the highest gear the schedule holds at the pedal it needs there,
    lock-up as scheduled, converter and engine balanced, manifold filled. At standstill: 1st
    gear, engine idling against the converter's stall torque (the brakes hold the car)."""
    v_kph = s[L.V] * 3.6
    wo = s[L.WM]
    w_idle = q[L.E_WIDLE]
    w_tab = q[L.E_WTAB]
    n = int(q[L.TR_N])
    for k in range(n if v_kph > 0.0 else 1, 0, -1):  # the highest gear the schedule holds
        gear = float(k)
        r = transmission.ratio(q, gear)
        eta = q[L.GEFF0 + k - 1]
        t_out = t_m / eta if t_m >= 0.0 else t_m * eta
        t_up = t_out / r
        wt = wo * r
        eng = 1.0 if gear >= q[L.TCC_MIN_GEAR] and v_kph >= q[L.TCC_ON_KPH] else 0.0
        slip_target = q[L.TCC_SLIP0 + k - 1]
        locked = eng > 0.0 and slip_target <= 0.0
        if v_kph <= 0.0:
            we = w_idle
        elif locked:
            we = wt
        elif eng > 0.0:
            we = _engine_speed_for(q, wt, t_up, wt, wt + slip_target, slip_target)
        else:
            we = _engine_speed_for(q, wt, t_up, wt, 2.0 * q[L.E_WTAB], 0.0)
        runs = we >= w_idle
        we = max(we, w_idle)
        t_p, t_t = torque_converter.torques(q, we, wt)
        if locked:
            t_b = t_up
            tcc = t_up
        elif eng > 0.0:
            tcc = t_up - t_t
            t_b = t_p + tcc
        else:
            tcc = 0.0
            t_b = t_p
        t_indmax, t_fr = engine.full_load(q, w_tab, we)
        t_fric = t_fr + q[L.AUX] / (q[L.E_ACC_ETA] * max(we, w_idle))
        raw_load = (t_b + t_fric) / t_indmax
        load = clip(raw_load, 0.0, 1.0)
        z_load = min(t_fric / t_indmax, 1.0)
        pedal = clip((load - z_load) / (1.0 - z_load), 0.0, 1.0) ** (1.0 / q[L.E_PROG])
        holds = (
            runs
            and raw_load <= 1.0
            and (k == n or v_kph <= lerp_table(q, L.SUP0 + (k - 1) * L.N_SP, L.N_SP, pedal))
            and v_kph >= lerp_table(q, L.SDN0 + (k - 2) * L.N_SP, L.N_SP, pedal)
        )
        if k == 1 or holds:
            break
    s[L.GEAR] = gear
    s[L.GEAR_TGT] = gear
    s[L.GEAR_FROM] = gear
    s[L.GB_LOCK] = 1.0
    s[L.WT] = wt
    s[L.WE] = we
    s[L.TC_SLIP] = we - wt
    s[L.TC_TP] = t_p
    s[L.TC_TT] = t_t
    s[L.TCC_ENG] = eng
    s[L.TCC_LOCK] = 1.0 if locked else 0.0
    s[L.TCC_TQ] = tcc
    s[L.E_LOAD] = load
    s[L.E_ZLOAD] = z_load
    s[L.E_BOOST] = max(load - (1.0 - q[L.E_BSHARE]), 0.0)
    if v_kph <= 0.0 and q[L.E_KI] > 0.0:  # idling: the PI integrator holds the idle load
        s[L.IDLE_I] = max(load - z_load, 0.0) / q[L.E_KI]
    s[L.E_TIND] = load * t_indmax
    s[L.E_TFRIC] = t_fric
    s[L.E_TQ] = load * t_indmax - t_fric
    s[L.E_TMAX] = t_indmax - t_fric
    s[L.FUEL_FLOW] = engine.fuel_flow(q, w_tab, we, load)
    t_out = transmission.ratio(q, gear) * (t_t + tcc if not locked else load * t_indmax - t_fric)
    s[L.TR_TQ] = t_out
    s[L.TQ_M] = transmission.mesh_torque(t_out, wo, q[L.GEFF0 + int(gear) - 1])


@njit(cache=True)
def settle(x: np.ndarray, p: np.ndarray, speed_mps: np.ndarray, soc: np.ndarray) -> None:
    """Put every vehicle in steady state at ``speed_mps`` with battery ``soc`` (time 0, no history).

    The motor torque balances the road load at that speed (flat road, no wind), the shaft and
    tyre carry it, and the VCU, fuel cell and battery are in the matching steady state, so a
    drive that starts at speed starts smoothly. Energy accumulators and hydrogen are zero.
    """
    n = x.shape[0]
    shared = p.shape[0] == 1
    for iv in range(n):
        q = p[0] if shared else p[iv]
        s = x[iv]
        s[:] = 0.0
        v = speed_mps[iv]
        ratio = q[L.RATIO]
        radius = q[L.R_W]
        n_total = q[L.M] * L.G
        if v <= 0.0:
            f_road = 0.0
        elif q[L.RL_ON] > 0.5:
            f_road = q[L.RL_F0] + q[L.RL_F1] * v + q[L.RL_F2] * v * v
        else:
            f_road = q[L.F_RR] * n_total + q[L.HALF_RHO_CDA] * v * v
        n_front = n_total * q[L.B_CG] / q[L.L_WB]
        n_d = (n_total - n_front) if q[L.DRIVEN_REAR] > 0.5 else n_front
        t_s = f_road * radius
        t_m = t_s / (ratio * q[L.ETA_RED])
        s[L.V] = v
        s[L.WW] = v / radius
        s[L.WM] = v / radius * ratio
        s[L.TH_S] = t_s / q[L.K_S]
        s[L.T_S] = t_s
        f_max = q[L.MU] * n_d  # carcass deflection whose saturated force carries the road load
        s[L.U_T] = (
            f_max * math.atanh(min(f_road / f_max, 0.999)) / (q[L.CX_LOAD] * n_d / q[L.SIGMA])
        )
        s[L.F_T] = f_road
        s[L.SLIP] = s[L.U_T] / q[L.SIGMA]
        s[L.N_D] = n_d
        if q[L.PT_CONV] > 0.5:
            settle_conventional(q, s, t_m)
            continue
        s[L.TQ_REQ] = t_m
        s[L.TQ_RL] = t_m
        s[L.TQ_AJ] = t_m
        s[L.TQ_TGT] = t_m
        s[L.TQ_M] = t_m
        s[L.TQ_MAX] = t_m
        s[L.TQ_MIN] = t_m
        s[L.SOC] = soc[iv]
        eta_m = bilerp(q, L.EFF0, L.N_EFF_W, L.N_EFF_T, s[L.WM] / q[L.MOT_WMAX], t_m / q[L.MOT_TPK])
        p_me = motor.electrical_power(t_m * s[L.WM], eta_m)
        s[L.P_ME] = p_me
        s[L.ETA_M] = eta_m
        # the fuel cell covers the bus demand (plus the SOC correction of energy management)
        p_req = vcu.fc_power_request(
            p_me + q[L.AUX],
            0.97,
            soc[iv],
            q[L.VCU_SOC_T],
            q[L.VCU_SOC_K],
            q[L.FC_IDLE],
            q[L.FC_PMAX],
        )
        i_fc = fuel_cell.current_for_net_power(q, p_req)
        v_fc = fuel_cell.stack_voltage(q, i_fc)
        p_bop = fuel_cell.bop_power(q, i_fc)
        p_net = v_fc * i_fc - p_bop
        eta_dc = lerp_table(q, L.DCDC0, L.N_DCDC, p_net / q[L.DC_PRATED])
        s[L.FC_ON] = 1.0
        s[L.FC_PREQ] = p_req
        s[L.FC_PNET] = p_net
        s[L.FC_I] = i_fc
        s[L.FC_V] = v_fc
        s[L.FC_PST] = v_fc * i_fc
        s[L.BOP] = p_bop
        s[L.DC_EFF] = eta_dc
        s[L.DC_P2] = p_net * eta_dc
        ocv = lerp_table(q, L.OCV0, L.N_OCV, soc[iv]) * q[L.BAT_NS]
        p_b = p_me + q[L.AUX] - s[L.DC_P2]
        i_b = battery.terminal_current(ocv, q[L.BAT_R0], p_b)
        s[L.BAT_OCV] = ocv
        s[L.BAT_I] = i_b
        s[L.BAT_V] = ocv - i_b * q[L.BAT_R0]
        s[L.BAT_P] = p_b
        s[L.DC_I1] = p_net / v_fc
        s[L.DC_I2] = dcdc.output_current(v_fc, s[L.DC_I1], eta_dc, s[L.BAT_V])
