"""`sa fit-beta`: the per-subject pipeline, own β* vs ¬β*, the CLI, its outputs and degenerate input."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sa_cli.algorithms.inference import InferenceConfig
from sa_cli.algorithms.rationality import RationalityConfig
from sa_cli.cli import main
from sa_cli.errors import SchemaError
from sa_cli.pipelines.fit_beta import (
    BETA_COLUMNS,
    COMPARE_COLUMNS,
    fit_beta_trials,
    load_configs,
    output_paths,
)
from sa_cli.pipelines.fit_beta_synth import rational_subjects

ONE_STEP = InferenceConfig(rbii=dataclasses.replace(InferenceConfig().rbii, theta_window_s=0.1))
FAST = RationalityConfig(bootstrap=100)


# -------------------------------------------------------------------------------- acceptance (b)


def test_own_beta_beats_other_subjects_beta_on_heldout_trials() -> None:
    rng = np.random.default_rng(2026)
    true = np.exp(rng.uniform(np.log(0.3), np.log(30.0), 10))
    trials = rational_subjects(true, seed=7, n_training=4, n_heldout=3, n_steps=300, cfg=ONE_STEP,
                               n_goals=8, n_directions=64)
    res = fit_beta_trials(trials, ONE_STEP, FAST, compare=True)
    cmp = res.compare
    assert list(cmp.columns) == COMPARE_COLUMNS and len(cmp) == 10
    assert (cmp["diff"] > 0).sum() >= 8  # most subjects: own β* predicts their held-out trials better
    # ¬β* is the leave-one-subject-out mean of the others' β*
    betas = cmp["beta"].to_numpy()
    np.testing.assert_allclose(cmp["beta_other"], (betas.sum() - betas) / 9)
    assert cmp["n_trials"].eq(3).all() and cmp["n_steps"].eq(900).all()
    t = res.test
    assert t is not None and t.n == 10 and t.mean_diff > 0
    assert t.t_p < 0.05 and t.w_p < 0.05
    # the fitted β* track the true ones where the data identify them (not at the grid's top)
    inner = ~res.betas["at_bound"].to_numpy()
    ratio = res.betas["beta"].to_numpy()[inner] / true[inner]
    assert np.median(np.abs(np.log(ratio))) < np.log(1.3)


# -------------------------------------------------------------------------------- degenerate subjects


def test_subject_without_training_trials_is_reported_and_skipped() -> None:
    trials = rational_subjects([1.0, 2.0], seed=1, n_training=2, n_heldout=1, n_steps=80, cfg=ONE_STEP)
    only_heldout = [tr for tr in trials if not (tr.info.subject == "s02" and tr.info.stage == "training")]
    silent = rational_subjects([1.0], seed=2, n_training=2, n_steps=80, cfg=ONE_STEP)
    silent = [tr.with_(info=dataclasses.replace(tr.info, subject="s03"), trial_id=f"q{i}",
                       u_h=np.zeros_like(tr.u_h)) for i, tr in enumerate(silent)]
    res = fit_beta_trials(only_heldout + silent, ONE_STEP, FAST, compare=True)
    assert res.betas["subject"].tolist() == ["s01"]
    reasons = dict(res.skipped)
    assert reasons["s02"] == "no training trials"
    assert "without input" in reasons["s03"] and "2 without input" in reasons["s03"]
    with pytest.raises(SchemaError, match="no subject could be fitted"):
        fit_beta_trials(silent, ONE_STEP, FAST)
    # a single fitted subject has no "other subjects": ¬β* is NaN and the test is empty
    assert np.isnan(res.compare["beta_other"].iloc[0]) and res.test is not None and res.test.n == 0


def test_subject_filter_and_stage_option() -> None:
    trials = rational_subjects([1.0, 2.0, 4.0], seed=3, n_training=2, n_heldout=1, n_steps=80, cfg=ONE_STEP)
    res = fit_beta_trials(trials, ONE_STEP, FAST, subjects=["s03", "s09"])
    assert res.betas["subject"].tolist() == ["s03"]
    assert ("s09", "no trials") in res.skipped
    teleop = fit_beta_trials(trials, ONE_STEP, dataclasses.replace(FAST, stage="teleop"))
    assert teleop.betas["n_trials"].eq(1).all()


def test_workers_give_identical_results() -> None:
    trials = rational_subjects([0.5, 1.0, 2.0], seed=4, n_training=2, n_steps=60, cfg=ONE_STEP)
    one = fit_beta_trials(trials, ONE_STEP, FAST, workers=1)
    two = fit_beta_trials(trials, ONE_STEP, FAST, workers=2)
    pd.testing.assert_frame_equal(one.betas, two.betas)
    pd.testing.assert_frame_equal(one.curves, two.curves)


def test_load_configs_routes_overrides(tmp_path: Path) -> None:
    toml = tmp_path / "study.toml"
    toml.write_text("[inference.rbii]\ndelta = 0.2\n[fit_beta]\ngrid_points = 11\n")
    cfg, rcfg = load_configs(toml, ["fit_beta.bootstrap=7", "rbii.kappa=0.4", "inference.rate=20"])
    assert (cfg.rbii.delta, cfg.rbii.kappa, cfg.rate) == (0.2, 0.4, 20.0)
    assert (rcfg.grid_points, rcfg.bootstrap) == (11, 7)


# -------------------------------------------------------------------------------- CLI end to end


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from sa_cli.replay import write_trials

    root = tmp_path_factory.mktemp("fitbeta") / "logs"
    trials = rational_subjects([0.6, 2.0, 5.0], seed=12, n_training=2, n_heldout=1, n_steps=120, cfg=ONE_STEP)
    for tr in trials:
        write_trials(root / f"{tr.trial_id}.mcap", [tr])
    return root


def test_cli_writes_betas_curves_compare_and_replay_reads_them(
    logs: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "betas.csv"
    args = ["fit-beta", str(logs), "--compare", "--set", "rbii.theta_window_s=0.1",
            "--set", "fit_beta.bootstrap=50", "--out", str(out), "--json", "--quiet"]
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 0
    summary = json.loads(capsys.readouterr().out)
    paths = output_paths(out, compare=True)
    for p in paths.values():
        assert p.exists(), p
    betas = pd.read_csv(out, dtype={"subject": str})
    assert list(betas.columns) == BETA_COLUMNS
    assert betas["subject"].tolist() == ["s01", "s02", "s03"]
    assert betas["n_trials"].eq(2).all() and betas["n_steps"].eq(240).all()
    assert (betas["ci_low"] <= betas["beta"]).all() and (betas["beta"] <= betas["ci_high"]).all()
    curves = pd.read_csv(paths["curves"], dtype={"subject": str})
    assert list(curves.columns) == ["subject", "beta", "logloss"] and len(curves) == 3 * 41
    # β* is at or below every grid point's loss (the refinement never loses to the grid)
    for row in betas.itertuples():
        assert row.logloss <= curves[curves.subject == row.subject]["logloss"].min() + 1e-12
    compare = pd.read_csv(paths["compare"], dtype={"subject": str})
    assert list(compare.columns) == COMPARE_COLUMNS
    assert summary["test"]["n"] == 3 and len(summary["subjects"]) == 3
    manifest = json.loads(paths["manifest"].read_text())
    assert manifest["config"]["fit_beta"]["bootstrap"] == 50 and len(manifest["inputs"]) == 9

    # the replay contract: `sa infer replay --betas` reads this file and uses each subject's β*
    from sa_cli.pipelines.replay import betas_for, read_betas
    from sa_cli.replay import load_many

    trials, _ = load_many([logs], use_cache=False)
    per_trial, warnings = betas_for(trials, read_betas(out), 1.0)
    assert not warnings
    expect = betas.set_index("subject")["beta"]
    np.testing.assert_allclose(per_trial, [expect[tr.info.subject] for tr in trials])

    # outputs are never overwritten without --force
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2
    assert "exists" in capsys.readouterr().err


def test_cli_bad_recording_is_listed_and_strict_fails(logs: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "broken.mcap"
    bad.write_bytes(b"not a recording")
    out = tmp_path / "b.csv"
    base = ["fit-beta", str(logs), str(bad), "--set", "fit_beta.bootstrap=0", "--out", str(out)]
    with pytest.raises(SystemExit) as exc:
        main(base)
    assert exc.value.code == 0 and out.exists()
    assert "broken.mcap" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main([*base, "--force", "--strict"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "broken.mcap" in err  # listed first, then the one line of every --strict (errors.PartialFailure)
    assert f"{out}: 1 of 10 recording(s) failed (--strict)" in " ".join(err.split())


def test_cli_help_has_an_example() -> None:
    from typer.testing import CliRunner

    from sa_cli.cli import app

    result = CliRunner().invoke(app, ["fit-beta", "--help"])
    assert result.exit_code == 0 and "Example:" in result.output
