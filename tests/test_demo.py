"""`sa demo` wires simulate → fit-beta → replay → summarize → report on a reduced design."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from sa_cli.cli import main
from sa_cli.errors import OutputExistsError
from sa_cli.pipelines.demo import summary_lines
from sa_cli.pipelines.summarize import FINDING_COLUMNS, FINDINGS


def _tiny_design() -> dict:
    from sa_cli.sim.study import load_design

    d = load_design(None)
    d["protocol"] = {**d["protocol"], "tasks": ["task1"], "training_repetitions": 1}
    d["groups"] = [g for g in d["groups"] if g.get("name", g.get("group")) == "uninjured"] or d["groups"][:2]
    return d


@pytest.mark.slow
def test_demo_end_to_end(tmp_path):
    from sa_cli.pipelines.demo import run_demo

    out = tmp_path / "demo"
    res = run_demo(out, seed=3, workers=2, design=_tiny_design(), n_subjects=2)  # parallel paths
    assert res.report == out / "report.html" and res.report.exists()
    assert len(res.summary_lines) == 5
    for name in ("study/likert.csv", "betas.csv", "betas_compare.csv", "run/trials.parquet",
                 "run/predictions.parquet", "run/metrics/trial_metrics.csv", "run/stats/findings.csv",
                 "figures/fig6_6_correct_confident.png", "manifest.json"):
        assert (out / name).exists(), name
    findings = pd.read_csv(out / "run" / "stats" / "findings.csv")
    assert set(findings["id"]) == {f for f, _ in FINDINGS}  # one row per claim × scenario, every claim present
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["seed"] == 3 and set(manifest["timings_s"]) >= {"simulate", "replay", "report", "total"}
    trials = pd.read_parquet(out / "run" / "trials.parquet")
    assert trials["subject"].nunique() == 2
    with pytest.raises(OutputExistsError):
        run_demo(out, seed=3, workers=1, design=_tiny_design(), n_subjects=2)


def test_summary_lines_are_five():
    rows = []
    for i, (fid, _) in enumerate(FINDINGS):
        for k in range(2):  # two scenarios per claim: claims with odd i reproduced in both, even i in one
            rows.append({"id": fid, "status": "reproduced" if (i % 2 or k == 0) else "not reproduced"})
    f = pd.DataFrame(rows).reindex(columns=FINDING_COLUMNS)
    lines = summary_lines(f, 30, 1770, 100.0)
    assert len(lines) == 5 and "8/17" in lines[0]
    assert "F1 reproduced in 1 of 2 scenarios" in lines[1] and "F2 reproduced" in lines[1]


def test_demo_help_has_example(capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    assert "Example:" in capsys.readouterr().out
