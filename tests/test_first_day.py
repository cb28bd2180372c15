"""A new user's first day: --debug anywhere, -q quiet, the topic map detected, one --json shape.

Inputs are made here (seeded): sa recordings from `example_trial`, a Kinova-driver ROS1 bag written with
rosbags' own writer (not ours), table-top clouds from `tests/test_docking.py`'s scene builder.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sa_cli.cli import _debug_first, main
from sa_cli.errors import SaError, SchemaError
from sa_cli.replay import load_trials, write_trials
from sa_cli.replay.examples import example_trial
from sa_cli.replay.load import recording_topics, resolve_map

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _own_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SA_CACHE_DIR", str(tmp_path / "cache"))


def _sa(args: list[str]) -> int:
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    return int(exit_info.value.code or 0)


def _json(args: list[str], capsys: pytest.CaptureFixture[str]) -> dict:
    capsys.readouterr()
    assert _sa([*args, "--json"]) == 0, args
    return json.loads(capsys.readouterr().out)


# ------------------------------------------------------------------------------------------- --debug


def test_debug_is_moved_to_the_front_wherever_it_is() -> None:
    assert _debug_first(["log", "info", "x.mcap", "--debug"]) == ["--debug", "log", "info", "x.mcap"]
    assert _debug_first(["--debug", "log", "info", "--debug"]) == ["--debug", "log", "info"]
    assert _debug_first(["log", "info", "x.mcap"]) == ["log", "info", "x.mcap"]
    assert _debug_first(["log", "info", "--", "--debug"]) == ["log", "info", "--", "--debug"]  # a file name


@pytest.mark.parametrize("where", ["before", "after"])
def test_debug_before_or_after_the_subcommand_shows_the_traceback(where: str, tmp_path: Path) -> None:
    args = ["stats", "anova", str(tmp_path / "none.csv"), "--dv", "y", "--within", "a", "--subject", "s"]
    assert _sa(args) == 2  # one line, exit 2
    with pytest.raises(SaError, match="none.csv"):  # the exception itself (a traceback on the terminal)
        main(["--debug", *args] if where == "before" else [*args, "--debug"])


# ------------------------------------------------------------------------------------------------ -q


def test_pybullet_banner_is_silenced_on_import() -> None:
    code = ("import sa_cli.sim.camera, sa_cli.sim.scenes; from sa_cli.sim.arm import p; "
            "c = p.connect(p.DIRECT); p.disconnect(c); print('ok')")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout == "ok\n" and res.stderr == ""  # no "pybullet build time: ..." on either stream


@pytest.mark.slow
def test_quiet_scene_rendering_prints_nothing(tmp_path: Path) -> None:
    sa = Path(sys.executable).with_name("sa")
    res = subprocess.run([str(sa), "-q", "perceive", "scenes", str(tmp_path / "gt"), "--n", "1", "--views", "0"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert res.stderr == "" and "pybullet" not in res.stdout
    assert sorted(p.name for p in (tmp_path / "gt").glob("*.npz")) == ["scene_0000_v+00.npz"]


# ------------------------------------------------------------------------------------ --map auto


def _kinova_bag(path: Path, n: int = 30, robot: str = "j2n6s300") -> np.ndarray:
    """A ROS1 bag as the Kinova driver writes it (tool_pose at 10 Hz), through rosbags' writer; its xyz."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    rng = np.random.default_rng(7)
    xyz = 0.4 + np.cumsum(rng.normal(0, 0.005, (n, 3)), axis=0)
    t0 = 1_600_000_000 * 10**9
    with Writer(path) as writer:
        conn = writer.add_connection(f"/{robot}_driver/out/tool_pose", "geometry_msgs/msg/PoseStamped", typestore=ts)
        for k in range(n):
            ns = t0 + k * 100_000_000
            stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
            msg = T["geometry_msgs/msg/PoseStamped"](
                header=T["std_msgs/msg/Header"](seq=k, stamp=stamp, frame_id=f"{robot}_link_base"),
                pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=xyz[k, 0], y=xyz[k, 1], z=xyz[k, 2]),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                ),
            )
            writer.write(conn, ns, ts.serialize_ros1(msg, "geometry_msgs/msg/PoseStamped"))
    return xyz


@pytest.fixture
def kinova_bag(tmp_path: Path) -> Path:
    path = tmp_path / "S1_T3_T2.bag"
    _kinova_bag(path)
    return path


def test_the_map_is_detected_from_the_topics(kinova_bag: Path, tmp_path: Path) -> None:
    assert recording_topics(kinova_bag) == ["/j2n6s300_driver/out/tool_pose"]
    assert resolve_map(kinova_bag) == "kinova"
    assert resolve_map(kinova_bag, "sa") == "sa"  # an explicit map is kept
    sa_log = tmp_path / "a.mcap"
    write_trials(sa_log, [example_trial(10, seed=1, trial_id="A")])
    assert resolve_map(sa_log) == "sa"
    (trial,) = load_trials(kinova_bag, use_cache=False)  # no topic_map: auto
    assert (trial.info.subject, trial.info.trial, trial.info.task) == ("1", 3, "2") and trial.n_steps == 30
    assert trial.x == pytest.approx(_kinova_bag(tmp_path / "again.bag"))  # the same seeded path


def test_no_fitting_map_names_the_topics(tmp_path: Path) -> None:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    strange = tmp_path / "strange.bag"
    with Writer(strange) as writer:
        conn = writer.add_connection("/turtle1/cmd_vel", "std_msgs/msg/String", typestore=ts)
        writer.write(conn, 1, ts.serialize_ros1(ts.types["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String"))
    with pytest.raises(SchemaError, match=r"no built-in topic map fits its topics \(/turtle1/cmd_vel\)"):
        resolve_map(strange)


def test_a_kinova_bag_is_read_everywhere_without_map(kinova_bag: Path, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "steps.csv"
    doc = _json(["log", "export", str(kinova_bag), "--out", str(out)], capsys)
    assert doc["trials"] == 1 and doc["rows"] == 30 and doc["failures"] == []
    goals = tmp_path / "goals.toml"
    goals.write_text('[[goal]]\nname = "cup"\nposition = [0.5, 0.4, 0.4]\n'
                     '[[goal]]\nname = "bowl"\nposition = [0.2, 0.6, 0.3]\n')
    doc = _json(["infer", "replay", str(kinova_bag), "--goals", str(goals), "--true-goal", "final",
                 "--out", str(tmp_path / "run")], capsys)
    assert doc["n_trials"] == 1 and doc["failures"] == []
    manifest = json.loads((tmp_path / "run" / "manifest.json").read_text())
    assert manifest["topic_map"] == "auto" and manifest["topic_maps"] == {str(kinova_bag): "kinova"}
    info = _json(["log", "info", str(kinova_bag)], capsys)["records"][0]
    assert info["map"] == "kinova" and info["trials"][0]["n_steps"] == 30
    assert _sa(["log", "export", str(kinova_bag), "--map", "sa", "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert "corrupt" not in err and str(kinova_bag) in err  # wrong map: a missing topic, not a "corrupt" bag


@pytest.mark.external
def test_a_real_kinova_bag_needs_no_map(external: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = external / "argallab" / "kd" / "S1_T3_T1.bag"
    doc = _json(["log", "export", str(bag), "--out", str(tmp_path / "kd.csv")], capsys)
    assert doc["trials"] == 1 and doc["failures"] == [] and doc["rows"] > 250


# ---------------------------------------------------------------------------------------- --json


@pytest.fixture
def two_logs(tmp_path: Path) -> list[Path]:
    paths = [tmp_path / "a.mcap", tmp_path / "b.mcap"]
    write_trials(paths[0], [example_trial(30, seed=1, trial_id="A")])
    write_trials(paths[1], [example_trial(20, seed=2, trial_id="B")])
    return paths


def test_log_info_json_has_one_shape(two_logs: list[Path], tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    one = _json(["log", "info", str(two_logs[0])], capsys)
    assert list(one) == ["records", "failures"] and len(one["records"]) == 1 and one["failures"] == []
    assert one["records"][0]["trials"][0]["trial_id"] == "A"
    two = _json(["log", "info", *map(str, two_logs)], capsys)
    assert [r["trials"][0]["trial_id"] for r in two["records"]] == ["A", "B"] and two["failures"] == []
    bad = tmp_path / "bad.mcap"
    bad.write_text("no")
    mixed = _json(["log", "info", str(two_logs[0]), str(bad)], capsys)
    assert len(mixed["records"]) == 1
    assert mixed["failures"] == [{"path": str(bad), "error": "not an MCAP file (bad magic bytes)"}]


def test_batch_json_always_has_failures(two_logs: list[Path], tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    for k, inputs in enumerate(([two_logs[0]], two_logs)):
        doc = _json(["log", "export", *map(str, inputs), "--out", str(tmp_path / f"s{k}.csv")], capsys)
        assert doc["failures"] == [] and doc["recordings"] == len(inputs)
        doc = _json(["infer", "replay", *map(str, inputs), "--out", str(tmp_path / f"run{k}"),
                     "--methods", "amnesic"], capsys)
        assert doc["failures"] == [] and doc["n_trials"] == len(inputs)
    bad = tmp_path / "bad.mcap"
    bad.write_text("no")
    doc = _json(["log", "export", str(two_logs[0]), str(bad), "--out", str(tmp_path / "s9.csv")], capsys)
    assert doc["failures"] == [{"path": str(bad), "error": "not an MCAP file (bad magic bytes)"}]


@pytest.mark.slow
def test_cloud_json_is_records_for_one_and_for_two(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from test_docking import rect_scene

    clouds = [tmp_path / "t1.npz", tmp_path / "t2.npz"]
    for k, path in enumerate(clouds):
        np.savez(path, xyz=(rect_scene(obstacle=k == 0)).astype(np.float32))
    for command in ("docking", "segment"):
        one = _json(["perceive", command, str(clouds[0])], capsys)
        assert list(one) == ["records", "failures"] and len(one["records"]) == 1 and one["failures"] == []
        two = _json(["perceive", command, *map(str, clouds)], capsys)
        assert [r["cloud"] for r in two["records"]] == ["t1", "t2"] and two["failures"] == []
        assert two["records"][0] == one["records"][0]
        if command == "docking":
            assert one["records"][0]["structures"][0]["shape"] == "rectangular"
    one = _json(["perceive", "grasps", str(clouds[0])], capsys)
    two = _json(["perceive", "grasps", *map(str, clouds)], capsys)
    assert list(one) == list(two) == ["format", "config", "records", "failures"]
    assert len(one["records"]) == 1 and len(two["records"]) == 2 and one["failures"] == two["failures"] == []
    assert two["records"][0]["objects"] == one["records"][0]["objects"]
