"""Hostile runs on run directories: two runs on one --out cannot mix their files, an interrupted
run leaves no partial folder, --force replaces a run whole; paired single-file outputs appear together."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from sa_cli.cli import main
from sa_cli.errors import OutputExistsError
from sa_cli.pipelines import bmi as bmi_pipeline
from sa_cli.pipelines import perceive as perceive_pipeline


def _siblings(out: Path) -> list[str]:
    """Hidden temporary siblings of `out` (a run being built, or a leftover)."""
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


def _other_run_finishes(out: Path, real: Callable[..., Any]) -> Callable[..., Any]:
    """Wrap a writer so that, at its first call, another run finishes `out` (a folder with its own manifest)."""
    state = {"done": False}

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if not state["done"]:
            state["done"] = True
            out.mkdir()
            (out / "other.csv").write_text("theirs\n")
            (out / "manifest.json").write_text('{"other": true}\n')
        return real(*args, **kwargs)

    return wrapper


def _interrupt(*args: Any, **kwargs: Any) -> Any:
    raise KeyboardInterrupt


def _interrupted_then_raced(monkeypatch: pytest.MonkeyPatch, pipeline: Any, run: Callable[[], Any],
                            out: Path) -> None:
    """`run` (writing `out` through `pipeline.write_json`), interrupted, leaves nothing; while another run
    finishes `out` meanwhile, it is refused and leaves the other run's files. `write_json` is real again after."""
    real = pipeline.write_json
    monkeypatch.setattr(pipeline, "write_json", _interrupt)
    with pytest.raises(KeyboardInterrupt):
        run()
    assert not out.exists() and _siblings(out) == []
    monkeypatch.setattr(pipeline, "write_json", _other_run_finishes(out, real))
    with pytest.raises(OutputExistsError, match="appeared while"):
        run()
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "other.csv"]
    monkeypatch.setattr(pipeline, "write_json", real)


@pytest.fixture(scope="module")
def bmi_study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One simulated BMI participant (calibration + 3 pours), written through `sa simulate bmi`'s pipeline."""
    out = tmp_path_factory.mktemp("bmi") / "study"
    bmi_pipeline.simulate_bmi_study(out, participants=1, trials_per_bowl=1, seed=3)
    return out


# ------------------------------------------------------------------------------------------- sa simulate bmi

def test_simulate_bmi_is_a_run_directory(bmi_study: Path) -> None:
    names = sorted(p.name for p in bmi_study.iterdir())
    assert names == ["design.json", "logs", "manifest.json", "subjects.csv", "trials_truth.csv"]
    assert sorted(p.name for p in (bmi_study / "logs").iterdir()) == [
        "B01_calibration.mcap", "B01_pour_01.mcap", "B01_pour_02.mcap", "B01_pour_03.mcap",
    ]
    assert _siblings(bmi_study) == []
    with pytest.raises(OutputExistsError):
        bmi_pipeline.simulate_bmi_study(bmi_study, participants=1, trials_per_bowl=1, seed=3)


def test_simulate_bmi_concurrent_run_refused_and_interrupt_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "study"
    monkeypatch.setattr(bmi_pipeline, "write_json", _other_run_finishes(out, bmi_pipeline.write_json))
    with pytest.raises(OutputExistsError, match="appeared while"):
        bmi_pipeline.simulate_bmi_study(out, participants=1, trials_per_bowl=1, seed=3)
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "other.csv"]  # theirs, untouched
    assert _siblings(out) == []

    monkeypatch.setattr(bmi_pipeline, "write_json", _interrupt)
    fresh = tmp_path / "fresh"
    with pytest.raises(KeyboardInterrupt):
        bmi_pipeline.simulate_bmi_study(fresh, participants=1, trials_per_bowl=1, seed=3)
    assert not fresh.exists() and _siblings(fresh) == []


# ------------------------------------------------------------------------------------------- sa bmi analyze

def test_bmi_analyze_two_runs_cannot_mix(bmi_study: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "analysis"
    real = bmi_pipeline.write_json
    monkeypatch.setattr(bmi_pipeline, "write_json", _other_run_finishes(out, real))
    with pytest.raises(OutputExistsError, match="appeared while"):
        bmi_pipeline.analyze_bmi([bmi_study / "logs"], out, figures=False)
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "other.csv"]
    assert _siblings(out) == []
    monkeypatch.setattr(bmi_pipeline, "write_json", real)
    with pytest.raises(OutputExistsError):  # the finished run is there now: refused without --force
        bmi_pipeline.analyze_bmi([bmi_study / "logs"], out, figures=False)
    summary = bmi_pipeline.analyze_bmi([bmi_study / "logs"], out, figures=False, force=True)
    # --force replaced the other run whole: none of its files survive beside ours
    assert sorted(p.name for p in out.iterdir()) == [
        "bmi_groups.csv", "bmi_participants.csv", "bmi_trials.csv", "manifest.json", "summary.json",
    ]
    assert json.loads((out / "summary.json").read_text())["trials"] == summary["trials"] == 3
    assert json.loads((out / "manifest.json").read_text())["config"]["switch_sigmas"] == 2.0  # ours, not theirs


def test_bmi_analyze_interrupted_leaves_no_folder(
    bmi_study: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "analysis"
    monkeypatch.setattr(bmi_pipeline, "write_json", _interrupt)
    with pytest.raises(KeyboardInterrupt):
        bmi_pipeline.analyze_bmi([bmi_study / "logs"], out, figures=False)
    assert not out.exists() and _siblings(out) == []


@pytest.mark.parametrize("rate", ["inf", "nan", "-1"])
def test_bmi_analyze_non_finite_rate_is_one_line(
    rate: str, bmi_study: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["bmi", "analyze", str(bmi_study / "logs"), "--out", str(tmp_path / "a"), "--rate", rate])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --rate must be a finite number"), err
    assert not (tmp_path / "a").exists()


# --------------------------------------------------------------------------------------- sa perceive scenes

def test_perceive_scenes_two_runs_cannot_mix(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "gt"
    real = perceive_pipeline.write_json
    monkeypatch.setattr(perceive_pipeline, "write_json", _other_run_finishes(out, real))
    with pytest.raises(OutputExistsError, match="appeared while"):
        perceive_pipeline.generate_scenes(out, "docking", 1, 3, views=(0,))
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "other.csv"]
    assert _siblings(out) == []
    monkeypatch.setattr(perceive_pipeline, "write_json", real)
    with pytest.raises(OutputExistsError):
        perceive_pipeline.generate_scenes(out, "docking", 1, 3, views=(0,))
    res = perceive_pipeline.generate_scenes(out, "docking", 1, 3, views=(0,), force=True)
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "scene_0000_v+00.json", "scene_0000_v+00.npz"]
    assert res.clouds == [out / "scene_0000_v+00.npz"] and res.clouds[0].is_file()
    assert json.loads((out / "manifest.json").read_text())["clouds"] == ["scene_0000_v+00.npz"]


def test_perceive_scenes_interrupted_leaves_no_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "gt"
    out.mkdir()  # an empty folder is accepted (it holds no output) ...
    monkeypatch.setattr(perceive_pipeline, "write_json", _interrupt)
    with pytest.raises(KeyboardInterrupt):
        perceive_pipeline.generate_scenes(out, "docking", 1, 3, views=(0,))
    assert not out.exists() and _siblings(out) == []  # ... and an interrupted run leaves nothing


# ------------------------------------------------------------------------------------ sa log export (a pair)

@pytest.fixture
def one_log(tmp_path: Path) -> Path:
    from sa_cli.replay import write_trials
    from sa_cli.replay.examples import example_trial

    path = tmp_path / "logs" / "a.mcap"
    write_trials(path, [example_trial(30, seed=1, trial_id="A")])
    return path


def _export(args: list[str]) -> int:
    with pytest.raises(SystemExit) as exc:
        main(["-q", "log", "export", *args])
    return int(exc.value.code or 0)


def test_log_export_pair_appears_together_or_not_at_all(
    one_log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import pandas as pd

    from sa_cli.replay import logtools

    out = tmp_path / "x.parquet"
    goals = tmp_path / "x.goals.parquet"
    real = logtools.goals_table

    def fail(*args: Any, **kwargs: Any) -> Any:
        raise KeyboardInterrupt

    monkeypatch.setattr(logtools, "goals_table", fail)  # the steps table is written, then the goals table fails
    with pytest.raises(KeyboardInterrupt):
        logtools.export([one_log], out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["logs"]  # neither file, no temporary left
    monkeypatch.setattr(logtools, "goals_table", real)

    # another run finishes the goals table while this one writes: refused, and the steps table taken back
    def other_run(*args: Any, **kwargs: Any) -> Any:
        goals.write_text("theirs")
        return real(*args, **kwargs)

    monkeypatch.setattr(logtools, "goals_table", other_run)
    with pytest.raises(OutputExistsError, match="appeared while"):
        logtools.export([one_log], out)
    assert not out.exists() and goals.read_text() == "theirs"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["logs", "x.goals.parquet"]
    monkeypatch.setattr(logtools, "goals_table", real)

    assert _export([str(one_log), "--out", str(out)]) == 2  # x.goals.parquet exists: refused
    assert not out.exists()
    assert _export([str(one_log), "--out", str(out), "--force"]) == 0
    steps, goal_rows = pd.read_parquet(out), pd.read_parquet(goals)
    assert set(steps["trial_id"]) == set(goal_rows["trial_id"]) == {"A"}
    assert len(goal_rows) == logtools.load_trials(one_log)[0].n_goals


def test_log_export_force_removes_leftover_temporaries(one_log: Path, tmp_path: Path) -> None:
    from sa_cli.outputs import stale_temp_files

    out = tmp_path / "x.csv"
    # what a killed export leaves: mkstemp names beside each output (8 random characters, the suffix kept)
    leftovers = [tmp_path / ".x.csv.ab_12cd3.csv", tmp_path / ".x.goals.csv.Zz09__aa.csv"]
    for p in leftovers:
        p.write_text("half")
    unrelated = [tmp_path / ".x.csv.notes", tmp_path / ".y.csv.ab_12cd3.csv", tmp_path / ".x.csv.ab_12cd3.parquet"]
    for p in unrelated:
        p.write_text("keep")
    assert stale_temp_files(out) == [leftovers[0]]
    assert _export([str(one_log), "--out", str(out)]) == 0  # without --force: left alone
    assert all(p.exists() for p in leftovers)
    assert _export([str(one_log), "--out", str(out), "--force"]) == 0
    assert not any(p.exists() for p in leftovers) and all(p.exists() for p in unrelated)
    assert out.is_file() and (tmp_path / "x.goals.csv").is_file()


# ------------------------------------------------------------------------- warnings and errors: one line each

@pytest.fixture(scope="module")
def beta_logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    import dataclasses

    from sa_cli.algorithms.inference import InferenceConfig
    from sa_cli.pipelines.fit_beta_synth import rational_subjects
    from sa_cli.replay import write_trials

    cfg = InferenceConfig(rbii=dataclasses.replace(InferenceConfig().rbii, theta_window_s=0.1))
    root = tmp_path_factory.mktemp("fitbeta") / "logs"
    for tr in rational_subjects([0.6, 2.0], seed=12, n_training=2, n_heldout=0, n_steps=60, cfg=cfg):
        write_trials(root / f"{tr.trial_id}.mcap", [tr])
    return root


@pytest.mark.parametrize("workers", ["1", "2"])
def test_fit_beta_warnings_are_one_line_each(
    workers: str, beta_logs: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import warnings

    from sa_cli.pipelines import fit_beta as fit_pipeline
    from sa_cli.replay import load as load_module

    real_fit, real_load = fit_pipeline.fit_betas, load_module.load_trials

    def noisy_fit(*args: Any, **kwargs: Any) -> Any:
        # what numpy does on a line of sa (an overflow in a fit), in a worker process with --workers 2
        warnings.warn("overflow encountered in exp", RuntimeWarning, stacklevel=2)
        return real_fit(*args, **kwargs)

    def noisy_load(*args: Any, **kwargs: Any) -> Any:
        warnings.warn("rows of varying length, padded with NaN", UserWarning, stacklevel=2)  # a reader's plain one
        return real_load(*args, **kwargs)

    monkeypatch.setattr(fit_pipeline, "fit_betas", noisy_fit)
    monkeypatch.setattr(load_module, "load_trials", noisy_load)
    with pytest.raises(SystemExit) as exc:
        main(["fit-beta", str(beta_logs), "--set", "rbii.theta_window_s=0.1", "--set", "fit_beta.bootstrap=0",
              "--workers", workers, "--out", str(tmp_path / "b.csv"), "-q"])
    assert exc.value.code == 0
    err = capsys.readouterr().err.splitlines()
    assert "warning: overflow encountered in exp" in err  # back from the worker, printed by the parent
    assert "warning: rows of varying length, padded with NaN" in err
    assert err and all(line.startswith("warning: ") for line in err), err  # no file:line, no source line


def test_error_after_a_progress_bar_has_no_blank_line_before_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not a recording")
    for args in (["log", "export", str(bad), "--out", str(tmp_path / "e.parquet")],
                 ["fit-beta", str(bad), "--out", str(tmp_path / "b.csv")]):
        with pytest.raises(SystemExit) as exc:
            main(args)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1, repr(err)


# ----------------------------------------------------------------------------------------- sa robot grasp

def test_robot_grasp_two_runs_cannot_mix_and_interrupt_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sa_cli.cli import main as sa_main
    from sa_cli.pipelines import robot as robot_pipeline
    from sa_cli.sim.grasp_exec import GraspConfig, SceneObject, top_grasp

    can = SceneObject("can", "cylinder", (0.03, 0.12), (0.55, 0.0, 0.06), mass=0.2)
    scene = {"objects": [{"object_id": can.object_id, "primitive": can.primitive, "dims": list(can.dims),
                          "position": list(can.position), "mass": can.mass}]}
    g = top_grasp(can)
    grasps = {"objects": [{"object_id": "can", "primitive": "cylinder", "grasps": [
        {"pose": g.pose.tolist(), "approach": g.approach.tolist(), "width_m": g.width_m, "kind": "top"}]}]}
    (tmp_path / "scene.json").write_text(json.dumps(scene))
    (tmp_path / "grasps.json").write_text(json.dumps(grasps))
    out = tmp_path / "run"
    cfg = GraspConfig(hold_s=0.5)

    def run(force: bool = False) -> dict[str, Any]:
        return robot_pipeline.run_grasps(tmp_path / "grasps.json", tmp_path / "scene.json", n_trials=1, cfg=cfg,
                                         out_dir=out, force=force)

    _interrupted_then_raced(monkeypatch, robot_pipeline, run, out)
    with pytest.raises(SystemExit) as exc:  # the CLI refuses it in one line, exit 2
        sa_main(["robot", "grasp", str(tmp_path / "grasps.json"), "--scene", str(tmp_path / "scene.json"),
                 "--trials", "1", "--out", str(out), "-q"])
    assert exc.value.code == 2
    summary = run(force=True)
    assert sorted(p.name for p in out.iterdir()) == ["grasp_summary.csv", "grasp_trials.csv", "manifest.json",
                                                     "summary.json"]
    assert json.loads((out / "summary.json").read_text())["n_trials"] == summary["n_trials"] == 1


# -------------------------------------------------------------------------------- sa robot counterfactual

def test_robot_counterfactual_two_runs_cannot_mix_and_interrupt_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import numpy as np

    from sa_cli.pipelines import robot as robot_pipeline
    from sa_cli.replay import write_trials
    from sa_cli.sim.study import allocate_subjects, load_design, simulate_subject

    design = load_design(None)
    slot = allocate_subjects(design, 1)[0]
    res = simulate_subject(design, slot, np.random.SeedSequence(4).spawn(1)[0], keep_trials=True)
    teleop = [t for t in res.trials if t.info.stage == "teleop"][:2]
    for tr in teleop:
        write_trials(tmp_path / "logs" / f"{tr.trial_id}.mcap", [tr])
    out = tmp_path / "cf"

    def run(force: bool = False) -> dict[str, Any]:
        return robot_pipeline.run_counterfactual_logs([tmp_path / "logs"], out_dir=out, force=force)

    _interrupted_then_raced(monkeypatch, robot_pipeline, run, out)
    with pytest.raises(OutputExistsError):
        run()
    summary = run(force=True)
    assert sorted(p.name for p in out.iterdir()) == ["counterfactual.csv", "manifest.json", "summary.json"]
    assert (out / "counterfactual.csv").read_text().count("\n") == 1 + summary["n_trials"] == 3
