"""`sa infer replay`: read recordings, run every inference method in lock-step, write the run directory.

Run directory (DESIGN §8, CONTEXT "run directory"):
    manifest.json       inputs with SHA-256, effective config, versions, command line, failures
    trials.parquet      one row per trial (metadata, n_steps, duration, completion time, mode switches, ...)
    beliefs.parquet     trial_id, method, step, t, goal, goal_name, p (Amnesic: the score c(g))
    predictions.parquet trial_id, method, step, t, frac, true_goal, pred_goal, confidence, alpha, p_true,
                        logloss, label
    summary.json        per method: pct_correct_confident, pct_uncertain, pct_incorrect_confident,
                        mean_logloss, pct_final_correct, n_trials, n_steps
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from sa_cli.algorithms.blending import alpha as blend_alpha
from sa_cli.algorithms.inference import (
    InferenceConfig,
    MethodParams,
    MethodResult,
    TrialBatch,
    get_method,
    run_method,
)
from sa_cli.algorithms.inference.peers import confusion_table
from sa_cli.config import build_config
from sa_cli.config import replace as config_replace
from sa_cli.errors import ConfigError, PartialFailure, SchemaError
from sa_cli.outputs import (
    atomic_path,
    check_writable,
    incomplete_studies,
    read_table,
    run_directory,
    write_json,
    write_manifest,
    write_table,
)
from sa_cli.parallel import Progress
from sa_cli.pipelines.confusion import confusion_for, read_confusion
from sa_cli.replay import expand_paths, load_many
from sa_cli.replay.load import LoadOptions, maps_used
from sa_cli.replay.topics import TopicMap
from sa_cli.report.rundir import write_examples
from sa_cli.stats.metrics import (
    completion_time,
    human_inference_table,
    mode_switches,
    path_length,
    step_label_names,
    step_labels,
)

LABELS = ("correct_confident", "uncertain", "incorrect_confident")


class ReplayFailed(PartialFailure):
    """`--strict` was given and some recordings or trials could not be replayed (exit code 2)."""


@dataclass
class ReplayResult:
    """What `replay` wrote and found."""

    run_dir: Path
    summary: dict[str, dict[str, Any]]
    n_trials: int
    failures: list[tuple[str, str]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def load_inference_config(path: str | Path | None = None, overrides: Sequence[str] | None = None) -> InferenceConfig:
    """The effective `InferenceConfig`: defaults ← ``[inference]`` of `path` ← overrides.

    Raises:
        ConfigError: bad file, key or value.
    """
    return build_config(InferenceConfig, section="inference", path=path, overrides=list(overrides or []))


def true_goal_from_final(trial: Any) -> Any:
    """The trial with its unknown true-goal steps (-1) set to the goal nearest its final position.

    For foreign recordings without intent labels (``--true-goal final``): the goal a reach ends at is
    taken as the goal intended throughout (choice; wrong for change-of-intent trials, which `sa`
    recordings label explicitly).
    """
    if trial.n_steps == 0 or trial.n_goals == 0:
        return trial
    final = int(np.argmin(np.linalg.norm(trial.goals[:, :3] - trial.x[-1], axis=1)))
    tg = np.asarray(trial.true_goal)
    return trial.with_(true_goal=np.where(tg >= 0, tg, final))


def read_betas(path: str | Path) -> pd.DataFrame:
    """Read the `betas.csv` of `sa fit-beta` (needs columns subject, beta; interface optional).

    Raises:
        ConfigError: unreadable file or missing columns.
    """
    path = Path(path)
    df = read_table(path, error=ConfigError, what="betas table", missing="betas file not found", dtype={"subject": str})
    missing = {"subject", "beta"} - set(df.columns)
    if missing:
        raise ConfigError(f"betas table lacks column(s) {', '.join(sorted(missing))}", path)
    beta = pd.to_numeric(df["beta"], errors="coerce")
    bad = ~np.isfinite(beta.to_numpy(float)) | (beta.to_numpy(float) < 0)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise ConfigError(f"betas must be finite numbers >= 0 (row {row + 1}: beta {df['beta'].iloc[row]!r})", path)
    return df.assign(beta=beta.astype(float))


def betas_for(trials: Sequence[Any], table: pd.DataFrame | None, default: float) -> tuple[np.ndarray, list[str]]:
    """β per trial: the row of the trial's subject (and interface, when the table has that column).

    Returns:
        (B,) β and warnings for subjects not in the table (they get `default`).
    """
    out = np.full(len(trials), float(default))
    if table is None:
        return out, []
    missing: list[str] = []
    by_pair: dict[tuple[str, str], float] = {}
    by_subject: dict[str, list[float]] = {}
    for row in table.itertuples(index=False):
        subj = str(row.subject)
        by_subject.setdefault(subj, []).append(float(row.beta))
        if "interface" in table.columns:
            by_pair[(subj, str(row.interface))] = float(row.beta)
    for i, tr in enumerate(trials):
        subj, iface = str(tr.info.subject), str(tr.info.interface)
        if (subj, iface) in by_pair:
            out[i] = by_pair[(subj, iface)]
        elif subj in by_subject and len(by_subject[subj]) == 1:
            out[i] = by_subject[subj][0]
        elif subj not in missing:
            missing.append(subj)
    warns = [f"no β for subject {s!r} in the betas table: using the default β = {default:g}" for s in missing]
    return out, warns


def trial_rows(trials: Sequence[Any], betas: np.ndarray, rate: float) -> pd.DataFrame:
    """The `trials.parquet` table: one row per trial (metadata and per-trial descriptors, CONTEXT columns).

    Args:
        trials: the replayed trials; betas: (B,) β used by rbii2 per trial; rate: analysis rate (Hz), for
            the duration of the last step when summing the time with α > 0.
    """
    rows = []
    for tr, beta in zip(trials, betas, strict=True):
        t = np.asarray(tr.t)
        duration = float(t[-1] - t[0]) if t.size else 0.0
        if tr.alpha is not None and t.size:
            dt = np.diff(t, append=t[-1] + 1.0 / rate)
            assisted = float(np.sum(dt[np.asarray(tr.alpha) > 0]))
        else:
            assisted = float("nan")
        info = tr.info
        rows.append({
            "trial_id": tr.trial_id, "source": tr.source, "study": info.study, "subject": info.subject,
            "group": info.group, "interface": info.interface, "task": info.task, "trial": int(info.trial),
            "stage": info.stage, "assistance": info.assistance, "change_of_intent": bool(info.change_of_intent),
            "n_goals": int(tr.goals.shape[0]), "goal_names": json.dumps(list(tr.goal_names)),
            "n_steps": int(t.size), "duration_s": duration,
            "completion_time_s": completion_time(tr), "mode_switches": mode_switches(tr.mode),
            "path_length_m": path_length(tr.x),
            "time_assisted_s": assisted, "beta": float(beta),
        })
    return pd.DataFrame(rows)


_LABEL_NAMES = ("unknown", "uncertain", "correct_confident", "incorrect_confident")


def method_tables(
    name: str, res: MethodResult, batch: TrialBatch, trials: Sequence[Any], cfg: InferenceConfig
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The beliefs and predictions rows of one method (long, tidy)."""
    rows = _table_rows(batch)
    return _tables([name], [_method_columns(res, rows, cfg)], rows, batch, trials)


def _table_rows(batch: TrialBatch) -> dict[str, np.ndarray]:
    """The (trial, step) rows of the predictions and the (trial, step, goal) rows of the beliefs of `batch`."""
    b_idx, k_idx = np.nonzero(batch.valid)
    t = batch.t[b_idx, k_idx]
    duration = batch.t[np.arange(batch.n_trials), np.maximum(batch.n_steps - 1, 0)][b_idx]
    bb, kk, gg = np.nonzero(batch.valid[:, :, None] & batch.goal_mask[:, None, :])
    frac = np.where(duration > 0, t / np.where(duration > 0, duration, 1.0), 1.0)
    return {"b": b_idx, "k": k_idx, "t": t, "frac": frac,
            "true_goal": batch.true_goal[b_idx, k_idx], "bb": bb, "kk": kk, "gg": gg}


def _method_columns(res: MethodResult, rows: dict[str, np.ndarray], cfg: InferenceConfig) -> dict[str, np.ndarray]:
    """One method's columns of the predictions (``label`` as a code into `_LABEL_NAMES`) and beliefs (``p``)."""
    b_idx, k_idx, true_goal = rows["b"], rows["k"], rows["true_goal"]
    pred = res.predicted_goal[b_idx, k_idx]
    conf = res.confidence[b_idx, k_idx]
    if res.probabilistic:
        p_all = res.probs_or_scores[b_idx, k_idx]
        p_true = np.where(true_goal >= 0, p_all[np.arange(b_idx.size), np.maximum(true_goal, 0)], np.nan)
        logloss = -np.log(np.clip(p_true, cfg.logloss_clip, 1.0))
    else:
        p_true = np.full(b_idx.size, np.nan)
        logloss = np.full(b_idx.size, np.nan)
    label = _label_codes(true_goal, pred, conf, cfg.confidence_threshold)
    return {"pred_goal": pred.astype(np.int64), "confidence": conf, "alpha": blend_alpha(conf, cfg.blend),
            "p_true": p_true, "logloss": logloss, "label": label,
            "p": res.probs_or_scores[rows["bb"], rows["kk"], rows["gg"]]}


def _label_codes(true_goal: np.ndarray, pred: np.ndarray, conf: np.ndarray, threshold: float) -> np.ndarray:
    """`step_label_names` of every step as an index into `_LABEL_NAMES`, without a string per step.

    A step's label depends only on its class (known, correct, confident) of `step_labels`; the names of the
    eight classes are `step_label_names` of eight probe steps of those classes, so the definition stays there.
    """
    lab = step_labels(true_goal, pred, conf, threshold)
    cls = lab["known"] * 4 + lab["correct"] * 2 + lab["confident"]
    c = np.arange(8)
    tg = np.where(c >= 4, 0, -1)  # known: true goal 0; correct: predicted = true goal; confident: C = +inf
    names = step_label_names(tg, np.where(c // 2 % 2 == 1, tg, tg + 1), np.where(c % 2 == 1, np.inf, -np.inf),
                             threshold)
    return np.array([_LABEL_NAMES.index(str(n)) for n in names])[cls]


def _tables(
    names: Sequence[str], columns: Sequence[dict[str, np.ndarray]], rows: dict[str, np.ndarray], batch: TrialBatch,
    trials: Sequence[Any],
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The beliefs and predictions tables of the methods `names` (their `_method_columns`) as DataFrames."""
    beliefs, predictions = _arrow_tables(names, columns, rows, batch, trials)
    return beliefs.to_pandas(), predictions.to_pandas()


def _arrow_tables(
    names: Sequence[str], columns: Sequence[dict[str, np.ndarray]], rows: dict[str, np.ndarray], batch: TrialBatch,
    trials: Sequence[Any],
) -> tuple[pa.Table, pa.Table]:
    """The beliefs and predictions tables of the methods `names`, one method after the other (the rows of
    ``pd.concat`` of one table per method), as Arrow tables of one chunk per method: a column the methods
    share (trial_id, step, t, ...) is the same array in every chunk, each string column taken once from its
    distinct values. They are the tables ``pa.Table.from_pandas`` makes of those DataFrames (`_pandas_schema`),
    so `write_arrow` writes the bytes ``DataFrame.to_parquet`` writes."""
    m = len(names)
    ids = pa.array([str(tr.trial_id) for tr in trials], pa.large_string())
    b_idx, k_idx, bb, kk, gg = rows["b"], rows["k"], rows["bb"], rows["kk"], rows["gg"]

    def shared(values: np.ndarray | pa.Array) -> list[pa.Array]:
        arr = values if isinstance(values, pa.Array) else pa.array(values, from_pandas=True)
        return [arr] * m

    def own(key: str) -> list[pa.Array]:
        return [pa.array(c[key], from_pandas=True) for c in columns]

    def method(n: int) -> list[pa.Array]:
        return [pa.repeat(pa.scalar(str(name), pa.large_string()), n) for name in names]

    labels = pa.array(list(_LABEL_NAMES), pa.large_string())
    predictions = _pandas_schema({
        "trial_id": shared(ids.take(b_idx)), "method": method(b_idx.size), "step": shared(k_idx.astype(np.int64)),
        "t": shared(rows["t"]), "frac": shared(rows["frac"]), "true_goal": shared(rows["true_goal"].astype(np.int64)),
        "pred_goal": own("pred_goal"), "confidence": own("confidence"), "alpha": own("alpha"),
        "p_true": own("p_true"), "logloss": own("logloss"), "label": [labels.take(c["label"]) for c in columns],
    })
    n_g = max(batch.n_goals_max, 1)
    goal_names = [""] * (batch.n_trials * n_g)
    for i, tr in enumerate(trials):
        goal_names[i * n_g: i * n_g + len(tr.goal_names)] = [str(g) for g in tr.goal_names]
    beliefs = _pandas_schema({
        "trial_id": shared(ids.take(bb)), "method": method(bb.size), "step": shared(kk.astype(np.int64)),
        "t": shared(batch.t[bb, kk]), "goal": shared(gg.astype(np.int64)),
        "goal_name": shared(pa.array(goal_names, pa.large_string()).take(bb * n_g + gg)), "p": own("p"),
    })
    return beliefs, predictions


def _pandas_schema(columns: dict[str, list[pa.Array]]) -> pa.Table:
    """The table of the chunks `columns` with the schema metadata ``pa.Table.from_pandas`` gives its DataFrame
    (it describes columns and dtypes, not rows: an empty slice gives the same). Float columns are made with
    ``from_pandas=True``, so NaN is null, as pandas' missing value is."""
    table = pa.table({k: pa.chunked_array(v) for k, v in columns.items()})
    meta = pa.Table.from_pandas(table.slice(0, 0).to_pandas(), preserve_index=False).schema.metadata
    return table.replace_schema_metadata(meta)


def write_arrow(table: pa.Table, path: Path, force: bool = False) -> Path:
    """Atomically write an Arrow table as Parquet, as `write_table` writes a DataFrame (same options)."""
    with atomic_path(path, force) as tmp:
        pq.write_table(table, tmp, compression="snappy")
    return path


def summarize(predictions: pd.DataFrame) -> dict[str, dict[str, Any]]:
    """Per method: percentages of steps per label and log-loss, each a mean over trials (equal weight)."""
    method, names = pd.factorize(predictions["method"].to_numpy(), sort=False)  # methods in order of appearance
    trial = pd.factorize(predictions["trial_id"].to_numpy(), sort=True)[0]  # codes in trial_id order
    label = pd.Categorical(predictions["label"].to_numpy(), categories=list(_LABEL_NAMES)).codes
    return _summary(
        [str(n) for n in names], method, trial, predictions["true_goal"].to_numpy(), label,
        predictions["logloss"].to_numpy(float), predictions["step"].to_numpy(), predictions["pred_goal"].to_numpy(),
    )


def _summary(
    names: Sequence[str], method: np.ndarray, trial: np.ndarray, true_goal: np.ndarray, label: np.ndarray,
    logloss: np.ndarray, step: np.ndarray, pred_goal: np.ndarray,
) -> dict[str, dict[str, Any]]:
    """`summarize` of prediction rows given as codes: `method` into `names`; `trial` ordered as the trial ids
    sort; `label` into `_LABEL_NAMES`. Whole-array aggregations, no per-group Python: a trial's label shares
    are exact ratios of counts; its mean log-loss is pandas' (compensated) group mean, over its rows in order."""
    out: dict[str, dict[str, Any]] = {}
    for m, name in enumerate(names):
        rows = np.flatnonzero(method == m)
        n_rows = rows.size
        rows = rows[trial[rows] >= 0]  # a missing trial_id (code -1) belongs to no trial, as in a groupby
        known = rows[true_goal[rows] >= 0]
        key = trial[known]
        n_per = np.bincount(key)
        present = np.flatnonzero(n_per)  # the trials with a known true goal, in trial_id order
        shares = {}
        for lab in LABELS:
            hits = np.bincount(key, weights=label[known] == _LABEL_NAMES.index(lab), minlength=n_per.size)
            frac = hits[present] / n_per[present]
            shares[lab] = float(frac.sum() / frac.size * 100) if known.size else float("nan")
        ll = pd.Series(logloss[known]).groupby(key).mean()
        # the row of each trial's last step (its first row at the largest step)
        t_r, s_r = trial[rows], step[rows]
        top = np.full(int(t_r.max(initial=-1)) + 1, np.iinfo(np.int64).min)
        np.maximum.at(top, t_r, s_r)
        at_top = np.flatnonzero(s_r == top[t_r])
        first = np.full(top.size, -1)
        first[t_r[at_top][::-1]] = at_top[::-1]  # assigned last to first: each trial keeps its first row
        last = rows[first[first >= 0]]
        last = last[true_goal[last] >= 0]
        out[name] = {
            "pct_correct_confident": shares["correct_confident"],
            "pct_uncertain": shares["uncertain"],
            "pct_incorrect_confident": shares["incorrect_confident"],
            "mean_logloss": float(ll.mean()) if ll.notna().any() else float("nan"),
            "pct_final_correct": float(np.count_nonzero(pred_goal[last] == true_goal[last]) / last.size * 100)
            if last.size else float("nan"),
            "n_trials": int(np.count_nonzero(np.bincount(t_r))),
            "n_trials_with_true_goal": int(present.size),
            "n_steps": int(n_rows),
        }
    return out


def replay_trials(
    trials: Sequence[Any],
    cfg: InferenceConfig,
    methods: Sequence[str] | None = None,
    betas: np.ndarray | None = None,
    on_progress: Progress | None = None,
    confusion: np.ndarray | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame, dict[str, MethodResult], TrialBatch]:
    """Run `methods` over in-memory trials (no I/O): beliefs and predictions tables, raw results, batch.

    Args:
        trials: `Trial` objects with at least one step and one goal.
        cfg: inference settings.
        methods: method names (default ``cfg.methods``).
        betas: (B,) β per trial for rbii2 (default ``cfg.rbii.beta``).
        on_progress: called with 1 after each method.
        confusion: (B, 4, 4) interface confusion table per trial for argall-bayes (default: its config).
    """
    methods = list(methods or cfg.methods)
    for m in methods:
        get_method(m)
    batch = TrialBatch.from_trials(trials)
    params = _method_params(betas, confusion, np.arange(len(trials)))
    rows = _table_rows(batch)
    columns, results = [], {}
    for m in methods:
        res = run_method(m, batch, cfg, params.get(m))
        columns.append(_method_columns(res, rows, cfg))
        results[m] = res
        if on_progress:
            on_progress(1)
    beliefs, predictions = _tables(methods, columns, rows, batch, trials)
    return beliefs, predictions, results, batch


def _method_params(betas: np.ndarray | None, confusion: np.ndarray | None, idx: np.ndarray) -> dict[str, MethodParams]:
    """The per-trial overrides of trials `idx`: β for RBII-2, interface tables for argall-bayes; the other
    methods use the config."""
    return {"rbii2": MethodParams(beta=None if betas is None else np.asarray(betas, float)[idx]),
            "argall-bayes": MethodParams(confusion=None if confusion is None else np.asarray(confusion)[idx])}


def _length_buckets(n_steps: np.ndarray, ratio: float = 1.25, min_size: int = 32) -> list[np.ndarray]:
    """Trial indices grouped by similar length (longest first), each group ascending.

    A batch is padded to its longest trial, so a study of short and long trials in one batch computes
    mostly padding; groups whose lengths stay within `ratio` of their longest keep that waste small.
    """
    order = np.argsort(-n_steps, kind="stable")
    groups: list[list[int]] = []
    top = None
    for i in order.tolist():
        if top is None or (n_steps[i] * ratio < top and len(groups[-1]) >= min_size):
            groups.append([])
            top = n_steps[i]
        groups[-1].append(i)
    return [np.sort(np.asarray(g, np.int64)) for g in groups]


def _sub_batch(batch: TrialBatch, trials: Sequence[Any], idx: np.ndarray) -> TrialBatch:
    """``TrialBatch.from_trials([trials[i] for i in idx])``, array for array, cut from the whole `batch`.

    Both pad a trial the same way (its last pose, zero command, invalid, identity goals), so the rows of
    `idx` cut to the longest of them and their most goals are that batch, without stacking the trials again.
    """
    k, g = int(batch.n_steps[idx].max(initial=0)), int(batch.n_goals[idx].max(initial=0))
    logged = any(getattr(trials[i], "belief", None) is not None for i in idx.tolist())
    steps = {name: np.ascontiguousarray(getattr(batch, name)[idx, :k])
             for name in ("t", "x", "q", "u_h", "dof_mask", "valid", "true_goal")}
    return TrialBatch(
        **steps, goals=np.ascontiguousarray(batch.goals[idx, :g]),
        goal_mask=np.ascontiguousarray(batch.goal_mask[idx, :g]),
        n_steps=batch.n_steps[idx], n_goals=batch.n_goals[idx],
        belief=np.ascontiguousarray(batch.belief[idx, :k, :g]) if logged and batch.belief is not None else None,
    )


def replay_tables(
    trials: Sequence[Any],
    cfg: InferenceConfig,
    methods: Sequence[str] | None = None,
    betas: np.ndarray | None = None,
    on_progress: Progress | None = None,
    confusion: np.ndarray | None = None,
    min_bucket: int = 32,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The beliefs and predictions tables of `replay_trials`, row for row, computed on batches of trials of
    similar length (`_length_buckets`, at least `min_bucket` trials each): each trial's inference is its own,
    so only the padding changes (tested equal to one batch, bit for bit)."""
    methods = list(methods or cfg.methods)
    columns, rows, batch = _replay_columns(trials, cfg, methods, betas, on_progress, confusion, min_bucket)
    return _tables(methods, columns, rows, batch, trials)


def _replay_columns(
    trials: Sequence[Any],
    cfg: InferenceConfig,
    methods: Sequence[str],
    betas: np.ndarray | None,
    on_progress: Progress | None,
    confusion: np.ndarray | None,
    min_bucket: int = 32,
    threads: int = 2,
) -> tuple[list[dict[str, np.ndarray]], dict[str, np.ndarray], TrialBatch]:
    """Every method's `_method_columns` over the length buckets of `trials`, the table rows and the batch.

    The (method, bucket) runs are independent and numpy releases the GIL in its loops, so `threads` threads
    run them side by side; each result lands in its own rows, so the columns do not depend on the order.
    """
    for m in methods:
        get_method(m)
    n = np.array([tr.n_steps for tr in trials], np.int64)
    buckets = _length_buckets(n, min_size=min_bucket)
    batch = TrialBatch.from_trials(trials)  # the tables index the whole batch, as in `replay_trials`
    rows = _table_rows(batch)
    whole = len(buckets) <= 1
    subs = [(np.arange(len(trials)), batch)] if whole else [(idx, _sub_batch(batch, trials, idx)) for idx in buckets]
    n_b, n_k, n_g = batch.goal_mask.shape[0], batch.valid.shape[1], batch.goal_mask.shape[1]

    def run(m: str, idx: np.ndarray, sub: TrialBatch) -> MethodResult:
        return run_method(m, sub, cfg, _method_params(betas, confusion, idx).get(m))

    jobs = [(m, idx, sub) for m in methods for idx, sub in subs]
    # the longest runs first, so the last to finish is short
    order = sorted(range(len(jobs)), key=lambda j: -jobs[j][2].n_trials * jobs[j][2].n_steps_max * (
        4 if jobs[j][0] == "rbii2" else 1))
    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        futures = {j: pool.submit(run, *jobs[j]) for j in order}
        columns = []
        for mi in range(len(methods)):
            done = [futures[mi * len(subs) + si].result() for si in range(len(subs))]
            if whole:
                res = done[0]
            else:
                probs = np.zeros((n_b, n_k, n_g))
                pred = np.full((n_b, n_k), -1, np.int64)
                conf = np.zeros((n_b, n_k))
                for (idx, _), r in zip(subs, done, strict=True):
                    k, g = r.probs_or_scores.shape[1], r.probs_or_scores.shape[2]
                    probs[idx, :k, :g] = r.probs_or_scores
                    pred[idx, :k] = r.predicted_goal
                    conf[idx, :k] = r.confidence
                res = MethodResult(probs, pred, conf, done[-1].probabilistic, None)
            columns.append(_method_columns(res, rows, cfg))
            if on_progress:
                on_progress(1)
    return columns, rows, batch


def replay(
    paths: Sequence[str | Path],
    out: str | Path,
    *,
    methods: Sequence[str] | None = None,
    cfg: InferenceConfig | None = None,
    betas_path: str | Path | None = None,
    confusion_path: str | Path | None = None,
    topic_map: str = "auto",
    goals_path: str | Path | None = None,
    rate: float | None = None,
    strict: bool = False,
    force: bool = False,
    cache_dir: str | Path | None = None,
    use_cache: bool = True,
    config_path: str | Path | None = None,
    true_goal: str = "recorded",
    on_progress: Progress | None = None,
    on_total: Callable[[int], Any] | None = None,
    workers: int = 1,
    executor: Any = None,
    load: LoadOptions | None = None,
) -> ReplayResult:
    """Replay recordings through the inference methods and write the run directory `out`.

    Args:
        paths: recordings or directories of recordings.
        out: run directory (refused if it exists, unless `force`).
        methods: method names (default ``cfg.methods``).
        cfg: inference settings (default `InferenceConfig()`).
        betas_path: `betas.csv` of `sa fit-beta` (per-subject β for rbii2).
        confusion_path: `sa-confusion/1` JSON of per-subject interface confusion tables (argall-bayes).
        topic_map: topic map name or file for foreign recordings.
        goals_path: goals TOML (``[[goal]]`` name, position, orientation) replacing the recordings' goals
            (read by `sa_cli.replay`, the same format as ``goals = "file:..."`` in a topic map).
        rate: analysis rate in Hz (default ``cfg.rate``).
        strict: raise `ReplayFailed` (after writing) when any recording or trial failed.
        force: overwrite an existing run directory's files.
        cache_dir, use_cache: decode cache settings passed to the reader.
        config_path: the config file used (recorded in the manifest inputs).
        true_goal: ``recorded`` (the recording's labels) or ``final`` (unknown steps get the goal nearest
            the trial's final position; for unlabelled foreign recordings).
        on_progress: advance callback (one unit per recording read and per method run).
        on_total: called once with the number of progress units, before the work starts.
        workers, executor: where recordings are read (`sa_cli.parallel`: processes, or a dask cluster);
            the results are identical.
        load: how recordings are read (`LoadOptions`), instead of `topic_map`, `goals_path`, `rate`,
            `cache_dir` and `use_cache`; its rate is the analysis rate (None or 0: ``cfg.rate``).

    Returns:
        `ReplayResult` with the summary and failures.

    Raises:
        OutputExistsError: `out` exists and not `force`.
        SchemaError: no trial could be read.
        ReplayFailed: `strict` and some inputs failed.
    """
    cfg = cfg or InferenceConfig()
    if load is None:
        load = LoadOptions(topic_map=topic_map, rate=rate, cache_dir=cache_dir, use_cache=use_cache, goals=goals_path)
    rate = float(load.rate or cfg.rate)
    load = load.replace(rate=rate)
    goals_path = load.goals
    map_label = load.topic_map.name if isinstance(load.topic_map, TopicMap) else str(load.topic_map)
    if rate != cfg.rate:
        cfg = config_replace(cfg, rate=rate)
    methods = list(methods or cfg.methods)
    for m in methods:
        get_method(m)
    out = check_writable(out, force)
    if true_goal not in ("recorded", "final"):
        raise ConfigError(f"true_goal must be 'recorded' or 'final', got {true_goal!r}")
    if goals_path is not None and not Path(goals_path).is_file():
        raise ConfigError("goals file not found", goals_path)
    beta_table = read_betas(betas_path) if betas_path else None
    confusion_tables = read_confusion(confusion_path) if confusion_path else None
    files = expand_paths([Path(p) for p in paths])
    if not files:
        raise ConfigError(f"no recordings found in {', '.join(map(str, paths))}")
    if on_total:
        on_total(len(files) + len(methods))
    hashes: dict[Path, str] = {}  # the recordings hashed by the study cache: the manifest does not read them again
    trials, failures = load_many(files, load, on_progress=on_progress, workers=workers, executor=executor,
                                 hashes=hashes)
    if true_goal == "final":
        trials = [true_goal_from_final(tr) for tr in trials]
    usable = []
    for tr in trials:
        if tr.n_steps == 0:
            failures.append((tr.source, f"trial {tr.trial_id}: no samples"))
        elif tr.n_goals == 0:
            failures.append((tr.source, f"trial {tr.trial_id}: no goals (give --goals FILE)"))
        else:
            usable.append(tr)
    if not usable:
        detail = "; ".join(f"{p}: {m}" for p, m in failures[:3])
        raise SchemaError(f"no trial could be replayed ({len(failures)} failure(s)){': ' + detail if detail else ''}")
    betas, warnings = betas_for(usable, beta_table, cfg.rbii.beta)
    warnings = [f"{p}: study folder without manifest.json (interrupted `sa simulate study`?): it may hold only "
                "part of the study" for p in incomplete_studies(paths)] + list(warnings)
    confusion = None
    if "argall-bayes" in methods:
        confusion, confusion_warnings = confusion_for(usable, confusion_tables, confusion_table(cfg.argall))
        warnings += confusion_warnings
    inputs = [*files] + [p for p in (goals_path, betas_path, confusion_path, config_path) if p]
    summary = write_run(out, usable, cfg, methods, betas, inputs, on_progress, confusion=confusion, force=force,
                        hashes={str(p): h for p, h in hashes.items()}, extra={
        "topic_map": map_label, "topic_maps": maps_used(files, load.topic_map), "true_goal": true_goal,
        "betas": str(betas_path) if betas_path else None,
        "confusion": str(confusion_path) if confusion_path else None,
        "failures": [{"path": p, "error": m} for p, m in failures], "warnings": warnings,
    })
    result = ReplayResult(out, summary, len(usable), failures, warnings)
    if strict and failures:
        raise ReplayFailed(f"{len(failures)} recording(s)/trial(s) failed (see {out / 'manifest.json'})", out)
    return result


def _write_trial_tables(tmp: Path, trials: Sequence[Any], betas: np.ndarray, rate: float) -> dict[str, object]:
    """The run's tables of the trials themselves: trials.parquet, the observers' predictions of the
    human-inference study (§6.5.1, for Fig 6.5) when recorded, and RUN/examples (what the report draws,
    docs/outputs.md). Returns what `write_examples` returns (for the manifest)."""
    write_table(trial_rows(trials, betas, rate), tmp / "trials.parquet", force=True)
    if any(tr.human_predictions for tr in trials):
        human = human_inference_table(trials)
        write_table(human, tmp / "metrics" / "human_inference.csv", force=True)
        write_table(human, tmp / "metrics" / "human_inference.parquet", force=True)
    return write_examples(tmp, trials, force=True)


def write_run(
    out: Path,
    trials: Sequence[Any],
    cfg: InferenceConfig,
    methods: Sequence[str] | None,
    betas: np.ndarray,
    inputs: Sequence[str | Path],
    on_progress: Progress | None = None,
    seed: int | None = None,
    extra: dict[str, Any] | None = None,
    confusion: np.ndarray | None = None,
    force: bool = False,
    hashes: dict[str, str] | None = None,
) -> dict[str, dict[str, Any]]:
    """Replay `trials` and write the run directory of DESIGN §8 (trials, beliefs, predictions, summary,
    manifest; metrics/human_inference when observers' predictions were recorded). Used by
    `sa infer replay` and `sa demo`. `confusion`: (B, 4, 4) per-trial tables for argall-bayes; `hashes`: SHA-256
    of inputs already hashed (by ``str(path)``), not read again for the manifest.

    Returns:
        The per-method summary (also `out/summary.json`).
    """
    methods = list(methods or cfg.methods)
    with run_directory(out, force) as tmp, ThreadPoolExecutor(max_workers=3) as pool:  # built beside `out`
        # the tables of the trials alone are built and written while the methods run (numpy and pyarrow
        # release the GIL); each file is written by one thread, so the bytes are those of one thread
        side = pool.submit(_write_trial_tables, tmp, trials, betas, cfg.rate)
        columns, rows, batch = _replay_columns(trials, cfg, methods, betas, on_progress, confusion)
        beliefs, predictions = _arrow_tables(methods, columns, rows, batch, trials)
        writes = [pool.submit(write_arrow, beliefs, tmp / "beliefs.parquet", force=True),
                  pool.submit(write_arrow, predictions, tmp / "predictions.parquet", force=True)]
        ids = np.array([str(tr.trial_id) for tr in trials], dtype=object)
        rank = np.empty(len(trials), np.int64)
        rank[np.argsort(ids, kind="stable")] = np.arange(len(trials))  # trial codes in trial_id order
        m_rows = rows["b"].size
        summary = _summary(
            methods, np.repeat(np.arange(len(methods)), m_rows), np.tile(rank[rows["b"]], len(methods)),
            np.tile(rows["true_goal"], len(methods)), np.concatenate([c["label"] for c in columns]),
            np.concatenate([c["logloss"] for c in columns]), np.tile(rows["k"], len(methods)),
            np.concatenate([c["pred_goal"] for c in columns]),
        )
        write_json(tmp / "summary.json", summary, force=True)
        for w in writes:
            w.result()
        examples = side.result()
        write_manifest(tmp, inputs, {"inference": cfg}, seed=seed, hashes=hashes, extra={
            "methods": methods, "rate": cfg.rate, "n_trials": len(trials), "examples": examples, **(extra or {}),
        })
    return summary
