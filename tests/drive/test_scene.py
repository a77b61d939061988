"""The 3D scene's car is the simulated car: wheelbase and wheel radius from its parameters;
a scene nobody watches sends nothing and is up to date when somebody does."""

from __future__ import annotations

import contextlib
import math
import multiprocessing as mp
from collections.abc import Iterator

import numpy as np
import pytest
from websockets.sync.client import connect

from backend.viewer.host import Created, CreateViewer, _Viewers
from backend.viewer.scene import DriveViewer
from sim_core.layout import STATE_INDEX
from sim_core.model import VehicleModel
from sim_core.params import VehicleParams, apply_overrides, load_vehicle

from .conftest import VISER_SUBPROTOCOL, wait_until

FRAME_S = 1.0 / 30.0  # the viewer feed's rate


@contextlib.contextmanager
def watching(scene: DriveViewer) -> Iterator[None]:
    """A browser's websocket connected to ``scene``'s viser server (until the block ends)."""
    with connect(
        f"ws://127.0.0.1:{scene.port}",
        subprotocols=[VISER_SUBPROTOCOL],  # type: ignore[list-item]
        max_size=None,
        compression=None,
    ) as ws:
        ws.recv(timeout=10)  # the scene
        wait_until(lambda: scene.watched)
        yield


@pytest.fixture(
    params=[{}, {"tire.radius_m": 0.42, "vehicle.wheelbase_m": 3.3}], ids=["preset", "variant"]
)
def params(request: pytest.FixtureRequest) -> VehicleParams:
    return apply_overrides(load_vehicle("fcv_midsize"), request.param)


@pytest.fixture
def viewer(params: VehicleParams) -> Iterator[DriveViewer]:
    scene = DriveViewer(
        "scene test",
        wheelbase_m=params.vehicle.wheelbase_m,
        wheel_radius_m=params.tire.radius_m,
    )
    try:
        with watching(scene):
            yield scene
    finally:
        scene.stop()


def _spin(viewer: DriveViewer) -> float:
    """The wheels' turn angle shown now (rad, in [0, 2π))."""
    w, _, y, _ = viewer.spokes.batched_wxyzs[0]
    return (2.0 * math.atan2(y, w)) % (2.0 * math.pi)


def test_the_wheels_have_the_vehicles_radius_and_wheelbase(
    viewer: DriveViewer, params: VehicleParams
) -> None:
    radius, wheelbase = params.tire.radius_m, params.vehicle.wheelbase_m
    tyres = viewer.tyres
    assert viewer.wheel_radius_m == radius and viewer.wheelbase_m == wheelbase
    for name, tyre in tyres.items():
        assert tyre.radius == pytest.approx(radius), name
        assert tyre.position[2] == pytest.approx(radius), name  # standing on the road
    assert tyres["fl"].position[0] - tyres["rl"].position[0] == pytest.approx(wheelbase)
    assert tyres["fr"].position[0] - tyres["rr"].position[0] == pytest.approx(wheelbase)


def test_the_wheels_turn_at_the_speed_over_the_vehicles_radius(
    viewer: DriveViewer, params: VehicleParams
) -> None:
    model = VehicleModel(params, n=1, dt_s=0.001)
    model.reset(speed_kph=50.0)
    steps = round(FRAME_S / 0.001)
    rates, speeds, turned, travelled = [], [], 0.0, 0.0
    previous = None
    for _ in range(60):  # two seconds, coasting at about 50 km/h
        model.step(0.05, 0.0, n_steps=steps)
        row = model.x[0].copy()
        viewer.update(row, 0.05, 0.0, False, 0.0)
        angle, distance = _spin(viewer), float(row[STATE_INDEX["distance_m"]])
        if previous is not None:
            step = (angle - previous[0]) % (2.0 * math.pi)  # < π per frame at this speed
            rates.append(step / FRAME_S)
            speeds.append(float(row[STATE_INDEX["speed_mps"]]))
            turned += step
            travelled += distance - previous[1]
        previous = (angle, distance)
    np.testing.assert_allclose(rates, np.array(speeds) / params.tire.radius_m, rtol=0.02)
    # the rim of the wheel as drawn moves with the road under it: no visible slip
    assert turned * viewer.wheel_radius_m == pytest.approx(travelled, rel=0.01)


def test_the_viewer_host_builds_the_scene_with_the_create_commands_geometry() -> None:
    replies, sender = mp.Pipe(duplex=False)
    viewers = _Viewers(sender)
    try:
        assert viewers.handle(CreateViewer(5, "geometry", wheelbase_m=3.1, wheel_radius_m=0.4))
        wait_until(replies.poll)
        created = replies.recv()
        assert isinstance(created, Created) and created.token == 5
        scene = viewers._viewers[created.key]
        assert (scene.wheelbase_m, scene.wheel_radius_m) == (3.1, 0.4)
        assert scene.tyres["fl"].radius == pytest.approx(0.4)
    finally:
        viewers.close()


@pytest.mark.parametrize("powertrain", ["fcv", "conventional"])
def test_the_viewer_shows_its_powertrains_gauges_and_readouts_only(powertrain: str) -> None:
    replies, sender = mp.Pipe(duplex=False)
    viewers = _Viewers(sender)
    params = load_vehicle("conventional_midsize" if powertrain == "conventional" else "fcv_midsize")
    try:
        command = CreateViewer(
            6, "gauges", wheelbase_m=2.8, wheel_radius_m=0.33, powertrain=params.powertrain
        )
        assert viewers.handle(command)
        wait_until(replies.poll)
        created = replies.recv()
        assert isinstance(created, Created)
        scene = viewers._viewers[created.key]
        model = VehicleModel(params, n=1, dt_s=0.001)
        model.reset(speed_kph=60.0)
        with watching(scene):
            for _ in range(10):
                model.step(0.4, 0.0, n_steps=100)
                scene.update(model.x[0].copy(), 0.4, 0.0, False, 0.0)
        assert scene.values is not None
        values = scene.values.content
        rpm = float(model.state.engine_speed_radps[0]) * 30 / math.pi
        if powertrain == "conventional":
            assert scene.tachometer is not None
            gear = round(float(model.state.gear[0]))
            assert f"engine {rpm:.0f} rpm, gear {gear}" in scene.tachometer.content
            assert rpm > params.conv_engine.idle_speed_rpm and gear >= 2
            assert "Engine torque" in values and "Converter slip" in values
            assert "Fuel cell" not in values and "Battery" not in values
        else:
            assert scene.tachometer is None
            assert "Fuel cell power" in values and "Battery SOC" in values
            assert "Engine" not in values and "Converter" not in values
    finally:
        viewers.close()


def test_a_scene_nobody_watches_sends_nothing_and_is_current_once_watched() -> None:
    params = load_vehicle("fcv_midsize")
    scene = DriveViewer("unwatched", wheelbase_m=2.8, wheel_radius_m=params.tire.radius_m)
    try:
        model = VehicleModel(params, n=1, dt_s=0.001)
        model.reset(speed_kph=50.0)
        steps = round(FRAME_S / 0.001)
        still, dial = _spin(scene), scene.speed_dial.content
        angle, last_t = 0.0, None  # turned from the first update on, as each update's wheel
        for _ in range(30):  # speed times the time since the previous; a second at 30 Hz
            model.step(0.05, 0.0, n_steps=steps)
            row = model.x[0].copy()
            t = float(row[STATE_INDEX["time_s"]])
            if last_t is not None:
                angle += float(row[STATE_INDEX["wheel_speed_radps"]]) * (t - last_t)
            last_t = t
            scene.update(row, 0.05, 0.0, False, 0.0)  # nobody connected
        assert _spin(scene) == still and scene.speed_dial.content == dial  # nothing sent
        assert scene.world.position == pytest.approx((0.0, 0.0, 0.0))
        with watching(scene):
            model.step(0.05, 0.0, n_steps=steps)
            row = model.x[0].copy()
            assert last_t is not None
            dt = float(row[STATE_INDEX["time_s"]]) - last_t
            angle = (angle + float(row[STATE_INDEX["wheel_speed_radps"]]) * dt) % (2 * math.pi)
            scene.update(row, 0.05, 0.0, False, 0.0)
            # the wheels turned all along (the angle integrated while unwatched) and the
            # world, the body and the gauges show the state of now
            assert _spin(scene) == pytest.approx(angle, abs=1e-6)
            distance = float(row[STATE_INDEX["distance_m"]])
            assert scene.world.position[0] < 0 and distance > 10.0
            assert scene.speed_dial.content != dial
        wait_until(lambda: not scene.watched)  # the browser went away: nothing sent again
        shown = np.array(scene.world.position)
        model.step(0.05, 0.0, n_steps=steps)
        scene.update(model.x[0].copy(), 0.05, 0.0, False, 0.0)
        np.testing.assert_array_equal(scene.world.position, shown)
    finally:
        scene.stop()
