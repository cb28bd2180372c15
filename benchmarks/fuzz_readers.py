"""Seeded fuzzing of every reader through the `sa` command line (not run by the test suite).

For each input class a valid file is written, then mutated N times with seeded byte- and text-level
mutations (bit flips, overwritten runs, truncation, inserted / duplicated / zeroed bytes; for text formats
also deleted and duplicated lines, numbers replaced by nan/inf/huge/negative values, deep nesting, other
encodings). Each mutant is run through the command a user would run on it, in this process, and
classified:

- clean: exit 0 (the damage did not matter or was recovered), or exit 1/2 with at most two stderr lines,
  one of them naming the file — never a traceback, never "internal error" (exit 3), never a hang;
- unclean: anything else (the first such cases of each class are listed).

Usage::

    .venv/bin/python benchmarks/fuzz_readers.py --per-class 40 --seed 16 [--classes mcap,pcd] [--json out.json]

Counts are deterministic for a seed (the mutants are; a few cases depend on timing only when they hang).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import signal
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

CASE_TIMEOUT_S = 60


class FuzzTimeout(BaseException):
    """A case ran longer than CASE_TIMEOUT_S (raised from SIGALRM; not an Exception, so nothing swallows it)."""


# ------------------------------------------------------------------------------------------------ mutations


def mutate_bytes(raw: bytes, rng: np.random.Generator, protect: int = 0) -> bytes:
    """One seeded byte-level mutation of `raw` (the first `protect` bytes are kept: magic numbers)."""
    b = bytearray(raw)
    n = len(b)
    lo = min(protect, max(0, n - 1))
    kind = int(rng.integers(0, 7))
    if kind == 0:  # a few bit flips
        for _ in range(int(rng.integers(1, 9))):
            i = int(rng.integers(lo, n))
            b[i] ^= 1 << int(rng.integers(0, 8))
    elif kind == 1:  # overwrite a run with random bytes
        i = int(rng.integers(lo, n))
        k = int(rng.integers(1, 64))
        b[i: i + k] = rng.integers(0, 256, min(k, n - i), dtype=np.uint8).tobytes()
    elif kind == 2:  # truncate
        b = b[: int(rng.integers(lo, n))]
    elif kind == 3:  # insert random bytes
        i = int(rng.integers(lo, n))
        b[i:i] = rng.integers(0, 256, int(rng.integers(1, 32)), dtype=np.uint8).tobytes()
    elif kind == 4:  # duplicate a region
        i = int(rng.integers(lo, n))
        k = int(rng.integers(1, 256))
        b[i:i] = b[i: i + k]
    elif kind == 5:  # zero a region
        i = int(rng.integers(lo, n))
        k = int(rng.integers(1, 128))
        b[i: i + k] = bytes(min(k, n - i))
    else:  # set a 4- or 8-byte field to an extreme value (sizes, counts, offsets)
        i = int(rng.integers(lo, max(lo + 1, n - 8)))
        width = 4 if rng.random() < 0.5 else 8
        value = int(rng.choice([0, 1, 2**31 - 1, 2**32 - 1, 2**63 - 1, 2**64 - 1]))
        b[i: i + width] = (value % (1 << (8 * width))).to_bytes(width, "little")
    return bytes(b)


_NUMBERS = ["nan", "inf", "-inf", "1e308", "-1", "0", "1e18", "99999999999999999999", '"x"', "[]", "true"]


def mutate_text(text: str, rng: np.random.Generator) -> bytes:
    """One seeded text-level mutation (lines, numbers, nesting, encodings), or a byte-level one."""
    lines = text.splitlines()
    kind = int(rng.integers(0, 8))
    if kind == 0 and lines:  # delete a line
        del lines[int(rng.integers(0, len(lines)))]
    elif kind == 1 and lines:  # duplicate a line
        i = int(rng.integers(0, len(lines)))
        lines.insert(i, lines[i])
    elif kind == 2:  # replace a number
        import re

        nums = [m.span() for m in re.finditer(r"(?<![\w.])-?\d+(\.\d+)?([eE][-+]?\d+)?", text)]
        if nums:
            a, z = nums[int(rng.integers(0, len(nums)))]
            return (text[:a] + str(rng.choice(_NUMBERS)) + text[z:]).encode()
    elif kind == 3:  # deep nesting
        depth = int(rng.integers(100, 5000))
        lines.append("deep = " + "[" * depth + "]" * depth)
    elif kind == 4:  # another encoding
        enc = str(rng.choice(["utf-16", "utf-32", "latin-1"]))
        return text.replace("e", "é").encode(enc, errors="replace")
    elif kind == 5 and lines:  # cut a line in half
        i = int(rng.integers(0, len(lines)))
        lines[i] = lines[i][: len(lines[i]) // 2]
    elif kind == 6 and lines:  # swap two lines
        i, j = (int(v) for v in rng.integers(0, len(lines), 2))
        lines[i], lines[j] = lines[j], lines[i]
    else:
        return mutate_bytes(text.encode(), rng)
    return ("\n".join(lines) + "\n").encode()


# ------------------------------------------------------------------------------------------------ classes


@dataclass
class InputClass:
    """A reader's input class: how to make a valid input, where to mutate, which command reads it."""

    name: str
    make: Callable[[Path], Path]  # writes the valid input into a folder, returns the file to mutate
    command: Callable[[Path, Path], list[str]]  # (mutated file, work folder) -> sa arguments
    text: bool = False
    protect: int = 0
    names: Callable[[Path], str] | None = None  # what the error line must name (default the mutated file)
    results: dict[str, int] = field(default_factory=lambda: {"tried": 0, "clean": 0})
    unclean: list[dict[str, object]] = field(default_factory=list)


def _trial(seed: int = 1):  # noqa: ANN202
    from sa_cli.replay.examples import example_trial

    return example_trial(25, seed=seed, trial_id=f"F{seed}")


def _write(fmt: str, storage: str = "mcap") -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        from sa_cli.replay import write_trials

        path = folder / {"mcap": "rec.mcap", "rosbag1": "rec.bag", "rosbag2": "bag"}[fmt]
        write_trials(path, [_trial()], fmt=fmt, storage=storage)
        return path
    return make


def _ros2_part(storage: str, part: str) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        bag = _write("rosbag2", storage)(folder)
        if part == "metadata":
            return bag / "metadata.yaml"
        return next(p for p in bag.iterdir() if p.name != "metadata.yaml")
    return make


def _pcd(encoding: str) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        import pypcd4

        rng = np.random.default_rng(3)
        xyz = np.c_[rng.uniform(-0.5, 0.5, (300, 2)), rng.uniform(0.9, 1.1, 300)].astype(np.float32)
        rgb = rng.uniform(0, 1, 300).astype(np.float32)
        pc = pypcd4.PointCloud.from_points(np.c_[xyz, rgb], ("x", "y", "z", "rgb"),
                                           (np.float32, np.float32, np.float32, np.float32))
        path = folder / f"c_{encoding}.pcd"
        pc.save(path, encoding=pypcd4.Encoding(encoding))
        return path
    return make


def _ply(fmt: str) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        rng = np.random.default_rng(4)
        xyz = rng.uniform(-0.5, 0.5, (200, 3)).astype(np.float32)
        head = (f"ply\nformat {fmt} 1.0\ncomment fuzz\nelement vertex {len(xyz)}\nproperty float x\n"
                "property float y\nproperty float z\nelement face 0\nproperty list uchar int vertex_indices\n"
                "end_header\n").encode()
        body = xyz.tobytes() if fmt == "binary_little_endian" else \
            ("\n".join(" ".join(f"{v:.5f}" for v in r) for r in xyz) + "\n").encode()
        path = folder / f"c_{fmt}.ply"
        path.write_bytes(head + body)
        return path
    return make


def _npz(folder: Path) -> Path:
    rng = np.random.default_rng(5)
    path = folder / "c.npz"
    np.savez(path, xyz=rng.uniform(-0.5, 0.5, (200, 3)).astype(np.float32),
             rgb=rng.integers(0, 255, (200, 3), dtype=np.uint8), label=rng.integers(0, 3, 200))
    return path


def _text(name: str, content: str) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        path = folder / name
        path.write_text(content)
        return path
    return make


CONFIG = "[inference]\nrate = 10.0\nconfidence_threshold = 0.6\n[inference.rbii]\nkappa = 0.4\nbeta = 2.0\n"
GOALS = ("[[goal]]\nname = \"cup\"\nposition = [0.1, 0.2, 0.3]\norientation = [0.0, 0.0, 0.0, 1.0]\n\n"
         "[[goal]]\nname = \"bottle\"\nposition = [0.3, -0.2, 0.1]\n\n"
         "[[goal]]\nname = \"plate\"\nposition = [-0.2, 0.1, 0.05]\n")  # the example trial's three goals
BETAS = "subject,interface,beta\nS01,snp,2.5\nS02,snp,1.25\n"
ANOVA = "subject,method,y\n" + "".join(f"S{s},{m},{s * 0.1 + k * 0.3 + (s * k) % 3 * 0.05:.3f}\n"
                                       for s in range(1, 7) for k, m in enumerate("abc"))


def _log(work: Path) -> Path:
    path = work / "base.mcap"
    if not path.exists():
        from sa_cli.replay import write_trials

        write_trials(path, [_trial(2)])
    return path


def _map_text() -> str:
    from sa_cli.resources import schema_dir

    return (schema_dir() / "topic-maps" / "sa.toml").read_text()


def classes() -> list[InputClass]:
    info = lambda f, w: ["log", "info", str(f), "--no-cache"]  # noqa: E731
    cloud = lambda f, w: ["perceive", "descriptors", str(f), "--descriptor", "rsd", "--radius", "0.05",  # noqa: E731
                          "--json"]
    bag_of = lambda f: str(f.parent)  # noqa: E731
    return [
        InputClass("mcap", _write("mcap"), info, protect=8),
        InputClass("ros1", _write("rosbag1"), info, protect=13),
        InputClass("ros2-sqlite storage", _ros2_part("sqlite3", "storage"), lambda f, w: info(f.parent, w),
                   protect=16, names=bag_of),
        InputClass("ros2-sqlite metadata.yaml", _ros2_part("sqlite3", "metadata"), lambda f, w: info(f.parent, w),
                   text=True, names=bag_of),
        InputClass("ros2-mcap storage", _ros2_part("mcap", "storage"), lambda f, w: info(f.parent, w), protect=8,
                   names=bag_of),
        InputClass("ros2-mcap metadata.yaml", _ros2_part("mcap", "metadata"), lambda f, w: info(f.parent, w),
                   text=True, names=bag_of),
        InputClass("pcd ascii", _pcd("ascii"), cloud, text=True),
        InputClass("pcd binary", _pcd("binary"), cloud),
        InputClass("pcd binary_compressed", _pcd("binary_compressed"), cloud),
        InputClass("ply ascii", _ply("ascii"), cloud, text=True),
        InputClass("ply binary", _ply("binary_little_endian"), cloud, protect=3),
        InputClass("npz", _npz, cloud),
        InputClass("toml config", _text("cfg.toml", CONFIG), lambda f, w: [
            "infer", "replay", str(_log(w)), "--out", str(w / f"run_{f.stem}"), "--config", str(f), "--cache",
            str(w / "cache"), "--methods", "amnesic"], text=True),
        InputClass("toml goals", _text("goals.toml", GOALS), lambda f, w: [
            "log", "export", str(_log(w)), "--goals", str(f), "--out", str(w / f"x_{f.stem}.parquet"), "--no-cache"],
            text=True),
        InputClass("toml topic map", _text("map.toml", _map_text()), lambda f, w: [
            "log", "export", str(_log(w)), "--map", str(f), "--out", str(w / f"x_{f.stem}.parquet"), "--no-cache"],
            text=True),
        InputClass("csv betas", _text("betas.csv", BETAS), lambda f, w: [
            "infer", "replay", str(_log(w)), "--betas", str(f), "--out", str(w / f"run_{f.stem}"), "--cache",
            str(w / "cache"), "--methods", "rbii2"], text=True),
        InputClass("csv anova table", _text("t.csv", ANOVA), lambda f, w: [
            "stats", "anova", str(f), "--dv", "y", "--within", "method", "--subject", "subject", "--json"],
            text=True),
    ]


# ------------------------------------------------------------------------------------------------ running


def _alarm(_sig: int, _frame: object) -> None:
    raise FuzzTimeout


def run_case(args: list[str]) -> tuple[int | str, str]:
    """Run ``sa ARGS`` in this process: (exit code or "timeout"/"exception", stderr)."""
    from sa_cli.cli import main

    err, out = io.StringIO(), io.StringIO()
    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(CASE_TIMEOUT_S)
    code: int | str
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                main(args)
                code = 0
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except FuzzTimeout:
        code = "timeout"
    except Exception as exc:  # escaped main() altogether
        code = "exception"
        err.write(f"{type(exc).__name__}: {exc}\n")
    finally:
        signal.alarm(0)
    return code, err.getvalue()


def is_clean(code: int | str, err: str, name: str) -> bool:
    if code == 0:
        return True
    if code not in (1, 2) or "Traceback" in err or "internal error" in err:
        return False
    lines = [ln for ln in err.splitlines() if ln.strip()]
    return 1 <= len(lines) <= 2 and any(name in ln for ln in lines)


def fuzz(per_class: int, seed: int, only: set[str] | None, verbose: bool) -> list[InputClass]:
    todo = [c for c in classes() if only is None or any(o in c.name for o in only)]
    root = Path(tempfile.mkdtemp(prefix="sa-fuzz-"))
    for k, cls in enumerate(todo):
        work = root / f"class{k}"
        work.mkdir()
        src = cls.make(work)
        pristine = src.read_bytes()
        rng = np.random.default_rng([seed, k])
        for i in range(per_class):
            data = mutate_text(pristine.decode("utf-8", errors="replace"), rng) if cls.text and rng.random() < 0.7 \
                else mutate_bytes(pristine, rng, cls.protect)
            if src.name == "metadata.yaml" or src.parent.name == "bag":
                target = src  # a bag's own file: mutate in place (restored below)
            else:
                target = work / f"m{i:04d}{src.suffix}"
            target.write_bytes(data)
            args = cls.command(target, work)
            t0 = time.perf_counter()
            code, err = run_case(args)
            name = cls.names(target) if cls.names else str(target)
            clean = is_clean(code, err, name)
            cls.results["tried"] += 1
            cls.results["clean"] += int(clean)
            if not clean and len(cls.unclean) < 5:
                lines = [ln for ln in err.splitlines() if ln.strip()]
                cls.unclean.append({"case": i, "exit": code, "stderr": lines[-3:], "seconds": round(
                    time.perf_counter() - t0, 1)})
            if verbose:
                print(f"{cls.name:28s} #{i:03d} exit={code!s:9s} {'clean' if clean else 'UNCLEAN'}", file=sys.stderr)
            if target == src:
                src.write_bytes(pristine)
    return todo


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--per-class", type=int, default=40)
    ap.add_argument("--seed", type=int, default=16)
    ap.add_argument("--classes", default="", help="comma-separated substrings of class names (default: all)")
    ap.add_argument("--json", type=Path, default=None, help="write counts and unclean examples here")
    ap.add_argument("--verbose", action="store_true")
    a = ap.parse_args()
    only = {c.strip() for c in a.classes.split(",") if c.strip()} or None
    t0 = time.perf_counter()
    done = fuzz(a.per_class, a.seed, only, a.verbose)
    print(f"{'input class':28s} {'tried':>6s} {'clean':>6s}")
    for c in done:
        print(f"{c.name:28s} {c.results['tried']:6d} {c.results['clean']:6d}")
        for u in c.unclean:
            print(f"    unclean #{u['case']}: exit {u['exit']}: {' | '.join(map(str, u['stderr']))[:300]}")
    total = sum(c.results["tried"] for c in done), sum(c.results["clean"] for c in done)
    print(f"{'total':28s} {total[0]:6d} {total[1]:6d}   ({time.perf_counter() - t0:.0f} s, seed {a.seed})")
    if a.json:
        a.json.write_text(json.dumps({c.name: {**c.results, "unclean": c.unclean} for c in done}, indent=2))


if __name__ == "__main__":
    main()
