"""The viewer host: the 3D viewers' viser servers in a process of their own."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal

import numpy as np
import pytest
from websockets.exceptions import InvalidHandshake
from websockets.sync.client import connect

from backend.processes import VIEWER_NICE, Question
from backend.viewer.host import RewindViewer, ViewerHost
from sim_core.layout import STATE_FIELDS, STATE_INDEX
from sim_core.params import load_vehicle

from .conftest import wait_until

pytestmark = pytest.mark.integration

WEB_MODULES = ("fastapi", "starlette", "uvicorn", "sqlalchemy", "backend.drive", "backend.models")


def _row(distance_m: float) -> np.ndarray:
    row = np.zeros(len(STATE_FIELDS))
    row[STATE_INDEX["distance_m"]] = distance_m
    row[STATE_INDEX["speed_mps"]] = 10.0
    return row


def test_viewers_run_in_their_own_process_and_stream_their_updates() -> None:
    host = ViewerHost()
    try:
        viewer = host.create(load_vehicle("fcv_midsize"), "test drive")
        assert host.pid is not None and host.pid != os.getpid()
        modules = host.modules()
        assert "viser" in modules and "backend.viewer.scene" in modules
        # 3D frames are below the web process, which carries the drive sockets
        assert os.getpriority(os.PRIO_PROCESS, host.pid) >= max(os.nice(0), VIEWER_NICE)
        assert not [m for m in modules if m.startswith(WEB_MODULES)]

        with connect(
            f"ws://127.0.0.1:{viewer.port}",
            subprotocols=["viser-v1.1.1"],  # type: ignore[list-item]
            max_size=None,
            compression=None,
        ) as ws:
            scene = ws.recv(timeout=10)
            assert isinstance(scene, bytes) and len(scene) > 1000  # the scene, msgpack-encoded
            with pytest.raises(TimeoutError):  # a static scene sends nothing more ...
                while True:
                    ws.recv(timeout=1.0)
            for k in range(5):  # ... until the car moves
                viewer.update(_row(1.0 + k), 0.3, 0.0, False, 0.0)
            assert isinstance(ws.recv(timeout=10), bytes)
        viewer.rewind()
        viewer.stop()
        viewer.stop()  # idempotent
        viewer.update(_row(9.0), 0.3, 0.0, False, 0.0)  # a stopped viewer drops updates

        def refused() -> bool:
            try:
                with connect(f"ws://127.0.0.1:{viewer.port}", open_timeout=2):
                    return False
            except (OSError, InvalidHandshake):  # nothing listens, or viser is shutting down
                return True

        wait_until(refused)  # its server stopped and freed the port
        assert host.alive
    finally:
        host.stop()
    assert not host.alive and host.pid is None
    host.stop()  # idempotent


def test_a_dead_viewer_host_is_replaced_by_the_next_viewer() -> None:
    host = ViewerHost()
    try:
        first = host.create(load_vehicle("fcv_midsize"))
        pid = host.pid
        assert pid is not None
        os.kill(pid, signal.SIGKILL)
        wait_until(lambda: not host.alive)
        first.update(_row(1.0), 0.0, 0.0, False, 0.0)  # dropped, no error
        assert host.send(RewindViewer(first.url_key)) is False
        second = host.create(load_vehicle("fcv_midsize"))
        assert host.alive and host.pid not in (None, pid)
        assert second.url_key != first.url_key
    finally:
        host.stop()


def test_a_gone_viewer_host_fails_only_the_questions_asked_of_it() -> None:
    host = ViewerHost()
    old, new = object(), object()  # the process that went away, and the one started after it
    asked_old, asked_new = Question(old), Question(new)
    host._child._questions.update({1: asked_old, 2: asked_new})
    replies, sender = mp.Pipe(duplex=False)
    sender.close()  # the old process's end: gone
    host._read(replies, old)
    assert asked_old.done.is_set() and asked_old.error == "the viewer host stopped"
    assert not asked_new.done.is_set() and asked_new.error is None  # still waits for its answer
    assert asked_new.answer is None
