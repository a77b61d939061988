"""``python -m sim_core`` end to end, as a user runs it (subprocesses), including its errors."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim_core.params import apply_overrides, load_vehicle

ROOT = Path(__file__).resolve().parents[2]


def cli(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [sys.executable, "-m", "sim_core", *args],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}: {proc.stderr}")
    return proc


def test_presets_and_conditions_json() -> None:
    presets = json.loads(cli("presets", "--json").stdout)
    assert "fcv_midsize" in [p["name"] for p in presets]
    conds = json.loads(cli("conditions", "--json").stdout)
    assert len(conds) == 37
    assert {c["category"] for c in conds} == {
        "starting", "acceleration", "uniform_speed", "tip_in_tip_out",
    }  # fmt: skip
    text = cli("conditions").stdout
    assert "tip_80_at_45" in text and "release it after 1.5 s" in text


def test_run_writes_json_csv_and_traces(tmp_path: Path) -> None:
    out, table, traces = tmp_path / "r.json", tmp_path / "r.csv", tmp_path / "traces"
    proc = cli(
        "run", "--vehicle", "fcv_midsize", "--set", "vcu.torque_rate_limit_Nm_per_s=800",
        "--conditions", "tip_30_at_25,accel_wot_0_100", "--json", "--no-progress",
        "--out", str(out), "--csv", str(table), "--traces", str(traces),
    )  # fmt: skip
    payload = json.loads(proc.stdout)
    assert payload == json.loads(out.read_text())
    assert payload["vehicle"]["overrides"] == {"vcu.torque_rate_limit_Nm_per_s": 800}
    by_id = {r["condition"]: r for r in payload["results"]}
    assert set(by_id) == {"tip_30_at_25", "accel_wot_0_100"}
    wot = by_id["accel_wot_0_100"]
    assert 8.0 < wot["metrics"]["time_0_100_s"] < 11.0
    assert set(wot["predicted_scores"]) == {"feeling", "response", "jerk", "pitch"}
    rows = list(csv.DictReader(table.open()))
    assert {r["condition"] for r in rows} == set(by_id)
    assert any(r["name"] == "time_0_100_s" for r in rows)
    with np.load(traces / "tip_30_at_25.npz") as tr:
        assert {"time_s", "speed_mps", "accel_mps2", "throttle", "brake"} <= set(tr.files)
        assert np.all(np.diff(tr["time_s"]) > 0)


def test_run_text_tables_per_category() -> None:
    proc = cli(
        "run", "--vehicle", "fcv_midsize", "--conditions", "start_30,cruise_30", "--no-progress"
    )
    assert "Starting performance" in proc.stdout
    assert "Uniform speed performance" in proc.stdout
    assert "pred. shrugging" in proc.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "--vehicle", "fcv_midsize", "--conditions", "start_30,start_99"],
         "unknown condition id 'start_99'"),
        (["run", "--vehicle", "fcv_midsize", "--set", "motor.peak_torqe_Nm=3"],
         "did you mean 'motor.peak_torque_Nm'"),
        (["run", "--vehicle", "fcv_midsize", "--set", "motor.peak_torque_Nm=-3"],
         "allowed: (10, 5000]"),
        (["run", "--vehicle", "fcv_midsize", "--set", "motor.peak_torque_Nm"], "path=value"),
        (["run", "--vehicle", "no_such_car"], "unknown preset 'no_such_car'"),
        (["cycle", "--vehicle", "fcv_midsize", "--trace", "/no/such.csv"], "cannot read trace"),
    ],
)  # fmt: skip
def test_bad_input_exits_2_with_one_clear_line(args: list[str], message: str) -> None:
    proc = cli(*args, check=False)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert message in lines[0]
    assert "Traceback" not in proc.stderr


def test_cycle_follows_a_kph_trace(tmp_path: Path) -> None:
    f = tmp_path / "trace.csv"
    t = np.arange(0, 121, 1.0)
    v = np.interp(t, [0, 5, 30, 80, 110, 120], [0, 0, 50, 50, 0, 0])
    f.write_text("time_s,speed_kph\n" + "".join(f"{a},{b}\n" for a, b in zip(t, v, strict=True)))
    out = json.loads(
        cli(
            "cycle", "--vehicle", "fcv_midsize", "--trace", str(f), "--json", "--no-progress"
        ).stdout
    )
    for key in (
        "distance_km",
        "h2_kg",
        "h2_kg_per_100km",
        "soc_start",
        "soc_end",
        "max_speed_error_kph",
    ):
        assert key in out
    assert out["distance_km"] == pytest.approx(np.trapezoid(v / 3.6, t) / 1000, rel=0.03)
    assert out["max_speed_error_kph"] < 3.0


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("t,v\n0,1\n", "needs columns time_s and speed_mps or speed_kph"),
        ("time_s,speed_mps\n0,1\n1,abc\n", "non-numeric"),
        ("time_s,speed_mps\n0,1\n0,2\n", "strictly increasing"),
        ("time_s,speed_mps\n", "no data rows"),
    ],
)
def test_cycle_rejects_bad_trace_files(tmp_path: Path, content: str, message: str) -> None:
    f = tmp_path / "bad.csv"
    f.write_text(content)
    proc = cli("cycle", "--vehicle", "fcv_midsize", "--trace", str(f), check=False)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr


def test_fit_polarization_recovers_a_known_curve(tmp_path: Path) -> None:
    fc = load_vehicle("fcv_midsize").fcv_fuel_cell
    current = np.linspace(5.0, 0.9 * fc.limiting_current_density_A_per_cm2 * 340.0, 40)
    stack_v = fc.cell_count * fc.cell_voltage(current / 340.0)
    rng = np.random.default_rng(3)
    stack_v = stack_v + rng.normal(0, 0.002 * fc.cell_count, len(current))  # 2 mV/cell noise
    f = tmp_path / "pol.csv"
    f.write_text(
        "current_A,voltage_V\n"
        + "".join(f"{i},{u}\n" for i, u in zip(current, stack_v, strict=True))
    )
    out = json.loads(
        cli("fit-polarization", str(f), "--cells", "330", "--area-cm2", "340", "--json").stdout
    )
    assert out["rmse_cell_V"] < 0.003  # the noise level
    # U_oc and the Tafel term trade off (U_oc - A ln(j/j0)); what must hold is the curve itself
    from sim_core.fitting import model_cell_voltage

    theta = [out["open_circuit_voltage_V"], out["tafel_slope_V"],
             np.log10(out["exchange_current_density_A_per_cm2"]),
             out["area_specific_resistance_ohm_cm2"], out["limiting_current_density_A_per_cm2"],
             out["concentration_coefficient_V"]]  # fmt: skip
    j = current / 340.0
    assert np.max(np.abs(model_cell_voltage(np.array(theta), j) - fc.cell_voltage(j))) < 0.005
    # and the fitted numbers make a valid parameter set
    params = apply_overrides(
        load_vehicle("fcv_midsize"),
        {
            f"fuel_cell.{k}": v
            for k, v in out.items()
            if k not in ("rmse_cell_V", "cells", "area_cm2")
        },
    )
    assert params.fcv_fuel_cell.tafel_slope_V == pytest.approx(out["tafel_slope_V"])
    bad = tmp_path / "bad.csv"
    bad.write_text("amps,volts\n1,2\n")
    proc = cli("fit-polarization", str(bad), "--cells", "330", "--area-cm2", "340", check=False)
    assert proc.returncode == 2 and "current_A" in proc.stderr


def test_bench_reports_the_contract_keys() -> None:
    args = (
        "bench",
        "--json",
        "--batch-n",
        "50",
        "--seconds",
        "1",
        "--workers",
        "1",
        "--repeat",
        "2",
    )
    out = json.loads(cli(*args).stdout)
    for key in ("dt_s", "single_realtime_factor", "batch_n", "batch_sim_s_per_wall_s"):
        assert key in out
    assert out["dt_s"] == 0.001 and out["batch_n"] == 50
    assert out["single_realtime_factor"] > 0 and out["batch_sim_s_per_wall_s"] > 0
    # the batch in chunks through the local executor (here its in-process form)
    assert out["executor_workers"] == 1 and out["executor_processes_used"] == 1
    assert out["executor_chunks"] == 4 and out["executor_batch_sim_s_per_wall_s"] > 0
    assert out["batch_sim_s_per_cpu_s"] > 0 and 0 < out["executor_cpu_share"] <= 1.05
    assert out["executor_speedup"] == pytest.approx(
        out["executor_batch_sim_s_per_wall_s"] / out["batch_sim_s_per_wall_s"], abs=0.01
    )


@pytest.mark.parametrize(
    "option", ["--repeat", "--batch-n", "--workers", "--seconds", "--chunks-per-worker"]
)
def test_bench_refuses_a_count_below_one_naming_the_option(
    option: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from sim_core.cli import main

    assert main(["bench", option, "0"]) == 2
    assert f"{option}: must be" in capsys.readouterr().err


def test_a_bench_chunk_reports_its_simulated_seconds_and_process() -> None:
    from sim_core.bench import BatchChunk, run_batch_chunk

    params = load_vehicle("fcv_midsize")
    out = run_batch_chunk(BatchChunk(params, batch_n=10, first=7, n=3, seconds=0.05))
    assert out["sim_s"] == pytest.approx(3 * 0.05)
    assert out["wall_s"] > 0 and out["pid"] == os.getpid()


# ---- compare ---------------------------------------------------------------------------------
COMPARE_CONDITIONS = "start_30,tip_30_at_25"


def test_compare_reports_each_vehicle_and_the_differences_to_the_first() -> None:
    proc = cli(
        "compare", "--vehicles", "base=fcv_midsize,heavy=fcv_midsize,conventional_midsize",
        "--set", "tire.peak_friction=0.9", "--set", "heavy:vehicle.mass_kg=2300",
        "--conditions", COMPARE_CONDITIONS, "--json", "--no-progress",
    )  # fmt: skip
    payload = json.loads(proc.stdout)
    labels = ["base", "heavy", "conventional_midsize"]
    assert [v["name"] for v in payload["vehicles"]] == labels
    vehicles = {v["name"]: v for v in payload["vehicles"]}
    assert vehicles["base"]["overrides"] == {"tire.peak_friction": 0.9}
    assert vehicles["heavy"]["overrides"] == {"tire.peak_friction": 0.9, "vehicle.mass_kg": 2300}
    assert vehicles["conventional_midsize"]["powertrain"] == "conventional"
    assert payload["baseline"] == "base"
    assert [r["condition"] for r in payload["results"]] == COMPARE_CONDITIONS.split(",")
    for r in payload["results"]:
        assert list(r["by_vehicle"]) == labels and list(r["differences"]) == labels[1:]
        base = r["by_vehicle"]["base"]
        for label in labels[1:]:
            row, diff = r["by_vehicle"][label], r["differences"][label]
            assert set(row) >= {"status", "metrics", "predicted_scores"}
            for key, value in diff["metrics"].items():
                a, b = base["metrics"][key], row["metrics"][key]
                assert value == (None if a is None or b is None else pytest.approx(b - a))
            for key, value in diff["predicted_scores"].items():
                a, b = base["predicted_scores"][key], row["predicted_scores"][key]
                assert value == (None if a is None or b is None else round(b - a, 1))
    start = payload["results"][0]
    # 700 kg more on the same drive: less push-back in the first seconds
    assert start["differences"]["heavy"]["metrics"]["mean_accel_3s_mps2"] < -0.05
    # each vehicle's figures are those `run` gives for it with the same settings
    alone = json.loads(
        cli("run", "--vehicle", "conventional_midsize", "--set", "tire.peak_friction=0.9",
            "--conditions", COMPARE_CONDITIONS, "--json", "--no-progress").stdout
    )  # fmt: skip
    for r, single in zip(payload["results"], alone["results"], strict=True):
        assert r["by_vehicle"]["conventional_midsize"]["metrics"] == single["metrics"]
        scores = r["by_vehicle"]["conventional_midsize"]["predicted_scores"]
        assert scores == single["predicted_scores"]
    text = cli(
        "compare", "--vehicles", "base=fcv_midsize,heavy=fcv_midsize", "--set",
        "heavy:vehicle.mass_kg=2300", "--conditions", "start_30", "--no-progress",
    ).stdout  # fmt: skip
    assert "Starting performance" in text and "heavy−base" in text
    assert "differences: each vehicle minus base" in text


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--vehicles", "fcv_midsize"], "--vehicles: give at least two vehicles"),
        (["--vehicles", "fcv_midsize,no_such_car"],
         "--vehicles: no_such_car: unknown preset 'no_such_car'"),
        (["--vehicles", "fcv_midsize,fcv_midsize"], "--vehicles: 'fcv_midsize' is listed twice"),
        (["--vehicles", "fcv_midsize,,conventional_midsize"], "--vehicles: empty entry"),
        (["--vehicles", "fcv_midsize,conventional_midsize", "--conditions", "start_30,start_99"],
         "--conditions: unknown condition id 'start_99'"),
        (["--vehicles", "a=fcv_midsize,b=fcv_midsize", "--set", "c:vehicle.mass_kg=1800"],
         "--set: unknown vehicle 'c'"),
        (["--vehicles", "fcv_midsize,conventional_midsize", "--set", "motor.peak_torque_Nm=300"],
         "--set: conventional_midsize: motor.peak_torque_Nm: section 'motor' is not used"),
        (["--vehicles", "fcv_midsize,conventional_midsize", "--set",
          "conventional_midsize:engine.peak_torque_Nm=5"],
         "--set: conventional_midsize: engine.peak_torque_Nm: Input should be greater than 10"),
        (["--vehicles", "fcv_midsize,conventional_midsize", "--set", "fcv_midsize:mass"],
         "--set expects path=value or NAME:path=value"),
    ],
)  # fmt: skip
def test_compare_bad_input_exits_2_naming_the_option(
    args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from sim_core.cli import main

    assert main(["compare", *args, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_reference_anchors_the_predicted_scores_of_run_and_compare() -> None:
    from sim_core.conditions import get_condition
    from sim_core.ratings import predict_scores, predict_scores_anchored

    payload = json.loads(
        cli("compare", "--vehicles", "conventional_midsize,fcv_midsize", "--reference",
            "conventional_midsize", "--conditions", COMPARE_CONDITIONS, "--json",
            "--no-progress").stdout
    )  # fmt: skip
    assert payload["reference"]["vehicle"]["name"] == "conventional_midsize"
    for r in payload["results"]:
        cond = get_condition(r["condition"])
        ref, car = r["by_vehicle"]["conventional_midsize"], r["by_vehicle"]["fcv_midsize"]
        for k, v in ref["predicted_scores"].items():  # the reference is 4 by definition
            assert v == (None if ref["predicted_scores_absolute"][k] is None else 4.0)
        assert car["predicted_scores"] == predict_scores_anchored(
            cond, car["metrics"], ref["metrics"]
        )
        assert car["predicted_scores_absolute"] == predict_scores(cond, car["metrics"])
        for k, d in r["differences"]["fcv_midsize"]["predicted_scores"].items():
            a, b = ref["predicted_scores"][k], car["predicted_scores"][k]
            assert d == (None if a is None or b is None else round(b - a, 1))
    alone = json.loads(
        cli("run", "--vehicle", "fcv_midsize", "--reference", "conventional_midsize",
            "--conditions", COMPARE_CONDITIONS, "--json", "--no-progress").stdout
    )  # fmt: skip
    assert alone["reference"]["vehicle"]["source"] == "conventional_midsize"
    for r, single in zip(payload["results"], alone["results"], strict=True):
        assert single["predicted_scores"] == r["by_vehicle"]["fcv_midsize"]["predicted_scores"]
        assert (
            single["predicted_scores_absolute"]
            == (r["by_vehicle"]["fcv_midsize"]["predicted_scores_absolute"])
        )
    text = cli("run", "--vehicle", "fcv_midsize", "--reference", "conventional_midsize",
               "--conditions", "start_30", "--no-progress").stdout  # fmt: skip
    assert "anchored to conventional_midsize: 4 = conventional_midsize" in text


@pytest.mark.parametrize(
    "args",
    [
        ["run", "--vehicle", "fcv_midsize", "--reference", "no_such_car"],
        ["compare", "--vehicles", "fcv_midsize,conventional_midsize", "--reference",
         "no_such_car"],
    ],
)  # fmt: skip
def test_an_unknown_reference_exits_2_naming_the_option(
    args: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    from sim_core.cli import main

    assert main([*args, "--conditions", "start_30", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--reference: unknown preset 'no_such_car'" in err[0], err
