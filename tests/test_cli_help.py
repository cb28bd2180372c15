"""Every command of `sa` answers --help with an example, and the root handles bad usage with exit 2."""

from __future__ import annotations

import shlex
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from sa_cli.cli import app, main


def _commands(group: Any, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for name, command in sorted(group.commands.items()):
        path = (*prefix, name)
        if hasattr(command, "commands"):  # a group
            out.extend(_commands(command, path))
        else:
            out.append(path)
    return out


ALL = _commands(typer.main.get_command(app))


def test_every_documented_command_group_is_registered() -> None:
    groups = {path[0] for path in ALL}
    assert {"log", "simulate", "infer", "fit-beta", "stats", "report", "perceive", "robot", "bmi", "demo"} <= groups


@pytest.mark.parametrize("path", ALL, ids=[" ".join(p) for p in ALL])
def test_help_shows_an_example(path: tuple[str, ...]) -> None:
    result = CliRunner().invoke(app, [*path, "--help"], terminal_width=200)
    assert result.exit_code == 0, result.output
    assert "Example" in result.output, f"sa {' '.join(path)} --help has no example"


@pytest.mark.parametrize("path", ALL, ids=[" ".join(p) for p in ALL])
def test_every_example_parses(path: tuple[str, ...]) -> None:
    """Each "Example:" line names its own command and passes its option parsing (required options given,
    values of the right type); tests/test_tour.py runs them."""
    command: Any = typer.main.get_command(app)
    for name in path:
        command = command.commands[name]
    examples = [line.split("Example:", 1)[1].strip().split("   ", 1)[0]
                for line in (command.help or "").splitlines() if "Example:" in line]
    assert examples, path
    for text in examples:
        words = shlex.split(text)
        assert words[: len(path) + 1] == ["sa", *path], text
        command.make_context(" ".join(path), words[len(path) + 1:])  # raises click.UsageError when wrong


def _everything(command: Any, path: tuple[str, ...] = ()) -> list[tuple[str, str]]:
    """(where, text) of every help text: commands, groups, options and arguments."""
    out = [(" ".join(path) or "sa", command.help or "")]
    out += [(f"{' '.join(path)} {p.name}", getattr(p, "help", None) or "") for p in command.params]
    for name, sub in getattr(command, "commands", {}).items():
        out += _everything(sub, (*path, name))
    return out


def test_help_texts_print_as_written() -> None:
    """Help is rendered as rich markup: a literal "[x]" must be written "\\[x]" or it vanishes from --help."""
    from rich.text import Text

    for where, text in _everything(typer.main.get_command(app)):
        assert Text.from_markup(text).plain == text.replace("\\[", "["), f"{where}: {text}"


def test_root_help_and_unknown_command() -> None:
    result = CliRunner().invoke(app, ["--help"])
    assert result.exit_code == 0 and "Example" in result.output
    with pytest.raises(SystemExit) as exit_info:
        main(["no-such-command"])
    assert exit_info.value.code == 2


@pytest.mark.parametrize(
    "args",
    [
        ["log", "export", "{bad}", "--out", "{tmp}/x.parquet"],
        ["perceive", "docking", "{bad}", "--out", "{tmp}/d.json"],
        ["perceive", "segment", "{bad}", "--out", "{tmp}/s.json"],
    ],
)
def test_batch_command_with_only_bad_inputs_is_an_error_and_writes_nothing(args: list[str], tmp_path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_text("not a recording")
    argv = [a.format(bad=bad, tmp=tmp_path) for a in args]
    with pytest.raises(SystemExit) as exit_info:
        main(["-q", *argv])
    assert exit_info.value.code == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.mcap"]
