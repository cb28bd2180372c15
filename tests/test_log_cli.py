"""`sa log info|convert|export` through the real command line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from sa_cli.cli import app, main
from sa_cli.replay import load_trials, write_trials
from sa_cli.replay.examples import example_trial

runner = CliRunner()


@pytest.fixture
def logs(tmp_path: Path) -> Path:
    folder = tmp_path / "logs"
    folder.mkdir()
    write_trials(folder / "a.mcap", [example_trial(30, seed=1, trial_id="A")])
    write_trials(folder / "b.bag", [example_trial(20, seed=2, trial_id="B", full=False)], fmt="rosbag1")
    return folder


def test_every_log_command_has_an_example_in_its_help() -> None:
    for args in (
        ["log", "--help"],
        ["log", "info", "--help"],
        ["log", "convert", "--help"],
        ["log", "export", "--help"],
    ):
        result = runner.invoke(app, args)
        assert result.exit_code == 0 and "Example" in result.output, args


def test_info_json_reports_topics_counts_trials(logs: Path, tmp_path: Path) -> None:
    result = runner.invoke(app, ["log", "info", str(logs / "a.mcap"), "--json", "--cache", str(tmp_path / "c")])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)["records"][0]
    topics = {t["topic"]: t for t in info["topics"]}
    assert topics["/sa/ee_pose"]["count"] == 30 and topics["/sa/ee_pose"]["declared"] == 30
    assert topics["/sa/ee_pose"]["rate_hz"] == pytest.approx(10.0)
    assert info["schema_version"] == 1 and info["format"] == "mcap"
    (trial,) = info["trials"]
    assert trial["trial_id"] == "A" and trial["interface"] == "snp" and trial["n_steps"] == 30
    assert info["duration_s"] == pytest.approx(2.9)


def test_export_batch_with_bad_files_and_strict(logs: Path, tmp_path: Path) -> None:
    (logs / "broken.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\0" * 20)
    (logs / "notes.bag").write_text("not a bag")
    out = tmp_path / "trials.parquet"
    cache = str(tmp_path / "c")
    result = runner.invoke(app, ["log", "export", str(logs), "--out", str(out), "--cache", cache])
    assert result.exit_code == 0, result.output
    steps = pd.read_parquet(out)
    goals = pd.read_parquet(tmp_path / "trials.goals.parquet")
    assert sorted(steps.trial_id.unique()) == ["A", "B"] and len(steps) == 50
    for col in (
        "trial_id",
        "source",
        "subject",
        "interface",
        "task",
        "trial",
        "stage",
        "assistance",
        "t",
        "x",
        "y",
        "z",
        "qx",
        "qy",
        "qz",
        "qw",
        "vx",
        "vy",
        "vz",
        "wx",
        "wy",
        "wz",
        "gripper",
        "mode",
        "true_goal",
    ):
        assert col in steps.columns, col
    assert list(goals.columns) == ["trial_id", "goal", "name", "x", "y", "z", "qx", "qy", "qz", "qw"]
    assert len(goals) == 6
    a = load_trials(logs / "a.mcap", cache_dir=cache)[0]
    rows = steps[steps.trial_id == "A"]
    assert np.allclose(rows[["x", "y", "z"]].to_numpy(), a.x) and np.array_equal(rows.true_goal, a.true_goal)
    assert "broken.mcap" in result.output and "notes.bag" in result.output
    # Existing outputs are not overwritten without --force.
    with pytest.raises(SystemExit) as exit_info:
        main(["log", "export", str(logs), "--out", str(out), "--cache", cache])
    assert exit_info.value.code == 2
    with pytest.raises(SystemExit) as exit_info:
        main(["log", "export", str(logs), "--out", str(out), "--cache", cache, "--force", "--strict"])
    assert exit_info.value.code == 2
    assert len(pd.read_parquet(out)) == 50  # the good files were still written


def test_export_csv_native_rate(logs: Path, tmp_path: Path) -> None:
    out = tmp_path / "x.csv"
    result = runner.invoke(app, ["log", "export", str(logs / "b.bag"), "--out", str(out), "--rate", "0", "--no-cache"])
    assert result.exit_code == 0, result.output
    assert len(pd.read_csv(out)) == 20 and (tmp_path / "x.goals.csv").exists()


@pytest.mark.parametrize(
    ("to", "name", "extra"),
    [("rosbag1", "c.bag", []), ("rosbag2", "c2", ["--storage", "sqlite3"]), ("mcap", "c.mcap", [])],
)
def test_convert_round_trip(logs: Path, tmp_path: Path, to: str, name: str, extra: list[str]) -> None:
    src = logs / "a.mcap"
    dst = tmp_path / name
    result = runner.invoke(app, ["log", "convert", str(src), str(dst), "--to", to, *extra])
    assert result.exit_code == 0, result.output
    back = load_trials(dst, use_cache=False)[0]
    assert back.differences(load_trials(src, use_cache=False)[0]) == []
    with pytest.raises(SystemExit) as exit_info:
        main(["log", "convert", str(src), str(dst), "--to", to, *extra])
    assert exit_info.value.code == 2


def test_info_on_bad_file_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_text("hello")
    with pytest.raises(SystemExit) as exit_info:
        main(["log", "info", str(bad)])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "not an MCAP file" in err and "Traceback" not in err


def test_load_many_with_workers_is_identical(logs: Path, tmp_path: Path) -> None:
    from sa_cli.replay import load_many

    (logs / "bad.mcap").write_text("x")
    one, bad1 = load_many([logs], cache_dir=tmp_path / "c1")
    two, bad2 = load_many([logs], cache_dir=tmp_path / "c2", workers=2)
    assert [t.trial_id for t in one] == [t.trial_id for t in two] == ["A", "B"]
    assert all(a.differences(b) == [] for a, b in zip(one, two, strict=True))
    assert bad1 == bad2 and bad1[0][0].endswith("bad.mcap")
