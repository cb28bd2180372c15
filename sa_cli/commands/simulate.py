"""`sa simulate study|trial` (and `sa simulate bmi`, when the BMI module provides it)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape

from sa_cli.commands._common import (
    ExecutorOpt,
    ForceOpt,
    JsonOpt,
    QuietOpt,
    SchedulerOpt,
    VerboseOpt,
    echo,
    err_console,
    executor_option,
    info,
    print_json,
    progress_callback,
    set_verbosity,
)
from sa_cli.commands.bmi import simulate_bmi
from sa_cli.errors import ConfigError

app = typer.Typer(no_args_is_help=True, help="Simulate a user study with synthetic participants.")


@app.command("study")
def study(
    out: Annotated[Path, typer.Argument(help="Study directory to write (logs/, study.toml, subjects.csv, ...).")],
    design: Annotated[
        str | None, typer.Option("--design", help="Study-design TOML (merged on the built-in chapter6), or 'small'.")
    ] = None,
    subjects: Annotated[int | None, typer.Option("--subjects", min=1, help="Scale the design to N subjects.")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Study seed (same seed → identical recordings).")] = 0,
    fmt: Annotated[str, typer.Option("--format", help="Recording format: mcap, rosbag1 or rosbag2.")] = "mcap",
    storage: Annotated[str, typer.Option("--storage", help="rosbag2 storage: mcap or sqlite3.")] = "mcap",
    workers: Annotated[
        int | None, typer.Option("--workers", min=1, help="Worker processes (default: the CPUs; results identical).")
    ] = None,
    executor_kind: ExecutorOpt = "process",
    scheduler: SchedulerOpt = None,
    force: ForceOpt = False,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Simulate a whole study and write one recording per trial.

    Writes OUT/logs/<subject>_<task>_<condition>_<goal>.mcap, OUT/study.toml (effective design),
    OUT/subjects.csv (true traits), OUT/likert.csv and OUT/manifest.json.

    Example:  sa simulate study ./study --seed 1 --subjects 8 --workers 2
    """
    from sa_cli.sim.study import allocate_subjects, load_design, simulate_study

    set_verbosity(quiet, verbose)
    ex = executor_option(executor_kind, workers, scheduler)
    eff = load_design(design)
    n = len(allocate_subjects(eff, subjects))
    bar, advance = progress_callback("Simulating subjects", n)
    try:
        with bar:
            result = simulate_study(out, design=design, n_subjects=subjects, seed=seed, fmt=fmt, storage=storage,
                                    workers=workers, executor=ex, force=force, on_progress=advance)
    except KeyboardInterrupt:
        # the study is built in a hidden sibling folder, removed on the way out: nothing half-written at OUT
        err_console.print(f"interrupted: no study written to {escape(str(out))}", highlight=False)
        raise typer.Exit(130) from None
    summary = {
        "out": str(result.out), "subjects": result.n_subjects, "trials": result.n_trials,
        "recordings": len(result.files), "format": fmt, "seed": seed,
    }
    if json_out:
        print_json(summary)
    else:
        info(f"wrote {len(result.files)} recordings of {result.n_subjects} subjects to {result.out / 'logs'}")
        echo(str(result.out))


@app.command("trial")
def trial(
    out: Annotated[Path, typer.Argument(help="Recording to write (.mcap, .bag, or a rosbag2 directory).")],
    task: Annotated[str, typer.Option("--task", help="Task of the design.")] = "task2",
    goal: Annotated[str | None, typer.Option("--goal", help="Goal name (default: the task's first).")] = None,
    change_to: Annotated[
        str | None, typer.Option("--change-to", help="Change intent to this goal mid-trial.")
    ] = None,
    interface: Annotated[
        str, typer.Option("--interface", help="joystick3, joystick2, snp or headarray.")
    ] = "joystick3",
    group: Annotated[str, typer.Option("--group", help="uninjured or end_user.")] = "uninjured",
    assistance: Annotated[str, typer.Option("--assistance", help="none, rbii1 or rbii2 (online).")] = "none",
    beta: Annotated[float | None, typer.Option("--beta", help="β of the online RBII-2.")] = None,
    noise_deg: Annotated[float | None, typer.Option("--noise-deg", help="Fix the user's noise (deg).")] = None,
    design: Annotated[str | None, typer.Option("--design", help="Study-design TOML or 'small'.")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed.")] = 0,
    fmt: Annotated[str, typer.Option("--format", help="mcap, rosbag1 or rosbag2.")] = "mcap",
    force: ForceOpt = False,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Simulate one trial of a fresh synthetic subject and write it as a recording.

    Example:  sa simulate trial one.mcap --task task3 --goal mug --interface snp --assistance rbii2
    """
    from sa_cli.replay import write_trials
    from sa_cli.sim.study import simulate_single_trial

    set_verbosity(quiet, verbose)
    if fmt not in ("mcap", "rosbag1", "rosbag2"):
        raise ConfigError(f"unknown format {fmt!r} (use mcap, rosbag1 or rosbag2)")
    for option, value in (("--beta", beta), ("--noise-deg", noise_deg)):
        if value is not None and not math.isfinite(value):
            raise ConfigError(f"{option} must be a finite number, got {value}")
    traits = {"noise_deg": noise_deg} if noise_deg is not None else None
    tr, subject = simulate_single_trial(design=design, task=task, goal=goal, change_to=change_to,
                                        interface=interface, group=group, assistance=assistance, beta=beta,
                                        seed=seed, traits=traits)
    write_trials(out, [tr], fmt=fmt, force=force)
    from sa_cli.stats.metrics import goal_reached_time, mode_switches

    summary = {
        "out": str(out), "trial_id": tr.trial_id, "duration_s": tr.duration, "goal_reached_s": goal_reached_time(tr),
        "mode_switches": mode_switches(tr.mode), "subject": subject.as_row(),
    }
    if json_out:
        print_json(summary)
    else:
        info(json.dumps({k: v for k, v in summary.items() if k != "subject"}))
        echo(str(out))


app.command("bmi")(simulate_bmi)  # defined with the other BMI commands
