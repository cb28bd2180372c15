"""``logged``: the goal probabilities a recording logged online, replayed as if a method had computed them.

A recording that logged its online predictor's belief (HARMONIC's ``p_goal_i`` columns of
``assistance_info.csv``; ``/sa/assistance`` belief in sa recordings) carries it as ``Trial.belief``, which
`TrialBatch.from_trials` pads into ``batch.belief``. This method emits it unchanged, so every metric and
``sa infer compare RUN --against logged`` treat the robot's own online estimate like any replayed method.

Steps before the first logged belief (NaN) get the uniform belief over the trial's goals (the prior every
method starts from; choice). A row whose sum differs from 1 by more than `RENORMALIZE_TOL` (e.g. after a
null morsel's column was dropped) is renormalised over the trial's goals; rows that already sum to 1 are
emitted bit-for-bit. It cannot run online (there is nothing recorded to replay in a simulation).
"""

from __future__ import annotations

from typing import NoReturn

import numpy as np

from sa_cli.algorithms.inference.base import MethodParams, register
from sa_cli.algorithms.inference.batch import TrialBatch
from sa_cli.algorithms.inference.config import InferenceConfig
from sa_cli.algorithms.inference.result import MethodResult, finish
from sa_cli.data import BoolArray, FloatArray
from sa_cli.errors import ConfigError, SchemaError

RENORMALIZE_TOL = 1e-9


def logged_probabilities(belief: FloatArray, goal_mask: BoolArray) -> FloatArray:
    """(B, T, G) probabilities from logged beliefs: NaN rows → uniform, rows off 1 renormalised, padding 0.

    Args:
        belief: (B, T, G) logged beliefs (NaN where nothing was logged).
        goal_mask: (B, G) valid goals.
    """
    mask = np.broadcast_to(goal_mask[:, None, :], belief.shape)
    p = np.where(mask, belief, 0.0)
    missing = np.any(np.isnan(p), axis=-1, keepdims=True)
    n = np.maximum(goal_mask.sum(axis=-1), 1)[:, None, None]
    p = np.where(missing, np.where(mask, 1.0 / n, 0.0), p)
    p = np.clip(p, 0.0, None)
    total = p.sum(axis=-1, keepdims=True)
    off = np.abs(total - 1.0) > RENORMALIZE_TOL
    return np.where(off & (total > 0), p / np.where(total > 0, total, 1.0), p)


class Logged:
    """The recording's own online belief (registered as ``logged``)."""

    name = "logged"
    probabilistic = True

    def start(self, goals: FloatArray, goal_mask: BoolArray, cfg: InferenceConfig, params: MethodParams) -> NoReturn:
        """Not available: a simulation has no logged belief to replay.

        Raises:
            ConfigError: always.
        """
        raise ConfigError("method 'logged' replays recorded beliefs and cannot run online")

    def run(self, batch: TrialBatch, cfg: InferenceConfig, params: MethodParams) -> MethodResult:
        """The logged beliefs of every trial.

        Raises:
            SchemaError: some trial of the batch logged no belief (named by its batch position).
        """
        belief = batch.belief
        has = np.zeros(batch.n_trials, bool) if belief is None else np.any(
            ~np.isnan(belief) & batch.valid[:, :, None] & batch.goal_mask[:, None, :], axis=(1, 2))
        if not has.all():
            lacking = np.flatnonzero(~has)
            raise SchemaError(
                f"method 'logged': {lacking.size} of {batch.n_trials} trial(s) logged no online belief "
                f"(batch position(s) {', '.join(map(str, lacking[:5].tolist()))}{' ...' if lacking.size > 5 else ''}); "
                "'logged' needs recordings with logged p(goal) (HARMONIC p_goal_i, sa /sa/assistance belief)")
        assert belief is not None
        p = logged_probabilities(belief, batch.goal_mask)
        with np.errstate(divide="ignore"):
            logs = np.log(p)
        return finish(p, logs, batch, True)


register(Logged())
