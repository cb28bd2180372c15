"""The decode cache: decoded topics of a recording as Parquet, keyed by file hash, topic map and reader version.

Layout: ``CACHE_DIR/decode/<key>/meta.json`` plus ``topics.parquet`` (every decoded topic's columns,
prefixed ``<n>/``, padded with nulls to the longest topic: one file reads much faster than many), where
``key = sha256(recording)[:32] + "-" + topic-map digest + "-v" + READER_VERSION``. The cache dir is
``--cache DIR``, else ``$SA_CACHE_DIR``, else ``~/.cache/sa``. An entry is written atomically (temporary
directory, then rename); an entry that fails to load, or whose metadata does not match, is removed and
rebuilt, never trusted.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TypedDict

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from sa_cli.data import GenericArray, GoalChange, HumanPrediction, ObjectArray, Trial, TrialEvent, TrialInfo
from sa_cli.outputs import sha256_file
from sa_cli.replay.codec import Column, Ragged
from sa_cli.replay.reader import DecodedTopic, Recording, TopicInfo, decode_recording
from sa_cli.resources import schema_dir

READER_VERSION = 3


class StaleCacheWarning(UserWarning):
    """A cache entry was corrupt or stale and has been rebuilt."""


def default_cache_dir() -> Path:
    """``$SA_CACHE_DIR`` or ``~/.cache/sa``."""
    env = os.environ.get("SA_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "sa"


def cache_key(path: str | Path, map_digest: str, file_hash: str | None = None) -> str:
    """The cache key of a recording read through a topic map."""
    digest = file_hash or sha256_file(path)
    return f"{digest[:32]}-{map_digest}-v{READER_VERSION}"


class ColumnMeta(TypedDict, total=False):
    """How one cached column is stored (``meta.json``): its kind and what rebuilding it needs."""

    kind: str
    dtype: str
    width: int
    values: list[str] | list[list[str]]


#: One recording's row of the study dataset: its trials, the warnings reading it gave ((category, message)) and
#: its topic names when the map was detected from them.
StudyRow = tuple[list["Trial"], list[tuple[str, str]], list[str] | None]
#: A recording just read, for `StudyCache.put`: (its SHA-256, path, trials, warnings, topic names or None).
NewRow = tuple[str, Path, Sequence["Trial"], list[tuple[str, str]], Sequence[str] | None]


def _to_arrow(value: Column) -> tuple[pa.Array, ColumnMeta]:
    if isinstance(value, Ragged) and value.values.ndim == 1:
        offsets = pa.array(value.offsets, pa.int64())
        return pa.LargeListArray.from_arrays(offsets, pa.array(value.values)), {
            "kind": "ragged_flat",
            "dtype": value.values.dtype.str,
        }
    if isinstance(value, np.ndarray) and value.dtype != object:
        if value.ndim == 1:
            return pa.array(value), {"kind": "1d"}
        n, k = value.shape[0], int(np.prod(value.shape[1:]))
        offsets = pa.array(np.arange(n + 1, dtype=np.int32) * k)
        return pa.ListArray.from_arrays(offsets, pa.array(value.reshape(-1))), {
            "kind": "2d",
            "width": k,
            "dtype": value.dtype.str,
        }
    if isinstance(value, np.ndarray) and value.dtype == object and (value.size == 0 or isinstance(value[0], str)):
        codes, uniques = pd.factorize(value)  # strings repeat (frame ids, names): store codes + the unique values
        return pa.array(codes.astype(np.int32)), {"kind": "str", "values": [str(u) for u in uniques]}
    items = list(value)
    if items and all(isinstance(v, tuple) and all(isinstance(s, str) for s in v) for v in items):
        arr = np.fromiter(items, dtype=object, count=len(items))
        codes, uniques = pd.factorize(arr)
        return pa.array(codes.astype(np.int32)), {"kind": "strtuple", "values": [list(u) for u in uniques]}
    if items and all(isinstance(v, np.ndarray) and v.dtype != object and v.ndim == 1 for v in items):
        dt = items[0].dtype
        return pa.array([v.tolist() for v in items], pa.list_(pa.from_numpy_dtype(dt))), {
            "kind": "ragged",
            "dtype": dt.str,
        }
    return pa.array(
        [
            json.dumps(np.asarray(v, dtype=object).tolist() if not isinstance(v, tuple) else list(v), default=float)
            for v in items
        ],
        pa.string(),
    ), {"kind": "json"}


def _from_arrow(col: pa.ChunkedArray, meta: ColumnMeta, n: int) -> Column:
    kind = meta["kind"]
    if kind == "1d":
        plain: GenericArray = col.to_numpy()
        return plain
    if kind == "2d":
        flat = pa.concat_arrays([c.flatten() for c in col.chunks]) if col.num_chunks else pa.array([])
        return np.asarray(flat.to_numpy(zero_copy_only=False), dtype=np.dtype(meta["dtype"])).reshape(n, meta["width"])
    if kind in ("str", "strtuple"):
        values = np.fromiter(
            (v if isinstance(v, str) else tuple(v) for v in meta["values"]), dtype=object, count=len(meta["values"])
        )
        codes = col.to_numpy()
        if codes.size and (codes.min() < 0 or codes.max() >= len(values)):
            raise ValueError("string codes out of range")
        strings: ObjectArray = values[codes]
        return strings
    if kind == "ragged_flat":
        flat = pa.concat_arrays(col.chunks) if col.num_chunks != 1 else col.chunk(0)
        offsets = np.asarray(flat.offsets.to_numpy(zero_copy_only=False), np.int64)
        values = np.asarray(flat.values.to_numpy(zero_copy_only=False), dtype=np.dtype(meta["dtype"]))
        if offsets.shape[0] != n + 1 or offsets[0] < 0 or np.any(np.diff(offsets) < 0) or offsets[-1] > len(values):
            raise ValueError("ragged offsets out of range")
        return Ragged(values, offsets)
    if kind == "ragged":
        dt = np.dtype(meta["dtype"])
        return [np.asarray(v, dtype=dt) for v in col.to_pylist()]
    return [tuple(json.loads(v)) for v in col.to_pylist()]


def save(entry: Path, rec: Recording, file_hash: str) -> None:
    """Write a cache entry atomically."""
    entry.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{entry.name}.", dir=entry.parent))
    try:
        topics_meta = {}
        rows = max((dt.count for dt in rec.topics.values()), default=0)
        arrays: dict[str, pa.Array] = {}

        def put(key: str, arr: pa.Array) -> None:
            # Every topic's columns share one table, padded with nulls to the longest topic.
            arrays[key] = arr if len(arr) == rows else pa.concat_arrays([arr, pa.nulls(rows - len(arr), arr.type)])

        for k, (name, dt) in enumerate(sorted(rec.topics.items())):
            put(f"{k}/__log_ns", pa.array(dt.log_ns))
            cmeta = {}
            for cname, value in dt.cols.items():
                arr, m = _to_arrow(value)
                put(f"{k}/{cname}", arr)
                cmeta[cname] = m
            topics_meta[name] = {
                "prefix": f"{k}/",
                "msgtype": dt.msgtype,
                "declared": dt.declared,
                "count": dt.count,
                "columns": cmeta,
            }
        meta = {
            "reader_version": READER_VERSION,
            "sha256": file_hash,
            "path": str(rec.path),
            "fmt": rec.fmt,
            "problems": rec.problems,
            "topics": topics_meta,
            "infos": [[i.topic, i.msgtype, i.count, i.declared, i.first_ns, i.last_ns, i.encoding] for i in rec.infos],
        }
        pq.write_table(pa.table(arrays) if arrays else pa.table({}), tmp / "topics.parquet", compression="zstd")
        (tmp / "meta.json").write_text(json.dumps(meta))
        if entry.exists():
            shutil.rmtree(entry, ignore_errors=True)
        try:
            os.replace(tmp, entry)
        except OSError:
            if not (entry / "meta.json").exists():  # another process may have just written the same entry
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def load(entry: Path, path: Path, file_hash: str) -> Recording:
    """Read a cache entry.

    Raises:
        ValueError: the entry is stale or corrupt (callers rebuild it).
    """
    try:
        meta = json.loads((entry / "meta.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"unreadable meta.json: {exc}") from None
    if meta.get("reader_version") != READER_VERSION or meta.get("sha256") != file_hash:
        raise ValueError("stale entry")
    topics = {}
    try:
        table = pq.ParquetFile(entry / "topics.parquet").read(use_threads=False)
        names = set(table.column_names)
        for name, tm in meta["topics"].items():
            n, pre = int(tm["count"]), tm["prefix"]
            wanted = [f"{pre}__log_ns", *(pre + c for c in tm["columns"])]
            if n > table.num_rows or not names.issuperset(wanted):
                raise ValueError(f"topic {name}: table does not match meta.json")
            cols = {c: _from_arrow(table.column(pre + c).slice(0, n), m, n) for c, m in tm["columns"].items()}
            log_ns = table.column(f"{pre}__log_ns").slice(0, n).to_numpy()
            topics[name] = DecodedTopic(name, tm["msgtype"], log_ns, cols, tm["declared"])
        infos = [TopicInfo(*row) for row in meta["infos"]]
    except ValueError:
        raise
    except Exception as exc:  # pyarrow errors for damaged files
        raise ValueError(f"corrupt entry: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    return Recording(path, meta["fmt"], topics, infos, list(meta["problems"]))


def cached_decode(
    path: str | Path,
    topics: set[str] | None,
    map_digest: str,
    cache_dir: str | Path | None = None,
    use_cache: bool = True,
    skip: set[str] | None = None,
    select: Callable[[list[str]], set[str]] | None = None,
) -> Recording:
    """Decode a recording through the cache.

    Args:
        path: the recording.
        topics: topics to decode (None: all).
        map_digest: topic-map digest (part of the key).
        cache_dir: cache root (None: `default_cache_dir()`).
        use_cache: False decodes without reading or writing the cache.
        skip: topics never decoded.
        select: callable(list of topic names) -> set of topics to decode, applied after opening.

    Returns:
        The decoded recording.
    """
    path = Path(path)
    if not use_cache:
        return decode_recording(path, topics, skip, select)
    file_hash = sha256_file(path)
    entry = Path(cache_dir or default_cache_dir()) / "decode" / cache_key(path, map_digest, file_hash)
    if entry.exists():
        try:
            return load(entry, path, file_hash)
        except ValueError as exc:
            warnings.warn(f"{path}: cache entry {entry.name} rebuilt ({exc})", StaleCacheWarning, stacklevel=2)
            shutil.rmtree(entry, ignore_errors=True)
    rec = decode_recording(path, topics, skip, select)
    try:
        save(entry, rec, file_hash)
    except OSError as exc:
        warnings.warn(f"cannot write the decode cache at {entry}: {exc}", StaleCacheWarning, stacklevel=2)
    return rec


# ---------------------------------------------------------------------------------------- study level
#
# Reading a study is one Arrow dataset, not one cache entry per recording: ``CACHE_DIR/trials/<context>/`` holds
# Arrow IPC shards, each a table with one row per recording (``key`` = the recording's SHA-256, ``name`` = its
# file name, which the topic maps may read trial metadata from, ``meta`` = JSON of its trials and the warnings
# reading it gave, ``arrays`` = every array of its trials, end to end). ``context`` digests everything else the
# trials depend on (topic map, goals file, replay settings, reader versions). A warm read opens the shards once
# (memory-mapped; arrays are views of them); recordings not found are read and written together as one new
# shard (atomically: temporary file, then rename), so a changed recording invalidates only its own row (its
# new hash is a miss). More than `MAX_SHARDS` shards are merged into one.

TRIALS_VERSION = 2
MAX_SHARDS = 8
_TRIAL_ARRAYS = (
    "t", "x", "q", "u_h", "gripper", "mode", "goals", "true_goal", "alpha", "confidence", "predicted_goal",
    "belief", "u_r", "u_robot", "joints", "raw_axes", "raw_buttons", "body",
)  # fmt: skip


def study_context(parts: dict[str, object]) -> str:
    """Digest of what a recording's trials depend on besides its bytes (the study dataset's folder name)."""
    import hashlib

    maps = sorted((schema_dir() / "topic-maps").glob("*.toml"))
    text = json.dumps(
        {**parts, "reader": READER_VERSION, "trials": TRIALS_VERSION, "maps": [m.read_text() for m in maps]},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def trials_to_row(
    trials: Sequence[Trial], warns: list[tuple[str, str]], path: Path, topics: Sequence[str] | None = None
) -> tuple[str, bytes]:
    """(meta JSON, array bytes) of one recording's trials.

    Raises:
        TypeError: a trial carries `extra` values JSON cannot hold exactly (the recording is not cached).
    """
    from dataclasses import asdict

    blobs: list[bytes] = []
    off = 0
    metas = []
    for tr in trials:
        arrays = {}
        for name in _TRIAL_ARRAYS:
            a = getattr(tr, name)
            if a is None:
                continue
            data = np.ascontiguousarray(a).tobytes()
            arrays[name] = [off, a.dtype.str, list(a.shape)]
            blobs.append(data)
            off += len(data)
        extra = json.loads(json.dumps(tr.extra))
        if extra != tr.extra or any(type(extra[k]) is not type(v) for k, v in tr.extra.items()):
            raise TypeError("extra values do not survive JSON")
        metas.append({
            "info": asdict(tr.info), "trial_id": tr.trial_id, "source": tr.source, "start_ns": tr.start_ns,
            "goal_names": list(tr.goal_names), "joint_names": list(tr.joint_names),
            "mode_names": list(tr.mode_names), "events": [[e.t, e.kind, e.goal] for e in tr.events],
            "goal_changes": [[g.t, g.from_goal, g.to_goal] for g in tr.goal_changes],
            "human_predictions": [[h.t, h.observer, h.goal] for h in tr.human_predictions],
            "extra": tr.extra, "success": tr.success, "arrays": arrays,
        })  # fmt: skip
    doc = {"path": str(path), "trials": metas, "warnings": warns, "topics": None if topics is None else list(topics)}
    return json.dumps(doc), b"".join(blobs)


def trials_from_row(meta: str, data: bytes | memoryview, base: int, path: Path) -> StudyRow:
    """The trials, warnings and topic names of one row (`data` a buffer holding its arrays from offset `base`).

    Raises:
        ValueError: the row is damaged (callers read the recording again).
    """
    doc = json.loads(meta)
    trials = []
    for m in doc["trials"]:
        arrays = {}
        for name, (off, dt, shape) in m["arrays"].items():
            dtype = np.dtype(dt)
            count = math.prod(shape)  # 1 for a scalar (shape [])
            arrays[name] = np.frombuffer(data, dtype, count, base + off).reshape(shape)
        info = dict(m["info"])
        info["goal_names"] = tuple(info["goal_names"])
        trial = Trial(
            info=TrialInfo(**info), trial_id=m["trial_id"], source=str(path), start_ns=int(m["start_ns"]),
            goal_names=tuple(m["goal_names"]), joint_names=tuple(m["joint_names"]),
            mode_names=tuple(m["mode_names"]), events=tuple(TrialEvent(*e) for e in m["events"]),
            goal_changes=tuple(GoalChange(*g) for g in m["goal_changes"]),
            human_predictions=tuple(HumanPrediction(*h) for h in m["human_predictions"]),
            extra=m["extra"], success=m["success"], **arrays,
        )  # fmt: skip
        trial.validate()
        trials.append(trial)
    old = str(doc["path"])
    warns = [(c, msg.replace(old, str(path)) if old else msg) for c, msg in doc["warnings"]]
    return trials, warns, doc.get("topics")


class StudyCache:
    """The study-level dataset of one context (see above): look recordings up by hash, add the ones read."""

    def __init__(self, cache_dir: str | Path | None, context: str) -> None:
        self.dir = Path(cache_dir or default_cache_dir()) / "trials" / context
        self.rows: dict[tuple[str, str], tuple[pa.Table, int]] = {}  # (hash, name) -> (shard table, row)
        self.shards: list[Path] = []
        self._open()

    def _open(self) -> None:
        import pyarrow.ipc as ipc

        if not self.dir.is_dir():
            return
        for shard in sorted(self.dir.glob("shard-*.arrow")):
            try:
                table = ipc.open_file(pa.memory_map(str(shard), "r")).read_all()
                keys = table.column("key").to_pylist()
                names = table.column("name").to_pylist()
            except Exception as exc:  # a damaged shard: dropped (its recordings are read again)
                warnings.warn(f"study cache shard {shard} removed ({exc})", StaleCacheWarning, stacklevel=3)
                shard.unlink(missing_ok=True)
                continue
            self.shards.append(shard)
            for i, key in enumerate(zip(keys, names, strict=True)):
                self.rows.setdefault(key, (table, i))

    def get(self, file_hash: str, path: Path) -> StudyRow | None:
        """The cached trials, warnings and topic names of a recording, or None."""
        hit = self.rows.get((file_hash, path.name))
        if hit is None:
            return None
        table, i = hit
        try:
            col = table.column("arrays")
            chunk_i, j = 0, i
            while j >= len(col.chunk(chunk_i)):
                j -= len(col.chunk(chunk_i))
                chunk_i += 1
            chunk = col.chunk(chunk_i)
            offsets = np.frombuffer(chunk.buffers()[1], np.int64)
            base = int(offsets[chunk.offset + j])
            data = chunk.buffers()[2] if chunk.buffers()[2] is not None else b""
            return trials_from_row(table.column("meta")[i].as_py(), data, base, path)
        except Exception:  # noqa: BLE001 - a damaged row is a miss
            return None

    def put(self, rows: Sequence[NewRow]) -> None:
        """Write the trials of newly read recordings as one shard (hash, path, trials, warnings, topics per row)."""
        import hashlib

        keys, names, metas, blobs = [], [], [], []
        for file_hash, path, trials, warns, topics in rows:
            try:
                meta, blob = trials_to_row(trials, warns, path, topics)
            except (TypeError, ValueError):
                continue
            keys.append(file_hash)
            names.append(path.name)
            metas.append(meta)
            blobs.append(blob)
        if not keys:
            return
        table = pa.table({
            "key": pa.array(keys, pa.string()), "name": pa.array(names, pa.string()),
            "meta": pa.array(metas, pa.large_string()), "arrays": pa.array(blobs, pa.large_binary()),
        })  # fmt: skip
        digest = hashlib.sha256("\n".join(f"{k}/{n}" for k, n in zip(keys, names, strict=True)).encode())
        self.dir.mkdir(parents=True, exist_ok=True)
        self._write(table, self.dir / f"shard-{digest.hexdigest()[:24]}.arrow")
        if len(self.shards) + 1 > MAX_SHARDS:
            self._merge()

    def _write(self, table: pa.Table, dest: Path) -> None:
        import pyarrow.ipc as ipc

        fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", dir=dest.parent)
        os.close(fd)
        try:
            with pa.OSFile(tmp, "wb") as sink, ipc.new_file(sink, table.schema) as writer:
                writer.write_table(table)
            os.replace(tmp, dest)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        self.shards.append(dest)

    def _merge(self) -> None:
        """All shards into one (rows of the same recording kept once)."""
        import pyarrow.ipc as ipc

        tables = []
        for shard in sorted(set(self.shards)):
            try:
                tables.append(ipc.open_file(pa.memory_map(str(shard), "r")).read_all())
            except Exception:  # noqa: BLE001 - vanished or damaged: its rows are simply not merged
                continue
        if not tables:
            return
        merged = pa.concat_tables(tables)
        keys = list(zip(merged.column("key").to_pylist(), merged.column("name").to_pylist(), strict=True))
        first = sorted({k: i for i, k in reversed(list(enumerate(keys)))}.values())
        merged = merged.take(pa.array(first, pa.int64()))
        old = sorted(set(self.shards))
        self.shards = []
        self._write(merged, self.dir / f"shard-merged-{len(first)}-{os.getpid()}.arrow")
        for shard in old:
            if shard not in self.shards:
                shard.unlink(missing_ok=True)
