"""Paired tests with too few pairs are NaN with a note, not W = 0 / p = 1 (docs/statistics.md, "Too few pairs")."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import scipy.stats

from sa_cli.errors import StatsError
from sa_cli.stats.posthoc import paired_contrast, pairwise_ttests, pairwise_ttests_wide
from sa_cli.stats.subjective import pairwise_wilcoxon, pairwise_wilcoxon_wide, wilcoxon_pair
from sa_cli.study import spec  # not `import TestsSpec`: pytest would try to collect it
from sa_cli.study.analysis import analyze_table


def test_scipy_accepts_one_pair():
    """The reason for our rule: scipy gives one pair W = 0, p = 1 (it refuses only n = 0)."""
    res = scipy.stats.wilcoxon([1.0], [0.0], method="exact")
    assert (float(res.statistic), float(res.pvalue)) == (0.0, 1.0)


@pytest.mark.parametrize("x,y,note", [
    ([3.0], [1.0], "n = 1: too few pairs"),
    ([], [], "n = 0: too few pairs"),
    ([3.0, 2.0], [1.0, 2.0], "n = 2, 1 non-zero difference: too few pairs"),
])
def test_wilcoxon_pair_too_few(x, y, note):
    w, p, rbc, got = wilcoxon_pair(np.array(x), np.array(y))
    assert np.isnan(w) and np.isnan(p) and np.isnan(rbc)
    assert got == note


def test_wilcoxon_pair_two_pairs_is_tested():
    # d = (2, 1): ranks 2, 1, both positive → W = min(3, 0) = 0, exact two-sided p = 2 · 1/2² = 0.5.
    w, p, rbc, note = wilcoxon_pair(np.array([3.0, 2.0]), np.array([1.0, 1.0]))
    assert (w, p, rbc, note) == (0.0, 0.5, 1.0, "")


def test_paired_contrast_one_pair():
    row = paired_contrast(np.array([2.0]), np.array([1.0]), "m", "a", "b")
    assert row["note"] == "n = 1: too few pairs"
    assert np.isnan(row["t"]) and np.isnan(row["p_unc"]) and row["diff"] == 1.0


def _long(values: dict[str, dict[str, float]]) -> pd.DataFrame:
    return pd.DataFrame([{"subject": s, "method": m, "y": v} for s, row in values.items() for m, v in row.items()])


def test_pairwise_wilcoxon_one_complete_subject():
    # s2 lacks b: listwise deletion leaves one pair.
    d = _long({"s1": {"a": 3.0, "b": 1.0}, "s2": {"a": 2.0}})
    out = pairwise_wilcoxon(d, "y", "method", "subject")
    r = out.iloc[0]
    assert r["n"] == 1 and r["note"] == "n = 1: too few pairs"
    assert np.isnan(r["W"]) and np.isnan(r["p_unc"]) and np.isnan(r["p_corr"]) and r["stars"] == ""
    assert r["removed_subjects"] == "s2"


def test_pairwise_ttests_one_level_is_a_stats_error():
    d = _long({"s1": {"a": 1.0}, "s2": {"a": 2.0}, "s3": {"a": 4.0}})
    with pytest.raises(StatsError, match="at least two levels of 'method'"):
        pairwise_ttests(d, "y", "method", "subject")
    with pytest.raises(StatsError, match="no pairs"):
        pairwise_ttests_wide(pd.DataFrame({"a": [1.0, 2.0], "b": [2.0, 4.0]}), "method", pairs=[])


def test_study_core_one_subject_per_cell():
    """`sa study analyze`'s core: one subject → Wilcoxon rows NaN with the note, t-tests a note, no crash."""
    trials = pd.DataFrame({"subject": ["s1"] * 4, "method": ["a", "a", "b", "b"], "y": [3.0, 5.0, 1.0, 2.0]})
    res = analyze_table(trials, ["y"], spec.DesignSpec(subject="subject", within=("method",)),
                        spec.TestsSpec(anova=False, posthoc="holm", nonparametric=True))
    m = res.metrics["y"]
    assert m.posthoc is None
    assert any(w.startswith("post-hoc t-tests: fewer than two subjects") for w in m.warnings)
    assert m.wilcoxon is not None and len(m.wilcoxon) == 1
    r = m.wilcoxon.iloc[0]
    assert r["n"] == 1 and r["note"] == "n = 1: too few pairs" and np.isnan(r["W"]) and np.isnan(r["p_unc"])
    # the cell mean is still reported: a = (3 + 5)/2, b = (1 + 2)/2
    assert (r["median_a"], r["median_b"]) == (4.0, 1.5)


def test_wide_wilcoxon_two_subjects_matches_scipy():
    wide = pd.DataFrame({"a": [3.0, 2.0, 7.0], "b": [1.0, 1.5, 2.0]}, index=["s1", "s2", "s3"])
    r = pairwise_wilcoxon_wide(wide, "method", "none").iloc[0]
    ref = scipy.stats.wilcoxon(wide["a"], wide["b"], method="exact")
    assert r["W"] == float(ref.statistic) and r["p_unc"] == pytest.approx(float(ref.pvalue), abs=1e-12)
    assert r["p_unc"] == pytest.approx(2 / 2**3)
