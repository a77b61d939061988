"""Benchmark of the results page of a complete session (2 variants × 37 conditions × 8
evaluators, with recorded-drive metrics and headless runs) on a live loopback server: the
studio runs as ``python -m backend`` in its own process, as in production, so the measuring
client never shares its interpreter.

Measures, over ``--repeat`` runs (median and max reported):

- ``statistics_ms``: ``GET /api/sessions/{id}/analysis`` (everything the page shows) and each
  separate statistics endpoint; target < 200 ms.
- ``page_load_ms``: the results page in Chromium (through Playwright) from the navigation
  (``page.goto``) to the page shown with its on-screen charts drawn and painted (the page's
  performance mark ``results-ready``, set with ``#main[data-ready=results]``): cold (fresh
  browser context, empty caches), warm (second visit: plotly.js from the HTTP cache) and hot
  (third visit: Chromium also has plotly.js's compiled code cached); and to every chart drawn
  (mark ``results-drawn``: the eleven figures and the objective scatter; the off-screen ones
  are drawn after the page is shown). Target < 1 s.

  The times are read from the page's own clock (``performance.timeOrigin`` + the mark) against
  the wall clock at ``page.goto``. ``*_detected_ms`` is the older reading: when Playwright's
  ``wait_for_selector`` returns, which polls at 0, 20, 50, 100, 100, 500, 500… ms intervals
  after the load event and can only look between the page's tasks, so it lags the page by up
  to half a second.
- ``panel``: the panel-performance analysis of a large session with replicates (2 variants ×
  37 conditions × 8 evaluators × 3 replicates, 6048 scores): ``GET /api/sessions/{id}/panel``
  cold (the first request for the session in the studio process: nothing of it computed or
  cached before) and warm (median and max of ``--repeat`` requests after it), and its page
  in Chromium from the navigation to ``#main[data-ready=panel]`` (painted; performance mark
  ``panel-ready``), cold (fresh browser context) and warm.
  Target < 200 ms warm, < 1 s cold, the page < 1 s. The page's first view (header, flags,
  the mixed-model table: mark ``panel-ready``) does not wait for plotly.js; its charts on
  screen follow (mark ``panel-charts``). Then a second such session with one score missing
  per indicator (every panel ANOVA a REML fit): cold, warm, with other flag rules and after
  one more score went missing.
- ``--mbps``/``--rtt-ms``: the same page loads with Chromium's network emulation (throughput,
  round-trip latency) instead of bare loopback, where transfer size costs next to nothing.

Run: ``.venv/bin/python -m benchmarks.results_bench [--repeat 10] [--json] [--mbps 50
--rtt-ms 10]``. The script
runs itself as one pytest item so the browser is the suite's own ``browser`` fixture (Debian's
Chromium through Playwright, ``tests/conftest.py``); it asserts no times, it reports them.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
from sqlalchemy import delete, select
from sqlalchemy.orm import Session, sessionmaker

from backend.db import Database
from backend.models import Evaluator, Score, Trial
from backend.settings import REPO_ROOT
from tests.analysis import seed

TOKEN = "results-bench-admin-token-0123456789"
ADMIN = {"Authorization": f"Bearer {TOKEN}"}
METRICS = ["peak_jerk_mps3", "response_delay_s", "accel_fluct_rms_mps2", "peak_pitch_deg"]
ENDPOINTS = ["analysis", "analysis/agreement", "analysis/figures", "analysis/indicators"]
REPEAT_ENV = "RESULTS_BENCH_REPEAT"
JSON_ENV = "RESULTS_BENCH_JSON"
NETWORK_ENV = "RESULTS_BENCH_NETWORK"
PANEL_ONLY_ENV = "RESULTS_BENCH_PANEL_ONLY"
MARK = "performance.timeOrigin + performance.getEntriesByName('{}')[0].startTime"


@dataclass
class Served:
    """The studio process: its base URL, an HTTP client and the database's session factory."""

    base_url: str
    http: httpx.Client
    factory: sessionmaker[Session]


@contextmanager
def studio_process(tmp: Path) -> Iterator[Served]:
    """``python -m backend`` on a free loopback port with its own database and traces."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    url = f"sqlite:///{tmp / 'bench.db'}"
    env = {
        **os.environ,
        "STUDIO_DATABASE_URL": url,
        "STUDIO_ADMIN_TOKEN": TOKEN,
        "STUDIO_HOST": "127.0.0.1",
        "STUDIO_PORT": str(port),
        "STUDIO_TRACES_DIR": str(tmp / "traces"),
        "STUDIO_FRONTEND_DIR": str(REPO_ROOT / "frontend"),
    }
    process = subprocess.Popen(
        [sys.executable, "-m", "backend"], cwd=REPO_ROOT, env=env, stdout=subprocess.DEVNULL
    )
    base = f"http://127.0.0.1:{port}"
    database = Database(url)
    try:
        with httpx.Client(base_url=base, timeout=30.0) as http:
            deadline = time.monotonic() + 60.0
            while True:
                try:
                    if http.get("/api/health").status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                if time.monotonic() > deadline or process.poll() is not None:
                    raise RuntimeError("the studio did not start")
                time.sleep(0.1)
            yield Served(base, http, database.session_factory)
    finally:
        database.dispose()
        process.terminate()
        process.wait(30)


def _summary(samples: list[float]) -> dict[str, float]:
    return {
        "median": round(statistics.median(samples), 1),
        "max": round(max(samples), 1),
        "min": round(min(samples), 1),
    }


def seed_complete_session(live: Served) -> int:
    """The complete session of the benchmark; returns its id."""
    session = seed.create_session(live.http, ADMIN)
    seed.submit_scores(live.http, session)
    factory = live.factory
    seed.seed_drive_metrics(factory, session, METRICS)
    seed.seed_headless_run(factory, "fcv_midsize", {}, 0, list(seed.CONDITIONS), METRICS)
    variant = seed.VARIANT_OVERRIDES
    seed.seed_headless_run(factory, "fcv_midsize", variant, 1, list(seed.CONDITIONS), METRICS)
    return session.session_id


def seed_replicated_session(live: Served) -> int:
    """The large session with 3 replicates of the panel benchmark; returns its id."""
    session = seed.create_session(live.http, ADMIN, variant_name="slow anti-jerk", replicates=3)
    seed.submit_replicated_scores(live.http, session, ADMIN)
    return session.session_id


def time_panel(live: Served, session_id: int, repeat: int) -> dict[str, Any]:
    """``GET /api/sessions/{id}/panel``: the first request (cold) and ``repeat`` more (warm)."""
    path = f"/api/sessions/{session_id}/panel"
    start = time.perf_counter()
    response = live.http.get(path, headers=ADMIN)
    cold = (time.perf_counter() - start) * 1e3
    assert response.status_code == 200, response.text
    samples = []
    for _ in range(repeat):
        start = time.perf_counter()
        response = live.http.get(path, headers=ADMIN)
        samples.append((time.perf_counter() - start) * 1e3)
        assert response.status_code == 200
    scores = response.json()["n_scores"]
    return {"cold_ms": round(cold, 1), "warm_ms": _summary(samples), "scores": scores}


def unbalance(live: Served, session_id: int, limit: int | None = None) -> int:
    """Delete one score of every indicator (the first stored; of ``limit`` indicators only if
    given): those indicators are then unbalanced and their panel ANOVA a REML fit
    (statsmodels ``MixedLM``). Returns the scores deleted."""
    with live.factory() as db:
        rows = db.execute(
            select(Score.id, Score.indicator)
            .join(Trial, Score.trial_id == Trial.id)
            .join(Evaluator, Trial.evaluator_id == Evaluator.id)
            .where(Evaluator.session_id == session_id)
            .order_by(Score.id)
        ).all()
        first: dict[str, int] = {}
        for score_id, indicator in rows:
            first.setdefault(indicator, score_id)
        gone = list(first.values())[:limit]
        db.execute(delete(Score).where(Score.id.in_(gone)))
        db.commit()
    return len(gone)


def time_unbalanced_panel(live: Served, session_id: int, repeat: int) -> dict[str, Any]:
    """The panel analysis of a session whose every indicator misses a score (REML fits):
    cold, warm, with other flag rules (the fits kept, the rest recomputed) and after one more
    score is deleted (one indicator refitted)."""
    deleted = unbalance(live, session_id)
    path = f"/api/sessions/{session_id}/panel"

    def once(params: dict[str, str] | None = None) -> float:
        start = time.perf_counter()
        response = live.http.get(path, params=params, headers=ADMIN, timeout=300.0)
        assert response.status_code == 200, response.text
        return (time.perf_counter() - start) * 1e3

    cold = once()
    warm = [once() for _ in range(repeat)]
    other_rules = once({"alpha": "0.1"})
    unbalance(live, session_id, limit=1)
    changed = once()
    return {
        "deleted_scores": deleted + 1,
        "cold_ms": round(cold, 1),
        "warm_ms": _summary(warm),
        "other_rules_ms": round(other_rules, 1),
        "one_more_score_missing_ms": round(changed, 1),
    }


def time_panel_page(browser: Any, live: Served, session_id: int, repeat: int) -> dict[str, Any]:
    """The panel-performance page in Chromium (ms), cold (fresh context) and warm: its first
    view (mark ``panel-ready``), the charts on screen (mark ``panel-charts``), and the page's
    own phases (``#main[data-timings]``, medians)."""
    url = f"{live.base_url}/admin#/sessions/{session_id}/panel"
    kinds = ("cold", "warm")
    ready: dict[str, list[float]] = {k: [] for k in kinds}
    charts: dict[str, list[float]] = {k: [] for k in kinds}
    phases: dict[str, list[dict[str, float]]] = {k: [] for k in kinds}
    for _ in range(repeat):
        context = browser.new_context(viewport={"width": 1400, "height": 1000})
        context.add_init_script(f"sessionStorage.setItem('studio.adminToken', '{TOKEN}')")
        page = context.new_page()
        for kind in kinds:
            start_epoch_ms = time.time() * 1e3
            page.goto(url)
            page.wait_for_selector("#main[data-ready=panel]", timeout=30_000)
            ready[kind].append(page.evaluate(MARK.format("panel-ready")) - start_epoch_ms)
            page.wait_for_selector("#panel-charts[data-shown]", state="attached", timeout=30_000)
            charts[kind].append(page.evaluate(MARK.format("panel-charts")) - start_epoch_ms)
            phases[kind].append(json.loads(page.get_attribute("#main", "data-timings") or "{}"))
            page.goto("about:blank")
        context.close()
    return {
        **{f"{k}_ms": _summary(ready[k]) for k in kinds},
        **{f"{k}_charts_ms": _summary(charts[k]) for k in kinds},
        **{
            f"{k}_phases_median_ms": {
                key: statistics.median(p[key] for p in phases[k]) for key in phases[k][0]
            }
            for k in kinds
        },
    }


def time_endpoints(live: Served, session_id: int, repeat: int) -> dict[str, Any]:
    """Wall time of each statistics endpoint (ms), after one warm-up call."""
    out: dict[str, Any] = {}
    for endpoint in ENDPOINTS:
        path = f"/api/sessions/{session_id}/{endpoint}"
        assert live.http.get(path, headers=ADMIN).status_code == 200
        samples = []
        for _ in range(repeat):
            start = time.perf_counter()
            response = live.http.get(path, headers=ADMIN)
            samples.append((time.perf_counter() - start) * 1e3)
            assert response.status_code == 200
        out[endpoint] = {**_summary(samples), "bytes": len(response.content)}
    return out


def _emulate_network(context: Any, page: Any, network: tuple[float, float] | None) -> None:
    """Chromium's network emulation on ``page``: (megabit/s, round trip ms), or none."""
    if network is None:
        return
    mbps, rtt_ms = network
    cdp = context.new_cdp_session(page)
    cdp.send("Network.enable")
    rate = mbps * 1e6 / 8  # bytes/s
    cdp.send(
        "Network.emulateNetworkConditions",
        {"offline": False, "latency": rtt_ms, "downloadThroughput": rate, "uploadThroughput": rate},
    )


def time_page(
    browser: Any,
    live: Served,
    session_id: int,
    repeat: int,
    network: tuple[float, float] | None = None,
) -> dict[str, Any]:
    """Results page load in Chromium (ms): cold (fresh context), warm (plotly.js cached) and
    hot (its compiled code cached too)."""
    url = f"{live.base_url}/admin#/sessions/{session_id}/results"
    kinds = ("cold", "warm", "hot")
    ready: dict[str, list[float]] = {k: [] for k in kinds}
    detected: dict[str, list[float]] = {k: [] for k in kinds}
    rendered, everything = [], []
    phases: list[dict[str, float]] = []
    for _ in range(repeat):
        context = browser.new_context(viewport={"width": 1400, "height": 1000})
        context.add_init_script(f"sessionStorage.setItem('studio.adminToken', '{TOKEN}')")
        page = context.new_page()
        _emulate_network(context, page, network)
        for kind in kinds:
            start_epoch_ms = time.time() * 1e3
            start = time.perf_counter()
            page.goto(url)
            page.wait_for_selector("#main[data-ready=results]", timeout=30_000)
            detected[kind].append((time.perf_counter() - start) * 1e3)
            ready[kind].append(page.evaluate(MARK.format("results-ready")) - start_epoch_ms)
            rendered.append(float(page.get_attribute("#main", "data-rendered-ms") or 0))
            phases.append(json.loads(page.get_attribute("#main", "data-timings") or "{}"))
            page.wait_for_selector(".figures[data-drawn=all]", state="attached", timeout=30_000)
            everything.append(page.evaluate(MARK.format("results-drawn")) - start_epoch_ms)
            page.goto("about:blank")
        context.close()
    return {
        **{f"{k}_ms": _summary(ready[k]) for k in kinds},
        "in_page_fetch_and_draw_ms": _summary(rendered),
        "all_charts_drawn_ms": _summary(everything),
        **{f"{k}_detected_ms": _summary(detected[k]) for k in kinds},
        "phases_median_ms": {key: statistics.median(p[key] for p in phases) for key in phases[0]},
    }


def _print(report: dict[str, Any]) -> None:
    print(f"\nload average before the run: {report['load_average']}")
    if "statistics_ms" in report:
        _print_results(report)
    _print_panel(report)


def _print_results(report: dict[str, Any]) -> None:
    print("\nResults benchmark: 2 variants x 37 conditions x 8 evaluators (2016 scores)")
    for endpoint, row in report["statistics_ms"].items():
        print(
            f"  GET .../{endpoint:<22} median {row['median']:7.1f} ms  max {row['max']:7.1f} ms"
            f"  ({row['bytes']} bytes)"
        )
    for name, page in report["page_load_ms"].items():
        print(f"  results page, {name}:")
        for key, row in page.items():
            if key != "phases_median_ms":
                print(f"    {key:<26} median {row['median']:7.1f} ms  max {row['max']:7.1f} ms")
        print(f"    in-page phases (median ms): {page['phases_median_ms']}")


def _print_panel(report: dict[str, Any]) -> None:
    panel = report["panel"]
    print(
        f"\nPanel performance: 2 variants x 37 conditions x 8 evaluators x 3 replicates "
        f"({panel['api']['scores']} scores)"
    )
    print(
        f"  GET .../panel  cold {panel['api']['cold_ms']:7.1f} ms  warm median "
        f"{panel['api']['warm_ms']['median']:7.1f} ms  max {panel['api']['warm_ms']['max']:7.1f} ms"
    )
    for key, row in panel["page_ms"].items():
        if key.endswith("_phases_median_ms"):
            print(f"  panel page {key[: -len('_phases_median_ms')]} phases (median ms): {row}")
        else:
            median, most = row["median"], row["max"]
            print(f"  panel page {key:<15} median {median:7.1f} ms  max {most:7.1f} ms")
    odd = panel["unbalanced"]
    print(
        f"  unbalanced ({odd['deleted_scores']} scores missing, REML fits): cold "
        f"{odd['cold_ms']:.1f} ms  warm median {odd['warm_ms']['median']:.1f} ms  other "
        f"rules {odd['other_rules_ms']:.1f} ms  one more score missing "
        f"{odd['one_more_score_missing_ms']:.1f} ms"
    )
    print("  targets: statistics < 200 ms (panel: warm < 200 ms, cold < 1000 ms), page < 1000 ms")


def test_results_benchmark(browser: Any, tmp_path: Path) -> None:
    """The benchmark as one pytest item (run by :func:`main`; not collected by the suite)."""
    repeat = int(os.environ.get(REPEAT_ENV, "10"))
    network = json.loads(os.environ.get(NETWORK_ENV, "null"))
    panel_only = os.environ.get(PANEL_ONLY_ENV) == "1"
    report: dict[str, Any] = {"load_average": [round(x, 2) for x in os.getloadavg()]}
    with studio_process(tmp_path) as live:
        replicated_id = seed_replicated_session(live)
        panel_api = time_panel(live, replicated_id, repeat)
        loads = max(1, repeat // 2)
        if not panel_only:
            session_id = seed_complete_session(live)
            statistics_ms = time_endpoints(live, session_id, repeat)
            pages = {"loopback": time_page(browser, live, session_id, loads)}
            if network is not None:
                mbps, rtt_ms = network
                name = f"{mbps:g} Mbit/s, {rtt_ms:g} ms round trip"
                pages[name] = time_page(browser, live, session_id, loads, (mbps, rtt_ms))
            report |= {
                "session": {"variants": 2, "conditions": 37, "evaluators": 8, "scores": 2016},
                "statistics_ms": statistics_ms,
                "page_load_ms": pages,
            }
        panel_page = time_panel_page(browser, live, replicated_id, loads)
        unbalanced = time_unbalanced_panel(live, seed_replicated_session(live), repeat)
        report |= {
            "panel": {"api": panel_api, "page_ms": panel_page, "unbalanced": unbalanced},
            "targets": {"statistics_ms": 200, "page_load_ms": 1000},
        }
    if os.environ.get(JSON_ENV) == "1":
        print(json.dumps(report, indent=2))
    else:
        _print(report)


def main() -> None:
    """Run :func:`test_results_benchmark` through pytest with the suite's browser fixture."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    parser.add_argument("--mbps", type=float, help="also load the page at this throughput")
    parser.add_argument("--rtt-ms", type=float, default=10.0, help="round trip with --mbps")
    parser.add_argument(
        "--panel-only", action="store_true", help="only the panel performance (API and page)"
    )
    args = parser.parse_args()
    if args.mbps is not None and (args.mbps <= 0 or args.rtt_ms < 0):
        parser.error("--mbps must be > 0 and --rtt-ms >= 0")
    os.environ[REPEAT_ENV] = str(args.repeat)
    os.environ[JSON_ENV] = "1" if args.json else "0"
    network = None if args.mbps is None else [args.mbps, args.rtt_ms]
    os.environ[NETWORK_ENV] = json.dumps(network)
    os.environ[PANEL_ONLY_ENV] = "1" if args.panel_only else "0"
    item = f"{Path(__file__).resolve()}::test_results_benchmark"
    sys.exit(pytest.main(["-q", "-s", "-p", "tests.conftest", "-p", "no:cacheprovider", item]))


if __name__ == "__main__":
    main()
