"""Plumbing declared once: config sections by class attribute, read_table, PartialFailure, --strict."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pandas as pd
import pytest

from sa_cli.config import StatsConfig, build_config, section_of
from sa_cli.errors import CheckFailed, ConfigError, PartialFailure, SchemaError, StatsError
from sa_cli.outputs import read_table, write_table


def _configs() -> list[tuple[type, str]]:
    from sa_cli.algorithms.bmi import BmiConfig
    from sa_cli.algorithms.inference.config import InferenceConfig
    from sa_cli.algorithms.perception.docking import DockingConfig
    from sa_cli.algorithms.perception.grasping import GraspDetectionConfig
    from sa_cli.algorithms.perception.segment import SegmentConfig
    from sa_cli.algorithms.rationality.config import RationalityConfig
    from sa_cli.pipelines.confusion import CalibrationConfig
    from sa_cli.pipelines.robot import RobotReplayConfig
    from sa_cli.sim.counterfactual import CounterfactualConfig
    from sa_cli.sim.grasp_exec import GraspConfig

    return [(StatsConfig, "stats"), (InferenceConfig, "inference"), (RationalityConfig, "fit_beta"),
            (GraspDetectionConfig, "grasps"), (GraspConfig, "grasp"), (CounterfactualConfig, "counterfactual"),
            (RobotReplayConfig, "robot"), (CalibrationConfig, "confusion"), (SegmentConfig, "segment"),
            (DockingConfig, "docking"), (BmiConfig, "bmi")]


@pytest.mark.parametrize(("cls", "section"), _configs(), ids=[c.__name__ for c, _ in _configs()])
def test_config_classes_name_their_toml_table(cls: type, section: str) -> None:
    assert section_of(cls) == section
    assert "section" not in {f.name for f in dataclasses.fields(cls)}  # a class attribute, not an option
    assert "section" not in dataclasses.asdict(cls())  # so manifests are unchanged


def test_build_config_reads_the_table_the_class_names(tmp_path: Path) -> None:
    toml = tmp_path / "sa.toml"
    toml.write_text('[stats]\nbeta_stage = "practice"\n\n[inference]\nbeta_stage = "ignored"\n')
    assert build_config(StatsConfig, path=toml).beta_stage == "practice"
    assert build_config(StatsConfig, section="stats", path=toml) == build_config(StatsConfig, path=toml)
    with pytest.raises(ConfigError, match=r"stats\.nope"):
        build_config(StatsConfig, path=toml, overrides=["nope=1"])

    @dataclasses.dataclass(frozen=True)
    class Plain:
        beta_stage: str = "a"

    assert section_of(Plain) is None  # no section: the whole file is its table
    (tmp_path / "flat.toml").write_text('beta_stage = "b"\n')
    assert build_config(Plain, path=tmp_path / "flat.toml").beta_stage == "b"


def test_read_table_round_trips_write_table_by_suffix(tmp_path: Path) -> None:
    df = pd.DataFrame({"subject": ["S01", "S02"], "beta": [0.5, 2.0]})
    for name in ("t.csv", "t.parquet"):
        write_table(df, tmp_path / name)
        pd.testing.assert_frame_equal(read_table(tmp_path / name), df)
    (tmp_path / "t.tsv").write_text("subject\tbeta\nS01\t0.5\nS02\t2.0\n")
    pd.testing.assert_frame_equal(read_table(tmp_path / "t.tsv"), df)
    got = read_table(tmp_path / "t.csv", dtype={"subject": str}, keep_default_na=False)
    assert got["subject"].tolist() == ["S01", "S02"]


def test_read_table_errors_are_one_line_naming_the_file(tmp_path: Path) -> None:
    with pytest.raises(SchemaError) as missing:
        read_table(tmp_path / "absent.csv")
    assert str(missing.value) == f"{tmp_path / 'absent.csv'}: cannot read table: file not found"
    with pytest.raises(StatsError, match="a folder, not a file"):
        read_table(tmp_path, error=StatsError)
    (tmp_path / "bad.parquet").write_bytes(b"PAR1 not really")
    with pytest.raises(ConfigError) as bad:
        read_table(tmp_path / "bad.parquet", error=ConfigError, what="trials.windows")
    assert bad.value.path == str(tmp_path / "bad.parquet")
    assert bad.value.message.startswith("cannot read trials.windows: ") and "\n" not in bad.value.message


def test_read_table_missing_hint_and_required_columns(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as missing:
        read_table(tmp_path / "betas.csv", error=ConfigError, missing="betas file not found")
    assert missing.value.message == "betas file not found"
    (tmp_path / "t.csv").write_text("subject,beta\nS01,0.5\n")
    with pytest.raises(SchemaError) as lacking:
        read_table(tmp_path / "t.csv", columns=["subject", "interface", "beta", "group"])
    assert lacking.value.message == "missing column(s): interface, group"
    assert read_table(tmp_path / "t.csv", columns=["beta", "subject"])["beta"].tolist() == [0.5]


def test_partial_failure_contract() -> None:
    err = PartialFailure.of(3, 100, "recording(s)", "run")
    assert str(err) == "run: 3 of 100 recording(s) failed (--strict)" and err.exit_code == 2
    assert str(PartialFailure.of(2)) == "2 input(s) failed (--strict)"
    assert CheckFailed("accuracy below --min-accuracy").exit_code == 1  # a failed check stays exit 1


def test_check_strict_raises_only_with_strict_and_failures() -> None:
    from sa_cli.commands._common import check_strict

    check_strict(False, [("a.mcap", "bad")], 2, "recording(s)")
    check_strict(True, [], 2, "recording(s)")
    with pytest.raises(PartialFailure, match=r"^out: 1 of 2 recording\(s\) failed \(--strict\)$"):
        check_strict(True, [("a.mcap", "bad")], 2, "recording(s)", "out")


def test_one_strict_help_text() -> None:
    """Every --strict says the same thing (one declaration, commands._common.StrictOpt)."""
    import typer

    from sa_cli.cli import app

    root = typer.main.get_command(app)
    helps = set()
    for group, command in [("log", "info"), ("log", "export"), ("infer", "replay"), ("infer", "confusion"),
                           ("robot", "replay"), ("robot", "counterfactual"), ("perceive", "segment"),
                           ("perceive", "docking"), ("perceive", "grasps"), ("bmi", "analyze")]:
        cmd = root.commands[group].commands[command]  # type: ignore[attr-defined]
        helps |= {p.help for p in cmd.params if p.name == "strict"}
    helps |= {p.help for p in root.commands["fit-beta"].params if p.name == "strict"}  # type: ignore[attr-defined]
    assert len(helps) == 1


def test_former_failed_errors_are_partial_failures() -> None:
    from sa_cli.errors import LogFormatError
    from sa_cli.pipelines.fit_beta import FitBetaFailed
    from sa_cli.pipelines.replay import ReplayFailed

    assert issubclass(ReplayFailed, PartialFailure) and issubclass(FitBetaFailed, PartialFailure)
    assert issubclass(FitBetaFailed, LogFormatError)  # still caught where a LogFormatError was
    assert ReplayFailed("x").exit_code == FitBetaFailed("x").exit_code == 2
