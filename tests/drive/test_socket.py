"""The drive socket through a real uvicorn server: drive, record, errors, input loss, resume."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Callable

import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from backend.models import Trial
from backend.simhost.drive import STEPS_PER_TICK, TICK_S, record_fields
from sim_core.layout import POWERTRAIN_STATE_FIELDS, STATE_FIELDS
from sim_core.model import VehicleModel
from sim_core.params import load_vehicle

from .conftest import ADMIN, DriveClient, LiveServer, SessionOpener, bearer

pytestmark = pytest.mark.integration
Clients = Callable[..., DriveClient]


def _start(client: DriveClient, **options: object) -> dict:
    greeting = client.wait_for("drive")
    assert greeting["phase"] in ("ready", "finished")
    client.send({"type": "start", **options})
    return client.wait_for("drive", phase="driving")


def _drive_until(client: DriveClient, throttle: float, speed_mps: float, limit_s: float) -> None:
    """Hold ``throttle`` (resent every 40 ms) until the streamed speed reaches ``speed_mps``."""
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        client.pedal(throttle)
        client.drain(0.04)
        if client.states and client.states[-1]["speed_mps"] >= speed_mps:
            return
    raise AssertionError(f"speed {speed_mps} m/s not reached with throttle {throttle}")


def _hold(client: DriveClient, throttle: float, brake: float, duration_s: float) -> None:
    end = time.monotonic() + duration_s
    while time.monotonic() < end:
        client.pedal(throttle, brake)
        client.drain(0.04)


def _stored_trace(live: LiveServer, trial_id: int) -> dict[str, np.ndarray]:
    with live.app.state.session_factory() as db:
        trial = db.get(Trial, trial_id)
        assert trial is not None and trial.trace_path is not None
        return live.app.state.trace_store.load(trial.trace_path)


def test_drive_of_start_50_matches_a_headless_run_of_the_same_pedals(
    live_server: LiveServer, open_session: SessionOpener, drive_client: Clients
) -> None:
    session = open_session(["start_50"], engineering_readouts=True)  # states with accel
    token, trial = session["invites"][0]["token"], session["trials"][0][0]
    client = drive_client(trial["id"], token)
    driving = _start(client)
    assert client.viewer_url(driving).startswith("/viewer/")
    _hold(client, 0.0, 0.3, 1.5)  # standing on the brake (the analysis wants >= 1 s still)
    _drive_until(client, 0.5, 40 / 3.6 + 0.5, limit_s=20.0)  # the condition: 50 % to 40 km/h
    _hold(client, 0.0, 0.0, 0.5)
    client.send({"type": "finish"})
    finished = client.wait_for("drive", phase="finished")
    assert finished["stored"] is True and finished["lateness"]["ticks"] > 0

    trace = _stored_trace(live_server, trial["id"])
    assert set(trace) == set(record_fields("fcv"))  # the fuel cell car's fields, no engine
    ticks = len(trace["time_s"])
    np.testing.assert_allclose(np.diff(trace["time_s"]), TICK_S, atol=1e-9)  # uniform 100 Hz
    assert {0.5, 0.3} <= set(np.round(np.concatenate([trace["throttle"], trace["brake"]]), 6))

    # the same pedal input, replayed headless, gives the same states to rounding
    model = VehicleModel(load_vehicle("fcv_midsize"), n=1, dt_s=0.001)
    model.reset(speed_kph=0.0)
    replay = np.empty((ticks, len(STATE_FIELDS)))
    for k in range(ticks):
        model.step(float(trace["throttle"][k]), float(trace["brake"][k]), n_steps=STEPS_PER_TICK)
        replay[k] = model.x[0]
    own = POWERTRAIN_STATE_FIELDS["fcv"]
    recorded = np.stack([trace[name] for name in own], axis=1)
    columns = [STATE_FIELDS.index(name) for name in own]
    np.testing.assert_allclose(recorded, replay[:, columns], rtol=1e-9, atol=1e-9)

    # what was streamed is what was recorded, and came at >= 30 Hz of simulated time
    states = client.states
    index = np.round(np.array([s["time_s"] for s in states]) / TICK_S).astype(int) - 1
    assert index.min() >= 0 and index.max() < ticks
    speed = replay[index, STATE_FIELDS.index("speed_mps")]
    accel = replay[index, STATE_FIELDS.index("accel_mps2")]
    np.testing.assert_allclose([s["speed_mps"] for s in states], speed, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose([s["accel_mps2"] for s in states], accel, rtol=1e-9, atol=1e-9)
    span_s = states[-1]["time_s"] - states[0]["time_s"]
    assert len({s["time_s"] for s in states}) / span_s >= 30.0
    assert all(s["echo_t_ms"] is not None for s in states[len(states) // 2 :])
    # the server's share of the round trip, once per pedal message: in the first state that
    # echoes it, null in the states that repeat that echo
    first_echo: dict[float, dict] = {}
    for s in states:
        if s["echo_t_ms"] is not None:
            first_echo.setdefault(s["echo_t_ms"], s)
    timed = [s for s in states if s["echo_server_ms"] is not None]
    assert timed and all(first_echo[s["echo_t_ms"]] is s for s in timed)
    # at most a tick's wait and the tick itself, on a machine that gave the host its core
    assert all(s["echo_server_ms"] >= 0 for s in timed)
    assert np.median([s["echo_server_ms"] for s in timed]) < 1000 * TICK_S * 5

    # the trial record: times, lateness, trace and the metrics of the actual drive
    mine = live_server.http.get(f"/api/sessions/{session['id']}/trials", headers=bearer(token))
    assert mine.json()[0]["metrics"] is None  # evaluators never see objective metrics
    listed = live_server.http.get(f"/api/sessions/{session['id']}/trials", headers=ADMIN).json()[0]
    assert listed["started_at"] and listed["finished_at"] and listed["has_trace"]
    assert {"max_s", "p99_s", "missed", "ticks"} <= set(listed["lateness"])
    assert listed["lateness"]["ticks"] == ticks
    assert finished["analysed"] is True, finished["analysis_error"]
    assert listed["metrics"]["response_delay_s"] is not None
    assert listed["metrics"]["peak_accel_mps2"] > 0

    # the sim host's own account of its ticks, for the admin only
    forbidden = live_server.http.get("/api/drive/host", headers=bearer(token))
    assert forbidden.status_code == 403
    bad = live_server.http.get("/api/drive/host", params={"seconds": 0}, headers=ADMIN)
    assert bad.status_code == 422 and "seconds" in bad.text
    report = live_server.http.get("/api/drive/host", params={"threshold_ms": 0}, headers=ADMIN)
    assert report.status_code == 200, report.text
    host = report.json()
    assert host["scheduling"] == listed["lateness"]["scheduling"]
    assert host["ticks"] >= ticks  # every tick that ran a drive (this one and no other)
    assert 0 <= host["lateness_p50_s"] <= host["lateness_p99_s"] <= host["lateness_max_s"]
    assert host["lateness_max_s"] == pytest.approx(listed["lateness"]["max_s"], abs=1e-6)
    assert host["late_ticks"] == sum(host["causes"].values()) > 0  # threshold 0: all are late


BAD_MESSAGES = [
    ("not json at all", "body"),
    ('{"type": "pedal", "throttle": NaN, "brake": 0, "t_ms": 1}', "throttle"),
    ('{"type": "pedal", "throttle": 0.2, "brake": 1.5, "t_ms": 1}', "brake"),
    ('{"type": "pedal", "throttle": -0.1, "brake": 0, "t_ms": 1}', "throttle"),
    ('{"type": "pedal", "brake": 0, "t_ms": 1}', "throttle"),
    ('{"type": "pedal", "throttle": 0.2, "brake": 0}', "t_ms"),
    ('{"type": "pedal", "throttle": "full", "brake": 0, "t_ms": 1}', "throttle"),
    ('{"type": "pedal", "throttle": 0.2, "brake": 0, "t_ms": 1, "gear": 3}', "gear"),
    ('{"type": "warp", "speed": 9}', "type"),
    ('{"throttle": 0.2}', "type"),
    ("[0.2, 0]", "body"),
    ('{"type": "start"}', "type"),  # a drive is already running
]


def test_bad_messages_get_errors_naming_the_field_and_the_drive_goes_on(
    live_server: LiveServer, open_session: SessionOpener, drive_client: Clients
) -> None:
    session = open_session(["tip_30_at_25"])
    client = drive_client(session["trials"][0][0]["id"], session["invites"][0]["token"])
    _start(client)
    for raw, field in BAD_MESSAGES:
        client.pedal(0.25)
        client.send(raw)
        error = client.wait_for("error")
        assert error["field"] == field, (raw, error)
        assert error["message"] and error["allowed"]
        if field in ("throttle", "brake"):
            assert "0" in error["allowed"] and "1" in error["allowed"]
    client.others.clear()
    _hold(client, 0.25, 0.0, 0.5)
    assert client.states[-1]["throttle"] == pytest.approx(0.25)
    assert not any(m["type"] == "error" for m in client.others)
    client.send({"type": "finish"})
    assert client.wait_for("drive", phase="finished")["stored"] is True


def test_input_loss_releases_the_pedals_and_a_reconnect_resumes_the_drive(
    live_server: LiveServer, open_session: SessionOpener, drive_client: Clients
) -> None:
    session = open_session(["start_30"])
    token, trial_id = session["invites"][0]["token"], session["trials"][0][0]["id"]
    client = drive_client(trial_id, token)
    _start(client)
    _hold(client, 0.6, 0.0, 1.0)
    last_input = client.states[-1]["time_s"]
    assert client.states[-1]["throttle"] == pytest.approx(0.6)
    # no more input: within 250 ms (simulated, i.e. real-time) the pedals are zero
    notice = client.wait_for("notice", code="input_lost")
    assert "coast" in notice["message"]
    client.drain(0.3)
    zeroed = next(s for s in client.states if s["time_s"] > last_input and s["throttle"] == 0.0)
    assert zeroed["input_lost"] is True and zeroed["brake"] == 0.0
    assert zeroed["time_s"] - last_input <= 0.25
    assert all(s["throttle"] == 0.0 for s in client.states if s["time_s"] >= zeroed["time_s"])

    # the socket drops while the throttle is held: the next socket resumes the same drive
    _hold(client, 0.6, 0.0, 0.3)
    before = client.states[-1]["time_s"]
    client.close()
    again = drive_client(trial_id, token, header=False)  # browser-style hello authentication
    resumed = again.wait_for("drive")
    assert resumed["phase"] == "driving" and resumed["resumed"] is True
    assert resumed["elapsed_s"] > before
    first = again.wait_for("state")
    assert first["time_s"] > before and first["throttle"] == 0.0  # released when the socket went
    _hold(again, 0.4, 0.0, 0.4)
    assert again.states[-1]["throttle"] == pytest.approx(0.4)
    again.send({"type": "finish"})
    assert again.wait_for("drive", phase="finished")["stored"] is True
    trace = _stored_trace(live_server, trial_id)
    assert trace["time_s"][-1] > before  # one continuous recording across the reconnect
    np.testing.assert_allclose(np.diff(trace["time_s"]), TICK_S, atol=1e-9)


def test_a_second_socket_takes_over(
    live_server: LiveServer, open_session: SessionOpener, drive_client: Clients
) -> None:
    session = open_session(["start_30"])
    token, trial_id = session["invites"][0]["token"], session["trials"][0][0]["id"]
    first = drive_client(trial_id, token)
    _start(first)
    second = drive_client(trial_id, token)
    assert second.wait_for("drive")["resumed"] is True
    assert first.wait_for("notice")["code"] == "taken_over"
    with pytest.raises(ConnectionClosed) as closed:
        first.drain(2.0)
        first.recv(2.0)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 4409
    second.send({"type": "abort"})
    assert second.wait_for("drive")["phase"] == "ready"


def test_cruise_assist_reaches_the_initial_speed_and_hands_over(
    live_server: LiveServer, open_session: SessionOpener, drive_client: Clients
) -> None:
    session = open_session(["tip_30_at_25"])
    client = drive_client(session["trials"][0][0]["id"], session["invites"][0]["token"])
    assert _start(client, cruise_assist=True)["cruise_assist"] is True
    target = 25 / 3.6
    end = time.monotonic() + 40.0
    while time.monotonic() < end:
        client.pedal(0.0)
        client.drain(0.05)
        if client.states and abs(client.states[-1]["speed_mps"] - target) < 0.3:
            break
    assert abs(client.states[-1]["speed_mps"] - target) < 0.3
    assert client.states[-1]["cruise"] is True and client.states[-1]["throttle"] > 0
    client.pedal(0.3)
    assert client.wait_for("notice")["code"] == "cruise_handover"
    _hold(client, 0.3, 0.0, 0.3)
    assert client.states[-1]["cruise"] is False
    assert client.states[-1]["throttle"] == pytest.approx(0.3)
    client.send({"type": "abort"})
    client.wait_for("drive", phase="ready")


def test_refused_sockets_and_commands(
    live_server: LiveServer, open_session: SessionOpener, drive_client: Clients
) -> None:
    session = open_session(["start_30"], evaluators=2)
    (alice, bob) = (invite["token"] for invite in session["invites"])
    alice_trial = session["trials"][0][0]["id"]
    url = f"{live_server.ws_url}/ws/drive/{alice_trial}"
    for headers, code in (
        (bearer("not-a-token"), 4403),
        (bearer(bob), 4403),  # someone else's trial
        (ADMIN, 4403),  # the admin does not drive
    ):
        with connect(url, additional_headers=headers) as ws:
            assert '"field":"token"' in str(ws.recv(timeout=10))
            with pytest.raises(ConnectionClosed) as closed:
                ws.recv(timeout=10)
            assert closed.value.rcvd is not None and closed.value.rcvd.code == code
    with connect(url) as ws:  # no header: the first message must be hello
        ws.send('{"type": "pedal", "throttle": 0, "brake": 0, "t_ms": 0}')
        assert '"field":"token"' in str(ws.recv(timeout=10))
        with pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=10)
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 4401
    with connect(f"{live_server.ws_url}/ws/drive/999999", additional_headers=bearer(alice)) as ws:
        ws.recv(timeout=10)
        with pytest.raises(ConnectionClosed) as closed:
            ws.recv(timeout=10)
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 4403  # as not yours

    client = drive_client(alice_trial, alice)
    client.wait_for("drive")
    for command in ({"type": "finish"}, {"type": "abort"}, {"type": "cruise", "enabled": True}):
        client.send(command)
        assert "no drive is running" in client.wait_for("error")["message"]
    closed_now = live_server.http.post(f"/api/sessions/{session['id']}/close", headers=ADMIN)
    assert closed_now.status_code == 200
    assert client.wait_for("notice")["code"] == "session_closed"  # and the socket is closed
    client = drive_client(alice_trial, alice)  # a socket to the closed session
    client.wait_for("drive")
    client.send({"type": "start"})
    assert "closed" in client.wait_for("error")["message"]


def test_viewer_is_proxied_under_the_studio_origin(
    live_server: LiveServer, open_session: SessionOpener, drive_client: Clients
) -> None:
    session = open_session(["start_30"])
    client = drive_client(session["trials"][0][0]["id"], session["invites"][0]["token"])
    path = client.viewer_url(_start(client))
    page = live_server.http.get(path)
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert live_server.http.get(path.rstrip("/"), follow_redirects=False).status_code == 307
    for ws_path in (path, path.rstrip("/")):  # the viser client drops the trailing slash
        with connect(
            f"{live_server.ws_url}{ws_path}",
            subprotocols=["viser-v1.1.1"],  # type: ignore[list-item]
            max_size=None,
            compression=None,
        ) as viewer:
            assert viewer.subprotocol == "viser-v1.1.1"
            first = viewer.recv(timeout=10)
            assert isinstance(first, bytes) and len(first) > 1000  # the scene, msgpack-encoded
    assert live_server.http.get("/viewer/not-a-key/").status_code == 404
    client.send({"type": "finish"})
    client.wait_for("drive", phase="finished")
    assert live_server.http.get(path).status_code == 404  # stopped with the drive


def test_a_crashed_sim_host_fails_the_drive_and_the_next_drive_gets_a_new_one(
    live_server: LiveServer, open_session: SessionOpener, drive_client: Clients
) -> None:
    session = open_session(["start_30"])
    token, trial_id = session["invites"][0]["token"], session["trials"][0][0]["id"]
    client = drive_client(trial_id, token)
    _start(client)
    _hold(client, 0.3, 0.0, 0.3)
    host = live_server.app.state.drive_manager.host
    assert host.pid is not None and host.pid != os.getpid()
    os.kill(host.pid, signal.SIGKILL)
    failed = client.wait_for("drive", phase="ready")
    assert failed["stored"] is False and "simulation host" in failed["error"]
    client.send({"type": "start"})
    client.wait_for("drive", phase="driving")
    assert live_server.app.state.drive_manager.host.pid != host.pid
    _hold(client, 0.3, 0.0, 0.3)
    assert client.states[-1]["throttle"] == pytest.approx(0.3)
    client.send({"type": "abort"})
    client.wait_for("drive", phase="ready")
