"""A synthetic HARMONIC tree written from the documented format (docs/harmonic.md), for the tests.

Two participants: ``p101`` stores epoch-second timestamps (releases before 0.5.0), ``p102`` seconds from
``start_time`` (0.5.0). Runs: teleoperation ('0') and assisted ('1', '2'), one with a null morsel, one
``check`` run without ``stats/run_info.yaml`` (invalid: skipped). Every stream carries extra leading
columns (``world_index``, ``world_index_corrected``) and its columns in a shuffled order; ``myo_emg.csv``
is header-only; ``morsel.yaml`` lists its keys out of order with a ``morsel_perm`` entry. The ``p_goal_i``
columns are the ``javdani`` preset's own beliefs on the run as sa reads it (`write_harmonic_tree`
writes every stream, reads each run back, runs ``javdani`` and writes its beliefs at the rows' times),
so replaying ``javdani`` must reproduce ``logged`` exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

RATE = 10.0
DURATION = 3.0
FORK_OFFSET = np.array([0.0, 0.0, 0.12])  # fork tip in the tool frame (any fixed offset will do)
LEADING = ("world_index", "world_index_corrected")


@dataclass
class RunSpec:
    """What one synthetic run holds (the tests' expected values)."""

    participant: str
    kind: str
    number: str
    control_mode: str
    start_time: float
    relative: bool
    morsels: dict[int, np.ndarray | None]
    stated_goal: int
    goal_success: bool
    valid: bool = True
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    joints: np.ndarray = field(default_factory=lambda: np.zeros((0, 8)))
    fork_tip: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    twist: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    exec_twist: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    p_goal: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def rel(self) -> str:
        return f"{self.participant}/{self.kind}/{self.number}"

    @property
    def present(self) -> list[int]:
        return [i for i in sorted(self.morsels) if self.morsels[i] is not None]


def _transform(pos: tuple[float, float, float], yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0, pos[0]], [s, c, 0, pos[1]], [0, 0, 1, pos[2]], [0, 0, 0, 1.0]])


def _specs() -> list[RunSpec]:
    m = {0: _transform((0.30, -0.25, 0.05), 0.1), 1: _transform((0.42, -0.10, 0.06), 0.2),
         2: _transform((0.36, 0.05, 0.04), -0.3)}
    base = 1_530_000_000.0
    return [
        RunSpec("p101", "run", "001", "0", base + 100.0, False, dict(m), 2, True),
        RunSpec("p101", "run", "002", "1", base + 200.0, False, {0: m[0], 1: None, 2: m[2]}, 0, False),
        RunSpec("p101", "check", "001", "0", base + 300.0, False, dict(m), 1, True, valid=False),
        RunSpec("p102", "run", "001", "2", base + 400.0, True, dict(m), 1, True),
        RunSpec("p102", "calib", "001", "0", base + 500.0, True, dict(m), 0, True),
    ]


def _write_csv(path: Path, columns: dict[str, np.ndarray], order: list[str], n: int) -> None:
    data = {"world_index": np.arange(n) * 3, "world_index_corrected": np.arange(n) * 3 + 1}
    data.update({k: columns[k] for k in order})
    pd.DataFrame(data, columns=[*LEADING, *order]).to_csv(path, index=False)


def _fk(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    from sa_cli.sim.arm import Arm

    with Arm("mico", gravity=False) as arm:
        return arm.fk_many(joints)


def _yaml_morsels(spec: RunSpec) -> str:
    def mat(a: np.ndarray | None) -> str:
        if a is None:
            return "null"
        return "[" + ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in a) + "]"

    lines = [f"stated_goal: {spec.stated_goal}"]
    for i in (2, 0, 1):  # out of order on purpose (a reader must map p_goal_i to morsel{i} by index)
        if i == 0:
            lines.append("morsel_perm: [2, 0, 1]")
        lines.append(f"morsel{i}: {mat(spec.morsels[i])}")
    lines += [f"goal_success: {str(spec.goal_success).lower()}", "any_success: true"]
    return "\n".join(lines) + "\n"


def _write_run(root: Path, spec: RunSpec, rng: np.random.Generator) -> None:
    from scipy.spatial.transform import Rotation

    run = root / spec.participant / spec.kind / spec.number
    text = run / "text_data"
    text.mkdir(parents=True)
    (run / "stats").mkdir()
    (run / "videos").mkdir()
    (run / "videos" / "world.mp4").write_bytes(b"\0" * 64)  # not read, not hashed
    n = int(round(DURATION * RATE)) + 1
    t = np.arange(n) / RATE
    spec.t = t
    stamp = t if spec.relative else spec.start_time + t
    if spec.valid:
        (run / "stats" / "run_info.yaml").write_text(
            f"- [participant, {spec.participant}]\n- [start_time, {spec.start_time!r}]\n"
            f"- [end_time, {spec.start_time + DURATION!r}]\n- [run_type, {spec.kind}]\n")
    (text / "morsel.yaml").write_text(_yaml_morsels(spec))
    (text / "control_mode.txt").write_text(spec.control_mode + "\n")

    home = np.array([4.80, 2.92, 1.00, 4.20, 1.45, 1.32])
    phase = rng.uniform(0, 2 * np.pi, 6)
    arm = home + 0.15 * np.sin(2 * np.pi * t[:, None] / DURATION + phase) * np.array([1, 0.5, 0.5, 1, 1, 1])
    fingers = np.stack([np.full(n, 0.2), np.full(n, 0.25)], axis=1)
    spec.joints = np.concatenate([arm, fingers], axis=1)
    ee, q = _fk(arm)
    spec.fork_tip = ee + Rotation.from_quat(q).apply(FORK_OFFSET)
    goal = spec.morsels[spec.stated_goal]
    toward = (goal[:3, 3] if goal is not None else np.zeros(3)) - spec.fork_tip
    lin = 0.1 * toward / np.linalg.norm(toward, axis=1, keepdims=True) + rng.normal(0, 0.01, (n, 3))
    ang = rng.normal(0, 0.05, (n, 3))
    spec.twist = np.concatenate([lin, ang], axis=1)
    spec.twist[5:8] = 0.0  # no input for a moment
    spec.exec_twist = 0.5 * spec.twist + 0.01

    cols: dict[str, np.ndarray] = {"timestamp": stamp}
    for j in range(8):
        name = f"mico_joint_{j + 1}" if j < 6 else f"mico_joint_finger_{j - 5}"
        cols[f"{name}_pos"] = spec.joints[:, j]
        cols[f"{name}_vel"] = np.gradient(spec.joints[:, j], t)
        cols[f"{name}_eff"] = np.full(n, 0.5)
    order = ["timestamp", *(f"{nm}_{f}" for f in ("pos", "vel", "eff") for nm in
                            [*(f"mico_joint_{i}" for i in range(1, 7)), "mico_joint_finger_1", "mico_joint_finger_2"])]
    _write_csv(text / "joint_positions.csv", cols, order, n)

    links = ["mico_link_base", *(f"mico_link_{i}" for i in range(1, 6)), "mico_link_hand", "mico_end_effector",
             "mico_fork_tip"]
    cols = {"timestamp": stamp}
    for k, link in enumerate(links):
        xyz = spec.fork_tip if link == "mico_fork_tip" else ee if link == "mico_end_effector" else \
            np.tile([0.0, 0.0, 0.05 * k], (n, 1))
        for a, axis in enumerate("xyz"):
            cols[f"{link}_{axis}"] = xyz[:, a]
    _write_csv(text / "robot_position.csv", cols, ["timestamp", *(f"{lk}_{a}" for lk in links for a in "xyz")], n)

    suffixes = ("x", "y", "z", "r", "p", "yaw")
    cols = {"timestamp": stamp, **{f"twist_{s}": spec.twist[:, i] for i, s in enumerate(suffixes)}}
    _write_csv(text / "input_info.csv", cols, ["twist_yaw", "timestamp", *(f"twist_{s}" for s in suffixes[:5])], n)
    spec.p_goal = np.zeros((n, 3))
    _write_assistance(text, spec, stamp)

    axes = rng.uniform(-1, 1, (n, 3))
    cols = {"timestamp": stamp, "axes_x": axes[:, 0], "axes_y": axes[:, 1], "axes_z": axes[:, 2],
            "buttons_0": (t > 1.0).astype(int), "buttons_1": np.zeros(n, int)}
    _write_csv(text / "ada_joy.csv", cols, ["timestamp", "axes_x", "axes_y", "axes_z", "buttons_0", "buttons_1"], n)
    (text / "myo_emg.csv").write_text("timestamp," + ",".join(f"emg{i}" for i in range(8)) + ",moving\n")
    g = {"timestamp": stamp[::5], "confidence": np.full(len(stamp[::5]), 0.9),
         "norm_pos_x": np.linspace(0.4, 0.6, len(stamp[::5])), "norm_pos_y": np.full(len(stamp[::5]), 0.5)}
    _write_csv(text / "gaze_positions.csv", g, ["timestamp", "confidence", "norm_pos_x", "norm_pos_y"],
               len(g["timestamp"]))


def _write_assistance(text: Path, spec: RunSpec, stamp: np.ndarray) -> None:
    n = stamp.shape[0]
    suffixes = ("x", "y", "z", "r", "p", "yaw")
    cols = {"timestamp": stamp, **{f"exec_twist_{s}": spec.exec_twist[:, i] for i, s in enumerate(suffixes)}}
    for i in range(3):
        cols[f"p_goal_{i}"] = spec.p_goal[:, i]
    order = ["timestamp", *(f"exec_twist_{s}" for s in suffixes), "p_goal_2", "p_goal_0", "p_goal_1"]
    _write_csv(text / "assistance_info.csv", cols, order, n)


def write_harmonic_tree(root: Path, seed: int = 0) -> list[RunSpec]:
    """Write the tree under `root/harmonic_0.5.0` and return the run specs (with the values written).

    The p_goal columns are the ``javdani`` beliefs (default `InferenceConfig`, 10 Hz) of each valid run
    as `sa` reads it; the null morsel's column is 0.
    """
    from sa_cli.algorithms.inference import InferenceConfig, TrialBatch, run_method
    from sa_cli.replay import load_trials

    rng = np.random.default_rng(seed)
    top = root / "harmonic_0.5.0"
    specs = _specs()
    for spec in specs:
        _write_run(top, spec, rng)
    for spec in specs:
        if not spec.valid:
            continue
        run = top / spec.rel
        trial = load_trials(run, topic_map="harmonic", rate=RATE, use_cache=False)[0]
        res = run_method("javdani", TrialBatch.from_trials([trial]), InferenceConfig())
        p = np.zeros((trial.n_steps, 3))
        p[:, spec.present] = res.probs_or_scores[0, : trial.n_steps, : len(spec.present)]
        spec.p_goal = p
        stamp = spec.t if spec.relative else spec.start_time + spec.t
        _write_assistance(run / "text_data", spec, stamp)
    return specs
