"""Where a sweep's chunks run: this process, a local process pool, or a Dask cluster.

One interface (:class:`Executor`): ``run(fn, tasks)`` calls ``fn(task, progress)`` for every
task and yields ``(index, result)`` as each finishes; ``record`` says afterwards what happened
(which workers, which chunk ran where, lost workers and rescheduled chunks).

* :class:`LocalExecutor`: ``workers`` processes (spawned; default one per core) of a
  :class:`concurrent.futures.ProcessPoolExecutor`, or, with ``workers=1``, this process (then
  ``fn`` gets a ``progress`` callback; elsewhere it gets None).
* :class:`DaskExecutor`: the tasks of a ``distributed.Client`` on the scheduler at
  ``tcp://host:port``. A scheduler that cannot be reached fails at :meth:`~Executor.__enter__`
  with :class:`SchedulerUnavailable` before anything runs. A worker that dies mid-sweep costs
  only its chunks: Dask reschedules them on the others (a task involved in three worker deaths
  fails the sweep, Dask's ``allowed-failures``); the record lists the lost worker and the
  chunks that ran again. The workers import ``sim_core`` (it must be installed on them) and
  load numba's compiled kernel from its on-disk cache once per process
  (:func:`sim_core.sweep.chunk.ensure_kernel`), never per task.

:func:`executor_for` picks one: Dask when a scheduler address is given (``--scheduler``, or the
environment variable :data:`SCHEDULER_ENV`, the studio's ``STUDIO_DASK_SCHEDULER`` setting),
else local. :func:`chunk_variants` sizes chunks by memory.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
import os
import re
import socket
import time
import uuid
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any, Self, TypeVar

SCHEDULER_ENV = "STUDIO_DASK_SCHEDULER"
MEMORY_SHARE = 0.25  # of a worker's memory one chunk may take (traces are kept until measured)
POLL_S = 0.25  # how often the Dask executor looks at the cluster while chunks run

T = TypeVar("T")
R = TypeVar("R")
Progress = Callable[[float], None]
TaskFn = Callable[[T, Progress | None], R]


class ExecutorError(RuntimeError):
    """The executor could not run the tasks; ``field`` names the option to blame, if any."""

    def __init__(self, message: str, field: str = "") -> None:
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}" if field else message)


class SchedulerUnavailable(ExecutorError):
    """The Dask scheduler could not be reached (nothing ran)."""


@dataclass
class ExecutionRecord:
    """What happened while the tasks ran: the record a sweep reports."""

    executor: str
    scheduler: str | None = None
    workers: int = 0
    events: list[dict[str, Any]] = field(default_factory=list)
    rescheduled: list[dict[str, Any]] = field(default_factory=list)

    def event(self, t0: float, kind: str, **info: Any) -> None:
        self.events.append({"t_s": round(time.perf_counter() - t0, 3), "event": kind, **info})

    def to_json(self) -> dict[str, Any]:
        return {
            "executor": self.executor,
            "scheduler": self.scheduler,
            "workers": self.workers,
            "events": list(self.events),
            "rescheduled_chunks": list(self.rescheduled),
        }


class Executor(ABC):
    """Runs tasks somewhere; a context manager (enter before :meth:`run`)."""

    record: ExecutionRecord

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:  # fmt: skip
        self.close(abandon=exc_type is not None)

    @abstractmethod
    def close(self, abandon: bool = False) -> None:
        """Release processes or connections; ``abandon``: stop running tasks too (an error or
        an interrupt: their results are not wanted)."""

    @property
    @abstractmethod
    def workers(self) -> int:
        """How many tasks run at once."""

    @abstractmethod
    def memory_per_worker_bytes(self) -> int:
        """Memory one running task may count on."""

    @abstractmethod
    def run(
        self, fn: TaskFn[T, R], tasks: Sequence[T], progress: Progress | None = None
    ) -> Iterator[tuple[int, R]]:
        """Yield ``(index, fn(tasks[index], …))`` as each task finishes. ``progress`` (0..1 of
        all tasks) is fed from inside the tasks where they run in this process."""


def available_memory_bytes() -> int:
    """The memory available to new work on this machine (``MemAvailable``), or all of it."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def cpu_count() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class LocalExecutor(Executor):
    """``workers`` spawned processes on this machine, or this process for ``workers=1``."""

    def __init__(self, workers: int | None = None) -> None:
        n = cpu_count() if workers is None else workers
        if n < 1:
            raise ExecutorError(f"give at least 1 worker, got {n}", "--workers")
        self._n = n
        self._pool: cf.ProcessPoolExecutor | None = None
        self.record = ExecutionRecord("local" if n > 1 else "in-process", workers=n)

    @property
    def workers(self) -> int:
        return self._n

    def memory_per_worker_bytes(self) -> int:
        return available_memory_bytes() // self._n

    def close(self, abandon: bool = False) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if abandon:  # a chunk can run for minutes: end the worker processes now
            for process in list(getattr(pool, "_processes", {}).values()):
                process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)

    def run(
        self, fn: TaskFn[T, R], tasks: Sequence[T], progress: Progress | None = None
    ) -> Iterator[tuple[int, R]]:
        if self._n == 1:
            yield from self._run_here(fn, tasks, progress)
            return
        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(
                max_workers=self._n, mp_context=multiprocessing.get_context("spawn")
            )
        futures = {self._pool.submit(fn, task, None): i for i, task in enumerate(tasks)}
        try:
            for future in cf.as_completed(futures):
                try:
                    result = future.result()
                except cf.process.BrokenProcessPool as exc:
                    raise ExecutorError(
                        f"a local worker process died ({exc}); the sweep stopped"
                    ) from None
                yield futures[future], result
        finally:
            for future in futures:
                future.cancel()

    @staticmethod
    def _run_here(
        fn: TaskFn[T, R], tasks: Sequence[T], progress: Progress | None
    ) -> Iterator[tuple[int, R]]:
        n = len(tasks)
        for i, task in enumerate(tasks):
            report = None
            if progress is not None:

                def report(f: float, i: int = i) -> None:
                    progress((i + f) / n)

            yield i, fn(task, report)


_ADDRESS = re.compile(
    r"^(?P<scheme>[a-z][a-z0-9+.-]*)://(?P<host>\[[^\]]+\]|[^:/\s]+):(?P<port>\d+)$"
)


def check_scheduler_address(address: str, field: str = "--scheduler") -> str:
    """``address`` if it is ``scheme://host:port`` (tcp://127.0.0.1:8786), else ExecutorError."""
    text = address.strip()
    match = _ADDRESS.match(text)
    if match is None or not 0 < int(match["port"]) < 65536:
        raise ExecutorError(f"give the scheduler as tcp://HOST:PORT, got {address!r}", field)
    return text


class DaskExecutor(Executor):
    """The tasks of a ``distributed.Client`` connected to the scheduler at ``address``."""

    def __init__(
        self, address: str, connect_timeout_s: float = 10.0, field: str = "--scheduler"
    ) -> None:
        self.address = check_scheduler_address(address, field)
        self._field = field
        self._timeout = connect_timeout_s
        self._client: Any = None  # a distributed.Client (distributed's API is untyped)
        self.record = ExecutionRecord("dask", scheduler=self.address)

    def __enter__(self) -> Self:
        self._connect()
        return self

    def _probe(self) -> None:
        """A plain TCP connection first: a scheduler that is down fails here, in one line."""
        match = _ADDRESS.match(self.address)
        assert match is not None
        if match["scheme"] not in ("tcp", "tls"):
            return
        host = match["host"].strip("[]")
        try:
            with socket.create_connection((host, int(match["port"])), timeout=self._timeout):
                pass
        except OSError as exc:
            reason = exc.strerror or str(exc) or type(exc).__name__
            raise SchedulerUnavailable(
                f"cannot reach the Dask scheduler at {self.address} ({reason}); nothing ran",
                self._field,
            ) from None

    def _connect(self) -> None:
        if self._client is not None:
            return
        self._probe()
        import distributed

        client_type: Any = distributed.Client  # untyped constructor
        try:
            self._client = client_type(self.address, timeout=self._timeout, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise SchedulerUnavailable(
                f"cannot reach the Dask scheduler at {self.address} ({exc}); nothing ran",
                self._field,
            ) from None
        self.record.workers = self.workers

    @property
    def client(self) -> Any:
        """The ``distributed.Client`` (connected on first use)."""
        self._connect()
        return self._client

    def close(self, abandon: bool = False) -> None:
        if self._client is not None:  # pending tasks were cancelled by run()
            self._client.close()
            self._client = None

    def _worker_info(self) -> dict[str, Any]:
        info: dict[str, Any] = self.client.scheduler_info(n_workers=-1)["workers"]
        return info

    @property
    def workers(self) -> int:
        return sum(int(w.get("nthreads", 1)) for w in self._worker_info().values())

    def memory_per_worker_bytes(self) -> int:
        per = [
            int(w["memory_limit"]) // max(int(w.get("nthreads", 1)), 1)
            for w in self._worker_info().values()
            if w.get("memory_limit")
        ]
        return min(per) if per else available_memory_bytes()

    def run(
        self, fn: TaskFn[T, R], tasks: Sequence[T], progress: Progress | None = None
    ) -> Iterator[tuple[int, R]]:
        from distributed.scheduler import KilledWorker

        client = self.client
        t0 = time.perf_counter()
        prefix = f"sweep-chunk-{uuid.uuid4().hex[:8]}"
        futures: list[Any] = [
            client.submit(fn, task, None, key=f"{prefix}-{i}", pure=False)
            for i, task in enumerate(tasks)
        ]
        index = {f.key: i for i, f in enumerate(futures)}
        processing = self._processing(index)
        for worker in sorted(processing):
            self.record.event(t0, "worker", worker=worker)
        pending = set(range(len(futures)))
        try:
            while pending:
                done = [i for i in pending if futures[i].done()]
                for i in done:
                    future = futures[i]
                    if future.status in ("lost", "pending"):
                        # finished, then its result went with its worker before it was read
                        # (while an earlier chunk was being handed on): the scheduler computes
                        # it again because this client still holds the future
                        self.record.event(t0, "result_lost", chunk=i)
                        continue
                    pending.discard(i)
                    if future.status == "finished":
                        yield i, future.result()
                        continue
                    exc = future.exception() if future.status == "error" else None
                    if isinstance(exc, KilledWorker):
                        raise ExecutorError(
                            f"chunk {i} was on a worker each time one died and Dask gave up "
                            f"on it (allowed-failures: {exc}); the sweep stopped"
                        )
                    if exc is not None:
                        raise exc
                    raise ExecutorError(
                        f"chunk {i} was {future.status} by the Dask cluster (scheduler lost?)"
                    )
                if pending and not done:
                    time.sleep(POLL_S)
                    processing = self._watch(t0, processing, index)
            self.record.rescheduled = self._rescheduled(index)
        finally:
            client.cancel([futures[i] for i in pending], force=True)

    def _processing(self, index: dict[Any, int]) -> dict[str, list[int]]:
        """Per worker, the chunks the scheduler has handed it (running or about to)."""
        try:
            raw = self.client.processing()
        except OSError:
            return {}
        return {w: sorted(index[k] for k in keys if k in index) for w, keys in raw.items()}

    def _watch(
        self, t0: float, before: dict[str, list[int]], index: dict[Any, int]
    ) -> dict[str, list[int]]:
        now = self._processing(index)
        if not now and before:
            return before  # the scheduler did not answer this time
        for worker in sorted(set(before) - set(now)):
            self.record.event(t0, "worker_lost", worker=worker, chunks=before[worker])
        for worker in sorted(set(now) - set(before)):
            self.record.event(t0, "worker_joined", worker=worker)
        return now

    def _rescheduled(self, index: dict[Any, int]) -> list[dict[str, Any]]:
        """Chunks that were on a worker when it died (Dask's ``suspicious`` count) and ran
        again elsewhere."""
        keys = list(index)
        try:
            counts: dict[Any, int] = self.client.run_on_scheduler(
                lambda dask_scheduler, keys: {
                    k: dask_scheduler.tasks[k].suspicious
                    for k in keys
                    if k in dask_scheduler.tasks and dask_scheduler.tasks[k].suspicious
                },
                keys=keys,
            )
        except (OSError, TimeoutError):
            return []
        return [
            {"chunk": index[k], "lost_workers": int(v)}
            for k, v in sorted(counts.items(), key=lambda kv: index[kv[0]])
        ]


def scheduler_from_environment() -> str | None:
    """The scheduler address in :data:`SCHEDULER_ENV`, or None when unset or empty."""
    value = os.environ.get(SCHEDULER_ENV, "").strip()
    return value or None


def executor_for(
    scheduler: str | None, workers: int | None = None, field: str = "--scheduler"
) -> Executor:
    """A :class:`DaskExecutor` for ``scheduler``, else a :class:`LocalExecutor` of
    ``workers`` processes."""
    if scheduler:
        return DaskExecutor(scheduler, field=field)
    return LocalExecutor(workers)


def chunk_variants(
    variants: int, vehicles_per_variant: int, bytes_per_vehicle: int, workers: int,
    memory_per_worker: int, per_worker: int = 4,
) -> int:  # fmt: skip
    """Variants per chunk: as many as fit in :data:`MEMORY_SHARE` of a worker's memory (at least
    one), and few enough that every worker gets about ``per_worker`` chunks."""
    by_memory = int(MEMORY_SHARE * memory_per_worker) // max(
        vehicles_per_variant * bytes_per_vehicle, 1
    )
    balanced = math.ceil(variants / max(workers * per_worker, 1))
    return max(1, min(by_memory, balanced))
