"""Each chapter-6 claim on small hand-built tables: once where it must come out reproduced, once where not.

The tables are test data built to have (or lack) each effect; they check that `check_findings` reads
each claim as the dissertation states it (scope per scenario, test, direction), not the science.
"""

from __future__ import annotations

import functools

import numpy as np
import pandas as pd
import pytest
import scipy.stats

import sa_cli.pipelines.findings as findings_mod
from sa_cli.pipelines.findings import CLAIMS, check_findings, claim_summary
from sa_cli.pipelines.fit_beta import COMPARE_TEST, compare_test, compare_test_record

GROUPS = {("uninjured", "joystick3"): 6, ("uninjured", "snp"): 6, ("end_user", "joystick3"): 4,
          ("end_user", "snp"): 4}
METHODS = ["amnesic", "memory", "rbii1", "rbii2"]
#: The dissertation's world: correct & confident % and log-loss per method × (no change, change).
CC = {"amnesic": (30.0, 25.0), "memory": (80.0, 50.0), "rbii1": (70.0, 60.0), "rbii2": (75.0, 75.0)}
LL = {"memory": (0.5, 1.5), "rbii1": (0.8, 1.3), "rbii2": (0.7, 1.0)}
#: Completion time (s) and mode switches per assistance; Sip-N-Puff adds SNP_EXTRA seconds.
TIME = {"teleop": 60.0, "rbii1": 45.0, "rbii2": 40.0}
SWITCHES = {"teleop": 20.0, "rbii1": 12.0, "rbii2": 10.0}
SNP_EXTRA = 20.0


def _subjects(groups: dict | None = None) -> list[tuple[str, str, str]]:
    out = []
    for (group, interface), n in (groups or GROUPS).items():
        out += [(f"{group[:2]}{interface[:2]}{k}", group, interface) for k in range(n)]
    return out


def inference_means(cc: dict | None = None, ll: dict | None = None, seed: int = 0,
                    groups: dict | None = None) -> pd.DataFrame:
    """Subject means (the `subject_means` layout) with the given per-method effects plus small noise."""
    cc, ll = {**CC, **(cc or {})}, {**LL, **(ll or {})}
    rng = np.random.default_rng(seed)
    rows = []
    for subject, group, interface in _subjects(groups):
        bias_cc, bias_ll = rng.normal(0, 3.0), rng.normal(0, 0.05)
        for j, coi in enumerate((False, True)):
            for m in METHODS:
                rows.append({"subject": subject, "group": group, "interface": interface, "change_of_intent": coi,
                             "method": m, "n_trials": 3,
                             "pct_correct_confident": cc[m][j] + bias_cc + rng.normal(0, 1.5),
                             "mean_logloss": (ll[m][j] + bias_ll + rng.normal(0, 0.03)) if m in ll else np.nan})
    return pd.DataFrame(rows)


def assistance_table(time: dict | None = None, switches: dict | None = None, snp_extra: float = SNP_EXTRA,
                     seed: int = 1, groups: dict | None = None) -> pd.DataFrame:
    time, switches = {**TIME, **(time or {})}, {**SWITCHES, **(switches or {})}
    rng = np.random.default_rng(seed)
    rows = []
    for subject, group, interface in _subjects(groups):
        bias = rng.normal(0, 2.0)
        for a in ("teleop", "rbii1", "rbii2"):
            rows.append({"subject": subject, "group": group, "interface": interface, "assistance": a, "n_trials": 4,
                         "completion_time_s": time[a] + (snp_extra if interface == "snp" else 0) + bias
                         + rng.normal(0, 1.0),
                         "mode_switches": switches[a] + rng.normal(0, 0.5)})
    return pd.DataFrame(rows)


def betas_table(joystick: float = 10.0, snp: float = 1.0) -> pd.DataFrame:
    return pd.DataFrame([{"subject": s, "group": g, "interface": i, "beta": (joystick if i == "joystick3" else snp)
                          * (1 + 0.1 * k)} for k, (s, g, i) in enumerate(_subjects())])


def compare_table(own_better: bool) -> pd.DataFrame:
    rng = np.random.default_rng(2)
    own = 0.5 + rng.normal(0, 0.02, len(_subjects()))
    other = own + (0.1 if own_better else -0.1) + rng.normal(0, 0.01, len(own))
    return pd.DataFrame({"subject": [s for s, _, _ in _subjects()], "logloss_own": own, "logloss_other": other})


def likert_table(rbii2_better: bool) -> pd.DataFrame:
    rows = []
    for k, (s, g, i) in enumerate(_subjects()):
        for q in ("Q1", "Q2"):
            for a, base in (("teleop", 3), ("rbii1", 4), ("rbii2", 6 if rbii2_better else 3)):
                rows.append({"subject": s, "group": g, "interface": i, "assistance": a, "question": q,
                             "answer": base + (k % 2)})
    return pd.DataFrame(rows)


def human_tables(observers_correct: float) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Observers' answers on two trials (share correct given) and RBII-2's trial metrics on them (70 %)."""
    human = pd.DataFrame([{"trial_id": f"T{j}", "subject": "s", "observer": f"O{k}", "t": 0.0, "frac": 0.5,
                           "true_goal": "cup", "answer": "cup", "correct": k < observers_correct * 10,
                           "unsure": k >= observers_correct * 10} for j in range(2) for k in range(10)])
    tm = pd.DataFrame([{"trial_id": f"T{j}", "method": "rbii2", "pct_correct_confident": 70.0,
                        "pct_uncertain": 20.0} for j in range(2)])
    return human, tm


#: A smaller design for the one-claim variants (uninjured subjects only: each check_findings call is faster).
SMALL = {("uninjured", "joystick3"): 5, ("uninjured", "snp"): 5}
#: Which inputs each claim reads.
INPUTS = {**{f"F{k}": "sm" for k in range(1, 9)}, "F9": "compare", "F10": "betas",
          **{f"F{k}": "am" for k in range(11, 16)}, "F16": "likert", "F17": "human"}


def run_all(only: str | None = None, groups: dict | None = None, **kw) -> pd.DataFrame:
    """check_findings on the dissertation's world changed by ``kw``; ``only``: pass just that input."""
    human, tm = human_tables(kw.pop("observers_correct", 0.5))
    args = dict(sm=inference_means(kw.pop("cc", None), kw.pop("ll", None), groups=groups),
                am=assistance_table(kw.pop("time", None), kw.pop("switches", None), kw.pop("snp_extra", SNP_EXTRA),
                                    groups=groups),
                betas=betas_table(*kw.pop("betas", (10.0, 1.0))),
                compare_test=compare_test(compare_table(kw.pop("own_better", True))),
                likert=likert_table(kw.pop("rbii2_better", True)), human=human, trial_table=tm)
    assert not kw
    if only is not None:
        keep = {"sm": ["sm"], "am": ["am"], "betas": ["betas"], "compare": ["compare_test"], "likert": ["likert"],
                "human": ["human", "trial_table"]}[only]
        args = {k: (v if k in keep else None) for k, v in args.items()}
    return check_findings(**args)


@functools.cache
def _small_base(only: str) -> pd.DataFrame:
    return run_all(only=only, groups=SMALL)


@pytest.fixture(scope="module")
def reproduced() -> pd.DataFrame:
    return run_all()


def _rows(f: pd.DataFrame, fid: str) -> pd.DataFrame:
    part = f[f["id"] == fid]
    assert len(part), fid
    return part


def test_every_claim_reproduced_in_the_dissertations_world(reproduced):
    s = claim_summary(reproduced).set_index("id")
    assert list(s.index) == [c.id for c in CLAIMS]
    assert (s["status"] == "reproduced").all(), s[s["status"] != "reproduced"]


def test_scopes_follow_the_source(reproduced):
    f = reproduced
    n_scen = {fid: len(_rows(f, fid)) for fid in [c.id for c in CLAIMS]}
    # 2 groups × 2 interfaces × 2 change conditions; no-change / change only; per group × interface; pooled
    assert n_scen == {"F1": 8, "F2": 4, "F3": 4, "F4": 4, "F5": 4, "F6": 8, "F7": 4, "F8": 4, "F9": 1, "F10": 1,
                      "F11": 6, "F12": 4, "F13": 2, "F14": 4, "F15": 1, "F16": 2, "F17": 1}
    assert set(_rows(f, "F13")["group"]) == {"uninjured"}  # the source's uninjured scope
    assert set(_rows(f, "F11")["scenario"]) == {f"{g} · assistance {a}" for g in ("end_user", "uninjured")
                                                for a in ("rbii1", "rbii2", "teleop")}
    # claims without a test in the source: a direction, never a p-value
    for fid in ("F2", "F3", "F4", "F5", "F6", "F10", "F15", "F16", "F17"):
        part = _rows(f, fid)
        assert part["p"].isna().all() and part["test"].str.contains("names no test|no test").all(), fid
    # end-user joystick change of intent: F1 compares RBII-1 and RBII-2 only; F7 there is a trend (direction)
    ej = f[(f["group"] == "end_user") & (f["interface"] == "joystick3") & (f["change_of_intent"] == True)]  # noqa: E712
    f1 = ej[ej["id"] == "F1"].iloc[0]
    assert "Memory-based" not in f1["detail"] and "RBII-1" in f1["detail"] and "p < 0.05" in f1["source"]
    f7 = ej[ej["id"] == "F7"].iloc[0]
    assert np.isnan(f7["p"]) and f7["status"] == "reproduced" and "trend" in f7["source"]
    # post-hoc rows carry the omnibus test
    for fid in ("F1", "F7", "F12", "F13", "F14"):
        part = _rows(f, fid)
        part = part[part["p"].notna()]
        assert (part["omnibus_p"] < 0.05).all() and (part["omnibus_significant"] == True).all(), fid  # noqa: E712
        assert part["test"].str.contains("RM ANOVA").all()
    assert (_rows(f, "F9")["test"] == COMPARE_TEST).all()
    assert _rows(f, "F1")["n"].tolist() == [4, 4, 4, 4, 6, 6, 6, 6]


@pytest.mark.parametrize("fid, change", [
    ("F1", {"cc": {"amnesic": (90.0, 90.0)}}),
    ("F2", {"cc": {"memory": (60.0, 50.0)}}),
    ("F3", {"ll": {"memory": (0.9, 1.5)}}),
    ("F4", {"cc": {"rbii2": (75.0, 55.0)}}),
    ("F5", {"ll": {"rbii2": (0.7, 1.4)}}),
    ("F6", {"cc": {"rbii2": (65.0, 55.0)}}),
    ("F7", {"ll": {"rbii2": (0.7, 1.6)}}),
    ("F8", {"ll": {"memory": (1.5, 1.2), "rbii1": (1.3, 1.0), "rbii2": (1.0, 0.7)}}),
    ("F9", {"own_better": False}),
    ("F10", {"betas": (1.0, 10.0)}),
    ("F11", {"snp_extra": -10.0}),
    ("F12", {"time": {"rbii1": 70.0}}),
    ("F13", {"time": {"rbii2": 50.0}}),
    ("F14", {"switches": {"teleop": 5.0}}),
    ("F15", {"switches": {"rbii2": 14.0}}),
    ("F16", {"rbii2_better": False}),
    ("F17", {"observers_correct": 0.9}),
])
def test_claim_not_reproduced_without_its_effect(fid, change):
    base = _small_base(INPUTS[fid])
    assert (_rows(base, fid)["status"] == "reproduced").all()  # the same small design, with the effect
    f = run_all(only=INPUTS[fid], groups=SMALL, **change)
    part = _rows(f, fid)
    assert (part["status"] != "not tested").all()
    assert not (part["status"] == "reproduced").any(), part[["scenario", "status", "detail"]]
    assert claim_summary(f).set_index("id").loc[fid, "n_reproduced"] == 0


def test_post_hoc_needs_a_significant_omnibus(monkeypatch):
    monkeypatch.setattr(findings_mod, "omnibus_p", lambda table: 0.2)
    f = run_all(groups=SMALL)
    for fid in ("F1", "F12", "F13", "F14"):
        part = _rows(f, fid)
        assert (part["status"] == "direction only (not significant)").all(), fid
        assert (part["omnibus_significant"] == False).all()  # noqa: E712
        assert part["detail"].str.contains("omnibus not significant").all()
    # a direct test (Welch, paired t) does not depend on an omnibus test
    assert (_rows(f, "F11")["status"] == "reproduced").all()
    assert (_rows(f, "F8")["status"] == "reproduced").all()


def test_one_assistance_level_is_not_tested_with_the_reason():
    am = assistance_table(groups=SMALL)
    f = check_findings(inference_means(groups=SMALL), am[am["assistance"] == "teleop"])
    for fid in ("F12", "F13", "F14", "F15"):
        part = _rows(f, fid)
        assert (part["status"] == "not tested").all() and part["detail"].str.contains("one assistance level").all()
    assert (_rows(f, "F16")["status"] == "not tested").all()  # no Likert answers given
    assert (_rows(f, "F1")["status"] == "reproduced").all()
    assert list(dict.fromkeys(f["id"])) == [c.id for c in CLAIMS]


def test_compare_test_is_scipys_two_sided_paired_t():
    bc = compare_table(True)
    rec = compare_test_record(bc)
    ref = scipy.stats.ttest_rel(bc["logloss_own"], bc["logloss_other"])  # two-sided
    assert rec is not None and rec["test"] == COMPARE_TEST and "two-sided" in COMPARE_TEST
    assert rec["p"] == pytest.approx(ref.pvalue, rel=1e-9) and rec["t"] == pytest.approx(ref.statistic, rel=1e-9)
    assert rec["n"] == len(bc) and rec["n_own_better"] == len(bc)
    assert compare_test(bc).iloc[0]["p_unc"] == pytest.approx(ref.pvalue, rel=1e-9)
