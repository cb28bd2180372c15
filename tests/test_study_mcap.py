"""A second study layout: `sa`'s own MCAP recordings, one trial per recording, with a between factor.

The study is written here (seeded): 8 subjects in two groups × 3 assistance levels × 2 repetitions, each
an MCAP file ``<group>/<subject>_<assistance>_<rep>.mcap``. The trial's duration is set by the number of
steps, so every trial's metric is known in closed form; the mixed ANOVA equals pingouin's on the cell
table, and the CLI writes the run directory.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sa_cli.cli import main
from sa_cli.replay.examples import example_trial
from sa_cli.replay.writer import write_trials

GROUPS = {"g1": ["s1", "s2", "s3", "s4"], "g2": ["s5", "s6", "s7", "s8"]}
LEVELS = ["teleop", "blend", "auto"]
DT = 0.1

STUDY = """
[study]
name = "synthetic"
root = "data"

[sessions]
glob = "*/*.mcap"
pattern = "{group}/{subject}_{assistance}_{rep}.mcap"

[trials]
split = "recording"
id_from_path = "rep"

[metrics.duration_s]
kind = "duration"
unit = "s"

[metrics.mode_msgs]
kind = "count"
topic = "/sa/mode"

[metrics.final_x]
kind = "final"
topic = "/sa/ee_pose"
field = "pose.position.x"
test = false

[metrics.quick]
kind = "predicate"
all = [{ metric = "duration_s", op = "<", value = 6.0 }]

[design]
subject = "subject"
within = ["assistance"]
between = ["group"]
levels = { assistance = ["teleop", "blend", "auto"] }
aggregate = "mean"

[tests]
posthoc = "bonferroni"
"""


def _steps(group: str, subject: str, level: str, rep: str) -> int:
    rng = np.random.default_rng(abs(hash((group, subject, level, rep))) % 2**32)
    base = {"teleop": 70, "blend": 55, "auto": 45}[level] + (8 if group == "g2" else 0)
    return int(base + int(subject[1:]) * 2 + int(rng.integers(0, 9)) + (3 if rep == "r2" else 0))


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("synthetic")
    expected = {}
    for group, subjects in GROUPS.items():
        (root / "data" / group).mkdir(parents=True)
        for s in subjects:
            for lv in LEVELS:
                for rep in ("r1", "r2"):
                    n = _steps(group, s, lv, rep)
                    trial = example_trial(n, seed=n, full=False, trial_id=f"{s}_{lv}_{rep}", dt=DT)
                    write_trials(root / "data" / group / f"{s}_{lv}_{rep}.mcap", [trial])
                    expected[(s, lv, rep)] = (n, trial)
    (root / "study.toml").write_text(STUDY)
    return root, expected


def test_trial_table_of_an_mcap_study(study: tuple[Path, dict]) -> None:
    from sa_cli.pipelines.study import load, study_trials

    root, expected = study
    st = load(root / "study.toml")
    data = study_trials(st)
    t = data.trials
    assert data.problems == []
    assert list(t.columns) == ["subject", "assistance", "group", "trial", "trial_id", "session",
                               "duration_s", "mode_msgs", "final_x", "quick"]
    assert len(t) == 8 * 3 * 2 and data.n_sessions == 48
    for r in t.itertuples():
        n, trial = expected[(r.subject, r.assistance, r.trial_id)]
        # one trial per recording: from its first to its last message (the steps are DT apart)
        assert r.duration_s == pytest.approx((n - 1) * DT, abs=1e-6)
        assert r.mode_msgs == len(np.flatnonzero(np.diff(trial.mode))) + 1  # one message per mode change + first
        assert r.final_x == pytest.approx(trial.x[-1, 0])
        assert r.quick == float((n - 1) * DT < 6.0)
        assert r.trial == 1 and r.session == f"{r.group}/{r.subject}_{r.assistance}_{r.trial_id}.mcap"


def test_mixed_anova_equals_pingouin_and_the_run_directory(study: tuple[Path, dict], tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    pg = pytest.importorskip("pingouin")
    root, _ = study
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as ex:
        main(["study", "analyze", str(root / "study.toml"), "--out", str(out), "--json", "-q", "--workers", "1"])
    assert ex.value.code in (0, None)
    doc = json.loads(capsys.readouterr().out)
    assert (doc["trials"], doc["sessions"], doc["subjects"]) == (48, 48, 8)
    assert set(doc["metrics"]) == {"duration_s", "mode_msgs", "quick"}  # final_x has test = false
    cells = pd.read_csv(out / "cells.csv", dtype={"subject": str})
    assert len(cells) == 8 * 3 and set(cells["n_trials"]) == {2}
    ref = pg.mixed_anova(cells, dv="duration_s", within="assistance", between="group", subject="subject",
                         correction=True)
    stats = json.loads((out / "stats.json").read_text())
    ours = {r["effect"]: r for r in stats["metrics"]["duration_s"]["anova"]}
    assert set(ours) == {"group", "assistance", "group * assistance"}
    for _, r in ref.iterrows():
        o = ours[{"Interaction": "group * assistance"}.get(r["Source"], r["Source"])]
        assert o["F"] == pytest.approx(r["F"], rel=1e-6)
        assert o["p_unc"] == pytest.approx(r["p_unc"], rel=1e-6)
        assert o["np2"] == pytest.approx(r["np2"], rel=1e-6)
        assert (o["df1"], o["df2"]) == (r["DF1"], r["DF2"])
    a = doc["metrics"]["duration_s"]["anova"]
    assert a["F"] == pytest.approx(ours["assistance"]["F"]) and a["eps"] == pytest.approx(ours["assistance"]["eps"])
    # the JSON's medians are over trials, per level of the first within factor
    trials = pd.read_csv(out / "trials.csv")
    for lv in LEVELS:
        assert doc["metrics"]["duration_s"]["median"][lv] == pytest.approx(
            trials.loc[trials.assistance == lv, "duration_s"].median())
    assert (out / "manifest.json").is_file() and (out / "report.html").is_file()
    assert (out / "figures" / "metrics_by_assistance.png").is_file()
    html = (out / "report.html").read_text()
    assert "F(1, 6) = " in html and "ηp²" in html  # the group effect of the mixed design
    # never overwritten without --force
    with pytest.raises(SystemExit) as ex:
        main(["study", "analyze", str(root / "study.toml"), "--out", str(out), "-q"])
    assert ex.value.code == 2
