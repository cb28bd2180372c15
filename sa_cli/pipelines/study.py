"""`sa study`: a lab's recorded study → trial table → tests → run directory (docs/studies.md).

I/O only: discovering the sessions a study file describes, reading them through
:func:`sa_cli.replay.reader.decode_recording` (any recording format: MCAP, ROS1/ROS2 bags, bag2csv
folders), reading the configuration table and the questionnaire export, and writing the run
directory. The segmentation and metrics are :mod:`sa_cli.study`, the analysis
:func:`sa_cli.study.analysis.analyze_table`, the figures and report :mod:`sa_cli.report.results`.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sa_cli.errors import ConfigError, SaError, StatsError
from sa_cli.outputs import read_table, run_directory, write_json, write_manifest, write_table, write_text
from sa_cli.parallel import ExecutorConfig, Progress, map_ordered
from sa_cli.replay.reader import decode_recording
from sa_cli.stats.questionnaire import likert_scores, tlx_scores
from sa_cli.study.metrics import MetricError, evaluate
from sa_cli.study.segment import SegmentError, Window, assign_ids, id_text, pair_markers, recording_window
from sa_cli.study.spec import CountMetric, DistanceMetric, FinalMetric, Study, load_study

#: Fixed columns of the trial table around the factor fields (docs/studies.md).
FIXED_COLUMNS = ["trial", "trial_id", "session"]


@dataclass(frozen=True)
class Session:
    """One session recording: its path, the path relative to the root, and the pattern's fields."""

    path: Path
    rel: str
    fields: dict[str, str]


@dataclass
class SessionResult:
    """What reading one session gave: trial rows, the number of trials found, problems."""

    session: Session
    rows: list[dict[str, Any]] = field(default_factory=list)
    n_found: int = 0
    problems: list[str] = field(default_factory=list)
    skipped: bool = False


@dataclass
class StudyTrials:
    """The trial table of a study and everything found on the way."""

    study: Study
    sessions: list[SessionResult]
    trials: pd.DataFrame
    problems: list[tuple[str, str]]  # (path, problem)
    seconds: float = 0.0

    @property
    def n_sessions(self) -> int:
        return sum(1 for s in self.sessions if not s.skipped)


# ----------------------------------------------------------------------------------------------
# discovery


def discover(study: Study) -> tuple[list[Session], list[tuple[str, str]]]:
    """The sessions under the study's root that ``sessions.glob`` finds and ``sessions.pattern`` matches.

    Returns:
        (sessions in path order, problems (path, message) of paths that were skipped).

    Raises:
        ConfigError: the root is missing, the glob finds nothing, or the pattern matches none of it.
    """
    root = study.root
    if not root.is_dir():
        raise ConfigError(f"study.root: {root} is not a folder (expected the data root, relative to the study "
                          "file; --root overrides it)", study.path)
    spec = study.sessions
    found = sorted(p for p in root.glob(spec.glob) if not any(part.startswith(".") for part in
                                                              p.relative_to(root).parts))
    if not found:
        raise ConfigError(f"sessions.glob: {spec.glob!r} matched nothing under {root} (expected the session "
                          "recordings, e.g. \"sessions/*\" or \"**/*.mcap\")", study.path)
    rx = spec.regex()
    sessions, problems, unmatched = [], [], []
    levels = {f: [str(v) for v in lv] for f, lv in study.design.levels.items()}
    for p in found:
        rel = p.relative_to(root).as_posix()
        m = rx.fullmatch(rel)
        if m is None:
            unmatched.append(rel)
            continue
        fields = dict(m.groupdict())
        bad = ""
        for name, vmap in spec.values.items():
            if fields[name] in vmap:
                fields[name] = vmap[fields[name]]
            else:
                bad = (f"{name} {fields[name]!r} is not in sessions.values.{name} "
                       f"(expected one of: {', '.join(vmap)})")
        for name, lv in levels.items():
            if not bad and name in fields and fields[name] not in lv:
                bad = f"{name} {fields.get(name)!r} is not a level in design.levels.{name} ({', '.join(lv)})"
        if bad:
            problems.append((str(p), f"{bad}; session skipped"))
            continue
        sessions.append(Session(p, rel, fields))
    if not sessions and unmatched:
        raise ConfigError(f"sessions.pattern: {spec.pattern!r} matched none of the {len(unmatched)} path(s) "
                          f"sessions.glob found (e.g. {unmatched[0]!r}); expected the pattern to describe the "
                          "path relative to the root", study.path)
    problems += [(str(root / rel), "does not match sessions.pattern; skipped") for rel in unmatched]
    return sessions, problems


# ----------------------------------------------------------------------------------------------
# configuration table and trial windows


def load_configs(study: Study) -> dict[str, dict[str, Any]] | None:
    """The configuration table keyed by trial id (None when the study has none).

    Raises:
        ConfigError: the file is missing or unreadable (naming the file).
    """
    name = study.trials.configs
    if not name:
        return None
    path = study.root / name
    if not path.is_file():
        raise ConfigError(f"trials.configs: {path} not found (expected a JSON or CSV table relative to the root)",
                          study.path)
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(path.read_text())
            if isinstance(data, list):
                key = study.trials.config_key
                return {id_text(r[key]): dict(r) for r in data if isinstance(r, dict) and key in r}
            if not isinstance(data, dict):
                raise ConfigError("expected a JSON object keyed by trial id (or a list of records)", path)
            return {id_text(k): (v if isinstance(v, dict) else {"value": v}) for k, v in data.items()}
        df = read_table(path, error=ConfigError, what="the configuration table")
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot read the configuration table: {exc}", path) from None
    key = study.trials.config_key
    if key not in df.columns:
        raise ConfigError(f"trials.config_key: no column {key!r} (columns: {', '.join(map(str, df.columns))})",
                          path)
    return {id_text(r[key]): r for r in df.to_dict("records")}


def load_windows(study: Study) -> dict[str, list[tuple[float, float, str]]]:
    """``split = "table"``: trial windows per session (relative path) from the windows CSV."""
    path = study.root / study.trials.windows
    df = read_table(path, error=ConfigError, what="trials.windows", dtype={"session": str, "trial_id": str})
    need = ["session", "start_s", "end_s"]
    if any(c not in df.columns for c in need):
        raise ConfigError(f"expected columns {', '.join(need)} (and optionally trial_id); found "
                          f"{', '.join(map(str, df.columns))}", path)
    out: dict[str, list[tuple[float, float, str]]] = {}
    for r in df.itertuples(index=False):
        tid = getattr(r, "trial_id", "")
        out.setdefault(str(r.session), []).append((float(r.start_s), float(r.end_s),
                                                   "" if pd.isna(tid) else str(tid)))
    return out


def _needed_topics(study: Study) -> set[str]:
    t = study.trials
    topics = {m.topic for m in study.metrics.values() if isinstance(m, (CountMetric, FinalMetric, DistanceMetric))}
    topics |= {x for x in (t.marker_topic, t.id_topic) if x}
    topics |= {f.topic for f in t.factors.values()}
    return topics


def trial_factors(study: Study, rec: Any, windows: list[Window]) -> tuple[list[dict[str, str] | None], list[str]]:
    """The ``trials.factors`` of each window: the field on the last message at or before the trial's start, else
    on the first message inside it, mapped by the factor's ``values`` (None: the trial is skipped, see problems).

    Raises:
        SegmentError: the recording lacks a factor's topic or field (the session is skipped).
    """
    out: list[dict[str, str] | None] = [{} for _ in windows]
    problems: list[str] = []
    levels = {f: [str(v) for v in lv] for f, lv in study.design.levels.items()}
    for name, fac in study.trials.factors.items():
        if fac.topic not in rec.topics:
            raise SegmentError(f"factor {name!r} needs topic {fac.topic!r}, which the recording does not hold "
                               f"(topics: {', '.join(sorted(rec.topics))})")
        tp = rec.topics[fac.topic]
        if fac.field not in tp.cols:
            raise SegmentError(f"factor {name!r} needs field {fac.field!r} of {fac.topic!r}, which has: "
                               f"{', '.join(sorted(tp.cols))}")
        ns = np.asarray(tp.log_ns)
        order = np.argsort(ns, kind="stable")
        ns_sorted = ns[order]
        col = tp.cols[fac.field]
        for i, w in enumerate(windows):
            if out[i] is None:
                continue
            k = int(np.searchsorted(ns_sorted, w.start_ns, side="right")) - 1
            if k < 0 and len(ns_sorted) and ns_sorted[0] <= w.end_ns:
                k = 0
            if k < 0:
                problems.append(f"trial {w.trial}: no {fac.topic} message for factor {name!r} before its end; "
                                "trial skipped")
                out[i] = None
                continue
            raw = id_text(col[order[k]])
            value = fac.values.get(raw, raw if not fac.values else None)
            if value is None or (name in levels and value not in levels[name]):
                problems.append(f"trial {w.trial}: {name} {raw!r} is not "
                                + (f"in trials.factors.{name}.values" if value is None else
                                   f"a level in design.levels.{name}") + "; trial skipped")
                out[i] = None
                continue
            out[i][name] = value  # type: ignore[index]
    return out, problems


def _windows(study: Study, session: Session, rec: Any, table: dict | None) -> tuple[list[Window], int]:
    """Trial windows of one session (and how many restarts were discarded)."""
    t = study.trials
    discarded = 0
    if t.split == "markers":
        if t.marker_topic not in rec.topics:
            raise SegmentError(f"no marker topic {t.marker_topic!r} (topics: {', '.join(sorted(rec.topics))})")
        mk = rec.topics[t.marker_topic]
        if t.marker_field not in mk.cols:
            raise SegmentError(f"marker topic {t.marker_topic!r} has no field {t.marker_field!r} "
                               f"(fields: {', '.join(mk.cols)})")
        spans, discarded = pair_markers(np.asarray(mk.log_ns), mk.cols[t.marker_field], t.start, t.end, t.restart)
        ids_from_table: list[str] | None = None
    elif t.split == "recording":
        spans = [recording_window([np.asarray(tp.log_ns) for tp in rec.topics.values()]
                                  or [np.array([i.first_ns, i.last_ns]) for i in rec.infos if i.first_ns])]
        ids_from_table = None
    else:
        rows = (table or {}).get(session.rel, [])
        if not rows:
            raise SegmentError(f"no windows for {session.rel!r} in {t.windows}")
        first = min(i.first_ns for i in rec.infos if i.first_ns is not None)
        spans = [(first + int(round(a * 1e9)), first + int(round(b * 1e9))) for a, b, _ in rows]
        ids_from_table = [tid for _, _, tid in rows]
    if t.id_topic:
        if t.id_topic not in rec.topics:
            raise SegmentError(f"no trial-id topic {t.id_topic!r} (topics: {', '.join(sorted(rec.topics))})")
        it = rec.topics[t.id_topic]
        if t.id_field not in it.cols:
            raise SegmentError(f"trial-id topic {t.id_topic!r} has no field {t.id_field!r} "
                               f"(fields: {', '.join(it.cols)})")
        ids = assign_ids(spans, np.asarray(it.log_ns), list(it.cols[t.id_field]), t.id_match)
    elif t.id_from_path:
        ids = [session.fields[t.id_from_path]] * len(spans)
    elif ids_from_table is not None and any(ids_from_table):
        ids = ids_from_table
    else:
        ids = [""] * len(spans)
    return [Window(i + 1, a, b, ids[i]) for i, (a, b) in enumerate(spans)], discarded


def read_session(args: tuple[Study, Session, dict | None, dict | None]) -> SessionResult:
    """Decode one session, split it into trials and compute every metric (a picklable worker)."""
    study, session, configs, table = args
    res = SessionResult(session)
    try:
        rec = decode_recording(session.path, topics=_needed_topics(study))
    except SaError as exc:
        res.problems.append(f"cannot be read: {exc.message}; session skipped")
        res.skipped = True
        return res
    except Exception as exc:  # a reader's own failure on a damaged file is this file's problem
        res.problems.append(f"cannot be read ({type(exc).__name__}: {exc}); session skipped")
        res.skipped = True
        return res
    res.problems += [f"reader: {p}" for p in rec.problems]
    try:
        windows, discarded = _windows(study, session, rec, table)
    except SegmentError as exc:
        res.problems.append(f"{exc}; session skipped")
        res.skipped = True
        return res
    try:
        factors, fac_problems = trial_factors(study, rec, windows)
    except SegmentError as exc:
        res.problems.append(f"{exc}; session skipped")
        res.skipped = True
        return res
    res.problems += fac_problems
    res.n_found = len(windows)
    if discarded:
        res.problems.append(f"{discarded} start(s) discarded by a {study.trials.restart!r} marker (not trials)")
    try:
        rows, problems = evaluate(study.metrics, rec.topics, windows, configs)
    except MetricError as exc:
        res.problems.append(f"{exc}; session skipped")
        res.skipped = True
        return res
    res.problems += problems
    by_trial = {w.trial: f for w, f in zip(windows, factors, strict=True)}
    for metric_row in rows:
        r: dict[str, object] = dict(metric_row)  # the metric values and "_window" (typed float by `evaluate`)
        w = r.pop("_window")
        assert isinstance(w, Window)
        fac = by_trial[w.trial]
        if fac is None:
            continue
        values = {**session.fields, **fac}
        prefix = {study.design.subject: values[study.design.subject]}
        prefix |= {f: values[f] for f in study.design.factors}
        prefix |= {k: v for k, v in values.items() if k not in prefix and k != study.trials.id_from_path}
        res.rows.append({**prefix, "trial": w.trial, "trial_id": w.trial_id or f"{session.rel}#{w.trial}",
                         "session": session.rel, **r})
    return res


def study_trials(study: Study, ex: ExecutorConfig | None = None,
                 on_done: Progress | None = None) -> StudyTrials:
    """Discover, read and segment every session of a study into the trial table.

    Args:
        study: the validated study.
        ex: executor for reading sessions (default: this process).
        on_done: progress callback (called with 1 per session).

    Returns:
        :class:`StudyTrials` (the table has the columns of docs/studies.md, one row per kept trial).

    Raises:
        ConfigError: the study's root, glob or pattern finds no session; the configuration table is unreadable.
    """
    start = time.perf_counter()
    sessions, problems = discover(study)
    configs = load_configs(study)
    table = load_windows(study) if study.trials.split == "table" else None
    results = map_ordered(read_session, [(study, s, configs, table) for s in sessions], ex, on_done=on_done)
    for r in results:
        problems += [(str(r.session.path), p) for p in r.problems]
    rows = [row for r in results for row in r.rows]
    fields = study.sessions.fields
    lead = [study.design.subject, *study.design.factors]
    lead += [f for f in [*fields, *study.trials.factors] if f not in lead and f != study.trials.id_from_path]
    columns = [*lead, *FIXED_COLUMNS, *study.metric_names]
    trials = pd.DataFrame(rows, columns=columns)
    for m in study.metric_names:
        trials[m] = trials[m].astype(float)
    trials["trial"] = trials["trial"].astype(int)
    return StudyTrials(study, results, trials, problems, time.perf_counter() - start)


# ----------------------------------------------------------------------------------------------
# questionnaire


def read_questionnaire(study: Study) -> tuple[pd.DataFrame, list[tuple[str, str]]]:
    """The questionnaire export as text columns (Qualtrics: row 1 names, rows 2–3 headers dropped).

    Returns:
        (the answers with the design's factor columns added, problems).

    Raises:
        ConfigError: the file is missing, unreadable or lacks a named column.
    """
    q = study.questionnaire
    assert q is not None
    path = study.root / q.file
    if not path.is_file():
        raise ConfigError(f"questionnaire.file: {path} not found (expected a CSV relative to the root)", study.path)
    df = read_table(path, error=ConfigError, what="the questionnaire", dtype=str, keep_default_na=False,
                    skiprows=[1, 2] if q.format == "qualtrics" else None)
    if q.format == "qualtrics" and len(df) and df.iloc[0].astype(str).str.startswith('{"ImportId"').any():
        raise ConfigError("looks like a Qualtrics export with a different number of header rows (an ImportId row "
                          "remained); expected three header rows", path)
    cols = [q.subject, *(f.column for f in q.factors.values())]
    if q.tlx:
        cols += [*q.tlx.ratings.values(), *q.tlx.pairs]
    if q.likert:
        cols += list(q.likert.items)
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise ConfigError(f"no column(s) {', '.join(missing)} (columns: {', '.join(df.columns)})", path)
    problems: list[tuple[str, str]] = []
    out = df.copy()
    out[study.design.subject] = df[q.subject].str.strip()
    keep = np.ones(len(df), bool)
    for name, fac in q.factors.items():
        raw = df[fac.column].str.strip()
        mapped = raw.map(fac.values) if fac.values else raw
        bad = mapped.isna()
        for i in np.flatnonzero(bad.to_numpy()):
            problems.append((str(path), f"row {i + 4}: {fac.column} {raw.iloc[i]!r} is not in "
                                        f"questionnaire.factors.{name}.values; response skipped"))
        keep &= ~bad.to_numpy()
        out[name] = mapped
    return out[keep].reset_index(drop=True), problems


# ----------------------------------------------------------------------------------------------
# the whole analysis


@dataclass
class StudyRun:
    """Everything `sa study analyze` computed (what the run directory and --json are written from)."""

    data: StudyTrials
    results: Any  # StudyResults
    questionnaire: dict[str, Any] | None
    seconds: float


def analyze_study(study: Study, ex: ExecutorConfig | None = None,
                  on_done: Progress | None = None) -> StudyRun:
    """Trial table, cell aggregates, tests and questionnaire scores of a study (nothing written).

    Raises:
        ConfigError: see :func:`study_trials`. StatsError: no trial could be analysed.
    """
    # scipy.stats (+1.5 s measured): only `sa study analyze` needs it, not `check` / `trials`
    from sa_cli.study.analysis import analyze_table

    start = time.perf_counter()
    data = study_trials(study, ex, on_done)
    if data.trials.empty:
        listed = "; ".join(f"{p}: {m}" for p, m in data.problems[:3])
        raise StatsError(f"no trials found in {len(data.sessions)} session(s): {listed}", study.path)
    results = analyze_table(data.trials, study.metric_names, study.design, study.tests, study.tested_metrics)
    quest = analyze_questionnaire(study) if study.questionnaire else None
    return StudyRun(data, results, quest, time.perf_counter() - start)


def analyze_questionnaire(study: Study) -> dict[str, Any]:
    """TLX and Likert scores of the questionnaire, analysed with the study's design."""
    # scipy.stats (+1.5 s measured): only `sa study analyze` needs it, not `check` / `trials`
    from sa_cli.study.analysis import analyze_table

    q = study.questionnaire
    assert q is not None
    answers, problems = read_questionnaire(study)
    keys = [study.design.subject, *q.factors]
    out: dict[str, Any] = {"problems": problems, "tlx": None, "likert": None}
    if q.tlx:
        scores, pairs, notes = tlx_scores(answers, q.tlx.ratings, list(q.tlx.pairs), q.tlx.labels, q.tlx.empty)
        problems += [(str(study.root / q.file), n) for n in notes]
        table = pd.concat([answers[keys], scores], axis=1)
        names = ["tlx_raw", *(["tlx_weighted"] if q.tlx.pairs else [])]
        out["tlx"] = {"table": table, "pairs": pairs,
                      "results": analyze_table(table, [*names, *q.tlx.ratings], _q_design(study), study.tests, names)}
    if q.likert:
        scores, notes = likert_scores(answers, list(q.likert.items), list(q.likert.scale))
        problems += [(str(study.root / q.file), n) for n in notes]
        table = pd.concat([answers[keys], scores], axis=1)
        tests = type(study.tests)(anova=False, posthoc=study.tests.posthoc, nonparametric=True,
                                  min_n=study.tests.min_n)
        out["likert"] = {"table": table, "scale": list(q.likert.scale),
                         "results": analyze_table(table, list(q.likert.items), _q_design(study), tests,
                                                  parametric=False)}
    return out


def _q_design(study: Study) -> Any:
    import dataclasses

    d = study.design
    q = study.questionnaire
    assert q is not None
    block = d.block if d.block in q.factors else ""
    return dataclasses.replace(d, block=block, block_as=d.block_as if block else "average",
                               missing_cells="listwise")


def load(path: str | Path, root: str | Path | None = None) -> Study:
    """:func:`sa_cli.study.spec.load_study` (re-exported for the command module)."""
    return load_study(path, root)


# ----------------------------------------------------------------------------------------------
# outputs


def summary(run: StudyRun) -> dict[str, Any]:
    """The ``--json`` result of `sa study analyze` (the shape documented in docs/studies.md)."""
    res = run.results
    first = run.data.study.design.within[0]
    metrics: dict[str, Any] = {}
    for name, m in res.metrics.items():
        main = m.main_effect(first) or {}
        metrics[name] = {
            "median": m.pooled["median"], "mean": m.pooled["mean"],
            "anova": {k: main.get(k) for k in ("df1", "df2", "F", "p_unc", "p_gg", "eps", "np2")},
            "friedman": {"chi2": (m.friedman or {}).get("chi2"), "p": (m.friedman or {}).get("p")},
            "posthoc": [] if m.posthoc is None else [
                {"a": r["a"], "b": r["b"], "t": r["t"], "df": r["df"], "p_unc": r["p_unc"], "p_corr": r["p_corr"]}
                for _, r in m.posthoc.iterrows()],
        }
    return {"trials": res.n_trials, "sessions": run.data.n_sessions, "subjects": res.n_subjects, "metrics": metrics}


def _records(df: pd.DataFrame | None) -> list[dict[str, Any]]:
    return [] if df is None else df.to_dict("records")  # NaN becomes null in write_json


def _long(results: Any, attr: str) -> pd.DataFrame:
    parts = []
    for name, m in results.metrics.items():
        df = getattr(m, attr)
        if df is not None and len(df):
            parts.append(df.assign(metric=name)[["metric", *df.columns]])
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def _stats_dict(results: Any) -> dict[str, Any]:
    out = {}
    for name, m in results.metrics.items():
        out[name] = {"pooled_over_trials": m.pooled, "descriptives": _records(m.descriptives),
                     "anova": _records(m.anova), "friedman": m.friedman, "posthoc": _records(m.posthoc),
                     "wilcoxon": _records(m.wilcoxon), "blocks": _records(m.blocks), "warnings": m.warnings}
    return out


def _html_part(part: str | list) -> str:
    # matplotlib (+0.8 s measured): only `sa study analyze` draws, not `check` / `trials`
    from sa_cli.report import results as R

    return part if isinstance(part, str) else "".join(R._img(j.png, j.caption) for j in part)


def write_run(run: StudyRun, out: str | Path, force: bool = False, formats: tuple[str, ...] = ("png",),
              ex: ExecutorConfig | None = None) -> Path:
    """Write the run directory of `sa study analyze` (built in a hidden sibling, renamed into place).

    Layout (docs/studies.md): ``trials.csv``/``.parquet``, ``cells.csv``, ``stats.json``, ``stats/*.csv``,
    ``figures/*.png`` (and ``.svg`` when in ``formats``), ``questionnaire/*``, ``problems.csv``, ``report.html``,
    ``manifest.json``.

    The figures are drawn by ``ex`` (worker processes; default this process).

    Raises:
        OutputExistsError: ``out`` exists and not ``force``.
    """
    import html as _h

    # matplotlib (+0.8 s measured): only `sa study analyze` draws, not `check` / `trials`
    from sa_cli.report import results as R

    study = run.data.study
    design = study.design
    res = run.results
    first = design.within[0]
    levels = [str(c) for c in res.cells[first].cat.categories] if hasattr(res.cells[first], "cat") else \
        sorted(map(str, res.cells[first].unique()))
    out = Path(out)
    with run_directory(out, force) as tmp:
        trials = run.data.trials
        write_table(trials, tmp / "trials.csv")
        write_table(trials, tmp / "trials.parquet")
        cells = res.cells.copy()
        for c in cells.columns:
            if isinstance(cells[c].dtype, pd.CategoricalDtype):
                cells[c] = cells[c].astype(str)
        write_table(cells, tmp / "cells.csv")
        (tmp / "stats").mkdir()
        for attr in ("descriptives", "anova", "posthoc", "wilcoxon", "blocks"):
            table = _long(res, attr)
            if len(table):
                write_table(table, tmp / "stats" / f"{attr}.csv")
        fr = [{"metric": n, **m.friedman} for n, m in res.metrics.items() if m.friedman]
        if fr:
            write_table(pd.DataFrame(fr), tmp / "stats" / "friedman.csv")
        problems = pd.DataFrame(run.data.problems, columns=["path", "problem"])
        quest_json: dict[str, Any] | None = None
        fig_dir = tmp / "figures"
        units = {n: m.unit for n, m in study.metrics.items()}
        jobs = R.figure_jobs(res, units, levels, fig_dir, "metrics", formats)
        sections: list[Any] = [R.metric_section(m, first, [], units[name], study.metrics[name].description,
                                                design.aggregate, study.tests.posthoc)
                               for name, m in res.metrics.items()]
        sections.append(jobs)
        q_sections: list[Any] = []
        if run.questionnaire is not None:
            q = run.questionnaire
            qdir = tmp / "questionnaire"
            qdir.mkdir()
            quest_json = {}
            problems = pd.concat([problems, pd.DataFrame(q["problems"], columns=["path", "problem"])],
                                 ignore_index=True)
            for kind in ("tlx", "likert"):
                part = q.get(kind)
                if not part:
                    continue
                write_table(part["table"], qdir / f"{kind}.csv")
                qres = part["results"]
                write_table(qres.cells.astype({c: str for c in qres.cells.columns
                                               if isinstance(qres.cells[c].dtype, pd.CategoricalDtype)}),
                            qdir / f"{kind}_cells.csv")
                quest_json[kind] = _stats_dict(qres)
                for attr in ("descriptives", "anova", "posthoc", "wilcoxon"):
                    table = _long(qres, attr)
                    if len(table):
                        write_table(table, qdir / f"{kind}_{attr}.csv")
                if kind == "tlx":
                    pairs = pd.DataFrame([(c, a, b) for c, (a, b) in part["pairs"].items()],
                                         columns=["column", "subscale_a", "subscale_b"])
                    write_table(pairs, qdir / "tlx_pairs.csv")
                    quest_json["tlx_pairs"] = part["pairs"]
                    for name, m in qres.metrics.items():
                        q_sections.append(R.metric_section(m, first, [], "0–100", "NASA-TLX " + (
                            "weighted by the 15 pairwise comparisons" if name == "tlx_weighted" else
                            "raw (mean of the six ratings)"), "mean", study.tests.posthoc))
                    q_sections.append(R.figure_jobs(qres, {n: "0–100" for n in qres.metrics}, levels, fig_dir,
                                                    "tlx", formats))
                else:
                    items = list(qres.metrics)
                    rows = []
                    for item, m in qres.metrics.items():
                        med = {lv: m.pooled["median"].get(lv) for lv in levels}
                        rows.append({"item": item, **{f"Mdn {lv}": R.fmt_num(v, 1) for lv, v in med.items()},
                                     "Friedman": R.apa_friedman(m.friedman), "note": "; ".join(m.warnings)})
                    q_sections.append("<h3>Likert items</h3><p class='note'>Answers coded 1–"
                                      f"{len(part['scale'])} ({_h.escape(' < '.join(part['scale']))}); medians "
                                      "over responses; Friedman on the subject means; pairwise Wilcoxon tests in "
                                      "questionnaire/likert_wilcoxon.csv.</p>" + R._tbl(pd.DataFrame(rows)))
                    q_sections.append([R.FigureJob("likert", (part["table"], items, first, levels, part["scale"]),
                                                   fig_dir, "q_likert", "Likert answers per item and condition "
                                                   "(every response).", tuple(formats))])
        todo = [j for part in (*sections, *q_sections) if isinstance(part, list) for j in part]
        map_ordered(R.render, todo, ex)
        sections = [_html_part(x) for x in sections]
        q_sections = [_html_part(x) for x in q_sections]
        write_table(problems, tmp / "problems.csv")
        stats = {"trials": res.n_trials, "sessions": run.data.n_sessions, "subjects": res.n_subjects,
                 "aggregate": f"{design.aggregate} of the trials of each subject × "
                              f"{' × '.join([*design.between, *design.test_within])} cell"
                              + (f" ({design.block} averaged)" if design.block and design.block_as == "average"
                                 else ""),
                 "missing_cells": design.missing_cells, "posthoc": study.tests.posthoc,
                 "metrics": _stats_dict(res), "questionnaire": quest_json,
                 "problems": _records(problems), "summary": summary(run)}
        write_json(tmp / "stats.json", stats)
        write_text(tmp / "report.html", _report_html(run, sections, q_sections, problems))
        inputs = [study.path, *[s.session.path for s in run.data.sessions]]
        if study.trials.configs:
            inputs.append(study.root / study.trials.configs)
        if study.questionnaire:
            inputs.append(study.root / study.questionnaire.file)
        write_manifest(tmp, inputs, study.as_dict(), extra={"kind": "sa study analyze",
                                                            "seconds": round(run.seconds, 3)})
    return out


def _report_html(run: StudyRun, sections: list[str], q_sections: list[str], problems: pd.DataFrame) -> str:
    import html as _h

    # matplotlib (+0.8 s measured): only `sa study analyze` draws, not `check` / `trials`
    from sa_cli.report import results as R

    e = _h.escape
    study = run.data.study
    d = study.design
    res = run.results
    per_level = res.cells.groupby(d.within[0], observed=True)["n_trials"].sum()
    head = [f"<h1>Results — {e(study.info.title or study.info.name)}</h1>"]
    if study.info.citation:
        head.append(f"<p class='note'>{e(study.info.citation)}</p>")
    head.append(
        f"<p>{res.n_trials} trials from {run.data.n_sessions} sessions of {res.n_subjects} subjects "
        f"({', '.join(f'{e(str(k))}: {v}' for k, v in per_level.items())} trials). Design: "
        f"{e(' × '.join(d.within))} within subjects"
        + (f", {e(' × '.join(d.between))} between" if d.between else "")
        + (f"; {e(d.block)} {'as a factor' if d.block_as == 'factor' else 'averaged'}" if d.block else "")
        + f". Each subject contributes the {e(d.aggregate)} of its trials per cell; missing cells: "
        f"{e(d.missing_cells)}. Post-hoc correction: {e(study.tests.posthoc)}.</p>")
    head.append(f"<p class='note'>Study file: {e(str(study.path))}; data root: {e(str(study.root))}.</p>")
    if len(problems):
        items = "".join(f"<li>{e(str(r.path))}: {e(str(r.problem))}</li>" for r in problems.itertuples())
        head.append(f"<details><summary>{len(problems)} problem(s) found (problems.csv)</summary><ul "
                    f"class='note'>{items}</ul></details>")
    body = [*head, "<h2>Trial metrics</h2>", *sections]
    if q_sections:
        body += ["<h2>Questionnaire</h2>", *q_sections]
    return R.page(f"sa study — {study.info.name}", body)
