"""The `sa` command line: one Typer app assembled from the modules in `sa_cli/commands/`.

Every `SaError` becomes one line on stderr naming the file and the problem, with exit code 2 (1 for
a failed requested check); `--debug`, anywhere on the command line, shows the traceback instead. Messages
are printed as plain text (`sa_cli.commands._common.error_line`): a path or id holding ``[/x]`` or an
escape sequence prints as written.
"""

from __future__ import annotations

import importlib
import inspect
import os
import sys
import warnings
from collections.abc import Iterator, MutableMapping
from typing import Annotated, Any

import typer
import typer.main
from typer.core import TyperCommand, TyperGroup
from typer.models import CommandInfo, TyperInfo

from sa_cli import __version__
from sa_cli.commands._common import clean, configure_consoles, error_line, state
from sa_cli.errors import SaError

# (module, attribute, name, kind): kind "group" adds a Typer sub-app, "command" a single command.
_REGISTRY: list[tuple[str, str, str, str]] = [
    ("log", "app", "log", "group"),
    ("simulate", "app", "simulate", "group"),
    ("infer", "app", "infer", "group"),
    ("fit_beta", "fit_beta", "fit-beta", "command"),
    ("stats", "app", "stats", "group"),
    ("report", "report", "report", "command"),
    ("perceive", "app", "perceive", "group"),
    ("robot", "app", "robot", "group"),
    ("bmi", "app", "bmi", "group"),
    ("demo", "demo", "demo", "command"),
    ("study", "app", "study", "group"),
]


class _Commands(MutableMapping[str, Any]):
    """The root's subcommands, each built (its options read from its signature) on first use.

    Typer builds every command of every group to answer ``sa --help``, evaluating ~60 signatures; here
    ``sa log info ...`` builds only ``log`` and ``sa --help`` builds none (it lists `summaries`).
    The order is Typer's: single commands first, then groups, each in registry order.
    """

    def __init__(self, registry: list[tuple[str, str, str, str]]) -> None:
        self._sources: dict[str, tuple[str, object]] = {}
        for kind in ("command", "group"):
            for module_name, attr, name, k in registry:
                if k != kind:
                    continue
                try:
                    module = importlib.import_module(f"sa_cli.commands.{module_name}")
                except ModuleNotFoundError as exc:
                    if exc.name == f"sa_cli.commands.{module_name}":
                        continue  # command group not built yet
                    raise
                self._sources[name] = (kind, getattr(module, attr))
        self._built: dict[str, Any] = {}

    def _info(self, name: str) -> CommandInfo | TyperInfo:
        kind, obj = self._sources[name]
        if kind == "group":
            assert isinstance(obj, typer.Typer)
            return TyperInfo(obj, name=name)
        single = typer.Typer()
        assert callable(obj)
        single.command(name)(obj)
        return single.registered_commands[0]

    def summary(self, name: str) -> Any:
        """The command's name, help and panel without its options (what the root's --help lists)."""
        if self._sources[name][0] == "built":  # added as a click command (`add_command`)
            return self._built[name]
        info = self._info(name)
        mode = app.rich_markup_mode
        if isinstance(info, TyperInfo):
            s = typer.main.solve_typer_info_defaults(info)
            return TyperGroup(name=name, help=s.help, short_help=s.short_help, hidden=s.hidden,
                              deprecated=s.deprecated, rich_markup_mode=mode, rich_help_panel=s.rich_help_panel)
        assert info.callback is not None
        help_text = inspect.getdoc(info.callback) if info.help is None else inspect.cleandoc(info.help)
        return TyperCommand(name=name, help=help_text, short_help=info.short_help, hidden=info.hidden,
                            deprecated=info.deprecated, rich_markup_mode=mode, rich_help_panel=info.rich_help_panel)

    def __getitem__(self, name: str) -> Any:
        if name not in self._built:
            info = self._info(name)  # KeyError for an unknown name, as a dict
            if isinstance(info, TyperInfo):
                self._built[name] = typer.main.get_group_from_info(
                    info, pretty_exceptions_short=app.pretty_exceptions_short,
                    rich_markup_mode=app.rich_markup_mode, suggest_commands=app.suggest_commands)
            else:
                self._built[name] = typer.main.get_command_from_info(
                    info, pretty_exceptions_short=app.pretty_exceptions_short, rich_markup_mode=app.rich_markup_mode)
        return self._built[name]

    def __setitem__(self, name: str, command: Any) -> None:
        self._sources.setdefault(name, ("built", command))
        self._built[name] = command

    def __delitem__(self, name: str) -> None:
        del self._sources[name]
        self._built.pop(name, None)

    def __contains__(self, name: object) -> bool:
        return name in self._sources  # without building it

    def __iter__(self) -> Iterator[str]:
        return iter(self._sources)

    def __len__(self) -> int:
        return len(self._sources)


class _Root(TyperGroup):
    """The `sa` group: subcommands from `_Commands`; its own --help lists their summaries only."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.commands = _Commands(_REGISTRY)
        self._listing = False

    def list_commands(self, ctx: Any) -> list[str]:
        return list(self.commands)  # the names, without building the commands

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        commands = self.commands
        if self._listing and isinstance(commands, _Commands) and cmd_name in commands:
            return commands.summary(cmd_name)
        return commands.get(cmd_name)

    def format_help(self, ctx: Any, formatter: Any) -> None:
        self._listing = True
        try:
            super().format_help(ctx, formatter)
        finally:
            self._listing = False


app = typer.Typer(
    name="sa",
    cls=_Root,
    help=(
        "Shared-autonomy user studies without ROS: read recordings, replay intent inference, fit β, "
        "compute statistics, draw figures, re-run perception and robot runs.\n\n"
        "Example:  sa demo ./sa-demo --seed 0 --force    (simulate a study and analyse it end to end)"
    ),
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

def _version(value: bool) -> None:
    if value:
        typer.echo(f"sa {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks for errors.")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print only errors and results.")] = False,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Print more detail.")] = False,
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")
    ] = False,
) -> None:
    state.debug, state.quiet, state.verbose = debug, quiet, verbose
    configure_consoles()


_SA_DIR = os.path.dirname(os.path.abspath(__file__)) + os.sep


def _is_ours(category: type[Warning], filename: str) -> bool:
    """A warning of sa's: its category is ours, or it was raised (or re-emitted) from sa's own code.

    The second covers sa's plain `UserWarning`s, warnings `load_many` re-emits from the readers (those
    name the recording), and numpy's RuntimeWarnings on a line of sa (an overflow in a fit): printing
    them with Python's file:line and source line only points at sa's source, not at the input.
    """
    return category.__module__.startswith("sa_cli.") or os.path.abspath(filename).startswith(_SA_DIR)


def _sa_warning_line(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                     file: object = None, line: str | None = None) -> None:
    """`sa`'s own warnings (StatsWarning, UnknownTypeWarning, ...) as one `warning:` line, not Python's format.

    With --debug every warning keeps Python's format (where it was raised).
    """
    if _is_ours(category, filename) and not state.debug:
        from sa_cli.commands._common import warn

        warn(message)
    else:
        # another library's: Python's format, its text with control characters made visible
        _default_showwarning(clean(message), category, filename, lineno, file, line)  # type: ignore[arg-type]


_default_showwarning = warnings.showwarning


def main(argv: list[str] | None = None) -> None:
    """Entry point of the `sa` console script."""
    warnings.showwarning = _sa_warning_line
    args = _debug_first(sys.argv[1:] if argv is None else list(argv))
    state.debug = bool(args) and args[0] == "--debug"
    try:
        # standalone mode: Typer/Click report usage errors themselves (exit 2) and exit with the
        # command's code; everything else propagates to the handlers below.
        app(args=args, prog_name="sa")
    except SaError as exc:
        if state.debug:
            raise
        error_line(exc)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        error_line("", "interrupted")
        sys.exit(130)
    except Exception as exc:
        if state.debug:
            raise
        error_line(f"{type(exc).__name__}: {exc} (rerun with --debug for the traceback)", "internal error:")
        sys.exit(3)


def _debug_first(args: list[str]) -> list[str]:
    """`args` with every ``--debug`` before a ``--`` moved to the front, where the root option is parsed.

    So ``sa log info x.mcap --debug`` works like ``sa --debug log info x.mcap``.
    """
    end = args.index("--") if "--" in args else len(args)
    head = [a for a in args[:end] if a != "--debug"]
    if len(head) == end:
        return args
    return ["--debug", *head, *args[end:]]
