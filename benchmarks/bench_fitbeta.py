"""fit-beta throughput: 30 subjects × 10 training trials × 600 steps (4 goals), β grid of 41 + refinement.

The batched fit (`sa_cli.pipelines.fit_beta.fit_subjects`: every candidate × trial of every subject in
one lock-step pass, a vectorised golden-section refinement of every subject at once — one batched
engine pass per iteration — and the bootstrap replicates fitted by the same estimator on the stored
per-trial losses) against
`reference_fit_beta`, a straightforward fit that loops over subjects, β candidates and trials one at a
time, each (trial, β) one `run_method("rbii2", ...)` call on a batch of one trial, then
`minimize_scalar` per subject with the same per-trial loop. The reference is run on a subset (one
subject, `REF_TRIALS` trials) and its time extrapolated linearly to the full study: its cost is one
engine call per (trial, evaluation), so time = per-call time × trials × (grid + refinement evaluations).
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.optimize import minimize_scalar

from sa_cli.algorithms.inference import InferenceConfig, TrialBatch, run_method
from sa_cli.algorithms.rationality import RationalityConfig, step_losses
from sa_cli.pipelines.fit_beta import fit_subjects
from sa_cli.pipelines.fit_beta_synth import rational_subjects

N_SUBJECTS, N_TRIALS, N_STEPS, N_GOALS = 30, 10, 600, 4
REF_TRIALS = 1


def reference_fit_beta(trials: Sequence[Any], cfg: InferenceConfig, rcfg: RationalityConfig) -> tuple[float, int]:
    """β* of one subject by loops: every grid candidate, then Brent, each trial run on its own.

    Returns:
        (β*, number of objective evaluations, each one engine call per trial).
    """
    batches = [TrialBatch.from_trials([tr]) for tr in trials]

    def mean_loss(beta: float) -> float:
        total, steps = 0.0, 0
        for batch in batches:
            res = run_method("rbii2", batch, cfg, params={"beta": np.array([beta])})
            s, c = step_losses(res.probs_or_scores, batch.true_goal)
            total += float(s[0])
            steps += int(c[0])
        return total / steps

    grid = rcfg.grid()
    curve = np.array([mean_loss(float(b)) for b in grid])
    j = int(np.argmin(curve))
    lo, hi = np.log(grid[max(j - 1, 0)]), np.log(grid[min(j + 1, grid.size - 1)])
    res = minimize_scalar(lambda x: mean_loss(float(np.exp(x))), bounds=(lo, hi), method="bounded",
                          options={"xatol": rcfg.xatol})
    best = float(np.exp(res.x)) if res.fun <= curve[j] else float(grid[j])
    return best, grid.size + int(res.nfev)


def main() -> None:
    cfg = InferenceConfig()
    rcfg = RationalityConfig()
    rng = np.random.default_rng(0)
    true = np.exp(rng.uniform(np.log(0.3), np.log(30.0), N_SUBJECTS))
    trials = rational_subjects(true, seed=1, n_training=N_TRIALS, n_steps=N_STEPS, n_goals=N_GOALS, cfg=cfg)
    training: dict[str, list[Any]] = {}
    for tr in trials:
        training.setdefault(tr.info.subject, []).append(tr)
    rows = N_SUBJECTS * N_TRIALS * rcfg.grid_points
    print(f"   study: {N_SUBJECTS} subjects × {N_TRIALS} trials × {N_STEPS} steps, {N_GOALS} goals; "
          f"grid {rcfg.grid_points} β + bounded refinement + {rcfg.bootstrap} bootstrap replicates")

    timings = {}
    cpu_fit = 0.0
    fits = {}
    for workers in (1, 2):
        start, cpu = time.perf_counter(), time.process_time()
        fits[workers] = fit_subjects(training, cfg, rcfg, workers=workers)
        timings[workers] = time.perf_counter() - start
        if workers == 1:
            cpu_fit = time.process_time() - cpu
        cpu_note = f", CPU {cpu_fit:5.2f} s" if workers == 1 else ""
        print(f"   batched fit, {workers} worker(s): {timings[workers]:6.2f} s wall{cpu_note}  "
              f"({rows * N_STEPS / timings[workers] / 1e6:5.2f} M candidate-trial-steps/s)")
    same = all(fits[1][s].beta == fits[2][s].beta for s in training)
    print(f"   1 and 2 workers give identical β*: {same}")

    subject = next(iter(training))
    subset = training[subject][:REF_TRIALS]
    start, cpu = time.perf_counter(), time.process_time()
    ref_beta, n_eval = reference_fit_beta(subset, cfg, rcfg)
    ref_time = time.perf_counter() - start
    ref_cpu = (time.process_time() - cpu) * N_SUBJECTS * N_TRIALS / REF_TRIALS
    if os.getloadavg()[0] > (os.cpu_count() or 1):
        print(f"   note: load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: wall times include "
              "waiting for other processes")
    per_call = ref_time / (REF_TRIALS * n_eval)
    ref_full = per_call * N_SUBJECTS * N_TRIALS * n_eval
    check = fit_subjects({subject: subset}, cfg, rcfg)[subject].beta
    print(f"   reference (loops over candidates and trials), run on 1 subject × {REF_TRIALS} trials: "
          f"{ref_time:.2f} s for {n_eval} evaluations ({per_call * 1e3:.1f} ms per trial-evaluation)")
    print(f"   reference extrapolated to the full study ({N_SUBJECTS * N_TRIALS} trials × {n_eval} evaluations): "
          f"{ref_full:.0f} s  [extrapolated from the subset, not measured]")
    print(f"   same β* on the subset: reference (Brent) {ref_beta:.6g}, batched (golden section) {check:.6g} "
          f"(rel. diff {abs(ref_beta - check) / ref_beta:.1e})")
    best = min(timings.values())
    print(f"   speed-up vs reference: {ref_full / best:.0f}× wall (best of 1/2 workers: {best:.2f} s), "
          f"{ref_cpu / cpu_fit:.0f}× CPU (1 worker: {cpu_fit:.2f} s vs {ref_cpu:.0f} s extrapolated); "
          "target < 10 s, ≥ 10×")


if __name__ == "__main__":
    main()
