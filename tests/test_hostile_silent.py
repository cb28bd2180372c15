"""Hostile input, silently wrong results: what used to read as a smaller or garbled result with
exit 0 is now an error (or a reported problem) that names what is wrong."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
from hostile_util import assert_file_error, sa

from sa_cli.replay import write_trials
from sa_cli.replay.clouds import read_cloud
from sa_cli.replay.examples import example_trial

SEED = 16
XYZ = np.random.default_rng(SEED).uniform(-1.0, 1.0, (40, 3)).astype(np.float32)


def _pcd_head(n: int, size: int = 4, data: str = "binary", width: int | None = None, height: int = 1,
              points: int | None = None) -> bytes:
    return (f"VERSION 0.7\nFIELDS x y z\nSIZE {size} {size} {size}\nTYPE F F F\nCOUNT 1 1 1\n"
            f"WIDTH {n if width is None else width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\n"
            f"POINTS {n if points is None else points}\nDATA {data}\n").encode()


def _descriptors(capsys: pytest.CaptureFixture[str], path: Path) -> tuple[int, str, str]:
    return sa(capsys, "perceive", "descriptors", path, "--descriptor", "rsd", "--radius", "0.05", "--json")


def test_binary_pcd_cut_in_half_is_an_error(tmp_path: Path, capsys) -> None:
    whole = _pcd_head(40) + XYZ.tobytes()
    good = tmp_path / "whole.pcd"
    good.write_bytes(whole)
    np.testing.assert_array_equal(read_cloud(good, units="m").xyz, XYZ.astype(np.float64))
    half = tmp_path / "half.pcd"
    half.write_bytes(whole[: len(_pcd_head(40)) + XYZ.nbytes // 2])
    code, _, err = _descriptors(capsys, half)
    assert_file_error(code, err, half, "truncated", "20 of the 40 points")


@pytest.mark.parametrize("case", ["points", "width", "height", "extra binary points", "extra ascii rows",
                                  "missing ascii rows"])
def test_headers_contradicting_the_data_are_errors(case: str, tmp_path: Path, capsys) -> None:
    ascii_rows = "\n".join(" ".join(f"{v:.5f}" for v in r) for r in XYZ).encode() + b"\n"
    data = {
        "points": _pcd_head(40, points=30) + XYZ.tobytes(),
        "width": _pcd_head(40, width=39) + XYZ.tobytes(),
        "height": _pcd_head(40, width=40, height=2) + XYZ.tobytes(),
        "extra binary points": _pcd_head(30) + XYZ.tobytes(),
        "extra ascii rows": _pcd_head(30, data="ascii") + ascii_rows,
        "missing ascii rows": _pcd_head(50, data="ascii") + ascii_rows,
    }[case]
    path = tmp_path / "c.pcd"
    path.write_bytes(data)
    code, _, err = _descriptors(capsys, path)
    words = {"points": "contradicts", "width": "contradicts", "height": "contradicts",
             "extra binary points": "holds 40 points", "extra ascii rows": "40 rows",
             "missing ascii rows": "truncated"}[case]
    assert_file_error(code, err, path, words)


def test_size_8_over_float32_data_is_an_error(tmp_path: Path, capsys) -> None:
    mm = (XYZ * 1000).astype(np.float32)  # millimetres: the misread used to be "scaled from millimetres"
    bad = tmp_path / "size8.pcd"
    bad.write_bytes(_pcd_head(20, size=8) + mm.tobytes())  # 40 float32 points = 20 "float64" points by size
    code, _, err = _descriptors(capsys, bad)
    assert_file_error(code, err, bad, "SIZE 8", "float32")
    real = tmp_path / "real8.pcd"  # genuine float64 data with SIZE 8 reads exactly
    xyz64 = np.random.default_rng(SEED + 1).uniform(-1.0, 1.0, (40, 3))
    real.write_bytes(_pcd_head(40, size=8) + xyz64.tobytes())
    np.testing.assert_array_equal(read_cloud(real, units="m").xyz, xyz64)


def _ros1_with_tf(path: Path) -> Path:
    """A ROS1 bag of a trial plus a /tf topic of 90 transforms (as a real robot bag has)."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    T = store.types
    writer = Writer(path)
    writer.set_compression(Writer.CompressionFormat.LZ4)
    with writer:
        tf = writer.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=store)
        pose = writer.add_connection("/pose", "geometry_msgs/msg/PoseStamped", typestore=store)
        for k in range(90):
            t = 1_000_000_000 + k * 100_000_000
            stamp = T["builtin_interfaces/msg/Time"](sec=1 + k // 10, nanosec=(k % 10) * 100_000_000)
            header = T["std_msgs/msg/Header"](seq=k, stamp=stamp, frame_id="base")
            tr = T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=0.1 * k, y=0.0, z=0.0),
                rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0))
            ts = T["geometry_msgs/msg/TransformStamped"](header=header, child_frame_id="tool", transform=tr)
            writer.write(tf, t, store.serialize_ros1(T["tf2_msgs/msg/TFMessage"](transforms=[ts]),
                                                     "tf2_msgs/msg/TFMessage"))
            p = T["geometry_msgs/msg/PoseStamped"](header=header, pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0), orientation=tr.rotation))
            writer.write(pose, t, store.serialize_ros1(p, "geometry_msgs/msg/PoseStamped"))
    return path


def _index_conn_fields(raw: bytes) -> list[int]:
    """Offsets of the `conn` value in every index-data record header (op = 0x04) of a ROS1 bag."""
    out, pos = [], 0
    while (pos := raw.find(b"op=\x04", pos + 1)) > 0:
        start = raw.rfind(b"\x09\x00\x00\x00conn=", max(0, pos - 60), pos + 60)
        after = raw.find(b"\x09\x00\x00\x00conn=", pos, pos + 60)
        at = after if after > 0 else start
        if at > 0:
            out.append(at + 9)
    return sorted(set(out))


def _topics(info: dict) -> dict[str, dict]:
    rec = info["records"][0] if "records" in info else info
    return {t["topic"]: t for t in rec["topics"]}, rec["problems"]


def test_a_bit_flip_in_a_ros1_index_is_reported_not_silent(tmp_path: Path, capsys) -> None:
    good = _ros1_with_tf(tmp_path / "good.bag")
    code, out, err = sa(capsys, "log", "info", good, "--json", "--no-cache")
    assert code == 0, err
    topics, problems = _topics(json.loads(out))
    assert topics["/tf"]["count"] == 90 and problems == []
    raw = good.read_bytes()
    fields = _index_conn_fields(raw)
    assert fields, "no index-data record found"
    # which connection id does /tf have? the first connection written: 0
    tf_field = next(at for at in fields if struct.unpack_from("<I", raw, at)[0] == 0)
    flipped = bytearray(raw)
    flipped[tf_field + 2] ^= 0x10  # one bit: the index now files /tf's messages under connection 1,048,576
    bad = tmp_path / "flipped.bag"
    bad.write_bytes(bytes(flipped))
    code, out, err = sa(capsys, "log", "info", bad, "--json", "--no-cache")
    assert code in (0, 2) and "Traceback" not in err, err
    if code == 0:
        topics, problems = _topics(json.loads(out))
        assert problems, "a damaged index must not read as a clean recording"
        assert any("/tf" in p for p in problems), problems
        assert topics["/tf"]["declared"] == 90
    else:
        assert_file_error(code, err, bad)


def test_a_lost_ros1_index_record_is_reported_not_silent(tmp_path: Path, capsys) -> None:
    good = _ros1_with_tf(tmp_path / "good.bag")
    raw = bytearray(good.read_bytes())
    at = raw.find(b"op=\x04")  # the first index-data record after the chunk: its op no longer says so
    raw[at + 3] = 0x09
    bad = tmp_path / "lost.bag"
    bad.write_bytes(bytes(raw))
    code, out, err = sa(capsys, "log", "info", bad, "--json", "--no-cache")
    assert code in (0, 2) and "Traceback" not in err, err
    if code == 0:
        topics, problems = _topics(json.loads(out))
        assert problems, "an index that lost a record must not read as a clean recording"
        assert topics["/tf"]["declared"] == 90 and topics["/tf"]["count"] < 90
    else:
        assert_file_error(code, err, bad)


NAN_DESIGN_GOAL = """
[tasks.task2]
start = { position = [0.0, -0.30, 0.38], rpy_deg = [90.0, 0.0, 0.0] }
goals = [
  { name = "bottle", position = [nan, -0.50, 0.15], rpy_deg = [90.0, 0.0, 35.0] },
  { name = "box", position = [0.0, -0.62, 0.10], rpy_deg = [150.0, 0.0, 0.0] },
]
"""


@pytest.mark.parametrize("case", ["goal position nan", "trait inf", "user value nan", "kappa nan"])
def test_non_finite_design_values_are_errors(case: str, tmp_path: Path, capsys) -> None:
    text, key = {
        "goal position nan": (NAN_DESIGN_GOAL, "tasks.task2.goals[0].position"),
        "trait inf": ('[traits.uninjured.snp]\nnoise_deg = ["uniform", 10.0, inf]\n', "traits.uninjured.snp"),
        "user value nan": ("[user]\nmax_trial_s = nan\n", "user.max_trial_s"),
        "kappa nan": ("[inference.rbii]\nkappa = nan\n", "kappa"),
    }[case]
    design = tmp_path / "d.toml"
    design.write_text(text)
    code, _, err = sa(capsys, "simulate", "study", tmp_path / "out", "--design", design)
    assert_file_error(code, err, design, key, "finite")
    assert not (tmp_path / "out").exists()


def test_non_finite_camera_height_is_an_error(tmp_path: Path, capsys) -> None:
    cloud = tmp_path / "c.pcd"
    cloud.write_bytes(_pcd_head(40) + XYZ.tobytes())
    for value in ("nan", "inf", "-inf"):
        code, _, err = sa(capsys, "perceive", "docking", cloud, "--camera-height", value)
        assert code == 2 and "finite" in err and "Traceback" not in err, err


@pytest.mark.parametrize("args", [["log", "export", "--rate", "inf"], ["log", "export", "--command-timeout", "inf"],
                                  ["log", "export", "--rate", "nan"]])
def test_non_finite_rates_and_timeouts_are_errors(args: list[str], tmp_path: Path, capsys) -> None:
    log = tmp_path / "a.mcap"
    write_trials(log, [example_trial(10, seed=1, trial_id="A")])
    code, _, err = sa(capsys, *args[:2], log, *args[2:], "--out", tmp_path / "x.parquet", "--no-cache")
    assert code == 2 and "Traceback" not in err and len([ln for ln in err.splitlines() if ln.strip()]) == 1, err


@pytest.mark.parametrize("option", [["--radius", "inf"], ["--normal-radius", "nan"], ["--plane-radius", "inf"]])
def test_non_finite_descriptor_scales_are_errors(option: list[str], tmp_path: Path, capsys) -> None:
    cloud = tmp_path / "c.pcd"
    cloud.write_bytes(_pcd_head(40) + XYZ.tobytes())
    code, _, err = sa(capsys, "perceive", "descriptors", cloud, "--descriptor", "rsd", *option)
    assert code == 2 and "finite" in err and "Traceback" not in err, err


def test_non_finite_cloud_time_is_an_error(tmp_path: Path, capsys) -> None:
    log = tmp_path / "a.mcap"
    write_trials(log, [example_trial(10, seed=1, trial_id="A")])
    code, _, err = sa(capsys, "perceive", "descriptors", f"{log}#/sa/cloud", "--descriptor", "rsd", "--time", "nan")
    assert code == 2 and "Traceback" not in err, err
