"""How a session's kind combines with the other settings: a reference vehicle (rating sessions
only, driven first in every condition of every round), replicates and cue profiles (every
kind); a scored reference is left out of the panel performance."""

from __future__ import annotations

from collections import Counter
from itertools import groupby
from typing import Any

import pytest
from fastapi.testclient import TestClient

from . import conftest as fixtures
from .conftest import ADMIN, SessionMaker, bearer

client = fixtures.shared_client
"""One app per database for the whole module: its tests only add sessions of their own."""

REFERENCE = "conventional_midsize"
CONDITIONS = ["start_30", "tip_30_at_25"]
TWO = ["fcv_midsize", "conventional_midsize"]
TIP = ["tip_30_at_25"]
STAIRCASE = {
    "kind": "staircase",
    "variants": ["fcv_midsize"],
    "conditions": ["tip_30_at_25"],
    "attribute": "jerk",
    "staircase": {
        "parameter": "vcu.antijerk_time_constant_s",
        "standard": 0.04,
        "comparison": 0.24,
        "more": "standard",
    },
}
KINDS: dict[str, dict[str, Any]] = {
    "triangle": {"kind": "triangle", "variants": TWO, "conditions": TIP},
    "duo_trio": {"kind": "duo_trio", "variants": TWO, "conditions": TIP},
    "paired": {"kind": "paired", "variants": TWO, "conditions": TIP, "attribute": "jerk"},
    "staircase": STAIRCASE,
}


@pytest.fixture(scope="module")
def variant(module_client: TestClient) -> int:
    """A stored variant: a vehicle none of :data:`KINDS` compares, to be their reference."""
    created = module_client.post(
        "/api/vehicles",
        json={"name": "slow anti-jerk", "preset": "fcv_midsize", "overrides": {}},
        headers=ADMIN,
    )
    assert created.status_code == 201, created.text
    return int(created.json()["id"])


def _post(client: TestClient, body: dict[str, Any]) -> Any:
    return client.post("/api/sessions", json={"name": "rules", **body}, headers=ADMIN)


def test_a_replicated_session_drives_the_reference_first_in_every_round(
    client: TestClient, make_session: SessionMaker, variant: int
) -> None:
    created = make_session(
        variants=["fcv_midsize", variant],
        conditions=CONDITIONS,
        evaluators=[{"name": "A"}, {"name": "B"}],
        replicates=2,
        reference=REFERENCE,
        score_reference=True,
    )
    sid, reference_id = created["id"], created["reference"]["id"]
    admin = client.get(f"/api/sessions/{sid}/trials", headers=ADMIN).json()
    assert Counter((t["session_variant_id"] == reference_id, t["replicate"]) for t in admin) == {
        (True, 1): 2 * 2,
        (True, 2): 2 * 2,
        (False, 1): 2 * 2 * 2,
        (False, 2): 2 * 2 * 2,
    }
    token = created["invites"][0]["token"]
    mine = client.get(f"/api/sessions/{sid}/trials", headers=bearer(token)).json()
    blocks = [list(g) for _, g in groupby(mine, key=lambda t: t["condition"]["id"])]
    # a block per condition and round, each opened by the reference: 2 conditions x 2 rounds
    assert len(blocks) == len(CONDITIONS) * 2
    for block in blocks:
        assert block[0]["vehicle_label"] == "Reference" and block[0]["vehicle_name"] == REFERENCE
        assert [t["reference"] for t in block] == [True, False, False]
    progress = client.get(f"/api/sessions/{sid}/progress", headers=ADMIN).json()
    columns = Counter((c["reference"], c["replicate"]) for c in progress["columns"])
    assert columns == {(True, 1): 2, (True, 2): 2, (False, 1): 4, (False, 2): 4}
    assert all(c["scored"] for c in progress["columns"])  # score_reference: all counted

    # the evaluator scores the reference's two replicates of start_30: its cell is their mean
    first_condition = [t for t in mine if t["reference"] and t["condition"]["id"] == "start_30"]
    scores = [
        {"trial_id": t["id"], "indicator": "jerk", "score": value}
        for t, value in zip(first_condition, (2, 6), strict=True)
    ]
    put = client.put(f"/api/sessions/{sid}/scores", json={"scores": scores}, headers=bearer(token))
    assert put.status_code == 200, put.text
    cells = client.get(f"/api/sessions/{sid}/results", headers=ADMIN).json()["cells"]
    cell = next(
        c
        for c in cells
        if (c["session_variant_id"], c["condition"], c["indicator"])
        == (reference_id, "start_30", "jerk")
    )
    assert cell["n"] == 1 and cell["mean"] == pytest.approx(4.0)
    # the panel performance analyses the compared vehicles only: the reference's scores are not
    panel = client.get(f"/api/sessions/{sid}/panel", headers=ADMIN)
    assert panel.status_code == 200, panel.text
    assert panel.json()["n_scores"] == 0 and "Reference" not in panel.json()["vehicles"]


def test_one_vehicle_in_one_condition_is_replicable_with_a_reference(
    client: TestClient, make_session: SessionMaker
) -> None:
    body = {"variants": ["fcv_midsize"], "conditions": ["start_30"], "replicates": 2}
    assert _post(client, body).json()["errors"][0]["field"] == "replicates"
    created = make_session(reference=REFERENCE, evaluators=[{"name": "A"}], **body)
    trials = client.get(f"/api/sessions/{created['id']}/trials", headers=ADMIN).json()
    assert [(t["reference"], t["replicate"]) for t in trials] == [
        (True, 1),
        (False, 1),
        (True, 2),
        (False, 2),
    ]


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_a_session_of_sets_takes_no_reference(client: TestClient, kind: str, variant: int) -> None:
    for extra in ({"reference": variant}, {"reference": variant, "score_reference": True}):
        refused = _post(client, {**KINDS[kind], **extra})
        assert refused.status_code == 422, refused.text
        errors = refused.json()["errors"]
        assert [e["field"] for e in errors] == ["reference"]
        assert f"a {kind} session has no reference vehicle" in errors[0]["message"]
        assert "only a rating session" in errors[0]["message"]
    alone = _post(client, {**KINDS[kind], "score_reference": True})
    assert alone.status_code == 422 and alone.json()["errors"][0]["field"] == "score_reference"


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_a_cue_profile_applies_to_every_kind(client: TestClient, kind: str) -> None:
    created = _post(client, {**KINDS[kind], "cues": {"visual": {"surge_gain": 1.5}}})
    assert created.status_code == 201, created.text
    sid = created.json()["id"]
    assert created.json()["cues"]["visual"]["surge_gain"] == 1.5
    changed = client.put(
        f"/api/sessions/{sid}/cues", json={"cues": {"sound": {"enabled": False}}}, headers=ADMIN
    )
    assert changed.status_code == 200, changed.text
    shown = client.get(f"/api/sessions/{sid}", headers=ADMIN).json()
    assert shown["kind"] == kind and shown["cues"]["sound"]["enabled"] is False
    assert shown["cues"]["visual"]["surge_gain"] == 1.0  # the new profile, with its defaults
