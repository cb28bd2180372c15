"""Writing `Trial` objects as schema-v1 recordings (MCAP, ROS1 bag, ROS2 bag).

Each trial becomes one message per sample on each recorded stream, at ``start_ns + t`` (the header
stamp equals the log time), plus `/sa/trial` and `/sa/goals` at the trial start, `/sa/mode` at the start
and at every mode switch, and one message per event, goal change and human prediction. Fixed-layout
streams are serialized for all samples at once (`codec.encode_columns`).
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

from sa_cli.data import FloatArray, IntArray, ObjectArray
from sa_cli.errors import ConfigError, SchemaError
from sa_cli.outputs import atomic_path, check_writable
from sa_cli.replay import codec
from sa_cli.replay.codec import ColumnTable
from sa_cli.replay.mcap_io import OutTopic, write_mcap
from sa_cli.replay.msgs import convert_obj, msgdef, normalize_type, typestore
from sa_cli.replay.rosbag_io import write_rosbag1, write_rosbag2
from sa_cli.replay.trial import Trial

if TYPE_CHECKING:
    from rosbags.typesys.store import Msg

FRAME_ID = "base"
NOT_RECORDED_GOAL = -2  # Assistance.predicted_goal when g* was not recorded
MAX_STAMP_NS = 2**31 * 1_000_000_000  # builtin_interfaces/Time.sec is int32


@dataclass
class TopicColumns:
    """One topic's messages as a column table (or, for sequences of messages, rosbags objects)."""

    topic: str
    msgtype: str
    log_ns: IntArray
    cols: ColumnTable = field(default_factory=dict)
    objects: list[Msg] | None = None

    @property
    def count(self) -> int:
        return int(self.log_ns.shape[0])


class _Timed(Protocol):
    """An event, goal change or human prediction: a record at a time `t` (s) in the trial."""

    @property
    def t(self) -> float: ...


def _ns(trial: Trial, t: object) -> IntArray:
    ns: IntArray = trial.start_ns + np.round(np.asarray(t, float) * 1e9).astype(np.int64)
    return ns


def _header(ns: IntArray, ros_version: int) -> ColumnTable:
    cols: ColumnTable = {
        "header.stamp.sec": ns // 1_000_000_000,
        "header.stamp.nanosec": ns % 1_000_000_000,
        "header.frame_id": np.full(ns.shape[0], FRAME_ID, dtype=object),
    }
    if ros_version == 1:
        cols["header.seq"] = np.arange(ns.shape[0])
    return cols


def _twist(ns: IntArray, v: FloatArray, ros_version: int) -> ColumnTable:
    cols = _header(ns, ros_version)
    for i, k in enumerate(("linear.x", "linear.y", "linear.z", "angular.x", "angular.y", "angular.z")):
        cols[f"twist.{k}"] = v[:, i]
    return cols


def _strings(values: Sequence[str]) -> ObjectArray:
    return np.array(list(values), dtype=object)


def trial_topics(trial: Trial, ros_version: int = 2) -> list[TopicColumns]:
    """The schema-v1 topics of one trial.

    Args:
        trial: the trial.
        ros_version: 2 (CDR) or 1 (ROS1 headers carry `seq`).

    Returns:
        One `TopicColumns` per recorded topic.
    """
    info = trial.info
    n = trial.n_steps
    ns = _ns(trial, trial.t)
    t0 = np.array([trial.start_ns], np.int64)
    out: list[TopicColumns] = []
    names = trial.goal_names
    if trial.start_ns < 0 or (n and int(ns.max()) >= MAX_STAMP_NS):
        raise SchemaError(f"trial {trial.trial_id}: timestamps outside the ROS time range [0, 2^31 s)")
    _check_true_goal(trial)

    tcols = _header(t0, ros_version)
    tcols.update(
        {
            "schema_version": [info.schema_version],
            "trial_id": _strings([trial.trial_id]),
            "study": _strings([info.study]),
            "subject": _strings([info.subject]),
            "group": _strings([info.group]),
            "interface": _strings([info.interface]),
            "task": _strings([info.task]),
            "trial": [info.trial],
            "stage": _strings([info.stage]),
            "assistance": _strings([info.assistance]),
            "change_of_intent": [info.change_of_intent],
            "goal_names": [tuple(info.goal_names)],
            "initial_goal": _strings([info.initial_goal]),
            "mode_names": [tuple(trial.mode_names)],
        }
    )
    out.append(TopicColumns("/sa/trial", "sa_msgs/msg/TrialInfo", t0, tcols))

    store = typestore(ros_version)
    T = store.types
    hdr_kw: dict[str, int] = {"seq": 0} if ros_version == 1 else {}
    header = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=int(t0[0] // 1_000_000_000), nanosec=int(t0[0] % 1_000_000_000)),
        frame_id=FRAME_ID,
        **hdr_kw,
    )
    poses = [
        T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=float(g[0]), y=float(g[1]), z=float(g[2])),
            orientation=T["geometry_msgs/msg/Quaternion"](x=float(g[3]), y=float(g[4]), z=float(g[5]), w=float(g[6])),
        )
        for g in trial.goals
    ]
    goalset = T["sa_msgs/msg/GoalSet"](header=header, names=list(names), poses=poses)
    out.append(TopicColumns("/sa/goals", "sa_msgs/msg/GoalSet", t0, objects=[goalset]))

    pcols = _header(ns, ros_version)
    for i, k in enumerate(("position.x", "position.y", "position.z")):
        pcols[f"pose.{k}"] = trial.x[:, i]
    for i, k in enumerate(("orientation.x", "orientation.y", "orientation.z", "orientation.w")):
        pcols[f"pose.{k}"] = trial.q[:, i]
    out.append(TopicColumns("/sa/ee_pose", "geometry_msgs/msg/PoseStamped", ns, pcols))
    out.append(TopicColumns("/sa/cmd/user", "geometry_msgs/msg/TwistStamped", ns, _twist(ns, trial.u_h, ros_version)))
    gcols = _header(ns, ros_version)
    gcols["velocity"] = trial.gripper
    out.append(TopicColumns("/sa/cmd/gripper", "sa_msgs/msg/GripperCommand", ns, gcols))

    if n:
        change = np.flatnonzero(np.r_[True, trial.mode[1:] != trial.mode[:-1]])
        mns = ns[change]
        mcols = _header(mns, ros_version)
        idx = trial.mode[change]
        mcols["index"] = idx
        mn = trial.mode_names
        mcols["name"] = _strings([mn[i] if 0 <= i < len(mn) else "" for i in idx.tolist()])
        mcols["n_modes"] = np.full(change.shape[0], len(mn), np.int64)
        out.append(TopicColumns("/sa/mode", "sa_msgs/msg/ControlMode", mns, mcols))

    if any(v is not None for v in (trial.alpha, trial.confidence, trial.predicted_goal, trial.belief)):
        acols = _header(ns, ros_version)
        acols["alpha"] = trial.alpha if trial.alpha is not None else np.full(n, np.nan)
        acols["confidence"] = trial.confidence if trial.confidence is not None else np.full(n, np.nan)
        acols["predicted_goal"] = (
            trial.predicted_goal if trial.predicted_goal is not None else np.full(n, NOT_RECORDED_GOAL)
        )
        acols["belief"] = trial.belief if trial.belief is not None else np.zeros((n, 0))
        out.append(TopicColumns("/sa/assistance", "sa_msgs/msg/Assistance", ns, acols))
    if trial.u_r is not None:
        out.append(
            TopicColumns("/sa/cmd/autonomy", "geometry_msgs/msg/TwistStamped", ns, _twist(ns, trial.u_r, ros_version))
        )
    if trial.u_robot is not None:
        out.append(
            TopicColumns("/sa/cmd/robot", "geometry_msgs/msg/TwistStamped", ns, _twist(ns, trial.u_robot, ros_version))
        )
    if trial.joints is not None:
        jcols = _header(ns, ros_version)
        jn = tuple(trial.joint_names) or tuple(f"joint_{i + 1}" for i in range(trial.joints.shape[1]))
        jcols["name"] = [jn] * n
        jcols["position"] = trial.joints
        out.append(TopicColumns("/sa/joint_states", "sensor_msgs/msg/JointState", ns, jcols))
    if trial.raw_axes is not None or trial.raw_buttons is not None:
        rcols = _header(ns, ros_version)
        rcols["axes"] = trial.raw_axes if trial.raw_axes is not None else np.zeros((n, 0))
        rcols["buttons"] = trial.raw_buttons if trial.raw_buttons is not None else np.zeros((n, 0))
        out.append(TopicColumns("/sa/interface/raw", "sensor_msgs/msg/Joy", ns, rcols))
    if trial.body is not None:
        bcols = _header(ns, ros_version)
        bcols["values"] = trial.body
        out.append(TopicColumns("/sa/bmi/body", "sa_msgs/msg/BodySignals", ns, bcols))

    def small(topic: str, msgtype: str, items: Sequence[_Timed], fields: dict[str, str]) -> None:
        if not items:
            return
        ens = _ns(trial, [e.t for e in items])
        order = np.argsort(ens, kind="stable")
        ens = ens[order]
        cols = _header(ens, ros_version)
        for col, attr in fields.items():
            cols[col] = _strings([getattr(items[i], attr) for i in order.tolist()])
        out.append(TopicColumns(topic, msgtype, ens, cols))

    small("/sa/event", "sa_msgs/msg/TaskEvent", trial.events, {"kind": "kind", "goal": "goal"})
    small(
        "/sa/goal_change",
        "sa_msgs/msg/GoalChange",
        trial.goal_changes,
        {"from_goal": "from_goal", "to_goal": "to_goal"},
    )
    small(
        "/sa/human_prediction",
        "sa_msgs/msg/HumanPrediction",
        trial.human_predictions,
        {"observer": "observer", "goal": "goal"},
    )
    return out


def _check_true_goal(trial: Trial) -> None:
    """Warn when `true_goal` cannot be rebuilt from `info.initial_goal` and the goal changes."""
    if not trial.n_steps:
        return
    index = {name: i for i, name in enumerate(trial.goal_names)}
    expect = np.full(trial.n_steps, index.get(trial.info.initial_goal, -1), np.int64)
    for gc in sorted(trial.goal_changes, key=lambda g: g.t):
        expect[trial.t >= gc.t - 1e-6] = index.get(gc.to_goal, -1)
    if not np.array_equal(expect, trial.true_goal):
        warnings.warn(
            f"trial {trial.trial_id}: true_goal is not what info.initial_goal and goal_changes give; "
            "a reader rebuilds it from those",
            stacklevel=3,
        )


@functools.cache
def _plan(ros_version: int, msgtype: str) -> tuple[codec.Op, ...]:
    return codec.compile_plan(typestore(ros_version), msgtype)


def encode_topic(tc: TopicColumns, ros_version: int = 2) -> tuple[bytes, IntArray]:
    """Serialize one topic: vectorized when possible, rosbags per message otherwise.

    Returns:
        (buffer, starts (N + 1,)).
    """
    store = typestore(ros_version)
    if tc.objects is None:
        ops = _plan(ros_version, tc.msgtype)
        try:
            return codec.encode_columns(ops, tc.cols, tc.count, ros1=ros_version == 1)
        except codec.Unsupported:
            raise SchemaError(f"cannot serialize {tc.topic} ({tc.msgtype}) from columns") from None
    ser = store.serialize_ros1 if ros_version == 1 else store.serialize_cdr
    payloads = [bytes(ser(o, tc.msgtype)) for o in tc.objects]
    starts = np.zeros(len(payloads) + 1, np.int64)
    np.cumsum([len(p) for p in payloads], out=starts[1:])
    return b"".join(payloads), starts


def merge_topics(
    trials: Sequence[Trial], ros_version: int = 2, messages: Sequence[tuple[str, str, int, object]] = ()
) -> list[tuple[TopicColumns, bytes, IntArray]]:
    """All trials' topics (and extra messages), serialized, with the same topic concatenated.

    Args:
        trials: the trials.
        ros_version: 2 (CDR) or 1.
        messages: extra ``(topic, msgtype, log_ns, msg)`` with rosbags message objects (e.g. `/sa/cloud`).

    Raises:
        SchemaError: trials overlap in time (a recording's trials must follow each other).
    """
    spans = sorted(
        (tr.start_ns, tr.start_ns + int(round((tr.t[-1] if tr.n_steps else 0) * 1e9)), tr.trial_id) for tr in trials
    )
    for (_, e0, a), (s1, _, b) in zip(spans, spans[1:], strict=False):
        if s1 <= e0:
            raise SchemaError(f"trials {a} and {b} overlap in time; give them different start_ns")
    merged: dict[str, list[tuple[TopicColumns, bytes, IntArray]]] = {}
    for trial in sorted(trials, key=lambda tr: tr.start_ns):
        for tc in trial_topics(trial, ros_version):
            buf, starts = encode_topic(tc, ros_version)
            merged.setdefault(tc.topic, []).append((tc, buf, starts))
    by_topic: dict[tuple[str, str], list[tuple[int, object]]] = {}
    for topic, msgtype, ns, msg in messages:
        by_topic.setdefault((topic, normalize_type(msgtype)), []).append((int(ns), msg))
    store = typestore(ros_version)
    for (topic, msgtype), items in by_topic.items():
        items.sort(key=lambda m: m[0])
        objs = [convert_obj(m, store, msgtype) for _, m in items]
        tc = TopicColumns(topic, msgtype, np.array([ns for ns, _ in items], np.int64), objects=objs)
        buf, starts = encode_topic(tc, ros_version)
        merged.setdefault(topic, []).append((tc, buf, starts))
    out = []
    for parts in merged.values():
        if len(parts) == 1:
            out.append(parts[0])
            continue
        log = np.concatenate([p[0].log_ns for p in parts])
        bufs: list[bytes] = []
        offsets: list[IntArray] = [np.zeros(1, np.int64)]
        base = 0
        for _, buf, st in parts:
            bufs.append(buf)
            offsets.append(st[1:] + base)
            base += len(buf)
        tc = TopicColumns(parts[0][0].topic, parts[0][0].msgtype, log)
        out.append((tc, b"".join(bufs), np.concatenate(offsets)))
    return out


def write_trials(
    path: str | Path,
    trials: Sequence[Trial],
    *,
    fmt: str = "mcap",
    storage: str = "mcap",
    force: bool = False,
    compression: str = "zstd",
    messages: Sequence[tuple[str, str, int, object]] = (),
) -> Path:
    """Write trials as one schema-v1 recording.

    Args:
        path: output file (`.mcap`, `.bag`) or, for ``rosbag2``, the bag directory.
        trials: the trials (they follow each other in time; each starts with its `/sa/trial`).
        fmt: ``mcap``, ``rosbag1`` or ``rosbag2``.
        storage: rosbag2 storage plugin, ``mcap`` or ``sqlite3``.
        force: overwrite an existing output.
        compression: MCAP chunk compression (``zstd``, ``lz4``, ``""``).
        messages: extra ``(topic, msgtype, log_ns, msg)`` to record beside the trials, with rosbags message
            objects (any typestore; converted to the target ROS version), e.g. point clouds on `/sa/cloud`.

    Returns:
        The path written.

    Raises:
        OutputExistsError: `path` exists and not `force`.
        SchemaError: trials overlap in time, or a field cannot be serialized.
        ConfigError: unknown `fmt` or `storage`.
    """
    path = Path(path)
    if fmt not in ("mcap", "rosbag1", "rosbag2"):
        raise ConfigError(f"unknown log format {fmt!r} (mcap, rosbag1, rosbag2)")
    if fmt == "rosbag2" and storage not in ("mcap", "sqlite3"):
        raise ConfigError(f"unknown rosbag2 storage {storage!r} (mcap, sqlite3)")
    check_writable(path, force)
    ros_version = 1 if fmt == "rosbag1" else 2
    topics = merge_topics(trials, ros_version, messages)
    if fmt == "mcap":
        outs = [OutTopic(tc.topic, tc.msgtype, msgdef(tc.msgtype, 2), tc.log_ns, buf, st) for tc, buf, st in topics]
        with atomic_path(path, force) as tmp:
            write_mcap(tmp, outs, compression=compression)
        return path
    if fmt == "rosbag1":
        write_rosbag1(path, topics, force=force)
    else:
        write_rosbag2(path, topics, storage=storage, force=force)
    return path
