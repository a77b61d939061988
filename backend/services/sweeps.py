"""Parameter sweeps as the API defines, lists and reads them, and sweep rows saved as vehicle
variants. Running them is :mod:`backend.sweeps`."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from fastapi import HTTPException, status
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, load_only

from backend.catalog import validate_condition_ids
from backend.domain import ACTIVE_RUN_STATUSES, RunStatus
from backend.errors import FieldError
from backend.models import Sweep, VehicleVariant
from backend.schemas import (
    API_MAX_VARIANTS,
    SavedVariant,
    SavedVariants,
    SaveVariants,
    SweepCreate,
    SweepOut,
    SweepsPage,
    SweepSummary,
    SweepVariant,
)
from backend.vehicles import resolve_vehicle, validated_params
from sim_core.params import list_presets
from sim_core.sweep import MAX_VARIANTS, SweepError, define_sweep

SUMMARY_COLUMNS = (
    Sweep.id,
    Sweep.status,
    Sweep.progress,
    Sweep.sim_s,
    Sweep.run_wall_s,
    Sweep.vehicle,
    Sweep.preset,
    Sweep.overrides,
    Sweep.variants,
    Sweep.definition,
    Sweep.error,
    Sweep.created_at,
    Sweep.started_at,
    Sweep.finished_at,
)
"""What a summary loads: everything but the analysis."""


def vary_spec(path: str, start: float, stop: float, count: int | None) -> str:
    """The CLI's ``PATH=START:STOP[:COUNT]`` (numbers in full precision)."""
    spec = f"{path}={float(start)!r}:{float(stop)!r}"
    return spec if count is None else f"{spec}:{count}"


def api_field(error: SweepError, body: SweepCreate) -> str:
    """The request field a :class:`SweepError` names (``--vary vehicle.mass_kg`` ->
    ``vary[0]``, ``--n`` -> ``n``, ``--set`` -> ``set``)."""
    name = error.field
    if name.startswith("--vary "):
        path = name.removeprefix("--vary ")
        for i, v in enumerate(body.vary):
            if v.path == path:
                return f"vary[{i}]"
        return "vary"
    return name.removeprefix("--")


def create_sweep(db: Session, body: SweepCreate) -> Sweep:
    """Check ``body`` as the CLI would (422 naming the field) and store it ``queued``."""
    spec = resolve_vehicle(db, body.vehicle, "vehicle")
    overrides = {**spec.overrides, **body.set}
    validated_params(spec.preset, overrides, "set")
    conditions = validate_condition_ids(body.conditions, "conditions")
    reference = None
    if body.reference is not None:
        ref_spec = resolve_vehicle(db, body.reference, "reference")
        validated_params(ref_spec.preset, ref_spec.overrides, "reference")
        reference = ref_spec.describe()
    specs = [vary_spec(v.path, v.start, v.stop, v.count) for v in body.vary]
    try:
        defn = define_sweep(
            spec.preset,
            specs,
            overrides=overrides,
            sample=body.sample,
            n=body.n,
            seed=body.seed,
            conditions=conditions,
            force=False,  # never past sim_core's MAX_VARIANTS through the API
        )
        if body.pareto is not None:
            from sim_core.sweep.definition import check_pareto

            check_pareto(body.pareto, defn.conditions)
    except SweepError as exc:
        message = exc.message.replace(
            "; pass --force to run it anyway", ", the most a sweep may have"
        )
        raise FieldError(api_field(exc, body), message) from None
    if defn.n_variants > API_MAX_VARIANTS and not body.force:
        raise FieldError(
            "vary" if body.sample == "grid" else "n",
            f"{defn.n_variants:,} variants x {len(defn.conditions)} conditions is more than "
            f"{API_MAX_VARIANTS:,} variants; send force: true to run it anyway (up to "
            f"{MAX_VARIANTS:,})",
        )
    definition = defn.describe()
    definition["vehicle"] = spec.describe()
    definition["vehicle"]["set"] = dict(body.set)
    definition["reference"] = None if reference is None else reference["name"]
    definition |= {
        "vary_specs": specs,
        "pareto": body.pareto,
        "reference_vehicle": reference,
    }
    sweep = Sweep(
        status=RunStatus.QUEUED,
        progress=0.0,
        vehicle=spec.name,
        preset=spec.preset,
        overrides=overrides,
        variants=defn.n_variants,
        definition=definition,
    )
    db.add(sweep)
    db.commit()
    return sweep


def sweep_or_404(db: Session, sweep_id: int) -> Sweep:
    """The stored sweep or 404."""
    sweep = db.get(Sweep, sweep_id)
    if sweep is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no sweep {sweep_id}")
    return sweep


def done_or_409(db: Session, sweep_id: int, what: str) -> Sweep:
    """The stored sweep if it is done, else 404/409."""
    sweep = sweep_or_404(db, sweep_id)
    if sweep.status != RunStatus.DONE or sweep.table is None:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"sweep {sweep_id} is {sweep.status}: {what} once done"
        )
    return sweep


def _summary_fields(sweep: Sweep) -> dict[str, Any]:
    d = sweep.definition or {}
    return {
        "id": sweep.id,
        "status": sweep.status,
        "progress": sweep.progress,
        "sim_s": sweep.sim_s,
        "sim_s_per_wall_s": (
            sweep.sim_s / sweep.run_wall_s if sweep.sim_s and sweep.run_wall_s else None
        ),
        "vehicle": sweep.vehicle,
        "preset": sweep.preset,
        "overrides": sweep.overrides,
        "variants": sweep.variants,
        "sample": d.get("sample", ""),
        "paths": [v["path"] for v in d.get("vary", [])],
        "condition_count": len(d.get("conditions", [])),
        "error": sweep.error,
        "created_at": sweep.created_at,
        "started_at": sweep.started_at,
        "finished_at": sweep.finished_at,
    }


def list_sweeps(db: Session, limit: int, offset: int) -> SweepsPage:
    """Sweeps ``offset`` … ``offset + limit``, newest first, and how many exist."""
    total = db.scalar(select(func.count(Sweep.id))) or 0
    sweeps = db.scalars(
        select(Sweep)
        .options(load_only(*SUMMARY_COLUMNS))
        .order_by(Sweep.id.desc())
        .limit(limit)
        .offset(offset)
    )
    return SweepsPage(
        total=total,
        limit=limit,
        offset=offset,
        sweeps=[SweepSummary(**_summary_fields(s)) for s in sweeps],
    )


def sweep_out(sweep: Sweep) -> SweepOut:
    """A sweep with its summary (once done)."""
    summary = sweep.summary or {}
    analysis = summary.get("analysis") or {}
    public = {
        k: v
        for k, v in (sweep.definition or {}).items()
        if k not in ("vary_specs", "reference_vehicle")
    }
    return SweepOut(
        **_summary_fields(sweep),
        definition=public,
        best=analysis.get("best", []),
        pareto=analysis.get("pareto"),
        sensitivity=analysis.get("sensitivity"),
        reference=summary.get("reference"),
        execution=summary.get("execution"),
        named_variants=[SweepVariant(**v) for v in summary.get("variants", [])],
    )


def table_path(traces_dir: Path, sweep: Sweep) -> Path:
    """The variant table's file (404 if it is gone)."""
    assert sweep.table is not None
    path = traces_dir / sweep.table
    if not path.is_file():
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"sweep {sweep.id}'s table is missing")
    return path


def table_csv(path: Path) -> str:
    """The stored variant table as CSV text."""
    import pandas as pd

    buffer = io.StringIO()
    pd.read_parquet(path).to_csv(buffer, index=False)
    return buffer.getvalue()


def _rows(path: Path, sweep: Sweep, rows: list[int]) -> dict[int, dict[str, Any]]:
    """Per asked row: its status, error and varied values (Python numbers)."""
    import pandas as pd

    paths = [v["path"] for v in sweep.definition["vary"]]
    table = pd.read_parquet(path, columns=["variant", "status", "error", *paths])
    table = table.set_index("variant")
    out: dict[int, dict[str, Any]] = {}
    for row in rows:
        if row not in table.index:
            continue
        record = table.loc[row]
        out[row] = {
            "status": str(record["status"]),
            "error": None if pd.isna(record["error"]) else str(record["error"]),
            "params": {p: record[p].item() for p in paths},
        }
    return out


def save_variants(
    db: Session, traces_dir: Path, sweep_id: int, body: SaveVariants
) -> SavedVariants:
    """Store the chosen rows as vehicle variants (the sweep's base vehicle with the row's
    values), all or none: 422 for an unknown row, one the vehicle refused or a bad name, 409
    for a name in use."""
    sweep = done_or_409(db, sweep_id, "rows can be saved")
    if len(set(body.rows)) != len(body.rows):
        raise FieldError("rows", "each row once")
    if body.names is not None and len(body.names) != len(body.rows):
        raise FieldError("names", f"give one name per row ({len(body.rows)})")
    names = body.names or [f"sweep{sweep_id}-v{row}" for row in body.rows]
    if len(set(names)) != len(names):
        raise FieldError("names", "each name once")
    for i, name in enumerate(names):
        if name in list_presets() or name.isdigit():
            raise FieldError(f"names[{i}]", "must not be a preset name or a number")
    found = _rows(table_path(traces_dir, sweep), sweep, body.rows)
    made: list[tuple[int, VehicleVariant]] = []
    for i, row in enumerate(body.rows):
        entry = found.get(row)
        if entry is None:
            raise FieldError(f"rows[{i}]", f"sweep {sweep_id} has rows 0 to {sweep.variants - 1}")
        if entry["status"] != "ok":
            raise FieldError(f"rows[{i}]", f"variant {row} was not run: {entry['error']}")
        overrides = {**sweep.overrides, **entry["params"]}
        validated_params(sweep.preset, overrides, f"rows[{i}]")
        description = body.description or (
            f"sweep {sweep_id} row {row}: "
            + ", ".join(f"{k} = {v:g}" for k, v in entry["params"].items())
        )
        variant = VehicleVariant(
            name=names[i], preset=sweep.preset, description=description, overrides=overrides
        )
        db.add(variant)
        made.append((row, variant))
    try:
        db.commit()
    except IntegrityError:
        db.rollback()
        raise HTTPException(
            status.HTTP_409_CONFLICT, "a variant of one of these names exists already"
        ) from None
    return SavedVariants(
        variants=[
            SavedVariant(
                id=v.id, name=v.name, row=row, preset=v.preset, overrides=dict(v.overrides)
            )
            for row, v in made
        ]
    )


def delete_sweep(db: Session, traces_dir: Path, sweep_id: int) -> None:
    """Delete a finished sweep and its table (409 while it is queued or running)."""
    sweep = sweep_or_404(db, sweep_id)
    if sweep.status in ACTIVE_RUN_STATUSES:
        raise HTTPException(
            status.HTTP_409_CONFLICT, f"sweep {sweep_id} is {sweep.status}: delete it once it ends"
        )
    table = sweep.table
    db.delete(sweep)
    db.commit()
    if table is not None:
        (traces_dir / table).unlink(missing_ok=True)
