"""Study-simulator throughput: one subject's stage-2 trials (teleop + online RBII-1 + online RBII-2).

The lock-step simulation (`sa_cli.sim.users.simulate_trials`: all 51 trials of the three conditions
in one batch, each online method driving its own rows) against the straightforward reference: the same
user model run one trial at a time (a batch of one, with its own online estimator). Prints simulated
steps per second of both and the speed-up.

Then whole subjects: eight Sip-N-Puff subjects simulated together (`simulate_subjects`, one chunk of
`sa simulate study`) against one at a time (`simulate_subject`), in CPU seconds, with the check that both
give the same trials.
"""

from __future__ import annotations

import time

import numpy as np

from sa_cli.sim.study import (
    OnlineAssistant,
    allocate_subjects,
    draw_traits,
    inference_config,
    load_design,
    simulate_subject,
    simulate_subjects,
    trial_specs,
    user_config,
)
from sa_cli.sim.users import simulate_trials


def main() -> None:
    design = load_design()
    slot = allocate_subjects(design)[13]  # an uninjured Sip-N-Puff subject
    traits = draw_traits(design, slot, np.random.default_rng(1))
    ucfg, icfg = user_config(design), inference_config(design)
    rng_plan = np.random.default_rng(2)
    specs, groups, per_trial = [], [], []
    for assistance in ("none", "rbii1", "rbii2"):
        stage = "teleop" if assistance == "none" else "shared"
        cond = trial_specs(design, traits, stage, assistance, rng_plan, ".mcap")
        rows = np.arange(len(specs), len(specs) + len(cond))
        specs += cond
        per_trial += [(s, assistance) for s in cond]
        if assistance != "none":
            groups.append((rows, OnlineAssistant(cond, assistance, icfg, 2.0)))

    start = time.perf_counter()
    batch = simulate_trials(traits, specs, ucfg, np.random.default_rng(3), assistants=groups)
    t_batch = time.perf_counter() - start
    steps = sum(t.n_steps for t in batch)

    start = time.perf_counter()
    ref_steps = 0
    for i, (spec, assistance) in enumerate(per_trial):
        helper = None if assistance == "none" else OnlineAssistant([spec], assistance, icfg, 2.0)
        ref_steps += simulate_trials(traits, [spec], ucfg, np.random.default_rng(100 + i), helper)[0].n_steps
    t_ref = time.perf_counter() - start

    print(f"lock-step: {len(specs)} trials, {steps} steps in {t_batch:.2f} s = {steps / t_batch:,.0f} steps/s")
    print(f"reference (one trial at a time): {ref_steps} steps in {t_ref:.2f} s = {ref_steps / t_ref:,.0f} steps/s")
    print(f"speed-up: {(steps / t_batch) / (ref_steps / t_ref):.1f}x")
    subjects(design)


def subjects(design: dict, n: int = 8) -> None:
    """`n` subjects of one interface together (one chunk) against one at a time, CPU seconds."""
    slots = [s for s in allocate_subjects(design) if s.interface == "snp"][:n]

    def seeds() -> list[np.random.SeedSequence]:  # fresh each time: spawning advances a SeedSequence
        return np.random.SeedSequence(0).spawn(len(allocate_subjects(design)))

    start = time.process_time()
    together = simulate_subjects(design, slots, [seeds()[s.index] for s in slots], keep_trials=True)
    t_chunk = time.process_time() - start
    fresh = seeds()
    start = time.process_time()
    alone = [simulate_subject(design, s, fresh[s.index], keep_trials=True) for s in slots]
    t_alone = time.process_time() - start
    same = all(a.trials is not None and b.trials is not None and a.beta == b.beta
               and all(x.equals(y, atol=0) for x, y in zip(a.trials, b.trials, strict=True))
               for a, b in zip(together, alone, strict=True))
    print(f"{len(slots)} subjects together: {t_chunk:.1f} s CPU; one at a time: {t_alone:.1f} s CPU; "
          f"{t_alone / t_chunk:.1f}x; identical trials: {same}")


if __name__ == "__main__":
    main()
