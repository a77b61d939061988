"""The REST API against its own OpenAPI schema, with schemathesis: generated requests (valid
and invalid) to every operation, with the admin token, on a real database (SQLite; PostgreSQL
when configured); every check: no 5xx, documented status codes, content types, headers and
bodies (errors included: ``ErrorOut``), valid data accepted, invalid data refused.

The drive side (drive host diagnostics, replays, the viewer proxy and the websockets) is left
out: it needs the sim host and viewer processes the app starts only with its lifespan.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import schemathesis
from fastapi import FastAPI
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, Phase, given, reject, settings
from hypothesis.errors import Unsatisfiable
from schemathesis.config import SchemathesisConfig
from schemathesis.core.failures import FailureGroup
from schemathesis.core.parameters import ParameterLocation
from schemathesis.core.result import Err
from schemathesis.generation.modes import GenerationMode

from backend.app import create_app
from backend.models import Trial
from backend.settings import Settings
from backend.traces import save_trial_trace

from .conftest import ADMIN, bearer

pytestmark = [pytest.mark.integration, pytest.mark.slow]

MAX_EXAMPLES = 12  # per operation, mode (valid, invalid) and database
EVALUATOR_OPERATIONS = {"GET /api/me", "PUT /api/sessions/{session_id}/scores"}
EXCLUDED = r"^/(viewer/|api/drive/|api/replays/|api/trials/\d*\{trial_id\}/replay)"
SEMANTIC_REFUSALS = ["422"]
"""Statuses a request the schema allows may still get, beside schemathesis's defaults for
valid data (2xx, 401, 403, 404, 409, …): a 422 naming a field the server checks against its
data (an unknown vehicle name, an indicator of another condition, a refit of an unknown term)."""


HOPELESS = 40
"""Invalid cases in a row that negate only the Authorization header, with none sent yet: the
operation has nothing else to break (no body, no parameter whose negation stays invalid
on the wire). Hypothesis would go on drawing some 450 of them before it gives up."""


class _NothingToNegate(Exception):
    pass


def _check_operation(
    operation: Any, mode: GenerationMode, headers: dict[str, str], failures: list[str]
) -> int:
    """Run ``MAX_EXAMPLES`` generated requests of one mode; their count (failures appended)."""
    sent = 0
    rejected = 0

    @given(case=operation.as_strategy(generation_mode=mode))
    @settings(
        max_examples=MAX_EXAMPLES,
        deadline=None,
        database=None,
        phases=[Phase.explicit, Phase.generate],  # report the first failure, do not shrink
        suppress_health_check=list(HealthCheck),
    )
    def run(case: schemathesis.Case) -> None:
        nonlocal sent, rejected
        if mode is GenerationMode.NEGATIVE and case.meta is not None:
            # a negated header is the Authorization one, and ``headers`` puts it back: such a
            # case is no invalid request (with an undeclared query parameter beside it, one
            # the API rightly ignores, schemathesis would report its 200 as accepted)
            header = case.meta.components.get(ParameterLocation.HEADER)
            if header is not None and header.mode.is_negative:
                rejected += 1
                if sent == 0 and rejected >= HOPELESS:
                    raise _NothingToNegate
                reject()
        sent += 1
        response = case.call(headers=headers)
        STATISTICS["5xx"] += response.status_code >= 500
        case.validate_response(response, headers=headers)

    try:
        run()
    except (Unsatisfiable, _NothingToNegate):  # nothing to break: no parameters, no body
        assert mode is GenerationMode.NEGATIVE, operation.label
    except (Exception, FailureGroup) as exc:  # a failed check: report every operation's
        failures.append(f"{operation.label} ({mode}): {exc}")
    return sent


STATISTICS: Counter[str] = Counter()


@pytest.fixture
def app(settings: Settings) -> Iterator[FastAPI]:
    """The studio (not started: no run worker, no drive processes)."""
    studio = create_app(settings)
    yield studio
    studio.state.database.dispose()


def _seed(app: FastAPI) -> dict[str, str]:
    """Something for the generated ids to find: a variant (id 1) and an open session (id 1)
    of two evaluators (ids 1, 2; trials from 1) with scores and one recorded drive; the first
    evaluator's Authorization header."""
    client = TestClient(app)  # not started: requests only
    made = client.post("/api/vehicles", json={"name": "light", "overrides": {}}, headers=ADMIN)
    assert made.status_code == 201, made.text
    body = {
        "name": "Panel",
        "variants": ["fcv_midsize", "light"],
        "conditions": ["start_30", "tip_30_at_25"],
        "evaluators": [{"name": "A"}, {"name": "B"}],
        "allow_scoring_without_drive": True,
        "seed": 3,
    }
    created = client.post("/api/sessions", json=body, headers=ADMIN).json()
    assert client.post(f"/api/sessions/{created['id']}/open", headers=ADMIN).status_code == 200
    for invite in created["invites"]:
        auth = bearer(invite["token"])
        trials = client.get(f"/api/sessions/{created['id']}/trials", headers=auth).json()
        scores = [
            {"trial_id": t["id"], "indicator": i, "score": 1 + (t["id"] + len(i)) % 7}
            for t in trials
            for i in t["condition"]["indicators"]
        ]
        put = client.put(
            f"/api/sessions/{created['id']}/scores", json={"scores": scores}, headers=auth
        )
        assert put.status_code == 200, put.text
    t = np.arange(0.0, 3.0, 0.01)
    with app.state.session_factory() as db:
        trial = db.get(Trial, 1)
        save_trial_trace(app.state.trace_store, trial, {"time_s": t, "speed_mps": 2.0 * t})
        db.commit()
    return bearer(created["invites"][0]["token"])


def test_the_api_conforms_to_its_schema(app: FastAPI) -> None:
    evaluator = _seed(app)
    config = SchemathesisConfig.from_dict(
        {
            "checks": {
                "enabled": True,
                "positive_data_acceptance": {
                    "expected-statuses": ["2xx", "401", "403", "404", "409", *SEMANTIC_REFUSALS]
                },
            },
        }
    )
    schema = schemathesis.openapi.from_asgi("/openapi.json", app, config=config).exclude(
        path_regex=EXCLUDED
    )
    STATISTICS.clear()
    failures: list[str] = []
    operations = requests = 0
    for result in schema.get_all_operations():
        if isinstance(result, Err):
            raise result.err()
        operation = result.ok()
        operations += 1
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            headers = evaluator if operation.label in EVALUATOR_OPERATIONS else ADMIN
            requests += _check_operation(operation, mode, headers, failures)
    print(
        f"\nschemathesis on {app.state.database.dialect}: {operations} operations, "
        f"{requests} requests, {STATISTICS['5xx']} 5xx"
    )
    assert operations >= 30
    assert not failures, "\n\n".join(failures)
