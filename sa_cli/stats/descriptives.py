"""Descriptive statistics of a results section: n, M, SD, 95 % CI of the mean, median, IQR.

The CI is the t interval M ± t(.975, n − 1)·SD/√n; quartiles are numpy's default (linear
interpolation, R type 7, as pandas' ``quantile``); NaN values are left out and not counted.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import numpy as np
import pandas as pd
import scipy.stats

from sa_cli.data import FloatArray
from sa_cli.errors import StatsError

#: Columns of :func:`describe` after the grouping columns.
DESCRIPTIVE_COLUMNS = ["n", "mean", "sd", "se", "ci95_low", "ci95_high", "median", "q1", "q3", "iqr", "min", "max"]


@lru_cache(maxsize=256)
def _t975(dof: int) -> float:
    return float(scipy.stats.t.ppf(0.975, dof))


def describe_values(x: FloatArray | Sequence[float]) -> dict[str, float]:
    """The :data:`DESCRIPTIVE_COLUMNS` of one sample (NaN left out); SD/CI NaN for n < 2."""
    x = np.asarray(x, np.float64)
    x = x[np.isfinite(x)]
    n = x.size
    if n == 0:
        return {"n": 0, **{c: float("nan") for c in DESCRIPTIVE_COLUMNS[1:]}}
    mean = float(x.mean())
    sd = float(x.std(ddof=1)) if n > 1 else float("nan")
    se = sd / np.sqrt(n) if n > 1 else float("nan")
    half = _t975(n - 1) * se if n > 1 else float("nan")
    q1, med, q3 = (float(v) for v in np.percentile(x, [25, 50, 75]))
    return {"n": n, "mean": mean, "sd": sd, "se": se, "ci95_low": mean - half, "ci95_high": mean + half,
            "median": med, "q1": q1, "q3": q3, "iqr": q3 - q1, "min": float(x.min()), "max": float(x.max())}


def describe(data: pd.DataFrame, dv: str, by: Sequence[str]) -> pd.DataFrame:
    """One row of descriptives per group of ``by``.

    Args:
        data: long table.
        dv: the numeric column described.
        by: grouping columns (e.g. the design's factors); empty: one row for everything.

    Returns:
        The ``by`` columns then :data:`DESCRIPTIVE_COLUMNS`, groups in the order they first appear
        (categorical order for categorical columns).

    Raises:
        StatsError: missing columns.
    """
    by = list(by)
    missing = [c for c in [dv, *by] if c not in data.columns]
    if missing:
        raise StatsError(f"missing column(s): {', '.join(missing)}")
    if not by:
        return pd.DataFrame([describe_values(data[dv].to_numpy(float))])[DESCRIPTIVE_COLUMNS]
    rows = []
    for key, part in data.groupby(by, observed=True, sort=False):
        key = key if isinstance(key, tuple) else (key,)
        rows.append({**dict(zip(by, key, strict=True)), **describe_values(part[dv].to_numpy(float))})
    return pd.DataFrame(rows, columns=[*by, *DESCRIPTIVE_COLUMNS])
