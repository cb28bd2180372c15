"""`sa stats summarize RUN`: metrics tables into RUN/metrics/, statistics into RUN/stats/ (DESIGN §4).

Reads the run directory of ``sa infer replay`` (and optionally the Likert answers of the simulator
and the β tables of ``sa fit-beta``), writes tidy CSV + Parquet tables, runs the per-scenario
statistics of §6.6 and checks the dissertation's qualitative findings (``stats/findings.csv``),
each marked reproduced or not with the test and p-value that decided it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from sa_cli.algorithms.inference import METHODS, InferenceConfig
from sa_cli.config import StatsConfig, build_config
from sa_cli.data import CONFIDENCE_THRESHOLD
from sa_cli.errors import SaError, StatsError
from sa_cli.outputs import check_writable, read_table, require_complete, write_json, write_table
from sa_cli.pipelines.findings import ALPHA, CLAIMS, FINDING_COLUMNS, check_findings, omnibus_p
from sa_cli.pipelines.fit_beta import compare_test
from sa_cli.replay.load import load_trials
from sa_cli.report.rundir import copy_inputs, has_examples, own_other_columns, pick_example_ids, write_examples
from sa_cli.stats.metrics import (
    N_BINS,
    assistance_label,
    assistance_means,
    binned_metrics,
    load_run,
    subject_means,
    trial_metrics,
)
from sa_cli.stats.posthoc import welch_ttest
from sa_cli.stats.subjective import likert_summary, likert_wilcoxon
from sa_cli.study.analysis import test_cells
from sa_cli.study.spec import DesignSpec

SCENARIO = ["group", "interface", "change_of_intent"]
ASSIST_SCENARIO = ["group", "interface"]
METHOD_ORDER = ["amnesic", "memory", "rbii1", "rbii2"]
#: The chapter-6 designs in the terms of a study description (`sa_cli.study`): the inference measures with
#: the method within subject, the assistance measures with teleop / RBII-1 / RBII-2 within subject; each
#: analysed per scenario (``by``). The same aggregation and tests as `sa study analyze`.
INFERENCE_DESIGN = DesignSpec(subject="subject", within=("method",))
ASSIST_DESIGN = DesignSpec(subject="subject", within=("assistance",))

#: The dissertation's chapter-6 claims checked on every summarized run (id, text): see
#: `sa_cli.pipelines.findings.CLAIMS` for their scopes and sources.
FINDINGS = [(c.id, c.text) for c in CLAIMS]


@dataclass
class SummaryResult:
    """What `summarize_run` wrote and found."""

    run_dir: Path
    tables: dict[str, Path] = field(default_factory=dict)
    findings: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=FINDING_COLUMNS))
    failures: list[str] = field(default_factory=list)


def _pick(explicit: str | Path | None, *candidates: Path) -> Path | None:
    if explicit is not None:
        return Path(explicit)
    return next((c for c in candidates if c.exists()), None)


def _replay_inputs(run: Path) -> tuple[list[Path], list[Path]]:
    """From RUN/manifest.json of `sa infer replay`: the betas file it used, and the folders around its
    recordings where a study keeps likert.csv (the logs folder and its parent, as `sa simulate study` lays
    them out)."""
    try:
        manifest = json.loads((run / "manifest.json").read_text())
    except (OSError, ValueError):
        return [], []
    betas = [Path(manifest["betas"])] if manifest.get("betas") else []
    dirs: list[Path] = []
    for item in manifest.get("inputs", [])[:1]:
        path = Path(item.get("path", "")) if isinstance(item, dict) else Path(str(item))
        base = path if path.is_dir() else path.parent
        dirs += [base, base.parent]
    return betas, dirs


def summarize_run(
    run_dir: str | Path,
    *,
    likert: str | Path | None = None,
    betas: str | Path | None = None,
    betas_compare: str | Path | None = None,
    threshold: float | None = None,
    n_bins: int = N_BINS,
    posthoc: str = "bonferroni",
    stats_config: StatsConfig | None = None,
    config_path: str | Path | None = None,
    force: bool = False,
    on_progress: Callable[[str], None] | None = None,
) -> SummaryResult:
    """Write RUN/metrics/*.{csv,parquet} and RUN/stats/*.csv and check the findings.

    Likert and β tables default to ``RUN/likert.csv``, ``RUN/betas.csv``, ``RUN/betas_compare.csv``,
    the betas file `sa infer replay --betas` recorded in RUN/manifest.json, and a likert.csv in the
    folder of the recordings or its parent
    (or beside ``betas``) when they exist.

    Args:
        run_dir: run directory of ``sa infer replay``.
        likert: Likert answers (subject, group, interface, task, trial, stage, assistance, question, answer).
        betas: ``betas.csv`` of ``sa fit-beta``.
        betas_compare: ``betas_compare.csv`` of ``sa fit-beta --compare``.
        threshold: confidence threshold C of the labels (default: the run's
            ``inference.confidence_threshold`` from its manifest, so labels agree with `sa infer replay`).
        n_bins: fraction-observed bins.
        posthoc: ``bonferroni`` or ``holm`` (the tables in RUN/stats; the findings always use Bonferroni,
            as the source).
        stats_config: ``[stats]`` options (which trials the inference statistics use); default from
            ``config_path`` or the dissertation's (stage-one teleoperation).
        config_path: a TOML file whose ``[stats]`` table gives ``stats_config``.
        force: overwrite existing tables.

    Analyses the run's design cannot support (one assistance level, no inference trials, no β tables,
    a scenario with one subject...) are skipped and listed in ``failures``; the findings they would
    decide are "not tested" with the reason. Everything is computed before anything is written.
        on_progress: called with a short description before each stage.

    Returns:
        The written paths, the findings table and the analyses that could not run.

    Raises:
        SchemaError: the run directory or an input table is malformed.
        OutputExistsError: outputs exist and not ``force``.
    """
    run = Path(run_dir)
    say = on_progress or (lambda _msg: None)
    res = SummaryResult(run)
    if (run / "trials.parquet").exists():
        require_complete(run)  # a run without manifest.json was interrupted: its tables may be partial
    check_writable(run / "metrics" / "trial_metrics.csv", force)
    trials, predictions = load_run(run)
    recorded_betas, study_dirs = _replay_inputs(run)
    likert_path = _pick(likert, run / "likert.csv", *(d / "likert.csv" for d in study_dirs))
    betas_path = _pick(betas, run / "betas.csv", *recorded_betas)
    compare_path = _pick(betas_compare, *([betas_path.parent / f"{betas_path.stem}_compare.csv"] if betas_path else []),
                         run / "betas_compare.csv")

    scfg = stats_config or build_config(StatsConfig, section="stats", path=config_path)
    if threshold is None:
        threshold = _run_threshold(run)
    flags = {name: bool(m.probabilistic) for name, m in METHODS.items()}  # which methods have a log-loss

    say("metrics")
    tm = trial_metrics(trials, predictions, threshold, scfg.inference_stages, scfg.beta_stage, flags)
    bm = binned_metrics(trials, predictions, n_bins, threshold, scfg.inference_stages, scfg.beta_stage, flags)
    sm = subject_means(tm, scfg.inference_stages, SCENARIO, scfg.beta_stage)
    am = assistance_means(trials, exclude_stages=(scfg.beta_stage,))
    metrics = {"trial_metrics": tm, "binned_metrics": bm, "subject_means": sm, "assistance_means": am}
    inference_reason = assistance_reason = ""
    if sm.empty:
        present = ", ".join(sorted(map(str, trials["stage"].astype(str).unique()))) or "none"
        inference_reason = (f"no inference trials: [stats] inference_stages = {list(scfg.inference_stages)} "
                            f"but the stages in this run are: {present}")
        res.failures.append(f"inference statistics skipped — {inference_reason}")
    levels = sorted(map(str, am["assistance"].unique()))
    if len(levels) < 2:
        assistance_reason = (f"one assistance level in this run ({', '.join(levels) or 'none'}): Fig 6.10's "
                             "comparisons need teleop and shared-autonomy trials")
        res.failures.append(f"assistance statistics skipped — {assistance_reason}")
    lk = None
    if likert_path is not None:
        lk = read_table(likert_path, what="the Likert answers", columns=["subject", "assistance", "question", "answer"])
        lk["subject"] = lk["subject"].astype(str)
        lk["assistance"] = assistance_label(lk.get("stage", pd.Series("", index=lk.index)), lk["assistance"])
        metrics["likert_summary"] = likert_summary(lk, by=["question", "assistance"])
    human = _read_human(run)

    say("statistics")
    stats: dict[str, pd.DataFrame] = {}
    if not sm.empty:
        stats.update(_inference_stats(sm, posthoc, res.failures))
    if not assistance_reason:
        stats.update(_assistance_stats(am, posthoc, res.failures))
    bt = bc = ct = None
    compare_reason = "no betas_compare.csv (sa fit-beta --compare)"
    if betas_path is not None:
        bt = read_table(betas_path, what="the betas table", columns=["subject", "interface", "beta"])
        if bt["interface"].nunique() == 2:
            try:
                stats["beta_interface_welch"] = welch_ttest(bt, "beta", "interface")
                lb = bt.assign(log_beta=np.log(bt["beta"].clip(lower=1e-12)))
                stats["log_beta_interface_welch"] = welch_ttest(lb, "log_beta", "interface")
            except StatsError as exc:
                res.failures.append(f"β between interfaces: {exc.message}")
    if compare_path is not None and compare_path.exists():
        bc = read_table(compare_path, what="the betas comparison", columns=["subject"])
        try:
            ct = compare_test(bc, *_own_other_columns(bc))
            stats["beta_compare_ttest"] = ct
        except StatsError as exc:
            compare_reason = f"own β* vs ¬β*: {exc.message}"
            res.failures.append(compare_reason)
    if lk is not None:
        stats["likert_wilcoxon"] = likert_wilcoxon(lk, padjust=posthoc)  # type: ignore[arg-type]
    res.findings = check_findings(
        None if sm.empty else sm, None if assistance_reason else am, bt, ct, lk, human, tm,
        inference_reason=inference_reason or "no inference trials",
        assistance_reason=assistance_reason or "no teleop or shared-autonomy trials", compare_reason=compare_reason)
    stats["findings"] = res.findings

    # everything is computed: write (a failure above leaves no half-written metrics/ or stats/)
    for name, df in metrics.items():
        for ext in ("csv", "parquet"):
            res.tables[f"metrics/{name}.{ext}"] = write_table(df, run / "metrics" / f"{name}.{ext}", force=True)
    for name, df in stats.items():
        if df.columns.empty:
            continue  # an analysis that produced nothing (listed in failures)
        res.tables[f"stats/{name}.csv"] = write_table(df, run / "stats" / f"{name}.csv", force=True)
    res.tables["stats/summary.json"] = write_json(run / "stats" / "summary.json", {
        "inputs": {"likert": likert_path, "betas": betas_path, "betas_compare": compare_path},
        "threshold": threshold, "n_bins": n_bins, "posthoc": posthoc,
        "stats": {"inference_stages": list(scfg.inference_stages), "beta_stage": scfg.beta_stage},
        "failures": res.failures, "findings": json.loads(res.findings.to_json(orient="records")),
    }, force=True)
    # the report reads only RUN: the input tables read from elsewhere are copied in, and a run made before
    # the example trajectories were stored gets them from its recordings (while they are readable)
    curves_path = betas_path.with_name(f"{betas_path.stem}_curves.csv") if betas_path is not None else None
    for key, path in copy_inputs(run, {"likert": likert_path, "betas": betas_path, "betas_curves": curves_path,
                                       "betas_compare": compare_path}, force=True).items():
        res.tables[f"inputs/{key}"] = path
    if not has_examples(run):
        _store_examples(run, trials, res.failures)
    return res


def _store_examples(run: Path, trials: pd.DataFrame, failures: list[str]) -> None:
    """RUN/examples of a run made before they were stored, from its recordings (``trials.parquet`` source)."""
    rate = _run_rate(run)
    found = []
    for tid in pick_example_ids(trials):
        source = str(trials.loc[trials["trial_id"] == tid, "source"].iloc[0]) if "source" in trials else ""
        path = Path(source)
        if source and not path.is_absolute() and not path.exists():
            path = run / source
        try:
            found += [t for t in load_trials(path, rate=rate) if t.trial_id == tid]
        except (SaError, OSError) as exc:
            failures.append(f"example trial {tid}: recording {source!r} not readable ({exc})")
    if found:
        write_examples(run, found, force=True)


def _run_rate(run: Path) -> float:
    """The analysis rate (Hz) the run was replayed at (its manifest), else the default."""
    try:
        return float(json.loads((run / "manifest.json").read_text())["rate"])
    except (OSError, ValueError, KeyError, TypeError):
        return float(InferenceConfig().rate)


def _run_threshold(run: Path) -> float:
    """The confidence threshold the run was replayed with (its manifest), else the default."""
    try:
        manifest = json.loads((run / "manifest.json").read_text())
        value = manifest["config"]["inference"]["confidence_threshold"]
        return float(value)
    except (OSError, ValueError, KeyError, TypeError):
        return CONFIDENCE_THRESHOLD


def _read_human(run: Path) -> pd.DataFrame | None:
    """RUN/metrics/human_inference (observers' predictions, written by `sa infer replay`), if any."""
    for path in (run / "metrics" / "human_inference.parquet", run / "metrics" / "human_inference.csv"):
        if path.exists():
            return read_table(path, what="the observers' predictions")
    return None


def _with_omnibus(ph: pd.DataFrame, aov: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """Post-hoc rows with the omnibus p of their scenario and whether it is significant."""
    if aov.empty:
        return ph.assign(omnibus_p=np.nan, omnibus_significant=False)
    om = aov[[*keys, "dv"]].copy()
    om["omnibus_p"] = [omnibus_p(aov.iloc[[i]]) for i in range(len(aov))]
    out = ph.merge(om, on=[*keys, "dv"], how="left")
    out["omnibus_significant"] = out["omnibus_p"] < ALPHA
    return out


def _scenario_tests(d: pd.DataFrame, dv: str, design: DesignSpec, keys: list[str], posthoc: str,
                    failures: list[str], label: str = "") -> tuple[pd.DataFrame, list[pd.DataFrame]]:
    """The study analysis's :func:`test_cells` per scenario; the post-hoc rows carry their omnibus p."""
    tested = test_cells(d, dv, design, posthoc, by=keys, posthoc=not design.between)
    failures += [f"{label}{dv} {dict(zip(keys, k, strict=True))}: {m}" if not label else f"{label}{dv}: {m}"
                 for k, m in tested.failures]
    table = tested.anova.assign(dv=dv)
    return table, [_with_omnibus(ph.assign(dv=dv), table, keys) for ph in tested.posthoc]


def _inference_stats(sm: pd.DataFrame, posthoc: str, failures: list[str]) -> dict[str, pd.DataFrame]:
    """Per-scenario RM ANOVA (method within subject) + post-hoc, for both inference measures."""
    anovas, posts, mixed = [], [], []
    mixed_design = DesignSpec(subject="subject", within=("method",), between=("interface",))
    for dv in ("pct_correct_confident", "mean_logloss"):
        d = sm.dropna(subset=[dv]) if dv == "mean_logloss" else sm
        if d.empty or d["method"].nunique() < 2:
            failures.append(f"{dv}: fewer than two methods with values")
            continue
        table, ph = _scenario_tests(d, dv, INFERENCE_DESIGN, SCENARIO, posthoc, failures)
        anovas.append(table)
        posts += ph
        if d["interface"].nunique() >= 2:
            table, _ = _scenario_tests(d, dv, mixed_design, ["group", "change_of_intent"], posthoc, failures,
                                       label="mixed ")
            mixed.append(table)
    out = {}
    if anovas:
        out["inference_anova"] = _front(pd.concat(anovas, ignore_index=True))
    if posts:
        out["inference_posthoc"] = _front(pd.concat(posts, ignore_index=True))
    if mixed:
        out["inference_mixed_anova"] = _front(pd.concat(mixed, ignore_index=True))
    return out


def _assistance_stats(am: pd.DataFrame, posthoc: str, failures: list[str]) -> dict[str, pd.DataFrame]:
    """Teleop vs RBII-1 vs RBII-2 (within subject) per group × interface: completion time, mode switches."""
    anovas, posts = [], []
    for dv in ("completion_time_s", "mode_switches"):
        table, ph = _scenario_tests(am, dv, ASSIST_DESIGN, ASSIST_SCENARIO, posthoc, failures)
        anovas.append(table)
        posts += ph
    out = {}
    if anovas:
        out["assistance_anova"] = _front(pd.concat(anovas, ignore_index=True))
    if posts:
        out["assistance_posthoc"] = _front(pd.concat(posts, ignore_index=True))
    return out


def _front(df: pd.DataFrame) -> pd.DataFrame:
    first = [c for c in ["dv", *SCENARIO] if c in df.columns]
    return df[first + [c for c in df.columns if c not in first]]


#: The own-β* and ¬β* columns of betas_compare.csv (now `sa_cli.report.rundir.own_other_columns`).
_own_other_columns = own_other_columns
