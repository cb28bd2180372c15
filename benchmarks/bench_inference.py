"""Throughput of the batched inference engine vs the per-trial, per-step reference.

Batch: 500 trials × 600 steps × 4 goals (synthetic random-walk trials, joystick3 modes). Every method
runs over the whole batch; the reference (`reference_inference.py`) runs trial by trial, step by step
on a subset (it is slow) and its throughput is measured in the same unit: steps × goals per second.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.reference_inference import RefTrial, ref_trial
from sa_cli.algorithms.inference import InferenceConfig, TrialBatch, run_method
from sa_cli.algorithms.interfaces import layout

N_TRIALS, N_STEPS, N_GOALS = 500, 600, 4
REF_TRIALS = {"amnesic": 40, "memory": 40, "rbii1": 20, "rbii2": 6}


def make_batch(seed: int = 0, n_trials: int = N_TRIALS) -> TrialBatch:
    """Random-walk trials toward random goals, joystick3 modes switching now and then (also used by
    `bench_peers`)."""
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.normal(scale=0.01, size=(n_trials, N_STEPS, 3)), axis=1)
    q = rng.normal(size=(n_trials, N_STEPS, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    u = rng.normal(scale=0.1, size=(n_trials, N_STEPS, 6))
    mode = (np.cumsum(rng.random((n_trials, N_STEPS)) < 0.02, axis=1) % 2).astype(np.int64)
    dof = layout("joystick3").twist_mask(mode)
    u = np.where(dof, u, 0.0)
    goals = np.concatenate([rng.normal(scale=0.4, size=(n_trials, N_GOALS, 3)),
                            rng.normal(size=(n_trials, N_GOALS, 4))], axis=-1)
    return TrialBatch.from_arrays(x, q, u, goals, dof_mask=dof)


def main() -> None:
    """Print steps × goals / s for every method, batched and reference, and their ratio."""
    batch = make_batch()
    cfg = InferenceConfig()
    work = N_TRIALS * N_STEPS * N_GOALS
    print(f"batch: {N_TRIALS} trials × {N_STEPS} steps × {N_GOALS} goals")
    print("(wall-clock throughput; the CPU ratio, from process time, is less sensitive to a loaded machine)")
    print(f"{'method':<8} {'batched steps·goals/s':>22} {'reference steps·goals/s':>24} {'ratio':>8} "
          f"{'CPU ratio':>10}  max |Δp|")
    for method in ("amnesic", "memory", "rbii1", "rbii2"):
        start, cpu = time.perf_counter(), time.process_time()
        res = run_method(method, batch, cfg)
        batched = work / (time.perf_counter() - start)
        batched_cpu = work / max(time.process_time() - cpu, 1e-9)
        n_ref = REF_TRIALS[method]
        start, cpu = time.perf_counter(), time.process_time()
        err = 0.0
        for i in range(n_ref):
            p, _, _ = ref_trial(RefTrial(batch.x[i], batch.q[i], batch.u_h[i], batch.dof_mask[i], batch.goals[i]),
                                method, cfg)
            err = max(err, float(np.abs(p - res.probs_or_scores[i]).max()))
        reference = n_ref * N_STEPS * N_GOALS / (time.perf_counter() - start)
        reference_cpu = n_ref * N_STEPS * N_GOALS / max(time.process_time() - cpu, 1e-9)
        print(f"{method:<8} {batched:>22.3e} {reference:>24.3e} {batched / reference:>7.0f}× "
              f"{batched_cpu / reference_cpu:>9.0f}×  {err:.1e}   (reference timed on {n_ref} trials)")
    study = os.environ.get("SA_BENCH_STUDY")
    if study:
        study_replay(Path(study))
    else:
        print("(full-study replay, cold and warm: SA_BENCH_STUDY=STUDY/logs make bench, the logs of "
              "`sa simulate study STUDY --seed 1`)")


def _run(argv: list[str]) -> tuple[float, float, float]:
    """Wall seconds, CPU seconds and peak RSS (MB) of one child process."""
    start = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"failed: {' '.join(argv)}: {proc.stderr.read().decode()[-500:] if proc.stderr else ''}")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024


def study_replay(logs: Path, ref_trials: int = 3) -> None:
    """`sa infer replay` of a whole study, cold (empty cache) then warm, against the reference methods.

    The reference (`reference_inference.py`, step by step) runs on the first `ref_trials` trials per method;
    its time for the whole study is extrapolated from its steps per second (inference only: no reading
    or writing), and the ratio is that time over the replay's.
    """
    from sa_cli.replay import expand_paths, load_many

    sa = str(Path(sys.executable).with_name("sa"))
    with tempfile.TemporaryDirectory() as tmp:
        cache = str(Path(tmp) / "cache")
        cold = _run([sa, "infer", "replay", str(logs), "--out", f"{tmp}/cold", "--cache", cache])
        warm = _run([sa, "infer", "replay", str(logs), "--out", f"{tmp}/warm", "--cache", cache])
        trials, _ = load_many(expand_paths([logs]), cache_dir=cache)
    cfg = InferenceConfig()
    total_steps = sum(tr.n_steps for tr in trials)
    ref_seconds = 0.0
    for method in cfg.methods:
        steps, start = 0, time.perf_counter()
        for tr in trials[:ref_trials]:
            b = TrialBatch.from_trials([tr])
            ref_trial(RefTrial(b.x[0], b.q[0], b.u_h[0], b.dof_mask[0], b.goals[0]), method, cfg)
            steps += tr.n_steps
        ref_seconds += total_steps * (time.perf_counter() - start) / max(steps, 1)
    print(f"study {logs}: {len(trials)} trials, {total_steps} steps, methods {', '.join(cfg.methods)}")
    print(f"reference (extrapolated from {ref_trials} trials per method): {ref_seconds:.1f} s")
    for name, (wall, cpu, rss) in (("cold", cold), ("warm", warm)):
        print(f"sa infer replay {name}: {wall:.1f} s wall, {cpu:.1f} s CPU, peak {rss:.0f} MB, "
              f"{ref_seconds / wall:.1f}x the reference")


if __name__ == "__main__":
    main()
