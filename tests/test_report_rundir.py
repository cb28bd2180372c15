"""`sa report RUN` reads only RUN: the example trials and input tables live in the run directory.

The example figures are compared byte for byte with the ones drawn the earlier way, from the trial re-read
out of its recording; the report is redrawn after the recordings are moved away and must not change.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sa_cli.cli import main
from sa_cli.errors import SchemaError
from sa_cli.replay import GoalChange, Trial, TrialEvent, TrialInfo, load_trials, write_trials
from sa_cli.report import figures as F
from sa_cli.report.html import build_report
from sa_cli.report.rundir import has_examples, pick_example_ids, read_example

pytestmark = pytest.mark.slow  # one replay and three reports: ~15 s on an idle 2-core machine

GOALS = np.array([[0.5, 0.3, 0.0, 0, 0, 0, 1], [0.5, -0.3, 0.0, 0, 0, 0, 1], [0.0, 0.5, 0.2, 0, 0, 0, 1]])
NAMES = ("cup", "plate", "door")


def _trial(i: int, subject: str, goal: int, stage: str, change_to: int | None = None, n: int = 60) -> Trial:
    """Straight toward `goal` (then `change_to` from step n/2, a goal change), two control modes."""
    x, xs, us = np.zeros(3), [], []
    true = np.full(n, goal)
    if change_to is not None:
        true[n // 2:] = change_to
    for k in range(n):
        v = GOALS[true[k], :3] - x
        v = v / max(np.linalg.norm(v), 1e-9) * 0.05
        xs.append(x.copy())
        us.append([*v, 0, 0, 0])
        x = x + 0.1 * v
    mode = np.zeros(n, np.int64)
    mode[n // 3:] = 1
    changes = [GoalChange(t=(n // 2) / 10.0, from_goal=NAMES[goal], to_goal=NAMES[change_to])] if change_to else []
    return Trial.create(
        info=TrialInfo(study="unit", subject=subject, interface="joystick3", task="reach", trial=i, stage=stage,
                       assistance="none" if stage == "teleop" else "rbii2", change_of_intent=change_to is not None,
                       goal_names=NAMES, initial_goal=NAMES[goal]),
        trial_id=f"{subject}-{i}", source="", start_ns=0, t=np.arange(n) / 10.0, x=np.array(xs),
        q=np.tile([0, 0, 0, 1.0], (n, 1)), u_h=np.array(us), gripper=np.zeros(n), mode=mode, goals=GOALS,
        goal_names=NAMES, true_goal=true, goal_changes=changes,
        events=[TrialEvent(t=5.5, kind="goal_reached", goal=NAMES[int(true[-1])])],
    )


def _cli(argv: list[str]) -> int:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    return int(exc.value.code or 0)


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """(logs, run, first report folder): `sa infer replay` then `sa report` (which summarizes first)."""
    root = tmp_path_factory.mktemp("rundir")
    logs = root / "logs"
    specs = [("s1", 0, "training", None), ("s1", 1, "teleop", None), ("s1", 0, "teleop", 2),
             ("s2", 2, "teleop", 0), ("s2", 1, "shared", None)]
    for i, (subject, goal, stage, change) in enumerate(specs):
        write_trials(logs / f"trial{i}.mcap", [_trial(i, subject, goal, stage, change)])
    run = root / "run"
    assert _cli(["infer", "replay", str(logs), "--out", str(run), "--cache", str(root / "cache"), "-q"]) == 0
    assert has_examples(run)  # written when the run is made
    assert _cli(["report", str(run), "--out", str(root / "rep1"), "-q"]) == 0
    return logs, run, root / "rep1"


def test_the_run_holds_the_example_trials(made: tuple[Path, Path, Path]) -> None:
    logs, run, _ = made
    trials = pd.read_parquet(run / "trials.parquet")
    picks = pick_example_ids(trials)
    assert picks == ["s1-2", "s1-1"]  # first non-training trial with a change of intent, then one without
    manifest = json.loads((run / "manifest.json").read_text())
    assert manifest["examples"]["trials"] == picks
    assert manifest["examples"]["files"] == ["examples/trajectories.parquet", "examples/goals.parquet",
                                             "examples/goal_changes.parquet"]
    for tid in picks:
        source = trials.loc[trials["trial_id"] == tid, "source"].iloc[0]
        tr = next(t for t in load_trials(source) if t.trial_id == tid)
        ex = read_example(run, tid)
        assert ex is not None
        np.testing.assert_array_equal(ex.t, tr.t)
        np.testing.assert_array_equal(ex.x, tr.x)
        np.testing.assert_array_equal(ex.mode, tr.mode)
        np.testing.assert_array_equal(ex.true_goal, tr.true_goal)
        np.testing.assert_array_equal(ex.goals, tr.goals[:, :3])
        assert ex.goal_names == NAMES
        assert ex.goal_change_t == tuple(c.t for c in tr.goal_changes)
    assert read_example(run, "s1-2").goal_change_t == (3.0,)  # type: ignore[union-attr]
    assert read_example(run, "s2-4") is None  # not an example


def test_example_figures_are_those_drawn_from_the_recording(made: tuple[Path, Path, Path], tmp_path: Path) -> None:
    """The earlier report re-read the recording for the 3-D path and the mode bands: the same bytes."""
    _, run, rep = made
    trials = pd.read_parquet(run / "trials.parquet")
    beliefs, preds = pd.read_parquet(run / "beliefs.parquet"), pd.read_parquet(run / "predictions.parquet")
    source = trials.loc[trials["trial_id"] == "s1-2", "source"].iloc[0]
    tr = next(t for t in load_trials(source) if t.trial_id == "s1-2")
    picks = pick_example_ids(trials)
    sel = beliefs[beliefs["trial_id"].isin(picks)], preds[preds["trial_id"].isin(picks)]
    path3d = F.save_figure(F.fig_path_3d(tr.x, tr.goals, tr.goal_names, "trial s1-2", int(tr.true_goal[-1])),
                           tmp_path, "path")
    trace = F.save_figure(F.fig_belief_trace("s1-2", *sel, (tr.t, tr.mode), [c.t for c in tr.goal_changes]),
                          tmp_path, "trace")
    assert path3d[0].read_bytes() == (rep / "figures" / "trial_s1-2_path3d.png").read_bytes()
    assert trace[0].read_bytes() == (rep / "figures" / "trial_s1-2_beliefs.png").read_bytes()


def test_report_without_the_recordings_is_the_same(made: tuple[Path, Path, Path], tmp_path: Path) -> None:
    logs, run, rep1 = made
    moved = tmp_path / "moved_logs"
    shutil.move(logs, moved)
    try:
        rep2 = tmp_path / "rep2"
        assert _cli(["report", str(run), "--out", str(rep2), "-q"]) == 0
    finally:
        shutil.move(moved, logs)
    assert (rep2 / "report.html").read_text() == (rep1 / "report.html").read_text()
    figs1 = sorted(p.name for p in (rep1 / "figures").iterdir())
    assert figs1 == sorted(p.name for p in (rep2 / "figures").iterdir())
    assert any(n.endswith("_path3d.png") for n in figs1)
    for name in figs1:
        assert (rep1 / "figures" / name).read_bytes() == (rep2 / "figures" / name).read_bytes(), name


def test_old_run_without_examples_and_unsummarized_run(made: tuple[Path, Path, Path], tmp_path: Path) -> None:
    _, run, _ = made
    old = tmp_path / "old"
    shutil.copytree(run, old)
    shutil.rmtree(old / "examples")
    res = build_report(old, tmp_path / "rep_old")
    note = [s for s in res.skipped if "3-D path" in s]
    assert len(note) == 2 and "has no RUN/examples" in note[0] and "sa stats summarize" in note[0]
    assert not any(p.name.endswith("_path3d.png") for p in res.figures)
    # summarizing an old run stores the examples from its recordings (still readable here)
    assert _cli(["stats", "summarize", str(old), "--force", "-q"]) == 0
    assert has_examples(old) and read_example(old, "s1-2") is not None
    bare = tmp_path / "bare"
    shutil.copytree(run, bare, ignore=shutil.ignore_patterns("stats", "metrics", "inputs"))
    with pytest.raises(SchemaError, match="sa stats summarize"):
        build_report(bare)


def test_report_imports_neither_pipelines_nor_replay() -> None:
    code = ("import sys, sa_cli.report.html, sa_cli.report.bmi, sa_cli.report.rundir; "
            "print([m for m in sys.modules if m.startswith(('sa_cli.pipelines', 'sa_cli.replay'))])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
