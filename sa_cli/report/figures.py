"""Figures of DESIGN §4 (dissertation Fig 6.5–6.11), per-trial belief traces and 3-D paths.

Every function takes tidy tables (those of :mod:`sa_cli.stats.metrics` / RUN/stats) or a `Trial`
and returns a :class:`matplotlib.figure.Figure` built without pyplot (no global state, any backend);
:func:`save_figure` writes it as PNG and SVG atomically. Colours are fixed per method
(:data:`METHOD_COLORS`) so a method looks the same in every figure; every axis names its unit.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from sa_cli.algorithms.inference import METHODS
from sa_cli.outputs import atomic_path
from sa_cli.stats.metrics import is_probabilistic

#: One colour per method / assistance condition, used by every figure.
METHOD_COLORS = {
    "amnesic": "#7f7f7f", "memory": "#ff7f0e", "rbii1": "#1f77b4", "rbii2": "#2ca02c",
    "javdani": "#9467bd", "dft": "#8c564b", "argall-bayes": "#e377c2", "teleop": "#222222",
    "human": "#d62728", "own": "#2ca02c", "other": "#bcbd22",
}
METHOD_LABELS = {"amnesic": "Amnesic", "memory": "Memory-based", "rbii1": "RBII-1", "rbii2": "RBII-2",
                 "teleop": "Teleop", "human": "Human observers", "javdani": "Javdani", "dft": "DFT",
                 "argall-bayes": "Argall Bayes"}
INTERFACE_LABELS = {"joystick3": "Joystick", "joystick2": "2-axis joystick", "snp": "Sip-N-Puff",
                    "headarray": "Head array", "bmi": "BMI"}
METHOD_ORDER = ["amnesic", "memory", "rbii1", "rbii2", "javdani", "dft", "argall-bayes"]
ASSISTANCE_ORDER = ["teleop", "rbii1", "rbii2"]


def color(name: str) -> str:
    """The colour of a method/condition (a stable fallback for unknown names)."""
    if name in METHOD_COLORS:
        return METHOD_COLORS[name]
    palette = ["#17becf", "#aec7e8", "#ffbb78", "#98df8a", "#c5b0d5"]
    return palette[sum(map(ord, name)) % len(palette)]


def label(name: str) -> str:
    """Display name of a method, interface or condition."""
    return METHOD_LABELS.get(name, INTERFACE_LABELS.get(name, str(name)))


def _order(values: Sequence[str], order: Sequence[str]) -> list[str]:
    vals = list(dict.fromkeys(values))
    return [v for v in order if v in vals] + sorted(v for v in vals if v not in order)


def save_figure(fig: Figure, out_dir: str | Path, name: str, force: bool = False,
                formats: Sequence[str] = ("png", "svg"), dpi: int = 120) -> list[Path]:
    """Write ``name.png`` (120 dpi) and ``name.svg`` into ``out_dir`` atomically (byte-reproducible): the one
    figure writer of the package.

    Args:
        fig: the figure.
        out_dir: directory (created).
        name: file stem.
        force: overwrite existing files.
        formats: the formats written (default PNG and SVG).
        dpi: resolution of the raster formats.

    Returns:
        The paths, in the order of ``formats``.

    Raises:
        OutputExistsError: a file exists and not ``force``.
    """
    import matplotlib

    out = []
    for ext in formats:
        path = Path(out_dir) / f"{name}.{ext}"
        # fixed SVG ids and no date: the same data give byte-identical files
        with atomic_path(path, force) as tmp, matplotlib.rc_context({"svg.hashsalt": "sa-report"}):
            fig.savefig(tmp, format=ext, dpi=dpi, metadata={"Date": None} if ext == "svg" else None)
        out.append(path)
    return out


def _subject_curve(binned: pd.DataFrame, value: str, keys: list[str]) -> pd.DataFrame:
    """Mean ± standard error over subjects (subject means over trials first) per keys × bin."""
    per_subject = binned.groupby([*keys, "subject", "frac_mid"], observed=True)[value].mean().reset_index()
    g = per_subject.groupby([*keys, "frac_mid"], observed=True)[value]
    out = g.agg(["mean", "std", "count"]).reset_index()
    out["se"] = out["std"] / np.sqrt(out["count"].clip(lower=1))
    return out


def _panels(binned: pd.DataFrame) -> list[tuple[str, str]]:
    combos = binned[["group", "interface"]].drop_duplicates().sort_values(["group", "interface"])
    return [tuple(r) for r in combos.to_numpy()]


def _coi_rows(binned: pd.DataFrame) -> list[bool | None]:
    """The change-of-intent rows of Fig 6.6/6.7 (no change, change), or one row without the column."""
    if "change_of_intent" not in binned.columns or binned.empty:
        return [None]
    rows: list[bool | None] = [*sorted({bool(v) for v in binned["change_of_intent"]})]
    return rows


def _curve_figure(binned: pd.DataFrame, value: str, ylabel: str, title: str,
                  methods: Sequence[str] | None = None, ylim: tuple[float, float] | None = None) -> Figure:
    data = binned if methods is None else binned[binned["method"].isin(methods)]
    if "inference" in data.columns:  # the trials the inference statistics use (stage-one teleop, no β training)
        data = data[data["inference"].astype(bool)]
    data = data.dropna(subset=[value])
    panels = _panels(data) or [("", "")]
    rows = _coi_rows(data)
    fig = Figure(figsize=(4.2 * len(panels), 3.3 * len(rows) + 0.4), layout="constrained")
    grid = fig.subplots(len(rows), len(panels), squeeze=False, sharey=True, sharex=True)
    keys = ["group", "interface", "method"] + (["change_of_intent"] if rows != [None] else [])
    curve = _subject_curve(data, value, keys) if len(data) else pd.DataFrame()
    for r, coi in enumerate(rows):
        for ax, (group, interface) in zip(grid[r], panels, strict=True):
            part = curve
            if len(curve):
                part = curve[(curve["group"] == group) & (curve["interface"] == interface)]
                if coi is not None:
                    part = part[part["change_of_intent"].astype(bool) == coi]
            for method in _order(part["method"] if len(part) else [], METHOD_ORDER):
                c = part[part["method"] == method].sort_values("frac_mid")
                ax.plot(c["frac_mid"], c["mean"], marker="o", ms=3, color=color(method), label=label(method))
                ax.fill_between(c["frac_mid"], c["mean"] - c["se"], c["mean"] + c["se"], color=color(method),
                                alpha=0.2, linewidth=0)
            head = f"{label(interface)} · {group.replace('_', ' ')}" if interface else title
            if coi is not None:
                head += " · " + ("change of intent" if coi else "no change")
            ax.set_title(head, fontsize=9)
            ax.set_xlim(0, 1)
            if ylim:
                ax.set_ylim(*ylim)
            ax.grid(alpha=0.3)
        grid[r][0].set_ylabel(ylabel)
    for ax in grid[-1]:
        ax.set_xlabel("fraction of trajectory observed (–)")
    grid[0][-1].legend(fontsize=8, loc="best")
    fig.suptitle(title)
    return fig


def fig_correct_confident(binned: pd.DataFrame) -> Figure:
    """Fig 6.6: correct & confident (% of steps) vs fraction observed, per method, interface and group.

    Args:
        binned: ``metrics/binned_metrics`` (only its ``inference`` trials are drawn: stage-one teleop, never
            the β-training trials).

    Returns:
        One panel per group × interface (columns) × change of intent (rows), one line (± SE over subjects)
        per method.
    """
    return _curve_figure(binned, "pct_correct_confident", "correct & confident (% of steps)",
                         "Fig 6.6 — correct and confident predictions", ylim=(0, 100))


def fig_logloss_curve(binned: pd.DataFrame) -> Figure:
    """Fig 6.7: mean log-loss (nats) vs fraction observed for the probabilistic methods.

    Args:
        binned: ``metrics/binned_metrics``.

    Returns:
        One panel per group × interface, one line (± SE) per probabilistic method (Amnesic has none).
    """
    flags = {name: bool(m.probabilistic) for name, m in METHODS.items()}
    methods = [m for m in binned["method"].unique()
               if is_probabilistic(m, binned.loc[binned["method"] == m, "mean_logloss"], flags)]
    return _curve_figure(binned, "mean_logloss", "log-loss (nats)", "Fig 6.7 — log-loss over the trajectory",
                         methods=methods)


def _bracket(ax, x1: float, x2: float, y: float, text: str, h: float) -> None:
    ax.plot([x1, x1, x2, x2], [y, y + h, y + h, y], color="black", linewidth=0.8)
    ax.text((x1 + x2) / 2, y + h, text, ha="center", va="bottom", fontsize=8)


def _bars_with_brackets(ax, means: pd.DataFrame, order: list[str], posthoc: pd.DataFrame | None,
                        value: str = "mean") -> None:
    """Bars (mean ± SE) per level with significance brackets for significant post-hoc pairs."""
    m = means.set_index("level").reindex(order)
    xs = np.arange(len(order))
    ax.bar(xs, m[value], yerr=m["se"], color=[color(o) for o in order], capsize=3, edgecolor="black", linewidth=0.5)
    ax.set_xticks(xs, [label(o) for o in order], rotation=20)
    top = float(np.nanmax((m[value] + m["se"].fillna(0)).to_numpy())) if len(m) else 1.0
    h = 0.04 * (top if top > 0 else 1.0)
    y = top + h
    if posthoc is not None and len(posthoc):
        sig = posthoc[posthoc["stars"].isin(["*", "**", "***"]) & posthoc["a"].isin(order) & posthoc["b"].isin(order)]
        if "omnibus_significant" in sig.columns:  # a post-hoc bracket only after a significant omnibus test
            sig = sig[sig["omnibus_significant"].astype(str).str.lower() == "true"]
        span = [abs(order.index(a) - order.index(b)) for a, b in zip(sig["a"], sig["b"], strict=True)]
        for _, r in sig.assign(span=span).sort_values("span", kind="mergesort").iterrows():
            _bracket(ax, order.index(r["a"]), order.index(r["b"]), y, r["stars"], h)
            y += 3.2 * h
    ax.set_ylim(0, y + h)


def _mean_se(df: pd.DataFrame, level: str, value: str) -> pd.DataFrame:
    g = df.dropna(subset=[value]).groupby(level, observed=True)[value]
    out = g.agg(["mean", "std", "count"]).reset_index().rename(columns={level: "level"})
    out["se"] = out["std"] / np.sqrt(out["count"].clip(lower=1))
    return out


def fig_logloss_bars(subject_means: pd.DataFrame, posthoc: pd.DataFrame | None = None) -> Figure:
    """Fig 6.8: mean log-loss per method (bars ± SE over subjects) with Bonferroni significance brackets.

    Args:
        subject_means: ``metrics/subject_means``.
        posthoc: ``stats/inference_posthoc`` (rows with dv = mean_logloss are used), or None.

    Returns:
        One panel per interface × change-of-intent condition (pooled over groups when a scenario has
        one group), bars per probabilistic method.
    """
    d = subject_means.dropna(subset=["mean_logloss"])
    combos = d[["group", "interface", "change_of_intent"]].drop_duplicates().sort_values(
        ["group", "interface", "change_of_intent"]).to_numpy()
    combos = combos if len(combos) else np.array([["", "", False]], dtype=object)
    ncols = min(4, len(combos))
    nrows = -(-len(combos) // ncols)
    fig = Figure(figsize=(3.2 * ncols, 3.4 * nrows + 0.4), layout="constrained")
    grid = fig.subplots(nrows, ncols, squeeze=False)
    axes = list(grid.ravel())
    for ax in axes[len(combos):]:
        ax.set_visible(False)
    for ax, (group, interface, coi) in zip(axes, combos, strict=False):
        part = d[(d["group"] == group) & (d["interface"] == interface) & (d["change_of_intent"] == coi)]
        order = _order(part["method"], METHOD_ORDER)
        ph = None
        if posthoc is not None and len(posthoc):
            ph = posthoc[(posthoc["dv"] == "mean_logloss") & (posthoc["group"] == group) &
                         (posthoc["interface"] == interface) & (posthoc["change_of_intent"] == coi)]
        _bars_with_brackets(ax, _mean_se(part, "method", "mean_logloss"), order, ph)
        ax.set_title(f"{label(interface)} · {group.replace('_', ' ')}\n"
                     f"{'change of intent' if coi else 'no change of intent'}", fontsize=9)
        ax.set_xlabel("method")
    for row in grid:
        row[0].set_ylabel("mean log-loss (nats)")
    fig.suptitle("Fig 6.8 — mean log-loss (± SE); brackets: paired t-tests, Bonferroni")
    return fig


def fig_beta_compare(betas_compare: pd.DataFrame, own: str, other: str) -> Figure:
    """Fig 6.9: each subject's RBII-2 log-loss with their own β* vs the other subjects' β* (¬β*).

    Args:
        betas_compare: ``betas_compare.csv``.
        own: column of the log-loss with the subject's own β*.
        other: column of the log-loss with ¬β*.

    Returns:
        Paired bars per subject (two series) and a second panel of own vs ¬β* with the identity line.
    """
    d = betas_compare.sort_values("subject")
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    ax, ax2 = fig.subplots(1, 2, width_ratios=[3, 1.2])
    xs = np.arange(len(d))
    ax.bar(xs - 0.2, d[own], 0.4, color=color("own"), label="own β*")
    ax.bar(xs + 0.2, d[other], 0.4, color=color("other"), label="¬β* (other subjects')")
    ax.set_xticks(xs, d["subject"].astype(str), rotation=90, fontsize=7)
    ax.set_xlabel("subject")
    ax.set_ylabel("RBII-2 mean log-loss (nats)")
    ax.legend(fontsize=8)
    ax2.scatter(d[own], d[other], color=color("rbii2"), s=14)
    lo, hi = float(np.nanmin(d[[own, other]].to_numpy())), float(np.nanmax(d[[own, other]].to_numpy()))
    ax2.plot([lo, hi], [lo, hi], color="black", linewidth=0.8, linestyle="--")
    ax2.set_xlabel("log-loss with own β* (nats)")
    ax2.set_ylabel("log-loss with ¬β* (nats)")
    fig.suptitle("Fig 6.9 — personalised β* vs other subjects' β*")
    return fig


def fig_assistance(assistance_means: pd.DataFrame, posthoc: pd.DataFrame | None = None) -> Figure:
    """Fig 6.10: completion time and mode switches for Teleop / RBII-1 / RBII-2 (± SE, brackets).

    Args:
        assistance_means: ``metrics/assistance_means``.
        posthoc: ``stats/assistance_posthoc`` (per group × interface) or None.

    Returns:
        Two rows (completion time, mode switches) × one column per group × interface.
    """
    combos = [tuple(r) for r in assistance_means[["group", "interface"]].drop_duplicates()
              .sort_values(["group", "interface"]).to_numpy()] or [("", "")]
    fig = Figure(figsize=(3.0 * len(combos), 6.4), layout="constrained")
    axes = fig.subplots(2, len(combos), squeeze=False)
    for j, (group, interface) in enumerate(combos):
        part = assistance_means[(assistance_means["group"] == group) & (assistance_means["interface"] == interface)]
        order = _order(part["assistance"], ASSISTANCE_ORDER)
        for i, (dv, ylabel) in enumerate([("completion_time_s", "completion time (s)"),
                                          ("mode_switches", "mode switches (count)")]):
            ph = None
            if posthoc is not None and len(posthoc):
                ph = posthoc[(posthoc["dv"] == dv) & (posthoc["group"] == group) & (posthoc["interface"] == interface)]
            _bars_with_brackets(axes[i, j], _mean_se(part, "assistance", dv), order, ph)
            axes[i, j].set_ylabel(ylabel)
            axes[i, j].set_xlabel("assistance")
        axes[0, j].set_title(f"{label(interface)} · {str(group).replace('_', ' ')}", fontsize=9)
    fig.suptitle("Fig 6.10 — teleoperation vs shared autonomy (± SE)\nbrackets: paired t-tests, Bonferroni")
    return fig


def fig_likert(likert: pd.DataFrame, answer: str = "answer", scale: tuple[int, int] | None = None) -> Figure:
    """Fig 6.11: Likert answer distributions, one stacked horizontal bar per question × assistance.

    Args:
        likert: answers (question, assistance, answer).
        answer: the answer column.
        scale: (lowest, highest) point of the scale; default the observed range.

    Returns:
        One panel per question; one bar per condition, one segment series per answer value.
    """
    questions = sorted(likert["question"].unique())
    lo, hi = scale or (int(likert[answer].min()), int(likert[answer].max()))
    values = list(range(lo, hi + 1))
    cmap = __import__("matplotlib").colormaps["RdYlGn"]
    fig = Figure(figsize=(7, 1.0 + 1.3 * len(questions)), layout="constrained")
    axes = fig.subplots(len(questions), 1, squeeze=False)[:, 0]
    for ax, q in zip(axes, questions, strict=True):
        part = likert[likert["question"] == q]
        conds = _order(part["assistance"], ASSISTANCE_ORDER)
        counts = part.groupby(["assistance", answer]).size().unstack(fill_value=0).reindex(
            index=conds, columns=values, fill_value=0)
        share = 100 * counts.div(counts.sum(axis=1).replace(0, 1), axis=0)
        left = np.zeros(len(conds))
        for k, v in enumerate(values):
            ax.barh([label(c) for c in conds], share[v], left=left,
                    color=cmap(k / max(len(values) - 1, 1)), label=str(v), edgecolor="white", linewidth=0.5)
            left += share[v].to_numpy()
        ax.set_xlim(0, 100)
        ax.set_title(str(q).replace("_", " "), fontsize=9)
        ax.set_xlabel("answers (%)")
    axes[0].legend(title="answer", ncols=len(values), fontsize=7, loc="lower left", bbox_to_anchor=(0, 1.15))
    fig.suptitle("Fig 6.11 — Likert answers")
    return fig


def fig_human_vs_autonomy(shares: pd.DataFrame) -> Figure:
    """Fig 6.5: human observers vs the autonomy's inference — shares of correct, unsure, incorrect.

    Args:
        shares: rows per agent (``human`` or a method) × ``frac_mid`` with ``pct_correct_confident``,
            ``pct_uncertain``, ``pct_incorrect_confident`` (see :func:`human_vs_autonomy_shares`).

    Returns:
        One panel per label (correct / not sure / incorrect), one line per agent.
    """
    fig = Figure(figsize=(12, 3.6), layout="constrained")
    axes = fig.subplots(1, 3, sharey=True)
    for ax, (col, title) in zip(axes, [("pct_correct_confident", "correct (& confident)"),
                                       ("pct_uncertain", "not sure / uncertain"),
                                       ("pct_incorrect_confident", "incorrect (& confident)")], strict=True):
        for agent in _order(shares["agent"], ["human", *METHOD_ORDER]):
            c = shares[shares["agent"] == agent].sort_values("frac_mid")
            ax.plot(c["frac_mid"], c[col], marker="o", ms=3, color=color(agent), label=label(agent),
                    linewidth=2.2 if agent == "human" else 1.2)
        ax.set_title(title)
        ax.set_xlabel("fraction of trajectory observed (–)")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("share of predictions (%)")
    axes[-1].legend(fontsize=8)
    fig.suptitle("Fig 6.5 — human observers vs autonomy inference")
    return fig


def human_vs_autonomy_shares(human: pd.DataFrame, binned: pd.DataFrame, n_bins: int = 10) -> pd.DataFrame:
    """Shares per fraction bin for human observers and for each method on the same trials.

    Args:
        human: ``metrics/human_inference`` (trial_id, observer, frac, correct, unsure).
        binned: ``metrics/binned_metrics``.
        n_bins: fraction bins.

    Returns:
        ``agent``, ``frac_mid`` and the three shares (%).
    """
    h = human.copy()
    h["bin"] = np.minimum((h["frac"].clip(0, 1) * n_bins).astype(int), n_bins - 1)
    g = h.groupby("bin")
    hs = pd.DataFrame({
        "pct_correct_confident": 100 * g["correct"].mean(),
        "pct_uncertain": 100 * g["unsure"].mean(),
        "pct_incorrect_confident": 100 * (1 - g["correct"].mean() - g["unsure"].mean()),
    }).reset_index()
    hs["agent"] = "human"
    hs["frac_mid"] = (hs["bin"] + 0.5) / n_bins
    b = binned[binned["trial_id"].isin(set(h["trial_id"]))]
    cols = ["pct_correct_confident", "pct_uncertain", "pct_incorrect_confident"]
    ms = b.groupby(["method", "frac_mid"], observed=True)[cols].mean().reset_index().rename(columns={"method": "agent"})
    return pd.concat([hs[["agent", "frac_mid", *cols]], ms], ignore_index=True)


def fig_belief_trace(trial_id: str, beliefs: pd.DataFrame, predictions: pd.DataFrame,
                     mode: tuple[np.ndarray, np.ndarray] | None = None,
                     goal_changes: Sequence[float] = ()) -> Figure:
    """Per-trial belief traces: p(g) over time per method, α on a twin axis, mode bands shaded.

    Args:
        trial_id: the trial.
        beliefs: ``beliefs.parquet`` (Amnesic rows hold scores, plotted as such).
        predictions: ``predictions.parquet`` (for α and the true goal).
        mode: optional (t, mode index) of the recording, drawn as alternating bands.
        goal_changes: times of goal-change presses (vertical lines).

    Returns:
        One panel per method, one line per goal plus α.
    """
    b = beliefs[beliefs["trial_id"] == trial_id]
    p = predictions[predictions["trial_id"] == trial_id]
    methods = _order(b["method"], METHOD_ORDER)
    fig = Figure(figsize=(9, 1.9 * max(len(methods), 1) + 0.6), layout="constrained")
    axes = fig.subplots(max(len(methods), 1), 1, squeeze=False, sharex=True)[:, 0]
    goal_names = list(dict.fromkeys(b.sort_values("goal")["goal_name"])) if len(b) else []
    cmap = __import__("matplotlib").colormaps["tab10"]
    for ax, method in zip(axes, methods, strict=False):
        bm = b[b["method"] == method]
        for gi, name in enumerate(goal_names):
            c = bm[bm["goal_name"] == name].sort_values("t")
            ax.plot(c["t"], c["p"], color=cmap(gi % 10), label=str(name))
        pm = p[p["method"] == method].sort_values("t")
        ax.set_ylabel("score c(g) (–)" if method == "amnesic" else "belief p(g) (–)", fontsize=8)
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(label(method), fontsize=9, loc="left")
        if len(pm):
            ax2 = ax.twinx()
            ax2.plot(pm["t"], pm["alpha"], color="black", linestyle=":", linewidth=1, label="α")
            ax2.set_ylim(-0.02, 1.02)
            ax2.set_ylabel("α (–)", fontsize=8)
        if mode is not None and len(mode[0]):
            t_m, m = mode
            edges = np.flatnonzero(np.diff(m)) + 1
            starts = np.r_[0, edges]
            ends = np.r_[edges, len(m) - 1]
            for s, e in zip(starts, ends, strict=True):
                ax.axvspan(t_m[s], t_m[e], color=cmap(int(m[s]) % 10), alpha=0.08, linewidth=0)
        for tc in goal_changes:
            ax.axvline(tc, color="red", linestyle="--", linewidth=1)
    axes[0].legend(fontsize=7, loc="upper right", title="goal")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"Belief traces — trial {trial_id}" + (" (bands: control mode)" if mode is not None else ""))
    return fig


def fig_path_3d(x: np.ndarray, goals: np.ndarray, goal_names: Sequence[str], title: str = "",
                true_goal: int | None = None) -> Figure:
    """3-D end-effector path with the goal positions.

    Args:
        x: (N, 3) end-effector positions (m).
        goals: (G, ≥3) goal poses (positions first).
        goal_names: names of the goals.
        title: figure title.
        true_goal: index of the final true goal (drawn with a star).

    Returns:
        A figure with one 3-D axes: the path line, start marker and one marker per goal.
    """
    import mpl_toolkits.mplot3d  # noqa: F401  (registers the 3-D projection)

    fig = Figure(figsize=(5.5, 4.8), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    ax.plot(x[:, 0], x[:, 1], x[:, 2], color=color("rbii2"), label="end effector")
    ax.scatter(*x[0], color="black", marker="o", s=25, label="start")
    cmap = __import__("matplotlib").colormaps["tab10"]
    for gi, name in enumerate(goal_names):
        ax.scatter(*goals[gi, :3], color=cmap(gi % 10), marker="*" if gi == true_goal else "^", s=90,
                   label=str(name))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(title or "end-effector path", fontsize=9)
    return fig


def goal_names_of(trials: pd.DataFrame, trial_id: str) -> list[str]:
    """The goal names of one trial from ``trials.parquet`` (a JSON list string)."""
    raw = trials.loc[trials["trial_id"] == trial_id, "goal_names"]
    return list(json.loads(raw.iloc[0])) if len(raw) else []
