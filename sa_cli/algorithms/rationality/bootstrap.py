"""The percentile bootstrap over trials of a fitted scalar (the interval of `ScalarFit`).

A replicate resamples the subject's trials with replacement (multinomial weights) and is fitted by the
*same* estimator as the subject: the grid minimum of its curve, then (with ``refine``) the golden-section
search of `search.golden_section` on ln value over the two grid cells around it, with the same `xatol`
and the same "keep the grid point unless the refined loss is lower" rule. Re-running the engine for
every replicate's points would cost ~15 engine passes per replicate, so a replicate's loss at a point
comes from per-trial curves interpolated between the points the subject's own fit evaluated: each
trial's summed loss as a not-a-knot cubic spline in ln value through the grid and every golden-section
point of the subject's fit (`scipy.interpolate.CubicSpline`). At those points the spline is the engine's
value, so a replicate that happens to weigh every trial once retraces the fit's search and gives β*
exactly; elsewhere the interpolation error is small (measured against engine re-runs in
tests/test_rationality_bootstrap.py).
"""

from __future__ import annotations

import zlib
from collections.abc import Hashable
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from sa_cli.algorithms.rationality.config import Average, RationalityConfig
from sa_cli.algorithms.rationality.search import golden_section
from sa_cli.data import FloatArray, IntArray

NOTE_NO_BOOTSTRAP = "no interval: fit_beta.bootstrap = 0"
NOTE_ONE_TRIAL = "no interval: one usable trial (the bootstrap over trials needs at least 2)"
NOTE_NO_TRIAL = "no interval: no usable trial"


@dataclass(frozen=True)
class Interval:
    """A bootstrap interval; `note` says why it is NaN (empty when it is finite)."""

    low: float
    high: float
    note: str = ""


def subject_seed(seed: int, key: Hashable) -> np.random.SeedSequence:
    """Child seed of one subject: independent of which other subjects are fitted (stable hash of key)."""
    return np.random.SeedSequence([int(seed), zlib.crc32(str(key).encode())])


def bootstrap_weights(n_trials: int, n_replicates: int, seed: np.random.SeedSequence) -> FloatArray:
    """(n_replicates, n_trials) multinomial counts of each trial in each replicate (seeded)."""
    rng = np.random.default_rng(seed)
    counts = rng.multinomial(n_trials, np.full(n_trials, 1.0 / n_trials), size=n_replicates)
    return np.asarray(counts, dtype=float)


def weighted_curves(
    weights: FloatArray, trial_loss: FloatArray, trial_steps: FloatArray, average: Average | str
) -> FloatArray:
    """(R, n) mean log-loss of each replicate from (n_trials, n) per-trial summed losses (eq. 6.9).

    ``"trials"``: Σ_i w_i (S_i / N_i) / n_trials; ``"steps"``: Σ_i w_i S_i / Σ_i w_i N_i.
    """
    steps = np.asarray(trial_steps, dtype=float)
    if average == "steps":
        pooled: FloatArray = (weights @ trial_loss) / (weights @ steps)[:, None]
        return pooled
    per_trial: FloatArray = (weights @ (trial_loss / steps[:, None])) / steps.size
    return per_trial


def replicate_minimisers(
    log_grid: FloatArray, grid_loss: FloatArray, trial_steps: FloatArray, weights: FloatArray, rcfg: RationalityConfig,
    knots: FloatArray | None = None, knot_loss: FloatArray | None = None,
) -> FloatArray:
    """ln-minimiser of every replicate, by the fit's own estimator (grid, then golden section).

    Args:
        log_grid: (n,) ln of the grid.
        grid_loss: (n_trials, n) summed log-loss per trial and grid point (engine values).
        trial_steps: (n_trials,) valid steps per trial.
        weights: (R, n_trials) replicate weights.
        rcfg: `refine`, `xatol`, `average`.
        knots / knot_loss: (K,) further ln values the fit evaluated and (n_trials, K) their summed losses.

    Returns:
        (R,) ln value per replicate.
    """
    curves = weighted_curves(weights, grid_loss, trial_steps, rcfg.average)
    j = np.argmin(curves, axis=1)
    best: FloatArray = log_grid[j].astype(float)
    if not rcfg.refine:
        return best
    best_loss = curves[np.arange(curves.shape[0]), j]
    n_grid = log_grid.size
    xs, ys = log_grid, grid_loss
    if knots is not None and knot_loss is not None and knots.size:
        xs = np.concatenate([log_grid, knots])
        ys = np.concatenate([grid_loss, knot_loss], axis=1)
    order = np.argsort(xs, kind="stable")
    xs, ys = xs[order], ys[:, order]
    keep = np.concatenate([[True], np.diff(xs) > 0])
    spline = CubicSpline(xs[keep], ys[:, keep], axis=1)

    def objective(problems: IntArray, x: FloatArray) -> FloatArray:
        s = np.asarray(spline(x), dtype=float)  # (n_trials, m): each trial's loss at each replicate's point
        w = weights[problems]
        if rcfg.average == "steps":
            out: FloatArray = np.einsum("mi,im->m", w, s) / (w @ trial_steps)
        else:
            out = np.einsum("mi,im->m", w, s / trial_steps[:, None]) / trial_steps.size
        return out

    res = golden_section(log_grid[np.maximum(j - 1, 0)], log_grid[np.minimum(j + 1, n_grid - 1)], objective,
                         rcfg.xatol)
    better = np.isfinite(res.fun) & (res.fun <= best_loss)
    return np.where(better, res.x, best)


def bootstrap_interval(
    log_grid: FloatArray, grid_loss: FloatArray, trial_steps: FloatArray | IntArray, rcfg: RationalityConfig,
    seed: np.random.SeedSequence, knots: FloatArray | None = None, knot_loss: FloatArray | None = None,
) -> Interval:
    """Percentile bootstrap interval over trials of the fitted value (see the module docstring).

    Args:
        log_grid: (n,) ln of the grid.
        grid_loss: (n_trials, n) summed log-loss per trial and grid point.
        trial_steps: (n_trials,) valid steps per trial.
        rcfg: options (`bootstrap`, `ci`, `average`, `refine`, `xatol`).
        seed: the subject's seed.
        knots / knot_loss: the fit's golden-section points (ln) and their per-trial summed losses.

    Returns:
        The `Interval` (in value, not ln); NaN with a `note` with fewer than two trials or no bootstrap.
    """
    n_trials = grid_loss.shape[0]
    nan = float("nan")
    if n_trials == 0:
        return Interval(nan, nan, NOTE_NO_TRIAL)
    if rcfg.bootstrap == 0:
        return Interval(nan, nan, NOTE_NO_BOOTSTRAP)
    if n_trials < 2:
        return Interval(nan, nan, NOTE_ONE_TRIAL)
    weights = bootstrap_weights(n_trials, rcfg.bootstrap, seed)
    steps = np.asarray(trial_steps, dtype=float)
    logs = replicate_minimisers(log_grid, grid_loss, steps, weights, rcfg, knots, knot_loss)
    lo, hi = np.quantile(logs, [(1 - rcfg.ci) / 2, (1 + rcfg.ci) / 2])
    return Interval(float(np.exp(lo)), float(np.exp(hi)))
