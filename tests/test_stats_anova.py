"""ANOVA agrees with pingouin (an independent implementation) to 1e-6."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import scipy.stats

from sa_cli.errors import StatsError
from sa_cli.stats.anova import anova_by, gg_epsilon, mauchly, rm_anova

pg = pytest.importorskip("pingouin")

TOL = 1e-6


def _close(a: float, b: float) -> None:
    if np.isnan(b):
        assert np.isnan(a)
    else:
        assert a == pytest.approx(b, abs=TOL, rel=TOL)


def _compare_within(ours: pd.DataFrame, ref: pd.DataFrame) -> None:
    assert len(ours) == len(ref)
    for (_, o), (_, r) in zip(ours.iterrows(), ref.iterrows(), strict=True):
        assert o["df1"] == r["ddof1"] and o["df2"] == r["ddof2"]
        for mine, theirs in [("F", "F"), ("p_unc", "p_unc"), ("np2", "np2"), ("eps", "eps")]:
            _close(o[mine], r[theirs])
        if "p_GG_corr" in r:
            _close(o["p_gg"], r["p_GG_corr"])
            _close(o["sphericity_W"], r["W_spher"])
            _close(o["sphericity_p"], r["p_spher"])


def _random_long(seed: int, n: int = 12, k: int = 4, groups: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    subj = np.repeat(np.arange(n), k)
    level = np.tile([f"m{j}" for j in range(k)], n)
    y = rng.normal(size=n * k) + np.repeat(rng.normal(size=n), k) + np.tile(rng.normal(size=k), n)
    y = y * np.tile(rng.uniform(0.5, 3, size=k), n)  # non-spherical
    df = pd.DataFrame({"subject": subj, "method": level, "y": y})
    if groups:
        df["group"] = np.where(df["subject"] % groups == 0, "g0", "g1")
    return df


def test_one_way_rm_anova_dataset():
    df = pg.read_dataset("rm_anova")
    ours = rm_anova(df, "DesireToKill", "Disgustingness", "Subject")
    ref = pg.rm_anova(df, dv="DesireToKill", within="Disgustingness", subject="Subject", effsize="np2",
                      correction=True)
    _compare_within(ours, ref)


def test_wide_dataset_with_listwise_deletion():
    wide = pg.read_dataset("rm_anova_wide")
    long = wide.reset_index().melt(id_vars="index", var_name="time", value_name="score")
    ours = rm_anova(long, "score", "time", "index")
    ref = pg.rm_anova(wide, correction=True, effsize="np2")
    _compare_within(ours, ref)
    # the subjects with a missing cell are named, not silently dropped
    removed = sorted(wide.index[wide.isna().any(axis=1)])
    assert ours.loc[0, "n_removed"] == len(removed) == 3
    assert ours.loc[0, "removed_subjects"] == ",".join(map(str, removed))
    assert ours.loc[0, "n_subjects"] == 9
    assert ours.loc[0, "eps"] == pytest.approx(0.694329, abs=1e-6)  # value printed in pingouin's docs


@pytest.mark.parametrize("name,dv,within,subject", [
    ("rm_anova", "DesireToKill", ["Disgustingness", "Frighteningness"], "Subject"),
    ("rm_anova2", "Performance", ["Time", "Metric"], "Subject"),
])
def test_two_way_within_datasets(name, dv, within, subject):
    df = pg.read_dataset(name)
    ours = rm_anova(df, dv, within, subject)
    ref = pg.rm_anova(df, dv=dv, within=within, subject=subject, effsize="np2")
    assert list(ours["effect"]) == list(ref["Source"])
    _compare_within(ours, ref)


@pytest.mark.parametrize("name", ["mixed_anova", "mixed_anova_unbalanced"])
def test_mixed_datasets(name):
    df = pg.read_dataset(name)
    ours = rm_anova(df, "Scores", "Time", "Subject", between="Group")
    ref = pg.mixed_anova(df, dv="Scores", within="Time", subject="Subject", between="Group",
                         correction=True)
    for (_, o), (_, r) in zip(ours.iterrows(), ref.iterrows(), strict=True):
        assert o["df1"] == r["DF1"] and o["df2"] == r["DF2"]
        for mine, theirs in [("F", "F"), ("p_unc", "p_unc"), ("np2", "np2"), ("eps", "eps"),
                             ("p_gg", "p_GG_corr"), ("sphericity_W", "W_spher"), ("sphericity_p", "p_spher")]:
            _close(o[mine], r[theirs])


@pytest.mark.parametrize("seed", range(5))
def test_random_balanced_one_way(seed):
    df = _random_long(seed, n=10 + seed, k=3 + seed % 3)
    ours = rm_anova(df, "y", "method", "subject")
    ref = pg.rm_anova(df, dv="y", within="method", subject="subject", effsize="np2", correction=True)
    _compare_within(ours, ref)


@pytest.mark.parametrize("seed", range(3))
def test_random_balanced_two_way(seed):
    rng = np.random.default_rng(100 + seed)
    n, ka, kb = 9, 3, 4
    idx = pd.MultiIndex.from_product([range(n), [f"a{i}" for i in range(ka)], [f"b{j}" for j in range(kb)]],
                                     names=["subject", "A", "B"])
    df = idx.to_frame(index=False)
    df["y"] = rng.normal(size=len(df)) * (1 + df["B"].str[1].astype(int)) + df["subject"] * 0.3
    ours = rm_anova(df, "y", ["A", "B"], "subject")
    ref = pg.rm_anova(df, dv="y", within=["A", "B"], subject="subject", effsize="np2")
    _compare_within(ours, ref)


@pytest.mark.parametrize("seed", range(3))
def test_random_balanced_mixed(seed):
    df = _random_long(200 + seed, n=14, k=4, groups=2)
    ours = rm_anova(df, "y", "method", "subject", between="group")
    ref = pg.mixed_anova(df, dv="y", within="method", subject="subject", between="group", correction=True)
    for (_, o), (_, r) in zip(ours.iterrows(), ref.iterrows(), strict=True):
        for mine, theirs in [("F", "F"), ("p_unc", "p_unc"), ("np2", "np2"), ("p_gg", "p_GG_corr"),
                             ("eps", "eps")]:
            _close(o[mine], r[theirs])


def test_trial_level_rows_are_averaged_per_subject():
    df = _random_long(7)
    doubled = pd.concat([df.assign(y=df["y"] + 1.0), df.assign(y=df["y"] - 1.0)])  # same cell means
    a = rm_anova(df, "y", "method", "subject")
    b = rm_anova(doubled, "y", "method", "subject")
    assert a.loc[0, "F"] == pytest.approx(b.loc[0, "F"], rel=1e-12)


def test_sphericity_by_hand():
    # a spherical contrast covariance: eps = 1, W = 1
    m = np.eye(3) * 2.0
    assert gg_epsilon(m) == 1.0
    w, p = mauchly(m, 10, 4)
    assert w == pytest.approx(1.0) and p == pytest.approx(1.0)
    # diag(1, 4): tr² / (d tr(M²)) = 25 / (2 · 17)
    assert gg_epsilon(np.diag([1.0, 4.0])) == pytest.approx(25 / 34)


def test_mixedlm_keeps_all_subjects():
    df = _random_long(3, n=12, k=3)
    df.loc[df.index[-1], "y"] = np.nan  # the last subject misses one cell
    df["y"] += np.where(df["method"] == "m2", 20.0, 0.0)
    aov = rm_anova(df, "y", "method", "subject")
    assert aov.loc[0, "n_removed"] == 1 and aov.loc[0, "removed_subjects"] == "11"
    lmm = rm_anova(df, "y", "method", "subject", model="mixedlm")
    assert lmm.loc[0, "n_subjects"] == 12 and lmm.loc[0, "n_removed"] == 0
    assert lmm.loc[0, "df1"] == 2 and lmm.loc[0, "p_unc"] < 1e-3
    assert "MixedLM" in lmm.loc[0, "test"]


def test_anova_by_scenarios_and_errors():
    a = _random_long(1).assign(scenario="s1")
    b = _random_long(2).assign(scenario="s2")
    c = _random_long(3, n=1).assign(scenario="s3")  # a single subject cannot be analysed
    table, failures = anova_by(pd.concat([a, b, c]), ["scenario"], "y", "method", "subject")
    assert list(table["scenario"]) == ["s1", "s2"]
    assert failures and failures[0][0] == ("s3",)
    _close(table.loc[0, "F"], rm_anova(a, "y", "method", "subject").loc[0, "F"])
    with pytest.raises(StatsError, match="missing column"):
        rm_anova(a, "nope", "method", "subject")
    with pytest.raises(StatsError, match="two levels"):
        rm_anova(a.assign(method="x"), "y", "method", "subject")


def test_level_without_any_value_is_left_out_and_named():
    df = _random_long(9, n=10, k=4)
    ref = rm_anova(df[df["method"] != "m3"], "y", "method", "subject")
    df.loc[df["method"] == "m3", "y"] = np.nan  # e.g. Amnesic has no log-loss
    out = rm_anova(df, "y", "method", "subject")
    assert out.loc[0, "n_subjects"] == 10 and out.loc[0, "df1"] == 2
    _close(out.loc[0, "F"], ref.loc[0, "F"])
    assert "left out: method=m3" in out.loc[0, "test"]


@pytest.mark.parametrize("seed", range(4))
def test_huynh_feldt_against_pingouin(seed):
    df = _random_long(300 + seed, n=8 + seed, k=3 + seed % 2)
    ours = rm_anova(df, "y", "method", "subject")
    hf = pg.epsilon(df, dv="y", within="method", subject="subject", correction="hf")
    _close(ours.loc[0, "eps_hf"], hf)
    ref_p = scipy.stats.f.sf(ours.loc[0, "F"], hf * ours.loc[0, "df1"], hf * ours.loc[0, "df2"])
    _close(ours.loc[0, "p_hf"], ref_p)
    assert ours.loc[0, "eps"] <= ours.loc[0, "eps_hf"] <= 1.0


def test_huynh_feldt_by_hand_and_mixed_form():
    from sa_cli.stats.anova import hf_epsilon

    # ε̂ = 0.6, d = 2, r = n − 1 = 9: (10·2·0.6 − 2)/(2·(9 − 1.2)) = 10/15.6
    assert hf_epsilon(0.6, 2, 9) == pytest.approx(10 / 15.6)
    assert hf_epsilon(0.99, 2, 9) == 1.0  # capped
    assert hf_epsilon(0.7, 1, 9) == 1.0
    # mixed design: r = n − groups (Lecoutre); 14 subjects in 2 groups
    df = _random_long(210, n=14, k=4, groups=2)
    out = rm_anova(df, "y", "method", "subject", between="group")
    gg = out.loc[1, "eps"]
    assert out.loc[1, "eps_hf"] == pytest.approx(min(1.0, (13 * 3 * gg - 2) / (3 * (12 - 3 * gg))))
    assert np.isnan(out.loc[0, "eps_hf"])  # the between effect has no ε


def test_constant_dependent_variable_is_nan_with_a_warning():
    from sa_cli.stats.anova import StatsWarning

    df = _random_long(4, n=6, k=3).assign(y=3.0)
    with pytest.warns(StatsWarning, match="'y' has no variance"):
        out = rm_anova(df, "y", "method", "subject")
    assert np.isnan(out.loc[0, "F"]) and np.isnan(out.loc[0, "np2"]) and np.isnan(out.loc[0, "p_unc"])
    with pytest.warns(StatsWarning, match="no variance"):
        out = rm_anova(df.assign(group=np.where(df["subject"] < 3, "a", "b")), "y", "method", "subject",
                       between="group")
    assert out["F"].isna().all()
    # no residual variance: y = subject effect + level effect exactly
    exact = _random_long(4, n=6, k=3)
    exact["y"] = exact["subject"] * 1.5 + exact["method"].str[1].astype(int)
    with pytest.warns(StatsWarning, match="no residual variance"):
        out = rm_anova(exact, "y", "method", "subject")
    assert np.isnan(out.loc[0, "F"])


def test_mixedlm_needs_two_subjects():
    df = _random_long(5, n=1, k=3)
    df = pd.concat([df.assign(y=df["y"] + i) for i in range(4)])  # several trials of one subject
    with pytest.raises(StatsError, match="at least two subjects"):
        rm_anova(df, "y", "method", "subject", model="mixedlm")


def test_many_subjects_stay_linear_in_memory():
    """32,000 subjects × 3 levels (issue 16): no rows² array; the F test equals the closed form."""
    rng = np.random.default_rng(0)
    n, k = 32_000, 3
    y = rng.normal(size=(n, k)) + np.array([0.0, 0.01, 0.02])
    df = pd.DataFrame({"subject": np.repeat(np.arange(n), k), "method": np.tile(["a", "b", "c"], n),
                       "y": y.ravel()})
    out = rm_anova(df, "y", "method", "subject")
    grand = y.mean()
    ss_a = n * np.sum((y.mean(0) - grand) ** 2)
    ss_s = k * np.sum((y.mean(1) - grand) ** 2)
    ss_e = np.sum((y - grand) ** 2) - ss_a - ss_s
    assert out.loc[0, "F"] == pytest.approx((ss_a / 2) / (ss_e / (2 * (n - 1))), rel=1e-9)
    assert out.loc[0, "df2"] == 2 * (n - 1)


def test_cli_constant_variable_warns_in_one_line(tmp_path, capsys):
    from sa_cli.cli import main

    table = tmp_path / "t.csv"
    pd.DataFrame({"subject": [1, 1, 2, 2, 3, 3], "m": ["a", "b"] * 3, "y": 3.0}).to_csv(table, index=False)
    with pytest.raises(SystemExit) as ex:
        main(["stats", "anova", str(table), "--dv", "y", "--within", "m", "--subject", "subject"])
    assert ex.value.code in (0, None)
    err = capsys.readouterr().err
    assert "warning: 'y' has no variance (every value is the same)" in err and "anova.py" not in err
    one = tmp_path / "one.csv"
    pd.DataFrame({"subject": [1] * 4, "m": ["a", "b"] * 2, "y": [1.0, 2.0, 1.5, 2.5]}).to_csv(one, index=False)
    with pytest.raises(SystemExit) as ex:
        main(["stats", "anova", str(one), "--dv", "y", "--within", "m", "--subject", "subject", "--model", "mixedlm"])
    assert ex.value.code == 2
    assert "at least two subjects" in capsys.readouterr().err
