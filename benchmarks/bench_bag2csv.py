"""Parse rate of bag2csv folders: the 36 session folders of the shared ciaa study (~60 MB of CSV) decoded by
`sa_cli.replay.reader.decode_recording` (pyarrow's CSV reader + vectorized unquoting and list parsing), against
pandas' default ``read_csv`` on the same files (which only splits the cells: strings stay quoted, lists stay text).

Also the cold time: a fresh interpreter that imports `sa_cli` and decodes every session once (target: well
under 10 s on 2 cores, since the whole ``sa study analyze`` of the study must finish in 10 s).

Run: `python -m benchmarks bag2csv` (needs ``../shared/data/external`` or ``$SA_EXTERNAL_DATA``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def sessions_root() -> Path:
    """``$SA_EXTERNAL_DATA/argallab/ciaa/sessions`` (default ``../shared/data/external``)."""
    env = os.environ.get("SA_EXTERNAL_DATA")
    base = Path(env) if env else ROOT.parent / "shared" / "data" / "external"
    return base / "argallab" / "ciaa" / "sessions"


def _best(fn, repeat: int = 3) -> float:  # type: ignore[no-untyped-def]
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


COLD = (
    "import sys, time; t = time.perf_counter(); from sa_cli.replay import expand_paths; "
    "from sa_cli.replay.reader import decode_recording; "
    "n = sum(sum(d.count for d in decode_recording(p).topics.values()) for p in expand_paths([sys.argv[1]])); "
    "print(n, time.perf_counter() - t)"
)


def main() -> None:
    """Print MB/s and rows/s of `sa`'s decode and of pandas' read_csv, their ratio, and the cold time."""
    import pandas as pd

    from sa_cli.replay import expand_paths
    from sa_cli.replay.reader import decode_recording

    root = sessions_root()
    if not root.is_dir():
        print(f"   skipped: {root} not found (set SA_EXTERNAL_DATA)")
        return
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", COLD, str(root)], capture_output=True, text=True, check=True)
    wall = time.perf_counter() - start
    rows_cold, t_cold = proc.stdout.split()
    sessions = expand_paths([root])
    files = sorted(f for s in sessions for f in s.glob("_*.csv"))
    mb = sum(f.stat().st_size for f in files) / 1e6

    def ours() -> int:
        return sum(sum(t.count for t in decode_recording(s).topics.values()) for s in sessions)

    def pandas_default() -> int:
        return sum(len(pd.read_csv(f)) for f in files)

    rows = ours()
    assert rows == pandas_default() == int(rows_cold), "row counts differ"
    t_ours = _best(ours)
    t_pd = _best(pandas_default)
    print(f"   {len(sessions)} sessions, {len(files)} CSV files, {mb:.1f} MB, {rows:,} rows")
    print(
        f"   cold (fresh interpreter: import sa_cli + decode all): {float(t_cold):6.2f} s in-process, "
        f"{wall:6.2f} s wall incl. interpreter start   (target: well under 10 s)"
    )
    for label, t in (("sa decode_recording (typed columns):", t_ours), ("pandas read_csv default (raw cells):", t_pd)):
        print(f"   {label} {mb / t:7.1f} MB/s  {rows / t:12,.0f} rows/s  {t:.2f} s")
    print(f"   ratio: sa is {t_pd / t_ours:.2f}x pandas' default read_csv")


if __name__ == "__main__":
    main()
