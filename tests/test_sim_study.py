"""The study generator (sa_cli.sim.study) and `sa simulate`: designs, determinism, recordings, behaviour."""

from __future__ import annotations

import copy
import hashlib
import json
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from sa_cli.cli import app
from sa_cli.errors import ConfigError, OutputExistsError
from sa_cli.replay import load_many
from sa_cli.resources import schema_dir
from sa_cli.sim.study import (
    allocate_subjects,
    dump_toml,
    load_design,
    simulate_single_trial,
    simulate_study,
    simulate_subject,
    simulate_subjects,
    subject_chunks,
    validate_design,
)

SEED = 3
SCHEMA_V1 = {"/sa/trial", "/sa/goals", "/sa/ee_pose", "/sa/cmd/user", "/sa/cmd/gripper", "/sa/mode",
             "/sa/cmd/robot", "/sa/interface/raw", "/sa/event"}


def digests(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and p.name != "manifest.json"}


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("study") / "s"
    simulate_study(out, design="small", seed=SEED, workers=1)
    return out


@pytest.fixture(scope="module")
def trials(study: Path) -> list:
    loaded, failures = load_many(sorted((study / "logs").glob("*.mcap")), use_cache=False)
    assert not failures
    return loaded


# --- designs ----------------------------------------------------------------------------------------


def test_builtin_design_is_the_chapter6_study() -> None:
    d = load_design()
    slots = allocate_subjects(d)
    assert len(slots) == 30
    counts = pd.Series([(s.group, s.interface) for s in slots]).value_counts()
    assert counts[("uninjured", "joystick3")] == 12 and counts[("uninjured", "snp")] == 12
    assert counts[("end_user", "joystick3")] == 3 and counts[("end_user", "snp")] == 3
    assert [slots[0].subject, slots[-1].subject] == ["S01", "S30"]
    n_goals = [len(d["tasks"][t]["goals"]) for t in d["protocol"]["tasks"]]
    assert min(n_goals) == 2 and max(n_goals) == 4
    assert d["protocol"]["assistance"] == ["none", "rbii1", "rbii2"]


def test_designs_validate_against_the_json_schema() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    schema = json.loads((schema_dir() / "study-design.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    for name in (None, "small"):
        jsonschema.validate(load_design(name), schema)
    # every UserConfig field can be set from a design file, and the schema knows it
    from dataclasses import asdict

    from sa_cli.sim.users import UserConfig

    full = copy.deepcopy(load_design())
    full["user"] = {**full.get("user", {}), **asdict(UserConfig())}
    jsonschema.validate(full, schema)
    bad = copy.deepcopy(load_design())
    bad["groups"][0]["interface"] = "keyboard"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)
    with pytest.raises(ConfigError, match="groups\\[0\\].interface"):
        validate_design(bad)


@pytest.mark.parametrize(
    ("path", "value", "match"),
    [
        (("traits", "uninjured", "snp", "noise_deg"), ["gamma", 1, 2], "noise_deg"),
        (("protocol", "tasks"), ["task9"], "task9"),
        (("protocol", "change_at"), [0.7, 0.2], "change_at"),
        (("user", "pos_tol_m"), -1.0, "pos_tol_m"),
        (("inference", "rbii"), {"delta": 2.0}, "delta"),
    ],
)
def test_invalid_designs_name_the_key(path: tuple[str, ...], value: object, match: str) -> None:
    d = copy.deepcopy(load_design())
    node = d
    for key in path[:-1]:
        node = node.setdefault(key, {})
    node[path[-1]] = value
    with pytest.raises(ConfigError, match=match):
        validate_design(d)


def test_design_file_merges_on_the_builtin_and_errors_name_the_file(tmp_path: Path) -> None:
    f = tmp_path / "d.toml"
    f.write_text('[study]\nname = "mine"\n[protocol]\ntasks = ["task1"]\n')
    d = load_design(f)
    assert d["study"]["name"] == "mine" and d["protocol"]["tasks"] == ["task1"]
    assert len(allocate_subjects(d)) == 30
    f.write_text('[protocol]\ntasks = ["nope"]\n')
    with pytest.raises(ConfigError) as err:
        load_design(f)
    assert str(f) in str(err.value)


def test_subject_scaling_keeps_every_group() -> None:
    d = load_design()
    slots = allocate_subjects(d, 10)
    assert len(slots) == 10
    assert {(s.group, s.interface) for s in slots} == {(g["group"], g["interface"]) for g in d["groups"]}
    assert len(allocate_subjects(d, 1)) == 1


def test_toml_dump_round_trips() -> None:
    for name in (None, "small"):
        d = load_design(name)
        assert tomllib.loads(dump_toml(d)) == d


# --- the written study -----------------------------------------------------------------------------


def test_study_outputs(study: Path) -> None:
    d = load_design("small")
    subjects = pd.read_csv(study / "subjects.csv")
    assert list(subjects.columns[:8]) == ["subject", "group", "interface", "noise_deg", "noise_tau_s",
                                          "reaction_s", "switch_s", "deadband"]
    assert {"tremor", "beta"} <= set(subjects.columns)
    assert len(subjects) == 6 and subjects["beta_fitted"].all()
    assert (subjects.loc[subjects.interface == "snp", "tremor"] == 0).all()
    files = sorted(p.name for p in (study / "logs").iterdir())
    per_subject = 4 * d["protocol"]["training_repetitions"] + 3 * (4 + 5)  # training + 3 conditions × tasks 2, 4
    assert len(files) == 6 * per_subject
    assert "S01_task2_rbii2_box.mcap" in files and "S06_task4_teleop_change.mcap" in files
    assert "S03_training_spoon_r1.mcap" in files
    likert = pd.read_csv(study / "likert.csv")
    assert list(likert.columns[:9]) == ["subject", "group", "interface", "task", "trial", "stage", "assistance",
                                        "question", "answer"]
    assert set(likert.question) == {"Q1", "Q2"} and likert.answer.between(1, 7).all()
    assert len(likert) == 2 * 6 * 3 * 9
    effective = tomllib.loads((study / "study.toml").read_text())
    assert effective["study"]["seed"] == SEED and effective["protocol"] == d["protocol"]
    assert json.loads((study / "manifest.json").read_text())["seed"] == SEED


@pytest.mark.slow
def test_same_seed_is_byte_identical_whatever_the_workers(study: Path, tmp_path: Path) -> None:
    again = tmp_path / "again"
    simulate_study(again, design="small", seed=SEED, workers=2, n_subjects=None)
    assert digests(again) == digests(study)
    other = tmp_path / "other"
    simulate_study(other, design="small", seed=SEED + 1, workers=1, n_subjects=1)
    a, b = digests(other), digests(study)
    common = set(a) & set(b)
    assert common and all(a[k] != b[k] for k in common if k.startswith("logs/"))


def test_existing_outputs_need_force(study: Path) -> None:
    with pytest.raises(OutputExistsError):
        simulate_study(study, design="small", seed=SEED, workers=1, n_subjects=1)


def test_recordings_hold_the_schema_v1_topics(study: Path) -> None:
    runner = CliRunner()
    for name, extra in [("S01_task2_rbii2_change.mcap", {"/sa/assistance", "/sa/cmd/autonomy", "/sa/goal_change"}),
                        ("S01_task2_teleop_box.mcap", {"/sa/human_prediction"})]:
        res = runner.invoke(app, ["log", "info", str(study / "logs" / name), "--json"])
        assert res.exit_code == 0, res.output
        info = json.loads(res.stdout)["records"][0]
        topics = {t["topic"] for t in info["topics"]}
        assert SCHEMA_V1 | extra <= topics
        assert info["schema_version"] == 1 and not info["problems"]
        assert info["trials"][0]["trial_id"] == name.removesuffix(".mcap")


def test_online_assistance_is_what_was_recorded(trials: list) -> None:
    shared = [t for t in trials if t.info.stage == "shared"]
    assert shared and all(t.alpha is not None and t.belief is not None for t in shared)
    for t in shared:
        assert np.allclose(t.belief.sum(axis=1), 1.0, atol=1e-6)
        # executed = (1 − α) u_h + α u_r at every step before the goal is reached (then the arm stops)
        reached = [e.t for e in t.events if e.kind == "goal_reached"]
        n = int(round(reached[0] * 10)) if reached else t.n_steps
        blended = (1 - t.alpha[:n, None]) * t.u_h[:n] + t.alpha[:n, None] * t.u_r[:n]
        assert np.allclose(blended, t.u_robot[:n], atol=1e-6)
        assert not np.any(t.u_robot[n:])
        assert (t.predicted_goal == t.belief.argmax(axis=1)).all()
    assert any((t.alpha > 0).any() for t in shared)
    teleop = [t for t in trials if t.info.stage == "teleop"]
    assert all(len(t.human_predictions) == 2 * 4 for t in teleop)


# --- behaviour (what the dissertation reports for real users) ---------------------------------------


def _table(trials: list) -> pd.DataFrame:
    rows = []
    for t in trials:
        reached = [e.t for e in t.events if e.kind == "goal_reached"]
        rows.append({"subject": t.info.subject, "group": t.info.group, "interface": t.info.interface,
                     "stage": t.info.stage, "assistance": t.info.assistance, "coi": t.info.change_of_intent,
                     "time": reached[0] if reached else t.duration,
                     "switches": int((np.diff(t.mode) != 0).sum())})
    return pd.DataFrame(rows)


def test_snp_is_slower_with_more_mode_switches_under_teleop(trials: list) -> None:
    df = _table(trials)
    tele = df[df.stage == "teleop"].groupby("interface")[["time", "switches"]].mean()
    assert tele.loc["snp", "time"] > 1.3 * tele.loc["joystick3", "time"]
    assert tele.loc["snp", "switches"] > tele.loc["joystick3", "switches"] + 1.5


def test_shared_autonomy_lowers_time_and_switches(trials: list) -> None:
    df = _table(trials)
    df = df[df.stage != "training"]
    # Both online methods, on every trial (change-of-intent trials included), per interface and per subject.
    for iface, sub in df.groupby("interface"):
        per = sub.groupby(["subject", "assistance"])[["time", "switches"]].mean().unstack("assistance")
        for assistance in ("rbii1", "rbii2"):
            for dv in ("time", "switches"):
                assert per[(dv, assistance)].mean() < per[(dv, "none")].mean(), (iface, assistance, dv)
    per = df.groupby(["subject", "assistance"])["time"].mean().unstack("assistance")
    for assistance in ("rbii1", "rbii2"):
        assert (per[assistance] < per["none"]).mean() >= 0.8, assistance
    # On change-of-intent trials RBII-2 (which reads the command) recovers faster than proximity-only RBII-1.
    coi = df[df.coi].groupby("assistance")["time"].mean()
    assert coi["rbii2"] < coi["rbii1"]


def test_end_users_commands_are_noisier(trials: list) -> None:
    from sa_cli.algorithms.interfaces import layout
    from sa_cli.sim.kinematics import pose_error

    def angle(t: object) -> np.ndarray:
        err = pose_error(t.x, t.q, t.goals[t.true_goal])
        proj = np.where(layout(t.info.interface).twist_mask(t.mode), err * [1, 1, 1, .15, .15, .15], 0.0)
        u = t.u_h * [1, 1, 1, .15, .15, .15]
        ok = (np.linalg.norm(u, axis=1) > 0) & (np.linalg.norm(proj, axis=1) > 1e-9)
        c = (u[ok] * proj[ok]).sum(1) / np.linalg.norm(u[ok], axis=1) / np.linalg.norm(proj[ok], axis=1)
        return np.degrees(np.arccos(np.clip(c, -1, 1)))

    tele = [t for t in trials if t.info.stage in ("training", "teleop")]
    for iface in ("joystick3", "snp"):
        end = np.concatenate([angle(t) for t in tele if t.info.group == "end_user" and t.info.interface == iface])
        uni = np.concatenate([angle(t) for t in tele if t.info.group == "uninjured" and t.info.interface == iface])
        assert end.mean() > uni.mean()


# --- one trial and the CLI --------------------------------------------------------------------------


def test_single_trial_with_online_rbii2() -> None:
    tr, traits = simulate_single_trial(task="task3", goal="mug", interface="snp", assistance="rbii2", beta=2.0,
                                       seed=4)
    assert tr.info.stage == "shared" and tr.info.assistance == "rbii2" and tr.alpha is not None
    assert traits.interface == "snp" and tr.events[-2].kind == "goal_reached"
    with pytest.raises(ConfigError):
        simulate_single_trial(task="task3", goal="nothing")


def test_cli_simulate_trial_and_study(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "one.mcap"
    res = runner.invoke(app, ["simulate", "trial", str(out), "--task", "task1", "--change-to", "cup_right",
                              "--noise-deg", "12", "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert out.is_file() and summary["subject"]["noise_deg"] == 12 and summary["goal_reached_s"] > 0
    res = runner.invoke(app, ["simulate", "study", str(tmp_path / "st"), "--design", "small", "--subjects", "1",
                              "--seed", "2", "--workers", "1", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["subjects"] == 1
    bad = tmp_path / "bad.toml"
    bad.write_text("[protocol]\nassistance = ['magic']\n")
    res = runner.invoke(app, ["simulate", "study", str(tmp_path / "x"), "--design", str(bad)])
    assert res.exit_code != 0
    for cmd in (["simulate", "study", "--help"], ["simulate", "trial", "--help"]):
        assert "Example:" in runner.invoke(app, cmd).output


@pytest.mark.parametrize("fmt", ["rosbag1", "rosbag2"])
def test_other_formats_hold_the_same_trials(fmt: str, study: Path, tmp_path: Path) -> None:
    out = tmp_path / fmt
    simulate_study(out, design="small", seed=SEED, workers=1, n_subjects=1, fmt=fmt)
    ext = ".bag" if fmt == "rosbag1" else ""
    names = sorted(p.name for p in (out / "logs").iterdir())
    assert names and all(n.endswith(ext) for n in names)
    ref = simulate_study(tmp_path / "mcap", design="small", seed=SEED, workers=1, n_subjects=1)
    for name in names[:6]:
        a = load_many([out / "logs" / name], use_cache=False)[0][0]
        b = load_many([ref.out / "logs" / (name.removesuffix(ext) + ".mcap")], use_cache=False)[0][0]
        assert not a.differences(b, atol=1e-9), (name, a.differences(b, atol=1e-9))


def test_effective_design_reproduces_the_study(study: Path, tmp_path: Path) -> None:
    again = simulate_study(tmp_path / "again", design=study / "study.toml", seed=SEED, workers=1, n_subjects=1)
    assert again.files and all(f.startswith("logs/S01_") for f in again.files)
    for f in again.files:
        assert (tmp_path / "again" / f).read_bytes() == (study / f).read_bytes()


def test_subject_chunks_split_by_interface_into_near_equal_runs() -> None:
    design = load_design()  # 12 + 3 joystick3 subjects, 12 + 3 snp subjects
    chunks = subject_chunks(allocate_subjects(design))
    assert [len(c) for c in chunks] == [7, 8, 7, 8]
    assert [{s.interface for s in c} for c in chunks] == [{"joystick3"}, {"joystick3"}, {"snp"}, {"snp"}]
    assert sorted(s.index for c in chunks for s in c) == list(range(30))


def test_subjects_simulated_together_get_what_each_gets_alone() -> None:
    design = load_design("small")
    slots = [s for s in allocate_subjects(design) if s.interface == "joystick3"][1:]  # S02 (uninjured), S05 (tremor)
    def seeds() -> list[np.random.SeedSequence]:  # fresh: spawning from a SeedSequence advances it
        return np.random.SeedSequence(5).spawn(len(allocate_subjects(design)))

    together = simulate_subjects(design, slots, [seeds()[s.index] for s in slots], keep_trials=True)
    for slot, res in zip(slots, together, strict=True):
        alone = simulate_subject(design, slot, seeds()[slot.index], keep_trials=True)
        assert res.traits == alone.traits and res.beta == alone.beta and res.likert == alone.likert
        assert res.trials is not None and alone.trials is not None
        assert all(a.equals(b, atol=0) for a, b in zip(res.trials, alone.trials, strict=True))
