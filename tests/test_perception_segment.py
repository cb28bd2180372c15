"""Segmentation: RANSAC planes and circles, Euclidean clusters, 2-D shapes, the table-top pipeline."""

from __future__ import annotations

import json
from collections import deque
from pathlib import Path

import numpy as np
import pytest

from sa_cli.algorithms.perception.segment import (
    SegmentConfig,
    convex_hull_2d,
    euclidean_clusters,
    horizontal_planes,
    hough_circle,
    min_area_rectangle,
    polygon_area,
    ransac_circle,
    ransac_plane,
    sample_polygon,
    segment_scene,
)
from sa_cli.errors import ConfigError

MOSD = ["test0", "test35", "test45", "test60"]


def _plane_points(rng: np.random.Generator, n: int, normal: np.ndarray, d: float, noise: float) -> np.ndarray:
    normal = normal / np.linalg.norm(normal)
    a = np.cross(normal, [1.0, 0, 0] if abs(normal[0]) < 0.9 else [0, 1.0, 0])
    a /= np.linalg.norm(a)
    b = np.cross(normal, a)
    uv = rng.uniform(-1, 1, (n, 2))
    return uv[:, :1] * a + uv[:, 1:] * b - d * normal + rng.normal(0, noise, (n, 1)) * normal


def test_ransac_plane_recovers_plane_and_inliers() -> None:
    rng = np.random.default_rng(0)
    normal = np.array([0.1, -0.9, -0.4])
    normal /= np.linalg.norm(normal)
    pts = np.vstack([_plane_points(rng, 3000, normal, 0.6, 0.002), rng.uniform(-1, 1, (1000, 3))])
    fit = ransac_plane(pts, 0.01, seed=1)
    assert fit is not None
    n = fit.coefficients[:3] * np.sign(fit.coefficients[:3] @ normal)
    np.testing.assert_allclose(n, normal, atol=2e-3)
    # every true inlier is found; outliers inside the slab are the only extra (uniform: ≈ 1% of them)
    inl = set(fit.inliers.tolist())
    assert set(range(3000)) <= inl
    assert len(inl) - 3000 < 40
    again = ransac_plane(pts, 0.01, seed=1)
    np.testing.assert_array_equal(again.inliers, fit.inliers)
    assert fit.iterations < 200  # adaptive: inlier ratio 0.75 needs ~13 samples at p = 0.999


def test_ransac_plane_axis_constraint_prefers_horizontal() -> None:
    rng = np.random.default_rng(1)
    wall = _plane_points(rng, 4000, np.array([0, 0, 1.0]), -2.0, 0.001)  # vertical in a Y-down frame
    table = _plane_points(rng, 2000, np.array([0, -1.0, 0]), 0.5, 0.001)
    pts = np.vstack([wall, table])
    free = ransac_plane(pts, 0.01, seed=0)
    assert abs(free.coefficients[2]) > 0.99
    up = ransac_plane(pts, 0.01, seed=0, axis=np.array([0, -1.0, 0]), max_angle_deg=10)
    assert up.coefficients[1] < -0.99
    # all table points, plus the wall's strip inside the slab (2 cm of its 2 m height: ≈ 40 points)
    assert set(range(4000, 6000)) <= set(up.inliers.tolist()) and len(up.inliers) - 2000 < 70


def test_horizontal_planes_heights() -> None:
    rng = np.random.default_rng(2)
    cam_h = 1.3
    floor = _plane_points(rng, 5000, np.array([0, -1.0, 0]), cam_h, 0.002)  # y = +1.3 (Y down)
    table = _plane_points(rng, 3000, np.array([0, -1.0, 0]), cam_h - 0.75, 0.002)
    planes = horizontal_planes(np.vstack([floor, table]), up=np.array([0, -1.0, 0]), camera_height=cam_h,
                               threshold=0.01, min_points=1000, seed=0)
    heights = sorted(round(p.height, 2) for p in planes)
    assert heights == [0.0, 0.75]
    high = horizontal_planes(np.vstack([floor, table]), up=np.array([0, -1.0, 0]), camera_height=cam_h,
                             threshold=0.01, min_points=1000, min_height=0.7, seed=0)
    assert len(high) == 1 and abs(high[0].height - 0.75) < 0.005


def _naive_clusters(xyz: np.ndarray, tol: float) -> list[set[int]]:
    left = set(range(len(xyz)))
    out = []
    while left:
        seed = left.pop()
        comp, queue = {seed}, deque([seed])
        while queue:
            i = queue.popleft()
            near = [j for j in list(left) if np.linalg.norm(xyz[i] - xyz[j]) <= tol]
            for j in near:
                left.remove(j)
                comp.add(j)
                queue.append(j)
        out.append(comp)
    return out


def test_euclidean_clusters_match_naive_bfs() -> None:
    rng = np.random.default_rng(3)
    blobs = [rng.normal(c, 0.01, (60, 3)) for c in ([0, 0, 0], [0.1, 0, 0], [0, 0.2, 0.05])]
    xyz = np.vstack(blobs)
    got = euclidean_clusters(xyz, 0.03, voxel=0)
    want = _naive_clusters(xyz, 0.03)
    assert sorted(sorted(g.tolist()) for g in got) == sorted(sorted(w) for w in want)
    voxel = euclidean_clusters(xyz, 0.03)  # with the voxel grid (tolerance / 2)
    assert len(voxel) == 3 and sorted(len(g) for g in voxel) == [60, 60, 60]
    assert len(euclidean_clusters(xyz, 0.03, min_size=61)) == 0


def test_min_area_rectangle_rotated() -> None:
    rng = np.random.default_rng(4)
    local = rng.uniform([-0.8, -0.4], [0.8, 0.4], (2000, 2))
    local = np.vstack([local, [[-0.8, -0.4], [0.8, -0.4], [0.8, 0.4], [-0.8, 0.4]]])
    th = np.radians(27)
    rot = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    pts = local @ rot.T + [2.0, 1.0]
    rect = min_area_rectangle(pts)
    np.testing.assert_allclose(rect.size, (1.6, 0.8), atol=1e-9)
    np.testing.assert_allclose(rect.center, [2.0, 1.0], atol=1e-9)
    assert abs(rect.angle - th) < 1e-9
    # brute force over 0.1° steps never beats it
    areas = []
    for a in np.radians(np.arange(0, 90, 0.1)):
        c, s = np.cos(a), np.sin(a)
        x, y = pts @ [c, s], pts @ [-s, c]
        areas.append(np.ptp(x) * np.ptp(y))
    assert rect.size[0] * rect.size[1] <= min(areas) + 1e-9
    hull = convex_hull_2d(pts)
    assert abs(polygon_area(hull) - 1.28) < 1e-9


def test_hough_circle_and_ransac_circle() -> None:
    ang = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    circle = np.column_stack([0.6 * np.cos(ang), 0.6 * np.sin(ang)]) + [1.0, 2.0]
    h = hough_circle(circle, cell=0.02, r_min=0.2, r_max=1.0)
    assert abs(h.radius - 0.6) <= 0.02 and np.linalg.norm(h.center - [1, 2]) <= 0.03
    assert h.support > 0.95 and h.coverage > 0.9
    square = sample_polygon(np.array([[0, 0], [1.2, 0], [1.2, 1.2], [0, 1.2]]), 0.01)
    hs = hough_circle(square, cell=0.02, r_min=0.2, r_max=1.0)
    assert hs.support < 0.5
    rng = np.random.default_rng(5)
    noisy = np.vstack([circle + rng.normal(0, 0.003, circle.shape), rng.uniform(0, 3, (200, 2))])
    rc = ransac_circle(noisy, 0.01, seed=0)
    assert abs(rc.radius - 0.6) < 0.003 and np.linalg.norm(rc.center - [1, 2]) < 0.003
    assert 395 <= np.sum(rc.inliers < 400) and rc.support > 0.6


def _tabletop(rng: np.random.Generator, touching: bool) -> tuple[np.ndarray, np.ndarray]:
    """A Y-down camera frame: table plane y = 0.5, boxes 12 and 20 cm tall on it; labels mOSD-style."""
    table = np.column_stack([rng.uniform(-0.5, 0.5, 20000), np.full(20000, 0.5), rng.uniform(0.6, 1.4, 20000)])
    boxes, labels = [], [np.ones(20000, dtype=int)]
    gap = 0.0 if touching else 0.06
    for k, (x0, h) in enumerate([(-0.15, 0.12), (0.0 + gap, 0.2)]):
        top = np.column_stack([rng.uniform(x0, x0 + 0.1, 1500), np.full(1500, 0.5 - h), rng.uniform(0.9, 1.0, 1500)])
        front = np.column_stack([rng.uniform(x0, x0 + 0.1, 1500), rng.uniform(0.5 - h, 0.5 - 0.012, 1500),
                                 np.full(1500, 0.9)])
        boxes += [top, front]
        labels += [np.full(3000, 10 * (k + 2))]
    if touching:  # the second box starts where the first ends
        boxes[2][:, 0] += -0.05
        boxes[3][:, 0] += -0.05
    xyz = np.vstack([table, *boxes])
    lab = np.concatenate(labels)
    # the sensor sees no table under the boxes
    under = np.zeros(len(xyz), dtype=bool)
    for b in boxes[::2]:
        lo, hi = b.min(axis=0), b.max(axis=0)
        under |= (lab == 1) & (xyz[:, 0] >= lo[0]) & (xyz[:, 0] <= hi[0]) & (xyz[:, 2] >= lo[2]) & (xyz[:, 2] <= hi[2])
    xyz, lab = xyz[~under], lab[~under]
    return xyz + rng.normal(0, 0.001, xyz.shape), lab


def test_segment_scene_separated_and_touching() -> None:
    rng = np.random.default_rng(6)
    xyz, lab = _tabletop(rng, touching=False)
    seg = segment_scene(xyz)
    assert len(seg.clusters) == 2 and not seg.warnings
    truth = lab == 1
    pred = np.zeros(len(xyz), dtype=bool)
    pred[seg.table_indices] = True
    assert (pred & truth).sum() / pred.sum() > 0.99 and (pred & truth).sum() / truth.sum() > 0.99
    for c in seg.clusters:
        assert len(np.unique(lab[c.indices])) == 1
    xyz, lab = _tabletop(rng, touching=True)
    seg = segment_scene(xyz)
    merged = [c for c in seg.clusters if len(np.unique(lab[c.indices])) > 1]
    assert merged and all(c.may_be_merged for c in merged) and seg.warnings


def test_segment_config_validation() -> None:
    with pytest.raises(ConfigError):
        SegmentConfig(voxel=0.02, cluster_tolerance=0.02).validate()
    with pytest.raises(ConfigError):
        SegmentConfig(plane_threshold=0).validate()


# ------------------------------------------------------------------ real mOSD clouds


@pytest.fixture(scope="module")
def mosd(external: Path) -> dict[str, tuple]:
    from sa_cli.replay.clouds import read_cloud

    out = {}
    for name in MOSD:
        cloud = read_cloud(external / "pcl" / f"pcldata_segmentation_mOSD_test_{name}.pcd")
        out[name] = (cloud, segment_scene(cloud.xyz))
    return out


@pytest.mark.external
@pytest.mark.parametrize("name", MOSD)
def test_mosd_table_plane_precision_recall(mosd: dict, name: str) -> None:
    cloud, seg = mosd[name]
    truth = (cloud.label >= 1) & (cloud.label <= 9)
    pred = np.zeros(len(cloud), dtype=bool)
    pred[seg.table_indices] = True
    tp = (truth & pred).sum()
    assert tp / pred.sum() >= 0.98
    assert tp / truth.sum() >= 0.98


@pytest.mark.external
def test_mosd_test0_every_object_one_cluster(mosd: dict) -> None:
    cloud, seg = mosd["test0"]
    objects = np.unique(cloud.label[cloud.label >= 10] // 10)
    assert len(seg.clusters) == len(objects) == 2
    for c in seg.clusters:
        ids, counts = np.unique(cloud.label[c.indices] // 10, return_counts=True)
        assert counts.max() / counts.sum() > 0.99
        obj = ids[np.argmax(counts)]
        assert counts.max() / np.sum(cloud.label // 10 == obj) > 0.95
    assert not seg.warnings


@pytest.mark.external
@pytest.mark.parametrize("name", ["test35", "test60"])
def test_mosd_touching_objects_reported(mosd: dict, name: str) -> None:
    cloud, seg = mosd[name]
    def second_object(c: object) -> int:
        counts = np.sort(np.unique(cloud.label[c.indices] // 10, return_counts=True)[1])
        return int(counts[-2]) if len(counts) > 1 else 0

    merged = [c for c in seg.clusters if second_object(c) > 500]
    assert merged, "the scene really has merged clusters"
    assert merged[0].may_be_merged  # the largest merged cluster is reported ...
    assert sum(c.may_be_merged for c in merged) >= len(merged) / 2  # ... and most of the others
    assert any("may be several touching objects" in w for w in seg.warnings)


@pytest.mark.external
@pytest.mark.slow
def test_cli_segment_json_and_score(external: Path, tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from sa_cli.cli import app

    cloud = external / "pcl" / "pcldata_segmentation_mOSD_test_test35.pcd"
    runner = CliRunner()
    res = runner.invoke(app, ["perceive", "segment", str(cloud), "--json", "--out", str(tmp_path / "s.json")])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout[res.stdout.index("{"):])["records"][0]
    assert data["may_be_merged"] and data["nan_dropped"] == 134084
    assert max(data["table_indices"]) < 307200  # indices in the file's organized order
    res = runner.invoke(app, ["perceive", "score", str(external / "pcl"), str(tmp_path / "s.json"),
                              "--kind", "segmentation", "--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout[res.stdout.index("["):])
    assert rows[0]["table_precision"] >= 0.98 and rows[0]["table_recall"] >= 0.98 and rows[0]["merge_warned"]


def test_cli_segment_missing_file_exit_2(tmp_path: Path) -> None:
    from sa_cli.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["perceive", "segment", str(tmp_path / "none.pcd"), "--strict"])
    assert exc.value.code != 0
