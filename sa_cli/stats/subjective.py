"""Likert items (DESIGN §4, Fig 6.11) and the nonparametric pair: Friedman and Wilcoxon signed-rank.

Long DataFrame in, tidy DataFrame out. The Wilcoxon test is scipy's ``wilcoxon`` (two-sided,
zero differences dropped — "wilcox" zero method; exact distribution for n ≤ 50 without ties or zeros,
else the normal approximation with tie and continuity correction as R's ``wilcox.test``, see
:func:`wilcoxon_method`), the call pingouin's
``wilcoxon`` makes; validated against pingouin 0.7 to 1e-6 (tests/test_stats_posthoc.py).

Ties and zeros are handled as scipy handles them, and each row says so in ``test``: zero differences
are dropped before ranking (``zero_method="wilcox"``), tied absolute differences share their average
rank, and with any tie or zero the p-value is the normal approximation with the tie correction of the
variance and the continuity correction. A pair whose differences are all zero has no test: NaN with
``note`` "no variance"; so has one with fewer than two pairs (or non-zero differences): NaN with ``note``
"n = 1: too few pairs" (scipy itself would return W = 0, p = 1 for one pair; see :func:`wilcoxon_pair`).
:func:`friedman` is Friedman's χ² on within-subject ranks (average ranks for ties) with the
tie correction, and Kendall's W — pingouin's ``friedman`` (and scipy's ``friedmanchisquare``), validated
against both.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import combinations
from typing import Literal

import numpy as np
import pandas as pd
import scipy.stats

from sa_cli.data import FloatArray
from sa_cli.errors import StatsError
from sa_cli.stats.posthoc import _levels, adjust_pvalues, corrected_table, stars

#: Columns of :func:`likert_summary` (after the grouping columns).
SUMMARY_COLUMNS = ["n", "median", "mean", "sd", "min", "max"]
#: Columns of :func:`pairwise_wilcoxon`.
PAIRED_WILCOXON_COLUMNS = [
    "contrast", "a", "b", "n", "median_a", "median_b", "W", "p_unc", "p_corr", "p_adjust", "stars", "rbc", "note",
    "n_removed", "removed_subjects", "test",
]
#: What :func:`pairwise_wilcoxon` / :func:`likert_wilcoxon` rows say about ties.
WILCOXON_TIES = ("zero differences dropped (scipy zero_method='wilcox'), ties share average ranks; exact p "
                 "for n ≤ 50 without ties or zeros, else normal approximation with tie and continuity correction")
#: Columns of :func:`likert_wilcoxon`.
WILCOXON_COLUMNS = [
    "question", "a", "b", "n", "median_a", "median_b", "W", "p_unc", "p_corr", "p_adjust", "stars", "test",
]


def wilcoxon_method(d: FloatArray) -> str:
    """``exact`` for up to 50 differences without ties or zeros, else ``approx`` (as R's ``wilcox.test``).

    scipy's default ("auto") falls back to a permutation test with ties, which is slow (~0.5 s a call)
    and not what R, SPSS or JASP report for Likert data; the normal approximation with the tie
    correction is.

    Args:
        d: paired differences.

    Returns:
        The ``method`` argument for :func:`scipy.stats.wilcoxon`.
    """
    nz = np.abs(d[d != 0])
    ties = len(np.unique(nz)) < len(nz)
    return "exact" if len(d) <= 50 and not ties and len(nz) == len(d) else "approx"


def likert_summary(data: pd.DataFrame, answer: str = "answer",
                   by: Sequence[str] = ("question", "assistance")) -> pd.DataFrame:
    """Median, mean ± sd, range and count of the answers of each group.

    Args:
        data: long table, one answer per row.
        answer: the numeric answer column.
        by: grouping columns (e.g. question × method).

    Returns:
        The ``by`` columns then :data:`SUMMARY_COLUMNS`.

    Raises:
        StatsError: missing columns.
    """
    by = list(by)
    missing = [c for c in [answer, *by] if c not in data.columns]
    if missing:
        raise StatsError(f"missing column(s): {', '.join(missing)}")
    g = data.dropna(subset=[answer]).groupby(by, observed=True, sort=True)[answer]
    out = g.agg(n="count", median="median", mean="mean", sd="std", min="min", max="max").reset_index()
    return out[[*by, *SUMMARY_COLUMNS]]


def likert_wilcoxon(
    data: pd.DataFrame,
    answer: str = "answer",
    within: str = "assistance",
    subject: str = "subject",
    question: str = "question",
    padjust: Literal["bonferroni", "holm", "none"] = "bonferroni",
) -> pd.DataFrame:
    """Wilcoxon signed-rank tests between every pair of levels of ``within``, per question.

    Each subject's answers per level are averaged first; pairs need both levels (pairwise deletion).
    The correction is over the pairs of one question.

    Args:
        data: long table.
        answer: the numeric answer column.
        within: the within-subject factor (method / assistance).
        subject: subject column.
        question: question column (one family of tests per question).
        padjust: p-value correction.

    Returns:
        One row per question × pair, :data:`WILCOXON_COLUMNS`; ``W`` the smaller rank sum, NaN (and
        p NaN) when every difference is zero.

    Raises:
        StatsError: missing columns.
    """
    missing = [c for c in (answer, within, subject, question) if c not in data.columns]
    if missing:
        raise StatsError(f"missing column(s): {', '.join(missing)}")
    rows = []
    for q, part in data.dropna(subset=[answer]).groupby(question, observed=True, sort=True):
        wide = part.pivot_table(index=subject, columns=within, values=answer, aggfunc="mean", observed=True)
        fam = []
        for a, b in combinations(_levels(part[within]), 2):
            pair = wide[[a, b]].dropna()
            w, p, _, _ = wilcoxon_pair(pair[a].to_numpy(float), pair[b].to_numpy(float))
            fam.append({"question": q, "a": a, "b": b, "n": len(pair), "median_a": pair[a].median(),
                        "median_b": pair[b].median(), "W": w, "p_unc": p})
        corr = adjust_pvalues([r["p_unc"] for r in fam], padjust)
        for r, pc in zip(fam, corr, strict=True):
            r.update(p_corr=pc, p_adjust=padjust, stars=stars(pc),
                     test=f"Wilcoxon signed-rank, {padjust}; {WILCOXON_TIES}")
        rows.extend(fam)
    return pd.DataFrame(rows, columns=WILCOXON_COLUMNS)


def _wide_complete(data: pd.DataFrame, dv: str, within: str, subject: str) -> tuple[pd.DataFrame, list[object]]:
    """Subject × level means of ``dv`` with every level present (listwise), and the removed subjects."""
    missing = [c for c in (dv, within, subject) if c not in data.columns]
    if missing:
        raise StatsError(f"missing column(s): {', '.join(missing)}")
    levels = _levels(data[within])
    wide = data.pivot_table(index=subject, columns=within, values=dv, aggfunc="mean", observed=True)
    wide = wide.reindex(columns=levels)
    complete = wide.dropna()
    removed = [s for s in pd.unique(data[subject]) if s not in set(complete.index)]
    return complete, removed


def wilcoxon_pair(x: FloatArray, y: FloatArray) -> tuple[float, float, float, str]:
    """Two-sided Wilcoxon signed-rank test of paired x, y (scipy, ties as in :data:`WILCOXON_TIES`).

    Fewer than two pairs is no test: NaN with note "n = 1: too few pairs" (n = 0 likewise). scipy does
    not refuse one pair — ``wilcoxon([1], [0])`` returns W = 0, p = 1 (only n = 0 gives NaN, with a
    ``SmallSampleWarning``) — which reads as "no difference" rather than "not enough subjects". The same
    holds when zero differences leave fewer than two (the "wilcox" zero method drops them): NaN, note
    "n = N, 1 non-zero difference: too few pairs". With n non-zero differences the smallest exact
    two-sided p is 2^(1 − n), so p < .05 needs n ≥ 6; that is a matter of power, not refused.

    Returns:
        (W, p, matched-pairs rank-biserial r, note); NaN and "no variance" when every difference is 0,
        NaN and "n = N: too few pairs" with fewer than two (non-zero) differences.
    """
    d = np.asarray(x, float) - np.asarray(y, float)
    if len(d) < 2:
        return np.nan, np.nan, np.nan, f"n = {len(d)}: too few pairs"
    if np.all(d == 0):
        return np.nan, np.nan, np.nan, "no variance (every difference is 0)"
    if np.count_nonzero(d) < 2:
        return np.nan, np.nan, np.nan, f"n = {len(d)}, 1 non-zero difference: too few pairs"
    res = scipy.stats.wilcoxon(x, y, alternative="two-sided", method=wilcoxon_method(d), correction=True)
    nz = d[d != 0]
    r = scipy.stats.rankdata(np.abs(nz))
    rbc = float((np.sum(r[nz > 0]) - np.sum(r[nz < 0])) / r.sum())
    return float(res.statistic), float(res.pvalue), rbc, ""


def pairwise_wilcoxon(
    data: pd.DataFrame,
    dv: str,
    within: str,
    subject: str,
    padjust: Literal["bonferroni", "holm", "none"] = "bonferroni",
) -> pd.DataFrame:
    """Wilcoxon signed-rank tests between every pair of levels of ``within`` (subject means per level).

    Subjects missing a level are removed from every test (listwise, as in :func:`friedman`) and named.

    Args:
        data: long table.
        dv: dependent variable.
        within: within-subject factor.
        subject: subject column.
        padjust: correction over the family of pairs.

    Returns:
        One row per pair, :data:`PAIRED_WILCOXON_COLUMNS` (``W`` the smaller signed-rank sum, ``rbc`` the
        matched-pairs rank-biserial correlation, pingouin's ``RBC``).

    Raises:
        StatsError: missing columns.
    """
    complete, removed = _wide_complete(data, dv, within, subject)
    return pairwise_wilcoxon_wide(complete, within, padjust, removed)


def pairwise_wilcoxon_wide(wide: pd.DataFrame, within: str,
                           padjust: Literal["bonferroni", "holm", "none"] = "bonferroni",
                           removed: Sequence[object] | None = None) -> pd.DataFrame:
    """:func:`pairwise_wilcoxon` on a subject × level table (rows with NaN are removed and named)."""
    complete = wide.dropna()
    removed = list(dict.fromkeys([*(removed or []), *(s for s in wide.index if s not in set(complete.index))]))
    rows = []
    for a, b in combinations(list(complete.columns), 2):
        x, y = complete[a].to_numpy(float), complete[b].to_numpy(float)
        w, p, rbc, note = wilcoxon_pair(x, y)
        rows.append({"contrast": within, "a": a, "b": b, "n": len(x), "median_a": float(np.median(x)) if len(x)
                     else np.nan, "median_b": float(np.median(y)) if len(y) else np.nan, "W": w, "p_unc": p,
                     "rbc": rbc, "note": note})
    if not rows:
        return pd.DataFrame(columns=PAIRED_WILCOXON_COLUMNS)
    return corrected_table(pd.DataFrame(rows), padjust, removed,
                           f"Wilcoxon signed-rank, {padjust} correction; {WILCOXON_TIES}", PAIRED_WILCOXON_COLUMNS)


def friedman(data: pd.DataFrame, dv: str, within: str, subject: str) -> dict[str, object]:
    """Friedman's test of ``dv`` over the levels of ``within`` (subject means per level, listwise).

    Q = 12·Σ R_j² / (n·k·(k+1)) − 3·n·(k+1) on within-subject ranks (average ranks for ties), divided by
    the tie correction 1 − Σ(t³ − t)/(n·k·(k² − 1)); p from χ²(k − 1); Kendall's W = Q / (n·(k − 1)).

    Args:
        data: long table.
        dv: dependent variable.
        within: within-subject factor (at least two levels).
        subject: subject column.

    Returns:
        ``{"n", "k", "chi2", "df", "p", "kendall_w", "note", "n_removed", "removed_subjects", "test"}``;
        chi2/p/W NaN with ``note`` "no variance" when every subject gives every level the same value.

    Raises:
        StatsError: missing columns, fewer than two levels or two complete subjects.
    """
    complete, removed = _wide_complete(data, dv, within, subject)
    return friedman_wide(complete, within, removed)


def friedman_wide(wide: pd.DataFrame, within: str = "", removed: Sequence[object] | None = None) -> dict[str, object]:
    """:func:`friedman` on a subject × level table (rows with NaN are removed and named)."""
    complete = wide.dropna()
    removed = list(dict.fromkeys([*(removed or []), *(s for s in wide.index if s not in set(complete.index))]))
    n, k = complete.shape
    if k < 2:
        raise StatsError(f"Friedman's test needs at least two levels of {within!r}")
    if n < 2:
        raise StatsError(f"Friedman's test needs at least two subjects with every level of {within!r}")
    x = complete.to_numpy(float)
    ranks = scipy.stats.rankdata(x, axis=1)
    ties = 0.0
    for row in x:
        _, counts = np.unique(row, return_counts=True)
        ties += float(np.sum(counts**3 - counts))
    corr = 1 - ties / (n * k * (k * k - 1))
    out = {"n": n, "k": k, "df": float(k - 1), "note": "", "n_removed": len(removed),
           "removed_subjects": ",".join(map(str, removed)),
           "test": "Friedman χ² on within-subject ranks (average ranks for ties, tie-corrected), Kendall's W"}
    if corr <= 1e-12:
        out.update(chi2=np.nan, p=np.nan, kendall_w=np.nan, note="no variance (every subject ties every level)")
        return out
    r_sum = ranks.sum(axis=0)
    q = (12 / (n * k * (k + 1)) * float(np.sum(r_sum**2)) - 3 * n * (k + 1)) / corr
    out.update(chi2=float(q), p=float(scipy.stats.chi2.sf(q, k - 1)), kendall_w=float(q / (n * (k - 1))))
    return out
