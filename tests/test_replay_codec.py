"""The vectorized CDR / ROS1 codec against rosbags' serializer and deserializer, byte for byte."""

from __future__ import annotations

import numpy as np
import pytest

from sa_cli.replay import codec
from sa_cli.replay.msgs import SA_TOPICS, msgdef, typestore


def _messages(rv: int, vary: bool = True) -> dict[str, list]:
    """Messages of every schema type; `vary` makes strings and sequence lengths differ between messages."""
    ts = typestore(rv)
    T = ts.types
    rng = np.random.default_rng(1)

    def hdr(i: int):
        kw = {"seq": i} if rv == 1 else {}
        return T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=i, nanosec=7 * i),
            frame_id="base" if i % 3 or not vary else "b",
            **kw,
        )

    def pose(i: int):
        return T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=float(rng.normal()), y=1.0, z=2.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.5, w=float(i)),
        )

    return {
        "geometry_msgs/msg/PoseStamped": [
            T["geometry_msgs/msg/PoseStamped"](header=hdr(i), pose=pose(i)) for i in range(40)
        ],
        "sensor_msgs/msg/JointState": [
            T["sensor_msgs/msg/JointState"](
                header=hdr(i),
                name=["a", "bb", "c"],
                position=rng.normal(size=i % 3 if vary else 2),
                velocity=np.array([1.0]),
                effort=np.array([]),
            )
            for i in range(40)
        ],
        "sa_msgs/msg/ControlMode": [
            T["sa_msgs/msg/ControlMode"](header=hdr(i), index=i, name="x" * (i % 4 if vary else 2), n_modes=3)
            for i in range(40)
        ],
        "sa_msgs/msg/Assistance": [
            T["sa_msgs/msg/Assistance"](
                header=hdr(i), alpha=0.5, confidence=float("nan"), predicted_goal=-2, belief=rng.random(3)
            )
            for i in range(40)
        ],
        "sensor_msgs/msg/Joy": [
            T["sensor_msgs/msg/Joy"](
                header=hdr(i), axes=rng.random(3).astype(np.float32), buttons=np.array([1, 0], dtype=np.int32)
            )
            for i in range(40)
        ],
        "sa_msgs/msg/TrialInfo": [
            T["sa_msgs/msg/TrialInfo"](
                header=hdr(i),
                schema_version=1,
                trial_id="t",
                study="s",
                subject="S1",
                group="uninjured",
                interface="snp",
                task="t1",
                trial=3,
                stage="shared",
                assistance="none",
                change_of_intent=bool(i % 2),
                goal_names=["g1", "g22"],
                initial_goal="g1",
                mode_names=["a", "b"],
            )
            for i in range(3)
        ],
        "sa_msgs/msg/GoalSet": [
            T["sa_msgs/msg/GoalSet"](header=hdr(i), names=["a", "b"], poses=[pose(i), pose(i)]) for i in range(4)
        ],
    }


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) and a.dtype != object:
        return np.array_equal(a, np.asarray(b), equal_nan=True)
    return len(a) == len(b) and all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("vary", [True, False], ids=["varying-layout", "fixed-layout"])
@pytest.mark.parametrize("rv", [1, 2])
def test_decode_and_encode_match_rosbags_byte_for_byte(rv: int, vary: bool) -> None:
    store = typestore(rv)
    ser = store.serialize_ros1 if rv == 1 else store.serialize_cdr
    for mt, objs in _messages(rv, vary).items():
        payloads = [bytes(ser(o, mt)) for o in objs]
        raw = b"".join(payloads)
        lens = np.array([len(p) for p in payloads])
        starts = np.cumsum(lens) - lens
        ops = codec.compile_plan(store, mt)
        ref = codec.flatten_objects(objs, ops)
        cols = codec.decode_columns(ops, raw, starts, lens, ros1=rv == 1)
        assert set(cols) == set(ref), mt
        for k in ref:
            assert _same(ref[k], cols[k]), (mt, k)
        if mt == "sa_msgs/msg/GoalSet":
            with pytest.raises(codec.Unsupported):
                codec.encode_columns(ops, ref, len(objs), ros1=rv == 1)
            continue
        buf, st = codec.encode_columns(ops, ref, len(objs), ros1=rv == 1)
        assert buf == raw, mt
        assert np.array_equal(np.diff(st), lens)
        general, _ = codec.encode_columns_general(ops, ref, len(objs), ros1=rv == 1)
        assert general == raw, mt


def test_fixed_layout_paths_are_taken_for_constant_layouts() -> None:
    store = typestore(2)
    objs = _messages(2, vary=False)["geometry_msgs/msg/PoseStamped"]
    payloads = [bytes(store.serialize_cdr(o, "geometry_msgs/msg/PoseStamped")) for o in objs]
    ops = codec.compile_plan(store, "geometry_msgs/msg/PoseStamped")
    raw = b"".join(payloads)
    n, size = len(payloads), len(payloads[0])
    cols = codec._decode_fixed(ops, np.frombuffer(raw, np.uint8), np.arange(n) * size, size, ros1=False)
    assert np.array_equal(cols["pose.orientation.w"], [float(i) for i in range(n)])
    assert set(cols["header.frame_id"]) == {"base"}
    buf, _ = codec._encode_fixed(ops, cols, n, ros1=False)
    assert buf == raw
    varying = _messages(2, vary=True)["geometry_msgs/msg/PoseStamped"]
    vcols = codec.flatten_objects(varying, ops)
    with pytest.raises(codec.Unsupported):
        codec._encode_fixed(ops, vcols, len(varying), ros1=False)


def test_varying_string_sequences_decode_as_runs_like_rosbags() -> None:
    store = typestore(2)
    T = store.types
    msgs = [
        T["sensor_msgs/msg/JointState"](
            header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id="f"),
            name=["a"] * (i + 1),
            position=np.arange(i + 1, dtype=float),
            velocity=np.zeros(0),
            effort=np.zeros(0),
        )
        for i in range(3)
    ]
    payloads = [bytes(store.serialize_cdr(m, "sensor_msgs/msg/JointState")) for m in msgs]
    lens = np.array([len(p) for p in payloads])
    ops = codec.compile_plan(store, "sensor_msgs/msg/JointState")
    for cols in (
        codec.decode_columns(ops, b"".join(payloads), np.cumsum(lens) - lens, lens),
        codec.decode_objects(store, "sensor_msgs/msg/JointState", ops, payloads, ros1=False),
    ):
        assert [tuple(v) for v in cols["name"]] == [("a",), ("a", "a"), ("a", "a", "a")]
        assert [v.tolist() for v in cols["position"]] == [[0.0], [0.0, 1.0], [0.0, 1.0, 2.0]]


def test_truncated_payload_is_rejected_not_misread() -> None:
    store = typestore(2)
    T = store.types
    m = T["geometry_msgs/msg/PoseStamped"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=2), frame_id="f"),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=3.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )
    p = bytes(store.serialize_cdr(m, "geometry_msgs/msg/PoseStamped"))[:-8]
    ops = codec.compile_plan(store, "geometry_msgs/msg/PoseStamped")
    with pytest.raises(codec.Unsupported):
        codec.decode_columns(ops, p, np.array([0]), np.array([len(p)]))


def test_every_schema_topic_type_has_definitions_for_both_ros_versions() -> None:
    for mt in set(SA_TOPICS.values()):
        assert "MSG:" in msgdef(mt, 2) or mt.startswith("std_msgs") or "header" not in msgdef(mt, 2).lower()
        assert msgdef(mt, 1)
