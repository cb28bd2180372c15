"""`sa infer replay` writes the same bytes whichever way it reads: recording by recording without a cache, through
the study cache cold and warm, and (slow) with the recordings read on a dask LocalCluster. Every file of the run
directory is compared byte for byte; `manifest.json` as JSON without its command line (it names --out)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from sa_cli.pipelines.replay import replay
from sa_cli.sim.study import simulate_study


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("study") / "st"
    simulate_study(out, design="small", n_subjects=1, seed=3, workers=1)
    return out / "logs"


def _files(run: Path) -> dict[str, bytes]:
    return {str(p.relative_to(run)): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file()}


def assert_same_run(a: Path, b: Path) -> None:
    fa, fb = _files(a), _files(b)
    assert sorted(fa) == sorted(fb)
    for name, data in fa.items():
        if name == "manifest.json":
            ma, mb = json.loads(data), json.loads(fb[name])
            ma.pop("command"), mb.pop("command")
            assert ma == mb
        else:
            assert data == fb[name], name


def test_uncached_cold_and_warm_write_the_same_bytes(study: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    replay([study], tmp_path / "old", use_cache=False)
    replay([study], tmp_path / "cold", cache_dir=cache)
    replay([study], tmp_path / "warm", cache_dir=cache)
    assert {"beliefs.parquet", "predictions.parquet", "trials.parquet", "summary.json"} <= set(_files(tmp_path / "old"))
    assert_same_run(tmp_path / "old", tmp_path / "cold")
    assert_same_run(tmp_path / "old", tmp_path / "warm")
    # the manifest's hashes (taken once, while reading, on the cached paths) are the recordings' own
    from sa_cli.outputs import sha256_file

    inputs = json.loads((tmp_path / "warm" / "manifest.json").read_text())["inputs"]
    assert inputs and all(i["sha256"] == sha256_file(i["path"]) for i in inputs)


def test_written_tables_are_the_bytes_of_the_dataframes_to_parquet(study: Path, tmp_path: Path) -> None:
    """The run's Parquet files, written from Arrow tables, are what ``DataFrame.to_parquet`` of the tables of
    `replay_tables` writes; and the summary is `summarize` of those predictions."""
    from sa_cli.algorithms.inference import InferenceConfig
    from sa_cli.outputs import write_table
    from sa_cli.pipelines.replay import replay_tables, summarize
    from sa_cli.replay import load_many

    result = replay([study], tmp_path / "run", use_cache=False)
    trials, _ = load_many(study, use_cache=False)
    cfg = InferenceConfig()
    beliefs, predictions = replay_tables(trials, cfg, None, np.full(len(trials), cfg.rbii.beta))
    assert predictions["p_true"].isna().any()  # amnesic has no probabilities: NaN, stored as null
    for name, df in (("beliefs", beliefs), ("predictions", predictions)):
        write_table(df, tmp_path / f"{name}.parquet")
        assert (tmp_path / f"{name}.parquet").read_bytes() == (tmp_path / "run" / f"{name}.parquet").read_bytes()
    assert json.dumps(summarize(predictions)) == json.dumps(result.summary)
    assert pq.read_table(tmp_path / "run" / "predictions.parquet").column("p_true").null_count > 0


@pytest.mark.slow
def test_dask_local_cluster_writes_the_same_bytes(study: Path, tmp_path: Path) -> None:
    pytest.importorskip("distributed")
    from sa_cli.parallel import ExecutorConfig

    replay([study], tmp_path / "here", cache_dir=tmp_path / "c1")
    replay([study], tmp_path / "dask", cache_dir=tmp_path / "c2", executor=ExecutorConfig(kind="dask", workers=2))
    assert_same_run(tmp_path / "here", tmp_path / "dask")
