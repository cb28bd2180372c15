"""Folders of per-topic CSVs written by the common ``bag2csv`` script, read as recordings.

The script (Nick Speal's ``bag2csv.py`` and its many copies) writes one file per topic, named from the
topic (``/trial_marker`` -> ``_trial_marker.csv``, or ``_slash_trial_marker.csv`` in the later variant),
with one row per message. Each row is ``str(msg)`` split into ``name: value`` lines, so the dialect is:

- the first column, ``rosbagTimestamp``, is the message's log time in **seconds since the bag's start**
  (relative), while a header's ``secs`` / ``nsecs`` are the **absolute** stamp (seconds since 1970);
- nested message fields appear as an **empty placeholder column** named after the field (``header``,
  ``stamp``, ``pose``), followed by their leaves under the leaves' own names (``seq``, ``secs``, ``x``);
- strings are written as genpy prints them: quoted (``"start"``, which the CSV writer doubles into
  ``\"\"\"start\"\"\"``) or ``''`` for the empty string;
- arrays are Python list text: ``"[7.5, 15.0]"``; booleans ``True`` / ``False``.

`read_topic` parses one file with pyarrow's C++ CSV reader; the unquoting and the list parsing are
pyarrow compute kernels over whole columns (no Python loop over rows). Columns keep the CSV's names,
except that a leaf name repeated in one file (``linear: x y z``, ``angular: x y z``) is qualified by
the placeholder before it (``linear.x`` ... ``angular.z``), and ``.1``, ``.2`` are appended if that
is still not unique. Types are inferred per column (`ColumnInfo.kind`); see ``docs/log-format.md``.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
from numpy.typing import NDArray

from sa_cli.data import GenericArray, IntArray, ObjectArray
from sa_cli.errors import LogFormatError
from sa_cli.replay.mcap_io import RawTopic
from sa_cli.replay.recording import DecodedTopic, Recording, TopicInfo

FORMAT = "bag2csv"
ENCODING = "bag2csv"
TIME_COLUMN = "rosbagTimestamp"
BAG_SUFFIXES = (".bag", ".mcap")


@dataclass(frozen=True)
class ColumnInfo:
    """One CSV column: its name in `DecodedTopic.cols` (None: a dropped placeholder), the CSV's name, its kind.

    Kinds: ``float64``, ``int64``, ``bool``, ``str`` (scalars); ``float64[k]``, ``int64[k]``, ``bool[k]``
    (list text of k items per row, a (n, k) array); ``str[]`` (list of strings, a tuple per row);
    ``placeholder`` (an empty column standing for a nested message; dropped); ``empty`` (no rows).
    """

    name: str | None
    csv_name: str
    kind: str


@dataclass
class CsvTopic:
    """One parsed ``_<topic>.csv``: the decoded topic, its columns and what was noticed while parsing."""

    path: Path
    decoded: DecodedTopic
    columns: list[ColumnInfo]
    problems: list[str] = field(default_factory=list)

    @property
    def has_header(self) -> bool:
        """The rows carry a std_msgs/Header (placeholder ``header``, then ``seq``, ``stamp``, ``secs``, ``nsecs``)."""
        return [c.csv_name for c in self.columns[:5]] == ["header", "seq", "stamp", "secs", "nsecs"]


# ------------------------------------------------------------------------------------------- naming


def topic_name(file_name: str) -> str:
    """The ROS topic a bag2csv file name stands for.

    ``_slash_a_slash_b.csv`` -> ``/a/b``; ``_trial_marker.csv`` -> ``/trial_marker`` (only the leading
    ``_`` becomes ``/``: the original script wrote every ``/`` as ``_``, so ``/a/b`` and ``/a_b`` give the
    same file name and cannot be told apart; such names are read as ``/a_b``).
    """
    stem = file_name[:-4] if file_name.lower().endswith(".csv") else file_name
    if "_slash_" in stem:
        return stem.replace("_slash_", "/") if stem.startswith("_slash_") else "/" + stem.replace("_slash_", "/")
    return "/" + stem[1:] if stem.startswith("_") else "/" + stem


def csv_files(folder: Path) -> list[Path]:
    """The topic files of a bag2csv folder: ``_*.csv`` directly inside, sorted by name."""
    return sorted(p for p in folder.glob("_*.csv") if p.is_file())


def is_bag2csv_dir(path: Path) -> bool:
    """A directory holding at least one ``_<topic>.csv`` file (and no ROS2 ``metadata.yaml``)."""
    return path.is_dir() and not (path / "metadata.yaml").exists() and bool(csv_files(path))


def is_export_only(path: Path) -> bool:
    """A bag2csv folder with no bag or MCAP next to its CSVs (when both are there, the bag is the recording)."""
    return is_bag2csv_dir(path) and not any(p.suffix in BAG_SUFFIXES for p in path.iterdir() if p.is_file())


def check_head(path: Path) -> list[str]:
    """The header cells of a bag2csv topic file (reading only its start).

    Raises:
        LogFormatError: empty, binary, or its first header cell is not ``rosbagTimestamp``.
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(1 << 16)
    except OSError as exc:
        raise LogFormatError(f"cannot read: {exc.strerror or exc}", path) from None
    return _header(path, head)


# ------------------------------------------------------------------------------------------ parsing


def _header(path: Path, buf: bytes) -> list[str]:
    if not buf.strip():
        raise LogFormatError("empty file (not a bag2csv CSV)", path)
    if b"\x00" in buf[:4096]:
        raise LogFormatError("not a CSV file (binary content)", path)
    first = buf.split(b"\n", 1)[0].rstrip(b"\r").lstrip(b"\xef\xbb\xbf")
    try:
        names = next(csv.reader(io.StringIO(first.decode("utf-8"))))
    except (UnicodeDecodeError, StopIteration, csv.Error) as exc:
        raise LogFormatError(f"not a CSV file ({exc})", path) from None
    if not names or names[0] != TIME_COLUMN:
        got = names[0][:40] if names else ""
        raise LogFormatError(
            f"no {TIME_COLUMN} column (first header cell is {got!r}); not a bag2csv export", path
        )
    return names


def _unique_names(names: list[str], placeholder: list[bool]) -> list[str]:
    """CSV names, with repeated leaves qualified by their placeholder (see the module docstring).

    A placeholder's leaves are not delimited in the text (the script strips the indentation), so only the
    run of repeated names right after it is qualified, plus the ``w`` that completes an ``x, y, z`` run
    (a Quaternion): PoseStamped gives ``position.x`` ... ``orientation.w``, and a field after the nested
    one keeps its own name.
    """
    leaves = [n for n, ph in zip(names, placeholder, strict=True) if not ph]
    repeated = {n for n in leaves if leaves.count(n) > 1}
    out = list(names)
    current: str | None = None
    run, xyz = False, list[str]()
    for i, (name, ph) in enumerate(zip(names, placeholder, strict=True)):
        if ph:
            current, run, xyz = name, True, []
            continue
        if run and current is not None and (name in repeated or (name == "w" and xyz == ["x", "y", "z"])):
            out[i] = f"{current}.{name}"
            xyz.append(name)
        else:
            run = False
    seen: dict[str, int] = {}
    final = []
    for n in out:
        k = seen.get(n, 0)
        seen[n] = k + 1
        final.append(n if k == 0 else f"{n}.{k}")
    return final


def _unquote(arr: pa.Array) -> pa.Array:
    """Strip one pair of matching quotes (``"x"`` or ``'x'``); ``''`` becomes the empty string."""
    n = pc.utf8_length(arr)
    long_enough = pc.greater_equal(n, 2)
    dq = pc.and_(pc.and_(pc.starts_with(arr, '"'), pc.ends_with(arr, '"')), long_enough)
    sq = pc.and_(pc.and_(pc.starts_with(arr, "'"), pc.ends_with(arr, "'")), long_enough)
    quoted = pc.or_(dq, sq)
    return pc.if_else(quoted, pc.utf8_slice_codeunits(arr, 1, -1), arr)


def _strings(arr: pa.Array) -> ObjectArray:
    """A pyarrow string array as a numpy object array of str (through its dictionary: values repeat)."""
    d = pc.dictionary_encode(arr)
    values: ObjectArray = np.asarray(d.dictionary.to_numpy(zero_copy_only=False), dtype=object)
    out: ObjectArray = values[d.indices.to_numpy(zero_copy_only=False).astype(np.intp)]
    return out


def _numbers(inner: pa.Array, flat: pa.Array) -> tuple[GenericArray | None, str]:
    """List items as int64 when no row has a ``.``, exponent, nan or inf, else float64; (None, "") if not numbers.

    (A failing cast costs more than the whole parse, so the integer test is a regex over the rows.)
    """
    floaty = pc.any(pc.match_substring_regex(inner, "[.eEnNiI]")).as_py()
    for typ, kind in ((pa.float64(), "float64"),) if floaty else ((pa.int64(), "int64"), (pa.float64(), "float64")):
        try:
            values: GenericArray = pc.cast(flat, typ).to_numpy(zero_copy_only=False)
            return values, kind
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            continue
    return None, ""


def _list_column(path: Path, name: str, u: pa.Array, idx: NDArray[np.intp]) -> tuple[GenericArray, str]:
    """Parse list text (``[1.0, 2.0]``) into a (n, k) array (or tuples of str), on the column's distinct values.

    Args:
        u: the distinct cell texts; idx: each row's index into `u`.
    """
    rows, m = idx.shape[0], len(u)
    inner = pc.utf8_trim_whitespace(pc.utf8_slice_codeunits(u, 1, -1))
    empty = pc.equal(inner, "").to_numpy(zero_copy_only=False)
    if empty.all():
        return np.zeros((rows, 0)), "float64[0]"
    full = pc.filter(inner, pa.array(~empty))
    parts = pc.split_pattern(full, ",")
    flat = pc.utf8_trim_whitespace(pc.list_flatten(parts))
    lens = np.zeros(m, np.int64)
    lens[~empty] = pc.list_value_length(parts).to_numpy(zero_copy_only=False)
    row_lens = lens[idx]
    lo, hi = int(row_lens.min()), int(row_lens.max())
    values, kind = _numbers(full, flat)
    if values is None and pc.all(pc.is_in(flat, pa.array(["True", "False"]))).as_py():
        values, kind = pc.equal(flat, "True").to_numpy(zero_copy_only=False), "bool"
    if values is not None:
        if lo != hi:
            first = int(np.flatnonzero(row_lens != row_lens[0])[0])
            raise LogFormatError(
                f"column {name!r}: list lengths differ between rows ({lo} to {hi} items; row 1 has "
                f"{int(row_lens[0])}, row {first + 1} has {int(row_lens[first])}); ragged arrays are not supported",
                path,
            )
        table = np.zeros((m, hi), values.dtype)
        table[~empty] = values.reshape(-1, hi)
        return table[idx], f"{kind}[{hi}]"
    # lists of strings: one tuple per row (the codec's convention for string[] fields); each distinct text is
    # read as the Python list literal genpy wrote, so an item holding a comma stays one item
    texts = _strings(_unquote(flat))
    offsets = np.r_[0, np.cumsum(lens[~empty])]
    split = iter([tuple(texts[a:b]) for a, b in zip(offsets[:-1].tolist(), offsets[1:].tolist(), strict=True)])
    cells = u.to_pylist()
    per_value = np.empty(m, dtype=object)
    per_value[:] = [() if e else _string_list(cell, next(split)) for e, cell in zip(empty.tolist(), cells, strict=True)]
    out: GenericArray = per_value[idx]
    return out, "str[]"


def _string_list(text: str, split: tuple[object, ...]) -> tuple[object, ...]:
    """The items of list text ``['a, b', "it's"]`` as genpy writes a string[] (Python's repr of a list: quoted,
    escaped items), by `ast.literal_eval`; text that is not such a literal keeps its comma-split items."""
    import ast

    try:
        value = ast.literal_eval(text.strip())
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError):
        return split
    if isinstance(value, list) and all(isinstance(v, str) for v in value):
        return tuple(value)
    return split


def _convert(path: Path, name: str, col: pa.ChunkedArray) -> tuple[GenericArray | None, str]:
    """One CSV column as numpy (see `ColumnInfo` for the kinds)."""
    arr = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    t = arr.type
    if pa.types.is_null(t):
        return None, "placeholder"
    if pa.types.is_boolean(t):
        return arr.to_numpy(zero_copy_only=False).astype(bool), "bool"
    if pa.types.is_integer(t):
        if arr.null_count:
            return arr.cast(pa.float64()).to_numpy(zero_copy_only=False), "float64"
        return arr.to_numpy().astype(np.int64, copy=False), "int64"
    if pa.types.is_floating(t):
        return arr.to_numpy(zero_copy_only=False).astype(np.float64, copy=False), "float64"
    if not pa.types.is_string(t) and not pa.types.is_large_string(t):
        arr = arr.cast(pa.string())  # dates, times: keep their text
    # Text cells repeat (labels, frame ids, a robot at rest): unquote / parse each distinct text once.
    d = pc.dictionary_encode(arr)
    u, idx = d.dictionary, d.indices.to_numpy(zero_copy_only=False).astype(np.intp)
    if len(u) <= SMALL:  # a few distinct texts (labels, frame ids): cheaper in Python than ~10 kernel calls
        texts = u.to_pylist()
        if not all(t[:1] == "[" and t[-1:] == "]" for t in texts):
            values = np.empty(len(texts), dtype=object)
            values[:] = [t[1:-1] if len(t) >= 2 and t[0] == t[-1] and t[0] in "\"'" else t for t in texts]
            return values[idx], "str"
    elif not pc.all(pc.and_(pc.starts_with(u, "["), pc.ends_with(u, "]"))).as_py():
        return np.asarray(_unquote(u).to_numpy(zero_copy_only=False), dtype=object)[idx], "str"
    return _list_column(path, name, u, idx)


SMALL = 64  # a text column with at most this many distinct values is unquoted in Python, value by value
ABSOLUTE_NS = 10**17  # log times at or above this (1973 in ns since 1970) are absolute, not since the bag's start


def _log_ns(values: GenericArray) -> IntArray:
    """rosbagTimestamp as int ns, whichever way the script variant wrote it.

    Integers of 10^17 and more are ns since 1970 (the original script writes ``str(t)`` of a rospy.Time,
    the ns count) and are kept exactly; other numbers are seconds (relative to the bag's start in the
    variant the ciaa study used, or since 1970) and are scaled, rounded to the ns.
    """
    if values.dtype.kind in "iu" and values.size and int(values.max()) >= ABSOLUTE_NS:
        return values.astype(np.int64)
    return np.rint(values.astype(np.float64) * 1e9).astype(np.int64)


def log_clock(rec: Recording) -> str:
    """``relative`` (rosbagTimestamp counts from the bag's start) or ``absolute`` (since 1970) for a recording.

    ``mixed`` when its topics disagree (files from different exports); ``unknown`` with no messages.
    """
    kinds = {"absolute" if int(dt.log_ns.max()) >= ABSOLUTE_NS else "relative" for dt in rec.topics.values()
             if dt.count}
    return kinds.pop() if len(kinds) == 1 else "mixed" if kinds else "unknown"


def _bad_row_line(buf: bytes, text: str) -> int | None:
    needle = text.encode("utf-8", "replace")
    at = buf.find(needle)
    return None if at < 0 else buf.count(b"\n", 0, at) + 1


def read_topic(path: str | Path, topic: str | None = None) -> CsvTopic:
    """Parse one bag2csv topic file.

    Args:
        path: the ``_<topic>.csv`` file.
        topic: its topic name (default: from the file name, see `topic_name`).

    Returns:
        The topic: `DecodedTopic` with ``log_ns`` = rosbagTimestamp in int ns (relative to the bag's start),
        columns as numpy arrays under the CSV's names, empty placeholder columns dropped.

    Raises:
        LogFormatError: empty or non-CSV file, no rosbagTimestamp column, rows with the wrong number of
            cells, a non-numeric rosbagTimestamp, or list text of differing lengths.
    """
    path = Path(path)
    try:
        buf = path.read_bytes()
    except OSError as exc:
        raise LogFormatError(f"cannot read: {exc.strerror or exc}", path) from None
    names = _header(path, buf)
    bad: list[pacsv.InvalidRow] = []

    def on_bad(row: pacsv.InvalidRow) -> str:
        bad.append(row)
        return "skip"

    tmp = [f"c{i}" for i in range(len(names))]
    try:
        table = pacsv.read_csv(
            pa.py_buffer(buf),
            read_options=pacsv.ReadOptions(column_names=tmp, skip_rows=1, block_size=1 << 22),
            parse_options=pacsv.ParseOptions(invalid_row_handler=on_bad),
            convert_options=pacsv.ConvertOptions(
                null_values=[""], strings_can_be_null=False, quoted_strings_can_be_null=False
            ),
        )
    except (pa.ArrowInvalid, pa.ArrowTypeError, UnicodeDecodeError) as exc:
        raise LogFormatError(f"not a readable CSV ({str(exc).splitlines()[0][:160]})", path) from None
    if bad:
        row = bad[0]
        line = _bad_row_line(buf, row.text)
        where = f"line {line}" if line else "a row"
        raise LogFormatError(
            f"{where} has {row.actual_columns} cells, the header has {row.expected_columns}"
            f" ({len(bad)} such row{'s' if len(bad) > 1 else ''}; a message whose text spans several lines?)",
            path,
        )
    name = topic or topic_name(path.name)
    problems: list[str] = []
    ts = table.column(0)
    if table.num_rows and not (pa.types.is_floating(ts.type) or pa.types.is_integer(ts.type)):
        raise LogFormatError(f"{TIME_COLUMN} is not numeric (type {ts.type})", path)
    if ts.null_count:
        raise LogFormatError(f"{TIME_COLUMN} is empty in {ts.null_count} row(s)", path)
    log_ns = _log_ns(ts.to_numpy() if table.num_rows else np.zeros(0))
    converted: list[tuple[GenericArray | None, str]] = []
    if table.num_rows == 0:
        converted = [(None, "empty") for _ in names[1:]]
    else:
        converted = [_convert(path, n, table.column(i + 1)) for i, n in enumerate(names[1:])]
    placeholder = [kind in ("placeholder", "empty") for _, kind in converted]
    unique = _unique_names(names[1:], placeholder)
    cols: dict[str, GenericArray] = {}
    columns: list[ColumnInfo] = []
    for i, ((value, kind), csv_name, col_name) in enumerate(zip(converted, names[1:], unique, strict=True)):
        if value is None:
            columns.append(ColumnInfo(None, csv_name, kind))
            continue
        cols[col_name] = value
        columns.append(ColumnInfo(col_name, csv_name, kind))
        if table.column(i + 1).null_count:
            problems.append(f"{name}: column {col_name!r} has {table.column(i + 1).null_count} empty cell(s) (NaN)")
    if log_ns.size > 1 and np.any(np.diff(log_ns) < 0):
        order = np.argsort(log_ns, kind="stable")
        log_ns = log_ns[order]
        cols = {k: v[order] for k, v in cols.items()}
        problems.append(f"{name}: rows not in {TIME_COLUMN} order (sorted)")
    return CsvTopic(path, DecodedTopic(name, "", log_ns, dict(cols), None), columns, problems)


# ------------------------------------------------------------------------------------------- folders


def topic_files(path: Path) -> dict[str, Path]:
    """Topic name -> CSV file of a bag2csv folder (or of one CSV file).

    Raises:
        LogFormatError: no topic files, or two files that name the same topic.
    """
    if path.is_file():
        return {topic_name(path.name): path}
    files = csv_files(path)
    if not files:
        raise LogFormatError("directory holds no recording (no metadata.yaml, no bag2csv _<topic>.csv files)", path)
    out: dict[str, Path] = {}
    for f in files:
        t = topic_name(f.name)
        if t in out:
            raise LogFormatError(f"{out[t].name} and {f.name} both stand for topic {t}", path)
        out[t] = f
    return out


def read_folder(
    path: str | Path,
    topics: set[str] | None = None,
    skip: set[str] | None = None,
    select: Callable[[list[str]], set[str]] | None = None,
) -> tuple[dict[str, CsvTopic], list[str]]:
    """Parse the topic files of a folder that are wanted.

    Returns:
        (parsed topics by name, the names of every topic file in the folder). Unwanted files are not read.

    Raises:
        LogFormatError: see `topic_files` and `read_topic`; its path is the folder, its message starts
            with the file's name (``_robot_state.csv: line 7 has 16 cells, the header has 15``).
    """
    files = topic_files(Path(path))
    names = list(files)
    wanted = set(names) if topics is None else set(topics) & set(names)
    if select is not None:
        wanted &= set(select(names))
    if skip:
        wanted -= set(skip)
    path = Path(path)
    out = {}
    for t in names:
        if t not in wanted:
            continue
        try:
            out[t] = read_topic(files[t], t)
        except LogFormatError as exc:
            if path.is_file():
                raise
            # the recording is the folder: name it as the path, and the file in the message
            raise LogFormatError(f"{files[t].name}: {exc.message}", path) from None
    return out, names


def raw_topics(path: str | Path, topics: set[str] | None = None) -> tuple[list[RawTopic], list[str]]:
    """What `reader.open_recording` returns for a bag2csv folder: per topic its log times, no payloads.

    The CSV text is already decoded, so there is nothing to deserialize: ``encoding`` is ``bag2csv``,
    ``data`` empty. Use `decode` (`reader.decode_recording`) for the columns.
    """
    parsed, _ = read_folder(path, topics)
    raws = []
    for t, ct in parsed.items():
        n = ct.decoded.count
        z = np.zeros(n, np.int64)
        raws.append(RawTopic(t, "", ENCODING, "", "", ct.decoded.log_ns, b"", z, z))
    return raws, [p for ct in parsed.values() for p in ct.problems]


def topic_info(ct: CsvTopic) -> TopicInfo:
    """What `sa log info` reports of a topic file: no type (the CSV has none), counts, time span (log clock)."""
    dt = ct.decoded
    return TopicInfo(
        dt.topic,
        "",
        dt.count,
        None,
        int(dt.log_ns.min()) if dt.count else None,
        int(dt.log_ns.max()) if dt.count else None,
        ENCODING,
    )


def decode(
    path: str | Path,
    topics: set[str] | None = None,
    skip: set[str] | None = None,
    select: Callable[[list[str]], set[str]] | None = None,
) -> Recording:
    """A bag2csv folder (or one topic file) as a `Recording` (what `reader.decode_recording` returns for it).

    Unlike a bag, a topic file that is not wanted (`topics`, `skip`, `select`) is not read at all, so
    `infos` lists the topics that were parsed. Header-only files are in `infos` (count 0), not in `topics`.

    Raises:
        LogFormatError: a wanted topic file is unreadable (naming the file), or the folder holds none.
    """
    path = Path(path)
    parsed, _ = read_folder(path, topics, skip, select)
    problems = [p for ct in parsed.values() for p in ct.problems]
    decoded = {t: ct.decoded for t, ct in parsed.items() if ct.decoded.count}
    rec = Recording(path, FORMAT, decoded, [topic_info(ct) for ct in parsed.values()], problems)
    if log_clock(rec) == "mixed":
        rec.problems.append(
            f"{TIME_COLUMN} is relative (s since the bag's start) in some files and absolute in others: "
            "their times cannot be compared"
        )
    return rec


def header_stamps(dt: DecodedTopic) -> IntArray | None:
    """Absolute header stamps (int ns since 1970) of a bag2csv topic from its ``secs`` / ``nsecs`` columns.

    None when the topic has no such columns. These are on another clock than ``dt.log_ns`` (seconds
    since the bag's start); `bag_start_ns` estimates the offset between the two.
    """
    s, ns = dt.cols.get("secs"), dt.cols.get("nsecs")
    if s is None or ns is None or np.asarray(s).dtype.kind not in "iu" or np.asarray(ns).dtype.kind not in "iu":
        return None
    return np.asarray(s, np.int64) * 1_000_000_000 + np.asarray(ns, np.int64)


def bag_start_ns(rec: Recording) -> int | None:
    """The bag's absolute start time (ns since 1970), estimated from the header-stamped topics.

    On the relative clock: ``median(header stamp - rosbagTimestamp)`` over every row with a positive stamp.
    It equals the bag's start when messages are stamped as they are recorded; a publisher's latency makes it
    early by that much. None when no topic has header stamps. On the absolute clock: the first log time.
    """
    if log_clock(rec) == "absolute":
        return min(int(dt.log_ns.min()) for dt in rec.topics.values() if dt.count)
    diffs = []
    for dt in rec.topics.values():
        st = header_stamps(dt)
        if st is not None and st.size:
            ok = st > 0
            diffs.append(st[ok] - dt.log_ns[ok])
    if not diffs or not sum(d.size for d in diffs):
        return None
    return int(np.median(np.concatenate(diffs)))


class CsvMessage(dict[str, object]):
    """One row of a bag2csv topic as `read_messages` yields it: a dict of column values, also as attributes."""

    def __getattr__(self, key: str) -> object:
        try:
            return self[key]
        except KeyError:
            raise AttributeError(key) from None


def iter_messages(rec: Recording) -> Iterator[tuple[str, int, CsvMessage]]:
    """(topic, log_ns, row) for every row of every decoded topic, in log-time order (ties: topic order)."""
    names = sorted(rec.topics)
    if not names:
        return
    t_all = np.concatenate([rec.topics[n].log_ns for n in names])
    k_all = np.concatenate([np.full(rec.topics[n].count, k) for k, n in enumerate(names)])
    i_all = np.concatenate([np.arange(rec.topics[n].count) for n in names])
    order = np.lexsort((i_all, k_all, t_all))
    columns = {n: {c: (v.tolist() if isinstance(v, np.ndarray) else list(v)) for c, v in rec.topics[n].cols.items()}
               for n in names}
    for j in order.tolist():
        n = names[int(k_all[j])]
        i = int(i_all[j])
        yield n, int(t_all[j]), CsvMessage({c: vals[i] for c, vals in columns[n].items()})
