"""Intent inference (DESIGN §3): Amnesic, Memory-based, RBII-1, RBII-2 and the peers (``javdani``, ``dft``,
``argall-bayes``), in lock-step over a batch.

Entry points:
    `TrialBatch.from_trials(trials, layouts)`  pad and mask B trials;
    `run_method(name, batch, cfg, params)`     one method over the batch → `MethodResult`;
    `OnlineEstimator`                          per-step estimator for closed-loop simulation;
    `InferenceConfig`                          every option (TOML ``[inference]``);
    `METHODS` / `register` / `get_method`      the registry (a new method = one new module).
"""

from __future__ import annotations

from sa_cli.algorithms.inference import amnesic, logged, memory, peers, rbii  # noqa: F401  (register the methods)
from sa_cli.algorithms.inference.base import (
    METHODS,
    FeatureMethod,
    Features,
    LossMethod,
    Method,
    MethodParams,
    ParamsMapping,
    get_method,
    register,
)
from sa_cli.algorithms.inference.batch import TrialBatch
from sa_cli.algorithms.inference.config import (
    AmnesicConfig,
    ArgallBayesConfig,
    DftConfig,
    InferenceConfig,
    JavdaniConfig,
    MemoryConfig,
    RbiiConfig,
)
from sa_cli.algorithms.inference.online import OnlineEstimator
from sa_cli.algorithms.inference.result import MethodResult, finish, run_by_steps, top_two
from sa_cli.algorithms.inference.steps import StepInput, StepOutput, Stepper


def run_method(
    name: str,
    batch: TrialBatch,
    cfg: InferenceConfig | None = None,
    params: MethodParams | ParamsMapping | None = None,
) -> MethodResult:
    """Run the registered method `name` over every trial and step of `batch`.

    Args:
        name: ``amnesic``, ``memory``, ``rbii1``, ``rbii2``, ``javdani``, ``dft``, ``argall-bayes`` (or any
            registered method).
        batch: the padded batch.
        cfg: settings (default `InferenceConfig()`).
        params: per-batch-element overrides ``beta``/``kappa``/``delta`` of shape (B,) (or a `MethodParams`).

    Returns:
        The `MethodResult` (B, T, G) probabilities or scores, g*, C.

    Raises:
        ConfigError: unknown method or ill-shaped parameters.
    """
    cfg = cfg or InferenceConfig()
    return get_method(name).run(batch, cfg, MethodParams.coerce(params))


__all__ = [
    "METHODS", "AmnesicConfig", "ArgallBayesConfig", "DftConfig", "FeatureMethod", "Features", "InferenceConfig",
    "JavdaniConfig", "LossMethod", "MemoryConfig", "Method", "MethodParams", "MethodResult", "OnlineEstimator",
    "ParamsMapping", "RbiiConfig", "StepInput", "StepOutput", "Stepper", "TrialBatch", "finish", "get_method",
    "register", "run_by_steps", "run_method", "top_two",
]
