"""One drive as the web process sees it: a handle on a drive that runs in the sim host.

The real-time loop itself (model, cruise assist, road, recording, lateness) runs in the sim
host process (:mod:`backend.simhost.loop`, one scheduler loop for all drives, started by
:class:`~backend.simhost.client.SimHost`). A :class:`DriveSession` is its web-side handle:

- the web event loop calls :meth:`~DriveSession.set_pedals` (a write into the drive's
  shared-memory pedal slot, no lock), :meth:`~DriveSession.release_input`,
  :meth:`~DriveSession.set_cruise` and :meth:`~DriveSession.request_end` (small commands on
  the host's pipe); none of them waits for the sim host;
- the host's relay thread calls the ``host_*`` methods: a state to stream goes to the
  socket's :class:`~backend.drive.outbox.Outbox` at once (a *fresh* tick, the first that
  applies a new pedal input, is never held back), notices likewise; the newest state is left
  for the :class:`ViewerFeed`, which updates the 3D viewers at :data:`VIEWER_HZ` off the tick
  path;
- when the drive ended, a thread of its own summarises the lateness, stops the viewer and
  calls ``on_end`` (which analyses and stores the recording).

Start-up. :meth:`DriveSession.start` sends the drive to the sim host at once (building its
model takes a few milliseconds there) and builds the 3D viewer afterwards, on the launch
thread: the drive runs (``on_ready``) without waiting for its view, and ``on_viewer`` tells
when the view is ready (or could not be made), so the page can show "loading the 3D view"
meanwhile. A viewer built before the sim host runs the drive is shown from ``on_ready`` on.

Readouts. The streamed states carry the objective readouts (acceleration, jerk, pitch, motor,
fuel cell, battery; a conventional car's engine torque, converter slip and fuel flow) only with
``engineering_readouts``, and only the fields of the vehicle's powertrain (a conventional car's
engine speed and gear always, as its tachometer shows them to a driver); the viewer is built
with the same option (:class:`ViewerFactory`). With a cue profile (``cues``) each streamed
state also carries the signals the page's cues are computed from (:class:`CueSignals`, those of
the vehicle's powertrain); the page's reports of what its cues delivered
(:meth:`DriveSession.report_cues`) are kept for the stored drive
(:attr:`DriveOutcome.cue_report`). No cue is computed here: the page does it.

A drive with no socket attached for ``abandon_after_s`` is discarded.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from typing import Protocol

import numpy as np

from backend.drive.messages import (
    CueReport,
    CueSignals,
    CueVehicle,
    Lateness,
    Notice,
    VehicleStateOut,
    encode,
)
from backend.drive.outbox import Outbox
from backend.models import utcnow
from backend.schemas.cues import CueProfile
from backend.simhost.client import EndedDrive, HostUnavailable, SimHost
from backend.simhost.drive import MAX_DRIVE_S, TICK_S, DriveSpec, TickOut, trace_of
from backend.simhost.protocol import EndDrive, SetCruise, StartDrive
from backend.simhost.timeline import LatenessStats
from sim_core.conditions import Condition
from sim_core.layout import STATE_INDEX
from sim_core.params import VehicleParams

log = logging.getLogger(__name__)

ABANDON_AFTER_S = 120.0  # no socket attached for this long: the drive is discarded
VIEWER_HZ = 30.0  # 3D viewer updates per second (scene; gauges and charts less often)
RPM_PER_RADPS = 30.0 / np.pi
_I = STATE_INDEX


class ViewerFactory(Protocol):
    """Builds a drive's 3D viewer (blocking; never on the event loop)."""

    def __call__(self, params: VehicleParams, engineering_readouts: bool) -> Viewer:
        """A viewer of a car of ``params``; with ``engineering_readouts`` its panel shows
        acceleration, jerk, torque and power with their charts, else speed and pedals only."""
        ...


class Viewer(Protocol):
    """What a drive needs from its 3D viewer (see :mod:`backend.viewer.scene`)."""

    url_key: str
    port: int

    def update(
        self, row: np.ndarray, throttle: float, brake: float, cruise: bool, jerk_mps3: float
    ) -> None:
        """Show the newest state: row (``STATE_FIELDS`` order), pedals, display jerk (m/s³)."""

    def stop(self) -> None:
        """Stop the viewer's server and free its port."""


@dataclass
class DriveOutcome:
    """A drive that ended: its trace (or None if discarded), timing statistics and times."""

    store: bool
    reason: str
    trace: dict[str, np.ndarray] | None
    lateness: Lateness
    started_at: datetime
    finished_at: datetime
    error: str | None = None
    cue_report: CueReport | None = None


class DriveSession:
    """One drive of one trial, run by the sim host from :meth:`start` until it ends.

    Methods without a leading underscore are safe to call from the web event loop.
    ``on_ready(session)`` runs once the sim host runs the drive (on the relay thread: quick);
    ``on_end(session, outcome)`` once it ended, on a thread of its own.
    """

    def __init__(
        self,
        trial_id: int,
        condition: Condition,
        params: VehicleParams,
        host: SimHost,
        *,
        on_ready: Callable[[DriveSession], None],
        on_end: Callable[[DriveSession, DriveOutcome], None],
        on_viewer: Callable[[DriveSession, Viewer | None, bool], None] | None = None,
        viewer_factory: ViewerFactory | None = None,
        feed: ViewerFeed | None = None,
        cruise_assist: bool = False,
        engineering_readouts: bool = False,
        cues: CueProfile | None = None,
        max_drive_s: float = MAX_DRIVE_S,
        abandon_after_s: float = ABANDON_AFTER_S,
    ) -> None:
        self.trial_id = trial_id
        self.condition = condition
        self.engineering_readouts = engineering_readouts
        self.cues = cues
        self.cue_report: CueReport | None = None  # the page's newest report of its cues
        self._stream_cues = cues is not None and bool(cues.enabled())
        self.max_drive_s = max_drive_s
        self.abandon_after_s = abandon_after_s
        self.viewer: Viewer | None = None  # the viewer shown (announced), None while building
        self.outbox: Outbox | None = None
        self.started_at = utcnow()
        self.sim_time_s = 0.0
        self.drive_id = host.new_drive_id()
        self._host = host
        self._params = params
        self._viewer_factory = viewer_factory
        self._feed = feed
        self._on_ready = on_ready
        self._on_end = on_end
        self._on_viewer = on_viewer
        self._running = False  # the sim host runs the drive
        self._built: Viewer | None = None  # a viewer ready before the drive ran
        self._cruise = cruise_assist
        self._slot: int | None = None
        self._seq = 0
        self._lock = threading.Lock()
        self._sent_start = False
        self._end_request: tuple[bool, str] | None = None
        self._detached_since: float | None = time.perf_counter()
        self._view: TickOut | None = None  # newest state not yet shown in the viewer
        self._finishing = False
        self._ended = threading.Event()

    # ---- called from the event loop -----------------------------------------------------

    @property
    def params(self) -> VehicleParams:
        """The drive's vehicle parameters (what a new viewer of it is built for)."""
        return self._params

    def start(self) -> None:
        """Take a pedal slot and launch the drive (sent to the sim host, then its viewer built,
        on another thread); :class:`~backend.simhost.client.HostUnavailable` if the sim host
        cannot take it."""
        if not self._host.alive:
            raise HostUnavailable("the simulation host is not running")
        self._slot = self._host.acquire_slot()
        threading.Thread(target=self._launch, name=f"drive-{self.trial_id}", daemon=True).start()

    def set_pedals(self, throttle: float, brake: float, t_ms: float) -> None:
        """The newest pedal input (validated, each in [0, 1]); replaces any earlier one."""
        if self._slot is None:
            return
        self._seq += 1
        self._host.pedals.write(self._slot, self._seq, throttle, brake, t_ms, time.perf_counter())

    def release_input(self) -> None:
        """The input source went away: pedals to zero at the next tick."""
        if self._slot is not None:
            self._host.pedals.clear(self._slot)

    def set_cruise(self, enabled: bool) -> None:
        """Switch the cruise assist on or off."""
        self._cruise = enabled
        self._host.send(SetCruise(self.drive_id, enabled))

    @property
    def cruise(self) -> bool:
        """Whether the cruise assist drives the pedals now."""
        return self._cruise

    def attach(self, outbox: Outbox | None) -> None:
        """Stream to ``outbox`` from now on (None: nobody listens)."""
        self.outbox = outbox
        self._detached_since = None if outbox is not None else time.perf_counter()

    def report_cues(self, report: CueReport) -> None:
        """The page's newest report of the cues it delivers and the latency it measured (kept
        for the stored drive)."""
        self.cue_report = report

    def request_end(self, store: bool, reason: str) -> None:
        """End the drive at once; ``store`` False discards the recording."""
        with self._lock:
            self._end_request = (store, reason)
            if not self._sent_start:
                return  # _launch sends it right after the start
        if not self._host.send(EndDrive(self.drive_id, store, reason)):
            self._fail("the simulation host is not running")

    def replace_viewer(self, viewer: Viewer | None) -> bool:
        """Show the drive in ``viewer`` from now on (None: in none, its viewer was lost);
        False, and nothing changed, once the drive is ending (the caller keeps ``viewer``)."""
        with self._lock:
            if self._finishing:
                return False
            self.viewer = viewer
        if viewer is not None and self._feed is not None:
            self._feed.add(self)
        return True

    def join(self, timeout_s: float | None = None) -> None:
        """Wait until the drive ended and was handled (never call this on the event loop)."""
        self._ended.wait(timeout_s)

    @property
    def alive(self) -> bool:
        """Whether the drive runs (or is being stored)."""
        return not self._ended.is_set()

    # ---- launch (own thread) ------------------------------------------------------------
    def _launch(self) -> None:
        assert self._slot is not None
        spec = DriveSpec(
            drive=self.drive_id,
            slot=self._slot,
            params=self._params,
            target_speed_mps=self.condition.initial_speed_kph / 3.6,
            road_disturbance=self.condition.road_disturbance,
            cruise_assist=self._cruise,
            max_drive_s=self.max_drive_s,
        )
        with self._lock:
            self._sent_start = self._host.send(StartDrive(spec))
            pending = self._end_request if self._sent_start else None
        if not self._sent_start:
            self._fail("the simulation host is not running")
            return
        if pending is not None:
            self.request_end(*pending)
        if self._viewer_factory is not None:
            self._build_viewer(self._viewer_factory)

    def _build_viewer(self, factory: ViewerFactory) -> None:
        """Build the viewer (the drive is already on its way) and show it once it runs."""
        try:
            viewer = factory(self._params, self.engineering_readouts)
        except Exception:
            log.exception("trial %d: the 3D viewer could not start", self.trial_id)
            if self._on_viewer is not None:
                self._on_viewer(self, None, False)
            return
        with self._lock:
            live = not self._finishing
            running = live and self._running
            if running:
                self.viewer = viewer
            elif live:
                self._built = viewer  # host_ready shows it
        if not live:  # the drive ended while its viewer was built
            viewer.stop()
        elif running and self._feed is not None:
            self._feed.add(self)
        if self._on_viewer is not None and (running or not live):
            self._on_viewer(self, viewer, live)

    # ---- called by the host's relay thread ----------------------------------------------
    def host_ready(self) -> None:
        """The sim host runs the drive from now on (shown in its viewer if that is built)."""
        self.started_at = utcnow()
        with self._lock:
            self._running = True
            if self._built is not None:
                self.viewer, self._built = self._built, None
        if self._feed is not None and self.viewer is not None:
            self._feed.add(self)
        self._on_ready(self)

    def host_tick(self, tick: TickOut) -> None:
        """Forward one tick's state and notices (immediately; the viewer gets it later)."""
        row = np.frombuffer(tick.row, dtype=np.float64)
        self.sim_time_s = float(row[_I["time_s"]])
        self._cruise = tick.cruise
        outbox = self.outbox
        if outbox is not None:
            for code, message in tick.notices:
                notice = Notice(code=code, message=message)
                outbox.put_control(encode(notice))
            if tick.stream:
                text = _state_text(
                    row, tick, self.engineering_readouts, self._params.powertrain, self._stream_cues
                )
                outbox.put_state(text)
        self._view = tick
        detached = self._detached_since
        if (
            detached is not None
            and self._end_request is None
            and time.perf_counter() - detached > self.abandon_after_s
        ):
            self.request_end(store=False, reason="abandoned")

    def host_ended(self, ended: EndedDrive) -> None:
        """The sim host stopped the drive: finish it on a thread of its own."""
        finished_at = utcnow()
        threading.Thread(
            target=self._finish,
            args=(ended, finished_at),
            name=f"drive-{self.trial_id}-end",
            daemon=True,
        ).start()

    def host_lost(self) -> None:
        """The sim host went away while this drive ran."""
        self._fail("the simulation host stopped")

    def take_view(self) -> TickOut | None:
        """The newest state not yet shown in the viewer (for :class:`ViewerFeed`)."""
        view, self._view = self._view, None
        return view

    # ---- ending ---------------------------------------------------------------------------
    def _fail(self, error: str) -> None:
        ended = EndedDrive(False, "failed", f"the drive failed: {error}", "-", 0, np.zeros(0), [])
        self.host_ended(ended)

    def _finish(self, ended: EndedDrive, finished_at: datetime) -> None:
        with self._lock:
            if self._finishing:
                return
            self._finishing = True
        try:
            if self._feed is not None:
                self._feed.remove(self)
            with self._lock:
                if self._built is not None:  # built, never shown: the drive never ran
                    self.viewer, self._built = self._built, None
            if self.viewer is not None:
                try:
                    self.viewer.stop()
                except Exception:
                    log.exception("trial %d: stopping the viewer failed", self.trial_id)
            if self._slot is not None:
                self._host.release_slot(self._slot)
            stats = LatenessStats.of(TICK_S, ended.lateness_s, ended.skipped, ended.scheduling)
            powertrain = self._params.powertrain
            trace = trace_of(ended.chunks, powertrain) if ended.store and ended.chunks else None
            outcome = DriveOutcome(
                store=trace is not None,
                reason=ended.reason,
                trace=trace,
                lateness=Lateness.model_validate(stats.summary()),
                started_at=self.started_at,
                finished_at=finished_at,
                error=ended.error,
                cue_report=self.cue_report,
            )
            self._on_end(self, outcome)
        except Exception:
            log.exception("trial %d: ending the drive failed", self.trial_id)
        finally:
            self._ended.set()


def cue_vehicle(params: VehicleParams) -> CueVehicle:
    """The car as the page's sound and rumble need it (what normalises their signals)."""
    if params.powertrain == "conventional":
        engine = params.conv_engine
        return CueVehicle(
            powertrain="conventional",
            motor_peak_torque_Nm=None,
            fc_max_power_W=None,
            engine_peak_torque_Nm=engine.peak_torque_Nm,
            engine_idle_rpm=engine.idle_speed_rpm,
        )
    return CueVehicle(
        powertrain="fcv",
        motor_peak_torque_Nm=params.fcv_motor.peak_torque_Nm,
        fc_max_power_W=params.fcv_fuel_cell.max_power_W,
        engine_peak_torque_Nm=None,
        engine_idle_rpm=None,
    )


def _cue_signals(row: np.ndarray, powertrain: str) -> CueSignals:
    """The cue signals of one tick: the shared ones and those of ``powertrain`` only."""
    own: dict[str, float]
    if powertrain == "conventional":
        own = {
            "engine_speed_radps": float(row[_I["engine_speed_radps"]]),
            "engine_load": float(row[_I["engine_load"]]),
            "gear": float(row[_I["gear"]]),
        }
    else:
        own = {
            "regen_brake_torque_Nm": float(row[_I["regen_brake_torque_Nm"]]),
            "fc_stack_power_W": float(row[_I["fc_stack_power_W"]]),
        }
    return CueSignals(
        accel_mps2=float(row[_I["accel_mps2"]]),
        pitch_rad=float(row[_I["pitch_rad"]]),
        heave_m=float(row[_I["heave_m"]]),
        heave_rate_mps=float(row[_I["heave_rate_mps"]]),
        motor_speed_radps=float(row[_I["motor_speed_radps"]]),
        motor_torque_Nm=float(row[_I["motor_torque_Nm"]]),
        **own,
    )


def _state_text(
    row: np.ndarray, tick: TickOut, engineering: bool, powertrain: str, cues: bool = False
) -> str:
    """The state message of one tick: the fields of ``powertrain`` only (the other's are left
    out); the objective readouts null unless ``engineering``; the cue signals with ``cues``."""

    def readout(name: str, scale: float = 1.0) -> float | None:
        return float(row[_I[name]]) * scale if engineering else None

    fields: dict[str, float | int | None]
    if powertrain == "conventional":
        fields = {
            "engine_speed_rpm": float(row[_I["engine_speed_radps"]]) * RPM_PER_RADPS,
            "gear": round(float(row[_I["gear"]])),
            "engine_torque_Nm": readout("engine_torque_Nm"),
            "converter_slip_rpm": readout("converter_slip_radps", RPM_PER_RADPS),
            "fuel_flow_kgps": readout("fuel_flow_kgps"),
        }
    else:
        fields = {
            "motor_torque_Nm": readout("motor_torque_Nm"),
            "motor_speed_radps": readout("motor_speed_radps"),
            "fc_power_W": readout("fc_power_W"),
            "battery_soc": readout("battery_soc"),
            "battery_power_W": readout("battery_power_W"),
        }
    common: dict[str, object] = {
        "powertrain": powertrain,
        "time_s": float(row[_I["time_s"]]),
        "speed_mps": float(row[_I["speed_mps"]]),
        "accel_mps2": readout("accel_mps2"),
        "jerk_mps3": tick.jerk_mps3 if engineering else None,
        "pitch_rad": readout("pitch_rad"),
        "distance_m": float(row[_I["distance_m"]]),
        "throttle": tick.throttle,
        "brake": tick.brake,
        "cruise": tick.cruise,
        "input_lost": tick.lost,
        "echo_t_ms": tick.echo_t_ms,
        "echo_server_ms": (
            None
            if tick.fresh_received_s is None
            else (time.perf_counter() - tick.fresh_received_s) * 1e3
        ),
        "lateness_ms": tick.lateness_s * 1e3,
        "cue": _cue_signals(row, powertrain) if cues else None,
    }
    return encode(VehicleStateOut.model_validate({**common, **fields}))


class ViewerFeed:
    """One thread that shows the newest state of every drive in its viewer at ``rate_hz``.

    Off the tick path and off the relay: a slow viewer only delays the viewers.
    """

    def __init__(self, rate_hz: float = VIEWER_HZ) -> None:
        self.period_s = 1.0 / rate_hz
        self._drives: set[DriveSession] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def add(self, drive: DriveSession) -> None:
        """Feed ``drive``'s viewer from now on (starts the thread on first use)."""
        with self._lock:
            self._drives.add(drive)
            if self._thread is None and not self._stop.is_set():
                self._thread = threading.Thread(target=self._run, name="viewer-feed", daemon=True)
                self._thread.start()

    def remove(self, drive: DriveSession) -> None:
        """Stop feeding ``drive``."""
        with self._lock:
            self._drives.discard(drive)

    def stop(self, timeout_s: float = 5.0) -> None:
        """End the thread."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)

    def _run(self) -> None:
        failed: set[int] = set()
        next_at = time.perf_counter()
        while not self._stop.is_set():
            next_at = max(next_at + self.period_s, time.perf_counter())
            if self._stop.wait(max(next_at - time.perf_counter(), 0.0)):
                return
            with self._lock:
                drives = list(self._drives)
            for drive in drives:
                tick, viewer = drive.take_view(), drive.viewer
                if tick is None or viewer is None:
                    continue
                row = np.frombuffer(tick.row, dtype=np.float64)
                try:
                    viewer.update(row, tick.throttle, tick.brake, tick.cruise, tick.jerk_mps3)
                except Exception:
                    if drive.drive_id not in failed:
                        failed.add(drive.drive_id)
                        log.exception("trial %d: the viewer update failed", drive.trial_id)
