"""Synthetic trials drawn *from* the RBII-2 model, with a known β (for fit-beta's recovery test and bench).

The generator is built so that RBII-2 with the generating β is the exact Bayesian posterior of the
goal, which makes β the minimiser of the expected log-loss (log-loss is a proper scoring rule):

* the true goal follows RBII's own Markov chain: uniform at step 0, then kept with probability 1 − Δ
  and switched uniformly to another goal with probability Δ per step (eq. 6.10);
* the end effector stays at a point equidistant from all goals, so the proximity term −d(g)/κ of
  RBII is the same for every goal and cancels;
* the user command at an input step is one of K directions evenly spaced in the horizontal plane,
  drawn with P(j | g) ∝ exp(−β θ_j(g)), θ_j(g) the angle between direction j and the autonomy
  command toward g (computed by `sa_cli.algorithms.policy`, projected on the translation mode). Goals
  lie along some of the K directions, so the normaliser Σ_j exp(−β θ_j(g)) is the same for every goal;
* RBII-2 multiplies in exp(−β θ̄) with θ̄ the mean θ over the input steps of the last window: the
  generated likelihood equals it when each window holds one input step — either input every step
  with ``rbii.theta_window_s`` one step long, or input every ``input_every`` > window steps.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sa_cli.algorithms.inference.config import InferenceConfig
from sa_cli.algorithms.policy import autonomy_commands
from sa_cli.replay.trial import GoalChange, Trial, TrialInfo


def rational_trial(
    beta: float,
    rng: np.random.Generator,
    *,
    cfg: InferenceConfig | None = None,
    n_steps: int = 600,
    n_goals: int = 4,
    n_directions: int = 16,
    input_every: int = 1,
    speed: float = 0.1,
    radius: float = 0.5,
    subject: str = "s01",
    group: str = "uninjured",
    stage: str = "training",
    trial: int = 0,
) -> Trial:
    """One trial of a Boltzmann-rational RBII-2 user with rationality `beta`.

    Args:
        beta: the user's true β.
        rng: random generator.
        cfg: inference config (Δ, rate and the policy gains are taken from it).
        n_steps: steps at `cfg.rate` Hz.
        n_goals: goals (must divide `n_directions`).
        n_directions: K candidate command directions in the horizontal plane.
        input_every: a command every this many steps (zero command in between).
        speed: command magnitude (m/s).
        radius: goal distance from the (fixed) end effector (m).
        subject / group / stage / trial: metadata.

    Returns:
        A validated `Trial` (joystick3 translation mode throughout).

    Raises:
        ValueError: `n_goals` does not divide `n_directions`.
    """
    cfg = cfg or InferenceConfig()
    if n_directions % n_goals:
        raise ValueError("n_goals must divide n_directions")
    phi_dir = 2 * np.pi * np.arange(n_directions) / n_directions
    dirs = np.stack([np.cos(phi_dir), np.sin(phi_dir), np.zeros(n_directions)], axis=1)
    phi_goal = 2 * np.pi * np.arange(n_goals) / n_goals
    x0 = np.array([0.4, 0.0, 0.3])
    q0 = np.array([0.0, 0.0, 0.0, 1.0])
    goals = np.zeros((n_goals, 7))
    goals[:, :3] = x0 + radius * np.stack([np.cos(phi_goal), np.sin(phi_goal), np.zeros(n_goals)], axis=1)
    goals[:, 3:] = q0
    u_r = autonomy_commands(x0, q0, goals, None, cfg.policy)[:, :3]  # translation mode
    u_r = u_r / np.linalg.norm(u_r, axis=1, keepdims=True)
    theta = np.arccos(np.clip(dirs @ u_r.T, -1.0, 1.0))  # (K, G)
    logits = -beta * theta
    prob = np.exp(logits - logits.max(axis=0))
    prob /= prob.sum(axis=0)

    delta = cfg.rbii.delta
    true_goal = np.empty(n_steps, dtype=np.int64)
    true_goal[0] = rng.integers(n_goals)
    switch = rng.random(n_steps) < delta
    offset = rng.integers(1, n_goals, size=n_steps) if n_goals > 1 else np.zeros(n_steps, np.int64)
    for k in range(1, n_steps):
        true_goal[k] = (true_goal[k - 1] + offset[k]) % n_goals if switch[k] else true_goal[k - 1]

    u_h = np.zeros((n_steps, 6))
    steps = np.arange(0, n_steps, input_every)
    cum = np.cumsum(prob, axis=0)  # (K, G)
    draws = rng.random(steps.size)
    choice = np.minimum((cum[:, true_goal[steps]] < draws).sum(axis=0), n_directions - 1)
    u_h[steps, :3] = speed * dirs[choice]

    t = np.arange(n_steps) / cfg.rate
    names = tuple(f"g{i}" for i in range(n_goals))
    changes = [GoalChange(float(t[k]), names[true_goal[k - 1]], names[true_goal[k]])
               for k in np.nonzero(np.diff(true_goal))[0] + 1]
    return Trial.create(
        info=TrialInfo(study="synthetic-rbii2", subject=subject, group=group, interface="joystick3",
                       task="reach", trial=trial, stage=stage, change_of_intent=bool(changes), goal_names=names,
                       initial_goal=names[true_goal[0]]),
        trial_id=f"{subject}-{stage}-{trial:03d}", source="synthetic", start_ns=0, t=t,
        x=np.broadcast_to(x0, (n_steps, 3)), q=np.broadcast_to(q0, (n_steps, 4)), u_h=u_h,
        gripper=np.zeros(n_steps), mode=np.zeros(n_steps, np.int64), goals=goals,
        goal_names=names, true_goal=true_goal, goal_changes=changes, mode_names=("translation", "wrist", "finger"),
        extra={"true_beta": float(beta)},
    )


def rational_subjects(
    betas: Sequence[float],
    seed: int,
    *,
    n_training: int = 10,
    n_heldout: int = 0,
    heldout_stage: str = "teleop",
    cfg: InferenceConfig | None = None,
    n_steps: int = 600,
    n_goals: int = 4,
    n_directions: int = 16,
    input_every: int = 1,
    speed: float = 0.1,
    radius: float = 0.5,
    group: str = "uninjured",
) -> list[Trial]:
    """Training (and held-out) trials of several synthetic subjects, subject i with true β `betas[i]`.

    Args:
        betas: true β per subject (subjects are named s01, s02, ...).
        seed: root seed (one child seed per subject).
        n_training: training trials per subject.
        n_heldout: trials per subject in `heldout_stage`.
        heldout_stage: stage of the held-out trials.
        cfg / n_steps / n_goals / n_directions / input_every / speed / radius / group: passed to
            `rational_trial`.

    Returns:
        All trials, subject by subject.
    """
    trials = []
    for i, (beta, child) in enumerate(zip(betas, np.random.SeedSequence(seed).spawn(len(betas)), strict=True)):
        rng = np.random.default_rng(child)
        subject = f"s{i + 1:02d}"
        for k in range(n_training + n_heldout):
            stage = "training" if k < n_training else heldout_stage
            trials.append(rational_trial(
                float(beta), rng, cfg=cfg, n_steps=n_steps, n_goals=n_goals, n_directions=n_directions,
                input_every=input_every, speed=speed, radius=radius, subject=subject, group=group, stage=stage,
                trial=k,
            ))
    return trials
