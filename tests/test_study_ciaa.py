"""`sa study analyze data/studies/ciaa.toml` on the real shared study (argallab/ciaa, 6 subjects).

Every trial's time, success, mode switches and corrections are recomputed here directly from the
external README's definitions with plain ``pandas.read_csv`` (independent of `sa`'s bag2csv reader,
segmentation and metric kinds); the ANOVA is pingouin's on the written cell table.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from sa_cli.cli import app

pytestmark = [pytest.mark.external, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "data" / "studies" / "ciaa.toml"
LEVELS = ["no", "filter", "corrective"]


def _unquote(s: pd.Series) -> pd.Series:
    return s.astype(str).str.strip().str.strip('"').str.strip("'")


_CACHE: dict[Path, pd.DataFrame] = {}


def _independent(ciaa: Path) -> pd.DataFrame:
    if ciaa not in _CACHE:
        _CACHE[ciaa] = _compute(ciaa)
    return _CACHE[ciaa].copy()


def _compute(ciaa: Path) -> pd.DataFrame:
    """The authors' definitions (README): time = end − start; success = last position within Manhattan 0.1
    of the goal and time ≤ 50 s; mode switches = `user` rows of /mode_switches in the trial, on successful
    trials only; corrections = /infer_correct_info rows with is_corrected_or_filtered True."""
    configs = json.loads((ciaa / "trials.json").read_text())
    rows = []
    for folder in sorted((ciaa / "sessions").iterdir()):
        subject, condition, _, block = folder.name.split("_")
        mk = pd.read_csv(folder / "_trial_marker.csv")
        mk["v"] = _unquote(mk["data"])
        ids = pd.read_csv(folder / "_trial_index.csv")["data"].tolist()
        rs = pd.read_csv(folder / "_robot_state.csv")
        ms = pd.read_csv(folder / "_mode_switches.csv")
        ms_user = ms["rosbagTimestamp"][_unquote(ms["frame_id"]) == "user"].to_numpy()
        ci_file = folder / "_infer_correct_info.csv"
        ci = pd.read_csv(ci_file) if ci_file.exists() else None
        starts, spans = None, []
        for t, v in zip(mk["rosbagTimestamp"], mk["v"], strict=True):
            if v == "start":
                starts = t
            elif v == "restart":
                starts = None
            elif v == "end" and starts is not None:
                spans.append((starts, t))
                starts = None
        assert len(spans) == len(ids) == 6, folder
        for k, ((a, b), tid) in enumerate(zip(spans, ids, strict=True)):
            inside = rs[(rs["rosbagTimestamp"] >= a) & (rs["rosbagTimestamp"] <= b)]
            last = np.array(json.loads(inside["robot_continuous_position"].iloc[-1]))
            goal = np.array(configs[str(tid)]["goal_position"], float)
            time_s = b - a
            success = float(np.abs(last - goal).sum() <= 0.1 and time_s <= 50)
            switches = float(((ms_user >= a) & (ms_user <= b)).sum()) if success else np.nan
            corr = 0.0
            if ci is not None:
                t_ci = ci["rosbagTimestamp"]
                flag = ci["is_corrected_or_filtered"].astype(str) == "True"
                corr = float(((t_ci >= a) & (t_ci <= b) & flag).sum())
            rows.append({"subject": subject, "condition": condition, "block": block, "trial": k + 1,
                         "trial_id": str(tid), "time_s": time_s, "success": success, "mode_switches": switches,
                         "corrections": corr})
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def analyzed(external: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, Path]:
    ciaa = external / "argallab" / "ciaa"
    out = tmp_path_factory.mktemp("ciaa") / "run"
    result = CliRunner().invoke(app, ["study", "analyze", str(STUDY), "--root", str(ciaa), "--out", str(out),
                                      "--json", "-q"])
    assert result.exit_code == 0, result.output
    return out, json.loads(result.stdout), ciaa


def test_every_trial_equals_the_readme_definitions(analyzed: tuple[Path, dict, Path]) -> None:
    out, doc, ciaa = analyzed
    ours = pd.read_csv(out / "trials.csv", dtype={"subject": str, "block": str, "trial_id": str})
    assert list(ours.columns[:6]) == ["subject", "condition", "block", "trial", "trial_id", "session"]
    assert len(ours) == 216 == 6 * 3 * 2 * 6
    ref = _independent(ciaa)
    key = ["subject", "condition", "block", "trial"]
    both = ours.merge(ref, on=key, suffixes=("", "_ref"), validate="one_to_one")
    assert len(both) == 216
    assert (both["trial_id"] == both["trial_id_ref"]).all()
    assert np.allclose(both["time_s"], both["time_s_ref"], atol=1e-6, rtol=0)
    assert (both["success"] == both["success_ref"]).all()
    assert np.array_equal(both["mode_switches"].to_numpy(), both["mode_switches_ref"].to_numpy(), equal_nan=True)
    assert (both["corrections"] == both["corrections_ref"]).all()
    assert both["success"].sum() == ref["success"].sum() and 0 < ref["success"].sum() < 216
    parquet = pd.read_parquet(out / "trials.parquet")
    assert len(parquet) == 216 and list(parquet.columns) == list(ours.columns)


def test_json_shape_and_numbers(analyzed: tuple[Path, dict, Path]) -> None:
    out, doc, ciaa = analyzed
    assert set(doc) == {"trials", "sessions", "subjects", "metrics"}
    assert (doc["trials"], doc["sessions"], doc["subjects"]) == (216, 36, 6)
    assert set(doc["metrics"]) == {"time_s", "success", "mode_switches", "corrections"}
    ref = _independent(ciaa)
    for name, m in doc["metrics"].items():
        assert set(m) == {"median", "mean", "anova", "friedman", "posthoc"}
        assert set(m["anova"]) == {"df1", "df2", "F", "p_unc", "p_gg", "eps", "np2"}
        assert set(m["friedman"]) == {"chi2", "p"}
        assert len(m["posthoc"]) == 3 and all(set(r) == {"a", "b", "t", "df", "p_unc", "p_corr"} for r in m["posthoc"])
        for lv in LEVELS:  # over the trials of each condition, NaN trials left out
            vals = ref.loc[ref.condition == lv, name].dropna()
            assert m["median"][lv] == pytest.approx(vals.median(), abs=1e-6)
            assert m["mean"][lv] == pytest.approx(vals.mean(), abs=1e-6)


def test_anova_friedman_posthoc_equal_pingouin_on_the_cell_table(analyzed: tuple[Path, dict, Path]) -> None:
    pg = pytest.importorskip("pingouin")
    out, doc, ciaa = analyzed
    cells = pd.read_csv(out / "cells.csv", dtype={"subject": str})
    assert len(cells) == 18 and set(cells["n_trials"]) == {12}
    # the cells are the mean over both blocks and six trials of the independent trial table
    ref = _independent(ciaa).groupby(["subject", "condition"])[["time_s", "success", "corrections"]].mean()
    merged = cells.set_index(["subject", "condition"])[ref.columns].sort_index()
    assert np.allclose(merged.to_numpy(), ref.sort_index().to_numpy())
    for name in ("time_s", "success", "corrections", "mode_switches"):
        a = doc["metrics"][name]["anova"]
        r = pg.rm_anova(cells, dv=name, within="condition", subject="subject", correction=True, effsize="np2")
        assert (a["df1"], a["df2"]) == (r["ddof1"].iloc[0], r["ddof2"].iloc[0])
        for mine, theirs in (("F", "F"), ("p_unc", "p_unc"), ("np2", "np2"), ("eps", "eps"), ("p_gg", "p_GG_corr")):
            assert a[mine] == pytest.approx(r[theirs].iloc[0], rel=1e-6), (name, mine)
        f = pg.friedman(cells, dv=name, within="condition", subject="subject")
        assert doc["metrics"][name]["friedman"]["chi2"] == pytest.approx(f["Q"].iloc[0], rel=1e-9)
    post = pg.pairwise_tests(cells, dv="time_s", within="condition", subject="subject", padjust="holm")
    ours = {(r["a"], r["b"]): r for r in doc["metrics"]["time_s"]["posthoc"]}
    for _, r in post.iterrows():
        o = ours.get((r["A"], r["B"])) or ours[(r["B"], r["A"])]
        sign = 1 if (r["A"], r["B"]) in ours else -1
        assert o["t"] == pytest.approx(sign * r["T"], rel=1e-6) and o["p_corr"] == pytest.approx(r["p_corr"], rel=1e-6)


def test_zero_variance_pair_and_questionnaire(analyzed: tuple[Path, dict, Path]) -> None:
    out, doc, _ = analyzed
    stats = json.loads((out / "stats.json").read_text())
    # every successful filter / corrective trial took exactly 5 user mode switches: no variance, no crash
    rows = {(r["a"], r["b"]): r for r in stats["metrics"]["mode_switches"]["posthoc"]}
    fc = rows[("filter", "corrective")]
    assert fc["note"].startswith("no variance") and fc["t"] is None
    assert doc["metrics"]["mode_switches"]["posthoc"][2]["t"] is None
    q = stats["questionnaire"]
    assert q["tlx_pairs"]["P1"] == ["mental", "effort"] and len(q["tlx_pairs"]) == 15
    assert {tuple(sorted(p)) for p in q["tlx_pairs"].values()} == {
        tuple(sorted(p)) for p in __import__("itertools").combinations(
            ["mental", "physical", "temporal", "performance", "effort", "frustration"], 2)}
    tlx = pd.read_csv(out / "questionnaire" / "tlx.csv", dtype={"subject": str})
    w = tlx[[c for c in tlx.columns if c.startswith("w_")]]
    assert (w.sum(axis=1) == 15).all()
    report = (out / "report.html").read_text()
    assert "F(2, 10) = " in report and "Friedman" in report and "no variance" in report
    assert "Strongly Disagree &lt; Disagree" in report and "Q14" in report
    assert (out / "manifest.json").is_file()


def test_check_lists_sessions_and_trials(external: Path) -> None:
    ciaa = external / "argallab" / "ciaa"
    result = CliRunner().invoke(app, ["study", "check", str(STUDY), "--root", str(ciaa)])
    assert result.exit_code == 0, result.output
    assert "36 session(s)" in result.stdout and "216 trial(s)" in result.stdout
    assert "sessions/001_no_assistance_0: 6 trial(s)" in result.stdout
    assert "condition: no (72 trials), filter (72 trials), corrective (72 trials)" in result.stdout
