"""Vehicle references: presets (``sim_core/presets``) and stored variants (preset + overrides).

A reference, as the API accepts it, is a preset name (``"fcv_midsize"``), a variant name, or a
variant id (``7`` or ``"7"``: ASCII digits, 1 to :data:`~backend.schemas.MAX_ROW_ID`; anything else
names no variant). Parameters are validated by ``sim_core.params``; its errors come
back as :class:`~backend.errors.FieldError` naming ``<field>.<dotted path>``.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass, field
from typing import Any, Literal

from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.errors import FieldError
from backend.models import SessionVariant, Trial, VehicleVariant
from backend.schemas import MAX_ROW_ID, control_character
from sim_core.params import (
    ParameterError,
    VehicleParams,
    apply_overrides,
    list_presets,
    load_vehicle,
)


@dataclass(frozen=True)
class VehicleSpec:
    """A resolved vehicle: its display name, base preset, variant id (if any) and overrides."""

    name: str
    preset: str
    variant_id: int | None = None
    overrides: dict[str, Any] = field(default_factory=dict)

    def params(self) -> VehicleParams:
        """The validated ``sim_core`` parameter set of this vehicle."""
        return apply_overrides(load_vehicle(self.preset), self.overrides)

    def describe(self) -> dict[str, Any]:
        """JSON description (what batch results carry as ``vehicle``)."""
        return {
            "name": self.name,
            "preset": self.preset,
            "variant_id": self.variant_id,
            "overrides": dict(self.overrides),
        }


def check_preset(name: str, field_name: str) -> str:
    """``name`` if it is a shipped preset, else a FieldError listing the presets."""
    presets = list_presets()
    if name not in presets:
        raise FieldError(field_name, f"unknown preset {name!r}; allowed: {', '.join(presets)}")
    return name


@functools.cache
def preset_powertrain(name: str) -> Literal["fcv", "conventional"]:
    """The powertrain of the shipped preset ``name`` (a variant's is its preset's: overrides
    cannot add the other powertrain's sections)."""
    return load_vehicle(name).powertrain


def validated_params(
    preset: str, overrides: dict[str, Any], field_name: str = "overrides"
) -> VehicleParams:
    """The preset with ``overrides`` applied; FieldError ``<field_name>.<path>`` if invalid."""
    try:
        return apply_overrides(load_vehicle(preset), overrides)
    except ParameterError as exc:
        where = f"{field_name}.{exc.path}" if exc.path else field_name
        raise FieldError(where, exc.message) from None


def find_vehicle(db: Session, reference: str | int) -> VehicleSpec | VehicleVariant | None:
    """A preset (as a :class:`VehicleSpec`) or a stored variant for ``reference``, or None."""
    if isinstance(reference, str):
        if reference in list_presets():
            return VehicleSpec(name=reference, preset=reference)
        if control_character(reference) is not None:
            return None  # no stored name has one (and PostgreSQL cannot compare a NUL)
        by_name = db.scalars(select(VehicleVariant).where(VehicleVariant.name == reference))
        variant = by_name.one_or_none()
        if variant is not None:
            return variant
    variant_id = parse_variant_id(reference)
    return None if variant_id is None else db.get(VehicleVariant, variant_id)


def parse_variant_id(reference: str | int) -> int | None:
    """The variant id ``reference`` spells, or None: ASCII digits only, 1..MAX_ROW_ID.

    ``str.isdigit`` also accepts superscripts and other scripts' digits ("¹", "١"), which
    ``int`` then rejects or silently reads as ASCII; an id past the database's integer range
    would overflow the query instead of finding nothing.
    """
    if isinstance(reference, str):
        if not re.fullmatch(r"[0-9]{1,19}", reference):
            return None
        reference = int(reference)
    return reference if 1 <= reference <= MAX_ROW_ID else None


def spec_of_variant(variant: VehicleVariant) -> VehicleSpec:
    """The :class:`VehicleSpec` of a stored variant."""
    return VehicleSpec(
        name=variant.name,
        preset=variant.preset,
        variant_id=variant.id,
        overrides=dict(variant.overrides),
    )


def resolve_vehicle(db: Session, reference: str | int, field_name: str) -> VehicleSpec:
    """The vehicle ``reference`` names; FieldError (422) naming ``field_name`` if unknown."""
    found = find_vehicle(db, reference)
    if found is None:
        raise FieldError(
            field_name,
            f"unknown vehicle {reference!r}; allowed: a preset "
            f"({', '.join(list_presets())}), a variant name or a variant id (GET /api/vehicles)",
        )
    return found if isinstance(found, VehicleSpec) else spec_of_variant(found)


def session_variant_spec(session_variant: SessionVariant) -> VehicleSpec:
    """The vehicle one session variant stands for (what a drive of its trials simulates)."""
    if session_variant.variant is not None:
        return spec_of_variant(session_variant.variant)
    preset = str(session_variant.preset)
    return VehicleSpec(name=preset, preset=preset)


def trial_vehicle_spec(trial: Trial) -> VehicleSpec:
    """The vehicle one trial's drive simulates: its session variant with the trial's own
    parameter overrides on top (a staircase's standard or comparison drive)."""
    spec = session_variant_spec(trial.session_variant)
    if not trial.overrides:
        return spec
    return VehicleSpec(
        name=spec.name,
        preset=spec.preset,
        variant_id=spec.variant_id,
        overrides={**spec.overrides, **trial.overrides},
    )
