"""`sa infer replay` (intent inference over recorded trials) and `sa infer confusion` (interface tables)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sa_cli.commands._common import (
    CacheOpt,
    ConfigOpt,
    ExecutorOpt,
    ForceOpt,
    GoalsOpt,
    JsonOpt,
    MapOpt,
    QuietOpt,
    SchedulerOpt,
    SetOpt,
    StrictOpt,
    VerboseOpt,
    WorkersOpt,
    check_strict,
    clean,
    echo,
    executor_option,
    info,
    load_options,
    print_json,
    progress_callback,
    set_verbosity,
    warn,
)

app = typer.Typer(
    no_args_is_help=True,
    help="Intent inference over recorded trials.\n\n"
    "Example:  sa infer replay study/logs --betas betas.csv --out run",
)


def _fmt(value: float, spec: str) -> str:
    return "—" if value != value else format(value, spec)


@app.command("replay")
def replay_cmd(
    logs: Annotated[list[Path], typer.Argument(help="Recordings (MCAP, .bag, ROS2 bag dirs) or directories.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Run directory to write.")],
    methods: Annotated[
        str | None, typer.Option("--methods", help="Comma-separated methods (default: amnesic,memory,rbii1,rbii2; "
                                               "peers: javdani, dft, argall-bayes).")
    ] = None,
    betas: Annotated[Path | None, typer.Option("--betas", help="betas.csv of `sa fit-beta` (per-subject β).")] = None,
    confusion: Annotated[
        Path | None, typer.Option("--confusion", help="sa-confusion/1 JSON: per-subject interface confusion "
                                                      "tables for argall-bayes (docs/methods.md).")
    ] = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    topic_map: MapOpt = "auto",
    goals: GoalsOpt = None,
    rate: Annotated[float | None, typer.Option("--rate", help="Analysis rate in Hz (default 10).")] = None,
    true_goal: Annotated[
        str, typer.Option("--true-goal", help="recorded (default) or final: unlabelled steps get the goal "
                          "nearest the trial's end (foreign recordings).")
    ] = "recorded",
    strict: StrictOpt = False,
    cache: CacheOpt = None,
    workers: WorkersOpt = 1,
    executor_kind: ExecutorOpt = "process",
    scheduler: SchedulerOpt = None,
    force: ForceOpt = False,
    json_: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Replay every trial through the inference methods and write RUN (beliefs, predictions, summary).

    Recordings not in the study cache are read by --workers processes or on dask (--executor dask); the
    run directory is identical whatever the executor.

    Example:  sa infer replay study/logs --betas betas.csv --out run
    """
    from sa_cli.pipelines.replay import load_inference_config, replay

    set_verbosity(quiet, verbose)
    ex = executor_option(executor_kind, workers, scheduler)
    cfg = load_inference_config(config, set_ or [])
    method_list = [m.strip() for m in methods.split(",") if m.strip()] if methods else None
    bar, advance = progress_callback("Replaying", 1)
    task = bar.tasks[0].id if bar.tasks else None
    with bar:
        result = replay(
            logs, out, methods=method_list, cfg=cfg, betas_path=betas, confusion_path=confusion,
            load=load_options(topic_map, rate=rate, cache=cache, goals=goals),
            strict=False, force=force, config_path=config, true_goal=true_goal,
            on_progress=advance, on_total=lambda n: bar.update(task, total=n) if task is not None else None,
            workers=workers, executor=ex,
        )
    for w in result.warnings:
        warn(w)
    for path, msg in result.failures:
        warn(f"{path}: {msg}")
    if json_:
        print_json({"run_dir": str(result.run_dir), "n_trials": result.n_trials, "summary": result.summary,
                    "failures": [{"path": p, "error": m} for p, m in result.failures]})
    else:
        info(f"replayed {result.n_trials} trial(s) into {result.run_dir}")
        width = max([10, *(len(name) + 1 for name in result.summary)])
        echo(f"{'method':<{width}} {'correct&confident %':>20} {'mean log-loss':>14} {'final correct %':>16}")
        for name, s in result.summary.items():
            echo(
                f"{name:<{width}} {_fmt(s['pct_correct_confident'], '.1f'):>20} {_fmt(s['mean_logloss'], '.3f'):>14} "
                f"{_fmt(s['pct_final_correct'], '.1f'):>16}"
            )
        if all(s["n_trials_with_true_goal"] == 0 for s in result.summary.values()):
            info("no trial records its true goal: metrics are undefined (--true-goal final labels them by their end)")
    check_strict(strict, result.failures, None, "recording(s)/trial(s)", result.run_dir)


@app.command("confusion")
def confusion_cmd(
    logs: Annotated[list[Path], typer.Argument(help="Prompted calibration recordings (one subject each).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="sa-confusion/1 JSON to write.")],
    subject: Annotated[
        list[str] | None, typer.Option("--subject", help="Subject of each recording, in order (default: file stem; "
                                                         "one value for all pools them).")
    ] = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    strict: StrictOpt = False,
    force: ForceOpt = False,
    json_: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Interface confusion tables p(registered | prompted) per subject, for argall-bayes (--confusion).

    Reads the prompts (--set prompt_topic=/command_prompt, prompt_field=command) and the interface's
    registered commands (registered_topic=/joy_sip_puff, registered_field=header.frame_id) of each
    calibration recording; per prompt, the most frequent registered command until the next prompt.

    Example:  sa infer confusion calib/S01.bag calib/S02.bag --subject S01 --subject S02 --out tables.json
    """
    from sa_cli.config import build_config
    from sa_cli.pipelines.confusion import CalibrationConfig, confusion_tables

    set_verbosity(quiet, verbose)
    cfg = build_config(CalibrationConfig, path=config, overrides=set_ or [])
    bar, advance = progress_callback("Reading calibration sessions", len(logs))
    with bar:
        result = confusion_tables(logs, out, subjects=subject, cfg=cfg, force=force, on_progress=advance)
    for path, msg in result.failures:
        warn(f"{path}: {msg}")
    if json_:
        print_json({"out": str(result.out), "prompts": result.prompts,
                    "tables": {s: t.tolist() for s, t in result.tables.items()},
                    "failures": [{"path": p, "error": m} for p, m in result.failures]})
    else:
        info(f"wrote {result.out}")
        for name, table in result.tables.items():
            diag = ", ".join(f"{v:.2f}" for v in table.diagonal())
            echo(f"{clean(name, newlines=False)}: {result.prompts[name]} prompts; p(registered = prompted) {diag}")
    check_strict(strict, result.failures, len(logs), "recording(s)", out)


@app.command("compare")
def compare_cmd(
    run: Annotated[Path, typer.Argument(help="Run directory of `sa infer replay` (with the reference method).")],
    against: Annotated[str, typer.Option("--against", help="Reference method (default: logged, the belief "
                                                           "the recordings logged online).")] = "logged",
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Folder for the tables (default RUN/compare).")]
    = None,
    force: ForceOpt = False,
    json_: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Per trial, each method against a reference: mean |Δp(goal)| and the share of steps whose arg max agrees.

    Example:  sa infer compare run --against logged   (run: sa infer replay ... --methods javdani,logged --out run)
    """
    from sa_cli.commands._common import echo
    from sa_cli.pipelines.compare import compare_run

    set_verbosity(quiet, verbose)
    result = compare_run(run, against=against, out=out, force=force)
    if json_:
        print_json({"out": str(result.out), "against": result.against, "skipped_methods": result.skipped,
                    "summary": result.summary.to_dict(orient="records"),
                    "trials": result.per_trial.to_dict(orient="records")})
        return
    info(f"wrote {result.out / 'compare_trials.csv'} and compare_summary.csv")
    for m in result.skipped:
        info(f"{clean(m, newlines=False)}: not probabilistic (scores), left out")
    width = max([10, *(len(str(m)) + 1 for m in result.summary["method"])])
    echo(f"{'method':<{width}} {'trials':>6} {'mean |Δp|':>11} {'max |Δp|':>10} {'arg max agrees %':>17}")
    for r in result.summary.itertuples(index=False):
        echo(f"{clean(r.method, newlines=False):<{width}} {r.n_trials:>6} {r.mean_abs_diff:>11.3g} "
             f"{r.max_abs_diff:>10.3g} {100 * r.argmax_agreement:>17.1f}")


@app.command("evaluate")
def evaluate_cmd(
    run: Annotated[Path, typer.Argument(help="Run directory of `sa infer replay`.")],
    folds: Annotated[int | None, typer.Option("--folds", help="Cross-validation folds grouped by participant "
                                                              "(default: leave one participant out).")] = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Folder for the tables (default RUN/evaluate).")]
    = None,
    force: ForceOpt = False,
    json_: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """HARMONIC users' metrics per method: accuracy with ties counted wrong, mean and median p(true goal),
    over folds grouped by participant (docs/harmonic.md).

    Example:  sa infer evaluate run --folds 2
    """
    from sa_cli.commands._common import echo
    from sa_cli.pipelines.compare import evaluate_run

    set_verbosity(quiet, verbose)
    result = evaluate_run(run, folds=folds, out=out, force=force)
    if json_:
        print_json({"out": str(result.out), "summary": result.summary.to_dict(orient="records"),
                    "folds": result.per_fold.to_dict(orient="records")})
        return
    info(f"wrote {result.out / 'evaluate_summary.csv'} (and evaluate_trials.csv, evaluate_folds.csv)")
    width = max([10, *(len(str(m)) + 1 for m in result.summary["method"])])
    echo(f"{'method':<{width}} {'accuracy %':>11} {'± sd folds':>10} {'mean p(true)':>13} {'median p(true)':>15}")
    for r in result.summary.itertuples(index=False):
        echo(f"{clean(r.method, newlines=False):<{width}} {_fmt(100 * r.accuracy, '.1f'):>11} "
             f"{_fmt(100 * r.accuracy_fold_sd, '.1f'):>10} {_fmt(r.mean_p_true, '.3f'):>13} "
             f"{_fmt(r.median_p_true, '.3f'):>15}")
