"""Suite-wide fixtures: the browser for end-to-end tests, and a loud report when it was skipped.

Browser tests take the ``chromium_executable`` fixture (Debian's Chromium at /usr/bin/chromium,
driven by Playwright). Where Chromium is missing they are skipped, and the session ends with a
banner saying so; with ``STUDIO_REQUIRE_BROWSER=1`` (set by ``.ci/run``) a missing browser is a
failure instead. Hypothesis runs without its per-example deadline (the ``studio`` profile).

`make test` runs the suite on pytest-xdist's workers (``--dist loadgroup``): every test gets an
``xdist_group``, its module's (a module's tests and module-scoped fixtures stay on one worker),
except the browser tests, which are one group of their own: one after another on one worker,
so two headless Chromiums never render (in software) at the same time.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from hypothesis import settings

# Property tests check values, never speed: no per-example deadline (a loaded machine took 360 ms
# for an example hypothesis would have failed at its 200 ms default).
settings.register_profile("studio", deadline=None)
settings.load_profile("studio")

CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def _find_chromium() -> str | None:
    for candidate in ("/usr/bin/chromium", shutil.which("chromium") or ""):
        if candidate and Path(candidate).exists():
            return candidate
    return None


@pytest.fixture(scope="session")
def chromium_executable() -> str:
    """Path of Debian's Chromium; skip (or fail under STUDIO_REQUIRE_BROWSER=1) if missing."""
    path = _find_chromium()
    if path is None:
        msg = "Chromium not found at /usr/bin/chromium (apt-get install chromium)"
        if os.environ.get("STUDIO_REQUIRE_BROWSER") == "1":
            pytest.fail(f"{msg}; STUDIO_REQUIRE_BROWSER=1 requires the browser tests to run")
        pytest.skip(msg)
    return path


@pytest.fixture(scope="session")
def browser(chromium_executable: str):
    """A headless Playwright Chromium browser for the whole session."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(
            executable_path=chromium_executable, headless=True, args=CHROMIUM_ARGS
        )
        yield b
        b.close()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            group = "browser" if item.get_closest_marker("browser") else item.nodeid.split("::")[0]
            item.add_marker(pytest.mark.xdist_group(group))


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    skipped = [
        r
        for r in terminalreporter.stats.get("skipped", [])
        if "Chromium not found" in str(getattr(r, "longrepr", ""))
    ]
    if skipped:
        bar = "!" * 78
        terminalreporter.write_line(bar, red=True, bold=True)
        terminalreporter.write_line(
            f"BROWSER TESTS SKIPPED ({len(skipped)}): Chromium is not installed. "
            "Install it with `apt-get install chromium`;",
            red=True,
            bold=True,
        )
        terminalreporter.write_line(
            "CI sets STUDIO_REQUIRE_BROWSER=1, which turns this skip into a failure.",
            red=True,
            bold=True,
        )
        terminalreporter.write_line(bar, red=True, bold=True)
