"""Post-hoc tests (DESIGN §4): pairwise paired t-tests with Bonferroni/Holm, Welch t-test, stars.

Long DataFrame in, tidy DataFrame out (pingouin style). Validated against pingouin 0.7
(``pairwise_tests`` with ``padjust="bonf"``/``"holm"``, ``ttest(..., correction=True)``) to 1e-6 on
pingouin's ``rm_anova``, ``rm_anova_wide``, ``mixed_anova`` data sets and random data
(tests/test_stats_posthoc.py). Levels are compared in sorted order (categorical order if the column
is categorical), as pingouin does; t is mean(a − b)/se.

Effect sizes of a paired contrast: Cohen's d_z = mean(a − b)/sd(a − b) and pingouin's default Hedges'
g (d_av = mean(a − b)/√((sd_a² + sd_b²)/2), times the small-sample factor 1 − 3/(4·(2n) − 9)); the 95 %
confidence interval is the t interval of the mean difference (pingouin ``ttest(paired=True)``'s
``CI95``). A pair whose differences have no variance (every subject has the same difference, e.g.
the same count in both conditions) has no t test: its row is NaN with ``note`` "no variance".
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

#: Columns of :func:`pairwise_ttests`.
PAIRWISE_COLUMNS = [
    "contrast", "a", "b", "n", "mean_a", "mean_b", "diff", "ci95_low", "ci95_high", "t", "df", "p_unc", "p_corr",
    "p_adjust", "stars", "cohen_dz", "hedges_g", "note", "n_removed", "removed_subjects", "test",
]

#: Columns of :func:`simple_effects_ttests`: those of :func:`pairwise_ttests` plus ``at``.
SIMPLE_EFFECT_COLUMNS = ["contrast", "at", *PAIRWISE_COLUMNS[1:]]

#: Columns of :func:`welch_ttest`.
WELCH_COLUMNS = [
    "contrast", "a", "b", "n_a", "n_b", "mean_a", "mean_b", "diff", "t", "df", "p_unc", "stars", "test",
]


def stars(p: float) -> str:
    """Significance stars: ``*`` p < .05, ``**`` p < .01, ``***`` p < .001, else ``ns`` (NaN → "").

    Args:
        p: a p-value.

    Returns:
        The star string.
    """
    if p is None or not np.isfinite(p):
        return ""
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < 0.05 else "ns"


def adjust_pvalues(p: Sequence[float] | FloatArray | pd.Series, method: Literal["bonferroni", "holm", "none"]
                   ) -> FloatArray:
    """Family-wise corrected p-values (NaN entries are ignored and stay NaN).

    Args:
        p: uncorrected p-values of one family of tests.
        method: ``bonferroni`` (p·m, capped at 1), ``holm`` (step-down) or ``none``.

    Returns:
        Corrected p-values, same order.

    Raises:
        StatsError: unknown method.
    """
    pv = np.asarray(p, dtype=np.float64)
    out = np.full_like(pv, np.nan)
    ok = np.isfinite(pv)
    m = int(ok.sum())
    if m == 0:
        return out
    q = pv[ok]
    if method == "bonferroni":
        adj = np.minimum(q * m, 1.0)
    elif method == "holm":
        order = np.argsort(q, kind="mergesort")
        stepped = np.maximum.accumulate((m - np.arange(m)) * q[order])
        adj = np.empty(m)
        adj[order] = np.minimum(stepped, 1.0)
    elif method == "none":
        adj = q
    else:
        raise StatsError(f"unknown p-value correction {method!r} (bonferroni, holm or none)")
    out[ok] = adj
    return out


def corrected_table(out: pd.DataFrame, padjust: Literal["bonferroni", "holm", "none"], removed: Sequence[object],
                    test: str, columns: Sequence[str]) -> pd.DataFrame:
    """Finish a table of pairwise rows: corrected p (``p_corr``, ``p_adjust``), stars, the subjects removed
    list-wise and the test's name, in ``columns`` order (one tail for the t-tests and the Wilcoxon tests)."""
    out["p_corr"] = adjust_pvalues(out["p_unc"], padjust)
    out["p_adjust"] = padjust
    out["stars"] = [stars(p) for p in out["p_corr"]]
    out["n_removed"] = len(removed)
    out["removed_subjects"] = ",".join(map(str, removed))
    out["test"] = test
    return out[list(columns)]


def _levels(series: pd.Series) -> list[object]:
    if isinstance(series.dtype, pd.CategoricalDtype):
        return [c for c in series.cat.categories if c in set(series.dropna())]
    return sorted(series.dropna().unique())


def paired_contrast(x: FloatArray, y: FloatArray, contrast: str = "", a: object = "a",
                    b: object = "b") -> dict[str, object]:
    """Paired t-test of x − y with its effect sizes and 95 % CI (one row of :func:`pairwise_ttests`).

    Args:
        x, y: paired values (same subjects, same order, no NaN).
        contrast, a, b: labels copied into the row.

    Returns:
        A dict with the :data:`PAIRWISE_COLUMNS` of one test (without the correction columns); t, p and
        the effect sizes are NaN and ``note`` is "no variance" when every difference is the same, or
        "n = 1: too few pairs" (n = 0 likewise) with fewer than two pairs (no sd, no t with n − 1 = 0 df).
    """
    d = x - y
    n = len(d)
    mean = float(d.mean()) if n else float("nan")
    sd = float(d.std(ddof=1)) if n > 1 else float("nan")
    row = {"contrast": contrast, "a": a, "b": b, "n": n, "mean_a": float(x.mean()) if n else np.nan,
           "mean_b": float(y.mean()) if n else np.nan, "diff": mean, "df": float(n - 1), "note": ""}
    if not (n > 1 and sd > 1e-12 * max(1.0, abs(mean))):
        row.update(t=np.nan, p_unc=np.nan, ci95_low=np.nan, ci95_high=np.nan, cohen_dz=np.nan, hedges_g=np.nan,
                   note="no variance" if n > 1 else f"n = {n}: too few pairs")
        if n > 1:
            row["note"] = f"no variance (every difference is {mean:g})"
            row["ci95_low"] = row["ci95_high"] = mean
        return row
    se = sd / np.sqrt(n)
    t = mean / se
    half = float(scipy.stats.t.ppf(0.975, n - 1)) * se
    sd_av = np.sqrt((x.var(ddof=1) + y.var(ddof=1)) / 2)
    d_av = mean / sd_av if sd_av > 0 else np.nan
    row.update(t=float(t), p_unc=float(2 * scipy.stats.t.sf(abs(t), n - 1)), ci95_low=mean - half,
               ci95_high=mean + half, cohen_dz=mean / sd, hedges_g=float(d_av * (1 - 3 / (4 * 2 * n - 9))))
    return row


def pairwise_ttests(
    data: pd.DataFrame,
    dv: str,
    within: str,
    subject: str,
    padjust: Literal["bonferroni", "holm", "none"] = "bonferroni",
    pairs: Sequence[tuple[object, object]] | None = None,
) -> pd.DataFrame:
    """Paired t-tests between every pair of levels of ``within`` (subject means per level).

    Subjects missing a level are removed from every test (listwise, as in the ANOVA), and named;
    levels with no value at all (Amnesic log-loss) are left out and named in ``test``.

    Args:
        data: long table.
        dv: dependent variable.
        within: within-subject factor (e.g. ``method``).
        subject: subject column.
        padjust: correction over the family of all pairs.
        pairs: optional subset of (a, b) pairs to test (the family is then that subset).

    Returns:
        One row per pair with columns :data:`PAIRWISE_COLUMNS`.

    Raises:
        StatsError: missing columns, fewer than two levels with a value or fewer than two complete subjects
            (every caller — ``test_cells``, the findings, ``sa stats summarize`` — catches it and reports the
            scenario as untested).
    """
    for col in (dv, within, subject):
        if col not in data.columns:
            raise StatsError(f"missing column {col!r}")
    has = data.groupby(within, observed=True)[dv].apply(lambda s: s.notna().any())
    empty = [lv for lv, ok in has.items() if not ok]
    data = data[~data[within].isin(empty)]
    levels = _levels(data[within])
    wide = data.pivot_table(index=subject, columns=within, values=dv, aggfunc="mean", observed=True)
    wide = wide.reindex(columns=levels)
    removed = [s for s in pd.unique(data[subject]) if s not in set(wide.dropna().index)]
    note = f"; level(s) without any {dv} left out: {', '.join(map(str, empty))}" if empty else ""
    return pairwise_ttests_wide(wide, within, padjust, pairs, removed, note)


def pairwise_ttests_wide(
    wide: pd.DataFrame,
    within: str,
    padjust: Literal["bonferroni", "holm", "none"] = "bonferroni",
    pairs: Sequence[tuple[object, object]] | None = None,
    removed: Sequence[object] | None = None,
    note: str = "",
) -> pd.DataFrame:
    """:func:`pairwise_ttests` on a subject × level table (one value per cell; rows with NaN are removed).

    Args:
        wide: subjects as rows, the levels of ``within`` as columns (in test order).
        within: the factor's name (the ``contrast`` column).
        padjust: correction over the family of pairs.
        pairs: optional subset of (a, b) pairs.
        removed: subjects already removed before (named with those removed here).
        note: appended to ``test``.

    Returns:
        One row per pair, :data:`PAIRWISE_COLUMNS`.

    Raises:
        StatsError: fewer than two levels (or an empty ``pairs``) or fewer than two complete subjects.
    """
    if wide.shape[1] < 2:
        levels = ", ".join(map(str, wide.columns)) or "none"
        raise StatsError(f"pairwise t-tests need at least two levels of {within!r} (found {levels})")
    complete = wide.dropna()
    removed = list(removed or []) + [s for s in wide.index if s not in set(complete.index)]
    removed = list(dict.fromkeys(removed))
    if complete.shape[0] < 2:
        raise StatsError(f"fewer than two subjects with every level of {within!r}")
    todo = list(pairs) if pairs is not None else list(combinations(list(wide.columns), 2))
    if not todo:
        raise StatsError(f"no pairs of levels of {within!r} to test")
    rows = [paired_contrast(complete[a].to_numpy(float), complete[b].to_numpy(float), within, a, b) for a, b in todo]
    return corrected_table(pd.DataFrame(rows), padjust, removed, f"paired t-test, {padjust} correction" + note,
                           PAIRWISE_COLUMNS)


def simple_effects_ttests(
    data: pd.DataFrame,
    dv: str,
    within: Sequence[str],
    subject: str,
    padjust: Literal["bonferroni", "holm", "none"] = "bonferroni",
) -> pd.DataFrame:
    """Post-hoc tests of the interaction of two within factors: at each level of the first factor, paired
    t-tests between every pair of levels of the second (pingouin's ``A * B`` rows).

    The correction runs over the whole family of interaction tests (every level of the first factor
    together), as pingouin's ``pairwise_tests(within=[A, B])`` does. Subjects missing any cell of the
    A × B design are removed from every test (listwise, as in the two-way ANOVA) and named.
    Validated against pingouin 0.7 ``pairwise_tests(within=[A, B])`` to 1e-6 (tests/test_stats_posthoc.py).

    Args:
        data: long table.
        dv: dependent variable.
        within: the two within-subject factors (first: the one held fixed).
        subject: subject column.
        padjust: correction over the interaction family.

    Returns:
        One row per (level of the first factor, pair of levels of the second), columns
        :data:`SIMPLE_EFFECT_COLUMNS` (``contrast`` = "A * B", ``at`` = the first factor's level).

    Raises:
        StatsError: not two factors, missing columns or fewer than two complete subjects.
    """
    if len(within) != 2:
        raise StatsError(f"simple effects need two within factors, got {list(within)}")
    first, second = within
    for col in (dv, first, second, subject):
        if col not in data.columns:
            raise StatsError(f"missing column {col!r}")
    cells = data.pivot_table(index=subject, columns=[first, second], values=dv, aggfunc="mean", observed=True)
    complete = cells.dropna().index
    removed = [s for s in pd.unique(data[subject]) if s not in set(complete)]
    if len(complete) < 2:
        raise StatsError(f"fewer than two subjects with every cell of {first!r} × {second!r}")
    kept = data[data[subject].isin(complete)]
    parts = []
    for level in _levels(kept[first]):
        part = pairwise_ttests(kept[kept[first] == level], dv, second, subject, padjust="none")
        part.insert(1, "at", level)
        parts.append(part)
    out = pd.concat(parts, ignore_index=True)
    out["contrast"] = f"{first} * {second}"
    return corrected_table(out, padjust, removed,
                           f"paired t-test at each level of {first}, {padjust} correction over all {len(out)}",
                           SIMPLE_EFFECT_COLUMNS)


def welch_ttest(data: pd.DataFrame, dv: str, between: str, subject: str | None = None) -> pd.DataFrame:
    """Welch's unequal-variance t-test between the two groups of ``between``.

    With ``subject`` given, each subject's mean is used (one value per subject).

    Args:
        data: long table.
        dv: dependent variable.
        between: a column with exactly two levels (e.g. ``interface``).
        subject: optional subject column to average over first.

    Returns:
        One row with columns :data:`WELCH_COLUMNS`.

    Raises:
        StatsError: missing columns, not exactly two groups, or a group with fewer than two values.
    """
    for col in (dv, between, *([subject] if subject else [])):
        if col not in data.columns:
            raise StatsError(f"missing column {col!r}")
    d = data.dropna(subset=[dv])
    if subject:
        d = d.groupby([between, subject], observed=True, as_index=False)[dv].mean()
    levels = _levels(d[between])
    if len(levels) != 2:
        raise StatsError(f"Welch t-test needs exactly two levels of {between!r}, found {len(levels)}")
    a, b = levels
    x = d.loc[d[between] == a, dv].to_numpy(float)
    y = d.loc[d[between] == b, dv].to_numpy(float)
    if len(x) < 2 or len(y) < 2:
        raise StatsError(f"each level of {between!r} needs at least two values")
    res = scipy.stats.ttest_ind(x, y, equal_var=False)
    vx, vy = x.var(ddof=1) / len(x), y.var(ddof=1) / len(y)
    dof = (vx + vy) ** 2 / (vx**2 / (len(x) - 1) + vy**2 / (len(y) - 1))
    return pd.DataFrame([{
        "contrast": between, "a": a, "b": b, "n_a": len(x), "n_b": len(y), "mean_a": x.mean(),
        "mean_b": y.mean(), "diff": x.mean() - y.mean(), "t": float(res.statistic), "df": float(dof),
        "p_unc": float(res.pvalue), "stars": stars(float(res.pvalue)), "test": "Welch t-test",
    }])[WELCH_COLUMNS]
