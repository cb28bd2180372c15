"""`sa stats summarize|anova`: study metrics and statistics (DESIGN §4, §8). Parse, call, print."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from sa_cli.commands._common import (
    ForceOpt,
    JsonOpt,
    QuietOpt,
    VerboseOpt,
    echo,
    info,
    print_json,
    set_verbosity,
    warn,
)
from sa_cli.errors import StatsError

if TYPE_CHECKING:
    import pandas as pd

app = typer.Typer(
    no_args_is_help=True,
    help="Metrics tables and statistics of a run directory.\n\n"
    "Example:  sa stats summarize run",
)


@app.command("summarize")
def summarize(
    run: Annotated[Path, typer.Argument(help="Run directory of `sa infer replay`.")],
    likert: Annotated[
        Path | None, typer.Option("--likert", help="Likert answers CSV (default RUN/likert.csv).")
    ] = None,
    betas: Annotated[Path | None, typer.Option("--betas", help="betas.csv of `sa fit-beta`.")] = None,
    betas_compare: Annotated[
        Path | None, typer.Option("--betas-compare", help="betas_compare.csv (default beside --betas).")
    ] = None,
    posthoc: Annotated[str, typer.Option("--posthoc", help="bonferroni or holm.")] = "bonferroni",
    config: Annotated[
        Path | None, typer.Option("--config", help="TOML file; its \\[stats] table sets inference_stages "
                                                   "(default: stage-one teleop trials, as the dissertation).")
    ] = None,
    force: ForceOpt = False,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Write metrics tables to RUN/metrics/ and per-scenario statistics to RUN/stats/.

    Example:  sa stats summarize run    (finds betas.csv through the run manifest, likert.csv beside the recordings)
    """
    from sa_cli.pipelines.summarize import summarize_run

    set_verbosity(quiet, verbose)
    res = summarize_run(run, likert=likert, betas=betas, betas_compare=betas_compare, posthoc=posthoc,
                        config_path=config, force=force, on_progress=lambda m: info(f"computing {m}"))
    for msg in res.failures:
        warn(msg)
    if json_out:
        print_json({"tables": res.tables, "findings": res.findings.to_dict(orient="records"),
                    "failures": res.failures})
        return
    info(f"wrote {len(res.tables)} tables under {run}")
    _print_table(res.findings[["id", "scenario", "n", "p", "status", "claim"]], "findings (stats/findings.csv)")


def _print_table(df: pd.DataFrame, title: str) -> None:
    """A plain, full-width text table (never truncated, copy-pasteable)."""
    echo(title)
    echo(df.to_string(index=False, na_rep="", float_format=lambda v: f"{v:.4g}"))
    echo("")


@app.command("anova")
def anova(
    table: Annotated[Path, typer.Argument(help="A long table (CSV or Parquet), e.g. RUN/metrics/subject_means.csv.")],
    dv: Annotated[str, typer.Option("--dv", help="Dependent-variable column.")],
    within: Annotated[str, typer.Option("--within", help="Within-subject factor column(s), comma-separated (≤2).")],
    subject: Annotated[str, typer.Option("--subject", help="Subject column.")],
    between: Annotated[str | None, typer.Option("--between", help="Between-subject factor (mixed design).")] = None,
    by: Annotated[str | None, typer.Option("--by", help="Run separately per combination of these columns.")] = None,
    posthoc: Annotated[
        str | None, typer.Option("--posthoc", help="Pairwise paired t-tests: bonferroni or holm.")
    ] = None,
    model: Annotated[str, typer.Option("--model", help="anova (listwise deletion) or mixedlm (all data).")] = "anova",
    out: Annotated[Path | None, typer.Option("--out", help="Write the ANOVA table here (CSV/Parquet).")] = None,
    force: ForceOpt = False,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
    verbose: VerboseOpt = False,
) -> None:
    """Repeated-measures (or mixed) ANOVA with Mauchly, Greenhouse–Geisser, partial η², post-hoc tests.

    With two within factors --posthoc also tests the interaction's simple effects: at each level of one
    factor, every pair of levels of the other (pingouin's "A * B" rows), corrected over that family.

    Example:  sa stats anova run/metrics/subject_means.csv --dv pct_correct_confident --within method --subject subject
    --subject subject --by group,interface,change_of_intent --posthoc bonferroni
    """
    import pandas as pd

    from sa_cli.outputs import read_table, write_table
    from sa_cli.stats.anova import anova_by
    from sa_cli.stats.posthoc import pairwise_ttests, simple_effects_ttests

    set_verbosity(quiet, verbose)
    if model not in ("anova", "mixedlm"):
        raise StatsError(f"--model must be anova or mixedlm, not {model!r}")
    if posthoc not in (None, "bonferroni", "holm"):
        raise StatsError(f"--posthoc must be bonferroni or holm, not {posthoc!r}")
    data = read_table(table, error=StatsError)
    within_cols = [w.strip() for w in within.split(",") if w.strip()]
    by_cols = [b.strip() for b in by.split(",")] if by else []
    if out is not None:
        from sa_cli.outputs import check_writable

        check_writable(out, force)
    try:
        aov, failures = anova_by(data, by_cols, dv, within_cols if len(within_cols) > 1 else within_cols[0],
                                 subject, between, model)  # type: ignore[arg-type]
    except StatsError as exc:
        raise StatsError(exc.message, table) from None
    for key, msg in failures:
        warn(f"{dict(zip(by_cols, key, strict=True))}: {msg}")
    post = pd.DataFrame()
    if posthoc:
        parts = []
        groups = data.groupby(by_cols, observed=True, sort=True) if by_cols else [((), data)]
        for key, part in groups:
            key = key if isinstance(key, tuple) else (key,)
            # main effects per factor; with two factors also the interaction's simple effects both ways
            tests: list[tuple[Callable[..., pd.DataFrame], str | list[str]]] = [
                (pairwise_ttests, w) for w in within_cols]
            if len(within_cols) == 2:
                tests += [(simple_effects_ttests, within_cols), (simple_effects_ttests, within_cols[::-1])]
            for func, w in tests:
                try:
                    ph = func(part, dv, w, subject, padjust=posthoc)
                except StatsError as exc:
                    warn(f"post-hoc {dict(zip(by_cols, key, strict=True))}: {exc.message}")
                    continue
                for col, val in zip(by_cols, key, strict=True):
                    ph.insert(0, col, val)
                parts.append(ph)
        post = pd.concat(parts, ignore_index=True) if parts else post
        if "at" in post.columns:
            post["at"] = post["at"].astype(object).where(post["at"].notna(), "")
    if out is not None:
        write_table(aov, out, force=force)
        if not post.empty:
            write_table(post, out.with_name(out.stem + "_posthoc" + out.suffix), force=force)
        info(f"wrote {out}")
    removed = sorted({s for s in aov.get("removed_subjects", pd.Series(dtype=str)) if s})
    if removed:
        warn(f"listwise deletion removed subject(s) {'; '.join(removed)} (use --model mixedlm to keep all data)")
    if json_out:
        effects = []
        for _, r in aov.iterrows():
            rec = {c: r[c] for c in by_cols}
            rec.update({k: r[k] for k in ("effect", "df1", "df2", "F", "p_unc", "p_gg", "eps", "np2",
                                          "sphericity_W", "sphericity_p", "n_subjects", "n_removed",
                                          "removed_subjects", "test")})
            effects.append(rec)
        ph_cols = ("contrast", *(("at",) if "at" in post.columns else ()), "a", "b", "t", "df", "p_unc", "p_corr",
                   "stars", "test")
        ph_rows = [{**{c: r[c] for c in by_cols}, **{k: r[k] for k in ph_cols}} for _, r in post.iterrows()]
        print_json({"effects": effects, "posthoc": ph_rows})
        return
    show = [*by_cols, "effect", "df1", "df2", "F", "p_unc", "p_gg", "eps", "np2", "sphericity_W", "sphericity_p"]
    if not aov.empty:
        _print_table(aov[show], aov["test"].iloc[0])
    if not post.empty:
        at = ["at"] if "at" in post.columns else []
        for test, rows in post.groupby("test", sort=False):
            _print_table(rows[[*by_cols, "contrast", *at, "a", "b", "t", "df", "p_unc", "p_corr", "stars"]], str(test))


