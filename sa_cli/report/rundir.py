"""What a run directory holds for its report, so `sa report RUN` reads only RUN (docs/outputs.md).

* ``RUN/examples/`` — the example trials the report draws (belief traces with control-mode bands and
  goal-change lines, 3-D end-effector paths): :func:`write_examples` stores them from the replayed
  trials when the run is made (`sa infer replay`, `sa demo`) or summarized; :func:`read_example` gives
  them back. Three Parquet tables, one row per trial × step, trial × goal and goal change:
  ``trajectories.parquet`` (trial_id, step, t, x, y, z, mode, true_goal), ``goals.parquet`` (trial_id,
  goal, name, x, y, z) and ``goal_changes.parquet`` (trial_id, t, from_goal, to_goal).
* ``RUN/inputs/`` — copies of the tables `sa stats summarize` read from outside the run (Likert answers,
  ``betas.csv``, ``betas_curves.csv``, ``betas_compare.csv``): :func:`input_table` finds them.

Everything here is numpy and pandas on the run directory: no recording reader, no pipeline.
"""

from __future__ import annotations

import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from sa_cli.data import FloatArray, IntArray, Trial
from sa_cli.errors import SchemaError
from sa_cli.outputs import atomic_path, read_table, write_table

EXAMPLES_DIR = "examples"
INPUTS_DIR = "inputs"
EXAMPLE_TABLES = ("trajectories", "goals", "goal_changes")
#: The input tables `sa stats summarize` copies into RUN/inputs (key of stats/summary.json → file name).
INPUT_FILES = {"likert": "likert.csv", "betas": "betas.csv", "betas_curves": "betas_curves.csv",
               "betas_compare": "betas_compare.csv"}
#: Stage of the β-training trials, never drawn as an example (`sa_cli.stats.metrics.BETA_STAGE`).
TRAINING_STAGE = "training"


@dataclass(frozen=True)
class ExampleTrial:
    """The arrays of one example trial that the report's figures use (shapes as in `sa_cli.data.Trial`)."""

    trial_id: str
    t: FloatArray  # (N,) s from the trial start
    x: FloatArray  # (N, 3) end-effector position, m
    mode: IntArray  # (N,) control-mode index
    true_goal: IntArray  # (N,) true goal index (-1 unknown)
    goals: FloatArray  # (G, 3) goal positions, m
    goal_names: tuple[str, ...]
    goal_change_t: tuple[float, ...]  # times of the goal-change presses, s


def pick_example_ids(trials: pd.DataFrame, n: int = 2) -> list[str]:
    """The example trials of a run: the first non-training trial with a change of intent, then the first
    without one (in ``trials.parquet`` order), at most ``n``."""
    shared = trials[trials["stage"].astype(str) != TRAINING_STAGE]
    picks: list[str] = []
    for coi in (True, False):
        hit = shared[shared["change_of_intent"].astype(bool) == coi]
        if len(hit):
            picks.append(str(hit.iloc[0]["trial_id"]))
    return picks[: max(n, 0)]


def example_tables(trials: Sequence[Trial]) -> dict[str, pd.DataFrame]:
    """The three ``RUN/examples`` tables of the example trials among ``trials`` (:func:`pick_example_ids`)."""
    index = pd.DataFrame({"trial_id": [tr.trial_id for tr in trials],
                          "stage": [tr.info.stage for tr in trials],
                          "change_of_intent": [bool(tr.info.change_of_intent) for tr in trials]},
                         columns=["trial_id", "stage", "change_of_intent"])
    by_id = {tr.trial_id: tr for tr in trials}
    steps, goals, changes = [], [], []
    for tid in pick_example_ids(index):
        tr = by_id[tid]
        x = np.asarray(tr.x, dtype=float).reshape(-1, 3)
        steps.append(pd.DataFrame({
            "trial_id": tid, "step": np.arange(len(tr.t), dtype=np.int64), "t": np.asarray(tr.t, dtype=float),
            "x": x[:, 0], "y": x[:, 1], "z": x[:, 2], "mode": np.asarray(tr.mode, dtype=np.int64),
            "true_goal": np.asarray(tr.true_goal, dtype=np.int64)}))
        g = np.asarray(tr.goals, dtype=float)  # (G, 7): the position is drawn
        goals.append(pd.DataFrame({"trial_id": tid, "goal": np.arange(len(g), dtype=np.int64),
                                   "name": [str(n) for n in tr.goal_names],
                                   "x": g[:, 0], "y": g[:, 1], "z": g[:, 2]}))
        changes.append(pd.DataFrame({"trial_id": tid, "t": [float(c.t) for c in tr.goal_changes],
                                     "from_goal": [c.from_goal for c in tr.goal_changes],
                                     "to_goal": [c.to_goal for c in tr.goal_changes]}))
    columns = {"trajectories": ["trial_id", "step", "t", "x", "y", "z", "mode", "true_goal"],
               "goals": ["trial_id", "goal", "name", "x", "y", "z"],
               "goal_changes": ["trial_id", "t", "from_goal", "to_goal"]}
    parts = {"trajectories": steps, "goals": goals, "goal_changes": changes}
    return {name: (pd.concat(parts[name], ignore_index=True)[cols] if parts[name] else
                   pd.DataFrame({c: pd.Series(dtype=_dtype(c)) for c in cols}))
            for name, cols in columns.items()}


def _dtype(column: str) -> str:
    return {"trial_id": "object", "name": "object", "from_goal": "object", "to_goal": "object",
            "step": "int64", "goal": "int64", "mode": "int64", "true_goal": "int64"}.get(column, "float64")


def write_examples(run: str | Path, trials: Sequence[Trial], force: bool = False) -> dict[str, object]:
    """Write RUN/examples/*.parquet from the replayed ``trials`` (the figures' arrays; docs/outputs.md).

    Returns:
        What the run manifest records under ``examples``: the trial ids and the files.

    Raises:
        OutputExistsError: the tables exist and not ``force``.
    """
    out = Path(run) / EXAMPLES_DIR
    tables = example_tables(trials)
    files = [str(write_table(df, out / f"{name}.parquet", force=force).relative_to(Path(run)))
             for name, df in tables.items()]
    ids = list(dict.fromkeys(str(v) for v in tables["trajectories"]["trial_id"]))
    return {"trials": ids, "files": files}


def has_examples(run: str | Path) -> bool:
    """Whether RUN/examples holds the example tables (runs made before they were stored do not)."""
    return all((Path(run) / EXAMPLES_DIR / f"{name}.parquet").is_file() for name in EXAMPLE_TABLES)


def read_example(run: str | Path, trial_id: str) -> ExampleTrial | None:
    """One example trial from RUN/examples, or None when the run did not store it.

    Raises:
        SchemaError: an example table is unreadable.
    """
    folder = Path(run) / EXAMPLES_DIR
    tables: dict[str, pd.DataFrame] = {}
    for name in EXAMPLE_TABLES:
        path = folder / f"{name}.parquet"
        if not path.is_file():
            return None
        df = read_table(path, what="example table")
        tables[name] = df[df["trial_id"].astype(str) == str(trial_id)]
    steps = tables["trajectories"].sort_values("step", kind="mergesort")
    if steps.empty:
        return None
    goals = tables["goals"].sort_values("goal", kind="mergesort")
    return ExampleTrial(
        trial_id=str(trial_id), t=steps["t"].to_numpy(np.float64), x=steps[["x", "y", "z"]].to_numpy(np.float64),
        mode=steps["mode"].to_numpy(np.int64), true_goal=steps["true_goal"].to_numpy(np.int64),
        goals=goals[["x", "y", "z"]].to_numpy(np.float64), goal_names=tuple(str(v) for v in goals["name"]),
        goal_change_t=tuple(float(v) for v in tables["goal_changes"]["t"]))


def copy_inputs(run: str | Path, sources: dict[str, Path | None], force: bool = False) -> dict[str, Path]:
    """Copy the input tables read from outside the run into RUN/inputs (byte copies).

    Args:
        run: the run directory.
        sources: key of :data:`INPUT_FILES` → the table read (None: none).
        force: overwrite existing copies.

    Returns:
        Key → the copy in RUN/inputs (tables already inside RUN are not copied and map to themselves).
    """
    run = Path(run)
    out: dict[str, Path] = {}
    for key, src in sources.items():
        if src is None or not Path(src).is_file():
            continue
        src = Path(src)
        if src.resolve().is_relative_to(run.resolve()):
            out[key] = src
            continue
        dest = run / INPUTS_DIR / INPUT_FILES[key]
        with atomic_path(dest, force) as tmp:
            shutil.copyfile(src, tmp)
        out[key] = dest
    return out


def input_table(run: str | Path, key: str) -> Path | None:
    """Where RUN holds the input table ``key`` (:data:`INPUT_FILES`): RUN/inputs/<file>, else RUN/<file>."""
    run = Path(run)
    for path in (run / INPUTS_DIR / INPUT_FILES[key], run / INPUT_FILES[key]):
        if path.is_file():
            return path
    return None


def own_other_columns(bc: pd.DataFrame) -> tuple[str, str]:
    """The own-β* and ¬β* log-loss columns of betas_compare.csv (names vary across versions).

    Raises:
        SchemaError: neither pair of names is present.
    """
    own = next((c for c in ("logloss_own", "own_logloss", "logloss_beta_star", "logloss") if c in bc.columns), None)
    other = next((c for c in ("logloss_other", "other_logloss", "logloss_not_beta_star", "logloss_others",
                              "logloss_not_own") if c in bc.columns), None)
    if own is None or other is None:
        raise SchemaError(f"betas_compare.csv: cannot find own/other log-loss columns in {list(bc.columns)}")
    return own, other
