"""The logic behind `sa log info|convert|export` (the command module only parses and prints)."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, TypedDict

import numpy as np
import pandas as pd

from sa_cli.data import IntArray, JsonDict
from sa_cli.errors import ConfigError, LogFormatError, SaError
from sa_cli.outputs import atomic_path, atomic_paths, check_writable, write_table
from sa_cli.parallel import ExecutorConfig, Progress
from sa_cli.replay import bag2csv
from sa_cli.replay.load import AUTO, LoadOptions, load_many, load_trials
from sa_cli.replay.mcap_io import OutTopic, write_mcap
from sa_cli.replay.msgs import convert_obj
from sa_cli.replay.reader import TypeResolver, detect_format, expand_paths, open_recording, topic_info
from sa_cli.replay.recording import Recording
from sa_cli.replay.topics import TopicMap, auto_map, load_topic_map
from sa_cli.replay.trial import Trial

if TYPE_CHECKING:
    from rosbags.interfaces.typing import Typesdict
    from rosbags.typesys.store import Typestore

    from sa_cli.replay.mcap_io import RawTopic

FORMATS = ("mcap", "rosbag1", "rosbag2")


# ------------------------------------------------------------------------------------------------ info


def recording_info(
    path: str | Path,
    options: LoadOptions | None = None,
) -> JsonDict:
    """What `sa log info` reports for one recording.

    Its trials are read with `options` (`LoadOptions`); with their topic map ``auto`` (the default) the
    built-in map that fits the topics, and no trials (no error) when none fits.

    Returns:
        dict with path, format, topics (type, count read, declared, rate, first/last time), duration_s,
        schema_version, trials (id, metadata, steps, duration) and problems.

    Raises:
        LogFormatError: the container cannot be read at all.
    """
    path = Path(path)
    csv_topics: dict[str, bag2csv.CsvTopic] = {}
    raws: list[RawTopic] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if detect_format(path) == "bag2csv":  # parsed once, for the counts and the per-column types
            csv_topics, _ = bag2csv.read_folder(path)
            fmt = "bag2csv"
            problems = [p for ct in csv_topics.values() for p in ct.problems]
        else:
            fmt, raws, problems = open_recording(path)
    problems = list(problems)
    infos = [topic_info(rt) for rt in raws] + [bag2csv.topic_info(ct) for ct in csv_topics.values()]
    firsts = [i.first_ns for i in infos if i.first_ns is not None]
    lasts = [i.last_ns for i in infos if i.last_ns is not None]
    topics: list[JsonDict] = [
        {
            "topic": i.topic,
            "type": i.msgtype,
            "encoding": i.encoding,
            "count": i.count,
            "declared": i.declared,
            "rate_hz": None if i.rate_hz is None else round(i.rate_hz, 3),
            "start_s": None if i.first_ns is None else i.first_ns / 1e9,
            "end_s": None if i.last_ns is None else i.last_ns / 1e9,
        }
        for i in infos
    ]
    out: JsonDict = {
        "path": str(path),
        "format": fmt,
        "topics": topics,
        "messages": sum(i.count for i in infos),
        "duration_s": (max(lasts) - min(firsts)) / 1e9 if firsts else 0.0,
        "schema_version": None,
        "map": None,
        "trials": [],
        "problems": problems,
    }
    if csv_topics:
        out["clock"] = _add_csv_columns(path, topics, csv_topics)
    names = [i.topic for i in infos]
    options = options or LoadOptions()
    given = options.topic_map
    map_name = auto_map(names) if isinstance(given, str) and given in (AUTO, "") else given
    if map_name is not None:
        out["map"] = map_name.name if isinstance(map_name, TopicMap) else str(map_name)
        try:
            with warnings.catch_warnings(record=True) as more:
                warnings.simplefilter("always")
                trials = load_trials(path, options.replace(topic_map=map_name))
            caught.extend(more)
            out["trials"] = [trial_summary(t) for t in trials]
            if trials:
                out["schema_version"] = trials[0].info.schema_version if map_name == "sa" else None
        except SaError as exc:
            problems.append(f"trials: {exc.message}")
    for w in caught:
        text = str(w.message).removeprefix(f"{path}: ")
        if text not in problems and not any(text.endswith(p) for p in problems):
            problems.append(text)
    return out


def _add_csv_columns(path: Path, topics: list[JsonDict], csv_topics: dict[str, bag2csv.CsvTopic]) -> JsonDict:
    """bag2csv: each topic's columns with their inferred types (added to `topics`), and the two clocks
    (returned; docs/log-format.md)."""
    for entry in topics:
        ct = csv_topics[str(entry["topic"])]
        entry["file"] = ct.path.name
        entry["columns"] = [{"name": c.name or c.csv_name, "csv": c.csv_name, "type": c.kind} for c in ct.columns]
    rec = Recording(path, "bag2csv", {t: ct.decoded for t, ct in csv_topics.items()}, [])
    start = bag2csv.bag_start_ns(rec)
    kind = bag2csv.log_clock(rec)
    return {
        "log_clock": kind,
        "log": {
            "relative": "rosbagTimestamp: seconds since the bag's start (start_s, end_s, log_ns)",
            "absolute": "rosbagTimestamp: since 1970 (start_s, end_s, log_ns)",
        }.get(kind, f"rosbagTimestamp: {kind}"),
        "header": "secs/nsecs: absolute (since 1970)",
        "header_topics": sorted(t for t, ct in csv_topics.items() if bag2csv.header_stamps(ct.decoded) is not None),
        "bag_start_ns": start,
        "bag_start_note": "relative clock: median(header stamp - rosbagTimestamp), None without header stamps; "
        "absolute clock: the first log time",
    }


def trial_summary(t: Trial) -> JsonDict:
    """One trial's id, metadata and size, for info output."""
    i = t.info
    return {
        "trial_id": t.trial_id,
        "study": i.study,
        "subject": i.subject,
        "group": i.group,
        "interface": i.interface,
        "task": i.task,
        "trial": i.trial,
        "stage": i.stage,
        "assistance": i.assistance,
        "change_of_intent": i.change_of_intent,
        "goals": list(t.goal_names),
        "n_steps": t.n_steps,
        "duration_s": round(t.duration, 6),
        "mode_switches": int(np.count_nonzero(np.diff(t.mode))) if t.n_steps else 0,
    }


# --------------------------------------------------------------------------------------------- convert


class ConvertResult(TypedDict):
    """What `convert` wrote: the output, its format, topics and messages written, topics skipped, problems."""

    output: str
    format: str
    topics: int
    messages: int
    skipped: list[str]
    problems: list[str]


def convert(
    src: str | Path, dst: str | Path, to: str, force: bool = False, storage: str = "mcap"
) -> ConvertResult:
    """Convert a recording to another container, keeping every decodable topic.

    CDR and ROS1 payloads are translated with rosbags (`cdr_to_ros1` / `ros1_to_cdr`); topics whose
    type is unknown, or whose encoding is not CDR/ROS1 (JSON), are kept only when writing MCAP.

    Returns:
        dict with the output path, topics and messages written, and topics skipped.

    Raises:
        ConfigError: unknown target format.
        OutputExistsError: `dst` exists and not `force`.
        LogFormatError: unreadable input.
    """
    if to not in FORMATS:
        raise ConfigError(f"unknown target format {to!r} (mcap, rosbag1, rosbag2)")
    if detect_format(Path(src)) == "bag2csv":
        raise LogFormatError(
            "a bag2csv folder cannot be converted: its CSVs carry no message types to serialize "
            "(every sa command reads the folder as it is; `sa log export` writes its trials as a table)",
            src,
        )
    if detect_format(Path(src)) == "harmonic":
        raise LogFormatError(
            "a HARMONIC run cannot be converted: its CSVs carry no message types to serialize "
            "(every sa command reads the run folder as it is; `sa log export` writes its trial as a table)",
            src,
        )
    dst = Path(dst)
    check_writable(dst, force)
    dst.parent.mkdir(parents=True, exist_ok=True)
    _, raws, problems = open_recording(src)
    resolver = TypeResolver()
    rv_out = 1 if to == "rosbag1" else 2
    written: list[_Written] = []  # (tc, buf, starts, msgdef, md5)
    skipped: list[str] = []
    mcap_raw: list[OutTopic] = []
    for rt in raws:
        if rt.encoding not in ("cdr", "ros1"):
            if to == "mcap":
                starts = np.r_[0, np.cumsum(rt.lengths)]
                mcap_raw.append(
                    OutTopic(
                        rt.topic,
                        rt.msgtype,
                        rt.schema,
                        rt.log_ns,
                        b"".join(rt.payloads()),
                        starts,
                        rt.schema_encoding,
                        rt.encoding,
                        rt.metadata,
                    )
                )
            else:
                skipped.append(f"{rt.topic} ({rt.encoding} encoding)")
            continue
        try:
            rv_in, mt, _ = resolver.resolve(rt)
        except KeyError:
            skipped.append(f"{rt.topic} (unknown type {rt.msgtype})")
            continue
        store_in = resolver.store(rv_in)
        payloads = rt.payloads()
        if rv_in != rv_out:
            store_out = resolver.store(rv_out)
            if mt not in store_out.fielddefs:
                store_out = resolver._own_store(rv_out)
                store_out.register({k: v for k, v in _types_of(store_in, mt).items() if k not in store_out.fielddefs})
            de = store_in.deserialize_ros1 if rv_in == 1 else store_in.deserialize_cdr
            ser = store_out.serialize_ros1 if rv_out == 1 else store_out.serialize_cdr
            try:
                payloads = [bytes(ser(convert_obj(de(p, mt), store_out, mt), mt)) for p in payloads]
            except Exception as exc:
                raise LogFormatError(f"{rt.topic}: cannot convert messages: {exc}", src) from None
        else:
            store_out = store_in
        starts = np.zeros(len(payloads) + 1, np.int64)
        np.cumsum([len(p) for p in payloads], out=starts[1:])
        text, md5 = store_out.generate_msgdef(mt, ros_version=rv_out)
        if to != "rosbag1":
            text = store_out.generate_msgdef(mt, ros_version=2)[0]
        tc = _ConvTopic(rt.topic, mt, rt.log_ns, store_out)
        written.append((tc, b"".join(payloads), starts, text, md5))
    if to == "mcap":
        outs = [OutTopic(tc.topic, tc.msgtype, text, tc.log_ns, buf, st) for tc, buf, st, text, _ in written]
        with atomic_path(dst, force) as tmp:
            write_mcap(tmp, outs + mcap_raw)
    else:
        _write_bag(dst, written, to, storage, force)
    return {
        "output": str(dst),
        "format": to,
        "topics": len(written) + len(mcap_raw),
        "messages": int(sum(tc.log_ns.shape[0] for tc, *_ in written) + sum(o.log_ns.shape[0] for o in mcap_raw)),
        "skipped": skipped,
        "problems": problems,
    }


@dataclass
class _ConvTopic:
    """A topic being converted: name, type, log times and the typestore that knows its type."""

    topic: str
    msgtype: str
    log_ns: IntArray
    store: Typestore


_Written = tuple[_ConvTopic, bytes, IntArray, str, str]  # a converted topic: (topic, buffer, starts, msgdef, md5)


def _types_of(store: Typestore, mt: str) -> Typesdict:
    """A type and every type it depends on, as field definitions (for registering elsewhere)."""
    out: Typesdict = {}
    todo = [mt]
    while todo:
        name = todo.pop()
        if name in out:
            continue
        consts, fields_ = store.fielddefs[name]
        out[name] = (consts, fields_)
        for _, desc in fields_:
            node, arg = int(desc[0]), desc[1]
            if node == 2 and isinstance(arg, str):  # a message field
                todo.append(arg)
            elif node in (3, 4) and isinstance(arg, tuple) and isinstance(arg[0], tuple):  # array / sequence
                elem = arg[0]
                if int(elem[0]) == 2 and isinstance(elem[1], str):  # ... of messages
                    todo.append(elem[1])
    return out


def _write_bag(dst: Path, written: list[_Written], to: str, storage: str, force: bool) -> None:
    import shutil
    import tempfile

    items = sorted(
        ((ns, k, i) for k, (tc, *_rest) in enumerate(written) for i, ns in enumerate(tc.log_ns.tolist())),
    )
    if to == "rosbag1":
        from rosbags.rosbag1 import Writer

        tmp = dst.with_name(f".{dst.name}.tmp.bag")
        if tmp.exists():
            tmp.unlink()
        with Writer(tmp) as w:
            conns = [w.add_connection(tc.topic, tc.msgtype, msgdef=text, md5sum=md5) for tc, _, _, text, md5 in written]
            for ns, k, i in items:
                _, buf, st, _, _ = written[k]
                w.write(conns[k], ns, buf[st[i] : st[i + 1]])
        tmp.replace(dst)
        return
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    parent = Path(tempfile.mkdtemp(prefix=f".{dst.name}.", dir=dst.parent))
    try:
        tmp = parent / dst.name
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        with Writer2(tmp, version=9, storage_plugin=plugin) as w:
            conns = [w.add_connection(tc.topic, tc.msgtype, typestore=tc.store) for tc, *_ in written]
            for ns, k, i in items:
                _, buf, st, _, _ = written[k]
                w.write(conns[k], ns, buf[st[i] : st[i + 1]])
        if dst.exists():
            shutil.rmtree(dst) if dst.is_dir() else dst.unlink()
        tmp.replace(dst)
    finally:
        shutil.rmtree(parent, ignore_errors=True)


# ---------------------------------------------------------------------------------------------- export


STEP_COLUMNS = [
    "trial_id",
    "source",
    "study",
    "subject",
    "group",
    "interface",
    "task",
    "trial",
    "stage",
    "assistance",
    "change_of_intent",
    "step",
    "t",
    "x",
    "y",
    "z",
    "qx",
    "qy",
    "qz",
    "qw",
    "vx",
    "vy",
    "vz",
    "wx",
    "wy",
    "wz",
    "gripper",
    "mode",
    "mode_name",
    "true_goal",
    "true_goal_name",
]
GOAL_COLUMNS = ["trial_id", "goal", "name", "x", "y", "z", "qx", "qy", "qz", "qw"]


def steps_table(trials: Sequence[Trial]) -> pd.DataFrame:
    """One row per trial x step with the columns of `STEP_COLUMNS` (+ optional recorded streams).

    Optional columns appear when any trial has the stream (NaN elsewhere): alpha, confidence,
    predicted_goal, belief_<k>, ur_* (u_r), robot_* (u_robot), joint_<k>.
    """
    frames = []
    twist = ("vx", "vy", "vz", "wx", "wy", "wz")
    for tr in trials:
        n, i = tr.n_steps, tr.info
        d: dict[str, object] = {
            "trial_id": [tr.trial_id] * n,
            "source": [tr.source] * n,
            "study": [i.study] * n,
            "subject": [i.subject] * n,
            "group": [i.group] * n,
            "interface": [i.interface] * n,
            "task": [i.task] * n,
            "trial": np.full(n, i.trial),
            "stage": [i.stage] * n,
            "assistance": [i.assistance] * n,
            "change_of_intent": np.full(n, i.change_of_intent),
            "step": np.arange(n),
            "t": tr.t,
        }
        for k, c in enumerate("xyz"):
            d[c] = tr.x[:, k]
        for k, c in enumerate(("qx", "qy", "qz", "qw")):
            d[c] = tr.q[:, k]
        for k, c in enumerate(twist):
            d[c] = tr.u_h[:, k]
        d["gripper"] = tr.gripper
        d["mode"] = tr.mode
        mn = tr.mode_names
        d["mode_name"] = [mn[m] if 0 <= m < len(mn) else "" for m in tr.mode.tolist()]
        d["true_goal"] = tr.true_goal
        d["true_goal_name"] = [tr.goal_names[g] if g >= 0 else "" for g in tr.true_goal.tolist()]
        if tr.alpha is not None:
            d["alpha"] = tr.alpha
        if tr.confidence is not None:
            d["confidence"] = tr.confidence
        if tr.predicted_goal is not None:
            d["predicted_goal"] = tr.predicted_goal
        if tr.belief is not None:
            for k in range(tr.belief.shape[1]):
                d[f"belief_{k}"] = tr.belief[:, k]
        for name, arr in (("ur", tr.u_r), ("robot", tr.u_robot)):
            if arr is not None:
                for k, c in enumerate(twist):
                    d[f"{name}_{c}"] = arr[:, k]
        if tr.joints is not None:
            for k in range(tr.joints.shape[1]):
                d[f"joint_{k}"] = tr.joints[:, k]
        frames.append(pd.DataFrame(d))
    if not frames:
        return pd.DataFrame({c: [] for c in STEP_COLUMNS})
    return pd.concat(frames, ignore_index=True)


def goals_table(trials: Sequence[Trial]) -> pd.DataFrame:
    """One row per trial x candidate goal: trial_id, goal (index), name, x, y, z, qx, qy, qz, qw."""
    rows = []
    for tr in trials:
        for g in range(tr.n_goals):
            rows.append([tr.trial_id, g, tr.goal_names[g], *tr.goals[g].tolist()])
    return pd.DataFrame(rows, columns=GOAL_COLUMNS)


def goals_path(out: Path) -> Path:
    """``trials.parquet`` -> ``trials.goals.parquet`` (same suffix)."""
    return out.with_name(f"{out.stem}.goals{out.suffix}")


@dataclass
class ExportResult:
    """Outcome of an export: files written, trials/rows, and the recordings that failed."""

    out: str
    goals: str
    recordings: int
    trials: int
    rows: int
    failures: list[tuple[str, str]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def export(
    paths: Sequence[str | Path],
    out: str | Path,
    options: LoadOptions | None = None,
    *,
    force: bool = False,
    on_progress: Progress | None = None,
    workers: int = 1,
    executor: ExecutorConfig | None = None,
) -> ExportResult:
    """Export recordings to a steps table and a goals table (Parquet or CSV by the suffix of `out`).

    Bad recordings are skipped and listed in the result; the tables hold the good ones.

    Args:
        paths: recordings or directories of recordings.
        out: the steps table (``.parquet`` or ``.csv``); the goals table is written beside it (`goals_path`).
        options: how recordings are read (`LoadOptions`: topic map, rate, goals, command timeout, decode cache).
        force: overwrite existing outputs.
        on_progress: called with 1 after each recording.
        workers / executor: where recordings are read (`load_many`).

    Raises:
        ConfigError: unsupported output suffix, or no recordings given.
        OutputExistsError: an output exists and not `force` (checked before reading anything).
        SchemaError: two recordings hold the same trial_id.
    """
    out = Path(out)
    if out.suffix not in (".parquet", ".csv"):
        raise ConfigError(f"--out must end in .parquet or .csv, got {out.name!r}")
    gpath = goals_path(out)
    if not force:  # refuse before reading anything; atomic_paths checks again when it moves them into place
        check_writable(out, force)
        check_writable(gpath, force)
    files = expand_paths(list(paths))
    if not files:
        raise ConfigError("no recordings given (files or folders holding .mcap/.bag/ROS2 bags)")
    options = options or LoadOptions()
    if not (isinstance(options.topic_map, str) and options.topic_map == AUTO):
        load_topic_map(options.topic_map)  # fail early on a bad map (auto: resolved per recording)
    notes: list[str] = []
    trials, failures = load_many(
        files,
        options,
        on_progress=on_progress,
        on_warning=notes.append,
        workers=workers,
        executor=executor,
    )
    if not trials and failures:
        # nothing to export: an error, not an empty table (the inputs are named with their problems)
        detail = "; ".join(f"{p}: {m}" for p, m in failures[:3])
        raise LogFormatError(f"no recording could be read ({len(failures)} failed): {detail}")
    steps = steps_table(trials)
    with atomic_paths([out, gpath], force) as (tmp_steps, tmp_goals):  # both appear together, or neither
        write_table(steps, tmp_steps, force=True)
        write_table(goals_table(trials), tmp_goals, force=True)
    return ExportResult(str(out), str(gpath), len(files), len(trials), len(steps), failures, notes)
