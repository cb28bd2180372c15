"""Eq. 6.7's per-goal normaliser is the same for every goal, so RBII-2 may drop it (docs/methods.md).

P(u_h | s, g) = exp(−β·θ(u_h, u_r^g)) / Z_g(β), Z_g(β) = Σ or ∫ over the commands u the user can give of
exp(−β·θ(u, u_r^g)). The angles come from the engine's own `action_features` (mode projection included);
Z_g is integrated over a quadrature of the user's command directions and compared between goals and
with the closed form.
"""

from __future__ import annotations

import numpy as np
import pytest

from sa_cli.algorithms.inference.config import InferenceConfig
from sa_cli.algorithms.inference.rbii import action_features

GOALS = np.array([
    [0.55, 0.20, 0.10, 0.0, 0.0, 0.0, 1.0],
    [0.30, -0.35, 0.25, 0.0, 0.0, 0.0, 1.0],
    [0.10, 0.40, 0.05, 0.0, 0.0, 0.0, 1.0],
])
X = np.array([0.30, 0.00, 0.20])
Q = np.array([0.0, 0.0, 0.0, 1.0])


def _fibonacci_sphere(n: int) -> np.ndarray:
    """n nearly uniform unit vectors (equal-area quadrature of the sphere)."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = np.pi * (1 + 5**0.5) * k
    r = np.sqrt(1 - z**2)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def _theta(u: np.ndarray, dof: np.ndarray) -> np.ndarray:
    cfg = InferenceConfig()
    n = u.shape[0]
    twist = np.zeros((n, 6))
    twist[:, : u.shape[1]] = u
    theta, has = action_features(
        np.tile(X, (n, 1)), np.tile(Q, (n, 1)), twist, np.tile(dof, (n, 1)),
        np.tile(GOALS, (n, 1, 1)), np.ones((n, 3), bool), cfg.rbii, cfg.policy,
    )
    assert has.all()
    return theta


@pytest.mark.parametrize("beta", [0.3, 1.0, 4.0])
def test_translation_mode_normaliser_equal_for_every_goal_and_closed_form(beta: float) -> None:
    dirs = 0.1 * _fibonacci_sphere(20000)  # commands of 0.1 m/s in every direction of the xyz mode
    theta = _theta(dirs, np.array([True, True, True, False, False, False]))
    z = 4 * np.pi * np.exp(-beta * theta).mean(axis=0)  # ∫ over the unit sphere, per goal
    closed = 2 * np.pi * (1 + np.exp(-beta * np.pi)) / (1 + beta**2)  # 2π ∫₀^π e^{−βθ} sin θ dθ
    np.testing.assert_allclose(z, closed, rtol=2e-3)
    assert np.ptp(np.log(z)) < 2e-3  # the same constant for every goal: it cancels over goals


@pytest.mark.parametrize("beta", [0.3, 1.0, 4.0])
def test_one_dof_mode_normaliser_equal_for_every_goal(beta: float) -> None:
    # A Sip-N-Puff mode along y: the user can command +y or −y; every goal has a nonzero y component.
    theta = _theta(np.array([[0.0, 0.1, 0.0], [0.0, -0.1, 0.0]]), np.array([False, True, False, False, False, False]))
    np.testing.assert_allclose(np.sort(theta, axis=0), [[0, 0, 0], [np.pi, np.pi, np.pi]], atol=1e-12)
    z = np.exp(-beta * theta).sum(axis=0)
    np.testing.assert_allclose(z, 1 + np.exp(-beta * np.pi), rtol=1e-12)
