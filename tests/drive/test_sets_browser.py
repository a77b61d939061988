"""End to end in Chromium: a triangle session from the invite link: three real (short) drives
labelled only "Drive 1/2/3", the choice, and the result the admin reads."""

from __future__ import annotations

import pytest

from .conftest import ADMIN, LiveServer, SessionOpener

pytestmark = [pytest.mark.integration, pytest.mark.browser]

TIMEOUT_MS = 60_000


def _drive(page, number: int) -> None:
    """Start the chosen drive, wait until it runs, finish it and wait until it is stored."""
    page.wait_for_function("() => document.getElementById('link').textContent === 'connected'")
    page.wait_for_function("() => document.getElementById('instructions').children.length > 0")
    assert page.inner_text("#vehicle-label").startswith(f"Drive {number} ·")
    page.click("#start")
    page.wait_for_function("() => !document.getElementById('finish').disabled")
    page.click("#finish")
    page.wait_for_function(
        "() => document.getElementById('drive-status').textContent.startsWith('Drive stored')"
    )
    page.wait_for_selector(f"#answer-drives li[data-drive='{number}']:has-text('driven')")


def test_a_triangle_session_in_the_browser(
    live_server: LiveServer, open_session: SessionOpener, browser
) -> None:
    session = open_session(
        ["tip_30_at_25"], kind="triangle", variants=["fcv_midsize", "conventional_midsize"]
    )
    invite = session["invites"][0]
    trials = session["trials"][0]
    assert [t["vehicle_label"] for t in trials] == ["Drive 1", "Drive 2", "Drive 3"]
    context = browser.new_context(viewport={"width": 1100, "height": 760})
    context.add_init_script("localStorage.setItem('fcv.viewer.lowres', '1')")
    page = context.new_page()
    page.set_default_timeout(TIMEOUT_MS)
    errors: list[str] = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    try:
        page.goto(invite["url"])
        page.wait_for_selector(f"#trial-list button[data-trial='{trials[0]['id']}'].current")
        assert page.inner_text("#progress") == "0 of 1 sets answered"
        names = [b.inner_text() for b in page.query_selector_all("#trial-list .name")]
        assert names == [f"Set 1 · Drive {k} · tip_30_at_25" for k in (1, 2, 3)]
        assert page.is_hidden("#scoring")  # a drive of a set is not scored
        for number in (1, 2, 3):
            _drive(page, number)
            if number < 3:
                assert page.is_disabled("#answer-submit")
                page.click("#next-drive")
                page.wait_for_selector(
                    f"#trial-list button[data-trial='{trials[number]['id']}'].current"
                )
        assert page.is_hidden("#next-drive") and page.is_enabled("#answer-submit")
        question = page.inner_text("#answer-question")
        assert question.endswith("Which drive was different?")
        page.click("#answer-choices label:has-text('Drive 2')")
        page.click("#answer-submit")
        page.wait_for_function(
            "() => document.getElementById('answer-status').textContent.startsWith('Answer saved')"
        )
        assert page.inner_text("#progress") == "1 of 1 sets answered"
        assert "last set" in page.inner_text("#answer-status")
        assert page.is_disabled("#answer-submit")
        assert not errors, errors
    finally:
        context.close()

    sets = live_server.http.get(f"/api/sessions/{session['id']}/sets", headers=ADMIN).json()
    assert sets[0]["answer"] == 2 and all(d["driven"] for d in sets[0]["drives"])
    result = live_server.http.get(
        f"/api/sessions/{session['id']}/discrimination", headers=ADMIN
    ).json()
    overall = result["overall"]
    assert overall["answered"] == 1 and overall["correct"] == int(sets[0]["correct"] == 2)
    assert overall["p_value"] == pytest.approx(1.0 if overall["correct"] == 0 else 1 / 3)
