"""Trial windows of a session: from start / end marker messages, one per recording, or from a table.

Pure functions on arrays (log times in ns and the marker values); the topics come from
:func:`sa_cli.replay.reader.decode_recording` through :mod:`sa_cli.pipelines.study`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Window:
    """One trial: its order in the session (1-based), start and end log times (ns), configuration id."""

    trial: int
    start_ns: int
    end_ns: int
    trial_id: str = ""

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9


class SegmentError(ValueError):
    """The markers of a session do not pair (the message says where); the session is skipped."""


def _text(v: object) -> str:
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    return str(v).strip()


def pair_markers(log_ns: np.ndarray, values: Sequence[object], start: str, end: str,
                 restart: str = "") -> tuple[list[tuple[int, int]], int]:
    """Pair start / end markers into trial windows.

    A ``restart`` after a ``start`` discards that start (the trial is begun again, the authors'
    protocol in the ciaa study); other values are ignored.

    Args:
        log_ns: marker log times (ns).
        values: marker values, same length.
        start, end, restart: the marker values.

    Returns:
        ([(start_ns, end_ns), ...] in time order, number of discarded starts).

    Raises:
        SegmentError: a start while another is open, an end without a start, or a start never ended.
    """
    order = np.argsort(np.asarray(log_ns), kind="stable")
    out: list[tuple[int, int]] = []
    open_ns: int | None = None
    discarded = 0
    for i in order:
        v, t = _text(values[i]), int(log_ns[i])
        if v == start:
            if open_ns is not None:
                raise SegmentError(f"start at {t / 1e9:.3f} s while the start at {open_ns / 1e9:.3f} s is not ended")
            open_ns = t
        elif restart and v == restart:
            if open_ns is not None:
                discarded += 1
            open_ns = None
        elif v == end:
            if open_ns is None:
                raise SegmentError(f"end at {t / 1e9:.3f} s without a start")
            out.append((open_ns, t))
            open_ns = None
    if open_ns is not None:
        raise SegmentError(f"start at {open_ns / 1e9:.3f} s is never ended")
    return out, discarded


def assign_ids(windows: list[tuple[int, int]], id_ns: np.ndarray | None, ids: Sequence[object] | None,
               match: str = "order") -> list[str]:
    """The configuration id of each window.

    Args:
        windows: (start_ns, end_ns) in time order.
        id_ns, ids: log times and values of the id topic (None: no ids, all "").
        match: ``order`` (the i-th id for the i-th trial; the counts must agree) or ``before_start`` (the
            last id published at or before the trial's start).

    Returns:
        One id string per window ("" where none applies).

    Raises:
        SegmentError: ``order`` with a different number of ids than trials.
    """
    if ids is None or id_ns is None:
        return [""] * len(windows)
    texts = [id_text(v) for v in ids]
    if match == "order":
        if len(texts) != len(windows):
            raise SegmentError(f"{len(texts)} trial id(s) for {len(windows)} trial(s) (trials.id_match = \"order\" "
                               "takes the i-th id for the i-th trial)")
        return texts
    order = np.argsort(id_ns, kind="stable")
    t_sorted = np.asarray(id_ns)[order]
    out = []
    for start, _ in windows:
        k = int(np.searchsorted(t_sorted, start, side="right")) - 1
        out.append(texts[order[k]] if k >= 0 else "")
    return out


def id_text(v: object) -> str:
    """A configuration id as text: integral floats without ``.0`` (ids written as 34 or 34.0 match "34")."""
    if isinstance(v, (float, np.floating)) and np.isfinite(v) and float(v).is_integer():
        return str(int(v))
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    return _text(v)


def recording_window(times: Sequence[np.ndarray]) -> tuple[int, int]:
    """The whole recording as one trial: from its first to its last message (over the given topics)."""
    firsts = [int(t.min()) for t in times if len(t)]
    lasts = [int(t.max()) for t in times if len(t)]
    if not firsts:
        raise SegmentError("the recording holds no messages")
    return min(firsts), max(lasts)
