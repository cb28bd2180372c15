"""`sa log info|convert|export`: inspect, convert and export study recordings."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, SupportsInt

import typer

from sa_cli.commands._common import (
    CacheOpt,
    ExecutorOpt,
    ForceOpt,
    GoalsOpt,
    JsonOpt,
    MapOpt,
    NoCacheOpt,
    QuietOpt,
    SchedulerOpt,
    StrictOpt,
    VerboseOpt,
    WorkersOpt,
    check_strict,
    clean,
    console,
    echo,
    esc,
    executor_option,
    info,
    load_options,
    print_json,
    print_records,
    print_result,
    progress_callback,
    set_verbosity,
    styled,
    warn,
)

app = typer.Typer(
    no_args_is_help=True,
    help="Study recordings: inspect, convert, export.\n\n"
    "Example:  sa log info study/logs/S01_task2_teleop_box.mcap --json",
)


def _utc(ns: int) -> str:
    import datetime as dt

    return dt.datetime.fromtimestamp(ns / 1e9, dt.UTC).strftime("%Y-%m-%d %H:%M:%S.%f")[:-3] + " UTC"


def _fmt_rate(r: float | None) -> str:
    return "—" if r is None else f"{r:.2f}"


@app.command("info")
def info_cmd(
    logs: Annotated[
        list[Path], typer.Argument(help="Recordings (MCAP, ROS1 .bag, ROS2 bag dirs, bag2csv folders) or directories.")
    ],
    topic_map: MapOpt = "auto",
    cache: CacheOpt = None,
    no_cache: NoCacheOpt = False,
    strict: StrictOpt = False,
    json_: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Topics, types, counts (read vs declared), rates, duration, trials, schema version and problems.

    Example:  sa log info study/logs/S01_task2_teleop_box.mcap --json
    """
    from sa_cli.errors import SaError
    from sa_cli.replay import expand_paths
    from sa_cli.replay.logtools import recording_info

    set_verbosity(quiet, verbose)
    results, failures = [], []
    for given in logs:  # a directory with nothing readable in it is named, not silently skipped
        if given.is_dir() and not expand_paths([given]):
            failures.append({
                "path": str(given),
                "error": "directory holds no recording (no .mcap, .bag, ROS2 bag directory or bag2csv _<topic>.csv)",
            })
    options = load_options(topic_map, cache=cache, no_cache=no_cache)
    for path in expand_paths(tuple(logs)):
        try:
            results.append(recording_info(path, options))
        except SaError as exc:
            failures.append({"path": str(path), "error": exc.message})
    if json_:
        print_records(results, failures)
    else:
        for r in results:
            _print_info(r, verbose)
        for f in failures:
            warn(f"{f['path']}: {f['error']}")
    check_strict(strict, failures, len(results) + len(failures), "recording(s)")
    if failures and not results:
        raise typer.Exit(2)


def _print_info(r: dict, verbose: bool) -> None:
    from rich.table import Table

    console.print(styled(
        (r["path"], "bold"),
        f"  {r['format']}, {r['messages']} messages, {r['duration_s']:.2f} s"
        + (f", schema v{r['schema_version']}" if r["schema_version"] else "")
        + (f", map {r['map']}" if r["map"] else ""),
    ), highlight=False, soft_wrap=True)
    table = Table(show_edge=False, pad_edge=False)
    for col in ("topic", "type", "count", "declared", "rate Hz"):
        table.add_column(col, justify="right" if col in ("count", "declared", "rate Hz") else "left")
    for t in r["topics"]:
        declared = "—" if t["declared"] is None else str(t["declared"])
        style = "red" if t["declared"] is not None and t["declared"] != t["count"] else None
        table.add_row(
            styled(t["topic"]),
            styled(t["type"] or f"({t['encoding']})"),
            str(t["count"]),
            declared,
            _fmt_rate(t["rate_hz"]),
            style=style,
        )
    console.print(table)
    if r.get("clock"):  # bag2csv: the columns of each topic file, their types, and the two clocks
        for t in r["topics"]:
            cols = ", ".join(f"{c['name']} {c['type']}" for c in t["columns"] if c["type"] != "placeholder")
            dropped = [c["name"] for c in t["columns"] if c["type"] == "placeholder"]
            console.print(
                f"  {esc(t['topic'])} ({esc(t['file'])}): {esc(cols) or '(no columns)'}"
                + (f"  [dim](placeholders dropped: {esc(', '.join(dropped))})[/dim]" if dropped else ""),
                highlight=False,
            )
        c = r["clock"]
        start = "" if c["bag_start_ns"] is None else f"; bag start ≈ {_utc(c['bag_start_ns'])}"
        log = "since the bag's start" if c["log_clock"] == "relative" else f"{c['log_clock']} (since 1970)"
        console.print(
            f"  times: rosbagTimestamp {log}; header secs/nsecs are absolute (since 1970){start}", highlight=False
        )
    if r["trials"]:
        console.print(f"trials: {len(r['trials'])}")
        for t in r["trials"] if verbose or len(r["trials"]) <= 10 else r["trials"][:10]:
            console.print(styled(
                f"  {t['trial_id']}: subject={t['subject']} interface={t['interface']} task={t['task']} "
                f"trial={t['trial']} stage={t['stage']} assistance={t['assistance']} goals={len(t['goals'])} "
                f"steps={t['n_steps']} ({t['duration_s']:.1f} s)"
            ), highlight=False, soft_wrap=True)
    for p in r["problems"]:
        console.print(styled(("problem:", "yellow"), " ", p), highlight=False, soft_wrap=True)


@app.command("tf")
def tf_cmd(
    log: Annotated[Path, typer.Argument(help="A recording with /tf and/or /tf_static.")],
    json_: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """The recorded transform tree: every frame under its parent, static or dynamic, samples, time span.

    Frame names are what --ground-frame (sa perceive docking) and --base-frame (sa perceive grasps) take.

    Example:  sa log tf kd_data/S1_T3_T1.bag
    """
    from sa_cli.errors import LogFormatError
    from sa_cli.replay.tf import TransformBuffer

    set_verbosity(quiet, verbose)
    rows = TransformBuffer.from_recording(log).edges()
    if not rows:
        raise LogFormatError("no /tf or /tf_static messages", log)
    if json_:
        print_json({"recording": str(log), "edges": rows})
        return
    for r in rows:
        span = "static" if r["static"] else (
            f"{r['samples']} samples over {(_int(r['last_ns']) - _int(r['first_ns'])) / 1e9:.1f} s")
        if _int(r["depth"]) == 0:
            echo(clean(r["parent"], newlines=False))
        echo(f"{'  ' * (_int(r['depth']) + 1)}{clean(r['child'], newlines=False)}  ({span})")


def _int(value: object) -> int:
    """An integer field of a `TransformBuffer.edges` row (a Python or numpy integer)."""
    if not isinstance(value, SupportsInt):
        raise TypeError(f"expected an integer, got {value!r}")
    return int(value)


@app.command("convert")
def convert_cmd(
    src: Annotated[Path, typer.Argument(help="Input recording.")],
    dst: Annotated[Path, typer.Argument(help="Output file (.mcap, .bag) or ROS2 bag directory.")],
    to: Annotated[str, typer.Option("--to", help="Target format: mcap, rosbag1 or rosbag2.")] = "mcap",
    storage: Annotated[str, typer.Option("--storage", help="rosbag2 storage: mcap or sqlite3.")] = "mcap",
    force: ForceOpt = False,
    json_: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Convert a recording between MCAP, ROS1 bag and ROS2 bag (every decodable topic is kept).

    Example:  sa log convert trial.bag trial.mcap --to mcap
    """
    from sa_cli.replay.logtools import convert

    set_verbosity(quiet, verbose)
    result = convert(src, dst, to, force=force, storage=storage)
    if json_:
        print_json(result)
    else:
        info(f"wrote {result['output']} ({result['format']}): {result['topics']} topics, {result['messages']} messages")
    for s in result["skipped"]:
        warn(f"skipped topic {s}")


@app.command("export")
def export_cmd(
    logs: Annotated[list[Path], typer.Argument(help="Recordings or directories of recordings.")],
    out: Annotated[Path, typer.Option("--out", "-o", help="Steps table: FILE.parquet or FILE.csv.")],
    topic_map: MapOpt = "auto",
    rate: Annotated[float, typer.Option("--rate", help="Analysis rate in Hz (0 = native sample times).")] = 10.0,
    goals: GoalsOpt = None,
    command_timeout: Annotated[
        float, typer.Option("--command-timeout", help="Commands older than this (s) count as zero.")
    ] = 0.5,
    strict: StrictOpt = False,
    workers: WorkersOpt = 1,
    executor_kind: ExecutorOpt = "process",
    scheduler: SchedulerOpt = None,
    cache: CacheOpt = None,
    no_cache: NoCacheOpt = False,
    force: ForceOpt = False,
    json_: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Export trials as one row per trial x step (plus FILE.goals.parquet|csv with the candidate goals).

    Bad recordings are listed and skipped; the good ones are written (exit 0, or 2 with --strict).

    Example:  sa log export study/logs --out steps.parquet

    Foreign recordings: sa log export kd_data/ --map kinova --out kd.parquet (the map is detected by default).
    """
    from sa_cli.replay import expand_paths
    from sa_cli.replay.logtools import export

    set_verbosity(quiet, verbose)
    ex = executor_option(executor_kind, workers, scheduler)
    n = len(expand_paths(tuple(logs)))
    bar, advance = progress_callback("Reading recordings", n)
    with bar:
        result = export(
            logs,
            out,
            load_options(topic_map, rate=rate, cache=cache, no_cache=no_cache, goals=goals,
                         command_timeout=command_timeout),
            force=force,
            on_progress=advance,
            workers=workers,
            executor=ex,
        )
    for note in result.warnings:
        warn(note)
    for path, message in result.failures:
        warn(f"{path}: {message}")
    if json_:
        print_result(result)
    else:
        info(
            f"wrote {result.out} ({result.rows} rows, {result.trials} trials from "
            f"{result.recordings - len(result.failures)} of {result.recordings} recordings) and {result.goals}"
        )
        if result.failures:
            warn(f"{len(result.failures)} recording(s) could not be read")
    check_strict(strict, result.failures, result.recordings, "recording(s)", result.out)
