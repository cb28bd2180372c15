"""Post-hoc tests agree with pingouin to 1e-6; stars and corrections by hand."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import scipy.stats

from sa_cli.errors import StatsError
from sa_cli.stats.posthoc import adjust_pvalues, pairwise_ttests, stars, welch_ttest
from sa_cli.stats.subjective import likert_summary, likert_wilcoxon, wilcoxon_method

pg = pytest.importorskip("pingouin")


def _compare(ours: pd.DataFrame, ref: pd.DataFrame) -> None:
    assert len(ours) == len(ref)
    for (_, o), (_, r) in zip(ours.iterrows(), ref.iterrows(), strict=True):
        assert (o["a"], o["b"]) == (r["A"], r["B"])
        assert o["t"] == pytest.approx(r["T"], rel=1e-6, abs=1e-6)
        assert o["df"] == r["dof"]
        assert o["p_unc"] == pytest.approx(r["p_unc"], rel=1e-6, abs=1e-9)
        ref_corr = r["p_corr"] if "p_corr" in r else r["p_unc"]  # pingouin omits it for one pair
        assert o["p_corr"] == pytest.approx(ref_corr, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize("padjust,pg_name", [("bonferroni", "bonf"), ("holm", "holm")])
@pytest.mark.parametrize("name,dv,within,subject", [
    ("mixed_anova", "Scores", "Time", "Subject"),
    ("rm_anova", "DesireToKill", "Disgustingness", "Subject"),
])
def test_pairwise_against_pingouin(padjust, pg_name, name, dv, within, subject):
    df = pg.read_dataset(name)
    if name == "rm_anova":  # pingouin wants one value per cell
        df = df.groupby([subject, within], as_index=False)[dv].mean()
    ours = pairwise_ttests(df, dv, within, subject, padjust=padjust)
    ref = pg.pairwise_tests(df, dv=dv, within=within, subject=subject, padjust=pg_name)
    _compare(ours, ref)


@pytest.mark.parametrize("seed", range(4))
def test_pairwise_random(seed):
    rng = np.random.default_rng(seed)
    n, k = 11, 4
    df = pd.DataFrame({"subject": np.repeat(np.arange(n), k), "method": np.tile(list("ABCD"), n),
                       "y": rng.normal(size=n * k) + np.tile([0, 0.5, 1.0, 1.2], n)})
    for padjust, pg_name in [("bonferroni", "bonf"), ("holm", "holm")]:
        _compare(pairwise_ttests(df, "y", "method", "subject", padjust),
                 pg.pairwise_tests(df, dv="y", within="method", subject="subject", padjust=pg_name))


def test_pairwise_listwise_deletion_named():
    df = pd.DataFrame({"s": [1, 1, 2, 2, 3, 3, 4], "m": ["a", "b"] * 3 + ["a"],
                       "y": [1.0, 2.0, 2.0, 4.0, 3.0, 3.5, 9.0]})
    out = pairwise_ttests(df, "y", "m", "s")
    assert out.loc[0, "n"] == 3 and out.loc[0, "removed_subjects"] == "4"
    # by hand: d = a - b = (-1, -2, -0.5); mean -7/6; sd = sqrt(((1/6)^2 + (5/6)^2 + (2/3)^2)/2)
    d = np.array([-1, -2, -0.5])
    assert out.loc[0, "t"] == pytest.approx(d.mean() / (d.std(ddof=1) / np.sqrt(3)))


def test_welch_against_pingouin():
    df = pg.read_dataset("mixed_anova")
    ours = welch_ttest(df, "Scores", "Group", "Subject")
    means = df.groupby(["Group", "Subject"], as_index=False)["Scores"].mean()
    ref = pg.ttest(means.loc[means.Group == "Control", "Scores"], means.loc[means.Group == "Meditation", "Scores"],
                   correction=True)
    assert ours.loc[0, "t"] == pytest.approx(ref["T"].iloc[0], rel=1e-6)
    assert ours.loc[0, "df"] == pytest.approx(ref["dof"].iloc[0], rel=1e-6)
    assert ours.loc[0, "p_unc"] == pytest.approx(ref["p_val"].iloc[0] if "p_val" in ref else ref["p-val"].iloc[0],
                                                 rel=1e-6)
    with pytest.raises(StatsError, match="two levels"):
        welch_ttest(df, "Scores", "Time")


def test_stars_and_corrections_by_hand():
    assert [stars(p) for p in (0.0005, 0.001, 0.009, 0.04, 0.05, float("nan"))] == ["***", "**", "**", "*", "ns", ""]
    p = [0.01, 0.04, 0.03]
    assert adjust_pvalues(p, "bonferroni") == pytest.approx([0.03, 0.12, 0.09])
    # Holm: sorted 0.01·3 = 0.03, 0.03·2 = 0.06, 0.04·1 → max(0.06, 0.04) = 0.06
    assert adjust_pvalues(p, "holm") == pytest.approx([0.03, 0.06, 0.06])
    with pytest.raises(StatsError):
        adjust_pvalues(p, "sidak")  # type: ignore[arg-type]


def test_likert_summary_and_wilcoxon():
    rng = np.random.default_rng(5)
    n = 12
    df = pd.DataFrame({"subject": np.repeat(np.arange(n), 3), "assistance": np.tile(["rbii1", "rbii2", "teleop"], n),
                       "question": "helpful"})
    df["answer"] = np.clip(np.round(rng.normal(4, 1, size=len(df)) + np.tile([0.5, 1.5, -1], n)), 1, 7)
    summary = likert_summary(df)
    tele = df.loc[df.assistance == "teleop", "answer"]
    row = summary[summary.assistance == "teleop"].iloc[0]
    assert row["median"] == tele.median() and row["mean"] == pytest.approx(tele.mean())
    assert row["sd"] == pytest.approx(tele.std(ddof=1)) and row["n"] == n
    out = likert_wilcoxon(df)
    assert len(out) == 3
    for _, r in out.iterrows():
        x = df.loc[df.assistance == r["a"], "answer"].to_numpy()
        y = df.loc[df.assistance == r["b"], "answer"].to_numpy()
        ref = pg.wilcoxon(x, y, method=wilcoxon_method(x - y))
        assert r["W"] == pytest.approx(ref["W_val"].iloc[0] if "W_val" in ref else ref["W-val"].iloc[0])
        assert r["p_unc"] == pytest.approx(ref["p_val"].iloc[0] if "p_val" in ref else ref["p-val"].iloc[0],
                                           rel=1e-6)
    assert out["p_corr"].tolist() == pytest.approx(np.minimum(out["p_unc"] * 3, 1).tolist())
    # exact without ties; with ties the normal approximation
    assert wilcoxon_method(np.array([1.0, -2.0, 3.0])) == "exact"
    assert wilcoxon_method(np.array([1.0, 1.0, 3.0])) == "approx"
    assert wilcoxon_method(np.array([0.0, 1.0, 3.0])) == "approx"


@pytest.mark.parametrize("padjust,pg_name", [("bonferroni", "bonf"), ("holm", "holm")])
@pytest.mark.parametrize("seed", range(3))
def test_simple_effects_against_pingouin(padjust, pg_name, seed):
    """The A * B rows of pingouin's two-way within pairwise_tests: per level of A, pairs of B, one family."""
    from sa_cli.stats.posthoc import simple_effects_ttests

    rng = np.random.default_rng(seed)
    rows = [{"subject": s, "method": m, "trial_type": t,
             "y": rng.normal() + 0.8 * (m == "rbii2") + 0.6 * (m == "memory") * (t == "change")}
            for s in range(9) for m in ("memory", "rbii1", "rbii2") for t in ("change", "fixed")]
    df = pd.DataFrame(rows)
    for within in (["trial_type", "method"], ["method", "trial_type"]):
        ours = simple_effects_ttests(df, "y", within, "subject", padjust)
        ref = pg.pairwise_tests(df, dv="y", within=within, subject="subject", padjust=pg_name)
        ref = ref[ref["Contrast"] == f"{within[0]} * {within[1]}"].reset_index(drop=True)
        assert list(ours["at"]) == list(ref[within[0]])
        assert (ours["contrast"] == f"{within[0]} * {within[1]}").all()
        _compare(ours, ref)


def test_simple_effects_listwise_and_errors():
    from sa_cli.stats.posthoc import simple_effects_ttests

    df = pd.DataFrame({"s": np.repeat([1, 2, 3, 4], 4), "A": np.tile(["x", "x", "y", "y"], 4),
                       "B": np.tile(["p", "q"], 8), "v": np.arange(16, dtype=float) ** 1.5})
    df = df[~((df.s == 4) & (df.A == "y") & (df.B == "q"))]  # subject 4 misses one cell: out of every test
    out = simple_effects_ttests(df, "v", ["A", "B"], "s", "bonferroni")
    assert list(out["at"]) == ["x", "y"] and (out["n"] == 3).all() and (out["removed_subjects"] == "4").all()
    # by hand at A = x: d = v(p) − v(q) for subjects 1..3 from v = k^1.5, k = 4(s−1) + {0, 1}
    k = np.array([0, 4, 8])
    d = k ** 1.5 - (k + 1) ** 1.5
    assert out.loc[0, "t"] == pytest.approx(d.mean() / (d.std(ddof=1) / np.sqrt(3)))
    assert out.loc[0, "p_corr"] == pytest.approx(min(1.0, 2 * out.loc[0, "p_unc"]))
    with pytest.raises(StatsError, match="two within factors"):
        simple_effects_ttests(df, "v", ["A"], "s")


def test_cli_two_within_factors_posthoc_has_simple_effects(tmp_path, capsys):
    import json

    from sa_cli.cli import main

    rng = np.random.default_rng(5)
    df = pd.DataFrame([{"subject": s, "method": m, "trial_type": t, "y": rng.normal() + (m == "rbii2")}
                       for s in range(8) for m in ("memory", "rbii1", "rbii2") for t in ("change", "fixed")])
    path = tmp_path / "t.csv"
    df.to_csv(path, index=False)
    with pytest.raises(SystemExit) as exc:
        main(["stats", "anova", str(path), "--dv", "y", "--within", "method,trial_type", "--subject", "subject",
              "--posthoc", "holm", "--json"])
    assert exc.value.code in (0, None)
    rows = json.loads(capsys.readouterr().out)["posthoc"]
    counts = pd.Series([r["contrast"] for r in rows]).value_counts().to_dict()
    assert counts == {"method": 3, "trial_type": 1, "method * trial_type": 3, "trial_type * method": 6}
    ref = pg.pairwise_tests(df, dv="y", within=["trial_type", "method"], subject="subject", padjust="holm")
    ref = ref[ref["Contrast"] == "trial_type * method"]
    ours = [r for r in rows if r["contrast"] == "trial_type * method"]
    np.testing.assert_allclose([r["p_corr"] for r in ours], ref["p_corr"], rtol=1e-6)
    assert [r["at"] for r in ours] == list(ref["trial_type"])


@pytest.mark.parametrize("seed", range(3))
def test_paired_effect_sizes_and_ci_against_pingouin(seed):
    rng = np.random.default_rng(40 + seed)
    n = 9 + seed
    df = pd.DataFrame({"subject": np.repeat(np.arange(n), 3), "m": np.tile(["a", "b", "c"], n),
                       "y": rng.normal(size=3 * n) + np.tile([0, 0.7, 1.1], n)})
    ours = pairwise_ttests(df, "y", "m", "subject")
    ref = pg.pairwise_tests(df, dv="y", within="m", subject="subject", padjust="bonf", effsize="hedges")
    for (_, o), (_, r) in zip(ours.iterrows(), ref.iterrows(), strict=True):
        assert o["hedges_g"] == pytest.approx(r["hedges"], rel=1e-6)
        x = df.loc[df.m == o["a"], "y"].to_numpy()
        y = df.loc[df.m == o["b"], "y"].to_numpy()
        tt = pg.ttest(x, y, paired=True)
        ci = tt["CI95"].iloc[0] if "CI95" in tt else tt["CI95%"].iloc[0]
        assert [o["ci95_low"], o["ci95_high"]] == pytest.approx(list(ci), abs=0.006)  # pingouin rounds to 2 dp
        assert o["cohen_dz"] == pytest.approx((x - y).mean() / (x - y).std(ddof=1))
    # the CI by hand: mean ± t(.975, n−1)·sd/√n
    d = df.loc[df.m == "a", "y"].to_numpy() - df.loc[df.m == "b", "y"].to_numpy()
    half = scipy.stats.t.ppf(0.975, n - 1) * d.std(ddof=1) / np.sqrt(n)
    assert ours.loc[0, "ci95_low"] == pytest.approx(d.mean() - half)


def test_zero_variance_pair_is_marked_not_a_crash():
    import warnings

    # every subject made exactly the same count in a and b; c differs
    df = pd.DataFrame({"s": np.repeat(np.arange(6), 3), "m": np.tile(["a", "b", "c"], 6),
                       "y": np.ravel([[2, 2, 3 + i % 2] for i in range(6)]).astype(float)})
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning storm
        out = pairwise_ttests(df, "y", "m", "s", padjust="holm")
    row = out[(out.a == "a") & (out.b == "b")].iloc[0]
    assert row["note"].startswith("no variance") and np.isnan(row["t"]) and np.isnan(row["p_unc"])
    assert np.isnan(row["p_corr"]) and row["stars"] == ""
    # the other two pairs form the Holm family of two
    ok = out[out.note == ""]
    assert len(ok) == 2 and ok["p_corr"].max() <= 1
    from sa_cli.stats.subjective import friedman, pairwise_wilcoxon

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        wil = pairwise_wilcoxon(df, "y", "m", "s")
    r = wil[(wil.a == "a") & (wil.b == "b")].iloc[0]
    assert r["note"].startswith("no variance") and np.isnan(r["W"])
    flat = friedman(df.assign(y=1.0), "y", "m", "s")
    assert np.isnan(flat["chi2"]) and flat["note"].startswith("no variance")


@pytest.mark.parametrize("seed", range(4))
def test_friedman_against_pingouin_and_scipy(seed):
    from sa_cli.stats.subjective import friedman

    rng = np.random.default_rng(seed)
    n, k = 8 + seed, 3 + seed % 2
    y = rng.integers(1, 6, size=(n, k)).astype(float)  # ordinal answers: many ties
    df = pd.DataFrame({"s": np.repeat(np.arange(n), k), "m": np.tile([f"l{j}" for j in range(k)], n),
                       "y": y.ravel()})
    ours = friedman(df, "y", "m", "s")
    ref = pg.friedman(df, dv="y", within="m", subject="s")
    assert ours["chi2"] == pytest.approx(ref["Q"].iloc[0], rel=1e-9)
    assert ours["p"] == pytest.approx(ref["p_unc"].iloc[0] if "p_unc" in ref else ref["p-unc"].iloc[0], rel=1e-9)
    assert ours["kendall_w"] == pytest.approx(ref["W"].iloc[0], rel=1e-9)
    sp = scipy.stats.friedmanchisquare(*y.T)
    assert ours["chi2"] == pytest.approx(sp.statistic, rel=1e-9) and ours["p"] == pytest.approx(sp.pvalue, rel=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_pairwise_wilcoxon_against_pingouin(seed):
    from sa_cli.stats.subjective import pairwise_wilcoxon

    rng = np.random.default_rng(70 + seed)
    n = 7 + 3 * seed
    df = pd.DataFrame({"s": np.repeat(np.arange(n), 3), "m": np.tile(["a", "b", "c"], n),
                       "y": np.round(rng.normal(size=3 * n) * 2 + np.tile([0, 1, 2], n))})
    ours = pairwise_wilcoxon(df, "y", "m", "s", padjust="holm")
    assert "ties share average ranks" in ours.loc[0, "test"]
    for _, o in ours.iterrows():
        x = df.loc[df.m == o["a"], "y"].to_numpy()
        y = df.loc[df.m == o["b"], "y"].to_numpy()
        ref = pg.wilcoxon(x, y, method=wilcoxon_method(x - y))
        assert o["W"] == pytest.approx(ref["W_val"].iloc[0] if "W_val" in ref else ref["W-val"].iloc[0])
        assert o["p_unc"] == pytest.approx(ref["p_val"].iloc[0] if "p_val" in ref else ref["p-val"].iloc[0],
                                           rel=1e-9)
        assert o["rbc"] == pytest.approx(ref["RBC"].iloc[0], rel=1e-9)
    assert list(ours["p_corr"]) == pytest.approx(list(adjust_pvalues(ours["p_unc"], "holm")))


def test_pairwise_one_level_is_a_clear_error():
    """One level left (e.g. one assistance in a scenario): a StatsError the callers catch, not KeyError."""
    df = pd.DataFrame({"subject": [1, 2, 3], "method": ["a"] * 3, "y": [1.0, 2.0, 4.0]})
    with pytest.raises(StatsError, match=r"at least two levels of 'method' \(found a\)"):
        pairwise_ttests(df, "y", "method", "subject")
    # a second level without any value is left out, which leaves one level too
    df2 = pd.concat([df, df.assign(method="b", y=np.nan)], ignore_index=True)
    with pytest.raises(StatsError, match="at least two levels"):
        pairwise_ttests(df2, "y", "method", "subject")
