"""A new user's first day on real Kinova bags: replay → summarize → fit-beta, one design at a time.

The 11 argallab `kd` bags are hand-guided teleoperation of a JACO with no goals and no intent labels, so
the goals come from a file and the true goal from each trial's end (`--true-goal final`).
"""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from sa_cli.cli import main

GOALS = """
[[goal]]
name = "left"
position = [0.3, -0.4, 0.2]
[[goal]]
name = "right"
position = [-0.3, -0.4, 0.2]
[[goal]]
name = "front"
position = [0.0, -0.6, 0.4]
"""


def _run(args: list[str]) -> int:
    with pytest.raises(SystemExit) as exc:
        main(args)
    return int(exc.value.code or 0)


@pytest.mark.external
def test_kinova_bags_reach_a_summary_and_a_beta_fit(external: Path, tmp_path: Path, capsys) -> None:
    bags = sorted(str(p) for p in (external / "argallab" / "kd").glob("*.bag"))
    assert len(bags) == 11
    goals = tmp_path / "g.toml"
    goals.write_text(GOALS)
    run = tmp_path / "r"
    assert _run(["infer", "replay", *bags, "--map", "kinova", "--goals", str(goals), "--true-goal", "final",
                 "--out", str(run)]) == 0
    capsys.readouterr()
    assert _run(["stats", "summarize", str(run)]) == 0  # was KeyError 'p_unc' (one assistance level)
    err = capsys.readouterr().err
    assert "one assistance level" in err
    findings = pd.read_csv(run / "stats" / "findings.csv")
    assert (findings.loc[findings["id"] == "F12", "status"] == "not tested").all()
    assert (findings.loc[findings["id"] == "F1", "status"] != "not tested").all()  # teleop trials: inference runs
    summary = json.loads((run / "stats" / "summary.json").read_text())
    assert any("one assistance level" in f for f in summary["failures"])
    betas = tmp_path / "betas.csv"
    assert _run(["fit-beta", *bags, "--map", "kinova", "--goals", str(goals), "--true-goal", "final",
                 "--stage", "teleop", "--out", str(betas)]) == 0
    table = pd.read_csv(betas)
    assert sorted(table["subject"].astype(str)) == ["1", "2", "3"] and table["n_trials"].sum() == 11
    manifest = json.loads((tmp_path / "betas_manifest.json").read_text())
    assert manifest["goals"] == str(goals) and manifest["true_goal"] == "final"
