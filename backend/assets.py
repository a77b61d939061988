"""Browser assets the studio serves itself, and HTTP compression.

- plotly.js (never a CDN): the npm "basic" bundle (bar + scatter, 1.2 MB, installed by
  ``make`` from package.json) when present, else the full bundle inside the plotly Python
  package. Served at :data:`PLOTLY_URL`; the pages that load it get the URL with
  ``?v=<content hash>`` (:func:`plotly_page`: a script's ``src`` or a preload's ``href``), and
  only that versioned URL is cached as
  ``immutable`` for a year. Any other URL of it is revalidated (ETag, 304). The gzip encoding is
  compressed once per file, not per request.
- :class:`CompressedPaths`: starlette's GZip for the JSON API, the pages and the static files,
  and nothing else: websockets (``/ws/…``, the viewer's socket) and the viewer proxy
  (``/viewer/…``) pass through untouched.
"""

from __future__ import annotations

import gzip
import hashlib
import threading
from dataclasses import dataclass
from pathlib import Path

import anyio.to_thread
import plotly
from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, Response
from starlette.middleware.gzip import GZipMiddleware
from starlette.types import ASGIApp, Receive, Scope, Send

from backend.settings import REPO_ROOT

PLOTLY_BASIC_JS = REPO_ROOT / "node_modules" / "plotly.js-basic-dist-min" / "plotly-basic.min.js"
PLOTLY_FULL_JS = Path(plotly.__file__).resolve().parent / "package_data" / "plotly.min.js"
PLOTLY_URL = "/api/assets/plotly.min.js"
IMMUTABLE = "public, max-age=31536000, immutable"
REVALIDATE = "no-cache"
JAVASCRIPT = "text/javascript; charset=utf-8"

COMPRESSED_PREFIXES = ("/api/", "/static/", "/admin", "/openapi.json")
"""Paths whose HTTP responses may be gzip-encoded (JSON, CSV, HTML, JS, CSS)."""
GZIP_LEVEL = 6
GZIP_MINIMUM_BYTES = 1000

router = APIRouter(prefix="/api/assets", tags=["assets"])


def plotly_js_path() -> Path:
    """The plotly.js file the studio serves (the smaller basic bundle when installed)."""
    return PLOTLY_BASIC_JS if PLOTLY_BASIC_JS.is_file() else PLOTLY_FULL_JS


@dataclass
class Asset:
    """A file read once: its bytes, a version (content hash) and, once :meth:`compress` ran,
    the bytes' gzip encoding (``gzipped``)."""

    path: Path
    stamp: tuple[int, int]
    body: bytes
    version: str
    gzipped: bytes | None = None

    @property
    def etag(self) -> str:
        """A weak entity tag (the gzip and identity encodings are the same content)."""
        return f'W/"{self.version}"'

    def compress(self) -> bytes:
        """The gzip encoding, compressed on the first call (tens of ms for plotly.js)."""
        with _gzip_lock:
            if self.gzipped is None:
                self.gzipped = gzip.compress(self.body, compresslevel=9, mtime=0)
            return self.gzipped


_assets: dict[Path, Asset] = {}
_assets_lock = threading.Lock()
_gzip_lock = threading.Lock()  # apart, so a page never waits for a compression


def _stamp(path: Path) -> tuple[int, int]:
    stat = path.stat()
    return (stat.st_mtime_ns, stat.st_size)


def cached_asset(path: Path) -> Asset | None:
    """The cached :class:`Asset` of ``path`` if the file is unchanged (one ``stat``), else None."""
    cached = _assets.get(path)
    return cached if cached is not None and cached.stamp == _stamp(path) else None


def load_asset(path: Path) -> Asset:
    """``path`` read and hashed (about 1 ms for plotly.js), cached until the file changes."""
    stamp = _stamp(path)
    with _assets_lock:
        cached = _assets.get(path)
        if cached is not None and cached.stamp == stamp:
            return cached
        body = path.read_bytes()
        asset = Asset(
            path=path,
            stamp=stamp,
            body=body,
            version=hashlib.sha256(body).hexdigest()[:16],
        )
        _assets[path] = asset
        return asset


def plotly_version() -> str:
    """The content hash in the versioned plotly.js URL."""
    return load_asset(plotly_js_path()).version


def versioned_plotly_url() -> str:
    """:data:`PLOTLY_URL` with the current content hash (cached immutably by browsers)."""
    return f"{PLOTLY_URL}?v={plotly_version()}"


def _matches(if_none_match: str, etag: str) -> bool:
    tags = {t.strip() for t in if_none_match.split(",")}
    return "*" in tags or etag in tags or etag.removeprefix("W/") in tags


@router.get("/plotly.min.js", include_in_schema=False)
async def plotly_js(request: Request, v: str | None = None) -> Response:
    """plotly.js from a package installed on this machine; immutable under the current ``v``.

    Served from memory on the event loop (no worker thread to wait for while the page's other
    requests are computed); reading and compressing, once per file, happen in a thread."""
    path = plotly_js_path()
    asset = cached_asset(path)
    if asset is None:
        asset = await anyio.to_thread.run_sync(load_asset, path)
    headers = {
        "Cache-Control": IMMUTABLE if v == asset.version else REVALIDATE,
        "ETag": asset.etag,
        "Vary": "Accept-Encoding",
    }
    if _matches(request.headers.get("if-none-match", ""), asset.etag):
        return Response(status_code=304, headers=headers)
    if "gzip" in request.headers.get("accept-encoding", ""):
        headers["Content-Encoding"] = "gzip"
        body = asset.gzipped
        if body is None:
            body = await anyio.to_thread.run_sync(asset.compress)
        return Response(body, media_type=JAVASCRIPT, headers=headers)
    return Response(asset.body, media_type=JAVASCRIPT, headers=headers)


def plotly_page(page: Path) -> Response | None:
    """An HTML page of ``frontend/`` that loads plotly.js, with the versioned URL put in and
    revalidated on every visit (so a new plotly.js reaches the browser with the next page
    view); None for a page that does not load plotly.js. The page may load it with a script
    (``src=``) or preload it for a script its code adds later (``href=``, the dashboard)."""
    text = page.read_text(encoding="utf-8")
    markers = [f'{attribute}="{PLOTLY_URL}"' for attribute in ("src", "href")]
    if not any(marker in text for marker in markers):
        return None
    versioned = versioned_plotly_url()
    for marker in markers:
        text = text.replace(marker, marker.replace(PLOTLY_URL, versioned))
    return HTMLResponse(text, headers={"Cache-Control": REVALIDATE})


class CompressedPaths:
    """GZip (starlette's middleware) for HTTP requests under :data:`COMPRESSED_PREFIXES`;
    every other request (websockets, the viewer proxy, ``/``) goes straight to the app."""

    def __init__(self, app: ASGIApp, prefixes: tuple[str, ...] = COMPRESSED_PREFIXES) -> None:
        self.app = app
        self.prefixes = prefixes
        self.gzip = GZipMiddleware(app, minimum_size=GZIP_MINIMUM_BYTES, compresslevel=GZIP_LEVEL)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope["path"].startswith(self.prefixes):
            await self.gzip(scope, receive, send)
        else:
            await self.app(scope, receive, send)
