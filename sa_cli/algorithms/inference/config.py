"""`InferenceConfig`: every default and choice of DESIGN §3 as a named option (TOML table ``[inference]``).

Load with ``sa_cli.config.build_config(InferenceConfig, section="inference", path=..., overrides=[...])``;
overrides are dotted, e.g. ``rbii.kappa=0.4``, ``blend.formula=source``. docs/methods.md explains each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar, Literal

from sa_cli.algorithms.blending import BlendConfig
from sa_cli.algorithms.policy import PolicyConfig
from sa_cli.data import CONFIDENCE_THRESHOLD
from sa_cli.errors import ConfigError


@dataclass(frozen=True)
class AmnesicConfig:
    """Amnesic (eq. 6.13): c(g) = max(0, 1 − d/D)."""

    max_distance: float = 1.0  # D, metres
    # Confidence for the correct-and-confident metric: c(g*) − c(g₂) (choice; the only option so far).
    confidence: Literal["score_gap"] = "score_gap"

    def validate(self) -> None:
        """Raises: ConfigError if D <= 0."""
        if not self.max_distance > 0:
            raise ConfigError(f"amnesic.max_distance must be > 0, got {self.max_distance}")


@dataclass(frozen=True)
class MemoryConfig:
    """Memory-based (eq. 6.14–6.15), Dragan & Srinivasa with straight-line value functions."""

    # s, in 1/m: the source's s = 1 (the cost *is* the Euclidean distance) with lengths in centimetres;
    # s = 1 per metre is never confident on a table top (measured; docs/methods.md)
    scale: float = 100.0
    prior: Literal["uniform"] = "uniform"

    def validate(self) -> None:
        """Raises: ConfigError if the scale is negative."""
        if not self.scale >= 0:
            raise ConfigError(f"memory.scale must be >= 0, got {self.scale}")


@dataclass(frozen=True)
class RbiiConfig:
    """RBII-1 / RBII-2 (Algorithm 1, eq. 6.4, 6.7, 6.10)."""

    delta: float = 0.1  # Δ: probability per step of switching to another goal (eq. 6.10)
    # κ: "auto" = ½·max_g d_0(g) (distances at the trial's first step, causal), or a length in metres.
    kappa: float | str = "auto"
    kappa_min: float = 1e-3  # m, floor of κ (goals at the start position would give κ = 0)
    beta: float = 1.0  # rationality β when no per-subject value is given (choice)
    action_space: Literal["mode", "full"] = "mode"  # project u_r^g onto the active mode's DoFs
    project_user: bool = True  # also project u_h onto the active mode (no-op for sa recordings)
    deadband: float = 1e-3  # ‖u_h‖ at or below: no action observation at this step
    theta_window_s: float = 2.0  # θ̄ = mean θ over the steps with input among the last 2 s of steps
    autonomy_eps: float = 1e-9  # ‖u_r^g‖ below this: θ(g) = zero_autonomy_theta
    zero_autonomy_theta: float = math.pi / 2  # uninformative angle
    prior: Literal["uniform"] = "uniform"

    def validate(self) -> None:
        """Raises: ConfigError for out-of-range values."""
        if not 0.0 <= self.delta <= 1.0:
            raise ConfigError(f"rbii.delta must be in [0, 1], got {self.delta}")
        if isinstance(self.kappa, str):
            if self.kappa != "auto":
                raise ConfigError(f"rbii.kappa must be 'auto' or a length in metres, got {self.kappa!r}")
        elif not self.kappa > 0:
            raise ConfigError(f"rbii.kappa must be > 0, got {self.kappa}")
        if not self.kappa_min > 0:
            raise ConfigError(f"rbii.kappa_min must be > 0, got {self.kappa_min}")
        if not self.beta >= 0:
            raise ConfigError(f"rbii.beta must be >= 0, got {self.beta}")
        if not self.deadband >= 0:
            raise ConfigError(f"rbii.deadband must be >= 0, got {self.deadband}")
        if not self.theta_window_s > 0:
            raise ConfigError(f"rbii.theta_window_s must be > 0, got {self.theta_window_s}")
        if not 0.0 <= self.zero_autonomy_theta <= math.pi:
            raise ConfigError(f"rbii.zero_autonomy_theta must be in [0, pi], got {self.zero_autonomy_theta}")


@dataclass(frozen=True)
class JavdaniConfig:
    """Peer ``javdani``: hindsight-optimization goal predictor (Javdani, Srinivasa, Bagnell 2015, eq. 1–3).

    Defaults are the constants of the authors' released predictor (``HuberAssistancePolicy``,
    ``GoalPredictor``); see docs/methods.md.
    """

    translation_linear: float = 2.25  # L_t, slope of the linear part of the translation cost (per m)
    translation_switch: float = 0.07  # δ_t, m: quadratic below, linear above
    translation_constant: float = 0.2  # c_t, constant added to the slope (per m)
    rotation: bool = True  # include the rotation cost (goals/hand with unknown orientation add 0)
    rotation_linear: float = 0.20  # L_r, per rad
    rotation_switch: float = math.pi / 32  # δ_r, rad
    rotation_constant: float = 0.01  # c_r, per rad
    rotation_weight: float = 0.07  # w_r, multiplies the whole rotation cost
    action_time_s: float = 0.1  # Δt the user's command is applied for in Q (the source's ACTION_APPLY_TIME)
    scale: float = 1.0  # multiplies Q − V in the update (1 in the source)
    max_probability: float = 0.99  # top probability cap (the excess is spread evenly over the other goals)
    update_without_input: bool = True  # the source updates every cycle, also with a zero command

    def validate(self) -> None:
        """Raises: ConfigError for non-positive switches/times or a cap outside (0, 1]."""
        for name in ("translation_switch", "rotation_switch", "action_time_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"javdani.{name} must be > 0, got {getattr(self, name)}")
        for name in ("translation_linear", "translation_constant", "rotation_linear", "rotation_constant",
                     "rotation_weight", "scale"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"javdani.{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 < self.max_probability <= 1.0:
            raise ConfigError(f"javdani.max_probability must be in (0, 1], got {self.max_probability}")


@dataclass(frozen=True)
class DftConfig:
    """Peer ``dft``: dynamic-field intent filter (Gopinath, Jain, Argall 2017; Gopinath & Argall 2020).

    Ṗ = −P/τ + h/τ + Λ(σ(c) − ½), forward Euler at the analysis rate, P clipped at `floor` and renormalised.
    """

    tau_active_s: float = 4.0  # τ while the user gives input
    tau_idle_s: float = 100.0  # τ while idle (the field holds its state)
    gain: float = 120.0  # Λ
    resting: Literal["uniform"] = "uniform"  # h = 1/n
    weight_directedness: float = 1.0  # cos∠(v_h, x_g − x)
    weight_agreement: float = 1.0  # cos∠(u_h, u_r^g)
    weight_proximity: float = 0.0  # max(0, 1 − d/proximity_range) (off by default: it drives idle steps)
    proximity_range: float = 1.0  # m
    sigmoid_slope: float = 1.0  # σ(c) = 1 / (1 + exp(−slope·c))
    action_space: Literal["mode", "full"] = "mode"  # project u_r^g (and u_h) onto the active mode first
    deadband: float = 1e-3  # ‖u_h‖ at or below: idle (τ = tau_idle_s, command features 0)
    floor: float = 0.0  # P is clipped at this before renormalising (0: probabilities cannot be negative)

    def validate(self) -> None:
        """Raises: ConfigError for non-positive time constants or negative weights."""
        for name in ("tau_active_s", "tau_idle_s", "proximity_range", "sigmoid_slope"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"dft.{name} must be > 0, got {getattr(self, name)}")
        for name in ("gain", "weight_directedness", "weight_agreement", "weight_proximity", "deadband"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"dft.{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.floor < 1.0:
            raise ConfigError(f"dft.floor must be in [0, 1), got {self.floor}")


ARGALL_COMMANDS: tuple[str, ...] = ("soft_puff", "soft_sip", "hard_sip", "hard_puff")
"""Interface-level commands of ``argall-bayes`` (table order): move +, move −, next mode, previous mode."""


@dataclass(frozen=True)
class ArgallBayesConfig:
    """Peer ``argall-bayes``: interface-aware Bayesian update (Gopinath, Nejati Javaremi, Argall 2021).

    b(g) ∝ b(g) · Σ_a Σ_φ p(φ_m | φ) p(φ | a) p(a | s, g) at every step with a registered command.
    """

    # p(φ_m | φ): rows intended φ, columns measured φ_m, order ARGALL_COMMANDS. Empty: (1 − ε)I + ε/4.
    confusion: tuple[tuple[float, ...], ...] = ()
    measured_noise: float = 0.1  # ε of the default p(φ_m | φ) (the source's DEFAULT_PHM_GIVEN_PHI_NOISE)
    intended_noise: float = 0.1  # ε of p(φ | a) = (1 − ε)I + ε/4 (DEFAULT_PHI_GIVEN_A_NOISE)
    beta: float = 3.0  # rationality of p(a | s, g) = softmax_a(β·U(a, g)) (choice)
    deadband: float = 1e-3  # ‖u_h‖ at or below (and no mode change): no command registered
    idle: Literal["hold", "decay"] = "hold"  # no command: keep the belief, or the source node's decay
    decay_delay_steps: int = 10  # "decay": idle steps before the decay starts (DELAYED_DECAY_THRESHOLD)
    decay_rate: float = 0.008  # "decay": blend 1 − exp(−rate·min(n, decay_max_steps)) toward uniform
    decay_max_steps: int = 1000

    def validate(self) -> None:
        """Raises: ConfigError for an ill-formed table or out-of-range values."""
        if self.confusion:
            rows = self.confusion
            if len(rows) != 4 or any(len(r) != 4 for r in rows):
                raise ConfigError("argall.confusion must be 4 rows of 4 probabilities "
                                  f"(order {', '.join(ARGALL_COMMANDS)})")
            for r in rows:
                if any(not (v >= 0 and math.isfinite(v)) for v in r) or abs(sum(r) - 1.0) > 1e-6:
                    raise ConfigError(f"argall.confusion rows must be probabilities summing to 1, got {list(r)}")
        for name in ("measured_noise", "intended_noise"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"argall.{name} must be in [0, 1], got {getattr(self, name)}")
        if not self.beta >= 0:
            raise ConfigError(f"argall.beta must be >= 0, got {self.beta}")
        if not self.deadband >= 0:
            raise ConfigError(f"argall.deadband must be >= 0, got {self.deadband}")
        if self.decay_delay_steps < 0 or self.decay_max_steps < 0 or not self.decay_rate >= 0:
            raise ConfigError("argall.decay_* must be >= 0")


@dataclass(frozen=True)
class InferenceConfig:
    """Everything `sa infer replay` (and the simulator's online estimator) needs."""

    section: ClassVar[str] = "inference"  # its table in a TOML config (sa_cli.config.build_config)

    amnesic: AmnesicConfig = field(default_factory=AmnesicConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    rbii: RbiiConfig = field(default_factory=RbiiConfig)
    blend: BlendConfig = field(default_factory=BlendConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    javdani: JavdaniConfig = field(default_factory=JavdaniConfig)
    dft: DftConfig = field(default_factory=DftConfig)
    argall: ArgallBayesConfig = field(default_factory=ArgallBayesConfig)
    methods: tuple[str, ...] = ("amnesic", "memory", "rbii1", "rbii2")
    rate: float = 10.0  # Hz, analysis rate (sets the θ̄ window length in steps)
    confidence_threshold: float = CONFIDENCE_THRESHOLD  # C above: "confident" (DESIGN §4)
    logloss_clip: float = 1e-15  # probabilities clipped to [clip, 1] for log-loss (choice)

    def validate(self) -> None:
        """Validate the nested sections too. Raises: ConfigError."""
        for sub in (self.amnesic, self.memory, self.rbii, self.blend, self.policy, self.javdani, self.dft, self.argall):
            sub.validate()
        if not self.rate > 0:
            raise ConfigError(f"rate must be > 0, got {self.rate}")
        if not 0.0 <= self.confidence_threshold <= 1.0:
            raise ConfigError(f"confidence_threshold must be in [0, 1], got {self.confidence_threshold}")
        if not 0.0 < self.logloss_clip < 1.0:
            raise ConfigError(f"logloss_clip must be in (0, 1), got {self.logloss_clip}")
        if not self.methods:
            raise ConfigError("methods must name at least one method")

    @property
    def theta_window_steps(self) -> int:
        """Length in steps of the θ̄ window: max(1, round(theta_window_s · rate))."""
        return max(1, int(round(self.rbii.theta_window_s * self.rate)))
