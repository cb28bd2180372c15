"""A metric lives in one place (grep level): the 0.3 confidence threshold, completion time, mode switches,
path length, goal padding and the blending step (eq. 6.11) are each defined once in sa_cli and used
everywhere else; and every user of them agrees with the definition."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

import sa_cli
from sa_cli.algorithms import blending
from sa_cli.algorithms.inference import InferenceConfig
from sa_cli.replay.trial import TrialEvent
from sa_cli.stats import metrics

ROOT = Path(sa_cli.__file__).parent


def _grep(pattern: str, under: str = "") -> list[str]:
    rx = re.compile(pattern)
    hits = []
    for path in sorted((ROOT / under).rglob("*.py")):
        for k, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if rx.search(line):
                hits.append(f"{path.relative_to(ROOT)}:{k}")
    return hits


def test_confidence_threshold_defined_once():
    # the value 0.3 is written once, in the leaf module both the inference option and the statistics read (stats
    # does not import the algorithms: #18 layers), and the two agree
    hits = _grep(r"(?i)confidence_threshold\s*(:[^=]*)?=\s*0\.3\b")
    assert [h.split(":")[0] for h in hits] == ["data.py"]
    assert metrics.CONFIDENCE_THRESHOLD == InferenceConfig().confidence_threshold == 0.3
    # nobody compares a confidence to a literal threshold of their own
    assert _grep(r"(?i)conf\w*\s*[<>]=?\s*0\.\d") == []
    # the labels are computed in one function, used by replay and the statistics
    assert [h.split(":")[0] for h in _grep(r"def step_labels\(")] == ["stats/metrics.py"]
    assert _grep(r"step_label_names\(", "pipelines") != []
    # "is this method probabilistic" comes from the methods themselves, not a list of names
    assert _grep(r"""\{\s*["']amnesic["']\s*\}""") == []


def test_completion_time_defined_once():
    # the goal_reached event is read (turned into a completion time) in one function
    readers = [h.split(":")[0] for h in _grep(r"""kind\s*==\s*["']goal_reached["']""")]
    assert readers == ["stats/metrics.py"]
    assert len(_grep(r"def completion_time\(")) == 1
    tr = type("T", (), {"t": np.array([2.0, 3.0, 4.0, 9.0]), "events": [TrialEvent(7.5, "goal_reached", 0),
                                                                         TrialEvent(8.0, "goal_reached", 0)]})()
    assert metrics.completion_time(tr) == 5.5  # from the first step to the first goal_reached
    tr.events = []
    assert metrics.completion_time(tr) == 7.0  # never reached: the trial's duration


def test_mode_switches_path_length_padding_and_blending_defined_once():
    # counted outside the reader layer (sa_cli/replay cannot import the statistics) only in stats/metrics.py
    switch_rx = r"np\.diff\([^)]*mode|mode\[1:\]\s*!=\s*\w*\.?mode\[:-1\]"
    assert [h for h in _grep(switch_rx) if not h.startswith("replay/")] == [
        h for h in _grep(switch_rx) if h.startswith("stats/metrics.py")]
    length_rx = r"norm\(np\.diff\("
    for under in ("pipelines", "sim", "stats", "report", "commands"):
        assert [h.split(":")[0] for h in _grep(length_rx, under)] in ([], ["stats/metrics.py"]), under
    # goal padding (identity-quaternion padding goals) and u = (1 − α) u_h + α u_r: once each, in blending.py
    assert [h.split(":")[0] for h in _grep(r"\[\.\.\., 6\]\s*=\s*1")] == ["algorithms/blending.py"]
    assert [h.split(":")[0] for h in _grep(r"\(1(\.0)?\s*-\s*a\w*\)[^\n]*\*")] == ["algorithms/blending.py"]
    assert metrics.mode_switches(np.array([0, 0, 1, 1, 2, 0])) == 3 and metrics.mode_switches(np.array([4])) == 0
    assert metrics.path_length(np.array([[0, 0, 0], [3, 4, 0], [3, 4, 1.0]])) == 6.0
    goals, mask = blending.pad_goals([np.ones((1, 7)), np.full((3, 7), 2.0)])
    assert goals.shape == (2, 3, 7) and mask.tolist() == [[True, False, False], [True, True, True]]
    assert goals[0, 1].tolist() == [0, 0, 0, 0, 0, 0, 1.0]
    u, a = blending.assisted_command(np.ones((2, 6)), np.zeros((2, 6)), np.array([0.5, 0.7]), np.array([True, False]))
    assert a.tolist() == [0.5, 0.0] and u[:, 0].tolist() == [0.5, 1.0]
