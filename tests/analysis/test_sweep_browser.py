"""Browser end to end of the dashboard's sweep page: a small sweep defined in the form (a range
outside the parameter's allowed range refused before sending, the server's refusal shown beside
the field it names), watched until it is done, its figures checked point by point against the
API's table and summary, two rows picked (a check box and a click in the Pareto scatter) and
saved as vehicle variants that then exist and are preselected in the session form, and the
sweep deleted after its confirmation. All under the page's Content-Security-Policy."""

from __future__ import annotations

import io
from collections.abc import Iterator
from typing import Any

import pandas as pd
import pytest
from pydantic import SecretStr

from backend.domain import RunStatus
from backend.models import Sweep, utcnow
from backend.settings import REPO_ROOT, Settings
from tests.analysis.conftest import ADMIN, ADMIN_TOKEN, admin_tab
from tests.live import Live, live_studio

pytestmark = [pytest.mark.integration, pytest.mark.browser, pytest.mark.slow]

TIMEOUT_MS = 30_000
POLL_MS = 1000  # the page's polling interval (frontend/admin/sweeps.js)
SWEEP_TIMEOUT_MS = 300_000  # a loaded machine, and numba's kernel loaded by a new process
ANTIJERK = "vcu.antijerk_time_constant_s"
RATE = "vcu.torque_rate_limit_Nm_per_s"
CELLS = "fuel_cell.cell_count"
CONDITION = "start_30"
CSP_WATCH = """
window.__csp = [];
document.addEventListener('securitypolicyviolation', (e) => {
  window.__csp.push(`${e.violatedDirective} ${e.blockedURI}`);
});
"""
TRACES = """(id) => document.getElementById(id).data.map((t) => ({
  name: t.name, x: t.x, y: t.y, customdata: t.customdata }))"""


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Live]:
    """The studio with its real frontend, shared by the module's tests (the first creates
    nothing); sweeps run in the sweep worker process itself."""
    tmp_path = tmp_path_factory.mktemp("sweep-page")
    settings = Settings(
        database_url=f"sqlite:///{tmp_path / 'evaluations.db'}",
        admin_token=SecretStr(ADMIN_TOKEN),
        traces_dir=tmp_path / "traces",
        frontend_dir=REPO_ROOT / "frontend",
        sweep_workers=1,
    )
    with live_studio(settings) as running:
        yield running


@pytest.fixture
def page(browser, live: Live) -> Iterator[Any]:
    """A dashboard tab logged in with the admin token; fails the test on any page error."""
    with admin_tab(browser, TIMEOUT_MS, [CSP_WATCH]) as tab:
        yield tab


def _front(points: list[tuple[int, float, float]]) -> list[int]:
    """The variants no other one matches or beats on both scores while beating it on one."""
    return [
        i
        for i, x, y in points
        if not any(a >= x and b >= y and (a > x or b > y) for _, a, b in points)
    ]


def _wait_picked(page: Any, variants: list[int]) -> None:
    """Until both figures highlight exactly ``variants`` as picked (they redraw on a pick)."""
    page.wait_for_function(
        """(want) => {
          const ids = (trace) => trace ? [...new Set(trace.customdata.filter((c) => c !== null)
            .map((c) => Array.isArray(c) ? c[0] : c))].sort((a, b) => a - b) : [];
          const scatter = document.getElementById('sweep-pareto-plot').data;
          const lines = document.getElementById('sweep-parallel-plot').data;
          const same = (got) => JSON.stringify(got) === JSON.stringify(want);
          return same(ids(scatter[3])) && same(ids(lines.find((t) => t.name === 'picked')));
        }""",
        arg=sorted(variants),
    )


def _click_point(page: Any, plot: str, variant: int) -> None:
    """A real mouse click on ``variant``'s marker in the first trace of ``plot``."""
    page.eval_on_selector(f"#{plot}", "el => el.scrollIntoView({block: 'center'})")
    where = page.evaluate(
        """([plot, variant]) => {
          const gd = document.getElementById(plot);
          const t = gd.data[0];
          const i = t.customdata.indexOf(variant);
          const xa = gd._fullLayout.xaxis, ya = gd._fullLayout.yaxis;
          const box = gd.getBoundingClientRect();
          return { x: box.left + xa._offset + xa.d2p(t.x[i]),
                   y: box.top + ya._offset + ya.d2p(t.y[i]) };
        }""",
        [plot, variant],
    )
    page.mouse.move(where["x"], where["y"])
    page.wait_for_function(  # plotly.js found the point under the pointer before the click
        """([plot, variant]) => {
          const hover = document.getElementById(plot)._hoverdata;
          return Boolean(hover && hover.length && hover[0].customdata === variant);
        }""",
        arg=[plot, variant],
    )
    page.mouse.down()
    page.mouse.up()


def test_pure_logic_of_the_sweep_page(page, live: Live) -> None:
    page.goto(f"{live.base_url}/admin#/sweeps")
    page.wait_for_selector("#sweep-parameter option", state="attached")
    got = page.evaluate(
        """async (csv) => {
          const m = await import('/static/admin/sweepdata.js');
          const mass = { path: 'vehicle.mass_kg', value: 2000, minimum: 500, maximum: 40000,
                         minimum_exclusive: true, maximum_exclusive: false };
          return {
            front: m.paretoFront([
              { id: 0, x: 1, y: 5 }, { id: 1, x: 2, y: 4 }, { id: 2, x: 2, y: 4 },
              { id: 3, x: 1.5, y: 3 }, { id: 4, x: 0, y: 6 }, { id: 5, x: null, y: 9 }]),
            atBound: m.varyProblems(mass, { start: '500', stop: '40000', count: '2' }, 'grid'),
            inside: m.varyProblems(mass, { start: '500.5', stop: '40000', count: '2' }, 'grid'),
            count: m.varyProblems(mass, { start: '600', stop: '700', count: '1' }, 'grid'),
            random: m.varyProblems(mass, { start: '600', stop: '700', count: '' }, 'lhs'),
            sobol: m.nProblem('sobol', '6'),
            variants: [m.variantCount('grid', [3, 2], 0), m.variantCount('sobol', [3, 2], 8)],
            csv: csv.map((text) => m.parseCsv(text)),
            left: m.secondsLeft({ t: 0, p: 0.1 }, { t: 10000, p: 0.6 }),
          };
        }""",
        ['a,b\n1,"x, ""y"""\r\n2,\n', '"q\nr",1\nx,'],
    )
    assert got["front"] == [0, 1, 2, 4]  # equal points both stay; a missing value never
    assert got["atBound"] == [
        "START 500 is outside the allowed range (500, 40000] of vehicle.mass_kg"
    ]
    assert got["inside"] == []
    assert got["count"] == ["COUNT 1 gives one level; give at least 2 levels"]
    assert got["random"] == []
    assert "power of two" in got["sobol"] and "4 or 8" in got["sobol"]
    assert got["variants"] == [6, 32]
    assert got["csv"] == [
        [["a", "b"], ["1", 'x, "y"'], ["2", ""]],
        [["q\nr", "1"], ["x", ""]],
    ]
    assert got["left"] == pytest.approx(8.0)


def test_define_watch_explore_save_and_delete_a_sweep(page, live: Live) -> None:
    preset = live.http.get("/api/vehicles/fcv_midsize", headers=ADMIN).json()
    rows = {r["path"]: r for r in preset["parameters"]}
    page.clock.install()  # time flows as usual; at the end pending timers are run at once
    page.goto(f"{live.base_url}/admin#/sweeps")
    page.wait_for_selector(f"#sweep-parameter option[value='{ANTIJERK}']", state="attached")
    assert page.input_value("#sweep-vehicle") == "fcv_midsize"
    for path in (ANTIJERK, RATE, CELLS):
        page.select_option("#sweep-parameter", path)
        page.click("#sweep-add")
    for path in (ANTIJERK, RATE):  # unit, current value and allowed range as the API has them
        row = page.locator(f"#sweep-vary tr[data-path='{path}']")
        assert row.locator("td.unit").inner_text() == rows[path]["unit"]
        assert float(row.locator("td.current").inner_text()) == rows[path]["value"]
    ranges = {ANTIJERK: "[0, 1]", RATE: "(10, 1000000]"}  # round: the bound excluded
    for path, allowed in ranges.items():
        row = page.locator(f"#sweep-vary tr[data-path='{path}']")
        assert row.locator("td.range").inner_text() == allowed
        assert rows[path]["minimum_exclusive"] == allowed.startswith("(")
    assert page.locator(f"#sweep-parameter option[value='{ANTIJERK}']").is_disabled()

    def fill(path: str, start: str, stop: str, count: str) -> None:
        row = f"#sweep-vary tr[data-path='{path}']"
        page.fill(f"{row} input[name=start]", start)
        page.fill(f"{row} input[name=stop]", stop)
        page.fill(f"{row} input[name=count]", count)

    fill(ANTIJERK, "-0.05", "0.12", "3")  # below the allowed range [0, 1]
    fill(RATE, "600", "3000", "2")
    fill(CELLS, "20", "330", "2")  # allowed, but too few cells for the stack's rated power
    page.click("#sweep-conditions-none")
    page.click("#sweep-conditions summary")
    page.check(f"#sweep-conditions input[name=condition][value={CONDITION}]")
    before = live.http.get("/api/sweeps", headers=ADMIN).json()["total"]
    posts: list[str] = []
    page.on("request", lambda r: posts.append(r.url) if r.method == "POST" else None)

    # refused here, naming the field, with nothing sent
    page.click("#sweep-start")
    error = page.locator("[data-field='vary[0]']")
    error.wait_for()
    assert error.inner_text().startswith("vary[0]: vcu.antijerk_time_constant_s:")
    assert "START -0.05 is outside the allowed range [0, 1]" in error.inner_text()
    assert "nothing was sent" in page.inner_text("#sweep-errors")
    assert posts == []

    # refused by the server, shown beside the field the 422 names
    fill(ANTIJERK, "0", "0.12", "3")
    page.click("#sweep-start")
    page.wait_for_function(
        "() => document.querySelector(\"[data-field='vary[2]']\").textContent !== ''"
    )
    refused = page.inner_text("[data-field='vary[2]']")
    assert refused.startswith("vary[2]: the vehicle refuses fuel_cell.cell_count = 20")
    assert page.inner_text("[data-field='vary[0]']") == ""
    assert "refused by the server" in page.inner_text("#sweep-errors")
    assert live.http.get("/api/sweeps", headers=ADMIN).json()["total"] == before
    page.click(f"#sweep-vary tr[data-path='{CELLS}'] button.remove")
    assert page.inner_text("#sweep-size").startswith("6 variants × 1 conditions")

    page.click("#sweep-start")
    page.wait_for_url("**/admin#/sweeps/*")
    sweep_id = int(page.url.rsplit("/", 1)[1])
    polls: list[str] = []
    path = f"/api/sweeps/{sweep_id}"
    page.on("request", lambda r: polls.append(r.url) if r.url.endswith(path) else None)
    page.wait_for_function(  # the three figures drawn (each on its own once plotly.js is in)
        """() => ['sweep-pareto-plot', 'sweep-parallel-plot', 'sweep-sensitivity-plot']
          .every((id) => (document.getElementById(id) || {}).data !== undefined)""",
        timeout=SWEEP_TIMEOUT_MS,
    )
    polls.clear()  # from here on the page asks for the sweep no more
    sweep = live.http.get(path, headers=ADMIN).json()
    assert sweep["status"] == "done", sweep["error"]
    assert sweep["definition"]["conditions"] == [CONDITION]
    assert [v["path"] for v in sweep["definition"]["vary"]] == [ANTIJERK, RATE]
    csv = live.http.get(f"{path}/table?format=csv", headers=ADMIN)
    table = pd.read_csv(io.StringIO(csv.text)).set_index("variant")
    assert list(table.index) == [0, 1, 2, 3, 4, 5]
    progress = page.inner_text("#sweep-progress-text")
    assert progress.startswith("done: 6 of 6 variants done (100 %)")
    rate = sweep["execution"]["sim_s_per_wall_s"]
    assert page.inner_text("#sweep-rate") == f"{float(f'{rate:.3g}'):g} simulated s per wall s"
    assert page.eval_on_selector("#sweep-progress", "el => el.value") == 1

    # the Pareto scatter: every variant, the front of the two indicators, the sweep's set
    x_name, y_name = page.input_value("#sweep-pareto-x"), page.input_value("#sweep-pareto-y")
    conflict = sweep["pareto"]["conflicts"][0]
    assert (x_name, y_name) == (conflict["a"], conflict["b"])
    scatter = page.evaluate(TRACES, "sweep-pareto-plot")
    assert [t["name"] for t in scatter] == [
        "variants",
        f"Pareto front of {x_name} and {y_name}",
        f"the sweep's Pareto set ({', '.join(sweep['pareto']['indicators'])})",
        "picked",
    ]
    assert scatter[0]["customdata"] == [0, 1, 2, 3, 4, 5]
    assert scatter[0]["x"] == pytest.approx(list(table[f"score.{x_name}"]))
    assert scatter[0]["y"] == pytest.approx(list(table[f"score.{y_name}"]))
    points = [
        (i, r[f"score.{x_name}"], r[f"score.{y_name}"])
        for i, r in zip(table.index.tolist(), table.to_dict("records"), strict=True)
    ]
    assert sorted(scatter[1]["customdata"]) == _front(points)
    assert sorted(scatter[2]["customdata"]) == sweep["pareto"]["variants"]
    assert scatter[3]["customdata"] == []

    # parallel coordinates: one line per variant over the varied parameters and the outputs
    outputs = page.eval_on_selector(
        "#sweep-parallel-outputs", "el => [...el.selectedOptions].map((o) => o.value)"
    )
    assert outputs == [*(f"score.{k}" for k in sweep["pareto"]["indicators"]), "score.overall"]
    axes = [ANTIJERK, RATE, *outputs]
    lines = page.evaluate(TRACES, "sweep-parallel-plot")
    seen: dict[int, list[tuple[int, float | None]]] = {}
    for trace in lines:
        for x, y, custom in zip(trace["x"], trace["y"], trace["customdata"], strict=True):
            if custom is not None:
                seen.setdefault(custom[0], []).append((x, y))
    assert sorted(seen) == [0, 1, 2, 3, 4, 5]
    for variant, line in seen.items():
        assert [x for x, _ in line] == list(range(len(axes)))
        for (_, y), column in zip(line, axes, strict=True):
            values = table[column]
            lo, hi = values.min(), values.max()
            expected = 0.5 if hi == lo else (table.loc[variant, column] - lo) / (hi - lo)
            assert y == pytest.approx(expected), (variant, column)

    # sensitivity bars: per indicator score, one bar per varied parameter (PAWN from SALib)
    assert page.input_value("#sweep-sensitivity-index") == "pawn"
    bars = page.evaluate(TRACES, "sweep-sensitivity-plot")
    scores = [r for r in sweep["sensitivity"]["rows"] if r["output"].startswith("score.")]
    assert [t["name"] for t in bars] == [ANTIJERK, RATE]
    for trace in bars:
        mine = [r for r in scores if r["parameter"] == trace["name"]]
        assert trace["y"] == [r["output"] for r in mine]
        assert trace["x"] == pytest.approx([r["pawn"] for r in mine])
    assert "score.pitch" in page.inner_text("#sweep-constant")  # 7 for every variant
    assert page.locator("#sweep-best tbody tr").count() == len(sweep["best"])

    # pick two rows: a check box in the table and a click in the Pareto scatter
    counts = table.groupby([f"score.{x_name}", f"score.{y_name}"]).size()
    alone = [
        i
        for i, r in zip(table.index.tolist(), table.to_dict("records"), strict=True)
        if counts[(r[f"score.{x_name}"], r[f"score.{y_name}"])] == 1
    ]
    clicked = alone[-1]
    ticked = next(i for i in range(6) if i != clicked)
    page.check(f"#sweep-variants input.pick[data-variant='{ticked}']")
    _wait_picked(page, [ticked])  # redrawn before the click is aimed at it
    _click_point(page, "sweep-pareto-plot", clicked)
    chosen = sorted([ticked, clicked])
    _wait_picked(page, chosen)
    assert page.inner_text("#sweep-picked") == f"2 picked: variants {chosen[0]}, {chosen[1]}"
    assert page.is_checked(f"#sweep-variants input.pick[data-variant='{clicked}']")
    picked = page.evaluate(TRACES, "sweep-pareto-plot")[3]
    assert sorted(picked["customdata"]) == chosen
    picked_lines = [
        t for t in page.evaluate(TRACES, "sweep-parallel-plot") if t["name"] == "picked"
    ]
    assert sorted({c[0] for c in picked_lines[0]["customdata"] if c is not None}) == chosen

    page.fill("#sweep-save-prefix", "calib")
    page.click("#sweep-save")
    page.wait_for_selector("#sweep-saved li")
    names = [f"calib-v{i}" for i in chosen]
    assert [
        li.inner_text().split(" (")[0] for li in page.query_selector_all("#sweep-saved li")
    ] == names
    vehicles = {v["name"]: v for v in live.http.get("/api/vehicles", headers=ADMIN).json()}
    for row, name in zip(chosen, names, strict=True):
        assert vehicles[name]["kind"] == "variant" and vehicles[name]["preset"] == "fcv_midsize"
        assert vehicles[name]["overrides"] == {
            ANTIJERK: pytest.approx(table.loc[row, ANTIJERK]),
            RATE: pytest.approx(table.loc[row, RATE]),
        }
    page.clock.run_for(10 * POLL_MS)  # a poll still scheduled would be sent now
    page.evaluate("() => fetch('/api/health')")  # and seen by the time this is answered
    assert polls == [], "the page went on polling a done sweep"

    # on to the session form with the saved variants preselected
    page.click("#sweep-to-session")
    page.wait_for_selector("#create-session")
    checked = page.eval_on_selector_all(
        "#create-session input[name=variant]:checked", "els => els.map((e) => e.value)"
    )
    assert sorted(checked) == sorted(str(vehicles[n]["id"]) for n in names)

    # delete: nothing on a dismissed confirmation, then gone (the saved variants stay)
    page.goto(f"{live.base_url}/admin#/sweeps/{sweep_id}")
    page.wait_for_selector("#sweep-delete:not([disabled])")
    page.once("dialog", lambda d: d.dismiss())
    page.click("#sweep-delete")
    assert live.http.get(path, headers=ADMIN).status_code == 200
    page.once("dialog", lambda d: d.accept())
    page.click("#sweep-delete")
    page.wait_for_url("**/admin#/sweeps")
    page.wait_for_selector("#sweep-history :is(#sweeps, #sweeps-empty)")
    assert page.locator(f"#sweeps tr[data-sweep='{sweep_id}']").count() == 0
    assert live.http.get(path, headers=ADMIN).status_code == 404
    left = {v["name"] for v in live.http.get("/api/vehicles", headers=ADMIN).json()}
    assert set(names) <= left
    assert page.evaluate("window.__csp") == []


def test_a_failed_sweep_shows_its_error(page, live: Live) -> None:
    reason = "scheduler tcp://127.0.0.1:1 cannot be reached: nothing was run"
    definition = {
        "vary": [{"path": ANTIJERK, "start": 0.0, "stop": 0.1, "count": 2}],
        "sample": "grid",
        "n": None,
        "seed": 1,
        "conditions": [CONDITION],
        "reference": None,
    }
    with live.app.state.session_factory() as db:
        sweep = Sweep(status=RunStatus.FAILED, progress=0.0, vehicle="fcv_midsize",
                      preset="fcv_midsize", overrides={}, variants=2, definition=definition,
                      error=reason, started_at=utcnow(), finished_at=utcnow())  # fmt: skip
        db.add(sweep)
        db.commit()
        sweep_id = sweep.id
    page.goto(f"{live.base_url}/admin#/sweeps/{sweep_id}")
    page.wait_for_selector("#sweep-error")
    assert page.inner_text("#sweep-error") == f"The sweep failed: {reason}"
    assert page.inner_text("#sweep-head .status") == "failed"
    assert page.inner_text("#sweep-results") == ""  # no results to explore
    assert not page.is_disabled("#sweep-delete")
    page.goto(f"{live.base_url}/admin#/sweeps")
    row = page.locator(f"#sweeps tr[data-sweep='{sweep_id}']")
    row.wait_for()
    assert reason in row.inner_text()
