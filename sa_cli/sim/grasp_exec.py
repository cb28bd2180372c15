"""Executing grasps on objects in PyBullet: approach, close, lift, hold (DESIGN §6, grasp robustness).

One trial of a grasp, like one of the dissertation's 50 real grasp-robustness trials (82% success):

1. a fresh headless world: the table plane, the object (pose, friction and mass perturbed with the
   trial's seed, as a real object never sits exactly where perception saw it), the arm at `home`;
2. the hand is placed `approach_distance_m` back along the grasp's approach axis, open to
   `width_m + clearance_m`, and driven (IK waypoints, position control, physics on) along the approach
   axis to the grasp pose (itself perturbed by the perception noise);
3. the pads close with `close_force_n`; the hand lifts `lift_m` straight up;
4. `hold_s` of simulated time pass with the arm holding still;
5. success = the object is still between the pads and at least `success_min_lift_m` above where it was.

Grasp frame: a 4x4 world pose whose origin is the point midway between the pads, whose **z axis is the
approach direction** (pointing from the hand into the object) and whose **y axis is the closing
direction** of the pads; `approach` repeats the z axis as a unit vector (when they disagree, `approach`
wins and the y axis is re-orthogonalised against it).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from sa_cli.algorithms.rotations import quat_from_matrix, quat_from_yaw, quat_multiply, quat_to_matrix
from sa_cli.errors import ConfigError, SchemaError, SimulationError
from sa_cli.parallel import Progress
from sa_cli.sim.arm import Arm, BulletClient, arm_spec, connect, p

PRIMITIVES = ("cylinder", "box", "sphere")


@dataclass(frozen=True)
class GraspConfig:
    """Options of grasp execution (TOML table `[grasp]`; every one is documented in docs/robot.md).

    Attributes:
        arm: arm model (`j2s7s300` three-pad hand, or `mico` two-finger).
        base_offset_m: arm base position relative to the object, in the world x/y plane (base on the table).
        approach_distance_m: pre-grasp stand-off along the approach axis.
        lift_m: lift height after closing.
        hold_s: simulated hold time.
        close_force_n: maximum force of each pad's motor.
        clearance_m: opening beyond `width_m` before closing.
        object_position_noise_m: std of the object's x/y placement per trial.
        object_yaw_noise_deg: std of the object's yaw per trial.
        grasp_position_noise_m: std of the grasp position error (perception) per trial.
        grasp_angle_noise_deg: std of the grasp orientation error per trial.
        friction_range: object lateral friction drawn uniformly in this range.
        mass_scale_range: object mass multiplied by a factor drawn uniformly in this range.
        success_min_lift_m: object must be this much higher than at the start after the hold.
        ik_tolerance_m: a grasp whose approach path (pre-grasp → grasp) IK misses by more is unreachable.
        lift_tolerance_m: ... or whose lift path IK misses by more (the lift only has to raise the object).
        time_step: physics step (s).
    """

    section: ClassVar[str] = "grasp"  # its table in a TOML config (sa_cli.config.build_config)

    arm: str = "j2s7s300"
    base_offset_m: tuple[float, float] = (-0.55, 0.0)
    approach_distance_m: float = 0.10
    lift_m: float = 0.10
    hold_s: float = 60.0
    close_force_n: float = 40.0
    clearance_m: float = 0.03
    object_position_noise_m: float = 0.004
    object_yaw_noise_deg: float = 5.0
    grasp_position_noise_m: float = 0.003
    grasp_angle_noise_deg: float = 2.0
    friction_range: tuple[float, float] = (0.5, 1.0)
    mass_scale_range: tuple[float, float] = (0.8, 1.2)
    success_min_lift_m: float = 0.05
    ik_tolerance_m: float = 0.005
    lift_tolerance_m: float = 0.02
    time_step: float = 1.0 / 240.0

    def validate(self) -> None:
        """Raises: ConfigError naming the first invalid option."""
        arm_spec(self.arm)
        positive = ("approach_distance_m", "lift_m", "close_force_n", "time_step", "ik_tolerance_m",
                    "lift_tolerance_m")
        for name in positive:
            if not getattr(self, name) > 0:
                raise ConfigError(f"grasp.{name} must be > 0, got {getattr(self, name)}")
        for name in ("hold_s", "clearance_m", "object_position_noise_m", "object_yaw_noise_deg",
                     "grasp_position_noise_m", "grasp_angle_noise_deg", "success_min_lift_m"):
            if getattr(self, name) < 0:
                raise ConfigError(f"grasp.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("friction_range", "mass_scale_range"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ConfigError(f"grasp.{name} must be 0 < low <= high, got {getattr(self, name)}")
        if self.success_min_lift_m > self.lift_m:
            raise ConfigError("grasp.success_min_lift_m must not exceed grasp.lift_m")


@dataclass(frozen=True)
class SceneObject:
    """A rigid primitive on the table (what the grasp is executed on).

    Attributes:
        object_id: name of the object (grasps refer to it).
        primitive: `cylinder` (radius, height), `box` (size x, y, z), `sphere` (radius).
        dims: the primitive's dimensions (m), as above.
        position: centre of the object (m, world).
        orientation: quaternion (x, y, z, w).
        mass: kg.
        rgba: colour.
    """

    object_id: str
    primitive: str
    dims: tuple[float, ...]
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    mass: float = 0.2
    rgba: tuple[float, float, float, float] = (0.2, 0.5, 0.9, 1.0)

    def __post_init__(self) -> None:
        need = {"cylinder": 2, "box": 3, "sphere": 1}
        if self.primitive not in need:
            raise SchemaError(f"object {self.object_id}: unknown primitive {self.primitive!r}")
        if len(self.dims) != need[self.primitive] or min(self.dims) <= 0:
            raise SchemaError(f"object {self.object_id}: {self.primitive} needs {need[self.primitive]} positive dims")


@dataclass(frozen=True)
class Grasp:
    """One grasp on one object (the `sa perceive grasps` JSON entry, or hand-made).

    Attributes:
        object_id: object the grasp is for.
        pose: (4, 4) world pose of the grasp frame (see the module docstring).
        approach: (3,) unit approach direction (hand → object).
        width_m: object width across the pads.
        kind: `top`, `side`, ... (reported, not interpreted).
        primitive: primitive of the object as perception saw it (reported).
        score: perception's score, if any.
    """

    object_id: str
    pose: np.ndarray
    approach: np.ndarray
    width_m: float
    kind: str = ""
    primitive: str = ""
    score: float = float("nan")
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, obj: Mapping[str, Any], object_id: str = "", primitive: str = "") -> Grasp:
        """Build from a JSON mapping (`pose` 4x4 list, `approach`, `width_m`, optional `kind`, `score`).

        Raises:
            SchemaError: missing or malformed fields.
        """
        try:
            pose = np.asarray(obj["pose"], float)
            width = float(obj["width_m"])
            approach = np.asarray(obj.get("approach", pose[:3, 2]), float)
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise SchemaError(f"grasp entry needs pose (4x4), approach, width_m: {exc}") from None
        if pose.shape != (4, 4) or approach.shape != (3,) or not np.all(np.isfinite(pose)):
            raise SchemaError("grasp pose must be 4x4 and approach a 3-vector")
        if not np.linalg.norm(approach) > 0 or not width > 0:
            raise SchemaError("grasp approach must be non-zero and width_m > 0")
        return cls(
            object_id=str(obj.get("object_id", object_id)), pose=pose, approach=approach / np.linalg.norm(approach),
            width_m=width, kind=str(obj.get("kind", "")), primitive=str(obj.get("primitive", primitive)),
            score=float(obj.get("score", float("nan"))),
        )

    def offset(self, delta: Sequence[float]) -> Grasp:
        """The same grasp moved by `delta` (m, world) — e.g. a deliberately bad grasp."""
        pose = self.pose.copy()
        pose[:3, 3] += np.asarray(delta, float)
        return Grasp(self.object_id, pose, self.approach, self.width_m, self.kind, self.primitive, self.score)


@dataclass(frozen=True)
class GraspTrialResult:
    """Outcome of one grasp trial."""

    object_id: str
    primitive: str
    kind: str
    grasp_index: int
    trial: int
    reachable: bool
    success: bool
    lift_m: float
    held_contacts: int
    reason: str


def grasp_frame(grasp: Grasp) -> np.ndarray:
    """Rotation (3, 3) of the hand for a grasp: z = approach, y = closing axis (re-orthogonalised)."""
    z = grasp.approach / np.linalg.norm(grasp.approach)
    y = grasp.pose[:3, 1] - np.dot(grasp.pose[:3, 1], z) * z
    if np.linalg.norm(y) < 1e-6:  # pose y parallel to approach: pick any perpendicular axis
        y = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)


def add_table(client: BulletClient, height: float = 0.0, friction: float = 0.8) -> int:
    """A static table-top plane at `height` (m)."""
    col = client.createCollisionShape(p.GEOM_PLANE)
    body = int(client.createMultiBody(0.0, col, -1, [0.0, 0.0, height]))
    client.changeDynamics(body, -1, lateralFriction=friction)
    return body


def add_object(client: BulletClient, obj: SceneObject) -> int:
    """Add a `SceneObject` as a dynamic rigid body; returns the body id."""
    if obj.primitive == "cylinder":
        kw: dict[str, Any] = {"radius": obj.dims[0], "height": obj.dims[1]}
        col = client.createCollisionShape(p.GEOM_CYLINDER, **kw)
        vis = client.createVisualShape(p.GEOM_CYLINDER, radius=obj.dims[0], length=obj.dims[1], rgbaColor=obj.rgba)
    elif obj.primitive == "box":
        half = [d / 2 for d in obj.dims]
        col = client.createCollisionShape(p.GEOM_BOX, halfExtents=half)
        vis = client.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=obj.rgba)
    else:
        col = client.createCollisionShape(p.GEOM_SPHERE, radius=obj.dims[0])
        vis = client.createVisualShape(p.GEOM_SPHERE, radius=obj.dims[0], rgbaColor=obj.rgba)
    return int(client.createMultiBody(obj.mass, col, vis, list(obj.position), list(obj.orientation)))


def _small_rotation(rng: np.random.Generator, std_rad: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rng.normal(0.0, std_rad, 3)).as_matrix()


def _drive(arm: Arm, q_from: np.ndarray, q_to: np.ndarray, steps: int, gripper_half: float | None,
           force: float) -> None:
    for k in range(1, steps + 1):
        arm.command(q_from + (q_to - q_from) * (k / steps), gripper_half, force)
        arm.step()


def _path_ik(arm: Arm, positions: np.ndarray, quat_tool: np.ndarray, seed: np.ndarray,
             tol: float) -> tuple[list[np.ndarray], float]:
    qs: list[np.ndarray] = []
    worst = 0.0
    q = seed
    for pos in positions:
        r = arm.ik(pos, quat_tool, q, position_tolerance=min(tol, 1e-3), restarts=30 if not qs else 6)
        q = r.q
        qs.append(q)
        worst = max(worst, r.position_error)
    return qs, worst


@dataclass(frozen=True)
class GraspWorld:
    """Everything static about the world a grasp runs in (rebuilt fresh for every trial).

    Attributes:
        build: adds the table and the objects to a client; returns object name → body id of the
            movable objects (static bodies need not be listed).
        table_height: z of the table top (m).
        base_position: arm base position (m, world).
        base_yaw: arm base yaw (rad): the base x axis points toward the objects.
        primitives: object name → primitive (reported per object).
    """

    build: Callable[[BulletClient], dict[str, int]]
    table_height: float
    base_position: tuple[float, float, float]
    base_yaw: float
    primitives: dict[str, str]

    @classmethod
    def from_objects(cls, objects: Sequence[SceneObject], cfg: GraspConfig,
                     table_height: float | None = None) -> GraspWorld:
        """A table plane with `SceneObject`s; the arm base `cfg.base_offset_m` from their centroid."""
        h = min(_object_bottom(o) for o in objects) if table_height is None else float(table_height)
        centre = np.mean([o.position for o in objects], axis=0)

        def build(client: BulletClient) -> dict[str, int]:
            add_table(client, h)
            return {o.object_id: add_object(client, o) for o in objects}

        base = (float(centre[0] + cfg.base_offset_m[0]), float(centre[1] + cfg.base_offset_m[1]), h)
        yaw = float(np.arctan2(-cfg.base_offset_m[1], -cfg.base_offset_m[0]))
        return cls(build, h, base, yaw, {o.object_id: o.primitive for o in objects})

    @classmethod
    def from_scene(cls, scene: Mapping[str, Any], base_margin_m: float = 0.05) -> GraspWorld:
        """A table-top object scene of `sa_cli.sim.scenes` (its ground-truth JSON).

        The arm is mounted at table height just off the table's −y edge (the side the scene's camera,
        i.e. the wheelchair, looks from), facing +y.

        Raises:
            SchemaError: not an object scene.
        """
        try:
            h = float(scene["table"]["height"])
            width = float(scene["table"]["size"][1])
            bodies = list(scene["bodies"])
            prims = {str(o["name"]): str(o.get("kind", o.get("primitive", ""))) for o in scene["objects"]}
        except (KeyError, TypeError, IndexError, ValueError) as exc:
            raise SchemaError(f"not a table-top object scene (missing {exc})") from None

        def build(client: BulletClient) -> dict[str, int]:
            # scenes pulls scipy.spatial and perception (+0.7 s measured); pipelines.robot imports this module
            # for `sa robot replay` / `counterfactual` too, which never build a scene
            from sa_cli.sim.scenes import add_scene_objects

            # The table top as a plane (the compound table's legs cannot touch the hand and make every
            # physics step several times slower); the objects as the scene describes them.
            add_table(client, h)
            ids = add_scene_objects(client._client, {"bodies": bodies}, roles=("object",))
            return {name: ids[name] for name in prims if name in ids}

        return cls(build, h, (0.0, -width / 2 - base_margin_m, h), float(np.pi / 2), prims)


def execute_grasp(
    grasp: Grasp,
    world: GraspWorld,
    cfg: GraspConfig,
    seed: int | np.random.SeedSequence,
    *,
    grasp_index: int = 0,
    trial: int = 0,
) -> GraspTrialResult:
    """Run one grasp trial in a fresh headless world (see the module docstring for the phases).

    Args:
        grasp: the grasp to execute (world frame).
        world: table, objects and arm placement.
        cfg: grasp options.
        seed: this trial's seed (object placement, friction, mass, perception error).
        grasp_index, trial: reported back.

    Returns:
        The trial's outcome.

    Raises:
        SimulationError: the grasp names an object that is not in the world.
    """
    if grasp.object_id not in world.primitives:
        raise SimulationError(f"grasp refers to unknown object {grasp.object_id!r}")
    primitive = world.primitives[grasp.object_id]
    rng = np.random.default_rng(seed)
    client = connect()
    try:
        client.setGravity(0, 0, -9.81)
        client.setTimeStep(cfg.time_step)
        bodies = world.build(client)
        if grasp.object_id not in bodies:
            raise SimulationError(f"object {grasp.object_id!r} was not built")
        for name in sorted(bodies):
            uid = bodies[name]
            pos, orn = client.getBasePositionAndOrientation(uid)
            dxy = rng.normal(0.0, cfg.object_position_noise_m, 2)
            yaw = np.radians(rng.normal(0.0, cfg.object_yaw_noise_deg))
            new_orn = quat_multiply(quat_from_yaw(yaw), np.asarray(orn, float))
            client.resetBasePositionAndOrientation(uid, [pos[0] + dxy[0], pos[1] + dxy[1], pos[2]], new_orn.tolist())
            mass = float(client.getDynamicsInfo(uid, -1)[0])
            friction = float(rng.uniform(*cfg.friction_range))
            scale = float(rng.uniform(*cfg.mass_scale_range))
            for link in range(-1, client.getNumJoints(uid)):
                link_mass = float(client.getDynamicsInfo(uid, link)[0]) if link >= 0 else mass
                client.changeDynamics(uid, link, lateralFriction=friction, mass=link_mass * scale,
                                      spinningFriction=0.002, rollingFriction=0.0005)
        body = bodies[grasp.object_id]
        arm = Arm(cfg.arm, client=client, base_position=world.base_position,
                  base_orientation=quat_from_yaw(world.base_yaw).tolist())
        # Perception error on the grasp.
        rot = _small_rotation(rng, np.radians(cfg.grasp_angle_noise_deg)) @ grasp_frame(grasp)
        centre = grasp.pose[:3, 3] + rng.normal(0.0, cfg.grasp_position_noise_m, 3)
        approach = rot[:, 2]
        quat_tool_w = arm.ee_to_tool(quat_from_matrix(rot))
        # Let the objects settle on the table.
        for _ in range(int(0.3 / cfg.time_step)):
            client.stepSimulation()
        z0 = float(client.getBasePositionAndOrientation(body)[0][2])

        def to_base(pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            return arm.world_to_base(pos, quat_tool_w)

        n_way = 10
        approach_path = [centre - approach * cfg.approach_distance_m * (1 - k / n_way) for k in range(n_way + 1)]
        lift_path = [centre + np.array([0.0, 0.0, cfg.lift_m * k / n_way]) for k in range(1, n_way + 1)]
        quat_b = to_base(centre)[1]
        seed_q = np.array(arm.spec.home)
        q_appr, err_a = _path_ik(arm, np.array([to_base(x)[0] for x in approach_path]), quat_b, seed_q,
                                 cfg.ik_tolerance_m)
        q_lift, err_l = _path_ik(arm, np.array([to_base(x)[0] for x in lift_path]), quat_b, q_appr[-1],
                                 cfg.ik_tolerance_m)
        if err_a > cfg.ik_tolerance_m or err_l > cfg.lift_tolerance_m:
            which = "approach" if err_a > cfg.ik_tolerance_m else "lift"
            return GraspTrialResult(grasp.object_id, primitive, grasp.kind, grasp_index, trial, False, False,
                                    0.0, 0, f"unreachable {which} (IK error {max(err_a, err_l) * 1000:.1f} mm)")
        half_open = min(arm.finger_max, (grasp.width_m + cfg.clearance_m) / 2)
        arm.set_joints(q_appr[0])
        arm.set_gripper(2 * half_open)
        arm.command(q_appr[0], half_open, cfg.close_force_n)
        steps_way = max(1, int(0.06 / cfg.time_step))
        for a, b in zip(q_appr[:-1], q_appr[1:], strict=True):
            _drive(arm, a, b, steps_way, half_open, cfg.close_force_n)
        _drive(arm, q_appr[-1], q_appr[-1], int(0.2 / cfg.time_step), half_open, cfg.close_force_n)
        _drive(arm, q_appr[-1], q_appr[-1], int(0.8 / cfg.time_step), 0.0, cfg.close_force_n)
        prev = q_appr[-1]
        for q in q_lift:
            _drive(arm, prev, q, steps_way * 2, 0.0, cfg.close_force_n)
            prev = q
        arm.command(prev, 0.0, cfg.close_force_n)  # motor targets persist through the hold
        # Once lifted, the other objects cannot affect the hold: drop them to keep 60 s of physics cheap.
        for name, uid in bodies.items():
            if name != grasp.object_id:
                client.removeBody(uid)
        for _ in range(int(round(cfg.hold_s / cfg.time_step))):
            client.stepSimulation()
        z1 = float(client.getBasePositionAndOrientation(body)[0][2])
        contacts = {int(c[3]) for c in client.getContactPoints(arm.body, body)} & {int(j) for j in arm.finger_indices}
        lift = z1 - z0
        success = bool(lift >= cfg.success_min_lift_m and len(contacts) >= 2)
        reason = "held" if success else ("dropped" if contacts else "not held")
        return GraspTrialResult(grasp.object_id, primitive, grasp.kind, grasp_index, trial, True, success,
                                lift, len(contacts), reason)
    finally:
        client.disconnect()


def _object_bottom(obj: SceneObject) -> float:
    if obj.primitive == "box":
        return obj.position[2] - obj.dims[2] / 2
    if obj.primitive == "sphere":
        return obj.position[2] - obj.dims[0]
    return obj.position[2] - obj.dims[1] / 2


def run_grasp_trials(
    grasps: Sequence[Grasp],
    world: GraspWorld,
    cfg: GraspConfig,
    n_trials: int,
    seed: int = 0,
    on_progress: Progress | None = None,
) -> list[GraspTrialResult]:
    """Run `n_trials` seeded trials of every grasp (trial seeds spawned from `seed`).

    Returns:
        One result per (grasp, trial), grasp-major.
    """
    cfg.validate()
    children = np.random.SeedSequence(seed).spawn(len(grasps))
    out = []
    for gi, (grasp, child) in enumerate(zip(grasps, children, strict=True)):
        for t, s in enumerate(child.spawn(n_trials)):
            out.append(execute_grasp(grasp, world, cfg, s, grasp_index=gi, trial=t))
            if on_progress is not None:
                on_progress(1)
    return out


def top_grasp(obj: SceneObject, yaw: float = 0.0) -> Grasp:
    """A hand-computed top-down grasp of a primitive: centre at the top third, pads across `yaw`.

    For a cylinder the width is its diameter; for a box the side across the pads (`yaw` 0 → y size);
    for a sphere the diameter (grasped at the equator).
    """
    c = np.asarray(obj.position, float)
    if obj.primitive == "cylinder":
        width, top = 2 * obj.dims[0], c[2] + obj.dims[1] / 2
        z = max(c[2], top - 0.025)
    elif obj.primitive == "box":
        width, top = obj.dims[1] if abs(np.sin(yaw)) < 0.5 else obj.dims[0], c[2] + obj.dims[2] / 2
        z = max(c[2], top - 0.025)
    else:
        width, z = 2 * obj.dims[0], c[2]
    approach = np.array([0.0, 0.0, -1.0])
    y = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    x = np.cross(y, approach)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, y, approach], axis=1)
    pose[:3, 3] = [c[0], c[1], z]
    return Grasp(obj.object_id, pose, approach, float(width), "top", obj.primitive)


def side_grasp(obj: SceneObject, direction: Sequence[float] = (1.0, 0.0)) -> Grasp:
    """A hand-computed horizontal side grasp at the object's centre, approaching along `direction` (x, y)."""
    c = np.asarray(obj.position, float)
    a = np.array([direction[0], direction[1], 0.0], float)
    a /= np.linalg.norm(a)
    y = np.cross([0.0, 0.0, 1.0], a)
    x = np.cross(y, a)
    if obj.primitive == "cylinder":
        width = 2 * obj.dims[0]
    elif obj.primitive == "box":
        width = obj.dims[1] if abs(a[0]) >= abs(a[1]) else obj.dims[0]
    else:
        width = 2 * obj.dims[0]
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, y, a], axis=1)
    pose[:3, 3] = c
    return Grasp(obj.object_id, pose, a, float(width), "side", obj.primitive)


def summarize_grasps(results: Sequence[GraspTrialResult]) -> list[dict[str, Any]]:
    """Success rate per object and primitive (and overall): rows of object_id, primitive, n, reachable,
    successes, success_rate (over all trials)."""
    rows: dict[tuple[str, str], dict[str, Any]] = {}
    for r in results:
        for key in ((r.object_id, r.primitive), ("all", "all")):
            row = rows.setdefault(key, {"object_id": key[0], "primitive": key[1], "n_trials": 0,
                                        "n_reachable": 0, "n_success": 0})
            row["n_trials"] += 1
            row["n_reachable"] += int(r.reachable)
            row["n_success"] += int(r.success)
    for row in rows.values():
        row["success_rate"] = row["n_success"] / row["n_trials"] if row["n_trials"] else float("nan")
    return list(rows.values())


def scene_truth_grasps(scene: Mapping[str, Any]) -> list[Grasp]:
    """Hand-computed top grasps of every object of a `sa_cli.sim.scenes` object scene, from its ground truth.

    Boxes are grasped across their shorter horizontal side, upright cylinders (also hollow ones and
    mugs, handle along the pads) and spheres across their diameter, lateral cylinders across the
    radius (pads perpendicular to the axis). The grasp centre is 2.5 cm below the top (the pads'
    half height), or at the centre for spheres and lateral cylinders.
    """
    out = []
    for obj in scene["objects"]:
        pos = np.asarray(obj["position"], float)
        r_obj = quat_to_matrix(obj["orientation"])
        dims = obj["dimensions"]
        yaw = float(obj.get("yaw", 0.0))
        kind = str(obj.get("kind", obj["primitive"]))
        if obj["primitive"] == "box":
            size = np.asarray(dims["size"], float)
            across = 1 if size[1] <= size[0] else 0  # close along the shorter horizontal side
            y_axis = r_obj[:, across]
            width = float(size[across])
            z = pos[2] + size[2] / 2 - min(0.025, size[2] / 2)
        elif obj["primitive"] == "sphere":
            width, z = 2 * float(dims["radius"]), pos[2]
            y_axis = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
        elif obj.get("orientation_class", obj.get("orientation")) == "lateral" or kind == "cylinder_lateral":
            axis = r_obj[:, 2]
            y_axis = np.cross([0.0, 0.0, 1.0], axis)
            width, z = 2 * float(dims["radius"]), pos[2]
        else:
            h = float(dims["height"])
            width = 2 * float(dims["radius"])
            z = pos[2] + h / 2 - min(0.025, h / 2)
            y_axis = r_obj[:, 0] if obj.get("handle") else np.array([-np.sin(yaw), np.cos(yaw), 0.0])
            if obj.get("handle"):
                # across the body, handle pointing along the pads' normal would collide: close across y
                y_axis = r_obj[:, 1]
        y_axis = y_axis / np.linalg.norm(y_axis)
        approach = np.array([0.0, 0.0, -1.0])
        pose = np.eye(4)
        pose[:3, :3] = np.stack([np.cross(y_axis, approach), y_axis, approach], axis=1)
        pose[:3, 3] = [pos[0], pos[1], z]
        out.append(Grasp(str(obj["name"]), pose, approach, width, "top", str(obj["primitive"])))
    return out
