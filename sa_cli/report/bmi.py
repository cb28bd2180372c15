"""BMI figures: pour positions per bowl (Fig 7.7) and the jerk index per participant (Fig 7.8)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from sa_cli.report.figures import save_figure

BOWL_COLOURS = {"bowl_left": "#1f77b4", "bowl_centre": "#2ca02c", "bowl_right": "#d62728"}


def end_positions_figure(trials: pd.DataFrame, bowls: dict[str, list[float]], radius_m: float = 0.05) -> Figure:
    """Fig 7.7: top view of where the cup was poured in each trial, per target bowl (x, y in cm)."""
    fig = Figure(figsize=(6, 4.5))
    ax = fig.subplots()
    for name, centre in bowls.items():
        colour = BOWL_COLOURS.get(name, "grey")
        ax.add_patch(Circle((centre[1] * 100, centre[0] * 100), radius_m * 100, fill=False, ls="--", color=colour))
        ax.plot(centre[1] * 100, centre[0] * 100, "+", color=colour, ms=10)
    for name, rows in trials.groupby("target_bowl", sort=True):
        ok = rows[rows["success"]]
        bad = rows[~rows["success"]]
        colour = BOWL_COLOURS.get(str(name), "grey")
        ax.scatter(ok["pour_y"] * 100, ok["pour_x"] * 100, color=colour, s=18, label=f"{name} (success)")
        ax.scatter(bad["pour_y"] * 100, bad["pour_x"] * 100, color=colour, marker="x", s=30, label=f"{name} (failed)")
    ax.set_xlabel("y (cm, base frame)")
    ax.set_ylabel("x (cm, base frame)")
    ax.set_title("End-effector positions at the pour, per target bowl")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def jerk_figure(participants: pd.DataFrame) -> Figure:
    """Fig 7.8: jerk index per participant, mean ± sd over trials."""
    fig = Figure(figsize=(6, 3.5))
    ax = fig.subplots()
    x = np.arange(len(participants))
    colours = ["#ff7f0e" if g == "end_user" else "#1f77b4" for g in participants["group"]]
    ax.bar(x, participants["jerk_mean"], yerr=participants["jerk_sd"].fillna(0.0), color=colours, capsize=3)
    ax.set_xticks(x, participants["subject"])
    ax.set_xlabel("participant")
    ax.set_ylabel("jerk index J (m/s³)")
    ax.set_title("Jerk index per participant (mean ± sd)")
    fig.tight_layout()
    return fig


def write_bmi_figures(
    trials: pd.DataFrame, participants: pd.DataFrame, bowls: dict[str, list[float]], out_dir: Path, force: bool = False
) -> list[Path]:
    """Write Fig 7.7 and 7.8 as PNG and SVG under `out_dir` (`figures.save_figure`: byte-reproducible)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    return [
        *save_figure(end_positions_figure(trials, bowls), out_dir, "fig7_7_end_positions", force),
        *save_figure(jerk_figure(participants), out_dir, "fig7_8_jerk_index", force),
    ]
