"""The per-subject log-loss curve over β (the ``betas_curves.csv`` of `sa fit-beta`), with β* marked.

Built without pyplot (no global state, any backend), like :mod:`sa_cli.report.figures`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from sa_cli.errors import StatsError
from sa_cli.report.figures import save_figure


def plot_beta_curves(
    curves: pd.DataFrame,
    betas: pd.DataFrame | None = None,
    *,
    path: str | Path | None = None,
    force: bool = False,
    title: str = "RBII-2 log-loss over β per subject",
) -> Figure:
    """One line per subject: mean training log-loss against β (log axis); β* marked when `betas` is given.

    Args:
        curves: columns subject, beta, logloss (``betas_curves.csv``).
        betas: optional ``betas.csv`` table (subject, beta, logloss[, at_bound]): β* drawn as a dot
            (hollow when at a bound of the grid).
        path: also save the figure there (format from the suffix, PNG without one; `figures.save_figure`).
        force: overwrite `path`.
        title: the axes title.

    Returns:
        The figure.

    Raises:
        StatsError: `curves` lacks a column.
        OutputExistsError: `path` exists and not `force`.
    """
    missing = {"subject", "beta", "logloss"} - set(curves.columns)
    if missing:
        raise StatsError(f"curve table lacks column(s) {', '.join(sorted(missing))}")
    fig = Figure(figsize=(6.4, 4.2), constrained_layout=True)
    ax = fig.add_subplot()
    subjects = list(dict.fromkeys(curves["subject"].astype(str)))
    cmap = _colors(len(subjects))
    star = None if betas is None else betas.assign(subject=betas["subject"].astype(str)).set_index("subject")
    for subject, colour in zip(subjects, cmap, strict=True):
        rows = curves[curves["subject"].astype(str) == subject].sort_values("beta")
        ax.plot(rows["beta"], rows["logloss"], color=colour, lw=1.2, label=subject)
        if star is not None and subject in star.index:
            r = star.loc[subject]
            hollow = bool(r.get("at_bound", False))
            ax.plot([r["beta"]], [r["logloss"]], "o", ms=5, color=colour,
                    mfc="none" if hollow else colour, zorder=3)
    ax.set_xscale("log")
    ax.set_xlabel("rationality index β (1/rad)")
    ax.set_ylabel("mean log-loss (nats)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.25)
    if len(subjects) <= 12:
        ax.legend(fontsize="small", ncols=2 if len(subjects) > 6 else 1, title="subject")
    if path is not None:
        p = Path(path)
        save_figure(fig, p.parent, p.stem, force, formats=(p.suffix.lstrip(".") or "png",), dpi=150)
    return fig


def _colors(n: int) -> list[tuple[float, float, float, float]]:
    from matplotlib import colormaps

    cmap = colormaps["viridis"]
    return [cmap(v) for v in np.linspace(0.0, 0.9, max(n, 1))][:n]
