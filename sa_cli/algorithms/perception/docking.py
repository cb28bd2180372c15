"""Wheelchair docking locations on tables and desks (dissertation §5.2; DESIGN §5).

Pipeline on one cloud in a camera frame whose ``up`` axis is known (default the level optical
frame: up = −Y) and whose height above the ground is known:

1. horizontal RANSAC planes at least τ = 28 in above the ground (`horizontal_planes`);
2. each plane's inliers clustered into regions (pieces cut apart by the occlusion shadows of objects
   standing on the surface re-joined); a region with ≥ η = 3000 points is a surface;
3. shape: a circular Hough transform on the 2-D grid of the region's convex-hull outline; a
   strong circle → circular, else rectangular;
4. rectangular: corners from the minimum-area rectangle, docking candidates sampled along each
   edge (corners excluded); circular: the boundary circle by RANSAC on the region's boundary
   cells, candidates around it starting from the point nearest the camera;
5. restaurant settings: objects 2–15 cm above the surface are clustered; a cluster whose boundary
   holds a Hough circle of plate size is a place setting and anchors one candidate at the nearest
   boundary point;
6. the ADA knee-clearance box (26 × 30 × 19 in, h × w × d) is slid under the boundary at each
   candidate; the location is safe when fewer than `max_box_points` points fall inside;
7. the pose faces the table (perpendicular to the edge, toward the centre for circles); a box
   mostly hidden from the camera (by anything in front of it in the cloud's own range image, or out of
   view) counts as free, as in the source, and is flagged ``unobserved``; scoring leaves unobserved
   locations out, as the source does (`match_locations`).

`estimate_ground` finds the camera's height and up axis from the floor in the cloud, for clouds
without a recorded pose.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy.spatial import cKDTree

from sa_cli.algorithms.perception.cloud import dot3, plane_basis, project, voxel_downsample
from sa_cli.algorithms.perception.geometry2d import (
    Rectangle,
    convex_hull_2d,
    hough_circle,
    min_area_rectangle,
    points_in_convex_polygon,
    polygon_area,
    ransac_circle,
    sample_polygon,
)
from sa_cli.algorithms.perception.ransac import HorizontalPlane, horizontal_planes, lsq_plane, ransac_plane
from sa_cli.algorithms.perception.segment import euclidean_clusters
from sa_cli.algorithms.perception.surface import estimate_normals
from sa_cli.data import BoolArray, FloatArray, IntArray
from sa_cli.errors import ConfigError

INCH = 0.0254


@dataclass(frozen=True)
class DockingConfig:
    """Parameters of docking detection (DESIGN §5.2; values justified in docs/perception.md).

    Attributes:
        camera_height: camera height above the ground (m).
        up_axis: up direction in the cloud's frame.
        ground_frame: for clouds read from a recording, the z-up ground frame of its `/tf` tree whose
            transform to the cloud's frame gives the camera height and up axis instead of the two above
            (ROS REP 105 names the frame on the ground ``base_footprint``); "" never looks.
        min_height: τ, lowest surface height (m) = 28 in.
        min_points: η, fewest points of a surface region.
        plane_threshold: RANSAC inlier distance of horizontal planes (m).
        plane_max_tilt_deg: largest tilt of a "horizontal" plane's normal from up.
        max_planes: how many horizontal planes RANSAC extracts at most.
        normal_voxel: voxel edge of the normal estimate that screens out vertical surfaces (m).
        normal_radius: neighbourhood radius of that normal estimate (m).
        normal_max_angle_deg: points whose voxel normal is farther than this from up are not
            candidates for horizontal planes (slices of chair backs, legs, walls).
        min_surface_width: regions narrower than this (minimum-area rectangle) are not surfaces (m).
        region_tolerance: Euclidean linking distance splitting a plane into regions (m).
        region_merge_fill: pieces of a plane whose hulls fill this share of their joint minimum-area
            rectangle are one surface (cut by the shadows of objects on it).
        hough_cell: grid cell of the circular Hough transform (m).
        circle_min_radius: smallest round-table radius tried (m).
        circle_support: fraction of hull-outline cells on the best circle to call a region circular.
        circle_threshold: RANSAC circle inlier distance (m).
        box_height: ADA box height (m) = 26 in.
        box_width: ADA box width along the edge (m) = 30 in.
        box_depth: ADA box depth under the surface (m) = 19 in.
        floor_margin: points lower than this above the ground are floor (m).
        max_box_points: a location is safe when the box holds fewer points.
        edge_step: spacing of candidates along an edge or boundary (m).
        corner_clearance: extra distance of a box side from a corner (m).
        anchoring: "auto" (objects anchor candidates when found), "edges" or "objects".
        object_min_height: lowest object point above the surface (m).
        object_max_height: highest object point above the surface (m).
        object_tolerance: Euclidean linking distance of objects (m).
        object_min_points: smallest object cluster (points).
        plate_min_radius: smallest plate radius of the anchoring Hough circles (m).
        plate_max_radius: largest plate radius (m).
        plate_coverage: fraction of the circle's circumference present to call a cluster a plate.
        unobserved_fraction: a box with at least this fraction of hidden sample points is unobserved.
        visibility: how a box sample point is judged hidden: ``"range"`` (default) — the cloud's own
            range image: no return along the sample's ray, or a return nearer than the sample by more
            than `visibility_margin` (anything in front of it: the table top, a chair, a panel);
            ``"surfaces"`` — only the detected table tops and the field of view hide it (the earlier
            test; it misses what chairs, boxes and panels hide).
        visibility_cell_deg: angular cell of the range image (degrees).
        visibility_margin: a return this much nearer than the sample hides it (m).
        ground_voxel: voxel edge of the cloud `estimate_ground` searches for planes in (m).
        ground_min_points: fewest voxels of a plane `estimate_ground` considers.
        ground_max_tilt_deg: a single plane is horizontal when its normal is within this of `up_axis`.
        ground_min_camera_height: a lone horizontal plane closer than this below the camera is a table
            top, not the floor (m; the ch. 5 camera is 1.30 m up, tables at least 28 in).
        seed: RNG seed.
    """

    section: ClassVar[str] = "docking"  # its table in a TOML config (sa_cli.config.build_config)

    camera_height: float = 1.30
    up_axis: tuple[float, float, float] = (0.0, -1.0, 0.0)
    ground_frame: str = "base_footprint"
    min_height: float = 28 * INCH
    min_points: int = 3000
    plane_threshold: float = 0.01
    plane_max_tilt_deg: float = 5.0
    normal_voxel: float = 0.03
    normal_radius: float = 0.07
    normal_max_angle_deg: float = 30.0
    min_surface_width: float = 0.3
    max_planes: int = 4
    region_tolerance: float = 0.05
    region_merge_fill: float = 0.7
    hough_cell: float = 0.02
    circle_min_radius: float = 0.25
    circle_support: float = 0.7
    circle_threshold: float = 0.02
    box_height: float = 26 * INCH
    box_width: float = 30 * INCH
    box_depth: float = 19 * INCH
    floor_margin: float = 0.05
    max_box_points: int = 30
    edge_step: float = 0.25
    corner_clearance: float = 0.10
    anchoring: str = "auto"
    object_min_height: float = 0.02
    object_max_height: float = 0.15
    object_tolerance: float = 0.03
    object_min_points: int = 50
    plate_min_radius: float = 0.07
    plate_max_radius: float = 0.2
    plate_coverage: float = 0.7
    unobserved_fraction: float = 0.5
    visibility: str = "range"
    visibility_cell_deg: float = 0.5
    visibility_margin: float = 0.05
    ground_voxel: float = 0.02
    ground_min_points: int = 300
    ground_max_tilt_deg: float = 60.0
    ground_min_camera_height: float = 0.9
    seed: int = 0

    def validate(self) -> None:
        """Raises ConfigError on out-of-range values."""
        positive = ("camera_height", "plane_threshold", "region_tolerance", "hough_cell", "circle_threshold",
                    "box_height", "box_width", "box_depth", "edge_step", "object_tolerance")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ConfigError(f"docking.{name} must be > 0")
        if self.min_points < 3 or self.max_box_points < 1 or self.max_planes < 1:
            raise ConfigError("docking.min_points >= 3, max_box_points >= 1 and max_planes >= 1 required")
        if self.anchoring not in ("auto", "edges", "objects"):
            raise ConfigError("docking.anchoring must be auto, edges or objects")
        if self.visibility not in ("range", "surfaces"):
            raise ConfigError("docking.visibility must be range or surfaces")
        if not self.visibility_cell_deg > 0 or not self.visibility_margin >= 0:
            raise ConfigError("docking.visibility_cell_deg must be > 0 and visibility_margin >= 0")
        if not 0 < self.circle_support <= 1 or not 0 < self.unobserved_fraction <= 1:
            raise ConfigError("docking.circle_support and unobserved_fraction must be in (0, 1]")
        if np.linalg.norm(self.up_axis) == 0:
            raise ConfigError("docking.up_axis must be non-zero")
        if self.floor_margin >= self.box_height:
            raise ConfigError("docking.floor_margin must be below box_height")
        if not self.ground_voxel > 0 or self.ground_min_points < 3:
            raise ConfigError("docking.ground_voxel must be > 0 and ground_min_points >= 3")
        if not 0 < self.ground_max_tilt_deg <= 180 or not self.ground_min_camera_height >= 0:
            raise ConfigError("docking.ground_max_tilt_deg must be in (0, 180] and ground_min_camera_height >= 0")


@dataclass(frozen=True)
class Structure:
    """A candidate surface (table top) in ground coordinates.

    Attributes:
        id: structure index in this cloud.
        shape: "rectangular" or "circular".
        height: height above the ground (m).
        n_points: points of the region.
        hull: (K, 2) convex hull in ground coordinates.
        corners: (4, 2) rectangle corners (counter-clockwise) or None.
        center: (2,) rectangle or circle centre.
        radius: circle radius (m) or None.
        circle_support: Hough support of the best circle.
        n_objects: objects found on the surface (anchors).
    """

    id: int
    shape: str
    height: float
    n_points: int
    hull: FloatArray
    corners: FloatArray | None
    center: FloatArray
    radius: float | None
    circle_support: float
    n_objects: int


@dataclass(frozen=True)
class DockingLocation:
    """One evaluated docking location.

    Attributes:
        position: (3,) point on the ground below the surface boundary, in the cloud's frame.
        ground: (2,) the same in ground coordinates (u, v) (level frame: camera X, Z).
        yaw: heading of the wheelchair (rad) in the ground plane, atan2(dir·u, dir·v), facing the table.
        structure_id: id of its Structure.
        shape: the structure's shape.
        edge: edge index (rectangles), −1 for circles.
        anchored: the candidate came from an object on the surface.
        points_in_box: points inside the ADA box.
        safe: fewer than `max_box_points` points in the box.
        unobserved: the box was mostly hidden from the camera (counted as free).
        status: "blocked", "unobserved" (safe but hidden) or "safe".
        reason: why.
    """

    position: FloatArray
    ground: FloatArray
    yaw: float
    structure_id: int
    shape: str
    edge: int
    anchored: bool
    points_in_box: int
    safe: bool
    unobserved: bool
    status: str
    reason: str


@dataclass(frozen=True)
class DockingResult:
    """Structures and locations found in one cloud.

    Attributes:
        why: when no location was found, the reason (which step found nothing, with its numbers);
            "" otherwise.
    """

    structures: list[Structure]
    locations: list[DockingLocation]
    n_points: int
    why: str = ""


# --------------------------------------------------------------------------------------------
# candidate sampling rules (shared with the ground-truth generator in sa_cli.sim.scenes)


def edge_candidates(a: FloatArray, b: FloatArray, cfg: DockingConfig) -> FloatArray:
    """Candidate centres along the edge a→b: the midpoint, then every `edge_step` both ways.

    A box side must stay `corner_clearance` from each corner (corners excluded), so centres lie in
    [w/2 + c, ℓ − w/2 − c] along the edge; an edge shorter than w + 2c has none.

    Returns:
        (K, 2) positions, ordered from a to b.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    length = float(np.linalg.norm(b - a))
    half = length / 2 - cfg.box_width / 2 - cfg.corner_clearance
    if half < 0:
        return np.zeros((0, 2))
    k = int(np.floor(half / cfg.edge_step + 1e-9))
    s = length / 2 + cfg.edge_step * np.arange(-k, k + 1)
    return a + (s / length)[:, None] * (b - a)


def circle_candidates(center: FloatArray, radius: float, toward: FloatArray, cfg: DockingConfig) -> FloatArray:
    """Candidates every `edge_step` of arc around a circle, the first on the ray toward `toward`.

    Returns:
        (K, 2) positions on the circle.
    """
    c = np.asarray(center, dtype=np.float64)
    d = np.asarray(toward, dtype=np.float64) - c
    theta0 = float(np.arctan2(d[1], d[0])) if np.linalg.norm(d) > 0 else 0.0
    n = max(int(np.floor(2 * np.pi * radius / cfg.edge_step)), 1)
    theta = theta0 + 2 * np.pi * np.arange(n) / n
    return c + radius * np.stack([np.cos(theta), np.sin(theta)], axis=1)


def nearest_boundary_point(
    point: FloatArray, corners: FloatArray | None, center: FloatArray, radius: float | None, cfg: DockingConfig
) -> tuple[FloatArray, int]:
    """Nearest admissible boundary point to `point` (object anchoring) and its edge (−1: circle).

    On a rectangle the foot point on the nearest edge long enough for the box is clamped into the
    edge's admissible range (see `edge_candidates`); on a circle it is the radial projection.
    """
    p = np.asarray(point, dtype=np.float64)
    if corners is None:
        assert radius is not None  # a circle (no corners) has a radius
        d = p - center
        n = float(np.linalg.norm(d))
        unit: FloatArray = d / n if n > 0 else np.array([1.0, 0.0])
        return center + radius * unit, -1
    best = (np.inf, p, 0)
    lengths = [float(np.linalg.norm(corners[(i + 1) % 4] - corners[i])) for i in range(4)]
    lo = cfg.box_width / 2 + cfg.corner_clearance
    usable = [i for i in range(4) if lengths[i] - lo >= lo] or [int(np.argmax(lengths))]
    for i in usable:  # edges too short for the box are skipped (the longest if none fits)
        a, b = corners[i], corners[(i + 1) % 4]
        length = lengths[i]
        t = float(np.clip((p - a) @ (b - a) / length**2, 0, 1)) * length
        hi = length - lo
        t = length / 2 if lo > hi else float(np.clip(t, lo, hi))
        q = a + (b - a) * (t / length)
        dist = float(np.linalg.norm(p - q))
        if dist < best[0]:
            best = (dist, q, i)
    return best[1], best[2]


def box_footprint(position: FloatArray, inward: FloatArray, cfg: DockingConfig) -> FloatArray:
    """(4, 2) counter-clockwise corners of the ADA box footprint at `position`, reaching `inward`."""
    n = np.asarray(inward, dtype=np.float64) / np.linalg.norm(inward)
    t = np.array([-n[1], n[0]])
    hw = cfg.box_width / 2
    p = np.asarray(position, dtype=np.float64)
    corners = np.array([p - t * hw, p + t * hw, p + t * hw + n * cfg.box_depth, p - t * hw + n * cfg.box_depth])
    # make counter-clockwise
    e1, e2 = corners[1] - corners[0], corners[2] - corners[0]
    area2 = e1[0] * e2[1] - e1[1] * e2[0]
    return corners if area2 > 0 else corners[::-1].copy()


# --------------------------------------------------------------------------------------------


def _boundary_cells(points: FloatArray, cell: float) -> FloatArray:
    """Centres of occupied grid cells that have an empty 4-neighbour."""
    ij = np.floor(points / cell).astype(np.int64)
    lo = ij.min(axis=0) - 1
    ij -= lo
    dims = ij.max(axis=0) + 2
    grid = np.zeros(dims, dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True
    inner = grid.copy()
    inner[1:-1, 1:-1] &= grid[:-2, 1:-1] & grid[2:, 1:-1] & grid[1:-1, :-2] & grid[1:-1, 2:]
    inner[0, :] = inner[-1, :] = inner[:, 0] = inner[:, -1] = False
    edge = grid & ~inner
    bi = np.argwhere(edge)
    return np.asarray((bi + lo + 0.5) * cell, dtype=np.float64)


# --------------------------------------------------------------------------------------------
# the steps of `detect_docking` (module docstring; dissertation §5.2), each a function of the one before


@dataclass(frozen=True)
class GroundView:
    """The cloud in ground coordinates (step 0 of `detect_docking`).

    Attributes:
        xyz: (N, 3) the points in the camera frame.
        basis: (3, 3) rows u, v, up: u, v span the ground plane (v the camera's forward projected on it).
        ground: (N, 2) ground coordinates (u, v) of every point.
        height: (N,) height of every point above the ground.
    """

    xyz: FloatArray
    basis: FloatArray
    ground: FloatArray
    height: FloatArray


@dataclass(frozen=True)
class SurfaceRegion:
    """A surface candidate of steps 1–2: a region of one horizontal plane's inliers.

    Attributes:
        indices: indices of its points into the cloud.
        height: the plane's median inlier height above the ground (m).
    """

    indices: IntArray
    height: float


@dataclass(frozen=True)
class SurfaceShape:
    """Step 3: the shape of a surface region in ground coordinates.

    Attributes:
        hull: (K, 2) convex hull.
        rect: its minimum-area rectangle.
        support: Hough support of the best circle (0 when none).
        shape: "rectangular" or "circular".
        center: (2,) rectangle centre, or the fitted circle's centre.
        radius: circle radius (m), None for rectangles.
        corners: (4, 2) rectangle corners (counter-clockwise), None for circles.
    """

    hull: FloatArray
    rect: Rectangle
    support: float
    shape: str
    center: FloatArray
    radius: float | None
    corners: FloatArray | None


@dataclass(frozen=True)
class Candidate:
    """Steps 4–5: a docking candidate on a surface boundary.

    Attributes:
        ground: (2,) boundary point (ground coordinates).
        inward: (2,) direction from it toward the surface (not normalized).
        edge: rectangle edge index, −1 on a circle.
        anchored: it came from an object on the surface.
    """

    ground: FloatArray
    inward: FloatArray
    edge: int
    anchored: bool


@dataclass(frozen=True)
class ClearanceScene:
    """What steps 6–7 test every candidate's ADA box against.

    Attributes:
        band: (M, 2) ground coordinates of the points between `floor_margin` and `box_height`.
        ranges: the cloud's range image (``visibility="range"``), else None.
        surfaces: (hull, height) of every surface (``visibility="surfaces"``).
        az_range: observed azimuth range (rad) of the cloud (``visibility="surfaces"``).
        el_range: observed elevation range (rad).
    """

    band: FloatArray
    ranges: RangeImage | None
    surfaces: tuple[tuple[FloatArray, float], ...]
    az_range: tuple[float, float]
    el_range: tuple[float, float]


def ground_view(xyz: FloatArray, cfg: DockingConfig) -> GroundView:
    """Step 0: ground coordinates and heights of every point from the camera height and up axis."""
    pts = np.asarray(xyz, dtype=np.float64)
    up = np.asarray(cfg.up_axis, dtype=np.float64)
    up = up / np.linalg.norm(up)
    basis = plane_basis(up, forward=np.array([0.0, 0.0, 1.0]))
    return GroundView(xyz=pts, basis=basis, ground=project(pts, basis[:2]),
                      height=cfg.camera_height + dot3(pts, basis[2]))


def upward_points(view: GroundView, cfg: DockingConfig) -> tuple[IntArray, IntArray]:
    """Step 1a: the points near or above τ, and those of them on upward-facing surfaces.

    RANSAC then runs only on points whose voxel normal (`estimate_normals` of a `normal_voxel` grid,
    `normal_radius`) is within `normal_max_angle_deg` of up: faster, and slices of vertical surfaces
    (chair backs, legs, walls) no longer pose as planes.

    Returns:
        (high_all, high): indices of the points at least τ − 2·`plane_threshold` high, and the screened ones.
    """
    up = view.basis[2]
    high_all = np.flatnonzero(view.height >= cfg.min_height - 2 * cfg.plane_threshold).astype(np.int64)
    high = high_all
    if len(high):
        centres, inverse = voxel_downsample(view.xyz[high], cfg.normal_voxel)
        normals, _ = estimate_normals(centres, radius=cfg.normal_radius)
        with np.errstate(invalid="ignore"):  # NaN normals (fewer than 3 neighbours) are not flat
            flat = np.abs(normals @ up) >= np.cos(np.radians(cfg.normal_max_angle_deg))
        high = high[flat[inverse]]
    return high_all, high


def surface_planes(view: GroundView, high: IntArray, cfg: DockingConfig, seed: int) -> list[HorizontalPlane]:
    """Step 1b: horizontal RANSAC planes at least τ above the ground among the screened points."""
    return horizontal_planes(
        view.xyz[high], up=view.basis[2], camera_height=cfg.camera_height, threshold=cfg.plane_threshold,
        min_points=cfg.min_points, max_angle_deg=cfg.plane_max_tilt_deg, min_height=cfg.min_height,
        max_planes=cfg.max_planes, seed=seed,
    )


def surface_regions(view: GroundView, high_all: IntArray, high: IntArray, planes: list[HorizontalPlane],
                    cfg: DockingConfig) -> list[SurfaceRegion]:
    """Step 2: each plane's inliers (with its rim given back) as regions of ≥ η points and ≥ the minimum width.

    The rim: the surface's edge voxels mix in the vertical edge face, so their normals tilt; the slab
    points of the unscreened cloud within one voxel of a screened inlier are given back. Pieces cut apart
    by the occlusion shadows of objects on the surface are re-joined (`_merge_parts`).
    """
    xyz, ground, height = view.xyz, view.ground, view.height
    regions: list[SurfaceRegion] = []
    for pl in planes:
        idx = high[pl.inliers]
        slab = high_all[np.abs(dot3(xyz[high_all], pl.coefficients[:3]) + pl.coefficients[3]) <= cfg.plane_threshold]
        if len(slab) and len(idx):
            d, _ = cKDTree(ground[idx]).query(ground[slab], distance_upper_bound=cfg.normal_voxel)
            idx = np.union1d(idx, slab[np.isfinite(d)])
        h_med = float(np.median(height[idx]))
        parts = euclidean_clusters(xyz[idx], cfg.region_tolerance, min_size=max(cfg.min_points // 10, 3))
        for g in _merge_parts([idx[g] for g in parts], ground, cfg):
            if len(g) < cfg.min_points:
                continue
            try:
                width = min_area_rectangle(ground[g]).size[1]
            except ValueError:
                continue
            if width >= cfg.min_surface_width:
                regions.append(SurfaceRegion(indices=g, height=h_med))
    return regions


def classify_surface(region2: FloatArray, cfg: DockingConfig, seed: np.random.SeedSequence) -> SurfaceShape:
    """Step 3: circular (a strong Hough circle on the hull outline, refined by RANSAC) or rectangular."""
    hull = convex_hull_2d(region2)
    rect = min_area_rectangle(hull)
    outline = sample_polygon(hull, cfg.hough_cell)
    # a disc's minimum-area rectangle is a square of side 2r: only radii near half its sides
    r_min = max(cfg.circle_min_radius, 0.45 * rect.size[1])
    r_max = 0.55 * rect.size[0] + cfg.hough_cell
    circle = hough_circle(outline, cell=cfg.hough_cell, r_min=r_min, r_max=r_max)
    support = circle.support if circle is not None else 0.0
    if circle is None or support < cfg.circle_support:
        return SurfaceShape(hull=hull, rect=rect, support=support, shape="rectangular", center=rect.center,
                            radius=None, corners=rect.corners)
    boundary = sample_polygon(hull, cfg.hough_cell / 2)
    fit = ransac_circle(boundary, cfg.circle_threshold, seed=seed, r_min=0.5 * circle.radius, r_max=1.5 * circle.radius)
    centre, radius = (fit.center, fit.radius) if fit is not None else (circle.center, circle.radius)
    return SurfaceShape(hull=hull, rect=rect, support=support, shape="circular", center=centre,
                        radius=float(radius), corners=None)


def surface_objects(view: GroundView, region: SurfaceRegion, shape: SurfaceShape, cfg: DockingConfig,
                    ) -> list[FloatArray]:
    """Step 5a: anchors of the objects 2–15 cm above the surface, largest cluster first.

    A cluster whose boundary cells hold a Hough circle of plate size covering `plate_coverage` of its
    circumference is a place setting and anchors at the circle's centre; any other object at its centroid.
    None with ``anchoring="edges"``.
    """
    rel = view.height - region.height
    on = np.flatnonzero((rel >= cfg.object_min_height) & (rel <= cfg.object_max_height))
    anchors: list[FloatArray] = []
    if not len(on) or cfg.anchoring == "edges":
        return anchors
    on = on[points_in_convex_polygon(view.ground[on], shape.hull, margin=-0.02)]
    for g in euclidean_clusters(view.xyz[on], cfg.object_tolerance, min_size=cfg.object_min_points):
        cell = cfg.hough_cell
        pts = view.ground[on[g]]
        c = hough_circle(_boundary_cells(pts, cell), cell=cell, r_min=cfg.plate_min_radius, r_max=cfg.plate_max_radius)
        anchors.append(c.center if c is not None and c.coverage >= cfg.plate_coverage else pts.mean(axis=0))
    return anchors


def surface_candidates(shape: SurfaceShape, anchors: list[FloatArray], cfg: DockingConfig) -> list[Candidate]:
    """Steps 4 and 5b: the candidates of one surface.

    With anchors (``anchoring`` "objects", or "auto" when objects were found): the nearest admissible
    boundary point of each, one per `edge_step` of boundary. Otherwise every `edge_step` along each
    rectangle edge (`edge_candidates`) or around the circle from the point nearest the camera
    (`circle_candidates`).
    """
    cands: list[Candidate] = []
    if cfg.anchoring == "objects" or (cfg.anchoring == "auto" and anchors):
        for a in anchors:
            q, e = nearest_boundary_point(a, shape.corners, shape.center, shape.radius, cfg)
            if any(np.linalg.norm(q - c.ground) < cfg.edge_step for c in cands):
                continue
            inward = shape.center - q if e < 0 or shape.corners is None else _inward(shape.corners, e)
            cands.append(Candidate(ground=q, inward=inward, edge=e, anchored=True))
    elif shape.corners is None:
        assert shape.radius is not None  # a circular shape has its radius
        for q in circle_candidates(shape.center, shape.radius, np.zeros(2), cfg):
            cands.append(Candidate(ground=q, inward=shape.center - q, edge=-1, anchored=False))
    else:
        corners = shape.corners
        for e in range(4):
            for q in edge_candidates(corners[e], corners[(e + 1) % 4], cfg):
                cands.append(Candidate(ground=q, inward=_inward(corners, e), edge=e, anchored=False))
    return cands


def clearance_scene(view: GroundView, surfaces: list[tuple[FloatArray, float]], cfg: DockingConfig,
                    ) -> ClearanceScene:
    """Step 6a: the points the ADA boxes are tested against and what hides a box from the camera."""
    # observed angular range of the cloud (for the out-of-view test), from every 16th point: a
    # percentile of the field of view needs no more
    g_s, h_s = view.ground[::16], view.height[::16]
    az = np.arctan2(g_s[:, 0], g_s[:, 1])
    el = np.arctan2(cfg.camera_height - h_s, np.linalg.norm(g_s, axis=1))
    az_range = (float(np.percentile(az, 0.5)), float(np.percentile(az, 99.5))) if len(az) else (0.0, 0.0)
    el_range = (float(np.percentile(el, 0.5)), float(np.percentile(el, 99.5))) if len(el) else (0.0, 0.0)
    ranges = (RangeImage(view.ground, view.height - cfg.camera_height, cfg.visibility_cell_deg)
              if cfg.visibility == "range" else None)
    band = np.flatnonzero((view.height >= cfg.floor_margin) & (view.height <= cfg.box_height))
    return ClearanceScene(band=view.ground[band], ranges=ranges, surfaces=tuple(surfaces), az_range=az_range,
                          el_range=el_range)


def evaluate_candidate(cand: Candidate, scene: ClearanceScene, view: GroundView, structure_id: int, shape: str,
                       cfg: DockingConfig) -> DockingLocation:
    """Steps 6b–7: slide the ADA box under the boundary at `cand`, count the points in it, judge visibility.

    Safe when fewer than `max_box_points` points fall inside; a safe box whose sample points are at least
    `unobserved_fraction` hidden from the camera is flagged unobserved (counted free, as in the source).
    The pose faces the surface.
    """
    q = cand.ground
    inward = cand.inward / np.linalg.norm(cand.inward)
    foot = box_footprint(q, inward, cfg)
    lo, hi = foot.min(axis=0), foot.max(axis=0)
    band_g = scene.band
    near = np.flatnonzero((band_g[:, 0] >= lo[0]) & (band_g[:, 0] <= hi[0])
                          & (band_g[:, 1] >= lo[1]) & (band_g[:, 1] <= hi[1]))
    count = int(points_in_convex_polygon(band_g[near], foot).sum()) if len(near) else 0
    safe = count < cfg.max_box_points
    samples, sample_h = _box_samples(foot, cfg)
    if scene.ranges is not None:
        hidden = scene.ranges.hidden(samples, sample_h - cfg.camera_height, cfg.visibility_margin)
    else:
        hidden = _visibility(samples, sample_h, list(scene.surfaces), cfg, scene.az_range, scene.el_range)
    unobserved = bool(safe and hidden.mean() >= cfg.unobserved_fraction)
    if not safe:
        status, reason = "blocked", f"{count} points inside the ADA box (limit {cfg.max_box_points})"
    elif unobserved:
        status = "unobserved"
        reason = f"{hidden.mean():.0%} of the ADA box hidden from the camera; counted free"
    else:
        status, reason = "safe", f"{count} points inside the ADA box (limit {cfg.max_box_points})"
    basis = view.basis
    pos3 = q[0] * basis[0] + q[1] * basis[1] - cfg.camera_height * basis[2]
    return DockingLocation(
        position=pos3, ground=q.copy(), yaw=float(np.arctan2(inward[0], inward[1])), structure_id=structure_id,
        shape=shape, edge=cand.edge, anchored=cand.anchored, points_in_box=count, safe=safe,
        unobserved=unobserved, status=status, reason=reason,
    )


def _visibility(samples: FloatArray, sample_h: FloatArray, structures_geo: list[tuple[FloatArray, float]],
                cfg: DockingConfig, az_range: tuple[float, float], el_range: tuple[float, float]) -> BoolArray:
    """Which box sample points (ground coords + height) are hidden: behind a surface or outside the view."""
    hidden = np.zeros(len(samples), dtype=bool)
    cam_h = cfg.camera_height
    for hull, height in structures_geo:
        below = sample_h < height
        if not below.any():
            continue
        frac = (cam_h - height) / (cam_h - sample_h[below])  # where the ray crosses the surface height
        cross = samples[below] * frac[:, None]
        hidden[np.flatnonzero(below)] |= points_in_convex_polygon(cross, hull)
    az = np.arctan2(samples[:, 0], samples[:, 1])
    el = np.arctan2(cam_h - sample_h, np.linalg.norm(samples, axis=1))
    hidden |= (az < az_range[0]) | (az > az_range[1]) | (el < el_range[0]) | (el > el_range[1])
    return hidden


class RangeImage:
    """The cloud's nearest return per angular cell, seen from the camera (the origin).

    Directions are (azimuth, elevation) in the ground basis of `detect_docking`: azimuth about up,
    elevation above the horizontal. Cells of `cell_deg`; a cell without a return holds +inf.
    """

    def __init__(self, ground: FloatArray, rel_height: FloatArray, cell_deg: float) -> None:
        self.cell = float(np.radians(cell_deg))
        self.n_az = int(np.ceil(2 * np.pi / self.cell))
        self.n_el = int(np.ceil(np.pi / self.cell)) + 1
        self.grid: FloatArray = np.full((self.n_az, self.n_el), np.inf)
        if len(ground):
            ia, ie, r = self._cells(ground, rel_height)
            np.minimum.at(self.grid, (ia, ie), r)

    def _cells(self, ground: FloatArray, rel_height: FloatArray) -> tuple[IntArray, IntArray, FloatArray]:
        horiz = np.hypot(ground[:, 0], ground[:, 1])
        az = np.arctan2(ground[:, 0], ground[:, 1])
        el = np.arctan2(rel_height, horiz)
        ia = np.clip(((az + np.pi) / self.cell).astype(np.int64), 0, self.n_az - 1)
        ie = np.clip(((el + np.pi / 2) / self.cell).astype(np.int64), 0, self.n_el - 1)
        return ia, ie, np.hypot(horiz, rel_height)

    def hidden(self, ground: FloatArray, rel_height: FloatArray, margin: float) -> BoolArray:
        """Whether each point is unseen: no return along its ray, or a return nearer than it by > margin."""
        ia, ie, r = self._cells(ground, rel_height)
        nearest = self.grid[ia, ie]
        return ~np.isfinite(nearest) | (nearest < r - margin)


def detect_docking(xyz: FloatArray, cfg: DockingConfig | None = None) -> DockingResult:
    """Docking locations in one cloud (module docstring; dissertation §5.2): the steps above, composed.

    Args:
        xyz: (N, 3) finite points in a camera frame whose up axis is `cfg.up_axis`.
        cfg: parameters.

    Returns:
        Structures and evaluated locations (empty when no surface qualifies; `DockingResult.why` says why).
    """
    cfg = cfg or DockingConfig()
    view = ground_view(xyz, cfg)
    seeds = np.random.SeedSequence(cfg.seed).spawn(2)
    high_all, high = upward_points(view, cfg)
    planes = surface_planes(view, high, cfg, seed=int(seeds[0].generate_state(1)[0]))
    regions = surface_regions(view, high_all, high, planes, cfg)
    child = seeds[1].spawn(max(len(regions), 1))
    shapes = [classify_surface(view.ground[r.indices], cfg, child[k]) for k, r in enumerate(regions)]
    scene = clearance_scene(view, [(s.hull, r.height) for r, s in zip(regions, shapes, strict=True)], cfg)
    structures: list[Structure] = []
    locations: list[DockingLocation] = []
    for k, (region, shape) in enumerate(zip(regions, shapes, strict=True)):
        anchors = surface_objects(view, region, shape, cfg)
        structures.append(Structure(
            id=k, shape=shape.shape, height=region.height, n_points=int(len(region.indices)), hull=shape.hull,
            corners=shape.corners, center=np.asarray(shape.center), radius=shape.radius,
            circle_support=float(shape.support), n_objects=len(anchors),
        ))
        locations += [evaluate_candidate(c, scene, view, k, shape.shape, cfg)
                      for c in surface_candidates(shape, anchors, cfg)]
    why = "" if locations else _why_nothing(view.height, high_all, high, planes, regions, structures, cfg)
    return DockingResult(structures=structures, locations=locations, n_points=int(len(view.xyz)), why=why)


def _why_nothing(height: FloatArray, high_all: IntArray, high: IntArray, planes: list[HorizontalPlane],
                 regions: list[SurfaceRegion], structures: list[Structure], cfg: DockingConfig) -> str:
    """Which step of `detect_docking` found nothing, with its numbers."""
    pose = f"camera {cfg.camera_height:.2f} m up, up axis {_fmt_vec(cfg.up_axis)}"
    if not len(height):
        return "the cloud has no points"
    if not len(high_all):
        return (f"no point is 28 in ({cfg.min_height:.2f} m) or more above the ground ({pose}; highest point "
                f"{float(np.max(height)):.2f} m above the ground)")
    if not planes:
        return (f"no horizontal plane of at least {cfg.min_points} points 28 in or more above the ground ({pose}; "
                f"{len(high_all)} points that high, {len(high)} of them on upward-facing surfaces)")
    if not regions:
        heights = ", ".join(f"{pl.height:.2f}" for pl in planes)
        return (f"horizontal plane(s) at {heights} m above the ground, but no region of at least {cfg.min_points} "
                f"points and {cfg.min_surface_width} m width ({pose})")
    return (f"{len(structures)} surface(s) but no candidate location: no edge long enough for the ADA box "
            f"({cfg.box_width:.2f} m) plus corner clearances")


def _fmt_vec(v: object) -> str:
    return "[" + ", ".join(f"{float(x):.3f}" for x in np.asarray(v, dtype=float)) + "]"


@dataclass(frozen=True)
class GroundEstimate:
    """The camera's pose relative to the ground, estimated from the cloud itself (`estimate_ground`).

    Attributes:
        kind: "floor" (the floor is in view: `camera_height` and `up_axis` come from it), "table_top" (only
            a table top is in view: `up_axis` from it, no camera height) or "none" (no horizontal plane).
        camera_height: the camera's height above the floor (m; NaN unless kind is "floor").
        up_axis: up in the cloud's frame (unit; NaN when kind is "none").
        tilt_deg: angle between `up_axis` and the configured `DockingConfig.up_axis` (a level camera's).
        planes: the horizontal planes found, lowest first: distance below the camera (m), voxels.
        reason: one sentence saying what was found and how it was decided.
    """

    kind: str
    camera_height: float
    up_axis: FloatArray
    tilt_deg: float
    planes: list[dict[str, float]]
    reason: str


PARALLEL_DEG = 10.0
"""Planes whose normals are within this angle are one family (floor and table tops are parallel)."""
MIN_SEPARATION = 0.3
"""Two parallel planes this far apart (m) with the camera above both are a floor and a surface on it."""


@dataclass(frozen=True)
class GroundPlane:
    """A large plane of `estimate_ground`, seen from the camera (the origin).

    Attributes:
        normal: (3,) unit normal, oriented toward the camera.
        distance: the camera's distance to the plane (m): its height above it.
        voxels: inlier voxels.
    """

    normal: FloatArray
    distance: float
    voxels: int


def ground_planes(pts: FloatArray, cfg: DockingConfig) -> list[GroundPlane]:
    """Step 1 of `estimate_ground`: up to six planes by sequential RANSAC on a `ground_voxel` grid.

    Each holds ≥ `ground_min_points` voxels (the search stops at the first smaller one), in RANSAC order
    (largest first); planes through the camera (within 0.1 m) have no side and are left out.
    """
    vox, _ = voxel_downsample(pts, cfg.ground_voxel)
    threshold = max(cfg.plane_threshold, cfg.ground_voxel)
    found: list[GroundPlane] = []
    rest = vox
    for ss in np.random.SeedSequence([cfg.seed, 5]).spawn(6):
        if len(rest) < cfg.ground_min_points:
            break
        fit = ransac_plane(rest, threshold, seed=ss)
        if fit is None or len(fit.inliers) < cfg.ground_min_points:
            break
        n, d = fit.coefficients[:3].copy(), float(fit.coefficients[3])
        if d < 0:
            n, d = -n, -d
        if d > 0.1:  # a plane through the camera has no side
            found.append(GroundPlane(normal=n / np.linalg.norm(n), distance=d, voxels=int(len(fit.inliers))))
        rest = np.delete(rest, fit.inliers, axis=0)
    return found


def plane_families(planes: list[GroundPlane]) -> list[list[int]]:
    """Step 2a: indices of planes whose normals agree within `PARALLEL_DEG` (greedy, largest first)."""
    families: list[list[int]] = []
    for i, plane in enumerate(planes):
        for fam in families:
            if float(plane.normal @ planes[fam[0]].normal) >= np.cos(np.radians(PARALLEL_DEG)):
                fam.append(i)
                break
        else:
            families.append([i])
    return families


def refit_plane(pts: FloatArray, plane: GroundPlane, threshold: float, rounds: int = 3) -> GroundPlane:
    """Step 2c: the plane refitted on the full cloud (total least squares of its inliers), `rounds` times."""
    low_n, low_d = plane.normal, plane.distance
    for _ in range(rounds):
        near = np.abs(pts @ low_n + low_d) <= threshold
        if np.count_nonzero(near) < 3:
            break
        refit = lsq_plane(pts[near])
        sign = 1.0 if refit[3] >= 0 else -1.0
        norm = np.linalg.norm(refit[:3])
        low_n, low_d = sign * refit[:3] / norm, float(sign * float(refit[3]) / norm)
    return GroundPlane(normal=low_n, distance=low_d, voxels=plane.voxels)


def estimate_ground(xyz: FloatArray, cfg: DockingConfig | None = None) -> GroundEstimate:
    """Estimate the camera's height above the floor and its up axis from the planes in the cloud.

    1. Up to six large planes by sequential RANSAC on a `ground_voxel` grid (≥ `ground_min_points`
       voxels each), each normal oriented toward the camera (the origin): then the camera's distance to
       the plane is its height above it.
    2. Planes whose normals agree within 10° form a family. A family with two planes at least 0.3 m
       apart is horizontal — a floor and a surface standing on it — whatever the frame's axes (the lowest
       one is the floor). Otherwise the largest family within `ground_max_tilt_deg` of the configured
       up axis is horizontal (a single plane: a walls' normal is ~90° from up).
    3. A lone horizontal plane is the floor unless points lie below it (nothing in view is lower than
       the floor) or it is closer than `ground_min_camera_height` below the camera; then it is a table
       top, which gives the up axis but not the camera's height above the floor.

    Args:
        xyz: (N, 3) points in the camera frame.
        cfg: options (`ground_*`, `up_axis` as the prior, `plane_threshold`, `seed`).

    Returns:
        The `GroundEstimate`.
    """
    cfg = cfg or DockingConfig()
    pts = np.asarray(xyz, dtype=np.float64)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    prior = np.asarray(cfg.up_axis, dtype=np.float64)
    prior = prior / np.linalg.norm(prior)
    nan3 = np.full(3, np.nan)
    if len(pts) < 3:
        return GroundEstimate("none", float("nan"), nan3, float("nan"), [], "the cloud has fewer than 3 points")
    threshold = max(cfg.plane_threshold, cfg.ground_voxel)
    found = ground_planes(pts, cfg)
    families = plane_families(found)

    def spread(fam: list[int]) -> float:
        ds = [found[i].distance for i in fam]
        return max(ds) - min(ds)

    def size(fam: list[int]) -> int:
        return sum(found[i].voxels for i in fam)

    stacked = [f for f in families if spread(f) >= MIN_SEPARATION]
    level = [f for f in families
             if float(found[f[0]].normal @ prior) >= np.cos(np.radians(cfg.ground_max_tilt_deg))]
    if stacked:
        fam, how = max(stacked, key=size), "two parallel planes {sep:.2f} m apart: the lower is the floor"
    elif level:
        fam, how = max(level, key=size), ""
    else:
        summary = "; ".join(f"normal {_fmt_vec(p.normal)} at {p.distance:.2f} m ({p.voxels} voxels)"
                            for p in found) or "none"
        return GroundEstimate("none", float("nan"), nan3, float("nan"), [],
                              f"no horizontal plane: no plane within {cfg.ground_max_tilt_deg:g}° of up "
                              f"{_fmt_vec(prior)} and no two parallel planes {MIN_SEPARATION} m apart "
                              f"(planes: {summary})")
    fam = sorted(fam, key=lambda i: -found[i].distance)  # lowest (farthest below the camera) first
    found[fam[0]] = refit_plane(pts, found[fam[0]], threshold)
    low_n, low_d = found[fam[0]].normal, found[fam[0]].distance
    planes: list[dict[str, float]] = [{"below_camera_m": round(found[i].distance, 4), "voxels": found[i].voxels}
                                      for i in fam]
    up = low_n
    tilt = float(np.degrees(np.arccos(np.clip(up @ prior, -1.0, 1.0))))
    if stacked:
        others = ", ".join(f"{low_d - found[i].distance:.2f}" for i in fam[1:]
                           if low_d - found[i].distance >= MIN_SEPARATION)
        reason = how.format(sep=spread(fam))
        return GroundEstimate("floor", low_d, up, tilt, planes,
                              f"floor {low_d:.2f} m below the camera ({reason}; horizontal plane(s) {others} m "
                              f"above the floor)")
    below = int(np.count_nonzero(pts @ up + low_d < -3 * threshold))
    if below >= max(50, int(0.005 * len(pts))):
        return GroundEstimate("table_top", float("nan"), up, tilt, planes,
                              f"only a table top in view: the one horizontal plane, {low_d:.2f} m below the camera, "
                              f"has {below} points below it, so it is not the floor")
    if low_d < cfg.ground_min_camera_height:
        return GroundEstimate("table_top", float("nan"), up, tilt, planes,
                              f"only a table top in view: the one horizontal plane is {low_d:.2f} m below the camera "
                              f"(a floor would be at least ground_min_camera_height = "
                              f"{cfg.ground_min_camera_height} m)")
    return GroundEstimate("floor", low_d, up, tilt, planes,
                          f"floor {low_d:.2f} m below the camera (the lowest horizontal plane, nothing below it)")


def _merge_parts(parts: list[IntArray], ground: FloatArray, cfg: DockingConfig) -> list[IntArray]:
    """Re-join pieces of one surface cut apart by the occlusion shadows of objects standing on it.

    Two pieces of the same plane merge when their hulls fill at least `region_merge_fill` of the
    minimum-area rectangle around both (two halves of a table do; two tables a metre apart do not).
    """
    items = [(p, convex_hull_2d(ground[p])) for p in parts]
    merged = True
    while merged and len(items) > 1:
        merged = False
        best = (cfg.region_merge_fill, -1, -1)
        for i in range(len(items)):
            for j in range(i + 1, len(items)):
                hi, hj = items[i][1], items[j][1]
                if len(hi) < 3 or len(hj) < 3:
                    continue
                rect = min_area_rectangle(np.vstack([hi, hj]))
                fill = (polygon_area(hi) + polygon_area(hj)) / max(rect.size[0] * rect.size[1], 1e-12)
                if fill >= best[0]:
                    best = (fill, i, j)
        if best[1] >= 0:
            _, i, j = best
            p = np.concatenate([items[i][0], items[j][0]])
            items = [it for k, it in enumerate(items) if k not in (i, j)] + [(p, convex_hull_2d(ground[p]))]
            merged = True
    return sorted((p for p, _ in items), key=len, reverse=True)


def _inward(corners: FloatArray, e: int) -> FloatArray:
    """Inward normal of edge e of a counter-clockwise rectangle."""
    a, b = corners[e], corners[(e + 1) % 4]
    d = (b - a) / np.linalg.norm(b - a)
    n = np.array([-d[1], d[0]])
    centre = corners.mean(axis=0)
    return n if (centre - a) @ n > 0 else -n


def _box_samples(foot: FloatArray, cfg: DockingConfig, k: int = 4) -> tuple[FloatArray, FloatArray]:
    """A k × k × k grid of points inside the ADA box (ground coords, heights)."""
    s = (np.arange(k) + 0.5) / k
    a, b, d = foot[0], foot[1], foot[3]
    g = a[None, None] + s[:, None, None] * (b - a) + s[None, :, None] * (d - a)
    g = g.reshape(-1, 2)
    hs = cfg.floor_margin + s * (cfg.box_height - cfg.floor_margin)
    return np.repeat(g, k, axis=0), np.tile(hs, len(g))


# --------------------------------------------------------------------------------------------
# scoring against ground truth (Table 5.3)


@dataclass(frozen=True)
class DockingMatch:
    """Outcome of one true candidate or one unmatched detection.

    Attributes:
        truth_safe: ground truth (None for a detection with no true candidate).
        predicted_safe: detector's decision (False when no detection matched the candidate).
        outcome: "TP", "FP", "TN", "FN", or "excluded" (matched to, or being, a detection flagged
            unobserved, left out of the score as in the source).
        distance: distance to the matched detection (m), NaN when unmatched.
    """

    truth_safe: bool | None
    predicted_safe: bool
    outcome: str
    distance: float


def match_locations(
    truth_ground: FloatArray,
    truth_yaw: FloatArray,
    truth_safe: BoolArray,
    det_ground: FloatArray,
    det_yaw: FloatArray,
    det_safe: BoolArray,
    *,
    tolerance: float = 0.2,
    yaw_tolerance_deg: float = 45.0,
    det_unobserved: BoolArray | None = None,
    exclude_unobserved: bool = True,
) -> list[DockingMatch]:
    """Match detected locations to true candidates and classify each (TP/FP/TN/FN).

    Pairs are matched greedily by increasing distance (each used once) when closer than
    `tolerance` and with headings within `yaw_tolerance_deg`. A true candidate without a match is
    predicted "not a docking location" (FN when it is safe, TN when blocked); a detection without a
    candidate that is declared safe is an FP (a blocked one is not counted).

    Unobserved locations (the detector's ``unobserved`` flag: the ADA box mostly hidden from the camera,
    e.g. under a far side behind the table top) are left out of the score, as in the source
    (`exclude_unobserved`, default): a true candidate matched to one, and an unmatched one, get the
    outcome "excluded". With ``exclude_unobserved=False`` they are scored as the safe locations the
    detector declares them (the stricter score: a blocked far side becomes an FP).

    Args:
        truth_ground: (T, 2) true positions (ground coordinates of the same frame as the detections).
        truth_yaw: (T,) true headings (rad).
        truth_safe: (T,) bool.
        det_ground: (D, 2) detected positions.
        det_yaw: (D,) detected headings.
        det_safe: (D,) bool (unobserved locations count as safe).
        tolerance: matching distance (m).
        yaw_tolerance_deg: matching heading difference.
        det_unobserved: (D,) bool, the detections flagged unobserved (None: none is).
        exclude_unobserved: leave unobserved detections out of the score (see above).

    Returns:
        One entry per true candidate, then one per unmatched safe detection.
    """
    tg = np.asarray(truth_ground, dtype=np.float64).reshape(-1, 2)
    dg = np.asarray(det_ground, dtype=np.float64).reshape(-1, 2)
    ts, ds = np.asarray(truth_safe, dtype=bool), np.asarray(det_safe, dtype=bool)
    du = np.zeros(len(dg), dtype=bool) if det_unobserved is None else np.asarray(det_unobserved, dtype=bool)
    skip = du if exclude_unobserved else np.zeros(len(dg), dtype=bool)
    used_t, used_d = np.zeros(len(tg), dtype=bool), np.zeros(len(dg), dtype=bool)
    pairs: dict[int, tuple[int, float]] = {}
    if len(tg) and len(dg):
        dist = np.linalg.norm(tg[:, None] - dg[None], axis=2)
        dyaw = np.abs((np.asarray(truth_yaw)[:, None] - np.asarray(det_yaw)[None] + np.pi) % (2 * np.pi) - np.pi)
        ok = (dist <= tolerance) & (dyaw <= np.radians(yaw_tolerance_deg))
        for flat in np.argsort(np.where(ok, dist, np.inf), axis=None):
            i, j = divmod(int(flat), len(dg))
            if not ok[i, j]:
                break
            if used_t[i] or used_d[j]:
                continue
            used_t[i] = used_d[j] = True
            pairs[i] = (j, float(dist[i, j]))
    out = []
    for i in range(len(tg)):
        j, d = pairs.get(i, (-1, float("nan")))
        pred = bool(ds[j]) if j >= 0 else False
        outcome = ("TP" if pred else "FN") if ts[i] else ("FP" if pred else "TN")
        if j >= 0 and skip[j]:
            outcome = "excluded"
        out.append(DockingMatch(truth_safe=bool(ts[i]), predicted_safe=pred, outcome=outcome, distance=d))
    for extra in np.flatnonzero(~used_d & ds):
        out.append(DockingMatch(truth_safe=None, predicted_safe=True, outcome="excluded" if skip[extra] else "FP",
                                distance=float("nan")))
    return out
