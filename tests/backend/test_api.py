"""Every REST endpoint against a real database (SQLite file; PostgreSQL when configured)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from backend import drive
from backend.app import create_app
from backend.models import Trial, utcnow
from backend.settings import Settings
from backend.traces import save_trial_trace, trial_trace_name
from sim_core.conditions import CONDITIONS
from tests.app_state import app_state

from .conftest import ADMIN, SessionMaker, bearer

pytestmark = pytest.mark.integration


def _trials(client: TestClient, session_id: int, token: str) -> list[dict]:
    response = client.get(f"/api/sessions/{session_id}/trials", headers=bearer(token))
    assert response.status_code == 200, response.text
    return response.json()


def _score_all(client: TestClient, session_id: int, token: str, value: int = 5) -> None:
    items = [
        {"trial_id": t["id"], "indicator": i, "score": value}
        for t in _trials(client, session_id, token)
        for i in t["condition"]["indicators"]
    ]
    response = client.put(
        f"/api/sessions/{session_id}/scores", json={"scores": items}, headers=bearer(token)
    )
    assert response.status_code == 200, response.text


def _attach_trace(client: TestClient, trial_id: int, signals: dict[str, np.ndarray]) -> str:
    """Store a trace for a trial the way the drive recorder does."""
    with app_state(client).session_factory() as db:
        name = save_trial_trace(app_state(client).trace_store, db.get_one(Trial, trial_id), signals)
        db.commit()
    assert name == trial_trace_name(trial_id)
    return name


# --- public ---------------------------------------------------------------------------------


def test_health_and_conditions(client: TestClient, settings: Settings) -> None:
    health = client.get("/api/health").json()
    assert health["status"] == "ok"
    assert health["database"] == (
        "sqlite" if settings.database_url.startswith("sqlite") else "postgresql"
    )
    matrix = client.get("/api/conditions").json()
    assert len(matrix["conditions"]) == 37
    assert (
        matrix["scale"]["labels"]["1"] == "Severe" and matrix["scale"]["labels"]["7"] == "Excellent"
    )
    assert matrix["scale"]["reference_score"] == 4
    by_id = {c["id"]: c for c in matrix["conditions"]}
    assert by_id["tip_30_at_25"]["indicators"] == ["speed_response", "jerk"]
    assert {c["id"] for c in matrix["categories"]} == {
        "starting",
        "acceleration",
        "uniform_speed",
        "tip_in_tip_out",
    }


def test_openapi_docs_and_root(client: TestClient) -> None:
    assert client.get("/docs").status_code == 200
    paths = client.get("/openapi.json").json()["paths"]
    for path in ("/api/health", "/api/vehicles", "/api/sessions/{session_id}/scores", "/api/runs"):
        assert path in paths
    root = client.get("/", follow_redirects=False)
    assert root.status_code == 307 and root.headers["location"] == "/docs"
    assert client.get("/evaluate").status_code == 404


def test_static_frontend_is_served_when_present(settings: Settings) -> None:
    settings.frontend_dir.mkdir()
    (settings.frontend_dir / "index.html").write_text("<h1>studio</h1>")
    (settings.frontend_dir / "drive.html").write_text("<h1>drive</h1>")
    with TestClient(create_app(settings)) as client:
        root = client.get("/", follow_redirects=False)
        assert root.status_code == 200 and root.text == "<h1>studio</h1>"  # the landing page
        assert client.get("/static/index.html").text == "<h1>studio</h1>"
        assert client.get("/evaluate").text == "<h1>drive</h1>"
        assert client.get("/admin").status_code == 404


# --- vehicles -------------------------------------------------------------------------------


def test_vehicle_variants_crud(client: TestClient) -> None:
    listed = client.get("/api/vehicles", headers=ADMIN).json()
    by_id = {v["id"]: v for v in listed}
    assert {"id": "fcv_midsize", "kind": "preset"}.items() <= by_id["fcv_midsize"].items()
    preset = client.get("/api/vehicles/fcv_midsize", headers=ADMIN).json()
    rows = {r["path"]: r for r in preset["parameters"]}
    assert rows["vehicle.mass_kg"]["unit"] == "kg"

    body: dict[str, Any] = {
        "name": "heavy",
        "preset": "fcv_midsize",
        "description": "+300 kg",
        "overrides": {"vehicle.mass_kg": rows["vehicle.mass_kg"]["value"] + 300},
    }
    created = client.post("/api/vehicles", json=body, headers=ADMIN)
    assert created.status_code == 201, created.text
    variant = created.json()
    assert variant["kind"] == "variant" and variant["overrides"] == body["overrides"]
    detail = {r["path"]: r["value"] for r in variant["parameters"]}
    assert detail["vehicle.mass_kg"] == body["overrides"]["vehicle.mass_kg"]
    for ref in (variant["id"], "heavy"):
        got = client.get(f"/api/vehicles/{ref}", headers=ADMIN)
        assert got.status_code == 200 and got.json()["id"] == variant["id"]
    assert len(client.get("/api/vehicles", headers=ADMIN).json()) == len(listed) + 1

    duplicate = client.post("/api/vehicles", json=body, headers=ADMIN)
    assert duplicate.status_code == 409 and "heavy" in duplicate.json()["detail"]
    assert client.delete("/api/vehicles/fcv_midsize", headers=ADMIN).status_code == 409
    assert client.delete(f"/api/vehicles/{variant['id']}", headers=ADMIN).status_code == 204
    assert client.get(f"/api/vehicles/{variant['id']}", headers=ADMIN).status_code == 404
    assert client.delete(f"/api/vehicles/{variant['id']}", headers=ADMIN).status_code == 404


def test_conventional_preset_parameter_table_and_variants(client: TestClient) -> None:
    listed = {v["id"]: v for v in client.get("/api/vehicles", headers=ADMIN).json()}
    assert listed["conventional_midsize"]["kind"] == "preset"
    preset = client.get("/api/vehicles/conventional_midsize", headers=ADMIN).json()
    rows = {r["path"]: r for r in preset["parameters"]}
    assert rows["engine.peak_power_W"]["unit"] == "W"
    assert rows["engine.peak_torque_Nm"] | {"value": None} == {
        "path": "engine.peak_torque_Nm", "value": None, "unit": "N·m",
        "description": rows["engine.peak_torque_Nm"]["description"],
        "minimum": 10, "maximum": 3000, "minimum_exclusive": True, "maximum_exclusive": False,
        "integer": False,
    }  # fmt: skip
    assert rows["torque_converter.lockup_min_gear"]["integer"] is True  # a gear: a whole number
    assert rows["engine.peak_torque_Nm"]["value"] == 249.5
    assert rows["engine.idle_speed_rpm"]["unit"] == "rpm"
    assert rows["transmission.final_drive_ratio"]["value"] == 2.8
    assert len(rows["transmission.gear_ratios"]["value"]) == 8
    assert rows["transmission.shift_schedule.kickdown_pedal"]["minimum"] == 0.5
    assert rows["torque_converter.lockup_capacity_Nm"]["unit"] == "N·m"
    assert rows["vehicle.mass_kg"]["unit"] == "kg" and "tire.radius_m" in rows
    assert not [p for p in rows if p.split(".")[0] in ("motor", "fuel_cell", "battery", "vcu")]

    body = {
        "name": "camry_300",
        "preset": "conventional_midsize",
        "overrides": {"engine.peak_torque_Nm": 300, "transmission.final_drive_ratio": 3.1},
    }
    created = client.post("/api/vehicles", json=body, headers=ADMIN)
    assert created.status_code == 201, created.text
    detail = {r["path"]: r["value"] for r in created.json()["parameters"]}
    assert detail["engine.peak_torque_Nm"] == 300
    assert detail["transmission.final_drive_ratio"] == 3.1
    for overrides, field, words in (
        ({"engine.peak_torque_Nm": 5}, "overrides.engine.peak_torque_Nm", "(10, 3000]"),
        ({"motor.peak_torque_Nm": 300}, "overrides.motor.peak_torque_Nm", "not used"),
        ({"transmission.gear_ratios": [3.0, 4.0]}, "overrides.transmission.gear_ratios",
         "strictly decreasing"),
    ):  # fmt: skip
        bad = {"name": "bad", "preset": "conventional_midsize", "overrides": overrides}
        refused = client.post("/api/vehicles", json=bad, headers=ADMIN)
        assert refused.status_code == 422, refused.text
        assert refused.json()["errors"][0]["field"] == field
        assert words in refused.json()["detail"]


NOT_ASCII_IDS = ["\u00b9", "\u0661", "\u0661\u0662", "\uff11", "1\u00b2"]  # ¹, ١, ١٢, １, 1²
OUT_OF_RANGE_IDS = [2**31, 2**63, 2**64 + 1]  # beyond PostgreSQL's integer, SQLite's int64


def test_parameter_bounds_say_whether_the_validator_admits_them(client: TestClient) -> None:
    """Each row's minimum/maximum is exclusive exactly when a variant at that bound is refused
    as out of range, with the allowed range in the same notation."""
    rows = client.get("/api/vehicles/fcv_midsize", headers=ADMIN).json()["parameters"]
    damping = next(r for r in rows if r["path"] == "suspension.rear_damping_Ns_per_m")
    assert (damping["minimum"], damping["minimum_exclusive"]) == (10, True)
    assert damping["maximum_exclusive"] is False
    checked = 0
    for row in rows:
        if isinstance(row["value"], bool) or not isinstance(row["value"], int | float):
            continue
        for side, words in (("minimum", "greater than"), ("maximum", "less than")):
            bound = row[side]
            if bound is None:
                continue
            value = int(bound) if isinstance(row["value"], int) else bound
            body = {"name": f"{row['path']} {side}", "overrides": {row["path"]: value}}
            answer = client.post("/api/vehicles", json=body, headers=ADMIN)
            range_error = answer.status_code == 422 and any(
                e["field"] == f"overrides.{row['path']}" and e["message"].startswith("Input should")
                for e in answer.json()["errors"]
            )
            assert range_error == row[f"{side}_exclusive"], (row, answer.text)
            if range_error:
                message = answer.json()["errors"][0]["message"]
                assert words in message and "or equal" not in message
            checked += 1
    assert checked > 100


def test_vehicle_ids_are_ascii_integers_in_the_database_range(client: TestClient) -> None:
    body = {"name": "heavy", "preset": "fcv_midsize", "overrides": {"vehicle.mass_kg": 2300}}
    variant = client.post("/api/vehicles", json=body, headers=ADMIN).json()
    assert variant["id"] == 1  # so "\u0661" (Arabic-Indic one) would have found it
    for ref in [*NOT_ASCII_IDS, *map(str, OUT_OF_RANGE_IDS)]:
        got = client.get(f"/api/vehicles/{ref}", headers=ADMIN)
        assert got.status_code == 404, (ref, got.text)
        assert ref in got.json()["detail"]
        assert client.delete(f"/api/vehicles/{ref}", headers=ADMIN).status_code == 404
        run = client.post("/api/runs", json={"vehicle": ref}, headers=ADMIN)
        assert run.status_code == 422, (ref, run.text)
        assert run.json()["errors"][0]["field"] == "vehicle"
        assert "unknown vehicle" in run.json()["detail"]
        session = {"name": "P", "variants": ["fcv_midsize", ref], "seed": 1}
        made = client.post("/api/sessions", json=session, headers=ADMIN)
        assert made.status_code == 422, (ref, made.text)
        assert made.json()["errors"][0]["field"] == "variants[1]"
    for number in OUT_OF_RANGE_IDS:  # as JSON integers
        run = client.post("/api/runs", json={"vehicle": number}, headers=ADMIN)
        assert run.status_code == 422, (number, run.text)
        assert run.json()["errors"][0]["field"] == "vehicle"
        assert "2147483647" in run.json()["detail"]
    assert client.get("/api/runs", headers=ADMIN).json()["runs"] == []
    assert client.get("/api/vehicles/1", headers=ADMIN).json()["id"] == 1
    assert client.get("/api/vehicles/01", headers=ADMIN).json()["id"] == 1


@pytest.mark.parametrize(
    ("body", "field", "words"),
    [
        ({"name": "x", "overrides": {"vehicle.mass_kg": -5}}, "overrides.vehicle.mass_kg", "500"),
        (
            {"name": "x", "overrides": {"vehicle.mas_kg": 1800}},
            "overrides.vehicle.mas_kg",
            "vehicle.mass_kg",
        ),
        ({"name": "x", "preset": "nope"}, "preset", "fcv_midsize"),
        ({"name": "", "preset": "fcv_midsize"}, "name", "at least 1"),
        ({"name": "fcv_midsize"}, "name", "preset"),
        ({"name": "x", "colour": "red"}, "colour", "not an allowed field"),
    ],
)
def test_bad_variants_name_the_field(
    client: TestClient, body: dict, field: str, words: str
) -> None:
    response = client.post("/api/vehicles", json=body, headers=ADMIN)
    assert response.status_code == 422, response.text
    data = response.json()
    assert data["errors"][0]["field"] == field
    assert field in data["detail"] and words in data["detail"]


def test_variant_in_use_cannot_be_deleted(client: TestClient, make_session: SessionMaker) -> None:
    variant = client.post("/api/vehicles", json={"name": "base"}, headers=ADMIN).json()
    session = make_session(variants=["fcv_midsize", variant["id"]], conditions=["start_30"])
    response = client.delete(f"/api/vehicles/{variant['id']}", headers=ADMIN)
    assert response.status_code == 409 and str(session["id"]) in response.json()["detail"]


# --- sessions: set-up -----------------------------------------------------------------------


def test_session_defaults_invites_and_listing(
    client: TestClient, make_session: SessionMaker
) -> None:
    created = make_session(open_it=False, name="Full matrix")
    assert created["status"] == "draft"
    assert len(created["conditions"]) == 37
    assert [e["name"] for e in created["evaluators"]] == [f"Evaluator {i}" for i in range(1, 9)]
    assert created["total_cells"] == 8 * 37 and created["scored_cells"] == 0
    assert created["variants"][0]["label"] == "Vehicle A"
    invites = created["invites"]
    assert len(invites) == 8 and len({i["token"] for i in invites}) == 8
    assert invites[0]["url"] == f"http://studio.test/evaluate#token={invites[0]['token']}"

    got = client.get(f"/api/sessions/{created['id']}", headers=ADMIN).json()
    assert "invites" not in got
    assert invites[0]["token"] not in client.get("/api/sessions", headers=ADMIN).text
    listed = client.get("/api/sessions", headers=ADMIN).json()
    assert [s["id"] for s in listed] == [created["id"]]


def test_session_with_named_panel_and_two_blinded_variants(
    client: TestClient, make_session: SessionMaker
) -> None:
    client.post("/api/vehicles", json={"name": "soft", "overrides": {}}, headers=ADMIN)
    panel = [
        {"name": "Ana", "experience_years": 12, "gender": "female"},
        {"name": "Ben", "experience_years": 3.5, "gender": "male"},
        {"name": "Chen"},
    ]
    created = make_session(
        variants=["fcv_midsize", "soft"], conditions=["start_30", "tip_30_at_25"], evaluators=panel
    )
    assert [e["experience_years"] for e in created["evaluators"]] == [12, 3.5, None]
    assert sorted(v["label"] for v in created["variants"]) == ["Vehicle A", "Vehicle B"]
    token = created["invites"][1]["token"]
    trials = _trials(client, created["id"], token)
    assert len(trials) == 4 and [t["position"] for t in trials] == [0, 1, 2, 3]
    assert all(t["vehicle_name"] is None for t in trials)
    assert {t["vehicle_label"] for t in trials} == {"Vehicle A", "Vehicle B"}
    # The same condition's two variants are driven back to back.
    assert trials[0]["condition"]["id"] == trials[1]["condition"]["id"]
    everyone = client.get(f"/api/sessions/{created['id']}/trials", headers=ADMIN).json()
    assert len(everyone) == 12 and all(t["vehicle_name"] for t in everyone)


def test_unblinded_session_shows_vehicle_names(
    client: TestClient, make_session: SessionMaker
) -> None:
    created = make_session(blinded=False, conditions=["start_30"], evaluators=[{"name": "A"}])
    trials = _trials(client, created["id"], created["invites"][0]["token"])
    assert trials[0]["vehicle_name"] == "fcv_midsize"


def test_trial_order_is_reproducible_from_the_seed(
    client: TestClient, make_session: SessionMaker
) -> None:
    body = {"variants": ["fcv_midsize"], "conditions": list(CONDITIONS)[:10], "seed": 99}
    one, two = make_session(**body), make_session(**body)
    order = [
        [t["condition"]["id"] for t in _trials(client, s["id"], s["invites"][3]["token"])]
        for s in (one, two)
    ]
    assert order[0] == order[1] and order[0] != list(CONDITIONS)[:10]


@pytest.mark.parametrize(
    ("body", "field", "words"),
    [
        ({"name": "s", "variants": []}, "variants", "at least 1"),
        ({"name": "s", "variants": ["nope"]}, "variants[0]", "fcv_midsize"),
        ({"name": "s", "variants": [0]}, "variants[0]", "got 0"),
        ({"name": "s", "variants": ["fcv_midsize", "fcv_midsize"]}, "variants[1]", "variants[0]"),
        (
            {"name": "s", "variants": ["fcv_midsize"], "conditions": ["start_31"]},
            "conditions[0]",
            "start_30",
        ),
        (
            {"name": "s", "variants": ["fcv_midsize"], "conditions": ["start_30", "start_30"]},
            "conditions[1]",
            "twice",
        ),
        (
            {
                "name": "s",
                "variants": ["fcv_midsize"],
                "evaluators": [{"name": "a", "experience_years": -1}],
            },
            "evaluators[0].experience_years",
            "from 0 to 80",
        ),
        ({"name": "s", "variants": ["fcv_midsize"], "seed": 1.5}, "seed", "integer"),
        ({"variants": ["fcv_midsize"]}, "name", "required"),
    ],
)
def test_bad_sessions_name_the_field(
    client: TestClient, body: dict, field: str, words: str
) -> None:
    response = client.post("/api/sessions", json=body, headers=ADMIN)
    assert response.status_code == 422, response.text
    data = response.json()
    assert data["errors"][0]["field"] == field, data
    assert words in data["detail"]


def test_status_transitions(client: TestClient, make_session: SessionMaker) -> None:
    sid = make_session(open_it=False, conditions=["start_30"])["id"]
    close_draft = client.post(f"/api/sessions/{sid}/close", headers=ADMIN)
    assert close_draft.status_code == 409 and "draft" in close_draft.json()["detail"]
    assert client.post(f"/api/sessions/{sid}/open", headers=ADMIN).json()["status"] == "open"
    assert client.post(f"/api/sessions/{sid}/open", headers=ADMIN).json()["status"] == "open"
    assert client.post(f"/api/sessions/{sid}/close", headers=ADMIN).json()["status"] == "closed"
    assert client.post(f"/api/sessions/{sid}/open", headers=ADMIN).json()["status"] == "open"
    for action in ("open", "close"):
        assert client.post(f"/api/sessions/999/{action}", headers=ADMIN).status_code == 404


def test_delete_session_removes_everything(
    client: TestClient, make_session: SessionMaker, settings: Settings
) -> None:
    created = make_session(conditions=["start_30"], evaluators=[{"name": "A"}])
    sid, token = created["id"], created["invites"][0]["token"]
    _score_all(client, sid, token)
    trial_id = _trials(client, sid, token)[0]["id"]
    name = _attach_trace(client, trial_id, {"time_s": np.arange(3.0)})
    store = app_state(client).trace_store
    assert client.delete(f"/api/sessions/{sid}", headers=ADMIN).status_code == 204
    assert client.get(f"/api/sessions/{sid}", headers=ADMIN).status_code == 404
    assert client.delete(f"/api/sessions/{sid}", headers=ADMIN).status_code == 404
    assert not store.exists(name)
    assert client.get("/api/me", headers=bearer(token)).status_code == 403


def test_renewed_invite_replaces_the_token(client: TestClient, make_session: SessionMaker) -> None:
    created = make_session(conditions=["start_30"], evaluators=[{"name": "A"}, {"name": "B"}])
    sid, old = created["id"], created["invites"][0]
    renewed = client.post(
        f"/api/sessions/{sid}/evaluators/{old['evaluator_id']}/invite", headers=ADMIN
    )
    assert renewed.status_code == 200
    new = renewed.json()
    assert new["token"] != old["token"] and new["url"].endswith(new["token"])
    assert client.get("/api/me", headers=bearer(old["token"])).status_code == 403
    assert client.get("/api/me", headers=bearer(new["token"])).json()["evaluator"]["name"] == "A"
    other = make_session(conditions=["start_30"], evaluators=[{"name": "C"}])
    wrong = f"/api/sessions/{sid}/evaluators/{other['invites'][0]['evaluator_id']}/invite"
    assert client.post(wrong, headers=ADMIN).status_code == 404


# --- evaluators: scores ---------------------------------------------------------------------


def test_me_and_scores_round_trip(client: TestClient, make_session: SessionMaker) -> None:
    created = make_session(conditions=["start_30", "cruise_50"], evaluators=[{"name": "Ana"}])
    sid, token = created["id"], created["invites"][0]["token"]
    me = client.get("/api/me", headers=bearer(token)).json()
    assert me["evaluator"]["name"] == "Ana" and me["session_id"] == sid
    assert me["session_status"] == "open" and me["trials_total"] == 2 and me["trials_complete"] == 0
    assert me["scale"]["labels"]["4"] == "Fair"

    cruise = next(t for t in _trials(client, sid, token) if t["condition"]["id"] == "cruise_50")
    body = {
        "scores": [
            {"trial_id": cruise["id"], "indicator": "shrugging", "score": 6, "comment": "smooth"},
            {"trial_id": cruise["id"], "indicator": "controllability", "score": 5},
        ]
    }
    put = client.put(f"/api/sessions/{sid}/scores", json=body, headers=bearer(token))
    assert put.status_code == 200, put.text
    stored = {s["indicator"]: s for s in put.json()}
    assert stored["shrugging"]["score"] == 6 and stored["shrugging"]["comment"] == "smooth"
    assert stored["shrugging"]["category"] == "uniform_speed"

    # Re-submitting updates in place: same row, new value, later updated_at.
    again = {"scores": [{"trial_id": cruise["id"], "indicator": "shrugging", "score": 3}]}
    updated = client.put(f"/api/sessions/{sid}/scores", json=again, headers=bearer(token)).json()
    row = next(s for s in updated if s["indicator"] == "shrugging")
    assert row["id"] == stored["shrugging"]["id"] and row["score"] == 3
    assert row["updated_at"] >= stored["shrugging"]["updated_at"]
    own = client.get(f"/api/sessions/{sid}/scores", headers=bearer(token)).json()
    assert len(own) == 2
    trial = next(t for t in _trials(client, sid, token) if t["id"] == cruise["id"])
    assert trial["scores"] == {"shrugging": 3, "controllability": 5} and trial["complete"]
    assert client.get("/api/me", headers=bearer(token)).json()["trials_complete"] == 1


def test_evaluators_see_and_write_only_their_own(
    client: TestClient, make_session: SessionMaker
) -> None:
    created = make_session(conditions=["start_30"], evaluators=[{"name": "A"}, {"name": "B"}])
    sid = created["id"]
    token_a, token_b = (i["token"] for i in created["invites"])
    _score_all(client, sid, token_a, 6)
    assert client.get(f"/api/sessions/{sid}/scores", headers=bearer(token_b)).json() == []
    assert len(client.get(f"/api/sessions/{sid}/scores", headers=ADMIN).json()) == 4
    trial_a = _trials(client, sid, token_a)[0]
    steal = {"scores": [{"trial_id": trial_a["id"], "indicator": "jerk", "score": 1}]}
    response = client.put(f"/api/sessions/{sid}/scores", json=steal, headers=bearer(token_b))
    assert response.status_code == 403 and "another evaluator" in response.json()["detail"]
    assert client.get(f"/api/sessions/{sid}/results", headers=ADMIN).json()["cells"][2]["mean"] == 6
    other = make_session(conditions=["start_30"], evaluators=[{"name": "C"}])
    token_c = other["invites"][0]["token"]
    for method, path in (("get", "trials"), ("get", "scores"), ("put", "scores")):
        kwargs = {"json": steal} if method == "put" else {}
        answer = getattr(client, method)(
            f"/api/sessions/{sid}/{path}", headers=bearer(token_c), **kwargs
        )
        assert answer.status_code == 403, path


@pytest.mark.parametrize(
    ("score", "words"),
    [
        (0, "got 0"),
        (8, "got 8"),
        (4.5, "got 4.5"),
        ("seven", "got 'seven'"),
        (None, "got None"),
        (True, "True"),
    ],
)
def test_scores_outside_1_to_7_are_rejected(
    client: TestClient, make_session: SessionMaker, score: object, words: str
) -> None:
    created = make_session(conditions=["start_30"], evaluators=[{"name": "A"}])
    sid, token = created["id"], created["invites"][0]["token"]
    trial = _trials(client, sid, token)[0]
    ok = {"trial_id": trial["id"], "indicator": "feeling", "score": 5}
    bad = {"trial_id": trial["id"], "indicator": "jerk", "score": score}
    response = client.put(
        f"/api/sessions/{sid}/scores", json={"scores": [ok, bad]}, headers=bearer(token)
    )
    assert response.status_code == 422
    data = response.json()
    assert data["errors"][0]["field"] == "scores[1].score"
    assert (
        "scores[1].score: must be an integer from 1 to 7" in data["detail"]
        and words in data["detail"]
    )
    # Nothing half-written: the valid first item was not stored either.
    assert client.get(f"/api/sessions/{sid}/scores", headers=bearer(token)).json() == []


def test_semantically_bad_scores_write_nothing(
    client: TestClient, make_session: SessionMaker
) -> None:
    created = make_session(conditions=["start_30"], evaluators=[{"name": "A"}])
    sid, token = created["id"], created["invites"][0]["token"]
    trial = _trials(client, sid, token)[0]
    ok = {"trial_id": trial["id"], "indicator": "feeling", "score": 5}
    cases = [
        (
            {"trial_id": trial["id"], "indicator": "shrugging", "score": 5},
            "scores[1].indicator",
            "allowed: response, feeling, jerk, pitch",
        ),
        ({"trial_id": 99999, "indicator": "jerk", "score": 5}, "scores[1].trial_id", "no trial"),
        (dict(ok), "scores[1]", "twice"),
        (
            {"trial_id": trial["id"], "indicator": "jerk", "score": 5, "mood": "x"},
            "scores[1].mood",
            "not an allowed",
        ),
        ({"trial_id": trial["id"], "score": 5}, "scores[1].indicator", "required"),
    ]
    for bad, field, words in cases:
        response = client.put(
            f"/api/sessions/{sid}/scores", json={"scores": [ok, bad]}, headers=bearer(token)
        )
        assert response.status_code == 422, (bad, response.text)
        assert response.json()["errors"][0]["field"] == field
        assert words in response.json()["detail"]
    empty = client.put(f"/api/sessions/{sid}/scores", json={"scores": []}, headers=bearer(token))
    assert empty.status_code == 422 and "scores" in empty.json()["detail"]
    not_json = client.put(
        f"/api/sessions/{sid}/scores",
        content=b"{oops",
        headers={**bearer(token), "Content-Type": "application/json"},
    )
    assert not_json.status_code == 422 and "JSON" in not_json.json()["detail"]
    assert client.get(f"/api/sessions/{sid}/scores", headers=bearer(token)).json() == []


def test_scores_only_while_open(client: TestClient, make_session: SessionMaker) -> None:
    created = make_session(open_it=False, conditions=["start_30"], evaluators=[{"name": "A"}])
    sid, token = created["id"], created["invites"][0]["token"]
    trial = _trials(client, sid, token)[0]
    body = {"scores": [{"trial_id": trial["id"], "indicator": "jerk", "score": 4}]}
    draft = client.put(f"/api/sessions/{sid}/scores", json=body, headers=bearer(token))
    assert draft.status_code == 409 and "draft" in draft.json()["detail"]
    client.post(f"/api/sessions/{sid}/open", headers=ADMIN)
    assert (
        client.put(f"/api/sessions/{sid}/scores", json=body, headers=bearer(token)).status_code
        == 200
    )
    client.post(f"/api/sessions/{sid}/close", headers=ADMIN)
    closed = client.put(f"/api/sessions/{sid}/scores", json=body, headers=bearer(token))
    assert closed.status_code == 409 and "closed" in closed.json()["detail"]
    assert (
        client.put("/api/sessions/424242/scores", json=body, headers=bearer(token)).status_code
        == 403
    )


# --- auth -----------------------------------------------------------------------------------


ADMIN_ROUTES = [
    ("get", "/api/vehicles"),
    ("post", "/api/vehicles"),
    ("get", "/api/vehicles/fcv_midsize"),
    ("delete", "/api/vehicles/1"),
    ("get", "/api/sessions"),
    ("post", "/api/sessions"),
    ("get", "/api/sessions/{sid}"),
    ("delete", "/api/sessions/{sid}"),
    ("post", "/api/sessions/{sid}/open"),
    ("post", "/api/sessions/{sid}/close"),
    ("get", "/api/sessions/{sid}/progress"),
    ("get", "/api/sessions/{sid}/results"),
    ("post", "/api/sessions/{sid}/evaluators/1/invite"),
    ("get", "/api/runs"),
    ("post", "/api/runs"),
    ("get", "/api/runs/1"),
    ("get", "/api/runs/1/traces/start_30"),
]


def test_admin_routes_need_the_admin_token(client: TestClient, make_session: SessionMaker) -> None:
    created = make_session(conditions=["start_30"], evaluators=[{"name": "A"}])
    evaluator = bearer(created["invites"][0]["token"])
    for method, template in ADMIN_ROUTES:
        path = template.format(sid=created["id"])
        call = getattr(client, method)
        missing = call(path)
        assert missing.status_code == 401, (method, path)
        assert missing.headers["www-authenticate"] == "Bearer"
        assert "detail" in missing.json()
        assert call(path, headers=bearer("not-a-token")).status_code == 403, (method, path)
        assert call(path, headers=evaluator).status_code == 403, (method, path)
    assert client.get("/api/sessions", headers={"Authorization": "Basic abc"}).status_code == 401


def test_evaluator_routes_need_an_evaluator_token(
    client: TestClient, make_session: SessionMaker
) -> None:
    sid = make_session(conditions=["start_30"], evaluators=[{"name": "A"}])["id"]
    assert client.get("/api/me").status_code == 401
    assert client.get("/api/me", headers=bearer("nope")).status_code == 403
    assert client.get("/api/me", headers=ADMIN).status_code == 403
    body = {"scores": [{"trial_id": 1, "indicator": "jerk", "score": 4}]}
    assert client.put(f"/api/sessions/{sid}/scores", json=body).status_code == 401
    assert client.put(f"/api/sessions/{sid}/scores", json=body, headers=ADMIN).status_code == 403
    assert client.get(f"/api/sessions/{sid}/trials", headers=bearer("nope")).status_code == 403


def test_unknown_ids_are_404(client: TestClient) -> None:
    for path in (
        "/api/sessions/999",
        "/api/sessions/999/progress",
        "/api/sessions/999/results",
        "/api/sessions/999/trials",
        "/api/sessions/999/scores",
        "/api/vehicles/999",
        "/api/vehicles/nope",
        "/api/runs/999",
        "/api/runs/999/traces/start_30",
    ):
        response = client.get(path, headers=ADMIN)
        assert response.status_code == 404, path
        assert "999" in response.json()["detail"] or "nope" in response.json()["detail"]


# --- progress, results, exports, traces -----------------------------------------------------


def test_progress_results_and_csv_exports(client: TestClient, make_session: SessionMaker) -> None:
    created = make_session(
        conditions=["start_30", "tip_30_at_25"], evaluators=[{"name": "A"}, {"name": "B"}]
    )
    sid = created["id"]
    token_a, token_b = (i["token"] for i in created["invites"])
    _score_all(client, sid, token_a, 6)
    trial_b = next(t for t in _trials(client, sid, token_b) if t["condition"]["id"] == "start_30")
    body = {"scores": [{"trial_id": trial_b["id"], "indicator": "jerk", "score": 3}]}
    client.put(f"/api/sessions/{sid}/scores", json=body, headers=bearer(token_b))
    with app_state(client).session_factory() as db:
        trial = db.get_one(
            Trial,
            next(
                t["id"]
                for t in _trials(client, sid, token_b)
                if t["condition"]["id"] == "tip_30_at_25"
            ),
        )
        trial.finished_at = utcnow()
        db.commit()

    progress = client.get(f"/api/sessions/{sid}/progress", headers=ADMIN).json()
    assert [c["condition"] for c in progress["columns"]] == ["start_30", "tip_30_at_25"]
    assert progress["matrix"] == [["scored", "scored"], ["partial", "driven"]]
    assert (progress["scored_cells"], progress["total_cells"]) == (2, 4)
    assert client.get(f"/api/sessions/{sid}", headers=ADMIN).json()["scored_cells"] == 2

    results = client.get(f"/api/sessions/{sid}/results", headers=ADMIN).json()
    assert results["evaluators"] == 2 and results["confidence"] == 0.95 and not results["complete"]
    cells = {(c["condition"], c["indicator"]): c for c in results["cells"]}
    assert len(cells) == 4 + 2
    jerk = cells[("start_30", "jerk")]
    assert (jerk["n"], jerk["mean"], jerk["complete"]) == (2, 4.5, True)
    assert jerk["sd"] == pytest.approx(np.std([6, 3], ddof=1))
    assert jerk["ci_low"] < 4.5 < jerk["ci_high"]
    assert cells[("start_30", "pitch")]["n"] == 1 and cells[("start_30", "pitch")]["sd"] is None
    categories = {c["category"]: c for c in results["categories"]}
    assert categories["starting"]["mean"] == pytest.approx((4.5 + 6 + 6 + 6) / 4)
    assert categories["tip_in_tip_out"]["indicators"] == {"speed_response": 6.0, "jerk": 6.0}

    scores_csv = client.get(f"/api/sessions/{sid}/scores?format=csv", headers=ADMIN)
    assert scores_csv.headers["content-type"].startswith("text/csv")
    lines = scores_csv.text.strip().split("\n")
    assert lines[0].startswith("session_id,evaluator_id,evaluator,") and len(lines) == 1 + 7
    results_csv = client.get(f"/api/sessions/{sid}/results?format=csv", headers=ADMIN).text
    header, *rows = results_csv.strip().split("\n")
    assert header.split(",")[:3] == ["session_variant_id", "label", "variant"] and len(rows) == 6
    assert client.get(f"/api/sessions/{sid}/results?format=xml", headers=ADMIN).status_code == 422


def test_trial_trace_download(client: TestClient, make_session: SessionMaker) -> None:
    created = make_session(conditions=["start_30"], evaluators=[{"name": "A"}, {"name": "B"}])
    sid = created["id"]
    token_a, token_b = (i["token"] for i in created["invites"])
    trial = _trials(client, sid, token_a)[0]
    url = f"/api/sessions/{sid}/trials/{trial['id']}/trace"
    assert client.get(url, headers=bearer(token_a)).status_code == 404
    t = np.arange(0.0, 5.0, 0.01)
    _attach_trace(client, trial["id"], {"time_s": t, "speed_mps": 3.0 * t})
    trace = client.get(url + "?points=50", headers=bearer(token_a)).json()
    assert trace["samples"] == 500 and trace["points"] == 50
    assert trace["signals"]["speed_mps"][-1] == pytest.approx(3.0 * t[-1])
    assert client.get(url, headers=ADMIN).status_code == 200
    assert client.get(url, headers=bearer(token_b)).status_code == 403
    assert client.get(url + "?points=1", headers=ADMIN).status_code == 422
    assert client.get(f"/api/sessions/{sid}/trials/99999/trace", headers=ADMIN).status_code == 404
    assert _trials(client, sid, token_a)[0]["has_trace"]


def test_drive_package_hook_gets_the_app_with_its_state(
    settings: Settings, monkeypatch: pytest.MonkeyPatch
) -> None:
    seen = {}

    def register(app: FastAPI) -> None:
        seen["state"] = (app.state.session_factory, app.state.trace_store, app.state.settings)

        @app.get("/ws-probe")
        def probe() -> dict[str, str]:
            return {"drive": "registered"}

    monkeypatch.setattr(drive, "register", register)
    with TestClient(create_app(settings)) as client:
        assert client.get("/ws-probe").json() == {"drive": "registered"}
    assert seen["state"][2] is settings


def test_drive_results_on_a_trial_are_shown_to_the_admin_only(
    client: TestClient, make_session: SessionMaker
) -> None:
    created = make_session(conditions=["start_30"], evaluators=[{"name": "A"}])
    sid, token = created["id"], created["invites"][0]["token"]
    trial_id = _trials(client, sid, token)[0]["id"]
    with app_state(client).session_factory() as db:
        trial = db.get_one(Trial, trial_id)
        trial.started_at = utcnow()
        trial.finished_at = utcnow()
        trial.metrics = {"peak_jerk_mps3": 4.2}
        trial.lateness = {"max_s": 0.002, "p99_s": 0.001, "missed": 0}
        db.commit()
    own = _trials(client, sid, token)[0]
    assert own["metrics"] is None and own["lateness"]["missed"] == 0
    assert own["finished_at"] is not None
    admin = client.get(f"/api/sessions/{sid}/trials", headers=ADMIN).json()[0]
    assert admin["metrics"] == {"peak_jerk_mps3": 4.2}


def test_malformed_json_names_the_body_and_the_position(client: TestClient) -> None:
    response = client.post(
        "/api/vehicles",
        content=b'{"name": "x", preset}',
        headers={**ADMIN, "Content-Type": "application/json"},
    )
    assert response.status_code == 422
    error = response.json()["errors"][0]
    assert error["field"] == "body"
    assert "not valid JSON at character" in error["message"]
    assert client.get("/api/health").status_code == 200  # the server carries on
