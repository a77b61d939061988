"""Each component alone: analytic solutions of its step function."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_core import layout as L
from sim_core.components import battery, body, dcdc, driveline, fuel_cell, motor, tyre, vcu
from sim_core.components._util import lag_factor
from sim_core.model import compile_params, torque_envelope_Nm
from sim_core.params import load_vehicle

PARAMS = load_vehicle("fcv_midsize")
Q = compile_params(PARAMS)


# ---- per-call constants of the kernel ---------------------------------------------------------
def _assert_fields(constants: Any, expected: dict[str, float], nested: str = "") -> None:
    assert set(expected) | ({nested} - {""}) == set(constants._fields)
    for name, want in expected.items():
        assert getattr(constants, name) == pytest.approx(want, rel=1e-14), name


def test_chassis_constants_are_the_quotients_they_replace() -> None:
    from sim_core.kernel import chassis_constants

    dt, grade = 1e-3, 0.05
    mass, n_total = Q[L.M], Q[L.M] * L.G * math.cos(grade)
    n_d = 0.6 * n_total  # any driven-axle load: the deflection limit does not depend on it
    k_t, f_max = Q[L.CX_LOAD] * n_d / Q[L.SIGMA], Q[L.MU] * n_d
    expected = {
        "inv_dt": 1 / dt, "inv_ratio": 1 / Q[L.RATIO], "ratio_eta": Q[L.RATIO] * Q[L.ETA_RED],
        "ratio_per_eta": Q[L.RATIO] / Q[L.ETA_RED], "inv_sigma": 1 / Q[L.SIGMA],
        "k_t_per_load": k_t / n_d, "u_lim": 2 * f_max / k_t, "inv_radius": 1 / Q[L.R_W],
        "dt_per_jw": dt / Q[L.J_W], "jw_per_dt": Q[L.J_W] / dt, "dt_per_meq": dt / Q[L.M_EQ],
        "meq_per_dt": Q[L.M_EQ] / dt, "dt_per_jin": dt / Q[L.J_IN], "n_total": n_total,
        "n_front_static": n_total * Q[L.B_CG] / Q[L.L_WB],
        "transfer": mass * Q[L.H_CG] / Q[L.L_WB], "g_sin": L.G * math.sin(grade),
        "f_grade": mass * L.G * math.sin(grade), "inv_ms": 1 / Q[L.MS], "inv_iy": 1 / Q[L.IY],
    }  # fmt: skip
    _assert_fields(chassis_constants(Q, dt, math.sin(grade), math.cos(grade)), expected)


def test_fcv_constants_are_the_quotients_they_replace() -> None:
    from sim_core.kernel import fcv_constants

    dt = 2e-3
    c = fcv_constants(Q, dt)
    coast_span = max(Q[L.VCU_COAST_V] - Q[L.VCU_REGEN_VMIN], 0.5)
    _assert_fields(
        c,
        {
            "k_motor": lag_factor(dt, Q[L.MOT_TAU]), "k_fc": lag_factor(dt, Q[L.FC_TAU]),
            "k_aj": lag_factor(dt, Q[L.VCU_AJ_TAU]), "e_rc1": math.exp(-dt / Q[L.RC_TAU1]),
            "e_rc2": math.exp(-dt / Q[L.RC_TAU1 + 1]), "e_rc3": math.exp(-dt / Q[L.RC_TAU1 + 2]),
            "inv_tmap_w": 1 / (L.TMAP_W_END * Q[L.MOT_WMAX]), "inv_creep_v": 1 / Q[L.VCU_CREEP_V],
            "inv_coast_span": 1 / coast_span, "inv_fade_span": 1 / max(Q[L.VCU_REGEN_VMIN], 0.5),
            "ratio_per_eta": Q[L.RATIO] / Q[L.ETA_RED], "eta_per_ratio": Q[L.ETA_RED] / Q[L.RATIO],
            "inv_wmax": 1 / Q[L.MOT_WMAX], "inv_tpk": 1 / Q[L.MOT_TPK],
            "inv_prated": 1 / Q[L.DC_PRATED], "half_per_r0": 0.5 / Q[L.BAT_R0],
            "dt_per_q": dt / Q[L.BAT_Q], "h2_per_amp": fuel_cell.hydrogen_flow(Q[L.FC_N], 1.0),
        },
        nested="stack",
    )  # fmt: skip
    area, j0 = Q[L.FC_AREA], Q[L.FC_J0]
    _assert_fields(
        c.stack,
        {
            "n_cells": Q[L.FC_N], "u_oc": Q[L.FC_UOC], "tafel": Q[L.FC_TAFEL],
            "asinh_per_amp": 1 / (2 * j0 * area), "ohm_per_amp": Q[L.FC_RASR] / area,
            "conc_per_amp": 1 / (Q[L.FC_JLIM] * area), "b_conc": Q[L.FC_BCONC],
            "inv_area": 1 / area, "w2": (2 * j0) ** 2, "j_lim": Q[L.FC_JLIM],
            "r_asr": Q[L.FC_RASR], "g2_scale": Q[L.FC_N] / area,
            "g3_scale": Q[L.FC_N] / area**2, "bop1": Q[L.BOP1], "bop2": Q[L.BOP2],
            "i_cap": Q[L.FC_ICAP],
        },
    )  # fmt: skip


def test_pedal_and_brake_release_shares() -> None:
    assert [vcu.pedal_released(x) for x in (0.0, 0.01, 0.02, 0.5)] == [1.0, 0.5, 0.0, 0.0]
    assert vcu.brake_released(0.0) == 1.0 and vcu.brake_released(0.05) == 0.0
    assert vcu.brake_released(0.025) == pytest.approx(0.5)


# ---- battery --------------------------------------------------------------------------------
@pytest.mark.parametrize("dt", [1e-4, 1e-3, 0.5, 5.0])  # the last two exceed tau = 2 s
def test_rc_pair_step_response_is_exact_for_any_dt(dt: float) -> None:
    r, c, current = 0.04, 50.0, 80.0
    tau = r * c
    decay = math.exp(-dt / tau)
    v = 0.0
    for k in range(1, 41):
        v = battery.rc_update(v, current, r, decay)
        expected = current * r * (1.0 - math.exp(-k * dt / tau))
        assert v == pytest.approx(expected, rel=1e-12, abs=1e-15)


@given(
    st.floats(200.0, 400.0), st.floats(0.01, 0.5), st.floats(-30000.0, 60000.0)
)  # fmt: skip
def test_terminal_current_delivers_the_requested_power(v_eff: float, r0: float, p: float) -> None:
    if p > v_eff**2 / (4 * r0):
        return  # beyond the maximum transferable power, checked separately
    i = battery.terminal_current(v_eff, r0, p)
    assert i * (v_eff - i * r0) == pytest.approx(p, rel=1e-9, abs=1e-6)
    assert i * p >= 0  # discharge current for discharge power, charge for charge


def test_terminal_current_saturates_at_maximum_power() -> None:
    v_eff, r0 = 300.0, 0.1
    i = battery.terminal_current(v_eff, r0, 1e9)
    assert i == pytest.approx(v_eff / (2 * r0))


def test_soc_coulomb_counting() -> None:
    soc = 0.6
    for _ in range(3600):
        soc = battery.soc_update(soc, 4.0, 1.0, 4.0 * 3600.0)  # 1 C for one hour
    assert soc == pytest.approx(-0.4, abs=1e-12)


# ---- fuel cell ------------------------------------------------------------------------------
def test_kernel_cell_voltage_matches_parameter_model() -> None:
    fc = PARAMS.fcv_fuel_cell
    for j in np.linspace(0.0, 2.7, 28):
        assert fuel_cell.cell_voltage(Q, j) == pytest.approx(float(fc.cell_voltage(j)), rel=1e-13)


def test_asinh_equals_the_c_librarys_to_two_ulp() -> None:
    from sim_core.components._util import asinh

    for x in np.concatenate([[0.0, 1e-300, 0.5, 1.0], np.geomspace(1e-6, 1e9, 4000)]):
        want = math.asinh(float(x))
        assert abs(asinh(float(x)) - want) <= 2 * math.ulp(want), x


def test_stack_voltage_is_the_cell_voltage_times_the_cells() -> None:
    fc = PARAMS.fcv_fuel_cell
    for i in np.linspace(0.0, Q[L.FC_ICAP], 50):
        per_cell = float(fc.cell_voltage(i / fc.active_area_cm2))
        assert fuel_cell.stack_voltage(Q, i) == pytest.approx(fc.cell_count * per_cell, rel=1e-13)


def test_polarization_curve_shape() -> None:
    j = np.linspace(0.0, 2.79, 500)
    u = np.array([fuel_cell.cell_voltage(Q, x) for x in j])
    assert u[0] == pytest.approx(PARAMS.fcv_fuel_cell.open_circuit_voltage_V)
    assert np.all(np.diff(u) < 0)  # voltage falls monotonically with current density
    assert 0.55 < fuel_cell.cell_voltage(Q, 1.5) < 0.75


@given(st.floats(0.0, 1.0))
# No per-example deadline: on a cold numba cache the first example includes compiling the
# solver, far beyond Hypothesis's default 200 ms, and the test is about results, not speed.
@settings(max_examples=200, deadline=None)
def test_stack_current_solve_on_rising_branch(frac: float) -> None:
    p_target = frac * PARAMS.fcv_fuel_cell.max_power_W  # the range energy management asks for
    i = fuel_cell.current_for_net_power(Q, p_target)
    assert 0.0 <= i <= Q[L.FC_ICAP] + 1e-9
    if p_target == 0.0:
        assert i == 0.0  # no request: no stack current
        return
    p = float(PARAMS.fcv_fuel_cell.net_power(i))
    assert p == pytest.approx(p_target, rel=1e-8, abs=1e-3)


def test_stack_current_solve_near_the_peak() -> None:
    # above the rating, towards the curve's flat peak, the inverse is ill-conditioned: the solve
    # stays on the rising branch and within 0.1 % in power
    for frac in (0.97, 0.99, 0.999, 1.0):
        i = fuel_cell.current_for_net_power(Q, frac * Q[L.FC_PCAP])
        assert i <= Q[L.FC_ICAP]
        p = float(PARAMS.fcv_fuel_cell.net_power(i))
        assert p == pytest.approx(frac * Q[L.FC_PCAP], rel=1e-3)


def _operating_point(p_target: float) -> tuple[float, float, float]:
    """(current, exact net power there, stack voltage there) of the full solve for p_target."""
    fc = PARAMS.fcv_fuel_cell
    i = fuel_cell.current_for_net_power(Q, p_target)
    return i, float(fc.net_power(i)), fc.cell_count * float(fc.cell_voltage(i / fc.active_area_cm2))


@given(st.floats(0.02, 0.99), st.floats(-1.0, 1.0))
@settings(max_examples=300, deadline=None)  # deadline: see the solve test above
def test_warm_started_current_continues_from_the_last_step(frac: float, move: float) -> None:
    # from the last step's exact operating point, a request that moved by up to a few hundred
    # watts (the rate limits allow 80 W up and 400 W down per millisecond) is met to 1e-9
    i0, p0, v0 = _operating_point(frac * PARAMS.fcv_fuel_cell.max_power_W)
    p_new = p0 + move * 400.0
    i = fuel_cell.current_from_previous(Q, p_new, i0, p0, v0)
    assert i == pytest.approx(fuel_cell.current_for_net_power(Q, p_new), rel=1e-9)
    assert float(PARAMS.fcv_fuel_cell.net_power(i)) == pytest.approx(p_new, rel=1e-9)


def test_warm_start_is_accurate_or_falls_back_for_any_move() -> None:
    # moves of up to 3 % of the current, far beyond a millisecond's, over the whole rising branch:
    # the step is taken only where it stays accurate (else the full solve), also where its
    # third-order coefficient vanishes (near a fifth of the rated power for this stack)
    fc = PARAMS.fcv_fuel_cell
    for frac in np.linspace(0.005, 0.999, 120):
        i0, p0, v0 = _operating_point(frac * fc.max_power_W)
        for move in (-0.03, -0.01, -0.003, 0.003, 0.01, 0.03):
            i_true = i0 * (1.0 + move)
            i = fuel_cell.current_from_previous(Q, float(fc.net_power(i_true)), i0, p0, v0)
            assert i == pytest.approx(i_true, rel=1e-9)


def test_warm_start_falls_back_to_the_full_solve() -> None:
    i0, p0, v0 = _operating_point(60000.0)
    for p_new in (80000.0, 30000.0):  # far beyond a step: its third-order term is too large
        assert fuel_cell.current_from_previous(Q, p_new, i0, p0, v0) == (
            fuel_cell.current_for_net_power(Q, p_new)
        )
    # no previous point (the stack was off): the full solve; no request: no current
    assert fuel_cell.current_from_previous(Q, 5000.0, 0.0, 0.0, 0.0) == (
        fuel_cell.current_for_net_power(Q, 5000.0)
    )
    assert fuel_cell.current_from_previous(Q, 0.0, i0, p0, v0) == 0.0


def test_net_power_rises_up_to_the_solve_cap() -> None:
    i = np.linspace(0.0, Q[L.FC_ICAP], 2000)
    assert np.all(np.diff(PARAMS.fcv_fuel_cell.net_power(i)) > 0)
    assert Q[L.FC_PCAP] >= PARAMS.fcv_fuel_cell.max_power_W


def test_hydrogen_by_faraday() -> None:
    # 330 cells at 100 A for one hour: N I t M / (2 F)
    kg = fuel_cell.hydrogen_flow(330.0, 100.0) * 3600.0
    assert kg == pytest.approx(330 * 100 * 3600 * 2.01588e-3 / (2 * 96485.33212), rel=1e-12)
    assert kg == pytest.approx(1.2412, rel=1e-3)


def test_fuel_cell_power_lag_and_rate_limit() -> None:
    dt, tau, up = 1e-3, 0.3, 80000.0
    k = lag_factor(dt, tau)
    p = 3000.0
    trace = []
    for _ in range(5000):
        p = fuel_cell.power_response(p, 128000.0, k, up * dt, 4e5 * dt)
        trace.append(p)
    rise = np.diff(np.r_[3000.0, trace]) / dt
    assert rise.max() <= up * (1 + 1e-12)  # never faster than the air supply allows
    assert trace[-1] == pytest.approx(128000.0, rel=1e-3)
    # while not rate limited, the approach is the exact first-order lag
    p_small = fuel_cell.power_response(10000.0, 10010.0, k, up * dt, 4e5 * dt)
    assert p_small - 10000.0 == pytest.approx(10.0 * (1 - math.exp(-dt / tau)), rel=1e-12)


# ---- DC/DC ----------------------------------------------------------------------------------
@given(st.floats(150, 350), st.floats(0, 800), st.floats(0.85, 0.99), st.floats(250, 400))
def test_dcdc_power_balance_eq7(v1: float, i1: float, eff: float, v2: float) -> None:
    i2 = dcdc.output_current(v1, i1, eff, v2)
    assert v2 * i2 == pytest.approx(v1 * i1 * eff, rel=1e-12, abs=1e-9)


# ---- motor ----------------------------------------------------------------------------------
@pytest.mark.parametrize("dt", [1e-4, 1e-3, 0.01])
def test_first_order_torque_lag_is_exact(dt: float) -> None:
    tau = PARAMS.fcv_motor.time_constant_s
    k = lag_factor(dt, tau)
    t = 0.0
    for step in range(1, 200):
        t = motor.torque_lag(t, 300.0, k)
        assert t == pytest.approx(300.0 * (1 - math.exp(-step * dt / tau)), rel=1e-11)


def test_torque_map_follows_external_characteristic() -> None:
    w_max = PARAMS.fcv_motor.max_speed_rpm * 2 * math.pi / 60
    for w in np.linspace(0.0, w_max, 37):
        t, full = motor.torque_map(Q, w / (L.TMAP_W_END * w_max), 1.0)
        expected = float(torque_envelope_Nm(PARAMS, w))
        assert t == pytest.approx(full)
        # exact at grid nodes and below base speed; within the table's resolution at the corner
        assert t == pytest.approx(expected, rel=0.02)
    t_low, _ = motor.torque_map(Q, 0.1, 1.0)  # below base speed: peak torque exactly
    assert t_low == pytest.approx(PARAMS.fcv_motor.peak_torque_Nm, rel=1e-12)
    t_over, _ = motor.torque_map(Q, 1.0, 1.0)  # past max speed: no torque
    assert t_over == 0.0


def test_torque_map_is_monotone_in_pedal_and_progressive() -> None:
    pedals = np.linspace(0, 1, 101)
    torques = [motor.torque_map(Q, 0.1, a)[0] for a in pedals]
    assert np.all(np.diff(torques) >= 0)
    assert torques[0] == 0.0
    assert motor.torque_map(Q, 0.1, 0.5)[0] == pytest.approx(
        300.0 * 0.5**PARAMS.fcv_vcu.pedal_progression, rel=0.01
    )


def test_efficiency_map_range_and_electrical_power() -> None:
    eff = Q[L.EFF0 : L.EFF0 + L.N_EFF_W * L.N_EFF_T]
    assert eff.min() >= 0.85 and eff.max() <= 0.98
    assert motor.electrical_power(10000.0, 0.9) == pytest.approx(10000.0 / 0.9)
    assert motor.electrical_power(-10000.0, 0.9) == pytest.approx(-9000.0)


# ---- driveline ------------------------------------------------------------------------------
def test_reducer_loses_power_in_both_directions() -> None:
    ratio, eta = 9.0, 0.97
    w_m = 500.0
    for t_m in (100.0, -100.0):
        p_in = t_m * w_m
        p_out = driveline.gear_torque(t_m, w_m, ratio, eta) * w_m / ratio
        loss = p_in - p_out  # power in from the motor side minus power out at the wheel side
        assert loss == pytest.approx(max(abs(p_in), abs(p_out)) * (1 - eta))
        assert loss > 0


def test_shaft_torque_spring_and_damper() -> None:
    assert driveline.shaft_torque(12000.0, 20.0, 0.01, 50.0, 49.0) == pytest.approx(140.0)


# ---- tyre, Coulomb friction -------------------------------------------------------------------
def test_tyre_force_linear_then_saturating() -> None:
    n, cx, sigma, mu = 9800.0, 18.0, 0.25, 1.0
    k_t = cx * n / sigma
    small = tyre.force(1e-4, 0.0, k_t, 0.0, mu * n)
    assert small == pytest.approx(k_t * 1e-4, rel=1e-4)  # slip stiffness for small slip
    big = tyre.force(0.2, 0.0, k_t, 0.0, mu * n)
    assert big == pytest.approx(mu * n, rel=1e-6)  # saturates at the friction limit
    # steady state of the relaxation equation: u / sigma equals the slip ratio
    v, slip = 20.0, 0.03
    u_ss = slip * sigma
    assert tyre.deflection_rate(u_ss, slip * v, v, sigma) == pytest.approx(0.0, abs=1e-12)


def test_coulomb_friction_holds_and_never_reverses() -> None:
    assert tyre.coulomb_step(0.0, 500.0, 800.0, 1500.0, 1e-3) == 0.0  # static friction holds
    assert tyre.coulomb_step(0.0, -500.0, 800.0, 1500.0, 1e-3) == 0.0
    assert tyre.coulomb_step(0.01, 0.0, 8000.0, 1500.0, 1e-2) == 0.0  # stops, doesn't reverse
    v = tyre.coulomb_step(0.0, 1800.0, 300.0, 1500.0, 1e-3)
    assert v == pytest.approx(1e-3 * 1500.0 / 1500.0)


# ---- body -----------------------------------------------------------------------------------
def test_static_pitch_under_constant_moment() -> None:
    ms = Q[L.MS]
    iy, kf, kr, cf, cr, a, b = (Q[L.IY], Q[L.KF], Q[L.KR], Q[L.CF], Q[L.CR], Q[L.A_CG], Q[L.B_CG])
    m_pitch = 2000.0
    z = zd = th = thd = 0.0
    dt = 1e-3
    for _ in range(20000):
        zdd, thdd = body.pitch_accelerations(
            z, zd, th, thd, m_pitch, ms, iy, kf, kr, cf, cr, a, b, 0.0, 0.0
        )
        zd += dt * zdd
        thd += dt * thdd
        z += dt * zd
        th += dt * thd
    # statics: kf (z + a th) + kr (z - b th) = 0 and a kf (z + a th) - b kr (z - b th) = M
    mat = np.array([[kf + kr, kf * a - kr * b], [a * kf - b * kr, a * a * kf + b * b * kr]])
    z_ss, th_ss = np.linalg.solve(mat, [0.0, m_pitch])
    assert th == pytest.approx(th_ss, rel=1e-6)
    assert z == pytest.approx(z_ss, rel=1e-4, abs=1e-9)
    assert th > 0  # a positive (traction) moment pitches the nose up


def test_pitch_natural_frequency_matches_eigenvalues() -> None:
    ms, iy, kf, kr, a, b = Q[L.MS], Q[L.IY], Q[L.KF], Q[L.KR], Q[L.A_CG], Q[L.B_CG]
    stiff = np.array([[kf + kr, kf * a - kr * b], [a * kf - b * kr, a * a * kf + b * b * kr]])
    mass = np.diag([ms, iy])
    freqs = np.sort(np.sqrt(np.linalg.eigvals(np.linalg.solve(mass, stiff)).real)) / (2 * np.pi)
    # undamped response to a pitch impulse: zero crossings give the frequencies present
    z = zd = th = 0.0
    thd = 0.01
    dt = 1e-4
    ths = []
    for _ in range(int(10.0 / dt)):
        zdd, thdd = body.pitch_accelerations(
            z, zd, th, thd, 0.0, ms, iy, kf, kr, 0.0, 0.0, a, b, 0.0, 0.0
        )
        zd += dt * zdd
        thd += dt * thdd
        z += dt * zd
        th += dt * thd
        ths.append(th)
    spec = np.abs(np.fft.rfft(np.asarray(ths) * np.hanning(len(ths))))
    f = np.fft.rfftfreq(len(ths), dt)
    peak = f[np.argmax(spec)]
    assert min(abs(peak - fr) for fr in freqs) < 0.1  # within the 0.1 Hz FFT resolution
    assert 0.8 < peak < 2.5  # a passenger car's body pitch mode


def test_axle_load_transfer_under_acceleration() -> None:
    m, wb, b_cg, h = 2000.0, 2.92, 1.46, 0.52
    static = body.front_axle_load(m, 0.0, 0.0, wb, b_cg, h)
    accel = body.front_axle_load(m, 3.0, 0.0, wb, b_cg, h)
    assert static == pytest.approx(m * 9.80665 * 0.5)
    assert static - accel == pytest.approx(m * 3.0 * h / wb)


def test_aero_force_opposes_airspeed() -> None:
    assert body.aero_force(0.41, 30.0) == pytest.approx(0.41 * 900)
    assert body.aero_force(0.41, -5.0) == pytest.approx(-0.41 * 25)


# ---- VCU ------------------------------------------------------------------------------------
def test_vcu_building_blocks() -> None:
    assert vcu.rate_limit(0.0, 100.0, 1.5) == 1.5
    assert vcu.rate_limit(0.0, -100.0, 1.5) == -1.5
    assert vcu.rate_limit(0.0, 1.0, 1.5) == 1.0
    assert vcu.creep_torque(30.0, 7.0, 0.0, 0.0) == 30.0
    assert vcu.creep_torque(30.0, 7.0, 7.0, 0.0) == 0.0
    assert vcu.creep_torque(30.0, 7.0, 0.0, 0.5) == 0.0  # no creep against the brake
    assert vcu.coast_regen_torque(25.0, 20.0, 3.0, 2.0) == 0.0
    assert vcu.coast_regen_torque(25.0, 20.0, 3.0, 60.0) == 25.0
    # energy management: demand / eta, SOC correction, clipped to idle..max
    assert vcu.fc_power_request(50000.0, 0.98, 0.6, 0.6, 2.0, 3000.0, 128000.0) == pytest.approx(
        50000.0 / 0.98
    )
    assert vcu.fc_power_request(50000.0, 0.98, 0.5, 0.6, 2.0, 3000.0, 128000.0) == pytest.approx(
        50000.0 / 0.98 + 0.2 * 128000.0
    )
    assert vcu.fc_power_request(-20000.0, 0.98, 0.6, 0.6, 2.0, 3000.0, 128000.0) == 3000.0


def test_fuel_cell_intermittent_operation_has_hysteresis() -> None:
    idle, target = 3000.0, 0.6
    assert vcu.fc_run_decision(True, 1000.0, 0.66, target, idle) is False  # low load, charged
    assert vcu.fc_run_decision(True, 1000.0, 0.64, target, idle) is True  # not charged enough
    assert vcu.fc_run_decision(True, 5000.0, 0.70, target, idle) is True  # demand too high
    assert vcu.fc_run_decision(False, 5000.0, 0.63, target, idle) is False  # inside the band
    assert vcu.fc_run_decision(False, 7000.0, 0.63, target, idle) is True  # demand restarts
    assert vcu.fc_run_decision(False, 500.0, 0.59, target, idle) is True  # low SOC restarts
