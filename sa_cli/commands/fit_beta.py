"""`sa fit-beta`: fit each subject's RBII-2 rationality index β* from its training trials."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sa_cli.commands._common import (
    ConfigOpt,
    ExecutorOpt,
    ForceOpt,
    JsonOpt,
    MapOpt,
    QuietOpt,
    SchedulerOpt,
    SetOpt,
    StrictOpt,
    VerboseOpt,
    WorkersOpt,
    bar_hidden,
    check_strict,
    clean,
    echo,
    err_console,
    executor_option,
    info,
    load_options,
    print_result,
    set_verbosity,
    warn,
)


def fit_beta(
    logs: Annotated[list[Path], typer.Argument(help="Recordings (MCAP, .bag, ROS2 bag dirs) or directories.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="betas.csv to write (curves/compare files beside it).")],
    subject: Annotated[
        list[str] | None, typer.Option("--subject", help="Fit only this subject (repeatable).")
    ] = None,
    stage: Annotated[
        str | None, typer.Option("--stage", help="Stage of the fitting trials (default: training).")
    ] = None,
    compare: Annotated[
        bool, typer.Option("--compare", help="Score held-out trials with own β* vs ¬β* and test the difference.")
    ] = False,
    workers: WorkersOpt = 1,
    executor_kind: ExecutorOpt = "process",
    scheduler: SchedulerOpt = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    topic_map: MapOpt = "auto",
    goals: Annotated[Path | None, typer.Option("--goals", help="Goals TOML ([\\[goal]] name, position, orientation).")]
    = None,
    true_goal: Annotated[
        str, typer.Option("--true-goal", help="recorded (default) or final: unlabelled steps get the goal "
                          "nearest the trial's end (foreign recordings).")
    ] = "recorded",
    strict: StrictOpt = False,
    cache: Annotated[Path | None, typer.Option("--cache", help="Decode cache directory.")] = None,
    force: ForceOpt = False,
    json_: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Fit β* of RBII-2 per subject (min mean log-loss over its training trials, eq. 6.8–6.9).

    Writes OUT (subject, group, interface, beta, logloss, n_trials, n_steps, ci_low, ci_high, at_bound, ...,
    ci_note: why an interval is n/a),
    OUT_curves.csv (the log-loss curve over the β grid) and, with --compare, OUT_compare.csv.
    Options of the fit: --set fit_beta.grid_points=61, fit_beta.bootstrap=2000, ...; of RBII-2:
    --set rbii.delta=0.05 (see docs/personalization.md).

    Example:  sa fit-beta study/logs --compare --out betas.csv
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from sa_cli.config import replace
    from sa_cli.pipelines.fit_beta import compare_test_record, load_configs, run_fit_beta

    set_verbosity(quiet, verbose)
    ex = executor_option(executor_kind, workers, scheduler)
    cfg, rcfg = load_configs(config, set_ or [])
    if stage is not None:
        rcfg = replace(rcfg, stage=stage)
    bar = Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=err_console, disable=bar_hidden(), transient=True,
    )
    read_task = bar.add_task("Reading", total=None)
    fit_task = bar.add_task("Fitting β", total=None, visible=False)

    def on_read(done: int, total: int) -> None:
        bar.update(read_task, completed=done, total=total)

    def on_fit(done: int, total: int) -> None:
        bar.update(fit_task, completed=done, total=total, visible=True)

    with bar:
        result = run_fit_beta(
            logs, out, cfg=cfg, rcfg=rcfg, subjects=subject, compare=compare, workers=workers, executor=ex,
            load=load_options(topic_map, rate=None, cache=cache, goals=goals), true_goal=true_goal, strict=False,
            force=force, config_path=config,
            on_read=on_read, on_progress=on_fit,
        )
    for path, msg in result.failures:
        warn(f"{path}: {msg}")
    for subj, reason in result.skipped:
        warn(f"subject {subj} skipped: {reason}")
    if json_:
        print_result(result.summary())
    else:
        info(f"fitted {len(result.betas)} subject(s) → {result.outputs['betas']}")
        echo(f"{'subject':<12} {'beta':>9} {'95% CI':>21} {'log-loss':>9} {'trials':>6}  bound")
        notes: dict[str, list[str]] = {}
        for row in result.betas.itertuples(index=False):
            ci = f"[{row.ci_low:.3g}, {row.ci_high:.3g}]"
            if row.ci_note:
                ci = "n/a"
                notes.setdefault(str(row.ci_note), []).append(clean(row.subject, newlines=False))
            echo(
                f"{clean(row.subject, newlines=False):<12} {row.beta:>9.4g} {ci:>21} {row.logloss:>9.4f} "
                f"{row.n_trials:>6}  {'yes' if row.at_bound else ''}"
            )
        for note, subjects in notes.items():
            echo(f"95% CI {note}: {', '.join(subjects)}")
        rec = compare_test_record(result.compare)
        if rec is not None:
            echo(
                f"own β* vs ¬β* on held-out trials: {rec['n_own_better']}/{rec['n']} subjects better with own β*; "
                f"log-loss {rec['mean_own']:.4f} vs {rec['mean_other']:.4f}; {rec['test']}: "
                f"t({rec['df']:.0f}) = {rec['t']:.3g}, p = {rec['p']:.3g}"
            )
    check_strict(strict, result.failures, result.recordings, "recording(s)", result.outputs["betas"])
