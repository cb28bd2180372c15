"""The dissertation's chapter-6 findings, one per claim, each checked on a run as the source states it.

Every claim of §6.6 (and Table 6.1, Fig 6.5, Fig 6.9, Fig 6.10) is one entry of :data:`CLAIMS`: its
text, the scope the source gives it (per scenario = group × interface × change of intent, or pooled),
the test the source ran and the level it reports. :func:`check_findings` evaluates each claim on the
run's tables and returns one row per claim × scenario (:data:`FINDING_COLUMNS`):

* a claim the source supports with a **post-hoc** test (pairwise paired t-tests, Bonferroni, after a
  one-factor repeated-measures ANOVA) is *reproduced* only when the omnibus ANOVA is significant and
  every compared pair has the claimed direction with corrected p < :data:`ALPHA`; the row carries the
  omnibus p (Greenhouse–Geisser corrected when Mauchly's test rejects sphericity) and whether it is
  significant;
* a claim with a **direct** test (paired t-test, Welch t-test) needs the direction and p < :data:`ALPHA`;
* a claim the source makes **without a test** is checked as a direction of means only: ``p`` is empty
  and the ``test`` says so;
* a claim whose data this run does not have (one assistance level, no end users, no Likert answers...)
  is *not tested*, with the reason.

Statuses: ``reproduced``, ``direction only (not significant)`` (direction holds, the test does not
reach α or the omnibus test is not significant), ``not reproduced`` (direction does not hold), ``not
tested``. docs/statistics.md lists the claims and their scopes.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from sa_cli.errors import StatsError
from sa_cli.stats.posthoc import pairwise_ttests, welch_ttest
from sa_cli.study.analysis import test_cells
from sa_cli.study.spec import DesignSpec

#: Significance level of every "reproduced".
ALPHA = 0.05
#: Group and interface names of the chapter-6 design.
UNINJURED, END_USER = "uninjured", "end_user"
JOYSTICK, SNP = "joystick3", "snp"
INFERENCE_SCENARIO = ["group", "interface", "change_of_intent"]
ASSIST_SCENARIO = ["group", "interface"]

FINDING_COLUMNS = [
    "id", "claim", "scenario", "group", "interface", "change_of_intent", "source", "test", "n", "p",
    "omnibus_p", "omnibus_significant", "direction", "status", "detail",
]


@dataclass(frozen=True)
class Claim:
    """One claim of the dissertation (id, text, where it is stated, the level the source reports)."""

    id: str
    text: str
    source: str


CLAIMS: list[Claim] = [
    Claim("F1", "All methods outperform Amnesic on correct & confident, in every scenario",
          "§6.6.3.1, Fig 6.6: p < 0.001; end-user joystick change-of-intent: RBII-1 p < 0.05, RBII-2 p < 0.01"),
    Claim("F2", "Memory-based has the highest correct & confident share on no-change trials",
          "§6.6.3.1, Fig 6.6: no test named"),
    Claim("F3", "Memory-based has the lowest log-loss on no-change trials", "§6.6.3.1, Fig 6.7–6.8: no test named"),
    Claim("F4", "RBII-2 has the highest correct & confident share on change-of-intent trials",
          "§6.6.3.1, Fig 6.6: no test named"),
    Claim("F5", "RBII-2 has the lowest log-loss on change-of-intent trials", "§6.6.3.1, Fig 6.7–6.8: no test named"),
    Claim("F6", "RBII-2 consistently ahead of RBII-1 (correct & confident higher, log-loss lower)",
          "§6.6.3.1: no test named"),
    Claim("F7", "RBII-2 lower mean log-loss than Memory-based on change-of-intent trials",
          "§6.6.3.1, Fig 6.8: p < 0.01 uninjured (both interfaces), p < 0.05 end-user Sip-N-Puff, "
          "end-user joystick a trend"),
    Claim("F8", "Log-loss higher with a change of intent than without, for all methods",
          "§6.6.3.1, Fig 6.8: p < 0.001"),
    Claim("F9", "A subject's own β* gives lower log-loss than ¬β*", "§6.6.3.2, Fig 6.9: p < 0.001"),
    Claim("F10", "β* higher for joystick than for Sip-N-Puff users", "§6.6.3.2: no test named"),
    Claim("F11", "Completion time higher with Sip-N-Puff than with joystick, in all cases",
          "§6.6.4, Fig 6.10: p < 0.05"),
    Claim("F12", "RBII-1 and RBII-2 lower completion time than teleoperation, in all scenarios",
          "§6.6.4, Fig 6.10: p < 0.001"),
    Claim("F13", "RBII-2 lower completion time than RBII-1 for uninjured subjects (both interfaces)",
          "§6.6.4, Fig 6.10: p < 0.05"),
    Claim("F14", "Teleoperation needs more mode switches than RBII-1 and RBII-2, in all scenarios",
          "§6.6.4, Fig 6.10: p < 0.001"),
    Claim("F15", "RBII-2 fewer mode switches than RBII-1 on average", "§6.6.4, Fig 6.10: no test claimed"),
    Claim("F16", "RBII-2 rated better than RBII-1 on both questions", "§6.6.5, Table 6.1: means ± sd, no test"),
    Claim("F17", "RBII-2 predicts the correct goal at least as often as the human observers (same teleoperation "
          "trials, over the whole trajectory)", "§6.6.2, Fig 6.5: no test named"),
]
_CLAIM = {c.id: c for c in CLAIMS}

_NAMES = {"amnesic": "Amnesic", "memory": "Memory-based", "rbii1": "RBII-1", "rbii2": "RBII-2", "teleop": "teleop"}
_DV = {"pct_correct_confident": "correct & confident %", "mean_logloss": "log-loss",
       "completion_time_s": "completion time (s)", "mode_switches": "mode switches"}


def _status(direction: bool, p: float, omnibus_ok: bool = True) -> str:
    if not direction:
        return "not reproduced"
    return "reproduced" if (np.isfinite(p) and p < ALPHA and omnibus_ok) else "direction only (not significant)"


def _scenario_text(key: dict) -> str:
    parts = []
    if "group" in key:
        parts.append(str(key["group"]))
    if "interface" in key:
        parts.append(str(key["interface"]))
    if "change_of_intent" in key:
        parts.append("change" if bool(key["change_of_intent"]) else "no change")
    for k, v in key.items():
        if k not in ("group", "interface", "change_of_intent"):
            parts.append(f"{k} {v}")
    return " · ".join(parts) if parts else "all subjects"


class _Rows:
    """Collects finding rows."""

    def __init__(self) -> None:
        self.rows: list[dict] = []

    def add(self, fid: str, key: dict, *, test: str, n: float, p: float, direction: bool | None, status: str,
            detail: str, omnibus_p: float = np.nan, source: str | None = None) -> None:
        claim = _CLAIM[fid]
        self.rows.append({
            "id": fid, "claim": claim.text, "scenario": _scenario_text(key), "group": key.get("group", ""),
            "interface": key.get("interface", ""),
            "change_of_intent": "" if "change_of_intent" not in key else bool(key["change_of_intent"]),
            "source": source or claim.source, "test": test, "n": n, "p": p, "omnibus_p": omnibus_p,
            "omnibus_significant": (bool(omnibus_p < ALPHA) if np.isfinite(omnibus_p) else ""),
            "direction": "" if direction is None else ("as claimed" if direction else "opposite"),
            "status": status, "detail": detail,
        })

    def untested(self, fid: str, key: dict, reason: str) -> None:
        self.add(fid, key, test="", n=np.nan, p=np.nan, direction=None, status="not tested", detail=reason)


def omnibus_p(table: pd.DataFrame) -> float:
    """The p of a one-factor RM ANOVA row: Greenhouse–Geisser corrected when Mauchly's test rejects
    sphericity (p < .05), else uncorrected."""
    row = table.iloc[0]
    sph = float(row["sphericity_p"]) if pd.notna(row["sphericity_p"]) else np.nan
    return float(row["p_gg"]) if np.isfinite(sph) and sph < ALPHA else float(row["p_unc"])


@dataclass
class _PostHoc:
    """An omnibus RM ANOVA and its Bonferroni pairwise tests on one scenario."""

    omnibus_p: float
    n: int
    pairs: pd.DataFrame
    means: pd.Series

    def pair(self, a: str, b: str) -> tuple[float, float, float]:
        """(mean of a, mean of b, corrected p)."""
        ph = self.pairs
        hit = ph[((ph["a"] == a) & (ph["b"] == b)) | ((ph["a"] == b) & (ph["b"] == a))]
        if hit.empty:
            raise StatsError(f"no {a} vs {b} comparison")
        r = hit.iloc[0]
        ma, mb = (r["mean_a"], r["mean_b"]) if r["a"] == a else (r["mean_b"], r["mean_a"])
        return float(ma), float(mb), float(r["p_corr"])


def _posthoc(part: pd.DataFrame, dv: str, within: str, levels: Sequence[str] | None = None) -> _PostHoc:
    d = part.dropna(subset=[dv])
    if levels is not None:
        d = d[d[within].isin(levels)]
    tested = test_cells(d, dv, DesignSpec(subject="subject", within=(within,)), "bonferroni")
    aov = tested.anova
    means = d.groupby(within, observed=True)[dv].mean()
    return _PostHoc(omnibus_p(aov), int(aov.iloc[0]["n_subjects"]), tested.posthoc[0], means)


def _groups(df: pd.DataFrame, cols: list[str]) -> list[tuple[dict, pd.DataFrame]]:
    out = []
    for key, part in df.groupby(cols, observed=True, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        out.append((dict(zip(cols, key, strict=True)), part))
    return out


def _fmt(x: float) -> str:
    return f"{x:.3g}" if np.isfinite(x) else "nan"


def _posthoc_claim(rows: _Rows, fid: str, key: dict, part: pd.DataFrame, dv: str, within: str,
                   pairs: Sequence[tuple[str, str]], lower: bool, levels: Sequence[str] | None = None,
                   source: str | None = None, direction_only: bool = False) -> None:
    """A claim that each (a, b) in ``pairs`` has a lower (``lower``) or higher dv than b, by post-hoc tests."""
    try:
        ph = _posthoc(part, dv, within, levels)
        found = [(a, b, *ph.pair(a, b)) for a, b in pairs]
    except StatsError as exc:
        rows.untested(fid, key, exc.message)
        return
    holds = [(ma < mb) if lower else (ma > mb) for _, _, ma, mb, _ in found]
    p = max(pc for *_, pc in found)
    detail = "; ".join(f"{_NAMES.get(a, a)} {_fmt(ma)} vs {_NAMES.get(b, b)} {_fmt(mb)} (p = {pc:.2g})"
                       for a, b, ma, mb, pc in found)
    detail = f"{_DV.get(dv, dv)}: {detail}; RM ANOVA p = {ph.omnibus_p:.2g}"
    direction = all(holds)
    if direction_only:
        status = "reproduced" if direction else "not reproduced"
        rows.add(fid, key, test=f"direction of subject means ({within}); the source claims a trend, no test "
                 f"(Bonferroni p for information in the detail)", n=ph.n, p=np.nan, direction=direction,
                 status=status, detail=detail, source=source)
        return
    omni_ok = ph.omnibus_p < ALPHA
    status = _status(direction, p, omni_ok)
    if direction and not omni_ok:
        detail += " (omnibus not significant: the post-hoc result does not count)"
    rows.add(fid, key, test=f"RM ANOVA ({within} within subject) then paired t-tests, Bonferroni over all "
             f"pairs; largest corrected p of the {len(found)} claimed comparison(s)", n=ph.n, p=p,
             direction=direction, status=status, detail=detail, omnibus_p=ph.omnibus_p, source=source)


def _direction_claim(rows: _Rows, fid: str, key: dict, part: pd.DataFrame, dv: str, within: str,
                     check: Callable[[pd.Series], bool], what: str) -> None:
    """A claim the source makes without a test: the direction of the subject means."""
    d = part.dropna(subset=[dv])
    if d.empty or d[within].nunique() < 2:
        rows.untested(fid, key, f"fewer than two {within} levels with {_DV.get(dv, dv)}")
        return
    wide = d.pivot_table(index="subject", columns=within, values=dv, aggfunc="mean", observed=True).dropna()
    if wide.empty:
        rows.untested(fid, key, f"no subject with every {within} level")
        return
    means = wide.mean()
    try:
        direction = bool(check(means))
    except KeyError as exc:
        rows.untested(fid, key, f"no {exc.args[0]} data")
        return
    detail = f"{_DV.get(dv, dv)}: " + ", ".join(f"{_NAMES.get(m, m)} {_fmt(v)}" for m, v in means.items())
    rows.add(fid, key, test=f"direction of subject means ({what}); the source names no test", n=len(wide),
             p=np.nan, direction=direction, status="reproduced" if direction else "not reproduced", detail=detail)


# ----------------------------------------------------------------------------------------------
# the claims


def _inference_claims(rows: _Rows, sm: pd.DataFrame | None, no_data: str) -> None:
    ids = ["F1", "F2", "F3", "F4", "F5", "F6", "F7", "F8"]
    if sm is None or sm.empty:
        for fid in ids:
            rows.untested(fid, {}, no_data)
        return
    scen = _groups(sm, INFERENCE_SCENARIO)
    prob = sm.dropna(subset=["mean_logloss"])
    prob_methods = sorted(prob["method"].unique())
    # F1: amnesic below every other method, per scenario
    for key, part in scen:
        others = [m for m in ("memory", "rbii1", "rbii2") if m in set(part["method"])]
        source = None
        if key["group"] == END_USER and key["interface"] == JOYSTICK and key["change_of_intent"]:
            others = [m for m in others if m in ("rbii1", "rbii2")]
            source = "§6.6.3.1: end-user joystick change-of-intent: RBII-1 p < 0.05, RBII-2 p < 0.01"
        if "amnesic" not in set(part["method"]) or not others:
            rows.untested("F1", key, "needs Amnesic and another method")
            continue
        _posthoc_claim(rows, "F1", key, part, "pct_correct_confident", "method", [(m, "amnesic") for m in others],
                       lower=False, source=source)
    for key, part in scen:
        if not key["change_of_intent"]:
            _direction_claim(rows, "F2", key, part, "pct_correct_confident", "method",
                             lambda m: m.idxmax() == "memory" and "memory" in m, "Memory-based highest")
    for key, part in _groups(prob, INFERENCE_SCENARIO):
        if not key["change_of_intent"]:
            _direction_claim(rows, "F3", key, part, "mean_logloss", "method",
                             lambda m: m.idxmin() == "memory" and "memory" in m, "Memory-based lowest")
    for key, part in scen:
        if key["change_of_intent"]:
            _direction_claim(rows, "F4", key, part, "pct_correct_confident", "method",
                             lambda m: m.idxmax() == "rbii2" and "rbii2" in m, "RBII-2 highest")
    for key, part in _groups(prob, INFERENCE_SCENARIO):
        if key["change_of_intent"]:
            _direction_claim(rows, "F5", key, part, "mean_logloss", "method",
                             lambda m: m.idxmin() == "rbii2" and "rbii2" in m, "RBII-2 lowest")
    for key, part in scen:
        _f6(rows, key, part)
    for key, part in _groups(prob, INFERENCE_SCENARIO):
        if not key["change_of_intent"]:
            continue
        trend = key["group"] == END_USER and key["interface"] == JOYSTICK
        _posthoc_claim(rows, "F7", key, part, "mean_logloss", "method", [("rbii2", "memory")], lower=True,
                       levels=prob_methods, direction_only=trend,
                       source="§6.6.3.1: end-user joystick: a trend (no significance)" if trend else
                       "§6.6.3.1, Fig 6.8: p < 0.01" if key["group"] == UNINJURED else None)
    _f8(rows, prob)


def _f6(rows: _Rows, key: dict, part: pd.DataFrame) -> None:
    wide_cc = part.pivot_table(index="subject", columns="method", values="pct_correct_confident", aggfunc="mean",
                               observed=True)
    wide_ll = part.pivot_table(index="subject", columns="method", values="mean_logloss", aggfunc="mean",
                               observed=True)
    if not {"rbii1", "rbii2"} <= set(wide_cc.columns):
        rows.untested("F6", key, "needs RBII-1 and RBII-2")
        return
    cc = wide_cc[["rbii1", "rbii2"]].dropna().mean()
    ll = wide_ll[["rbii1", "rbii2"]].dropna().mean() if {"rbii1", "rbii2"} <= set(wide_ll.columns) else None
    direction = bool(cc["rbii2"] > cc["rbii1"]) and (ll is None or bool(ll["rbii2"] < ll["rbii1"]))
    detail = f"correct & confident %: RBII-2 {_fmt(cc['rbii2'])} vs RBII-1 {_fmt(cc['rbii1'])}"
    if ll is not None:
        detail += f"; log-loss: RBII-2 {_fmt(ll['rbii2'])} vs RBII-1 {_fmt(ll['rbii1'])}"
    rows.add("F6", key, test="direction of subject means (both measures); the source names no test",
             n=int(wide_cc[["rbii1", "rbii2"]].dropna().shape[0]), p=np.nan, direction=direction,
             status="reproduced" if direction else "not reproduced", detail=detail)


def _f8(rows: _Rows, prob: pd.DataFrame) -> None:
    """Change vs no change of intent, per method, within subject; per group × interface."""
    if prob.empty or prob["change_of_intent"].nunique() < 2:
        rows.untested("F8", {}, "needs inference trials with and without a change of intent")
        return
    for key, part in _groups(prob, ASSIST_SCENARIO):
        found: list[tuple[str, float, float, float, int]] = []
        for method, m in part.groupby("method", observed=True, sort=True):
            d = m.assign(coi=np.where(m["change_of_intent"], "change", "no_change"))
            try:
                r = pairwise_ttests(d, "mean_logloss", "coi", "subject", padjust="none").iloc[0]
            except StatsError as exc:
                rows.untested("F8", key, f"{method}: {exc.message}")
                found = []
                break
            mc, mn = (r["mean_a"], r["mean_b"]) if r["a"] == "change" else (r["mean_b"], r["mean_a"])
            found.append((str(method), float(mc), float(mn), float(r["p_unc"]), int(r["n"])))
        if not found:
            continue
        k = len(found)
        p_corr = [min(1.0, p * k) for *_, p, _ in found]
        direction = all(mc > mn for _, mc, mn, _, _ in found)
        p = max(p_corr)
        detail = "log-loss change vs no change: " + "; ".join(
            f"{_NAMES.get(mt, mt)} {_fmt(mc)} vs {_fmt(mn)} (p = {pc:.2g})"
            for (mt, mc, mn, _, _), pc in zip(found, p_corr, strict=True))
        rows.add("F8", key, test=f"paired t-test per method (change vs no change, subject means), Bonferroni over "
                 f"the {k} methods; largest corrected p", n=min(n for *_, n in found), p=p, direction=direction,
                 status=_status(direction, p), detail=detail)


def _beta_claims(rows: _Rows, betas: pd.DataFrame | None, compare_test: pd.DataFrame | None,
                 compare_reason: str) -> None:
    if compare_test is None or compare_test.empty:
        rows.untested("F9", {}, compare_reason)
    else:
        r = compare_test.iloc[0]
        own, other = (r["mean_a"], r["mean_b"]) if r["a"] == "own" else (r["mean_b"], r["mean_a"])
        direction = bool(own < other)
        p = float(r["p_unc"])
        rows.add("F9", {}, test=str(r["test"]), n=int(r["n"]), p=p, direction=direction,
                 status=_status(direction, p), detail=f"held-out RBII-2 log-loss: own β* {own:.4g} vs ¬β* "
                 f"{other:.4g}, t({r['df']:.0f}) = {r['t']:.2f}")
    if betas is None or not {JOYSTICK, SNP} <= set(betas["interface"].astype(str)):
        rows.untested("F10", {}, "no betas.csv with joystick3 and snp subjects")
        return
    b = betas[betas["interface"].isin([JOYSTICK, SNP])]
    means = b.groupby("interface")["beta"].mean()
    medians = b.groupby("interface")["beta"].median()
    counts = b.groupby("interface")["beta"].size()
    direction = bool(means[JOYSTICK] > means[SNP])
    rows.add("F10", {}, test="direction of mean β* between interfaces; the source names no test", n=int(counts.sum()),
             p=np.nan, direction=direction, status="reproduced" if direction else "not reproduced",
             detail=f"β*: joystick mean {means[JOYSTICK]:.3g} (median {medians[JOYSTICK]:.3g}, n = {counts[JOYSTICK]})"
                    f" vs Sip-N-Puff mean {means[SNP]:.3g} (median {medians[SNP]:.3g}, n = {counts[SNP]})")


def _assistance_claims(rows: _Rows, am: pd.DataFrame | None, no_data: str) -> None:
    ids = ["F11", "F12", "F13", "F14", "F15"]
    if am is None or am.empty:
        for fid in ids:
            rows.untested(fid, {}, no_data)
        return
    # F11: between interfaces, per group × assistance
    if am["interface"].nunique() < 2 or not {JOYSTICK, SNP} <= set(am["interface"]):
        rows.untested("F11", {}, "needs joystick3 and snp subjects")
    else:
        for key, part in _groups(am, ["group", "assistance"]):
            try:
                r = welch_ttest(part[part["interface"].isin([JOYSTICK, SNP])], "completion_time_s", "interface",
                                "subject").iloc[0]
            except StatsError as exc:
                rows.untested("F11", key, exc.message)
                continue
            mj, ms = (r["mean_a"], r["mean_b"]) if r["a"] == JOYSTICK else (r["mean_b"], r["mean_a"])
            direction = bool(ms > mj)
            p = float(r["p_unc"])
            rows.add("F11", key, test="Welch t-test of subject mean completion time, Sip-N-Puff vs joystick",
                     n=int(r["n_a"] + r["n_b"]), p=p, direction=direction, status=_status(direction, p),
                     detail=f"completion time (s): Sip-N-Puff {ms:.3g} vs joystick {mj:.3g}, t({r['df']:.1f}) = "
                            f"{r['t']:.2f}, n = {r['n_a']}+{r['n_b']}")
    levels = set(am["assistance"])
    if len(levels) < 2 or "teleop" not in levels:
        reason = (f"one assistance level in this run ({', '.join(sorted(map(str, levels)))}): the comparison "
                  "needs teleop and shared-autonomy trials")
        for fid in ("F12", "F13", "F14", "F15"):
            rows.untested(fid, {}, reason)
        return
    scen = _groups(am, ASSIST_SCENARIO)
    for key, part in scen:
        shared = [a for a in ("rbii1", "rbii2") if a in set(part["assistance"])]
        if not shared:
            rows.untested("F12", key, "no RBII-1 or RBII-2 trials")
            rows.untested("F14", key, "no RBII-1 or RBII-2 trials")
            continue
        _posthoc_claim(rows, "F12", key, part, "completion_time_s", "assistance", [(a, "teleop") for a in shared],
                       lower=True)
        _posthoc_claim(rows, "F14", key, part, "mode_switches", "assistance", [("teleop", a) for a in shared],
                       lower=False)
    uninjured = [(k, p) for k, p in scen if k["group"] == UNINJURED]
    if not uninjured:
        rows.untested("F13", {"group": UNINJURED}, "no uninjured subjects in this run")
    for key, part in uninjured:
        if not {"rbii1", "rbii2"} <= set(part["assistance"]):
            rows.untested("F13", key, "needs RBII-1 and RBII-2 trials")
            continue
        _posthoc_claim(rows, "F13", key, part, "completion_time_s", "assistance", [("rbii2", "rbii1")], lower=True)
    if not {"rbii1", "rbii2"} <= levels:
        rows.untested("F15", {}, "needs RBII-1 and RBII-2 trials")
    else:
        _direction_claim(rows, "F15", {}, am[am["assistance"].isin(["rbii1", "rbii2"])], "mode_switches",
                         "assistance", lambda m: m["rbii2"] < m["rbii1"], "RBII-2 below RBII-1, all subjects")


def _subjective_claims(rows: _Rows, likert: pd.DataFrame | None) -> None:
    if likert is None or likert.empty:
        rows.untested("F16", {}, "no Likert answers (likert.csv)")
        return
    for question, part in likert.groupby("question", sort=True):
        key = {"question": question}
        g = part[part["assistance"].isin(["rbii1", "rbii2"])].groupby("assistance")["answer"]
        stats = g.agg(["mean", "std", "size"])
        if not {"rbii1", "rbii2"} <= set(stats.index):
            rows.untested("F16", key, "needs answers after RBII-1 and RBII-2 trials")
            continue
        direction = bool(stats.loc["rbii2", "mean"] > stats.loc["rbii1", "mean"])
        n_subj = int(part[part["assistance"].isin(["rbii1", "rbii2"])]["subject"].nunique())
        rows.add("F16", key, test="direction of mean answers (higher = better); Table 6.1 gives means ± sd, no test",
                 n=n_subj, p=np.nan, direction=direction, status="reproduced" if direction else "not reproduced",
                 detail=f"RBII-2 {stats.loc['rbii2', 'mean']:.2f} ± {stats.loc['rbii2', 'std']:.2f} vs RBII-1 "
                        f"{stats.loc['rbii1', 'mean']:.2f} ± {stats.loc['rbii1', 'std']:.2f} "
                        f"({int(stats.loc['rbii2', 'size'])}/{int(stats.loc['rbii1', 'size'])} answers)")


def _observer_claims(rows: _Rows, human: pd.DataFrame | None, trial_table: pd.DataFrame | None) -> None:
    if human is None or human.empty:
        rows.untested("F17", {}, "no observers' predictions (/sa/human_prediction) in this run")
        return
    if trial_table is None or "rbii2" not in set(trial_table["method"]):
        rows.untested("F17", {}, "no RBII-2 predictions")
        return
    ids = set(human["trial_id"])
    auto = trial_table[(trial_table["method"] == "rbii2") & trial_table["trial_id"].isin(ids)]
    if auto.empty:
        rows.untested("F17", {}, "the observed trials were not replayed")
        return
    h = human.assign(correct=human["correct"].astype(bool), unsure=human["unsure"].astype(bool))
    h_correct = 100.0 * float(h["correct"].mean())
    h_unsure = 100.0 * float(h["unsure"].mean())
    a_correct = float(auto["pct_correct_confident"].mean())
    a_unc = float(auto["pct_uncertain"].mean())
    direction = a_correct >= h_correct
    rows.add("F17", {}, test="direction of shares over the observed trials (observers: correct answers; RBII-2: "
             "correct & confident steps); the source names no test", n=int(h["trial_id"].nunique()), p=np.nan,
             direction=direction, status="reproduced" if direction else "not reproduced",
             detail=f"correct %: RBII-2 {a_correct:.1f} vs observers {h_correct:.1f}; unsure %: RBII-2 "
                    f"{a_unc:.1f} vs observers {h_unsure:.1f} ({len(h)} observer answers)")


def check_findings(
    sm: pd.DataFrame | None,
    am: pd.DataFrame | None,
    betas: pd.DataFrame | None = None,
    compare_test: pd.DataFrame | None = None,
    likert: pd.DataFrame | None = None,
    human: pd.DataFrame | None = None,
    trial_table: pd.DataFrame | None = None,
    *,
    inference_reason: str = "no inference trials",
    assistance_reason: str = "no teleop or shared-autonomy trials",
    compare_reason: str = "no betas_compare.csv (sa fit-beta --compare)",
) -> pd.DataFrame:
    """Check every claim of :data:`CLAIMS` on a run (see the module docstring).

    Args:
        sm: inference subject means (:func:`sa_cli.stats.metrics.subject_means`), or None.
        am: assistance subject means (:func:`sa_cli.stats.metrics.assistance_means`), or None.
        betas: ``betas.csv``.
        compare_test: the own-vs-¬β* test (:func:`sa_cli.pipelines.fit_beta.compare_test`).
        likert: Likert answers with ``assistance`` labelled teleop/rbii1/rbii2.
        human: ``metrics/human_inference``.
        trial_table: ``metrics/trial_metrics`` (for the observed trials' RBII-2 shares).
        inference_reason / assistance_reason / compare_reason: why the data is missing, when it is.

    Returns:
        One row per claim × scenario, :data:`FINDING_COLUMNS`, in claim order.
    """
    rows = _Rows()
    _inference_claims(rows, sm, inference_reason)
    _beta_claims(rows, betas, compare_test, compare_reason)
    _assistance_claims(rows, am, assistance_reason)
    _subjective_claims(rows, likert)
    _observer_claims(rows, human, trial_table)
    seen = {r["id"] for r in rows.rows}
    for c in CLAIMS:
        if c.id not in seen:
            rows.untested(c.id, {}, "this run has no trials of the scenarios the claim is about")
    out = pd.DataFrame(rows.rows, columns=FINDING_COLUMNS)
    order = {c.id: i for i, c in enumerate(CLAIMS)}
    out["_o"] = out["id"].map(order)
    return out.sort_values("_o", kind="mergesort").drop(columns="_o").reset_index(drop=True)


def claim_summary(findings: pd.DataFrame) -> pd.DataFrame:
    """Per claim: scenarios tested and reproduced (``k of n``), for one-line summaries."""
    rows = []
    for c in CLAIMS:
        part = findings[findings["id"] == c.id]
        tested = part[part["status"] != "not tested"]
        rep = int((tested["status"] == "reproduced").sum())
        rows.append({"id": c.id, "claim": c.text, "n_scenarios": len(tested), "n_reproduced": rep,
                     "status": "not tested" if tested.empty else "reproduced" if rep == len(tested)
                     else "not reproduced" if rep == 0 else f"reproduced in {rep} of {len(tested)} scenarios"})
    return pd.DataFrame(rows)
