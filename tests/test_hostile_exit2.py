"""Hostile input, bad input is exit 2 with one line: what readers raise becomes the file's problem,
batches go on past bad files and list them, config/goals/map/cloud errors name the right file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hostile_util import assert_clean, assert_file_error, error_lines, sa

from sa_cli.replay import write_trials
from sa_cli.replay.examples import example_trial

SEED = 16


def _flipped(raw: bytes, rng: np.random.Generator, start: int) -> bytes:
    b = bytearray(raw)
    for _ in range(int(rng.integers(1, 4))):
        i = int(rng.integers(start, len(b)))
        b[i] ^= 1 << int(rng.integers(0, 8))
    return bytes(b)


@pytest.fixture(scope="module")
def batch(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three good ROS1 bags and 16 damaged ones: seeded bit flips, a truncation, a broken LZ4 chunk."""
    folder = tmp_path_factory.mktemp("batch") / "logs"
    folder.mkdir()
    for k in range(3):
        write_trials(folder / f"good{k}.bag", [example_trial(30, seed=k, trial_id=f"G{k}")], fmt="rosbag1")
    src = folder.parent / "source.bag"
    write_trials(src, [example_trial(30, seed=9, trial_id="X")], fmt="rosbag1")
    raw = src.read_bytes()
    rng = np.random.default_rng(SEED)
    for k in range(14):
        (folder / f"flip{k:02d}.bag").write_bytes(_flipped(raw, rng, 13))
    (folder / "truncated.bag").write_bytes(raw[: len(raw) // 2])
    chunk = raw.index(b"compression=lz4")
    broken = bytearray(raw)
    broken[chunk + 200: chunk + 260] = bytes(60)  # inside the LZ4 frame: a decompression/checksum error
    (folder / "lz4.bag").write_bytes(bytes(broken))
    return folder


def _listed(err: str, folder: Path) -> set[str]:
    """Recordings a batch named on stderr (one line each)."""
    return {Path(w).name for line in error_lines(err) for w in line.replace(":", " ").split() if str(folder) in w}


def test_log_export_goes_on_past_damaged_bags(batch: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "steps.parquet"
    code, _, err = sa(capsys, "log", "export", batch, "--out", out, "--no-cache")
    assert_clean(code, err)
    assert code == 0, err
    ids = set(pd.read_parquet(out).trial_id)
    assert {"G0", "G1", "G2"} <= ids
    assert {"truncated.bag", "lz4.bag"} <= _listed(err, batch)
    assert len(_listed(err, batch)) >= 4  # most bit flips are detected; each named on its own line


def test_infer_replay_goes_on_past_damaged_bags(batch: Path, tmp_path: Path, capsys) -> None:
    run = tmp_path / "run"
    code, _, err = sa(capsys, "infer", "replay", batch, "--out", run, "--cache", tmp_path / "c")
    assert_clean(code, err)
    assert code == 0, err
    manifest = json.loads((run / "manifest.json").read_text())
    failed = {Path(f["path"]).name for f in manifest["failures"]}
    assert {"truncated.bag", "lz4.bag"} <= failed
    assert {"G0", "G1", "G2"} <= set(pd.read_parquet(run / "trials.parquet").trial_id)


def test_fit_beta_goes_on_past_damaged_bags(batch: Path, tmp_path: Path, capsys) -> None:
    code, _, err = sa(capsys, "fit-beta", batch, "--out", tmp_path / "b.csv", "--stage", "shared", "--cache",
                      tmp_path / "c")
    assert_clean(code, err)
    assert code == 0, err
    assert {"truncated.bag", "lz4.bag"} <= _listed(err, batch)
    assert len(pd.read_csv(tmp_path / "b.csv")) == 1


@pytest.mark.parametrize("cmd", [["infer", "replay"], ["log", "export"], ["fit-beta"]])
def test_a_glob_that_matched_nothing(cmd: list[str], tmp_path: Path, capsys) -> None:
    pattern = tmp_path / "nomatch*.mcap"  # the shell passes an unmatched glob through unchanged
    out = {"infer": tmp_path / "run", "log": tmp_path / "o.parquet", "fit-beta": tmp_path / "o.csv"}[cmd[0]]
    code, _, err = sa(capsys, *cmd, pattern, "--out", out)
    assert_file_error(code, err, pattern, "no such file")


def test_bmi_analyze_on_a_missing_folder(tmp_path: Path, capsys) -> None:
    code, _, err = sa(capsys, "bmi", "analyze", tmp_path / "missing", "--out", tmp_path / "out")
    assert_file_error(code, err, tmp_path / "missing", "no such file")


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("one") / "a.mcap"
    write_trials(path, [example_trial(20, seed=1, trial_id="A")])
    return path


CONFIGS = {
    "rate = inf": b"[inference]\nrate = inf\n",
    "kappa = nan": b"[inference.rbii]\nkappa = nan\n",
    "deep arrays": b"[inference]\nx = " + b"[" * 3000 + b"]" * 3000 + b"\n",
    "deep inline tables": b"[inference]\nx = " + b"{a=" * 3000 + b"1" + b"}" * 3000 + b"\n",
    "utf-16": "[inference]\nrate = 10.0\n".encode("utf-16"),
    "binary": bytes(np.random.default_rng(SEED).integers(0, 256, 300, dtype=np.uint8)),
    "latin-1": "[inference]\n# Größe\nrate = 10.0\n".encode("latin-1"),
    "a directory": b"",
}


@pytest.mark.parametrize("case", sorted(CONFIGS))
def test_config_file_errors_name_the_config_file(case: str, log: Path, tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "cfg.toml"
    if case == "a directory":
        cfg.mkdir()
    else:
        cfg.write_bytes(CONFIGS[case])
    code, _, err = sa(capsys, "infer", "replay", log, "--out", tmp_path / "run", "--config", cfg, "--cache",
                      tmp_path / "c")
    line = assert_file_error(code, err, cfg)
    assert str(log) not in line


@pytest.mark.parametrize("option", [["--rate", "inf"], ["--rate", "nan"], ["--set", "rbii.kappa=nan"],
                                    ["--set", "rbii.kappa=inf"]])
def test_non_finite_command_line_values(option: list[str], log: Path, tmp_path: Path, capsys) -> None:
    code, _, err = sa(capsys, "infer", "replay", log, "--out", tmp_path / "run", *option, "--cache", tmp_path / "c")
    assert code == 2 and "finite" in err and "Traceback" not in err, err
    assert len(error_lines(err)) == 1


GOALS = {
    "invalid TOML": "[[goal]\nname = 'x'\n",
    "NaN position": "[[goal]]\nname = 'cup'\nposition = [nan, 0.1, 0.2]\n",
    "inf orientation": "[[goal]]\nname = 'cup'\nposition = [0.0, 0.1, 0.2]\norientation = [0, 0, inf, 1]\n",
    "no entries": "title = 'no goals'\n",
    "utf-16": None,
}


@pytest.mark.parametrize("case", sorted(GOALS))
@pytest.mark.parametrize("cmd", [["log", "export"], ["infer", "replay"]])
def test_goals_file_errors_name_the_goals_file(case: str, cmd: list[str], log: Path, tmp_path: Path,
                                               capsys) -> None:
    goals = tmp_path / "goals.toml"
    text = GOALS[case]
    goals.write_bytes("[[goal]]\nname = 'cup'\nposition = [0, 0, 0]\n".encode("utf-16") if text is None
                      else text.encode())
    out = tmp_path / ("steps.parquet" if cmd[0] == "log" else "run")
    code, _, err = sa(capsys, *cmd, log, "--goals", goals, "--out", out, "--cache", tmp_path / "c")
    line = assert_file_error(code, err, goals)
    assert str(log) not in line


def test_topic_map_with_a_bad_regex(log: Path, tmp_path: Path, capsys) -> None:
    tm = tmp_path / "map.toml"
    tm.write_text('[map]\nname = "x"\nrobot = "auto"\nrobot_pattern = "(?P<robot>[a-z+"\n'
                  '[signals]\npose = "/{robot}/pose"\n')
    code, _, err = sa(capsys, "log", "export", log, "--map", tm, "--out", tmp_path / "x.parquet", "--no-cache")
    assert_file_error(code, err, tm, "regular expression")
    tm.write_text('[map]\nname = "x"\nrobot = "auto"\nrobot_pattern = "[a-z]+"\n[signals]\npose = "/{robot}/pose"\n')
    code, _, err = sa(capsys, "log", "export", log, "--map", tm, "--out", tmp_path / "x.parquet", "--no-cache")
    assert_file_error(code, err, tm, "(?P<robot>")


def _pcd(fields: str = "x y z", size: str = "4 4 4", typ: str = "F F F", count: str = "1 1 1", width: str = "5",
         height: str = "1", points: str = "5", data: str = "ascii", body: bytes | None = None) -> bytes:
    head = (f"# .PCD v0.7\nVERSION 0.7\nFIELDS {fields}\nSIZE {size}\nTYPE {typ}\nCOUNT {count}\nWIDTH {width}\n"
            f"HEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {points}\nDATA {data}\n")
    xyz = np.random.default_rng(SEED).uniform(-1, 1, (5, 3)).astype(np.float32)
    if body is None:
        body = ("\n".join(" ".join(f"{v:.4f}" for v in r) for r in xyz) + "\n").encode() if data == "ascii" \
            else xyz.tobytes()
    return head.encode() + body


PCDS = {
    "sizes fewer than fields": (_pcd(size="4 4"), "differ in length"),
    "unknown type": (_pcd(typ="F F Q"), "TYPE 'Q'"),
    "float of size 2": (_pcd(size="4 4 2"), "SIZE 2"),
    "size not a number": (_pcd(size="4 4 four"), "not a list of integers"),
    "negative width": (_pcd(width="-5"), "WIDTH"),
    "points contradict width": (_pcd(points="7"), "contradicts"),
    "unknown data": (_pcd(data="zipped"), "DATA 'zipped'"),
    "no data line": (b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\n", "no DATA"),
    "unknown header line": (b"VERSION 0.7\nFOO bar\nDATA ascii\n", "unknown line"),
    "text in ascii rows": (_pcd(body=b"1 2 3\n1 2 x\n1 2 3\n1 2 3\n1 2 3\n"), "not a number"),
    "short ascii row": (_pcd(body=b"1 2 3\n1 2\n1 2 3\n1 2 3\n1 2 3\n"), "row 1 has 2 values"),
    "compressed sizes lie": (_pcd(data="binary_compressed", body=b"\x10\x00\x00\x00\xff\xff\x00\x00" + bytes(16)),
                             "declares"),
    "count zero": (_pcd(count="1 1 0"), "COUNT 0"),
}


@pytest.mark.parametrize("case", sorted(PCDS))
def test_pcd_errors_are_one_line(case: str, tmp_path: Path, capsys) -> None:
    data, words = PCDS[case]
    path = tmp_path / "bad.pcd"
    path.write_bytes(data)
    code, _, err = sa(capsys, "perceive", "descriptors", path, "--descriptor", "rsd", "--radius", "0.05")
    line = assert_file_error(code, err, path, words)
    assert "pydantic" not in err and "validation error" not in err and len(line) < 300


def test_one_point_pcd_is_read(tmp_path: Path, capsys) -> None:
    path = tmp_path / "one.pcd"
    path.write_bytes(_pcd(width="1", points="1", body=b"0.1 0.2 1.0\n"))
    code, _, err = sa(capsys, "perceive", "descriptors", path, "--descriptor", "rsd", "--radius", "0.05", "--json")
    assert_clean(code, err)


PLY_HEAD = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
PLYS = {
    "no end_header": (PLY_HEAD.encode(), "end_header"),
    "element count not a number": (PLY_HEAD.replace("vertex 3", "vertex three").encode() + b"end_header\n",
                                   "element NAME COUNT"),
    "property without a name": (PLY_HEAD.replace("property float z", "property float").encode()
                                + b"end_header\n", "property TYPE NAME"),
    "property before element": (b"ply\nformat ascii 1.0\nproperty float x\nend_header\n", "before any element"),
    "unknown keyword": (PLY_HEAD.encode() + b"vertices 3\nend_header\n", "unknown header keyword"),
    "truncated binary": (PLY_HEAD.replace("ascii", "binary_little_endian").encode() + b"end_header\n" + bytes(20),
                         "truncated"),
    "missing rows": (PLY_HEAD.encode() + b"end_header\n0 0 1\n", "truncated"),
}


@pytest.mark.parametrize("case", sorted(PLYS))
def test_ply_header_errors_are_one_line(case: str, tmp_path: Path, capsys) -> None:
    data, words = PLYS[case]
    path = tmp_path / "bad.ply"
    path.write_bytes(data)
    code, _, err = sa(capsys, "perceive", "descriptors", path, "--descriptor", "rsd", "--radius", "0.05")
    assert_file_error(code, err, path, words)


def test_npz_errors_are_one_line(tmp_path: Path, capsys) -> None:
    cases = {
        "strings.npz": {"xyz": np.array([["a", "b", "c"]])},
        "flat.npz": {"xyz": np.arange(7.0)},
        "ragged.npz": {"xyz": np.zeros((4, 3)), "rgb": np.zeros((2, 3), np.uint8)},
    }
    for name, arrays in cases.items():
        np.savez(tmp_path / name, **arrays)
    (tmp_path / "notzip.npz").write_bytes(b"PK\x03\x04 not really")
    for name in [*cases, "notzip.npz"]:
        code, _, err = sa(capsys, "perceive", "descriptors", tmp_path / name, "--descriptor", "rsd", "--radius",
                          "0.05")
        assert_file_error(code, err, tmp_path / name)
