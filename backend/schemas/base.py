"""Shared building blocks of the API's bodies: request/ORM base models and bounded types.

Request models forbid unknown fields so a typo is a 422 naming it. Bounded numbers use
:func:`int_range`/:func:`float_range`, whose error message names the allowed range. Every
free-text field is one of the text types (:data:`Name`,
:data:`LongName`, :data:`Text`, :data:`Identifier`, …): they refuse control characters the
same on every database (PostgreSQL cannot store NUL; no text field needs the others): C0
controls (U+0000–U+001F; tab, line feed and carriage return are allowed in multi-line text),
DEL (U+007F) and lone surrogates (U+D800–U+DFFF). Response models that only copy an ORM
object's attributes derive from :class:`OrmModel` and are built with
``Model.model_validate(obj)``.
"""

from __future__ import annotations

import re
from typing import Annotated, Any

from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    JsonValue,
    StringConstraints,
    WrapValidator,
)
from pydantic import ValidationError as _ValidationError
from pydantic_core import PydanticCustomError

from sim_core.conditions import SCALE


def _ranged(kind: str, annotation: Any, minimum: float, maximum: float, **strictness: Any) -> Any:
    def check(value: Any, handler: Any) -> Any:
        try:
            return handler(value)
        except _ValidationError:
            raise PydanticCustomError(
                f"{kind}_range",
                f"must be {'an integer' if kind == 'int' else 'a number'} "
                "from {minimum} to {maximum}, got {value}",
                {"minimum": minimum, "maximum": maximum, "value": repr(value)},
            ) from None

    return Annotated[annotation, Field(ge=minimum, le=maximum, **strictness), WrapValidator(check)]


def int_range(minimum: int, maximum: int) -> Any:
    """An ``int`` type accepting only JSON integers in [minimum, maximum] (no 4.5, "5", true)."""
    return _ranged("int", int, minimum, maximum, strict=True)


def float_range(minimum: float, maximum: float) -> Any:
    """A finite number in [minimum, maximum]; integers accepted, strings and booleans not."""
    return _ranged("number", float, minimum, maximum, strict=True, allow_inf_nan=False)


_CONTROL = re.compile("[\x00-\x1f\x7f\ud800-\udfff]")
_CONTROL_BUT_LINES = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f\ud800-\udfff]")


def control_character(value: str, multiline: bool = False) -> tuple[int, str] | None:
    """The first character a text field refuses in ``value`` (position, character), or None:
    C0 controls (``multiline``: except tab, line feed, carriage return), DEL, lone surrogates."""
    found = (_CONTROL_BUT_LINES if multiline else _CONTROL).search(value)
    return None if found is None else (found.start(), found.group())


def _refused(position: int, character: str, multiline: bool, where: str = "") -> Exception:
    allowed = " (tab, line feed and carriage return are allowed)" if multiline else ""
    return PydanticCustomError(
        "control_character",
        "must not contain control characters{allowed}: U+{code} at position {position}{where}",
        {
            "allowed": allowed,
            "code": f"{ord(character):04X}",
            "position": position,
            "where": where,
        },
    )


def _plain_text(multiline: bool) -> AfterValidator:
    def check(value: str) -> str:
        found = control_character(value, multiline)
        if found is not None:
            raise _refused(*found, multiline)
        return value

    return AfterValidator(check)


ONE_LINE = _plain_text(multiline=False)
"""The rule of a one-line text type: no control characters at all."""
MULTI_LINE = _plain_text(multiline=True)
"""The rule of a multi-line text type: no control characters but tab, line feed and CR."""

Name = Annotated[
    str, StringConstraints(strip_whitespace=True, min_length=1, max_length=120), ONE_LINE
]
"""A name (vehicle variant, evaluator, preset): one line, 1–120 characters, stripped."""
LongName = Annotated[
    str, StringConstraints(strip_whitespace=True, min_length=1, max_length=200), ONE_LINE
]
"""A session's name: one line, 1–200 characters, stripped."""
Text = Annotated[str, StringConstraints(max_length=4000), MULTI_LINE]
"""Multi-line free text (descriptions, comments), up to 4000 characters."""
Identifier = Annotated[str, StringConstraints(min_length=1, max_length=120), ONE_LINE]
"""A name the server looks up (condition id, indicator, transfer term, metric): one line."""
IndicatorName = Annotated[str, StringConstraints(min_length=1, max_length=32), ONE_LINE]
"""A scored indicator's name: one line, 1–32 characters."""
ShortText = Annotated[str, StringConstraints(strip_whitespace=True, max_length=32), ONE_LINE]
"""A short label (an evaluator's gender): one line, up to 32 characters, stripped."""
OverridePath = Annotated[str, StringConstraints(min_length=1, max_length=500), ONE_LINE]
"""A dotted vehicle parameter path: one line, 1–500 characters."""
ScoreValue = int_range(SCALE.minimum, SCALE.maximum)
ExperienceYears = float_range(0, 80)
Seed = int_range(0, 2**53)
SweepBound = float_range(-1e15, 1e15)
"""A sweep range's end (a parameter value in SI units)."""
GridCount = int_range(0, 10_000)
"""A sweep's grid levels of one parameter."""
VariantCount = int_range(1, 100_000)
"""How many variants (lhs) or base points (sobol) a sweep draws (sim_core.sweep.MAX_VARIANTS)."""
SweepRow = int_range(0, 100_000)
"""A row (variant number, 0-based) of a sweep's table."""
MAX_REPLICATES = 3
Replicates = int_range(1, MAX_REPLICATES)
"""How many times a session has each trial driven and scored."""
DriveNumber = int_range(1, 3)
"""A drive of a set, by its number ("Drive 1" is 1)."""
ParameterValue = float_range(-1e9, 1e9)
"""A vehicle parameter's value in a design (SI units; the vehicle's rules check it)."""
Level = float_range(0, 1)
"""A staircase level: the fraction of the standard-to-comparison difference shown."""
StaircaseStep = float_range(0.005, 0.5)
TargetProbability = float_range(0.55, 0.95)
Reversals = int_range(2, 60)
StaircaseTrials = int_range(5, 300)
DiscardedReversals = int_range(0, 20)


# The largest row id every supported database stores: PostgreSQL's 32-bit ``integer`` columns
# (SQLite's are 64-bit). A larger id names no row; handed to the database it overflows.
MAX_ROW_ID = 2**31 - 1


ROW_ID_RANGE = "row_id_range"
"""The pydantic error type of an integer id outside 1..MAX_ROW_ID: a path id of that kind names
no row (404), a body or query id is refused (422 naming the field)."""
_INTEGER_TEXT = re.compile(r"[+-]?[0-9]+", re.ASCII)


def _row_id(value: Any, handler: Any) -> Any:
    if type(value) is int and not 1 <= value <= MAX_ROW_ID:
        raise PydanticCustomError(
            ROW_ID_RANGE,
            "must be an id from 1 to {maximum}, got {value}",
            {"maximum": MAX_ROW_ID, "value": value},
        )
    try:
        return handler(value)
    except _ValidationError:
        raise PydanticCustomError(
            "row_id",
            "must be an id (an integer from 1 to {maximum}), got {value}",
            {"maximum": MAX_ROW_ID, "value": repr(value)},
        ) from None


def _integer_text(value: Any) -> Any:
    """A path or query value of ASCII digits as its integer (anything else as it is)."""
    if isinstance(value, str) and _INTEGER_TEXT.fullmatch(value):
        return int(value)
    return value


RowId = Annotated[int, Field(strict=True, ge=1, le=MAX_ROW_ID), WrapValidator(_row_id)]
"""A row id (session, evaluator, trial, variant, run, refit) in a JSON body: a JSON integer
(no ``"5"``, ``5.0`` or ``true``) from 1 to :data:`MAX_ROW_ID`."""
RowIdParam = Annotated[RowId, BeforeValidator(_integer_text)]
""":data:`RowId` in a path or query: the URL's text of ASCII digits. Out of range in a path it
is a 404 (no such row), elsewhere a 422 naming the parameter (:mod:`backend.errors`)."""


def _vehicle_ref(value: Any, handler: Any) -> Any:
    found = control_character(value) if isinstance(value, str) else None
    if found is not None:
        raise _refused(*found, multiline=False)
    if type(value) is int and value > MAX_ROW_ID:
        raise PydanticCustomError(
            "vehicle_ref",
            "a variant id is an integer from 1 to {maximum}, got {value}",
            {"maximum": MAX_ROW_ID, "value": repr(value)},
        )
    try:
        return handler(value)
    except _ValidationError:
        raise PydanticCustomError(
            "vehicle_ref",
            "must be a preset name, a variant name or a variant id (an integer from 1), "
            "got {value}",
            {"value": repr(value)},
        ) from None


VehicleRef = Annotated[
    str | Annotated[int, Field(strict=True, ge=1)],
    WrapValidator(_vehicle_ref),
    Field(description="preset name, variant name or variant id"),
]


def _json_text(value: Any, where: str = "") -> None:
    """Refuse control characters in every string (keys too) of a JSON value."""
    if isinstance(value, str):
        found = control_character(value)
        if found is not None:
            raise _refused(*found, multiline=False, where=where)
    elif isinstance(value, dict):
        for key, item in value.items():
            _json_text(key, f" of the key {key!r}")
            _json_text(item, f" of {key!r}")
    elif isinstance(value, list):
        for index, item in enumerate(value):
            _json_text(item, f" of item {index}")


def _plain_json(value: Any) -> Any:
    _json_text(value)
    return value


Overrides = Annotated[
    dict[OverridePath, Annotated[JsonValue, AfterValidator(_plain_json)]],
    Field(max_length=500, description="dotted parameter path -> value (SI units)"),
]


class RequestModel(BaseModel):
    """A request body: unknown fields are an error."""

    model_config = ConfigDict(extra="forbid")


class OrmModel(BaseModel):
    """A response body read from an ORM object's attributes (``model_validate(obj)``)."""

    model_config = ConfigDict(from_attributes=True)
