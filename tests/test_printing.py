"""What `sa` prints is what the recording or the user wrote: no rich markup, no terminal escapes.

A path or a trial id holding ``[/x]`` (a rich closing tag), ``[link=…]`` or an ANSI escape is printed as
written with its control characters made visible; our own bracketed text (``[[goal]]``, ``[x, y, z]``,
``[tasks]``) is kept; piped output is not cut at 80 columns.
"""

from __future__ import annotations

import io
from pathlib import Path

import pytest
from rich.console import Console

from sa_cli.cli import main
from sa_cli.commands import _common
from sa_cli.commands._common import clean, configure_consoles, esc
from sa_cli.errors import ConfigError
from sa_cli.replay import write_trials
from sa_cli.replay.examples import example_trial

HOSTILE = "S01[/x][link=http://evil.example]T1\x1b[31mred\x1b]8;;http://e\x07"


def _sa(args: list[str]) -> int:
    with pytest.raises(SystemExit) as exit_info:
        main(args)
    return int(exit_info.value.code or 0)


def test_clean_shows_control_characters_and_keeps_text() -> None:
    assert clean("a\x1b[31mb") == "a\\x1b[31mb"
    assert clean("bell\x07 nul\x00 del\x7f c1\x9b") == "bell\\x07 nul\\x00 del\\x7f c1\\x9b"
    assert clean("rtl\u202eoverride\u2066") == "rtl\\u202eoverride\\u2066"
    assert clean("two\nlines\tand a tab") == "two\nlines\tand a tab"
    assert clean("two\nlines", newlines=False) == "two\\x0alines"
    assert clean("[[goal]] [x, y, z] ünïcode ✓") == "[[goal]] [x, y, z] ünïcode ✓"


def test_esc_renders_foreign_text_literally_inside_markup() -> None:
    buf = io.StringIO()
    c = Console(file=buf, width=300, color_system=None)
    windows = "C:\\dir\\"  # a trailing backslash would escape our closing tag
    c.print(f"[bold]{esc(HOSTILE)}[/bold] {esc(windows)}[bold]{esc('[x, y, z]')}[/bold]", highlight=False)
    assert buf.getvalue() == f"{clean(HOSTILE)} {windows}[x, y, z]\n"
    with pytest.raises(Exception, match="closing tag"):  # what unescaped text does
        c.print(f"[bold]{clean(HOSTILE)}[/bold]")


def test_messages_are_plain_text(capsys: pytest.CaptureFixture[str]) -> None:
    _common.warn(f"goals file needs [[goal]] entries with position = [x, y, z]; see [tasks] in {HOSTILE}")
    _common.error_line("bad [/x] value")
    _common.echo(HOSTILE)
    captured = capsys.readouterr()
    assert captured.err == (f"warning: goals file needs [[goal]] entries with position = [x, y, z]; see [tasks] in "
                            f"{clean(HOSTILE)}\nerror: bad [/x] value\n")
    assert captured.out == clean(HOSTILE) + "\n"
    assert "\x1b" not in captured.err + captured.out


def test_log_info_of_a_valid_recording_under_a_markup_path(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "study[/x]" / "[link=http://evil.example]logs"
    folder.mkdir(parents=True)
    path = folder / "a[/bold].mcap"
    write_trials(path, [example_trial(20, seed=3, trial_id=HOSTILE)])
    assert _sa(["log", "info", str(path), "--verbose"]) == 0
    out = capsys.readouterr().out
    assert f"{path}  mcap" in out  # the header line, whole
    assert f"  {clean(HOSTILE, newlines=False)}: subject=" in out  # the trial id, escapes visible
    assert "\x1b" not in out and "\x07" not in out


def test_error_naming_a_markup_path_is_one_line_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "x[" / "x]bad[link=https:" / "e.example].mcap"  # the path holds [/x] and [link=https://e...]
    bad.parent.mkdir(parents=True)
    bad.write_text("not a recording")
    assert _sa(["log", "export", str(bad), "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: not an MCAP file" in err and "Traceback" not in err


def test_internal_error_with_markup_is_one_line_exit_3(monkeypatch: pytest.MonkeyPatch,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    import sa_cli.replay.logtools as logtools

    def boom(*_a: object, **_k: object) -> None:
        raise RuntimeError("[/x] closing tag and \x1b[2J escape")

    monkeypatch.setattr(logtools, "recording_info", boom)
    assert _sa(["log", "info", "whatever.mcap"]) == 3
    err = capsys.readouterr().err
    assert err == ("internal error: RuntimeError: [/x] closing tag and \\x1b[2J escape "
                   "(rerun with --debug for the traceback)\n")


def test_sa_error_message_keeps_its_brackets(monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    import sa_cli.replay.logtools as logtools

    def bad_goals(*_a: object, **_k: object) -> None:
        raise ConfigError("expected [[goal]] tables with position = [x, y, z]", "g[/x].toml")

    monkeypatch.setattr(logtools, "recording_info", bad_goals)
    assert _sa(["log", "info", "whatever.mcap"]) == 2
    assert capsys.readouterr().err == (
        "warning: whatever.mcap: expected [[goal]] tables with position = [x, y, z]\n"
    )


def test_piped_output_is_not_cut_at_80_columns(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("COLUMNS", raising=False)
    configure_consoles()
    assert _common.console.width == _common.PIPE_WIDTH and _common.err_console.width == _common.PIPE_WIDTH
    deep = tmp_path / ("d" * 60) / ("e" * 60)
    deep.mkdir(parents=True)
    path = deep / "trial.mcap"
    write_trials(path, [example_trial(10, seed=4, trial_id="T" * 150)])
    assert _sa(["log", "info", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"{path}  mcap")  # > 200 characters, one line
    assert any(line.startswith(f"  {'T' * 150}: subject=") for line in lines)  # one line too


def test_warnings_are_printed_clean(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    import sa_cli.cli as cli
    from sa_cli.stats.anova import StatsWarning

    shown: list[tuple[object, ...]] = []
    monkeypatch.setattr(cli, "_default_showwarning", lambda *a: shown.append(a))
    cli._sa_warning_line("a library's \x1b[2J [/x] warning", UserWarning, "lib.py", 7)
    cli._sa_warning_line(f"ours: {HOSTILE}", StatsWarning, "anova.py", 1)
    assert shown == [("a library's \\x1b[2J [/x] warning", UserWarning, "lib.py", 7, None, None)]
    err = capsys.readouterr().err
    assert err == f"warning: ours: {clean(HOSTILE)}\n" and "\x1b" not in err


def test_seeded_fuzz_of_hostile_names_prints_them_exactly() -> None:
    """2,000 seeded strings of markup, backslashes, emoji codes and control characters: `esc` inside and
    before a tag, and `styled`, print exactly `clean(text)` (one line) and never an escape character."""
    import random

    from sa_cli.commands._common import styled

    rng = random.Random(16)
    pieces = [*"[]/\\=:;ab \x1b\x07\x00\x9b\u202e\n\t", "[/x]", "[link=http://e]", "[bold]", "\x1b[31m",
              "\x1b]8;;", ":smile:", "[[goal]]", "\\[", "\\\\[", "[x, y, z]"]
    for _ in range(2000):
        s = "".join(rng.choice(pieces) for _ in range(rng.randint(1, 30)))
        want = clean(s, newlines=False)
        for markup, expected in ((f"[bold]{esc(s)}[/bold]", want), (f"x {esc(s)}[bold]y[/bold]", f"x {want}y")):
            buf = io.StringIO()
            Console(file=buf, width=10_000, color_system=None, emoji=False).print(markup, highlight=False,
                                                                                  soft_wrap=True)
            assert buf.getvalue() == expected + "\n", repr(s)
        buf = io.StringIO()
        Console(file=buf, width=10_000, color_system=None).print(styled((s, "bold"), " t"), soft_wrap=True)
        assert buf.getvalue() == want + " t\n" and "\x1b" not in buf.getvalue(), repr(s)
