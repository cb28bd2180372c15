"""`sa infer replay` of a small simulated study: the uncached path, the study cache cold and warm, and the
summary from whole-column aggregations all give the same run directory."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sa_cli.pipelines.replay import LABELS, replay, summarize
from sa_cli.sim.study import simulate_study

TABLES = ("trials", "beliefs", "predictions")


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("study") / "st"
    simulate_study(out, design="small", n_subjects=1, seed=5, workers=1)
    return out / "logs"


def _same_run(a: Path, b: Path) -> None:
    for name in TABLES:
        pd.testing.assert_frame_equal(pd.read_parquet(a / f"{name}.parquet"), pd.read_parquet(b / f"{name}.parquet"))
    assert (a / "summary.json").read_text() == (b / "summary.json").read_text()


def test_uncached_cold_and_warm_study_cache_give_identical_run_directories(study: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    replay([study], tmp_path / "uncached", use_cache=False)
    replay([study], tmp_path / "cold", cache_dir=cache)
    shards = sorted((cache / "trials").rglob("shard-*.arrow"))
    assert len(shards) == 1 and not (cache / "decode").exists()  # one dataset, no per-recording entries
    replay([study], tmp_path / "warm", cache_dir=cache)
    assert sorted((cache / "trials").rglob("shard-*.arrow")) == shards  # nothing new to write
    _same_run(tmp_path / "uncached", tmp_path / "cold")
    _same_run(tmp_path / "uncached", tmp_path / "warm")


def _summarize_by_apply(predictions: pd.DataFrame) -> dict[str, dict[str, float]]:
    """The summary as first written (groupby.apply per trial), the reference for the vectorized one."""
    out = {}
    for method, df in predictions.groupby("method", sort=False):
        known = df[df["true_goal"] >= 0]
        per_trial = known.groupby("trial_id")
        shares = {lab: float(per_trial["label"].apply(lambda s, lab=lab: (s == lab).mean()).mean() * 100)
                  for lab in LABELS}  # fmt: skip
        last = df.sort_values("step").groupby("trial_id").tail(1)
        last = last[last["true_goal"] >= 0]
        out[str(method)] = {
            **{f"pct_{lab}": shares[lab] for lab in LABELS},
            "mean_logloss": float(per_trial["logloss"].mean().mean()),
            "pct_final_correct": float((last["pred_goal"] == last["true_goal"]).mean() * 100),
        }
    return out


def test_vectorized_summary_equals_the_per_trial_apply(study: Path, tmp_path: Path) -> None:
    replay([study], tmp_path / "run", use_cache=False)
    pred = pd.read_parquet(tmp_path / "run" / "predictions.parquet")
    # unknown true goals in some trials, and a trial whose steps are shuffled: neither changes the summary
    pred.loc[pred.index[::7], "true_goal"] = -1
    pred = pred.sample(frac=1.0, random_state=0).reset_index(drop=True)
    ref, got = _summarize_by_apply(pred), summarize(pred)
    assert list(got) == list(ref)
    for method, values in ref.items():
        for key, value in values.items():
            assert got[method][key] == value or (np.isnan(value) and np.isnan(got[method][key])), (method, key)
    assert json.loads(json.dumps(got)) == json.loads(json.dumps(summarize(pred.iloc[::-1])))


@pytest.mark.slow
def test_replay_on_a_dask_local_cluster_writes_the_same_run(study: Path, tmp_path: Path) -> None:
    """`sa infer replay --executor dask` (a LocalCluster on loopback) reads the recordings elsewhere; same run."""
    pytest.importorskip("distributed")
    from sa_cli.cli import main

    def sa(*args: str) -> None:
        with pytest.raises(SystemExit) as exc:
            main(["-q", *args])
        assert exc.value.code in (0, None), args

    sa("infer", "replay", str(study), "--out", str(tmp_path / "here"), "--cache", str(tmp_path / "c1"))
    sa("infer", "replay", str(study), "--out", str(tmp_path / "dask"), "--cache", str(tmp_path / "c2"),
       "--executor", "dask", "--workers", "2")
    _same_run(tmp_path / "here", tmp_path / "dask")


def test_batches_of_similar_length_give_the_one_batch_tables_bit_for_bit(study: Path, tmp_path: Path) -> None:
    from sa_cli.algorithms.inference import InferenceConfig
    from sa_cli.pipelines.replay import _length_buckets, replay_tables, replay_trials
    from sa_cli.replay import load_many

    trials, _ = load_many(study, use_cache=False)
    n = np.array([t.n_steps for t in trials])
    buckets = _length_buckets(n, min_size=4)
    assert len(buckets) > 1 and sorted(np.concatenate(buckets).tolist()) == list(range(len(trials)))
    cfg = InferenceConfig()
    betas = np.linspace(1.0, 6.0, len(trials))
    bel1, pred1, _, _ = replay_trials(trials, cfg, None, betas)
    bel2, pred2 = replay_tables(trials, cfg, None, betas, min_bucket=4)
    for a, b in ((bel1, bel2), (pred1, pred2)):
        assert list(a.columns) == list(b.columns) and a.index.equals(b.index)
        for col in a.columns:
            x, y = a[col].to_numpy(), b[col].to_numpy()
            assert a[col].dtype == b[col].dtype, col
            assert np.array_equal(x, y, equal_nan=True) if x.dtype.kind == "f" else (x == y).all(), col
