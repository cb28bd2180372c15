"""The public reading API: recordings -> `Trial` objects (through the decode cache)."""

from __future__ import annotations

import dataclasses
import functools
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TypedDict, Unpack

from sa_cli import __version__
from sa_cli.errors import ConfigError, SaError, SchemaError
from sa_cli.outputs import sha256_file
from sa_cli.parallel import ExecutorConfig, Progress, map_ordered, resolve
from sa_cli.replay.cache import StaleCacheWarning, StudyCache, cached_decode, study_context
from sa_cli.replay.reader import detect_format, expand_paths, open_recording
from sa_cli.replay.resample import ReplayConfig
from sa_cli.replay.rosbag_io import _ros2_metadata
from sa_cli.replay.topics import TopicMap, auto_map, build_trials, load_goals_file, load_topic_map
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
    path = Path(path_str)
    fmt = detect_format(path)
    try:
        if fmt == "rosbag1":
            from rosbags.rosbag1 import Reader

            with Reader(path) as reader:
                return tuple(dict.fromkeys(c.topic for c in reader.connections))
        if fmt == "rosbag2":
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


class LoadKeywords(TypedDict, total=False):
    """The fields of `LoadOptions` as keywords (the keyword form of `load_trials` / `load_many`)."""

    topic_map: str | Path | TopicMap
    rate: float | None
    cache_dir: str | Path | None
    use_cache: bool
    command_timeout: float
    goals: str | Path | None
    time_source: str


@dataclass(frozen=True)
class LoadOptions:
    """How recordings are read into trials: one value passed from the command line down to the reader.

    Validated once, when made (`ConfigError` for a bad rate, timeout, time source or topic map value).

    Attributes:
        topic_map: built-in map name (``sa``, ``kinova``, ...), TOML file, parsed `TopicMap`, or ``auto`` (the
            built-in map that fits the recording's topics, `resolve_map`).
        rate: analysis rate in Hz; None or 0 keeps the pose stream's own sample times.
        cache_dir: decode-cache root (default ``$SA_CACHE_DIR`` or ``~/.cache/sa``).
        use_cache: read/write the decode cache (and the study cache of `load_many`).
        command_timeout: commands older than this (s) count as zero.
        goals: goals file (TOML ``[[goal]]`` entries) overriding the map's goals.
        time_source: ``header`` stamps or ``log`` times.
    """

    topic_map: str | Path | TopicMap = AUTO
    rate: float | None = 10.0
    cache_dir: str | Path | None = None
    use_cache: bool = True
    command_timeout: float = 0.5
    goals: str | Path | None = None
    time_source: str = "header"

    def __post_init__(self) -> None:
        if not isinstance(self.topic_map, str | Path | TopicMap):
            raise ConfigError(f"topic_map must be a map name, a TOML file or a TopicMap, got {self.topic_map!r}")
        try:
            cfg = self.replay_config
        except (TypeError, ValueError):
            raise ConfigError(f"replay.rate must be a number of Hz, got {self.rate!r}") from None
        cfg.validate()

    @classmethod
    def of(cls, options: LoadOptions | None = None, **keywords: Unpack[LoadKeywords]) -> LoadOptions:
        """`options`, or the options of the keyword form (not both).

        Raises:
            TypeError: both `options` and keywords were given.
            ConfigError: bad values.
        """
        if options is None:
            return cls(**keywords)
        if keywords:
            raise TypeError(f"give LoadOptions or keywords, not both (got {', '.join(sorted(keywords))})")
        return options

    @property
    def replay_config(self) -> ReplayConfig:
        """The resampling settings (`ReplayConfig`) of these options."""
        return ReplayConfig(rate=float(self.rate or 0.0), command_timeout=self.command_timeout,
                            time_source=self.time_source)

    def replace(self, **changes: Unpack[LoadKeywords]) -> LoadOptions:
        """A copy with `changes` (validated again)."""
        return dataclasses.replace(self, **changes)

    def topic_map_for(self, path: str | Path) -> TopicMap:
        """The parsed topic map a recording is read with (``auto`` resolved), goals file applied.

        Raises:
            SchemaError: ``auto`` and no built-in map fits.
            ConfigError: bad map.
        """
        return load_topic_map(resolve_map(path, self.topic_map)).with_goals(self.goals)


def load_trials(path: str | Path, options: LoadOptions | None = None, **keywords: Unpack[LoadKeywords]) -> list[Trial]:
    """Read one recording into its trials, resampled to the options' rate.

    Args:
        path: MCAP file, ROS1 bag or ROS2 bag directory.
        options: how to read it (`LoadOptions`); or its fields as keywords (``topic_map="sa", rate=10.0``).

    Returns:
        The trials, in time order.

    Raises:
        LogFormatError: unreadable recording.
        SchemaError: a required topic is missing or inconsistent.
        ConfigError: bad map or options.
    """
    opts = LoadOptions.of(options, **keywords)
    tm = opts.topic_map_for(path)
    rec = cached_decode(
        path, _topics_for(tm, path), tm.digest, opts.cache_dir, opts.use_cache, skip=SKIP_TOPICS,
        select=tm.topics_needed,
    )
    return build_trials(rec, tm, opts.replay_config)


def _topics_for(tm: TopicMap, path: str | Path) -> set[str] | None:
    """Topics a map needs; None when they depend on the recording (a {robot} prefix)."""
    if tm.robot == "auto":
        return None
    return tm.topics_needed([])


#: What one recording's read gives: (trials, error message or None, [(warning category, message)], its topic
#: names when the map was detected from them).
LoadResult = tuple[list[Trial], str | None, list[tuple[type[Warning], str]], tuple[str, ...] | None]


def _load_one(args: tuple[Path, LoadOptions]) -> LoadResult:
    """Worker: one recording -> its `LoadResult`."""
    path, opts = args
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        error: str | None
        try:
            trials, error = load_trials(path, options=opts), None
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
    tm = opts.topic_map
    if error is None and isinstance(tm, str) and tm == AUTO and path.is_file():
        try:
            topics = tuple(recording_topics(path))  # just read (cached): kept in the study cache
        except SaError:
            topics = None
    return trials, error, [(w.category, str(w.message)) for w in caught], topics


def load_many(
    paths: Sequence[str | Path] | str | Path,
    options: LoadOptions | None = None,
    *,
    on_progress: Progress | None = None,
    on_warning: Callable[[str], object] | None = None,
    workers: int = 1,
    executor: ExecutorConfig | None = None,
    hashes: dict[Path, str] | None = None,
    **keywords: Unpack[LoadKeywords],
) -> tuple[list[Trial], list[tuple[str, str]]]:
    """Read many recordings, keeping going past bad ones.

    Args:
        paths: files and/or directories (expanded with `expand_paths`).
        options: how to read them (`LoadOptions`); or its fields as keywords, as for `load_trials`.
        on_progress: called with 1 after each recording.
        on_warning: called with each warning message (default: re-issued as Python warnings).
        workers: processes reading recordings in parallel (results identical, in input order).
        executor: where to read them instead (`sa_cli.parallel`; e.g. a dask cluster), overriding `workers`.
        hashes: filled with the SHA-256 of each recording file hashed for the study cache (so a caller
            writing a manifest need not read them again).

    Returns:
        (trials, failures): failures are (path, one-line message) for recordings that could not be read.
    """
    opts = LoadOptions.of(options, **keywords)
    if opts.goals is not None:
        load_goals_file(opts.goals)  # a bad goals file is its own error, not every recording's
    files = expand_paths(paths if isinstance(paths, str | Path) else list(paths))
    study = _study_cache(opts)
    results: list[LoadResult | None] = [None] * len(files)
    file_hashes: list[str | None] = [None] * len(files)
    if study is not None:  # one dataset for the whole batch: look every recording up by its hash
        for i, path in enumerate(files):
            if path.is_file():
                digest = file_hashes[i] = sha256_file(path)
                if hashes is not None:
                    hashes[path] = digest
                hit = study.get(digest, path)
                if hit is not None:
                    topics = None if hit[2] is None else tuple(hit[2])
                    results[i] = (hit[0], None, [(_category(c), m) for c, m in hit[1]], topics)
                    _remember_topics(path, hit[2])
                    if on_progress is not None:
                        on_progress(1)
    todo = [i for i, r in enumerate(results) if r is None]
    # the study dataset replaces the per-recording decode cache for what it holds
    job_opts = opts.replace(use_cache=False) if study is not None else opts
    jobs = [(files[i], job_opts) for i in todo]
    ex = resolve(workers, executor)
    if ex.parallel and len(jobs) > 1:
        for i, result in zip(todo, map_ordered(_load_one, jobs, ex, on_done=on_progress), strict=True):
            results[i] = result
    else:
        for i, job in zip(todo, jobs, strict=True):
            results[i] = _load_one(job)
            if on_progress is not None:
                on_progress(1)
    done = [r for r in results if r is not None]
    assert len(done) == len(files)
    if study is not None:
        new = []
        for i in todo:
            got, error, caught, topics = done[i]
            _remember_topics(files[i], topics)
            key = file_hashes[i]
            if key is not None and error is None:
                new.append((key, files[i], got, [(_category_name(c), m) for c, m in caught], topics))
        try:
            study.put(new)
        except OSError as exc:
            warnings.warn(f"cannot write the study cache at {study.dir}: {exc}", StaleCacheWarning, stacklevel=2)
    trials: list[Trial] = []
    failures: list[tuple[str, str]] = []
    for path, result in zip(files, done, strict=True):
        _collect(path, result, trials, failures, on_warning)
    return unique_trial_ids(trials), failures


def _study_cache(opts: LoadOptions) -> StudyCache | None:
    """The study-level dataset for reading with these options (None: caching off, or not keyable)."""
    if not opts.use_cache:
        return None
    tm = opts.topic_map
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
    goals = opts.goals
    parts: dict[str, object] = {
        "map": map_key, "goals": sha256_file(goals) if goals is not None and Path(goals).is_file() else goals,
        "rate": opts.rate, "command_timeout": opts.command_timeout, "time_source": opts.time_source,
        "version": __version__,
    }  # fmt: skip
    try:
        return StudyCache(opts.cache_dir, study_context(parts))
    except OSError:
        return None


def _category_name(category: type[Warning]) -> str:
    return f"{category.__module__}:{category.__qualname__}"


def _category(name: str) -> type[Warning]:
    import importlib

    module, _, qual = name.partition(":")
    try:
        obj: object = importlib.import_module(module)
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
    result: LoadResult,
    trials: list[Trial],
    failures: list[tuple[str, str]],
    on_warning: Callable[[str], object] | None,
) -> None:
    got, error, caught, _ = result
    trials.extend(got)
    if error is not None:
        failures.append((str(path), error))
    for category, message in caught:
        if on_warning is not None:
            on_warning(message)
        else:
            warnings.warn(message, category, stacklevel=4)
