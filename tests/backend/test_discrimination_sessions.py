"""Difference-test sessions (triangle, duo–trio, paired comparison) through the API: the
counterbalanced, blinded design, the answers and their rules, the result against scipy's exact
binomial test, and the designs refused."""

from __future__ import annotations

from collections import Counter
from typing import Any

import pytest
from fastapi.testclient import TestClient
from scipy import stats as sps

from backend.panel.discrimination import (
    TRIANGLE_ORDERS,
    d_prime_from_proportion,
    trials_for_power,
)

from . import conftest as fixtures
from .conftest import ADMIN, SessionMaker, bearer

client = fixtures.shared_client
"""One app per database for the whole module: its tests only add sessions of their own."""

VEHICLES = ["fcv_midsize", "conventional_midsize"]
SHORT = "tip_30_at_25"  # a short condition


def _panel(n: int) -> list[dict[str, str]]:
    return [{"name": f"Taster {i + 1}"} for i in range(n)]


def _sets(client: TestClient, session_id: int, headers: dict[str, str]) -> list[dict[str, Any]]:
    got = client.get(f"/api/sessions/{session_id}/sets", headers=headers)
    assert got.status_code == 200, got.text
    return got.json()


def _answer(client: TestClient, session_id: int, set_id: int, token: str, drive: int) -> Any:
    return client.post(
        f"/api/sessions/{session_id}/sets/{set_id}/answer",
        json={"drive": drive},
        headers=bearer(token),
    )


def test_a_triangle_session_end_to_end(client: TestClient, make_session: SessionMaker) -> None:
    created = make_session(
        kind="triangle", variants=VEHICLES, conditions=[SHORT], evaluators=_panel(6)
    )
    sid = created["id"]
    assert created["kind"] == "triangle" and created["total_cells"] == 6 * 3
    admin_sets = _sets(client, sid, ADMIN)
    assert len(admin_sets) == 6
    # the six orders of ISO 4120 once each over six evaluators; the right drive is the odd one
    assert sorted(s["order"] for s in admin_sets) == sorted(TRIANGLE_ORDERS)
    labels = {v["id"]: v["label"] for v in created["variants"]}
    first, second = (v["label"] for v in created["variants"])
    for s in admin_sets:
        letters = s["order"]
        odd = next(i for i, c in enumerate(letters) if letters.count(c) == 1)
        assert s["correct"] == odd + 1
        assert [d["vehicle_label"] for d in s["drives"]] == [
            first if c == "A" else second for c in letters
        ]
        assert [d["drive"] for d in s["drives"]] == [1, 2, 3]
    assert len(labels) == 2

    answers = {}
    for k, invite in enumerate(created["invites"]):
        token = invite["token"]
        trials = client.get(f"/api/sessions/{sid}/trials", headers=bearer(token)).json()
        # blinded: three drives named by their number only, nothing telling the vehicles apart
        assert [t["vehicle_label"] for t in trials] == ["Drive 1", "Drive 2", "Drive 3"]
        assert all(t["vehicle_name"] is None and t["condition"]["id"] == SHORT for t in trials)
        assert len({t["set_id"] for t in trials}) == 1 and [t["slot"] for t in trials] == [0, 1, 2]
        (mine,) = _sets(client, sid, bearer(token))
        assert mine["question"].endswith("Which drive was different?")
        assert mine["choices"] == [1, 2, 3] and mine["ready"] and mine["answer"] is None
        assert mine["order"] is None and mine["correct"] is None and mine["is_correct"] is None
        assert all(d["vehicle_label"] is None for d in mine["drives"])
        right = next(s for s in admin_sets if s["id"] == mine["id"])["correct"]
        drive = right if k < 5 else right % 3 + 1  # five right, one wrong
        answered = _answer(client, sid, mine["id"], token, drive)
        assert answered.status_code == 200, answered.text
        assert answered.json()["answer"] == drive and answered.json()["correct"] is None
        answers[mine["id"]] = drive
        again = _answer(client, sid, mine["id"], token, drive)
        assert again.status_code == 409 and "final" in again.json()["detail"]
        done = client.get(f"/api/sessions/{sid}/trials", headers=bearer(token)).json()
        assert all(t["complete"] for t in done)

    result = client.get(f"/api/sessions/{sid}/discrimination", headers=ADMIN)
    assert result.status_code == 200, result.text
    body = result.json()
    assert body["protocol"] == "triangle" and body["chance"] == pytest.approx(1 / 3)
    (row,) = body["conditions"]
    assert (row["condition"], row["answered"], row["correct"]) == (SHORT, 6, 5)
    expected_p = sps.binomtest(5, 6, 1 / 3, alternative="greater").pvalue
    assert row["p_value"] == pytest.approx(expected_p, rel=1e-12)
    assert row["significant"] is bool(expected_p <= 0.05)
    assert row["d_prime"] == pytest.approx(d_prime_from_proportion(5 / 6, "triangle"))
    low, high = sps.binomtest(5, 6).proportion_ci(method="exact")
    assert row["proportion_ci"] == pytest.approx([low, high])
    assert row["d_prime_ci"][0] == pytest.approx(d_prime_from_proportion(low, "triangle"))
    needed = trials_for_power(row["d_prime"], "triangle", 0.8, 0.05).n
    assert row["evaluators_for_power"] == needed
    assert sum(row["orders"].values()) == 6
    assert body["overall"]["correct"] == 5 and body["overall"]["answered"] == 6
    # a chosen d′ and power for the sample size
    chosen = client.get(
        f"/api/sessions/{sid}/discrimination?d_prime=1.5&power=0.9", headers=ADMIN
    ).json()
    assert chosen["overall"]["evaluators_for_power"] == trials_for_power(1.5, "triangle", 0.9).n

    progress = client.get(f"/api/sessions/{sid}/progress", headers=ADMIN).json()
    assert [c["condition"] for c in progress["columns"]] == [SHORT]
    assert all(row == ["scored"] for row in progress["matrix"])
    session = client.get(f"/api/sessions/{sid}", headers=ADMIN).json()
    assert session["scored_cells"] == 18


def test_answers_follow_the_rules(client: TestClient, make_session: SessionMaker) -> None:
    created = make_session(
        kind="duo_trio",
        variants=VEHICLES,
        conditions=[SHORT],
        evaluators=_panel(2),
        allow_scoring_without_drive=False,
    )
    sid = created["id"]
    one, two = (i["token"] for i in created["invites"])
    (mine,) = _sets(client, sid, bearer(one))
    (theirs,) = _sets(client, sid, bearer(two))
    assert mine["choices"] == [2, 3] and "reference" in mine["question"]
    assert not mine["ready"]  # nothing driven yet
    undriven = _answer(client, sid, mine["id"], one, 2)
    assert undriven.status_code == 409 and "not driven yet" in undriven.json()["detail"]
    other = _answer(client, sid, theirs["id"], one, 2)
    assert other.status_code == 403
    for drive in (0, 4, "2"):
        bad = _answer(client, sid, mine["id"], one, drive)  # type: ignore[arg-type]
        assert bad.status_code == 422 and bad.json()["errors"][0]["field"] == "drive"
    admin = client.post(
        f"/api/sessions/{sid}/sets/{mine['id']}/answer", json={"drive": 2}, headers=ADMIN
    )
    assert admin.status_code == 403
    missing = _answer(client, sid, 999_999, one, 2)
    assert missing.status_code == 404

    trial_id = mine["drives"][0]["trial_id"]
    scored = client.put(
        f"/api/sessions/{sid}/scores",
        json={"scores": [{"trial_id": trial_id, "indicator": "jerk", "score": 4}]},
        headers=bearer(one),
    )
    assert scored.status_code == 409 and "answer the set" in scored.json()["detail"]


def test_duo_trio_reference_drive_is_not_an_answer(
    client: TestClient, make_session: SessionMaker
) -> None:
    created = make_session(
        kind="duo_trio", variants=VEHICLES, conditions=[SHORT], evaluators=_panel(4)
    )
    sid = created["id"]
    admin_sets = _sets(client, sid, ADMIN)
    assert sorted(s["order"] for s in admin_sets) == ["AAB", "ABA", "BAB", "BBA"]
    for s in admin_sets:  # the right drive is the one matching the reference (drive 1)
        assert s["order"][s["correct"] - 1] == s["order"][0] and s["correct"] in (2, 3)
    token = created["invites"][0]["token"]
    (mine,) = _sets(client, sid, bearer(token))
    refused = _answer(client, sid, mine["id"], token, 1)
    assert refused.status_code == 422 and "drive 2 or 3" in refused.json()["detail"]


def test_a_paired_comparison_counts_the_vehicle_chosen(
    client: TestClient, make_session: SessionMaker
) -> None:
    created = make_session(
        kind="paired",
        attribute="jerk",
        variants=VEHICLES,
        conditions=[SHORT, "tip_50_at_25"],
        evaluators=_panel(4),
        replicates=2,
    )
    sid = created["id"]
    assert created["attribute"] == "jerk"
    admin_sets = _sets(client, sid, ADMIN)
    assert len(admin_sets) == 4 * 2 * 2
    per_cell = Counter((s["condition"], s["replicate"], s["order"]) for s in admin_sets)
    assert set(per_cell.values()) == {2}  # AB and BA twice each per condition and replicate
    second = created["variants"][1]["label"]
    by_id = {s["id"]: s for s in admin_sets}
    for invite in created["invites"]:
        mine = _sets(client, sid, bearer(invite["token"]))
        assert mine[0]["question"] == "Which of the two drives had more jerk?"
        assert [s["position"] for s in mine] == [0, 1, 2, 3]
        for s in mine:  # always choose drive 1
            assert _answer(client, sid, s["id"], invite["token"], 1).status_code == 200
    body = client.get(f"/api/sessions/{sid}/discrimination", headers=ADMIN).json()
    assert body["protocol"] == "two_afc" and body["expected_more"] == second
    overall = body["overall"]
    picked_second = sum(1 for s in by_id.values() if s["order"][0] == "B")
    assert overall["correct"] == picked_second and overall["answered"] == 16
    assert overall["chosen"][second] == picked_second
    expected = sps.binomtest(picked_second, 16, 0.5, alternative="greater").pvalue
    assert overall["p_value"] == pytest.approx(expected)
    assert any("not independent" in n for n in body["notes"])


def test_a_rating_session_has_no_difference_test_and_a_test_no_panel(
    client: TestClient, make_session: SessionMaker
) -> None:
    rating = make_session(conditions=[SHORT])
    refused = client.get(f"/api/sessions/{rating['id']}/discrimination", headers=ADMIN)
    assert refused.status_code == 409
    assert _sets(client, rating["id"], ADMIN) == []
    triangle = make_session(kind="triangle", variants=VEHICLES, conditions=[SHORT])
    panel = client.get(f"/api/sessions/{triangle['id']}/panel", headers=ADMIN)
    assert panel.status_code == 409 and "triangle" in panel.json()["detail"]


@pytest.mark.parametrize(
    ("body", "field", "words"),
    [
        ({"kind": "triangle", "variants": ["fcv_midsize"]}, "variants", "exactly two"),
        (
            {"kind": "triangle", "variants": [*VEHICLES, "slowest"]},
            "variants[2]",
            "unknown vehicle",
        ),
        ({"kind": "duo_trio", "variants": ["fcv_midsize"]}, "variants", "got 1"),
        ({"kind": "triangle", "conditions": None}, "conditions", "choose the conditions"),
        ({"kind": "triangle", "blinded": False}, "blinded", "blind"),
        ({"kind": "paired"}, "attribute", "more of an indicator"),
        ({"kind": "paired", "attribute": "shrugging"}, "attribute", "not an indicator"),
        ({"kind": "triangle", "attribute": "jerk"}, "attribute", "leave it out"),
        ({"kind": "rating", "attribute": "jerk"}, "attribute", "only a paired comparison"),
        ({"kind": "tetrad"}, "kind", "triangle"),
        ({"kind": "triangle", "replicates": 5}, "replicates", "from 1 to 3"),
    ],
)
def test_bad_designs_are_refused_naming_the_field(
    client: TestClient, body: dict[str, Any], field: str, words: str
) -> None:
    request = {"name": "test", "variants": VEHICLES, "conditions": [SHORT], **body}
    if request["conditions"] is None:
        del request["conditions"]
    response = client.post("/api/sessions", json=request, headers=ADMIN)
    assert response.status_code == 422, response.text
    error = response.json()["errors"][0]
    assert error["field"] == field and words in error["message"], error
