"""BMI pipelines: simulate the ch.-7 study, calibrate from a recording, analyse recorded trials."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from sa_cli.algorithms import bmi
from sa_cli.errors import SchemaError
from sa_cli.outputs import check_writable, run_directory, write_json, write_manifest, write_table
from sa_cli.parallel import ExecutorConfig, Progress, map_ordered
from sa_cli.replay import expand_paths, load_many, load_trials, write_trials
from sa_cli.replay.trial import Trial
from sa_cli.report import bmi as bmi_report
from sa_cli.safe_names import safe_component
from sa_cli.sim import bmi as sim_bmi

BMI_RATE_HZ = 50.0


# -- simulation ------------------------------------------------------------------------------------
def _simulate_one(args: tuple[Any, Any, Any, Any]) -> tuple[Trial, list[Trial], list[dict[str, object]]]:
    participant, design, layout, cfg = args
    return sim_bmi.simulate_participant(participant, design, layout, cfg)


def simulate_bmi_study(
    out: str | Path,
    *,
    seed: int = 0,
    participants: int | None = None,
    trials_per_bowl: int | None = None,
    fmt: str = "mcap",
    workers: int = 1,
    force: bool = False,
    cfg: bmi.BmiConfig | None = None,
    on_progress: Progress | None = None,
    switch_timing: str | None = None,
    executor: ExecutorConfig | None = None,
) -> dict[str, Any]:
    """Simulate the BMI study and write one recording per trial plus the ground truth.

    Writes `OUT/logs/<subject>_calibration.mcap` and `OUT/logs/<subject>_pour_NN.mcap`,
    `OUT/subjects.csv` (true traits), `OUT/trials_truth.csv` (where each switch really happened),
    `OUT/design.json` and `OUT/manifest.json`. Deterministic for a seed, whatever `workers`.

    `switch_timing` ("pilot", the default, or "late") selects how the participants time the switch
    (`sa_cli.sim.bmi.SWITCH_TIMINGS`, docs/bmi.md). The participants are simulated by `executor`
    (`sa_cli.parallel.map_ordered`; default `workers` processes here).

    Returns:
        A summary: participants, trials, and the share of trials switched over the target bowl.
    """
    out = Path(out)
    design = sim_bmi.BmiStudyDesign()
    if participants is not None:
        design = sim_bmi.BmiStudyDesign(**{**asdict(design), "n_participants": participants})
    if trials_per_bowl is not None:
        design = sim_bmi.BmiStudyDesign(**{**asdict(design), "trials_per_bowl": trials_per_bowl})
    if switch_timing is not None:
        design = sim_bmi.BmiStudyDesign(**{**asdict(design), "switch_timing": switch_timing})
    design.validate()
    cfg = cfg or bmi.BmiConfig()
    layout = sim_bmi.BmiTaskLayout()
    people = sim_bmi.draw_participants(design, seed)
    check_writable(out, force)  # refuse before simulating; run_directory checks again before publishing
    jobs = [(person, design, layout, cfg) for person in people]
    results = map_ordered(_simulate_one, jobs, executor or ExecutorConfig(kind="process", workers=max(workers, 1)),
                          on_done=on_progress)
    truth_rows: list[dict[str, object]] = []
    suffix = {"mcap": ".mcap", "rosbag1": ".bag", "rosbag2": ""}[fmt]
    with run_directory(out, force) as tmp:  # built beside `out`, renamed into place when complete
        for calibration, trials, truths in results:
            for trial in [calibration, *trials]:
                write_trials(tmp / "logs" / f"{safe_component(trial.trial_id)}{suffix}", [trial], fmt=fmt, force=True)
            truth_rows.extend(truths)
        write_table(pd.DataFrame(sim_bmi.participant_rows(people)), tmp / "subjects.csv", force=True)
        truth = pd.DataFrame(truth_rows)
        write_table(truth, tmp / "trials_truth.csv", force=True)
        write_json(tmp / "design.json", {"design": asdict(design), "layout": asdict(layout)}, force=True)
        write_manifest(tmp, [], {"design": asdict(design), "layout": asdict(layout), "bmi": asdict(cfg)}, seed)
    return {
        "participants": len(people),
        "trials": int(len(truth)),
        "switched_over_target": float(truth["switched_over_target"].mean()) if len(truth) else float("nan"),
        "out": str(out),
    }


# -- calibration -----------------------------------------------------------------------------------
def _is_calibration(trial: Trial) -> bool:
    return trial.info.task == "calibration" and trial.body is not None


def calibration_from_trials(trials: Sequence[Trial], cfg: bmi.BmiConfig, source: str = "") -> bmi.BmiCalibration:
    """The BMI map fitted from the calibration trial among `trials`.

    Raises:
        SchemaError: no trial with task `calibration` and `/sa/bmi/body` data.
    """
    for trial in trials:
        if _is_calibration(trial):
            assert trial.body is not None
            return bmi.calibrate(trial.body, _rate(trial), cfg)
    raise SchemaError("no calibration trial (task 'calibration' with /sa/bmi/body) in the recording", source or None)


def _rate(trial: Trial) -> float:
    return float(1.0 / np.median(np.diff(trial.t))) if trial.n_steps > 1 else BMI_RATE_HZ


def calibrate_log(path: str | Path, cfg: bmi.BmiConfig | None = None, rate: float = BMI_RATE_HZ) -> bmi.BmiCalibration:
    """Fit the BMI map from a calibration recording.

    Raises:
        LogFormatError / SchemaError: unreadable recording or no calibration data.
    """
    return calibration_from_trials(load_trials(path, rate=rate), cfg or bmi.BmiConfig(), str(path))


# -- analysis --------------------------------------------------------------------------------------
def _event_time(trial: Trial, kind: str) -> float | None:
    for event in trial.events:
        if event.kind == kind:
            return event.t
    return None


def analyze_trial(trial: Trial, cal: bmi.BmiCalibration | None, cfg: bmi.BmiConfig) -> dict[str, Any]:
    """One trial's row: completion time, the switch (recomputed from the body signal when a calibration is
    given, else the recorded `segment:pour` event), where the cup was poured, success, jerk index."""
    rate = _rate(trial)
    target = int(trial.true_goal[0]) if trial.n_steps else -1
    carry_t = _event_time(trial, "segment:carry")
    end_t = _event_time(trial, "end")
    start_t = _event_time(trial, "start") or 0.0
    carry_k = int(np.searchsorted(trial.t, carry_t - 1e-9)) if carry_t is not None else trial.n_steps
    switch_k, switch_source = -1, "none"
    if cal is not None and trial.body is not None:
        signals = bmi.control_signals(trial.body, cal)
        events = bmi.detect_switches(signals[:, 1], cal.switch_threshold, rate, cfg.refractory_s)
        switch_k = bmi.first_switch_in(events, carry_k, trial.n_steps)
        switch_source = "body"
    else:
        pour_t = _event_time(trial, "segment:pour")
        if pour_t is not None:
            switch_k = min(int(np.searchsorted(trial.t, pour_t - 1e-9)), trial.n_steps - 1)
            switch_source = "event"
    pour_position = trial.x[switch_k] if switch_k >= 0 else None
    success, distance, nearest = bmi.pour_outcome(pour_position, trial.goals[:, :3], target, cfg)
    jerk = bmi.jerk_index(trial.x, rate, cfg)
    return {
        "trial_id": trial.trial_id,
        "source": trial.source,
        "subject": trial.info.subject,
        "group": trial.info.group,
        "trial": trial.info.trial,
        "target_bowl": trial.goal_names[target] if target >= 0 else "",
        "completion_time_s": (end_t if end_t is not None else trial.duration) - start_t,
        "switch_time_s": float(trial.t[switch_k]) if switch_k >= 0 else float("nan"),
        "switch_source": switch_source,
        "pour_x": float(pour_position[0]) if pour_position is not None else float("nan"),
        "pour_y": float(pour_position[1]) if pour_position is not None else float("nan"),
        "pour_z": float(pour_position[2]) if pour_position is not None else float("nan"),
        "distance_to_target_m": distance,
        "nearest_bowl": trial.goal_names[nearest] if nearest >= 0 else "",
        "success": bool(success),
        "jerk_index": jerk,
    }


def participant_table(trials: pd.DataFrame) -> pd.DataFrame:
    """Per participant: trials, success rate, mean ± sd of completion time and jerk index."""
    grouped = trials.groupby(["subject", "group"], sort=True)
    return grouped.agg(
        n_trials=("trial_id", "size"),
        success_rate=("success", "mean"),
        completion_time_mean_s=("completion_time_s", "mean"),
        completion_time_sd_s=("completion_time_s", "std"),
        jerk_mean=("jerk_index", "mean"),
        jerk_sd=("jerk_index", "std"),
    ).reset_index()


def group_comparison(participants: pd.DataFrame) -> pd.DataFrame:
    """Welch t-tests between groups on the participant means (when two groups have ≥ 2 participants).

    A variable that is constant within both groups (e.g. every participant succeeded on every trial) has
    no t statistic: t and p are NaN and ``test`` says "no variance" instead of running the test.
    """
    rows = []
    groups = sorted(participants["group"].unique())
    if len(groups) == 2:
        a = participants[participants["group"] == groups[0]]
        b = participants[participants["group"] == groups[1]]
        for dv in ("jerk_mean", "completion_time_mean_s", "success_rate"):
            t, p, test = float("nan"), float("nan"), "Welch t-test"
            if len(a) >= 2 and len(b) >= 2:
                if np.ptp(a[dv]) == 0 and np.ptp(b[dv]) == 0:
                    test = "no variance"
                else:
                    res = stats.ttest_ind(a[dv], b[dv], equal_var=False)
                    t, p = float(res.statistic), float(res.pvalue)
            rows.append({
                "dv": dv, "a": groups[0], "b": groups[1], "mean_a": float(a[dv].mean()),
                "mean_b": float(b[dv].mean()), "t": t, "p": p, "test": test,
            })
    return pd.DataFrame(rows, columns=["dv", "a", "b", "mean_a", "mean_b", "t", "p", "test"])


def analyze_bmi(
    paths: Sequence[str | Path],
    out: str | Path,
    *,
    cfg: bmi.BmiConfig | None = None,
    rate: float = BMI_RATE_HZ,
    force: bool = False,
    figures: bool = True,
    on_progress: Progress | None = None,
) -> dict[str, Any]:
    """Analyse BMI recordings: per-trial table, per-participant means, group comparison, figures 7.7/7.8.

    Each participant's switch events are recomputed from its `/sa/bmi/body` signal through the
    calibration fitted on its calibration recording (when one is among the inputs).

    Returns:
        A summary dict (also written as `OUT/summary.json`), with `failures` listing unreadable files.
    """
    cfg = cfg or bmi.BmiConfig()
    out = Path(out)
    check_writable(out, force)  # refuse before loading; run_directory checks again before publishing
    files = expand_paths(list(paths))
    trials, failures = load_many(files, rate=rate)
    if on_progress:
        on_progress(len(files))
    calibrations: dict[str, bmi.BmiCalibration] = {}
    for trial in trials:
        if _is_calibration(trial) and trial.info.subject not in calibrations:
            assert trial.body is not None
            calibrations[trial.info.subject] = bmi.calibrate(trial.body, _rate(trial), cfg)
    rows = []
    for trial in trials:
        if _is_calibration(trial) or trial.info.interface != "bmi":
            continue
        try:
            rows.append(analyze_trial(trial, calibrations.get(trial.info.subject), cfg))
        except SchemaError as exc:
            failures.append((trial.source, exc.message))
    if not rows:
        if failures and not trials:  # nothing could be read: say why (e.g. "no such file or directory")
            path, message = failures[0]
            more = f" (and {len(failures) - 1} more failure(s))" if len(failures) > 1 else ""
            raise SchemaError(f"{message}{more}", path)
        raise SchemaError("no BMI task trials (interface 'bmi') among the inputs", str(paths[0]) if paths else None)
    table = pd.DataFrame(rows).sort_values(["subject", "trial"]).reset_index(drop=True)
    people = participant_table(table)
    groups = group_comparison(people)
    with run_directory(out, force) as tmp:  # built beside `out`, renamed into place when complete
        write_table(table, tmp / "bmi_trials.csv", force=True)
        write_table(people, tmp / "bmi_participants.csv", force=True)
        write_table(groups, tmp / "bmi_groups.csv", force=True)
        figure_paths: list[str] = []
        if figures:
            bowls = _bowl_positions(trials)
            written = bmi_report.write_bmi_figures(table, people, bowls, tmp / "figures", True)
            figure_paths = [str(out / Path(p).relative_to(tmp)) for p in written]
        summary = {
            "trials": int(len(table)),
            "participants": int(len(people)),
            "success_rate": float(table["success"].mean()),
            "completion_time_mean_s": float(table["completion_time_s"].mean()),
            "jerk_mean": float(table["jerk_index"].mean()),
            "calibrated_participants": sorted(calibrations),
            "figures": figure_paths,
            "failures": [{"path": p, "error": m} for p, m in failures],
        }
        write_json(tmp / "summary.json", summary, force=True)
        write_manifest(tmp, files, asdict(cfg), None, {"rate_hz": rate})
    return summary


def _bowl_positions(trials: Sequence[Trial]) -> dict[str, list[float]]:
    for trial in trials:
        if trial.info.interface == "bmi" and trial.n_goals:
            return {name: trial.goals[i, :3].tolist() for i, name in enumerate(trial.goal_names)}
    return {}


def calibration_json(cal: bmi.BmiCalibration) -> str:
    """The calibration as JSON text."""
    return json.dumps(cal.to_dict(), indent=2)
