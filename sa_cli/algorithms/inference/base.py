"""The method protocol, the registry of methods by name, and the shared numerics (log-sum-exp, C).

A method is an object with a ``name``, a ``probabilistic`` flag and two entry points:

- ``start(goals, goal_mask, cfg, params) -> Stepper``: a stateful per-step estimator over a batch of B
  trials; ``Stepper.step(obs: StepInput) -> StepOutput`` advances every trial by one step. This is what
  the closed-loop simulator drives through `OnlineEstimator`.
- ``run(batch, cfg, params) -> MethodResult``: the whole batch at once. The default (`run_by_steps`)
  loops the `Stepper` over time in lock-step, so a new method only has to write ``start``; methods whose
  observations do not depend on the filter state (all four of ours) vectorise the observation model over
  time and loop only the recursion, calling the very same per-step formula functions as their `Stepper`.

Add a method: a module in this package defining a class with the above and calling `register(...)` at
import; list the module in ``inference/__init__.py``. Nothing else changes (replay, metrics and fit-beta
look methods up by name).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol, TypeVar, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from sa_cli.algorithms.inference.batch import TrialBatch
from sa_cli.algorithms.inference.config import InferenceConfig
from sa_cli.algorithms.inference.result import MethodResult as MethodResult
from sa_cli.algorithms.inference.result import finish as finish
from sa_cli.algorithms.inference.result import run_by_steps as run_by_steps
from sa_cli.algorithms.inference.result import top_two as top_two
from sa_cli.algorithms.inference.steps import StepInput as StepInput
from sa_cli.algorithms.inference.steps import StepOutput as StepOutput
from sa_cli.algorithms.inference.steps import Stepper as Stepper
from sa_cli.data import BoolArray, FloatArray, IntArray
from sa_cli.errors import ConfigError

ParamsMapping = Mapping[str, ArrayLike | None]
"""Per-element parameter overrides by name (``beta``, ``kappa``, ``delta``, ``confusion``)."""


@dataclass(frozen=True, eq=False)
class MethodParams:
    """Per-batch-element parameter overrides, each (B,) or None (use the config).

    `fit-beta` flattens β candidates × trials into the batch dimension and passes ``beta``; a replay
    with per-subject interface tables passes ``confusion``, (B, 4, 4) p(φ_m | φ) for ``argall-bayes``
    (validated by that method).
    """

    beta: FloatArray | None = None
    kappa: FloatArray | None = None
    delta: FloatArray | None = None
    confusion: FloatArray | None = None

    @classmethod
    def coerce(cls, params: MethodParams | ParamsMapping | None) -> MethodParams:
        """Accept a `MethodParams`, a dict with keys beta/kappa/delta/confusion, or None."""
        if params is None:
            return cls()
        if isinstance(params, MethodParams):
            return params
        unknown = set(params) - {"beta", "kappa", "delta", "confusion"}
        if unknown:
            raise ConfigError(f"unknown method parameter(s): {', '.join(sorted(unknown))}")
        return cls(**{k: None if v is None else np.asarray(v, dtype=float) for k, v in params.items()})

    def per_element(self, name: str, default: float, b: int) -> FloatArray:
        """The (B,) array for parameter `name` (the override or `default` repeated).

        Raises:
            ConfigError: the override does not have shape (B,) or holds non-finite values.
        """
        override = getattr(self, name)
        if override is None:
            return np.full(b, float(default))
        value = np.asarray(override, dtype=float)
        if value.ndim == 0:
            value = np.full(b, float(value))
        if value.shape != (b,):
            raise ConfigError(f"parameter {name} has shape {value.shape}, expected ({b},)")
        if not np.all(np.isfinite(value)):
            raise ConfigError(f"parameter {name} has non-finite values")
        return value


class Method(Protocol):
    """What every inference method provides (see the module docstring)."""

    name: str
    probabilistic: bool

    def start(
        self, goals: FloatArray, goal_mask: BoolArray, cfg: InferenceConfig, params: MethodParams
    ) -> Stepper:
        """A fresh per-step estimator for B trials with goals (B,G,7) and goal_mask (B,G)."""
        ...

    def run(self, batch: TrialBatch, cfg: InferenceConfig, params: MethodParams) -> MethodResult:
        """All steps of the batch."""
        ...


Features = tuple[FloatArray, BoolArray]
"""Parameter-free observation features of a batch, as RBII computes them: θ̄ (B, T, G) and has-input (B, T)."""

InputsT = TypeVar("InputsT")


@runtime_checkable
class FeatureMethod(Protocol):
    """Optional entry points of a method whose observation model does not depend on its parameters.

    `fit-beta` computes `features` once per distinct trial and runs only `filter` per parameter value
    (RBII does this; `sa_cli.algorithms.rationality.evaluate.RowEvaluator` checks with ``isinstance``).
    """

    def features(self, batch: TrialBatch, cfg: InferenceConfig) -> Features | None:
        """The batch's parameter-free features (None when the method has none, e.g. RBII-1)."""
        ...

    def filter(
        self, batch: TrialBatch, cfg: InferenceConfig, params: MethodParams, features: Features | None
    ) -> MethodResult:
        """The recursion over precomputed `features` (equal to ``run``)."""
        ...


@runtime_checkable
class LossMethod(FeatureMethod, Protocol[InputsT]):
    """A `FeatureMethod` that also accumulates the log-loss inside its recursion (eq. 6.8), for fitting.

    ``prepare`` lays the batch out once (`InputsT`, e.g. RBII's `FilterInputs`); ``losses`` then runs
    the recursion for rows (trial index, per-row parameters) and returns the summed log-loss against the
    true goal and the number of steps with a known true goal per row.
    """

    def prepare(self, batch: TrialBatch, cfg: InferenceConfig, features: Features | None) -> InputsT:
        """The batch and its features in the layout `losses` reads."""
        ...

    def losses(
        self, inputs: InputsT, cfg: InferenceConfig, params: MethodParams, rows: IntArray, n_steps: int,
        clip: float,
    ) -> tuple[FloatArray, IntArray]:
        """(sums (R,), counts (R,)) over the first `n_steps` steps, probabilities clipped to [clip, 1]."""
        ...


METHODS: dict[str, Method] = {}
"""Registry of inference methods by name."""


def register(method: Method) -> Method:
    """Add `method` to the registry under ``method.name`` (replacing a previous one of that name)."""
    METHODS[method.name] = method
    return method


def get_method(name: str) -> Method:
    """The registered method called `name`.

    Raises:
        ConfigError: unknown method name.
    """
    try:
        return METHODS[name]
    except KeyError:
        raise ConfigError(f"unknown inference method {name!r} (known: {', '.join(sorted(METHODS))})") from None


# ----------------------------------------------------------------------------------------------
# Shared numerics
# ----------------------------------------------------------------------------------------------


def logsumexp(a: FloatArray, axis: int = -1, keepdims: bool = False) -> FloatArray:
    """log Σ exp(a) along `axis`, exact for -inf entries (an all -inf slice gives -inf, no warning)."""
    m = np.max(a, axis=axis, keepdims=True)
    m_safe = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):
        out: FloatArray = np.log(np.sum(np.exp(a - m_safe), axis=axis, keepdims=True)) + m_safe
    return out if keepdims else np.squeeze(out, axis=axis)


def log_normalize(log_w: FloatArray, goal_mask: BoolArray) -> FloatArray:
    """Normalise log-weights over the goals (last axis): log w − log Σ w, -inf at padding goals.

    A slice whose weights all underflow (possible only for absurd inputs) becomes uniform over the
    valid goals instead of NaN.
    """
    log_w = np.where(goal_mask, log_w, -np.inf)
    z = logsumexp(log_w, axis=-1, keepdims=True)
    out = log_w - np.where(np.isfinite(z), z, 0.0)
    bad = ~np.isfinite(z)
    if not bad.any():
        return out
    return np.where(bad, uniform_log(goal_mask), out)


def uniform_log(goal_mask: BoolArray) -> FloatArray:
    """The uniform log-belief over the valid goals (last axis): −log n, −inf at padding goals."""
    n = np.maximum(goal_mask.sum(axis=-1, keepdims=True), 1)
    return np.where(goal_mask, -np.log(n), -np.inf)


def distances(x: FloatArray, goals: FloatArray) -> FloatArray:
    """d(g) = ‖x_g − x‖: x (..., 3), goals (..., G, 7 or 3) → (..., G)."""
    d: FloatArray = np.linalg.norm(goals[..., :3] - x[..., None, :], axis=-1)
    return d
