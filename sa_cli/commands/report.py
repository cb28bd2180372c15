"""`sa report RUN`: figures (PNG + SVG) and one self-contained report.html. Parse, call, print."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sa_cli.commands._common import (
    ForceOpt,
    JsonOpt,
    QuietOpt,
    VerboseOpt,
    WorkersOpt,
    echo,
    info,
    print_json,
    set_verbosity,
    warn,
)


def report(
    run: Annotated[Path, typer.Argument(help="Run directory of `sa infer replay` (summarized if needed).")],
    out: Annotated[Path | None, typer.Option("--out", help="Output directory (default: RUN).")] = None,
    examples: Annotated[int, typer.Option("--examples", min=0, help="Example trials with belief traces.")] = 2,
    workers: WorkersOpt = 1,
    force: ForceOpt = False,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Draw the study figures (Fig 6.5–6.11, belief traces, 3-D paths) and write report.html.

    Example:  sa report run
    """
    from sa_cli.report.html import build_report

    set_verbosity(quiet, verbose)
    if not (run / "stats" / "findings.csv").exists():  # the report reads RUN only: summarize it first
        from sa_cli.outputs import require_complete
        from sa_cli.pipelines.summarize import summarize_run

        if (run / "trials.parquet").exists():
            require_complete(run)
        info("report: summarizing")
        summarize_run(run, force=force)
    res = build_report(run, out, force=force, examples=examples, workers=workers,
                       on_progress=lambda m: info(f"report: {m}"))
    for s in res.skipped:
        warn(f"not drawn: {s}")
    if json_out:
        print_json({"report": res.html, "figures": res.figures, "skipped": res.skipped})
        return
    info(f"{len(res.figures)} figure files in {res.html.parent / 'figures'}")
    echo(str(res.html))
