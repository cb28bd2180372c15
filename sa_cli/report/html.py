"""`sa report RUN`: every figure (PNG + SVG) and one self-contained ``report.html`` (DESIGN §4, §8).

The HTML embeds the figures (base64 PNG), the findings table (each dissertation finding marked
reproduced or not, with the test and p-value), the statistics tables with their tests named, and
the run manifest — one file that opens anywhere without the run directory.
"""

from __future__ import annotations

import base64
import html
import json
import multiprocessing
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from sa_cli.data import CONFIDENCE_THRESHOLD
from sa_cli.errors import SaError, SchemaError
from sa_cli.outputs import check_writable, read_table, require_complete, write_text
from sa_cli.parallel import ExecutorConfig, map_ordered
from sa_cli.report import figures as F
from sa_cli.report.beta_curves import plot_beta_curves
from sa_cli.report.results import FigureJob, FigureTask, figure_jobs, metric_section, render, render_item
from sa_cli.report.rundir import has_examples, input_table, own_other_columns, pick_example_ids, read_example
from sa_cli.stats.metrics import BETA_STAGE, assistance_label, inference_mask
from sa_cli.study.analysis import analyze_table
from sa_cli.study.spec import DesignSpec, TestsSpec

#: Figure stem → caption.
CAPTIONS = {
    "fig6_5_human_vs_autonomy": "Fig 6.5 — human observers vs autonomy inference over the fraction observed.",
    "fig6_6_correct_confident": f"Fig 6.6 — correct & confident predictions (% of steps, C > {CONFIDENCE_THRESHOLD:g}) "
                                "vs fraction observed, stage-one teleoperation trials (not the β-training trials), "
                                "without and with a change of intent; mean ± SE over subjects.",
    "fig6_7_logloss_curve": "Fig 6.7 — log-loss (nats, eq. 6.16) vs fraction observed, the same trials; Amnesic has "
                            "no log-loss.",
    "fig6_8_logloss_bars": "Fig 6.8 — mean log-loss per method; brackets mark Bonferroni-corrected paired t-tests "
                           "(* p<.05, ** p<.01, *** p<.001).",
    "fig6_9_beta_compare": "Fig 6.9 — RBII-2 log-loss with each subject's own β* vs the other subjects' β* (¬β*).",
    "fig6_9b_beta_curves": "Log-loss as a function of β per subject (fit-beta).",
    "fig6_10_assistance": "Fig 6.10 — completion time and mode switches, teleoperation vs RBII-1 vs RBII-2.",
    "fig6_11_likert": "Fig 6.11 — Likert answers per question and assistance condition.",
}


@dataclass
class ReportResult:
    """What `build_report` wrote."""

    html: Path
    figures: list[Path] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    findings: pd.DataFrame | None = None


def _read(path: Path) -> pd.DataFrame | None:
    """An optional table of RUN: None when it is not there or holds no table."""
    if not path.exists():
        return None
    df = read_table(path, what=path.stem, allow_empty=True)
    return None if df.columns.empty else df


def build_report(
    run_dir: str | Path,
    out: str | Path | None = None,
    *,
    force: bool = False,
    examples: int = 2,
    workers: int = 1,
    on_progress: Callable[[str], None] | None = None,
) -> ReportResult:
    """Draw every figure the run supports and write ``report.html``, reading only the run directory.

    The statistics (RUN/metrics, RUN/stats, RUN/inputs) come from `sa stats summarize RUN`
    (`sa report` runs it first when they are missing); the example trials from RUN/examples.

    Args:
        run_dir: run directory (``sa infer replay`` output).
        out: output directory (default: the run directory; figures go to ``OUT/figures``).
        force: overwrite existing figures / report.
        examples: number of example trials with belief traces and 3-D paths.
        workers: processes drawing the figures (the output does not depend on it).
        on_progress: called with a short description per stage.

    Returns:
        The report path, the figure files and the figures skipped (with why).

    Raises:
        OutputExistsError: outputs exist and not ``force``.
        SchemaError: the run directory is malformed or not summarized (no RUN/stats/findings.csv).
    """
    run = Path(run_dir)
    out_dir = Path(out) if out is not None else run
    say = on_progress or (lambda _m: None)
    if (run / "trials.parquet").exists():
        require_complete(run)  # a run without manifest.json was interrupted: its tables may be partial
    report_path = check_writable(out_dir / "report.html", force)
    if not (run / "stats" / "findings.csv").exists():
        raise SchemaError(f"no statistics in this run: run `sa stats summarize {run}` first", run / "stats")
    fig_dir = out_dir / "figures"
    res = ReportResult(report_path)
    m = run / "metrics"
    s = run / "stats"
    tables = {name: _read(m / f"{name}.parquet") for name in
              ("trial_metrics", "binned_metrics", "subject_means", "assistance_means", "human_inference")}
    stats = {}
    for p in sorted(s.glob("*.csv")):
        if (table := _read(p)) is not None:
            stats[p.stem] = table
    trials = read_table(run / "trials.parquet", what="the run's trial table")
    figs: dict[str, str] = {}
    tasks: list[tuple[str, Callable[..., object], tuple]] = []

    def emit(name: str, func: Callable[..., object], *args: object) -> None:
        tasks.append((name, func, args))

    say("figures")
    binned, sm, am = tables["binned_metrics"], tables["subject_means"], tables["assistance_means"]
    human = tables["human_inference"]
    if human is None and (m / "human_inference.csv").exists():
        human = _read(m / "human_inference.csv")
    if human is not None and len(human) and binned is not None:
        emit("fig6_5_human_vs_autonomy", F.fig_human_vs_autonomy, F.human_vs_autonomy_shares(human, binned))
    else:
        res.skipped.append("fig6_5_human_vs_autonomy: no /sa/human_prediction data in this run")
    if binned is not None:
        emit("fig6_6_correct_confident", F.fig_correct_confident, binned)
        emit("fig6_7_logloss_curve", F.fig_logloss_curve, binned)
    if sm is not None:
        emit("fig6_8_logloss_bars", F.fig_logloss_bars, sm, stats.get("inference_posthoc"))
    compare = _find_compare(run)
    if compare is not None:
        emit("fig6_9_beta_compare", F.fig_beta_compare, compare, *own_other_columns(compare))
    else:
        res.skipped.append("fig6_9_beta_compare: no betas_compare.csv in RUN/inputs (`sa fit-beta --compare`, then "
                           "`sa stats summarize RUN --betas-compare FILE`)")
    curves = _beta_curves_task(run)
    if curves is not None:
        emit("fig6_9b_beta_curves", *curves)
    if am is not None and am["assistance"].nunique() > 1:
        emit("fig6_10_assistance", F.fig_assistance, am, stats.get("assistance_posthoc"))
    likert = _find_likert(run)
    if likert is not None:
        emit("fig6_11_likert", F.fig_likert, likert)
    else:
        res.skipped.append("fig6_11_likert: no likert.csv in RUN/inputs (`sa stats summarize RUN --likert FILE`)")
    say("example trials")
    picked = _example_tasks(run, trials, examples)
    example_jobs = [job for _tid, jobs, _note in picked for job in jobs]
    say("results")
    plan = results_plan(run, trials, tables["trial_metrics"], fig_dir)
    jobs: list[FigureTask] = [(fig_dir, name, func, args) for name, func, args in [*example_jobs, *tasks]]
    # One pool draws every figure, the results section's too. Submitted costliest first (the chapter figures,
    # then the example trials, then the small results figures) so that two workers finish together; the
    # results come back in item order whatever the submission order.
    order = [*range(len(example_jobs), len(jobs)), *range(len(example_jobs)),
             *range(len(jobs), len(jobs) + len(plan.jobs))]
    items: list[FigureTask | FigureJob] = [*jobs, *plan.jobs]
    # spawned workers (not forked from a process that may hold threads); one process for a single figure
    drawn = map_ordered(render_item, [items[i] for i in order],
                        ExecutorConfig(kind="process", workers=workers if len(items) > 1 else 1),
                        mp_context=multiprocessing.get_context("spawn"))
    by_item = dict(zip(order, drawn, strict=True))
    done = [by_item[i] for i in range(len(items))]
    example_html = []
    k = 0
    for tid, trial_jobs, note in picked:  # per example trial: its figures, then why one was not drawn
        names = []
        for name, paths, error in done[k:k + len(trial_jobs)]:
            if error:
                res.skipped.append(error)
            elif paths:
                res.figures += paths
                figs[name] = _png_b64(fig_dir / f"{name}.png")
                names.append(name)
        k += len(trial_jobs)
        if note:
            res.skipped.append(note)
        example_html.append((tid, names))
    for name, paths, error in done[k:len(jobs)]:  # in task order: deterministic
        if error:
            res.skipped.append(error)
        elif paths:
            res.figures += paths
            figs[name] = _png_b64(fig_dir / f"{name}.png")
    res.findings = stats.get("findings")
    manifest = _manifest(run)
    bmi = _bmi_section(run / "bmi")
    for _name, paths, _error in done[len(jobs):]:
        res.figures += paths
    results = plan.html()
    write_text(report_path, _html(run, trials, figs, stats, manifest, example_html, res, bmi, results), force=force)
    return res


BMI_FIGURES = {
    "fig7_7_end_positions": "Fig 7.7 — end-effector positions at the pour, per target bowl (BMI)",
    "fig7_8_jerk_index": "Fig 7.8 — jerk index per participant, mean ± sd (BMI)",
}


def _bmi_section(bmi_dir: Path) -> str:
    """HTML of the body-machine-interface analysis when RUN/bmi holds `sa bmi analyze` output, else ''."""
    people = _read(bmi_dir / "bmi_participants.csv")
    if people is None:
        return ""
    e = html.escape
    parts = ["<h2 id='bmi'>Body-machine interface</h2>",
             "<p class='note'>From <code>sa bmi analyze</code> (RUN/bmi): switches recomputed from the body "
             "signal through each participant's calibration; jerk index after a zero-phase 5 Hz Butterworth "
             "low-pass.</p>"]
    for name, caption in BMI_FIGURES.items():
        png = bmi_dir / "figures" / f"{name}.png"
        if png.is_file():
            parts.append(f"<figure id='{name}'><img alt='{e(name)}' src='data:image/png;base64,{_png_b64(png)}'>"
                         f"<figcaption>{e(caption)} (files: bmi/figures/{name}.png, .svg)</figcaption></figure>")
    parts.append("<h3>Per participant</h3>" + _table_html(people))
    groups = _read(bmi_dir / "bmi_groups.csv")
    if groups is not None and len(groups):
        parts.append("<h3>Group comparison</h3><p class='note'>Test: Welch t-test on participant means.</p>"
                     + _table_html(groups))
    return "\n".join(parts)


#: The chapter-6 results: (title, metrics, within factor, scenario columns, unit per metric).
RESULT_BLOCKS = [
    ("Inference: correct & confident (stage-one teleoperation trials)", ["pct_correct_confident"], "method",
     ["group", "interface", "change_of_intent"], {"pct_correct_confident": "% of steps"}),
    ("Inference: mean log-loss (probabilistic methods)", ["mean_logloss"], "method",
     ["group", "interface", "change_of_intent"], {"mean_logloss": "nats"}),
    ("Teleoperation vs shared autonomy (Fig 6.10)", ["completion_time_s", "mode_switches"], "assistance",
     ["group", "interface"], {"completion_time_s": "s", "mode_switches": ""}),
]


#: Level order of the results tables and figures (other levels follow, sorted).
RESULT_LEVELS = {"method": ["amnesic", "memory", "rbii1", "rbii2"], "assistance": ["teleop", "rbii1", "rbii2"]}


def results_section(run: Path, trials: pd.DataFrame, trial_table: pd.DataFrame | None,
                    fig_dir: Path | None = None, written: list[Path] | None = None) -> str:
    """The results section of the chapter-6 report: per scenario and measure the descriptives of the subject
    means (n, M, SD, 95 % CI, Mdn, IQR), the RM ANOVA and Friedman test as APA lines and the post-hoc table —
    computed by the study analysis (:func:`sa_cli.study.analysis.analyze_table`, the same aggregation and
    tests as RUN/stats) and formatted by :mod:`sa_cli.report.results` (as `sa study analyze`'s report). With
    ``fig_dir``, each scenario's within-subject figure (a box per level, every subject's means joined, n under
    each box; the figure of `sa study analyze`) is drawn there as ``results_<factor>_<scenario>.png``."""
    plan = results_plan(run, trials, trial_table, fig_dir)
    for job in plan.jobs:
        paths = render(job)
        if written is not None:
            written += paths
    return plan.html()


@dataclass
class ResultsPlan:
    """The results section before its figures exist: the analyses (HTML parts, or the arguments of a
    :func:`~sa_cli.report.results.metric_section` that embeds a figure) and the figure jobs to draw first."""

    parts: list[str | _MetricPart] = field(default_factory=list)
    jobs: list[FigureJob] = field(default_factory=list)

    def html(self) -> str:
        """The section's HTML (call once every job's PNG is written: the figures are embedded)."""
        return "\n".join(p if isinstance(p, str) else metric_section(p.result, p.factor, p.figures, p.unit,
                                                                     aggregate="mean", posthoc=p.posthoc)
                         for p in self.parts)


@dataclass
class _MetricPart:
    """The arguments of one deferred :func:`~sa_cli.report.results.metric_section`."""

    result: object
    factor: str
    figures: list[tuple[Path, str]]
    unit: str
    posthoc: str


def results_plan(run: Path, trials: pd.DataFrame, trial_table: pd.DataFrame | None,
                 fig_dir: Path | None = None) -> ResultsPlan:
    """:func:`results_section` in two steps: the analyses and figure jobs now, the HTML (``.html()``) once
    the jobs are drawn (so that `build_report` draws them in its worker processes with the other figures)."""
    summary: dict = {}
    if (run / "stats" / "summary.json").exists():
        try:
            summary = json.loads((run / "stats" / "summary.json").read_text())
        except ValueError:
            summary = {}
    conf = summary.get("stats", {})
    stages = conf.get("inference_stages", ["teleop"])
    beta_stage = conf.get("beta_stage", BETA_STAGE)
    posthoc = summary.get("posthoc", "bonferroni")
    tests = TestsSpec(posthoc=posthoc if posthoc in ("holm", "bonferroni", "none") else "bonferroni")
    sources: dict[str, pd.DataFrame] = {}
    if trial_table is not None and len(trial_table):
        inf = trial_table[inference_mask(trial_table["stage"], stages, beta_stage)]
        sources["method"] = inf
    shared = trials[trials["stage"].astype(str) != beta_stage].copy()
    shared["assistance"] = assistance_label(shared["stage"], shared["assistance"])
    sources["assistance"] = shared
    e = html.escape
    plan = ResultsPlan()
    parts = plan.parts
    parts += ["<h2 id='results'>Results</h2>",
              f"<p class='note'>Per scenario: subject means of the trials (n = subjects), the one-factor "
              f"repeated-measures ANOVA (Greenhouse–Geisser ε; the corrected p applies when Mauchly's test rejects "
              f"sphericity), Friedman, and {e(tests.posthoc)}-corrected paired t-tests with Wilcoxon signed-rank "
              f"beside them. Inference trials: stages {e(', '.join(map(str, stages)))} (never {e(beta_stage)}); "
              "the same aggregation and tests as the tables under Statistics.</p>"]
    for title, metrics, factor, by, units in RESULT_BLOCKS:
        data = sources.get(factor)
        if data is None or data.empty or data[factor].nunique() < 2:
            continue
        data = data.dropna(subset=metrics, how="all")
        parts.append(f"<h3>{e(title)}</h3>")
        design = DesignSpec(subject="subject", within=(factor,), levels=dict(RESULT_LEVELS))
        for key, part in data.groupby(by, observed=True, sort=True):
            key = key if isinstance(key, tuple) else (key,)
            scen = dict(zip(by, key, strict=True))
            label = " · ".join(
                ("change" if v else "no change") if k == "change_of_intent" else str(v) for k, v in scen.items())
            if part[factor].nunique() < 2:
                continue
            try:
                result = analyze_table(part, metrics, design, tests)
            except SaError as exc:
                parts.append(f"<p class='note'>{e(label)}: {e(exc.message)}</p>")
                continue
            figures: list[tuple[Path, str]] = []
            if fig_dir is not None:
                safe = "_".join("".join(c if c.isalnum() else "_" for c in str(v)) for v in key)
                levels = [str(v) for v in pd.unique(result.cells[factor].astype(str))]
                job = figure_jobs(result, units, levels, fig_dir, f"results_{'_'.join(metrics)}_{safe}",
                                  formats=("png", "svg"))[0]
                plan.jobs.append(job)
                figures.append((job.png, f"{label}: {job.caption}"))
            names = list(result.metrics)
            for m, r in result.metrics.items():
                r.name = f"{m} — {label}"
                parts.append(_MetricPart(r, factor, figures if m == names[-1] else [], units.get(m, ""), tests.posthoc))
    return plan


def _find_compare(run: Path) -> pd.DataFrame | None:
    """RUN's betas_compare table (RUN/inputs, copied there by `sa stats summarize`, or RUN/betas_compare.csv)."""
    path = input_table(run, "betas_compare")
    return read_table(path, what="the β comparison") if path is not None else None


def _find_likert(run: Path) -> pd.DataFrame | None:
    """RUN's Likert answers (RUN/inputs or RUN/likert.csv), with the assistance labels of the statistics."""
    path = input_table(run, "likert")
    if path is None:
        return None
    lk = read_table(path, what="the Likert answers")
    lk["assistance"] = assistance_label(lk.get("stage", pd.Series("", index=lk.index)), lk["assistance"])
    return lk


def _beta_curves_task(run: Path) -> tuple[Callable[..., object], pd.DataFrame, pd.DataFrame | None] | None:
    """`sa fit-beta`'s log-loss-over-β figure (`sa_cli.report.beta_curves`) and its tables in RUN, if any."""
    table = input_table(run, "betas_curves")
    if table is None:
        return None
    betas_path = input_table(run, "betas")
    betas = read_table(betas_path, what="the β table") if betas_path is not None else None
    return plot_beta_curves, read_table(table, what="the β curves"), betas


Task = tuple[str, Callable[..., object], tuple[object, ...]]


def _example_tasks(run: Path, trials: pd.DataFrame, n: int) -> list[tuple[str, list[Task], str]]:
    """Per example trial (:func:`pick_example_ids`): its figure tasks — belief traces (with the control-mode
    bands and goal changes of RUN/examples) and the 3-D path — and a note when RUN/examples lacks it."""
    beliefs_path, preds_path = run / "beliefs.parquet", run / "predictions.parquet"
    if n <= 0 or not beliefs_path.exists():
        return []
    picks = pick_example_ids(trials, n)
    import pyarrow.dataset as ds

    filt = ds.field("trial_id").isin(picks)
    beliefs = ds.dataset(beliefs_path).to_table(filter=filt).to_pandas()
    preds = ds.dataset(preds_path).to_table(filter=filt).to_pandas()
    stored = has_examples(run)
    out = []
    for tid in picks:
        ex = read_example(run, tid) if stored else None
        mode = (ex.t, ex.mode) if ex is not None else None
        changes = list(ex.goal_change_t) if ex is not None else []
        safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in str(tid))
        jobs: list[Task] = [(f"trial_{safe}_beliefs", F.fig_belief_trace, (tid, beliefs, preds, mode, changes))]
        note = ""
        if ex is not None:
            jobs.append((f"trial_{safe}_path3d", F.fig_path_3d,
                         (ex.x, ex.goals, ex.goal_names, f"trial {tid}", int(ex.true_goal[-1]))))
        elif stored:
            note = f"trial {tid} 3-D path and mode bands: not in RUN/examples"
        else:
            note = (f"trial {tid} 3-D path and mode bands: this run has no RUN/examples (made before the example "
                    f"trajectories were stored); `sa stats summarize {run} --force` stores them while the "
                    "recordings are readable")
        out.append((tid, jobs, note))
    return out


def _png_b64(path: Path) -> str:
    return base64.b64encode(path.read_bytes()).decode("ascii")


def _manifest(run: Path) -> dict:
    p = run / "manifest.json"
    if not p.exists():
        return {}
    try:
        return json.loads(p.read_text())
    except ValueError:
        return {"error": "manifest.json is not valid JSON"}


def _fmt_p(p: float) -> str:
    if p is None or not np.isfinite(p):
        return "–"
    return "&lt;&nbsp;.001" if p < 0.001 else f"{p:.3f}"


def _table_html(df: pd.DataFrame, max_rows: int = 200) -> str:
    shown = df.head(max_rows).drop(columns=[c for c in ("test",) if c in df.columns])  # named above the table
    more = f"<p class='note'>{len(df) - max_rows} more rows in the CSV.</p>" if len(df) > max_rows else ""
    table = shown.to_html(index=False, float_format=lambda v: f"{v:.4g}", na_rep="–", border=0, classes="tbl")
    return f"<div style='overflow-x:auto'>{table}</div>{more}"


STAT_SECTIONS = [
    ("inference_anova", "Inference: repeated-measures ANOVA per scenario (method within subject)"),
    ("inference_posthoc", "Inference: pairwise paired t-tests"),
    ("inference_mixed_anova", "Inference: mixed ANOVA (method within × interface between)"),
    ("assistance_anova", "Teleop vs shared autonomy: repeated-measures ANOVA"),
    ("assistance_posthoc", "Teleop vs shared autonomy: pairwise paired t-tests"),
    ("beta_interface_welch", "β* between interfaces: Welch t-test"),
    ("log_beta_interface_welch", "log β* between interfaces: Welch t-test"),
    ("beta_compare_ttest", "Own β* vs ¬β*: paired t-test"),
    ("likert_wilcoxon", "Likert: Wilcoxon signed-rank tests"),
]

CSS = """
body{font-family:system-ui,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;max-width:1200px;color:#222;
 padding:0 1em}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
table.tbl{border-collapse:collapse;font-size:.8em;margin:.5em 0}
table.tbl th,table.tbl td{border:1px solid #ddd;padding:2px 6px;text-align:right}
table.tbl th{background:#f4f4f4}
table.findings th,table.findings td{text-align:left}table.findings td:nth-child(5){white-space:nowrap}
.findings td{font-size:.9em}.ok{background:#e3f6e3}.dir{background:#fff5d6}.no{background:#fbe1e1}
.nt{background:#eee}figure{margin:1em 0}figure img{max-width:100%;border:1px solid #eee}
figcaption{font-size:.85em;color:#555}.note{font-size:.85em;color:#666}
pre{background:#f7f7f7;padding:.8em;overflow:auto;font-size:.75em;max-height:30em}
p.apa{font-family:Georgia,serif;margin:.3em 0 .3em 1em}.warn{background:#fff5d6;padding:.3em .6em;font-size:.85em}
"""


def _html(run: Path, trials: pd.DataFrame, figs: dict[str, str], stats: dict[str, pd.DataFrame], manifest: dict,
          examples: list[tuple[str, list[str]]], res: ReportResult, bmi: str = "", results: str = "") -> str:
    e = html.escape
    name = f"{run.resolve().parent.name}/{run.name}"
    parts = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>sa report — {e(name)}</title>"
             f"<style>{CSS}</style></head><body>",
             f"<h1>Shared-autonomy study report — {e(name)}</h1>",
             f"<p>{len(trials)} trials, {trials['subject'].nunique()} subjects, "
             f"interfaces: {e(', '.join(sorted(map(str, trials['interface'].unique()))))}; "
             f"groups: {e(', '.join(sorted(map(str, trials['group'].unique()))))}. "
             "Inference statistics per scenario (group × interface × change of intent) on subject means over the "
             "stage-one teleoperation trials (<code>[stats] inference_stages</code>; never the β-training trials); "
             "assistance statistics on teleop vs shared-autonomy trials; the tests are named with every table.</p>",
             "<nav><a href='#findings'>Findings</a> · <a href='#results'>Results</a> · "
             "<a href='#figures'>Figures</a> · "
             "<a href='#examples'>Example trials</a> · <a href='#stats'>Statistics</a> · "
             "<a href='#manifest'>Manifest</a></nav>"]
    findings = stats.get("findings")
    parts.append("<h2 id='findings'>Dissertation findings on this run</h2>")
    if findings is not None and len(findings):
        cls = {"reproduced": "ok", "not reproduced": "no", "not tested": "nt"}

        def txt(v: object) -> str:
            return e(str(v)) if isinstance(v, str) else ""

        def num(v: object) -> str:
            return "" if v is None or pd.isna(v) or v == "" else e(f"{int(float(v))}")  # type: ignore[arg-type]

        rows = "".join(
            f"<tr class='{cls.get(r['status'], 'dir')}'><td>{e(str(r['id']))}</td><td style='text-align:left'>"
            f"{txt(r['claim'])}</td><td>{txt(r['scenario'])}</td><td><b>{e(str(r['status']))}</b></td>"
            f"<td style='text-align:left'>{txt(r['test'])}</td><td>{num(r['n'])}</td><td>{_fmt_p(r['p'])}</td>"
            f"<td>{_fmt_p(r['omnibus_p'])}</td><td>{txt(r['direction'])}</td>"
            f"<td style='text-align:left'>{txt(r['source'])}</td>"
            f"<td style='text-align:left'>{txt(r['detail'])}</td></tr>"
            for _, r in findings.iterrows())
        parts.append("<table class='tbl findings'><tr><th>id</th><th>claim</th><th>scenario</th><th>status</th>"
                     "<th>test</th><th>N</th><th>p</th><th>omnibus p</th><th>direction</th><th>source</th>"
                     f"<th>detail</th></tr>{rows}</table>"
                     "<p class='note'>One row per claim × scenario, as the dissertation states each claim. "
                     "Reproduced = the claimed direction and p &lt; .05 with the named test (the largest corrected "
                     "p when a claim compares several pairs); a post-hoc result counts only when its repeated-"
                     "measures ANOVA (omnibus p) is significant; a claim the source makes without a test is "
                     "checked as a direction (no p); direction only = same direction, not significant.</p>")
    if results:
        parts.append(results)
    parts.append("<h2 id='figures'>Figures</h2>")
    for name, caption in CAPTIONS.items():
        if name in figs:
            parts.append(f"<figure id='{name}'><img alt='{e(name)}' src='data:image/png;base64,{figs[name]}'>"
                         f"<figcaption>{e(caption)} (files: figures/{name}.png, .svg)</figcaption></figure>")
    if res.skipped:
        parts.append("<p class='note'>Not drawn: " + "; ".join(e(s) for s in res.skipped) + "</p>")
    parts.append("<h2 id='examples'>Example trials</h2>")
    for tid, names in examples:
        for name in names:
            kind = "belief traces (α dotted, control-mode bands shaded, goal change dashed)" \
                if name.endswith("beliefs") else "3-D end-effector path with goals"
            parts.append(f"<figure><img alt='{e(name)}' src='data:image/png;base64,{figs[name]}'>"
                         f"<figcaption>Trial {e(str(tid))}: {kind}</figcaption></figure>")
    parts.append("<h2 id='stats'>Statistics</h2>")
    for name, title in STAT_SECTIONS:
        df = stats.get(name)
        if df is None or df.empty:
            continue
        test = df["test"].iloc[0] if "test" in df.columns else ""
        parts.append(f"<h3>{e(title)}</h3><p class='note'>Test: {e(str(test))}. Table: stats/{name}.csv</p>")
        parts.append(_table_html(df))
    if bmi:
        parts.append(bmi)
    manifest_text = e(json.dumps(manifest, indent=2)[:20000], quote=False)
    parts.append(f"<h2 id='manifest'>Run manifest</h2><pre>{manifest_text}</pre>")
    parts.append("</body></html>")
    return "\n".join(parts)
