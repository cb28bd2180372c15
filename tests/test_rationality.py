"""Personalization (`sa_cli.algorithms.rationality`): β recovery, the batched losses, the search, the tests."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import stats as sps
from scipy.optimize import minimize_scalar

from sa_cli.algorithms.inference import InferenceConfig, TrialBatch, run_method
from sa_cli.algorithms.rationality import (
    FitError,
    RationalityConfig,
    RowEvaluator,
    fit_beta,
    fit_betas,
    fit_scalar,
    golden_section,
    leave_one_out_reference,
    mean_loss,
    step_losses,
)
from sa_cli.errors import ConfigError
from sa_cli.pipelines.fit_beta_synth import rational_subjects, rational_trial
from sa_cli.replay.trial import Trial, TrialInfo
from sa_cli.stats.paired import paired_test

# RBII-2's θ̄ averages the last 2 s of input steps; with input at every step the generated likelihood
# matches RBII-2 exactly only when the window is one step long (see fit_beta_synth).
ONE_STEP = InferenceConfig(rbii=dataclasses.replace(InferenceConfig().rbii, theta_window_s=0.1))
FAST = RationalityConfig(bootstrap=200)


def _by_subject(trials: list[Trial], stage: str = "training") -> dict[str, list[Trial]]:
    out: dict[str, list[Trial]] = {}
    for tr in trials:
        if tr.info.stage == stage:
            out.setdefault(tr.info.subject, []).append(tr)
    return out


def _random_trial(rng: np.random.Generator, n: int, g: int, name: str, interface: str = "joystick3") -> Trial:
    """A moving arm with random commands, modes and a piecewise true goal (some steps unknown)."""
    u = rng.normal(0, 0.05, (n, 6))
    u[rng.random(n) < 0.3] = 0.0
    x = np.array([0.3, 0.0, 0.2]) + np.cumsum(u[:, :3] * 0.1, axis=0)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    goals = np.zeros((g, 7))
    goals[:, :3] = rng.uniform(-0.4, 0.6, (g, 3))
    goals[:, 3:] = rng.normal(size=(g, 4))
    goals[:, 3:] /= np.linalg.norm(goals[:, 3:], axis=1, keepdims=True)
    tg = rng.integers(0, g, n)
    tg[: n // 5] = -1
    return Trial.create(
        info=TrialInfo(subject="r", interface=interface, stage="training", goal_names=tuple(map(str, range(g)))),
        trial_id=name, source="", start_ns=0, t=np.arange(n) / 10.0, x=x, q=q, u_h=u, gripper=np.zeros(n),
        mode=rng.integers(0, 2, n), goals=goals, goal_names=[str(i) for i in range(g)], true_goal=tg,
    )


# -------------------------------------------------------------------------------- acceptance (a)


def test_recovers_beta_within_15_percent_from_rbii2_agents() -> None:
    true = [0.7, 2.5, 5.0]
    trials = rational_subjects(true, seed=11, n_training=10, n_steps=400, cfg=ONE_STEP)
    fits = fit_betas(_by_subject(trials), ONE_STEP, FAST)
    for beta, fit in zip(true, fits.values(), strict=True):
        assert abs(fit.beta - beta) / beta < 0.15, (beta, fit.beta)
        assert fit.ci_low <= beta <= fit.ci_high, (beta, fit.ci_low, fit.ci_high)
        assert not fit.at_bound
        assert fit.n_trials == 10 and fit.n_steps == 4000
        # the refined minimum is at most the grid minimum and lies within one grid cell of it
        assert fit.logloss <= fit.curve.min() + 1e-12
        j = int(np.argmin(fit.curve))
        assert fit.grid[max(j - 1, 0)] <= fit.beta <= fit.grid[min(j + 1, len(fit.grid) - 1)]


def test_recovers_beta_with_the_default_two_second_window_when_inputs_are_sparse() -> None:
    # One input every 21 steps: each 20-step θ̄ window holds exactly one input, so the default
    # RBII-2 (2 s window) is again the exact posterior of the generator.
    cfg = InferenceConfig()
    trials = rational_subjects([1.5], seed=5, n_training=30, n_steps=600, input_every=21, cfg=cfg)
    fit = fit_betas(_by_subject(trials), cfg, FAST)["s01"]
    assert abs(fit.beta - 1.5) / 1.5 < 0.15, fit.beta


def test_user_with_random_commands_sits_at_the_lower_bound() -> None:
    trials = rational_subjects([0.0], seed=3, n_training=6, n_steps=300, cfg=ONE_STEP)
    fit = fit_betas(_by_subject(trials), ONE_STEP, FAST)["s01"]
    assert fit.at_bound
    assert fit.beta == pytest.approx(1e-2, rel=0.05)


# -------------------------------------------------------------------------------- batched losses


def test_batched_losses_equal_one_trial_one_candidate_engine_runs() -> None:
    rng = np.random.default_rng(0)
    trials = [_random_trial(rng, n, g, f"t{i}") for i, (n, g) in enumerate([(37, 3), (50, 2), (12, 4), (1, 3)])]
    trials.append(_random_trial(rng, 20, 3, "snp", interface="snp"))
    grid = np.array([0.03, 0.4, 3.0, 40.0])
    rows = np.repeat(np.arange(len(trials)), grid.size)
    vals = np.tile(grid, len(trials))
    cfg = InferenceConfig()
    for fast in (True, False):
        ev = RowEvaluator(trials, "rbii2", "beta", cfg, max_batch=7, fast=fast)
        sums, counts = ev(rows, vals)
        for r, (i, beta) in enumerate(zip(rows, vals, strict=True)):
            batch = TrialBatch.from_trials([trials[i]])
            res = run_method("rbii2", batch, cfg, params={"beta": np.array([beta])})
            s, c = step_losses(res.probs_or_scores, batch.true_goal)
            assert counts[r] == c[0] == np.sum(trials[i].true_goal >= 0)
            assert sums[r] == pytest.approx(s[0], rel=1e-12, abs=1e-12)


def test_step_losses_by_hand() -> None:
    p = np.array([[[0.5, 0.5], [0.9, 0.1], [0.0, 1.0]]])
    tg = np.array([[0, 1, 0]])
    s, c = step_losses(p, tg)
    assert c[0] == 3
    assert s[0] == pytest.approx(np.log(2) + np.log(10) - np.log(1e-15))
    s, c = step_losses(p, np.array([[-1, -1, 1]]))
    assert c[0] == 1 and s[0] == pytest.approx(0.0)


def test_fit_scalar_fits_delta_by_name() -> None:
    cfg = dataclasses.replace(ONE_STEP, rbii=dataclasses.replace(ONE_STEP.rbii, delta=0.05))
    trials = rational_subjects([2.0], seed=10, n_training=20, n_steps=400, cfg=cfg)
    fit = fit_scalar(_by_subject(trials), "rbii2", "delta", np.geomspace(1e-3, 0.5, 25), cfg,
                     rcfg=FAST, extra_params={"beta": 2.0})["s01"]
    assert fit.param == "delta"
    assert abs(fit.value - 0.05) / 0.05 < 0.25, fit.value
    assert fit.ci_low <= 0.05 <= fit.ci_high


def test_grid_minimum_matches_loop_over_candidates() -> None:
    trials = rational_subjects([1.0], seed=2, n_training=2, n_steps=120, cfg=ONE_STEP)
    rcfg = RationalityConfig(grid_points=9, refine=False, bootstrap=0)
    fit = fit_beta(trials, ONE_STEP, rcfg)
    batch = TrialBatch.from_trials(trials)
    expect = []
    for beta in rcfg.grid():
        res = run_method("rbii2", batch, ONE_STEP, params={"beta": np.full(2, beta)})
        s, c = step_losses(res.probs_or_scores, batch.true_goal)
        expect.append((s / c).mean())  # eq. 6.9: per-trajectory mean, then the mean over trajectories
    np.testing.assert_allclose(fit.curve, expect, rtol=1e-12)
    assert fit.beta == rcfg.grid()[int(np.argmin(expect))]
    assert np.isnan(fit.ci_low) and np.isnan(fit.ci_high)


# -------------------------------------------------------------------------------- degenerate input


def test_trial_without_input_contributes_nothing_and_is_counted() -> None:
    trials = rational_subjects([2.0], seed=4, n_training=3, n_steps=150, cfg=ONE_STEP)
    silent = trials[0].with_(trial_id="silent", u_h=np.zeros_like(trials[0].u_h))
    base = fit_beta(trials, ONE_STEP, FAST)
    with_silent = fit_beta([*trials, silent], ONE_STEP, FAST)
    assert with_silent.n_trials_without_input == 1 and base.n_trials_without_input == 0
    assert with_silent.n_trials == base.n_trials == 3
    assert with_silent.beta == base.beta
    np.testing.assert_array_equal(with_silent.curve, base.curve)


def test_subject_without_usable_trials() -> None:
    trials = rational_subjects([2.0], seed=4, n_training=2, n_steps=50, cfg=ONE_STEP)
    silent = [tr.with_(u_h=np.zeros_like(tr.u_h)) for tr in trials]
    with pytest.raises(FitError, match="no usable trial"):
        fit_beta(silent, ONE_STEP, FAST)
    fits = fit_betas({"a": trials, "b": silent}, ONE_STEP, FAST)
    assert np.isfinite(fits["a"].beta)
    assert np.isnan(fits["b"].beta) and fits["b"].n_trials == 0 and fits["b"].n_trials_without_input == 2
    unknown = [tr.with_(true_goal=np.full(tr.n_steps, -1)) for tr in trials]
    assert fit_betas({"c": unknown}, ONE_STEP, FAST)["c"].n_trials_without_goal == 2


# -------------------------------------------------------------------------------- search and bootstrap


def test_golden_section_agrees_with_scipy_bounded_brent() -> None:
    # Several smooth unimodal objectives minimised together; scipy's bounded Brent on each alone.
    centres = np.array([0.3, -1.2, 2.0, 0.05, 0.999])
    funcs = [lambda x, c=c: (x - c) ** 2 + 0.1 * np.sin(3 * x) for c in centres]
    lo = np.array([-2.0, -3.0, 1.0, -1.0, 0.5])
    hi = np.array([1.0, 0.0, 3.0, 1.0, 1.0])
    calls: list[int] = []

    def objective(problems: np.ndarray, xs: np.ndarray) -> np.ndarray:
        calls.append(len(problems))
        return np.array([funcs[p](x) for p, x in zip(problems, xs, strict=True)])

    xatol = 1e-6
    got = golden_section(lo, hi, objective, xatol)
    for p, f in enumerate(funcs):
        ref = minimize_scalar(f, bounds=(lo[p], hi[p]), method="bounded", options={"xatol": xatol})
        # both converge to the same minimiser: within xatol (the golden bracket's final width)
        assert abs(got.x[p] - ref.x) <= xatol, (p, got.x[p], ref.x)
        assert got.fun[p] == pytest.approx(f(got.x[p]), abs=0)
    # one batch for the two first points of every problem, then one batch per iteration
    assert calls[0] == 2 * len(funcs) and all(c <= len(funcs) for c in calls[1:])
    assert sum(calls) == int(got.nfev.sum())
    # bracket 3 wide → ceil(log(1e-6 / 3) / log(0.618)) = 31 iterations after the two first points
    assert got.nfev[0] == 2 + 31


def test_golden_section_on_fit_losses_agrees_with_minimize_scalar() -> None:
    # The refinement of fit_scalar against scipy's bounded Brent on the very same engine losses.
    trials = rational_subjects([0.8, 4.0], seed=21, n_training=3, n_steps=150, cfg=ONE_STEP)
    by = _by_subject(trials)
    rcfg = RationalityConfig(bootstrap=0)
    fits = fit_scalar(by, "rbii2", "beta", rcfg.grid(), ONE_STEP, rcfg=rcfg)
    log_grid = np.log(rcfg.grid())
    for s, fit in fits.items():
        ev = RowEvaluator(by[s], "rbii2", "beta", ONE_STEP)
        rows = np.arange(len(by[s]))

        def loss(x: float, ev: RowEvaluator = ev, rows: np.ndarray = rows) -> float:
            sums, counts = ev(rows, np.full(rows.size, np.exp(x)))
            return float(mean_loss(sums, counts, "trials"))

        j = int(np.argmin(fit.curve))
        bounds = (log_grid[j - 1], log_grid[j + 1])
        ref = minimize_scalar(loss, bounds=bounds, method="bounded", options={"xatol": rcfg.xatol})
        # stated tolerance: |ln β*_golden − ln β*_Brent| ≤ 2·xatol (2e-5, i.e. 0.002 % in β)
        assert abs(np.log(fit.value) - ref.x) <= 2 * rcfg.xatol, (s, fit.value, np.exp(ref.x))
        assert fit.loss <= ref.fun + 1e-12
        # and within the former Brent fit (xatol 1e-3) by its own tolerance
        old = minimize_scalar(loss, bounds=bounds, method="bounded", options={"xatol": 1e-3})
        assert abs(np.log(fit.value) - old.x) <= 1e-3
        assert fit.n_evaluations == 2 + 23  # two grid cells (0.46 in ln β) down to 1e-5


def test_golden_section_with_nothing_to_do() -> None:
    got = golden_section(np.zeros(0), np.zeros(0), lambda p, x: x, 1e-3)
    assert got.x.size == 0
    got = golden_section(np.array([1.0]), np.array([1.0]), lambda p, x: (x - 1.0) ** 2, 1e-3)
    assert got.x[0] == 1.0 and got.nfev[0] == 2


def test_bootstrap_is_seeded_and_per_subject() -> None:
    trials = rational_subjects([1.0, 3.0], seed=9, n_training=4, n_steps=150, cfg=ONE_STEP)
    by = _by_subject(trials)
    a = fit_betas(by, ONE_STEP, FAST)
    b = fit_betas(by, ONE_STEP, FAST)
    alone = fit_betas({"s02": by["s02"]}, ONE_STEP, FAST)["s02"]
    other_seed = fit_betas(by, ONE_STEP, dataclasses.replace(FAST, seed=1))
    for s in by:
        assert (a[s].ci_low, a[s].ci_high, a[s].beta) == (b[s].ci_low, b[s].ci_high, b[s].beta)
    assert (alone.ci_low, alone.ci_high, alone.beta) == (a["s02"].ci_low, a["s02"].ci_high, a["s02"].beta)
    assert (other_seed["s01"].ci_low, other_seed["s01"].ci_high) != (a["s01"].ci_low, a["s01"].ci_high)


def test_config_validation() -> None:
    with pytest.raises(ConfigError):
        RationalityConfig(grid_min=0.0).validate()
    with pytest.raises(ConfigError):
        RationalityConfig(grid_points=2).validate()
    with pytest.raises(ConfigError):
        RationalityConfig(ci=1.0).validate()
    with pytest.raises(ConfigError):
        fit_scalar({}, "rbii2", "beta", np.array([1.0, 0.5, 2.0]), ONE_STEP)
    assert RationalityConfig().grid()[[0, -1]].tolist() == pytest.approx([1e-2, 1e2])


# -------------------------------------------------------------------------------- compare statistics


def test_leave_one_out_reference_by_hand() -> None:
    values = {"a": 1.0, "b": 2.0, "c": 6.0, "d": float("nan")}
    assert leave_one_out_reference(values) == pytest.approx({"a": 4.0, "b": 3.5, "c": 1.5, "d": 3.0})
    geo = leave_one_out_reference(values, "geometric_mean")
    assert geo["a"] == pytest.approx(np.sqrt(12.0))
    assert leave_one_out_reference(values, "median")["d"] == 2.0


def test_paired_test_by_hand() -> None:
    own, other = np.array([1.0, 2.0, 3.0]), np.array([2.0, 3.0, 5.0])
    res = paired_test(own, other)
    # d = other − own = (1, 1, 2): mean 4/3, sd 1/√3, t = −(4/3)/(1/3) = −4 with 2 df;
    # one-sided p = F(−4) = ½ − 4/(2·√18) for Student's t with 2 df.
    assert res.n == 3 and res.n_own_better == 3
    assert res.mean_diff == pytest.approx(4 / 3)
    assert res.t == pytest.approx(-4.0)
    assert res.t_p == pytest.approx(0.5 - 4 / (2 * np.sqrt(18)))
    w = sps.wilcoxon(own, other, alternative="less")
    assert (res.w, res.w_p) == pytest.approx((w.statistic, w.pvalue))
    assert np.isnan(paired_test(np.array([1.0]), np.array([2.0])).t)


def test_generator_matches_its_model() -> None:
    # Empirical command-angle frequencies follow P(j | g) ∝ exp(−β θ_j(g)).
    rng = np.random.default_rng(0)
    tr = rational_trial(2.0, rng, cfg=ONE_STEP, n_steps=4000, n_goals=4, n_directions=8)
    goal_dir = tr.goals[tr.true_goal, :2] - tr.x[:, :2]
    cosang = np.sum(goal_dir * tr.u_h[:, :2], axis=1) / (
        np.linalg.norm(goal_dir, axis=1) * np.linalg.norm(tr.u_h[:, :2], axis=1))
    theta = np.round(np.arccos(np.clip(cosang, -1, 1)) / (np.pi / 4)).astype(int)  # 0..4 steps of 45°
    counts = np.bincount(theta, minlength=5)
    mult = np.array([1, 2, 2, 2, 1])  # directions at each angle among 8
    p = mult * np.exp(-2.0 * np.arange(5) * np.pi / 4)
    p /= p.sum()
    assert sps.chisquare(counts, 4000 * p).pvalue > 0.001


def test_fast_path_falls_back_to_the_log_space_engine_on_underflow() -> None:
    # Δ = 0 and κ = 1 mm: the belief of the far goal underflows to 0 in probability space, then that
    # goal becomes the near one; the fast recursion must hand such rows to the engine's log-space filter.
    n = 30
    x = np.zeros((n, 3))
    x[:, 0] = np.linspace(0.0, 1.0, n)
    goals = np.array([[0.0, 0, 0, 0, 0, 0, 1], [1.0, 0, 0, 0, 0, 0, 1]])
    u = np.zeros((n, 6))
    u[:, 0] = 0.1
    tr = Trial.create(
        info=TrialInfo(subject="u", stage="training", goal_names=("a", "b")), trial_id="u", source="",
        start_ns=0, t=np.arange(n) / 10.0, x=x, q=np.tile([0.0, 0, 0, 1], (n, 1)), u_h=u,
        gripper=np.zeros(n), mode=np.zeros(n, np.int64), goals=goals, goal_names=["a", "b"],
        true_goal=np.ones(n, np.int64),
    )
    cfg = InferenceConfig(rbii=dataclasses.replace(InferenceConfig().rbii, delta=0.0, kappa=1e-3))
    rows, vals = np.zeros(3, np.int64), np.array([0.1, 1.0, 10.0])
    fast = RowEvaluator([tr], "rbii2", "beta", cfg, fast=True)(rows, vals)
    slow = RowEvaluator([tr], "rbii2", "beta", cfg, fast=False)(rows, vals)
    np.testing.assert_allclose(fast[0], slow[0], rtol=1e-12)
    assert np.all(np.isfinite(fast[0]))


def test_fit_kappa_of_rbii1_by_name_matches_engine_runs() -> None:
    rng = np.random.default_rng(5)
    # Trials of different lengths (32, 20 and 48 steps of known goal): the two averages differ.
    trials = [_random_trial(rng, n, 3, f"k{i}") for i, n in enumerate((40, 25, 60))]
    grid = np.geomspace(0.05, 2.0, 7)
    batch = TrialBatch.from_trials(trials)
    per_trial, pooled = [], []
    for kappa in grid:
        res = run_method("rbii1", batch, InferenceConfig(), params={"kappa": np.full(3, kappa)})
        s, c = step_losses(res.probs_or_scores, batch.true_goal)
        assert c.tolist() == [32, 20, 48]
        per_trial.append((s / c).mean())
        pooled.append(s.sum() / c.sum())
    for average, expect in (("trials", per_trial), ("steps", pooled)):
        rcfg = RationalityConfig(refine=False, bootstrap=0, average=average)
        fit = fit_scalar({"s": trials}, "rbii1", "kappa", grid, InferenceConfig(), rcfg=rcfg)["s"]
        np.testing.assert_allclose(fit.curve, expect, rtol=1e-12)
    assert RationalityConfig().average == "trials"
    assert not np.allclose(per_trial, pooled)


def test_mean_loss_per_trajectory_then_over_trajectories_by_hand() -> None:
    # Two trajectories: summed losses 2 over 4 steps and 1 over 1 step.
    sums, counts = np.array([2.0, 1.0]), np.array([4, 1])
    assert mean_loss(sums, counts, "trials") == pytest.approx((2 / 4 + 1 / 1) / 2)  # eq. 6.9: 0.75
    assert mean_loss(sums, counts, "steps") == pytest.approx(3 / 5)  # pooled: 0.6
