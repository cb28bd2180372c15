"""RANSAC planes (DESIGN §5): one plane (optionally constrained to an axis) and horizontal planes one by one.

Seeded and deterministic for a given seed; used by the table-top segmentation (`segment.segment_scene`)
and the docking detector (`docking`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sa_cli.algorithms.perception.cloud import dot3
from sa_cli.data import FloatArray, IntArray

__all__ = ["HorizontalPlane", "PlaneFit", "horizontal_planes", "lsq_plane", "ransac_plane"]



@dataclass(frozen=True)
class PlaneFit:
    """A plane n·p + d = 0 (unit n) with its inliers.

    Attributes:
        coefficients: (a, b, c, d) with (a, b, c) unit length.
        inliers: indices (into the points given) within the threshold after the least-squares refit.
        iterations: RANSAC hypotheses drawn.
        rms: root-mean-square point-to-plane distance of the inliers.
    """

    coefficients: FloatArray
    inliers: IntArray
    iterations: int
    rms: float

    @property
    def normal(self) -> FloatArray:
        """Unit normal (a, b, c)."""
        return self.coefficients[:3]


def lsq_plane(points: FloatArray) -> FloatArray:
    """Total-least-squares plane (a, b, c, d): normal = smallest singular vector of the centred points."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    n = vt[-1]
    return np.append(n, -n @ centre)


_lsq_plane = lsq_plane  # the earlier private name


def adaptive_budget(budget: int, drawn: int, inlier_ratio: float, probability: float, sample_size: int = 3) -> int:
    """The RANSAC iteration budget after a better model: ``k = log(1 − p) / log(1 − w^s)`` (Fischler & Bolles),
    w the best inlier ratio so far and s the points per hypothesis; `drawn` when every point is an inlier, the
    old `budget` when none is."""
    if inlier_ratio >= 1.0:
        return drawn
    if inlier_ratio > 0:
        return int(np.ceil(np.log(1 - probability) / np.log(1 - inlier_ratio**sample_size)))
    return budget


def ransac_plane(
    xyz: FloatArray,
    threshold: float,
    *,
    seed: int | np.random.SeedSequence = 0,
    max_iterations: int = 1000,
    probability: float = 0.999,
    axis: FloatArray | None = None,
    max_angle_deg: float = 90.0,
    score_sample: int = 40000,
    batch: int = 64,
    refits: int = 2,
) -> PlaneFit | None:
    """RANSAC plane with an adaptive iteration count and a least-squares refit.

    Hypotheses (3 random points) are drawn in batches and scored on a fixed random subset of at
    most `score_sample` points; the iteration budget is updated after each batch with
    ``k = log(1 − p) / log(1 − w³)`` (Fischler & Bolles), w the best inlier ratio so far. The best
    plane is refitted by total least squares on its inliers over all points (`refits` times).

    Args:
        xyz: (N, 3) points.
        threshold: inlier distance (m).
        seed: RNG seed.
        max_iterations: hard cap on hypotheses.
        probability: wanted probability of drawing at least one all-inlier sample.
        axis: optional (3,) direction; hypotheses whose normal is more than `max_angle_deg` from
            ±axis are rejected (and so is a refit that tilts past it).
        max_angle_deg: the angle bound for `axis`.
        score_sample: size of the scoring subset.
        batch: hypotheses per vectorized batch.
        refits: least-squares refit rounds.

    Returns:
        The plane, or None when there are fewer than 3 points or no admissible hypothesis.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    n = len(xyz)
    if n < 3:
        return None
    rng = np.random.default_rng(seed)
    sub = xyz if n <= score_sample else xyz[rng.choice(n, score_sample, replace=False)]
    ax = None if axis is None else np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    cos_min = np.cos(np.radians(max_angle_deg))
    best_count, best_plane = -1, None
    budget, drawn = max_iterations, 0
    while drawn < min(budget, max_iterations):
        m = min(batch, max_iterations - drawn)
        idx = rng.integers(0, n, size=(m, 3))
        a, b, c = xyz[idx[:, 0]], xyz[idx[:, 1]], xyz[idx[:, 2]]
        nrm = np.cross(b - a, c - a)
        length = np.linalg.norm(nrm, axis=1)
        ok = length > 1e-12
        nrm[ok] /= length[ok, None]
        if ax is not None:
            ok &= np.abs(nrm @ ax) >= cos_min
        drawn += m
        if not ok.any():
            continue
        nrm, a = nrm[ok], a[ok]
        d = -np.einsum("ij,ij->i", nrm, a)
        counts = (np.abs(np.einsum("ij,kj->ik", sub, nrm) + d) <= threshold).sum(axis=0)
        k = int(np.argmax(counts))
        if counts[k] > best_count:
            best_count, best_plane = int(counts[k]), np.append(nrm[k], d[k])
            budget = adaptive_budget(budget, drawn, best_count / len(sub), probability)
    if best_plane is None:
        return None
    plane = best_plane
    inl = np.flatnonzero(np.abs(dot3(xyz, plane[:3]) + plane[3]) <= threshold)
    for _ in range(refits):
        if len(inl) < 3:
            break
        cand = lsq_plane(xyz[inl])
        if ax is not None and abs(cand[:3] @ ax) < cos_min:
            break
        new = np.flatnonzero(np.abs(dot3(xyz, cand[:3]) + cand[3]) <= threshold)
        if len(new) < len(inl) * 0.9:
            break
        plane, inl = cand, new
    if ax is not None and plane[:3] @ ax < 0:
        plane = -plane
    dist = xyz[inl] @ plane[:3] + plane[3]
    rms = float(np.sqrt(np.mean(dist**2))) if len(inl) else 0.0
    return PlaneFit(coefficients=plane, inliers=inl, iterations=drawn, rms=rms)


@dataclass(frozen=True)
class HorizontalPlane:
    """A plane perpendicular to the up axis, with its height above the ground.

    Attributes:
        coefficients: (a, b, c, d), normal pointing up.
        inliers: indices into the cloud given to `horizontal_planes`.
        height: height above the ground (m) = camera_height − d.
    """

    coefficients: FloatArray
    inliers: IntArray
    height: float


def horizontal_planes(
    xyz: FloatArray,
    *,
    up: FloatArray,
    camera_height: float,
    threshold: float,
    min_points: int,
    max_angle_deg: float = 10.0,
    min_height: float | None = None,
    max_planes: int = 8,
    seed: int = 0,
) -> list[HorizontalPlane]:
    """Extract horizontal planes one after another (RANSAC constrained to the up axis).

    Inliers of each plane are removed before the next search; the search stops at the first plane
    with fewer than `min_points` inliers. Heights use the camera's height above the ground and the
    up axis in the cloud's frame: height(p) = camera_height + p·up.

    Args:
        xyz: (N, 3) points in the camera frame.
        up: (3,) up direction in the camera frame (``(0, -1, 0)`` for a level optical frame).
        camera_height: camera height above the ground (m).
        threshold: RANSAC inlier distance (m).
        min_points: minimum inliers of a plane (η).
        max_angle_deg: maximum tilt of a plane's normal from `up`.
        min_height: keep only planes at least this high (τ); None keeps all.
        max_planes: stop after this many planes.
        seed: RNG seed (child seeds per plane).

    Returns:
        The planes kept, in extraction order.
    """
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    remaining = np.arange(len(xyz))
    seeds = np.random.SeedSequence(seed).spawn(max_planes)
    out: list[HorizontalPlane] = []
    for k in range(max_planes):
        if len(remaining) < min_points:
            break
        fit = ransac_plane(xyz[remaining], threshold, seed=seeds[k], axis=up, max_angle_deg=max_angle_deg)
        if fit is None or len(fit.inliers) < min_points:
            break
        inl = remaining[fit.inliers]
        coeff = fit.coefficients
        height = camera_height - float(coeff[3]) / float(coeff[:3] @ up)
        if min_height is None or height >= min_height:
            out.append(HorizontalPlane(coefficients=coeff, inliers=inl, height=height))
        mask = np.ones(len(remaining), dtype=bool)
        mask[fit.inliers] = False
        remaining = remaining[mask]
    return out
