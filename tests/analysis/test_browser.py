"""Browser end to end: log in, create a variant and a two-variant eight-evaluator session in
the dashboard, seed the scores through the API, and read the results page: the charts render
(plot elements present, screenshot not blank) and the numbers shown match the API."""

from __future__ import annotations

import io
import re

import numpy as np
import pytest
from PIL import Image

from tests.analysis import seed
from tests.analysis.conftest import ADMIN, ADMIN_TOKEN
from tests.live import Live

pytestmark = [pytest.mark.integration, pytest.mark.browser]

TIMEOUT_MS = 20_000


def _pixel_std(png: bytes) -> float:
    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=np.float64)
    return float(pixels.std())


def _close(shown: str | float, value: float, decimals: int) -> bool:
    """A number shown with ``decimals`` decimals is ``value`` rounded (either way at a tie)."""
    return abs(float(shown) - value) <= 0.5 * 10**-decimals + 1e-9


def test_dashboard_session_to_results(browser, live: Live) -> None:
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    page = context.new_page()
    console_errors: list[str] = []
    page.on(
        "console",
        lambda m: (
            console_errors.append(m.text)
            if m.type == "error" and not m.text.startswith("Failed to load resource")
            else None
        ),
    )
    page.on("pageerror", lambda e: console_errors.append(str(e)))
    page.set_default_timeout(TIMEOUT_MS)

    page.goto(f"{live.base_url}/admin")
    page.fill("#token", "not-the-token-at-all")
    page.click("#login button[type=submit]")
    page.wait_for_selector("#login .error")
    page.fill("#token", ADMIN_TOKEN)
    page.click("#login button[type=submit]")
    page.wait_for_selector("#sessions, #create-session")

    # A variant from the preset's parameter tree; a value out of range is reported inline.
    page.goto(f"{live.base_url}/admin#/vehicles")
    page.wait_for_selector("#variant-form input[name='vcu.antijerk_time_constant_s']")
    page.fill("#variant-form input[name=name]", "slow anti-jerk")
    page.fill("#variant-form input[name='vcu.antijerk_time_constant_s']", "5")
    page.click("#variant-form button[type=submit]")
    inline = page.wait_for_selector("[data-for='vcu.antijerk_time_constant_s']:not(:empty)")
    assert "1" in inline.inner_text()
    page.fill("#variant-form input[name='vcu.antijerk_time_constant_s']", "0.12")
    page.click("#variant-form button[type=submit]")
    page.wait_for_selector("#vehicles td:text-is('slow anti-jerk')")

    # A session with both vehicles and eight named evaluators.
    page.goto(f"{live.base_url}/admin#/sessions")
    form = page.wait_for_selector("#create-session")
    for box in form.query_selector_all("input[name=variant]"):
        box.check()
    page.fill("#create-session input[name=name]", "Browser panel")
    page.check("#create-session input[name=allow_scoring_without_drive]")  # seeded, not driven
    page.fill("#create-session textarea[name=names]", "\n".join(f"Driver {i}" for i in range(8)))
    page.click("#create-session button[type=submit]")
    page.wait_for_selector("#invites input.invite")
    links = [el.input_value() for el in page.query_selector_all("#invites input.invite")]
    assert len(links) == 8
    tokens = [re.search(r"#token=(.+)$", link).group(1) for link in links]  # type: ignore[union-attr]
    page.click("button.open")
    page.wait_for_selector(".status.open")

    session_id = int(page.url.rsplit("/", 1)[1])
    body = live.http.get(f"/api/sessions/{session_id}", headers=ADMIN).json()
    assert [e["name"] for e in body["evaluators"]] == [f"Driver {i}" for i in range(8)]
    seeded = seed.Seeded(
        session_id=session_id,
        variant_ids=[v["id"] for v in body["variants"]],
        evaluator_ids=[e["id"] for e in body["evaluators"]],
        tokens=tokens,
        variant_name="slow anti-jerk",
    )
    # the drives first: the session (made in the form) is scored after each trial's drive
    seed.seed_drive_metrics(live.app.state.session_factory, seeded, ["response_delay_s"])
    seed.submit_scores(live.http, seeded)

    page.goto(f"{live.base_url}/admin#/sessions/{session_id}/results")
    page.wait_for_selector("#main[data-ready=results]")
    page.wait_for_selector("#figures .figures[data-drawn=all]")
    plots = page.query_selector_all("#figures .js-plotly-plot")
    assert len(plots) == 11  # the paper's Figs. 11-21
    assert len(page.query_selector_all("#figures .bars path")) > 100
    assert _pixel_std(page.locator("#fig-11").screenshot()) > 10.0
    assert page.query_selector("#scatter.js-plotly-plot") is not None
    assert len(page.query_selector_all("#scatter .scatterlayer .point")) >= 3

    api = live.http.get(f"/api/sessions/{session_id}/analysis", headers=ADMIN).json()
    for row in api["indicators"][:: len(api["indicators"]) // 12]:
        selector = (
            f"#indicators tr[data-variant='{row['session_variant_id']}']"
            f"[data-condition='{row['condition']}'][data-indicator='{row['indicator']}']"
        )
        shown = {k: page.inner_text(f"{selector} td.{k}") for k in ("mean", "sd", "n", "ci")}
        low, high = (float(x) for x in shown["ci"].strip("[]").split(","))
        assert _close(shown["mean"], row["mean"], 2) and _close(shown["sd"], row["sd"], 2)
        assert _close(low, row["ci_low"], 2) and _close(high, row["ci_high"], 2)
        assert shown["n"] == str(row["n"])
    for category in api["agreement"]["categories"]:
        shown = page.inner_text(f"#agreement tr[data-category='{category['category']}'] td.icc-k")
        assert _close(shown.split()[0], category["icc_average"]["value"], 3)
        alpha = page.inner_text(f"#agreement tr[data-category='{category['category']}'] td.alpha")
        assert _close(alpha, category["alpha_ordinal"], 3)
    flagged = [r["evaluator_id"] for r in api["agreement"]["raters"] if r["outlier"]]
    assert flagged == [seeded.evaluator_ids[7]]
    assert page.query_selector(f"#raters tr.outlier[data-evaluator='{flagged[0]}']") is not None
    assert "complete-case" in page.inner_text("#missing-policy")

    # The printable report draws the same figures.
    page.click("#report-link")
    page.wait_for_selector("#report[data-ready=report]")
    assert len(page.query_selector_all("#report .js-plotly-plot")) == 11
    pdf = page.pdf(format="A4")
    assert pdf.startswith(b"%PDF") and len(pdf) > 10_000

    assert console_errors == []
    context.close()
