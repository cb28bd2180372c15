"""bag2csv folders (per-topic CSVs exported from a bag) read as recordings: dialect, errors, CLI, real data."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sa_cli.cli import main
from sa_cli.errors import LogFormatError
from sa_cli.replay import bag2csv, expand_paths, load_trials, read_messages
from sa_cli.replay.reader import decode_recording, detect_format, open_recording

HEADER = ["header", "seq", "stamp", "secs", "nsecs", "frame_id"]


def write_topic(folder: Path, name: str, columns: list[str], rows: list[list[str]]) -> Path:
    """Write one topic file the way bag2csv does: Python's csv.writer over ``str(value)`` cells."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["rosbagTimestamp", *columns])
        w.writerows(rows)
    return path


@pytest.fixture
def session(tmp_path: Path) -> Path:
    """A small session: markers, trial ids, a header-stamped state topic with list text, a Twist topic."""
    d = tmp_path / "S1_T2"
    write_topic(d, "_trial_marker.csv", ["data"], [["1.5", '"start"'], ["4.25", '"end"'], ["5.0", "''"]])
    write_topic(d, "_trial_index.csv", ["data"], [["1.5", "18"], ["5.0", "7"]])
    write_topic(
        d,
        "_robot_state.csv",
        [*HEADER, "robot_continuous_position", "flag", "nested", "mode", "gain"],
        [
            ["2.0", "", "1", "", "1582855149", "52587032", "''", "[7.5, 15.0]", "True", "", '"t"', "nan"],
            ["2.5", "", "2", "", "1582855149", "552587032", '"map"', "[-0.0, 1e-05]", "False", "", '"x"', "-inf"],
        ],
    )
    write_topic(
        d,
        "_slash_cmd_slash_twist.csv",
        ["linear", "x", "y", "z", "angular", "x", "y", "z", "names", "buttons"],
        [["3.0", "", "1.0", "2.0", "3.0", "", "4.0", "5.0", "6.0", "['a', 'b c']", "[0, 1]"]],
    )
    return d


def test_dialect_columns_types_and_time_bases(session: Path) -> None:
    assert detect_format(session) == "bag2csv"
    rec = decode_recording(session)
    assert rec.fmt == "bag2csv"
    assert sorted(rec.topics) == ["/cmd/twist", "/robot_state", "/trial_index", "/trial_marker"]
    m = rec.topics["/trial_marker"]
    assert m.cols["data"].tolist() == ["start", "end", ""]  # """start""" unquoted, '' is the empty string
    assert m.log_ns.tolist() == [1_500_000_000, 4_250_000_000, 5_000_000_000]  # rosbagTimestamp, relative
    assert rec.topics["/trial_index"].cols["data"].dtype == np.int64
    s = rec.topics["/robot_state"]
    assert "header" not in s.cols and "stamp" not in s.cols and "nested" not in s.cols  # placeholders dropped
    np.testing.assert_array_equal(s.cols["robot_continuous_position"], [[7.5, 15.0], [-0.0, 1e-05]])
    assert s.cols["robot_continuous_position"].dtype == np.float64
    assert s.cols["flag"].tolist() == [True, False] and s.cols["flag"].dtype == bool
    assert s.cols["frame_id"].tolist() == ["", "map"] and s.cols["mode"].tolist() == ["t", "x"]
    assert np.isnan(s.cols["gain"][0]) and s.cols["gain"][1] == -np.inf
    assert s.cols["secs"].dtype == np.int64 and s.cols["seq"].tolist() == [1, 2]
    # the header stamp is absolute (1970), the log time relative: stamps() stays on the log clock
    assert bag2csv.header_stamps(s).tolist() == [1582855149052587032, 1582855149552587032]
    assert s.stamps().tolist() == s.log_ns.tolist() == [2_000_000_000, 2_500_000_000]
    assert bag2csv.bag_start_ns(rec) == int(np.median([1582855147052587032, 1582855147052587032]))
    t = rec.topics["/cmd/twist"]  # repeated leaves qualified by their placeholder
    assert [k for k in t.cols] == [
        "linear.x", "linear.y", "linear.z", "angular.x", "angular.y", "angular.z", "names", "buttons"
    ]
    assert t.cols["angular.z"].tolist() == [6.0]
    assert t.cols["names"].tolist() == [("a", "b c")]  # a list of strings: one tuple per row
    assert t.cols["buttons"].dtype == np.int64 and t.cols["buttons"].tolist() == [[0, 1]]
    kinds = {c.csv_name: c.kind for c in bag2csv.read_topic(session / "_robot_state.csv").columns}
    assert kinds["header"] == "placeholder" and kinds["robot_continuous_position"] == "float64[2]"
    assert kinds["flag"] == "bool" and kinds["mode"] == "str" and kinds["seq"] == "int64"


def test_topic_names_from_file_names() -> None:
    assert bag2csv.topic_name("_trial_marker.csv") == "/trial_marker"
    assert bag2csv.topic_name("_slash_joy.csv") == "/joy"
    assert bag2csv.topic_name("_slash_a_slash_b_c.csv") == "/a/b_c"
    assert bag2csv.topic_name("_a_b.csv") == "/a_b"  # the plain variant cannot tell /a/b from /a_b


def test_topic_filter_reads_only_wanted_files(session: Path) -> None:
    (session / "_broken.csv").write_text("no,time,column\n1,2,3\n")
    rec = decode_recording(session, topics={"/trial_marker"})
    assert list(rec.topics) == ["/trial_marker"] and [i.topic for i in rec.infos] == ["/trial_marker"]
    with pytest.raises(LogFormatError, match="no rosbagTimestamp column") as exc:
        decode_recording(session)
    assert exc.value.path == str(session) and exc.value.message.startswith("_broken.csv: ")


def _error(folder: Path, name: str, text: str | bytes) -> LogFormatError:
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(LogFormatError) as exc:
        decode_recording(folder)
    assert exc.value.path == str(folder) and exc.value.message.startswith(f"{name}: ")  # folder: file: problem
    with pytest.raises(LogFormatError) as one:
        bag2csv.read_topic(p)
    assert one.value.path == str(p) and f"{name}: {one.value.message}" == exc.value.message
    return exc.value


def test_bad_input_names_the_file_and_the_problem(tmp_path: Path) -> None:
    e = _error(tmp_path / "a", "_x.csv", 'rosbagTimestamp,data\n1.0,"[1.0, 2.0]"\n2.0,"[1.0]"\n')
    assert "list lengths differ" in e.message and "row 2 has 1" in e.message
    e = _error(tmp_path / "b", "_x.csv", "rosbagTimestamp,a,b\n1.0,1,2\n2.0,1,2,3\n")
    assert "line 3 has 4 cells, the header has 3" in e.message
    e = _error(tmp_path / "c", "_x.csv", b"\x89PNG\r\n\x1a\n\x00\x00\x00")
    assert "not a CSV" in e.message
    e = _error(tmp_path / "d", "_x.csv", "")
    assert "empty file" in e.message
    e = _error(tmp_path / "e", "_x.csv", 'rosbagTimestamp,data\n"""a""",1\n')
    assert "rosbagTimestamp is not numeric" in e.message
    (tmp_path / "empty").mkdir()
    with pytest.raises(LogFormatError, match="directory holds no recording"):
        decode_recording(tmp_path / "empty")
    (tmp_path / "notes.csv").write_text("time,value\n1,2\n")
    with pytest.raises(LogFormatError, match="no rosbagTimestamp column"):
        detect_format(tmp_path / "notes.csv")


def test_cli_info_on_bad_folder_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_topic(tmp_path / "s", "_x.csv", ["data"], [["1.0", "[1.0, 2.0]"], ["2.0", "[3.0]"]])
    with pytest.raises(SystemExit) as exit_info:
        main(["log", "info", str(tmp_path / "s")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "_x.csv" in err and "list lengths differ" in err and "Traceback" not in err


def test_header_only_file_is_a_topic_with_no_messages(tmp_path: Path) -> None:
    write_topic(tmp_path / "s", "_quiet.csv", ["data"], [])
    write_topic(tmp_path / "s", "_talk.csv", ["data"], [["0.5", '"hi"']])
    rec = decode_recording(tmp_path / "s")
    assert list(rec.topics) == ["/talk"]
    assert {i.topic: i.count for i in rec.infos} == {"/quiet": 0, "/talk": 1}


def test_unsorted_rows_are_sorted_and_reported(tmp_path: Path) -> None:
    write_topic(tmp_path / "s", "_x.csv", ["data"], [["2.0", "2"], ["1.0", "1"]])
    rec = decode_recording(tmp_path / "s")
    assert rec.topics["/x"].cols["data"].tolist() == [1, 2]
    assert any("not in rosbagTimestamp order" in p for p in rec.problems)


def test_read_messages_merges_topics_in_log_time_order(session: Path) -> None:
    with read_messages(session, topics=["/trial_marker", "/trial_index"]) as reader:
        got = [(m.topic, m.log_time_ns, m.msg["data"]) for m in reader]
    assert got == [
        ("/trial_index", 1_500_000_000, 18),
        ("/trial_marker", 1_500_000_000, "start"),
        ("/trial_marker", 4_250_000_000, "end"),
        ("/trial_index", 5_000_000_000, 7),
        ("/trial_marker", 5_000_000_000, ""),
    ]
    with read_messages(session, topics=["/robot_state"]) as reader:
        first = next(iter(reader))
    assert first.msg.frame_id == "" and first.msg.robot_continuous_position == [7.5, 15.0]


def test_open_recording_gives_log_times_without_payloads(session: Path) -> None:
    fmt, raws, problems = open_recording(session)
    assert fmt == "bag2csv" and problems == []
    by = {rt.topic: rt for rt in raws}
    assert by["/trial_marker"].count == 3 and by["/trial_marker"].encoding == "bag2csv"
    assert by["/robot_state"].log_ns.tolist() == [2_000_000_000, 2_500_000_000]


def test_expand_paths_finds_folders_and_prefers_a_bag_beside_its_csvs(tmp_path: Path, session: Path) -> None:
    write_topic(tmp_path / "study" / "b", "_x.csv", ["data"], [["1.0", "1"]])
    write_topic(tmp_path / "study" / "a", "_x.csv", ["data"], [["1.0", "1"]])
    assert expand_paths([tmp_path / "study"]) == [tmp_path / "study" / "a", tmp_path / "study" / "b"]
    assert expand_paths([session]) == [session]
    (tmp_path / "study" / "a" / "a.bag").write_bytes(b"#ROSBAG V2.0\n")
    assert expand_paths([tmp_path / "study"]) == [tmp_path / "study" / "a" / "a.bag", tmp_path / "study" / "b"]
    assert detect_format(tmp_path / "study" / "a") == "bag2csv"  # named directly, the folder is its CSVs


def _pose_folder(folder: Path, n: int) -> np.ndarray:
    """A geometry_msgs/PoseStamped topic as bag2csv writes it; returns the positions written."""
    cols = [*HEADER, "pose", "position", "x", "y", "z", "orientation", "x", "y", "z", "w"]
    xs = np.round(np.linspace(0.1, 0.5, n), 6)
    rows = []
    for i, x in enumerate(xs.tolist()):
        t = 1.0 + 0.1 * i
        rows.append([repr(t), "", str(i), "", "1600000000", str(i * 100_000_000), '"base"', "",
                     "", repr(x), "0.2", "0.3", "", "0.0", "0.0", "0.0", "1.0"])
    write_topic(folder, "_tool_pose.csv", cols, rows)
    return xs


def test_load_trials_and_export_through_a_topic_map(tmp_path: Path) -> None:
    folder = tmp_path / "S3_T2"
    xs = _pose_folder(folder, 21)
    tm = tmp_path / "csvpose.toml"
    tm.write_text(
        '[map]\nname = "csvpose"\n[signals]\npose = "/tool_pose"\nuser_cmd = "derive:ee_velocity"\n'
        'trial = "filename:S{subject}_T{trial}"\n'
    )
    (trial,) = load_trials(folder, topic_map=tm, rate=0, cache_dir=tmp_path / "cache")
    assert trial.info.subject == "3" and trial.info.trial == 2
    np.testing.assert_allclose(trial.x[:, 0], xs)
    np.testing.assert_allclose(trial.q, np.tile([0.0, 0.0, 0.0, 1.0], (21, 1)))
    np.testing.assert_allclose(trial.t, np.arange(21) * 0.1, atol=1e-9)  # the log clock (rosbagTimestamp)
    again = load_trials(folder, topic_map=tm, rate=0, cache_dir=tmp_path / "cache")  # from the decode cache
    assert again[0].differences(trial) == []
    out = tmp_path / "steps.csv"
    main_args = ["log", "export", str(tmp_path), "--map", str(tm), "--rate", "0", "--out", str(out),
                 "--cache", str(tmp_path / "cache")]
    with pytest.raises(SystemExit) as done:
        main(main_args)
    assert done.value.code == 0
    steps = pd.read_csv(out)
    assert len(steps) == 21 and steps["subject"].astype(str).unique().tolist() == ["3"]


# ------------------------------------------------------------------------------------------ external


SNP = "argallab/snp"
BAG = "andrewtest_p_phm_given_phi_2021-11-19-22-55-46.bag"


@pytest.mark.external
def test_snp_csv_export_equals_the_bag_decoded_by_rosbags(external: Path) -> None:
    """`_joy.csv` vs the bag's /joy deserialized message by message with rosbags (not `sa`'s reader)."""
    from rosbags.rosbag1 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    with Reader(external / SNP / BAG) as reader:
        start = reader.start_time
        conns = [c for c in reader.connections if c.topic == "/joy"]
        msgs = [(t, store.deserialize_ros1(raw, c.msgtype)) for c, t, raw in reader.messages(connections=conns)]
    joy = decode_recording(external / SNP, topics={"/joy"}).topics["/joy"]
    assert joy.count == len(msgs) == 10552
    log = np.array([t for t, _ in msgs], np.int64)
    assert np.abs(joy.log_ns - (log - start)).max() < 1_000  # rosbagTimestamp = log time - bag start, 12 digits
    assert joy.cols["seq"].tolist() == [m.header.seq for _, m in msgs]
    assert joy.cols["secs"].tolist() == [m.header.stamp.sec for _, m in msgs]
    assert joy.cols["nsecs"].tolist() == [m.header.stamp.nanosec for _, m in msgs]
    assert joy.cols["frame_id"].tolist() == [m.header.frame_id for _, m in msgs]
    axes = np.stack([m.axes for _, m in msgs])
    np.testing.assert_array_equal(joy.cols["axes"].astype(np.float32), axes)  # float32 text round-trips
    np.testing.assert_array_equal(joy.cols["buttons"], np.stack([m.buttons for _, m in msgs]))
    est = bag2csv.bag_start_ns(decode_recording(external / SNP))
    assert est is not None and abs(est - start) < 1_000_000  # the median stamp - rosbagTimestamp, within 1 ms
    stamps = bag2csv.header_stamps(joy)
    assert stamps is not None and stamps.tolist() == [
        m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for _, m in msgs
    ]


@pytest.mark.external
def test_snp_string_topics_equal_the_bag(external: Path) -> None:
    bag = decode_recording(external / SNP / BAG, topics={"/joy_sip_puff", "/command_prompt"})
    csvs = decode_recording(external / SNP, topics={"/joy_sip_puff", "/command_prompt"})
    for topic, field_, col in (("/joy_sip_puff", "header.frame_id", "frame_id"), ("/command_prompt", "command",
                                                                                   "command")):
        a, b = bag.topics[topic], csvs.topics[topic]
        assert a.count == b.count
        assert a.cols[field_].tolist() == b.cols[col].tolist()
    assert "" in csvs.topics["/command_prompt"].cols["command"].tolist()  # the '' cells


def _csv_rows(path: Path) -> list[list[str]]:
    with open(path, newline="") as fh:
        return list(csv.reader(fh))[1:]


def _unq(s: str) -> str:
    return "" if s == "''" else s[1:-1] if len(s) >= 2 and s[0] == s[-1] == '"' else s


@pytest.mark.external
def test_ciaa_all_36_sessions(external: Path) -> None:
    """Counts and values against Python's csv module (markers, trial ids) and pandas (row counts)."""
    root = external / "argallab" / "ciaa" / "sessions"
    sessions = expand_paths([root])
    assert len(sessions) == 36 and all(detect_format(s) == "bag2csv" for s in sessions)
    n_rows = 0
    for s in sessions:
        rec = decode_recording(s)
        assert rec.problems == []
        markers = _csv_rows(s / "_trial_marker.csv")
        m = rec.topics["/trial_marker"]
        assert m.cols["data"].tolist() == [_unq(r[1]) for r in markers]
        assert m.log_ns.tolist() == [round(float(r[0]) * 1e9) for r in markers]
        values = m.cols["data"].tolist()
        assert values.count("start") - values.count("restart") == 6 and values.count("end") == 6
        ids = rec.topics["/trial_index"].cols["data"]
        assert ids.dtype == np.int64 and ids.tolist() == [int(r[1]) for r in _csv_rows(s / "_trial_index.csv")]
        assert len(ids) == 6
        state = rec.topics["/robot_state"]
        assert state.count == len(pd.read_csv(s / "_robot_state.csv"))
        assert state.cols["robot_continuous_position"].shape == (state.count, 2)
        assert state.cols["robot_continuous_position"].dtype == np.float64
        assert state.cols["mode"].dtype == object and isinstance(state.cols["mode"][0], str)
        assert set(rec.topics["/mode_switches"].cols["frame_id"].tolist()) <= {"user", "service"}
        if "/infer_correct_info" in rec.topics:
            ic = rec.topics["/infer_correct_info"]
            assert ic.cols["is_corrected_or_filtered"].dtype == bool
            assert ic.count == len(pd.read_csv(s / "_infer_correct_info.csv"))
        n_rows += sum(t.count for t in rec.topics.values())
    assert n_rows > 500_000


@pytest.mark.external
def test_ciaa_session_values_equal_an_independent_parse(external: Path) -> None:
    """Every cell of one session against Python's csv module + ast.literal_eval (the list text) + float()."""
    import ast

    s = external / "argallab" / "ciaa" / "sessions" / "003_corrective_assistance_1"
    rec = decode_recording(s)
    rows = _csv_rows(s / "_robot_state.csv")
    st = rec.topics["/robot_state"]
    np.testing.assert_array_equal(
        st.cols["robot_continuous_position"], np.array([ast.literal_eval(r[7]) for r in rows], float)
    )
    np.testing.assert_array_equal(st.cols["robot_linear_velocity"], [ast.literal_eval(r[9]) for r in rows])
    np.testing.assert_array_equal(st.cols["robot_continuous_orientation"], [float(r[8]) for r in rows])
    assert st.cols["discrete_location"].tolist() == [_unq(r[12]) for r in rows]
    assert st.cols["mode"].tolist() == [_unq(r[14]) for r in rows]
    assert st.cols["nsecs"].tolist() == [int(r[5]) for r in rows]
    ic_rows = _csv_rows(s / "_infer_correct_info.csv")
    ic = rec.topics["/infer_correct_info"]
    assert ic.cols["is_corrected_or_filtered"].tolist() == [r[5] == "True" for r in ic_rows]
    assert ic.cols["u_intended"].tolist() == [_unq(r[2]) for r in ic_rows]
    assert ic.cols["normalized_h"].tolist() == [float(r[3]) for r in ic_rows]
    assert ic.log_ns.tolist() == [round(float(r[0]) * 1e9) for r in ic_rows]


@pytest.mark.external
def test_ciaa_cli_info_reports_column_types(external: Path, capsys: pytest.CaptureFixture[str]) -> None:
    s = external / "argallab" / "ciaa" / "sessions" / "001_filter_assistance_0"
    with pytest.raises(SystemExit) as done:
        main(["log", "info", str(s), "--json"])
    assert done.value.code == 0
    data = json.loads(capsys.readouterr().out)
    out = data["records"][0] if "records" in data else data
    assert out["format"] == "bag2csv"
    by = {t["topic"]: t for t in out["topics"]}
    assert by["/trial_marker"]["count"] == 12
    cols = {c["name"]: c["type"] for c in by["/robot_state"]["columns"]}
    assert cols["robot_continuous_position"] == "float64[2]" and cols["secs"] == "int64" and cols["mode"] == "str"
    assert cols["header"] == "placeholder"
    assert out["clock"]["header_topics"] == ["/mode_switches", "/robot_state"]
    assert out["clock"]["log_clock"] == "relative"
    assert abs(out["clock"]["bag_start_ns"] - 1582855140_918139136) < 50_000_000  # ~8.1 s before the first stamp


def test_list_edge_cases(tmp_path: Path) -> None:
    d = tmp_path / "s"
    write_topic(d, "_empty.csv", ["data"], [["1.0", "[]"], ["2.0", "[]"]])
    write_topic(d, "_words.csv", ["names"], [["1.0", "['a', 'b']"], ["2.0", "[]"], ["3.0", "['c']"]])
    write_topic(d, "_flags.csv", ["v"], [["1.0", "[True, False]"], ["2.0", "[False, False]"]])
    write_topic(d, "_same.csv", ["p"], [["1.0", "[1.5, 2.0]"], ["2.0", "[0.5, 1.0]"], ["3.0", "[1.5, 2.0]"]])
    rec = decode_recording(d)
    assert rec.topics["/empty"].cols["data"].shape == (2, 0)
    assert rec.topics["/words"].cols["names"].tolist() == [("a", "b"), (), ("c",)]
    assert rec.topics["/flags"].cols["v"].tolist() == [[True, False], [False, False]]
    np.testing.assert_array_equal(rec.topics["/same"].cols["p"], [[1.5, 2.0], [0.5, 1.0], [1.5, 2.0]])
    write_topic(d, "_gap.csv", ["p"], [["1.0", "[1.5, 2.0]"], ["2.0", "[]"]])
    with pytest.raises(LogFormatError, match=r"_gap.csv: column 'p': list lengths differ .* row 2 has 0"):
        decode_recording(d, topics={"/gap"})


def test_string_list_items_holding_commas_stay_whole(tmp_path: Path) -> None:
    # genpy writes a string[] as str(list): each item quoted by Python's repr, commas inside items unescaped
    d = tmp_path / "s"
    items = ["pick up, then pour", "it's", 'say "hi"', "a\\b", ""]
    write_topic(d, "_prompts.csv", ["options"], [["1.0", str(items)], ["2.0", str(items[:1])], ["3.0", "[x, y]"]])
    (names,) = decode_recording(d).topics["/prompts"].cols.values()
    assert names.tolist() == [tuple(items), (items[0],), ("x", "y")]  # unquoted text: split at the commas
    with read_messages(d) as reader:
        assert [m.msg["options"] for m in reader if m.topic == "/prompts"][0] == tuple(items)


def test_convert_refuses_a_bag2csv_folder(session: Path, tmp_path: Path) -> None:
    from sa_cli.replay.logtools import convert

    with pytest.raises(LogFormatError, match="cannot be converted"):
        convert(session, tmp_path / "out.mcap", "mcap")
    assert not (tmp_path / "out.mcap").exists()


def test_original_script_writes_absolute_ns_and_is_kept_exactly(tmp_path: Path) -> None:
    """Nick Speal's script writes ``str(t)`` of the rospy.Time: an ns integer since 1970, not seconds."""
    d = tmp_path / "s"
    write_topic(d, "_joy.csv", [*HEADER, "axes"], [
        ["1637362561663071037", "", "1", "", "1637362561", "662817066", "''", "[-0.0, 0.5]"],
        ["1637362561666968670", "", "2", "", "1637362561", "666758072", "''", "[0.25, 0.5]"],
    ])
    rec = decode_recording(d)
    assert rec.topics["/joy"].log_ns.tolist() == [1637362561663071037, 1637362561666968670]
    assert bag2csv.log_clock(rec) == "absolute" and bag2csv.bag_start_ns(rec) == 1637362561663071037
    write_topic(d, "_rel.csv", ["data"], [["8.5", "1"]])
    assert any("cannot be compared" in p for p in decode_recording(d).problems)


def test_decode_cache_round_trips_every_column_kind(session: Path, tmp_path: Path) -> None:
    from sa_cli.replay.cache import cached_decode

    fresh = cached_decode(session, None, "test", tmp_path / "cache")
    again = cached_decode(session, None, "test", tmp_path / "cache")  # read from the Parquet entry
    assert sorted(again.topics) == sorted(fresh.topics) and again.fmt == "bag2csv"
    for name, dt in fresh.topics.items():
        got = again.topics[name]
        assert got.log_ns.tolist() == dt.log_ns.tolist() and list(got.cols) == list(dt.cols)
        for col, value in dt.cols.items():  # assert_equal: NaN equals NaN, tuples compared item by item
            np.testing.assert_equal(np.asarray(got.cols[col]).tolist(), np.asarray(value).tolist(), err_msg=col)
            assert np.asarray(got.cols[col]).dtype == np.asarray(value).dtype, (name, col)


def test_many_distinct_texts_take_the_kernel_path(tmp_path: Path) -> None:
    n = bag2csv.SMALL * 3
    rows = [[f"{i}.0", f'"w{i}"' if i % 3 else ("''" if i % 2 else f"'q{i}'")] for i in range(n)]
    write_topic(tmp_path / "s", "_words.csv", ["data"], rows)
    got = decode_recording(tmp_path / "s").topics["/words"].cols["data"].tolist()
    assert got == [f"w{i}" if i % 3 else ("" if i % 2 else f"q{i}") for i in range(n)]


def test_cli_info_prints_columns_types_and_clocks(session: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        main(["log", "info", str(session)])
    assert done.value.code == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "bag2csv, 8 messages" in out
    assert "/robot_state (_robot_state.csv): seq int64, secs int64, nsecs int64, frame_id str, " in out
    assert "robot_continuous_position float64[2], flag bool, mode str, gain float64" in out
    assert "(placeholders dropped: header, stamp, nested)" in out
    assert "/cmd/twist (_slash_cmd_slash_twist.csv): linear.x float64" in out and "names str[]" in out
    assert "rosbagTimestamp since the bag's start" in out and "bag start ≈ 2020-02-28 01:59:07.052 UTC" in out


def test_cli_info_on_an_empty_folder_names_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "nothing").mkdir()
    with pytest.raises(SystemExit) as exit_info:
        main(["log", "info", str(tmp_path / "nothing")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "nothing: directory holds no recording" in err and err.count("\n") == 1
