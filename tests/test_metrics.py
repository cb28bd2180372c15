"""Metrics on a tiny run directory whose numbers are worked out by hand."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sa_cli.errors import SchemaError
from sa_cli.stats.metrics import (
    assistance_label,
    assistance_means,
    binned_metrics,
    load_run,
    subject_means,
    trial_metrics,
)


def _trial_row(trial_id: str, subject: str, coi: bool, stage: str = "shared", assistance: str = "rbii2",
               **kw: float) -> dict:
    row = dict(trial_id=trial_id, source=f"{trial_id}.mcap", study="s", subject=subject, group="uninjured",
               interface="joystick3", task="task1", trial=1, stage=stage, assistance=assistance,
               change_of_intent=coi, n_goals=2, goal_names='["a", "b"]', n_steps=5, duration_s=4.0,
               completion_time_s=4.0, mode_switches=2, path_length_m=0.5, time_assisted_s=1.0, beta=1.0)
    row.update(kw)
    return row


def make_run(tmp: Path) -> Path:
    """Two trials × two methods, five steps at t = 0..4 s (frac = t/4)."""
    trials = pd.DataFrame([_trial_row("T1", "s1", False), _trial_row("T2", "s1", True, stage="teleop",
                                                                     assistance="none", completion_time_s=8.0,
                                                                     mode_switches=6)])
    rows = []
    t = np.arange(5.0)
    spec = {
        # T1, true goal 0 throughout
        ("T1", "rbii2"): dict(true=[0] * 5, pred=[1, 0, 1, 0, 0], conf=[0.1, 0.5, 0.4, 0.2, 0.9],
                              p_true=[0.5, 0.7, 0.3, 0.6, 0.95], alpha=[0, 0.2, 0.1, 0, 0.7]),
        ("T1", "amnesic"): dict(true=[0] * 5, pred=[0] * 5, conf=[0.5] * 5, p_true=[np.nan] * 5, alpha=[0] * 5),
        # T2, change of intent at step 2: true goal 0,0,1,1,1
        ("T2", "rbii2"): dict(true=[0, 0, 1, 1, 1], pred=[0, 0, 0, 1, 1], conf=[0.4] * 5,
                              p_true=[0.6, 0.8, 0.2, 0.5, 0.9], alpha=[0.1] * 5),
        ("T2", "amnesic"): dict(true=[0, 0, 1, 1, 1], pred=[0, 0, 0, 0, 0], conf=[0.2] * 5,
                                p_true=[np.nan] * 5, alpha=[0] * 5),
    }
    for (tid, method), s in spec.items():
        for k in range(5):
            pt = s["p_true"][k]
            conf = s["conf"][k]
            label = ("uncertain" if conf <= 0.3 else
                     "correct_confident" if s["pred"][k] == s["true"][k] else "incorrect_confident")
            rows.append(dict(trial_id=tid, method=method, step=k, t=t[k], frac=t[k] / 4.0, true_goal=s["true"][k],
                             pred_goal=s["pred"][k], confidence=conf, alpha=s["alpha"][k], p_true=pt,
                             logloss=-math.log(pt) if np.isfinite(pt) else np.nan, label=label))
    run = tmp / "run"
    run.mkdir()
    trials.to_parquet(run / "trials.parquet")
    pd.DataFrame(rows).to_parquet(run / "predictions.parquet")
    return run


def test_trial_metrics_by_hand(tmp_path):
    trials, preds = load_run(make_run(tmp_path))
    m = trial_metrics(trials, preds).set_index(["trial_id", "method"])
    r = m.loc[("T1", "rbii2")]
    # confident (C > 0.3): steps 1, 2, 4; correct among them: 1, 4; wrong: 2; uncertain: 0, 3
    assert r["pct_correct_confident"] == pytest.approx(40.0)
    assert r["pct_uncertain"] == pytest.approx(40.0)
    assert r["pct_incorrect_confident"] == pytest.approx(20.0)
    assert r["mean_logloss"] == pytest.approx(-np.mean(np.log([0.5, 0.7, 0.3, 0.6, 0.95])))
    assert r["time_to_stable_correct_s"] == 3.0  # correct from step 3 on (step 2 wrong)
    assert r["replay_time_alpha_s"] == pytest.approx(3.0)  # alpha > 0 on steps 1, 2, 4, each 1 s
    assert r["completion_time_s"] == 4.0 and r["mode_switches"] == 2
    a = m.loc[("T1", "amnesic")]
    assert a["pct_correct_confident"] == 100.0 and np.isnan(a["mean_logloss"]) and not a["probabilistic"]
    assert a["time_to_stable_correct_s"] == 0.0
    # change of intent: scored against the piecewise true goal
    c = m.loc[("T2", "rbii2")]
    assert c["pct_correct_confident"] == pytest.approx(80.0)
    assert c["pct_incorrect_confident"] == pytest.approx(20.0)
    assert c["time_to_stable_correct_s"] == 3.0
    assert m.loc[("T2", "amnesic")]["pct_uncertain"] == 100.0
    assert np.isnan(m.loc[("T2", "amnesic")]["time_to_stable_correct_s"])  # never correct at the end


def test_binned_metrics_by_hand(tmp_path):
    trials, preds = load_run(make_run(tmp_path))
    b = binned_metrics(trials, preds, n_bins=2)
    r = b[(b.trial_id == "T1") & (b.method == "rbii2")].set_index("bin")
    # frac 0, .25 -> bin 0; .5, .75, 1.0 -> bin 1 (the last bin includes frac = 1)
    assert list(r["n_steps"]) == [2, 3]
    assert r.loc[0, "pct_correct_confident"] == pytest.approx(50.0)  # step 1
    assert r.loc[1, "pct_correct_confident"] == pytest.approx(100 / 3)  # step 4
    assert r.loc[0, "mean_logloss"] == pytest.approx(-np.mean(np.log([0.5, 0.7])))
    assert list(r["frac_mid"]) == [0.25, 0.75]
    assert len(binned_metrics(trials, preds)) == 2 * 2 * 5  # 10 bins, 5 steps -> 5 bins used


def test_subject_and_assistance_means(tmp_path):
    trials, preds = load_run(make_run(tmp_path))
    s = subject_means(trial_metrics(trials, preds))
    assert set(s.columns) >= {"subject", "group", "interface", "change_of_intent", "method", "n_trials"}
    # inference statistics on stage-one teleop trials only (§6.6.3.1): T2 (teleop, change) × 2 methods
    assert len(s) == 2 and set(s["change_of_intent"]) == {True}
    s = subject_means(trial_metrics(trials, preds), inference_stages=("teleop", "shared"))
    assert len(s) == 4  # 1 subject × 2 conditions × 2 methods
    a = assistance_means(trials).set_index("assistance")
    assert a.loc["teleop", "completion_time_s"] == 8.0 and a.loc["rbii2", "mode_switches"] == 2
    lab = assistance_label(pd.Series(["teleop", "shared", "shared"]), pd.Series(["none", "RBII-1", "rbii2"]))
    assert list(lab) == ["teleop", "rbii1", "rbii2"]


def test_missing_tables_are_schema_errors(tmp_path):
    with pytest.raises(SchemaError, match="missing"):
        load_run(tmp_path)
    run = make_run(tmp_path)
    pd.read_parquet(run / "predictions.parquet").drop(columns=["confidence"]).to_parquet(run / "predictions.parquet")
    with pytest.raises(SchemaError, match="confidence"):
        load_run(run)
