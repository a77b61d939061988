"""Adaptive thresholds: the weighted up-down staircase and the psychometric-function fit.

The staircase scales one parameter between a *standard* (level 0) and a *comparison* (level 1):
the stimulus of a trial is ``standard + level·(comparison − standard)``, so the level is the
fraction of the standard-to-comparison difference presented. After each answer the level moves
down by ``step_down`` (correct: make it harder) or up by ``step_up`` (incorrect), with
``step_up / step_down = p / (1 − p)`` for the target probability p: at the level where the
answer is correct with probability p the expected step is zero, so the track converges there
(Kaernbach 1991, "Simple adaptive testing with the weighted up-down method", Perception &
Psychophysics 49). For a 2-AFC ("which one has more jerk?") and p = 0.75, ``step_up =
3·step_down``.

The state is a pure function of the answers so far (:meth:`WeightedUpDown.run`): a web session
stores the answers and asks for the next level.

:func:`fit_psychometric` fits ``P(response | x) = F(a + b·x)`` (F the standard normal or
logistic CDF) to the trials by a binomial GLM (statsmodels) and reports the point of subjective
equality, the just-noticeable difference and the 75 % level, each a ratio of the GLM's
coefficients, with Fieller's confidence intervals from the GLM covariance (and delta-method
standard errors).
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import stats as sps

Link = Literal["probit", "logit"]


@dataclass(frozen=True)
class StaircaseState:
    """Where a staircase stands after the answers given (see :meth:`WeightedUpDown.run`)."""

    levels: list[float]
    """Level of each answered trial, in order."""
    responses: list[bool]
    next_level: float | None
    """Level of the next trial; None once finished."""
    next_value: float | None
    """Parameter value of the next trial (standard + level·(comparison − standard))."""
    reversal_trials: list[int]
    """0-based indices of the trials at which the direction changed."""
    reversal_levels: list[float]
    finished: bool
    threshold: float | None
    """Mean level of the reversals after the discarded ones; None until one is counted."""
    threshold_value: float | None
    """``threshold`` as a parameter value."""


@dataclass(frozen=True)
class WeightedUpDown:
    """Kaernbach's (1991) weighted up-down staircase on a level between standard and comparison.

    ``target`` is the probability correct to converge to (0.75 for a 2-AFC threshold);
    ``step_down`` the step after a correct answer (``step_up`` follows from the target); the
    level stays within ``[lower, upper]`` (a step past a bound stops at it). The track stops
    after ``max_reversals`` reversals or ``max_trials`` trials, whichever comes first. The
    threshold is the mean level at the reversals, without the first ``discard_reversals``
    (the approach from the start level).
    """

    target: float = 0.75
    start: float = 1.0
    step_down: float = 0.05
    lower: float = 0.0
    upper: float = 1.0
    max_reversals: int = 12
    max_trials: int = 200
    discard_reversals: int = 2
    standard: float = 0.0
    comparison: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 < self.target < 1.0:
            raise ValueError("target must lie strictly between 0 and 1")
        if not self.step_down > 0.0:
            raise ValueError("step_down must be > 0")
        if not self.lower <= self.start <= self.upper:
            raise ValueError("need lower <= start <= upper")
        if self.max_reversals < 1 or self.max_trials < 1:
            raise ValueError("max_reversals and max_trials must be >= 1")
        if not 0 <= self.discard_reversals < self.max_reversals:
            raise ValueError("need 0 <= discard_reversals < max_reversals")

    @property
    def step_up(self) -> float:
        """Step after an incorrect answer: ``step_down · target / (1 − target)``."""
        return self.step_down * self.target / (1.0 - self.target)

    def value(self, level: float) -> float:
        """Parameter value at ``level``: ``standard + level·(comparison − standard)``."""
        return self.standard + level * (self.comparison - self.standard)

    def difference(self, level: float) -> float:
        """Stimulus difference from the standard at ``level`` (parameter units)."""
        return level * (self.comparison - self.standard)

    def run(self, responses: Sequence[bool]) -> StaircaseState:
        """Replay the answers (True = correct) and return the state, with the next level.

        Raises ``ValueError`` if answers continue past the stop rule.
        """
        level = float(self.start)
        levels: list[float] = []
        reversal_trials: list[int] = []
        reversal_levels: list[float] = []
        direction = 0
        answered: list[bool] = []
        for i, response in enumerate(responses):
            if self._finished(i, len(reversal_trials)):
                raise ValueError(f"the staircase stopped after {i} trials; more answers given")
            correct = bool(response)
            levels.append(level)
            answered.append(correct)
            step_direction = -1 if correct else 1
            if direction and step_direction != direction:
                reversal_trials.append(i)
                reversal_levels.append(level)
            direction = step_direction
            step = -self.step_down if correct else self.step_up
            level = min(self.upper, max(self.lower, level + step))
        finished = self._finished(len(levels), len(reversal_trials))
        counted = reversal_levels[self.discard_reversals :]
        threshold = float(np.mean(counted)) if counted else None
        return StaircaseState(
            levels=levels,
            responses=answered,
            next_level=None if finished else level,
            next_value=None if finished else self.value(level),
            reversal_trials=reversal_trials,
            reversal_levels=reversal_levels,
            finished=finished,
            threshold=threshold,
            threshold_value=None if threshold is None else self.value(threshold),
        )

    def _finished(self, trials: int, reversals: int) -> bool:
        return reversals >= self.max_reversals or trials >= self.max_trials


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its standard error and two-sided confidence interval."""

    value: float
    se: float
    """Delta-method standard error."""
    ci: tuple[float, float]
    """Fieller's interval; an end is infinite where the slope is not significantly positive
    (the interval is then unbounded on that side)."""


@dataclass(frozen=True)
class PsychometricFit:
    """A fitted psychometric function ``P(x) = F(intercept + slope·x)``.

    ``pse``: x at P = 0.5 (``−a/b``), the point of subjective equality (for a 2-AFC with a
    physically stronger comparison, the stimulus bias). ``jnd``: half the 25–75 % spread,
    ``F⁻¹(0.75)/b``. ``x75``: x at P = 0.75, ``(F⁻¹(0.75) − a)/b`` = pse + jnd: the 2-AFC
    threshold the 3:1 staircase converges to. Each is a ratio ``(c − k·a)/b`` of the GLM's
    coefficients (c = F⁻¹(p), k = 1, or k = 0 for the JND): its confidence interval is
    Fieller's, from the GLM's covariance Σ of (a, b), the θ with
    ``(N − θ·b)² ≤ z²·Var(N − θ·b)`` for the numerator N = c − k·a, which unlike the delta
    method's symmetric ``g ± z·se`` follows the skew of a ratio whose denominator (the slope)
    is uncertain; ``se`` is the delta method's ``√(∇gᵀ Σ ∇g)``.
    """

    link: str
    intercept: float
    slope: float
    covariance: list[list[float]]
    n_trials: int
    n_levels: int
    confidence: float
    pse: Estimate
    jnd: Estimate
    x75: Estimate
    deviance: float

    def probability(self, x: float) -> float:
        """Fitted probability of the response at stimulus ``x``."""
        eta = self.intercept + self.slope * float(x)
        return float(_cdf(self.link, eta))

    def level_at(self, probability: float) -> Estimate:
        """Stimulus at which the fitted probability equals ``probability``, with its CI."""
        return _quantile_estimate(
            self.link,
            self.intercept,
            self.slope,
            np.asarray(self.covariance),
            probability,
            self.confidence,
        )


def _cdf(link: str, eta: float | np.ndarray) -> float | np.ndarray:
    if link == "probit":
        normal: float | np.ndarray = sps.norm.cdf(eta)
        return normal
    logistic: np.ndarray = 1.0 / (1.0 + np.exp(-np.asarray(eta)))
    return logistic


def _ppf(link: str, p: float) -> float:
    if link == "probit":
        return float(sps.norm.ppf(p))
    return math.log(p / (1.0 - p))


def _quantile_estimate(
    link: str, a: float, b: float, cov: np.ndarray, p: float, confidence: float
) -> Estimate:
    if not 0.0 < p < 1.0:
        raise ValueError("probability must lie strictly between 0 and 1")
    return _ratio_estimate(_ppf(link, p), 1.0, b, a, cov, confidence)


def _ratio_estimate(
    c: float, k: float, b: float, a: float, cov: np.ndarray, confidence: float
) -> Estimate:
    """``θ = (c − k·a)/b`` with its delta-method SE and Fieller's interval (the class
    docstring of :class:`PsychometricFit`)."""
    numerator = c - k * a
    value = numerator / b
    grad = np.array([-k / b, -numerator / b**2])
    se = float(math.sqrt(max(0.0, float(grad @ cov @ grad))))
    z = float(sps.norm.ppf(0.5 + confidence / 2.0))
    v_nn = k * k * float(cov[0, 0])
    v_nb = -k * float(cov[0, 1])
    v_bb = float(cov[1, 1])
    return Estimate(float(value), se, fieller(numerator, b, v_nn, v_nb, v_bb, z))


def fieller(
    numerator: float, denominator: float, v_nn: float, v_nd: float, v_dd: float, z: float
) -> tuple[float, float]:
    """Fieller's interval for the ratio ``numerator / denominator`` of two estimates with
    variances ``v_nn``, ``v_dd`` and covariance ``v_nd``, at the normal quantile ``z``: the θ
    with ``(n − θ·d)² ≤ z²·(v_nn − 2θ·v_nd + θ²·v_dd)``. Bounded when the denominator is
    significant (``d² > z²·v_dd``); otherwise the unbounded part that holds the estimate, with
    an infinite end (the whole line if no θ is excluded)."""
    n, d = numerator, denominator
    quad = d * d - z * z * v_dd
    half = n * d - z * z * v_nd
    const = n * n - z * z * v_nn
    disc = half * half - quad * const
    if quad > 0.0:
        root = math.sqrt(max(0.0, disc))
        return ((half - root) / quad, (half + root) / quad)
    if quad == 0.0 or disc < 0.0:
        return (-math.inf, math.inf)
    root = math.sqrt(disc)
    low, high = sorted(((half - root) / quad, (half + root) / quad))
    estimate = n / d
    return (high, math.inf) if estimate >= high else (-math.inf, low)


def _separated(successes: np.ndarray, totals: np.ndarray) -> bool:
    """True when the levels (in increasing x) split into all-negative and all-positive ones,
    with at most one mixed level between them, in either direction: complete or
    quasi-complete separation, where the likelihood has no finite maximum."""
    states = "".join(
        "0" if s == 0 else "1" if s == t else "m" for s, t in zip(successes, totals, strict=True)
    )
    return bool(re.fullmatch(r"0*m?1*", states) or re.fullmatch(r"1*m?0*", states))


def fit_psychometric(
    stimulus: Sequence[float] | np.ndarray,
    response: Sequence[float] | np.ndarray,
    trials: Sequence[int] | np.ndarray | None = None,
    link: Link = "probit",
    confidence: float = 0.95,
) -> PsychometricFit:
    """Fit ``P(response | x) = F(a + b·x)`` by a binomial GLM (statsmodels, IRLS).

    Inputs: ``stimulus`` x (the stimulus difference from the standard, e.g. the staircase's
    :meth:`WeightedUpDown.difference` of each trial's level); ``response`` either one 0/1 answer
    per trial (``trials`` None) or, with ``trials``, the number of positive answers out of
    ``trials[i]`` at ``stimulus[i]``. A positive answer is "correct" (2-AFC: the comparison was
    chosen as stronger) or "the comparison felt stronger" (a PSE design with comparisons on
    both sides of the standard). Trials at equal stimuli are pooled (the same likelihood).
    ``link``: ``"probit"`` (Thurstonian: in a 2-AFC with internal noise σ per stimulus,
    ``P = Φ((x − PSE)/(σ√2))``, so ``b = 1/(σ√2)`` and d′(x) = √2·(a + b·x)) or ``"logit"``.

    Output: :class:`PsychometricFit` with the PSE, the JND (half the 25–75 % spread) and x75,
    each with Fieller's interval (the ratio of the GLM's coefficients). Simulated 2-AFC
    staircases (a probit evaluator, a 3:1 weighted up-down track, 400 runs each) covered the
    true JND with the nominal 95 % interval in 94–95 % of runs when three tracks of about 35
    or 105 trials were pooled (the delta method's symmetric interval: 79 % and 87 %), and in
    91 % for a single track of about 105 trials (delta: 78 %); the PSE and x75 in 90–95 %
    (delta: 78–92 %). Raises
    ``ValueError`` when the responses separate perfectly (no finite fit), when there are fewer
    than two stimulus levels, or when the fitted slope is not positive (no threshold exists).
    """
    if link not in ("probit", "logit"):
        raise ValueError("link must be 'probit' or 'logit'")
    x = np.asarray(stimulus, dtype=np.float64)
    y = np.asarray(response, dtype=np.float64)
    n = np.ones_like(x) if trials is None else np.asarray(trials, dtype=np.float64)
    if x.ndim != 1 or x.shape != y.shape or x.shape != n.shape:
        raise ValueError("stimulus, response and trials must be equal-length sequences")
    if np.any(n < 1) or np.any(y < 0) or np.any(y > n):
        raise ValueError("need trials >= 1 and 0 <= response <= trials")
    levels, inverse = np.unique(x, return_inverse=True)
    if levels.size < 2:
        raise ValueError("need at least two stimulus levels")
    successes = np.bincount(inverse, weights=y)
    totals = np.bincount(inverse, weights=n)
    if np.all(successes == 0) or np.all(successes == totals):
        raise ValueError("all responses are equal: no psychometric function can be fitted")

    from statsmodels.genmod import families
    from statsmodels.genmod.generalized_linear_model import GLM
    from statsmodels.tools.sm_exceptions import PerfectSeparationWarning

    if _separated(successes, totals):
        raise ValueError("the responses separate perfectly: no finite fit")
    link_obj = families.links.Probit() if link == "probit" else families.links.Logit()
    exog = np.column_stack([np.ones_like(levels), levels])
    endog = np.column_stack([successes, totals - successes])
    with warnings.catch_warnings():
        # statsmodels' own check compares fitted and observed proportions and also fires on
        # grouped data that merely fit well; separation is settled by _separated above.
        warnings.simplefilter("ignore", PerfectSeparationWarning)
        result = GLM(endog, exog, family=families.Binomial(link=link_obj)).fit()
    a, b = (float(v) for v in result.params)
    cov = np.asarray(result.cov_params(), dtype=np.float64)
    if not b > 0.0:
        raise ValueError(f"fitted slope {b:.4g} is not positive: no threshold")
    c75 = _ppf(link, 0.75)
    return PsychometricFit(
        link=link,
        intercept=a,
        slope=b,
        covariance=cov.tolist(),
        n_trials=int(totals.sum()),
        n_levels=int(levels.size),
        confidence=confidence,
        pse=_quantile_estimate(link, a, b, cov, 0.5, confidence),
        jnd=_ratio_estimate(c75, 0.0, b, a, cov, confidence),
        x75=_quantile_estimate(link, a, b, cov, 0.75, confidence),
        deviance=float(result.deviance),
    )
