"""Geometric primitives of table-top objects: classification, fitting, hollows and handles (§5.3).

Pure numpy/scipy. An object is one Euclidean cluster above the table plane; it is

1. **classified** as sphere / cylinder / box either by the surface-variation measure Δ with the
   thresholds of dissertation Table 5.4 (`classify_delta`), or by the one-hidden-layer MLP on the
   GRSD ‖ GPCSD descriptors (`MlpModel`, trained with scikit-learn's `MLPClassifier`);
2. **fitted**: plane by RANSAC + least squares (`fit_plane`), sphere and cylinder by Levenberg–Marquardt
   (`scipy.optimize.least_squares(method="lm")`, `fit_sphere`, `fit_cylinder`), box from the principal
   axes of its footprint on the table (`fit_box`);
3. checked for a **hollow** (an open cylinder shows its inner wall: side points whose viewpoint-oriented
   normal points toward the axis) and a **handle** (a protrusion: a cluster of points farther than
   radius + margin from the axis within the cylinder's height).

Every threshold is a field of `PrimitiveConfig` and documented in docs/grasping.md.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Literal, TypedDict, cast

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

from sa_cli.algorithms.perception.cloud import voxel_downsample as cloud_voxel_downsample
from sa_cli.algorithms.perception.descriptors import gpcsd, grsd
from sa_cli.algorithms.perception.geometry2d import min_area_rectangle
from sa_cli.algorithms.perception.surface import FlannKdTree, estimate_normals, surface_variation_delta
from sa_cli.data import FloatArray, IndexArray
from sa_cli.errors import ConfigError

__all__ = [
    "PRIMITIVE_CLASSES",
    "PrimitiveConfig",
    "ObjectModel",
    "MlpModel",
    "PlaneModel",
    "SphereModel",
    "CylinderModel",
    "BoxModel",
    "voxel_downsample",
    "object_features",
    "classify_delta",
    "fit_plane",
    "fit_sphere",
    "fit_cylinder",
    "fit_box",
    "detect_hollow",
    "detect_handle",
    "model_object",
]

PRIMITIVE_CLASSES = ("sphere", "cylinder", "box")


@dataclass(frozen=True)
class PrimitiveConfig:
    """Primitive classification and fitting options (TOML table ``[grasps.primitives]``).

    Attributes:
        voxel: object points are reduced to one centroid per voxel of this edge before anything else (m).
        normal_radius: radius of the PCA neighbourhood for normals (m).
        sigma_radius: radius of the neighbourhood of the surface variation σ (m). Δ depends on it.
        delta: flatness threshold δ on σ (Table 5.4: 0.01).
        edge_quantile: σ above this quantile are edges, excluded from Δ (Table 5.4: upper quartile).
        sphere_max_delta: Δ ≤ this → sphere (Table 5.4: 0.10).
        cylinder_max_delta: sphere_max_delta < Δ ≤ this → cylinder, else box (Table 5.4: 0.40).
        descriptor_radius: voxel leaf and search radius of GRSD / GPCSD (m).
        classifier: "mlp" (default) or "delta".
        upright_max_deg: a cylinder axis within this angle of the table normal is upright.
        hollow_min_inner: fraction of side points seeing the inner wall above which a cylinder is hollow.
        handle_margin: points farther than radius + this from the axis are protrusion candidates (m).
        handle_min_fraction: the largest protrusion cluster must hold this fraction of the object's points.
        handle_link: linking distance of protrusion clustering (m).
        lm_trim: after a first LM fit, points with |residual| > this × median |residual| (and > 2 mm) are
            dropped and the fit repeated (robustness to caps, handles and segmentation spill).
    """

    voxel: float = 0.004
    normal_radius: float = 0.015
    sigma_radius: float = 0.03
    delta: float = 0.01
    edge_quantile: float = 0.75
    sphere_max_delta: float = 0.10
    cylinder_max_delta: float = 0.40
    descriptor_radius: float = 0.02
    classifier: Literal["mlp", "delta"] = "mlp"
    upright_max_deg: float = 30.0
    hollow_min_inner: float = 0.08
    handle_margin: float = 0.012
    handle_min_fraction: float = 0.02
    handle_link: float = 0.012
    lm_trim: float = 3.0

    def validate(self) -> None:
        """Raises ConfigError on out-of-range values."""
        for name in ("voxel", "normal_radius", "sigma_radius", "delta", "descriptor_radius", "handle_margin",
                     "handle_link", "lm_trim"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"grasps.primitives.{name} must be > 0")
        if not 0 < self.edge_quantile <= 1:
            raise ConfigError("grasps.primitives.edge_quantile must be in (0, 1]")
        if not 0 <= self.sphere_max_delta < self.cylinder_max_delta <= 1:
            raise ConfigError("grasps.primitives: need 0 <= sphere_max_delta < cylinder_max_delta <= 1")
        if self.classifier not in ("mlp", "delta"):
            raise ConfigError("grasps.primitives.classifier must be 'mlp' or 'delta'")
        if not 0 < self.upright_max_deg < 90:
            raise ConfigError("grasps.primitives.upright_max_deg must be in (0, 90)")


# ------------------------------------------------------------------------------------------------
# fitted models


@dataclass(frozen=True)
class PlaneModel:
    """A plane n·x + d = 0 (unit n) with its inlier indices and RMS residual."""

    normal: FloatArray
    d: float
    inliers: IndexArray
    rms: float


@dataclass(frozen=True)
class SphereModel:
    """A sphere: centre (3,), radius, RMS radial residual, inlier indices."""

    center: FloatArray
    radius: float
    rms: float
    inliers: IndexArray


@dataclass(frozen=True)
class CylinderModel:
    """A cylinder: a point on the axis (3,), unit axis (3,), radius, RMS residual, inlier indices."""

    point: FloatArray
    axis: FloatArray
    radius: float
    rms: float
    inliers: IndexArray


@dataclass(frozen=True)
class BoxModel:
    """A box: centre (3,), rotation (3, 3) with columns = principal axes (long, short, up), size (3,)."""

    center: FloatArray
    rotation: FloatArray
    size: FloatArray


@dataclass(frozen=True)
class ObjectModel:
    """Everything perception knows about one object (input of `grasping.semantic_grasps`).

    Attributes:
        primitive: "sphere", "cylinder" or "box".
        center: (3,) object centre.
        up: (3,) unit table normal (toward the camera side).
        radius: sphere / cylinder radius (NaN for boxes).
        axis: (3,) cylinder axis, pointing up for upright ones (zeros otherwise).
        height: cylinder length along the axis / box height (m).
        orientation: "upright", "lateral" or "n/a".
        rotation: (3, 3) box axes (identity otherwise).
        size: (3,) box size (long, short, up) (zeros otherwise).
        hollow: an open cylinder.
        handle: a protrusion was found.
        handle_direction: (3,) unit horizontal direction from the axis to the handle (zeros if none).
        delta: Δ of the object.
        probabilities: classifier probabilities per class in `PRIMITIVE_CLASSES` order (Δ model: one-hot).
        rms: RMS residual of the fitted primitive (m).
        n_points: points of the object (after the voxel grid).
        classifier: which classifier decided.
    """

    primitive: str
    center: FloatArray
    up: FloatArray
    radius: float = float("nan")
    axis: FloatArray = field(default_factory=lambda: np.zeros(3))
    height: float = float("nan")
    orientation: str = "n/a"
    rotation: FloatArray = field(default_factory=lambda: np.eye(3))
    size: FloatArray = field(default_factory=lambda: np.zeros(3))
    hollow: bool = False
    handle: bool = False
    handle_direction: FloatArray = field(default_factory=lambda: np.zeros(3))
    delta: float = float("nan")
    probabilities: tuple[float, ...] = ()
    rms: float = float("nan")
    n_points: int = 0
    classifier: str = ""


# ------------------------------------------------------------------------------------------------
# features and classification


def voxel_downsample(points: ArrayLike, voxel: float) -> FloatArray:
    """One centroid per occupied voxel (cells floor(p / voxel)), ordered by cell key.

    Args:
        points: (N, 3) points.
        voxel: voxel edge (m).

    Returns:
        (M, 3) centroids (`cloud.voxel_downsample`, the package's one voxel grid, in float64).
    """
    return cloud_voxel_downsample(np.asarray(points, dtype=np.float64), voxel)[0]


def object_features(
    points: FloatArray, normals: FloatArray, cfg: PrimitiveConfig, tree: FlannKdTree | None = None
) -> FloatArray:
    """The MLP input of one object: GRSD (21) ‖ GPCSD (24), each normalised to sum 1 (45 values).

    Args:
        points: (N, 3) object points (already voxel-filtered).
        normals: (N, 3) their normals.
        cfg: options (`descriptor_radius`).
        tree: optional prebuilt FLANN-order tree of `points`.
    """
    tree = tree if tree is not None else FlannKdTree(points)
    g = grsd(points, normals, cfg.descriptor_radius, tree=tree).astype(np.float64)
    c = gpcsd(points, normals, cfg.descriptor_radius, tree=tree).astype(np.float64)
    g /= max(g.sum(), 1.0)
    c /= max(c.sum(), 1.0)
    return np.concatenate([g, c])


def classify_delta(delta: float, cfg: PrimitiveConfig) -> str:
    """Table 5.4: sphere if Δ ≤ 0.10, cylinder if 0.10 < Δ ≤ 0.40, box otherwise (thresholds from `cfg`)."""
    if not np.isfinite(delta):
        return "box"
    if delta <= cfg.sphere_max_delta:
        return "sphere"
    if delta <= cfg.cylinder_max_delta:
        return "cylinder"
    return "box"


@dataclass(frozen=True)
class MlpModel:
    """A trained one-hidden-layer MLP (ReLU, softmax) with its input standardisation.

    Evaluated in numpy so that the library needs scikit-learn only for training (`train`).

    Attributes:
        mean, scale: (F,) standardisation of the inputs.
        w1 (F, H), b1 (H,), w2 (H, C), b2 (C,): layer weights.
        classes: class names in output order.
    """

    mean: FloatArray
    scale: FloatArray
    w1: FloatArray
    b1: FloatArray
    w2: FloatArray
    b2: FloatArray
    classes: tuple[str, ...] = PRIMITIVE_CLASSES

    def predict_proba(self, features: FloatArray) -> FloatArray:
        """Class probabilities (N, C) of feature rows (N, F)."""
        x = (np.atleast_2d(features) - self.mean) / self.scale
        h = np.maximum(x @ self.w1 + self.b1, 0.0)
        z = h @ self.w2 + self.b2
        if z.shape[1] == 1:  # binary sklearn output: logistic of the positive class
            p1 = 1.0 / (1.0 + np.exp(-z[:, 0]))
            return np.stack([1 - p1, p1], axis=1)
        z = z - z.max(axis=1, keepdims=True)
        e = np.exp(z)
        proba: FloatArray = e / e.sum(axis=1, keepdims=True)  # numpy's stubs lose the dtype of a 2-D matmul
        return proba

    def predict(self, features: FloatArray) -> list[str]:
        """Most probable class name of each feature row."""
        return [self.classes[i] for i in np.argmax(self.predict_proba(features), axis=1)]

    @classmethod
    def train(
        cls, features: ArrayLike, labels: list[str], seed: int = 0, hidden: int = 10, max_iter: int = 5000
    ) -> MlpModel:
        """Fit scikit-learn's `MLPClassifier` (one hidden layer of `hidden`, ReLU, Adam, seeded).

        Args:
            features: (N, F) training rows.
            labels: N class names (from `PRIMITIVE_CLASSES`).
            seed: `random_state` of the MLP.
            hidden: hidden units (dissertation: 10).
            max_iter: Adam epochs at most.
        """
        from sklearn.neural_network import MLPClassifier

        x = np.asarray(features, dtype=np.float64)
        mean = x.mean(axis=0)
        scale = x.std(axis=0)
        scale = np.where(scale > 1e-12, scale, 1.0)
        clf = MLPClassifier(hidden_layer_sizes=(hidden,), activation="relu", max_iter=max_iter, random_state=seed,
                            alpha=1e-3, tol=1e-6, n_iter_no_change=50)
        clf.fit((x - mean) / scale, list(labels))
        classes = tuple(str(c) for c in clf.classes_)
        return cls(mean=mean, scale=scale, w1=clf.coefs_[0], b1=clf.intercepts_[0], w2=clf.coefs_[1],
                   b2=clf.intercepts_[1], classes=classes)

    def to_dict(self) -> dict[str, object]:
        """Plain lists, for JSON."""
        return {"mean": self.mean.tolist(), "scale": self.scale.tolist(), "w1": self.w1.tolist(),
                "b1": self.b1.tolist(), "w2": self.w2.tolist(), "b2": self.b2.tolist(),
                "classes": list(self.classes)}

    @classmethod
    def from_dict(cls, data: Mapping[str, object]) -> MlpModel:
        """Inverse of `to_dict`.

        Raises:
            ConfigError: missing or malformed entries.
        """
        try:
            # "classes" is a list of names; anything else raises TypeError here, reported as malformed
            classes = tuple(str(c) for c in cast("Iterable[object]", data["classes"]))
            return cls(**{k: np.asarray(data[k], dtype=np.float64) for k in ("mean", "scale", "w1", "b1", "w2", "b2")},
                       classes=classes)
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"malformed MLP model: {exc}") from None


# ------------------------------------------------------------------------------------------------
# fitting


def _orthonormal(axis: FloatArray) -> tuple[FloatArray, FloatArray]:
    a = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(a, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(a, u)


def fit_plane(points: ArrayLike, threshold: float, seed: int = 0, iterations: int = 200) -> PlaneModel:
    """RANSAC plane (3-point hypotheses, seeded) refined by least squares on the inliers (PCA).

    Args:
        points: (N, 3) points, N ≥ 3.
        threshold: inlier distance (m).
        seed: RNG seed.
        iterations: hypotheses.

    Raises:
        ValueError: fewer than 3 points.
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 3:
        raise ValueError("need at least 3 points for a plane")
    rng = np.random.default_rng(seed)
    samples = np.stack([rng.choice(len(pts), 3, replace=False) for _ in range(iterations)])
    a, b, c = pts[samples[:, 0]], pts[samples[:, 1]], pts[samples[:, 2]]
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1)
    good = norm > 1e-12
    n, a = n[good] / norm[good, None], a[good]
    d = -np.einsum("ij,ij->i", n, a)
    counts = (np.abs(pts @ n.T + d) < threshold).sum(axis=0)
    best = int(np.argmax(counts))
    inl = np.flatnonzero(np.abs(pts @ n[best] + d[best]) < threshold)
    centroid = pts[inl].mean(axis=0)
    _, _, vt = np.linalg.svd(pts[inl] - centroid, full_matrices=False)
    normal = vt[2]
    dd = -float(normal @ centroid)
    inl = np.flatnonzero(np.abs(pts @ normal + dd) < threshold)
    rms = float(np.sqrt(np.mean((pts[inl] @ normal + dd) ** 2))) if len(inl) else float("nan")
    return PlaneModel(normal=normal, d=dd, inliers=inl, rms=rms)


LM_MAX_POINTS = 800


def _trimmed_lm(
    residual_fn: Callable[[FloatArray, FloatArray], FloatArray], x0: FloatArray, pts: FloatArray, trim: float
) -> tuple[FloatArray, FloatArray]:
    """LM fit, drop outliers (> trim × median |r| and > 2 mm), refit; returns (params, inlier mask).

    At most `LM_MAX_POINTS` evenly strided points enter each LM solve (the fit is over-determined by
    hundreds of points either way); residuals and inliers are reported for all points.
    """
    keep = np.ones(len(pts), dtype=bool)
    x = np.asarray(x0, dtype=np.float64)
    for _ in range(2):
        if keep.sum() < len(x) + 1:
            break
        sel = np.flatnonzero(keep)
        sel = sel[:: max(1, len(sel) // LM_MAX_POINTS)]
        sol = least_squares(residual_fn, x, args=(pts[sel],), method="lm")
        x = sol.x
        r = np.abs(residual_fn(x, pts))
        med = float(np.median(r[keep]))
        keep = r <= max(trim * med, 0.002)
    return x, keep


def _sphere_residual(x: FloatArray, pts: FloatArray) -> FloatArray:
    r: FloatArray = np.linalg.norm(pts - x[:3], axis=1) - x[3]
    return r


def fit_sphere(points: ArrayLike, trim: float = 3.0) -> SphereModel:
    """Sphere by algebraic least squares, refined by Levenberg–Marquardt on the radial residual.

    Args:
        points: (N, 3) points, N ≥ 4.
        trim: outlier trimming factor (see `PrimitiveConfig.lm_trim`).

    Raises:
        ValueError: fewer than 4 points.
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 4:
        raise ValueError("need at least 4 points for a sphere")
    a = np.c_[2 * pts, np.ones(len(pts))]
    sol, *_ = np.linalg.lstsq(a, (pts ** 2).sum(axis=1), rcond=None)
    c = sol[:3]
    r = float(np.sqrt(max(sol[3] + c @ c, 1e-12)))
    x, keep = _trimmed_lm(_sphere_residual, np.r_[c, r], pts, trim)
    res = _sphere_residual(x, pts[keep])
    return SphereModel(center=x[:3], radius=float(abs(x[3])), rms=float(np.sqrt(np.mean(res ** 2))),
                       inliers=np.flatnonzero(keep))


def _cylinder_params_to_axis(x: FloatArray, base_point: FloatArray, u: FloatArray, v: FloatArray,
                             a0: FloatArray) -> tuple[FloatArray, FloatArray]:
    axis = a0 + x[0] * u + x[1] * v
    axis = axis / np.linalg.norm(axis)
    point = base_point + x[2] * u + x[3] * v
    return point, axis


def fit_cylinder(points: ArrayLike, axis0: ArrayLike, trim: float = 3.0) -> CylinderModel:
    """Cylinder by Levenberg–Marquardt from an initial axis direction.

    The initial axis point and radius come from an algebraic circle fit of the points projected onto the
    plane perpendicular to `axis0`; LM then refines two axis-tilt parameters, two axis-offset parameters
    and the radius on the residual (distance to axis − radius).

    Args:
        points: (N, 3) points, N ≥ 6.
        axis0: (3,) initial axis direction.
        trim: outlier trimming factor.

    Raises:
        ValueError: fewer than 6 points.
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 6:
        raise ValueError("need at least 6 points for a cylinder")
    a0 = np.asarray(axis0, dtype=np.float64)
    a0 = a0 / np.linalg.norm(a0)
    u, v = _orthonormal(a0)
    centroid = pts.mean(axis=0)
    p2 = np.c_[(pts - centroid) @ u, (pts - centroid) @ v]
    aa = np.c_[2 * p2, np.ones(len(p2))]
    sol, *_ = np.linalg.lstsq(aa, (p2 ** 2).sum(axis=1), rcond=None)
    c2 = sol[:2]
    r0 = float(np.sqrt(max(sol[2] + c2 @ c2, 1e-12)))
    base = centroid + c2[0] * u + c2[1] * v

    def residual(x: FloatArray, p: FloatArray) -> FloatArray:
        point, axis = _cylinder_params_to_axis(x, base, u, v, a0)
        d = p - point
        radial = d - np.outer(d @ axis, axis)
        r: FloatArray = np.linalg.norm(radial, axis=1) - x[4]
        return r

    x, keep = _trimmed_lm(residual, np.array([0.0, 0.0, 0.0, 0.0, r0]), pts, trim)
    point, axis = _cylinder_params_to_axis(x, base, u, v, a0)
    res = residual(x, pts[keep])
    return CylinderModel(point=point, axis=axis, radius=float(abs(x[4])), rms=float(np.sqrt(np.mean(res ** 2))),
                         inliers=np.flatnonzero(keep))


def fit_box(points: ArrayLike, up: FloatArray, table_d: float) -> BoxModel:
    """Box from the principal axes of its footprint: the minimum-area rectangle of the points projected
    on the table plane gives the two horizontal axes and sizes; the height is the highest point above the
    table.

    Args:
        points: (N, 3) object points.
        up: (3,) unit table normal.
        table_d: plane offset (up·x + table_d = 0 on the table).
    """
    pts = np.asarray(points, dtype=np.float64)
    up = up / np.linalg.norm(up)
    e1, e2 = _orthonormal(up)
    p2 = np.c_[pts @ e1, pts @ e2]
    height = pts @ up + table_d
    try:
        rect = min_area_rectangle(p2)
        ang, (length, width), c2 = rect.angle, rect.size, rect.center
    except ValueError:
        ang, length, width, c2 = 0.0, float(np.ptp(p2[:, 0])), float(np.ptp(p2[:, 1])), p2.mean(axis=0)
    long_axis = np.cos(ang) * e1 + np.sin(ang) * e2
    short_axis = np.cross(up, long_axis)
    h = float(max(np.percentile(height, 99), 1e-3))
    foot = c2[0] * e1 + c2[1] * e2
    # the footprint point lies on the table plane: move it to the plane, then up half the height
    foot = foot - (foot @ up + table_d) * up
    center = foot + up * (h / 2)
    rot = np.stack([long_axis, short_axis, up], axis=1)
    return BoxModel(center=center, rotation=rot, size=np.array([length, width, h]))


def detect_hollow(
    points: FloatArray, normals: FloatArray, cyl: CylinderModel, cfg: PrimitiveConfig
) -> tuple[bool, float]:
    """An open (hollow) upright cylinder shows its inner wall: side points whose normal, oriented toward
    the viewpoint, points toward the axis.

    Returns:
        (hollow, fraction of side points that see the inner wall).
    """
    d = points - cyl.point
    radial = d - np.outer(d @ cyl.axis, cyl.axis)
    rn = np.linalg.norm(radial, axis=1)
    ok = (rn > 1e-6) & np.isfinite(normals).all(axis=1)
    side = ok & (np.abs(normals @ cyl.axis) < 0.5)
    if side.sum() < 10:
        return False, 0.0
    outward = np.einsum("ij,ij->i", normals[side], radial[side] / rn[side, None])
    frac = float(np.mean(outward < -0.3))
    return frac >= cfg.hollow_min_inner, frac


def detect_handle(points: FloatArray, cyl: CylinderModel, height_range: tuple[float, float], up: FloatArray,
                  cfg: PrimitiveConfig) -> tuple[bool, FloatArray]:
    """A handle is a protrusion: the largest cluster of points farther than radius + margin from the axis,
    within the cylinder's height, holding at least `handle_min_fraction` of the points.

    Returns:
        (found, unit horizontal direction from the axis toward the handle).
    """
    d = points - cyl.point
    along = d @ cyl.axis
    radial = d - np.outer(along, cyl.axis)
    rn = np.linalg.norm(radial, axis=1)
    lo, hi = height_range
    cand = np.flatnonzero((rn > cyl.radius + cfg.handle_margin) & (along > lo) & (along < hi))
    if len(cand) < max(5, int(cfg.handle_min_fraction * len(points))):
        return False, np.zeros(3)
    tree = cKDTree(points[cand])
    pairs = tree.query_pairs(cfg.handle_link, output_type="ndarray")
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(cand)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n)) if len(pairs) else \
        coo_matrix((n, n))
    _, comp = connected_components(graph, directed=False)
    sizes = np.bincount(comp)
    big = int(np.argmax(sizes))
    if sizes[big] < max(5, int(cfg.handle_min_fraction * len(points))):
        return False, np.zeros(3)
    sel = cand[comp == big]
    direction = radial[sel].mean(axis=0)
    direction = direction - (direction @ up) * up
    norm = np.linalg.norm(direction)
    if norm < 1e-9:
        return False, np.zeros(3)
    return True, direction / norm


# ------------------------------------------------------------------------------------------------
# the whole object


class _Common(TypedDict):
    """The `ObjectModel` fields every primitive fills the same way."""

    up: FloatArray
    delta: float
    probabilities: tuple[float, ...]
    n_points: int
    classifier: str


def model_object(
    points: ArrayLike,
    plane: FloatArray,
    cfg: PrimitiveConfig,
    *,
    viewpoint: ArrayLike | None = None,
    mlp: MlpModel | None = None,
) -> tuple[ObjectModel, FloatArray]:
    """Classify and fit one object cluster.

    Args:
        points: (N, 3) object points (sensor frame).
        plane: (4,) table plane (a, b, c, d), normal toward the camera side.
        cfg: options.
        viewpoint: sensor origin in the same frame (default: the origin).
        mlp: trained classifier (required when ``cfg.classifier == "mlp"``).

    Returns:
        (the object model, its 45 MLP features).

    Raises:
        ValueError: too few points, or the MLP classifier requested without a model.
    """
    vp = np.zeros(3) if viewpoint is None else np.asarray(viewpoint, dtype=np.float64)
    pts = voxel_downsample(points, cfg.voxel)
    if len(pts) < 20:
        raise ValueError(f"object has only {len(pts)} voxels (need 20)")
    nrm = float(np.linalg.norm(plane[:3]))
    up, table_d = np.asarray(plane[:3], dtype=np.float64) / nrm, float(plane[3]) / nrm
    tree = cKDTree(pts)
    normals, _ = estimate_normals(pts, radius=cfg.normal_radius, viewpoint=tuple(vp), tree=tree)
    _, sigma = estimate_normals(pts, radius=cfg.sigma_radius, viewpoint=tuple(vp), tree=tree)
    delta = surface_variation_delta(sigma, cfg.delta, cfg.edge_quantile)
    good = np.isfinite(normals).all(axis=1)
    feats = object_features(pts[good], normals[good], cfg)
    if cfg.classifier == "mlp":
        if mlp is None:
            raise ValueError("classifier 'mlp' needs a trained model")
        proba = mlp.predict_proba(feats)[0]
        probs = {c: float(p) for c, p in zip(mlp.classes, proba, strict=True)}
        primitive = max(probs, key=probs.__getitem__)
    else:
        primitive = classify_delta(delta, cfg)
        probs = {c: float(c == primitive) for c in PRIMITIVE_CLASSES}
    prob_t = tuple(probs.get(c, 0.0) for c in PRIMITIVE_CLASSES)
    common: _Common = {"up": up, "delta": delta, "probabilities": prob_t, "n_points": len(pts),
                       "classifier": cfg.classifier}
    if primitive == "sphere":
        sph = fit_sphere(pts, cfg.lm_trim)
        return ObjectModel(primitive="sphere", center=sph.center, radius=sph.radius, rms=sph.rms, **common), feats
    if primitive == "box":
        box = fit_box(pts, up, table_d)
        return ObjectModel(primitive="box", center=box.center, rotation=box.rotation, size=box.size,
                           height=float(box.size[2]), **common), feats

    # cylinder: try the upright hypothesis (axis = table normal) and the lateral one (axis = longest
    # horizontal extent); keep the better fit. Cap points (normal along the axis) are left out of the fit.
    e1, e2 = _orthonormal(up)
    p2 = np.c_[pts @ e1, pts @ e2]
    p2c = p2 - p2.mean(axis=0)
    _, _, vt = np.linalg.svd(p2c, full_matrices=False)
    horiz = vt[0, 0] * e1 + vt[0, 1] * e2
    fits = []
    for axis0 in (up, horiz):
        side = good & (np.abs(normals @ axis0) < 0.7)
        use = pts[side] if side.sum() >= 20 else pts
        try:
            fit = fit_cylinder(use, axis0, cfg.lm_trim)
        except ValueError:
            continue
        fits.append(fit)
    if not fits:
        raise ValueError("cylinder fit failed")
    upright_fit = fits[0]
    tilt = np.degrees(np.arccos(min(1.0, abs(float(upright_fit.axis @ up)))))
    # prefer upright unless the lateral fit is clearly better or the upright fit tilted away
    lateral_fit = fits[1] if len(fits) > 1 else None
    half_extent = 0.5 * float(np.ptp(p2 @ vt[0]))
    choose_lateral = lateral_fit is not None and (
        tilt > cfg.upright_max_deg or lateral_fit.rms < 0.6 * upright_fit.rms
        or upright_fit.radius > 1.5 * half_extent
    )
    cyl = lateral_fit if choose_lateral else upright_fit
    assert cyl is not None
    axis = cyl.axis.copy()
    ang = np.degrees(np.arccos(min(1.0, abs(float(axis @ up)))))
    orientation = "upright" if ang <= cfg.upright_max_deg else "lateral"
    if orientation == "upright" and axis @ up < 0:
        axis = -axis
    along = (pts - cyl.point) @ axis
    if orientation == "upright":
        # the bottom stands on the table; the top is the highest point along the axis
        top = float(np.percentile(along, 99.5))
        base_along = float(-(cyl.point @ up + table_d) / max(float(axis @ up), 1e-6))
        lo, hi = base_along, top
    else:
        lo, hi = float(np.percentile(along, 0.5)), float(np.percentile(along, 99.5))
    center = cyl.point + axis * (lo + hi) / 2
    cyl_c = CylinderModel(point=cyl.point, axis=axis, radius=cyl.radius, rms=cyl.rms, inliers=cyl.inliers)
    hollow = False
    handle, handle_dir = False, np.zeros(3)
    if orientation == "upright":
        hollow, _ = detect_hollow(pts, normals, cyl_c, cfg)
        handle, handle_dir = detect_handle(pts, cyl_c, (lo + 0.01, hi - 0.005), up, cfg)
    return ObjectModel(primitive="cylinder", center=center, radius=cyl.radius, axis=axis, height=float(hi - lo),
                       orientation=orientation, hollow=hollow, handle=handle, handle_direction=handle_dir,
                       rms=cyl.rms, **common), feats
