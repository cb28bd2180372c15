"""Counterfactual shared control: re-run recorded trials with another arbitration method (DESIGN §6).

**Assumption (stated in every output): the user's commands are replayed, not re-generated.** The
recorded u_h stream (and the recorded control mode, which sets the DoF mask the estimator sees) drives
the arm step by step exactly as it was logged; a real user would have reacted to the assistance (less
correction, earlier stops), so the counterfactual isolates what the arbitration alone changes.

Each step k (the trial's own clock, dt = t[k+1] − t[k]):

1. the online estimator of `method` (`sa_cli.algorithms.inference.online.OnlineEstimator`) takes the
   simulated pose, the recorded u_h[k] and the mode's DoF mask → belief, g*, confidence C;
2. the autonomy command toward g* is `policy.autonomy_commands` (potential field), α = `blending.alpha(C)`
   and the executed twist is u = (1 − α) u_h + α u_r (eq. 6.11–6.12);
3. the kinematic end effector (`sa_cli.sim.kinematics.EndEffector`, the same integrator as the study
   simulator) moves by u·dt;
4. the trial is complete when the pose is within `pos_tol_m` and `rot_tol_deg` of the trial's final
   intended goal (the same test as the simulated users' ``goal_reached``).

All trials of a call run in lock-step as one batch (goals padded with a mask).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from sa_cli.algorithms import blending, policy
from sa_cli.algorithms.inference.base import get_method
from sa_cli.algorithms.inference.config import InferenceConfig
from sa_cli.algorithms.inference.online import OnlineEstimator
from sa_cli.algorithms.interfaces import layout
from sa_cli.errors import ConfigError, SimulationError
from sa_cli.replay.trial import Trial
from sa_cli.sim.kinematics import EndEffector, Workspace, pose_error
from sa_cli.stats.metrics import goal_reached_time, mode_switches, path_length

ASSUMPTION = "the user's commands are replayed, not re-generated"


@dataclass(frozen=True)
class CounterfactualConfig:
    """Options of `sa robot counterfactual` (TOML table `[counterfactual]`).

    Attributes:
        method: arbitration method (a registered inference method: rbii2, rbii1, memory, amnesic).
        pos_tol_m: completion position tolerance (as the simulated users' goal test).
        rot_tol_deg: completion orientation tolerance.
        inference: inference / blending / policy settings.
    """

    section: ClassVar[str] = "counterfactual"  # its table in a TOML config (sa_cli.config.build_config)

    method: str = "rbii2"
    pos_tol_m: float = 0.02
    rot_tol_deg: float = 8.0
    inference: InferenceConfig = field(default_factory=InferenceConfig)

    def validate(self) -> None:
        """Raises: ConfigError for bad tolerances or an unknown method."""
        if not self.pos_tol_m > 0 or not self.rot_tol_deg > 0:
            raise ConfigError("counterfactual tolerances must be > 0")
        try:
            get_method(self.method)
        except Exception as exc:
            raise ConfigError(f"unknown arbitration method {self.method!r}: {exc}") from None
        self.inference.validate()


@dataclass(frozen=True)
class CounterfactualResult:
    """One trial's recorded and counterfactual outcome (times in s, lengths in m; NaN = not reached)."""

    trial_id: str
    subject: str
    stage: str
    assistance: str
    method: str
    recorded_completion_s: float
    counterfactual_completion_s: float
    recorded_path_m: float
    counterfactual_path_m: float
    recorded_mode_switches: int
    counterfactual_mode_switches: int
    recorded_reached: bool
    counterfactual_reached: bool
    final_goal: str
    x: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 3)))
    alpha: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    @property
    def completion_change_s(self) -> float:
        """Counterfactual minus recorded completion time (negative = faster)."""
        return self.counterfactual_completion_s - self.recorded_completion_s


def _final_goal(trial: Trial) -> int:
    known = trial.true_goal[trial.true_goal >= 0]
    if known.size == 0:
        raise SimulationError(f"trial {trial.trial_id}: no intended goal recorded", trial.source or None)
    return int(known[-1])


def recorded_completion(trial: Trial, pos_tol_m: float, rot_tol_deg: float) -> tuple[float, int | None]:
    """Completion time (s from the first step) and step of the recording: its `goal_reached` event
    (`sa_cli.stats.metrics.goal_reached_time`, as the study metrics), else the first step within tolerance
    of the final goal (the test the counterfactual arm is held to); (NaN, None) when it never got there."""
    reached = goal_reached_time(trial)
    if reached is not None:
        t_abs = reached + float(trial.t[0])
        k = int(np.searchsorted(trial.t, t_abs - 1e-9))
        return reached, min(k, trial.n_steps - 1)
    g = _final_goal(trial)
    err = pose_error(trial.x, trial.q, trial.goals[g][None, :])
    ok = (np.linalg.norm(err[:, :3], axis=1) <= pos_tol_m) & (np.linalg.norm(err[:, 3:], axis=1)
                                                              <= np.radians(rot_tol_deg))
    if ok.any():
        k = int(np.argmax(ok))
        return float(trial.t[k] - trial.t[0]), k
    return float("nan"), None


def run_counterfactual(
    trials: Sequence[Trial],
    cfg: CounterfactualConfig,
    betas: Sequence[float] | None = None,
) -> list[CounterfactualResult]:
    """Re-run `trials` in closed loop with `cfg.method` arbitrating (see the module docstring).

    Args:
        trials: recorded trials (u_h, mode, goals, true_goal and x/q at the start are used).
        cfg: method, tolerances, inference settings.
        betas: per-trial rationality β for rbii2 (None: `cfg.inference.rbii.beta`).

    Returns:
        One result per trial, in order.

    Raises:
        SimulationError: a trial without steps or without an intended goal.
        ConfigError: `betas` of the wrong length.
    """
    cfg.validate()
    if not trials:
        return []
    b = len(trials)
    for tr in trials:
        if tr.n_steps < 2:
            raise SimulationError(f"trial {tr.trial_id}: fewer than 2 steps", tr.source or None)
    if betas is not None and len(betas) != b:
        raise ConfigError(f"{len(betas)} betas for {b} trials")
    n_max = max(tr.n_steps for tr in trials)
    goals, mask = blending.pad_goals([tr.goals for tr in trials])
    u_h = np.zeros((b, n_max, 6))
    dof = np.ones((b, n_max, 6), bool)
    dt = np.zeros((b, n_max))
    length = np.array([tr.n_steps for tr in trials])
    final = np.array([_final_goal(tr) for tr in trials])
    for i, tr in enumerate(trials):
        u_h[i, : tr.n_steps] = tr.u_h
        try:
            lay = layout(tr.info.interface)
            dof[i, : tr.n_steps] = lay.twist_mask(tr.mode)
        except ConfigError:
            pass  # unknown interface: every DoF observable
        d = np.diff(tr.t)
        dt[i, : tr.n_steps - 1] = d
        dt[i, tr.n_steps - 1] = d[-1]
    params = None if betas is None else {"beta": np.asarray(betas, float)}
    est = OnlineEstimator(goals, mask, cfg.inference, method=cfg.method, params=params)
    x0 = np.stack([tr.x[0] for tr in trials])
    q0 = np.stack([tr.q[0] for tr in trials])
    ws = Workspace(low=tuple(np.minimum(np.array(Workspace().low), x0.min(0) - 0.5)),
                   high=tuple(np.maximum(np.array(Workspace().high), x0.max(0) + 0.5)))
    ee = EndEffector(x0, q0, ws)
    xs = np.zeros((b, n_max, 3))
    alphas = np.zeros((b, n_max))
    done_step = np.full(b, -1)
    active = np.ones(b, bool)
    rows = np.arange(b)
    goal_final = goals[rows, final]
    rot_tol = np.radians(cfg.rot_tol_deg)
    for k in range(n_max):
        active &= k < length
        xs[:, k] = ee.x
        err = pose_error(ee.x, ee.q, goal_final)
        reached = (np.linalg.norm(err[:, :3], axis=1) <= cfg.pos_tol_m) & (np.linalg.norm(err[:, 3:], axis=1)
                                                                           <= rot_tol)
        newly = active & reached & (done_step < 0)
        done_step[newly] = k
        active &= done_step < 0
        if not active.any():
            break
        _, g_star, conf = est.step(ee.x, ee.q, u_h[:, k], dof[:, k], active)
        u_r_all = policy.autonomy_commands(ee.x, ee.q, goals, mask, cfg.inference.policy)
        u_r = u_r_all[rows, g_star]
        u, a = blending.assisted_command(u_h[:, k], u_r, blending.alpha(conf, cfg.inference.blend), active)
        alphas[:, k] = a
        # One integration per step with each trial's own dt (the integrator takes a scalar dt).
        for d in np.unique(dt[active, k]):
            sel = active & (dt[:, k] == d)
            ee.step(u, float(d), sel)
    out = []
    for i, tr in enumerate(trials):
        rec_t, rec_k = recorded_completion(tr, cfg.pos_tol_m, cfg.rot_tol_deg)
        rec_end = tr.n_steps if rec_k is None else rec_k + 1
        cf_k = int(done_step[i])
        cf_end = tr.n_steps if cf_k < 0 else cf_k + 1
        out.append(CounterfactualResult(
            trial_id=tr.trial_id, subject=tr.info.subject, stage=tr.info.stage, assistance=tr.info.assistance,
            method=cfg.method, recorded_completion_s=rec_t,
            counterfactual_completion_s=float(tr.t[cf_k] - tr.t[0]) if cf_k >= 0 else float("nan"),
            recorded_path_m=path_length(tr.x[:rec_end]), counterfactual_path_m=path_length(xs[i, :cf_end]),
            recorded_mode_switches=mode_switches(tr.mode[:rec_end]),
            counterfactual_mode_switches=mode_switches(tr.mode[:cf_end]),
            recorded_reached=rec_k is not None, counterfactual_reached=cf_k >= 0,
            final_goal=tr.goal_names[final[i]], x=xs[i, :cf_end].copy(), alpha=alphas[i, :cf_end].copy(),
        ))
    return out


def summarize_counterfactual(results: Sequence[CounterfactualResult]) -> dict[str, float | int | str]:
    """Totals over trials: counts, median changes, and how many were faster than recorded."""
    both = [r for r in results if r.recorded_reached and r.counterfactual_reached]
    faster = sum(r.counterfactual_completion_s < r.recorded_completion_s for r in both)

    def med(values: list[float]) -> float:
        return float(np.median(values)) if values else float("nan")

    return {
        "assumption": ASSUMPTION,
        "method": results[0].method if results else "",
        "n_trials": len(results),
        "n_recorded_reached": sum(r.recorded_reached for r in results),
        "n_counterfactual_reached": sum(r.counterfactual_reached for r in results),
        "n_faster": int(faster),
        "fraction_faster": faster / len(both) if both else float("nan"),
        "median_recorded_completion_s": med([r.recorded_completion_s for r in both]),
        "median_counterfactual_completion_s": med([r.counterfactual_completion_s for r in both]),
        "median_completion_change_s": med([r.completion_change_s for r in both]),
        "median_path_change_m": med([r.counterfactual_path_m - r.recorded_path_m for r in both]),
        "median_mode_switch_change": med(
            [float(r.counterfactual_mode_switches - r.recorded_mode_switches) for r in both]),
    }
