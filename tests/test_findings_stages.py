"""Which trials the inference statistics use (§6.6.3.1): stage-one teleop, never the β-training trials.

A hand-built run where the stage-two (shared-autonomy) and training trials would change every
inference mean shows that they do not; and `sa stats summarize` on a design with one assistance level
(a replay of real teleoperation bags) says what it skipped instead of failing, writing nothing half.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sa_cli.cli import main
from sa_cli.config import StatsConfig
from sa_cli.errors import SchemaError
from sa_cli.pipelines.summarize import summarize_run
from sa_cli.report import figures as F
from sa_cli.stats.metrics import binned_metrics, load_run, subject_means, trial_metrics

#: stage → (share of correct & confident steps, p_true): teleop trials are the only ones that count.
QUALITY = {"training": (0.0, 0.05), "teleop": (1.0, 0.9), "shared": (0.0, 0.05)}


def make_run(tmp: Path, stages: tuple[str, ...] = ("training", "teleop", "shared"), n_subjects: int = 3,
             n_steps: int = 10) -> Path:
    """Per subject, one trial per stage × change of intent; rbii2 and amnesic predictions."""
    rows, preds = [], []
    t = np.arange(n_steps, dtype=float)
    for s in range(n_subjects):
        for stage in stages:
            for coi in (False, True):
                tid = f"s{s}-{stage}-{int(coi)}"
                assistance = "rbii2" if stage == "shared" else "none"
                rows.append(dict(trial_id=tid, source=f"{tid}.mcap", study="x", subject=f"s{s}", group="uninjured",
                                 interface="joystick3", task="task1", trial=1, stage=stage, assistance=assistance,
                                 change_of_intent=coi, n_goals=2, goal_names='["a", "b"]', n_steps=n_steps,
                                 duration_s=t[-1], completion_time_s=30.0 + (5 if stage == "teleop" else 0) + s,
                                 mode_switches=4 + s, path_length_m=0.5, time_assisted_s=0.0, beta=1.0))
                good, p_true = QUALITY[stage]
                for method in ("amnesic", "rbii2"):
                    for k in range(n_steps):
                        right = good > 0
                        preds.append(dict(trial_id=tid, method=method, step=k, t=t[k], frac=t[k] / t[-1],
                                          true_goal=0, pred_goal=0 if right else 1, confidence=0.8, alpha=0.0,
                                          p_true=p_true if method == "rbii2" else np.nan,
                                          logloss=-np.log(p_true) if method == "rbii2" else np.nan, label=""))
    run = tmp / "run"
    run.mkdir(parents=True)
    pd.DataFrame(rows).to_parquet(run / "trials.parquet")
    pd.DataFrame(preds).to_parquet(run / "predictions.parquet")
    (run / "manifest.json").write_text(json.dumps({"command": ["test"], "inputs": []}))
    return run


def test_stage_two_and_training_trials_do_not_change_the_inference_means(tmp_path):
    trials, preds = load_run(make_run(tmp_path))
    tm = trial_metrics(trials, preds)
    sm = subject_means(tm)
    # only the teleop trials: every step correct & confident, log-loss −ln 0.9
    assert len(sm) == 3 * 2 * 2 and (sm["n_trials"] == 1).all()
    assert (sm["pct_correct_confident"] == 100.0).all()
    rb = sm[sm["method"] == "rbii2"]
    assert np.allclose(rb["mean_logloss"], -np.log(0.9))
    # with the shared-autonomy trials pooled in (what the code did before) the means would halve
    pooled = subject_means(tm, inference_stages=("teleop", "shared"))
    assert (pooled["pct_correct_confident"] == 50.0).all() and (pooled["n_trials"] == 2).all()
    # the β-training stage is never scored, even when named
    with_training = subject_means(tm, inference_stages=("teleop", "training"))
    assert (with_training["pct_correct_confident"] == 100.0).all()
    assert tm.groupby("stage")["inference"].all().to_dict() == {"shared": False, "teleop": True, "training": False}


def test_fig_6_6_curves_exclude_training_and_shared_trials(tmp_path):
    trials, preds = load_run(make_run(tmp_path))
    binned = binned_metrics(trials, preds)
    assert set(binned.loc[binned["inference"], "stage"]) == {"teleop"}
    fig = F.fig_correct_confident(binned)
    axes = fig.get_axes()
    assert [ax.get_title() for ax in axes] == ["Joystick · uninjured · no change",
                                               "Joystick · uninjured · change of intent"]
    for ax in axes:
        for line in ax.get_lines():
            assert np.allclose(line.get_ydata(), 100.0)  # the training / shared trials (0 %) are not in the curve


def test_summarize_uses_the_configured_stages(tmp_path):
    run = make_run(tmp_path)
    res = summarize_run(run)
    sm = pd.read_csv(run / "metrics" / "subject_means.csv")
    assert (sm["pct_correct_confident"] == 100.0).all()
    summary = json.loads((run / "stats" / "summary.json").read_text())
    assert summary["stats"] == {"inference_stages": ["teleop"], "beta_stage": "training"}
    assert res.findings["id"].nunique() == 17
    cfg = tmp_path / "stats.toml"
    cfg.write_text('[stats]\ninference_stages = ["teleop", "shared"]\n')
    summarize_run(run, config_path=cfg, force=True)
    assert (pd.read_csv(run / "metrics" / "subject_means.csv")["pct_correct_confident"] == 50.0).all()
    summarize_run(run, stats_config=StatsConfig(inference_stages=("shared",)), force=True)
    assert (pd.read_csv(run / "metrics" / "subject_means.csv")["pct_correct_confident"] == 0.0).all()


def test_one_assistance_level_summarizes_and_says_what_it_skipped(tmp_path, capsys):
    run = make_run(tmp_path, stages=("teleop",))  # like a replay of real teleoperation bags
    with pytest.raises(SystemExit) as exc:
        main(["stats", "summarize", str(run)])
    assert exc.value.code == 0
    err = capsys.readouterr().err
    assert "one assistance level" in err and "teleop" in err
    f = pd.read_csv(run / "stats" / "findings.csv")
    f12 = f[f["id"] == "F12"]
    assert (f12["status"] == "not tested").all() and f12["detail"].str.contains("one assistance level").all()
    assert not (run / "stats" / "assistance_anova.csv").exists()
    assert (run / "stats" / "inference_anova.csv").exists()


def test_no_inference_trials_is_said_and_a_bad_input_writes_nothing(tmp_path, capsys):
    run = make_run(tmp_path, stages=("shared",))
    res = summarize_run(run)
    assert any("no inference trials" in m and "shared" in m for m in res.failures)
    assert (res.findings[res.findings["id"] == "F1"]["status"] == "not tested").all()
    run2 = make_run(tmp_path / "b")
    bad = tmp_path / "likert.csv"
    bad.write_text("subject,answer\ns0,3\n")  # no question / assistance columns
    with pytest.raises(SchemaError, match="question"):
        summarize_run(run2, likert=bad)
    assert not (run2 / "metrics").exists() and not (run2 / "stats").exists()
