"""What a sweep varies: ``--vary PATH=START:STOP[:COUNT]`` specs checked against the parameter
tree, the design (grid, Latin hypercube or Sobol'), the conditions and the reference vehicle.

Everything is checked before a single vehicle is driven; a bad definition raises
:class:`SweepError` naming the field (``--vary vehicle.mass_kg``, ``--n``, ``--conditions``, …):

* a path that is not a parameter (with the nearest valid path), one the vehicle's powertrain
  does not have, one that is not a number (tables, labels);
* a range outside the parameter's allowed range (``(500, 40000]`` for ``vehicle.mass_kg``),
  or one whose ends the vehicle refuses on their own (a cross-section rule such as the motor's
  base speed below its maximum speed);
* ``START`` not below ``STOP``, a ``COUNT`` below 2 (``COUNT`` 0 is zero variants) or given with
  a random design, ``--n`` missing, zero or (Sobol') not a power of two;
* more than :data:`MAX_VARIANTS` variants without ``force`` (counted before anything is
  generated, so a 10⁷-point grid costs nothing to refuse).

A combination of values the vehicle refuses although each end passes (two parameters that
only clash together) is not an error of the definition: that variant is reported ``invalid``
with the reason, and the others run.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from sim_core.conditions import select_conditions
from sim_core.params import (
    PARAMETER_PATHS,
    ParameterError,
    VehicleParams,
    apply_overrides,
    load_vehicle,
    numeric_kind,
    parameter_table,
)

Sample = Literal["grid", "lhs", "sobol"]
SAMPLES: tuple[Sample, ...] = ("grid", "lhs", "sobol")
DEFAULT_GRID_COUNT = 5
MAX_VARIANTS = 100_000  # more needs ``force``: 10⁵ variants × 37 conditions is days on one core
OUTPUT_SUFFIXES = (".parquet", ".csv")


class SweepError(ValueError):
    """A sweep definition that cannot be run; ``field`` names the option, ``message`` says why."""

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}")


@dataclass(frozen=True)
class Vary:
    """One varied parameter: its dotted path, range and (grid) number of levels."""

    path: str
    start: float
    stop: float
    count: int | None = None  # grid levels; None for a random design
    integer: bool = False  # an integer parameter (cell counts): values are rounded

    @property
    def field(self) -> str:
        return f"--vary {self.path}"


@dataclass(frozen=True)
class SweepDefinition:
    """A checked sweep: the base vehicle, what varies and how, over which conditions."""

    source: str  # the --vehicle argument (preset name or TOML file)
    base: VehicleParams  # the vehicle with the --set overrides applied
    overrides: dict[str, Any]
    vary: tuple[Vary, ...]
    sample: Sample
    n: int | None  # lhs: variants; sobol: base points N (variants N·(D+2)); grid: None
    seed: int
    conditions: tuple[str, ...]
    reference: str | None = None
    reference_params: VehicleParams | None = field(default=None, compare=False)

    @property
    def paths(self) -> tuple[str, ...]:
        return tuple(v.path for v in self.vary)

    @property
    def n_variants(self) -> int:
        return count_variants(self.vary, self.sample, self.n)

    def describe(self) -> dict[str, Any]:
        """The definition as plain data (the record's ``definition``)."""
        return {
            "vehicle": {"name": self.base.name, "source": self.source, "overrides": self.overrides},
            "vary": [
                {"path": v.path, "start": v.start, "stop": v.stop, "count": v.count}
                for v in self.vary
            ],
            "sample": self.sample,
            "n": self.n,
            "seed": self.seed,
            "variants": self.n_variants,
            "conditions": list(self.conditions),
            "reference": self.reference,
        }


_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_VARY = re.compile(rf"^\s*([^=\s]+)\s*=\s*({_NUMBER})\s*:\s*({_NUMBER})\s*(?::\s*(\S+)\s*)?$")


def parse_vary(text: str) -> tuple[str, float, float, int | None]:
    """``PATH=START:STOP[:COUNT]`` as (path, start, stop, count or None)."""
    match = _VARY.match(text)
    if match is None:
        path = text.partition("=")[0].strip()
        where = f"--vary {path}" if path and "=" in text else "--vary"
        raise SweepError(where, f"expects PATH=START:STOP[:COUNT] with numbers, got {text!r}")
    path, start, stop, count = match.groups()
    if count is None:
        return path, float(start), float(stop), None
    try:
        return path, float(start), float(stop), int(count)
    except ValueError:
        raise SweepError(
            f"--vary {path}", f"COUNT must be a whole number of levels, got {count!r}"
        ) from None


def _range_text(row: dict[str, Any]) -> str:
    lo, hi = row["minimum"], row["maximum"]
    left = "(" if row["minimum_exclusive"] else "["
    right = ")" if row["maximum_exclusive"] else "]"
    return f"{left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{right}"


def _inside(value: float, row: dict[str, Any]) -> bool:
    lo, hi = row["minimum"], row["maximum"]
    if lo is not None and (value <= lo if row["minimum_exclusive"] else value < lo):
        return False
    return not (hi is not None and (value >= hi if row["maximum_exclusive"] else value > hi))


def check_vary(
    base: VehicleParams, path: str, start: float, stop: float, count: int | None, sample: Sample
) -> Vary:
    """One ``--vary`` checked against ``base``'s parameter tree (see the module docstring)."""
    where = f"--vary {path}"
    if path not in PARAMETER_PATHS:
        try:
            apply_overrides(base, {path: start})  # the parameter tree's words and suggestion
        except ParameterError as exc:
            message = exc.message
        else:
            message = "unknown parameter path"
        raise SweepError(where, message)
    rows = {row["path"]: row for row in parameter_table(base)}
    if path not in rows:
        section = path.rsplit(".", 1)[0]
        raise SweepError(
            where, f"section {section!r} is not used by powertrain {base.powertrain!r}"
        )
    kind = numeric_kind(PARAMETER_PATHS[path].annotation)
    if kind is None:
        raise SweepError(where, "not a number parameter: only numbers can be swept")
    if not (math.isfinite(start) and math.isfinite(stop)):
        raise SweepError(where, "START and STOP must be finite numbers")
    if not start < stop:
        raise SweepError(where, f"START must be below STOP, got {start:g}:{stop:g}")
    row = rows[path]
    for name, value in (("START", start), ("STOP", stop)):
        if not _inside(value, row):
            raise SweepError(
                where,
                f"{name} {value:g} is outside the allowed range {_range_text(row)} of {path}",
            )
    if sample == "grid":
        count = DEFAULT_GRID_COUNT if count is None else count
        if count < 2:
            what = "zero variants" if count <= 0 else "one level"
            raise SweepError(where, f"COUNT {count} gives {what}; give at least 2 levels")
    elif count is not None:
        raise SweepError(
            where, f"COUNT is for --sample grid; --sample {sample} draws --n variants in the range"
        )
    integer = kind == "int"
    if integer and not (start.is_integer() and stop.is_integer()):
        raise SweepError(where, f"{path} is a whole number: give whole START and STOP")
    for value in (start, stop):  # each end alone: cross-section rules (motor base speed, …)
        try:
            apply_overrides(base, {path: int(value) if integer else value})
        except ParameterError as exc:
            raise SweepError(where, f"the vehicle refuses {path} = {value:g}: {exc}") from None
    return Vary(path, float(start), float(stop), count, integer)


def grid_levels(v: Vary) -> list[float]:
    """The grid levels of ``v``: ``count`` evenly spaced from START to STOP (whole numbers,
    without repeats, for an integer parameter)."""
    assert v.count is not None
    step = (v.stop - v.start) / (v.count - 1)
    levels = [v.start + k * step for k in range(v.count - 1)] + [v.stop]
    return sorted({float(round(x)) for x in levels}) if v.integer else levels


def _level_count(v: Vary) -> int:
    assert v.count is not None
    if not v.integer:
        return v.count
    span = int(v.stop - v.start) + 1
    return span if v.count >= span else len(grid_levels(v))  # steps of at most 1 hit every one


def count_variants(vary: Sequence[Vary], sample: Sample, n: int | None) -> int:
    """How many variants the design has (computed without generating it)."""
    if sample == "grid":
        return math.prod(_level_count(v) for v in vary)
    assert n is not None
    return n if sample == "lhs" else n * (len(vary) + 2)


def indicators_of(conditions: Sequence[str]) -> list[str]:
    """The indicators the conditions rate, in the order they first appear."""
    from sim_core.conditions import get_condition

    names: list[str] = []
    for c in conditions:
        names += [i for i in get_condition(c).indicators if i not in names]
    return names


def check_pareto(spec: str | Sequence[str] | None, conditions: Sequence[str]) -> list[str] | None:
    """``--pareto A,B[,…]``: indicators the conditions rate (None: the conflicting ones)."""
    if spec is None:
        return None
    chosen = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else list(spec)
    chosen = [c for c in chosen if c]
    names = indicators_of(conditions)
    for c in chosen:
        if c not in names:
            raise SweepError(
                "--pareto", f"unknown indicator {c!r}; these conditions rate: {', '.join(names)}"
            )
    if len(chosen) < 2:
        raise SweepError("--pareto", "give at least two indicators, e.g. response,jerk")
    return chosen


def check_output(path: str | None) -> Path | None:
    """``--out``: a .parquet or .csv file in an existing directory."""
    if path is None:
        return None
    out = Path(path)
    if out.suffix.lower() not in OUTPUT_SUFFIXES:
        raise SweepError("--out", f"give a .parquet or .csv file, got {path!r}")
    if not out.parent.is_dir():
        raise SweepError("--out", f"no such directory {str(out.parent)!r}")
    return out


def define_sweep(
    vehicle: str,
    vary: Sequence[str],
    *,
    overrides: dict[str, Any] | None = None,
    sample: str = "grid",
    n: int | None = None,
    seed: int = 1,
    conditions: str | Sequence[str] | None = "all",
    reference: str | None = None,
    force: bool = False,
) -> SweepDefinition:
    """A checked :class:`SweepDefinition` from the CLI's words (``vary`` as ``PATH=START:STOP
    [:COUNT]`` strings); :class:`SweepError` names the first bad field."""
    try:
        base = load_vehicle(vehicle)
    except ParameterError as exc:
        raise SweepError("--vehicle", exc.message) from None
    overrides = dict(overrides or {})
    if overrides:
        try:
            base = apply_overrides(base, overrides)
        except ParameterError as exc:
            raise SweepError("--set", str(exc)) from None
    if sample not in SAMPLES:
        raise SweepError("--sample", f"choose one of {', '.join(SAMPLES)}, got {sample!r}")
    design: Sample = sample  # narrowed by the check against SAMPLES above
    try:
        conds = select_conditions(conditions if isinstance(conditions, str | None)
                                  else list(conditions))  # fmt: skip
    except KeyError as exc:
        raise SweepError("--conditions", exc.args[0]) from None
    if not vary:
        raise SweepError("--vary", "give at least one PATH=START:STOP[:COUNT]")
    specs: list[Vary] = []
    for text in vary:
        path, start, stop, count = parse_vary(text)
        if path in {s.path for s in specs}:
            raise SweepError(f"--vary {path}", "given twice")
        if path in overrides:
            raise SweepError(f"--vary {path}", "also fixed by --set; give it in one of them")
        specs.append(check_vary(base, path, start, stop, count, design))
    if design == "grid":
        if n is not None:
            raise SweepError("--n", "the grid has COUNT levels per --vary; --n is for lhs/sobol")
    else:
        if n is None:
            raise SweepError("--n", f"--sample {design} needs --n (how many variants to draw)")
        if n <= 0:
            raise SweepError("--n", f"{n} gives zero variants; give at least 1")
        if design == "sobol" and n & (n - 1):
            raise SweepError(
                "--n",
                f"Saltelli's Sobol' design needs a power of two base points (e.g. "
                f"{1 << max(n.bit_length() - 1, 0)} or {1 << n.bit_length()}), got {n}",
            )
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SweepError("--seed", f"give a whole number from 0, got {seed!r}")
    total = count_variants(specs, design, n)
    if total > MAX_VARIANTS and not force:
        field_ = "--vary" if design == "grid" else "--n"
        raise SweepError(
            field_,
            f"{total:,} variants x {len(conds)} conditions is more than {MAX_VARIANTS:,} "
            "variants; pass --force to run it anyway",
        )
    reference_params = None
    if reference is not None:
        try:
            reference_params = load_vehicle(reference)
        except ParameterError as exc:
            raise SweepError("--reference", exc.message) from None
    return SweepDefinition(
        source=vehicle,
        base=base,
        overrides=overrides,
        vary=tuple(specs),
        sample=design,
        n=n,
        seed=seed,
        conditions=tuple(c.id for c in conds),
        reference=reference,
        reference_params=reference_params,
    )
