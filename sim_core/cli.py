"""``python -m sim_core``: presets, conditions, the headless matrix, comparisons, sweeps, cycles,
fits, benchmark.

Every command takes ``--json`` for machine-readable output on stdout. Bad input (unknown
vehicle, condition or parameter path, unreadable file) exits with status 2 and one line on
stderr naming the option, never a traceback.

``compare --vehicles A,B[,…]`` drives the matrix with each vehicle (a preset name or TOML file,
optionally labelled ``LABEL=SOURCE``, e.g. ``base=fcv_midsize,light=fcv_midsize``) and reports,
per condition, each vehicle's metrics and predicted scores and their differences to the first
vehicle (B−A, C−A, …). ``--set path=value`` applies to every vehicle, ``--set NAME:path=value``
only to the vehicle labelled NAME (applied after the common ones, so it wins).

``run`` and ``compare`` take ``--reference NAME`` (a preset or TOML file; for ``compare`` also
one of the compared vehicles' labels): the matrix is driven with it too and the predicted
scores are anchored to it (:func:`sim_core.ratings.predict_scores_anchored`: 4 = the
reference); the packaged scores stay in ``predicted_scores_absolute``.

``sweep --vehicle NAME --vary PATH=START:STOP[:COUNT] …`` drives every variant of a design
(grid, Latin hypercube or Saltelli/Sobol') over the conditions, on this machine's cores or, with
``--scheduler tcp://HOST:PORT`` (or ``STUDIO_DASK_SCHEDULER``), a Dask cluster, and reports the
variants, the best per indicator and overall, the Pareto set and the sensitivities
(:mod:`sim_core.sweep`).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np

from sim_core.conditions import CATEGORIES, CONDITIONS, select_conditions
from sim_core.params import (
    ParameterError,
    VehicleParams,
    apply_overrides,
    list_presets,
    load_vehicle,
    parse_value,
)

if TYPE_CHECKING:
    from tqdm import tqdm


class CLIError(Exception):
    """A user error: printed as one line, exit status 2."""


# ---- helpers --------------------------------------------------------------------------------
def _vehicle(args: argparse.Namespace) -> tuple[VehicleParams, dict[str, Any]]:
    params = load_vehicle(args.vehicle)
    overrides: dict[str, Any] = {}
    for item in args.set or []:
        path, sep, value = item.partition("=")
        if not sep or not path.strip():
            raise CLIError(f"--set expects path=value, got {item!r}")
        overrides[path.strip()] = parse_value(value.strip())
    if overrides:
        params = apply_overrides(params, overrides)
    label = {"name": params.name, "source": args.vehicle, "overrides": overrides}
    return params, label


def _progress(desc: str, enabled: bool) -> tuple[tqdm[NoReturn] | None, Callable[[float], None]]:
    """A tqdm bar on stderr fed with fractions 0..1; a no-op when disabled."""
    if not enabled:
        return None, lambda f: None
    from tqdm import tqdm

    bar = tqdm(
        total=100,
        desc=desc,
        unit="%",
        file=sys.stderr,
        leave=False,
        bar_format="{l_bar}{bar}| {elapsed}",
    )

    def update(fraction: float) -> None:
        bar.update(max(0, round(100 * fraction) - bar.n))

    return bar, update


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
    return str(v)


def _table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    cells = [[_fmt(c) if not isinstance(c, str) else c for c in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) for i, h in enumerate(headers)]
    line = "  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True))
    out = [line, "  ".join("-" * w for w in widths)]
    out += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in cells]
    return "\n".join(out)


def _emit(args: argparse.Namespace, payload: Any, text: str) -> None:
    print(json.dumps(payload, indent=2, default=_json_default) if args.json else text)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"not JSON serializable: {type(o).__name__}")


def _clean(obj: Any) -> Any:
    """NaN/inf -> None so the JSON is standard."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_clean(v) for v in obj]
    return obj


# ---- commands -------------------------------------------------------------------------------
def _peak_power_W(p: VehicleParams) -> float:
    """Peak drive power: the motor's, or the largest full-load power the engine reaches up to
    its rev limit (at most ``engine.peak_power_W``, less when the torque shape bounds it)."""
    if p.powertrain == "fcv":
        return p.fcv_motor.peak_power_W
    eng = p.conv_engine
    speeds = np.union1d(np.linspace(0.0, eng.rev_limit_rpm, 1001), eng.speed_rpm)
    return float(np.max(eng.full_load_power_W(speeds[speeds <= eng.rev_limit_rpm])))


def cmd_presets(args: argparse.Namespace) -> None:
    rows, data = [], []
    for name in list_presets():
        p = load_vehicle(name)
        fcv = p.powertrain == "fcv"
        peak_W = _peak_power_W(p)
        item = {
            "name": name,
            "description": p.description,
            "powertrain": p.powertrain,
            "mass_kg": p.vehicle.mass_kg,
            "peak_power_W": peak_W,
            "motor_peak_power_W": p.fcv_motor.peak_power_W if fcv else None,
            "fuel_cell_max_power_W": p.fcv_fuel_cell.max_power_W if fcv else None,
        }
        data.append(item)
        fc_kw = f"{p.fcv_fuel_cell.max_power_W / 1e3:.0f}" if fcv else "–"
        drive_kw = f"{peak_W / 1e3:.0f}"
        mass = f"{p.vehicle.mass_kg:.0f}"
        rows.append([name, p.powertrain, mass, drive_kw, fc_kw, p.description])
    headers = ["preset", "powertrain", "mass kg", "drive kW", "FC kW", "description"]
    _emit(args, data, _table(headers, rows))


def cmd_conditions(args: argparse.Namespace) -> None:
    data = [
        {
            "id": c.id,
            "category": c.category,
            "indicators": list(c.indicators),
            "description": c.description,
        }
        for c in CONDITIONS.values()
    ]
    rows = [[c["id"], c["category"], ", ".join(c["indicators"]), c["description"]] for c in data]
    _emit(args, data, _table(["id", "category", "indicators", "what the driver does"], rows))


def _run_text(payload: dict[str, Any]) -> str:
    from sim_core.metrics import CATEGORY_METRICS, METRICS

    vehicle = payload["vehicle"]
    head = f"vehicle: {vehicle['name']}"
    if vehicle["overrides"]:
        head += f"  overrides: {vehicle['overrides']}"
    out = [head]
    title = _score_title(payload)
    for cat, info in CATEGORIES.items():
        results = [r for r in payload["results"] if r["category"] == cat]
        if not results:
            continue
        keys = [
            k
            for k in CATEGORY_METRICS[cat]
            if any(r["metrics"].get(k) is not None for r in results)
        ]
        headline = [k for k in keys if k in HEADLINE] or keys[:6]
        headers = ["condition", "status"] + [
            f"{k} [{METRICS[k].unit}]" if k in METRICS else k for k in headline
        ]
        headers += [f"pred. {i}" for i in info.indicators]
        rows = [
            [r["condition"], r["status"]]
            + [r["metrics"].get(k) for k in headline]
            + [r["predicted_scores"].get(i) for i in info.indicators]
            for r in results
        ]
        out += ["", f"{info.title} ({title})", _table(headers, rows)]
    return "\n".join(out)


def _score_title(payload: dict[str, Any]) -> str:
    """What the predicted-score columns are: absolute, or anchored to the reference."""
    reference = payload.get("reference")
    if reference is None:
        return "predicted scores, 1-7"
    name = reference["vehicle"]["name"]
    return f"predicted scores, 1-7, anchored to {name}: 4 = {name}"


def _reference_run(source: str, conditions: Sequence[Any], progress: Any) -> dict[str, Any]:
    """The ``run``-shaped result of the reference vehicle ``source`` (preset or TOML file)."""
    from sim_core.matrix import run_matrix

    try:
        params = load_vehicle(source)
    except ParameterError as exc:
        raise CLIError(f"--reference: {exc.message}") from None
    label = {"name": params.name, "source": source, "overrides": {}}
    run: dict[str, Any] = _clean(run_matrix(params, conditions, progress=progress).to_json(label))
    return run


HEADLINE = (
    "time_0_100_s", "interval_time_s", "response_delay_s", "peak_accel_mps2", "mean_accel_3s_mps2",
    "peak_jerk_mps3", "peak_pitch_deg", "pitch_freq_hz", "tip_in_shuffle_freq_hz",
    "speed_error_rms_kph", "pedal_reversals_per_min", "accel_fluct_rms_mps2",
)  # fmt: skip


def cmd_run(args: argparse.Namespace) -> None:
    from sim_core.matrix import anchor_to_reference, run_matrix

    params, label = _vehicle(args)
    try:
        conditions = select_conditions(args.conditions)
    except KeyError as exc:
        raise CLIError(exc.args[0]) from None
    if args.reference:
        try:
            load_vehicle(args.reference)  # a bad reference fails before the drive
        except ParameterError as exc:
            raise CLIError(f"--reference: {exc.message}") from None
    share = 0.5 if args.reference else 1.0
    bar, update = _progress("matrix", not args.no_progress)
    t0 = time.perf_counter()
    result = run_matrix(
        params, conditions, progress=lambda f: update(share * f), keep_traces=bool(args.traces)
    )
    payload = _clean(result.to_json(label))
    if args.reference:
        ref = _reference_run(args.reference, conditions, lambda f: update(0.5 + 0.5 * f))
        payload = anchor_to_reference(payload, ref)
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    payload["wall_time_s"] = wall
    if args.out:
        Path(args.out).write_text(json.dumps(payload, indent=2), encoding="utf-8")
    if args.csv:
        _write_csv(Path(args.csv), payload)
    if args.traces:
        tdir = Path(args.traces)
        tdir.mkdir(parents=True, exist_ok=True)
        for cid, tr in result.traces.items():
            np.savez_compressed(tdir / f"{cid}.npz", allow_pickle=False, **tr)
    _emit(args, payload, _run_text(payload) + f"\n\n{len(conditions)} conditions in {wall:.2f} s")


def _compare_vehicles(spec: str) -> list[tuple[str, str]]:
    """(label, source) per entry of ``--vehicles``: ``SOURCE`` or ``LABEL=SOURCE``."""
    entries = [e.strip() for e in spec.split(",")]
    if any(not e for e in entries):
        raise CLIError(f"--vehicles: empty entry in {spec!r}; give A,B[,…]")
    out = []
    for entry in entries:
        label, sep, source = entry.partition("=")
        label, source = (label.strip(), source.strip()) if sep else (entry, entry)
        if not label or not source:
            raise CLIError(f"--vehicles: {entry!r} must be SOURCE or LABEL=SOURCE")
        if ":" in label:
            raise CLIError(f"--vehicles: label {label!r} must not contain ':' (--set NAME:path)")
        out.append((label, source))
    if len(out) < 2:
        raise CLIError(f"--vehicles: give at least two vehicles to compare (A,B[,…]), got {spec!r}")
    labels = [label for label, _ in out]
    twice = sorted({label for label in labels if labels.count(label) > 1})
    if twice:
        raise CLIError(
            f"--vehicles: {twice[0]!r} is listed twice; label each, e.g. "
            f"base={twice[0]},other={twice[0]}"
        )
    return out


def _compare_overrides(
    items: Sequence[str] | None, labels: Sequence[str]
) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """``--set`` items split into the common overrides and those per vehicle label."""
    common: dict[str, Any] = {}
    per: dict[str, dict[str, Any]] = {label: {} for label in labels}
    for item in items or []:
        target, sep, value = item.partition("=")
        name, colon, path = target.partition(":")
        if not colon:
            name, path = "", target
        if not sep or not path.strip():
            raise CLIError(f"--set expects path=value or NAME:path=value, got {item!r}")
        if colon and name.strip() not in per:
            raise CLIError(
                f"--set: unknown vehicle {name.strip()!r} in {item!r}; vehicles: "
                + ", ".join(labels)
            )
        target_overrides = per[name.strip()] if colon else common
        target_overrides[path.strip()] = parse_value(value.strip())
    return common, per


def _difference(a: Any, b: Any, digits: int | None = None) -> float | None:
    """b - a for two numbers (not booleans), else None; rounded to ``digits`` if given."""
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (a, b)):
        return None
    d = float(b) - float(a)
    if not math.isfinite(d):
        return None
    return round(d, digits) if digits is not None else d


def compare_payload(
    vehicles: Sequence[dict[str, Any]], runs: Sequence[dict[str, Any]]
) -> dict[str, Any]:
    """The ``compare`` JSON from each vehicle's label and its ``run``-shaped result.

    ``{"vehicles": [...], "baseline": first label, "results": [{"condition", "category",
    "by_vehicle": {label: {"status", "metrics", "predicted_scores"}}, "differences": {label:
    {"metrics": {key: value - baseline's}, "predicted_scores": {...}}}}]}``; a difference is
    None where either value is None (or not a number); score differences are rounded to 0.1.
    Runs anchored to a reference (:func:`sim_core.matrix.anchor_to_reference`) carry
    ``predicted_scores_absolute`` per vehicle too, and the payload the ``reference`` block.
    """
    labels = [v["name"] for v in vehicles]
    base = labels[0]
    results = []
    for rows in zip(*(r["results"] for r in runs), strict=True):
        by_vehicle = {
            label: {k: v for k, v in row.items() if k not in ("condition", "category")}
            for label, row in zip(labels, rows, strict=True)
        }
        ref = by_vehicle[base]
        differences = {
            label: {
                "metrics": {
                    k: _difference(ref["metrics"].get(k), v)
                    for k, v in by_vehicle[label]["metrics"].items()
                    if not isinstance(v, bool) and not isinstance(ref["metrics"].get(k), bool)
                },
                "predicted_scores": {
                    k: _difference(ref["predicted_scores"].get(k), v, 1)
                    for k, v in by_vehicle[label]["predicted_scores"].items()
                },
            }
            for label in labels[1:]
        }
        results.append(
            {
                "condition": rows[0]["condition"],
                "category": rows[0]["category"],
                "by_vehicle": by_vehicle,
                "differences": differences,
            }
        )
    out = {"vehicles": list(vehicles), "baseline": base, "results": results}
    if "reference" in runs[0]:
        out["reference"] = runs[0]["reference"]
    return out


def _signed(v: Any) -> str:
    if v is None:
        return "–"
    return f"{v:+.3g}" if abs(v) < 1000 else f"{v:+.0f}"


def _compare_text(payload: dict[str, Any]) -> str:
    from sim_core.metrics import CATEGORY_METRICS, METRICS

    labels = [v["name"] for v in payload["vehicles"]]
    base = payload["baseline"]
    out = []
    for v in payload["vehicles"]:
        line = f"{v['name']}: {v['source']} ({v['powertrain']})"
        if v["overrides"]:
            line += f"  overrides: {v['overrides']}"
        out.append(line)
    out.append(f"differences: each vehicle minus {base}")
    title = _score_title(payload)
    for cat, info in CATEGORIES.items():
        results = [r for r in payload["results"] if r["category"] == cat]
        if not results:
            continue
        keys = [
            k
            for k in CATEGORY_METRICS[cat]
            if any(row["metrics"].get(k) is not None for r in results
                   for row in r["by_vehicle"].values())
        ]  # fmt: skip
        headline = [k for k in keys if k in HEADLINE] or keys[:6]
        headers = ["condition", "vehicle", "status"] + [
            f"{k} [{METRICS[k].unit}]" if k in METRICS else k for k in headline
        ]
        headers += [f"pred. {i}" for i in info.indicators]
        rows: list[list[Any]] = []
        for r in results:
            for j, label in enumerate(labels):
                row = r["by_vehicle"][label]
                rows.append(
                    [r["condition"] if j == 0 else "", label, row["status"]]
                    + [row["metrics"].get(k) for k in headline]
                    + [row["predicted_scores"].get(i) for i in info.indicators]
                )
            for label in labels[1:]:
                d = r["differences"][label]
                rows.append(
                    ["", f"{label}−{base}", ""]
                    + [_signed(d["metrics"].get(k)) for k in headline]
                    + [_signed(d["predicted_scores"].get(i)) for i in info.indicators]
                )
        out += ["", f"{info.title} ({title})", _table(headers, rows)]
    return "\n".join(out)


def cmd_compare(args: argparse.Namespace) -> None:
    from sim_core.matrix import anchor_to_reference, run_matrix

    entries = _compare_vehicles(args.vehicles)
    labels = [label for label, _ in entries]
    common, per = _compare_overrides(args.set, labels)
    try:
        conditions = select_conditions(args.conditions)
    except KeyError as exc:
        raise CLIError(f"--conditions: {exc.args[0]}") from None
    vehicles, params_list = [], []
    for label, source in entries:
        try:
            params = load_vehicle(source)
        except ParameterError as exc:
            raise CLIError(f"--vehicles: {label}: {exc.message}") from None
        overrides = {**common, **per[label]}
        try:
            params = apply_overrides(params, overrides) if overrides else params
        except ParameterError as exc:
            raise CLIError(f"--set: {label}: {exc}") from None
        params_list.append(params)
        vehicles.append(
            {
                "name": label,
                "source": source,
                "preset": params.name,
                "powertrain": params.powertrain,
                "overrides": overrides,
            }
        )
    external_reference = bool(args.reference) and args.reference not in labels
    if external_reference:
        try:
            load_vehicle(args.reference)  # a bad reference fails before the drives
        except ParameterError as exc:
            raise CLIError(f"--reference: {exc.message}") from None
    parts = len(params_list) + external_reference
    bar, update = _progress("compare", not args.no_progress)
    t0 = time.perf_counter()
    runs = []
    for k, params in enumerate(params_list):

        def part(f: float, k: int = k) -> None:
            update((k + f) / parts)

        run_label = {k2: vehicles[k][k2] for k2 in ("name", "source", "overrides")}
        runs.append(_clean(run_matrix(params, conditions, progress=part).to_json(run_label)))
    if args.reference:
        if external_reference:
            ref = _reference_run(
                args.reference, conditions, lambda f: update((parts - 1 + f) / parts)
            )
        else:
            ref = runs[labels.index(args.reference)]
        runs = [anchor_to_reference(run, ref) for run in runs]
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()
    payload = compare_payload(vehicles, runs)
    payload["wall_time_s"] = wall
    text = _compare_text(payload)
    text += f"\n\n{len(vehicles)} vehicles x {len(conditions)} conditions in {wall:.2f} s"
    _emit(args, payload, text)


def _write_csv(path: Path, payload: dict[str, Any]) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["condition", "category", "kind", "name", "value"])
        for r in payload["results"]:
            for k, v in r["metrics"].items():
                w.writerow([r["condition"], r["category"], "metric", k, "" if v is None else v])
            for k, v in r["predicted_scores"].items():
                w.writerow(
                    [r["condition"], r["category"], "predicted_score", k, "" if v is None else v]
                )
            for k, v in r.get("predicted_scores_absolute", {}).items():
                w.writerow(
                    [r["condition"], r["category"], "predicted_score_absolute", k,
                     "" if v is None else v]
                )  # fmt: skip


def read_speed_trace(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(time_s, speed_mps) from a CSV with columns time_s and speed_mps or speed_kph."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise CLIError(f"cannot read trace {path!r}: {exc.strerror}") from None
    except (UnicodeDecodeError, csv.Error) as exc:
        raise CLIError(f"cannot parse trace {path!r}: {exc}") from None
    if not rows:
        raise CLIError(f"trace {path!r} has no data rows")
    cols = set(rows[0])
    if "time_s" not in cols or not ({"speed_mps", "speed_kph"} & cols):
        raise CLIError(
            f"trace {path!r} needs columns time_s and speed_mps or speed_kph, has {sorted(cols)}"
        )
    key, scale = ("speed_mps", 1.0) if "speed_mps" in cols else ("speed_kph", 1 / 3.6)
    try:
        t = np.array([float(r["time_s"]) for r in rows])
        v = np.array([float(r[key]) for r in rows]) * scale
    except (TypeError, ValueError) as exc:
        raise CLIError(f"trace {path!r}: non-numeric value ({exc})") from None
    return t, v


def cmd_cycle(args: argparse.Namespace) -> None:
    from sim_core.cycle import follow_trace

    params, label = _vehicle(args)
    t, v = read_speed_trace(args.trace)
    bar, update = _progress("cycle", not args.no_progress)
    try:
        result = follow_trace(params, t, v, progress=update)
    except ValueError as exc:
        raise CLIError(f"trace {args.trace!r}: {exc}") from None
    if bar is not None:
        bar.close()
    payload = {"vehicle": label, **_clean(result)}
    if params.powertrain == "conventional":
        rows = [
            ["distance [km]", result["distance_km"]], ["fuel [L]", result["fuel_L"]],
            ["fuel [L/100 km]", result["fuel_L_per_100km"]],
            ["max speed error [km/h]", result["max_speed_error_kph"]],
        ]  # fmt: skip
    else:
        rows = [
            ["distance [km]", result["distance_km"]], ["hydrogen [kg]", result["h2_kg"]],
            ["hydrogen [kg/100 km]", result["h2_kg_per_100km"]],
            ["SOC start", result["soc_start"]], ["SOC end", result["soc_end"]],
            ["max speed error [km/h]", result["max_speed_error_kph"]],
        ]  # fmt: skip
    text = _table(["quantity", "value"], rows)
    _emit(args, payload, text)


def cmd_fit_polarization(args: argparse.Namespace) -> None:
    from sim_core.fitting import fit_polarization

    try:
        with open(args.file, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise CLIError(f"cannot read {args.file!r}: {exc.strerror}") from None
    if not rows or "current_A" not in rows[0]:
        raise CLIError(f"{args.file!r} needs a current_A column and voltage_V or cell_voltage_V")
    cols = set(rows[0])
    if "cell_voltage_V" in cols:
        vkey, per_cell = "cell_voltage_V", True
    elif "voltage_V" in cols:
        vkey, per_cell = "voltage_V", False
    else:
        raise CLIError(f"{args.file!r} needs a voltage_V (stack) or cell_voltage_V column")
    try:
        current = np.array([float(r["current_A"]) for r in rows])
        volt = np.array([float(r[vkey]) for r in rows])
    except (TypeError, ValueError) as exc:
        raise CLIError(f"{args.file!r}: non-numeric value ({exc})") from None
    cell_v = volt if per_cell else volt / args.cells
    try:
        fit = fit_polarization(current / args.area_cm2, cell_v)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    payload = {"cells": args.cells, "area_cm2": args.area_cm2, **fit}
    rows_out = [[k, v] for k, v in fit.items()]
    _emit(args, payload, _table(["fuel_cell parameter", "value"], rows_out))


def _sweep_progress(enabled: bool) -> tuple[Any, Callable[[int, int, float, float], None]]:
    """A tqdm bar of variants done, with simulated seconds per wall second (and tqdm's ETA)."""
    if not enabled:
        return None, lambda done, total, sim_s, wall_s: None
    from tqdm import tqdm

    bar = tqdm(total=0, desc="sweep", unit="variant", file=sys.stderr, leave=False)

    def update(done: int, total: int, sim_s: float, wall_s: float) -> None:
        bar.total = total
        bar.update(done - bar.n)
        if wall_s > 0:
            bar.set_postfix_str(f"{sim_s / wall_s:.0f} sim s/s", refresh=True)

    return bar, update


def cmd_sweep(args: argparse.Namespace) -> None:
    from sim_core.sweep import ExecutorError, SweepError, define_sweep, executor_for, run_sweep
    from sim_core.sweep.definition import check_output, check_pareto
    from sim_core.sweep.executor import SCHEDULER_ENV, scheduler_from_environment
    from sim_core.sweep.report import text_report, write_table

    overrides: dict[str, Any] = {}
    for item in args.set or []:
        path, sep, value = item.partition("=")
        if not sep or not path.strip():
            raise CLIError(f"--set expects path=value, got {item!r}")
        overrides[path.strip()] = parse_value(value.strip())
    scheduler, field = args.scheduler, "--scheduler"
    if scheduler is None:
        scheduler, field = scheduler_from_environment(), SCHEDULER_ENV
    try:
        defn = define_sweep(
            args.vehicle, args.vary or [], overrides=overrides, sample=args.sample, n=args.n,
            seed=args.seed, conditions=args.conditions, reference=args.reference,
            force=args.force,
        )  # fmt: skip
        out = check_output(args.out)
        pareto = check_pareto(args.pareto, defn.conditions)
        if args.chunk_size is not None and args.chunk_size < 1:
            raise SweepError("--chunk-size", f"give at least 1 variant, got {args.chunk_size}")
        executor = executor_for(scheduler, args.workers, field)
        bar, update = _sweep_progress(not args.no_progress)
        try:
            payload = run_sweep(
                defn, executor, chunk_size=args.chunk_size, pareto=pareto, on_progress=update
            )
        finally:
            if bar is not None:
                bar.close()
    except (SweepError, ExecutorError) as exc:
        raise CLIError(str(exc)) from None
    if out is not None:
        write_table(payload, out)
    _emit(args, _clean(payload), text_report(payload))


def cmd_bench(args: argparse.Namespace) -> None:
    from sim_core.bench import run_bench

    for name in ("batch_n", "workers", "repeat", "chunks_per_worker"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise CLIError(f"--{name.replace('_', '-')}: must be at least 1, got {value}")
    if args.seconds <= 0:
        raise CLIError(f"--seconds: must be positive, got {args.seconds}")
    result = run_bench(
        batch_n=args.batch_n, seconds=args.seconds, workers=args.workers, repeat=args.repeat,
        chunks_per_worker=args.chunks_per_worker,
    )  # fmt: skip
    text = "\n".join(f"{k}: {v}" for k, v in result.items())
    _emit(args, result, text)


# ---- parser ---------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sim_core", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    def add(name: str, help_: str) -> argparse.ArgumentParser:
        p = sub.add_parser(name, help=help_, description=help_)
        p.add_argument("--json", action="store_true", help="machine-readable output on stdout")
        return p

    add("presets", "list the vehicle presets").set_defaults(func=cmd_presets)
    add("conditions", "list the 37 test conditions").set_defaults(func=cmd_conditions)

    def vehicle_args(p: argparse.ArgumentParser) -> None:
        p.add_argument("--vehicle", required=True, help="preset name or TOML file")
        p.add_argument(
            "--set", action="append", metavar="PATH=VALUE", help="override a parameter (repeatable)"
        )
        p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")

    run = add("run", "drive the test matrix headless and report metrics and predicted scores")
    vehicle_args(run)
    run.add_argument("--conditions", default="all", help="all, or comma-separated condition ids")
    run.add_argument("--out", help="write the JSON result to this file")
    run.add_argument("--csv", help="write metrics and predicted scores as CSV")
    run.add_argument("--traces", metavar="DIR", help="save one compressed .npz trace per condition")
    run.add_argument(
        "--reference",
        metavar="NAME",
        help="preset or TOML file: drive it too and anchor the predicted scores to it (4 = it)",
    )
    run.set_defaults(func=cmd_run)

    cmp_ = add(
        "compare",
        "drive the test matrix with two or more vehicles: metrics, predicted scores, differences",
    )
    cmp_.add_argument(
        "--vehicles",
        required=True,
        metavar="A,B[,…]",
        help="comma-separated presets or TOML files, each optionally LABEL=SOURCE; "
        "differences are to the first",
    )
    cmp_.add_argument(
        "--set",
        action="append",
        metavar="[NAME:]PATH=VALUE",
        help="override a parameter of every vehicle, or with NAME: of that vehicle only "
        "(repeatable; per-vehicle overrides win)",
    )
    cmp_.add_argument("--conditions", default="all", help="all, or comma-separated condition ids")
    cmp_.add_argument(
        "--reference",
        metavar="NAME",
        help="a compared vehicle's label, a preset or a TOML file: anchor every vehicle's "
        "predicted scores to it (4 = it)",
    )
    cmp_.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    cmp_.set_defaults(func=cmd_compare)

    cyc = add("cycle", "follow a speed trace; hydrogen and battery, or fuel; tracking error")
    vehicle_args(cyc)
    cyc.add_argument("--trace", required=True, help="CSV with time_s and speed_mps or speed_kph")
    cyc.set_defaults(func=cmd_cycle)

    fit = add("fit-polarization", "fit the fuel cell polarization parameters to measured data")
    fit.add_argument("file", help="CSV with current_A and voltage_V (stack) or cell_voltage_V")
    fit.add_argument("--cells", type=int, required=True, help="cells in series")
    fit.add_argument("--area-cm2", type=float, required=True, help="active area per cell, cm²")
    fit.set_defaults(func=cmd_fit_polarization)

    sweep = add(
        "sweep",
        "drive every variant of a vehicle over the conditions: metrics, predicted scores, best "
        "variants, Pareto set, sensitivities",
    )
    sweep.add_argument("--vehicle", required=True, help="preset name or TOML file")
    sweep.add_argument(
        "--set", action="append", metavar="PATH=VALUE",
        help="fix a parameter of every variant (repeatable)",
    )  # fmt: skip
    sweep.add_argument(
        "--vary", action="append", metavar="PATH=START:STOP[:COUNT]",
        help="vary a number parameter within its allowed range (repeatable); COUNT: grid "
        "levels (default 5), for --sample grid only",
    )  # fmt: skip
    sweep.add_argument(
        "--sample", choices=["grid", "lhs", "sobol"], default="grid",
        help="grid: every combination of the levels; lhs: --n Latin hypercube points; sobol: "
        "Saltelli's scheme on --n Sobol' base points (a power of two), N·(D+2) variants for D "
        "varied parameters, with Sobol' indices",
    )  # fmt: skip
    sweep.add_argument("--n", type=int, help="lhs: variants; sobol: base points")
    sweep.add_argument("--seed", type=int, default=1, help="seed of the lhs/sobol design")
    sweep.add_argument("--conditions", default="all", help="all, or comma-separated condition ids")
    sweep.add_argument(
        "--reference", metavar="NAME",
        help="preset or TOML file: drive it too and anchor the predicted scores to it (4 = it)",
    )  # fmt: skip
    sweep.add_argument(
        "--pareto", metavar="A,B[,…]",
        help="indicators of the Pareto set (default: those that conflict over the sweep)",
    )  # fmt: skip
    sweep.add_argument(
        "--out", metavar="FILE", help="write one row per variant to a .parquet or .csv file"
    )
    sweep.add_argument(
        "--scheduler", metavar="tcp://HOST:PORT",
        help="run the chunks on this Dask scheduler's cluster (default: $STUDIO_DASK_SCHEDULER; "
        "unset: this machine's cores)",
    )  # fmt: skip
    sweep.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    sweep.add_argument(
        "--chunk-size", type=int, metavar="VARIANTS",
        help="variants per chunk (default: set by the workers' memory)",
    )  # fmt: skip
    sweep.add_argument("--force", action="store_true", help="run more than 100,000 variants")
    sweep.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    sweep.set_defaults(func=cmd_sweep)

    bench = add(
        "bench",
        "measure model speed: one vehicle and a batch at dt = 1 ms, fuel cell and conventional",
    )
    bench.add_argument("--batch-n", type=int, default=1000, help="vehicles in the batch")
    bench.add_argument(
        "--seconds", type=float, default=20.0, help="simulated seconds per measurement"
    )
    bench.add_argument(
        "--workers",
        type=int,
        default=None,
        help="also run the fuel cell batch on this many processes of the local executor",
    )
    bench.add_argument(
        "--repeat",
        type=int,
        default=3,
        help="batch and executor measurements: the best of this many runs (default 3)",
    )
    bench.add_argument(
        "--chunks-per-worker",
        type=int,
        default=4,
        help="with --workers: cut the batch into this many chunks per worker (default 4, as a "
        "sweep does; 1: each worker steps an equal share of the one batch)",
    )
    bench.set_defaults(func=cmd_bench)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (CLIError, ParameterError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0
    return 0
