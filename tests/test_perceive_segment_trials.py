"""`sa perceive segment` over many clouds on 1 worker, 2 workers and dask (the same records and bytes, in
input order), and `sa perceive score-trials` (Table 5.7 similarity) with the deprecated
`score-grasps --trials` giving the same result.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.test_parallel_perceive_robot import _sa


def _tabletop(seed: int) -> np.ndarray:
    """Y-down camera frame: a table plane at y = 0.5 and two boxes 6 cm apart standing on it."""
    rng = np.random.default_rng(seed)
    parts = [np.column_stack([rng.uniform(-0.5, 0.5, 8000), np.full(8000, 0.5), rng.uniform(0.6, 1.4, 8000)])]
    for x0, h in ((-0.15, 0.12), (0.01, 0.2)):
        parts.append(np.column_stack([rng.uniform(x0, x0 + 0.1, 800), np.full(800, 0.5 - h),
                                      rng.uniform(0.9, 1.0, 800)]))
        parts.append(np.column_stack([rng.uniform(x0, x0 + 0.1, 800), rng.uniform(0.5 - h, 0.488, 800),
                                      np.full(800, 0.9)]))
    xyz = np.vstack(parts)
    return xyz + rng.normal(0, 0.001, xyz.shape)


@pytest.fixture(scope="module")
def clouds(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Three table-top clouds and an unreadable one, not in sorted order."""
    root = tmp_path_factory.mktemp("tabletops")
    paths = []
    for k in (2, 0, 1):
        p = root / f"table_{k}.npz"
        np.savez(p, xyz=_tabletop(k))
        paths.append(p)
    bad = root / "broken.npz"
    bad.write_text("not a cloud\n")
    return [paths[0], bad, paths[1], paths[2]]


def _segment(capsys: pytest.CaptureFixture[str], clouds: list[Path], out: Path, *ex: str) -> tuple[dict, bytes]:
    out.mkdir()
    code, doc, _ = _sa(capsys, "perceive", "segment", *clouds, "--out", out / "seg.json", *ex)
    assert code == 0
    return doc, (out / "seg.json").read_bytes()


def test_segment_many_clouds_on_a_process_pool_equals_this_process(
        clouds: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    here, here_bytes = _segment(capsys, clouds, tmp_path / "one", "--workers", "1")
    assert [r["cloud"] for r in here["records"]] == ["table_2", "table_0", "table_1"]  # the order given
    assert [f["path"] for f in here["failures"]] == [str(clouds[1])]  # the bad cloud is listed, the rest go on
    assert all(r["n_clusters"] == 2 and r["n_points"] == 11200 for r in here["records"])
    pooled, pooled_bytes = _segment(capsys, clouds, tmp_path / "two", "--workers", "2")
    assert pooled == here
    assert pooled_bytes == here_bytes


@pytest.mark.slow
def test_segment_many_clouds_on_dask_equals_this_process(
        clouds: list[Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("distributed")
    here, here_bytes = _segment(capsys, clouds, tmp_path / "one")
    there, there_bytes = _segment(capsys, clouds, tmp_path / "dask", "--executor", "dask", "--workers", "2")
    assert there == here
    assert there_bytes == here_bytes


def test_segment_scheduler_without_dask_executor_is_exit_2(clouds: list[Path],
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _sa(capsys, "perceive", "segment", clouds[0], "--scheduler", "tcp://127.0.0.1:9")
    assert code == 2 and "--scheduler" in err


# ------------------------------------------------------------------------------------ score-trials


@pytest.fixture(scope="module")
def trial_and_grasps(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A recording whose last pose is a top-down grasp at (0.5, 0.0, 0.1), and grasps 3 cm and 20 cm away."""
    from sa_cli.replay import Trial, TrialInfo, write_trials

    root = tmp_path_factory.mktemp("trials")
    n = 5
    t = np.arange(n) * 0.1
    x = np.column_stack([np.linspace(0.2, 0.5, n), np.zeros(n), np.full(n, 0.1)])
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))  # 180° about x: the tool's z points down
    goals = np.array([[0.5, 0.0, 0.1, 0, 0, 0, 1.0]])
    info = TrialInfo(goal_names=("mug",), initial_goal="mug")
    trial = Trial.create(info=info, trial_id="T1", source="", start_ns=0, t=t, x=x, q=q,
                         u_h=np.zeros((n, 6)), gripper=np.zeros(n), mode=np.zeros(n, int), goals=goals,
                         goal_names=("mug",), true_goal=np.zeros(n, int))
    log = write_trials(root / "t1.mcap", [trial])
    down = np.diag([1.0, -1.0, -1.0])

    def pose(p: list[float]) -> list[list[float]]:
        m = np.eye(4)
        m[:3, :3] = down
        m[:3, 3] = p
        return m.tolist()

    doc = {"format": "sa-grasps/1", "clouds": [{"source": "scene", "frame": "base", "objects": [
        {"object_id": 0, "grasps": [{"kind": "top", "pose": pose([0.5, 0.03, 0.1])}]},
        {"object_id": 1, "grasps": [{"kind": "side", "pose": pose([0.7, 0.0, 0.1])}]},
    ]}]}
    grasps = root / "grasps.json"
    grasps.write_text(json.dumps(doc))
    return log, grasps


def test_score_trials_nearest_grasp_by_hand(trial_and_grasps: tuple[Path, Path], tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    log, grasps = trial_and_grasps
    code, doc, _ = _sa(capsys, "perceive", "score-trials", log, "--grasps", grasps, "--out", tmp_path / "t.csv")
    assert code == 0
    sim = doc["human_similarity"]
    # the nearest grasp is object 0, 3 cm to the side with the same orientation: δT = 3 cm, no rotation
    assert sim["n"] == 1
    assert sim["mean"]["dT_cm"] == pytest.approx(3.0, abs=1e-9)
    for k in ("dR_deg", "dP_deg", "dY_deg"):
        assert sim["mean"][k] == pytest.approx(0.0, abs=1e-6)
    table = (tmp_path / "t.csv").read_text().splitlines()
    assert table[0].startswith("trial_id,object_id,kind") and table[1].startswith("T1,0,top")


def test_deprecated_score_grasps_trials_gives_the_same_result(trial_and_grasps: tuple[Path, Path],
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    log, grasps = trial_and_grasps
    _, new, _ = _sa(capsys, "perceive", "score-trials", log, "--grasps", grasps)
    code, old, err = _sa(capsys, "perceive", "score-grasps", "--trials", log, "--grasps", grasps)
    assert code == 0 and old == new
    assert "deprecated" in err and "score-trials" in err


def test_score_trials_bad_grasps_file_is_one_line_exit_2(trial_and_grasps: tuple[Path, Path], tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]) -> None:
    log, _ = trial_and_grasps
    bad = tmp_path / "g.json"
    bad.write_text("[1, 2]")
    code, _, err = _sa(capsys, "perceive", "score-trials", log, "--grasps", bad)
    assert code == 2 and "g.json" in err and "Traceback" not in err
