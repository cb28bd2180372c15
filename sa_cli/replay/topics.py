"""Topic maps: how a recording's topics become the canonical signals of a `Trial` (DESIGN §2).

A map is a TOML file (`data/schemas/topic-maps/NAME.toml`, or any file given with ``--map FILE``)::

    [map]
    name = "kinova"
    robot = "auto"                    # fills {robot} from a topic matching robot_pattern
    robot_pattern = "/(?P<robot>[^/]+)_driver/out/tool_pose"

    [signals]
    pose = "/{robot}_driver/out/tool_pose"               # topic (fields found by message type)
    joints = { topic = "/{robot}_driver/out/joint_state", field = "position" }
    raw = "/joy"
    user_cmd = "derive:ee_velocity"                      # u_h differentiated from the pose
    goals = "file:goals.toml"                            # goals never recorded (path relative to the map)
    trial = "filename:S{subject}_T{trial}_T{task}"       # metadata parsed from the file name

    [defaults]                                           # TrialInfo fields not otherwise known
    interface = "joystick3"

Signals: trial, goals, pose, user_cmd, gripper, mode, assistance, autonomy_cmd, robot_cmd, joints, raw,
body, event, goal_change, human_prediction. Only `pose` is required.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import re
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TypeAlias, TypeVar

import numpy as np

from sa_cli.config import load_toml
from sa_cli.data import FloatArray, GenericArray, IntArray
from sa_cli.errors import ConfigError, SchemaError
from sa_cli.replay import harmonic
from sa_cli.replay import resample as rs
from sa_cli.replay.codec import Column, ColumnTable, Ragged
from sa_cli.replay.recording import DecodedTopic, Recording
from sa_cli.replay.resample import Clock
from sa_cli.replay.trial import GoalChange, HumanPrediction, Trial, TrialEvent, TrialInfo
from sa_cli.resources import schema_dir
from sa_cli.safe_names import confined

SIGNALS = (
    "trial",
    "goals",
    "pose",
    "user_cmd",
    "gripper",
    "mode",
    "assistance",
    "autonomy_cmd",
    "robot_cmd",
    "joints",
    "raw",
    "body",
    "event",
    "goal_change",
    "human_prediction",
)
NOT_RECORDED_GOAL = -2
#: A signal of a map: a topic name (``/sa/ee_pose``), a ``derive:``/``file:``/``filename:`` string, or a
#: table ``{ topic = "...", field = "..." }``.
SignalSpec: TypeAlias = "str | dict[str, object]"
R = TypeVar("R")  # a record type built from timed messages (`_timed_records`)


@dataclass(frozen=True)
class TopicMap:
    """A parsed topic map (see the module docstring for the TOML syntax)."""

    name: str
    signals: dict[str, SignalSpec]
    defaults: dict[str, object] = field(default_factory=dict)
    robot: str | None = None
    robot_pattern: str = ""
    source: Path | None = None
    text: str = ""

    @property
    def digest(self) -> str:
        """Hash of the map's content (part of the decode-cache key)."""
        return hashlib.sha256(self.text.encode()).hexdigest()[:16]

    def with_goals(self, goals: str | Path | None) -> TopicMap:
        """The same map with goals read from a file (``--goals FILE``)."""
        if goals is None:
            return self
        sig = dict(self.signals)
        sig["goals"] = f"file:{Path(goals).resolve()}"
        return TopicMap(
            self.name,
            sig,
            self.defaults,
            self.robot,
            self.robot_pattern,
            self.source,
            self.text + f"\n# goals={Path(goals).resolve()}",
        )

    def resolve(self, topics: list[str]) -> dict[str, SignalSpec]:
        """Signals with ``{robot}`` filled from the recording's topics.

        Raises:
            SchemaError: the robot prefix cannot be detected.
        """
        robot = self.robot
        if robot == "auto":
            robot = None
            pat = re.compile(self.robot_pattern)
            for t in sorted(topics):
                m = pat.fullmatch(t)
                if m:
                    robot = m.group("robot")
                    break
            if robot is None:
                if any("{robot}" in str(v) for v in self.signals.values()):
                    raise SchemaError(
                        f"topic map {self.name}: no topic matches {self.robot_pattern!r} "
                        "(cannot detect the robot prefix)"
                    )
        out: dict[str, SignalSpec] = {}
        for k, v in self.signals.items():
            if robot is not None:
                if isinstance(v, str):
                    v = v.replace("{robot}", robot)
                else:
                    v = {kk: (vv.replace("{robot}", robot) if isinstance(vv, str) else vv) for kk, vv in v.items()}
            out[k] = v
        return out

    def topics_needed(self, topics: list[str]) -> set[str]:
        """Topics this map reads from a recording with the given topics."""
        out: set[str] = set()
        for v in self.resolve(topics).values():
            t = v.get("topic") if isinstance(v, dict) else v
            if isinstance(t, str) and t.startswith("/"):
                out.add(t)
        return out


def auto_map(topics: Sequence[str]) -> str | None:
    """The built-in map that fits a recording's topics: ``sa``, ``kinova``, ``harmonic`` or None."""
    if "/sa/ee_pose" in topics or "/sa/trial" in topics:  # /sa/trial: a study log missing a topic is
        return "sa"  # still one, and the sa map names what it lacks
    if any(re.fullmatch(r"/[^/]+_driver/out/tool_pose", t) for t in topics):
        return "kinova"
    if "/robot_position" in topics and "/morsel" in topics:
        return "harmonic"
    return None


def load_topic_map(spec: str | Path | TopicMap = "sa") -> TopicMap:
    """A built-in map by name (``sa``, ``kinova``, ...) or a TOML file.

    Raises:
        ConfigError: unknown name, unreadable file or invalid content.
    """
    if isinstance(spec, TopicMap):
        return spec
    return _load_topic_map(str(spec))


@functools.lru_cache(maxsize=64)
def _load_topic_map(spec: str) -> TopicMap:
    text_path = Path(spec)
    builtin = schema_dir() / "topic-maps" / f"{spec}.toml"
    if builtin.exists() and not text_path.suffix:
        path = builtin
    elif text_path.exists():
        path = text_path
    else:
        names = sorted(p.stem for p in (schema_dir() / "topic-maps").glob("*.toml"))
        raise ConfigError(f"unknown topic map {str(spec)!r} (built-in: {', '.join(names)}; or give a TOML file)")
    doc = load_toml(path, "topic map")
    text = path.read_text(encoding="utf-8")
    head = doc.get("map", {})
    if not isinstance(head, dict):
        raise ConfigError("[map] must be a table", path)
    raw_signals = doc.get("signals", {})
    if not isinstance(raw_signals, dict):
        raise ConfigError("[signals] must be a table", path)
    signals: dict[str, SignalSpec] = {}
    for k, v in raw_signals.items():
        if not isinstance(v, (str, dict)):
            raise ConfigError(f"signal {k}: expected a topic string or a table", path)
        signals[str(k)] = v if isinstance(v, str) else {str(kk): vv for kk, vv in v.items()}
    unknown = set(signals) - set(SIGNALS)
    if unknown:
        raise ConfigError(f"unknown signal(s) {', '.join(sorted(unknown))} (known: {', '.join(SIGNALS)})", path)
    if "pose" not in signals:
        raise ConfigError("topic map must name the pose signal", path)
    info_fields = {f.name for f in fields(TrialInfo)}
    raw_defaults = doc.get("defaults", {})
    if not isinstance(raw_defaults, dict):
        raise ConfigError("[defaults] must be a table", path)
    defaults: dict[str, object] = {str(k): v for k, v in raw_defaults.items()}
    if set(defaults) - info_fields:
        raise ConfigError(f"unknown [defaults] key(s): {', '.join(sorted(set(defaults) - info_fields))}", path)
    for k, v in list(signals.items()):
        if isinstance(v, str) and v.startswith("file:"):
            # a map's goals file lies beside the map (or below it): a shared map cannot read other files
            signals[k] = f"file:{confined(path.parent, v[5:], f'signal {k}: file', path)}"
    pattern = str(head.get("robot_pattern", ""))
    if pattern:
        try:
            compiled = re.compile(pattern)
        except re.error as exc:
            raise ConfigError(f"robot_pattern {pattern!r} is not a valid regular expression: {exc}", path) from None
        if "robot" not in compiled.groupindex:
            raise ConfigError(f"robot_pattern {pattern!r} needs a named group (?P<robot>...)", path)
    robot = head.get("robot")
    return TopicMap(
        str(head.get("name", path.stem)),
        signals,
        defaults,
        None if robot is None else str(robot),
        str(head.get("robot_pattern", "")),
        path,
        text,
    )


# --------------------------------------------------------------------------------------------- goals


def load_goals_file(path: str | Path) -> tuple[tuple[str, ...], FloatArray]:
    """Goals from a TOML file: ``[[goal]] name = "cup"  position = [x, y, z]  orientation = [qx, qy, qz, qw]``.

    Raises:
        ConfigError: missing file or bad entries.
    """
    path = Path(path)
    doc = load_toml(path, "goals file")
    entries = doc.get("goal", [])
    if not isinstance(entries, list) or not entries:
        raise ConfigError("goals file needs [[goal]] entries with name and position", path)
    names: list[str] = []
    rows: list[list[float]] = []
    for i, e in enumerate(entries):
        try:
            pos = [float(v) for v in e["position"]]
            # no orientation = unknown: a zero quaternion, for which the policy commands no rotation
            ori = [float(v) for v in e.get("orientation", [0.0, 0.0, 0.0, 0.0])]
            name = str(e.get("name", f"goal{i}"))
        except (KeyError, TypeError, ValueError):
            raise ConfigError(f"goal {i}: needs name, position = [x, y, z], optional orientation", path) from None
        if len(pos) != 3 or len(ori) != 4:
            raise ConfigError(f"goal {i}: position needs 3 values and orientation 4", path)
        if not all(math.isfinite(v) for v in pos + ori):
            raise ConfigError(f"goal {i} ({name}): position and orientation must be finite, got {pos + ori}", path)
        names.append(name)
        rows.append(pos + ori)
    return tuple(names), np.array(rows, float)


# ------------------------------------------------------------------------------------ field extraction


def _spec(v: object) -> tuple[str, str]:
    if isinstance(v, dict):
        return str(v.get("topic", "")), str(v.get("field", ""))
    return str(v), ""


def _prefix(dt: DecodedTopic, field_: str, leaf: str, candidates: tuple[str, ...]) -> str:
    cands = ((field_ + ".") if field_ else "",) if field_ else candidates
    for p in cands:
        if f"{p}{leaf}" in dt.cols:
            return p
    raise SchemaError(f"topic {dt.topic} ({dt.msgtype}) has no field {field_ + '.' if field_ else ''}{leaf}")


def _stack(dt: DecodedTopic, names: list[str]) -> FloatArray:
    return np.stack([np.asarray(dt.cols[k]) for k in names], axis=1).astype(float)


def _pose_arrays(dt: DecodedTopic, field_: str) -> tuple[FloatArray, FloatArray]:
    try:
        p = _prefix(dt, field_, "position.x", ("pose.", "", "pose.pose."))
        return _stack(dt, [f"{p}position.{a}" for a in "xyz"]), _stack(dt, [f"{p}orientation.{a}" for a in "xyzw"])
    except SchemaError:
        p = _prefix(dt, field_, "translation.x", ("transform.", ""))
        return _stack(dt, [f"{p}translation.{a}" for a in "xyz"]), _stack(dt, [f"{p}rotation.{a}" for a in "xyzw"])


def _twist_array(dt: DecodedTopic, field_: str) -> FloatArray:
    p = _prefix(dt, field_, "linear.x", ("twist.", "", "twist.twist."))
    return _stack(dt, [f"{p}{k}.{a}" for k in ("linear", "angular") for a in "xyz"])


def _scalar(dt: DecodedTopic, field_: str, candidates: tuple[str, ...]) -> GenericArray:
    for name in (field_,) if field_ else candidates:
        if name in dt.cols:
            return np.asarray(dt.cols[name])
    raise SchemaError(f"topic {dt.topic} ({dt.msgtype}) has none of the fields {', '.join((field_,) or candidates)}")


def _matrix(value: object, n: int, what: str) -> FloatArray:
    """A per-message numeric column as an (n, k) float matrix; rows of varying length are NaN-padded."""
    if isinstance(value, np.ndarray) and value.ndim == 2:
        return value.astype(float)
    if isinstance(value, Ragged) and value.values.ndim == 1 and len(value):
        widths = np.diff(value.offsets)
        w = int(widths.max())
        if int(widths.min()) == w:  # one length: the flat values are the matrix
            return np.asarray(value.values, float).reshape(len(value), w)
    if not isinstance(value, Iterable):
        raise SchemaError(f"{what}: expected one array per message, got {type(value).__name__}")
    rows = [np.asarray(v, float).reshape(-1) for v in value]
    widths_ = {r.shape[0] for r in rows}
    if len(widths_) > 1:
        w = max(widths_)
        warnings.warn(f"{what}: rows of varying length, padded with NaN to {w}", stacklevel=3)
        return np.array([np.r_[r, np.full(w - r.shape[0], np.nan)] for r in rows])
    return np.stack(rows) if rows else np.zeros((n, 0))


def _row(col: Column, i: int) -> tuple[object, ...]:
    """Row `i` of a column holding one sequence (of names, of values) per message."""
    v = col[i]
    if not isinstance(v, Iterable):
        raise SchemaError(f"expected a list per message, got {v!r}")
    return tuple(v)


def _trial_info(values: Mapping[str, object]) -> TrialInfo:
    """`TrialInfo` from a map's [defaults] (+ file-name fields): keys are TrialInfo's (checked at load),
    values as the TOML file wrote them."""
    return TrialInfo(**values)  # type: ignore[arg-type]  # TOML values, passed as the map wrote them


def _info_from_row(cols: ColumnTable, i: int) -> tuple[TrialInfo, str, tuple[str, ...]]:
    def s(k: str) -> str:
        return str(cols[k][i]) if k in cols else ""

    def num(k: str, default: int) -> int:
        return int(np.asarray(cols[k])[i]) if k in cols else default

    info = TrialInfo(
        study=s("study"),
        subject=s("subject"),
        group=s("group") or "uninjured",
        interface=s("interface") or "joystick3",
        task=s("task"),
        trial=num("trial", 0),
        stage=s("stage") or "teleop",
        assistance=s("assistance") or "none",
        change_of_intent=bool(np.asarray(cols["change_of_intent"])[i]) if "change_of_intent" in cols else False,
        goal_names=tuple(str(g) for g in _row(cols["goal_names"], i)) if "goal_names" in cols else (),
        initial_goal=s("initial_goal"),
        schema_version=num("schema_version", 1),
    )
    modes = tuple(str(m) for m in _row(cols["mode_names"], i)) if "mode_names" in cols else ()
    return info, s("trial_id"), modes


def _filename_info(pattern: str, path: Path, defaults: dict[str, object]) -> TrialInfo:
    regex = ""
    for part in re.split(r"(\{[a-z_]+\})", pattern):
        if part.startswith("{") and part.endswith("}"):
            name = part[1:-1]
            regex += rf"(?P<{name}>\d+)" if name == "trial" else rf"(?P<{name}>.+?)"
        else:
            regex += re.escape(part)
    name = path.name if path.is_dir() else path.stem
    try:
        m = re.fullmatch(regex, name)
    except re.error as exc:
        raise ConfigError(f"topic map file-name pattern {pattern!r} is not usable: {exc}") from None
    values: dict[str, object] = dict(defaults)
    if not m:
        warnings.warn(
            f"{path}: file name {name!r} does not match the topic map pattern {pattern!r}; "
            "trial metadata left at the map's defaults",
            stacklevel=3,
        )
    for k, v in (m.groupdict() if m else {}).items():
        values[k] = int(v) if k == "trial" else v
    known = {f.name for f in fields(TrialInfo)}
    values = {k: v for k, v in values.items() if k in known}
    if "goal_names" in values:
        gn = values["goal_names"]
        values["goal_names"] = tuple(gn) if isinstance(gn, Iterable) else gn
    return _trial_info(values)


# --------------------------------------------------------------------------------------- trial assembly
#
# `build_trials` composes one extractor per signal. Each reads its topic (if the map names one) within one
# trial's window and returns the signal on that trial's analysis clock; the order of the calls below is the
# order in which problems are reported.


@dataclass(frozen=True)
class Source:
    """A decoded recording with its map's signals resolved to topics: what every extractor reads from.

    Attributes:
        rec: the decoded recording.
        signals: the map's signals with ``{robot}`` filled in (`TopicMap.resolve`).
        cfg: the replay options (rate, timeout, snap, time source).
        topic_map: the map (for its defaults, file goals and source path).
    """

    rec: Recording
    signals: dict[str, SignalSpec]
    cfg: rs.ReplayConfig
    topic_map: TopicMap

    def topic(self, name: str) -> tuple[DecodedTopic | None, str]:
        """The decoded topic of signal `name` and its field (None when not mapped, not a topic, or absent)."""
        v = self.signals.get(name)
        if v is None:
            return None, ""
        t, f = _spec(v)
        if not t.startswith("/"):
            return None, f
        return self.rec.topics.get(t), f

    def times(self, dt: DecodedTopic) -> IntArray:
        """The topic's times on the configured clock (header stamps or log times), ns."""
        return dt.stamps(self.cfg.time_source)

    def cleaned(self, dt: DecodedTopic, dedupe: bool = True) -> tuple[IntArray, IntArray]:
        """Sorted times and the row indices giving them; `dedupe` drops repeated times (sampled streams: one
        value per time, with a warning) while discrete records (events, presses, predictions) may share one."""
        ts = self.times(dt)
        idx = rs.clean_times(ts, f"{self.rec.path}: {dt.topic}") if dedupe else np.argsort(ts, kind="stable")
        return ts[idx], idx


@dataclass(frozen=True)
class Segment:
    """One trial's window of a recording: [start, end] ns and what the trial marker says about it."""

    start: int
    end: int
    info: TrialInfo
    trial_id: str
    mode_names: tuple[str, ...]


@dataclass(frozen=True)
class Stream:
    """A signal's samples inside one trial: the topic, its sorted times there, their row indices, the field."""

    dt: DecodedTopic
    ts: IntArray
    idx: IntArray
    field: str


def signal_stream(src: Source, seg: Segment, name: str, dedupe: bool = True) -> Stream | None:
    """The samples of signal `name` within `seg` (None: not mapped, not recorded, or none in the window)."""
    dt, f = src.topic(name)
    if dt is None or dt.count == 0:
        return None
    ts, idx = src.cleaned(dt, dedupe)
    sel = (ts >= seg.start) & (ts <= seg.end)
    if not sel.any():
        return None
    return Stream(dt, ts[sel], idx[sel], f)


def pose_samples(src: Source) -> tuple[IntArray, FloatArray, FloatArray]:
    """The end-effector pose stream (required): sorted unique times, positions (N, 3), quaternions (N, 4).

    Raises:
        SchemaError: the pose topic is missing or has no decodable messages.
    """
    pose_t, pose_f = src.topic("pose")
    if pose_t is None or pose_t.count == 0:
        t, _ = _spec(src.signals["pose"])
        why = "is missing" if t not in {i.topic for i in src.rec.infos} else "has no decodable messages"
        raise SchemaError(f"required topic {t} (end-effector pose) {why}", src.rec.path)
    pts, pidx = src.cleaned(pose_t)
    px, pq = _pose_arrays(pose_t, pose_f)
    return pts, px[pidx], pq[pidx]


def segments(src: Source, pts: IntArray) -> list[Segment]:
    """The trials of a recording: one per trial-marker message (each until the next), else the whole
    recording with metadata from the file name (``filename:`` pattern) or the map's defaults."""
    trial_t, _ = src.topic("trial")
    if trial_t is not None and trial_t.count:
        ts = src.times(trial_t)
        order = np.argsort(ts, kind="stable")
        out = []
        for j, i in enumerate(order.tolist()):
            end = int(ts[order[j + 1]]) - 1 if j + 1 < len(order) else int(max(pts.max(), ts.max()))
            info, tid, modes = _info_from_row(trial_t.cols, i)
            out.append(Segment(int(ts[i]), end, info, tid, modes))
        return out
    trial_spec = src.signals.get("trial")
    defaults = src.topic_map.defaults
    if isinstance(trial_spec, str) and trial_spec.startswith("filename:"):
        info = _filename_info(trial_spec[len("filename:") :], src.rec.path, defaults)
    else:
        values = {k: (tuple(v) if isinstance(v, list) else v) for k, v in defaults.items()}
        info = _trial_info(values)
    return [Segment(int(pts[0]), int(pts[-1]), info, "", ())]


def file_goals(src: Source) -> tuple[tuple[str, ...], FloatArray] | None:
    """Goals from the map's ``goals = "file:..."`` (or ``--goals``), None when the map names none."""
    spec = src.signals.get("goals")
    if isinstance(spec, str) and spec.startswith("file:"):
        return load_goals_file(spec[5:])
    return None


def extract_goals(
    src: Source, seg: Segment, from_file: tuple[tuple[str, ...], FloatArray] | None
) -> tuple[tuple[str, ...], FloatArray]:
    """The trial's goals (names, (G, 7) position + quaternion): the goals file, else the latest goal-set
    message at or before the trial's end (the first one if all come later), else none."""
    if from_file is not None:
        return from_file
    goals_t, _ = src.topic("goals")
    if goals_t is None or not goals_t.count:
        return (), np.zeros((0, 7))
    gts = src.times(goals_t)
    cand = np.flatnonzero(gts <= seg.end)
    i = int(cand[np.argmax(gts[cand])]) if cand.size else 0
    c = goals_t.cols
    names = tuple(str(s) for s in _row(c["names"], i))
    keys = [f"poses.position.{a}" for a in "xyz"] + [f"poses.orientation.{a}" for a in "xyzw"]
    goals = np.stack([np.asarray(c[key][i], float).reshape(-1) for key in keys], axis=1)
    return names, goals.reshape(-1, 7)


def extract_pose(
    pts: IntArray, px: FloatArray, pq: FloatArray, clock: Clock
) -> tuple[FloatArray, FloatArray]:
    """Position (linear interpolation) and orientation (slerp) of the trial's pose samples on its clock."""
    return rs.interp_linear(pts, px, clock.grid, clock.snap), rs.slerp(pts, pq, clock.grid, clock.snap)


def extract_user_cmd(src: Source, seg: Segment, clock: Clock, x: FloatArray, q: FloatArray) -> FloatArray:
    """u_h (N, 6): the user-command twist held (with the command timeout), or ``derive:ee_velocity`` (the
    end-effector velocity differentiated from the resampled pose), zeros when unmapped.

    Raises:
        SchemaError: an unknown ``derive:`` name.
    """
    spec = src.signals.get("user_cmd")
    if isinstance(spec, str) and spec == "derive:ee_velocity":
        return rs.ee_velocity(clock.t, x, q) if clock.n > 1 else np.zeros((clock.n, 6))
    if isinstance(spec, str) and spec.startswith("derive:"):
        raise SchemaError(f"unknown derivation {spec!r} (known: derive:ee_velocity)", src.topic_map.source)
    s = signal_stream(src, seg, "user_cmd")
    if s is None:
        return np.zeros((clock.n, 6))
    return rs.hold(s.ts, _twist_array(s.dt, s.field)[s.idx], clock.grid, clock.snap, clock.timeout)


def extract_gripper(src: Source, seg: Segment, clock: Clock) -> FloatArray:
    """Gripper command (N,), held with the command timeout (field ``velocity`` or ``data``); zeros if absent."""
    s = signal_stream(src, seg, "gripper")
    if s is None:
        return np.zeros(clock.n)
    values = _scalar(s.dt, s.field, ("velocity", "data")).astype(float)[s.idx]
    return rs.hold(s.ts, values, clock.grid, clock.snap, clock.timeout)


def extract_mode(src: Source, seg: Segment, clock: Clock) -> tuple[IntArray, tuple[str, ...]]:
    """Control mode index (N,) held without timeout (0 before the first message, zeros if absent), and the
    mode names: the trial marker's, else the mode messages' ``name`` by ``index`` when they name all of
    0 .. max(index, n_modes - 1)."""
    modes = seg.mode_names
    s = signal_stream(src, seg, "mode")
    if s is None:
        return np.zeros(clock.n, np.int64), modes
    c = s.dt.cols
    values = _scalar(s.dt, s.field, ("index", "data")).astype(np.int64)[s.idx]
    mode = rs.hold(s.ts, values, clock.grid, clock.snap, None, 0)
    if not modes and "name" in c and "index" in c:
        pairs = {int(i): str(n) for i, n in zip(np.asarray(c["index"]).tolist(), c["name"], strict=True)}
        nm = int(np.max(np.asarray(c["n_modes"]))) if "n_modes" in c else 0
        size = max(nm, max(pairs) + 1 if pairs else 0)
        if all(i in pairs for i in range(size)):
            modes = tuple(pairs[i] for i in range(size))
    return mode, modes


def extract_assistance(src: Source, seg: Segment, clock: Clock, goals: FloatArray) -> dict[str, object]:
    """The online assistance as logged: alpha, confidence, predicted goal g* (-1 where the message said it
    had none) and belief (N, G), each held without timeout; a signal logged as all-NaN / not-recorded is None.

    Raises:
        SchemaError: the belief has a different number of entries than the trial has goals.
    """
    s = signal_stream(src, seg, "assistance")
    if s is None:
        return {}
    c, grid, snap = s.dt.cols, clock.grid, clock.snap
    alpha = rs.hold(s.ts, np.asarray(c["alpha"], float)[s.idx], grid, snap, None, np.nan)
    conf = rs.hold(s.ts, np.asarray(c["confidence"], float)[s.idx], grid, snap, None, np.nan)
    pg = rs.hold(s.ts, np.asarray(c["predicted_goal"], np.int64)[s.idx], grid, snap, None, NOT_RECORDED_GOAL)
    out: dict[str, object] = {
        "alpha": None if np.all(np.isnan(alpha)) else alpha,
        "confidence": None if np.all(np.isnan(conf)) else conf,
        "predicted_goal": None if np.all(pg == NOT_RECORDED_GOAL) else np.where(pg == NOT_RECORDED_GOAL, -1, pg),
    }
    bel = _matrix(c["belief"], s.dt.count, f"{s.dt.topic} belief")[s.idx]
    if bel.shape[1]:
        if bel.shape[1] != goals.shape[0]:
            spec = src.signals.get("goals")
            where = f" (goals from {spec[5:]})" if isinstance(spec, str) and spec.startswith("file:") else ""
            raise SchemaError(
                f"{s.dt.topic}: belief has {bel.shape[1]} entries for {goals.shape[0]} goals{where}", src.rec.path
            )
        out["belief"] = rs.hold(s.ts, bel, grid, snap, None, np.nan)
    return out


def extract_commands(src: Source, seg: Segment, clock: Clock) -> dict[str, object]:
    """The autonomy command u_r and the executed command u_robot (N, 6), held with the command timeout."""
    out: dict[str, object] = {}
    for name, key in (("autonomy_cmd", "u_r"), ("robot_cmd", "u_robot")):
        s = signal_stream(src, seg, name)
        if s is not None:
            out[key] = rs.hold(s.ts, _twist_array(s.dt, s.field)[s.idx], clock.grid, clock.snap, clock.timeout)
    return out


def extract_joints(src: Source, seg: Segment, clock: Clock) -> dict[str, object]:
    """Joint positions (N, J) interpolated linearly, and the joint names of the trial's first message."""
    s = signal_stream(src, seg, "joints")
    if s is None:
        return {}
    pos = _matrix(_scalar(s.dt, s.field, ("position",)), s.dt.count, f"{s.dt.topic} position")[s.idx]
    out: dict[str, object] = {"joints": rs.interp_linear(s.ts, pos, clock.grid, clock.snap)}
    if "name" in s.dt.cols and len(s.idx):
        out["joint_names"] = tuple(_row(s.dt.cols["name"], int(s.idx[0])))
    return out


def extract_raw(src: Source, seg: Segment, clock: Clock) -> dict[str, object]:
    """The raw interface: axes (N, A) and buttons (N, K) held without timeout (0 before the first message)."""
    s = signal_stream(src, seg, "raw")
    if s is None:
        return {}
    dt, out = s.dt, dict[str, object]()
    empty = np.zeros((dt.count, 0))
    axes = _matrix(dt.cols.get("axes", empty), dt.count, f"{dt.topic} axes")[s.idx]
    buttons = _matrix(dt.cols.get("buttons", empty), dt.count, f"{dt.topic} buttons")[s.idx]
    if axes.shape[1]:
        out["raw_axes"] = rs.hold(s.ts, axes, clock.grid, clock.snap, None, 0.0)
    if buttons.shape[1]:
        out["raw_buttons"] = rs.hold(s.ts, buttons, clock.grid, clock.snap, None, 0.0)
    return out


def extract_body(src: Source, seg: Segment, clock: Clock) -> dict[str, object]:
    """BMI body signals (N, 8) interpolated linearly (field ``values`` or ``data``)."""
    s = signal_stream(src, seg, "body")
    if s is None:
        return {}
    vals = _matrix(_scalar(s.dt, s.field, ("values", "data")), s.dt.count, f"{s.dt.topic} values")[s.idx]
    return {"body": rs.interp_linear(s.ts, vals, clock.grid, clock.snap)}


def _timed_records(
    src: Source, seg: Segment, clock: Clock, signal: str, make: Callable[[float, str, str], R], columns: tuple[str, str]
) -> tuple[R, ...] | None:
    """The messages of a two-string `signal` as records ``make(t, a, b)`` at their times in the trial, in time
    order (records may share a time); None if the signal is not recorded."""
    s = signal_stream(src, seg, signal, dedupe=False)
    if s is None:
        return None
    a, b = s.dt.cols[columns[0]], s.dt.cols[columns[1]]
    return tuple(make(t, str(a[i]), str(b[i])) for t, i in zip(clock.rel(s.ts), s.idx.tolist(), strict=True))


def extract_events(src: Source, seg: Segment, clock: Clock) -> dict[str, object]:
    """Task events (kind, goal) at their times in the trial, in time order (records may share a time)."""
    events = _timed_records(src, seg, clock, "event", TrialEvent, ("kind", "goal"))
    return {} if events is None else {"events": events}


def extract_goal_changes(src: Source, seg: Segment, clock: Clock) -> tuple[GoalChange, ...] | None:
    """The participant's goal-change presses (from, to) at their times in the trial; None if not recorded."""
    return _timed_records(src, seg, clock, "goal_change", GoalChange, ("from_goal", "to_goal"))


def extract_human_predictions(src: Source, seg: Segment, clock: Clock) -> dict[str, object]:
    """Human observers' goal predictions (observer, goal) at their times in the trial."""
    guesses = _timed_records(src, seg, clock, "human_prediction", HumanPrediction, ("observer", "goal"))
    return {} if guesses is None else {"human_predictions": guesses}


def true_goal(
    clock: Clock, goal_names: tuple[str, ...], initial_goal: str, changes: tuple[GoalChange, ...]
) -> IntArray:
    """Index of the goal the participant is after at each step (-1 unknown): the initial goal, switched
    at each goal-change press (from ``snap`` before the press on)."""
    gindex = {g: i for i, g in enumerate(goal_names)}
    out = np.full(clock.n, gindex.get(initial_goal, -1), np.int64)
    tsec = clock.t
    for gc in changes:
        out[tsec >= gc.t - clock.snap / 1e9] = gindex.get(gc.to_goal, -1)
    return out


def build_trials(rec: Recording, topic_map: TopicMap, cfg: rs.ReplayConfig) -> list[Trial]:
    """Turn a decoded recording into trials on the analysis clock, one extractor per signal.

    Raises:
        SchemaError: a required topic is missing (named), or the data are inconsistent.
    """
    if rec.fmt == "harmonic":  # CSV run folders: their own assembly (sa_cli/replay/harmonic.py)
        if topic_map.name == "sa":  # the default map means the harmonic one for a HARMONIC run
            topic_map = load_topic_map("harmonic")
        return harmonic.build_trials(rec, topic_map, cfg)
    src = Source(rec, topic_map.resolve([i.topic for i in rec.infos]), cfg, topic_map)
    pts, px, pq = pose_samples(src)
    segs = segments(src, pts)
    from_file = file_goals(src)
    stem = rec.path.name if rec.path.is_dir() else rec.path.stem
    trials = []
    for k, seg in enumerate(segs):
        in_seg = (pts >= seg.start) & (pts <= seg.end)
        if not in_seg.any():
            warnings.warn(f"{rec.path}: trial {seg.trial_id or k} has no pose samples; skipped", stacklevel=2)
            continue
        sts = pts[in_seg]
        grid = sts if cfg.rate == 0 else rs.make_grid(seg.start, int(sts[-1]), cfg.rate)
        clock = Clock.of(grid, seg.start, cfg)
        x, q = extract_pose(sts, px[in_seg], pq[in_seg], clock)
        goal_names, goals = extract_goals(src, seg, from_file)
        u_h = extract_user_cmd(src, seg, clock, x, q)
        gripper = extract_gripper(src, seg, clock)
        mode, modes = extract_mode(src, seg, clock)
        kw = extract_assistance(src, seg, clock, goals)
        kw |= extract_commands(src, seg, clock)
        kw |= extract_joints(src, seg, clock)
        kw |= extract_raw(src, seg, clock)
        kw |= extract_body(src, seg, clock)
        kw |= extract_events(src, seg, clock)
        changes = extract_goal_changes(src, seg, clock)
        if changes is not None:
            kw["goal_changes"] = changes
        kw |= extract_human_predictions(src, seg, clock)
        trials.append(
            Trial.create(
                info=seg.info,
                trial_id=seg.trial_id or (stem if len(segs) == 1 else f"{stem}#{k}"),
                source=str(rec.path),
                start_ns=seg.start,
                t=clock.t,
                x=x,
                q=q,
                u_h=u_h,
                gripper=gripper,
                mode=mode,
                goals=goals,
                goal_names=goal_names,
                true_goal=true_goal(clock, goal_names, seg.info.initial_goal, changes or ()),
                mode_names=modes,
                **kw,
            )
        )
    return trials


def map_summary(tm: TopicMap) -> str:
    """A JSON line describing a map (for manifests and `sa log info --json`)."""
    return json.dumps({"name": tm.name, "source": str(tm.source) if tm.source else None, "signals": tm.signals})
