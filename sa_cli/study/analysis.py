"""Trial table → subject × cell aggregates → tests: the one analysis path of every study.

:func:`analyze_table` takes a tidy trial table (one row per trial: the subject, the design's factor
columns, one column per metric) and a design, and returns every number a results section reports:
descriptives per cell, the repeated-measures (or mixed) ANOVA with Mauchly, GG / HF ε and partial η²,
paired post-hoc t-tests with effect sizes and CIs, Friedman and Wilcoxon signed-rank tests, and the
learning effect over blocks. All maths is :mod:`sa_cli.stats`; nothing here reads or writes files.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from sa_cli.errors import StatsError
from sa_cli.stats.anova import StatsWarning, anova_by, rm_anova
from sa_cli.stats.cells import aggregate_by
from sa_cli.stats.descriptives import describe_values
from sa_cli.stats.posthoc import pairwise_ttests, pairwise_ttests_wide
from sa_cli.stats.subjective import friedman_wide, pairwise_wilcoxon_wide
from sa_cli.study.spec import DesignSpec, TestsSpec


@dataclass
class MetricResult:
    """Everything reported for one metric (or questionnaire score)."""

    name: str
    pooled: dict[str, dict[str, float]]  # {"median"|"mean"|"n": {level: value}} over trials, first within factor
    descriptives: pd.DataFrame  # per cell of the subject × cell aggregates
    anova: pd.DataFrame | None = None
    friedman: dict[str, Any] | None = None
    posthoc: pd.DataFrame | None = None
    wilcoxon: pd.DataFrame | None = None
    blocks: pd.DataFrame | None = None  # descriptives per block × first within factor
    warnings: list[str] = field(default_factory=list)

    def main_effect(self, factor: str) -> dict[str, Any] | None:
        """The ANOVA row of ``factor`` as a dict (None when there is no ANOVA)."""
        if self.anova is None or self.anova.empty:
            return None
        rows = self.anova[self.anova["effect"] == factor]
        return rows.iloc[0].to_dict() if len(rows) else None


@dataclass
class StudyResults:
    """The analysis of a trial table: per-metric results and the subject × cell table."""

    design: DesignSpec
    tests: TestsSpec
    cells: pd.DataFrame
    metrics: dict[str, MetricResult]
    n_trials: int
    n_subjects: int
    warnings: list[str] = field(default_factory=list)


def level_order(values: pd.Series, declared: Sequence[Any] | None) -> list[str]:
    """Levels in the declared order (then any others sorted), as strings."""
    present = [str(v) for v in pd.unique(values.dropna().astype(str))]
    order = [str(v) for v in declared] if declared else []
    return [v for v in order if v in present] + sorted(v for v in present if v not in order)


def with_levels(data: pd.DataFrame, design: DesignSpec) -> pd.DataFrame:
    """The factor columns as ordered categoricals (declared order), the subject as string."""
    out = data.copy()
    out[design.subject] = out[design.subject].astype(str)
    for f in design.factors:
        if f in out.columns:
            out[f] = pd.Categorical(out[f].astype(str), categories=level_order(out[f], design.levels.get(f)),
                                    ordered=True)
    return out


def aggregate_cells(trials: pd.DataFrame, metrics: Sequence[str], design: DesignSpec,
                    by: Sequence[str] = ()) -> pd.DataFrame:
    """One row per subject × cell: the ``design.aggregate`` of each metric over the cell's trials.

    The cell is the design's within factors (with the block when ``block_as = "factor"``) and the between
    factor; blocks and trials are otherwise averaged together. NaN trials are left out of each metric;
    ``n_trials`` counts every trial of the cell. ``by`` names scenario columns kept as separate cells (the
    chapter-6 analysis: group, interface, change of intent), after the subject.
    """
    return aggregate_by(trials, metrics, [design.subject, *by, *design.between, *design.test_within],
                        design.aggregate)


@dataclass
class CellTests:
    """The tests of one metric on subject × cell aggregates, per scenario (:func:`test_cells`)."""

    anova: pd.DataFrame  # the ``by`` columns, then :data:`sa_cli.stats.anova.ANOVA_COLUMNS`
    posthoc: list[pd.DataFrame]  # per scenario: the ``by`` columns appended to the pairwise t-tests
    failures: list[tuple[tuple, str]]  # (scenario key, why its ANOVA could not run)


def test_cells(cells: pd.DataFrame, metric: str, design: DesignSpec, padjust: str = "holm",
               by: Sequence[str] = (), posthoc: bool = True) -> CellTests:
    """Repeated-measures (or mixed) ANOVA and paired post-hoc t-tests of ``metric`` per scenario.

    The one home of "subject × cell aggregates → tests" shared by `sa study analyze` (``by`` empty) and
    `sa stats summarize` (``by`` = the chapter-6 scenario columns). With ``by`` empty a failing test raises;
    otherwise a scenario whose ANOVA fails is listed in ``failures`` and one whose post-hoc tests fail
    (fewer than two levels or complete subjects) has no post-hoc table.

    Args:
        cells: one row per subject × cell (:func:`aggregate_cells`).
        metric: the column tested.
        design: subject, within factors (one or two), between factor (at most one).
        padjust: ``holm``, ``bonferroni`` or ``none`` over the pairs of the first within factor.
        by: scenario columns analysed separately.
        posthoc: whether to run the pairwise t-tests (first within factor; one within factor only).

    Raises:
        StatsError: ``by`` empty and the ANOVA or the post-hoc tests cannot run.
    """
    within = design.test_within if len(design.test_within) > 1 else design.test_within[0]
    between = design.between[0] if design.between else None
    by = list(by)
    table, failures = anova_by(cells, by, metric, within, design.subject, between)
    posts: list[pd.DataFrame] = []
    if posthoc and isinstance(within, str):
        d = cells.dropna(subset=[metric])
        parts = d.groupby(by, observed=True, sort=True) if by else [((), d)]
        for key, part in parts:
            key = key if isinstance(key, tuple) else (key,)
            if by and part[within].nunique() < 2:
                continue
            try:
                ph = pairwise_ttests(part, metric, within, design.subject, padjust=padjust)  # type: ignore[arg-type]
            except StatsError:
                if not by:
                    raise
                continue
            for col, val in zip(by, key, strict=True):
                ph[col] = val
            posts.append(ph)
    return CellTests(table, posts, failures)


def _pooled(trials: pd.DataFrame, metric: str, groups: dict[Any, np.ndarray]) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {"median": {}, "mean": {}, "n": {}}
    values = trials[metric].to_numpy(float)
    for level, idx in groups.items():
        v = values[idx]
        v = v[np.isfinite(v)]
        out["median"][str(level)] = float(np.median(v)) if v.size else float("nan")
        out["mean"][str(level)] = float(v.mean()) if v.size else float("nan")
        out["n"][str(level)] = int(v.size)
    return out


def _run(what: str, fn: Any, notes: list[str], *args: Any, **kwargs: Any) -> Any:
    """Call a test; a StatsError or StatsWarning becomes one note instead of a crash or a warning storm."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            out = fn(*args, **kwargs)
        except StatsError as exc:
            notes.append(f"{what}: {exc.message}")
            return None
    seen = set()
    for w in caught:
        if issubclass(w.category, StatsWarning) and str(w.message) not in seen:
            seen.add(str(w.message))
            notes.append(f"{what}: {w.message}")
    return out


def _describe_groups(values: np.ndarray, groups: dict[Any, np.ndarray], keys: Sequence[str],
                     n_trials: dict[Any, int] | None = None) -> pd.DataFrame:
    rows = []
    for key, idx in groups.items():
        key = key if isinstance(key, tuple) else (key,)
        row: dict[str, object] = dict(zip(keys, map(str, key), strict=True))
        if n_trials is not None:
            row["n_trials"] = int(n_trials.get(key if len(key) > 1 else key[0], 0))
        rows.append({**row, **describe_values(values[idx])})
    return pd.DataFrame(rows)


@dataclass
class _Prepared:
    """Groupings computed once for every metric of a trial table."""

    data: pd.DataFrame
    cells: pd.DataFrame
    level_groups: dict[Any, np.ndarray]  # trials of each level of the first within factor
    cell_groups: dict[Any, np.ndarray]  # rows of `cells` per cell (between × within)
    trial_counts: pd.DataFrame  # non-NaN trials per cell and metric
    blocks: pd.DataFrame | None  # subject × block × first-factor aggregates
    block_groups: dict[Any, np.ndarray] | None


def analyze_metric(prep: _Prepared, metric: str, design: DesignSpec, tests: TestsSpec,
                   parametric: bool = True) -> MetricResult:
    """Descriptives and tests of one metric (see :func:`analyze_table`)."""
    first = design.within[0]
    subject = design.subject
    test_within = design.test_within
    between = design.between[0] if design.between else None
    notes: list[str] = []
    cells = prep.cells
    desc_keys = [*design.between, *test_within]
    counts = prep.trial_counts[metric].to_dict()
    desc = _describe_groups(cells[metric].to_numpy(float), prep.cell_groups, desc_keys, counts)
    res = MetricResult(metric, _pooled(prep.data, metric, prep.level_groups), desc)
    wide = cells.set_index([subject, *design.between, *test_within])[metric].unstack(test_within)
    if tests.anova and parametric:
        if design.missing_cells == "mixedlm":
            res.anova = _run("mixed model", rm_anova, notes, prep.data, metric,
                             test_within if len(test_within) > 1 else first, subject, between, model="mixedlm")
        else:
            tested = _run("ANOVA", test_cells, notes, cells, metric, design, posthoc=False)
            res.anova = None if tested is None else tested.anova
        if res.anova is not None:
            removed = res.anova.attrs.get("removed_subjects") or [
                s for s in str(res.anova["removed_subjects"].iloc[0]).split(",") if s]
            if removed:
                notes.append(f"listwise deletion removed subject(s) {', '.join(map(str, removed))} (a cell without "
                             f"any {metric} value); design.missing_cells = \"mixedlm\" keeps them")
            for _, r in res.anova.iterrows():
                if r["df1"] > 1 and np.isfinite(r["F"]) and not np.isfinite(r["sphericity_p"]) \
                        and np.isfinite(r["eps"]):
                    notes.append(f"{r['effect']}: sphericity undefined (Mauchly's test needs more subjects than "
                                 "levels); read the Greenhouse–Geisser corrected p")
    one_way = wide.T.groupby(level=first, observed=True, sort=False).mean().T if len(test_within) > 1 else wide
    one_way = one_way.droplevel(list(range(1, one_way.index.nlevels))) if one_way.index.nlevels > 1 else one_way
    n_complete = int(one_way.dropna().shape[0])
    if tests.posthoc != "none" and parametric:
        res.posthoc = _run("post-hoc t-tests", pairwise_ttests_wide, notes, one_way, first, tests.posthoc)
    if tests.nonparametric:
        res.friedman = _run("Friedman", friedman_wide, notes, one_way, first)
        if tests.posthoc != "none":
            res.wilcoxon = _run("Wilcoxon", pairwise_wilcoxon_wide, notes, one_way, first, tests.posthoc)
    if 0 < n_complete < tests.min_n:
        notes.append(f"only {n_complete} subject(s) with every level of {first} (fewer than {tests.min_n}): the "
                     "tests have little power and normality cannot be checked")
    if prep.blocks is not None and prep.block_groups is not None:
        res.blocks = _describe_groups(prep.blocks[metric].to_numpy(float), prep.block_groups, [design.block, first])
    res.warnings = notes
    return res


def analyze_table(trials: pd.DataFrame, metrics: Sequence[str], design: DesignSpec,
                  tests: TestsSpec | None = None, tested: Sequence[str] | None = None,
                  parametric: bool = True) -> StudyResults:
    """The whole analysis of a trial table.

    Args:
        trials: one row per trial: ``design.subject``, the design's factor columns, one column per metric.
        metrics: the metric columns to aggregate (``cells``).
        design: subject, within / between factors, block handling, aggregation, missing-cell policy.
        tests: which tests (default: all, Holm post-hoc).
        tested: the metrics to test (default: all of ``metrics``).
        parametric: False for ordinal data (Likert): no ANOVA and no t-tests, only Friedman and Wilcoxon.

    Returns:
        :class:`StudyResults`: ``cells`` (subject × cell aggregates) and one :class:`MetricResult` per
        tested metric.

    Raises:
        StatsError: missing columns or no trials.
    """
    tests = tests or TestsSpec()
    missing = [c for c in [design.subject, *design.factors, *metrics] if c not in trials.columns]
    if missing:
        raise StatsError(f"trial table lacks column(s): {', '.join(missing)}")
    if trials.empty:
        raise StatsError("no trials to analyse")
    data = with_levels(trials, design)
    for m in metrics:
        data[m] = pd.to_numeric(data[m], errors="coerce").astype(float)
    cells = aggregate_cells(data, metrics, design)
    keys = [*design.between, *design.test_within]
    first = design.within[0]
    blocks = block_groups = None
    if design.block and design.block in data.columns:
        blocks = data.groupby([design.subject, design.block, first], observed=True, as_index=False)[
            list(metrics)].agg(design.aggregate)
        block_groups = blocks.groupby([design.block, first], observed=True, sort=True).indices
    prep = _Prepared(
        data, cells,
        data.groupby(first, observed=True, sort=True).indices,
        cells.groupby(keys if len(keys) > 1 else keys[0], observed=True, sort=True).indices,
        data.groupby(keys if len(keys) > 1 else keys[0], observed=True, sort=True)[list(metrics)].count(),
        blocks, block_groups,
    )
    out = StudyResults(design, tests, cells, {}, int(len(data)), int(data[design.subject].nunique()))
    for m in tested if tested is not None else metrics:
        out.metrics[m] = analyze_metric(prep, m, design, tests, parametric)
    return out
