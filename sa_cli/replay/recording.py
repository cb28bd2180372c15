"""The data a decoded recording is made of: its topics as column tables, what is known of each, the whole.

A leaf of the reading stack: the readers (`reader`, `bag2csv`, `harmonic`), the decode cache and
`topics.build_trials` all speak these types, and none of them needs another to define them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sa_cli.data import IntArray

if TYPE_CHECKING:
    from sa_cli.replay.codec import ColumnTable


@dataclass
class DecodedTopic:
    """One topic decoded into columns (see `codec`), with its log times and counts."""

    topic: str
    msgtype: str
    log_ns: IntArray
    cols: ColumnTable
    declared: int | None = None

    @property
    def count(self) -> int:
        return int(self.log_ns.shape[0])

    def stamps(self, time_source: str = "header") -> IntArray:
        """Header stamps (ns) when the type has a header with non-zero stamps, else the log times."""
        sec, nsec = self.cols.get("header.stamp.sec"), self.cols.get("header.stamp.nanosec")
        if time_source == "header" and sec is not None and nsec is not None:
            st = np.asarray(sec, np.int64) * 1_000_000_000 + np.asarray(nsec, np.int64)
            if st.size and np.all(st > 0):
                return st
        return self.log_ns


@dataclass
class TopicInfo:
    """What `sa log info` reports per topic."""

    topic: str
    msgtype: str
    count: int
    declared: int | None
    first_ns: int | None
    last_ns: int | None
    encoding: str = ""

    @property
    def rate_hz(self) -> float | None:
        if self.count < 2 or self.first_ns is None or self.last_ns is None or self.last_ns <= self.first_ns:
            return None
        return (self.count - 1) / ((self.last_ns - self.first_ns) / 1e9)


@dataclass
class Recording:
    """A decoded recording: topics by name, problems found, container format."""

    path: Path
    fmt: str
    topics: dict[str, DecodedTopic]
    infos: list[TopicInfo]
    problems: list[str] = field(default_factory=list)
