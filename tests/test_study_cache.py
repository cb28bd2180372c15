"""The study-level cache: one Arrow dataset per reading context, rows keyed by the recordings' content hashes."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from sa_cli.replay import load as load_mod
from sa_cli.replay import load_many, write_trials
from sa_cli.replay.cache import StudyCache
from sa_cli.replay.examples import example_trial


@pytest.fixture
def logs(tmp_path: Path) -> Path:
    folder = tmp_path / "logs"
    folder.mkdir()
    for k in range(4):
        write_trials(folder / f"r{k}.mcap", [example_trial(20 + k, seed=k, trial_id=f"T{k}")])
    return folder


def _shards(cache: Path) -> list[Path]:
    return sorted((cache / "trials").rglob("shard-*.arrow"))


def test_warm_read_opens_the_dataset_and_reads_no_recording(logs: Path, tmp_path: Path, monkeypatch) -> None:
    cache = tmp_path / "cache"
    cold, failures = load_many(logs, cache_dir=cache)
    assert not failures and len(_shards(cache)) == 1

    def no_decoding(*args: object, **kwargs: object) -> None:
        raise AssertionError("a recording was read although the study cache holds it")

    monkeypatch.setattr(load_mod, "load_trials", no_decoding)
    warm, failures = load_many(logs, cache_dir=cache)
    assert not failures
    assert [t.trial_id for t in warm] == ["T0", "T1", "T2", "T3"]
    for a, b in zip(cold, warm, strict=True):
        assert a.differences(b, atol=0) == [] and a.source == b.source


def test_changed_recording_invalidates_only_its_row(logs: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    load_many(logs, cache_dir=cache)
    write_trials(logs / "r2.mcap", [example_trial(33, seed=9, trial_id="T2b")], force=True)
    read: list[Path] = []
    real = load_mod.load_trials

    def spy(path: Path, **kwargs: object) -> object:
        read.append(Path(path))
        return real(path, **kwargs)

    load_mod.load_trials = spy  # type: ignore[assignment]
    try:
        trials, _ = load_many(logs, cache_dir=cache)
    finally:
        load_mod.load_trials = real
    assert read == [logs / "r2.mcap"]
    assert [t.trial_id for t in trials] == ["T0", "T1", "T2b", "T3"] and trials[2].n_steps > 0
    assert len(_shards(cache)) == 2  # the new row in a shard of its own; the others untouched


def test_moved_study_hits_and_reports_its_new_paths(logs: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    load_many(logs, cache_dir=cache)
    moved = tmp_path / "moved"
    shutil.copytree(logs, moved)
    ctx = next((cache / "trials").iterdir()).name
    store = StudyCache(cache, ctx)
    assert len(store.rows) == 4
    trials, _ = load_many(moved, cache_dir=cache)
    assert {Path(t.source).parent for t in trials} == {moved}
    assert len(_shards(cache)) == 1


def test_other_settings_are_another_dataset_and_damage_is_a_miss(logs: Path, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    a, _ = load_many(logs, cache_dir=cache)
    b, _ = load_many(logs, cache_dir=cache, rate=5.0)
    assert len(list((cache / "trials").iterdir())) == 2 and b[0].n_steps < a[0].n_steps
    for shard in _shards(cache):
        shard.write_bytes(b"not arrow")
    with pytest.warns(UserWarning, match="study cache shard"):
        again, failures = load_many(logs, cache_dir=cache)
    assert not failures and [t.differences(u, atol=0) for t, u in zip(a, again, strict=True)] == [[]] * 4


def test_many_shards_are_merged(logs: Path, tmp_path: Path, monkeypatch) -> None:
    cache = tmp_path / "cache"
    monkeypatch.setattr("sa_cli.replay.cache.MAX_SHARDS", 2)
    for k in range(4):
        load_many([logs / f"r{k}.mcap"], cache_dir=cache)
    assert len(_shards(cache)) <= 2
    trials, _ = load_many(logs, cache_dir=cache)
    assert [t.trial_id for t in trials] == ["T0", "T1", "T2", "T3"]
