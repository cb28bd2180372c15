"""`sa robot replay | grasp | counterfactual`: file I/O around the PyBullet arm (DESIGN §6, docs/robot.md).

Replay output directory:
    steps.csv       one row per replayed step: trial_id, step, t, recorded x/y/z, model x/y/z,
                    fk_error_m (joints recorded) or ik_error_m (IK replay), rotation error, reached,
                    joint-limit and collision flags, the joint angles used
    summary.json    aggregate keys (fk_error_median_m, fk_error_max_m when joints were recorded;
                    ik_error_*; n_unreachable; limit/collision step counts; elapsed_s) + per-trial entries
    manifest.json   inputs with SHA-256, config, versions
    frames/         PNG frames (tiny renderer) when asked

Grasp output: grasp_trials.csv (one row per trial), grasp_summary.csv (per object and primitive),
summary.json, manifest.json. Counterfactual output: counterfactual.csv (one row per trial),
summary.json (with the assumption spelled out), manifest.json.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import pandas as pd

from sa_cli.algorithms.rotations import quat_angle, quat_from_yaw
from sa_cli.errors import ConfigError, PartialFailure, SaError, SchemaError, SimulationError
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
from sa_cli.replay.trial import Trial
from sa_cli.safe_names import safe_component
from sa_cli.sim.arm import ARMS, Arm, add_marker, arm_spec, connect
from sa_cli.sim.arm import p as pb
from sa_cli.sim.counterfactual import CounterfactualConfig, run_counterfactual, summarize_counterfactual
from sa_cli.sim.grasp_exec import Grasp, GraspConfig, GraspWorld, SceneObject, run_grasp_trials, summarize_grasps

if TYPE_CHECKING:
    from sa_cli.replay.load import LoadOptions


@dataclass(frozen=True)
class RobotReplayConfig:
    """Options of `sa robot replay` (TOML table `[robot]`).

    Attributes:
        arm: `auto` (from the recorded joint names; `j2s7s300` otherwise), `j2s7s300` or `mico`.
        ik_tolerance_m: an IK pose farther than this from the recorded position is unreachable.
        ik_rotation_tolerance_deg: the orientation tolerance of IK.
        ik_restarts: random restarts of IK when the seeded solve misses.
        limit_tolerance_deg: a joint beyond its limit by more than this is a limit event.
        collisions: check self- and scene collisions at every step.
        frame_width, frame_height: rendered frame size (px).
    """

    section: ClassVar[str] = "robot"  # its table in a TOML config (sa_cli.config.build_config)

    arm: str = "auto"
    ik_tolerance_m: float = 0.005
    ik_rotation_tolerance_deg: float = 3.0
    ik_restarts: int = 4
    limit_tolerance_deg: float = 0.5
    collisions: bool = True
    frame_width: int = 320
    frame_height: int = 240

    def validate(self) -> None:
        """Raises: ConfigError for bad values."""
        if self.arm != "auto":
            arm_spec(self.arm)
        if not self.ik_tolerance_m > 0 or not self.ik_rotation_tolerance_deg > 0:
            raise ConfigError("robot.ik tolerances must be > 0")
        if self.ik_restarts < 0 or self.limit_tolerance_deg < 0:
            raise ConfigError("robot.ik_restarts and robot.limit_tolerance_deg must be >= 0")
        if self.frame_width < 16 or self.frame_height < 16:
            raise ConfigError("robot.frame_width/height must be >= 16")


def _arm_for(trial: Trial, cfg: RobotReplayConfig) -> str:
    if cfg.arm != "auto":
        return cfg.arm
    for name, spec in ARMS.items():
        if any(n.startswith(spec.prefix + "_") for n in trial.joint_names):
            return name
    return "j2s7s300"


def _joint_columns(trial: Trial, arm: Any) -> tuple[np.ndarray, np.ndarray | None]:
    """The recorded arm joints in model order (N, dof), and finger angles (N, F) or None.

    Raises:
        SchemaError: recorded joints that do not name (or count) the model's joints.
    """
    joints = np.asarray(trial.joints, float)
    names = list(trial.joint_names)
    if names:
        missing = [n for n in arm.joint_names if n not in names]
        if missing:
            raise SchemaError(
                f"trial {trial.trial_id}: recorded joints {names[:3]}... do not include {missing[0]} "
                f"(model {arm.spec.name}); pass --arm", trial.source or None)
        q = joints[:, [names.index(n) for n in arm.joint_names]]
        fingers = [names.index(n) for n in arm.finger_names if n in names]
        return q, joints[:, fingers] if fingers else None
    if joints.shape[1] < arm.dof:
        raise SchemaError(f"trial {trial.trial_id}: {joints.shape[1]} joints recorded, model has {arm.dof}",
                          trial.source or None)
    return joints[:, : arm.dof], None


def replay_trial(
    trial: Trial,
    cfg: RobotReplayConfig | None = None,
    *,
    frames_dir: str | Path | None = None,
    every: int = 1,
    scene: Mapping[str, Any] | None = None,
    force: bool = False,
    on_progress: Progress | None = None,
) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Replay one trial on the arm model: FK of the recorded joints, else IK along the recorded path.

    Args:
        trial: the recorded trial (x, q in the arm's base frame; joints when recorded).
        cfg: replay options.
        frames_dir: write a PNG every `every` steps here (tiny renderer).
        every: frame interval in steps.
        scene: an object scene (`sa_cli.sim.scenes` ground truth) placed in the base frame for
            scene-collision checks.
        force: overwrite existing frames.
        on_progress: called with 1 per step.

    Returns:
        (per-step table, summary dict).

    Raises:
        SchemaError: recorded joints that do not fit the model.
        OutputExistsError: a frame exists and not `force`.
    """
    cfg = cfg or RobotReplayConfig()
    cfg.validate()
    if every < 1:
        raise ConfigError("--every must be >= 1")
    t0 = time.perf_counter()
    arm_name = _arm_for(trial, cfg)
    n = trial.n_steps
    with Arm(arm_name, gravity=False) as arm:
        for g in range(trial.n_goals):
            add_marker(arm.client, trial.goals[g, :3].tolist())
        if frames_dir is not None:  # a visual-only floor under the workspace, for the frames
            floor_z = min(0.0, float(trial.x[:, 2].min()) if n else 0.0) - 0.05
            vis = arm.client.createVisualShape(pb.GEOM_BOX, halfExtents=[1.2, 1.2, 0.002],
                                               rgbaColor=[0.85, 0.85, 0.8, 1.0])
            arm.client.createMultiBody(0.0, -1, vis, [0.3, 0.0, floor_z])
        scene_bodies: list[int] = []
        if scene is not None:
            # scipy.spatial and perception (+0.7 s measured): only a replay with a scene needs them
            from sa_cli.sim.scenes import add_scene_objects

            scene_bodies = list(add_scene_objects(arm.client._client, dict(scene)).values())
        use_joints = trial.joints is not None and trial.joints.shape[1] > 0
        fingers = None
        if use_joints:
            q_all, fingers = _joint_columns(trial, arm)
        else:
            q_all = np.zeros((n, arm.dof))
        pos = np.zeros((n, 3))
        quat = np.zeros((n, 4))
        ik_err = np.full(n, np.nan)
        ik_rot = np.full(n, np.nan)
        reached = np.ones(n, bool)
        seed = None
        rot_tol = np.radians(cfg.ik_rotation_tolerance_deg)
        self_hits = np.zeros(n, int)
        scene_hits = np.zeros(n, int)
        self_pairs: list[str] = []
        frames: list[str] = []
        frame_path = Path(frames_dir) if frames_dir is not None else None
        if frame_path is not None:
            frame_path.mkdir(parents=True, exist_ok=True)
        for k in range(n):
            if use_joints:
                pos[k], quat[k] = arm.fk(q_all[k])
                if fingers is not None:
                    arm.set_gripper(float(np.mean(arm.finger_angles_to_opening(fingers[k]))))
            else:
                # Random restarts when tracking is lost cost the most: retry them every 10th step only.
                restarts = 20 if seed is None else (cfg.ik_restarts if k == 0 or reached[k - 1] or k % 10 == 0 else 0)
                res = arm.ik(trial.x[k], trial.q[k], seed, position_tolerance=min(1e-3, cfg.ik_tolerance_m),
                             rotation_tolerance=rot_tol, restarts=restarts)
                q_all[k] = res.q
                ik_err[k], ik_rot[k] = res.position_error, res.rotation_error
                reached[k] = res.position_error <= cfg.ik_tolerance_m and res.rotation_error <= rot_tol
                if reached[k] or seed is None:
                    seed = res.q
                pos[k], quat[k] = arm.tool_pose()
            if cfg.collisions:
                hits = arm.self_collisions()
                self_hits[k] = len(hits)
                for a, b in hits:
                    label = f"{arm.link_name(a)}/{arm.link_name(b)}"
                    if label not in self_pairs:
                        self_pairs.append(label)
                if scene_bodies:
                    scene_hits[k] = len(arm.scene_collisions(scene_bodies))
            if frame_path is not None and k % every == 0:
                target = pos[k] * 0.5 + np.array([0.0, 0.0, 0.15])
                rgb = arm.render(cfg.frame_width, cfg.frame_height, target=target, distance=1.3)
                out = frame_path / f"{safe_component(trial.trial_id)}_{k:05d}.png"
                check_writable(out, force)
                _write_png(out, rgb)
                frames.append(str(out))
            if on_progress is not None:
                on_progress(1)
        limits = arm.limit_violations(q_all, np.radians(cfg.limit_tolerance_deg))
        joint_names = arm.joint_names
    pos_err = np.linalg.norm(pos - trial.x, axis=1)
    rot_err = np.degrees(quat_angle(quat, trial.q))
    table: dict[str, Any] = {
        "trial_id": trial.trial_id, "step": np.arange(n), "t": trial.t,
        "x": trial.x[:, 0], "y": trial.x[:, 1], "z": trial.x[:, 2],
        "model_x": pos[:, 0], "model_y": pos[:, 1], "model_z": pos[:, 2],
        "source": "joints" if use_joints else "ik",
        "fk_error_m": pos_err if use_joints else np.nan,
        "ik_error_m": ik_err,
        "rotation_error_deg": rot_err,
        "reached": reached,
        "joint_limit": limits.any(axis=1),
        "self_collisions": self_hits,
        "scene_collisions": scene_hits,
    }
    for j, name in enumerate(joint_names):
        table[name] = q_all[:, j]
    steps = pd.DataFrame(table)
    unreachable = np.flatnonzero(~reached)
    summary: dict[str, Any] = {
        "trial_id": trial.trial_id, "source": trial.source, "arm": arm_name,
        "replayed_from": "joint_state" if use_joints else "ik",
        "n_steps": n, "duration_s": trial.duration,
    }
    if use_joints:
        summary.update(
            fk_error_median_m=float(np.median(pos_err)), fk_error_max_m=float(pos_err.max()),
            fk_rotation_error_median_deg=float(np.median(rot_err)), fk_rotation_error_max_deg=float(rot_err.max()),
        )
    else:
        ok = reached
        summary.update(
            ik_error_median_m=float(np.median(ik_err[ok])) if ok.any() else float("nan"),
            ik_error_max_m=float(ik_err[ok].max()) if ok.any() else float("nan"),
            ik_rotation_error_max_deg=float(np.degrees(ik_rot[ok].max())) if ok.any() else float("nan"),
            n_unreachable=int(unreachable.size),
            unreachable_steps=unreachable[:200].tolist(),
            unreachable_t=[float(trial.t[i]) for i in unreachable[:200]],
        )
    summary.update(
        n_joint_limit_steps=int(limits.any(axis=1).sum()),
        joints_beyond_limits=[joint_names[j] for j in np.flatnonzero(limits.any(axis=0))],
        n_self_collision_steps=int((self_hits > 0).sum()), self_collision_pairs=self_pairs,
        n_scene_collision_steps=int((scene_hits > 0).sum()),
        n_frames=len(frames), elapsed_s=time.perf_counter() - t0,
    )
    return steps, summary


def _write_png(path: Path, rgb: np.ndarray) -> None:
    from PIL import Image

    with atomic_path(path, force=True) as tmp:
        Image.fromarray(rgb).save(tmp, format="PNG")


def _aggregate(per_trial: list[dict[str, Any]], steps: pd.DataFrame) -> dict[str, Any]:
    out: dict[str, Any] = {"n_trials": len(per_trial)}
    fk = steps["fk_error_m"].to_numpy(float) if len(steps) else np.zeros(0)
    fk = fk[np.isfinite(fk)]
    if fk.size:
        out["fk_error_median_m"] = float(np.median(fk))
        out["fk_error_max_m"] = float(fk.max())
    ik = steps.loc[steps["source"] == "ik"] if len(steps) else steps
    if len(ik):
        ok = ik["reached"].to_numpy(bool)
        err = ik["ik_error_m"].to_numpy(float)
        out["ik_error_median_m"] = float(np.median(err[ok])) if ok.any() else float("nan")
        out["ik_error_max_m"] = float(err[ok].max()) if ok.any() else float("nan")
        out["n_unreachable"] = int((~ok).sum())
    for key in ("n_joint_limit_steps", "n_self_collision_steps", "n_scene_collision_steps", "n_frames"):
        out[key] = int(sum(s[key] for s in per_trial))
    out["elapsed_s"] = float(sum(s["elapsed_s"] for s in per_trial))
    out["trials"] = per_trial
    return out


def replay_log(
    path: str | Path,
    *,
    out_dir: str | Path | None = None,
    load: LoadOptions | None = None,
    frames_dir: str | Path | None = None,
    every: int = 1,
    cfg: RobotReplayConfig | None = None,
    scene_path: str | Path | None = None,
    force: bool = False,
    on_progress: Progress | None = None,
) -> dict[str, Any]:
    """Replay every trial of one recording on the arm model; write steps.csv, summary.json, manifest.json.

    Args:
        path: the recording.
        out_dir: output directory (nothing written when None).
        load: how the recording is read (`LoadOptions`: its topic map, `sa`, `kinova`, a TOML file or auto).
        frames_dir: PNG frames here (default `out_dir/frames` when `every` frames are wanted).
        every: frame interval in steps.
        cfg: replay options.
        scene_path: an object-scene JSON for scene collisions.
        force: overwrite outputs.
        on_progress: called with 1 per step.

    Returns:
        The summary (also written as summary.json).

    Raises:
        LogFormatError / SchemaError: unreadable recording; OutputExistsError: outputs exist.
    """
    # the recording readers (pandas, pyarrow, rosbags: +0.3 s measured), which `sa robot grasps` never needs
    from sa_cli.replay import LoadOptions, load_trials

    load = load or LoadOptions()
    cfg = cfg or RobotReplayConfig()
    cfg.validate()
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        check_writable(out / "summary.json", force)
        check_writable(out / "steps.csv", force)
    trials = load_trials(path, load)
    if not trials:
        raise SchemaError("no trials in the recording", path)
    scene = read_json(scene_path) if scene_path is not None else None
    tables, per_trial = [], []
    for trial in trials:
        steps, summary = replay_trial(trial, cfg, frames_dir=frames_dir, every=every, scene=scene, force=force,
                                      on_progress=on_progress)
        tables.append(steps)
        per_trial.append(summary)
    steps = pd.concat(tables, ignore_index=True)
    result = _aggregate(per_trial, steps)
    result["recording"] = str(path)
    if out is not None:
        write_table(steps, out / "steps.csv", force=force)
        write_json(out / "summary.json", result, force=force)
        write_manifest(out, [path], {"robot": asdict(cfg), "topic_map": _map_label(load), "every": every})
    return result


def _map_label(load: LoadOptions) -> str:
    """The topic map as run manifests record it (its name for a parsed `TopicMap`, else as given)."""
    from sa_cli.replay.topics import TopicMap

    return load.topic_map.name if isinstance(load.topic_map, TopicMap) else str(load.topic_map)


def replay_targets(paths: Sequence[str | Path], out_dir: str | Path,
                   frames_dir: str | Path | None = None) -> list[tuple[Path, Path | None]]:
    """Where `replay_logs` writes each recording: (output directory, frames directory or None).

    One recording writes into `out_dir` (frames into `frames_dir`) itself; several write into
    ``out_dir/<name>/`` (frames into ``frames_dir/<name>/``), ``<name>`` the recording's file name without
    its suffix as a safe path component (docs/outputs.md, "Names that become paths").

    Raises:
        ConfigError: two recordings of the same name (their outputs would share a folder).
    """
    out = Path(out_dir)
    frames = Path(frames_dir) if frames_dir is not None else None
    if len(paths) == 1:
        return [(out, frames)]
    names = [safe_component(Path(p).stem or Path(p).name) for p in paths]
    seen: dict[str, str] = {}
    for p, name in zip(paths, names, strict=True):
        if name in seen:
            raise ConfigError(f"{seen[name]} and {p} would both write {out / name}; replay them separately")
        seen[name] = str(p)
    return [(out / name, frames / name if frames is not None else None) for name in names]


def replay_logs(
    paths: Sequence[str | Path],
    *,
    out_dir: str | Path,
    load: LoadOptions | None = None,
    frames_dir: str | Path | None = None,
    every: int = 1,
    cfg: RobotReplayConfig | None = None,
    scene_path: str | Path | None = None,
    force: bool = False,
    on_progress: Progress | None = None,
    ex: ExecutorConfig | None = None,
) -> tuple[list[dict[str, Any]], list[tuple[str, str]]]:
    """`replay_log` of each recording (outputs laid out by `replay_targets`), continuing past bad ones.

    Each recording is one item of `sa_cli.parallel.map_ordered` on `ex` (default: this process; every
    worker connects its own headless PyBullet client), so the summaries, steps.csv and frames are the
    same however they ran, in the order of `paths`.

    Args:
        load: how the recordings are read (`LoadOptions`; default: its defaults, the map detected).
        on_progress: called with 1 per recording.

    Returns:
        (summaries of the recordings replayed, failures as (path, message)), both in the order of `paths`.

    Raises:
        ConfigError: bad options, or two recordings of one name.
        OutputExistsError: an output exists and not `force` (checked before anything runs).
    """
    from functools import partial

    cfg = cfg or RobotReplayConfig()
    cfg.validate()
    if every < 1:
        raise ConfigError("--every must be >= 1")
    targets = replay_targets(paths, out_dir, frames_dir)
    for out, _ in targets:
        check_writable(out / "summary.json", force)
        check_writable(out / "steps.csv", force)
    one = partial(_replay_one, load=load, every=every, cfg=cfg, scene_path=scene_path, force=force)
    items = [(str(p), str(out), None if fr is None else str(fr)) for p, (out, fr) in zip(paths, targets, strict=True)]
    records, failures = [], []
    for ok, value in map_ordered(one, items, ex, on_done=on_progress):
        if ok:
            records.append(value)
        else:
            failures.append(value)
    return records, failures


def _replay_one(item: tuple[str, str, str | None], *, load: LoadOptions | None, every: int, cfg: RobotReplayConfig,
                scene_path: str | Path | None, force: bool) -> tuple[bool, Any]:
    """One recording of `replay_logs`: (True, summary) or (False, (path, message))."""
    path, out, frames = item
    try:
        return True, replay_log(path, out_dir=out, load=load, frames_dir=frames, every=every, cfg=cfg,
                                scene_path=scene_path, force=force)
    except SaError as exc:
        return False, (path, exc.message if exc.path == path else str(exc))


def read_json(path: str | Path) -> Any:
    """Read a JSON file.

    Raises:
        SchemaError: missing or invalid JSON.
    """
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise SchemaError("file not found", path) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise SchemaError(f"invalid JSON: {exc}", path) from None


# -- grasps ----------------------------------------------------------------------------------------


def load_grasp_world(scene_path: str | Path, cfg: Any) -> tuple[Any, Mapping[str, Any]]:
    """The grasp world of a scene file: a `sa_cli.sim.scenes` object scene (has `bodies`), or a list
    of primitives ``{"objects": [{"object_id", "primitive", "dims", "position", ...}]}``.

    Raises:
        SchemaError: neither form.
    """
    scene = read_json(scene_path)
    if not isinstance(scene, dict):
        raise SchemaError("scene must be a JSON object", scene_path)
    try:
        if "bodies" in scene:
            return GraspWorld.from_scene(scene), scene
        objects = [SceneObject(
            object_id=str(o["object_id"]), primitive=str(o["primitive"]), dims=tuple(map(float, o["dims"])),
            position=_vec3(o["position"]),
            orientation=_quat(o.get("orientation", (0, 0, 0, 1))), mass=float(o.get("mass", 0.2)),
        ) for o in scene["objects"]]
    except SchemaError as exc:
        raise SchemaError(exc.message, scene_path) from None
    except (KeyError, TypeError, ValueError) as exc:
        raise SchemaError(f"scene objects need object_id, primitive, dims, position ({exc})", scene_path) from None
    return GraspWorld.from_objects(objects, cfg, scene.get("table_height")), scene


def _vec3(values: Any) -> tuple[float, float, float]:
    """Three numbers of a scene JSON (ValueError when there are not three)."""
    x, y, z = (float(v) for v in values)
    return x, y, z


def _quat(values: Any) -> tuple[float, float, float, float]:
    """A quaternion (x, y, z, w) of a scene JSON (ValueError when there are not four numbers)."""
    x, y, z, w = (float(v) for v in values)
    return x, y, z, w


def parse_grasps(data: Any, world: Any, path: str | Path | None = None, best_only: bool = False) -> list[Any]:
    """Grasps from a `sa perceive grasps` JSON (or hand-written): a list, or ``{"objects": [...]}`` whose
    entries carry `grasps` (each with `pose`, `approach`, `width_m`, `kind`).

    `frame` says where the poses live: `world` (default), `camera` (then `world_from_camera`, 4x4, moves
    them into the world — `sa perceive grasps` writes it for generated scenes) or `base` (the arm base of
    the grasp world). Grasps of a `sa perceive grasps` document (`format` sa-grasps/...), and grasps
    whose object is not named like a scene object, are attached to the scene object nearest to the
    grasp centre (perception numbers its clusters; it does not know the scene's names).

    Raises:
        SchemaError: malformed entries or no grasps.
    """
    world_from = np.eye(4)
    entries: list[tuple[Mapping[str, Any], str, str]] = []
    by_position = False
    if isinstance(data, dict) and isinstance(data.get("records"), list) and len(data["records"]) == 1:
        data = data["records"][0]
    if isinstance(data, dict):
        frame = str(data.get("frame", "world"))
        # Perception numbers its clusters; they are not the scene's object names.
        by_position = str(data.get("format", "")).startswith("sa-grasps")
        if frame == "camera":
            if "world_from_camera" not in data:
                raise SchemaError("camera-frame grasps need `world_from_camera` to be executed in a scene", path)
            world_from = np.asarray(data["world_from_camera"], float)
        elif frame == "base":
            from scipy.spatial.transform import Rotation

            world_from = np.eye(4)
            world_from[:3, :3] = Rotation.from_quat(quat_from_yaw(world.base_yaw)).as_matrix()
            world_from[:3, 3] = world.base_position
        elif frame != "world":
            raise SchemaError(f"unknown grasp frame {frame!r} (camera, base or world)", path)
        if world_from.shape != (4, 4):
            raise SchemaError("world_from_camera must be 4x4", path)
        items = data.get("objects", data.get("grasps", []))
    else:
        items = data
    if not isinstance(items, list):
        raise SchemaError("grasps JSON must be a list or have an `objects` list", path)
    for item in items:
        if not isinstance(item, dict):
            raise SchemaError("each grasp entry must be an object", path)
        if "grasps" in item:
            oid = str(item.get("object_id", item.get("name", item.get("id", item.get("label", "")))))
            prim = str(item.get("primitive", ""))
            gl = item["grasps"][:1] if best_only else item["grasps"]
            entries += [(g, oid, prim) for g in gl]
        else:
            entries.append((item, str(item.get("object_id", "")), str(item.get("primitive", ""))))
    if not entries:
        raise SchemaError("no grasps found", path)
    centres = _object_centres(world)
    out = []
    for raw, oid, prim in entries:
        try:
            g = Grasp.from_dict(raw, oid, prim)
        except SchemaError as exc:
            raise SchemaError(exc.message, path) from None
        if not np.allclose(world_from, np.eye(4)):
            pose = world_from @ g.pose
            g = Grasp(g.object_id, pose, world_from[:3, :3] @ g.approach, g.width_m, g.kind, g.primitive, g.score)
        if by_position or g.object_id not in world.primitives:
            if not centres:
                raise SchemaError(f"grasp names unknown object {g.object_id!r}", path)
            name = min(centres, key=lambda k: float(np.linalg.norm(centres[k] - g.pose[:3, 3])))
            g = Grasp(name, g.pose, g.approach, g.width_m, g.kind, g.primitive or world.primitives[name], g.score)
        out.append(g)
    return out


def _object_centres(world: Any) -> dict[str, np.ndarray]:
    client = connect()
    try:
        ids = world.build(client)
        return {name: np.array(client.getBasePositionAndOrientation(uid)[0]) for name, uid in ids.items()}
    finally:
        client.disconnect()


def run_grasps(
    grasps_path: str | Path,
    scene_path: str | Path,
    *,
    n_trials: int = 50,
    seed: int = 0,
    cfg: Any = None,
    out_dir: str | Path | None = None,
    offset_m: Sequence[float] | None = None,
    select: str = "all",
    force: bool = False,
    on_progress: Progress | None = None,
) -> dict[str, Any]:
    """Execute every grasp of a grasps JSON `n_trials` times in the scene; write the tables.

    Args:
        grasps_path: grasps JSON (`sa perceive grasps` output or hand-written).
        scene_path: the scene JSON.
        n_trials: seeded trials per grasp.
        seed: base seed.
        cfg: `GraspConfig`.
        out_dir: where to write grasp_trials.csv, grasp_summary.csv, summary.json, manifest.json.
        offset_m: move every grasp by this (m, world) first (the deliberately-bad-grasp check).
        select: `all` grasps, or the `first` grasp listed for each object (perception's preferred one).
        force: overwrite outputs.
        on_progress: called with 1 per trial.

    Returns:
        The summary: per object/primitive rows, overall success rate, timings.
    """
    cfg = cfg or GraspConfig()
    cfg.validate()
    if n_trials < 1:
        raise ConfigError("--trials must be >= 1")
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        check_writable(out, force)  # refuse before running; run_directory checks again before publishing
    world, _ = load_grasp_world(scene_path, cfg)
    if select not in ("all", "first"):
        raise ConfigError(f"--select must be all or first, got {select!r}")
    grasps = parse_grasps(read_json(grasps_path), world, grasps_path, best_only=select == "first")
    if offset_m is not None:
        grasps = [g.offset(offset_m) for g in grasps]
    t0 = time.perf_counter()
    results = run_grasp_trials(grasps, world, cfg, n_trials, seed=seed, on_progress=on_progress)
    elapsed = time.perf_counter() - t0
    rows = summarize_grasps(results)
    overall = next(r for r in rows if r["object_id"] == "all")
    summary = {
        "n_grasps": len(grasps), "n_trials": len(results), "trials_per_grasp": n_trials, "seed": seed,
        "select": select, "success_rate": overall["success_rate"], "n_success": overall["n_success"],
        "n_reachable": overall["n_reachable"],
        "success_rate_reachable": overall["n_success"] / overall["n_reachable"] if overall["n_reachable"] else None,
        "per_object": [r for r in rows if r["object_id"] != "all"],
        "per_kind": _per_kind(results),
        "failures": [{"object_id": r.object_id, "kind": r.kind, "trial": r.trial, "reason": r.reason}
                     for r in results if not r.success][:100],
        "hold_s": cfg.hold_s, "elapsed_s": elapsed,
    }
    if out is not None:
        with run_directory(out, force) as tmp:  # built beside `out`, renamed into place when complete
            write_table(pd.DataFrame([asdict(r) for r in results]), tmp / "grasp_trials.csv", force=True)
            write_table(pd.DataFrame(rows), tmp / "grasp_summary.csv", force=True)
            write_json(tmp / "summary.json", summary, force=True)
            write_manifest(tmp, [grasps_path, scene_path], {"grasp": asdict(cfg), "trials": n_trials}, seed)
    return summary


def _per_kind(results: Sequence[Any]) -> list[dict[str, Any]]:
    rows: dict[str, dict[str, Any]] = {}
    for r in results:
        row = rows.setdefault(r.kind or "?", {"kind": r.kind or "?", "n_trials": 0, "n_reachable": 0, "n_success": 0})
        row["n_trials"] += 1
        row["n_reachable"] += int(r.reachable)
        row["n_success"] += int(r.success)
    for row in rows.values():
        row["success_rate"] = row["n_success"] / row["n_trials"]
    return list(rows.values())


# -- counterfactual --------------------------------------------------------------------------------


def run_counterfactual_logs(
    paths: Sequence[str | Path],
    *,
    method: str = "rbii2",
    betas_path: str | Path | None = None,
    load: LoadOptions | None = None,
    stage: str | None = None,
    cfg: Any = None,
    out_dir: str | Path | None = None,
    force: bool = False,
    strict: bool = False,
) -> dict[str, Any]:
    """Counterfactual shared control over recordings (files or directories).

    Args:
        paths: recordings or directories of recordings.
        method: arbitration method.
        betas_path: `betas.csv` of `sa fit-beta` (per-subject β for rbii2).
        load: how the recordings are read (`LoadOptions`; default: its defaults, the map detected).
        stage: only trials of this stage (e.g. `teleop`), None = all.
        cfg: `CounterfactualConfig` (its `method` is replaced by `method`).
        out_dir: where to write counterfactual.csv, summary.json, manifest.json.
        force: overwrite outputs.
        strict: raise `PartialFailure` (after writing) when any recording could not be read.

    Returns:
        The summary, with `failures` (path, message) and per-trial rows under `trials`.

    Raises:
        SimulationError: no usable trial. PartialFailure: `strict` and some recordings failed.
    """
    from dataclasses import replace

    # the recording readers and pyarrow.parquet (+0.4 s measured), which `sa robot grasps` never needs
    from sa_cli.pipelines.replay import betas_for, read_betas
    from sa_cli.replay import LoadOptions, expand_paths, load_many

    load = load or LoadOptions()
    cfg = replace(cfg or CounterfactualConfig(), method=method)
    cfg.validate()
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        check_writable(out, force)  # refuse before reading; run_directory checks again before publishing
    files = expand_paths(list(paths))
    trials, failures = load_many(files, load)
    if stage is not None:
        trials = [t for t in trials if t.info.stage == stage]
    usable = [t for t in trials if t.n_steps >= 2 and (t.true_goal >= 0).any() and t.n_goals > 0]
    skipped = [t.trial_id for t in trials if t not in usable]
    if not usable:
        if failures and not trials:
            raise SaError(f"no recording could be read ({len(failures)} failed; first: {failures[0][1]})",
                          failures[0][0])
        raise SimulationError("no trial with goals, an intended goal and at least 2 steps", str(paths[0]))
    table = read_betas(betas_path) if betas_path is not None else None
    betas, warns = betas_for(usable, table, cfg.inference.rbii.beta)
    results = run_counterfactual(usable, cfg, betas=betas.tolist())
    summary: dict[str, Any] = dict(summarize_counterfactual(results))
    rows = [{k: v for k, v in asdict(r).items() if k not in ("x", "alpha")} | {
        "completion_change_s": r.completion_change_s} for r in results]
    summary.update(failures=[list(f) for f in failures], skipped_trials=skipped, warnings=warns)
    if out is not None:
        with run_directory(out, force) as tmp:  # built beside `out`, renamed into place when complete
            write_table(pd.DataFrame(rows), tmp / "counterfactual.csv", force=True)
            write_json(tmp / "summary.json", summary, force=True)
            write_manifest(tmp, files, {"counterfactual": to_jsonable(cfg), "topic_map": _map_label(load),
                                        "stage": stage})
    summary["trials"] = rows
    if strict and failures:
        raise PartialFailure.of(len(failures), len(files), "recording(s)", out)
    return summary
