"""Decoding throughput against the tools users would use instead, in one process, interleaved and repeated.

1. A 100k-message `sa` recording: vectorized cold decode and the Parquet cache, against mcap's reader +
   rosbags' `deserialize_cdr` message by message.
2. The 11 real JACO bags of `../shared/data/external/argallab/kd` (35,481 messages, three quarters
   `tf2_msgs/msg/TFMessage` of two shapes), when that folder is there: `sa` against rosbags `AnyReader` +
   `deserialize`; and the same bags converted to MCAP (`sa log convert`) against `mcap` + the `mcap_ros2`
   decoder. Cold (no cache) and cached.
3. A synthetic 1M-message mixed recording (tf, joint states, poses, strings; payloads cycled from a pool of
   rosbags-serialized messages): `sa` on all of it, the `mcap_ros2` peer on its first 100k messages (the
   ratio is of messages per second).
4. Peak traced memory (tracemalloc, numpy included) of one `sa` decode of each input, measured apart.

Every ratio is peer time / `sa` time for the same messages; best of `REPEAT` rounds, peer and `sa` alternating
within each round. Run: `python -m benchmarks decode`.
"""

from __future__ import annotations

import os
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from sa_cli.replay import write_trials
from sa_cli.replay.cache import cached_decode
from sa_cli.replay.examples import example_trial
from sa_cli.replay.reader import decode_recording

N_STEPS = 11_111  # x 9 streams per step + events = ~100k messages
REPEAT = 3
N_SYNTH = 1_000_000
N_SYNTH_PEER = 100_000
KD = Path(__file__).resolve().parents[2] / "shared" / "data" / "external" / "argallab" / "kd"


def reference_decode(path: Path) -> int:
    """Message by message: mcap's reader, then rosbags' deserialize_cdr into Python objects."""
    from mcap.reader import make_reader

    from sa_cli.replay.msgs import typestore

    store = typestore(2)
    n = 0
    with open(path, "rb") as fh:
        for schema, _channel, message in make_reader(fh).iter_messages():
            store.deserialize_cdr(message.data, schema.name)
            n += 1
    return n


def _best(fn, repeat: int = 3) -> float:  # type: ignore[no-untyped-def]
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def _interleaved(fns: dict[str, Callable[[], Any]], repeat: int = REPEAT) -> dict[str, float]:
    """Best wall time of each function over `repeat` rounds, the functions alternating within a round."""
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeat):
        for name, fn in fns.items():
            start = time.perf_counter()
            fn()
            best[name] = min(best[name], time.perf_counter() - start)
    return best


def _peak_mb(fn: Callable[[], Any]) -> float:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1] / 1e6
    finally:
        tracemalloc.stop()


def _load() -> str:
    return f"load {os.getloadavg()[0]:.2f}"


def rosbags_ros1(paths: list[Path]) -> int:
    """The peer for ROS1 bags: rosbags' AnyReader, every message deserialized."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    n = 0
    for path in paths:
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as reader:
            for conn, _t, raw in reader.messages():
                reader.deserialize(raw, conn.msgtype)
                n += 1
    return n


def mcap_ros2(paths: list[Path], limit: int | None = None) -> int:
    """The peer for MCAP: mcap's reader with the mcap_ros2 decoder, every message decoded."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    n = 0
    for path in paths:
        with open(path, "rb") as fh:
            for _ in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                n += 1
                if limit is not None and n >= limit:
                    return n
    return n


def sa_decode(paths: list[Path]) -> int:
    n = 0
    for path in paths:
        n += sum(t.count for t in decode_recording(path).topics.values())
    return n


def sa_cached(paths: list[Path], cache: Path) -> int:
    n = 0
    for path in paths:
        n += sum(t.count for t in cached_decode(path, None, "bench", cache).topics.values())
    return n


def _report(label: str, n: int, times: dict[str, float], peer: str, n_peer: int | None = None) -> None:
    rate = {k: (n_peer if k == peer and n_peer else n) / t for k, t in times.items()}
    print(f"   {label} ({_load()}):", flush=True)
    for k, r in rate.items():
        extra = "" if k == peer else f"   {r / rate[peer]:6.1f}x {peer}"
        print(f"     {k:<34} {r:12,.0f} msg/s{extra}")


def bench_kd(tmpdir: Path) -> None:
    """The real JACO bags and their MCAP conversions against rosbags and mcap_ros2 (cold and cached)."""
    from sa_cli.replay.logtools import convert

    bags = sorted(KD.glob("*.bag"))
    mcaps = [Path(convert(b, tmpdir / f"{b.stem}.mcap", "mcap")["output"]) for b in bags]
    cache = tmpdir / "kd-cache"
    n = sa_cached(bags, cache) and sa_cached(mcaps, cache)  # fill the cache
    n = sa_decode(bags)
    t = _interleaved(
        {
            "rosbags AnyReader + deserialize": lambda: rosbags_ros1(bags),
            "sa cold": lambda: sa_decode(bags),
            "sa cached": lambda: sa_cached(bags, cache),
        }
    )
    _report(f"kd ROS1 bags: {len(bags)} bags, {n} messages", n, t, "rosbags AnyReader + deserialize")
    t = _interleaved(
        {
            "mcap + mcap_ros2 decoder": lambda: mcap_ros2(mcaps),
            "sa cold": lambda: sa_decode(mcaps),
            "sa cached": lambda: sa_cached(mcaps, cache),
        }
    )
    _report(f"kd as MCAP (sa log convert): {n} messages", n, t, "mcap + mcap_ros2 decoder")
    cold_bags, cold_mcap = _peak_mb(lambda: sa_decode(bags)), _peak_mb(lambda: sa_decode(mcaps))
    cached = _peak_mb(lambda: sa_cached(bags, cache))
    print(f"     peak traced memory: cold {cold_bags:.0f} MB (bags), {cold_mcap:.0f} MB (MCAP), cached {cached:.0f} MB")


def synthetic_recording(path: Path, n: int = N_SYNTH, seed: int = 0) -> Path:
    """An MCAP of `n` messages: /tf (TFMessage of 1 or 3 transforms), joint states, poses, strings.

    Payloads are serialized by rosbags from a pool of 500 messages per topic and cycled (stamps vary within
    the pool, frame names and array lengths as in real recordings).
    """
    from sa_cli.replay.mcap_io import OutTopic, write_mcap
    from sa_cli.replay.msgs import msgdef, typestore

    store = typestore(2)
    T = store.types
    rng = np.random.default_rng(seed)

    def hdr(i: int, frame: str = "base") -> Any:
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=i, nanosec=i * 7), frame_id=frame)

    def tr(i: int, parent: str, child: str) -> Any:
        v = rng.normal(size=7)
        return T["geometry_msgs/msg/TransformStamped"](
            header=hdr(i, parent),
            child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=v[0], y=v[1], z=v[2]),
                rotation=T["geometry_msgs/msg/Quaternion"](x=v[3], y=v[4], z=v[5], w=v[6]),
            ),
        )

    chain = [("world", "base"), ("base", "link_1"), ("link_1", "link_2")]
    pools: dict[str, tuple[str, list[Any]]] = {
        "/tf": (
            "tf2_msgs/msg/TFMessage",
            [
                T["tf2_msgs/msg/TFMessage"](transforms=[tr(i, *c) for c in (chain if i % 4 else chain[:1])])
                for i in range(500)
            ],
        ),
        "/joint_states": (
            "sensor_msgs/msg/JointState",
            [
                T["sensor_msgs/msg/JointState"](
                    header=hdr(i),
                    name=[f"joint_{k}" for k in range(7)],
                    position=rng.normal(size=7),
                    velocity=rng.normal(size=7),
                    effort=np.zeros(7),
                )
                for i in range(500)
            ],
        ),
        "/pose": (
            "geometry_msgs/msg/PoseStamped",
            [
                T["geometry_msgs/msg/PoseStamped"](
                    header=hdr(i),
                    pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](x=float(i), y=1.0, z=2.0),
                        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    ),
                )
                for i in range(500)
            ],
        ),
        "/status": (
            "std_msgs/msg/String",
            [T["std_msgs/msg/String"](data=("moving" if i % 3 else "idle") + "." * (i % 5)) for i in range(500)],
        ),
    }
    per = n // len(pools)
    outs = []
    for k, (topic, (mt, objs)) in enumerate(pools.items()):
        payloads = [bytes(store.serialize_cdr(o, mt)) for o in objs]
        lens = np.array([len(p) for p in payloads], np.int64)
        pick = np.arange(per) % len(payloads)
        starts = np.zeros(per + 1, np.int64)
        np.cumsum(lens[pick], out=starts[1:])
        data = b"".join(payloads[i] for i in pick.tolist())
        log_ns = np.arange(per, dtype=np.int64) * 10_000_000 + k
        outs.append(OutTopic(topic, mt, msgdef(mt), log_ns, data, starts))
    write_mcap(path, outs)
    return path


def bench_synthetic(tmpdir: Path) -> None:
    path = synthetic_recording(tmpdir / "synthetic.mcap")
    cache = tmpdir / "synth-cache"
    n = sa_cached([path], cache)
    t = _interleaved(
        {
            "mcap + mcap_ros2 decoder": lambda: mcap_ros2([path], N_SYNTH_PEER),
            "sa cold": lambda: sa_decode([path]),
            "sa cached": lambda: sa_cached([path], cache),
        },
        repeat=2,
    )
    _report(
        f"synthetic mixed MCAP: {n:,} messages, {path.stat().st_size / 1e6:.0f} MB (peer timed on its first "
        f"{N_SYNTH_PEER:,})",
        n,
        t,
        "mcap + mcap_ros2 decoder",
        N_SYNTH_PEER,
    )
    print(
        f"     peak traced memory: sa cold {_peak_mb(lambda: sa_decode([path])):.0f} MB, "
        f"sa cached {_peak_mb(lambda: sa_cached([path], cache)):.0f} MB"
    )


def main() -> None:
    """Print messages/s for every input, peer, cold and cached, and the ratios."""
    with tempfile.TemporaryDirectory() as tmp:
        if KD.is_dir():
            bench_kd(Path(tmp))
        else:
            print(f"   (no real recordings at {KD}: kd benchmarks skipped)")
        bench_synthetic(Path(tmp))
    bench_sa_schema()


def bench_sa_schema() -> None:
    """The 100k-message `sa` recording against the per-message reference."""
    with tempfile.TemporaryDirectory() as tmp:
        tmpdir = Path(tmp)
        path = write_trials(tmpdir / "bench.mcap", [example_trial(N_STEPS, seed=0)])
        n = reference_decode(path)
        t_ref = _best(lambda: reference_decode(path), repeat=1)
        t_cold = _best(lambda: decode_recording(path))
        cache = tmpdir / "cache"
        cached_decode(path, None, "bench", cache)  # fill the cache
        t_cached = _best(lambda: cached_decode(path, None, "bench", cache))
        rec = cached_decode(path, None, "bench", cache)
        assert sum(t.count for t in rec.topics.values()) == n
        print(f"   sa-schema recording: {n} messages, {path.stat().st_size / 1e6:.1f} MB ({_load()})")
        print(f"   reference (mcap reader + rosbags deserialize_cdr per message): {n / t_ref:12,.0f} msg/s")
        print(
            f"   cold (vectorized decode, no cache):                           {n / t_cold:12,.0f} msg/s"
            f"   {t_ref / t_cold:6.1f}x reference (target >= 3x)"
        )
        print(
            f"   cached (Parquet decode cache, incl. file SHA-256):            {n / t_cached:12,.0f} msg/s"
            f"   {t_ref / t_cached:6.1f}x reference (target >= 20x)"
        )


if __name__ == "__main__":
    main()
