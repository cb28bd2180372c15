"""`sa --help` stays fast: it builds no subcommand and imports no heavy library."""

from __future__ import annotations

import subprocess
import sys

import pytest
import typer
from typer.testing import CliRunner

from sa_cli.cli import _Commands, app


def test_root_help_lists_every_command_without_building_one(capsys: pytest.CaptureFixture[str]) -> None:
    root = typer.main.get_command(app)
    commands = root.commands  # type: ignore[attr-defined]
    assert isinstance(commands, _Commands)
    ctx = root.make_context("sa", [], resilient_parsing=True)
    text = root.get_help(ctx) + capsys.readouterr().out  # typer's rich help prints itself
    assert commands._built == {}  # only summaries were listed
    for name in commands:
        assert name in text
        built = commands[name]  # the real command: same help as its summary
        summary = commands.summary(name)
        assert (summary.help, summary.short_help, summary.hidden) == (built.help, built.short_help, built.hidden)
    # single commands first, then groups, in registry order (Typer's own order)
    assert list(commands)[:3] == ["fit-beta", "report", "demo"]


def test_running_one_group_builds_only_that_group() -> None:
    root = typer.main.get_command(app)
    commands = root.commands  # type: ignore[attr-defined]
    result = CliRunner().invoke(app, ["log", "--help"])
    assert result.exit_code == 0 and "info" in result.output
    root.get_command(root.make_context("sa", [], resilient_parsing=True), "log")
    assert set(commands._built) == {"log"}


def test_help_imports_no_heavy_library() -> None:
    code = ("import sys\nfrom sa_cli.cli import main\n"
            "for args in (['--help'], ['infer', 'replay', '--help'], ['perceive', '--help']):\n"
            "    try:\n        main(args)\n    except SystemExit:\n        pass\n"
            "heavy = ('numpy', 'pandas', 'pyarrow', 'scipy', 'matplotlib', 'pybullet', 'sklearn', 'dask', 'mcap',\n"
            "         'rosbags', 'rich.progress')\n"
            "print(','.join(m for m in heavy if m in sys.modules), file=sys.stderr)\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stderr.strip().splitlines()[-1:] in ([], [""]), run.stderr
