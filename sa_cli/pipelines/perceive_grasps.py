"""File-level orchestration of semantic grasps (`sa perceive grasps|descriptors|score-grasps`).

Reads clouds (through `sa_cli.replay.clouds`), runs `sa_cli.algorithms.perception.grasping`, and turns
results into the JSON documented in docs/grasping.md (format ``sa-grasps/1``), which the PyBullet grasp
executor (`sa robot grasp`) reads. Also trains / loads the primitive MLP and scores primitives and grasps
against generated ground-truth object scenes and recorded human grasps.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from sa_cli.algorithms.perception.descriptors import gpcsd, grsd, principal_curvatures, rsd
from sa_cli.algorithms.perception.grasping import (
    DetectedObject,
    GraspDetectionConfig,
    detect_objects,
    grasp_similarity,
    prescribed_kinds,
)
from sa_cli.algorithms.perception.primitives import (
    PRIMITIVE_CLASSES,
    MlpModel,
    PrimitiveConfig,
    classify_delta,
    model_object,
)
from sa_cli.algorithms.perception.primitives_model import MODEL
from sa_cli.algorithms.perception.segment import SegmentConfig, segment_scene
from sa_cli.algorithms.perception.surface import estimate_normals
from sa_cli.errors import CloudError, ConfigError, LogFormatError, SchemaError
from sa_cli.outputs import to_jsonable, write_json
from sa_cli.parallel import ExecutorConfig, Progress, map_ordered
from sa_cli.pipelines.perceive import cloud_info, load_cloud
from sa_cli.replay.clouds import cloud_pose_from_tf, is_recording, parse_cloud_spec
from sa_cli.sim.scenes import make_object_scene, render_object_scene

FORMAT = "sa-grasps/1"

SceneItem = tuple[int, dict[str, Any], np.ndarray, np.ndarray]

__all__ = [
    "FORMAT",
    "default_mlp",
    "load_mlp",
    "save_mlp",
    "cloud_record",
    "grasp_clouds",
    "descriptor_record",
    "train_mlp",
    "ScoreResult",
    "score_object_scenes",
    "human_similarity",
    "read_grasp_records",
    "score_trials",
    "TrialsScore",
]


# ------------------------------------------------------------------------------------------------
# classifier model


def default_mlp() -> MlpModel:
    """The MLP shipped with `sa` (trained by `sa perceive score-grasps --save-model`, see docs/grasping.md)."""
    return MlpModel.from_dict(MODEL)


def load_mlp(path: str | Path | None) -> MlpModel:
    """A saved MLP (JSON written by `--save-model`), or the shipped one when `path` is None.

    Raises:
        ConfigError: unreadable or malformed model file.
    """
    if path is None:
        return default_mlp()
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"cannot read MLP model: {exc}", p) from None
    try:
        return MlpModel.from_dict(data.get("model", data))
    except ConfigError as exc:
        raise ConfigError(exc.message, p) from None


# ------------------------------------------------------------------------------------------------
# grasps JSON


def _model_parameters(obj: DetectedObject) -> dict[str, Any]:
    m = obj.model
    assert m is not None
    if m.primitive == "sphere":
        return {"center": m.center, "radius": m.radius}
    if m.primitive == "cylinder":
        return {"center": m.center, "axis": m.axis, "radius": m.radius, "height": m.height,
                "handle_direction": m.handle_direction if m.handle else None}
    return {"center": m.center, "axes": m.rotation.T, "size": m.size}


def object_record(obj: DetectedObject, base_from_sensor: np.ndarray | None) -> dict[str, Any]:
    """JSON-able record of one detected object (see docs/grasping.md)."""
    rec: dict[str, Any] = {"object_id": obj.object_id, "n_points": int(len(obj.indices)),
                           "centroid": obj.centroid, "may_be_merged": bool(obj.may_be_merged)}
    if obj.model is None:
        rec.update(primitive=None, problem=obj.problem, grasps=[])
        return rec
    m = obj.model
    params = _model_parameters(obj)
    if base_from_sensor is not None:
        t = np.asarray(base_from_sensor, dtype=np.float64)
        for key in ("center",):
            params[key] = t[:3, :3] @ np.asarray(params[key]) + t[:3, 3]
        for key in ("axis", "handle_direction"):
            if params.get(key) is not None:
                params[key] = t[:3, :3] @ np.asarray(params[key])
        if "axes" in params:
            params["axes"] = (t[:3, :3] @ np.asarray(params["axes"]).T).T
    rec.update(
        primitive=m.primitive, orientation=m.orientation, hollow=m.hollow, handle=m.handle,
        parameters=params, delta=m.delta, classifier=m.classifier,
        probabilities=dict(zip(PRIMITIVE_CLASSES, m.probabilities, strict=True)), fit_rms_m=m.rms,
        grasps=[{"object_id": obj.object_id, "primitive": m.primitive, "kind": g.kind, "detail": g.detail,
                 "pose": g.pose, "approach": g.approach, "width_m": g.width_m} for g in obj.grasps],
    )
    if obj.problem:
        rec["problem"] = obj.problem
    return rec


def _world_from_camera(path: Path) -> np.ndarray | None:
    """The `world_from_camera` array stored in a generated scene's NPZ, if any."""
    if path.suffix.lower() != ".npz" or not path.is_file():
        return None
    try:
        with np.load(path) as data:
            if "world_from_camera" in data.files:
                m = np.asarray(data["world_from_camera"], dtype=np.float64)
                return m if m.shape == (4, 4) else None
    except (OSError, ValueError):
        return None
    return None


def cloud_record(
    spec: str | Path,
    cfg: GraspDetectionConfig,
    mlp: MlpModel | None,
    *,
    base_from_sensor: np.ndarray | None = None,
    topic: str | None = None,
    index: int | None = None,
    base_frame: str | None = None,
) -> dict[str, Any]:
    """Detect the grasps of one cloud; the per-cloud JSON record (format ``sa-grasps/1``).

    Args:
        base_frame: for a cloud in a recording without `base_from_sensor`: the robot base frame of the
            recording's `/tf` tree; the grasps are then given in it (``base_from_camera`` at the cloud's stamp).

    Raises:
        CloudError: unreadable cloud or no table plane.
        TransformError: `base_frame` not connected to the cloud's frame in the recording's `/tf`.
    """
    cloud = load_cloud(spec, topic=topic, index=index)
    if base_from_sensor is None and base_frame:
        path = parse_cloud_spec(str(spec))[0]
        if not is_recording(path):
            raise CloudError(f"--base-frame needs a cloud in a recording with /tf, not {Path(path).name}", spec)
        base_from_sensor = cloud_pose_from_tf(path, cloud, base_frame)
    try:
        objects, plane, warnings = detect_objects(cloud.xyz, cfg, mlp=mlp, base_from_sensor=base_from_sensor)
    except ValueError as exc:
        raise CloudError(f"no grasps: {exc}", cloud.source or spec) from None
    rec: dict[str, Any] = {"format": FORMAT, "source": str(spec), "cloud": cloud_info(cloud),
                           "frame": "base" if base_from_sensor is not None else "camera",
                           "table_plane": plane, "warnings": warnings,
                           "objects": [object_record(o, base_from_sensor) for o in objects]}
    if base_from_sensor is not None:
        rec["base_from_camera"] = base_from_sensor
    else:
        wfc = _world_from_camera(Path(str(spec)))
        if wfc is not None:
            rec["world_from_camera"] = wfc
    return rec


def grasp_clouds(
    specs: Sequence[str | Path],
    cfg: GraspDetectionConfig,
    mlp: MlpModel | None,
    *,
    base_from_sensor: np.ndarray | None = None,
    base_frame: str | None = None,
    on_progress: Progress | None = None,
    ex: ExecutorConfig | None = None,
) -> tuple[list[dict[str, Any]], list[tuple[str, str]]]:
    """`cloud_record` over many clouds, continuing past bad ones.

    Each cloud is one item of `sa_cli.parallel.map_ordered` on `ex` (default: this process): the records
    are the same and in the order of `specs` however they ran.

    Returns:
        (records, failures as (spec, message)).
    """
    from functools import partial

    one = partial(_grasp_one, cfg=cfg, mlp=mlp, base_from_sensor=base_from_sensor, base_frame=base_frame)
    records, failures = [], []
    for ok, value in map_ordered(one, list(specs), ex, on_done=on_progress):
        if ok:
            records.append(value)
        else:
            failures.append(value)
    return records, failures


def _grasp_one(spec: str | Path, *, cfg: GraspDetectionConfig, mlp: MlpModel | None,
               base_from_sensor: np.ndarray | None, base_frame: str | None) -> tuple[bool, Any]:
    """One cloud of `grasp_clouds`: (True, record) or (False, (spec, message))."""
    try:
        return True, cloud_record(spec, cfg, mlp, base_from_sensor=base_from_sensor, base_frame=base_frame)
    except (CloudError, SchemaError, LogFormatError) as exc:
        return False, (str(spec), exc.message)


def grasps_document(records: list[dict[str, Any]], cfg: GraspDetectionConfig) -> dict[str, Any]:
    """One record → that record (plus the config); several → ``{"format", "config", "clouds": [...]}``."""
    if len(records) == 1:
        return {**records[0], "config": asdict(cfg)}
    return {"format": FORMAT, "config": asdict(cfg), "clouds": records}


def read_matrix(path: str | Path) -> np.ndarray:
    """A 4×4 transform from a .npy file or a JSON file (nested list, or an object with `base_from_camera`).

    Raises:
        ConfigError: unreadable or not 4×4.
    """
    p = Path(path)
    try:
        if p.suffix.lower() == ".npy":
            m = np.load(p)
        else:
            data = json.loads(p.read_text())
            if isinstance(data, dict):
                data = data.get("base_from_camera", data.get("matrix"))
            m = np.asarray(data, dtype=np.float64)
    except (OSError, ValueError, json.JSONDecodeError) as exc:
        raise ConfigError(f"cannot read transform: {exc}", p) from None
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise ConfigError("transform must be a finite 4x4 matrix", p)
    return m


# ------------------------------------------------------------------------------------------------
# descriptors


def descriptor_record(
    spec: str | Path,
    descriptor: str,
    *,
    radius: float,
    normal_radius: float | None = None,
    normal_k: int | None = None,
    plane_radius: float = 0.2,
    nr_subdiv: int = 5,
    point: int | None = None,
) -> dict[str, Any]:
    """Compute one descriptor on a whole cloud with PCL's conventions (the `sa perceive descriptors` output).

    Args:
        spec: cloud file / recording spec.
        descriptor: "rsd", "grsd", "pc" or "gpcsd".
        radius: descriptor radius (RSD/PC search radius; GRSD/GPCSD voxel leaf and radius).
        normal_radius: normals by radius search (default 0.02 m when `normal_k` is None).
        normal_k: normals by k-nearest search instead.
        plane_radius: RSD plane radius.
        nr_subdiv: RSD distance bins.
        point: for rsd / pc, also report the full per-point value of this point index.

    Raises:
        ConfigError: unknown descriptor or bad parameters.
        CloudError: unreadable cloud.
    """
    if descriptor not in ("rsd", "grsd", "pc", "gpcsd"):
        raise ConfigError(f"--descriptor must be rsd, grsd, pc or gpcsd, got {descriptor!r}")
    if not 0 < radius < float("inf"):
        raise ConfigError(f"--radius must be a finite number > 0, got {radius}")
    if normal_radius is not None and not 0 < normal_radius < float("inf"):
        raise ConfigError(f"--normal-radius must be a finite number > 0, got {normal_radius}")
    if not 0 < plane_radius < float("inf"):
        raise ConfigError(f"--plane-radius must be a finite number > 0, got {plane_radius}")
    cloud = load_cloud(spec)
    xyz = cloud.xyz
    if normal_k is not None:
        normals, curvature = estimate_normals(xyz, k=normal_k)
        nparams: dict[str, Any] = {"k": normal_k}
    else:
        nr = 0.02 if normal_radius is None else normal_radius
        normals, curvature = estimate_normals(xyz, radius=nr)
        nparams = {"radius": nr}
    rec: dict[str, Any] = {"source": str(spec), "cloud": cloud_info(cloud), "descriptor": descriptor,
                           "radius": radius, "normals": nparams,
                           "nan_normals": int((~np.isfinite(normals).all(axis=1)).sum())}
    if point is not None and not 0 <= point < len(xyz):
        raise ConfigError(f"--point {point} out of range (cloud has {len(xyz)} points)")
    if descriptor == "grsd":
        rec["histogram"] = grsd(xyz, normals, radius)
        rec["bins"] = [f"{i}-{j}" for i in range(6) for j in range(i, 6)]
    elif descriptor == "gpcsd":
        rec["histogram"] = gpcsd(xyz, normals, radius)
        rec["bins"] = [f"{i}-{j}" for i in range(6) for j in range(i, 6)] + ["n_plane", "n_cylinder", "n_sphere"]
    elif descriptor == "rsd":
        res = rsd(xyz, normals, radius, plane_radius=plane_radius, nr_subdiv=nr_subdiv, histograms=point is not None)
        rec.update(plane_radius=plane_radius, nr_subdiv=nr_subdiv, r_min=res.r_min, r_max=res.r_max)
        if point is not None and res.histograms is not None:
            rec["point"] = {"index": point, "r_min": res.r_min[point], "r_max": res.r_max[point],
                            "histogram": res.histograms[point]}
    else:
        pcs = principal_curvatures(xyz, normals, radius=radius)
        rec.update(direction=pcs.direction, pc1=pcs.pc1, pc2=pcs.pc2)
        if point is not None:
            rec["point"] = {"index": point, "direction": pcs.direction[point], "pc1": pcs.pc1[point],
                            "pc2": pcs.pc2[point]}
    return rec


# ------------------------------------------------------------------------------------------------
# training and scoring on generated object scenes


TRUE_CLASS = {"box": "box", "sphere": "sphere", "cylinder_upright": "cylinder", "cylinder_lateral": "cylinder",
              "hollow_cylinder": "cylinder", "mug": "cylinder"}


def _scene_objects(
    n: int, seed: int, on_progress: Progress | None = None, visibility: bool = True
) -> Iterator[SceneItem]:
    """Render generated object scenes one at a time; yield (index, scene, xyz (N, 3), labels (N,)).

    Uses `sa_cli.sim.scenes` (the same scenes as `sa perceive scenes OUT --kind objects --n N --seed S`);
    `visibility` completes the truth with what the view saw (see `render_object_scene`).
    """
    for i in range(n):
        scene = make_object_scene(i, seed)
        rendered = render_object_scene(scene, seed, visibility=visibility)
        xyz = rendered["xyz"].reshape(-1, 3).astype(np.float64)
        label = rendered["label"].ravel()
        ok = np.isfinite(xyz).all(axis=1)
        yield i, scene, xyz[ok], label[ok]
        if on_progress:
            on_progress(1)


def _dir_objects(scene_dir: Path, on_progress: Progress | None = None) -> Iterator[SceneItem]:
    """Yield (index, scene, xyz, labels) from a `sa perceive scenes --kind objects` directory."""
    clouds = sorted(scene_dir.glob("objects_*.npz"))
    if not clouds:
        raise SchemaError("no objects_*.npz scenes found", scene_dir)
    for i, cp in enumerate(clouds):
        truth = cp.with_suffix(".json")
        if not truth.is_file():
            raise SchemaError("ground truth missing for cloud", truth)
        scene = json.loads(truth.read_text())
        with np.load(cp) as data:
            xyz = np.asarray(data["xyz"], dtype=np.float64).reshape(-1, 3)
            label = np.asarray(data["label"]).ravel()
        ok = np.isfinite(xyz).all(axis=1)
        yield i, scene, xyz[ok], label[ok]
        if on_progress:
            on_progress(1)


def train_mlp(
    n_scenes: int = 40, seed: int = 1001, cfg: PrimitiveConfig | None = None, mlp_seed: int = 0,
    on_progress: Progress | None = None,
) -> tuple[MlpModel, int]:
    """Train the primitive MLP on generated object scenes (objects cut out by their ground-truth labels).

    Args:
        n_scenes: training scenes.
        seed: scene seed (use one different from any evaluation seed).
        cfg: primitive options (the features depend on `voxel`, `normal_radius`, `descriptor_radius`).
        mlp_seed: `random_state` of the MLP.

    Returns:
        (model, number of training objects).
    """
    cfg = cfg or PrimitiveConfig()
    feats, labels = [], []
    for _i, scene, xyz, label in _scene_objects(n_scenes, seed, on_progress, visibility=False):
        seg = segment_scene(xyz, SegmentConfig())
        for obj in scene["objects"]:
            pts = xyz[label == obj["label"]]
            if len(pts) < 50:
                continue
            try:
                _, f = model_object(pts, seg.plane, PrimitiveConfig(**{**asdict(cfg), "classifier": "delta"}))
            except ValueError:
                continue
            feats.append(f)
            labels.append(TRUE_CLASS[obj["kind"]])
    if len(set(labels)) < 2:
        raise ConfigError("training scenes hold fewer than two primitive classes")
    return MlpModel.train(np.stack(feats), labels, seed=mlp_seed), len(labels)


def save_mlp(path: str | Path, model: MlpModel, *, train_n: int, train_seed: int, primitives: PrimitiveConfig,
             force: bool = False) -> Path:
    """Write a trained MLP as JSON (``--save-model``; read back by `load_mlp`) with how it was trained.

    Raises:
        OutputExistsError: `path` exists without `force`.
    """
    return write_json(path, {"model": model.to_dict(), "train_n": train_n, "train_seed": train_seed,
                             "primitives": primitives}, force)


def write_model_module(model: MlpModel, path: str | Path, note: str = "") -> Path:
    """Write `model` as the Python module `primitives_model.py` (the shipped default), lines ≤ 120."""
    import textwrap

    d = model.to_dict()
    lines = ['"""The primitive MLP shipped with `sa` (generated by',
             '`sa_cli.pipelines.perceive_grasps.write_model_module`; do not edit by hand).', '']
    lines += textwrap.wrap(note, 110) if note else []
    lines += ['"""', '', 'from __future__ import annotations', '',
              'MODEL: dict[str, list[str] | list[float] | list[list[float]]] = {']
    for key in ("classes", "mean", "scale", "b1", "b2", "w1", "w2"):
        value = d[key] if key == "classes" else np.round(np.asarray(d[key], dtype=np.float64), 10).tolist()
        body = textwrap.wrap(f"{key!r}: {value!r},".replace("'", '"'), 112, break_long_words=False,
                             break_on_hyphens=False)
        lines += ["    " + body[0]] + ["        " + b for b in body[1:]]
    lines.append("}")
    p = Path(path)
    p.write_text("\n".join(lines) + "\n")
    return p


@dataclass
class ScoreResult:
    """Primitive and grasp scoring over object scenes (Tables 5.4 / 5.6 layout).

    Attributes:
        objects: one row per ground-truth object (true and predicted primitive by both models, grasp kinds
            produced, prescribed for the full truth and for what the view saw, whether they agree).
        confusion: confusion matrices (rows true, columns predicted) per classifier.
        accuracy: primitive accuracy per classifier over all objects (undetected objects count as wrong).
        grasp_set_ok: fraction of all objects whose grasp kinds equal the Table 5.5 set of their true
            primitive (hollow, handle, orientation from the full truth).
        n_scenes: scenes scored.
        observed: objects the view saw well enough (`GraspScoreConfig.min_visible_fraction`).
        accuracy_observed: primitive accuracy per classifier over those.
        grasp_set_ok_observed: over those, the fraction whose kinds equal the Table 5.5 set of the true
            primitive as seen: a handle counts only when enough of it is in the cloud
            (`GraspScoreConfig.min_handle_fraction`).
        occluded: objects left out as occluded.
        hidden_handles: handles not counted as seen (on observed objects).
        visibility_known: False for scenes generated before the truth recorded visibility (then every
            object counts as fully seen).
    """

    objects: pd.DataFrame
    confusion: dict[str, pd.DataFrame] = field(default_factory=dict)
    accuracy: dict[str, float] = field(default_factory=dict)
    grasp_set_ok: float = float("nan")
    n_scenes: int = 0
    observed: int = 0
    accuracy_observed: dict[str, float] = field(default_factory=dict)
    grasp_set_ok_observed: float = float("nan")
    occluded: int = 0
    hidden_handles: int = 0
    visibility_known: bool = True

    def summary(self) -> dict[str, Any]:
        """JSON-able summary."""
        return {"n_scenes": self.n_scenes, "n_objects": int(len(self.objects)), "accuracy": self.accuracy,
                "grasp_set_ok": self.grasp_set_ok,
                "observed": {"n_objects": self.observed, "occluded": self.occluded,
                             "hidden_handles": self.hidden_handles, "accuracy": self.accuracy_observed,
                             "grasp_set_ok": self.grasp_set_ok_observed,
                             "visibility_known": self.visibility_known},
                "confusion": {k: {"labels": list(v.index), "matrix": v.to_numpy().tolist()}
                              for k, v in self.confusion.items()}}


def _handle_view_angle(scene: dict[str, Any], obj: dict[str, Any]) -> float:
    """Horizontal angle (deg) between a true handle's direction and the direction from the object to the
    sensor (0: facing the sensor, 180: hidden behind the body); NaN without a handle."""
    if not obj.get("handle") or "handle_direction" not in obj or "camera" not in scene:
        return float("nan")
    to_cam = np.asarray(scene["camera"]["eye"], dtype=np.float64) - np.asarray(obj["position"], dtype=np.float64)
    hd = np.asarray(obj["handle_direction"], dtype=np.float64)
    to_cam[2] = hd[2] = 0.0
    nc, nh = np.linalg.norm(to_cam), np.linalg.norm(hd)
    if nc == 0 or nh == 0:
        return float("nan")
    return float(np.degrees(np.arccos(np.clip(to_cam @ hd / (nc * nh), -1.0, 1.0))))


def _seen(obj: dict[str, Any], cfg: GraspDetectionConfig) -> tuple[float, int, bool, bool]:
    """(visible fraction, handle points, object observed, handle seen) from the truth's visibility record;
    without one the object counts as fully seen."""
    vis = obj.get("visibility")
    if vis is None:
        return 1.0, -1, True, bool(obj.get("handle"))
    frac = float(vis["visible_fraction"])
    handle_pts = int(vis.get("handle_points", 0))
    handle_seen = bool(obj.get("handle")) and handle_pts >= cfg.score.min_handle_fraction * max(vis["points"], 1)
    return frac, handle_pts, frac >= cfg.score.min_visible_fraction, handle_seen


def score_object_scenes(
    *,
    n: int = 0,
    seed: int = 0,
    scene_dir: str | Path | None = None,
    cfg: GraspDetectionConfig | None = None,
    mlp: MlpModel | None = None,
    on_progress: Progress | None = None,
) -> ScoreResult:
    """Run grasp detection on object scenes and score primitives (both classifiers) and grasp sets.

    Each ground-truth object is matched to the detected cluster holding most of its points; an object with
    no cluster counts as misclassified ("missed"). Both the MLP and the Δ model are scored on the same
    clusters; grasps come from the configured classifier.

    Args:
        n, seed: generate `n` scenes with `seed` (ignored when `scene_dir` is given).
        scene_dir: a `sa perceive scenes --kind objects` directory.
        cfg: detection options (its classifier decides the grasps).
        mlp: the MLP (default: the shipped one).

    Raises:
        SchemaError: no scenes.
    """
    cfg = cfg or GraspDetectionConfig()
    mlp = mlp or default_mlp()
    source = (_dir_objects(Path(scene_dir), on_progress) if scene_dir is not None
              else _scene_objects(n, seed, on_progress))
    rows: list[dict[str, Any]] = []
    n_scenes = 0
    for i, scene, xyz, label in source:
        n_scenes += 1
        objects, _, _ = detect_objects(xyz, cfg, mlp=mlp)
        owner: dict[int, tuple[int, DetectedObject | None]] = {}
        for det in objects:
            labs, counts = np.unique(label[det.indices], return_counts=True)
            for lab, cnt in zip(labs, counts, strict=True):
                if lab >= 10 and cnt > owner.get(int(lab), (0, None))[0]:
                    owner[int(lab)] = (int(cnt), det)
        for obj in scene["objects"]:
            true = TRUE_CLASS[obj["kind"]]
            # the scene truth's "orientation" holds the body quaternion; the kind names the lying cylinder
            orient = "n/a" if true != "cylinder" else ("lateral" if obj["kind"] == "cylinder_lateral" else "upright")
            hollow, handle = bool(obj.get("hollow")), bool(obj.get("handle"))
            want = prescribed_kinds(true, orient, hollow, handle)
            frac, handle_pts, observed, handle_seen = _seen(obj, cfg)
            want_seen = prescribed_kinds(true, orient, hollow, handle_seen)
            row: dict[str, Any] = {"scene": i, "object": obj["name"], "kind": obj["kind"], "true": true,
                                   "true_orientation": orient, "true_hollow": hollow, "true_handle": handle,
                                   "prescribed": "+".join(sorted(want)), "visible_fraction": frac,
                                   "handle_points": handle_pts, "observed": observed, "handle_seen": handle_seen,
                                   "prescribed_seen": "+".join(sorted(want_seen))}
            row["handle_view_deg"] = _handle_view_angle(scene, obj)
            found = owner.get(int(obj["label"]), (0, None))[1]
            if found is None or found.model is None:
                row.update(pred_mlp="missed", pred_delta="missed", produced="", grasp_set_ok=False,
                           grasp_set_ok_seen=False, delta=np.nan)
            else:
                m = found.model
                p_mlp = mlp.predict(found.features)[0] if found.features is not None else "missed"
                got = {g.kind for g in found.grasps}
                row.update(pred_mlp=p_mlp, pred_delta=classify_delta(m.delta, cfg.primitives), delta=m.delta,
                           pred_orientation=m.orientation, pred_hollow=m.hollow, pred_handle=m.handle,
                           produced="+".join(sorted(got)), grasp_set_ok=got == want, grasp_set_ok_seen=got == want_seen,
                           merged=found.may_be_merged)
            rows.append(row)
    if not rows:
        raise SchemaError("no object scenes to score", scene_dir)
    df = pd.DataFrame(rows)
    seen = df[df["observed"]]
    res = ScoreResult(objects=df, n_scenes=n_scenes, grasp_set_ok=float(df["grasp_set_ok"].mean()),
                      observed=len(seen), occluded=int((~df["observed"]).sum()),
                      grasp_set_ok_observed=float(seen["grasp_set_ok_seen"].mean()) if len(seen) else float("nan"),
                      hidden_handles=int((seen["true_handle"] & ~seen["handle_seen"]).sum()),
                      visibility_known=bool((df["handle_points"] >= 0).all()))
    labels = list(PRIMITIVE_CLASSES)
    for name, col in (("mlp", "pred_mlp"), ("delta", "pred_delta")):
        cols = labels + (["missed"] if (df[col] == "missed").any() else [])
        cm = pd.crosstab(pd.Categorical(df["true"], labels), pd.Categorical(df[col], cols), dropna=False)
        cm.index.name, cm.columns.name = "true", "predicted"
        res.confusion[name] = cm
        res.accuracy[name] = float((df["true"] == df[col]).mean())
        res.accuracy_observed[name] = float((seen["true"] == seen[col]).mean()) if len(seen) else float("nan")
    return res


# ------------------------------------------------------------------------------------------------
# similarity to recorded human grasps


def _pose_matrix(x: np.ndarray, q: np.ndarray) -> np.ndarray:
    """4×4 from position and quaternion (x, y, z, w)."""
    from scipy.spatial.transform import Rotation

    m = np.eye(4)
    m[:3, :3] = Rotation.from_quat(np.asarray(q, dtype=np.float64)).as_matrix()
    m[:3, 3] = x
    return m


def human_similarity(trials: Sequence[Any], grasp_docs: Sequence[dict[str, Any]]) -> tuple[pd.DataFrame, dict]:
    """Compare each trial's final end-effector pose (the human's grasp) with the nearest detected grasp.

    Args:
        trials: `Trial` objects (their last sample's x, q is the human's grasp, in the base frame).
        grasp_docs: `sa perceive grasps` records (frame "base"), one per trial, or a single one for all.

    Returns:
        (per-trial table: trial_id, object_id, kind, dR, dP, dY (deg), dT (cm);
         summary {"n", "mean": {...}, "se": {...}} in the Table 5.7 layout).

    Raises:
        SchemaError: no grasps, or the number of grasp records matches neither 1 nor the trials.
    """
    if len(grasp_docs) not in (1, len(trials)):
        raise SchemaError(f"need one grasps record or one per trial ({len(trials)}), got {len(grasp_docs)}")
    detected, human, rows = [], [], []
    for k, trial in enumerate(trials):
        doc = grasp_docs[0] if len(grasp_docs) == 1 else grasp_docs[k]
        cands = [(o["object_id"], g) for o in doc.get("objects", []) for g in o.get("grasps", [])]
        if not cands:
            raise SchemaError(f"no grasps to compare with trial {trial.trial_id}")
        h = _pose_matrix(np.asarray(trial.x)[-1], np.asarray(trial.q)[-1])
        poses = [np.asarray(g["pose"], dtype=np.float64) for _, g in cands]
        dists = [float(np.linalg.norm(p[:3, 3] - h[:3, 3])) for p in poses]
        best = int(np.argmin(dists))
        detected.append(poses[best])
        human.append(h)
        rows.append({"trial_id": trial.trial_id, "object_id": cands[best][0], "kind": cands[best][1].get("kind", "")})
    sim = grasp_similarity(detected, human)
    df = pd.DataFrame(rows)
    for j, name in enumerate(("dR_deg", "dP_deg", "dY_deg", "dT_cm")):
        df[name] = sim.per_trial[:, j]
    names = ("dR_deg", "dP_deg", "dY_deg", "dT_cm")
    summary = {"n": sim.n, "mean": dict(zip(names, sim.mean.tolist(), strict=True)),
               "se": dict(zip(names, sim.se.tolist(), strict=True))}
    return df, summary


def read_grasp_records(path: str | Path) -> list[dict[str, Any]]:
    """The per-cloud records of a `sa perceive grasps` JSON (its ``clouds`` list, or the file as one record).

    Raises:
        ConfigError: the file cannot be read or is not JSON.
        SchemaError: it holds no grasp record (neither a ``clouds`` list nor an ``objects`` list).
    """
    p = Path(path)
    try:
        doc = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"cannot read grasps: {exc}", p) from None
    records = doc.get("clouds", [doc]) if isinstance(doc, dict) else None
    if not isinstance(records, list) or not all(isinstance(r, dict) and "objects" in r for r in records):
        raise SchemaError("not a `sa perceive grasps` JSON (no 'clouds' list of records with 'objects')", p)
    return records


@dataclass
class TrialsScore:
    """`score_trials`: one row per trial and the Table 5.7 summary (`human_similarity`)."""

    table: pd.DataFrame
    summary: dict[str, Any]
    n_recordings: int


def score_trials(recordings: Sequence[str | Path], grasps: str | Path) -> TrialsScore:
    """Grasp similarity to the human (Table 5.7) of recorded trials against a `sa perceive grasps` JSON.

    Each trial's final end-effector pose (base frame) is compared with the nearest detected grasp
    (`human_similarity`); the grasps JSON holds one record for all trials or one per trial, in order.

    Raises:
        ConfigError / SchemaError: unreadable grasps file or recordings, or mismatched record counts.
    """
    from sa_cli.replay import load_trials  # the recording readers (mcap, rosbags): only this function needs them

    records = read_grasp_records(grasps)
    trials = [t for path in recordings for t in load_trials(path)]
    table, summary = human_similarity(trials, records)
    return TrialsScore(table=table, summary=summary, n_recordings=len(recordings))


def jsonable(obj: Any) -> Any:
    """Re-export of `sa_cli.outputs.to_jsonable` for the command module."""
    return to_jsonable(obj)


def write_document(path: str | Path, doc: dict[str, Any], force: bool) -> Path:
    """Atomic JSON write (refuses to overwrite without `force`)."""
    return write_json(path, doc, force=force)
