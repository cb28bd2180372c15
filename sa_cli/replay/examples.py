"""A synthetic, fully populated `Trial` for tests, examples and benchmarks of the log I/O.

The values are random (seeded) and physically meaningless; they exercise every field of the schema.
"""

from __future__ import annotations

import numpy as np

from sa_cli.replay.trial import GoalChange, HumanPrediction, Trial, TrialEvent, TrialInfo


def example_trial(
    n: int = 50,
    seed: int = 0,
    *,
    start_ns: int = 1_700_000_000_123_456_789,
    full: bool = True,
    trial_id: str = "S01_snp_T1_t2",
    dt: float = 0.1,
) -> Trial:
    """A trial with `n` steps at `dt` s, every optional stream filled when `full`.

    raw_axes are float32-representable (sensor_msgs/Joy stores float32), so the trial round-trips exactly.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    x = np.cumsum(rng.normal(0, 0.01, (n, 3)), axis=0)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    u = rng.normal(size=(n, 6))
    u[rng.random(n) < 0.3] = 0.0
    mode = (np.arange(n) // 12) % 3
    names = ("cup", "bottle", "plate")
    goals = np.c_[rng.normal(size=(3, 3)), np.tile([0.0, 0.0, 0.0, 1.0], (3, 1))]
    t_change = t[n // 2] if n else 0.0
    true_goal = np.where(t >= t_change, 1, 0)
    kw: dict[str, object] = {}
    if full:
        belief = rng.random((n, 3))
        belief /= belief.sum(1, keepdims=True)
        kw = dict(
            alpha=rng.random(n),
            confidence=rng.random(n),
            predicted_goal=rng.integers(0, 3, n),
            belief=belief,
            u_r=rng.normal(size=(n, 6)),
            u_robot=rng.normal(size=(n, 6)),
            joints=rng.normal(size=(n, 7)),
            joint_names=tuple(f"joint_{i + 1}" for i in range(7)),
            raw_axes=rng.normal(size=(n, 3)).astype(np.float32).astype(float),
            raw_buttons=rng.integers(0, 2, (n, 2)).astype(float),
            body=rng.normal(size=(n, 8)),
            events=(
                TrialEvent(0.0, "start"),
                TrialEvent(float(t[-1]) if n else 0.0, "grasp_closed", "bottle"),
                TrialEvent(float(t[-1]) if n else 0.0, "end", "bottle"),
            ),
            human_predictions=(
                HumanPrediction(0.25, "obs1", "cup"),
                HumanPrediction(0.25, "obs2", "plate"),
                HumanPrediction(float(t_change), "obs1", ""),
            ),
        )
    info = TrialInfo(
        study="example",
        subject="S01",
        group="end_user",
        interface="snp",
        task="T1",
        trial=2,
        stage="shared",
        assistance="rbii2",
        change_of_intent=True,
        goal_names=names,
        initial_goal="cup",
    )
    return Trial.create(
        info=info,
        trial_id=trial_id,
        source="",
        start_ns=start_ns,
        t=t,
        x=x,
        q=q,
        u_h=u,
        gripper=rng.normal(size=n),
        mode=mode,
        goals=goals,
        goal_names=names,
        true_goal=true_goal,
        mode_names=("translation", "rotation", "gripper"),
        goal_changes=(GoalChange(float(t_change), "cup", "bottle"),),
        **kw,
    )
