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
    dock = generate_scenes(root / "dock", "docking", 2, seed=1, views=(0, 45))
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
