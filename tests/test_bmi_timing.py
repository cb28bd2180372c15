"""Switch timing of the simulated BMI participants (docs/bmi.md, "Switch timing").

`pilot` (default) participants anticipate the cup's arrival by their own latency and pour over the bowl
centre; `late` participants react only once the cup is over the bowl, so they always pour past it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sa_cli.algorithms import bmi
from sa_cli.errors import ConfigError
from sa_cli.sim import bmi as sim_bmi


def _offsets(timing: str) -> tuple[sim_bmi.BmiParticipant, np.ndarray, np.ndarray]:
    design = sim_bmi.BmiStudyDesign(trials_per_bowl=2, switch_timing=timing)
    person = sim_bmi.draw_participants(design, 4)[5]  # B06, an end user (slowest, most variable timing)
    _, _, truths = sim_bmi.simulate_participant(person, design, sim_bmi.BmiTaskLayout(), bmi.BmiConfig())
    return (person, np.array([t["switch_offset_m"] for t in truths]),
            np.array([t["switched_over_target"] for t in truths]))


def test_pilot_pours_over_the_bowl_centre_and_late_past_it() -> None:
    assert sim_bmi.BmiStudyDesign().switch_timing == "pilot"
    pilot, pilot_off, pilot_ok = _offsets("pilot")
    late, late_off, _ = _offsets("late")
    # the same participant apart from the timing traits
    same = ("subject", "group", "body_noise", "speed_preference", "speed_wobble", "reaction_s", "seed")
    assert all(getattr(pilot, f) == getattr(late, f) for f in same)
    assert pilot.anticipation_s == pytest.approx(pilot.reaction_s + sim_bmi.PULSE_RISE_S, abs=0.05)
    assert 0.06 <= pilot.timing_sd_s <= 0.15 and 0.375 <= late.timing_sd_s <= 0.75  # end user: × 1.5
    assert pilot_ok.all() and np.abs(pilot_off).max() < 0.025
    assert abs(pilot_off.mean()) < 0.01 and abs(pilot_off.mean()) < late_off.mean()  # centred, late is not
    assert (pilot_off < 0).any()  # anticipating: some pours fire just before the centre
    assert (late_off > 0).all()  # reacting to the arrival itself: never before the bowl centre


def test_pulse_rise_time() -> None:
    # the half-sine switch movement (0.4 s, peak 3.5σ) crosses the 2σ threshold at 0.4·asin(2/3.5)/π s
    assert sim_bmi.PULSE_RISE_S == pytest.approx(0.4 * np.arcsin(2 / 3.5) / np.pi)
    assert sim_bmi.PULSE_RISE_S == pytest.approx(0.0774, abs=1e-4)


def test_unknown_switch_timing_is_a_config_error() -> None:
    design = dataclasses.replace(sim_bmi.BmiStudyDesign(), switch_timing="early")
    with pytest.raises(ConfigError):
        sim_bmi.draw_participants(design, 0)
