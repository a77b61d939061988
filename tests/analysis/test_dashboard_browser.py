"""Browser end to end for the dashboard pages the results test does not cover: the progress
page refreshing itself, comparing two vehicles, a headless matrix run from the vehicles page,
its predicted scores with a stored panel refit, and opening, closing and deleting a session
(with its confirmation). Every number shown is checked against the API."""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING, Any

import pytest

from backend.domain import RunStatus
from backend.models import BatchRun, ScoreHistory, Trial, utcnow
from sim_core.conditions import CONDITIONS
from tests.analysis import seed
from tests.analysis.conftest import ADMIN, admin_tab
from tests.backend.conftest import bearer
from tests.live import Live

if TYPE_CHECKING:
    from playwright.sync_api import Dialog

pytestmark = [pytest.mark.integration, pytest.mark.browser]

TIMEOUT_MS = 30_000
START = ["start_30", "start_50", "start_80"]
TIP = [c for c in CONDITIONS if CONDITIONS[c].category == "tip_in_tip_out"]


@pytest.fixture
def page(browser, live: Live) -> Iterator[Any]:
    """A dashboard tab logged in with the admin token; fails the test on any page error."""
    with admin_tab(browser, TIMEOUT_MS) as tab:
        yield tab


def _close(shown: str, value: float, decimals: int) -> bool:
    """A number shown with ``decimals`` decimals is ``value`` rounded."""
    return abs(float(shown) - value) <= 0.5 * 10**-decimals + 1e-9


def _states(page: Any, evaluator_id: int) -> list[str]:
    cells = page.query_selector_all(f"#progress tr[data-evaluator='{evaluator_id}'] td.state")
    return [c.get_attribute("data-state") or "" for c in cells]


def test_progress_page_shows_states_and_refreshes_itself(page, live: Live) -> None:
    session = seed.create_session(live.http, ADMIN, evaluators=2, conditions=START[:2])
    sid = session.session_id
    seed.submit_scores(live.http, session, raters=[0])  # the first rater: all scored
    auth = bearer(session.tokens[1])
    trials = live.http.get(f"/api/sessions/{sid}/trials", headers=auth).json()
    partial, driven = trials[0], trials[1]
    put = live.http.put(
        f"/api/sessions/{sid}/scores",
        json={"scores": [{"trial_id": partial["id"], "indicator": "jerk", "score": 3}]},
        headers=auth,
    )
    assert put.status_code == 200, put.text
    with live.app.state.session_factory() as db:
        db.get(Trial, driven["id"]).finished_at = utcnow()  # driven, not yet scored
        db.commit()

    page.goto(f"{live.base_url}/admin#/sessions/{sid}/progress")
    page.wait_for_selector("#progress td.state")
    api = live.http.get(f"/api/sessions/{sid}/progress", headers=ADMIN).json()
    for evaluator, row in zip(api["evaluators"], api["matrix"], strict=True):
        assert _states(page, evaluator["id"]) == row
    assert {s for row in api["matrix"] for s in row} == {"scored", "partial", "driven", "pending"}
    assert api["scored_cells"] == 4 and api["total_cells"] == 8
    assert page.inner_text("#progress-summary") == "4/8 scored"
    assert page.inner_text(f"#progress tr[data-evaluator='{session.evaluator_ids[0]}'] td.done")
    cell = (
        f"#progress tr[data-evaluator='{session.evaluator_ids[1]}'] "
        f"td[data-variant='{driven['session_variant_id']}']"
        f"[data-condition='{driven['condition']['id']}']"
    )
    assert page.get_attribute(cell, "data-state") == "driven"

    # a score posted through the API shows up without reloading the page
    page.evaluate("window.__samePage = 'yes'")
    scores = [
        {"trial_id": driven["id"], "indicator": i, "score": 5}
        for i in driven["condition"]["indicators"]
    ]
    put = live.http.put(f"/api/sessions/{sid}/scores", json={"scores": scores}, headers=auth)
    assert put.status_code == 200, put.text
    page.wait_for_selector(f"{cell}[data-state=scored]", timeout=15_000)
    assert page.evaluate("window.__samePage") == "yes"
    page.wait_for_function(
        "() => document.getElementById('progress-summary').textContent === '5/8 scored'"
    )
    api = live.http.get(f"/api/sessions/{sid}/progress", headers=ADMIN).json()
    assert api["scored_cells"] == 5
    for evaluator, row in zip(api["evaluators"], api["matrix"], strict=True):
        assert _states(page, evaluator["id"]) == row


def _anchored_run(live: Live) -> int:
    """A done run of fcv_midsize anchored to conventional_midsize, as the run worker stores it
    (anchored and absolute predicted scores); its id."""
    results = {
        "vehicle": {"name": "fcv_midsize", "preset": "fcv_midsize", "overrides": {}},
        "results": [
            {
                "condition": "tip_30_at_25",
                "category": "tip_in_tip_out",
                "status": "ok",
                "metrics": {"response_delay_s": 0.21},
                "predicted_scores": {"speed_response": 5.5, "jerk": 4.25},
                "predicted_scores_absolute": {"speed_response": 6.0, "jerk": 3.0},
            }
        ],
    }
    reference: dict[str, Any] = {"name": "conventional_midsize", "preset": "conventional_midsize",
                 "variant_id": None, "overrides": {}}  # fmt: skip
    with live.app.state.session_factory() as db:
        run = BatchRun(status=RunStatus.DONE, progress=1.0, vehicle="fcv_midsize",
                       preset="fcv_midsize", overrides={}, conditions=["tip_30_at_25"],
                       reference=reference, results=results, traces={},
                       started_at=utcnow(), finished_at=utcnow())  # fmt: skip
        db.add(run)
        db.commit()
        return run.id


def test_compare_two_vehicles_side_by_side(page, live: Live) -> None:
    anchored = _anchored_run(live)
    overrides = {"vcu.antijerk_time_constant_s": 0.12, "vehicle.mass_kg": 2100.0}
    created = live.http.post(
        "/api/vehicles",
        json={"name": "heavy, slow anti-jerk", "preset": "fcv_midsize", "overrides": overrides},
        headers=ADMIN,
    )
    assert created.status_code == 201, created.text
    variant_id = created.json()["id"]
    preset = live.http.get("/api/vehicles/fcv_midsize", headers=ADMIN).json()
    variant = live.http.get(f"/api/vehicles/{variant_id}", headers=ADMIN).json()
    value = {r["path"]: r["value"] for r in preset["parameters"]}
    varied = {r["path"]: r["value"] for r in variant["parameters"]}

    page.goto(f"{live.base_url}/admin#/vehicles")
    page.wait_for_selector("#compare-a")
    page.select_option("#compare-a", "fcv_midsize")
    page.select_option("#compare-b", str(variant_id))
    page.click("#compare-run")
    page.wait_for_selector("#compare tbody tr")
    header = [th.inner_text() for th in page.query_selector_all("#compare thead th")]
    assert header[1:3] == ["fcv_midsize", "heavy, slow anti-jerk"]
    rows = page.query_selector_all("#compare tbody tr")
    assert sorted(r.get_attribute("data-path") for r in rows) == sorted(overrides)
    for row in rows:
        path = row.get_attribute("data-path")
        assert "differs" in (row.get_attribute("class") or "")
        assert float(row.query_selector("td.a").inner_text()) == value[path]
        assert float(row.query_selector("td.b").inner_text()) == varied[path] == overrides[path]

    page.uncheck("#compare-only")  # every parameter, the differing ones marked
    page.click("#compare-run")
    page.wait_for_function(
        "() => document.querySelectorAll('#compare tbody tr').length === "
        f"{len(preset['parameters'])}"
    )
    marked = page.query_selector_all("#compare tbody tr.differs")
    assert sorted(r.get_attribute("data-path") for r in marked) == sorted(overrides)
    same = page.query_selector("#compare tbody tr[data-path='motor.peak_torque_Nm']")
    assert (
        same is not None
        and same.query_selector("td.a").inner_text() == same.query_selector("td.b").inner_text()
    )

    # the fuel cell car beside the conventional one: each one's own sections, "—" for the other's
    conventional = live.http.get("/api/vehicles/conventional_midsize", headers=ADMIN).json()
    paths = {r["path"] for r in preset["parameters"]} | {
        r["path"] for r in conventional["parameters"]
    }
    page.select_option("#compare-b", "conventional_midsize")
    page.click("#compare-run")
    page.wait_for_function(
        f"() => document.querySelectorAll('#compare tbody tr').length === {len(paths)}"
    )
    engine = page.query_selector("#compare tbody tr[data-path='engine.peak_torque_Nm']")
    stack = page.query_selector("#compare tbody tr[data-path='fuel_cell.max_power_W']")
    assert engine is not None and stack is not None
    assert engine.query_selector("td.a").inner_text() == "—"
    assert float(engine.query_selector("td.b").inner_text()) > 0
    assert stack.query_selector("td.b").inner_text() == "—"
    kinds = page.query_selector("#vehicles tr[data-vehicle='conventional_midsize'] td.powertrain")
    assert kinds is not None and kinds.inner_text() == "conventional"

    # the new-variant form shows the chosen preset's tree: the conventional car's
    page.select_option("#variant-form select[name=preset]", "conventional_midsize")
    page.wait_for_selector("#variant-form .powertrain[data-powertrain='conventional']")
    sections = {
        d.get_attribute("data-section")
        for d in page.query_selector_all("#variant-form details.param-section")
    }
    assert {"engine", "torque_converter", "transmission"} <= sections
    assert not sections & {"motor", "fuel_cell", "battery", "dcdc", "vcu", "reducer"}
    assert page.is_visible("#variant-form tr[data-path='transmission.gear_ratios'] input")

    # a run anchored to the reference: its predicted scores say so, the absolute ones beside
    history = page.wait_for_selector(f"#run-history tr[data-run='{anchored}']")
    assert history.query_selector("td.anchor").inner_text() == "anchored to conventional_midsize"
    history.query_selector("button.open-run").click()
    table = page.wait_for_selector("#run-results[data-anchored='conventional_midsize']")
    header = table.query_selector("thead").inner_text()
    assert "anchored to conventional_midsize (4 = conventional_midsize)" in header, header
    jerk = table.query_selector(
        "tr[data-condition='tip_30_at_25'] .predicted[data-indicator='jerk']"
    )
    assert jerk is not None and jerk.query_selector(".value").inner_text() == "4.3"
    assert jerk.query_selector(".absolute").inner_text() == " (absolute 3.0)"
    assert page.query_selector("#run-reference option[value='conventional_midsize']") is not None


# Each time the run status line changes: its text, the progress bar's value and visibility.
RECORD_RUN = """
window.__runStates = [];
new MutationObserver(() => {
  const status = document.getElementById("run-status");
  const bar = document.getElementById("run-progress");
  if (!status || !status.textContent) return;
  const last = window.__runStates[window.__runStates.length - 1];
  if (last && last.text === status.textContent) return;
  const box = bar.getBoundingClientRect();
  const shown = box.width > 0 && box.height > 0;
  window.__runStates.push({ text: status.textContent, value: bar.value, shown });
}).observe(document, { subtree: true, childList: true, characterData: true });
"""


def _run_to_done(page: Any, vehicle: str, category: str) -> int:
    """Start a headless run from the vehicles page and wait for its results; its id."""
    page.select_option("#run-vehicle", vehicle)
    page.select_option("#run-conditions", category)
    page.click("#run-start")
    page.wait_for_selector("#run-results tbody tr", timeout=120_000)
    status = page.inner_text("#run-status").split()
    assert status[0] == "run" and status[2:] == ["done", "100", "%"]
    return int(status[1].rstrip(":"))


def test_headless_run_from_the_vehicles_page(page, live: Live) -> None:
    page.add_init_script(RECORD_RUN)
    page.goto(f"{live.base_url}/admin#/vehicles")
    page.wait_for_selector("#run-start")
    run_id = _run_to_done(page, "fcv_midsize", "tip_in_tip_out")

    states = page.evaluate("window.__runStates")
    running = [s for s in states if "done" not in s["text"]]
    assert running, states  # the first poll comes right after the run was accepted
    assert all(s["shown"] and 0.0 <= s["value"] < 1.0 for s in running)
    assert all(s["text"].split()[2] in ("queued", "running") for s in running)
    values = [s["value"] for s in states]
    assert values == sorted(values) and states[-1]["value"] == 1.0

    run = live.http.get(f"/api/runs/{run_id}", headers=ADMIN).json()
    assert run["status"] == "done" and run["conditions"] == TIP
    rows = page.query_selector_all("#run-results tbody tr")
    assert [r.get_attribute("data-condition") for r in rows] == TIP
    for row, result in zip(rows, run["results"]["results"], strict=True):
        numbers = {k: v for k, v in result["metrics"].items() if isinstance(v, int | float)}
        shown = {
            m.get_attribute("data-metric"): m.query_selector(".value").inner_text()
            for m in row.query_selector_all(".metric")
        }
        assert set(shown) == set(numbers) and "peak_jerk_mps3" in shown
        assert all(_close(shown[k], float(v), 3) for k, v in numbers.items())
        predicted = {
            p.get_attribute("data-indicator"): p.query_selector(".value").inner_text()
            for p in row.query_selector_all(".predicted")
        }
        assert set(predicted) == set(result["predicted_scores"]) == {"speed_response", "jerk"}
        for indicator, score in result["predicted_scores"].items():
            assert predicted[indicator] == ("–" if score is None else f"{score:.1f}")
            assert score is None or 1.0 <= score <= 7.0

    # a second run over two conditions chosen one by one
    chosen = ["tip_30_at_25", "tip_80_at_45"]
    page.click("#run-picker summary")
    for box in page.query_selector_all("#run-picker input.category"):
        box.uncheck()
    for condition in chosen:
        page.check(f"#run-picker input[name=condition][value='{condition}']")
    assert page.inner_text("#run-chosen") == f"2 of {len(CONDITIONS)} conditions chosen"
    page.click("#run-start")
    page.wait_for_function(
        "() => document.querySelectorAll('#run-results tbody tr').length === 2", timeout=120_000
    )
    second = int(page.inner_text("#run-status").split()[1].rstrip(":"))
    assert live.http.get(f"/api/runs/{second}", headers=ADMIN).json()["conditions"] == chosen

    # the history lists both, newest first; a past run's results open again
    page.wait_for_selector(f"#run-history tr[data-run='{second}']")
    history = live.http.get("/api/runs", headers=ADMIN).json()
    rows = page.query_selector_all("#run-history tbody tr")
    assert [int(r.get_attribute("data-run")) for r in rows] == [r["id"] for r in history["runs"]]
    assert [int(r.get_attribute("data-run")) for r in rows] == [second, run_id]
    assert [r.query_selector("td.conditions").inner_text() for r in rows] == ["2", str(len(TIP))]
    page.click(f"#run-history tr[data-run='{run_id}'] button.open-run")
    page.wait_for_function(
        f"() => document.querySelectorAll('#run-results tbody tr').length === {len(TIP)}"
    )
    listed = [
        r.get_attribute("data-condition") for r in page.query_selector_all("#run-results tbody tr")
    ]
    assert listed == TIP and page.inner_text("#run-status").split()[1] == f"{run_id}:"

    # the two runs' predicted scores side by side, as the API compares them
    page.select_option("#compare-run-a", str(run_id))
    page.select_option("#compare-run-b", str(second))
    page.click("#compare-runs")
    page.wait_for_selector("#runs-compare tbody tr")
    api = live.http.get(f"/api/runs/compare?a={run_id}&b={second}", headers=ADMIN).json()
    table = page.query_selector_all("#runs-compare tbody tr")
    assert len(table) == len(api["rows"]) == 2 * len(TIP)

    def text(value: float | None, sign: bool = False) -> str:
        if value is None:
            return "–"
        return f"{'+' if sign and value > 0 else ''}{value:.1f}"

    for row, want in zip(table, api["rows"], strict=True):
        assert (row.get_attribute("data-condition"), row.get_attribute("data-indicator")) == (
            want["condition"],
            want["indicator"],
        )
        assert row.query_selector("td.a").inner_text() == text(want["a"])
        assert row.query_selector("td.b").inner_text() == text(want["b"])
        assert row.query_selector("td.delta").inner_text() == text(want["delta"], sign=True)
    both = [r for r in api["rows"] if r["condition"] in chosen and r["a"] is not None]
    assert both and all(r["delta"] == pytest.approx(0.0, abs=1e-9) for r in both)  # same model
    assert all(r["b"] is None for r in api["rows"] if r["condition"] not in chosen)

    # a parameter's range says which bounds the validator admits
    damping = "#variant-form tr[data-path='suspension.rear_damping_Ns_per_m'] td.range"
    assert page.text_content(damping) == "(10, 1000000]"
    assert page.get_attribute(damping, "title") == "greater than 10 and at most 1000000"


def _seed_refits(live: Live) -> tuple[seed.Seeded, list[dict[str, Any]]]:
    """A scored starting-only session with recorded-drive metrics and three stored refits:
    two of starting.response (from the drives and from a headless run) and one of jerk."""
    session = seed.create_session(live.http, ADMIN, conditions=START)
    seed.submit_scores(live.http, session)
    factory = live.app.state.session_factory
    metrics = ["peak_jerk_mps3", "response_delay_s"]
    seed.seed_drive_metrics(factory, session, metrics)
    seed.seed_headless_run(factory, "fcv_midsize", {}, 0, START, metrics)
    refits = []
    for key, source in (
        ("starting.response.response_delay_s", "drives"),
        ("starting.jerk.peak_jerk_mps3", "drives"),
        ("starting.response.response_delay_s", "headless"),
    ):
        created = live.http.post(
            f"/api/sessions/{session.session_id}/analysis/refits",
            json={"key": key, "source": source},
            headers=ADMIN,
        )
        assert created.status_code == 201, created.text
        refits.append(created.json())
    return session, refits


def test_run_predictions_with_a_stored_refit(page, live: Live) -> None:
    _, refits = _seed_refits(live)
    response, jerk, response_headless = refits
    page.goto(f"{live.base_url}/admin#/vehicles")
    page.wait_for_selector("#run-start")
    run_id = _run_to_done(page, "fcv_midsize", "starting")

    # the stored refits, newest first, with their session's name and date
    page.wait_for_selector("#refits li")
    items = page.query_selector_all("#refits li")
    assert [int(i.get_attribute("data-refit")) for i in items] == [r["id"] for r in refits[::-1]]
    for item, refit in zip(items, refits[::-1], strict=True):
        text = item.inner_text()
        assert refit["key"] in text and "Seeded panel" in text
        assert refit["created_at"][:10] in text and f"n = {refit['points']}" in text

    page.click("#refit-apply")  # nothing chosen
    assert "at least one" in page.inner_text("#refit-section .error")
    for refit in (response, response_headless):  # two refits of the same term: refused
        page.check(f"#refits li[data-refit='{refit['id']}'] input")
    page.click("#refit-apply")
    refused = page.wait_for_selector("#refit-section .field-error")
    assert refused.inner_text().startswith("refit[1]:")
    assert "same term" in page.inner_text("#refit-section .error")

    page.uncheck(f"#refits li[data-refit='{response_headless['id']}'] input")
    page.check(f"#refits li[data-refit='{jerk['id']}'] input")
    page.click("#refit-apply")
    page.wait_for_selector("#refit-predictions tbody tr")
    chosen = [jerk["id"], response["id"]]  # in the list's order, newest first
    query = "&".join(f"refit={i}" for i in chosen)
    api = live.http.get(f"/api/runs/{run_id}/predictions?{query}", headers=ADMIN).json()
    assert api["refits"] == chosen

    # which transfer functions were used: each refit, and the packaged one it replaced
    used = page.query_selector_all("#refit-transfers li[data-refit]")
    assert [int(u.get_attribute("data-refit")) for u in used] == [
        t["refit"]["id"] for t in api["transfers"]
    ]
    for item, transfer in zip(used, api["transfers"], strict=True):
        text = item.inner_text()
        assert transfer["refit"]["key"] in text and "Seeded panel" in text
        assert transfer["refitted"]["kind"].replace("_", " ") in text
        assert (
            item.query_selector(".transfer-refitted").inner_text()
            != item.query_selector(".transfer-packaged").inner_text()
        )
    assert "packaged transfer functions" in page.inner_text("#refit-transfers")
    assert "predicted" in page.inner_text("#refit-section h4").lower()

    # packaged beside refitted, for the two indicators the refits touch, as the API says
    expected = [
        (r["condition"], indicator, r["packaged"][indicator], r["refitted"][indicator])
        for r in api["results"]
        for indicator in ("response", "jerk")
    ]
    rows = page.query_selector_all("#refit-predictions tbody tr")
    shown = [
        (
            row.get_attribute("data-condition"),
            row.get_attribute("data-indicator"),
            row.query_selector("td.packaged").inner_text(),
            row.query_selector("td.refitted").inner_text(),
        )
        for row in rows
    ]
    assert [(c, i) for c, i, *_ in shown] == [(c, i) for c, i, *_ in expected]
    for (_, _, packaged, refitted), (_, _, want_packaged, want_refitted) in zip(
        shown, expected, strict=True
    ):
        assert packaged == f"{want_packaged:.1f}" and refitted == f"{want_refitted:.1f}"
    changed = [e for e in expected if e[2] != e[3]]
    assert changed  # the panel's refits do move the predictions of this run
    assert len(page.query_selector_all("#refit-predictions tr.differs")) == len(changed)
    run = live.http.get(f"/api/runs/{run_id}", headers=ADMIN).json()
    for result in run["results"]["results"]:  # "packaged" is what the run itself predicted
        api_row = next(r for r in api["results"] if r["condition"] == result["condition"])
        assert api_row["packaged"] == result["predicted_scores"]


def test_session_open_close_and_delete_with_confirmation(page, live: Live) -> None:
    created = live.http.post(
        "/api/sessions",
        json={
            "name": "Throwaway panel",
            "variants": ["fcv_midsize"],
            "evaluators": [{"name": "A"}],
        },
        headers=ADMIN,
    )
    assert created.status_code == 201, created.text
    sid = created.json()["id"]
    row = f"#sessions tr[data-session='{sid}']"

    def status() -> str:
        return live.http.get(f"/api/sessions/{sid}", headers=ADMIN).json()["status"]

    page.goto(f"{live.base_url}/admin#/sessions")
    page.wait_for_selector(f"{row} .status.draft")
    page.click(f"{row} button.open")
    page.wait_for_selector(f"{row} .status.open")
    assert status() == "open"
    page.click(f"{row} button.close")
    page.wait_for_selector(f"{row} .status.closed")
    assert status() == "closed"
    page.click(f"{row} button.open")  # re-open
    page.wait_for_selector(f"{row} .status.open")
    assert status() == "open"

    messages: list[str] = []

    def dismiss(dialog: Any) -> None:
        messages.append(dialog.message)
        dialog.dismiss()

    deletes: list[str] = []
    page.on("request", lambda r: deletes.append(r.url) if r.method == "DELETE" else None)
    page.once("dialog", dismiss)
    page.click(f"{row} button.danger")
    page.wait_for_timeout(300)  # room for a (wrong) DELETE to go out
    assert len(messages) == 1 and "Throwaway panel" in messages[0]
    assert deletes == [] and page.query_selector(row) is not None
    assert live.http.get(f"/api/sessions/{sid}", headers=ADMIN).status_code == 200

    def accept(dialog: Any) -> None:
        messages.append(dialog.message)
        dialog.accept()

    page.once("dialog", accept)
    page.click(f"{row} button.danger")
    page.wait_for_selector(row, state="detached")
    assert len(messages) == 2 and deletes == [f"{live.base_url}/api/sessions/{sid}"]
    assert live.http.get(f"/api/sessions/{sid}", headers=ADMIN).status_code == 404
    assert all(s["id"] != sid for s in live.http.get("/api/sessions", headers=ADMIN).json())

    # a failed action says why beside its button: here the session went away meanwhile
    other = live.http.post(
        "/api/sessions",
        json={"name": "Gone meanwhile", "variants": ["fcv_midsize"], "evaluators": [{"name": "B"}]},
        headers=ADMIN,
    ).json()["id"]
    other_row = f"#sessions tr[data-session='{other}']"
    page.goto(f"{live.base_url}/admin#/sessions")
    page.reload()
    page.wait_for_selector(f"{other_row} .status.draft")
    assert live.http.delete(f"/api/sessions/{other}", headers=ADMIN).status_code == 204
    page.click(f"{other_row} button.open")
    alert = page.wait_for_selector(f"{other_row} td.actions > .error[role=alert]")
    assert alert.inner_text().strip()  # the API's reason, shown
    assert page.query_selector(f"{other_row} .status.draft") is not None  # not shown as opened


# Per paper figure: whether every error bar lies inside the plotted 1-7 axis (pixels).
ERROR_BARS_INSIDE = """
() => [...document.querySelectorAll("#figures .js-plotly-plot")].map((gd) => {
  const axis = gd._fullLayout.yaxis;
  const top = gd.getBoundingClientRect().top + axis._offset;
  const bottom = top + axis._length;
  const bars = [...gd.querySelectorAll(".errorbar path")].map((p) => p.getBoundingClientRect());
  return {
    bars: bars.length,
    inside: bars.every((r) => r.top >= top - 1 && r.bottom <= bottom + 1),
    range: axis.range,
  };
})
"""


def _score_everything(live: Live, session: seed.Seeded, rater: int) -> dict:
    """Rater ``rater`` scores all their trials with :func:`seed.score_for`."""
    return seed.submit_scores(live.http, session, raters=[rater])


def test_results_interval_stays_on_the_scale_and_the_evaluators_are_chosen(
    page, live: Live
) -> None:
    """Two evaluators scored, one did not: the bootstrap interval's error bars stay inside the
    1-7 axis (the t interval's do not), the agreement leaves the one without scores out and
    says why, and the admin's choice of evaluators reaches every statistic."""
    session = seed.create_session(live.http, ADMIN, evaluators=3, conditions=START)
    sid = session.session_id
    given = _score_everything(live, session, 0) | _score_everything(live, session, 1)
    ids = session.evaluator_ids

    page.goto(f"{live.base_url}/admin#/sessions/{sid}/results")
    page.wait_for_selector("#figures .figures[data-drawn=all]")
    bars = page.evaluate(ERROR_BARS_INSIDE)
    assert bars and all(b["bars"] > 0 and b["inside"] for b in bars), bars
    assert "bootstrap percentile" in page.text_content("#fig-11 .gtitle")
    assert "95 % bootstrap percentile CI" in page.inner_text("#ci-note")
    assert "95 % bootstrap percentile CI" in page.inner_text("#indicators thead")
    api = live.http.get(f"/api/sessions/{sid}/analysis", headers=ADMIN).json()
    assert all(1 <= r["ci_low"] <= r["ci_high"] <= 7 for r in api["indicators"] if r["n"] == 2)

    # the agreement without the evaluator who scored nothing, said so, and not blank
    left = page.inner_text(f"#panel-section [data-for=agreement] li[data-evaluator='{ids[2]}']")
    assert left == "Rater 3 — no scores yet"
    assert page.query_selector("#panel-section [data-for=means] li") is None
    overall = api["agreement"]["overall"]
    assert overall["items_complete"] == overall["items_total"] and overall["icc_single"]
    shown = page.inner_text("#agreement tr[data-category='all'] td.icc-1").split()[0]
    assert _close(shown, overall["icc_single"]["value"], 3)
    assert page.inner_text("#panel-text") == "Evaluators behind the means: 3 evaluators."

    # the t interval, asked for, runs past the scale: the check above can fail
    page.goto(f"{live.base_url}/admin#/sessions/{sid}/results?ci=t")
    page.wait_for_function(
        "() => document.querySelector('#ci-note').textContent.includes(\"t CI\")"
    )
    page.wait_for_selector("#figures .figures[data-drawn=all]")
    assert not all(b["inside"] for b in page.evaluate(ERROR_BARS_INSIDE))
    assert page.input_value("#ci-method") == "t"

    # the admin leaves the second evaluator out: every statistic on the page follows
    page.click("#panel-chooser summary")
    page.uncheck(f"#panel-chooser label[data-evaluator='{ids[1]}'] input")
    page.select_option("#ci-method", "bootstrap")
    page.click("#panel-apply")
    wanted = f"#/sessions/{sid}/results?evaluators={ids[0]},{ids[2]}&ci=bootstrap"
    page.wait_for_function(f"() => location.hash === '{wanted}'")
    page.wait_for_selector(f"#panel-section [data-for=means] li[data-evaluator='{ids[1]}']")
    assert "not chosen" in page.inner_text("#panel-section [data-for=means]")
    chosen = live.http.get(
        f"/api/sessions/{sid}/analysis/indicators?evaluators={ids[0]},{ids[2]}", headers=ADMIN
    ).json()
    for row in chosen[:: max(1, len(chosen) // 6)]:
        selector = (
            f"#indicators tr[data-variant='{row['session_variant_id']}']"
            f"[data-condition='{row['condition']}'][data-indicator='{row['indicator']}']"
        )
        v = session.variant_ids.index(row["session_variant_id"])
        assert page.inner_text(f"{selector} td.n") == "1"
        assert _close(
            page.inner_text(f"{selector} td.mean"),
            given[(0, v, row["condition"], row["indicator"])],
            2,
        )
    assert page.get_attribute("#report-link", "href").endswith(
        f"evaluators={ids[0]},{ids[2]}&ci=bootstrap"
    )


PANEL = [("Anna", "4", "female"), ("Ben", "20", "male"), ("Carl", "3", "male")]


def test_session_form_panel_details_and_reissued_invite_links(browser, page, live: Live) -> None:
    """The log-in page shows no navigation; a session is created with each evaluator's driving
    experience and gender (an error shown once, beside its slot), which the session page and
    the results describe; an evaluator's link is re-issued only once confirmed, the new link
    shown with a copy button and the old one refused; the evaluator page's state badges fit."""
    fresh = browser.new_context(viewport={"width": 1200, "height": 800})
    login = fresh.new_page()
    login.goto(f"{live.base_url}/admin")
    login.wait_for_selector("#login")
    assert not login.is_visible("#nav") and not login.is_visible("#logout")
    fresh.close()

    page.context.grant_permissions(["clipboard-read", "clipboard-write"], origin=live.base_url)
    page.goto(f"{live.base_url}/admin#/sessions")
    page.wait_for_selector("#create-session")
    page.fill("#create-session input[name=name]", "Described panel")
    page.fill("#create-session input[name=evaluators]", "3")
    page.dispatch_event("#create-session input[name=evaluators]", "change")
    for box in page.query_selector_all("#create-session input.category"):
        box.uncheck()
    for condition in ("accel_sudden_30_at_40", "start_30"):
        page.check(f"#create-session input[name=condition][value='{condition}']")
    slots = page.query_selector_all("#evaluator-slots tr.slot")
    assert len(slots) == 3
    for slot, (name, years, gender) in zip(slots, PANEL, strict=True):
        slot.query_selector("input[name=evaluator-name]").fill(name)
        slot.query_selector("input[name=evaluator-experience]").fill(years)
        slot.query_selector("input[name=evaluator-gender]").fill(gender)
    slots[1].query_selector("input[name=evaluator-experience]").fill("120")  # over 80
    page.click("#create-session button[type=submit]")
    slot_error = page.wait_for_selector(
        "#evaluator-slots tr.slot[data-slot='1'] .field-error:not(:empty)"
    )
    message = slot_error.inner_text()
    assert message.startswith("experience_years:") and "80" in message
    form_text = page.inner_text("#create-session")
    assert form_text.count(message.split(": ", 1)[1]) == 1  # shown once
    assert "not created" in page.inner_text("#create-session .error")

    slots[1].query_selector("input[name=evaluator-experience]").fill("20")
    page.click("#create-session button[type=submit]")
    page.wait_for_selector("#evaluators tr[data-evaluator]")
    sid = int(page.url.rsplit("/", 1)[1])
    body = live.http.get(f"/api/sessions/{sid}", headers=ADMIN).json()
    assert [(e["name"], e["experience_years"], e["gender"]) for e in body["evaluators"]] == [
        (name, float(years), gender) for name, years, gender in PANEL
    ]
    for evaluator, (_, years, gender) in zip(body["evaluators"], PANEL, strict=True):
        row = f"#evaluators tr[data-evaluator='{evaluator['id']}']"
        assert page.inner_text(f"{row} td.experience") == years
        assert page.inner_text(f"{row} td.gender") == gender
    old = page.input_value(f"#invites tr[data-evaluator='{body['evaluators'][1]['id']}'] input")
    old_token = old.split("#token=", 1)[1]

    # re-issuing asks first: dismissed, nothing changes
    ben = body["evaluators"][1]["id"]
    row = f"#evaluators tr[data-evaluator='{ben}']"
    posts: list[str] = []
    page.on("request", lambda r: posts.append(r.url) if r.method == "POST" else None)
    messages: list[str] = []

    def dismiss(dialog: Dialog) -> None:
        messages.append(dialog.message)
        dialog.dismiss()

    def accept(dialog: Dialog) -> None:
        messages.append(dialog.message)
        dialog.accept()

    page.once("dialog", dismiss)
    page.click(f"{row} button.reissue")
    page.wait_for_timeout(300)
    assert posts == [] and "stops working" in messages[0] and "Ben" in messages[0]
    assert live.http.get("/api/me", headers=bearer(old_token)).status_code == 200

    page.once("dialog", accept)
    page.click(f"{row} button.reissue")
    link = page.wait_for_selector(f"{row} .new-invite input.invite")
    new = link.input_value()
    assert new != old and new.startswith(f"{live.base_url}/evaluate#token=")
    assert posts == [f"{live.base_url}/api/sessions/{sid}/evaluators/{ben}/invite"]
    assert live.http.get("/api/me", headers=bearer(old_token)).status_code == 403
    new_token = new.split("#token=", 1)[1]
    assert live.http.get("/api/me", headers=bearer(new_token)).json()["evaluator"]["id"] == ben
    page.click(f"{row} .new-invite button.copy")
    page.wait_for_selector(f"{row} .copy-status:text-is(' copied')")
    assert page.evaluate("navigator.clipboard.readText()") == new

    # the results describe the panel as the paper does
    page.goto(f"{live.base_url}/admin#/sessions/{sid}/results")
    page.wait_for_selector("#main[data-ready=results]")
    text = "3 evaluators, 2 male 1 female, driving experience 3–20 years"
    assert page.inner_text("#panel-text") == f"Evaluators behind the means: {text}."
    assert (
        live.http.get(f"/api/sessions/{sid}/analysis", headers=ADMIN).json()["panel"]["text"]
        == text
    )

    # the evaluator's trial list: each state badge inside its button, beside long names
    evaluator = page.context.new_page()
    evaluator.goto(f"{live.base_url}/evaluate#token={new_token}")
    evaluator.wait_for_selector(".trials .state")
    fits = evaluator.evaluate(
        "[...document.querySelectorAll('.trials li button')].map((b) => {"
        " const s = b.querySelector('.state').getBoundingClientRect();"
        " const r = b.getBoundingClientRect(); return s.right <= r.right && s.left >= r.left; })"
    )
    assert len(fits) == 2 and all(fits)
    evaluator.close()


def test_trials_show_protocol_violations_and_score_history_and_results_count_them_on_request(
    page, live: Live
) -> None:
    """A trial whose stored drive did not follow its condition and that was driven before: the
    session page's badge says so with the ways on hover and expanded, its earlier drive's
    scores expand; the results leave its scores out until the toggle counts them."""
    session = seed.create_session(live.http, ADMIN, evaluators=2, conditions=START[:2])
    sid = session.session_id
    seed.submit_scores(live.http, session)
    auth = bearer(session.tokens[0])
    off, fine = live.http.get(f"/api/sessions/{sid}/trials", headers=auth).json()[:2]
    why = "The drive ended before the speed of the condition was reached."
    with live.app.state.session_factory() as db:
        trial = db.get(Trial, off["id"])
        trial.finished_at, trial.drive_number, trial.protocol_ok = utcnow(), 2, False
        trial.protocol_violations = [{"code": "ended_early", "message": why}]
        now = utcnow()
        for indicator in off["condition"]["indicators"]:
            db.add(
                ScoreHistory(
                    trial_id=off["id"], indicator=indicator, value=2, comment="first go",
                    drive_number=1, created_at=now, updated_at=now, superseded_at=now,
                )
            )  # fmt: skip
        other = db.get(Trial, fine["id"])
        other.finished_at, other.drive_number, other.protocol_ok = utcnow(), 1, True
        db.commit()

    page.goto(f"{live.base_url}/admin#/sessions/{sid}")
    row = f"#trials tr[data-trial='{off['id']}']"
    page.wait_for_selector(row)
    badge = f"{row} .violations summary"
    assert page.inner_text(badge) == "not followed (1)"
    assert page.get_attribute(badge, "title") == why  # on hover
    assert not page.is_visible(f"{row} .violations li")
    page.click(badge)
    assert page.inner_text(f"{row} .violations li") == why
    assert page.inner_text(f"#trials tr[data-trial='{fine['id']}'] .protocol") == "followed"
    page.click(f"{row} .history summary")
    earlier = page.inner_text(f"{row} .history li[data-drive='1']")
    history = live.http.get(
        f"/api/sessions/{sid}/scores", params={"history": "true"}, headers=ADMIN
    ).json()
    for score in (s for s in history if s["superseded_at"]):
        assert f"{score['indicator']} {score['score']}" in earlier
    assert "first go" in earlier
    assert page.inner_text(f"#trials tr[data-trial='{fine['id']}'] .history-cell") == "–"
    page.check("#trials-notable")
    shown = [r.get_attribute("data-trial") for r in page.query_selector_all("#trials tbody tr")]
    visible = [t for t in shown if page.is_visible(f"#trials tr[data-trial='{t}']")]
    assert visible == [str(off["id"])]

    indicator = off["condition"]["indicators"][0]
    cell = (
        f"#indicators tr[data-variant='{off['session_variant_id']}']"
        f"[data-condition='{off['condition']['id']}'][data-indicator='{indicator}'] td.n"
    )

    def api_n(**params: str) -> int:
        rows = live.http.get(
            f"/api/sessions/{sid}/analysis/indicators", params=params, headers=ADMIN
        ).json()
        return next(
            r["n"]
            for r in rows
            if r["session_variant_id"] == off["session_variant_id"]
            and r["condition"] == off["condition"]["id"]
            and r["indicator"] == indicator
        )

    page.goto(f"{live.base_url}/admin#/sessions/{sid}/results")
    page.wait_for_selector(cell)
    assert not page.is_checked("#include-nonconforming")
    assert "(1 stored)" in page.inner_text("#nonconforming-note")
    assert page.inner_text(cell) == str(api_n()) == "1"  # the drive off its condition: left out
    page.check("#include-nonconforming")
    page.wait_for_function(
        f"() => location.hash === '#/sessions/{sid}/results?include_nonconforming=true'"
    )
    page.wait_for_function(
        "() => document.getElementById('nonconforming-note').textContent.includes('counted')"
    )
    page.wait_for_selector(cell)
    assert page.is_checked("#include-nonconforming")
    assert page.inner_text(cell) == str(api_n(include_nonconforming="true")) == "2"
    assert "include_nonconforming=true" in (page.get_attribute("#report-link", "href") or "")
