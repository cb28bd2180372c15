"""`sa robot replay | grasp | counterfactual`: robot runs in PyBullet (headless)."""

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
    check_strict,
    executor_option,
    info,
    load_options,
    print_json,
    print_records,
    print_result,
    progress_callback,
    set_verbosity,
    warn,
)
from sa_cli.errors import ConfigError, LogFormatError

app = typer.Typer(
    no_args_is_help=True,
    help="Robot runs in PyBullet: replay recorded arm trials, execute grasps, counterfactual shared control.\n\n"
    "Example:  sa robot replay trial.bag --frames frames --every 20 --out replay",
)


def _fmt(value: object, spec: str = ".4f") -> str:
    if not isinstance(value, (int, float)) or value != value:
        return "—"
    return format(value, spec)


@app.command("replay")
def replay_cmd(
    logs: Annotated[list[Path], typer.Argument(help="Recordings (MCAP, ROS1 .bag, ROS2 bag directory).")],
    topic_map: MapOpt = "auto",
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Output directory (default robot_<name>; with "
                                                                  "several recordings robot_replay/<name>/).")] = None,
    frames: Annotated[Path | None, typer.Option("--frames", help="Write PNG frames (tiny renderer) here "
                                                                  "(with several recordings: <name>/ in it).")] = None,
    every: Annotated[int, typer.Option("--every", min=1, help="Render every N-th step.")] = 10,
    arm: Annotated[str | None, typer.Option("--arm", help="Arm model: auto, j2s7s300, mico.")] = None,
    scene: Annotated[Path | None, typer.Option("--scene", help="Object-scene JSON for scene collisions.")] = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    force: ForceOpt = False,
    strict: StrictOpt = False,
    workers: WorkersOpt = 1,
    executor_kind: ExecutorOpt = "process",
    scheduler: SchedulerOpt = None,
    json_: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Replay recorded trials on the arm model: joint states when recorded, else IK on the path.

    Writes steps.csv (per step) and summary.json (fk_error_median_m, fk_error_max_m, IK failures,
    joint-limit and collision events) for each recording: into --out for one recording, into
    --out/<name>/ for several. A recording that cannot be read is listed and the others go on. Many
    recordings run on --workers processes or --executor dask (docs/parallel.md) with the same outputs.

    Example:  sa robot replay trial.bag --frames frames --every 20 --out replay

    Example:  sa robot replay study/logs/S01_task2_*.mcap --out replays --workers 2
    """
    from sa_cli.config import build_config
    from sa_cli.parallel import resolve
    from sa_cli.pipelines.robot import RobotReplayConfig, replay_logs

    set_verbosity(quiet, verbose)
    ex = resolve(workers, executor_option(executor_kind, workers, scheduler))
    overrides = list(set_ or []) + ([f"arm={arm}"] if arm else [])
    cfg = build_config(RobotReplayConfig, path=config, overrides=overrides)
    if out is not None:
        out_dir = out
    elif len(logs) == 1:
        out_dir = Path(f"robot_{logs[0].stem or logs[0].name}")
    else:
        out_dir = Path("robot_replay")
    bar, advance = progress_callback("Replaying", len(logs))
    with bar:
        summaries, failures = replay_logs(logs, out_dir=out_dir, load=load_options(topic_map), frames_dir=frames,
                                          every=every, cfg=cfg, scene_path=scene, force=force, on_progress=advance,
                                          ex=ex)
    if not summaries and len(failures) == 1:  # one recording, unreadable: its error, one line
        raise LogFormatError(failures[0][1], failures[0][0])
    for path, message in failures:
        warn(f"skipped {path}: {message}")
    if not summaries:
        raise LogFormatError(f"no recording could be replayed ({len(failures)} failed)")
    if json_:
        print_records(summaries, failures)
    else:
        for summary in summaries:
            if len(logs) > 1:
                info(f"{summary['recording']}:")
            for tr in summary["trials"]:
                if tr["replayed_from"] == "joint_state":
                    info(f"{tr['trial_id']}: {tr['n_steps']} steps from joint_state, FK error median "
                         f"{_fmt(tr['fk_error_median_m'] * 1000, '.2f')} mm, "
                         f"max {_fmt(tr['fk_error_max_m'] * 1000, '.2f')} mm")
                else:
                    info(f"{tr['trial_id']}: {tr['n_steps']} steps by IK, error median "
                         f"{_fmt(tr['ik_error_median_m'] * 1000, '.2f')} mm, {tr['n_unreachable']} unreachable")
                info(f"  joint-limit steps {tr['n_joint_limit_steps']}, self-collision steps "
                     f"{tr['n_self_collision_steps']}, scene-collision steps {tr['n_scene_collision_steps']}, "
                     f"frames {tr['n_frames']}")
        where = f"{out_dir}/steps.csv and summary.json" if len(logs) == 1 else \
            f"steps.csv and summary.json of {len(summaries)} recordings under {out_dir}/"
        info(f"wrote {where}")
    check_strict(strict, failures, len(logs), "recording(s)")


def _parse_offset(text: str | None) -> tuple[float, float, float] | None:
    if text is None:
        return None
    try:
        parts = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"--offset must be dx,dy,dz in metres, got {text!r}") from None
    if len(parts) != 3:
        raise ConfigError(f"--offset must be dx,dy,dz in metres, got {text!r}")
    return parts


@app.command("grasp")
def grasp_cmd(
    grasps: Annotated[Path, typer.Argument(help="Grasps JSON (`sa perceive grasps` output or hand-written).")],
    scene: Annotated[Path, typer.Option("--scene", help="Scene JSON (object-scene ground truth or primitives).")],
    trials: Annotated[int, typer.Option("--trials", min=1, help="Seeded trials per grasp.")] = 50,
    seed: Annotated[int, typer.Option("--seed", help="Base seed.")] = 0,
    offset: Annotated[str | None, typer.Option("--offset", help="Move every grasp by dx,dy,dz (m).")] = None,
    select: Annotated[str, typer.Option("--select", help="all grasps, or the first listed per object.")] = "all",
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Output directory.")] = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    force: ForceOpt = False,
    json_: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Execute grasps in a PyBullet scene: approach, close, lift 10 cm, hold 60 s; report success rates.

    Example:  sa robot grasp grasps.json --scene scene_0000.json --trials 50 --out grasp_run
    """
    from sa_cli.config import build_config
    from sa_cli.pipelines.robot import run_grasps
    from sa_cli.sim.grasp_exec import GraspConfig

    set_verbosity(quiet, verbose)
    cfg = build_config(GraspConfig, path=config, overrides=list(set_ or []))
    bar, advance = progress_callback("Grasping", 0)
    with bar:
        summary = run_grasps(grasps, scene, n_trials=trials, seed=seed, cfg=cfg, out_dir=out,
                             offset_m=_parse_offset(offset), select=select, force=force, on_progress=advance)
    if json_:
        print_json(summary)
        return
    for row in summary["per_object"]:
        info(f"{row['object_id']} ({row['primitive']}): {row['n_success']}/{row['n_trials']} held "
             f"({100 * row['success_rate']:.0f}%), {row['n_reachable']} reachable")
    for row in summary["per_kind"]:
        info(f"{row['kind']} grasps: {row['n_success']}/{row['n_trials']} held, {row['n_reachable']} reachable")
    info(f"overall: {summary['n_success']}/{summary['n_trials']} ({100 * summary['success_rate']:.0f}%) "
         f"in {summary['elapsed_s']:.1f} s")


@app.command("counterfactual")
def counterfactual_cmd(
    logs: Annotated[list[Path], typer.Argument(help="Recordings or directories of recordings.")],
    method: Annotated[str, typer.Option("--method", help="Arbitration method (rbii2, rbii1, memory, amnesic).")]
    = "rbii2",
    betas: Annotated[Path | None, typer.Option("--betas", help="betas.csv of `sa fit-beta` (per-subject β).")] = None,
    topic_map: MapOpt = "auto",
    stage: Annotated[str | None, typer.Option("--stage", help="Only trials of this stage (e.g. teleop).")] = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Output directory.")] = None,
    strict: StrictOpt = False,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    force: ForceOpt = False,
    json_: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Re-run recorded trials with another arbitration method; the user's commands are replayed, not re-generated.

    Reports how completion time, path length and mode switches would change.

    Example:  sa robot counterfactual study/logs --stage teleop --method rbii2 --betas betas.csv --json
    """
    from sa_cli.config import build_config
    from sa_cli.pipelines.robot import run_counterfactual_logs
    from sa_cli.sim.counterfactual import CounterfactualConfig

    set_verbosity(quiet, verbose)
    cfg = build_config(CounterfactualConfig, path=config, overrides=list(set_ or []))
    summary = run_counterfactual_logs(logs, method=method, betas_path=betas, load=load_options(topic_map),
                                      stage=stage, cfg=cfg, out_dir=out, force=force)
    for w in summary["warnings"]:
        warn(w)
    for path, msg in summary["failures"]:
        warn(f"{path}: {msg}")
    if json_:
        print_result({k: v for k, v in summary.items() if k != "trials"} | {"trials": summary["trials"]})
    else:
        info(f"assumption: {summary['assumption']}")
        info(f"{summary['n_trials']} trial(s), method {summary['method']}: faster in {summary['n_faster']} "
             f"({_fmt(100 * summary['fraction_faster'], '.0f')}%), median completion "
             f"{_fmt(summary['median_recorded_completion_s'], '.1f')} s → "
             f"{_fmt(summary['median_counterfactual_completion_s'], '.1f')} s, path change "
             f"{_fmt(summary['median_path_change_m'], '.3f')} m, mode-switch change "
             f"{_fmt(summary['median_mode_switch_change'], '.0f')}")
    check_strict(strict, summary["failures"], None, "recording(s)", out)
