"""`MethodResult`, the output of a method over a batch, and how it is assembled from per-step scores.

`finish` zeroes padding and computes g* and C (`top_two`, eq. 6.6); `run_by_steps` is the generic
batched run that drives a `Stepper` over the time axis in lock-step (what a method gets for free when
it only writes ``start``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sa_cli.algorithms.inference.batch import TrialBatch
from sa_cli.algorithms.inference.steps import Stepper
from sa_cli.data import BoolArray, FloatArray, IntArray


@dataclass(frozen=True, eq=False)
class MethodResult:
    """Per-step output of one method over a batch.

    Attributes:
        probs_or_scores: (B, T, G) goal probabilities (or Amnesic scores); 0 for padding goals/steps.
        predicted_goal: (B, T) int g* (-1 at padding steps or when a trial has no goals).
        confidence: (B, T) C = top − second (eq. 6.6; 1 with a single goal; 0 at padding).
        probabilistic: whether `probs_or_scores` are probabilities (log-loss is defined).
        log_probs: (B, T, G) natural-log probabilities (-inf for padding goals) when probabilistic.
    """

    probs_or_scores: FloatArray
    predicted_goal: IntArray
    confidence: FloatArray
    probabilistic: bool
    log_probs: FloatArray | None = None


def top_two(scores: FloatArray, goal_mask: BoolArray) -> tuple[IntArray, FloatArray]:
    """g* = argmax over valid goals (lowest index on ties; -1 with no goal) and C = top − second.

    C is 1 when a trial has exactly one goal and 0 when it has none (eq. 6.6).

    Args:
        scores: (..., G) probabilities or scores.
        goal_mask: (..., G) bool.

    Returns:
        (predicted (...,) int64, confidence (...,) float).
    """
    masked = np.where(goal_mask, scores, -np.inf)
    n = goal_mask.sum(axis=-1)
    pred = np.argmax(masked, axis=-1)
    if masked.shape[-1] >= 2:
        part = -np.partition(-masked, 1, axis=-1)
        top, second = part[..., 0], part[..., 1]
    else:
        top = masked[..., 0] if masked.shape[-1] else np.zeros(masked.shape[:-1])
        second = np.full_like(top, -np.inf)
    with np.errstate(invalid="ignore"):
        conf = np.where(n >= 2, top - second, np.where(n == 1, 1.0, 0.0))
    pred = np.where(n >= 1, pred, -1).astype(np.int64)
    return pred, conf.astype(float)


def finish(
    scores: FloatArray, log_probs: FloatArray | None, batch: TrialBatch, probabilistic: bool
) -> MethodResult:
    """Zero padding, compute g* and C, and pack a `MethodResult`."""
    mask = batch.goal_mask[:, None, :] & batch.valid[:, :, None]
    scores = np.where(mask, scores, 0.0)
    pred, conf = top_two(scores, np.broadcast_to(batch.goal_mask[:, None, :], scores.shape))
    pred = np.where(batch.valid, pred, -1)
    conf = np.where(batch.valid, conf, 0.0)
    if log_probs is not None:
        log_probs = np.where(mask, log_probs, -np.inf)
    return MethodResult(scores, pred, conf, probabilistic, log_probs if probabilistic else None)


def run_by_steps(start: Callable[[], Stepper], batch: TrialBatch, probabilistic: bool) -> MethodResult:
    """Generic batched run: drive a `Stepper` over the batch's time axis in lock-step.

    Args:
        start: creates the stepper for this batch.
        batch: the padded batch.
        probabilistic: whether the stepper returns log-probabilities.

    Returns:
        The `MethodResult` (padding steps zeroed).
    """
    stepper = start()
    b, t_len, g = batch.n_trials, batch.n_steps_max, batch.n_goals_max
    scores = np.zeros((b, t_len, g))
    logs = np.full((b, t_len, g), -np.inf) if probabilistic else None
    for k in range(t_len):
        out = stepper.step(batch.step_input(k))
        scores[:, k] = out.scores
        if logs is not None and out.log_probs is not None:
            logs[:, k] = out.log_probs
    return finish(scores, logs, batch, probabilistic)
