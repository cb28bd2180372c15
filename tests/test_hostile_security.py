"""Hostile input, security and data safety: names from inputs never leave the output folder,
paths read from inputs are confined, two runs on one --out cannot mix, Ctrl-C leaves no partial study."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest
from hostile_util import assert_clean, assert_file_error, sa

from sa_cli.errors import ConfigError, OutputExistsError
from sa_cli.outputs import run_directory, stale_partials
from sa_cli.replay import write_trials
from sa_cli.replay.examples import example_trial
from sa_cli.safe_names import MAX_COMPONENT, confined, name_from_component, safe_component

HOSTILE = [
    "../x", "../../evil", "/abs/path", "/", "a/b/c", "x\0y", "a\nb", "\r\t", "", ".", "..", ".hidden",
    "x" * 5000, "é/ü", "%2F", "%", "C:\\win\\path", "name with spaces", "-leading-dash", "~user",
]


@pytest.mark.parametrize("name", HOSTILE, ids=lambda n: repr(n)[:20])
def test_safe_component_stays_one_component(name: str, tmp_path: Path) -> None:
    comp = safe_component(name)
    assert comp and comp not in (".", "..") and not comp.startswith(".")
    assert not set(comp) & {"/", "\\", "\0", "\n", "\r", "\t", " "}
    assert len(comp.encode()) <= MAX_COMPONENT
    target = tmp_path / f"{comp}_00001.png"
    target.write_bytes(b"x")  # the file system takes it, inside the folder
    assert target.resolve().parent == tmp_path.resolve()
    if len(name) < 60:
        assert name_from_component(comp) == name  # reversible


def test_safe_components_are_distinct() -> None:
    comps = [safe_component(n) for n in HOSTILE]
    assert len(set(comps)) == len(HOSTILE)
    long_a, long_b = "a" * 5000, "a" * 4999 + "b"
    assert safe_component(long_a) != safe_component(long_b)  # shortened names keep a hash of the whole
    assert safe_component("S01_task2_rbii2_change") == "S01_task2_rbii2_change"  # ordinary ids unchanged


def test_confined_refuses_escapes(tmp_path: Path) -> None:
    (tmp_path / "inside.toml").write_text("")
    assert confined(tmp_path, "inside.toml", "goals file") == (tmp_path / "inside.toml").resolve()
    for bad in ("../outside.toml", "/etc/passwd", "a/../../x", "x\0y"):
        with pytest.raises(ConfigError):
            confined(tmp_path, bad, "goals file")
    os.symlink("/etc", tmp_path / "link")
    with pytest.raises(ConfigError, match="outside"):
        confined(tmp_path, "link/passwd", "goals file")


def test_robot_replay_frames_of_a_hostile_trial_id_stay_in_the_folder(tmp_path: Path, capsys) -> None:
    pytest.importorskip("pybullet")
    from test_robot_replay import _trial

    log = tmp_path / "trial.mcap"
    write_trials(log, [_trial(20).with_(trial_id="../../escaped")])
    frames = tmp_path / "deep" / "frames"
    code, _, err = sa(capsys, "robot", "replay", log, "--out", tmp_path / "out", "--frames", frames, "--every", "15",
                      "-q")
    assert code == 0, err
    names = sorted(p.name for p in frames.iterdir())
    assert names == ["%2E.%2F..%2Fescaped_00000.png", "%2E.%2F..%2Fescaped_00015.png"]
    assert not list(tmp_path.glob("escaped*")) and not (tmp_path / "deep" / "escaped_00000.png").exists()


EVIL_DESIGN = """
[study]
name = "evil"
[[groups]]
group = "uninjured"
interface = "joystick3"
n = 1
[protocol]
training_task = "training"
training_repetitions = 1
tasks = ["training"]
assistance = ["none"]
change_of_intent_trials = 0
[human_inference]
enabled = false
[user]
max_trial_s = 4.0
[tasks.training]
start = { position = [0.0, -0.30, 0.38], rpy_deg = [90.0, 0.0, 0.0] }
goals = [
  { name = "../../evil", position = [0.16, -0.55, 0.10], rpy_deg = [150.0, 0.0, 30.0] },
  { name = "/abs/x", position = [0.05, -0.66, 0.14], rpy_deg = [90.0, 0.0, 10.0] },
  { name = "a/b", position = [-0.06, -0.52, 0.08], rpy_deg = [150.0, 0.0, -20.0] },
]
"""


@pytest.mark.slow
def test_simulate_study_with_path_goal_names_writes_every_trial_inside_logs(tmp_path: Path, capsys) -> None:
    design = tmp_path / "evil.toml"
    design.write_text(EVIL_DESIGN)
    out = tmp_path / "study"
    code, stdout, err = sa(capsys, "simulate", "study", out, "--design", design, "--workers", "1", "--json")
    assert code == 0, err
    summary = json.loads(stdout)
    files = sorted((out / "logs").iterdir())
    assert summary["recordings"] == len(files) == 6  # 3 training + 3 teleop trials, none overwriting another
    assert all(f.parent == out / "logs" for f in files)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["evil.toml", "study"]
    ids = {name_from_component(f.stem) for f in files}
    assert ids == {f"S01_training_{g}_r1" for g in ("../../evil", "/abs/x", "a/b")} | {
        f"S01_training_teleop_{g}" for g in ("../../evil", "/abs/x", "a/b")}


def test_rosbag2_storage_paths_are_confined(tmp_path: Path, capsys) -> None:
    bag = tmp_path / "bag"
    write_trials(bag, [example_trial(10, seed=3, trial_id="R")], fmt="rosbag2", storage="sqlite3")
    meta = bag / "metadata.yaml"
    text = meta.read_text()
    (name,) = [p.name for p in bag.glob("*.db3")]
    (tmp_path / "outside.db3").write_bytes((bag / name).read_bytes())
    for bad in ("../outside.db3", str(tmp_path / "outside.db3")):
        meta.write_text(text.replace(f"- {name}", f"- {bad}"))
        code, _, err = sa(capsys, "log", "info", bag, "--no-cache")
        assert_file_error(code, err, bag, "storage file", "points outside")


def test_topic_map_goals_file_is_confined_to_the_map_folder(tmp_path: Path, capsys) -> None:
    log = tmp_path / "a.mcap"
    write_trials(log, [example_trial(10, seed=1, trial_id="A")])
    maps = tmp_path / "maps"
    maps.mkdir()
    (tmp_path / "goals.toml").write_text('[[goal]]\nname = "g"\nposition = [0.1, 0.2, 0.3]\n')
    builtin = (Path(__file__).parents[1] / "data/schemas/topic-maps/sa.toml").read_text()
    for ref in ("../goals.toml", str(tmp_path / "goals.toml")):
        tm = maps / "m.toml"
        tm.write_text(builtin.replace('goals = "/sa/goals"', f'goals = "file:{ref}"', 1))
        code, _, err = sa(capsys, "log", "export", log, "--map", tm, "--out", tmp_path / "x.parquet", "--no-cache")
        assert_file_error(code, err, "m.toml", "points outside")


def test_run_directory_refuses_a_run_that_appeared_meanwhile(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with pytest.raises(OutputExistsError, match="appeared"):
        with run_directory(out) as first:
            (first / "trials.parquet").write_text("first")
            with run_directory(out) as second:  # a second run on the same --out, started later, ends first
                (second / "trials.parquet").write_text("second")
                (second / "manifest.json").write_text("{}")
            (first / "manifest.json").write_text("{}")
    assert (out / "trials.parquet").read_text() == "second"  # one run's files, never a mix
    assert not stale_partials(out)  # the refused run left nothing behind
    with run_directory(out, force=True) as third:
        (third / "manifest.json").write_text('{"third": 1}')
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json"]  # replaced whole
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("not a run")
    with pytest.raises(OutputExistsError, match="not a run directory"):
        with run_directory(tmp_path / "mine", force=True):
            pass
    assert (tmp_path / "mine" / "notes.txt").exists()


@pytest.fixture
def logs(tmp_path: Path) -> Path:
    folder = tmp_path / "logs"
    folder.mkdir()
    for k in range(2):
        write_trials(folder / f"t{k}.mcap", [example_trial(30, seed=k, trial_id=f"T{k}")])
    return folder


def test_infer_replay_force_replaces_the_run_and_removes_leftover_temps(logs: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    args = ["infer", "replay", logs, "--out", out, "--cache", tmp_path / "c", "-q"]
    code, _, err = sa(capsys, *args)
    assert code == 0, err
    assert (out / "manifest.json").is_file() and not stale_partials(out)
    (out / "stale_from_another_run.csv").write_text("x")
    leftover = tmp_path / ".run.killed.partial"  # what a run killed outright (SIGKILL) leaves
    leftover.mkdir()
    (leftover / "trials.parquet").write_text("half")
    code, _, err = sa(capsys, *args)
    assert_file_error(code, err, out, "--force")
    code, _, err = sa(capsys, *args, "--force")
    assert code == 0, err
    assert not (out / "stale_from_another_run.csv").exists() and not leftover.exists()


def test_stats_and_report_refuse_a_run_without_manifest(logs: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    code, _, err = sa(capsys, "infer", "replay", logs, "--out", out, "--cache", tmp_path / "c", "-q")
    assert code == 0, err
    (out / "manifest.json").unlink()  # as an interrupted run of an older sa left it
    for cmd in (["stats", "summarize", out], ["report", out]):
        code, _, err = sa(capsys, *cmd)
        assert_file_error(code, err, out, "incomplete", "manifest.json")


def test_infer_replay_warns_about_a_study_without_manifest(logs: Path, tmp_path: Path, capsys) -> None:
    study = tmp_path / "study"
    study.mkdir()
    logs.rename(study / "logs")
    code, _, err = sa(capsys, "infer", "replay", study / "logs", "--out", tmp_path / "run", "--cache",
                      tmp_path / "c")
    assert code == 0, err
    assert "study folder without manifest.json" in err and str(study) in err


def test_ctrl_c_stops_simulate_study_and_leaves_no_study(tmp_path: Path, capsys, monkeypatch) -> None:
    import sa_cli.sim.study as study_mod

    calls = []

    def interrupted(args: tuple) -> None:
        calls.append(args[1][0].subject)  # a chunk of subjects simulated together
        raise KeyboardInterrupt

    monkeypatch.setattr(study_mod, "_subjects_job", interrupted)
    out = tmp_path / "study"
    code, _, err = sa(capsys, "simulate", "study", out, "--design", "small", "--subjects", "2", "--workers", "1")
    assert code == 130 and "interrupted" in err and "Traceback" not in err
    assert calls == ["S01"]  # stopped at the first subject
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no study, no hidden partial


def _sleepy(seconds: float) -> float:
    time.sleep(seconds)
    return seconds


def test_ctrl_c_stops_worker_processes_promptly() -> None:
    from sa_cli.parallel import ExecutorConfig, map_ordered

    def interrupt(_n: int) -> None:
        raise KeyboardInterrupt

    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        # two workers, six items of 0.2 s / 30 s: the first result interrupts; nothing waits for the 30 s items
        map_ordered(_sleepy, [0.2, 30.0, 30.0, 30.0, 30.0, 30.0], ExecutorConfig("process", 2), on_done=interrupt)
    assert time.perf_counter() - t0 < 15.0


def test_hostile_trial_id_in_a_valid_recording_is_read(tmp_path: Path, capsys) -> None:
    log = tmp_path / "a.mcap"
    write_trials(log, [example_trial(10, seed=1, trial_id="../[/x]\x1b[31mred")])
    code, stdout, err = sa(capsys, "log", "info", log, "--json", "--no-cache")
    assert_clean(code, err)
    info = json.loads(stdout)
    records = info["records"] if isinstance(info, dict) and "records" in info else [info]
    assert code == 0 and records[0]["trials"][0]["trial_id"] == "../[/x]\x1b[31mred"
