"""Semantic grasps of fitted primitives (dissertation §5.3, Table 5.5) and grasp similarity (Table 5.7).

Grasp frame (shared with `sa_cli.sim.grasp_exec`): a 4×4 pose whose origin is the point midway between
the gripper pads, whose **z axis is the approach direction** (from the hand into the object) and whose
**y axis is the closing direction** of the pads; x = y × z. Poses are expressed in the frame of
`base_from_sensor` (the robot base; the identity keeps the sensor frame).

Table 5.5, as implemented (`prescribed_kinds` gives the set per object):

| object | grasps |
|---|---|
| sphere | side (horizontal, toward the centre, from the robot's side), top (vertical, down onto the centre) |
| upright cylinder | side (horizontal, at mid-height), top (down along the axis, closing across it) |
| lateral cylinder | top only (down onto the middle of the axis, closing across it) |
| hollow (open upright) cylinder | pinch (down onto the rim nearest the robot, closing across the wall) |
| cylinder with a handle | side, from the side opposite the handle (approach toward the handle); |
|   | a hollow mug also keeps its pinch |
| box | top (down onto the top face, closing along the shorter horizontal principal axis), and side |
|   | grasps on the faces along each horizontal principal axis whose opposite size fits the gripper |

Side approaches come from the reference point (the sensor, which sits on the wheelchair beside the arm,
or the robot base) projected on the table: the approach direction is horizontal, from the reference toward
the object.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from sa_cli.algorithms.perception.primitives import MlpModel, ObjectModel, PrimitiveConfig, model_object
from sa_cli.algorithms.perception.segment import ObjectCluster, SegmentConfig, segment_scene
from sa_cli.data import FloatArray, IntArray
from sa_cli.errors import ConfigError

__all__ = [
    "GraspDetectionConfig",
    "DetectedObject",
    "detect_objects",
    "GraspConfig",
    "SemanticGrasp",
    "prescribed_kinds",
    "grasp_pose",
    "semantic_grasps",
    "pose_difference",
    "GraspSimilarity",
    "grasp_similarity",
]


@dataclass(frozen=True)
class GraspConfig:
    """Grasp synthesis options (TOML table ``[grasps.grasp]``).

    Attributes:
        max_width_m: widest object the gripper closes on (Kinova KG-2 two-finger hand: ~0.17 m).
        top_depth_m: how far below the top surface the pads close for a top grasp (m).
        pinch_depth_m: how far below the rim the pads close for a pinch (m).
        pinch_width_m: opening of a pinch across the wall (m).
    """

    max_width_m: float = 0.16
    top_depth_m: float = 0.03
    pinch_depth_m: float = 0.015
    pinch_width_m: float = 0.02

    def validate(self) -> None:
        """Raises ConfigError on non-positive values."""
        for name in ("max_width_m", "top_depth_m", "pinch_depth_m", "pinch_width_m"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"grasps.grasp.{name} must be > 0")


@dataclass(frozen=True)
class SemanticGrasp:
    """One grasp: `kind` ("side", "top", "pinch"), 4×4 `pose`, unit `approach` (= pose z), `width_m`,
    and a short `detail` (e.g. "opposite_handle", "axis_long")."""

    kind: str
    pose: FloatArray
    approach: FloatArray
    width_m: float
    detail: str = ""
    extra: dict[str, float] = field(default_factory=dict)


def prescribed_kinds(primitive: str, orientation: str = "n/a", hollow: bool = False, handle: bool = False) -> set[str]:
    """The grasp kinds Table 5.5 prescribes for an object (see the module docstring).

    Args:
        primitive: "sphere", "cylinder" or "box".
        orientation: cylinders: "upright" or "lateral".
        hollow: an open cylinder.
        handle: a cylinder with a handle.
    """
    if primitive in ("sphere", "box"):
        return {"side", "top"}
    if primitive != "cylinder":
        return set()
    if orientation == "lateral":
        return {"top"}
    kinds = {"pinch"} if hollow else {"side", "top"}
    if handle:
        kinds.add("side")
    return kinds


def _unit(v: FloatArray) -> FloatArray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else v


def _horizontal(v: FloatArray, up: FloatArray) -> FloatArray:
    return _unit(v - (v @ up) * up)


def grasp_pose(origin: FloatArray, approach: FloatArray, closing: FloatArray) -> FloatArray:
    """4×4 grasp pose: z = approach, y = closing (orthogonalised against z), x = y × z.

    Raises:
        ValueError: closing parallel to approach.
    """
    z = _unit(np.asarray(approach, dtype=np.float64))
    y = np.asarray(closing, dtype=np.float64)
    y = y - (y @ z) * z
    if np.linalg.norm(y) < 1e-9:
        raise ValueError("closing direction parallel to the approach")
    y = _unit(y)
    x = np.cross(y, z)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, origin
    return pose


def _side_dir(center: FloatArray, reference: FloatArray, up: FloatArray) -> FloatArray:
    d = _horizontal(center - reference, up)
    if np.linalg.norm(d) < 1e-9:  # reference right above the object: any horizontal direction
        helper = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        d = _horizontal(helper, up)
    return d


def _sensor_grasps(obj: ObjectModel, reference: FloatArray, cfg: GraspConfig) -> list[SemanticGrasp]:
    up = _unit(np.asarray(obj.up, dtype=np.float64))
    down = -up
    c = np.asarray(obj.center, dtype=np.float64)
    side = _side_dir(c, reference, up)
    across = np.cross(up, side)  # horizontal, perpendicular to the side approach
    out: list[SemanticGrasp] = []

    if obj.primitive == "sphere":
        w = 2 * obj.radius
        out.append(SemanticGrasp("side", grasp_pose(c, side, across), side, w))
        out.append(SemanticGrasp("top", grasp_pose(c, down, across), down, w))
        return out

    if obj.primitive == "cylinder":
        axis = _unit(np.asarray(obj.axis, dtype=np.float64))
        w = 2 * obj.radius
        if obj.orientation == "lateral":
            closing = _horizontal(np.cross(up, axis), up)
            out.append(SemanticGrasp("top", grasp_pose(c, down, closing), down, w, "across_axis"))
            return out
        top_point = c + axis * (obj.height / 2)
        if obj.hollow:
            rim = top_point - side * obj.radius - up * cfg.pinch_depth_m
            out.append(SemanticGrasp("pinch", grasp_pose(rim, down, side), down, cfg.pinch_width_m, "near_rim"))
        else:
            depth = min(cfg.top_depth_m, obj.height / 2)
            out.append(SemanticGrasp("top", grasp_pose(top_point - up * depth, down, across), down, w))
        if obj.handle:
            hd = _horizontal(np.asarray(obj.handle_direction, dtype=np.float64), up)
            out.append(SemanticGrasp("side", grasp_pose(c, hd, np.cross(up, hd)), hd, w, "opposite_handle"))
        elif not obj.hollow:
            out.append(SemanticGrasp("side", grasp_pose(c, side, across), side, w))
        return out

    if obj.primitive == "box":
        rot = np.asarray(obj.rotation, dtype=np.float64)
        size = np.asarray(obj.size, dtype=np.float64)
        a_long, a_short = _unit(rot[:, 0]), _unit(rot[:, 1])
        top_c = c + up * (size[2] / 2)
        depth = min(cfg.top_depth_m, size[2] / 2)
        # top: close along the shorter horizontal axis if it fits, else along the longer one
        if size[1] <= cfg.max_width_m:
            out.append(SemanticGrasp("top", grasp_pose(top_c - up * depth, down, a_short), down, float(size[1]),
                                     "close_short"))
        elif size[0] <= cfg.max_width_m:
            out.append(SemanticGrasp("top", grasp_pose(top_c - up * depth, down, a_long), down, float(size[0]),
                                     "close_long"))
        # side grasps from the faces along each principal axis, approached from the reference side
        faces = ((a_long, a_short, size[1], "axis_long"), (a_short, a_long, size[0], "axis_short"))
        for axis, other, width, name in faces:
            if width > cfg.max_width_m:
                continue
            approach = axis if axis @ side >= 0 else -axis
            out.append(SemanticGrasp("side", grasp_pose(c, approach, other), approach, float(width), name))
        return out
    return out


def semantic_grasps(
    obj: ObjectModel,
    cfg: GraspConfig | None = None,
    *,
    reference: FloatArray | None = None,
    base_from_sensor: FloatArray | None = None,
) -> list[SemanticGrasp]:
    """The Table 5.5 grasps of one object.

    Args:
        obj: the fitted object (sensor frame).
        cfg: options.
        reference: point (sensor frame) side grasps approach from (default: the sensor origin).
        base_from_sensor: 4×4 transform applied to every pose (default: identity).

    Returns:
        Grasps in the base frame. Grasps that would close the hand across more than ``cfg.max_width_m``
        are left out (`missing_grasps_reason` says so).
    """
    cfg = cfg or GraspConfig()
    ref = np.zeros(3) if reference is None else np.asarray(reference, dtype=np.float64)
    # the hand closes across the object for every kind but the pinch (across the wall): one width limit
    grasps = [g for g in _sensor_grasps(obj, ref, cfg) if g.kind == "pinch" or g.width_m <= cfg.max_width_m]
    if base_from_sensor is None:
        return grasps
    t = np.asarray(base_from_sensor, dtype=np.float64)
    return [SemanticGrasp(g.kind, t @ g.pose, t[:3, :3] @ g.approach, g.width_m, g.detail, g.extra) for g in grasps]


def missing_grasps_reason(obj: ObjectModel, grasps: Sequence[SemanticGrasp], cfg: GraspConfig) -> str:
    """Why `grasps` lack kinds Table 5.5 prescribes for `obj` ("" when none is missing).

    The only reason `semantic_grasps` leaves a prescribed kind out is the gripper's width.
    """
    missing = prescribed_kinds(obj.primitive, obj.orientation, obj.hollow, obj.handle) - {g.kind for g in grasps}
    if not missing:
        return ""
    return (f"no {' or '.join(sorted(missing))} grasp: the object is wider than the gripper opens "
            f"(grasp.max_width_m = {cfg.max_width_m} m)")


def _rpy(rot: FloatArray) -> FloatArray:
    """Roll, pitch, yaw (rad, ZYX convention) of rotation matrices (..., 3, 3)."""
    r20 = np.clip(-rot[..., 2, 0], -1.0, 1.0)
    pitch = np.arcsin(r20)
    roll = np.arctan2(rot[..., 2, 1], rot[..., 2, 2])
    yaw = np.arctan2(rot[..., 1, 0], rot[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def pose_difference(detected: FloatArray, human: FloatArray, symmetric: bool = True) -> FloatArray:
    """δR, δP, δY (deg) and δT (cm) between a detected grasp pose and a human's (Table 5.7).

    The rotation difference is R_human⁻¹·R_detected expressed as ZYX roll/pitch/yaw (absolute values);
    δT is the distance between the origins. A two-finger gripper is symmetric under a half turn about its
    approach axis, so with `symmetric` the smaller of the two equivalent differences (by total angle) is used.

    Args:
        detected: (4, 4) pose.
        human: (4, 4) pose.
        symmetric: account for the half-turn symmetry.

    Returns:
        (4,) [δR, δP, δY, δT].
    """
    det = np.asarray(detected, dtype=np.float64)
    hum = np.asarray(human, dtype=np.float64)
    cands = [det[:3, :3]]
    if symmetric:
        flip = np.diag([-1.0, -1.0, 1.0])
        cands.append(det[:3, :3] @ flip)
    best = None
    for r in cands:
        rel = hum[:3, :3].T @ r
        ang = np.degrees(np.abs(_rpy(rel)))
        total = float(np.degrees(np.arccos(np.clip((np.trace(rel) - 1) / 2, -1.0, 1.0))))
        if best is None or total < best[0]:
            best = (total, ang)
    assert best is not None
    dt = float(np.linalg.norm(det[:3, 3] - hum[:3, 3])) * 100.0
    out: FloatArray = np.r_[best[1], dt]  # numpy's stubs type np.r_ as Any
    return out


@dataclass(frozen=True)
class GraspSimilarity:
    """Mean ± standard error of δR, δP, δY (deg) and δT (cm) over trials (Table 5.7 layout)."""

    n: int
    mean: FloatArray
    se: FloatArray
    per_trial: FloatArray


def grasp_similarity(detected: list[FloatArray], human: list[FloatArray], symmetric: bool = True) -> GraspSimilarity:
    """Similarity of detected grasps to human grasps, one pair per trial.

    Args:
        detected: per trial, the (4, 4) detected grasp compared (e.g. the one nearest the human's).
        human: per trial, the human's final end-effector pose (4, 4).
        symmetric: see `pose_difference`.

    Returns:
        Mean and SE (sample std / √n; NaN for n < 2) of the four differences.

    Raises:
        ValueError: different numbers of poses, or none.
    """
    if len(detected) != len(human) or not detected:
        raise ValueError("need the same, non-zero number of detected and human poses")
    rows = np.stack([pose_difference(d, h, symmetric) for d, h in zip(detected, human, strict=True)])
    n = len(rows)
    se = rows.std(axis=0, ddof=1) / np.sqrt(n) if n > 1 else np.full(4, np.nan)
    return GraspSimilarity(n=n, mean=rows.mean(axis=0), se=se, per_trial=rows)


# ------------------------------------------------------------------------------------------------
# whole scenes


@dataclass(frozen=True)
class GraspScoreConfig:
    """What scoring against generated ground truth expects to be seen (TOML table ``[grasps.score]``).

    The ground truth of a generated scene records how much of each object the view saw
    (`sa_cli.sim.scenes.render_object_scene`). Scoring against what was seen separates "not in the cloud"
    from "missed by perception"; the plain scores against the full truth are always reported beside it.

    Attributes:
        min_visible_fraction: an object of which the view shows less than this fraction of the points it
            would show with the other objects removed is "occluded": left out of the observed scores.
        min_handle_fraction: a true handle counts as seen when its points are at least this fraction of the
            object's points. The same 2 % bound as the detector's `primitives.handle_min_fraction`: a
            protrusion that small is noise to the detector, and a handle turned away from the sensor leaves
            only a sliver of its top above the rim.
    """

    min_visible_fraction: float = 0.5
    min_handle_fraction: float = 0.02

    def validate(self) -> None:
        """Raises ConfigError outside [0, 1]."""
        for name in ("min_visible_fraction", "min_handle_fraction"):
            if not 0 <= getattr(self, name) <= 1:
                raise ConfigError(f"grasps.score.{name} must be in [0, 1]")


@dataclass(frozen=True)
class GraspDetectionConfig:
    """All options of grasp detection on a table-top cloud (TOML table ``[grasps]``).

    Attributes:
        segment: table plane and object clusters (`sa_cli.algorithms.perception.segment.SegmentConfig`).
        primitives: classification and fitting (`PrimitiveConfig`).
        grasp: grasp synthesis (`GraspConfig`).
        attach_distance: a cluster smaller than `attach_fraction` of its nearest neighbour cluster and closer
            to it than this (m) is merged into it — a mug handle whose joints are hidden from the sensor
            falls apart from the body at the 2 cm clustering tolerance. Objects stand ≥ 3 cm apart (§5.3),
            so this must stay below 0.03.
        attach_fraction: see `attach_distance`.
        max_fit_rms: a sphere or cylinder whose fit leaves an RMS residual above this (m) is reported as a
            poor fit — in practice two touching objects in one cluster (mOSD test45: 8.2 mm) or a shape that
            is not the primitive. Single generated objects stay under 3.2 mm, real mOSD ones under 1.6 mm.
        score: scoring against generated scenes (`sa perceive score-grasps`; not used by detection).
    """

    section: ClassVar[str] = "grasps"  # its table in a TOML config (sa_cli.config.build_config)

    segment: SegmentConfig = field(default_factory=SegmentConfig)
    primitives: PrimitiveConfig = field(default_factory=PrimitiveConfig)
    grasp: GraspConfig = field(default_factory=GraspConfig)
    attach_distance: float = 0.028
    attach_fraction: float = 0.2
    max_fit_rms: float = 0.005
    score: GraspScoreConfig = field(default_factory=GraspScoreConfig)

    def validate(self) -> None:
        """Validate every part (raises ConfigError)."""
        if not 0 <= self.attach_distance < 0.03:
            raise ConfigError("grasps.attach_distance must be in [0, 0.03)")
        if not 0 <= self.attach_fraction <= 1:
            raise ConfigError("grasps.attach_fraction must be in [0, 1]")
        if not self.max_fit_rms > 0:
            raise ConfigError("grasps.max_fit_rms must be > 0")
        self.segment.validate()
        self.primitives.validate()
        self.grasp.validate()
        self.score.validate()


@dataclass(frozen=True)
class DetectedObject:
    """One object found in a cloud: its cluster, fitted model and grasps (empty when it could not be
    modelled); `problem` says why it was not modelled or why prescribed grasps are missing."""

    object_id: str
    indices: IntArray
    centroid: FloatArray
    may_be_merged: bool
    model: ObjectModel | None
    features: FloatArray | None
    grasps: list[SemanticGrasp]
    problem: str = ""


def attach_small_clusters(
    xyz: FloatArray, clusters: list[ObjectCluster], distance: float, fraction: float
) -> list[ObjectCluster]:
    """Merge each small cluster into the nearest larger cluster closer than `distance` (see
    `GraspDetectionConfig.attach_distance`); clusters stay ordered largest first."""
    from scipy.spatial import cKDTree

    if distance <= 0 or len(clusters) < 2:
        return list(clusters)
    groups = [np.asarray(c.indices) for c in clusters]
    meta = list(clusters)
    order = sorted(range(len(groups)), key=lambda i: len(groups[i]))
    alive = [True] * len(groups)
    for i in order:
        if not alive[i]:
            continue
        tree = cKDTree(xyz[groups[i]])
        best, best_d = -1, np.inf
        for j in range(len(groups)):
            if j == i or not alive[j] or len(groups[i]) > fraction * len(groups[j]):
                continue
            d, _ = tree.query(xyz[groups[j]], k=1, distance_upper_bound=distance)
            dmin = float(np.min(d)) if len(d) else np.inf
            if dmin < best_d:
                best, best_d = j, dmin
        if best >= 0 and best_d < distance:
            merged = np.sort(np.concatenate([groups[best], groups[i]]))
            groups[best] = merged
            c = meta[best]
            meta[best] = ObjectCluster(indices=merged, centroid=xyz[merged].mean(axis=0), extent=c.extent,
                                       may_be_merged=c.may_be_merged, merge_reasons=c.merge_reasons)
            alive[i] = False
    kept = [meta[i] for i in range(len(groups)) if alive[i]]
    return sorted(kept, key=lambda c: -len(c.indices))


def detect_objects(
    xyz: FloatArray,
    cfg: GraspDetectionConfig | None = None,
    *,
    mlp: MlpModel | None = None,
    viewpoint: FloatArray | None = None,
    base_from_sensor: FloatArray | None = None,
) -> tuple[list[DetectedObject], FloatArray, list[str]]:
    """Segment a table-top cloud, model every object and synthesise its Table 5.5 grasps.

    Args:
        xyz: (N, 3) finite points in the sensor frame.
        cfg: options.
        mlp: classifier (needed when ``cfg.primitives.classifier == "mlp"``).
        viewpoint: sensor origin (default: the origin); side grasps approach from it.
        base_from_sensor: optional 4×4 applied to the grasp poses.

    Returns:
        (objects, table plane (4,), warnings).

    Raises:
        ValueError: no table plane found.
    """
    cfg = cfg or GraspDetectionConfig()
    seg = segment_scene(xyz, cfg.segment)
    vp = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, dtype=np.float64)
    objects: list[DetectedObject] = []
    warnings = list(seg.warnings)
    for k, cluster in enumerate(attach_small_clusters(xyz, seg.clusters, cfg.attach_distance, cfg.attach_fraction)):
        oid = f"object{k}"
        try:
            model, feats = model_object(xyz[cluster.indices], seg.plane, cfg.primitives, viewpoint=vp, mlp=mlp)
        except ValueError as exc:
            objects.append(DetectedObject(oid, cluster.indices, cluster.centroid, cluster.may_be_merged, None, None,
                                          [], str(exc)))
            warnings.append(f"{oid}: not modelled ({exc})")
            continue
        grasps = semantic_grasps(model, cfg.grasp, reference=vp, base_from_sensor=base_from_sensor)
        notes = [missing_grasps_reason(model, grasps, cfg.grasp)]
        if model.rms is not None and model.rms > cfg.max_fit_rms:
            notes.append(f"the {model.primitive} fits poorly (RMS {1000 * model.rms:.1f} mm > "
                         f"{1000 * cfg.max_fit_rms:.1f} mm): several touching objects, or not a {model.primitive}")
        problem = "; ".join(n for n in notes if n)
        if problem:
            warnings.append(f"{oid}: {problem}")
        objects.append(DetectedObject(oid, cluster.indices, cluster.centroid, cluster.may_be_merged, model, feats,
                                      grasps, problem))
    return objects, seg.plane, warnings
