"""Blinding on the drive side, through a real uvicorn server: the drive socket's drive info
and the 3D view's title show a blinded session's vehicle by its label only."""

from __future__ import annotations

import time
from collections.abc import Callable

import pytest
import zstandard
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from .conftest import ADMIN, DriveClient, LiveServer, SessionOpener

pytestmark = pytest.mark.integration
Clients = Callable[..., DriveClient]

SECRET = "Secret Prototype"


def _decoded(frame: bytes) -> bytes:
    """The msgpack part of one viser frame: [8 B size][8 B compressed size][zstd payload]…"""
    size = int.from_bytes(frame[:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    return zstandard.ZstdDecompressor().decompress(
        frame[16 : 16 + compressed], max_output_size=size
    )


def _viewer_bytes(live: LiveServer, path: str, seconds: float = 3.0) -> bytes:
    """The messages the drive's 3D view sends a new client in ``seconds`` (msgpack)."""
    received = b""
    with connect(
        f"{live.ws_url}{path}",
        subprotocols=["viser-v1.1.1"],  # type: ignore[list-item]
        max_size=None,
        compression=None,
    ) as viewer:
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                message = viewer.recv(timeout=left)
            except (TimeoutError, ConnectionClosed):
                break
            assert isinstance(message, bytes)
            received += _decoded(message)
    return received


@pytest.mark.parametrize("blinded", [True, False])
def test_drive_info_and_viewer_title_follow_the_blinding(
    live_server: LiveServer, open_session: SessionOpener, drive_client: Clients, blinded: bool
) -> None:
    made = live_server.http.post("/api/vehicles", json={"name": SECRET}, headers=ADMIN)
    assert made.status_code == 201, made.text
    session = open_session(["start_30"], variants=[SECRET], blinded=blinded)
    trial = session["trials"][0][0]
    client = drive_client(trial["id"], session["invites"][0]["token"])
    greeting = client.wait_for("drive")
    assert greeting["vehicle_label"] == trial["vehicle_label"] == "Vehicle A"
    assert greeting["vehicle_name"] == (None if blinded else SECRET)
    client.send({"type": "start"})
    driving = client.wait_for("drive", phase="driving")
    assert (driving["vehicle_label"], driving["vehicle_name"]) == (
        greeting["vehicle_label"],
        greeting["vehicle_name"],
    )
    title = "FCV drive · Vehicle A" + ("" if blinded else f" ({SECRET})")
    assert live_server.app.state.drive_manager.viewer_title(trial["id"]) == title
    scene = _viewer_bytes(live_server, client.viewer_url(driving))  # the view follows the drive
    assert title.encode() in scene
    assert (SECRET.encode() in scene) is not blinded
    for message in [greeting, driving]:
        assert (SECRET in str(message)) is not blinded
    client.send({"type": "abort"})
    client.wait_for("drive", phase="ready")
