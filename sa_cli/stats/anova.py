"""Repeated-measures and mixed ANOVA (DESIGN §4, dissertation §6.6), pingouin style.

Long DataFrame and column names in, one tidy row per effect out. The F tests come from the sums of
squares of the subject × cell table (one value per subject and cell), the textbook decomposition
that :class:`statsmodels.stats.anova.AnovaRM` also computes — but AnovaRM fits a dummy-coded OLS
whose design matrix grows with rows × subjects (32,000 subjects: a 96,000-column matrix);
here every step is O(subjects · cells) and the sphericity statistics O(cells²). Beside F this module
gives Mauchly's test of sphericity, the Greenhouse–Geisser and Huynh–Feldt ε and corrected p,
partial η², explicit listwise deletion (the removed subjects are named), mixed within × between
designs, and a linear mixed model alternative that keeps every observation.

A dependent variable without variance (constant, or no residual variance at all) has no F test: the
row is NaN and a :class:`StatsWarning` names the variable, instead of the F = −0.368 that rounding
noise would give.

Validated against pingouin 0.7 (``rm_anova``, ``mixed_anova``) to 1e-6 on pingouin's example data
sets ``rm_anova``, ``rm_anova_wide``, ``rm_anova2``, ``mixed_anova``, ``mixed_anova_unbalanced`` and on
random balanced data (tests/test_stats_anova.py). Conventions follow pingouin / R (afex):

* ε is computed from the covariance of orthonormal contrasts; for a two-factor interaction the
  contrasts are the Kronecker product of each factor's contrasts; main effects of a two-factor
  design use each subject's means over the other factor; in a mixed design the covariance is the
  pooled within-group covariance.
* Mauchly's p uses the χ² approximation with R's second-order term, where k is the total number of
  repeated-measures cells.
* The GG-corrected p uses F(max(ε·df1, 1), max(ε·df2, 1)); the HF-corrected p the same with the
  Huynh–Feldt ε̃ = ((r + 1)·d·ε̂ − 2) / (d·(r − d·ε̂)), capped at 1, where d is the number of contrasts
  and r the residual degrees of freedom of their covariance (n − 1; n − groups in a mixed design, the
  Lecoutre (1991) form that R's ``car`` uses). For r = n − 1 this is pingouin's ``epsilon(correction="hf")``.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Literal

import numpy as np
import pandas as pd
import scipy.stats

from sa_cli.data import FloatArray
from sa_cli.errors import StatsError

#: Columns of every ANOVA table returned here (one row per effect).
ANOVA_COLUMNS = [
    "effect", "df1", "df2", "F", "p_unc", "p_gg", "eps", "p_hf", "eps_hf", "np2", "sphericity_W", "sphericity_p",
    "n_subjects", "n_removed", "removed_subjects", "test",
]

#: Relative size below which a sum of squares counts as zero (rounding noise of the decomposition).
_ZERO_SS = 1e-12


class StatsWarning(UserWarning):
    """A test could not be computed for a stated reason (no variance, ...); its values are NaN."""


# ----------------------------------------------------------------------------------------------
# sphericity


def _orthonormal_contrasts(k: int) -> FloatArray:
    """(k, k-1) orthonormal contrasts (orthogonal to the grand mean)."""
    q, _ = np.linalg.qr(np.column_stack([np.ones(k), np.eye(k)[:, :-1]]))
    contrasts: FloatArray = q[:, 1:]
    return contrasts


def _contrast_cov(wide: pd.DataFrame) -> FloatArray:
    """Covariance of orthonormal contrasts of a wide table (one column per cell).

    A two-level column MultiIndex gives the interaction contrasts (Kronecker product of factors).
    """
    cov = wide.cov().to_numpy(np.float64)
    cols = wide.columns
    n_levels = cols.nlevels if isinstance(cols, pd.MultiIndex) else 1
    contrasts = np.ones((len(cols), 1))
    for level in range(n_levels):
        values = cols.get_level_values(level) if n_levels > 1 else cols
        codes, uniques = pd.factorize(values)
        k = len(uniques)
        if k > 1:
            c_fac = _orthonormal_contrasts(k)[codes]
            contrasts = (contrasts[:, :, None] * c_fac[:, None, :]).reshape(len(cols), -1)
    out: FloatArray = contrasts.T @ cov @ contrasts
    return out


def gg_epsilon(m: FloatArray) -> float:
    """Greenhouse–Geisser ε from the (d, d) contrast covariance; 1 when d = 1.

    Args:
        m: covariance matrix of orthonormal contrasts.

    Returns:
        ε = tr(M)² / (d·tr(M²)), capped at 1.
    """
    d = m.shape[0]
    if d <= 1:
        return 1.0
    denom = d * np.trace(m @ m)
    if not denom > 0:  # no variance in any contrast: ε undefined
        return float("nan")
    return float(min(np.trace(m) ** 2 / denom, 1.0))


def hf_epsilon(gg: float, d: int, df_resid: float) -> float:
    """Huynh–Feldt ε̃ from the Greenhouse–Geisser ε̂ (Lecoutre's form, see the module notes), capped at 1.

    Args:
        gg: Greenhouse–Geisser ε̂.
        d: number of orthonormal contrasts (levels − 1).
        df_resid: residual degrees of freedom of the contrast covariance (n − 1, or n − groups).

    Returns:
        ε̃ capped at 1; 1 when d = 1 or when d·(r − d·ε̂) ≤ 0 (very few subjects: the formula's limit
        from above); NaN when ε̂ is NaN.
    """
    if d <= 1:
        return 1.0
    den = d * (df_resid - d * gg)
    if not np.isfinite(gg) or den <= 0:
        return float("nan") if not np.isfinite(gg) else 1.0
    return float(min(((df_resid + 1) * d * gg - 2) / den, 1.0))


def mauchly(m: FloatArray, df_resid: float, k: int) -> tuple[float, float]:
    """Mauchly's test of sphericity (R ``mauchly.test``), NaN/1 when d = 1.

    Args:
        m: (d, d) covariance of orthonormal contrasts.
        df_resid: residual degrees of freedom of the covariance (n − 1, or n − groups).
        k: number of repeated-measures cells (used in R's second-order term).

    Returns:
        (W, p); p is NaN when there are fewer residual degrees of freedom than contrasts.
    """
    d = m.shape[0]
    if d <= 1:
        return float("nan"), 1.0
    if not np.trace(m) > 0:  # no variance: the test is undefined
        return float("nan"), float("nan")
    sign, logdet = np.linalg.slogdet(m)
    log_w = logdet - d * np.log(np.trace(m) / d) if sign > 0 else -np.inf
    dof = d * (d + 1) / 2 - 1
    f = 1 - (2 * d**2 + d + 2) / (6 * d * df_resid) if df_resid > 0 else 0.0
    if df_resid < d or f <= 0:  # too few subjects: the covariance is singular, no test
        return float(np.exp(log_w)), float("nan")
    w2 = (d + 2) * (d - 1) * (d - 2) * (2 * d**3 + 6 * d**2 + 3 * k + 2) / (288 * (df_resid * d * f) ** 2)
    chi_sq = -df_resid * f * log_w
    p1 = scipy.stats.chi2.sf(chi_sq, dof)
    p2 = scipy.stats.chi2.sf(chi_sq, dof + 4)
    return float(np.exp(log_w)), float(p1 + w2 * (p2 - p1))


def _gg_p(f_value: float, df1: float, df2: float, eps: float) -> float:
    if not (np.isfinite(f_value) and np.isfinite(eps)):
        return float("nan")
    return float(scipy.stats.f.sf(f_value, max(df1 * eps, 1.0), max(df2 * eps, 1.0)))


def _f_test(ss: float, df1: float, ss_err: float, df2: float, scale: float, dv: str, effect: str) -> tuple[
        float, float, float]:
    """(F, p, partial η²) of one effect, NaN (with a :class:`StatsWarning`) when the error term is zero.

    ``scale`` is the total sum of squares the effect belongs to: sums below ``_ZERO_SS · scale`` are
    rounding noise (a constant variable leaves ~1e-30 of it, which would otherwise give a negative F).
    """
    tiny = _ZERO_SS * scale
    if scale <= 0 or not np.isfinite(scale):
        warnings.warn(f"{dv!r} has no variance (every value is the same): no F test for {effect!r}, "
                      "reported as NaN", StatsWarning, stacklevel=3)
        return float("nan"), float("nan"), float("nan")
    if ss_err <= tiny:
        warnings.warn(f"{dv!r} has no residual variance for {effect!r} (the error sum of squares is zero): "
                      "F undefined, reported as NaN", StatsWarning, stacklevel=3)
        return float("nan"), float("nan"), float("nan")
    ss = max(ss, 0.0)
    f_val = (ss / df1) / (ss_err / df2)
    return float(f_val), float(scipy.stats.f.sf(f_val, df1, df2)), float(ss / (ss + ss_err))


# ----------------------------------------------------------------------------------------------
# data preparation


def _check(data: pd.DataFrame, columns: Sequence[str]) -> None:
    if not isinstance(data, pd.DataFrame):
        raise StatsError("data must be a pandas DataFrame")
    missing = [c for c in columns if c not in data.columns]
    if missing:
        raise StatsError(f"missing column(s): {', '.join(missing)}")


def _complete_cases(
    data: pd.DataFrame, dv: str, within: list[str], subject: str, between: str | None
) -> tuple[pd.DataFrame, pd.DataFrame, list[object]]:
    """Cell means per subject (wide), the complete-case long table, and the removed subjects."""
    index = [subject] if between is None else [subject, between]
    if between is not None:
        n_groups = data.groupby(subject, observed=True)[between].nunique()
        if (n_groups > 1).any():
            raise StatsError(f"subject(s) in more than one {between!r} group: "
                             f"{', '.join(map(str, n_groups[n_groups > 1].index))}")
    cells = data.dropna(subset=[dv]) if dv in data else data
    wide = cells.pivot_table(index=index, columns=within if len(within) > 1 else within[0],
                             values=dv, aggfunc="mean", observed=True, dropna=False)
    all_subjects = pd.unique(data[subject])
    n_cells = int(np.prod([data[w].nunique() for w in within]))
    if wide.shape[1] < n_cells:
        wide = wide.reindex(columns=pd.MultiIndex.from_product(
            [sorted(data[w].dropna().unique()) for w in within]) if len(within) > 1
            else sorted(data[within[0]].dropna().unique()))
    complete = wide.dropna()
    kept = set(complete.index.get_level_values(0))
    removed = [s for s in all_subjects if s not in kept]
    long = complete.melt(ignore_index=False, value_name=dv).reset_index()
    return complete, long, removed


def _drop_empty_levels(data: pd.DataFrame, dv: str, within: list[str]) -> tuple[pd.DataFrame, list[str]]:
    """Leave out levels of a within factor that have no value of ``dv`` at all (e.g. Amnesic log-loss).

    Without this, listwise deletion would remove every subject. The levels left out are returned so
    the output can name them.
    """
    empty: list[str] = []
    for w in within:
        has = data.groupby(w, observed=True)[dv].apply(lambda s: s.notna().any())
        gone = [lv for lv, ok in has.items() if not ok]
        if gone:
            data = data[~data[w].isin(gone)]
            empty += [f"{w}={lv}" for lv in gone]
    return data, empty


def _removed_str(removed: Sequence[object]) -> str:
    return ",".join(map(str, removed))


# ----------------------------------------------------------------------------------------------
# ANOVA


def rm_anova(
    data: pd.DataFrame,
    dv: str,
    within: str | Sequence[str],
    subject: str,
    between: str | None = None,
    model: Literal["anova", "mixedlm"] = "anova",
) -> pd.DataFrame:
    """Repeated-measures ANOVA: one or two within factors, or one within × one between (mixed).

    Several observations of a subject in one cell are averaged first (subject means over trials).
    Subjects missing a cell are removed (listwise deletion); they are named in
    ``removed_subjects`` and counted in ``n_removed`` — use ``model="mixedlm"`` to keep them.

    Args:
        data: long table, one row per observation.
        dv: dependent-variable column.
        within: within-subject factor column, or a list of two.
        subject: subject-identifier column.
        between: optional between-subject factor column (mixed design, one within factor).
        model: ``"anova"`` (F tests) or ``"mixedlm"`` (statsmodels MixedLM with a random intercept per
            subject on all observations; Wald tests of each term, ``F`` = χ²/df1, ``df2`` NaN).

    Returns:
        One row per effect with columns :data:`ANOVA_COLUMNS`. ``p_gg``/``eps``/sphericity are
        NaN for between-subject effects; ε = 1 and W NaN for effects with one degree of freedom.

    Raises:
        StatsError: missing columns, too few subjects or levels, a subject in two groups.
    """
    within_list = [within] if isinstance(within, str) else list(within)
    if not 1 <= len(within_list) <= 2:
        raise StatsError("within must name one or two factors")
    if between is not None and len(within_list) != 1:
        raise StatsError("a mixed design takes exactly one within factor")
    _check(data, [dv, subject, *within_list, *([between] if between else [])])
    if not pd.api.types.is_numeric_dtype(data[dv]):
        raise StatsError(f"column {dv!r} is not numeric")
    if model == "mixedlm":
        return mixedlm_anova(data, dv, within_list, subject, between)
    if model != "anova":
        raise StatsError(f"unknown model {model!r} (anova or mixedlm)")
    for w in within_list:
        if data[w].nunique() < 2:
            raise StatsError(f"within factor {w!r} needs at least two levels")
    data, empty = _drop_empty_levels(data, dv, within_list)
    wide, long, removed = _complete_cases(data, dv, within_list, subject, between)
    n = wide.shape[0]
    if n < 2:
        raise StatsError(f"fewer than two subjects with every cell of {'×'.join(within_list)} "
                         f"(removed: {_removed_str(removed) or 'none'})")
    if between is None:
        out = _within_anova(wide, long, dv, within_list, subject)
        test = "repeated-measures ANOVA + Mauchly + Greenhouse–Geisser / Huynh–Feldt"
    else:
        out = _mixed_anova(wide, long, dv, within_list[0], subject, between)
        test = "mixed ANOVA (split-plot) + Mauchly + Greenhouse–Geisser / Huynh–Feldt"
    if empty:
        test += f"; level(s) without any {dv} left out: {', '.join(empty)}"
    out["n_subjects"] = n
    out["n_removed"] = len(removed)
    out["removed_subjects"] = _removed_str(removed)
    out["test"] = test
    out.attrs["removed_subjects"] = list(removed)
    return out[ANOVA_COLUMNS]


def _within_anova(wide: pd.DataFrame, long: pd.DataFrame, dv: str, within: list[str],
                  subject: str) -> pd.DataFrame:
    """One- or two-way within-subject ANOVA from the sums of squares of the (subjects × cells) table."""
    n = wide.shape[0]
    k_total = wide.shape[1]
    if len(within) == 1:
        y = wide.to_numpy(dtype=float)[:, :, None]  # subjects × A × 1
    else:
        cols = wide.columns
        a_lv = pd.unique(cols.get_level_values(0))
        b_lv = pd.unique(cols.get_level_values(1))
        full = pd.MultiIndex.from_product([a_lv, b_lv])
        y = wide.reindex(columns=full).to_numpy(dtype=float).reshape(n, len(a_lv), len(b_lv))
    grand = y.mean()
    dev = y - grand
    ss_total = float(np.sum(dev**2))
    m_s = y.mean(axis=(1, 2))  # subject means
    m_a = y.mean(axis=(0, 2))
    m_b = y.mean(axis=(0, 1))
    m_sa = y.mean(axis=2)
    m_sb = y.mean(axis=1)
    m_ab = y.mean(axis=0)
    n_a, n_b = y.shape[1], y.shape[2]
    ss_a = n * n_b * float(np.sum((m_a - grand) ** 2))
    ss_as = n_b * float(np.sum((m_sa - m_s[:, None] - m_a[None, :] + grand) ** 2))
    effects: list[tuple[str, float, float, float, float, FloatArray]] = []
    if len(within) == 1:
        ss_as = ss_total - ss_a - n_a * float(np.sum((m_s - grand) ** 2))
        effects.append((within[0], ss_a, n_a - 1, ss_as, (n_a - 1) * (n - 1), _contrast_cov(wide)))
    else:
        ss_b = n * n_a * float(np.sum((m_b - grand) ** 2))
        ss_bs = n_a * float(np.sum((m_sb - m_s[:, None] - m_b[None, :] + grand) ** 2))
        ss_ab = n * float(np.sum((m_ab - m_a[:, None] - m_b[None, :] + grand) ** 2))
        resid = (y - m_sa[:, :, None] - m_sb[:, None, :] - m_ab[None] + m_s[:, None, None]
                 + m_a[None, :, None] + m_b[None, None, :] - grand)
        ss_abs = float(np.sum(resid**2))
        a_name, b_name = within
        effects += [
            (a_name, ss_a, n_a - 1, ss_as, (n_a - 1) * (n - 1), _contrast_cov(wide.T.groupby(level=0).mean().T)),
            (b_name, ss_b, n_b - 1, ss_bs, (n_b - 1) * (n - 1), _contrast_cov(wide.T.groupby(level=1).mean().T)),
            (f"{a_name} * {b_name}", ss_ab, (n_a - 1) * (n_b - 1), ss_abs, (n_a - 1) * (n_b - 1) * (n - 1),
             _contrast_cov(wide)),
        ]
    rows = []
    for effect, ss, df1, ss_err, df2, m in effects:
        f_val, p_unc, np2 = _f_test(ss, df1, ss_err, df2, ss_total, dv, effect)
        eps = gg_epsilon(m)
        eps_hf = hf_epsilon(eps, m.shape[0], n - 1)
        w, p_sph = mauchly(m, n - 1, k_total)
        rows.append({
            "effect": effect, "df1": float(df1), "df2": float(df2), "F": f_val, "p_unc": p_unc,
            "p_gg": _gg_p(f_val, df1, df2, eps), "eps": eps, "p_hf": _gg_p(f_val, df1, df2, eps_hf),
            "eps_hf": eps_hf, "np2": np2, "sphericity_W": w, "sphericity_p": p_sph,
        })
    return pd.DataFrame(rows)


def _mixed_anova(wide: pd.DataFrame, long: pd.DataFrame, dv: str, within: str, subject: str,
                 between: str) -> pd.DataFrame:
    """Split-plot ANOVA from sums of squares (AnovaRM has no between factor)."""
    y = wide.to_numpy(dtype=float)  # subjects × levels
    groups = wide.index.get_level_values(between).to_numpy()
    n, k = y.shape
    levels = pd.unique(groups)
    g = len(levels)
    if g < 2:
        raise StatsError(f"between factor {between!r} needs at least two groups")
    grand = y.mean()
    subj_means = y.mean(axis=1)
    ss_subj = k * np.sum((subj_means - grand) ** 2)
    ss_betw = sum(k * (groups == lv).sum() * (y[groups == lv].mean() - grand) ** 2 for lv in levels)
    ss_with = n * np.sum((y.mean(axis=0) - grand) ** 2)
    cell_means = np.vstack([y[groups == lv].mean(axis=0) for lv in levels])
    sizes = np.array([(groups == lv).sum() for lv in levels])
    ss_cells = np.sum(sizes[:, None] * (cell_means - grand) ** 2)
    ss_inter = ss_cells - ss_betw - ss_with
    ss_total = float(np.sum((y - grand) ** 2))
    ss_res_betw = ss_subj - ss_betw
    ss_res_with = ss_total - ss_subj - ss_with - ss_inter
    df_betw, df_with = g - 1, k - 1
    df_inter, df_res_betw = df_betw * df_with, n - g
    df_res_with = df_with * df_res_betw
    if df_res_betw <= 0:
        raise StatsError("mixed ANOVA needs more subjects than groups")
    resid = wide - wide.groupby(level=between).transform("mean")
    m = _contrast_cov(resid)
    eps = gg_epsilon(m)
    eps_hf = hf_epsilon(eps, m.shape[0], df_res_betw)
    w, p_sph = mauchly(m, df_res_betw, k)
    rows = []
    for effect, ss, df1, ss_err, df2, rm in [
        (between, ss_betw, df_betw, ss_res_betw, df_res_betw, False),
        (within, ss_with, df_with, ss_res_with, df_res_with, True),
        (f"{between} * {within}", ss_inter, df_inter, ss_res_with, df_res_with, True),
    ]:
        f_val, p_unc, np2 = _f_test(float(ss), df1, float(ss_err), df2, ss_total, dv, effect)
        rows.append({
            "effect": effect, "df1": float(df1), "df2": float(df2), "F": f_val, "p_unc": p_unc,
            "p_gg": _gg_p(f_val, df1, df2, eps) if rm else np.nan, "eps": eps if rm else np.nan,
            "p_hf": _gg_p(f_val, df1, df2, eps_hf) if rm else np.nan, "eps_hf": eps_hf if rm else np.nan,
            "np2": np2, "sphericity_W": w if rm else np.nan, "sphericity_p": p_sph if rm else np.nan,
        })
    return pd.DataFrame(rows)


def mixedlm_anova(
    data: pd.DataFrame, dv: str, within: Sequence[str], subject: str, between: str | None = None
) -> pd.DataFrame:
    """Linear mixed model (random intercept per subject) on every observation, Wald test per term.

    Args:
        data: long table (unbalanced is fine; rows with a missing ``dv`` are dropped).
        dv: dependent variable.
        within: one or two within factors.
        subject: subject column (the grouping of the random intercept).
        between: optional between factor.

    Returns:
        Rows of :data:`ANOVA_COLUMNS`: ``F`` = Wald χ²/df1, ``p_unc`` the χ² p, ``df2`` NaN.

    Raises:
        StatsError: the model cannot be fitted.
    """
    import warnings

    import statsmodels.formula.api as smf

    factors = [*within, *([between] if between else [])]
    d = data.dropna(subset=[dv, subject, *factors]).copy()
    names = {f: f"f{i}" for i, f in enumerate(factors)}
    d = d.rename(columns={**names, dv: "y", subject: "subj"})
    d["subj"] = d["subj"].astype(str)
    n_subj = d["subj"].nunique()
    if n_subj < 2:
        raise StatsError(f"a linear mixed model needs at least two subjects for its random intercept "
                         f"(found {n_subj})")
    if d["y"].nunique() < 2:
        raise StatsError(f"{dv!r} has no variance (every value is the same): no mixed-model test")
    terms = [f"C({names[f]})" for f in factors]
    rhs = " * ".join(terms)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fit = smf.mixedlm(f"y ~ {rhs}", d, groups=d["subj"]).fit(reml=True)
            wald = fit.wald_test_terms(scalar=True)
    except Exception as exc:  # statsmodels raises many kinds (singular matrix, ...)
        raise StatsError(f"MixedLM could not be fitted: {exc}") from None
    inverse = {f"C({v})": k for k, v in names.items()}
    rows = []
    for term, rec in wald.table.iterrows():
        if term == "Intercept":
            continue
        effect = " * ".join(inverse.get(p, p) for p in term.split(":"))
        chi2, df1 = float(rec["statistic"]), float(rec["df_constraint"])
        rows.append({"effect": effect, "df1": df1, "df2": np.nan, "F": chi2 / df1,
                     "p_unc": float(rec["pvalue"]), "p_gg": np.nan, "eps": np.nan, "p_hf": np.nan,
                     "eps_hf": np.nan, "np2": np.nan,
                     "sphericity_W": np.nan, "sphericity_p": np.nan})
    out = pd.DataFrame(rows)
    out["n_subjects"] = d["subj"].nunique()
    out["n_removed"] = 0
    out["removed_subjects"] = ""
    out["test"] = "linear mixed model (statsmodels MixedLM, random intercept), Wald χ² tests"
    return out[ANOVA_COLUMNS]


def anova_by(
    data: pd.DataFrame,
    by: Sequence[str],
    dv: str,
    within: str | Sequence[str],
    subject: str,
    between: str | None = None,
    model: Literal["anova", "mixedlm"] = "anova",
) -> tuple[pd.DataFrame, list[tuple[tuple[object, ...], str]]]:
    """Run :func:`rm_anova` separately for every combination of the ``by`` columns (scenarios).

    Args:
        data: long table.
        by: columns defining the scenarios (may be empty: one analysis of everything).
        dv, within, subject, between, model: as in :func:`rm_anova`.

    Returns:
        (table with the ``by`` columns first, failures as (scenario key, message)).
    """
    by = list(by)
    if not by:
        return rm_anova(data, dv, within, subject, between, model), []
    _check(data, by)
    parts, failures = [], []
    for key, part in data.groupby(by, observed=True, sort=True, dropna=False):
        key = key if isinstance(key, tuple) else (key,)
        try:
            res = rm_anova(part, dv, within, subject, between, model)
        except StatsError as exc:
            failures.append((key, exc.message))
            continue
        for col, val in zip(by, key, strict=True):
            res.insert(by.index(col), col, val)
        parts.append(res)
    table = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame(columns=[*by, *ANOVA_COLUMNS])
    return table, failures
