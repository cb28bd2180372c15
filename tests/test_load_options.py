"""`LoadOptions`: one frozen, validated value for how recordings are read; the keyword form still works."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from sa_cli.errors import ConfigError
from sa_cli.outputs import sha256_file
from sa_cli.replay import LoadOptions, load_many, load_trials, write_trials
from sa_cli.replay.examples import example_trial
from sa_cli.replay.resample import ReplayConfig


def test_defaults_are_the_keyword_defaults() -> None:
    opts = LoadOptions()
    assert (opts.topic_map, opts.rate, opts.cache_dir, opts.use_cache) == ("auto", 10.0, None, True)
    assert (opts.command_timeout, opts.goals, opts.time_source) == (0.5, None, "header")
    assert opts.replay_config == ReplayConfig(rate=10.0, command_timeout=0.5, time_source="header")
    assert LoadOptions(rate=None).replay_config.rate == 0.0  # None keeps the pose stream's own times


@pytest.mark.parametrize(("field", "value", "words"), [
    ("rate", -1.0, "replay.rate"), ("rate", float("nan"), "replay.rate"), ("rate", "fast", "replay.rate"),
    ("command_timeout", 0.0, "command_timeout"), ("time_source", "wall", "time_source"), ("topic_map", 3, "topic_map"),
])  # fmt: skip
def test_bad_values_are_config_errors_when_made(field: str, value: object, words: str) -> None:
    with pytest.raises(ConfigError, match=words):
        LoadOptions(**{field: value})  # type: ignore[arg-type]  # deliberately wrong types are refused too
    with pytest.raises(ConfigError, match=words):
        LoadOptions().replace(**{field: value})  # type: ignore[misc]  # replace validates again


def test_frozen_and_not_both_forms() -> None:
    opts = LoadOptions(rate=5.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.rate = 20.0  # type: ignore[misc]  # frozen on purpose
    assert LoadOptions.of(opts) is opts and LoadOptions.of(None, rate=5.0) == opts
    with pytest.raises(TypeError, match="not both"):
        LoadOptions.of(opts, rate=5.0)


def test_options_and_keywords_read_the_same(tmp_path: Path) -> None:
    a = example_trial(25)
    p = write_trials(tmp_path / "a.mcap", [a])
    by_keywords = load_trials(p, topic_map="sa", rate=5.0, use_cache=False)
    by_options = load_trials(p, LoadOptions(topic_map="sa", rate=5.0, use_cache=False))
    assert len(by_options) == 1 and by_options[0].differences(by_keywords[0]) == []
    assert by_options[0].n_steps == by_keywords[0].n_steps < a.n_steps  # 5 Hz: the rate was applied
    many, failures = load_many([p], LoadOptions(topic_map="sa", rate=5.0, use_cache=False))
    assert failures == [] and many[0].differences(by_keywords[0]) == []


def test_load_many_hands_back_the_hashes_it_computed(tmp_path: Path) -> None:
    paths = [write_trials(tmp_path / f"{k}.mcap", [example_trial(10 + k)]) for k in range(2)]
    hashes: dict[Path, str] = {}
    load_many(paths, LoadOptions(cache_dir=tmp_path / "cache"), hashes=hashes)
    assert hashes == {Path(p): sha256_file(p) for p in paths}
    none: dict[Path, str] = {}
    load_many(paths, LoadOptions(use_cache=False), hashes=none)
    assert none == {}  # nothing hashed without the study cache
