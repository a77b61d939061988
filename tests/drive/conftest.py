"""Fixtures of the drive tests: the studio served by a real uvicorn on a free loopback port.

``live_server`` runs uvicorn (websockets, per-message deflate off, like ``python -m backend``)
in a thread on a socket bound to 127.0.0.1:0, with its own SQLite file and trace directory.
``open_session`` creates and opens an evaluation session through the REST API and returns
its invite tokens and trials.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import msgspec
import pytest
import zstandard
from pydantic import SecretStr
from websockets.sync.client import ClientConnection, connect

from backend.settings import REPO_ROOT, Settings
from tests.live import Live, live_studio

ADMIN_TOKEN = "drive-test-admin-token-0123456789"
ADMIN = {"Authorization": f"Bearer {ADMIN_TOKEN}"}


def wait_until(condition: Callable[[], bool], timeout_s: float = 30.0) -> None:
    """Poll ``condition`` every 10 ms until it holds; TimeoutError after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > end:
            raise TimeoutError("condition not met")
        time.sleep(0.01)


def bearer(token: str) -> dict[str, str]:
    """An Authorization header for ``token``."""
    return {"Authorization": f"Bearer {token}"}


LiveServer = Live
VISER_SUBPROTOCOL = "viser-v1.1.1"


def _viser_strings(obj: Any, out: list[str]) -> None:
    if isinstance(obj, str):
        out.append(obj)
    elif isinstance(obj, dict):
        for value in obj.values():
            _viser_strings(value, out)
    elif isinstance(obj, list | tuple):
        for value in obj:
            _viser_strings(value, out)


def viewer_texts(live: Live, path: str, seconds: float = 2.0) -> str:
    """Every text a browser showing the 3D view at ``path`` gets in ``seconds`` (GUI labels,
    HTML, chart series), joined: opened like the viser client, through the studio's proxy.

    A frame of viser 1.1.1 is two little-endian uint64 (msgpack size, compressed size), the
    zstd-compressed msgpack of ``{"messages": [...], ...}``, then raw binary buffers.
    """
    out: list[str] = []
    with connect(
        f"{live.ws_url}{path}",
        subprotocols=[VISER_SUBPROTOCOL],  # type: ignore[list-item]
        max_size=None,
        compression=None,
    ) as viewer:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                frame = viewer.recv(timeout=left)
            except TimeoutError:
                break
            assert isinstance(frame, bytes)
            size = int.from_bytes(frame[:8], "little")
            packed = int.from_bytes(frame[8:16], "little")
            inner = zstandard.ZstdDecompressor().decompress(
                frame[16 : 16 + packed], max_output_size=size
            )
            _viser_strings(msgspec.msgpack.decode(inner), out)
    return " ".join(out)


@pytest.fixture
def live_server(tmp_path: Path) -> Iterator[LiveServer]:
    """The studio served by uvicorn on a free loopback port (torn down after the test)."""
    settings = Settings(
        database_url=f"sqlite:///{tmp_path / 'evaluations.db'}",
        admin_token=SecretStr(ADMIN_TOKEN),
        traces_dir=tmp_path / "traces",
        frontend_dir=REPO_ROOT / "frontend",
    )
    with live_studio(settings) as running:
        yield running
    host = running.app.state.drive_manager.host
    assert not host.alive, "the sim host outlived the server"


SessionOpener = Callable[..., dict[str, Any]]


@pytest.fixture
def open_session(live_server: LiveServer) -> SessionOpener:
    """Create and open a session; returns ``{"id", "invites", "trials": [[trial, …] per
    evaluator]}``."""

    def make(conditions: list[str], evaluators: int = 1, **body: Any) -> dict[str, Any]:
        body.setdefault("name", "Drive panel")
        body.setdefault("variants", ["fcv_midsize"])
        body.setdefault("seed", 42)
        panel = [{"name": f"Driver {i + 1}"} for i in range(evaluators)]
        created = live_server.http.post(
            "/api/sessions",
            json={**body, "conditions": conditions, "evaluators": panel},
            headers=ADMIN,
        )
        assert created.status_code == 201, created.text
        data = created.json()
        opened = live_server.http.post(f"/api/sessions/{data['id']}/open", headers=ADMIN)
        assert opened.status_code == 200, opened.text
        trials = []
        for invite in data["invites"]:
            got = live_server.http.get(
                f"/api/sessions/{data['id']}/trials", headers=bearer(invite["token"])
            )
            assert got.status_code == 200, got.text
            trials.append(got.json())
        return {"id": data["id"], "invites": data["invites"], "trials": trials}

    return make


class DriveClient:
    """A synchronous drive socket with helpers to wait for message types."""

    def __init__(self, live: LiveServer, trial_id: int, token: str, header: bool = True) -> None:
        headers = bearer(token) if header else None
        self.ws: ClientConnection = connect(
            f"{live.ws_url}/ws/drive/{trial_id}",
            additional_headers=headers,
            compression=None,
            open_timeout=10,
        )
        if not header:
            self.send({"type": "hello", "token": token})
        self.states: list[dict[str, Any]] = []
        self.others: list[dict[str, Any]] = []

    def send(self, message: dict[str, Any] | str) -> None:
        """Send a dict as JSON, or a raw string as it is."""
        self.ws.send(message if isinstance(message, str) else json.dumps(message))

    def pedal(self, throttle: float, brake: float = 0.0, t_ms: float | None = None) -> None:
        """Send one pedal message stamped with this process's monotonic clock (ms)."""
        stamp = time.perf_counter() * 1e3 if t_ms is None else t_ms
        self.send({"type": "pedal", "throttle": throttle, "brake": brake, "t_ms": stamp})

    def recv(self, timeout_s: float = 10.0) -> dict[str, Any]:
        """The next message (states are also collected in :attr:`states`)."""
        message = json.loads(self.ws.recv(timeout=timeout_s))
        if message["type"] == "state":
            self.states.append(message)
        else:
            self.others.append(message)
        return message

    def wait_for(self, kind: str, timeout_s: float = 20.0, **match: Any) -> dict[str, Any]:
        """The next message of type ``kind`` whose fields equal ``match``."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no {kind} message matching {match}")
            message = self.recv(left)
            if message["type"] == kind and all(message.get(k) == v for k, v in match.items()):
                return message

    def viewer_url(self, driving: dict[str, Any], timeout_s: float = 60.0) -> str:
        """The 3D view's URL of the drive that ``driving`` (its first ``driving`` info) started:
        in it, or in the drive info that follows once the view is built."""
        if driving["viewer_url"]:
            return str(driving["viewer_url"])
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no drive info with a viewer_url")
            message = self.recv(left)
            if (
                message["type"] == "drive"
                and message["phase"] == "driving"
                and message["viewer_url"]
            ):
                return str(message["viewer_url"])

    def drain(self, duration_s: float) -> None:
        """Receive (and collect) messages for ``duration_s``."""
        end = time.monotonic() + duration_s
        while (left := end - time.monotonic()) > 0:
            try:
                self.recv(left)
            except TimeoutError:
                return

    def close(self) -> None:
        """Close the socket."""
        self.ws.close()


@pytest.fixture
def drive_client(live_server: LiveServer) -> Iterator[Callable[..., DriveClient]]:
    """Open drive sockets (closed after the test)."""
    clients: list[DriveClient] = []

    def make(trial_id: int, token: str, header: bool = True) -> DriveClient:
        client = DriveClient(live_server, trial_id, token, header)
        clients.append(client)
        return client

    yield make
    for client in clients:
        client.close()
