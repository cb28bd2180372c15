"""Local surface geometry of point clouds: PCL-style normals, voxel grids, surface variation.

Pure numpy/scipy. The conventions follow the Point Cloud Library (PCL) so that descriptors computed on
top of them (`descriptors.py`: RSD, GRSD, principal curvatures, GPCSD) agree with PCL-based pipelines:

- `estimate_normals` is `pcl::NormalEstimation`: PCA of the k-nearest or radius neighbourhood (the
  query point included), normal = eigenvector of the smallest eigenvalue, curvature (surface variation)
  σ = λ₀ / (λ₀ + λ₁ + λ₂), normal flipped toward the viewpoint; fewer than 3 neighbours → NaN.
- `VoxelGrid` is `pcl::VoxelGrid` with the leaf layout saved: cell (i, j, k) = floor(p / leaf) in
  float32, centroids ordered by the linear cell index (i − min) + (j − min)·nx + (k − min)·nx·ny.
- `surface_variation_delta` is the dissertation's primitive measure Δ (§5.3, Table 5.4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from sa_cli.data import Float32Array, FloatArray, IntArray

__all__ = [
    "Neighbourhoods",
    "VoxelGrid",
    "pcl_corresponding_eigenvector",
    "radius_neighbourhoods",
    "knn_neighbourhoods",
    "estimate_normals",
    "surface_variation",
    "surface_variation_delta",
    "all_neighbour_offsets",
]


@dataclass(frozen=True)
class Neighbourhoods:
    """Neighbour lists in CSR form: neighbours of query q are ``index[ptr[q]:ptr[q+1]]``.

    Within each list the neighbours are sorted by distance to the query (nearest first), as PCL's
    sorted k-d tree searches return them; ``sqr_dist`` holds the squared distances.
    """

    ptr: IntArray
    index: IntArray
    sqr_dist: FloatArray

    @property
    def counts(self) -> IntArray:
        """Number of neighbours of every query."""
        return np.diff(self.ptr)

    @property
    def owner(self) -> IntArray:
        """Query index of every flattened neighbour entry."""
        return np.repeat(np.arange(len(self.ptr) - 1), self.counts)


def _sort_csr(owner: IntArray, index: IntArray, sqr: FloatArray, n_query: int) -> Neighbourhoods:
    order = np.lexsort((index, sqr, owner))
    counts = np.bincount(owner, minlength=n_query)
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return Neighbourhoods(ptr=ptr, index=index[order].astype(np.int64), sqr_dist=sqr[order])


MAX_NEIGHBOUR_PAIRS = 10_000_000  # default budget of (query, neighbour) pairs; env SA_MAX_NEIGHBOUR_PAIRS


class NeighbourhoodCapWarning(UserWarning):
    """Radius neighbourhoods held more pairs than the budget; each was cut to its nearest points."""


def max_neighbour_pairs() -> int:
    """The pair budget of one radius search: ``$SA_MAX_NEIGHBOUR_PAIRS`` or `MAX_NEIGHBOUR_PAIRS`."""
    import os

    text = os.environ.get("SA_MAX_NEIGHBOUR_PAIRS", "").strip()
    try:
        return max(1, int(float(text))) if text else MAX_NEIGHBOUR_PAIRS
    except (ValueError, OverflowError):
        return MAX_NEIGHBOUR_PAIRS


def _radius_pairs(
    surface: FloatArray, queries: FloatArray, radius: float, tree: cKDTree | None, share: float = 1.0
) -> tuple[IntArray, IntArray, FloatArray]:
    """(query index, surface index, distance) of every pair closer than `radius` (C speed).

    Memory is bounded: when the pairs would exceed `max_neighbour_pairs` (e.g. thousands of duplicate
    points, where every point neighbours every other), each query keeps only its ``budget // M``
    nearest neighbours within the radius (at least 32), and a `NeighbourhoodCapWarning` says so. Below
    the budget (ordinary clouds) the result is the full radius search, as PCL's. `share` scales the
    budget for callers that keep more per pair (the FLANN-order search).
    """
    tree = cKDTree(surface) if tree is None else tree
    qtree = cKDTree(queries)
    budget = max(1, int(max_neighbour_pairs() * share))
    if len(queries) * len(surface) > budget:
        total = int(qtree.count_neighbors(tree, radius))  # counted node by node, nothing enumerated
        if total > budget and len(queries):
            import warnings

            k = max(1, min(len(surface), max(32, budget // len(queries))))
            warnings.warn(
                f"radius {radius:g} m holds {total:,} neighbour pairs (budget {budget:,}, SA_MAX_NEIGHBOUR_PAIRS): "
                f"each neighbourhood cut to its {k} nearest points (duplicate or extremely dense points?)",
                NeighbourhoodCapWarning, stacklevel=3,
            )
            dist, idx = tree.query(queries, k=k, distance_upper_bound=float(np.nextafter(radius, np.inf)))
            dist, idx = dist.reshape(len(queries), -1), idx.reshape(len(queries), -1)
            keep = np.isfinite(dist) & (dist <= radius)
            owner = np.broadcast_to(np.arange(len(queries))[:, None], dist.shape)[keep]
            return owner.astype(np.int64), idx[keep].astype(np.int64), dist[keep]
    pairs = qtree.sparse_distance_matrix(tree, radius, output_type="ndarray")
    return pairs["i"].astype(np.int64), pairs["j"].astype(np.int64), pairs["v"]


def radius_neighbourhoods(
    surface: FloatArray,
    queries: FloatArray,
    radius: float,
    tree: cKDTree | None = None,
    sort: bool = True,
) -> Neighbourhoods:
    """All surface points within `radius` of each query (PCL ``radiusSearch``).

    Args:
        surface: (N, 3) searched points.
        queries: (M, 3) query points.
        radius: search radius in metres.
        tree: an optional prebuilt `cKDTree` of `surface`.
        sort: order each list nearest first (ties by index), as a sorted PCL search does; otherwise
            grouped by query in arbitrary order (enough for order-independent statistics).

    Returns:
        The neighbour lists (the query itself is included when it is a surface point).
    """
    surface = np.asarray(surface, dtype=np.float64)
    queries = np.asarray(queries, dtype=np.float64)
    owner, index, dist = _radius_pairs(surface, queries, radius, tree)
    if sort:
        return _sort_csr(owner, index, dist * dist, len(queries))
    # group by query; a stable sort of 16-bit keys is a radix sort in numpy (linear time)
    key = owner.astype(np.uint16) if len(queries) < 65536 else owner
    order = np.argsort(key, kind="stable")
    counts = np.bincount(owner, minlength=len(queries))
    ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return Neighbourhoods(ptr=ptr, index=index[order], sqr_dist=(dist * dist)[order])


def knn_neighbourhoods(
    surface: FloatArray, queries: FloatArray, k: int, tree: cKDTree | None = None
) -> Neighbourhoods:
    """The `k` nearest surface points of each query, nearest first (PCL ``nearestKSearch``).

    Args:
        surface: (N, 3) searched points.
        queries: (M, 3) query points.
        k: number of neighbours (capped at N).
        tree: an optional prebuilt `cKDTree` of `surface`.
    """
    surface = np.asarray(surface, dtype=np.float64)
    queries = np.asarray(queries, dtype=np.float64)
    tree = cKDTree(surface) if tree is None else tree
    k = min(int(k), len(surface))
    dist, index = tree.query(queries, k=k)
    dist = np.asarray(dist).reshape(len(queries), k)
    index = np.asarray(index).reshape(len(queries), k)
    owner = np.repeat(np.arange(len(queries)), k)
    return _sort_csr(owner, index.ravel(), dist.ravel() ** 2, len(queries))


def _grouped_covariance(points: FloatArray, nbh: Neighbourhoods) -> tuple[FloatArray, FloatArray]:
    """Mean and (biased, 1/n) covariance of every neighbourhood, as PCL's computeMeanAndCovarianceMatrix.

    Computed as sparse (query × point) products of first and second moments about the cloud centroid
    (float64; the shift keeps the cancellation harmless at metre-scale coordinates).
    """
    from scipy.sparse import csr_matrix

    n_query = len(nbh.ptr) - 1
    shift = points.mean(axis=0) if len(points) else np.zeros(3)
    x = points - shift
    graph = csr_matrix((np.ones(len(nbh.index)), nbh.index, nbh.ptr), shape=(n_query, len(points)))
    counts = nbh.counts.astype(np.float64)
    safe = np.maximum(counts, 1.0)
    moments = np.c_[x, x[:, [0]] * x, x[:, [1]] * x[:, 1:], x[:, [2]] * x[:, [2]]]
    sums = graph @ moments
    mean = sums[:, :3] / safe[:, None]
    second = sums[:, 3:] / safe[:, None]  # xx xy xz yy yz zz
    cov = np.empty((n_query, 3, 3))
    idx = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)]
    for k, (a, b) in enumerate(idx):
        cov[:, a, b] = second[:, k] - mean[:, a] * mean[:, b]
        cov[:, b, a] = cov[:, a, b]
    return mean + shift, cov


def pcl_corresponding_eigenvector(mat: FloatArray, eigenvalue: FloatArray) -> FloatArray:
    """Eigenvectors the way PCL's ``computeCorrespondingEigenVector`` picks them (sign included).

    The matrix is scaled by its largest absolute entry, the eigenvalue subtracted from the diagonal, and
    the longest of the three row cross products (rows 0×1, 0×2, 1×2) normalised. Reproducing this keeps the
    sign of PCL's principal directions.

    Args:
        mat: (M, 3, 3) symmetric matrices.
        eigenvalue: (M,) one eigenvalue of each.

    Returns:
        (M, 3) unit eigenvectors.
    """
    mat = np.asarray(mat, dtype=np.float64)
    scale = np.abs(mat).reshape(len(mat), -1).max(axis=1)
    scale = np.where(scale <= np.finfo(np.float32).tiny, 1.0, scale)
    scaled = mat / scale[:, None, None]
    scaled = scaled - (np.asarray(eigenvalue) / scale)[:, None, None] * np.eye(3)
    v1 = np.cross(scaled[:, 0], scaled[:, 1])
    v2 = np.cross(scaled[:, 0], scaled[:, 2])
    v3 = np.cross(scaled[:, 1], scaled[:, 2])
    l1, l2, l3 = (np.einsum("ij,ij->i", v, v) for v in (v1, v2, v3))
    pick1 = (l1 >= l2) & (l1 >= l3)
    pick2 = ~pick1 & (l2 >= l1) & (l2 >= l3)
    vec = np.where(pick1[:, None], v1, np.where(pick2[:, None], v2, v3))
    length = np.where(pick1, l1, np.where(pick2, l2, l3))
    with np.errstate(invalid="ignore", divide="ignore"):
        unit: FloatArray = vec / np.sqrt(length)[:, None]
    return unit


def estimate_normals(
    points: FloatArray,
    *,
    radius: float | None = None,
    k: int | None = None,
    viewpoint: tuple[float, float, float] = (0.0, 0.0, 0.0),
    queries: FloatArray | None = None,
    tree: cKDTree | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Normals and surface variation by PCA of each neighbourhood (``pcl::NormalEstimation``).

    Args:
        points: (N, 3) surface points.
        radius: radius search (metres); exactly one of `radius` and `k` must be given.
        k: k-nearest search (the query point counts as one of the k).
        viewpoint: normals are flipped so that (viewpoint − p)·n ≥ 0 (PCL's default is the origin).
        queries: points to estimate normals at (default: `points` themselves).
        tree: optional prebuilt `cKDTree` of `points`.

    Returns:
        normals (M, 3) and curvature σ = λ₀/(λ₀+λ₁+λ₂) (M,); NaN where fewer than 3 neighbours.

    Raises:
        ValueError: neither or both of `radius` and `k` given.
    """
    if (radius is None) == (k is None):
        raise ValueError("give exactly one of radius and k")
    points = np.asarray(points, dtype=np.float64)
    queries = points if queries is None else np.asarray(queries, dtype=np.float64)
    tree = cKDTree(points) if tree is None else tree
    if radius is not None:
        nbh = radius_neighbourhoods(points, queries, float(radius), tree, sort=False)
    else:
        assert k is not None  # exactly one of them was given
        nbh = knn_neighbourhoods(points, queries, int(k), tree)
    _, cov = _grouped_covariance(points, nbh)
    evals = np.asarray(np.linalg.eigvalsh(cov), dtype=np.float64)
    normals = pcl_corresponding_eigenvector(cov, evals[:, 0])
    trace = evals.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        curvature = np.where(trace != 0, np.abs(evals[:, 0]) / trace, 0.0)
    # PCL flips toward the viewpoint: if (vp - p) . n < 0, negate.
    to_vp = np.asarray(viewpoint, dtype=np.float64)[None, :] - queries
    flip = np.einsum("ij,ij->i", to_vp, normals) < 0
    normals[flip] *= -1.0
    bad = (nbh.counts < 3) | ~np.isfinite(normals).all(axis=1)
    normals[bad] = np.nan
    curvature = np.where(bad, np.nan, curvature)
    return normals, curvature


def surface_variation(
    points: FloatArray, radius: float, tree: cKDTree | None = None
) -> FloatArray:
    """Per-point surface variation σ = λ₀/(λ₀+λ₁+λ₂) of the radius neighbourhood (Pauly et al.).

    Args:
        points: (N, 3) points.
        radius: neighbourhood radius in metres.
        tree: optional prebuilt `cKDTree` of `points`.

    Returns:
        (N,) σ in [0, 1/3]; NaN where fewer than 3 neighbours.
    """
    _, sigma = estimate_normals(points, radius=radius, tree=tree)
    return sigma


def surface_variation_delta(
    sigma: FloatArray, delta: float = 0.01, edge_quantile: float = 0.75
) -> float:
    """The primitive measure Δ of dissertation §5.3 (Table 5.4) from per-point surface variation.

    Points whose σ lies in the upper quartile are edges and are excluded; Δ is the fraction of the remaining
    points that are flat (σ < δ). A sphere has almost no flat points (Δ ≤ 0.10), a cylinder has its caps and
    the straight direction of its side (0.10 < Δ ≤ 0.40), a box is mostly flat faces (Δ > 0.40).

    Args:
        sigma: (N,) per-point surface variation (NaN entries are ignored).
        delta: flatness threshold δ on σ (dissertation: 0.01).
        edge_quantile: points with σ above this quantile are edges (dissertation: upper quartile, 0.75).

    Returns:
        Δ in [0, 1] (NaN when no finite σ).
    """
    s = np.asarray(sigma, dtype=np.float64)
    s = s[np.isfinite(s)]
    if len(s) == 0:
        return float("nan")
    cut = np.quantile(s, edge_quantile)
    kept = s[s <= cut]
    if len(kept) == 0:
        return float("nan")
    return float(np.mean(kept < delta))


def all_neighbour_offsets() -> IntArray:
    """The 26 relative cell offsets of PCL's ``getAllNeighborCellIndices`` (the cell itself excluded)."""
    half = [(i, j, -1) for i in (-1, 0, 1) for j in (-1, 0, 1)]
    half += [(i, -1, 0) for i in (-1, 0, 1)]
    half += [(-1, 0, 0)]
    arr = np.array(half, dtype=np.int64)
    return np.concatenate([arr, -arr])


class VoxelGrid:
    """``pcl::VoxelGrid`` with a saved leaf layout: centroids of occupied cells and cell look-ups.

    Cell coordinates are floor(p · (1/leaf)) computed in float32 as PCL does, so cell membership agrees with
    PCL bit for bit on float32 clouds.

    Args:
        points: (N, 3) points.
        leaf: cell edge length in metres.
    """

    def __init__(self, points: FloatArray, leaf: float) -> None:
        if not leaf > 0:
            raise ValueError("leaf size must be positive")
        pts32 = np.asarray(points, dtype=np.float32)
        self.leaf = float(leaf)
        self.inverse_leaf = np.float32(1.0) / np.float32(leaf)
        ijk = self.cell_of(pts32)
        self.min_b = np.floor(pts32.min(axis=0) * self.inverse_leaf).astype(np.int64)
        self.max_b = np.floor(pts32.max(axis=0) * self.inverse_leaf).astype(np.int64)
        self.div_b = self.max_b - self.min_b + 1
        self.divb_mul = np.array([1, self.div_b[0], self.div_b[0] * self.div_b[1]], dtype=np.int64)
        linear = (ijk - self.min_b) @ self.divb_mul
        cells, inverse, counts = np.unique(linear, return_inverse=True, return_counts=True)
        sums = np.zeros((len(cells), 3))
        np.add.at(sums, inverse, pts32.astype(np.float64))
        self.centroids = sums / counts[:, None]
        self.point_cell = inverse
        self.cell_linear = cells
        self.cell_counts = counts

    def cell_of(self, points: FloatArray | Float32Array) -> IntArray:
        """Integer cell coordinates (M, 3) of points (float32 arithmetic, as PCL)."""
        pts32 = np.asarray(points, dtype=np.float32)
        cells: IntArray = np.floor(pts32 * self.inverse_leaf).astype(np.int64)
        return cells

    def neighbour_centroid_indices(self, reference: FloatArray | Float32Array, offsets: IntArray) -> IntArray:
        """PCL's ``getNeighborCentroidIndices`` for many reference points.

        Args:
            reference: (M, 3) reference points (their cell is computed from their coordinates).
            offsets: (K, 3) relative cell offsets.

        Returns:
            (M, K) index of the occupied cell's centroid, or −1 when the cell is empty or outside the grid.
        """
        ijk = self.cell_of(reference)[:, None, :] + offsets[None, :, :]
        inside = ((ijk >= self.min_b) & (ijk <= self.max_b)).all(axis=2)
        linear = (ijk - self.min_b) @ self.divb_mul
        pos = np.searchsorted(self.cell_linear, linear)
        pos_c = np.minimum(pos, len(self.cell_linear) - 1)
        found = inside & (self.cell_linear[pos_c] == linear)
        return np.where(found, pos_c, -1)


class FlannKdTree:
    """The k-d tree of FLANN's ``KDTreeSingleIndex`` (PCL's ``KdTreeFLANN``, 15 points per leaf), rebuilt
    exactly so that *unsorted* radius searches return neighbours in the order PCL sees them.

    PCL features created without a search method use ``search::KdTree(sorted=false)``; the order of the
    neighbours then follows FLANN's depth-first traversal (the child on the query's side first, leaves in
    tree order). ``computeRSD`` takes the *first* returned neighbour as its reference point, so matching
    PCL's GRSD needs this order. Construction follows FLANN 1.9.2 (``middleSplit``: cut at the middle of the data's
    largest extent; Hoare-style ``planeSplit``) in float32 arithmetic; verified against FLANN 1.9.2's
    own radius search on bun0.pcd.

    Args:
        points: (N, 3) points (converted to float32).
        leaf_max_size: FLANN leaf size (PCL: 15).
    """

    def __init__(self, points: FloatArray, leaf_max_size: int = 15) -> None:
        self.data = np.asarray(points, dtype=np.float32)
        self.leaf_max_size = int(leaf_max_size)
        n = len(self.data)
        self.vind = list(range(n))
        # node arrays: divfeat, divlow, divhigh, child1, child2, left, right
        self.divfeat: list[int] = []
        self.divlow: list[np.float32] = []
        self.divhigh: list[np.float32] = []
        self.child1: list[int] = []
        self.child2: list[int] = []
        self.left: list[int] = []
        self.right: list[int] = []
        lo = self.data.min(axis=0).copy()
        hi = self.data.max(axis=0).copy()
        bbox = [lo, hi]
        self._leaf_paths: list[tuple[int, int, list[tuple[int, int]]]] = []
        self.root = self._divide(0, n, bbox, [])
        self.root_low, self.root_high = bbox[0], bbox[1]
        self.order = np.asarray(self.vind, dtype=np.int64)
        self.sorted_data = self.data[self.order]
        depth = max((len(p) for _, _, p in self._leaf_paths), default=0)
        self.depth = depth
        self.point_nodes = np.full((n, max(depth, 1)), -1, dtype=np.int64)
        self.point_sides = np.zeros((n, max(depth, 1)), dtype=np.int64)
        self.point_pos = np.empty(n, dtype=np.int64)
        self.point_pos[self.order] = np.arange(n)
        for lo_i, hi_i, path in self._leaf_paths:
            members = self.order[lo_i:hi_i]
            for d, (node, side) in enumerate(path):
                self.point_nodes[members, d] = node
                self.point_sides[members, d] = side
        self.node_feat = np.asarray(self.divfeat, dtype=np.int64)
        self.node_low = np.asarray(self.divlow, dtype=np.float32)
        self.node_high = np.asarray(self.divhigh, dtype=np.float32)

    def _new_node(self) -> int:
        for arr in (self.divfeat, self.child1, self.child2, self.left, self.right):
            arr.append(-1)
        self.divlow.append(np.float32(0))
        self.divhigh.append(np.float32(0))
        return len(self.divfeat) - 1

    def _divide(self, left: int, right: int, bbox: list[Float32Array], path: list[tuple[int, int]]) -> int:
        node = self._new_node()
        if right - left <= self.leaf_max_size:
            self.left[node], self.right[node] = left, right
            self._leaf_paths.append((left, right, path))
            pts = self.data[self.vind[left:right]]
            bbox[0][:] = pts.min(axis=0)
            bbox[1][:] = pts.max(axis=0)
            return node
        idx, cutfeat, cutval = self._middle_split(left, right - left, bbox)
        self.divfeat[node] = cutfeat
        left_bbox = [bbox[0].copy(), bbox[1].copy()]
        left_bbox[1][cutfeat] = cutval
        self.child1[node] = self._divide(left, left + idx, left_bbox, path + [(node, 0)])
        right_bbox = [bbox[0].copy(), bbox[1].copy()]
        right_bbox[0][cutfeat] = cutval
        self.child2[node] = self._divide(left + idx, right, right_bbox, path + [(node, 1)])
        self.divlow[node] = left_bbox[1][cutfeat]
        self.divhigh[node] = right_bbox[0][cutfeat]
        bbox[0][:] = np.minimum(left_bbox[0], right_bbox[0])
        bbox[1][:] = np.maximum(left_bbox[1], right_bbox[1])
        return node

    def _middle_split(self, left: int, count: int, bbox: list[Float32Array]) -> tuple[int, int, np.float32]:
        # FLANN 1.9 ``middleSplit``: largest span of the approximate box, then the exact data span on that
        # dimension, then any other dimension whose exact span is larger; cut at the middle of the data.
        span = (bbox[1] - bbox[0]).astype(np.float32)
        cutfeat = 0
        max_span = span[0]
        for i in range(1, 3):
            if span[i] > max_span:
                max_span = span[i]
                cutfeat = i
        vals = self.data[self.vind[left:left + count]]
        col = vals[:, cutfeat]
        mn, mx = col.min(), col.max()
        cutval = np.float32((mn + mx) / np.float32(2))
        max_span = np.float32(mx - mn)
        k = cutfeat
        for i in range(3):
            if i == k:
                continue
            if span[i] > max_span:
                col = vals[:, i]
                mn, mx = col.min(), col.max()
                exact = np.float32(mx - mn)
                if exact > max_span:
                    max_span = exact
                    cutfeat = i
                    cutval = np.float32((mn + mx) / np.float32(2))
        lim1, lim2 = self._plane_split(left, count, cutfeat, cutval)
        half = count // 2
        index = lim1 if lim1 > half else (lim2 if lim2 < half else half)
        return index, cutfeat, np.float32(cutval)

    def _plane_split(self, left0: int, count: int, cutfeat: int, cutval: np.float32) -> tuple[int, int]:
        vind = self.vind
        col = self.data[:, cutfeat].tolist()
        cv = float(cutval)
        lft, rgt = 0, count - 1
        while True:
            while lft <= rgt and col[vind[left0 + lft]] < cv:
                lft += 1
            while lft <= rgt and col[vind[left0 + rgt]] >= cv:
                rgt -= 1
            if lft > rgt:
                break
            vind[left0 + lft], vind[left0 + rgt] = vind[left0 + rgt], vind[left0 + lft]
            lft += 1
            rgt -= 1
        lim1 = lft
        rgt = count - 1
        while True:
            while lft <= rgt and col[vind[left0 + lft]] <= cv:
                lft += 1
            while lft <= rgt and col[vind[left0 + rgt]] > cv:
                rgt -= 1
            if lft > rgt:
                break
            vind[left0 + lft], vind[left0 + rgt] = vind[left0 + rgt], vind[left0 + lft]
            lft += 1
            rgt -= 1
        return lim1, lft

    def radius_search(self, query: FloatArray | Float32Array, radius: float) -> tuple[IntArray, Float32Array]:
        """All points with squared distance < radius² (float32), in FLANN's unsorted order.

        Returns:
            (indices, squared distances as float32).
        """
        q = np.asarray(query, dtype=np.float32)
        r2 = np.float32(radius * radius)
        found_idx: list[IntArray] = []
        found_d: list[Float32Array] = []
        dists = np.zeros(3, dtype=np.float32)
        mindist = np.float32(0)
        for i in range(3):
            if q[i] < self.root_low[i]:
                dists[i] = (q[i] - self.root_low[i]) ** 2
                mindist += dists[i]
            if q[i] > self.root_high[i]:
                dists[i] = (q[i] - self.root_high[i]) ** 2
                mindist += dists[i]
        self._search(self.root, q, r2, mindist, dists, found_idx, found_d)
        if not found_idx:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.float32)
        return np.concatenate(found_idx), np.concatenate(found_d)

    def _search(
        self, node: int, q: Float32Array, r2: np.float32, mindist: np.float32, dists: Float32Array,
        out_idx: list[IntArray], out_d: list[Float32Array],
    ) -> None:
        if self.child1[node] < 0:
            lo, hi = self.left[node], self.right[node]
            diff = self.sorted_data[lo:hi] - q
            d = (diff[:, 0] * diff[:, 0] + diff[:, 1] * diff[:, 1]) + diff[:, 2] * diff[:, 2]
            keep = d < r2
            if keep.any():
                out_idx.append(self.order[lo:hi][keep])
                out_d.append(d[keep])
            return
        f = self.divfeat[node]
        val = q[f]
        diff1 = val - self.divlow[node]
        diff2 = val - self.divhigh[node]
        if diff1 + diff2 < 0:
            best, other = self.child1[node], self.child2[node]
            cut = (val - self.divhigh[node]) ** 2
        else:
            best, other = self.child2[node], self.child1[node]
            cut = (val - self.divlow[node]) ** 2
        self._search(best, q, r2, mindist, dists, out_idx, out_d)
        dst = dists[f]
        mindist = np.float32(mindist + cut - dst)
        dists[f] = cut
        if mindist <= r2:
            self._search(other, q, r2, mindist, dists, out_idx, out_d)
        dists[f] = dst

    def first_neighbourhoods(self, queries: FloatArray, radius: float) -> tuple[Neighbourhoods, Float32Array]:
        """Radius neighbourhoods whose *first* entry is the first neighbour FLANN would return.

        The rest of each list is in arbitrary order (statistics over it do not depend on order). The
        neighbour set is the float32 test d² < r² of FLANN; the first neighbour is the one reached first by
        the depth-first traversal (child on the query's side first), found without traversing: per pair, the
        path of the point from the root is compared bit by bit with the query's preferred sides.

        Returns:
            (neighbour lists, float32 squared distances per entry).
        """
        q32 = np.asarray(queries, dtype=np.float32)
        owner, index, _ = _radius_pairs(self.data.astype(np.float64), q32.astype(np.float64), radius * 1.0001, None,
                                        share=0.25)  # ~4x the memory per pair of a plain radius search
        diff = self.data[index] - q32[owner]
        sqr = (diff[:, 0] * diff[:, 0] + diff[:, 1] * diff[:, 1]) + diff[:, 2] * diff[:, 2]
        keep = sqr < np.float32(radius * radius)
        owner, index, sqr = owner[keep], index[keep], sqr[keep]
        n_query = len(q32)
        if len(index):
            nodes = self.point_nodes[index]
            valid = nodes >= 0
            nd = np.maximum(nodes, 0)
            feat = self.node_feat[nd]
            val = q32[owner[:, None], feat]
            pref = np.where(((val - self.node_low[nd]) + (val - self.node_high[nd])) < 0, 0, 1)
            bits = (valid & (self.point_sides[index] != pref)).astype(np.int64)
            weights = np.int64(1) << np.arange(self.depth - 1, -1, -1, dtype=np.int64)[: bits.shape[1]]
            key = (bits @ weights) * np.int64(len(self.data) + 1) + self.point_pos[index]
            order = np.lexsort((key, owner))
        else:
            order = np.zeros(0, dtype=np.int64)
        owner, index, sqr = owner[order], index[order], sqr[order]
        counts = np.bincount(owner, minlength=n_query)
        ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        return Neighbourhoods(ptr=ptr, index=index, sqr_dist=sqr.astype(np.float64)), sqr

    def radius_neighbourhoods(self, queries: FloatArray, radius: float) -> tuple[Neighbourhoods, Float32Array]:
        """Unsorted (FLANN-order) radius neighbourhoods of many queries.

        Returns:
            (neighbour lists in FLANN order, float32 squared distances per entry).
        """
        idx_parts: list[IntArray] = []
        d_parts: list[Float32Array] = []
        counts = np.zeros(len(queries), dtype=np.int64)
        for qi, q in enumerate(np.asarray(queries, dtype=np.float32)):
            idx, d = self.radius_search(q, radius)
            idx_parts.append(idx)
            d_parts.append(d)
            counts[qi] = len(idx)
        ptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        index = np.concatenate(idx_parts) if idx_parts else np.zeros(0, dtype=np.int64)
        sqr = np.concatenate(d_parts) if d_parts else np.zeros(0, dtype=np.float32)
        return Neighbourhoods(ptr=ptr, index=index, sqr_dist=sqr.astype(np.float64)), sqr
