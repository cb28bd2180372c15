"""Personalization (dissertation §6.2, eq. 6.8–6.9): fit a method's scalar parameter per subject.

The rationality index β of RBII-2 is fitted per subject as

    β* = argmin_β L(β),   L(β) = (1/M) Σ_trajectories (1/N_j) Σ_k −log clip(b_k(g_true,k; β), 1e-15, 1)
                                                                                          (eq. 6.8–6.9)

where b_k is the RBII-2 belief after step k: eq. 6.9 averages the log-loss over each of the subject's M
training trajectories (its N_j steps with a known true goal) and then over the trajectories
(`RationalityConfig.average = "trials"`, the default); ``"steps"`` pools every step of every trial
instead (a choice: longer trials weigh more). The same machinery (`fit_scalar`) fits any scalar
parameter of any probabilistic method by name (β, κ, Δ):

1. **Grid**: the parameter's log-spaced grid (for β: [1e-2, 1e2], `RationalityConfig.grid_points`
   points; a choice of ours — the source names no search range). Every (candidate, trial) pair of
   every subject becomes one row of a single batch, so the whole grid of every subject is evaluated by
   one lock-step pass of the batched engine (chunked to `max_batch` rows to bound memory). For RBII that
   is the engine's own recursion (`inference.rbii.rbii_filter`) in its log-loss mode (`Rbii.losses`): no
   formula is repeated here.
2. **Refinement**: `scipy.optimize.minimize_scalar(method="bounded")` on ln(value) over the two grid
   cells around the grid minimum. The refinements of all subjects run in lock-step: each round takes
   the point every still-running optimizer asks for and evaluates them all in one batched pass.
3. **Bootstrap** (seeded, over trials): resample the subject's trials with replacement, recompute the
   curve from the stored per-trial grid losses, take its grid minimum and refine it by the vertex of
   the parabola through the three grid points around it (in ln value; no new engine runs). The
   percentile interval of the replicates is the 95 % interval (choice: cheap and deterministic; it
   does not re-run Brent per replicate).
4. **at_bound**: the refined value lies within `bound_tol` (in ln value) of a grid end, or, without
   refinement, the grid minimum is an end point.

Degenerate input: a trial whose user command never leaves the dead-band carries no action
observation; it contributes nothing and is counted (`n_trials_without_input`); a trial with no step of
known true goal is counted in `n_trials_without_goal`. A subject with no usable trial gets a fit with
NaN values (`fit_beta` raises `FitError`).

Pure numpy/scipy: no file I/O; trials are read through their attributes (duck-typed `Trial`).
"""

from __future__ import annotations

import dataclasses
import threading
import zlib
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from scipy import stats as sps
from scipy.optimize import minimize_scalar

from sa_cli.algorithms.inference import MethodParams, TrialBatch, get_method, run_method
from sa_cli.errors import ConfigError, StatsError

LOSS_CLIP = 1e-15
"""Probabilities are clipped to [LOSS_CLIP, 1] before −log (eq. 6.8; the engine config's
``logloss_clip`` when it has one)."""

ProgressFn = Callable[[int, int], None]


class FitError(StatsError):
    """A parameter cannot be fitted (no usable trial)."""


@dataclass(frozen=True)
class RationalityConfig:
    """Options of the per-subject fit (TOML table ``[fit_beta]``; documented in docs/personalization.md).

    Attributes:
        grid_min / grid_max: ends of the log-spaced β grid ([1e-2, 1e2]; choice: the source gives no
            search range — four decades around β = 1 hold every β* of the simulated studies).
        grid_points: number of grid points (41: ten per decade).
        refine: run the bounded scalar refinement after the grid.
        xatol: absolute tolerance of the refinement, in ln β.
        bound_tol: β* is flagged `at_bound` when |ln β* − ln bound| ≤ this.
        average: ``"trials"`` (default, eq. 6.9): the mean over trials of each trial's mean log-loss
            (each trajectory weighs the same); ``"steps"`` pools every valid step of every trial (a
            choice: long trials weigh more).
        bootstrap: number of bootstrap replicates over trials (0: no interval).
        ci: coverage of the bootstrap interval.
        seed: seed of the bootstrap (child seeds per subject from a stable hash of its id).
        max_batch: most rows (candidate × trial) per engine call.
        stage: the trial stage used for fitting.
        compare_stages: the stages held out and scored by ``--compare`` (default: stage-1
            teleoperation, as the dissertation evaluates β* vs ¬β*; under shared autonomy the arm's
            motion is partly the robot's, so the user's commands answer the assistance as well as the
            goal). An empty tuple holds out every stage other than ``stage``.
        reference: ¬β* of ``--compare``, a summary of the other subjects' β* (choice: the source
            compares with "the other subjects' β*" without saying how they are combined): ``"mean"``
            (default), ``"geometric_mean"`` or ``"median"``.
    """

    grid_min: float = 1e-2
    grid_max: float = 1e2
    grid_points: int = 41
    refine: bool = True
    xatol: float = 1e-3
    bound_tol: float = 1e-2
    average: Literal["steps", "trials"] = "trials"
    bootstrap: int = 1000
    ci: float = 0.95
    seed: int = 0
    max_batch: int = 4096
    stage: str = "training"
    compare_stages: tuple[str, ...] = ("teleop",)
    reference: Literal["mean", "geometric_mean", "median"] = "mean"

    def validate(self) -> None:
        """Check the options.

        Raises:
            ConfigError: a bad value, naming the option.
        """
        if not (0 < self.grid_min < self.grid_max) or not np.isfinite(self.grid_max):
            raise ConfigError("fit_beta.grid_min/grid_max: need 0 < grid_min < grid_max < inf")
        if self.grid_points < 3:
            raise ConfigError("fit_beta.grid_points: need at least 3 grid points")
        if not self.xatol > 0:
            raise ConfigError("fit_beta.xatol must be > 0")
        if self.bound_tol < 0:
            raise ConfigError("fit_beta.bound_tol must be >= 0")
        if self.average not in ("steps", "trials"):
            raise ConfigError("fit_beta.average must be 'steps' or 'trials'")
        if self.bootstrap < 0:
            raise ConfigError("fit_beta.bootstrap must be >= 0")
        if not 0 < self.ci < 1:
            raise ConfigError("fit_beta.ci must be in (0, 1)")
        if self.max_batch < 1:
            raise ConfigError("fit_beta.max_batch must be >= 1")
        if self.reference not in ("mean", "geometric_mean", "median"):
            raise ConfigError("fit_beta.reference must be 'mean', 'geometric_mean' or 'median'")

    def grid(self) -> np.ndarray:
        """The log-spaced candidate grid."""
        return np.geomspace(self.grid_min, self.grid_max, self.grid_points)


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
        ci_low / ci_high: bootstrap interval (NaN with fewer than two trials or no bootstrap).
        at_bound: the minimiser sits at an end of the grid.
        trial_loss: (n_trials, n_grid) summed log-loss per contributing trial and candidate.
        trial_steps: (n_trials,) valid steps per contributing trial.
        trial_ids: ids of the contributing trials.
        n_evaluations: refinement evaluations (each one engine pass over the subject's trials).
    """

    param: str
    value: float
    loss: float
    grid: np.ndarray
    curve: np.ndarray
    n_trials: int
    n_steps: int
    n_trials_without_input: int
    n_trials_without_goal: int
    ci_low: float
    ci_high: float
    at_bound: bool
    trial_loss: np.ndarray
    trial_steps: np.ndarray
    trial_ids: tuple[str, ...] = ()
    n_evaluations: int = 0


@dataclass(frozen=True, eq=False)
class BetaFit:
    """A subject's rationality index β* of RBII-2 (DESIGN §3 "Personalization").

    Attributes:
        beta: β* (NaN when no usable trial).
        logloss: mean log-loss at β* over the training trials (as `RationalityConfig.average` averages).
        grid / curve: the β grid and the mean log-loss at each candidate.
        n_trials / n_steps: contributing trials and their steps with a known true goal.
        n_trials_without_input: trials with no user input (counted, contributing nothing).
        ci_low / ci_high: seeded bootstrap 95 % interval over trials.
        at_bound: β* sits at an end of the grid.
        n_trials_without_goal: trials with no step of known true goal (counted, contributing nothing).
    """

    beta: float
    logloss: float
    grid: np.ndarray
    curve: np.ndarray
    n_trials: int
    n_steps: int
    n_trials_without_input: int
    ci_low: float
    ci_high: float
    at_bound: bool
    n_trials_without_goal: int = 0

    @classmethod
    def from_scalar(cls, fit: ScalarFit) -> BetaFit:
        """The β view of a `ScalarFit`."""
        return cls(
            beta=fit.value, logloss=fit.loss, grid=fit.grid, curve=fit.curve, n_trials=fit.n_trials,
            n_steps=fit.n_steps, n_trials_without_input=fit.n_trials_without_input, ci_low=fit.ci_low,
            ci_high=fit.ci_high, at_bound=fit.at_bound, n_trials_without_goal=fit.n_trials_without_goal,
        )


@dataclass(frozen=True)
class PairedTest:
    """Paired comparison of held-out log-loss with own β* versus ¬β* (Fig 6.9).

    Attributes:
        n: subjects compared.
        mean_diff: mean of (loss with ¬β*) − (loss with own β*): positive favours own β*.
        t / t_p: paired t-test (`scipy.stats.ttest_rel`, one-sided: own < other).
        w / w_p: Wilcoxon signed-rank test (`scipy.stats.wilcoxon`, one-sided: own < other).
        n_own_better: subjects whose own β* gave the lower held-out loss.
    """

    n: int
    mean_diff: float
    t: float
    t_p: float
    w: float
    w_p: float
    n_own_better: int


# --------------------------------------------------------------------------------------------------
# Engine adapter: everything this module knows about the batched inference engine is here.


def _deadband(cfg: Any) -> float:
    rbii = getattr(cfg, "rbii", None)
    return float(getattr(rbii, "deadband", 1e-3))


def usable_trials(trials: Sequence[Any], cfg: Any) -> list[Any]:
    """The trials that contribute to a fit: some user input beyond the dead-band and a known true goal."""
    deadband = _deadband(cfg)
    return [tr for tr in trials if has_input(tr, deadband) and np.any(np.asarray(tr.true_goal) >= 0)]


def has_input(trial: Any, deadband: float) -> bool:
    """Whether any step's user command leaves the dead-band (‖u_h‖ > deadband)."""
    u = np.asarray(trial.u_h, dtype=float)
    return bool(u.size and np.any(np.linalg.norm(u, axis=1) > deadband))


def step_losses(
    probabilities: np.ndarray, true_goal: np.ndarray, clip: float = LOSS_CLIP
) -> tuple[np.ndarray, np.ndarray]:
    """Summed log-loss and valid-step count per row (eq. 6.8).

    Args:
        probabilities: (R, T, G) per-step goal probabilities.
        true_goal: (R, T) true goal index per step, −1 where unknown or padded.
        clip: probabilities are clipped to [clip, 1] before −log.

    Returns:
        (sums (R,), counts (R,)): Σ_k −log clip(p_k(g_true), 1e-15, 1) over steps with true_goal ≥ 0,
        and the number of such steps.
    """
    p = np.asarray(probabilities, dtype=float)
    tg = np.asarray(true_goal)
    t = min(p.shape[1], tg.shape[1])
    p, tg = p[:, :t], tg[:, :t]
    valid = tg >= 0
    p_true = np.take_along_axis(p, np.where(valid, tg, 0)[..., None], axis=2)[..., 0]
    p_true = np.where(np.isfinite(p_true), p_true, 0.0)
    loss = np.where(valid, -np.log(np.clip(p_true, clip, 1.0)), 0.0)
    return loss.sum(axis=1), valid.sum(axis=1)


def _probabilities(result: Any) -> np.ndarray:
    if isinstance(result, np.ndarray):
        return result
    for name in ("probs_or_scores", "probabilities", "p"):
        value = getattr(result, name, None)
        if value is not None:
            return np.asarray(value)
    raise TypeError(f"cannot find per-step probabilities in {type(result).__name__}")


def run_engine(method: str, batch: Any, cfg: Any, params: Mapping[str, Any]) -> Any:
    """Run the batched inference engine (`sa_cli.algorithms.inference.run_method`) with per-row params."""
    return run_method(method, batch, cfg, params=dict(params))


_TIME_FIELDS = ("t", "x", "q", "u_h", "dof_mask", "valid", "true_goal")


def _trim(batch: Any, t_len: int) -> Any:
    """The batch cut to its first `t_len` steps (rows are sorted so the cut only drops padding)."""
    if t_len >= batch.n_steps_max:
        return batch
    return dataclasses.replace(batch, **{f: getattr(batch, f)[:, :t_len] for f in _TIME_FIELDS})


class RowEvaluator:
    """Evaluates rows (trial, parameter value) through the batched engine, `max_batch` rows per call.

    The distinct trials are padded once into one `TrialBatch`; rows index it, so a trial's arrays are
    tiled, not rebuilt, for every candidate. When the method splits its work into parameter-free
    observation features and a filter (`features` / `filter`, as RBII does), the features are computed
    once per distinct trial and only the recursion runs per row; a method that also offers `losses`
    (RBII: `rbii.rbii_filter` in its log-loss mode) accumulates the losses inside the recursion instead
    of returning (R, T, G) probabilities. Rows are sorted by trial length before chunking, so each chunk
    runs only as many lock-step steps as its longest trial.

    Args:
        trials: the distinct trials rows refer to (by index).
        method / param_name: the engine method and the per-row parameter.
        cfg: the engine config.
        layouts: passed to `TrialBatch.from_trials`.
        max_batch: most rows per engine call.
        extra_params: other per-row parameters, as scalars held fixed.
        fast: use the method's `losses` when it has one; False materialises the `filter` probabilities
            of every row and scores them with `step_losses` (the same recursion; a check of the former).
    """

    def __init__(
        self, trials: Sequence[Any], method: str, param_name: str, cfg: Any, layouts: Any = None,
        max_batch: int = 4096, extra_params: Mapping[str, Any] | None = None, fast: bool = True,
    ) -> None:
        self.trials = list(trials)
        self.method, self.param_name, self.cfg = method, param_name, cfg
        self.max_batch = max_batch
        self.extra_params = dict(extra_params or {})
        self.lengths = np.array([tr.t.shape[0] for tr in self.trials], dtype=np.int64)
        self.calls = 0
        self._method = get_method(method)
        self.batch = TrialBatch.from_trials(self.trials, layouts) if self.trials else None
        self._split = hasattr(self._method, "features") and hasattr(self._method, "filter")
        self.fast = fast and self._split and hasattr(self._method, "losses") and hasattr(self._method, "prepare")
        self.features = (
            self._method.features(self.batch, cfg) if self._split and self.batch is not None else None
        )
        self._clip = float(getattr(cfg, "logloss_clip", LOSS_CLIP))
        self._inputs = (
            self._method.prepare(self.batch, cfg, self.features) if self.fast and self.batch is not None else None
        )

    def _chunk(self, idx: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t_len = int(self.lengths[idx].max())
        extra = {k: np.full(idx.size, float(v)) for k, v in self.extra_params.items()}
        params = {**extra, self.param_name: np.asarray(values, dtype=float)}
        self.calls += 1
        if self.fast:
            return self._method.losses(self._inputs, self.cfg, MethodParams.coerce(params), idx, t_len, self._clip)
        batch = _trim(self.batch.take(idx), t_len)
        feats = None if self.features is None else tuple(f[idx, :t_len] for f in self.features)
        if self._split:
            result = self._method.filter(batch, self.cfg, MethodParams.coerce(params), feats)
        else:
            result = run_engine(self.method, batch, self.cfg, params)
        return step_losses(_probabilities(result), batch.true_goal, self._clip)

    def __call__(
        self, rows: np.ndarray, values: np.ndarray, on_chunk: Callable[[int], None] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Summed log-loss and valid steps of every row.

        Args:
            rows: (R,) indices into `trials`.
            values: (R,) parameter value per row.
            on_chunk: called with the number of rows after each engine call.

        Returns:
            (sums (R,), counts (R,)).
        """
        rows = np.asarray(rows, dtype=np.int64)
        n = rows.size
        sums, counts = np.zeros(n), np.zeros(n, dtype=np.int64)
        values = np.asarray(values, dtype=float)
        order = np.argsort(-self.lengths[rows], kind="stable") if n else rows
        for start in range(0, n, self.max_batch):
            sel = order[start:start + self.max_batch]
            sums[sel], counts[sel] = self._chunk(rows[sel], values[sel])
            if on_chunk is not None:
                on_chunk(sel.size)
        return sums, counts


# --------------------------------------------------------------------------------------------------
# Lock-step bounded minimisation


class _Aborted(Exception):
    """Raised inside an optimiser thread when the lock-step evaluation failed."""


def lockstep_minimize_scalar(
    bounds: Sequence[tuple[float, float]],
    evaluate: Callable[[list[int], np.ndarray], np.ndarray],
    xatol: float,
    on_round: Callable[[int], None] | None = None,
) -> list[Any]:
    """Run one `scipy.optimize.minimize_scalar(method="bounded")` per problem, evaluated in lock-step.

    Every optimiser runs in its own thread; each round the caller's `evaluate(problem_ids, xs)` gets the
    points all still-running optimisers ask for and returns their objective values in one call. Each
    optimiser's sequence depends only on its own values, so results equal independent runs.

    Args:
        bounds: (low, high) per problem.
        evaluate: objective of several problems at once.
        xatol: absolute tolerance passed to the bounded method.
        on_round: called with the number of points evaluated after each round.

    Returns:
        One `OptimizeResult` per problem.
    """
    n = len(bounds)
    results: list[Any] = [None] * n
    errors: list[BaseException] = []
    requests: dict[int, float] = {}
    answers: dict[int, float] = {}
    done = [False] * n
    aborted = [False]
    cond = threading.Condition()

    def objective(i: int, x: float) -> float:
        with cond:
            if aborted[0]:
                raise _Aborted
            requests[i] = float(x)
            cond.notify_all()
            while i not in answers and not aborted[0]:
                cond.wait()
            if aborted[0]:
                raise _Aborted
            return answers.pop(i)

    def run(i: int) -> None:
        try:
            lo, hi = bounds[i]
            results[i] = minimize_scalar(
                lambda x: objective(i, x), bounds=(lo, hi), method="bounded", options={"xatol": xatol}
            )
        except _Aborted:
            pass
        except BaseException as exc:  # re-raised in the caller's thread
            errors.append(exc)
        finally:
            with cond:
                done[i] = True
                cond.notify_all()

    threads = [threading.Thread(target=run, args=(i,), daemon=True) for i in range(n)]
    for th in threads:
        th.start()
    while True:
        with cond:
            while len(requests) + sum(done) < n or (not requests and not all(done)):
                cond.wait()
            if not requests and all(done):
                break
            batch = sorted(requests.items())
            requests.clear()
        ids = [i for i, _ in batch]
        try:
            values = np.asarray(evaluate(ids, np.array([x for _, x in batch])), dtype=float)
        except BaseException:
            with cond:  # stop every optimiser, then re-raise
                aborted[0] = True
                cond.notify_all()
            for th in threads:
                th.join()
            raise
        with cond:
            for i, v in zip(ids, values, strict=True):
                answers[i] = float(v)
            cond.notify_all()
        if on_round is not None:
            on_round(len(ids))
    for th in threads:
        th.join()
    if errors:
        raise errors[0]
    return results


# --------------------------------------------------------------------------------------------------
# Fitting


def _mean_loss(sums: np.ndarray, counts: np.ndarray, average: str, axis: int = 0) -> np.ndarray:
    """Mean log-loss over trials (axis) from summed losses and step counts."""
    sums = np.asarray(sums, dtype=float)
    counts = np.asarray(counts, dtype=float)
    if average == "steps":
        return sums.sum(axis=axis) / counts.sum(axis=axis)
    return (sums / counts).mean(axis=axis)


def _parabolic_argmin(log_grid: np.ndarray, curves: np.ndarray) -> np.ndarray:
    """ln-argmin of each row of `curves` (R, n): grid minimum refined by the vertex of a parabola."""
    h = log_grid[1] - log_grid[0]
    i = np.argmin(curves, axis=1)
    out = log_grid[i].astype(float)
    inner = (i > 0) & (i < len(log_grid) - 1)
    r = np.nonzero(inner)[0]
    if r.size:
        ym, y0, yp = curves[r, i[r] - 1], curves[r, i[r]], curves[r, i[r] + 1]
        den = ym - 2 * y0 + yp
        with np.errstate(divide="ignore", invalid="ignore"):
            off = np.where(den > 0, 0.5 * h * (ym - yp) / den, 0.0)
        out[r] += np.clip(off, -h, h)
    return out


def subject_seed(seed: int, key: Hashable) -> np.random.SeedSequence:
    """Child seed of one subject: independent of which other subjects are fitted (stable hash of key)."""
    return np.random.SeedSequence([int(seed), zlib.crc32(str(key).encode())])


def bootstrap_interval(
    grid: np.ndarray, trial_loss: np.ndarray, trial_steps: np.ndarray, rcfg: RationalityConfig,
    seed: np.random.SeedSequence,
) -> tuple[float, float]:
    """Percentile bootstrap interval over trials of the grid-plus-parabola minimiser.

    Args:
        grid: (n,) log-spaced candidates.
        trial_loss: (n_trials, n) summed log-loss per trial and candidate.
        trial_steps: (n_trials,) valid steps per trial.
        rcfg: options (`bootstrap`, `ci`, `average`).
        seed: the subject's seed.

    Returns:
        (low, high); NaN when fewer than two trials or `bootstrap` is 0.
    """
    n_trials = trial_loss.shape[0]
    if n_trials < 2 or rcfg.bootstrap == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    weights = rng.multinomial(n_trials, np.full(n_trials, 1.0 / n_trials), size=rcfg.bootstrap).astype(float)
    steps = np.asarray(trial_steps, dtype=float)
    if rcfg.average == "steps":
        curves = (weights @ trial_loss) / (weights @ steps)[:, None]
    else:
        curves = (weights @ (trial_loss / steps[:, None])) / n_trials
    logs = _parabolic_argmin(np.log(grid), curves)
    lo, hi = np.quantile(logs, [(1 - rcfg.ci) / 2, (1 + rcfg.ci) / 2])
    return float(np.exp(lo)), float(np.exp(hi))


@dataclass
class _Group:
    key: Hashable
    trials: list[Any]
    n_without_input: int
    n_without_goal: int


def _split_groups(trials_by_group: Mapping[Hashable, Sequence[Any]], deadband: float) -> list[_Group]:
    groups = []
    for key, trials in trials_by_group.items():
        usable, no_input, no_goal = [], 0, 0
        for tr in trials:
            if not has_input(tr, deadband):
                no_input += 1
            elif not np.any(np.asarray(tr.true_goal) >= 0):
                no_goal += 1
            else:
                usable.append(tr)
        groups.append(_Group(key, usable, no_input, no_goal))
    return groups


def fit_scalar(
    trials_by_group: Mapping[Hashable, Sequence[Any]],
    method: str,
    param_name: str,
    grid: np.ndarray,
    cfg: Any,
    *,
    rcfg: RationalityConfig | None = None,
    layouts: Any = None,
    extra_params: Mapping[str, Any] | None = None,
    on_progress: ProgressFn | None = None,
) -> dict[Hashable, ScalarFit]:
    """Fit one scalar parameter of `method` per group of trials, minimising mean log-loss (eq. 6.8–6.9).

    Args:
        trials_by_group: trials per group (subject); all groups are fitted in the same batched passes.
        method: engine method name (``"rbii2"``).
        param_name: the parameter passed per row to the engine (``"beta"``, ``"kappa"``, ``"delta"``).
        grid: positive candidate values, log-spaced (refinement and bootstrap work in ln value).
        cfg: the engine's `InferenceConfig`.
        rcfg: fit options (refinement, bootstrap, averaging, batch size).
        layouts: passed to `TrialBatch.from_trials`.
        extra_params: other per-row engine parameters held fixed (arrays must be scalars here).
        on_progress: called as ``on_progress(done, total)`` in units of evaluated rows.

    Returns:
        One `ScalarFit` per group (NaN values for a group without usable trials).

    Raises:
        ConfigError: a non-positive or non-increasing grid.
    """
    rcfg = rcfg or RationalityConfig()
    grid = np.asarray(grid, dtype=float)
    if grid.ndim != 1 or grid.size < 3 or np.any(grid <= 0) or np.any(np.diff(grid) <= 0):
        raise ConfigError(f"{param_name} grid must be >= 3 positive increasing values")
    log_grid = np.log(grid)
    n_grid = grid.size
    groups = _split_groups(trials_by_group, _deadband(cfg))
    all_trials = [tr for g in groups for tr in g.trials]
    offsets = np.cumsum([0] + [len(g.trials) for g in groups])
    evaluator = RowEvaluator(all_trials, method, param_name, cfg, layouts, rcfg.max_batch, extra_params)

    # 1. one batched pass over every (group, trial, candidate)
    rows = np.repeat(np.arange(len(all_trials)), n_grid)
    vals = np.tile(grid, len(all_trials))
    n_rows = rows.size
    n_trials_total = len(all_trials)
    expected_refine = n_trials_total * (20 if rcfg.refine else 0)
    state = {"done": 0, "total": n_rows + expected_refine}

    def tick(k: int) -> None:
        state["done"] += k
        state["total"] = max(state["total"], state["done"])
        if on_progress is not None:
            on_progress(state["done"], state["total"])

    sums, counts = evaluator(rows, vals, on_chunk=tick)
    per_group: list[tuple[np.ndarray, np.ndarray]] = []
    pos = 0
    for g in groups:
        k = len(g.trials) * n_grid
        per_group.append((sums[pos:pos + k].reshape(len(g.trials), n_grid),
                          counts[pos:pos + k].reshape(len(g.trials), n_grid)[:, 0]))
        pos += k

    curves = [
        _mean_loss(tl, np.broadcast_to(ts[:, None], tl.shape), rcfg.average) if len(g.trials) else None
        for g, (tl, ts) in zip(groups, per_group, strict=True)
    ]

    # 2. lock-step bounded refinement on ln value
    fit_ids = [i for i, g in enumerate(groups) if g.trials]
    refined: dict[int, tuple[float, float, int]] = {}
    if rcfg.refine and fit_ids:
        bounds = []
        for i in fit_ids:
            j = int(np.argmin(curves[i]))
            bounds.append((log_grid[max(j - 1, 0)], log_grid[min(j + 1, n_grid - 1)]))
        n_eval = {i: 0 for i in fit_ids}

        def evaluate(problem_ids: list[int], xs: np.ndarray) -> np.ndarray:
            batch_rows: list[np.ndarray] = []
            batch_vals: list[np.ndarray] = []
            spans = []
            pos = 0
            for p, x in zip(problem_ids, xs, strict=True):
                gi = fit_ids[p]
                m = len(groups[gi].trials)
                spans.append((pos, m))
                pos += m
                batch_rows.append(np.arange(offsets[gi], offsets[gi + 1]))
                batch_vals.append(np.full(m, float(np.exp(x))))
                n_eval[gi] += 1
            s, c = evaluator(np.concatenate(batch_rows), np.concatenate(batch_vals), on_chunk=tick)
            return np.array([
                float(_mean_loss(s[a:a + m], c[a:a + m], rcfg.average)) for a, m in spans
            ])

        results = lockstep_minimize_scalar(bounds, evaluate, rcfg.xatol)
        for p, res in enumerate(results):
            refined[fit_ids[p]] = (float(res.x), float(res.fun), n_eval[fit_ids[p]])

    # 3. assemble, bootstrap
    out: dict[Hashable, ScalarFit] = {}
    for i, g in enumerate(groups):
        tl, ts = per_group[i]
        if not g.trials:
            nan = float("nan")
            out[g.key] = ScalarFit(
                param=param_name, value=nan, loss=nan, grid=grid, curve=np.full(n_grid, nan), n_trials=0,
                n_steps=0, n_trials_without_input=g.n_without_input, n_trials_without_goal=g.n_without_goal,
                ci_low=nan, ci_high=nan, at_bound=False, trial_loss=tl, trial_steps=ts,
            )
            continue
        curve = curves[i]
        j = int(np.argmin(curve))
        log_value, loss, n_ev = float(log_grid[j]), float(curve[j]), 0
        if i in refined:
            x, fx, n_ev = refined[i]
            if np.isfinite(fx) and fx <= loss:
                log_value, loss = x, fx
            at_bound = (abs(log_value - log_grid[0]) <= rcfg.bound_tol
                        or abs(log_value - log_grid[-1]) <= rcfg.bound_tol)
        else:
            at_bound = j in (0, n_grid - 1)
        lo, hi = bootstrap_interval(grid, tl, ts, rcfg, subject_seed(rcfg.seed, g.key))
        out[g.key] = ScalarFit(
            param=param_name, value=float(np.exp(log_value)), loss=loss, grid=grid, curve=curve,
            n_trials=len(g.trials), n_steps=int(ts.sum()), n_trials_without_input=g.n_without_input,
            n_trials_without_goal=g.n_without_goal, ci_low=lo, ci_high=hi, at_bound=bool(at_bound),
            trial_loss=tl, trial_steps=ts, trial_ids=tuple(str(getattr(t, "trial_id", "")) for t in g.trials),
            n_evaluations=n_ev,
        )
    if on_progress is not None:
        on_progress(state["done"], state["done"])
    return out


def fit_betas(
    trials_by_subject: Mapping[Hashable, Sequence[Any]],
    cfg: Any,
    rcfg: RationalityConfig | None = None,
    *,
    layouts: Any = None,
    on_progress: ProgressFn | None = None,
) -> dict[Hashable, BetaFit]:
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
    trials: Sequence[Any], cfg: Any, rcfg: RationalityConfig | None = None, *, layouts: Any = None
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
    trials_by_group: Mapping[Hashable, Sequence[Any]],
    values_by_group: Mapping[Hashable, Sequence[float]],
    cfg: Any,
    *,
    method: str = "rbii2",
    param_name: str = "beta",
    rcfg: RationalityConfig | None = None,
    layouts: Any = None,
) -> dict[Hashable, np.ndarray]:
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
    groups = _split_groups(trials_by_group, _deadband(cfg))
    all_trials = [tr for g in groups for tr in g.trials]
    evaluator = RowEvaluator(all_trials, method, param_name, cfg, layouts, rcfg.max_batch)
    rows: list[np.ndarray] = []
    vals: list[np.ndarray] = []
    spans = []
    start = pos = 0
    for g in groups:
        values = np.asarray([float(v) for v in values_by_group[g.key]])
        m = len(g.trials)
        spans.append((pos, m, values.size))
        pos += m * values.size
        rows.append(np.tile(np.arange(start, start + m), values.size))
        vals.append(np.repeat(np.where(np.isfinite(values), values, 1.0), m))  # NaN values: scored as NaN
        start += m
    s, c = evaluator(np.concatenate(rows), np.concatenate(vals)) if rows else (np.zeros(0), np.zeros(0))
    out: dict[Hashable, np.ndarray] = {}
    for g, (a, m, k) in zip(groups, spans, strict=True):
        if m == 0:
            out[g.key] = np.full(k, np.nan)
            continue
        ss = s[a:a + m * k].reshape(k, m)
        cc = c[a:a + m * k].reshape(k, m)
        values = np.asarray([float(v) for v in values_by_group[g.key]])
        out[g.key] = np.where(np.isfinite(values), _mean_loss(ss, cc, rcfg.average, axis=1), np.nan)
    return out


def leave_one_out_reference(
    values: Mapping[Hashable, float], how: Literal["mean", "geometric_mean", "median"] = "mean"
) -> dict[Hashable, float]:
    """¬β* of each subject: the mean (or geometric mean, median) of the *other* subjects' β*.

    Args:
        values: β* per subject (NaN entries are ignored).
        how: the summary of the others' values.

    Returns:
        Per subject, the summary of the others (NaN when no other subject has a finite value).
    """
    keys = list(values)
    arr = np.array([values[k] for k in keys], dtype=float)
    out: dict[Hashable, float] = {}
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


def paired_test(own: np.ndarray, other: np.ndarray) -> PairedTest:
    """Paired tests that the held-out log-loss is lower with own β* than with ¬β* (one-sided).

    Validated against `scipy.stats.ttest_rel` / `scipy.stats.wilcoxon` (they compute it).

    Args:
        own: per-subject held-out loss with the subject's own β*.
        other: per-subject held-out loss with ¬β*.

    Returns:
        The `PairedTest` (NaN statistics with fewer than two subjects).

    Raises:
        StatsError: arrays of different lengths.
    """
    own, other = np.asarray(own, dtype=float), np.asarray(other, dtype=float)
    if own.shape != other.shape:
        raise StatsError("own and other losses must have the same length")
    keep = np.isfinite(own) & np.isfinite(other)
    own, other = own[keep], other[keep]
    n = int(own.size)
    diff = other - own
    nan = float("nan")
    if n < 2:
        return PairedTest(n, float(diff.mean()) if n else nan, nan, nan, nan, nan, int((diff > 0).sum()))
    if np.all(diff == diff[0]) and diff[0] == 0:
        t, tp = nan, nan
    else:
        tt = sps.ttest_rel(own, other, alternative="less")
        t, tp = float(tt.statistic), float(tt.pvalue)
    if np.all(diff == 0):
        w, wp = nan, nan
    else:
        wt = sps.wilcoxon(own, other, alternative="less")
        w, wp = float(wt.statistic), float(wt.pvalue)
    return PairedTest(n, float(diff.mean()), t, tp, w, wp, int((diff > 0).sum()))
