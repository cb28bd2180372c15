"""Figures and report.html: existence and content (axes, labels, number of series), not pixels."""

from __future__ import annotations

import json
import re

import numpy as np
import pandas as pd
import pytest
from test_stats_summarize import make_study_run

from sa_cli.cli import main
from sa_cli.errors import OutputExistsError
from sa_cli.report import figures as F
from sa_cli.report.html import build_report


class _Res:
    def __init__(self, out: dict) -> None:
        from pathlib import Path

        self.html = Path(out["report"])
        self.figures = [Path(p) for p in out["figures"]]


@pytest.fixture(scope="module")
def reported(tmp_path_factory):
    run = make_study_run(tmp_path_factory.mktemp("rep"), n_subjects=8, n_steps=40)
    human = pd.DataFrame({"trial_id": ["s00-t03"] * 4, "subject": "s00", "observer": ["O1", "O2", "O1", "O2"],
                          "t": [1.0, 1.0, 9.0, 9.0], "frac": [0.1, 0.1, 0.9, 0.9], "true_goal": "cup",
                          "answer": ["", "cup", "cup", "bottle"], "correct": [False, True, True, False],
                          "unsure": [True, False, False, False]})
    (run / "metrics").mkdir()
    human.to_csv(run / "metrics" / "human_inference.csv", index=False)
    capture = pytest.MonkeyPatch()
    lines: list[str] = []
    capture.setattr("typer.echo", lambda msg="", **_k: lines.append(str(msg)))
    try:
        with pytest.raises(SystemExit) as exc:  # through the CLI: `sa report RUN --json`
            main(["report", str(run), "--examples", "1", "--json"])
    finally:
        capture.undo()
    assert exc.value.code == 0
    return run, _Res(json.loads("\n".join(lines)))


def _lines(ax) -> int:
    return len([ln for ln in ax.get_lines() if ln.get_label() and not ln.get_label().startswith("_")])


def test_report_files_and_html(reported):
    run, res = reported
    assert res.html == run / "report.html" and res.html.exists()
    names = {p.stem for p in res.figures}
    for stem in ("fig6_5_human_vs_autonomy", "fig6_6_correct_confident", "fig6_7_logloss_curve",
                 "fig6_8_logloss_bars", "fig6_9_beta_compare", "fig6_10_assistance", "fig6_11_likert"):
        assert stem in names
        assert (run / "figures" / f"{stem}.png").stat().st_size > 1000
        assert (run / "figures" / f"{stem}.svg").read_text().lstrip().startswith("<?xml")
    assert any(n.endswith("_beliefs") for n in names)
    text = res.html.read_text()
    # self-contained: every figure embedded, no external references
    assert len(re.findall(r"src='data:image/png;base64,", text)) == len(res.figures) // 2
    assert "http://" not in text.replace("http://www.w3.org", "") and "<link" not in text
    for fid in ("F1", "F2", "F3", "F4", "F5", "F6", "F7"):
        assert f"<td>{fid}</td>" in text
    assert "Bonferroni" in text and "Welch t-test" in text and "Wilcoxon signed-rank" in text
    assert "Run manifest" in text and '"synthetic"' in text


def test_report_refuses_overwrite_and_bad_run(reported, tmp_path, capsys):
    run, _ = reported
    with pytest.raises(OutputExistsError):
        build_report(run)
    with pytest.raises(SystemExit) as exc:
        main(["report", str(tmp_path)])
    assert exc.value.code == 2 and "trials.parquet" in capsys.readouterr().err


def test_curve_figures_content(reported):
    run, _ = reported
    binned = pd.read_parquet(run / "metrics" / "binned_metrics.parquet")
    fig = F.fig_correct_confident(binned)
    axes = fig.get_axes()
    assert len(axes) == 4  # (no change, change) × uninjured × {joystick3, snp}, as Fig 6.6 splits them
    assert [ax.get_title() for ax in axes] == ["Joystick · uninjured · no change", "Sip-N-Puff · uninjured · no change",
                                               "Joystick · uninjured · change of intent",
                                               "Sip-N-Puff · uninjured · change of intent"]
    for ax in axes:
        assert _lines(ax) == 4
        assert ax.get_ylim() == (0, 100)
    assert all("fraction" in ax.get_xlabel() for ax in axes[2:])
    assert "%" in axes[0].get_ylabel()
    assert {t.get_text() for t in axes[1].get_legend().get_texts()} == {"Amnesic", "Memory-based", "RBII-1",
                                                                       "RBII-2"}
    # consistent colours: a method has the same colour in every panel
    colors = {ln.get_label(): ln.get_color() for ax in axes for ln in ax.get_lines()}
    assert colors["RBII-2"] == F.METHOD_COLORS["rbii2"]
    ll = F.fig_logloss_curve(binned)
    assert all(_lines(ax) == 3 for ax in ll.get_axes())  # Amnesic has no log-loss
    assert "nats" in ll.get_axes()[0].get_ylabel()


def test_bar_figures_content(reported):
    run, _ = reported
    sm = pd.read_parquet(run / "metrics" / "subject_means.parquet")
    ph = pd.read_csv(run / "stats" / "inference_posthoc.csv")
    fig = F.fig_logloss_bars(sm, ph)
    visible = [ax for ax in fig.get_axes() if ax.get_visible()]
    assert len(visible) == 4  # 2 interfaces × 2 change-of-intent conditions
    for ax in visible:
        assert len(ax.patches) == 3
        assert [t.get_text() for t in ax.get_xticklabels()] == ["Memory-based", "RBII-1", "RBII-2"]
    # one bracket (a 4-point line) per significant post-hoc pair
    sig = ph[(ph.dv == "mean_logloss") & ph.stars.isin(["*", "**", "***"]) & ph.omnibus_significant]
    brackets = sum(len([ln for ln in ax.get_lines() if len(ln.get_xdata()) == 4]) for ax in visible)
    assert brackets == len(sig) > 0
    am = pd.read_parquet(run / "metrics" / "assistance_means.parquet")
    fa = F.fig_assistance(am)
    axes = fa.get_axes()
    assert len(axes) == 4 and axes[0].get_ylabel() == "completion time (s)"  # uninjured × 2 interfaces, 2 rows
    assert axes[1].get_ylabel() == "completion time (s)" and "mode switches" in axes[2].get_ylabel()
    assert [t.get_text() for t in axes[0].get_xticklabels()] == ["Teleop", "RBII-1", "RBII-2"]
    bc = pd.read_csv(run / "betas_compare.csv")
    fb = F.fig_beta_compare(bc, "logloss_own", "logloss_other")
    ax = fb.get_axes()[0]
    assert len(ax.containers) == 2 and len(ax.patches) == 2 * len(bc)
    assert "nats" in ax.get_ylabel()


def test_likert_and_traces(reported):
    run, _ = reported
    lk = pd.read_csv(run / "likert.csv")
    fig = F.fig_likert(lk)
    axes = fig.get_axes()
    assert len(axes) == 2 and all(ax.get_xlabel() == "answers (%)" for ax in axes)
    values = sorted(lk["answer"].unique())
    assert len(axes[0].containers) == values[-1] - values[0] + 1
    # byte-reproducible files (fixed SVG ids, no date)
    a = F.save_figure(F.fig_likert(lk), run / "repro_a", "likert")
    b = F.save_figure(F.fig_likert(lk), run / "repro_b", "likert")
    assert [p.read_bytes() for p in a] == [p.read_bytes() for p in b]
    beliefs = pd.read_parquet(run / "beliefs.parquet")
    preds = pd.read_parquet(run / "predictions.parquet")
    ft = F.fig_belief_trace("s00-t04", beliefs, preds, mode=(np.arange(12.0), np.repeat([0, 1, 2], 4)),
                            goal_changes=[5.0])
    main_axes = [ax for ax in ft.get_axes() if ax.get_ylabel().startswith(("belief", "score"))]
    assert len(main_axes) == 4
    assert all(_lines(ax) == 2 for ax in main_axes)  # one line per goal
    assert main_axes[0].get_ylabel().startswith("score")  # Amnesic: a score, not a probability
    assert len(main_axes[1].patches) == 3  # three mode bands
    assert main_axes[-1].get_xlabel() == "time (s)"
    x = np.c_[np.linspace(0, 0.3, 20), np.linspace(0, 0.1, 20), np.full(20, 0.2)]
    goals = np.array([[0.3, 0.1, 0.2, 0, 0, 0, 1], [0.3, -0.2, 0.2, 0, 0, 0, 1.0]])
    fp = F.fig_path_3d(x, goals, ["cup", "bottle"], true_goal=0)
    ax3 = fp.get_axes()[0]
    assert ax3.get_xlabel() == "x (m)" and ax3.get_zlabel() == "z (m)"
    assert len(ax3.collections) == 3  # start + two goals


def test_human_vs_autonomy_shares(reported):
    run, _ = reported
    human = pd.read_csv(run / "metrics" / "human_inference.csv")
    binned = pd.read_parquet(run / "metrics" / "binned_metrics.parquet")
    shares = F.human_vs_autonomy_shares(human, binned)
    h = shares[shares.agent == "human"].set_index("frac_mid")
    assert h.loc[0.15, "pct_correct_confident"] == 50 and h.loc[0.15, "pct_uncertain"] == 50
    assert h.loc[0.95, "pct_incorrect_confident"] == 50
    assert set(shares.agent) == {"human", "amnesic", "memory", "rbii1", "rbii2"}


def test_report_same_bytes_with_one_or_two_workers(reported, tmp_path):
    """One pool draws the chapter, example and results-section figures: with 1 or 2 workers (spawned, in any
    order of completion) every file and report.html are byte-identical, and the results figures are listed."""
    import hashlib

    run, _res = reported
    digests = []
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        res = build_report(run, out, workers=workers)
        assert any(p.stem.startswith("results_") for p in res.figures)
        assert len({p.name for p in res.figures}) == len(res.figures) == len(list((out / "figures").iterdir()))
        digests.append({p.relative_to(out).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
                        for p in sorted(out.rglob("*")) if p.is_file()})
    assert digests[0] == digests[1] and "report.html" in digests[0]
