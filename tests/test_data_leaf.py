"""`sa_cli.data` is a leaf: importing the data contracts pulls in no reader/writer stack and no scipy."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

HEAVY = ("pandas", "pyarrow", "mcap", "rosbags", "scipy", "matplotlib", "pybullet")


def _imported_after(code: str) -> list[str]:
    """Top-level packages of `HEAVY` in sys.modules after running `code` in a fresh interpreter."""
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}})))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    loaded = set(json.loads(out.stdout.strip().splitlines()[-1]))
    return sorted(loaded & set(HEAVY))


def test_data_module_imports_no_heavy_package() -> None:
    assert _imported_after("import sa_cli.data") == []
    # the old homes of `Trial` and the replay package itself stay as light
    assert _imported_after("from sa_cli.replay.trial import Trial, TrialInfo") == []
    assert _imported_after("from sa_cli.replay import Trial") == []


def test_replay_package_still_gives_the_stack_lazily() -> None:
    from sa_cli.replay import load_trials, write_trials

    assert (load_trials.__module__, write_trials.__module__) == ("sa_cli.replay.load", "sa_cli.replay.writer")


def test_old_names_are_the_same_objects() -> None:
    import sa_cli.data as data
    from sa_cli.algorithms.perception.cloud import Cloud
    from sa_cli.replay import Trial as ReplayTrial
    from sa_cli.replay.trial import GoalChange, HumanPrediction, Trial, TrialEvent, TrialInfo

    assert (Trial, TrialInfo, TrialEvent, GoalChange, HumanPrediction, Cloud, ReplayTrial) == (
        data.Trial, data.TrialInfo, data.TrialEvent, data.GoalChange, data.HumanPrediction, data.Cloud, data.Trial
    )
    cloud = data.Cloud(xyz=np.arange(12.0).reshape(4, 3), original_index=np.arange(4), shape=(2, 2))
    assert cloud.organized and len(cloud.subset([1, 3])) == 2
    assert cloud.grid(np.array([1.0, 2.0, 3.0, 4.0])).tolist() == [[1.0, 2.0], [3.0, 4.0]]
