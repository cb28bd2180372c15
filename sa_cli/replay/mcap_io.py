"""MCAP files: a vectorized writer and a fast reader, with `mcap`'s streaming reader as the fallback.

The writer lays out whole chunks with numpy (one Message record per sample, sorted by log time) and
writes a complete summary (schemas, channels, statistics, chunk indexes, message indexes, summary
offsets), so `mcap`'s seeking reader, rosbags and Foxglove open the files. The fast reader uses the
chunk and message indexes to gather every message of a channel at once; files without a usable
summary (crashed recorders, exotic layouts such as ``-ch-chx-mx``) are read record by record with
`mcap`'s `StreamReader`, which recovers the messages before a truncation.
"""

from __future__ import annotations

import dataclasses
import struct
import warnings
import zlib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sa_cli.data import ByteArray, IntArray
from sa_cli.errors import ConfigError, LogFormatError

MAGIC = b"\x89MCAP0\r\n"
_CHUNK_BYTES = 4 << 20

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_SUMMARY_OFFSET, OP_DATA_END = 0x07, 0x08, 0x0B, 0x0E, 0x0F
_MSG_HDR = np.dtype(
    [("op", "u1"), ("len", "<u8"), ("channel", "<u2"), ("seq", "<u4"), ("log", "<u8"), ("pub", "<u8")]
)  # packed, 31 bytes


class RecoveredWarning(UserWarning):
    """A damaged recording was partly read (the message says how much was recovered)."""


@dataclass
class RawTopic:
    """Every message of one topic (channel), still serialized.

    `data[starts[i]:starts[i] + lengths[i]]` is message i; `log_ns` its log time (int64 ns).
    """

    topic: str
    msgtype: str
    encoding: str  # message encoding: cdr, ros1, json, ...
    schema_encoding: str  # ros2msg, ros2idl, ros1msg, jsonschema, "" (schemaless)
    schema: str
    log_ns: IntArray
    data: bytes
    starts: IntArray
    lengths: IntArray
    declared: int | None = None  # message count the container declares (statistics / metadata)
    metadata: dict[str, str] = field(default_factory=dict)

    @property
    def count(self) -> int:
        return int(self.log_ns.shape[0])

    @classmethod
    def from_messages(
        cls,
        topic: str,
        msgtype: str,
        encoding: str,
        schema_encoding: str,
        schema: str,
        items: Sequence[tuple[int, bytes]],
        declared: int | None = None,
        metadata: dict[str, str] | None = None,
    ) -> RawTopic:
        """A raw topic from (log_ns, payload) pairs in file order, sorted by log time (stable)."""
        log_ns = np.array([t for t, _ in items], np.int64)
        lens = np.array([len(d) for _, d in items], np.int64)
        starts = np.zeros(len(items), np.int64)
        if len(items) > 1:
            np.cumsum(lens[:-1], out=starts[1:])
        order = np.argsort(log_ns, kind="stable")
        return cls(
            topic, msgtype, encoding, schema_encoding, schema, log_ns[order], b"".join(d for _, d in items),
            starts[order], lens[order], declared, dict(metadata or {}),
        )

    def payloads(self) -> list[bytes]:
        """Message payloads as separate bytes objects (for per-message decoders)."""
        d = self.data
        return [d[s : s + n] for s, n in zip(self.starts.tolist(), self.lengths.tolist(), strict=True)]


@dataclass
class OutTopic:
    """A topic to write: serialized payloads in one buffer plus their log times."""

    topic: str
    msgtype: str
    schema: str  # ros2msg definition text
    log_ns: IntArray
    data: bytes
    starts: IntArray  # (N + 1,) offsets into data
    schema_encoding: str = "ros2msg"
    encoding: str = "cdr"
    metadata: dict[str, str] = field(default_factory=dict)


# -------------------------------------------------------------------------------------------- writing


def _s(text: str) -> bytes:
    b = text.encode()
    return struct.pack("<I", len(b)) + b


def _rec(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


def _map_ss(d: dict[str, str]) -> bytes:
    body = b"".join(_s(k) + _s(v) for k, v in sorted(d.items()))
    return struct.pack("<I", len(body)) + body


def _uncompressed(b: bytes) -> bytes:
    return b


def write_mcap(path: str | Path, topics: Sequence[OutTopic], compression: str = "zstd", profile: str = "ros2") -> None:
    """Write an MCAP file (ROS 2 profile) holding `topics`.

    Args:
        path: output file (overwritten; callers handle --force and atomicity).
        topics: one entry per channel.
        compression: ``zstd``, ``lz4`` or ``""`` (none).
        profile: MCAP profile string.
    """
    compress: Callable[[bytes], bytes]
    if compression == "zstd":
        import zstandard

        compress = zstandard.ZstdCompressor(level=1).compress
    elif compression == "lz4":
        import lz4.frame

        compress = lz4.frame.compress
    else:
        compression = ""
        compress = _uncompressed

    schemas: dict[tuple[str, str, str], int] = {}
    head = bytearray(MAGIC)
    head += _rec(OP_HEADER, _s(profile) + _s("sa"))
    schema_recs, channel_recs = [], []
    for cid, t in enumerate(topics, start=1):
        key = (t.msgtype, t.schema_encoding, t.schema)
        if key not in schemas:
            schemas[key] = len(schemas) + 1
            schema_recs.append(
                _rec(
                    OP_SCHEMA,
                    struct.pack("<H", schemas[key])
                    + _s(t.msgtype)
                    + _s(t.schema_encoding)
                    + struct.pack("<I", len(t.schema.encode()))
                    + t.schema.encode(),
                )
            )
        channel_recs.append(
            _rec(OP_CHANNEL, struct.pack("<HH", cid, schemas[key]) + _s(t.topic) + _s(t.encoding) + _map_ss(t.metadata))
        )
    head += b"".join(schema_recs) + b"".join(channel_recs)

    # All messages, sorted by log time (stable over channel order).
    n_per = [int(t.log_ns.shape[0]) for t in topics]
    total = sum(n_per)
    log = np.concatenate([np.asarray(t.log_ns, np.int64) for t in topics]) if topics else np.zeros(0, np.int64)
    chan = np.repeat(np.arange(1, len(topics) + 1, dtype=np.uint16), n_per)
    seq = np.concatenate([np.arange(n, dtype=np.uint32) for n in n_per]) if topics else np.zeros(0, np.uint32)
    blob = np.frombuffer(b"".join(t.data for t in topics), np.uint8)
    base = np.cumsum([0] + [len(t.data) for t in topics])[:-1]
    src = (
        np.concatenate([np.asarray(t.starts[:-1], np.int64) + b for t, b in zip(topics, base, strict=True)])
        if topics
        else np.zeros(0, np.int64)
    )
    lens = (
        np.concatenate([np.diff(np.asarray(t.starts, np.int64)) for t in topics]) if topics else np.zeros(0, np.int64)
    )
    order = np.argsort(log, kind="stable")
    log, chan, seq, src, lens = log[order], chan[order], seq[order], src[order], lens[order]
    rec_len = lens + 31

    body = bytearray()
    chunk_indexes: list[bytes] = []
    counts = np.bincount(chan, minlength=len(topics) + 1)
    data_start = len(head)
    out = bytearray(head)
    i = 0
    while i < total:
        csum = np.cumsum(rec_len[i:])
        j = i + max(1, int(np.searchsorted(csum, _CHUNK_BYTES, side="right")))
        chunk_bytes, positions = _chunk_records(log[i:j], chan[i:j], seq[i:j], src[i:j], lens[i:j], blob)
        compressed = compress(chunk_bytes)
        crc = zlib.crc32(chunk_bytes)
        cbody = struct.pack("<QQQI", int(log[i:j].min()), int(log[i:j].max()), len(chunk_bytes), crc)
        cbody += _s(compression) + struct.pack("<Q", len(compressed)) + compressed
        chunk_start = len(out)
        out += _rec(OP_CHUNK, cbody)
        chunk_len = len(out) - chunk_start
        # Message indexes, one per channel present in this chunk.
        mi_offsets: dict[int, int] = {}
        mi_start = len(out)
        cseg = chan[i:j]
        for cid in np.unique(cseg).tolist():
            sel = cseg == cid
            pairs = np.empty((int(sel.sum()), 2), "<u8")
            pairs[:, 0] = log[i:j][sel]
            pairs[:, 1] = positions[sel]
            mi_offsets[cid] = len(out)
            out += _rec(OP_MESSAGE_INDEX, struct.pack("<HI", cid, pairs.nbytes) + pairs.tobytes())
        mi_len = len(out) - mi_start
        mio = b"".join(struct.pack("<HQ", k, v) for k, v in mi_offsets.items())
        chunk_indexes.append(
            _rec(
                OP_CHUNK_INDEX,
                struct.pack("<QQQQ", int(log[i:j].min()), int(log[i:j].max()), chunk_start, chunk_len)
                + struct.pack("<I", len(mio))
                + mio
                + struct.pack("<Q", mi_len)
                + _s(compression)
                + struct.pack("<QQ", len(compressed), len(chunk_bytes)),
            )
        )
        i = j
    del body
    out += _rec(OP_DATA_END, struct.pack("<I", 0))
    _ = data_start

    summary_start = len(out)
    groups: list[tuple[int, int, int]] = []

    def group(op: int, recs: list[bytes]) -> None:
        if recs:
            start = len(out)
            out.extend(b"".join(recs))
            groups.append((op, start, len(out) - start))

    group(OP_SCHEMA, schema_recs)
    group(OP_CHANNEL, channel_recs)
    cmc = b"".join(struct.pack("<HQ", cid, int(counts[cid])) for cid in range(1, len(topics) + 1))
    stats = struct.pack("<QHIIII", total, len(schemas), len(topics), 0, 0, len(chunk_indexes))
    stats += struct.pack("<QQ", int(log.min()) if total else 0, int(log.max()) if total else 0)
    stats += struct.pack("<I", len(cmc)) + cmc
    group(OP_STATISTICS, [_rec(OP_STATISTICS, stats)])
    group(OP_CHUNK_INDEX, chunk_indexes)
    summary_offset_start = len(out)
    for op, start, length in groups:
        out += _rec(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, start, length))
    footer_head = struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, summary_offset_start)
    crc = zlib.crc32(bytes(out[summary_start:]) + footer_head)
    out += footer_head + struct.pack("<I", crc) + MAGIC
    Path(path).write_bytes(bytes(out))


def _chunk_records(
    log: IntArray,
    chan: NDArray[np.uint16],
    seq: NDArray[np.uint32],
    src: IntArray,
    lens: IntArray,
    blob: ByteArray,
) -> tuple[bytes, IntArray]:
    n = log.shape[0]
    rec_len = lens + 31
    pos = np.zeros(n, np.int64)
    np.cumsum(rec_len[:-1], out=pos[1:])
    total = int(rec_len.sum())
    out = np.empty(total, np.uint8)
    hdr = np.empty(n, _MSG_HDR)
    hdr["op"] = OP_MESSAGE
    hdr["len"] = lens + 22
    hdr["channel"] = chan
    hdr["seq"] = seq
    hdr["log"] = log
    hdr["pub"] = log
    out[pos[:, None] + np.arange(31)] = hdr.view(np.uint8).reshape(n, 31)
    ptotal = int(lens.sum())
    if ptotal:
        rowstart = np.repeat(np.cumsum(lens) - lens, lens)
        k = np.arange(ptotal) - rowstart
        out[np.repeat(pos + 31, lens) + k] = blob[np.repeat(src, lens) + k]
    return out.tobytes(), pos


# -------------------------------------------------------------------------------------------- reading


class _NoFastPath(Exception):
    pass


DEFAULT_MAX_CHUNK_BYTES = 1 << 30  # 1 GiB; override with the environment variable SA_MAX_CHUNK_BYTES


def max_chunk_bytes() -> int:
    """The cap on one chunk's decompressed size (bytes): ``$SA_MAX_CHUNK_BYTES`` or 1 GiB.

    Raises:
        ConfigError: the variable is not a positive integer.
    """
    import math
    import os

    text = os.environ.get("SA_MAX_CHUNK_BYTES", "").strip()
    if not text:
        return DEFAULT_MAX_CHUNK_BYTES
    try:
        number = float(text)
    except ValueError:
        number = 0.0
    value = int(number) if math.isfinite(number) else 0
    if value <= 0:
        raise ConfigError(f"SA_MAX_CHUNK_BYTES must be a positive number of bytes, got {text!r}")
    return value


def bounded_decompress(compression: str, data: bytes | memoryview, size: int, path: str | Path, where: str) -> bytes:
    """Decompress one chunk that declares `size` decompressed bytes, never producing more than that.

    The output is bounded by the declared size (streaming decompressors asked for at most ``size + 1``
    bytes) and the declared size by `max_chunk_bytes`, so a corrupt or hostile chunk (a "zip bomb", a
    size field claiming gigabytes) is an error naming the file instead of exhausting memory.

    Args:
        compression: ``""``/``none``, ``zstd``, ``lz4`` (frame) or ``bz2``.
        data: the compressed bytes.
        size: the decompressed size the record declares.
        path / where: the file and the record ("chunk at byte 123"), for the message.

    Raises:
        LogFormatError: the declared size is above the cap, the data do not decompress, or they
            decompress to another size than declared.
    """
    cap = max_chunk_bytes()
    if size > cap:
        raise LogFormatError(
            f"{where} declares {size:,} bytes decompressed, above the cap of {cap:,} (corrupt, or raise "
            "SA_MAX_CHUNK_BYTES)",
            path,
        )
    if compression in ("", "none"):
        out = bytes(data)
    else:
        try:
            if compression == "zstd":
                import io

                import zstandard

                with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data), read_across_frames=True) as r:
                    out = r.read(size + 1)
            elif compression == "lz4":
                import lz4.frame

                out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
            elif compression == "bz2":
                import bz2

                out = bz2.BZ2Decompressor().decompress(data, max_length=size + 1)
            else:
                raise LogFormatError(f"{where}: unsupported compression {compression!r}", path)
        except LogFormatError:
            raise
        except Exception as exc:  # zstd/lz4/bz2 errors: corrupt data
            text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise LogFormatError(f"corrupt {compression} {where}: {text}", path) from None
    if len(out) != size:
        more = "more than" if len(out) > size else f"{len(out):,} bytes, not"
        raise LogFormatError(f"{where} decompresses to {more} the {size:,} bytes it declares (corrupt)", path)
    return out


def _decompress(compression: str, data: bytes, size: int, path: str | Path = "", where: str = "chunk") -> bytes:
    return bounded_decompress(compression, data, size, path, where)


class _Buf:
    def __init__(self, data: bytes | memoryview, pos: int = 0) -> None:
        self.d, self.p = data, pos

    def u8(self) -> int:
        v = self.d[self.p]
        self.p += 1
        return v

    def u16(self) -> int:
        v: int
        (v,) = struct.unpack_from("<H", self.d, self.p)
        self.p += 2
        return v

    def u32(self) -> int:
        v: int
        (v,) = struct.unpack_from("<I", self.d, self.p)
        self.p += 4
        return v

    def u64(self) -> int:
        v: int
        (v,) = struct.unpack_from("<Q", self.d, self.p)
        self.p += 8
        return v

    def s(self) -> str:
        n = self.u32()
        v = bytes(self.d[self.p : self.p + n]).decode()
        self.p += n
        return v

    def b32(self) -> bytes:
        n = self.u32()
        v = bytes(self.d[self.p : self.p + n])
        self.p += n
        return v


@dataclass
class _Channel:
    id: int
    topic: str
    encoding: str
    schema_id: int
    metadata: dict[str, str]


def read_mcap(path: str | Path, topics: set[str] | None = None) -> tuple[list[RawTopic], list[str]]:
    """Read every message of an MCAP file, grouped by channel.

    Args:
        path: the file.
        topics: only these topics (None: all).

    Returns:
        (topics, problems): problems are one-line descriptions of recoverable damage (a truncated file).

    Raises:
        LogFormatError: not an MCAP file, or damaged before any message could be recovered.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise LogFormatError(f"cannot read: {exc.strerror}", path) from None
    if len(raw) == 0:
        raise LogFormatError("empty file (not an MCAP recording)", path)
    if not raw.startswith(MAGIC):
        raise LogFormatError("not an MCAP file (bad magic bytes)", path)
    try:
        try:
            return _read_fast(raw, path, topics), []
        except _NoFastPath:
            return _read_stream(raw, path, topics)
        except LogFormatError:
            raise
        except (struct.error, IndexError, ValueError, KeyError, UnicodeDecodeError, OverflowError, TypeError):
            return _read_stream(raw, path, topics)
    except (LogFormatError, ConfigError):
        raise
    except Exception as exc:  # whatever else a damaged file makes the readers raise: the file's problem
        text = str(exc).splitlines()[0] if str(exc) else ""
        raise LogFormatError(f"corrupt MCAP file ({type(exc).__name__}{': ' + text if text else ''})", path) from None


def _read_fast(raw: bytes, path: Path, want: set[str] | None) -> list[RawTopic]:
    if len(raw) < len(MAGIC) * 2 + 29 or not raw.endswith(MAGIC):
        raise _NoFastPath
    fpos = len(raw) - len(MAGIC) - 29
    b = _Buf(raw, fpos)
    if b.u8() != OP_FOOTER or b.u64() != 20:
        raise _NoFastPath
    summary_start, _summary_offset_start, _crc = b.u64(), b.u64(), b.u32()
    if summary_start == 0:
        raise _NoFastPath
    schemas: dict[int, tuple[str, str, str]] = {}
    channels: dict[int, _Channel] = {}
    chunk_idx: list[tuple[int, int, dict[int, int], int, str, int, int]] = []
    declared: dict[int, int] | None = None
    b.p = summary_start
    while b.p < fpos:
        op, length = b.u8(), b.u64()
        end = b.p + length
        if op == OP_SCHEMA:
            sid, name, enc, data = b.u16(), b.s(), b.s(), b.b32()
            schemas[sid] = (name, enc, data.decode(errors="replace"))
        elif op == OP_CHANNEL:
            cid, sid, topic, menc = b.u16(), b.u16(), b.s(), b.s()
            meta = _read_map(b)
            channels[cid] = _Channel(cid, topic, menc, sid, meta)
        elif op == OP_CHUNK_INDEX:
            b.u64(), b.u64()
            cstart, clen = b.u64(), b.u64()
            n = b.u32()
            stop = b.p + n
            mio = {}
            while b.p < stop:
                k = b.u16()
                mio[k] = b.u64()
            milen = b.u64()
            comp = b.s()
            csize, usize = b.u64(), b.u64()
            chunk_idx.append((cstart, clen, mio, milen, comp, csize, usize))
        elif op == OP_STATISTICS:
            b.u64(), b.u16(), b.u32(), b.u32(), b.u32(), b.u32(), b.u64(), b.u64()
            n = b.u32()
            stop = b.p + n
            declared = {}
            while b.p < stop:
                k = b.u16()
                declared[k] = b.u64()
        b.p = end
    if not channels or not chunk_idx:
        raise _NoFastPath
    # Gather message positions per channel from the message indexes.
    # per channel: (log times, payload starts in `records`, payload lengths, the chunk's records)
    per: dict[int, list[tuple[IntArray, IntArray, IntArray, bytes]]] = {c: [] for c in channels}
    want_ids = None if want is None else {c for c, ch in channels.items() if ch.topic in want}
    for cstart, _clen, mio, _milen, comp, _csize, _usize in chunk_idx:
        if want_ids is not None and mio and not (set(mio) & want_ids):
            continue  # no wanted channel in this chunk (e.g. only point clouds): not even decompressed
        cb = _Buf(raw, cstart)
        if cb.u8() != OP_CHUNK:
            raise _NoFastPath
        reclen = cb.u64()
        if reclen + 9 != _clen:
            if cstart + 9 + reclen > len(raw):
                raise LogFormatError(
                    f"record at byte {cstart} declares length {reclen}, beyond the end of the file "
                    "(corrupt record header)",
                    path,
                )
            raise LogFormatError(f"chunk at byte {cstart}: record length {reclen} disagrees with the chunk index", path)
        cb.u64(), cb.u64()
        usize2, crc = cb.u64(), cb.u32()
        comp2 = cb.s()
        rlen = cb.u64()
        cdata = raw[cb.p : cb.p + rlen]
        if len(cdata) != rlen or comp2 != comp:
            raise _NoFastPath
        records = _decompress(comp, cdata, usize2, path, f"chunk at byte {cstart}")
        if crc and zlib.crc32(records) != crc:
            raise LogFormatError(f"chunk at byte {cstart}: CRC mismatch (file is corrupt)", path)
        rec = np.frombuffer(records, np.uint8)
        if not mio and usize2:
            raise _NoFastPath
        for cid, mpos in mio.items():
            if cid not in channels:
                raise _NoFastPath
            if want_ids is not None and cid not in want_ids:
                continue
            mb = _Buf(raw, mpos)
            if mb.u8() != OP_MESSAGE_INDEX:
                raise _NoFastPath
            mb.u64()
            if mb.u16() != cid:
                raise _NoFastPath
            nbytes = mb.u32()
            pairs = np.frombuffer(raw, "<u8", nbytes // 8, mb.p).reshape(-1, 2)
            off = pairs[:, 1].astype(np.int64)
            if off.size and (off.min() < 0 or off.max() + 31 > len(records)):
                raise _NoFastPath
            head = rec[off[:, None] + np.arange(31)].copy().view(_MSG_HDR).reshape(-1)
            if np.any(head["op"] != OP_MESSAGE) or np.any(head["channel"] != cid):
                raise _NoFastPath
            plen = head["len"].astype(np.int64) - 22
            if np.any(plen < 0) or np.any(off + 31 + plen > len(records)):
                raise _NoFastPath
            per[cid].append((head["log"].astype(np.int64), off + 31, plen, records))
    out = []
    for cid, ch in sorted(channels.items()):
        if want is not None and ch.topic not in want:
            continue
        name, senc, sdata = schemas.get(ch.schema_id, ("", "", ""))
        parts = per[cid]
        logs = [p[0] for p in parts]
        datas, starts, lens = [], [], []
        base = 0
        for _log, pos, plen, records in parts:
            datas.append(records)
            starts.append(pos + base)
            lens.append(plen)
            base += len(records)
        log_ns = np.concatenate(logs) if logs else np.zeros(0, np.int64)
        st = np.concatenate(starts) if starts else np.zeros(0, np.int64)
        ln = np.concatenate(lens) if lens else np.zeros(0, np.int64)
        order = np.argsort(log_ns, kind="stable")
        data = b"".join(datas) if len(datas) != 1 else datas[0]
        out.append(
            RawTopic(
                ch.topic,
                name,
                ch.encoding,
                senc,
                sdata,
                log_ns[order],
                data,
                st[order],
                ln[order],
                declared.get(cid) if declared is not None else None,
                ch.metadata,
            )
        )
    return out


def _read_map(b: _Buf) -> dict[str, str]:
    n = b.u32()
    stop = b.p + n
    out = {}
    while b.p < stop:
        k = b.s()
        out[k] = b.s()
    return out


def _read_stream(raw: bytes, path: Path, want: set[str] | None) -> tuple[list[RawTopic], list[str]]:
    import io

    from mcap import exceptions as mx
    from mcap.records import Channel, Chunk, Message, Schema, Statistics
    from mcap.stream_reader import StreamReader, breakup_chunk

    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    msgs: dict[int, list[tuple[int, bytes]]] = {}
    declared: dict[int, int] | None = None
    problems: list[str] = []
    n = 0
    def records() -> Iterator[object]:
        # chunks are emitted whole and decompressed here, bounded by their declared size (`bounded_decompress`)
        reader = StreamReader(io.BytesIO(raw), validate_crcs=True, record_size_limit=len(raw) + 1, emit_chunks=True)
        for record in reader.records:
            if isinstance(record, Chunk):
                where = f"chunk ending near byte {reader._stream.count}"
                data = _decompress(record.compression, record.data, record.uncompressed_size, path, where)
                if record.uncompressed_crc and zlib.crc32(data) != record.uncompressed_crc:
                    raise LogFormatError(f"{where}: CRC mismatch (file is corrupt)", path)
                yield from breakup_chunk(dataclasses.replace(record, compression="", data=data))
            else:
                yield record

    try:
        for record in records():
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                msgs.setdefault(record.channel_id, []).append((record.log_time, record.data))
                n += 1
            elif isinstance(record, Statistics):
                declared = dict(record.channel_message_counts)
    except (mx.EndOfFile, EOFError, struct.error) as exc:
        if n == 0 and not channels:
            raise LogFormatError(f"truncated MCAP file, nothing recoverable ({type(exc).__name__})", path) from None
        problems.append(f"truncated MCAP file: recovered {n} messages before the cut")
        warnings.warn(
            f"{path}: truncated MCAP file: recovered {n} messages before the cut", RecoveredWarning, stacklevel=3
        )
    except mx.InvalidMagic:
        raise LogFormatError("not an MCAP file (bad magic bytes)", path) from None
    except mx.RecordLengthLimitExceeded:
        raise LogFormatError("record length exceeds the file size (corrupt record header)", path) from None
    except mx.McapError as exc:
        raise LogFormatError(f"corrupt MCAP file: {exc}", path) from None
    except LogFormatError:
        raise
    except Exception as exc:  # zstd / lz4 / CRC errors raised by the streaming reader
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise LogFormatError(f"corrupt MCAP file: {text}", path) from None
    out = []
    for cid, ch in sorted(channels.items()):
        if want is not None and ch.topic not in want:
            continue
        sc = schemas.get(ch.schema_id)
        items = msgs.get(cid, [])
        out.append(
            RawTopic.from_messages(
                ch.topic,
                sc.name if sc else "",
                ch.message_encoding,
                sc.encoding if sc else "",
                sc.data.decode(errors="replace") if sc else "",
                items,
                declared.get(cid) if declared is not None else None,
                ch.metadata,
            )
        )
    return out, problems
