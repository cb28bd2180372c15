"""`OnlineEstimator`: a stateful per-step intent estimator for closed-loop simulation over B trials.

It drives the same `Stepper` (and so the same per-step formula functions) as the batched replay.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from sa_cli.algorithms.inference.base import MethodParams, ParamsMapping, get_method
from sa_cli.algorithms.inference.config import InferenceConfig
from sa_cli.algorithms.inference.result import top_two
from sa_cli.algorithms.inference.steps import StepInput
from sa_cli.data import FloatArray, IntArray


class OnlineEstimator:
    """Per-step belief over the goals of B simultaneous trials.

    Args:
        goals: (B, G, 7) goal poses (or (G, 7), shared by all B trials when `n_trials` is given).
        goal_mask: (B, G) bool, False for padding goals (None: all valid).
        cfg: inference settings (default `InferenceConfig()`).
        method: registered method name (default ``rbii2``).
        params: per-trial overrides (beta/kappa/delta arrays of shape (B,)).
        n_trials: B when `goals` is (G, 7).

    Example:
        >>> est = OnlineEstimator(goals, method="rbii2", params={"beta": betas})
        >>> belief, g_star, conf = est.step(x, q, u_h, dof_mask)
    """

    def __init__(
        self,
        goals: ArrayLike,
        goal_mask: ArrayLike | None = None,
        cfg: InferenceConfig | None = None,
        method: str = "rbii2",
        params: MethodParams | ParamsMapping | None = None,
        n_trials: int | None = None,
    ) -> None:
        g = np.asarray(goals, dtype=float)
        if g.ndim == 2:
            g = np.broadcast_to(g, (n_trials or 1, *g.shape)).copy()
        self.goals = g
        self.goal_mask = np.ones(g.shape[:2], bool) if goal_mask is None else np.asarray(goal_mask, bool)
        self.cfg = cfg or InferenceConfig()
        self.method = get_method(method)
        self.params = MethodParams.coerce(params)
        self.reset()

    @property
    def probabilistic(self) -> bool:
        return bool(self.method.probabilistic)

    def reset(self) -> None:
        """Forget everything (start of new trials with the same goals)."""
        self._stepper = self.method.start(self.goals, self.goal_mask, self.cfg, self.params)

    def step(
        self,
        x: ArrayLike,
        q: ArrayLike,
        u_h: ArrayLike,
        dof_mask: ArrayLike | None = None,
        active: ArrayLike | None = None,
    ) -> tuple[FloatArray, IntArray, FloatArray]:
        """Advance by one step.

        Args:
            x: (B, 3) positions; q: (B, 4) orientations (x, y, z, w); u_h: (B, 6) user commands.
            dof_mask: (B, 6) bool DoFs of the active mode (None: all).
            active: (B,) bool, trials that take this step (None: all); inactive ones keep their state.

        Returns:
            belief (B, G) (Amnesic: scores), predicted_goal (B,), confidence (B,).
        """
        xa = np.asarray(x, float)
        b = xa.shape[0]
        obs = StepInput(
            xa, np.asarray(q, float), np.asarray(u_h, float),
            np.ones((b, 6), bool) if dof_mask is None else np.asarray(dof_mask, bool),
            np.ones(b, bool) if active is None else np.asarray(active, bool),
        )
        out = self._stepper.step(obs)
        scores = np.where(self.goal_mask, out.scores, 0.0)
        pred, conf = top_two(scores, self.goal_mask)
        return scores, pred, conf
