"""The per-signal extractors of `topics.build_trials`, each on a hand-made decoded recording."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sa_cli.errors import SchemaError
from sa_cli.replay import topics as tp
from sa_cli.replay.codec import Ragged
from sa_cli.replay.reader import DecodedTopic, Recording, TopicInfo
from sa_cli.replay.resample import DuplicateTimestampWarning, ReplayConfig
from sa_cli.replay.trial import GoalChange, TrialInfo

S = 1_000_000_000


def _rec(*topics: DecodedTopic) -> Recording:
    infos = [TopicInfo(t.topic, t.msgtype, t.count, None, int(t.log_ns[0]), int(t.log_ns[-1])) for t in topics]
    return Recording(Path("/rec/S1_T2.mcap"), "mcap", {t.topic: t for t in topics}, infos)


def _pose(ns: list[int], x: list[float]) -> DecodedTopic:
    n = len(ns)
    cols = {"pose.position.x": np.array(x), "pose.position.y": np.zeros(n), "pose.position.z": np.zeros(n),
            "pose.orientation.x": np.zeros(n), "pose.orientation.y": np.zeros(n),
            "pose.orientation.z": np.zeros(n), "pose.orientation.w": np.ones(n)}
    return DecodedTopic("/sa/ee_pose", "geometry_msgs/msg/PoseStamped", np.array(ns, np.int64), cols)


def _source(*topics: DecodedTopic, rate: float = 10.0) -> tp.Source:
    tm = tp.load_topic_map("sa")
    rec = _rec(*topics)
    return tp.Source(rec, tm.resolve([i.topic for i in rec.infos]), ReplayConfig(rate=rate), tm)


def _clock(start: int, n: int) -> tp.Clock:
    return tp.Clock(start + np.arange(n, dtype=np.int64) * (S // 10), start, 1000, S // 2)


def test_segments_split_at_trial_markers_each_until_the_next() -> None:
    pose = _pose([1 * S, 2 * S, 3 * S, 9 * S], [0.0, 1.0, 2.0, 3.0])
    marks = DecodedTopic("/sa/trial", "sa_msgs/msg/TrialInfo", np.array([5 * S, 1 * S], np.int64), {
        "trial_id": np.array(["second", "first"], dtype=object), "subject": np.array(["S2", "S1"], dtype=object),
        "trial": np.array([2, 1]), "goal_names": [("a", "b"), ("a",)], "mode_names": [(), ("x", "y")],
    })
    src = _source(pose, marks)
    pts, px, _ = tp.pose_samples(src)
    segs = tp.segments(src, pts)
    # markers in time order; the first ends 1 ns before the next, the last at the last sample of pose or marker
    assert [(s.trial_id, s.start, s.end) for s in segs] == [("first", S, 5 * S - 1), ("second", 5 * S, 9 * S)]
    assert segs[0].info.subject == "S1" and segs[0].info.trial == 1 and segs[0].info.goal_names == ("a",)
    assert segs[0].mode_names == ("x", "y") and segs[1].info.goal_names == ("a", "b")
    np.testing.assert_array_equal(px[:, 0], [0.0, 1.0, 2.0, 3.0])


def test_pose_samples_sorted_deduplicated_and_required() -> None:
    with pytest.warns(DuplicateTimestampWarning, match="/sa/ee_pose: dropped 1 samples"):
        pts, px, pq = tp.pose_samples(_source(_pose([3 * S, 1 * S, 1 * S], [3.0, 1.0, 1.5])))
    assert pts.tolist() == [S, 3 * S]  # sorted; the later duplicate of t = 1 s dropped
    np.testing.assert_array_equal(px[:, 0], [1.0, 3.0])
    np.testing.assert_array_equal(pq, [[0, 0, 0, 1.0]] * 2)
    other = DecodedTopic("/sa/mode", "sa_msgs/msg/ControlMode", np.array([S], np.int64), {"index": np.array([0])})
    with pytest.raises(SchemaError, match="required topic /sa/ee_pose .* is missing"):
        tp.pose_samples(_source(other))


def test_mode_held_and_names_from_the_mode_messages() -> None:
    pose = _pose([0, 2 * S], [0.0, 1.0])
    mode = DecodedTopic("/sa/mode", "sa_msgs/msg/ControlMode", np.array([0, S // 4], np.int64), {
        "index": np.array([0, 2]), "name": np.array(["x", "roll"], dtype=object), "n_modes": np.array([3, 3]),
    })
    src = _source(pose, mode)
    seg = tp.Segment(0, 2 * S, TrialInfo(), "", ())
    got, names = tp.extract_mode(src, seg, _clock(0, 4))
    assert got.tolist() == [0, 0, 0, 2]  # held: the switch at 0.25 s shows from the 0.3 s step on
    assert names == ()  # index 1 never named: no complete list of names
    mode.cols["index"], mode.cols["name"] = np.array([0, 1, 2]), np.array(["x", "y", "z"], dtype=object)
    mode.log_ns = np.array([0, 1, 2], np.int64)
    assert tp.extract_mode(src, seg, _clock(0, 4))[1] == ("x", "y", "z")


def test_true_goal_follows_the_goal_changes() -> None:
    clock = _clock(7 * S, 11)  # 0 .. 1 s at 10 Hz
    changes = (GoalChange(0.45, "b", "c"), GoalChange(0.8, "c", "nowhere"))
    got = tp.true_goal(clock, ("a", "b", "c"), "b", changes)
    assert got.tolist() == [1] * 5 + [2] * 3 + [-1] * 3
    assert tp.true_goal(clock, ("a",), "", ()).tolist() == [-1] * 11


def test_assistance_belief_must_match_the_goals() -> None:
    pose = _pose([0, S], [0.0, 1.0])
    ns = np.array([0, S // 2], np.int64)
    asst = DecodedTopic("/sa/assistance", "sa_msgs/msg/Assistance", ns, {
        "alpha": np.array([0.2, np.nan]), "confidence": np.full(2, np.nan), "predicted_goal": np.array([-2, 1]),
        "belief": np.array([[0.5, 0.5], [0.1, 0.9]]),
    })
    src = _source(pose, asst)
    seg = tp.Segment(0, S, TrialInfo(), "", ())
    kw = tp.extract_assistance(src, seg, _clock(0, 11), np.zeros((2, 7)))
    np.testing.assert_array_equal(kw["alpha"], [0.2] * 5 + [np.nan] * 6)
    assert kw["confidence"] is None  # never logged
    assert np.asarray(kw["predicted_goal"]).tolist() == [-1] * 5 + [1] * 6  # "not recorded" -> -1 where mixed
    np.testing.assert_array_equal(np.asarray(kw["belief"])[[0, 5]], [[0.5, 0.5], [0.1, 0.9]])
    with pytest.raises(SchemaError, match="belief has 2 entries for 3 goals"):
        tp.extract_assistance(src, seg, _clock(0, 11), np.zeros((3, 7)))


def test_matrix_of_ragged_rows_equals_the_row_by_row_path() -> None:
    vals = np.arange(12, dtype=np.float32)
    even = Ragged(vals, np.array([0, 4, 8, 12]))
    np.testing.assert_array_equal(tp._matrix(even, 3, "x"), tp._matrix(list(even), 3, "x"))
    assert tp._matrix(even, 3, "x").dtype == np.float64
    uneven = Ragged(vals[:7], np.array([0, 4, 7]))
    with pytest.warns(UserWarning, match="rows of varying length, padded with NaN to 4"):
        got = tp._matrix(uneven, 2, "x")
    np.testing.assert_array_equal(got, [[0, 1, 2, 3], [4, 5, 6, np.nan]])
