"""BMI calibration, control signals, execution law and jerk index (dissertation ch. 7)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import linalg, signal

from sa_cli.algorithms import bmi
from sa_cli.errors import ConfigError, SchemaError


def _subspace_body(rng: np.random.Generator, n: int = 1000, noise: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    basis = linalg.orth(rng.normal(size=(8, 2)))  # the known 2-D movement subspace
    latent = rng.normal(size=(n, 2)) * np.array([0.4, 0.2])
    body = latent @ basis.T + noise * rng.normal(size=(n, 8)) + rng.normal(size=8)
    return body, basis


def test_calibration_recovers_known_subspace() -> None:
    rng = np.random.default_rng(3)
    body, basis = _subspace_body(rng)
    cal = bmi.calibrate(body, rate_hz=50.0)
    angles = np.degrees(linalg.subspace_angles(cal.components.T, basis))
    assert angles.max() < 5.0
    assert np.allclose(np.linalg.norm(cal.components, axis=1), 1.0)
    assert cal.explained_variance_ratio[0] > cal.explained_variance_ratio[1]


def test_switch_threshold_is_twice_calibration_sd_of_component_two() -> None:
    rng = np.random.default_rng(4)
    body, _ = _subspace_body(rng)
    cal = bmi.calibrate(body, rate_hz=50.0)
    component2 = bmi.control_signals(body, cal)[:, 1]
    assert cal.switch_threshold == pytest.approx(2.0 * component2.std(ddof=1), rel=1e-12)
    assert cal.switch_sigma == pytest.approx(component2.std(ddof=1), rel=1e-12)


def test_calibration_rejects_degenerate_input() -> None:
    with pytest.raises(SchemaError):
        bmi.calibrate(np.ones((100, 8)), rate_hz=50.0)
    with pytest.raises(SchemaError):
        bmi.calibrate(np.zeros((5, 8)), rate_hz=50.0)


def test_speed_maps_calibrated_range_onto_unit_interval() -> None:
    rng = np.random.default_rng(5)
    body, _ = _subspace_body(rng)
    cal = bmi.calibrate(body, rate_hz=50.0)
    values = np.array([cal.speed_low - 1, cal.speed_low, (cal.speed_low + cal.speed_high) / 2, cal.speed_high, 99])
    assert np.allclose(bmi.speed(values, cal), [0.0, 0.0, 0.5, 1.0, 1.0])


def test_detect_switches_one_event_per_movement() -> None:
    c2 = np.zeros(200)
    c2[20:30] = 3.0  # one movement
    c2[32:34] = 3.0  # a wobble inside the refractory time: ignored
    c2[120:125] = 3.0  # a second movement
    events = bmi.detect_switches(c2, threshold=2.0, rate_hz=50.0, refractory_s=1.0)
    assert events.tolist() == [20, 120]


def test_execution_law_velocity() -> None:
    # ν = (δ/τ)·U with τ = ‖δ‖/v: direction of δ, magnitude v·U
    nu = bmi.execution_velocity(np.zeros(2), np.array([3.0, -4.0]), 0.5, nominal_speed=2.0)
    assert np.allclose(nu, [0.6, -0.8])
    assert np.allclose(bmi.execution_velocity(np.ones(2), np.ones(2), 1.0, 1.0), 0.0)


def test_nominal_speed_is_path_length_over_duration() -> None:
    cfg = bmi.BmiConfig(segment_durations_s=(2.0, 1.0, 4.0, 1.0), max_joint_speed=10.0)
    segments = [np.array([[1.0, 0.0]]), np.array([[1.0, 0.0]]), np.array([[1.0, 2.0], [1.0, 4.0]]),
                np.array([[0.0, 0.5]])]
    speeds = bmi.nominal_speeds(np.zeros(2), segments, cfg)
    # reach 1 rad in 2 s; grasp no motion (floored at advance_distance); carry 4 rad in 4 s; pour 0.5 rad in 1 s
    assert np.allclose(speeds, [0.5, cfg.advance_distance / 1.0, 1.0, 0.5])


def test_execute_segments_carry_ends_only_on_switch() -> None:
    cfg = bmi.BmiConfig(segment_durations_s=(1.0, 0.5, 5.0, 1.0), advance_distance=0.005)
    segments = [
        np.array([[0.1, 0.0]]),  # reach
        np.array([[0.1, 0.0]]),  # grasp (no motion)
        np.array([[0.1 + 0.05 * i, 0.0] for i in range(1, 21)]),  # carry sweeps along x to 1.1
        np.array([[0.0, 0.05]]),  # pour: relative offset
    ]
    rate = 50.0
    u = np.ones(600)
    result = bmi.execute_segments(np.zeros(2), segments, u, np.array([5, 200]), rate, cfg)
    assert result.switch_index == 200  # the event at 5 came before carry and is ignored
    assert result.segment[200] == 2 and result.segment[201] == 3
    q_switch = result.q[200]
    assert 0.1 < q_switch[0] < 1.1  # mid-sweep
    assert np.allclose(result.q[-1], q_switch + [0.0, 0.05], atol=cfg.advance_distance)
    no_switch = bmi.execute_segments(np.zeros(2), segments, u, np.array([], dtype=int), rate, cfg)
    assert no_switch.switch_index == -1
    assert np.allclose(no_switch.q[-1], [1.1, 0.0], atol=cfg.advance_distance)  # held at the carry end
    half = bmi.execute_segments(np.zeros(2), segments, 0.5 * u, np.array([], dtype=int), rate, cfg)
    # at U = 0.5 the reach takes twice its planned 1 s
    assert half.segment_starts[1] == pytest.approx(2 * no_switch.segment_starts[1], abs=2)


def test_lowpass_is_scipy_zero_phase_filtfilt() -> None:
    rng = np.random.default_rng(0)
    x = np.cumsum(rng.normal(size=500))
    b, a = signal.butter(2, 5.0 / 25.0)
    assert np.allclose(bmi.lowpass(x, 50.0), signal.filtfilt(b, a, x))
    # zero phase: a slow sinusoid comes out with no lag
    t = np.arange(1000) / 50.0
    slow = np.sin(2 * np.pi * 0.3 * t)
    out = bmi.lowpass(slow, 50.0)
    lag = np.argmax(np.correlate(out[200:800], slow[200:800], mode="full")) - 599
    assert lag == 0


def test_jerk_index_of_slow_polynomial_matches_analytic() -> None:
    rate = 100.0
    t = np.arange(0, 10, 1 / rate)
    a3 = 0.002
    s = 0.3 + 0.01 * t + a3 * t**3  # slow: the 5 Hz filter passes it unchanged in the interior
    x = np.column_stack([s, np.zeros_like(s), np.zeros_like(s)])
    # analytic: s''' = 6·a3 at every sample; summed over the N-3 third differences less the trimmed ends
    trim = int(round(bmi.BmiConfig().jerk_trim_s * rate))
    analytic = 6 * a3 * (len(t) - 3 - 2 * trim)
    measured = bmi.jerk_index(x, rate)
    assert measured == pytest.approx(analytic, rel=1e-3)
    # without the low-pass the same finite differences are exact for a cubic
    assert np.allclose(np.diff(s, n=3) * rate**3, 6 * a3)
    # the printed |Σ ẍ| (jerk_derivative = 2): s'' = 6·a3·t, summed over the N−2 second differences (the
    # k-th at t = (k + 1)/rate) less the trimmed ends: 6·a3·Σ t_k
    cfg2 = bmi.BmiConfig(jerk_derivative=2)
    t_mid = (np.arange(len(t) - 2) + 1) / rate
    analytic2 = 6 * a3 * t_mid[trim:len(t_mid) - trim].sum()
    assert bmi.jerk_index(x, rate, cfg2) == pytest.approx(analytic2, rel=1e-3)
    with pytest.raises(ConfigError):
        bmi.BmiConfig(jerk_derivative=1).validate()


def test_config_validation() -> None:
    with pytest.raises(ConfigError):
        bmi.BmiConfig(switch_sigmas=0).validate()
    with pytest.raises(ConfigError):
        bmi.BmiConfig(n_components=1).validate()
