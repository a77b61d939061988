"""Driveline shuffle: a decaying oscillation fitted to the acceleration after a pedal action.

:func:`shuffle_after_action` picks the segment after a tip-in or tip-out and
:func:`fit_decaying_oscillation` fits a damped sinusoid on a linear trend to it (variable
projection: the linear coefficients solved exactly for each (σ, ω_d), which a bounded Newton
search with the exact gradient and Hessian optimises); the result is a :class:`Shuffle`
(excursion, damped frequency, damping ratio), or None when no convincing oscillation is there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from sim_core.metrics.signals import dominant_frequency_hz, first_crossing_s

# --- shuffle analysis settings (documented in docs/metrics.md) ---------------------------------
SHUFFLE_MIN_AMPLITUDE_MPS2 = 0.05  # below this an oscillation is reported as absent
SHUFFLE_FREQ_RANGE_HZ = (0.8, 20.0)
SHUFFLE_MAX_DAMPING = 0.8
FIT_RATE_HZ = 200.0  # the shuffle fit runs on a_f decimated to at most this rate
FIT_STARTS_ZETA = (0.05, 0.15, 0.3, 0.5)  # multi-start damping ratios of the fit
FIT_RTOL = 1e-12  # converged when the Newton model promises less than this fraction of the cost
FIT_MAX_ITER = 100  # Newton steps per start at most (about 8 are needed)


@dataclass(frozen=True)
class Shuffle:
    """A fitted decaying oscillation: excursion (m/s²), damped frequency (Hz), damping ratio."""

    amplitude_mps2: float
    freq_hz: float
    damping_ratio: float


Pair = tuple[float, float]
Sym2 = tuple[float, float, float]  # a symmetric 2x2 matrix: (h00, h01, h11)


class _VarPro:
    """The variable-projection cost of a(t) = m + s·t + e^(−σt)·(A cos ωt + B sin ωt).

    For given (σ, ω) the linear coefficients (m, s, A, B) are the least-squares solution; the
    cost is ½‖Xc − y‖² with X = [1, t, e^(−σt) cos ωt, e^(−σt) sin ωt]. X is orthogonalised
    column by column: the trend columns once (they do not depend on (σ, ω)), the two oscillatory
    columns against them and each other by Gram–Schmidt, every projection done twice ("twice is
    enough" for orthogonality to rounding). The last evaluation is kept for its derivatives.
    """

    def __init__(self, t: np.ndarray, y: np.ndarray) -> None:
        self.t = t
        tc = t - np.mean(t)
        self.trend = np.vstack([np.full(t.size, 1.0 / math.sqrt(t.size)), tc / math.sqrt(tc @ tc)])
        self.y = self._orth(y)  # y without its least-squares linear trend
        self.ss = float(self.y @ self.y)
        self.rank_tol = 1e-10 * math.sqrt(t.size)
        self.key: Pair = (math.nan, math.nan)
        self.c = math.inf

    def _orth(self, v: np.ndarray) -> np.ndarray:
        """``v`` (a vector or rows of vectors) without its components along 1 and t."""
        v = v - (v @ self.trend.T) @ self.trend
        out: np.ndarray = v - (v @ self.trend.T) @ self.trend
        return out

    def cost(self, sigma: float, omega: float) -> float:
        """½‖Xc − y‖² at (σ, ω), c the least-squares coefficients; inf for a design that is
        rank-deficient to rounding."""
        if (sigma, omega) == self.key:
            return self.c
        self.key = (sigma, omega)
        t = self.t
        env = np.exp(-sigma * t)
        wt = omega * t
        cs = np.empty((2, t.size))
        np.multiply(env, np.cos(wt), out=cs[0])
        np.multiply(env, np.sin(wt), out=cs[1])
        u = self._orth(cs)
        r00 = math.sqrt(u[0] @ u[0])
        if not r00 > self.rank_tol:
            self.c = math.inf
            return self.c
        q0 = u[0] / r00
        r01 = float(q0 @ u[1])
        u1 = u[1] - r01 * q0
        u1 -= float(q0 @ u1) * q0
        r11 = math.sqrt(u1 @ u1)
        if not r11 > self.rank_tol:
            self.c = math.inf
            return self.c
        q = np.vstack([q0, u1 / r11])
        qy = q @ self.y
        b = float(qy[1]) / r11
        self.coef: Pair = ((float(qy[0]) - r01 * b) / r00, b)  # (A, B)
        self.f = qy @ q - self.y  # the residual Xc − y
        self.cs, self.q, self.r = cs, q, (r00, r01, r11)
        self.c = 0.5 * float(self.f @ self.f)
        return self.c

    def oscillation(self, sigma: float, omega: float) -> np.ndarray:
        """The fitted oscillatory part e^(−σt)·(A cos ωt + B sin ωt) at (σ, ω)."""
        self.cost(sigma, omega)
        osc: np.ndarray = self.coef[0] * self.cs[0] + self.coef[1] * self.cs[1]
        return osc

    def derivatives(self, sigma: float, omega: float) -> tuple[Pair, Sym2, Sym2]:
        """Gradient, exact Hessian and Gauss–Newton matrix of the cost at (σ, ω) (finite cost).

        With F = Xc − y, the full problem in (σ, ω, m, s, A, B) has the gradient GᵀF and the
        Hessian GᵀG + S, G = ∂F/∂(σ, ω, c), S = Σ Fᵢ ∇²Fᵢ (only the (σ, ω) rows are non-zero).
        Eliminating c at its optimum (implicit function theorem) gives the gradient VᵀF,
        V = ∂F/∂(σ, ω), and the Hessian K + S_pp − M Zᵀ − Z Mᵀ − Z Zᵀ, with K = (P⊥V)ᵀ(P⊥V),
        M = Vᵀ Q_osc, Z = S_p,AB R_osc⁻¹ (Q_osc R_osc: the oscillatory part of the design's QR).
        The Gauss–Newton matrix of the exact (Golub–Pereyra) Jacobian is K + Z Zᵀ.
        """
        self.cost(sigma, omega)
        t, f, q = self.t, self.f, self.q
        a, b = self.coef
        r00, r01, r11 = self.r
        tcs = t * self.cs  # t·e^(−σt) cos ωt, t·e^(−σt) sin ωt
        v = np.empty_like(tcs)  # ∂F/∂σ = −t·o, ∂F/∂ω = t·ô (o = A e cos + B e sin, ô = ∂o/∂(ωt))
        np.add(a * tcs[0], b * tcs[1], out=v[0])
        v[0] *= -1.0
        np.subtract(b * tcs[0], a * tcs[1], out=v[1])
        g0, g1 = (float(x) for x in v @ f)  # F is orthogonal to the design: VᵀF is the gradient
        fc, fs = (float(x) for x in tcs @ f)
        fo, fo_hat = (float(x) for x in (t * v) @ f)  # F·(−t² o), F·(t² ô)
        # S: F·∂²F/∂σ² = F·t²o, F·∂²F/∂σ∂ω = −F·t²ô, F·∂²F/∂ω² = −F·t²o;
        # F·∂²F/∂σ∂A = −F·t e cos, ∂σ∂B: −F·t e sin, ∂ω∂A: −F·t e sin, ∂ω∂B: F·t e cos
        spc = np.array([[-fc, -fs], [-fs, fc]])
        z = np.empty((2, 2))
        z[:, 0] = spc[:, 0] / r00
        z[:, 1] = (spc[:, 1] - r01 * z[:, 0]) / r11
        pv = self._orth(v)
        m = pv @ q.T
        pv -= m @ q
        k = pv @ pv.T
        zz = z @ z.T
        h = k - m @ z.T - z @ m.T - zz
        gn = k + zz
        exact = (float(h[0, 0]) - fo, float(h[0, 1]) - fo_hat, float(h[1, 1]) + fo)
        return (g0, g1), exact, (float(gn[0, 0]), float(gn[0, 1]), float(gn[1, 1]))


def _positive_definite(h: Sym2, free: tuple[bool, bool]) -> bool:
    h00, h01, h11 = h
    if free[0] and free[1]:
        return h00 > 0.0 and h11 > 0.0 and h00 * h11 - h01 * h01 > 1e-12 * h00 * h11
    return (h00 if free[0] else h11) > 0.0


def _step(g: Pair, h: Sym2, free: tuple[bool, bool], lam: float) -> Pair:
    """The solution d of (H + λI) d = −g on the free parameters (0 on the held ones)."""
    (g0, g1), (h00, h01, h11) = g, h
    if free[0] and free[1]:
        a00, a11 = h00 + lam, h11 + lam
        det = a00 * a11 - h01 * h01
        return -(a11 * g0 - h01 * g1) / det, -(a00 * g1 - h01 * g0) / det
    if free[0]:
        return -g0 / (h00 + lam), 0.0
    return 0.0, -g1 / (h11 + lam)


def _clip(p: Pair, lower: Pair, upper: Pair) -> Pair:
    return min(max(p[0], lower[0]), upper[0]), min(max(p[1], lower[1]), upper[1])


def _minimise(vp: _VarPro, p0: Pair, lower: Pair, upper: Pair, scale: float) -> tuple[Pair, float]:
    """A local minimum of the cost in the box [lower, upper] from ``p0``: (σ, ω) and the cost.

    Newton steps with the exact Hessian (the Gauss–Newton matrix where that is not positive
    definite), in parameters measured in units of ``scale``, damped Levenberg–Marquardt fashion
    (Nielsen's update) until a step lowers the cost, and clipped to the box. A parameter on a
    bound that the gradient, or else the step, pushes outward is held there. Stops at a
    stationary point of the bounded problem: when the undamped model promises a decrease below
    ``FIT_RTOL`` × (cost + detrended sum of squares); else after ``FIT_MAX_ITER`` steps or when
    no step lowers the cost.
    """
    p = _clip(p0, lower, upper)
    cost = vp.cost(*p)
    if not math.isfinite(cost):
        return p, cost
    lam, nu = -1.0, 2.0
    sc2 = scale * scale
    for _ in range(FIT_MAX_ITER):
        grad, exact, gn = vp.derivatives(*p)
        g = (grad[0] * scale, grad[1] * scale)
        low = (p[0] <= lower[0], p[1] <= lower[1])
        high = (p[0] >= upper[0], p[1] >= upper[1])
        free = (
            not ((low[0] and g[0] > 0.0) or (high[0] and g[0] < 0.0)),
            not ((low[1] and g[1] > 0.0) or (high[1] and g[1] < 0.0)),
        )
        if not (free[0] or free[1]):
            break  # a corner the gradient pushes into
        h: Sym2 = (exact[0] * sc2, exact[1] * sc2, exact[2] * sc2)
        if not _positive_definite(h, free):
            h = (gn[0] * sc2, gn[1] * sc2, gn[2] * sc2)
        if free[0] and free[1] and _positive_definite(h, free):
            d = _step(g, h, free, 0.0)
            out0 = (low[0] and d[0] < 0.0) or (high[0] and d[0] > 0.0)
            out1 = (low[1] and d[1] < 0.0) or (high[1] and d[1] > 0.0)
            if out0 != out1:
                free = (not out0, not out1)
        if _positive_definite(h, free):
            d = _step(g, h, free, 0.0)
            if -0.5 * (g[0] * d[0] + g[1] * d[1]) <= FIT_RTOL * (cost + vp.ss):
                break
        ref = max(h[0] if free[0] else 0.0, h[2] if free[1] else 0.0)
        if not ref > 0.0:
            ref = max(abs(g[0]), abs(g[1]), 1e-300)
        if lam < 0.0:
            lam = 1e-3 * ref
        while True:
            d = _step(g, h, free, lam)
            p_new = _clip((p[0] + d[0] * scale, p[1] + d[1] * scale), lower, upper)
            d0, d1 = (p_new[0] - p[0]) / scale, (p_new[1] - p[1]) / scale
            quad = h[0] * d0 * d0 + 2.0 * h[1] * d0 * d1 + h[2] * d1 * d1
            pred = -(g[0] * d0 + g[1] * d1 + 0.5 * quad)
            cost_new = vp.cost(*p_new)
            rho = (cost - cost_new) / pred if pred > 0.0 else -1.0
            if rho > 1e-4:
                lam *= max(1.0 / 3.0, 1.0 - (2.0 * rho - 1.0) ** 3)
                nu = 2.0
                p, cost = p_new, cost_new
                break
            lam *= nu
            nu *= 2.0
            if not lam <= 1e16 * ref:
                return p, cost  # no step lowers the cost any more
    return p, cost


def fit_decaying_oscillation(
    time_s: np.ndarray, accel_mps2: np.ndarray, freq_guess_hz: float | None = None
) -> tuple[Shuffle, float] | None:
    """Least-squares fit of a(t) = m + s·t + e^(−σt)·(A cos ω_d t + B sin ω_d t) to a segment.

    Variable projection: (m, s, A, B) by linear least squares for each (σ, ω_d), and (σ, ω_d)
    by a bounded Newton search with the exact gradient and Hessian of the remaining cost
    (:func:`_minimise`; ω_d/2π within ``SHUFFLE_FREQ_RANGE_HZ``, 0 <= σ <= 3 ω_d), multi-start
    over ζ in ``FIT_STARTS_ZETA`` at the dominant frequency of the detrended segment (or
    ``freq_guess_hz``), the lowest cost kept. Returns the :class:`Shuffle` (amplitude = largest
    |oscillatory part| in the segment, f_d = ω_d/2π, ζ = σ/√(σ²+ω_d²)) and the fraction of the
    non-linear variance the oscillation explains (0..1); None if the segment is too short.
    """
    t = np.asarray(time_s, dtype=float)
    y = np.asarray(accel_mps2, dtype=float)
    if t.size < 16:
        return None
    t = t - t[0]
    dt = float(t[1] - t[0])
    vp = _VarPro(t, y)
    ss_lin = vp.ss
    if ss_lin <= 0.0:
        return None
    f_lo, f_hi = SHUFFLE_FREQ_RANGE_HZ[0], min(SHUFFLE_FREQ_RANGE_HZ[1], 0.45 / dt)
    if freq_guess_hz is None:
        freq_guess_hz = dominant_frequency_hz(vp.y, dt, f_lo, f_hi) or 0.5 * (f_lo + f_hi)
    w0 = 2.0 * math.pi * float(np.clip(freq_guess_hz, f_lo, f_hi))

    lower = (0.0, 2.0 * math.pi * f_lo)
    upper = (3.0 * 2.0 * math.pi * f_hi, 2.0 * math.pi * f_hi)
    best: tuple[Pair, float] | None = None
    for zeta in FIT_STARTS_ZETA:
        p0 = (min(zeta * w0 / math.sqrt(1.0 - zeta * zeta), upper[0]), w0)
        p, cost = _minimise(vp, p0, lower, upper, w0)
        if math.isfinite(cost) and (best is None or cost < best[1]):
            best = p, cost
    if best is None:
        return None
    (sigma, omega), cost = best
    explained = 1.0 - 2.0 * cost / ss_lin
    shuffle = Shuffle(
        amplitude_mps2=float(np.max(np.abs(vp.oscillation(sigma, omega)))),
        freq_hz=omega / (2.0 * math.pi),
        damping_ratio=sigma / math.hypot(sigma, omega),
    )
    return shuffle, max(0.0, explained)


def shuffle_after_action(
    time_s: np.ndarray,
    accel_f: np.ndarray,
    trend: np.ndarray,
    t0_s: float,
    t1_s: float,
    baseline_mps2: float,
    direction: int,
) -> Shuffle | None:
    """Driveline shuffle after a pedal action at ``t0_s`` (tip-in: ``direction=+1``, tip-out:
    ``-1``), analysed until ``t1_s``.

    ``accel_f`` is the 10 Hz low-passed acceleration, ``trend`` the 2 Hz low-passed one. The
    segment starts at the first extremum (in ``direction``) after the acceleration has covered
    half of its change from ``baseline_mps2`` to the trend extreme; a decaying sinusoid on a
    linear trend is fitted there (:func:`fit_decaying_oscillation`). None (no shuffle) when the
    change is below ``SHUFFLE_MIN_AMPLITUDE_MPS2``, no extremum follows, the excursion is below
    that threshold, less than one period fits in the segment, the fit explains less than half of
    the non-linear variance, or ζ > ``SHUFFLE_MAX_DAMPING``.
    """
    t = np.asarray(time_s, dtype=float)
    win = (t >= t0_s) & (t <= t1_s)
    if np.count_nonzero(win) < 16:
        return None
    ref = float(np.max(direction * trend[win])) * direction
    change = ref - baseline_mps2
    if direction * change < SHUFFLE_MIN_AMPLITUDE_MPS2:
        return None
    t_half = first_crossing_s(t, accel_f, baseline_mps2 + 0.5 * change, t0_s, direction)
    if t_half is None or t_half >= t1_s:
        return None
    seg = (t >= t_half) & (t <= t1_s)
    idx = np.nonzero(seg)[0]
    peaks, _ = signal.find_peaks(direction * accel_f[idx])
    if peaks.size == 0:
        return None
    start = int(idx[peaks[0]])
    # the 10 Hz low-passed signal is band-limited: fit it at <= FIT_RATE_HZ (no aliasing)
    step = max(1, int(1.0 / (FIT_RATE_HZ * float(t[1] - t[0]))))
    sel = slice(start, int(idx[-1]) + 1, step)
    fit = fit_decaying_oscillation(t[sel], accel_f[sel])
    if fit is None:
        return None
    sh, explained = fit
    duration = float(t[sel][-1] - t[sel][0])
    if (
        sh.amplitude_mps2 < SHUFFLE_MIN_AMPLITUDE_MPS2
        or duration * sh.freq_hz < 1.0
        or explained < 0.5
        or sh.damping_ratio > SHUFFLE_MAX_DAMPING
    ):
        return None
    return sh
