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
step is paid once per step of the longest trial; `simulate_batch` puts several subjects in one batch.

In code, the users' state between steps is a frozen `UserState` (one row per trial) and each step above is
one pure function of arrays (`advance_noise`, `weighted_error`, `change_of_intent`, `goal_status`,
`resistance`, `choose_mode`, `press_switches`, `intended_direction`, `joystick_command` / `snp_command`,
`blend_assistance`, `end_step`), called in that order by `simulate_batch` (table in docs/simulation.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from sa_cli.algorithms.blending import assisted_command, pad_goals
from sa_cli.algorithms.interfaces import SNP_LABELS, Layout, SnpThresholds, classify_pressure, layout
from sa_cli.data import BoolArray, FloatArray, GoalChange, IntArray, Trial, TrialEvent, TrialInfo
from sa_cli.errors import SimulationError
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

    def as_row(self) -> dict[str, str | float]:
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
    start: FloatArray  # (7,) position + quaternion
    goals: FloatArray  # (G, 7)
    goal_names: tuple[str, ...]
    goal: int
    change_to: int = -1
    change_at: float = 0.5
    start_ns: int = 0
    source: str = ""


@dataclass
class AssistStep:
    """What the online shared-autonomy system produced at one step (all (B, ...))."""

    alpha: FloatArray
    confidence: FloatArray
    predicted_goal: IntArray
    belief: FloatArray
    u_r: FloatArray


class Assistant(Protocol):
    """Closed-loop shared autonomy over a batch (built in `sa_cli.sim.study`)."""

    def step(self, x: FloatArray, q: FloatArray, u_h: FloatArray, dof_mask: BoolArray) -> AssistStep:
        """One step: state, the user's command and the active-mode DoF mask → α, u_r, belief, g*, C."""
        ...


# ---------------------------------------------------------------------------------------------
# A batch's constants, the users' state, and what one step draws
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class InterfaceModel:
    """What the user model uses of its interface and of the goal tolerance (constant over a batch).

    Attributes:
        snp: a one-DoF-per-mode pressure interface (Sip-N-Puff, head array) rather than a joystick.
        masks: (M, 6) the DoFs each mode drives, in switching order.
        has_twist: (M,) modes that move the arm.
        weights: (6,) W = (1, 1, 1, r, r, r), r = `UserConfig.rot_scale` m/rad.
        tol_mode: (M,) a mode is done when the weighted error left in its DoFs is below this
            (`done_fraction` × the per-DoF share of the goal tolerance).
        v_dof: (6,) speed of a DoF at full joystick deflection, or for a soft sip/puff.
        v_mode_w: (M,) weighted full joystick speed of a mode (slowing near the goal divides by it).
        mode_dof: (M,) Sip-N-Puff: the one DoF of each mode (-1: none); joystick: -1.
        axis_dofs: (M, A) the DoF on each raw joystick axis in each mode; `axis_used` (M, A) where one is.
        thresholds: the Sip-N-Puff pressure classifier's thresholds.
        n_axes: raw axes (Sip-N-Puff: the pressure; joystick: 3).
        n_buttons: raw buttons (Sip-N-Puff: goal change; joystick: next mode, previous mode, goal change).
    """

    snp: bool
    masks: BoolArray
    has_twist: BoolArray
    weights: FloatArray
    tol_mode: FloatArray
    v_dof: FloatArray
    v_mode_w: FloatArray
    mode_dof: IntArray
    axis_dofs: IntArray
    axis_used: BoolArray
    thresholds: SnpThresholds
    n_axes: int
    n_buttons: int

    @property
    def n_modes(self) -> int:
        return int(self.masks.shape[0])


def interface_model(interface: str, cfg: UserConfig) -> InterfaceModel:
    """The `InterfaceModel` of an interface layout under `cfg`.

    Raises:
        ConfigError: unknown interface. SimulationError: a Sip-N-Puff mode that drives more than one DoF.
    """
    lay: Layout = layout(interface)
    snp = interface in ("snp", "headarray")
    masks = lay.masks[:, :6]
    n_modes = masks.shape[0]
    has_twist = np.asarray(masks.any(axis=1), dtype=bool)
    rs = cfg.rot_scale
    weights = np.array([1.0, 1.0, 1.0, rs, rs, rs])
    tol_dof = cfg.done_fraction * np.array(
        [cfg.pos_tol_m / math.sqrt(3)] * 3 + [rs * math.radians(cfg.rot_tol_deg) / math.sqrt(3)] * 3
    )
    tol_mode = np.sqrt((masks * tol_dof**2).sum(axis=1))
    rot_mode = masks[:, 3:].any(axis=1) & ~masks[:, :3].any(axis=1)
    mode_dof = np.full(n_modes, -1, dtype=np.int64)
    if snp:
        v_dof = np.array([cfg.snp_v_lin] * 3 + [cfg.snp_v_rot] * 3)
        if (masks.sum(axis=1) > 1).any():
            raise SimulationError(f"interface {interface}: Sip-N-Puff modes must drive one DoF each")
        mode_dof = np.where(has_twist, masks.argmax(axis=1), -1).astype(np.int64)
    else:
        v_dof = np.array([cfg.joystick_v_lin] * 3 + [cfg.joystick_v_rot] * 3)
    v_mode_w = np.where(rot_mode, cfg.joystick_v_rot * rs, cfg.joystick_v_lin)
    n_axes = 1 if snp else 3
    axis_dofs = np.zeros((n_modes, n_axes), dtype=np.int64)
    axis_used = np.zeros((n_modes, n_axes), dtype=bool)
    for m in range(n_modes):
        dofs = np.flatnonzero(masks[m])[:n_axes]  # the mode's DoFs feed the axes in order
        axis_dofs[m, : dofs.size], axis_used[m, : dofs.size] = dofs, True
    return InterfaceModel(snp, masks, has_twist, weights, tol_mode, v_dof, v_mode_w, mode_dof, axis_dofs,
                          axis_used, cfg.thresholds, n_axes, 1 if snp else 3)


@dataclass(frozen=True)
class RowTraits:
    """The subjects' traits row by row (B,): a batch may hold several subjects (of one interface).

    Attributes: those of `SubjectTraits` that the steps use (see there).
    """

    reaction_s: FloatArray
    switch_s: FloatArray
    deadband: FloatArray
    tremor: FloatArray
    speed: FloatArray
    approach_s: FloatArray
    snp_soft: FloatArray
    snp_hard: FloatArray
    snp_sd: FloatArray

    @classmethod
    def of(cls, traits: Sequence[SubjectTraits], counts: Sequence[int]) -> RowTraits:
        """`counts[i]` rows of `traits[i]`, in order."""
        def rows(name: str) -> FloatArray:
            return np.repeat(np.array([float(getattr(tr, name)) for tr in traits]), counts)

        return cls(rows("reaction_s"), rows("switch_s"), rows("deadband"), rows("tremor"), rows("speed"),
                   rows("approach_s"), rows("snp_soft"), rows("snp_hard"), rows("snp_sd"))


@dataclass(frozen=True)
class NoiseModel:
    """The subjects' noise processes per step of length dt, row by row.

    Attributes:
        rho: (B,) AR(1) coefficient of the direction perturbation, exp(−dt / noise_tau_s); `innov` = √(1 − ρ²).
        sigma: (B,) RMS angle of the intended direction (rad).
        rho_lapse: AR(1) coefficient of the log-scale of heavy-tailed noise, exp(−dt / noise_tail_tau_s).
        tail: σ of that log-normal scale (`UserConfig.noise_tail`; 0: Gaussian-like).
    """

    rho: FloatArray
    innov: FloatArray
    sigma: FloatArray
    rho_lapse: float
    tail: float

    @classmethod
    def of(cls, traits: Sequence[SubjectTraits], counts: Sequence[int], cfg: UserConfig) -> NoiseModel:
        """`counts[i]` rows of `traits[i]`, in order."""
        rho = [math.exp(-cfg.dt / max(tr.noise_tau_s, 1e-6)) for tr in traits]
        return cls(np.repeat(np.array(rho), counts), np.repeat(np.array([math.sqrt(1.0 - r**2) for r in rho]), counts),
                   np.repeat(np.array([math.radians(tr.noise_deg) for tr in traits]), counts),
                   math.exp(-cfg.dt / cfg.noise_tail_tau_s), cfg.noise_tail)


@dataclass(frozen=True)
class TrialBatch:
    """The trials of a batch as arrays (B rows).

    Attributes:
        goals: (B, G, 7) goal poses, padded (`sa_cli.algorithms.blending.pad_goals`).
        change_to: (B,) the goal of a change of intent (-1: none).
        change_at: (B,) the progress toward the first goal at which the user changes its mind.
        e0: (B,) weighted distance to the first goal at the start (progress = 1 − ‖W e‖ / e0).
    """

    goals: FloatArray
    change_to: IntArray
    change_at: FloatArray
    e0: FloatArray


@dataclass(frozen=True)
class UserState:
    """The simulated users of a batch between two steps (one row per trial, B).

    Attributes:
        goal: the goal each user heads for (changes once in a change-of-intent trial).
        changed: the user has changed its mind.
        mode: the active control mode.
        busy_until: the user does not decide before then (reaction time after a start or a change).
        target: the mode being switched to (-1: not switching).
        press_t0: when the current switch press began.
        held: a switch press (button or hard sip/puff) was held at the last step (presses act on edges).
        fresh: the next mode decision is the first of the trial or after a change of intent.
        last_arrival: when the user last arrived in a mode.
        resist_until: the user resists the assistance until then.
        pull: (B, 6) what the assistance added to the user's command at the last step (u_robot − u_h).
        active: the trial still runs (one more step after its goal is reached, so `end` follows it).
        reached: the goal has been reached.
        reached_t: when (NaN: not yet).
        n_steps: steps recorded so far.
        noise: (B, 6) the time-correlated perturbation of the intended direction.
        tremor: (B, 6) the short-correlated tremor.
        pressure: (B,) the pressure fluctuation of a soft sip/puff.
        lapse: (B,) the slowly varying log-scale of heavy-tailed angular noise.
    """

    goal: IntArray
    changed: BoolArray
    mode: IntArray
    busy_until: FloatArray
    target: IntArray
    press_t0: FloatArray
    held: BoolArray
    fresh: BoolArray
    last_arrival: FloatArray
    resist_until: FloatArray
    pull: FloatArray
    active: BoolArray
    reached: BoolArray
    reached_t: FloatArray
    n_steps: IntArray
    noise: FloatArray
    tremor: FloatArray
    pressure: FloatArray
    lapse: FloatArray


def initial_state(goal: IntArray, rt: RowTraits, rngs: Sequence[tuple[np.random.Generator, int]]) -> UserState:
    """Users at the start of their trials: in mode 0, reacting, with the noise processes drawn.

    Each subject's generator draws for its rows (`rngs`: (generator, rows), in row order), in this order:
    noise (b, 6), tremor (b, 6), pressure (b,), lapse (b,).
    """
    b = int(goal.shape[0])
    draws = [(rng.standard_normal((n, 6)), rng.standard_normal((n, 6)), rng.standard_normal(n), rng.standard_normal(n))
             for rng, n in rngs]
    noise, tremor, pressure, lapse = (_rows([d[j] for d in draws]) for j in range(4))
    return UserState(
        goal=goal.copy(), changed=np.zeros(b, dtype=bool), mode=np.zeros(b, dtype=np.int64),
        busy_until=rt.reaction_s.copy(), target=np.full(b, -1, dtype=np.int64), press_t0=np.zeros(b),
        held=np.zeros(b, dtype=bool), fresh=np.ones(b, dtype=bool), last_arrival=np.full(b, -np.inf),
        resist_until=np.full(b, -np.inf), pull=np.zeros((b, 6)), active=np.ones(b, dtype=bool),
        reached=np.zeros(b, dtype=bool), reached_t=np.full(b, np.nan), n_steps=np.zeros(b, dtype=np.int64),
        noise=noise, tremor=tremor, pressure=pressure, lapse=lapse,
    )


@dataclass(frozen=True)
class StepDraws:
    """The standard-normal innovations of one step, (B, 6) or (B,).

    Drawn for every row every step (`draw_step`), so each trial's stream does not depend on when the
    other trials of the batch end.
    """

    noise: FloatArray
    tremor: FloatArray
    pressure: FloatArray
    hard: FloatArray
    idle: FloatArray
    lapse: FloatArray


def draw_step(rng: np.random.Generator, b: int) -> StepDraws:
    """One step's draws, in this order: noise, tremor (b, 6); pressure, hard, idle, lapse (b,)."""
    noise = rng.standard_normal((b, 6))
    tremor = rng.standard_normal((b, 6))
    pressure = rng.standard_normal(b)
    hard = rng.standard_normal(b)
    idle = rng.standard_normal(b)
    lapse = rng.standard_normal(b)
    return StepDraws(noise, tremor, pressure, hard, idle, lapse)


def draw_steps(rngs: Sequence[tuple[np.random.Generator, int]]) -> StepDraws:
    """`draw_step` of each subject's generator for its rows ((generator, rows), in row order), stacked."""
    if len(rngs) == 1:
        return draw_step(*rngs[0])
    parts = [draw_step(rng, n) for rng, n in rngs]
    return StepDraws(*(_rows([getattr(d, f) for d in parts]) for f in ("noise", "tremor", "pressure", "hard", "idle",
                                                                        "lapse")))


def _rows(arrays: Sequence[FloatArray]) -> FloatArray:
    return arrays[0] if len(arrays) == 1 else np.concatenate(arrays, axis=0)


# ---------------------------------------------------------------------------------------------
# The steps of the simulated user (pure functions: arrays in, new arrays out)
# ---------------------------------------------------------------------------------------------


def advance_noise(s: UserState, draws: StepDraws, nm: NoiseModel) -> UserState:
    """Step 0 — the AR(1) noise processes: x ← ρ x + √(1 − ρ²) ξ.

    Direction noise with ρ = `NoiseModel.rho`; tremor with ρ = 0.5 (~0.15 s at 10 Hz); pressure
    fluctuation with ρ = 0.7; the heavy-tail log-scale with `NoiseModel.rho_lapse`. Each keeps unit variance.
    """
    return replace(
        s,
        noise=nm.rho[:, None] * s.noise + nm.innov[:, None] * draws.noise,
        tremor=0.5 * s.tremor + math.sqrt(0.75) * draws.tremor,
        pressure=0.7 * s.pressure + math.sqrt(0.51) * draws.pressure,
        lapse=nm.rho_lapse * s.lapse + math.sqrt(1.0 - nm.rho_lapse**2) * draws.lapse,
    )


def weighted_error(x: FloatArray, q: FloatArray, goals: FloatArray, goal: IntArray, weights: FloatArray
                   ) -> FloatArray:
    """Step 1 — perceive: W e, the 6-D error toward each row's current goal (`pose_error`), weighted."""
    return pose_error(x, q, goals[np.arange(goal.shape[0]), goal]) * weights


def change_of_intent(s: UserState, err_w: FloatArray, batch: TrialBatch, t: float, reaction_s: FloatArray
                     ) -> tuple[UserState, BoolArray]:
    """Step 2 — change of intent: once a user has covered `change_at` of the way toward its first goal.

    It heads for `change_to` from now on, re-plans (`fresh`) after `reaction_s`, and abandons a switch
    in progress. (The caller records the `GoalChange` and the goal-change button press.)

    Returns:
        The new state and the rows that changed their mind at this step.
    """
    progress = 1.0 - np.linalg.norm(err_w, axis=1) / batch.e0
    chg = s.active & (batch.change_to >= 0) & ~s.changed & (progress >= batch.change_at)
    if not chg.any():
        return s, chg
    return replace(
        s, goal=np.where(chg, batch.change_to, s.goal), changed=s.changed | chg,
        busy_until=np.where(chg, t + reaction_s, s.busy_until), target=np.where(chg, -1, s.target),
        fresh=s.fresh | chg,
    ), chg


@dataclass(frozen=True)
class GoalStatus:
    """Where each trial stands at this step (B,).

    Attributes:
        reached: within `pos_tol_m` and `rot_tol_deg` of the goal now.
        finishing: the step the goal is first reached (recorded, with the user idle; the trial ends after it).
        live: the user acts this step (active and not at its goal).
    """

    reached: BoolArray
    finishing: BoolArray
    live: BoolArray


def goal_status(err_w: FloatArray, weights: FloatArray, cfg: UserConfig, active: BoolArray,
                reached_before: BoolArray) -> GoalStatus:
    """Step 3 — termination test: is the unweighted error within the goal tolerance?"""
    err = err_w / weights
    reached = (np.linalg.norm(err[:, :3], axis=1) < cfg.pos_tol_m) & (
        np.linalg.norm(err[:, 3:], axis=1) < math.radians(cfg.rot_tol_deg)
    )
    finishing = active & reached & ~reached_before
    return GoalStatus(reached, finishing, active & ~reached)


@dataclass(frozen=True)
class Heading:
    """Which way the user wants to go (B, 6) and whether it resists the assistance (B,).

    Attributes:
        d_hat: unit weighted error direction (toward the goal).
        resisting: the user resists a pull against its intent.
        d_resist: where resisting, d_hat − `resist_away` × the pull's unit direction; else d_hat.
    """

    d_hat: FloatArray
    resisting: BoolArray
    d_resist: FloatArray


def resistance(s: UserState, err_w: FloatArray, live: BoolArray, t: float, weights: FloatArray, cfg: UserConfig
               ) -> tuple[UserState, Heading]:
    """Step 4 — resisting: the assistance's last push (`UserState.pull`) against the intent is noticed.

    A pull whose weighted component against the goal direction exceeds `resist_threshold` makes the user
    resist for `resist_hold_s` (teleop rows have no pull, so they never resist).
    """
    d_hat, _ = unit_vectors(err_w)
    pull_w = s.pull * weights
    against = -(pull_w * d_hat).sum(axis=1)
    resist_until = np.where(live & (against > cfg.resist_threshold), t + cfg.resist_hold_s, s.resist_until)
    resisting = live & (t <= resist_until + 1e-9)
    pull_hat, _ = unit_vectors(pull_w)
    d_resist = np.where(resisting[:, None], d_hat - cfg.resist_away * pull_hat, d_hat)
    return replace(s, resist_until=resist_until), Heading(d_hat, resisting, d_resist)


@dataclass(frozen=True)
class ModeChoice:
    """The mode decision of a step.

    Attributes:
        share: (B, M) weighted error left in each mode's DoFs (−∞ for modes that do not move the arm).
        r_cur: (B,) that of the active mode.
        moving: (B,) the user commands in the active mode at this step.
    """

    share: FloatArray
    r_cur: FloatArray
    moving: BoolArray


def choose_mode(s: UserState, err_w: FloatArray, head: Heading, live: BoolArray, t: float, im: InterfaceModel,
                cfg: UserConfig) -> tuple[UserState, ModeChoice]:
    """Step 5 — mode selection (greedy: finish the active mode, then the mode with most error left).

    A user who is free to decide (not reacting, not switching) starts switching (`target`) when its
    mode is done and another is not; at a (re)start it first leaves the active mode when another has far
    more error left (`plan_ratio`). With `resist_switch` a resisting Sip-N-Puff user switches to the mode
    whose axis best opposes the pull, unless it arrived in its mode less than `resist_hold_s` ago.
    Otherwise, with error left in the active mode, it moves.
    """
    rows = np.arange(s.mode.shape[0])
    mode = s.mode
    share = np.sqrt((err_w[:, None, :] ** 2 * im.masks[None]).sum(axis=2))  # (B, M)
    share = np.where(im.has_twist[None], share, -np.inf)
    r_cur = share[rows, mode]
    done_cur = ~(r_cur >= im.tol_mode[mode])
    other = share.copy()
    other[rows, mode] = -np.inf
    best = other.argmax(axis=1)
    r_best = other[rows, best]
    deciding = live & (t >= s.busy_until - 1e-9) & (s.target < 0)
    want_switch = deciding & done_cur & (r_best >= im.tol_mode[best])
    want_switch |= deciding & s.fresh & (r_cur < cfg.plan_ratio * r_best) & (r_best >= im.tol_mode[best])
    if im.snp and cfg.resist_switch:
        res_share = np.abs(head.d_resist[:, None, :] * im.masks[None]).max(axis=2)
        res_share = np.where(im.has_twist[None] & (share >= im.tol_mode[None]), res_share, -np.inf)
        res_best = res_share.argmax(axis=1)
        res_switch = (deciding & head.resisting & ~want_switch & (res_best != mode)
                      & (res_share[rows, res_best] > 1.5 * np.maximum(res_share[rows, mode], 0.0))
                      & (t >= s.last_arrival + cfg.resist_hold_s - 1e-9))
        want_switch |= res_switch
        best = np.where(res_switch, res_best, best)
    new = replace(s, fresh=s.fresh & ~deciding, target=np.where(want_switch, best, s.target),
                  press_t0=np.where(want_switch, t, s.press_t0))
    return new, ModeChoice(share, r_cur, deciding & ~done_cur)


@dataclass(frozen=True)
class Presses:
    """The mode-switch presses of a step (B,).

    Attributes:
        pressing: a switch press is held (button, or hard sip/puff).
        forward: toward the next mode (joystick button 0, hard sip) rather than the previous one.
        moving: `ModeChoice.moving`, plus the users who arrived in their mode and can act right away.
    """

    pressing: BoolArray
    forward: BoolArray
    moving: BoolArray


def press_switches(s: UserState, choice: ModeChoice, live: BoolArray, t: float, im: InterfaceModel,
                   cfg: UserConfig, switch_s: FloatArray) -> tuple[UserState, Presses]:
    """Step 6 — switching: one press per mode passed, `switch_s` each, the shortest way round the cycle.

    A press is held for `press_hold_s`. When a period is over and the user is in its target mode, it
    has arrived (it may act this step if that mode has error left); otherwise the next press begins.
    """
    rows = np.arange(s.mode.shape[0])
    switching = live & (s.target >= 0)
    elapsed = t - s.press_t0
    period_over = switching & (elapsed >= switch_s - 1e-9)
    arrived = period_over & (s.mode == s.target)
    target = np.where(arrived, -1, s.target)
    switching = switching & ~arrived
    restart = period_over & ~arrived
    elapsed = np.where(restart, 0.0, elapsed)
    pressing = switching & (elapsed < cfg.press_hold_s - 1e-9)
    n_modes = im.n_modes
    forward = ((target - s.mode) % n_modes) <= n_modes // 2
    moving = choice.moving
    if arrived.any():
        moving = moving | (arrived & (choice.share[rows, s.mode] >= im.tol_mode[s.mode]))
    new = replace(s, target=target, busy_until=np.where(arrived, t, s.busy_until),
                  last_arrival=np.where(arrived, t, s.last_arrival), press_t0=np.where(restart, t, s.press_t0))
    return new, Presses(pressing, forward, moving)


def steering_direction(head: Heading, snp: bool) -> FloatArray:
    """Step 7a — the direction the user steers by: d_hat, or (joystick, resisting) the unit d_resist.

    A one-DoF interface has only the axis's sign, so a Sip-N-Puff user keeps heading for its goal.
    """
    if snp:
        return head.d_hat
    return np.where(head.resisting[:, None], unit_vectors(head.d_resist)[0], head.d_hat)


def intended_direction(d_hat: FloatArray, noise: FloatArray, lapse: FloatArray, nm: NoiseModel) -> FloatArray:
    """Step 7b — the noisy intended direction: d_hat rotated by φ toward the noise's perpendicular part.

    φ = min(σ m ‖n⊥‖ / √5, π), where n⊥ is the part of the 6-D noise perpendicular to d_hat (E‖n⊥‖² = 5)
    and m = exp(tail · lapse − tail²) a slowly varying log-normal scale (heavy tails; E[m²] = 1 keeps the
    RMS angle at `noise_deg`).
    """
    perp = noise - (noise * d_hat).sum(axis=1, keepdims=True) * d_hat
    p_hat, p_norm = unit_vectors(perp)
    scale = np.exp(nm.tail * lapse - nm.tail**2)
    phi = np.minimum(nm.sigma * scale * p_norm / math.sqrt(5.0), math.pi)
    out: FloatArray = np.cos(phi)[:, None] * d_hat + np.sin(phi)[:, None] * p_hat
    return out


@dataclass(frozen=True)
class Command:
    """What the user's hand (or mouth) produced at a step.

    Attributes:
        u_h: (B, 6) the executed user twist (0 where the user does not act).
        axes: (B, A) raw axes: joystick deflection, or the pressure.
        intended: (B,) the Sip-N-Puff action meant (`SNP_LABELS` codes; -1 after the trial, or joystick).
        new_mode: (B,) the mode after this step's press.
        held: (B,) a switch press is held now (a press acts on its first step).
    """

    u_h: FloatArray
    axes: FloatArray
    intended: IntArray
    new_mode: IntArray
    held: BoolArray


def snp_command(c: FloatArray, s: UserState, presses: Presses, status: GoalStatus, draws: StepDraws,
                traits: RowTraits, im: InterfaceModel) -> Command:
    """Step 8 (Sip-N-Puff) — a soft puff (+) or sip (−) along the mode's DoF in the sign of the intent.

    The raw pressure is the soft level (`snp_soft` of the soft band, fluctuating by `snp_sd`), a hard
    level while pressing a switch (hard sip: next mode, hard puff: previous), else an idle ripple inside
    ε. The interface classifier (`classify_pressure`) decides what is executed; a hard sip/puff switches
    on its first step.
    """
    rows = np.arange(s.mode.shape[0])
    th = im.thresholds
    active, finishing, live = s.active, status.finishing, status.live
    pressing, forward = presses.pressing, presses.forward
    dof = im.mode_dof[s.mode]
    ci = c[rows, np.maximum(dof, 0)]
    move = presses.moving & (dof >= 0) & (np.abs(ci) > 1e-12)
    # Soft puff moves + along the mode axis, soft sip moves − (sip > 0 pressure, puff < 0).
    soft_level = th.epsilon + (th.soft - th.epsilon) * (traits.snp_soft + traits.snp_sd * s.pressure)
    hard_level = np.minimum(th.hard + (1.0 - th.hard) * traits.snp_hard + 0.03 * draws.hard, 1.0)
    idle_p = 0.15 * th.epsilon * np.tanh(draws.idle)
    p = np.where(move, np.where(ci > 0, -soft_level, soft_level), idle_p)
    p = np.where(pressing, np.where(forward, hard_level, -hard_level), p)
    intended = np.where(move, np.where(ci > 0, SOFT_PUFF, SOFT_SIP), NONE_LABEL)
    intended = np.where(pressing, np.where(forward, HARD_SIP, HARD_PUFF), intended)
    intended = np.where(live | finishing, intended, -1)
    acting = active & ~finishing
    p = np.where(acting, p, idle_p)
    label = classify_pressure(p, th)
    executed_dir = np.where(label == SOFT_PUFF, 1.0, np.where(label == SOFT_SIP, -1.0, 0.0))
    ok = acting & (dof >= 0)
    u_h = np.zeros((rows.size, 6))
    u_h[rows[ok], dof[ok]] = executed_dir[ok] * im.v_dof[dof[ok]]
    hard = (label == HARD_SIP) | (label == HARD_PUFF)
    edge = acting & hard & ~s.held
    new_mode = np.where(edge, (s.mode + np.where(label == HARD_SIP, 1, -1)) % im.n_modes, s.mode)
    return Command(np.where(live[:, None], u_h, 0.0), p[:, None], intended.astype(np.int64), new_mode, hard)


def joystick_command(c: FloatArray, s: UserState, choice: ModeChoice, presses: Presses, head: Heading,
                     status: GoalStatus, traits: RowTraits, im: InterfaceModel, cfg: UserConfig) -> Command:
    """Step 8 (joystick) — a deflection along the intended direction within the active mode.

    Magnitude ∝ the error left (÷ `approach_s` × the mode's full speed), within [`min_deflection`,
    `speed`]; while resisting at least `resist_deflection` (no more than the error left allows); plus
    tremor; components under the dead-band dropped. A trembling hand deflects the stick while idle too.
    A switch press is a button (0: next mode, 1: previous) that switches on its first step.
    """
    mode, r_cur, live, pressing = s.mode, choice.r_cur, status.live, presses.pressing
    mode_mask = im.masks[mode]
    c_hat, c_norm = unit_vectors(c)
    mag = np.clip(r_cur / (traits.approach_s * im.v_mode_w[mode]), cfg.min_deflection, traits.speed)
    push = np.minimum(cfg.resist_deflection, r_cur / (cfg.resist_approach_s * im.v_mode_w[mode]))
    mag = np.where(head.resisting, np.maximum(mag, push), mag)
    defl = c_hat * mag[:, None]
    tremor, deadband = traits.tremor[:, None], traits.deadband[:, None]
    defl = defl + tremor * np.where(mode_mask, s.tremor, 0.0)
    defl = np.where(np.abs(defl) < deadband, 0.0, np.clip(defl, -1.0, 1.0))
    defl = np.where((presses.moving & (c_norm > 1e-12))[:, None], defl, 0.0)
    trembling = traits.tremor > 0
    if trembling.any():
        idle = live & ~presses.moving & ~pressing & trembling
        shake = tremor * np.where(mode_mask, s.tremor, 0.0)
        shake = np.where(np.abs(shake) < deadband, 0.0, shake)
        defl = np.where(idle[:, None], shake, defl)
    u_h = defl * im.v_dof
    rows = np.arange(mode.shape[0])
    axes = np.where(im.axis_used[mode], defl[rows[:, None], im.axis_dofs[mode]], 0.0)
    press = pressing & ~s.held
    new_mode = np.where(press, (mode + np.where(presses.forward, 1, -1)) % im.n_modes, mode)
    return Command(np.where(live[:, None], u_h, 0.0), axes, np.full(rows.size, -1, dtype=np.int64), new_mode,
                   pressing)


def raw_buttons(changed: BoolArray, presses: Presses, im: InterfaceModel) -> FloatArray:
    """The raw buttons of a step (B, K): the goal-change button (last) and the joystick's mode buttons."""
    buttons = np.zeros((changed.shape[0], im.n_buttons))
    buttons[changed, im.n_buttons - 1] = 1.0
    if not im.snp:
        buttons[presses.pressing & presses.forward, 0] = 1.0
        buttons[presses.pressing & ~presses.forward, 1] = 1.0
    return buttons


def blend_assistance(x: FloatArray, q: FloatArray, u_h: FloatArray, dof_mask: BoolArray, live: BoolArray,
                     active: BoolArray, groups: Sequence[tuple[IntArray, Assistant]]
                     ) -> tuple[FloatArray, list[tuple[IntArray, AssistStep]]]:
    """Step 9 — shared control: each assistant's rows execute u = (1 − α) u_h + α u_r (`assisted_command`).

    An assistant whose rows have all ended is no longer stepped (nothing it returns would be recorded).
    This is the one step with state outside `UserState`: the assistants' own (the online inference).

    Returns:
        The executed twists u_robot (B, 6) (0 where the user does not act) and each stepped assistant's rows
        and output.
    """
    u_robot = u_h.copy()
    outs: list[tuple[IntArray, AssistStep]] = []
    for idx, helper in groups:
        if not active[idx].any():
            continue
        step = helper.step(x[idx], q[idx], u_h[idx], dof_mask[idx])
        u_robot[idx], _ = assisted_command(u_h[idx], step.u_r, step.alpha, live[idx])
        outs.append((idx, step))
    return np.where(live[:, None], u_robot, 0.0), outs


def end_step(s: UserState, status: GoalStatus, cmd: Command, pull: FloatArray, k: int, t: float) -> UserState:
    """Step 10 — bookkeeping: the press edge, the assistance's pull, the new mode, reached/ended trials."""
    return replace(
        s, held=cmd.held, pull=pull, reached_t=np.where(status.finishing, t, s.reached_t),
        reached=s.reached | status.finishing, n_steps=np.where(s.active, k + 1, s.n_steps),
        mode=np.where(status.live, cmd.new_mode, s.mode), active=status.live | status.finishing,
    )


def unit_vectors(v: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Unit vectors along the last axis and their norms (zero vectors stay zero)."""
    n = np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]
    return v / np.where(n > 1e-12, n, 1.0), n[..., 0]


# ---------------------------------------------------------------------------------------------
# The batch loop and its records
# ---------------------------------------------------------------------------------------------


class _Buffers:
    """Per-step records of a batch (B, T, ...)."""

    def __init__(self, b: int, t: int, g: int, n_axes: int, n_buttons: int) -> None:
        self.x = np.zeros((b, t, 3))
        self.q = np.zeros((b, t, 4))
        self.u_h = np.zeros((b, t, 6))
        self.u_robot = np.zeros((b, t, 6))
        self.mode = np.zeros((b, t), dtype=np.int64)
        self.true_goal = np.zeros((b, t), dtype=np.int64)
        self.axes = np.zeros((b, t, n_axes))
        self.buttons = np.zeros((b, t, n_buttons))
        self.intended = np.zeros((b, t), dtype=np.int64)
        self.alpha = np.zeros((b, t))
        self.confidence = np.zeros((b, t))
        self.predicted = np.zeros((b, t), dtype=np.int64)
        self.belief = np.zeros((b, t, g))
        self.u_r = np.zeros((b, t, 6))

    def record(self, k: int, cmd: Command, buttons: FloatArray, u_robot: FloatArray,
               assist: Sequence[tuple[IntArray, AssistStep]]) -> None:
        """Step 11 — logging: the user's signals, the executed twist and the assistants' outputs at step k."""
        for idx, step in assist:
            self.alpha[idx, k], self.confidence[idx, k] = step.alpha, step.confidence
            self.predicted[idx, k], self.u_r[idx, k] = step.predicted_goal, step.u_r
            self.belief[idx, k, : step.belief.shape[1]] = step.belief
        self.u_h[:, k], self.u_robot[:, k] = cmd.u_h, u_robot
        self.axes[:, k], self.buttons[:, k], self.intended[:, k] = cmd.axes, buttons, cmd.intended


def simulate_trials(
    traits: SubjectTraits,
    specs: list[TrialSpec],
    cfg: UserConfig,
    rng: np.random.Generator,
    assistant: Assistant | None = None,
    assistants: Sequence[tuple[IntArray, Assistant]] = (),
) -> list[Trial]:
    """Simulate a batch of trials of one subject in lock-step.

    Each step runs the user model's steps in order (module docstring; one function each):
    `advance_noise`, `weighted_error` (perceive), `change_of_intent`, `goal_status`, `resistance`,
    `choose_mode`, `press_switches`, `steering_direction` + `intended_direction`, `snp_command` or
    `joystick_command`, `blend_assistance`, logging, `end_step`, then the end effector integrates
    the executed twist (`EndEffector.step`). `simulate_batch` runs several subjects at once.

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
    groups = [(np.arange(len(specs)), assistant)] if assistant is not None else list(assistants)
    return simulate_batch([(traits, specs, rng)], cfg, groups)[0]


def simulate_batch(
    subjects: Sequence[tuple[SubjectTraits, list[TrialSpec], np.random.Generator]],
    cfg: UserConfig,
    assistants: Sequence[tuple[IntArray, Assistant]] = (),
) -> list[list[Trial]]:
    """Simulate the trials of several subjects (one interface) in one lock-step batch.

    Rows are the subjects' specs one after the other; each subject's generator draws for its own rows
    only, so every subject's trials are those `simulate_trials` gives it alone (the per-step Python cost
    is paid once for the whole batch).

    Args:
        subjects: (traits, specs, rng) per subject.
        cfg: user-model and interface parameters (shared).
        assistants: (row indices into the concatenated specs, assistant) pairs; other rows are teleoperated.

    Returns:
        Per subject, its trials in the order of its specs (see `simulate_trials`).

    Raises:
        SimulationError: subjects of different interfaces, or inconsistent specs.
    """
    parts = [(tr, sp, rng) for tr, sp, rng in subjects if sp]
    if not parts:
        return [[] for _ in subjects]
    interfaces = {tr.interface for tr, _, _ in parts}
    if len(interfaces) > 1:
        raise SimulationError(f"one lock-step batch needs one interface, got {', '.join(sorted(interfaces))}")
    specs = [spec for _, sp, _ in parts for spec in sp]
    counts = [len(sp) for _, sp, _ in parts]
    rngs = [(rng, n) for (_, _, rng), n in zip(parts, counts, strict=True)]
    groups = [(np.asarray(i, dtype=np.int64), a) for i, a in assistants]
    assisted = np.zeros(len(specs), dtype=bool)
    for idx, _ in groups:
        assisted[idx] = True
    im = interface_model(parts[0][0].interface, cfg)
    rt = RowTraits.of([tr for tr, _, _ in parts], counts)
    nm = NoiseModel.of([tr for tr, _, _ in parts], counts, cfg)
    n_steps_max = int(round(cfg.max_trial_s * cfg.rate_hz)) + 2
    for spec in specs:
        if spec.goals.ndim != 2 or spec.goals.shape[1] != 7:
            raise SimulationError(f"trial {spec.trial_id}: goals must be (G, 7)")
    goals, _ = pad_goals([spec.goals for spec in specs])
    first = np.array([spec.goal for spec in specs], dtype=np.int64)
    ee = EndEffector(np.stack([spec.start[:3] for spec in specs]), np.stack([spec.start[3:7] for spec in specs]))
    e0 = np.maximum(np.linalg.norm(weighted_error(ee.x, ee.q, goals, first, im.weights), axis=1), 1e-9)
    batch = TrialBatch(goals, np.array([spec.change_to for spec in specs], dtype=np.int64),
                       np.array([spec.change_at for spec in specs], dtype=float), e0)
    buf = _Buffers(len(specs), n_steps_max, goals.shape[1], im.n_axes, im.n_buttons)
    changes: list[list[GoalChange]] = [[] for _ in specs]
    s = initial_state(first, rt, rngs)

    for k in range(n_steps_max):
        t = k / cfg.rate_hz
        draws = draw_steps(rngs)
        s = advance_noise(s, draws, nm)
        buf.x[:, k], buf.q[:, k], buf.mode[:, k] = ee.x, ee.q, s.mode
        err_w = weighted_error(ee.x, ee.q, goals, s.goal, im.weights)
        before = s
        s, chg = change_of_intent(s, err_w, batch, t, rt.reaction_s)
        if chg.any():
            for i in np.flatnonzero(chg):
                names = specs[i].goal_names
                changes[i].append(GoalChange(t, names[before.goal[i]], names[batch.change_to[i]]))
            err_w = weighted_error(ee.x, ee.q, goals, s.goal, im.weights)
        buf.true_goal[:, k] = s.goal
        status = goal_status(err_w, im.weights, cfg, s.active, s.reached)
        s, head = resistance(s, err_w, status.live, t, im.weights, cfg)
        s, choice = choose_mode(s, err_w, head, status.live, t, im, cfg)
        s, presses = press_switches(s, choice, status.live, t, im, cfg, rt.switch_s)
        mode_mask = im.masks[s.mode]
        c = np.where(mode_mask, intended_direction(steering_direction(head, im.snp), s.noise, s.lapse, nm), 0.0)
        if im.snp:
            cmd = snp_command(c, s, presses, status, draws, rt, im)
        else:
            cmd = joystick_command(c, s, choice, presses, head, status, rt, im, cfg)
        u_robot, assist = blend_assistance(ee.x, ee.q, cmd.u_h, mode_mask, status.live, s.active, groups)
        buf.record(k, cmd, raw_buttons(chg, presses, im), u_robot, assist)
        s = end_step(s, status, cmd, u_robot - cmd.u_h, k, t)
        ee.step(u_robot, cfg.dt, status.live)  # integration: the end effector moves by the executed twist
        if not s.active.any():
            break

    lay = layout(parts[0][0].interface)
    trials = [
        _to_trial(i, specs[i], buf, int(s.n_steps[i]), float(s.reached_t[i]), changes[i], lay, cfg,
                  bool(assisted[i]))
        for i in range(len(specs))
    ]
    out: list[list[Trial]] = []
    start = 0
    for _, sp, _ in subjects:
        n = len(sp)
        out.append(trials[start:start + n])
        start += n
    return out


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
    optional: dict[str, FloatArray | IntArray] = {}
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
