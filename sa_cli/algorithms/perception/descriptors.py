"""Surface descriptors with PCL's exact definitions: RSD, GRSD, principal curvatures, and GPCSD.

- `rsd` is ``pcl::RSDEstimation`` / ``pcl::computeRSD`` (the squared-distance variant PCL calls): for a
  query, the first (nearest) neighbour is the reference; every other neighbour within the radius
  contributes its distance d to the query and the angle α ∈ [0, π/2] between its normal and the
  reference's normal (orientation ignored). Distances fall in ``nr_subdiv`` bins; per bin the smallest
  and largest α are kept (bin 0 starts at 0/0). The radii solve the least-squares lines
  d = r·α through the (α_min, d_bin-centre) and (α_max, d_bin-centre) pairs, capped at ``plane_radius``,
  then corrected (r_min·1.1, r_max·0.9) and ordered. Fewer than 2 neighbours → (0, 0).
- `grsd` is ``pcl::GRSDEstimation``: a voxel grid of leaf = radius; RSD at every voxel centroid against
  the full cloud with radius max(r, √3·r/2) and PCL's default 5 bins / 0.2 m plane radius; each voxel is
  labelled by ``getSimpleType`` (0 noise/corner, 1 plane, 2 cylinder, 3 sphere, 4 edge; 5 = empty cell);
  the 6×6 transition matrix over the 26 neighbour cells of every occupied cell is folded into 21 bins
  T[i,j]+T[j,i] for i ≤ j (cells outside the grid count as empty).
- `principal_curvatures` is ``pcl::PrincipalCurvaturesEstimation``: neighbour normals projected onto the
  tangent plane of the query normal, their covariance, the eigenvector of the largest eigenvalue
  (PCL's sign convention) and pc1 = λ_max/n, pc2 = λ_mid/n.
- `gpcsd` (choice, documented in docs/grasping.md) mirrors GRSD with principal curvatures: per voxel
  centroid, radii r_i = r/(2√pc_i) (for a disc of radius r on a surface of radius R, pc ≈ r²/(4R²)),
  labelled by the same ``getSimpleType`` rule; 21 transition bins + counts of plane, cylinder and sphere
  voxels = 24 bins.

Validated against the values asserted by PCL's own unit tests on ``bun0.pcd`` (test_rsd_estimation,
test_grsd_estimation, test_curvatures_estimation); see tests/test_surface_descriptors.py.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from sa_cli.algorithms.perception.surface import (
    FlannKdTree,
    Neighbourhoods,
    VoxelGrid,
    all_neighbour_offsets,
    knn_neighbourhoods,
    pcl_corresponding_eigenvector,
    radius_neighbourhoods,
)
from sa_cli.data import Float32Array, FloatArray, IntArray

NeighbourOrder = Literal["sorted", "flann"]

__all__ = [
    "NeighbourOrder",
    "RsdResult",
    "PrincipalCurvatures",
    "rsd",
    "rsd_from_neighbourhoods",
    "simple_type",
    "grsd",
    "principal_curvatures",
    "principal_curvatures_from_neighbourhoods",
    "gpcsd",
    "voxel_types_rsd",
    "voxel_types_pc",
    "transition_histogram",
    "SURFACE_CLASSES",
]

SURFACE_CLASSES = ("noise_corner", "plane", "cylinder", "sphere", "edge")
NR_CLASS = 5


@dataclass(frozen=True)
class RsdResult:
    """Output of `rsd`: principal radii (M,) each, and the (M, nr_subdiv, nr_subdiv) angle×distance
    histograms when requested (row = angle bin, column = distance bin, as PCL's matrix)."""

    r_min: Float32Array
    r_max: Float32Array
    histograms: IntArray | None = None


@dataclass(frozen=True)
class PrincipalCurvatures:
    """Output of `principal_curvatures`: principal direction (M, 3), pc1 ≥ pc2 (M,) each."""

    direction: FloatArray
    pc1: FloatArray
    pc2: FloatArray


def _f32_sqr_dist(surface: FloatArray, queries: FloatArray, nbh: Neighbourhoods) -> Float32Array:
    """Squared distances in float32 arithmetic, as FLANN returns them to PCL."""
    s = np.asarray(surface, dtype=np.float32)[nbh.index]
    q = np.asarray(queries, dtype=np.float32)[nbh.owner]
    d = s - q
    out: Float32Array = (d * d).sum(axis=1, dtype=np.float32)  # numpy's stubs lose the dtype of sum(dtype=)
    return out


def _neighbourhoods(
    points: FloatArray,
    queries: FloatArray,
    radius: float,
    tree: cKDTree | FlannKdTree | None,
    order: NeighbourOrder,
) -> tuple[Neighbourhoods, Float32Array]:
    """Radius neighbourhoods in the requested order, with float32 squared distances."""
    if order == "flann":
        flann = tree if isinstance(tree, FlannKdTree) else FlannKdTree(points)
        return flann.first_neighbourhoods(queries, radius)
    if order != "sorted":
        raise ValueError(f"unknown neighbour order {order!r}")
    kd = tree if isinstance(tree, cKDTree) else None
    nbh = radius_neighbourhoods(points, queries, radius, kd)
    return nbh, _f32_sqr_dist(points, queries, nbh)


def rsd_from_neighbourhoods(
    normals: FloatArray,
    nbh: Neighbourhoods,
    sqr_dist: Float32Array,
    max_dist: float,
    nr_subdiv: int = 5,
    plane_radius: float = 0.2,
    histograms: bool = False,
) -> RsdResult:
    """``pcl::computeRSD`` for many queries at once (see the module docstring for the definition).

    Args:
        normals: (N, 3) normals of the searched surface.
        nbh: neighbour lists, nearest first (the first neighbour is the reference point).
        sqr_dist: squared distance of every flattened neighbour entry to its query.
        max_dist: the search radius (distance interval).
        nr_subdiv: number of distance (and angle) bins.
        plane_radius: radius above which a surface counts as planar.
        histograms: also return the angle×distance histograms.

    Returns:
        `RsdResult` with r_min ≤ r_max (float32 values, like PCL's PrincipalRadiiRSD).
    """
    n_query = len(nbh.ptr) - 1
    counts = nbh.counts
    owner = nbh.owner
    first = nbh.ptr[:-1]
    entry = np.arange(len(nbh.index))
    not_ref = entry != first[owner]
    ref_of_query = nbh.index[np.minimum(first, max(len(nbh.index) - 1, 0))] if len(nbh.index) else first
    n32 = np.asarray(normals, dtype=np.float32).astype(np.float64)
    nb = nbh.index[not_ref]
    q = owner[not_ref]
    cosine = np.einsum("ij,ij->i", n32[nb], n32[ref_of_query[q]])
    cosine = np.clip(cosine, -1.0, 1.0)
    angle = np.arccos(cosine)
    angle = np.where(angle > np.pi / 2, np.pi - angle, angle)
    dist = np.sqrt(np.asarray(sqr_dist, dtype=np.float32)[not_ref].astype(np.float64))
    inside = dist <= max_dist
    angle, dist, q = angle[inside], dist[inside], q[inside]
    # PCL would index out of range at dist == max_dist exactly; clip to the last bin.
    bin_d = np.minimum(np.floor(nr_subdiv * dist / max_dist).astype(np.int64), nr_subdiv - 1)
    finite = np.isfinite(angle)

    hist = None
    if histograms:
        hist = np.zeros((n_query, nr_subdiv, nr_subdiv), dtype=np.int64)
        fa = finite
        bin_a = np.minimum(nr_subdiv - 1, np.floor(nr_subdiv * angle[fa] / (np.pi / 2)).astype(np.int64))
        np.add.at(hist, (q[fa], bin_a, bin_d[fa]), 1)

    mins = np.full((n_query, nr_subdiv), np.inf)
    maxs = np.full((n_query, nr_subdiv), -np.inf)
    mins[:, 0] = 0.0
    maxs[:, 0] = 0.0
    np.minimum.at(mins, (q[finite], bin_d[finite]), angle[finite])
    np.maximum.at(maxs, (q[finite], bin_d[finite]), angle[finite])
    valid = maxs >= 0
    f = (np.arange(nr_subdiv) + 0.5) * max_dist / nr_subdiv
    pmin = np.where(valid, mins, 0.0)
    pmax = np.where(valid, maxs, 0.0)
    a_min = (pmin * pmin).sum(axis=1)
    d_min = (pmin * f).sum(axis=1)
    a_max = (pmax * pmax).sum(axis=1)
    d_max = (pmax * f).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        min_radius = np.where(a_min == 0.0, plane_radius, np.minimum(d_min / a_min, plane_radius))
        max_radius = np.where(a_max == 0.0, plane_radius, np.minimum(d_max / a_max, plane_radius))
    min_radius = min_radius.astype(np.float32) * np.float32(1.1)
    max_radius = max_radius.astype(np.float32) * np.float32(0.9)
    r_min = np.minimum(min_radius, max_radius)
    r_max = np.maximum(min_radius, max_radius)
    few = counts < 2
    r_min = np.where(few, np.float32(0), r_min).astype(np.float32)
    r_max = np.where(few, np.float32(0), r_max).astype(np.float32)
    return RsdResult(r_min=r_min, r_max=r_max, histograms=hist)


def rsd(
    points: FloatArray,
    normals: FloatArray,
    radius: float,
    *,
    queries: FloatArray | None = None,
    nr_subdiv: int = 5,
    plane_radius: float = 0.2,
    histograms: bool = False,
    tree: cKDTree | FlannKdTree | None = None,
    order: NeighbourOrder = "sorted",
) -> RsdResult:
    """Radius-based Surface Descriptor (``pcl::RSDEstimation``) at every query point.

    Args:
        points: (N, 3) search surface.
        normals: (N, 3) its normals.
        radius: search radius (also the distance interval), metres.
        queries: (M, 3) points to describe (default: `points`).
        nr_subdiv: distance bins (PCL default 5).
        plane_radius: radius cap for planes (PCL default 0.2 m).
        histograms: also return the 2-D angle×distance histograms.
        tree: optional prebuilt tree of `points` (`cKDTree` for "sorted", `FlannKdTree` for "flann").
        order: which neighbour is the reference: "sorted" = the nearest (PCL with a sorted
            ``search::KdTree``, as in PCL's RSD test), "flann" = the first of FLANN's unsorted radius search
            (PCL's default when no search method is set, e.g. inside GRSD).

    Returns:
        `RsdResult`.
    """
    queries = points if queries is None else queries
    nbh, sqr = _neighbourhoods(points, queries, radius, tree, order)
    return rsd_from_neighbourhoods(normals, nbh, sqr, radius, nr_subdiv, plane_radius, histograms)


def simple_type(
    r_min: ArrayLike,
    r_max: ArrayLike,
    min_radius_plane: float = 0.100,
    max_radius_noise: float = 0.015,
    min_radius_cylinder: float = 0.175,
    max_min_radius_diff: float = 0.050,
) -> IntArray:
    """Local surface class from principal radii (``GRSDEstimation::getSimpleType``).

    Returns:
        int array: 1 plane (r_min > 0.1), else 2 cylinder (r_max > 0.175), else 0 noise/corner
        (r_min < 0.015), else 3 sphere (r_max − r_min < 0.05), else 4 edge.
    """
    lo = np.asarray(r_min, dtype=np.float32).astype(np.float64)
    hi = np.asarray(r_max, dtype=np.float32).astype(np.float64)
    out: IntArray = np.full(lo.shape, 4, dtype=np.int64)
    # Evaluate in reverse order of precedence so the earlier rules win.
    out = np.where(hi - lo < max_min_radius_diff, 3, out)
    out = np.where(lo < max_radius_noise, 0, out)
    out = np.where(hi > min_radius_cylinder, 2, out)
    out = np.where(lo > min_radius_plane, 1, out)
    # NaN radii (no neighbourhood) compare false everywhere → PCL would return 4; treat as noise.
    out = np.where(np.isfinite(lo) & np.isfinite(hi), out, 0)
    return out


def transition_histogram(grid: VoxelGrid, types: IntArray) -> IntArray:
    """The 21-bin GRSD transition histogram of voxel labels (empty / out-of-grid cells = class 5)."""
    offsets = all_neighbour_offsets()
    reference = grid.centroids.astype(np.float32)
    neighbours = grid.neighbour_centroid_indices(reference, offsets)
    nb_type = np.where(neighbours >= 0, types[np.maximum(neighbours, 0)], NR_CLASS)
    src = np.repeat(types, offsets.shape[0])
    matrix = np.zeros((NR_CLASS + 1, NR_CLASS + 1), dtype=np.int64)
    np.add.at(matrix, (src, nb_type.ravel()), 1)
    iu = np.triu_indices(NR_CLASS + 1)
    folded: IntArray = (matrix + matrix.T)[iu]
    return folded


def voxel_types_rsd(
    points: FloatArray,
    normals: FloatArray,
    grid: VoxelGrid,
    radius: float,
    tree: cKDTree | FlannKdTree | None = None,
    order: NeighbourOrder = "flann",
) -> tuple[IntArray, RsdResult]:
    """RSD surface class of every voxel centroid of `grid` (GRSD's inner step).

    Returns:
        (types (V,), the RSD radii of the centroids).
    """
    search = max(radius, np.sqrt(3.0) * grid.leaf / 2)
    centroids = grid.centroids.astype(np.float32).astype(np.float64)
    result = rsd(points, normals, search, queries=centroids, tree=tree, order=order)
    return simple_type(result.r_min, result.r_max), result


def grsd(
    points: FloatArray,
    normals: FloatArray,
    radius: float,
    tree: cKDTree | FlannKdTree | None = None,
    order: NeighbourOrder = "flann",
) -> IntArray:
    """Global Radius-based Surface Descriptor (``pcl::GRSDEstimation``, 21 bins).

    Args:
        points: (N, 3) cloud (one object, or a whole scene).
        normals: (N, 3) normals of the cloud.
        radius: voxel leaf size and RSD search radius (metres).
        tree: optional prebuilt tree of `points` (`FlannKdTree` for order "flann", `cKDTree` for "sorted").
        order: reference-neighbour order (see `rsd`); "flann" reproduces PCL.

    Returns:
        (21,) int64 histogram; bin order (i, j) for i ≤ j over classes 0..5
        (0 noise, 1 plane, 2 cylinder, 3 sphere, 4 edge, 5 empty).
    """
    grid = VoxelGrid(points, radius)
    types, _ = voxel_types_rsd(points, normals, grid, radius, tree, order)
    return transition_histogram(grid, types)


def principal_curvatures_from_neighbourhoods(
    normals: FloatArray, query_normals: FloatArray, nbh: Neighbourhoods
) -> PrincipalCurvatures:
    """``computePointPrincipalCurvatures`` for many queries (see module docstring).

    Args:
        normals: (N, 3) normals of the surface points.
        query_normals: (M, 3) the normal defining each query's tangent plane.
        nbh: neighbour lists over the surface points.
    """
    n_query = len(nbh.ptr) - 1
    owner = nbh.owner
    counts = nbh.counts.astype(np.float64)
    nq = np.asarray(query_normals, dtype=np.float64)
    nn = np.asarray(normals, dtype=np.float64)[nbh.index]
    nqo = nq[owner]
    projected = nn - nqo * np.einsum("ij,ij->i", nqo, nn)[:, None]
    safe = np.maximum(counts, 1.0)
    centroid = np.zeros((n_query, 3))
    np.add.at(centroid, owner, projected)
    centroid /= safe[:, None]
    dm = projected - centroid[owner]
    cov = np.zeros((n_query, 3, 3))
    np.add.at(cov, owner, dm[:, :, None] * dm[:, None, :])
    finite = np.isfinite(cov).all(axis=(1, 2)) & (counts > 0)
    cov_safe = np.where(finite[:, None, None], cov, 0.0)
    evals = np.linalg.eigvalsh(cov_safe)
    direction = pcl_corresponding_eigenvector(cov_safe, evals[:, 2])
    pc1 = evals[:, 2] / safe
    pc2 = evals[:, 1] / safe
    nan = ~finite
    direction[nan] = np.nan
    pc1 = np.where(nan, np.nan, pc1)
    pc2 = np.where(nan, np.nan, pc2)
    return PrincipalCurvatures(direction=direction, pc1=pc1, pc2=pc2)


def principal_curvatures(
    points: FloatArray,
    normals: FloatArray,
    *,
    radius: float | None = None,
    k: int | None = None,
    tree: cKDTree | None = None,
) -> PrincipalCurvatures:
    """Principal curvatures at every point (``pcl::PrincipalCurvaturesEstimation``).

    Args:
        points: (N, 3) points.
        normals: (N, 3) their normals.
        radius: radius search, or
        k: k-nearest search (exactly one).
        tree: optional prebuilt `cKDTree` of `points`.

    Raises:
        ValueError: neither or both of `radius` and `k` given.
    """
    if (radius is None) == (k is None):
        raise ValueError("give exactly one of radius and k")
    if radius is not None:
        nbh = radius_neighbourhoods(points, points, float(radius), tree)
    else:
        assert k is not None  # exactly one of the two is given (checked above)
        nbh = knn_neighbourhoods(points, points, int(k), tree)
    return principal_curvatures_from_neighbourhoods(normals, normals, nbh)


def voxel_types_pc(
    points: FloatArray,
    normals: FloatArray,
    grid: VoxelGrid,
    radius: float,
    tree: cKDTree | FlannKdTree | None = None,
    order: NeighbourOrder = "flann",
) -> tuple[IntArray, PrincipalCurvatures]:
    """Principal-curvature surface class of every voxel centroid (GPCSD's inner step).

    The tangent plane at a centroid is that of its nearest surface point; radii r_i = r / (2√pc_i) are
    labelled by `simple_type`. Fewer than 3 neighbours → class 0.
    """
    search = max(radius, np.sqrt(3.0) * grid.leaf / 2)
    centroids = grid.centroids.astype(np.float32).astype(np.float64)
    nbh, _ = _neighbourhoods(points, centroids, search, tree, order)
    first = nbh.index[np.minimum(nbh.ptr[:-1], max(len(nbh.index) - 1, 0))]
    pcs = principal_curvatures_from_neighbourhoods(normals, np.asarray(normals)[first], nbh)
    with np.errstate(divide="ignore", invalid="ignore"):
        r_min = search / (2.0 * np.sqrt(np.maximum(pcs.pc1, 0.0)))
        r_max = search / (2.0 * np.sqrt(np.maximum(pcs.pc2, 0.0)))
    r_min = np.minimum(r_min, 1e6)
    r_max = np.minimum(r_max, 1e6)
    types = simple_type(r_min, r_max)
    types = np.where(nbh.counts < 3, 0, types)
    return types, pcs


def gpcsd(
    points: FloatArray,
    normals: FloatArray,
    radius: float,
    tree: cKDTree | FlannKdTree | None = None,
    order: NeighbourOrder = "flann",
) -> IntArray:
    """Global Principal Curvature Shape Descriptor (24 bins; definition: module docstring, a choice).

    Args:
        points: (N, 3) cloud.
        normals: (N, 3) normals.
        radius: voxel leaf size and search radius (metres).
        tree: optional prebuilt tree of `points` (see `grsd`).
        order: reference-neighbour order (see `rsd`).

    Returns:
        (24,) int64: 21 label-transition bins (as GRSD) then the counts of plane, cylinder, sphere voxels.
    """
    grid = VoxelGrid(points, radius)
    types, _ = voxel_types_pc(points, normals, grid, radius, tree, order)
    trans = transition_histogram(grid, types)
    counts = np.array([(types == 1).sum(), (types == 2).sum(), (types == 3).sum()], dtype=np.int64)
    return np.concatenate([trans, counts])
