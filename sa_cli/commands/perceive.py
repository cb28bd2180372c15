"""`sa perceive segment|docking|scenes|score` (+ grasps, descriptors, score-grasps): DESIGN §5, §8.

Parse, call `sa_cli.pipelines.perceive`, print. No math here.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sa_cli.commands import perceive_grasps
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
    console,
    executor_option,
    info,
    print_json,
    print_records,
    progress_callback,
    set_verbosity,
    styled,
    warn,
)
from sa_cli.errors import CheckFailed, CloudError, ConfigError

app = typer.Typer(no_args_is_help=True, help="Perception on stored clouds: segmentation, docking, grasps, scoring.")

TopicOpt = Annotated[str | None, typer.Option("--topic", help="PointCloud2 topic when CLOUD is a recording.")]
IndexOpt = Annotated[int | None, typer.Option("--index", help="Message index on --topic (0-based).")]
TimeOpt = Annotated[float | None, typer.Option("--time", help="Seconds after the topic's first message.")]
UnitsOpt = Annotated[str, typer.Option("--units", help="auto (detect millimetres), m or mm.")]


def _require_some(records: list, failures: list[tuple[str, str]]) -> None:
    """No cloud at all could be processed: an error (exit 2) before anything is written."""
    if not records and failures:
        for path, msg in failures:
            warn(f"skipped {path}: {msg}" if not msg.startswith(path) else f"skipped: {msg}")
        raise CloudError(f"no cloud could be processed ({len(failures)} failed)")


def _failures(failures: list[tuple[str, str]], strict: bool) -> None:
    for path, msg in failures:
        warn(f"skipped {path}: {msg}" if not msg.startswith(path) else f"skipped: {msg}")
    check_strict(strict, failures)


@app.command("segment")
def segment(
    clouds: Annotated[list[str], typer.Argument(help="Cloud files (.pcd/.ply/.npz) or recordings.")],
    out: Annotated[Path | None, typer.Option("--out", help="Write the segmentation(s) as JSON.")] = None,
    topic: TopicOpt = None,
    index: IndexOpt = None,
    time: TimeOpt = None,
    units: UnitsOpt = "auto",
    config: ConfigOpt = None,
    set_: SetOpt = None,
    force: ForceOpt = False,
    strict: StrictOpt = False,
    workers: WorkersOpt = 1,
    executor_kind: ExecutorOpt = "process",
    scheduler: SchedulerOpt = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Dominant supporting plane and object clusters of table-top clouds (indices in file order).

    Example:  sa perceive segment objects/objects_0000.npz --json

    Many clouds run on --workers processes or --executor dask (docs/parallel.md); the records are the
    same, in the order of the clouds.

    Example:  sa perceive segment objects/*.npz --out segments.json --workers 2
    """
    from sa_cli.algorithms.perception.segment import SegmentConfig
    from sa_cli.config import build_config
    from sa_cli.parallel import resolve
    from sa_cli.pipelines.perceive import segment_clouds, write_results

    set_verbosity(quiet, verbose)
    ex = resolve(workers, executor_option(executor_kind, workers, scheduler))
    cfg = build_config(SegmentConfig, section="segment", path=config, overrides=set_)
    if out is not None:
        from sa_cli.outputs import check_writable

        check_writable(out, force)
    bar, advance = progress_callback("Segmenting", len(clouds))
    with bar:
        records, failures = segment_clouds(clouds, cfg, units=units, topic=topic, index=index, time=time,
                                           on_progress=advance, ex=ex)
    _require_some(records, failures)
    _warn_records(records)
    if out is not None:
        write_results(records, out, config=cfg, force=force)
        info(f"wrote {out}")
    if json_out:
        print_records(records, failures)
    else:
        for r in records:
            console.print(styled((r["cloud"], "bold"), f": {r['n_points']} points ({r['nan_dropped']} NaN dropped); "
                                 f"plane {r['plane']} with {r['n_table']} inliers; {r['n_clusters']} clusters"),
                          highlight=False, soft_wrap=True)
            for c in r["clusters"]:
                flag = ("  may be merged", "yellow") if c["may_be_merged"] else ""
                console.print(styled(f"  cluster {c['id']}: {c['n_points']} pts, centroid {c['centroid']}, "
                                     f"extent {c['extent']}", flag), highlight=False, soft_wrap=True)
    _failures(failures, strict)


def _warn_records(records: list[dict]) -> None:
    for r in records:
        if r.get("units_note"):
            warn(f"{r['cloud']}: {r['units_note']}")
        for w in r.get("warnings", []):
            warn(f"{r['cloud']}: {w}")


@app.command("docking")
def docking(
    clouds: Annotated[list[str], typer.Argument(help="Cloud files or recordings (level camera frame, Y down).")],
    out: Annotated[
        Path | None, typer.Option("--out", help="Write locations: .json (full) or .csv (one row each).")
    ] = None,
    png: Annotated[Path | None, typer.Option("--png", help="Top-view PNG (like Fig 5.6); with several clouds, "
                                                            "a directory of <cloud>.png.")] = None,
    camera_height: Annotated[
        float | None, typer.Option("--camera-height", help="Camera height above the ground (m).")
    ] = None,
    no_transform: Annotated[bool, typer.Option("--no-transform", help="Ignore a pose stored with the cloud "
                                                                       "(NPZ world_from_camera, /tf).")] = False,
    ground_from_cloud: Annotated[bool, typer.Option(
        "--ground-from-cloud", help="Estimate the camera height and tilt from the floor in the cloud (for "
                                    "clouds without a recorded pose; says so when only a table top is in view).")
    ] = False,
    ground_frame: Annotated[
        str | None, typer.Option("--ground-frame", help="Ground frame of a recording's /tf tree "
                                                         "(default: docking.ground_frame = base_footprint).")
    ] = None,
    topic: TopicOpt = None,
    index: IndexOpt = None,
    time: TimeOpt = None,
    units: UnitsOpt = "auto",
    config: ConfigOpt = None,
    set_: SetOpt = None,
    force: ForceOpt = False,
    strict: StrictOpt = False,
    workers: WorkersOpt = 1,
    executor_kind: ExecutorOpt = "process",
    scheduler: SchedulerOpt = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Wheelchair docking locations on tables and desks (dissertation §5.2).

    The camera height and up axis come from --camera-height / the config, or, when --camera-height is
    not given, from the pose stored with the cloud: an NPZ's world_from_camera, or for a cloud in a
    recording the /tf (or /tf_static) transform from --ground-frame to the cloud's frame at its stamp.

    Example:  sa perceive docking scenes/scene_0000_v+00.npz --out docking.json --png top.png

    Example:  sa perceive docking trial.mcap --topic /camera/depth/points --ground-frame base_footprint

    With --ground-from-cloud the pose comes from the cloud: where the floor is in view, its plane gives
    the camera height and up axis (the record's ground and pose_source say so).

    Example:  sa perceive docking scenes/scene_0000_v+00.npz --ground-from-cloud --json

    Many clouds run on --workers processes or --executor dask (docs/parallel.md); the records and PNGs
    are the same, in the order of the clouds.

    Example:  sa perceive docking scenes/*.npz --out docking_all.json --workers 2
    """
    from sa_cli.algorithms.perception.docking import DockingConfig
    from sa_cli.config import build_config, replace
    from sa_cli.outputs import check_writable
    from sa_cli.parallel import resolve
    from sa_cli.pipelines.perceive import dock_clouds, write_results, write_top_views

    set_verbosity(quiet, verbose)
    ex = resolve(workers, executor_option(executor_kind, workers, scheduler))
    cfg = build_config(DockingConfig, section="docking", path=config, overrides=set_)
    if camera_height is not None:
        cfg = replace(cfg, camera_height=camera_height)
    if ground_frame is not None:
        cfg = replace(cfg, ground_frame=ground_frame)
    use_transform = camera_height is None and not no_transform
    if out is not None:
        check_writable(out, force)
    bar, advance = progress_callback("Docking", len(clouds))
    with bar:
        records, failures, raw = dock_clouds(clouds, cfg, units=units, topic=topic, index=index, time=time,
                                             on_progress=advance, use_transform=use_transform,
                                             ground_from_cloud=ground_from_cloud, ex=ex, keep_raw=png is not None)
    _require_some(records, failures)
    _warn_records(records)
    if out is not None:
        write_results(records, out, config=cfg, force=force)
        info(f"wrote {out}")
    if png is not None:
        write_top_views(raw, records, cfg, png, force=force)
        info(f"wrote {png}")
    if json_out:
        print_records(records, failures)
    else:
        for r in records:
            shapes = ", ".join(f"{s['id']}:{s['shape']}@{s['height']:.2f}m" for s in r["structures"]) or "none"
            console.print(styled((r["cloud"], "bold"), f": surfaces {shapes}; {r['n_safe']} safe of "
                                 f"{len(r['locations'])} locations"), highlight=False, soft_wrap=True)
            for loc in r["locations"]:
                console.print(styled(f"  {loc['id']:>2} s{loc['structure_id']} {loc['status']:<10} "
                                     f"x={loc['position'][0]:+.2f} z={loc['position'][2]:+.2f} "
                                     f"yaw={loc['yaw_deg']:+.0f}°  {loc['reason']}"), highlight=False, soft_wrap=True)
    _failures(failures, strict)


@app.command("scenes")
def scenes(
    out: Annotated[Path, typer.Argument(help="Output directory.")],
    kind: Annotated[str, typer.Option("--kind", help="docking or objects.")] = "docking",
    n: Annotated[int, typer.Option("--n", min=1, help="Number of scenes.")] = 10,
    seed: Annotated[int, typer.Option("--seed", help="Random seed.")] = 0,
    views: Annotated[str, typer.Option("--views", help="Docking view angles (deg), comma-separated.")] = "0,45,-45",
    force: ForceOpt = False,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Render PyBullet ground-truth scenes to clouds (NPZ: xyz, label, rgb) with truth JSON.

    Example:  sa perceive scenes gt/ --kind docking --n 50 --seed 1
    """
    from sa_cli.pipelines.perceive import generate_scenes

    set_verbosity(quiet, verbose)
    bar, advance = progress_callback(f"Rendering {kind} scenes", n)
    with bar:
        try:
            angles = tuple(int(v) for v in views.split(","))
        except ValueError:
            raise ConfigError(f"--views must be integers separated by commas, got {views!r}") from None
        res = generate_scenes(out, kind, n, seed, force=force, views=angles, on_progress=advance)
    if json_out:
        print_json({"out": res.out, "kind": kind, "clouds": [p.name for p in res.clouds]})
    else:
        info(f"wrote {len(res.clouds)} clouds with ground truth to {out}")


@app.command("score")
def score(
    ground_truth: Annotated[
        Path, typer.Argument(help="Ground-truth directory (sa perceive scenes, or labelled clouds).")
    ],
    results: Annotated[
        Path, typer.Argument(help="Results JSON of sa perceive docking/segment --out (or a directory).")
    ],
    kind: Annotated[str, typer.Option("--kind", help="docking or segmentation.")] = "docking",
    out: Annotated[Path | None, typer.Option("--out", help="Write the score table (.csv or .parquet).")] = None,
    min_accuracy: Annotated[float | None, typer.Option("--min-accuracy", help="Exit 1 when the overall accuracy "
                                                                              "is below this.")] = None,
    count_unobserved: Annotated[bool, typer.Option(
        "--count-unobserved", help="Docking: score locations flagged unobserved as the safe ones they are "
                                   "declared (stricter) instead of leaving them out as the source does.")] = False,
    force: ForceOpt = False,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Score docking (Table 5.3: TP/FP/TN/FN, accuracy per configuration and view) or segmentation.

    Example:  sa perceive score gt/ docking.json --kind docking
    """
    from sa_cli.outputs import write_table
    from sa_cli.pipelines.perceive import score_docking, score_segmentation

    set_verbosity(quiet, verbose)
    if kind == "docking":
        res = score_docking(ground_truth, results, exclude_unobserved=not count_unobserved)
        table = res.table
        overall = float(table[(table.configuration == "all") & (table.view == "all")]["accuracy"].iloc[0])
        for name in res.missing:
            warn(f"no result for ground-truth cloud {name}")
        if json_out:
            print_json({"table_5_3": table.to_dict(orient="records"), "accuracy": overall,
                        "shape_accuracy": res.shape_accuracy, "missing": res.missing})
        else:
            _print_table(table, "Docking (Table 5.3 layout)")
            console.print(f"overall accuracy {overall:.2%}; shape classification {res.shape_accuracy:.2%} "
                          f"({len(res.shape_table)} clouds)", highlight=False)
    elif kind == "segmentation":
        table = score_segmentation(ground_truth, results)
        overall = float("nan")
        if json_out:
            print_json(table.to_dict(orient="records"))
        else:
            short = table.rename(columns={
                "table_precision": "P", "table_recall": "R", "n_clusters": "clusters", "n_objects": "objects",
                "cluster_purity": "purity", "objects_one_cluster": "whole", "objects_split": "split",
                "merged_clusters": "merged", "merge_warned": "warned"}).drop(columns=["n_points"])
            _print_table(short, "Segmentation (P/R: table plane; whole: objects held by one cluster)")
    else:
        raise ConfigError(f"--kind must be docking or segmentation, got {kind!r}")
    if out is not None:
        write_table(table, out, force=force)
        info(f"wrote {out}")
    if min_accuracy is not None and kind == "docking" and overall < min_accuracy:
        raise CheckFailed(f"accuracy {overall:.4f} below --min-accuracy {min_accuracy}")


def _print_table(df: object, title: str) -> None:
    from rich.table import Table

    table = Table(title=styled(title))
    for col in df.columns:  # type: ignore[attr-defined]
        table.add_column(styled(col))
    for _, row in df.iterrows():  # type: ignore[attr-defined]
        table.add_row(*[f"{v:.4g}" if isinstance(v, float) else styled(v) for v in row])
    console.print(table)  # piped / captured: not squeezed into 80 columns (configure_consoles)


# grasps, descriptors and the grasp scores (sa_cli/commands/perceive_grasps.py)
app.command("grasps")(perceive_grasps.grasps)
app.command("descriptors")(perceive_grasps.descriptors)
app.command("score-grasps")(perceive_grasps.score_grasps)
app.command("score-trials")(perceive_grasps.score_trials)
