"""One drive inside the sim host: model, cruise assist, road, recording and lateness.

Timing. The loop runs one tick of every active drive every :data:`TICK_S` (10 ms, 100 Hz): the
newest pedal input is applied, the model advances by :data:`STEPS_PER_TICK` fixed steps of
:data:`DT_S` = 1 ms, the tick is recorded.

Pedals. No input for :data:`INPUT_TIMEOUT_S` (or the slot cleared because the socket closed)
→ both pedals 0: the car coasts, it never keeps the last throttle. With the cruise assist on,
the :class:`~backend.drive.cruise.CruiseAssist` drives the pedals until the first pedal input
with either pedal above :data:`HANDOVER_PEDAL`.

Road. Drives of conditions marked ``road_disturbance`` (uniform speed) get the headless
matrix's seeded road (``RoadDisturbance``) with the matrix's default seed
(:func:`seeded_road`), so every evaluator and variant meets the same road.

Recording. Every tick appends one row: all ``sim_core.layout.STATE_FIELDS`` plus the applied
``throttle`` and ``brake`` (0..1), i.e. a uniform 100 Hz trace whose ``time_s`` is the
simulated time since the drive started. The stored trace (:func:`trace_of` with the vehicle's
powertrain) keeps only the state fields that apply to the vehicle's powertrain
(:func:`record_fields`): a conventional car's trace has no fuel cell columns, a fuel cell car's
no engine columns. Recording chunks are made ready outside ticks and
reused (:class:`ChunkPool`), so a tick never touches memory that is not resident yet.
"""

from __future__ import annotations

import contextlib
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, NamedTuple, overload

import numpy as np

from backend.drive.cruise import CruiseAssist
from backend.simhost.slots import PedalSample
from backend.simhost.system import ready
from backend.simhost.timeline import LatenessStats
from sim_core.layout import POWERTRAIN_STATE_FIELDS, STATE_FIELDS, STATE_INDEX
from sim_core.model import VehicleModel
from sim_core.params import VehicleParams
from sim_core.road import RoadDisturbance

if TYPE_CHECKING:
    # Only the type: the sim host does not import the web side's message schemas.
    from backend.drive.messages import NoticeCode

TICK_S = 0.010
DT_S = 0.001
STEPS_PER_TICK = round(TICK_S / DT_S)
STREAM_EVERY_TICKS = 2  # 50 Hz state stream, plus the tick that first applies a new input
INPUT_TIMEOUT_S = 0.20  # < 250 ms: pedals are zero within 250 ms of the last input
HANDOVER_PEDAL = 0.02
MAX_DRIVE_S = 600.0
ROAD_SEED = 2024  # the headless matrix's default seed: the same road for every drive
DISPLAY_JERK_CUTOFF_HZ = 5.0  # low-pass on acceleration before the displayed jerk
RECORD_FIELDS: tuple[str, ...] = (*STATE_FIELDS, "throttle", "brake")
_COL_THROTTLE = len(STATE_FIELDS)
_COL_BRAKE = _COL_THROTTLE + 1
CHUNK_TICKS = 6000  # recording grows in 60 s chunks
NEXT_CHUNK_AHEAD_TICKS = 500  # a drive's next recording chunk is made ready 5 s ahead
POOL_KEEP = 32  # ready recording chunks kept for reuse (~100 MiB)
_I = STATE_INDEX


class DisplayJerk:
    """Jerk for gauges (m/s³): derivative of acceleration low-passed at one tick per call.

    The model's own ``jerk_mps3`` is the raw 1 ms difference and carries solver noise; the
    recorded trace keeps it unfiltered (the metrics filter it their own way).
    """

    def __init__(self, tick_s: float, cutoff_hz: float = DISPLAY_JERK_CUTOFF_HZ) -> None:
        tau = 1.0 / (2.0 * np.pi * cutoff_hz)
        self._alpha = tick_s / (tau + tick_s)
        self._tick_s = tick_s
        self._accel: float | None = None
        self.value = 0.0

    def update(self, accel_mps2: float) -> float:
        """Feed one tick's acceleration (m/s², + forward); the filtered jerk."""
        if self._accel is None:
            self._accel = accel_mps2
        previous = self._accel
        self._accel = previous + self._alpha * (accel_mps2 - previous)
        self.value = (self._accel - previous) / self._tick_s
        return self.value


class ChunkPool:
    """Recording chunks (:data:`CHUNK_TICKS` rows of ``RECORD_FIELDS``) made ready ahead.

    A fresh buffer costs a page fault for every 4 KiB when it is first written: at 100 Hz,
    eight drives would fault a page in about 100 times a second inside their ticks, and on a
    virtual machine a page the host has to supply can hold the virtual CPU for milliseconds.
    So chunks are allocated and written once outside ticks (a drive's first chunk when it is
    built, its next one a few seconds before it is needed, at most one new chunk per gap
    between ticks), and an ended drive's chunks are reused once they have been sent.
    """

    def __init__(self, keep: int = POOL_KEEP) -> None:
        self._free: deque[np.ndarray] = deque()  # given back by the sender thread
        self.keep = keep
        self.made = 0
        self.budget = 1  # new chunks that may still be made before the next tick

    @overload
    def take(self, *, may_make: Literal[True] = ...) -> np.ndarray: ...
    @overload
    def take(self, *, may_make: bool) -> np.ndarray | None: ...
    def take(self, *, may_make: bool = True) -> np.ndarray | None:
        """A ready chunk: a reused one, else a new one (None when ``may_make`` is false and
        the gap's budget is spent)."""
        with contextlib.suppress(IndexError):
            return self._free.popleft()
        if not may_make and self.budget <= 0:
            return None
        self.budget -= 1
        self.made += 1
        return ready(np.empty((CHUNK_TICKS, len(RECORD_FIELDS))))

    def give(self, chunks: list[np.ndarray]) -> None:
        """Chunks that are no longer used (kept up to :attr:`keep` for reuse)."""
        for chunk in chunks:
            if len(self._free) < self.keep and chunk.shape == (CHUNK_TICKS, len(RECORD_FIELDS)):
                self._free.append(chunk)

    @property
    def free(self) -> int:
        """Ready chunks waiting to be used."""
        return len(self._free)


def seeded_road(params: VehicleParams) -> RoadDisturbance:
    """The headless matrix's seeded road (:data:`ROAD_SEED`) under a car of ``params``."""
    return RoadDisturbance([ROAD_SEED], np.array([params.vehicle.wheelbase_m]))


class TickOut(NamedTuple):
    """What one tick of one drive hands to the web process (streamed state and notices)."""

    drive: int
    row: bytes  # the state after the tick, float64 in STATE_FIELDS order
    throttle: float
    brake: float
    cruise: bool
    lost: bool
    echo_t_ms: float | None
    # the pedal message this tick is the first to apply: when it reached the web process
    # (time.perf_counter(), CLOCK_MONOTONIC: any process); None when the input is not new
    fresh_received_s: float | None
    lateness_s: float
    jerk_mps3: float
    stream: bool  # send this state to the socket (every other tick and fresh inputs)
    notices: tuple[tuple[NoticeCode, str], ...]


@dataclass(frozen=True)
class DriveSpec:
    """What the sim host needs to start a drive."""

    drive: int
    slot: int
    params: VehicleParams
    target_speed_mps: float  # the cruise assist's target: the condition's initial speed
    road_disturbance: bool
    cruise_assist: bool
    max_drive_s: float = MAX_DRIVE_S


class DriveSim:
    """One drive inside the sim host: model, cruise assist, road, recording, lateness."""

    def __init__(self, spec: DriveSpec, scheduling: str, pool: ChunkPool | None = None) -> None:
        self.spec = spec
        self.model = VehicleModel(spec.params, n=1, dt_s=DT_S)
        self.model.reset(speed_kph=0.0)
        self.cruise = spec.cruise_assist
        self.ticks = 0
        self.max_ticks = round(spec.max_drive_s / TICK_S)
        self.lateness = LatenessStats(TICK_S, scheduling, capacity=self.max_ticks)
        self.pool = pool if pool is not None else ChunkPool(keep=0)
        self._next_chunk: np.ndarray | None = self.pool.take()
        self.sample: PedalSample | None = None
        self.end: tuple[bool, str] | None = None  # (store, reason) once the drive is over
        self._chunks: list[np.ndarray] = []
        self._assist: CruiseAssist | None = None
        self._jerk = DisplayJerk(TICK_S)
        self._road = seeded_road(spec.params) if spec.road_disturbance else None
        self._road_next: dict[str, np.ndarray] | None = None
        self._lost_reported = False
        self._last_seq = 0

    def _pedals(self, sample: PedalSample | None, now: float) -> tuple[float, float, bool]:
        """Throttle and brake from the newest input; zero when it is missing or stale."""
        if sample is None or now - sample.received_s > INPUT_TIMEOUT_S:
            return 0.0, 0.0, True
        return sample.throttle, sample.brake, False

    def tick(self, now: float, late_s: float, sample: PedalSample | None) -> TickOut | None:
        """Run one tick with the newest ``sample``; what to hand on (None: nothing)."""
        self.lateness.add(late_s)
        self.sample = sample
        notices: list[tuple[NoticeCode, str]] = []
        throttle, brake, lost = self._pedals(sample, now)
        if lost and not self._lost_reported and self._last_seq:
            notices.append(("input_lost", "no pedal input: pedals released, the car coasts"))
            self._lost_reported = True
        elif not lost and self._lost_reported:
            notices.append(("input_back", "pedal input is back"))
            self._lost_reported = False
        fresh = sample is not None and sample.seq != self._last_seq
        if sample is not None:
            self._last_seq = sample.seq
        model = self.model
        x = model.x[0]
        if self.cruise:
            if not lost and max(throttle, brake) > HANDOVER_PEDAL:
                self.cruise = False
                self._assist = None
                notices.append(("cruise_handover", "cruise assist off: you have the pedals"))
            else:
                if self._assist is None:
                    self._assist = CruiseAssist(
                        target_mps=self.spec.target_speed_mps,
                        reference_mps=float(x[_I["speed_mps"]]),
                    )
                throttle, brake = self._assist.command(
                    float(x[_I["speed_mps"]]), float(x[_I["accel_mps2"]]), TICK_S
                )
        elif self._assist is not None:
            self._assist = None
        if self._road is not None:
            if self._road_next is None:
                self.prepare()
            model.set_road(**self._road_next)  # type: ignore[arg-type]
            self._road_next = None
        model.step(throttle, brake, n_steps=STEPS_PER_TICK)

        k = self.ticks % CHUNK_TICKS
        if k == 0:
            chunk, self._next_chunk = self._next_chunk, None
            self._chunks.append(chunk if chunk is not None else self.pool.take())
        row = self._chunks[-1][k]
        row[:_COL_THROTTLE] = x
        row[_COL_THROTTLE] = throttle
        row[_COL_BRAKE] = brake
        self.ticks += 1
        jerk = self._jerk.update(float(x[_I["accel_mps2"]]))
        if self.ticks >= self.max_ticks:
            limit = f"the drive reached its {self.spec.max_drive_s:g} s limit"
            notices.append(("time_limit", limit))
            self.end = (True, "time_limit")
        stream = fresh or self.ticks % STREAM_EVERY_TICKS == 0
        if not (stream or notices):
            return None
        return TickOut(
            drive=self.spec.drive,
            row=x.tobytes(),
            throttle=throttle,
            brake=brake,
            cruise=self.cruise,
            lost=lost,
            echo_t_ms=sample.t_ms if sample is not None else None,
            fresh_received_s=sample.received_s if fresh and sample is not None else None,
            lateness_s=late_s,
            jerk_mps3=jerk,
            stream=stream,
            notices=tuple(notices),
        )

    def prepare(self) -> None:
        """Work for the next tick that does not depend on its input, done ahead (between
        ticks): the road under the car at the current time and position, and the next
        recording chunk when the current one is nearly full."""
        if (
            self._next_chunk is None
            and CHUNK_TICKS - self.ticks % CHUNK_TICKS <= NEXT_CHUNK_AHEAD_TICKS
            and self.ticks < self.max_ticks
        ):
            self._next_chunk = self.pool.take(may_make=False)
        if self._road is not None and self._road_next is None:
            x = self.model.x[0]
            t_s, at_m = x[_I["time_s"]], x[_I["distance_m"]]
            self._road_next = self._road.at(np.array([t_s]), np.array([at_m]))

    def release(self) -> list[np.ndarray]:
        """The drive's whole recording chunks (untrimmed), to give back to the pool once they
        are no longer needed; the drive holds none afterwards."""
        chunks = [*self._chunks, *([self._next_chunk] if self._next_chunk is not None else [])]
        self._chunks, self._next_chunk = [], None
        return chunks

    def record(self) -> list[np.ndarray]:
        """The recording so far: chunks of rows in ``RECORD_FIELDS`` order (last one trimmed)."""
        chunks = list(self._chunks)
        used = self.ticks - (len(chunks) - 1) * CHUNK_TICKS
        if chunks:
            chunks[-1] = chunks[-1][:used]
        return chunks


def record_fields(powertrain: str) -> tuple[str, ...]:
    """The fields a stored drive of a ``powertrain`` vehicle has: the state fields that apply
    to it (``sim_core.layout.POWERTRAIN_STATE_FIELDS``), ``throttle`` and ``brake``."""
    return (*POWERTRAIN_STATE_FIELDS[powertrain], "throttle", "brake")


def trace_of(chunks: list[np.ndarray], powertrain: str | None = None) -> dict[str, np.ndarray]:
    """A recording's columns by name: every one of ``RECORD_FIELDS``, or with ``powertrain``
    only those of :func:`record_fields` (the other powertrain's columns are left out)."""
    record = np.concatenate(chunks) if chunks else np.empty((0, len(RECORD_FIELDS)))
    keep = set(RECORD_FIELDS if powertrain is None else record_fields(powertrain))
    return {name: record[:, j].copy() for j, name in enumerate(RECORD_FIELDS) if name in keep}
