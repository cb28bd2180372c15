"""Vectorized CDR (ROS 2) and ROS1 serialization of whole topics at once, with numpy.

Decoding one message at a time in Python costs tens of microseconds; a recording has hundreds of
thousands. Here a topic's payloads are one byte buffer plus a start offset per message, and every field
is read for all messages at once: a per-message offset array walks the type's fields (CDR alignment
applied per message), fixed-size values are gathered with one fancy index, strings and sequences of
equal length are gathered as 2-D blocks. The result is a **column table**: ``{"header.stamp.sec": (N,),
"pose.position.x": (N,), "name": [tuple, ...], "position": (N, k) or list of arrays, ...}``.

Anything the fast path cannot handle (big-endian CDR, sequences of messages with varying lengths,
inconsistent sizes) falls back to rosbags' per-message deserializer and is flattened into the same
columns, so callers never see the difference. Both paths are tested byte for byte against rosbags.
"""

from __future__ import annotations

import itertools
import struct
from collections.abc import Callable, Hashable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING, Literal, SupportsIndex, TypeAlias, TypeVar, cast, overload

import numpy as np
from numpy.typing import NDArray
from rosbags.interfaces import Nodetype

from sa_cli.data import ByteArray, GenericArray, IntArray, ObjectArray

if TYPE_CHECKING:
    from rosbags.interfaces.typing import FieldDesc
    from rosbags.typesys.store import Typestore

_PRIMS: dict[str, str] = {
    "bool": "<u1",
    "byte": "<i1",  # as rosbags (ROS1 byte is int8; rosbags reads ROS2 byte the same way)
    "char": "<u1",
    "int8": "<i1",
    "uint8": "<u1",
    "int16": "<i2",
    "uint16": "<u2",
    "int32": "<i4",
    "uint32": "<u4",
    "int64": "<i8",
    "uint64": "<u8",
    "float32": "<f4",
    "float64": "<f8",
}


_Slice: TypeAlias = "slice[SupportsIndex | None, SupportsIndex | None, SupportsIndex | None]"
_H = TypeVar("_H", bound=Hashable)


class Ragged(Sequence[GenericArray]):
    """Rows of different lengths as one flat array plus offsets: row i is ``values[offsets[i]:offsets[i + 1]]``.

    A column whose messages hold sequences of different lengths (e.g. ``/tf`` with 1 or 7 transforms) is
    one of these rather than a list of arrays: it is built, cached and reloaded without a Python object per
    row, and reads like a list of arrays (``len``, ``col[i]``, iteration).
    """

    def __init__(self, values: GenericArray, offsets: NDArray[np.intp]) -> None:
        self.values = values
        self.offsets: IntArray = np.asarray(offsets, np.int64)

    def __len__(self) -> int:
        return int(self.offsets.shape[0]) - 1

    @overload
    def __getitem__(self, i: SupportsIndex) -> GenericArray: ...

    @overload
    def __getitem__(self, i: _Slice) -> list[GenericArray]: ...

    def __getitem__(self, i: SupportsIndex | _Slice) -> GenericArray | list[GenericArray]:
        if isinstance(i, slice):
            idx = range(len(self))[i]
            return [self[j] for j in idx]
        n = len(self)
        i = int(i)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError("row index out of range")
        return self.values[self.offsets[i] : self.offsets[i + 1]]

    def __iter__(self) -> Iterator[GenericArray]:
        o = self.offsets.tolist()
        v = self.values
        return (v[a:b] for a, b in zip(o[:-1], o[1:], strict=True))

    def __repr__(self) -> str:
        return f"Ragged({len(self)} rows, {self.values.shape[0]} values, {self.values.dtype})"

    @classmethod
    def from_parts(cls, n: int, parts: list[tuple[NDArray[np.intp], GenericArray]]) -> Ragged:
        """Rows from runs: each (row indices (m,), values (m, c, ...)) with c the run's row length."""
        counts = np.zeros(n, np.int64)
        for idx, v in parts:
            counts[idx] = v.shape[1]
        offsets = np.zeros(n + 1, np.int64)
        np.cumsum(counts, out=offsets[1:])
        first = parts[0][1]
        values = np.empty((int(offsets[-1]), *first.shape[2:]), first.dtype)
        for idx, v in parts:
            c = v.shape[1]
            if c:
                values[(offsets[idx][:, None] + np.arange(c)).reshape(-1)] = v.reshape(-1, *v.shape[2:])
        return cls(values, offsets)


#: One column of a column table (module docstring): an (N,) or (N, k) array (numeric, or object holding strings
#: or tuples of strings), or one row per message where the shapes vary (a `Ragged`, a list of arrays or tuples).
Column: TypeAlias = "GenericArray | Sequence[object]"
ColumnTable: TypeAlias = dict[str, Column]


class Unsupported(Exception):
    """The vectorized path cannot handle this topic (callers fall back to per-message decoding)."""


@dataclass(frozen=True)
class Op:
    """One leaf of a flattened message type.

    kind: ``prim`` (scalar), ``array`` (fixed-size numeric), ``string``, ``sarray`` (fixed-size
    strings), ``seq`` (numeric sequence), ``sseq`` (string sequence), ``mseq``/``marray``
    (sequence / array of messages, with `sub` the element's ops).
    """

    kind: str
    path: str
    dtype: str = ""
    length: int = 0
    sub: tuple[Op, ...] = ()
    is_bool: bool = False


def compile_plan(store: Typestore, msgtype: str, prefix: str = "") -> tuple[Op, ...]:
    """Flatten a message type of `store` into its leaf operations, in serialization order.

    Raises:
        KeyError: the type (or a nested one) is unknown to the store.
    """
    _, fields = store.fielddefs[msgtype]
    ops: list[Op] = []
    for name, desc in fields:
        path = f"{prefix}{name}"
        ops.extend(_compile_field(store, path, desc))
    return tuple(ops)


def _compile_field(store: Typestore, path: str, desc: FieldDesc) -> list[Op]:
    if desc[0] == Nodetype.NAME:  # nested message
        return list(compile_plan(store, desc[1], f"{path}."))
    if desc[0] == Nodetype.BASE:
        tname = desc[1][0]
        if tname == "string" or tname == "wstring":
            return [Op("string", path)]
        return [Op("prim", path, _PRIMS[tname], is_bool=tname == "bool")]
    sub, length = desc[1]
    if desc[0] == Nodetype.ARRAY:  # fixed size
        if sub[0] == Nodetype.BASE:
            if sub[1][0] in ("string", "wstring"):
                return [Op("sarray", path, length=length)]
            return [Op("array", path, _PRIMS[sub[1][0]], length, is_bool=sub[1][0] == "bool")]
        return [Op("marray", path, length=length, sub=compile_plan(store, sub[1]))]
    # SEQUENCE
    if sub[0] == Nodetype.BASE:
        if sub[1][0] in ("string", "wstring"):
            return [Op("sseq", path)]
        return [Op("seq", path, _PRIMS[sub[1][0]], is_bool=sub[1][0] == "bool")]
    return [Op("mseq", path, sub=compile_plan(store, sub[1]))]


def leaf_paths(ops: tuple[Op, ...]) -> list[str]:
    """Column names a plan produces (leaves of sequences of messages as ``path.leaf``)."""
    out: list[str] = []
    for op in ops:
        if op.kind in ("mseq", "marray"):
            out.extend(f"{op.path}.{name}" for name in leaf_paths(op.sub))
        else:
            out.append(op.path)
    return out


# ----------------------------------------------------------------------------------------- decoding


def _align(off: IntArray, a: int) -> IntArray:
    return (off + (a - 1)) & ~(a - 1) if a > 1 else off


def _gather(buf: ByteArray, pos: IntArray, size: int) -> ByteArray:
    if size == 0:
        return np.zeros((pos.shape[0], 0), np.uint8)
    out: ByteArray = buf[pos[:, None] + np.arange(size)]  # numpy's stubs lose the dtype of a 2-D fancy index
    return out


class _Decoder:
    def __init__(self, buf: ByteArray, raw: bytes, base: IntArray, ends: IntArray, ros1: bool) -> None:
        self.buf, self.raw, self.base, self.ends, self.ros1 = buf, raw, base, ends, ros1
        self.n = base.shape[0]

    def check(self, off: IntArray) -> None:
        if np.any(self.base + off > self.ends):
            raise Unsupported("message shorter than its type")

    def u32(self, off: IntArray) -> IntArray:
        self.check(off + 4)
        return _gather(self.buf, self.base + off, 4).view("<u4").reshape(-1).astype(np.int64)

    def run(self, ops: tuple[Op, ...], off: IntArray, cols: ColumnTable) -> IntArray:
        n = off.shape[0]
        for op in ops:
            kind = op.kind
            if kind in ("prim", "array"):
                dt = np.dtype(op.dtype)
                s = dt.itemsize
                count = 1 if kind == "prim" else op.length
                if not self.ros1 and count:
                    off = _align(off, min(s, 8))
                self.check(off + s * count)
                vals = _gather(self.buf, self.base + off, s * count).view(dt)
                vals = vals.reshape(n) if kind == "prim" else vals.reshape(n, count)
                cols[op.path] = vals.astype(bool) if op.is_bool else vals
                off = off + s * count
            elif kind == "string":
                off, cols[op.path] = self.string(off)
            elif kind == "sarray":
                strs: list[ObjectArray] = []
                for _ in range(op.length):
                    off, v = self.string(off)
                    strs.append(v)
                cols[op.path] = _rows_of_tuples(strs, n)
            elif kind == "seq":
                if not self.ros1:
                    off = _align(off, 4)
                counts = self.u32(off)
                off = off + 4
                dt = np.dtype(op.dtype)
                s = dt.itemsize
                if not self.ros1 and s > 1:
                    off = np.where(counts > 0, _align(off, min(s, 8)), off)
                self.check(off + counts * s)
                if n and np.all(counts == counts[0]):
                    c = int(counts[0])
                    vals = _gather(self.buf, self.base + off, s * c).view(dt).reshape(n, c)
                    cols[op.path] = vals.astype(bool) if op.is_bool else vals
                else:
                    pos = self.base + off
                    vals_list = [
                        np.frombuffer(self.raw, dt, int(c), int(p)).copy() for p, c in zip(pos, counts, strict=True)
                    ]
                    cols[op.path] = [v.astype(bool) for v in vals_list] if op.is_bool else vals_list
                off = off + counts * s
            elif kind == "sseq":
                if not self.ros1:
                    off = _align(off, 4)
                counts = self.u32(off)
                off = off + 4
                if n and not np.all(counts == counts[0]):
                    raise Unsupported("string sequences of varying length")
                c = int(counts[0]) if n else 0
                strs = []
                for _ in range(c):
                    off, v = self.string(off)
                    strs.append(v)
                cols[op.path] = _rows_of_tuples(strs, n)
            elif kind in ("mseq", "marray"):
                if kind == "mseq":
                    if not self.ros1:
                        off = _align(off, 4)
                    counts = self.u32(off)
                    off = off + 4
                    if n and not np.all(counts == counts[0]):
                        raise Unsupported("message sequences of varying length")
                    c = int(counts[0]) if n else 0
                else:
                    c = op.length
                per: list[ColumnTable] = []
                for _ in range(c):
                    sub: ColumnTable = {}
                    off = self.run(op.sub, off, sub)
                    per.append(sub)
                for name in leaf_paths(op.sub):
                    key = f"{op.path}.{name}"
                    first = per[0][name] if c else None
                    if c == 0:
                        cols[key] = np.zeros((n, 0))
                    elif isinstance(first, np.ndarray) and first.ndim == 1:
                        # the same leaf of every element of a message is of one kind (`run` is deterministic)
                        cols[key] = np.stack(cast("list[GenericArray]", [p[name] for p in per]), axis=1)
                    else:
                        cols[key] = [tuple(p[name][i] for p in per) for i in range(n)]
            else:  # pragma: no cover - compile_plan yields only the kinds above
                raise Unsupported(kind)
        return off

    def string(self, off: IntArray) -> tuple[IntArray, ObjectArray]:
        n = off.shape[0]
        if not self.ros1:
            off = _align(off, 4)
        length = self.u32(off)
        nchar = length if self.ros1 else length - 1
        if np.any(nchar < 0):
            raise Unsupported("string without terminator")
        start = self.base + off + 4
        self.check(off + 4 + length)
        out: ObjectArray
        if n and np.all(nchar == nchar[0]):
            block = _gather(self.buf, start, int(nchar[0]))
            if block.shape[1] == 0:
                out = np.full(n, "", dtype=object)
            elif (block == block[0]).all():
                out = np.full(n, bytes(block[0]).decode(errors="replace"), dtype=object)
            else:
                uniq, inv = np.unique(block, axis=0, return_inverse=True)
                names = np.array([bytes(u).decode(errors="replace") for u in uniq], dtype=object)
                out = names[inv.reshape(-1)]
        else:
            raw = self.raw
            out = np.array(
                [raw[s : s + c].decode(errors="replace") for s, c in zip(start.tolist(), nchar.tolist(), strict=True)],
                dtype=object,
            )
        return off + 4 + length, out


def _rows_of_tuples(vals: list[ObjectArray], n: int) -> ObjectArray:
    out = np.empty(n, dtype=object)
    for i in range(n):
        out[i] = tuple(str(v[i]) for v in vals)
    return out


def decode_columns(
    ops: tuple[Op, ...], raw: bytes, starts: NDArray[np.intp], lengths: NDArray[np.intp], ros1: bool = False
) -> ColumnTable:
    """Decode every message of one topic at once.

    Args:
        ops: the type's plan (`compile_plan`).
        raw: all payloads of the topic, concatenated (or any buffer holding them).
        starts: byte offset of each payload in `raw`.
        lengths: byte length of each payload.
        ros1: ROS1 serialization instead of CDR.

    Returns:
        Column table (see the module docstring).

    Raises:
        Unsupported: the fast path cannot decode these payloads (use `decode_objects`).
    """
    start = np.asarray(starts, np.int64)
    length = np.asarray(lengths, np.int64)
    n = start.shape[0]
    buf = np.frombuffer(raw, np.uint8)
    if n == 0:
        return {}
    if not ros1:
        if np.any(length < 4):
            raise Unsupported("payload shorter than the CDR header")
        head = _gather(buf, start, 2)
        if np.any(head[:, 0] != 0) or np.any(head[:, 1] != 1):
            raise Unsupported("not little-endian CDR")
    if np.any(start < 0) or np.any(start + length > buf.shape[0]):
        raise Unsupported("payload outside the buffer")
    try:
        return _decode_runs(ops, raw, buf, start, length, ros1)
    except IndexError as exc:
        raise Unsupported(str(exc)) from None


# ------------------------------------------------------------------------------- fixed-layout fast path


@dataclass
class _Layout:
    """Byte layout of one message whose strings and sequence lengths are those of every message."""

    numeric: list[tuple[str, int, str, int | None, bool]]  # (path, offset, dtype, count or None, is_bool)
    const: dict[str, str | tuple[str, ...]]  # string / string-tuple columns (same in every message)
    checks: list[tuple[int, int]]  # byte ranges (offset, size) that must equal message 0's
    size: int


def _layout(ops: tuple[Op, ...], data: bytes | memoryview, ros1: bool) -> _Layout:
    """Walk message 0 (payload after the CDR header) and record where each field sits.

    Raises:
        Unsupported: sequences/arrays of messages, or a payload shorter than its type.
    """
    out = _Layout([], {}, [], 0)
    pos = 0
    n = len(data)

    def align(a: int) -> None:
        nonlocal pos
        if not ros1 and a > 1:
            pos = (pos + a - 1) & ~(a - 1)

    def u32() -> int:
        if pos + 4 > n:
            raise Unsupported("short message")
        return int.from_bytes(data[pos : pos + 4], "little")

    def string() -> str:
        nonlocal pos
        align(4)
        length = u32()
        nchar = length if ros1 else length - 1
        if nchar < 0 or pos + 4 + length > n:
            raise Unsupported("bad string")
        out.checks.append((pos, 4 + length))
        value = bytes(data[pos + 4 : pos + 4 + nchar]).decode(errors="replace")
        pos += 4 + length
        return value

    for op in ops:
        if op.kind in ("prim", "array"):
            dt = np.dtype(op.dtype)
            count = 1 if op.kind == "prim" else op.length
            if count:
                align(min(dt.itemsize, 8))
            out.numeric.append((op.path, pos, op.dtype, None if op.kind == "prim" else count, op.is_bool))
            pos += dt.itemsize * count
        elif op.kind == "string":
            out.const[op.path] = string()
        elif op.kind in ("sseq", "sarray"):
            if op.kind == "sseq":
                align(4)
                count = u32()
                out.checks.append((pos, 4))
                pos += 4
            else:
                count = op.length
            out.const[op.path] = tuple(string() for _ in range(count))
        elif op.kind == "seq":
            dt = np.dtype(op.dtype)
            align(4)
            count = u32()
            out.checks.append((pos, 4))
            pos += 4
            if count:
                align(min(dt.itemsize, 8))
            out.numeric.append((op.path, pos, op.dtype, count, op.is_bool))
            pos += dt.itemsize * count
        else:
            raise Unsupported("messages inside messages")
        if pos > n:
            raise Unsupported("short message")
    out.size = pos
    return out


def _decode_fixed(ops: tuple[Op, ...], buf: ByteArray, starts: IntArray, length: int, ros1: bool) -> ColumnTable:
    """All messages have the same length: view them as one structured array (one gather for the topic)."""
    hdr = 0 if ros1 else 4
    n = starts.shape[0]
    first = int(starts[0])
    lay = _layout(ops, buf.data[first + hdr : first + length], ros1)
    if length - hdr - lay.size < 0 or length - hdr - lay.size >= 8:
        raise Unsupported("payload size does not match its type")
    if n > 1 and np.all(np.diff(starts) == length):
        block = buf[first : first + n * length].reshape(n, length)
    else:
        block = buf[starts[:, None] + np.arange(length)]
    if lay.checks and n > 1:
        idx = np.concatenate([np.arange(o, o + k) for o, k in lay.checks]) + hdr
        if not (block[:, idx] == block[0, idx]).all():
            raise Unsupported("strings or sequence lengths differ between messages")
    cols: ColumnTable = {}
    if lay.numeric:
        names = [f"f{i}" for i in range(len(lay.numeric))]
        formats = [np.dtype(d) if c is None else np.dtype((d, (c,))) for _, _, d, c, _ in lay.numeric]
        offsets = [o + hdr for _, o, _, _, _ in lay.numeric]
        rec = (
            np.ascontiguousarray(block)
            .view(np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": length}))
            .reshape(n)
        )
        for name, (path, _, d, c, is_bool) in zip(names, lay.numeric, strict=True):
            v = rec[name]
            if c is not None and c == 0:
                v = np.zeros((n, 0), np.dtype(d))
            cols[path] = v.astype(bool) if is_bool else np.array(v)
    for path, value in lay.const.items():
        arr = np.empty(n, dtype=object)
        arr.fill(value)
        cols[path] = arr
    return {p: cols[p] for p in leaf_paths(ops)}


# ------------------------------------------------------------------------------- runs of one layout
#
# Messages of one type on one topic nearly always repeat one shape: the same frame names, joint names and
# array lengths. The layout of a message (where every field sits) depends only on its length fields (string
# lengths, sequence counts): if every length field of message j, read at the positions message i has them,
# equals message i's, then every later field is at the same position too (by induction over the fields,
# alignment included). So one Python walk of message i finds the layout, one vectorized compare of the
# length fields (and the payload length) finds every message sharing it, and those messages are read as a
# numpy structured view of their bytes (zero-copy when equally spaced, as runs of equal payloads are in a
# topic's buffer). Only where the shape changes is another message walked.

MAX_RUN_LAYOUTS = 16  # layouts tried before the per-message-offset decoder takes over the rest
_GATHER_LIMIT = 1 << 23  # bytes gathered into one block at most (else per-field reads)
_STRUCT_U32 = struct.Struct("<I")


# The fields of one message in order, each pointing into the layout's lists: ("num", path, k, is_bool) for
# `nums[k]`, ("str", path, j) for `strs[j]`, ("strs", path, [j, ...]), ("msg", path, [fields of each element], ops).
_NumNode: TypeAlias = tuple[Literal["num"], str, int, bool]
_StrNode: TypeAlias = tuple[Literal["str"], str, int]
_StrsNode: TypeAlias = tuple[Literal["strs"], str, list[int]]
_MsgNode: TypeAlias = tuple[Literal["msg"], str, "list[list[_Node]]", tuple[Op, ...]]
_Node: TypeAlias = _NumNode | _StrNode | _StrsNode | _MsgNode


@dataclass
class _RunLayout:
    """Where every field of one message sits (offsets after the CDR header)."""

    nums: list[tuple[int, np.dtype[np.generic[object]], int | None]]  # (offset, dtype, count or None for a scalar)
    strs: list[tuple[int, int]]  # (offset of the characters, number of characters)
    lens: list[int]  # offsets of the u32 length fields
    tree: list[_Node]
    size: int


def _walk_layout(ops: tuple[Op, ...], data: memoryview, ros1: bool) -> _RunLayout:
    """Walk one payload (after the CDR header) and record its layout.

    Raises:
        Unsupported: the payload is shorter than its type says.
    """
    lay = _RunLayout([], [], [], [], 0)
    n = len(data)
    pos = 0

    def align(a: int) -> None:
        nonlocal pos
        if not ros1 and a > 1:
            pos = (pos + a - 1) & ~(a - 1)

    def length() -> int:
        nonlocal pos
        align(4)
        if pos + 4 > n:
            raise Unsupported("short message")
        value = _STRUCT_U32.unpack_from(data, pos)[0]
        lay.lens.append(pos)
        pos += 4
        return int(value)

    def string() -> int:
        nonlocal pos
        size = length()
        nchar = size if ros1 else size - 1
        if nchar < 0 or pos + size > n:
            raise Unsupported("bad string")
        lay.strs.append((pos, nchar))
        pos += size
        return len(lay.strs) - 1

    def walk(ops: tuple[Op, ...]) -> list[_Node]:
        nonlocal pos
        nodes: list[_Node] = []
        for op in ops:
            kind = op.kind
            if kind in ("prim", "array", "seq"):
                dt = np.dtype(op.dtype)
                count: int | None
                if kind == "seq":
                    count = length()
                    if count * dt.itemsize > n - pos:
                        raise Unsupported("short message")
                else:
                    count = None if kind == "prim" else op.length
                if count != 0:
                    align(min(dt.itemsize, 8))
                nodes.append(("num", op.path, len(lay.nums), op.is_bool))
                lay.nums.append((pos, dt, count))
                pos += dt.itemsize * (1 if count is None else count)
            elif kind == "string":
                nodes.append(("str", op.path, string()))
            elif kind in ("sseq", "sarray"):
                count = length() if kind == "sseq" else op.length
                if count * 4 > n - pos:
                    raise Unsupported("short message")
                nodes.append(("strs", op.path, [string() for _ in range(count)]))
            else:  # mseq / marray
                count = length() if kind == "mseq" else op.length
                if count > n - pos + 1:
                    raise Unsupported("short message")
                nodes.append(("msg", op.path, [walk(op.sub) for _ in range(count)], op.sub))
            if pos > n:
                raise Unsupported("short message")
        return nodes

    lay.tree = walk(ops)
    lay.size = pos
    return lay


class _Run:
    """Read access to the payloads of messages that share one layout."""

    def __init__(self, buf: ByteArray, pos: IntArray, size: int) -> None:
        self.buf, self.pos, self.size = buf, pos, size
        self.m = int(pos.shape[0])
        stride = int(pos[1] - pos[0]) if self.m > 1 else size
        self.stride = stride if stride >= size and (self.m < 3 or np.all(np.diff(pos) == stride)) else 0
        self.block: ByteArray | None = None
        if size == 0:
            self.stride, self.block = 0, np.zeros((self.m, 0), np.uint8)
        elif not self.stride and self.m * size <= _GATHER_LIMIT:
            # rows of `size` bytes starting at every byte of the buffer (a view), picked by fancy index: one copy
            rows = np.ndarray((buf.shape[0] - size + 1,), np.dtype((np.void, size)), buf, 0, (1,))
            self.block = rows[pos].view(np.uint8).reshape(self.m, size)

    def record(self, fields: list[tuple[int, np.dtype[np.generic[object]], int | None]]) -> NDArray[np.void] | None:
        """All numeric fields as one structured array of the run (a view of the topic's bytes when spaced evenly)."""
        if not fields:
            return None
        dtype = np.dtype(
            {
                "names": [f"f{k}" for k in range(len(fields))],
                "formats": [dt if c is None else np.dtype((dt, (c,))) for _, dt, c in fields],
                "offsets": [o for o, _, _ in fields],
                "itemsize": self.size,
            }
        )
        if self.stride:
            return np.ndarray((self.m,), dtype, self.buf, int(self.pos[0]), (self.stride,))
        if self.block is not None:
            return self.block.view(dtype).reshape(self.m)
        return None

    def field(self, off: int, dt: np.dtype[np.generic[object]], count: int | None) -> GenericArray | list[GenericArray]:
        """One numeric field read message by message (runs too large to gather into one block)."""
        k = 1 if count is None else count
        vals = [np.frombuffer(self.buf, dt, k, int(p) + off) for p in self.pos.tolist()]
        if count is None:
            return np.concatenate(vals)
        return vals if k * dt.itemsize > 4096 else np.stack(vals)

    def chars(self, off: int, nchar: int) -> ObjectArray:
        """Decoded strings (object array) at one position of every message."""
        if nchar == 0:
            return np.full(self.m, "", dtype=object)
        if self.stride:
            block = np.ndarray((self.m, nchar), np.uint8, self.buf, int(self.pos[0]) + off, (self.stride, 1))
        elif self.block is not None:
            block = self.block[:, off : off + nchar]
        else:
            block = self.buf[(self.pos + off)[:, None] + np.arange(nchar)]
        if self.m == 1 or (block == block[0]).all():
            return np.full(self.m, bytes(block[0]).decode(errors="replace"), dtype=object)
        uniq, inv = np.unique(block, axis=0, return_inverse=True)
        names = np.array([bytes(u).decode(errors="replace") for u in uniq], dtype=object)
        return names[inv.reshape(-1)]


def _tuples(cols: list[ObjectArray], m: int) -> ObjectArray:
    """Object array of m tuples, the i-th holding element i of each column."""
    if not cols or all(c[0] is c[-1] and (c == c[0]).all() for c in cols):
        return np.fromiter(itertools.repeat(tuple(c[0] for c in cols), m), dtype=object, count=m)
    return np.fromiter(zip(*cols, strict=True), dtype=object, count=m)


def _run_columns(lay: _RunLayout, run: _Run) -> ColumnTable:
    """Column table of one run (the conventions of `flatten_objects`)."""
    rec = run.record(lay.nums)
    nums: list[Column] = []
    for k, (off, dt, count) in enumerate(lay.nums):
        if count == 0:
            nums.append(np.zeros((run.m, 0), dt))
        elif rec is not None:
            v = rec[f"f{k}"]
            nums.append(v if count is not None and count * dt.itemsize > 4096 else np.array(v))
        else:
            nums.append(run.field(off, dt, count))
    strs = [run.chars(off, nchar) for off, nchar in lay.strs]
    return _tree_columns(lay.tree, nums, strs, run.m)


def _tree_columns(tree: list[_Node], nums: list[Column], strs: list[ObjectArray], m: int) -> ColumnTable:
    cols: ColumnTable = {}
    for node in tree:
        path = node[1]
        if node[0] == "num":
            v = nums[node[2]]
            cols[path] = v.astype(bool) if node[3] and isinstance(v, np.ndarray) else v
        elif node[0] == "str":
            cols[path] = strs[node[2]]
        elif node[0] == "strs":
            cols[path] = _tuples([strs[j] for j in node[2]], m)
        else:
            elems, sub = node[2], node[3]
            per = [_tree_columns(e, nums, strs, m) for e in elems]
            for name in leaf_paths(sub):
                key = f"{path}.{name}"
                if not per:
                    cols[key] = np.zeros((m, 0))
                    continue
                vals = [p[name] for p in per]
                if all(isinstance(v, np.ndarray) and v.ndim == 1 and v.dtype != object for v in vals):
                    cols[key] = np.stack(cast("list[GenericArray]", vals), axis=1)  # every one an array (just checked)
                else:
                    cols[key] = list(zip(*vals, strict=True))
    return cols


def _merge_runs(parts: list[tuple[IntArray, ColumnTable]], n: int, paths: list[str]) -> ColumnTable:
    """One column table from the tables of runs (each with the message indices it holds)."""
    if len(parts) == 1:
        return {p: parts[0][1][p] for p in paths}
    out: ColumnTable = {}
    for p in paths:
        vals = [c[p] for _, c in parts]
        arrays = cast("list[GenericArray]", vals)  # read as arrays only once every one is checked to be one
        if all(isinstance(v, np.ndarray) for v in vals) and len({(v.dtype, v.shape[1:]) for v in arrays}) == 1:
            arr = np.empty((n, *arrays[0].shape[1:]), arrays[0].dtype)
            for (idx, _), v in zip(parts, vals, strict=True):
                arr[idx] = v
            out[p] = arr
        elif (
            all(isinstance(v, np.ndarray) and v.ndim >= 2 and v.dtype != object for v in vals)
            and len({(v.dtype, v.shape[2:]) for v in arrays}) == 1
        ):  # numeric rows whose length differs between runs
            out[p] = Ragged.from_parts(n, [(idx, v) for (idx, _), v in zip(parts, arrays, strict=True)])
        else:
            rows: list[object] = [None] * n
            for (idx, _), v in zip(parts, vals, strict=True):
                for i, x in zip(idx.tolist(), v, strict=True):
                    rows[i] = x
            out[p] = rows
    return out


def _decode_runs(
    ops: tuple[Op, ...], raw: bytes, buf: ByteArray, starts: IntArray, lengths: IntArray, ros1: bool
) -> ColumnTable:
    """Decode a topic as runs of messages sharing a layout (see above).

    Raises:
        Unsupported: a payload does not fit its type.
    """
    hdr = 0 if ros1 else 4
    n = starts.shape[0]
    pos, size = starts + hdr, lengths - hdr
    left = np.ones(n, bool)
    parts: list[tuple[IntArray, ColumnTable]] = []
    mv = memoryview(raw)
    while True:
        rest = np.flatnonzero(left)
        if rest.size == 0:
            break
        if len(parts) >= MAX_RUN_LAYOUTS and rest.size > 1:
            try:
                dec = _Decoder(buf, raw, pos[rest], starts[rest] + lengths[rest], ros1)
                cols: ColumnTable = {}
                off = dec.run(ops, np.zeros(rest.size, np.int64), cols)
                slack = size[rest] - off
                if np.any(slack < 0) or np.any(slack >= 8):
                    raise Unsupported("payload size does not match its type")
                parts.append((rest, cols))
                break
            except (Unsupported, IndexError):
                pass
        i = int(rest[0])
        p0, s0 = int(pos[i]), int(size[i])
        lay = _walk_layout(ops, mv[p0 : p0 + s0], ros1)
        if s0 - lay.size < 0 or s0 - lay.size >= 8:
            raise Unsupported("payload size does not match its type")
        cand = rest[size[rest] == s0]
        if lay.lens and cand.size > 1:
            idx = (np.asarray(lay.lens, np.int64)[:, None] + np.arange(4)).reshape(-1)
            ref = buf[p0 + idx]
            cand = cand[(buf[pos[cand][:, None] + idx] == ref).all(axis=1)]
        left[cand] = False
        step = cand.size if s0 == 0 else max(1, _GATHER_LIMIT // s0)
        if cand.size > step and _Run(buf, pos[cand[:3]], s0).stride and np.all(np.diff(pos[cand]) == s0):
            step = cand.size  # evenly spaced: one view, whatever its size
        for k in range(0, cand.size, step):  # runs too large to gather at once: in blocks of bounded size
            part = cand[k : k + step]
            parts.append((part, _run_columns(lay, _Run(buf, pos[part], s0))))
    return _merge_runs(parts, n, leaf_paths(ops))


def decode_objects(
    store: Typestore, msgtype: str, ops: tuple[Op, ...], payloads: list[bytes], ros1: bool
) -> ColumnTable:
    """Per-message fallback: rosbags deserializes each payload; the objects are flattened into columns.

    Raises:
        Exception: whatever rosbags raises for an undecodable payload.
    """
    fn = store.deserialize_ros1 if ros1 else store.deserialize_cdr
    objs = [fn(p, msgtype) for p in payloads]
    return flatten_objects(objs, ops)


def _get(obj: object, path: str) -> object:
    for part in path.split("."):
        obj = getattr(obj, part)
    return obj


def flatten_objects(objs: Sequence[object], ops: tuple[Op, ...], prefix: str = "") -> ColumnTable:
    """Flatten rosbags message objects into the column table `decode_columns` would produce."""
    cols: ColumnTable = {}
    n = len(objs)
    for op in ops:
        rel = op.path[len(prefix) :] if prefix else op.path
        vals = [_get(o, rel) for o in objs]
        if op.kind == "prim":
            cols[op.path] = np.array(vals, dtype=bool if op.is_bool else np.dtype(op.dtype)).reshape(n)
        elif op.kind == "string":
            cols[op.path] = np.array([str(v) for v in vals], dtype=object).reshape(n)
        elif op.kind in ("sarray", "sseq"):
            out = np.empty(n, dtype=object)
            for i, v in enumerate(cast("list[list[str]]", vals)):  # rosbags: a list of str per message
                out[i] = tuple(str(s) for s in v)
            cols[op.path] = out
        elif op.kind in ("array", "seq"):
            dt = bool if op.is_bool else np.dtype(op.dtype)
            arrs = [np.asarray(v, dtype=dt).reshape(-1) for v in vals]
            if op.kind == "array" or (n and all(a.shape == arrs[0].shape for a in arrs)):
                cols[op.path] = np.stack(arrs) if n else np.zeros((0, op.length), dt)
            else:
                cols[op.path] = arrs
        else:  # mseq / marray
            elems = cast("list[list[object]]", vals)  # rosbags: a list of message objects per message
            counts = {len(v) for v in elems}
            names = leaf_paths(op.sub)
            if len(counts) <= 1:
                c = counts.pop() if counts else 0
                per = [flatten_objects([v[j] for v in elems], op.sub) for j in range(c)]
                for name in names:
                    key = f"{op.path}.{name}"
                    first = per[0][name] if c else None
                    if c == 0:
                        cols[key] = np.zeros((n, 0))
                    elif isinstance(first, np.ndarray) and first.ndim == 1 and first.dtype != object:
                        # the same leaf of every element is of one kind (flatten_objects is deterministic)
                        cols[key] = np.stack(cast("list[GenericArray]", [p[name] for p in per]), axis=1)
                    else:
                        cols[key] = [tuple(p[name][i] for p in per) for i in range(n)]
            else:
                subs = [flatten_objects(list(v), op.sub) if v else None for v in elems]
                for name in names:
                    cols[f"{op.path}.{name}"] = [np.asarray(s[name]) if s is not None else np.zeros(0) for s in subs]
    return cols


# ----------------------------------------------------------------------------------------- encoding


class _Writes:
    def __init__(self) -> None:
        self.fixed: list[tuple[IntArray, ByteArray]] = []  # (offset (N,), bytes (N, s) or (s,))
        self.var: list[tuple[IntArray, IntArray, list[bytes]]] = []  # (offset, inverse, unique fragments)


def _string_fragment(s: str, ros1: bool) -> bytes:
    b = s.encode()
    if ros1:
        return len(b).to_bytes(4, "little") + b
    return (len(b) + 1).to_bytes(4, "little") + b + b"\0"


def _strings_fragment(items: tuple[str, ...], ros1: bool, with_count: bool) -> bytes:
    """Serialized string sequence starting at a 4-aligned offset (internal padding depends only on that)."""
    out = bytearray(len(items).to_bytes(4, "little") if with_count else b"")
    for s in items:
        if not ros1:
            out.extend(b"\0" * ((-len(out)) % 4))
        out.extend(_string_fragment(s, ros1))
    return bytes(out)


def _unique_fragments(values: Iterable[_H], make: Callable[[_H], bytes], n: int) -> tuple[IntArray, list[bytes]]:
    cache: dict[_H, int] = {}
    frags: list[bytes] = []
    inv = np.empty(n, np.int64)
    for i, v in enumerate(values):
        j = cache.get(v)
        if j is None:
            j = cache[v] = len(frags)
            frags.append(make(v))
        inv[i] = j
    return inv, frags


def encode_columns_general(
    ops: tuple[Op, ...], cols: Mapping[str, Column], n: int, ros1: bool = False
) -> tuple[bytes, IntArray]:
    """`encode_columns` without the fixed-layout shortcut (per-message offsets throughout)."""
    return encode_columns(ops, cols, n, ros1, _fixed=False)


def encode_columns(
    ops: tuple[Op, ...], cols: Mapping[str, Column], n: int, ros1: bool = False, _fixed: bool = True
) -> tuple[bytes, IntArray]:
    """Serialize `n` messages from a column table (the inverse of `decode_columns`).

    Missing columns default to zero / empty string / empty sequence (e.g. ROS1 ``header.seq``).

    Returns:
        (buffer of all payloads, start offsets (n + 1,): payload i is ``buf[starts[i]:starts[i+1]]``).

    Raises:
        Unsupported: sequences of messages (serialize those with rosbags).
    """
    if n > 1 and _fixed:
        try:
            return _encode_fixed(ops, cols, n, ros1)
        except Unsupported:
            pass
    off = np.zeros(n, np.int64)
    w = _Writes()
    off = _encode_ops(ops, cols, n, ros1, off, w)
    hdr = 0 if ros1 else 4
    sizes = off + hdr
    starts = np.zeros(n + 1, np.int64)
    np.cumsum(sizes, out=starts[1:])
    out = np.zeros(int(starts[-1]), np.uint8)
    base = starts[:-1] + hdr
    if not ros1 and n:
        out[starts[:-1] + 1] = 1
    for o, data in w.fixed:
        if data.ndim == 1:
            data = np.broadcast_to(data, (n, data.shape[0]))
        if data.shape[1]:
            out[(base + o)[:, None] + np.arange(data.shape[1])] = data
    for o, inv, frags in w.var:
        flens = np.array([len(f) for f in frags], np.int64)
        fstarts = np.zeros(len(frags) + 1, np.int64)
        np.cumsum(flens, out=fstarts[1:])
        blob = np.frombuffer(b"".join(frags), np.uint8)
        lens = flens[inv]
        total = int(lens.sum())
        if not total:
            continue
        rowstart = np.repeat(np.cumsum(lens) - lens, lens)
        k = np.arange(total) - rowstart
        src = np.repeat(fstarts[inv], lens) + k
        dst = np.repeat(base + o, lens) + k
        out[dst] = blob[src]
    return out.tobytes(), starts


def _encode_ops(
    ops: tuple[Op, ...], cols: Mapping[str, Column], n: int, ros1: bool, off: IntArray, w: _Writes
) -> IntArray:
    for op in ops:
        val = cols.get(op.path)
        if op.kind in ("prim", "array"):
            dt = np.dtype(op.dtype)
            s = dt.itemsize
            count = 1 if op.kind == "prim" else op.length
            if not ros1 and count:
                off = _align(off, min(s, 8))
            shape = (n,) if op.kind == "prim" else (n, count)
            arr = np.zeros(shape, dt) if val is None else np.broadcast_to(np.asarray(val).astype(dt), shape)
            w.fixed.append((off, np.ascontiguousarray(arr).view(np.uint8).reshape(n, s * count)))
            off = off + s * count
        elif op.kind == "string":
            if not ros1:
                off = _align(off, 4)
            values = [""] * n if val is None else [str(v) for v in val]
            inv, frags = _unique_fragments(values, lambda v: _string_fragment(v, ros1), n)
            w.var.append((off, inv, frags))
            off = off + np.array([len(f) for f in frags], np.int64)[inv]
        elif op.kind in ("sseq", "sarray"):
            if not ros1:
                off = _align(off, 4)
            seqs = cast("Iterable[Iterable[object]]", val)  # a string-list column: one sequence of str per message
            items: list[tuple[str, ...]] = [()] * n if val is None else [tuple(str(s) for s in v) for v in seqs]
            with_count = op.kind == "sseq"
            inv, frags = _unique_fragments(items, partial(_strings_fragment, ros1=ros1, with_count=with_count), n)
            w.var.append((off, inv, frags))
            off = off + np.array([len(f) for f in frags], np.int64)[inv]
        elif op.kind == "seq":
            dt = np.dtype(op.dtype)
            s = dt.itemsize
            if not ros1:
                off = _align(off, 4)
            if val is None:
                val = np.zeros((n, 0), dt)
            if isinstance(val, np.ndarray) and val.ndim == 2:
                c = val.shape[1]
                w.fixed.append((off, np.full((n, 4), 0, np.uint8) + np.frombuffer(np.uint32(c).tobytes(), np.uint8)))
                off = off + 4
                if c:
                    if not ros1:
                        off = _align(off, min(s, 8))
                    data = np.ascontiguousarray(val.astype(dt)).view(np.uint8).reshape(n, s * c)
                    w.fixed.append((off, data))
                    off = off + s * c
            else:
                rows = [np.asarray(v, dt).reshape(-1) for v in val]
                counts = np.array([r.shape[0] for r in rows], np.int64)
                w.fixed.append((off, counts.astype("<u4").view(np.uint8).reshape(n, 4)))
                off = off + 4
                if not ros1 and s > 1:
                    off = np.where(counts > 0, _align(off, min(s, 8)), off)
                w.var.append((off, np.arange(n), [r.tobytes() for r in rows]))
                off = off + counts * s
        else:
            raise Unsupported(f"{op.kind} field {op.path}")
    return off


def _first_row(cols: Mapping[str, Column]) -> ColumnTable:
    out: ColumnTable = {}
    for k, v in cols.items():
        if isinstance(v, np.ndarray):
            out[k] = v[:1]
        else:
            out[k] = list(v)[:1]
    return out


def _encode_fixed(ops: tuple[Op, ...], cols: Mapping[str, Column], n: int, ros1: bool) -> tuple[bytes, IntArray]:
    """Every message has the same layout (constant strings, equal sequence lengths): fill a structured array.

    Raises:
        Unsupported: the layout varies between messages.
    """
    for op in ops:
        val = cols.get(op.path)
        if op.kind in ("mseq", "marray"):
            raise Unsupported("messages inside messages")
        if val is None:
            continue
        if op.kind in ("string", "sseq", "sarray"):
            vals = val if isinstance(val, np.ndarray) else np.array(list(val) + [None], dtype=object)[:-1]
            if len(vals) != n:
                raise Unsupported("column length")
            first = vals[0]
            if op.kind == "string":
                if not (vals == first).all():
                    raise Unsupported("strings differ")
            elif any(v != first for v in vals):
                raise Unsupported("string lists differ")
        elif op.kind == "seq" and not (isinstance(val, np.ndarray) and val.ndim == 2):
            raise Unsupported("ragged sequence")
    template, _ = encode_columns_general(ops, _first_row(cols), 1, ros1)
    hdr = 0 if ros1 else 4
    size = len(template)
    lay = _layout(ops, memoryview(template)[hdr:], ros1)
    block = np.tile(np.frombuffer(template, np.uint8), (n, 1))
    if lay.numeric:
        names = [f"f{i}" for i in range(len(lay.numeric))]
        formats = [np.dtype(d) if c is None else np.dtype((d, (c,))) for _, _, d, c, _ in lay.numeric]
        offsets = [o + hdr for _, o, _, _, _ in lay.numeric]
        rec = block.view(np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": size})).reshape(
            n
        )
        for name, (path, _, d, c, _) in zip(names, lay.numeric, strict=True):
            val = cols.get(path)
            if val is None or c == 0:
                continue
            arr = np.asarray(val)
            rec[name] = arr.astype(np.dtype(d)) if c is None else arr.reshape(n, c).astype(np.dtype(d))
    return block.tobytes(), np.arange(n + 1, dtype=np.int64) * size
