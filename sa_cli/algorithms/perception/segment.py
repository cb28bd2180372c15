"""Table-top scene segmentation (DESIGN §5.3): Euclidean clusters and `segment_scene`.

`segment_scene` is the table-top pipeline of §5.3 (dominant supporting plane → points above it inside its
hull → Euclidean clusters), with a check that flags clusters that are probably several touching objects.
Everything is numpy/scipy (`cKDTree`, `connected_components`), seeded, and deterministic for a given seed.
The RANSAC planes (`ransac`) and 2-D shapes (`geometry2d`) it builds on are re-exported here, so
`from sa_cli.algorithms.perception.segment import ransac_plane, convex_hull_2d` keeps working.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from sa_cli.algorithms.perception.cloud import dot3, plane_basis, project, voxel_downsample
from sa_cli.algorithms.perception.geometry2d import (
    Circle,
    Rectangle,
    convex_hull_2d,
    hough_circle,
    min_area_rectangle,
    points_in_convex_polygon,
    polygon_area,
    ransac_circle,
    sample_polygon,
)
from sa_cli.algorithms.perception.ransac import (
    HorizontalPlane,
    PlaneFit,
    _lsq_plane,  # noqa: F401  (re-exported under its earlier private name)
    horizontal_planes,
    ransac_plane,
)
from sa_cli.data import FloatArray, IntArray
from sa_cli.errors import ConfigError

__all__ = [
    "Circle",
    "HorizontalPlane",
    "ObjectCluster",
    "PlaneFit",
    "Rectangle",
    "SegmentConfig",
    "Segmentation",
    "convex_hull_2d",
    "euclidean_clusters",
    "horizontal_planes",
    "hough_circle",
    "min_area_rectangle",
    "points_in_convex_polygon",
    "polygon_area",
    "ransac_circle",
    "ransac_plane",
    "sample_polygon",
    "segment_scene",
]

# --------------------------------------------------------------------------------------------
# Euclidean clustering


def euclidean_clusters(
    xyz: FloatArray,
    tolerance: float,
    *,
    min_size: int = 1,
    max_size: int | None = None,
    voxel: float | None = None,
) -> list[IntArray]:
    """Euclidean cluster extraction (PCL ``EuclideanClusterExtraction``), voxel grid first.

    Points are first reduced to voxel centroids (edge `voxel`, default tolerance / 2); centroids
    closer than `tolerance` are connected and connected components are the clusters. With the
    voxel grid the distance test is on centroids, which can differ from point distances by up to
    one voxel diagonal: keep `voxel` ≤ tolerance / 2 (the default).

    Args:
        xyz: (N, 3) points.
        tolerance: linking distance (m).
        min_size: drop clusters with fewer points.
        max_size: drop clusters with more points.
        voxel: voxel edge (m); 0 disables the grid.

    Returns:
        Clusters as arrays of point indices, largest first (ties by smallest index).
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    if len(xyz) == 0:
        return []
    v = tolerance / 2 if voxel is None else voxel
    if v and v > 0:
        centres, inverse = voxel_downsample(xyz, v)
    else:
        centres, inverse = xyz, np.arange(len(xyz))
    tree = cKDTree(centres)
    pairs = tree.query_pairs(r=tolerance, output_type="ndarray")
    m = len(centres)
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    _, comp = connected_components(graph, directed=False)
    point_comp = comp[inverse]
    order = np.argsort(point_comp, kind="stable")
    bounds = np.flatnonzero(np.diff(point_comp[order])) + 1
    groups = np.split(order, bounds)
    out = [g for g in groups if len(g) >= min_size and (max_size is None or len(g) <= max_size)]
    out.sort(key=lambda g: (-len(g), int(g[0])))
    return out



# --------------------------------------------------------------------------------------------
# Table-top segmentation


@dataclass(frozen=True)
class SegmentConfig:
    """Table-top segmentation parameters (DESIGN §5.3; every value justified in docs/perception.md).

    Attributes:
        plane_threshold: RANSAC inlier distance of the table plane (m).
        up_axis: expected up direction in the camera frame; None: any orientation.
        max_tilt_deg: largest angle between the table normal and `up_axis`.
        min_object_height: points closer to the plane than this are not objects (m).
        max_object_height: points farther above the plane than this are not objects (m).
        hull_margin: objects must project inside the table hull shrunk by this (m; negative grows).
        cluster_tolerance: Euclidean linking distance (m), below the 3 cm object spacing.
        voxel: voxel-grid edge before clustering (m).
        min_cluster_size: smallest object cluster (points).
        merge_split_tolerance: finer linking distance used to test whether a cluster falls apart (m).
        merge_min_part: a split part must hold this fraction of the cluster to count.
        merge_solidity: footprint area / hull area below this suggests several objects.
        merge_max_extent: footprint longer than this (m) suggests several objects.
        merge_cell: grid cell of the footprint occupancy / top-height map (m).
        merge_step: two sizeable top surfaces whose heights differ by this much, with a sharp step
            (> merge_step / 2 between neighbouring cells) between them, suggest two objects (m).
        trim_footprints: drop plane inliers under an object's footprint from `table_indices`
            (the bottom rim of an object lies within the plane threshold); clusters flagged as
            merged are not trimmed.
        min_table_part: connected parts of the plane inliers at least this fraction of the
            largest part count as table when bounding the object search (objects cut the table).
        seed: RNG seed of RANSAC.
    """

    section: ClassVar[str] = "segment"  # its table in a TOML config (sa_cli.config.build_config)

    plane_threshold: float = 0.008
    up_axis: tuple[float, float, float] | None = (0.0, -1.0, 0.0)
    max_tilt_deg: float = 60.0
    min_object_height: float = 0.01
    max_object_height: float = 0.5
    hull_margin: float = 0.0
    cluster_tolerance: float = 0.02
    voxel: float = 0.005
    min_cluster_size: int = 100
    merge_split_tolerance: float = 0.008
    merge_min_part: float = 0.15
    merge_solidity: float = 0.6
    merge_cell: float = 0.01
    merge_step: float = 0.04
    trim_footprints: bool = True
    min_table_part: float = 0.05
    merge_max_extent: float = 0.30
    seed: int = 0

    def validate(self) -> None:
        """Raises ConfigError on out-of-range values."""
        for name in ("plane_threshold", "cluster_tolerance", "voxel", "merge_split_tolerance"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"segment.{name} must be > 0")
        if self.voxel > self.cluster_tolerance / 2:
            raise ConfigError("segment.voxel must be <= cluster_tolerance / 2")
        if not 0 < self.max_tilt_deg <= 90:
            raise ConfigError("segment.max_tilt_deg must be in (0, 90]")
        if self.min_object_height >= self.max_object_height:
            raise ConfigError("segment.min_object_height must be < max_object_height")
        if self.min_cluster_size < 1:
            raise ConfigError("segment.min_cluster_size must be >= 1")


@dataclass(frozen=True)
class ObjectCluster:
    """One object cluster above the table.

    Attributes:
        indices: indices into the cloud given to `segment_scene`.
        centroid: (3,) mean point.
        extent: (3,) size along the table frame's (u, v, up) axes (m).
        may_be_merged: the cluster probably holds several touching objects.
        merge_reasons: which checks fired.
    """

    indices: IntArray
    centroid: FloatArray
    extent: FloatArray
    may_be_merged: bool = False
    merge_reasons: tuple[str, ...] = ()


@dataclass(frozen=True)
class Segmentation:
    """Result of `segment_scene`.

    Attributes:
        plane: (a, b, c, d) of the supporting plane, normal toward the objects.
        table_indices: plane inliers (indices into the cloud given).
        clusters: object clusters, largest first.
        warnings: human-readable warnings (e.g. clusters that may be merged).
        ransac_iterations: hypotheses drawn for the plane.
    """

    plane: FloatArray
    table_indices: IntArray
    clusters: list[ObjectCluster]
    warnings: list[str]
    ransac_iterations: int


def _height_regions(pts2: FloatArray, heights: FloatArray, cell: float, step: float) -> list[tuple[int, float]]:
    """Regions of a footprint's top-height map: 4-neighbour cells joined when their heights differ ≤ `step`.

    Returns:
        (cells, mean top height) per region, largest first.
    """
    ij = np.floor(pts2 / cell).astype(np.int64)
    ij -= ij.min(axis=0)
    dims = ij.max(axis=0) + 1
    flat = ij[:, 0] * dims[1] + ij[:, 1]
    top = np.full(int(dims[0] * dims[1]), -np.inf)
    np.maximum.at(top, flat, heights)
    occ = np.flatnonzero(np.isfinite(top))
    pos = np.full(top.shape, -1)
    pos[occ] = np.arange(len(occ))
    rows, cols = [], []
    for shift, ok in ((1, (occ % dims[1]) < dims[1] - 1), (int(dims[1]), occ < top.size - dims[1])):
        a = occ[ok]
        b = a + shift
        good = (pos[b] >= 0) & (np.abs(top[a] - top[np.clip(b, 0, top.size - 1)]) <= step)
        rows.append(pos[a[good]])
        cols.append(pos[b[good]])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), dtype=np.int8), (r, c)), shape=(len(occ), len(occ)))
    n, comp = connected_components(graph, directed=False)
    out = [(int(np.sum(comp == k)), float(np.mean(top[occ][comp == k]))) for k in range(n)]
    return sorted(out, key=lambda t: -t[0])


def _merge_check(pts2: FloatArray, pts3: FloatArray, cfg: SegmentConfig, heights: FloatArray | None = None
                 ) -> tuple[str, ...]:
    """Reasons to believe one cluster is several touching objects."""
    reasons: list[str] = []
    if heights is not None and len(pts2) >= 3:
        regions = _height_regions(pts2, heights, cfg.merge_cell, cfg.merge_step / 2)
        total = sum(n for n, _ in regions)
        big = [(n, h) for n, h in regions if n >= cfg.merge_min_part * total]
        if len(big) >= 2 and max(h for _, h in big) - min(h for _, h in big) >= cfg.merge_step:
            reasons.append(f"{len(big)} top surfaces at heights "
                           + ", ".join(f"{h * 100:.0f}" for _, h in big) + " cm")
    parts = euclidean_clusters(pts3, cfg.merge_split_tolerance, voxel=cfg.merge_split_tolerance / 2)
    big_parts = [p for p in parts if len(p) >= cfg.merge_min_part * len(pts3)]
    if len(big_parts) >= 2:
        reasons.append(f"splits into {len(big_parts)} parts at {cfg.merge_split_tolerance * 100:.1f} cm")
    hull = convex_hull_2d(pts2)
    if len(hull) >= 3:
        hull_area = polygon_area(hull)
        cell = cfg.merge_cell
        occ = np.unique(np.floor(pts2 / cell).astype(np.int64), axis=0)
        solidity = len(occ) * cell * cell / hull_area if hull_area > 0 else 1.0
        if solidity < cfg.merge_solidity:
            reasons.append(f"footprint solidity {solidity:.2f} < {cfg.merge_solidity}")
        try:
            rect = min_area_rectangle(pts2)
            if rect.size[0] > cfg.merge_max_extent:
                reasons.append(f"footprint {rect.size[0] * 100:.0f} cm long > {cfg.merge_max_extent * 100:.0f} cm")
        except ValueError:
            pass
    return tuple(reasons)


def segment_scene(xyz: FloatArray, cfg: SegmentConfig | None = None) -> Segmentation:
    """Table-top segmentation: supporting plane, objects above it, Euclidean clusters (DESIGN §5.3).

    The supporting plane is the RANSAC plane with the most inliers whose normal is within
    `max_tilt_deg` of `up_axis`. Object candidates are points between `min_object_height` and
    `max_object_height` above it (on the camera's side) that project inside the convex hull of the
    sizeable connected parts of the plane inliers; they are clustered with `euclidean_clusters`.
    Each cluster is checked for being several touching objects (it splits at a finer tolerance, its
    footprint is far from convex, or it is longer than any single graspable object).

    Args:
        xyz: (N, 3) points in the camera frame.
        cfg: parameters (defaults: `SegmentConfig()`).

    Returns:
        The segmentation.

    Raises:
        ValueError: no plane could be found.
    """
    cfg = cfg or SegmentConfig()
    xyz = np.asarray(xyz, dtype=np.float64)
    fit = ransac_plane(
        xyz, cfg.plane_threshold, seed=cfg.seed,
        axis=None if cfg.up_axis is None else np.asarray(cfg.up_axis), max_angle_deg=cfg.max_tilt_deg,
    )
    if fit is None or len(fit.inliers) < 3:
        raise ValueError("no supporting plane found")
    plane = fit.coefficients.copy()
    # orient the normal toward the camera (objects stand between the table and the sensor)
    if plane[3] < 0:
        plane = -plane
    table = fit.inliers
    basis = plane_basis(plane[:3])
    inl_parts = euclidean_clusters(xyz[table], 0.03, voxel=0.015)
    # the table may be cut into parts by the objects standing on it: keep every sizeable part
    keep = [g for g in inl_parts if len(g) >= cfg.min_table_part * len(inl_parts[0])] if inl_parts else []
    main = table[np.concatenate(keep)] if keep else table
    hull = convex_hull_2d(project(xyz[main], basis[:2]))
    height = dot3(xyz, plane[:3]) + plane[3]
    cand = np.flatnonzero((height > cfg.min_object_height) & (height < cfg.max_object_height))
    if len(cand) and len(hull) >= 3:
        cand = cand[points_in_convex_polygon(project(xyz[cand], basis[:2]), hull, margin=-cfg.hull_margin)]
    clusters: list[ObjectCluster] = []
    warnings: list[str] = []
    if len(cand):
        groups = euclidean_clusters(xyz[cand], cfg.cluster_tolerance, min_size=cfg.min_cluster_size, voxel=cfg.voxel)
        for g in groups:
            idx = cand[g]
            pts = xyz[idx]
            local = project(pts, basis)
            local[:, 2] = height[idx]
            reasons = _merge_check(local[:, :2], pts, cfg, local[:, 2])
            clusters.append(ObjectCluster(
                indices=np.sort(idx), centroid=pts.mean(axis=0), extent=local.max(0) - local.min(0),
                may_be_merged=bool(reasons), merge_reasons=reasons,
            ))
    if cfg.trim_footprints and clusters:
        table2 = project(xyz[table], basis[:2])
        under = np.zeros(len(table), dtype=bool)
        for c in clusters:
            if c.may_be_merged:  # its hull spans the table between the merged objects
                continue
            foot = convex_hull_2d(project(xyz[c.indices], basis[:2]))
            if len(foot) >= 3:
                under |= points_in_convex_polygon(table2, foot)
        table = table[~under]
    for k, c in enumerate(clusters):
        if c.may_be_merged:
            warnings.append(f"cluster {k} ({len(c.indices)} points) may be several touching objects merged: "
                            + "; ".join(c.merge_reasons))
    return Segmentation(plane=plane, table_indices=np.sort(table), clusters=clusters, warnings=warnings,
                        ransac_iterations=fit.iterations)
