"""`sa demo [OUT]`: simulate the built-in study, fit β, replay every method, summarize, test, report.

One call runs the whole chain on real recordings written to disk, as a lab would. The recordings are
read once (in ``workers`` processes) and the same library functions as the commands run on them:

1. ``sa simulate study OUT/study`` (`sa_cli.sim.study.simulate_study`, seeded);
2. read ``OUT/study/logs`` (`sa_cli.replay.load_many`, the reader of every command);
3. ``sa fit-beta OUT/study/logs --compare --out OUT/betas.csv`` (`fit_beta.fit_beta_trials`);
4. ``sa infer replay OUT/study/logs --betas OUT/betas.csv --out OUT/run`` (`replay.replay_trials`, same
   run-directory tables);
5. the §6.5.1 human-inference table from the recordings' `/sa/human_prediction` messages;
6. ``sa stats summarize OUT/run`` (`sa_cli.pipelines.summarize.summarize_run`);
7. ``sa report OUT/run --out OUT`` (`sa_cli.report.html.build_report`) → ``OUT/report.html``.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from sa_cli.algorithms.inference import InferenceConfig
from sa_cli.outputs import build_manifest, check_writable, write_json, write_manifest, write_table
from sa_cli.parallel import ExecutorConfig
from sa_cli.pipelines.findings import claim_summary
from sa_cli.pipelines.fit_beta import compare_test_record, fit_beta_trials, output_paths
from sa_cli.pipelines.replay import betas_for, read_betas, write_run
from sa_cli.pipelines.summarize import summarize_run
from sa_cli.replay import expand_paths, load_many
from sa_cli.report.html import build_report
from sa_cli.sim.study import allocate_subjects, default_workers, load_design, simulate_study

#: A progress reporter: ``stage(description, total)`` is a context manager yielding ``advance(n=1)``.
StageFn = Callable[[str, int], contextlib.AbstractContextManager[Callable[..., Any]]]


@contextlib.contextmanager
def _quiet_stage(_description: str, _total: int) -> Iterator[Callable[..., Any]]:
    yield lambda *_a, **_k: None


@dataclass
class DemoResult:
    """What `run_demo` produced."""

    out: Path
    report: Path
    findings: pd.DataFrame
    summary_lines: list[str]
    timings: dict[str, float] = field(default_factory=dict)
    n_subjects: int = 0
    n_trials: int = 0
    failures: list[str] = field(default_factory=list)


def run_demo(
    out: str | Path = "sa-demo",
    *,
    seed: int = 0,
    workers: int | None = None,
    executor: ExecutorConfig | None = None,
    design: str | Path | Mapping[str, Any] | None = None,
    n_subjects: int | None = None,
    force: bool = False,
    stage: StageFn | None = None,
) -> DemoResult:
    """Run the whole analysis of a simulated study into `out`.

    Args:
        out: output directory (``study/``, ``betas*.csv``, ``run/``, ``figures/``, ``report.html``).
        seed: study seed (same seed → same study, same statistics).
        workers: processes for simulation and the β fit (default: usable CPUs).
        executor: run simulation, reading and the β fit there instead (`sa_cli.parallel`, e.g. dask);
            the report's figures still use `workers` processes on this machine.
        design: study design file, built-in name or loaded design (default the chapter-6 design).
        n_subjects: scale the design to this many subjects.
        force: overwrite an existing demo directory's outputs.
        stage: progress reporter (see :data:`StageFn`).

    Returns:
        The report path, the findings and a five-line summary.

    Raises:
        OutputExistsError: outputs exist and not ``force``.
        SaError: any stage failed on its inputs.
    """
    out = Path(out)
    stage = stage or _quiet_stage
    cfg = InferenceConfig()
    check_writable(out / "report.html", force)
    n_workers = workers or default_workers()
    timings: dict[str, float] = {}
    t_all = time.perf_counter()

    eff = dict(design) if isinstance(design, Mapping) else load_design(design)
    n_slots = len(allocate_subjects(eff, n_subjects))
    t0 = time.perf_counter()
    with stage(f"Simulating {n_slots} subjects", n_slots) as advance:
        study = simulate_study(out / "study", design=eff, n_subjects=n_subjects, seed=seed, workers=n_workers,
                               executor=executor, force=force, on_progress=advance)
    timings["simulate"] = time.perf_counter() - t0
    logs = out / "study" / "logs"

    t0 = time.perf_counter()
    files = expand_paths([logs])
    with stage(f"Reading {len(files)} recordings", len(files)) as advance:
        # The demo reads each recording once and keeps the trials in memory, so the decode cache (which
        # pays off from the second read of a recording) would only add its write cost here.
        warned: list[str] = []
        trials, read_failures = load_many(files, rate=cfg.rate, workers=n_workers, executor=executor,
                                          use_cache=False, on_progress=advance, on_warning=warned.append)
        warn_count = len(warned)
    timings["read"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    with stage("Fitting β per subject", 1) as advance:
        fit = fit_beta_trials(trials, cfg, compare=True, workers=n_workers, executor=executor)
        targets = output_paths(out / "betas.csv", compare=True)
        write_table(fit.betas, targets["betas"], force=force)
        write_table(fit.curves, targets["curves"], force=force)
        if fit.compare is not None:
            write_table(fit.compare, targets["compare"], force=force)
        write_json(targets["manifest"], build_manifest([logs], {"inference": cfg}, seed, extra={
            "subjects": list(fit.fits), "skipped": [list(x) for x in fit.skipped],
            "test": compare_test_record(fit.compare)}), force=True)
        advance()
    timings["fit_beta"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    run = out / "run"
    usable = [tr for tr in trials if tr.n_steps > 0 and tr.n_goals > 0]
    with stage("Replaying 4 methods", len(cfg.methods)) as advance:
        check_writable(run / "trials.parquet", force)
        betas, beta_warnings = betas_for(usable, read_betas(targets["betas"]), cfg.rbii.beta)
        write_run(run, usable, cfg, None, betas, [logs, targets["betas"]], advance, seed, force=force, extra={
            "failures": [{"path": p, "error": m} for p, m in read_failures], "warnings": beta_warnings})
    timings["replay"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    with stage("Statistics", 1) as advance:
        del trials, usable
        summary = summarize_run(run, likert=out / "study" / "likert.csv", betas=targets["betas"],
                                betas_compare=targets.get("compare"), force=True)
        advance()
    timings["summarize"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    with stage("Figures and report.html", 1) as advance:
        rep_res = build_report(run, out, force=True, workers=n_workers)
        advance()
    timings["report"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_all

    failures = [f"{p}: {m}" for p, m in read_failures] + [f"β {a}: {b}" for a, b in fit.skipped] + summary.failures
    if warn_count:
        failures.append(f"{warn_count} reader warning(s) (e.g. duplicate timestamps) while reading the recordings")
    write_manifest(out, [], {"design": eff, "n_subjects": n_subjects, "workers": n_workers},
                   seed, extra={"timings_s": timings, "report": str(rep_res.html), "failures": failures})
    lines = summary_lines(summary.findings, study.n_subjects, study.n_trials, timings["total"])
    return DemoResult(out, rep_res.html, summary.findings, lines, timings, study.n_subjects, study.n_trials,
                      failures)


def _status_word(summary: pd.DataFrame, fid: str) -> str:
    row = summary[summary["id"] == fid]
    if row.empty:
        return f"{fid} n/a"
    r = row.iloc[0]
    return f"{fid} {r['status']}"


def summary_lines(findings: pd.DataFrame, n_subjects: int, n_trials: int, seconds: float) -> list[str]:
    """The five-line summary the demo ends with (per claim: reproduced in how many of its scenarios).

    Args:
        findings: ``stats/findings.csv`` (one row per claim × scenario).
        n_subjects: subjects simulated.
        n_trials: trials simulated.
        seconds: wall time.

    Returns:
        Five strings.
    """
    cs = claim_summary(findings)
    n_rep = int((cs["status"] == "reproduced").sum())
    n_tested = int((cs["status"] != "not tested").sum())
    w = lambda *ids: ", ".join(_status_word(cs, i) for i in ids)  # noqa: E731
    return [
        f"Study: {n_subjects} simulated subjects, {n_trials} trials, analysed in {seconds:.0f} s; "
        f"{n_rep}/{n_tested} tested dissertation claims reproduced in every scenario (stats/findings.csv).",
        f"Inference (stage-one teleop): vs Amnesic — {w('F1')}; best method — {w('F2', 'F3', 'F4', 'F5')}.",
        f"RBII-2 vs RBII-1 — {w('F6')}; RBII-2 vs Memory-based log-loss on change — {w('F7')}; "
        f"change vs no change — {w('F8')}.",
        f"Personalization: own β* < ¬β* — {w('F9')}; joystick β* > Sip-N-Puff — {w('F10')}.",
        f"Assistance: {w('F11', 'F12', 'F13', 'F14', 'F15')}; subjective {w('F16')}; observers {w('F17')}.",
    ]
