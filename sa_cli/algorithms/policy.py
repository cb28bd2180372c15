"""The autonomy command u_r^g toward every goal: a potential field (DESIGN §3, dissertation [184]).

Translation: attraction ``k_a (x_g - x)`` saturated at ``v_max``, plus Khatib repulsion from every other
goal o within ``rho0``: ``eta (1/rho - 1/rho0) (1/rho^2) (x - x_o)/rho`` (each saturated at ``v_max``); the
sum is saturated at ``v_max`` again (choice: the arm's speed limit holds for the total).
Rotation: ``omega = k_omega * axis_angle(q_g q^-1)`` saturated at ``omega_max`` (shortest rotation, in the
base frame). A goal whose quaternion is ~0 (orientation unknown) gets no rotation command.

Every function broadcasts over leading dimensions, so the same code serves one step of a batch
(x (B,3), goals (B,G,7)) and a whole batch at once (x (B,T,3), goals (B,1,G,7)).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from sa_cli.algorithms.rotations import quat_multiply, rotation_vector
from sa_cli.data import FloatArray
from sa_cli.errors import ConfigError

__all__ = ["PolicyConfig", "autonomy_commands", "quat_multiply", "rotation_vector", "saturate"]


@dataclass(frozen=True)
class PolicyConfig:
    """Potential-field gains (defaults: choice, DESIGN §3)."""

    k_a: float = 1.0  # s^-1, attraction gain
    v_max: float = 0.15  # m/s, translation saturation
    rho0: float = 0.10  # m, repulsion radius
    eta: float = 0.002  # repulsion gain (m^3/s)
    k_omega: float = 1.0  # s^-1, rotation gain
    omega_max: float = 0.6  # rad/s, rotation saturation
    rho_min: float = 1e-6  # m, distances below count as "at the obstacle" (no direction → no push)

    def validate(self) -> None:
        """Raises: ConfigError for non-positive gains or limits."""
        for name in ("v_max", "rho0", "omega_max", "rho_min"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"policy.{name} must be > 0, got {getattr(self, name)}")
        for name in ("k_a", "eta", "k_omega"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"policy.{name} must be >= 0, got {getattr(self, name)}")


def saturate(v: FloatArray, limit: float) -> FloatArray:
    """Scale vectors (last axis) down to norm `limit` when longer; shorter ones are unchanged."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    scale = np.where(n > limit, limit / np.where(n > 0, n, 1.0), 1.0)
    return v * scale


def autonomy_commands(
    x: ArrayLike,
    q: ArrayLike,
    goals: ArrayLike,
    goal_mask: ArrayLike | None,
    cfg: PolicyConfig,
) -> FloatArray:
    """The potential-field twist u_r^g toward every goal g (DESIGN §3).

    Args:
        x: (..., 3) end-effector positions.
        q: (..., 4) end-effector orientations (x, y, z, w).
        goals: (..., G, 7) goal poses (position + quaternion), broadcastable against x[..., None, :].
        goal_mask: (..., G) bool, False for padding goals (they neither attract nor repel); None = all.
        cfg: gains.

    Returns:
        (..., G, 6) twists (vx, vy, vz, wx, wy, wz); rows of masked goals are 0.
    """
    xa = np.asarray(x, dtype=float)
    ga = np.asarray(goals, dtype=float)
    gpos = ga[..., :3]
    gq = ga[..., 3:7]
    mask = np.ones(gpos.shape[:-1], dtype=bool) if goal_mask is None else np.asarray(goal_mask, dtype=bool)
    diff_to_goal = gpos - xa[..., None, :]  # (..., G, 3)
    attract = saturate(cfg.k_a * diff_to_goal, cfg.v_max)
    # Repulsion away from each goal o (computed once per o, then summed over the others).
    away = -diff_to_goal  # x - x_o
    rho = np.linalg.norm(away, axis=-1)
    rho_s = np.maximum(rho, cfg.rho_min)
    unit = np.where((rho > cfg.rho_min)[..., None], away / rho_s[..., None], 0.0)
    mag = np.where((rho < cfg.rho0) & mask, cfg.eta * (1.0 / rho_s - 1.0 / cfg.rho0) / rho_s**2, 0.0)
    rep_o = saturate(mag[..., None] * unit, cfg.v_max)  # (..., G, 3)
    rep_others = rep_o.sum(axis=-2, keepdims=True) - rep_o
    v = saturate(attract + rep_others, cfg.v_max)
    omega = saturate(cfg.k_omega * rotation_vector(np.asarray(q, dtype=float)[..., None, :], gq), cfg.omega_max)
    out = np.concatenate([v, omega], axis=-1)
    return np.where(mask[..., None], out, 0.0)
