"""`sa stats summarize` / `sa stats anova` on a synthetic run directory built here.

The synthetic run is *test data*, built to have known effects (the dissertation's directions); it
checks that the pipeline finds effects that are there and writes every table, not the science.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sa_cli.cli import main
from sa_cli.errors import OutputExistsError
from sa_cli.pipelines.summarize import FINDINGS, summarize_run

METHODS = ["amnesic", "memory", "rbii1", "rbii2"]
QUALITY = {"amnesic": 0.2, "memory": 0.6, "rbii1": 0.7, "rbii2": 0.85}  # chance of a correct confident step


def make_study_run(tmp: Path, seed: int = 0, n_subjects: int = 8, n_steps: int = 20) -> Path:
    """A run directory with trials/predictions/beliefs parquet + betas, betas_compare, likert CSVs."""
    rng = np.random.default_rng(seed)
    run = tmp / "run"
    run.mkdir(parents=True)
    trials, preds, beliefs, likert = [], [], [], []
    betas = []
    for s in range(n_subjects):
        subject = f"s{s:02d}"
        interface = "joystick3" if s % 2 == 0 else "snp"
        skill = rng.normal(0, 0.05)
        beta = float(np.exp(rng.normal(1.0 if interface == "joystick3" else -0.5, 0.3)))
        own = 0.5 + rng.normal(0, 0.03)
        betas.append({"subject": subject, "group": "uninjured", "interface": interface, "beta": beta,
                      "logloss": own, "n_trials": 4, "n_steps": 80, "ci_low": beta / 2, "ci_high": beta * 2,
                      "at_bound": False, "logloss_other": own + 0.1 + abs(rng.normal(0, 0.03))})
        k = 0
        for stage, assistance in [("training", "none"), ("teleop", "none"), ("shared", "rbii1"), ("shared", "rbii2")]:
            for coi in (False, True):
                k += 1
                tid = f"{subject}-t{k:02d}"
                base = {"teleop": 30.0, "none": 30.0, "rbii1": 25.0, "rbii2": 20.0}[assistance]
                switches = {"none": 12, "rbii1": 9, "rbii2": 6}[assistance]
                n_goals = 2
                true = np.zeros(n_steps, int)
                if coi:
                    true[n_steps // 2:] = 1
                trials.append(dict(trial_id=tid, source=f"{tid}.mcap", study="synthetic", subject=subject,
                                   group="uninjured", interface=interface, task="task1", trial=k, stage=stage,
                                   assistance=assistance, change_of_intent=coi, n_goals=n_goals,
                                   goal_names=json.dumps(["cup", "bottle"]), n_steps=n_steps,
                                   duration_s=base + rng.normal(0, 1), completion_time_s=base + rng.normal(0, 1),
                                   mode_switches=int(switches + rng.integers(-1, 2)), path_length_m=0.6,
                                   time_assisted_s=0.0 if assistance == "none" else 10.0, beta=beta))
                t = np.linspace(0, 10, n_steps)
                for method in METHODS:
                    q = QUALITY[method] + skill - (0.25 if coi and method == "memory" else 0.0)
                    good = rng.random(n_steps) < q
                    conf = np.where(good, rng.uniform(0.4, 1.0, n_steps), rng.uniform(0.0, 0.6, n_steps))
                    pred = np.where(good, true, rng.integers(0, n_goals, n_steps))
                    p_true = np.clip(np.where(good, 0.5 + conf / 2, 0.5 - conf / 2), 1e-3, 1)
                    prob = method != "amnesic"
                    for j in range(n_steps):
                        preds.append(dict(trial_id=tid, method=method, step=j, t=t[j], frac=t[j] / t[-1],
                                          true_goal=true[j], pred_goal=pred[j], confidence=conf[j],
                                          alpha=max(0.0, conf[j] - 0.3), p_true=p_true[j] if prob else np.nan,
                                          logloss=-np.log(p_true[j]) if prob else np.nan, label=""))
                        pt = p_true[j] if true[j] == 0 else 1 - p_true[j]
                        for g, name in enumerate(["cup", "bottle"]):
                            beliefs.append(dict(trial_id=tid, method=method, step=j, t=t[j], goal=g,
                                                goal_name=name, p=pt if g == 0 else 1 - pt))
                if stage != "training":
                    for question in ("helpful", "in_control"):
                        ans = {"none": 3, "rbii1": 4, "rbii2": 5}[assistance] + int(rng.integers(-1, 2))
                        likert.append(dict(subject=subject, group="uninjured", interface=interface, task="task1",
                                           trial=k, stage=stage, assistance=assistance, question=question,
                                           answer=int(np.clip(ans, 1, 7))))
    pd.DataFrame(trials).to_parquet(run / "trials.parquet")
    pd.DataFrame(preds).to_parquet(run / "predictions.parquet")
    pd.DataFrame(beliefs).to_parquet(run / "beliefs.parquet")
    b = pd.DataFrame(betas)
    b.drop(columns=["logloss_other"]).to_csv(run / "betas.csv", index=False)
    b.rename(columns={"logloss": "logloss_own"})[["subject", "interface", "beta", "logloss_own",
                                                   "logloss_other"]].to_csv(run / "betas_compare.csv", index=False)
    pd.DataFrame(likert).to_csv(run / "likert.csv", index=False)
    (run / "manifest.json").write_text(json.dumps({"command": ["synthetic"], "seed": seed, "inputs": []}))
    return run


@pytest.fixture(scope="module")
def summarized(tmp_path_factory):
    run = make_study_run(tmp_path_factory.mktemp("study"), n_subjects=12, n_steps=60)
    return run, summarize_run(run)


def test_summarize_writes_tables(summarized):
    run, res = summarized
    for name in ("trial_metrics", "binned_metrics", "subject_means", "assistance_means", "likert_summary"):
        assert (run / "metrics" / f"{name}.csv").exists() and (run / "metrics" / f"{name}.parquet").exists()
    for name in ("inference_anova", "inference_posthoc", "assistance_anova", "assistance_posthoc",
                 "beta_interface_welch", "beta_compare_ttest", "likert_wilcoxon", "findings"):
        assert (run / "stats" / f"{name}.csv").exists(), name
    aov = pd.read_csv(run / "stats" / "inference_anova.csv")
    # one row per scenario (2 interfaces × 2 change-of-intent) per measure
    assert len(aov) == 8 and set(aov["dv"]) == {"pct_correct_confident", "mean_logloss"}
    ll = aov[aov.dv == "mean_logloss"]
    assert (ll["df1"] == 2).all()  # amnesic has no log-loss: 3 methods
    tm = pd.read_csv(run / "metrics" / "trial_metrics.csv")
    assert tm.loc[tm.method == "amnesic", "mean_logloss"].isna().all()
    assert len(tm) == 12 * 8 * 4


def test_findings_on_synthetic_effects(summarized):
    _, res = summarized
    f = res.findings
    assert list(dict.fromkeys(f["id"])) == [fid for fid, _ in FINDINGS]  # every claim, in order
    assert set(f["status"]) <= {"reproduced", "direction only (not significant)", "not reproduced", "not tested"}
    # the synthetic run was built with the dissertation's directions: Amnesic worst in every scenario,
    # own β* better, shared autonomy faster with fewer switches
    for fid in ("F1", "F9", "F12", "F14"):
        part = f[f["id"] == fid]
        if fid == "F1":  # the synthetic Memory-based is built weak on change of intent (0.35 vs 0.2)
            part = part[part["change_of_intent"] == False]  # noqa: E712
        assert (part["status"] == "reproduced").all(), (fid, part["detail"].tolist())
        assert (part["p"] < 0.05).all() and part["test"].str.len().gt(0).all()
    f1 = f[f["id"] == "F1"]
    assert len(f1) == 4 and (f1["omnibus_significant"] == True).all()  # noqa: E712  2 interfaces × 2 coi
    assert f1["n"].tolist() == [6, 6, 6, 6]
    assert f[f["id"] == "F10"]["p"].isna().all()  # no test named by the source: a direction, no p


def test_refuses_to_overwrite(summarized):
    run, _ = summarized
    with pytest.raises(OutputExistsError):
        summarize_run(run)


def test_stats_anova_cli_json(summarized, capsys):
    run, _ = summarized
    table = run / "metrics" / "subject_means.csv"
    with pytest.raises(SystemExit) as exc:
        main(["stats", "anova", str(table), "--dv", "pct_correct_confident", "--within", "method",
              "--subject", "subject", "--by", "interface,change_of_intent", "--posthoc", "bonferroni", "--json"])
    assert exc.value.code == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["effects"]) == 4
    for key in ("effect", "df1", "df2", "F", "p_unc", "p_gg", "eps", "np2", "sphericity_W", "sphericity_p"):
        assert key in out["effects"][0]
    assert len(out["posthoc"]) == 4 * 6
    for key in ("a", "b", "t", "df", "p_unc", "p_corr", "stars"):
        assert key in out["posthoc"][0]


def test_stats_anova_cli_errors(summarized, tmp_path, capsys):
    run, _ = summarized
    with pytest.raises(SystemExit) as exc:
        main(["stats", "anova", str(run / "metrics" / "subject_means.csv"), "--dv", "nope", "--within", "method",
              "--subject", "subject"])
    assert exc.value.code == 2
    assert "nope" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["stats", "anova", str(tmp_path / "missing.csv"), "--dv", "y", "--within", "m", "--subject", "s"])
    assert exc.value.code == 2


def test_stats_summarize_cli(summarized, capsys):
    run, _ = summarized
    with pytest.raises(SystemExit) as exc:
        main(["stats", "summarize", str(run)])
    assert exc.value.code == 2 and "--force" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["stats", "summarize", str(run), "--force", "--posthoc", "holm", "--json"])
    assert exc.value.code == 0
    out = json.loads(capsys.readouterr().out)
    assert {f["id"] for f in out["findings"]} == {fid for fid, _ in FINDINGS}
    assert "stats/inference_anova.csv" in out["tables"]
    post = pd.read_csv(run / "stats" / "inference_posthoc.csv")
    assert set(post["p_adjust"]) == {"holm"}
