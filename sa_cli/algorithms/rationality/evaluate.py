"""The loss of eq. 6.8–6.9 and its batched evaluation through the inference engine.

Everything the fit knows about the engine is here: `RowEvaluator` turns rows (trial, parameter value)
into summed log-losses and valid-step counts per row, using the optional entry points a method declares
(`FeatureMethod`, `LossMethod` in `sa_cli.algorithms.inference.base`); `mean_loss` averages them over
trials as eq. 6.9 does (or pools the steps).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from sa_cli.algorithms.inference import InferenceConfig, MethodParams, TrialBatch, get_method, run_method
from sa_cli.algorithms.inference.base import FeatureMethod, Features, LossMethod
from sa_cli.algorithms.interfaces import Layout
from sa_cli.algorithms.rationality.config import LOSS_CLIP, Average
from sa_cli.data import FloatArray, IntArray, Trial

InputsT = TypeVar("InputsT")


def has_input(trial: Trial, deadband: float) -> bool:
    """Whether any step's user command leaves the dead-band (‖u_h‖ > deadband)."""
    u = np.asarray(trial.u_h, dtype=float)
    return bool(u.size and np.any(np.linalg.norm(u, axis=1) > deadband))


def has_goal(trial: Trial) -> bool:
    """Whether any step has a known true goal."""
    return bool(np.any(np.asarray(trial.true_goal) >= 0))


def usable_trials(trials: Sequence[Trial], cfg: InferenceConfig) -> list[Trial]:
    """The trials that contribute to a fit: some user input beyond the dead-band and a known true goal."""
    deadband = cfg.rbii.deadband
    return [tr for tr in trials if has_input(tr, deadband) and has_goal(tr)]


def step_losses(
    probabilities: FloatArray, true_goal: IntArray, clip: float = LOSS_CLIP
) -> tuple[FloatArray, IntArray]:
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
    tg = np.asarray(true_goal, dtype=np.int64)
    t = min(p.shape[1], tg.shape[1])
    p, tg = p[:, :t], tg[:, :t]
    valid = tg >= 0
    p_true = np.take_along_axis(p, np.where(valid, tg, 0)[..., None], axis=2)[..., 0]
    p_true = np.where(np.isfinite(p_true), p_true, 0.0)
    loss = np.where(valid, -np.log(np.clip(p_true, clip, 1.0)), 0.0)
    return loss.sum(axis=1), valid.sum(axis=1).astype(np.int64)


def mean_loss(sums: FloatArray, counts: FloatArray | IntArray, average: Average | str, axis: int = 0) -> FloatArray:
    """Mean log-loss over trials (`axis`) from summed losses and step counts (eq. 6.9).

    ``"trials"``: the mean over trials of each trial's mean (eq. 6.9); ``"steps"``: every step pooled.
    """
    s = np.asarray(sums, dtype=float)
    c = np.asarray(counts, dtype=float)
    if average == "steps":
        out: FloatArray = s.sum(axis=axis) / c.sum(axis=axis)
    else:
        out = (s / c).mean(axis=axis)
    return out


_TIME_FIELDS = ("t", "x", "q", "u_h", "dof_mask", "valid", "true_goal")


def _trim(batch: TrialBatch, t_len: int) -> TrialBatch:
    """The batch cut to its first `t_len` steps (rows are sorted so the cut only drops padding)."""
    if t_len >= batch.n_steps_max:
        return batch
    return dataclasses.replace(batch, **{f: getattr(batch, f)[:, :t_len] for f in _TIME_FIELDS})


@dataclass(frozen=True, eq=False)
class _Prepared(Generic[InputsT]):
    """A `LossMethod` and the inputs it prepared once for the evaluator's trials."""

    method: LossMethod[InputsT]
    inputs: InputsT

    def losses(
        self, cfg: InferenceConfig, params: MethodParams, rows: IntArray, n_steps: int, clip: float
    ) -> tuple[FloatArray, IntArray]:
        return self.method.losses(self.inputs, cfg, params, rows, n_steps, clip)


def _prepare(
    method: LossMethod[InputsT], batch: TrialBatch, cfg: InferenceConfig, features: Features | None
) -> _Prepared[InputsT]:
    return _Prepared(method, method.prepare(batch, cfg, features))


class RowEvaluator:
    """Evaluates rows (trial, parameter value) through the batched engine, `max_batch` rows per call.

    The distinct trials are padded once into one `TrialBatch`; rows index it, so a trial's arrays are
    tiled, not rebuilt, for every candidate. When the method splits its work into parameter-free
    observation features and a filter (a `FeatureMethod`, as RBII is), the features are computed once per
    distinct trial and only the recursion runs per row; a method that is also a `LossMethod` (RBII:
    `rbii.rbii_filter` in its log-loss mode) accumulates the losses inside the recursion instead of
    returning (R, T, G) probabilities. Rows are sorted by trial length before chunking, so each chunk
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
        self, trials: Sequence[Trial], method: str, param_name: str, cfg: InferenceConfig,
        layouts: Mapping[str, Layout] | None = None, max_batch: int = 4096,
        extra_params: Mapping[str, float] | None = None, fast: bool = True,
    ) -> None:
        self.trials = list(trials)
        self.method, self.param_name, self.cfg = method, param_name, cfg
        self.max_batch = max_batch
        self.extra_params = {k: float(v) for k, v in (extra_params or {}).items()}
        self.lengths = np.array([tr.t.shape[0] for tr in self.trials], dtype=np.int64)
        self.calls = 0
        engine = get_method(method)
        self.batch = TrialBatch.from_trials(self.trials, layouts) if self.trials else None
        self._split: FeatureMethod | None = engine if isinstance(engine, FeatureMethod) else None
        self.features: Features | None = (
            self._split.features(self.batch, cfg) if self._split is not None and self.batch is not None else None
        )
        self._clip = float(cfg.logloss_clip)
        self._prepared: _Prepared[object] | None = None
        if fast and isinstance(engine, LossMethod) and self.batch is not None:
            self._prepared = _prepare(engine, self.batch, cfg, self.features)
        self.fast = self._prepared is not None

    def _chunk(self, idx: IntArray, values: FloatArray) -> tuple[FloatArray, IntArray]:
        t_len = int(self.lengths[idx].max())
        params = MethodParams.coerce({
            **{k: np.full(idx.size, v) for k, v in self.extra_params.items()},
            self.param_name: np.asarray(values, dtype=float),
        })
        self.calls += 1
        if self._prepared is not None:
            return self._prepared.losses(self.cfg, params, idx, t_len, self._clip)
        assert self.batch is not None  # rows index trials, so there is a batch
        batch = _trim(self.batch.take(idx), t_len)
        if self._split is not None:
            feats = None if self.features is None else (
                self.features[0][idx, :t_len], self.features[1][idx, :t_len])
            result = self._split.filter(batch, self.cfg, params, feats)
        else:
            result = run_method(self.method, batch, self.cfg, params)
        return step_losses(result.probs_or_scores, batch.true_goal, self._clip)

    def __call__(
        self, rows: IntArray, values: FloatArray, on_chunk: Callable[[int], None] | None = None
    ) -> tuple[FloatArray, IntArray]:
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
