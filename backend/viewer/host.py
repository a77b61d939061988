"""The viewer host: every 3D viewer (a viser server per drive or replay) in a process of its own.

A viser server runs its own thread and event loop and encodes every scene and GUI update in
Python; eight of them in the web process took about 0.4 of a CPU and, through the GIL, delayed
the drive sockets' pedal input and state stream by several milliseconds at the 99th percentile.
So the web process keeps only :class:`RemoteViewer` handles; the viewers live in the viewer host
(:func:`serve`, started with ``spawn`` on first use, restarted if it died), which imports
viser, numpy and the scene, and no web, database or simulation code.

The web process talks to it through two pipes:

- commands (any thread, under a lock; small tuples): ``("create", token, title)``,
  ``("update", key, row_bytes, throttle, brake, cruise, jerk)``, ``("rewind", key)``,
  ``("stop", key)``, ``("info", token)``, ``("cameras", token, key)`` and ``("shutdown",)``;
- replies, read by one thread: ``("created", token, key, port)``, ``("failed", token, message)``,
  ``("info", token, modules)`` and ``("cameras", token, positions)``.

Viewers are built and stopped on worker threads of the viewer host, so building one (a few
hundred ms) never holds up the updates of the others. Viewers are never critical: if the viewer
host is gone, updates are dropped and the next viewer starts a new one.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import multiprocessing as mp
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from backend.processes import VIEWER_NICE, lower_priority, start_without_main

log = logging.getLogger(__name__)

CREATE_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 10.0


class ViewerUnavailable(RuntimeError):
    """The viewer host could not make a viewer (not running, or the viewer failed to start)."""


class RemoteViewer:
    """A viewer in the viewer host (the :class:`backend.drive.session.Viewer` protocol)."""

    def __init__(self, host: ViewerHost, key: str, port: int) -> None:
        self._host = host
        self.url_key = key
        self.port = port
        self._stopped = False

    def update(
        self, row: np.ndarray, throttle: float, brake: float, cruise: bool, jerk_mps3: float
    ) -> None:
        """Show the newest state: ``row`` in ``STATE_FIELDS`` order, pedals in [0, 1], the
        display jerk (m/s³). Dropped if the viewer host is gone."""
        if not self._stopped:
            row_bytes = np.ascontiguousarray(row, dtype=np.float64).tobytes()
            self._host.send("update", self.url_key, row_bytes, throttle, brake, cruise, jerk_mps3)

    def rewind(self) -> None:
        """Forget the time history (after a seek in a replay)."""
        if not self._stopped:
            self._host.send("rewind", self.url_key)

    def cameras(self, timeout_s: float = 10.0) -> list[tuple[float, float, float]]:
        """The camera position of each connected client (world, m): who is watching, and
        from where (for checks and tests)."""
        return self._host.ask("cameras", self.url_key, timeout_s=timeout_s)[0]

    def stop(self) -> None:
        """Stop the viewer's server and free its port. Idempotent."""
        if not self._stopped:
            self._stopped = True
            self._host.send("stop", self.url_key)


class ViewerHost:
    """The viewer process (started on first use) and the thread that reads its replies."""

    def __init__(self) -> None:
        self._ctx = mp.get_context("spawn")
        self._lock = threading.Lock()
        self._process: Any = None
        self._commands: Connection | None = None
        # token -> (answered, answer, the process asked): a reader fails only its own process's
        self._waiting: dict[int, tuple[threading.Event, list[Any], Any]] = {}
        self._tokens = itertools.count(1)

    @property
    def pid(self) -> int | None:
        """The viewer process's id (None when none runs)."""
        process = self._process
        return process.pid if process is not None else None

    @property
    def alive(self) -> bool:
        """Whether the viewer process runs."""
        process = self._process
        return process is not None and process.is_alive()

    def _ensure(self) -> None:
        """Start the process (again, if it died). Call with the lock held."""
        if self._process is not None and self._process.is_alive():
            return
        self._close_pipes()
        commands_r, commands_w = self._ctx.Pipe(duplex=False)
        replies_r, replies_w = self._ctx.Pipe(duplex=False)
        process = self._ctx.Process(
            target=serve, args=(commands_r, replies_w), name="fcv-viewer-host", daemon=True
        )
        start_without_main(process)
        commands_r.close()
        replies_w.close()
        self._process, self._commands = process, commands_w
        threading.Thread(
            target=self._read, args=(replies_r, process), name="viewer-host-replies", daemon=True
        ).start()
        log.info("viewer host %s started", process.pid)

    def _close_pipes(self) -> None:
        if self._commands is not None:
            with contextlib.suppress(OSError):
                self._commands.close()
        self._commands = None

    def send(self, *command: Any) -> bool:
        """Send one command; False (nothing sent) when the viewer host is not running."""
        with self._lock:
            if self._commands is None or not self.alive:
                return False
            try:
                self._commands.send(command)
            except (OSError, EOFError, ValueError):
                return False
        return True

    def ask(self, command: str, *args: Any, timeout_s: float) -> list[Any]:
        """Send ``(command, token, *args)`` and wait for the reply's values;
        :class:`ViewerUnavailable` on a failure or no answer."""
        token = next(self._tokens)
        done, out = threading.Event(), []
        try:
            with self._lock:
                self._ensure()
                self._waiting[token] = (done, out, self._process)
            if not self.send(command, token, *args) or not done.wait(timeout_s):
                raise ViewerUnavailable("the viewer host did not answer")
            if out[0] == "failed":
                raise ViewerUnavailable(str(out[1]))
            return out[1:]
        finally:
            self._waiting.pop(token, None)

    def create(self, title: str = "FCV drive", timeout_s: float = CREATE_TIMEOUT_S) -> RemoteViewer:
        """A new viewer (its viser server listening on a loopback port); blocking, so call it
        off the event loop. :class:`ViewerUnavailable` if it could not be made."""
        key, port = self.ask("create", title, timeout_s=timeout_s)
        return RemoteViewer(self, key, port)

    def modules(self, timeout_s: float = 30.0) -> list[str]:
        """The modules the viewer host imported (for checks and tests)."""
        return self.ask("info", timeout_s=timeout_s)[0]

    def stop(self, timeout_s: float = STOP_TIMEOUT_S) -> None:
        """Stop every viewer and the process. Idempotent."""
        with self._lock:
            process = self._process
            if process is None:
                return
            with contextlib.suppress(OSError, EOFError, ValueError):
                if self._commands is not None:
                    self._commands.send(("shutdown",))
        process.join(timeout_s)
        if process.is_alive():
            log.warning("the viewer host did not stop in %.0f s: terminating it", timeout_s)
            process.terminate()
            process.join(5.0)
        with self._lock:
            self._close_pipes()
            if self._process is process:
                self._process = None

    def _read(self, replies: Connection, process: Any) -> None:
        try:
            while True:
                reply = replies.recv()
                kind, token = reply[0], reply[1]
                waiter = self._waiting.get(token)
                if waiter is not None:
                    waiter[1].extend([kind, *reply[2:]])
                    waiter[0].set()
        except (EOFError, OSError):
            pass
        finally:
            with contextlib.suppress(OSError):
                replies.close()
            for done, out, asked in list(self._waiting.values()):  # nobody will answer them now
                if asked is process and not done.is_set():
                    out.extend(["failed", "the viewer host stopped"])
                    done.set()


# ---- the viewer process ------------------------------------------------------------------
class _Viewers:
    """The viewer host's side: viewers by key, built and stopped on worker threads."""

    def __init__(self, replies: Connection) -> None:
        from backend.viewer.scene import DriveViewer

        self._factory = DriveViewer
        self._replies = replies
        self._reply_lock = threading.Lock()
        self._viewers: dict[str, Any] = {}
        self._lock = threading.Lock()
        self._failed: set[str] = set()
        self._workers = ThreadPoolExecutor(max_workers=2, thread_name_prefix="viewer-build")

    def _reply(self, *reply: Any) -> None:
        with self._reply_lock, contextlib.suppress(OSError, EOFError, ValueError):
            self._replies.send(reply)

    def _create(self, token: int, title: str) -> None:
        try:
            viewer = self._factory(title=title)
        except Exception as exc:
            log.exception("a viewer could not start")
            self._reply("failed", token, f"the 3D viewer could not start: {exc}")
            return
        with self._lock:
            self._viewers[viewer.url_key] = viewer
        self._reply("created", token, viewer.url_key, viewer.port)

    def handle(self, command: tuple[Any, ...]) -> bool:
        """One command; False at shutdown."""
        kind = command[0]
        if kind == "update":
            _, key, row, throttle, brake, cruise, jerk = command
            with self._lock:
                viewer = self._viewers.get(key)
            if viewer is not None:
                try:
                    state = np.frombuffer(row, dtype=np.float64)
                    viewer.update(state, throttle, brake, cruise, jerk)
                except Exception:
                    if key not in self._failed:
                        self._failed.add(key)
                        log.exception("viewer %s: the update failed", key[:6])
        elif kind == "rewind":
            with self._lock:
                viewer = self._viewers.get(command[1])
            if viewer is not None:
                viewer.rewind()
        elif kind == "create":
            self._workers.submit(self._create, command[1], command[2])
        elif kind == "stop":
            with self._lock:
                viewer = self._viewers.pop(command[1], None)
            self._failed.discard(command[1])
            if viewer is not None:
                self._workers.submit(viewer.stop)
        elif kind == "info":
            modules = sorted(name for name in sys.modules if not name.startswith("_"))
            self._reply("info", command[1], modules)
        elif kind == "cameras":
            with self._lock:
                viewer = self._viewers.get(command[2])
            if viewer is None:
                self._reply("failed", command[1], "no such viewer")
            else:
                clients = viewer.server.get_clients().values()
                positions = [tuple(float(v) for v in c.camera.position) for c in clients]
                self._reply("cameras", command[1], positions)
        elif kind == "shutdown":
            return False
        return True

    def close(self) -> None:
        with self._lock:
            viewers = list(self._viewers.values())
            self._viewers.clear()
        for viewer in viewers:
            with contextlib.suppress(Exception):
                viewer.stop()
        self._workers.shutdown(wait=True, cancel_futures=True)


def serve(commands: Connection, replies: Connection) -> None:
    """The viewer host's main function: handle commands until ``("shutdown",)`` or until the
    web process is gone."""
    logging.basicConfig(level=logging.WARNING, format="viewer host: %(levelname)s %(message)s")
    lower_priority(VIEWER_NICE)  # 3D frames yield to the drive sockets on a busy machine
    viewers = _Viewers(replies)
    try:
        while True:
            try:
                command = commands.recv()
            except (EOFError, OSError):
                break
            if not viewers.handle(command):
                break
    finally:
        viewers.close()
        with contextlib.suppress(OSError):
            replies.close()
