"""The steps of the simulated user (sa_cli.sim.users), each on numbers worked out by hand from its formula."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sa_cli.algorithms.interfaces import SNP_LABELS
from sa_cli.errors import SimulationError
from sa_cli.replay.trial import TrialInfo
from sa_cli.sim.kinematics import quat_from_rpy
from sa_cli.sim.users import (
    GoalStatus,
    Heading,
    ModeChoice,
    NoiseModel,
    Presses,
    RowTraits,
    StepDraws,
    SubjectTraits,
    TrialSpec,
    UserConfig,
    UserState,
    advance_noise,
    choose_mode,
    goal_status,
    initial_state,
    intended_direction,
    interface_model,
    joystick_command,
    press_switches,
    resistance,
    simulate_batch,
    simulate_trials,
    snp_command,
)

CFG = UserConfig()  # pos_tol 0.02 m, rot_tol 8°, rot_scale 0.15 m/rad, done_fraction 0.8, 10 Hz
W = np.array([1.0, 1.0, 1.0, 0.15, 0.15, 0.15])


def state(b: int = 1, **kw: object) -> UserState:
    traits = SubjectTraits("S01", "uninjured", "joystick3", noise_deg=20.0)
    s = initial_state(np.zeros(b, dtype=np.int64), RowTraits.of([traits], [b]), [(np.random.default_rng(0), b)])
    return dataclasses.replace(s, **kw)


def row_traits(interface: str = "joystick3", **kw: float) -> RowTraits:
    return RowTraits.of([SubjectTraits("S01", "uninjured", interface, noise_deg=20.0, **kw)], [1])


def test_interface_model_tolerances_and_speeds() -> None:
    joy = interface_model("joystick3", CFG)
    # translation: 0.8 · √(3 · (0.02/√3)²) = 0.016 m; wrist: 0.8 · 0.15 · 8° in rad = 0.016755; finger: none
    assert joy.tol_mode == pytest.approx([0.016, 0.12 * math.radians(8.0), 0.0])
    assert joy.has_twist.tolist() == [True, True, False]
    assert joy.v_mode_w == pytest.approx([0.20, 0.6 * 0.15, 0.20])
    assert joy.axis_dofs[1].tolist() == [3, 4, 5] and not joy.axis_used[2].any()
    assert (joy.n_axes, joy.n_buttons, joy.n_modes) == (3, 3, 3)
    snp = interface_model("snp", CFG)
    assert snp.mode_dof.tolist() == [0, 1, 2, 3, 4, 5, -1]
    assert snp.tol_mode[0] == pytest.approx(0.8 * 0.02 / math.sqrt(3))  # 0.0092376 m: one DoF's share
    assert snp.v_dof.tolist() == [0.07] * 3 + [0.3] * 3 and (snp.n_axes, snp.n_buttons) == (1, 1)


def test_advance_noise_is_an_ar1_step() -> None:
    traits = SubjectTraits("S01", "uninjured", "joystick3", noise_deg=20.0, noise_tau_s=0.25)
    nm = NoiseModel.of([traits], [1], CFG)
    ones = np.ones((1, 6))
    s = state(noise=ones, tremor=ones, pressure=np.ones(1), lapse=np.ones(1))
    new = advance_noise(s, StepDraws(ones, ones, np.ones(1), np.zeros(1), np.zeros(1), np.ones(1)), nm)
    rho = math.exp(-0.1 / 0.25)  # 0.670320
    assert new.noise[0, 0] == pytest.approx(rho + math.sqrt(1 - rho**2))  # 1.412391
    assert new.tremor[0, 0] == pytest.approx(0.5 + math.sqrt(0.75))  # 1.366025
    assert new.pressure[0] == pytest.approx(0.7 + math.sqrt(0.51))  # 1.414143
    assert new.lapse[0] == pytest.approx(math.exp(-0.1) + math.sqrt(1 - math.exp(-0.2)))  # 1.330593
    assert s.noise[0, 0] == 1.0  # pure: the input state is unchanged


def test_goal_status_uses_the_unweighted_tolerances() -> None:
    err = np.zeros((4, 6))
    err[0, 0] = 0.019  # inside 0.02 m
    err[1, 0] = 0.021  # outside
    err[2, 5] = math.radians(9.0)  # 9° > 8°
    err[3, 0] = 0.01  # inside, but reached before
    st = goal_status(err * W, W, CFG, np.ones(4, dtype=bool), np.array([False, False, False, True]))
    assert st.reached.tolist() == [True, False, False, True]
    assert st.finishing.tolist() == [True, False, False, False]
    assert st.live.tolist() == [False, True, True, False]


def test_resistance_to_a_pull_against_the_intent() -> None:
    err_w = np.array([[0.1, 0, 0, 0, 0, 0], [0.1, 0, 0, 0, 0, 0]])
    pull = np.array([[-0.05, 0, 0, 0, 0, 0], [0, 0.05, 0, 0, 0, 0]])  # against the goal; sideways
    s, head = resistance(state(2, pull=pull), err_w, np.ones(2, dtype=bool), 3.0, W, CFG)
    assert head.resisting.tolist() == [True, False]  # 0.05 m/s against > 0.01; sideways is 0 against
    assert s.resist_until.tolist() == [4.0, -np.inf]  # t + resist_hold_s (1 s)
    assert head.d_resist[0].tolist() == [2.0, 0, 0, 0, 0, 0]  # d̂ − 1 · (pull direction −x)
    assert head.d_resist[1].tolist() == [1.0, 0, 0, 0, 0, 0]


def test_choose_mode_finishes_the_active_mode_then_takes_the_largest_share() -> None:
    joy = interface_model("joystick3", CFG)
    err_w = np.array([[0.1, 0, 0, 0.03, 0, 0],    # translation has most left: keep moving
                      [0.01, 0, 0, 0.05, 0, 0],   # translation done (0.01 < 0.016): switch to the wrist
                      [0.02, 0, 0, 0.06, 0, 0]])  # a (re)start: 0.02 < 0.5 · 0.06 → plan the wrist first
    fresh = np.array([True, False, True])
    head = Heading(np.zeros((3, 6)), np.zeros(3, dtype=bool), np.zeros((3, 6)))
    s, choice = choose_mode(state(3, fresh=fresh, busy_until=np.zeros(3)), err_w, head, np.ones(3, dtype=bool),
                            0.5, joy, CFG)
    assert np.allclose(choice.share[:, :2], [[0.1, 0.03], [0.01, 0.05], [0.02, 0.06]])
    assert np.isneginf(choice.share[:, 2]).all()  # the finger mode does not move the arm
    assert s.target.tolist() == [-1, 1, 1] and s.press_t0.tolist() == [0.0, 0.5, 0.5]
    # moving: the active mode has error left (rows 1 and 3; row 3 also starts its switch press)
    assert choice.moving.tolist() == [True, False, True]
    assert not s.fresh.any()  # every row decided


def test_press_switches_takes_the_shortest_way_round() -> None:
    joy = interface_model("joystick3", CFG)  # 3 modes: from 0 to 2 is one press backwards
    choice = ModeChoice(np.full((1, 3), 0.05), np.full(1, 0.05), np.zeros(1, dtype=bool))
    live = np.ones(1, dtype=bool)
    s = state(target=np.array([2]), press_t0=np.zeros(1))
    _, p1 = press_switches(s, choice, live, 0.1, joy, CFG, np.array([0.8]))
    assert p1.pressing.tolist() == [True] and p1.forward.tolist() == [False]  # held for 0.2 s
    _, p2 = press_switches(s, choice, live, 0.3, joy, CFG, np.array([0.8]))
    assert p2.pressing.tolist() == [False]
    arrived, p3 = press_switches(dataclasses.replace(s, mode=np.array([2])), choice, live, 0.8, joy, CFG,
                                 np.array([0.8]))
    assert arrived.target.tolist() == [-1] and arrived.busy_until.tolist() == [0.8]
    assert arrived.last_arrival.tolist() == [0.8] and p3.moving.tolist() == [True]  # 0.05 left ≥ tolerance


def test_intended_direction_rotates_by_the_noise_angle() -> None:
    d_hat = np.array([[1.0, 0, 0, 0, 0, 0]])
    noise = np.array([[0.0, math.sqrt(5.0), 0, 0, 0, 0]])  # ‖n⊥‖ = √5: φ = σ exactly
    nm = NoiseModel(np.ones(1), np.zeros(1), np.array([math.radians(30.0)]), 1.0, 0.0)
    d = intended_direction(d_hat, noise, np.zeros(1), nm)
    assert d[0] == pytest.approx([math.cos(math.pi / 6), 0.5, 0, 0, 0, 0])
    big = NoiseModel(np.ones(1), np.zeros(1), np.array([10.0]), 1.0, 0.0)  # φ capped at π
    assert intended_direction(d_hat, noise, np.zeros(1), big)[0] == pytest.approx([-1.0, 0, 0, 0, 0, 0])


def _status(b: int = 1) -> GoalStatus:
    return GoalStatus(np.zeros(b, dtype=bool), np.zeros(b, dtype=bool), np.ones(b, dtype=bool))


def test_joystick_deflection_slows_near_the_goal() -> None:
    joy = interface_model("joystick3", CFG)
    c = np.array([[1.0, 0, 0, 0, 0, 0]] * 2)
    r_cur = np.array([0.05, 0.01])  # error left in the translation mode (m)
    choice = ModeChoice(np.zeros((2, 3)), r_cur, np.ones(2, dtype=bool))
    presses = Presses(np.zeros(2, dtype=bool), np.ones(2, dtype=bool), np.ones(2, dtype=bool))
    head = Heading(c, np.zeros(2, dtype=bool), c)
    traits = RowTraits.of([SubjectTraits("S01", "uninjured", "joystick3", 20.0, deadband=0.05, approach_s=1.0,
                                         speed=0.8)], [2])
    cmd = joystick_command(c, state(2), choice, presses, head, _status(2), traits, joy, CFG)
    # 0.05 / (1.0 s · 0.2 m/s) = 0.25 of full deflection; 0.01 → 0.05, raised to min_deflection 0.1125
    assert cmd.axes[:, 0] == pytest.approx([0.25, 0.1125])
    assert cmd.u_h[:, 0] == pytest.approx([0.05, 0.0225])  # × 0.2 m/s
    assert cmd.new_mode.tolist() == [0, 0] and (cmd.intended == -1).all()


def test_snp_soft_puff_moves_and_hard_sip_switches_on_its_edge() -> None:
    snp = interface_model("snp", CFG)
    c = np.array([[0.7, 0, 0, 0, 0, 0]] * 3)
    moving = np.array([True, False, False])
    pressing = np.array([False, True, True])
    presses = Presses(pressing, np.ones(3, dtype=bool), moving)
    draws = StepDraws(np.zeros((3, 6)), np.zeros((3, 6)), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    traits = RowTraits.of([SubjectTraits("S01", "uninjured", "snp", 20.0, snp_soft=0.5, snp_hard=0.8)], [3])
    s = state(3, pressure=np.zeros(3), held=np.array([False, False, True]))
    cmd = snp_command(c, s, presses, _status(3), draws, traits, snp)
    # soft: ε + (soft − ε) · 0.5 = 0.01 + 0.29 · 0.5 = 0.155, a puff (negative); hard: 0.5 + 0.5 · 0.8 = 0.9
    assert cmd.axes[:, 0] == pytest.approx([-0.155, 0.9, 0.9])
    assert cmd.intended.tolist() == [SNP_LABELS.index(n) for n in ("soft_puff", "hard_sip", "hard_sip")]
    assert cmd.u_h[:, 0] == pytest.approx([0.07, 0.0, 0.0])  # a soft puff moves + at 0.07 m/s
    assert cmd.new_mode.tolist() == [0, 1, 0]  # the held sip (row 3) does not switch again


def _specs(interface: str, names: tuple[str, ...] = ("a", "b")) -> list[TrialSpec]:
    start = np.concatenate([[0.0, -0.3, 0.38], quat_from_rpy(np.radians([90.0, 0, 0]))])
    goals = np.stack([np.concatenate([[0.2, -0.5, 0.15], quat_from_rpy(np.radians([90.0, 0, 30]))]),
                      np.concatenate([[-0.2, -0.5, 0.12], quat_from_rpy(np.radians([90.0, 0, -30]))])])
    return [TrialSpec(TrialInfo(interface=interface, goal_names=names), f"t{g}", start, goals, names, g,
                      change_to=1 - g if g == 0 else -1, change_at=0.4) for g in range(2)]


def test_a_batch_of_subjects_gives_each_the_trials_it_gets_alone() -> None:
    a = SubjectTraits("S01", "uninjured", "joystick3", noise_deg=15.0)
    b = SubjectTraits("S02", "end_user", "joystick3", noise_deg=30.0, tremor=0.06, deadband=0.08, reaction_s=0.7)
    together = simulate_batch([(a, _specs("joystick3"), np.random.default_rng(1)),
                               (b, _specs("joystick3"), np.random.default_rng(2))], CFG)
    alone = [simulate_trials(a, _specs("joystick3"), CFG, np.random.default_rng(1)),
             simulate_trials(b, _specs("joystick3"), CFG, np.random.default_rng(2))]
    for x, y in zip(together, alone, strict=True):
        assert len(x) == 2 and all(t.equals(u, atol=0) for t, u in zip(x, y, strict=True))
    with pytest.raises(SimulationError, match="one interface"):
        simulate_batch([(a, _specs("joystick3"), np.random.default_rng(1)),
                        (SubjectTraits("S03", "uninjured", "snp", 30.0), _specs("snp"), np.random.default_rng(3))],
                       CFG)
