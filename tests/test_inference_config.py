"""`InferenceConfig`: TOML loading, overrides, validation, and the generic per-step runner."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sa_cli.algorithms.inference import METHODS, InferenceConfig, MethodParams, TrialBatch, get_method, run_method
from sa_cli.algorithms.inference.base import run_by_steps
from sa_cli.config import build_config
from sa_cli.errors import ConfigError


def test_defaults_are_design_values() -> None:
    cfg = InferenceConfig()
    assert (cfg.amnesic.max_distance, cfg.memory.scale, cfg.rbii.delta, cfg.rbii.kappa, cfg.rbii.beta) == (
        1.0, 100.0, 0.1, "auto", 1.0)
    assert (cfg.rbii.action_space, cfg.rbii.deadband, cfg.rbii.theta_window_s) == ("mode", 1e-3, 2.0)
    assert (cfg.blend.formula, cfg.blend.delta1, cfg.blend.delta2, cfg.blend.delta3) == ("ramp", 0.3, 0.9, 0.7)
    p = cfg.policy
    assert (p.k_a, p.v_max, p.rho0, p.eta, p.k_omega, p.omega_max) == (1.0, 0.15, 0.10, 0.002, 1.0, 0.6)
    assert (cfg.confidence_threshold, cfg.logloss_clip, cfg.rate, cfg.theta_window_steps) == (0.3, 1e-15, 10.0, 20)


def test_toml_and_overrides(tmp_path: Path) -> None:
    f = tmp_path / "study.toml"
    f.write_text('[inference]\nrate = 20.0\n[inference.rbii]\nkappa = 0.4\naction_space = "full"\n')
    cfg = build_config(InferenceConfig, section="inference", path=f, overrides=["memory.scale=5", "rbii.beta=2"])
    assert cfg.rate == 20.0 and cfg.rbii.kappa == 0.4 and cfg.rbii.action_space == "full"
    assert cfg.memory.scale == 5.0 and cfg.rbii.beta == 2.0 and cfg.theta_window_steps == 40
    assert build_config(InferenceConfig, overrides=["rbii.kappa=auto"]).rbii.kappa == "auto"
    for bad in ("rbii.kappa=wide", "rbii.kappa=-1", "rbii.delta=1.5", "rbii.action_space=joint", "rate=0",
                "rbii.unknown=1", "blend.delta2=0.1", "policy.v_max=0"):
        with pytest.raises(ConfigError):
            build_config(InferenceConfig, overrides=[bad])


def test_registry_and_params() -> None:
    assert {"amnesic", "memory", "rbii1", "rbii2"} <= set(METHODS)
    with pytest.raises(ConfigError):
        get_method("javdani-not-yet")
    with pytest.raises(ConfigError):
        MethodParams.coerce({"gamma": np.ones(2)})
    batch = TrialBatch.from_arrays(np.zeros((2, 3, 3)), np.tile([0, 0, 0, 1.0], (2, 3, 1)), np.ones((2, 3, 6)),
                                   np.ones((2, 2, 7)))
    with pytest.raises(ConfigError):
        run_method("rbii2", batch, params={"beta": np.ones(3)})


@pytest.mark.parametrize("method", ["amnesic", "memory", "rbii1", "rbii2"])
def test_generic_step_runner_equals_vectorised_run(method: str) -> None:
    rng = np.random.default_rng(5)
    b, t, g = 4, 30, 3
    valid = np.arange(t)[None] < np.array([30, 12, 1, 25])[:, None]
    batch = TrialBatch.from_arrays(
        np.cumsum(rng.normal(scale=0.05, size=(b, t, 3)), axis=1), rng.normal(size=(b, t, 4)),
        rng.normal(size=(b, t, 6)) * (rng.random((b, t, 1)) > 0.3), rng.normal(size=(b, g, 7)),
        valid=valid, goal_mask=np.array([[1, 1, 1], [1, 1, 0], [1, 0, 0], [1, 1, 1]], bool),
        dof_mask=rng.random((b, t, 6)) > 0.5,
    )
    cfg, params = InferenceConfig(), MethodParams(beta=np.array([0.5, 1, 2, 8.0]))
    m = get_method(method)
    vec = m.run(batch, cfg, params)
    loop = run_by_steps(lambda: m.start(batch.goals, batch.goal_mask, cfg, params), batch, m.probabilistic)
    np.testing.assert_allclose(loop.probs_or_scores, vec.probs_or_scores, atol=1e-13, rtol=0)
    np.testing.assert_array_equal(loop.predicted_goal, vec.predicted_goal)
    np.testing.assert_allclose(loop.confidence, vec.confidence, atol=1e-13, rtol=0)
