"""Clouds: container, units, voxel grid, normals, and the PCD / PLY / NPZ / PointCloud2 readers."""

from __future__ import annotations

import struct
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from sa_cli.algorithms.perception.cloud import (
    detect_units,
    estimate_normals,
    make_cloud,
    plane_basis,
    unpack_rgb,
    voxel_downsample,
)
from sa_cli.errors import CloudError
from sa_cli.replay.clouds import pointcloud2_to_cloud, read_cloud

# ------------------------------------------------------------------ container


def test_make_cloud_drops_nans_and_keeps_organized_shape() -> None:
    xyz = np.arange(2 * 3 * 3, dtype=float).reshape(2, 3, 3) / 10
    xyz[0, 1] = np.nan
    xyz[1, 2, 2] = np.inf
    label = np.array([[1, 2, 3], [4, 5, 6]])
    c = make_cloud(xyz, label=label)
    assert c.shape == (2, 3) and c.organized
    assert c.n_source == 6 and c.nan_dropped == 2 and len(c) == 4
    assert c.original_index.tolist() == [0, 2, 3, 4]
    assert c.label.tolist() == [1, 3, 4, 5]
    grid = c.grid(c.label.astype(float))
    assert np.isnan(grid[0, 1]) and grid[1, 1] == 5


def test_millimetres_detected_and_scaled() -> None:
    rng = np.random.default_rng(0)
    xyz_m = rng.uniform(-1, 1, (100, 3)) + [0, 0, 2]
    assert detect_units(xyz_m) == "m"
    c = make_cloud(xyz_m * 1000.0)
    assert c.scale_applied == 0.001
    np.testing.assert_allclose(c.xyz, xyz_m)
    raw = make_cloud(xyz_m * 1000.0, units="m")
    assert raw.scale_applied == 1.0


def test_unpack_rgb_float_and_uint() -> None:
    packed = np.array([0x00FF8001, 0x00010203], dtype=np.uint32)
    np.testing.assert_array_equal(unpack_rgb(packed), [[255, 128, 1], [1, 2, 3]])
    np.testing.assert_array_equal(unpack_rgb(packed.view(np.float32)), [[255, 128, 1], [1, 2, 3]])


def test_voxel_downsample_matches_naive_loop() -> None:
    rng = np.random.default_rng(1)
    xyz = rng.uniform(0, 0.1, (500, 3))
    centres, inverse = voxel_downsample(xyz, 0.03)
    buckets: dict[tuple[int, int, int], list[int]] = {}
    for i, p in enumerate(xyz):
        buckets.setdefault(tuple(np.floor(p / 0.03).astype(int)), []).append(i)
    assert len(centres) == len(buckets)
    for members in buckets.values():
        v = inverse[members[0]]
        assert np.all(inverse[members] == v)
        np.testing.assert_allclose(centres[v], xyz[members].mean(axis=0))


def test_normals_plane_and_sphere() -> None:
    rng = np.random.default_rng(2)
    plane = np.column_stack([rng.uniform(-1, 1, (400, 2)), np.zeros(400)])
    # one estimator (PCL's NormalEstimation, surface.estimate_normals): the radius is a keyword
    n, curv = estimate_normals(plane, radius=0.3, viewpoint=(0, 0, 5.0))
    np.testing.assert_allclose(n, np.tile([0, 0, 1.0], (400, 1)), atol=1e-9)
    assert np.nanmax(curv) < 1e-12
    d = rng.normal(size=(2000, 3))
    sphere = d / np.linalg.norm(d, axis=1, keepdims=True)
    n, _ = estimate_normals(sphere, radius=0.25, viewpoint=(0, 0, 0))
    cos = np.abs(np.einsum("ij,ij->i", n, sphere))
    assert np.nanmin(cos) > 0.98
    assert np.all(np.einsum("ij,ij->i", n, sphere) < 0)  # flipped toward the centre viewpoint


def test_plane_basis_right_handed() -> None:
    b = plane_basis(np.array([0.0, -1.0, 0.0]))
    np.testing.assert_allclose(b[0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(b[1], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(np.cross(b[0], b[1]), b[2], atol=1e-12)


# ------------------------------------------------------------------ readers


def _pcd_ascii(path: Path, xyz: np.ndarray, label: np.ndarray, width: int, height: int) -> None:
    lines = ["# .PCD v0.7", "VERSION 0.7", "FIELDS x y z label", "SIZE 4 4 4 4", "TYPE F F F U", "COUNT 1 1 1 1",
             f"WIDTH {width}", f"HEIGHT {height}", "VIEWPOINT 0 0 0 1 0 0 0", f"POINTS {len(xyz)}", "DATA ascii"]
    for p, lab in zip(xyz, label, strict=True):
        lines.append(" ".join("nan" if np.isnan(v) else f"{v:.6f}" for v in p) + f" {lab}")
    path.write_text("\n".join(lines) + "\n")


def test_pcd_ascii_written_by_hand(tmp_path: Path) -> None:
    xyz = np.array([[0.1, 0.2, 1.0], [np.nan, np.nan, np.nan], [0.3, -0.1, 1.5], [0.0, 0.0, 2.0]])
    _pcd_ascii(tmp_path / "a.pcd", xyz, np.array([1, 0, 20, 31]), width=2, height=2)
    c = read_cloud(tmp_path / "a.pcd")
    assert c.shape == (2, 2) and c.nan_dropped == 1 and len(c) == 3
    np.testing.assert_allclose(c.xyz, xyz[[0, 2, 3]], atol=1e-6)
    assert c.label.tolist() == [1, 20, 31]


@pytest.mark.parametrize("encoding", ["ascii", "binary", "binary_compressed"])
def test_pcd_encodings_round_trip_with_extra_fields(tmp_path: Path, encoding: str) -> None:
    import pypcd4

    rng = np.random.default_rng(3)
    xyz = rng.uniform(-1, 1, (50, 3)).astype(np.float32)
    label = rng.integers(0, 60, 50).astype(np.uint32)
    intensity = rng.uniform(0, 1, 50).astype(np.float32)
    pc = pypcd4.PointCloud.from_points(
        [xyz[:, 0], xyz[:, 1], xyz[:, 2], label, intensity], ("x", "y", "z", "label", "intensity"),
        (np.float32, np.float32, np.float32, np.uint32, np.float32),
    )
    path = tmp_path / f"c_{encoding}.pcd"
    pc.save(path, encoding=pypcd4.Encoding(encoding))
    c = read_cloud(path)
    np.testing.assert_allclose(c.xyz, xyz, atol=1e-6)
    assert c.label.tolist() == label.tolist()
    np.testing.assert_allclose(c.fields["intensity"], intensity, atol=1e-6)


def test_ply_ascii_and_binary(tmp_path: Path) -> None:
    xyz = np.array([[0.0, 0.1, 1.0], [0.5, -0.2, 1.2], [1.0, 1.0, 2.0]])
    head = ["ply", "format {fmt} 1.0", "element vertex 3", "property float x", "property float y",
            "property float z", "property uchar red", "property uchar green", "property uchar blue",
            "element face 0", "property list uchar int vertex_indices", "end_header"]
    rgb = [(255, 0, 0), (0, 255, 0), (0, 0, 255)]
    txt = "\n".join(head).format(fmt="ascii") + "\n" + "\n".join(
        f"{p[0]} {p[1]} {p[2]} {r} {g} {b}" for p, (r, g, b) in zip(xyz, rgb, strict=True)) + "\n"
    (tmp_path / "a.ply").write_text(txt)
    body = b"".join(struct.pack("<fffBBB", *p, *c) for p, c in zip(xyz, rgb, strict=True))
    (tmp_path / "b.ply").write_bytes(("\n".join(head).format(fmt="binary_little_endian") + "\n").encode() + body)
    for name in ("a.ply", "b.ply"):
        c = read_cloud(tmp_path / name)
        np.testing.assert_allclose(c.xyz, xyz, atol=1e-6)
        np.testing.assert_array_equal(c.rgb, rgb)
    (tmp_path / "c.ply").write_bytes(("\n".join(head).format(fmt="binary_little_endian") + "\n").encode() + body[:20])
    with pytest.raises(CloudError, match="truncated"):
        read_cloud(tmp_path / "c.ply")


def test_npz_organized_with_labels(tmp_path: Path) -> None:
    xyz = np.full((4, 5, 3), np.nan, dtype=np.float32)
    xyz[1:3, 1:4] = [0.1, 0.2, 1.0]
    label = np.arange(20).reshape(4, 5)
    np.savez(tmp_path / "c.npz", xyz=xyz, label=label)
    c = read_cloud(tmp_path / "c.npz")
    assert c.shape == (4, 5) and len(c) == 6 and c.nan_dropped == 14
    assert c.label.tolist() == [6, 7, 8, 11, 12, 13]
    np.savez(tmp_path / "bad.npz", points=xyz)
    with pytest.raises(CloudError, match="no 'xyz'"):
        read_cloud(tmp_path / "bad.npz")


def test_reader_errors(tmp_path: Path) -> None:
    with pytest.raises(CloudError, match="not found"):
        read_cloud(tmp_path / "missing.pcd")
    (tmp_path / "x.txt").write_text("1 2 3\n")
    with pytest.raises(CloudError, match="unknown cloud format"):
        read_cloud(tmp_path / "x.txt")
    (tmp_path / "bad.pcd").write_text("not a pcd\n")
    with pytest.raises(CloudError, match="cannot read PCD"):
        read_cloud(tmp_path / "bad.pcd")
    nan = np.full((3, 3), np.nan)
    np.savez(tmp_path / "nan.npz", xyz=nan)
    with pytest.raises(CloudError, match="no finite points"):
        read_cloud(tmp_path / "nan.npz")


def _pointcloud2_fields(xyz: np.ndarray, label: np.ndarray) -> tuple[list[SimpleNamespace], bytes]:
    rec = np.zeros(len(xyz), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("pad", "<f4"), ("label", "<u4")])
    rec["x"], rec["y"], rec["z"], rec["label"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], label
    fields = [SimpleNamespace(name=n, offset=o, datatype=d, count=1)
              for n, o, d in (("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("label", 16, 6))]
    return fields, rec.tobytes()


def test_pointcloud2_decode_organized() -> None:
    xyz = np.array([[0, 0, 1], [np.nan, 0, 0], [1, 1, 2], [0.5, 0.5, 1]], dtype=np.float32)
    fields, data = _pointcloud2_fields(xyz, np.array([1, 2, 3, 4]))
    msg = SimpleNamespace(height=2, width=2, fields=fields, is_bigendian=False, point_step=20, row_step=40,
                          data=np.frombuffer(data, np.uint8), header=SimpleNamespace(frame_id="camera"))
    c = pointcloud2_to_cloud(msg)
    assert c.shape == (2, 2) and c.nan_dropped == 1 and c.frame_id == "camera"
    assert c.label.tolist() == [1, 3, 4]
    np.testing.assert_allclose(c.xyz, xyz[[0, 2, 3]])
    short = SimpleNamespace(**{**msg.__dict__, "data": np.frombuffer(data[:50], np.uint8)})
    with pytest.raises(CloudError, match="bytes"):
        pointcloud2_to_cloud(short)


def _write_cloud_mcap(path: Path, clouds: list[np.ndarray]) -> None:
    from mcap.writer import Writer

    from sa_cli.replay.msgs import msgdef, typestore

    store = typestore(2)
    t = store.types
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("sensor_msgs/msg/PointCloud2", "ros2msg",
                                msgdef("sensor_msgs/msg/PointCloud2").encode())
        cid = w.register_channel("/sa/cloud", "cdr", sid)
        for k, xyz in enumerate(clouds):
            fields, data = _pointcloud2_fields(xyz, np.full(len(xyz), k + 1))
            pf = [t["sensor_msgs/msg/PointField"](name=f.name, offset=f.offset, datatype=f.datatype, count=1)
                  for f in fields]
            ns = 1_000_000_000 + k * 500_000_000
            stamp = t["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
            header = t["std_msgs/msg/Header"](stamp=stamp, frame_id="camera")
            msg = t["sensor_msgs/msg/PointCloud2"](header=header, height=1, width=len(xyz), fields=pf,
                                                   is_bigendian=False, point_step=20, row_step=20 * len(xyz),
                                                   data=np.frombuffer(data, np.uint8), is_dense=True)
            w.add_message(cid, log_time=ns, data=bytes(store.serialize_cdr(msg, "sensor_msgs/msg/PointCloud2")),
                          publish_time=ns)
        w.finish()


def test_pointcloud2_from_recording_by_index_and_time(tmp_path: Path) -> None:
    a = np.array([[0, 0, 1], [0, 1, 1], [1, 0, 1]], dtype=np.float32)
    b = a + 1
    path = tmp_path / "rec.mcap"
    _write_cloud_mcap(path, [a, b, b + 1])
    c0 = read_cloud(path, topic="/sa/cloud", index=0)
    np.testing.assert_allclose(c0.xyz, a)
    c1 = read_cloud(path, topic="/sa/cloud", index=1)
    assert c1.label.tolist() == [2, 2, 2] and c1.source.endswith("@1")
    ct = read_cloud(path, topic="/sa/cloud", time=0.6)  # messages at 0, 0.5, 1.0 s
    assert ct.label.tolist() == [2, 2, 2]
    with pytest.raises(CloudError, match="out of range"):
        read_cloud(path, topic="/sa/cloud", index=5)
    with pytest.raises(CloudError, match="no messages"):
        read_cloud(path, topic="/other", index=0)


# ------------------------------------------------------------------ real clouds (external)


@pytest.mark.external
def test_real_pcd_clouds(external: Path) -> None:
    pcl = external / "pcl"
    c = read_cloud(pcl / "pcldata_segmentation_mOSD_test_test0.pcd")  # binary_compressed, organized, labelled
    assert c.n_source == 307200 and c.shape == (480, 640)
    assert c.nan_dropped == 118002 and len(c) == 189198
    assert set(np.unique(c.label).tolist()) == {1, 20, 30}
    assert c.rgb is not None
    mm = read_cloud(pcl / "pcldata_tutorials_region_growing_tutorial.pcd")  # millimetres
    assert mm.scale_applied == 0.001 and np.median(np.linalg.norm(mm.xyz, axis=1)) < 20
    bun = read_cloud(pcl / "pcl_test_bun0.pcd")  # ascii with normals kept
    assert len(bun) == 397 and {"normal_x", "normal_y", "normal_z", "curvature"} <= set(bun.fields)


def test_cli_segment_from_recording(tmp_path: Path) -> None:
    """`sa perceive segment LOG --topic /sa/cloud --index 1` reads the second PointCloud2 message."""
    import json

    from typer.testing import CliRunner

    from sa_cli.cli import app

    rng = np.random.default_rng(7)
    table = np.column_stack([rng.uniform(-0.4, 0.4, 6000), np.full(6000, 0.5), rng.uniform(0.6, 1.2, 6000)])
    table = table[~((np.abs(table[:, 0]) <= 0.05) & (np.abs(table[:, 2] - 0.9) <= 0.05))]  # hidden by the box
    box = np.column_stack([rng.uniform(-0.05, 0.05, 800), np.full(800, 0.38), rng.uniform(0.85, 0.95, 800)])
    scene = np.vstack([table, box]).astype(np.float32)
    path = tmp_path / "rec.mcap"
    _write_cloud_mcap(path, [scene[:100], scene])
    args = ["perceive", "segment", str(path), "--topic", "/sa/cloud", "--index", "1", "--json"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout[res.stdout.index("{"):])["records"][0]
    assert data["n_points"] == len(scene) and data["source"].endswith("#/sa/cloud@1")
    assert data["n_table"] == len(table) and data["n_clusters"] == 1 and data["clusters"][0]["n_points"] == 800
    assert sorted(data["clusters"][0]["indices"]) == list(range(len(table), len(scene)))
