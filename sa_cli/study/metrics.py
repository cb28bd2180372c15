"""The composable metric kinds of a study file, evaluated on the decoded topics of one session.

Kinds (docs/studies.md): ``duration`` (end − start), ``count`` (messages in the trial whose field equals
a value), ``final`` (a field's value on the trial's last message), ``distance`` (Manhattan or Euclidean,
of a position at the trial's end to a configuration field), ``predicate`` (conditions on other
metrics, 1/0) and the modifier ``only_if`` (NaN unless a predicate holds). A message belongs to a
trial when start ≤ log time ≤ end.
"""

from __future__ import annotations

import json
import operator
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np
import pandas as pd

from sa_cli.study.segment import Window
from sa_cli.study.spec import (
    CountMetric,
    DistanceMetric,
    DurationMetric,
    FinalMetric,
    Metric,
    PredicateMetric,
    evaluation_order,
)

_OPS = {"<": operator.lt, "<=": operator.le, ">": operator.gt, ">=": operator.ge, "==": operator.eq,
        "!=": operator.ne}


class TopicLike(Protocol):
    """What a metric reads of a topic: log times (ns) and named columns (a `DecodedTopic`)."""

    log_ns: np.ndarray
    cols: dict[str, Any]


class MetricError(ValueError):
    """A session lacks what a metric needs (a topic or field); the message names the metric."""


def matches(col: Any, value: bool | float | str) -> np.ndarray:
    """Element-wise ``col == value`` across the ways recorders write values (bool, "True", 1.0, '"user"')."""
    arr = np.asarray(col)
    if isinstance(value, bool):
        if arr.dtype == bool:
            return arr == value
        text = pd.Series(arr).astype(str).str.strip().str.lower()
        return text.isin(["true", "1", "1.0"] if value else ["false", "0", "0.0"]).to_numpy()
    if isinstance(value, (int, float)):
        if arr.dtype.kind in "iufb":
            return arr.astype(float) == float(value)
        return (pd.to_numeric(pd.Series(arr), errors="coerce") == float(value)).to_numpy()
    if arr.dtype.kind in "iuf":
        return arr.astype(str) == str(value)
    return (pd.Series(arr).astype(str).str.strip() == str(value)).to_numpy()


def _topic(name: str, topics: Mapping[str, TopicLike], metric: str) -> TopicLike:
    if name not in topics:
        raise MetricError(f"metric {metric!r} needs topic {name!r}, which the recording does not hold "
                          f"(topics: {', '.join(sorted(topics)) or 'none'})")
    return topics[name]


def _field(t: TopicLike, name: str, topic: str, metric: str) -> np.ndarray:
    if name not in t.cols:
        raise MetricError(f"metric {metric!r} needs field {name!r} of {topic!r}, which has: "
                          f"{', '.join(sorted(t.cols))}")
    return np.asarray(t.cols[name])


def _last_index(log_ns: np.ndarray, w: Window) -> int | None:
    """Index of the last message with start ≤ t ≤ end (log times need not be sorted)."""
    inside = np.flatnonzero((log_ns >= w.start_ns) & (log_ns <= w.end_ns))
    if inside.size == 0:
        return None
    latest = log_ns[inside][::-1]
    return int(inside[inside.size - 1 - int(np.argmax(latest))])  # the latest; the last written of equal times


def _config_value(config: Mapping[str, Any] | None, key: str, metric: str, trial_id: str) -> np.ndarray:
    if config is None:
        raise MetricError(f"metric {metric!r} needs the configuration of trial id {trial_id!r}, which has none")
    if key not in config:
        raise MetricError(f"metric {metric!r} needs configuration field {key!r}, which the configuration "
                          f"table does not have (fields: {', '.join(sorted(config))})")
    value = config[key]
    if isinstance(value, str):  # a CSV cell: a number or list text "[7.5, 15.0]"
        try:
            value = json.loads(value)
        except ValueError:
            pass
    try:
        return np.asarray(value, dtype=float).ravel()
    except (TypeError, ValueError):
        raise MetricError(f"metric {metric!r}: configuration field {key!r} of trial id {trial_id!r} is not a number "
                          f"or a list of numbers ({value!r})") from None


def evaluate(metrics: Mapping[str, Metric], topics: Mapping[str, TopicLike], windows: Sequence[Window],
             configs: Mapping[str, Mapping[str, Any]] | None = None) -> tuple[list[dict[str, float]], list[str]]:
    """Every metric of every trial window of one session.

    Args:
        metrics: the study's metrics (in file order).
        topics: the session's decoded topics by name.
        windows: the trial windows.
        configs: configuration rows keyed by trial id (None: no table).

    Returns:
        (one dict of metric values per kept window (plus ``"_window"``: the Window), problems of trials
        that were skipped — a configuration id missing from the table).

    Raises:
        MetricError: the session lacks a topic or field a metric needs (the session is skipped).
    """
    order = evaluation_order(metrics)
    rows: list[dict[str, Any]] = []
    problems: list[str] = []
    cache: dict[str, tuple[np.ndarray, np.ndarray | None]] = {}
    for w in windows:
        cfg = None
        if configs is not None:
            cfg = configs.get(w.trial_id)
            if cfg is None:
                problems.append(f"trial {w.trial} (id {w.trial_id or '—'}): configuration id not in the "
                                "configuration table; trial skipped")
                continue
        values: dict[str, Any] = {}
        for name in order:
            values[name] = _one(name, metrics[name], topics, w, cfg, values, configs is not None, cache)
        for name in order:
            m = metrics[name]
            if m.only_if and not values[m.only_if] == 1.0:
                values[name] = float("nan")
        rows.append({"_window": w, **{n: values[n] for n in metrics}})
    return rows, problems


def _one(name: str, m: Metric, topics: Mapping[str, TopicLike], w: Window, cfg: Mapping[str, Any] | None,
         values: Mapping[str, Any], has_table: bool, cache: dict) -> float:
    if isinstance(m, DurationMetric):
        return w.duration_s
    if isinstance(m, PredicateMetric):
        used = [values[c.metric] for c in (*m.all, *m.any)]
        if any(not np.isfinite(v) for v in used):
            return float("nan")
        ok_all = all(_OPS[c.op](values[c.metric], c.value) for c in m.all)
        ok_any = any(_OPS[c.op](values[c.metric], c.value) for c in m.any) if m.any else True
        return 1.0 if ok_all and ok_any else 0.0
    if m.topic not in topics and m.if_missing != "error":
        return 0.0 if m.if_missing == "zero" else float("nan")
    t = _topic(m.topic, topics, name)
    log_ns = np.asarray(t.log_ns)
    if isinstance(m, CountMetric):
        inside = (log_ns >= w.start_ns) & (log_ns <= w.end_ns)
        if m.field:
            key = f"{name}:match"
            if key not in cache:
                cache[key] = (matches(_field(t, m.field, m.topic, name), m.equals) if m.equals is not None
                              else np.ones(len(log_ns), bool), None)
            inside &= cache[key][0]
        return float(np.count_nonzero(inside))
    k = _last_index(log_ns, w)
    if isinstance(m, FinalMetric):
        col = _field(t, m.field, m.topic, name)
        if k is None:
            return float("nan")
        v = col[k]
        if m.index is not None:
            v = np.asarray(v).ravel()[m.index]
        try:
            return float(v)
        except (TypeError, ValueError):
            raise MetricError(f"metric {name!r}: field {m.field!r} of {m.topic!r} is not a number "
                              f"({v!r}); give index = N for an array field") from None
    assert isinstance(m, DistanceMetric)
    cols = [_field(t, f, m.topic, name) for f in ((m.field,) if m.field else m.fields)]
    if not has_table:
        raise MetricError(f"metric {name!r} needs a configuration table")
    goal = _config_value(cfg, m.to, name, w.trial_id)
    if k is None:
        return float("nan")
    pos = np.asarray(cols[0][k], float).ravel() if m.field else np.array([float(c[k]) for c in cols])
    if pos.shape != goal.shape:
        raise MetricError(f"metric {name!r}: position {m.field or m.fields} has {pos.size} value(s), configuration "
                          f"field {m.to!r} has {goal.size}")
    d = pos - goal
    return float(np.abs(d).sum() if m.norm == "manhattan" else np.sqrt(np.sum(d * d)))
