"""Fixtures of the analysis tests: a seeded complete session on the backend tests' database
fixtures (SQLite file, PostgreSQL when configured), and a live studio for the browser."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from pydantic import SecretStr

from backend.settings import REPO_ROOT, Settings
from tests.analysis import seed
from tests.app_state import app_state
from tests.backend import conftest as backend_fixtures
from tests.backend.conftest import ADMIN, ADMIN_TOKEN
from tests.live import Live, live_studio

# The backend tests' database fixtures (SQLite file; PostgreSQL when configured), reused.
database_url = backend_fixtures.database_url
migrated_database_url = backend_fixtures.migrated_database_url
_sqlite_template = backend_fixtures._sqlite_template
_postgres_template = backend_fixtures._postgres_template
settings = backend_fixtures.settings
client = backend_fixtures.client

SEEDED_METRICS = ["peak_jerk_mps3", "response_delay_s", "accel_fluct_rms_mps2"]


@pytest.fixture
def seeded(client: TestClient) -> tuple[seed.Seeded, dict[tuple[int, int, str, str], int]]:
    """A complete two-variant, eight-evaluator session over all 37 conditions, with recorded
    drive metrics on every trial and a headless run of the first variant."""
    session = seed.create_session(client, ADMIN)
    given = seed.submit_scores(client, session)
    factory = app_state(client).session_factory
    seed.seed_drive_metrics(factory, session, SEEDED_METRICS)
    seed.seed_headless_run(factory, "fcv_midsize", {}, 0, list(seed.CONDITIONS), SEEDED_METRICS)
    return session, given


@pytest.fixture
def live(tmp_path: Path) -> Iterator[Live]:
    """The studio with its real frontend on a free loopback port."""
    live_settings = Settings(
        database_url=f"sqlite:///{tmp_path / 'evaluations.db'}",
        admin_token=SecretStr(ADMIN_TOKEN),
        traces_dir=tmp_path / "traces",
        frontend_dir=REPO_ROOT / "frontend",
    )
    with live_studio(live_settings) as running:
        yield running


@contextmanager
def admin_tab(
    browser: Any, timeout_ms: int, init_scripts: Sequence[str] = (), failed_loads: bool = False
) -> Iterator[Any]:
    """A dashboard tab (1400×1000) logged in with the admin token, ``init_scripts`` added; the
    block fails on any page error or console error (a failed resource load too if
    ``failed_loads``)."""
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    context.add_init_script(f"sessionStorage.setItem('studio.adminToken', '{ADMIN_TOKEN}')")
    for script in init_scripts:
        context.add_init_script(script)
    tab = context.new_page()
    tab.set_default_timeout(timeout_ms)
    errors: list[str] = []
    tab.on("pageerror", lambda e: errors.append(str(e)))
    tab.on(
        "console",
        lambda m: (
            errors.append(m.text)
            if m.type == "error"
            and (failed_loads or not m.text.startswith("Failed to load resource"))
            else None
        ),
    )
    yield tab
    context.close()
    assert errors == []
