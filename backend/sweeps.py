"""Parameter sweeps started through the API, executed off the web process's event loop.

The API checks the definition (:func:`sim_core.sweep.define_sweep`), stores a
:class:`~backend.models.Sweep` (``queued``) and hands its id to the :class:`SweepWorker`: the
batch runs' mechanism (:class:`~backend.runs.RunWorker`: a dispatcher thread, one spawned
worker process at a lower priority, progress and the outcome through a pipe, only the web
process writing the database) with its own queue and process, so a long sweep does not hold
up batch runs. The worker process rebuilds the definition from the stored plain data and runs
:func:`sim_core.sweep.run_sweep` on the sweeps' executor: ``Settings.sweep_workers`` processes
on this machine, or the Dask cluster of ``STUDIO_DASK_SCHEDULER`` (chunks lost with a worker
are rescheduled; the execution record says which). The variant table is written whole or not
at all as ``sweeps/<id>.parquet`` under the traces directory (the definition, analysis and
execution record in its metadata); the summary (analysis, reference, execution record) goes
to the database. Sweeps still ``queued``/``running`` when the server starts are marked
``failed``, as batch runs are.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from backend.models import Sweep
from backend.runs import RunWorker, jsonable

TABLE_DIR = "sweeps"


def sweep_table_name(sweep_id: int) -> str:
    """The variant table's file name of a sweep, relative to the traces directory."""
    return f"{TABLE_DIR}/{sweep_id}.parquet"


@dataclass(frozen=True)
class SweepProgress:
    """A progress message of the worker process: the fraction of the variants done, their
    simulated seconds and the wall seconds the sweep has run."""

    fraction: float
    sim_s: float
    wall_s: float


@dataclass(frozen=True)
class SweepOutcome:
    """The worker process's answer: the summary for the database and the table's file name."""

    summary: dict[str, Any]
    table: str


@dataclass(frozen=True)
class SweepJob:
    """Everything the worker process needs for one sweep (plain, picklable data)."""

    sweep_id: int
    preset: str
    overrides: dict[str, Any]
    vary: list[str]  # PATH=START:STOP[:COUNT]
    sample: str
    n: int | None
    seed: int
    conditions: list[str]
    pareto: list[str] | None
    reference: dict[str, Any] | None  # name, preset, variant_id, overrides
    source: str  # the vehicle's name as the API resolved it
    traces_dir: Path
    progress_interval_s: float
    workers: int | None = None
    scheduler: str | None = None

    def execute(self, send_progress: Any) -> SweepOutcome:
        """Run the sweep (in the worker process); ``send_progress`` gets a
        :class:`SweepProgress` now and then."""
        from sim_core.params import apply_overrides, load_vehicle
        from sim_core.sweep import SCHEDULER_ENV, define_sweep, executor_for, run_sweep
        from sim_core.sweep.report import write_table

        defn = define_sweep(
            self.preset,
            self.vary,
            overrides=self.overrides,
            sample=self.sample,
            n=self.n,
            seed=self.seed,
            conditions=self.conditions,
            force=True,  # the API checked the size when it accepted the sweep
        )
        defn = dataclasses.replace(defn, source=self.source)
        if self.reference is not None:
            ref = self.reference
            defn = dataclasses.replace(
                defn,
                reference=ref["name"],
                reference_params=apply_overrides(load_vehicle(ref["preset"]), ref["overrides"]),
            )
        last = [0.0]

        def progress(done: int, total: int, sim_s: float, wall_s: float) -> None:
            now = time.monotonic()
            if now - last[0] >= self.progress_interval_s:
                last[0] = now
                send_progress(SweepProgress(done / total if total else 0.0, sim_s, wall_s))

        executor = executor_for(self.scheduler, workers=self.workers, field=SCHEDULER_ENV)
        payload = run_sweep(defn, executor, pareto=self.pareto, on_progress=progress)
        name = sweep_table_name(self.sweep_id)
        target = self.traces_dir / name
        target.parent.mkdir(parents=True, exist_ok=True)
        write_table(payload, target)
        summary = jsonable(
            {
                "analysis": payload["analysis"],
                "reference": payload["reference"],
                "execution": payload["execution"],
                "variants": [
                    {
                        "variant": v["variant"],
                        "params": v["params"],
                        "status": v["status"],
                        "error": v["error"],
                        "scores": v["scores"],
                    }
                    for v in payload["variants"]
                    if v["variant"] in _named_variants(payload["analysis"])
                ],
            }
        )
        return SweepOutcome(summary=summary, table=name)


def _named_variants(analysis: dict[str, Any]) -> set[int]:
    """The variants the summary shows: the best per indicator and the Pareto set."""
    named = {b["variant"] for b in analysis["best"] if b["variant"] is not None}
    return named | set(analysis["pareto"]["variants"])


class SweepWorker(RunWorker):
    """Queue of sweep ids, a dispatcher thread and one spawned worker process."""

    model = Sweep
    what = "sweep"

    def __init__(
        self,
        session_factory: sessionmaker[Session],
        traces_dir: Path,
        interval_s: float,
        scheduler: str | None = None,
        workers: int | None = None,
    ):
        super().__init__(session_factory, traces_dir, interval_s, scheduler=scheduler)
        self._workers = workers

    def make_job(self, run: Any) -> SweepJob:
        d = run.definition
        return SweepJob(
            sweep_id=run.id,
            preset=run.preset,
            overrides=dict(run.overrides),
            vary=list(d["vary_specs"]),
            sample=d["sample"],
            n=d["n"],
            seed=d["seed"],
            conditions=list(d["conditions"]),
            pareto=d.get("pareto"),
            reference=d.get("reference_vehicle"),
            source=run.vehicle,
            traces_dir=self._traces_dir,
            progress_interval_s=self._interval_s,
            workers=self._workers,
            scheduler=self._scheduler,
        )

    def outcome_values(self, outcome: Any) -> dict[str, Any]:
        execution = outcome.summary["execution"]
        return {
            "summary": outcome.summary,
            "table": outcome.table,
            "sim_s": execution["sim_s"],
            "run_wall_s": execution["wall_s"],
        }

    def progress_values(self, payload: Any) -> dict[str, Any]:
        return {"progress": payload.fraction, "sim_s": payload.sim_s, "run_wall_s": payload.wall_s}
