"""`sa fit-beta`: per-subject β* of RBII-2 from the training trials, and the own-vs-other comparison.

Reads recordings (`sa_cli.replay.load_many`), groups trials by subject, fits every subject in the same
batched passes (`sa_cli.algorithms.rationality.fit_betas`), and writes

* ``betas.csv`` (one row per subject: subject, group, interface, beta, logloss, n_trials, n_steps,
  ci_low, ci_high, at_bound, n_trials_without_input, ci_note — why an interval is NaN, empty when it is
  finite) — what `sa infer replay --betas` reads;
* ``betas_curves.csv`` beside it (subject, beta, logloss: the grid curve, for the report's figure);
* with ``compare``: ``betas_compare.csv`` (per subject, held-out log-loss with its own β* and with
  ¬β*, the leave-one-subject-out mean of the other subjects' β*) and a paired test (Fig 6.9);
* ``betas_manifest.json`` (inputs with SHA-256, effective config, seed, the test result).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sa_cli.algorithms.inference import InferenceConfig
from sa_cli.algorithms.rationality import (
    BetaFit,
    ProgressFn,
    RationalityConfig,
    fit_betas,
    leave_one_out_reference,
    score_values,
    usable_trials,
)
from sa_cli.config import build_config
from sa_cli.errors import ConfigError, LogFormatError, PartialFailure, SchemaError, StatsError
from sa_cli.outputs import build_manifest, check_writable, write_json, write_table
from sa_cli.parallel import ExecutorConfig, map_ordered, resolve
from sa_cli.pipelines.replay import true_goal_from_final
from sa_cli.replay.load import LoadOptions, load_many
from sa_cli.replay.reader import expand_paths
from sa_cli.replay.trial import Trial
from sa_cli.stats.paired import PairedTest, paired_test
from sa_cli.stats.posthoc import pairwise_ttests

BETA_COLUMNS = [
    "subject", "group", "interface", "beta", "logloss", "n_trials", "n_steps", "ci_low", "ci_high", "at_bound",
    "n_trials_without_input", "ci_note",
]
COMPARE_COLUMNS = [
    "subject", "group", "interface", "beta", "beta_other", "logloss_own", "logloss_other", "diff",
    "n_trials", "n_steps",
]

#: The one test of own β* vs ¬β* (Fig 6.9), printed by `sa fit-beta` and reported by `sa stats summarize`.
COMPARE_TEST = "paired t-test (two-sided) of held-out RBII-2 log-loss, own β* vs ¬β*"


def compare_test(table: pd.DataFrame, own: str = "logloss_own", other: str = "logloss_other") -> pd.DataFrame:
    """The paired t-test (two-sided) of own β* against ¬β* over subjects (:data:`COMPARE_TEST`).

    Args:
        table: ``betas_compare.csv`` (one row per subject).
        own / other: its own-β* and ¬β* log-loss columns.

    Returns:
        One row of :func:`sa_cli.stats.posthoc.pairwise_ttests` (levels ``own`` and ``other``; ``p_unc`` is
        the two-sided p), ``test`` = :data:`COMPARE_TEST`.

    Raises:
        StatsError: fewer than two subjects with both values.
    """
    long = pd.concat([
        pd.DataFrame({"subject": table["subject"], "beta": "own", "logloss": table[own]}),
        pd.DataFrame({"subject": table["subject"], "beta": "other", "logloss": table[other]}),
    ])
    out = pairwise_ttests(long, "logloss", "beta", "subject", padjust="none")
    out["test"] = COMPARE_TEST
    return out


def compare_test_record(table: pd.DataFrame | None) -> dict[str, Any] | None:
    """:func:`compare_test` as a JSON-able record (None without a table or with fewer than two subjects)."""
    if table is None:
        return None
    try:
        r = compare_test(table).iloc[0]
    except StatsError:
        return None
    own, other = (r["mean_a"], r["mean_b"]) if r["a"] == "own" else (r["mean_b"], r["mean_a"])
    return {"test": COMPARE_TEST, "n": int(r["n"]), "mean_own": float(own), "mean_other": float(other),
            "t": float(r["t"]) * (1 if r["a"] == "own" else -1), "df": float(r["df"]), "p": float(r["p_unc"]),
            "n_own_better": int((table["logloss_own"] < table["logloss_other"]).sum())}


class FitBetaFailed(PartialFailure, LogFormatError):
    """``--strict`` and some recordings could not be read (the outputs were written)."""


@dataclass(frozen=True, eq=False)
class FitBetaResult:
    """What `fit_beta_trials` / `run_fit_beta` produce.

    Attributes:
        betas: one row per fitted subject (`BETA_COLUMNS`).
        curves: subject, beta, logloss over the grid.
        compare: per-subject held-out comparison (`COMPARE_COLUMNS`), or None without `compare`.
        test: the paired test of the comparison, or None.
        fits: the `BetaFit` per subject.
        skipped: (subject, reason) of subjects reported and skipped.
        failures: (path, message) of recordings that could not be read.
        outputs: name → path of the files written.
        recordings: how many recordings `run_fit_beta` was given (after expanding directories).
    """

    betas: pd.DataFrame
    curves: pd.DataFrame
    compare: pd.DataFrame | None
    test: PairedTest | None
    fits: dict[str, BetaFit]
    skipped: list[tuple[str, str]]
    failures: list[tuple[str, str]] = field(default_factory=list)
    outputs: dict[str, Path] = field(default_factory=dict)
    recordings: int = 0

    def summary(self) -> dict[str, Any]:
        """A JSON-able summary (what ``--json`` prints)."""
        return {
            "subjects": self.betas.to_dict(orient="records"),
            "compare": None if self.compare is None else self.compare.to_dict(orient="records"),
            "test": compare_test_record(self.compare),
            "skipped": [{"subject": s, "reason": r} for s, r in self.skipped],
            "failures": [{"path": p, "message": m} for p, m in self.failures],
            "outputs": {k: str(v) for k, v in self.outputs.items()},
        }


def load_configs(
    path: str | Path | None = None, overrides: Sequence[str] | None = None
) -> tuple[InferenceConfig, RationalityConfig]:
    """Effective configs: ``[inference]`` and ``[fit_beta]`` of `path`, then ``--set`` overrides.

    Overrides starting with ``fit_beta.`` go to `RationalityConfig` (prefix removed); the others (an
    optional ``inference.`` prefix removed) to `InferenceConfig`, e.g. ``rbii.delta=0.05``.

    Raises:
        ConfigError: unknown keys, bad values, unreadable file.
    """
    fit_over, inf_over = [], []
    for text in overrides or []:
        if text.startswith("fit_beta."):
            fit_over.append(text.removeprefix("fit_beta."))
        else:
            inf_over.append(text.removeprefix("inference."))
    cfg = build_config(InferenceConfig, section="inference", path=path, overrides=inf_over)
    rcfg = build_config(RationalityConfig, section="fit_beta", path=path, overrides=fit_over)
    return cfg, rcfg


def _describe(trials: Sequence[Trial], attr: str) -> str:
    values = sorted({str(getattr(tr.info, attr)) for tr in trials})
    return "+".join(values)


def _fit_part_job(
    job: tuple[Mapping[str, Sequence[Trial]], InferenceConfig, RationalityConfig],
) -> tuple[dict[str, BetaFit], list[tuple[type[Warning], str]]]:
    part, cfg, rcfg = job
    with warnings.catch_warnings(record=True) as caught:  # a worker's warnings are the parent's to print
        warnings.simplefilter("default")
        fits = fit_betas(part, cfg, rcfg)
    return fits, [(w.category, str(w.message)) for w in caught]


def fit_subjects(
    training: Mapping[str, Sequence[Trial]],
    cfg: InferenceConfig,
    rcfg: RationalityConfig,
    *,
    workers: int = 1,
    executor: ExecutorConfig | None = None,
    on_progress: ProgressFn | None = None,
) -> dict[str, BetaFit]:
    """Fit every subject, in one process or split over `workers` processes (identical results).

    Args:
        training: training trials per subject.
        cfg / rcfg: inference and fit options.
        workers: processes; subjects are split into contiguous parts, one per worker.
        executor: where to fit instead (`sa_cli.parallel`; on dask every subject is one task).
        on_progress: ``on_progress(done, total)``.

    Returns:
        `BetaFit` per subject, in the order of `training`.
    """
    keys = list(training)
    ex = resolve(workers, executor)
    if not ex.parallel or len(keys) <= 1:
        return fit_betas(training, cfg, rcfg, on_progress=on_progress)
    n = len(keys) if ex.kind == "dask" else min(ex.workers, len(keys))
    bounds = np.linspace(0, len(keys), n + 1).round().astype(int)
    parts = [keys[bounds[i]:bounds[i + 1]] for i in range(n)]
    finished = [0]

    def advance(_: int) -> None:
        finished[0] += 1
        if on_progress is not None:
            on_progress(int(bounds[finished[0]]), len(keys))

    jobs: list[tuple[Mapping[str, Sequence[Trial]], InferenceConfig, RationalityConfig]] = [
        ({k: training[k] for k in part}, cfg, rcfg) for part in parts]
    out: dict[str, BetaFit] = {}
    for fits, caught in map_ordered(_fit_part_job, jobs, ex, on_done=advance):
        out.update(fits)
        for category, message in caught:
            warnings.warn(message, category, stacklevel=2)
    return {k: out[k] for k in keys}


def fit_beta_trials(
    trials: Sequence[Trial],
    cfg: InferenceConfig | None = None,
    rcfg: RationalityConfig | None = None,
    *,
    subjects: Sequence[str] | None = None,
    compare: bool = False,
    workers: int = 1,
    executor: ExecutorConfig | None = None,
    on_progress: ProgressFn | None = None,
) -> FitBetaResult:
    """Fit β* per subject from in-memory trials (no file I/O).

    Args:
        trials: trials of any subjects and stages; ``rcfg.stage`` trials are used for fitting.
        cfg: RBII-2 settings (default `InferenceConfig()`).
        rcfg: fit options (default `RationalityConfig()`).
        subjects: restrict to these subject ids (None: all).
        compare: also score each subject's other-stage trials with own β* and ¬β*.
        workers: processes for the fit.
        on_progress: ``on_progress(done, total)`` during the fit.

    Returns:
        The `FitBetaResult` (`outputs` empty).

    Raises:
        SchemaError: no subject could be fitted.
    """
    cfg = cfg or InferenceConfig()
    rcfg = rcfg or RationalityConfig()
    by_subject: dict[str, list[Trial]] = {}
    for tr in trials:
        by_subject.setdefault(str(tr.info.subject), []).append(tr)
    if subjects:
        wanted = [str(s) for s in subjects]
        skipped = [(s, "no trials") for s in wanted if s not in by_subject]
        by_subject = {s: by_subject[s] for s in wanted if s in by_subject}
    else:
        skipped = []
    training: dict[str, list[Trial]] = {}
    for subject, items in sorted(by_subject.items()):
        train = [tr for tr in items if tr.info.stage == rcfg.stage]
        if not train:
            skipped.append((subject, f"no {rcfg.stage} trials"))
        else:
            training[subject] = train
    fits_all = (fit_subjects(training, cfg, rcfg, workers=workers, executor=executor, on_progress=on_progress)
                if training else {})
    fits: dict[str, BetaFit] = {}
    for subject, fit in fits_all.items():
        if fit.n_trials == 0:
            skipped.append((subject, f"no {rcfg.stage} trial with user input and a known true goal "
                                     f"({fit.n_trials_without_input} without input)"))
        else:
            fits[subject] = fit
    if not fits:
        detail = "; ".join(f"{s}: {r}" for s, r in skipped[:3])
        raise SchemaError(f"no subject could be fitted{': ' + detail if detail else ''}")

    rows: list[dict[str, object]] = []
    curve_rows: list[dict[str, object]] = []
    for subject, fit in fits.items():
        items = by_subject[subject]
        rows.append({
            "subject": subject, "group": _describe(items, "group"), "interface": _describe(items, "interface"),
            "beta": fit.beta, "logloss": fit.logloss, "n_trials": fit.n_trials, "n_steps": fit.n_steps,
            "ci_low": fit.ci_low, "ci_high": fit.ci_high, "at_bound": fit.at_bound,
            "n_trials_without_input": fit.n_trials_without_input, "ci_note": fit.ci_note,
        })
        curve_rows.extend({"subject": subject, "beta": float(b), "logloss": float(v)}
                          for b, v in zip(fit.grid, fit.curve, strict=True))
    betas = pd.DataFrame(rows, columns=BETA_COLUMNS)
    curves = pd.DataFrame(curve_rows, columns=["subject", "beta", "logloss"])

    compare_df: pd.DataFrame | None = None
    test: PairedTest | None = None
    if compare:
        compare_df, test = compare_subjects(by_subject, fits, cfg, rcfg)
    return FitBetaResult(betas, curves, compare_df, test, fits, skipped)


def compare_subjects(
    by_subject: Mapping[str, Sequence[Trial]],
    fits: Mapping[str, BetaFit],
    cfg: InferenceConfig,
    rcfg: RationalityConfig,
) -> tuple[pd.DataFrame, PairedTest]:
    """Held-out log-loss of each subject with its own β* and with ¬β* (Fig 6.9), and the paired test.

    Held-out trials are each subject's trials of ``rcfg.compare_stages`` (every stage but ``rcfg.stage``
    when that is empty); ¬β* is the
    leave-one-subject-out ``rcfg.reference`` (mean by default) of the other subjects' β*.

    Returns:
        (table with `COMPARE_COLUMNS`, `PairedTest` over subjects with held-out trials).
    """
    own = {s: f.beta for s, f in fits.items()}
    other = leave_one_out_reference(own, rcfg.reference)
    def held_out(trial: Trial) -> bool:
        if rcfg.compare_stages:
            return trial.info.stage in rcfg.compare_stages
        return trial.info.stage != rcfg.stage

    heldout = {s: [tr for tr in by_subject[s] if held_out(tr)] for s in fits}
    scored = score_values(heldout, {s: [own[s], other[s]] for s in fits}, cfg, rcfg=rcfg)
    rows = []
    for s in fits:
        usable = usable_trials(heldout[s], cfg)
        lo, lx = (float(v) for v in scored[s])
        items = by_subject[s]
        rows.append({
            "subject": s, "group": _describe(items, "group"), "interface": _describe(items, "interface"),
            "beta": own[s], "beta_other": other[s], "logloss_own": lo, "logloss_other": lx, "diff": lx - lo,
            "n_trials": len(usable), "n_steps": int(sum(int(np.sum(tr.true_goal >= 0)) for tr in usable)),
        })
    table = pd.DataFrame(rows, columns=COMPARE_COLUMNS)
    test = paired_test(table["logloss_own"].to_numpy(float), table["logloss_other"].to_numpy(float))
    return table, test


def output_paths(out: str | Path, compare: bool) -> dict[str, Path]:
    """The files `run_fit_beta` writes for ``--out out`` (``betas.csv`` → ``betas_curves.csv``, ...)."""
    out = Path(out)
    paths = {"betas": out, "curves": out.with_name(f"{out.stem}_curves.csv")}
    if compare:
        paths["compare"] = out.with_name(f"{out.stem}_compare.csv")
    paths["manifest"] = out.with_name(f"{out.stem}_manifest.json")
    return paths


def run_fit_beta(
    paths: Sequence[str | Path],
    out: str | Path,
    *,
    cfg: InferenceConfig | None = None,
    rcfg: RationalityConfig | None = None,
    subjects: Sequence[str] | None = None,
    compare: bool = False,
    workers: int = 1,
    executor: ExecutorConfig | None = None,
    load: LoadOptions | None = None,
    true_goal: str = "recorded",
    strict: bool = False,
    force: bool = False,
    config_path: str | Path | None = None,
    on_read: ProgressFn | None = None,
    on_progress: ProgressFn | None = None,
) -> FitBetaResult:
    """Read recordings, fit β* per subject and write ``betas.csv`` (+ curves, compare, manifest).

    Args:
        paths: recordings or directories of recordings.
        out: the ``betas.csv`` path; the other files are written beside it.
        cfg / rcfg: inference and fit options.
        subjects: restrict to these subjects.
        compare: also write ``<stem>_compare.csv`` and run the paired test.
        workers: processes for the fit.
        executor: where to fit instead (`sa_cli.parallel`).
        load: how recordings are read (`LoadOptions`: topic map, goals TOML replacing the recordings' goals
            as `sa infer replay --goals`, decode cache); its rate, when None or 0, is the rate of `cfg`.
        true_goal: ``recorded`` or ``final`` (unlabelled steps get the goal nearest the trial's end, as
            `sa infer replay --true-goal`).
        strict: raise `FitBetaFailed` (after writing) when any recording could not be read.
        force: overwrite existing outputs.
        config_path: the config file used (recorded in the manifest).
        on_read: ``on_read(done, total)`` per recording read.
        on_progress: ``on_progress(done, total)`` during the fit.

    Returns:
        The `FitBetaResult` with `outputs` filled.

    Raises:
        OutputExistsError: an output exists and not `force`.
        FitBetaFailed: `strict` and a recording failed (a `LogFormatError`, exit code 2).
        SchemaError: nothing could be read or no subject fitted.
    """
    cfg = cfg or InferenceConfig()
    rcfg = rcfg or RationalityConfig()
    if true_goal not in ("recorded", "final"):
        raise ConfigError(f"true_goal must be 'recorded' or 'final', got {true_goal!r}")
    load = load or LoadOptions(rate=None)
    load = load.replace(rate=load.rate or cfg.rate)
    goals_path = load.goals
    if goals_path is not None and not Path(goals_path).is_file():
        raise ConfigError("goals file not found", goals_path)
    targets = output_paths(out, compare)
    for p in targets.values():
        check_writable(p, force)
    files = expand_paths([Path(p) for p in paths])
    if not files:
        raise SchemaError("no recordings found in the given paths")
    trials: list[Trial] = []
    failures: list[tuple[str, str]] = []
    for i, f in enumerate(files):
        got, bad = load_many([f], load)
        if true_goal == "final":
            got = [true_goal_from_final(tr) for tr in got]
        trials.extend(got)
        failures.extend(bad)
        if on_read is not None:
            on_read(i + 1, len(files))
    if not trials:
        detail = "; ".join(f"{p}: {m}" for p, m in failures[:3])
        raise SchemaError(f"no trial could be read{': ' + detail if detail else ''}")
    result = fit_beta_trials(trials, cfg, rcfg, subjects=subjects, compare=compare, workers=workers, executor=executor,
                             on_progress=on_progress)
    write_table(result.betas, targets["betas"], force=force)
    write_table(result.curves, targets["curves"], force=force)
    if compare and result.compare is not None:
        write_table(result.compare, targets["compare"], force=force)
    inputs = [*files] + [p for p in (goals_path, config_path) if p]
    manifest = build_manifest(inputs, {"inference": cfg, "fit_beta": rcfg}, seed=rcfg.seed, extra={
        "subjects": list(result.fits), "skipped": [list(s) for s in result.skipped],
        "failures": [list(f) for f in failures], "goals": str(goals_path) if goals_path else None,
        "true_goal": true_goal, "test": compare_test_record(result.compare),
    })
    write_json(targets["manifest"], manifest, force=True)
    if failures and strict:
        raise FitBetaFailed.of(len(failures), len(files), "recording(s)", targets["betas"])
    return dataclasses.replace(result, failures=failures, outputs=targets, recordings=len(files))
