"""`sa infer replay` of whole studies, cold and warm, here and on a dask LocalCluster: does the cost grow
linearly with the study?

For each study's logs (``SA_BENCH_STUDIES=ST1/logs,ST300/logs``, the logs of ``sa simulate study ST --seed 1
[--subjects N]``) and each executor (this process; ``--executor dask --workers 2``), one cold run (a fresh
cache) then ``SA_BENCH_REPEAT`` warm runs, each `sa infer replay` in a new process, through the four default
methods. Printed as a Markdown table: subjects, recordings, trials, steps, wall, CPU (the process and its
waited-for children) and peak RSS (the largest single process: with dask, the command's own process), with
the load average at the start of each run; then per executor the ratio of the largest study's cost to the
smallest's against the ratio of their steps (1 = linear). The run directories of the two executors are
compared byte for byte (manifest without its command line). Skipped without ``SA_BENCH_STUDIES``.

Run: ``SA_BENCH_STUDIES=/work/st1/logs,/work/st100/logs python -m benchmarks replay_scale``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

EXECUTORS = {"local": [], "dask": ["--executor", "dask", "--workers", "2"]}


def _run(argv: list[str], env: dict[str, str] | None = None) -> tuple[float, float, float, float]:
    """(wall s, CPU s, peak RSS MB, 1-minute load at the start) of one child process."""
    load = os.getloadavg()[0]
    start = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    err = proc.stderr.read().decode() if proc.stderr else ""
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"failed: {' '.join(argv)}: {err[-500:]}")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024, load


def _size(logs: Path, run: Path) -> tuple[int, int, int, int]:
    """(subjects, recordings, trials, steps) of a study and its replay."""
    import pyarrow.parquet as pq

    files = sorted(logs.glob("*.mcap"))
    subjects = len({f.name.split("_")[0] for f in files})
    summary = json.loads((run / "summary.json").read_text())
    first = next(iter(summary.values()))
    rows = pq.ParquetFile(run / "predictions.parquet").metadata.num_rows
    return subjects, len(files), int(first["n_trials"]), rows // max(len(summary), 1)


def _same_run(a: Path, b: Path) -> bool:
    fa = {p.relative_to(a): p for p in a.rglob("*") if p.is_file()}
    fb = {p.relative_to(b): p for p in b.rglob("*") if p.is_file()}
    if sorted(fa) != sorted(fb):
        return False
    for rel, path in fa.items():
        if rel.name == "manifest.json":
            ma, mb = json.loads(path.read_text()), json.loads(fb[rel].read_text())
            ma.pop("command"), mb.pop("command")
            if ma != mb:
                return False
        elif path.read_bytes() != fb[rel].read_bytes():
            return False
    return True


def main() -> None:
    studies = [Path(s) for s in os.environ.get("SA_BENCH_STUDIES", "").split(",") if s]
    if not studies:
        print("   (SA_BENCH_STUDIES=ST1/logs,ST300/logs: the logs of `sa simulate study ST --seed 1 [--subjects N]`)")
        return
    repeat = int(os.environ.get("SA_BENCH_REPEAT", "1"))
    kinds = [k for k in os.environ.get("SA_BENCH_EXECUTORS", "local,dask").split(",") if k]
    sa = str(Path(sys.executable).with_name("sa"))
    print("| study | executor | run | subjects | recordings | trials | steps | wall s | CPU s | peak RSS MB | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    results: dict[tuple[str, str], list[tuple[int, float, float, float]]] = {}
    with tempfile.TemporaryDirectory(dir=os.environ.get("SA_BENCH_TMP")) as tmp:
        for logs in studies:
            runs: dict[str, Path] = {}
            for kind in kinds:
                cache = Path(tmp) / f"cache-{kind}-{logs.parent.name}"
                for label in ["cold"] + ["warm"] * repeat:
                    out = Path(tmp) / f"run-{kind}-{logs.parent.name}-{label}"
                    if out.exists():
                        import shutil

                        shutil.rmtree(out)
                    wall, cpu, rss, load = _run([sa, "infer", "replay", str(logs), "--out", str(out), "--cache",
                                                 str(cache), "-q", *EXECUTORS[kind]])
                    subjects, recordings, trials, steps = _size(logs, out)
                    runs[kind] = out
                    results.setdefault((kind, label), []).append((steps, wall, cpu, rss))
                    print(f"| {logs.parent.name} | {kind} | {label} | {subjects} | {recordings} | {trials} | {steps} | "
                          f"{wall:.1f} | {cpu:.1f} | {rss:.0f} | {load:.1f} |", flush=True)
            if len(runs) == 2:
                same = _same_run(runs["local"], runs["dask"])
                print(f"|   | local vs dask: run directories {'identical' if same else 'DIFFER'} | | | | | | | | | |")
    if len(studies) > 1:
        import statistics

        for (kind, label), rows in results.items():
            by_steps: dict[int, list[tuple[int, float, float, float]]] = {}
            for row in rows:
                by_steps.setdefault(row[0], []).append(row)
            # the median of each study's runs, smallest study against largest
            small, big = (tuple(statistics.median(r[i] for r in by_steps[n]) for i in range(4))
                          for n in (min(by_steps), max(by_steps)))
            print(f"   {kind} {label} (medians): steps ×{big[0] / small[0]:.1f} → wall ×{big[1] / small[1]:.1f}, "
                  f"CPU ×{big[2] / small[2]:.1f}, peak RSS ×{big[3] / small[3]:.1f}")


if __name__ == "__main__":
    main()
