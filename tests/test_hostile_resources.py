"""Hostile input, bounded resources: decompression bounded by the declared size and a cap,
YAML aliases refused, neighbourhoods capped, huge design counts refused before anything runs."""

from __future__ import annotations

import struct
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
from hostile_util import assert_clean, assert_file_error, sa

from sa_cli.replay import write_trials
from sa_cli.replay.examples import example_trial
from sa_cli.replay.mcap_io import OP_CHUNK

# ------------------------------------------------------------------------------------------ crafted files


def _mcap_chunks(raw: bytes) -> list[int]:
    """Byte offsets of the Chunk records of an MCAP file (walking the data section record by record)."""
    pos, out = 8, []
    while pos + 9 <= len(raw):
        op, length = raw[pos], struct.unpack_from("<Q", raw, pos + 1)[0]
        if op == OP_CHUNK:
            out.append(pos)
        if op == 0x0F:  # DataEnd
            break
        pos += 9 + length
    return out


def _with_chunk_size(raw: bytes, size: int) -> bytes:
    """The file with its first chunk's declared uncompressed size replaced."""
    at = _mcap_chunks(raw)[0] + 9 + 16  # record header, message start/end times
    return raw[:at] + struct.pack("<Q", size) + raw[at + 8:]


def _without_summary(raw: bytes) -> bytes:
    """The file with the footer's summary offset zeroed: readers fall back to the streaming reader."""
    at = len(raw) - 8 - 29 + 9
    return raw[:at] + struct.pack("<Q", 0) + raw[at + 8:]


@pytest.fixture(params=["zstd", "lz4"])
def mcap_file(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    from sa_cli.replay.mcap_io import OutTopic, write_mcap
    from sa_cli.replay.msgs import msgdef
    from sa_cli.replay.writer import encode_topic, trial_topics

    outs = []
    for tc in trial_topics(example_trial(40, seed=4, trial_id="M")):
        buf, st = encode_topic(tc)
        outs.append(OutTopic(tc.topic, tc.msgtype, msgdef(tc.msgtype), tc.log_ns, buf, st))
    path = tmp_path / f"{request.param}.mcap"
    write_mcap(path, outs, compression=request.param)
    return path


@pytest.mark.parametrize("stream", [False, True], ids=["indexed", "streaming"])
def test_mcap_chunk_claiming_gigabytes_is_an_error_naming_the_file(mcap_file: Path, stream: bool, capsys) -> None:
    raw = _with_chunk_size(mcap_file.read_bytes(), 8 << 30)
    bad = mcap_file.with_name("bomb.mcap")
    bad.write_bytes(_without_summary(raw) if stream else raw)
    t0 = time.perf_counter()
    code, _, err = sa(capsys, "log", "info", bad, "--no-cache")
    assert time.perf_counter() - t0 < 20
    assert_file_error(code, err, bad, "8,589,934,592 bytes", "cap")


@pytest.mark.parametrize("stream", [False, True], ids=["indexed", "streaming"])
def test_mcap_chunk_decompressing_past_its_declared_size_is_refused(mcap_file: Path, stream: bool, capsys) -> None:
    raw = _with_chunk_size(mcap_file.read_bytes(), 100)  # the data inflate far beyond the 100 bytes declared
    bad = mcap_file.with_name("small.mcap")
    bad.write_bytes(_without_summary(raw) if stream else raw)
    code, _, err = sa(capsys, "log", "info", bad, "--no-cache")
    assert_file_error(code, err, bad, "more than the 100 bytes")


def test_the_cap_is_configurable(mcap_file: Path, capsys, monkeypatch: pytest.MonkeyPatch) -> None:
    code, _, err = sa(capsys, "log", "info", mcap_file, "--no-cache")
    assert code == 0, err
    monkeypatch.setenv("SA_MAX_CHUNK_BYTES", "1000")
    code, _, err = sa(capsys, "log", "info", mcap_file, "--no-cache")
    assert_file_error(code, err, mcap_file, "cap of 1,000")
    monkeypatch.setenv("SA_MAX_CHUNK_BYTES", "lots")
    code, _, err = sa(capsys, "log", "info", mcap_file, "--no-cache")
    assert code == 2 and "SA_MAX_CHUNK_BYTES" in err and "Traceback" not in err


def _ros1_bag(path: Path, compression: str, n: int = 200) -> Path:
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    string = store.types["std_msgs/msg/String"]
    writer = Writer(path)
    writer.set_compression(Writer.CompressionFormat[compression.upper()])
    with writer:
        conn = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        for k in range(n):
            data = store.serialize_ros1(string(data="x" * 200), string.__msgtype__)
            writer.write(conn, 1_000_000_000 + k * 10_000_000, data)
    return path


def _with_ros1_chunk_size(raw: bytes, size: int) -> bytes:
    at = raw.index(b"\x09\x00\x00\x00size=") + 9  # the chunk header's `size` field (uncompressed bytes)
    return raw[:at] + struct.pack("<I", size) + raw[at + 4:]


@pytest.mark.parametrize("compression", ["bz2", "lz4"])
def test_ros1_chunks_are_bounded_by_their_declared_size(compression: str, tmp_path: Path, capsys,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    good = _ros1_bag(tmp_path / "good.bag", compression)
    code, out, err = sa(capsys, "log", "info", good, "--json", "--no-cache")
    assert code == 0 and '"count": 200' in out, err
    small = tmp_path / "small.bag"
    small.write_bytes(_with_ros1_chunk_size(good.read_bytes(), 64))
    code, _, err = sa(capsys, "log", "info", small, "--no-cache")
    assert_file_error(code, err, small, "more than the 64 bytes")
    huge = tmp_path / "huge.bag"
    huge.write_bytes(_with_ros1_chunk_size(good.read_bytes(), 0xFFFF_FFF0))
    monkeypatch.setenv("SA_MAX_CHUNK_BYTES", str(64 << 20))
    code, _, err = sa(capsys, "log", "info", huge, "--no-cache")
    assert_file_error(code, err, huge, "4,294,967,280 bytes", "cap")


LAUGHS = "".join(
    f"lol{k}: &l{k} [" + ", ".join([f"*l{k - 1}" if k else '"lol"'] * 10) + "]\n" for k in range(9)
)


def test_yaml_aliases_in_rosbag2_metadata_are_refused_unexpanded(tmp_path: Path, capsys) -> None:
    bag = tmp_path / "bag"
    write_trials(bag, [example_trial(10, seed=2, trial_id="Y")], fmt="rosbag2", storage="sqlite3")
    meta = bag / "metadata.yaml"
    meta.write_text(LAUGHS + meta.read_text())  # 10^9 "lol"s if expanded
    t0 = time.perf_counter()
    code, _, err = sa(capsys, "log", "info", bag, "--no-cache")
    assert time.perf_counter() - t0 < 10
    assert_file_error(code, err, bag, "aliases")


def test_qos_profiles_with_aliases_are_compared_without_expanding(tmp_path: Path, capsys) -> None:
    bag = tmp_path / "bag"
    write_trials(bag, [example_trial(10, seed=2, trial_id="Q")], fmt="rosbag2", storage="sqlite3")
    meta = bag / "metadata.yaml"
    text = meta.read_text()
    bomb = LAUGHS.replace("\n", "\\n").replace('"', '\\"')
    assert "offered_qos_profiles" in text
    lines = [f'      offered_qos_profiles: "{bomb}"' if "offered_qos_profiles" in ln else ln
             for ln in text.splitlines()]
    meta.write_text("\n".join(lines) + "\n")
    t0 = time.perf_counter()
    code, _, err = sa(capsys, "log", "info", bag, "--no-cache")
    assert time.perf_counter() - t0 < 10
    assert_clean(code, err)


def test_radius_neighbourhoods_of_duplicate_points_are_capped(monkeypatch: pytest.MonkeyPatch) -> None:
    from sa_cli.algorithms.perception.descriptors import rsd
    from sa_cli.algorithms.perception.surface import NeighbourhoodCapWarning, radius_neighbourhoods

    rng = np.random.default_rng(16)
    spread = rng.uniform(-0.5, 0.5, (400, 3))
    pts = np.vstack([np.tile([[0.1, 0.2, 1.0]], (1500, 1)), spread])  # 1,500 identical points: 2.25 M pairs
    monkeypatch.setenv("SA_MAX_NEIGHBOUR_PAIRS", "100000")
    with pytest.warns(NeighbourhoodCapWarning, match="2,250,"):
        nbh = radius_neighbourhoods(pts, pts, 0.03)
    assert nbh.counts.max() == 100_000 // len(pts) == 52
    assert nbh.counts[1500:].min() >= 1  # a spread point still finds itself
    monkeypatch.setenv("SA_MAX_NEIGHBOUR_PAIRS", "10000000")  # under the budget: the full radius search
    with warnings.catch_warnings():
        warnings.simplefilter("error", NeighbourhoodCapWarning)
        full = radius_neighbourhoods(pts, pts, 0.03)
    assert full.counts[:1500].tolist() == [1500] * 1500
    monkeypatch.setenv("SA_MAX_NEIGHBOUR_PAIRS", "100000")
    normals = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    with pytest.warns(NeighbourhoodCapWarning):
        res = rsd(pts, normals, 0.03)
    assert res.r_min.shape == (len(pts),)


DESIGNS = {
    "training_repetitions = 1000000000": ("[protocol]\ntraining_repetitions = 1000000000\n", "training_repetitions"),
    "training_repetitions = 1e9": ("[protocol]\ntraining_repetitions = 1e9\n", "training_repetitions"),
    "groups.n = 1e18": ('[[groups]]\ngroup = "uninjured"\ninterface = "snp"\nn = 1000000000000000000\n',
                        "groups[0].n"),
    "change_of_intent_trials = 10**9": ("[protocol]\nchange_of_intent_trials = 1000000000\n",
                                        "change_of_intent_trials"),
    "observers = 10**12": ("[human_inference]\nenabled = true\nobservers = 1000000000000\n", "observers"),
}


@pytest.mark.parametrize("case", sorted(DESIGNS))
def test_huge_design_counts_are_refused_before_anything_runs(case: str, tmp_path: Path, capsys) -> None:
    text, key = DESIGNS[case]
    design = tmp_path / "huge.toml"
    design.write_text(text)
    t0 = time.perf_counter()
    code, _, err = sa(capsys, "simulate", "study", tmp_path / "out", "--design", design)
    assert time.perf_counter() - t0 < 10
    assert_file_error(code, err, design, key)
    assert not (tmp_path / "out").exists()


def test_huge_subject_count_on_the_command_line_is_refused(tmp_path: Path, capsys) -> None:
    code, _, err = sa(capsys, "simulate", "study", tmp_path / "out", "--design", "small", "--subjects", 10**9)
    assert code == 2 and "--subjects" in err and "Traceback" not in err
