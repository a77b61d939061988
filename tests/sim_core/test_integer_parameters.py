"""Whole-number parameters (cell counts, a gear) are marked ``integer`` in the parameter table
the API and the pages read; the vehicle refuses a fractional value, a sweep fractional ends,
and the sweep page says so before it sends (its pure logic run in Node)."""

from __future__ import annotations

import json

import pytest

from sim_core.params import (
    PARAMETER_PATHS,
    ParameterError,
    apply_overrides,
    load_vehicle,
    numeric_kind,
    parameter_table,
)
from sim_core.sweep import SweepError, define_sweep
from tests.cues.jsmodule import run_module

WHOLE = {"fuel_cell.cell_count", "battery.cells_series"}


def test_the_table_marks_exactly_the_int_fields_as_integer() -> None:
    for preset in ("fcv_midsize", "conventional_midsize"):
        rows = parameter_table(load_vehicle(preset))
        for row in rows:
            assert row["integer"] == (
                numeric_kind(PARAMETER_PATHS[row["path"]].annotation) == "int"
            )
            if row["integer"] and row["value"] is not None:
                assert type(row["value"]) is int, row
    fcv = {r["path"]: r for r in parameter_table(load_vehicle("fcv_midsize"))}
    assert {p for p, r in fcv.items() if r["integer"]} == WHOLE
    assert fcv["vehicle.mass_kg"]["integer"] is False  # 1800.0: a whole value, a real number
    conventional = {r["path"]: r for r in parameter_table(load_vehicle("conventional_midsize"))}
    assert conventional["torque_converter.lockup_min_gear"]["integer"] is True


def test_a_fractional_value_or_sweep_end_of_a_whole_number_is_refused() -> None:
    base = load_vehicle("fcv_midsize")
    assert apply_overrides(base, {"fuel_cell.cell_count": 380}).fuel_cell is not None
    with pytest.raises(ParameterError, match=r"fuel_cell\.cell_count"):
        apply_overrides(base, {"fuel_cell.cell_count": 380.5})
    with pytest.raises(SweepError, match="is a whole number: give whole START and STOP"):
        define_sweep("fcv_midsize", ["fuel_cell.cell_count=370.5:420:3"])
    define_sweep("fcv_midsize", ["fuel_cell.cell_count=370:420:3"])


def test_the_sweep_page_checks_whole_number_ends_before_it_sends() -> None:
    row = {r["path"]: r for r in parameter_table(load_vehicle("fcv_midsize"))}
    cells, mass = row["fuel_cell.cell_count"], row["vehicle.mass_kg"]
    got = run_module(
        "frontend/admin/sweepdata.js",
        f"""const cells = {json.dumps(cells)}, mass = {json.dumps(mass)};
        return {{
          fractional: m.varyProblems(cells, {{ start: '300.5', stop: '400', count: '3' }}, 'grid'),
          whole: m.varyProblems(cells, {{ start: '300', stop: '400', count: '3' }}, 'lhs'),
          massHalf: m.varyProblems(mass, {{ start: '1500.5', stop: '2000', count: '3' }}, 'grid'),
          cellsRange: m.defaultRange(cells),
          massRange: m.defaultRange({{ ...mass, value: 1803 }}),
        }};""",
    )
    assert got["fractional"] == [
        "fuel_cell.cell_count is a whole number: give whole START and STOP"
    ]
    assert got["whole"] == [] and got["massHalf"] == []
    lo, hi = (float(x) for x in got["cellsRange"])  # ± 20 %, rounded to whole cells
    assert lo.is_integer() and hi.is_integer() and lo < cells["value"] < hi
    assert got["massRange"] == ["1442", "2164"]  # 1803 ± 20 %: 1442.4 and 2163.6, 4 digits
