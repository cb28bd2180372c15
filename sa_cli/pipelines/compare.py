"""`sa infer compare RUN --against logged` and `sa infer evaluate RUN`: tables from a replay's run directory.

compare: per trial and method, the mean absolute difference in p(goal) to the reference method (over
every step and goal of the trial: mean over steps of the mean over goals), its maximum, and the share of
steps whose arg max (g*, lowest index on ties) agrees. Methods whose output is not a probability (Amnesic)
are left out and listed. Writes ``compare_trials.csv``, ``compare_summary.csv`` and ``manifest.json``
into ``RUN/compare`` (or ``--out``).

evaluate: the metrics of `sa_cli.stats.intent_eval` (accuracy with ties counted wrong, mean and median
p(true goal), folds grouped by participant) into ``RUN/evaluate`` (or ``--out``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from sa_cli.algorithms.inference import METHODS
from sa_cli.errors import ConfigError, SchemaError
from sa_cli.outputs import check_writable, read_table, write_manifest, write_table
from sa_cli.stats.intent_eval import evaluate


@dataclass
class CompareResult:
    """What `compare_run` wrote."""

    out: Path
    against: str
    per_trial: pd.DataFrame
    summary: pd.DataFrame
    skipped: list[str] = field(default_factory=list)


@dataclass
class EvaluateResult:
    """What `evaluate_run` wrote."""

    out: Path
    per_trial: pd.DataFrame
    per_fold: pd.DataFrame
    summary: pd.DataFrame


def _read(run: Path, name: str) -> pd.DataFrame:
    path = run / name
    if not path.is_file():
        raise SchemaError(f"not a replay run directory (no {name}; write one with sa infer replay)", run)
    return read_table(path, what=name)


def _probabilistic(method: str) -> bool:
    m = METHODS.get(method)
    return True if m is None else bool(m.probabilistic)


def compare_tables(
    beliefs: pd.DataFrame, predictions: pd.DataFrame, against: str = "logged"
) -> tuple[pd.DataFrame, pd.DataFrame, list[str]]:
    """Per-trial and per-method comparison of every method with `against` (module docstring).

    Returns:
        (per_trial, summary, skipped methods).

    Raises:
        ConfigError: the reference method is not in the tables, or nothing to compare with it.
    """
    methods = list(dict.fromkeys(beliefs["method"].astype(str)))
    if against not in methods:
        raise ConfigError(
            f"the run has no beliefs of method {against!r} (methods: {', '.join(methods)}; "
            f"replay with --methods ...,{against})")
    skipped = [m for m in methods if m != against and not _probabilistic(m)]
    others = [m for m in methods if m != against and m not in skipped]
    if not others:
        raise ConfigError(f"no probabilistic method besides {against!r} to compare")
    key = ["trial_id", "step", "goal"]
    ref = beliefs[beliefs["method"] == against][key + ["p"]].rename(columns={"p": "p_ref"})
    ref_pred = predictions[predictions["method"] == against][["trial_id", "step", "pred_goal"]].rename(
        columns={"pred_goal": "pred_ref"})
    rows = []
    for m in others:
        b = beliefs[beliefs["method"] == m][key + ["p"]].merge(ref, on=key, how="inner", validate="one_to_one")
        b["abs_diff"] = (b["p"] - b["p_ref"]).abs()
        per_step = b.groupby(["trial_id", "step"], sort=False)["abs_diff"].mean()
        pr = predictions[predictions["method"] == m][["trial_id", "step", "pred_goal"]].merge(
            ref_pred, on=["trial_id", "step"], how="inner", validate="one_to_one")
        pr["agree"] = pr["pred_goal"].to_numpy() == pr["pred_ref"].to_numpy()
        agree = pr.groupby("trial_id", sort=False)["agree"].mean()
        by_trial = per_step.groupby(level="trial_id", sort=False).agg(["mean", "size"])
        worst = b.groupby("trial_id", sort=False)["abs_diff"].max()
        for tid, r in by_trial.iterrows():
            rows.append({
                "trial_id": tid, "method": m, "against": against, "n_steps": int(r["size"]),
                "mean_abs_diff": float(r["mean"]), "max_abs_diff": float(worst[tid]),
                "argmax_agreement": float(agree[tid]) if tid in agree.index else float("nan"),
            })
    per_trial = pd.DataFrame(rows).sort_values(["method", "trial_id"], kind="stable").reset_index(drop=True)
    summary = pd.DataFrame([
        {"method": m, "against": against, "n_trials": int(len(g)), "n_steps": int(g["n_steps"].sum()),
         "mean_abs_diff": float(g["mean_abs_diff"].mean()), "max_abs_diff": float(g["max_abs_diff"].max()),
         "argmax_agreement": float(g["argmax_agreement"].mean()),
         "trials_full_agreement": int(np.count_nonzero(g["argmax_agreement"] == 1.0))}
        for m, g in per_trial.groupby("method", sort=False)
    ])
    return per_trial, summary, skipped


def _out_dir(run: Path, out: str | Path | None, default: str, force: bool) -> Path:
    path = Path(out) if out is not None else run / default
    check_writable(path, force)
    path.mkdir(parents=True, exist_ok=True)
    return path


def compare_run(
    run: str | Path, against: str = "logged", out: str | Path | None = None, force: bool = False
) -> CompareResult:
    """Compare every method of a replay run with `against` and write the tables (module docstring).

    Raises:
        SchemaError: `run` is not a replay run directory.
        ConfigError: `against` is not in the run.
        OutputExistsError: the output folder exists and not `force`.
    """
    run = Path(run)
    beliefs, predictions = _read(run, "beliefs.parquet"), _read(run, "predictions.parquet")
    per_trial, summary, skipped = compare_tables(beliefs, predictions, against)
    dest = _out_dir(run, out, "compare", force)
    write_table(per_trial, dest / "compare_trials.csv", force=True)
    write_table(summary, dest / "compare_summary.csv", force=True)
    write_manifest(dest, [run / "beliefs.parquet", run / "predictions.parquet"], {"against": against},
                   extra={"skipped_methods": skipped})
    return CompareResult(dest, against, per_trial, summary, skipped)


def evaluate_run(
    run: str | Path, folds: int | None = None, out: str | Path | None = None, force: bool = False
) -> EvaluateResult:
    """HARMONIC-style metrics of every method of a replay run (`sa_cli.stats.intent_eval`), written to
    ``evaluate_trials.csv``, ``evaluate_folds.csv``, ``evaluate_summary.csv`` and ``manifest.json``.

    Raises:
        SchemaError: `run` is not a replay run directory.
        StatsError: no step with a known true goal.
        ConfigError: bad fold count or fewer than two participants.
        OutputExistsError: the output folder exists and not `force`.
    """
    run = Path(run)
    beliefs, predictions = _read(run, "beliefs.parquet"), _read(run, "predictions.parquet")
    trials = _read(run, "trials.parquet")
    prob = {m: _probabilistic(m) for m in beliefs["method"].astype(str).unique()}
    per_trial, per_fold, summary = evaluate(beliefs, predictions, trials, folds, prob)
    dest = _out_dir(run, out, "evaluate", force)
    write_table(per_trial, dest / "evaluate_trials.csv", force=True)
    write_table(per_fold, dest / "evaluate_folds.csv", force=True)
    write_table(summary, dest / "evaluate_summary.csv", force=True)
    write_manifest(dest, [run / n for n in ("beliefs.parquet", "predictions.parquet", "trials.parquet")],
                   {"folds": folds if folds is not None else "leave-one-participant-out"})
    return EvaluateResult(dest, per_trial, per_fold, summary)
