"""The headless test matrix: every condition driven by the robot, recorded and measured.

The robot (:mod:`sim_core.driver`) drives n vehicles at once (one per condition, or per
parameter set), all stepped by one :class:`~sim_core.model.VehicleModel` batch in ticks of
``TICK_STEPS`` model steps. Per vehicle it goes through three phases:

1. **hold**: from standstill the brake is held; at speed, the robot's speed controller
   (:class:`~sim_core.driver.SpeedController`) holds the condition's initial speed. The program
   starts once the speed has stayed within +-0.5 km/h for 2 s (``HOLD_S``); a vehicle that
   cannot settle within ``HOLD_TIMEOUT_S`` is reported as such.
2. **program**: the condition's pedal program as data (:mod:`sim_core.conditions`,
   :func:`~sim_core.driver.program_pedal`): a step to ``level`` over ``apply_time_s`` (released
   over the same time after ``release_after_s``), a ramp to ``level`` over ``ramp_time_s``, or
   continued speed holding (uniform speed, on the seeded road of :mod:`sim_core.road`: grade
   changes, roughness under both axles, gusts).
3. **done**: at the target speed, after ``duration_s``, or at ``max_time_s`` (target not reached).
   From then on the vehicle is no longer stepped (the batch goes on until its last vehicle is
   done; each vehicle's step is its own, so the others' results do not change).

Recorded traces are sampled every tick (5 ms); events (``t_start_s``, ``t_release_s``,
``t_end_s``, speeds, ``reached_target``) go with them to :func:`sim_core.metrics.compute_metrics`
and the predicted ratings. :func:`sim_core.events.analyze_drive` finds the same events in a
human's recorded drive so the browser drives are measured exactly like the robot's.
:func:`anchor_to_reference` re-predicts a result's scores relative to a reference vehicle's
result over the same conditions (4 = the reference).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim_core import layout as L
from sim_core.conditions import Condition, get_condition
from sim_core.driver import (
    DT_S,
    HOLD_S,
    HOLD_TIMEOUT_S,
    HOLD_TOL_KPH,
    PROGRAM_KIND,
    PedalInverse,
    SpeedController,
    program_pedal,
)
from sim_core.metrics import compute_metrics
from sim_core.model import VehicleModel
from sim_core.params import VehicleParams
from sim_core.ratings import IndicatorRating, predict_scores, predict_scores_anchored
from sim_core.road import RoadDisturbance

TICK_STEPS = 5  # 5 ms driver tick and trace sample period

TRACE_FIELDS = (
    "time_s", "speed_mps", "accel_mps2", "jerk_mps3", "pitch_rad", "pitch_rate_radps",
    "motor_speed_radps", "motor_torque_Nm", "target_torque_Nm", "fc_power_W",
    "battery_power_W", "battery_soc", "brake_torque_Nm", "wheel_slip", "h2_mass_kg",
    "distance_m", "engine_speed_radps", "gear", "engine_torque_Nm", "converter_slip_radps",
    "fuel_flow_kgps", "fuel_mass_kg",
)  # fmt: skip
"""The state fields recorded per condition; a run's trace keeps those of its vehicle's
powertrain (:func:`trace_fields`)."""
_TRACE_COLS = np.array([L.STATE_INDEX[f] for f in TRACE_FIELDS])


def trace_fields(powertrain: str) -> tuple[str, ...]:
    """The :data:`TRACE_FIELDS` a ``powertrain`` vehicle's traces have: the other
    powertrain's state (a conventional car's fuel cell power, a fuel cell car's engine speed)
    is left out, not zero-filled."""
    own = set(L.POWERTRAIN_STATE_FIELDS[powertrain])
    return tuple(f for f in TRACE_FIELDS if f in own)


@dataclass
class ConditionRun:
    """One condition driven by the robot: its trace, events, metrics and predicted scores."""

    condition: Condition
    trace: dict[str, np.ndarray]
    events: dict[str, Any]
    metrics: dict[str, Any] = field(default_factory=dict)
    predicted_scores: dict[str, float | None] = field(default_factory=dict)
    status: str = "ok"  # ok | target_not_reached | hold_failed


@dataclass
class MatrixResult:
    """The headless matrix for one vehicle: per-condition runs in the order asked for."""

    runs: list[ConditionRun]

    @property
    def traces(self) -> dict[str, dict[str, np.ndarray]]:
        return {r.condition.id: r.trace for r in self.runs}

    def to_json(self, vehicle: str | dict[str, Any]) -> dict[str, Any]:
        """The CLI/REST shape: {"vehicle": …, "results": [{condition, category, metrics, …}]}."""
        return {
            "vehicle": vehicle,
            "results": [
                {
                    "condition": r.condition.id,
                    "category": r.condition.category,
                    "status": r.status,
                    "metrics": r.metrics,
                    "predicted_scores": r.predicted_scores,
                }
                for r in self.runs
            ],
        }


def drive_conditions(
    params: VehicleParams | Sequence[VehicleParams],
    conditions: Sequence[Condition],
    progress: Callable[[float], None] | None = None,
    seed: int = 2024,
    road_seeds: Sequence[int] | None = None,
) -> list[ConditionRun]:
    """Drive every condition (vehicle i drives conditions[i]) in one vectorized batch.

    ``params`` is one parameter set for all, or one per condition. Returns the runs with traces
    and events; metrics are filled in by :func:`run_matrix`. A condition with a road
    disturbance meets the road of seed ``seed + i``, or ``road_seeds[i]`` when given (a batch
    of several vehicles per condition gives each the seed the condition has in the matrix).
    """
    n = len(conditions)
    plist = [params] * n if isinstance(params, VehicleParams) else list(params)
    if len(plist) != n:
        raise ValueError(f"give one parameter set or one per condition ({n}), got {len(plist)}")
    seeds = [seed + i for i in range(n)] if road_seeds is None else [int(s) for s in road_seeds]
    if len(seeds) != n:
        raise ValueError(f"give one road seed per condition ({n}), got {len(seeds)}")
    car = VehicleModel(plist if len(set(map(id, plist))) > 1 else plist[0], n=n, dt_s=DT_S)
    tick = DT_S * TICK_STEPS
    v0 = np.array([c.initial_speed_kph / 3.6 for c in conditions])
    car.reset(v0 * 3.6)
    inv = PedalInverse(plist, n, car)
    ctl = SpeedController(inv, n, tick)
    ctl.prime(v0, car.hold_throttle())

    kind = np.array([PROGRAM_KIND[c.pedal.kind] for c in conditions])
    level = np.array([c.pedal.level if c.pedal.level is not None else 0.0 for c in conditions])
    apply = np.array([c.pedal.apply_time_s or 0.15 for c in conditions])
    ramp = np.array([c.pedal.ramp_time_s or 1.0 for c in conditions])
    release = np.array(
        [c.pedal.release_after_s if c.pedal.release_after_s else np.inf for c in conditions]
    )
    target = np.array(
        [c.end.target_speed_kph / 3.6 if c.end.target_speed_kph else np.inf for c in conditions]
    )
    duration = np.array([c.end.duration_s or np.inf for c in conditions])
    max_time = np.array([c.end.max_time_s for c in conditions])
    disturbed = np.array([c.road_disturbance for c in conditions])
    wheelbase = np.array([p.vehicle.wheelbase_m for p in plist])
    standstill = v0 <= 0.0
    dist_idx = np.flatnonzero(disturbed)
    road = (
        RoadDisturbance([seeds[i] for i in dist_idx], wheelbase[dist_idx])
        if dist_idx.size
        else None
    )

    phase = np.zeros(n, int)  # 0 hold, 1 program, 2 done
    in_tol_since = np.where(standstill, 0.0, np.nan)
    t_start = np.full(n, np.nan)
    t_end = np.full(n, np.nan)
    p0 = np.zeros(n)
    status = ["ok"] * n
    reached = np.zeros(n, bool)

    horizon = float(np.max(HOLD_TIMEOUT_S + max_time)) + 1.0
    n_ticks = math.ceil(horizon / tick)
    rec = np.empty((n_ticks + 1, n, len(TRACE_FIELDS)))
    rec_pedals = np.empty((n_ticks + 1, n, 2))
    rec[0] = car.x[:, _TRACE_COLS]
    rec_pedals[0, :, 0] = ctl.throttle * ~standstill
    rec_pedals[0, :, 1] = np.where(standstill, 0.3, 0.0)
    last = np.zeros(n, int)
    zeros = np.zeros(n)
    throttle = rec_pedals[0, :, 0].copy()
    brake = rec_pedals[0, :, 1].copy()
    k = 0
    for k in range(1, n_ticks + 1):
        t = car.state.time_s.copy()
        v = car.state.speed_mps.copy()
        wm = car.state.motor_speed_radps.copy()
        # --- phase transitions
        holding = phase == 0
        ok_now = np.abs(v - v0) * 3.6 <= HOLD_TOL_KPH
        in_tol_since = np.where(holding & ok_now & np.isnan(in_tol_since), t, in_tol_since)
        in_tol_since = np.where(holding & ~ok_now, np.nan, in_tol_since)
        start_now = holding & (t - np.nan_to_num(in_tol_since, nan=np.inf) >= HOLD_S)
        if start_now.any():
            phase = np.where(start_now, 1, phase)
            t_start = np.where(start_now, t, t_start)
            p0 = np.where(start_now, throttle, p0)
        fail = holding & (t >= HOLD_TIMEOUT_S)
        for failed in np.flatnonzero(fail):
            status[failed] = "hold_failed"
        tau = t - t_start
        prog = phase == 1
        hit_target = prog & (v >= target)
        timed_out = prog & (tau >= np.minimum(duration, max_time))
        finish = hit_target | timed_out | fail
        if finish.any():
            reached |= hit_target
            for missed in np.flatnonzero(timed_out & np.isfinite(target) & ~hit_target):
                status[missed] = "target_not_reached"
            t_end = np.where(finish, t, t_end)
            last = np.where(finish, k - 1, last)
            phase = np.where(finish, 2, phase)
        finished = int(np.count_nonzero(phase == 2))
        if finished == n:
            break
        # --- pedals
        cruise = (phase == 0) & ~standstill | (phase == 1) & (kind == 2)
        v_ref = v0
        th_c, br_c = ctl.update(v_ref, zeros, v, wm, cruise)
        th_p = program_pedal(kind, p0, level, apply, ramp, release, np.maximum(tau, 0.0))
        throttle = np.where(
            cruise,
            th_c,
            np.where(phase == 1, th_p, np.where(standstill & (phase == 0), 0.0, throttle)),
        )
        brake = np.where(cruise, br_c, np.where(standstill & (phase == 0), 0.3, 0.0))
        throttle = np.where(phase == 2, 0.0, throttle)
        brake = np.where(phase == 2, 0.0, brake)
        if road is not None:
            r = road.at(t[dist_idx], car.state.distance_m[dist_idx])
            car.env[dist_idx, L.GRADE] = r["grade_rad"]
            car.env[dist_idx, L.WIND] = r["wind_mps"]
            car.env[dist_idx, L.ZROAD_F] = r["z_front_m"]
            car.env[dist_idx, L.ZROAD_R] = r["z_rear_m"]
        # a vehicle that is done keeps its state: its trace ended before this tick
        driving = None if finished == 0 else np.flatnonzero(phase != 2)
        car.step(throttle, brake, n_steps=TICK_STEPS, only=driving)
        rec[k] = car.x[:, _TRACE_COLS]
        rec_pedals[k, :, 0] = throttle
        rec_pedals[k, :, 1] = brake
        if progress is not None and k % 200 == 0:
            progress(
                min(float(np.mean(np.where(phase == 2, 1.0, np.minimum(t / horizon, 0.99)))), 0.99)
            )
    last = np.where(phase == 2, last, k)
    runs = []
    for i, cond in enumerate(conditions):
        end = int(last[i]) + 1
        own = trace_fields(plist[i].powertrain)
        trace = {f: rec[:end, i, j].copy() for j, f in enumerate(TRACE_FIELDS) if f in own}
        trace["throttle"] = rec_pedals[:end, i, 0].copy()
        trace["brake"] = rec_pedals[:end, i, 1].copy()
        events = {
            "t_start_s": None if np.isnan(t_start[i]) else float(t_start[i]),
            "t_release_s": None
            if not np.isfinite(release[i]) or np.isnan(t_start[i])
            else float(t_start[i] + release[i]),
            "t_end_s": float(trace["time_s"][-1]),
            "initial_speed_mps": float(v0[i]),
            "target_speed_mps": None if not np.isfinite(target[i]) else float(target[i]),
            "reached_target": bool(reached[i]),
        }
        runs.append(ConditionRun(cond, trace, events, status=status[i]))
    if progress is not None:
        progress(1.0)
    return runs


def measure(run: ConditionRun) -> ConditionRun:
    """Fill in a run's objective metrics and predicted scores (none if the hold failed)."""
    if run.events["t_start_s"] is None:
        run.metrics = {}
        run.predicted_scores = dict.fromkeys(run.condition.indicators)
        return run
    run.metrics = compute_metrics(run.condition, run.trace, run.events)
    run.predicted_scores = predict_scores(run.condition, run.metrics)
    return run


def run_matrix(
    params: VehicleParams,
    conditions: Sequence[Condition],
    progress: Callable[[float], None] | None = None,
    keep_traces: bool = False,
) -> MatrixResult:
    """The headless test matrix for one vehicle: drive, record, measure, predict.

    Conditions run as one vectorized batch. ``progress`` (0..1) is called from this thread:
    driving takes the first 80 %, measuring the rest. Traces are dropped unless
    ``keep_traces`` (they are large: 200 Hz x 16-18 signals per condition).
    """
    conds = list(conditions)
    if not conds:
        raise ValueError("no conditions to run")

    def drive_progress(f: float) -> None:
        if progress is not None:
            progress(0.8 * f)

    runs = drive_conditions(params, conds, drive_progress)
    for j, run in enumerate(runs):
        measure(run)
        if not keep_traces:
            run.trace = {}
        if progress is not None:
            progress(0.8 + 0.2 * (j + 1) / len(runs))
    return MatrixResult(runs)


def anchor_to_reference(
    payload: dict[str, Any],
    reference: dict[str, Any],
    fns: Mapping[str, IndicatorRating] | None = None,
) -> dict[str, Any]:
    """A result in the :meth:`MatrixResult.to_json` shape with its predicted scores anchored
    to a reference vehicle's result (same shape) over the same conditions.

    Per condition ``predicted_scores`` becomes
    :func:`sim_core.ratings.predict_scores_anchored` of its metrics against the reference's
    (4 = the reference), ``predicted_scores_absolute`` keeps the packaged scores; a condition
    the reference did not drive, or that either vehicle did not complete (``status`` not
    ``ok``), has no anchored scores (None). The result gains ``reference``: the reference's
    ``vehicle`` and its per-condition ``status``, ``metrics`` and packaged predicted scores.
    """
    by_condition = {r["condition"]: r for r in reference["results"]}
    results = []
    for row in payload["results"]:
        condition = get_condition(row["condition"])
        ref = by_condition.get(row["condition"])
        if ref is None or row["status"] != "ok" or ref["status"] != "ok":
            anchored: dict[str, float | None] = dict.fromkeys(condition.indicators)
        else:
            anchored = predict_scores_anchored(condition, row["metrics"], ref["metrics"], fns)
        results.append(
            {
                **row,
                "predicted_scores": anchored,
                "predicted_scores_absolute": row["predicted_scores"],
            }
        )
    reference_block = {
        "vehicle": reference["vehicle"],
        "results": [
            {k: r[k] for k in ("condition", "category", "status", "metrics", "predicted_scores")}
            for r in reference["results"]
        ],
    }
    return {**payload, "results": results, "reference": reference_block}
