"""`sa demo [OUT]`: simulate the built-in study and run the whole analysis. Parse, call, print."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated, Any

import typer

from sa_cli.commands._common import (
    ExecutorOpt,
    ForceOpt,
    JsonOpt,
    QuietOpt,
    SchedulerOpt,
    VerboseOpt,
    done,
    echo,
    executor_option,
    print_json,
    progress_callback,
)
from sa_cli.commands._common import set_verbosity as _set_verbosity


@contextlib.contextmanager
def _stage(description: str, total: int) -> Iterator[Callable[..., Any]]:
    bar, advance = progress_callback(description, max(total, 1))
    with bar:
        yield lambda n=1, *_a: advance(n if isinstance(n, int) else 1)
    done(description)


def demo(
    out: Annotated[Path, typer.Argument(help="Output directory.")] = Path("sa-demo"),
    seed: Annotated[int, typer.Option("--seed", help="Study seed (same seed, same results).")] = 0,
    workers: Annotated[int | None, typer.Option("--workers", min=1, help="Worker processes (default: CPUs).")] = None,
    executor_kind: ExecutorOpt = "process",
    scheduler: SchedulerOpt = None,
    subjects: Annotated[
        int | None, typer.Option("--subjects", min=2, help="Scale the built-in design to N subjects.")
    ] = None,
    design: Annotated[Path | None, typer.Option("--design", help="Study design TOML instead of the built-in.")] = None,
    force: ForceOpt = False,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Simulate the built-in study, fit β, replay all four methods, test, and write OUT/report.html.

    Example:  sa demo ./sa-demo --seed 0 --force
    """
    from sa_cli.pipelines.demo import run_demo

    _set_verbosity(quiet, verbose)
    ex = executor_option(executor_kind, workers, scheduler)
    res = run_demo(out, seed=seed, workers=workers, executor=ex, design=design, n_subjects=subjects, force=force,
                   stage=_stage)
    if json_out:
        print_json({"report": res.report, "summary": res.summary_lines, "timings_s": res.timings,
                    "findings": res.findings.to_dict(orient="records"), "failures": res.failures})
        return
    for line in res.summary_lines:
        echo(line)
    echo(f"Report: {res.report.resolve()}")
