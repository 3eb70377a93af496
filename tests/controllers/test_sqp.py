"""The Gauss-Newton SQP optimizer: box QP, structure-aware derivatives, optimum, fallbacks."""

import dataclasses
import logging
import time

import casadi as ca
import numpy as np
import pytest

from tests.conftest import box_least_squares
from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.controllers import (
    NMPC,
    Adaptive,
    Bobyqa,
    BobyqaSettings,
    Ipopt,
    IpoptSettings,
    NMPCSettings,
    Sqp,
    SqpSettings,
    codegen,
)
from toolbox.controllers.optimizers import Problem, box_qp
from toolbox.experiment import build_plant, build_stack
from toolbox.models import RobotArm2DOF
from toolbox.predictors import AnalyticPredictor
from toolbox.predictors.base import Predictor
from toolbox.presets import PRESETS

#: The paper's Table 2 for the two-joint arm (no longer the generic defaults).
TABLE2 = PRESETS["table2"]


def table2(**kw) -> NMPCSettings:
    """Table 2 with some fields changed."""
    return dataclasses.replace(TABLE2, **kw)


needs_compiler = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")


@pytest.fixture(scope="module")
def arm_predictor():
    return AnalyticPredictor(RobotArm2DOF())


def kkt_violation(h, g, lo, hi, d):
    """Largest violation of the box QP's optimality conditions at d."""
    grad = h @ d + g
    at_lo, at_hi = d <= lo + 1e-10, d >= hi - 1e-10
    free = ~(at_lo | at_hi)
    return max(
        np.max(np.abs(grad[free]), initial=0.0),
        np.max(-grad[at_lo], initial=0.0),  # at a lower bound the gradient must be >= 0
        np.max(grad[at_hi], initial=0.0),
        np.max(lo - d, initial=0.0),
        np.max(d - hi, initial=0.0),
    )


def test_box_qp_meets_the_optimality_conditions(rng):
    for trial in range(200):
        n = rng.integers(1, 13)
        a = rng.normal(size=(2 * n, n))
        h = a.T @ a + 1e-3 * np.eye(n)
        g = rng.normal(size=n) * (10 if trial % 2 else 0.1)
        lo, hi = -rng.uniform(0, 1, n), rng.uniform(0, 1, n)
        lo[rng.uniform(size=n) < 0.2] = 0.0  # some variables start on a bound
        d = box_qp(h, g, lo, hi)
        assert kkt_violation(h, g, lo, hi, d) <= 1e-8 * (1 + np.abs(g).max())


def test_box_qp_unconstrained_is_the_newton_step(rng):
    a = rng.normal(size=(8, 4))
    h, g = a.T @ a, rng.normal(size=4) * 1e-3
    d = box_qp(h, g, -np.ones(4), np.ones(4))
    np.testing.assert_allclose(d, np.linalg.solve(h, -g), rtol=1e-10)


def test_gauss_newton_function_matches_the_residual_jacobian(arm_predictor, rng):
    s = table2(horizon=8, control_horizon=3, torque_min=(-30, -30), torque_max=(30, 30))
    nmpc = NMPC(arm_predictor, Bobyqa(), s)
    gn = nmpc.gauss_newton_function()
    residuals = nmpc.residual_function()
    z_sym, p_sym = ca.SX.sym("z", nmpc.n_z), ca.SX.sym("p", residuals.nnz_in(1))
    jac = ca.Function("residual_jac", [z_sym, p_sym], [ca.jacobian(residuals(z_sym, p_sym), z_sym)])
    for _ in range(5):
        z = rng.uniform(-15, 15, nmpc.n_z)  # some torques saturate
        packed = nmpc.pack(
            rng.normal(size=4), rng.normal(size=2) * 20, [0.01, -0.02], rng.normal(size=(8, 2)),
            rng.uniform(0.5, 1.0, 2),
        )  # fmt: skip
        r = np.asarray(residuals(z, packed)).ravel()
        d = np.asarray(jac(z, packed))
        cost, g, h, step = (np.asarray(v) for v in gn(z, packed))
        np.testing.assert_allclose(h @ step.ravel(), -g.ravel(), rtol=1e-6, atol=1e-8)
        assert cost.item() == pytest.approx(r @ r, rel=1e-12)
        np.testing.assert_allclose(g.ravel(), d.T @ r, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(h, d.T @ d, rtol=1e-9, atol=1e-9)


def solve_all(predictor, optimizers, x, ref, u0, params=(1.0, 1.0)):
    s = TABLE2
    solutions = []
    for optimizer in optimizers:
        nmpc = NMPC(predictor, optimizer, s)
        nmpc.reset(x, u0=u0)
        nmpc.observe(x)
        solutions.append(nmpc.solve(x, np.tile(ref, (s.horizon + 1, 1)), np.asarray(params)))
    return solutions


@pytest.mark.parametrize(
    "x, ref_deg, params",
    [
        ([0.3, -0.2, 0.5, -0.4], [30.0, -10.0], (1.0, 1.0)),
        ([-0.2, 0.4, -0.3, 0.2], [-30.0, 20.0], (0.5, 1.0)),
    ],
)
def test_sqp_reaches_the_ipopt_and_bobyqa_optimum(arm_predictor, x, ref_deg, params):
    arm = RobotArm2DOF()
    x = np.asarray(x)
    u0 = arm.holding_torque(x[0], x[1])
    sqp, sqp_default, ipopt, bobyqa = solve_all(
        arm_predictor,
        [
            Sqp(SqpSettings(xtol=1e-9, ftol_rel=0.0, model_tol=0.0)),
            Sqp(),
            Ipopt(IpoptSettings(tol=1e-12)),
            Bobyqa(BobyqaSettings(max_evals=3000, ftol_rel=1e-12, xtol_abs=1e-7)),
        ],
        x,
        np.deg2rad(ref_deg),
        u0,
        params,
    )
    assert sqp.success and ipopt.success and sqp_default.success
    assert sqp.cost == pytest.approx(ipopt.cost, rel=1e-8)
    np.testing.assert_allclose(sqp.plan, ipopt.plan, atol=1e-4)
    # the fast defaults (model_tol) may stop after one step from a cold start, within
    # about model_tol of the optimal cost
    assert ipopt.cost * (1 - 1e-9) <= sqp_default.cost <= ipopt.cost * (1 + 1e-2)
    np.testing.assert_allclose(sqp_default.u, ipopt.u, atol=0.5)
    assert abs(bobyqa.cost - sqp.cost) <= 1e-4 * sqp.cost
    np.testing.assert_allclose(bobyqa.u, sqp.u, atol=0.05)


def test_sqp_from_residuals_only(toy_predictor):
    """Without the NMPC's structure-aware function, it differentiates the residuals itself."""
    s = table2(horizon=5, control_horizon=2, torque_min=(-5, -5), torque_max=(5, 5))
    nmpc = NMPC(toy_predictor, Bobyqa(), s)
    sqp = Sqp(SqpSettings(xtol=1e-9, ftol_rel=0.0, model_tol=0.0))
    generic = sqp.setup(nmpc.problem({"residuals"}))
    structured = NMPC(toy_predictor, sqp, s).build()
    assert structured.solver_.problem.gauss_newton is not None
    packed = nmpc.pack([0.1, -0.1, 0.0, 0.2], [1.0, -1.0], [0.0, 0.0], np.full((5, 2), 0.4), [1, 1])
    a = generic.solve(packed, np.zeros(nmpc.n_z))
    b = structured.solver_.solve(packed, np.zeros(nmpc.n_z))
    # both stop at the same kink of the torque saturation (see the next test)
    assert (a.success, a.status) == (b.success, b.status)
    assert a.cost == pytest.approx(b.cost, rel=1e-10)
    np.testing.assert_allclose(a.z, b.z, atol=1e-6)


def test_sqp_reports_a_line_search_that_fails_off_the_optimum_as_failure(toy_predictor):
    """At a kink of the torque saturation the Gauss-Newton step promises a decrease that
    no step length gives: that is a failure (BOBYQA finds a much lower cost from there)."""
    s = table2(horizon=5, control_horizon=2, torque_min=(-5, -5), torque_max=(5, 5))
    nmpc = NMPC(toy_predictor, Sqp(SqpSettings(xtol=1e-9, ftol_rel=0.0, model_tol=0.0)), s)
    nmpc.build()
    packed = nmpc.pack([0.1, -0.1, 0.0, 0.2], [1.0, -1.0], [0.0, 0.0], np.full((5, 2), 0.4), [1, 1])
    result = nmpc.solver_.solve(packed, np.zeros(nmpc.n_z))
    assert not result.success and result.status == "line search failed (no decrease)"
    bobyqa = NMPC(toy_predictor, Bobyqa(BobyqaSettings(ftol_rel=1e-12, max_evals=5000)), s).build()
    better = bobyqa.solver_.solve(packed, result.z)
    assert better.cost < result.cost - 10.0


def atan_problem() -> Problem:
    """J(z) = atan(z)^2: Newton on atan overshoots past |z| = 1.3917 (its 2-cycle)."""
    z, p = ca.SX.sym("z"), ca.SX.sym("P")
    r = ca.atan(z) * p
    return Problem(
        cost=ca.Function("J", [z, p], [r**2]),
        lower=np.array([-10.0]),
        upper=np.array([10.0]),
        residuals=ca.Function("r", [z, p], [r]),
    )


def test_sqp_line_search_never_accepts_a_cost_increase():
    """From z0 = 1.39183 the full Gauss-Newton step lands at -1.39197, where the cost is
    higher by 1e-4 of J(z0): less than the Armijo margin 1e-4 * 2 |g'd| = 2e-4 J(z0), so
    only the condition's sign keeps the step out; half a step lands near the optimum 0.

    Bug this catches: ``trial <= cost + 1e-4 * alpha * 2 * slope`` changed to
    ``trial <= cost - 1e-4 * alpha * 2 * slope`` in ``SqpSolver.solve``: the step
    is taken and the solve reports ``ftol_reached`` at a higher cost than its start.
    """
    z0, params = np.array([1.39183]), np.array([1.0])
    solver = Sqp(SqpSettings(compile=False, model_tol=0.0)).setup(atan_problem())
    start = solver.evaluate(params, z0)
    full = solver.evaluate(params, z0 - np.arctan(z0) * (1 + z0**2))  # Newton step on atan
    assert start < full < start * (1 + 2e-4)  # the crafted case: a small increase
    result = solver.solve(params, z0)
    assert result.success and result.cost < 1e-12 and abs(result.z[0]) < 1e-6


class NanForPositiveTau1(Predictor):
    """The toy double integrator, NaN wherever tau1 > 0: a predictor with a NaN region."""

    state_labels = ("th1", "th2", "dth1", "dth2")
    input_labels = ("tau1", "tau2")

    def expression(self, x, u, p):
        nxt = ca.vertcat(x[:2] + self.dt * x[2:], x[2:] + self.dt * p * u)
        return ca.if_else(u[0] > 0, ca.DM.nan(4), nxt)


def test_sqp_line_search_on_a_nan_step_is_a_failure():
    """The step raises tau1 into the NaN region at every step length: a failure, at z0."""
    nmpc = NMPC(NanForPositiveTau1(dt=0.1), Sqp(), table2(horizon=3, control_horizon=1)).build()
    packed = nmpc.pack([0.0, 0.0, 0.0, 0.0], [0.0, 0.0], [0.0, 0.0], np.full((3, 2), 0.5), [1, 1])
    result = nmpc.solver_.solve(packed, np.zeros(nmpc.n_z))
    assert not result.success and result.status == "line search failed (non-finite cost)"
    np.testing.assert_array_equal(result.z, np.zeros(nmpc.n_z))  # the start, never a NaN point
    assert np.isfinite(result.cost)


def test_sqp_needs_residuals(toy_predictor):
    cost = NMPC(toy_predictor, Bobyqa(), table2(horizon=2, control_horizon=1)).cost_function
    with pytest.raises(ValueError) as error:
        Sqp().setup(Problem(cost, -np.ones(2), np.ones(2)))
    assert str(error.value) == (
        "the sqp optimizer needs the cost's residuals (Problem.residuals or "
        "Problem.gauss_newton, given by the NMPC); got none"
    )


def test_sqp_respects_the_move_bounds(toy_predictor):
    s = table2(horizon=4, control_horizon=2, move_max=(0.5, 0.5))
    nmpc = NMPC(toy_predictor, Sqp(), s)
    nmpc.reset(np.zeros(4))
    nmpc.observe(np.zeros(4))
    solution = nmpc.solve(np.zeros(4), np.full((5, 2), 1.0), np.ones(2))
    assert solution.success
    # the plan holds torques from u_prev = 0; its moves are the differences
    moves = np.diff(np.vstack([np.zeros(2), solution.plan.reshape(-1, 2)]), axis=0)
    assert np.all(np.abs(moves) <= 0.5 + 1e-12)
    assert np.any(np.isclose(np.abs(moves), 0.5))  # a far reference: bounds active


@pytest.mark.parametrize(
    "data, message",
    [
        ({"controller": {"sqp": {"max_iter": 0}}}, "controller.sqp.max_iter: must be >= 1"),
        ({"controller": {"sqp": {"xtol": 0.0}}}, "controller.sqp.xtol: must be > 0"),
        ({"controller": {"sqp": {"model_tol": -1.0}}}, "controller.sqp.model_tol: must be >= 0"),
        ({"controller": {"optimizer": "sqpp"}}, "controller.optimizer"),
    ],
)
def test_sqp_config_errors_name_the_key(data, message):
    with pytest.raises(ConfigError, match=message):
        ExperimentConfig.from_dict(data)


def test_config_selects_sqp():
    config = ExperimentConfig.from_dict(
        {"controller": {"optimizer": "sqp", "sqp": {"max_iter": 7, "compile": False}}}
    )
    optimizer = build_stack(config, build_plant(config.plant, config.faults)).optimizer
    assert isinstance(optimizer, Sqp) and optimizer.name == "sqp"
    assert optimizer.settings == SqpSettings(max_iter=7, compile=False)
    assert ExperimentConfig().controller.sqp == SqpSettings()


def test_paper_command_accepts_sqp():
    import argparse

    from toolbox.paper import OPTIMIZERS, add_subcommands

    parser = argparse.ArgumentParser()
    add_subcommands(parser.add_subparsers())
    assert parser.parse_args(["paper", "--optimizer", "sqp"]).optimizer == "sqp"
    assert OPTIMIZERS == ("bobyqa", "ipopt")  # compared with, unchanged


@pytest.fixture
def compiling(monkeypatch, tmp_path):
    monkeypatch.setenv("FTNMPC_COMPILE", "1")
    monkeypatch.setenv("FTNMPC_CACHE", str(tmp_path / "cache"))


def test_sqp_without_compiler_falls_back_to_the_vm(compiling, toy_predictor, monkeypatch, caplog):
    monkeypatch.setattr(codegen.shutil, "which", lambda name: None)
    s = table2(horizon=4, control_horizon=2)
    with caplog.at_level(logging.WARNING, logger="toolbox.controllers.codegen"):
        nmpc = NMPC(toy_predictor, Sqp(), s).build()
    assert "no C compiler" in caplog.text
    assert not nmpc.solver_.gauss_newton_function_.is_a("External")
    nmpc.reset(np.zeros(4))
    u, solution = nmpc.step(np.zeros(4), np.full((5, 2), 0.1))
    assert solution.success and np.all(np.isfinite(u))


@needs_compiler
def test_sqp_compiled_matches_the_vm(compiling, toy_predictor):
    s = table2(horizon=6, control_horizon=3)
    compiled = NMPC(toy_predictor, Sqp(), s).build()
    vm = NMPC(toy_predictor, Sqp(SqpSettings(compile=False)), s).build()
    assert compiled.solver_.gauss_newton_function_.is_a("External")
    assert compiled.solver_.cost_function_.is_a("External")
    packed = vm.pack([0.2, -0.1, 0.0, 0.1], [3.0, -2.0], [0.0, 0.01], np.full((6, 2), 0.5), [1, 1])
    a = compiled.solver_.solve(packed, np.zeros(6))
    b = vm.solver_.solve(packed, np.zeros(6))
    assert a.n_evals == b.n_evals
    assert a.cost == pytest.approx(b.cost, rel=1e-12)
    np.testing.assert_allclose(a.z, b.z, atol=1e-10)


@pytest.mark.parametrize("compile_", [False, pytest.param(True, marks=needs_compiler)])
def test_adaptive_replay_matches_a_numpy_replay(compiling, toy_predictor, rng, compile_):
    from toolbox.controllers import AdaptiveSettings

    s = table2(horizon=3, control_horizon=1)
    adaptive = Adaptive(
        NMPC(toy_predictor, Bobyqa(), s), AdaptiveSettings(actuators=(0, 1), compile=compile_)
    )
    adaptive.build()
    search = adaptive.diagnoser
    assert adaptive.diagnoser.replay_function_.is_a("External") == compile_
    n = adaptive.settings.n_samples
    search._x_hist[:] = rng.normal(size=(n + 1, 4))
    search._u_hist[:] = rng.normal(size=(n, 2))
    search.gains[:] = [0.6, 1.95]
    search._dg[:] = [0.1, 0.2]  # the second actuator's upper neighbour is clipped
    base = np.array([0.9, 1.1])
    got = search._replay(base)
    expected = []
    for column in search.candidates(base).T:
        states = toy_predictor.simulate(search._x_hist[0], search._u_hist, column)
        expected.append(np.sum((states[1:, :2] - search._x_hist[1:, :2]) ** 2))
    np.testing.assert_allclose(got, expected, rtol=1e-12)


@pytest.mark.parametrize(
    "settings",
    [
        IpoptSettings(compile=False, warm_start=False),
        IpoptSettings(compile=True, warm_start=False),
        IpoptSettings(compile=True, warm_start=True),
    ],
)
def test_ipopt_variants_reach_the_sqp_optimum(toy_predictor, settings):
    """Structure-aware derivatives and the warm start change the path, not the optimum."""
    s = table2(horizon=6, control_horizon=3)  # torques far from saturation: smooth
    ipopt = NMPC(toy_predictor, Ipopt(settings), s).build()
    sqp = NMPC(toy_predictor, Sqp(SqpSettings(xtol=1e-9, ftol_rel=0.0, model_tol=0.0)), s).build()
    packed = sqp.pack([0.2, -0.1, 0.0, 0.1], [1.0, -2.0], [0.0, 0.01], np.full((6, 2), 0.5), [1, 1])
    z0 = np.full(sqp.n_z, 0.1)
    a, b = ipopt.solver_.solve(packed, z0), sqp.solver_.solve(packed, z0)
    assert a.success and b.success
    assert a.cost == pytest.approx(b.cost, rel=1e-7)
    np.testing.assert_allclose(a.z, b.z, atol=1e-4)


@needs_compiler
def test_ipopt_uses_the_compiled_gauss_newton_function(compiling, toy_predictor):
    nmpc = NMPC(toy_predictor, Ipopt(), table2(horizon=4, control_horizon=2)).build()
    assert all(f.is_a("External") for f in nmpc.solver_.functions_)
    nmpc.reset(np.zeros(4))
    u, solution = nmpc.step(np.zeros(4), np.full((5, 2), 0.1))
    assert solution.success and np.all(np.isfinite(u))


def test_predictor_step_buffer_matches_the_function_and_pickles(toy_predictor, rng):
    import pickle

    for _ in range(3):
        x, u, p = rng.normal(size=4), rng.normal(size=2), rng.uniform(0.5, 1, 2)
        expected = np.asarray(toy_predictor.function(x, u, p)).ravel()
        first = toy_predictor.step(x, u, p)
        np.testing.assert_allclose(first, expected, rtol=1e-14)
        toy_predictor.step(x + 1, u, p)  # the returned array is a copy, not the buffer
        np.testing.assert_allclose(first, expected, rtol=1e-14)
    clone = pickle.loads(pickle.dumps(toy_predictor))
    np.testing.assert_allclose(clone.step(x, u, p), toy_predictor.step(x, u, p), rtol=1e-14)


def test_an_exact_step_onto_a_bound_is_model_converged():
    """The target (9, 1) is past the bound z_0 <= 5: the box QP's step lands on (5, 1),
    and the Gauss-Newton model of a linear residual predicted its decrease exactly."""
    solver = Sqp(SqpSettings(compile=False)).setup(box_least_squares())
    result = solver.solve(np.array([9.0, 1.0]), np.zeros(2))
    assert (result.success, result.status, result.n_evals) == (True, "model_converged", 1)
    np.testing.assert_allclose(result.z, [5.0, 1.0], atol=1e-12)
    assert result.cost == pytest.approx(16.0)


def test_the_iteration_cap_and_the_non_finite_ends_are_named():
    atan = Sqp(SqpSettings(compile=False, max_iter=1)).setup(atan_problem())
    capped = atan.solve(np.array([1.0]), np.array([3.0]))
    assert (capped.success, capped.status, capped.n_evals) == (False, "max_iter_reached", 1)
    nan_start = Sqp(SqpSettings(compile=False)).setup(box_least_squares(nan_above=0.5))
    result = nan_start.solve(np.array([0.0, 0.0]), np.array([1.0, 0.0]))
    assert (result.success, result.status) == (False, "non-finite cost")
    z, p = ca.SX.sym("z"), ca.SX.sym("P")
    steep = Problem(  # a finite cost whose Gauss-Newton step is infinite
        cost=ca.Function("J", [z, p], [z**2]),
        lower=np.array([-1.0]),
        upper=np.array([1.0]),
        gauss_newton=ca.Function("gn", [z, p], [z**2, z, ca.SX(1.0), ca.SX(ca.inf)]),
    )
    step = Sqp(SqpSettings(compile=False)).setup(steep).solve(np.array([0.0]), np.array([0.5]))
    assert (step.success, step.status) == (False, "non-finite step")


def test_a_step_below_xtol_ends_the_solve_whether_or_not_it_decreases():
    """From the 2-cycle point of atan the full step goes slightly uphill: with a large
    xtol that step is too small to search along, and the start stands; from 0.1 the
    small step is taken and ends the solve."""
    made = Sqp(SqpSettings(compile=False, xtol=10.0, model_tol=0.0)).setup(atan_problem())
    stuck = made.solve(np.array([1.0]), np.array([1.39183]))
    assert (stuck.success, stuck.status, stuck.n_evals) == (True, "xtol_reached", 1)
    np.testing.assert_array_equal(stuck.z, [1.39183])
    taken = made.solve(np.array([1.0]), np.array([0.1]))
    assert (taken.success, taken.status, taken.n_evals) == (True, "xtol_reached", 1)
    assert abs(taken.z[0]) < 1e-3


def test_a_start_at_a_zero_residual_is_stationary():
    solver = Sqp(SqpSettings(compile=False)).setup(box_least_squares())
    start = time.perf_counter()
    result = solver.solve(np.array([1.0, -2.0]), np.array([1.0, -2.0]))
    wall = time.perf_counter() - start
    assert (result.success, result.status, result.n_evals) == (True, "stationary", 1)
    assert 0 < result.solve_time <= wall


def test_a_cost_decrease_below_ftol_rel_of_the_cost_before_it_ends_the_solve():
    """r = (z^2, 30.62): the step from z = 1 to 0.5 lowers the cost from 938.5 by 0.9375,
    below ftol_rel = 1e-3 of the cost before the step (0.9385), though not of the cost
    after it less the decrease (0.9366)."""
    z, p = ca.SX.sym("z"), ca.SX.sym("P")
    r = ca.vertcat(z**2 - p, np.sqrt(937.5))
    problem = Problem(
        cost=ca.Function("J", [z, p], [ca.sumsqr(r)]),
        lower=np.array([-10.0]),
        upper=np.array([10.0]),
        residuals=ca.Function("r", [z, p], [r]),
    )
    made = Sqp(SqpSettings(compile=False, ftol_rel=1e-3, model_tol=0.0)).setup(problem)
    result = made.solve(np.array([0.0]), np.array([1.0]))
    assert (result.success, result.status, result.n_evals) == (True, "ftol_reached", 1)
    assert result.z[0] == pytest.approx(0.5) and result.cost == pytest.approx(937.5625)
