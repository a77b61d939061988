"""``VehicleModel``: n vehicles stepped together on numpy arrays by one compiled kernel.

Example::

    from sim_core.model import VehicleModel
    from sim_core.params import load_vehicle

    car = VehicleModel(load_vehicle("fcv_midsize"), n=1, dt_s=0.001)
    car.reset(speed_kph=0.0)
    for _ in range(1000):
        car.step(throttle=0.5, brake=0.0)
    print(car.state.speed_mps[0] * 3.6, "km/h after 1 s")

Throttle and brake are pedal positions in [0, 1], scalars (all vehicles) or arrays of length n.
The state is exposed as named columns (``car.state.<name>``, arrays of length n; names in
:data:`sim_core.layout.STATE_FIELDS`; ``car.state_fields(i)`` lists those that apply to vehicle
i's powertrain). Each vehicle has its parameters' powertrain: the fuel cell vehicle (fuel cell,
DC/DC, battery, motor, VCU) or the conventional one (engine, torque converter, automatic
transmission; ``load_vehicle("conventional_midsize")``), on the shared chassis (driveline,
tyres, brakes, body); a batch may mix them. All are documented in :mod:`sim_core.kernel`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sim_core import layout as L
from sim_core.kernel import advance, settle
from sim_core.params import VehicleParams

RPM = math.pi / 30.0  # rad/s per rpm


def _resample(x: Sequence[float], y: Sequence[float], count: int, end: float = 1.0) -> np.ndarray:
    out: np.ndarray = np.interp(
        np.linspace(0.0, end, count), np.asarray(x, float), np.asarray(y, float)
    )
    return out


def envelope_Nm(
    peak_torque_Nm: np.ndarray | float,
    peak_power_W: np.ndarray | float,
    max_speed_radps: np.ndarray | float,
    motor_speed_radps: np.ndarray | float,
) -> np.ndarray:
    """Full-load motor torque: peak torque up to base speed, constant power above, 0 past max."""
    w = np.abs(np.asarray(motor_speed_radps, float))
    t = np.minimum(peak_torque_Nm, peak_power_W / np.maximum(w, 1e-9))
    return np.where(w <= max_speed_radps, t, 0.0)


def torque_envelope_Nm(params: VehicleParams, motor_speed_radps: np.ndarray | float) -> np.ndarray:
    """Full-load motor torque of ``params`` at the given motor speed(s) (N m)."""
    m = params.fcv_motor
    return envelope_Nm(
        m.peak_torque_Nm, m.peak_power_W, m.max_speed_rpm * 2 * math.pi / 60, motor_speed_radps
    )


def torque_map(params: VehicleParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pedal map f_T(n_m, alpha) of eq. 5 as a table: (speed_radps, pedal, torque_Nm[w, a]).

    Built from the external characteristic and the VCU's pedal progression:
    T = T_full(n_m) * alpha ** pedal_progression.
    """
    w_max = params.fcv_motor.max_speed_rpm * 2 * math.pi / 60
    w = np.linspace(0.0, L.TMAP_W_END * w_max, L.N_TMAP_W)
    a = np.linspace(0.0, 1.0, L.N_TMAP_A)
    t = torque_envelope_Nm(params, w)[:, None] * a[None, :] ** params.fcv_vcu.pedal_progression
    return w, a, t


def compile_params(params: VehicleParams) -> np.ndarray:
    """Flatten a validated parameter tree into the kernel's parameter row (length N_PARAM).

    The chassis columns are filled for every vehicle; then either the fuel cell powertrain's
    columns or the conventional powertrain's (the other powertrain's stay 0).
    """
    q = np.zeros(L.N_PARAM)
    _compile_chassis(params, q)
    if params.powertrain == "conventional":
        _compile_conventional(params, q)
    else:
        _compile_fcv(params, q)
    return q


def _compile_chassis(params: VehicleParams, q: np.ndarray) -> None:
    veh, body, sus, tire, rl = (
        params.vehicle,
        params.body,
        params.suspension,
        params.tire,
        params.road_load,
    )
    dl, br = params.driveline, params.brakes
    j_wheel_axle = 2.0 * tire.wheel_inertia_kgm2
    q[L.M] = veh.mass_kg
    q[L.M_EQ] = veh.mass_kg + j_wheel_axle / tire.radius_m**2  # undriven axle rolls with the car
    q[L.R_W] = tire.radius_m
    q[L.J_W] = j_wheel_axle
    q[L.K_S] = dl.shaft_stiffness_Nm_per_rad
    q[L.C_S] = dl.shaft_damping_Nms_per_rad
    q[L.L_WB] = veh.wheelbase_m
    q[L.A_CG] = veh.wheelbase_m * (1.0 - veh.front_axle_load_fraction)
    q[L.B_CG] = veh.wheelbase_m * veh.front_axle_load_fraction
    q[L.H_CG] = veh.cg_height_m
    q[L.DRIVEN_REAR] = 1.0 if veh.driven_axle == "rear" else 0.0
    q[L.CX_LOAD] = tire.slip_stiffness_per_load
    q[L.SIGMA] = tire.relaxation_length_m
    q[L.MU] = tire.peak_friction
    q[L.C_T] = tire.carcass_damping_Ns_per_m
    q[L.F_RR] = tire.rolling_resistance
    q[L.HALF_RHO_CDA] = 0.5 * body.air_density_kg_m3 * body.drag_coefficient * body.frontal_area_m2
    q[L.RL_ON] = 1.0 if rl.active else 0.0
    q[L.RL_F0] = rl.f0_N or 0.0
    q[L.RL_F1] = rl.f1_N_per_mps or 0.0
    q[L.RL_F2] = rl.f2_N_per_mps2 or 0.0
    q[L.AUX] = veh.auxiliary_power_W
    q[L.MS] = veh.mass_kg * body.sprung_mass_fraction
    q[L.IY] = body.pitch_inertia_kgm2
    q[L.KF] = sus.front_stiffness_N_per_m
    q[L.KR] = sus.rear_stiffness_N_per_m
    q[L.CF] = sus.front_damping_Ns_per_m
    q[L.CR] = sus.rear_damping_Ns_per_m
    q[L.ANTI_SQUAT] = sus.anti_squat
    q[L.ANTI_DIVE] = sus.anti_dive
    q[L.BR_PMAX] = br.max_pressure_Pa
    q[L.BR_GAIN] = br.torque_per_pressure_Nm_per_Pa
    q[L.BR_FRONT] = br.front_bias
    q[L.BR_TAU] = br.pressure_time_constant_s


def _compile_fcv(params: VehicleParams, q: np.ndarray) -> None:
    red, mot, fc = params.fcv_reducer, params.fcv_motor, params.fcv_fuel_cell
    bat, dc, vcu = params.fcv_battery, params.fcv_dcdc, params.fcv_vcu
    q[L.J_IN] = (mot.rotor_inertia_kgm2 + red.input_inertia_kgm2) * red.ratio**2
    q[L.RATIO] = red.ratio
    q[L.ETA_RED] = red.efficiency
    q[L.MOT_TAU] = mot.time_constant_s
    q[L.MOT_TPK] = mot.peak_torque_Nm
    q[L.MOT_PPK] = mot.peak_power_W
    q[L.MOT_WMAX] = mot.max_speed_rpm * 2 * math.pi / 60
    q[L.MOT_RG_T] = mot.regen_peak_torque_Nm
    q[L.MOT_RG_P] = mot.regen_peak_power_W
    q[L.FC_N] = fc.cell_count
    q[L.FC_AREA] = fc.active_area_cm2
    q[L.FC_PMAX] = fc.max_power_W
    q[L.FC_UOC] = fc.open_circuit_voltage_V
    q[L.FC_TAFEL] = fc.tafel_slope_V
    q[L.FC_J0] = fc.exchange_current_density_A_per_cm2
    q[L.FC_RASR] = fc.area_specific_resistance_ohm_cm2
    q[L.FC_JLIM] = fc.limiting_current_density_A_per_cm2
    q[L.FC_BCONC] = fc.concentration_coefficient_V
    q[L.FC_IDLE] = fc.idle_power_W
    q[L.FC_TAU] = fc.time_constant_s
    q[L.FC_UP] = fc.ramp_up_W_per_s
    q[L.FC_DOWN] = fc.ramp_down_W_per_s
    q[L.BOP0] = fc.bop_base_W
    q[L.BOP1] = fc.bop_per_A_W
    q[L.BOP2] = fc.bop_per_A2_W
    q[L.FC_ICAP] = min(fc.max_net_power_current_A(), dc.max_input_current_A)
    q[L.BAT_Q] = bat.capacity_Ah * 3600.0
    q[L.BAT_NS] = bat.cells_series
    q[L.BAT_R0] = bat.r0_ohm
    q[L.BAT_NRC] = len(bat.rc_pairs)
    for k in range(3):
        if k < len(bat.rc_pairs):
            q[L.RC_R1 + k] = bat.rc_pairs[k].r_ohm
            q[L.RC_TAU1 + k] = bat.rc_pairs[k].r_ohm * bat.rc_pairs[k].c_F
        else:
            q[L.RC_TAU1 + k] = 1.0  # unused pair: a harmless time constant
    q[L.BAT_PDIS] = bat.max_discharge_power_W
    q[L.BAT_PCHG] = bat.max_charge_power_W
    q[L.BAT_IMAX] = bat.max_current_A
    q[L.SOC_MIN] = bat.soc_min
    q[L.SOC_MAX] = bat.soc_max
    q[L.DC_PRATED] = dc.rated_power_W
    q[L.VCU_PROG] = vcu.pedal_progression
    q[L.VCU_RATE] = vcu.torque_rate_limit_Nm_per_s
    q[L.VCU_AJ_TAU] = vcu.antijerk_time_constant_s
    q[L.VCU_AD_K] = vcu.active_damping_gain_Nms_per_rad
    q[L.VCU_COAST_T] = vcu.coast_regen_torque_Nm
    q[L.VCU_COAST_V] = vcu.coast_regen_full_speed_kph
    q[L.VCU_REGEN_VMIN] = vcu.regen_min_speed_kph
    q[L.VCU_CREEP_T] = vcu.creep_torque_Nm
    q[L.VCU_CREEP_V] = vcu.creep_speed_kph
    q[L.VCU_SOC_T] = vcu.soc_target
    q[L.VCU_SOC_K] = vcu.soc_gain
    q[L.VCU_VMAX] = vcu.max_speed_kph
    # tables on uniform grids
    q[L.OCV0 : L.OCV0 + L.N_OCV] = _resample(bat.ocv_soc, bat.ocv_V_per_cell, L.N_OCV)
    q[L.DCDC0 : L.DCDC0 + L.N_DCDC] = _resample(
        dc.efficiency_load_fraction, dc.efficiency, L.N_DCDC
    )
    em = mot.efficiency_map
    eff = np.asarray(em.efficiency, float)
    ws = np.linspace(0.0, 1.0, L.N_EFF_W)
    ts = np.linspace(0.0, 1.0, L.N_EFF_T)
    by_speed = np.array(
        [np.interp(ws, em.speed_fraction, eff[:, c]) for c in range(eff.shape[1])]
    ).T
    grid = np.array([np.interp(ts, em.torque_fraction, row) for row in by_speed])
    q[L.EFF0 : L.EFF0 + L.N_EFF_W * L.N_EFF_T] = grid.ravel()
    q[L.TMAP0 : L.TMAP0 + L.N_TMAP_W * L.N_TMAP_A] = torque_map(params)[2].ravel()
    # inverse of the fuel cell's net-power curve on its rising branch, Newton's starting guess
    i_samples = np.linspace(0.0, q[L.FC_ICAP], 4001)
    p_samples = fc.net_power(i_samples)
    q[L.FC_PCAP] = p_samples[-1]
    p_grid = np.linspace(0.0, p_samples[-1], L.N_FCINV)
    q[L.FCINV0 : L.FCINV0 + L.N_FCINV] = np.interp(p_grid, p_samples, i_samples)


def engine_speed_grid(params: VehicleParams) -> np.ndarray:
    """Engine speeds (rad/s) of the compiled engine tables: 0 .. 1.2 x the rev limit."""
    w_end = 1.2 * params.conv_engine.rev_limit_rpm * RPM
    return np.linspace(0.0, w_end, L.N_EW)


def fuel_flow_table(params: VehicleParams) -> np.ndarray:
    """Fuel mass flow (kg/s) over the engine speed grid x fuelled load 0..1 (N_EW x N_EL).

    From the BSFC map at the brake torque the load gives (load x (full load + friction) -
    friction); below the map's lowest torque the flow follows the Willans line (linear in
    indicated torque) to zero at zero indicated torque.
    """
    eng = params.conv_engine
    w = engine_speed_grid(params)
    rpm = w / RPM
    t_full = eng.full_load_torque_Nm(rpm)
    t_fric = np.interp(rpm, eng.speed_rpm, eng.friction_torque_Nm)
    loads = np.linspace(0.0, 1.0, L.N_EL)
    bsfc = np.asarray(eng.bsfc_g_per_kWh, float)
    t_low = eng.bsfc_torque_Nm[0]

    def bsfc_at(n_rpm: float, torque: float) -> float:
        by_speed = np.array([np.interp(n_rpm, eng.bsfc_speed_rpm, bsfc[:, c]) for c in
                             range(bsfc.shape[1])])  # fmt: skip
        return float(np.interp(torque, eng.bsfc_torque_Nm, by_speed))

    table = np.zeros((L.N_EW, L.N_EL))
    for i in range(L.N_EW):
        t_ind_full = t_full[i] + t_fric[i]
        low = bsfc_at(rpm[i], t_low) * t_low * w[i] / 3.6e9  # kg/s at the map's lowest torque
        for j, load in enumerate(loads):
            t_b = load * t_ind_full - t_fric[i]
            if t_b >= t_low:
                table[i, j] = bsfc_at(rpm[i], t_b) * t_b * w[i] / 3.6e9
            else:
                table[i, j] = low * (t_b + t_fric[i]) / (t_low + t_fric[i])
    return table


def converter_tables(params: VehicleParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(speed ratio grid, capacity 1/K^2 in N m/(rad/s)^2, torque ratio) on N_SR points 0..1;
    the capacity falls linearly from the last tabulated speed ratio to zero at 1."""
    tc = params.conv_torque_converter
    sr = np.linspace(0.0, 1.0, L.N_SR)
    k_si = np.asarray(tc.capacity_factor_rpm_per_sqrtNm, float) * RPM  # (rad/s) / sqrt(N m)
    cap = np.interp(sr, [*tc.speed_ratio, 1.0], [*(1.0 / k_si**2), 0.0])
    tr = np.interp(sr, [*tc.speed_ratio, 1.0], [*tc.torque_ratio, 1.0])
    return sr, cap, tr


def _compile_conventional(params: VehicleParams, q: np.ndarray) -> None:
    eng, tc, tr = params.conv_engine, params.conv_torque_converter, params.conv_transmission
    sched = tr.shift_schedule
    n_gears = len(tr.gear_ratios)
    q[L.PT_CONV] = 1.0
    q[L.RATIO] = tr.final_drive_ratio
    q[L.ETA_RED] = tr.final_drive_efficiency
    q[L.J_IN] = tr.output_inertia_kgm2 * tr.final_drive_ratio**2
    q[L.E_J] = eng.inertia_kgm2
    q[L.E_PROG] = eng.pedal_progression
    q[L.E_TAU_M] = eng.manifold_time_constant_s
    q[L.E_WREF] = eng.manifold_reference_speed_rpm * RPM
    q[L.E_TAU_T] = eng.turbo_time_constant_s
    q[L.E_BSHARE] = eng.turbo_boost_share
    q[L.E_WIDLE] = eng.idle_speed_rpm * RPM
    q[L.E_KP] = eng.idle_kp_per_rpm
    q[L.E_KI] = eng.idle_ki_per_rpm_s
    q[L.E_BAND] = eng.idle_active_band_rpm
    q[L.E_ACC_ETA] = eng.accessory_efficiency
    q[L.E_LHV] = eng.fuel_lhv_J_per_kg
    q[L.E_WLIM] = eng.rev_limit_rpm * RPM
    q[L.E_WLIM_BAND] = eng.rev_limit_band_rpm * RPM
    q[L.E_WCUT] = eng.overrun_cut_rpm * RPM
    q[L.E_WRES] = eng.overrun_resume_rpm * RPM
    q[L.E_VMAX] = eng.governor_speed_kph
    w = engine_speed_grid(params)
    q[L.E_WTAB] = w[-1]
    t_full = eng.full_load_torque_Nm(w / RPM)
    t_fric = np.interp(w / RPM, eng.speed_rpm, eng.friction_torque_Nm)
    q[L.ETQ0 : L.ETQ0 + L.N_EW] = t_full + t_fric
    q[L.EFR0 : L.EFR0 + L.N_EW] = t_fric
    q[L.EFUEL0 : L.EFUEL0 + L.N_EW * L.N_EL] = fuel_flow_table(params).ravel()
    q[L.TC_JT] = tc.turbine_inertia_kgm2
    q[L.TCC_MIN_GEAR] = tc.lockup_min_gear
    q[L.TCC_ON_KPH] = tc.lockup_engage_kph
    q[L.TCC_OFF_KPH] = tc.lockup_release_kph
    q[L.TCC_REL_PEDAL] = tc.lockup_release_pedal
    q[L.TCC_TENG] = tc.lockup_engage_time_s
    q[L.TCC_CMAX] = tc.lockup_capacity_Nm
    q[L.TCC_K] = tc.lockup_slip_gain_Nm_per_rpm / RPM
    _, cap, ratio = converter_tables(params)
    q[L.TCAP0 : L.TCAP0 + L.N_SR] = cap
    q[L.TTR0 : L.TTR0 + L.N_SR] = ratio
    q[L.TR_N] = n_gears
    q[L.TR_FILL] = tr.fill_time_s
    q[L.TR_TP] = tr.torque_phase_s
    q[L.TR_TIP] = tr.inertia_phase_s
    q[L.TR_RED] = tr.torque_reduction
    q[L.KD_PEDAL] = sched.kickdown_pedal
    q[L.KD_WMAX] = sched.kickdown_max_rpm * RPM
    q[L.GR0 : L.GR0 + n_gears] = tr.gear_ratios
    q[L.GEFF0 : L.GEFF0 + n_gears] = tr.gear_efficiency
    q[L.TCC_SLIP0 : L.TCC_SLIP0 + n_gears] = np.asarray(tc.lockup_slip_rpm, float) * RPM
    for k in range(n_gears - 1):
        q[L.SUP0 + k * L.N_SP : L.SUP0 + (k + 1) * L.N_SP] = _resample(
            sched.pedal, sched.up_kph[k], L.N_SP
        )
        q[L.SDN0 + k * L.N_SP : L.SDN0 + (k + 1) * L.N_SP] = _resample(
            sched.pedal, sched.down_kph[k], L.N_SP
        )


class VehicleState:
    """Named, read-only views of the state columns: ``state.speed_mps`` is an array of length n."""

    __slots__ = ("_x",)

    def __init__(self, x: np.ndarray) -> None:
        self._x = x

    def __getattr__(self, name: str) -> np.ndarray:
        try:
            col = self._x[:, L.STATE_INDEX[name]]
        except KeyError:
            raise AttributeError(
                f"no state field {name!r}; fields: {', '.join(L.STATE_FIELDS)}"
            ) from None
        col = col.view()
        col.flags.writeable = False
        return col

    def __dir__(self) -> list[str]:
        return list(L.STATE_FIELDS)

    def row(self, i: int = 0) -> dict[str, float]:
        """All fields of vehicle i as plain floats (for streaming and logging)."""
        return dict(zip(L.STATE_FIELDS, self._x[i].tolist(), strict=True))


def _vehicle_indices(only: np.ndarray, n: int) -> np.ndarray:
    """``only`` as the kernel's row list: integers in [0, n), ascending, each once."""
    rows = np.asarray(only)
    if rows.ndim != 1 or (rows.size and not np.issubdtype(rows.dtype, np.integer)):
        raise ValueError(f"only must be a 1-D array of vehicle indices, got {only!r}")
    rows = np.array(rows, dtype=np.int64)  # a writable copy: the kernel's one signature
    if rows.size and (rows[0] < 0 or rows[-1] >= n or np.any(np.diff(rows) <= 0)):
        raise ValueError(f"only must list vehicle indices in [0, {n}) in ascending order")
    return rows


def _pedal_array(name: str, value: object, n: int) -> np.ndarray | float:
    if isinstance(value, (str, bytes, bool)) or value is None:
        raise ValueError(f"{name} must be a number in [0, 1], got {value!r}")
    if isinstance(value, (int, float)):
        f = float(value)
        if not 0.0 <= f <= 1.0:  # also rejects NaN
            raise ValueError(f"{name} must be a number in [0, 1], got {value!r}")
        return f
    arr = np.asarray(value, dtype=float)
    if arr.shape not in ((n,), ()):
        raise ValueError(
            f"{name} must be a scalar or an array of length {n}, got shape {arr.shape}"
        )
    bad = ~((arr >= 0.0) & (arr <= 1.0))
    if bad.any():
        first = np.flatnonzero(np.atleast_1d(bad))[0]
        raise ValueError(
            f"{name} must be in [0, 1] for every vehicle, got {np.atleast_1d(arr)[first]!r} "
            f"for vehicle {first}"
        )
    return arr


class VehicleModel:
    """n vehicles with fixed step ``dt_s``; ``params`` is one set or one per vehicle (fuel cell
    and conventional vehicles may be mixed)."""

    def __init__(
        self,
        params: VehicleParams | Sequence[VehicleParams],
        n: int = 1,
        dt_s: float = 0.001,
    ) -> None:
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        if not (isinstance(dt_s, (int, float)) and 1e-5 <= dt_s <= 0.01):
            raise ValueError(f"dt_s must be a number in [1e-5, 0.01] s, got {dt_s!r}")
        plist = [params] if isinstance(params, VehicleParams) else list(params)
        if len(plist) not in (1, n):
            raise ValueError(f"give one parameter set or n = {n}, got {len(plist)}")
        self.params: list[VehicleParams] = plist
        self.n = n
        self.dt_s = float(dt_s)
        # each distinct parameter set compiled once; the kernel gets the distinct rows and each
        # vehicle's row (so its per-call constants are formed once per run of vehicles on one)
        index: dict[int, int] = {}
        for pp in plist:
            index.setdefault(id(pp), len(index))
        distinct = {id(pp): pp for pp in plist}
        self._p_rows = np.ascontiguousarray(
            np.stack([compile_params(distinct[key]) for key in index])
        )
        row = np.array([index[id(pp)] for pp in plist], dtype=np.int64)
        self._param_row = np.broadcast_to(row, (n,)).copy()  # (writable: one kernel signature)
        self.p = self._p_rows if len(index) == len(plist) else self._p_rows[row]
        self.x = np.zeros((n, L.N_STATE))
        self.env = np.zeros((n, L.N_ENV))
        self._pedals = np.zeros((n, 2))
        self._every_vehicle = np.arange(n)
        self.state = VehicleState(self.x)
        self.reset()

    # ---- set-up
    def reset(
        self, speed_kph: float | np.ndarray = 0.0, soc: float | np.ndarray | None = None
    ) -> None:
        """Start again at ``speed_kph`` in steady state (time 0, energy counters 0, road flat)."""
        v = np.broadcast_to(np.asarray(speed_kph, float) / 3.6, (self.n,)).copy()
        if not np.all(np.isfinite(v)) or np.any(v < 0) or np.any(v > 250 / 3.6):
            raise ValueError(f"speed_kph must be within [0, 250], got {speed_kph!r}")
        if soc is None:  # (a conventional vehicle has no battery state: 0)
            soc_arr = np.array([pp.vehicle.initial_soc or 0.0 for pp in self.params], float)
            soc_arr = np.broadcast_to(soc_arr, (self.n,)).copy()
        else:
            soc_arr = np.broadcast_to(np.asarray(soc, float), (self.n,)).copy()
            if not np.all((soc_arr > 0.0) & (soc_arr < 1.0)):
                raise ValueError(f"soc must be within (0, 1), got {soc!r}")
        settle(self.x, self.p, v, soc_arr)
        self._kinetic0 = self.kinetic_energy_J()
        self.env[:] = 0.0
        self._pedals[:] = 0.0

    def set_road(
        self,
        grade_rad: float | np.ndarray | None = None,
        wind_mps: float | np.ndarray | None = None,
        z_front_m: float | np.ndarray | None = None,
        z_rear_m: float | np.ndarray | None = None,
    ) -> None:
        """Road grade (rad, + uphill), head wind (m/s), road heights under the axles (m, + up)."""
        for col, val, name in (
            (L.GRADE, grade_rad, "grade_rad"),
            (L.WIND, wind_mps, "wind_mps"),
            (L.ZROAD_F, z_front_m, "z_front_m"),
            (L.ZROAD_R, z_rear_m, "z_rear_m"),
        ):
            if val is None:
                continue
            arr = np.asarray(val, float)
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite, got {val!r}")
            self.env[:, col] = arr

    # ---- stepping
    def step(
        self,
        throttle: float | np.ndarray,
        brake: float | np.ndarray = 0.0,
        n_steps: int = 1,
        only: np.ndarray | None = None,
    ) -> VehicleState:
        """Advance all vehicles by ``n_steps`` steps of ``dt_s`` with these pedals held; with
        ``only`` (vehicle indices, ascending), just those: the others keep their state as it is
        (each vehicle's step is its own, so the ones stepped come out the same either way)."""
        th = _pedal_array("throttle", throttle, self.n)
        br = _pedal_array("brake", brake, self.n)
        if not isinstance(n_steps, int) or n_steps < 1:
            raise ValueError(f"n_steps must be a positive integer, got {n_steps!r}")
        rows = self._every_vehicle if only is None else _vehicle_indices(only, self.n)
        self._pedals[:, 0] = th
        self._pedals[:, 1] = br
        advance(
            self.x, self._p_rows, self._param_row, self._pedals, self.env, self.dt_s, n_steps, rows
        )
        return self.state

    # ---- helpers for drivers
    def hold_throttle(self) -> np.ndarray:
        """Pedal position that produces the current drive torque at the current speed: the
        motor torque for a fuel cell vehicle, the engine's air charge for a conventional one."""
        q = np.broadcast_to(self.p, (self.n, self.p.shape[1]))
        conv = q[:, L.PT_CONV] > 0.5
        with np.errstate(divide="ignore", invalid="ignore"):
            t_full = envelope_Nm(
                q[:, L.MOT_TPK], q[:, L.MOT_PPK], q[:, L.MOT_WMAX], self.x[:, L.WM]
            )
            frac = np.clip(np.maximum(self.x[:, L.TQ_M], 0.0) / np.maximum(t_full, 1e-9), 0, 1)
            fcv_pedal = frac ** (1.0 / q[:, L.VCU_PROG])
            z = self.x[:, L.E_ZLOAD]
            demand = np.clip((self.x[:, L.E_LOAD] - z) / (1.0 - z), 0.0, 1.0)
            conv_pedal = demand ** (1.0 / q[:, L.E_PROG])
        return np.where(conv, conv_pedal, fcv_pedal)

    def throttle_for_wheel_force(self, force_N: np.ndarray | float) -> np.ndarray:
        """Steady-state pedal that makes a driving force at the wheels (N, + forward) from each
        conventional vehicle's present state: its engaged gear, the converter's present torque
        ratio (1 once locked up), the engine speed's full-load torque (a driver's feedforward;
        0 for fuel cell vehicles, whose pedal map is their motor's)."""
        x = self.x
        q = np.broadcast_to(self.p, (self.n, self.p.shape[1]))
        conv = q[:, L.PT_CONV] > 0.5
        out = np.zeros(self.n)
        if not conv.any():
            return out
        force = np.broadcast_to(np.asarray(force_N, float), (self.n,))[conv]
        qc, xc = q[conv], x[conv]
        idx = np.arange(len(xc))
        gear = np.clip(xc[:, L.GEAR].astype(int), 1, L.MAX_GEARS) - 1
        ratio = qc[idx, L.GR0 + gear] * qc[:, L.RATIO]
        eta = qc[idx, L.GEFF0 + gear] * qc[:, L.ETA_RED]
        t_turbine = np.maximum(force, 0.0) * qc[:, L.R_W] / (ratio * eta)
        t_pump = xc[:, L.TC_TP]
        multiplied = (xc[:, L.TCC_LOCK] < 0.5) & (t_pump > 1.0)
        torque_ratio = np.where(multiplied, xc[:, L.TC_TT] / np.where(multiplied, t_pump, 1.0), 1)
        t_engine = t_turbine / np.maximum(torque_ratio, 1.0)
        demand = np.clip(t_engine / np.maximum(xc[:, L.E_TMAX], 1e-6), 0.0, 1.0)
        out[conv] = demand ** (1.0 / qc[:, L.E_PROG])
        return out

    @property
    def powertrains(self) -> list[str]:
        """Each vehicle's powertrain, ``"fcv"`` or ``"conventional"``."""
        names: list[str] = [pp.powertrain for pp in self.params]
        return names * self.n if len(names) == 1 else names

    def state_fields(self, i: int = 0) -> tuple[str, ...]:
        """The state fields that apply to vehicle i's powertrain (the others stay 0 for it):
        no engine fields for a fuel cell vehicle, no fuel cell, battery or VCU fields for a
        conventional one (:data:`sim_core.layout.POWERTRAIN_STATE_FIELDS`)."""
        return L.POWERTRAIN_STATE_FIELDS[self.powertrains[i]]

    def kinetic_energy_J(self) -> np.ndarray:
        """Translational + rotational kinetic energy of each vehicle (J)."""
        x = self.x
        pq = np.broadcast_to(self.p, (self.n, self.p.shape[1]))
        w_in = x[:, L.WM] / pq[:, L.RATIO]
        energy: np.ndarray = (
            0.5 * pq[:, L.M_EQ] * x[:, L.V] ** 2
            + 0.5 * pq[:, L.J_W] * x[:, L.WW] ** 2
            + 0.5 * pq[:, L.J_IN] * w_in**2
            + 0.5 * pq[:, L.E_J] * x[:, L.WE] ** 2
            + 0.5 * pq[:, L.TC_JT] * x[:, L.WT] ** 2
        )
        return energy

    def energy_balance(self) -> dict[str, np.ndarray]:
        """Energy since reset (J): sources, sinks, kinetic-energy gain and the residual.

        residual = (hydrogen LHV + battery chemical energy + fuel LHV) - (all losses and work
        done) - (kinetic energy gained); it is zero up to rounding when the model conserves
        energy. Each powertrain's own terms are 0 for the other.
        """
        x = self.x
        kinetic = self.kinetic_energy_J() - self._kinetic0
        sources = x[:, L.E_H2] + x[:, L.E_BCHEM] + x[:, L.E_FUEL]
        sink_names = (
            "e_fc_loss_J", "e_bop_J", "e_dcdc_loss_J", "e_battery_loss_J", "e_aux_J",
            "e_motor_loss_J", "e_reducer_loss_J", "e_shaft_J", "e_tyre_J", "e_brake_J",
            "e_aero_J", "e_rolling_J", "e_grade_J", "e_engine_loss_J", "e_converter_loss_J",
            "e_gearbox_loss_J", "e_clutch_J",
        )  # fmt: skip
        sinks = {k: x[:, L.STATE_INDEX[k]].copy() for k in sink_names}
        out: dict[str, np.ndarray] = {"sources_J": sources, "kinetic_J": kinetic, **sinks}
        out["residual_J"] = sources - sum(sinks.values()) - kinetic
        return out
