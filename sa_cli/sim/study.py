"""The study generator: the chapter-6 study (or any TOML design) written as real recordings.

Pipeline per subject (each subject is independent, so the output does not depend on how many worker
processes run them; subjects of one interface are simulated together in chunks, `simulate_subjects`,
each on its own random streams, which gives every subject the recordings it gets alone):

1. traits drawn from the design's distributions for the subject's group × interface;
2. the training task (every goal `training_repetitions` times) under teleoperation;
3. β* of RBII-2 fitted on those training trials (`sa_cli.algorithms.rationality.fit_beta`);
4. tasks 1–4 (every goal once plus change-of-intent trials) under each assistance condition:
   ``none`` (stage 1, teleop) and the online methods of stage 2 (``rbii1``, ``rbii2`` with β*),
   closed loop: the logged u_r, α, belief, confidence and g* are what the online method produced;
5. Likert answers per trial from the assistance the subject experienced, and (optional) the §6.5.1
   human-inference study: observers' predictions on the teleop demonstrations;
6. one recording per trial (`sa_cli.replay.write_trials`).

Randomness: ``np.random.SeedSequence(seed).spawn(n_subjects)`` gives one child per subject (the
i-th child does not depend on how many subjects there are), and each subject's child is split again
per concern (traits, training, each condition, Likert, observers).
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from sa_cli.algorithms.blending import alpha as blend_alpha
from sa_cli.algorithms.blending import pad_goals
from sa_cli.algorithms.inference.config import InferenceConfig
from sa_cli.algorithms.inference.online import OnlineEstimator
from sa_cli.algorithms.policy import autonomy_commands
from sa_cli.algorithms.rationality import RationalityConfig, fit_beta, fit_betas
from sa_cli.config import from_dict, load_toml, merge
from sa_cli.data import IntArray
from sa_cli.errors import ConfigError, SaError, SimulationError
from sa_cli.outputs import check_writable, run_directory, write_manifest, write_table, write_text
from sa_cli.parallel import ExecutorConfig, Progress, map_ordered, resolve
from sa_cli.replay import write_trials
from sa_cli.replay.trial import GROUPS, INTERFACES, HumanPrediction, Trial, TrialInfo
from sa_cli.safe_names import safe_component
from sa_cli.sim.kinematics import quat_from_rpy
from sa_cli.sim.users import (
    TRAIT_NAMES,
    Assistant,
    AssistStep,
    SubjectTraits,
    TrialSpec,
    UserConfig,
    simulate_batch,
    simulate_trials,
)
from sa_cli.stats.metrics import completion_time

DESIGN_DIR = Path(__file__).resolve().parent / "designs"
BUILTIN_DESIGNS = ("chapter6", "small")
FORMATS = ("mcap", "rosbag1", "rosbag2")
ASSISTANCE_METHODS = ("rbii1", "rbii2", "amnesic", "memory")
_DIST_KINDS = {"uniform": 2, "normal": 2, "lognormal": 2, "fixed": 1}
# Sane bounds on the counts a design (or --subjects) may ask for, checked before anything runs: a
# typo such as ``training_repetitions = 1000000000`` is refused instead of simulating for years.
MAX_SUBJECTS = 10_000
MAX_REPETITIONS = 1_000


# ---------------------------------------------------------------------------------------------
# Design: load, merge, validate, dump
# ---------------------------------------------------------------------------------------------


def builtin_design_path(name: str = "chapter6") -> Path:
    """Path of a built-in design (``chapter6`` or ``small``).

    Raises:
        ConfigError: unknown name.
    """
    if name not in BUILTIN_DESIGNS:
        raise ConfigError(f"unknown built-in design {name!r} (known: {', '.join(BUILTIN_DESIGNS)})")
    return DESIGN_DIR / f"{name}.toml"


def load_design(path: str | Path | None = None) -> dict[str, Any]:
    """The effective study design: the built-in ``chapter6`` design with `path` merged on top.

    `path` may also name a built-in design (``"small"``). Tables merge key by key; lists (groups,
    goals, assistance conditions) are replaced as a whole.

    Raises:
        ConfigError: unreadable file or an invalid design (the message names the key and the file).
    """
    base = load_toml(builtin_design_path("chapter6"), "study design")
    if path is None:
        design, where = base, builtin_design_path("chapter6")
    else:
        p = builtin_design_path(str(path)) if str(path) in BUILTIN_DESIGNS else Path(path)
        design, where = merge(base, load_toml(p, "study design")), p
    try:
        validate_design(design)
    except ConfigError as exc:
        raise ConfigError(exc.message, where) from None
    return design


def _require(cond: object, msg: str) -> None:
    if not cond:
        raise ConfigError(msg)


def _check_pose(pose: Any, where: str) -> None:
    _require(isinstance(pose, Mapping), f"{where}: expected a table with position and rpy_deg")
    for key in ("position", "rpy_deg"):
        v = pose.get(key)
        _require(
            isinstance(v, list) and len(v) == 3
            and all(isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) for a in v),
            f"{where}.{key}: expected 3 finite numbers, got {v!r}",
        )


def validate_design(design: Mapping[str, Any]) -> None:
    """Check a (merged) study design; the rules mirror `data/schemas/study-design.schema.json`.

    Raises:
        ConfigError: naming the offending key.
    """
    known = {"study", "groups", "protocol", "user", "traits", "tasks", "likert", "human_inference",
             "inference", "fit_beta"}
    unknown = set(design) - known
    _require(not unknown, f"unknown design section(s): {', '.join(sorted(unknown))}")
    study = design.get("study", {})
    _require(isinstance(study.get("name"), str) and study["name"], "study.name: expected a non-empty string")
    try:
        _start_ns(design)
    except ValueError:
        raise ConfigError(f"study.start_time: not an ISO date-time: {study.get('start_time')!r}") from None
    groups = design.get("groups", [])
    _require(isinstance(groups, list) and groups, "groups: expected at least one [[groups]] entry")
    for i, g in enumerate(groups):
        _require(g.get("group") in GROUPS, f"groups[{i}].group: expected one of {', '.join(GROUPS)}")
        _require(g.get("interface") in ("joystick3", "joystick2", "snp", "headarray"),
                 f"groups[{i}].interface: expected joystick3, joystick2, snp or headarray")
        _require(isinstance(g.get("n"), int) and not isinstance(g.get("n"), bool) and 0 <= g["n"] <= MAX_SUBJECTS,
                 f"groups[{i}].n: expected an integer in [0, {MAX_SUBJECTS}], got {g.get('n')!r}")
        key = f"traits.{g['group']}.{g['interface']}"
        dists = design.get("traits", {}).get(g["group"], {}).get(g["interface"])
        _require(isinstance(dists, Mapping), f"{key}: missing trait distributions for this group")
    _require(sum(g["n"] for g in groups) > 0, "groups: no subjects")
    _require(sum(g["n"] for g in groups) <= MAX_SUBJECTS, f"groups: more than {MAX_SUBJECTS} subjects in all")
    for group, by_iface in design.get("traits", {}).items():
        for iface, dists in by_iface.items():
            for name, spec in dists.items():
                where = f"traits.{group}.{iface}.{name}"
                _require(name in TRAIT_NAMES, f"{where}: unknown trait (known: {', '.join(TRAIT_NAMES)})")
                _require(isinstance(spec, list) and spec and spec[0] in _DIST_KINDS,
                         f"{where}: expected [kind, ...] with kind one of {', '.join(_DIST_KINDS)}")
                _require(len(spec) == 1 + _DIST_KINDS[spec[0]] and all(
                    isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) for a in spec[1:]),
                    f"{where}: {spec[0]} takes {_DIST_KINDS[spec[0]]} finite number(s)")
                if spec[0] == "uniform":
                    _require(spec[1] <= spec[2], f"{where}: uniform low > high")
    proto = design.get("protocol", {})
    tasks = design.get("tasks", {})
    for name in [proto.get("training_task"), *proto.get("tasks", [])]:
        _require(name in tasks, f"protocol: task {name!r} is not defined under [tasks]")
    _require(isinstance(proto.get("training_repetitions"), int)
             and 1 <= proto["training_repetitions"] <= MAX_REPETITIONS,
             f"protocol.training_repetitions: expected an integer in [1, {MAX_REPETITIONS}], "
             f"got {proto.get('training_repetitions')!r}")
    assistance = proto.get("assistance", [])
    _require(isinstance(assistance, list) and assistance, "protocol.assistance: expected a list")
    for a in assistance:
        _require(a == "none" or a in ASSISTANCE_METHODS,
                 f"protocol.assistance: {a!r} is not none or one of {', '.join(ASSISTANCE_METHODS)}")
    ca = proto.get("change_at", [])
    _require(isinstance(ca, list) and len(ca) == 2 and 0 < ca[0] <= ca[1] < 1,
             "protocol.change_at: expected [low, high] with 0 < low <= high < 1")
    _require(isinstance(proto.get("change_of_intent_trials"), int)
             and 0 <= proto["change_of_intent_trials"] <= MAX_REPETITIONS,
             f"protocol.change_of_intent_trials: expected an integer in [0, {MAX_REPETITIONS}], "
             f"got {proto.get('change_of_intent_trials')!r}")
    for name, task in tasks.items():
        _check_pose(task.get("start"), f"tasks.{name}.start")
        goals = task.get("goals", [])
        _require(isinstance(goals, list) and len(goals) >= 1, f"tasks.{name}.goals: expected at least one goal")
        names = [g.get("name") for g in goals]
        _require(all(isinstance(n, str) and n for n in names), f"tasks.{name}.goals: every goal needs a name")
        _require(len(set(names)) == len(names), f"tasks.{name}.goals: goal names must be unique")
        for j, g in enumerate(goals):
            _check_pose(g, f"tasks.{name}.goals[{j}]")
    try:
        user_config(design)
    except SimulationError as exc:
        raise ConfigError(exc.message) from None
    lik = design.get("likert", {})
    _require(isinstance(lik.get("scale"), int) and 2 <= lik["scale"] <= 100,
             "likert.scale: expected an integer in [2, 100]")
    for j, qn in enumerate(lik.get("questions", [])):
        _require(isinstance(qn.get("id"), str) and isinstance(qn.get("text"), str),
                 f"likert.questions[{j}]: expected id and text")
    hi = design.get("human_inference", {})
    if hi.get("enabled", False):
        _require(isinstance(hi.get("observers"), int) and 1 <= hi["observers"] <= MAX_SUBJECTS,
                 f"human_inference.observers: expected an integer in [1, {MAX_SUBJECTS}]")
        fr = hi.get("fractions", [])
        _require(isinstance(fr, list) and fr and all(0 < f <= 1 for f in fr),
                 "human_inference.fractions: expected numbers in (0, 1]")
    inference_config(design)
    fit_config(design)


def user_config(design: Mapping[str, Any]) -> UserConfig:
    """The `UserConfig` of a design's ``[user]`` table (defaults for missing keys)."""
    base = dataclasses.asdict(UserConfig())
    return from_dict(UserConfig, merge(base, design.get("user", {})), "user")


def inference_config(design: Mapping[str, Any]) -> Any:
    """The online estimator's `InferenceConfig` (defaults ← the design's ``[inference]`` table)."""
    base = dataclasses.asdict(InferenceConfig())
    return from_dict(InferenceConfig, merge(base, design.get("inference", {})), "inference")


def fit_config(design: Mapping[str, Any]) -> Any:
    """The `RationalityConfig` used to fit β on the training trials (no bootstrap unless asked)."""
    base = {**dataclasses.asdict(RationalityConfig()), "bootstrap": 0}
    return from_dict(RationalityConfig, merge(base, design.get("fit_beta", {})), "fit_beta")


def dump_toml(data: Mapping[str, Any]) -> str:
    """The design as TOML text (`tomli_w`; `tomllib.loads` gives `data` back)."""
    return tomli_w.dumps(data)


# ---------------------------------------------------------------------------------------------
# Subjects and traits
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SubjectSlot:
    """One subject of the study before its traits are drawn."""

    index: int
    subject: str
    group: str
    interface: str


def allocate_subjects(design: Mapping[str, Any], n_subjects: int | None = None) -> list[SubjectSlot]:
    """The subjects of the study, group by group (S01, S02, ...).

    With `n_subjects`, the design's group sizes are scaled to that total (largest remainder, and
    every group with subjects keeps at least one when `n_subjects` allows).

    Raises:
        ConfigError: `n_subjects` < 1.
    """
    groups = design["groups"]
    counts = [int(g["n"]) for g in groups]
    if n_subjects is not None:
        if not 1 <= n_subjects <= MAX_SUBJECTS:
            raise ConfigError(f"--subjects must be in [1, {MAX_SUBJECTS}], got {n_subjects}")
        total = sum(counts)
        quota = [c * n_subjects / total for c in counts]
        alloc = [int(math.floor(q)) for q in quota]
        nonzero = [i for i, c in enumerate(counts) if c > 0]
        if n_subjects >= len(nonzero):
            for i in nonzero:
                alloc[i] = max(alloc[i], 1)
        while sum(alloc) > n_subjects:
            i = max(range(len(alloc)), key=lambda j: (alloc[j] - quota[j], alloc[j]))
            alloc[i] -= 1
        order = sorted(range(len(counts)), key=lambda j: (-(quota[j] - alloc[j]), j))
        k = 0
        while sum(alloc) < n_subjects:
            alloc[order[k % len(order)]] += 1
            k += 1
        counts = alloc
    total = sum(counts)
    width = max(2, len(str(total)))
    slots: list[SubjectSlot] = []
    for g, c in zip(groups, counts, strict=True):
        for _ in range(c):
            i = len(slots)
            slots.append(SubjectSlot(i, f"S{i + 1:0{width}d}", g["group"], g["interface"]))
    return slots


def draw(spec: Sequence[Any], rng: np.random.Generator) -> float:
    """One value from a trait distribution ``[kind, a, b]`` (see `docs/simulation.md`)."""
    kind = spec[0]
    if kind == "fixed":
        return float(spec[1])
    if kind == "uniform":
        return float(rng.uniform(spec[1], spec[2]))
    if kind == "normal":
        return float(max(rng.normal(spec[1], spec[2]), 0.0))
    if kind == "lognormal":
        return float(spec[1] * math.exp(spec[2] * rng.standard_normal()))
    raise ConfigError(f"unknown distribution kind {kind!r}")


def draw_traits(design: Mapping[str, Any], slot: SubjectSlot, rng: np.random.Generator) -> SubjectTraits:
    """The subject's true traits, drawn in the fixed order of `TRAIT_NAMES` (missing ones: defaults)."""
    dists = design["traits"][slot.group][slot.interface]
    defaults = SubjectTraits(slot.subject, slot.group, slot.interface, noise_deg=10.0)
    values = {}
    for name in TRAIT_NAMES:
        value = draw(dists[name], rng) if name in dists else getattr(defaults, name)
        values[name] = value
    return SubjectTraits(slot.subject, slot.group, slot.interface, **values)


# ---------------------------------------------------------------------------------------------
# Trials of a subject
# ---------------------------------------------------------------------------------------------


def task_geometry(design: Mapping[str, Any], task: str) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """A task's start pose (7,), goal poses (G, 7) and goal names."""
    spec = design["tasks"][task]

    def pose(p: Mapping[str, Any]) -> np.ndarray:
        return np.concatenate([np.asarray(p["position"], float), quat_from_rpy(np.radians(p["rpy_deg"]))])

    goals = np.stack([pose(g) for g in spec["goals"]])
    return pose(spec["start"]), goals, tuple(g["name"] for g in spec["goals"])


def condition_name(assistance: str) -> str:
    """The file-name word of an assistance condition (``none`` → ``teleop``)."""
    return "teleop" if assistance == "none" else assistance


def trial_specs(
    design: Mapping[str, Any], traits: SubjectTraits, stage: str, assistance: str,
    rng: np.random.Generator, ext: str,
) -> list[TrialSpec]:
    """The trials of one subject under one condition (training: every goal × repetitions).

    Args:
        design: the study design.
        traits: the subject.
        stage: ``training``, ``teleop`` or ``shared``.
        assistance: ``none`` or an online method.
        rng: draws trial order, change-of-intent goals and change points.
        ext: file suffix of the recordings (``.mcap``, ``.bag`` or ``""`` for rosbag2 directories).
    """
    proto = design["protocol"]
    study = design["study"]["name"]
    out: list[TrialSpec] = []
    if stage == "training":
        task = proto["training_task"]
        start, goals, names = task_geometry(design, task)
        n = 0
        for rep in range(proto["training_repetitions"]):
            order = rng.permutation(len(names)) if proto.get("shuffle", True) else np.arange(len(names))
            for g in order:
                n += 1
                tid = f"{traits.subject}_{task}_{names[g]}_r{rep + 1}"
                out.append(_spec(study, traits, task, n, stage, assistance, start, goals, names, int(g), -1,
                                 0.5, tid, ext))
        return out
    cond = condition_name(assistance)
    lo, hi = proto["change_at"]
    for task in proto["tasks"]:
        start, goals, names = task_geometry(design, task)
        plan: list[tuple[int, int, float]] = [(g, -1, 0.5) for g in range(len(names))]
        if len(names) >= 2:
            for _ in range(proto["change_of_intent_trials"]):
                a, b = rng.choice(len(names), size=2, replace=False)
                plan.append((int(a), int(b), float(rng.uniform(lo, hi))))
        order = rng.permutation(len(plan)) if proto.get("shuffle", True) else np.arange(len(plan))
        n_change = 0
        for n, j in enumerate(order, start=1):
            g, to, at = plan[j]
            if to >= 0:
                n_change += 1
                suffix = f"change{n_change}" if proto["change_of_intent_trials"] > 1 else "change"
                tid = f"{traits.subject}_{task}_{cond}_{suffix}"
            else:
                tid = f"{traits.subject}_{task}_{cond}_{names[g]}"
            out.append(_spec(study, traits, task, n, stage, assistance, start, goals, names, g, to, at, tid, ext))
    return out


def _spec(study: str, traits: SubjectTraits, task: str, n: int, stage: str, assistance: str,
          start: np.ndarray, goals: np.ndarray, names: tuple[str, ...], g: int, to: int, at: float,
          tid: str, ext: str) -> TrialSpec:
    info = TrialInfo(
        study=study, subject=traits.subject, group=traits.group, interface=traits.interface, task=task,
        trial=n, stage=stage, assistance=assistance, change_of_intent=to >= 0, goal_names=names,
        initial_goal=names[g],
    )
    return TrialSpec(info=info, trial_id=tid, start=start, goals=goals, goal_names=names, goal=g,
                     change_to=to, change_at=at, source=f"logs/{safe_component(tid)}{ext}")


class OnlineAssistant:
    """Closed-loop shared autonomy: online inference → α(C) → u_r^{g*} (DESIGN §3).

    Args:
        specs: the batch's trials (their goals).
        method: the online inference method (``rbii1``, ``rbii2``, ...), or one per spec (rows of
            different methods share one batch; each method's estimator sees only its rows).
        cfg: the `InferenceConfig` (blend and policy sections included).
        beta: the subject's β (RBII-2), or one per spec (rows of several subjects share one batch).
    """

    def __init__(self, specs: Sequence[TrialSpec], method: str | Sequence[str], cfg: Any,
                 beta: float | Sequence[float] | None = None) -> None:
        n = len(specs)
        self.goals, self.goal_mask = pad_goals([s.goals for s in specs])
        methods = [method] * n if isinstance(method, str) else list(method)
        betas = None if beta is None else np.full(n, float(beta)) if isinstance(beta, (int, float)) \
            else np.array([float(b) for b in beta])
        self.estimators = []
        for name in dict.fromkeys(methods):
            rows = np.flatnonzero(np.array(methods) == name)
            params = {"beta": betas[rows]} if betas is not None and name == "rbii2" else None
            est = OnlineEstimator(self.goals[rows], self.goal_mask[rows], cfg=cfg, method=name, params=params)
            self.estimators.append((rows, est))
        self.cfg = cfg
        self.rows = np.arange(n)

    def step(self, x: np.ndarray, q: np.ndarray, u_h: np.ndarray, dof_mask: np.ndarray) -> AssistStep:
        """One closed-loop step (see `sa_cli.sim.users.Assistant`)."""
        n, g = self.goal_mask.shape
        belief = np.zeros((n, g))
        pred = np.zeros(n, dtype=np.int64)
        conf = np.zeros(n)
        for rows, est in self.estimators:
            b, p, c = est.step(x[rows], q[rows], u_h[rows], dof_mask[rows])
            belief[rows], pred[rows], conf[rows] = b, p, c
        u_all = autonomy_commands(x, q, self.goals, self.goal_mask, self.cfg.policy)
        u_r = u_all[self.rows, pred]
        return AssistStep(alpha=blend_alpha(conf, self.cfg.blend), confidence=conf, predicted_goal=pred,
                          belief=belief, u_r=u_r)


def fit_subject_beta(trials: Sequence[Trial], design: Mapping[str, Any]) -> tuple[float, bool]:
    """β* of RBII-2 from a subject's training trials; (β, fitted) — the config default if the fit fails."""
    icfg = inference_config(design)
    try:
        fit = fit_beta(list(trials), icfg, fit_config(design))
    except SaError:
        return float(icfg.rbii.beta), False
    value = float(fit.beta)
    return (value, True) if math.isfinite(value) else (float(icfg.rbii.beta), False)


def fit_subject_betas(trainings: Sequence[Sequence[Trial]], design: Mapping[str, Any]) -> list[tuple[float, bool]]:
    """`fit_subject_beta` of several subjects in one batched fit (`fit_betas`: the fit never mixes subjects'
    trials, so each β is the one fitted alone); per subject if the batched fit fails."""
    icfg = inference_config(design)
    try:
        fits = fit_betas({i: list(t) for i, t in enumerate(trainings)}, icfg, fit_config(design))
    except SaError:
        return [fit_subject_beta(t, design) for t in trainings]
    out: list[tuple[float, bool]] = []
    for i in range(len(trainings)):
        value = float(fits[i].beta)
        ok = fits[i].n_trials > 0 and math.isfinite(value)
        out.append((value, True) if ok else (float(icfg.rbii.beta), False))
    return out


# ---------------------------------------------------------------------------------------------
# Likert answers and human-inference observers
# ---------------------------------------------------------------------------------------------


def likert_rows(
    design: Mapping[str, Any], traits: SubjectTraits, trials: Sequence[Trial], rng: np.random.Generator
) -> list[dict[str, Any]]:
    """Per-trial Likert answers from the assistance the subject experienced (model: docs/simulation.md).

    Latent score per question = 4 + help·(share of time assisted toward the right goal)
    − harm·(share assisted toward a wrong goal) + speed·(relative time saved against the subject's own
    teleop trial of the same task and goal) + a per-subject bias + noise; rounded and clipped to the
    scale (teleop trials: no assistance, so help = harm = speed = 0).
    """
    lik = design["likert"]
    scale = int(lik["scale"])
    questions = lik.get("questions", [])
    # (help, harm, speed) weights per question; Q2-like questions weigh correctness more.
    weights = [(2.0, 3.0, 2.5), (3.0, 4.0, 1.0)]
    bias = rng.normal(0.0, 0.5, size=len(questions))
    def key(tr: Trial) -> tuple[str, str]:
        return tr.info.task, "change" if tr.info.change_of_intent else tr.info.initial_goal

    baseline = {key(tr): _completion(tr) for tr in trials if tr.info.stage == "teleop"}
    rows = []
    for tr in trials:
        if tr.info.stage == "training":
            continue
        t_done = _completion(tr)
        base = baseline.get(key(tr), t_done)
        gain = float(np.clip((base - t_done) / max(base, 1e-9), -1.0, 1.0))
        if tr.alpha is not None and tr.predicted_goal is not None:
            on = tr.alpha > 0
            right = float(np.mean(on & (tr.predicted_goal == tr.true_goal)))
            wrong = float(np.mean(on & (tr.predicted_goal != tr.true_goal)))
        else:
            right = wrong = gain = 0.0
        for j, qn in enumerate(questions):
            w_help, w_harm, w_speed = weights[min(j, len(weights) - 1)]
            latent = 4.0 + w_help * right - w_harm * wrong + w_speed * gain + bias[j] + rng.normal(0.0, 0.7)
            latent = 1.0 + (latent - 1.0) * (scale - 1) / 6.0  # the model is on a 1..7 scale
            rows.append({
                "subject": traits.subject, "group": traits.group, "interface": traits.interface,
                "task": tr.info.task, "trial": tr.info.trial, "stage": tr.info.stage,
                "assistance": tr.info.assistance, "question": qn["id"],
                "answer": int(np.clip(round(latent), 1, scale)), "trial_id": tr.trial_id,
            })
    return rows


def _completion(tr: Trial) -> float:
    return completion_time(tr)


@dataclass(frozen=True)
class Observer:
    """A human observer of the §6.5.1 study: how sharply and how surely they judge a motion."""

    name: str
    sharpness: float  # scale of the softmax over goal scores
    sure: float  # top − second probability needed to name a goal (else "not sure")
    heading_weight: float  # weight of the motion direction against proximity


def draw_observers(n: int, seed: int) -> list[Observer]:
    """`n` observers, drawn from their own seed stream (independent of the subjects)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 6051]))
    return [
        Observer(f"O{i + 1}", float(rng.uniform(2.0, 5.0)), float(rng.uniform(0.3, 0.6)),
                 float(rng.uniform(0.5, 2.0)))
        for i in range(n)
    ]


def observer_predictions(
    trial: Trial, observers: Sequence[Observer], fractions: Sequence[float], rng: np.random.Generator
) -> list[HumanPrediction]:
    """What each observer says at each fraction of a replayed trial (a goal name, or "" = not sure).

    An observer scores each goal by proximity (−d/0.2 m) and by the angle between the recent motion
    (last 1 s) and the direction to the goal, softmaxes with its sharpness plus noise, and names the
    top goal only if it leads the second by its `sure` margin (noise N(0, 0.5) on the scores).
    """
    out: list[HumanPrediction] = []
    n = trial.n_steps
    gpos = trial.goals[:, :3]
    for f in fractions:
        k = int(round(f * (n - 1)))
        k0 = max(0, k - 10)
        x = trial.x[k]
        d = np.linalg.norm(gpos - x, axis=1)
        v = trial.x[k] - trial.x[k0]
        to_goal = gpos - x
        if np.linalg.norm(v) > 1e-3:
            cosang = to_goal @ v / np.maximum(np.linalg.norm(to_goal, axis=1) * np.linalg.norm(v), 1e-9)
            angle = np.arccos(np.clip(cosang, -1.0, 1.0)) / math.pi
        else:
            angle = np.full(len(d), 0.5)
        for j, ob in enumerate(observers):
            score = -d / 0.2 - ob.heading_weight * 2.0 * angle + rng.normal(0.0, 0.5, size=len(d))
            p = np.exp(ob.sharpness * (score - score.max()))
            p /= p.sum()
            top = np.argsort(-p)
            margin = p[top[0]] - (p[top[1]] if len(p) > 1 else 0.0)
            goal = trial.goal_names[int(top[0])] if margin >= ob.sure else ""
            # Observers answer a millisecond apart (one message per answer, distinct timestamps).
            out.append(HumanPrediction(max(float(trial.t[k]) - 0.001 * j, 0.0), ob.name, goal))
    return out


# ---------------------------------------------------------------------------------------------
# One subject, the whole study
# ---------------------------------------------------------------------------------------------


@dataclass
class SubjectResult:
    """What one subject's simulation returns to the study driver."""

    traits: SubjectTraits
    beta: float
    beta_fitted: bool
    files: list[str]
    likert: list[dict[str, Any]]
    n_trials: int
    trials: list[Trial] | None = None


def _start_ns(design: Mapping[str, Any]) -> int:
    text = str(design.get("study", {}).get("start_time", "2026-01-05T09:00:00Z")).replace("Z", "+00:00")
    when = _dt.datetime.fromisoformat(text)
    if when.tzinfo is None:
        when = when.replace(tzinfo=_dt.UTC)
    return int(round(when.timestamp())) * 1_000_000_000


def _extension(fmt: str) -> str:
    return {"mcap": ".mcap", "rosbag1": ".bag", "rosbag2": ""}[fmt]


def simulate_subject(
    design: Mapping[str, Any], slot: SubjectSlot, seed: np.random.SeedSequence, *,
    fmt: str = "mcap", storage: str = "mcap", out_dir: str | Path | None = None, force: bool = False,
    keep_trials: bool = False, study_seed: int = 0,
) -> SubjectResult:
    """Simulate every trial of one subject and (with `out_dir`) write one recording per trial.

    Args:
        design: the validated study design.
        slot: which subject (index, id, group, interface).
        seed: the subject's own seed sequence.
        fmt / storage: recording format (``mcap``, ``rosbag1``, ``rosbag2``) and rosbag2 storage.
        out_dir: the study directory (recordings go to ``out_dir/logs``); None: write nothing.
        force: overwrite existing recordings.
        keep_trials: return the `Trial` objects too.
        study_seed: the study seed (observers are drawn from it, shared by all subjects).

    Returns:
        The subject's traits, β, recordings written and Likert rows.
    """
    return simulate_subjects(design, [slot], [seed], fmt=fmt, storage=storage, out_dir=out_dir, force=force,
                             keep_trials=keep_trials, study_seed=study_seed)[0]


def simulate_subjects(
    design: Mapping[str, Any], slots: Sequence[SubjectSlot], seeds: Sequence[np.random.SeedSequence], *,
    fmt: str = "mcap", storage: str = "mcap", out_dir: str | Path | None = None, force: bool = False,
    keep_trials: bool = False, study_seed: int = 0,
) -> list[SubjectResult]:
    """`simulate_subject` of several subjects of one interface, their trials in shared lock-step batches.

    Every subject draws from its own seed, so each result is the one `simulate_subject` gives alone;
    running them together pays the per-step cost of the simulation once for all (the training batches
    together, then β* of all in one batched fit, then the assisted batches together).

    Raises:
        SimulationError: subjects of different interfaces.
    """
    ucfg = user_config(design)
    icfg = inference_config(design)
    ext = _extension(fmt)
    proto = design["protocol"]
    streams = [seed.spawn(8) for seed in seeds]
    # per subject: traits, training, Likert, observers, plan (trial orders), then the assisted batch
    rngs = [[np.random.default_rng(s) for s in ss[:5]] for ss in streams]
    traits = [draw_traits(design, slot, r[0]) for slot, r in zip(slots, rngs, strict=True)]

    training = simulate_batch([(tr, trial_specs(design, tr, "training", "none", r[4], ext), r[1])
                               for tr, r in zip(traits, rngs, strict=True)], ucfg)
    betas = fit_subject_betas(training, design) if "rbii2" in proto["assistance"] else \
        [(float(icfg.rbii.beta), False)] * len(training)  # β* is needed online only by RBII-2
    conditions = list(proto["assistance"])
    batches: list[tuple[SubjectTraits, list[TrialSpec], np.random.Generator]] = []
    for slot, tr, r, ss in zip(slots, traits, rngs, streams, strict=True):
        shared = [a for a in conditions if a != "none"]
        if slot.index % 2 == 1 and len(shared) > 1:  # counterbalance the order of the shared conditions
            shared = shared[::-1]
        ordered = (["none"] if "none" in conditions else []) + shared
        # Every condition's trials run in one lock-step batch; each online method drives its own rows.
        specs: list[TrialSpec] = []
        for assistance in ordered:
            stage = "teleop" if assistance == "none" else "shared"
            specs.extend(trial_specs(design, tr, stage, assistance, r[4], ext))
        batches.append((tr, specs, np.random.default_rng(ss[5])))
    all_specs = [spec for _, specs, _ in batches for spec in specs]
    row_beta = [beta for (beta, _), (_, specs, _) in zip(betas, batches, strict=True) for _ in specs]
    shared_rows = np.array([i for i, sp in enumerate(all_specs) if sp.info.assistance != "none"], dtype=np.int64)
    groups: list[tuple[IntArray, Assistant]] = [] if shared_rows.size == 0 else [(shared_rows, OnlineAssistant(
        [all_specs[i] for i in shared_rows], [all_specs[i].info.assistance for i in shared_rows], icfg,
        [row_beta[i] for i in shared_rows]))]
    assisted = simulate_batch(batches, ucfg, groups)
    return [
        _finish_subject(design, slot, tr, beta, fitted, list(tt) + list(at), r[2], r[3], fmt=fmt, storage=storage,
                        out_dir=out_dir, force=force, keep_trials=keep_trials, study_seed=study_seed)
        for slot, tr, (beta, fitted), tt, at, r in zip(slots, traits, betas, training, assisted, rngs, strict=True)
    ]


def _finish_subject(
    design: Mapping[str, Any], slot: SubjectSlot, traits: SubjectTraits, beta: float, fitted: bool,
    trials: list[Trial], rng_likert: np.random.Generator, rng_obs: np.random.Generator, *, fmt: str, storage: str,
    out_dir: str | Path | None, force: bool, keep_trials: bool, study_seed: int,
) -> SubjectResult:
    """A simulated subject's observers, clock, Likert answers and recordings."""
    hi = design.get("human_inference", {})
    if hi.get("enabled", False):
        observers = draw_observers(int(hi["observers"]), study_seed)
        trials = [
            tr.with_(human_predictions=observer_predictions(tr, observers, hi["fractions"], rng_obs))
            if tr.info.stage == hi.get("stage", "teleop") else tr
            for tr in trials
        ]

    # A subject's clock: one session per day, trials back to back with a pause.
    t_ns = _start_ns(design) + int(round(slot.index * float(design["study"].get("subject_gap_s", 86400.0))
                                         * 1e9))
    gap_ns = int(round(float(design["study"].get("trial_gap_s", 20.0)) * 1e9))
    timed: list[Trial] = []
    for tr in trials:
        timed.append(tr.with_(start_ns=t_ns))
        t_ns += int(round(tr.duration * 1e9)) + gap_ns
    trials = timed

    likert = likert_rows(design, traits, trials, rng_likert)
    files: list[str] = []
    if out_dir is not None:
        out = Path(out_dir)
        for tr in trials:
            path = out / tr.source
            write_trials(path, [tr], fmt=fmt, storage=storage, force=force)
            files.append(tr.source)
    return SubjectResult(traits, beta, fitted, files, likert, len(trials), trials if keep_trials else None)


#: Subjects simulated together (one lock-step batch, one task of the executor): the per-step Python cost of
#: the simulation is paid once per chunk. Chunks never mix interfaces and do not depend on the workers.
CHUNK_SUBJECTS = 8


def subject_chunks(slots: Sequence[SubjectSlot], size: int = CHUNK_SUBJECTS) -> list[list[SubjectSlot]]:
    """The slots split by interface (in order of first appearance) into near-equal runs of at most `size`."""
    by_interface: dict[str, list[SubjectSlot]] = {}
    for slot in slots:
        by_interface.setdefault(slot.interface, []).append(slot)
    chunks: list[list[SubjectSlot]] = []
    for group in by_interface.values():
        k = math.ceil(len(group) / size)
        chunks.extend(group[j * len(group) // k:(j + 1) * len(group) // k] for j in range(k))
    return chunks


def _subjects_job(args: tuple[Any, ...]) -> list[SubjectResult]:
    design, slots, seeds, fmt, storage, out_dir, force, study_seed = args
    return simulate_subjects(design, slots, seeds, fmt=fmt, storage=storage, out_dir=out_dir, force=force,
                             study_seed=study_seed)


@dataclass
class StudyResult:
    """Summary of `simulate_study`."""

    out: Path
    n_subjects: int
    n_trials: int
    files: list[str]
    subjects: Any  # pandas DataFrame (subjects.csv)
    likert: Any  # pandas DataFrame (likert.csv)


def default_workers() -> int:
    """Worker processes when not given: the usable CPUs."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def simulate_study(
    out: str | Path,
    *,
    design: str | Path | Mapping[str, Any] | None = None,
    n_subjects: int | None = None,
    seed: int = 0,
    fmt: str = "mcap",
    storage: str = "mcap",
    workers: int | None = None,
    executor: ExecutorConfig | None = None,
    force: bool = False,
    on_progress: Progress | None = None,
) -> StudyResult:
    """Simulate a whole study and write it to `out` (DESIGN §6).

    Writes ``out/logs/<trial id>.<ext>`` (one recording per trial), ``out/study.toml`` (the effective
    design), ``out/subjects.csv`` (true traits and β* used online), ``out/likert.csv`` and
    ``out/manifest.json``.

    Args:
        out: the study directory.
        design: a design file, a built-in name (``chapter6``, ``small``), an already loaded design, or
            None (``chapter6``).
        n_subjects: scale the design's groups to this many subjects.
        seed: the study seed (same seed → byte-identical recordings, whatever `workers`).
        fmt / storage: ``mcap``, ``rosbag1`` or ``rosbag2`` (with ``mcap`` or ``sqlite3`` storage).
        workers: processes, one subject at a time each (None: the usable CPUs).
        executor: where to simulate instead (`sa_cli.parallel`; one task per subject). On a remote dask
            scheduler `out` must be a folder the workers share: each subject writes its own recordings.
        force: overwrite existing outputs.
        on_progress: called with the number of subjects done as each chunk of them finishes.

    Returns:
        A `StudyResult`.

    Raises:
        ConfigError: an invalid design or option. OutputExistsError: outputs exist without `force`.
    """
    import pandas as pd

    if fmt not in FORMATS:
        raise ConfigError(f"unknown format {fmt!r} (use {', '.join(FORMATS)})")
    if storage not in ("mcap", "sqlite3"):
        raise ConfigError(f"unknown rosbag2 storage {storage!r} (use mcap or sqlite3)")
    if isinstance(design, Mapping):
        eff = dict(design)
        validate_design(eff)
    else:
        eff = load_design(design)
    out = Path(out)
    check_writable(out, force)
    slots = allocate_subjects(eff, n_subjects)
    seeds = np.random.SeedSequence(seed).spawn(len(slots))
    ex = resolve(default_workers() if workers is None else workers, executor)
    import multiprocessing as mp

    # The study is built in a hidden sibling and renamed onto `out` when complete: an interrupted or
    # failed run leaves no half study that `sa infer replay` could take for a whole one.
    with run_directory(out, force) as tmp:
        chunks = subject_chunks(slots)
        jobs = [(eff, chunk, [seeds[s.index] for s in chunk], fmt, storage, str(tmp), True, seed) for chunk in chunks]
        (tmp / "logs").mkdir(parents=True, exist_ok=True)
        sizes = iter([len(c) for c in chunks])  # near-equal: progress advances by a chunk's size as one finishes

        def chunk_done(_n: int) -> None:
            if on_progress is not None:
                on_progress(next(sizes, 0))

        results: list[list[SubjectResult]] = map_ordered(_subjects_job, jobs, ex, on_done=chunk_done,
                                                         mp_context=mp.get_context("spawn"))
        by_index = {s.index: r for chunk, rs in zip(chunks, results, strict=True)
                    for s, r in zip(chunk, rs, strict=True)}
        done = [by_index[s.index] for s in slots]
        files = [f for r in done for f in r.files]
        repeated = sorted({f for f in files if files.count(f) > 1})
        if repeated:
            raise SimulationError(f"two trials would write one recording ({', '.join(repeated[:3])}): make the "
                                  "subject, task and goal names unique")
        subjects = pd.DataFrame([{**r.traits.as_row(), "beta": r.beta, "beta_fitted": r.beta_fitted} for r in done])
        likert = pd.DataFrame([row for r in done for row in r.likert],
                              columns=["subject", "group", "interface", "task", "trial", "stage", "assistance",
                                       "question", "answer", "trial_id"])
        effective = dict(eff)
        effective["study"] = {**eff["study"], "seed": seed, "n_subjects": len(slots), "format": fmt}
        write_text(tmp / "study.toml", "# Effective study design written by `sa simulate study`\n"
                   + dump_toml(effective), force=True)
        write_table(subjects, tmp / "subjects.csv", force=True)
        write_table(likert, tmp / "likert.csv", force=True)
        design_file = [] if design is None or isinstance(design, Mapping) or str(design) in BUILTIN_DESIGNS \
            else [design]
        write_manifest(tmp, design_file, {"design": effective}, seed, extra={"files": len(files)})
    return StudyResult(out, len(slots), sum(r.n_trials for r in done), files, subjects, likert)


def simulate_single_trial(
    *,
    design: str | Path | Mapping[str, Any] | None = None,
    task: str = "task2",
    goal: str | None = None,
    change_to: str | None = None,
    interface: str = "joystick3",
    group: str = "uninjured",
    assistance: str = "none",
    beta: float | None = None,
    seed: int = 0,
    traits: Mapping[str, float] | None = None,
) -> tuple[Trial, SubjectTraits]:
    """One quick trial (for docs, tests and trying a user model): a fresh subject on one task.

    Args:
        design: study design (default chapter6).
        task: task name; goal: goal name (default the first); change_to: a second goal for a
            change-of-intent trial.
        interface / group: the subject's group (traits drawn from the design's distributions).
        assistance: ``none`` or an online method (``rbii1``, ``rbii2``); beta: β for RBII-2.
        seed: seed of the trait draw and of the trial.
        traits: fixed trait values overriding the drawn ones (e.g. ``{"noise_deg": 30}``).

    Returns:
        The trial and the subject's traits.

    Raises:
        ConfigError: unknown task, goal, interface or group.
    """
    eff = dict(design) if isinstance(design, Mapping) else load_design(design)
    if task not in eff["tasks"]:
        raise ConfigError(f"unknown task {task!r} (design has: {', '.join(eff['tasks'])})")
    if interface not in INTERFACES or group not in GROUPS:
        raise ConfigError(f"unknown interface {interface!r} or group {group!r}")
    if assistance != "none" and assistance not in ASSISTANCE_METHODS:
        raise ConfigError(f"unknown assistance {assistance!r}")
    dists = eff["traits"].get(group, {}).get(interface)
    if dists is None:
        raise ConfigError(f"the design has no trait distributions for {group} / {interface}")
    slot = SubjectSlot(0, "S01", group, interface)
    ss = np.random.SeedSequence(seed).spawn(2)
    drawn = draw_traits(eff, slot, np.random.default_rng(ss[0]))
    if traits:
        unknown = set(traits) - set(TRAIT_NAMES)
        if unknown:
            raise ConfigError(f"unknown trait(s): {', '.join(sorted(unknown))}")
        values = {name: getattr(drawn, name) for name in TRAIT_NAMES} | {k: float(v) for k, v in traits.items()}
        drawn = SubjectTraits(drawn.subject, drawn.group, drawn.interface, **values)
    start, goals, names = task_geometry(eff, task)
    g = names.index(goal) if goal is not None and goal in names else 0
    if goal is not None and goal not in names:
        raise ConfigError(f"task {task} has no goal {goal!r} (goals: {', '.join(names)})")
    to = -1
    if change_to is not None:
        if change_to not in names or change_to == names[g]:
            raise ConfigError(f"change_to must be another goal of {task} (goals: {', '.join(names)})")
        to = names.index(change_to)
    stage = "teleop" if assistance == "none" else "shared"
    lo, hi = eff["protocol"]["change_at"]
    tid = f"S01_{task}_{condition_name(assistance)}_{names[g] if to < 0 else 'change'}"
    spec = _spec(eff["study"]["name"], drawn, task, 1, stage, assistance, start, goals, names, g, to,
                 (lo + hi) / 2, tid, ".mcap")
    spec = dataclasses.replace(spec, start_ns=_start_ns(eff))
    icfg = inference_config(eff)
    assistant = None if assistance == "none" else OnlineAssistant([spec], assistance, icfg, beta)
    trial = simulate_trials(drawn, [spec], user_config(eff), np.random.default_rng(ss[1]), assistant)[0]
    return trial, drawn
