"""The simulated BMI study end to end: simulate → record → calibrate → analyse (ch. 7)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import linalg

from sa_cli.algorithms import bmi
from sa_cli.cli import main
from sa_cli.pipelines.bmi import analyze_bmi, calibrate_log, simulate_bmi_study
from sa_cli.replay import load_trials, write_trials
from sa_cli.sim import bmi as sim_bmi


@pytest.fixture(scope="module")
def on_time_and_late(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, pd.DataFrame]:
    """Two participants: one who reacts in time, one who reacts 1.5 s late (overshoots every bowl)."""
    out = tmp_path_factory.mktemp("bmi")
    design = sim_bmi.BmiStudyDesign(n_participants=2, trials_per_bowl=1)
    prompt, slow = sim_bmi.draw_participants(design, seed=7)
    prompt = replace(prompt, reaction_s=0.3, anticipation_s=0.3, timing_sd_s=0.05)
    slow = replace(slow, reaction_s=1.8, anticipation_s=0.3, timing_sd_s=0.05)
    rows = []
    for person in (prompt, slow):
        calibration, trials, truths = sim_bmi.simulate_participant(
            person, design, sim_bmi.BmiTaskLayout(), bmi.BmiConfig()
        )
        for trial in [calibration, *trials]:
            write_trials(out / "logs" / f"{trial.trial_id}.mcap", [trial])
        rows.extend(truths)
    return out, pd.DataFrame(rows)


def test_switch_over_right_bowl_is_success_and_late_switch_fails(
    on_time_and_late: tuple[Path, pd.DataFrame], tmp_path: Path
) -> None:
    study, truth = on_time_and_late
    summary = analyze_bmi([study / "logs"], tmp_path / "analysis", figures=False)
    table = pd.read_csv(tmp_path / "analysis" / "bmi_trials.csv").merge(
        truth[["trial_id", "switched_over_target", "late"]], on="trial_id"
    )
    assert summary["calibrated_participants"] == sorted(truth["subject"].unique())
    assert (table["switch_source"] == "body").all()  # S recomputed from the recorded body signal
    # the analysis, from the recording alone, agrees with where the simulated user really switched
    assert (table["success"] == table["switched_over_target"]).all()
    prompt = table[table["subject"] == "B01"]
    slow = table[table["subject"] == "B02"]
    assert prompt["success"].all()
    assert (~slow["success"]).all() and slow["late"].all()
    # late switches overshoot: the pour lies beyond (larger y than) the target bowl
    bowls = dict(zip(sim_bmi.BOWL_NAMES, sim_bmi.BmiTaskLayout().bowls_y, strict=True))
    assert (slow["pour_y"] > slow["target_bowl"].map(bowls) + 0.05).all()
    assert np.isfinite(table["jerk_index"]).all() and (table["jerk_index"] > 0).all()


def test_calibration_from_recording_matches_the_simulated_subspace(
    on_time_and_late: tuple[Path, pd.DataFrame],
) -> None:
    study, _ = on_time_and_late
    person = sim_bmi.draw_participants(sim_bmi.BmiStudyDesign(n_participants=2), seed=7)[0]
    cal = calibrate_log(study / "logs" / "B01_calibration.mcap")
    angles = np.degrees(linalg.subspace_angles(cal.components.T, person.basis()))
    assert angles.max() < 5.0
    body = load_trials(study / "logs" / "B01_calibration.mcap", rate=50.0)[0].body
    assert body is not None and body.shape == (1000, 8)
    c2 = bmi.control_signals(body, cal)[:, 1]
    assert cal.switch_threshold == pytest.approx(2 * c2.std(ddof=1), rel=1e-9)


def test_cli_simulate_calibrate_analyze(tmp_path: Path) -> None:
    study = tmp_path / "study"
    with pytest.raises(SystemExit) as exit_info:
        main(["-q", "simulate", "bmi", str(study), "--participants", "1", "--trials-per-bowl", "1", "--seed", "3"])
    assert exit_info.value.code == 0
    assert len(list((study / "logs").glob("*.mcap"))) == 4
    truth = pd.read_csv(study / "trials_truth.csv")
    assert len(truth) == 3 and set(truth["target_bowl"]) == set(sim_bmi.BOWL_NAMES)
    with pytest.raises(SystemExit) as exit_info:
        main(["-q", "bmi", "calibrate", str(study / "logs" / "B01_calibration.mcap"), "--out", str(tmp_path / "m.json")])  # noqa: E501
    assert exit_info.value.code == 0
    mapping = json.loads((tmp_path / "m.json").read_text())
    assert len(mapping["components"]) == 2 and len(mapping["components"][0]) == 8
    with pytest.raises(SystemExit) as exit_info:  # never overwrite without --force
        main(["-q", "bmi", "calibrate", str(study / "logs" / "B01_calibration.mcap"), "--out", str(tmp_path / "m.json")])  # noqa: E501
    assert exit_info.value.code == 2
    out = tmp_path / "analysis"
    with pytest.raises(SystemExit) as exit_info:
        main(["-q", "bmi", "analyze", str(study / "logs"), "--out", str(out)])
    assert exit_info.value.code == 0
    for name in ("bmi_trials.csv", "bmi_participants.csv", "bmi_groups.csv", "summary.json", "manifest.json"):
        assert (out / name).is_file()
    for stem in ("fig7_7_end_positions", "fig7_8_jerk_index"):
        assert (out / "figures" / f"{stem}.png").stat().st_size > 1000
        assert (out / "figures" / f"{stem}.svg").is_file()
    people = pd.read_csv(out / "bmi_participants.csv")
    assert people.loc[0, "n_trials"] == 3
    # `sa report RUN` embeds this analysis when it sits in RUN/bmi
    from sa_cli.report.html import _bmi_section

    section = _bmi_section(out)
    assert section.count("data:image/png;base64,") == 2 and "Per participant" in section and "B01" in section
    assert _bmi_section(tmp_path / "no-such-dir") == ""


def test_calibrate_without_calibration_data_is_a_clear_error(on_time_and_late: tuple[Path, pd.DataFrame]) -> None:
    study, _ = on_time_and_late
    with pytest.raises(SystemExit) as exit_info:
        main(["bmi", "calibrate", str(study / "logs" / "B01_pour_01.mcap"), "--out", "/tmp/never-written.json"])
    assert exit_info.value.code == 2
    assert not Path("/tmp/never-written.json").exists()


def test_figures_have_expected_content(on_time_and_late: tuple[Path, pd.DataFrame]) -> None:
    from sa_cli.report import bmi as bmi_report

    study, truth = on_time_and_late
    table = truth.assign(
        success=truth["switched_over_target"], pour_x=0.4, pour_y=truth["switch_offset_m"], group="uninjured"
    )
    bowls = {n: [0.4, y, 0.25] for n, y in zip(sim_bmi.BOWL_NAMES, sim_bmi.BmiTaskLayout().bowls_y, strict=True)}
    fig = bmi_report.end_positions_figure(table, bowls)
    ax = fig.axes[0]
    assert ax.get_xlabel().startswith("y (cm") and ax.get_ylabel().startswith("x (cm")
    assert len(ax.patches) == 3  # one circle per bowl
    people = pd.DataFrame({"subject": ["B01", "B02"], "group": ["uninjured", "end_user"],
                           "jerk_mean": [1.0, 2.0], "jerk_sd": [0.1, 0.2]})
    jerk = bmi_report.jerk_figure(people).axes[0]
    assert len(jerk.patches) == 2 and "jerk" in jerk.get_ylabel()


@pytest.mark.slow  # two small simulated studies: ~8 s on an idle 2-core machine
def test_simulation_is_the_same_in_worker_processes(tmp_path: Path) -> None:
    """The participants go through `parallel.map_ordered`: two worker processes write the same bytes as one."""
    for workers in (1, 2):
        simulate_bmi_study(tmp_path / f"w{workers}", seed=5, participants=2, trials_per_bowl=1, workers=workers)
    one = sorted(p.relative_to(tmp_path / "w1") for p in (tmp_path / "w1").rglob("*") if p.is_file())
    two = sorted(p.relative_to(tmp_path / "w2") for p in (tmp_path / "w2").rglob("*") if p.is_file())
    assert one == two and len([p for p in one if p.suffix == ".mcap"]) == 8
    for rel in one:
        if rel.name != "manifest.json":  # the manifest records the command line and time
            assert (tmp_path / "w1" / rel).read_bytes() == (tmp_path / "w2" / rel).read_bytes(), rel
