"""`sa bmi calibrate|analyze` and `sa simulate bmi`: the body-machine interface (DESIGN §7)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from sa_cli.commands._common import (
    ConfigOpt,
    ExecutorOpt,
    ForceOpt,
    JsonOpt,
    QuietOpt,
    SchedulerOpt,
    SetOpt,
    StrictOpt,
    VerboseOpt,
    WorkersOpt,
    check_strict,
    executor_option,
    info,
    print_json,
    progress_callback,
    set_verbosity,
    warn,
)
from sa_cli.errors import ConfigError

app = typer.Typer(no_args_is_help=True, help="Body-machine interface: calibration and movement analysis.")


def _config(config: Path | None, overrides: list[str] | None):  # noqa: ANN202
    from sa_cli.algorithms.bmi import BmiConfig
    from sa_cli.config import build_config

    return build_config(BmiConfig, section="bmi", path=config, overrides=overrides)


@app.command("calibrate")
def calibrate(
    log: Annotated[Path, typer.Argument(help="Recording of a calibration session (/sa/bmi/body).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Where to write the map (JSON).")] = Path("bmi-map.json"),
    config: ConfigOpt = None,
    set_: SetOpt = None,
    force: ForceOpt = False,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Fit the body-to-control map (PCA → A, speed range, switch threshold = 2σ of component 2).

    Example:  sa bmi calibrate bmi-study/logs/B01_calibration.mcap --out B01-map.json
    """
    from sa_cli.outputs import write_json
    from sa_cli.pipelines.bmi import calibrate_log

    set_verbosity(quiet, verbose)
    cal = calibrate_log(log, _config(config, set_))
    write_json(out, cal.to_dict(), force=force)
    if json_out:
        print_json(cal.to_dict())
        return
    ratio = ", ".join(f"{v:.1%}" for v in cal.explained_variance_ratio)
    info(f"wrote {out}: explained variance {ratio}; switch threshold {cal.switch_threshold:.4f}")


@app.command("analyze")
def analyze(
    logs: Annotated[list[Path], typer.Argument(help="BMI recordings or folders (calibration + task trials).")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Output directory.")] = Path("bmi-analysis"),
    rate: Annotated[float, typer.Option("--rate", help="Analysis rate (Hz).")] = 50.0,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    strict: StrictOpt = False,
    force: ForceOpt = False,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Time to completion, pour positions per bowl (Fig 7.7), jerk index per participant (Fig 7.8).

    Switch events are recomputed from each participant's body signal through the calibration fitted on
    its calibration recording. Writes OUT/bmi_trials.csv, bmi_participants.csv, bmi_groups.csv,
    figures/ and summary.json.

    Example:  sa bmi analyze bmi-study/logs --out bmi-analysis
    """
    from sa_cli.pipelines.bmi import analyze_bmi

    set_verbosity(quiet, verbose)
    if not math.isfinite(rate) or rate < 0:
        raise ConfigError(f"--rate must be a finite number of Hz >= 0 (0 = native sample times), got {rate}")
    summary = analyze_bmi(logs, out, cfg=_config(config, set_), rate=rate, force=force)
    for failure in summary["failures"]:
        warn(f"{failure['path']}: {failure['error']}")
    if json_out:
        print_json(summary)
    else:
        info(
            f"{summary['trials']} trials of {summary['participants']} participants: success "
            f"{summary['success_rate']:.0%}, completion {summary['completion_time_mean_s']:.1f} s, "
            f"jerk {summary['jerk_mean']:.3g} m/s³ → {out}"
        )
    check_strict(strict, summary["failures"])


def simulate_bmi(
    out: Annotated[Path, typer.Argument(help="Output directory of the simulated BMI study.")],
    participants: Annotated[int, typer.Option("--participants", min=1, help="Number of participants.")] = 6,
    trials_per_bowl: Annotated[int, typer.Option("--trials-per-bowl", min=1, help="Trials per bowl.")] = 8,
    seed: Annotated[int, typer.Option("--seed", help="Random seed.")] = 0,
    fmt: Annotated[str, typer.Option("--format", help="mcap, rosbag1 or rosbag2.")] = "mcap",
    switch_timing: Annotated[str, typer.Option(
        "--switch-timing", help="pilot: practised participants calibrated to the pilot study (~100 % success); "
                                "late: participants who react only over the bowl (some pours overshoot).")] = "pilot",
    workers: WorkersOpt = 1,
    executor_kind: ExecutorOpt = "process",
    scheduler: SchedulerOpt = None,
    force: ForceOpt = False,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Simulate the ch.-7 BMI study: calibration + reach–grasp–carry–pour trials over three bowls.

    Writes OUT/logs/*.mcap, OUT/subjects.csv (true traits) and OUT/trials_truth.csv (where each switch
    really happened).

    Example:  sa simulate bmi bmi-study --participants 6 --seed 1

    Example:  sa simulate bmi bmi-late --participants 6 --seed 1 --switch-timing late
    """
    from sa_cli.errors import ConfigError
    from sa_cli.pipelines.bmi import simulate_bmi_study

    set_verbosity(quiet, verbose)
    if fmt not in ("mcap", "rosbag1", "rosbag2"):
        raise ConfigError(f"--format must be mcap, rosbag1 or rosbag2, not {fmt!r}")
    ex = executor_option(executor_kind, workers, scheduler)
    bar, advance = progress_callback("Simulating BMI participants", participants)
    with bar:
        summary = simulate_bmi_study(
            out, seed=seed, participants=participants, trials_per_bowl=trials_per_bowl, fmt=fmt,
            workers=workers, force=force, on_progress=advance, switch_timing=switch_timing, executor=ex,
        )
    if json_out:
        print_json(summary)
    else:
        info(f"wrote {summary['trials']} trials of {summary['participants']} participants to {out}")
