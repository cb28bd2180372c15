"""Personalization (dissertation §6.2, eq. 6.8–6.9): fit a method's scalar parameter per subject.

The rationality index β of RBII-2 is fitted per subject as

    β* = argmin_β L(β),   L(β) = (1/M) Σ_trajectories (1/N_j) Σ_k −log clip(b_k(g_true,k; β), 1e-15, 1)
                                                                                          (eq. 6.8–6.9)

where b_k is the RBII-2 belief after step k: eq. 6.9 averages the log-loss over each of the subject's M
training trajectories (its N_j steps with a known true goal) and then over the trajectories
(`RationalityConfig.average = "trials"`, the default); ``"steps"`` pools every step of every trial
instead (a choice: longer trials weigh more). The same machinery (`fit_scalar`) fits any scalar
parameter of any probabilistic method by name (β, κ, Δ). The modules:

- `config`: `RationalityConfig` (TOML ``[fit_beta]``), `FitError`, `LOSS_CLIP`.
- `evaluate`: the loss — `step_losses` (eq. 6.8), `mean_loss` (eq. 6.9) and `RowEvaluator`, which
  evaluates rows (trial, value) through the batched engine (for RBII its own recursion
  `inference.rbii.rbii_filter` in its log-loss mode, found through the `FeatureMethod` / `LossMethod`
  protocols of `inference.base`): no formula is repeated here.
- `search`: `golden_section`, a vectorised golden-section search (one objective batch per iteration
  for all problems).
- `fit`: `fit_scalar` / `fit_betas` / `fit_beta`: (1) **grid** — the parameter's log-spaced grid (for β:
  [1e-2, 1e2], `grid_points` points; a choice of ours, the source names no search range), every
  (subject, trial, candidate) one row of one batched pass; (2) **refinement** — golden-section search
  on ln value over the two grid cells around the grid minimum, every subject's bracket in one array,
  each iteration one batched engine pass; (3) **at_bound** — the value lies within `bound_tol` (in ln
  value) of a grid end (without refinement: the grid minimum is an end point). Also `score_values`
  and `leave_one_out_reference` for ``--compare``.
- `bootstrap`: the seeded percentile interval over trials; every replicate is fitted by the same grid
  + golden-section estimator, its losses interpolated between the points the subject's fit evaluated.

Degenerate input: a trial whose user command never leaves the dead-band carries no action
observation; it contributes nothing and is counted (`n_trials_without_input`); a trial with no step of
known true goal is counted in `n_trials_without_goal`. A subject with no usable trial gets a fit with
NaN values (`fit_beta` raises `FitError`); a NaN interval says why in `ci_note`.

Pure numpy/scipy: no file I/O. The paired own-β*-vs-¬β* tests are in `sa_cli.stats.paired`.
"""

from __future__ import annotations

from sa_cli.algorithms.rationality.bootstrap import (
    Interval,
    bootstrap_interval,
    bootstrap_weights,
    replicate_minimisers,
    subject_seed,
    weighted_curves,
)
from sa_cli.algorithms.rationality.config import LOSS_CLIP, FitError, ProgressFn, RationalityConfig
from sa_cli.algorithms.rationality.evaluate import RowEvaluator, has_input, mean_loss, step_losses, usable_trials
from sa_cli.algorithms.rationality.fit import (
    BetaFit,
    ScalarFit,
    fit_beta,
    fit_betas,
    fit_scalar,
    leave_one_out_reference,
    score_values,
)
from sa_cli.algorithms.rationality.search import GoldenResult, golden_section

__all__ = [
    "LOSS_CLIP", "BetaFit", "FitError", "GoldenResult", "Interval", "ProgressFn", "RationalityConfig", "RowEvaluator",
    "ScalarFit", "bootstrap_interval", "bootstrap_weights", "fit_beta", "fit_betas", "fit_scalar", "golden_section",
    "has_input", "leave_one_out_reference", "mean_loss", "replicate_minimisers", "score_values", "step_losses",
    "subject_seed", "usable_trials", "weighted_curves",
]
