"""Drive sessions of the whole server: which trial drives now, who watches, what is stored.

One :class:`DriveManager` per app (``app.state.drive_manager``). Per trial there is at most one
running :class:`~backend.drive.session.DriveSession` and at most one controlling socket (a new
socket takes over from an old one, which is told so and closed); per evaluator at most one
running drive (a start while another of their trials drives is refused). A socket that drops leaves
the drive running with its pedals released; the next socket for that trial resumes it.

The drives run in the sim host (:class:`~backend.simhost.client.SimHost`). The app's lifespan calls
:meth:`DriveManager.open` and :meth:`DriveManager.close`; the host process itself is started
once, when the first drive socket authenticates (off the event loop; an app that never serves
a drive never pays for it), started again if it died, and stopped by ``close``. The manager is
the host's listener and hands each event to its drive. When a drive ends, a thread of
its own (never the web event loop, never the relay) analyses the recording and checks it
against its condition (:func:`backend.drive.analysis.analyse`), saves the trace through the
backend's :class:`~backend.traces.TraceStore` (:func:`~backend.traces.store_trial_trace`) and
writes ``started_at``, ``finished_at``, ``lateness``, ``metrics``, ``protocol_ok``,
``protocol_violations`` and ``trace_path`` to the trial in one transaction. A repeated drive
replaces the earlier one: in the same transaction the trial's scores, which were given for the
earlier drive, move to its score history (:class:`~backend.models.ScoreHistory`) and its
``drive_number`` goes up, so the trial is "driven" again and asks for new scores. A session's
reference vehicle is driven again to compare with it: a repeated drive of a reference trial
replaces its recording but moves no scores.

Start-up. A socket that authenticates starts the sim host and the viewer host if they do not
run (both warm up while the evaluator reads the instructions). ``start`` then only hands the
drive to the sim host: the phase is ``driving`` as soon as the sim host runs it (a few
milliseconds), and the drive's 3D viewer, built meanwhile, follows in a second drive info with
its ``viewer_url``.

The drive info and the 3D view's title name the trial's vehicle as its evaluator may see it
(:func:`backend.services.blinding.visible_vehicle`: the label, and the name only when the session
is not blinded).

A drive's 3D viewer lives in the viewer host process. A thread of the manager watches it: when
the process that made a running drive's viewer is gone, the driver's socket gets the drive info
without a viewer and a ``viewer_lost`` notice, the viewer's URL answers 503 naming why
(:meth:`~backend.viewer.proxy.ViewerRegistry.lose`), and a new viewer is made for the drive
(which starts a new viewer host, :class:`~backend.viewer.host.ViewerHost` restarts it on
demand); once it runs the socket gets the drive info with the new ``viewer_url`` and a
``viewer_back`` notice, or a ``viewer_lost`` notice saying the drive goes on without a view.

An evaluator's live sockets are ended by :meth:`DriveManager.end_sockets` when their invite
link is re-issued (the old token is revoked), and a session's when it is closed or deleted: each
socket gets a ``notice`` and is closed with its code (:data:`CUTOFFS`: 4410, 4423, 4404), the
drive running on it is discarded (not stored: a recording stored before stays the trial's),
messages that still arrive on it are refused, and a socket that authenticated with the revoked
token just before is refused too (its trial context predates the cut), so the old token can
neither start a drive nor replace a stored recording.

Status sockets (``WS /ws/status``, :mod:`backend.drive.status`): every open evaluator page holds
one, driving or not. :meth:`DriveManager.watch` greets it with the session's status, and
:meth:`DriveManager.session_changed` (the REST routes call it after opening or closing a
session) tells each of the session's status sockets the new one. Closing a session does not end
them (the page learns of a re-opening the same way); a new invite link and the session's
deletion end them like the drive sockets. Which trials drive now (:meth:`running_trials`) is in
the trials listing, so a page loaded during a drive goes back to it and resumes it.

A trace the store cannot take (directory missing or read-only, disk full) does not lose the
drive: it is kept in the database with the trial's metrics and finish time, and a thread of
the manager writes such traces to the store at start and every ``trace_retry_s`` seconds
(:func:`~backend.traces.flush_pending_traces`).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from fastapi import HTTPException, status
from pydantic import ValidationError
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from backend.auth import AuthError, Principal, authenticate_evaluator
from backend.domain import SessionStatus, SocketCutoff
from backend.drive.analysis import analyse
from backend.drive.instructions import instructions
from backend.drive.messages import (
    CueVehicle,
    DriveInfo,
    Lateness,
    Notice,
    Phase,
    Powertrain,
    ProtocolViolationOut,
    SessionStatusOut,
    encode,
)
from backend.drive.outbox import Outbox
from backend.drive.session import (
    ABANDON_AFTER_S,
    DriveOutcome,
    DriveSession,
    Viewer,
    ViewerFactory,
    ViewerFeed,
    cue_vehicle,
)
from backend.models import Score, ScoreHistory, Trial, utcnow
from backend.runs import jsonable
from backend.schemas import MAX_ROW_ID
from backend.schemas.cues import CueProfile
from backend.services.blinding import VisibleVehicle, visible_vehicle
from backend.simhost.client import EndedDrive, HostUnavailable, SimHost
from backend.simhost.drive import MAX_DRIVE_S, TickOut
from backend.traces import TraceStore, flush_pending_traces, store_trial_trace
from backend.vehicles import VehicleSpec, trial_vehicle_spec
from backend.viewer.host import ViewerHost
from backend.viewer.proxy import ViewerRegistry, viewer_url
from sim_core.conditions import CONDITIONS, Condition
from sim_core.params import VehicleParams

#: builds a drive's 3D viewer: the vehicle, whether the engineering readouts show, the view's title
ManagerViewerFactory = Callable[[VehicleParams, bool, str], Viewer]

log = logging.getLogger(__name__)

CLOSE_TAKEN_OVER = 4409


@dataclass(frozen=True)
class Cutoff:
    """How a socket ended by :meth:`DriveManager.end_sockets` is told and closed."""

    code: int
    notice: str
    reason: str


CUTOFFS = {
    SocketCutoff.REVOKED: Cutoff(
        4410,
        "A new invite link was issued for you, so this one no longer works: open the new link "
        "to go on. The drive that was running is discarded.",
        "invite link replaced",
    ),
    SocketCutoff.SESSION_CLOSED: Cutoff(
        4423,
        "The evaluation session was closed: no more drives or scores. The drive that was "
        "running is discarded.",
        "session closed",
    ),
    SocketCutoff.SESSION_DELETED: Cutoff(
        4404, "The evaluation session was deleted.", "session deleted"
    ),
}
TRACE_RETRY_S = 60.0
VIEWER_WATCH_S = 0.5  # how often the running drives' viewers are checked
VIEWER_LOST = "The 3D view was lost (its viewer stopped); starting a new one, drive on."
VIEWER_GONE = "the 3D view of this drive was lost: its viewer process stopped"
VIEWER_FAILED = "The 3D view could not be started; drive on."


class DriveRefused(Exception):
    """A drive command that cannot be carried out now (sent back as an error message)."""

    def __init__(self, field: str, message: str, allowed: str) -> None:
        super().__init__(message)
        self.field = field
        self.message = message
        self.allowed = allowed


class TrialGone(Exception):
    """The socket's trial no longer exists (its session was deleted)."""


def not_yours(trial_id: int) -> AuthError:
    """The refusal of a trial that does not exist or is another evaluator's: the same for
    both, so that the answer does not tell which trial ids exist."""
    return AuthError(status.HTTP_403_FORBIDDEN, f"trial {trial_id} is not one of yours")


@dataclass(frozen=True)
class TrialContext:
    """What a socket needs to know about its trial (read once, off the event loop)."""

    trial_id: int
    evaluator_id: int
    session_id: int
    session_status: SessionStatus
    condition: Condition
    vehicle: VehicleSpec
    visible: VisibleVehicle
    """The vehicle as the evaluator may see it (the blinding rule)."""
    finished_at: datetime | None
    lateness: dict[str, Any] | None
    has_metrics: bool
    has_trace: bool
    engineering_readouts: bool = False
    powertrain: Powertrain = "fcv"
    """The vehicle's powertrain (which state fields and gauges its drives have)."""
    protocol_ok: bool | None = None
    protocol_violations: list[dict[str, Any]] | None = None
    epoch: int = 0
    """:meth:`DriveManager.end_sockets` calls made before the token was checked: a later one
    for this evaluator or session makes the context stale."""
    cues: CueProfile | None = None
    cue_vehicle: CueVehicle | None = None
    """The car as the page's cues need it (with a cue profile only)."""


@dataclass(frozen=True)
class EvaluatorContext:
    """What a status socket knows of its evaluator (read once, off the event loop)."""

    evaluator_id: int
    session_id: int
    session_status: SessionStatus
    epoch: int = 0
    """As :attr:`TrialContext.epoch`."""


def _violations(data: list[Any] | None) -> list[ProtocolViolationOut]:
    out = []
    for item in data or []:
        with contextlib.suppress(ValidationError):
            out.append(ProtocolViolationOut.model_validate(item))
    return out


def _lateness(data: dict[str, Any] | None) -> Lateness | None:
    if not data:
        return None
    try:
        return Lateness.model_validate(data)
    except ValidationError:
        return None


class DriveManager:
    """Starts, resumes and ends drives; persists finished ones."""

    def __init__(
        self,
        session_factory: sessionmaker[Session],
        trace_store: TraceStore,
        registry: ViewerRegistry | None,
        *,
        viewer_factory: ManagerViewerFactory | None = None,
        viewers: ViewerHost | None = None,
        host: SimHost | None = None,
        max_drive_s: float = MAX_DRIVE_S,
        abandon_after_s: float = ABANDON_AFTER_S,
        trace_retry_s: float = TRACE_RETRY_S,
    ) -> None:
        self._sessions = session_factory
        self._store = trace_store
        self._registry = registry
        self.viewers = viewers or ViewerHost()
        if viewer_factory is None:
            viewer_factory = self._new_viewer
        self._viewer_factory = viewer_factory if registry is not None else None
        self.max_drive_s = max_drive_s
        self.abandon_after_s = abandon_after_s
        self._lock = threading.Lock()
        self._drives: dict[int, DriveSession] = {}
        self._drivers: dict[int, int] = {}  # trial -> evaluator, for every running drive
        self._sockets: dict[int, Outbox] = {}
        self._owners: dict[int, TrialContext] = {}  # trial -> its latest socket's context
        self._epoch = 0  # end_sockets calls so far
        self._cut_at: dict[tuple[str, int], tuple[int, SocketCutoff]] = {}  # -> (epoch, why)
        self._cut_sockets: weakref.WeakKeyDictionary[Outbox, SocketCutoff] = (
            weakref.WeakKeyDictionary()
        )
        self._finished: dict[int, DriveInfo] = {}
        self._watchers: dict[Outbox, EvaluatorContext] = {}  # status sockets
        self._statuses: dict[int, SessionStatus] = {}  # session -> its status once changed
        self._by_id: dict[int, DriveSession] = {}
        self.host = host or SimHost()
        self._feed = ViewerFeed()
        self._opened = False
        self._host_lock = threading.Lock()
        self.trace_retry_s = trace_retry_s
        self._trace_lock = threading.Lock()  # storing a trial's trace vs. writing pending ones
        self._retry_stop = threading.Event()
        self._retry_thread: threading.Thread | None = None
        self._viewer_pids: dict[str, int | None] = {}  # viewer key -> the host process made it
        self._lost_keys: dict[int, list[str]] = {}  # drive id -> keys of its lost viewers
        self._watch_thread: threading.Thread | None = None

    # ---- life cycle ---------------------------------------------------------------------
    def open(self) -> None:
        """Allow drives and start writing pending traces (the app's lifespan calls this once)."""
        self._opened = True
        self._retry_stop.clear()
        self._retry_thread = threading.Thread(
            target=self._retry_traces, name="trace-retry", daemon=True
        )
        self._retry_thread.start()
        if self._viewer_factory is not None:
            self._watch_thread = threading.Thread(
                target=self._watch_viewers, name="viewer-watch", daemon=True
            )
            self._watch_thread.start()

    def flush_pending_traces(self) -> int:
        """Write the traces kept in the database to the store now; how many were written."""
        with self._trace_lock:
            return flush_pending_traces(self._sessions, self._store)

    def _retry_traces(self) -> None:
        while True:
            try:
                self.flush_pending_traces()
            except Exception:  # keep retrying whatever went wrong this time
                log.exception("writing pending traces failed")
            if self._retry_stop.wait(self.trace_retry_s):
                return

    def ensure_host(self) -> SimHost:
        """The running sim host, started now if needed (blocking: not on the event loop)."""
        with self._host_lock:
            if not self._opened:
                raise HostUnavailable("the server is not serving drives (not started)")
            if self.host.started and not self.host.alive:
                log.warning("the sim host is gone: starting a new one")
                self.host.stop()
                self.host = SimHost()
            self.host.start(self)
            return self.host

    def _new_viewer(self, params: VehicleParams, engineering_readouts: bool, title: str) -> Viewer:
        viewer = self.viewers.create(params, title, engineering_readouts=engineering_readouts)
        self._viewer_pids[viewer.url_key] = self.viewers.pid
        return viewer

    def viewer_title(self, trial_id: int) -> str:
        """The title of a drive's 3D view: ``FCV drive · Vehicle A`` (the vehicle as its
        evaluator may see it; the name only when the session is not blinded, or for the
        reference); a conventional car's ``Conventional drive · Reference (…)``."""
        owner = self._owners.get(trial_id)
        if owner is None:
            return "FCV drive"
        kind = "Conventional drive" if owner.powertrain == "conventional" else "FCV drive"
        return f"{kind} · {owner.visible.title}"

    def _drive_viewer_factory(self, trial_id: int) -> ViewerFactory | None:
        factory = self._viewer_factory
        if factory is None:
            return None

        def build(params: VehicleParams, engineering_readouts: bool) -> Viewer:
            return factory(params, engineering_readouts, self.viewer_title(trial_id))

        return build

    # ---- lost viewers (own thread) ---------------------------------------------------------
    def _watch_viewers(self) -> None:
        while not self._retry_stop.wait(VIEWER_WATCH_S):
            try:
                self.check_viewers()
            except Exception:
                log.exception("checking the drives' viewers failed")

    def check_viewers(self) -> None:
        """Handle the running drives whose viewer's process is gone (see the module doc)."""
        with self._lock:
            drives = list(self._drives.values())
        for drive in drives:
            viewer = drive.viewer
            if viewer is None or viewer.url_key not in self._viewer_pids:
                continue  # no viewer, or not one of the viewer host's
            made_by = self._viewer_pids[viewer.url_key]
            if self.viewers.alive and self.viewers.pid == made_by:
                continue
            if drive.replace_viewer(None):
                self._viewer_lost(drive, viewer)

    def _viewer_lost(self, drive: DriveSession, viewer: Viewer) -> None:
        log.warning("trial %d: the 3D viewer was lost (its viewer host stopped)", drive.trial_id)
        self._viewer_pids.pop(viewer.url_key, None)
        self._lost_keys.setdefault(drive.drive_id, []).append(viewer.url_key)
        if self._registry is not None:
            self._registry.lose(viewer.url_key, VIEWER_GONE)
        with contextlib.suppress(Exception):
            viewer.stop()  # its process is gone: only forget it
        self._tell(drive, "viewer_lost", VIEWER_LOST)
        threading.Thread(
            target=self._restart_viewer,
            args=(drive,),
            name=f"drive-{drive.trial_id}-viewer",
            daemon=True,
        ).start()

    def _restart_viewer(self, drive: DriveSession) -> None:
        assert self._viewer_factory is not None
        try:
            viewer = self._viewer_factory(
                drive.params, drive.engineering_readouts, self.viewer_title(drive.trial_id)
            )
        except Exception as exc:
            log.warning("trial %d: no new 3D viewer: %s", drive.trial_id, exc)
            self._tell(drive, "viewer_lost", "The 3D view could not be restarted; drive on.")
            return
        if self._registry is not None:
            self._registry.add(viewer.url_key, viewer.port)
        if not drive.replace_viewer(viewer):  # the drive ended meanwhile
            if self._registry is not None:
                self._registry.remove(viewer.url_key)
            self._viewer_pids.pop(viewer.url_key, None)
            viewer.stop()
            return
        self._tell(drive, "viewer_back", "The 3D view is back.")

    def _tell(self, drive: DriveSession, code: Any, message: str) -> None:
        """Send the drive's socket the drive info (its current viewer) and a notice."""
        outbox = drive.outbox
        if outbox is not None and drive.alive:
            info = self._info(drive.trial_id, drive.condition, "driving", drive)
            outbox.put_control(encode(info))
            outbox.put_control(encode(Notice(code=code, message=message)))

    def close(self, timeout_s: float = 10.0) -> None:
        """Discard running drives, then stop the viewer feed, the viewers and the sim host."""
        self.stop_all(timeout_s)
        self._retry_stop.set()
        for thread in (self._retry_thread, self._watch_thread):
            if thread is not None:
                thread.join(timeout_s)
        self._retry_thread = self._watch_thread = None
        self._feed.stop()
        self.viewers.stop()
        with self._host_lock:
            self._opened = False
            self.host.stop()

    # ---- trials (blocking: call through asyncio.to_thread) -------------------------------
    def load_trial(self, token: str | None, trial_id: int) -> TrialContext:
        """The trial if ``token`` is its evaluator's; AuthError 401/403 (InvalidToken for a
        token that is nobody's, :func:`not_yours` for a trial that is not theirs or none).

        A drive is likely to follow: the sim host and (when drives have viewers) the viewer
        host are started now if they do not run, so both are warm when ``start`` comes.
        """
        context = self._load_trial(token, trial_id)
        with contextlib.suppress(HostUnavailable):
            self.ensure_host()
        if self._viewer_factory is not None and self._opened:
            self.viewers.prepare()
        return context

    def _load_trial(self, token: str | None, trial_id: int) -> TrialContext:
        epoch = self._epoch  # before the token is checked (see end_sockets)
        with self._sessions() as db:
            evaluator = authenticate_evaluator(db, token)
            if not 1 <= trial_id <= MAX_ROW_ID:
                raise HTTPException(status.HTTP_404_NOT_FOUND, f"no trial {trial_id}")
            trial = db.get(Trial, trial_id)
            if trial is None or trial.evaluator_id != evaluator.id:
                raise not_yours(trial_id)
            session = evaluator.session
            vehicle = trial_vehicle_spec(trial)
            params = vehicle.params()
            cues = CueProfile.model_validate(session.cues) if session.cues is not None else None
            context = TrialContext(
                trial_id=trial.id,
                evaluator_id=evaluator.id,
                session_id=evaluator.session_id,
                session_status=session.status,
                condition=CONDITIONS[trial.condition_id],
                vehicle=vehicle,
                visible=visible_vehicle(
                    Principal(evaluator=evaluator), evaluator.session, trial.session_variant, trial
                ),
                finished_at=trial.finished_at,
                lateness=trial.lateness,
                has_metrics=trial.metrics is not None,
                has_trace=trial.trace_path is not None,
                engineering_readouts=session.engineering_readouts,
                cues=cues,
                cue_vehicle=cue_vehicle(params) if cues is not None else None,
                powertrain=params.powertrain,
                protocol_ok=trial.protocol_ok,
                protocol_violations=trial.protocol_violations,
                epoch=epoch,
            )
        stale = self._stale(context)
        if stale is not None:
            raise AuthError(status.HTTP_403_FORBIDDEN, CUTOFFS[stale].notice)
        return context

    def session_status(self, trial_id: int) -> SessionStatus:
        """The current status of the trial's evaluation session; :class:`TrialGone` if the
        trial was deleted since the socket authenticated."""
        with self._sessions() as db:
            trial = db.get(Trial, trial_id) if 1 <= trial_id <= MAX_ROW_ID else None
            if trial is None:
                raise TrialGone(f"trial {trial_id} no longer exists (its session was deleted)")
            return trial.evaluator.session.status

    def load_evaluator(self, token: str | None) -> EvaluatorContext:
        """The evaluator whose token ``token`` is, for a status socket; AuthError 401/403 as
        :meth:`load_trial` (also for a token revoked since :meth:`end_sockets` began)."""
        epoch = self._epoch  # before the token is checked (see end_sockets)
        with self._sessions() as db:
            evaluator = authenticate_evaluator(db, token)
            context = EvaluatorContext(
                evaluator_id=evaluator.id,
                session_id=evaluator.session_id,
                session_status=evaluator.session.status,
                epoch=epoch,
            )
        stale = self._stale(context, watching=True)
        if stale is not None:
            raise AuthError(status.HTTP_403_FORBIDDEN, CUTOFFS[stale].notice)
        return context

    # ---- status sockets (any thread; never block) -------------------------------------------
    def watch(self, ctx: EvaluatorContext, outbox: Outbox) -> None:
        """Make ``outbox`` a status socket of ``ctx``'s evaluator and greet it with the
        session's status; every later change follows (:meth:`session_changed`). A socket whose
        token was revoked (or whose session was deleted) since it was read is told and closed."""
        with self._lock:
            stale = self._stale(ctx, watching=True)
            if stale is not None:
                self._cut(outbox, stale)
                return
            self._watchers[outbox] = ctx
            current = self._statuses.get(ctx.session_id, ctx.session_status)
            # under the lock: a change pushed after this greeting is queued after it
            outbox.put_control(encode(SessionStatusOut(session_id=ctx.session_id, status=current)))

    def unwatch(self, outbox: Outbox) -> None:
        """The status socket went away."""
        with self._lock:
            self._watchers.pop(outbox, None)

    def session_changed(self, session_id: int, status: SessionStatus) -> int:
        """Tell the session's status sockets its new ``status`` (after the change is
        committed); how many were told."""
        text = encode(SessionStatusOut(session_id=session_id, status=status))
        with self._lock:
            self._statuses[session_id] = status
            watchers = [o for o, c in self._watchers.items() if c.session_id == session_id]
            for outbox in watchers:
                outbox.put_control(text)
        return len(watchers)

    def running_trials(self) -> frozenset[int]:
        """The trials whose drive runs now (their pages resume it when they come back)."""
        with self._lock:
            return frozenset(self._drives)

    # ---- sockets (event loop; never block) ----------------------------------------------
    def attach(self, ctx: TrialContext, outbox: Outbox) -> DriveInfo:
        """Make ``outbox`` the trial's controlling socket; the drive info to greet it with."""
        with self._lock:
            stale = self._stale(ctx)
            if stale is not None:  # its token was revoked (or session ended) since it was read
                self._cut(outbox, stale)
                return self._info(ctx.trial_id, ctx.condition, "ready", context=ctx)
            self._owners[ctx.trial_id] = ctx
            previous = self._sockets.get(ctx.trial_id)
            self._sockets[ctx.trial_id] = outbox
            drive = self._drives.get(ctx.trial_id)
            if drive is not None:
                drive.attach(outbox)
        if previous is not None and previous is not outbox:
            notice = Notice(code="taken_over", message="this drive was opened in another window")
            previous.put_control(encode(notice))
            previous.close(CLOSE_TAKEN_OVER, "another window took this drive over")
        if drive is not None:
            return self._info(drive.trial_id, drive.condition, "driving", drive, resumed=True)
        finished = self._finished.get(ctx.trial_id)
        if finished is not None:
            return finished
        engineering = ctx.engineering_readouts
        if ctx.finished_at is not None:
            return self._info(
                ctx.trial_id,
                ctx.condition,
                "finished",
                engineering=engineering,
                cues=ctx.cues,
                car=ctx.cue_vehicle,
                lateness=_lateness(ctx.lateness),
                stored=ctx.has_trace,
                analysed=ctx.has_metrics,
                protocol_ok=ctx.protocol_ok,
                protocol_violations=_violations(ctx.protocol_violations),
            )
        return self._info(
            ctx.trial_id,
            ctx.condition,
            "ready",
            engineering=engineering,
            cues=ctx.cues,
            car=ctx.cue_vehicle,
        )

    def detach(self, trial_id: int, outbox: Outbox) -> None:
        """The socket went away: if it controlled a drive, release its pedals now."""
        with self._lock:
            if self._sockets.get(trial_id) is not outbox:
                return
            del self._sockets[trial_id]
            drive = self._drives.get(trial_id)
        if drive is not None:
            drive.attach(None)
            drive.release_input()

    def controlled(self, trial_id: int) -> bool:
        """Whether a socket controls the trial now."""
        return trial_id in self._sockets

    def drive(self, trial_id: int) -> DriveSession | None:
        """The running drive of ``trial_id``, if any."""
        return self._drives.get(trial_id)

    def start(self, ctx: TrialContext, cruise_assist: bool, session_status: SessionStatus) -> None:
        """Start a new drive of the trial; :class:`DriveRefused` if one runs, the evaluator
        drives another trial or the session is not open."""
        if session_status != SessionStatus.OPEN:
            raise DriveRefused(
                "type",
                f"the evaluation session is {session_status}: drives are possible only while "
                "it is open",
                "start only while the session is open",
            )
        try:
            host = self.ensure_host()
        except HostUnavailable as exc:
            raise DriveRefused(
                "type", f"no drive can start now: {exc}", "try again later"
            ) from None
        with self._lock:
            stale = self._stale(ctx)
            if stale is not None:
                raise DriveRefused("token", CUTOFFS[stale].notice, "nothing on this socket")
            self._owners[ctx.trial_id] = ctx
            if ctx.trial_id in self._drives:
                raise DriveRefused(
                    "type", "this trial is already being driven", "finish or abort first"
                )
            other = self._driving(ctx.evaluator_id)
            if other is not None:
                raise DriveRefused(
                    "type",
                    f"you are driving trial {other} now (one drive at a time): open it and "
                    "finish or abort that drive first",
                    "start after your other drive has ended",
                )
            drive = DriveSession(
                ctx.trial_id,
                ctx.condition,
                ctx.vehicle.params(),
                host,
                on_ready=self._ready,
                on_end=self._ended,
                on_viewer=self._viewer_made,
                viewer_factory=self._drive_viewer_factory(ctx.trial_id),
                feed=self._feed,
                cruise_assist=cruise_assist,
                engineering_readouts=ctx.engineering_readouts,
                cues=ctx.cues,
                max_drive_s=self.max_drive_s,
                abandon_after_s=self.abandon_after_s,
            )
            self._by_id[drive.drive_id] = drive
            drive.attach(self._sockets.get(ctx.trial_id))
            try:
                drive.start()
            except HostUnavailable as exc:
                del self._by_id[drive.drive_id]
                raise DriveRefused(
                    "type", f"no drive can start now: {exc}", "try again later"
                ) from None
            self._drives[ctx.trial_id] = drive
            self._drivers[ctx.trial_id] = ctx.evaluator_id
            self._finished.pop(ctx.trial_id, None)

    def _driving(self, evaluator_id: int) -> int | None:
        """The trial the evaluator drives now, if any (call with the lock held)."""
        for trial_id, driver in self._drivers.items():
            if driver == evaluator_id:
                return trial_id
        return None

    def running(self, trial_id: int) -> DriveSession:
        """The running drive or :class:`DriveRefused` (for commands that need one)."""
        drive = self._drives.get(trial_id)
        if drive is None:
            raise DriveRefused("type", "no drive is running", "start a drive first")
        return drive

    # ---- revocation (any thread; never blocks) ---------------------------------------------
    def end_sockets(
        self,
        why: SocketCutoff,
        *,
        evaluator_id: int | None = None,
        session_id: int | None = None,
    ) -> int:
        """End the live sockets of one evaluator (``evaluator_id``) or of a whole session
        (``session_id``), after the change that causes it is committed: each is told why and
        closed (:data:`CUTOFFS`), its running drive discarded, its later messages refused
        (:meth:`check_socket`); sockets whose token was checked before this call but that
        attach or start only after it are refused as well. The evaluator's or session's status
        sockets end too, except when the session is only closed (they hear of that from
        :meth:`session_changed`, and stay to hear of a re-opening). How many drive sockets were
        ended."""
        if (evaluator_id is None) == (session_id is None):
            raise ValueError("give an evaluator_id or a session_id")
        key = ("evaluator", evaluator_id) if evaluator_id is not None else ("session", session_id)

        def concerned(ctx: TrialContext | EvaluatorContext) -> bool:
            if evaluator_id is not None:
                return ctx.evaluator_id == evaluator_id
            return ctx.session_id == session_id

        with self._lock:
            self._epoch += 1
            self._cut_at[key] = (self._epoch, why)  # type: ignore[index]
            trials = [t for t, ctx in self._owners.items() if concerned(ctx)]
            sockets = [self._sockets.pop(t) for t in trials if t in self._sockets]
            drives = [self._drives[t] for t in trials if t in self._drives]
            for outbox in sockets:
                self._cut(outbox, why)
            for drive in drives:
                drive.attach(None)
            if why is not SocketCutoff.SESSION_CLOSED:  # a closed session's pages are told
                watchers = [o for o, c in self._watchers.items() if concerned(c)]
                for outbox in watchers:
                    del self._watchers[outbox]
                    self._cut(outbox, why)
            if why is SocketCutoff.SESSION_DELETED:
                for trial in trials:
                    self._finished.pop(trial, None)
                if session_id is not None:
                    self._statuses.pop(session_id, None)
        for drive in drives:
            drive.request_end(store=False, reason=str(why))
        if sockets or drives:
            log.info(
                "%s %s: %d socket(s) closed, %d drive(s) discarded (%s)",
                key[0],
                key[1],
                len(sockets),
                len(drives),
                why,
            )
        return len(sockets)

    def check_socket(self, outbox: Outbox) -> None:
        """:class:`DriveRefused` for a socket :meth:`end_sockets` ended (its messages count no
        more, whatever still arrives before the close)."""
        why = self._cut_sockets.get(outbox)
        if why is not None:
            raise DriveRefused("token", CUTOFFS[why].notice, "nothing on this socket")

    def _stale(
        self, ctx: TrialContext | EvaluatorContext, *, watching: bool = False
    ) -> SocketCutoff | None:
        """Why ``ctx`` no longer counts, if :meth:`end_sockets` ran for its evaluator or
        session since its token was checked (``watching``, a status socket: a session's
        closing does not end it)."""
        for key in (("evaluator", ctx.evaluator_id), ("session", ctx.session_id)):
            cut = self._cut_at.get(key)
            if cut is None or cut[0] <= ctx.epoch:
                continue
            if watching and cut[1] is SocketCutoff.SESSION_CLOSED:
                continue
            return cut[1]
        return None

    def _cut(self, outbox: Outbox, why: SocketCutoff) -> None:
        """Tell ``outbox``'s client why, close it and refuse its messages (under the lock)."""
        cutoff = CUTOFFS[why]
        self._cut_sockets[outbox] = why
        outbox.put_control(encode(Notice(code=why.value, message=cutoff.notice)))
        outbox.close(cutoff.code, cutoff.reason)

    def stop_all(self, timeout_s: float = 10.0) -> None:
        """Discard every running drive and wait until each ended (server shutdown)."""
        with self._lock:
            drives = list(self._drives.values())
        for drive in drives:
            drive.request_end(store=False, reason="server stopping")
        for drive in drives:
            drive.join(timeout_s)

    @property
    def active(self) -> int:
        """How many drives run now."""
        return len(self._drives)

    # ---- sim host events (relay thread; never block) ------------------------------------
    def host_ready(self, drive: int) -> None:
        """The sim host runs ``drive``."""
        session = self._by_id.get(drive)
        if session is not None:
            session.host_ready()

    def host_ticks(self, ticks: list[TickOut]) -> None:
        """States and notices of one scheduler tick, to their drives."""
        for tick in ticks:
            session = self._by_id.get(tick.drive)
            if session is not None:
                session.host_tick(tick)

    def host_ended(self, drive: int, ended: EndedDrive) -> None:
        """The sim host stopped ``drive``."""
        session = self._by_id.get(drive)
        if session is not None:
            session.host_ended(ended)

    def host_lost(self) -> None:
        """The sim host is gone: every running drive fails."""
        with self._lock:
            drives = list(self._drives.values())
        for session in drives:
            session.host_lost()

    # ---- drive callbacks -----------------------------------------------------------------
    def _info(
        self,
        trial_id: int,
        condition: Condition,
        phase: Phase,
        drive: DriveSession | None = None,
        *,
        resumed: bool = False,
        engineering: bool = False,
        context: TrialContext | None = None,
        cues: CueProfile | None = None,
        car: CueVehicle | None = None,
        **result: Any,
    ) -> DriveInfo:
        viewer = drive.viewer if drive is not None else None
        if drive is not None:
            engineering = drive.engineering_readouts
            cues = drive.cues
            car = cue_vehicle(drive.params) if cues is not None else None
        if context is None:
            context = self._owners[trial_id]
        visible = context.visible
        return DriveInfo(
            trial_id=trial_id,
            condition_id=condition.id,
            vehicle_label=visible.label,
            vehicle_name=visible.name,
            powertrain=context.powertrain,
            reference=visible.reference,
            phase=phase,
            instructions=instructions(condition),
            initial_speed_mps=condition.initial_speed_kph / 3.6,
            target_speed_mps=(
                condition.end.target_speed_kph / 3.6
                if condition.end.target_speed_kph is not None
                else None
            ),
            viewer_url=viewer_url(viewer.url_key) if viewer is not None else None,
            cruise_assist=drive.cruise if drive is not None else False,
            resumed=resumed,
            elapsed_s=drive.sim_time_s if drive is not None else 0.0,
            max_drive_s=self.max_drive_s,
            engineering_readouts=engineering,
            cues=cues,
            cue_vehicle=car if cues is not None else None,
            **result,
        )

    def _ready(self, drive: DriveSession) -> None:
        if drive.viewer is not None and self._registry is not None:
            self._registry.add(drive.viewer.url_key, drive.viewer.port)
        outbox = drive.outbox
        if outbox is not None:
            outbox.put_control(
                encode(self._info(drive.trial_id, drive.condition, "driving", drive))
            )

    def _viewer_made(self, drive: DriveSession, viewer: Viewer | None, live: bool) -> None:
        """The drive's viewer was built after the drive ran (``live``: it shows the drive
        now; else the drive ended meanwhile and it was stopped), or could not be (None)."""
        if viewer is None:
            self._tell(drive, "viewer_lost", VIEWER_FAILED)
            return
        if not live:
            self._viewer_pids.pop(viewer.url_key, None)
            return
        if self._registry is not None:
            self._registry.add(viewer.url_key, viewer.port)
        outbox = drive.outbox
        if outbox is not None and drive.alive:
            outbox.put_control(
                encode(self._info(drive.trial_id, drive.condition, "driving", drive))
            )

    def _ended(self, drive: DriveSession, outcome: DriveOutcome) -> None:
        gone = self._lost_keys.pop(drive.drive_id, [])
        if drive.viewer is not None:
            gone.append(drive.viewer.url_key)
            self._viewer_pids.pop(drive.viewer.url_key, None)
        if self._registry is not None:
            for key in gone:
                self._registry.remove(key)
        result: dict[str, Any] = {"lateness": outcome.lateness, "error": outcome.error}
        if outcome.store and outcome.trace is not None:
            result.update(self._persist(drive, outcome))
        phase: Phase = "finished" if result.get("stored") else "ready"
        info = self._info(
            drive.trial_id,
            drive.condition,
            phase,
            cues=drive.cues,
            car=cue_vehicle(drive.params) if drive.cues is not None else None,
            **result,
        )
        with self._lock:
            if self._drives.get(drive.trial_id) is drive:
                del self._drives[drive.trial_id]
                self._drivers.pop(drive.trial_id, None)
            self._by_id.pop(drive.drive_id, None)
            if phase == "finished":
                self._finished[drive.trial_id] = info
            outbox = self._sockets.get(drive.trial_id)
        if outbox is not None:
            outbox.put_control(encode(info))
        log.info(
            "trial %d: drive ended (%s), %d ticks, lateness max %.2f ms p99 %.2f ms",
            drive.trial_id,
            outcome.reason,
            outcome.lateness.ticks,
            outcome.lateness.max_s * 1e3,
            outcome.lateness.p99_s * 1e3,
        )

    def _persist(self, drive: DriveSession, outcome: DriveOutcome) -> dict[str, Any]:
        """Analyse and check the drive, save the trace, update the trial and move the scores of
        its previous drive to the history; the DriveInfo result fields."""
        assert outcome.trace is not None
        analysis = analyse(drive.condition, outcome.trace)
        metrics = jsonable(analysis.result["metrics"]) if analysis.result is not None else None
        try:
            with self._trace_lock, self._sessions() as db:
                trial = db.get(Trial, drive.trial_id)
                if trial is None:
                    raise LookupError(f"trial {drive.trial_id} no longer exists")
                refused = store_trial_trace(db, self._store, trial, outcome.trace)
                # the reference is driven again to compare with it: its scores (if the
                # session scores it) stand for the vehicle, not for one drive
                reference = trial.session_variant.reference
                superseded = 0 if reference else _supersede_scores(db, trial)
                trial.started_at = outcome.started_at
                trial.finished_at = outcome.finished_at
                trial.lateness = outcome.lateness.model_dump()
                trial.metrics = metrics
                trial.protocol_ok = analysis.protocol_ok
                trial.protocol_violations = analysis.violations
                trial.drive_number += 1
                report = outcome.cue_report
                trial.cues = (
                    {
                        "profile": drive.cues.model_dump(),
                        "active": report.active.model_dump() if report is not None else None,
                    }
                    if drive.cues is not None
                    else None
                )
                trial.photon_latency = report.latency.model_dump() if report is not None else None
                db.commit()
        except Exception as exc:
            log.exception("trial %d: the drive could not be stored", drive.trial_id)
            return {"stored": False, "error": f"the drive could not be stored: {exc}"}
        if refused is not None:
            log.error(
                "trial %d: the trace store refused the trace (%s); it is kept in the database "
                "and written to the store when it can be",
                drive.trial_id,
                refused,
            )
        return {
            "stored": True,
            "analysed": metrics is not None,
            "analysis_error": analysis.error,
            "protocol_ok": analysis.protocol_ok,
            "protocol_violations": _violations(analysis.violations),
            "scores_superseded": superseded,
        }


def _supersede_scores(db: Session, trial: Trial) -> int:
    """Move the trial's current scores (given for its drive so far) to its score history;
    how many were moved."""
    now = utcnow()
    scores = list(db.scalars(select(Score).where(Score.trial_id == trial.id)))
    for score in scores:
        db.add(
            ScoreHistory(
                trial_id=trial.id,
                indicator=score.indicator,
                value=score.value,
                comment=score.comment,
                drive_number=trial.drive_number,
                created_at=score.created_at,
                updated_at=score.updated_at,
                superseded_at=now,
            )
        )
        db.delete(score)
    return len(scores)
