"""Replicates: every trial driven and scored r times (1–3), spread through the order."""

from __future__ import annotations

import itertools
from collections import Counter

import pytest
from fastapi.testclient import TestClient

from backend.ordering import replicated_order, trial_order, williams_rows

from . import conftest as fixtures
from .conftest import ADMIN, SessionMaker, bearer

client = fixtures.shared_client
"""One app per database for the whole module: its tests only add sessions of their own."""

CONDITIONS = ["start_30", "start_50", "tip_30_at_25", "cruise_30"]


def _trials(client: TestClient, session_id: int, token: str) -> list[dict]:
    got = client.get(f"/api/sessions/{session_id}/trials", headers=bearer(token))
    assert got.status_code == 200, got.text
    return got.json()


@pytest.mark.parametrize(
    ("n_variants", "conditions", "replicates"),
    [
        (2, CONDITIONS, 3),
        (2, CONDITIONS, 2),
        (1, CONDITIONS[:2], 3),  # single trials per condition: a round boundary may repeat
        (2, CONDITIONS[:1], 3),  # one condition: only the Latin-square rows can differ
        (3, CONDITIONS[:3], 2),
        (2, [f"c{i}" for i in range(37)], 3),
    ],
)
def test_replicates_are_never_back_to_back_for_any_evaluator(
    n_variants: int, conditions: list[str], replicates: int
) -> None:
    for seed in range(40):
        for evaluator in range(8):
            order = replicated_order(seed, evaluator, n_variants, conditions, replicates)
            cells = [(v, c) for v, c, _ in order]
            # complete: every variant × condition exactly `replicates` times, numbered 1..r
            assert Counter(cells) == {
                cell: replicates for cell in itertools.product(range(n_variants), conditions)
            }
            for cell in set(cells):
                numbers = [r for v, c, r in order if (v, c) == cell]
                assert numbers == list(range(1, replicates + 1))
            # never back to back
            assert all(a != b for a, b in itertools.pairwise(cells)), (seed, evaluator, order)


def test_the_first_round_is_the_unreplicated_order() -> None:
    for evaluator in range(6):
        order = replicated_order(11, evaluator, 2, CONDITIONS, 3)
        first = [(v, c) for v, c, r in order if r == 1]
        assert first == trial_order(11, evaluator, 2, CONDITIONS)
        # each round is complete before the next begins: replicates lie a round apart
        rounds = [r for _, _, r in order]
        assert rounds == sorted(rounds)


def test_every_round_is_counterbalanced_over_the_panel() -> None:
    rows = len(williams_rows(2))
    panel = [replicated_order(5, e, 2, CONDITIONS, 3) for e in range(4 * rows)]
    for replicate, condition in itertools.product((1, 2, 3), CONDITIONS):
        firsts = Counter(
            next(v for v, c, r in order if c == condition and r == replicate) for order in panel
        )
        assert firsts == {0: 4, 1: 4}, (replicate, condition)


def test_one_trial_cannot_be_replicated() -> None:
    with pytest.raises(ValueError, match="follow each other"):
        replicated_order(1, 0, 1, ["start_30"], 2)
    assert replicated_order(1, 0, 1, ["start_30"], 1) == [(0, "start_30", 1)]


@pytest.mark.parametrize("value", [0, 4, 5, 2.5, "2", True, None])
def test_replicates_outside_one_to_three_are_refused_naming_the_field(
    client: TestClient, value: object
) -> None:
    body = {"name": "s", "variants": ["fcv_midsize"], "conditions": CONDITIONS[:2]}
    response = client.post("/api/sessions", json={**body, "replicates": value}, headers=ADMIN)
    assert response.status_code == 422, response.text
    fields = {e["field"]: e["message"] for e in response.json()["errors"]}
    assert list(fields) == ["replicates"]
    assert "from 1 to 3" in fields["replicates"]


def test_replicating_a_single_trial_is_refused(client: TestClient) -> None:
    body = {"name": "s", "variants": ["fcv_midsize"], "conditions": ["start_30"], "replicates": 2}
    response = client.post("/api/sessions", json=body, headers=ADMIN)
    assert response.status_code == 422
    assert response.json()["errors"][0]["field"] == "replicates"
    assert "back to back" in response.json()["detail"]


def test_a_replicated_session_has_its_trials_scores_progress_and_results(
    client: TestClient, make_session: SessionMaker
) -> None:
    created = make_session(
        variants=["fcv_midsize", "conventional_midsize"],
        conditions=CONDITIONS[:2],
        evaluators=[{"name": "A"}, {"name": "B"}],
        replicates=3,
    )
    sid = created["id"]
    assert created["replicates"] == 3 and created["total_cells"] == 2 * 2 * 2 * 3
    admin_trials = client.get(f"/api/sessions/{sid}/trials", headers=ADMIN).json()
    assert Counter(t["replicate"] for t in admin_trials) == {1: 8, 2: 8, 3: 8}

    token = created["invites"][0]["token"]
    mine = _trials(client, sid, token)
    # evaluators see separate trials: no replicate number, nothing else telling them apart
    assert len(mine) == 12 and all(t["replicate"] is None for t in mine)
    by_cell: dict[tuple[int, str], list[dict]] = {}
    for trial in mine:
        by_cell.setdefault((trial["session_variant_id"], trial["condition"]["id"]), []).append(
            trial
        )
    assert all(len(v) == 3 for v in by_cell.values())
    for trials in by_cell.values():
        shown = [{k: v for k, v in t.items() if k not in ("id", "position")} for t in trials]
        assert shown[0] == shown[1] == shown[2]

    # the first evaluator scores jerk 2, 3, 7 on one cell's replicates: the cell counts 4
    jerk_cell = next(cell for cell in by_cell if cell[1] == "start_30")
    scores = [
        {"trial_id": t["id"], "indicator": "jerk", "score": value}
        for t, value in zip(by_cell[jerk_cell], (2, 3, 7), strict=True)
    ]
    put = client.put(f"/api/sessions/{sid}/scores", json={"scores": scores}, headers=bearer(token))
    assert put.status_code == 200, put.text
    assert all(s["replicate"] is None for s in put.json())
    listed = client.get(f"/api/sessions/{sid}/scores", headers=ADMIN).json()
    assert sorted(s["replicate"] for s in listed) == [1, 2, 3]
    csv_text = client.get(f"/api/sessions/{sid}/scores?format=csv", headers=ADMIN).text
    assert ",replicate," in csv_text.splitlines()[0]
    own_csv = client.get(f"/api/sessions/{sid}/scores?format=csv", headers=bearer(token)).text
    assert all(line.split(",")[7] == "" for line in own_csv.splitlines()[1:])

    results = client.get(f"/api/sessions/{sid}/results", headers=ADMIN).json()
    cell = next(
        c
        for c in results["cells"]
        if (c["session_variant_id"], c["condition"], c["indicator"]) == (*jerk_cell, "jerk")
    )
    assert cell["n"] == 1 and cell["mean"] == pytest.approx(4.0)

    progress = client.get(f"/api/sessions/{sid}/progress", headers=ADMIN).json()
    assert len(progress["columns"]) == 2 * 2 * 3
    assert Counter(c["replicate"] for c in progress["columns"]) == {1: 4, 2: 4, 3: 4}
    states = Counter(progress["matrix"][0])
    assert states["partial"] == 3 and states["pending"] == 9


@pytest.mark.parametrize(
    ("n_variants", "conditions", "replicates"),
    [
        (2, CONDITIONS, 3),
        (3, CONDITIONS[:2], 2),
        (1, CONDITIONS[:2], 3),
        (2, CONDITIONS[:1], 3),  # one condition: the reference separates the rounds
        (1, CONDITIONS[:1], 2),  # one vehicle in one condition: replicable with a reference
    ],
)
def test_with_a_reference_every_round_starts_each_condition_with_it(
    n_variants: int, conditions: list[str], replicates: int
) -> None:
    reference = n_variants  # the reference's variant index
    for seed in range(30):
        for evaluator in range(6):
            order = replicated_order(seed, evaluator, n_variants, conditions, replicates, True)
            blocks = [
                (key, [v for v, _, _ in group])
                for key, group in itertools.groupby(order, key=lambda t: (t[1], t[2]))
            ]
            # each condition once per round, the reference first, then every vehicle once
            assert sorted(key for key, _ in blocks) == sorted(
                itertools.product(conditions, range(1, replicates + 1))
            )
            for _, vehicles in blocks:
                assert vehicles[0] == reference and sorted(vehicles[1:]) == list(range(n_variants))
            cells = [(v, c) for v, c, _ in order]
            assert all(a != b for a, b in itertools.pairwise(cells)), (seed, evaluator, order)
            if len(conditions) > 1:  # the compared vehicles keep their order without it
                plain = replicated_order(seed, evaluator, n_variants, conditions, replicates)
                assert [t for t in order if t[0] != reference] == plain
    assert trial_order(3, 1, 2, CONDITIONS, True) == [
        (v, c) for v, c, r in replicated_order(3, 1, 2, CONDITIONS, 1, True)
    ]
