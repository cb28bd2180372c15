"""Resampling onto the analysis clock: slerp against scipy, holds, timeouts, grids, derived velocity."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from sa_cli.errors import ConfigError
from sa_cli.replay import resample as rs


def test_slerp_matches_scipy() -> None:
    rng = np.random.default_rng(0)
    q = Rotation.random(6, random_state=1).as_quat()
    ts = np.array([0, 100, 250, 300, 700, 1000], np.int64) * 1_000_000
    grid = np.sort(rng.integers(0, 1_000_000_000, 200))
    ours = rs.slerp(ts, q, grid, snap=0)
    ref = Slerp(ts / 1e9, Rotation.from_quat(q))(grid / 1e9).as_quat()
    # Same rotation (q and -q are equal rotations).
    assert np.allclose(np.abs(np.sum(ours * ref, axis=1)), 1.0, atol=1e-12)


def test_slerp_and_linear_return_samples_exactly_at_sample_times() -> None:
    q = Rotation.random(4, random_state=2).as_quat()
    x = np.arange(12.0).reshape(4, 3)
    ts = np.array([0, 10, 20, 30], np.int64) * 100_000_000
    assert np.array_equal(rs.slerp(ts, q, ts + 0), q)
    assert np.array_equal(rs.interp_linear(ts, x, ts + 0), x)
    # Halfway between samples 0 and 1: the average position, held at the ends.
    assert np.allclose(rs.interp_linear(ts, x, np.array([5, -5, 40]) * 100_000_000), [[1.5, 2.5, 3.5], x[0], x[3]])


def test_hold_with_command_timeout() -> None:
    ts = np.array([0, 1_000_000_000], np.int64)  # commands at 0 s and 1 s
    v = np.array([[1.0], [2.0]])
    grid = np.array([-1, 0, 400_000_000, 600_000_000, 1_000_000_000, 1_400_000_000, 1_600_000_000])
    out = rs.hold(ts, v, grid, snap=0, timeout_ns=500_000_000)
    assert out[:, 0].tolist() == [0.0, 1.0, 1.0, 0.0, 2.0, 2.0, 0.0]  # before, held, held, stale, ...
    assert rs.hold(ts, v, grid, snap=0)[:, 0].tolist() == [0.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0]


def test_grid_includes_end_and_is_integer_ns() -> None:
    g = rs.make_grid(5, 5 + 1_000_000_000, 10.0)
    assert g.shape == (11,) and g[0] == 5 and g[-1] == 5 + 1_000_000_000
    assert rs.make_grid(0, 333_333_333, 3.0).tolist() == [0, 333_333_333]


def test_clean_times_sorts_and_drops_duplicates() -> None:
    ts = np.array([30, 10, 20, 10, 30], np.int64)
    with pytest.warns(rs.DuplicateTimestampWarning, match="dropped 2"):
        idx = rs.clean_times(ts)
    assert idx.tolist() == [1, 2, 0]


def test_ee_velocity_by_hand() -> None:
    t = np.array([0.0, 0.5, 1.0])
    x = np.array([[0, 0, 0], [0.1, 0, 0], [0.1, 0.2, 0]], float)
    q = Rotation.from_euler("z", [[0.0], [0.5], [1.5]]).as_quat()
    u = rs.ee_velocity(t, x, q)
    assert np.allclose(u[0], [0.2, 0, 0, 0, 0, 1.0])  # 0.1 m / 0.5 s; 0.5 rad / 0.5 s about z
    assert np.allclose(u[1], [0, 0.4, 0, 0, 0, 2.0])
    assert np.allclose(u[2], u[1])


def test_ee_velocity_equals_scipy_rotvec_of_the_relative_rotation() -> None:
    # the numpy rotation vector against scipy's (r[1:] * r[:-1].inv()).as_rotvec(): random paths with
    # steps from 1e-6 rad (scipy's Taylor branch) to near pi, unnormalised and sign-flipped quaternions
    rng = np.random.default_rng(3)
    n = 400
    steps = Rotation.from_rotvec(rng.normal(size=(n, 3)) * np.logspace(-6, 0.49, n)[:, None])
    r = [Rotation.identity()]
    for s in steps[:-1]:
        r.append(s * r[-1])
    q = Rotation.concatenate(r).as_quat() * rng.choice([-1.0, 1.0], n)[:, None] * rng.uniform(0.5, 2.0, (n, 1))
    t = np.cumsum(rng.uniform(0.05, 0.2, n))
    x = rng.normal(size=(n, 3))
    u = rs.ee_velocity(t, x, q)
    rot = Rotation.from_quat(q)
    want = (rot[1:] * rot[:-1].inv()).as_rotvec() / np.diff(t)[:, None]
    np.testing.assert_allclose(u[:-1, 3:], want, rtol=0, atol=1e-14)  # bit-identical with scipy 1.17
    np.testing.assert_allclose(u[:-1, :3], np.diff(x, axis=0) / np.diff(t)[:, None], rtol=0, atol=0)
    with pytest.raises(ValueError, match="zero norm"):
        rs.ee_velocity(t[:2], x[:2], np.zeros((2, 4)))


def test_config_validation() -> None:
    rs.ReplayConfig().validate()
    with pytest.raises(ConfigError):
        rs.ReplayConfig(rate=-1).validate()
    with pytest.raises(ConfigError):
        rs.ReplayConfig(command_timeout=0).validate()
    with pytest.raises(ConfigError):
        rs.ReplayConfig(time_source="wall").validate()
