"""Shared pieces of the command modules: consoles, common options, progress bars, JSON printing.

Printing: every piece of text that is not ours (paths, trial ids, topic names, error messages, anything
read from a recording or an input) is printed through `clean` (control characters made visible, so an
ANSI escape in a recording cannot reach the terminal) and, inside rich markup, `esc` (markup escaped, so
``[/x]`` or ``[link=…]`` in a name prints as written). `info`, `warn`, `out` and the CLI's error handler
print their message as plain text: no markup, no emoji codes, no highlighting.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

import typer
from rich.console import Console
from rich.text import Text

if TYPE_CHECKING:  # rich.progress and sa_cli.outputs are imported where used: `sa --help` needs neither
    from rich.progress import Progress

T = TypeVar("T")

console = Console(emoji=False)  # ":smile:" in a name prints as written
err_console = Console(stderr=True, emoji=False)

# C0 controls but newline and tab, DEL, C1 controls, and the Unicode bidirectional overrides/isolates
# (which reorder what a terminal shows).
_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")
_CONTROL_NL = re.compile(r"[\x00-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")
# Width of a console that is not a terminal (piped, redirected): wide enough that no line is cut or wrapped.
PIPE_WIDTH = 10_000


def _visible(match: re.Match[str]) -> str:
    code = ord(match.group())
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}"


def clean(text: object, newlines: bool = True) -> str:
    """`text` as a string with every control character shown as its escape (ESC -> ``\\x1b``).

    Tabs are kept, and newlines unless `newlines` is False. Use on anything read from a recording or an
    input before printing it.
    """
    s = str(text)
    pattern = _CONTROL if newlines else _CONTROL_NL
    return pattern.sub(_visible, s) if pattern.search(s) else s


_BRACKET = re.compile(r"(\\*)\[")
_TAG_START = re.compile(r"\[[a-z#/@][^[]*?]")  # what rich's markup parser takes for a tag


def esc(text: object) -> str:
    """`text` for interpolating into a rich markup string: one line, control characters visible, markup escaped.

    Prefer `styled` (no markup at all); `esc` is exact except that trailing backslashes are written for a
    tag that follows (``[bold]{esc(x)}[/bold]``), as rich's own `escape` does.
    """
    s = clean(text, newlines=False)

    def one(m: re.Match[str]) -> str:
        slashes = m.group(1)
        if _TAG_START.match(s, m.end() - 1):  # a would-be tag: rich reads 2k+1 backslashes as k and a literal "["
            return slashes * 2 + "\\["
        return (slashes + "\\" if slashes else "") + "["  # plain text: rich turns one "\\[" into "["

    s = _BRACKET.sub(one, s)
    trailing = len(s) - len(s.rstrip("\\"))
    return s + "\\" * trailing


def styled(*parts: object) -> Text:
    """A line of plain text with styles and no markup: each part a value or a (value, style) pair.

    Example: ``console.print(styled((path, "bold"), f": {n} points"))``; values are `clean`-ed (one line).
    """
    text = Text()
    for part in parts:
        value, style = part if isinstance(part, tuple) else (part, "")
        text.append(clean(value, newlines=False), style=style or None)
    return text


def configure_consoles() -> None:
    """Consoles that are not terminals (output piped or redirected) do not cut lines at 80 columns.

    ``$COLUMNS``, when set, is respected (rich reads it).
    """
    for c in (console, err_console):
        if not c.is_terminal and not os.environ.get("COLUMNS"):
            c.width = PIPE_WIDTH


class _State:
    """Process-wide CLI flags set by the root callback (only the CLI reads them)."""

    debug: bool = False
    quiet: bool = False
    verbose: bool = False


state = _State()

ForceOpt = Annotated[bool, typer.Option("--force", help="Overwrite existing outputs.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print the result as JSON on stdout.")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="Print only errors and the result.")]
VerboseOpt = Annotated[bool, typer.Option("--verbose", "-v", help="Print more detail.")]
MapOpt = Annotated[
    str,
    typer.Option("--map", help="Topic map: auto (the built-in map that fits each recording's topics), sa, kinova "
                               "or a TOML file (docs/log-format.md)."),
]
ConfigOpt = Annotated[
    Path | None, typer.Option("--config", help="TOML config file (see docs/ for every option).")
]
SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override one config option, e.g. --set rbii.kappa=0.4 (repeatable)."),
]
CacheOpt = Annotated[Path | None, typer.Option("--cache", help="Decode cache directory (default ~/.cache/sa).")]
NoCacheOpt = Annotated[bool, typer.Option("--no-cache", help="Do not read or write the decode cache.")]
GoalsOpt = Annotated[
    Path | None, typer.Option("--goals", help="Goals TOML ([\\[goal]] name, position, orientation).")
]
StrictOpt = Annotated[
    bool,
    typer.Option("--strict", help="Exit 2 if any input failed (after the others are written); without it bad "
                                  "inputs are listed and skipped."),
]
if TYPE_CHECKING:
    from sa_cli.parallel import ExecutorConfig
    from sa_cli.parallel import Progress as ProgressCallback
    from sa_cli.replay.load import LoadOptions

WorkersOpt = Annotated[int, typer.Option("--workers", min=1, help="Worker processes (results are identical).")]
ExecutorOpt = Annotated[
    str, typer.Option("--executor", help="process (default: --workers processes here) or dask (dask.distributed).")
]
SchedulerOpt = Annotated[
    str | None, typer.Option("--scheduler", help="dask scheduler address, e.g. tcp://10.0.0.5:8786 "
                                                 "(default: a local cluster of --workers processes).")
]


def executor_option(kind: str, workers: int | None, scheduler: str | None) -> ExecutorConfig | None:
    """The `ExecutorConfig` of --executor/--workers/--scheduler; None for plain worker processes.

    Raises:
        ConfigError: an unknown executor, or --scheduler without --executor dask.
    """
    from sa_cli.parallel import executor

    ex = executor(kind, workers or 1, scheduler)
    return ex if ex.kind != "process" else None


def load_options(topic_map: str = "auto", *, rate: float | None = 10.0, cache: Path | None = None,
                 no_cache: bool = False, goals: Path | None = None, command_timeout: float = 0.5) -> LoadOptions:
    """The `LoadOptions` of the shared reading options: --map, --rate, --cache, --no-cache, --goals,
    --command-timeout (each command passes the ones it has; the defaults are `LoadOptions`' own).

    `rate` None is passed on as None: `sa infer replay` then takes the config's rate.

    Raises:
        ConfigError: a bad value (a rate that is not a number of Hz, a negative timeout).
    """
    from sa_cli.replay.load import LoadOptions

    return LoadOptions(topic_map=topic_map, rate=rate, cache_dir=cache, use_cache=not no_cache, goals=goals,
                       command_timeout=command_timeout)


def check_strict(strict: bool, failures: Iterable[object], total: int | None = None, what: str = "input(s)",
                 path: str | Path | None = None) -> None:
    """Raise `PartialFailure` (exit 2) when `strict` and any of `failures` (listed before this is called).

    `total` is the number of inputs, `what` what they are ("recording(s)"), `path` what was written.
    """
    from sa_cli.errors import PartialFailure

    failed = len(list(failures))
    if strict and failed:
        raise PartialFailure.of(failed, total, what, path)


def set_verbosity(quiet: bool = False, verbose: bool = False) -> None:
    """Apply a command's --quiet/--verbose on top of the global ones."""
    state.quiet = state.quiet or quiet
    state.verbose = state.verbose or verbose


def _plain(message: object, prefix: str = "", style: str = "") -> Text:
    body = clean(message)
    if not prefix:
        return Text(body)
    return Text.assemble((prefix, style), " ", body) if body else Text(prefix, style)


def info(message: object) -> None:
    """A progress/status line on stderr, printed as plain text (suppressed by --quiet)."""
    if not state.quiet:
        err_console.print(_plain(message), highlight=False, soft_wrap=True)


def done(message: object) -> None:
    """A status line with a green check mark on stderr (suppressed by --quiet)."""
    if not state.quiet:
        err_console.print(_plain(message, "✓", "green"), highlight=False, soft_wrap=True)


def warn(message: object) -> None:
    """A warning line on stderr, printed as plain text (always shown)."""
    err_console.print(_plain(message, "warning:", "yellow"), highlight=False, soft_wrap=True)


def error_line(message: object, prefix: str = "error:") -> None:
    """The one line of an error on stderr: a red prefix and the message as plain text."""
    err_console.print(_plain(message, prefix, "red"), highlight=False, soft_wrap=True)


def echo(message: object = "") -> None:
    """A result line on stdout, plain text (control characters made visible)."""
    typer.echo(clean(message))


def print_json(obj: Any) -> None:
    """Print `obj` as JSON on stdout (plain, machine-readable)."""
    from sa_cli.outputs import to_jsonable

    typer.echo(json.dumps(to_jsonable(obj), indent=2))


def failure_list(failures: Iterable[Any]) -> list[dict[str, str]]:
    """Failures as ``[{"path": ..., "error": ...}]`` from (path, message) pairs or dicts ("error"/"message")."""
    out: list[dict[str, str]] = []
    for f in failures:
        if isinstance(f, dict):
            out.append({"path": str(f.get("path", "")), "error": str(f.get("error", f.get("message", "")))})
        else:
            path, message = f
            out.append({"path": str(path), "error": str(message)})
    return out


def print_records(records: Iterable[Any], failures: Iterable[Any] = (), **extra: Any) -> None:
    """--json of a command that gives one record per input: ``{"records": [...], "failures": [...]}``.

    The same shape for one input and for many (docs/outputs.md, "--json"); `extra` keys come first.
    """
    print_json({**extra, "records": list(records), "failures": failure_list(failures)})


def print_result(result: Any, failures: Iterable[Any] | None = None) -> None:
    """--json of a command that gives one result from all its inputs: its fields plus ``"failures"``.

    `failures` defaults to the result's own ``failures`` field, normalized by `failure_list`.
    """
    from sa_cli.outputs import to_jsonable

    doc = to_jsonable(result)
    doc["failures"] = failure_list((doc.get("failures") or []) if failures is None else failures)
    print_json(doc)


def bar_hidden() -> bool:
    """Progress bars are hidden with --quiet and when stderr is not a terminal.

    On a non-interactive console rich's `Progress` draws nothing but prints an empty line when it stops,
    which put a blank line before the error or result line of piped or logged output.
    """
    return state.quiet or not err_console.is_interactive


def progress(items: Iterable[T], description: str, total: int | None = None) -> Iterator[T]:
    """Iterate with a rich progress bar on stderr (hidden with --quiet or when not a terminal)."""
    items = list(items) if total is None and not hasattr(items, "__len__") else items
    n = total if total is not None else len(items)  # type: ignore[arg-type]
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=err_console, disable=bar_hidden(), transient=True,
    ) as bar:
        task = bar.add_task(esc(description), total=n)
        for item in items:
            yield item
            bar.advance(task)


def progress_callback(description: str, total: int) -> tuple[Progress, ProgressCallback]:
    """A rich Progress and its `advance(n=1)`, a `sa_cli.parallel.Progress` for functions that take `on_progress`.

    Use as::

        bar, advance = progress_callback("Replaying", n)
        with bar:
            run(..., on_progress=advance)
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    bar = Progress(
        TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=err_console, disable=bar_hidden(), transient=True,
    )
    task = bar.add_task(esc(description), total=total)

    def advance(n: int = 1) -> None:
        bar.advance(task, n)

    return bar, advance
