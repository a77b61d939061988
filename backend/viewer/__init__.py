"""The 3D viewer of a drive (viser) and its same-origin proxy under ``/viewer/{key}/``.

The names are loaded on first use (PEP 562), so the viewer host process, which imports
:mod:`backend.viewer.host` and :mod:`backend.viewer.scene`, loads no web code with them.
"""

from __future__ import annotations

import importlib
from typing import Any

_NAMES = {
    "DriveViewer": "backend.viewer.scene",
    "ViewerHost": "backend.viewer.host",
    "ViewerRegistry": "backend.viewer.proxy",
    "register": "backend.viewer.proxy",
    "viewer_url": "backend.viewer.proxy",
}

__all__ = sorted(_NAMES)


def __getattr__(name: str) -> Any:
    if name in _NAMES:
        return getattr(importlib.import_module(_NAMES[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
