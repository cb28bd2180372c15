"""HARMONIC run folders (Newman et al., IJRR 2022) as recordings and `Trial` objects (docs/harmonic.md).

A HARMONIC copy is laid out as ``harmonic_0.5.0/pNNN/{run,check,calib}/NNN/``; each ``NNN`` folder is one
run (one reach for a morsel), which `sa` reads as one recording of one trial::

    stats/run_info.yaml          YAML list of [key, value] pairs; start_time, end_time (epoch s).
                                 A run is valid iff this file exists (HARPLab's readers test exactly that).
    text_data/<stream>.csv       one CSV per stream, a header row; read by column name, never by position
    text_data/morsel.yaml        morsel0..morsel2: 4x4 transform or null; stated_goal; goal_success, any_success
    text_data/control_mode.txt   one character: '0' teleoperation, anything else an assistance level

Streams become `DecodedTopic` tables named ``/<stream>`` (``/robot_position``, ``/input_info``, ...), with
every column of the CSV under its header name and the ``timestamp`` column as the log time; the three
metadata files become topics ``/morsel``, ``/control_mode`` (one message at ``start_time``) and ``/run_info``
(two messages, ``event`` = ``start`` at ``start_time`` and ``end`` at ``end_time``: the run's window as trial
markers for ``sa study``), so the decode cache holds everything a trial needs. `build_trials` turns a
decoded run into its `Trial` through the ``harmonic`` topic map (`data/schemas/topic-maps/harmonic.toml`).

Timestamps: HARPLab's playback reader for dataset 0.5.0 adds ``start_time`` to every CSV ``timestamp``
(the 0.5.0 "new time reference"); older releases store epoch seconds. A stream whose timestamps are all
below `RELATIVE_BELOW_S` (1e9 s, September 2001 as an epoch) is read as seconds from ``start_time``.
"""

from __future__ import annotations

import contextlib
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sa_cli.data import FloatArray, GenericArray, IntArray, JsonDict, Trial, TrialInfo
from sa_cli.errors import LogFormatError, SchemaError
from sa_cli.replay import resample as rs
from sa_cli.replay.mcap_io import RawTopic
from sa_cli.replay.recording import DecodedTopic, Recording, TopicInfo
from sa_cli.replay.resample import Clock
from sa_cli.replay.rosbag_io import load_yaml_plain
from sa_cli.replay.urdf import asset_chain

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping

    from sa_cli.replay.codec import ColumnTable
    from sa_cli.replay.resample import ReplayConfig
    from sa_cli.replay.topics import SignalSpec, TopicMap

FORMAT = "harmonic"
TEXT_DIR = "text_data"
RUN_INFO = Path("stats") / "run_info.yaml"
MORSEL_FILE = Path(TEXT_DIR) / "morsel.yaml"
CONTROL_MODE_FILE = Path(TEXT_DIR) / "control_mode.txt"
# The streams HARPLab's readers document; any other CSV in text_data is read too.
STREAMS = (
    "ada_joy", "input_info", "assistance_info", "joint_positions", "robot_position", "myo_emg", "gaze_positions",
)
META_TOPICS = ("/run_info", "/morsel", "/control_mode")
RELATIVE_BELOW_S = 1e9
INVALID_RUN = "no stats/run_info.yaml (HARPLab's mark of an invalid run): skipped"
ARM_JOINTS = tuple(f"mico_joint_{i}" for i in range(1, 7))
JOINTS = (*ARM_JOINTS, "mico_joint_finger_1", "mico_joint_finger_2")
TWIST_SUFFIXES = ("x", "y", "z", "r", "p", "yaw")  # linear x, y, z; angular about x (roll), y (pitch), z (yaw)
MORSEL_KEY = re.compile(r"morsel(\d+)")
P_GOAL = re.compile(r"p_goal_(\d+)")
FK_WARN_M = 0.02


class InvalidRunWarning(UserWarning):
    """A HARMONIC run folder without stats/run_info.yaml was skipped."""


# --------------------------------------------------------------------------------------------- folders


def is_run_dir(path: Path) -> bool:
    """A folder holding ``text_data/`` (a HARMONIC run, valid or not)."""
    return path.is_dir() and (path / TEXT_DIR).is_dir()


def is_valid_run(path: Path) -> bool:
    """A run folder with ``stats/run_info.yaml`` (HARPLab: ``DataRun::check_valid``)."""
    return (path / RUN_INFO).is_file()


def contains_runs(path: Path) -> bool:
    """A run folder, a participant folder or a dataset root (some ``*/text_data`` below it)."""
    if is_run_dir(path):
        return True
    return path.is_dir() and any(p.is_dir() for p in path.glob(f"**/{TEXT_DIR}"))


def find_runs(root: Path) -> tuple[list[Path], list[tuple[Path, str]]]:
    """The run folders at or below `root` (sorted), and the invalid ones skipped with the reason."""
    root = Path(root)
    cands = [root] if is_run_dir(root) else sorted(
        p.parent for p in root.glob(f"**/{TEXT_DIR}") if p.is_dir() and not any(
            part.startswith(".") for part in p.relative_to(root).parts)
    )
    runs, skipped = [], []
    for c in cands:
        if is_valid_run(c):
            runs.append(c)
        else:
            skipped.append((c, INVALID_RUN))
    return runs, skipped


def run_labels(run: Path) -> tuple[str, str, int]:
    """(participant, kind, number) from ``pNNN/<kind>/NNN`` ("", "", 0 where the layout differs)."""
    number = int(run.name) if run.name.isdigit() else 0
    kind = run.parent.name if run.parent.name in ("run", "check", "calib") else ""
    participant = run.parent.parent.name if kind else ""
    return participant, kind, number


# ------------------------------------------------------------------------------------------ metadata


def _load_yaml(path: Path) -> object:
    try:  # load_yaml_plain: safe, no aliases, size-capped
        return load_yaml_plain(path.read_bytes(), path)
    except FileNotFoundError:
        raise SchemaError("file is missing", path) from None
    except LogFormatError as exc:
        raise SchemaError(exc.message, path) from None


def read_run_info(run: Path) -> JsonDict:
    """``stats/run_info.yaml`` as a dict (the file is a list of [key, value] pairs).

    Raises:
        LogFormatError: the file is missing (an invalid run).
        SchemaError: not a list of pairs, or no numeric start_time/end_time.
    """
    path = run / RUN_INFO
    if not path.is_file():
        raise LogFormatError(INVALID_RUN.removesuffix(": skipped"), run)
    doc = _load_yaml(path)
    if not isinstance(doc, list) or not all(isinstance(r, (list, tuple)) and len(r) == 2 for r in doc):
        raise SchemaError("expected a YAML list of [key, value] pairs", path)
    info: JsonDict = {str(k): v for k, v in doc}
    times: dict[str, float] = {}
    for key in ("start_time", "end_time"):
        if key not in info:
            raise SchemaError(f"no {key}", path)
        v = info[key]
        try:
            if not isinstance(v, (int, float, str)):
                raise TypeError(type(v).__name__)
            times[key] = float(v)
        except (TypeError, ValueError):
            raise SchemaError(f"{key} is not a number: {v!r}", path) from None
    info |= times
    if times["end_time"] < times["start_time"]:
        raise SchemaError("end_time is before start_time", path)
    return info


@dataclass(frozen=True)
class Morsels:
    """``morsel.yaml``: the morsel keys by index (null ones included), their transforms, the stated goal."""

    indices: tuple[int, ...]
    transforms: dict[int, FloatArray | None]
    stated_goal: int | None
    goal_success: bool | None
    any_success: bool | None

    @property
    def present(self) -> tuple[int, ...]:
        """Indices of the non-null morsels, ascending."""
        return tuple(i for i in self.indices if self.transforms[i] is not None)


def read_morsels(run: Path) -> Morsels:
    """Parse ``text_data/morsel.yaml`` (keys ``morsel<i>``; other keys such as ``morsel_perm`` ignored).

    Raises:
        SchemaError: missing file, a transform that is not 4x4 numbers, no integer stated_goal.
    """
    path = run / MORSEL_FILE
    doc = _load_yaml(path)
    if not isinstance(doc, dict):
        raise SchemaError("expected a YAML mapping", path)
    transforms: dict[int, FloatArray | None] = {}
    for key, value in doc.items():
        m = MORSEL_KEY.fullmatch(str(key))
        if not m:
            continue
        if value is None:
            transforms[int(m.group(1))] = None
            continue
        try:
            mat = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise SchemaError(f"{key}: not a 4x4 matrix of numbers", path) from None
        if mat.shape != (4, 4) or not np.all(np.isfinite(mat)):
            raise SchemaError(f"{key}: expected a 4x4 transform, got shape {mat.shape}", path)
        transforms[int(m.group(1))] = mat
    if not transforms:
        raise SchemaError("no morsel<i> keys", path)
    if "stated_goal" not in doc:
        raise SchemaError("no stated_goal", path)
    raw = doc["stated_goal"]
    try:
        stated = None if raw is None else int(raw)
    except (TypeError, ValueError):
        raise SchemaError(f"stated_goal is not an integer: {raw!r}", path) from None
    if isinstance(raw, float) and raw != stated:
        raise SchemaError(f"stated_goal is not an integer: {raw!r}", path)

    def flag(key: str) -> bool | None:
        v = doc.get(key)
        return None if v is None else bool(v)

    return Morsels(tuple(sorted(transforms)), transforms, stated, flag("goal_success"), flag("any_success"))


def read_control_mode(run: Path) -> str:
    """The one character of ``text_data/control_mode.txt`` ('0' = teleoperation).

    Raises:
        SchemaError: missing or empty file.
    """
    path = run / CONTROL_MODE_FILE
    try:
        text = path.read_text().strip()
    except FileNotFoundError:
        raise SchemaError("file is missing", path) from None
    if not text:
        raise SchemaError("empty (expected one character, '0' = teleoperation)", path)
    return text


def assistance_of(control_mode: str) -> tuple[str, str]:
    """(stage, assistance) of a control mode: '0' → ("teleop", "none"); c → ("shared", "harmonic-c")."""
    return ("teleop", "none") if control_mode == "0" else ("shared", f"harmonic-{control_mode}")


# -------------------------------------------------------------------------------------------- streams


def _seconds_to_ns(s: FloatArray) -> IntArray:
    whole = np.floor(s)
    return whole.astype(np.int64) * 1_000_000_000 + np.round((s - whole) * 1e9).astype(np.int64)


def stream_times(ts: object, start_time: float) -> IntArray:
    """int64 ns epoch times of a ``timestamp`` column (relative ones shifted by start_time, module doc)."""
    s: FloatArray = np.asarray(ts, float)
    if s.size and np.all(s < RELATIVE_BELOW_S):
        out: IntArray = _seconds_to_ns(np.array([start_time]))[0] + np.round(s * 1e9).astype(np.int64)
        return out
    return _seconds_to_ns(s)


def read_stream(
    run: Path, name: str, times_only: bool = False
) -> tuple[list[str], dict[str, GenericArray]] | None:
    """Header and columns of ``text_data/<name>.csv`` (numbers as float64, others as str), None if absent.

    `times_only` reads just the ``timestamp`` column (for streams listed but not decoded).

    Raises:
        SchemaError: an empty file (no header), an unparsable CSV, or no ``timestamp`` column.
    """
    import pandas as pd

    path = run / TEXT_DIR / f"{name}.csv"
    if not path.is_file():
        return None
    try:
        df = pd.read_csv(path, low_memory=False,
                         usecols=(lambda c: str(c).strip() == "timestamp") if times_only else None)
        full = [str(c).strip() for c in pd.read_csv(path, nrows=0).columns] if times_only else None
    except pd.errors.EmptyDataError:
        raise SchemaError("empty file (no header row)", path) from None
    except Exception as exc:  # whatever a damaged file raises is that file's error
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise SchemaError(f"not a readable CSV: {first}", path) from None
    header = [str(c).strip() for c in df.columns]
    if "timestamp" not in header:
        raise SchemaError(f"no column 'timestamp' (columns: {', '.join(header[:12])})", path)
    cols: dict[str, GenericArray] = {}
    for raw_name, name_ in zip(df.columns, header, strict=True):
        s = df[raw_name]
        if s.dtype.kind in "biuf" or len(s) == 0:
            cols[name_] = s.to_numpy(float)
        else:
            num = pd.to_numeric(s, errors="coerce")
            cols[name_] = num.to_numpy(float) if num.notna().sum() == s.notna().sum() and len(s) else np.array(
                ["" if v != v else str(v) for v in s], dtype=object)
    if cols["timestamp"].dtype == object:
        raise SchemaError("column 'timestamp' holds non-numbers", path)
    return full or header, cols


def _meta_columns(run: Path) -> tuple[dict[str, ColumnTable], float, float]:
    info = read_run_info(run)
    out: dict[str, ColumnTable] = {}
    # two messages, at start_time ("start") and end_time ("end"): the run's window, usable as trial markers
    out["/run_info"] = {
        "event": np.array(["start", "end"], dtype=object),
        **{k: (np.array([float(v)] * 2) if isinstance(v, (int, float)) and not isinstance(v, bool)
               else np.array([str(v)] * 2, dtype=object))
           for k, v in info.items()},
    }
    try:
        morsels = read_morsels(run)
    except SchemaError:
        morsels = None
    if morsels is not None:
        cols: ColumnTable = {}
        for i in morsels.indices:
            mat = morsels.transforms[i]
            cols[f"morsel{i}"] = (np.full((1, 16), np.nan) if mat is None else mat.reshape(1, 16)).astype(float)
        cols["stated_goal"] = np.array([-1 if morsels.stated_goal is None else morsels.stated_goal], np.int64)
        for key in ("goal_success", "any_success"):  # 1, 0, NaN when the file does not say
            v = getattr(morsels, key)
            cols[key] = np.array([np.nan if v is None else float(v)])
        out["/morsel"] = cols
    if (run / CONTROL_MODE_FILE).is_file():
        with contextlib.suppress(SchemaError):  # reported by decode_run, raised when a trial needs it
            out["/control_mode"] = {"data": np.array([read_control_mode(run)], dtype=object)}
    return out, _number(info["start_time"]), _number(info["end_time"])


def _streams_and_problems(run: Path) -> tuple[list[str], list[str]]:
    """The run's stream names (CSV stems) and its problems: missing or unreadable metadata, missing streams."""
    problems: list[str] = []
    for f, reader_ in ((MORSEL_FILE, read_morsels), (CONTROL_MODE_FILE, read_control_mode)):
        if not (run / f).is_file():
            problems.append(f"{f}: missing")
            continue
        try:
            reader_(run)
        except SchemaError as exc:
            problems.append(f"{f}: {exc.message}")
    names = sorted(p.stem for p in (run / TEXT_DIR).glob("*.csv") if not p.name.startswith("."))
    problems += [f"{TEXT_DIR}/{s}.csv: missing" for s in STREAMS if s not in names]
    return names, problems


def decode_run(
    path: str | Path,
    topics: set[str] | None = None,
    skip: set[str] | None = None,
    select: Callable[[list[str]], set[str]] | None = None,
) -> Recording:
    """A HARMONIC run folder as a `Recording` (format ``harmonic``): one topic per stream CSV and per
    metadata file. Missing documented streams and unreadable files are listed in ``problems``.

    Raises:
        LogFormatError: no stats/run_info.yaml (an invalid run).
        SchemaError: run_info.yaml unreadable.
    """
    run = Path(path)
    meta, start_time, end_time = _meta_columns(run)
    start_ns, end_ns = (int(v) for v in stream_times(np.array([start_time, end_time]), 0.0))
    names, problems = _streams_and_problems(run)
    wanted = None if topics is None else set(topics)
    decoded: dict[str, DecodedTopic] = {}
    infos: list[TopicInfo] = []
    all_topics = [*(f"/{n}" for n in names), *meta]
    chosen = set(select(all_topics)) | set(META_TOPICS) if select is not None else None
    for topic, cols in meta.items():
        ns = np.array([start_ns, end_ns] if topic == "/run_info" else [start_ns], np.int64)
        infos.append(TopicInfo(topic, f"harmonic/{topic[1:]}", ns.size, None, int(ns[0]), int(ns[-1]), "yaml"))
        decoded[topic] = DecodedTopic(topic, f"harmonic/{topic[1:]}", ns, cols)
    for name in names:
        topic = f"/{name}"
        listed_only = bool((skip and topic in skip) or (wanted is not None and topic not in wanted)
                           or (chosen is not None and topic not in chosen))
        try:
            got = read_stream(run, name, times_only=listed_only)
        except SchemaError as exc:
            problems.append(f"{TEXT_DIR}/{name}.csv: {exc.message}")
            continue
        assert got is not None
        _, columns = got
        ns = stream_times(columns["timestamp"], start_time)
        order = np.argsort(ns, kind="stable")
        ns = ns[order]
        cols = {k: v[order] for k, v in columns.items()}
        n = int(ns.shape[0])
        infos.append(TopicInfo(topic, f"harmonic/{name}", n, None, int(ns[0]) if n else None,
                               int(ns[-1]) if n else None, "csv"))
        if n == 0 or listed_only:
            continue
        decoded[topic] = DecodedTopic(topic, f"harmonic/{name}", ns, cols)
    return Recording(run, FORMAT, decoded, infos, problems)


def open_run(path: str | Path, topics: set[str] | None = None) -> tuple[list[RawTopic], list[str]]:
    """Raw topics of a run for `reader.open_recording` (times and counts; payloads are not kept)."""
    run = Path(path)
    meta, start_time, end_time = _meta_columns(run)
    start_ns, end_ns = (int(v) for v in stream_times(np.array([start_time, end_time]), 0.0))
    names, problems = _streams_and_problems(run)
    raws = []

    def raw(topic: str, encoding: str, header: list[str], ns: IntArray) -> RawTopic:
        z = np.zeros(ns.shape[0], np.int64)
        return RawTopic(topic, f"harmonic/{topic[1:]}", encoding, "", ",".join(header), ns, b"", z, z)

    for topic, cols in meta.items():
        raws.append(raw(topic, "yaml", list(cols), np.array([start_ns, end_ns] if topic == "/run_info"
                                                            else [start_ns], np.int64)))
    for name in names:
        if topics is not None and f"/{name}" not in topics:
            continue
        try:
            got = read_stream(run, name, times_only=True)  # counts and times only: no column is parsed
        except SchemaError as exc:
            problems.append(f"{TEXT_DIR}/{name}.csv: {exc.message}")
            continue
        assert got is not None
        header, columns = got
        raws.append(raw(f"/{name}", "csv", header, np.sort(stream_times(columns["timestamp"], start_time))))
    return raws, problems


# --------------------------------------------------------------------------------------------- trials
#
# `build_trials` composes one extractor per signal of the ``harmonic`` map; each names the stream file and
# column it could not find. The order of the calls is the order in which problems are reported.


def _spec(v: object, default_field: str = "") -> tuple[str, str]:
    if isinstance(v, dict):
        return str(v.get("topic", "")), str(v.get("field", default_field))
    return str(v), default_field


def _file_of(topic: str) -> str:
    return f"{TEXT_DIR}/{topic.lstrip('/')}.csv"


def _columns(dt: DecodedTopic, names: list[str], run: Path) -> FloatArray:
    missing = [c for c in names if c not in dt.cols]
    if missing:
        raise SchemaError(
            f"{_file_of(dt.topic)}: no column {missing[0]!r}"
            + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""), run)
    out = []
    for c in names:
        v = np.asarray(dt.cols[c])
        if v.dtype == object:
            raise SchemaError(f"{_file_of(dt.topic)}: column {c!r} holds non-numbers", run)
        out.append(np.asarray(v, float))
    return np.stack(out, axis=1)


def _first(dt: DecodedTopic, column: str) -> object:
    """The first value of a metadata topic's column (the one message of /morsel, /control_mode, /run_info)."""
    v: object = dt.cols[column][0]
    return v


def _number(v: object) -> float:
    if isinstance(v, (int, float, np.integer, np.floating, str)):
        return float(v)
    return float(np.asarray(v, float).reshape(-1)[0])


MICO_URDF = "mico.urdf"  # the simulator's MICO model (m1n6s200), read here without the simulator
MICO_TOOL_LINK = "m1n6s200_end_effector"  # its tool frame (sa_cli.sim.arm: tool_yaw 0 on the MICO)


def fk_orientation(joints: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Tool-frame position and orientation (x, y, z, w) of (N, 6) MICO joint angles (rad) with sa's MICO
    model (`sa_cli/sim/assets/mico.urdf`, m1n6s200), by the numpy URDF chain of `sa_cli.replay.urdf`
    (equal to the simulator's PyBullet FK to 1e-6: tests/test_urdf.py)."""
    return asset_chain(MICO_URDF, MICO_TOOL_LINK).fk(np.asarray(joints, float))


@dataclass(frozen=True)
class RunStreams:
    """A decoded run with the ``harmonic`` map's signals and the run's window: what the extractors read.

    Attributes:
        rec: the decoded run.
        run: its folder.
        signals: the map's signals (topic and column prefix each).
        start: start_time of run_info.yaml (ns).
        end: end_time of run_info.yaml (ns).
    """

    rec: Recording
    run: Path
    signals: dict[str, SignalSpec]
    start: int
    end: int

    def stream(self, name: str, required: bool) -> tuple[DecodedTopic | None, str]:
        """The decoded stream of signal `name` and its field (column prefix); None when not mapped or absent.

        Raises:
            SchemaError: a `required` stream file is missing or has no rows.
        """
        spec = self.signals.get(name)
        if spec is None:
            return None, ""
        topic, field_ = _spec(spec)
        dt = self.rec.topics.get(topic)
        if dt is None:
            present = any(i.topic == topic for i in self.rec.infos)
            if required:
                why = "has no rows" if present else "is missing"
                raise SchemaError(f"stream file {_file_of(topic)} {why} (needed for {name})", self.run)
            if not present:
                warnings.warn(f"{self.run}: stream file {_file_of(topic)} is missing; no {name}", stacklevel=4)
        return dt, field_

    def required(self, name: str) -> tuple[DecodedTopic, str]:
        """`stream` of a signal the trial cannot do without."""
        dt, field_ = self.stream(name, True)
        if dt is None:  # not mapped
            raise SchemaError(f"the topic map names no {name} stream", self.run)
        return dt, field_

    def window(self, dt: DecodedTopic) -> tuple[IntArray, IntArray]:
        """Sorted unique times of a stream within [start, end] and their row indices."""
        ts = dt.log_ns
        idx = rs.clean_times(ts, f"{self.run}: {_file_of(dt.topic)}")
        ts = ts[idx]
        sel = (ts >= self.start) & (ts <= self.end)
        return ts[sel], idx[sel]


def _decoded_for(rec: Recording, topic_map: TopicMap) -> Recording:
    """The run decoded with every topic the map reads (decoded again when it was decoded for another map)."""
    needed = topic_map.topics_needed([])
    if needed <= set(rec.topics):
        return rec
    return decode_run(Path(rec.path), needed)


def run_window(rec: Recording, run: Path) -> tuple[int, int]:
    """(start, end) ns of the run from run_info.yaml, after checking the three metadata files were read.

    Raises:
        SchemaError: run_info.yaml, morsel.yaml or control_mode.txt missing or unreadable (as decode reported).
    """
    for topic, what in (("/run_info", RUN_INFO), ("/morsel", MORSEL_FILE), ("/control_mode", CONTROL_MODE_FILE)):
        if topic not in rec.topics:
            detail = next((p for p in rec.problems if p.startswith(str(what))), f"{what}: missing")
            raise SchemaError(detail, run)
    ri = rec.topics["/run_info"]
    start = int(stream_times(np.array([_number(_first(ri, "start_time"))]), 0.0)[0])
    end = int(stream_times(np.array([_number(_first(ri, "end_time"))]), 0.0)[0])
    return start, end


def morsel_goals(mc: ColumnTable) -> tuple[list[int], list[int], tuple[str, ...], FloatArray]:
    """The morsel keys' indices, the non-null ones, their goal names ``morsel<i>`` and goals (G, 7): the
    morsel transforms' translations, orientation unknown (a zero quaternion: a morsel's orientation is not
    a goal orientation for the fork)."""
    indices = sorted(int(k[6:]) for k in mc if MORSEL_KEY.fullmatch(k))
    rows = {i: np.asarray(mc[f"morsel{i}"][0], float) for i in indices}
    present = [i for i in indices if not np.all(np.isnan(rows[i]))]
    goals = np.zeros((len(present), 7))
    for j, i in enumerate(present):
        goals[j, :3] = rows[i].reshape(4, 4)[:3, 3]
    return indices, present, tuple(f"morsel{i}" for i in present), goals


def extract_pose(src: RunStreams, cfg: ReplayConfig) -> tuple[DecodedTopic, IntArray, IntArray, FloatArray, Clock]:
    """The fork tip ({field}_x/_y/_z, required) in the run window and the analysis clock it defines (from
    start_time to the last pose sample or end_time, or the samples themselves at rate 0), interpolated.

    Raises:
        SchemaError: the stream or its columns are missing, or no sample lies in the window.
    """
    pose_t, pose_f = src.required("pose")
    pts, pidx = src.window(pose_t)
    if pts.size == 0:
        raise SchemaError(f"{_file_of(pose_t.topic)}: no samples between start_time and end_time", src.run)
    px = _columns(pose_t, [f"{pose_f}_{a}" for a in "xyz"], src.run)[pidx]
    grid = pts if cfg.rate == 0 else rs.make_grid(src.start, int(min(src.end, pts[-1])), cfg.rate)
    clock = Clock.of(grid, src.start, cfg)
    return pose_t, pts, pidx, rs.interp_linear(pts, px, grid, clock.snap), clock


def extract_joints(src: RunStreams, clock: Clock) -> tuple[FloatArray, tuple[str, ...]]:
    """Arm joints mico_joint_1..6{field} (required) and both fingers when logged, unwrapped in time and
    interpolated linearly; their names.

    Raises:
        SchemaError: the stream or an arm-joint column is missing, or no sample lies in the window.
    """
    jt, jf = src.required("joints")
    jts, jidx = src.window(jt)
    if jts.size == 0:
        raise SchemaError(f"{_file_of(jt.topic)}: no samples between start_time and end_time", src.run)
    jpos = _columns(jt, [f"{j}{jf or '_pos'}" for j in ARM_JOINTS], src.run)[jidx]
    fingers = [f"{j}{jf or '_pos'}" for j in JOINTS[6:]]
    if all(c in jt.cols for c in fingers):
        jpos = np.concatenate([jpos, _columns(jt, fingers, src.run)[jidx]], axis=1)
    joints = rs.interp_linear(jts, np.unwrap(jpos, axis=0), clock.grid, clock.snap)
    return joints, JOINTS[: joints.shape[1]]


def extract_orientation(
    src: RunStreams, clock: Clock, joints: FloatArray, pose_t: DecodedTopic, pts: IntArray, pidx: IntArray
) -> tuple[FloatArray, dict[str, object]]:
    """The tool orientation from FK of the arm joints, and ``fk_position_error_m``: the median distance of
    the FK position from the logged mico_end_effector_x/y/z (when logged; a warning above `FK_WARN_M`)."""
    fk_x, q = fk_orientation(joints[:, :6])
    ee_cols = [f"mico_end_effector_{a}" for a in "xyz"]
    if not all(c in pose_t.cols for c in ee_cols):
        return q, {}
    ee = rs.interp_linear(pts, _columns(pose_t, ee_cols, src.run)[pidx], clock.grid, clock.snap)
    err = float(np.median(np.linalg.norm(fk_x - ee, axis=1)))
    if err > FK_WARN_M:
        warnings.warn(
            f"{src.run}: FK of the recorded joints with sa's MICO model is {err * 100:.1f} cm from the recorded "
            "mico_end_effector (median): the orientation from FK may not match this copy's conventions",
            stacklevel=3)
    return q, {"fk_position_error_m": err}


def extract_user_cmd(src: RunStreams, clock: Clock) -> FloatArray:
    """u_h (N, 6): the user's twist {field}_x, _y, _z, _r, _p, _yaw (required), held with the timeout."""
    ut, uf = src.required("user_cmd")
    uts, uidx = src.window(ut)
    twist = _columns(ut, [f"{uf}_{s}" for s in TWIST_SUFFIXES], src.run)[uidx]
    return rs.hold(uts, twist, clock.grid, clock.snap, clock.timeout)


def extract_robot_cmd(src: RunStreams, clock: Clock) -> dict[str, object]:
    """u_robot (N, 6): the executed twist (optional: a stream without its columns gives a warning, none)."""
    at, af = src.stream("robot_cmd", False)
    exec_cols = [f"{af}_{s}" for s in TWIST_SUFFIXES]
    if at is not None and not any(c in at.cols for c in exec_cols):  # optional signal: absent, not an error
        warnings.warn(f"{src.run}: {_file_of(at.topic)} has no {af}_* columns; no executed twist", stacklevel=3)
        return {}
    if at is None:
        return {}
    ats, aidx = src.window(at)
    twist = _columns(at, exec_cols, src.run)[aidx]
    return {"u_robot": rs.hold(ats, twist, clock.grid, clock.snap, clock.timeout)}


def extract_belief(src: RunStreams, clock: Clock, indices: list[int], present: list[int]) -> dict[str, object]:
    """The logged belief (N, G): ``{field}_i`` belongs to morsel<i>, columns taken by index and the null
    morsels' dropped (with a warning if they were not 0), held without timeout; none when no such column.

    Raises:
        SchemaError: the p_goal columns are not one per morsel key, or the keys are not morsel0..morselK.
    """
    bt, bf = src.stream("assistance", False)
    if bt is None:
        return {}
    name = bf or "p_goal"
    prefix = re.compile(rf"{re.escape(name)}_(\d+)")
    found = sorted(int(m.group(1)) for c in bt.cols if (m := prefix.fullmatch(c)))
    if not found:  # no p_goal columns at all: nothing logged (belief None)
        return {}
    if len(found) != len(indices) or found != list(range(len(found))):
        cols_ = ", ".join(f"{name}_{i}" for i in found)
        raise SchemaError(
            f"{_file_of(bt.topic)}: {len(found)} {name} column(s) ({cols_}) for {len(indices)} morsel "
            f"key(s) in {MORSEL_FILE} ({', '.join(f'morsel{i}' for i in indices)})", src.run)
    if indices != list(range(len(indices))):
        raise SchemaError(f"morsel keys {indices} are not morsel0..morsel{len(indices) - 1}", src.run / MORSEL_FILE)
    bts, bidx = src.window(bt)
    p_all = _columns(bt, [f"{name}_{i}" for i in indices], src.run)[bidx]
    absent = [k for k, i in enumerate(indices) if i not in present]
    if absent and p_all.size and np.nanmax(np.abs(p_all[:, absent])) > 1e-9:
        warnings.warn(f"{src.run}: {_file_of(bt.topic)}: null morsel(s) "
                      f"{', '.join(f'morsel{indices[k]}' for k in absent)} have non-zero p_goal; dropped",
                      stacklevel=3)
    belief = p_all[:, [k for k, i in enumerate(indices) if i in present]]
    if not bts.size:
        return {}
    return {"belief": rs.hold(bts, belief, clock.grid, clock.snap, None, np.nan)}


def extract_raw(src: RunStreams, clock: Clock) -> dict[str, object]:
    """The joystick: axes_x/_y/_z and buttons_<i> (by number), held without timeout (0 before the first)."""
    rt, _ = src.stream("raw", False)
    if rt is None:
        return {}
    rts, ridx = src.window(rt)
    axes: list[str] = [c for c in ("axes_x", "axes_y", "axes_z") if c in rt.cols]
    buttons = sorted((c for c in rt.cols if re.fullmatch(r"buttons_\d+", c)), key=lambda c: int(c[8:]))
    out: dict[str, object] = {}
    if axes and rts.size:
        out["raw_axes"] = rs.hold(rts, _columns(rt, axes, src.run)[ridx], clock.grid, clock.snap, None, 0.0)
    if buttons and rts.size:
        out["raw_buttons"] = rs.hold(rts, _columns(rt, buttons, src.run)[ridx], clock.grid, clock.snap, None, 0.0)
    return out


def stated_goal(run: Path, mc: ColumnTable, goal_names: tuple[str, ...]) -> str:
    """The goal name of morsel.yaml's stated_goal ("" with a warning when it is null or a null morsel)."""
    stated = int(np.asarray(mc["stated_goal"])[0])
    name = f"morsel{stated}" if stated >= 0 else ""
    if name not in goal_names:
        what = f"stated_goal {stated} is not a non-null morsel" if stated >= 0 else "stated_goal is null"
        warnings.warn(f"{run}: {what}; true goal unknown", stacklevel=3)
        return ""
    return name


def trial_info(run: Path, defaults: Mapping[str, object], control_mode: str, goal_names: tuple[str, ...],
               initial_goal: str) -> TrialInfo:
    """The run's metadata: participant, kind and number from its path, assistance from control_mode."""
    participant, kind, number = run_labels(run)
    stage, assistance = assistance_of(control_mode)
    return TrialInfo(
        study=str(defaults.get("study", "harmonic")),
        subject=participant,
        group=str(defaults.get("group", "uninjured")),
        interface=str(defaults.get("interface", "joystick2")),
        task=kind,
        trial=number,
        stage=stage,
        assistance=assistance,
        goal_names=goal_names,
        initial_goal=initial_goal,
    )


def _flag(mc: ColumnTable, key: str) -> bool | None:
    v = float(np.asarray(mc[key])[0])
    return None if np.isnan(v) else bool(v)


def build_trials(rec: Recording, topic_map: TopicMap, cfg: ReplayConfig) -> list[Trial]:
    """The `Trial` of a decoded HARMONIC run, through the ``harmonic`` topic map (docs/harmonic.md; the
    caller, `topics.build_trials`, reads a run given the default ``sa`` map with the ``harmonic`` one).

    Raises:
        SchemaError: a missing stream file or column (named), a p_goal count that differs from the
            number of morsel keys, no pose samples in the run_info window.
    """
    run = Path(rec.path)
    rec = _decoded_for(rec, topic_map)
    start, end = run_window(rec, run)
    src = RunStreams(rec, run, topic_map.signals, start, end)
    mc = rec.topics["/morsel"].cols
    control_mode = str(_first(rec.topics["/control_mode"], "data"))
    indices, present, goal_names, goals = morsel_goals(mc)
    pose_t, pts, pidx, x, clock = extract_pose(src, cfg)
    joints, joint_names = extract_joints(src, clock)
    q, fk_extra = extract_orientation(src, clock, joints, pose_t, pts, pidx)
    u_h = extract_user_cmd(src, clock)
    kw = extract_robot_cmd(src, clock) | extract_belief(src, clock, indices, present) | extract_raw(src, clock)
    initial = stated_goal(run, mc, goal_names)
    info = trial_info(run, topic_map.defaults, control_mode, goal_names, initial)
    n = clock.n
    participant, kind, _ = run_labels(run)
    trial_id = "/".join(str(p) for p in (participant, kind, run.name) if p) or run.name
    return [Trial.create(
        info=info, trial_id=trial_id, source=str(run), start_ns=start, t=clock.t, x=x, q=q,
        u_h=u_h, gripper=np.zeros(n), mode=np.full(n, -1), goals=goals, goal_names=goal_names,
        true_goal=np.full(n, goal_names.index(initial) if initial else -1, np.int64),
        success=_flag(mc, "goal_success"),
        extra={"control_mode": control_mode, "any_success": _flag(mc, "any_success"), "end_ns": end, **fk_extra},
        joints=joints, joint_names=joint_names, **kw,
    )]
