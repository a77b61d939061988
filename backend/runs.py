"""Headless batch runs of the test matrix, executed off the web process's event loop.

The API stores a :class:`~backend.models.BatchRun` (``queued``) and hands its id to the
:class:`RunWorker`. A dispatcher thread sends one run at a time to a single long-lived worker
*process* (spawned, so the CPU-bound model never competes with the web process for the GIL and
real-time drives stay on time). The process runs ``sim_core.matrix.run_matrix`` (for a run
anchored to a reference vehicle it drives the reference too and anchors the predicted scores to
it), writes every condition's trace to the trace store and reports progress and the result back
through a pipe; only the web process writes the database. With ``STUDIO_DASK_SCHEDULER`` set
the matrices run on that Dask cluster instead (:mod:`sim_core.sweep.executor`, the sweeps'
executor). Runs still ``queued``/``running`` when the server starts were interrupted by a
shutdown and are marked ``failed`` (a database that refuses the write is logged and the server
starts anyway, so ``/api/health`` can say what is wrong).
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import math
import multiprocessing
import queue
import signal
import threading
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any, cast

import numpy as np
from sqlalchemy import CursorResult, update
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from backend.domain import ACTIVE_RUN_STATUSES, RunStatus
from backend.models import BatchRun, utcnow
from backend.processes import BATCH_NICE, lower_priority
from backend.traces import TraceStore, run_trace_name

log = logging.getLogger(__name__)

INTERRUPTED = "interrupted: the server stopped before the run finished"


def jsonable(value: Any) -> Any:
    """``value`` with numpy scalars/arrays turned into Python types and NaN/inf into None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


@dataclass(frozen=True)
class RunJob:
    """Everything the worker process needs for one run (plain, picklable data)."""

    run_id: int
    preset: str
    overrides: dict[str, Any]
    conditions: list[str]
    vehicle: dict[str, Any]
    traces_dir: Path
    progress_interval_s: float
    reference: dict[str, Any] | None = None  # preset, overrides, name, variant_id
    scheduler: str | None = None  # a Dask scheduler's tcp://host:port: the matrix runs there

    def execute(self, send_progress: Any) -> RunOutcome:
        """Run it (in the worker process): :func:`execute_job`."""
        return execute_job(self, send_progress)


@dataclass
class RunOutcome:
    """The worker process's answer: the CLI-shaped results and the stored trace names."""

    results: dict[str, Any]
    traces: dict[str, str] = field(default_factory=dict)


def execute_job(job: RunJob, send_progress: Any) -> RunOutcome:
    """Run the matrix for ``job`` (in the worker process); ``send_progress(p)`` gets 0..1.

    The vehicle's matrix and the reference's are tasks of :mod:`sim_core.sweep.executor`'s
    executor: in this process, one after the other, or with ``job.scheduler`` on that Dask
    cluster, side by side (progress then moves as each finishes).
    """
    # The compiled model is imported here, in the worker process, not in the web process.
    from sim_core.matrix import anchor_to_reference
    from sim_core.params import apply_overrides, load_vehicle
    from sim_core.sweep.chunk import MatrixTask, run_matrix_task
    from sim_core.sweep.executor import SCHEDULER_ENV, executor_for

    params = apply_overrides(load_vehicle(job.preset), job.overrides)
    conditions = tuple(job.conditions)
    tasks = [MatrixTask(params, conditions, keep_traces=True)]
    if job.reference is not None:  # the reference's drive takes the second half
        ref = job.reference
        ref_params = apply_overrides(load_vehicle(ref["preset"]), ref["overrides"])
        tasks.append(MatrixTask(ref_params, conditions))
    last = [0.0]

    def progress(fraction: float) -> None:
        now = time.monotonic()
        if now - last[0] >= job.progress_interval_s:
            last[0] = now
            send_progress(min(max(float(fraction), 0.0), 1.0))

    matrices: dict[int, Any] = {}
    with executor_for(job.scheduler, workers=1, field=SCHEDULER_ENV) as executor:
        for i, matrix in executor.run(run_matrix_task, tasks, progress=progress):
            matrices[i] = matrix
            progress(len(matrices) / len(tasks))
    result = matrices[0]
    store = TraceStore(job.traces_dir)
    traces = {
        condition_id: store.save(run_trace_name(job.run_id, condition_id), signals)
        for condition_id, signals in (result.traces or {}).items()
    }
    results = jsonable(result.to_json(job.vehicle))
    if job.reference is not None:
        ref_json = jsonable(matrices[1].to_json(job.reference))
        results = anchor_to_reference(results, ref_json)
    return RunOutcome(results=results, traces=traces)


def _worker_main(conn: Connection) -> None:
    """Entry point of the worker process: execute jobs from ``conn`` until None or EOF (at
    a lower priority: headless runs yield to drives and pages on a busy machine). A job is
    any picklable object with ``execute(send_progress)`` (:class:`RunJob`, a sweep's job)."""
    lower_priority(BATCH_NICE)
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job is None:
            return
        try:
            outcome = job.execute(lambda p: conn.send(("progress", p)))
            conn.send(("done", outcome))
        except Exception as exc:  # reported to the client as the run's error
            conn.send(("failed", f"{type(exc).__name__}: {exc}"))


def describe_exit(code: int | None) -> str:
    """A process's exit status in words: ``killed by SIGKILL``, ``exit code 3``."""
    if code is None:
        return "no exit status"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def mark_interrupted(session_factory: sessionmaker[Session], model: Any = BatchRun) -> int:
    """Mark every queued or running row of ``model`` (a table with ``status``, ``error`` and
    ``finished_at``: batch runs, sweeps) failed (call at start-up); return how many."""
    with session_factory() as db:
        # An UPDATE without RETURNING gives a CursorResult, which Session.execute's
        # annotations do not say (sqlalchemy issue 9185).
        result = cast(
            "CursorResult[Any]",
            db.execute(
                update(model)
                .where(model.status.in_(ACTIVE_RUN_STATUSES))
                .values(status=RunStatus.FAILED, error=INTERRUPTED, finished_at=utcnow())
            ),
        )
        db.commit()
        return int(result.rowcount or 0)


class RunWorker:
    """Queue of run ids, a dispatcher thread and one spawned worker process.

    Subclasses run other jobs the same way (:class:`backend.sweeps.SweepWorker`): they name
    their table (:attr:`model`, with the columns of :class:`~backend.models.BatchRun`'s life
    cycle), build the job from its row (:meth:`make_job`) and store the outcome
    (:meth:`outcome_values`).
    """

    model: Any = BatchRun
    what = "batch run"

    def __init__(
        self,
        session_factory: sessionmaker[Session],
        traces_dir: Path,
        interval_s: float,
        scheduler: str | None = None,
    ):
        self._sessions = session_factory
        self._scheduler = scheduler
        self._traces_dir = traces_dir
        self._interval_s = interval_s
        self._queue: queue.Queue[int | None] = queue.Queue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._process: multiprocessing.process.BaseProcess | None = None
        self._conn: Connection | None = None
        self._exit_handler = False

    def start(self) -> None:
        """Fail runs left over from a previous server, then start dispatching."""
        try:
            count = mark_interrupted(self._sessions, self.model)
        except SQLAlchemyError as exc:  # a read-only database: serve what can be served
            log.error(
                "interrupted %ss not marked failed: the database refused (%s)", self.what, exc
            )
        else:
            if count:
                log.warning("marked %d interrupted %s(s) failed", count, self.what)
        self._stop.clear()
        self._thread = threading.Thread(
            target=self._loop, name=self.what.replace(" ", "-") + "s", daemon=True
        )
        self._thread.start()

    def submit(self, run_id: int) -> None:
        """Queue a stored run for execution."""
        self._queue.put(run_id)

    def stop(self, timeout_s: float = 10.0) -> None:
        """Stop dispatching, end the worker process; a run in progress is marked failed."""
        self._stop.set()
        self._queue.put(None)  # wake the dispatcher
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        self._shutdown_process()

    def _loop(self) -> None:
        while not self._stop.is_set():
            run_id = self._queue.get()
            if run_id is None:
                continue
            try:
                self._execute(run_id)
            except Exception:
                log.exception("%s %d: dispatcher error", self.what, run_id)
                self._finish(
                    run_id, status=RunStatus.FAILED, error="internal error in the run worker"
                )

    def _ensure_process(self) -> Connection:
        if self._process is None or not self._process.is_alive() or self._conn is None:
            self._shutdown_process()
            ctx = multiprocessing.get_context("spawn")
            parent, child = ctx.Pipe()
            # not a daemon: a sweep's local executor starts a process pool from it, which a
            # daemonic process may not have; stop() ends it, and so does the interpreter's exit
            # (atexit runs the handler below before multiprocessing's own joins the process)
            self._process = ctx.Process(
                target=_worker_main,
                args=(child,),
                name=self.what.replace(" ", "-") + "-worker",
                daemon=False,
            )
            self._process.start()
            child.close()
            self._conn = parent
            if not self._exit_handler:
                atexit.register(self._shutdown_process)
                self._exit_handler = True
        return self._conn

    def _shutdown_process(self, grace_s: float = 2.0) -> None:
        """Ask the worker process to exit (kill it after ``grace_s``) and forget it."""
        if self._conn is not None:
            with contextlib.suppress(OSError, ValueError):
                self._conn.send(None)
        if self._process is not None:
            self._process.join(grace_s)
            if self._process.is_alive():
                self._process.kill()
                self._process.join(2.0)
        if self._conn is not None:
            self._conn.close()
        self._process = None
        self._conn = None

    def make_job(self, run: Any) -> Any:
        """The worker process's job for the stored row ``run`` (being marked running)."""
        return RunJob(
            run_id=run.id,
            preset=run.preset,
            overrides=dict(run.overrides),
            conditions=list(run.conditions),
            vehicle={
                "name": run.vehicle,
                "preset": run.preset,
                "variant_id": run.variant_id,
                "overrides": dict(run.overrides),
            },
            traces_dir=self._traces_dir,
            progress_interval_s=self._interval_s,
            reference=dict(run.reference) if run.reference else None,
            scheduler=self._scheduler,
        )

    def outcome_values(self, outcome: Any) -> dict[str, Any]:
        """The columns a finished job's outcome sets on its row."""
        return {"results": outcome.results, "traces": outcome.traces}

    def _job(self, run_id: int) -> Any:
        with self._sessions() as db:
            run = db.get(self.model, run_id, with_for_update=True)
            if run is None or run.status != RunStatus.QUEUED:
                return None
            run.status = RunStatus.RUNNING
            run.started_at = utcnow()
            job = self.make_job(run)
            db.commit()
            return job

    def _execute(self, run_id: int) -> None:
        job = self._job(run_id)
        if job is None:
            return
        conn = self._ensure_process()
        conn.send(job)
        assert self._process is not None
        while True:
            if self._stop.is_set():
                self._shutdown_process(grace_s=0.0)  # mid-run: no point waiting
                self._finish(run_id, status=RunStatus.FAILED, error=INTERRUPTED)
                return
            try:
                message = conn.recv() if conn.poll(0.1) else None
            except (EOFError, OSError):
                message = ("died", None)
            if message is None:
                if self._process.is_alive():
                    continue
                message = ("died", None)
            kind: str
            payload: Any  # a float, a RunOutcome or an error text, as _worker_main sends them
            kind, payload = message
            if kind == "progress":
                self._set_progress(run_id, self.progress_values(payload))
            elif kind == "done":
                self._finish(run_id, status=RunStatus.DONE, **self.outcome_values(payload))
                return
            elif kind == "failed":
                self._finish(run_id, status=RunStatus.FAILED, error=str(payload))
                return
            else:
                # the pipe closes before the process is reaped: wait for its exit status
                self._process.join(5.0)
                code = self._process.exitcode
                self._shutdown_process()
                self._finish(
                    run_id,
                    status=RunStatus.FAILED,
                    error=f"the worker process died ({describe_exit(code)})",
                )
                return

    def progress_values(self, payload: Any) -> dict[str, Any]:
        """The columns a progress message sets (a run's: its fraction done)."""
        return {"progress": float(payload)}

    def _set_progress(self, run_id: int, values: dict[str, Any]) -> None:
        with self._sessions() as db:
            db.execute(
                update(self.model)
                .where(self.model.id == run_id, self.model.status == RunStatus.RUNNING)
                .values(**values)
            )
            db.commit()

    def _finish(self, run_id: int, status: RunStatus, **values: Any) -> None:
        if status == RunStatus.DONE:
            values["progress"] = 1.0
        with self._sessions() as db:
            db.execute(
                update(self.model)
                .where(self.model.id == run_id, self.model.status.in_(ACTIVE_RUN_STATUSES))
                .values(status=status, finished_at=utcnow(), **values)
            )
            db.commit()
