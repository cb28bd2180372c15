"""`sa perceive docking|grasps` over many clouds and `sa robot replay` over many recordings: the same outputs,
in input order, from this process, a process pool and a dask LocalCluster; a bad input is a failure, the rest go on.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

from sa_cli.cli import main


def _sa(capsys: pytest.CaptureFixture[str], *args: str | Path) -> tuple[int, dict, str]:
    """Run `sa ... --json`; (exit code, the JSON document on stdout, stderr)."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(["-q", *map(str, args), "--json"])
    out, err = capsys.readouterr()
    return int(exc.value.code or 0), json.loads(out) if out.strip() else {}, err


def _digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def clouds(tmp_path_factory: pytest.TempPathFactory) -> dict[str, list[Path]]:
    """Rendered docking views and object scenes (PyBullet ground truth), and one unreadable cloud."""
    from sa_cli.pipelines.perceive import generate_scenes

    root = tmp_path_factory.mktemp("clouds")
    dock = generate_scenes(root / "dock", "docking", 1, seed=1, views=(0, 45))
    objs = generate_scenes(root / "objs", "objects", 2, seed=11)
    bad = root / "broken.npz"
    bad.write_text("not a cloud\n")
    # reversed: the records must follow the order given, not the sorted or completion order
    return {"docking": [*reversed(dock.clouds), bad], "objects": [bad, *reversed(objs.clouds)]}


def _docking(capsys: pytest.CaptureFixture[str], clouds: list[Path], out: Path, *ex: str) -> dict:
    code, doc, _ = _sa(capsys, "perceive", "docking", *clouds, "--out", out / "docking.json", "--png", out / "png", *ex)
    assert code == 0
    return doc


def _grasps(capsys: pytest.CaptureFixture[str], clouds: list[Path], out: Path, *ex: str) -> dict:
    code, doc, _ = _sa(capsys, "perceive", "grasps", *clouds, "--out", out / "grasps.json", *ex)
    assert code == 0
    return doc


def _check_docking(doc: dict, clouds: list[Path]) -> None:
    good = [p for p in clouds if p.name != "broken.npz"]
    assert [r["cloud"] for r in doc["records"]] == [p.stem for p in good]
    assert [f["path"] for f in doc["failures"]] == [str(clouds[-1])]
    assert all(r["structures"] for r in doc["records"])  # every rendered view sees its table


def test_docking_and_grasps_on_a_process_pool_equal_this_process(
        clouds: dict[str, list[Path]], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "one").mkdir()
    (tmp_path / "two").mkdir()
    here = _docking(capsys, clouds["docking"], tmp_path / "one", "--workers", "1")
    pooled = _docking(capsys, clouds["docking"], tmp_path / "two", "--workers", "2")
    _check_docking(here, clouds["docking"])
    assert pooled == here
    g_here = _grasps(capsys, clouds["objects"], tmp_path / "one")
    g_pooled = _grasps(capsys, clouds["objects"], tmp_path / "two", "--workers", "2")
    assert [r["source"] for r in g_here["records"]] == [str(p) for p in clouds["objects"][1:]]
    assert [f["path"] for f in g_here["failures"]] == [str(clouds["objects"][0])]
    assert all(r["objects"] for r in g_here["records"])
    assert g_pooled == g_here
    one, two = _digests(tmp_path / "one"), _digests(tmp_path / "two")
    assert sorted(one) == ["docking.json", "grasps.json", *sorted(f"png/{p.stem}.png" for p in clouds["docking"][:-1])]
    assert two == one  # JSON and PNGs byte for byte


@pytest.mark.slow
def test_docking_and_grasps_on_dask_equal_this_process(
        clouds: dict[str, list[Path]], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("distributed")
    (tmp_path / "one").mkdir()
    (tmp_path / "dask").mkdir()
    here = _docking(capsys, clouds["docking"], tmp_path / "one")
    there = _docking(capsys, clouds["docking"], tmp_path / "dask", "--executor", "dask", "--workers", "2")
    _check_docking(there, clouds["docking"])
    assert there == here
    assert _grasps(capsys, clouds["objects"], tmp_path / "dask", "--executor", "dask", "--workers", "2") == \
        _grasps(capsys, clouds["objects"], tmp_path / "one")
    assert _digests(tmp_path / "dask") == _digests(tmp_path / "one")


def test_perceive_scheduler_without_dask_is_exit_2(clouds: dict[str, list[Path]],
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    for cmd in ("docking", "grasps"):
        code, doc, err = _sa(capsys, "perceive", cmd, clouds["objects"][1], "--scheduler", "tcp://127.0.0.1:9")
        assert code == 2 and doc == {} and "--scheduler needs --executor dask" in err


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """An IK recording (step 10 out of reach), an unreadable one, a joint recording 4 mm off along z."""
    from test_robot_replay import _trial

    from sa_cli.replay import write_trials

    root = tmp_path_factory.mktemp("bags")
    ik, bad, fk = root / "ik.mcap", root / "broken.mcap", root / "fk.mcap"
    write_trials(ik, [_trial(30, with_joints=False, far_steps=(10,))])
    bad.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 64)
    trial = _trial(30)
    write_trials(fk, [trial.with_(x=trial.x + [0.0, 0.0, 0.004])])
    return [ik, bad, fk]


def _replay(capsys: pytest.CaptureFixture[str], logs: list[Path], out: Path, *ex: str) -> dict:
    code, doc, err = _sa(capsys, "robot", "replay", *logs, "--out", out / "run", "--frames", out / "frames",
                         "--every", "10", *ex)
    assert code == 0, err
    return doc


def _outputs(out: Path) -> dict[str, object]:
    """Every file but the timings: summary.json without elapsed_s, the rest (steps.csv, frames) as digests."""
    files: dict[str, object] = {}
    for p in sorted(out.rglob("*")):
        name = str(p.relative_to(out))
        if p.name == "summary.json":
            doc = json.loads(p.read_text())
            files[name] = [{k: v for k, v in t.items() if k != "elapsed_s"} for t in doc.pop("trials")]
            files[name + ":totals"] = {k: v for k, v in doc.items() if k != "elapsed_s"}
        elif p.is_file() and p.name != "manifest.json":
            files[name] = hashlib.sha256(p.read_bytes()).hexdigest()
    return files


def _no_timings(doc: object) -> object:
    """`doc` without its wall-clock ``elapsed_s`` fields (the only ones allowed to differ)."""
    if isinstance(doc, dict):
        return {k: _no_timings(v) for k, v in doc.items() if k != "elapsed_s"}
    if isinstance(doc, list):
        return [_no_timings(v) for v in doc]
    return doc


def _check_replay(doc: dict, logs: list[Path], out: Path) -> None:
    ik, bad, fk = logs
    assert [r["recording"] for r in doc["records"]] == [str(ik), str(fk)]
    assert [f["path"] for f in doc["failures"]] == [str(bad)]
    ik_sum, fk_sum = doc["records"]
    assert ik_sum["n_unreachable"] == 1 and ik_sum["trials"][0]["unreachable_steps"] == [10]
    assert fk_sum["fk_error_median_m"] == pytest.approx(0.004, abs=1e-5)  # the recorded 4 mm offset
    for name in ("ik", "fk"):
        assert (out / "run" / name / "manifest.json").is_file()
        assert (out / "run" / name / "steps.csv").read_text().count("\n") == 31
        assert sorted(p.name for p in (out / "frames" / name).iterdir()) == [
            "synthetic_00000.png", "synthetic_00010.png", "synthetic_00020.png"]
    assert not (out / "run" / "broken").exists()


def test_robot_replay_many_recordings_on_a_process_pool(recordings: list[Path], tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    here = _replay(capsys, recordings, tmp_path / "one")
    _check_replay(here, recordings, tmp_path / "one")
    pooled = _replay(capsys, recordings, tmp_path / "two", "--workers", "2")
    assert _no_timings(pooled) == _no_timings(here)
    assert _outputs(tmp_path / "two") == _outputs(tmp_path / "one")
    # outputs exist: refused before anything runs (exit 2); --strict: the broken recording makes it exit 2
    # (PartialFailure) after the good ones are written
    code, doc, err = _sa(capsys, "robot", "replay", *recordings, "--out", tmp_path / "one" / "run")
    assert code == 2 and doc == {} and "exists" in err
    code, doc, err = _sa(capsys, "robot", "replay", *recordings, "--out", tmp_path / "one" / "run", "--force",
                         "--strict")
    assert code == 2 and len(doc["records"]) == 2 and "1 of 3 recording(s) failed (--strict)" in err
    # only bad recordings: one line, exit 2
    code, doc, err = _sa(capsys, "robot", "replay", recordings[1], "--out", tmp_path / "bad")
    assert code == 2 and doc == {} and str(recordings[1]) in err


@pytest.mark.slow
def test_robot_replay_many_recordings_on_dask(recordings: list[Path], tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("distributed")
    here = _replay(capsys, recordings, tmp_path / "one")
    there = _replay(capsys, recordings, tmp_path / "dask", "--executor", "dask", "--workers", "2")
    _check_replay(there, recordings, tmp_path / "dask")
    assert _no_timings(there) == _no_timings(here)
    assert _outputs(tmp_path / "dask") == _outputs(tmp_path / "one")


def test_replay_targets_layout_and_clashing_names(tmp_path: Path) -> None:
    from sa_cli.errors import ConfigError
    from sa_cli.pipelines.robot import replay_targets

    assert replay_targets(["a/x.mcap"], tmp_path / "out", tmp_path / "fr") == [(tmp_path / "out", tmp_path / "fr")]
    assert replay_targets(["a/x.mcap", "b/.y.bag", "rosbag2_dir"], tmp_path / "out") == [
        (tmp_path / "out" / "x", None), (tmp_path / "out" / "%2Ey", None), (tmp_path / "out" / "rosbag2_dir", None)]
    with pytest.raises(ConfigError, match="a/x.mcap and b/x.bag would both write"):
        replay_targets(["a/x.mcap", "b/x.bag"], tmp_path / "out")
