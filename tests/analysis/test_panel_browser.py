"""Browser end to end: the panel-performance page of a seeded session with replicates shows its
plots, the flags the API raises and the mixed-model table, and links to the results without
the flagged evaluators."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from tests.analysis import seed
from tests.analysis.conftest import ADMIN, admin_tab
from tests.live import Live

pytestmark = [pytest.mark.integration, pytest.mark.browser]

TIMEOUT_MS = 60_000
CONDITIONS = ["start_30", "start_50", "cruise_30", "cruise_50", "tip_30_at_25", "tip_50_at_25"]
PLOTS = ["f-plot", "p-plot", "mse-plot", "p-mse-plot", "profile-plot", "tucker-plot"]


@pytest.fixture
def page(browser, live: Live) -> Iterator[Any]:
    """A dashboard tab logged in with the admin token; fails the test on any page error."""
    with admin_tab(browser, TIMEOUT_MS, failed_loads=True) as tab:
        yield tab


def test_panel_page_renders_the_plots_flags_and_mixed_model(page, live: Live) -> None:
    session = seed.create_session(live.http, ADMIN, 8, CONDITIONS, replicates=2)
    seed.submit_replicated_scores(live.http, session, ADMIN)
    sid = session.session_id
    api = live.http.get(f"/api/sessions/{sid}/panel", headers=ADMIN).json()
    assert api["flags"], "the seeded noisy rater is flagged"

    page.goto(f"{live.base_url}/admin#/sessions/{sid}/panel")
    page.wait_for_selector("#main[data-ready=panel]")
    page.wait_for_selector("#panel-charts[data-drawn=all]", state="attached")
    for plot in PLOTS:
        assert page.locator(f"#{plot} .main-svg").count() >= 1, plot
    # one bar series per evaluator in the F plot
    assert page.locator("#f-plot g.trace.bars").count() == len(api["evaluators"])
    # one square per evaluator × indicator of the shown Manhattan block
    block = api["manhattan"][0]
    squares = page.locator("#manhattan-plot g.trace.scatter path.point").count()
    assert squares == len(block["evaluators"]) * len(block["indicators"])

    shown = [li.inner_text() for li in page.query_selector_all("#flags li.flag")]
    assert shown == [f["text"] for f in api["flags"]]
    rows = page.query_selector_all("#panel-anova tbody tr")
    assert [r.get_attribute("data-indicator") for r in rows] == [
        a["indicator"] for a in api["anova"]
    ]
    first = api["anova"][0]
    assert rows[0].query_selector(".product-f").inner_text() == f"{first['product_f']:.2f}"

    # another indicator in the profile plot redraws it with one line per evaluator + the mean
    page.select_option("#profile-plot-indicator", api["profiles"][-1]["indicator"])
    page.wait_for_function(
        "n => document.querySelectorAll('#profile-plot g.trace.scatter').length === n",
        arg=len(api["evaluators"]) + 1,
    )
    assert api["profiles"][-1]["indicator"] in page.text_content("#profile-plot .gtitle")

    page.click("#results-without")
    page.wait_for_selector("#main[data-ready=results]")
    kept = api["without_flagged"]["kept"]
    assert page.url.endswith(f"results?evaluators={','.join(map(str, kept))}")
    note = page.inner_text(".selection[data-for=means]")
    assert f"use {len(kept)} of {len(api['evaluators'])} evaluators" in note
