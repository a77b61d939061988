"""Parameter sweeps through the REST API: definitions refused naming the field, a small sweep
end to end in the background, its table as CSV and Parquet, rows saved as vehicle variants
and used in a panel session, deletion."""

from __future__ import annotations

import io
import itertools
import json
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow.parquet as pq
import pytest
from fastapi.testclient import TestClient

from backend.app import create_app
from backend.domain import RunStatus
from backend.models import Sweep
from backend.settings import Settings
from backend.sweeps import SweepJob, SweepProgress
from tests.app_state import app_state

from .conftest import ADMIN

pytestmark = pytest.mark.integration

MASS = {"path": "vehicle.mass_kg", "start": 1700, "stop": 2100, "count": 2}
SMALL = {"vehicle": "fcv_midsize", "vary": [MASS], "conditions": ["start_30"]}


@pytest.fixture
def sweeps(settings: Settings) -> Iterator[TestClient]:
    """A started studio whose sweeps run in the sweep worker process itself (one worker)."""
    with TestClient(create_app(settings.model_copy(update={"sweep_workers": 1}))) as client:
        yield client


def _wait(client: TestClient, sweep_id: int, timeout_s: float = 240.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        sweep = client.get(f"/api/sweeps/{sweep_id}", headers=ADMIN).json()
        if sweep["status"] in ("done", "failed"):
            return sweep
        time.sleep(0.1)
    raise AssertionError(f"sweep {sweep_id} did not finish in {timeout_s} s: {sweep}")


@pytest.mark.parametrize(
    ("change", "field", "words"),
    [
        ({"vehicle": "nope"}, "vehicle", "fcv_midsize"),
        ({"vary": [{**MASS, "path": "vehicle.mass_k"}]}, "vary[0]", "vehicle.mass_kg"),
        ({"vary": [MASS, {**MASS, "path": "body.drag_coefficient"}]}, "vary[1]", "1.5]"),
        ({"vary": [{**MASS, "start": 2100, "stop": 1700}]}, "vary[0]", "below STOP"),
        ({"vary": [{**MASS, "start": 10}]}, "vary[0]", "allowed range"),
        ({"vary": [{**MASS, "count": 1}]}, "vary[0]", "at least 2 levels"),
        ({"n": 4}, "n", "lhs/sobol"),
        ({"sample": "sobol", "n": 6, "vary": [{**MASS, "count": None}]}, "n", "power of two"),
        ({"sample": "lhs", "vary": [{**MASS, "count": None}]}, "n", "needs --n"),
        ({"set": {"vehicle.mass_kg": 10}}, "set.vehicle.mass_kg", "500"),
        ({"set": {"vehicle.mass_kg": 1800}}, "vary[0]", "also fixed"),
        ({"conditions": ["start_31"]}, "conditions[0]", "start_30"),
        ({"reference": "nope"}, "reference", "fcv_midsize"),
        ({"pareto": ["response", "nope"]}, "pareto", "unknown indicator"),
        ({"vary": [{**MASS, "count": 1001}]}, "vary", "force"),
        ({"vary": [{**MASS, "count": 1}], "force": True}, "vary[0]", "at least 2"),
        ({"vary": []}, "vary", "at least 1"),
        ({"speed": 3}, "speed", "not an allowed field"),
    ],
)
def test_bad_sweeps_are_refused_naming_the_field(
    client: TestClient, change: dict[str, Any], field: str, words: str
) -> None:
    response = client.post("/api/sweeps", json={**SMALL, **change}, headers=ADMIN)
    assert response.status_code == 422, response.text
    assert response.json()["errors"][0]["field"] == field
    assert words in response.json()["detail"]
    assert client.get("/api/sweeps", headers=ADMIN).json()["sweeps"] == []


def test_more_variants_than_the_api_allows_need_force(settings: Settings) -> None:
    app = create_app(settings)  # not started: the sweep is stored and queued, never run
    try:
        client = TestClient(app)
        body = {**SMALL, "vary": [{**MASS, "count": 1001}], "force": True}
        accepted = client.post("/api/sweeps", json=body, headers=ADMIN)
        assert accepted.status_code == 202, accepted.text
        assert accepted.json() == {"id": 1, "status": "queued", "variants": 1001}
        assert client.delete("/api/sweeps/1", headers=ADMIN).status_code == 409
        drag = {"path": "body.drag_coefficient", "start": 0.2, "stop": 0.4, "count": 11}
        past = {**SMALL, "vary": [{**MASS, "count": 10_000}, drag], "force": True}
        refused = client.post("/api/sweeps", json=past, headers=ADMIN)
        assert refused.status_code == 422 and "100,000" in refused.json()["detail"]
    finally:
        app.state.database.dispose()


def test_table_and_variants_of_an_unfinished_sweep_are_conflicts(client: TestClient) -> None:
    with app_state(client).session_factory() as db:
        sweep = Sweep(
            status=RunStatus.QUEUED,
            vehicle="fcv_midsize",
            preset="fcv_midsize",
            overrides={},
            variants=2,
            definition={"vary": [{"path": "vehicle.mass_kg"}], "conditions": ["start_30"]},
        )
        db.add(sweep)
        db.commit()
        sweep_id = sweep.id
    table = client.get(f"/api/sweeps/{sweep_id}/table", headers=ADMIN)
    assert table.status_code == 409 and "queued" in table.json()["detail"]
    saved = client.post(f"/api/sweeps/{sweep_id}/variants", json={"rows": [0]}, headers=ADMIN)
    assert saved.status_code == 409
    assert client.delete(f"/api/sweeps/{sweep_id}", headers=ADMIN).status_code == 409
    assert client.get(f"/api/sweeps/{sweep_id + 1}", headers=ADMIN).status_code == 404
    got = client.get(f"/api/sweeps/{sweep_id}", headers=ADMIN).json()
    assert got["status"] == "queued" and got["best"] == [] and got["paths"] == ["vehicle.mass_kg"]


def test_a_small_sweep_end_to_end_then_a_panel_of_its_variants(sweeps: TestClient) -> None:
    client = sweeps
    accepted = client.post("/api/sweeps", json=SMALL, headers=ADMIN)
    assert accepted.status_code == 202, accepted.text
    assert accepted.json()["variants"] == 2
    sweep_id = accepted.json()["id"]
    sweep = _wait(client, sweep_id)
    assert sweep["status"] == "done", sweep["error"]
    assert sweep["progress"] == 1.0
    ex = sweep["execution"]  # once done, the live figures are the execution's totals
    assert sweep["sim_s"] == pytest.approx(ex["sim_s"]) and ex["sim_s"] > 0
    assert sweep["sim_s_per_wall_s"] == pytest.approx(ex["sim_s"] / ex["wall_s"])
    listed = client.get("/api/sweeps", headers=ADMIN).json()["sweeps"]
    assert [s["sim_s"] for s in listed if s["id"] == sweep_id] == [sweep["sim_s"]]
    assert sweep["paths"] == ["vehicle.mass_kg"] and sweep["condition_count"] == 1
    assert sweep["execution"]["executor"] == "in-process"
    assert sweep["execution"]["rescheduled_chunks"] == []
    assert {b["indicator"] for b in sweep["best"]} >= {"overall"}
    assert sweep["pareto"] is not None and sweep["sensitivity"] is not None

    csv = client.get(f"/api/sweeps/{sweep_id}/table?format=csv", headers=ADMIN)
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    table = pd.read_csv(io.StringIO(csv.text))
    assert list(table["variant"]) == [0, 1]
    assert list(table["vehicle.mass_kg"]) == [1700.0, 2100.0]
    assert set(table["status"]) == {"ok"} and "start_30.status" in table.columns
    # the summary's best overall is the table's best overall
    best = next(b for b in sweep["best"] if b["indicator"] == "overall")
    assert best["score"] == pytest.approx(table["score.overall"].max())
    named = {v["variant"]: v for v in sweep["named_variants"]}
    assert best["variant"] in named
    assert named[best["variant"]]["params"]["vehicle.mass_kg"] == pytest.approx(
        table.loc[best["variant"], "vehicle.mass_kg"]
    )

    parquet = client.get(f"/api/sweeps/{sweep_id}/table?format=parquet", headers=ADMIN)
    assert parquet.status_code == 200
    arrow = pq.read_table(io.BytesIO(parquet.content))
    assert arrow.num_rows == 2
    record = json.loads(arrow.schema.metadata[b"sweep"])
    assert record["definition"]["variants"] == 2

    listed = client.get("/api/sweeps", headers=ADMIN).json()
    assert listed["total"] == 1 and listed["sweeps"][0]["status"] == "done"

    body = {"rows": [1, 0], "names": ["heavy", "light"]}
    saved = client.post(f"/api/sweeps/{sweep_id}/variants", json=body, headers=ADMIN)
    assert saved.status_code == 201, saved.text
    made = saved.json()["variants"]
    assert [(v["name"], v["row"]) for v in made] == [("heavy", 1), ("light", 0)]
    heavy = client.get(f"/api/vehicles/{made[0]['id']}", headers=ADMIN).json()
    mass = next(p for p in heavy["parameters"] if p["path"] == "vehicle.mass_kg")
    assert mass["value"] == pytest.approx(2100.0)

    again = client.post(f"/api/sweeps/{sweep_id}/variants", json=body, headers=ADMIN)
    assert again.status_code == 409  # the names exist: nothing stored
    past = client.post(f"/api/sweeps/{sweep_id}/variants", json={"rows": [2]}, headers=ADMIN)
    assert past.status_code == 422 and past.json()["errors"][0]["field"] == "rows[0]"
    twice = client.post(f"/api/sweeps/{sweep_id}/variants", json={"rows": [0, 0]}, headers=ADMIN)
    assert twice.status_code == 422
    count = len(client.get("/api/vehicles", headers=ADMIN).json())

    session = {
        "name": "Mass panel",
        "variants": [v["id"] for v in made],
        "conditions": ["start_30"],
        "evaluators": [{"name": "A"}],
        "seed": 5,
    }
    created = client.post("/api/sessions", json=session, headers=ADMIN)
    assert created.status_code == 201, created.text

    assert client.delete(f"/api/sweeps/{sweep_id}", headers=ADMIN).status_code == 204
    assert client.get(f"/api/sweeps/{sweep_id}", headers=ADMIN).status_code == 404
    assert not (app_state(client).settings.traces_dir / "sweeps" / f"{sweep_id}.parquet").exists()
    assert len(client.get("/api/vehicles", headers=ADMIN).json()) == count  # variants stay


def test_sweeps_left_running_by_a_stopped_server_are_marked_failed(settings: Settings) -> None:
    app = create_app(settings)
    with app_state(app).session_factory() as db:
        for state in (RunStatus.QUEUED, RunStatus.RUNNING, RunStatus.DONE):
            db.add(
                Sweep(
                    status=state,
                    vehicle="fcv_midsize",
                    preset="fcv_midsize",
                    overrides={},
                    variants=2,
                    definition={"vary": [], "conditions": []},
                )
            )
        db.commit()
    app.state.database.dispose()
    with TestClient(create_app(settings)) as client:
        listed = client.get("/api/sweeps", headers=ADMIN).json()["sweeps"]
        assert [s["status"] for s in listed] == ["done", "failed", "failed"]
        assert all("interrupted" in s["error"] for s in listed if s["status"] == "failed")


def test_a_running_sweep_sends_its_simulated_seconds_and_wall_time(tmp_path: Path) -> None:
    """The worker process's progress messages while the sweep runs (every chunk here): the
    fraction done, the simulated seconds so far (the variants' own, summed) and the wall time,
    both growing; the last ones are the execution's totals."""
    job = SweepJob(
        sweep_id=1, preset="fcv_midsize", overrides={}, vary=["vehicle.mass_kg=1700:2100:8"],
        sample="grid", n=None, seed=1, conditions=["start_30"], pareto=None, reference=None,
        source="fcv_midsize", traces_dir=tmp_path, progress_interval_s=0.0, workers=1,
    )  # fmt: skip
    seen: list[SweepProgress] = []
    outcome = job.execute(seen.append)
    assert seen[0] == SweepProgress(0.0, 0.0, 0.0)  # before the first chunk
    running = seen[1:]
    assert len(running) >= 2 and running[-1].fraction == 1.0
    for before, after in itertools.pairwise(running):
        assert after.fraction > before.fraction
        assert after.sim_s > before.sim_s and after.wall_s >= before.wall_s
    ex = outcome.summary["execution"]
    assert running[-1].sim_s == pytest.approx(ex["sim_s"])
    assert 0 < running[-1].wall_s <= ex["wall_s"]


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (Linux's /proc)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def test_a_sweep_on_the_default_local_pool_of_worker_processes(settings: Settings) -> None:
    """Two local workers, as the studio runs a sweep by default on a two-core machine: the
    sweep worker process starts the pool (it may have children: it is no daemon) and the
    studio's stop ends every process it started."""
    with TestClient(create_app(settings.model_copy(update={"sweep_workers": 2}))) as client:
        body = {**SMALL, "vary": [{**MASS, "count": 4}]}
        accepted = client.post("/api/sweeps", json=body, headers=ADMIN)
        assert accepted.status_code == 202, accepted.text
        sweep = _wait(client, accepted.json()["id"])
        assert sweep["status"] == "done", sweep["error"]
        ex = sweep["execution"]
        assert ex["executor"] == "local" and ex["workers"] == 2 and ex["chunks"] == 4
        process = app_state(client).sweep_worker._process
        assert process is not None and process.pid is not None and _running(process.pid)
        ran_in = {int(c["worker"].rsplit(":", 1)[1]) for c in ex["chunk_records"]}
        assert not ran_in & {process.pid, os.getpid()}  # in the pool's own processes
    started = ran_in | {process.pid}
    deadline = time.monotonic() + 10
    while any(_running(pid) for pid in started) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [pid for pid in started if _running(pid)]
