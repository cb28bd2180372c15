"""Ground-truth PyBullet scenes for perception (DESIGN §6): docking scenes and table-top object scenes.

A scene is a plain JSON-able description (`bodies`: each a list of box / cylinder / sphere parts in
the body frame) so that the same scene can be rebuilt in any PyBullet client: `add_bodies` /
`add_scene_objects` (used by the grasp-execution helper) and the renderer use the same builder.

Docking scenes (`make_docking_scene`): rectangular tables, desks (drawer pedestal, modesty panel),
workbenches (lower shelf), round tables (pedestal) — all with tops above 28 in — and restaurant
settings (plates and glasses anchoring the places), with chairs pushed in or pulled out and boxes
on the floor; views at 0°, +45° and −45° around the table from a camera 1.30 m above the ground.
Each true candidate location (the same sampling rule as the detector, on the true geometry) is
marked safe when the ADA box intersects no solid part.

Object scenes (`make_object_scene`): a table with boxes, upright and lateral cylinders, hollow
cylinders, mugs with handles and spheres a few centimetres apart, viewed like a Kinect on the
wheelchair; labels follow the mOSD convention (1: table, 10·k: object k, 0: floor).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from sa_cli.algorithms.perception.docking import (
    DockingConfig,
    box_footprint,
    circle_candidates,
    edge_candidates,
    nearest_boundary_point,
)
from sa_cli.algorithms.perception.geometry2d import convex_hull_2d
from sa_cli.algorithms.rotations import quat_from_yaw, quat_multiply, quat_to_matrix
from sa_cli.errors import SimulationError
from sa_cli.outputs import to_jsonable
from sa_cli.sim.arm import p  # pybullet, imported with its C-level stdout banner silenced
from sa_cli.sim.camera import CameraSpec, level_pose, look_at_pose, render

INCH = 0.0254
VIEWS = (0, 45, -45)
CONFIGURATIONS = ("rect_table", "desk", "workbench", "round_table", "restaurant")
PRIMITIVES = ("box", "cylinder_upright", "cylinder_lateral", "hollow_cylinder", "mug", "sphere")

# label codes of docking scenes
LABEL_FLOOR, LABEL_TABLE, LABEL_CHAIR, LABEL_OBSTACLE, LABEL_SETTING = 0, 1, 2, 3, 4


def _q_yaw(yaw: float) -> list[float]:
    """`quat_from_yaw` as a JSON-able list (scene descriptions are plain JSON)."""
    return quat_from_yaw(yaw).tolist()


def _box(half: Sequence[float] | NDArray[np.float64], pos: Sequence[float] = (0, 0, 0),
         quat: Sequence[float] = (0, 0, 0, 1)) -> dict:
    return {"shape": "box", "half_extents": [float(v) for v in half], "position": [float(v) for v in pos],
            "orientation": [float(v) for v in quat]}


def _cyl(radius: float, length: float, pos: Sequence[float] = (0, 0, 0), quat: Sequence[float] = (0, 0, 0, 1)) -> dict:
    return {"shape": "cylinder", "radius": float(radius), "length": float(length),
            "position": [float(v) for v in pos], "orientation": [float(v) for v in quat]}


def _sph(radius: float, pos: Sequence[float] = (0, 0, 0)) -> dict:
    return {"shape": "sphere", "radius": float(radius), "position": [float(v) for v in pos],
            "orientation": [0.0, 0.0, 0.0, 1.0]}


def _body(name: str, role: str, label: int, parts: list[dict], pos: Sequence[float], yaw: float = 0.0,
          color: Sequence[float] = (0.6, 0.6, 0.6, 1.0), mass: float = 0.0,
          quat: Sequence[float] | None = None) -> dict:
    return {"name": name, "role": role, "label": int(label), "position": [float(v) for v in pos],
            "orientation": list(quat) if quat is not None else _q_yaw(yaw), "mass": float(mass),
            "color": [float(c) for c in color], "parts": parts}


# --------------------------------------------------------------------------------------------
# building in PyBullet


def add_bodies(client: int, bodies: Sequence[dict], roles: Sequence[str] | None = None) -> dict[str, int]:
    """Create the described bodies in a PyBullet client.

    Args:
        client: physics client id.
        bodies: body descriptions (see the module docstring).
        roles: only bodies with these roles (None: all).

    Returns:
        Body name → PyBullet unique id.

    Raises:
        SimulationError: an unknown part shape.
    """
    ids: dict[str, int] = {}
    for b in bodies:
        if roles is not None and b["role"] not in roles:
            continue
        kinds, coll_kw, vis_kw = [], [], []
        for part in b["parts"]:
            shape = part["shape"]
            if shape == "box":
                kinds.append(p.GEOM_BOX)
                coll_kw.append({"halfExtents": part["half_extents"]})
            elif shape == "cylinder":
                kinds.append(p.GEOM_CYLINDER)
                coll_kw.append({"radius": part["radius"], "height": part["length"]})
            elif shape == "sphere":
                kinds.append(p.GEOM_SPHERE)
                coll_kw.append({"radius": part["radius"]})
            else:
                raise SimulationError(f"unknown part shape {shape!r} in body {b['name']!r}")
            vis_kw.append(coll_kw[-1])
        positions = [part["position"] for part in b["parts"]]
        orients = [part["orientation"] for part in b["parts"]]
        col_ids, vis_ids = [], []
        for kind, kw, pos, orn in zip(kinds, coll_kw, positions, orients, strict=True):
            ckw = dict(kw)
            vkw = dict(kw)
            if kind == p.GEOM_CYLINDER:
                vkw = {"radius": kw["radius"], "length": kw["height"]}
            col_ids.append(p.createCollisionShape(kind, collisionFramePosition=pos, collisionFrameOrientation=orn,
                                                  physicsClientId=client, **ckw))
            vis_ids.append(p.createVisualShape(kind, visualFramePosition=pos, visualFrameOrientation=orn,
                                               rgbaColor=b["color"], physicsClientId=client, **vkw))
        if len(col_ids) == 1:
            col, vis = col_ids[0], vis_ids[0]
            uid = p.createMultiBody(b["mass"], col, vis, basePosition=b["position"], baseOrientation=b["orientation"],
                                    physicsClientId=client)
        else:
            # a compound: base carries the first part, the others are fixed links
            n = len(col_ids) - 1
            uid = p.createMultiBody(
                baseMass=b["mass"] / (n + 1) if b["mass"] else 0.0,
                baseCollisionShapeIndex=col_ids[0], baseVisualShapeIndex=vis_ids[0],
                basePosition=b["position"], baseOrientation=b["orientation"],
                linkMasses=[b["mass"] / (n + 1) if b["mass"] else 0.0] * n,
                linkCollisionShapeIndices=col_ids[1:], linkVisualShapeIndices=vis_ids[1:],
                linkPositions=[[0, 0, 0]] * n, linkOrientations=[[0, 0, 0, 1]] * n,
                linkInertialFramePositions=[[0, 0, 0]] * n, linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
                linkParentIndices=[0] * n, linkJointTypes=[p.JOINT_FIXED] * n, linkJointAxis=[[0, 0, 1]] * n,
                physicsClientId=client,
            )
        ids[b["name"]] = uid
    return ids


def add_scene_objects(client: int, scene: dict, roles: Sequence[str] = ("table", "object", "floor")) -> dict[str, int]:
    """Rebuild a scene's bodies (by default the floor, the table and the objects) in `client`.

    This is the entry point for grasp execution: the ground-truth JSON of an object scene holds
    everything needed (`scene["bodies"]`); objects keep their masses, the table and floor are static.

    Args:
        client: PyBullet physics client id.
        scene: a scene description (the ground-truth JSON of `make_object_scene` / `make_docking_scene`).
        roles: which roles to add.

    Returns:
        Body name → unique id.
    """
    return add_bodies(client, scene["bodies"], roles)


# --------------------------------------------------------------------------------------------
# geometry of parts (for the analytic ground truth)


def part_geometry(body: dict, part: dict) -> tuple[np.ndarray, float, float]:
    """World footprint (convex polygon, CCW) and z-range of one part."""
    rb, pb = quat_to_matrix(body["orientation"]), np.asarray(body["position"])
    rp, pp = quat_to_matrix(part["orientation"]), np.asarray(part["position"])
    r = rb @ rp
    c = rb @ pp + pb
    if part["shape"] == "box":
        h = np.asarray(part["half_extents"])
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        pts = c + (signs * h) @ r.T
    elif part["shape"] == "cylinder":
        ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        ring = np.stack([part["radius"] * np.cos(ang), part["radius"] * np.sin(ang), np.zeros_like(ang)], 1)
        ends = np.concatenate([ring + [0, 0, -part["length"] / 2], ring + [0, 0, part["length"] / 2]])
        pts = c + ends @ r.T
    else:
        ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
        rad = part["radius"]
        pts = c + np.concatenate([np.stack([rad * np.cos(ang), rad * np.sin(ang), np.zeros_like(ang)], 1),
                                  [[0, 0, -rad], [0, 0, rad]]])
    return convex_hull_2d(pts[:, :2]), float(pts[:, 2].min()), float(pts[:, 2].max())


def _convex_intersect(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test of two convex polygons."""
    for poly in (a, b):
        for i in range(len(poly)):
            e = poly[(i + 1) % len(poly)] - poly[i]
            axis = np.array([-e[1], e[0]])
            if not np.any(axis):
                continue
            pa, pb = a @ axis, b @ axis
            if pa.max() < pb.min() or pb.max() < pa.min():
                return False
    return True


# --------------------------------------------------------------------------------------------
# docking scenes


def _table_parts(kind: str, rng: np.random.Generator) -> tuple[list[dict], dict]:
    """Parts of a table-like structure in its own frame (origin on the floor under its centre)."""
    top_t = 0.03
    if kind == "round_table":
        radius = float(rng.uniform(0.55, 0.75))
        height = float(rng.uniform(28.6, 31.0) * INCH)
        parts = [_cyl(radius, top_t, (0, 0, height - top_t / 2)),
                 _cyl(0.05, height - top_t, (0, 0, (height - top_t) / 2)),
                 _cyl(0.28, 0.03, (0, 0, 0.015))]
        return parts, {"shape": "circular", "radius": radius, "height": height}
    if kind == "desk":
        length, width = float(rng.uniform(1.5, 1.8)), float(rng.uniform(0.65, 0.8))
        height = float(rng.uniform(28.6, 30.5) * INCH)
    elif kind == "workbench":
        length, width = float(rng.uniform(1.5, 2.0)), float(rng.uniform(0.7, 0.9))
        height = float(rng.uniform(32.0, 36.0) * INCH)
    else:
        length, width = float(rng.uniform(1.2, 1.8)), float(rng.uniform(0.8, 1.0))
        height = float(rng.uniform(28.6, 31.0) * INCH)
    parts = [_box((length / 2, width / 2, top_t / 2), (0, 0, height - top_t / 2))]
    leg = 0.025
    lh = (height - top_t) / 2
    inset = 0.04
    if kind == "desk":
        ped_w = 0.38
        side = float(rng.choice([-1, 1]))
        parts.append(_box((ped_w / 2, width / 2 - 0.01, lh), (side * (length / 2 - ped_w / 2), 0, lh)))
        parts.append(_box((leg, leg, lh), (-side * (length / 2 - inset), width / 2 - inset, lh)))
        parts.append(_box((leg, leg, lh), (-side * (length / 2 - inset), -width / 2 + inset, lh)))
        # modesty panel under the back edge (+y side), from 0.25 m up to the top
        ph = (height - top_t - 0.25) / 2
        parts.append(_box((length / 2 - 0.05, 0.01, ph), (0, width / 2 - 0.03, 0.25 + ph)))
    else:
        for sx in (-1, 1):
            for sy in (-1, 1):
                parts.append(_box((leg, leg, lh), (sx * (length / 2 - inset), sy * (width / 2 - inset), lh)))
        if kind == "workbench":
            shelf_z = float(rng.uniform(0.15, 0.25))
            parts.append(_box((length / 2 - inset, width / 2 - inset, 0.015), (0, 0, shelf_z)))
    return parts, {"shape": "rectangular", "length": length, "width": width, "height": height}


def _chair(name: str, pos: Sequence[float], yaw: float) -> dict:
    seat_h, half = 0.45, 0.22
    parts = [_box((half, half, 0.02), (0, 0, seat_h))]
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(_box((0.015, 0.015, seat_h / 2), (sx * (half - 0.02), sy * (half - 0.02), seat_h / 2)))
    # backrest on the chair's −x side (the chair faces +x)
    parts.append(_box((0.015, half, 0.2), (-half + 0.015, 0, seat_h + 0.22)))
    return _body(name, "chair", LABEL_CHAIR, parts, pos, yaw, color=(0.45, 0.3, 0.2, 1.0))


def true_structure(scene: dict) -> dict:
    """World geometry of the scene's surface: shape, height, corners (CCW) or centre + radius."""
    s = scene["structure"]
    centre, yaw = np.asarray(s["center"]), float(s["yaw"])
    out = {"shape": s["shape"], "height": s["height"], "center": centre}
    if s["shape"] == "circular":
        out.update(radius=s["radius"], corners=None)
    else:
        c, sn = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -sn], [sn, c]])
        hl, hw = s["length"] / 2, s["width"] / 2
        local = np.array([[-hl, -hw], [hl, -hw], [hl, hw], [-hl, hw]])
        out.update(radius=None, corners=centre + local @ rot.T)
    return out


def true_candidates(scene: dict, camera_xy: np.ndarray, cfg: DockingConfig) -> list[dict]:
    """The true candidate locations (world) by the detector's own sampling rules, with their safety.

    Args:
        scene: the docking scene description.
        camera_xy: (2,) camera position on the floor (circle candidates start toward it).
        cfg: docking parameters (box size, step, clearance, floor margin).

    Returns:
        One dict per candidate: ground (2,), inward (2,), edge, anchored, safe, blocked_by.
    """
    geo = true_structure(scene)
    cands: list[tuple[np.ndarray, np.ndarray, int, bool]] = []
    settings = [b for b in scene["bodies"] if b["role"] == "setting" and b["name"].startswith("plate")]
    if settings:
        for b in settings:
            q, e = nearest_boundary_point(np.asarray(b["position"][:2]), geo["corners"], geo["center"],
                                          geo["radius"], cfg)
            inward = geo["center"] - q if e < 0 else _inward_world(geo["corners"], e)
            cands.append((q, inward, e, True))
    elif geo["shape"] == "circular":
        for q in circle_candidates(geo["center"], geo["radius"], camera_xy, cfg):
            cands.append((q, geo["center"] - q, -1, False))
    else:
        corners = geo["corners"]
        for e in range(4):
            for q in edge_candidates(corners[e], corners[(e + 1) % 4], cfg):
                cands.append((q, _inward_world(corners, e), e, False))
    solids = []
    for b in scene["bodies"]:
        if b["role"] in ("floor", "setting"):
            continue
        for k, part in enumerate(b["parts"]):
            if b["role"] == "table" and k == 0:
                continue  # the top itself is above the box
            foot, z0, z1 = part_geometry(b, part)
            if z1 < cfg.floor_margin or z0 > cfg.box_height:
                continue
            solids.append((b["name"], foot))
    out = []
    for q, inward, e, anchored in cands:
        inward = inward / np.linalg.norm(inward)
        foot = box_footprint(q, inward, cfg)
        blocked = sorted({name for name, f in solids if _convex_intersect(foot, f)})
        out.append({"ground_world": q.tolist(), "inward_world": inward.tolist(), "edge": int(e),
                    "anchored": anchored, "safe": not blocked, "blocked_by": blocked})
    return out


def _inward_world(corners: np.ndarray, e: int) -> np.ndarray:
    a, b = corners[e], corners[(e + 1) % 4]
    d = (b - a) / np.linalg.norm(b - a)
    n = np.array([-d[1], d[0]])
    return n if (corners.mean(axis=0) - a) @ n > 0 else -n


def make_docking_scene(index: int, seed: int, configuration: str | None = None) -> dict:
    """Describe one docking scene (no rendering).

    Args:
        index: scene number (the configuration cycles through `CONFIGURATIONS` when not given).
        seed: base seed; the scene's generator is seeded with (seed, index).
        configuration: force one of `CONFIGURATIONS`.

    Returns:
        The scene description (JSON-able apart from numpy scalars).

    Raises:
        SimulationError: unknown configuration.
    """
    config = configuration or CONFIGURATIONS[index % len(CONFIGURATIONS)]
    if config not in CONFIGURATIONS:
        raise SimulationError(f"unknown docking configuration {config!r}")
    rng = np.random.default_rng(np.random.SeedSequence([seed, index, 1]))
    kind = config
    if config == "restaurant":
        kind = "round_table" if rng.random() < 0.5 else "rect_table"
    parts, geo = _table_parts(kind, rng)
    yaw = float(rng.uniform(-0.3, 0.3))
    table = _body("table", "table", LABEL_TABLE, parts, (0, 0, 0), yaw, color=(0.75, 0.6, 0.4, 1.0))
    floor = _body("floor", "floor", LABEL_FLOOR, [_box((6, 6, 0.01), (0, 0, -0.01))], (0, 0, 0), 0.0,
                  color=(0.8, 0.8, 0.8, 1.0))
    bodies = [floor, table]
    structure = {"kind": kind, "center": [0.0, 0.0], "yaw": yaw, **geo}
    scene = {"kind": "docking", "index": index, "seed": seed, "configuration": config, "structure": structure,
             "bodies": bodies}
    cfg = DockingConfig()
    geo_w = true_structure(scene)
    # place settings (restaurant): plates + glasses near the boundary
    if config == "restaurant":
        n_set = int(rng.integers(2, 5))
        if geo_w["shape"] == "circular":
            base = rng.uniform(0, 2 * np.pi)
            angles = base + 2 * np.pi * np.arange(n_set) / n_set
            spots = [(geo_w["radius"] - 0.17) * np.array([math.cos(a), math.sin(a)]) for a in angles]
            inwards = [-np.array([math.cos(a), math.sin(a)]) for a in angles]
        else:
            corners = geo_w["corners"]
            edges = [0, 2, 0, 2][:n_set]
            spots, inwards = [], []
            for j, e in enumerate(edges):
                twice = edges.count(e) > 1
                t = (0.3 if j < 2 else 0.7) if twice else 0.5
                t = float(t + rng.uniform(-0.04, 0.04))
                a, b = corners[e], corners[(e + 1) % 4]
                n = _inward_world(corners, e)
                spots.append(a + t * (b - a) + 0.17 * n)
                inwards.append(n)
        h = geo_w["height"]
        for k, (s, n) in enumerate(zip(spots, inwards, strict=True)):
            bodies.append(_body(f"plate{k}", "setting", LABEL_SETTING, [_cyl(0.11, 0.03)], (s[0], s[1], h + 0.015),
                                color=(0.95, 0.95, 0.95, 1.0)))
            g = s + 0.12 * np.array([-n[1], n[0]]) + 0.08 * n
            bodies.append(_body(f"glass{k}", "setting", LABEL_SETTING, [_cyl(0.035, 0.12)], (g[0], g[1], h + 0.06),
                                color=(0.7, 0.8, 0.9, 1.0)))
    # chairs and floor obstacles at some candidates
    scene["bodies"] = bodies
    cands = true_candidates(scene, np.array([0.0, -3.0]), cfg)
    n_chairs = int(rng.integers(0, 2)) if config in ("workbench", "desk") else int(rng.integers(0, 4))
    n_boxes = int(rng.integers(0, 2))
    order = rng.permutation(len(cands))
    used: list[np.ndarray] = []
    placed_chairs = placed_boxes = 0
    for k in order:
        if placed_chairs >= n_chairs and placed_boxes >= n_boxes:
            break
        c = cands[int(k)]
        q, n = np.asarray(c["ground_world"]), np.asarray(c["inward_world"])
        if any(np.linalg.norm(q - u) < 0.6 for u in used):
            continue
        chair_yaw = math.atan2(n[1], n[0])
        if placed_chairs < n_chairs:
            placed_chairs += 1
            if rng.random() < 0.6:  # pushed in: seat under the surface, blocks the knee space
                pos = q - n * float(rng.uniform(-0.15, 0.1))
            else:  # pulled out in front: leaves the knee space free
                pos = q - n * float(rng.uniform(0.6, 0.8))
            bodies.append(_chair(f"chair{k}", (pos[0], pos[1], 0.0), chair_yaw))
        else:
            placed_boxes += 1
            size = rng.uniform([0.2, 0.2, 0.15], [0.4, 0.4, 0.45])
            pos = q + n * float(rng.uniform(0.1, 0.3))
            bodies.append(_body(f"box{k}", "obstacle", LABEL_OBSTACLE, [_box(size / 2, (0, 0, size[2] / 2))],
                                (pos[0], pos[1], 0.0), float(rng.uniform(0, np.pi)), color=(0.3, 0.5, 0.3, 1.0)))
        used.append(q)
    scene["bodies"] = bodies
    return scene


def docking_views(scene: dict, distance: float | None = None, camera_height: float = 1.30,
                  rng: np.random.Generator | None = None, views: Sequence[int] = VIEWS) -> list[dict]:
    """Camera poses at `views` degrees (default 0°, +45°, −45°) around the table's front (−y side).

    The camera is `camera_height` (1.30 m) above the ground, 1.9–2.3 m beyond the table's reach,
    looking at a point 0.35 m above the table's centre-floor; distances are drawn per view in the
    order of `VIEWS` so a subset of views keeps the same poses.
    """
    rng = rng or np.random.default_rng(np.random.SeedSequence([scene["seed"], scene["index"], 2]))
    s = scene["structure"]
    reach = s.get("radius", 0.5 * max(s.get("length", 1.0), s.get("width", 1.0)))
    out = []
    dists = {v: float(rng.uniform(1.9, 2.3) + reach) for v in VIEWS}
    for view in views:
        d = distance if distance is not None else dists.get(view, 2.1 + reach)
        ang = math.radians(view) + s["yaw"] - math.pi / 2
        eye = np.array([d * math.cos(ang), d * math.sin(ang), camera_height])
        target = np.array([0.0, 0.0, 0.35])
        out.append({"view": view, "eye": eye.tolist(), "target": target.tolist()})
    return out


def _camera_frame_candidates(cands: list[dict], level: np.ndarray, camera_height: float) -> list[dict]:
    inv = np.linalg.inv(level)
    out = []
    for c in cands:
        q = np.array([*c["ground_world"], 0.0, 1.0])
        pc = inv @ q
        n = inv[:3, :3] @ np.array([*c["inward_world"], 0.0])
        out.append({**c, "position": pc[:3].tolist(), "ground": [float(pc[0]), float(pc[2])],
                    "yaw": float(math.atan2(n[0], n[2]))})
    return out


@dataclass(frozen=True)
class SceneFiles:
    """Files written for one rendered view."""

    cloud: Path
    truth: Path


def _part_bound(part: dict) -> float:
    """Radius of a sphere about the body origin that holds the part."""
    pos = float(np.linalg.norm(part["position"]))
    if part["shape"] == "box":
        return pos + float(np.linalg.norm(part["half_extents"]))
    if part["shape"] == "cylinder":
        return pos + math.hypot(part["radius"], part["length"] / 2)
    return pos + float(part["radius"])


def _angular_radius(radius: float, distance: float) -> float:
    """Half-angle under which a sphere appears from `distance` (π/2 from inside it)."""
    return math.asin(min(1.0, radius / distance)) if distance > 0 else math.pi / 2


def _object_visibility(client: int, scene: dict, ids: dict[str, int], pose: np.ndarray, spec: CameraSpec | None,
                       rendered: Any) -> dict[str, dict[str, Any]]:
    """How much of each object a view sees: its points in the scene, its points when it is rendered
    with the other objects moved away (unoccluded), and the points on parts marked ``"part": "handle"``.

    Returns:
        Object name → {"points", "unoccluded_points", "visible_fraction", "handle_points"}.
    """
    objects = [b for b in scene["bodies"] if b["role"] == "object" and b["name"] in ids]
    eye = pose[:3, 3]
    # bounding spheres seen from the eye: an object can only be occluded by a nearer one whose angular
    # disc overlaps its own, so only those objects need the extra render
    offset = {b["name"]: np.asarray(b["position"], dtype=np.float64) - eye for b in objects}
    dist = {k: float(np.linalg.norm(v)) for k, v in offset.items()}
    ray = {k: v / dist[k] for k, v in offset.items()}
    radius = {b["name"]: max(_part_bound(part) for part in b["parts"]) for b in objects}
    out: dict[str, dict[str, Any]] = {}
    for b in objects:
        name, uid = b["name"], ids[b["name"]]
        on_body = rendered.body == uid
        # part j of a compound body is its base (link −1) for j = 0 and link j − 1 otherwise
        handle_links = [j - 1 for j, part in enumerate(b["parts"]) if part.get("part") == "handle"]
        handle = int((on_body & np.isin(rendered.link, handle_links)).sum()) if handle_links else 0
        points = int(on_body.sum())
        occluders = [o for o in objects if o is not b and dist[o["name"]] - radius[o["name"]] < dist[name] and
                     math.acos(float(np.clip(ray[name] @ ray[o["name"]], -1.0, 1.0)))
                     < _angular_radius(radius[name], dist[name]) + _angular_radius(radius[o["name"]], dist[o["name"]])]
        if occluders:
            for o in occluders:
                p.resetBasePositionAndOrientation(ids[o["name"]], [0.0, 0.0, -50.0], [0, 0, 0, 1],
                                                  physicsClientId=client)
            alone = render(client, pose, spec)
            for o in occluders:
                p.resetBasePositionAndOrientation(ids[o["name"]], o["position"], o["orientation"],
                                                  physicsClientId=client)
            unoccluded = int((alone.body == uid).sum())
        else:
            unoccluded = points
        out[b["name"]] = {"points": points, "unoccluded_points": unoccluded,
                          "visible_fraction": points / unoccluded if unoccluded else 0.0, "handle_points": handle}
    return out


def render_scene_views(
    scene: dict,
    views: list[dict],
    *,
    frame: str,
    spec: CameraSpec | None = None,
    noise_seed: int = 0,
    visibility: bool = False,
) -> list[dict]:
    """Render each view of a scene: organized cloud, labels, colours and the camera pose.

    Args:
        scene: scene description.
        views: dicts with eye, target (world).
        frame: "level" (docking: level camera frame, Y down) or "optical" (objects: sensor frame).
        spec: camera intrinsics.
        noise_seed: seed of the depth noise.
        visibility: also measure each object's visibility (`_object_visibility`; one more render per
            object).

    Returns:
        Per view: {"xyz" (H, W, 3) float32, "label" (H, W) int32, "rgb", "world_from_camera" (4, 4)}, plus
        "visibility" (object name → counts) when asked.
    """
    client = p.connect(p.DIRECT)
    try:
        ids = add_bodies(client, scene["bodies"])
        label_of = {uid: next(b["label"] for b in scene["bodies"] if b["name"] == name) for name, uid in ids.items()}
        lut_keys = np.array(sorted(label_of), dtype=np.int64)
        lut_vals = np.array([label_of[k] for k in lut_keys], dtype=np.int32)
        out: list[dict[str, Any]] = []
        seeds = np.random.SeedSequence(noise_seed).spawn(len(views))
        for view, ss in zip(views, seeds, strict=True):
            pose = look_at_pose(np.asarray(view["eye"]), np.asarray(view["target"]))
            rc = render(client, pose, spec, rng=np.random.default_rng(ss))
            body = rc.body
            pos = np.searchsorted(lut_keys, np.clip(body, 0, None))
            pos = np.clip(pos, 0, len(lut_keys) - 1)
            label = np.where(body >= 0, lut_vals[pos], -1).astype(np.int32)
            xyz = rc.xyz.astype(np.float64)
            world_from = rc.world_from_camera
            if frame == "level":
                level = level_pose(rc.world_from_camera)
                cam_to_level = np.linalg.inv(level) @ rc.world_from_camera
                flat = xyz.reshape(-1, 3)
                xyz = (flat @ cam_to_level[:3, :3].T + cam_to_level[:3, 3]).reshape(xyz.shape)
                world_from = level
            out.append({"xyz": xyz.astype(np.float32), "label": label, "rgb": rc.rgb,
                        "world_from_camera": world_from})
            if visibility:
                out[-1]["visibility"] = _object_visibility(client, scene, ids, pose, spec, rc)
        return out
    finally:
        p.disconnect(client)


def generate_docking(
    n: int,
    seed: int,
    *,
    spec: CameraSpec | None = None,
    cfg: DockingConfig | None = None,
    on_scene: Callable[[int, dict, list[dict]], None] | None = None,
    views: Sequence[int] = VIEWS,
) -> list[dict]:
    """Generate and render `n` docking scenes (views 0°, ±45° by default) with per-view ground truth.

    Args:
        n: number of scenes.
        seed: base seed.
        spec: camera intrinsics.
        cfg: docking parameters used for the ground-truth candidates.
        on_scene: called with (index, scene, rendered views with their truth) as each finishes
            (the CLI writes files there, so memory stays bounded).
        views: view angles (degrees) to render.

    Returns:
        Scene descriptions (without the clouds) when `on_scene` is None, else an empty list.
    """
    cfg = cfg or DockingConfig()
    out = []
    for i in range(n):
        scene = make_docking_scene(i, seed)
        views_ = docking_views(scene, views=views)
        rendered = render_scene_views(scene, views_, frame="level", spec=spec, noise_seed=seed * 1000003 + i)
        per_view = []
        for v, r in zip(views_, rendered, strict=True):
            cands = true_candidates(scene, np.asarray(v["eye"][:2]), cfg)
            truth = {
                "scene": scene, "view": v["view"], "eye": v["eye"], "target": v["target"],
                "camera_height": float(v["eye"][2]), "world_from_camera": r["world_from_camera"].tolist(),
                "frame": "level camera frame (X right, Y down, Z forward horizontal)",
                "structure_world": {k: (np.asarray(val).tolist() if val is not None else None)
                                    for k, val in true_structure(scene).items()},
                "locations": _camera_frame_candidates(cands, r["world_from_camera"], float(v["eye"][2])),
            }
            per_view.append({**r, "truth": truth})
        if on_scene is not None:
            on_scene(i, scene, per_view)
        else:
            out.append({"scene": scene, "views": per_view})
    return out


# --------------------------------------------------------------------------------------------
# table-top object scenes


def _object_body(k: int, primitive: str, rng: np.random.Generator, xy: np.ndarray,
                 table_h: float) -> tuple[dict, dict, float]:
    """One object: body description, ground truth and footprint radius."""
    label = 10 * (k + 1)
    color = tuple(float(c) for c in rng.uniform(0.2, 0.9, 3)) + (1.0,)
    yaw = float(rng.uniform(-np.pi, np.pi))
    name = f"object{k}"
    if primitive == "box":
        size = rng.uniform([0.05, 0.05, 0.05], [0.14, 0.10, 0.20])
        body = _body(name, "object", label, [_box(size / 2)], (xy[0], xy[1], table_h + size[2] / 2), yaw, color,
                     mass=0.2)
        truth: dict[str, object] = {"primitive": "box", "dimensions": {"size": size.tolist()}}
        radius = 0.5 * float(np.hypot(size[0], size[1]))
    elif primitive == "sphere":
        r = float(rng.uniform(0.03, 0.06))
        body = _body(name, "object", label, [_sph(r)], (xy[0], xy[1], table_h + r), yaw, color, mass=0.15)
        truth = {"primitive": "sphere", "dimensions": {"radius": r}}
        radius = r
    elif primitive == "cylinder_upright":
        r, h = float(rng.uniform(0.03, 0.05)), float(rng.uniform(0.08, 0.20))
        body = _body(name, "object", label, [_cyl(r, h)], (xy[0], xy[1], table_h + h / 2), yaw, color, mass=0.2)
        truth = {"primitive": "cylinder", "orientation": "upright", "dimensions": {"radius": r, "height": h}}
        radius = r
    elif primitive == "cylinder_lateral":
        r, h = float(rng.uniform(0.03, 0.045)), float(rng.uniform(0.10, 0.18))
        lay = [math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4)]  # axis along the body's y
        quat = quat_multiply(quat_from_yaw(yaw), lay).tolist()
        body = _body(name, "object", label, [_cyl(r, h)], (xy[0], xy[1], table_h + r), yaw, color, mass=0.2, quat=quat)
        truth = {"primitive": "cylinder", "orientation": "lateral", "dimensions": {"radius": r, "height": h}}
        radius = 0.5 * float(np.hypot(h, 2 * r))
    elif primitive in ("hollow_cylinder", "mug"):
        r = float(rng.uniform(0.035, 0.055))
        h = float(rng.uniform(0.08, 0.14))
        wall = 0.006
        staves = 20
        parts = []
        half_w = r * math.tan(math.pi / staves) + 0.001
        for s in range(staves):
            a = 2 * math.pi * s / staves
            centre = ((r - wall / 2) * math.cos(a), (r - wall / 2) * math.sin(a), 0)
            parts.append(_box((wall / 2, half_w, h / 2), centre, _q_yaw(a)))
        parts.append(_cyl(r - wall, 0.006, (0, 0, -h / 2 + 0.003)))
        truth = {"primitive": "cylinder", "orientation": "upright", "hollow": True,
                 "dimensions": {"radius": r, "height": h, "wall": wall}}
        radius = r
        if primitive == "mug":
            hr, t = 0.032, 0.008
            # handle: a C of three boxes on the body's +x side
            handle_parts = [_box((hr / 2, t / 2, t / 2), (r + hr / 2, 0, h / 2 - 0.02)),
                            _box((hr / 2, t / 2, t / 2), (r + hr / 2, 0, -h / 2 + 0.025)),
                            _box((t / 2, t / 2, (h - 0.045) / 2 + t / 2), (r + hr - t / 2, 0, 0.0025))]
            for part in handle_parts:
                part["part"] = "handle"  # lets the renderer count the handle's own points (visibility)
            parts.extend(handle_parts)
            truth["handle"] = True
            truth["handle_direction"] = [math.cos(yaw), math.sin(yaw), 0.0]
            radius = r + hr
        body = _body(name, "object", label, parts, (xy[0], xy[1], table_h + h / 2), yaw, color, mass=0.25)
    else:
        raise SimulationError(f"unknown primitive {primitive!r}")
    truth.update(name=name, label=label, kind=primitive, position=body["position"], orientation=body["orientation"],
                 yaw=yaw)
    truth.setdefault("hollow", False)
    truth.setdefault("handle", False)
    truth.setdefault("orientation_class", truth.get("orientation", "n/a"))
    return body, truth, radius


def make_object_scene(index: int, seed: int, n_objects: tuple[int, int] = (3, 6),
                      gap: tuple[float, float] = (0.04, 0.08)) -> dict:
    """Describe one table-top object scene (no rendering).

    Args:
        index: scene number.
        seed: base seed (scene generator seeded with (seed, index)).
        n_objects: inclusive range of the number of objects.
        gap: range of the free gap between neighbouring objects' footprints (m).

    Returns:
        The scene description with `objects` (ground truth per object) and `camera` (eye, target).

    Raises:
        SimulationError: the objects could not be placed.
    """
    rng = np.random.default_rng(np.random.SeedSequence([seed, index, 3]))
    table_h = float(rng.uniform(0.72, 0.78))
    length, width = 1.2, 0.8
    floor = _body("floor", "floor", 0, [_box((4, 4, 0.01), (0, 0, -0.01))], (0, 0, 0), 0.0, (0.8, 0.8, 0.8, 1.0))
    # the top's upper 4 mm is the "table" (label 1, the supporting plane); the rest of the top and
    # the legs are a separate body labelled 0, so label 1 is exactly the surface objects stand on
    table = _body("table", "table", 1, [_box((length / 2, width / 2, 0.002), (0, 0, table_h - 0.002))],
                  (0, 0, 0), 0.0, (0.55, 0.45, 0.35, 1.0))
    legs = _body("table_legs", "table", 0,
                 [_box((length / 2, width / 2, 0.013), (0, 0, table_h - 0.017))]
                 + [_box((0.025, 0.025, (table_h - 0.03) / 2),
                         (sx * (length / 2 - 0.05), sy * (width / 2 - 0.05), (table_h - 0.03) / 2))
                    for sx in (-1, 1) for sy in (-1, 1)], (0, 0, 0), 0.0, (0.45, 0.35, 0.25, 1.0))
    n = int(rng.integers(n_objects[0], n_objects[1] + 1))
    start = int(rng.integers(0, len(PRIMITIVES)))
    kinds = [PRIMITIVES[(start + k) % len(PRIMITIVES)] for k in range(n)]
    bodies, objects = [floor, table, legs], []
    placed: list[tuple[np.ndarray, float]] = []
    for k, kind in enumerate(kinds):
        for _attempt in range(200):
            xy = rng.uniform([-0.32, -0.22], [0.32, 0.18])
            body, truth, radius = _object_body(k, kind, rng, xy, table_h)
            g = float(rng.uniform(*gap))
            if all(np.linalg.norm(xy - q) >= radius + r + g for q, r in placed):
                placed.append((xy, radius))
                bodies.append(body)
                objects.append(truth)
                break
        else:
            raise SimulationError(f"could not place {n} objects on the table (scene {index})")
    cam_d = float(rng.uniform(0.75, 0.95))
    cam_yaw = float(rng.uniform(-0.35, 0.35))
    eye = [cam_d * math.sin(cam_yaw), -cam_d * math.cos(cam_yaw), table_h + float(rng.uniform(0.45, 0.6))]
    target = [0.0, -0.02, table_h]
    return {"kind": "objects", "index": index, "seed": seed, "table": {"height": table_h, "size": [length, width]},
            "bodies": bodies, "objects": objects, "camera": {"eye": eye, "target": target},
            "labels": {"0": "floor and table legs", "1": "table top", **{str(o["label"]): o["name"] for o in objects}}}


def render_object_scene(scene: dict, seed: int, spec: CameraSpec | None = None, visibility: bool = True) -> dict:
    """Render an object scene's one view and complete its ground truth with what the view saw.

    Adds ``world_from_camera`` to the scene and, to each object, ``visibility``: its ``points`` in the
    cloud, ``unoccluded_points`` (the same view with the other objects removed), ``visible_fraction`` and
    ``handle_points`` (points on the handle; 0 without one). A handle turned away from the sensor or an
    object behind another is then visible in the truth, so scoring can tell "not seen" from "missed".

    Args:
        scene: a `make_object_scene` description (modified in place).
        seed: the scene's base seed (the depth noise is seeded with seed·1000003 + index).
        spec: camera intrinsics.
        visibility: measure visibility (False: skip the extra renders, e.g. to cut training objects out).

    Returns:
        The rendered view (see `render_scene_views`).
    """
    rendered = render_scene_views(scene, [scene["camera"]], frame="optical", spec=spec,
                                  noise_seed=seed * 1000003 + int(scene["index"]), visibility=visibility)[0]
    scene["world_from_camera"] = rendered["world_from_camera"].tolist()
    if visibility:
        for obj in scene["objects"]:
            obj["visibility"] = rendered["visibility"][obj["name"]]
    return rendered


def generate_objects(
    n: int,
    seed: int,
    *,
    spec: CameraSpec | None = None,
    on_scene: Callable[[int, dict, dict], None] | None = None,
) -> list[dict]:
    """Generate and render `n` object scenes (one view each, optical frame).

    Args:
        n: number of scenes.
        seed: base seed.
        spec: camera intrinsics.
        on_scene: called with (index, scene, rendered) as each finishes.

    Returns:
        [{"scene", "rendered"}] when `on_scene` is None, else [].
    """
    out = []
    for i in range(n):
        scene = make_object_scene(i, seed)
        rendered = render_object_scene(scene, seed, spec)
        if on_scene is not None:
            on_scene(i, scene, rendered)
        else:
            out.append({"scene": scene, "rendered": rendered})
    return out


def to_jsonable_scene(scene: dict) -> dict[str, Any]:
    """A deep copy of a scene with numpy values turned into lists/floats."""
    return to_jsonable(scene)
