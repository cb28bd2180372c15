"""2-D geometry (DESIGN §5): convex hulls, polygons, minimum-area rectangles and circle fits (Hough, RANSAC).

Plain numpy plus scipy's Qhull (`ConvexHull`); the circle fits are seeded and deterministic. Used by the
segmentation, the docking detector, the grasp planner and the ground-truth scenes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from sa_cli.algorithms.perception.ransac import adaptive_budget
from sa_cli.data import BoolArray, FloatArray, IntArray

__all__ = [
    "Circle",
    "Rectangle",
    "convex_hull_2d",
    "hough_circle",
    "min_area_rectangle",
    "points_in_convex_polygon",
    "polygon_area",
    "ransac_circle",
    "sample_polygon",
]



def convex_hull_2d(points: FloatArray) -> FloatArray:
    """Convex hull vertices of 2-D points, counter-clockwise (scipy/Qhull).

    Returns:
        (H, 2) vertices; the input itself when fewer than 3 points or degenerate.
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) < 3:
        return points.copy()
    try:
        hull = ConvexHull(points)
    except QhullError:
        return points[[np.argmin(points[:, 0]), np.argmax(points[:, 0])]]
    vertices: FloatArray = points[hull.vertices]
    return vertices


def polygon_area(vertices: FloatArray) -> float:
    """Area of a simple polygon (shoelace formula)."""
    x, y = vertices[:, 0], vertices[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def points_in_convex_polygon(points: FloatArray, vertices: FloatArray, margin: float = 0.0) -> BoolArray:
    """Which 2-D points lie inside a counter-clockwise convex polygon (grown by `margin`).

    Returns:
        (N,) bool.
    """
    inside = np.ones(len(points), dtype=bool)
    nv = len(vertices)
    if nv < 3:
        return np.zeros(len(points), dtype=bool)
    for i in range(nv):
        a, b = vertices[i], vertices[(i + 1) % nv]
        edge = b - a
        length = np.hypot(*edge)
        if length == 0:
            continue
        cross = (edge[0] * (points[:, 1] - a[1]) - edge[1] * (points[:, 0] - a[0])) / length
        inside &= cross >= -margin
    return inside


@dataclass(frozen=True)
class Rectangle:
    """A rotated rectangle.

    Attributes:
        center: (2,) centre.
        size: (length, width) along the rectangle's own axes, length ≥ width.
        angle: direction of the long axis (rad, in (−π/2, π/2]).
        corners: (4, 2) corners counter-clockwise.
    """

    center: FloatArray
    size: tuple[float, float]
    angle: float
    corners: FloatArray


def min_area_rectangle(points: FloatArray) -> Rectangle:
    """Minimum-area enclosing rectangle (rotating calipers over the convex hull's edge directions).

    Raises:
        ValueError: fewer than 3 distinct points.
    """
    hull = convex_hull_2d(points)
    if len(hull) < 3:
        raise ValueError("need at least 3 non-collinear points")
    edges = np.roll(hull, -1, axis=0) - hull
    angles = np.unique(np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2))
    cos, sin = np.cos(angles), np.sin(angles)
    # rotate hull by -angle: x' = x cos + y sin, y' = -x sin + y cos
    xr = hull[:, 0][None] * cos[:, None] + hull[:, 1][None] * sin[:, None]
    yr = -hull[:, 0][None] * sin[:, None] + hull[:, 1][None] * cos[:, None]
    area = (xr.max(1) - xr.min(1)) * (yr.max(1) - yr.min(1))
    k = int(np.argmin(area))
    x0, x1, y0, y1 = xr[k].min(), xr[k].max(), yr[k].min(), yr[k].max()
    c, s = cos[k], sin[k]
    local = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    corners = np.stack([local[:, 0] * c - local[:, 1] * s, local[:, 0] * s + local[:, 1] * c], axis=1)
    centre = corners.mean(axis=0)
    w, h = x1 - x0, y1 - y0
    theta = float(angles[k]) if w >= h else float(angles[k]) + np.pi / 2
    theta = (theta + np.pi / 2) % np.pi - np.pi / 2
    return Rectangle(center=centre, size=(float(max(w, h)), float(min(w, h))), angle=theta, corners=corners)


def sample_polygon(vertices: FloatArray, step: float) -> FloatArray:
    """Points every `step` along a closed polygon's boundary."""
    out = []
    nv = len(vertices)
    for i in range(nv):
        a, b = vertices[i], vertices[(i + 1) % nv]
        length = float(np.hypot(*(b - a)))
        k = max(int(np.ceil(length / step)), 1)
        t = np.arange(k) / k
        out.append(a + t[:, None] * (b - a))
    return np.concatenate(out) if out else np.zeros((0, 2))


@dataclass(frozen=True)
class Circle:
    """A circle fit.

    Attributes:
        center: (2,) centre.
        radius: radius.
        support: fraction of the evidence (boundary cells / points) within tolerance of the circle.
        inliers: indices of supporting points (RANSAC) or empty (Hough).
        coverage: fraction of the circle's circumference cells that voted (Hough; NaN for RANSAC).
    """

    center: FloatArray
    radius: float
    support: float
    inliers: IntArray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    coverage: float = float("nan")


def hough_circle(
    points: FloatArray,
    *,
    cell: float,
    r_min: float,
    r_max: float,
    tolerance_cells: float = 1.5,
) -> Circle | None:
    """Circular Hough transform on a 2-D occupancy grid of boundary points.

    The points (e.g. a convex hull's outline sampled every cell) are rasterized on a grid of
    `cell`; each occupied cell votes, for every radius r in [r_min, r_max] (step one cell), for the
    centres on a circle of radius r around it. The best (centre, r) maximizes votes normalized by
    the circumference in cells. `support` is the fraction of occupied cells whose distance to the
    best circle is within `tolerance_cells`; `coverage` the fraction of the best circle's
    circumference that has an occupied cell within one cell (1 for a complete circle).

    Args:
        points: (N, 2) boundary points.
        cell: grid cell (m).
        r_min: smallest radius (m).
        r_max: largest radius (m).
        tolerance_cells: distance (in cells) counted as on the circle for `support`.

    Returns:
        The best circle or None when there are no points or no radius in range.
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0 or r_max < r_min or r_max <= 0:
        return None
    lo = points.min(axis=0) - r_max - cell
    ij = np.unique(np.floor((points - lo) / cell).astype(np.int64), axis=0)
    dims = np.floor((points.max(axis=0) + r_max + cell - lo) / cell).astype(np.int64) + 1
    radii = np.arange(max(r_min, cell), r_max + 0.5 * cell, cell)
    if len(radii) == 0:
        return None
    best = (-1.0, 0.0, 0, 0)
    for r in radii:
        rc = r / cell
        n_ang = max(int(np.ceil(2 * np.pi * rc)), 8)
        ang = np.arange(n_ang) * (2 * np.pi / n_ang)
        off = np.unique(np.round(np.stack([rc * np.cos(ang), rc * np.sin(ang)], 1)).astype(np.int64), axis=0)
        cand = (ij[:, None, :] + off[None]).reshape(-1, 2)
        ok = (cand[:, 0] >= 0) & (cand[:, 1] >= 0) & (cand[:, 0] < dims[0]) & (cand[:, 1] < dims[1])
        flat = cand[ok, 0] * dims[1] + cand[ok, 1]
        votes = np.bincount(flat, minlength=int(dims[0] * dims[1]))
        k = int(np.argmax(votes))
        score = votes[k] / len(off)
        if score > best[0]:
            best = (float(score), float(r), k // int(dims[1]), k % int(dims[1]))
    _, r, ci, cj = best
    centre = lo + (np.array([ci, cj]) + 0.5) * cell
    cells = lo + (ij + 0.5) * cell
    dist = np.abs(np.linalg.norm(cells - centre, axis=1) - r)
    support = float(np.mean(dist <= tolerance_cells * cell))
    # coverage: share of points along the circle with an occupied cell within one cell of them
    occ = np.zeros((int(dims[0]) + 2, int(dims[1]) + 2), dtype=bool)
    occ[ij[:, 0] + 1, ij[:, 1] + 1] = True
    grown = occ.copy()
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            grown[1:-1, 1:-1] |= occ[1 + di: occ.shape[0] - 1 + di, 1 + dj: occ.shape[1] - 1 + dj]
    n_ang = max(int(np.ceil(2 * np.pi * r / cell)), 8)
    ang = np.arange(n_ang) * (2 * np.pi / n_ang)
    ring = np.floor((centre + r * np.stack([np.cos(ang), np.sin(ang)], 1) - lo) / cell).astype(np.int64) + 1
    inside = (ring[:, 0] >= 0) & (ring[:, 1] >= 0) & (ring[:, 0] < grown.shape[0]) & (ring[:, 1] < grown.shape[1])
    coverage = float(np.mean(inside & grown[np.clip(ring[:, 0], 0, grown.shape[0] - 1),
                                            np.clip(ring[:, 1], 0, grown.shape[1] - 1)]))
    return Circle(center=centre, radius=r, support=support, coverage=coverage)


def _circle_lsq(points: FloatArray) -> tuple[FloatArray, float]:
    """Algebraic (Kåsa) least-squares circle."""
    a = np.column_stack([points, np.ones(len(points))])
    b = (points**2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    centre = sol[:2] / 2
    radius = float(np.sqrt(max(sol[2] + centre @ centre, 0.0)))
    return centre, radius


def ransac_circle(
    points: FloatArray,
    threshold: float,
    *,
    seed: int | np.random.SeedSequence = 0,
    max_iterations: int = 500,
    probability: float = 0.999,
    r_min: float = 0.0,
    r_max: float = np.inf,
) -> Circle | None:
    """RANSAC circle on 2-D points (3-point hypotheses, adaptive count), least-squares refit.

    Args:
        points: (N, 2).
        threshold: inlier distance from the circle (m).
        seed: RNG seed.
        max_iterations: hard cap on hypotheses.
        probability: see `ransac.ransac_plane`.
        r_min: reject smaller circles.
        r_max: reject larger circles.

    Returns:
        The circle (support = inlier fraction) or None.
    """
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    if n < 3:
        return None
    rng = np.random.default_rng(seed)
    best_count, best = -1, None
    budget, drawn = max_iterations, 0
    while drawn < min(budget, max_iterations):
        m = min(64, max_iterations - drawn)
        idx = rng.integers(0, n, size=(m, 3))
        p1, p2, p3 = pts[idx[:, 0]], pts[idx[:, 1]], pts[idx[:, 2]]
        drawn += m
        ax, ay = p1[:, 0], p1[:, 1]
        bx, by = p2[:, 0], p2[:, 1]
        cx, cy = p3[:, 0], p3[:, 1]
        den = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by))
        ok = np.abs(den) > 1e-12
        if not ok.any():
            continue
        den = np.where(ok, den, 1.0)
        a2, b2, c2 = ax**2 + ay**2, bx**2 + by**2, cx**2 + cy**2
        ux = (a2 * (by - cy) + b2 * (cy - ay) + c2 * (ay - by)) / den
        uy = (a2 * (cx - bx) + b2 * (ax - cx) + c2 * (bx - ax)) / den
        r = np.hypot(ax - ux, ay - uy)
        ok &= (r >= r_min) & (r <= r_max)
        if not ok.any():
            continue
        ux, uy, r = ux[ok], uy[ok], r[ok]
        d = np.abs(np.hypot(pts[:, None, 0] - ux[None], pts[:, None, 1] - uy[None]) - r[None])
        counts = (d <= threshold).sum(axis=0)
        k = int(np.argmax(counts))
        if counts[k] > best_count:
            best_count, best = int(counts[k]), (np.array([ux[k], uy[k]]), float(r[k]))
            budget = adaptive_budget(budget, drawn, best_count / n, probability)
    if best is None:
        return None
    centre, radius = best
    inl = np.flatnonzero(np.abs(np.linalg.norm(pts - centre, axis=1) - radius) <= threshold)
    for _ in range(2):
        if len(inl) < 3:
            break
        c2_, r2_ = _circle_lsq(pts[inl])
        new = np.flatnonzero(np.abs(np.linalg.norm(pts - c2_, axis=1) - r2_) <= threshold)
        if len(new) < len(inl) or not (r_min <= r2_ <= r_max):
            break
        centre, radius, inl = c2_, r2_, new
    return Circle(center=centre, radius=radius, support=len(inl) / n, inliers=inl)
