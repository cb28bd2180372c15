"""The per-step contract of an inference method: one step of observations in, one step of scores out.

`Stepper` is what `Method.start` returns and what the closed-loop simulator drives (through
`OnlineEstimator`); `TrialBatch.step_input` cuts a `StepInput` from a padded batch. A leaf module (numpy
only), so the batch and the method protocol can both name these types without importing each other.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from sa_cli.data import BoolArray, FloatArray


@dataclass(frozen=True, eq=False)
class StepInput:
    """One step of observations for B trials: x (B,3), q (B,4), u_h (B,6), dof_mask (B,6) bool, active (B,)."""

    x: FloatArray
    q: FloatArray
    u_h: FloatArray
    dof_mask: BoolArray
    active: BoolArray


@dataclass(frozen=True, eq=False)
class StepOutput:
    """One step of outputs for B trials: scores (B,G) and, for probabilistic methods, log_probs (B,G)."""

    scores: FloatArray
    log_probs: FloatArray | None = None


class Stepper(Protocol):
    """A stateful per-step estimator over a batch (created by `Method.start`)."""

    def step(self, obs: StepInput) -> StepOutput:
        """Advance every active trial by one step."""
        ...
