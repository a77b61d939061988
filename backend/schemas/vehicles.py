"""Vehicles: presets and stored variants with their parameter tables."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, Field

from backend.schemas.base import Name, Overrides, RequestModel, Text


class VariantCreate(RequestModel):
    """A new vehicle variant: a preset plus parameter overrides."""

    name: Name
    preset: Name = "fcv_midsize"
    description: Text = ""
    overrides: Overrides = Field(default={})


class VehicleSummary(BaseModel):
    """A preset (read-only) or a stored variant, as listed."""

    id: str | int
    kind: Literal["preset", "variant"]
    name: str
    preset: str
    powertrain: Literal["fcv", "conventional"] = Field(
        description="the preset's powertrain: which parameter sections the vehicle has (fcv: "
        "reducer, motor, fuel_cell, battery, dcdc, vcu; conventional: engine, "
        "torque_converter, transmission)"
    )
    description: str
    overrides: dict[str, Any]
    created_at: datetime | None = None


class ParameterRow(BaseModel):
    """One dotted parameter path of a vehicle with its value, unit and allowed range."""

    path: str
    value: Any
    unit: str
    description: str
    minimum: float | None
    maximum: float | None
    minimum_exclusive: bool = Field(
        description="the value must be greater than minimum (else at least minimum)"
    )
    maximum_exclusive: bool = Field(
        description="the value must be less than maximum (else at most maximum)"
    )
    integer: bool = Field(
        description="a whole number (cell counts, a gear): a fractional value is refused, and "
        "a sweep of it needs whole START and STOP"
    )


class VehicleDetail(VehicleSummary):
    """A vehicle with its full, resolved parameter table."""

    parameters: list[ParameterRow]
