"""Study metrics from a run directory (DESIGN §4, dissertation §6.6): tidy tables, one row per unit.

Reads ``RUN/trials.parquet`` and ``RUN/predictions.parquet`` (written by ``sa infer replay``) and
computes

* :func:`trial_metrics` — one row per trial × method: shares of steps that are correct & confident,
  uncertain and incorrect & confident (confidence threshold C = 0.3, eq. 6.6), mean log-loss
  (eq. 6.16; **NaN for Amnesic**, whose scores are not probabilities — ``probabilistic`` is False),
  time to stable correct prediction, and the trial's completion time, mode switches, path length and
  time assisted (recorded α > 0) together with the replayed method's time with α > 0;
* :func:`binned_metrics` — one row per trial × method × fraction-observed bin (10 bins of
  ``frac = t / duration``; the last bin includes frac = 1);
* :func:`subject_means` — one row per subject × method × condition (group, interface,
  change-of-intent), means over the **inference trials** (:func:`inference_mask`: the stages of
  ``[stats] inference_stages``, by default stage-one teleoperation as in §6.6.3.1, never the β-training
  trials), ready for :func:`sa_cli.stats.anova.rm_anova`;
* :func:`assistance_means` — one row per subject × assistance (teleop / rbii1 / rbii2) of completion
  time and mode switches (Fig 6.10);

both thin wrappers over :func:`sa_cli.stats.cells.aggregate_by`, the one home of the subject × cell
aggregation (also under the study analysis's :func:`sa_cli.study.analysis.aggregate_cells`).

It is also the one home of every per-trial metric definition, used by ``sa infer replay``, the
simulator, ``sa robot counterfactual`` and the statistics alike: :func:`step_labels` (correct &
confident, uncertain, incorrect & confident; threshold :data:`CONFIDENCE_THRESHOLD`),
:func:`is_probabilistic`, :func:`completion_time`, :func:`mode_switches` and :func:`path_length`.

Change-of-intent trials are scored against the piecewise true goal stored per step in
``predictions.true_goal``; steps with an unknown true goal (−1) are left out of the shares.
Every column is documented in docs/outputs.md.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
import pandas as pd

from sa_cli.data import CONFIDENCE_THRESHOLD, BoolArray, FloatArray, IntArray, StrArray, Trial, TrialEvent
from sa_cli.outputs import read_table
from sa_cli.stats.cells import aggregate_by

#: Number of fraction-observed bins (choice).
N_BINS = 10

TRIAL_KEYS = ["trial_id", "study", "subject", "group", "interface", "task", "trial", "stage", "assistance",
              "change_of_intent"]
PREDICTION_COLUMNS = ["trial_id", "method", "step", "t", "frac", "true_goal", "pred_goal", "confidence",
                      "alpha", "p_true", "logloss"]
TRIAL_COLUMNS = [*TRIAL_KEYS, "n_steps", "duration_s", "completion_time_s", "mode_switches", "path_length_m",
                 "time_assisted_s"]
SHARE_COLUMNS = ["pct_correct_confident", "pct_uncertain", "pct_incorrect_confident"]
METRIC_COLUMNS = [*SHARE_COLUMNS, "mean_logloss", "time_to_stable_correct_s", "replay_time_alpha_s",
                  "completion_time_s", "mode_switches", "path_length_m", "time_assisted_s"]
#: Stage of the trials β* is fitted on (`RationalityConfig.stage`); never part of the inference statistics.
BETA_STAGE = "training"


# ----------------------------------------------------------------------------------------------
# metric definitions (one each; used by replay, the simulator, the counterfactual and the statistics)


def is_probabilistic(method: str, logloss: pd.Series | FloatArray | None = None,
                     flags: Mapping[str, bool] | None = None) -> bool:
    """Whether a method's output is a probability over goals (log-loss defined).

    Args:
        method: method name.
        logloss: the method's log-loss values, consulted for a method not in ``flags`` (a run from another
            tool): probabilistic when any value is finite (`sa infer replay` writes NaN for the others).
        flags: method → its ``probabilistic`` flag, from the caller (the registry of
            `sa_cli.algorithms.inference`: ``{name: m.probabilistic for name, m in METHODS.items()}``).

    Returns:
        ``flags[method]``, else whether ``logloss`` has a finite value.
    """
    if flags is not None and method in flags:
        return bool(flags[method])
    return logloss is not None and bool(np.isfinite(np.asarray(logloss, dtype=float)).any())


def step_labels(true_goal: IntArray, pred_goal: IntArray, confidence: FloatArray,
                threshold: float = CONFIDENCE_THRESHOLD) -> dict[str, BoolArray]:
    """The per-step labels of §6.6 / Fig 6.5 (the one definition of "correct & confident").

    A step is *confident* when C > ``threshold``; *correct* when g* equals the (piecewise) true goal;
    steps with an unknown true goal (−1) carry no label.

    Args:
        true_goal: (N,) true goal index per step (−1 unknown).
        pred_goal: (N,) predicted goal g*.
        confidence: (N,) confidence C (eq. 6.6).
        threshold: confidence threshold.

    Returns:
        Boolean arrays ``known``, ``correct``, ``confident``, ``correct_confident``, ``uncertain``,
        ``incorrect_confident`` (the last three are mutually exclusive and cover the known steps).
    """
    tg = np.asarray(true_goal)
    known = tg >= 0
    correct = np.asarray(pred_goal) == tg
    confident = np.asarray(confidence, dtype=float) > threshold
    return {"known": known, "correct": correct, "confident": confident,
            "correct_confident": known & correct & confident, "uncertain": known & ~confident,
            "incorrect_confident": known & ~correct & confident}


def step_label_names(true_goal: IntArray, pred_goal: IntArray, confidence: FloatArray,
                     threshold: float = CONFIDENCE_THRESHOLD) -> StrArray:
    """:func:`step_labels` as one string per step: ``correct_confident``, ``uncertain``,
    ``incorrect_confident`` or ``unknown`` (true goal unknown)."""
    lab = step_labels(true_goal, pred_goal, confidence, threshold)
    names: StrArray = np.where(~lab["known"], "unknown", np.where(lab["uncertain"], "uncertain", np.where(
        lab["correct_confident"], "correct_confident", "incorrect_confident")))
    return names


class TrialLike(Protocol):
    """What the per-trial metrics read of a trial (`sa_cli.data.Trial` has it)."""

    @property
    def t(self) -> FloatArray: ...

    @property
    def events(self) -> Sequence[TrialEvent]: ...


def goal_reached_time(trial: TrialLike) -> float | None:
    """Seconds from the trial's first step to its first ``goal_reached`` event, or None without one."""
    reached = [float(e.t) for e in trial.events if e.kind == "goal_reached"]
    if not reached:
        return None
    t = np.asarray(trial.t)
    return min(reached) - (float(t[0]) if t.size else 0.0)


def completion_time(trial: TrialLike) -> float:
    """Completion time (s, §6.6): from the first step to the first ``goal_reached`` event, or the trial's
    duration (first to last step) when it never reports one."""
    reached = goal_reached_time(trial)
    if reached is not None:
        return reached
    t = np.asarray(trial.t)
    return float(t[-1] - t[0]) if t.size else 0.0


def mode_switches(mode: IntArray) -> int:
    """Number of mode changes between consecutive steps."""
    m = np.asarray(mode)
    return int(np.count_nonzero(np.diff(m))) if m.size > 1 else 0


def path_length(x: FloatArray) -> float:
    """Travelled end-effector path length (m): sum of the distances between consecutive positions."""
    xs = np.asarray(x, dtype=float)
    return float(np.linalg.norm(np.diff(xs, axis=0), axis=1).sum()) if len(xs) > 1 else 0.0


def inference_mask(stage: pd.Series, inference_stages: Sequence[str] = ("teleop",),
                   beta_stage: str = BETA_STAGE) -> pd.Series:
    """Which trials the inference statistics use (§6.6.3.1, Fig 6.6–6.8): stage in ``inference_stages``
    (default stage-one teleoperation, "without autonomy assistance") and never the β-training stage."""
    s = stage.astype(str)
    return s.isin([str(x) for x in inference_stages]) & (s != beta_stage)


def _read(path: Path, columns: Sequence[str]) -> pd.DataFrame:
    return read_table(path, what="Parquet table", missing="missing (is this a run directory of `sa infer replay`?)",
                      columns=columns)


def load_run(run_dir: str | Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Read the trial and prediction tables of a run directory.

    Args:
        run_dir: directory written by ``sa infer replay``.

    Returns:
        (trials, predictions).

    Raises:
        SchemaError: a table is missing, unreadable or lacks a required column.
    """
    run_dir = Path(run_dir)
    trials = _read(run_dir / "trials.parquet", TRIAL_COLUMNS)
    predictions = _read(run_dir / "predictions.parquet", PREDICTION_COLUMNS)
    trials = trials.copy()
    trials["change_of_intent"] = trials["change_of_intent"].astype(bool)
    trials["subject"] = trials["subject"].astype(str)
    return trials, predictions


def label_steps(predictions: pd.DataFrame, threshold: float = CONFIDENCE_THRESHOLD) -> pd.DataFrame:
    """Add boolean columns ``known``, ``correct``, ``confident`` and the three labels per step.

    Args:
        predictions: the prediction table.
        threshold: confidence above which a prediction counts as confident (C > threshold).

    Returns:
        A copy with the added columns of :func:`step_labels` (``is_correct_confident``, ``is_uncertain``,
        ``is_incorrect_confident`` for the three labels).
    """
    p = predictions.copy()
    lab = step_labels(p["true_goal"].to_numpy(), p["pred_goal"].to_numpy(), p["confidence"].to_numpy(float),
                      threshold)
    for name in ("known", "correct", "confident"):
        p[name] = lab[name]
    for name in ("correct_confident", "uncertain", "incorrect_confident"):
        p[f"is_{name}"] = lab[name]
    return p


def _shares(p: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    g = p.groupby(keys, observed=True, sort=True)
    known = g["known"].sum()
    out = pd.DataFrame({"n_steps": g.size(), "n_known": known})
    for name, col in [("pct_correct_confident", "is_correct_confident"), ("pct_uncertain", "is_uncertain"),
                      ("pct_incorrect_confident", "is_incorrect_confident")]:
        out[name] = 100.0 * g[col].sum() / known.where(known > 0)
    out["mean_logloss"] = g["logloss"].mean()
    return out


def _step_durations(p: pd.DataFrame) -> FloatArray:
    """Duration of each step: time to the next step of the same trial × method (last: the median)."""
    t = p["t"].to_numpy(float)
    nxt = p.groupby(["trial_id", "method"], observed=True, sort=False)["t"].shift(-1).to_numpy(float)
    dt = nxt - t
    fallback = np.nanmedian(dt) if np.isfinite(dt).any() else 0.0
    return np.where(np.isfinite(dt), dt, fallback)


def _time_to_stable_correct(p: pd.DataFrame) -> pd.Series:
    """First t after which g* equals the (piecewise) true goal until the end; NaN if the last step is wrong.

    ``p`` must be sorted by trial_id, method, step (groups contiguous).
    """
    keys = pd.MultiIndex.from_frame(p[["trial_id", "method"]])
    codes, uniques = pd.factorize(keys, sort=False)
    n = len(p)
    if n == 0:
        return pd.Series(dtype=float)
    starts = np.flatnonzero(np.r_[True, codes[1:] != codes[:-1]])
    ends = np.r_[starts[1:], n]
    ok = (p["correct"] & p["known"]).to_numpy()
    idx = np.arange(n)
    last_wrong = np.maximum.reduceat(np.where(~ok, idx, -1), starts)
    first = np.where(last_wrong >= starts, last_wrong + 1, starts)
    t = p["t"].to_numpy(float)
    value = np.where(ok[ends - 1], t[np.minimum(first, n - 1)], np.nan)
    index = pd.MultiIndex.from_tuples([uniques[codes[s]] for s in starts], names=["trial_id", "method"])
    return pd.Series(value, index=index)


def _probabilistic_column(table: pd.DataFrame, flags: Mapping[str, bool] | None) -> pd.Series:
    found = {m: is_probabilistic(str(m), part["mean_logloss"], flags)
             for m, part in table.groupby("method", observed=True)}
    return table["method"].map(found).astype(bool)


def trial_metrics(trials: pd.DataFrame, predictions: pd.DataFrame,
                  threshold: float = CONFIDENCE_THRESHOLD, inference_stages: Sequence[str] = ("teleop",),
                  beta_stage: str = BETA_STAGE, probabilistic: Mapping[str, bool] | None = None) -> pd.DataFrame:
    """One row per trial × method (columns in docs/outputs.md, ``metrics/trial_metrics``).

    Args:
        trials: ``trials.parquet``.
        predictions: ``predictions.parquet``.
        threshold: confidence threshold of the labels.
        inference_stages / beta_stage: which trials the inference statistics use (column ``inference``,
            :func:`inference_mask`).
        probabilistic: method → whether its output is a probability (:func:`is_probabilistic`); a method
            not named is probabilistic when its log-loss has a finite value.

    Returns:
        The trial keys, ``method``, ``probabilistic``, ``inference``, ``n_steps``, ``n_known`` and
        :data:`METRIC_COLUMNS`.
    """
    p = label_steps(predictions.sort_values(["trial_id", "method", "step"], kind="mergesort"), threshold)
    keys = ["trial_id", "method"]
    out = _shares(p, keys)
    out["time_to_stable_correct_s"] = _time_to_stable_correct(p)
    p["dt"] = _step_durations(p)
    assisted = p["alpha"].to_numpy(float) > 0
    out["replay_time_alpha_s"] = p.assign(w=np.where(assisted, p["dt"], 0.0)).groupby(
        keys, observed=True, sort=True)["w"].sum()
    out = out.reset_index()
    out["probabilistic"] = _probabilistic_column(out, probabilistic)
    out.loc[~out["probabilistic"], "mean_logloss"] = np.nan
    trial_cols = [c for c in TRIAL_COLUMNS if c not in ("n_steps",)]
    merged = trials[trial_cols].merge(out, on="trial_id", how="inner", validate="one_to_many")
    merged["inference"] = inference_mask(merged["stage"], inference_stages, beta_stage).to_numpy()
    cols = [*TRIAL_KEYS, "method", "probabilistic", "inference", "n_steps", "n_known", "duration_s",
            *METRIC_COLUMNS]
    return merged[cols].sort_values(["subject", "task", "trial", "trial_id", "method"], kind="mergesort",
                                    ignore_index=True)


def binned_metrics(trials: pd.DataFrame, predictions: pd.DataFrame, n_bins: int = N_BINS,
                   threshold: float = CONFIDENCE_THRESHOLD, inference_stages: Sequence[str] = ("teleop",),
                   beta_stage: str = BETA_STAGE, probabilistic: Mapping[str, bool] | None = None) -> pd.DataFrame:
    """One row per trial × method × fraction-observed bin (Fig 6.6, 6.7).

    Args:
        trials: ``trials.parquet``.
        predictions: ``predictions.parquet``.
        n_bins: number of equal bins of ``frac`` on [0, 1].
        threshold: confidence threshold of the labels.
        inference_stages / beta_stage: as in :func:`trial_metrics` (column ``inference``; the figures
            draw only those trials).
        probabilistic: as in :func:`trial_metrics`.

    Returns:
        Trial keys, ``method``, ``inference``, ``bin`` (0..n_bins−1), ``frac_low``, ``frac_high``,
        ``frac_mid``, ``n_steps``, ``n_known``, the three shares (%) and ``mean_logloss`` (NaN for Amnesic).
    """
    p = label_steps(predictions, threshold)
    frac = np.clip(p["frac"].to_numpy(float), 0.0, 1.0)
    p["bin"] = np.minimum((frac * n_bins).astype(int), n_bins - 1)
    out = _shares(p, ["trial_id", "method", "bin"]).reset_index()
    out["frac_low"] = out["bin"] / n_bins
    out["frac_high"] = (out["bin"] + 1) / n_bins
    out["frac_mid"] = (out["bin"] + 0.5) / n_bins
    out.loc[~_probabilistic_column(out, probabilistic), "mean_logloss"] = np.nan
    merged = trials[TRIAL_KEYS].merge(out, on="trial_id", how="inner")
    merged["inference"] = inference_mask(merged["stage"], inference_stages, beta_stage).to_numpy()
    cols = [*TRIAL_KEYS, "method", "inference", "bin", "frac_low", "frac_high", "frac_mid", "n_steps", "n_known",
            *SHARE_COLUMNS, "mean_logloss"]
    return merged[cols].sort_values(["subject", "trial_id", "method", "bin"], kind="mergesort", ignore_index=True)


def subject_means(
    trial_table: pd.DataFrame,
    inference_stages: Sequence[str] = ("teleop",),
    conditions: Sequence[str] = ("group", "interface", "change_of_intent"),
    beta_stage: str = BETA_STAGE,
) -> pd.DataFrame:
    """One row per subject × condition × method: means over the inference trials (the ANOVA's input).

    Args:
        trial_table: output of :func:`trial_metrics`.
        inference_stages: stages whose trials are scored (default stage-one teleoperation, §6.6.3.1);
            the β-training stage is always left out (β* was fitted on it: scoring it would be in-sample).
        conditions: the scenario columns kept.
        beta_stage: the stage β* is fitted on.

    Returns:
        ``subject``, the ``conditions``, ``method``, ``n_trials`` and the mean of every metric column
        (:func:`sa_cli.stats.cells.aggregate_by`, the one home of the cell aggregation, as the study analysis's
        ``aggregate_cells`` with the method within subject) on the inference trials, as
        ``metrics/subject_means`` of `sa stats summarize`.
    """
    t = trial_table[inference_mask(trial_table["stage"], inference_stages, beta_stage)]
    return aggregate_by(t, METRIC_COLUMNS, ["subject", *conditions, "method"])


HUMAN_COLUMNS = ["trial_id", "subject", "observer", "t", "frac", "true_goal", "answer", "correct", "unsure"]


def human_inference_table(trials: Sequence[Trial]) -> pd.DataFrame:
    """One row per `/sa/human_prediction` (observers guessing the goal, §6.5.1; Fig 6.5).

    Args:
        trials: `Trial` objects (those without human predictions contribute nothing).

    Returns:
        :data:`HUMAN_COLUMNS`: ``frac`` = t / duration, ``true_goal`` the name of the (piecewise) true
        goal at t, ``answer`` the observer's goal name ("" = not sure), ``correct`` and ``unsure``.
    """
    cols: dict[str, list[object]] = {c: [] for c in HUMAN_COLUMNS}
    for tr in trials:  # whole-array per trial: each prediction's step, true goal and fraction at once
        if not tr.human_predictions or tr.n_steps == 0:
            continue
        dur = tr.duration or 1.0
        t_hp = np.array([hp.t for hp in tr.human_predictions], dtype=float)
        k = np.clip(np.searchsorted(tr.t, t_hp, side="right") - 1, 0, tr.n_steps - 1)
        true_names = [tr.goal_names[g] if g >= 0 else "" for g in np.asarray(tr.true_goal)[k].tolist()]
        answers = [hp.goal for hp in tr.human_predictions]
        n = len(answers)
        cols["trial_id"] += [tr.trial_id] * n
        cols["subject"] += [tr.info.subject] * n
        cols["observer"] += [hp.observer for hp in tr.human_predictions]
        cols["t"] += [hp.t for hp in tr.human_predictions]
        cols["frac"] += np.clip((t_hp - tr.t[0]) / dur, 0, 1).tolist()
        cols["true_goal"] += true_names
        cols["answer"] += answers
        cols["correct"] += [bool(a) and a == g for a, g in zip(answers, true_names, strict=True)]
        cols["unsure"] += [not a for a in answers]
    if not cols["trial_id"]:
        return pd.DataFrame([], columns=HUMAN_COLUMNS)
    return pd.DataFrame(cols, columns=HUMAN_COLUMNS)


def assistance_label(stage: pd.Series, assistance: pd.Series) -> pd.Series:
    """Teleoperation or the online shared-autonomy method of a trial: ``teleop``, ``rbii1``, ``rbii2``, ...

    Args:
        stage: ``stage`` column.
        assistance: ``assistance`` column.

    Returns:
        Lower-case labels; teleop for stage ``teleop`` or assistance ``none``/``teleop``/empty.
    """
    a = assistance.fillna("").astype(str).str.lower().str.replace("-", "", regex=False)
    teleop = (stage.astype(str) == "teleop") | a.isin(["", "none", "teleop"])
    return a.where(~teleop, "teleop")


def assistance_means(trials: pd.DataFrame, exclude_stages: Sequence[str] = ("training",)) -> pd.DataFrame:
    """One row per subject × assistance: mean completion time, mode switches, path length (Fig 6.10).

    Args:
        trials: ``trials.parquet``.
        exclude_stages: stages left out.

    Returns:
        ``subject``, ``group``, ``interface``, ``assistance``, ``n_trials``, ``completion_time_s``,
        ``mode_switches``, ``path_length_m``, ``time_assisted_s``: :func:`sa_cli.stats.cells.aggregate_by`
        on the trials (subject, group, interface, assistance), as ``metrics/assistance_means`` of
        `sa stats summarize`.
    """
    t = trials[~trials["stage"].isin(list(exclude_stages))].copy()
    t["assistance"] = assistance_label(t["stage"], t["assistance"])
    cols = ["completion_time_s", "mode_switches", "path_length_m", "time_assisted_s"]
    return aggregate_by(t, cols, ["subject", "group", "interface", "assistance"])
