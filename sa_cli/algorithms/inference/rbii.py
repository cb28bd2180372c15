"""Recursive Bayesian intent inference, RBII-1 and RBII-2 (dissertation Algorithm 1, eq. 6.4, 6.7, 6.10).

b_k(g) ∝ Π_obs P(θ_k | g) · Σ_{g'} T(g | g') b_{k−1}(g'), uniform prior, b_0 ∝ P(Θ_0 | g) P(g) (eq. 6.4).
T = 1 − Δ on the diagonal, Δ/(n−1) elsewhere (eq. 6.10; T = 1 with one goal), applied in O(G) as
T b(g) = (1 − Δ − Δ/(n−1))·b(g) + Δ/(n−1) (`transition_coefficients`).

Observations (DESIGN §3):
- proximity, both methods: log P(θ^d | g) = −d(g)/κ, κ = ½·max_g d_0(g) at the trial start
  (``rbii.kappa = "auto"``, floored at ``rbii.kappa_min``) or a fixed length;
- action, RBII-2 only (eq. 6.7): log P(u_h | s, g) = −β·θ̄(g), θ(g) the angle between u_h and the
  autonomy command u_r^g (`policy.autonomy_commands`), θ̄ its mean over the steps with input among the
  last ``rbii.theta_window_s`` seconds. With ``action_space = "mode"`` u_r^g (and, with
  ``project_user``, u_h) is first projected onto the active mode's DoFs; a step with ‖u_h‖ ≤
  ``deadband`` carries no action observation; a projected ‖u_r^g‖ < ``autonomy_eps`` gives
  θ(g) = ``zero_autonomy_theta`` (π/2, uninformative).

Each formula is one function here: `action_features`, `theta_bar`, `rbii_log_likelihood`,
`transition_coefficients`, `rbii_update` (one step of the recursion). The recursion is implemented once:
`rbii_update` works goals-first ((G, R) arrays, so reductions over goals are element-wise over rows), in
probability space, and in log space for the rows where that is needed for exactness (Δ = 0; see
`rbii_update`). Two drivers call it: `rbii_filter` (all steps of R rows: the batched run and, in its
log-loss-only mode, fit-beta) and `RbiiStepper` (one step at a time: `OnlineEstimator`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TypeVar, overload

import numpy as np

from sa_cli.algorithms.inference.base import (
    MethodParams,
    MethodResult,
    StepInput,
    StepOutput,
    distances,
    finish,
    log_normalize,
    register,
)
from sa_cli.algorithms.inference.batch import TrialBatch
from sa_cli.algorithms.inference.config import InferenceConfig, RbiiConfig
from sa_cli.algorithms.interfaces import project
from sa_cli.algorithms.policy import PolicyConfig, autonomy_commands
from sa_cli.data import BoolArray, FloatArray, IndexArray, IntArray

#: θ̄ (B, T, G) and has_input (B, T) of `Rbii.features`.
Features = tuple[FloatArray, BoolArray]
#: Trial indices of rows (from ``np.nonzero`` or given as int64).
Rows = IntArray | IndexArray
_A = TypeVar("_A", FloatArray, BoolArray, IntArray)

_CHUNK = 64  # time steps per vectorised block of the feature computation (bounds memory)


def command_angle(u: FloatArray, v: FloatArray) -> FloatArray:
    """Angle in [0, π] between vectors (last axis), as 2·atan2(‖û − v̂‖, ‖û + v̂‖) (stable near 0 and π).

    Zero vectors give π/2 (callers decide separately whether an observation exists).
    """
    nu = np.linalg.norm(u, axis=-1, keepdims=True)
    nv = np.linalg.norm(v, axis=-1, keepdims=True)
    a = u / np.where(nu > 0, nu, 1.0)
    b = v / np.where(nv > 0, nv, 1.0)
    ang = 2.0 * np.arctan2(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1))
    return np.where((nu[..., 0] > 0) & (nv[..., 0] > 0), ang, np.pi / 2)


def action_features(
    x: FloatArray,
    q: FloatArray,
    u_h: FloatArray,
    dof_mask: BoolArray,
    goals: FloatArray,
    goal_mask: BoolArray,
    rcfg: RbiiConfig,
    pcfg: PolicyConfig,
) -> tuple[FloatArray, BoolArray]:
    """θ(g) of one step (or many: leading dims broadcast) and whether the step has user input.

    Args:
        x: (..., 3); q: (..., 4); u_h: (..., 6); dof_mask: (..., 6) bool.
        goals: (..., G, 7); goal_mask: (..., G).
        rcfg, pcfg: RBII and policy settings.

    Returns:
        theta (..., G) in [0, π], has_input (...,) bool.
    """
    u_r = autonomy_commands(x, q, goals, goal_mask, pcfg)
    if rcfg.action_space == "mode":
        u_r = project(u_r, dof_mask[..., None, :])
    u_h = user_command(u_h, dof_mask, rcfg)
    has_input = np.linalg.norm(u_h, axis=-1) > rcfg.deadband
    theta = command_angle(u_h[..., None, :], u_r)
    theta = np.where(np.linalg.norm(u_r, axis=-1) < rcfg.autonomy_eps, rcfg.zero_autonomy_theta, theta)
    return theta, has_input


def user_command(u_h: FloatArray, dof_mask: BoolArray, rcfg: RbiiConfig) -> FloatArray:
    """u_h as the angle θ(g) compares it: projected onto the active mode's DoFs with ``action_space = "mode"``
    and ``project_user``, else as recorded."""
    if rcfg.action_space == "mode" and rcfg.project_user:
        return project(u_h, dof_mask)
    return u_h


def has_user_input(u_h: FloatArray, dof_mask: BoolArray, rcfg: RbiiConfig) -> BoolArray:
    """Whether a step carries an action observation: ‖u_h‖ > ``deadband`` (`user_command`), as `action_features`."""
    norm: FloatArray = np.linalg.norm(user_command(u_h, dof_mask, rcfg), axis=-1)
    return norm > rcfg.deadband


def theta_bar(theta_window: FloatArray, has_window: BoolArray) -> FloatArray:
    """θ̄(g): mean of θ over the steps with input in a window (oldest → newest on the last axis).

    Args:
        theta_window: (..., G, W) angles; has_window: (..., W) bool.

    Returns:
        (..., G) mean angle (π/2 where the window holds no input; such steps carry no observation).
    """
    w = has_window[..., None, :]
    count = has_window.sum(axis=-1)[..., None]
    total = np.where(w, theta_window, 0.0).sum(axis=-1)
    return np.where(count > 0, total / np.maximum(count, 1), np.pi / 2)


def rbii_log_likelihood(
    d: FloatArray,
    kappa: FloatArray,
    theta_mean: FloatArray | None,
    has_input: BoolArray | None,
    beta: FloatArray | None,
    goal_axis: int = -1,
) -> FloatArray:
    """Observation log-likelihood of a step: −d/κ (proximity) [− β·θ̄ when the step has input] (eq. 6.7).

    Goals lie on `goal_axis` of `d` and `theta_mean` (last by default; 0 for the goals-first filter);
    `kappa`, `has_input` and `beta` have the remaining shape (or broadcast to it): one step (d (B, G),
    kappa/has_input/beta (B,)), all steps (d (B, T, G), kappa/beta (B, 1), has_input (B, T)), or one
    goals-first step (d (G, R), kappa/has_input/beta (R,), ``goal_axis=0``).

    Args:
        d: distances; kappa: κ.
        theta_mean: θ̄, or None for RBII-1; has_input: bool; beta: β.
        goal_axis: the goal axis of `d` and `theta_mean`.

    Returns:
        Log-likelihoods shaped like `d` (up to a per-trial constant).
    """
    ll = d * np.expand_dims(-1.0 / kappa, goal_axis)
    if theta_mean is not None and has_input is not None and beta is not None:
        ll -= np.expand_dims(np.where(has_input, beta, 0.0), goal_axis) * theta_mean
    return ll


def transition_coefficients(delta: FloatArray, n_goals: IntArray) -> tuple[FloatArray, FloatArray]:
    """The transition T of eq. 6.10 acting on a normalised belief b: (T b)(g) = stay·b(g) + off.

    T = 1 − Δ on the diagonal and Δ/(n−1) elsewhere; as Σ_{g'≠g} b(g') = 1 − b(g),
    (T b)(g) = (1 − Δ − Δ/(n−1))·b(g) + Δ/(n−1): O(G) per step. With one goal (or none) T = 1.

    Args:
        delta: (...,) Δ; n_goals: (...,) number of valid goals.

    Returns:
        (stay, off), each (...,).
    """
    n = np.asarray(n_goals)
    off = np.where(n > 1, delta / np.maximum(n - 1, 1), 0.0)
    stay = np.where(n > 1, 1.0 - delta, 1.0) - off
    return stay, off


def _transition(b: FloatArray, stay: FloatArray, off_mask: FloatArray) -> FloatArray:
    """(T b)(g) = stay·b(g) + off (eq. 6.10); `off_mask` is off at valid goals, 0 at padding goals."""
    return stay * b + off_mask


def rbii_predict(log_b: FloatArray, delta: FloatArray, goal_mask: BoolArray) -> FloatArray:
    """Transition step log Σ_{g'} T(g|g') b(g') (eq. 6.10) of log-beliefs with goals on the last axis.

    The log-space view of the transition `rbii_update` applies (a check of T by hand); with off = 0
    (Δ = 0 or one goal) T is the identity and `log_b` is returned unchanged.

    Args:
        log_b: (..., G) normalised log-belief (-inf at padding goals); delta: (...,); goal_mask: (..., G).

    Returns:
        (..., G) log predictive belief.
    """
    stay, off = transition_coefficients(delta, goal_mask.sum(axis=-1))
    with np.errstate(divide="ignore"):
        out = np.log(np.maximum(_transition(np.exp(log_b), stay[..., None], off[..., None] * goal_mask), 0.0))
    return np.where(goal_mask, np.where(off[..., None] > 0, out, log_b), -np.inf)


def rbii_update(
    b: FloatArray,
    log_lik: FloatArray,
    stay: FloatArray,
    off_mask: FloatArray,
    first: bool | BoolArray,
    uniform: FloatArray,
    log_b: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray | None]:
    """One step of Algorithm 1, goals-first: b_k ∝ P(obs_k|g)·(T b_{k−1})(g); b_0 ∝ P(obs_0|g)·P(g) (eq. 6.4).

    Probability space (``log_b is None``): w = e^{ℓ − max ℓ}·(T b_{k−1}), b_k = w / Σw. This equals the
    log-space recursion to rounding whenever T mixes (Δ > 0, or one goal): a belief that underflows to
    0 gets at least Δ/(n−1) of prior mass back from the next transition, as in log space. A row whose
    normaliser Σw underflows (only with Δ > (n−1)/n and a likelihood ratio beyond e^700) is normalised
    in log space instead (`log_normalize`). With Δ > (n−1)/n, stay < 0 and T b = off − |stay|·b
    cancels: beliefs are then accurate to ~1e-16 absolute, not relative.
    Log space (``log_b`` given), for rows whose T is the identity (Δ = 0 with two or more goals), where
    an underflowed belief could never recover in probability space:
    log b_k = ℓ + log b_{k−1} − log Σ_g e^{ℓ + log b_{k−1}}.

    Args:
        b: (G, R) previous belief (0 at padding goals).
        log_lik: (G, R) observation log-likelihood (`rbii_log_likelihood`), −inf at padding goals.
        stay: (R,); off_mask: (G, R) off of `transition_coefficients` at valid goals, 0 at padding goals.
        first: whether the rows are at their first step (a bool for all rows, or (R,) bool).
        uniform: (G, R) the prior P(g), uniform over the valid goals.
        log_b: (G, R) previous log-belief of log-space rows, or None (probability space).

    Returns:
        (b_k (G, R), log b_k (G, R) for log-space rows, else None).
    """
    if log_b is not None:  # T = identity
        if first is True:
            with np.errstate(divide="ignore"):
                prev = np.log(uniform)
        elif first is False:
            prev = log_b
        else:
            with np.errstate(divide="ignore"):
                prev = np.where(first, np.log(uniform), log_b)
        x = log_lik + prev
        x -= x.max(axis=0)
        w = np.exp(x)
        z = w.sum(axis=0)
        w /= z
        x -= np.log(z)
        return w, x
    if first is True:
        prior = uniform
    else:
        prior = _transition(b, stay, off_mask)
        if first is not False:
            prior = np.where(first, uniform, prior)
    with np.errstate(invalid="ignore"):  # rows without a valid goal: −inf − (−inf)
        w = log_lik - log_lik.max(axis=0)
    np.exp(w, out=w)
    w *= prior
    z = w.sum(axis=0)
    bad = ~(z > 0)
    if bad.any():
        with np.errstate(divide="ignore"):
            x = log_lik[:, bad] + np.log(prior[:, bad])
        w[:, bad] = np.exp(log_normalize(x.T, uniform[:, bad].T > 0)).T
        z[bad] = 1.0
    w /= z
    return w, None


def auto_kappa(d0: FloatArray, goal_mask: BoolArray, kappa_min: float) -> FloatArray:
    """κ = ½·max_g d_0(g) over the valid goals, floored at `kappa_min` (d0 (B, G) → (B,))."""
    dmax: FloatArray = np.where(goal_mask, d0, 0.0).max(axis=-1, initial=0.0)
    return np.maximum(0.5 * dmax, kappa_min)


def _row_groups(delta: FloatArray, n_goals: IntArray) -> list[tuple[IndexArray | None, bool]]:
    """Rows by the space `rbii_update` runs them in: (row indices or None for all rows, log space)."""
    stay, off = transition_coefficients(delta, n_goals)
    log_rows = (off == 0) & (np.asarray(n_goals) > 1)
    if not log_rows.any():
        return [(None, False)]
    if log_rows.all():
        return [(None, True)]
    return [(np.nonzero(~log_rows)[0], False), (np.nonzero(log_rows)[0], True)]


@dataclass(frozen=True, eq=False)
class FilterInputs:
    """The parameter-free observations of U trials, time-major and goals-first, for `rbii_filter`.

    Attributes:
        d: (T, G, U) distances to the goals.
        theta_mean: (T, G, U) θ̄, or None (RBII-1); has_input: (T, U) bool, or None.
        goal_mask: (G, U); valid: (T, U); true_goal: (T, U) (−1 unknown or padding).
        auto_kappa: (U,) κ of ``rbii.kappa = "auto"``.
    """

    d: FloatArray
    theta_mean: FloatArray | None
    has_input: BoolArray | None
    goal_mask: BoolArray
    valid: BoolArray
    true_goal: IntArray
    auto_kappa: FloatArray

    @classmethod
    def from_batch(
        cls, batch: TrialBatch, features: Features | None, kappa_min: float
    ) -> FilterInputs:
        """Transpose a batch (and its `Rbii.features`, if any) to the filter's layout."""
        d = distances(batch.x, batch.goals[:, None])
        d0 = d[:, 0] if d.shape[1] else np.zeros(batch.goal_mask.shape)
        return cls(
            d=np.ascontiguousarray(d.transpose(1, 2, 0)),
            theta_mean=None if features is None else np.ascontiguousarray(features[0].transpose(1, 2, 0)),
            has_input=None if features is None else np.ascontiguousarray(features[1].T),
            goal_mask=np.ascontiguousarray(batch.goal_mask.T),
            valid=np.ascontiguousarray(batch.valid.T),
            true_goal=np.ascontiguousarray(batch.true_goal.T),
            auto_kappa=auto_kappa(d0, batch.goal_mask, kappa_min),
        )


@overload
def rbii_filter(
    inputs: FilterInputs, kappa: FloatArray, beta: FloatArray, delta: FloatArray, *, rows: Rows | None = None,
    n_steps: int | None = None, loss_clip: None = None,
) -> tuple[FloatArray, FloatArray]: ...


@overload
def rbii_filter(
    inputs: FilterInputs, kappa: FloatArray, beta: FloatArray, delta: FloatArray, *, rows: Rows | None = None,
    n_steps: int | None = None, loss_clip: float,
) -> tuple[FloatArray, IntArray]: ...


def rbii_filter(
    inputs: FilterInputs,
    kappa: FloatArray,
    beta: FloatArray,
    delta: FloatArray,
    *,
    rows: Rows | None = None,
    n_steps: int | None = None,
    loss_clip: float | None = None,
) -> tuple[FloatArray, FloatArray] | tuple[FloatArray, IntArray]:
    """Algorithm 1 over every step of R rows, each row a trial of `inputs` with its own κ, β, Δ.

    Time-major lock-step: per step one `rbii_log_likelihood` and one `rbii_update` for all rows (rows
    with Δ = 0 in log space, the others in probability space, see `rbii_update`); a row's padding
    steps keep its belief. This is the batched run of ``rbii1``/``rbii2`` and, with `loss_clip`, the
    objective of fit-beta, accumulating −log clip(b_k(g_true,k), loss_clip, 1) (eq. 6.8) over the
    steps with a known true goal instead of returning the (T, G, R) beliefs.

    Args:
        inputs: observations of the U distinct trials.
        kappa, beta, delta: (R,) per row (β is unused without action features).
        rows: (R,) index of each row's trial among the U (None: row r is trial r, R = U).
        n_steps: steps to run (default: all T; rows longer than this are cut).
        loss_clip: None to return the beliefs; a probability floor to return only the log-loss.

    Returns:
        (b (n_steps, G, R), log b (n_steps, G, R)), or with `loss_clip` (sums (R,), counts (R,) int64).
    """
    t_len = inputs.valid.shape[0] if n_steps is None else int(n_steps)
    all_rows = np.arange(inputs.valid.shape[1]) if rows is None else np.asarray(rows, np.int64)
    g, r = inputs.goal_mask.shape[0], all_rows.size
    if loss_clip is None:
        out_b = np.zeros((t_len, g, r))
        out_log = np.full((t_len, g, r), -np.inf)
    else:
        sums, counts = np.zeros(r), np.zeros(r, np.int64)
    groups = _row_groups(delta, inputs.goal_mask[:, all_rows].sum(axis=0)) if g else [(None, False)]
    for cols, log_space in groups:
        sel = rows if cols is None else all_rows[cols]
        part = slice(None) if cols is None else cols
        res = _filter_rows(inputs, sel, kappa[part], beta[part], delta[part], log_space, t_len, loss_clip)
        if loss_clip is None:
            out_b[..., part], out_log[..., part] = res
        else:
            sums[part], counts[part] = res
    return (out_b, out_log) if loss_clip is None else (sums, counts)


def _filter_rows(
    inputs: FilterInputs,
    rows: Rows | None,
    kappa: FloatArray,
    beta: FloatArray,
    delta: FloatArray,
    log_space: bool,
    t_len: int,
    loss_clip: float | None,
) -> tuple[FloatArray, FloatArray] | tuple[FloatArray, IntArray]:
    """`rbii_filter` for rows that all run in the same space (`rbii_update`)."""

    def take(a: _A) -> _A:  # .take: several times faster than a[:, rows]
        return a if rows is None else a.take(rows, axis=-1)

    gm = take(inputs.goal_mask)
    g, r = gm.shape
    n = gm.sum(axis=0)
    stay, off = transition_coefficients(delta, n)
    off_mask = off * gm
    uniform = gm / np.maximum(n, 1)
    neg_inf = None if gm.all() else np.where(gm, 0.0, -np.inf)
    b = uniform
    with np.errstate(divide="ignore"):
        log_b = np.log(uniform) if log_space else None
    theta_all, has_all = inputs.theta_mean, inputs.has_input
    if loss_clip is None:
        out_b = np.empty((t_len, g, r))
        out_log = np.empty((t_len, g, r)) if log_space else None
    else:
        sums, counts, cols = np.zeros(r), np.zeros(r, np.int64), np.arange(r)  # b.flat[g·R + r] = b[g, r]
    for k in range(t_len):
        ll = rbii_log_likelihood(
            take(inputs.d[k]), kappa, take(theta_all[k]) if theta_all is not None else None,
            take(has_all[k]) if has_all is not None else None, beta, goal_axis=0,
        )
        if neg_inf is not None:  # −inf at padding goals
            ll += neg_inf
        new_b, new_log = rbii_update(b, ll, stay, off_mask, k == 0, uniform, log_b)
        v = take(inputs.valid[k])
        if v.all():
            b, log_b = new_b, new_log
        else:
            b = np.where(v, new_b, b)
            log_b = None if log_b is None else np.where(v, new_log, log_b)
        if loss_clip is None:
            out_b[k] = b
            if out_log is not None:
                out_log[k] = log_b
        else:
            tg = take(inputs.true_goal[k])
            known = v & (tg >= 0)
            p_true = b.take(np.where(known, tg, 0) * r + cols)
            sums -= np.where(known, np.log(np.clip(p_true, loss_clip, 1.0)), 0.0)
            counts += known
    if loss_clip is not None:
        return sums, counts
    if out_log is None:
        with np.errstate(divide="ignore"):
            out_log = np.log(out_b)
    return out_b, out_log


@dataclass
class _Params:
    beta: FloatArray
    delta: FloatArray
    kappa: FloatArray | None  # None: auto at the first step


def _params(cfg: InferenceConfig, params: MethodParams, b: int) -> _Params:
    r = cfg.rbii
    kappa = None
    if params.kappa is not None:
        kappa = np.maximum(params.per_element("kappa", 0.0, b), r.kappa_min)
    elif not isinstance(r.kappa, str):
        kappa = np.full(b, max(float(r.kappa), r.kappa_min))
    return _Params(params.per_element("beta", r.beta, b), params.per_element("delta", r.delta, b), kappa)


@dataclass
class RbiiStepper:
    """Per-step RBII estimator over B trials (what `OnlineEstimator` drives), through `rbii_update`."""

    goals: FloatArray
    goal_mask: BoolArray
    cfg: InferenceConfig
    use_action: bool
    p: _Params
    started: BoolArray = field(init=False)
    kappa: FloatArray = field(init=False)
    theta_buf: FloatArray = field(init=False)
    has_buf: BoolArray = field(init=False)

    def __post_init__(self) -> None:
        b, g = self.goal_mask.shape
        w = self.cfg.theta_window_steps
        gm = self.goal_mask.T
        n = gm.sum(axis=0)
        self._stay, off = transition_coefficients(self.p.delta, n)
        self._off_mask = off * gm
        self._uniform = gm / np.maximum(n, 1)
        self._neg_inf = np.where(gm, 0.0, -np.inf)
        self._groups = _row_groups(self.p.delta, n)
        self._b = self._uniform.copy()  # (G, B) goals-first
        with np.errstate(divide="ignore"):
            self._log_b = np.log(self._uniform)  # kept for the log-space rows
        self.started = np.zeros(b, bool)
        self.kappa = self.p.kappa if self.p.kappa is not None else np.ones(b)
        self.theta_buf = np.zeros((b, g, w))
        self.has_buf = np.zeros((b, w), bool)

    @property
    def log_b(self) -> FloatArray:
        """(B, G) current log-belief (−inf at padding goals)."""
        with np.errstate(divide="ignore"):
            out: FloatArray = np.log(self._b)
        for cols, log_space in self._groups:
            if log_space:
                part = slice(None) if cols is None else cols
                out[:, part] = self._log_b[:, part]
        return out.T.copy()

    def step(self, obs: StepInput) -> StepOutput:
        """Advance active trials by one step; inactive ones keep their belief."""
        active = np.asarray(obs.active, bool)
        d = distances(obs.x, self.goals)
        first = active & ~self.started
        if self.p.kappa is None:
            self.kappa = np.where(first, auto_kappa(d, self.goal_mask, self.cfg.rbii.kappa_min), self.kappa)
        theta_m = has = None
        if self.use_action:
            theta, has = action_features(
                obs.x, obs.q, obs.u_h, obs.dof_mask, self.goals, self.goal_mask, self.cfg.rbii, self.cfg.policy
            )
            has = has & active
            shifted_t = np.concatenate([self.theta_buf[..., 1:], theta[..., None]], axis=-1)
            shifted_h = np.concatenate([self.has_buf[:, 1:], has[:, None]], axis=-1)
            self.theta_buf = np.where(active[:, None, None], shifted_t, self.theta_buf)
            self.has_buf = np.where(active[:, None], shifted_h, self.has_buf)
            theta_m = theta_bar(self.theta_buf, self.has_buf)
        ll = rbii_log_likelihood(d, self.kappa, theta_m, has, self.p.beta).T + self._neg_inf
        for cols, log_space in self._groups:
            part = slice(None) if cols is None else cols
            new_b, new_log = rbii_update(
                self._b[:, part], ll[:, part], self._stay[part], self._off_mask[:, part], first[part],
                self._uniform[:, part], self._log_b[:, part] if log_space else None,
            )
            act = active[part]
            self._b[:, part] = np.where(act, new_b, self._b[:, part])
            if new_log is not None:
                self._log_b[:, part] = np.where(act, new_log, self._log_b[:, part])
        self.started = self.started | active
        return StepOutput(self._b.T.copy(), self.log_b)


def _windows(a: _A, w: int, fill: float | bool) -> _A:
    """Trailing windows along axis 1: a (B, T, ...) → (B, T, ..., W), oldest first, front-padded."""
    pad = np.full((a.shape[0], w - 1) + a.shape[2:], fill, dtype=a.dtype)
    full = np.concatenate([pad, a], axis=1)
    return np.lib.stride_tricks.sliding_window_view(full, w, axis=1)


class Rbii:
    """RBII-1 (proximity) or RBII-2 (proximity + action), registered as ``rbii1`` / ``rbii2``."""

    probabilistic = True

    def __init__(self, name: str, use_action: bool) -> None:
        self.name = name
        self.use_action = use_action

    def start(
        self, goals: FloatArray, goal_mask: BoolArray, cfg: InferenceConfig, params: MethodParams
    ) -> RbiiStepper:
        """A per-step estimator for B trials."""
        goal_mask = np.asarray(goal_mask, bool)
        return RbiiStepper(
            np.asarray(goals, float), goal_mask, cfg, self.use_action, _params(cfg, params, goal_mask.shape[0])
        )

    def features(self, batch: TrialBatch, cfg: InferenceConfig) -> Features | None:
        """θ̄ (B, T, G) and has_input (B, T) for the whole batch (None for RBII-1).

        Independent of β, κ and Δ: `fit-beta` may compute them once and pass them to `filter`.
        """
        if not self.use_action:
            return None
        b, t_len, g = batch.n_trials, batch.n_steps_max, batch.n_goals_max
        theta = np.zeros((b, t_len, g))
        # θ enters θ̄ only at the steps with input (`theta_bar` averages over them), so it is computed there
        # only, on those steps gathered (element for element what the whole (B, T, G) grid would give)
        has = has_user_input(batch.u_h, batch.dof_mask, cfg.rbii) & batch.valid
        bi, ti = np.nonzero(has)
        rows = _CHUNK * max(b, 1)
        for s in range(0, bi.size, rows):
            rb, rt = bi[s:s + rows], ti[s:s + rows]
            theta[rb, rt] = action_features(
                batch.x[rb, rt], batch.q[rb, rt], batch.u_h[rb, rt], batch.dof_mask[rb, rt], batch.goals[rb],
                batch.goal_mask[rb], cfg.rbii, cfg.policy,
            )[0]
        w = cfg.theta_window_steps
        theta_m = np.empty_like(theta)
        for s in range(0, t_len, _CHUNK):  # windowed means, chunked to bound the (B, c, G, W) temporaries
            e = min(s + _CHUNK, t_len)
            lo = max(0, s - (w - 1))
            tw = _windows(theta[:, lo:e], w, 0.0)[:, s - lo:]
            hw = _windows(has[:, lo:e], w, False)[:, s - lo:]
            theta_m[:, s:e] = theta_bar(tw, hw)
        return theta_m, has

    def prepare(
        self, batch: TrialBatch, cfg: InferenceConfig, features: Features | None
    ) -> FilterInputs:
        """The batch and its `features` in the layout of `rbii_filter` (once per batch, for `losses`)."""
        return FilterInputs.from_batch(batch, features, cfg.rbii.kappa_min)

    def _row_params(
        self, inputs: FilterInputs, cfg: InferenceConfig, params: MethodParams, rows: Rows | None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        n = inputs.valid.shape[1] if rows is None else len(rows)
        p = _params(cfg, params, n)
        if p.kappa is not None:
            kappa = p.kappa
        else:
            kappa = inputs.auto_kappa if rows is None else inputs.auto_kappa[rows]
        return kappa, p.beta, p.delta

    def filter(
        self,
        batch: TrialBatch,
        cfg: InferenceConfig,
        params: MethodParams,
        features: Features | None,
    ) -> MethodResult:
        """The recursion of Algorithm 1 (`rbii_filter`) over precomputed observation features."""
        inputs = self.prepare(batch, cfg, features)
        b, log_b = rbii_filter(inputs, *self._row_params(inputs, cfg, params, None))
        return finish(b.transpose(2, 0, 1), log_b.transpose(2, 0, 1), batch, True)

    def losses(
        self,
        inputs: FilterInputs,
        cfg: InferenceConfig,
        params: MethodParams,
        rows: Rows,
        n_steps: int,
        clip: float,
    ) -> tuple[FloatArray, IntArray]:
        """Summed log-loss against the true goal and its step count per row (eq. 6.8), for fitting.

        The same recursion as `filter` (`rbii_filter` in its log-loss mode), without materialising the
        (R, T, G) beliefs; rows index the trials of `inputs` (`prepare`), `params` are per row.

        Args:
            inputs: from `prepare`.
            cfg: the config (defaults of β, κ, Δ).
            params: per-row overrides, each (R,).
            rows: (R,) trial of each row.
            n_steps: steps to run (the longest trial among `rows`).
            clip: probabilities are clipped to [clip, 1] before −log.

        Returns:
            (sums (R,), counts (R,)).

        Raises:
            ConfigError: ill-shaped or non-finite parameters.
        """
        rows = np.asarray(rows, np.int64)
        kappa, beta, delta = self._row_params(inputs, cfg, params, rows)
        return rbii_filter(inputs, kappa, beta, delta, rows=rows, n_steps=n_steps, loss_clip=clip)

    def run(self, batch: TrialBatch, cfg: InferenceConfig, params: MethodParams) -> MethodResult:
        """All steps: observation features vectorised over time, then the recursion step by step."""
        return self.filter(batch, cfg, params, self.features(batch, cfg))


register(Rbii("rbii1", use_action=False))
register(Rbii("rbii2", use_action=True))
