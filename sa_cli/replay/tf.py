"""A recording's transform tree (`/tf`, `/tf_static`), looked up by frame and time without ROS.

`TransformBuffer.from_recording(path)` collects every ``tf2_msgs/TFMessage`` of a recording;
`lookup(target, source, stamp_ns)` returns the 4×4 ``target_from_source`` (a point in `source`
coordinates mapped into `target`), composing the edges through the tree's common ancestor like tf2's
``lookupTransform``. Each dynamic edge is interpolated at the requested header stamp: translation
linearly, rotation by slerp (`scipy.spatial.transform.Slerp`), as tf2 does; a stamp outside an edge's
recorded span takes its nearest sample when it is within `max_extrapolation_ns` (choice: 0.5 s; tf2
refuses any extrapolation, but recorded trees often start a few messages after the data) and raises
otherwise. Static edges (`/tf_static`) hold at every time. Times are header stamps in integer
nanoseconds, as in the messages.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from sa_cli.data import FloatArray, IntArray
from sa_cli.errors import TransformError as TransformError  # re-exported: defined in errors
from sa_cli.replay.reader import read_messages

TF_TOPICS = ("/tf", "/tf_static")
MAX_EXTRAPOLATION_NS = 500_000_000


@dataclass
class _Edge:
    parent: str
    static: bool
    stamps: list[int] = field(default_factory=list)
    translations: list[Sequence[float]] = field(default_factory=list)
    rotations: list[Sequence[float]] = field(default_factory=list)
    _sorted: tuple[IntArray, FloatArray, Rotation] | None = None

    def arrays(self) -> tuple[IntArray, FloatArray, Rotation]:
        if self._sorted is None:
            stamps = np.asarray(self.stamps, dtype=np.int64)
            order = np.argsort(stamps, kind="stable")
            stamps = stamps[order]
            keep = np.r_[True, np.diff(stamps) > 0]  # repeated stamps: the first sample wins
            trans = np.asarray(self.translations, dtype=np.float64)[order][keep]
            rot = Rotation.from_quat(np.asarray(self.rotations, dtype=np.float64)[order][keep])
            self._sorted = (stamps[keep], trans, rot)
        return self._sorted


def _matrix(rotation: Rotation, translation: FloatArray) -> FloatArray:
    """(N, 4, 4) homogeneous transforms from N rotations and (N, 3) translations."""
    n = len(translation)
    m = np.zeros((n, 4, 4))
    m[:, :3, :3] = rotation.as_matrix().reshape(n, 3, 3)
    m[:, :3, 3] = translation
    m[:, 3, 3] = 1.0
    return m


class TransformBuffer:
    """Parent-to-child transforms of a tree of frames, each edge a time series (or static).

    Examples:
        >>> buf = TransformBuffer.from_recording("trial.bag")              # doctest: +SKIP
        >>> base_from_tool = buf.lookup("base_link", "tool", stamp_ns)      # doctest: +SKIP
    """

    def __init__(self, max_extrapolation_ns: int = MAX_EXTRAPOLATION_NS) -> None:
        self._edges: dict[str, _Edge] = {}
        self.max_extrapolation_ns = int(max_extrapolation_ns)

    def add(self, parent: str, child: str, stamp_ns: int, translation: Sequence[float], rotation: Sequence[float],
            static: bool = False) -> None:
        """Add one sample of the edge parent → child (rotation as x, y, z, w; the child's pose in the parent).

        Raises:
            TransformError: the child already has another parent (a tree has one parent per frame).
        """
        parent, child = parent.lstrip("/"), child.lstrip("/")
        edge = self._edges.get(child)
        if edge is None:
            edge = self._edges[child] = _Edge(parent=parent, static=static)
        elif edge.parent != parent:
            raise TransformError(f"frame {child!r} has two parents: {edge.parent!r} and {parent!r}")
        edge.static = edge.static or static
        edge.stamps.append(int(stamp_ns))
        edge.translations.append(translation)
        edge.rotations.append(rotation)
        edge._sorted = None

    @classmethod
    def from_messages(cls, messages: Iterable[tuple[str, object]], **kwargs: int) -> TransformBuffer:
        """Build from (topic, TFMessage) pairs (rosbags message objects of either ROS version)."""
        buf = cls(**kwargs)
        for topic, msg in messages:
            static = topic == "/tf_static"
            for tr in getattr(msg, "transforms", []):
                stamp = tr.header.stamp
                ns = int(getattr(stamp, "sec", 0)) * 1_000_000_000 + int(getattr(stamp, "nanosec", 0))
                t, r = tr.transform.translation, tr.transform.rotation
                buf.add(tr.header.frame_id, tr.child_frame_id, ns, (t.x, t.y, t.z), (r.x, r.y, r.z, r.w), static)
        return buf

    @classmethod
    def from_recording(cls, path: str | Path, **kwargs: int) -> TransformBuffer:
        """Every `/tf` and `/tf_static` message of a recording (MCAP, ROS1 bag, rosbag2 directory).

        Raises:
            LogFormatError: the recording cannot be read.
        """
        with read_messages(path, topics=list(TF_TOPICS)) as reader:
            pairs = [(m.topic, m.msg) for m in reader if m.topic in TF_TOPICS]
        return cls.from_messages(pairs, **kwargs)

    @property
    def frames(self) -> set[str]:
        """Every frame named in the tree."""
        return set(self._edges) | {e.parent for e in self._edges.values()}

    def edges(self) -> list[dict[str, object]]:
        """One row per edge, depth-first from the roots: parent, child, depth, static, samples, first and
        last stamp (ns) — what `sa log tf` prints."""
        children: dict[str, list[str]] = {}
        for child, edge in self._edges.items():
            children.setdefault(edge.parent, []).append(child)
        roots = sorted(self.frames - set(self._edges))
        rows: list[dict[str, object]] = []

        def walk(frame: str, depth: int) -> None:
            for child in sorted(children.get(frame, [])):
                edge = self._edges[child]
                times = edge.arrays()[0]
                rows.append({"parent": frame, "child": child, "depth": depth, "static": edge.static,
                             "samples": len(times), "first_ns": int(times[0]), "last_ns": int(times[-1])})
                walk(child, depth + 1)

        for root in roots:
            walk(root, 0)
        return rows

    def _chain(self, frame: str) -> list[str]:
        """`frame`, its parent, ..., the root."""
        chain = [frame]
        while chain[-1] in self._edges:
            chain.append(self._edges[chain[-1]].parent)
            if len(chain) > len(self._edges) + 1:
                raise TransformError(f"the transform tree has a cycle through {frame!r}")
        return chain

    def _edge_at(self, child: str, stamps: IntArray) -> FloatArray:
        """(N, 4, 4) parent_from_child at each stamp."""
        edge = self._edges[child]
        times, trans, rot = edge.arrays()
        if edge.static or len(times) == 1:
            if not edge.static and np.any(np.abs(stamps - times[0]) > self.max_extrapolation_ns):
                raise TransformError(f"{edge.parent!r} → {child!r} has one sample; a stamp is too far from it")
            idx = np.full(len(stamps), len(times) - 1)
            return _matrix(rot[idx], trans[idx])
        early, late = stamps < times[0] - self.max_extrapolation_ns, stamps > times[-1] + self.max_extrapolation_ns
        if early.any() or late.any():
            bad = int(stamps[early | late][0])
            raise TransformError(f"{edge.parent!r} → {child!r} is recorded from {times[0]} to {times[-1]} ns, "
                                 f"not at {bad} ns")
        clamped = np.clip(stamps, times[0], times[-1])
        hi = np.clip(np.searchsorted(times, clamped, side="right"), 1, len(times) - 1)
        lo = hi - 1
        w = ((clamped - times[lo]) / (times[hi] - times[lo]).astype(np.float64))[:, None]
        translation = (1 - w) * trans[lo] + w * trans[hi]
        # slerp, vectorised: r_lo · exp(w · log(r_lo⁻¹ r_hi)) (scipy's Slerp, one pair of samples per stamp)
        rotation = rot[lo] * Rotation.from_rotvec((rot[lo].inv() * rot[hi]).as_rotvec() * w)
        return _matrix(rotation, translation)

    def _path(self, target: str, source: str) -> tuple[list[str], list[str]]:
        """The child frames of the edges from `source` and from `target` up to their common ancestor."""
        target, source = target.lstrip("/"), source.lstrip("/")
        for f in (target, source):
            if f not in self.frames:
                known = ", ".join(sorted(self.frames)[:12]) + (" ..." if len(self.frames) > 12 else "")
                raise TransformError(f"no frame {f!r} in the recorded transforms (frames: {known or 'none'})")
        up_source, up_target = self._chain(source), self._chain(target)
        common = next((f for f in up_source if f in up_target), None)
        if common is None:
            raise TransformError(f"frames {target!r} and {source!r} are not connected")
        return up_target[: up_target.index(common)], up_source[: up_source.index(common)]

    def span(self, target: str, source: str) -> tuple[int, int]:
        """(first, last) stamp (ns) at which every dynamic edge between the two frames has been recorded
        (without extrapolation); (−2⁶³, 2⁶³ − 1) when every edge is static.

        Raises:
            TransformError: unknown or unconnected frames.
        """
        lo, hi = np.iinfo(np.int64).min, np.iinfo(np.int64).max
        for chain in self._path(target, source):
            for child in chain:
                edge = self._edges[child]
                if not edge.static:
                    times = edge.arrays()[0]
                    lo, hi = max(lo, int(times[0])), min(hi, int(times[-1]))
        return int(lo), int(hi)

    def lookup(self, target: str, source: str, stamp_ns: int | Sequence[int] | IntArray) -> FloatArray:
        """`target_from_source` at one stamp (4, 4) or at each of N stamps (N, 4, 4).

        Raises:
            TransformError: a frame is unknown, the frames are not connected, or a stamp is outside an
                edge's recorded span (beyond `max_extrapolation_ns`).
        """
        to_target, to_source = self._path(target, source)
        scalar = np.ndim(stamp_ns) == 0
        stamps = np.atleast_1d(np.asarray(stamp_ns, dtype=np.int64))
        eye = np.broadcast_to(np.eye(4), (len(stamps), 4, 4))

        def ancestor_from(children: list[str]) -> FloatArray:
            out = eye.copy()
            for child in children:
                out = self._edge_at(child, stamps) @ out
            return out

        result: FloatArray = np.linalg.inv(ancestor_from(to_target)) @ ancestor_from(to_source)
        return result[0] if scalar else result
