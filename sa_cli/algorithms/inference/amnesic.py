"""Amnesic inference (dissertation eq. 6.13): a proximity score that forgets the past.

c(g) = max(0, 1 − d(g)/D), D = 1.0 m (`amnesic.max_distance`). Not probabilistic (no log-loss); its
confidence is the score gap c(g*) − c(g₂) (choice, `amnesic.confidence = "score_gap"`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sa_cli.algorithms.inference.base import MethodParams, distances, register
from sa_cli.algorithms.inference.batch import TrialBatch
from sa_cli.algorithms.inference.config import InferenceConfig
from sa_cli.algorithms.inference.result import MethodResult, finish
from sa_cli.algorithms.inference.steps import StepInput, StepOutput
from sa_cli.data import BoolArray, FloatArray


def amnesic_scores(d: FloatArray, max_distance: float) -> FloatArray:
    """Eq. 6.13: c(g) = max(0, 1 − d/D) for distances d (any shape)."""
    return np.maximum(0.0, 1.0 - d / max_distance)


@dataclass
class AmnesicStepper:
    """Per-step Amnesic estimator (stateless apart from the goals)."""

    goals: FloatArray
    goal_mask: BoolArray
    max_distance: float

    def step(self, obs: StepInput) -> StepOutput:
        """Scores of the current step."""
        s = amnesic_scores(distances(obs.x, self.goals), self.max_distance)
        return StepOutput(np.where(self.goal_mask, s, 0.0))


class Amnesic:
    """The Amnesic method (registered as ``amnesic``)."""

    name = "amnesic"
    probabilistic = False

    def start(
        self, goals: FloatArray, goal_mask: BoolArray, cfg: InferenceConfig, params: MethodParams
    ) -> AmnesicStepper:
        """A per-step estimator."""
        return AmnesicStepper(np.asarray(goals, float), np.asarray(goal_mask, bool), cfg.amnesic.max_distance)

    def run(self, batch: TrialBatch, cfg: InferenceConfig, params: MethodParams) -> MethodResult:
        """All steps at once (the same formula, vectorised over time)."""
        d = distances(batch.x, batch.goals[:, None])
        return finish(amnesic_scores(d, cfg.amnesic.max_distance), None, batch, False)


register(Amnesic())
