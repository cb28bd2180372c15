"""Resampling recorded streams onto the analysis clock (DESIGN §2).

Poses interpolate linearly (positions) and by slerp (orientations); commands, modes and other discrete
signals are zero-order held; a command older than `ReplayConfig.command_timeout` counts as zero.
A grid time within `ReplayConfig.snap_ns` of a sample takes that sample exactly, so a trial written
at its own sample times reads back unchanged.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from sa_cli.data import FloatArray, IntArray
from sa_cli.errors import ConfigError

_S = TypeVar("_S", bound="np.generic[object]")


@dataclass(frozen=True)
class ReplayConfig:
    """How recordings become trials.

    Attributes:
        rate: analysis rate in Hz (choice: 10 Hz); 0 means "native": the pose stream's own sample times.
        command_timeout: a command older than this (s) counts as zero (choice: 0.5 s).
        snap_ns: a grid time this close (ns) to a sample uses the sample itself.
        time_source: ``header`` (message header stamps when present and non-zero) or ``log`` (log time).
    """

    rate: float = 10.0
    command_timeout: float = 0.5
    snap_ns: int = 1000
    time_source: str = "header"

    def validate(self) -> None:
        """Raises ConfigError for a negative rate/timeout or an unknown time source."""
        if not np.isfinite(self.rate) or self.rate < 0:
            raise ConfigError(f"replay.rate must be a finite number >= 0 Hz, got {self.rate}")
        if not 0 < self.command_timeout < float("inf"):
            raise ConfigError(f"replay.command_timeout must be a finite number > 0 s, got {self.command_timeout}")
        if self.snap_ns < 0:
            raise ConfigError("replay.snap_ns must be >= 0")
        if self.time_source not in ("header", "log"):
            raise ConfigError(f"replay.time_source must be 'header' or 'log', got {self.time_source!r}")


@dataclass(frozen=True)
class Clock:
    """A trial's analysis clock: grid times (ns), the trial's start (ns), and the resampling tolerances.

    Attributes:
        grid: the grid times, int64 ns (`make_grid`, or the pose samples' own times at rate 0).
        start: the trial's start, ns (t = 0).
        snap: `ReplayConfig.snap_ns`.
        timeout: `ReplayConfig.command_timeout` in ns (commands older than this are zero).
    """

    grid: IntArray
    start: int
    snap: int
    timeout: int

    @classmethod
    def of(cls, grid: IntArray, start: int, cfg: ReplayConfig) -> Clock:
        """The clock of `grid` from `start` with the tolerances of `cfg`."""
        return cls(grid, start, cfg.snap_ns, int(round(cfg.command_timeout * 1e9)))

    @property
    def n(self) -> int:
        """Number of grid steps."""
        return int(self.grid.shape[0])

    @property
    def t(self) -> FloatArray:
        """Grid times in seconds from the trial's start."""
        out: FloatArray = (self.grid - self.start) / 1e9
        return out

    def rel(self, ns: IntArray) -> list[float]:
        """Times (ns) as seconds from the trial's start (for events and presses)."""
        out: list[float] = ((ns - self.start) / 1e9).tolist()
        return out


class DuplicateTimestampWarning(UserWarning):
    """A stream had samples with identical timestamps; the later ones were dropped."""


def clean_times(ts: IntArray, name: str = "stream") -> IntArray:
    """Indices that sort a stream by time and drop duplicate timestamps (with a warning).

    Args:
        ts: int64 timestamps (ns).
        name: stream name for the warning.

    Returns:
        Index array into the original stream.
    """
    order: IntArray = np.argsort(ts, kind="stable")
    s = ts[order]
    keep = np.r_[True, s[1:] != s[:-1]] if s.size else np.zeros(0, bool)
    if s.size and not keep.all():
        warnings.warn(
            f"{name}: dropped {int((~keep).sum())} samples with duplicate timestamps",
            DuplicateTimestampWarning,
            stacklevel=2,
        )
    return order[keep]


def make_grid(start_ns: int, end_ns: int, rate: float) -> IntArray:
    """Grid times ``start_ns + round(k / rate s)`` for k = 0.. while <= `end_ns` (int64 ns)."""
    if end_ns < start_ns:
        return np.zeros(0, np.int64)
    step = 1e9 / rate
    k = int(np.floor((end_ns - start_ns) / step + 1e-6)) + 1
    return start_ns + np.round(np.arange(k) * step).astype(np.int64)


def _bracket(ts: IntArray, grid: IntArray, snap: int) -> tuple[IntArray, IntArray, FloatArray]:
    """Left/right sample indices and weight of the right one for each grid time (clamped at the ends)."""
    n = ts.shape[0]
    if n == 1:
        z = np.zeros(grid.shape[0], np.int64)
        return z, z, np.zeros(grid.shape[0])
    i1: IntArray = np.clip(np.searchsorted(ts, grid, side="right"), 1, n - 1)
    i0 = i1 - 1
    span = (ts[i1] - ts[i0]).astype(float)
    w: FloatArray = np.clip((grid - ts[i0]) / span, 0.0, 1.0)
    d0, d1 = np.abs(grid - ts[i0]), np.abs(ts[i1] - grid)
    near1 = (d1 <= snap) & (d1 < d0)
    w[(d0 <= snap) & ~near1] = 0.0
    w[near1] = 1.0
    return i0, i1, w


def interp_linear(ts: IntArray, values: FloatArray, grid: IntArray, snap: int = 1000) -> FloatArray:
    """Linear interpolation of (N, k) or (N,) `values` at `grid` (held constant outside the samples)."""
    i0, i1, w = _bracket(ts, grid, snap)
    v0, v1 = values[i0], values[i1]
    ww = w.reshape((-1,) + (1,) * (values.ndim - 1))
    out: FloatArray = v0 + ww * (v1 - v0)
    exact1 = w == 1.0
    out[exact1] = v1[exact1]
    return out


def slerp(ts: IntArray, q: FloatArray, grid: IntArray, snap: int = 1000) -> FloatArray:
    """Spherical linear interpolation of unit quaternions (x, y, z, w) at `grid`.

    Samples hit exactly (within `snap` ns) are returned unchanged; in between the shorter arc is taken
    (validated against `scipy.spatial.transform.Slerp` in the tests).
    """
    i0, i1, w = _bracket(ts, grid, snap)
    q0, q1 = q[i0], q[i1]
    dot = np.sum(q0 * q1, axis=1)
    q1s = np.where(dot[:, None] < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    small = theta < 1e-9
    sin = np.where(small, 1.0, np.sin(theta))
    a = np.where(small, 1.0 - w, np.sin((1.0 - w) * theta) / sin)
    b = np.where(small, w, np.sin(w * theta) / sin)
    out = a[:, None] * q0 + b[:, None] * q1s
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    out = np.asarray(out / np.where(norm > 0, norm, 1.0), float)
    out[w == 0.0] = q0[w == 0.0]
    out[w == 1.0] = q1[w == 1.0]
    return out


def hold_index(ts: IntArray, grid: IntArray, snap: int = 1000) -> IntArray:
    """Index of the latest sample at or before each grid time (-1 before the first sample)."""
    idx: IntArray = np.searchsorted(ts, grid + snap, side="right") - 1
    return idx


def hold(
    ts: IntArray,
    values: NDArray[_S],
    grid: IntArray,
    snap: int = 1000,
    timeout_ns: int | None = None,
    fill: float | int = 0,
) -> NDArray[_S]:
    """Zero-order hold of `values` at `grid`; before the first sample (or older than `timeout_ns`) -> `fill`."""
    idx = hold_index(ts, grid, snap)
    valid = idx >= 0
    if timeout_ns is not None:
        valid &= (grid - ts[np.maximum(idx, 0)]) <= timeout_ns + snap
    shape = (grid.shape[0],) + values.shape[1:]
    out = np.full(shape, fill, dtype=values.dtype)
    if ts.shape[0]:
        out[valid] = values[idx[valid]]
    return out


def ee_velocity(t: FloatArray, x: FloatArray, q: FloatArray) -> FloatArray:
    """End-effector twist (vx, vy, vz, wx, wy, wz) in the base frame from a sampled pose path.

    Forward differences: ``v_k = (x_{k+1} - x_k) / dt``, ``w_k = rotvec(R_{k+1} R_k^T) / dt``; the last
    sample repeats the one before (a single sample gives zero). The rotation vector is computed in numpy
    with the arithmetic of `scipy.spatial.transform.Rotation` (``(r[1:] * r[:-1].inv()).as_rotvec()``:
    normalised inputs, Hamilton product, renormalised, w >= 0, ``2 atan2(|v|, w) / sin(angle / 2)`` with
    its Taylor series below 1e-3 rad), bit-identical to it on the kd bags and simulated studies
    (tests/test_replay_resample.py) without importing scipy (~1 s on a cold start).

    Raises:
        ValueError: a zero quaternion (as scipy raises).
    """
    n = t.shape[0]
    out = np.zeros((n, 6))
    if n < 2:
        return out
    dt = np.diff(t)[:, None]
    out[:-1, :3] = np.diff(x, axis=0) / dt
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    if np.any(norm == 0):
        raise ValueError("Found zero norm quaternions in `quat`.")
    qn = q / norm
    p, r = qn[1:], qn[:-1] * np.array([-1.0, -1.0, -1.0, 1.0])  # r = conjugate (inverse) of the earlier one
    xyz = p[:, 3:4] * r[:, :3] + r[:, 3:4] * p[:, :3] + np.cross(p[:, :3], r[:, :3])
    w = p[:, 3] * r[:, 3] - p[:, 0] * r[:, 0] - p[:, 1] * r[:, 1] - p[:, 2] * r[:, 2]
    nq = np.sqrt(xyz[:, 0] ** 2 + xyz[:, 1] ** 2 + xyz[:, 2] ** 2 + w**2)
    xyz, w = xyz / nq[:, None], w / nq
    flip = w < 0  # the same rotation with w >= 0: the angle in [0, pi]
    xyz, w = np.where(flip[:, None], -xyz, xyz), np.where(flip, -w, w)
    angle = 2 * np.arctan2(np.linalg.norm(xyz, axis=1, keepdims=True), w[:, None])
    small = angle <= 1e-3
    a2 = angle**2
    scale = np.where(small, 2 + a2 / 12 + 7 * a2**2 / 2880, angle / (np.sin(angle / 2.0) + small))
    out[:-1, 3:] = scale * xyz / dt
    out[-1] = out[-2]
    return out
