"""The vehicle parameter tree: pydantic models loaded from TOML presets, overridable by dotted path.

Units are SI and named by suffix (``_kg``, ``_m``, ``_W``, ``_Nm``, ``_s``, ``_rpm`` where the
trade quotes rpm). Every number in a preset carries a comment citing where it came from.

Public names: :class:`VehicleParams`, :func:`list_presets`, :func:`load_vehicle`,
:func:`apply_overrides`, :func:`parameter_table`, :class:`ParameterError`,
:func:`road_load_top_speed_mps`, :func:`road_load_negative_from_mps`.
"""

from __future__ import annotations

import difflib
import itertools
import json
import math
import tomllib
from pathlib import Path
from types import UnionType
from typing import Any, Literal, TypeVar, Union, get_args, get_origin, overload

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)
from pydantic_core import InitErrorDetails, PydanticCustomError

PRESET_DIR = Path(__file__).parent / "presets"


class ParameterError(ValueError):
    """A parameter path or value that cannot be used; ``path`` names it, ``message`` says why."""

    def __init__(self, path: str, message: str) -> None:
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}" if path else message)


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


def _strictly_increasing(name: str, values: list[float]) -> None:
    if any(b <= a for a, b in itertools.pairwise(values)):
        raise ValueError(f"{name} must be strictly increasing, got {values}")


class VehicleSection(_Section):
    mass_kg: float = Field(gt=500, le=40000, description="test mass incl. driver")
    wheelbase_m: float = Field(gt=1.5, le=8.0, description="wheelbase")
    cg_height_m: float = Field(gt=0.2, le=2.5, description="centre of gravity height above ground")
    front_axle_load_fraction: float = Field(
        gt=0.2, lt=0.8, description="static share of the weight on the front axle"
    )
    driven_axle: Literal["front", "rear"] = Field(description="axle the powertrain drives")
    auxiliary_power_W: float = Field(ge=0, le=20000, description="12 V loads, cooling, HVAC")
    initial_soc: float | None = Field(
        default=None, gt=0.05, lt=0.95, description="battery SOC at reset (fuel cell vehicle)"
    )


class BodySection(_Section):
    drag_coefficient: float = Field(gt=0.1, le=1.5, description="aerodynamic drag coefficient")
    frontal_area_m2: float = Field(gt=0.5, le=12.0, description="frontal area")
    air_density_kg_m3: float = Field(gt=0.9, le=1.4, description="air density")
    sprung_mass_fraction: float = Field(gt=0.5, lt=1.0, description="sprung share of the mass")
    pitch_inertia_kgm2: float = Field(gt=100, le=200000, description="sprung-mass pitch inertia")


class SuspensionSection(_Section):
    front_stiffness_N_per_m: float = Field(gt=1e3, le=1e7, description="front axle wheel rate")
    rear_stiffness_N_per_m: float = Field(gt=1e3, le=1e7, description="rear axle wheel rate")
    front_damping_Ns_per_m: float = Field(gt=10, le=1e6, description="front axle damping")
    rear_damping_Ns_per_m: float = Field(gt=10, le=1e6, description="rear axle damping")
    anti_squat: float = Field(
        ge=0, le=1, description="share of the pitch moment under traction taken by linkage geometry"
    )
    anti_dive: float = Field(
        ge=0, le=1, description="share of the pitch moment under braking taken by linkage geometry"
    )


class TireSection(_Section):
    radius_m: float = Field(gt=0.15, le=0.8, description="dynamic rolling radius")
    rolling_resistance: float = Field(ge=0, le=0.05, description="rolling resistance coefficient")
    slip_stiffness_per_load: float = Field(
        gt=3, le=60, description="longitudinal slip stiffness / normal load (1/unit slip)"
    )
    relaxation_length_m: float = Field(
        gt=0.02, le=2.0, description="longitudinal relaxation length"
    )
    peak_friction: float = Field(gt=0.1, le=1.5, description="tyre-road friction coefficient")
    carcass_damping_Ns_per_m: float = Field(
        ge=0, le=1e5, description="longitudinal carcass damping per axle"
    )
    wheel_inertia_kgm2: float = Field(gt=0.1, le=50, description="inertia of one wheel with brake")


class RoadLoadSection(_Section):
    """Coast-down coefficients F = f0 + f1 v + f2 v^2; set, they replace aero + rolling.

    Published sets (certification test-car lists) have a negative linear term for some vehicles,
    so ``f1_N_per_mps`` may be negative; :class:`VehicleParams` then checks that F(v) stays
    non-negative from standstill to the vehicle's top speed (:func:`road_load_top_speed_mps`).
    ``f0_N`` and ``f2_N_per_mps2`` stay non-negative: the kernel applies f0 as a Coulomb force and
    f2 as drag on the airspeed (wind included).
    """

    f0_N: float | None = Field(default=None, ge=0, le=5000, description="coast-down constant term")
    f1_N_per_mps: float | None = Field(default=None, ge=-500, le=500, description="linear term")
    f2_N_per_mps2: float | None = Field(default=None, ge=0, le=20, description="quadratic term")

    @model_validator(mode="after")
    def _all_or_none(self) -> RoadLoadSection:
        given = [v is not None for v in (self.f0_N, self.f1_N_per_mps, self.f2_N_per_mps2)]
        if any(given) and not all(given):
            raise ValueError(
                "give all three coast-down coefficients f0_N, f1_N_per_mps, f2_N_per_mps2, or none"
            )
        return self

    @property
    def active(self) -> bool:
        return self.f0_N is not None

    @property
    def coefficients(self) -> tuple[float, float, float] | None:
        """(f0 N, f1 N/(m/s), f2 N/(m/s)²) when the set is given, else None."""
        f0, f1, f2 = self.f0_N, self.f1_N_per_mps, self.f2_N_per_mps2
        if f0 is None or f1 is None or f2 is None:  # all three or none (_all_or_none)
            return None
        return f0, f1, f2


class ReducerSection(_Section):
    ratio: float = Field(gt=1, le=40, description="final drive ratio, motor speed / wheel speed")
    efficiency: float = Field(gt=0.8, le=1.0, description="gear mesh + differential efficiency")
    input_inertia_kgm2: float = Field(ge=0, le=5, description="gear inertia at the motor shaft")


class DrivelineSection(_Section):
    shaft_stiffness_Nm_per_rad: float = Field(
        gt=500, le=1e6, description="torsional stiffness of both half-shafts at the wheel"
    )
    shaft_damping_Nms_per_rad: float = Field(ge=0, le=1e4, description="half-shaft damping")


class BrakeSection(_Section):
    max_pressure_Pa: float = Field(
        gt=1e6, le=3e7, description="master-cylinder pressure at full pedal"
    )
    torque_per_pressure_Nm_per_Pa: float = Field(
        gt=1e-5, le=1e-1, description="total wheel brake torque per master-cylinder pressure"
    )
    front_bias: float = Field(gt=0.3, lt=0.9, description="front share of friction brake torque")
    pressure_time_constant_s: float = Field(gt=0.005, le=1.0, description="hydraulic lag")


class EfficiencyMap(_Section):
    """Motor efficiency over normalised speed (of max speed) x torque (of peak torque)."""

    speed_fraction: list[float]
    torque_fraction: list[float]
    efficiency: list[list[float]] = Field(description="rows per speed, columns per torque")

    @model_validator(mode="after")
    def _shape(self) -> EfficiencyMap:
        _strictly_increasing("speed_fraction", self.speed_fraction)
        _strictly_increasing("torque_fraction", self.torque_fraction)
        for axis, vals in (
            ("speed_fraction", self.speed_fraction),
            ("torque_fraction", self.torque_fraction),
        ):
            if len(vals) < 2 or vals[0] != 0.0 or vals[-1] != 1.0:
                raise ValueError(f"{axis} must start at 0 and end at 1 with at least 2 points")
        if len(self.efficiency) != len(self.speed_fraction) or any(
            len(r) != len(self.torque_fraction) for r in self.efficiency
        ):
            raise ValueError(
                f"efficiency must be {len(self.speed_fraction)} rows x "
                f"{len(self.torque_fraction)} columns"
            )
        flat = [e for r in self.efficiency for e in r]
        if min(flat) < 0.85 or max(flat) > 0.98:
            raise ValueError("efficiency values must lie within 0.85..0.98 (paper section 3.3)")
        return self


class MotorSection(_Section):
    peak_power_W: float = Field(gt=1e3, le=1e6, description="peak mechanical power")
    peak_torque_Nm: float = Field(gt=10, le=5000, description="peak torque up to base speed")
    max_speed_rpm: float = Field(gt=1000, le=30000, description="maximum motor speed")
    time_constant_s: float = Field(gt=1e-4, le=0.5, description="torque response lag tau (eq. 6)")
    rotor_inertia_kgm2: float = Field(gt=1e-3, le=5, description="rotor inertia")
    regen_peak_torque_Nm: float = Field(gt=0, le=5000, description="peak generating torque")
    regen_peak_power_W: float = Field(gt=0, le=1e6, description="peak generating power")
    efficiency_map: EfficiencyMap


class FuelCellSection(_Section):
    cell_count: int = Field(gt=10, le=2000, description="cells in series")
    active_area_cm2: float = Field(gt=10, le=2000, description="active area per cell")
    max_power_W: float = Field(gt=1e3, le=1e6, description="rated net system output")
    open_circuit_voltage_V: float = Field(gt=0.8, le=1.23, description="cell open-circuit voltage")
    tafel_slope_V: float = Field(
        gt=0.005, le=0.2, description="activation loss A in A*asinh(j/2j0)"
    )
    exchange_current_density_A_per_cm2: float = Field(gt=1e-9, le=0.1, description="j0")
    area_specific_resistance_ohm_cm2: float = Field(gt=0.01, le=1.0, description="ohmic R (eq. 2)")
    limiting_current_density_A_per_cm2: float = Field(gt=0.5, le=5.0, description="j_lim")
    concentration_coefficient_V: float = Field(gt=0, le=0.3, description="B in -B*ln(1-j/j_lim)")
    idle_power_W: float = Field(ge=0, le=50000, description="minimum net output while running")
    time_constant_s: float = Field(gt=0.01, le=10, description="net power response lag")
    ramp_up_W_per_s: float = Field(gt=100, le=1e7, description="air-supply limited rise rate")
    ramp_down_W_per_s: float = Field(gt=100, le=1e8, description="fall rate")
    bop_base_W: float = Field(ge=0, le=20000, description="balance-of-plant constant load")
    bop_per_A_W: float = Field(ge=0, le=100, description="BoP load per stack ampere")
    bop_per_A2_W: float = Field(
        ge=0, le=1, description="BoP load per stack ampere squared (compressor)"
    )

    @overload
    def cell_voltage(self, j_A_per_cm2: float) -> float: ...
    @overload
    def cell_voltage(self, j_A_per_cm2: np.ndarray) -> np.ndarray: ...
    def cell_voltage(self, j_A_per_cm2: float | np.ndarray) -> float | np.ndarray:
        """Cell voltage U = U_oc - A asinh(j/2j0) - j R + B ln(1 - j/j_lim) (V); j in A/cm².

        Paper eq. 1-2 (open-circuit voltage minus cathode/activation and ohmic loss) extended with
        a concentration loss; valid for 0 <= j < j_lim.
        """
        j = j_A_per_cm2
        return (
            self.open_circuit_voltage_V
            - self.tafel_slope_V * np.arcsinh(j / (2 * self.exchange_current_density_A_per_cm2))
            - j * self.area_specific_resistance_ohm_cm2
            + self.concentration_coefficient_V
            * np.log1p(-j / self.limiting_current_density_A_per_cm2)
        )

    @overload
    def net_power(self, current_A: float) -> float: ...
    @overload
    def net_power(self, current_A: np.ndarray) -> np.ndarray: ...
    def net_power(self, current_A: float | np.ndarray) -> float | np.ndarray:
        """Net system power (W): stack power minus balance-of-plant load, at a stack current."""
        j = current_A / self.active_area_cm2
        gross = self.cell_count * self.cell_voltage(j) * current_A
        return gross - (
            self.bop_base_W + self.bop_per_A_W * current_A + self.bop_per_A2_W * current_A**2
        )

    def max_net_power_current_A(self) -> float:
        """Stack current where net power peaks: the end of the usable (rising) branch."""
        lo, hi = 0.0, self.limiting_current_density_A_per_cm2 * self.active_area_cm2 * 0.999
        for _ in range(200):  # golden-section search on a unimodal curve
            a = hi - (hi - lo) * 0.6180339887
            b = lo + (hi - lo) * 0.6180339887
            if self.net_power(a) < self.net_power(b):
                lo = a
            else:
                hi = b
        return 0.5 * (lo + hi)

    @model_validator(mode="after")
    def _reaches_rating(self) -> FuelCellSection:
        i_max = self.max_net_power_current_A()
        p_max = float(self.net_power(i_max))
        if p_max < self.max_power_W:
            raise ValueError(
                f"the polarization curve peaks at {p_max / 1e3:.1f} kW net, below max_power_W = "
                f"{self.max_power_W / 1e3:.1f} kW: raise cell_count/active_area_cm2 or lower "
                "max_power_W"
            )
        if self.idle_power_W >= self.max_power_W:
            raise ValueError("idle_power_W must be below max_power_W")
        return self


class RCPair(_Section):
    r_ohm: float = Field(gt=0, le=10, description="pack resistance of the RC pair")
    c_F: float = Field(gt=0, le=1e7, description="pack capacitance of the RC pair")


class BatterySection(_Section):
    capacity_Ah: float = Field(gt=0.5, le=1000, description="capacity")
    cells_series: int = Field(gt=1, le=400, description="cells in series")
    r0_ohm: float = Field(gt=0, le=5, description="pack ohmic resistance R (eq. 3)")
    rc_pairs: list[RCPair] = Field(max_length=3, description="0..3 RC pairs (eq. 3-4)")
    ocv_soc: list[float] = Field(min_length=2, description="SOC points of the OCV table")
    ocv_V_per_cell: list[float] = Field(min_length=2, description="cell OCV at those SOC points")
    max_discharge_power_W: float = Field(gt=500, le=1e6, description="discharge power limit")
    max_charge_power_W: float = Field(gt=500, le=1e6, description="charge power limit")
    max_current_A: float = Field(gt=1, le=5000, description="current limit either way")
    soc_min: float = Field(gt=0, lt=0.5, description="SOC below which discharge is derated to 0")
    soc_max: float = Field(gt=0.5, lt=1, description="SOC above which charge is derated to 0")

    @model_validator(mode="after")
    def _table(self) -> BatterySection:
        if len(self.ocv_soc) != len(self.ocv_V_per_cell):
            raise ValueError(
                f"ocv_soc has {len(self.ocv_soc)} points but ocv_V_per_cell has "
                f"{len(self.ocv_V_per_cell)}"
            )
        _strictly_increasing("ocv_soc", self.ocv_soc)
        if self.ocv_soc[0] != 0.0 or self.ocv_soc[-1] != 1.0:
            raise ValueError("ocv_soc must run from 0 to 1")
        if any(b < a for a, b in itertools.pairwise(self.ocv_V_per_cell)):
            raise ValueError("ocv_V_per_cell must not decrease with SOC")
        if min(self.ocv_V_per_cell) < 1.0 or max(self.ocv_V_per_cell) > 5.0:
            raise ValueError("ocv_V_per_cell must lie within 1..5 V")
        return self


class DCDCSection(_Section):
    rated_power_W: float = Field(gt=1e3, le=1e6, description="rated input power")
    max_input_current_A: float = Field(gt=1, le=5000, description="fuel-cell side current limit")
    efficiency_load_fraction: list[float] = Field(min_length=2, description="load / rated power")
    efficiency: list[float] = Field(min_length=2, description="efficiency at those loads (eq. 7)")

    @model_validator(mode="after")
    def _table(self) -> DCDCSection:
        if len(self.efficiency_load_fraction) != len(self.efficiency):
            raise ValueError("efficiency_load_fraction and efficiency must have the same length")
        _strictly_increasing("efficiency_load_fraction", self.efficiency_load_fraction)
        if self.efficiency_load_fraction[0] != 0.0 or self.efficiency_load_fraction[-1] < 1.0:
            raise ValueError("efficiency_load_fraction must start at 0 and reach at least 1")
        if min(self.efficiency) <= 0.5 or max(self.efficiency) > 1.0:
            raise ValueError("efficiency values must lie within 0.5..1")
        return self


class VCUSection(_Section):
    pedal_progression: float = Field(
        gt=0.3, le=3, description="torque request = T_max(n) * pedal^p"
    )
    torque_rate_limit_Nm_per_s: float = Field(
        gt=10, le=1e6, description="motor torque request rate limit"
    )
    antijerk_time_constant_s: float = Field(
        ge=0, le=1, description="anti-jerk low-pass time constant"
    )
    active_damping_gain_Nms_per_rad: float = Field(
        ge=0, le=50, description="torque reduction per motor-side shaft twist rate"
    )
    coast_regen_torque_Nm: float = Field(
        ge=0, le=1000, description="motor regen torque with no pedal"
    )
    coast_regen_full_speed_kph: float = Field(
        gt=1, le=100, description="speed where coast regen is full"
    )
    regen_min_speed_kph: float = Field(ge=0, le=30, description="regen fades out below this speed")
    creep_torque_Nm: float = Field(ge=0, le=200, description="motor creep torque at standstill")
    creep_speed_kph: float = Field(gt=0.5, le=20, description="creep fades out at this speed")
    soc_target: float = Field(gt=0.2, lt=0.9, description="energy management SOC target")
    soc_gain: float = Field(
        ge=0, le=20, description="fuel-cell extra power per SOC error, x max power"
    )
    max_speed_kph: float = Field(gt=10, le=400, description="top-speed limiter")


# ---- conventional powertrain: engine, torque converter, automatic transmission ---------------
MAX_GEARS = 10


def _same_length(names: tuple[str, ...], lists: tuple[list[Any], ...]) -> None:
    n = len(lists[0])
    for name, values in zip(names[1:], lists[1:], strict=True):
        if len(values) != n:
            raise ValueError(f"{name} has {len(values)} points but {names[0]} has {n}")


class EngineSection(_Section):
    """Spark-ignition engine: full-load curve, throttle-to-load model, friction, fuel map.

    Full load (brake torque at wide-open throttle) at speed n, angular speed ω:
    ``T_full(n) = min(peak_torque_Nm · full_load_torque_shape(n), peak_power_W / ω)``, the shape
    interpolated linearly over ``speed_rpm`` (flat beyond its ends) with its largest value 1.
    Each number is stored once: the shape carries only how the torque varies with speed, the two
    ratings set its level. The physical reason for the two limits: at low and middle speeds
    full-load torque is the mean effective pressure the cylinders reach (air charge per stroke,
    knock and, turbocharged, boost) times displacement, so it scales as a whole with
    ``peak_torque_Nm`` (a larger or boosted engine of the same family); at high speed the air
    the intake and valves can pass per second limits the fuel burnt per second, so the output
    cannot exceed a power, ``peak_power_W``, whatever the torque rating. For the cited curve of
    a preset the two meet at the rated point (the cap touches the curve there and cuts nothing);
    raising ``peak_torque_Nm`` alone makes a torquier engine whose top end stays power limited,
    lowering ``peak_power_W`` flattens the top end, and raising it above the shape's own power
    changes nothing (the shape bounds the curve). The BSFC map stays in absolute brake torque
    (its last column holds beyond it).

    Throttle-to-load model (torque based): the pedal asks for an air charge (load, fraction of
    full load) from the load that just overcomes friction and accessories (pedal released: no
    brake torque) up to full load, progressing as ``pedal ** pedal_progression``; the idle
    controller adds air below idle speed; the intake manifold fills toward it with the time constant
    ``manifold_time_constant_s`` at ``manifold_reference_speed_rpm`` (it scales with 1 / engine
    speed: a fixed number of intake strokes); an optional turbocharger supplies the top
    ``turbo_boost_share`` of full load through the further lag ``turbo_time_constant_s``.
    Indicated torque = load x (full-load torque + friction torque) at that speed; brake torque =
    indicated - friction/pumping - accessories, so a closed throttle with fuel cut gives the
    motoring (engine-braking) torque ``friction_torque_Nm``.
    """

    speed_rpm: list[float] = Field(min_length=2, description="speed points of the engine curves")
    full_load_torque_shape: list[float] = Field(
        min_length=2,
        description="full-load brake torque at those speeds / peak_torque_Nm (largest value 1)",
    )
    peak_torque_Nm: float = Field(
        gt=10, le=3000, description="peak full-load brake torque (scales the full-load shape)"
    )
    peak_power_W: float = Field(
        gt=5e3, le=2e6, description="rated power: full-load torque is at most this / speed"
    )
    friction_torque_Nm: list[float] = Field(
        min_length=2, description="friction + pumping (motoring) torque at closed throttle"
    )
    inertia_kgm2: float = Field(
        gt=0.02, le=5, description="crank, flywheel/flexplate and converter impeller inertia"
    )
    pedal_progression: float = Field(
        gt=0.3, le=3, description="share of the torque range the pedal asks for = pedal^p"
    )
    manifold_time_constant_s: float = Field(
        gt=0.005, le=1.0, description="intake-manifold filling lag at the reference speed"
    )
    manifold_reference_speed_rpm: float = Field(
        gt=500, le=10000, description="speed at which the manifold lag is quoted"
    )
    turbo_time_constant_s: float = Field(
        default=0.0, ge=0, le=5, description="turbocharger lag (0: naturally aspirated)"
    )
    turbo_boost_share: float = Field(
        default=0.0, ge=0, lt=1, description="share of full load that needs boost"
    )
    idle_speed_rpm: float = Field(gt=300, le=1500, description="idle speed target")
    idle_kp_per_rpm: float = Field(ge=0, le=0.01, description="idle PI: load per rpm of error")
    idle_ki_per_rpm_s: float = Field(
        ge=0, le=0.1, description="idle PI: load per rpm·s of integrated error"
    )
    idle_active_band_rpm: float = Field(
        gt=0, le=2000, description="the idle controller integrates below idle + this band"
    )
    accessory_efficiency: float = Field(
        gt=0.2, le=1.0, description="alternator + belt efficiency for the auxiliary load"
    )
    bsfc_speed_rpm: list[float] = Field(min_length=2, description="speed points of the BSFC map")
    bsfc_torque_Nm: list[float] = Field(min_length=2, description="brake torque points")
    bsfc_g_per_kWh: list[list[float]] = Field(
        description="brake specific fuel consumption, rows per speed, columns per torque"
    )
    fuel_lhv_J_per_kg: float = Field(gt=1e7, le=1.3e8, description="fuel lower heating value")
    fuel_density_kg_per_L: float = Field(gt=0.5, le=1.0, description="fuel density")
    rev_limit_rpm: float = Field(gt=2000, le=12000, description="rev limiter: fuel cut from here")
    rev_limit_band_rpm: float = Field(
        gt=1, le=1000, description="fuel falls from full to none over this band below the limit"
    )
    overrun_cut_rpm: float = Field(
        gt=500, le=6000, description="fuel cut on overrun (pedal released) above this speed"
    )
    overrun_resume_rpm: float = Field(
        gt=300, le=6000, description="fuel returns below this speed (or with the pedal)"
    )
    governor_speed_kph: float = Field(gt=10, le=400, description="vehicle top-speed governor")

    @model_validator(mode="after")
    def _tables(self) -> EngineSection:
        _same_length(
            ("speed_rpm", "full_load_torque_shape", "friction_torque_Nm"),
            (self.speed_rpm, self.full_load_torque_shape, self.friction_torque_Nm),
        )
        _strictly_increasing("speed_rpm", self.speed_rpm)
        _strictly_increasing("bsfc_speed_rpm", self.bsfc_speed_rpm)
        _strictly_increasing("bsfc_torque_Nm", self.bsfc_torque_Nm)
        if min(self.full_load_torque_shape) <= 0 or max(self.full_load_torque_shape) != 1.0:
            raise ValueError(
                "full_load_torque_shape must be positive with its largest value 1.0 "
                f"(peak_torque_Nm sets the level), got largest {max(self.full_load_torque_shape)}"
            )
        if min(self.friction_torque_Nm) < 0:
            raise ValueError("friction_torque_Nm must be >= 0")
        if self.bsfc_torque_Nm[0] <= 0:
            raise ValueError("bsfc_torque_Nm must start above 0 N·m (fuel at lower load follows "
                             "the Willans line to zero at zero indicated torque)")  # fmt: skip
        if len(self.bsfc_g_per_kWh) != len(self.bsfc_speed_rpm) or any(
            len(r) != len(self.bsfc_torque_Nm) for r in self.bsfc_g_per_kWh
        ):
            raise ValueError(
                f"bsfc_g_per_kWh must be {len(self.bsfc_speed_rpm)} rows x "
                f"{len(self.bsfc_torque_Nm)} columns"
            )
        flat = [b for r in self.bsfc_g_per_kWh for b in r]
        lhv_bsfc = 3.6e9 / self.fuel_lhv_J_per_kg  # g/kWh at 100 % efficiency
        if min(flat) <= lhv_bsfc / 0.5 or max(flat) > 2000:
            raise ValueError(
                f"bsfc_g_per_kWh must lie within ({lhv_bsfc / 0.5:.0f}, 2000] g/kWh "
                "(brake efficiency below 50 %)"
            )
        if self.overrun_resume_rpm >= self.overrun_cut_rpm:
            raise ValueError("overrun_resume_rpm must be below overrun_cut_rpm")
        if not self.idle_speed_rpm < self.overrun_resume_rpm:
            raise ValueError("idle_speed_rpm must be below overrun_resume_rpm")
        if self.rev_limit_rpm > self.speed_rpm[-1] * 1.2:
            raise ValueError("speed_rpm must reach at least rev_limit_rpm / 1.2")
        return self

    def full_load_torque_Nm(self, speed_rpm: float | np.ndarray) -> np.ndarray:
        """Full-load brake torque (N·m) at engine speed(s) in rpm:
        min(peak_torque_Nm · shape(n), peak_power_W / ω), 0 rpm giving the shape's torque."""
        n = np.asarray(speed_rpm, float)
        by_shape = self.peak_torque_Nm * np.interp(n, self.speed_rpm, self.full_load_torque_shape)
        w = np.abs(n) * (math.pi / 30.0)
        with np.errstate(divide="ignore"):
            cap = np.where(w > 0.0, self.peak_power_W / np.where(w > 0.0, w, 1.0), np.inf)
        return np.asarray(np.minimum(by_shape, cap))

    def full_load_power_W(self, speed_rpm: float | np.ndarray) -> np.ndarray:
        """Full-load brake power (W) at engine speed(s) in rpm."""
        n = np.asarray(speed_rpm, float)
        return np.asarray(self.full_load_torque_Nm(n) * n * (math.pi / 30.0))


class TorqueConverterSection(_Section):
    """Three-element converter: K factor and torque ratio over speed ratio, lock-up clutch.

    Pump torque (n_pump / K(SR))^2 (n in rpm), turbine torque TR(SR) x pump torque, for speed
    ratio SR = n_turbine / n_pump < 1; the capacity falls to zero at SR = 1; when the turbine
    overruns the pump, the same capacity law acts with the roles of pump and turbine swapped
    (torque ratio 1). The lock-up clutch engages in gears from ``lockup_min_gear`` above
    ``lockup_engage_kph`` (released below ``lockup_release_kph`` or with the pedal beyond
    ``lockup_release_pedal``), ramping its capacity up over ``lockup_engage_time_s``; per gear it
    locks fully (``lockup_slip_rpm`` 0) or holds that slip with a proportional controller.
    """

    speed_ratio: list[float] = Field(min_length=2, description="speed ratio points, 0 to < 1")
    capacity_factor_rpm_per_sqrtNm: list[float] = Field(
        min_length=2, description="K = pump speed / sqrt(pump torque) at those speed ratios"
    )
    torque_ratio: list[float] = Field(min_length=2, description="turbine / pump torque")
    turbine_inertia_kgm2: float = Field(
        gt=0.005, le=2, description="turbine + transmission input inertia"
    )
    lockup_min_gear: int = Field(ge=1, le=MAX_GEARS, description="lowest gear with lock-up")
    lockup_engage_kph: float = Field(ge=0, le=250, description="lock-up engages above this speed")
    lockup_release_kph: float = Field(ge=0, le=250, description="and releases below this speed")
    lockup_release_pedal: float = Field(
        gt=0, le=1.01, description="lock-up opens with the pedal beyond this (kickdown)"
    )
    lockup_engage_time_s: float = Field(
        gt=0.01, le=5, description="capacity ramp from open to full"
    )
    lockup_capacity_Nm: float = Field(gt=10, le=3000, description="full lock-up clutch capacity")
    lockup_slip_gain_Nm_per_rpm: float = Field(
        gt=0, le=100, description="slip controller: capacity per rpm of slip error"
    )
    lockup_slip_rpm: list[float] = Field(
        min_length=1, description="per gear: 0 = full lock, > 0 = controlled slip target"
    )

    @model_validator(mode="after")
    def _tables(self) -> TorqueConverterSection:
        _same_length(
            ("speed_ratio", "capacity_factor_rpm_per_sqrtNm", "torque_ratio"),
            (self.speed_ratio, self.capacity_factor_rpm_per_sqrtNm, self.torque_ratio),
        )
        _strictly_increasing("speed_ratio", self.speed_ratio)
        if self.speed_ratio[0] != 0.0 or self.speed_ratio[-1] >= 1.0:
            raise ValueError("speed_ratio must start at 0 and end below 1 (K is infinite at 1)")
        if min(self.capacity_factor_rpm_per_sqrtNm) <= 0:
            raise ValueError("capacity_factor_rpm_per_sqrtNm must be positive")
        if any(b < a for a, b in itertools.pairwise(self.capacity_factor_rpm_per_sqrtNm)):
            raise ValueError("capacity_factor_rpm_per_sqrtNm must not decrease with speed ratio")
        if min(self.torque_ratio) < 1.0 or max(self.torque_ratio) > 4.0:
            raise ValueError("torque_ratio must lie within 1..4")
        if any(b > a for a, b in itertools.pairwise(self.torque_ratio)):
            raise ValueError("torque_ratio must not increase with speed ratio")
        if self.lockup_release_kph > self.lockup_engage_kph:
            raise ValueError("lockup_release_kph must not exceed lockup_engage_kph")
        if min(self.lockup_slip_rpm) < 0 or max(self.lockup_slip_rpm) > 500:
            raise ValueError("lockup_slip_rpm values must lie within 0..500 rpm")
        return self


class ShiftSchedule(_Section):
    """Shift lines over pedal: row k of ``up_kph`` is the (k+1)->(k+2) upshift speed at each
    pedal point, row k of ``down_kph`` the (k+2)->(k+1) downshift speed; a down line must lie
    below its up line everywhere (hysteresis). Kickdown: with the pedal at or beyond
    ``kickdown_pedal`` the transmission drops to the lowest gear whose engine speed stays at or
    below ``kickdown_max_rpm``."""

    pedal: list[float] = Field(min_length=2, description="pedal points of the shift lines, 0..1")
    up_kph: list[list[float]] = Field(description="upshift lines, one row per upshift")
    down_kph: list[list[float]] = Field(description="downshift lines, one row per downshift")
    kickdown_pedal: float = Field(gt=0.5, le=1.0, description="pedal that triggers kickdown")
    kickdown_max_rpm: float = Field(
        gt=1000, le=12000, description="highest engine speed a kickdown may land on"
    )

    @field_validator("pedal")
    @classmethod
    def _pedal_axis(cls, v: list[float]) -> list[float]:
        _strictly_increasing("pedal", v)
        if v[0] != 0.0 or v[-1] != 1.0:
            raise ValueError("pedal must run from 0 to 1")
        return v

    @field_validator("up_kph")
    @classmethod
    def _up_rows(cls, v: list[list[float]], info: ValidationInfo) -> list[list[float]]:
        n = len(info.data.get("pedal") or [])
        if n and any(len(r) != n for r in v):
            raise ValueError(f"every up line needs one speed per pedal point ({n})")
        return v

    @field_validator("down_kph")
    @classmethod
    def _down_rows(cls, v: list[list[float]], info: ValidationInfo) -> list[list[float]]:
        pedal = info.data.get("pedal") or []
        up = info.data.get("up_kph")
        if pedal and any(len(r) != len(pedal) for r in v):
            raise ValueError(f"every down line needs one speed per pedal point ({len(pedal)})")
        if up is None:
            return v
        if len(v) != len(up):
            raise ValueError(f"{len(v)} down lines for {len(up)} up lines")
        for k, (up_row, down_row) in enumerate(zip(up, v, strict=True)):
            for j, (u, d) in enumerate(zip(up_row, down_row, strict=True)):
                if d >= u:
                    raise ValueError(
                        f"the {k + 2}-{k + 1} down line crosses the {k + 1}-{k + 2} up line at "
                        f"pedal {pedal[j]:g} ({d:g} km/h >= {u:g} km/h): a down line must lie "
                        "below its up line"
                    )
        return v


class TransmissionSection(_Section):
    """Planetary automatic: gear ratios with their efficiency, final drive, shift schedule and
    clutch-to-clutch shift dynamics.

    A shift starts with the oncoming clutch's fill (``fill_time_s``, no torque change). Upshift
    under power: torque phase (``torque_phase_s``: the oncoming clutch takes over the turbine
    torque, output torque drops to the new gear's), then inertia phase (the offgoing clutch is
    open; the oncoming clutch pulls the turbine down to the new synchronous speed in about
    ``inertia_phase_s`` while the engine torque is cut by ``torque_reduction``), ending when the
    oncoming clutch locks. Downshift: inertia phase first (the offgoing clutch slips and lets
    the turbine speed up, or the oncoming clutch pulls it up when coasting), then the torque
    phase hands the torque to the locked oncoming clutch while the engine torque cut fades out.
    """

    gear_ratios: list[float] = Field(
        min_length=1, max_length=MAX_GEARS, description="input / output speed, 1st gear first"
    )
    gear_efficiency: list[float] = Field(min_length=1, description="mesh + pump loss per gear")
    final_drive_ratio: float = Field(gt=1, le=8, description="final drive (differential) ratio")
    final_drive_efficiency: float = Field(gt=0.8, le=1.0, description="final drive + diff")
    output_inertia_kgm2: float = Field(
        gt=0, le=2, description="output shaft + final drive inertia at the transmission output"
    )
    fill_time_s: float = Field(ge=0, le=0.5, description="oncoming clutch fill before the shift")
    torque_phase_s: float = Field(gt=0.01, le=1.0, description="torque hand-over time")
    inertia_phase_s: float = Field(gt=0.05, le=2.0, description="target speed-change time")
    torque_reduction: float = Field(
        ge=0,
        lt=1,
        description="engine torque cut through an upshift's inertia phase (and fading out "
        "over a downshift's torque phase)",
    )
    shift_schedule: ShiftSchedule

    @field_validator("gear_ratios")
    @classmethod
    def _decreasing(cls, v: list[float]) -> list[float]:
        if any(b >= a for a, b in itertools.pairwise(v)):
            raise ValueError(f"gear_ratios must be strictly decreasing (1st gear first), got {v}")
        if min(v) <= 0.2 or max(v) > 10:
            raise ValueError("gear_ratios must lie within (0.2, 10]")
        return v

    @model_validator(mode="after")
    def _shape(self) -> TransmissionSection:
        n = len(self.gear_ratios)
        if len(self.gear_efficiency) != n:
            raise ValueError(f"gear_efficiency needs one value per gear ({n})")
        if min(self.gear_efficiency) <= 0.8 or max(self.gear_efficiency) > 1.0:
            raise ValueError("gear_efficiency values must lie within (0.8, 1]")
        if len(self.shift_schedule.up_kph) != n - 1:
            raise ValueError(
                f"shift_schedule needs {n - 1} up and down lines for {n} gears, "
                f"got {len(self.shift_schedule.up_kph)}"
            )
        return self


class ReferenceSection(_Section):
    """Published performance figures of the vehicle a preset models, for plausibility checks."""

    time_0_100_s: float | None = Field(
        default=None, gt=1, le=60, description="published 0-100 km/h"
    )
    top_speed_kph: float | None = Field(
        default=None, gt=30, le=400, description="published top speed"
    )
    source: str = Field(default="", description="where the figures were published")


POWERTRAINS = ("fcv", "conventional")
FCV_SECTIONS = ("reducer", "motor", "fuel_cell", "battery", "dcdc", "vcu")
CONVENTIONAL_SECTIONS = ("engine", "torque_converter", "transmission")

_S = TypeVar("_S", bound=_Section)


def _require(section: _S | None, name: str, powertrain: str, needed_by: str) -> _S:
    """``section`` when present, else a :class:`ParameterError` naming it and the powertrain."""
    if section is None:
        raise ParameterError(
            name,
            f"not present: the section belongs to powertrain {needed_by!r}, "
            f"this vehicle's powertrain is {powertrain!r}",
        )
    return section


class VehicleParams(_Section):
    """The whole vehicle. ``name`` and ``description`` are labels; the rest is physics.

    ``powertrain`` picks the drive: ``"fcv"`` (fuel cell + battery + motor; needs the sections
    reducer, motor, fuel_cell, battery, dcdc and vcu) or ``"conventional"`` (engine, torque
    converter, automatic transmission; needs the sections engine, torque_converter and
    transmission). The chassis sections (vehicle, body, suspension, tire, road_load,
    driveline, brakes) are shared.

    The powertrain sections are Optional fields; code for one powertrain reads them through
    the typed properties ``fcv_reducer``, ``fcv_motor``, ``fcv_fuel_cell``, ``fcv_battery``,
    ``fcv_dcdc``, ``fcv_vcu`` and ``conv_engine``, ``conv_torque_converter``,
    ``conv_transmission``, which return the section or raise :class:`ParameterError` when the
    vehicle's powertrain does not have it.
    """

    name: str
    description: str = ""
    powertrain: Literal["fcv", "conventional"] = "fcv"
    vehicle: VehicleSection
    body: BodySection
    suspension: SuspensionSection
    tire: TireSection
    road_load: RoadLoadSection = RoadLoadSection()
    reducer: ReducerSection | None = None
    driveline: DrivelineSection
    brakes: BrakeSection
    motor: MotorSection | None = None
    fuel_cell: FuelCellSection | None = None
    battery: BatterySection | None = None
    dcdc: DCDCSection | None = None
    vcu: VCUSection | None = None
    engine: EngineSection | None = None
    torque_converter: TorqueConverterSection | None = None
    transmission: TransmissionSection | None = None
    reference: ReferenceSection = ReferenceSection()

    # ---- typed access to the powertrain sections (the fields are Optional) ------------------
    # The validators guarantee that a vehicle has every section of its own powertrain; these
    # return it, or raise ParameterError for a section of the other powertrain.

    @property
    def fcv_reducer(self) -> ReducerSection:
        """The fuel cell vehicle's ``reducer`` section."""
        return _require(self.reducer, "reducer", self.powertrain, "fcv")

    @property
    def fcv_motor(self) -> MotorSection:
        """The fuel cell vehicle's ``motor`` section."""
        return _require(self.motor, "motor", self.powertrain, "fcv")

    @property
    def fcv_fuel_cell(self) -> FuelCellSection:
        """The fuel cell vehicle's ``fuel_cell`` section."""
        return _require(self.fuel_cell, "fuel_cell", self.powertrain, "fcv")

    @property
    def fcv_battery(self) -> BatterySection:
        """The fuel cell vehicle's ``battery`` section."""
        return _require(self.battery, "battery", self.powertrain, "fcv")

    @property
    def fcv_dcdc(self) -> DCDCSection:
        """The fuel cell vehicle's ``dcdc`` section."""
        return _require(self.dcdc, "dcdc", self.powertrain, "fcv")

    @property
    def fcv_vcu(self) -> VCUSection:
        """The fuel cell vehicle's ``vcu`` section."""
        return _require(self.vcu, "vcu", self.powertrain, "fcv")

    @property
    def conv_engine(self) -> EngineSection:
        """The conventional vehicle's ``engine`` section."""
        return _require(self.engine, "engine", self.powertrain, "conventional")

    @property
    def conv_torque_converter(self) -> TorqueConverterSection:
        """The conventional vehicle's ``torque_converter`` section."""
        return _require(self.torque_converter, "torque_converter", self.powertrain, "conventional")

    @property
    def conv_transmission(self) -> TransmissionSection:
        """The conventional vehicle's ``transmission`` section."""
        return _require(self.transmission, "transmission", self.powertrain, "conventional")

    @model_validator(mode="after")
    def _consistent(self) -> VehicleParams:
        if self.powertrain == "conventional":
            return self._conventional_consistent()
        for section in FCV_SECTIONS:
            if getattr(self, section) is None:
                raise ParameterError(section, "required for powertrain 'fcv'")
        if self.vehicle.initial_soc is None:
            raise ParameterError("vehicle.initial_soc", "required for powertrain 'fcv'")
        motor = self.fcv_motor
        base_rpm = motor.peak_power_W / motor.peak_torque_Nm * 60 / (2 * math.pi)
        if base_rpm >= motor.max_speed_rpm:
            raise ValueError(
                f"motor base speed peak_power_W/peak_torque_Nm = {base_rpm:.0f} rpm must be below "
                f"max_speed_rpm = {motor.max_speed_rpm:.0f}"
            )
        return self

    def _conventional_consistent(self) -> VehicleParams:
        for section in CONVENTIONAL_SECTIONS:
            if getattr(self, section) is None:
                raise ParameterError(section, "required for powertrain 'conventional'")
        tr, tc = self.conv_transmission, self.conv_torque_converter
        n = len(tr.gear_ratios)
        if len(tc.lockup_slip_rpm) != n:
            raise ParameterError(
                "torque_converter.lockup_slip_rpm", f"needs one value per gear ({n})"
            )
        if tc.lockup_min_gear > n:
            raise ParameterError("torque_converter.lockup_min_gear", f"must be at most {n}")
        if tr.shift_schedule.kickdown_max_rpm > self.conv_engine.rev_limit_rpm:
            raise ParameterError(
                "transmission.shift_schedule.kickdown_max_rpm",
                "must not exceed engine.rev_limit_rpm",
            )
        return self

    @model_validator(mode="after")
    def _road_load_positive(self) -> VehicleParams:
        given = self.road_load.coefficients
        if given is None:
            return self
        f0, f1, f2 = (float(c) for c in given)
        v_top = road_load_top_speed_mps(self)
        v_neg = road_load_negative_from_mps(f0, f1, f2, v_top)
        if v_neg is None:
            return self
        v_min = min(max(-f1 / (2 * f2), 0.0), v_top) if f2 > 0 else v_top
        f_min = f0 + f1 * v_min + f2 * v_min**2
        raise ValidationError.from_exception_data(
            type(self).__name__,
            [
                InitErrorDetails(
                    type=PydanticCustomError(
                        "road_load_negative",
                        "road load F(v) = f0_N + f1_N_per_mps·v + f2_N_per_mps2·v² with "
                        "({f0}, {f1}, {f2}) turns negative at {v_neg_kph} km/h, below the top "
                        "speed {v_top_kph} km/h (F = {f_min} N at {v_min_kph} km/h): the "
                        "coast-down would push the car",
                        {
                            "f0": f0,
                            "f1": f1,
                            "f2": f2,
                            "v_neg_kph": f"{v_neg * 3.6:.1f}",
                            "v_top_kph": f"{v_top * 3.6:.1f}",
                            "f_min": f"{f_min:.1f}",
                            "v_min_kph": f"{v_min * 3.6:.1f}",
                        },
                    ),
                    loc=("road_load", "f1_N_per_mps"),
                    input=f1,
                )
            ],
        )


def road_load_top_speed_mps(params: VehicleParams) -> float:
    """The top speed (m/s) up to which coast-down coefficients must give a non-negative road load.

    Fuel cell vehicle: the higher of the VCU's top-speed limiter ``vcu.max_speed_kph`` and the
    motor's maximum speed at the wheel, ``motor.max_speed_rpm`` through ``reducer.ratio`` on
    ``tire.radius_m``: the limiter only withdraws drive torque, so downhill the car rolls on
    past it up to the speed the motor is built for.

    Conventional vehicle: the higher of the governor ``engine.governor_speed_kph`` and the speed
    at which the engine reaches ``engine.rev_limit_rpm`` in top gear (``transmission.
    gear_ratios[-1]`` x ``transmission.final_drive_ratio`` on ``tire.radius_m``), for the same
    reason: governor and rev limiter only cut the fuel, so downhill the car rolls on past the
    governed speed, dragging the engine in top gear, up to where the engine is at its limit.
    """
    if params.powertrain == "conventional":
        eng, tr = params.conv_engine, params.conv_transmission
        governor = eng.governor_speed_kph / 3.6
        overall = tr.gear_ratios[-1] * tr.final_drive_ratio
        rev_limit = eng.rev_limit_rpm * math.pi / 30 / overall * params.tire.radius_m
        return max(governor, rev_limit)
    limiter = params.fcv_vcu.max_speed_kph / 3.6
    motor = params.fcv_motor.max_speed_rpm * 2 * math.pi / 60 / params.fcv_reducer.ratio
    return max(limiter, motor * params.tire.radius_m)


def road_load_negative_from_mps(f0: float, f1: float, f2: float, v_top: float) -> float | None:
    """The lowest speed in [0, v_top] (m/s) above which F(v) = f0 + f1 v + f2 v² is negative.

    ``None`` when F stays >= 0 over the whole range (touching zero is allowed: f0 = 0 is a car
    without a constant term, as before).
    """
    if f0 < 0:
        return 0.0
    roots: list[float] = []
    if f2 == 0.0:
        if f1 != 0.0:
            roots.append(-f0 / f1)
    else:
        disc = f1 * f1 - 4 * f2 * f0
        if disc > 0:
            q = -0.5 * (f1 + math.copysign(math.sqrt(disc), f1))  # stable for either sign of f1
            roots += [q / f2] + ([f0 / q] if q != 0.0 else [])
    for r in sorted(r for r in roots if 0.0 <= r < v_top):
        probe = r + 1e-6 * max(v_top, 1.0)
        if f0 + f1 * probe + f2 * probe * probe < 0:
            return r
    return None


# ---------------------------------------------------------------------------------------------
# Loading, overriding, describing


def list_presets() -> list[str]:
    """Names of the shipped presets (``sim_core/presets/*.toml``)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def _validation_error(exc: ValidationError, source: str | None) -> ParameterError:
    """The first error of a failed validation as a :class:`ParameterError` naming its path."""
    err = exc.errors()[0]
    path = ".".join(str(p) for p in err["loc"])
    msg = err["msg"].removeprefix("Value error, ")
    inner = (err.get("ctx") or {}).get("error")
    if isinstance(inner, ParameterError):  # a cross-section rule names its own path
        return ParameterError(f"{path}.{inner.path}" if path else inner.path, inner.message)
    if source is not None and err["type"] == "extra_forbidden":
        msg = f"unknown parameter in {source}" + _suggest(path)
    elif source is not None and err["type"] == "missing":
        msg = f"required parameter missing in {source}"
    elif source is None:
        ctx = err.get("ctx") or {}
        bounds = {k: ctx[k] for k in ("gt", "ge", "lt", "le") if k in ctx}
        if bounds and path in PARAMETER_PATHS:
            msg += f" (allowed: {_range_text(PARAMETER_PATHS[path])})"
    return ParameterError(path, msg)


def _from_mapping(data: dict[str, Any], source: str) -> VehicleParams:
    try:
        return VehicleParams.model_validate(data)
    except ValidationError as exc:
        raise _validation_error(exc, source) from None


def load_vehicle(name_or_path: str | Path) -> VehicleParams:
    """A preset by name (``fcv_midsize``) or a TOML file by path, validated."""
    p = Path(name_or_path)
    if p.suffix != ".toml" or not p.exists():
        candidate = PRESET_DIR / f"{name_or_path}.toml"
        if candidate.exists():
            p = candidate
        elif p.suffix == ".toml":
            raise ParameterError("vehicle", f"no such file {str(name_or_path)!r}")
        else:
            raise ParameterError(
                "vehicle",
                f"unknown preset {str(name_or_path)!r}; available: {', '.join(list_presets())}",
            )
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ParameterError("vehicle", f"cannot read {p}: {exc}") from None
    data.setdefault("name", p.stem)
    return _from_mapping(data, p.name)


def _leaf_paths(model: type[BaseModel], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, field in model.model_fields.items():
        path = f"{prefix}{name}"
        section = _section_type(field.annotation)
        if section is not None:
            out.update(_leaf_paths(section, path + "."))
        else:
            out[path] = field
    return out


def _section_type(ann: Any) -> type[BaseModel] | None:
    """The section model of an annotation (``Section`` or ``Section | None``), else None."""
    cands = get_args(ann) if get_origin(ann) in (Union, UnionType) else (ann,)
    for cand in cands:
        if isinstance(cand, type) and issubclass(cand, BaseModel):
            return cand
    return None


PARAMETER_PATHS: dict[str, Any] = _leaf_paths(VehicleParams)


def _suggest(path: str) -> str:
    near = difflib.get_close_matches(path, list(PARAMETER_PATHS), n=1, cutoff=0.5)
    return f"; did you mean {near[0]!r}?" if near else ""


def parse_value(text: str) -> Any:
    """A ``--set`` value: JSON (numbers, lists, true/false/null) or else the plain string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def apply_overrides(params: VehicleParams, overrides: dict[str, Any]) -> VehicleParams:
    """A new, validated parameter set with the dotted-path ``overrides`` applied.

    Raises :class:`ParameterError` naming the path: unknown (with the nearest valid path),
    out of range (with the allowed range), or making a table mis-shaped.
    """
    data = params.model_dump()
    for path, value in overrides.items():
        if path not in PARAMETER_PATHS:
            raise ParameterError(path, "unknown parameter path" + _suggest(path))
        if isinstance(value, float) and not math.isfinite(value):
            raise ParameterError(path, f"value must be a finite number, got {value}")
        node = data
        *parents, leaf = path.split(".")
        for depth, key in enumerate(parents):
            if node[key] is None:
                section = ".".join(parents[: depth + 1])
                raise ParameterError(
                    path, f"section {section!r} is not used by powertrain {data['powertrain']!r}"
                )
            node = node[key]
        node[leaf] = value
    try:
        return VehicleParams.model_validate(data)
    except ValidationError as exc:
        err = _validation_error(exc, None)
        raise ParameterError(err.path or next(iter(overrides)), err.message) from None


def _bounds(field: Any) -> tuple[float | None, float | None, bool, bool]:
    lo = hi = None
    lo_open = hi_open = False
    for m in field.metadata:
        for attr, is_lo, is_open in (
            ("gt", True, True),
            ("ge", True, False),
            ("lt", False, True),
            ("le", False, False),
        ):
            v = getattr(m, attr, None)
            if v is not None:
                if is_lo:
                    lo, lo_open = v, is_open
                else:
                    hi, hi_open = v, is_open
    return lo, hi, lo_open, hi_open


def _range_text(field: Any) -> str:
    lo, hi, lo_open, hi_open = _bounds(field)
    left = "(" if lo_open else "["
    right = ")" if hi_open else "]"
    return f"{left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{right}"


_UNIT_SUFFIXES = (
    ("_rpm_per_sqrtNm", "rpm/√(N·m)"),
    ("_Nm_per_rpm", "N·m/rpm"),
    ("_J_per_kg", "J/kg"),
    ("_kg_per_L", "kg/L"),
    ("_g_per_kWh", "g/kWh"),
    ("_per_rpm_s", "1/(rpm·s)"),
    ("_per_rpm", "1/rpm"),
    ("_N_per_mps2", "N/(m/s)²"),
    ("_N_per_mps", "N/(m/s)"),
    ("_Nms_per_rad", "N·m·s/rad"),
    ("_Nm_per_rad", "N·m/rad"),
    ("_Nm_per_Pa", "N·m/Pa"),
    ("_Nm_per_s", "N·m/s"),
    ("_Ns_per_m", "N·s/m"),
    ("_N_per_m", "N/m"),
    ("_W_per_s", "W/s"),
    ("_A_per_cm2", "A/cm²"),
    ("_ohm_cm2", "Ω·cm²"),
    ("_kgm2", "kg·m²"),
    ("_kg_m3", "kg/m³"),
    ("_cm2", "cm²"),
    ("_m2", "m²"),
    ("_kph", "km/h"),
    ("_rpm", "rpm"),
    ("_ohm", "Ω"),
    ("_kg", "kg"),
    ("_Nm", "N·m"),
    ("_Ah", "A·h"),
    ("_Pa", "Pa"),
    ("_W", "W"),
    ("_V", "V"),
    ("_A", "A"),
    ("_F", "F"),
    ("_N", "N"),
    ("_m", "m"),
    ("_s", "s"),
)


def unit_of(path: str) -> str:
    """The unit a dotted path's suffix names ('' for dimensionless)."""
    for suffix, unit in _UNIT_SUFFIXES:
        if path.endswith(suffix):
            return unit
    return ""


def _absent_section(data: dict[str, Any], path: str) -> bool:
    node: Any = data
    for key in path.split(".")[:-1]:
        node = node[key]
        if node is None:
            return True
    return False


def numeric_kind(annotation: Any) -> Literal["int", "float"] | None:
    """``"int"``/``"float"`` for a number field (also ``float | None``), else None."""
    args = get_args(annotation) if get_origin(annotation) in (Union, UnionType) else (annotation,)
    kinds = {a for a in args if a is not type(None)}
    if kinds == {int}:
        return "int"
    if kinds and kinds <= {int, float}:
        return "float"
    return None


def parameter_table(params: VehicleParams) -> list[dict[str, Any]]:
    """One row per dotted path: path, value, unit, description, minimum, maximum, whether
    each bound is exclusive (``gt``/``lt``: the value must differ from it) or inclusive, and
    whether the value is a whole number (``integer``: cell counts, a gear).

    Paths in sections the vehicle's powertrain does not use (absent sections) are left out.
    """
    data = params.model_dump()
    rows = []
    for path, field in PARAMETER_PATHS.items():
        node: Any = data
        for key in path.split("."):
            node = node[key] if node is not None else None
        if node is None and _absent_section(data, path):
            continue  # a section this powertrain does not use
        lo, hi, lo_open, hi_open = _bounds(field)
        rows.append(
            {
                "path": path,
                "value": node,
                "unit": unit_of(path),
                "description": field.description or "",
                "minimum": lo,
                "maximum": hi,
                "minimum_exclusive": lo_open,
                "maximum_exclusive": hi_open,
                "integer": numeric_kind(field.annotation) == "int",
            }
        )
    return rows
