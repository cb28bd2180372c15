"""`sa study analyze` on the shared ciaa study (36 bag2csv sessions, ~60 MB of CSV): time, cold.

Prints the wall and CPU time of one cold run of the command in a fresh process (the acceptance target
is < 10 s on 2 cores), the time of each phase in-process, and the CSV parse rate of the reader
(`decode_recording` on every session folder) against pandas' default ``read_csv`` on the same files
(which only splits the text: no unquoting, no list columns).

Run: ``python -m benchmarks study`` (skips when the external data folder is absent).
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "data" / "studies" / "ciaa.toml"


def _data() -> Path | None:
    env = os.environ.get("SA_EXTERNAL_DATA")
    base = Path(env) if env else ROOT.parent / "shared" / "data" / "external"
    ciaa = base / "argallab" / "ciaa"
    return ciaa if ciaa.is_dir() else None


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def main() -> None:
    data = _data()
    if data is None:
        print("   external ciaa data not found; skipped")
        return
    sa = Path(sys.executable).with_name("sa")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        cpu0 = _children_cpu()
        t0 = time.perf_counter()
        proc = subprocess.run([str(sa), "study", "analyze", str(STUDY), "--root", str(data), "--out", str(out), "-q",
                               "--json"], capture_output=True, text=True)
        wall = time.perf_counter() - t0
        cpu = _children_cpu() - cpu0
        if proc.returncode != 0:
            print(f"   sa study analyze failed ({proc.returncode}): {proc.stderr.strip().splitlines()[-1:]}")
            return
    print(f"   sa study analyze ciaa (cold, new process): {wall:.2f} s wall, {cpu:.2f} s CPU (target < 10 s)")

    from sa_cli.pipelines.study import analyze_study, load, study_trials, write_run
    from sa_cli.replay.reader import decode_recording
    from sa_cli.study.analysis import analyze_table

    study = load(STUDY, data)
    t = time.perf_counter()
    trials = study_trials(study)
    t_read = time.perf_counter() - t
    t = time.perf_counter()
    analyze_table(trials.trials, study.metric_names, study.design, study.tests, study.tested_metrics)
    t_an = time.perf_counter() - t
    run = analyze_study(study)
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        write_run(run, Path(tmp) / "run")
        t_write = time.perf_counter() - t
    print(f"   phases in-process (warm): read + segment + metrics {t_read:.2f} s, analysis {t_an:.2f} s, "
          f"figures + report + files {t_write:.2f} s")

    import pandas as pd

    folders = sorted(p for p in (data / "sessions").iterdir() if p.is_dir())
    files = [f for d in folders for f in sorted(d.glob("_*.csv"))]
    size = sum(f.stat().st_size for f in files) / 1e6
    t = time.perf_counter()
    for d in folders:
        decode_recording(d)
    t_ours = time.perf_counter() - t
    t = time.perf_counter()
    for f in files:
        pd.read_csv(f)
    t_pd = time.perf_counter() - t
    print(f"   CSV parse: {size:.1f} MB in {len(files)} files; sa reader {size / t_ours:.0f} MB/s ({t_ours:.2f} s), "
          f"pandas read_csv default {size / t_pd:.0f} MB/s ({t_pd:.2f} s); ratio {t_pd / t_ours:.2f}×")


if __name__ == "__main__":
    main()
