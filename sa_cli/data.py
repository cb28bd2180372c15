"""The data contracts of `sa`: the canonical `Trial` (and its parts) and the point-cloud `Cloud`.

A leaf module: it imports only numpy, the standard library and `sa_cli.errors`, so a tool that only reads
or builds trials or clouds does not pull in the reader/writer stack (pandas, pyarrow, mcap, rosbags) or
scipy. `sa_cli.replay.trial` and `sa_cli.algorithms.perception.cloud` re-export these names.

`Trial`: one trial's metadata and arrays on one clock at the analysis rate (DESIGN §2).

Every later stage (inference, statistics, simulation, robot replay) takes `Trial` objects and never
looks at a recording again. Arrays are numpy; times are seconds from the trial start (``t[0] == 0``);
the absolute start is kept in integer nanoseconds (`start_ns`).

Conventions:
    x        (N, 3)  end-effector position in the base frame, metres.
    q        (N, 4)  end-effector orientation, quaternion **(x, y, z, w)**.
    u_h      (N, 6)  user command in the task frame: (vx, vy, vz, wx, wy, wz), m/s and rad/s,
                     zero outside the DoFs of the active mode.
    gripper  (N,)    user gripper velocity command.
    mode     (N,)    active control-mode index (int); each change is one mode switch.
    goals    (G, 7)  candidate goal poses: position (3) + quaternion (x, y, z, w).
    true_goal (N,)   index into `goals` of the intended goal at each step (-1 when unknown);
                     piecewise when the participant pressed the goal-change button.

`Cloud`: a point cloud as numpy arrays (DESIGN §1, §5); coordinates are float64 metres, readers live in
`sa_cli.replay.clouds`, the processing in `sa_cli.algorithms.perception`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from sa_cli.errors import SchemaError

# Array annotations with a concrete dtype: mypy reads a bare ``np.ndarray`` as ``ndarray[Any, dtype[Any]]``,
# which the strict packages (algorithms, stats, replay, data) do not allow (pyproject.toml [tool.mypy]).
FloatArray = NDArray[np.float64]
Float32Array = NDArray[np.float32]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]
ByteArray = NDArray[np.uint8]
StrArray = NDArray[np.str_]
ObjectArray = NDArray[np.object_]
# An array whose dtype is known only at run time (a decoded message column, a cloud's extra per-point fields);
# ``NDArray[np.generic]`` would leave the scalar's item type ``Any``. A string: numpy scalars are not
# subscriptable at run time.
GenericArray: TypeAlias = "NDArray[np.generic[object]]"
# Indices as numpy returns them (np.flatnonzero, np.argsort, np.nonzero: the platform's intp); int64 arrays fit.
IndexArray = NDArray[np.intp]
#: Confidence threshold of the "confident" step label (C > 0.3, dissertation §6.6): the default of
#: `InferenceConfig.confidence_threshold` and of the statistics' labels. It lives in this leaf module because
#: both layers need it and neither may import the other (docs/architecture.md).
CONFIDENCE_THRESHOLD: float = 0.3
# A parsed JSON/TOML object (manifests, configs, metadata): values are narrowed where they are read.
JsonDict = dict[str, object]

__all__ = [
    "CONFIDENCE_THRESHOLD",
    "BoolArray",
    "ByteArray",
    "Float32Array",
    "FloatArray",
    "GenericArray",
    "IndexArray",
    "IntArray",
    "JsonDict",
    "ObjectArray",
    "StrArray",
    "GROUPS",
    "INTERFACES",
    "MM_MEDIAN_RANGE",
    "SCHEMA_VERSION",
    "STAGES",
    "Cloud",
    "GoalChange",
    "HumanPrediction",
    "Trial",
    "TrialEvent",
    "TrialInfo",
    "detect_units",
    "make_cloud",
    "unpack_rgb",
]

GROUPS = ("uninjured", "end_user")
INTERFACES = ("joystick3", "joystick2", "snp", "headarray", "bmi")
STAGES = ("training", "teleop", "shared")
SCHEMA_VERSION = 1


@dataclass(frozen=True)
class TrialInfo:
    """Trial metadata, as carried by `/sa/trial` (`sa_msgs/msg/TrialInfo`)."""

    study: str = ""
    subject: str = ""
    group: str = "uninjured"
    interface: str = "joystick3"
    task: str = ""
    trial: int = 0
    stage: str = "teleop"
    assistance: str = "none"
    change_of_intent: bool = False
    goal_names: tuple[str, ...] = ()
    initial_goal: str = ""
    schema_version: int = SCHEMA_VERSION


@dataclass(frozen=True)
class TrialEvent:
    """A `/sa/event` message: kind is `start`, `goal_reached`, `grasp_closed`, `end` (or a BMI segment)."""

    t: float
    kind: str
    goal: str = ""


@dataclass(frozen=True)
class GoalChange:
    """A `/sa/goal_change` press: the participant's intent changed from one goal to another at `t`."""

    t: float
    from_goal: str
    to_goal: str


@dataclass(frozen=True)
class HumanPrediction:
    """A `/sa/human_prediction` message: an observer's guess at `t` (empty goal = "not sure")."""

    t: float
    observer: str
    goal: str


def _ro(a: object, dtype: type[np.float64] | type[np.int64] = np.float64) -> GenericArray | None:
    if a is None:
        return None
    out = np.array(a, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Trial:
    """One trial on the analysis clock. Build with `Trial.create` (which validates and freezes arrays)."""

    info: TrialInfo
    trial_id: str
    source: str
    start_ns: int
    t: FloatArray
    x: FloatArray
    q: FloatArray
    u_h: FloatArray
    gripper: FloatArray
    mode: IntArray
    goals: FloatArray
    goal_names: tuple[str, ...]
    true_goal: IntArray
    # Optional recorded streams (None when not recorded).
    alpha: FloatArray | None = None  # (N,) online blending weight
    confidence: FloatArray | None = None  # (N,) online confidence
    predicted_goal: IntArray | None = None  # (N,) int, online g*
    belief: FloatArray | None = None  # (N, G) online belief
    u_r: FloatArray | None = None  # (N, 6) autonomy command toward g*
    u_robot: FloatArray | None = None  # (N, 6) executed (blended) command
    joints: FloatArray | None = None  # (N, J) joint positions, rad
    joint_names: tuple[str, ...] = ()
    raw_axes: FloatArray | None = None  # (N, A) raw interface axes (/sa/interface/raw)
    raw_buttons: FloatArray | None = None  # (N, K) raw interface buttons
    body: FloatArray | None = None  # (N, 8) BMI body signals
    mode_names: tuple[str, ...] = ()
    events: tuple[TrialEvent, ...] = ()
    goal_changes: tuple[GoalChange, ...] = ()
    human_predictions: tuple[HumanPrediction, ...] = ()
    extra: dict[str, object] = field(default_factory=dict)
    success: bool | None = None  # the recording's own task-success flag (HARMONIC goal_success), if any

    @classmethod
    def create(cls, **kwargs: object) -> Trial:
        """Build a trial, copying arrays to read-only numpy arrays of the right dtype, then validate."""
        int_fields = {"mode", "true_goal", "predicted_goal"}
        array_fields = {
            "t", "x", "q", "u_h", "gripper", "mode", "goals", "true_goal", "alpha", "confidence",
            "predicted_goal", "belief", "u_r", "u_robot", "joints", "raw_axes", "raw_buttons", "body",
        }
        for name in array_fields & set(kwargs):
            kwargs[name] = _ro(kwargs[name], np.int64 if name in int_fields else np.float64)
        for name in ("goal_names", "joint_names", "mode_names", "events", "goal_changes", "human_predictions"):
            if name in kwargs:
                value = kwargs[name]
                if not isinstance(value, Iterable):  # what tuple() itself would raise, with the field named
                    raise TypeError(f"Trial.create: {name} must be iterable, got {type(value).__name__}")
                kwargs[name] = tuple(value)
        # The arrays were just given their dtypes above; every field is checked by validate() below.
        trial = cls(**kwargs)  # type: ignore[arg-type]
        trial.validate()
        return trial

    @property
    def n_steps(self) -> int:
        return int(self.t.shape[0])

    @property
    def n_goals(self) -> int:
        return int(self.goals.shape[0])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if self.n_steps else 0.0

    def with_(self, **changes: object) -> Trial:
        """A copy with some fields replaced (validated again)."""
        return Trial.create(**{**self.__dict__, **changes})

    def validate(self) -> None:
        """Check shapes and values.

        Raises:
            SchemaError: naming the trial's source and the inconsistent field.
        """
        n, g = self.t.shape[0], self.goals.shape[0] if self.goals.ndim == 2 else -1

        def bad(msg: str) -> SchemaError:
            return SchemaError(f"trial {self.trial_id}: {msg}", self.source or None)

        if self.t.ndim != 1:
            raise bad("t must be 1-D")
        if n and np.any(np.diff(self.t) <= 0):
            raise bad("t must be strictly increasing")
        shapes = {"x": (n, 3), "q": (n, 4), "u_h": (n, 6), "gripper": (n,), "mode": (n,), "true_goal": (n,)}
        for name, shape in shapes.items():
            if getattr(self, name).shape != shape:
                raise bad(f"{name} has shape {getattr(self, name).shape}, expected {shape}")
        if self.goals.ndim != 2 or self.goals.shape[1] != 7:
            raise bad(f"goals has shape {self.goals.shape}, expected (G, 7)")
        if len(self.goal_names) != g:
            raise bad(f"{len(self.goal_names)} goal names for {g} goals")
        if n and (self.true_goal.min() < -1 or self.true_goal.max() >= g):
            raise bad("true_goal indexes outside the goal set")
        optional = {
            "alpha": (n,), "confidence": (n,), "predicted_goal": (n,), "belief": (n, g),
            "u_r": (n, 6), "u_robot": (n, 6),
        }
        for name, shape in optional.items():
            value = getattr(self, name)
            if value is not None and value.shape != shape:
                raise bad(f"{name} has shape {value.shape}, expected {shape}")
        for name in ("joints", "raw_axes", "raw_buttons", "body"):
            value = getattr(self, name)
            if value is not None and (value.ndim != 2 or value.shape[0] != n):
                raise bad(f"{name} has shape {value.shape}, expected ({n}, k)")
        if self.joints is not None and self.joint_names and len(self.joint_names) != self.joints.shape[1]:
            raise bad("joint_names do not match joints")

    def equals(self, other: Trial, atol: float = 1e-9) -> bool:
        """Arrays equal to `atol`, metadata exactly (used by round-trip tests)."""
        return not self.differences(other, atol)

    def differences(self, other: Trial, atol: float = 1e-9) -> list[str]:
        """Names of the fields in which two trials differ (arrays compared to `atol`)."""
        out = []
        for name in self.__dataclass_fields__:
            a, b = getattr(self, name), getattr(other, name)
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if a is None or b is None or a.shape != b.shape or not np.allclose(a, b, atol=atol, rtol=0):
                    out.append(name)
            elif name in ("source", "extra"):
                continue
            elif isinstance(a, tuple) and a and isinstance(a[0], (TrialEvent, GoalChange, HumanPrediction)):
                if len(a) != len(b) or any(
                    abs(x.t - y.t) > atol or replace(x, t=0) != replace(y, t=0) for x, y in zip(a, b, strict=True)
                ):
                    out.append(name)
            elif a != b:
                out.append(name)
        return out


@dataclass(frozen=True)
class Cloud:
    """A point cloud with optional per-point colour and labels.

    Attributes:
        xyz: (N, 3) float64 finite points, metres.
        rgb: (N, 3) uint8 colours or None.
        label: (N,) int64 labels (e.g. mOSD ground truth) or None.
        fields: other per-point fields kept from the file (name -> (N,) or (N, k) array).
        original_index: (N,) int64 index of each point in the source (row-major for organized
            clouds), so results can be reported against the file's point order.
        shape: (height, width) of an organized cloud, else None.
        n_source: number of points in the source, NaNs included.
        nan_dropped: how many source points were dropped because a coordinate was not finite.
        units: "m" (after any conversion) — see `scale_applied`.
        scale_applied: factor applied to the source coordinates (0.001 when millimetres were detected).
        source: where the cloud came from (path, path#topic[index]), for messages.
        frame_id: frame of the coordinates ("" when unknown).
        meta: arrays of the source that are not per-point (e.g. an NPZ's ``world_from_camera``), and numpy
            scalars (a PointCloud2 message's ``stamp_ns``).
    """

    xyz: FloatArray
    rgb: ByteArray | None = None
    label: IntArray | None = None
    fields: dict[str, GenericArray] = field(default_factory=dict)
    original_index: IntArray | None = None
    shape: tuple[int, int] | None = None
    n_source: int = 0
    nan_dropped: int = 0
    units: str = "m"
    scale_applied: float = 1.0
    source: str = ""
    frame_id: str = ""
    meta: dict[str, GenericArray | np.generic[object]] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.xyz.shape[0])

    @property
    def organized(self) -> bool:
        """True when the source was an organized (height > 1) cloud."""
        return self.shape is not None and self.shape[0] > 1

    def grid(self, values: ArrayLike, fill: float = np.nan) -> GenericArray:
        """Scatter per-point `values` back onto the organized (height, width) grid.

        Args:
            values: (N,) or (N, k) array aligned with `xyz`.
            fill: value of the grid cells whose source point was dropped.

        Returns:
            (height, width[, k]) array.

        Raises:
            ValueError: the cloud is not organized.
        """
        if self.shape is None or self.original_index is None:
            raise ValueError("cloud is not organized")
        vals: GenericArray = np.asarray(values)
        out = np.full((self.shape[0] * self.shape[1], *vals.shape[1:]), fill, dtype=np.result_type(vals, fill))
        out[self.original_index] = vals
        grid: GenericArray = out.reshape(*self.shape, *vals.shape[1:])
        return grid

    def subset(self, indices: ArrayLike) -> Cloud:
        """A new Cloud holding only `indices` (bookkeeping fields follow)."""
        idx = np.asarray(indices, dtype=np.int64)
        return Cloud(
            xyz=self.xyz[idx],
            rgb=None if self.rgb is None else self.rgb[idx],
            label=None if self.label is None else self.label[idx],
            fields={k: v[idx] for k, v in self.fields.items()},
            original_index=None if self.original_index is None else self.original_index[idx],
            shape=None,
            n_source=self.n_source,
            nan_dropped=self.nan_dropped,
            units=self.units,
            scale_applied=self.scale_applied,
            source=self.source,
            frame_id=self.frame_id,
            meta=self.meta,
        )


#: Median point distance above which a cloud is taken to be in millimetres (no indoor RGB-D or
#: laser scene of a table-top or a room has a median range over 20 m; in millimetres it is > 200).
MM_MEDIAN_RANGE = 20.0


def detect_units(xyz: FloatArray) -> str:
    """Guess whether coordinates are metres or millimetres from the median point range.

    Args:
        xyz: (N, 3) finite points.

    Returns:
        "mm" when the median distance from the origin exceeds `MM_MEDIAN_RANGE`, else "m".
    """
    if len(xyz) == 0:
        return "m"
    return "mm" if float(np.median(np.linalg.norm(xyz, axis=1))) > MM_MEDIAN_RANGE else "m"


def make_cloud(
    xyz: ArrayLike,
    *,
    rgb: ArrayLike | None = None,
    label: ArrayLike | None = None,
    fields: Mapping[str, ArrayLike] | None = None,
    shape: tuple[int, int] | None = None,
    units: str = "auto",
    source: str = "",
    frame_id: str = "",
) -> Cloud:
    """Build a `Cloud` from raw arrays: drop non-finite points (counted), check units.

    Args:
        xyz: (N, 3) (or (H, W, 3) for an organized cloud) coordinates, any float type.
        rgb: matching colours (uint8), optional.
        label: matching integer labels, optional.
        fields: other matching per-point arrays, kept.
        shape: (height, width) of an organized cloud given flat; inferred from an (H, W, 3) `xyz`.
        units: "auto" (detect millimetres and convert), "m" (no scaling) or "mm" (always scale 0.001).
        source: provenance string.
        frame_id: coordinate frame name.

    Returns:
        The cloud in metres, finite points only.

    Raises:
        ValueError: arrays of inconsistent length, or an unknown `units`.
    """
    coords: GenericArray = np.asarray(xyz)
    if coords.ndim == 3:
        shape = (int(coords.shape[0]), int(coords.shape[1]))
        coords = coords.reshape(-1, 3)
    if coords.ndim != 2 or coords.shape[1] != 3:
        raise ValueError(f"xyz must be (N, 3), got {coords.shape}")
    n = coords.shape[0]
    if shape is not None and shape[0] * shape[1] != n:
        raise ValueError(f"organized shape {shape} does not hold {n} points")

    def _flat(values: ArrayLike | None, name: str) -> GenericArray | None:
        if values is None:
            return None
        a: GenericArray = np.asarray(values)
        if a.shape[0] != n:
            a = a.reshape(n, *a.shape[2:]) if a.ndim >= 2 and a.shape[0] * a.shape[1] == n else a
        if a.shape[0] != n:
            raise ValueError(f"{name} has {a.shape[0]} rows for {n} points")
        return a

    rgb_flat = _flat(rgb, "rgb")
    label_flat = _flat(label, "label")
    extra = {k: _flat(v, k) for k, v in (fields or {}).items()}
    finite = np.isfinite(coords).all(axis=1)
    keep = np.flatnonzero(finite)
    pts = coords[keep].astype(np.float64)
    if units not in ("auto", "m", "mm"):
        raise ValueError(f"units must be auto, m or mm, got {units!r}")
    detected = detect_units(pts) if units == "auto" else units
    scale = 0.001 if detected == "mm" else 1.0
    if scale != 1.0:
        pts = pts * scale
    return Cloud(
        xyz=pts,
        rgb=None if rgb_flat is None else np.asarray(rgb_flat[keep], dtype=np.uint8),
        label=None if label_flat is None else np.asarray(label_flat[keep], dtype=np.int64),
        fields={k: v[keep] for k, v in extra.items() if v is not None},
        original_index=keep.astype(np.int64),
        shape=shape,
        n_source=int(n),
        nan_dropped=int(n - keep.size),
        units="m",
        scale_applied=scale,
        source=source,
        frame_id=frame_id,
    )


def unpack_rgb(packed: GenericArray) -> ByteArray:
    """Unpack PCL's packed colour (float32 `rgb` or uint32 `rgba`, 0x00RRGGBB) into (N, 3) uint8.

    Args:
        packed: (N,) float32 or uint32 array.

    Returns:
        (N, 3) uint8 red, green, blue.
    """
    packed = np.ascontiguousarray(packed)
    as_int = packed.view(np.uint32) if packed.dtype.itemsize == 4 else packed.astype(np.uint32)
    return np.stack([(as_int >> 16) & 0xFF, (as_int >> 8) & 0xFF, as_int & 0xFF], axis=1).astype(np.uint8)
