"""Study descriptions: validation (one line naming the file, the key and what was expected), the JSON
schema, segmentation by markers / tables, problems listed and skipped, metric kinds and NASA-TLX by hand."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sa_cli.cli import main
from sa_cli.errors import ConfigError
from sa_cli.replay.examples import example_trial
from sa_cli.replay.trial import TrialEvent
from sa_cli.replay.writer import write_trials
from sa_cli.study.segment import SegmentError, assign_ids, pair_markers

ROOT = Path(__file__).resolve().parents[1]

BASE = """
[study]
root = "data"
[sessions]
glob = "*.mcap"
pattern = "{subject}_{condition}.mcap"
[trials]
split = "markers"
marker_topic = "/sa/event"
marker_field = "kind"
restart = "restart"
id_topic = "/sa/trial"
id_field = "trial_id"
configs = "configs.csv"
config_key = "trial_id"
[metrics.time_s]
kind = "duration"
[metrics.to_goal]
kind = "distance"
topic = "/sa/ee_pose"
fields = ["pose.position.x", "pose.position.y"]
to = "goal"
norm = "euclidean"
[metrics.closes]
kind = "count"
topic = "/sa/event"
field = "kind"
equals = "grasp_closed"
[design]
within = ["condition"]
"""


def _trial(tid: str, start_ns: int, kinds: list[str], n: int = 30, seed: int = 0):
    tr = example_trial(n, seed=seed, full=False, trial_id=tid, start_ns=start_ns)
    t_end = float(tr.t[-1])
    times = np.linspace(0.0, t_end, len(kinds))
    return dataclasses.replace(tr, events=tuple(TrialEvent(float(t), k) for t, k in zip(times, kinds, strict=True)))


@pytest.fixture
def marker_study(tmp_path: Path) -> Path:
    data = tmp_path / "data"
    data.mkdir()
    s0 = 1_700_000_000_000_000_000
    # S1 a: three trials; the second is restarted once (its first start is discarded)
    a = [_trial("T1", s0, ["start", "grasp_closed", "end"]), _trial("T2", s0 + 10**10, ["start", "restart", "start",
                                                                                       "end"], seed=1),
         _trial("T3", s0 + 2 * 10**10, ["start", "grasp_closed", "grasp_closed", "end"], seed=2)]
    write_trials(data / "S1_a.mcap", a)
    # S1 b: trial T9 has no configuration → listed and skipped
    write_trials(data / "S1_b.mcap", [_trial("T1", s0, ["start", "end"], seed=3),
                                      _trial("T9", s0 + 10**10, ["start", "end"], seed=4)])
    # S2 a: a start that is never ended → the session's markers do not pair
    write_trials(data / "S2_a.mcap", [_trial("T1", s0, ["start", "end"], seed=5),
                                      _trial("T2", s0 + 10**10, ["start"], seed=6)])
    write_trials(data / "S2_b.mcap", [_trial("T2", s0, ["start", "end"], seed=7)])
    pd.DataFrame({"trial_id": ["T1", "T2", "T3"], "goal": ["[0.1, 0.2]", "[0.0, 0.0]", "[1.0, -1.0]"]}).to_csv(
        data / "configs.csv", index=False)
    (tmp_path / "study.toml").write_text(BASE)
    return tmp_path


def test_markers_restart_configs_and_problems(marker_study: Path) -> None:
    from sa_cli.pipelines.study import load, study_trials
    from sa_cli.replay.reader import decode_recording

    st = load(marker_study / "study.toml")
    data = study_trials(st)
    t = data.trials
    problems = "\n".join(f"{p}: {m}" for p, m in data.problems)
    assert "S2_a.mcap: start at" in problems and "never ended; session skipped" in problems
    assert "S1_b.mcap: trial 2 (id T9): configuration id not in the configuration table; trial skipped" in problems
    assert "S1_a.mcap: 1 start(s) discarded by a 'restart' marker" in problems
    assert sorted(zip(t.session, t.trial_id, strict=True)) == [("S1_a.mcap", "T1"), ("S1_a.mcap", "T2"),
                                                             ("S1_a.mcap", "T3"), ("S1_b.mcap", "T1"),
                                                             ("S2_b.mcap", "T2")]
    rec = decode_recording(marker_study / "data" / "S1_a.mcap")
    ev = rec.topics["/sa/event"]
    kinds = list(ev.cols["kind"])
    ns = ev.log_ns
    row = t[(t.session == "S1_a.mcap") & (t.trial_id == "T2")].iloc[0]
    # the restarted trial runs from the second start to its end
    starts = [n for n, k in zip(ns, kinds, strict=True) if k == "start"]
    ends = [n for n, k in zip(ns, kinds, strict=True) if k == "end"]
    assert row["time_s"] == pytest.approx((ends[1] - starts[2]) / 1e9)
    assert list(t.loc[t.session == "S1_a.mcap", "closes"]) == [1.0, 0.0, 2.0]
    # distance: last pose in the trial to the configuration's goal (Euclidean over x, y)
    pose = rec.topics["/sa/ee_pose"]
    inside = (pose.log_ns >= starts[3]) & (pose.log_ns <= ends[2])
    k = np.flatnonzero(inside)[-1]
    d = np.hypot(pose.cols["pose.position.x"][k] - 1.0, pose.cols["pose.position.y"][k] + 1.0)
    assert t[(t.session == "S1_a.mcap") & (t.trial_id == "T3")]["to_goal"].iloc[0] == pytest.approx(d)


def test_check_exit_1_lists_problems_and_empty_cells(marker_study: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as ex:
        main(["study", "check", str(marker_study / "study.toml"), "--workers", "1"])
    assert ex.value.code == 1
    out = capsys.readouterr().out
    assert "4 session(s)" in out and "S2_a.mcap: 0 trial(s)  SKIPPED" in out
    assert "subject S2: no trials in cell condition=a" in out


def test_windows_table_split(marker_study: Path) -> None:
    from sa_cli.pipelines.study import load, study_trials

    text = BASE.replace('split = "markers"', 'split = "table"\nwindows = "windows.csv"').replace(
        'id_topic = "/sa/trial"\n', "").replace('configs = "configs.csv"\nconfig_key = "trial_id"\n', "")
    text = text.replace(text[text.index("[metrics.to_goal]"):text.index("[metrics.closes]")], "")
    (marker_study / "win.toml").write_text(text)
    pd.DataFrame({"session": ["S2_b.mcap", "S2_b.mcap"], "start_s": [0.5, 1.0], "end_s": [1.5, 2.9],
                  "trial_id": ["w1", "w2"]}).to_csv(marker_study / "data" / "windows.csv", index=False)
    data = study_trials(load(marker_study / "win.toml"))
    t = data.trials
    assert list(t["trial_id"]) == ["w1", "w2"] and list(t["time_s"]) == pytest.approx([1.0, 1.9])
    assert any("no windows for 'S1_a.mcap'" in m for _, m in data.problems)


@pytest.mark.parametrize(("edit", "expected"), [
    (('glob = "*.mcap"', 'globb = "*.mcap"'), "unknown key sessions.globb (expected one of: glob, pattern, values)"),
    (('glob = "*.mcap"', "glob = 3"), "sessions.glob: expected a string, got 3"),
    (('[metrics.time_s]\nkind = "duration"', '[metrics.time_s]\nkind = "path_length"'),
     "metrics.time_s.kind: metric 'time_s' needs kind 'path_length', which no built-in kind offers"),
    (('configs = "configs.csv"\n', ""), "metrics.to_goal: metric 'to_goal' measures to the configuration field "
                                        "'goal', but no configuration table is given"),
    (('within = ["condition"]', 'within = ["cond"]'), "design.within: 'cond' is not a field of sessions.pattern"),
    (('pattern = "{subject}_{condition}.mcap"', 'pattern = "{subject}-{condition}.mcap"'),
     "sessions.pattern: '{subject}-{condition}.mcap' matched none of the 4 path(s)"),
    (('glob = "*.mcap"', 'glob = "*.bag"'), "sessions.glob: '*.bag' matched nothing under"),
    (('root = "data"', 'root = "nowhere"'), "study.root:"),
    (('norm = "euclidean"', 'norm = "chebyshev"'), "metrics.to_goal.norm: 'chebyshev' is not one of"),
    (("[design]", "[desgin]"), "unknown key desgin (expected one of: study, sessions, trials, metrics"),
])
def test_bad_study_file_is_one_line_exit_2(marker_study: Path, capsys: pytest.CaptureFixture[str],
                                           edit: tuple[str, str], expected: str) -> None:
    path = marker_study / "bad.toml"
    assert edit[0] in BASE
    path.write_text(BASE.replace(edit[0], edit[1], 1))
    with pytest.raises(SystemExit) as ex:
        main(["study", "check", str(path), "-q"])
    assert ex.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert str(path) in err and expected in err, err


def test_shipped_study_files_validate_against_the_schema() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    from sa_cli.study.spec import parse_study

    schema = json.loads((ROOT / "data" / "schemas" / "study.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    from tests.test_study_mcap import STUDY as MCAP_STUDY

    docs = [tomllib.loads(p.read_text()) for p in sorted((ROOT / "data" / "studies").glob("*.toml"))]
    docs += [tomllib.loads(BASE), tomllib.loads(MCAP_STUDY)]
    assert len(docs) >= 3
    for doc in docs:
        jsonschema.validate(doc, schema)
        parse_study(doc, ROOT / "x.toml")  # and sa accepts it
    # both reject an unknown key
    bad = tomllib.loads(BASE)
    bad["sessions"]["globb"] = "x"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)
    with pytest.raises(ConfigError, match="unknown key sessions.globb"):
        parse_study(bad, ROOT / "x.toml")


def test_pair_markers_by_hand() -> None:
    ns = np.array([10, 20, 30, 40, 50, 60])
    assert pair_markers(ns, ["start", "end", "start", "restart", "start", "end"], "start", "end", "restart") == (
        [(10, 20), (50, 60)], 1)
    with pytest.raises(SegmentError, match="end at 0.000 s without a start"):
        pair_markers(np.array([0]), ["end"], "start", "end")
    with pytest.raises(SegmentError, match="while the start"):
        pair_markers(np.array([0, 1]), ['start', "start"], "start", "end")
    assert assign_ids([(10, 20), (50, 60)], np.array([5, 45]), [34.0, 7], "order") == ["34", "7"]
    assert assign_ids([(10, 20), (50, 60)], np.array([5, 8, 45]), ["a", "b", "c"], "before_start") == ["b", "c"]
    with pytest.raises(SegmentError, match="3 trial id"):
        assign_ids([(10, 20), (50, 60)], np.array([5, 8, 45]), ["a", "b", "c"], "order")


def test_matches_across_recorder_spellings() -> None:
    from sa_cli.study.metrics import matches

    assert list(matches(np.array([True, False]), True)) == [True, False]
    assert list(matches(np.array(["True", "false", "1"], dtype=object), True)) == [True, False, True]
    assert list(matches(np.array([" user", "service"], dtype=object), "user")) == [True, False]
    assert list(matches(np.array([1, 2, 2]), 2.0)) == [False, True, True]


def test_tlx_raw_weighted_and_pairs_by_hand() -> None:
    from sa_cli.stats.questionnaire import TLX_LABELS, TLX_SCALES, likert_scores, tlx_scores

    pairs = [(a, b) for i, a in enumerate(TLX_SCALES) for b in TLX_SCALES[i + 1:]]
    cols = [f"P{i + 1}" for i in range(15)]
    # response 0 always picks the first of the pair; response 1 the second, except the last pair
    # (temporal/... ) answered like response 0 — so one column is answered the same by both: its pair is the
    # one no other column covers.
    rows = []
    for r in range(2):
        ans = {}
        for c, (a, b) in zip(cols, pairs, strict=True):
            pick = a if r == 0 or c == "P15" else b
            ans[c] = TLX_LABELS[pick] + "\n\nsome description"
        rows.append(ans)
    df = pd.DataFrame(rows)
    ratings = {s: f"{s}_1" for s in TLX_SCALES}
    for i, s in enumerate(TLX_SCALES):
        df[f"{s}_1"] = [str(10 * (i + 1)), str(100 - 10 * i)]
    df.loc[1, "effort_1"] = ""  # an untouched slider
    out, found, notes = tlx_scores(df, ratings, cols, TLX_LABELS)
    assert found == dict(zip(cols, pairs, strict=True))
    # weights of response 0: mental wins its 5 pairs, physical 4, temporal 3, performance 2, effort 1, frustration 0
    w0 = out.loc[0, [f"w_{s}" for s in TLX_SCALES]].to_numpy()
    assert list(w0) == [5, 4, 3, 2, 1, 0]
    r0 = np.array([10, 20, 30, 40, 50, 60], float)
    assert out.loc[0, "tlx_raw"] == pytest.approx(r0.mean())
    assert out.loc[0, "tlx_weighted"] == pytest.approx((w0 * r0).sum() / 15)
    assert np.isnan(out.loc[1, "tlx_raw"]) and np.isnan(out.loc[1, "tlx_weighted"])
    assert "1 response(s) with empty TLX ratings" in notes[0] and "2 (effort_1)" in notes[0]
    zero, _, _ = tlx_scores(df, ratings, cols, TLX_LABELS, empty="zero")
    assert zero.loc[1, "tlx_raw"] == pytest.approx((100 + 90 + 80 + 70 + 0 + 50) / 6)
    lk, notes = likert_scores(pd.DataFrame({"Q1": ["Agree", " strongly disagree", "", "Maybe"]}), ["Q1"],
                              ["Strongly Disagree", "Disagree", "Neutral", "Agree", "Strongly Agree"])
    assert lk["Q1"].tolist()[:2] == [4.0, 1.0] and lk["Q1"].isna().tolist()[2:] == [True, True]
    assert "'Maybe' is not on the scale" in notes[0]


def test_value_maps_and_a_metric_whose_topic_is_missing(marker_study: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from sa_cli.pipelines.study import load, study_trials

    text = BASE.replace('pattern = "{subject}_{condition}.mcap"',
                        'pattern = "{subject}_{condition}.mcap"\nvalues.condition = { a = "assisted", b = "manual" }')
    (marker_study / "maps.toml").write_text(text)
    t = study_trials(load(marker_study / "maps.toml")).trials
    assert set(t["condition"]) == {"assisted", "manual"}
    # a value the map does not know makes that session a problem (listed), not a silent drop
    (marker_study / "maps2.toml").write_text(text.replace(', b = "manual"', ""))
    data = study_trials(load(marker_study / "maps2.toml"))
    assert set(data.trials["condition"]) == {"assisted"}
    assert sum("condition 'b' is not in sessions.values.condition" in m for _, m in data.problems) == 2
    # a metric on a topic no session has: every session is a problem naming the metric; analyze is exit 2
    (marker_study / "nope.toml").write_text(BASE + '\n[metrics.pressure]\nkind = "final"\ntopic = "/nope"\n'
                                                   'field = "x"\n')
    with pytest.raises(SystemExit) as ex:
        main(["study", "analyze", str(marker_study / "nope.toml"), "--out", str(marker_study / "run"), "-q"])
    assert ex.value.code == 2
    err = capsys.readouterr().err
    assert "no trials found" in err and "metric 'pressure' needs topic '/nope'" in err
    assert not (marker_study / "run").exists()


def test_a_factor_read_from_the_recording_per_trial(tmp_path: Path) -> None:
    """Several trials per recording; the assistance of each trial from its /sa/trial message (trials.factors)."""
    from sa_cli.pipelines.study import load, study_trials

    data = tmp_path / "data"
    data.mkdir()
    s0 = 1_700_000_000_000_000_000
    plan = {"S1": ["none", "rbii2", "none", "rbii2"], "S2": ["rbii2", "none", "rbii2", "none"],
            "S3": ["none", "rbii2", "bogus", "rbii2"]}
    for subject, levels in plan.items():
        trials = []
        for i, lv in enumerate(levels):
            tr = _trial(f"{subject}_{i}", s0 + i * 10**10, ["start", "end"], n=20 + 5 * i, seed=i)
            trials.append(dataclasses.replace(tr, info=dataclasses.replace(tr.info, assistance=lv)))
        write_trials(data / f"{subject}.mcap", trials)
    (tmp_path / "study.toml").write_text('''
[study]
root = "data"
[sessions]
glob = "*.mcap"
pattern = "{subject}.mcap"
[trials]
split = "markers"
marker_topic = "/sa/event"
marker_field = "kind"
id_topic = "/sa/trial"
id_field = "trial_id"
factors.assistance = { topic = "/sa/trial", field = "assistance", values = { none = "teleop", rbii2 = "shared" } }
[metrics.time_s]
kind = "duration"
[design]
within = ["assistance"]
levels = { assistance = ["teleop", "shared"] }
''')
    st = load(tmp_path / "study.toml")
    res = study_trials(st)
    t = res.trials
    assert list(t.columns[:5]) == ["subject", "assistance", "trial", "trial_id", "session"]
    assert len(t) == 11  # S3's third trial has an unmapped level: listed and skipped
    assert [m for _, m in res.problems] == [
        "trial 3: assistance 'bogus' is not in trials.factors.assistance.values; trial skipped"]
    expect = {f"{s}_{i}": {"none": "teleop", "rbii2": "shared"}[lv] for s, lv_ in plan.items()
              for i, lv in enumerate(lv_) if lv != "bogus"}
    assert dict(zip(t["trial_id"], t["assistance"], strict=True)) == expect
    # a design factor that is neither a path field nor a trial factor is one clear line
    with pytest.raises(ConfigError, match="design.within: 'mode' is not a field of sessions.pattern or "
                                          "trials.factors"):
        from sa_cli.study.spec import parse_study

        doc = tomllib.loads((tmp_path / "study.toml").read_text())
        doc["design"]["within"] = ["mode"]
        doc["design"].pop("levels")
        parse_study(doc, tmp_path / "study.toml")
