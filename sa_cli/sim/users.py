"""Synthetic study participants: a noisy, mode-constrained controller driving a kinematic end effector.

A synthetic user is **not** an RBII-2 agent (that would make `fit-beta` circular, DESIGN §6). Each
step (the analysis rate, 10 Hz) it

1. perceives the 6-D error toward its current goal, e = (x_g − x, axis-angle(q_g q⁻¹)), weighted
   by ``W = (1, 1, 1, r, r, r)`` (r = `UserConfig.rot_scale` m/rad) so metres and radians compare;
2. if the active mode can no longer reduce the error (its share of ‖We‖ is within tolerance), it
   switches to the mode with the largest remaining share (``strategy: greedy, finish the mode``),
   pressing the switch button (joystick) or hard-sipping/puffing (Sip-N-Puff, shortest way round
   the mode cycle) once per mode passed, each press taking `switch_s`; at a (re)start it first leaves
   the active mode when another has far more error left (`UserConfig.plan_ratio`);
3. otherwise it commands along its *intended direction* — the unit vector of We rotated away by
   an angle whose RMS is the subject's `noise_deg` (a time-correlated perturbation, correlation time
   `noise_tau_s`) — restricted to the DoFs of the active mode. On a joystick the deflection is
   proportional to the remaining error (slowing near the goal, saturating at the preferred `speed`),
   with tremor (end users) added and an input dead-band applied; on a Sip-N-Puff it is a soft sip or
   puff (constant speed) in the sign of the intended component, produced as a raw pressure signal that
   the interface classifier (`sa_cli.algorithms.interfaces.classify_pressure`) turns into the
   executed action;
4. waits `reaction_s` at the start of a trial and after it changes its mind (change-of-intent trials:
   when it has covered `change_at` of the way toward its first goal, it presses the goal-change button
   and heads for the new goal);
5. stops when the pose is within `pos_tol_m` and `rot_tol_deg` of its goal (event ``goal_reached``).

Under shared autonomy an `Assistant` (built from the online inference, see `sa_cli.sim.study`) sees the
same state and the user's command each step and returns α, u_r, belief, confidence and g*; the arm
executes u = (1 − α) u_h + α u_r while the user keeps acting toward its own goal. When what the
assistance added last step (u_robot − u_h) pulls against its intent, the user *resists* for a while:
full joystick deflection, directed away from the pull as well as toward its goal (`UserConfig.resist_*`;
teleop trials never resist). docs/simulation.md explains why a confident wrong RBII-1 prediction can
still hold the arm (the push (1 − α) v against the pull α k_a s).

All trials of one subject × condition run in lock-step (a batch dimension B), so the Python cost per
step is paid once per step of the longest trial.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from sa_cli.algorithms.blending import assisted_command, pad_goals
from sa_cli.algorithms.interfaces import SNP_LABELS, Layout, SnpThresholds, classify_pressure, layout
from sa_cli.errors import SimulationError
from sa_cli.replay.trial import GoalChange, Trial, TrialEvent, TrialInfo
from sa_cli.sim.kinematics import EndEffector, pose_error

TRAIT_NAMES: tuple[str, ...] = (
    "noise_deg", "noise_tau_s", "reaction_s", "switch_s", "deadband", "tremor", "speed", "approach_s",
    "snp_soft", "snp_hard", "snp_sd",
)
"""Per-subject traits drawn from the study design's distributions (see `docs/simulation.md`)."""

SOFT_SIP, SOFT_PUFF, HARD_SIP, HARD_PUFF = (SNP_LABELS.index(n) for n in
                                            ("soft_sip", "soft_puff", "hard_sip", "hard_puff"))
NONE_LABEL = SNP_LABELS.index("none")


@dataclass(frozen=True)
class SubjectTraits:
    """One synthetic participant's true traits (the ground truth written to `subjects.csv`).

    Attributes:
        noise_deg: RMS angle (deg) between the intended and the true goal direction (6-D, weighted).
        noise_tau_s: correlation time of that angular perturbation (s).
        reaction_s: delay before acting at a trial start and after a change of intent (s).
        switch_s: time per mode-switch press (s).
        deadband: joystick dead-band, fraction of full deflection; components below it are dropped.
        tremor: RMS tremor deflection (fraction of full), joystick end users only (0 otherwise).
        speed: preferred (maximum) joystick deflection, fraction of full.
        approach_s: time constant of slowing near the goal (deflection ∝ error / approach_s).
        snp_soft: soft pressure level as a fraction of the soft band (ε, soft].
        snp_hard: hard pressure level as a fraction of [hard, 1] (values > 1 saturate at 1).
        snp_sd: pressure fluctuation (RMS) as a fraction of the soft band.
    """

    subject: str
    group: str
    interface: str
    noise_deg: float
    noise_tau_s: float = 0.5
    reaction_s: float = 0.4
    switch_s: float = 0.8
    deadband: float = 0.05
    tremor: float = 0.0
    speed: float = 0.8
    approach_s: float = 1.0
    snp_soft: float = 0.5
    snp_hard: float = 0.8
    snp_sd: float = 0.08

    def as_row(self) -> dict[str, Any]:
        """A `subjects.csv` row."""
        return {k: getattr(self, k) for k in ("subject", "group", "interface", *TRAIT_NAMES)}


@dataclass(frozen=True)
class UserConfig:
    """Study-wide parameters of the user model and the simulated interfaces (choices, documented)."""

    rate_hz: float = 10.0
    max_trial_s: float = 120.0
    pos_tol_m: float = 0.02
    rot_tol_deg: float = 8.0
    rot_scale: float = 0.15  # m per rad: weight of orientation error against position error
    done_fraction: float = 0.8  # a mode is done when its error share is below this × tolerance
    min_deflection: float = 0.1125  # joystick deflection never drops below this while moving (0.0225 m/s)
    press_hold_s: float = 0.2  # how long a button / hard sip-puff is held
    noise_tail: float = 0.0  # σ of the log-normal scale of the angular noise (0: Gaussian-like)
    noise_tail_tau_s: float = 1.0  # correlation time of that scale (s)
    joystick_v_lin: float = 0.20  # m/s at full deflection (the Kinova arm's Cartesian maximum)
    joystick_v_rot: float = 0.6  # rad/s at full deflection
    snp_v_lin: float = 0.07  # m/s for a soft sip/puff
    snp_v_rot: float = 0.3  # rad/s for a soft sip/puff
    plan_ratio: float = 0.5  # at a (re)start, leave the active mode if its error share < this × the best's
    resist_threshold: float = 0.01  # m/s (weighted): assistance against the intent that the user notices
    resist_hold_s: float = 1.0  # how long the user keeps resisting after the last pull against it
    resist_deflection: float = 1.0  # joystick deflection while resisting (full)
    resist_approach_s: float = 0.3  # ... but no more than the remaining error / this time (no overshoot)
    resist_switch: bool = False  # Sip-N-Puff: switch to the mode whose axis best opposes the pull
    resist_away: float = 1.0  # weight of "directly away from the pull" in the resisting direction
    snp_epsilon: float = SnpThresholds().epsilon
    snp_soft: float = SnpThresholds().soft
    snp_hard: float = SnpThresholds().hard

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def thresholds(self) -> SnpThresholds:
        return SnpThresholds(self.snp_epsilon, self.snp_soft, self.snp_hard)

    def validate(self) -> None:
        """Raises: SimulationError for non-physical values."""
        positive = ("rate_hz", "max_trial_s", "pos_tol_m", "rot_tol_deg", "rot_scale", "joystick_v_lin",
                    "joystick_v_rot", "snp_v_lin", "snp_v_rot", "press_hold_s")
        for name in positive:
            if not getattr(self, name) > 0:
                raise SimulationError(f"user.{name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.plan_ratio <= 1:
            raise SimulationError(f"user.plan_ratio must be in [0, 1], got {self.plan_ratio}")
        if not (self.resist_threshold > 0 and self.resist_hold_s >= 0 and 0 < self.resist_deflection <= 1
                and self.resist_approach_s > 0 and self.resist_away >= 0):
            raise SimulationError("user.resist_*: need threshold > 0, hold >= 0, deflection in (0, 1], "
                                  "approach > 0, away >= 0")
        if not 0 < self.done_fraction <= 1:
            raise SimulationError(f"user.done_fraction must be in (0, 1], got {self.done_fraction}")
        self.thresholds.validate()
        # A soft step must not jump over the per-axis stopping band (else a Sip-N-Puff user oscillates).
        tol_lin = self.done_fraction * self.pos_tol_m / math.sqrt(3)
        tol_rot = self.done_fraction * math.radians(self.rot_tol_deg) / math.sqrt(3)
        if self.snp_v_lin * self.dt > 2 * tol_lin or self.snp_v_rot * self.dt > 2 * tol_rot:
            raise SimulationError("user: Sip-N-Puff speed too high for the goal tolerance at this rate")


@dataclass(frozen=True)
class TrialSpec:
    """What one simulated trial is: metadata, start pose, goals, the intended goal (and a change)."""

    info: TrialInfo
    trial_id: str
    start: np.ndarray  # (7,) position + quaternion
    goals: np.ndarray  # (G, 7)
    goal_names: tuple[str, ...]
    goal: int
    change_to: int = -1
    change_at: float = 0.5
    start_ns: int = 0
    source: str = ""


@dataclass
class AssistStep:
    """What the online shared-autonomy system produced at one step (all (B, ...))."""

    alpha: np.ndarray
    confidence: np.ndarray
    predicted_goal: np.ndarray
    belief: np.ndarray
    u_r: np.ndarray


class Assistant(Protocol):
    """Closed-loop shared autonomy over a batch (built in `sa_cli.sim.study`)."""

    def step(self, x: np.ndarray, q: np.ndarray, u_h: np.ndarray, dof_mask: np.ndarray) -> AssistStep:
        """One step: state, the user's command and the active-mode DoF mask → α, u_r, belief, g*, C."""
        ...


@dataclass
class _Buffers:
    """Per-step records of a batch (B, T, ...)."""

    b: int
    t: int
    g: int
    n_axes: int
    n_buttons: int
    x: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        b, t, g = self.b, self.t, self.g
        self.x = np.zeros((b, t, 3))
        self.q = np.zeros((b, t, 4))
        self.u_h = np.zeros((b, t, 6))
        self.u_robot = np.zeros((b, t, 6))
        self.mode = np.zeros((b, t), dtype=np.int64)
        self.true_goal = np.zeros((b, t), dtype=np.int64)
        self.axes = np.zeros((b, t, self.n_axes))
        self.buttons = np.zeros((b, t, self.n_buttons))
        self.intended = np.zeros((b, t), dtype=np.int64)
        self.alpha = np.zeros((b, t))
        self.confidence = np.zeros((b, t))
        self.predicted = np.zeros((b, t), dtype=np.int64)
        self.belief = np.zeros((b, t, g))
        self.u_r = np.zeros((b, t, 6))


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]
    return v / np.where(n > 1e-12, n, 1.0), n[..., 0]


def simulate_trials(
    traits: SubjectTraits,
    specs: list[TrialSpec],
    cfg: UserConfig,
    rng: np.random.Generator,
    assistant: Assistant | None = None,
    assistants: Sequence[tuple[np.ndarray, Assistant]] = (),
) -> list[Trial]:
    """Simulate a batch of trials of one subject in lock-step.

    Args:
        traits: the subject.
        specs: the trials (any goal counts; padded internally).
        cfg: user-model and interface parameters.
        rng: the random stream of this batch (the only source of randomness).
        assistant: shared autonomy for every trial of the batch (None = teleoperation).
        assistants: instead, (row indices, assistant) pairs: each assistant drives only its rows (so
            teleop and shared conditions can run in one lock-step batch); other rows are teleoperated.

    Returns:
        One `Trial` per spec, in order, with raw interface signals, modes, commands, events, goal
        changes and (with an assistant) the online α, confidence, g*, belief and u_r. `extra` holds
        ``intended_action`` (the Sip-N-Puff action the user meant, as `SNP_LABELS` codes, or -1) and
        ``reached`` (bool).

    Raises:
        SimulationError: an unknown interface or inconsistent specs.
    """
    if not specs:
        return []
    groups = [(np.arange(len(specs)), assistant)] if assistant is not None else [
        (np.asarray(i, dtype=np.int64), a) for i, a in assistants]
    assisted = np.zeros(len(specs), dtype=bool)
    for idx, _ in groups:
        assisted[idx] = True
    lay: Layout = layout(traits.interface)
    snp = traits.interface in ("snp", "headarray")
    dt = cfg.dt
    bsz = len(specs)
    n_steps_max = int(round(cfg.max_trial_s * cfg.rate_hz)) + 2
    for s in specs:
        if s.goals.ndim != 2 or s.goals.shape[1] != 7:
            raise SimulationError(f"trial {s.trial_id}: goals must be (G, 7)")
    goals, goal_mask = pad_goals([s.goals for s in specs])
    cur_goal = np.array([s.goal for s in specs], dtype=np.int64)
    change_to = np.array([s.change_to for s in specs], dtype=np.int64)
    change_at = np.array([s.change_at for s in specs])
    changed = np.zeros(bsz, dtype=bool)
    ee = EndEffector(np.stack([s.start[:3] for s in specs]), np.stack([s.start[3:7] for s in specs]))

    masks = lay.masks[:, :6]  # (M, 6)
    n_modes = masks.shape[0]
    has_twist = masks.any(axis=1)
    rs = cfg.rot_scale
    weights = np.array([1.0, 1.0, 1.0, rs, rs, rs])
    tol_dof = cfg.done_fraction * np.array(
        [cfg.pos_tol_m / math.sqrt(3)] * 3 + [rs * math.radians(cfg.rot_tol_deg) / math.sqrt(3)] * 3
    )
    tol_mode = np.sqrt((masks * tol_dof**2).sum(axis=1))
    rot_mode = masks[:, 3:].any(axis=1) & ~masks[:, :3].any(axis=1)
    if snp:
        v_dof = np.array([cfg.snp_v_lin] * 3 + [cfg.snp_v_rot] * 3)
        if (masks.sum(axis=1) > 1).any():
            raise SimulationError(f"interface {traits.interface}: Sip-N-Puff modes must drive one DoF each")
        mode_dof = np.where(has_twist, masks.argmax(axis=1), -1)
    else:
        v_dof = np.array([cfg.joystick_v_lin] * 3 + [cfg.joystick_v_rot] * 3)
    v_mode_w = np.where(rot_mode, cfg.joystick_v_rot * rs, cfg.joystick_v_lin)  # weighted full speed
    dof_index = [np.flatnonzero(m) for m in masks]  # which DoFs feed which joystick axes
    th = cfg.thresholds
    soft_band = th.soft - th.epsilon

    n_axes = 1 if snp else 3
    n_buttons = 1 if snp else 3  # snp: [goal_change]; joystick: [next, previous, goal_change]
    buf = _Buffers(bsz, n_steps_max, goals.shape[1], n_axes, n_buttons)

    mode = np.zeros(bsz, dtype=np.int64)
    busy_until = np.full(bsz, traits.reaction_s)
    target = np.full(bsz, -1, dtype=np.int64)
    press_t0 = np.zeros(bsz)
    prev_hard = np.zeros(bsz, dtype=bool)
    active = np.ones(bsz, dtype=bool)
    reached_any = np.zeros(bsz, dtype=bool)
    n_steps = np.zeros(bsz, dtype=np.int64)
    reached_t = np.full(bsz, np.nan)
    changes: list[list[GoalChange]] = [[] for _ in specs]
    pull = np.zeros((bsz, 6))  # what the assistance added to the user's command last step (u_robot − u_h)
    resist_until = np.full(bsz, -np.inf)  # the user resists a pull against its intent until then
    fresh = np.ones(bsz, dtype=bool)  # the first mode decision of the trial (or after a change of intent)
    last_arrival = np.full(bsz, -np.inf)  # when the user last arrived in a mode (no resist switch before + hold)

    e_first = pose_error(ee.x, ee.q, goals[np.arange(bsz), cur_goal]) * weights
    e0 = np.maximum(np.linalg.norm(e_first, axis=1), 1e-9)
    rho = math.exp(-dt / max(traits.noise_tau_s, 1e-6))
    innov = math.sqrt(1.0 - rho**2)
    noise = rng.standard_normal((bsz, 6))
    tremor = rng.standard_normal((bsz, 6))
    sigma = math.radians(traits.noise_deg)
    pressure_fluct = rng.standard_normal(bsz)
    lapse = rng.standard_normal(bsz)
    rho_lapse = math.exp(-dt / cfg.noise_tail_tau_s)
    rows = np.arange(bsz)

    for k in range(n_steps_max):
        t = k / cfg.rate_hz
        # Random draws happen for every row every step, so each trial's stream does not depend on
        # when the other trials of the batch end.
        xi_noise = rng.standard_normal((bsz, 6))
        xi_tremor = rng.standard_normal((bsz, 6))
        xi_p = rng.standard_normal(bsz)
        xi_hard = rng.standard_normal(bsz)
        xi_idle = rng.standard_normal(bsz)
        xi_lapse = rng.standard_normal(bsz)
        noise = rho * noise + innov * xi_noise
        tremor = 0.5 * tremor + math.sqrt(0.75) * xi_tremor  # short-correlated tremor (~0.15 s)
        pressure_fluct = 0.7 * pressure_fluct + math.sqrt(0.51) * xi_p
        lapse = rho_lapse * lapse + math.sqrt(1.0 - rho_lapse**2) * xi_lapse

        buf.x[:, k], buf.q[:, k], buf.mode[:, k] = ee.x, ee.q, mode
        buttons = np.zeros((bsz, n_buttons))

        # Change of intent: press the goal-change button, re-plan after a reaction time.
        err_w = pose_error(ee.x, ee.q, goals[rows, cur_goal]) * weights
        progress = 1.0 - np.linalg.norm(err_w, axis=1) / e0
        chg = active & (change_to >= 0) & ~changed & (progress >= change_at)
        if chg.any():
            for i in np.flatnonzero(chg):
                changes[i].append(GoalChange(t, specs[i].goal_names[cur_goal[i]], specs[i].goal_names[change_to[i]]))
            cur_goal = np.where(chg, change_to, cur_goal)
            changed |= chg
            busy_until = np.where(chg, t + traits.reaction_s, busy_until)
            target = np.where(chg, -1, target)
            fresh |= chg
            buttons[chg, n_buttons - 1] = 1.0
            err_w = pose_error(ee.x, ee.q, goals[rows, cur_goal]) * weights
        buf.true_goal[:, k] = cur_goal
        err = err_w / weights
        reached = (np.linalg.norm(err[:, :3], axis=1) < cfg.pos_tol_m) & (
            np.linalg.norm(err[:, 3:], axis=1) < math.radians(cfg.rot_tol_deg)
        )
        finishing = active & reached & ~reached_any  # the step the goal is reached
        live = active & ~reached

        # Resisting (shared trials only): the arm moves against the intent (the assistance's part of the
        # executed command has a component against the error) → push harder, directly away from the pull.
        d_hat, _ = _unit(err_w)
        pull_w = pull * weights
        against = -(pull_w * d_hat).sum(axis=1)
        resist_until = np.where(live & (against > cfg.resist_threshold), t + cfg.resist_hold_s, resist_until)
        resisting = live & (t <= resist_until + 1e-9)
        pull_hat, _ = _unit(pull_w)
        d_resist = np.where(resisting[:, None], d_hat - cfg.resist_away * pull_hat, d_hat)

        # Mode selection (greedy: finish the active mode, then the mode with most error left).
        share = np.sqrt((err_w[:, None, :] ** 2 * masks[None]).sum(axis=2))  # (B, M)
        share = np.where(has_twist[None], share, -np.inf)
        r_cur = share[rows, mode]
        done_cur = ~(r_cur >= tol_mode[mode])
        other = share.copy()
        other[rows, mode] = -np.inf
        best = other.argmax(axis=1)
        r_best = other[rows, best]
        deciding = live & (t >= busy_until - 1e-9) & (target < 0)
        want_switch = deciding & done_cur & (r_best >= tol_mode[best])
        # Plan at a (re)start: begin with the mode that has by far the most error left, not the active one.
        want_switch |= deciding & fresh & (r_cur < cfg.plan_ratio * r_best) & (r_best >= tol_mode[best])
        fresh &= ~deciding
        if snp and cfg.resist_switch:
            # Resisting on a one-DoF interface: switch to the mode whose axis best opposes the pull (the
            # largest component of the resisting direction), unless just arrived in a mode.
            res_share = np.abs(d_resist[:, None, :] * masks[None]).max(axis=2)
            res_share = np.where(has_twist[None] & (share >= tol_mode[None]), res_share, -np.inf)
            res_best = res_share.argmax(axis=1)
            res_switch = (deciding & resisting & ~want_switch & (res_best != mode)
                          & (res_share[rows, res_best] > 1.5 * np.maximum(res_share[rows, mode], 0.0))
                          & (t >= last_arrival + cfg.resist_hold_s - 1e-9))
            want_switch |= res_switch
            best = np.where(res_switch, res_best, best)
        target = np.where(want_switch, best, target)
        press_t0 = np.where(want_switch, t, press_t0)
        moving = deciding & ~done_cur

        # Switching: one press per mode passed, shortest way round the cycle.
        switching = live & (target >= 0)
        elapsed = t - press_t0
        period_over = switching & (elapsed >= traits.switch_s - 1e-9)
        arrived = period_over & (mode == target)
        target = np.where(arrived, -1, target)
        busy_until = np.where(arrived, t, busy_until)
        last_arrival = np.where(arrived, t, last_arrival)
        switching &= ~arrived
        restart = period_over & ~arrived
        press_t0 = np.where(restart, t, press_t0)
        elapsed = np.where(restart, 0.0, elapsed)
        pressing = switching & (elapsed < cfg.press_hold_s - 1e-9)
        forward = ((target - mode) % n_modes) <= n_modes // 2
        if arrived.any():
            # It can act in the new mode right away this step if the switch time is over.
            share_now = share[rows, mode]
            moving |= arrived & (share_now >= tol_mode[mode])

        # Commands along the noisy intended direction, restricted to the active mode.
        if not snp:  # a one-DoF interface has only the axis's sign: the user keeps heading for its goal
            d_hat = np.where(resisting[:, None], _unit(d_resist)[0], d_hat)
        perp = noise - (noise * d_hat).sum(axis=1, keepdims=True) * d_hat
        p_hat, p_norm = _unit(perp)
        # Heavy-tailed angle: a slowly varying log-normal scale (E[m²] = 1 keeps the RMS at noise_deg).
        scale = np.exp(cfg.noise_tail * lapse - cfg.noise_tail**2)
        phi = np.minimum(sigma * scale * p_norm / math.sqrt(5.0), math.pi)
        d_noisy = np.cos(phi)[:, None] * d_hat + np.sin(phi)[:, None] * p_hat
        mode_mask = masks[mode]  # (B, 6)
        c = np.where(mode_mask, d_noisy, 0.0)
        u_h = np.zeros((bsz, 6))
        axes = np.zeros((bsz, n_axes))
        intended = np.full(bsz, -1, dtype=np.int64)
        new_mode = mode.copy()
        if snp:
            dof = mode_dof[mode]
            ci = c[rows, np.maximum(dof, 0)]
            move = moving & (dof >= 0) & (np.abs(ci) > 1e-12)
            # Soft puff moves + along the mode axis, soft sip moves − (sip > 0 pressure, puff < 0).
            soft_level = th.epsilon + soft_band * (traits.snp_soft + traits.snp_sd * pressure_fluct)
            hard_level = np.minimum(th.hard + (1.0 - th.hard) * traits.snp_hard + 0.03 * xi_hard, 1.0)
            idle_p = 0.15 * th.epsilon * np.tanh(xi_idle)
            p = idle_p.copy()
            p = np.where(move, np.where(ci > 0, -soft_level, soft_level), p)
            p = np.where(pressing, np.where(forward, hard_level, -hard_level), p)
            intended = np.where(move, np.where(ci > 0, SOFT_PUFF, SOFT_SIP), NONE_LABEL)
            intended = np.where(pressing, np.where(forward, HARD_SIP, HARD_PUFF), intended)
            intended = np.where(live | finishing, intended, -1)
            p = np.where(active & ~finishing, p, idle_p)
            label = classify_pressure(p, th)
            executed_dir = np.where(label == SOFT_PUFF, 1.0, np.where(label == SOFT_SIP, -1.0, 0.0))
            ok = active & ~finishing & (dof >= 0)
            u_h[rows[ok], dof[ok]] = executed_dir[ok] * v_dof[dof[ok]]
            hard = (label == HARD_SIP) | (label == HARD_PUFF)
            edge = active & ~finishing & hard & ~prev_hard
            new_mode = np.where(edge, (mode + np.where(label == HARD_SIP, 1, -1)) % n_modes, mode)
            prev_hard = hard
            axes[:, 0] = p
        else:
            c_hat, c_norm = _unit(c)
            mag = np.clip(r_cur / (traits.approach_s * v_mode_w[mode]), cfg.min_deflection, traits.speed)
            # Resisting: full deflection, but not beyond what the remaining error allows.
            push = np.minimum(cfg.resist_deflection, r_cur / (cfg.resist_approach_s * v_mode_w[mode]))
            mag = np.where(resisting, np.maximum(mag, push), mag)
            defl = c_hat * mag[:, None]
            defl = defl + traits.tremor * np.where(mode_mask, tremor, 0.0)
            defl = np.where(np.abs(defl) < traits.deadband, 0.0, np.clip(defl, -1.0, 1.0))
            defl = np.where((moving & (c_norm > 1e-12))[:, None], defl, 0.0)
            if traits.tremor > 0:  # a trembling hand deflects the stick even while not commanding
                idle = live & ~moving & ~pressing
                shake = traits.tremor * np.where(mode_mask, tremor, 0.0)
                shake = np.where(np.abs(shake) < traits.deadband, 0.0, shake)
                defl = np.where(idle[:, None], shake, defl)
            u_h = defl * v_dof
            for m in range(n_modes):
                sel = mode == m
                if sel.any() and dof_index[m].size:
                    idx = dof_index[m][:n_axes]
                    axes[sel, : idx.size] = defl[sel][:, idx]
            press = pressing & ~prev_hard
            buttons[pressing & forward, 0] = 1.0
            buttons[pressing & ~forward, 1] = 1.0
            new_mode = np.where(press, (mode + np.where(forward, 1, -1)) % n_modes, mode)
            prev_hard = pressing
        u_h = np.where(live[:, None], u_h, 0.0)

        u_robot = u_h.copy()
        for idx, helper in groups:
            step = helper.step(ee.x[idx], ee.q[idx], u_h[idx], mode_mask[idx])
            u_robot[idx], _ = assisted_command(u_h[idx], step.u_r, step.alpha, live[idx])
            buf.alpha[idx, k], buf.confidence[idx, k] = step.alpha, step.confidence
            buf.predicted[idx, k], buf.u_r[idx, k] = step.predicted_goal, step.u_r
            buf.belief[idx, k, : step.belief.shape[1]] = step.belief
        u_robot = np.where(live[:, None], u_robot, 0.0)
        pull = u_robot - u_h
        buf.u_h[:, k], buf.u_robot[:, k] = u_h, u_robot
        buf.axes[:, k], buf.buttons[:, k], buf.intended[:, k] = axes, buttons, intended

        reached_t = np.where(finishing, t, reached_t)
        reached_any |= finishing
        n_steps = np.where(active, k + 1, n_steps)
        ee.step(u_robot, dt, live)
        mode = np.where(live, new_mode, mode)
        active = live | finishing  # one more (still) step after reaching, so `end` follows `goal_reached`
        if not active.any():
            break

    return [
        _to_trial(i, specs[i], buf, int(n_steps[i]), float(reached_t[i]), changes[i], lay, cfg, bool(assisted[i]))
        for i in range(bsz)
    ]


def _to_trial(
    i: int, spec: TrialSpec, buf: _Buffers, n: int, reached_t: float, changes: list[GoalChange],
    lay: Layout, cfg: UserConfig, assisted: bool,
) -> Trial:
    g = spec.goals.shape[0]
    t = np.arange(n) / cfg.rate_hz
    events = [TrialEvent(0.0, "start", spec.goal_names[spec.goal])]
    final_goal = spec.goal_names[int(buf.true_goal[i, n - 1])]
    if np.isfinite(reached_t):
        events.append(TrialEvent(reached_t, "goal_reached", final_goal))
    events.append(TrialEvent(float(t[-1]), "end", final_goal))
    optional: dict[str, Any] = {}
    if assisted:
        optional = {
            "alpha": buf.alpha[i, :n], "confidence": buf.confidence[i, :n],
            "predicted_goal": buf.predicted[i, :n], "belief": buf.belief[i, :n, :g], "u_r": buf.u_r[i, :n],
        }
    return Trial.create(
        info=spec.info, trial_id=spec.trial_id, source=spec.source, start_ns=spec.start_ns, t=t,
        x=buf.x[i, :n], q=buf.q[i, :n], u_h=buf.u_h[i, :n], gripper=np.zeros(n), mode=buf.mode[i, :n],
        goals=spec.goals, goal_names=spec.goal_names, true_goal=buf.true_goal[i, :n],
        u_robot=buf.u_robot[i, :n], raw_axes=buf.axes[i, :n], raw_buttons=buf.buttons[i, :n],
        mode_names=lay.mode_names, events=events, goal_changes=changes,
        extra={"intended_action": buf.intended[i, :n].copy(), "reached": bool(np.isfinite(reached_t))},
        **optional,
    )
