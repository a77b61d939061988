"""The studio's status values, each defined once.

The ORM models store them (:class:`backend.models.EnumString`, with a CHECK constraint from
:func:`sql_in`), the API schemas and query parameters declare them, and the services compare
against them; as :class:`enum.StrEnum` members they are also the plain strings the API shows
and the database holds.
"""

from __future__ import annotations

from enum import StrEnum


class SessionStatus(StrEnum):
    """An evaluation session's life cycle: set up as a draft, open for scoring, closed."""

    DRAFT = "draft"
    OPEN = "open"
    CLOSED = "closed"


SESSION_TRANSITIONS: dict[SessionStatus, frozenset[SessionStatus]] = {
    SessionStatus.OPEN: frozenset({SessionStatus.DRAFT, SessionStatus.CLOSED}),
    SessionStatus.CLOSED: frozenset({SessionStatus.OPEN}),
}
"""Target status -> the statuses a session may reach it from (a draft is never re-entered)."""


class SessionKind(StrEnum):
    """What a session asks its evaluators: 1–7 scores, a difference test between two vehicles,
    or an adaptive threshold of one parameter."""

    RATING = "rating"
    """every vehicle × condition driven and scored on the 1–7 scale (``replicates`` times)"""
    TRIANGLE = "triangle"
    """ISO 4120: three drives, two of the same vehicle; which one is different?"""
    DUO_TRIO = "duo_trio"
    """a reference drive, then two; which of the two is the reference's vehicle?"""
    PAIRED = "paired"
    """two drives, one per vehicle; which has more of the attribute (directional 2-AFC)?"""
    STAIRCASE = "staircase"
    """pairs of a standard and a comparison drive, the comparison's parameter set by a weighted
    up-down staircase; which has more of the attribute?"""


SET_KINDS = frozenset(
    {SessionKind.TRIANGLE, SessionKind.DUO_TRIO, SessionKind.PAIRED, SessionKind.STAIRCASE}
)
"""Kinds whose drives come in sets answered with a choice instead of scores."""
DIFFERENCE_KINDS = frozenset({SessionKind.TRIANGLE, SessionKind.DUO_TRIO, SessionKind.PAIRED})
"""Kinds that compare exactly two vehicles (the difference tests)."""


class SocketCutoff(StrEnum):
    """Why the server ends an evaluator's live drive sockets (the drive manager's close)."""

    REVOKED = "revoked"
    """A new invite link was issued: the old token no longer works."""
    SESSION_CLOSED = "session_closed"
    SESSION_DELETED = "session_deleted"


class RunStatus(StrEnum):
    """A headless batch run: queued, running in the worker, then done or failed."""

    QUEUED = "queued"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"


ACTIVE_RUN_STATUSES = (RunStatus.QUEUED, RunStatus.RUNNING)
"""Runs the worker has not finished yet."""


class TrialState(StrEnum):
    """How far one evaluator got with one trial (variant × condition × replicate, or one drive
    of a set)."""

    SCORED = "scored"
    """every indicator of the condition has a score (a drive of a set: the set is answered)"""
    PARTIAL = "partial"
    """some indicators are scored"""
    DRIVEN = "driven"
    """the drive was recorded, nothing scored yet"""
    PENDING = "pending"
    """neither driven nor scored"""


class MetricSource(StrEnum):
    """Where an objective metric comes from: the evaluators' recorded drives or a headless run
    of the same vehicle."""

    DRIVES = "drives"
    HEADLESS = "headless"


class CiMethod(StrEnum):
    """The confidence interval of a cell's mean score (:mod:`backend.services.cells`)."""

    BOOTSTRAP = "bootstrap"
    """percentile bootstrap of the mean: always within the scores' own range (so within 1–7)"""
    T = "t"
    """Student's t interval: symmetric, may run past the scale for small n"""


def sql_in(column: str, values: type[StrEnum]) -> str:
    """``"status IN ('draft', 'open', 'closed')"``: a CHECK constraint's text for ``values``."""
    return f"{column} IN ({', '.join(repr(v.value) for v in values)})"
