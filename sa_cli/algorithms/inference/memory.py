"""Memory-based inference (Dragan & Srinivasa; dissertation eq. 6.14–6.15).

P(g | ξ_{S→X}) ∝ exp(−s·[C(ξ_{S→X}) + V_g(X) − V_g(S)]) P(g): C is the length of the path travelled
from the start S to the current position X, V_g the straight-line distance to g, P(g) uniform, and
s = 100 m⁻¹ (`memory.scale`): the source's cost *is* the Euclidean distance (s = 1), read with lengths in
centimetres, because per metre the method is never confident on a table top (measured on the simulated
study; docs/methods.md gives the numbers). C(ξ) is the same for every goal, so it cancels exactly in the
normalisation; it is left out of the computed log-weights (adding s·C, which grows with the path, and
subtracting it again in the normaliser would only lose digits). `path_length` is still tracked and
returned for callers that want the unnormalised cost.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sa_cli.algorithms.inference.base import MethodParams, distances, log_normalize, register
from sa_cli.algorithms.inference.batch import TrialBatch
from sa_cli.algorithms.inference.config import InferenceConfig
from sa_cli.algorithms.inference.result import MethodResult, finish
from sa_cli.algorithms.inference.steps import StepInput, StepOutput
from sa_cli.data import BoolArray, FloatArray


def memory_log_posterior(
    path_length: FloatArray, d_now: FloatArray, d_start: FloatArray, scale: float, goal_mask: BoolArray
) -> FloatArray:
    """Eq. 6.14–6.15 in log space with a uniform prior.

    Args:
        path_length: (...,) travelled length C(ξ_{S→X}).
        d_now: (..., G) V_g(X); d_start: (..., G) V_g(S).
        scale: s, 1/m.
        goal_mask: (..., G) bool.

    Returns:
        (..., G) normalised log-probabilities (-inf at padding goals).
    """
    del path_length  # common to every goal: cancels in the normalisation (see the module docstring)
    log_w = -scale * (d_now - d_start)
    return log_normalize(log_w, goal_mask)


@dataclass
class MemoryStepper:
    """Per-step Memory-based estimator: remembers the start position and the path length so far."""

    goals: FloatArray
    goal_mask: BoolArray
    scale: float
    started: BoolArray = field(init=False)
    x_prev: FloatArray = field(init=False)
    path_length: FloatArray = field(init=False)
    d_start: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        b, g = self.goal_mask.shape
        self.started = np.zeros(b, bool)
        self.x_prev = np.zeros((b, 3))
        self.path_length = np.zeros(b)
        self.d_start = np.zeros((b, g))

    def step(self, obs: StepInput) -> StepOutput:
        """Advance active trials by one step."""
        d = distances(obs.x, self.goals)
        first = obs.active & ~self.started
        cont = obs.active & self.started
        self.d_start = np.where(first[:, None], d, self.d_start)
        seg = np.linalg.norm(obs.x - self.x_prev, axis=-1)
        self.path_length = np.where(cont, self.path_length + seg, self.path_length)
        self.x_prev = np.where(obs.active[:, None], obs.x, self.x_prev)
        self.started = self.started | obs.active
        logp = memory_log_posterior(self.path_length, d, self.d_start, self.scale, self.goal_mask)
        return StepOutput(np.exp(logp), logp)


class Memory:
    """The Memory-based method (registered as ``memory``)."""

    name = "memory"
    probabilistic = True

    def start(
        self, goals: FloatArray, goal_mask: BoolArray, cfg: InferenceConfig, params: MethodParams
    ) -> MemoryStepper:
        """A per-step estimator."""
        return MemoryStepper(np.asarray(goals, float), np.asarray(goal_mask, bool), cfg.memory.scale)

    def run(self, batch: TrialBatch, cfg: InferenceConfig, params: MethodParams) -> MethodResult:
        """All steps at once (path length by cumulative sum, the same formula)."""
        d = distances(batch.x, batch.goals[:, None])
        seg = np.zeros(batch.valid.shape)
        seg[:, 1:] = np.linalg.norm(np.diff(batch.x, axis=1), axis=-1)
        seg = np.where(batch.valid, seg, 0.0)
        path = np.cumsum(seg, axis=1)
        mask = np.broadcast_to(batch.goal_mask[:, None, :], d.shape)
        logp = memory_log_posterior(path, d, d[:, :1], cfg.memory.scale, mask)
        return finish(np.exp(logp), logp, batch, True)


register(Memory())
