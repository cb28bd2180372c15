"""The bootstrap interval of fit-beta: every replicate fitted by the fit's own estimator (grid + golden section).

Regression: with two training trials the fit gave β* = 31.6 while the interval was [28.18, 28.18] — the
replicates took the grid minimum refined by a parabola through three grid points, the fit refined by
Brent, so the replicate that weighs both trials once (half of all replicates) missed β*.
"""

from __future__ import annotations

import numpy as np
import pytest

from sa_cli.algorithms.inference import InferenceConfig
from sa_cli.algorithms.rationality import (
    RationalityConfig,
    RowEvaluator,
    bootstrap_weights,
    fit_betas,
    fit_scalar,
    golden_section,
    replicate_minimisers,
    subject_seed,
    weighted_curves,
)
from sa_cli.algorithms.rationality.bootstrap import NOTE_NO_BOOTSTRAP, NOTE_ONE_TRIAL
from sa_cli.pipelines.fit_beta import fit_beta_trials
from sa_cli.pipelines.fit_beta_synth import rational_subjects

CFG = InferenceConfig()


def _two_trials() -> list:
    # The case of the regression above: two sparse-input training trials, β* high.
    return rational_subjects([20.0], seed=1, n_training=2, n_steps=200, input_every=21, cfg=CFG)


def test_two_trials_interval_holds_beta_star() -> None:
    fit = fit_betas({"s": _two_trials()}, CFG, RationalityConfig())["s"]
    assert fit.beta == pytest.approx(31.6, rel=2e-3)
    assert fit.ci_low <= fit.beta <= fit.ci_high, (fit.ci_low, fit.beta, fit.ci_high)
    assert fit.ci_note == ""


def test_replicate_weighing_every_trial_once_retraces_the_fit() -> None:
    for trials in (_two_trials(), rational_subjects([1.5], seed=3, n_training=4, n_steps=120, cfg=CFG)):
        rcfg = RationalityConfig()
        fit = fit_scalar({"s": trials}, "rbii2", "beta", rcfg.grid(), CFG, rcfg=rcfg)["s"]
        ones = np.ones((1, fit.n_trials))
        got = replicate_minimisers(np.log(fit.grid), fit.trial_loss, fit.trial_steps.astype(float), ones, rcfg,
                                   fit.refine_points, fit.refine_loss)
        assert got[0] == pytest.approx(np.log(fit.value), abs=1e-12)


def test_replicates_agree_with_engine_reruns() -> None:
    # Each replicate by the golden-section search on engine losses (no interpolation) against the
    # interpolated replicates of the bootstrap: the same minimiser within 1e-3 in ln β (0.1 % in β).
    trials = rational_subjects([2.0], seed=7, n_training=4, n_steps=150, cfg=CFG)
    rcfg = RationalityConfig()
    fit = fit_scalar({"s": trials}, "rbii2", "beta", rcfg.grid(), CFG, rcfg=rcfg)["s"]
    weights = bootstrap_weights(fit.n_trials, 24, subject_seed(0, "s"))
    steps = fit.trial_steps.astype(float)
    log_grid = np.log(fit.grid)
    got = replicate_minimisers(log_grid, fit.trial_loss, steps, weights, rcfg, fit.refine_points, fit.refine_loss)

    ev = RowEvaluator(trials, "rbii2", "beta", CFG)
    n = fit.n_trials
    curves = weighted_curves(weights, fit.trial_loss, steps, "trials")
    j = np.argmin(curves, axis=1)

    def objective(problems: np.ndarray, xs: np.ndarray) -> np.ndarray:
        rows = np.tile(np.arange(n), problems.size)
        sums, _ = ev(rows, np.repeat(np.exp(xs), n))
        per_trial = sums.reshape(problems.size, n) / steps
        return np.sum(weights[problems] * per_trial, axis=1) / n

    exact = golden_section(log_grid[j - 1], log_grid[j + 1], objective, rcfg.xatol)
    best = np.where(exact.fun <= curves[np.arange(len(j)), j], exact.x, log_grid[j])
    np.testing.assert_allclose(got, best, atol=1e-3)  # measured: max 3.6e-4


def test_nan_interval_says_why() -> None:
    one = rational_subjects([2.0], seed=4, n_training=1, n_steps=100, cfg=CFG)
    fit = fit_betas({"s": one}, CFG, RationalityConfig(bootstrap=50))["s"]
    assert np.isnan(fit.ci_low) and np.isnan(fit.ci_high) and fit.ci_note == NOTE_ONE_TRIAL
    two = rational_subjects([2.0], seed=4, n_training=2, n_steps=100, cfg=CFG)
    fit = fit_betas({"s": two}, CFG, RationalityConfig(bootstrap=0))["s"]
    assert np.isnan(fit.ci_low) and fit.ci_note == NOTE_NO_BOOTSTRAP
    res = fit_beta_trials(one, CFG, RationalityConfig(bootstrap=50))
    assert res.betas["ci_note"].tolist() == [NOTE_ONE_TRIAL]


def test_without_refinement_replicates_take_the_grid_minimum() -> None:
    trials = rational_subjects([1.0, 3.0], seed=9, n_training=3, n_steps=120, cfg=CFG)
    rcfg = RationalityConfig(refine=False, bootstrap=200)
    fits = fit_scalar({"a": trials[:3], "b": trials[3:]}, "rbii2", "beta", rcfg.grid(), CFG, rcfg=rcfg)
    for key, fit in fits.items():
        assert np.isclose(fit.value, fit.grid, rtol=1e-12, atol=0).any() and fit.refine_points.size == 0
        weights = bootstrap_weights(fit.n_trials, rcfg.bootstrap, subject_seed(rcfg.seed, key))
        logs = replicate_minimisers(np.log(fit.grid), fit.trial_loss, fit.trial_steps.astype(float), weights, rcfg)
        assert np.isin(logs, np.log(fit.grid)).all()
        # the percentile interval of those replicates (np.quantile, linear between order statistics)
        lo, hi = np.exp(np.quantile(logs, [0.025, 0.975]))
        assert (fit.ci_low, fit.ci_high) == pytest.approx((lo, hi), rel=1e-12)
        assert fit.ci_low <= fit.value <= fit.ci_high
