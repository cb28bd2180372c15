"""Study metrics and statistics (DESIGN §4): tidy tables in, tidy tables out (pingouin style)."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sa_cli.stats.anova import anova_by, mixedlm_anova, rm_anova
    from sa_cli.stats.metrics import (
        assistance_means,
        binned_metrics,
        human_inference_table,
        load_run,
        subject_means,
        trial_metrics,
    )
    from sa_cli.stats.posthoc import adjust_pvalues, pairwise_ttests, stars, welch_ttest
    from sa_cli.stats.subjective import likert_summary, likert_wilcoxon

# Names load their module on first use (PEP 562): `sa_cli.stats.metrics` (used by `sa infer replay`) does not
# pull in scipy.stats through anova/posthoc/subjective (~1.3 s of a replay's start-up).
_HOME = {
    "anova_by": "anova", "mixedlm_anova": "anova", "rm_anova": "anova",
    "assistance_means": "metrics", "binned_metrics": "metrics", "human_inference_table": "metrics",
    "load_run": "metrics", "subject_means": "metrics", "trial_metrics": "metrics",
    "adjust_pvalues": "posthoc", "pairwise_ttests": "posthoc", "stars": "posthoc", "welch_ttest": "posthoc",
    "likert_summary": "subjective", "likert_wilcoxon": "subjective",
}


def __getattr__(name: str) -> object:
    if name in _HOME:
        value = getattr(importlib.import_module(f"sa_cli.stats.{_HOME[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")

__all__ = [
    "adjust_pvalues", "anova_by", "assistance_means", "binned_metrics", "human_inference_table", "likert_summary",
    "likert_wilcoxon", "load_run", "mixedlm_anova", "pairwise_ttests", "rm_anova", "stars", "subject_means",
    "trial_metrics", "welch_ttest",
]
