"""Paired comparison of held-out log-loss with own β* versus ¬β* (Fig 6.9), one-sided t and Wilcoxon.

`sa fit-beta` prints the two-sided paired t-test of `sa_cli.pipelines.fit_beta.COMPARE_TEST`; this
`PairedTest` keeps the one-sided t-test and the Wilcoxon signed-rank test for programmatic use.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats as sps

from sa_cli.data import FloatArray
from sa_cli.errors import StatsError


@dataclass(frozen=True)
class PairedTest:
    """Paired comparison of held-out log-loss with own β* versus ¬β* (Fig 6.9).

    Attributes:
        n: subjects compared.
        mean_diff: mean of (loss with ¬β*) − (loss with own β*): positive favours own β*.
        t / t_p: paired t-test (`scipy.stats.ttest_rel`, one-sided: own < other).
        w / w_p: Wilcoxon signed-rank test (`scipy.stats.wilcoxon`, one-sided: own < other).
        n_own_better: subjects whose own β* gave the lower held-out loss.
    """

    n: int
    mean_diff: float
    t: float
    t_p: float
    w: float
    w_p: float
    n_own_better: int


def paired_test(own: FloatArray, other: FloatArray) -> PairedTest:
    """Paired tests that the held-out log-loss is lower with own β* than with ¬β* (one-sided).

    Validated against `scipy.stats.ttest_rel` / `scipy.stats.wilcoxon` (they compute it).

    Args:
        own: per-subject held-out loss with the subject's own β*.
        other: per-subject held-out loss with ¬β*.

    Returns:
        The `PairedTest` (NaN statistics with fewer than two subjects).

    Raises:
        StatsError: arrays of different lengths.
    """
    own, other = np.asarray(own, dtype=float), np.asarray(other, dtype=float)
    if own.shape != other.shape:
        raise StatsError("own and other losses must have the same length")
    keep = np.isfinite(own) & np.isfinite(other)
    own, other = own[keep], other[keep]
    n = int(own.size)
    diff = other - own
    nan = float("nan")
    if n < 2:
        return PairedTest(n, float(diff.mean()) if n else nan, nan, nan, nan, nan, int((diff > 0).sum()))
    if np.all(diff == diff[0]) and diff[0] == 0:
        t, tp = nan, nan
    else:
        tt = sps.ttest_rel(own, other, alternative="less")
        t, tp = float(tt.statistic), float(tt.pvalue)
    if np.all(diff == 0):
        w, wp = nan, nan
    else:
        wt = sps.wilcoxon(own, other, alternative="less")
        w, wp = float(wt.statistic), float(wt.pvalue)
    return PairedTest(n, float(diff.mean()), t, tp, w, wp, int((diff > 0).sum()))
