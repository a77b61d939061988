"""What ``backend.app.create_app`` keeps on ``app.state``, typed for the tests that read it.

Starlette's ``State`` gives every attribute as ``Any`` and ``TestClient.app`` is a plain ASGI
callable, so tests read the studio's objects through :func:`app_state` instead.
"""

from __future__ import annotations

from dataclasses import dataclass

from fastapi import FastAPI
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session, sessionmaker

from backend.db import Database
from backend.runs import RunWorker
from backend.settings import Settings
from backend.sweeps import SweepWorker
from backend.traces import TraceStore


@dataclass(frozen=True)
class AppState:
    """The studio's settings, database, session factory, trace store, run and sweep workers."""

    settings: Settings
    database: Database
    session_factory: sessionmaker[Session]
    trace_store: TraceStore
    run_worker: RunWorker
    sweep_worker: SweepWorker


def app_state(app: FastAPI | TestClient) -> AppState:
    """The objects ``create_app`` put on ``app.state`` (of the app itself or a client's)."""
    if isinstance(app, TestClient):
        assert isinstance(app.app, FastAPI), "the tests' clients wrap the studio's FastAPI app"
        app = app.app
    state = app.state
    return AppState(
        settings=state.settings,
        database=state.database,
        session_factory=state.session_factory,
        trace_store=state.trace_store,
        run_worker=state.run_worker,
        sweep_worker=state.sweep_worker,
    )
