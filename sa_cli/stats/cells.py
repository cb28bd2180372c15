"""Subject × cell aggregates: the one home of "one value per subject and cell" (dissertation §6.6).

A repeated-measures test needs one value per subject × cell; a trial table has many trials per cell.
:func:`aggregate_by` reduces them: the ``aggregate`` (mean or median) of each metric over the cell's
trials, NaN trials left out of each metric, ``n_trials`` counting every trial of the cell. The study
analysis (`sa_cli.study.analysis.aggregate_cells`) names the cell from a design; the chapter-6 metrics
(`sa_cli.stats.metrics.subject_means`, `assistance_means`) from their scenario columns.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import pandas as pd

Aggregate = Literal["mean", "median"]


def aggregate_by(data: pd.DataFrame, metrics: Sequence[str], keys: Sequence[str],
                 aggregate: Aggregate = "mean") -> pd.DataFrame:
    """One row per combination of ``keys`` (sorted): ``keys``, ``n_trials``, then the ``aggregate`` of each
    metric over the rows of that combination (NaN left out).

    Args:
        data: one row per trial.
        metrics: the columns aggregated.
        keys: the cell's columns (the subject first, then scenario, between and within columns).
        aggregate: ``mean`` or ``median``.

    Returns:
        The aggregates, keys as columns.
    """
    g = data.groupby(list(keys), observed=True, sort=True)
    agg = g[list(metrics)].agg(aggregate)
    agg.insert(0, "n_trials", g.size())
    return agg.reset_index()
