"""Model speed at dt = 1 ms: one vehicle (the real-time driver) and a large batch (sweeps), for
the fuel cell vehicle and, for comparison, the conventional reference vehicle.

Compilation is warmed up first and excluded. Figures are wall-clock on this machine, one core;
the batch and executor figures are the best of ``repeat`` measurements (as :mod:`timeit`
advises: other load on the machine only ever slows a run down, so the fastest is the closest to
what the code itself costs; the single-vehicle figures are long enough as they are). With
``workers``, the fuel cell batch also runs in chunks on that many processes of the local
executor (:class:`sim_core.sweep.LocalExecutor`, as a sweep's chunks do), its workers started
and their kernel loaded first.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim_core.conditions import select_conditions
from sim_core.model import VehicleModel
from sim_core.params import VehicleParams, load_vehicle

DT_S = 0.001


def _timed(fn: Callable[[], object]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _timed_cpu(fn: Callable[[], object]) -> tuple[float, float]:
    """(wall seconds, this process's CPU seconds) of ``fn()``."""
    c0 = time.process_time()
    wall = _timed(fn)
    return wall, time.process_time() - c0


def _bench_vehicle(
    params: VehicleParams, batch_n: int, seconds: float, repeat: int = 1
) -> dict[str, float]:
    steps = round(seconds / DT_S)

    one = VehicleModel(params, n=1, dt_s=DT_S)
    one.reset(50.0)
    one.step(0.3, 0.0, n_steps=10)  # warm-up (compiled code is cached on disk)

    def single_steps() -> None:
        for _ in range(steps):
            one.step(0.3, 0.0)

    def single_ticks() -> None:
        for _ in range(steps // 10):
            one.step(0.3, 0.0, n_steps=10)

    wall_step = _timed(single_steps)
    wall_tick = _timed(single_ticks)

    batch = VehicleModel(params, n=batch_n, dt_s=DT_S)
    speeds = np.linspace(0.0, 120.0, batch_n)
    throttle = np.linspace(0.0, 1.0, batch_n)
    batch_seconds = min(seconds, 5.0)
    batch_ticks = round(batch_seconds / (10 * DT_S))

    def batch_run() -> None:
        for _ in range(batch_ticks):
            batch.step(throttle, 0.0, n_steps=10)

    def measured() -> tuple[float, float]:
        batch.reset(speeds)  # every run from the same states (the reset is not timed)
        return _timed_cpu(batch_run)

    wall_batch, cpu_batch = min(measured() for _ in range(repeat))

    from sim_core.matrix import run_matrix

    conds = select_conditions("all")
    run_matrix(params, conds[:1])  # warm-up
    wall_matrix = _timed(lambda: run_matrix(params, conds))
    return {
        "dt_s": DT_S,
        "single_realtime_factor": round(seconds / wall_step, 1),
        "single_realtime_factor_10ms_ticks": round(seconds / wall_tick, 1),
        "single_us_per_step": round(wall_step / steps * 1e6, 3),
        "batch_n": batch_n,
        "batch_sim_s_per_wall_s": round(batch_n * batch_seconds / wall_batch, 1),
        "batch_ns_per_vehicle_step": round(wall_batch / (batch_n * batch_ticks * 10) * 1e9, 1),
        # per second of this process's CPU time: what a core of its own gives on a loaded machine
        "batch_sim_s_per_cpu_s": round(batch_n * batch_seconds / cpu_batch, 1),
        "matrix_conditions": len(conds),
        "matrix_wall_s": round(wall_matrix, 3),
    }


@dataclass(frozen=True)
class BatchChunk:
    """Vehicles ``first`` to ``first + n`` of the bench's batch of ``batch_n``, stepped for
    ``seconds`` in the process the chunk runs in (picklable)."""

    params: VehicleParams
    batch_n: int
    first: int
    n: int
    seconds: float


def run_batch_chunk(
    task: BatchChunk, progress: Callable[[float], None] | None = None
) -> dict[str, Any]:
    """Drive one :class:`BatchChunk` like the one-process batch (the same speeds and throttles
    for its vehicles); returns its ``sim_s``, ``wall_s``, ``cpu_s`` (its process's CPU time)
    and the worker's ``pid``."""
    speeds = np.linspace(0.0, 120.0, task.batch_n)[task.first : task.first + task.n]
    throttle = np.linspace(0.0, 1.0, task.batch_n)[task.first : task.first + task.n]
    batch = VehicleModel(task.params, n=task.n, dt_s=DT_S)
    batch.reset(speeds)
    ticks = max(round(task.seconds / (10 * DT_S)), 1)

    def run() -> None:
        for _ in range(ticks):
            batch.step(throttle, 0.0, n_steps=10)

    wall, cpu = _timed_cpu(run)
    return {"sim_s": task.n * ticks * 10 * DT_S, "wall_s": wall, "cpu_s": cpu, "pid": os.getpid()}


def _bench_executor(
    params: VehicleParams, batch_n: int, seconds: float, workers: int, repeat: int = 1,
    chunks_per_worker: int = 4,
) -> dict[str, Any]:  # fmt: skip
    """The batch in chunks (``chunks_per_worker`` each, four as a sweep cuts its variants by
    default: :func:`sim_core.sweep.executor.chunk_variants`) on ``workers`` processes of the local
    executor:
    its simulated seconds per wall second from the first chunk handed over to the last result
    back (the workers started and their kernel loaded before), and the share of that time the
    chunks had a CPU."""
    from sim_core.sweep import LocalExecutor

    per_chunk = max(1, -(-batch_n // (chunks_per_worker * workers)))
    batch_seconds = min(seconds, 5.0)
    tasks = [
        BatchChunk(params, batch_n, first, min(per_chunk, batch_n - first), batch_seconds)
        for first in range(0, batch_n, per_chunk)
    ]
    with LocalExecutor(workers) as executor:
        # warm-up: each process starts and loads the kernel on a chunk of its own (the first
        # one's start-up takes long enough for every process to be handed one)
        warm = [BatchChunk(params, batch_n, 0, 1, 0.5)] * (2 * workers)
        started = {r["pid"] for _, r in executor.run(run_batch_chunk, warm)}
        runs = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            done = [r for _, r in executor.run(run_batch_chunk, tasks)]
            runs.append((time.perf_counter() - t0, done))
        wall, results = min(runs, key=lambda run: run[0])
    busy: dict[int, float] = {}  # per worker process, the time its chunks ran
    for r in results:
        busy[r["pid"]] = busy.get(r["pid"], 0.0) + r["wall_s"]
    return {
        "executor_workers": workers,
        "executor_processes_used": len(started | set(busy)),
        "executor_chunks": len(tasks),
        "executor_batch_sim_s_per_wall_s": round(sum(r["sim_s"] for r in results) / wall, 1),
        # the wall time beyond the busiest worker's chunks: handing tasks and results over
        "executor_overhead_s": round(wall - max(busy.values()), 3),
        # the share of workers x wall time the chunks had a CPU (below 1: other load)
        "executor_cpu_share": round(sum(r["cpu_s"] for r in results) / (workers * wall), 2),
    }


def run_bench(
    batch_n: int = 1000,
    seconds: float = 20.0,
    vehicle: str = "fcv_midsize",
    compare: str | None = "conventional_midsize",
    workers: int | None = None,
    repeat: int = 3,
    chunks_per_worker: int = 4,
) -> dict[str, Any]:
    """Benchmark figures (the ``bench`` CLI's JSON keys) of ``vehicle``; with ``compare``, the
    same figures of that vehicle too (keys prefixed with its powertrain, e.g.
    ``conventional_batch_ns_per_vehicle_step``) and its cost per step relative to ``vehicle``'s
    (``<powertrain>_cost_ratio_single`` and ``..._batch``). With ``workers``, the batch on that
    many processes of the local executor too (``executor_*`` keys; ``executor_speedup``: its
    simulated seconds per wall second over the one-process batch's). The batch figures are the
    best of ``repeat`` runs."""
    if batch_n < 1:
        raise ValueError("batch_n must be at least 1")
    if seconds <= 0:
        raise ValueError("seconds must be positive")
    if workers is not None and workers < 1:
        raise ValueError("workers must be at least 1")
    if repeat < 1:
        raise ValueError("repeat must be at least 1")
    if chunks_per_worker < 1:
        raise ValueError("chunks_per_worker must be at least 1")
    params = load_vehicle(vehicle)
    out: dict[str, Any] = {"vehicle": vehicle, **_bench_vehicle(params, batch_n, seconds, repeat)}
    if workers is not None:
        out |= _bench_executor(params, batch_n, seconds, workers, repeat, chunks_per_worker)
        out["executor_speedup"] = round(
            out["executor_batch_sim_s_per_wall_s"] / out["batch_sim_s_per_wall_s"], 2
        )
    if compare is None:
        return out
    other = load_vehicle(compare)
    prefix = other.powertrain if other.powertrain != params.powertrain else compare
    figures = _bench_vehicle(other, batch_n, seconds, repeat)
    out[f"{prefix}_vehicle"] = compare
    for key in ("single_us_per_step", "single_realtime_factor", "batch_ns_per_vehicle_step",
                "batch_sim_s_per_wall_s", "matrix_wall_s"):  # fmt: skip
        out[f"{prefix}_{key}"] = figures[key]
    out[f"{prefix}_cost_ratio_single"] = round(
        figures["single_us_per_step"] / out["single_us_per_step"], 2
    )
    out[f"{prefix}_cost_ratio_batch"] = round(
        figures["batch_ns_per_vehicle_step"] / out["batch_ns_per_vehicle_step"], 2
    )
    return out
