"""Reading point clouds: PCD (ascii / binary / binary_compressed), PLY, NPZ and PointCloud2 messages.

Every reader returns a `sa_cli.data.Cloud` in metres with non-finite points
dropped (and counted), organized clouds keeping their (height, width) through `original_index`,
and extra per-point fields (e.g. mOSD's `label`) kept. Millimetre clouds are detected and scaled
(`Cloud.scale_applied == 0.001`); pass ``units="m"`` to keep raw values.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, TypedDict, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sa_cli.data import ByteArray, Cloud, FloatArray, GenericArray, IntArray, make_cloud, unpack_rgb
from sa_cli.errors import CloudError, TransformError
from sa_cli.replay.mcap_io import max_chunk_bytes

if TYPE_CHECKING:
    from sa_cli.replay.tf import TransformBuffer

#: sensor_msgs/PointField datatypes → numpy types.
POINTFIELD_TYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}

CLOUD_SUFFIXES = (".pcd", ".ply", ".npz")
RECORDING_SUFFIXES = (".mcap", ".bag", ".db3")


class CloudSpec(TypedDict, total=False):
    """The reader options of a ``path#topic@index`` cloud spec (`parse_cloud_spec`), for `read_cloud`."""

    topic: str
    index: int


class PointFieldMsg(Protocol):
    """A `sensor_msgs/PointField` message object (rosbags-style; `count` may be absent)."""

    @property
    def name(self) -> str: ...

    @property
    def offset(self) -> int: ...

    @property
    def datatype(self) -> int: ...


class PointCloud2Msg(Protocol):
    """A `sensor_msgs/PointCloud2` message object (rosbags-style; `header` may be absent)."""

    @property
    def height(self) -> int: ...

    @property
    def width(self) -> int: ...

    @property
    def fields(self) -> Sequence[PointFieldMsg]: ...

    @property
    def is_bigendian(self) -> bool: ...

    @property
    def point_step(self) -> int: ...

    @property
    def row_step(self) -> int: ...

    @property
    def data(self) -> bytes | ByteArray: ...


class _MessageItem(Protocol):
    """What `sa_cli.replay.read_messages` yields (`reader.Message`)."""

    @property
    def topic(self) -> str: ...

    @property
    def msg(self) -> object: ...


def parse_cloud_spec(spec: str) -> tuple[str, CloudSpec]:
    """Split ``path`` or ``path#topic@index`` into a path and reader options (used by the CLI).

    Args:
        spec: a file path, optionally ``LOG#/sa/cloud@3``.

    Returns:
        (path, {"topic": ..., "index": ...}).
    """
    if "#" not in spec:
        return spec, {}
    path, rest = spec.split("#", 1)
    topic, _, index = rest.partition("@")
    opts: CloudSpec = {"topic": topic or "/sa/cloud"}
    if index:
        opts["index"] = int(index)
    return path, opts


def read_cloud(
    path: str | Path,
    *,
    topic: str | None = None,
    index: int | None = None,
    time: float | None = None,
    units: str = "auto",
) -> Cloud:
    """Read a point cloud file or one PointCloud2 message of a recording.

    Args:
        path: a .pcd, .ply or .npz file, or a recording (.mcap, .bag, rosbag2 directory).
        topic: PointCloud2 topic of a recording (default "/sa/cloud").
        index: which message of `topic` (0-based; default 0).
        time: instead of `index`, the message whose log time (s since the recording's first
            message of `topic`... see `read_cloud_message`) is nearest to `time`.
        units: "auto" (detect millimetres), "m" or "mm".

    Returns:
        The cloud.

    Raises:
        CloudError: missing file, unknown format, malformed content or no points.
    """
    p = Path(path)
    if not p.exists():
        raise CloudError("file not found", p)
    suffix = p.suffix.lower()
    if p.is_dir() or suffix in RECORDING_SUFFIXES or topic is not None:
        return read_cloud_message(p, topic=topic or "/sa/cloud", index=index, time=time, units=units)
    readers = {".pcd": read_pcd, ".ply": read_ply, ".npz": read_npz}
    if suffix not in readers:
        raise CloudError(f"unknown cloud format {suffix!r} (expected .pcd, .ply, .npz or a recording)", p)
    try:
        cloud = readers[suffix](p, units=units)
    except CloudError:
        raise
    except Exception as exc:  # whatever else a malformed file makes numpy or a parser raise: one line
        text = str(exc).splitlines()[0] if str(exc) else ""
        raise CloudError(f"cannot read {suffix[1:].upper()}: {type(exc).__name__}{': ' + text if text else ''}",
                         p) from None
    if len(cloud) == 0:
        raise CloudError(f"no finite points ({cloud.nan_dropped} NaN points dropped)", p)
    return cloud


def _from_structured(arr: NDArray[np.void], shape: tuple[int, int] | None, units: str, source: str) -> Cloud:
    names = arr.dtype.names or ()
    missing = [c for c in "xyz" if c not in names]
    if missing:
        raise CloudError(f"no {'/'.join(missing)} field (fields: {', '.join(names)})", source)
    xyz = np.stack([np.asarray(arr[c], dtype=np.float64) for c in "xyz"], axis=1)
    rgb: ByteArray | None = None
    extra: dict[str, GenericArray] = {}
    label: IntArray | None = None
    for name in names:
        if name in ("x", "y", "z") or name.startswith("_"):
            continue
        col = np.asarray(arr[name])
        if name in ("rgb", "rgba") and rgb is None:
            rgb = unpack_rgb(col)
        elif name == "label":
            label = col.astype(np.int64)
        else:
            extra[name] = col
    if rgb is None and all(c in names for c in ("red", "green", "blue")):
        rgb = np.stack([np.asarray(arr[c]) for c in ("red", "green", "blue")], axis=1).astype(np.uint8)
        for c in ("red", "green", "blue"):
            extra.pop(c, None)
    try:
        return make_cloud(xyz, rgb=rgb, label=label, fields=extra, shape=shape, units=units, source=source)
    except ValueError as exc:
        raise CloudError(str(exc), source) from None


_PCD_SIZES = {"F": (4, 8), "I": (1, 2, 4, 8), "U": (1, 2, 4, 8)}
_PCD_KEYS = ("VERSION", "FIELDS", "COLUMNS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")
MAX_PCD_HEADER = 64 << 10


@dataclasses.dataclass(frozen=True)
class PcdHeader:
    """The parsed, checked header of a PCD file (v0.5–0.7)."""

    fields: tuple[str, ...]
    sizes: tuple[int, ...]
    types: tuple[str, ...]
    counts: tuple[int, ...]
    width: int
    height: int
    points: int
    data: str  # ascii | binary | binary_compressed
    body_start: int  # byte offset of the data

    @property
    def dtype(self) -> np.dtype[np.void]:
        """The packed little-endian point record (sub-arrays for COUNT > 1; padding fields renamed)."""
        names: list[str] = []
        for k, name in enumerate(self.fields):
            names.append(f"_pad{k}" if name == "_" or name in names else name)
        fmts = [(f"<{t.lower() if t != 'F' else 'f'}{n}", (c,)) if c > 1 else f"<{t.lower() if t != 'F' else 'f'}{n}"
                for t, n, c in zip(self.types, self.sizes, self.counts, strict=True)]
        return np.dtype({"names": names, "formats": fmts})


def parse_pcd_header(raw: bytes, path: str | Path) -> PcdHeader:
    """Parse and check a PCD header: one `CloudError` line for each way it can be wrong.

    Raises:
        CloudError: missing or unknown keys, FIELDS/SIZE/TYPE/COUNT of different lengths, sizes a type
            cannot have, non-positive WIDTH/HEIGHT, POINTS contradicting WIDTH × HEIGHT, unknown DATA.
    """
    keys: dict[str, list[str]] = {}
    pos = 0
    while True:
        nl = raw.find(b"\n", pos)
        if nl < 0 or nl > MAX_PCD_HEADER:
            raise CloudError("PCD header has no DATA line (not a PCD file, or truncated)", path)
        line = raw[pos:nl].decode("ascii", errors="replace").strip()
        pos = nl + 1
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        key = parts[0].upper()
        if key not in _PCD_KEYS:
            raise CloudError(f"PCD header: unknown line {line[:60]!r}", path)
        keys[key] = parts[1:]
        if key == "DATA":
            break
    fields = tuple(keys.get("FIELDS") or keys.get("COLUMNS") or ())
    if not fields:
        raise CloudError("PCD header has no FIELDS", path)

    def ints(key: str, default: list[str] | None = None) -> tuple[int, ...]:
        vals = keys.get(key, default)
        if vals is None:
            raise CloudError(f"PCD header has no {key}", path)
        try:
            out = tuple(int(v) for v in vals)
        except ValueError:
            raise CloudError(f"PCD header: {key} {' '.join(vals)[:60]!r} is not a list of integers", path) from None
        return out

    sizes = ints("SIZE")
    types = tuple(t.upper() for t in keys.get("TYPE", ()))
    counts = ints("COUNT", ["1"] * len(fields))
    lengths = {"FIELDS": len(fields), "SIZE": len(sizes), "TYPE": len(types), "COUNT": len(counts)}
    if len(set(lengths.values())) != 1:
        raise CloudError(
            "PCD header: FIELDS, SIZE, TYPE and COUNT differ in length ("
            + ", ".join(f"{k} {v}" for k, v in lengths.items()) + ")", path)
    for name, t, n, c in zip(fields, types, sizes, counts, strict=True):
        if t not in _PCD_SIZES:
            raise CloudError(f"PCD header: field {name} has TYPE {t!r} (expected F, I or U)", path)
        if n not in _PCD_SIZES[t]:
            raise CloudError(f"PCD header: field {name} has TYPE {t} with SIZE {n} (allowed: {_PCD_SIZES[t]})", path)
        if not 1 <= c <= 4096:
            raise CloudError(f"PCD header: field {name} has COUNT {c}", path)
    (width,) = ints("WIDTH")[:1] or (0,)
    (height,) = ints("HEIGHT", ["1"])[:1] or (0,)
    if width < 1 or height < 1:
        raise CloudError(f"PCD header: WIDTH {width} and HEIGHT {height} must be >= 1", path)
    points = ints("POINTS", [str(width * height)])[:1]
    if not points or points[0] != width * height:
        raise CloudError(
            f"PCD header: POINTS {points[0] if points else '(none)'} contradicts WIDTH × HEIGHT = {width} × {height}",
            path)
    data = (keys.get("DATA") or [""])[0].lower()
    if data not in ("ascii", "binary", "binary_compressed"):
        raise CloudError(f"PCD header: DATA {data!r} (expected ascii, binary or binary_compressed)", path)
    return PcdHeader(fields, sizes, types, counts, width, height, points[0], data, pos)


def _pcd_body(raw: bytes, h: PcdHeader, path: str | Path) -> NDArray[np.void]:
    """The points of a PCD body as a structured array, checked against the header's POINTS."""
    dtype = h.dtype
    step = dtype.itemsize
    need = h.points * step
    body = memoryview(raw)[h.body_start:]
    if h.data == "binary":
        have = len(body) // step
        if have < h.points:
            raise CloudError(f"binary PCD truncated: data holds {have} of the {h.points} points the header declares",
                             path)
        if have > h.points:
            raise CloudError(f"binary PCD: data holds {have} points, the header declares {h.points} (POINTS/WIDTH/"
                             "HEIGHT or SIZE contradict the data)", path)
        return np.frombuffer(body, dtype=dtype, count=h.points).copy()
    if h.data == "binary_compressed":
        if len(body) < 8:
            raise CloudError("binary_compressed PCD truncated before the size fields", path)
        csize, usize = (int(v) for v in np.frombuffer(body[:8], "<u4"))
        if usize != need:
            raise CloudError(f"binary_compressed PCD declares {usize} bytes of points, the header's "
                             f"{h.points} points × {step} bytes need {need}", path)
        if need > max_chunk_bytes():
            raise CloudError(f"PCD of {need:,} bytes of points is above the cap of {max_chunk_bytes():,} "
                             "(SA_MAX_CHUNK_BYTES)", path)
        if len(body) - 8 < csize:
            raise CloudError(f"binary_compressed PCD truncated: {len(body) - 8} of {csize} compressed bytes", path)
        import lzf

        try:
            flat = lzf.decompress(bytes(body[8: 8 + csize]), need + 1) if need else b""
        except Exception as exc:
            raise CloudError(f"binary_compressed PCD data does not decompress ({exc})", path) from None
        if flat is None or len(flat) != need:
            raise CloudError(f"binary_compressed PCD decompresses to {0 if flat is None else len(flat)} of the "
                             f"{need} bytes declared", path)
        out = np.empty(h.points, dtype=dtype)
        off = 0
        for name in dtype.names or ():  # column-major: every point's value of one field, field after field
            ft = dtype[name]
            n = h.points * ft.itemsize
            out[name] = np.frombuffer(flat, dtype=ft.base, count=h.points * max(1, int(np.prod(ft.shape))),
                                      offset=off).reshape((h.points, *ft.shape))
            off += n
        return out
    text = bytes(body).decode("ascii", errors="replace")
    rows = [r for r in text.splitlines() if r.strip()]
    if len(rows) != h.points:
        what = "truncated" if len(rows) < h.points else "has extra rows"
        raise CloudError(f"ascii PCD {what}: {len(rows)} rows, the header declares {h.points} points", path)
    ncol = sum(h.counts)
    try:
        table = np.array([r.split() for r in rows], dtype=np.float64) if rows else np.zeros((0, ncol))
    except ValueError:
        bad = next((k for k, r in enumerate(rows) if len(r.split()) != ncol), None)
        detail = f"row {bad} has {len(rows[bad].split())} values, expected {ncol}" if bad is not None else \
            "a value is not a number"
        raise CloudError(f"ascii PCD: {detail}", path) from None
    if table.ndim != 2 or table.shape[1] != ncol:
        raise CloudError(f"ascii PCD rows have {table.shape[-1] if table.ndim == 2 else '?'} values, expected {ncol}",
                         path)
    out = np.empty(h.points, dtype=dtype)
    col = 0
    for name, c in zip(dtype.names or (), h.counts, strict=True):
        out[name] = table[:, col] if c == 1 else table[:, col: col + c]
        col += c
    return out


def _check_float64(arr: NDArray[np.void], h: PcdHeader, path: str | Path) -> None:
    """Refuse SIZE 8 float fields whose values look like float32 data read as float64."""
    for name, t, n in zip(arr.dtype.names or (), h.types, h.sizes, strict=True):
        if t != "F" or n != 8 or name not in ("x", "y", "z") or h.data == "ascii":
            continue
        # Each 8-byte value read as two float32: for float32 data both halves are ordinary numbers (and the
        # low one rarely zero); for real float64 data the low half is mantissa bits, an ordinary float32 in
        # about one case in six, and zero for round values.
        halves = np.ascontiguousarray(arr[name], dtype="<f8").view("<f4").reshape(-1, 2).astype(np.float64)
        if not halves.size:
            continue
        mag = np.abs(halves)
        with np.errstate(invalid="ignore"):
            ordinary = (halves == 0) | ((mag >= 1e-6) & (mag <= 1e6))
        if np.mean(ordinary.all(axis=1)) > 0.9 and np.mean(halves[:, 0] != 0) > 0.5:
            raise CloudError(f"field {name} is declared SIZE 8 (float64), but its bytes read as float32 pairs "
                             "(float32 data with a wrong SIZE 8?)", path)


def read_pcd(path: str | Path, *, units: str = "auto") -> Cloud:
    """Read a PCD file (v0.5–0.7; ascii, binary or binary_compressed).

    The header is checked before any data is read (`parse_pcd_header`), and the data against it:
    a binary file cut short, POINTS/WIDTH/HEIGHT that contradict the data, or float32 data declared
    SIZE 8 are errors, not a smaller or garbled cloud.

    Raises:
        CloudError: the header or data are malformed or contradict each other (one line).
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise CloudError(f"cannot read PCD: {exc.strerror}", p) from None
    try:
        h = parse_pcd_header(raw, p)
        arr = _split_counts(_pcd_body(raw, h, p))
        _check_float64(arr, h, p)
    except CloudError as exc:
        raise CloudError(f"cannot read PCD: {exc.message}", p) from None
    shape = (h.height, h.width) if h.height > 1 and h.height * h.width == len(arr) else None
    return _from_structured(arr, shape, units, str(p))


def _split_counts(arr: NDArray[np.void]) -> NDArray[np.void]:
    """Flatten sub-array fields (PCD COUNT > 1) into name_0, name_1 ... columns."""
    if not any(arr.dtype[n].shape for n in arr.dtype.names or ()):
        return arr
    out: dict[str, GenericArray] = {}
    for n in arr.dtype.names or ():
        col = arr[n]
        if col.ndim > 1:
            for k in range(col.shape[1]):
                out[f"{n}_{k}"] = col[:, k]
        else:
            out[n] = col
    res = np.empty(len(arr), dtype=[(k, v.dtype) for k, v in out.items()])
    for key, v in out.items():
        res[key] = v
    return res


_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


def read_ply(path: str | Path, *, units: str = "auto") -> Cloud:
    """Read the `vertex` element of a PLY file (ascii, binary_little_endian, binary_big_endian).

    Elements before `vertex` must have no list properties in binary files (faces come after
    vertices in every writer we know).

    Raises:
        CloudError: not a PLY file, no vertex element, or truncated data.
    """
    p = Path(path)
    raw = p.read_bytes()
    if not raw.startswith(b"ply"):
        raise CloudError("not a PLY file (no 'ply' magic)", p)
    end = raw.find(b"end_header")
    nl = raw.find(b"\n", end) if end >= 0 else -1
    if end < 0 or nl < 0:
        raise CloudError("PLY header has no end_header line", p)
    body_start = nl + 1
    header = raw[:end].decode("ascii", errors="replace").splitlines()
    fmt = ""
    elements: list[tuple[str, int, list[tuple[str, str]]]] = []
    for k, line in enumerate(header):
        parts = line.split()
        if not parts or parts[0] in ("ply", "comment", "obj_info"):
            continue
        bad = f"PLY header line {k + 1} {line.strip()[:60]!r}"
        if parts[0] == "format":
            if len(parts) < 2:
                raise CloudError(f"{bad}: no format given", p)
            fmt = parts[1]
        elif parts[0] == "element":
            if len(parts) != 3 or not parts[2].isdigit():
                raise CloudError(f"{bad}: expected 'element NAME COUNT'", p)
            elements.append((parts[1], int(parts[2]), []))
        elif parts[0] == "property":
            if not elements:
                raise CloudError(f"{bad}: property before any element", p)
            if len(parts) >= 2 and parts[1] == "list":
                if len(parts) != 5:
                    raise CloudError(f"{bad}: expected 'property list COUNT_TYPE ITEM_TYPE NAME'", p)
                elements[-1][2].append((parts[-1], "list"))
            else:
                if len(parts) != 3:
                    raise CloudError(f"{bad}: expected 'property TYPE NAME'", p)
                if parts[1] not in _PLY_TYPES:
                    raise CloudError(f"unknown PLY property type {parts[1]!r}", p)
                if any(n == parts[2] for n, _ in elements[-1][2]):
                    raise CloudError(f"{bad}: property {parts[2]!r} repeated", p)
                elements[-1][2].append((parts[2], _PLY_TYPES[parts[1]]))
        else:
            raise CloudError(f"{bad}: unknown header keyword", p)
    names = [e[0] for e in elements]
    if "vertex" not in names:
        raise CloudError("PLY file has no vertex element", p)
    vi = names.index("vertex")
    n_vertex = elements[vi][1]
    props = elements[vi][2]
    if any(t == "list" for _, t in props):
        raise CloudError("PLY vertex element has list properties", p)
    if fmt == "ascii":
        lines = raw[body_start:].decode("ascii", errors="replace").splitlines()
        skip = sum(e[1] for e in elements[:vi])
        rows = lines[skip: skip + n_vertex]
        if len(rows) < n_vertex:
            raise CloudError(f"PLY truncated: {len(rows)} of {n_vertex} vertices", p)
        try:
            table = np.array([r.split()[: len(props)] for r in rows], dtype=np.float64)
        except ValueError as exc:
            raise CloudError(f"bad PLY vertex row: {exc}", p) from None
        arr = np.empty(n_vertex, dtype=[(n, t) for n, t in props])
        for k, (n, _) in enumerate(props):
            arr[n] = table[:, k]
    elif fmt in ("binary_little_endian", "binary_big_endian"):
        order = "<" if fmt == "binary_little_endian" else ">"
        offset = body_start
        for name, count, eprops in elements[:vi]:
            if any(t == "list" for _, t in eprops):
                raise CloudError(f"PLY element {name!r} with lists precedes vertices", p)
            offset += count * np.dtype([(n, order + t) for n, t in eprops]).itemsize
        dtype = np.dtype([(n, order + t) for n, t in props])
        need = n_vertex * dtype.itemsize
        if len(raw) - offset < need:
            raise CloudError(f"PLY truncated: {len(raw) - offset} of {need} vertex bytes", p)
        arr = np.frombuffer(raw, dtype=dtype, count=n_vertex, offset=offset)
    else:
        raise CloudError(f"unknown PLY format {fmt!r}", p)
    return _from_structured(arr, None, units, str(p))


def read_npz(path: str | Path, *, units: str = "auto") -> Cloud:
    """Read an NPZ holding `xyz` (N, 3) or (H, W, 3), optional `rgb`, `label` and other (N,) arrays.

    Arrays that are not per-point (e.g. ``world_from_camera`` (4, 4)) are kept in `Cloud.meta`.

    Raises:
        CloudError: no `xyz` array or inconsistent lengths.
    """
    p = Path(path)
    try:
        data = np.load(p, allow_pickle=False)
    except Exception as exc:
        raise CloudError(f"cannot read NPZ: {exc}", p) from None
    with data:
        if "xyz" not in data.files:
            raise CloudError(f"NPZ has no 'xyz' array (arrays: {', '.join(data.files)})", p)
        xyz = data["xyz"]
        n = int(np.prod(xyz.shape[:-1]))
        extra: dict[str, GenericArray] = {}
        meta: dict[str, GenericArray | np.generic[object]] = {}
        for k in data.files:
            if k in ("xyz", "rgb", "label"):
                continue
            arr = data[k]
            organized = xyz.ndim == 3 and arr.shape[:2] == xyz.shape[:2]
            if organized or (arr.ndim >= 1 and arr.shape[0] == n):
                extra[k] = arr
            else:
                meta[k] = arr
        try:
            cloud = make_cloud(
                xyz,
                rgb=data["rgb"] if "rgb" in data.files else None,
                label=data["label"] if "label" in data.files else None,
                fields=extra,
                units=units,
                source=str(p),
            )
        except ValueError as exc:
            raise CloudError(str(exc), p) from None
        return dataclasses.replace(cloud, meta=meta)


def pointcloud2_to_cloud(msg: PointCloud2Msg, *, units: str = "auto", source: str = "") -> Cloud:
    """Decode a `sensor_msgs/PointCloud2` (rosbags-style message object) into a Cloud.

    Args:
        msg: object with height, width, fields (name, offset, datatype, count), is_bigendian,
            point_step, row_step, data (bytes or uint8 array) and optionally header.frame_id.
        units: see `make_cloud`.
        source: provenance string for messages.

    Raises:
        CloudError: a field type is unknown or the data is shorter than declared.
    """
    height, width = int(msg.height), int(msg.width)
    step, row_step = int(msg.point_step), int(msg.row_step)
    order = ">" if msg.is_bigendian else "<"
    names: list[str] = []
    formats: list[str | tuple[str, tuple[int]]] = []
    offsets: list[int] = []
    for f in msg.fields:
        if int(f.datatype) not in POINTFIELD_TYPES:
            raise CloudError(f"PointField {f.name!r} has unknown datatype {f.datatype}", source)
        count = int(getattr(f, "count", 1) or 1)
        base = order + POINTFIELD_TYPES[int(f.datatype)]
        names.append(f.name)
        formats.append((base, (count,)) if count > 1 else base)
        offsets.append(int(f.offset))
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    data = np.frombuffer(bytes(msg.data) if not isinstance(msg.data, np.ndarray) else msg.data.tobytes(), np.uint8)
    if len(data) < height * row_step or row_step < width * step:
        raise CloudError(f"PointCloud2 data has {len(data)} bytes, needs {height * row_step}", source)
    rows = [np.frombuffer(data[r * row_step: r * row_step + width * step].tobytes(), dtype=dtype)
            for r in range(height)]
    arr = _split_counts(np.concatenate(rows) if rows else np.zeros(0, dtype=dtype))
    plain = np.empty(len(arr), dtype=[(n, arr.dtype[n].newbyteorder("=")) for n in arr.dtype.names or ()])
    for n in arr.dtype.names or ():
        plain[n] = arr[n]
    shape = (height, width) if height > 1 else None
    cloud = _from_structured(plain, shape, units, source)
    header = getattr(msg, "header", None)
    frame = getattr(header, "frame_id", "") or ""
    stamp = getattr(header, "stamp", None)
    meta = dict(cloud.meta)
    if stamp is not None:
        meta["stamp_ns"] = np.int64(int(getattr(stamp, "sec", 0)) * 1_000_000_000 + int(getattr(stamp, "nanosec", 0)))
    return dataclasses.replace(cloud, frame_id=frame, meta=meta)


def is_recording(path: str | Path) -> bool:
    """True for a recording (MCAP, ROS1 bag, rosbag2 directory or .db3) rather than a cloud file."""
    p = Path(path)
    return p.is_dir() or p.suffix.lower() in RECORDING_SUFFIXES


@functools.lru_cache(maxsize=4)
def _recording_transforms(path: str, mtime_ns: int, size: int) -> TransformBuffer:
    """The `TransformBuffer` of a recording, read once for all its clouds (keyed on the file's mtime and
    size, so an edited recording is read again)."""
    # tf reads recordings: scipy.spatial, rosbags and the reader stack (+0.4 s measured); cloud files never need it
    from sa_cli.replay.tf import TransformBuffer

    return TransformBuffer.from_recording(path)


def cloud_pose_from_tf(path: str | Path, cloud: Cloud, ground_frame: str) -> FloatArray:
    """The cloud frame's pose in `ground_frame` at the cloud's header stamp, from the recording's `/tf`
    and `/tf_static` (`sa_cli.replay.tf.TransformBuffer`).

    Args:
        path: the recording the cloud came from.
        cloud: a cloud read from it (its `frame_id` and ``meta["stamp_ns"]``).
        ground_frame: a z-up frame on the ground (ROS REP 105: ``base_footprint``, ``odom``, ``map``).

    Returns:
        (4, 4) ground_from_cloud, as an NPZ's ``world_from_camera``.

    Raises:
        TransformError: no frame id or stamp, no such frames in the tree, or the stamp outside it.
    """
    if not cloud.frame_id or "stamp_ns" not in cloud.meta:
        raise TransformError("the cloud has no header frame_id / stamp to look its pose up with", path)
    p = Path(path).resolve()
    stat = p.stat()
    buf = _recording_transforms(str(p), stat.st_mtime_ns, stat.st_size)
    if not buf.frames:
        raise TransformError("the recording has no /tf or /tf_static", path)
    try:
        return buf.lookup(ground_frame, cloud.frame_id, int(cloud.meta["stamp_ns"]))
    except TransformError as exc:
        raise TransformError(exc.message, path) from None


def read_cloud_message(
    path: str | Path,
    *,
    topic: str = "/sa/cloud",
    index: int | None = None,
    time: float | None = None,
    units: str = "auto",
) -> Cloud:
    """Read one PointCloud2 message of a recording via `sa_cli.replay.read_messages`.

    Args:
        path: recording (MCAP, ROS1 bag, rosbag2 directory).
        topic: the PointCloud2 topic.
        index: 0-based message index on `topic` (default 0).
        time: seconds since the first message on `topic`; the nearest message is taken.
        units: see `make_cloud`.

    Raises:
        CloudError: the topic is absent, the index out of range, or the reader is unavailable.
    """
    try:  # the reader stack and rosbags (+0.1 s measured): only clouds in recordings need them
        from sa_cli.replay import read_messages
    except ImportError:
        raise CloudError("reading clouds from recordings needs sa_cli.replay.read_messages", path) from None
    if index is not None and time is not None:
        raise CloudError("give --index or --time, not both", path)
    if time is not None and not np.isfinite(time):
        raise CloudError(f"--time must be a finite number of seconds, got {time}", path)
    want = 0 if index is None and time is None else index
    target = 0.0 if time is None else float(time)  # the time looked for when `want` is None
    best: tuple[float, object, int] | None = None
    first_ns: int | None = None
    k = -1
    with read_messages(path, topics=[topic]) as reader:
        for item in reader:
            topic_name, _msgtype, log_ns, msg = _unpack_item(item)
            if topic_name != topic:
                continue
            k += 1
            if want is not None:
                if k == want:
                    return pointcloud2_to_cloud(_as_pointcloud2(msg), units=units, source=f"{path}#{topic}@{k}")
                continue
            first_ns = log_ns if first_ns is None else first_ns
            gap = abs((log_ns - first_ns) * 1e-9 - target)
            if best is None or gap < best[0]:
                best = (gap, msg, k)
    if k < 0:
        raise CloudError(f"no messages on topic {topic}", path)
    if want is not None:
        raise CloudError(f"topic {topic} has {k + 1} messages; index {want} out of range", path)
    assert best is not None
    return pointcloud2_to_cloud(_as_pointcloud2(best[1]), units=units, source=f"{path}#{topic}@{best[2]}")


def _as_pointcloud2(msg: object) -> PointCloud2Msg:
    # a message of the PointCloud2 topic asked for (anything else fails on its first missing attribute)
    return cast(PointCloud2Msg, msg)


def _unpack_item(item: tuple[str, str, int, object] | _MessageItem) -> tuple[str, str, int, object]:
    if isinstance(item, tuple):
        return item[0], item[1], int(item[2]), item[3]
    return item.topic, getattr(item, "msgtype", ""), int(getattr(item, "log_time_ns", 0)), item.msg


def write_npz(path: str | Path, xyz: ArrayLike, **arrays: GenericArray) -> Path:
    """Write a cloud as NPZ (`xyz` plus any per-point or metadata arrays), compressed.

    Callers handle `--force` and atomicity (see `sa_cli.outputs.atomic_path`).
    """
    p = Path(path)
    with open(p, "wb") as fh:
        # numpy's stub lets **kwds fill its `allow_pickle: bool` too, so any ** mapping of arrays is refused
        np.savez_compressed(fh, xyz=np.asarray(xyz, dtype=np.float32), **arrays)  # type: ignore[arg-type]
    return p


def is_cloud_path(path: str | Path) -> bool:
    """True for a file name a cloud reader handles (by suffix)."""
    return Path(path).suffix.lower() in CLOUD_SUFFIXES

