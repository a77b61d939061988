"""Small numeric helpers shared by the components (compiled, inlined)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def clip(a: float, lo: float, hi: float) -> float:
    """a limited to [lo, hi]."""
    return lo if a < lo else (hi if a > hi else a)


@njit(cache=True, inline="always")
def asinh(x: float) -> float:
    """The inverse hyperbolic sine: ``log(x + sqrt(x² + 1))`` from x = 1 up (within two units
    in the last place, and quicker than the C library's ``asinh``: the argument is
    far from cancellation there), ``math.asinh`` below."""
    return math.log(x + math.sqrt(x * x + 1.0)) if x >= 1.0 else math.asinh(x)


@njit(cache=True, inline="always")
def lag_factor(dt_s: float, tau_s: float) -> float:
    """Exact discrete first-order lag factor 1 - exp(-dt/tau) (1 for tau <= 0: no lag)."""
    return 1.0 - math.exp(-dt_s / tau_s) if tau_s > 0.0 else 1.0


@njit(cache=True, inline="always")
def lerp_table(q: np.ndarray, start: int, count: int, u: float) -> float:
    """Linear interpolation in q[start:start+count], a uniform grid over u in [0, 1] (clamped)."""
    s = clip(u, 0.0, 1.0) * (count - 1)
    k = int(s)
    if k >= count - 1:
        return float(q[start + count - 1])
    f = s - k
    return float(q[start + k] * (1.0 - f) + q[start + k + 1] * f)


@njit(cache=True, inline="always")
def bilerp(q: np.ndarray, start: int, n_rows: int, n_cols: int, u: float, w: float) -> float:
    """Bilinear interpolation on a uniform (n_rows x n_cols) grid over u, w in [0, 1] (clamped)."""
    s = clip(u, 0.0, 1.0) * (n_rows - 1)
    r = min(int(s), n_rows - 2)
    fr = s - r
    t = clip(w, 0.0, 1.0) * (n_cols - 1)
    c = min(int(t), n_cols - 2)
    fc = t - c
    b = start + r * n_cols + c
    lo = q[b] * (1.0 - fc) + q[b + 1] * fc
    hi = q[b + n_cols] * (1.0 - fc) + q[b + n_cols + 1] * fc
    return float(lo * (1.0 - fr) + hi * fr)
