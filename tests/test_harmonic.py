"""HARMONIC run folders: the recording, the Trial mapping, `logged`, `sa infer compare/evaluate`, bad input.

The data are the synthetic tree of `tests/harmonic_fixture.py` (written from the documented format; the real
dataset is not redistributable). `test_real_copy` runs on a real copy when ``SA_HARMONIC_ROOT`` points to one.
"""

from __future__ import annotations

import json
import os
import shutil
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from harmonic_fixture import DURATION, FORK_OFFSET, RATE, RunSpec, write_harmonic_tree
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from sa_cli.algorithms.inference import InferenceConfig, TrialBatch, run_method
from sa_cli.cli import app, main
from sa_cli.errors import LogFormatError, SaError, SchemaError
from sa_cli.outputs import sha256_file
from sa_cli.replay import Trial, TrialInfo, expand_paths, load_trials
from sa_cli.replay.harmonic import InvalidRunWarning, read_run_info
from sa_cli.replay.reader import decode_recording, detect_format
from sa_cli.stats.intent_eval import correct_ties_wrong, evaluate, participant_folds

runner = CliRunner()


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[RunSpec]]:
    root = tmp_path_factory.mktemp("harmonic")
    specs = write_harmonic_tree(root)
    return root / "harmonic_0.5.0", specs


@pytest.fixture(scope="module")
def run_dir(tree: tuple[Path, list[RunSpec]], tmp_path_factory: pytest.TempPathFactory) -> Path:
    top, _ = tree
    out = tmp_path_factory.mktemp("run") / "run"
    with pytest.warns(InvalidRunWarning, match="p101/check/001"):
        res = runner.invoke(app, ["infer", "replay", str(top), "--map", "harmonic", "--methods",
                                  "javdani,logged,amnesic,rbii2", "--out", str(out), "--cache", str(out.parent / "c")])
    assert res.exit_code == 0, res.output
    return out


def _sa(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """Run the `sa` entry point (errors become one line and an exit code) → (exit code, stderr)."""
    capsys.readouterr()
    try:
        main(argv)
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    return code, capsys.readouterr().err


def _valid(specs: list[RunSpec]) -> list[RunSpec]:
    return [s for s in specs if s.valid]


def _copy_run(top: Path, rel: str, tmp_path: Path) -> Path:
    dst = tmp_path / rel
    shutil.copytree(top / rel, dst)
    return dst


# ------------------------------------------------------------------------------------------- recording


def test_detect_and_expand(tree: tuple[Path, list[RunSpec]]) -> None:
    top, specs = tree
    assert detect_format(top / "p101/run/001") == "harmonic"
    with pytest.raises(LogFormatError, match="run_info.yaml"):
        detect_format(top / "p101/check/001")
    with pytest.warns(InvalidRunWarning, match=r"p101/check/001: no stats/run_info.yaml .*skipped"):
        runs = expand_paths([top])
    assert [str(p.relative_to(top)) for p in runs] == sorted(s.rel for s in _valid(specs))
    with pytest.warns(InvalidRunWarning):
        assert [p.name for p in expand_paths([top / "p101"])] == ["001", "002"]  # a participant folder


def test_decode_streams_by_name(tree: tuple[Path, list[RunSpec]]) -> None:
    top, specs = tree
    spec = next(s for s in specs if s.rel == "p102/run/001")  # relative (0.5.0) timestamps
    rec = decode_recording(top / spec.rel)
    assert rec.fmt == "harmonic"
    streams = {"/ada_joy", "/input_info", "/assistance_info", "/joint_positions", "/robot_position",
               "/gaze_positions"}
    assert streams | {"/run_info", "/morsel", "/control_mode"} == set(rec.topics)
    counts = {i.topic: i.count for i in rec.infos}
    assert counts["/myo_emg"] == 0 and "/myo_emg" not in rec.topics  # header only: listed, not decoded
    assert rec.problems == []
    inp = rec.topics["/input_info"]
    # the CSV's columns are twist_yaw, timestamp, twist_x..twist_p after two leading index columns
    np.testing.assert_array_equal(inp.cols["twist_yaw"], spec.twist[:, 5])
    np.testing.assert_array_equal(inp.cols["twist_x"], spec.twist[:, 0])
    assert "world_index" in inp.cols
    start_ns = int(spec.start_time) * 1_000_000_000
    np.testing.assert_array_equal(inp.log_ns, start_ns + np.round(spec.t * 1e9).astype(np.int64))


def test_epoch_timestamps(tree: tuple[Path, list[RunSpec]]) -> None:
    top, specs = tree
    spec = specs[0]  # p101: epoch seconds
    rec = decode_recording(top / spec.rel)
    expect = (spec.start_time + spec.t) * 1e9
    assert np.max(np.abs(rec.topics["/robot_position"].log_ns - expect)) < 1000  # float64 epoch seconds
    info = read_run_info(top / spec.rel)
    assert info["start_time"] == spec.start_time and info["participant"] == "p101"


# ---------------------------------------------------------------------------------------------- trials


@pytest.mark.parametrize("rel", ["p101/run/001", "p101/run/002", "p102/run/001", "p102/calib/001"])
def test_trial_mapping(tree: tuple[Path, list[RunSpec]], rel: str) -> None:
    top, specs = tree
    spec = next(s for s in specs if s.rel == rel)
    (tr,) = load_trials(top / rel, topic_map="harmonic", rate=RATE, use_cache=False)
    n = spec.t.shape[0]
    assert tr.trial_id == rel and tr.source == str(top / rel)
    assert tr.info.subject == spec.participant and tr.info.task == spec.kind and tr.info.trial == int(spec.number)
    assert tr.info.study == "harmonic" and tr.info.interface == "joystick2"
    teleop = spec.control_mode == "0"
    assert (tr.info.stage, tr.info.assistance) == (("teleop", "none") if teleop else
                                                   ("shared", f"harmonic-{spec.control_mode}"))
    # goals: the non-null morsels' translations, in index order; true goal: stated_goal
    assert tr.goal_names == tuple(f"morsel{i}" for i in spec.present)
    np.testing.assert_array_equal(tr.goals[:, :3], [spec.morsels[i][:3, 3] for i in spec.present])
    np.testing.assert_array_equal(tr.goals[:, 3:], 0.0)
    assert np.all(tr.true_goal == spec.present.index(spec.stated_goal))
    assert tr.info.initial_goal == f"morsel{spec.stated_goal}"
    assert tr.success is spec.goal_success and tr.extra["any_success"] is True
    # window from run_info.yaml: 0 .. 3 s at 10 Hz
    assert tr.start_ns == int(spec.start_time) * 1_000_000_000
    np.testing.assert_allclose(tr.t, np.arange(n) / RATE, atol=1e-12)
    assert tr.duration == pytest.approx(DURATION)
    # ee position = mico_fork_tip; orientation = FK of the joints: fork tip = FK position + R(q)·offset
    np.testing.assert_array_equal(tr.x, spec.fork_tip)
    # the fixture's recording holds PyBullet's FK (sa_cli.sim.arm); sa reads it with the numpy URDF chain
    # (sa_cli.replay.urdf), which agrees with PyBullet to ~3e-8 m and ~3e-7 in the quaternion (test_urdf.py)
    assert tr.extra["fk_position_error_m"] < 1e-7
    np.testing.assert_allclose(np.linalg.norm(tr.q, axis=1), 1.0, atol=1e-12)
    rp = pd.read_csv(top / rel / "text_data" / "robot_position.csv")
    ee_xyz = rp[[f"mico_end_effector_{a}" for a in "xyz"]].to_numpy()
    np.testing.assert_allclose(ee_xyz + Rotation.from_quat(tr.q).apply(FORK_OFFSET), spec.fork_tip, atol=1e-7)
    np.testing.assert_array_equal(tr.joints, spec.joints)
    assert tr.joint_names[:6] == tuple(f"mico_joint_{i}" for i in range(1, 7))
    # the user's twist (input_info) and the executed twist (assistance_info), columns by name
    np.testing.assert_array_equal(tr.u_h, spec.twist)
    np.testing.assert_array_equal(tr.u_robot, spec.exec_twist)
    # logged beliefs: p_goal_i of morsel{i}, the null morsel's column dropped
    np.testing.assert_array_equal(tr.belief, spec.p_goal[:, spec.present])
    assert np.all(tr.mode == -1)  # the mode is not recorded: every twist DoF stays unmasked
    assert tr.raw_axes.shape == (n, 3) and tr.raw_buttons.shape == (n, 2)


def test_default_map_means_harmonic(tree: tuple[Path, list[RunSpec]], tmp_path: Path) -> None:
    top, _ = tree
    a = load_trials(top / "p102/run/001", cache_dir=tmp_path)[0]  # --map sa (the default)
    b = load_trials(top / "p102/run/001", topic_map="harmonic", use_cache=False)[0]
    assert a.differences(b) == []


def test_null_morsel_maps_by_index(tree: tuple[Path, list[RunSpec]]) -> None:
    top, specs = tree
    spec = next(s for s in specs if s.rel == "p101/run/002")
    assert spec.morsels[1] is None
    (tr,) = load_trials(top / spec.rel, topic_map="harmonic", use_cache=False)
    csv = pd.read_csv(top / spec.rel / "text_data" / "assistance_info.csv")
    assert list(csv.columns[-3:]) == ["p_goal_2", "p_goal_0", "p_goal_1"]  # shuffled on disk
    assert np.all(csv["p_goal_1"] == 0.0)
    np.testing.assert_array_equal(tr.belief[:, 0], csv["p_goal_0"])
    np.testing.assert_array_equal(tr.belief[:, 1], csv["p_goal_2"])
    assert tr.goal_names == ("morsel0", "morsel2")


def test_cache_round_trip_and_hash_skips_videos(tree: tuple[Path, list[RunSpec]], tmp_path: Path) -> None:
    top, _ = tree
    run = _copy_run(top, "p101/run/002", tmp_path)
    a = load_trials(run, topic_map="harmonic", cache_dir=tmp_path / "c")[0]
    b = load_trials(run, topic_map="harmonic", cache_dir=tmp_path / "c")[0]
    assert a.differences(b) == [] and a.success is b.success is False
    h = sha256_file(run)
    (run / "videos" / "world.mp4").write_bytes(b"other")
    assert sha256_file(run) == h
    (run / "text_data" / "control_mode.txt").write_text("3\n")
    assert sha256_file(run) != h
    assert load_trials(run, topic_map="harmonic", cache_dir=tmp_path / "c")[0].info.assistance == "harmonic-3"


def test_log_convert_refuses(tree: tuple[Path, list[RunSpec]], tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    top, _ = tree
    code, err = _sa(["log", "convert", str(top / "p101/run/001"), str(tmp_path / "x.mcap"), "--to", "mcap"], capsys)
    assert code == 2 and "a HARMONIC run cannot be converted" in err and not (tmp_path / "x.mcap").exists()


def test_log_info(tree: tuple[Path, list[RunSpec]]) -> None:
    top, _ = tree
    res = runner.invoke(app, ["log", "info", str(top / "p101/run/001"), "--json", "--no-cache"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    if "format" not in doc:  # several recordings' layout: {"records" | "recordings": [...], "failures": [...]}
        doc = next(v for k, v in doc.items() if k != "failures" and isinstance(v, list))[0]
    assert doc["format"] == "harmonic" and doc["map"] == "harmonic"
    assert [t["trial_id"] for t in doc["trials"]] == ["p101/run/001"]
    assert {t["topic"]: t["count"] for t in doc["topics"]}["/input_info"] == 31


# ------------------------------------------------------------------------------------ logged, compare


def test_logged_method(tree: tuple[Path, list[RunSpec]]) -> None:
    top, specs = tree
    trials = [load_trials(top / s.rel, topic_map="harmonic", use_cache=False)[0] for s in _valid(specs)]
    batch = TrialBatch.from_trials(trials)
    res = run_method("logged", batch, InferenceConfig())
    for i, (tr, s) in enumerate(zip(trials, _valid(specs), strict=True)):
        np.testing.assert_array_equal(res.probs_or_scores[i, : tr.n_steps, : tr.n_goals], s.p_goal[:, s.present])
    jav = run_method("javdani", batch, InferenceConfig())
    np.testing.assert_array_equal(res.probs_or_scores, jav.probs_or_scores)
    np.testing.assert_array_equal(res.predicted_goal, jav.predicted_goal)
    plain = trials[0].with_(belief=None)
    with pytest.raises(SchemaError, match=r"1 of 2 trial\(s\) logged no online belief"):
        run_method("logged", TrialBatch.from_trials([trials[1], plain]), InferenceConfig())


def test_orientation_does_not_change_inference(tree: tuple[Path, list[RunSpec]]) -> None:
    """The goals carry no orientation, so no method's rotation term is on: q (from FK) cannot matter."""
    top, specs = tree
    trials = [load_trials(top / s.rel, topic_map="harmonic", use_cache=False)[0] for s in _valid(specs)]
    turned = [t.with_(q=np.tile(Rotation.from_rotvec([0.3, -0.2, 1.0]).as_quat(), (t.n_steps, 1))) for t in trials]
    for m in ("amnesic", "memory", "rbii1", "rbii2", "javdani", "dft", "argall-bayes"):
        a = run_method(m, TrialBatch.from_trials(trials), InferenceConfig()).probs_or_scores
        b = run_method(m, TrialBatch.from_trials(turned), InferenceConfig()).probs_or_scores
        np.testing.assert_array_equal(a, b, err_msg=m)


def test_logged_fills_and_renormalizes() -> None:
    from sa_cli.algorithms.inference.logged import logged_probabilities

    belief = np.array([[[np.nan, np.nan, np.nan], [0.2, 0.6, 0.0], [0.5, 0.25, 0.25]]])
    p = logged_probabilities(belief, np.array([[True, True, True]]))
    np.testing.assert_allclose(p[0, 0], [1 / 3] * 3)
    np.testing.assert_allclose(p[0, 1], [0.25, 0.75, 0.0])
    assert p[0, 2].tolist() == [0.5, 0.25, 0.25]  # sums to 1: untouched


def test_compare_is_exact_for_javdani(run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    res = runner.invoke(app, ["infer", "compare", str(run_dir), "--against", "logged", "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    summary = {r["method"]: r for r in doc["summary"]}
    assert doc["skipped_methods"] == ["amnesic"]
    assert summary["javdani"]["mean_abs_diff"] == 0.0 and summary["javdani"]["max_abs_diff"] == 0.0
    assert summary["javdani"]["argmax_agreement"] == 1.0 and summary["javdani"]["trials_full_agreement"] == 4
    assert summary["rbii2"]["mean_abs_diff"] > 0.01  # another method is not the logged one
    trials = pd.read_csv(run_dir / "compare" / "compare_trials.csv")
    assert len(trials) == 8 and set(trials["method"]) == {"javdani", "rbii2"}
    assert (run_dir / "compare" / "manifest.json").is_file()
    code, err = _sa(["infer", "compare", str(run_dir)], capsys)
    assert code == 2 and "--force" in err


def test_compare_numbers_by_hand() -> None:
    from sa_cli.pipelines.compare import compare_tables

    b = pd.DataFrame({"trial_id": ["a"] * 8, "method": ["m"] * 4 + ["logged"] * 4, "step": [0, 0, 1, 1] * 2,
                      "goal": [0, 1] * 4, "p": [0.6, 0.4, 0.5, 0.5, 0.4, 0.6, 0.5, 0.5]})
    pr = pd.DataFrame({"trial_id": ["a"] * 4, "method": ["m", "m", "logged", "logged"], "step": [0, 1, 0, 1],
                       "pred_goal": [0, 0, 1, 0]})
    per_trial, summary, skipped = compare_tables(b, pr, "logged")
    # |Δp|: step 0 (0.2, 0.2), step 1 (0, 0) → mean 0.1, max 0.2; arg max agrees at step 1 only
    assert per_trial.loc[0, "mean_abs_diff"] == pytest.approx(0.1)
    assert per_trial.loc[0, "max_abs_diff"] == pytest.approx(0.2)
    assert per_trial.loc[0, "argmax_agreement"] == 0.5 and skipped == []
    with pytest.raises(SaError, match="no beliefs of method 'dft'"):
        compare_tables(b, pr, "dft")


# --------------------------------------------------------------------------------------- evaluation


def test_accuracy_ties_counted_wrong() -> None:
    p = np.array([[0.5, 0.3, 0.2], [0.4, 0.4, 0.2], [1 / 3, 1 / 3, 1 / 3], [0.1, 0.2, 0.7], [0.2, 0.7, 0.1]])
    tg = np.array([0, 0, 2, 2, -1])
    assert correct_ties_wrong(p, tg).tolist() == [True, False, False, True, False]


def test_participant_folds_against_sklearn() -> None:
    from sklearn.model_selection import GroupKFold, LeaveOneGroupOut

    subjects = ["p3", "p1", "p2", "p1", "p4", "p3"]
    loo = participant_folds(subjects)
    assert [t for _, t in loo] == [["p1"], ["p2"], ["p3"], ["p4"]]
    groups = np.array(subjects)
    sk = sorted(sorted(set(groups[test])) for _, test in LeaveOneGroupOut().split(groups, groups=groups))
    assert sorted(t for _, t in loo) == sk
    two = participant_folds(subjects, 2)
    assert two == [(["p2", "p4"], ["p1", "p3"]), (["p1", "p3"], ["p2", "p4"])]
    for _, test in GroupKFold(2).split(groups, groups=groups):  # sklearn's folds never split a participant
        assert not set(groups[test]) & set(groups[np.setdiff1d(np.arange(6), test)])
    with pytest.raises(SaError):
        participant_folds(["p1", "p1"])


def test_evaluate_by_hand() -> None:
    # trial a (p1): steps p(true) 0.6 (correct), 0.5 (tie: wrong); trial b (p2): 0.2 (wrong), 0.9 (correct)
    b = pd.DataFrame({
        "trial_id": ["a"] * 4 + ["b"] * 4, "method": "m", "step": [0, 0, 1, 1] * 2, "goal": [0, 1] * 4,
        "p": [0.6, 0.4, 0.5, 0.5, 0.8, 0.2, 0.1, 0.9]})
    pr = pd.DataFrame({"trial_id": ["a", "a", "b", "b"], "method": "m", "step": [0, 1, 0, 1],
                       "true_goal": [0, 0, 1, 1]})
    trials = pd.DataFrame({"trial_id": ["a", "b"], "subject": ["p1", "p2"]})
    per_trial, per_fold, summary = evaluate(b, pr, trials)
    assert per_trial.set_index("trial_id")["accuracy"].to_dict() == {"a": 0.5, "b": 0.5}
    s = summary.iloc[0]
    assert s["accuracy"] == 0.5 and s["mean_p_true"] == pytest.approx(0.55)
    assert s["median_p_true"] == pytest.approx(0.55)  # median of 0.2, 0.5, 0.6, 0.9
    assert per_fold["test_participants"].tolist() == ["p1", "p2"]
    assert per_fold["mean_p_true"].tolist() == pytest.approx([0.55, 0.55])
    assert s["accuracy_fold_sd"] == 0.0 and s["n_folds"] == 2


def test_evaluate_cli(run_dir: Path) -> None:
    res = runner.invoke(app, ["infer", "evaluate", str(run_dir), "--json"])
    assert res.exit_code == 0, res.output
    doc = json.loads(res.stdout)
    summary = {r["method"]: r for r in doc["summary"]}
    assert summary["javdani"] == {**summary["logged"], "method": "javdani"}
    assert summary["amnesic"]["mean_p_true"] is None  # scores, not probabilities
    assert {r["test_participants"] for r in doc["folds"]} == {"p101", "p102"}
    assert (run_dir / "evaluate" / "evaluate_summary.csv").is_file()


# ------------------------------------------------------------------------------------------ bad input


def test_missing_stream_file(tree: tuple[Path, list[RunSpec]], tmp_path: Path) -> None:
    top, _ = tree
    run = _copy_run(top, "p102/run/001", tmp_path)
    (run / "text_data" / "input_info.csv").unlink()
    with pytest.raises(SchemaError, match=r"stream file text_data/input_info.csv is missing") as err:
        load_trials(run, topic_map="harmonic", use_cache=False)
    assert err.value.path == str(run)


def test_missing_column(tree: tuple[Path, list[RunSpec]], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    top, _ = tree
    run = _copy_run(top, "p102/run/001", tmp_path)
    path = run / "text_data" / "robot_position.csv"
    pd.read_csv(path).drop(columns=["mico_fork_tip_y"]).to_csv(path, index=False)
    with pytest.raises(SchemaError, match=r"text_data/robot_position.csv: no column 'mico_fork_tip_y'"):
        load_trials(run, topic_map="harmonic", use_cache=False)
    code, err = _sa(["log", "export", str(run), "--map", "harmonic", "--out", str(tmp_path / "t.parquet"),
                     "--no-cache", "--strict"], capsys)
    assert code == 2 and "text_data/robot_position.csv: no column 'mico_fork_tip_y'" in err


def test_p_goal_count_differs(tree: tuple[Path, list[RunSpec]], tmp_path: Path) -> None:
    top, _ = tree
    run = _copy_run(top, "p101/run/002", tmp_path)
    path = run / "text_data" / "assistance_info.csv"
    df = pd.read_csv(path)
    df.drop(columns=["p_goal_1"]).to_csv(path, index=False)  # 2 columns for 3 morsel keys (one null)
    with pytest.raises(SchemaError, match=r"2 p_goal column\(s\) \(p_goal_0, p_goal_2\) for 3 morsel key"):
        load_trials(run, topic_map="harmonic", use_cache=False)
    df.assign(p_goal_3=0.0).to_csv(path, index=False)
    with pytest.raises(SchemaError, match=r"4 p_goal column\(s\)"):
        load_trials(run, topic_map="harmonic", use_cache=False)


def test_hostile_yaml_and_csv(tree: tuple[Path, list[RunSpec]], tmp_path: Path) -> None:
    top, _ = tree
    run = _copy_run(top, "p102/run/001", tmp_path)
    morsel = run / "text_data" / "morsel.yaml"
    morsel.write_text("a: &x [1, 2]\nmorsel0: *x\nstated_goal: 0\n")
    with pytest.raises(SchemaError, match=r"text_data/morsel.yaml: YAML aliases"):
        load_trials(run, topic_map="harmonic", use_cache=False)
    shutil.copy(top / "p102/run/001/text_data/morsel.yaml", morsel)
    (run / "text_data" / "input_info.csv").write_bytes(b"timestamp,twist_x\n\xff\xfe\x00,1\n")
    with pytest.raises(SchemaError, match=r"input_info.csv"):
        load_trials(run, topic_map="harmonic", use_cache=False)


def test_no_p_goal_columns_and_null_stated_goal(tree: tuple[Path, list[RunSpec]], tmp_path: Path) -> None:
    top, _ = tree
    run = _copy_run(top, "p102/calib/001", tmp_path)
    path = run / "text_data" / "assistance_info.csv"
    df = pd.read_csv(path)
    df.drop(columns=["p_goal_0", "p_goal_1", "p_goal_2"]).to_csv(path, index=False)  # nothing logged
    morsel = run / "text_data" / "morsel.yaml"
    morsel.write_text(morsel.read_text().replace("stated_goal: 0", "stated_goal: null"))
    with pytest.warns(UserWarning, match="stated_goal is null; true goal unknown"):
        (tr,) = load_trials(run, topic_map="harmonic", use_cache=False)
    assert tr.belief is None and tr.u_robot is not None
    assert np.all(tr.true_goal == -1) and tr.info.initial_goal == ""


def test_replay_skips_invalid_run_and_lists_bad(tree: tuple[Path, list[RunSpec]], tmp_path: Path) -> None:
    top, _ = tree
    root = tmp_path / "h"
    for rel in ("p101/run/001", "p101/check/001", "p102/run/001"):
        _copy_run(top, rel, root)
    (root / "p102/run/001/text_data/joint_positions.csv").unlink()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = runner.invoke(app, ["infer", "replay", str(root), "--map", "harmonic", "--methods", "javdani",
                                  "--out", str(tmp_path / "run"), "--cache",
                                  str(tmp_path / "c")])
    assert res.exit_code == 0, res.output
    texts = [str(w.message) for w in caught]
    assert any("p101/check/001: no stats/run_info.yaml" in t for t in texts)
    assert "text_data/joint_positions.csv is missing" in res.output
    assert pd.read_parquet(tmp_path / "run" / "trials.parquet")["trial_id"].tolist() == ["p101/run/001"]


def test_logged_needs_beliefs_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from sa_cli.replay import write_trials

    n = 5
    tr = Trial.create(info=TrialInfo(subject="s", goal_names=("a", "b"), initial_goal="a"), trial_id="t", source="",
                      start_ns=0, t=np.arange(n) / 10,
                      x=np.zeros((n, 3)), q=np.tile([0, 0, 0, 1.0], (n, 1)), u_h=np.zeros((n, 6)),
                      gripper=np.zeros(n), mode=np.zeros(n), goals=np.array([[1, 0, 0, 0, 0, 0, 1.0]] * 2),
                      goal_names=("a", "b"), true_goal=np.zeros(n))
    write_trials(tmp_path / "t.mcap", [tr])
    code, err = _sa(["infer", "replay", str(tmp_path / "t.mcap"), "--methods", "logged", "--out",
                     str(tmp_path / "run"), "--cache", str(tmp_path / "c")], capsys)
    assert code == 2 and "logged no online belief" in err


# ---------------------------------------------------------------------------------------- real copy


@pytest.mark.harmonic
def test_real_copy(tmp_path: Path) -> None:
    """On a real HARMONIC copy (SA_HARMONIC_ROOT): the first runs of the first participant read as trials whose
    logged beliefs are probabilities over the non-null morsels, and FK of the joints lands near the recorded
    end effector."""
    root = os.environ.get("SA_HARMONIC_ROOT")
    if not root or not Path(root).is_dir():
        pytest.skip("SA_HARMONIC_ROOT does not point to a HARMONIC copy")
    from sa_cli.replay.harmonic import find_runs

    participants = sorted(p for p in Path(root).iterdir() if p.is_dir() and p.name.startswith("p"))
    assert participants, f"no pNNN folders in {root}"
    runs, _ = find_runs(participants[0])
    assert runs, f"no valid run under {participants[0]}"
    logged = []
    for run in runs[:3]:
        (tr,) = load_trials(run, topic_map="harmonic", cache_dir=tmp_path)
        assert 1 <= tr.n_goals <= 3 and tr.n_steps > 1
        assert tr.true_goal[0] >= 0
        if tr.belief is not None:
            rows = tr.belief[~np.isnan(tr.belief).any(axis=1)]
            np.testing.assert_allclose(rows.sum(axis=1), 1.0, atol=1e-3)
            logged.append(run)
        assert tr.extra["fk_position_error_m"] < 0.02, "FK of the recorded joints is not at mico_end_effector"
    if logged:  # the javdani preset against what the robot computed online: defined, in range
        from sa_cli.pipelines.compare import compare_run
        from sa_cli.pipelines.replay import replay

        replay(logged, tmp_path / "run", methods=["javdani", "logged"], cache_dir=tmp_path)
        summary = compare_run(tmp_path / "run").summary.set_index("method")
        assert 0.0 <= summary.loc["javdani", "mean_abs_diff"] <= 1.0
        assert 0.0 <= summary.loc["javdani", "argmax_agreement"] <= 1.0
