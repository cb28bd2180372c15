"""Docking detection (§5.2) on analytic clouds, the candidate rules, matching and scoring."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sa_cli.algorithms.perception.docking import (
    INCH,
    Candidate,
    DockingConfig,
    box_footprint,
    circle_candidates,
    classify_surface,
    clearance_scene,
    detect_docking,
    edge_candidates,
    evaluate_candidate,
    ground_view,
    match_locations,
    nearest_boundary_point,
    surface_candidates,
)
from sa_cli.errors import ConfigError

CAM_H = 1.30


def _level(ground_x: np.ndarray, ground_z: np.ndarray, height: np.ndarray, cam_h: float = CAM_H) -> np.ndarray:
    """Level camera frame (X right, Y down, Z forward) from ground coordinates and heights."""
    return np.column_stack([ground_x, cam_h - height, ground_z])


def _grid(x0: float, x1: float, z0: float, z1: float, step: float) -> tuple[np.ndarray, np.ndarray]:
    gx, gz = np.meshgrid(np.arange(x0, x1 + 1e-9, step), np.arange(z0, z1 + 1e-9, step))
    return gx.ravel(), gz.ravel()


def _column(x: float, z: float, r: float, h0: float, h1: float, step: float = 0.01) -> np.ndarray:
    gx, gz = _grid(x - r, x + r, z - r, z + r, step)
    hs = np.arange(h0, h1, step)
    return _level(np.repeat(gx, len(hs)), np.repeat(gz, len(hs)), np.tile(hs, len(gx)))


def rect_scene(obstacle: bool = True) -> np.ndarray:
    """A 1.6 × 0.9 m table 0.75 m high centred 2.5 m ahead, legs at the corners, a box under the near edge."""
    parts = []
    fx, fz = _grid(-2.5, 2.5, 0.8, 5.0, 0.04)
    parts.append(_level(fx, fz, np.zeros_like(fx)))
    tx, tz = _grid(-0.8, 0.8, 2.05, 2.95, 0.01)
    parts.append(_level(tx, tz, np.full_like(tx, 0.75)))
    for sx in (-0.75, 0.75):
        for sz in (2.1, 2.9):
            parts.append(_column(sx, sz, 0.025, 0.0, 0.73))
    if obstacle:  # a 30 cm box on the floor under the near edge, right of centre
        gx, gz = _grid(0.25, 0.55, 2.1, 2.4, 0.02)
        hs = np.arange(0.0, 0.3, 0.02)
        parts.append(_level(np.repeat(gx, len(hs)), np.repeat(gz, len(hs)), np.tile(hs, len(gx))))
    return np.vstack(parts)


def round_scene() -> np.ndarray:
    parts = []
    fx, fz = _grid(-2.5, 2.5, 0.8, 5.0, 0.04)
    parts.append(_level(fx, fz, np.zeros_like(fx)))
    tx, tz = _grid(-0.7, 0.7, 1.8, 3.2, 0.01)
    keep = np.hypot(tx, tz - 2.5) <= 0.65
    parts.append(_level(tx[keep], tz[keep], np.full(keep.sum(), 0.74)))
    parts.append(_column(0.0, 2.5, 0.05, 0.0, 0.72))
    return np.vstack(parts)


def test_edge_candidates_rule() -> None:
    cfg = DockingConfig()
    pts = edge_candidates(np.array([0.0, 0.0]), np.array([2.0, 0.0]), cfg)
    # centres in [w/2 + c, 2 - w/2 - c] = [0.481, 1.519], every 0.25 m from the midpoint
    np.testing.assert_allclose(pts[:, 0], [0.5, 0.75, 1.0, 1.25, 1.5])
    assert len(edge_candidates(np.zeros(2), np.array([0.9, 0.0]), cfg)) == 0  # shorter than w + 2c
    ring = circle_candidates(np.zeros(2), 0.6, np.array([0.0, -3.0]), cfg)
    assert len(ring) == int(2 * np.pi * 0.6 / 0.25)
    np.testing.assert_allclose(ring[0], [0.0, -0.6], atol=1e-12)  # the first faces the camera
    q, e = nearest_boundary_point(np.array([0.05, 0.1]), np.array([[0, 0], [2, 0], [2, 0.5], [0, 0.5]]),
                                  np.array([1, 0.25]), None, cfg)  # short sides (0.5 m) cannot take the box
    assert e == 0 and np.allclose(q, [cfg.box_width / 2 + cfg.corner_clearance, 0.0])  # clamped off the corner


def test_box_footprint_size() -> None:
    cfg = DockingConfig()
    foot = box_footprint(np.array([1.0, 2.0]), np.array([0.0, 1.0]), cfg)
    assert foot[:, 0].max() - foot[:, 0].min() == pytest.approx(30 * INCH)
    assert foot[:, 1].min() == pytest.approx(2.0) and foot[:, 1].max() == pytest.approx(2.0 + 19 * INCH)


def test_named_steps_by_hand() -> None:
    """The §5.2 steps `detect_docking` composes, each on an input worked out by hand."""
    cfg = DockingConfig()
    # level frame (up = −Y), camera 1.30 m up: ground (u, v) = (X, Z), height = 1.30 − Y
    view = ground_view(np.array([[1.0, 0.3, 2.0], [-0.5, 1.3, 4.0]]), cfg)
    np.testing.assert_allclose(view.basis, [[1, 0, 0], [0, 0, 1], [0, -1, 0]], atol=1e-15)
    np.testing.assert_allclose(view.ground, [[1.0, 2.0], [-0.5, 4.0]])
    np.testing.assert_allclose(view.height, [1.0, 0.0])
    # a 2.0 × 0.5 m top: rectangular, only the long edges take the 30 in box (+ 10 cm from each corner):
    # centres at 0.5, 0.75, 1.0, 1.25, 1.5 m along each (test_edge_candidates_rule), heading inward
    gx, gz = np.meshgrid(np.arange(0.0, 2.0 + 1e-9, 0.02), np.arange(0.0, 0.5 + 1e-9, 0.02))
    top = np.column_stack([gx.ravel(), gz.ravel()])
    shape = classify_surface(top, cfg, np.random.SeedSequence(0))
    assert shape.shape == "rectangular" and shape.radius is None
    assert shape.rect.size == pytest.approx((2.0, 0.5))
    cands = surface_candidates(shape, [], cfg)
    assert len(cands) == 10 and not any(c.anchored for c in cands)
    along = sorted(round(float(c.ground[0]), 6) for c in cands)
    assert along == [0.5, 0.5, 0.75, 0.75, 1.0, 1.0, 1.25, 1.25, 1.5, 1.5]
    for c in cands:  # on an edge z = 0 or z = 0.5, pointing across the table
        z = float(c.ground[1])
        assert z == pytest.approx(0.0, abs=1e-9) or z == pytest.approx(0.5, abs=1e-9)
        assert np.sign(c.inward[1]) == (1 if z < 0.25 else -1) and c.inward[0] == pytest.approx(0.0, abs=1e-9)
    # a disc of radius 0.6 m: circular; every 25 cm of arc → floor(2π·0.6 / 0.25) = 15 candidates
    dx, dz = np.meshgrid(np.arange(-0.6, 0.6 + 1e-9, 0.01), np.arange(-0.6, 0.6 + 1e-9, 0.01))
    disc = np.column_stack([dx.ravel(), dz.ravel() + 2.5])[np.hypot(dx.ravel(), dz.ravel()) <= 0.6]
    round_shape = classify_surface(disc, cfg, np.random.SeedSequence(0))
    assert round_shape.shape == "circular" and round_shape.radius == pytest.approx(0.6, abs=0.02)
    assert len(surface_candidates(round_shape, [], cfg)) == 15
    # the clearance test: one box with 29 band points inside is safe (limit 30), with 30 blocked
    inside = np.column_stack([np.full(30, 1.0), np.full(30, cfg.camera_height - 0.3), np.linspace(-0.3, -0.1, 30)])
    cand = Candidate(ground=np.array([1.0, 0.0]), inward=np.array([0.0, -1.0]), edge=0, anchored=False)
    for n in (29, 30):
        v = ground_view(inside[:n], cfg)
        loc = evaluate_candidate(cand, clearance_scene(v, [], cfg), v, structure_id=3, shape="rectangular", cfg=cfg)
        assert loc.points_in_box == n and loc.safe == (n < 30) and (loc.status == "blocked") == (n == 30)
        assert loc.structure_id == 3 and loc.yaw == pytest.approx(np.pi)  # facing −v: atan2(0, −1)
        np.testing.assert_allclose(loc.position, [1.0, cfg.camera_height, 0.0])  # on the ground below


def test_rectangular_table_edges_and_blocked_box() -> None:
    res = detect_docking(rect_scene())
    assert len(res.structures) == 1
    s = res.structures[0]
    assert s.shape == "rectangular" and s.height == pytest.approx(0.75, abs=0.005)
    np.testing.assert_allclose(sorted(np.round(s.corners[:, 0], 2)), [-0.8, -0.8, 0.8, 0.8], atol=0.011)
    near = [loc for loc in res.locations if abs(loc.ground[1] - 2.05) < 0.02]
    far = [loc for loc in res.locations if abs(loc.ground[1] - 2.95) < 0.02]
    # long edges 1.6 m: centres in [0.481, 1.119] → midpoint ± 0.25 (3 each); short edges 0.9 m: none
    assert len(near) == 3 and len(far) == 3 and len(res.locations) == 6
    by_x = {round(float(loc.ground[0]), 2): loc for loc in near}
    assert not by_x[0.25].safe and by_x[0.25].points_in_box > 100  # the box overlaps [−0.13, 0.63]
    assert not by_x[0.0].safe  # its box spans [−0.38, 0.38]: still touches the obstacle
    assert by_x[-0.25].safe and by_x[-0.25].points_in_box == 0
    for loc in near:  # heading toward the table (+Z) and the position on the floor below the edge
        assert loc.yaw == pytest.approx(0.0, abs=0.02)
        assert loc.position[1] == pytest.approx(CAM_H)
    assert all(loc.safe for loc in far)
    assert all(loc.yaw == pytest.approx(np.pi, abs=0.02) or loc.yaw == pytest.approx(-np.pi, abs=0.02) for loc in far)


def test_far_side_is_unobserved_when_hidden() -> None:
    xyz = rect_scene(obstacle=False)
    high = xyz.copy()
    high[:, 1] += 0.7  # the same room seen from 2.0 m
    res = detect_docking(high, DockingConfig(camera_height=2.0))
    far = [loc for loc in res.locations if loc.ground[1] > 2.9]
    # rays from 2.0 m to most of the box under the far edge cross the table top: free but flagged
    assert len(far) == 3 and all(loc.safe and loc.unobserved and loc.status == "unobserved" for loc in far)
    assert "hidden" in far[0].reason
    # from 1.3 m the camera sees under the table (below the near edge): the far side is observed
    low = detect_docking(xyz)
    assert all(loc.status == "safe" for loc in low.locations)


def test_round_table_circle() -> None:
    res = detect_docking(round_scene())
    s = res.structures[0]
    assert s.shape == "circular"
    assert s.radius == pytest.approx(0.65, abs=0.02)
    np.testing.assert_allclose(s.center, [0.0, 2.5], atol=0.02)
    assert len(res.locations) == int(2 * np.pi * s.radius / 0.25)
    for loc in res.locations:  # every heading points at the centre
        d = s.center - loc.ground
        assert np.arctan2(d[0], d[1]) == pytest.approx(loc.yaw, abs=1e-6)
        assert loc.safe  # the pedestal (r = 5 cm) lies beyond the 19 in box depth


def test_low_surfaces_and_small_regions_ignored() -> None:
    xyz = rect_scene()
    xyz_low = xyz.copy()
    top = np.isclose(CAM_H - xyz[:, 1], 0.75)
    xyz_low[top, 1] = CAM_H - 0.60  # a 60 cm coffee table: below τ = 28 in
    assert detect_docking(xyz_low).structures == []
    cfg = DockingConfig(min_points=int(top.sum()) + 1)  # η above the table's point count
    assert detect_docking(xyz, cfg).structures == []


def test_config_validation() -> None:
    with pytest.raises(ConfigError):
        DockingConfig(anchoring="nowhere").validate()
    with pytest.raises(ConfigError):
        DockingConfig(box_width=0).validate()
    with pytest.raises(ConfigError):
        DockingConfig(floor_margin=1.0).validate()


def test_match_locations_outcomes() -> None:
    truth = np.array([[0.0, 2.0], [0.25, 2.0], [0.5, 2.0], [0.0, 3.0]])
    truth_yaw = np.array([0.0, 0.0, 0.0, np.pi])
    truth_safe = np.array([True, True, False, False])
    det = np.array([[0.02, 2.01], [0.52, 2.0], [0.0, 3.05], [2.0, 2.0]])
    det_yaw = np.array([0.0, 0.05, -np.pi + 0.01, 0.0])
    det_safe = np.array([True, False, True, True])
    m = match_locations(truth, truth_yaw, truth_safe, det, det_yaw, det_safe)
    # TP (matched, safe); FN (no detection near 0.25); TN (blocked, said blocked); FP (blocked, said safe);
    # then the unmatched safe detection far away is an extra FP
    assert [x.outcome for x in m] == ["TP", "FN", "TN", "FP", "FP"]
    assert m[0].distance == pytest.approx(np.hypot(0.02, 0.01))
    assert m[4].truth_safe is None
    wrong_heading = match_locations(truth[:1], np.array([np.pi / 2]), truth_safe[:1], det[:1], det_yaw[:1],
                                    det_safe[:1])
    assert [x.outcome for x in wrong_heading] == ["FN", "FP"]


@pytest.mark.slow
def test_cli_docking_json_csv_png(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from sa_cli.cli import app

    np.savez(tmp_path / "table.npz", xyz=rect_scene().astype(np.float32))
    runner = CliRunner()
    res = runner.invoke(app, ["perceive", "docking", str(tmp_path / "table.npz"), "--out", str(tmp_path / "d.csv"),
                              "--png", str(tmp_path / "top.png"), "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout[res.stdout.index("{"):])["records"][0]
    assert data["structures"][0]["shape"] == "rectangular" and len(data["locations"]) == 6
    assert {loc["status"] for loc in data["locations"]} == {"safe", "blocked"}
    import pandas as pd

    table = pd.read_csv(tmp_path / "d.csv")
    assert len(table) == 6 and set(table.columns) >= {"x", "y", "z", "yaw_deg", "status", "structure_id"}
    assert (tmp_path / "top.png").read_bytes()[:4] == b"\x89PNG"
    from sa_cli.cli import main

    with pytest.raises(SystemExit) as exc:  # exists, no --force: one line, exit code 2
        main(["perceive", "docking", str(tmp_path / "table.npz"), "--out", str(tmp_path / "d.csv")])
    assert exc.value.code == 2
    other = runner.invoke(app, ["perceive", "docking", str(tmp_path / "table.npz"), "--camera-height", "1.6",
                                "--json"])
    assert other.exit_code == 0
    moved = json.loads(other.stdout[other.stdout.index("{"):])["records"][0]
    assert moved["structures"][0]["height"] == pytest.approx(1.05, abs=0.01)  # 1.6 − 0.55


def _truth(conf: str, view: int, locations: list[tuple[float, float, float, bool]], shape: str) -> dict:
    return {"scene": {"configuration": conf, "structure": {"shape": shape}}, "view": view,
            "locations": [{"ground": [x, z], "yaw": yaw, "safe": safe, "blocked_by": []}
                          for x, z, yaw, safe in locations]}


def test_score_docking_table_53_by_hand(tmp_path: Path) -> None:
    from sa_cli.cli import main
    from sa_cli.pipelines.perceive import score_docking

    gt = tmp_path / "gt"
    gt.mkdir()
    (gt / "scene_0000_v+00.json").write_text(json.dumps(_truth(
        "rect_table", 0, [(0.0, 2.0, 0.0, True), (0.25, 2.0, 0.0, False), (0.0, 3.0, np.pi, True)], "rectangular")))
    (gt / "scene_0001_v+45.json").write_text(json.dumps(_truth("round_table", 45, [(0.0, 2.0, 0.0, False)],
                                                               "circular")))
    det = {"clouds": [
        {"cloud": "scene_0000_v+00", "structures": [{"shape": "rectangular", "n_points": 9000}],
         "locations": [{"ground": [0.01, 2.0], "yaw": 0.0, "safe": True},      # TP
                       {"ground": [0.26, 2.01], "yaw": 0.0, "safe": True},     # FP (truly blocked)
                       {"ground": [1.5, 2.0], "yaw": 0.0, "safe": False}]},    # unmatched, blocked: not counted
        {"cloud": "scene_0001_v+45", "structures": [{"shape": "rectangular", "n_points": 5000}],
         "locations": [{"ground": [0.0, 2.05], "yaw": 0.1, "safe": False}]},   # TN
    ]}
    (tmp_path / "det.json").write_text(json.dumps(det))
    score = score_docking(gt, tmp_path / "det.json")
    t = score.table.set_index(["configuration", "view"])
    assert t.loc[("rect_table", "0"), ["TP", "FP", "TN", "FN"]].tolist() == [1, 1, 0, 1]  # far side missed: FN
    assert t.loc[("round_table", "45"), ["TP", "FP", "TN", "FN"]].tolist() == [0, 0, 1, 0]
    assert t.loc[("all", "all"), "accuracy"] == pytest.approx(2 / 4)
    assert score.shape_accuracy == pytest.approx(0.5)
    with pytest.raises(SystemExit) as exc:  # a requested check that fails: exit 1
        main(["perceive", "score", str(gt), str(tmp_path / "det.json"), "--min-accuracy", "0.9"])
    assert exc.value.code == 1
    (tmp_path / "none.json").write_text(json.dumps({"clouds": [{"cloud": "other", "locations": [],
                                                                 "structures": []}]}))
    with pytest.raises(SystemExit) as exc:  # nothing matches: bad input, exit 2
        main(["perceive", "score", str(gt), str(tmp_path / "none.json")])
    assert exc.value.code == 2


def test_tilted_camera_pose_from_stored_transform(tmp_path: Path) -> None:
    """A cloud in a camera frame pitched 30° down, with its pose stored: same result as the level frame."""
    from sa_cli.pipelines.perceive import dock_clouds

    level = rect_scene()
    world_from_level = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, CAM_H], [0, 0, 0, 1.0]])
    a = np.radians(30)
    pitch = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])  # about X
    tilted = level @ pitch  # coordinates in the pitched frame: p_t = pitchᵀ p_level
    world_from_tilted = world_from_level.copy()
    world_from_tilted[:3, :3] = world_from_level[:3, :3] @ pitch
    np.savez(tmp_path / "tilted.npz", xyz=tilted, world_from_camera=world_from_tilted)
    np.savez(tmp_path / "level.npz", xyz=level)
    recs, failures, _ = dock_clouds([tmp_path / "level.npz", tmp_path / "tilted.npz"], DockingConfig())
    assert not failures
    lev, til = recs
    np.testing.assert_allclose(til["up_axis"], pitch.T @ [0, -1, 0], atol=1e-6)
    assert til["camera_height"] == pytest.approx(CAM_H)
    assert [s["shape"] for s in til["structures"]] == ["rectangular"]
    assert til["structures"][0]["height"] == pytest.approx(lev["structures"][0]["height"], abs=0.003)
    assert sorted(loc["status"] for loc in til["locations"]) == sorted(loc["status"] for loc in lev["locations"])
    ignored, _, _ = dock_clouds([tmp_path / "tilted.npz"], DockingConfig(), use_transform=False)
    assert ignored[0]["structures"] == []  # with the level defaults the pitched table is not horizontal


def test_unobserved_locations_are_left_out_of_the_score_by_default() -> None:
    # A blocked far side the camera cannot see, detected as "unobserved" (counted free), plus an unmatched
    # unobserved detection and an observed TP.
    truth = np.array([[0.0, 2.0], [0.0, 3.0]])
    truth_yaw = np.array([0.0, np.pi])
    truth_safe = np.array([True, False])
    det = np.array([[0.0, 2.02], [0.0, 3.02], [2.0, 3.0]])
    det_yaw = np.array([0.0, np.pi, np.pi])
    det_safe = np.array([True, True, True])
    unobserved = np.array([False, True, True])
    source = match_locations(truth, truth_yaw, truth_safe, det, det_yaw, det_safe, det_unobserved=unobserved)
    assert [x.outcome for x in source] == ["TP", "excluded", "excluded"]
    strict = match_locations(truth, truth_yaw, truth_safe, det, det_yaw, det_safe, det_unobserved=unobserved,
                             exclude_unobserved=False)
    assert [x.outcome for x in strict] == ["TP", "FP", "FP"]


def test_score_docking_excludes_unobserved_by_hand(tmp_path: Path) -> None:
    from sa_cli.pipelines.perceive import score_docking

    gt = tmp_path / "gt"
    gt.mkdir()
    (gt / "scene_0000_v+00.json").write_text(json.dumps(_truth(
        "rect_table", 0, [(0.0, 2.0, 0.0, True), (0.0, 3.0, np.pi, False), (0.5, 2.0, 0.0, False)], "rectangular")))
    det = {"clouds": [{"cloud": "scene_0000_v+00", "structures": [{"shape": "rectangular", "n_points": 9000}],
                       "locations": [
                           {"ground": [0.0, 2.0], "yaw": 0.0, "safe": True, "unobserved": False},       # TP
                           {"ground": [0.0, 3.0], "yaw": np.pi, "safe": True, "unobserved": True},      # far side
                           {"ground": [0.5, 2.0], "yaw": 0.0, "safe": False, "unobserved": False}]}]}  # TN
    (tmp_path / "det.json").write_text(json.dumps(det))
    row = score_docking(gt, tmp_path / "det.json").table.set_index(["configuration", "view"]).loc[("all", "all")]
    assert row[["TP", "FP", "TN", "FN", "excluded"]].tolist() == [1, 0, 1, 0, 1]
    assert row["accuracy"] == pytest.approx(2 / 2)
    strict = score_docking(gt, tmp_path / "det.json", exclude_unobserved=False).table
    srow = strict.set_index(["configuration", "view"]).loc[("all", "all")]
    assert srow[["TP", "FP", "TN", "FN", "excluded"]].tolist() == [1, 1, 1, 0, 0]
    assert srow["accuracy"] == pytest.approx(2 / 3)


def test_far_side_hidden_by_a_panel_is_unobserved_with_the_range_test() -> None:
    # A panel under the table (floor to 0.70 m, across its width, 0.45 m in from the near edge) hides the
    # space under the far edge from a camera 1.3 m up; the table top alone does not.
    gx, hs = np.meshgrid(np.arange(-0.8, 0.8 + 1e-9, 0.01), np.arange(0.0, 0.70, 0.01))
    panel = _level(gx.ravel(), np.full(gx.size, 2.45), hs.ravel())
    xyz = np.vstack([rect_scene(obstacle=False), panel])
    far = [loc for loc in detect_docking(xyz).locations if loc.ground[1] > 2.9]
    assert len(far) == 3 and all(loc.safe and loc.status == "unobserved" for loc in far)
    old = [loc for loc in detect_docking(xyz, DockingConfig(visibility="surfaces")).locations if loc.ground[1] > 2.9]
    assert len(old) == 3 and all(loc.status == "safe" for loc in old)  # the table-top-only test misses the panel
