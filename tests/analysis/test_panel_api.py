"""GET /api/sessions/{id}/panel: PanelCheck's analyses of a seeded session with replicates,
checked against independent computations on the scores the seed gave (scipy's one-way
ANOVA, numpy, statsmodels' two-way OLS ANOVA), the flags of the planted evaluators, the CSV,
and the results with and without the flagged evaluators."""

from __future__ import annotations

import csv
import io
import itertools
from collections import defaultdict

import numpy as np
import pandas as pd
import pytest
import statsmodels.formula.api as smf
from fastapi.testclient import TestClient
from scipy import stats as sps
from statsmodels.stats.anova import anova_lm

from tests.analysis import seed
from tests.backend import conftest as backend_fixtures
from tests.backend.conftest import ADMIN

module_client = backend_fixtures.module_client
client = backend_fixtures.shared_client
"""One app per database for the module: the tests share one seeded session (a test that
changes a score puts it back) and add their own sessions besides."""

CONDITIONS = ["start_30", "start_50", "start_80", "cruise_30", "cruise_50", "tip_30_at_25"]
RATERS = 8


@pytest.fixture(scope="module")
def replicated(module_client: TestClient) -> tuple[seed.Seeded, dict]:
    session = seed.create_session(module_client, ADMIN, RATERS, CONDITIONS, replicates=3)
    return session, seed.submit_replicated_scores(module_client, session, ADMIN)


def _panel(client: TestClient, session_id: int, **params: str) -> dict:
    got = client.get(f"/api/sessions/{session_id}/panel", params=params, headers=ADMIN)
    assert got.status_code == 200, got.text
    return got.json()


def _groups(given: dict, rater: int, indicator: str) -> dict[tuple[int, str], list[int]]:
    groups: dict[tuple[int, str], list[int]] = defaultdict(list)
    for (r, variant, condition, ind, _), value in sorted(given.items()):
        if r == rater and ind == indicator:
            groups[(variant, condition)].append(value)
    return groups


def test_per_evaluator_statistics_match_scipy_and_numpy(
    client: TestClient, replicated: tuple[seed.Seeded, dict]
) -> None:
    session, given = replicated
    out = _panel(client, session.session_id)
    assert out["replicates"] == 3 and out["n_scores"] == len(given)
    assert out["conditions"] == CONDITIONS and out["session_name"]
    assert out["indicators"] == sorted({k[3] for k in given})
    assert len(out["products"]) == 2 * len(CONDITIONS)
    rows = {(s["evaluator_id"], s["indicator"]): s for s in out["evaluator_stats"]}
    assert len(rows) == RATERS * len(out["indicators"])
    checked = 0
    for rater, indicator in itertools.product(range(RATERS), out["indicators"]):
        row = rows[(session.evaluator_ids[rater], indicator)]
        groups = _groups(given, rater, indicator)
        values = list(groups.values())
        assert row["n_products"] == len(groups) and row["n_scores"] == sum(map(len, values))
        assert row["name"] == f"Rater {rater + 1}"
        within = sum(float(np.sum((np.array(g) - np.mean(g)) ** 2)) for g in values)
        df_within = sum(len(g) - 1 for g in values)
        assert row["df_within"] == df_within and row["df_between"] == len(groups) - 1
        assert row["mse"] == pytest.approx(within / df_within, abs=1e-12)
        means = [float(np.mean(g)) for g in values]
        assert row["range"] == pytest.approx(max(means) - min(means))
        assert row["mean"] == pytest.approx(np.mean([v for g in values for v in g]))
        if within > 0:
            f, p = sps.f_oneway(*values)
            assert row["f"] == pytest.approx(f, rel=1e-9)
            assert row["p"] == pytest.approx(p, rel=1e-7, abs=1e-15)
            critical = sps.f.ppf(0.95, len(groups) - 1, df_within)
            assert row["f_critical_05"] == pytest.approx(critical, rel=1e-9)
            checked += 1
    assert checked > RATERS * 3


def test_agreement_and_the_panel_anova_match_independent_computations(
    client: TestClient, replicated: tuple[seed.Seeded, dict]
) -> None:
    session, given = replicated
    out = _panel(client, session.session_id)
    indicator = "jerk"  # scored in starting and tip-in conditions: 8 products
    frame = pd.DataFrame(
        [
            {"rater": r, "product": f"{v}|{c}", "score": float(value)}
            for (r, v, c, ind, _), value in given.items()
            if ind == indicator
        ]
    )
    means = frame.groupby(["product", "rater"])["score"].mean().unstack()
    for rater in range(RATERS):
        others = means.drop(columns=rater).mean(axis=1)
        expected = float(np.corrcoef(means[rater], others)[0, 1])
        row = next(
            s
            for s in out["evaluator_stats"]
            if s["evaluator_id"] == session.evaluator_ids[rater] and s["indicator"] == indicator
        )
        assert row["agreement"] == pytest.approx(expected, rel=1e-9)
    ols = smf.ols("score ~ C(product) * C(rater)", data=frame).fit()
    table = anova_lm(ols)
    ms = table["sum_sq"] / table["df"]
    anova = next(a for a in out["anova"] if a["indicator"] == indicator)
    assert anova["method"] == "ems" and anova["balanced"] and anova["n_replicates"] == 3
    assert anova["n_products"] == 8 and anova["n_evaluators"] == RATERS
    interaction = ms["C(product):C(rater)"]
    assert anova["product_f"] == pytest.approx(ms["C(product)"] / interaction, rel=1e-9)
    df_p, df_pe = table["df"]["C(product)"], table["df"]["C(product):C(rater)"]
    p_product = sps.f.sf(ms["C(product)"] / interaction, df_p, df_pe)
    assert anova["product_p"] == pytest.approx(p_product, rel=1e-6, abs=1e-15)
    assert anova["disagreement_f"] == pytest.approx(interaction / ms["Residual"], rel=1e-9)
    sources = [r["source"] for r in anova["rows"]]
    assert sources == ["product", "evaluator", "product:evaluator", "error"]
    profile = next(p for p in out["profiles"] if p["indicator"] == indicator)
    panel_means = means.mean(axis=1)
    assert profile["panel_mean"] == pytest.approx(sorted(panel_means), rel=1e-12)


def test_the_planted_evaluators_are_flagged_in_plain_words(
    client: TestClient, replicated: tuple[seed.Seeded, dict]
) -> None:
    session, _ = replicated
    out = _panel(client, session.session_id)
    reverse, noisy = session.evaluator_ids[7], session.evaluator_ids[6]
    kinds = {(f["evaluator_id"], f["kind"]) for f in out["flags"]}
    assert (reverse, "agreement") in kinds
    assert (noisy, "repeatability") in kinds
    flagged = {f["evaluator_id"] for f in out["flags"]}
    assert flagged <= {reverse, noisy}
    text = next(f["text"] for f in out["flags"] if f["evaluator_id"] == reverse)
    assert text.startswith("Rater 8 does not agree with the rest of the panel: correlation")
    by_id = {e["evaluator_id"]: e for e in out["evaluators"]}
    assert "agreement" in by_id[reverse]["flags"] and by_id[session.evaluator_ids[0]]["flags"] == []
    without = out["without_flagged"]
    assert sorted(without["excluded"]) == sorted(flagged)
    assert len(without["kept"]) == RATERS - len(flagged)
    assert {t["indicator"] for t in without["product_tests"]} == set(out["indicators"])
    # a stricter rule flags more, a looser one nobody on agreement
    loose = _panel(client, session.session_id, min_agreement="-1")
    assert not any(f["kind"] == "agreement" for f in loose["flags"])


def test_panel_csv_is_the_per_evaluator_indicator_table(
    client: TestClient, replicated: tuple[seed.Seeded, dict]
) -> None:
    session, _ = replicated
    out = _panel(client, session.session_id)
    got = client.get(f"/api/sessions/{session.session_id}/panel?format=csv", headers=ADMIN)
    assert got.status_code == 200 and got.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(got.text)))
    assert len(rows) == len(out["evaluator_stats"])
    first = out["evaluator_stats"][0]
    assert rows[0]["evaluator"] == first["name"] and rows[0]["indicator"] == first["indicator"]
    assert float(rows[0]["mse"]) == pytest.approx(first["mse"])
    reverse = str(session.evaluator_ids[7])
    assert all("agreement" in r["flags"] for r in rows if r["evaluator_id"] == reverse)


def test_results_without_the_flagged_evaluators(
    client: TestClient, replicated: tuple[seed.Seeded, dict]
) -> None:
    session, _ = replicated
    sid = session.session_id
    flagged = {f["evaluator_id"] for f in _panel(client, sid)["flags"]}
    kept = [e for e in session.evaluator_ids if e not in flagged]
    url = f"/api/sessions/{sid}/results"
    without = client.get(f"{url}?exclude_flagged=true", headers=ADMIN).json()
    chosen = client.get(f"{url}?evaluators={','.join(map(str, kept))}", headers=ADMIN).json()
    assert without["evaluator_ids"] == kept and without["cells"] == chosen["cells"]
    everyone = client.get(url, headers=ADMIN).json()
    assert everyone["cells"] != without["cells"] and len(everyone["evaluator_ids"]) == RATERS
    # of a chosen subset only the flagged ones are left out
    subset = [session.evaluator_ids[0], session.evaluator_ids[7]]
    text = ",".join(map(str, subset))
    fewer = client.get(f"{url}?evaluators={text}&exclude_flagged=true", headers=ADMIN).json()
    assert fewer["evaluator_ids"] == [session.evaluator_ids[0]]
    only = client.get(
        f"{url}?evaluators={session.evaluator_ids[7]}&exclude_flagged=true", headers=ADMIN
    )
    assert only.status_code == 422 and only.json()["errors"][0]["field"] == "exclude_flagged"
    analysis = client.get(f"/api/sessions/{sid}/analysis?exclude_flagged=true", headers=ADMIN)
    assert analysis.status_code == 200, analysis.text
    assert analysis.json()["figures"]["selection"]["evaluator_ids"] == kept


def test_one_condition_compares_the_vehicles_alone(
    client: TestClient, replicated: tuple[seed.Seeded, dict]
) -> None:
    session, given = replicated
    out = _panel(client, session.session_id, condition="start_30")
    assert out["condition"] == "start_30"
    assert sorted(out["products"]) == ["Vehicle A | start_30", "Vehicle B | start_30"]
    assert out["n_scores"] == sum(1 for k in given if k[2] == "start_30")
    assert out["vehicles"] == {"Vehicle A": "fcv_midsize", "Vehicle B": session.variant_name} or (
        out["vehicles"] == {"Vehicle B": "fcv_midsize", "Vehicle A": session.variant_name}
    )
    bad = client.get(
        f"/api/sessions/{session.session_id}/panel?condition=cruise_120", headers=ADMIN
    )
    assert bad.status_code == 422 and bad.json()["errors"][0]["field"] == "condition"


def test_a_session_without_replicates_or_scores_says_what_cannot_be_assessed(
    client: TestClient,
) -> None:
    session = seed.create_session(client, ADMIN, 4, CONDITIONS[:3])
    empty = _panel(client, session.session_id)
    assert empty["n_scores"] == 0 and empty["evaluator_stats"] == []
    assert "No scores yet." in empty["notes"]
    seed.submit_scores(client, session)
    out = _panel(client, session.session_id)
    assert any("no within-product degrees of freedom" in n for n in out["notes"])
    assert all(s["f"] is None and s["mse"] is None for s in out["evaluator_stats"])
    assert all(a["disagreement_f"] is None for a in out["anova"])
    assert all(a["product_f"] is not None for a in out["anova"])
    missing = client.get("/api/sessions/999999/panel", headers=ADMIN)
    assert missing.status_code == 404


def test_a_changed_score_is_analysed_at_once(
    client: TestClient, replicated: tuple[seed.Seeded, dict]
) -> None:
    session, given = replicated
    before = _panel(client, session.session_id)
    assert _panel(client, session.session_id) == before  # the same scores: the same answer
    auth = {"Authorization": f"Bearer {session.tokens[0]}"}
    trial = client.get(f"/api/sessions/{session.session_id}/trials", headers=auth).json()[0]
    indicator = trial["condition"]["indicators"][0]
    variant = session.variant_ids.index(trial["session_variant_id"])
    current = {
        r: v
        for (rater, var, c, ind, r), v in given.items()
        if (rater, var, c, ind) == (0, variant, trial["condition"]["id"], indicator)
    }
    replicate = client.get(f"/api/sessions/{session.session_id}/trials", headers=ADMIN).json()
    was = current[next(t["replicate"] for t in replicate if t["id"] == trial["id"])]
    path = f"/api/sessions/{session.session_id}/scores"

    def put(value: int) -> None:
        body = {"scores": [{"trial_id": trial["id"], "indicator": indicator, "score": value}]}
        response = client.put(path, json=body, headers=auth)
        assert response.status_code == 200, response.text

    put(1 if max(current.values()) > 1 else 7)
    after = _panel(client, session.session_id)
    put(was)  # the module's other tests share the session
    row = {(s["evaluator_id"], s["indicator"]): s["mse"] for s in after["evaluator_stats"]}
    old = {(s["evaluator_id"], s["indicator"]): s["mse"] for s in before["evaluator_stats"]}
    key = (session.evaluator_ids[0], indicator)
    assert row[key] != old[key]
    assert _panel(client, session.session_id)["evaluator_stats"] == before["evaluator_stats"]
