"""Fixtures of the backend tests: a real database (SQLite file, and PostgreSQL when configured),
the app on it, an admin client and helpers to set up sessions.

``STUDIO_TEST_POSTGRES_URL`` names a PostgreSQL server; each test gets a fresh database on it.
With ``STUDIO_REQUIRE_POSTGRES=1`` a missing or unreachable server fails the PostgreSQL tests
instead of skipping them.

``database_url`` is an empty database (the migration tests start there); the app's
``settings`` get a fresh database already migrated to head: a copy of a template the test
process migrated once (a copied SQLite file; ``CREATE DATABASE … TEMPLATE`` on PostgreSQL), so
each test does not run every migration again. The app then finds it at head, as on any
restart.
"""

from __future__ import annotations

import shutil
import uuid
from collections.abc import Callable, Generator, Iterator
from pathlib import Path
from typing import Any

import psycopg
import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict
from sqlalchemy.engine import make_url

from backend.app import create_app
from backend.db import Database
from backend.settings import Settings

ADMIN_TOKEN = "test-admin-token-0123456789abcdef"
ADMIN = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
TEST_HOSTS = ["testserver", "127.0.0.1"]
"""The hosts the tests address: TestClient's ``testserver`` and the loopback address of the
tests that serve the app with uvicorn (the settings' ``allowed_hosts``)."""


class _Environment(BaseSettings):
    """The test run's own environment switches (read like the app's settings, prefix STUDIO_)."""

    model_config = SettingsConfigDict(env_prefix="STUDIO_", extra="ignore")

    test_postgres_url: str | None = None
    require_postgres: bool = False


ENV = _Environment()


def bearer(token: str) -> dict[str, str]:
    """An Authorization header for ``token``."""
    return {"Authorization": f"Bearer {token}"}


def _postgres_admin() -> tuple[Any, str]:
    """The configured server's URL and the DSN of its maintenance database (or skip/fail)."""
    if not ENV.test_postgres_url:
        if ENV.require_postgres:
            pytest.fail("STUDIO_REQUIRE_POSTGRES=1 but STUDIO_TEST_POSTGRES_URL is not set")
        pytest.skip("STUDIO_TEST_POSTGRES_URL not set")
    url = make_url(ENV.test_postgres_url)
    return url, url.set(drivername="postgresql").render_as_string(hide_password=False)


def _postgres_database(template: str | None = None) -> Generator[str]:
    """A fresh database on the configured server (empty, or a copy of ``template``); dropped
    afterwards."""
    url, admin_dsn = _postgres_admin()
    name = f"studio_test_{uuid.uuid4().hex[:12]}"
    create = f'CREATE DATABASE "{name}"' + (f' TEMPLATE "{template}"' if template else "")
    try:
        with psycopg.connect(admin_dsn, autocommit=True, connect_timeout=5) as conn:
            conn.execute(create)
    except psycopg.OperationalError as exc:
        if ENV.require_postgres:
            pytest.fail(f"PostgreSQL at {ENV.test_postgres_url} is unreachable: {exc}")
        pytest.skip(f"PostgreSQL unreachable: {exc}")
    try:
        yield url.set(database=name).render_as_string(hide_password=False)
    finally:
        with psycopg.connect(admin_dsn, autocommit=True) as conn:
            conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


DATABASES = ["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)]


@pytest.fixture(params=DATABASES)
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """A real, empty database: a SQLite file, then (if configured) a PostgreSQL database."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'evaluations.db'}"
    else:
        yield from _postgres_database()


def _migrate(url: str) -> None:
    database = Database(url)
    try:
        database.migrate()
    finally:
        database.dispose()  # SQLite: the last connection closed checkpoints the WAL into the file


@pytest.fixture(scope="session")
def _sqlite_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A SQLite file migrated to head, once per test process."""
    path = tmp_path_factory.mktemp("template") / "evaluations.db"
    _migrate(f"sqlite:///{path}")
    assert not path.with_name(path.name + "-wal").exists(), "the template's WAL was left over"
    return path


@pytest.fixture(scope="session")
def _postgres_template() -> Iterator[str]:
    """The name of a PostgreSQL database migrated to head, once per test process."""
    database = _postgres_database()
    url = next(database)
    _migrate(url)
    try:
        yield str(make_url(url).database)
    finally:
        database.close()


@pytest.fixture(params=DATABASES)
def migrated_database_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """A real database at the migrations' head: a copy of the SQLite template, then (if
    configured) a PostgreSQL database made from the PostgreSQL template."""
    if request.param == "sqlite":
        path = tmp_path / "evaluations.db"
        shutil.copyfile(request.getfixturevalue("_sqlite_template"), path)
        yield f"sqlite:///{path}"
    else:
        yield from _postgres_database(request.getfixturevalue("_postgres_template"))


def _settings(database_url: str, directory: Path) -> Settings:
    return Settings(
        database_url=database_url,
        admin_token=SecretStr(ADMIN_TOKEN),
        public_url="http://studio.test",
        allowed_hosts=TEST_HOSTS,
        traces_dir=directory / "traces",
        frontend_dir=directory / "frontend",
        run_progress_interval_s=0.05,
        # the API tests try wrong tokens on many routes on purpose; the failed-login throttle
        # has tests of its own (tests/backend/test_limits.py)
        login_max_failures=1000,
    )


@pytest.fixture
def settings(migrated_database_url: str, tmp_path: Path) -> Settings:
    """Settings for an isolated studio: own database (migrated), trace directory, no
    frontend."""
    return _settings(migrated_database_url, tmp_path)


@pytest.fixture
def client(settings: Settings) -> Iterator[TestClient]:
    """A TestClient on a freshly created (and started) app."""
    with TestClient(create_app(settings)) as test_client:
        yield test_client


@pytest.fixture(scope="module", params=DATABASES)
def module_client(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[TestClient]:
    """One started app per test module and database (a SQLite file, then PostgreSQL when
    configured): for the tests that only add sessions of their own and never need an empty
    studio. A module uses it as its ``client`` with ``client = shared_client`` (below)."""
    directory = tmp_path_factory.mktemp("studio")
    if request.param == "sqlite":
        urls: Iterator[str] = iter([f"sqlite:///{directory / 'evaluations.db'}"])
    else:
        urls = _postgres_database()
    url = next(urls)
    try:
        with TestClient(create_app(_settings(url, directory))) as test_client:
            yield test_client
    finally:
        next(urls, None)  # drops the PostgreSQL database


@pytest.fixture
def shared_client(module_client: TestClient) -> TestClient:
    """The module's shared app (:func:`module_client`); a test module that imports it as
    ``client`` runs its tests, and ``make_session``, on one app per database."""
    return module_client


SessionMaker = Callable[..., dict[str, Any]]


@pytest.fixture
def make_session(client: TestClient) -> SessionMaker:
    """Create (and by default open) a session through the API; returns the created body.

    Its trials may be scored without a drive unless the test says otherwise
    (``allow_scoring_without_drive=False``): the REST tests score trials nobody drove."""

    def make(open_it: bool = True, **body: Any) -> dict[str, Any]:
        body.setdefault("allow_scoring_without_drive", True)
        body.setdefault("name", "Panel")
        body.setdefault("variants", ["fcv_midsize"])
        body.setdefault("seed", 1234)
        created = client.post("/api/sessions", json=body, headers=ADMIN)
        assert created.status_code == 201, created.text
        data = created.json()
        if open_it:
            opened = client.post(f"/api/sessions/{data['id']}/open", headers=ADMIN)
            assert opened.status_code == 200, opened.text
        return data

    return make
