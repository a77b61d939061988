"""plotly.js under a versioned, immutable URL; gzip for the API, pages and static files but
not for websockets or the viewer proxy; the dashboard's module preloads cover its imports."""

from __future__ import annotations

import gzip
import hashlib
import re
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi import FastAPI, WebSocket
from fastapi.responses import PlainTextResponse
from fastapi.testclient import TestClient
from pydantic import SecretStr

from backend import assets
from backend.app import create_app
from backend.settings import REPO_ROOT, Settings
from tests.backend.conftest import ADMIN, ADMIN_TOKEN, TEST_HOSTS

FRONTEND = REPO_ROOT / "frontend"
GZIP = {"Accept-Encoding": "gzip"}
IDENTITY = {"Accept-Encoding": "identity"}


@pytest.fixture
def studio(tmp_path: Path) -> Iterator[TestClient]:
    """The studio with its real frontend on a SQLite file."""
    settings = Settings(
        database_url=f"sqlite:///{tmp_path / 'evaluations.db'}",
        admin_token=SecretStr(ADMIN_TOKEN),
        traces_dir=tmp_path / "traces",
        frontend_dir=FRONTEND,
        allowed_hosts=TEST_HOSTS,
    )
    with TestClient(create_app(settings)) as client:
        yield client


def _plotly_src(html: str) -> str:
    """The URL of the page's plotly.js: its script's, or the one it preloads for the script
    its code adds when it first draws a chart (the dashboard)."""
    script = r'<script src="([^"]*plotly[^"]*)"'
    preload = r'<link rel="preload" href="([^"]*plotly[^"]*)" as="script"'
    match = re.search(f"{script}|{preload}", html)
    assert match, "the page has no plotly.js script"
    return match.group(1) or match.group(2)


@pytest.mark.parametrize("page", ["/admin", "/static/admin.html", "/static/admin-report.html"])
def test_pages_load_plotly_under_its_content_hash(studio: TestClient, page: str) -> None:
    response = studio.get(page)
    assert response.status_code == 200 and response.headers["content-type"].startswith("text/html")
    assert response.headers["cache-control"] == "no-cache"  # a new plotly.js: the next view
    version = hashlib.sha256(assets.plotly_js_path().read_bytes()).hexdigest()[:16]
    assert _plotly_src(response.text) == f"/api/assets/plotly.min.js?v={version}"


def test_plotly_is_immutable_only_under_the_current_version(studio: TestClient) -> None:
    src = _plotly_src(studio.get("/admin").text)
    current = studio.get(src, headers=GZIP)
    assert current.status_code == 200
    assert current.headers["cache-control"] == "public, max-age=31536000, immutable"
    assert current.headers["content-encoding"] == "gzip"
    assert current.headers["content-type"].startswith("text/javascript")
    assert "Accept-Encoding" in current.headers["vary"]
    body = assets.plotly_js_path().read_bytes()
    assert current.content == body  # httpx decodes the gzip
    assert int(current.headers["content-length"]) < len(body) // 2  # compressed on the wire

    for other in ("/api/assets/plotly.min.js", "/api/assets/plotly.min.js?v=0123456789abcdef"):
        stale = studio.get(other, headers=IDENTITY)
        assert stale.status_code == 200 and stale.headers["cache-control"] == "no-cache"
        assert "content-encoding" not in stale.headers and stale.content == body
    etag = current.headers["etag"]
    revalidated = studio.get("/api/assets/plotly.min.js", headers={"If-None-Match": etag})
    assert revalidated.status_code == 304 and revalidated.content == b""
    changed = studio.get("/api/assets/plotly.min.js", headers={"If-None-Match": 'W/"other"'})
    assert changed.status_code == 200


def test_api_json_and_static_modules_are_gzipped(studio: TestClient) -> None:
    conditions = studio.get("/api/conditions", headers=GZIP)
    assert conditions.status_code == 200 and conditions.headers["content-encoding"] == "gzip"
    assert len(conditions.json()["conditions"]) == 37
    plain = studio.get("/api/conditions", headers=IDENTITY)
    assert "content-encoding" not in plain.headers and plain.json() == conditions.json()
    module = studio.get("/static/admin/results.js", headers=GZIP)
    assert module.headers["content-encoding"] == "gzip"
    assert module.text == (FRONTEND / "admin" / "results.js").read_text(encoding="utf-8")
    sessions = studio.get("/api/sessions", headers={**ADMIN, **GZIP})
    assert sessions.status_code == 200  # small bodies are sent as they are
    assert "content-encoding" not in sessions.headers and sessions.json() == []


def _wrapped_app() -> FastAPI:
    inner = FastAPI()
    text = "x" * 20_000

    @inner.get("/viewer/{key}/")
    def viewer(key: str) -> PlainTextResponse:
        return PlainTextResponse(text)

    @inner.get("/api/big")
    def big() -> PlainTextResponse:
        return PlainTextResponse(text)

    @inner.websocket("/ws/echo")
    async def echo(ws: WebSocket) -> None:
        await ws.accept()
        await ws.send_text(await ws.receive_text())
        await ws.close()

    inner.add_middleware(assets.CompressedPaths)
    return inner


def test_websockets_and_the_viewer_proxy_pass_through_uncompressed() -> None:
    with TestClient(_wrapped_app()) as client:
        api = client.get("/api/big", headers=GZIP)
        assert api.headers["content-encoding"] == "gzip" and len(api.text) == 20_000
        viewer = client.get("/viewer/abc/", headers=GZIP)
        assert "content-encoding" not in viewer.headers
        assert viewer.headers["content-length"] == "20000"
        with client.websocket_connect("/ws/echo") as ws:
            ws.send_text("pedal 0.5")
            assert ws.receive_text() == "pedal 0.5"


def test_the_gzip_encoding_of_an_asset_is_computed_once(tmp_path: Path) -> None:
    file = tmp_path / "lib.js"
    file.write_text("var a = 1;\n" * 1000)
    asset = assets.load_asset(file)
    assert asset.gzipped is None  # not before a browser asks for it
    encoded = asset.compress()
    assert gzip.decompress(encoded) == file.read_bytes() and asset.compress() is encoded
    assert assets.load_asset(file) is asset and assets.cached_asset(file) is asset
    file.write_text("var b = 2;\n" * 1000)  # a changed file is read again
    assert assets.cached_asset(file) is None
    changed = assets.load_asset(file)
    assert changed.body == file.read_bytes() and changed.version != asset.version


def _imports(module: Path, seen: set[str]) -> set[str]:
    """``module``'s relative imports and theirs, as paths under ``frontend/``."""
    text = module.read_text(encoding="utf-8")
    for relative in re.findall(r'^import [^;]*? from "(\.\.?/[\w/.-]+\.js)";$', text, re.M):
        target = (module.parent / relative).resolve()
        name = target.relative_to(FRONTEND.resolve()).as_posix()
        if name not in seen:
            seen.add(name)
            _imports(target, seen)
    return seen


def test_admin_page_preloads_every_module_it_imports() -> None:
    html = (FRONTEND / "admin.html").read_text(encoding="utf-8")
    preloaded = set(re.findall(r'<link rel="modulepreload" href="/static/([\w/-]+\.js)"', html))
    graph = _imports(FRONTEND / "admin" / "app.js", {"admin/app.js"})
    assert len(graph) >= 9
    assert preloaded == graph


def test_static_files_are_revalidated_before_use(studio: TestClient) -> None:
    first = studio.get("/static/admin/app.js")
    assert first.status_code == 200 and first.headers["cache-control"] == "no-cache"
    validator = first.headers["etag"]
    again = studio.get("/static/admin/app.js", headers={"If-None-Match": validator})
    assert again.status_code == 304 and again.content == b""  # unchanged: nothing resent
    page = studio.get("/static/admin.html")
    assert page.status_code == 200 and page.headers["cache-control"] == "no-cache"


def test_the_studio_address_is_a_landing_page(studio: TestClient) -> None:
    root = studio.get("/", follow_redirects=False)
    assert root.status_code == 200 and root.headers["content-type"].startswith("text/html")
    page = root.text
    for link in ('href="/admin"', 'href="/docs"'):
        assert link in page, link
    assert "admin token" in page and "/evaluate#token=" in page  # sign-in and the invite link
    assert studio.get("/docs").status_code == 200


def test_every_page_has_a_favicon(studio: TestClient) -> None:
    icon = studio.get("/favicon.ico")  # what browsers ask for by themselves (the admin pages)
    assert icon.status_code == 200 and icon.headers["content-type"].startswith("image/svg+xml")
    assert icon.content == (FRONTEND / "favicon.svg").read_bytes()
    assert icon.text.lstrip().startswith("<svg")
    for page in ("/", "/evaluate"):
        html = studio.get(page).text
        assert '<link rel="icon" href="/static/favicon.svg" type="image/svg+xml">' in html, page
    assert studio.get("/static/favicon.svg").status_code == 200
