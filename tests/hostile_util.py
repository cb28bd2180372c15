"""Shared helpers of the hostile-input tests (tests/test_hostile_*.py): run `sa` in-process, check outcomes."""

from __future__ import annotations

from pathlib import Path

import pytest

from sa_cli.cli import main


def sa(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    """Run ``sa ARGS`` through `sa_cli.cli.main`; (exit code, stdout, stderr)."""
    capsys.readouterr()
    try:
        main([str(a) for a in args])
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def error_lines(err: str) -> list[str]:
    """The non-blank lines of stderr."""
    return [line for line in err.splitlines() if line.strip()]


def assert_file_error(code: int, err: str, name: str | Path, *words: str) -> str:
    """Exit 2, the problem on one line that names `name` (and holds `words`); no traceback, no multi-line dump.

    A single-file command prints one ``error:`` line; a batch command may print the file's line as a
    warning and a closing ``error:`` line (no input could be read), so at most two lines are allowed.
    """
    lines = error_lines(err)
    assert code == 2, (code, err)
    assert "Traceback" not in err and "internal error" not in err, err
    assert 1 <= len(lines) <= 2, err
    hits = [line for line in lines if str(name) in line and all(w in line for w in words)]
    assert hits, (str(name), words, err)
    return hits[0]


def assert_clean(code: int, err: str) -> None:
    """Exit 0, 1 or 2 and no traceback / internal error (exit 3)."""
    assert code in (0, 1, 2), (code, err)
    assert "Traceback" not in err and "internal error" not in err, err
