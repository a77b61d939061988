"""Parameter sweeps: start one, the sweep history, one sweep's summary, variants saved from it."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from backend.domain import RunStatus
from backend.schemas.base import (
    GridCount,
    Identifier,
    IndicatorName,
    Name,
    OverridePath,
    Overrides,
    RequestModel,
    RowId,
    Seed,
    SweepBound,
    SweepRow,
    Text,
    VariantCount,
    VehicleRef,
)
from sim_core.sweep.definition import MAX_VARIANTS

API_MAX_VARIANTS = 1000
"""Variants a sweep may have through the API without ``force`` (``force``: up to
``sim_core.sweep.MAX_VARIANTS``)."""
MAX_SAVED = 100
"""Sweep rows one call may save as vehicle variants."""


class SweepVary(RequestModel):
    """One varied parameter: ``path`` from ``start`` to ``stop`` (``count`` grid levels)."""

    path: OverridePath = Field(description="a dotted number parameter path (GET /api/vehicles)")
    start: SweepBound
    stop: SweepBound
    count: GridCount | None = Field(
        default=None,
        description="grid levels from start to stop (default 5); only for sample grid",
    )


class SweepCreate(RequestModel):
    """A parameter sweep, as ``python -m sim_core sweep`` takes it."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "vehicle": "fcv_midsize",
                    "vary": [{"path": "vehicle.mass_kg", "start": 1700, "stop": 2100, "count": 2}],
                    "conditions": ["start_30"],
                }
            ]
        },
    )

    vehicle: VehicleRef = "fcv_midsize"
    set: Overrides = Field(default={}, description="fixed overrides of the base vehicle")
    vary: Annotated[list[SweepVary], Field(min_length=1, max_length=16)]
    sample: Literal["grid", "lhs", "sobol"] = Field(
        default="grid", description="grid, Latin hypercube (lhs) or Saltelli's Sobol' design"
    )
    n: VariantCount | None = Field(
        default=None, description="lhs: variants; sobol: base points (a power of two)"
    )
    seed: Seed = 1
    conditions: Annotated[list[Identifier], Field(min_length=1, max_length=200)] | None = Field(
        default=None, description="condition ids; default: the whole matrix"
    )
    reference: VehicleRef | None = Field(
        default=None,
        description="a preset or variant to anchor the predicted scores to (4 = that vehicle)",
    )
    pareto: Annotated[list[IndicatorName], Field(min_length=2, max_length=16)] | None = Field(
        default=None, description="indicators of the Pareto set; default: the conflicting ones"
    )
    force: bool = Field(
        default=False,
        description=f"allow more than {API_MAX_VARIANTS} variants (up to {MAX_VARIANTS})",
    )


class SweepAccepted(BaseModel):
    """The id of an accepted sweep."""

    id: int
    status: RunStatus
    variants: int = Field(description="variants the design has")


class SweepSummary(BaseModel):
    """A sweep in the history: its state without the analysis."""

    id: int
    status: RunStatus
    progress: float
    sim_s: float | None = Field(
        description="simulated seconds of the variants done so far (null before the first "
        "progress; once done, the execution's total)"
    )
    sim_s_per_wall_s: float | None = Field(
        description="sim_s over the wall time the sweep had run by then: the throughput while "
        "it runs (null before any variant is done)"
    )
    vehicle: str
    preset: str
    overrides: dict[str, Any]
    variants: int
    sample: str
    paths: list[str] = Field(description="the varied parameters")
    condition_count: int
    error: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None


class SweepsPage(BaseModel):
    """One page of the sweep history, newest first."""

    total: int
    limit: int
    offset: int
    sweeps: list[SweepSummary]


class SweepVariant(BaseModel):
    """One row of a sweep: the varied values, its status and predicted scores."""

    variant: int = Field(description="the row (0-based), as in the table's variant column")
    params: dict[str, float | int]
    status: str
    error: str | None
    scores: dict[str, float | None]


class SweepOut(SweepSummary):
    """A sweep's state and, when done, its summary (the full table: ``.../table``)."""

    definition: dict[str, Any]
    best: list[dict[str, Any]] = Field(
        description="per indicator and overall: the best variant, its score and ties"
    )
    pareto: dict[str, Any] | None = Field(description="the Pareto set and how it was chosen")
    sensitivity: dict[str, Any] | None
    reference: dict[str, Any] | None
    execution: dict[str, Any] | None = Field(
        description="executor, workers, chunks, events, rescheduled chunks, wall time"
    )
    named_variants: list[SweepVariant] = Field(
        description="the variants the summary names (best and Pareto set)"
    )


class SaveVariants(RequestModel):
    """Sweep rows to store as vehicle variants, in one transaction."""

    model_config = ConfigDict(
        extra="forbid", json_schema_extra={"examples": [{"rows": [0], "names": ["light"]}]}
    )

    rows: Annotated[
        list[SweepRow],
        Field(min_length=1, max_length=MAX_SAVED),
    ]
    names: Annotated[list[Name], Field(min_length=1, max_length=MAX_SAVED)] | None = Field(
        default=None, description="one per row; default sweep<id>-v<row>"
    )
    description: Text = ""


class SavedVariant(BaseModel):
    """A vehicle variant made from a sweep row."""

    id: RowId
    name: str
    row: int
    preset: str
    overrides: dict[str, Any]


class SavedVariants(BaseModel):
    """The variants made, in the order of the rows."""

    variants: list[SavedVariant]
