"""ROS1 bags read through their index, with numpy: every message of a chunk located at once.

A ROS1 bag (format 2.0) ends with an index: its connection records, then one chunk-info record per chunk.
After each chunk record come index-data records, one per connection in the chunk, each a table of
``(secs, nsecs, offset)`` of that connection's messages inside the uncompressed chunk. Here those tables are
read as numpy arrays; the message-data records they point at are located with vectorized reads (header
length, data length) and checked against the index (the record's ``op``, ``conn`` and ``time`` header fields
must be the index's), and every payload of a topic is gathered into one buffer with one fancy index.

Messages come out in the order of rosbags' reader (time, then chunk position, then offset in the chunk).
Anything unusual (an unindexed or encrypted bag, an index pointing at a connection record, an unknown
compression) raises `NotIndexed`; callers then read the bag with rosbags, which reports the problem.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from sa_cli.data import ByteArray, IntArray
from sa_cli.replay.mcap_io import RawTopic, bounded_decompress

_U32 = struct.Struct("<I")
_INDEX = np.dtype([("sec", "<u4"), ("nsec", "<u4"), ("off", "<u4")])


class NotIndexed(Exception):
    """This bag is not one the indexed reader handles (read it with rosbags)."""


def _fields(buf: bytes | memoryview, pos: int, size: int) -> dict[str, tuple[int, int]]:
    """Header fields of a record: name -> (offset of the value in `buf`, length of the value)."""
    out: dict[str, tuple[int, int]] = {}
    end = pos + size
    while pos < end:
        flen = _U32.unpack_from(buf, pos)[0]
        pos += 4
        if flen == 0 or pos + flen > end:
            raise NotIndexed("bad header field")
        field = bytes(buf[pos : pos + min(flen, 32)])
        eq = field.find(b"=")
        if eq < 0:
            raise NotIndexed("header field without '='")
        out[field[:eq].decode("ascii", "replace")] = (pos + eq + 1, flen - eq - 1)
        pos += flen
    return out


def _record(buf: bytes, pos: int) -> tuple[dict[str, tuple[int, int]], int, int, int]:
    """(header fields, data offset, data length, next record offset) of the record at `pos`."""
    if pos + 4 > len(buf):
        raise NotIndexed("record past the end of the file")
    hl = _U32.unpack_from(buf, pos)[0]
    fields = _fields(buf, pos + 4, hl)
    dpos = pos + 4 + hl
    if dpos + 4 > len(buf):
        raise NotIndexed("record past the end of the file")
    dl = _U32.unpack_from(buf, dpos)[0]
    if dpos + 4 + dl > len(buf):
        raise NotIndexed("record data past the end of the file")
    return fields, dpos + 4, dl, dpos + 4 + dl


def _value(buf: bytes | memoryview, fields: dict[str, tuple[int, int]], name: str) -> bytes:
    if name not in fields:
        raise NotIndexed(f"header field {name!r} missing")
    off, size = fields[name]
    return bytes(buf[off : off + size])


def _u(buf: bytes | memoryview, fields: dict[str, tuple[int, int]], name: str, size: int = 4) -> int:
    v = _value(buf, fields, name)
    if len(v) != size:
        raise NotIndexed(f"header field {name!r} of {len(v)} bytes")
    return int.from_bytes(v, "little")


def _op(buf: bytes | memoryview, fields: dict[str, tuple[int, int]]) -> int:
    return _u(buf, fields, "op", 1)


def _normalize_topic(name: str) -> str:
    return f"{'/' * (name[:1] == '/')}{'/'.join(x for x in name.split('/') if x)}"


def _normalize_type(name: str) -> str:
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else name


def _decompress(compression: str, data: bytes | memoryview) -> bytes | memoryview:
    if compression == "none":
        return data
    if compression == "bz2":
        import bz2

        return bz2.decompress(data)
    if compression == "lz4":
        from lz4.frame import decompress

        out: bytes = decompress(data)  # lz4 ships no type hints
        return out
    raise NotIndexed(f"compression {compression!r}")


def _locate(
    chunk: ByteArray, offs: IntArray, conn: int, times: IntArray, raw: bytes | memoryview
) -> tuple[IntArray, IntArray]:
    """(payload start, payload length) in `chunk` of the message-data records at `offs`, checked against the index."""
    n = chunk.shape[0]
    if offs.size and int(offs.max()) + 4 > n:
        raise NotIndexed("index offset past the chunk")
    hl = chunk[offs[:, None] + np.arange(4)].view("<u4").reshape(-1).astype(np.int64)
    dstart = offs + 4 + hl + 4
    if offs.size and int((dstart).max()) > n:
        raise NotIndexed("record past the chunk")
    dl = chunk[(dstart - 4)[:, None] + np.arange(4)].view("<u4").reshape(-1).astype(np.int64)
    if offs.size and int((dstart + dl).max()) > n:
        raise NotIndexed("message past the chunk")
    for h in np.unique(hl).tolist():
        sel = np.flatnonzero(hl == h)
        first = int(offs[sel[0]])
        fields = _fields(raw, first + 4, int(h))
        if _op(raw, fields) != 2:
            raise NotIndexed("index entry is not a message record")
        coff, csize = fields.get("conn", (0, 0))
        toff, tsize = fields.get("time", (0, 0))
        if csize != 4 or tsize != 8:
            raise NotIndexed("message record without conn/time")
        # Every record of this header length must have the same field names at the same places.
        names = np.ones(int(h), bool)
        names[coff - first - 4 : coff - first] = False
        names[toff - first - 4 : toff - first + 4] = False
        keep = np.flatnonzero(names) + 4
        heads = chunk[offs[sel][:, None] + keep]
        if not (heads == heads[0]).all():
            raise NotIndexed("message records of one header length differ")
        c = chunk[(offs[sel] + (coff - first))[:, None] + np.arange(4)].view("<u4").reshape(-1)
        t = chunk[(offs[sel] + (toff - first))[:, None] + np.arange(8)].view("<u4").reshape(-1, 2).astype(np.int64)
        if np.any(c != conn) or np.any(t[:, 0] * 1_000_000_000 + t[:, 1] != times[sel]):
            raise NotIndexed("message records disagree with the index")
    return dstart, dl


def read_rosbag1_indexed(path: str | Path, topics: set[str] | None = None) -> list[RawTopic]:
    """Read a ROS1 bag's messages through its index into raw topics (as `rosbag_io.read_rosbag1` does).

    Raises:
        NotIndexed: a bag this reader does not handle (read it with rosbags instead).
        OSError: unreadable file.
    """
    raw = Path(path).read_bytes()
    if not raw.startswith(b"#ROSBAG V2.0\n"):
        raise NotIndexed("not a ROS1 bag 2.0")
    fields, _, _, _ = _record(raw, 13)
    if _op(raw, fields) != 3:
        raise NotIndexed("no bag header record")
    if "encryptor" in fields and _value(raw, fields, "encryptor"):
        raise NotIndexed("encrypted bag")
    index_pos = _u(raw, fields, "index_pos", 8)
    conn_count = _u(raw, fields, "conn_count")
    chunk_count = _u(raw, fields, "chunk_count")
    if index_pos == 0:
        raise NotIndexed("bag is not indexed")
    if chunk_count == 0:
        return []  # as rosbags' reader: a bag without chunks has no connections either
    pos = index_pos
    conns: dict[int, tuple[str, str, str]] = {}  # id -> (topic, type, definition)
    order: list[int] = []
    for _ in range(conn_count):
        fields, dpos, dl, pos = _record(raw, pos)
        if _op(raw, fields) != 7:
            raise NotIndexed("expected a connection record")
        cid = _u(raw, fields, "conn")
        topic = _normalize_topic(_value(raw, fields, "topic").decode())
        cf = _fields(raw, dpos, dl)
        conns[cid] = (
            topic,
            _normalize_type(_value(raw, cf, "type").decode()),
            _value(raw, cf, "message_definition").decode() if "message_definition" in cf else "",
        )
        order.append(cid)
    chunk_pos: list[int] = []
    declared: dict[int, int] = {}  # per connection: the counts the chunk-info records declare
    for _ in range(chunk_count):
        fields, cdpos, cdl, pos = _record(raw, pos)
        if _op(raw, fields) != 6 or _u(raw, fields, "ver") != 1:
            raise NotIndexed("expected a chunk-info record")
        chunk_pos.append(_u(raw, fields, "chunk_pos", 8))
        counts = np.frombuffer(raw, "<u4", (cdl // 8) * 2, cdpos).reshape(-1, 2)
        for cid, n in counts.tolist():
            declared[cid] = declared.get(cid, 0) + n
    if any(cid not in conns and n for cid, n in declared.items()):
        raise NotIndexed("chunk info of an unknown connection")  # rosbags' path reports it
    wanted = {cid for cid, (t, _, _) in conns.items() if topics is None or t in topics}
    # per connection: lists of (time, chunk position, offset in the chunk, payload start in `blobs`, length)
    parts: dict[int, list[tuple[IntArray, int, IntArray, IntArray, IntArray]]] = {cid: [] for cid in conns}
    blobs: list[bytes | memoryview] = []  # the uncompressed chunks, end to end: the topics' buffer
    base = 0
    for cpos in chunk_pos:
        fields, dpos, dl, nxt = _record(raw, cpos)
        if _op(raw, fields) != 5:
            raise NotIndexed("expected a chunk record")
        size = _u(raw, fields, "size")
        compression = _value(raw, fields, "compression").decode()
        cbytes: bytes | memoryview
        if compression in ("bz2", "lz4"):  # bounded by the declared size and SA_MAX_CHUNK_BYTES
            cbytes = bounded_decompress(compression, memoryview(raw)[dpos : dpos + dl], size, path,
                                        f"chunk at byte {cpos}")
        else:
            cbytes = _decompress(compression, memoryview(raw)[dpos : dpos + dl])
        if len(cbytes) != size:
            raise NotIndexed("chunk size differs from its header")
        chunk = np.frombuffer(cbytes, np.uint8)
        pos = nxt
        while pos < index_pos and pos + 4 <= len(raw):
            fields, ipos, il, after = _record(raw, pos)
            if _op(raw, fields) != 4:
                break
            pos = after
            cid = _u(raw, fields, "conn")
            if cid not in conns:
                raise NotIndexed("index data of an unknown connection")
            if cid not in wanted:
                continue
            if _u(raw, fields, "ver") != 1 or il != 12 * _u(raw, fields, "count"):
                raise NotIndexed("index data record")
            ent = np.frombuffer(raw, _INDEX, il // 12, ipos)
            times = ent["sec"].astype(np.int64) * 1_000_000_000 + ent["nsec"].astype(np.int64)
            offs = ent["off"].astype(np.int64)
            start, length = _locate(chunk, offs, cid, times, cbytes)
            parts[cid].append((times, cpos, offs, start + base, length))
        blobs.append(cbytes)
        base += len(cbytes)
    data = b"".join(blobs) if any(parts.values()) else b""
    by_topic: dict[str, list[int]] = {}
    for cid in order:
        if cid in wanted:
            by_topic.setdefault(conns[cid][0], []).append(cid)
    out = []
    for topic, cids in by_topic.items():
        pieces = [p for cid in cids for p in parts[cid]]
        first = conns[cids[0]]
        if pieces:
            times = np.concatenate([p[0] for p in pieces])
            cposs = np.concatenate([np.full(p[0].shape[0], p[1], np.int64) for p in pieces])
            offs = np.concatenate([p[2] for p in pieces])
            starts = np.concatenate([p[3] for p in pieces])
            lengths = np.concatenate([p[4] for p in pieces])
        else:
            times = cposs = offs = starts = lengths = np.zeros(0, np.int64)
        sort = np.lexsort((offs, cposs, times))
        out.append(
            RawTopic(
                topic, first[1], "ros1", "ros1msg", first[2], times[sort], data, starts[sort], lengths[sort],
                sum(declared.get(cid, 0) for cid in cids),  # read vs declared is compared by the caller
            )
        )
    return out
