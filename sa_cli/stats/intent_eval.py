"""Goal-prediction metrics as HARMONIC's users report them (docs/harmonic.md), beside sa's own (§6.6).

Per step with a known true goal g_true and a method's probabilities p (or scores) over the goals:

- **accuracy, ties counted wrong**: the step is correct iff p(g_true) > p(g) for every other goal g (a
  tie for the top, e.g. the uniform prior, is wrong; sa's g* breaks ties toward the lowest index instead);
- **p(true goal)**: its mean and its median over steps (not defined for the Amnesic scores: NaN).

Pooling (choice): a fold's numbers pool every step of its trials (each step one sample, as the HARMONIC
papers count time steps); `per_trial` also gives each trial's own. **Cross-validation folds are grouped by
participant** (`participant_folds`): no participant's trials are in two folds; the summary reports the
mean and the sample standard deviation over folds.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pandas as pd

from sa_cli.data import BoolArray, FloatArray, IntArray
from sa_cli.errors import ConfigError, StatsError


def correct_ties_wrong(p: FloatArray, true_goal: IntArray, goal_mask: BoolArray | None = None) -> BoolArray:
    """Per step: p(true) strictly above every other valid goal's p (a tie for the top is wrong).

    Args:
        p: (N, G) probabilities or scores.
        true_goal: (N,) int; -1 (unknown) gives False.
        goal_mask: (N, G) valid goals (default: all).

    Returns:
        (N,) bool.
    """
    pv = np.asarray(p, np.float64)
    tg = np.asarray(true_goal, np.int64)
    mask = np.ones(pv.shape, bool) if goal_mask is None else np.asarray(goal_mask, bool)
    rows = np.arange(pv.shape[0])
    known = tg >= 0
    p_true = pv[rows, np.maximum(tg, 0)]
    others = np.where(mask, pv, -np.inf)
    others[rows, np.maximum(tg, 0)] = -np.inf
    top: BoolArray = known & (p_true > others.max(axis=1, initial=-np.inf))
    return top


def participant_folds(subjects: Sequence[str], k: int | None = None) -> list[tuple[list[str], list[str]]]:
    """Cross-validation folds grouped by participant: (train participants, test participants) per fold.

    Participants are sorted and dealt round-robin into `k` folds (fold i tests participants i, i + k, ...);
    `k` None, or at least the number of participants, is leave-one-participant-out.

    Raises:
        ConfigError: k < 2, or fewer than two participants.
    """
    uniq = sorted({str(s) for s in subjects})
    if len(uniq) < 2:
        raise ConfigError(f"cross-validation needs at least two participants, got {len(uniq)}")
    if k is not None and k < 2:
        raise ConfigError(f"folds must be >= 2, got {k}")
    k = len(uniq) if k is None or k >= len(uniq) else k
    out = []
    for i in range(k):
        test = uniq[i::k]
        out.append(([s for s in uniq if s not in test], test))
    return out


def step_table(beliefs: pd.DataFrame, predictions: pd.DataFrame) -> pd.DataFrame:
    """One row per (trial_id, method, step) with a known true goal: p_true and correct (ties wrong).

    Args:
        beliefs: the run's ``beliefs.parquet`` (trial_id, method, step, goal, p).
        predictions: the run's ``predictions.parquet`` (trial_id, method, step, true_goal).

    Raises:
        StatsError: missing columns.
    """
    for name, df, cols in (("beliefs", beliefs, {"trial_id", "method", "step", "goal", "p"}),
                           ("predictions", predictions, {"trial_id", "method", "step", "true_goal"})):
        if cols - set(df.columns):
            raise StatsError(f"{name} table lacks column(s) {', '.join(sorted(cols - set(df.columns)))}")
    key = ["trial_id", "method", "step"]
    wide = beliefs.set_index([*key, "goal"])["p"].unstack("goal").sort_index()
    steps = predictions[key + ["true_goal"]].set_index(key).reindex(wide.index)
    p = wide.to_numpy(float)
    mask = ~np.isnan(p)
    tg = steps["true_goal"].fillna(-1).to_numpy(np.int64)
    rows = np.arange(p.shape[0])
    p_true = np.where(tg >= 0, p[rows, np.clip(tg, 0, p.shape[1] - 1)], np.nan)
    out = wide.index.to_frame(index=False)
    out["true_goal"] = tg
    out["p_true"] = p_true
    out["correct"] = correct_ties_wrong(np.where(mask, p, -np.inf), tg, mask)
    return out[out["true_goal"] >= 0].reset_index(drop=True)


def _scores(df: pd.DataFrame, probabilistic: bool) -> dict[str, float]:
    return {
        "n_steps": int(len(df)),
        "accuracy": float(df["correct"].mean()) if len(df) else float("nan"),
        "mean_p_true": float(df["p_true"].mean()) if probabilistic and len(df) else float("nan"),
        "median_p_true": float(df["p_true"].median()) if probabilistic and len(df) else float("nan"),
    }


def evaluate(
    beliefs: pd.DataFrame,
    predictions: pd.DataFrame,
    trials: pd.DataFrame,
    folds: int | None = None,
    probabilistic: dict[str, bool] | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Per trial, per participant-grouped fold and overall: accuracy (ties wrong), mean and median p(true).

    Args:
        beliefs, predictions: the run's tables.
        trials: the run's ``trials.parquet`` (trial_id, subject).
        folds: number of folds (None: leave one participant out).
        probabilistic: method → whether its p are probabilities (default: all are).

    Returns:
        (per_trial, per_fold, summary) tables; summary has one row per method with the pooled scores and
        the mean and standard deviation of each score over the folds.

    Raises:
        StatsError: no step with a known true goal.
        ConfigError: fewer than two participants for the folds.
    """
    steps = step_table(beliefs, predictions)
    if steps.empty:
        raise StatsError("no step has a known true goal: nothing to evaluate")
    subj = trials.set_index("trial_id")["subject"].astype(str)
    steps["subject"] = steps["trial_id"].map(subj).fillna("")
    prob = dict(probabilistic or {})
    per_trial = pd.DataFrame([
        {"trial_id": tid, "subject": s, "method": m, **_scores(g, prob.get(str(m), True))}
        for (tid, s, m), g in steps.groupby(["trial_id", "subject", "method"], sort=True)
    ])
    fold_rows = []
    for i, (_, test) in enumerate(participant_folds(steps["subject"].unique(), folds)):
        part = steps[steps["subject"].isin(test)]
        for m, g in part.groupby("method", sort=True):
            fold_rows.append({"fold": i, "test_participants": ",".join(test), "method": m,
                              "n_trials": int(g["trial_id"].nunique()), **_scores(g, prob.get(str(m), True))})
    per_fold = pd.DataFrame(fold_rows)
    summary_rows = []
    for m, g in steps.groupby("method", sort=True):
        pooled = _scores(g, prob.get(str(m), True))
        f = per_fold[per_fold["method"] == m]
        row = {"method": m, "n_trials": int(g["trial_id"].nunique()), "n_folds": int(len(f)), **pooled}
        for col in ("accuracy", "mean_p_true", "median_p_true"):
            row[f"{col}_fold_mean"] = float(f[col].mean())
            row[f"{col}_fold_sd"] = float(f[col].std(ddof=1)) if len(f) > 1 else float("nan")
        summary_rows.append(row)
    return per_trial, per_fold, pd.DataFrame(summary_rows)
