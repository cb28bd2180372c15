"""The per-subject fit of a scalar parameter (eq. 6.8–6.9): grid, golden-section refinement, bootstrap.

All subjects are fitted in the same batched passes: one engine pass over every (subject, trial, grid
candidate) row, then one engine pass per golden-section iteration over the trials of every subject still
refining (`search.golden_section` on ln value, all subjects' brackets as one array), then each subject's
bootstrap interval (`bootstrap.bootstrap_interval`, the same estimator per replicate).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Generic, TypeVar

import numpy as np

from sa_cli.algorithms.inference import InferenceConfig
from sa_cli.algorithms.interfaces import Layout
from sa_cli.algorithms.rationality.bootstrap import NOTE_NO_TRIAL, bootstrap_interval, subject_seed
from sa_cli.algorithms.rationality.config import FitError, ProgressFn, RationalityConfig, Reference
from sa_cli.algorithms.rationality.evaluate import RowEvaluator, has_goal, has_input, mean_loss
from sa_cli.algorithms.rationality.search import golden_iterations, golden_section
from sa_cli.data import FloatArray, IntArray, Trial
from sa_cli.errors import ConfigError

K = TypeVar("K", bound=Hashable)
"""The key of a group of trials (a subject id)."""


@dataclass(frozen=True, eq=False)
class ScalarFit:
    """The fit of one scalar parameter for one group of trials (one subject).

    Attributes:
        param: parameter name (``"beta"``, ``"kappa"``, ``"delta"``).
        value: the minimiser (NaN when no usable trial).
        loss: mean log-loss at `value`.
        grid / curve: the candidate values and the mean log-loss at each.
        n_trials: trials that contributed; n_steps: their steps with a known true goal.
        n_trials_without_input / n_trials_without_goal: trials skipped (counted, contributing nothing).
        ci_low / ci_high: bootstrap interval (NaN with fewer than two trials or no bootstrap; `ci_note`
            then says which).
        at_bound: the minimiser sits at an end of the grid.
        trial_loss: (n_trials, n_grid) summed log-loss per contributing trial and candidate.
        trial_steps: (n_trials,) valid steps per contributing trial.
        trial_ids: ids of the contributing trials.
        n_evaluations: refinement evaluations (each one engine pass over the subject's trials).
        ci_note: why the interval is NaN (empty when it is finite).
        refine_points / refine_loss: (K,) the ln values the golden-section refinement evaluated and
            (n_trials, K) the summed log-loss of each contributing trial there (the bootstrap's knots).
    """

    param: str
    value: float
    loss: float
    grid: FloatArray
    curve: FloatArray
    n_trials: int
    n_steps: int
    n_trials_without_input: int
    n_trials_without_goal: int
    ci_low: float
    ci_high: float
    at_bound: bool
    trial_loss: FloatArray
    trial_steps: IntArray
    trial_ids: tuple[str, ...] = ()
    n_evaluations: int = 0
    ci_note: str = ""
    refine_points: FloatArray = field(default_factory=lambda: np.zeros(0))
    refine_loss: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))


@dataclass(frozen=True, eq=False)
class BetaFit:
    """A subject's rationality index β* of RBII-2 (DESIGN §3 "Personalization").

    Attributes:
        beta: β* (NaN when no usable trial).
        logloss: mean log-loss at β* over the training trials (as `RationalityConfig.average` averages).
        grid / curve: the β grid and the mean log-loss at each candidate.
        n_trials / n_steps: contributing trials and their steps with a known true goal.
        n_trials_without_input: trials with no user input (counted, contributing nothing).
        ci_low / ci_high: seeded bootstrap 95 % interval over trials (NaN: see `ci_note`).
        at_bound: β* sits at an end of the grid.
        n_trials_without_goal: trials with no step of known true goal (counted, contributing nothing).
        ci_note: why the interval is NaN (empty when it is finite).
    """

    beta: float
    logloss: float
    grid: FloatArray
    curve: FloatArray
    n_trials: int
    n_steps: int
    n_trials_without_input: int
    ci_low: float
    ci_high: float
    at_bound: bool
    n_trials_without_goal: int = 0
    ci_note: str = ""

    @classmethod
    def from_scalar(cls, fit: ScalarFit) -> BetaFit:
        """The β view of a `ScalarFit`."""
        return cls(
            beta=fit.value, logloss=fit.loss, grid=fit.grid, curve=fit.curve, n_trials=fit.n_trials,
            n_steps=fit.n_steps, n_trials_without_input=fit.n_trials_without_input, ci_low=fit.ci_low,
            ci_high=fit.ci_high, at_bound=fit.at_bound, n_trials_without_goal=fit.n_trials_without_goal,
            ci_note=fit.ci_note,
        )


@dataclass
class _Group(Generic[K]):
    key: K
    trials: list[Trial]
    n_without_input: int
    n_without_goal: int


@dataclass
class _Refinement:
    """What the golden-section search of one group evaluated: ln values and per-trial summed losses."""

    xs: list[float] = field(default_factory=list)
    sums: list[FloatArray] = field(default_factory=list)
    x: float = float("nan")
    fun: float = float("nan")
    nfev: int = 0


def _split_groups(trials_by_group: Mapping[K, Sequence[Trial]], deadband: float) -> list[_Group[K]]:
    groups: list[_Group[K]] = []
    for key, trials in trials_by_group.items():
        usable: list[Trial] = []
        no_input = no_goal = 0
        for tr in trials:
            if not has_input(tr, deadband):
                no_input += 1
            elif not has_goal(tr):
                no_goal += 1
            else:
                usable.append(tr)
        groups.append(_Group(key, usable, no_input, no_goal))
    return groups


def _check_grid(grid: FloatArray, param_name: str) -> FloatArray:
    g = np.asarray(grid, dtype=float)
    if g.ndim != 1 or g.size < 3 or np.any(g <= 0) or np.any(np.diff(g) <= 0):
        raise ConfigError(f"{param_name} grid must be >= 3 positive increasing values")
    return g


def _refine(
    groups: Sequence[_Group[K]], offsets: IntArray, curves: Sequence[FloatArray], log_grid: FloatArray,
    evaluator: RowEvaluator, rcfg: RationalityConfig, tick: Callable[[int], None],
) -> dict[int, _Refinement]:
    """Golden-section search on ln value for every group with trials, one engine pass per iteration.

    Each group's bracket is the two grid cells around its grid minimum; `offsets` delimit each group's
    rows (trials) in `evaluator`. Returns, per group index, the evaluated points and the result.
    """
    fit_ids = [i for i, g in enumerate(groups) if g.trials]
    refined = {i: _Refinement() for i in fit_ids}
    if not fit_ids:
        return refined
    j = np.array([int(np.argmin(curves[i])) for i in fit_ids], dtype=np.int64)
    lo, hi = log_grid[np.maximum(j - 1, 0)], log_grid[np.minimum(j + 1, log_grid.size - 1)]

    def objective(problems: IntArray, xs: FloatArray) -> FloatArray:
        gis = [fit_ids[int(p)] for p in problems]
        batch_rows = np.concatenate([np.arange(offsets[gi], offsets[gi + 1]) for gi in gis])
        batch_vals = np.concatenate([np.full(len(groups[gi].trials), float(np.exp(x)))
                                     for gi, x in zip(gis, xs, strict=True)])
        s, c = evaluator(batch_rows, batch_vals, on_chunk=tick)
        out = np.empty(len(gis))
        pos = 0
        for k, (gi, x) in enumerate(zip(gis, xs, strict=True)):
            m = len(groups[gi].trials)
            out[k] = float(mean_loss(s[pos:pos + m], c[pos:pos + m], rcfg.average))
            refined[gi].xs.append(float(x))
            refined[gi].sums.append(s[pos:pos + m].copy())
            pos += m
        return out

    res = golden_section(lo, hi, objective, rcfg.xatol)
    for k, gi in enumerate(fit_ids):
        refined[gi].x, refined[gi].fun, refined[gi].nfev = float(res.x[k]), float(res.fun[k]), int(res.nfev[k])
    return refined


def fit_scalar(
    trials_by_group: Mapping[K, Sequence[Trial]],
    method: str,
    param_name: str,
    grid: FloatArray,
    cfg: InferenceConfig,
    *,
    rcfg: RationalityConfig | None = None,
    layouts: Mapping[str, Layout] | None = None,
    extra_params: Mapping[str, float] | None = None,
    on_progress: ProgressFn | None = None,
) -> dict[K, ScalarFit]:
    """Fit one scalar parameter of `method` per group of trials, minimising mean log-loss (eq. 6.8–6.9).

    Args:
        trials_by_group: trials per group (subject); all groups are fitted in the same batched passes.
        method: engine method name (``"rbii2"``).
        param_name: the parameter passed per row to the engine (``"beta"``, ``"kappa"``, ``"delta"``).
        grid: positive candidate values, log-spaced (refinement and bootstrap work in ln value).
        cfg: the engine's `InferenceConfig`.
        rcfg: fit options (refinement, bootstrap, averaging, batch size).
        layouts: passed to `TrialBatch.from_trials`.
        extra_params: other per-row engine parameters held fixed (scalars).
        on_progress: called as ``on_progress(done, total)`` in units of evaluated rows.

    Returns:
        One `ScalarFit` per group (NaN values for a group without usable trials).

    Raises:
        ConfigError: a non-positive or non-increasing grid.
    """
    rcfg = rcfg or RationalityConfig()
    grid = _check_grid(grid, param_name)
    log_grid = np.log(grid)
    n_grid = grid.size
    groups = _split_groups(trials_by_group, cfg.rbii.deadband)
    all_trials = [tr for g in groups for tr in g.trials]
    offsets = np.cumsum([0] + [len(g.trials) for g in groups])
    evaluator = RowEvaluator(all_trials, method, param_name, cfg, layouts, rcfg.max_batch, extra_params)

    # 1. one batched pass over every (group, trial, candidate)
    rows = np.repeat(np.arange(len(all_trials), dtype=np.int64), n_grid)
    vals = np.tile(grid, len(all_trials))
    per_eval = 2 + golden_iterations(float(log_grid[2] - log_grid[0]), rcfg.xatol) if rcfg.refine else 0
    progress = [0, rows.size + len(all_trials) * per_eval]

    def tick(k: int) -> None:
        progress[0] += k
        progress[1] = max(progress[1], progress[0])
        if on_progress is not None:
            on_progress(progress[0], progress[1])

    sums, counts = evaluator(rows, vals, on_chunk=tick)
    grid_loss = sums.reshape(len(all_trials), n_grid)
    steps = counts.reshape(len(all_trials), n_grid)[:, 0]
    per_group = [(grid_loss[offsets[i]:offsets[i + 1]], steps[offsets[i]:offsets[i + 1]]) for i in range(len(groups))]
    curves = [
        mean_loss(tl, np.broadcast_to(ts[:, None], tl.shape), rcfg.average) if len(g.trials)
        else np.full(n_grid, np.nan)
        for g, (tl, ts) in zip(groups, per_group, strict=True)
    ]

    # 2. golden-section refinement on ln value, every group's bracket in one array
    refined = _refine(groups, offsets, curves, log_grid, evaluator, rcfg, tick) if rcfg.refine else {}

    # 3. assemble, bootstrap (the same estimator per replicate)
    out: dict[K, ScalarFit] = {}
    nan = float("nan")
    for i, g in enumerate(groups):
        tl, ts = per_group[i]
        if not g.trials:
            out[g.key] = ScalarFit(
                param=param_name, value=nan, loss=nan, grid=grid, curve=curves[i], n_trials=0,
                n_steps=0, n_trials_without_input=g.n_without_input, n_trials_without_goal=g.n_without_goal,
                ci_low=nan, ci_high=nan, at_bound=False, trial_loss=tl, trial_steps=ts, ci_note=NOTE_NO_TRIAL,
            )
            continue
        curve = curves[i]
        jj = int(np.argmin(curve))
        log_value, loss, n_ev = float(log_grid[jj]), float(curve[jj]), 0
        knots = np.zeros(0)
        knot_loss = np.zeros((len(g.trials), 0))
        if i in refined:
            r = refined[i]
            n_ev = r.nfev
            if np.isfinite(r.fun) and r.fun <= loss:
                log_value, loss = r.x, r.fun
            at_bound = (abs(log_value - log_grid[0]) <= rcfg.bound_tol
                        or abs(log_value - log_grid[-1]) <= rcfg.bound_tol)
            knots = np.asarray(r.xs, dtype=float)
            if r.sums:
                knot_loss = np.stack(r.sums, axis=1)
        else:
            at_bound = jj in (0, n_grid - 1)
        ci = bootstrap_interval(log_grid, tl, ts, rcfg, subject_seed(rcfg.seed, g.key), knots, knot_loss)
        out[g.key] = ScalarFit(
            param=param_name, value=float(np.exp(log_value)), loss=loss, grid=grid, curve=curve,
            n_trials=len(g.trials), n_steps=int(ts.sum()), n_trials_without_input=g.n_without_input,
            n_trials_without_goal=g.n_without_goal, ci_low=ci.low, ci_high=ci.high, at_bound=bool(at_bound),
            trial_loss=tl, trial_steps=ts, trial_ids=tuple(str(t.trial_id) for t in g.trials),
            n_evaluations=n_ev, ci_note=ci.note, refine_points=knots, refine_loss=knot_loss,
        )
    if on_progress is not None:
        on_progress(progress[0], progress[0])
    return out


def fit_betas(
    trials_by_subject: Mapping[K, Sequence[Trial]],
    cfg: InferenceConfig,
    rcfg: RationalityConfig | None = None,
    *,
    layouts: Mapping[str, Layout] | None = None,
    on_progress: ProgressFn | None = None,
) -> dict[K, BetaFit]:
    """β* of RBII-2 for every subject, all subjects in the same batched passes (see `fit_scalar`).

    Args:
        trials_by_subject: each subject's training trials.
        cfg: the `InferenceConfig` of RBII-2 (its β is overridden per row).
        rcfg: grid, refinement and bootstrap options.
        layouts: passed to `TrialBatch.from_trials`.
        on_progress: ``on_progress(done, total)`` in evaluated rows.

    Returns:
        One `BetaFit` per subject (NaN β for a subject without usable trials).
    """
    rcfg = rcfg or RationalityConfig()
    fits = fit_scalar(trials_by_subject, "rbii2", "beta", rcfg.grid(), cfg, rcfg=rcfg, layouts=layouts,
                      on_progress=on_progress)
    return {k: BetaFit.from_scalar(f) for k, f in fits.items()}


def fit_beta(
    trials: Sequence[Trial], cfg: InferenceConfig, rcfg: RationalityConfig | None = None, *,
    layouts: Mapping[str, Layout] | None = None,
) -> BetaFit:
    """β* of RBII-2 for one subject's training trials (eq. 6.8–6.9).

    Args:
        trials: the subject's training trials (true goal per step known).
        cfg: the `InferenceConfig` of RBII-2.
        rcfg: grid, refinement and bootstrap options.
        layouts: passed to `TrialBatch.from_trials`.

    Returns:
        The subject's `BetaFit`.

    Raises:
        FitError: no trial with user input and a known true goal.
    """
    fit = fit_betas({"subject": trials}, cfg, rcfg, layouts=layouts)["subject"]
    if fit.n_trials == 0:
        raise FitError(
            f"no usable trial ({len(trials)} given: {fit.n_trials_without_input} without user input, "
            f"{fit.n_trials_without_goal} without a known true goal)"
        )
    return fit


def score_values(
    trials_by_group: Mapping[K, Sequence[Trial]],
    values_by_group: Mapping[K, Sequence[float]],
    cfg: InferenceConfig,
    *,
    method: str = "rbii2",
    param_name: str = "beta",
    rcfg: RationalityConfig | None = None,
    layouts: Mapping[str, Layout] | None = None,
) -> dict[K, FloatArray]:
    """Mean log-loss of each group's trials at each of its given parameter values, in one batched pass.

    Args:
        trials_by_group: trials per group (trials without input or known goal are left out).
        values_by_group: the values to score per group.
        cfg: the engine config.
        method / param_name: what to score.
        rcfg: `average` and `max_batch`.
        layouts: passed to `TrialBatch.from_trials`.

    Returns:
        Per group, an array of mean log-losses (one per value; NaN for a NaN value or without usable
        trials).
    """
    rcfg = rcfg or RationalityConfig()
    groups = _split_groups(trials_by_group, cfg.rbii.deadband)
    all_trials = [tr for g in groups for tr in g.trials]
    evaluator = RowEvaluator(all_trials, method, param_name, cfg, layouts, rcfg.max_batch)
    rows: list[IntArray] = []
    vals: list[FloatArray] = []
    spans = []
    start = pos = 0
    for g in groups:
        values = np.asarray([float(v) for v in values_by_group[g.key]])
        m = len(g.trials)
        spans.append((pos, m, values.size))
        pos += m * values.size
        rows.append(np.tile(np.arange(start, start + m, dtype=np.int64), values.size))
        vals.append(np.repeat(np.where(np.isfinite(values), values, 1.0), m))  # NaN values: scored as NaN
        start += m
    if rows:
        s, c = evaluator(np.concatenate(rows), np.concatenate(vals))
    else:
        s, c = np.zeros(0), np.zeros(0, dtype=np.int64)
    out: dict[K, FloatArray] = {}
    for g, (a, m, k) in zip(groups, spans, strict=True):
        if m == 0:
            out[g.key] = np.full(k, np.nan)
            continue
        ss = s[a:a + m * k].reshape(k, m)
        cc = c[a:a + m * k].reshape(k, m)
        values = np.asarray([float(v) for v in values_by_group[g.key]])
        out[g.key] = np.where(np.isfinite(values), mean_loss(ss, cc, rcfg.average, axis=1), np.nan)
    return out


def leave_one_out_reference(values: Mapping[K, float], how: Reference = "mean") -> dict[K, float]:
    """¬β* of each subject: the mean (or geometric mean, median) of the *other* subjects' β*.

    Args:
        values: β* per subject (NaN entries are ignored).
        how: the summary of the others' values.

    Returns:
        Per subject, the summary of the others (NaN when no other subject has a finite value).
    """
    keys = list(values)
    arr = np.array([values[k] for k in keys], dtype=float)
    out: dict[K, float] = {}
    for i, k in enumerate(keys):
        others = np.delete(arr, i)
        others = others[np.isfinite(others)]
        if others.size == 0:
            out[k] = float("nan")
        elif how == "mean":
            out[k] = float(others.mean())
        elif how == "geometric_mean":
            out[k] = float(np.exp(np.log(others).mean()))
        else:
            out[k] = float(np.median(others))
    return out
