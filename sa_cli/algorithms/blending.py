"""Blending the user's and the autonomy's commands (dissertation eq. 6.11–6.12, DESIGN §3).

u = (1 − α) u_h + α u_r^{g*}, with α a function of the confidence C:
- C ≤ δ₁: α = 0 (no assistance);
- δ₁ < C ≤ δ₂: ``formula = "ramp"`` (default, choice): α = δ₃ (C − δ₁)/(δ₂ − δ₁), continuous from 0 to δ₃;
  ``formula = "source"``: the printed branch α = δ₃/(δ₂ − δ₁)·C, clipped at δ₃ (it jumps at δ₁);
- C > δ₂: α = δ₃ (maximum assistance).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from sa_cli.data import BoolArray, FloatArray
from sa_cli.errors import ConfigError


@dataclass(frozen=True)
class BlendConfig:
    """α(C) parameters: δ₁ = 0.3, δ₂ = 0.9, δ₃ = 0.7 (eq. 6.12), and which middle branch to use."""

    formula: Literal["ramp", "source"] = "ramp"
    delta1: float = 0.3
    delta2: float = 0.9
    delta3: float = 0.7

    def validate(self) -> None:
        """Raises: ConfigError unless 0 <= δ₁ < δ₂ and 0 <= δ₃ <= 1."""
        if not 0.0 <= self.delta1 < self.delta2:
            raise ConfigError(f"blend: need 0 <= delta1 < delta2, got {self.delta1}, {self.delta2}")
        if not 0.0 <= self.delta3 <= 1.0:
            raise ConfigError(f"blend.delta3 must be in [0, 1], got {self.delta3}")


def alpha(confidence: ArrayLike, cfg: BlendConfig) -> FloatArray:
    """The blending weight α(C) of eq. 6.12 (see the module docstring for both formulas).

    Args:
        confidence: C, any shape; NaN gives α = 0.
        cfg: δ₁, δ₂, δ₃ and the formula.

    Returns:
        float array of α in [0, δ₃], shape of `confidence`.
    """
    c = np.asarray(confidence, dtype=float)
    if cfg.formula == "ramp":
        middle = cfg.delta3 * (c - cfg.delta1) / (cfg.delta2 - cfg.delta1)
    else:
        middle = np.minimum(cfg.delta3 / (cfg.delta2 - cfg.delta1) * c, cfg.delta3)
    out = np.where(c <= cfg.delta1, 0.0, np.where(c <= cfg.delta2, middle, cfg.delta3))
    result: FloatArray = np.where(np.isnan(c), 0.0, out)
    return result


def blend(u_h: ArrayLike, u_r: ArrayLike, alpha_: ArrayLike) -> FloatArray:
    """The executed command u = (1 − α) u_h + α u_r (eq. 6.11).

    Args:
        u_h: (..., 6) user commands.
        u_r: (..., 6) autonomy commands toward the predicted goal.
        alpha_: α, shape (...) (broadcast over the last axis) or a scalar.

    Returns:
        (..., 6) blended commands.
    """
    a = np.asarray(alpha_, dtype=float)[..., None]
    u: FloatArray = (1.0 - a) * np.asarray(u_h, dtype=float) + a * np.asarray(u_r, dtype=float)
    return u


def pad_goals(goal_sets: Sequence[ArrayLike]) -> tuple[FloatArray, BoolArray]:
    """Stack per-trial goal arrays into one padded batch (the one goal padding of replay and simulation).

    Args:
        goal_sets: per trial, a (G_i, 7) array of goal poses (position, quaternion x y z w).

    Returns:
        (goals (B, G_max, 7), mask (B, G_max)): padding goals are the identity pose at the origin and
        masked out (``mask`` False).
    """
    b = len(goal_sets)
    g = max((int(np.asarray(s).shape[0]) for s in goal_sets), default=0)
    goals = np.zeros((b, g, 7))
    goals[..., 6] = 1.0
    mask = np.zeros((b, g), dtype=bool)
    for i, s in enumerate(goal_sets):
        n = int(np.asarray(s).shape[0])
        goals[i, :n] = s
        mask[i, :n] = True
    return goals, mask


def assisted_command(u_h: ArrayLike, u_r: ArrayLike, alpha_: ArrayLike, active: ArrayLike | None = None
                     ) -> tuple[FloatArray, FloatArray]:
    """One step of shared control: α (zero where not ``active``) and u = (1 − α) u_h + α u_r (eq. 6.11).

    Args:
        u_h: (B, 6) user commands.
        u_r: (B, 6) autonomy commands toward g*.
        alpha_: (B,) α from :func:`alpha`.
        active: (B,) trials still running (None: all).

    Returns:
        (u (B, 6), α (B,)).
    """
    a = np.asarray(alpha_, dtype=float)
    if active is not None:
        a = np.where(active, a, 0.0)
    return blend(u_h, u_r, a), a
