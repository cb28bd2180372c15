"""ROS1 `.bag` files and ROS2 bag directories (sqlite3 or mcap storage), through rosbags, without ROS.

Reading returns the same `RawTopic` records as the MCAP reader (serialized payloads per topic), with
the message count the container declares (ROS1 connection index, rosbag2 `metadata.yaml`) kept beside
the count actually read, so a reader that silently yields fewer messages is detected.
"""

from __future__ import annotations

import shutil
import sqlite3
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, TypedDict, cast

import numpy as np

from sa_cli.data import IntArray
from sa_cli.errors import LogFormatError, SaError
from sa_cli.outputs import check_writable
from sa_cli.replay.mcap_io import RawTopic, bounded_decompress, read_mcap
from sa_cli.replay.msgs import md5sum, msgdef, normalize_type, typestore
from sa_cli.safe_names import confined

if TYPE_CHECKING:
    from rosbags.rosbag1 import Reader


class _TopicMeta(TypedDict):
    """What a raw topic is built with besides its messages."""

    msgtype: str
    encoding: str
    schema_encoding: str
    schema: str
    declared: int | None


class _SerializedTopic(Protocol):
    """A topic to write (`writer.TopicColumns`): its name, type and the log time of each message."""

    @property
    def topic(self) -> str: ...

    @property
    def msgtype(self) -> str: ...

    @property
    def log_ns(self) -> IntArray: ...


# metadata.yaml as rosbag2 writes it (the parts read here); a file of another shape fails where it is read
# and is reported as unreadable metadata.
class _YamlTopicMetadata(TypedDict, total=False):
    name: str
    type: str
    serialization_format: str
    offered_qos_profiles: str


class _YamlTopicCount(TypedDict, total=False):
    topic_metadata: _YamlTopicMetadata
    message_count: int


class _YamlBagInfo(TypedDict, total=False):
    storage_identifier: str
    relative_file_paths: list[str]
    topics_with_message_count: list[_YamlTopicCount]
    compression_format: str


class _YamlMetadata(TypedDict):
    rosbag2_bagfile_information: _YamlBagInfo


class _Ros2Meta(TypedDict):
    """The parts of a bag directory's metadata.yaml we use (`_ros2_metadata`)."""

    storage: str
    topics: dict[str, tuple[str, str, int]]  # name -> (type, serialization format, message count)
    files: list[str]
    qos: dict[str, str]
    types: dict[str, str]  # name -> the type as written
    compression: str


def _raw_topics(items: dict[str, list[tuple[int, bytes]]], meta: dict[str, _TopicMeta]) -> list[RawTopic]:
    out = []
    for topic, msgs in items.items():
        m = meta[topic]
        out.append(
            RawTopic.from_messages(
                topic, m["msgtype"], m["encoding"], m["schema_encoding"], m["schema"], msgs, m.get("declared")
            )
        )
    return out


def read_rosbag1(path: str | Path, topics: set[str] | None = None) -> tuple[list[RawTopic], list[str]]:
    """Read a ROS1 bag (bz2/lz4 chunks, unsorted chunks) into raw topics.

    Raises:
        LogFormatError: not a ROS1 bag, or unreadable.
    """
    from rosbags.rosbag1 import Reader, ReaderError

    path = Path(path)
    if path.stat().st_size == 0:
        raise LogFormatError("empty file (not a ROS1 bag)", path)
    with open(path, "rb") as fh:
        if not fh.read(13).startswith(b"#ROSBAG V2.0"):
            raise LogFormatError("not a ROS1 bag (missing '#ROSBAG V2.0' header)", path)
    items: dict[str, list[tuple[int, bytes]]] = {}
    meta: dict[str, _TopicMeta] = {}
    problems: list[str] = []
    try:
        with Reader(path) as reader:
            _bound_chunks(reader, path)
            # What the container declares: the chunk-info records' per-connection counts. The message
            # index (what rosbags reads by) is checked against them, so a damaged index that loses a
            # topic's messages is reported instead of yielding fewer (or none) in silence.
            chunk_counts: dict[int, int] = {}
            for ci in reader.chunk_infos:
                for cid, n in ci.connection_counts.items():
                    chunk_counts[cid] = chunk_counts.get(cid, 0) + int(n)
            known = {c.id for c in reader.connections}
            orphans = {cid: n for cid, n in chunk_counts.items() if cid not in known and n}
            if orphans:
                problems.append(
                    f"chunk info lists {sum(orphans.values())} message(s) of connection id(s) "
                    f"{', '.join(map(str, sorted(orphans)))} that no connection record declares (damaged index)"
                )
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            for c in conns:
                if c.topic not in meta:
                    meta[c.topic] = {
                        "msgtype": c.msgtype,
                        "encoding": "ros1",
                        "schema_encoding": "ros1msg",
                        "schema": c.msgdef.data if hasattr(c.msgdef, "data") else str(c.msgdef),
                        "declared": 0,
                    }
                    items[c.topic] = []
                indexed, declared = int(c.msgcount), chunk_counts.get(c.id, 0)
                if indexed != declared:
                    problems.append(
                        f"{c.topic}: the message index lists {indexed} message(s), the chunk info {declared} "
                        "(damaged index)"
                    )
                m = meta[c.topic]
                m["declared"] = (m["declared"] or 0) + max(indexed, declared)
            for conn, ts, data in reader.messages(connections=conns):
                items[conn.topic].append((ts, bytes(data)))
    except SaError:
        raise
    except ReaderError as exc:
        raise LogFormatError(f"cannot read ROS1 bag: {_first_line(exc)}", path) from None
    except Exception as exc:  # struct.error, AssertionError, KeyError...: whatever a damaged bag makes rosbags raise
        raise LogFormatError(f"corrupt ROS1 bag ({type(exc).__name__}{_colon(exc)})", path) from None
    return _raw_topics(items, meta), problems


def _first_line(exc: BaseException) -> str:
    text = str(exc)
    return text.splitlines()[0] if text else type(exc).__name__


def _colon(exc: BaseException) -> str:
    text = str(exc)
    return f": {text.splitlines()[0]}" if text else ""


def _bound_chunks(reader: Reader, path: Path) -> None:
    """Make every chunk of an open rosbags ROS1 reader decompress bounded by the size its header declares."""
    from rosbags.rosbag1.reader import Header, RecordType

    file_size = path.stat().st_size
    bio = reader.bio
    assert bio is not None, "called on an open reader"
    for ci in reader.chunk_infos:
        chunk = reader.chunks.get(ci.pos)
        if chunk is None:
            continue
        if chunk.datapos + chunk.datasize > file_size:
            raise LogFormatError(
                f"chunk at byte {ci.pos} declares {chunk.datasize:,} data bytes, beyond the end of the file "
                "(truncated or corrupt)",
                path,
            )
        bio.seek(ci.pos)
        header = Header.read(bio, RecordType.CHUNK)
        size, compression = header.get_uint32("size"), header.get_string("compression")
        where = f"chunk at byte {ci.pos}"

        def decompress(data: bytes, _c: str = compression, _n: int = size, _w: str = where) -> bytes:
            return bounded_decompress(_c, data, _n, path, _w)

        reader.chunks[ci.pos] = chunk._replace(decompressor=decompress)


def _ros2_metadata(path: Path) -> _Ros2Meta:
    """The parts of a bag directory's metadata.yaml we use: storage, files, per-topic type/format/count.

    Raises:
        LogFormatError: unreadable or incomplete metadata.yaml.
    """
    try:
        doc = cast("_YamlMetadata", load_yaml_plain((path / "metadata.yaml").read_bytes(), path / "metadata.yaml"))
        info = doc["rosbag2_bagfile_information"]
        topics: dict[str, tuple[str, str, int]] = {}
        qos: dict[str, str] = {}
        types: dict[str, str] = {}
        for t in info.get("topics_with_message_count", []) or []:
            tm = t["topic_metadata"]
            topics[tm["name"]] = (
                normalize_type(tm["type"]),
                tm.get("serialization_format", "cdr"),
                int(t.get("message_count", 0)),
            )
            qos[tm["name"]] = tm.get("offered_qos_profiles", "")
            types[tm["name"]] = tm["type"]
        files = [str(f) for f in info.get("relative_file_paths", []) or []]
        return {
            "storage": str(info.get("storage_identifier", "")),
            "topics": topics,
            "files": files,
            "qos": qos,
            "types": types,
            "compression": str(info.get("compression_format", "") or ""),
        }
    except LogFormatError:
        raise
    except Exception as exc:
        raise LogFormatError(f"unreadable metadata.yaml: {str(exc).splitlines()[0]}", path) from None


MAX_YAML_BYTES = 16 << 20  # a metadata.yaml is a few KB; refuse anything this large before parsing


def load_yaml_plain(text: str | bytes, where: str | Path) -> object:
    """Parse YAML that may not use anchors/aliases (no "billion laughs" expansion), size-capped.

    Raises:
        LogFormatError: aliases, too large, not UTF-8, or not YAML.
    """
    from ruamel.yaml import YAML
    from ruamel.yaml.events import AliasEvent

    if isinstance(text, bytes):
        if len(text) > MAX_YAML_BYTES:
            raise LogFormatError(f"YAML of {len(text):,} bytes is too large (more than {MAX_YAML_BYTES:,})", where)
        try:
            text = text.decode("utf-8")
        except UnicodeDecodeError:
            raise LogFormatError("not UTF-8 text", where) from None
    if len(text) > MAX_YAML_BYTES:
        raise LogFormatError(f"YAML of {len(text):,} characters is too large", where)
    try:
        if any(isinstance(ev, AliasEvent) for ev in YAML(typ="safe").parse(text)):
            raise LogFormatError("YAML aliases (*name) are not allowed in bag metadata (refused unexpanded)", where)
        doc: object = YAML(typ="safe").load(text)
        return doc
    except LogFormatError:
        raise
    except Exception as exc:
        raise LogFormatError(f"not valid YAML: {_first_line(exc)}", where) from None


def read_rosbag2(path: str | Path, topics: set[str] | None = None) -> tuple[list[RawTopic], list[str]]:
    """Read a ROS2 bag directory (see `_read_rosbag2`); whatever a damaged bag raises is the bag's problem.

    Raises:
        LogFormatError: unreadable bag.
    """
    try:
        return _read_rosbag2(path, topics)
    except SaError:
        raise
    except Exception as exc:
        raise LogFormatError(f"corrupt ROS2 bag ({type(exc).__name__}{_colon(exc)})", path) from None


def _read_rosbag2(path: str | Path, topics: set[str] | None = None) -> tuple[list[RawTopic], list[str]]:
    """Read a ROS2 bag directory (sqlite3 or mcap storage) into raw topics.

    The storage files are read directly (sqlite3 tables, or our MCAP reader) because rosbags'
    directory reader silently yields nothing when `metadata.yaml` and the storage disagree (QoS);
    counts read are compared with those `metadata.yaml` declares by the caller.

    Raises:
        LogFormatError: missing/unreadable metadata, unknown storage or serialization format.
    """
    path = Path(path)
    if not (path / "metadata.yaml").exists():
        raise LogFormatError("not a ROS2 bag directory (no metadata.yaml)", path)
    meta = _ros2_metadata(path)
    storage = meta["storage"]
    if storage not in ("mcap", "sqlite3"):
        raise LogFormatError(f"unknown rosbag2 storage {storage!r} (expected mcap or sqlite3)", path)
    if meta["compression"]:
        raise LogFormatError(f"compressed rosbag2 ({meta['compression']}) is not supported", path)
    declared = {k: v[2] for k, v in meta["topics"].items()}
    for topic, (_, fmt, _) in meta["topics"].items():
        if fmt != "cdr" and (topics is None or topic in topics):
            raise LogFormatError(f"topic {topic}: unknown serialization format {fmt!r} (expected 'cdr')", path)
    # storage files named by metadata.yaml must lie inside the bag directory (no "../", no absolute paths)
    files = [confined(path, f, "storage file", path / "metadata.yaml", LogFormatError) for f in meta["files"]] or (
        sorted(path.glob("*.db3")) + sorted(path.glob("*.mcap"))
    )
    missing = [f.name for f in files if not f.exists()]
    if missing:
        raise LogFormatError(f"storage file(s) listed in metadata.yaml missing: {', '.join(missing)}", path)
    problems: list[str] = []
    for topic, typ in meta["types"].items():
        if typ.count("/") == 1:
            problems.append(f"{topic}: type {typ!r} has no '/msg/' (read as {normalize_type(typ)})")
    storage_qos: dict[str, str] = {}
    out: list[RawTopic] = []
    if storage == "mcap" or (files and files[0].suffix == ".mcap"):
        merged: dict[str, list[RawTopic]] = {}
        for f in files:
            rts, probs = read_mcap(f, topics)
            problems.extend(probs)
            for rt in rts:
                merged.setdefault(rt.topic, []).append(rt)
        for topic, parts in merged.items():
            rt = parts[0] if len(parts) == 1 else _concat(parts)
            if "offered_qos_profiles" in rt.metadata:
                storage_qos[topic] = rt.metadata["offered_qos_profiles"]
            rt.declared = declared.get(topic)
            out.append(rt)
    else:
        items: dict[str, list[tuple[int, bytes]]] = {}
        tmeta: dict[str, _TopicMeta] = {}
        for f in files:
            try:
                con = sqlite3.connect(f"file:{f}?immutable=1", uri=True)
                tables = {r[0] for r in con.execute("select name from sqlite_master where type='table'")}
                defs: dict[str, tuple[str, str]] = {}
                if "message_definitions" in tables:
                    for name, enc, text in con.execute(
                        "select topic_type, encoding, encoded_message_definition from message_definitions"
                    ):
                        defs[normalize_type(name)] = (enc, text)
                tcols = [r[1] for r in con.execute("pragma table_info(topics)")]
                qcol = "offered_qos_profiles" if "offered_qos_profiles" in tcols else "''"
                rows = con.execute(f"select id, name, type, serialization_format, {qcol} from topics").fetchall()
                for tid, name, typ, _fmt, qos in rows:
                    if qos:
                        storage_qos[name] = qos
                    if topics is not None and name not in topics:
                        continue
                    mt = normalize_type(typ)
                    enc, text = defs.get(mt, ("", ""))
                    tmeta.setdefault(
                        name,
                        {
                            "msgtype": mt,
                            "encoding": "cdr",
                            "schema_encoding": enc,
                            "schema": text,
                            "declared": declared.get(name),
                        },
                    )
                    lst = items.setdefault(name, [])
                    lst.extend(con.execute("select timestamp, data from messages where topic_id = ?", (tid,)))
                con.close()
            except sqlite3.DatabaseError as exc:
                raise LogFormatError(f"corrupt sqlite3 storage {f.name}: {_first_line(exc)[:200]}", path) from None
        out = _raw_topics(items, tmeta)
    differ = [t for t, q in storage_qos.items() if _qos_differs(meta["qos"].get(t, ""), q)]
    if differ:
        problems.append(
            f"QoS in metadata.yaml differs from the storage's for {', '.join(differ)} (rosbags' directory "
            "reader yields no messages for such bags; read from the storage directly)"
        )
    seen = {rt.topic for rt in out}
    for topic, count in declared.items():
        if topic not in seen and (topics is None or topic in topics) and count:
            mt = meta["topics"][topic][0]
            out.append(
                RawTopic(
                    topic,
                    mt,
                    "cdr",
                    "",
                    "",
                    np.zeros(0, np.int64),
                    b"",
                    np.zeros(0, np.int64),
                    np.zeros(0, np.int64),
                    count,
                )
            )
    return out, problems


def _qos_differs(a: str, b: str) -> bool:
    """Whether two QoS profile texts differ (parsed without alias expansion; as text when not plain YAML)."""
    if not a or not b:
        return False
    try:
        return load_yaml_plain(a, "QoS") != load_yaml_plain(b, "QoS")
    except LogFormatError:
        return a.strip() != b.strip()


def _concat(parts: list[RawTopic]) -> RawTopic:
    base = np.cumsum([0] + [len(p.data) for p in parts])[:-1]
    first = parts[0]
    log = np.concatenate([p.log_ns for p in parts])
    starts = np.concatenate([p.starts + b for p, b in zip(parts, base, strict=True)])
    lens = np.concatenate([p.lengths for p in parts])
    order = np.argsort(log, kind="stable")
    return RawTopic(
        first.topic,
        first.msgtype,
        first.encoding,
        first.schema_encoding,
        first.schema,
        log[order],
        b"".join(p.data for p in parts),
        starts[order],
        lens[order],
        None,
        first.metadata,
    )


# -------------------------------------------------------------------------------------------- writing


def _messages(topics: Sequence[tuple[_SerializedTopic, bytes, IntArray]]) -> list[tuple[int, int, bytes]]:
    """(log_ns, topic index, payload) of every message, in time order."""
    out: list[tuple[int, int, bytes]] = []
    for k, (tc, buf, starts) in enumerate(topics):
        for i, ns in enumerate(tc.log_ns.tolist()):
            out.append((ns, k, buf[starts[i] : starts[i + 1]]))
    out.sort(key=lambda m: (m[0], m[1]))
    return out


def write_rosbag1(
    path: str | Path, topics: Sequence[tuple[_SerializedTopic, bytes, IntArray]], force: bool = False
) -> None:
    """Write serialized ROS1 topics (from `writer.merge_topics(..., ros_version=1)`) as a `.bag`."""
    from rosbags.rosbag1 import Writer

    path = check_writable(path, force)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.bag")
    if tmp.exists():
        tmp.unlink()
    store = typestore(1)
    writer = Writer(tmp)
    writer.set_compression(Writer.CompressionFormat.LZ4)
    with writer:
        conns = [
            writer.add_connection(
                tc.topic,
                tc.msgtype,
                typestore=store,
                msgdef=msgdef(tc.msgtype, 1),
                md5sum=md5sum(tc.msgtype),
                latching=1 if tc.topic in ("/sa/trial", "/sa/goals") else None,
            )
            for tc, _, _ in topics
        ]
        for ns, k, data in _messages(topics):
            writer.write(conns[k], ns, data)
    tmp.replace(path)


def write_rosbag2(
    path: str | Path,
    topics: Sequence[tuple[_SerializedTopic, bytes, IntArray]],
    storage: str = "mcap",
    force: bool = False,
) -> None:
    """Write serialized CDR topics as a ROS2 bag directory (storage ``mcap`` or ``sqlite3``)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    path = Path(path)
    check_writable(path, force)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp_parent = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    tmp = tmp_parent / path.name
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    store = typestore(2)
    with Writer(tmp, version=9, storage_plugin=plugin) as writer:
        conns = [writer.add_connection(tc.topic, tc.msgtype, typestore=store) for tc, _, _ in topics]
        for ns, k, data in _messages(topics):
            writer.write(conns[k], ns, data)
    try:
        if path.exists():
            shutil.rmtree(path) if path.is_dir() else path.unlink()
        tmp.replace(path)
    finally:
        shutil.rmtree(tmp_parent, ignore_errors=True)
