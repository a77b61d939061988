"""PEMFC stack + balance of plant (paper section 3.1, eq. 1-2, extended).

Parameters: ``fuel_cell.*``. State: net power (W) and stack current (A).
Cell voltage U = U_oc - A asinh(j / 2 j0) - j R + B ln(1 - j / j_lim) with j = I / A_area
(A/cm²): open-circuit voltage minus activation (Tafel, smooth at j = 0), ohmic (eq. 2) and
concentration loss. Net power = N U I - P_BoP(I), P_BoP = b0 + b1 I + b2 I² (compressor).
Hydrogen by Faraday's law: m_dot = N I M_H2 / (2 F).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from sim_core.components._util import asinh, clip, lerp_table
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


class StackConstants(NamedTuple):
    """A stack's polarization-curve and balance-of-plant constants with the quotients by its
    parameters formed once (:func:`stack_constants`, once per call for the kernel): the
    current enters the curve through products only."""

    n_cells: float
    u_oc: float  # V
    tafel: float  # V
    asinh_per_amp: float  # 1 / (2 j0 A): the activation term's argument per ampere
    ohm_per_amp: float  # R_ASR / A, ohm per cell
    conc_per_amp: float  # 1 / (j_lim A): the concentration term's current share per ampere
    b_conc: float  # V
    inv_area: float  # 1 / active area, 1/cm²
    w2: float  # (2 j0)², (A/cm²)²
    j_lim: float  # A/cm²
    r_asr: float  # ohm cm²
    g2_scale: float  # N / A: dU/dj terms to d²P/dI²
    g3_scale: float  # N / A²: d²U/dj² terms to d³P/dI³
    bop1: float  # W/A
    bop2: float  # W/A²
    i_cap: float  # A, the top of the rising branch


@njit(cache=True, inline="always")
def stack_constants(q: np.ndarray) -> StackConstants:
    """:class:`StackConstants` of parameter row ``q``."""
    area = q[FC_AREA]
    inv_area = 1.0 / area
    return StackConstants(
        q[FC_N],
        q[FC_UOC],
        q[FC_TAFEL],
        inv_area / (2.0 * q[FC_J0]),
        inv_area * q[FC_RASR],
        inv_area / q[FC_JLIM],
        q[FC_BCONC],
        inv_area,
        4.0 * q[FC_J0] * q[FC_J0],
        q[FC_JLIM],
        q[FC_RASR],
        q[FC_N] / area,
        q[FC_N] / (area * area),
        q[BOP1],
        q[BOP2],
        q[FC_ICAP],
    )


@njit(cache=True, inline="always")
def stack_voltage(q: np.ndarray, i: float) -> float:
    """Stack voltage (V) at stack current i (A): N :func:`cell_voltage` at j = i / A, with the
    current scaled by products with reciprocals of the parameters (:func:`stack_voltage_c`);
    the value equals the quotient form up to rounding."""
    return stack_voltage_c(stack_constants(q), i)


@njit(cache=True, inline="always")
def stack_voltage_c(c: StackConstants, i: float) -> float:
    """:func:`stack_voltage` from the stack's :class:`StackConstants`: the step's chain from
    the solved current to the voltage, the DC/DC and the battery has no division in it (and
    the activation term's :func:`~sim_core.components._util.asinh` no C library call above
    half an exchange current)."""
    return float(
        c.n_cells
        * (
            c.u_oc
            - c.tafel * asinh(i * c.asinh_per_amp)
            - i * c.ohm_per_amp
            + c.b_conc * math.log(1.0 - i * c.conc_per_amp)
        )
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


# The warm start is accepted while the third-order term of its step is below this share of the
# current: the error left (fourth order in the move) is then below 1e-10 of the current (about
# 0.01 mW at rated power); larger moves (the stack starting, fast ramps at long time steps)
# take the full solve.
WARM_THIRD_ORDER_MAX = 1e-8


@njit(cache=True, inline="always")
def current_from_previous(
    q: np.ndarray, p_net: float, i_prev: float, p_prev: float, v_prev: float
) -> float:
    """Stack current (A) whose net power is p_net (W), continuing from the last step's operating
    point: current i_prev, with net power p_prev and stack voltage v_prev exactly there.

    The net power g(I) = N U(I / A) I - P_BoP(I) is expanded about i_prev to third order; its
    derivatives g1, g2, g3 are algebraic (no logarithm is evaluated) and g(i_prev) = p_prev is
    known. The series reversion of g(i_prev + d) = p_net, d = e - a e^2 + (2 a^2 - b) e^3 with
    e = (p_net - p_prev) / g1, a = g2 / (2 g1) and b = g3 / (6 g1), gives the new current with
    no division on the way from p_net. The caller then evaluates the cell voltage there, so the
    net power it books is exact at that current: an error of this solve only moves the
    operating point along the curve, never the energy balance, and the next step again starts
    from an exact point. Without a previous point, or when the third-order term exceeds
    WARM_THIRD_ORDER_MAX of the current, :func:`current_for_net_power` solves from scratch.
    """
    return current_from_previous_c(q, stack_constants(q), p_net, i_prev, p_prev, v_prev)


@njit(cache=True, inline="always")
def current_from_previous_c(
    q: np.ndarray, c: StackConstants, p_net: float, i_prev: float, p_prev: float, v_prev: float
) -> float:
    """:func:`current_from_previous` with the stack's :class:`StackConstants` given (``q`` for
    the full solve)."""
    if p_net <= 0.0:
        return 0.0
    if i_prev > 0.0 and p_prev > 0.0:
        tafel = c.tafel
        conc = c.b_conc
        j = i_prev * c.inv_area
        w2 = c.w2
        h = j * j + w2
        inv_rh = 1.0 / math.sqrt(h)
        inv_h = inv_rh * inv_rh
        inv_c = 1.0 / (c.j_lim - j)
        # dU/dj, d2U/dj2 and d3U/dj3 at i_prev, then g1 = dg/dI
        du = -tafel * inv_rh - c.r_asr - conc * inv_c
        d2u = tafel * j * inv_h * inv_rh - conc * inv_c * inv_c
        d3u = tafel * (w2 - 2.0 * j * j) * inv_h * inv_h * inv_rh - 2.0 * conc * inv_c**3
        g1 = v_prev + c.n_cells * j * du - (c.bop1 + 2.0 * c.bop2 * i_prev)
        if g1 > 0.0:
            inv_g1 = 1.0 / g1
            g2 = c.g2_scale * (2.0 * du + j * d2u) - 2.0 * c.bop2
            g3 = c.g3_scale * (3.0 * d2u + j * d3u)
            a = 0.5 * g2 * inv_g1
            b = g3 * inv_g1 * (1.0 / 6.0)
            e = (p_net - p_prev) * inv_g1
            e3 = e * e * e
            # the size of the third-order term, from both its parts (their difference can
            # vanish while the fourth order does not)
            if (2.0 * a * a + abs(b)) * abs(e3) <= WARM_THIRD_ORDER_MAX * i_prev:
                return float(min(i_prev + e - a * e * e + (2.0 * a * a - b) * e3, c.i_cap))
    return current_for_net_power(q, p_net)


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
