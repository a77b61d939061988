"""Every message of the drive websocket ``/ws/drive/{trial}``, as tagged pydantic unions.

Each message is one JSON object whose ``type`` field names its shape.

Client → server (:data:`ClientMessage`):

- ``hello``  ``{"type": "hello", "token": "<evaluator token>"}``: authenticates the socket when
  no ``Authorization: Bearer`` header was sent (browsers cannot send one). Must come first.
- ``pedal``  ``{"type": "pedal", "throttle": 0.42, "brake": 0, "t_ms": 123456.7}``: pedal
  positions in [0, 1] (0 released, 1 fully pressed) and the client's own clock in ms, echoed
  back in ``state.echo_t_ms``. Only the newest pedal message counts; send it on change and at
  least every 100 ms (after :data:`~backend.simhost.drive.INPUT_TIMEOUT_S` without one the
  pedals go to zero).
- ``start``  ``{"type": "start", "cruise_assist": false}``: begin a new drive of the trial
  (also repeats a finished one). ``cruise_assist`` lets the server bring the car to the
  condition's initial speed and hand over on the first pedal input.
- ``cruise`` ``{"type": "cruise", "enabled": true}``: switch the cruise assist during a drive.
- ``finish`` ``{"type": "finish"}``: end the drive; it is stored and analysed.
- ``abort``  ``{"type": "abort"}``: end the drive and discard it.
- ``cues``   ``{"type": "cues", "active": {...}, "latency": {...}}``: what the page's cues
  deliver (:class:`backend.schemas.cues.CuesActive`, :class:`~backend.schemas.cues.PhotonLatency`),
  sent during a drive and right before ``finish``; the last one is stored with the drive.

Server → client (:data:`ServerMessage`):

- ``drive``: the drive's phase and everything the page shows about it (sent on connect, on
  every phase change, and when the drive's 3D view is ready or changes: ``phase`` is
  ``driving`` as soon as the car runs, ``viewer_url`` follows once the view is built). A
  finished drive says whether it followed its condition (``protocol_ok``,
  ``protocol_violations`` in plain words) and whether the trial's earlier scores went to its
  history (``scores_superseded``: score it again).
- ``state``: the vehicle state, streamed at ≥ 30 Hz while driving (SI units, positive
  acceleration = forward, positive pitch = nose up); its objective readouts are null unless
  the session shows engineering readouts (``drive.engineering_readouts``). Its fields depend
  on the vehicle's ``powertrain`` (named in the message and in the drive info): a fuel cell
  vehicle's state has motor, fuel cell and battery readouts, a conventional vehicle's the
  engine speed and gear (always: a driver sees a tachometer and the gear), engine torque,
  converter slip and fuel flow; the other powertrain's fields are absent, never zero-filled.
  With a cue profile (``drive.cues``) its ``cue`` carries what the page's cues are computed
  from (never shown as numbers; also only the vehicle's own powertrain's signals).
- ``notice``: something the driver should know (input lost, cruise handed over, …).
- ``error``: a message that was refused; it names the field and the allowed values. The drive
  goes on. Values the client sent are echoed at most :data:`MAX_ECHO_CHARS` characters long;
  while a socket is behind, identical errors (same field) are merged into one with
  ``repeated`` > 1.

The evaluator's status socket ``/ws/status`` (:mod:`backend.drive.status`) takes only the
``hello`` and sends ``session`` (:class:`SessionStatusOut`: the session's status, on connect
and on every change), ``notice`` and ``error``.

Client messages nested deeper than :data:`MAX_DEPTH` (arrays or objects in objects …) are
refused before they are parsed (``body``: "is nested too deeply"); the socket goes on.
"""

from __future__ import annotations

import json
import re
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    TypeAdapter,
    ValidationError,
    model_validator,
)

from backend.domain import SessionStatus
from backend.errors import field_path
from backend.schemas import float_range
from backend.schemas.cues import CueProfile, CuesActive, PhotonLatency

if TYPE_CHECKING:  # to a type checker, the ranged numbers are plain floats
    Pedal01 = float
    ClientMs = float
else:
    Pedal01 = float_range(0.0, 1.0)
    ClientMs = float_range(-1e15, 1e15)
Phase = Literal["ready", "driving", "finished"]
Powertrain = Literal["fcv", "conventional"]


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Hello(_In):
    """Authenticate the socket with the evaluator's invite token."""

    type: Literal["hello"]
    token: Annotated[str, Field(min_length=1, max_length=200)]


class PedalInput(_In):
    """Pedal positions: 0 = released, 1 = fully pressed; ``t_ms`` the client's clock (ms)."""

    type: Literal["pedal"]
    throttle: Pedal01
    brake: Pedal01
    t_ms: ClientMs


class Start(_In):
    """Begin a (new) drive of the trial."""

    type: Literal["start"]
    cruise_assist: StrictBool = False


class Cruise(_In):
    """Switch the cruise assist on or off during a drive."""

    type: Literal["cruise"]
    enabled: StrictBool


class Finish(_In):
    """End the drive; it is stored with the trial and analysed."""

    type: Literal["finish"]


class Abort(_In):
    """End the drive and discard its recording."""

    type: Literal["abort"]


class CueReport(_In):
    """What the page's cues deliver in this drive: which are active, and the latencies the page
    measured (kept with the drive; the newest report before it ends is stored)."""

    type: Literal["cues"]
    active: CuesActive
    latency: PhotonLatency


ClientMessage = Annotated[
    Hello | PedalInput | Start | Cruise | Finish | Abort | CueReport, Field(discriminator="type")
]
CLIENT_TYPES = ("hello", "pedal", "start", "cruise", "finish", "abort", "cues")


class _Out(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Lateness(_Out):
    """How far the real-time loop's ticks started behind their deadlines (seconds)."""

    ticks: int = Field(description="ticks run")
    tick_s: float = Field(description="tick period")
    mean_s: float
    p99_s: float
    max_s: float
    missed: int = Field(description="ticks later than missed_threshold_s")
    missed_threshold_s: float
    skipped: int = Field(description="ticks dropped after the loop fell far behind")
    scheduling: str = Field(
        default="-",
        description="how the sim host was scheduled: SCHED_FIFO priority …, nice …, or normal",
    )


class ProtocolViolationOut(_Out):
    """One way the drive did not follow its condition (``sim_core.events.check_protocol``)."""

    code: str = Field(description="a stable name, e.g. initial_speed_not_held, ended_early")
    message: str = Field(description="what went wrong, in plain words")


class CueVehicle(_Out):
    """What the page's sound and rumble need to know of the car (normalising its signals)."""

    powertrain: Literal["fcv", "conventional"]
    motor_peak_torque_Nm: float | None = Field(description="FCV: the motor's peak torque")
    fc_max_power_W: float | None = Field(description="FCV: the fuel cell system's rated power")
    engine_peak_torque_Nm: float | None = Field(description="conventional: full-load torque")
    engine_idle_rpm: float | None = Field(description="conventional: idle speed")


class DriveInfo(_Out):
    """The drive's phase and what the page shows about it."""

    type: Literal["drive"] = "drive"
    trial_id: int
    condition_id: str
    vehicle_label: str = Field(description="the vehicle's blind label (Vehicle A)")
    vehicle_name: str | None = Field(
        description="the vehicle's name, or None when the session is blinded"
    )
    powertrain: Powertrain = Field(
        default="fcv",
        description="the vehicle's powertrain: which fields its state messages have and which "
        "gauges the page shows (conventional: engine speed and gear)",
    )
    reference: bool = Field(
        default=False,
        description="the trial drives the session's reference vehicle (labelled 'Reference', "
        "never blinded); driving it again moves no scores",
    )
    phase: Phase
    instructions: list[str] = Field(description="what to do, in plain words")
    initial_speed_mps: float = Field(description="speed to reach and hold before the action")
    target_speed_mps: float | None = Field(description="speed that ends the action, if any")
    viewer_url: str | None = Field(description="the 3D view of this drive (same origin)")
    cruise_assist: bool
    resumed: bool = Field(description="this socket took over a drive already running")
    elapsed_s: float = Field(description="simulated time of the current drive")
    max_drive_s: float = Field(description="a drive is finished automatically after this")
    lateness: Lateness | None = None
    stored: bool = Field(default=False, description="the finished drive is stored")
    analysed: bool = Field(default=False, description="objective metrics were computed")
    analysis_error: str | None = Field(default=None, description="why no metrics were computed")
    error: str | None = Field(default=None, description="why the drive could not be stored")
    protocol_ok: bool | None = Field(
        default=None,
        description="the finished drive followed its condition (null: not driven or not checked)",
    )
    protocol_violations: list[ProtocolViolationOut] = Field(
        default_factory=list, description="how the finished drive did not follow its condition"
    )
    scores_superseded: int = Field(
        default=0,
        description="scores of the trial's previous drive moved to its history by this drive: "
        "it needs scoring again",
    )
    engineering_readouts: bool = Field(
        default=False,
        description="the session shows objective readouts (state messages carry them)",
    )
    cues: CueProfile | None = Field(
        default=None, description="the session's cue profile (null: no cues, the 3D view only)"
    )
    cue_vehicle: CueVehicle | None = Field(
        default=None, description="the car as the cues need it (with a cue profile)"
    )


_ENGINEERING = "; null unless the session shows engineering readouts"


class CueSignals(_Out):
    """What the page's cues are computed from (the drive's state; SI units). The signals of
    one powertrain only (:data:`CUE_NOT_APPLICABLE`): a conventional car's have no fuel cell
    or regenerative braking, a fuel cell car's no engine speed, load or gear."""

    accel_mps2: float = Field(description="longitudinal acceleration, + forward")
    pitch_rad: float = Field(description="body pitch, + nose up")
    heave_m: float = Field(description="body heave, + up")
    heave_rate_mps: float
    motor_speed_radps: float = Field(description="FCV motor; conventional: transmission output")
    motor_torque_Nm: float
    regen_brake_torque_Nm: float | None = Field(
        default=None, description="FCV: braking by the motor, at the wheels"
    )
    fc_stack_power_W: float | None = Field(default=None, description="FCV")
    engine_speed_radps: float | None = Field(default=None, description="conventional")
    engine_load: float | None = Field(default=None, description="conventional: 0..1")
    gear: float | None = Field(default=None, description="conventional")


FCV_STATE_FIELDS = (
    "motor_torque_Nm", "motor_speed_radps", "fc_power_W", "battery_soc", "battery_power_W",
)  # fmt: skip
"""The state message's fields of a fuel cell vehicle only."""
CONVENTIONAL_STATE_FIELDS = (
    "engine_speed_rpm", "gear", "engine_torque_Nm", "converter_slip_rpm", "fuel_flow_kgps",
)  # fmt: skip
"""The state message's fields of a conventional vehicle only."""
POWERTRAIN_ONLY: dict[str, tuple[str, ...]] = {
    "fcv": FCV_STATE_FIELDS,
    "conventional": CONVENTIONAL_STATE_FIELDS,
}
NOT_APPLICABLE: dict[str, set[str]] = {
    "fcv": set(CONVENTIONAL_STATE_FIELDS),
    "conventional": set(FCV_STATE_FIELDS),
}
"""Per powertrain, the state fields that do not apply to it (left out of its messages)."""
CUE_NOT_APPLICABLE: dict[str, set[str]] = {
    "fcv": {"engine_speed_radps", "engine_load", "gear"},
    "conventional": {"regen_brake_torque_Nm", "fc_stack_power_W"},
}
"""Per powertrain, the cue signals that do not apply to it (left out of its messages)."""


class VehicleStateOut(_Out):
    """One streamed sample of the vehicle state (SI units; engine speeds in rpm).

    The objective readouts (acceleration, jerk, pitch, motor, fuel cell and battery; engine
    torque, converter slip and fuel flow) are null unless the session's
    ``engineering_readouts`` is on: an evaluator sees what a driver sees, which for a
    conventional vehicle includes its tachometer and gear (``engine_speed_rpm``, ``gear``).
    The fields of the other powertrain are never sent (:data:`NOT_APPLICABLE`): a
    conventional car's state has no fuel cell power, a fuel cell car's no engine speed.
    """

    type: Literal["state"] = "state"
    powertrain: Powertrain = Field(default="fcv", description="which powertrain's fields follow")
    time_s: float = Field(description="simulated time since the drive started")
    speed_mps: float = Field(description="+ forward")
    accel_mps2: float | None = Field(
        description="longitudinal acceleration, + forward" + _ENGINEERING
    )
    jerk_mps3: float | None = Field(
        description="d(accel)/dt of acceleration low-passed at 5 Hz" + _ENGINEERING
    )
    pitch_rad: float | None = Field(description="+ nose up" + _ENGINEERING)
    motor_torque_Nm: float | None = Field(
        default=None, description="motor torque (fuel cell vehicle)" + _ENGINEERING
    )
    motor_speed_radps: float | None = Field(
        default=None, description="motor speed (fuel cell vehicle)" + _ENGINEERING
    )
    fc_power_W: float | None = Field(
        default=None, description="net fuel cell system power (fuel cell vehicle)" + _ENGINEERING
    )
    battery_soc: float | None = Field(
        default=None, description="0..1 (fuel cell vehicle)" + _ENGINEERING
    )
    battery_power_W: float | None = Field(
        default=None, description="+ discharge (fuel cell vehicle)" + _ENGINEERING
    )
    engine_speed_rpm: float | None = Field(
        default=None, description="engine speed (conventional vehicle; always shown)"
    )
    gear: int | None = Field(
        default=None, description="engaged gear, 1 = first (conventional vehicle; always shown)"
    )
    engine_torque_Nm: float | None = Field(
        default=None, description="engine brake torque (conventional vehicle)" + _ENGINEERING
    )
    converter_slip_rpm: float | None = Field(
        default=None,
        description="torque converter slip, engine - turbine speed (conventional vehicle)"
        + _ENGINEERING,
    )
    fuel_flow_kgps: float | None = Field(
        default=None, description="fuel mass flow (conventional vehicle)" + _ENGINEERING
    )
    distance_m: float
    throttle: float = Field(description="pedal applied in this tick, 0..1")
    brake: float = Field(description="pedal applied in this tick, 0..1")
    cruise: bool = Field(description="the cruise assist drives the pedals")
    input_lost: bool = Field(description="no pedal input for the timeout: pedals held at 0")
    echo_t_ms: float | None = Field(description="t_ms of the newest pedal message applied")
    echo_server_ms: float | None = Field(
        default=None,
        description="in the first state that applies a pedal message only: ms from that "
        "message reaching the server to this state being encoded (the sim host's wait for "
        "its tick, the tick and the hand-over; the client's round trip minus this is its "
        "own and the network's share); null in the other states",
    )
    lateness_ms: float = Field(description="how late this tick started")
    cue: CueSignals | None = Field(default=None, description="with a cue profile only")

    @model_validator(mode="after")
    def _own_fields_only(self) -> VehicleStateOut:
        given = sorted(f for f in NOT_APPLICABLE[self.powertrain] if getattr(self, f) is not None)
        if self.cue is not None:
            cue = self.cue
            given += [f"cue.{f}" for f in sorted(CUE_NOT_APPLICABLE[self.powertrain])
                      if getattr(cue, f) is not None]  # fmt: skip
        if given:
            raise ValueError(f"{', '.join(given)}: not part of a {self.powertrain} vehicle's state")
        return self


NoticeCode = Literal[
    "input_lost", "input_back", "cruise_handover", "cruise_off", "taken_over", "time_limit",
    "viewer_lost", "viewer_back", "revoked", "session_closed", "session_deleted",
]  # fmt: skip


class Notice(_Out):
    """Something the driver should know; the drive goes on."""

    type: Literal["notice"] = "notice"
    code: NoticeCode
    message: str


class ErrorOut(_Out):
    """A refused message: which field, what was wrong, what is allowed."""

    type: Literal["error"] = "error"
    field: str
    message: str
    allowed: str
    repeated: int = Field(
        default=1, description="how many refused messages this error stands for (merged)"
    )


class SessionStatusOut(_Out):
    """The evaluator's session status (status socket): on connect and on every change."""

    type: Literal["session"] = "session"
    session_id: int
    status: SessionStatus = Field(
        description="draft, open (drives and scores possible) or closed (neither)"
    )


ServerMessage = Annotated[
    DriveInfo | VehicleStateOut | Notice | ErrorOut | SessionStatusOut,
    Field(discriminator="type"),
]

_CLIENT = TypeAdapter(ClientMessage)
SERVER = TypeAdapter(ServerMessage)

_ALLOWED = {
    "type": f"one of: {', '.join(CLIENT_TYPES)}",
    "throttle": "a number from 0 to 1",
    "brake": "a number from 0 to 1",
    "t_ms": "a number (the client's clock in ms)",
    "token": "the evaluator token of the invite link",
    "cruise_assist": "true or false",
    "enabled": "true or false",
    "body": "one JSON object with a 'type' field",
    "active": "{visual, sound, haptics: true or false, notes: [text]}",
    "latency": "{n, p50_ms, p99_ms, max_ms, sound_p50_ms, rumble_p50_ms, camera_hz}",
}


class MessageError(ValueError):
    """A client message that could not be accepted; ``error`` is what the client gets back."""

    def __init__(self, error: ErrorOut) -> None:
        super().__init__(f"{error.field}: {error.message}")
        self.error = error


MAX_ECHO_CHARS = 40
"""Longest piece of client input an error message repeats (longer ones are cut with …)."""
MAX_FIELD_CHARS = 40
MAX_MESSAGE_CHARS = 240
MAX_DEPTH = 4
"""Deepest nesting of arrays/objects a client message may have (they are all flat: 1)."""


def clip(text: str, limit: int) -> str:
    """``text``, cut to ``limit`` characters (an ellipsis marks the cut)."""
    return text if len(text) <= limit else text[: limit - 1] + "…"


def echo(value: Any) -> str:
    """``repr(value)`` as an error message may quote it: at most :data:`MAX_ECHO_CHARS`."""
    return clip(repr(value), MAX_ECHO_CHARS)


def error_out(field: str, message: str, allowed: str | None = None) -> ErrorOut:
    """An error message for ``field`` with its allowed values (looked up when not given);
    field and message are cut to a bounded length."""
    return ErrorOut(
        field=clip(field, MAX_FIELD_CHARS),
        message=clip(message, MAX_MESSAGE_CHARS),
        allowed=allowed or _ALLOWED.get(field) or _ALLOWED.get(re.split(r"[.\[]", field)[0], "-"),
    )


def _first_error(exc: ValidationError) -> ErrorOut:
    error = exc.errors()[0]
    loc = list(error.get("loc", ()))
    if loc and loc[0] in CLIENT_TYPES:  # the union's tag comes first: drop it
        loc = loc[1:]
    field = field_path(loc) if loc else "body"
    kind = error.get("type", "")
    if kind == "union_tag_invalid":
        got = error.get("ctx", {}).get("tag", "?")
        return error_out("type", f"unknown message type {echo(got)}")
    if kind == "union_tag_not_found":
        return error_out("type", "is required")
    if kind == "missing":
        return error_out(field, "is required")
    if kind == "extra_forbidden":
        return error_out(field, "is not a field of this message", "no other fields")
    if kind in ("model_type", "model_attributes_type"):
        return error_out("body", "must be a JSON object")
    message = str(error.get("msg", "is invalid"))
    if "input" in error:  # the message may quote the value: never at full length
        quoted = repr(error["input"])
        if len(quoted) > MAX_ECHO_CHARS:
            message = message.replace(quoted, echo(error["input"]))
    return error_out(field, message)


class _NonFinite(ValueError):
    """A ``NaN``/``Infinity`` literal met while parsing."""

    def __init__(self, constant: str) -> None:
        super().__init__(constant)
        self.constant = constant


def _reject_constants(constant: str) -> Any:
    raise _NonFinite(constant)


def parse_client_message(
    raw: str | bytes,
) -> Hello | PedalInput | Start | Cruise | Finish | Abort | CueReport:
    """Parse and validate one client message; :class:`MessageError` names the bad field.

    ``NaN``/``Infinity`` literals (which JSON does not have but lenient encoders write) are
    refused like any other non-number. A message nested deeper than :data:`MAX_DEPTH` is
    refused before it is parsed.
    """
    if not nesting_ok(raw):
        raise MessageError(error_out("body", f"is nested too deeply (at most {MAX_DEPTH} levels)"))
    try:
        data = json.loads(raw, parse_constant=_reject_constants)
    except _NonFinite as exc:
        where = _constant_field(raw)
        raise MessageError(
            error_out(where, f"must be a finite number, got {exc.constant}")
        ) from None
    except ValueError as exc:
        raise MessageError(error_out("body", f"is not valid JSON ({exc})")) from None
    except RecursionError:  # nesting_ok let it through: it is never parsed that deep
        raise MessageError(error_out("body", "is nested too deeply")) from None
    if not isinstance(data, dict):
        raise MessageError(error_out("body", f"must be a JSON object, got {type(data).__name__}"))
    try:
        return _CLIENT.validate_python(data)
    except ValidationError as exc:
        raise MessageError(_first_error(exc)) from None


_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.S)
_NOT_BRACKET = re.compile(r"[^\[\]{}]+")
_BRACES = str.maketrans("{}", "[]")


def nesting_ok(raw: str | bytes) -> bool:
    """Whether ``raw`` nests arrays/objects at most :data:`MAX_DEPTH` deep: strings are
    blanked, then innermost bracket pairs are removed once per level, at most
    :data:`MAX_DEPTH` times (each a linear scan). Unbalanced brackets beyond that depth count
    as too deep; the JSON parser refuses any that are left."""
    text = raw.decode("utf-8", "replace") if isinstance(raw, bytes) else raw
    if text.count("[") + text.count("{") <= MAX_DEPTH:
        return True
    brackets = _NOT_BRACKET.sub("", _STRING.sub("", text)).translate(_BRACES)
    for _ in range(MAX_DEPTH):
        inner = brackets.replace("[]", "")
        if not inner:
            return True
        if len(inner) == len(brackets):
            break
        brackets = inner
    return False


def _constant_field(raw: str | bytes) -> str:
    """The key whose value is a NaN/Infinity literal (best effort; ``body`` if unknown)."""
    text = raw.decode("utf-8", "replace") if isinstance(raw, bytes) else raw
    found = re.search(r'"([A-Za-z_]+)"\s*:\s*-?(NaN|Infinity)', text)
    return found.group(1) if found else "body"


def encode(message: DriveInfo | VehicleStateOut | Notice | ErrorOut | SessionStatusOut) -> str:
    """The JSON text of a server message (non-finite floats become null); a state message
    without the fields that do not apply to its powertrain."""
    if isinstance(message, VehicleStateOut):
        exclude: dict[str, Any] = dict.fromkeys(NOT_APPLICABLE[message.powertrain], True)
        if message.cue is not None:
            exclude["cue"] = CUE_NOT_APPLICABLE[message.powertrain]
        return message.model_dump_json(exclude=exclude)
    return message.model_dump_json()
