"""`sa study check|trials|analyze`: a lab's recorded study described by a study.toml (docs/studies.md).

Parse, call, print: the work is in :mod:`sa_cli.pipelines.study`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from sa_cli.commands._common import (
    ExecutorOpt,
    ForceOpt,
    JsonOpt,
    QuietOpt,
    SchedulerOpt,
    VerboseOpt,
    done,
    echo,
    executor_option,
    info,
    print_json,
    print_result,
    progress_callback,
    set_verbosity,
    warn,
)

if TYPE_CHECKING:
    from sa_cli.parallel import ExecutorConfig
    from sa_cli.study.spec import Study

app = typer.Typer(
    no_args_is_help=True,
    help="Real studies: sessions → trials → tests → results section, from a study description.\n\n"
         "Example:  sa study analyze data/studies/ciaa.toml --out ciaa-run",
)

StudyArg = Annotated[Path, typer.Argument(help="The study description (study.toml, docs/studies.md).")]
RootOpt = Annotated[Path | None, typer.Option("--root", help="Data root (overrides the file's study.root).")]
StudyWorkersOpt = Annotated[int, typer.Option("--workers", min=1, help="Worker processes reading sessions "
                                                                       "(results are identical).")]


def _load(study: Path, root: Path | None) -> Study:
    from sa_cli.pipelines.study import load

    st = load(study, root)
    info(f"study {st.info.name}: data root {st.root}")
    return st


def _executor(workers: int, executor: str, scheduler: str | None) -> ExecutorConfig | None:
    ex = executor_option(executor, workers, scheduler)
    if ex is None and workers > 1:
        from sa_cli.parallel import executor as make

        ex = make("process", workers)
    return ex


def _read(st: Study, workers: int, executor: str, scheduler: str | None, analyze: bool = False) -> Any:
    from sa_cli.pipelines.study import analyze_study, discover, study_trials

    sessions, _ = discover(st)
    bar, advance = progress_callback("Reading sessions", len(sessions))
    with bar:
        fn = analyze_study if analyze else study_trials
        return fn(st, _executor(workers, executor, scheduler), on_done=advance)


@app.command("check")
def check(
    study: StudyArg,
    root: RootOpt = None,
    workers: StudyWorkersOpt = 2,
    executor: ExecutorOpt = "process",
    scheduler: SchedulerOpt = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """List sessions, trials per session, levels per factor and every problem, without analysing.

    Exit 1 when a problem was found (a session skipped, markers that do not pair, a configuration id
    missing, a cell without trials).

    Example:  sa study check data/studies/ciaa.toml
    """
    from sa_cli.errors import CheckFailed

    set_verbosity(quiet, verbose)
    st = _load(study, root)
    data = _read(st, workers, executor, scheduler)
    d = st.design
    trials = data.trials
    levels = {f: sorted(map(str, trials[f].unique())) if f not in d.levels else
              [str(v) for v in d.levels[f] if str(v) in set(trials[f].astype(str))] for f in d.factors}
    expected = {f: [str(v) for v in d.levels[f]] for f in d.levels}
    problems = list(data.problems)
    cells = trials.groupby([d.subject, *d.factors], observed=True).size()
    import itertools

    subjects = sorted(map(str, trials[d.subject].unique()))
    for s in subjects:
        sub = trials[trials[d.subject].astype(str) == s]
        own_between = {f: sorted(map(str, sub[f].unique())) for f in d.between}
        combos = itertools.product(*[levels[f] if f not in d.between else own_between[f] for f in d.factors])
        for combo in combos:
            if (s, *combo) not in cells.index:
                cell = ", ".join(f"{f}={v}" for f, v in zip(d.factors, combo, strict=True))
                problems.append((str(st.root), f"subject {s}: no trials in cell {cell}"))
    for f, lv in expected.items():
        absent = [v for v in lv if v not in levels.get(f, [])]
        if absent:
            problems.append((str(st.root), f"design.levels.{f}: level(s) {', '.join(absent)} have no trials"))
    sessions = [{"session": r.session.rel, "trials": len(r.rows), "found": r.n_found, "skipped": r.skipped,
                 **r.session.fields} for r in data.sessions]
    if json_out:
        print_result({"study": str(st.path), "root": str(st.root), "sessions": sessions,
                      "n_sessions": data.n_sessions, "n_trials": len(trials), "subjects": subjects,
                      "levels": levels, "metrics": st.metric_names}, failures=problems)
    else:
        echo(f"{len(data.sessions)} session(s) under {st.root} ({data.n_sessions} read), {len(trials)} trial(s), "
             f"{len(subjects)} subject(s)")
        for srow in sessions:
            flag = "  SKIPPED" if srow["skipped"] else ""
            echo(f"  {srow['session']}: {srow['trials']} trial(s){flag}")
        for f, lv in levels.items():
            counts = trials.groupby(f, observed=True).size()
            echo(f"{f}: " + ", ".join(f"{v} ({int(counts.get(v, 0))} trials)" for v in lv))
        echo(f"metrics: {', '.join(st.metric_names)}")
        if problems:
            echo(f"{len(problems)} problem(s):")
            for path, msg in problems:
                echo(f"  {path}: {msg}")
        else:
            done("no problems found")
    if problems:
        raise CheckFailed(f"{len(problems)} problem(s) found", st.path)


@app.command("trials")
def trials_cmd(
    study: StudyArg,
    out: Annotated[Path, typer.Option("--out", help="Trial table to write (.csv or .parquet).")],
    root: RootOpt = None,
    workers: StudyWorkersOpt = 2,
    executor: ExecutorOpt = "process",
    scheduler: SchedulerOpt = None,
    force: ForceOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Write one row per trial: subject, the design's factors, trial, trial_id, session, one column per metric.

    Example:  sa study trials data/studies/ciaa.toml --out ciaa-trials.csv
    """
    from sa_cli.outputs import check_writable, write_table

    set_verbosity(quiet, verbose)
    check_writable(out, force)
    st = _load(study, root)
    data = _read(st, workers, executor, scheduler)
    for path, msg in data.problems:
        warn(f"{path}: {msg}")
    write_table(data.trials, out, force=force)
    done(f"wrote {out}: {len(data.trials)} trials from {data.n_sessions} sessions")


@app.command("analyze")
def analyze(
    study: StudyArg,
    out: Annotated[Path, typer.Option("--out", help="Run directory to write.")],
    root: RootOpt = None,
    workers: StudyWorkersOpt = 2,
    executor: ExecutorOpt = "process",
    scheduler: SchedulerOpt = None,
    svg: Annotated[bool, typer.Option("--svg", help="Also write every figure as SVG.")] = False,
    force: ForceOpt = False,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Trials, subject × cell aggregates, tests, figures and a results section (RUN/report.html).

    Writes RUN/trials.csv|parquet, cells.csv, stats.json, stats/*.csv, figures/, questionnaire/,
    problems.csv, report.html and manifest.json.

    Example:  sa study analyze data/studies/ciaa.toml --out ciaa-run --json
    """
    import time

    from sa_cli.outputs import check_writable
    from sa_cli.pipelines.study import summary, write_run
    from sa_cli.report.results import apa_anova, apa_friedman

    set_verbosity(quiet, verbose)
    start = time.perf_counter()
    check_writable(out, force)
    st = _load(study, root)
    run = _read(st, workers, executor, scheduler, analyze=True)
    data, results, quest = run.data, run.results, run.questionnaire
    write_run(run, out, force, ("png", "svg") if svg else ("png",), _executor(workers, executor, scheduler))
    problems = list(data.problems) + (list(quest["problems"]) if quest else [])
    for path, msg in problems:
        warn(f"{path}: {msg}")
    if json_out:  # the shape of docs/studies.md; the problems are on stderr and in RUN/problems.csv
        print_json(summary(run))
        return
    first = st.design.within[0]
    echo(f"{results.n_trials} trials, {data.n_sessions} sessions, {results.n_subjects} subjects "
         f"({st.design.aggregate} per subject × {first})")
    for name, m in results.metrics.items():
        main = m.main_effect(first)
        med = ", ".join(f"{k} {v:.3g}" for k, v in m.pooled["median"].items())
        echo(f"{name}: median {med}")
        if main:
            echo(f"  ANOVA {first}: {apa_anova(main)}")
        if m.friedman:
            echo(f"  Friedman: {apa_friedman(m.friedman)}")
        for w in m.warnings:
            echo(f"  note: {w}")
    done(f"wrote {out}/report.html ({time.perf_counter() - start:.1f} s)")
