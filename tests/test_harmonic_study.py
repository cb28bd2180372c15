"""data/studies/harmonic.toml: the study description validates, and `sa study` finds the synthetic tree's runs.

The tree is `tests/harmonic_fixture.py`'s (two participants, four valid runs, one `check` run without
stats/run_info.yaml).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from harmonic_fixture import DURATION, RunSpec, write_harmonic_tree

from sa_cli.cli import main
from sa_cli.pipelines.study import study_trials
from sa_cli.resources import schema_dir
from sa_cli.study.spec import load_study

STUDY = schema_dir().parent / "studies" / "harmonic.toml"


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[RunSpec]]:
    root = tmp_path_factory.mktemp("harmonic_study")
    specs = write_harmonic_tree(root)
    return root / "harmonic_0.5.0", specs


def test_study_file_validates(tree: tuple[Path, list[RunSpec]]) -> None:
    top, _ = tree
    study = load_study(STUDY, root=top)
    assert study.info.name == "harmonic" and study.root == top
    assert study.sessions.fields == ["subject", "kind", "run"]
    assert study.trials.split == "markers" and study.trials.marker_topic == "/run_info"
    assert set(study.metric_names) == {"time_s", "success", "any_success", "stated_goal"}
    assert tuple(study.design.within) == ("assistance",) and study.trials.factors["assistance"].topic == "/control_mode"


def test_study_check_lists_the_sessions(tree: tuple[Path, list[RunSpec]], capsys: pytest.CaptureFixture[str]) -> None:
    top, specs = tree
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["study", "check", str(STUDY), "--root", str(top), "--json"])
    assert exc.value.code in (0, 1)  # 1: the fixture's cells are unbalanced (reported as problems)
    doc = json.loads(capsys.readouterr().out)
    sessions = {s["session"]: s for s in doc["sessions"]}
    assert sorted(sessions) == sorted(s.rel for s in specs)
    for s in specs:
        row = sessions[s.rel]
        assert (row["subject"], row["kind"], row["run"]) == (s.participant, s.kind, s.number)
        assert row["skipped"] is (not s.valid) and row["trials"] == (1 if s.valid else 0)
    text = json.dumps(doc)
    assert "no stats/run_info.yaml (HARPLab's mark of an invalid run)" in text  # the skipped session's reason


def test_study_trials_metrics(tree: tuple[Path, list[RunSpec]]) -> None:
    top, specs = tree
    st = study_trials(load_study(STUDY, root=top))
    df = st.trials.set_index("session")
    for s in specs:
        if not s.valid:
            assert s.rel not in df.index
            continue
        row = df.loc[s.rel]
        assert row["time_s"] == pytest.approx(DURATION)  # run_info.yaml's end_time − start_time
        assert row["success"] == float(s.goal_success)
        assert row["assistance"] == s.control_mode  # the factor, read from text_data/control_mode.txt
        assert row["stated_goal"] == s.stated_goal and row["any_success"] == 1.0
    assert np.array_equal(np.sort(df["subject"].unique()), ["p101", "p102"])
