"""The results section's formatting (APA 7) by hand, and its figures drawn without pyplot."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sa_cli.report import results as R


def test_apa_lines_by_hand() -> None:
    row = {"df1": 2.0, "df2": 10.0, "F": 4.2112, "p_unc": 0.0467, "np2": 0.457, "eps": 0.8234,
           "sphericity_p": 0.30, "sphericity_W": 0.71, "p_gg": 0.061}
    assert R.apa_anova(row) == "F(2, 10) = 4.21, p = .047, ηp² = .46, GG ε = .82"
    # sphericity rejected: the GG-corrected p is added, with Mauchly's test
    assert R.apa_anova({**row, "sphericity_p": 0.012}) == (
        "F(2, 10) = 4.21, p = .047, ηp² = .46, GG ε = .82 (Mauchly W = .71, p = .012; GG-corrected p = .061)")
    assert R.apa_anova({**row, "sphericity_p": float("nan")}).endswith("(sphericity undefined; GG-corrected p = .061)")
    assert R.apa_anova({**row, "df1": 1.0, "eps": 1.0}) == "F(1, 10) = 4.21, p = .047, ηp² = .46"
    assert R.apa_anova({**row, "df2": float("nan"), "F": 3.0}) == "Wald χ²(2) = 6.00, p = .047 (linear mixed model)"
    assert R.apa_anova({**row, "F": float("nan")}) == "F(2, 10) not computed"
    assert [R.fmt_p(p) for p in (0.0004, 0.001, 0.04999, 0.9996)] == ["p < .001", "p = .001", "p = .050", "p > .999"]
    assert R.apa_friedman({"df": 2.0, "chi2": 7.0, "p": 0.0302, "kendall_w": 0.5833}) == (
        "χ²(2) = 7.00, p = .030, Kendall's W = .58")
    t = {"df": 5.0, "t": 3.1, "p_unc": 0.027, "p_corr": 0.054, "p_adjust": "holm", "cohen_dz": 1.266,
         "hedges_g": 1.5, "ci95_low": 0.52, "ci95_high": 2.1, "note": ""}
    assert R.apa_t(t) == "t(5) = 3.10, p = .027, Holm p = .054, d_z = 1.27, g = 1.50, 95% CI [0.52, 2.10]"
    assert R.apa_t({**t, "t": float("nan"), "note": "no variance (every difference is 0)"}) == (
        "t(5) not computed: no variance (every difference is 0)")


def test_posthoc_and_descriptives_tables() -> None:
    from sa_cli.stats.descriptives import describe
    from sa_cli.stats.posthoc import pairwise_ttests
    from sa_cli.stats.subjective import pairwise_wilcoxon

    df = pd.DataFrame({"s": np.repeat(np.arange(6), 3), "m": np.tile(["a", "b", "c"], 6),
                       "y": np.ravel([[1.0 + i, 3.0 + i * 1.1, 3.0 + i * 1.1] for i in range(6)])})
    table = R.posthoc_table(pairwise_ttests(df, "y", "m", "s", "holm"), pairwise_wilcoxon(df, "y", "m", "s", "holm"))
    assert list(table["pair"]) == ["a – b", "a – c", "b – c"]
    assert table.loc[2, "t"] == "n/a" and table.loc[2, "note"].startswith("no variance")
    assert table.loc[0, "p (W)"] == ".031"  # exact: 2/2⁶
    desc = describe(df, "y", ["m"])
    a = df.loc[df.m == "a", "y"]
    assert desc.loc[0, "mean"] == pytest.approx(a.mean()) and desc.loc[0, "iqr"] == pytest.approx(
        a.quantile(0.75) - a.quantile(0.25))
    half = 2.5705818366147395 * a.std() / np.sqrt(6)  # t(.975, 5)
    assert desc.loc[0, "ci95_high"] == pytest.approx(a.mean() + half)
    shown = R.descriptives_table(desc)
    assert list(shown.columns) == ["m", "n", "M", "SD", "95% CI", "Mdn", "IQR"]


def test_figures_show_every_subject(tmp_path) -> None:
    cells = pd.DataFrame({"subject": np.repeat(["s1", "s2", "s3"], 2), "c": ["x", "y"] * 3,
                          "v": [1.0, 2.0, 1.5, 2.5, 0.5, 3.0]})
    fig = R.fig_within(cells, [("v", "s")], "c", "subject", ["x", "y"])
    ax = fig.axes[0]
    lines = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == 2 and ln.get_marker() == "o"]
    assert len(lines) == 3  # one joined line per subject
    assert [t.get_text() for t in ax.get_xticklabels()] == ["x\nn = 3", "y\nn = 3"]
    paths = R.save_figure(fig, tmp_path, "f", formats=("png",))
    assert paths[0].stat().st_size > 1000
