"""A studio served by a real uvicorn on a free loopback port (drive, browser and analysis tests,
and the results benchmark), with the options of ``python -m backend``
(:func:`backend.limits.uvicorn_options`: per-message deflate off, client messages capped)."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import httpx
import uvicorn
from fastapi import FastAPI

from backend.app import create_app
from backend.limits import uvicorn_options
from backend.settings import Settings


@dataclass
class Live:
    """A running studio: base URL, the app (for its session factory) and an HTTP client."""

    base_url: str
    app: FastAPI
    http: httpx.Client

    @property
    def ws_url(self) -> str:
        """The base URL with the websocket scheme."""
        return "ws" + self.base_url[len("http") :]


@contextmanager
def live_studio(settings: Settings) -> Iterator[Live]:
    """Serve ``create_app(settings)`` on 127.0.0.1:<free port> until the block ends (the
    settings' host and port become that address, so invite links point at this server)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    app = create_app(settings.model_copy(update={"host": "127.0.0.1", "port": port}))
    config = uvicorn.Config(app, log_level="warning", lifespan="on", **uvicorn_options(settings))
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30.0
    while not server.started:
        if time.monotonic() > deadline or not thread.is_alive():
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.02)
    base = f"http://127.0.0.1:{port}"
    try:
        # a pooled connection is dropped after 2 s idle: uvicorn closes idle ones after 5 s
        # (timeout_keep_alive), httpx keeps them 5 s too, and a request sent on one the server
        # is closing at that moment is reset (a POST is not retried)
        limits = httpx.Limits(keepalive_expiry=2.0)
        with httpx.Client(base_url=base, timeout=30.0, limits=limits) as http:
            yield Live(base_url=base, app=app, http=http)
    finally:
        server.should_exit = True
        thread.join(30.0)
        sock.close()
