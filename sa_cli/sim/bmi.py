"""Simulated body-machine-interface participants and the reach–grasp–carry–pour study (ch. 7).

A participant has an individual residual-movement subspace: a random orthonormal 8×2 basis W mapping
two latent movements (z₁: the "speed" movement, z₂: the "switch" movement) onto the eight IMU angles
h = h₀ + W·z + noise. Calibration is 20 s of free exploration of both movements. During a task the
participant holds z₁ at a preferred speed and, when the carried cup comes over the target bowl, makes a
brief z₂ movement (after a reaction delay, with a per-trial timing error) to trigger S and pour.

The arm is the PyBullet MICO (`sa_cli.sim.arm`); segments are planned in Cartesian space, converted to
joint waypoints by IK, and executed with the BMI law of `sa_cli.algorithms.bmi` in joint space. Each
trial becomes a `Trial` with `/sa/bmi/body`, `/sa/ee_pose`, `/sa/joint_states` and `/sa/event`
(segment switches) — what a real BMI session records.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy import linalg, signal

from sa_cli.algorithms import bmi
from sa_cli.errors import ConfigError
from sa_cli.replay.trial import Trial, TrialEvent, TrialInfo
from sa_cli.sim.arm import Arm

BOWL_NAMES = ("bowl_left", "bowl_centre", "bowl_right")


@dataclass(frozen=True)
class BmiTaskLayout:
    """Where things are (MICO base frame, metres). The carry sweeps along +y over the three bowls.

    Attributes:
        cup: the cup's grasp position.
        bowls_y: y of the three bowl centres (x = carry_x).
        carry_x / carry_z: the carry line.
        carry_start_y / carry_end_y: the sweep starts before the first bowl and runs past the last one.
        approach_height: height above the cup before descending to grasp.
        pour_rotation_rad: wrist rotation of the pour segment (last joint).
    """

    cup: tuple[float, float, float] = (0.30, -0.38, 0.12)
    bowls_y: tuple[float, float, float] = (-0.22, -0.07, 0.08)
    carry_x: float = 0.40
    carry_z: float = 0.25
    carry_start_y: float = -0.36
    carry_end_y: float = 0.20
    approach_height: float = 0.10
    pour_rotation_rad: float = 1.6

    def bowl_positions(self) -> np.ndarray:
        """(3, 3) bowl centres at carry height."""
        return np.array([[self.carry_x, y, self.carry_z] for y in self.bowls_y])


@dataclass(frozen=True)
class BmiParticipant:
    """A simulated BMI user's true traits (the ground truth written to subjects.csv)."""

    subject: str
    group: str
    body_noise: float  # rad, IMU noise
    speed_preference: float  # U the participant holds during motion
    speed_wobble: float  # sd of U fluctuations
    reaction_s: float  # mean delay from the cue to the switch movement
    timing_sd_s: float  # per-trial sd of the switch timing
    # "pilot": how far ahead (s) of the cup's arrival over the bowl the participant reacts (its learned
    # lead); "late": subtracted from the reaction delay counted from the cup's arrival (not below 0)
    anticipation_s: float
    seed: int

    def basis(self) -> np.ndarray:
        """W: the participant's 8×2 residual-movement subspace (orthonormal columns)."""
        rng = np.random.default_rng([self.seed, 1])
        return linalg.orth(rng.normal(size=(8, 2)))

    def rest(self) -> np.ndarray:
        """h₀: the resting IMU angles."""
        return np.random.default_rng([self.seed, 2]).normal(0.0, 0.2, size=8)


@dataclass(frozen=True)
class BmiStudyDesign:
    """The simulated ch.-7 study: participants, trials per bowl, rates."""

    n_participants: int = 6
    trials_per_bowl: int = 8
    rate_hz: float = 50.0
    calibration_s: float = 20.0
    max_trial_s: float = 60.0
    end_user_share: float = 0.5
    switch_timing: str = "pilot"  # "pilot" (calibrated to the pilot study's 100 % success) or "late"

    def validate(self) -> None:
        """Raises: ConfigError for an unknown `switch_timing`."""
        if self.switch_timing not in SWITCH_TIMINGS:
            raise ConfigError(f"switch timing must be one of {', '.join(SWITCH_TIMINGS)}, not {self.switch_timing!r}")


SWITCH_TIMINGS = ("pilot", "late")
"""How simulated participants time the switch (docs/bmi.md, "Switch timing"):

* ``pilot`` (default): practised participants who anticipate the cup's arrival over the target bowl by
  their own latency (reaction plus the rise of the switch movement to the 2σ threshold), with a small
  per-participant bias and a per-trial timing sd of 0.04–0.10 s (end users ×1.5) — calibrated so that
  the simulated study, like the pilot study, succeeds on (close to) every trial;
* ``late``: participants who react only once the cup is over the bowl, with a per-trial sd of
  0.25–0.5 s (end users ×1.5); a share of their pours overshoot (the model before calibration).
"""

PULSE_S = 0.4
"""Duration of the switch movement (a half sine of z₂)."""
PULSE_PEAK_SIGMAS = 3.5
"""Peak of the switch movement in calibration σ of component 2."""
PULSE_RISE_S = PULSE_S * float(np.arcsin(2.0 / PULSE_PEAK_SIGMAS)) / np.pi
"""Time from the start of the switch movement until it crosses the 2σ threshold (0.077 s)."""


def draw_participants(design: BmiStudyDesign, seed: int) -> list[BmiParticipant]:
    """Draw participants' traits (end users: noisier body signals, slower and more variable reactions).

    The random draws are the same for both switch timings (the same seed gives the same participants);
    ``pilot`` maps the timing draws onto the calibrated ranges (see `SWITCH_TIMINGS`).
    """
    design.validate()
    root = np.random.SeedSequence(seed)
    out = []
    n_end = int(round(design.n_participants * design.end_user_share))
    for i, child in enumerate(root.spawn(design.n_participants)):
        rng = np.random.default_rng(child)
        end_user = i >= design.n_participants - n_end
        body_noise = float(rng.uniform(0.02, 0.04) * (1.5 if end_user else 1.0))
        speed_preference = float(rng.uniform(0.55, 0.85))
        speed_wobble = float(rng.uniform(0.03, 0.08) * (1.5 if end_user else 1.0))
        reaction = float(rng.uniform(0.25, 0.45) * (1.3 if end_user else 1.0))
        unit_sd = (float(rng.uniform(0.25, 0.5)) - 0.25) / 0.25  # one U(0, 1) draw each, as before
        unit_ant = (float(rng.uniform(0.2, 0.4)) - 0.2) / 0.2
        slower = 1.5 if end_user else 1.0
        if design.switch_timing == "pilot":
            timing_sd = (0.04 + 0.06 * unit_sd) * slower
            anticipation = reaction + PULSE_RISE_S + 0.05 * (2 * unit_ant - 1)  # learned lead, bias ±0.05 s
        else:
            timing_sd = (0.25 + 0.25 * unit_sd) * slower
            anticipation = 0.2 + 0.2 * unit_ant
        out.append(BmiParticipant(
            subject=f"B{i + 1:02d}",
            group="end_user" if end_user else "uninjured",
            body_noise=body_noise,
            speed_preference=speed_preference,
            speed_wobble=speed_wobble,
            reaction_s=reaction,
            timing_sd_s=timing_sd,
            anticipation_s=anticipation,
            seed=int(child.generate_state(1)[0]),
        ))
    return out


def _smooth_noise(rng: np.random.Generator, n: int, rate_hz: float, cutoff_hz: float, dims: int) -> np.ndarray:
    b, a = signal.butter(2, cutoff_hz / (rate_hz / 2))
    raw = rng.normal(size=(n + 200, dims))
    out = signal.lfilter(b, a, raw, axis=0)[200:]
    return out / out.std(axis=0)


def calibration_body(participant: BmiParticipant, design: BmiStudyDesign) -> np.ndarray:
    """20 s of free upper-body exploration of both residual movements: (N, 8) IMU angles."""
    rng = np.random.default_rng([participant.seed, 3])
    n = int(design.calibration_s * design.rate_hz)
    latent = _smooth_noise(rng, n, design.rate_hz, 0.8, 2) * np.array([0.5, 0.3])
    noise = participant.body_noise * rng.normal(size=(n, 8))
    return participant.rest() + latent @ participant.basis().T + noise


def _latent_for(cal: bmi.BmiCalibration, unmix: np.ndarray, u: float, z2: float) -> np.ndarray:
    """The latent movement (z₁, z₂) that produces speed `u` and switch component `z2` under `cal`.

    `unmix` = (A·W)⁻¹: the participant knows (has learned) how its movements map onto the controls.
    """
    target = np.array([cal.speed_low + u * (cal.speed_high - cal.speed_low), z2])
    return unmix @ target


def plan_segments(arm: object, layout: BmiTaskLayout) -> tuple[np.ndarray, list[np.ndarray]]:
    """Joint waypoints of the four segments (IK of the Cartesian plan, seeded along the path).

    The plan does not depend on the target bowl: the carry sweeps over all three, and where the cup is
    poured depends only on when the participant switches.
    """
    assert isinstance(arm, Arm)
    q0 = np.array(arm.spec.home)
    _, orientation = arm.fk(q0)
    cup = np.array(layout.cup)
    above = cup + [0.0, 0.0, layout.approach_height]
    lift = np.array([layout.carry_x, layout.carry_start_y, layout.carry_z])
    sweep_y = np.arange(layout.carry_start_y + 0.02, layout.carry_end_y + 1e-9, 0.02)
    cartesian = {
        "reach": [above, cup],
        "grasp": [cup],
        "carry": [cup + [0, 0, 0.08], lift] + [np.array([layout.carry_x, y, layout.carry_z]) for y in sweep_y],
    }
    seed = q0
    joint_segments: list[np.ndarray] = []
    for name in ("reach", "grasp", "carry"):
        rows = []
        for point in cartesian[name]:
            result = arm.ik(point, orientation, seed=seed)
            seed = result.q
            rows.append(result.q)
        joint_segments.append(np.array(rows))
    pour = np.zeros((1, arm.dof))
    pour[0, -1] = layout.pour_rotation_rad
    joint_segments.append(pour)
    return q0, joint_segments


def simulate_trial(
    participant: BmiParticipant,
    cal: bmi.BmiCalibration,
    target_bowl: int,
    trial_index: int,
    design: BmiStudyDesign,
    layout: BmiTaskLayout,
    cfg: bmi.BmiConfig,
    arm: object,
    plan: tuple[np.ndarray, list[np.ndarray]],
    study: str = "bmi-sim",
) -> tuple[Trial, dict[str, object]]:
    """Simulate one reach–grasp–carry–pour trial in closed loop.

    Returns:
        The trial (50 Hz) and its ground truth: the intended switch time, where the arm was when S
        fired, and whether that was over the target bowl (`switched_over_target`) or past it (`late`).
    """
    assert isinstance(arm, Arm)
    rng = np.random.default_rng([participant.seed, 100 + trial_index])
    q0, segments = plan
    rate = design.rate_hz
    n_max = int(design.max_trial_s * rate)
    basis, rest = participant.basis(), participant.rest()
    unmix = np.linalg.inv(cal.components @ basis)
    bowl_y = layout.bowls_y[target_bowl]
    timing_error = float(rng.normal(0.0, participant.timing_sd_s))
    pilot = design.switch_timing == "pilot"
    if pilot:  # react `anticipation_s` ahead of the predicted arrival, after the reaction delay
        lead, delay = participant.anticipation_s, participant.reaction_s + timing_error
    else:  # react to the arrival itself
        lead, delay = 0.0, participant.reaction_s - participant.anticipation_s + timing_error
    speed_window = max(1, int(round(0.2 * rate)))  # the cup's speed as the participant sees it (0.2 s)
    pulse_steps = int(PULSE_S * rate)
    wobble = _smooth_noise(rng, n_max, rate, 0.5, 1)[:, 0] * participant.speed_wobble
    body = np.empty((n_max, 8))
    q_traj = np.empty((n_max, arm.dof))
    x_traj = np.empty((n_max, 3))
    quat_traj = np.empty((n_max, 4))
    seg_of = np.empty(n_max, dtype=np.int64)
    run = bmi.PiecewiseExecution(q0, segments, rate, cfg)
    events = [TrialEvent(0.0, "start", BOWL_NAMES[target_bowl]), TrialEvent(0.0, "segment:reach")]
    trigger_at: int | None = None
    pulse_start: int | None = None
    last_switch = -(10**9)
    refractory = int(round(cfg.refractory_s * rate))
    switch_pos: np.ndarray | None = None
    above = False
    n = n_max
    for k in range(n_max):
        x, quat = arm.fk(run.q)
        q_traj[k], x_traj[k], quat_traj[k], seg_of[k] = run.q, x, quat, run.segment
        # The participant holds the speed movement and, once the cup reaches the target bowl (less the
        # anticipation, plus the reaction delay and this trial's timing error), makes the switch movement.
        v_y = (x[1] - x_traj[k - speed_window, 1]) * rate / speed_window if pilot and k >= speed_window else 0.0
        if run.segment == 2 and trigger_at is None and run.waypoint >= 2 and x[1] + max(v_y, 0.0) * lead >= bowl_y:
            trigger_at = k + max(0, int(round(delay * rate)))
        if trigger_at is not None and pulse_start is None and k >= trigger_at:
            pulse_start = k
        z2 = 0.0
        if pulse_start is not None and pulse_start <= k < pulse_start + pulse_steps:
            z2 = PULSE_PEAK_SIGMAS * cal.switch_sigma * np.sin(np.pi * (k - pulse_start) / pulse_steps)
        u_intent = float(np.clip(participant.speed_preference + wobble[k], 0.05, 1.0))
        h = rest + basis @ _latent_for(cal, unmix, u_intent, z2) + participant.body_noise * rng.normal(size=8)
        body[k] = h
        # The interface: U and S from the body signal through the calibration.
        c = bmi.control_signals(h[None, :], cal)[0]
        above_now = bool(c[1] > cal.switch_threshold)
        fired = above_now and not above and k - last_switch >= refractory
        above = above_now
        if fired:
            last_switch = k
        if fired and run.segment == 2:
            switch_pos = x.copy()
        entered = run.step(float(bmi.speed(c[0], cal)), fired)
        if entered == "end":
            events.append(TrialEvent((k + 1) / rate, "end", BOWL_NAMES[target_bowl]))
            n = k + 1
            break
        if entered is not None:
            events.append(TrialEvent((k + 1) / rate, f"segment:{entered}"))
            if entered == "carry":
                events.append(TrialEvent((k + 1) / rate, "grasp_closed"))
    if events[-1].kind != "end":
        events.append(TrialEvent((n - 1) / rate, "end", BOWL_NAMES[target_bowl]))
    bowls = layout.bowl_positions()
    goals = np.column_stack([bowls, np.tile([0.0, 0.0, 0.0, 1.0], (3, 1))])
    info = TrialInfo(
        study=study, subject=participant.subject, group=participant.group, interface="bmi", task="pour",
        trial=trial_index, stage="shared", assistance="bmi_piecewise", change_of_intent=False,
        goal_names=BOWL_NAMES, initial_goal=BOWL_NAMES[target_bowl],
    )
    trial = Trial.create(
        info=info, trial_id=f"{participant.subject}_pour_{trial_index:02d}", source="",
        start_ns=1_700_000_000_000_000_000 + trial_index * 100_000_000_000,
        t=np.arange(n) / rate, x=x_traj[:n], q=quat_traj[:n], u_h=np.zeros((n, 6)), gripper=np.zeros(n),
        mode=seg_of[:n], goals=goals, goal_names=BOWL_NAMES, true_goal=np.full(n, target_bowl),
        joints=q_traj[:n], joint_names=arm.joint_names, body=body[:n],
        mode_names=bmi.SEGMENTS, events=tuple(events),
    )
    over, distance, _ = bmi.pour_outcome(switch_pos, layout.bowl_positions(), target_bowl, cfg)
    offset = float(switch_pos[1] - bowl_y) if switch_pos is not None else float("nan")
    late = switch_pos is None or (not over and offset > 0)
    truth: dict[str, object] = {
        "trial_id": trial.trial_id, "subject": participant.subject, "target_bowl": BOWL_NAMES[target_bowl],
        "timing_error_s": timing_error, "switch_offset_m": offset, "distance_to_target_m": distance,
        "switched_over_target": over, "late": late,
    }
    return trial, truth


def simulate_participant(
    participant: BmiParticipant, design: BmiStudyDesign, layout: BmiTaskLayout, cfg: bmi.BmiConfig,
) -> tuple[Trial, list[Trial], list[dict[str, object]]]:
    """The calibration session and the randomized trials (each bowl `trials_per_bowl` times) of one user."""
    calib_body = calibration_body(participant, design)
    cal = bmi.calibrate(calib_body, design.rate_hz, cfg)
    n = calib_body.shape[0]
    calib_trial = Trial.create(
        info=TrialInfo(study="bmi-sim", subject=participant.subject, group=participant.group, interface="bmi",
                       task="calibration", trial=0, stage="training", assistance="none"),
        trial_id=f"{participant.subject}_calibration", source="", start_ns=1_600_000_000_000_000_000,
        t=np.arange(n) / design.rate_hz, x=np.zeros((n, 3)), q=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
        u_h=np.zeros((n, 6)), gripper=np.zeros(n), mode=np.zeros(n), goals=np.zeros((0, 7)), goal_names=(),
        true_goal=np.full(n, -1), body=calib_body,
        events=(TrialEvent(0.0, "start"), TrialEvent((n - 1) / design.rate_hz, "end")),
    )
    order = np.repeat(np.arange(3), design.trials_per_bowl)
    np.random.default_rng([participant.seed, 4]).shuffle(order)
    trials, truths = [], []
    with Arm("mico", gravity=False) as arm:
        plan = plan_segments(arm, layout)
        for index, bowl in enumerate(order, start=1):
            trial, truth = simulate_trial(participant, cal, int(bowl), index, design, layout, cfg, arm, plan)
            trials.append(trial)
            truths.append(truth)
    return calib_trial, trials, truths


def participant_rows(participants: list[BmiParticipant]) -> list[dict[str, object]]:
    """subjects.csv rows: every participant's true traits."""
    return [asdict(p) for p in participants]


def recording_name(trial: Trial) -> str:
    """File name of a trial's recording."""
    return f"{trial.trial_id}.mcap"


def default_out_paths(out: Path) -> dict[str, Path]:
    """The files `sa simulate bmi OUT` writes."""
    return {"logs": out / "logs", "subjects": out / "subjects.csv", "truth": out / "trials_truth.csv"}
