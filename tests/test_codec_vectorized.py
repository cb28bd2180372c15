"""Run-layout decoding (codec) and the indexed ROS1 reader against rosbags, on every external recording.

Every message of every decodable topic is deserialized by rosbags (`deserialize_ros1` / `deserialize_cdr`)
and compared field by field with row i of the vectorized column table: numbers exactly (NaN equal to NaN)
and in the type's dtype, strings and string lists exactly, sequences of messages element by element.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from sa_cli.cli import app
from sa_cli.replay import codec
from sa_cli.replay.mcap_io import RawTopic
from sa_cli.replay.msgs import typestore
from sa_cli.replay.reader import TypeResolver, open_recording

runner = CliRunner()


def _expected(obj: Any, ops: tuple[codec.Op, ...]) -> dict[str, Any]:
    """Leaf values of one rosbags message object, keyed like the column table (per element for messages)."""
    out: dict[str, Any] = {}
    for op in ops:
        value = obj
        for part in op.path.split("."):
            value = getattr(value, part)
        if op.kind in ("mseq", "marray"):
            per = [_expected(v, op.sub) for v in value]
            for name in codec.leaf_paths(op.sub):
                out[f"{op.path}.{name}"] = [p[name] for p in per]
        else:
            out[op.path] = value
    return out


def _py(value: Any) -> Any:
    """Plain Python values (lists, tuples of str, floats, ints, bools, str) for comparing."""
    if isinstance(value, np.ndarray):
        return [_py(v) for v in value] if value.dtype == object else value.tolist()
    if isinstance(value, (list, tuple, codec.Ragged)):
        return [_py(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _same(a: Any, b: Any) -> bool:
    """Equal, NaN equal to NaN, types kept apart (a float is not a str)."""
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float) and a != a:
        return b != b
    return type(a) is type(b) and a == b


def _dtype_ok(col: Any, op: codec.Op) -> bool:
    """Numeric columns carry the type's dtype (bool for bool), whole or row by row."""
    if op.kind not in ("prim", "array", "seq"):
        return True
    want = np.dtype(bool) if op.is_bool else np.dtype(op.dtype)
    if isinstance(col, np.ndarray):
        return col.dtype == want
    return all(np.asarray(row).dtype == want for row in col if not isinstance(row, tuple) and len(row))


def _leaf_ops(ops: tuple[codec.Op, ...], prefix: str = "", nested: bool = False) -> dict[str, tuple[codec.Op, bool]]:
    """Leaf path -> (its op, whether it sits inside a sequence of messages)."""
    out: dict[str, tuple[codec.Op, bool]] = {}
    for op in ops:
        if op.kind in ("mseq", "marray"):
            out.update(_leaf_ops(op.sub, f"{prefix}{op.path}.", True))
        else:
            out[prefix + op.path] = (op, nested)
    return out


def check_topic(rt: RawTopic, resolver: TypeResolver) -> int:
    """Assert the vectorized columns of a topic equal rosbags' objects; returns the messages compared."""
    rv, mt, plan = resolver.resolve(rt)
    cols = codec.decode_columns(plan, rt.data, rt.starts, rt.lengths, ros1=rv == 1)
    store = resolver.store(rv)
    fn = store.deserialize_ros1 if rv == 1 else store.deserialize_cdr
    assert list(cols) == codec.leaf_paths(plan), rt.topic
    leaves = _leaf_ops(plan)
    rows = {}
    for path, col in cols.items():
        assert len(col) == rt.count, (rt.topic, path)
        op, nested = leaves[path]
        assert nested or _dtype_ok(col, op), (rt.topic, path)
        rows[path] = _py(col)
    for i, payload in enumerate(rt.payloads()):
        for path, value in _expected(fn(payload, mt), plan).items():
            want = _py(value)
            got = rows[path][i]
            if isinstance(got, list) and not isinstance(want, list):
                want = [want]
            assert _same(got, want), (rt.topic, path, i, got, want)
    return rt.count


def check_recording(path: Path) -> int:
    _, raws, _ = open_recording(path)
    resolver = TypeResolver()
    n = 0
    for rt in raws:
        if rt.encoding not in ("cdr", "ros1") or rt.count == 0:
            continue
        try:
            resolver.resolve(rt)
        except KeyError:
            continue  # unknown type without definition: skipped by the reader too
        n += check_topic(rt, resolver)
    return n


def _external_recordings(root: Path) -> list[Path]:
    out = sorted((root / "argallab" / "kd").glob("*.bag"))
    out += sorted((root / "argallab" / "snp").glob("*.bag"))
    out += [p for p in sorted((root / "rosbag" / "ros1").glob("*.bag")) if p.stat().st_size > 1000]
    out += sorted(p for p in (root / "rosbag" / "ros2").iterdir() if (p / "metadata.yaml").exists())
    out += sorted((root / "mcap" / "valid").glob("*.mcap"))
    return out


@pytest.mark.external
@pytest.mark.slow
def test_every_message_of_every_external_recording_matches_rosbags(external: Path) -> None:
    total = 0
    for path in _external_recordings(external):
        if path.name.startswith("wrong_rmw"):
            continue  # unknown serialization format: nothing decodes (tested in test_replay_external)
        total += check_recording(path)
    assert total == 35_481 + 20_790 + 2 * 8_647 + 3 + 2 * 7 + 2 * 20 + 5


@pytest.mark.external
def test_every_message_of_one_recording_of_each_kind_matches_rosbags(external: Path) -> None:
    """The fast subset: a kd bag, the Sip-N-Puff bag (embedded custom type), lz4 chunks, every ROS2 bag."""
    paths = [
        external / "argallab" / "kd" / "S3_T4_T4.bag",
        *(external / "argallab" / "snp").glob("*.bag"),
        external / "rosbag" / "ros1" / "example-lz4.bag",
        *(p for p in _external_recordings(external) if p.is_dir() and not p.name.startswith("wrong_rmw")),
    ]
    assert sum(check_recording(p) for p in paths) == 1209 + 20_790 + 8_647 + 2 * 7 + 2 * 20 + 5


def _convert(src: Path, dst: Path) -> Path:
    result = runner.invoke(app, ["log", "convert", str(src), str(dst), "--to", "mcap", "-q"])
    assert result.exit_code == 0, result.output
    return dst


@pytest.mark.external
def test_mcap_conversions_of_two_kd_bags_match_rosbags(external: Path, tmp_path: Path) -> None:
    for name in ("S3_T4_T4", "S1_T3_T5"):  # TFMessage of two shapes (1 and 7 transforms), joint states, poses
        dst = _convert(external / "argallab" / "kd" / f"{name}.bag", tmp_path / f"{name}.mcap")
        assert check_recording(dst) > 1000


@pytest.mark.external
@pytest.mark.slow
def test_mcap_conversions_of_every_kd_bag_match_rosbags(external: Path, tmp_path: Path) -> None:
    total = 0
    for bag in sorted((external / "argallab" / "kd").glob("*.bag")):
        total += check_recording(_convert(bag, tmp_path / f"{bag.stem}.mcap"))
    assert total == 35_481


@pytest.mark.external
def test_indexed_ros1_reader_yields_rosbags_messages(external: Path) -> None:
    from sa_cli.replay.bag1_index import read_rosbag1_indexed
    from sa_cli.replay.rosbag_io import read_rosbag1

    bags = [p for p in _external_recordings(external) if p.suffix == ".bag"]
    assert len(bags) >= 15
    for bag in bags:
        ours, theirs = read_rosbag1_indexed(bag), read_rosbag1(bag)[0]
        assert [rt.topic for rt in ours] == [rt.topic for rt in theirs], bag
        for a, b in zip(ours, theirs, strict=True):
            assert (a.msgtype, a.schema, a.declared) == (b.msgtype, b.schema, b.declared), (bag, a.topic)
            assert np.array_equal(a.log_ns, b.log_ns), (bag, a.topic)
            assert a.payloads() == b.payloads(), (bag, a.topic)


# ------------------------------------------------------------------------- synthetic layouts, both encodings


def _tf(store: Any, frames: list[tuple[str, str]], k: int) -> Any:
    T = store.types
    kw = {"seq": k} if "seq" in dict(store.fielddefs["std_msgs/msg/Header"][1]) else {}
    return T["tf2_msgs/msg/TFMessage"](
        transforms=[
            T["geometry_msgs/msg/TransformStamped"](
                header=T["std_msgs/msg/Header"](
                    stamp=T["builtin_interfaces/msg/Time"](sec=k, nanosec=j), frame_id=parent, **kw
                ),
                child_frame_id=child,
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](x=float(k), y=float(j), z=0.5),
                    rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=float(k % 3), w=1.0),
                ),
            )
            for j, (parent, child) in enumerate(frames)
        ]
    )


@pytest.mark.parametrize("rv", [1, 2])
def test_runs_of_changing_shapes_decode_like_rosbags(rv: int) -> None:
    """TF messages of 0, 1 and 3 transforms and names of several lengths, interleaved; CDR alignment too."""
    store = typestore(rv) if rv == 2 else _tf_store()
    shapes = [[("base", "arm")], [("world", "base"), ("base", "link_1"), ("l1", "l2")], [], [("wo", "b")]]
    objs = [_tf(store, shapes[(k * 7) % 4 if k % 5 else 1], k) for k in range(60)]
    ser = store.serialize_ros1 if rv == 1 else store.serialize_cdr
    payloads = [bytes(ser(o, "tf2_msgs/msg/TFMessage")) for o in objs]
    lens = np.array([len(p) for p in payloads])
    rt = RawTopic(
        "/tf", "tf2_msgs/msg/TFMessage", "ros1" if rv == 1 else "cdr", "", "", np.arange(60, dtype=np.int64),
        b"".join(payloads), np.cumsum(lens) - lens, lens,
    )
    resolver = TypeResolver()
    if rv == 1:
        resolver.stores[1] = store
    assert check_topic(rt, resolver) == 60
    # a truncated message is refused, never misread
    with pytest.raises(codec.Unsupported):
        codec.decode_columns(resolver.resolve(rt)[2], rt.data[:-3], rt.starts, np.r_[lens[:-1], lens[-1] - 3], rv == 1)


def _tf_store() -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    if "tf2_msgs/msg/TFMessage" not in store.fielddefs:
        store.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    return store
