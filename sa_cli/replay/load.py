"""The public reading API: recordings -> `Trial` objects (through the decode cache)."""

from __future__ import annotations

import functools
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from sa_cli import __version__
from sa_cli.errors import SaError, SchemaError
from sa_cli.outputs import sha256_file
from sa_cli.parallel import ExecutorConfig, map_ordered, resolve
from sa_cli.replay.cache import StaleCacheWarning, StudyCache, cached_decode, study_context
from sa_cli.replay.reader import expand_paths
from sa_cli.replay.resample import ReplayConfig
from sa_cli.replay.topics import TopicMap, build_trials, load_topic_map
from sa_cli.replay.trial import Trial

SKIP_TOPICS = {"/sa/cloud"}  # point clouds are read by perception through read_messages
AUTO = "auto"


def recording_topics(path: str | Path) -> list[str]:
    """The topic names of a recording, from its index or metadata where it has one (no message is read).

    Raises:
        LogFormatError: unreadable recording.
    """
    path = Path(path)
    stat = path.stat() if path.exists() else None
    key = (str(path), stat.st_mtime_ns if stat else 0, stat.st_size if stat else 0)
    known = _TOPICS_SEEN.get(key)
    return list(known if known is not None else _recording_topics(*key))


#: Topic names of recordings read through the study cache, by (path, mtime, size): `resolve_map` of a
#: recording the cache holds (the run manifest's `topic_maps`) then opens nothing.
_TOPICS_SEEN: dict[tuple[str, int, int], tuple[str, ...]] = {}


def _remember_topics(path: Path, topics: Sequence[str] | None) -> None:
    if topics is None:
        return
    try:
        stat = path.stat()
    except OSError:
        return
    _TOPICS_SEEN[(str(path), stat.st_mtime_ns, stat.st_size)] = tuple(topics)


@functools.lru_cache(maxsize=256)
def _recording_topics(path_str: str, _mtime_ns: int, _size: int) -> tuple[str, ...]:
    from sa_cli.replay.reader import detect_format, open_recording

    path = Path(path_str)
    fmt = detect_format(path)
    try:
        if fmt == "rosbag1":
            from rosbags.rosbag1 import Reader

            with Reader(path) as reader:
                return tuple(dict.fromkeys(c.topic for c in reader.connections))
        if fmt == "rosbag2":
            from sa_cli.replay.rosbag_io import _ros2_metadata

            names = tuple(_ros2_metadata(path if path.is_dir() else path.parent)["topics"])
            if names:
                return names
        if fmt == "mcap":
            from mcap.reader import make_reader

            with open(path, "rb") as fh:
                summary = make_reader(fh).get_summary()
            if summary is not None and summary.channels:
                return tuple(dict.fromkeys(c.topic for c in summary.channels.values()))
    except Exception:  # noqa: BLE001 - a damaged index: the full read below names the problem or recovers
        pass
    return tuple(dict.fromkeys(rt.topic for rt in open_recording(path)[1]))


def resolve_map(path: str | Path, topic_map: str | Path | TopicMap = AUTO) -> str | Path | TopicMap:
    """`topic_map`, or for ``auto`` the built-in map that fits the recording's topics (``sa``, ``kinova``).

    Raises:
        SchemaError: ``auto`` and no built-in map fits (the message lists the recording's topics).
        LogFormatError: ``auto`` and the recording cannot be read.
    """
    if not (isinstance(topic_map, str) and topic_map == AUTO):
        return topic_map
    from sa_cli.replay.logtools import auto_map

    names = recording_topics(path)
    name = auto_map(names)
    if name is None:
        shown = ", ".join(names[:8]) + (f", ... ({len(names)} topics)" if len(names) > 8 else "")
        raise SchemaError(
            f"no built-in topic map fits its topics ({shown or 'none'}); give --map sa|kinova|harmonic|FILE.toml "
            "(docs/log-format.md)", path,
        )
    return name


def maps_used(paths: Sequence[str | Path], topic_map: str | Path | TopicMap = AUTO) -> dict[str, str]:
    """The topic map each recording is read with (``auto`` resolved), for run manifests; unreadable ones left out."""
    out: dict[str, str] = {}
    for p in paths:
        try:
            tm = resolve_map(p, topic_map)
        except SaError:
            continue
        out[str(p)] = tm.name if isinstance(tm, TopicMap) else str(tm)
    return out


def load_trials(
    path: str | Path,
    *,
    topic_map: str | Path | TopicMap = AUTO,
    rate: float | None = 10.0,
    cache_dir: str | Path | None = None,
    use_cache: bool = True,
    command_timeout: float = 0.5,
    goals: str | Path | None = None,
    time_source: str = "header",
) -> list[Trial]:
    """Read one recording into its trials, resampled to `rate` Hz.

    Args:
        path: MCAP file, ROS1 bag or ROS2 bag directory.
        topic_map: built-in map name (``sa``, ``kinova``), TOML file, or ``auto`` (the built-in map that fits
            the recording's topics, `resolve_map`).
        rate: analysis rate in Hz; None or 0 keeps the pose stream's own sample times.
        cache_dir: decode-cache root (default ``$SA_CACHE_DIR`` or ``~/.cache/sa``).
        use_cache: read/write the decode cache.
        command_timeout: commands older than this (s) count as zero.
        goals: goals file (TOML ``[[goal]]`` entries) overriding the map's goals.
        time_source: ``header`` stamps or ``log`` times.

    Returns:
        The trials, in time order.

    Raises:
        LogFormatError: unreadable recording.
        SchemaError: a required topic is missing or inconsistent.
        ConfigError: bad map or options.
    """
    cfg = ReplayConfig(rate=float(rate or 0.0), command_timeout=command_timeout, time_source=time_source)
    cfg.validate()
    tm = load_topic_map(resolve_map(path, topic_map)).with_goals(goals)
    rec = cached_decode(
        path, _topics_for(tm, path), tm.digest, cache_dir, use_cache, skip=SKIP_TOPICS, select=tm.topics_needed
    )
    return build_trials(rec, tm, cfg)


def _topics_for(tm: TopicMap, path: str | Path) -> set[str] | None:
    """Topics a map needs; None when they depend on the recording (a {robot} prefix)."""
    if tm.robot == "auto":
        return None
    return tm.topics_needed([])


def _load_one(
    args: tuple[Path, dict[str, Any]],
) -> tuple[list[Trial], str | None, list[tuple[Any, str]], tuple[str, ...] | None]:
    """Worker: one recording -> (trials, error message or None, [(warning category, message)], its topic names
    when the map was detected from them)."""
    path, kwargs = args
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            trials, error = load_trials(path, **kwargs), None
        except SaError as exc:
            # the message names another file when that file is the problem (a goals file, a topic map)
            other = exc.path is not None and Path(exc.path).resolve() != Path(path).resolve()
            trials, error = [], str(exc) if other else exc.message
        except (MemoryError, RecursionError, OverflowError, ArithmeticError, LookupError, ValueError, TypeError,
                AssertionError, EOFError, OSError, UnicodeError, AttributeError) as exc:
            # a damaged recording can make a reader or decoder fail in ways no check foresaw: it is this
            # file's problem, and the batch goes on (the message names the exception for a bug report)
            text = str(exc).splitlines()[0] if str(exc) else ""
            trials, error = [], f"unreadable ({type(exc).__name__}{': ' + text if text else ''})"
    topics = None
    tm = kwargs.get("topic_map", AUTO)
    if error is None and isinstance(tm, str) and tm == AUTO and path.is_file():
        try:
            topics = tuple(recording_topics(path))  # just read (cached): kept in the study cache
        except SaError:
            topics = None
    return trials, error, [(w.category, str(w.message)) for w in caught], topics


def load_many(
    paths: Sequence[str | Path] | str | Path,
    *,
    on_progress: Callable[[int], object] | None = None,
    on_warning: Callable[[str], object] | None = None,
    workers: int = 1,
    executor: ExecutorConfig | None = None,
    **kwargs: Any,
) -> tuple[list[Trial], list[tuple[str, str]]]:
    """Read many recordings, keeping going past bad ones.

    Args:
        paths: files and/or directories (expanded with `expand_paths`).
        on_progress: called with 1 after each recording.
        on_warning: called with each warning message (default: re-issued as Python warnings).
        workers: processes reading recordings in parallel (results identical, in input order).
        executor: where to read them instead (`sa_cli.parallel`; e.g. a dask cluster), overriding `workers`.
        **kwargs: as for `load_trials`.

    Returns:
        (trials, failures): failures are (path, one-line message) for recordings that could not be read.
    """
    if kwargs.get("goals") is not None:
        from sa_cli.replay.topics import load_goals_file

        load_goals_file(kwargs["goals"])  # a bad goals file is its own error, not every recording's
    files = expand_paths(paths)  # type: ignore[arg-type]
    study = _study_cache(kwargs)
    results: list[Any] = [None] * len(files)
    hashes: list[str | None] = [None] * len(files)
    if study is not None:  # one dataset for the whole batch: look every recording up by its hash
        for i, path in enumerate(files):
            if path.is_file():
                hashes[i] = sha256_file(path)
                hit = study.get(hashes[i], path)  # type: ignore[arg-type]
                if hit is not None:
                    results[i] = (hit[0], None, [(_category(c), m) for c, m in hit[1]], hit[2])
                    _remember_topics(path, hit[2])
                    if on_progress is not None:
                        on_progress(1)
    todo = [i for i, r in enumerate(results) if r is None]
    # the study dataset replaces the per-recording decode cache for what it holds
    jobs = [(files[i], dict(kwargs, use_cache=False) if study is not None else dict(kwargs)) for i in todo]
    ex = resolve(workers, executor)
    trials: list[Trial] = []
    failures: list[tuple[str, str]] = []
    if ex.parallel and len(jobs) > 1:
        for i, result in zip(todo, map_ordered(_load_one, jobs, ex, on_done=on_progress), strict=True):
            results[i] = result
    else:
        for i, job in zip(todo, jobs, strict=True):
            results[i] = _load_one(job)
            if on_progress is not None:
                on_progress(1)
    if study is not None:
        new = [(hashes[i], files[i], results[i][0], [(_category_name(c), m) for c, m in results[i][2]],
                results[i][3]) for i in todo if hashes[i] is not None and results[i][1] is None]
        for i in todo:
            _remember_topics(files[i], results[i][3])
        try:
            study.put(new)  # type: ignore[arg-type]
        except OSError as exc:
            warnings.warn(f"cannot write the study cache at {study.dir}: {exc}", StaleCacheWarning, stacklevel=2)
    for path, result in zip(files, results, strict=True):
        _collect(path, result, trials, failures, on_warning, None)
    return unique_trial_ids(trials), failures


def _study_cache(kwargs: dict[str, Any]) -> StudyCache | None:
    """The study-level dataset for reading with these options (None: caching off, or not keyable)."""
    if not kwargs.get("use_cache", True):
        return None
    tm = kwargs.get("topic_map", AUTO)
    if isinstance(tm, TopicMap):
        map_key = tm.text
    elif isinstance(tm, Path) or str(tm).endswith(".toml"):
        try:
            map_key = Path(tm).read_text()
        except (OSError, UnicodeError):
            return None
    else:
        map_key = str(tm)
    if "file:" in map_key:
        return None  # a map reading goals from another file: keyed per recording instead
    goals = kwargs.get("goals")
    parts = {
        "map": map_key, "goals": sha256_file(goals) if goals is not None and Path(goals).is_file() else goals,
        "rate": kwargs.get("rate", 10.0), "command_timeout": kwargs.get("command_timeout", 0.5),
        "time_source": kwargs.get("time_source", "header"), "version": __version__,
    }  # fmt: skip
    try:
        return StudyCache(kwargs.get("cache_dir"), study_context(parts))
    except OSError:
        return None


def _category_name(category: type[Warning]) -> str:
    return f"{category.__module__}:{category.__qualname__}"


def _category(name: str) -> type[Warning]:
    import importlib

    module, _, qual = name.partition(":")
    try:
        obj: Any = importlib.import_module(module)
        for part in qual.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError):
        return UserWarning
    return obj if isinstance(obj, type) and issubclass(obj, Warning) else UserWarning


def unique_trial_ids(trials: Sequence[Trial]) -> list[Trial]:
    """Make `trial_id` unique within a batch (two recordings can carry the same `/sa/trial` id).

    The first trial keeps its id; a repeat gets its recording's file stem prefixed (``stem:id``), then a
    ``#n`` counter if that still repeats.
    """
    seen: set[str] = set()
    out: list[Trial] = []
    for trial in trials:
        tid = trial.trial_id
        if tid in seen:
            base = tid = f"{Path(trial.source).stem}:{trial.trial_id}"
            n = 1
            while tid in seen:
                tid, n = f"{base}#{n}", n + 1
        seen.add(tid)
        out.append(trial if tid == trial.trial_id else trial.with_(trial_id=tid))
    return out


def _collect(
    path: Path,
    result: tuple[Any, ...],
    trials: list[Trial],
    failures: list[tuple[str, str]],
    on_warning: Callable[[str], object] | None,
    on_progress: Callable[[int], object] | None,
) -> None:
    got, error, caught = result[:3]
    trials.extend(got)
    if error is not None:
        failures.append((str(path), error))
    for category, message in caught:
        if on_warning is not None:
            on_warning(message)
        else:
            warnings.warn(message, category, stacklevel=4)
    if on_progress is not None:
        on_progress(1)
