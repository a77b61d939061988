"""Li-ion battery equivalent circuit (paper section 3.2, eq. 3-4).

Parameters: ``battery.*``. State: SOC and the RC-pair voltages.
Terminal voltage V = OCV(SOC) - I R0 - sum_k V_k, each RC pair dV_k/dt = I/C_k - V_k/(R_k C_k),
updated exactly for a current held over the step (zero-order hold): stable for any dt.
SOC by coulomb counting; I > 0 discharges.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def rc_update(v_rc: float, i: float, r: float, decay: float) -> float:
    """RC-pair voltage after one step; decay = exp(-dt / (R C))."""
    return v_rc * decay + i * r * (1.0 - decay)


@njit(cache=True, inline="always")
def terminal_current(v_eff: float, r0: float, p_terminal: float) -> float:
    """Current (A) delivering p_terminal (W) at the terminals: I (v_eff - I R0) = P.

    v_eff = OCV - sum V_rc. Beyond the maximum transferable power v_eff²/(4 R0) it returns the
    current of maximum power. (The root is scaled by 1 / (2 R0), formed apart from it: no
    division follows the square root.)
    """
    return terminal_current_k(v_eff, r0, 0.5 / r0, p_terminal)


@njit(cache=True, inline="always")
def terminal_current_k(v_eff: float, r0: float, half_per_r0: float, p_terminal: float) -> float:
    """:func:`terminal_current` with ``0.5 / r0`` given (formed once per call)."""
    disc = v_eff * v_eff - 4.0 * r0 * p_terminal
    if disc < 0.0:
        disc = 0.0
    return (v_eff - math.sqrt(disc)) * half_per_r0


@njit(cache=True, inline="always")
def soc_update(soc: float, i: float, dt: float, capacity_As: float) -> float:
    """SOC after a step of current i (A, + discharge) over dt, coulomb counting."""
    return soc_update_rate(soc, i, dt / capacity_As)


@njit(cache=True, inline="always")
def soc_update_rate(soc: float, i: float, dt_per_capacity: float) -> float:
    """:func:`soc_update` with ``dt / capacity_As`` given (1/A, formed once per call)."""
    return soc - i * dt_per_capacity
