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
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from sa_cli.config import load_toml
from sa_cli.errors import ConfigError, SchemaError
from sa_cli.replay import resample as rs
from sa_cli.replay.reader import DecodedTopic, Recording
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


@dataclass(frozen=True)
class TopicMap:
    """A parsed topic map (see the module docstring for the TOML syntax)."""

    name: str
    signals: dict[str, Any]
    defaults: dict[str, Any] = field(default_factory=dict)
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

    def resolve(self, topics: list[str]) -> dict[str, Any]:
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
        out = {}
        for k, v in self.signals.items():
            if robot is not None:
                if isinstance(v, str):
                    v = v.replace("{robot}", robot)
                elif isinstance(v, dict):
                    v = {kk: (vv.replace("{robot}", robot) if isinstance(vv, str) else vv) for kk, vv in v.items()}
            out[k] = v
        return out

    def topics_needed(self, topics: list[str]) -> set[str]:
        """Topics this map reads from a recording with the given topics."""
        out = set()
        for v in self.resolve(topics).values():
            t = v.get("topic") if isinstance(v, dict) else v
            if isinstance(t, str) and t.startswith("/"):
                out.add(t)
        return out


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
    signals = dict(doc.get("signals", {}))
    unknown = set(signals) - set(SIGNALS)
    if unknown:
        raise ConfigError(f"unknown signal(s) {', '.join(sorted(unknown))} (known: {', '.join(SIGNALS)})", path)
    if "pose" not in signals:
        raise ConfigError("topic map must name the pose signal", path)
    info_fields = {f.name for f in fields(TrialInfo)}
    defaults = dict(doc.get("defaults", {}))
    if set(defaults) - info_fields:
        raise ConfigError(f"unknown [defaults] key(s): {', '.join(sorted(set(defaults) - info_fields))}", path)
    for k, v in list(signals.items()):
        if isinstance(v, str) and v.startswith("file:"):
            # a map's goals file lies beside the map (or below it): a shared map cannot read other files
            signals[k] = f"file:{confined(path.parent, v[5:], f'signal {k}: file', path)}"
        elif not isinstance(v, (str, dict)):
            raise ConfigError(f"signal {k}: expected a topic string or a table", path)
    pattern = str(head.get("robot_pattern", ""))
    if pattern:
        try:
            compiled = re.compile(pattern)
        except re.error as exc:
            raise ConfigError(f"robot_pattern {pattern!r} is not a valid regular expression: {exc}", path) from None
        if "robot" not in compiled.groupindex:
            raise ConfigError(f"robot_pattern {pattern!r} needs a named group (?P<robot>...)", path)
    return TopicMap(
        str(head.get("name", path.stem)),
        signals,
        defaults,
        head.get("robot"),
        str(head.get("robot_pattern", "")),
        path,
        text,
    )


# --------------------------------------------------------------------------------------------- goals


def load_goals_file(path: str | Path) -> tuple[tuple[str, ...], np.ndarray]:
    """Goals from a TOML file: ``[[goal]] name = "cup"  position = [x, y, z]  orientation = [qx, qy, qz, qw]``.

    Raises:
        ConfigError: missing file or bad entries.
    """
    path = Path(path)
    doc = load_toml(path, "goals file")
    entries = doc.get("goal", [])
    if not isinstance(entries, list) or not entries:
        raise ConfigError("goals file needs [[goal]] entries with name and position", path)
    names, rows = [], []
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


def _spec(v: Any) -> tuple[str, str]:
    if isinstance(v, dict):
        return str(v.get("topic", "")), str(v.get("field", ""))
    return str(v), ""


def _prefix(dt: DecodedTopic, field_: str, leaf: str, candidates: tuple[str, ...]) -> str:
    cands = ((field_ + ".") if field_ else "",) if field_ else candidates
    for p in cands:
        if f"{p}{leaf}" in dt.cols:
            return p
    raise SchemaError(f"topic {dt.topic} ({dt.msgtype}) has no field {field_ + '.' if field_ else ''}{leaf}")


def _pose_arrays(dt: DecodedTopic, field_: str) -> tuple[np.ndarray, np.ndarray]:
    c = dt.cols
    try:
        p = _prefix(dt, field_, "position.x", ("pose.", "", "pose.pose."))
        x = np.stack([c[f"{p}position.{a}"] for a in "xyz"], axis=1).astype(float)
        q = np.stack([c[f"{p}orientation.{a}"] for a in "xyzw"], axis=1).astype(float)
    except SchemaError:
        p = _prefix(dt, field_, "translation.x", ("transform.", ""))
        x = np.stack([c[f"{p}translation.{a}"] for a in "xyz"], axis=1).astype(float)
        q = np.stack([c[f"{p}rotation.{a}"] for a in "xyzw"], axis=1).astype(float)
    return x, q


def _twist_array(dt: DecodedTopic, field_: str) -> np.ndarray:
    p = _prefix(dt, field_, "linear.x", ("twist.", "", "twist.twist."))
    c = dt.cols
    return np.stack([c[f"{p}{k}.{a}"] for k in ("linear", "angular") for a in "xyz"], axis=1).astype(float)


def _scalar(dt: DecodedTopic, field_: str, candidates: tuple[str, ...]) -> np.ndarray:
    for name in (field_,) if field_ else candidates:
        if name in dt.cols:
            return np.asarray(dt.cols[name])
    raise SchemaError(f"topic {dt.topic} ({dt.msgtype}) has none of the fields {', '.join((field_,) or candidates)}")


def _matrix(value: Any, n: int, what: str) -> np.ndarray:
    if isinstance(value, np.ndarray) and value.ndim == 2:
        return value.astype(float)
    rows = [np.asarray(v, float).reshape(-1) for v in value]
    widths = {r.shape[0] for r in rows}
    if len(widths) > 1:
        w = max(widths)
        warnings.warn(f"{what}: rows of varying length, padded with NaN to {w}", stacklevel=3)
        return np.array([np.r_[r, np.full(w - r.shape[0], np.nan)] for r in rows])
    return np.stack(rows) if rows else np.zeros((n, 0))


# --------------------------------------------------------------------------------------- trial assembly


def _info_from_row(cols: dict[str, Any], i: int) -> tuple[TrialInfo, str, tuple[str, ...]]:
    def s(k: str) -> str:
        return str(cols[k][i]) if k in cols else ""

    info = TrialInfo(
        study=s("study"),
        subject=s("subject"),
        group=s("group") or "uninjured",
        interface=s("interface") or "joystick3",
        task=s("task"),
        trial=int(cols.get("trial", [0] * (i + 1))[i]),
        stage=s("stage") or "teleop",
        assistance=s("assistance") or "none",
        change_of_intent=bool(cols.get("change_of_intent", [False] * (i + 1))[i]),
        goal_names=tuple(cols["goal_names"][i]) if "goal_names" in cols else (),
        initial_goal=s("initial_goal"),
        schema_version=int(cols.get("schema_version", [1] * (i + 1))[i]),
    )
    modes = tuple(cols["mode_names"][i]) if "mode_names" in cols else ()
    return info, s("trial_id"), modes


def _filename_info(pattern: str, path: Path, defaults: dict[str, Any]) -> TrialInfo:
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
    values: dict[str, Any] = dict(defaults)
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
        values["goal_names"] = tuple(values["goal_names"])
    return TrialInfo(**values)


def build_trials(rec: Recording, topic_map: TopicMap, cfg: rs.ReplayConfig) -> list[Trial]:
    """Turn a decoded recording into trials on the analysis clock.

    Raises:
        SchemaError: a required topic is missing (named), or the data are inconsistent.
    """
    if rec.fmt == "harmonic":  # CSV run folders: their own assembly (sa_cli/replay/harmonic.py)
        from sa_cli.replay.harmonic import build_trials as build_harmonic

        return build_harmonic(rec, topic_map, cfg)
    sig = topic_map.resolve([i.topic for i in rec.infos])
    present = {i.topic for i in rec.infos}
    src = str(rec.path)

    def topic_of(name: str) -> tuple[DecodedTopic | None, str]:
        v = sig.get(name)
        if v is None:
            return None, ""
        t, f = _spec(v)
        if not t.startswith("/"):
            return None, f
        return rec.topics.get(t), f

    pose_t, pose_f = topic_of("pose")
    if pose_t is None or pose_t.count == 0:
        t, _ = _spec(sig["pose"])
        why = "is missing" if t not in present else "has no decodable messages"
        raise SchemaError(f"required topic {t} (end-effector pose) {why}", rec.path)

    def times(dt: DecodedTopic) -> np.ndarray:
        return dt.stamps(cfg.time_source)

    def cleaned(dt: DecodedTopic, dedupe: bool = True) -> tuple[np.ndarray, np.ndarray]:
        ts = times(dt)
        if dedupe:  # sampled streams: one value per time
            idx = rs.clean_times(ts, f"{rec.path}: {dt.topic}")
        else:  # discrete records (events, presses, predictions) may share a time
            idx = np.argsort(ts, kind="stable")
        return ts[idx], idx

    pts, pidx = cleaned(pose_t)
    px, pq = _pose_arrays(pose_t, pose_f)
    px, pq = px[pidx], pq[pidx]

    # Segments: one per /sa/trial message (or the whole recording).
    trial_spec = sig.get("trial")
    trial_t, _ = topic_of("trial")
    segs: list[tuple[int, int, TrialInfo, str, tuple[str, ...]]] = []
    if trial_t is not None and trial_t.count:
        ts = times(trial_t)
        order = np.argsort(ts, kind="stable")
        for j, i in enumerate(order.tolist()):
            end = int(ts[order[j + 1]]) - 1 if j + 1 < len(order) else int(max(pts.max(), ts.max()))
            info, tid, modes = _info_from_row(trial_t.cols, i)
            segs.append((int(ts[i]), end, info, tid, modes))
    else:
        if isinstance(trial_spec, str) and trial_spec.startswith("filename:"):
            info = _filename_info(trial_spec[len("filename:") :], rec.path, topic_map.defaults)
        else:
            info = TrialInfo(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in topic_map.defaults.items()})
        segs.append((int(pts[0]), int(pts[-1]), info, "", ()))

    # Goals.
    goals_spec = sig.get("goals")
    file_goals: tuple[tuple[str, ...], np.ndarray] | None = None
    if isinstance(goals_spec, str) and goals_spec.startswith("file:"):
        file_goals = load_goals_file(goals_spec[5:])
    goals_t, _ = topic_of("goals")

    stem = rec.path.name if rec.path.is_dir() else rec.path.stem
    trials = []
    for k, (start, end, info, tid, modes) in enumerate(segs):
        in_seg = (pts >= start) & (pts <= end)
        if not in_seg.any():
            warnings.warn(f"{rec.path}: trial {tid or k} has no pose samples; skipped", stacklevel=2)
            continue
        sts, sx, sq = pts[in_seg], px[in_seg], pq[in_seg]
        grid = sts if cfg.rate == 0 else rs.make_grid(start, int(sts[-1]), cfg.rate)
        n = grid.shape[0]
        snap = cfg.snap_ns
        timeout = int(round(cfg.command_timeout * 1e9))

        def seg_stream(
            name: str, start: int = start, end: int = end, dedupe: bool = True
        ) -> tuple[DecodedTopic | None, np.ndarray, np.ndarray, str]:
            dt, f = topic_of(name)
            if dt is None or dt.count == 0:
                return None, np.zeros(0, np.int64), np.zeros(0, np.int64), f
            ts, idx = cleaned(dt, dedupe)
            sel = (ts >= start) & (ts <= end)
            if not sel.any():
                return None, np.zeros(0, np.int64), np.zeros(0, np.int64), f
            return dt, ts[sel], idx[sel], f

        x = rs.interp_linear(sts, sx, grid, snap)
        q = rs.slerp(sts, sq, grid, snap)

        # Goals of this trial.
        if file_goals is not None:
            goal_names, goals = file_goals
        elif goals_t is not None and goals_t.count:
            gts = times(goals_t)
            cand = np.flatnonzero(gts <= end)
            i = int(cand[np.argmax(gts[cand])]) if cand.size else 0
            goal_names = tuple(goals_t.cols["names"][i])
            c = goals_t.cols
            keys = [f"poses.position.{a}" for a in "xyz"] + [f"poses.orientation.{a}" for a in "xyzw"]
            if isinstance(c[keys[0]], np.ndarray) and c[keys[0]].ndim == 2:
                goals = np.stack([np.asarray(c[key][i], float) for key in keys], axis=1)
            else:
                goals = np.stack([np.asarray(c[key][i], float).reshape(-1) for key in keys], axis=1)
            goals = goals.reshape(-1, 7)
        else:
            goal_names, goals = (), np.zeros((0, 7))
        gindex = {g: i for i, g in enumerate(goal_names)}

        kw: dict[str, Any] = {}
        user_spec = sig.get("user_cmd")
        if isinstance(user_spec, str) and user_spec == "derive:ee_velocity":
            u_h = rs.ee_velocity((grid - start) / 1e9, x, q) if n > 1 else np.zeros((n, 6))
        elif isinstance(user_spec, str) and user_spec.startswith("derive:"):
            raise SchemaError(f"unknown derivation {user_spec!r} (known: derive:ee_velocity)", topic_map.source)
        else:
            dt, ts, idx, f = seg_stream("user_cmd")
            u_h = rs.hold(ts, _twist_array(dt, f)[idx], grid, snap, timeout) if dt is not None else np.zeros((n, 6))

        dt, ts, idx, f = seg_stream("gripper")
        gripper = (
            rs.hold(ts, _scalar(dt, f, ("velocity", "data")).astype(float)[idx], grid, snap, timeout)
            if dt is not None
            else np.zeros(n)
        )
        dt, ts, idx, f = seg_stream("mode")
        if dt is not None:
            mode = rs.hold(ts, _scalar(dt, f, ("index", "data")).astype(np.int64)[idx], grid, snap, None, 0)
            if not modes and "name" in dt.cols and "index" in dt.cols:
                pairs = {int(i): str(s) for i, s in zip(dt.cols["index"], dt.cols["name"], strict=True)}
                nm = int(np.max(dt.cols.get("n_modes", [0]))) if "n_modes" in dt.cols else 0
                size = max(nm, max(pairs) + 1 if pairs else 0)
                if all(i in pairs for i in range(size)):
                    modes = tuple(pairs[i] for i in range(size))
        else:
            mode = np.zeros(n, np.int64)

        dt, ts, idx, _ = seg_stream("assistance")
        if dt is not None:
            c = dt.cols
            alpha = rs.hold(ts, np.asarray(c["alpha"], float)[idx], grid, snap, None, np.nan)
            conf = rs.hold(ts, np.asarray(c["confidence"], float)[idx], grid, snap, None, np.nan)
            pg = rs.hold(ts, np.asarray(c["predicted_goal"], np.int64)[idx], grid, snap, None, NOT_RECORDED_GOAL)
            kw["alpha"] = None if np.all(np.isnan(alpha)) else alpha
            kw["confidence"] = None if np.all(np.isnan(conf)) else conf
            kw["predicted_goal"] = (
                None if np.all(pg == NOT_RECORDED_GOAL) else np.where(pg == NOT_RECORDED_GOAL, -1, pg)
            )
            bel = _matrix(c["belief"], dt.count, f"{dt.topic} belief")[idx]
            if bel.shape[1]:
                if bel.shape[1] != goals.shape[0]:
                    where = f" (goals from {goals_spec[5:]})" if file_goals is not None else ""
                    raise SchemaError(
                        f"{dt.topic}: belief has {bel.shape[1]} entries for {goals.shape[0]} goals{where}", rec.path
                    )
                kw["belief"] = rs.hold(ts, bel, grid, snap, None, np.nan)
        for name, key in (("autonomy_cmd", "u_r"), ("robot_cmd", "u_robot")):
            dt, ts, idx, f = seg_stream(name)
            if dt is not None:
                kw[key] = rs.hold(ts, _twist_array(dt, f)[idx], grid, snap, timeout)
        dt, ts, idx, f = seg_stream("joints")
        if dt is not None:
            pos = _matrix(_scalar(dt, f, ("position",)), dt.count, f"{dt.topic} position")[idx]
            kw["joints"] = rs.interp_linear(ts, pos, grid, snap)
            if "name" in dt.cols and len(idx):
                kw["joint_names"] = tuple(dt.cols["name"][idx[0]])
        dt, ts, idx, f = seg_stream("raw")
        if dt is not None:
            axes = _matrix(dt.cols.get("axes", np.zeros((dt.count, 0))), dt.count, f"{dt.topic} axes")[idx]
            buttons = _matrix(dt.cols.get("buttons", np.zeros((dt.count, 0))), dt.count, f"{dt.topic} buttons")[idx]
            if axes.shape[1]:
                kw["raw_axes"] = rs.hold(ts, axes, grid, snap, None, 0.0)
            if buttons.shape[1]:
                kw["raw_buttons"] = rs.hold(ts, buttons, grid, snap, None, 0.0)
        dt, ts, idx, f = seg_stream("body")
        if dt is not None:
            vals = _matrix(_scalar(dt, f, ("values", "data")), dt.count, f"{dt.topic} values")[idx]
            kw["body"] = rs.interp_linear(ts, vals, grid, snap)

        def rel(ns: np.ndarray, start: int = start) -> list[float]:
            return ((ns - start) / 1e9).tolist()

        dt, ts, idx, _ = seg_stream("event", dedupe=False)
        if dt is not None:
            kw["events"] = tuple(
                TrialEvent(t, str(dt.cols["kind"][i]), str(dt.cols["goal"][i]))
                for t, i in zip(rel(ts), idx.tolist(), strict=True)
            )
        dt, ts, idx, _ = seg_stream("goal_change", dedupe=False)
        changes: list[GoalChange] = []
        if dt is not None:
            changes = [
                GoalChange(t, str(dt.cols["from_goal"][i]), str(dt.cols["to_goal"][i]))
                for t, i in zip(rel(ts), idx.tolist(), strict=True)
            ]
            kw["goal_changes"] = tuple(changes)
        dt, ts, idx, _ = seg_stream("human_prediction", dedupe=False)
        if dt is not None:
            kw["human_predictions"] = tuple(
                HumanPrediction(t, str(dt.cols["observer"][i]), str(dt.cols["goal"][i]))
                for t, i in zip(rel(ts), idx.tolist(), strict=True)
            )

        tsec = (grid - start) / 1e9
        true_goal = np.full(n, gindex.get(info.initial_goal, -1), np.int64)
        for gc in changes:
            true_goal[tsec >= gc.t - snap / 1e9] = gindex.get(gc.to_goal, -1)

        trial_id = tid or (stem if len(segs) == 1 else f"{stem}#{k}")
        trials.append(
            Trial.create(
                info=info,
                trial_id=trial_id,
                source=src,
                start_ns=int(start),
                t=tsec,
                x=x,
                q=q,
                u_h=u_h,
                gripper=gripper,
                mode=mode,
                goals=goals,
                goal_names=goal_names,
                true_goal=true_goal,
                mode_names=modes,
                **kw,
            )
        )
    return trials


def map_summary(tm: TopicMap) -> str:
    """A JSON line describing a map (for manifests and `sa log info --json`)."""
    return json.dumps({"name": tm.name, "source": str(tm.source) if tm.source else None, "signals": tm.signals})
