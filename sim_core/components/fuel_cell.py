"""PEMFC stack + balance of plant (paper section 3.1, eq. 1-2, extended).

Parameters: ``fuel_cell.*``. State: net power (W) and stack current (A).
Cell voltage U = U_oc - A asinh(j / 2 j0) - j R + B ln(1 - j / j_lim) with j = I / A_area
(A/cm²): open-circuit voltage minus activation (Tafel, smooth at j = 0), ohmic (eq. 2) and
concentration loss. Net power = N U I - P_BoP(I), P_BoP = b0 + b1 I + b2 I² (compressor).
Hydrogen by Faraday's law: m_dot = N I M_H2 / (2 F).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim_core.components._util import clip, lerp_table
from sim_core.layout import (
    BOP0,
    BOP1,
    BOP2,
    FARADAY,
    FC_AREA,
    FC_BCONC,
    FC_ICAP,
    FC_J0,
    FC_JLIM,
    FC_N,
    FC_PCAP,
    FC_RASR,
    FC_TAFEL,
    FC_UOC,
    FCINV0,
    M_H2,
    N_FCINV,
)  # fmt: skip


@njit(cache=True, inline="always")
def cell_voltage(q: np.ndarray, j: float) -> float:
    """Cell voltage (V) at current density j (A/cm², 0 <= j < j_lim)."""
    return float(
        q[FC_UOC]
        - q[FC_TAFEL] * math.asinh(j / (2.0 * q[FC_J0]))
        - j * q[FC_RASR]
        + q[FC_BCONC] * math.log(1.0 - j / q[FC_JLIM])
    )


@njit(cache=True, inline="always")
def bop_power(q: np.ndarray, i: float) -> float:
    """Balance-of-plant (compressor, pumps) power (W) at stack current i (A)."""
    return float(q[BOP0] + q[BOP1] * i + q[BOP2] * i * i)


@njit(cache=True, inline="always")
def current_for_net_power(q: np.ndarray, p_net: float) -> float:
    """Stack current (A) whose net power is p_net (W), on the rising branch [0, I_cap].

    Starts from the tabulated inverse of the net-power curve and refines it with two Newton
    steps on the concave, increasing curve (relative error < 1e-9).
    """
    if p_net <= 0.0:
        return 0.0
    i = lerp_table(q, FCINV0, N_FCINV, p_net / q[FC_PCAP])
    n_cells = q[FC_N]
    area = q[FC_AREA]
    for _ in range(2):
        j = i / area
        u = cell_voltage(q, j)
        g = n_cells * u * i - bop_power(q, i) - p_net
        du_dj = (
            -q[FC_TAFEL] / math.sqrt(j * j + 4.0 * q[FC_J0] * q[FC_J0])
            - q[FC_RASR]
            - q[FC_BCONC] / (q[FC_JLIM] - j)
        )
        dg = n_cells * (u + j * du_dj) - (q[BOP1] + 2.0 * q[BOP2] * i)
        if dg > 0.0:
            i = clip(i - g / dg, 0.0, q[FC_ICAP])
    return i


@njit(cache=True, inline="always")
def power_response(
    p_prev: float, p_request: float, k_lag: float, up_step: float, down_step: float
) -> float:
    """Net power after one step: first-order lag (factor k_lag) then rise/fall rate limits (W)."""
    dp = clip((p_request - p_prev) * k_lag, -down_step, up_step)
    return p_prev + dp


@njit(cache=True, inline="always")
def hydrogen_flow(n_cells: float, i: float) -> float:
    """Hydrogen consumption (kg/s) of n_cells at stack current i (A), Faraday's law."""
    return n_cells * i * M_H2 / (2.0 * FARADAY)
