"""Reading, writing and resampling recordings into canonical `Trial` objects (DESIGN §2).

Public API (used by every other stage):
    LoadOptions(topic_map="auto", rate=10.0, cache_dir=None, use_cache=True, command_timeout=0.5, goals=None,
                time_source="header")  (frozen, validated when made)
    load_trials(path, options) -> list[Trial]    (or the options' fields as keywords: topic_map="sa", ...)
        (topic_map "auto": the built-in map that fits the recording's topics, `resolve_map`)
    load_many(paths, options) -> (trials, failures)
    expand_paths(paths) -> list[Path]
    write_trials(path, trials, *, fmt="mcap"|"rosbag1"|"rosbag2", storage="mcap"|"sqlite3", force=False)
    read_messages(path, topics=None) -> context manager yielding Message(topic, msgtype, log_time_ns, msg)
    TransformBuffer.from_recording(path).lookup(target, source, stamp_ns) -> target_from_source (4, 4)
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sa_cli.replay.load import LoadOptions, load_many, load_trials
    from sa_cli.replay.reader import Message, expand_paths, read_messages
    from sa_cli.replay.resample import ReplayConfig
    from sa_cli.replay.tf import TransformBuffer, TransformError
    from sa_cli.replay.topics import TopicMap, load_topic_map
    from sa_cli.replay.trial import GoalChange, HumanPrediction, Trial, TrialEvent, TrialInfo
    from sa_cli.replay.writer import write_trials

# Where each public name lives: imported on first use (module `__getattr__`, PEP 562), so that importing
# `sa_cli.replay.trial` (or the plain `Trial`) does not import the reader/writer stack
# (pandas, pyarrow, mcap, rosbags).
_LAZY = {
    "LoadOptions": "load",
    "load_many": "load",
    "load_trials": "load",
    "Message": "reader",
    "expand_paths": "reader",
    "read_messages": "reader",
    "ReplayConfig": "resample",
    "TransformBuffer": "tf",
    "TransformError": "tf",
    "TopicMap": "topics",
    "load_topic_map": "topics",
    "GoalChange": "trial",
    "HumanPrediction": "trial",
    "Trial": "trial",
    "TrialEvent": "trial",
    "TrialInfo": "trial",
    "write_trials": "writer",
}

__all__ = [
    "GoalChange",
    "HumanPrediction",
    "LoadOptions",
    "Message",
    "ReplayConfig",
    "TopicMap",
    "TransformBuffer",
    "TransformError",
    "Trial",
    "TrialEvent",
    "TrialInfo",
    "expand_paths",
    "load_many",
    "load_topic_map",
    "load_trials",
    "read_messages",
    "write_trials",
]


def __getattr__(name: str) -> object:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
