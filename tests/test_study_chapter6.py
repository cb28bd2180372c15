"""The chapter-6 analysis through the study analysis core.

* `sa stats summarize` aggregates (``aggregate_cells``) and tests (``test_cells``) with `sa_cli.study.analysis`;
  its tables are byte-identical to those of the implementation it replaced (kept below as the reference:
  the subject × cell means as a plain pandas groupby written out here — ``subject_means`` /
  ``assistance_means`` now wrap ``aggregate_cells`` themselves, so comparing with them would compare the
  code with itself — and per-scenario ``anova_by`` + ``pairwise_ttests``), on the hand-built run of
  test_stats_summarize.
* ``data/studies/chapter6.toml`` reads a tiny `sa simulate study` with `sa study analyze`'s loader: each
  trial's duration and mode switches equal the recording read by `sa_cli.replay.load_trials` and the metric
  definitions of `sa_cli.stats.metrics`; the mixed ANOVA equals pingouin on the cell table.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pingouin as pg
import pytest
from test_stats_summarize import make_study_run

from sa_cli.outputs import write_table
from sa_cli.pipelines.findings import ALPHA, omnibus_p
from sa_cli.pipelines.summarize import summarize_run
from sa_cli.stats.anova import anova_by
from sa_cli.stats.metrics import METRIC_COLUMNS, mode_switches
from sa_cli.stats.posthoc import pairwise_ttests

ROOT = Path(__file__).resolve().parents[1]
SCEN = ["group", "interface", "change_of_intent"]


def _reference_tests(d: pd.DataFrame, dv: str, within: str, keys: list[str]) -> tuple[pd.DataFrame, list]:
    """The per-scenario ANOVA and Bonferroni post-hoc of summarize before the study core (reference)."""
    table, _ = anova_by(d, keys, dv, within, "subject")
    table = table.assign(dv=dv)
    om = table[[*keys, "dv"]].copy()
    om["omnibus_p"] = [omnibus_p(table.iloc[[i]]) for i in range(len(table))]
    posts = []
    for key, part in d.dropna(subset=[dv]).groupby(keys, observed=True, sort=True):
        if part[within].nunique() < 2:
            continue
        ph = pairwise_ttests(part, dv, within, "subject", padjust="bonferroni")
        for col, val in zip(keys, key, strict=True):
            ph[col] = val
        ph = ph.assign(dv=dv).merge(om, on=[*keys, "dv"], how="left")
        ph["omnibus_significant"] = ph["omnibus_p"] < ALPHA
        posts.append(ph)
    return table, posts


def _groupby_means(t: pd.DataFrame, keys: list[str], cols: list[str]) -> pd.DataFrame:
    """Reference cell table by hand: ``n_trials`` then the mean of each column per ``keys``, sorted."""
    g = t.groupby(keys, observed=True, sort=True)
    out = g[cols].mean()
    out.insert(0, "n_trials", g.size())
    return out.reset_index()


def _reference_subject_means(tm: pd.DataFrame) -> pd.DataFrame:
    """Inference trials: stage-one teleop, never β training (the default [stats] stages)."""
    return _groupby_means(tm[tm["stage"] == "teleop"], ["subject", *SCEN, "method"], METRIC_COLUMNS)


def _reference_assistance_means(trials: pd.DataFrame) -> pd.DataFrame:
    """Every non-training trial; teleop when the stage is teleop or no assistance, else e.g. RBII-1 → rbii1."""
    t = trials[trials["stage"] != "training"].copy()
    a = t["assistance"].fillna("").astype(str).str.lower().str.replace("-", "", regex=False)
    t["assistance"] = a.where(~((t["stage"] == "teleop") | a.isin(["", "none", "teleop"])), "teleop")
    cols = ["completion_time_s", "mode_switches", "path_length_m", "time_assisted_s"]
    return _groupby_means(t, ["subject", "group", "interface", "assistance"], cols)


def _front(df: pd.DataFrame) -> pd.DataFrame:
    first = [c for c in ["dv", *SCEN] if c in df.columns]
    return df[first + [c for c in df.columns if c not in first]]


def _same_bytes(df: pd.DataFrame, written: Path, tmp: Path) -> None:
    ref = write_table(df, tmp / f"ref_{written.name}", force=True)
    assert ref.read_bytes() == written.read_bytes(), written.name


def test_summarize_tables_equal_the_pre_core_implementation(tmp_path: Path) -> None:
    run = make_study_run(tmp_path)
    summarize_run(run)
    trials = pd.read_parquet(run / "trials.parquet")
    tm = pd.read_parquet(run / "metrics" / "trial_metrics.parquet")
    sm = _reference_subject_means(tm)
    am = _reference_assistance_means(trials)
    assert len(sm) > 0 and len(am) > 0
    _same_bytes(sm, run / "metrics" / "subject_means.csv", tmp_path)
    _same_bytes(am, run / "metrics" / "assistance_means.csv", tmp_path)
    anovas, posts = [], []
    for dv in ("pct_correct_confident", "mean_logloss"):
        d = sm.dropna(subset=[dv]) if dv == "mean_logloss" else sm
        table, ph = _reference_tests(d, dv, "method", SCEN)
        anovas.append(table)
        posts += ph
    _same_bytes(_front(pd.concat(anovas, ignore_index=True)), run / "stats" / "inference_anova.csv", tmp_path)
    _same_bytes(_front(pd.concat(posts, ignore_index=True)), run / "stats" / "inference_posthoc.csv", tmp_path)
    mixed = []
    for dv in ("pct_correct_confident", "mean_logloss"):
        d = sm.dropna(subset=[dv]) if dv == "mean_logloss" else sm
        table, _ = anova_by(d, ["group", "change_of_intent"], dv, "method", "subject", between="interface")
        mixed.append(table.assign(dv=dv))
    _same_bytes(_front(pd.concat(mixed, ignore_index=True)), run / "stats" / "inference_mixed_anova.csv", tmp_path)
    anovas, posts = [], []
    for dv in ("completion_time_s", "mode_switches"):
        table, ph = _reference_tests(am, dv, "assistance", ["group", "interface"])
        anovas.append(table)
        posts += ph
    _same_bytes(_front(pd.concat(anovas, ignore_index=True)), run / "stats" / "assistance_anova.csv", tmp_path)
    _same_bytes(_front(pd.concat(posts, ignore_index=True)), run / "stats" / "assistance_posthoc.csv", tmp_path)


TINY_DESIGN = """
[study]
name = "tiny"

[[groups]]
group = "uninjured"
interface = "joystick3"
n = 2

[[groups]]
group = "uninjured"
interface = "snp"
n = 2

[protocol]
training_repetitions = 1
tasks = ["task2"]

[user]
max_trial_s = 30.0

[human_inference]
observers = 1
"""


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from sa_cli.sim.study import simulate_study

    base = tmp_path_factory.mktemp("ch6")
    design = base / "tiny.toml"
    design.write_text(TINY_DESIGN)
    simulate_study(base / "study", design=design, seed=0, workers=1)
    return base / "study" / "logs"


def test_chapter6_study_file_reads_the_simulated_study(tiny_study: Path, monkeypatch: pytest.MonkeyPatch,
                                                        tmp_path: Path) -> None:
    from sa_cli.parallel import ExecutorConfig
    from sa_cli.pipelines.study import analyze_study, load
    from sa_cli.replay import load_trials

    monkeypatch.setenv("SA_CACHE_DIR", str(tmp_path / "cache"))
    study = load(ROOT / "data" / "studies" / "chapter6.toml", root=tiny_study)
    run = analyze_study(study, ExecutorConfig(workers=1))
    trials = run.data.trials
    n_task = len([p for p in tiny_study.glob("*.mcap") if "_task" in p.name])
    assert len(trials) == n_task and not run.data.problems
    assert set(trials["assistance"]) == {"teleop", "rbii1", "rbii2"}
    for _, row in trials.iterrows():
        (tr,) = load_trials(tiny_study / row["session"], cache_dir=tmp_path / "cache")
        assert row["assistance"] == ("teleop" if tr.info.assistance == "none" else tr.info.assistance)
        assert row["interface"] == tr.info.interface
        assert row["duration_s"] == pytest.approx(float(tr.t[-1] - tr.t[0]), abs=1e-9)
        assert row["mode_messages"] == mode_switches(tr.mode) + 1
        assert row["success"] == float(any(e.kind == "goal_reached" for e in tr.events))
    # the mixed ANOVA (assistance within × interface between) equals pingouin on the cell table
    cells = run.results.cells
    aov = run.results.metrics["duration_s"].anova
    ref = pg.mixed_anova(cells, dv="duration_s", within="assistance", between="interface", subject="subject")
    for effect, src in (("assistance", "assistance"), ("interface", "interface")):
        ours = aov[aov["effect"] == effect].iloc[0]
        theirs = ref[ref["Source"] == src].iloc[0]
        assert ours["F"] == pytest.approx(theirs["F"], rel=1e-9)
        assert ours["p_unc"] == pytest.approx(theirs["p_unc"], rel=1e-9)
    # mode_messages = mode switches + 1 in every trial: its tests are those of mode switches
    shifted = cells.assign(mode_switches=cells["mode_messages"] - 1.0)
    ms = pg.mixed_anova(shifted, dv="mode_switches", within="assistance", between="interface", subject="subject")
    ours = run.results.metrics["mode_messages"].anova
    assert ours[ours["effect"] == "assistance"].iloc[0]["F"] == pytest.approx(
        ms[ms["Source"] == "assistance"].iloc[0]["F"], rel=1e-9)


def test_report_results_section_prints_the_summarize_tests(tmp_path: Path) -> None:
    """`sa report`'s results section: per scenario the APA line of the same ANOVA as stats/*_anova.csv, the
    descriptives (n, M, SD, 95 % CI, Mdn, IQR) and the post-hoc table, formatted by sa_cli.report.results."""
    import html

    from sa_cli.report.html import results_section
    from sa_cli.report.results import apa_anova

    run = make_study_run(tmp_path)
    summarize_run(run)
    section = results_section(run, pd.read_parquet(run / "trials.parquet"),
                              pd.read_parquet(run / "metrics" / "trial_metrics.parquet"))
    for name in ("inference_anova", "assistance_anova"):
        table = pd.read_csv(run / "stats" / f"{name}.csv")
        assert len(table)
        for _, row in table.iterrows():
            assert html.escape(apa_anova(row.to_dict())) in section, (name, row["dv"])
    for head in ("<th>M</th>", "<th>SD</th>", "<th>95% CI</th>", "<th>Mdn</th>", "<th>IQR</th>", "<th>d_z</th>"):
        assert head in section
    assert section.count("uninjured · joystick3 · change (") == 2  # headings: correct & confident, log-loss
