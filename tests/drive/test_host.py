"""The sim host: pedal slots, one drive's tick logic, and the process itself (no web server).

Nothing here asserts wall-clock timing: waits have generous timeouts and the tick logic is fed
explicit clock values.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import signal
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from backend.simhost.client import EndedDrive, HostUnavailable, SimHost
from backend.simhost.drive import (
    CHUNK_TICKS,
    INPUT_TIMEOUT_S,
    RECORD_FIELDS,
    TICK_S,
    ChunkPool,
    DriveSim,
    DriveSpec,
    TickOut,
)
from backend.simhost.loop import Scheduler
from backend.simhost.protocol import (
    DriveEnded,
    DriveReady,
    EndDrive,
    InfoReply,
    InfoRequest,
    SetCruise,
    StartDrive,
    Stop,
)
from backend.simhost.slots import SLOT_WIDTH, PedalSample, PedalSlots
from backend.simhost.timeline import TIMELINE_FIELDS, Timeline, late_ticks
from sim_core.layout import STATE_INDEX
from sim_core.params import load_vehicle

from .conftest import wait_until

WEB_MODULES = (
    "fastapi",
    "starlette",
    "uvicorn",
    "sqlalchemy",
    "viser",
    "backend.models",
    "backend.db",
    "backend.app",
    "backend.drive.manager",
    "backend.drive.session",
    "backend.drive.ws",
    "backend.viewer",
)


def _spec(drive: int = 1, slot: int = 0, **kw: object) -> DriveSpec:
    values: dict[str, object] = {
        "params": load_vehicle("fcv_midsize"),
        "target_speed_mps": 30 / 3.6,
        "road_disturbance": False,
        "cruise_assist": False,
    }
    values.update(kw)
    return DriveSpec(drive=drive, slot=slot, **values)  # type: ignore[arg-type]


def test_pedal_slots_keep_only_the_newest_sample() -> None:
    slots = PedalSlots(np.zeros(2 * SLOT_WIDTH))
    assert slots.read(0, None) is None
    slots.write(0, 1, 0.2, 0.0, 10.0, 5.0)
    slots.write(0, 2, 0.4, 0.1, 20.0, 6.0)
    newest = slots.read(0, None)
    assert newest == PedalSample(0.4, 0.1, 20.0, 6.0, 2)
    assert slots.read(0, newest) is newest  # unchanged: the same sample
    assert slots.read(1, None) is None  # slots are independent
    slots.clear(0)
    assert slots.read(0, newest) is None
    slots.write(0, 3, 0.5, 0.0, 30.0, 7.0)
    assert slots.read(0, None).seq == 3  # type: ignore[union-attr]
    slots.reset(0)
    assert slots.read(0, None) is None


def test_a_torn_slot_keeps_the_previous_sample() -> None:
    buffer = np.zeros(SLOT_WIDTH)
    slots = PedalSlots(buffer)
    slots.write(0, 1, 0.3, 0.0, 1.0, 1.0)
    previous = slots.read(0, None)
    buffer[0] += 1.0  # a writer in the middle of its update
    buffer[3] = 0.9
    assert slots.read(0, previous) is previous


def test_a_drive_zeroes_stale_input_and_says_so() -> None:
    drive = DriveSim(_spec(), "normal")
    sample = PedalSample(0.5, 0.0, 123.0, received_s=100.0, seq=1)
    first = drive.tick(100.005, 0.0, sample)
    assert first is not None and first.stream and first.throttle == 0.5
    assert first.echo_t_ms == 123.0 and not first.lost
    assert first.fresh_received_s == 100.0  # the first tick to apply it says when it came
    quiet = drive.tick(100.0 + INPUT_TIMEOUT_S - 0.01, 0.0, sample)  # same sample, still fresh
    assert quiet is None or (quiet.throttle == 0.5 and quiet.fresh_received_s is None)
    lost = drive.tick(100.0 + INPUT_TIMEOUT_S + 0.01, 0.0, sample)
    assert lost is not None and lost.lost and lost.throttle == 0.0 and lost.brake == 0.0
    assert [code for code, _ in lost.notices] == ["input_lost"]
    back = drive.tick(101.0, 0.0, PedalSample(0.2, 0.0, 124.0, 101.0, 2))
    assert back is not None and back.stream and back.throttle == 0.2
    assert [code for code, _ in back.notices] == ["input_back"]
    chunks = drive.record()
    assert sum(len(c) for c in chunks) == drive.ticks == 4
    np.testing.assert_allclose(chunks[0][:, RECORD_FIELDS.index("throttle")], [0.5, 0.5, 0, 0.2])


def test_the_cruise_assist_hands_over_on_the_first_pedal_input() -> None:
    drive = DriveSim(_spec(cruise_assist=True), "normal")
    for k in range(50):
        out = drive.tick(float(k), 0.0, None)  # no input: the assist drives
        if out is not None:
            assert out.cruise
    assert drive.model.x[0, STATE_INDEX["speed_mps"]] > 0.0
    out = drive.tick(60.0, 0.0, PedalSample(0.3, 0.0, 1.0, 60.0, 1))
    assert out is not None and not out.cruise and out.throttle == 0.3
    assert [code for code, _ in out.notices] == ["cruise_handover"]


def test_a_drive_ends_at_its_time_limit() -> None:
    drive = DriveSim(_spec(max_drive_s=5 * TICK_S), "normal")
    outs = [drive.tick(float(k), 0.0, None) for k in range(5)]
    assert drive.end == (True, "time_limit")
    assert outs[-1] is not None and outs[-1].notices[0][0] == "time_limit"


class _Listener:
    def __init__(self) -> None:
        self.ready = threading.Event()
        self.ended: dict[int, EndedDrive] = {}
        self.ended_event = threading.Event()
        self.lost = threading.Event()
        self.ticks: list[TickOut] = []

    def host_ready(self, drive: int) -> None:
        self.ready.set()

    def host_ticks(self, ticks: list[TickOut]) -> None:
        self.ticks.extend(ticks)

    def host_ended(self, drive: int, ended: EndedDrive) -> None:
        self.ended[drive] = ended
        self.ended_event.set()

    def host_lost(self) -> None:
        self.lost.set()


def test_the_chunk_pool_reuses_chunks_and_makes_one_new_chunk_per_gap() -> None:
    pool = ChunkPool(keep=2)
    first = pool.take()
    assert first is not None and first.shape == (CHUNK_TICKS, len(RECORD_FIELDS))
    assert not first.any()  # written once (zeros): no page is faulted in later
    assert pool.take(may_make=False) is None  # this gap's new chunk is spent ...
    pool.budget = 1
    second = pool.take(may_make=False)  # ... the next gap may make one
    assert second is not None and pool.made == 2
    pool.give([first, second, np.zeros((3, len(RECORD_FIELDS))), pool.take()])
    assert pool.free == 2  # kept up to `keep`, and only whole chunks
    assert pool.take(may_make=False) is first and pool.take() is second


def test_a_drive_records_across_chunks_with_the_next_one_made_ready_ahead() -> None:
    pool = ChunkPool(keep=4)
    drive = DriveSim(_spec(), "normal", pool)
    assert pool.made == 1
    throttle = np.where(np.arange(CHUNK_TICKS + 50) % 300 < 150, 0.3, 0.0)
    for k, value in enumerate(throttle):
        now = float(k) * TICK_S
        drive.tick(now, 0.0, PedalSample(float(value), 0.0, 0.0, now, k + 1))
        pool.budget = 1
        drive.prepare()
        if k == CHUNK_TICKS - 1:  # the next chunk was ready before the first one was full
            assert pool.made == 2 and drive._next_chunk is not None
    record = np.concatenate(drive.record())
    assert record.shape == (CHUNK_TICKS + 50, len(RECORD_FIELDS))
    np.testing.assert_array_equal(record[:, RECORD_FIELDS.index("throttle")], throttle)
    time_s = record[:, RECORD_FIELDS.index("time_s")]
    np.testing.assert_allclose(np.diff(time_s), TICK_S, atol=1e-9)
    chunks = drive.release()
    assert [c.shape[0] for c in chunks] == [CHUNK_TICKS, CHUNK_TICKS] and drive.record() == []
    pool.give(chunks)
    DriveSim(_spec(), "normal", pool)
    assert pool.made == 2 and pool.free == 1  # the next drive reuses an ended drive's chunk


def test_the_timeline_keeps_the_newest_ticks_oldest_first() -> None:
    timeline = Timeline(ticks=4)
    assert timeline.rows().shape == (0, len(TIMELINE_FIELDS))
    timeline.gc_callback("start", {})
    timeline.gc_callback("stop", {})
    assert timeline.gc_s > 0
    for k in range(6):
        timeline.commands_s = 0.001 * k
        timeline.add(float(k), k + 0.1, k + 0.2, k + 0.3, 2)
    rows = timeline.rows()
    assert rows[:, 0].tolist() == [2.0, 3.0, 4.0, 5.0]
    np.testing.assert_allclose(rows[:, 5], [0.002, 0.003, 0.004, 0.005])
    assert rows[0, 4] == 0.0  # the collection counted in the first tick only (gone by now)
    assert timeline.gc_s == 0.0 and timeline.commands_s == 0.0


def _rows(*ticks: tuple[float, float, float, float, float]) -> np.ndarray:
    """Timeline rows from (woke, last_start, done, gc, commands) offsets in ms after each
    deadline, deadlines 10 ms apart, one drive."""
    out = []
    for k, (woke, start, done, gc_ms, commands_ms) in enumerate(ticks):
        t = 10.0 * k
        row = (t, t + woke, t + start, t + done, gc_ms, commands_ms, 1)
        out.append([v / 1e3 if i < 6 else v for i, v in enumerate(row)])
    return np.array(out)


def test_late_ticks_are_explained() -> None:
    rows = _rows(
        (0.1, 0.2, 0.5, 0, 0),  # on time
        (6.0, 6.1, 6.4, 0, 0),  # woke late, nothing of ours ran: the machine or other threads
        (0.1, 0.2, 12.0, 0, 0),  # on time, but its work ran past the next deadline ...
        (2.5, 2.6, 3.0, 0, 0),  # ... so this one is an overrun
        (4.0, 4.2, 4.5, 0, 3.5),  # a drive was being built
        (4.0, 4.2, 4.5, 3.8, 0),  # the garbage collector ran
        (0.1, 5.0, 5.2, 0, 0),  # woke in time, the drives before the last took long
    )
    listed = late_ticks(rows, threshold_s=0.002)
    assert [t["cause"] for t in listed] == ["woke late", "overrun", "commands", "gc", "work"]
    assert [round(t["at_s"], 3) for t in listed] == [0.01, 0.03, 0.04, 0.05, 0.06]
    assert listed[0]["late_s"] == pytest.approx(0.0061)
    assert listed[0]["wake_late_s"] == pytest.approx(0.006)
    assert listed[1]["previous_work_s"] == pytest.approx(0.0119)
    assert late_ticks(rows, threshold_s=0.1) == []
    assert late_ticks(np.zeros((0, len(TIMELINE_FIELDS))), 0.0) == []


def _minor_faults(pid: int | None) -> int:
    with open(f"/proc/{pid}/stat") as stat:
        return int(stat.read().rsplit(")", 1)[1].split()[7])


def test_the_sim_host_runs_drives_in_its_own_process_without_web_code() -> None:
    host, listener = SimHost(slots=2), _Listener()
    host.start(listener)
    try:
        scheduling, modules = host.info()
        assert scheduling.startswith(("SCHED_FIFO", "nice", "normal"))
        assert host.pid != os.getpid()
        assert "sim_core.model" in modules and "backend.simhost.loop" in modules
        assert not [m for m in modules if m.startswith(WEB_MODULES)]

        slot = host.acquire_slot()
        drive = host.new_drive_id()
        assert host.send(StartDrive(_spec(drive, slot, road_disturbance=True)))
        assert listener.ready.wait(30.0)
        host.pedals.write(slot, 1, 0.4, 0.0, 42.0, time.perf_counter())
        wait_until(lambda: any(t.echo_t_ms == 42.0 and t.throttle == 0.4 for t in listener.ticks))
        faults_before = _minor_faults(host.pid)
        while len(listener.ticks) < 200:  # keep the input fresh while ticks come
            host.pedals.write(slot, 1, 0.4, 0.0, 42.0, time.perf_counter())
            time.sleep(0.05)
        # ~150 ticks recorded ~80 KiB into memory made ready ahead: (nearly) no page faults,
        # where a fresh buffer would fault a page in every ~8 ticks (~60 here, measured)
        assert _minor_faults(host.pid) - faults_before < 20
        assert "memory" in scheduling  # locked, or why not
        assert host.send(EndDrive(drive, True, "finished"))
        assert listener.ended_event.wait(30.0)
        ended = listener.ended[drive]
        assert ended.store and ended.reason == "finished" and ended.scheduling == scheduling
        record = np.concatenate(ended.chunks)
        assert record.shape[1] == len(RECORD_FIELDS)
        assert len(ended.lateness_s) == len(record) and np.all(ended.lateness_s >= 0)
        time_s = record[:, RECORD_FIELDS.index("time_s")]
        np.testing.assert_allclose(np.diff(time_s), TICK_S, atol=1e-9)
        assert 0.4 in record[:, RECORD_FIELDS.index("throttle")]
        host.release_slot(slot)

        timeline = host.timeline()  # the scheduler's own record: one row per tick with a drive
        assert timeline.shape == (len(record), len(TIMELINE_FIELDS))
        deadline, woke, last_start, done, gc_s, commands_s, drives = timeline.T
        # a tick apart, or more where the host fell too far behind (a machine stall) and
        # re-based its deadline: those dropped ticks are the drive's `skipped`
        steps = np.diff(deadline) / TICK_S
        np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
        assert np.all(np.round(steps) >= 1)
        assert int(np.round(steps).sum()) - len(steps) == ended.skipped
        assert (
            np.all(woke >= deadline) and np.all(last_start >= woke) and np.all(done >= last_start)
        )
        assert np.all(drives == 1) and np.all(gc_s >= 0) and np.all(commands_s >= 0)
        np.testing.assert_allclose(np.sort(last_start - deadline), np.sort(ended.lateness_s))

        assert host.acquire_slot() != host.acquire_slot()
        with pytest.raises(HostUnavailable):
            host.acquire_slot()
    finally:
        host.stop()
    assert not host.alive and listener.lost.is_set()


def test_a_dying_sim_host_is_reported() -> None:
    host, listener = SimHost(slots=1), _Listener()
    host.start(listener)
    try:
        host.info()
        assert host.pid is not None
        os.kill(host.pid, signal.SIGSTOP)  # it cannot answer now ...
        with ThreadPoolExecutor(1) as pool:
            asked = pool.submit(host.info, 60.0)
            wait_until(lambda: bool(host._child._questions))
            os.kill(host.pid, signal.SIGKILL)  # ... and never will: the question fails at once
            with pytest.raises(HostUnavailable, match="stopped"):
                asked.result(timeout=30.0)
        assert listener.lost.wait(30.0)
        assert not host.alive
        assert host.send(InfoRequest(1)) is False
    finally:
        host.stop()


class _Events:
    """Collects what the loop hands to its sender thread."""

    def __init__(self) -> None:
        self.events: list[object] = []

    def put(self, event: object, buffers: object = None, recycle: object = None) -> None:
        self.events.append(event)


def test_the_loop_dispatches_typed_commands_and_ignores_unknown_or_garbled_ones(
    caplog: pytest.LogCaptureFixture,
) -> None:
    commands, web = mp.Pipe(duplex=False)
    events = _Events()
    pedals = PedalSlots(np.zeros(SLOT_WIDTH))
    loop = Scheduler(commands, events, pedals, ChunkPool(keep=0))  # type: ignore[arg-type]
    web.send(("info", 7))  # the old tuple form is not a command
    web.send_bytes(b"not a pickle")
    web.send(InfoRequest(7))
    with caplog.at_level(logging.WARNING, logger="backend.simhost.loop"):
        assert loop.poll_commands(1.0)
    assert loop.running
    assert [type(e) for e in events.events] == [InfoReply]
    assert events.events[0].token == 7  # type: ignore[attr-defined]
    warnings = [r.getMessage() for r in caplog.records]
    assert len(warnings) == 2
    assert "unknown command" in warnings[0] and "could not read" in warnings[1]

    web.send(StartDrive(_spec(drive=3)))
    web.send(SetCruise(3, True))
    loop.poll_commands(1.0)
    assert events.events[-1] == DriveReady(3) and loop.drives[3].cruise
    web.send(EndDrive(3, False, "aborted"))
    web.send(Stop())
    loop.poll_commands(1.0)
    ended = events.events[-1]
    assert isinstance(ended, DriveEnded) and (ended.drive, ended.reason) == (3, "aborted")
    assert not ended.stored and not loop.drives and not loop.running
