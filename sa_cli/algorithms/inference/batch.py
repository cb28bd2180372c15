"""`TrialBatch`: B trials padded to a common length and goal count, with masks, for lock-step inference.

Trials are `sa_cli.data.Trial` (the leaf data contract; read through the fields ``t, x, q, u_h, mode,
goals, true_goal, belief`` and ``info.interface``), so this module imports nothing from `sa_cli.replay`
(DESIGN §1).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from sa_cli.algorithms.blending import pad_goals
from sa_cli.algorithms.inference.steps import StepInput
from sa_cli.algorithms.interfaces import MODE_LAYOUTS, Layout
from sa_cli.data import BoolArray, FloatArray, IntArray, Trial


@dataclass(frozen=True, eq=False)
class TrialBatch:
    """Padded, masked arrays of B trials (T = longest trial, G = most goals).

    Attributes:
        t: (B, T) seconds from each trial's start (padding repeats the last time).
        x: (B, T, 3) positions; q: (B, T, 4) orientations (x, y, z, w); u_h: (B, T, 6) user commands.
        dof_mask: (B, T, 6) bool, the twist DoFs of the active mode (all True for unknown interfaces).
        valid: (B, T) bool, False at padding steps (always a suffix).
        goals: (B, G, 7); goal_mask: (B, G) bool, False for padding goals.
        true_goal: (B, T) int, -1 where unknown or padding.
        n_steps: (B,) int steps per trial; n_goals: (B,) int goals per trial.
        belief: (B, T, G) the beliefs the recordings logged online (``Trial.belief``), NaN where a trial
            logged none; None when no trial of the batch did (read by the ``logged`` method).
    """

    t: FloatArray
    x: FloatArray
    q: FloatArray
    u_h: FloatArray
    dof_mask: BoolArray
    valid: BoolArray
    goals: FloatArray
    goal_mask: BoolArray
    true_goal: IntArray
    n_steps: IntArray
    n_goals: IntArray
    belief: FloatArray | None = None

    @property
    def n_trials(self) -> int:
        return int(self.x.shape[0])

    @property
    def n_steps_max(self) -> int:
        return int(self.x.shape[1])

    @property
    def n_goals_max(self) -> int:
        return int(self.goals.shape[1])

    def step_input(self, k: int) -> StepInput:
        """The observations of step `k` for every trial (padding steps are inactive)."""
        return StepInput(self.x[:, k], self.q[:, k], self.u_h[:, k], self.dof_mask[:, k], self.valid[:, k])

    def take(self, index: IntArray | Sequence[int]) -> TrialBatch:
        """A batch of the trials at `index` (repeats allowed: fit-beta tiles trials × β candidates)."""
        idx = np.asarray(index, dtype=np.int64)
        return TrialBatch(
            t=self.t[idx], x=self.x[idx], q=self.q[idx], u_h=self.u_h[idx], dof_mask=self.dof_mask[idx],
            valid=self.valid[idx], goals=self.goals[idx], goal_mask=self.goal_mask[idx],
            true_goal=self.true_goal[idx], n_steps=self.n_steps[idx], n_goals=self.n_goals[idx],
            belief=None if self.belief is None else self.belief[idx],
        )

    @classmethod
    def from_arrays(
        cls,
        x: ArrayLike,
        q: ArrayLike,
        u_h: ArrayLike,
        goals: ArrayLike,
        *,
        dof_mask: ArrayLike | None = None,
        valid: ArrayLike | None = None,
        goal_mask: ArrayLike | None = None,
        true_goal: ArrayLike | None = None,
        t: ArrayLike | None = None,
        rate: float = 10.0,
    ) -> TrialBatch:
        """Build a batch from already padded arrays (x (B,T,3), q (B,T,4), u_h (B,T,6), goals (B,G,7)).

        Missing masks default to "everything valid", `t` to k / rate, `true_goal` to -1.
        """
        xa = np.asarray(x, dtype=float)
        b, t_len = xa.shape[:2]
        ga = np.asarray(goals, dtype=float)
        g = ga.shape[1]
        va = np.ones((b, t_len), bool) if valid is None else np.asarray(valid, bool)
        gm = np.ones((b, g), bool) if goal_mask is None else np.asarray(goal_mask, bool)
        return cls(
            t=np.broadcast_to(np.arange(t_len) / rate, (b, t_len)).copy() if t is None else np.asarray(t, float),
            x=xa,
            q=np.asarray(q, dtype=float),
            u_h=np.asarray(u_h, dtype=float),
            dof_mask=np.ones((b, t_len, 6), bool) if dof_mask is None else np.asarray(dof_mask, bool),
            valid=va,
            goals=ga,
            goal_mask=gm,
            true_goal=np.full((b, t_len), -1, np.int64) if true_goal is None else np.asarray(true_goal, np.int64),
            n_steps=va.sum(axis=1).astype(np.int64),
            n_goals=gm.sum(axis=1).astype(np.int64),
        )

    @classmethod
    def from_trials(cls, trials: Sequence[Trial], layouts: Mapping[str, Layout] | None = None) -> TrialBatch:
        """Pad and stack trials; each step's DoF mask comes from the trial's interface layout and mode.

        Args:
            trials: `Trial` objects (or anything with the same fields).
            layouts: interface name → `Layout` (default `MODE_LAYOUTS`); an interface without a layout
                (e.g. ``bmi``) gets all six twist DoFs at every step.

        Returns:
            The batch. Padding steps repeat the trial's last pose with zero command and are invalid.
        """
        layouts = MODE_LAYOUTS if layouts is None else layouts
        b = len(trials)
        t_len = max((tr.t.shape[0] for tr in trials), default=0)
        goals, goal_mask = pad_goals([tr.goals for tr in trials])
        g = goals.shape[1]
        t = np.zeros((b, t_len))
        x = np.zeros((b, t_len, 3))
        q = np.zeros((b, t_len, 4))
        q[..., 3] = 1.0
        u_h = np.zeros((b, t_len, 6))
        dof = np.ones((b, t_len, 6), bool)
        valid = np.zeros((b, t_len), bool)
        true_goal = np.full((b, t_len), -1, np.int64)
        logged = [getattr(tr, "belief", None) for tr in trials]
        belief = np.full((b, t_len, g), np.nan) if any(v is not None for v in logged) else None
        for i, tr in enumerate(trials):
            n, ng = tr.t.shape[0], tr.goals.shape[0]
            if n:
                t[i, :n], t[i, n:] = tr.t, tr.t[-1]
                x[i, :n], x[i, n:] = tr.x, tr.x[-1]
                q[i, :n], q[i, n:] = tr.q, tr.q[-1]
                u_h[i, :n] = tr.u_h
                true_goal[i, :n] = tr.true_goal
                lay = layouts.get(getattr(tr.info, "interface", ""))
                if lay is not None:
                    dof[i, :n] = lay.twist_mask(tr.mode)
            valid[i, :n] = True
            if belief is not None and logged[i] is not None:
                belief[i, :n, :ng] = logged[i]
        return cls(
            t=t, x=x, q=q, u_h=u_h, dof_mask=dof, valid=valid, goals=goals, goal_mask=goal_mask,
            true_goal=true_goal, n_steps=valid.sum(axis=1).astype(np.int64),
            n_goals=goal_mask.sum(axis=1).astype(np.int64), belief=belief,
        )
