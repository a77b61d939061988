"""The executors: a sweep on a real Dask LocalCluster gives the local results bit for bit,
survives a worker killed mid-sweep (and says so), and a scheduler that is down fails first."""

from __future__ import annotations

import os
import signal
import socket
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from backend.runs import RunJob, execute_job
from sim_core.conditions import select_conditions
from sim_core.matrix import run_matrix
from sim_core.params import apply_overrides
from sim_core.sweep import (
    DaskExecutor,
    ExecutorError,
    LocalExecutor,
    SchedulerUnavailable,
    SweepDefinition,
    run_sweep,
)
from sim_core.sweep.chunk import clean, run_chunk
from sim_core.sweep.design import design_points
from sim_core.sweep.runner import make_tasks

from .conftest import CONDITIONS

pytestmark = pytest.mark.integration


def test_a_variant_in_a_sweep_is_the_matrix_of_its_parameters(
    small_sweep: SweepDefinition, local_payload: dict[str, Any]
) -> None:
    variant = local_payload["variants"][3]  # in the first chunk's last place
    params = apply_overrides(small_sweep.base, variant["params"])
    alone = run_matrix(params, select_conditions(CONDITIONS)).to_json("x")["results"]
    assert variant["results"] == clean(alone)
    assert variant["params"] == {"vehicle.mass_kg": 1800.0, "vcu.antijerk_time_constant_s": 0.2}


def test_dask_results_equal_the_local_results_bit_for_bit(
    cluster: Any, small_sweep: SweepDefinition, local_payload: dict[str, Any]
) -> None:
    payload = run_sweep(small_sweep, DaskExecutor(cluster.scheduler_address), chunk_size=1)
    assert payload["variants"] == local_payload["variants"]  # floats compared exactly
    assert payload["analysis"] == local_payload["analysis"]
    ex = payload["execution"]
    assert ex["executor"] == "dask" and ex["scheduler"] == cluster.scheduler_address
    assert ex["chunks"] == 6 and ex["workers"] == 2
    assert {c["worker"] for c in ex["chunk_records"]} <= set(cluster.scheduler_info["workers"])
    # the kernel was loaded once per worker process (from numba's cache), never inside a task
    assert ex["kernel"]["loaded_in_tasks"] == 0 and ex["kernel"]["compiled_in_tasks"] == 0
    warm = ex["kernel"]["warm_up_per_worker"]
    assert len(warm) == 2 and all(w["loaded"] > 0 and w["compiled"] == 0 for w in warm.values())
    assert ex["rescheduled_chunks"] == [] and not [
        e for e in ex["events"] if e["event"] == "worker_lost"
    ]
    assert ex["sim_s"] == pytest.approx(local_payload["execution"]["sim_s"])


def test_a_worker_killed_mid_sweep_costs_only_its_chunk(
    cluster: Any, small_sweep: SweepDefinition, local_payload: dict[str, Any]
) -> None:
    from distributed import Client

    killed: dict[str, Any] = {}
    with Client(cluster.scheduler_address, set_as_default=False) as watcher:
        pids = watcher.run(os.getpid)

        def kill_a_busy_worker(done: int, total: int, sim_s: float, wall_s: float) -> None:
            if done < 1 or killed:
                return
            for worker, keys in watcher.processing().items():
                if not keys:
                    continue
                # frozen first: a chunk it has is then still on it when it dies (a chunk may
                # end between a look at the cluster and a kill: then nothing is rescheduled)
                os.kill(pids[worker], signal.SIGSTOP)
                time.sleep(0.5)  # what it sent before reaches the scheduler
                if watcher.processing().get(worker):
                    killed["worker"] = worker
                    os.kill(pids[worker], signal.SIGKILL)
                    return
                os.kill(pids[worker], signal.SIGCONT)

        payload = run_sweep(
            small_sweep, DaskExecutor(cluster.scheduler_address), chunk_size=1,
            on_progress=kill_a_busy_worker,
        )  # fmt: skip
    assert killed, "no worker was busy after the first chunk"
    assert payload["variants"] == local_payload["variants"]
    ex = payload["execution"]
    lost = [e for e in ex["events"] if e["event"] == "worker_lost"]
    assert [e["worker"] for e in lost] == [killed["worker"]]
    assert ex["rescheduled_chunks"], ex["events"]
    again = {r["chunk"] for r in ex["rescheduled_chunks"]}
    assert all(r["lost_workers"] == 1 for r in ex["rescheduled_chunks"])
    ran_on = {c["index"]: c["worker"] for c in ex["chunk_records"]}
    assert all(ran_on[i] != killed["worker"] for i in again)
    assert sorted(ran_on) == list(range(6))  # every chunk ran to the end once


def _wait(what: str, ok: Any, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not ok():
        assert time.monotonic() < deadline, f"timed out waiting until {what}"
        time.sleep(0.02)


def test_a_finished_chunk_lost_with_its_worker_before_it_was_read_runs_again(
    cluster: Any, small_sweep: SweepDefinition, local_payload: dict[str, Any],
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    """The race CI once hit: chunks finish, the executor hands the first on, and while it is
    with the caller the workers holding the others' results die. Those chunks are computed
    again on the restarted workers; the sweep neither stops nor loses them."""
    from distributed import Client

    import sim_core.sweep.executor as executor_module

    tasks = make_tasks(small_sweep, design_points(small_sweep), 1)
    executor = DaskExecutor(cluster.scheduler_address)

    def mine() -> list[Any]:
        futures = executor.client.futures.items()
        return [f for k, f in futures if str(k).startswith("sweep-chunk-")]

    def finished() -> bool:
        return len(mine()) == len(tasks) and all(f.status == "finished" for f in mine())

    def every_chunk_finished(_poll_s: float) -> None:
        _wait("every chunk has finished", finished)

    # the executor's look at the cluster lasts until every chunk has finished: it then hands
    # the first one on with the others' results still on the workers
    monkeypatch.setattr(executor_module, "time", SimpleNamespace(
        perf_counter=time.perf_counter, sleep=every_chunk_finished))  # fmt: skip
    with executor, Client(cluster.scheduler_address, set_as_default=False) as watcher:
        _wait("both workers are up", lambda: len(watcher.scheduler_info()["workers"]) == 2)
        pids = watcher.run(os.getpid)
        chunks = executor.run(run_chunk, tasks)
        first_index, first = next(chunks)
        for pid in pids.values():  # no worker is left to compute them again at once
            os.kill(pid, signal.SIGKILL)
        _wait("the executor's client saw the results go",
              lambda: sum(f.status == "lost" for f in mine()) == len(tasks))  # fmt: skip
        rest = list(chunks)
    got = {first_index: first} | dict(rest)
    assert sorted(got) == list(range(len(tasks)))
    variants = {v["variant"]: v for out in got.values() for v in out["variants"]}
    assert [variants[i]["results"] for i in sorted(variants)] == [
        v["results"] for v in local_payload["variants"]
    ]
    lost = sorted(e["chunk"] for e in executor.record.events if e["event"] == "result_lost")
    assert lost == sorted(set(range(len(tasks))) - {first_index}), executor.record.events
    assert all(got[i]["worker"] not in pids for i in lost)  # computed again on new workers


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_scheduler_that_is_down_fails_before_anything_runs(
    small_sweep: SweepDefinition,
) -> None:
    address = f"tcp://127.0.0.1:{_free_port()}"
    progress: list[int] = []
    with pytest.raises(SchedulerUnavailable) as info:
        run_sweep(
            small_sweep, DaskExecutor(address, connect_timeout_s=2.0),
            on_progress=lambda done, *_: progress.append(done),
        )  # fmt: skip
    assert info.value.field == "--scheduler"
    assert f"cannot reach the Dask scheduler at {address}" in str(info.value)
    assert progress == []
    with pytest.raises(ExecutorError, match="--scheduler: give the scheduler as tcp://HOST:PORT"):
        DaskExecutor("localhost")
    with pytest.raises(ExecutorError, match="--workers: give at least 1 worker"):
        LocalExecutor(0)


def _job(tmp_path: Path, scheduler: str | None) -> RunJob:
    reference: dict[str, Any] = {"preset": "conventional_midsize", "overrides": {}, "name": "ref",
                 "variant_id": None}  # fmt: skip
    return RunJob(
        run_id=1, preset="fcv_midsize", overrides={"vehicle.mass_kg": 1900},
        conditions=["tip_30_at_25"], vehicle={"name": "heavy"}, traces_dir=tmp_path,
        progress_interval_s=0.0, reference=reference, scheduler=scheduler,
    )  # fmt: skip


def test_batch_runs_use_the_same_executor_on_the_cluster(cluster: Any, tmp_path: Path) -> None:
    import numpy as np

    here, there = tmp_path / "here", tmp_path / "there"
    seen: list[float] = []
    local = execute_job(_job(here, None), seen.append)
    remote = execute_job(_job(there, cluster.scheduler_address), lambda p: None)
    assert remote.results == local.results
    assert remote.results["reference"]["vehicle"]["name"] == "ref"
    assert local.traces == remote.traces == {"tip_30_at_25": "runs/1/tip_30_at_25.npz"}
    with (
        np.load(here / "runs/1/tip_30_at_25.npz") as a,
        np.load(there / "runs/1/tip_30_at_25.npz") as b,
    ):
        assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files)
    # in this process progress runs through the vehicle's half, then the reference's
    assert seen == sorted(seen) and seen[-1] == 1.0 and any(0.0 < p < 0.5 for p in seen)
    with pytest.raises(SchedulerUnavailable, match="STUDIO_DASK_SCHEDULER: cannot reach"):
        execute_job(_job(tmp_path, f"tcp://127.0.0.1:{_free_port()}"), lambda p: None)


def test_the_studio_setting_names_the_scheduler(monkeypatch: pytest.MonkeyPatch) -> None:
    from backend.settings import Settings

    monkeypatch.setenv("STUDIO_DASK_SCHEDULER", "tcp://127.0.0.1:8786")
    assert Settings().dask_scheduler == "tcp://127.0.0.1:8786"
    monkeypatch.setenv("STUDIO_DASK_SCHEDULER", " ")
    assert Settings().dask_scheduler is None
    monkeypatch.delenv("STUDIO_DASK_SCHEDULER")
    assert Settings().dask_scheduler is None
