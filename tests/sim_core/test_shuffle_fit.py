"""The shuffle fit and the zero-phase filters on signals with known answers (sim_core.metrics)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import optimize, signal

from sim_core.metrics import bandpass, fit_decaying_oscillation, lowpass
from sim_core.metrics.shuffle import SHUFFLE_FREQ_RANGE_HZ, _VarPro


def damped(t, fd_hz, zeta, a, b):
    """e^(−σt)(A cos ω_d t + B sin ω_d t) with ω_d = 2π f_d and ζ = σ/√(σ² + ω_d²)."""
    wd = 2 * np.pi * fd_hz
    sigma = zeta * wd / math.sqrt(1 - zeta**2)
    return np.exp(-sigma * t) * (a * np.cos(wd * t) + b * np.sin(wd * t))


def vp_residual(t, y, p):
    """The variable-projection residual written independently: lstsq on the 4-column design."""
    env = np.exp(-p[0] * t)
    x = np.column_stack([np.ones_like(t), t, env * np.cos(p[1] * t), env * np.sin(p[1] * t)])
    return x @ np.linalg.lstsq(x, y, rcond=None)[0] - y


CASES = [  # f_d (Hz), ζ, A, B, trend (m, s), dt (s), duration (s)
    (4.2, 0.12, 0.8, -0.3, (1.5, 0.2), 0.005, 2.5),
    (2.3, 0.05, -0.4, 0.9, (-0.6, -0.1), 0.005, 3.0),
    (7.5, 0.35, 1.2, 0.5, (0.0, 0.0), 0.005, 1.2),
    (1.1, 0.6, 0.5, 0.5, (2.0, -0.4), 0.002, 3.0),
    (15.0, 0.2, 0.3, -0.2, (0.1, 0.05), 0.002, 0.8),
]


@pytest.mark.parametrize(("fd", "zeta", "a", "b", "trend", "dt", "dur"), CASES)
def test_fit_recovers_a_noise_free_damped_sinusoid_exactly(fd, zeta, a, b, trend, dt, dur):
    t = np.arange(0.0, dur, dt)
    osc = damped(t, fd, zeta, a, b)
    fit = fit_decaying_oscillation(t + 7.0, trend[0] + trend[1] * t + osc)  # any time origin
    assert fit is not None
    sh, explained = fit
    assert sh.freq_hz == pytest.approx(fd, rel=1e-7)
    assert sh.damping_ratio == pytest.approx(zeta, rel=1e-6)
    assert sh.amplitude_mps2 == pytest.approx(float(np.max(np.abs(osc))), rel=1e-7)
    assert explained == pytest.approx(1.0, abs=1e-10)


@pytest.mark.parametrize(("fd", "zeta", "a", "b", "trend", "dt", "dur"), CASES)
def test_fit_with_noise_finds_the_parameters_within_the_noise(fd, zeta, a, b, trend, dt, dur):
    t = np.arange(0.0, dur, dt)
    osc = damped(t, fd, zeta, a, b)
    lin = trend[0] + trend[1] * t
    noise_sd = 0.005 * float(np.max(np.abs(osc)))  # the tolerances are >= 4 standard errors
    noise = np.random.default_rng(7).normal(0.0, noise_sd, t.size)
    fit = fit_decaying_oscillation(t, lin + osc + noise)
    assert fit is not None
    sh, explained = fit
    assert sh.freq_hz == pytest.approx(fd, rel=0.01)
    assert sh.damping_ratio == pytest.approx(zeta, abs=0.015)
    assert sh.amplitude_mps2 == pytest.approx(float(np.max(np.abs(osc))), rel=0.03)
    # the unexplained part is the noise: its share of the variance left after a linear trend
    detrended = (osc + noise) - np.polyval(np.polyfit(t, osc + noise, 1), t)
    noise_share = t.size * noise_sd**2 / float(detrended @ detrended)
    assert 1.0 - explained == pytest.approx(noise_share, rel=0.3)


def _two_modes(t):
    return damped(t, 3.0, 0.1, 0.6, 0.0) + damped(t, 9.0, 0.05, 0.3, 0.2)


def _first_order(t):
    return 0.4 - 0.8 * np.exp(-t / 0.3)


def _undamped(t):
    return 0.5 * np.sin(2 * np.pi * 2.0 * t) + np.random.default_rng(3).normal(0, 0.05, t.size)


@pytest.mark.parametrize(
    "make",
    [_two_modes, _first_order, _undamped],
    ids=["two modes (large residual)", "no oscillation (f_d on its bound)", "zeta on its bound"],
)
def test_the_fit_is_the_optimum_a_tight_least_squares_polish_keeps(make):
    # from the fit's optimum, scipy's least_squares at tight tolerances on the independently
    # written residual moves nowhere and finds no lower cost: a local optimum, fully converged
    dt = 0.005
    t = np.arange(0.0, 2.0, dt)
    y = make(t)
    fit = fit_decaying_oscillation(t, y)
    assert fit is not None
    sh, explained = fit
    omega = 2 * np.pi * sh.freq_hz
    sigma = sh.damping_ratio * omega / math.sqrt(1 - sh.damping_ratio**2)
    lower = [0.0, 2 * np.pi * SHUFFLE_FREQ_RANGE_HZ[0]]
    upper = [3 * 2 * np.pi * SHUFFLE_FREQ_RANGE_HZ[1], 2 * np.pi * SHUFFLE_FREQ_RANGE_HZ[1]]
    p = np.clip([sigma, omega], lower, upper)

    def residual(q):
        return vp_residual(t, y, q)

    polish = optimize.least_squares(
        residual,
        p,
        bounds=(lower, upper),
        x_scale=[omega, omega],
        jac="3-point",
        ftol=1e-15,
        xtol=1e-15,
        gtol=1e-15,
    )
    np.testing.assert_allclose(polish.x, p, rtol=1e-6, atol=1e-6 * omega)
    cost = 0.5 * float(np.sum(vp_residual(t, y, p) ** 2))
    assert polish.cost >= cost * (1 - 1e-9)
    ss = float(np.sum((y - np.polyval(np.polyfit(t, y, 1), t)) ** 2))
    assert explained == pytest.approx(max(0.0, 1 - 2 * cost / ss), abs=1e-9)


def test_derivatives_of_the_projected_cost_are_exact():
    t = np.arange(0.0, 1.5, 0.005)
    y = 0.3 + 0.1 * t + _two_modes(t) + np.random.default_rng(1).normal(0, 0.05, t.size)
    vp = _VarPro(t, y)
    for p in ((3.0, 18.0), (0.5, 40.0), (80.0, 10.0), (0.0, 6.0)):
        (g0, g1), exact, gn = vp.derivatives(*p)
        h = 1e-5 * p[1]

        def cost(dp0, dp1, p=p):
            return vp.cost(p[0] + dp0, p[1] + dp1)

        def grad(dp0, dp1, p=p):
            return np.array(vp.derivatives(p[0] + dp0, p[1] + dp1)[0])

        fd_grad = [(cost(h, 0) - cost(-h, 0)) / (2 * h), (cost(0, h) - cost(0, -h)) / (2 * h)]
        np.testing.assert_allclose([g0, g1], fd_grad, rtol=1e-5, atol=1e-9)
        fd_hess = np.column_stack(
            [(grad(h, 0) - grad(-h, 0)) / (2 * h), (grad(0, h) - grad(0, -h)) / (2 * h)]
        )
        scale = np.max(np.abs(fd_hess))
        np.testing.assert_allclose(
            [exact[0], exact[1], exact[1], exact[2]], fd_hess.ravel(), atol=1e-6 * scale
        )
        # the Gauss–Newton matrix is JᵀJ of the residual's Jacobian
        rows = []
        for k in (0, 1):
            step = np.zeros(2)
            step[k] = h
            rows.append(
                (vp_residual(t, y, np.add(p, step)) - vp_residual(t, y, np.subtract(p, step)))
                / (2 * h)
            )
        jtj = np.array(rows) @ np.array(rows).T
        np.testing.assert_allclose(
            [gn[0], gn[1], gn[1], gn[2]], jtj.ravel(), atol=1e-6 * np.max(np.abs(jtj))
        )


def test_a_flat_or_short_segment_has_no_fit():
    t = np.arange(0.0, 1.0, 0.005)
    assert fit_decaying_oscillation(t, np.zeros_like(t)) is None  # nothing beyond the trend
    assert fit_decaying_oscillation(t[:15], np.sin(10 * t[:15])) is None  # below 16 samples
    assert fit_decaying_oscillation(t[:16], np.sin(10 * t[:16])) is not None


@pytest.mark.parametrize("n", [1, 2, 5, 27, 28, 400])
@pytest.mark.parametrize("dt", [0.001, 0.005, 0.01])
def test_filters_equal_scipy_sosfiltfilt(n, dt):
    x = np.random.default_rng(n).normal(size=n).cumsum()
    for cutoff in (2.0, 10.0, 500.0):
        sos = signal.butter(4, min(cutoff, 0.45 / dt), fs=1 / dt, output="sos")
        want = signal.sosfiltfilt(sos, x, padlen=min(3 * (2 * len(sos) + 1), n - 1))
        np.testing.assert_allclose(lowpass(x, dt, cutoff), want, rtol=1e-13, atol=1e-13)
    sos = signal.butter(4, (0.5, min(10.0, 0.45 / dt)), btype="band", fs=1 / dt, output="sos")
    want = signal.sosfiltfilt(sos, x, padlen=min(3 * (2 * len(sos) + 1), n - 1))
    np.testing.assert_allclose(bandpass(x, dt, 0.5, 10.0), want, rtol=1e-13, atol=1e-13)
