"""`sa stats summarize RUN`: metrics tables into RUN/metrics/, statistics into RUN/stats/ (DESIGN §4).

Reads the run directory of ``sa infer replay`` (and optionally the Likert answers of the simulator
and the β tables of ``sa fit-beta``), writes tidy CSV + Parquet tables, runs the per-scenario
statistics of §6.6 and checks the dissertation's qualitative findings (``stats/findings.csv``),
each marked reproduced or not with the test and p-value that decided it.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from sa_cli.errors import SchemaError, StatsError
from sa_cli.outputs import check_writable, require_complete, write_json, write_table
from sa_cli.stats.anova import anova_by
from sa_cli.stats.metrics import (
    CONFIDENCE_THRESHOLD,
    N_BINS,
    NON_PROBABILISTIC,
    assistance_means,
    binned_metrics,
    load_run,
    subject_means,
    trial_metrics,
)
from sa_cli.stats.posthoc import pairwise_ttests, stars, welch_ttest
from sa_cli.stats.subjective import likert_summary, likert_wilcoxon

SCENARIO = ["group", "interface", "change_of_intent"]
METHOD_ORDER = ["amnesic", "memory", "rbii1", "rbii2"]
ALPHA = 0.05

#: Findings of dissertation ch. 6 checked on every summarized run (id, text).
FINDINGS = [
    ("F1", "Amnesic has the lowest correct & confident share"),
    ("F2", "RBII-2 ahead of RBII-1 (correct & confident) on change-of-intent trials"),
    ("F3", "Memory-based worse than RBII-2 on change-of-intent log-loss"),
    ("F4", "A subject's own β* gives lower log-loss than other subjects' β* (¬β*)"),
    ("F5", "Higher β* for joystick than for Sip-N-Puff users"),
    ("F6", "Shared autonomy lowers completion time and mode switches versus teleoperation"),
    ("F7", "RBII-2 lowers completion time and mode switches more than RBII-1"),
]
FINDING_COLUMNS = ["id", "finding", "status", "test", "p", "stars", "detail"]


@dataclass
class SummaryResult:
    """What `summarize_run` wrote and found."""

    run_dir: Path
    tables: dict[str, Path] = field(default_factory=dict)
    findings: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=FINDING_COLUMNS))
    failures: list[str] = field(default_factory=list)


def _read_csv(path: Path, required: Sequence[str]) -> pd.DataFrame:
    try:
        df = pd.read_csv(path)
    except FileNotFoundError:
        raise SchemaError("file not found", path) from None
    except Exception as exc:
        raise SchemaError(f"not a readable CSV table: {exc}", path) from None
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise SchemaError(f"missing column(s): {', '.join(missing)}", path)
    return df


def _pick(explicit: str | Path | None, *candidates: Path) -> Path | None:
    if explicit is not None:
        return Path(explicit)
    return next((c for c in candidates if c.exists()), None)


def _replay_inputs(run: Path) -> tuple[list[Path], list[Path]]:
    """From RUN/manifest.json of `sa infer replay`: the betas file it used, and the folders around its
    recordings where a study keeps likert.csv (the logs folder and its parent, as `sa simulate study` lays
    them out)."""
    try:
        manifest = json.loads((run / "manifest.json").read_text())
    except (OSError, ValueError):
        return [], []
    betas = [Path(manifest["betas"])] if manifest.get("betas") else []
    dirs: list[Path] = []
    for item in manifest.get("inputs", [])[:1]:
        path = Path(item.get("path", "")) if isinstance(item, dict) else Path(str(item))
        base = path if path.is_dir() else path.parent
        dirs += [base, base.parent]
    return betas, dirs


def summarize_run(
    run_dir: str | Path,
    *,
    likert: str | Path | None = None,
    betas: str | Path | None = None,
    betas_compare: str | Path | None = None,
    threshold: float = CONFIDENCE_THRESHOLD,
    n_bins: int = N_BINS,
    posthoc: str = "bonferroni",
    force: bool = False,
    on_progress: Callable[[str], None] | None = None,
) -> SummaryResult:
    """Write RUN/metrics/*.{csv,parquet} and RUN/stats/*.csv and check the findings.

    Likert and β tables default to ``RUN/likert.csv``, ``RUN/betas.csv``, ``RUN/betas_compare.csv``,
    the betas file `sa infer replay --betas` recorded in RUN/manifest.json, and a likert.csv in the
    folder of the recordings or its parent
    (or beside ``betas``) when they exist.

    Args:
        run_dir: run directory of ``sa infer replay``.
        likert: Likert answers (subject, group, interface, task, trial, stage, assistance, question, answer).
        betas: ``betas.csv`` of ``sa fit-beta``.
        betas_compare: ``betas_compare.csv`` of ``sa fit-beta --compare``.
        threshold: confidence threshold C of the labels.
        n_bins: fraction-observed bins.
        posthoc: ``bonferroni`` or ``holm``.
        force: overwrite existing tables.
        on_progress: called with a short description before each stage.

    Returns:
        The written paths, the findings table and the analyses that could not run.

    Raises:
        SchemaError: the run directory or an input table is malformed.
        OutputExistsError: outputs exist and not ``force``.
    """
    run = Path(run_dir)
    say = on_progress or (lambda _msg: None)
    res = SummaryResult(run)
    if (run / "trials.parquet").exists():
        require_complete(run)  # a run without manifest.json was interrupted: its tables may be partial
    check_writable(run / "metrics" / "trial_metrics.csv", force)
    trials, predictions = load_run(run)
    recorded_betas, study_dirs = _replay_inputs(run)
    likert_path = _pick(likert, run / "likert.csv", *(d / "likert.csv" for d in study_dirs))
    betas_path = _pick(betas, run / "betas.csv", *recorded_betas)
    compare_path = _pick(betas_compare, *([betas_path.parent / f"{betas_path.stem}_compare.csv"] if betas_path else []),
                         run / "betas_compare.csv")

    say("metrics")
    tm = trial_metrics(trials, predictions, threshold)
    bm = binned_metrics(trials, predictions, n_bins, threshold)
    sm = subject_means(tm)
    am = assistance_means(trials)
    metrics = {"trial_metrics": tm, "binned_metrics": bm, "subject_means": sm, "assistance_means": am}
    lk = None
    if likert_path is not None:
        lk = _read_csv(likert_path, ["subject", "assistance", "question", "answer"])
        lk["subject"] = lk["subject"].astype(str)
        from sa_cli.stats.metrics import assistance_label

        lk["assistance"] = assistance_label(lk.get("stage", pd.Series("", index=lk.index)), lk["assistance"])
        metrics["likert_summary"] = likert_summary(lk, by=["question", "assistance"])
    for name, df in metrics.items():
        for ext in ("csv", "parquet"):
            res.tables[f"metrics/{name}.{ext}"] = write_table(df, run / "metrics" / f"{name}.{ext}", force=True)

    say("statistics")
    stats: dict[str, pd.DataFrame] = {}
    stats.update(_inference_stats(sm, posthoc, res.failures))
    stats.update(_assistance_stats(am, posthoc, res.failures))
    bt = bc = None
    if betas_path is not None:
        bt = _read_csv(betas_path, ["subject", "interface", "beta"])
        if bt["interface"].nunique() == 2:
            try:
                stats["beta_interface_welch"] = welch_ttest(bt, "beta", "interface")
                lb = bt.assign(log_beta=np.log(bt["beta"].clip(lower=1e-12)))
                stats["log_beta_interface_welch"] = welch_ttest(lb, "log_beta", "interface")
            except StatsError as exc:
                res.failures.append(f"β between interfaces: {exc.message}")
    if compare_path is not None and compare_path.exists():
        bc = _read_csv(compare_path, ["subject"])
        try:
            stats["beta_compare_ttest"] = _beta_compare_test(bc)
        except StatsError as exc:
            res.failures.append(f"own β* vs ¬β*: {exc.message}")
    if lk is not None:
        stats["likert_wilcoxon"] = likert_wilcoxon(lk, padjust=posthoc)  # type: ignore[arg-type]
    res.findings = check_findings(sm, am, bt, bc)
    stats["findings"] = res.findings
    for name, df in stats.items():
        if df.columns.empty:
            continue  # an analysis that produced nothing (listed in failures)
        res.tables[f"stats/{name}.csv"] = write_table(df, run / "stats" / f"{name}.csv", force=True)
    res.tables["stats/summary.json"] = write_json(run / "stats" / "summary.json", {
        "inputs": {"likert": likert_path, "betas": betas_path, "betas_compare": compare_path},
        "threshold": threshold, "n_bins": n_bins, "posthoc": posthoc, "failures": res.failures,
        "findings": json.loads(res.findings.to_json(orient="records")),
    }, force=True)
    return res


def _inference_stats(sm: pd.DataFrame, posthoc: str, failures: list[str]) -> dict[str, pd.DataFrame]:
    """Per-scenario RM ANOVA (method within subject) + post-hoc, for both inference measures."""
    anovas, posts, mixed = [], [], []
    for dv in ("pct_correct_confident", "mean_logloss"):
        d = sm if dv != "mean_logloss" else sm[~sm["method"].isin(NON_PROBABILISTIC)]
        table, fails = anova_by(d, SCENARIO, dv, "method", "subject")
        failures += [f"{dv} {dict(zip(SCENARIO, k, strict=True))}: {m}" for k, m in fails]
        anovas.append(table.assign(dv=dv))
        for key, part in d.groupby(SCENARIO, observed=True, sort=True):
            try:
                ph = pairwise_ttests(part, dv, "method", "subject", padjust=posthoc)  # type: ignore[arg-type]
            except StatsError:
                continue
            for col, val in zip(SCENARIO, key, strict=True):
                ph[col] = val
            posts.append(ph.assign(dv=dv))
        if d["interface"].nunique() >= 2:
            table, fails = anova_by(d, ["group", "change_of_intent"], dv, "method", "subject", between="interface")
            failures += [f"mixed {dv}: {m}" for _, m in fails]
            mixed.append(table.assign(dv=dv))
    out = {"inference_anova": _front(pd.concat(anovas, ignore_index=True)),
           "inference_posthoc": _front(pd.concat(posts, ignore_index=True)) if posts else pd.DataFrame()}
    if mixed:
        out["inference_mixed_anova"] = _front(pd.concat(mixed, ignore_index=True))
    return out


def _assistance_stats(am: pd.DataFrame, posthoc: str, failures: list[str]) -> dict[str, pd.DataFrame]:
    """Teleop vs RBII-1 vs RBII-2 (within subject) per group × interface: completion time, mode switches."""
    anovas, posts = [], []
    for dv in ("completion_time_s", "mode_switches"):
        if am["assistance"].nunique() < 2:
            failures.append(f"{dv}: fewer than two assistance levels")
            continue
        table, fails = anova_by(am, ["group", "interface"], dv, "assistance", "subject")
        failures += [f"{dv} {k}: {m}" for k, m in fails]
        anovas.append(table.assign(dv=dv))
        for key, part in am.groupby(["group", "interface"], observed=True, sort=True):
            try:
                ph = pairwise_ttests(part, dv, "assistance", "subject", padjust=posthoc)  # type: ignore[arg-type]
            except StatsError:
                continue
            ph["group"], ph["interface"] = key
            posts.append(ph.assign(dv=dv))
    out = {}
    if anovas:
        out["assistance_anova"] = _front(pd.concat(anovas, ignore_index=True))
    if posts:
        out["assistance_posthoc"] = _front(pd.concat(posts, ignore_index=True))
    return out


def _front(df: pd.DataFrame) -> pd.DataFrame:
    first = [c for c in ["dv", *SCENARIO] if c in df.columns]
    return df[first + [c for c in df.columns if c not in first]]


def _own_other_columns(bc: pd.DataFrame) -> tuple[str, str]:
    """The own-β* and ¬β* log-loss columns of betas_compare.csv (names vary across versions)."""
    own = next((c for c in ("logloss_own", "own_logloss", "logloss_beta_star", "logloss") if c in bc.columns), None)
    other = next((c for c in ("logloss_other", "other_logloss", "logloss_not_beta_star", "logloss_others",
                              "logloss_not_own") if c in bc.columns), None)
    if own is None or other is None:
        raise SchemaError(f"betas_compare.csv: cannot find own/other log-loss columns in {list(bc.columns)}")
    return own, other


def _beta_compare_test(bc: pd.DataFrame) -> pd.DataFrame:
    own, other = _own_other_columns(bc)
    long = pd.concat([
        pd.DataFrame({"subject": bc["subject"], "beta": "own", "logloss": bc[own]}),
        pd.DataFrame({"subject": bc["subject"], "beta": "other", "logloss": bc[other]}),
    ])
    return pairwise_ttests(long, "logloss", "beta", "subject", padjust="none")


# ----------------------------------------------------------------------------------------------
# findings


def _status(direction: bool, p: float) -> str:
    if not np.isfinite(p):
        return "not tested"
    if direction and p < ALPHA:
        return "reproduced"
    return "direction only (not significant)" if direction else "not reproduced"


def _row(fid: str, status: str, test: str, p: float, detail: str) -> dict:
    text = dict(FINDINGS)[fid]
    return {"id": fid, "finding": text, "status": status, "test": test, "p": p, "stars": stars(p), "detail": detail}


def _pair(ph: pd.DataFrame, a: str, b: str) -> pd.Series | None:
    hit = ph[((ph["a"] == a) & (ph["b"] == b)) | ((ph["a"] == b) & (ph["b"] == a))]
    return None if hit.empty else hit.iloc[0]


def _mean_of(row: pd.Series, level: str) -> float:
    return float(row["mean_a"] if row["a"] == level else row["mean_b"])


def check_findings(sm: pd.DataFrame, am: pd.DataFrame, betas: pd.DataFrame | None,
                   betas_compare: pd.DataFrame | None) -> pd.DataFrame:
    """Test each dissertation finding of :data:`FINDINGS` on this run, honestly.

    A finding is "reproduced" when the effect has the dissertation's direction and the named test
    gives p < .05 (all of them, for compound findings: the largest p is reported); "partly reproduced
    (k of n comparisons)" when only some comparisons of a compound finding hold; "direction only"
    when the direction holds without significance; "not reproduced" otherwise; "not tested" when the
    data for it are missing.

    Args:
        sm: subject means (:func:`sa_cli.stats.metrics.subject_means`).
        am: assistance means (:func:`sa_cli.stats.metrics.assistance_means`).
        betas: ``betas.csv`` or None.
        betas_compare: ``betas_compare.csv`` or None.

    Returns:
        One row per finding, :data:`FINDING_COLUMNS`.
    """
    rows = []
    # F1: pooled over scenarios: subject × method means
    pooled = sm.groupby(["subject", "method"], as_index=False, observed=True)["pct_correct_confident"].mean()
    try:
        ph = pairwise_ttests(pooled, "pct_correct_confident", "method", "subject")
        means = pooled.groupby("method")["pct_correct_confident"].mean()
        others = [m for m in means.index if m != "amnesic"]
        if "amnesic" not in means.index or not others:
            raise StatsError("amnesic or other methods missing")
        pairs = [_pair(ph, "amnesic", m) for m in others]
        p = max(float(r["p_corr"]) for r in pairs if r is not None)
        lowest = means.idxmin() == "amnesic"
        rows.append(_row("F1", _status(lowest, p), "paired t-tests vs each method, Bonferroni over all pairs "
                         "(subject means over all non-training trials)", p,
                         "means %: " + ", ".join(f"{m} {v:.1f}" for m, v in means.items())))
    except StatsError as exc:
        rows.append(_row("F1", "not tested", "", np.nan, exc.message))
    coi = sm[sm["change_of_intent"]]
    for fid, dv, a, b, better in [("F2", "pct_correct_confident", "rbii2", "rbii1", "higher"),
                                  ("F3", "mean_logloss", "memory", "rbii2", "higher")]:
        d = coi.groupby(["subject", "method"], as_index=False, observed=True)[dv].mean().dropna(subset=[dv])
        d = d[d["method"].isin([a, b])]
        try:
            r = pairwise_ttests(d, dv, "method", "subject", padjust="none").iloc[0]
            ma, mb = _mean_of(r, a), _mean_of(r, b)
            rows.append(_row(fid, _status(ma > mb if better == "higher" else ma < mb, float(r["p_unc"])),
                             f"paired t-test {a} vs {b} on {dv}, change-of-intent trials", float(r["p_unc"]),
                             f"{a} {ma:.3g} vs {b} {mb:.3g}, t({r['df']:.0f}) = {r['t']:.2f}, n = {r['n']}"))
        except (StatsError, IndexError) as exc:
            rows.append(_row(fid, "not tested", "", np.nan, getattr(exc, "message", str(exc))))
    # F4
    if betas_compare is not None:
        try:
            r = _beta_compare_test(betas_compare).iloc[0]
            m_own, m_other = _mean_of(r, "own"), _mean_of(r, "other")
            rows.append(_row("F4", _status(m_own < m_other, float(r["p_unc"])),
                             "paired t-test of RBII-2 log-loss with own β* vs ¬β* (betas_compare.csv)",
                             float(r["p_unc"]), f"own {m_own:.4g} vs other {m_other:.4g}, t({r['df']:.0f}) = "
                             f"{r['t']:.2f}, n = {r['n']}"))
        except (SchemaError, StatsError) as exc:
            rows.append(_row("F4", "not tested", "", np.nan, exc.message))
    else:
        rows.append(_row("F4", "not tested", "", np.nan, "no betas_compare.csv"))
    # F5
    if betas is not None and {"joystick3", "snp"} <= set(betas["interface"]):
        b = betas[betas["interface"].isin(["joystick3", "snp"])]
        try:
            r = welch_ttest(b, "beta", "interface").iloc[0]
            mj, ms = _mean_of(r, "joystick3"), _mean_of(r, "snp")
            rows.append(_row("F5", _status(mj > ms, float(r["p_unc"])), "Welch t-test of β* between interfaces",
                             float(r["p_unc"]), f"joystick {mj:.3g} vs Sip-N-Puff {ms:.3g}, t({r['df']:.1f}) = "
                             f"{r['t']:.2f}, n = {r['n_a']}+{r['n_b']}"))
        except StatsError as exc:
            rows.append(_row("F5", "not tested", "", np.nan, exc.message))
    else:
        rows.append(_row("F5", "not tested", "", np.nan, "no betas.csv with joystick3 and snp subjects"))
    # F6, F7: pooled over groups and interfaces, subject × assistance means
    for fid, pairs in [("F6", [("rbii1", "teleop"), ("rbii2", "teleop")]), ("F7", [("rbii2", "rbii1")])]:
        try:
            ps, ok, parts, held = [], True, [], 0
            for dv in ("completion_time_s", "mode_switches"):
                d = am[am["assistance"].isin(["teleop", "rbii1", "rbii2"])]
                ph = pairwise_ttests(d, dv, "assistance", "subject")
                for a, b in pairs:
                    r = _pair(ph, a, b)
                    if r is None:
                        raise StatsError(f"no {a} or {b} trials")
                    ma, mb = _mean_of(r, a), _mean_of(r, b)
                    ok &= ma < mb
                    ps.append(float(r["p_corr"]))
                    held += int(ma < mb and float(r["p_corr"]) < ALPHA)
                    parts.append(f"{dv} {a} {ma:.3g} vs {b} {mb:.3g} (p = {float(r['p_corr']):.2g})")
            status = _status(ok, max(ps))
            if status != "reproduced" and held:
                status = f"partly reproduced ({held} of {len(ps)} comparisons)"
            rows.append(_row(fid, status, "paired t-tests over subject means, Bonferroni over the "
                             "three assistance pairs; largest p reported", max(ps), "; ".join(parts)))
        except StatsError as exc:
            rows.append(_row(fid, "not tested", "", np.nan, exc.message))
    return pd.DataFrame(rows, columns=FINDING_COLUMNS)
