"""`TrialBatch`: B trials padded to a common length and goal count, with masks, for lock-step inference.

Trials are duck-typed (anything with the `Trial` fields ``t, x, q, u_h, mode, goals, true_goal`` and
``info.interface``), so this module imports nothing from `sa_cli.replay` (DESIGN §1).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sa_cli.algorithms.blending import pad_goals
from sa_cli.algorithms.inference.base import StepInput
from sa_cli.algorithms.interfaces import MODE_LAYOUTS, Layout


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

    t: np.ndarray
    x: np.ndarray
    q: np.ndarray
    u_h: np.ndarray
    dof_mask: np.ndarray
    valid: np.ndarray
    goals: np.ndarray
    goal_mask: np.ndarray
    true_goal: np.ndarray
    n_steps: np.ndarray
    n_goals: np.ndarray
    belief: np.ndarray | None = None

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

    def take(self, index: np.ndarray | Sequence[int]) -> TrialBatch:
        """A batch of the trials at `index` (repeats allowed: fit-beta tiles trials × β candidates)."""
        idx = np.asarray(index, dtype=np.int64)
        return TrialBatch(**{name: None if getattr(self, name) is None else getattr(self, name)[idx]
                             for name in self.__dataclass_fields__})

    @classmethod
    def from_arrays(
        cls,
        x: np.ndarray,
        q: np.ndarray,
        u_h: np.ndarray,
        goals: np.ndarray,
        *,
        dof_mask: np.ndarray | None = None,
        valid: np.ndarray | None = None,
        goal_mask: np.ndarray | None = None,
        true_goal: np.ndarray | None = None,
        t: np.ndarray | None = None,
        rate: float = 10.0,
    ) -> TrialBatch:
        """Build a batch from already padded arrays (x (B,T,3), q (B,T,4), u_h (B,T,6), goals (B,G,7)).

        Missing masks default to "everything valid", `t` to k / rate, `true_goal` to -1.
        """
        x = np.asarray(x, dtype=float)
        b, t_len = x.shape[:2]
        goals = np.asarray(goals, dtype=float)
        g = goals.shape[1]
        valid = np.ones((b, t_len), bool) if valid is None else np.asarray(valid, bool)
        goal_mask = np.ones((b, g), bool) if goal_mask is None else np.asarray(goal_mask, bool)
        return cls(
            t=np.broadcast_to(np.arange(t_len) / rate, (b, t_len)).copy() if t is None else np.asarray(t, float),
            x=x,
            q=np.asarray(q, dtype=float),
            u_h=np.asarray(u_h, dtype=float),
            dof_mask=np.ones((b, t_len, 6), bool) if dof_mask is None else np.asarray(dof_mask, bool),
            valid=valid,
            goals=goals,
            goal_mask=goal_mask,
            true_goal=np.full((b, t_len), -1, np.int64) if true_goal is None else np.asarray(true_goal, np.int64),
            n_steps=valid.sum(axis=1).astype(np.int64),
            n_goals=goal_mask.sum(axis=1).astype(np.int64),
        )

    @classmethod
    def from_trials(cls, trials: Sequence[Any], layouts: Mapping[str, Layout] | None = None) -> TrialBatch:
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
