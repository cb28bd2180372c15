"""Perception pipelines behind `sa perceive segment|docking|scenes|score` (DESIGN §5, §6).

Reads clouds (files or recordings), runs `sa_cli.algorithms.perception`, writes JSON / CSV / PNG
outputs and ground-truth scene directories, and scores results against ground truth
(Table 5.3 layout for docking; plane precision / recall and cluster purity for segmentation).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sa_cli.algorithms.perception.cloud import Cloud, camera_pose_from_transform, plane_basis
from sa_cli.algorithms.perception.docking import (
    DockingConfig,
    DockingResult,
    GroundEstimate,
    box_footprint,
    detect_docking,
    estimate_ground,
    match_locations,
)
from sa_cli.algorithms.perception.segment import Segmentation, SegmentConfig, segment_scene
from sa_cli.config import replace as config_replace
from sa_cli.errors import CloudError, ConfigError, SaError, SchemaError, TransformError
from sa_cli.outputs import (
    atomic_path,
    check_writable,
    run_directory,
    to_jsonable,
    write_json,
    write_manifest,
    write_table,
)
from sa_cli.parallel import ExecutorConfig, Progress, map_ordered
from sa_cli.replay.clouds import cloud_pose_from_tf, is_recording, parse_cloud_spec, read_cloud
from sa_cli.sim import scenes as sc

# --------------------------------------------------------------------------------------------
# reading


def load_cloud(spec: str | Path, *, topic: str | None = None, index: int | None = None, time: float | None = None,
               units: str = "auto") -> Cloud:
    """Read a cloud from a file, a recording (``--topic/--index/--time``) or ``LOG#topic@index``.

    Raises:
        CloudError: unreadable cloud.
    """
    path, opts = parse_cloud_spec(str(spec))
    if topic is not None:
        opts["topic"] = topic
    if index is not None:
        opts["index"] = index
    return read_cloud(path, units=units, time=time, **opts)


def cloud_info(cloud: Cloud) -> dict[str, Any]:
    """Bookkeeping of a cloud for outputs (points, NaNs dropped, organized shape, units)."""
    out: dict[str, Any] = {
        "source": cloud.source, "n_points": len(cloud), "n_source": cloud.n_source,
        "nan_dropped": cloud.nan_dropped, "organized_shape": list(cloud.shape) if cloud.shape else None,
        "scale_applied": cloud.scale_applied,
    }
    if cloud.scale_applied != 1.0:
        out["units_note"] = "millimetre coordinates detected; scaled to metres"
    return out


def _name(cloud: Cloud) -> str:
    src = cloud.source.split("#", 1)[0]
    stem = Path(src).stem
    return stem + ("@" + cloud.source.rsplit("@", 1)[1] if "#" in cloud.source and "@" in cloud.source else "")


# --------------------------------------------------------------------------------------------
# segmentation


def segmentation_record(cloud: Cloud, seg: Segmentation) -> dict[str, Any]:
    """JSON-able segmentation of one cloud; indices refer to the source's point order (NaNs included)."""
    orig = cloud.original_index if cloud.original_index is not None else np.arange(len(cloud))
    clusters = []
    for k, c in enumerate(seg.clusters):
        clusters.append({
            "id": k, "n_points": int(len(c.indices)), "centroid": c.centroid.round(5).tolist(),
            "extent": c.extent.round(5).tolist(), "may_be_merged": c.may_be_merged,
            "merge_reasons": list(c.merge_reasons), "indices": orig[c.indices].tolist(),
        })
    return {
        "cloud": _name(cloud), **cloud_info(cloud),
        "plane": seg.plane.round(6).tolist(), "n_table": int(len(seg.table_indices)),
        "table_indices": orig[seg.table_indices].tolist(), "n_clusters": len(clusters),
        "may_be_merged": any(c.may_be_merged for c in seg.clusters), "warnings": seg.warnings,
        "clusters": clusters,
    }


def segment_clouds(
    specs: Sequence[str | Path], cfg: SegmentConfig, *, units: str = "auto", topic: str | None = None,
    index: int | None = None, time: float | None = None, on_progress: Progress | None = None,
    ex: ExecutorConfig | None = None,
) -> tuple[list[dict[str, Any]], list[tuple[str, str]]]:
    """Segment each cloud; bad clouds are listed, not fatal.

    Each cloud is one item of `sa_cli.parallel.map_ordered` on `ex` (default: this process); the records
    come back in the order of `specs`, identical however they ran.

    Returns:
        (records, failures=(path, message)).
    """
    from functools import partial

    one = partial(_segment_one, cfg=cfg, units=units, topic=topic, index=index, time=time)
    records: list[dict[str, Any]] = []
    failures: list[tuple[str, str]] = []
    for record, failure in map_ordered(one, [str(s) for s in specs], ex, on_done=on_progress):
        if record is not None:
            records.append(record)
        elif failure is not None:
            failures.append(failure)
    return records, failures


def _segment_one(spec: str, *, cfg: SegmentConfig, units: str, topic: str | None, index: int | None,
                 time: float | None) -> tuple[dict[str, Any] | None, tuple[str, str] | None]:
    """One cloud of `segment_clouds`: (record, None) or (None, (spec, error message))."""
    try:
        cloud = load_cloud(spec, topic=topic, index=index, time=time, units=units)
        try:
            seg = segment_scene(cloud.xyz, cfg)
        except ValueError as exc:
            raise CloudError(str(exc), spec) from None
        return segmentation_record(cloud, seg), None
    except SaError as exc:
        return None, (spec, str(exc))


# --------------------------------------------------------------------------------------------
# docking


def docking_record(cloud: Cloud, res: DockingResult, cfg: DockingConfig, pose_source: str = "config") -> dict[str, Any]:
    """JSON-able docking result of one cloud (`pose_source`: where camera height and up axis came from)."""
    structures = [{
        "id": s.id, "shape": s.shape, "height": round(s.height, 4), "n_points": s.n_points,
        "center": np.round(s.center, 4).tolist(), "radius": None if s.radius is None else round(s.radius, 4),
        "corners": None if s.corners is None else np.round(s.corners, 4).tolist(),
        "circle_support": round(s.circle_support, 3), "n_objects": s.n_objects,
        "hull": np.round(s.hull, 4).tolist(),
    } for s in res.structures]
    locations = [{
        "id": k, "structure_id": loc.structure_id, "shape": loc.shape, "edge": loc.edge,
        "position": np.round(loc.position, 4).tolist(), "ground": np.round(loc.ground, 4).tolist(),
        "yaw": round(loc.yaw, 5), "yaw_deg": round(math.degrees(loc.yaw), 2), "status": loc.status,
        "safe": loc.safe, "unobserved": loc.unobserved, "anchored": loc.anchored,
        "points_in_box": loc.points_in_box, "reason": loc.reason,
    } for k, loc in enumerate(res.locations)]
    record = {"cloud": _name(cloud), **cloud_info(cloud), "camera_height": cfg.camera_height,
              "up_axis": [round(float(v), 6) for v in cfg.up_axis], "pose_source": pose_source,
              "structures": structures, "locations": locations,
              "n_safe": sum(loc.safe for loc in res.locations)}
    if res.why:
        record["no_locations_reason"] = res.why
    return record


POSE_OPTIONS = ("give the camera pose with --camera-height H and --set 'docking.up_axis=[x, y, z]', a recording's "
                "/tf (--ground-frame), or an NPZ's world_from_camera")


def ground_record(est: GroundEstimate) -> dict[str, Any]:
    """JSON-able `GroundEstimate` (the record's ``ground``)."""
    finite = bool(np.all(np.isfinite(est.up_axis)))
    return {"kind": est.kind,
            "camera_height": round(est.camera_height, 4) if math.isfinite(est.camera_height) else None,
            "up_axis": [round(float(v), 6) for v in est.up_axis] if finite else None,
            "tilt_deg": round(est.tilt_deg, 2) if math.isfinite(est.tilt_deg) else None,
            "planes": est.planes, "reason": est.reason}


def dock_clouds(
    specs: Sequence[str | Path], cfg: DockingConfig, *, units: str = "auto", topic: str | None = None,
    index: int | None = None, time: float | None = None, on_progress: Progress | None = None,
    use_transform: bool = True, ground_from_cloud: bool = False, ex: ExecutorConfig | None = None,
    keep_raw: bool = True,
) -> tuple[list[dict[str, Any]], list[tuple[str, str]], list[tuple[Cloud, DockingResult]]]:
    """Detect docking locations in each cloud.

    With `use_transform`, a cloud that carries its pose gets its camera height and up axis from it instead
    of `cfg`: an NPZ's ``world_from_camera`` (z-up world, ground at z = 0), or for a cloud of a recording
    the `/tf` transform from ``cfg.ground_frame`` to the cloud's frame at its stamp. A recording without
    that transform keeps `cfg`'s values, with a warning in the record. The record's ``camera_height``,
    ``up_axis`` and ``pose_source`` say which was used.

    With `ground_from_cloud`, the pose comes from the cloud itself (`estimate_ground`, recorded as
    ``ground``; it takes precedence over a stored pose): where the floor is in view, its plane gives the
    camera height and up axis (``pose_source`` "ground-from-cloud"); where only a table top (or no
    horizontal plane) is in view, the configured pose is kept and a warning says so and which options
    give the pose. Whenever no location is found the record's ``no_locations_reason`` says why, and so
    does a warning.

    Each cloud is one item of `sa_cli.parallel.map_ordered` on `ex` (default: this process); results come
    back in the order of `specs`, identical however they ran.

    Args:
        keep_raw: return the clouds and results for plotting (False: an empty list, nothing large is sent
            back from the workers).

    Returns:
        (records, failures, [(cloud, result)] for plotting, in the order of the records).
    """
    from functools import partial

    one = partial(_dock_one, cfg=cfg, units=units, topic=topic, index=index, time=time,
                  use_transform=use_transform, ground_from_cloud=ground_from_cloud, keep_raw=keep_raw)
    records, failures, raw = [], [], []
    for ok, first, second in map_ordered(one, [str(s) for s in specs], ex, on_done=on_progress):
        if ok:
            records.append(first)
            if second is not None:
                raw.append(second)
        else:
            failures.append((first, second))
    return records, failures, raw


def _dock_one(spec: str, *, cfg: DockingConfig, units: str, topic: str | None, index: int | None,
              time: float | None, use_transform: bool, ground_from_cloud: bool, keep_raw: bool,
              ) -> tuple[bool, Any, Any]:
    """One cloud of `dock_clouds`: (True, record, (cloud, result) or None) or (False, spec, error message)."""
    try:
        cloud = load_cloud(spec, topic=topic, index=index, time=time, units=units)
        ccfg, source, notes = cfg, "config", []
        pose = cloud.meta.get("world_from_camera") if use_transform and not ground_from_cloud else None
        ground = estimate_ground(cloud.xyz, cfg) if ground_from_cloud else None
        if ground is not None and ground.kind == "floor":
            ccfg = config_replace(cfg, camera_height=float(ground.camera_height),
                                  up_axis=tuple(float(v) for v in ground.up_axis))
            source = "ground-from-cloud"
        elif ground is not None:
            hint = ""
            if ground.kind == "table_top":
                hint = (" (the table top gives the up axis: --set 'docking.up_axis=["
                        + ", ".join(f"{v:.3f}" for v in ground.up_axis) + "]')")
            notes.append(f"{ground.reason}; the clearance test needs the floor, so the configured pose "
                         f"(camera {cfg.camera_height} m up, up axis {list(cfg.up_axis)}) was used: "
                         f"{POSE_OPTIONS}{hint}")
        elif pose is not None:
            source = "world_from_camera"
        elif use_transform and cfg.ground_frame and is_recording(path := parse_cloud_spec(str(spec))[0]):
            try:
                pose = cloud_pose_from_tf(path, cloud, cfg.ground_frame)
                source = f"tf {cfg.ground_frame} <- {cloud.frame_id}"
            except TransformError as exc:
                notes.append(f"camera height {cfg.camera_height} m from the config: {exc.message}")
        if pose is not None:
            h, up = camera_pose_from_transform(np.asarray(pose, dtype=np.float64))
            ccfg = config_replace(cfg, camera_height=h, up_axis=tuple(float(v) for v in up))
        res = detect_docking(cloud.xyz, ccfg)
        record = docking_record(cloud, res, ccfg, source)
        if ground is not None:
            record["ground"] = ground_record(ground)
        if res.why:
            seen = f" ({ground.reason})" if ground is not None and ground.kind == "floor" else ""
            if ground is None and source == "config":
                seen = (" — the pose is the configured one (no pose stored with the cloud); "
                        "--ground-from-cloud estimates it from the floor")
            notes.append(f"no docking location: {res.why}{seen}")
        if notes:
            record["warnings"] = [*record.get("warnings", []), *notes]
        return True, record, ((cloud, res) if keep_raw else None)
    except SaError as exc:
        return False, str(spec), str(exc)


LOCATION_COLUMNS = ["cloud", "id", "structure_id", "shape", "edge", "x", "y", "z", "yaw_deg", "status", "safe",
                    "unobserved", "anchored", "points_in_box", "reason"]


def locations_table(records: Sequence[dict[str, Any]]) -> pd.DataFrame:
    """One row per docking location (CSV output)."""
    rows = []
    for r in records:
        for loc in r["locations"]:
            x, y, z = loc["position"]
            rows.append({"cloud": r["cloud"], "id": loc["id"], "structure_id": loc["structure_id"],
                         "shape": loc["shape"], "edge": loc["edge"], "x": x, "y": y, "z": z,
                         "yaw_deg": loc["yaw_deg"], "status": loc["status"], "safe": loc["safe"],
                         "unobserved": loc["unobserved"], "anchored": loc["anchored"],
                         "points_in_box": loc["points_in_box"], "reason": loc["reason"]})
    return pd.DataFrame(rows, columns=LOCATION_COLUMNS)


def write_results(records: Sequence[dict[str, Any]], out: str | Path, *, config: Any, force: bool = False) -> Path:
    """Write records as JSON (``.json``: {"config", "clouds"}) or a location table (``.csv``).

    Raises:
        ConfigError: an unsupported suffix.
        OutputExistsError: `out` exists without `force`.
    """
    out = Path(out)
    if out.suffix == ".json":
        return write_json(out, {"config": to_jsonable(config), "clouds": list(records)}, force=force)
    if out.suffix == ".csv":
        return write_table(locations_table(records), out, force=force)
    raise ConfigError(f"output must end in .json or .csv, got {out.suffix!r}", out)


def write_top_views(raw: Sequence[tuple[Cloud, DockingResult]], records: Sequence[dict[str, Any]], cfg: DockingConfig,
                    png: str | Path, *, force: bool = False) -> Path:
    """``--png``: the top view of one cloud (`png` ends in .png), or a directory of ``<cloud>.png``.

    Each view is drawn with the pose its cloud was docked with (its record's camera height and up axis:
    the config, a stored pose, `/tf` or its floor).

    Raises:
        ConfigError: several clouds and `png` ends in .png.
        OutputExistsError: a PNG exists without `force`.
    """
    png = Path(png)

    def used(rec: dict[str, Any]) -> DockingConfig:
        return config_replace(cfg, camera_height=float(rec["camera_height"]), up_axis=tuple(rec["up_axis"]))

    if len(raw) == 1 and png.suffix == ".png":
        plot_top_view(raw[0][0], raw[0][1], used(records[0]), png, force=force)
        return png
    if png.suffix == ".png":
        raise ConfigError("with several clouds --png must be a directory", png)
    for (cloud, res), rec in zip(raw, records, strict=True):
        plot_top_view(cloud, res, used(rec), png / f"{rec['cloud']}.png", force=force)
    return png


def plot_top_view(cloud: Cloud, res: DockingResult, cfg: DockingConfig, out: str | Path, *, force: bool = False,
                  title: str | None = None) -> Path:
    """Top view like dissertation Fig 5.6: points by height, surfaces, ADA boxes by status, headings."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    up = np.asarray(cfg.up_axis, dtype=np.float64)
    basis = plane_basis(up / np.linalg.norm(up), forward=np.array([0.0, 0.0, 1.0]))
    step = max(len(cloud) // 60000, 1)
    pts = cloud.xyz[::step]
    g = pts @ basis[:2].T
    h = cfg.camera_height + pts @ basis[2]
    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    keep = h > cfg.floor_margin
    ax.scatter(g[keep, 0], g[keep, 1], c=h[keep], s=0.3, cmap="viridis", vmin=0, vmax=1.2, rasterized=True)
    colours = {"safe": "tab:green", "blocked": "tab:red", "unobserved": "tab:orange"}
    for s in res.structures:
        ax.add_patch(Polygon(s.hull, closed=True, fill=False, ec="k", lw=1.2))
        ax.annotate(f"{s.id}: {s.shape}", (float(s.center[0]), float(s.center[1])), ha="center", fontsize=8)
    for loc in res.locations:
        inward = np.array([math.sin(loc.yaw), math.cos(loc.yaw)])
        foot = box_footprint(loc.ground, inward, cfg)
        c = colours[loc.status]
        ax.add_patch(Polygon(foot, closed=True, fill=True, alpha=0.25, fc=c, ec=c))
        tail = loc.ground - 0.35 * inward
        ax.arrow(tail[0], tail[1], 0.25 * inward[0], 0.25 * inward[1], width=0.012, color=c)
    ax.plot([0], [0], marker="^", color="k", ms=9)
    if res.structures:  # frame the surfaces and the camera, not stray far points
        allhull = np.vstack([s.hull for s in res.structures] + [np.zeros((1, 2))])
        lo, hi = allhull.min(axis=0) - 1.2, allhull.max(axis=0) + 1.2
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(min(lo[1], -0.3), hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, camera right)")
    ax.set_ylabel("z (m, camera forward)")
    ax.set_title(title or f"{_name(cloud)}: {sum(loc.safe for loc in res.locations)} safe of {len(res.locations)}")
    from matplotlib.lines import Line2D

    ax.legend(handles=[Line2D([], [], color=c, lw=6, alpha=0.5, label=k) for k, c in colours.items()],
              loc="upper right", fontsize=8)
    out = Path(out)
    with atomic_path(out, force) as tmp:
        fig.savefig(tmp, bbox_inches="tight")
    plt.close(fig)
    return out


# --------------------------------------------------------------------------------------------
# scene generation


@dataclass
class ScenesResult:
    """What `generate_scenes` wrote."""

    out: Path
    kind: str
    clouds: list[Path] = field(default_factory=list)
    truths: list[Path] = field(default_factory=list)


def generate_scenes(out: str | Path, kind: str, n: int, seed: int, *, force: bool = False,
                    views: Sequence[int] = (0, 45, -45), on_progress: Progress | None = None) -> ScenesResult:
    """Render `n` ground-truth scenes into `out` (NPZ clouds + JSON truth per cloud + manifest).

    Docking: ``scene_NNNN_v+00.npz`` (level camera frame) and ``.json`` (true locations in that
    frame, their safety, the scene). Objects: ``objects_NNNN.npz`` (optical frame) and ``.json``
    (bodies, per-object primitive, pose, dimensions; rebuild with `sa_cli.sim.scenes.add_scene_objects`).

    Raises:
        ConfigError: unknown kind or n < 1.
        OutputExistsError: `out` holds files and `force` is false.
    """
    if kind not in ("docking", "objects"):
        raise ConfigError(f"--kind must be docking or objects, got {kind!r}")
    if n < 1:
        raise ConfigError("--n must be >= 1")
    out = Path(out)
    if out.is_dir() and not any(out.iterdir()):
        with contextlib.suppress(OSError):
            out.rmdir()  # an empty folder (e.g. made by mkdir) is no output yet: the finished run takes its place
    check_writable(out, force)  # refuse before rendering; run_directory checks again before publishing
    res = ScenesResult(out=out, kind=kind)
    cfg = DockingConfig()
    with run_directory(out, force) as run:  # built beside `out`, renamed into place when complete
        _render_scenes(run, res, kind, n, seed, cfg, views, on_progress)
        write_manifest(run, [], {"kind": kind, "n": n, "views": list(views), "docking": dataclasses.asdict(cfg)}, seed,
                       extra={"clouds": [p.name for p in res.clouds]})
    return res


def _render_scenes(run: Path, res: ScenesResult, kind: str, n: int, seed: int, cfg: DockingConfig,
                   views: Sequence[int], on_progress: Progress | None) -> None:
    """Render the scenes of `generate_scenes` into `run` (its temporary folder); `res` lists the final paths."""
    def _write(stem: str, rendered: dict, truth: dict) -> None:
        with atomic_path(run / f"{stem}.npz", force=True) as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(fh, xyz=rendered["xyz"], label=rendered["label"], rgb=rendered["rgb"],
                                    world_from_camera=np.asarray(rendered["world_from_camera"]))
        write_json(run / f"{stem}.json", truth, force=True)
        res.clouds.append(res.out / f"{stem}.npz")
        res.truths.append(res.out / f"{stem}.json")

    if kind == "docking":
        def on_scene(i: int, scene: dict, views: list[dict]) -> None:
            for v in views:
                _write(f"scene_{i:04d}_v{v['truth']['view']:+03d}", v, v["truth"])
            if on_progress:
                on_progress(1)

        sc.generate_docking(n, seed, cfg=cfg, on_scene=on_scene, views=tuple(views))
    else:
        def on_obj(i: int, scene: dict, rendered: dict) -> None:
            _write(f"objects_{i:04d}", rendered, scene)
            if on_progress:
                on_progress(1)

        sc.generate_objects(n, seed, on_scene=on_obj)


# --------------------------------------------------------------------------------------------
# scoring


def _load_results(path: str | Path) -> list[dict[str, Any]]:
    """Result records from a JSON file ({"clouds": [...]}) or every *.json in a directory."""
    p = Path(path)
    files = sorted(p.glob("*.json")) if p.is_dir() else [p]
    records: list[dict[str, Any]] = []
    for f in files:
        try:
            data = json.loads(f.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise SchemaError(f"cannot read results: {exc}", f) from None
        if isinstance(data, dict) and "clouds" in data:
            records.extend(data["clouds"])
        elif isinstance(data, dict) and "cloud" in data:
            records.append(data)
        elif not p.is_dir():
            raise SchemaError("not a results file (no 'clouds' list)", f)
    return records


TABLE_53_COLUMNS = ["configuration", "view", "n_clouds", "TP", "FP", "TN", "FN", "excluded", "accuracy"]


@dataclass
class DockingScore:
    """Docking scores: the Table 5.3 layout, shape classification and the per-location outcomes."""

    table: pd.DataFrame
    shape_accuracy: float
    shape_table: pd.DataFrame
    outcomes: pd.DataFrame
    missing: list[str]


def score_docking(truth_dir: str | Path, results: str | Path, *, tolerance: float = 0.2,
                  exclude_unobserved: bool = True) -> DockingScore:
    """Score docking results against a `generate_scenes(kind="docking")` directory.

    Each true candidate is matched to a detection (`match_locations`); rows of the table are
    configuration × view with all-views and all-configurations totals; accuracy = (TP+TN)/(TP+FP+TN+FN).
    Detections flagged ``unobserved`` are left out (column ``excluded``), as in the source, unless
    `exclude_unobserved` is False (the stricter score: they count as the safe locations they are declared).
    Shape classification compares the largest detected structure's shape with the true one.

    Raises:
        SchemaError: no ground truth found, or no result matches any ground-truth cloud.
    """
    truth_dir = Path(truth_dir)
    truths = sorted(p for p in truth_dir.glob("scene_*.json"))
    if not truths:
        raise SchemaError("no docking ground truth (scene_*.json) found", truth_dir)
    by_name = {r["cloud"]: r for r in _load_results(results)}
    rows, shapes, missing = [], [], []
    for tp in truths:
        truth = json.loads(tp.read_text())
        rec = by_name.get(tp.stem)
        if rec is None:
            missing.append(tp.stem)
            continue
        gt = truth["locations"]
        det = rec["locations"]
        m = match_locations(
            np.array([g["ground"] for g in gt]).reshape(-1, 2), np.array([g["yaw"] for g in gt]),
            np.array([g["safe"] for g in gt], dtype=bool),
            np.array([d["ground"] for d in det]).reshape(-1, 2), np.array([d["yaw"] for d in det]),
            np.array([d["safe"] for d in det], dtype=bool), tolerance=tolerance,
            det_unobserved=np.array([bool(d.get("unobserved", False)) for d in det], dtype=bool),
            exclude_unobserved=exclude_unobserved,
        )
        conf, view = truth["scene"]["configuration"], int(truth["view"])
        for x in m:
            rows.append({"cloud": tp.stem, "configuration": conf, "view": view, "truth_safe": x.truth_safe,
                         "predicted_safe": x.predicted_safe, "outcome": x.outcome, "distance": x.distance})
        true_shape = truth["scene"]["structure"]["shape"]
        found = max(rec["structures"], key=lambda s: s["n_points"])["shape"] if rec["structures"] else "none"
        shapes.append({"cloud": tp.stem, "configuration": conf, "view": view, "true_shape": true_shape,
                       "detected_shape": found, "correct": found == true_shape})
    if not shapes:
        raise SchemaError("no result matches a ground-truth cloud (names must equal the truth stems)", results)
    outcomes = pd.DataFrame(rows, columns=["cloud", "configuration", "view", "truth_safe", "predicted_safe",
                                           "outcome", "distance"])
    clouds_per = pd.DataFrame(shapes).groupby(["configuration", "view"]).size()
    table_rows = []
    configs = sorted(outcomes["configuration"].unique())
    views: list[int | str] = [0, 45, -45, "all"]
    for conf in [*configs, "all"]:
        for view_key in views:
            sel = outcomes
            if conf != "all":
                sel = sel[sel["configuration"] == conf]
            if view_key != "all":
                sel = sel[sel["view"] == view_key]
            counts = sel["outcome"].value_counts()
            n = int(counts.sum()) - int(counts.get("excluded", 0))  # scored locations
            ncl = int(sum(v for (c, vw), v in clouds_per.items()
                          if (conf == "all" or c == conf) and (view_key == "all" or vw == view_key)))
            if ncl == 0:
                continue
            table_rows.append({
                "configuration": conf, "view": str(view_key), "n_clouds": ncl,
                **{k: int(counts.get(k, 0)) for k in ("TP", "FP", "TN", "FN", "excluded")},
                "accuracy": (int(counts.get("TP", 0)) + int(counts.get("TN", 0))) / n if n else float("nan"),
            })
    shape_df = pd.DataFrame(shapes)
    return DockingScore(table=pd.DataFrame(table_rows, columns=TABLE_53_COLUMNS),
                        shape_accuracy=float(shape_df["correct"].mean()), shape_table=shape_df,
                        outcomes=outcomes, missing=missing)


SEGMENT_COLUMNS = ["cloud", "n_points", "table_precision", "table_recall", "n_clusters", "n_objects",
                   "cluster_purity", "objects_one_cluster", "objects_split", "merged_clusters", "merge_warned"]


def _labels_for(cloud_path: Path) -> np.ndarray | None:
    """Per-source-point labels (−1 where the point was dropped) of a labelled cloud; None without labels."""
    cloud = read_cloud(cloud_path)
    if cloud.label is None:
        return None
    full = np.full(cloud.n_source, -1, dtype=np.int64)
    full[cloud.original_index] = cloud.label
    return full


def score_segmentation_records(records: Sequence[dict[str, Any]], labels_of: Callable[[str], np.ndarray | None],
                               *, min_object_points: int = 100, share: float = 0.8) -> pd.DataFrame:
    """Plane precision / recall and cluster purity against mOSD-style labels (1–9 table, label // 10 object).

    Args:
        records: segmentation records (`segmentation_record`).
        labels_of: cloud name → per-source-point labels (None: no ground truth; skipped).
        min_object_points: objects with fewer labelled points are ignored.
        share: an object is "one cluster" when a single cluster holds at least this share of its points.

    Returns:
        One row per cloud (`SEGMENT_COLUMNS`): purity is the point-weighted share of each cluster's
        majority object; a merged cluster is one whose second object holds ≥ 10 % of its points.
    """
    rows = []
    for rec in records:
        labels = labels_of(rec["cloud"])
        if labels is None:
            continue
        truth_table = (labels >= 1) & (labels <= 9)
        pred = np.zeros(len(labels), dtype=bool)
        pred[np.asarray(rec["table_indices"], dtype=np.int64)] = True
        tp = int((pred & truth_table).sum())
        obj = np.where(labels >= 10, labels // 10, -1)
        ids, counts = np.unique(obj[obj >= 0], return_counts=True)
        objects = ids[counts >= min_object_points]
        pure_pts, total_pts, merged = 0, 0, 0
        best_share = {int(o): 0.0 for o in objects}
        n_clusters_of = {int(o): 0 for o in objects}
        for c in rec["clusters"]:
            idx = np.asarray(c["indices"], dtype=np.int64)
            lab = obj[idx]
            lab = lab[lab >= 0]
            total_pts += len(idx)
            if len(lab) == 0:
                continue
            u, k = np.unique(lab, return_counts=True)
            order = np.argsort(-k)
            pure_pts += int(k[order[0]])
            if len(k) > 1 and k[order[1]] >= 0.1 * len(idx):
                merged += 1
            for o, cnt in zip(u, k, strict=True):
                if int(o) in best_share:
                    size = counts[ids == o][0]
                    best_share[int(o)] = max(best_share[int(o)], cnt / size)
                    if cnt >= 0.1 * size:
                        n_clusters_of[int(o)] += 1
        rows.append({
            "cloud": rec["cloud"], "n_points": rec.get("n_points"),
            "table_precision": tp / pred.sum() if pred.sum() else float("nan"),
            "table_recall": tp / truth_table.sum() if truth_table.sum() else float("nan"),
            "n_clusters": len(rec["clusters"]), "n_objects": len(objects),
            "cluster_purity": pure_pts / total_pts if total_pts else float("nan"),
            "objects_one_cluster": int(sum(v >= share for v in best_share.values())),
            "objects_split": int(sum(v > 1 for v in n_clusters_of.values())),
            "merged_clusters": merged, "merge_warned": bool(rec.get("may_be_merged", False)),
        })
    return pd.DataFrame(rows, columns=SEGMENT_COLUMNS)


def score_segmentation(truth_dir: str | Path, results: str | Path) -> pd.DataFrame:
    """Score segmentation results against the labelled clouds in `truth_dir` (matched by file stem).

    Raises:
        SchemaError: no result matches a labelled cloud.
    """
    truth_dir = Path(truth_dir)
    clouds = {p.stem: p for p in sorted(truth_dir.iterdir()) if p.suffix.lower() in (".pcd", ".npz", ".ply")}
    records = _load_results(results)

    def labels_of(name: str) -> np.ndarray | None:
        p = clouds.get(name.split("@", 1)[0])
        return None if p is None else _labels_for(p)

    df = score_segmentation_records(records, labels_of)
    if df.empty:
        raise SchemaError("no result matches a labelled cloud in the ground-truth folder", truth_dir)
    return df
