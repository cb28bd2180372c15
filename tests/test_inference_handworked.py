"""Hand-worked checks of the inference methods (issue 3 acceptance), numbers computed on paper."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sa_cli.algorithms.inference import InferenceConfig, TrialBatch, run_method
from sa_cli.algorithms.inference.amnesic import amnesic_scores
from sa_cli.algorithms.inference.config import MemoryConfig, RbiiConfig
from sa_cli.algorithms.inference.rbii import rbii_predict
from sa_cli.config import replace

IDENT = np.array([0.0, 0.0, 0.0, 1.0])


def _goal(p: tuple[float, float, float]) -> list[float]:
    return [*p, 0.0, 0.0, 0.0, 1.0]


def _batch(xs: list[tuple[float, float, float]], goals: list[tuple[float, float, float]],
           u: list[list[float]] | None = None) -> TrialBatch:
    t = len(xs)
    u_h = np.zeros((1, t, 6)) if u is None else np.asarray(u, float)[None]
    return TrialBatch.from_arrays(
        np.asarray(xs, float)[None], np.tile(IDENT, (1, t, 1)), u_h, np.asarray([_goal(g) for g in goals])[None]
    )


def test_rbii1_two_goals_three_steps_on_paper() -> None:
    # Goals at 0 and 1.5 m on x; the hand moves 0.5 → 0.4 → 0.2: d = (0.5, 1.0), (0.4, 1.1), (0.2, 1.3).
    # κ = 1 m, Δ = 0.1 → T = [[0.9, 0.1], [0.1, 0.9]].
    # k=0: b ∝ (e^-0.5, e^-1)/2                      → (0.6224593, 0.3775407)
    # k=1: Tb = (0.5979678, 0.4020322); × (e^-0.4, e^-1.1) → (0.7496982, 0.2503018)
    # k=2: Tb = (0.7247586, 0.2752414); × (e^-0.2, e^-1.3) → (0.8750261, 0.1249739)
    cfg = InferenceConfig(rbii=RbiiConfig(kappa=1.0, delta=0.1))
    res = run_method("rbii1", _batch([(0.5, 0, 0), (0.4, 0, 0), (0.2, 0, 0)], [(0, 0, 0), (1.5, 0, 0)]), cfg)
    expected = [[0.6224593312018546, 0.37754066879814546], [0.7496981985011093, 0.2503018014988907],
                [0.8750260568693037, 0.12497394313069628]]
    np.testing.assert_allclose(res.probs_or_scores[0], expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res.predicted_goal[0], [0, 0, 0])
    np.testing.assert_allclose(res.confidence[0], [e[0] - e[1] for e in expected], atol=1e-12)


def test_rbii1_three_goals_three_steps_on_paper() -> None:
    # Goals (0,0,0), (1,0,0), (0,1,0); positions (0.2,0.1,0), (0.5,0.5,0), (0.9,0,0).
    # κ = auto = ½·max_g d_0(g) = ½·√0.85. Δ = 0.1 → T = 0.9 on the diagonal, 0.05 elsewhere.
    goals = [(0, 0, 0), (1, 0, 0), (0, 1, 0)]
    xs = [(0.2, 0.1, 0), (0.5, 0.5, 0), (0.9, 0, 0)]
    d = [[math.sqrt(0.05), math.sqrt(0.65), math.sqrt(0.85)],
         [math.sqrt(0.5), math.sqrt(0.5), math.sqrt(0.5)],
         [0.9, 0.1, math.sqrt(1.81)]]
    kappa = 0.5 * math.sqrt(0.85)
    b = [1 / 3] * 3
    expected = []
    for k in range(3):
        prior = b if k == 0 else [0.9 * b[i] + 0.05 * (b[(i + 1) % 3] + b[(i + 2) % 3]) for i in range(3)]
        w = [math.exp(-d[k][i] / kappa) * prior[i] for i in range(3)]
        b = [v / sum(w) for v in w]
        expected.append(b)
    res = run_method("rbii1", _batch(xs, goals), InferenceConfig())
    np.testing.assert_allclose(res.probs_or_scores[0], expected, rtol=0, atol=1e-12)
    # Step 1 is equidistant: only the transition acts, the belief keeps its order but flattens.
    assert res.predicted_goal[0].tolist() == [0, 0, 1]
    # The transition matrix itself, eq. 6.10, on a one-hot belief: (0.9, 0.05, 0.05).
    with np.errstate(divide="ignore"):
        one_hot = np.log(np.array([[1.0, 0.0, 0.0]]))
    np.testing.assert_allclose(np.exp(rbii_predict(one_hot, np.array([0.1]), np.ones((1, 3), bool))),
                               [[0.9, 0.05, 0.05]], atol=1e-15)


def test_rbii2_command_pointing_exactly_at_one_goal() -> None:
    # x at the origin, goals 0.5 m away on +x, +y and -x, orientations equal to the hand's (no rotation).
    # u_r^g is then along the goal direction; u_h = +x points exactly at goal 0:
    # θ = (0, π/2, π); all d equal, κ = 1, β = 1: b ∝ (1, e^{-π/2}, e^{-π}).
    cfg = InferenceConfig(rbii=RbiiConfig(kappa=1.0, beta=1.0))
    batch = _batch([(0, 0, 0)], [(0.5, 0, 0), (0, 0.5, 0), (-0.5, 0, 0)], u=[[0.1, 0, 0, 0, 0, 0]])
    res = run_method("rbii2", batch, cfg)
    z = 1 + math.exp(-math.pi / 2) + math.exp(-math.pi)
    np.testing.assert_allclose(res.probs_or_scores[0, 0], [1 / z, math.exp(-math.pi / 2) / z, math.exp(-math.pi) / z],
                               atol=1e-12)
    assert res.predicted_goal[0, 0] == 0
    # Two goals: p = 1/(1 + e^{-π/2}) = 0.8278971.
    res2 = run_method("rbii2", _batch([(0, 0, 0)], [(0.5, 0, 0), (0, 0.5, 0)], u=[[0.1, 0, 0, 0, 0, 0]]), cfg)
    assert res2.probs_or_scores[0, 0, 0] == pytest.approx(0.8278971013163362, abs=1e-12)
    # β scales the evidence: with β = 3 the pointed-at goal gets 1/(1 + e^{-3π/2}).
    res3 = run_method("rbii2", _batch([(0, 0, 0)], [(0.5, 0, 0), (0, 0.5, 0)], u=[[0.1, 0, 0, 0, 0, 0]]), cfg,
                      params={"beta": np.array([3.0])})
    assert res3.probs_or_scores[0, 0, 0] == pytest.approx(1 / (1 + math.exp(-1.5 * math.pi)), abs=1e-12)


def test_amnesic_hinge() -> None:
    d_max = 1.0
    np.testing.assert_allclose(amnesic_scores(np.array([0.0, 0.5, 1.0, 2.0]), d_max), [1.0, 0.5, 0.0, 0.0])
    # Through the method: D = 0.8, goals at d = 0, D/2 and D from the hand.
    cfg = InferenceConfig(amnesic=replace(InferenceConfig().amnesic, max_distance=0.8))
    res = run_method("amnesic", _batch([(0, 0, 0)], [(0, 0, 0), (0.4, 0, 0), (0, 0.8, 0), (0, 0, 3)]), cfg)
    np.testing.assert_allclose(res.probs_or_scores[0, 0], [1.0, 0.5, 0.0, 0.0], atol=1e-15)
    assert res.predicted_goal[0, 0] == 0
    assert res.confidence[0, 0] == pytest.approx(0.5)
    assert not res.probabilistic


def test_memory_based_straight_path() -> None:
    # Start S = 0, goals A = (1,0,0), B = (0,1,0); the hand goes straight toward A.
    # At X = (s,0,0): cost_A = s + (1 − s) − 1 = 0, cost_B = s + √(s² + 1) − 1,
    # P(A) = 1/(1 + exp(−10·cost_B)); at s = 0.5: cost_B = √1.25 − 0.5 = 0.618034, P(A) = 0.9979346.
    s = np.linspace(0.0, 0.5, 6)
    cfg = InferenceConfig(memory=MemoryConfig(scale=10.0))  # s = 10 m⁻¹ here (default 100 m⁻¹: docs/methods.md)
    res = run_method("memory", _batch([(v, 0, 0) for v in s], [(1, 0, 0), (0, 1, 0)]), cfg)
    cost_b = s + np.sqrt(s**2 + 1) - 1
    np.testing.assert_allclose(res.probs_or_scores[0, :, 0], 1 / (1 + np.exp(-10 * cost_b)), atol=1e-12)
    assert res.probs_or_scores[0, -1, 0] == pytest.approx(0.9979345506489602, abs=1e-12)
    assert res.probs_or_scores[0, 0, 0] == pytest.approx(0.5)  # no evidence at the start


def test_confidence_single_goal_is_one() -> None:
    for method in ("amnesic", "memory", "rbii1", "rbii2"):
        res = run_method(method, _batch([(0.3, 0, 0), (0.2, 0, 0)], [(1, 0, 0)]), InferenceConfig())
        np.testing.assert_array_equal(res.confidence[0], [1.0, 1.0])
        np.testing.assert_array_equal(res.predicted_goal[0], [0, 0])
