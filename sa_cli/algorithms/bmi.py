"""Body-machine interface (dissertation ch. 7): calibration, control signals, piecewise execution, jerk.

Pure numpy/scipy. The body signal h ∈ R^8 is the roll and pitch of four IMUs (50 Hz). Calibration is a
PCA of ~20 s of free upper-body motion; the first two principal directions form the map A (2×8) and
C = A·(h − h̄) are the two control signals:

* U, the speed: component 1 mapped linearly from its calibrated range onto [0, 1] (clipped);
* S, the switch: an event when component 2 rises above twice its calibration standard deviation, with
  a refractory time so that one movement gives one event.

Execution follows planned piecewise segments (reach, grasp, carry, pour). Within a segment the joint
velocity is ν = (δ/τ)·U toward the next waypoint (δ the remaining displacement, τ its nominal time);
a waypoint is passed when the remaining distance falls below `advance_distance`; the carry segment
(iii) ends only on S, and the pour (iv) happens where the arm is at that moment.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from scipy import signal

from sa_cli.data import FloatArray, IntArray
from sa_cli.errors import ConfigError, SchemaError

SEGMENTS = ("reach", "grasp", "carry", "pour")


@dataclass(frozen=True)
class BmiConfig:
    """Options of the BMI calibration and execution law (all documented in docs/bmi.md).

    Attributes:
        n_components: principal components kept in A (the source uses 2: speed and switch).
        speed_low_percentile / speed_high_percentile: the calibrated range of component 1 mapped onto
            U ∈ [0, 1] (percentiles of the calibration projection rather than min/max, so one outlier
            movement does not shrink the usable range; choice).
        switch_sigmas: S fires when component 2 exceeds this many calibration standard deviations (2).
        refractory_s: after an S event, further crossings within this time are ignored (choice).
        segment_durations_s: planned duration of each segment (reach, grasp, carry, pour) at U = 1;
            with the segment's joint path length it sets the nominal speed v of ν = (δ/τ)·U.
        max_joint_speed: cap on the nominal joint speed (rad/s), as the arm's velocity limit.
        advance_distance: a waypoint is passed when ‖δ‖ falls below this (rad).
        jerk_cutoff_hz / jerk_order: the zero-phase Butterworth low-pass applied before the jerk index.
        jerk_derivative: the derivative summed by the jerk index: 3 (default: jerk, as the index is
            named) or 2 (the printed J = |Σ ẍ|, an acceleration sum); docs/bmi.md gives the reading.
        jerk_trim_s: time dropped at each end before summing the jerk: `filtfilt`'s edge padding
            distorts the filtered signal's derivatives there, and Σ s''' telescopes to the end-point
            accelerations, so untrimmed edges would dominate J (choice; 0.5 s ≫ the 5 Hz transient).
        success_radius_m: a pour succeeds when S fires with the cup within this horizontal distance of
            the target bowl's centre (about a bowl's radius; choice).
    """

    section: ClassVar[str] = "bmi"  # its table in a TOML config (sa_cli.config.build_config)

    n_components: int = 2
    speed_low_percentile: float = 5.0
    speed_high_percentile: float = 95.0
    switch_sigmas: float = 2.0
    refractory_s: float = 1.0
    segment_durations_s: tuple[float, float, float, float] = (4.0, 1.0, 6.0, 2.0)
    max_joint_speed: float = 0.8
    advance_distance: float = 0.02
    jerk_cutoff_hz: float = 5.0
    jerk_order: int = 2
    jerk_derivative: int = 3
    jerk_trim_s: float = 0.5
    success_radius_m: float = 0.05

    def validate(self) -> None:
        if self.n_components < 2:
            raise ConfigError("bmi.n_components must be at least 2 (speed and switch)")
        if not 0 <= self.speed_low_percentile < self.speed_high_percentile <= 100:
            raise ConfigError("bmi.speed_*_percentile must satisfy 0 <= low < high <= 100")
        for name in ("switch_sigmas", "max_joint_speed", "advance_distance", "jerk_cutoff_hz", "success_radius_m"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"bmi.{name} must be positive")
        if len(self.segment_durations_s) != len(SEGMENTS) or min(self.segment_durations_s) <= 0:
            raise ConfigError("bmi.segment_durations_s needs four positive durations")
        if self.refractory_s < 0 or self.jerk_trim_s < 0:
            raise ConfigError("bmi.refractory_s and bmi.jerk_trim_s must be >= 0")
        if self.jerk_order < 1:
            raise ConfigError("bmi.jerk_order must be >= 1")
        if self.jerk_derivative not in (2, 3):
            raise ConfigError("bmi.jerk_derivative must be 2 (the printed |Σ ẍ|) or 3 (jerk)")


@dataclass(frozen=True)
class BmiCalibration:
    """The body-to-control map fitted from a calibration session.

    Attributes:
        mean: h̄, the calibration mean body signal (D,).
        components: A, the principal directions as rows (n_components, D), unit length.
        explained_variance_ratio: share of variance of each kept component.
        speed_low / speed_high: the range of component 1 mapped onto U ∈ [0, 1].
        switch_sigma: standard deviation of component 2 over the calibration.
        switch_threshold: switch_sigmas · switch_sigma.
        rate_hz: sample rate of the calibration signal.
    """

    mean: FloatArray
    components: FloatArray
    explained_variance_ratio: FloatArray
    speed_low: float
    speed_high: float
    switch_sigma: float
    switch_threshold: float
    rate_hz: float

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready dict (lists for arrays)."""
        return {
            "mean": self.mean.tolist(),
            "components": self.components.tolist(),
            "explained_variance_ratio": self.explained_variance_ratio.tolist(),
            "speed_low": self.speed_low,
            "speed_high": self.speed_high,
            "switch_sigma": self.switch_sigma,
            "switch_threshold": self.switch_threshold,
            "rate_hz": self.rate_hz,
        }

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> BmiCalibration:
        """Inverse of `to_dict`.

        Raises:
            SchemaError: a key is missing or an array has the wrong shape.
        """
        try:
            cal = cls(
                mean=np.asarray(data["mean"], float),
                components=np.asarray(data["components"], float),
                explained_variance_ratio=np.asarray(data["explained_variance_ratio"], float),
                speed_low=float(data["speed_low"]),  # type: ignore[arg-type]
                speed_high=float(data["speed_high"]),  # type: ignore[arg-type]
                switch_sigma=float(data["switch_sigma"]),  # type: ignore[arg-type]
                switch_threshold=float(data["switch_threshold"]),  # type: ignore[arg-type]
                rate_hz=float(data["rate_hz"]),  # type: ignore[arg-type]
            )
        except KeyError as exc:
            raise SchemaError(f"BMI map lacks the key {exc.args[0]!r}") from None
        if cal.components.ndim != 2 or cal.components.shape[1] != cal.mean.shape[0]:
            raise SchemaError("BMI map: components and mean do not match")
        return cal


def calibrate(body: FloatArray, rate_hz: float, cfg: BmiConfig | None = None) -> BmiCalibration:
    """Fit the BMI map by PCA of a free-motion calibration session (§7, "calibration").

    Args:
        body: (N, D) body signals h (D = 8: roll and pitch of 4 IMUs).
        rate_hz: their sample rate.
        cfg: options (`BmiConfig()` by default).

    Returns:
        The calibration: A = first `n_components` principal directions, the speed range of component 1,
        and the switch threshold = `switch_sigmas` × std of component 2.

    Raises:
        SchemaError: fewer samples than dimensions, or a body signal that does not move.
    """
    cfg = cfg or BmiConfig()
    body = np.asarray(body, float)
    if body.ndim != 2 or body.shape[0] <= body.shape[1]:
        raise SchemaError(f"calibration needs more samples than body dimensions, got shape {body.shape}")
    if not np.all(np.isfinite(body)):
        raise SchemaError("calibration body signal contains NaN or inf")
    mean = body.mean(axis=0)
    centred = body - mean
    _, singular, vt = np.linalg.svd(centred, full_matrices=False)
    variance = singular**2
    if variance[: cfg.n_components].min() <= 1e-18 * max(variance.max(), 1e-300):
        raise SchemaError("calibration body signal has fewer than two directions of movement")
    components = vt[: cfg.n_components].copy()
    # Make the sign deterministic: the largest-magnitude loading of each component is positive.
    signs = np.sign(components[np.arange(len(components)), np.abs(components).argmax(axis=1)])
    components *= signs[:, None]
    projection = centred @ components.T
    low, high = np.percentile(projection[:, 0], [cfg.speed_low_percentile, cfg.speed_high_percentile])
    sigma = float(projection[:, 1].std(ddof=1))
    return BmiCalibration(
        mean=mean,
        components=components,
        explained_variance_ratio=variance[: cfg.n_components] / variance.sum(),
        speed_low=float(low),
        speed_high=float(high),
        switch_sigma=sigma,
        switch_threshold=cfg.switch_sigmas * sigma,
        rate_hz=float(rate_hz),
    )


def control_signals(body: FloatArray, cal: BmiCalibration) -> FloatArray:
    """C = A·(h − h̄) for every sample: (N, n_components)."""
    return (np.asarray(body, float) - cal.mean) @ cal.components.T


def speed(component1: FloatArray, cal: BmiCalibration) -> FloatArray:
    """U: component 1 mapped from the calibrated range onto [0, 1] (clipped)."""
    span = cal.speed_high - cal.speed_low
    return np.clip((np.asarray(component1, float) - cal.speed_low) / span, 0.0, 1.0)


def detect_switches(
    component2: FloatArray, threshold: float, rate_hz: float, refractory_s: float
) -> IntArray:
    """Indices of S events: upward crossings of `threshold`, at most one per `refractory_s`.

    Args:
        component2: (N,) second control component.
        threshold: the switch threshold (2σ of the calibration).
        rate_hz: sample rate.
        refractory_s: minimum time between two events.

    Returns:
        Sorted sample indices at which S fires.
    """
    above = np.asarray(component2, float) > threshold
    crossings = np.flatnonzero(above & ~np.concatenate([[False], above[:-1]]))
    refractory = int(round(refractory_s * rate_hz))
    events: list[int] = []
    for index in crossings:
        if not events or index - events[-1] >= refractory:
            events.append(int(index))
    return np.asarray(events, dtype=np.int64)


def execution_velocity(q: FloatArray, waypoint: FloatArray, u: float, nominal_speed: float) -> FloatArray:
    """The execution law ν = (δ/τ)·U toward the next waypoint.

    δ = waypoint − q is the remaining displacement of the current piece and τ = ‖δ‖ / v its remaining
    nominal time at the segment's nominal joint speed v (its planned joint path length over its planned
    duration), so ν = v·U·δ/‖δ‖: U scales how fast the planned path is followed, never its direction.

    Args:
        q: current configuration (J,).
        waypoint: the next waypoint (J,).
        u: speed signal U ∈ [0, 1].
        nominal_speed: v, rad/s at U = 1.

    Returns:
        Joint velocity ν (J,) (zero at the waypoint).
    """
    delta = np.asarray(waypoint, float) - np.asarray(q, float)
    distance = float(np.linalg.norm(delta))
    if distance == 0.0:
        return np.zeros_like(delta)
    tau = distance / nominal_speed
    nu: FloatArray = delta / tau * float(u)
    return nu


def nominal_speeds(q0: FloatArray, segments: list[FloatArray], cfg: BmiConfig) -> FloatArray:
    """v per segment: its joint path length over `segment_durations_s` (pour: relative waypoints)."""
    speeds = []
    start = np.asarray(q0, float)
    for index, waypoints in enumerate(segments):
        waypoints = np.asarray(waypoints, float)
        if SEGMENTS[index] == "pour":
            path = np.vstack([np.zeros_like(start), waypoints])
        else:
            path = np.vstack([start, waypoints])
            start = waypoints[-1]
        length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
        speeds.append(max(length, cfg.advance_distance) / cfg.segment_durations_s[index])
    capped: FloatArray = np.minimum(np.asarray(speeds, dtype=float), cfg.max_joint_speed)
    return capped


def advance(
    q: FloatArray, waypoints: FloatArray, index: int, u: float, nominal_speed: float, dt: float, cfg: BmiConfig
) -> tuple[FloatArray, int]:
    """One step of the execution law along a segment's waypoints.

    The step never overshoots a waypoint: it stops on it, and the waypoint is passed (index + 1) when
    the remaining distance is below `advance_distance`.

    Returns:
        The new configuration and waypoint index.
    """
    target = np.asarray(waypoints[index], float)
    step = execution_velocity(q, target, u, nominal_speed) * dt
    remaining = target - q
    if np.linalg.norm(step) >= np.linalg.norm(remaining):
        q = target.copy()
    else:
        q = q + step
    if np.linalg.norm(target - q) < cfg.advance_distance:
        index += 1
    return q, index


@dataclass(frozen=True)
class ExecutionResult:
    """The joint trajectory of one piecewise-assisted execution.

    Attributes:
        q: (N, J) configuration at every sample.
        segment: (N,) index into SEGMENTS of the active segment.
        switch_index: sample at which the carry segment was ended by S (-1 if it never was).
        segment_starts: sample index at which each segment began (-1 if never reached).
    """

    q: FloatArray
    segment: IntArray
    switch_index: int
    segment_starts: tuple[int, ...]


class PiecewiseExecution:
    """The state machine of §7's piecewise execution, one sample at a time.

    Segments (i) reach, (ii) grasp and (iv) pour end when their last waypoint is passed; (iii) carry
    ends only on an S event (its waypoints keep going past the last target, so a late switch
    overshoots; at its last waypoint the arm holds); the pour waypoints are offsets from the
    configuration at the switch (the pour happens where the arm is).

    Args:
        q0: initial configuration (J,).
        segments: four arrays of waypoints (K_i, J), in SEGMENTS order.
        rate_hz: sample rate.
        cfg: options.
    """

    def __init__(self, q0: FloatArray, segments: list[FloatArray], rate_hz: float, cfg: BmiConfig) -> None:
        if len(segments) != len(SEGMENTS):
            raise ConfigError(f"piecewise execution needs {len(SEGMENTS)} segments, got {len(segments)}")
        self.q = np.asarray(q0, float).copy()
        self.segments = [np.asarray(s, float) for s in segments]
        self.speeds = nominal_speeds(self.q, self.segments, cfg)
        self.dt = 1.0 / rate_hz
        self.cfg = cfg
        self.segment = 0
        self.waypoint = 0
        self.done = False

    def step(self, u: float, switch: bool) -> str | None:
        """Advance one sample with speed U and switch S; returns the name of a segment entered, if any."""
        if self.done:
            return None
        entered = None
        if self.segment == 2 and switch:
            self.segments[3] = self.q + self.segments[3]
            self.segment, self.waypoint = 3, 0
            entered = "pour"
        waypoints = self.segments[self.segment]
        if self.waypoint >= len(waypoints):
            if self.segment == 2:
                return entered
            self.segment, self.waypoint = self.segment + 1, 0
            if self.segment == len(SEGMENTS):
                self.done, self.segment = True, len(SEGMENTS) - 1
                return "end"
            return SEGMENTS[self.segment]
        self.q, self.waypoint = advance(
            self.q, waypoints, self.waypoint, u, float(self.speeds[self.segment]), self.dt, self.cfg
        )
        return entered


def execute_segments(
    q0: FloatArray,
    segments: list[FloatArray],
    speed_signal: FloatArray,
    switch_events: IntArray,
    rate_hz: float,
    cfg: BmiConfig,
) -> ExecutionResult:
    """Run the piecewise execution (`PiecewiseExecution`) over recorded U and S signals.

    Args:
        q0: initial configuration (J,).
        segments: four arrays of waypoints (K_i, J), in SEGMENTS order.
        speed_signal: (N,) U per sample.
        switch_events: sample indices of S events (only those during carry matter).
        rate_hz: sample rate.
        cfg: options.

    Returns:
        The trajectory and segment bookkeeping.
    """
    run = PiecewiseExecution(q0, segments, rate_hz, cfg)
    switches = np.zeros(len(speed_signal), dtype=bool)
    switches[np.asarray(switch_events, dtype=np.int64)] = True
    traj = np.empty((len(speed_signal), run.q.size))
    seg_of = np.empty(len(speed_signal), dtype=np.int64)
    starts = [0, -1, -1, -1]
    switch_index = -1
    for k, u in enumerate(speed_signal):
        traj[k], seg_of[k] = run.q, run.segment
        entered = run.step(float(u), bool(switches[k]))
        if entered == "pour" and switch_index < 0 and starts[3] < 0:
            switch_index = k
        if entered in SEGMENTS:
            starts[SEGMENTS.index(entered)] = k
    return ExecutionResult(q=traj, segment=seg_of, switch_index=switch_index, segment_starts=tuple(starts))


def lowpass(values: FloatArray, rate_hz: float, cutoff_hz: float = 5.0, order: int = 2) -> FloatArray:
    """Zero-phase Butterworth low-pass (`scipy.signal.butter` + `filtfilt`) along axis 0.

    Raises:
        SchemaError: the signal is too short for the filter's padding.
    """
    b, a = signal.butter(order, cutoff_hz / (rate_hz / 2.0))
    values = np.asarray(values, float)
    padlen = 3 * max(len(a), len(b))
    if values.shape[0] <= padlen:
        raise SchemaError(f"signal of {values.shape[0]} samples is too short for the low-pass filter")
    return np.asarray(signal.filtfilt(b, a, values, axis=0), dtype=float)


def jerk_index(position: FloatArray, rate_hz: float, cfg: BmiConfig | None = None) -> float:
    """Jerk index J = |Σ_k s'''(k)| of the end-effector position norm s = ‖x‖ (§7 analysis).

    s is low-passed first (2nd-order Butterworth at 5 Hz, zero-phase), then differentiated three times
    (`jerk_derivative` = 3; 2 gives the printed |Σ ẍ|, docs/bmi.md) by finite differences (m/s³ per
    sample); J sums the samples as the source writes it (no Δt factor),
    leaving out `jerk_trim_s` at each end where the filter's edge padding distorts the derivatives.

    Args:
        position: (N, 3) end-effector positions.
        rate_hz: sample rate.
        cfg: filter options.

    Returns:
        J in m/s³.
    """
    cfg = cfg or BmiConfig()
    s = np.linalg.norm(np.asarray(position, float), axis=1)
    filtered = lowpass(s, rate_hz, cfg.jerk_cutoff_hz, cfg.jerk_order)
    third = np.diff(filtered, n=cfg.jerk_derivative) * rate_hz**cfg.jerk_derivative
    trim = int(round(cfg.jerk_trim_s * rate_hz))
    if third.shape[0] <= 2 * trim:
        raise SchemaError(f"trajectory of {s.shape[0]} samples is too short for the jerk index")
    return float(abs(third[trim : third.shape[0] - trim].sum()))


def first_switch_in(events: IntArray, start: int, stop: int) -> int:
    """The first S event index within [start, stop), or -1."""
    inside = events[(events >= start) & (events < stop)]
    return int(inside[0]) if inside.size else -1


def pour_outcome(
    pour_position: FloatArray | None, bowls: FloatArray, target: int, cfg: BmiConfig
) -> tuple[bool, float, int]:
    """Score a pour: success when S put the cup within `success_radius_m` (horizontally) of the target bowl.

    Args:
        pour_position: end-effector position (3,) when S fired, or None when S never fired during carry.
        bowls: (G, 3) bowl centres.
        target: index of the target bowl.
        cfg: options.

    Returns:
        (success, horizontal distance to the target bowl in m (NaN without a pour), nearest bowl index).
    """
    if pour_position is None:
        return False, float("nan"), -1
    horizontal = np.linalg.norm(bowls[:, :2] - np.asarray(pour_position)[:2], axis=1)
    distance = float(horizontal[target])
    return distance <= cfg.success_radius_m, distance, int(horizontal.argmin())
