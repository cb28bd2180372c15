"""Options of the per-subject fit (TOML ``[fit_beta]``), its error type and the loss clip (eq. 6.8)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from sa_cli.data import FloatArray
from sa_cli.errors import ConfigError, StatsError

LOSS_CLIP = 1e-15
"""Probabilities are clipped to [LOSS_CLIP, 1] before −log (eq. 6.8; the engine config's
``logloss_clip`` when it has one)."""

ProgressFn = Callable[[int, int], None]
"""``on_progress(done, total)`` in evaluated rows (trial × parameter value), or recordings read. A second
convention beside `sa_cli.parallel.Progress` (``f(n)`` per finished unit) because a fit's total grows while it
runs: the golden-section refinement adds rows as it goes, so the bar is told the new total each time."""

Average = Literal["steps", "trials"]
Reference = Literal["mean", "geometric_mean", "median"]


class FitError(StatsError):
    """A parameter cannot be fitted (no usable trial)."""


@dataclass(frozen=True)
class RationalityConfig:
    """Options of the per-subject fit (TOML table ``[fit_beta]``; documented in docs/personalization.md).

    Attributes:
        grid_min / grid_max: ends of the log-spaced β grid ([1e-2, 1e2]; choice: the source gives no
            search range — four decades around β = 1 hold every β* of the simulated studies).
        grid_points: number of grid points (41: ten per decade).
        refine: run the golden-section refinement after the grid (for the fit and every bootstrap
            replicate alike).
        xatol: the refinement stops when its bracket is at most this wide, in ln β (1e-5: golden-section
            search is only as accurate as its bracket; at 1e-5 β* is exact to ~5 significant digits,
            as Brent's method with parabolic steps reached at its former 1e-3 — measured on the demo
            study, docs/personalization.md).
        bound_tol: β* is flagged `at_bound` when |ln β* − ln bound| ≤ this.
        average: ``"trials"`` (default, eq. 6.9): the mean over trials of each trial's mean log-loss
            (each trajectory weighs the same); ``"steps"`` pools every valid step of every trial (a
            choice: long trials weigh more).
        bootstrap: number of bootstrap replicates over trials (0: no interval).
        ci: coverage of the bootstrap interval.
        seed: seed of the bootstrap (child seeds per subject from a stable hash of its id).
        max_batch: most rows (candidate × trial) per engine call.
        stage: the trial stage used for fitting.
        compare_stages: the stages held out and scored by ``--compare`` (default: stage-1
            teleoperation, as the dissertation evaluates β* vs ¬β*; under shared autonomy the arm's
            motion is partly the robot's, so the user's commands answer the assistance as well as the
            goal). An empty tuple holds out every stage other than ``stage``.
        reference: ¬β* of ``--compare``, a summary of the other subjects' β* (choice: the source
            compares with "the other subjects' β*" without saying how they are combined): ``"mean"``
            (default), ``"geometric_mean"`` or ``"median"``.
    """

    section: ClassVar[str] = "fit_beta"  # its table in a TOML config (sa_cli.config.build_config)

    grid_min: float = 1e-2
    grid_max: float = 1e2
    grid_points: int = 41
    refine: bool = True
    xatol: float = 1e-5
    bound_tol: float = 1e-2
    average: Average = "trials"
    bootstrap: int = 1000
    ci: float = 0.95
    seed: int = 0
    max_batch: int = 4096
    stage: str = "training"
    compare_stages: tuple[str, ...] = ("teleop",)
    reference: Reference = "mean"

    def validate(self) -> None:
        """Check the options.

        Raises:
            ConfigError: a bad value, naming the option.
        """
        if not (0 < self.grid_min < self.grid_max) or not np.isfinite(self.grid_max):
            raise ConfigError("fit_beta.grid_min/grid_max: need 0 < grid_min < grid_max < inf")
        if self.grid_points < 3:
            raise ConfigError("fit_beta.grid_points: need at least 3 grid points")
        if not self.xatol > 0:
            raise ConfigError("fit_beta.xatol must be > 0")
        if self.bound_tol < 0:
            raise ConfigError("fit_beta.bound_tol must be >= 0")
        if self.average not in ("steps", "trials"):
            raise ConfigError("fit_beta.average must be 'steps' or 'trials'")
        if self.bootstrap < 0:
            raise ConfigError("fit_beta.bootstrap must be >= 0")
        if not 0 < self.ci < 1:
            raise ConfigError("fit_beta.ci must be in (0, 1)")
        if self.max_batch < 1:
            raise ConfigError("fit_beta.max_batch must be >= 1")
        if self.reference not in ("mean", "geometric_mean", "median"):
            raise ConfigError("fit_beta.reference must be 'mean', 'geometric_mean' or 'median'")

    def grid(self) -> FloatArray:
        """The log-spaced candidate grid."""
        return np.geomspace(self.grid_min, self.grid_max, self.grid_points)
