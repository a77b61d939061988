"""Helpers for the studio's own child processes (sim host, viewer host, batch-run worker).

Priorities, from first to last: the sim host (``SCHED_FIFO`` when allowed, its own doing), the
web process (normal), the viewer host (:data:`VIEWER_NICE`) and the batch-run worker
(:data:`BATCH_NICE`): on a busy machine the drive sockets' pedals and states go ahead of 3D
frames, and both ahead of headless matrix runs, without raising the web process above other
programs on the machine.
"""

from __future__ import annotations

import contextlib
import os
import sys
import types
from typing import Any

VIEWER_NICE = 5
BATCH_NICE = 10


def start_without_main(process: Any) -> None:
    """Start a spawned process that does not re-import the parent's ``__main__``.

    ``spawn`` normally runs the parent's main script (or module) again in the child; whatever
    that imports (a server script imports the whole web app) would load into the child. With
    a blank ``__main__`` while the process starts, the child imports only what its target needs.
    """
    main = sys.modules["__main__"]
    sys.modules["__main__"] = types.ModuleType("__main__")
    try:
        process.start()
    finally:
        sys.modules["__main__"] = main


def lower_priority(nice: int) -> str:
    """Run the calling process at nice value ``nice`` (at least), for background work; what
    it runs with now (``nice …``, or ``normal`` where nice values are not supported)."""
    with contextlib.suppress(AttributeError, OSError):
        current = os.nice(0)
        if current < nice:
            os.nice(nice - current)
        return f"nice {os.nice(0)}"
    return "normal"
