"""`sa perceive grasps|descriptors|score-grasps` (registered by `sa_cli.commands.perceive`; DESIGN §5.3, §8)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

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
    echo,
    executor_option,
    info,
    print_json,
    print_records,
    progress_callback,
    set_verbosity,
    warn,
)
from sa_cli.errors import CheckFailed, ConfigError, SaError

if TYPE_CHECKING:
    from sa_cli.algorithms.perception.grasping import GraspDetectionConfig

__all__ = ["grasps", "descriptors", "score_grasps", "score_trials"]


def _config(config: Path | None, overrides: list[str] | None, classifier: str | None) -> GraspDetectionConfig:
    from sa_cli.algorithms.perception.grasping import GraspDetectionConfig
    from sa_cli.config import build_config

    sets = list(overrides or [])
    if classifier is not None:
        if classifier not in ("mlp", "delta"):
            raise ConfigError(f"--classifier must be mlp or delta, got {classifier!r}")
        sets.append(f"primitives.classifier={classifier}")
    return build_config(GraspDetectionConfig, section="grasps", path=config, overrides=sets)


def grasps(
    clouds: Annotated[list[str], typer.Argument(help="Cloud files (.pcd/.ply/.npz) or LOG#topic@index specs.")],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Write the grasps JSON here.")] = None,
    classifier: Annotated[str | None, typer.Option("--classifier", help="mlp (default) or delta (Table 5.4).")] = None,
    model: Annotated[Path | None, typer.Option("--model", help="MLP saved by score-grasps --save-model.")] = None,
    base_from_camera: Annotated[
        Path | None, typer.Option("--base-from-camera", help="4x4 transform (.npy or JSON) into the robot base.")
    ] = None,
    base_frame: Annotated[
        str | None, typer.Option("--base-frame", help="Or, for clouds in recordings: the robot base frame of "
                                                      "their /tf (grasps in that frame).")
    ] = None,
    strict: StrictOpt = False,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    workers: WorkersOpt = 1,
    executor_kind: ExecutorOpt = "process",
    scheduler: SchedulerOpt = None,
    json_: JsonOpt = False,
    force: ForceOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Detect table-top objects, classify and fit their primitives, and print their semantic grasps (Table 5.5).

    Output format `sa-grasps/1` (docs/grasping.md): per object its primitive, fitted parameters and grasps
    (4x4 pose, approach, width_m, kind), readable by `sa robot grasp`.

    Example: sa perceive grasps objects/objects_0000.npz --out grasps.json

    Example: sa perceive grasps "trial.mcap#/camera/points@0" --base-frame j2s7s300_link_base -o g.json

    Many clouds run on --workers processes or --executor dask (docs/parallel.md), with the same records
    in the order of the clouds.

    Example: sa perceive grasps objects/*.npz --out grasps_all.json --workers 2
    """
    from sa_cli.outputs import check_writable
    from sa_cli.parallel import resolve
    from sa_cli.pipelines import perceive_grasps as pg

    set_verbosity(quiet, verbose)
    ex = resolve(workers, executor_option(executor_kind, workers, scheduler))
    if out is not None:
        check_writable(out, force)
    cfg = _config(config, set_, classifier)
    mlp = pg.load_mlp(model) if cfg.primitives.classifier == "mlp" else None
    if base_from_camera is not None and base_frame is not None:
        raise ConfigError("give --base-from-camera or --base-frame, not both")
    transform = pg.read_matrix(base_from_camera) if base_from_camera is not None else None
    bar, advance = progress_callback("Grasps", len(clouds))
    with bar:
        records, failures = pg.grasp_clouds(clouds, cfg, mlp, base_from_sensor=transform, base_frame=base_frame,
                                            on_progress=advance, ex=ex)
    for spec, message in failures:
        warn(f"{spec}: {message}")
    if not records:
        raise SaError(f"no cloud could be processed ({len(failures)} failed)")
    for rec in records:
        for w in rec["warnings"]:
            warn(f"{rec['source']}: {w}")
        if not json_:
            info(f"{rec['source']}: {len(rec['objects'])} objects")
            for o in rec["objects"]:
                kinds = ", ".join(g["kind"] for g in o["grasps"]) or o.get("problem", "no grasps")
                extra = " ".join(k for k in ("hollow", "handle") if o.get(k))
                orient = o.get("orientation") if o.get("primitive") == "cylinder" else ""
                echo(f"  {o['object_id']}: {o['primitive']} {orient} {extra} -> {kinds}".replace("  ->", " ->"))
    doc = pg.grasps_document(records, cfg)
    if out is not None:
        pg.write_document(out, doc, force)
        info(f"wrote {out}")
    if json_:
        print_records(records, failures, format=pg.FORMAT, config=doc["config"])
    check_strict(strict, failures, len(clouds), "cloud(s)")


def descriptors(
    cloud: Annotated[str, typer.Argument(help="Cloud file or LOG#topic@index spec.")],
    descriptor: Annotated[str, typer.Option("--descriptor", "-d", help="rsd, grsd, pc or gpcsd.")],
    radius: Annotated[float, typer.Option("--radius", help="Descriptor radius / GRSD voxel (m).")] = 0.03,
    normal_radius: Annotated[
        float | None, typer.Option("--normal-radius", help="Normals by radius search (m; default 0.02).")
    ] = None,
    normal_k: Annotated[int | None, typer.Option("--normal-k", help="Normals by k-nearest search instead.")] = None,
    plane_radius: Annotated[float, typer.Option("--plane-radius", help="RSD plane radius (m).")] = 0.2,
    nr_subdiv: Annotated[int, typer.Option("--nr-subdiv", help="RSD distance bins.")] = 5,
    point: Annotated[int | None, typer.Option("--point", help="Also report this point (rsd: its histogram).")] = None,
    json_: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Compute RSD, GRSD, principal curvatures or GPCSD on a cloud with PCL's definitions.

    Example: sa perceive descriptors bun0.pcd --descriptor grsd --radius 0.03 --normal-radius 0.02 --json
    """
    from sa_cli.pipelines import perceive_grasps as pg

    set_verbosity(quiet, verbose)
    if normal_radius is not None and normal_k is not None:
        raise ConfigError("give --normal-radius or --normal-k, not both")
    rec = pg.descriptor_record(cloud, descriptor, radius=radius, normal_radius=normal_radius, normal_k=normal_k,
                               plane_radius=plane_radius, nr_subdiv=nr_subdiv, point=point)
    if json_:
        print_json(rec)
        return
    echo(f"{cloud}: {descriptor} radius {radius} ({rec['cloud']['n_points']} points, "
               f"{rec['nan_normals']} NaN normals)")
    if "histogram" in rec:
        echo("  " + " ".join(f"{b}:{int(v)}" for b, v in zip(rec["bins"], rec["histogram"], strict=True)))
    if "point" in rec:
        echo(f"  point {point}: {pg.jsonable(rec['point'])}")


def score_grasps(
    scenes: Annotated[
        Path | None, typer.Option("--scenes", help="A `sa perceive scenes --kind objects` directory.")
    ] = None,
    n: Annotated[int, typer.Option("--n", help="Or generate this many object scenes...")] = 20,
    seed: Annotated[int, typer.Option("--seed", help="...with this seed.")] = 0,
    classifier: Annotated[str | None, typer.Option("--classifier", help="Classifier behind the grasps.")] = None,
    model: Annotated[Path | None, typer.Option("--model", help="MLP JSON (default: the shipped one).")] = None,
    train_n: Annotated[int, typer.Option("--train-n", help="Train a fresh MLP on this many scenes (0: no).")] = 0,
    train_seed: Annotated[int, typer.Option("--train-seed", help="Seed of the training scenes.")] = 1001,
    save_model: Annotated[Path | None, typer.Option("--save-model", help="Write the trained MLP (JSON).")] = None,
    trials: Annotated[
        list[Path] | None, typer.Option("--trials", hidden=True, help="Deprecated: sa perceive score-trials.")
    ] = None,
    grasps_file: Annotated[
        Path | None, typer.Option("--grasps", hidden=True, help="Deprecated: sa perceive score-trials --grasps.")
    ] = None,
    min_accuracy: Annotated[
        float | None, typer.Option("--min-accuracy", help="Exit 1 if the classifier's accuracy is lower.")
    ] = None,
    min_grasp_set: Annotated[
        float | None, typer.Option("--min-grasp-set", help="Exit 1 if the share of objects with their Table 5.5 "
                                                           "set (against the truth as seen) is lower.")
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Write the per-object table (.csv/.parquet).")] = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    json_: JsonOpt = False,
    force: ForceOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Score primitives (confusion, accuracy: Tables 5.4/5.6) and Table 5.5 grasp sets on generated object scenes.

    On generated object scenes both the MLP and the Δ model are scored on the same clusters. (Similarity
    to recorded human grasps, formerly --trials/--grasps here, is `sa perceive score-trials`.)

    Example: sa perceive score-grasps --n 100 --seed 7 --min-accuracy 0.9 --min-grasp-set 1
    """
    from sa_cli.outputs import check_writable, write_table
    from sa_cli.pipelines import perceive_grasps as pg

    set_verbosity(quiet, verbose)
    if trials:
        warn("score-grasps --trials is deprecated: use `sa perceive score-trials LOG... --grasps grasps.json`")
        if grasps_file is None:
            raise ConfigError("--trials needs --grasps (a `sa perceive grasps` JSON in the base frame)")
        _score_trials(trials, grasps_file, out, json_, force)
        return
    for path in (out, save_model):
        if path is not None:
            check_writable(path, force)
    cfg = _config(config, set_, classifier)
    result: dict[str, object] = {}
    mlp = None
    if train_n > 0:
        bar, advance = progress_callback("Training scenes", train_n)
        with bar:
            mlp, n_train = pg.train_mlp(train_n, train_seed, cfg.primitives, on_progress=advance)
        info(f"trained the MLP on {n_train} objects of {train_n} scenes (seed {train_seed})")
        if save_model is not None:
            pg.save_mlp(save_model, mlp, train_n=train_n, train_seed=train_seed, primitives=cfg.primitives,
                        force=force)
    elif model is not None:
        mlp = pg.load_mlp(model)
    total = n if scenes is None else len(list(Path(scenes).glob("objects_*.npz")))
    bar, advance = progress_callback("Scoring scenes", total)
    with bar:
        res = pg.score_object_scenes(n=n, seed=seed, scene_dir=scenes, cfg=cfg, mlp=mlp, on_progress=advance)
    summary = res.summary()
    summary["grasps_from"] = cfg.primitives.classifier
    result["primitives"] = summary
    if out is not None:
        write_table(res.objects, out, force)
    if json_:
        print_json(result)
    else:
        echo(f"{res.n_scenes} scenes, {len(res.objects)} objects")
        for name, cm in res.confusion.items():
            echo(f"{name}: accuracy {res.accuracy[name]:.3f}")
            echo(cm.to_string())
        c = cfg.primitives.classifier
        echo(f"Table 5.5 grasp set produced for {res.grasp_set_ok:.3f} of all {len(res.objects)} objects "
                   f"against the full truth (grasps from the {c} classifier)")
        if res.visibility_known:
            echo(f"as seen: {res.observed} objects at least {cfg.score.min_visible_fraction:.0%} in view "
                       f"({res.occluded} occluded left out), {res.hidden_handles} handles under "
                       f"{cfg.score.min_handle_fraction:.0%} of their mug's points not expected; "
                       f"{c} accuracy {res.accuracy_observed[c]:.3f}, "
                       f"Table 5.5 grasp set {res.grasp_set_ok_observed:.3f}")
        else:
            warn("these scenes' truth has no visibility record (made by an older sa): every object counts as seen")
    if min_grasp_set is not None:
        got = res.grasp_set_ok_observed if res.visibility_known else res.grasp_set_ok
        if not got >= min_grasp_set:
            raise CheckFailed(f"Table 5.5 grasp sets for {got:.3f} of the objects < {min_grasp_set}")
    if min_accuracy is not None and res.accuracy[cfg.primitives.classifier] < min_accuracy:
        raise CheckFailed(f"{cfg.primitives.classifier} accuracy {res.accuracy[cfg.primitives.classifier]:.3f} "
                          f"< {min_accuracy}")


def score_trials(
    recordings: Annotated[list[Path], typer.Argument(help="Recordings whose final end-effector pose (base frame) "
                                                          "is the human's grasp.")],
    grasps_file: Annotated[Path, typer.Option("--grasps", help="`sa perceive grasps` JSON in the same base frame: "
                                                               "one record for all trials or one per trial.")],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="Write the per-trial table (.csv/.parquet).")] = None,
    json_: JsonOpt = False,
    force: ForceOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Similarity of detected grasps to recorded human grasps (Table 5.7): δR, δP, δY (deg), δT (cm), mean ± SE.

    Each trial's final end-effector pose is compared with the nearest detected grasp (docs/grasping.md).
    The example scores a recording from `sa simulate trial one.mcap --task task3 --goal mug --interface snp
    --assistance rbii2` against grasps.json from `sa perceive grasps objects/objects_0000.npz --out
    grasps.json` (scenes from `sa perceive scenes objects --kind objects --n 1`).

    Example: sa perceive score-trials one.mcap --grasps grasps.json --out similarity.csv
    """
    set_verbosity(quiet, verbose)
    _score_trials(recordings, grasps_file, out, json_, force)


def _score_trials(recordings: list[Path], grasps_file: Path, out: Path | None, json_: bool, force: bool) -> None:
    """`score-trials` (and the deprecated `score-grasps --trials`): score, print, write the table."""
    from sa_cli.outputs import check_writable, write_table
    from sa_cli.pipelines import perceive_grasps as pg

    if out is not None:
        check_writable(out, force)
    res = pg.score_trials(recordings, grasps_file)
    summary = res.summary
    if not json_:
        m, s = summary["mean"], summary["se"]
        echo(f"grasp similarity to the human (n={summary['n']}): "
             + ", ".join(f"{k} {m[k]:.2f} ± {s[k]:.2f}" for k in m))
    if out is not None:
        write_table(res.table, out, force)
    if json_:
        print_json({"human_similarity": summary})
