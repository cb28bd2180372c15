"""Opening recordings of any supported container and decoding their topics into column tables.

`open_recording` dispatches on the path (``.mcap`` file, ROS1 ``.bag``, ROS2 bag directory) and
returns raw topics; `decode_recording` decodes them (custom types from the definitions embedded in
the file) into `DecodedTopic` column tables; `read_messages` is the low-level message iterator.
"""

from __future__ import annotations

import struct
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sa_cli.errors import LogFormatError
from sa_cli.replay import codec, harmonic
from sa_cli.replay.bag1_index import NotIndexed, read_rosbag1_indexed
from sa_cli.replay.codec import ColumnTable
from sa_cli.replay.mcap_io import RawTopic, read_mcap
from sa_cli.replay.msgs import fresh_typestore, normalize_type, register_embedded, typestore
from sa_cli.replay.recording import DecodedTopic as DecodedTopic  # re-exported: defined in recording
from sa_cli.replay.recording import Recording as Recording
from sa_cli.replay.recording import TopicInfo as TopicInfo
from sa_cli.replay.rosbag_io import read_rosbag1, read_rosbag2

# `bag2csv` is imported where a folder may be one: it loads pyarrow.compute and pyarrow.csv (~0.4 s), which
# reading a bag or an MCAP file never needs.

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

RECORDING_SUFFIXES = (".mcap", ".bag")


class UnknownTypeWarning(UserWarning):
    """A topic's type is unknown and has no embedded definition; it was skipped."""




def detect_format(path: Path) -> str:
    """``mcap``, ``rosbag1``, ``rosbag2`` or ``harmonic`` (a HARMONIC run folder) for a path.

    Raises:
        LogFormatError: missing, or not a recognised recording.
    """
    if not path.exists():
        raise LogFormatError("no such file or directory", path)
    if path.is_dir():
        if (path / "metadata.yaml").exists():
            return "rosbag2"
        if harmonic.is_run_dir(path):
            if not harmonic.is_valid_run(path):
                raise LogFormatError(harmonic.INVALID_RUN.removesuffix(": skipped"), path)
            return harmonic.FORMAT
        from sa_cli.replay import bag2csv

        if bag2csv.is_bag2csv_dir(path):
            return bag2csv.FORMAT
        raise LogFormatError(
            "directory holds no recording (no ROS2 metadata.yaml, no bag2csv _<topic>.csv files)", path
        )
    if path.stat().st_size == 0:
        raise LogFormatError("empty file (not a recording)", path)
    with open(path, "rb") as fh:
        head = fh.read(16)
    if head.startswith(b"\x89MCAP"):
        return "mcap"
    if head.startswith(b"#ROSBAG V2"):
        return "rosbag1"
    if path.suffix == ".db3" and (path.parent / "metadata.yaml").exists():
        return "rosbag2"
    if path.suffix == ".mcap":
        raise LogFormatError("not an MCAP file (bad magic bytes)", path)
    if path.suffix == ".bag":
        raise LogFormatError("not a ROS1 bag (missing '#ROSBAG V2.0' header)", path)
    if path.suffix.lower() == ".csv":  # one topic file of a bag2csv export
        from sa_cli.replay import bag2csv

        bag2csv.check_head(path)
        return bag2csv.FORMAT
    raise LogFormatError(
        "not a recording (expected .mcap, ROS1 .bag, a ROS2 bag directory or a bag2csv folder)", path
    )


def open_recording(path: str | Path, topics: set[str] | None = None) -> tuple[str, list[RawTopic], list[str]]:
    """Read every message of a recording, still serialized, grouped by topic.

    Returns:
        (format, raw topics, problems).

    Raises:
        LogFormatError: unreadable container.
    """
    path = Path(path)
    fmt = detect_format(path)
    if fmt == "bag2csv":  # already-decoded text: log times and counts, no payloads (decode_recording reads it)
        from sa_cli.replay import bag2csv

        return fmt, *bag2csv.raw_topics(path, topics)
    if fmt == "harmonic":
        raws, problems = harmonic.open_run(path, topics)
    elif fmt == "mcap":
        raws, problems = read_mcap(path, topics)
    elif fmt == "rosbag1":
        raws, problems = _read_rosbag1(path, topics)
    else:
        raws, problems = read_rosbag2(path if path.is_dir() else path.parent, topics)
    problems = list(problems)
    for rt in raws:
        if rt.declared is not None and rt.declared != rt.count:
            problems.append(f"{rt.topic}: read {rt.count} of {rt.declared} declared messages")
    return fmt, raws, problems


def _read_rosbag1(path: Path, topics: set[str] | None) -> tuple[list[RawTopic], list[str]]:
    """A ROS1 bag through its index (`bag1_index`), or through rosbags' reader when that cannot."""
    try:
        return read_rosbag1_indexed(path, topics), []
    except (NotIndexed, OSError, ValueError, IndexError, KeyError, RuntimeError, EOFError, struct.error):
        return read_rosbag1(path, topics)


_SHARED_PLANS: dict[tuple[int, str], tuple[codec.Op, ...]] = {}
#: Plans of embedded definitions, by (ROS version, type, definition format, text): the recordings of a study
#: embed the same texts, so each is parsed once per process.
_EMBEDDED_PLANS: dict[tuple[int, str, str, str], tuple[codec.Op, ...]] = {}


class TypeResolver:
    """Per-recording typestores with the types embedded in the file registered (ROS1 and ROS2).

    The plan of an embedded type comes from a process-wide cache; the recording's own typestore (needed only
    to deserialize with rosbags) is built and given its embedded types when first asked for.
    """

    def __init__(self) -> None:
        self.stores: dict[int, Typestore] = {}
        self.plans: dict[tuple[int, str], tuple[codec.Op, ...]] = {}
        self.pending: dict[int, list[tuple[str, str, str]]] = {}

    def store(self, ros_version: int) -> Typestore:
        """The store for a ROS version: the shared one until a file's own type must be registered."""
        if self.pending.get(ros_version):
            return self._own_store(ros_version)
        return self.stores.get(ros_version) or typestore(ros_version)

    def _own_store(self, ros_version: int) -> Typestore:
        if ros_version not in self.stores:
            self.stores[ros_version] = fresh_typestore(ros_version)
        for mt, text, fmt in self.pending.pop(ros_version, []):
            register_embedded(self.stores[ros_version], mt, text, fmt)
        return self.stores[ros_version]

    def _embedded_plan(self, rv: int, mt: str, text: str, fmt: str) -> tuple[codec.Op, ...] | None:
        """The plan of a type from its embedded definition alone (None: it needs the file's other definitions)."""
        ekey = (rv, mt, fmt, text)
        if ekey not in _EMBEDDED_PLANS:
            scratch = fresh_typestore(rv)
            try:
                register_embedded(scratch, mt, text, fmt)
                _EMBEDDED_PLANS[ekey] = codec.compile_plan(scratch, mt)
            except Exception:
                return None
        self.pending.setdefault(rv, []).append((mt, text, fmt))
        return _EMBEDDED_PLANS[ekey]

    def resolve(self, rt: RawTopic) -> tuple[int, str, tuple[codec.Op, ...]]:
        """(ros_version, normalized type, plan) for a raw topic.

        Raises:
            KeyError: unknown type without a usable embedded definition.
        """
        rv = 1 if rt.encoding == "ros1" else 2
        mt = normalize_type(rt.msgtype)
        key = (rv, mt)
        if key in self.plans:
            return rv, mt, self.plans[key]
        store = self.stores.get(rv) or typestore(rv)
        if mt not in store.fielddefs and rt.schema:
            fmt = "idl" if rt.schema_encoding == "ros2idl" else "msg"
            plan = self._embedded_plan(rv, mt, rt.schema, fmt)
            if plan is not None:
                self.plans[key] = plan
                return rv, mt, plan
            store = self._own_store(rv)
            try:
                register_embedded(store, mt, rt.schema, "idl" if rt.schema_encoding == "ros2idl" else "msg")
            except Exception as exc:
                raise KeyError(f"embedded definition of {mt} does not parse: {str(exc).splitlines()[0]}") from None
        if store is typestore(rv):
            plan = _SHARED_PLANS.get(key) or _SHARED_PLANS.setdefault(key, codec.compile_plan(store, mt))
        else:
            plan = codec.compile_plan(store, mt)
        self.plans[key] = plan
        return rv, mt, plan


def decode_raw(rt: RawTopic, resolver: TypeResolver) -> DecodedTopic:
    """Decode one raw topic (vectorized, falling back to rosbags per message).

    Raises:
        KeyError: unknown type.
        LogFormatError: payloads that do not decode.
    """
    if rt.encoding == "json":
        return DecodedTopic(rt.topic, rt.msgtype, rt.log_ns, decode_json(rt), rt.declared)
    if rt.encoding not in ("cdr", "ros1"):
        raise KeyError(f"message encoding {rt.encoding!r} is not CDR/ROS1/JSON")
    rv, mt, plan = resolver.resolve(rt)
    try:
        cols = codec.decode_columns(plan, rt.data, rt.starts, rt.lengths, ros1=rv == 1)
    except codec.Unsupported:
        try:
            cols = codec.decode_objects(resolver.store(rv), mt, plan, rt.payloads(), ros1=rv == 1)
        except Exception as exc:
            raise LogFormatError(f"{rt.topic}: messages do not decode as {mt}: {str(exc).splitlines()[0]}") from None
    except Exception as exc:  # payloads that do not fit their type (truncated, bit-flipped): the topic's problem
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise LogFormatError(f"{rt.topic}: messages do not decode as {mt}: {text}") from None
    return DecodedTopic(rt.topic, mt, rt.log_ns, cols, rt.declared)


def _flatten_json(obj: object, prefix: str, out: dict[str, object]) -> None:
    if isinstance(obj, dict):
        for k, v in obj.items():
            _flatten_json(v, f"{prefix}{k}.", out)
    else:
        out[prefix[:-1]] = obj


def decode_json(rt: RawTopic) -> ColumnTable:
    """Columns of a JSON-encoded topic (nested objects flattened with dots; numbers as float64/int64).

    Raises:
        LogFormatError: a message is not a JSON object.
    """
    import json

    rows: list[dict[str, object]] = []
    for i, payload in enumerate(rt.payloads()):
        try:
            obj = json.loads(payload)
        except (ValueError, UnicodeDecodeError) as exc:
            raise LogFormatError(f"{rt.topic}: message {i} is not valid JSON ({exc})") from None
        flat: dict[str, object] = {}
        _flatten_json(obj if isinstance(obj, dict) else {"data": obj}, "", flat)
        rows.append(flat)
    keys = sorted({k for r in rows for k in r})
    cols: ColumnTable = {}
    for k in keys:
        vals = [r.get(k) for r in rows]
        if all(isinstance(v, bool) for v in vals):
            cols[k] = np.array(vals, bool)
        elif all(isinstance(v, int) and not isinstance(v, bool) for v in vals):
            cols[k] = np.array(vals, np.int64)
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            cols[k] = np.array(vals, float)
        else:
            cols[k] = np.array(
                ["" if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in vals], dtype=object
            )
    return cols


def topic_info(rt: RawTopic) -> TopicInfo:
    """What `sa log info` reports of one topic: type, counts read and declared, time span, encoding."""
    return TopicInfo(
        rt.topic,
        normalize_type(rt.msgtype) if rt.msgtype and rt.encoding in ("cdr", "ros1") else rt.msgtype,
        rt.count,
        rt.declared,
        int(rt.log_ns.min()) if rt.count else None,
        int(rt.log_ns.max()) if rt.count else None,
        rt.encoding,
    )


def decode_recording(
    path: str | Path,
    topics: set[str] | None = None,
    skip: set[str] | None = None,
    select: Callable[[list[str]], set[str]] | None = None,
) -> Recording:
    """Open and decode a recording.

    Args:
        path: the recording.
        topics: decode only these topics (None: all).
        skip: topics never decoded (e.g. point clouds), still listed in `infos`.
        select: given the recording's topic names, returns the topics to decode (e.g. a map's {robot}).

    Returns:
        The decoded recording; undecodable topics are listed in `problems` (and warned about).

    Raises:
        LogFormatError: the container cannot be read.
    """
    path = Path(path)
    if path.is_dir() and detect_format(path) == "harmonic":
        return harmonic.decode_run(path, topics, skip, select)
    if detect_format(path) == "bag2csv":
        from sa_cli.replay import bag2csv

        return bag2csv.decode(path, topics, skip, select)
    fmt, raws, problems = open_recording(path, topics)
    if select is not None:
        chosen = select([rt.topic for rt in raws])
        skip = set(skip or ()) | {rt.topic for rt in raws if rt.topic not in chosen}
    resolver = TypeResolver()
    decoded: dict[str, DecodedTopic] = {}
    infos = []
    for rt in raws:
        infos.append(topic_info(rt))
        if skip and rt.topic in skip:
            continue
        if rt.count == 0:
            continue
        try:
            decoded[rt.topic] = decode_raw(rt, resolver)
        except KeyError as exc:
            msg = (
                f"{rt.topic}: skipped, cannot decode type {rt.msgtype or '(none)'}: {exc.args[0] if exc.args else exc}"
            )
            problems.append(msg)
            warnings.warn(f"{path}: {msg}", UnknownTypeWarning, stacklevel=2)
        except LogFormatError as exc:
            problems.append(exc.message)
            warnings.warn(f"{path}: {exc.message}", UnknownTypeWarning, stacklevel=2)
    return Recording(path, fmt, decoded, infos, problems)


@dataclass(frozen=True)
class Message:
    """One decoded message (rosbags object) from `read_messages`."""

    topic: str
    msgtype: str
    log_time_ns: int
    msg: object  # a rosbags message object, or a `bag2csv.CsvMessage` row of a bag2csv folder


class MessageReader:
    """Context manager iterating a recording's messages in log-time order as rosbags objects.

    Example:
        >>> with read_messages("trial.mcap", topics=["/sa/cloud"]) as reader:   # doctest: +SKIP
        ...     for m in reader:
        ...         print(m.topic, m.log_time_ns, m.msg.width)
    """

    def __init__(self, path: str | Path, topics: list[str] | None = None) -> None:
        self.path = Path(path)
        self.topics = set(topics) if topics else None
        self.raws: list[RawTopic] = []
        self.problems: list[str] = []
        self.resolver = TypeResolver()
        self.csv: Recording | None = None  # a bag2csv folder: its decoded rows

    def __enter__(self) -> MessageReader:
        if detect_format(self.path) == "bag2csv":
            self.csv = decode_recording(self.path, self.topics)
            self.problems = list(self.csv.problems)
            return self
        _, self.raws, self.problems = open_recording(self.path, self.topics)
        return self

    def __exit__(self, *exc: object) -> None:
        self.raws = []
        self.csv = None

    @property
    def topic_types(self) -> dict[str, str]:
        if self.csv is not None:
            return {t: "" for t in self.csv.topics}
        return {rt.topic: normalize_type(rt.msgtype) for rt in self.raws}

    def __iter__(self) -> Iterator[Message]:
        if self.csv is not None:  # rows as `bag2csv.CsvMessage` (a dict with attribute access), no type
            from sa_cli.replay import bag2csv

            for topic, ns, row in bag2csv.iter_messages(self.csv):
                yield Message(topic, "", ns, row)
            return
        items = []
        for k, rt in enumerate(self.raws):
            if rt.encoding not in ("cdr", "ros1") or rt.count == 0:
                continue
            try:
                rv, mt, _ = self.resolver.resolve(rt)
            except KeyError as exc:
                warnings.warn(
                    f"{self.path}: {rt.topic}: skipped, unknown type {rt.msgtype}: {exc}",
                    UnknownTypeWarning,
                    stacklevel=2,
                )
                continue
            for i, ns in enumerate(rt.log_ns.tolist()):
                items.append((ns, k, i, rv, mt))
        items.sort(key=lambda m: (m[0], m[1], m[2]))
        for ns, k, i, rv, mt in items:
            rt = self.raws[k]
            s, n = int(rt.starts[i]), int(rt.lengths[i])
            store = self.resolver.store(rv)
            fn = store.deserialize_ros1 if rv == 1 else store.deserialize_cdr
            try:
                msg = fn(rt.data[s : s + n], mt)
            except Exception as exc:
                raise LogFormatError(f"{rt.topic}: message {i} does not decode as {mt}: {exc}", self.path) from None
            yield Message(rt.topic, mt, ns, msg)


def read_messages(path: str | Path, topics: list[str] | None = None) -> MessageReader:
    """Low-level reader: ``with read_messages(path, topics) as r: for m in r: m.topic, m.msg``.

    Args:
        path: an MCAP file, ROS1 bag, ROS2 bag directory or bag2csv folder.
        topics: topics to read (None: all).

    Returns:
        A context manager yielding `Message` (topic, msgtype, log_time_ns, msg) in log-time order. For a
        bag2csv folder `msg` is a `bag2csv.CsvMessage` (the row's columns, ``msg["frame_id"]`` or
        ``msg.frame_id``), msgtype ``""`` and log_time_ns the rosbagTimestamp (since the bag's start, not 1970).
    """
    return MessageReader(path, topics)


def expand_paths(paths: list[str | Path] | tuple[str | Path, ...] | str | Path) -> list[Path]:
    """Expand directories into the recordings inside (sorted): ``*.mcap``, ``*.bag`` and ROS2 bag dirs.

    A directory that is itself a ROS2 bag stays one recording, and so does a bag2csv folder
    (``_<topic>.csv`` files with no bag beside them; when a bag is there, the bag is the recording and
    its CSVs are an export of it). Files are kept as given (a bad file is reported when it is read).
    """
    from sa_cli.replay.bag2csv import is_export_only

    if isinstance(paths, (str, Path)):
        paths = [paths]
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir() and not (p / "metadata.yaml").exists() and harmonic.contains_runs(p):
            runs, skipped = harmonic.find_runs(p)  # HARMONIC run folders (docs/harmonic.md)
            for run, why in skipped:
                warnings.warn(f"{run}: {why}", harmonic.InvalidRunWarning, stacklevel=2)
            out.extend(runs)
        elif p.is_dir() and not (p / "metadata.yaml").exists() and not is_export_only(p):
            found = []
            for q in sorted(p.rglob("*")):
                if any(part.startswith(".") for part in q.relative_to(p).parts):  # atomic-write temps, hidden
                    continue
                if q.is_dir() and ((q / "metadata.yaml").exists() or is_export_only(q)):
                    found.append(q)
                elif (
                    q.is_file()
                    and q.suffix in RECORDING_SUFFIXES
                    and not any((parent / "metadata.yaml").exists() for parent in q.parents)
                ):
                    found.append(q)
            out.extend(found)
        else:
            out.append(p)
    seen: set[Path] = set()
    unique = []
    for p in out:
        if p not in seen:
            seen.add(p)
            unique.append(p)
    return unique
