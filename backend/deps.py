"""FastAPI dependencies as ``Annotated`` aliases: database session, settings, authentication."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated, Any, Protocol

from fastapi import Depends, Query, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from backend.auth import (
    AuthError,
    InvalidToken,
    Principal,
    authenticate_evaluator,
    find_evaluator,
    require_token,
)
from backend.auth import tokens_match as _tokens_match
from backend.domain import CiMethod, SessionStatus, SocketCutoff
from backend.models import Evaluator
from backend.runs import RunWorker
from backend.settings import Settings
from backend.sweeps import SweepWorker
from backend.traces import TraceStore

_bearer = HTTPBearer(
    auto_error=False,
    description="The admin token, or an evaluator's token from their invite link.",
)


def get_db(request: Request) -> Iterator[Session]:
    """A new ORM session per request; handlers commit their one write transaction themselves."""
    with request.app.state.session_factory() as db:
        yield db


def get_settings(request: Request) -> Settings:
    """The application's settings."""
    settings: Settings = request.app.state.settings
    return settings


def get_run_worker(request: Request) -> RunWorker:
    """The batch-run worker."""
    worker: RunWorker = request.app.state.run_worker
    return worker


def get_sweep_worker(request: Request) -> SweepWorker:
    """The sweep worker."""
    worker: SweepWorker = request.app.state.sweep_worker
    return worker


def get_trace_store(request: Request) -> TraceStore:
    """The trace store (compressed .npz files under ``Settings.traces_dir``)."""
    store: TraceStore = request.app.state.trace_store
    return store


class LiveDrives(Protocol):
    """What the REST API asks of the drive manager (:class:`backend.drive.manager.DriveManager`)."""

    def end_sockets(
        self,
        why: SocketCutoff,
        *,
        evaluator_id: int | None = None,
        session_id: int | None = None,
    ) -> int:
        """End an evaluator's or a session's live drive sockets (their drives discarded)."""
        ...

    def session_changed(self, session_id: int, status: SessionStatus) -> int:
        """Tell the session's open evaluator pages its new status."""
        ...

    def running_trials(self) -> frozenset[int]:
        """The trials whose drive runs now."""
        ...


class _NoLiveDrives:
    """An app without the drive package: no sockets to end."""

    def end_sockets(
        self,
        why: SocketCutoff,
        *,
        evaluator_id: int | None = None,
        session_id: int | None = None,
    ) -> int:
        return 0

    def session_changed(self, session_id: int, status: SessionStatus) -> int:
        return 0

    def running_trials(self) -> frozenset[int]:
        return frozenset()


def get_live_drives(request: Request) -> LiveDrives:
    """The app's drive manager (``app.state.drive_manager``, set by ``backend.drive.register``)."""
    return getattr(request.app.state, "drive_manager", None) or _NoLiveDrives()


def _bearer_token(credentials: HTTPAuthorizationCredentials | None) -> str | None:
    return credentials.credentials if credentials is not None else None


Credentials = Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
DbSession = Annotated[Session, Depends(get_db)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
RunWorkerDep = Annotated[RunWorker, Depends(get_run_worker)]
SweepWorkerDep = Annotated[SweepWorker, Depends(get_sweep_worker)]
TraceStoreDep = Annotated[TraceStore, Depends(get_trace_store)]
LiveDrivesDep = Annotated[LiveDrives, Depends(get_live_drives)]
TracePoints = Annotated[int, Query(ge=2, le=20000, description="maximum samples returned")]
CiQuery = Annotated[
    CiMethod,
    Query(
        description="the cells' confidence interval of the mean: bootstrap (percentile "
        "bootstrap, within the 1–7 scale; the default) or t (Student's t)"
    ),
]
IncludeNonconforming = Annotated[
    bool,
    Query(
        description="also count the drives that did not follow their condition (their metrics "
        "and the scores given for them); by default they are left out"
    ),
]
ExcludeFlagged = Annotated[
    bool,
    Query(
        description="leave out the evaluators the panel performance flags (GET "
        "/api/sessions/{id}/panel with its default rules); their scores are kept"
    ),
]


def get_base_url(settings: SettingsDep) -> str:
    """The studio's URL for links (:attr:`~backend.settings.Settings.base_url`: the configured
    public URL or the bound address, never the request's Host header)."""
    return settings.base_url


BaseUrl = Annotated[str, Depends(get_base_url)]


def is_admin_token(request: Request, token: str) -> bool:
    """Whether ``token`` is the admin token (constant-time comparison of hashes)."""
    return _tokens_match(token, request.app.state.admin_token_hash)


def require_admin(request: Request, db: DbSession, credentials: Credentials) -> None:
    """401 without a token, 403 unless it is the admin token (evaluator tokens included;
    :class:`~backend.auth.InvalidToken` for a token that is nobody's)."""
    token = require_token(_bearer_token(credentials))
    if not is_admin_token(request, token):
        detail = "this endpoint needs the admin token"
        if find_evaluator(db, token) is None:
            raise InvalidToken(detail)
        raise AuthError(status.HTTP_403_FORBIDDEN, detail)


def require_evaluator(db: DbSession, credentials: Credentials) -> Evaluator:
    """The evaluator owning the bearer token; 401 without a token, 403 for any other token."""
    return authenticate_evaluator(db, _bearer_token(credentials))


def require_principal(request: Request, db: DbSession, credentials: Credentials) -> Principal:
    """Admin or evaluator, for endpoints both may read (each sees what is theirs)."""
    token = require_token(_bearer_token(credentials))
    if is_admin_token(request, token):
        return Principal(evaluator=None)
    evaluator = find_evaluator(db, token)
    if evaluator is None:
        raise InvalidToken()
    return Principal(evaluator=evaluator)


AdminOnly: list[Any] = [Depends(require_admin)]
"""``dependencies=AdminOnly`` on a route or router: admin token required."""
CurrentEvaluator = Annotated[Evaluator, Depends(require_evaluator)]
CurrentPrincipal = Annotated[Principal, Depends(require_principal)]
