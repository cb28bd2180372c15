"""Peer intent-inference methods (DESIGN §3 "Peers"), run by the same replay with the same metrics.

- ``javdani``: hindsight-optimization goal predictor (Javdani, Srinivasa, Bagnell, RSS 2015, "Shared
  autonomy via hindsight optimization", eq. 1–3 and the authors' released ``GoalPredictor`` /
  ``HuberAssistancePolicy``): log b(g) −= Q_g(x, u_h) − V_g(x), normalised, top probability capped.
- ``dft``: dynamic-field filter (Gopinath, Jain, Argall, RA-L 2017; Gopinath & Argall, TNSRE 2020):
  Ṗ = −P/τ + h/τ + Λ(σ(c) − ½), τ short while the user gives input and long while idle.
- ``argall-bayes``: interface-aware Bayesian update (Gopinath, Nejati Javaremi, Argall, ICRA 2021,
  "Customized handling of unintended interface operation in assistive robots"; the authors' released
  ``IntentInference``): b(g) ∝ b(g)·Σ_a Σ_φ p(φ_m | φ) p(φ | a) p(a | s, g), with a per-subject
  confusion table p(φ_m | φ) (the interface registers φ_m when the user meant φ).

Each method has one *observation* function (vectorised over any leading dims, so the batched run
evaluates it for all (B, T) steps at once: `javdani_advantage`, `dft_features` + `dft_confidence`,
`argall_measured_command` + `argall_command_likelihood`) and one *update* function of its state
(`javdani_update`, `dft_update`, `argall_update`). `run` loops only the update over time; the
`Stepper` of each method (for `OnlineEstimator`) calls the very same functions one step at a time.
Options: `JavdaniConfig`, `DftConfig`, `ArgallBayesConfig` (``[inference.javdani|dft|argall]``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, TypeVar, overload

import numpy as np

from sa_cli.algorithms.inference.base import (
    MethodParams,
    MethodResult,
    StepInput,
    StepOutput,
    distances,
    finish,
    log_normalize,
    logsumexp,
    register,
    uniform_log,
)
from sa_cli.algorithms.inference.batch import TrialBatch
from sa_cli.algorithms.inference.config import (
    ARGALL_COMMANDS,
    ArgallBayesConfig,
    DftConfig,
    InferenceConfig,
    JavdaniConfig,
)
from sa_cli.algorithms.interfaces import project
from sa_cli.algorithms.policy import PolicyConfig, autonomy_commands
from sa_cli.algorithms.rotations import quat_from_rotvec, quat_multiply, rotation_vector
from sa_cli.data import BoolArray, FloatArray, IntArray
from sa_cli.errors import ConfigError

_CHUNK = 64  # time steps per vectorised block of the observation functions (bounds memory)


def _unit_quat(q: FloatArray) -> tuple[FloatArray, BoolArray]:
    """(q/‖q‖, known) where known = ‖q‖ > 1e-9 (a zero quaternion means "orientation unknown")."""
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    known = n[..., 0] > 1e-9
    return q / np.where(n > 1e-9, n, 1.0), known


def _cosine(u: FloatArray, v: FloatArray, eps: float = 1e-12) -> FloatArray:
    """cos∠(u, v) along the last axis; 0 where either vector is ~0."""
    nu = np.linalg.norm(u, axis=-1)
    nv = np.linalg.norm(v, axis=-1)
    ok = (nu > eps) & (nv > eps)
    dot = np.sum(u * v, axis=-1)
    return np.where(ok, np.clip(dot / np.where(ok, nu * nv, 1.0), -1.0, 1.0), 0.0)


_X = TypeVar("_X", FloatArray, BoolArray, IntArray)
_Y = TypeVar("_Y", FloatArray, BoolArray, IntArray)
_R_co = TypeVar("_R_co", covariant=True)


class _ChunkFn(Protocol[_R_co]):
    """A function of a chunk of steps: fn(x, q, u_h, dof_mask, *extra) (extra: per-step masks)."""

    def __call__(self, x: FloatArray, q: FloatArray, u_h: FloatArray, dof_mask: BoolArray, /,
                 *extra: BoolArray) -> _R_co: ...


@overload
def _over_time(fn: _ChunkFn[tuple[_X, _Y]], batch: TrialBatch, *extra_per_step: BoolArray) -> tuple[_X, _Y]: ...


@overload
def _over_time(fn: _ChunkFn[_X], batch: TrialBatch, *extra_per_step: BoolArray) -> _X: ...


def _over_time(fn: _ChunkFn[object], batch: TrialBatch, *extra_per_step: BoolArray) -> object:
    """Evaluate fn(x, q, u_h, dof_mask, *extra) on (B, c, ...) chunks of the batch's time axis; its array, or
    tuple of arrays, concatenated over the chunks."""
    t_len = batch.n_steps_max
    outs: list[object] = []
    for s in range(0, max(t_len, 1), _CHUNK):
        e = min(s + _CHUNK, t_len)
        outs.append(fn(batch.x[:, s:e], batch.q[:, s:e], batch.u_h[:, s:e], batch.dof_mask[:, s:e],
                       *(a[:, s:e] for a in extra_per_step)))
    tuples = [o for o in outs if isinstance(o, tuple)]
    if tuples:
        return tuple(np.concatenate([o[i] for o in tuples], axis=1) for i in range(len(tuples[0])))
    return np.concatenate([o for o in outs if isinstance(o, np.ndarray)], axis=1)


# ==============================================================================================
# javdani — hindsight-optimization predictor
# ==============================================================================================


def huber_value(d: FloatArray, linear: float, switch: float, constant: float) -> FloatArray:
    """Huber cost-to-go V(d) of the released ``HuberAssistancePolicy`` (Javdani et al. 2015, §V-A).

    V(d) = ½(L/δ)·d² + c·d for d ≤ δ, and (L + c)·d − L·δ/2 beyond (continuous, C¹ at δ).

    Args:
        d: distances (m or rad), any shape.
        linear, switch, constant: L, δ, c.
    """
    quad = 0.5 * (linear / switch) * d * d + constant * d
    lin = (linear + constant) * d - 0.5 * linear * switch
    return np.where(d <= switch, quad, lin)


def huber_step_cost(d: FloatArray, linear: float, switch: float, constant: float, dt: float) -> FloatArray:
    """Cost of applying a command for Δt at distance d: Δt·V'(d) = Δt·((L/δ)·d + c) for d ≤ δ, Δt·(L + c) beyond."""
    return dt * np.where(d <= switch, (linear / switch) * d + constant, linear + constant)


def quaternion_distance(q_a: FloatArray, q_b: FloatArray) -> FloatArray:
    """Rotation angle in [0, π] between quaternions (x, y, z, w): the length of the shortest rotation
    taking q_a to q_b (`policy.rotation_vector`, the autonomy's own orientation error)."""
    angle: FloatArray = np.linalg.norm(rotation_vector(q_a, q_b), axis=-1)
    return angle


def javdani_advantage(
    x: FloatArray, q: FloatArray, u_h: FloatArray, goals: FloatArray, jcfg: JavdaniConfig
) -> FloatArray:
    """Q_g(x, u_h) − V_g(x) of every goal (Javdani et al. 2015, eq. 3 with the Huber cost of §V-A).

    Q_g(x, u) = cost(x) + V_g(x'), x' = x after applying u for Δt (`action_time_s`): translation
    x + Δt·v, rotation exp(Δt·ω) q. V_g = V_trans(‖x_g − x‖) + w_r·V_rot(angle(q, q_g)) (`huber_value`),
    cost = Δt·V'(d) per part (`huber_step_cost`). Goals or hands without orientation add no rotation term.

    Args:
        x: (..., 3); q: (..., 4); u_h: (..., 6).
        goals: (..., G, 7) (leading dims broadcast against x).
        jcfg: the options.

    Returns:
        (..., G) Q − V (≥ 0 up to rounding for any command that does not beat the cost).
    """
    dt = jcfg.action_time_s
    lt, st, ct = jcfg.translation_linear, jcfg.translation_switch, jcfg.translation_constant
    x_next = x + dt * u_h[..., :3]
    d_now = distances(x, goals)
    d_next = distances(x_next, goals)
    adv = huber_step_cost(d_now, lt, st, ct, dt) + huber_value(d_next, lt, st, ct) - huber_value(d_now, lt, st, ct)
    if jcfg.rotation and jcfg.rotation_weight > 0:
        lr, sr, cr = jcfg.rotation_linear, jcfg.rotation_switch, jcfg.rotation_constant
        q_hand, hand_known = _unit_quat(q)
        q_goal, goal_known = _unit_quat(goals[..., 3:7])
        q_next = quat_multiply(quat_from_rotvec(u_h[..., 3:] * dt), q_hand)  # exp(ω dt) ⊗ q
        r_now = quaternion_distance(q_hand[..., None, :], q_goal)
        r_next = quaternion_distance(q_next[..., None, :], q_goal)
        rot = huber_step_cost(r_now, lr, sr, cr, dt) + huber_value(r_next, lr, sr, cr) - huber_value(r_now, lr, sr, cr)
        known = hand_known[..., None] & goal_known
        adv = adv + np.where(known, jcfg.rotation_weight * rot, 0.0)
    return adv


def cap_top_probability(log_b: FloatArray, goal_mask: BoolArray, cap: float) -> FloatArray:
    """The released ``GoalPredictor.clip_prob``: if the top probability exceeds `cap`, set it to `cap` and
    add the excess in equal parts to every other valid goal (p ← p + excess/(n − 1)). No-op with < 2 goals.

    Args:
        log_b: (..., G) normalised log-probabilities (−inf at padding goals); goal_mask: (..., G).
        cap: the maximum probability (0.99).

    Returns:
        (..., G) capped log-probabilities (still normalised).
    """
    n = goal_mask.sum(axis=-1, keepdims=True)
    masked = np.where(goal_mask, log_b, -np.inf)
    top = np.argmax(masked, axis=-1)[..., None]
    log_top = np.take_along_axis(masked, top, axis=-1)
    over = (n >= 2) & (log_top > np.log(cap))
    if not over.any():
        return log_b
    excess = np.where(over, np.exp(np.minimum(log_top, 0.0)) - cap, 0.0)
    with np.errstate(divide="ignore"):
        log_share = np.log(excess / np.maximum(n - 1, 1))
    raised = np.logaddexp(log_b, log_share)
    is_top = np.arange(log_b.shape[-1]) == top
    out = np.where(is_top, np.log(cap), raised)
    return np.where(over & goal_mask, out, log_b)


def javdani_update(
    log_b: FloatArray, advantage: FloatArray, goal_mask: BoolArray, scale: float, cap: float
) -> FloatArray:
    """One step of the predictor: log b(g) −= s·(Q_g − V_g), normalise, cap the top at `cap` (eq. 3, clip_prob).

    Args:
        log_b: (..., G) previous log-belief; advantage: (..., G) Q − V; goal_mask: (..., G).
        scale: s (1 in the source); cap: maximum probability.

    Returns:
        (..., G) new normalised, capped log-belief (−inf at padding goals).
    """
    return cap_top_probability(log_normalize(log_b - scale * advantage, goal_mask), goal_mask, cap)


def _javdani_obs(x: FloatArray, q: FloatArray, u_h: FloatArray, goals: FloatArray, jcfg: JavdaniConfig,
                 has_input: BoolArray) -> FloatArray:
    """Q − V, zeroed where the step carries no update (no input and `update_without_input` off)."""
    adv = javdani_advantage(x, q, u_h, goals, jcfg)
    return adv if jcfg.update_without_input else np.where(has_input[..., None], adv, 0.0)


@dataclass
class JavdaniStepper:
    """Per-step ``javdani`` estimator over B trials (drives `javdani_update`)."""

    goals: FloatArray
    goal_mask: BoolArray
    cfg: JavdaniConfig
    deadband: float
    log_b: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.log_b = uniform_log(self.goal_mask)

    def step(self, obs: StepInput) -> StepOutput:
        """Advance active trials by one step; inactive ones keep their belief."""
        has = np.linalg.norm(obs.u_h, axis=-1) > self.deadband
        adv = _javdani_obs(obs.x, obs.q, obs.u_h, self.goals, self.cfg, has)
        new = javdani_update(self.log_b, adv, self.goal_mask, self.cfg.scale, self.cfg.max_probability)
        self.log_b = np.where(obs.active[:, None], new, self.log_b)
        return StepOutput(np.exp(self.log_b), self.log_b.copy())


class Javdani:
    """The hindsight-optimization predictor (registered as ``javdani``)."""

    name = "javdani"
    probabilistic = True

    def start(
        self, goals: FloatArray, goal_mask: BoolArray, cfg: InferenceConfig, params: MethodParams
    ) -> JavdaniStepper:
        """A per-step estimator."""
        return JavdaniStepper(np.asarray(goals, float), np.asarray(goal_mask, bool), cfg.javdani, cfg.rbii.deadband)

    def run(self, batch: TrialBatch, cfg: InferenceConfig, params: MethodParams) -> MethodResult:
        """Q − V for all steps at once, then the update loop over time."""
        jcfg = cfg.javdani
        has = np.linalg.norm(batch.u_h, axis=-1) > cfg.rbii.deadband
        adv = _over_time(lambda x, q, u, _m, *h: _javdani_obs(x, q, u, batch.goals[:, None], jcfg, h[0]), batch, has)
        log_b = uniform_log(batch.goal_mask)
        out = np.full(adv.shape, -np.inf)
        for k in range(batch.n_steps_max):
            new = javdani_update(log_b, adv[:, k], batch.goal_mask, jcfg.scale, jcfg.max_probability)
            log_b = np.where(batch.valid[:, k, None], new, log_b)
            out[:, k] = log_b
        return finish(np.exp(out), out, batch, True)


# ==============================================================================================
# dft — dynamic-field filter
# ==============================================================================================


def dft_features(
    x: FloatArray,
    q: FloatArray,
    u_h: FloatArray,
    dof_mask: BoolArray,
    goals: FloatArray,
    goal_mask: BoolArray,
    dcfg: DftConfig,
    pcfg: PolicyConfig,
) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray]:
    """The per-goal features of the DFT's confidence c and whether the step has input.

    directedness(g) = cos∠(v_h, x_g − x) (translation part of u_h); agreement(g) = cos∠(u_h, u_r^g)
    (with ``action_space = "mode"`` both projected onto the active mode); both 0 without input;
    proximity(g) = max(0, 1 − d(g)/range).

    Args:
        x: (..., 3); q: (..., 4); u_h: (..., 6); dof_mask: (..., 6) bool; goals: (..., G, 7); goal_mask: (..., G).
        dcfg, pcfg: DFT and policy options.

    Returns:
        (directedness, agreement, proximity) each (..., G), and has_input (...,) bool.
    """
    u_r = autonomy_commands(x, q, goals, goal_mask, pcfg)
    if dcfg.action_space == "mode":
        u_r = project(u_r, dof_mask[..., None, :])
        u_h = project(u_h, dof_mask)
    has_input = np.linalg.norm(u_h, axis=-1) > dcfg.deadband
    to_goal = goals[..., :3] - x[..., None, :]
    directed = np.where(has_input[..., None], _cosine(u_h[..., None, :3], to_goal), 0.0)
    agree = np.where(has_input[..., None], _cosine(u_h[..., None, :], u_r), 0.0)
    prox = np.maximum(0.0, 1.0 - np.linalg.norm(to_goal, axis=-1) / dcfg.proximity_range)
    return directed, agree, prox, has_input


def dft_confidence(
    directedness: FloatArray, agreement: FloatArray, proximity: FloatArray, dcfg: DftConfig
) -> FloatArray:
    """c(g) = w_dir·directedness + w_agr·agreement + w_prox·proximity (the DFT's input, before σ)."""
    return (dcfg.weight_directedness * directedness + dcfg.weight_agreement * agreement
            + dcfg.weight_proximity * proximity)


def dft_update(
    p: FloatArray, confidence: FloatArray, has_input: BoolArray, goal_mask: BoolArray, dt: float, dcfg: DftConfig
) -> FloatArray:
    """One forward-Euler step of the dynamic field Ṗ = −P/τ + h/τ + Λ(σ(c) − ½) (Gopinath et al. 2017, eq. 1).

    τ = `tau_active_s` at steps with input, `tau_idle_s` otherwise; h = 1/n (uniform resting level);
    σ(c) = 1/(1 + exp(−slope·c)); afterwards P is clipped at `floor` and renormalised over the valid goals
    (all-zero rows become uniform).

    Args:
        p: (..., G) previous distribution (0 at padding goals); confidence: (..., G) c; has_input: (...,) bool.
        goal_mask: (..., G); dt: step length (s); dcfg: the options.

    Returns:
        (..., G) the new distribution.
    """
    n = np.maximum(goal_mask.sum(axis=-1, keepdims=True), 1)
    h = 1.0 / n
    tau = np.where(has_input, dcfg.tau_active_s, dcfg.tau_idle_s)[..., None]
    sigma = 1.0 / (1.0 + np.exp(-dcfg.sigmoid_slope * confidence))
    p_dot = -p / tau + h / tau + dcfg.gain * (sigma - 0.5)
    new = np.where(goal_mask, np.maximum(p + dt * p_dot, dcfg.floor), 0.0)
    total = new.sum(axis=-1, keepdims=True)
    return np.where(total > 0, new / np.where(total > 0, total, 1.0), np.where(goal_mask, h, 0.0))


def _dft_obs(x: FloatArray, q: FloatArray, u_h: FloatArray, dof_mask: BoolArray, goals: FloatArray,
             goal_mask: BoolArray, cfg: InferenceConfig) -> tuple[FloatArray, BoolArray]:
    directed, agree, prox, has = dft_features(x, q, u_h, dof_mask, goals, goal_mask, cfg.dft, cfg.policy)
    return dft_confidence(directed, agree, prox, cfg.dft), has


def _uniform(goal_mask: BoolArray) -> FloatArray:
    uniform: FloatArray = goal_mask / np.maximum(goal_mask.sum(axis=-1, keepdims=True), 1)
    return uniform


def _log(p: FloatArray) -> FloatArray:
    with np.errstate(divide="ignore"):
        return np.log(p)


@dataclass
class DftStepper:
    """Per-step ``dft`` estimator over B trials (drives `dft_update` at dt = 1/rate)."""

    goals: FloatArray
    goal_mask: BoolArray
    cfg: InferenceConfig
    p: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        self.p = _uniform(self.goal_mask)

    def step(self, obs: StepInput) -> StepOutput:
        """Advance active trials by one step; inactive ones keep their distribution."""
        c, has = _dft_obs(obs.x, obs.q, obs.u_h, obs.dof_mask, self.goals, self.goal_mask, self.cfg)
        new = dft_update(self.p, c, has, self.goal_mask, 1.0 / self.cfg.rate, self.cfg.dft)
        self.p = np.where(obs.active[:, None], new, self.p)
        return StepOutput(self.p.copy(), _log(self.p))


class Dft:
    """The dynamic-field filter (registered as ``dft``)."""

    name = "dft"
    probabilistic = True

    def start(
        self, goals: FloatArray, goal_mask: BoolArray, cfg: InferenceConfig, params: MethodParams
    ) -> DftStepper:
        """A per-step estimator."""
        return DftStepper(np.asarray(goals, float), np.asarray(goal_mask, bool), cfg)

    def run(self, batch: TrialBatch, cfg: InferenceConfig, params: MethodParams) -> MethodResult:
        """Confidence features for all steps at once, then the field integrated over time."""
        goals, gmask = batch.goals[:, None], batch.goal_mask[:, None]
        conf, has = _over_time(lambda x, q, u, m, *_: _dft_obs(x, q, u, m, goals, gmask, cfg), batch)
        p = _uniform(batch.goal_mask)
        out = np.zeros(conf.shape)
        dt = 1.0 / cfg.rate
        for k in range(batch.n_steps_max):
            new = dft_update(p, conf[:, k], has[:, k], batch.goal_mask, dt, cfg.dft)
            p = np.where(batch.valid[:, k, None], new, p)
            out[:, k] = p
        return finish(out, _log(out), batch, True)


# ==============================================================================================
# argall-bayes — interface-aware Bayesian update
# ==============================================================================================

NO_COMMAND = -1
"""`argall_measured_command` code of a step where the interface registered nothing."""

MODE_KEYS = 7
"""Mode order used to tell "next" from "previous" mode: lowest active twist DoF (0–5), 6 for none."""


def noisy_identity(noise: float, n: int = len(ARGALL_COMMANDS)) -> FloatArray:
    """(1 − ε)·I + ε/n: the source's default tables (rows sum to 1)."""
    return (1.0 - noise) * np.eye(n) + noise / n


def confusion_table(cfg: ArgallBayesConfig) -> FloatArray:
    """p(φ_m | φ) (4, 4), rows intended, columns measured (order `ARGALL_COMMANDS`): the configured
    table or (1 − ε_m)I + ε_m/4."""
    if cfg.confusion:
        return np.asarray(cfg.confusion, dtype=float)
    return noisy_identity(cfg.measured_noise)


def confusion_from_prompts(
    intended: Sequence[str], measured: Sequence[str], smoothing: float = 1.0
) -> FloatArray:
    """Estimate a subject's p(φ_m | φ) from a prompted calibration session (the source's p_phm_given_phi).

    Counts of (prompted φ, registered φ_m) pairs over the four commands, plus `smoothing` per cell
    (additive/Laplace), rows normalised. Pairs whose prompt or registered label is not one of
    `ARGALL_COMMANDS` (e.g. "none", "deadband": nothing registered, so no update happens) are ignored.

    Args:
        intended: prompted labels per sample (names of `ARGALL_COMMANDS`).
        measured: registered labels per sample.
        smoothing: pseudo-count per cell (>= 0).

    Returns:
        (4, 4) row-stochastic table.

    Raises:
        ConfigError: different lengths, a negative smoothing, or a prompted command never registered
            as any command with smoothing 0.
    """
    if len(intended) != len(measured):
        raise ConfigError(f"confusion_from_prompts: {len(intended)} prompts but {len(measured)} measurements")
    if smoothing < 0:
        raise ConfigError(f"confusion_from_prompts: smoothing must be >= 0, got {smoothing}")
    idx = {name: i for i, name in enumerate(ARGALL_COMMANDS)}
    counts = np.full((4, 4), float(smoothing))
    for a, b in zip(intended, measured, strict=True):
        if a in idx and b in idx:
            counts[idx[a], idx[b]] += 1.0
    rows = counts.sum(axis=1, keepdims=True)
    if np.any(rows == 0):
        raise ConfigError("confusion_from_prompts: a prompted command has no registered samples (use smoothing > 0)")
    table: FloatArray = counts / rows
    return table


def _mode_key(dof_mask: BoolArray) -> IntArray:
    """Lowest active twist DoF index (6 when the mode has none, e.g. the gripper mode)."""
    return np.where(dof_mask.any(axis=-1), np.argmax(dof_mask, axis=-1), MODE_KEYS - 1)


def argall_measured_command(
    u_h: FloatArray, dof_mask: BoolArray, prev_dof_mask: BoolArray, has_prev: BoolArray, deadband: float
) -> tuple[IntArray, IntArray]:
    """The interface-level command φ_m the interface registered at each step, and its axis.

    A mode change since the previous step is a hard command: "next mode" (hard sip, as `sa`'s simulator
    maps it) when the mode key (`_mode_key`) advanced by 1–3 positions modulo 7, else "previous mode"
    (hard puff). Otherwise ‖u_h‖ > deadband is a soft command along the active DoF with the largest
    |u_h| component: + → soft puff, − → soft sip. Otherwise `NO_COMMAND`.

    Args:
        u_h: (..., 6); dof_mask, prev_dof_mask: (..., 6) bool; has_prev: (...,) bool (a previous step exists).
        deadband: input threshold.

    Returns:
        (command (...,) int in {-1, 0, 1, 2, 3}, axis (...,) int DoF index of soft commands).
    """
    switched = has_prev & np.any(dof_mask != prev_dof_mask, axis=-1)
    step = (_mode_key(dof_mask) - _mode_key(prev_dof_mask)) % MODE_KEYS
    hard = np.where((step >= 1) & (step <= 3), 2, 3)
    u_in = np.where(dof_mask.any(axis=-1, keepdims=True), np.where(dof_mask, u_h, 0.0), u_h)
    axis = np.argmax(np.abs(u_in), axis=-1)
    comp = np.take_along_axis(u_in, axis[..., None], axis=-1)[..., 0]
    moving = np.linalg.norm(u_h, axis=-1) > deadband
    soft = np.where(comp > 0, 0, 1)
    command = np.where(switched, hard, np.where(moving & (comp != 0), soft, NO_COMMAND))
    return command.astype(np.int64), axis.astype(np.int64)


def argall_action_probabilities(
    u_r: FloatArray, axis: IntArray, mode_mask: BoolArray, beta: float
) -> FloatArray:
    """p(a | s, g) over the task-level actions (move +, move −, next mode, previous mode) (choice).

    softmax_a(β·U(a, g)) with U(move ±) = ±u_r^g[axis]/‖u_r^g‖ (how much of the way to g a move along
    the axis gives), U(next) = U(previous) = √(1 − f²), f = ‖u_r^g restricted to the mode‖/‖u_r^g‖ (the
    share of the way the current mode cannot give). u_r^g ≈ 0 gives U = 0 for every action.

    Args:
        u_r: (..., G, 6) autonomy commands; axis: (...,) DoF of the soft command; mode_mask: (..., 6) bool
            DoFs of the mode the command was issued in.
        beta: β.

    Returns:
        (..., G, 4) probabilities.
    """
    norm = np.linalg.norm(u_r, axis=-1)
    safe = np.where(norm > 1e-12, norm, 1.0)
    along = np.take_along_axis(u_r, np.broadcast_to(axis[..., None, None], u_r.shape[:-1] + (1,)), axis=-1)[..., 0]
    c = np.where(norm > 1e-12, along / safe, 0.0)
    f = np.where(norm > 1e-12, np.linalg.norm(project(u_r, mode_mask[..., None, :]), axis=-1) / safe, 1.0)
    switch = np.sqrt(np.clip(1.0 - f * f, 0.0, 1.0))
    util = beta * np.stack([c, -c, switch, switch], axis=-1)
    return np.exp(util - logsumexp(util, axis=-1, keepdims=True))


def argall_command_likelihood(
    p_action: FloatArray, command: IntArray, action_to_measured: FloatArray
) -> FloatArray:
    """p(φ_m | s, g) = Σ_a Σ_φ p(φ_m | φ) p(φ | a) p(a | s, g) (Gopinath et al. 2021, eq. 2–3).

    Args:
        p_action: (..., G, 4) p(a | s, g); command: (...,) registered φ_m (−1: none → likelihood 1).
        action_to_measured: (4, 4) or (..., 4, 4) M = p(φ | a) @ p(φ_m | φ), rows a, columns φ_m
            (`action_to_measured`), broadcasting against `command`.

    Returns:
        (..., G) likelihood of the registered command under each goal.
    """
    command = np.asarray(command)
    m = np.broadcast_to(action_to_measured, command.shape + (4, 4))
    index = np.broadcast_to(np.maximum(command, 0)[..., None, None], command.shape + (4, 1))
    col = np.take_along_axis(m, index, axis=-1)[..., 0]  # (..., 4): M[a, φ_m]
    lik = np.einsum("...ga,...a->...g", p_action, col)
    return np.where((command >= 0)[..., None], lik, 1.0)


def action_to_measured(intended_given_action: FloatArray, confusion: FloatArray) -> FloatArray:
    """M = p(φ | a) @ p(φ_m | φ): the probability that action a ends up registered as φ_m (rows a)."""
    return intended_given_action @ confusion


def argall_update(
    log_b: FloatArray, likelihood: FloatArray, registered: BoolArray, goal_mask: BoolArray
) -> FloatArray:
    """b(g) ∝ b(g)·p(φ_m | s, g) at steps with a registered command; unchanged otherwise (log space)."""
    with np.errstate(divide="ignore"):
        new = log_normalize(log_b + np.log(likelihood), goal_mask)
    return np.where(registered[..., None], new, log_b)


def argall_decay(
    log_b: FloatArray, idle_steps: IntArray, goal_mask: BoolArray, cfg: ArgallBayesConfig
) -> FloatArray:
    """The source node's idle decay: after `decay_delay_steps` idle steps, b ← (1 − λ)b + λ·uniform with
    λ = 1 − exp(−rate·min(n, max)), n the idle steps past the delay (0 at the first decayed step)."""
    n = idle_steps - cfg.decay_delay_steps - 1
    lam = np.where(n >= 0, 1.0 - np.exp(-cfg.decay_rate * np.minimum(np.maximum(n, 0), cfg.decay_max_steps)), 0.0)
    b = (1.0 - lam[..., None]) * np.exp(log_b) + lam[..., None] * _uniform(goal_mask)
    return np.where(goal_mask, _log(b), -np.inf)


def _argall_obs(
    x: FloatArray, q: FloatArray, u_h: FloatArray, dof_mask: BoolArray, prev_mask: BoolArray,
    has_prev: BoolArray, goals: FloatArray, goal_mask: BoolArray, cfg: InferenceConfig,
    to_measured: FloatArray,
) -> tuple[FloatArray, IntArray]:
    """(likelihood (..., G), command (...,)) of the steps; hard commands use the previous mode's DoFs.

    `to_measured` is M = p(φ | a) @ p(φ_m | φ) (`action_to_measured`), broadcasting against the steps.
    """
    acfg = cfg.argall
    command, axis = argall_measured_command(u_h, dof_mask, prev_mask, has_prev, acfg.deadband)
    u_r = autonomy_commands(x, q, goals, goal_mask, cfg.policy)
    issued_in = np.where((command >= 2)[..., None], prev_mask, dof_mask)
    p_action = argall_action_probabilities(u_r, axis, issued_in, acfg.beta)
    lik = argall_command_likelihood(p_action, command, to_measured)
    return lik, command


def _per_trial_confusion(cfg: ArgallBayesConfig, confusion: FloatArray | None, b: int) -> FloatArray:
    if confusion is None:
        return np.broadcast_to(confusion_table(cfg), (b, 4, 4))
    table = np.asarray(confusion, dtype=float)
    if table.shape == (4, 4):
        table = np.broadcast_to(table, (b, 4, 4))
    if table.shape != (b, 4, 4) or not np.all(np.isfinite(table)) or np.any(table < 0):
        raise ConfigError(f"argall-bayes confusion must be (4, 4) or ({b}, 4, 4) probabilities, got {table.shape}")
    if not np.allclose(table.sum(axis=-1), 1.0, atol=1e-6):
        raise ConfigError("argall-bayes confusion rows must sum to 1")
    return table


@dataclass
class ArgallStepper:
    """Per-step ``argall-bayes`` estimator over B trials (drives `argall_update`)."""

    goals: FloatArray
    goal_mask: BoolArray
    cfg: InferenceConfig
    confusion: FloatArray  # (B, 4, 4) p(φ_m | φ) per trial
    log_b: FloatArray = field(init=False)
    prev_mask: BoolArray = field(init=False)
    started: BoolArray = field(init=False)
    idle: IntArray = field(init=False)

    def __post_init__(self) -> None:
        b = self.goal_mask.shape[0]
        self.log_b = uniform_log(self.goal_mask)
        self.prev_mask = np.ones((b, 6), bool)
        self.started = np.zeros(b, bool)
        self.idle = np.zeros(b, np.int64)
        self._to_measured = action_to_measured(noisy_identity(self.cfg.argall.intended_noise), self.confusion)

    def step(self, obs: StepInput) -> StepOutput:
        """Advance active trials by one step; inactive ones keep their belief."""
        act = np.asarray(obs.active, bool)
        lik, command = _argall_obs(obs.x, obs.q, obs.u_h, obs.dof_mask, self.prev_mask, self.started,
                                   self.goals, self.goal_mask, self.cfg, self._to_measured)
        self.log_b, self.idle = _argall_advance(self.log_b, self.idle, lik, command, act, self.goal_mask,
                                                self.cfg.argall)
        self.prev_mask = np.where(act[:, None], obs.dof_mask, self.prev_mask)
        self.started = self.started | act
        return StepOutput(np.exp(self.log_b), self.log_b.copy())


def _argall_advance(
    log_b: FloatArray, idle: IntArray, lik: FloatArray, command: IntArray, active: BoolArray,
    goal_mask: BoolArray, acfg: ArgallBayesConfig,
) -> tuple[FloatArray, IntArray]:
    """One step of the recursion for B rows: update at registered commands, hold or decay otherwise."""
    registered = command >= 0
    new = argall_update(log_b, lik, registered, goal_mask)
    new_idle = np.where(registered, 0, idle + 1)
    if acfg.idle == "decay":
        new = np.where(registered[:, None], new, argall_decay(new, new_idle, goal_mask, acfg))
    return np.where(active[:, None], new, log_b), np.where(active, new_idle, idle)


class ArgallBayes:
    """The interface-aware Bayesian update (registered as ``argall-bayes``)."""

    name = "argall-bayes"
    probabilistic = True

    def start(
        self, goals: FloatArray, goal_mask: BoolArray, cfg: InferenceConfig, params: MethodParams
    ) -> ArgallStepper:
        """A per-step estimator; ``params.confusion`` (4, 4) or (B, 4, 4) per-trial p(φ_m | φ) (default: the
        config's)."""
        goal_mask = np.asarray(goal_mask, bool)
        table = _per_trial_confusion(cfg.argall, MethodParams.coerce(params).confusion, goal_mask.shape[0])
        return ArgallStepper(np.asarray(goals, float), goal_mask, cfg, table)

    def run(self, batch: TrialBatch, cfg: InferenceConfig, params: MethodParams) -> MethodResult:
        """Registered commands and their likelihoods for all steps at once, then the update loop over time.

        Args:
            batch: the padded batch.
            cfg: options (``cfg.argall``).
            params: ``confusion``, per-subject tables, (B, 4, 4) (one per trial) or (4, 4); default
                ``cfg.argall``.
        """
        b, t_len = batch.n_trials, batch.n_steps_max
        table = _per_trial_confusion(cfg.argall, MethodParams.coerce(params).confusion, b)
        prev = np.concatenate([batch.dof_mask[:, :1], batch.dof_mask[:, :-1]], axis=1)
        has_prev = np.broadcast_to(np.arange(t_len) > 0, (b, t_len))
        goals, gmask = batch.goals[:, None], batch.goal_mask[:, None]
        to_measured = action_to_measured(noisy_identity(cfg.argall.intended_noise), table)[:, None]  # (B, 1, 4, 4)
        lik, command = _over_time(
            lambda x, q, u, m, *e: _argall_obs(x, q, u, m, e[0], e[1], goals, gmask, cfg, to_measured),
            batch, prev, has_prev,
        )
        log_b = uniform_log(batch.goal_mask)
        idle = np.zeros(b, np.int64)
        out = np.full(lik.shape, -np.inf)
        for k in range(t_len):
            log_b, idle = _argall_advance(log_b, idle, lik[:, k], command[:, k], batch.valid[:, k],
                                          batch.goal_mask, cfg.argall)
            out[:, k] = log_b
        return finish(np.exp(out), out, batch, True)


register(Javdani())
register(Dft())
register(ArgallBayes())
