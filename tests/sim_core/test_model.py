"""The whole vehicle: conservation, convergence, analytic checks, plausibility, batching."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_core import layout as L
from sim_core.model import VehicleModel
from sim_core.params import apply_overrides, load_vehicle
from tests.sim_core.published import GRAND_CHEROKEE_2019

PARAMS = load_vehicle("fcv_midsize")
G = 9.80665


def _time_to_speed(car: VehicleModel, target_mps: float, throttle: float = 1.0) -> float:
    """Time (s, interpolated between steps) at which vehicle 0 reaches target_mps."""
    st = car.state
    per_ms = round(0.001 / car.dt_s)
    prev_v, prev_t = float(st.speed_mps[0]), float(st.time_s[0])
    while st.time_s[0] < 60.0:
        car.step(throttle, 0.0, n_steps=per_ms)
        v, t = float(st.speed_mps[0]), float(st.time_s[0])
        if v >= target_mps:
            return prev_t + (target_mps - prev_v) / (v - prev_v) * (t - prev_t)
        prev_v, prev_t = v, t
    raise AssertionError("target speed not reached in 60 s")


def _drive_accel_and_brake(car: VehicleModel) -> dict[str, float]:
    """0 -> ~100 km/h at full pedal, coast, brake hard to a stop, stand.

    Returns energies (J) of vehicle 0 over the braking phase (14 s, stepped one step at a
    time): ``motor_generated`` (integral of the motor's electrical power into the bus),
    ``motor_net`` (integral of the motor's electrical power drawn, + drawn), ``fuel_cell``
    (DC/DC output into the bus), and from the accumulators ``battery_gain`` (chemical energy
    stored), ``battery_loss``, ``aux``, plus the kinetic energy when braking began and the SOC
    change.
    """
    for _ in range(10):
        car.step(1.0, 0.0, n_steps=1000)
    for _ in range(3):
        car.step(0.0, 0.0, n_steps=1000)
    st = car.state
    chem0, loss0, aux0 = (
        float(a[0]) for a in (st.e_battery_chem_J, st.e_battery_loss_J, st.e_aux_J)
    )
    soc0 = float(st.battery_soc[0])
    kinetic0 = float(car.kinetic_energy_J()[0])
    generated = net = fuel_cell = 0.0
    for _ in range(round(14.0 / car.dt_s)):
        car.step(0.0, 0.6)
        p_motor = float(st.motor_power_elec_W[0])
        generated += max(-p_motor, 0.0) * car.dt_s
        net += p_motor * car.dt_s
        fuel_cell += float(st.dcdc_output_power_W[0]) * car.dt_s
    return {
        "motor_generated": generated,
        "motor_net": net,
        "fuel_cell": fuel_cell,
        "battery_gain": chem0 - float(st.e_battery_chem_J[0]),  # + discharge: a fall is a gain
        "battery_loss": float(st.e_battery_loss_J[0]) - loss0,
        "aux": float(st.e_aux_J[0]) - aux0,
        "kinetic_at_brake": kinetic0,
        "soc_gain": float(st.battery_soc[0]) - soc0,
    }


# ---- conservation ---------------------------------------------------------------------------
def test_energy_balance_over_acceleration_and_braking() -> None:
    car = VehicleModel(PARAMS)
    car.reset(0.0)
    braking = _drive_accel_and_brake(car)
    st = car.state
    assert st.speed_mps[0] == 0.0  # stopped and held by the brakes
    eb = car.energy_balance()
    sources = float(eb["sources_J"][0])
    assert sources > 1e6
    # hydrogen + battery = every loss + wheel work + stored kinetic energy: within 1 % (the
    # discrete bookkeeping actually closes to rounding)
    assert abs(float(eb["residual_J"][0])) < 0.01 * sources
    assert abs(float(eb["residual_J"][0])) < 1e-6 * sources
    losses = ("e_fc_loss_J", "e_bop_J", "e_dcdc_loss_J", "e_motor_loss_J", "e_reducer_loss_J",
              "e_brake_J", "e_aero_J", "e_rolling_J", "e_tyre_J", "e_battery_loss_J")  # fmt: skip
    for name in losses:
        assert eb[name][0] > 0, name  # every loss dissipates
    # independent check of the hydrogen term: consumed mass x lower heating value
    assert st.e_h2_J[0] == pytest.approx(st.h2_mass_kg[0] * L.LHV_H2, rel=1e-9)
    # regeneration recovered part of the braking energy into the battery: the motor generated
    # a share of the kinetic energy (not more than all of it), the battery stored more than the
    # fuel cell delivered meanwhile and its SOC rose, and what it stored is what the motor and
    # the fuel cell put on the bus minus the auxiliaries and the battery's own losses
    b = braking
    assert 0.05 * b["kinetic_at_brake"] < b["motor_generated"] < b["kinetic_at_brake"]
    assert b["battery_gain"] > b["fuel_cell"] > 0
    assert b["soc_gain"] > 0
    into_bus = -b["motor_net"] + b["fuel_cell"]
    assert b["battery_gain"] <= b["motor_generated"] + b["fuel_cell"]
    assert b["battery_gain"] == pytest.approx(into_bus - b["aux"] - b["battery_loss"], rel=1e-6)


def test_energy_balance_with_grade_wind_and_coastdown_road_load() -> None:
    params = apply_overrides(
        PARAMS,
        {"road_load.f0_N": 150.0, "road_load.f1_N_per_mps": 2.0, "road_load.f2_N_per_mps2": 0.4},
    )
    car = VehicleModel(params)
    car.reset(60.0)
    car.set_road(grade_rad=0.04, wind_mps=5.0)
    car.step(0.5, 0.0, n_steps=15000)
    car.set_road(grade_rad=-0.06, wind_mps=-3.0)
    car.step(0.0, 0.3, n_steps=15000)
    eb = car.energy_balance()
    assert abs(float(eb["residual_J"][0])) < 1e-6 * float(eb["sources_J"][0])
    assert eb["e_grade_J"][0] != 0.0


# ---- convergence ----------------------------------------------------------------------------
def _tip_in_peak_jerk(dt_s: float) -> float:
    car = VehicleModel(PARAMS, dt_s=dt_s)
    car.reset(45.0)
    hold = float(car.hold_throttle()[0])
    per_ms = round(0.001 / dt_s)
    peak = 0.0
    for k in range(3000):
        pedal = hold if k < 500 else (0.8 if k < 2000 else 0.0)
        for _ in range(per_ms):
            car.step(pedal, 0.0)
            if k >= 500:
                peak = max(peak, abs(float(car.state.jerk_mps3[0])))
    return peak


def test_dt_convergence_of_0_100_time_and_tip_in_jerk() -> None:
    times, jerks = [], []
    for dt in (0.001, 0.00025):
        car = VehicleModel(PARAMS, dt_s=dt)
        car.reset(0.0)
        times.append(_time_to_speed(car, 100 / 3.6))
        jerks.append(_tip_in_peak_jerk(dt))
    assert times[0] == pytest.approx(times[1], rel=0.01)
    assert jerks[0] == pytest.approx(jerks[1], rel=0.01)
    assert jerks[0] > 2.0  # the tip-in really excites the driveline


# ---- analytic checks ------------------------------------------------------------------------
def _equivalent_mass(params) -> float:
    """Vehicle mass + every rotating inertia reflected to the wheel (rigid driveline)."""
    r = params.tire.radius_m
    j_wheels = 4 * params.tire.wheel_inertia_kgm2
    j_motor = (
        params.fcv_motor.rotor_inertia_kgm2 + params.fcv_reducer.input_inertia_kgm2
    ) * params.fcv_reducer.ratio**2
    return params.vehicle.mass_kg + (j_wheels + j_motor) / r**2


@pytest.mark.parametrize("use_coastdown", [False, True])
def test_coast_down_matches_closed_form(use_coastdown: bool) -> None:
    # no drive torque at all when coasting: no creep, no coast regen, no active damping
    over = {"vcu.coast_regen_torque_Nm": 0.0, "vcu.creep_torque_Nm": 0.0,
            "vcu.active_damping_gain_Nms_per_rad": 0.0}  # fmt: skip
    if use_coastdown:
        over |= {
            "road_load.f0_N": 160.0,
            "road_load.f1_N_per_mps": 0.0,
            "road_load.f2_N_per_mps2": 0.42,
        }
    params = apply_overrides(PARAMS, over)
    if use_coastdown:
        f0, c = 160.0, 0.42
    else:
        f0 = params.tire.rolling_resistance * params.vehicle.mass_kg * G
        c = (
            0.5
            * params.body.air_density_kg_m3
            * params.body.drag_coefficient
            * params.body.frontal_area_m2
        )
    m = _equivalent_mass(params)
    v0 = 120 / 3.6
    car = VehicleModel(params)
    car.reset(120.0)
    # closed form of m dv/dt = -(f0 + c v^2):
    #   v(t) = sqrt(f0/c) tan(atan(v0 sqrt(c/f0)) - t sqrt(f0 c) / m)
    a = math.sqrt(f0 / c)
    phi0 = math.atan(v0 / a)
    for t_end in (10.0, 30.0, 60.0):
        car.step(0.0, 0.0, n_steps=round((t_end - car.state.time_s[0]) / car.dt_s))
        expected = a * math.tan(phi0 - t_end * math.sqrt(f0 * c) / m)
        assert car.state.speed_mps[0] == pytest.approx(expected, rel=2e-3)


def test_coast_down_with_a_published_negative_linear_term_matches_closed_form() -> None:
    # a certification set with f1 < 0 drives: m dv/dt = -(f0 + f1 v + f2 v^2), which with
    # 4 f0 f2 > f1^2 and u = v + f1/(2 f2), k = sqrt(f0/f2 - (f1/(2 f2))^2) integrates to
    #   u(t) = k tan(atan(u0/k) - k f2 t / m)
    over = {"vcu.coast_regen_torque_Nm": 0.0, "vcu.creep_torque_Nm": 0.0,
            "vcu.active_damping_gain_Nms_per_rad": 0.0} | GRAND_CHEROKEE_2019  # fmt: skip
    params = apply_overrides(PARAMS, over)
    coefficients = params.road_load.coefficients
    assert coefficients is not None
    f0, f1, f2 = coefficients
    assert f1 < 0
    m = _equivalent_mass(params)
    shift = f1 / (2 * f2)
    k = math.sqrt(f0 / f2 - shift * shift)
    phi0 = math.atan((120 / 3.6 + shift) / k)
    t_stop = m / (k * f2) * (phi0 - math.atan(shift / k))
    car = VehicleModel(params)
    car.reset(120.0)
    for t_end in (10.0, 40.0, 0.9 * t_stop):
        car.step(0.0, 0.0, n_steps=round((t_end - car.state.time_s[0]) / car.dt_s))
        expected = k * math.tan(phi0 - k * f2 * car.state.time_s[0] / m) - shift
        assert car.state.speed_mps[0] == pytest.approx(expected, rel=2e-3, abs=0.01)
    # past the closed-form stop the car stands still: the road load never pushes it
    car.step(0.0, 0.0, n_steps=round((1.1 * t_stop - car.state.time_s[0]) / car.dt_s))
    assert abs(float(car.state.speed_mps[0])) < 0.01


def test_constant_torque_acceleration() -> None:
    car = VehicleModel(PARAMS)
    car.reset(0.0)
    st = car.state
    while st.speed_mps[0] < 5.0:  # well below base speed: full pedal gives peak torque
        car.step(1.0, 0.0)
    assert st.motor_torque_Nm[0] == pytest.approx(PARAMS.fcv_motor.peak_torque_Nm, rel=1e-3)
    v = float(st.speed_mps[0])
    p = PARAMS
    f_drive = (
        p.fcv_motor.peak_torque_Nm
        * p.fcv_reducer.ratio
        * p.fcv_reducer.efficiency
        / p.tire.radius_m
    )
    f_road = p.tire.rolling_resistance * p.vehicle.mass_kg * G + 0.5 * p.body.air_density_kg_m3 * (
        p.body.drag_coefficient * p.body.frontal_area_m2 * v * v
    )
    expected = (f_drive - f_road) / _equivalent_mass(p)
    car.step(1.0, 0.0, n_steps=200)  # average over 0.2 s: shuffle has died out by now
    v1 = float(st.speed_mps[0])
    assert (v1 - v) / 0.2 == pytest.approx(expected, rel=0.01)


# ---- plausibility ---------------------------------------------------------------------------
def test_fcv_midsize_matches_published_performance() -> None:
    ref = PARAMS.reference
    car = VehicleModel(PARAMS)
    car.reset(0.0)
    t100 = _time_to_speed(car, 100 / 3.6)
    assert t100 == pytest.approx(ref.time_0_100_s, rel=0.10)
    car.reset(150.0)
    car.step(1.0, 0.0, n_steps=60000)
    top_kph = float(car.state.speed_mps[0]) * 3.6
    assert top_kph == pytest.approx(ref.top_speed_kph, rel=0.10)
    assert abs(float(car.state.accel_mps2[0])) < 0.05  # it is a steady top speed


# ---- batching -------------------------------------------------------------------------------
def test_vectorized_run_equals_single_runs_exactly() -> None:
    variant = apply_overrides(
        PARAMS, {"motor.peak_torque_Nm": 260.0, "vcu.torque_rate_limit_Nm_per_s": 800.0}
    )
    plist = [PARAMS, variant, PARAMS, variant]
    speeds = np.array([0.0, 20.0, 50.0, 80.0])
    rng = np.random.default_rng(7)
    throttle = rng.uniform(0, 1, (300, 4))
    brake = np.where(rng.uniform(0, 1, (300, 4)) < 0.2, rng.uniform(0, 1, (300, 4)), 0.0)
    batch = VehicleModel(plist, n=4)
    batch.reset(speeds)
    for k in range(300):
        batch.step(throttle[k], brake[k], n_steps=10)
    for i in range(4):
        one = VehicleModel(plist[i])
        one.reset(speeds[i])
        for k in range(300):
            one.step(float(throttle[k, i]), float(brake[k, i]), n_steps=10)
        assert np.array_equal(one.x[0], batch.x[i])


def test_a_shared_row_on_mixed_grades_equals_single_runs_exactly() -> None:
    # one parameter row for all, runs of vehicles on one grade and a grade met twice: the
    # per-call constants of each run are those a single vehicle forms for itself
    grades = np.array([0.0, 0.04, 0.04, 0.0, -0.03, 0.04])
    n = len(grades)
    throttle = np.linspace(0.1, 0.9, n)
    speeds = np.linspace(10.0, 60.0, n)
    batch = VehicleModel(PARAMS, n=n)
    batch.reset(speeds)
    batch.set_road(grade_rad=grades)
    for _ in range(100):
        batch.step(throttle, 0.0, n_steps=10)
    for i in range(n):
        one = VehicleModel(PARAMS)
        one.reset(float(speeds[i]))
        one.set_road(grade_rad=float(grades[i]))
        for _ in range(100):
            one.step(float(throttle[i]), 0.0, n_steps=10)
        assert np.array_equal(one.x[0], batch.x[i])


def test_runs_of_vehicles_on_one_parameter_set_equal_single_runs_exactly() -> None:
    # as a sweep lays them out: each set for a run of consecutive vehicles, one set twice
    variant = apply_overrides(PARAMS, {"vehicle.mass_kg": 2100.0})
    plist = [variant, variant, PARAMS, PARAMS, PARAMS, variant]
    speeds = np.linspace(0.0, 100.0, len(plist))
    batch = VehicleModel(plist, n=len(plist))
    assert batch.p.shape == (len(plist), L.N_PARAM)
    assert np.array_equal(batch.p[0], batch.p[5]) and np.array_equal(batch.p[2], batch.p[4])
    batch.reset(speeds)
    for _ in range(100):
        batch.step(0.4, 0.0, n_steps=10)
    for i, params in enumerate(plist):
        one = VehicleModel(params)
        one.reset(float(speeds[i]))
        for _ in range(100):
            one.step(0.4, 0.0, n_steps=10)
        assert np.array_equal(one.x[0], batch.x[i])


def test_stepping_only_some_vehicles_leaves_the_others_and_changes_none_stepped() -> None:
    conv = load_vehicle("conventional_midsize")
    plist = [PARAMS, conv, PARAMS, conv, PARAMS]
    speeds = np.array([0.0, 30.0, 50.0, 70.0, 90.0])
    throttle = np.array([0.5, 0.4, 0.3, 0.2, 0.1])
    every, some = VehicleModel(plist, n=5), VehicleModel(plist, n=5)
    for car in (every, some):
        car.reset(speeds)
    only = np.array([0, 3, 4])
    before = some.x.copy()
    for _ in range(50):
        every.step(throttle, 0.0, n_steps=5)
        some.step(throttle, 0.0, n_steps=5, only=only)
    assert np.array_equal(some.x[only], every.x[only])
    assert np.array_equal(some.x[[1, 2]], before[[1, 2]])
    assert not np.array_equal(every.x[[1, 2]], before[[1, 2]])


@pytest.mark.parametrize("only", [[2, 1], [0, 0], [-1, 2], [5], [[0, 1]], [0.5]])
def test_stepping_only_some_vehicles_wants_ascending_indices(only: list) -> None:
    car = VehicleModel(PARAMS, n=5)
    car.reset(20.0)
    before = car.x.copy()
    with pytest.raises(ValueError, match="only"):
        car.step(0.2, 0.0, only=np.array(only))
    assert np.array_equal(car.x, before)


# ---- behaviour --------------------------------------------------------------------------------
def test_brakes_hold_the_car_on_a_grade_and_it_rolls_back_when_released() -> None:
    params = apply_overrides(PARAMS, {"vcu.creep_torque_Nm": 0.0})
    car = VehicleModel(params)
    car.reset(0.0)
    car.step(0.0, 0.8, n_steps=1000)  # press the brake (pressure builds in ~0.2 s)
    car.set_road(grade_rad=math.atan(0.10))
    car.step(0.0, 0.8, n_steps=5000)
    assert car.state.speed_mps[0] == 0.0
    assert car.state.distance_m[0] == 0.0
    car.step(0.0, 0.0, n_steps=2000)
    assert car.state.speed_mps[0] < -0.5  # released on a 10 % hill without creep: rolls back


def test_pitch_squats_under_acceleration_and_dives_under_braking() -> None:
    car = VehicleModel(PARAMS)
    car.reset(0.0)
    car.step(1.0, 0.0, n_steps=1500)
    assert car.state.pitch_rad[0] > math.radians(0.2)
    car.reset(80.0)
    car.step(0.0, 0.8, n_steps=1500)
    assert car.state.pitch_rad[0] < -math.radians(0.2)


def test_regenerative_braking_charges_the_battery_and_blends_with_friction() -> None:
    car = VehicleModel(PARAMS)
    car.reset(80.0)
    soc0 = float(car.state.battery_soc[0])
    car.step(0.0, 0.15, n_steps=3000)  # gentle braking: mostly regenerative
    st = car.state
    assert st.battery_current_A[0] < 0
    assert st.battery_soc[0] > soc0
    assert st.regen_brake_torque_Nm[0] > 0
    car.step(0.0, 1.0, n_steps=500)  # hard braking: friction takes the larger part
    assert st.brake_torque_Nm[0] > st.regen_brake_torque_Nm[0]


def test_wot_at_speed_is_derated_until_the_fuel_cell_ramps_up() -> None:
    car = VehicleModel(PARAMS)
    car.reset(60.0)
    car.step(1.0, 0.0, n_steps=100)
    st = car.state
    assert int(st.derate_flags[0]) & 1  # power limited by fuel cell + battery
    early_torque = float(st.motor_torque_Nm[0])
    early_fc = float(st.fc_power_W[0])
    car.step(1.0, 0.0, n_steps=2500)
    assert st.fc_power_W[0] > early_fc + 50000
    assert st.motor_torque_Nm[0] > early_torque
    # the fuel cell never rose faster than its ramp limit
    assert (st.fc_power_W[0] - early_fc) / 2.5 <= PARAMS.fcv_fuel_cell.ramp_up_W_per_s


def test_reset_at_speed_is_a_steady_state() -> None:
    car = VehicleModel(PARAMS)
    car.reset(70.0)
    hold = car.hold_throttle()
    car.step(hold, 0.0, n_steps=2000)
    assert car.state.speed_mps[0] * 3.6 == pytest.approx(70.0, abs=0.3)


@pytest.mark.parametrize("bad", [float("nan"), -0.1, 1.5, 7, "0.5", None])
def test_bad_pedal_values_raise_and_leave_the_state_untouched(bad) -> None:
    car = VehicleModel(PARAMS)
    car.reset(30.0)
    before = car.x.copy()
    with pytest.raises(ValueError, match=r"throttle must be"):
        car.step(bad, 0.0)
    with pytest.raises(ValueError, match=r"brake must be"):
        car.step(0.2, bad)
    assert np.array_equal(car.x, before)
    assert np.all(np.isfinite(car.x))


def test_bad_batch_pedals_name_the_vehicle() -> None:
    car = VehicleModel(PARAMS, n=3)
    with pytest.raises(ValueError, match=r"vehicle 1"):
        car.step(np.array([0.2, np.nan, 0.3]), 0.0)
    with pytest.raises(ValueError, match=r"length 3"):
        car.step(np.array([0.2, 0.3]), 0.0)


def test_state_fields_are_named_and_read_only() -> None:
    car = VehicleModel(PARAMS)
    assert set(L.STATE_FIELDS) <= set(dir(car.state))
    with pytest.raises(AttributeError, match="no state field"):
        _ = car.state.sped_mps
    with pytest.raises(ValueError):
        car.state.speed_mps[0] = 3.0
    row = car.state.row()
    assert row["battery_soc"] == pytest.approx(PARAMS.vehicle.initial_soc)


def test_chassis_alone_replays_the_fcv_exactly_under_its_torques() -> None:
    """The powertrain interface: the shared chassis driven by recorded torques reproduces the
    vehicle's motion bit for bit, so another powertrain (conventional, FMU) can drive it."""
    from sim_core.kernel import advance_chassis

    car = VehicleModel(PARAMS)
    car.reset(20.0)
    torques, brakes, speeds, pitches = [], [], [], []
    for k in range(3000):
        throttle, brake = (0.6, 0.0) if k < 1500 else (0.0, 0.4)
        car.step(throttle, brake)
        torques.append(float(car.state.motor_torque_Nm[0]))
        brakes.append(float(car.state.brake_torque_Nm[0]))
        speeds.append(float(car.state.speed_mps[0]))
        pitches.append(float(car.state.pitch_rad[0]))
    replay = VehicleModel(PARAMS)
    replay.reset(20.0)
    for k in range(3000):
        advance_chassis(
            replay.x, replay.p, np.array([torques[k]]), np.array([brakes[k]]), replay.env,
            replay.dt_s, 1,
        )  # fmt: skip
        assert replay.state.speed_mps[0] == speeds[k]
        assert replay.state.pitch_rad[0] == pitches[k]


def test_fuel_cell_stops_at_low_load_with_a_charged_battery_and_restarts() -> None:
    car = VehicleModel(PARAMS)
    car.reset(0.0, soc=PARAMS.fcv_vcu.soc_target + 0.1)
    car.step(0.0, 0.3, n_steps=3000)  # standing: only auxiliaries
    st = car.state
    assert st.fc_on[0] == 0.0
    assert st.fc_current_A[0] == 0.0 and st.h2_flow_kgps[0] == 0.0 and st.bop_power_W[0] == 0.0
    assert st.fc_voltage_V[0] == pytest.approx(
        PARAMS.fcv_fuel_cell.cell_count * 1.0
    )  # open circuit
    assert st.battery_current_A[0] > 0  # the battery carries the auxiliaries
    h2_before = float(st.h2_mass_kg[0])
    car.step(0.8, 0.0, n_steps=2000)
    assert st.fc_on[0] == 1.0 and st.fc_power_W[0] > PARAMS.fcv_fuel_cell.idle_power_W
    assert st.h2_mass_kg[0] > h2_before
    eb = car.energy_balance()
    assert abs(float(eb["residual_J"][0])) < 1e-6 * float(eb["sources_J"][0])
