"""Weighted up-down staircase and psychometric-function fit.

A simulated evaluator with a known point of subjective equality (PSE) and internal noise σ
answers "the comparison is stronger" with probability Φ((x − PSE)/(σ√2)) (Thurstone's 2-AFC), so
its JND (half the 25–75 % spread) is Φ⁻¹(0.75)·σ√2 and its 75 % level is PSE + JND.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import optimize
from scipy import stats as sps

from backend.panel.staircase import WeightedUpDown, fieller, fit_psychometric

PSE = 0.1
SIGMA_2AFC = 0.2  # σ√2
JND = float(sps.norm.ppf(0.75)) * SIGMA_2AFC
X75 = PSE + JND


def evaluator(rng: np.random.Generator, difference: float) -> bool:
    return bool(rng.random() < sps.norm.cdf((difference - PSE) / SIGMA_2AFC))


def run_staircase(staircase: WeightedUpDown, seed: int):
    rng = np.random.default_rng(seed)
    responses: list[bool] = []
    while True:
        state = staircase.run(responses)
        if state.finished:
            return state
        assert state.next_level is not None  # an unfinished staircase has a next trial
        responses.append(evaluator(rng, staircase.difference(state.next_level)))


STAIRCASE = WeightedUpDown(
    target=0.75, start=0.8, step_down=0.03, max_reversals=40, discard_reversals=4
)


def test_step_ratio_follows_the_target():
    assert WeightedUpDown(target=0.75, step_down=0.1).step_up == pytest.approx(0.3)
    assert WeightedUpDown(target=0.5, step_down=0.1).step_up == pytest.approx(0.1)
    assert WeightedUpDown(target=0.8, step_down=0.1).step_up == pytest.approx(0.4)


def test_state_machine_by_hand():
    sc = WeightedUpDown(
        target=0.75, start=0.5, step_down=0.1, lower=0.2, upper=0.9, max_reversals=3,
        discard_reversals=1, standard=10.0, comparison=20.0,
    )  # fmt: skip
    state = sc.run([])
    assert state.next_level == 0.5 and state.next_value == 15.0 and not state.finished
    # correct, correct, correct (clipped at 0.2), wrong (reversal), wrong, correct (reversal)
    state = sc.run([True, True, True, False, False, True])
    assert state.levels == pytest.approx([0.5, 0.4, 0.3, 0.2, 0.5, 0.8])
    assert state.reversal_trials == [3, 5]
    assert state.reversal_levels == pytest.approx([0.2, 0.8])
    assert state.next_level == pytest.approx(0.7) and not state.finished
    assert state.threshold == pytest.approx(0.8)
    assert state.threshold_value == pytest.approx(18.0)
    # next wrong answer: third reversal, the track stops.
    state = sc.run([True, True, True, False, False, True, False])
    assert state.finished and state.next_level is None
    assert state.reversal_levels == pytest.approx([0.2, 0.8, 0.7])
    assert state.threshold == pytest.approx(0.75)
    with pytest.raises(ValueError, match="stopped"):
        sc.run([True, True, True, False, False, True, False, True])
    # upper bound and trial limit
    capped = WeightedUpDown(start=0.9, step_down=0.1, upper=1.0, max_trials=2)
    state = capped.run([False, False])
    assert state.levels == pytest.approx([0.9, 1.0]) and state.finished


def test_invalid_configuration():
    with pytest.raises(ValueError):
        WeightedUpDown(target=1.0)
    with pytest.raises(ValueError):
        WeightedUpDown(start=2.0)
    with pytest.raises(ValueError):
        WeightedUpDown(max_reversals=4, discard_reversals=4)


def test_staircase_converges_to_its_target_level():
    thresholds, late = [], []
    for seed in range(20):
        state = run_staircase(STAIRCASE, seed)
        assert len(state.reversal_levels) == 40
        thresholds.append(state.threshold)
        late.extend(state.responses[state.reversal_trials[3] :])
    # Kaernbach 1991: the 3:1 track settles where P(correct) = 0.75.
    assert np.mean(late) == pytest.approx(0.75, abs=0.03)
    assert np.mean(thresholds) == pytest.approx(X75, abs=STAIRCASE.step_down)


def test_fit_recovers_threshold_jnd_and_pse_from_staircases():
    covered = {"x75": 0, "jnd": 0, "pse": 0}
    for seed in range(20):
        state = run_staircase(STAIRCASE, seed)
        fit = fit_psychometric([STAIRCASE.difference(x) for x in state.levels], state.responses)
        for name, truth in (("x75", X75), ("jnd", JND), ("pse", PSE)):
            low, high = getattr(fit, name).ci
            covered[name] += low <= truth <= high
        assert fit.x75.value == pytest.approx(fit.pse.value + fit.jnd.value)
    # 95 % intervals from ~115 trials of a staircase: loose bound on coverage.
    assert all(count >= 16 for count in covered.values()), covered


def test_fit_recovers_pse_and_jnd_with_constant_stimuli():
    levels = np.linspace(-0.3, 0.5, 9)
    covered = {"pse": 0, "jnd": 0}
    for seed in range(20):
        rng = np.random.default_rng(100 + seed)
        n = np.full(levels.size, 14)
        yes = rng.binomial(n, sps.norm.cdf((levels - PSE) / SIGMA_2AFC))
        fit = fit_psychometric(levels, yes, trials=n)
        for name, truth in (("pse", PSE), ("jnd", JND)):
            low, high = getattr(fit, name).ci
            covered[name] += low <= truth <= high
    assert all(count >= 16 for count in covered.values()), covered


def _negative_log_likelihood(params, x, y, n, cdf):
    p = np.clip(cdf(params[0] + params[1] * x), 1e-12, 1 - 1e-12)
    return -np.sum(y * np.log(p) + (n - y) * np.log(1 - p))


@pytest.mark.parametrize(
    ("link", "cdf"),
    [("probit", sps.norm.cdf), ("logit", lambda e: 1 / (1 + np.exp(-e)))],
)
def test_glm_matches_direct_maximum_likelihood(link, cdf):
    x = np.array([-0.2, 0.0, 0.1, 0.2, 0.3, 0.5])
    n = np.array([10, 12, 15, 15, 12, 10], dtype=float)
    y = np.array([1, 3, 7, 9, 10, 10])
    fit = fit_psychometric(x, y, trials=n, link=link)
    opt = optimize.minimize(
        _negative_log_likelihood, x0=[0.0, 1.0], args=(x, y, n, cdf), method="BFGS",
        options={"gtol": 1e-9},
    )  # fmt: skip
    assert fit.intercept == pytest.approx(opt.x[0], abs=1e-4)
    assert fit.slope == pytest.approx(opt.x[1], rel=1e-4)
    # Covariance: inverse of the expected (Fisher) information Xᵀ W X at the optimum, with
    # W = n·f(η)² / (p(1 − p)) and f the density of the link's distribution (numerically).
    eta = opt.x[0] + opt.x[1] * x
    p = cdf(eta)
    dens = (cdf(eta + 1e-6) - cdf(eta - 1e-6)) / 2e-6
    w = n * dens**2 / (p * (1 - p))
    design = np.column_stack([np.ones_like(x), x])
    information = design.T @ (w[:, None] * design)
    assert np.asarray(fit.covariance) == pytest.approx(np.linalg.inv(information), rel=1e-3)
    # PSE and its delta-method SE by hand.
    a, b = fit.intercept, fit.slope
    cov = np.asarray(fit.covariance)
    grad = np.array([-1 / b, a / b**2])
    assert fit.pse.value == pytest.approx(-a / b)
    assert fit.pse.se == pytest.approx(math.sqrt(grad @ cov @ grad))
    assert fit.probability(fit.pse.value) == pytest.approx(0.5)
    assert fit.probability(fit.x75.value) == pytest.approx(0.75)
    assert fit.level_at(0.75).value == pytest.approx(fit.x75.value)


def test_per_trial_and_pooled_inputs_agree():
    x = [0.0, 0.0, 0.2, 0.2, 0.2, 0.4, 0.4, 0.4, 0.0, 0.4]
    r = [0, 1, 1, 0, 1, 1, 1, 0, 0, 1]
    pooled = fit_psychometric([0.0, 0.2, 0.4], [1, 2, 3], trials=[3, 3, 4])
    per_trial = fit_psychometric(x, r)
    assert per_trial.intercept == pytest.approx(pooled.intercept)
    assert per_trial.slope == pytest.approx(pooled.slope)
    assert per_trial.n_trials == 10 and per_trial.n_levels == 3


def test_unfittable_responses_raise():
    with pytest.raises(ValueError, match="separate"):
        fit_psychometric([0.0, 0.1, 0.2, 0.3], [0, 0, 1, 1])
    with pytest.raises(ValueError, match="separate"):  # quasi-complete: one mixed level
        fit_psychometric([0.0, 0.1, 0.2], [0, 2, 4], trials=[4, 4, 4])
    with pytest.raises(ValueError, match="separate"):  # decreasing
        fit_psychometric([0.0, 0.1, 0.2], [4, 4, 0], trials=[4, 4, 4])
    two_mixed = fit_psychometric([0.0, 0.1, 0.2, 0.3], [0, 1, 3, 4], trials=[4, 4, 4, 4])
    assert two_mixed.slope > 0
    with pytest.raises(ValueError, match="equal"):
        fit_psychometric([0.0, 0.1], [1, 1])
    with pytest.raises(ValueError, match="not positive"):
        fit_psychometric([0.0, 0.2, 0.4], [8, 5, 2], trials=[10, 10, 10])


# The staircase of a JND session (the API tests' design): standard 0.04, comparison 0.24, a 2-AFC
# evaluator whose JND is 0.05 (P(right | x) = Φ(x/σ), so the PSE is 0), tracks of 12 reversals
# (about 35 trials), three of them pooled as the session's panel fit pools its evaluators.
POOLED = WeightedUpDown(
    target=0.75, start=0.6, step_down=0.05, max_reversals=12, discard_reversals=2,
    standard=0.04, comparison=0.24,
)  # fmt: skip
POOLED_JND = 0.05
POOLED_SIGMA = POOLED_JND / float(sps.norm.ppf(0.75))


def _pooled_track(rng: np.random.Generator, tracks: int) -> tuple[list[float], list[bool]]:
    x: list[float] = []
    y: list[bool] = []
    for _ in range(tracks):
        responses: list[bool] = []
        while not (state := POOLED.run(responses)).finished:
            assert state.next_level is not None
            difference = POOLED.difference(state.next_level)
            responses.append(bool(rng.random() < sps.norm.cdf(difference / POOLED_SIGMA)))
        x += [POOLED.difference(level) for level in state.levels]
        y += responses
    return x, y


def test_the_pooled_jnd_interval_covers_the_true_jnd_as_often_as_stated():
    """Fieller's 95 % interval of the pooled fit's JND, over 200 seeded simulated panels:
    the coverage lies within the binomial range of a true 95 % (the delta method's symmetric
    interval covered 153 of these 200)."""
    rng = np.random.default_rng(2027)
    runs = covered = 0
    widths = []
    for _ in range(200):
        x, y = _pooled_track(rng, 3)
        try:
            fit = fit_psychometric(x, y)
        except ValueError:  # separated answers: no fit (rare)
            continue
        runs += 1
        low, high = fit.jnd.ci
        covered += low <= POOLED_JND <= high
        widths.append(high - low)
        assert low < fit.jnd.value < high
    assert runs >= 190
    # 99.9 % of the coverage counts of a true 95 % interval over `runs` panels lie in here
    lowest, highest = np.asarray(sps.binom.ppf([0.0005, 0.9995], runs, 0.95), dtype=float)
    assert lowest <= covered <= highest, (covered, runs, lowest, highest)
    assert np.median(widths) < 2 * POOLED_JND  # and the interval says something


def test_fieller_interval_of_a_ratio():
    # JND = c/b with c known: Fieller's interval is the slope's Wald interval inverted
    z = float(sps.norm.ppf(0.975))
    low, high = fieller(0.6745, 13.5, 0.0, 0.0, 2.0**2, z)
    assert (low, high) == pytest.approx((0.6745 / (13.5 + 2 * z), 0.6745 / (13.5 - 2 * z)))
    # a ratio of two correlated estimates: the ends solve (n − θd)² = z²·Var(n − θd)
    n, d, v_nn, v_nd, v_dd = 1.2, 3.0, 0.04, 0.01, 0.09
    low, high = fieller(n, d, v_nn, v_nd, v_dd, z)
    for theta in (low, high):
        assert (n - theta * d) ** 2 == pytest.approx(
            z**2 * (v_nn - 2 * theta * v_nd + theta**2 * v_dd)
        )
    assert low < n / d < high
    # a denominator that is not significant: unbounded on the side of the estimate
    low, high = fieller(0.6745, 1.0, 0.0, 0.0, 1.0, z)
    assert low == pytest.approx(0.6745 / (1.0 + z)) and high == math.inf
    assert fieller(1.0, 0.1, 4.0, 0.0, 1.0, z) == (-math.inf, math.inf)
