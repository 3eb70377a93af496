"""IPOPT (``ipopt``): the Gauss-Newton Hessian it is given on each path, and its errors."""

import dataclasses
import logging

import casadi as ca
import numpy as np
import pytest

from toolbox.controllers import NMPC, Ipopt
from toolbox.controllers.nmpc import PositionLimits
from toolbox.controllers.optimizers import ipopt
from toolbox.controllers.optimizers.ipopt import IpoptSettings
from toolbox.models import RobotArm2DOF
from toolbox.predictors import AnalyticPredictor
from toolbox.presets import PRESETS

SHORT = dataclasses.replace(PRESETS["table2"], horizon=6, control_horizon=2)
LIMITED = dataclasses.replace(
    SHORT, joint_limits=PositionLimits(lower_deg=(-90.0, -90.0), upper_deg=(20.0, 90.0))
)


@pytest.fixture
def nlpsol_options(monkeypatch):
    """The options of every nlpsol built (the real one is built too); compile off."""
    seen, real = [], ca.nlpsol

    def record(name, plugin, nlp, options):
        seen.append(options)
        return real(name, plugin, nlp, options)

    monkeypatch.setattr(ca, "nlpsol", record)
    monkeypatch.setattr(ipopt, "compile_function", lambda f, **kwargs: f)
    return seen


def bound(settings: IpoptSettings, nmpc_settings=SHORT):
    nmpc = NMPC(AnalyticPredictor(RobotArm2DOF()), Ipopt(settings), nmpc_settings)
    nmpc.reset(np.zeros(4), u0=np.zeros(2))
    return nmpc


def residual_jacobian(problem, z, p):
    zs, ps = ca.SX.sym("z", problem.n_z), ca.SX.sym("p", problem.n_p)
    jac = ca.Function("residual_jacobian", [zs, ps], [ca.jacobian(problem.residuals(zs, ps), zs)])
    return np.asarray(jac(z, p))


def packed(nmpc, rng):
    refs = rng.uniform(-1, 1, (SHORT.horizon, 2))
    x = rng.uniform(-1, 1, 4)
    return nmpc.pack(x, rng.uniform(-5, 5, 2), np.zeros(2), refs, np.array([1.0, 0.8]))


@pytest.mark.parametrize("compile_", [True, False])
def test_the_gauss_newton_hessian_is_2_lam_f_d_transpose_d(nlpsol_options, rng, compile_):
    nmpc = bound(IpoptSettings(compile=compile_))
    problem = nmpc.problem()
    (options,) = nlpsol_options
    z, p = rng.uniform(-10, 10, problem.n_z), packed(nmpc, rng)
    d = residual_jacobian(problem, z, p)
    hessian = np.asarray(options["hess_lag"](z, p, 0.7, []))
    np.testing.assert_allclose(hessian, np.triu(0.7 * 2 * d.T @ d), rtol=1e-10, atol=1e-10)
    if compile_:  # the compiled path also gives the gradient 2 D'r
        r = np.asarray(problem.residuals(z, p)).ravel()
        value, gradient = (np.asarray(v).ravel() for v in options["grad_f"](z, p))
        assert value.item() == pytest.approx(r @ r, rel=1e-12)
        np.testing.assert_allclose(gradient, 2 * d.T @ r, rtol=1e-10, atol=1e-10)
    assert options["ipopt"]["hessian_approximation"] == "exact"  # the one given


def test_with_soft_limits_the_hessian_adds_2_l2_on_the_slacks(nlpsol_options, rng):
    nmpc = bound(IpoptSettings(compile=False), LIMITED)
    problem = nmpc.problem()
    soft = problem.inequalities
    (options,) = nlpsol_options
    z, p = rng.uniform(-10, 10, problem.n_z), packed(nmpc, rng)
    x = np.concatenate([z, rng.uniform(0, 1, soft.n_g)])
    d = residual_jacobian(problem, z, p)
    lam_g = rng.uniform(0, 1, soft.n_g)  # the constraints' curvature is left out
    hessian = np.asarray(options["hess_lag"](x, p, 0.7, lam_g))
    expected = 0.7 * np.block(
        [
            [2 * d.T @ d, np.zeros((problem.n_z, soft.n_g))],
            [np.zeros((soft.n_g, problem.n_z)), 2 * soft.l2 * np.eye(soft.n_g)],
        ]
    )
    np.testing.assert_allclose(hessian, np.triu(expected), rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("nmpc_settings", [SHORT, LIMITED], ids=["plain", "limits"])
def test_the_exact_hessian_is_ipopts_own(nlpsol_options, nmpc_settings):
    bound(IpoptSettings(hessian="exact", compile=False), nmpc_settings)
    (options,) = nlpsol_options
    assert "hess_lag" not in options


def test_a_numerical_failure_is_a_failed_solve_and_any_other_error_raises(caplog):
    nmpc = bound(IpoptSettings(compile=False))
    solver, p = nmpc.solver_, np.zeros(nmpc.problem().n_p)

    def failing(message):
        def call(**kwargs):
            raise RuntimeError(message)

        return call

    solver._solver = failing("Error in Function::call: NaN detected for output f")
    z0 = np.full(nmpc.n_z, 1e6)  # beyond the move bounds: the answer is the clipped guess
    with caplog.at_level(logging.DEBUG, logger="toolbox.controllers.optimizers.ipopt"):
        result = solver.solve(p, z0)
    np.testing.assert_array_equal(result.z, np.clip(z0, solver._lb, solver._ub))
    assert (result.success, result.n_evals) == (False, 0) and np.isnan(result.cost)
    assert result.status == "error: Error in Function::call: NaN detected for output f"
    assert result.solve_time > 0
    assert "IPOPT failed: Error in Function::call: NaN detected for output f" in caplog.messages
    solver._solver = failing("dimension mismatch")
    with pytest.raises(RuntimeError) as error:
        solver.solve(p, np.zeros(nmpc.n_z))
    assert str(error.value) == "ipopt: dimension mismatch"


def test_a_solve_reports_ipopts_status_and_its_iterations(rng):
    nmpc = bound(IpoptSettings(compile=False))
    p = packed(nmpc, rng)
    result = nmpc.solver_.solve(p, np.zeros(nmpc.n_z))
    stats = nmpc.solver_._solver.stats()
    assert result.success and result.status == "Solve_Succeeded" and not result.timed_out
    assert result.n_evals == stats["iter_count"] > 0 and result.solve_time > 0
    assert result.cost == pytest.approx(nmpc.solver_.evaluate(p, result.z), rel=1e-9)


def test_an_answer_on_its_move_bounds_is_within_them_and_costs_what_is_reported():
    """IPOPT relaxes its bounds by 1e-8 (bound_relax_factor): a far reference drives the
    moves onto their bounds, and the answer is clipped into them with the cost of the
    clipped moves."""
    nmpc = bound(IpoptSettings(compile=False))
    refs = np.tile(np.deg2rad([90.0, -90.0]), (SHORT.horizon, 1))
    params = nmpc.pack(np.zeros(4), np.zeros(2), np.zeros(2), refs, np.ones(2))
    problem, solver = nmpc.solver_.problem, nmpc.solver_
    result = solver.solve(params, np.zeros(nmpc.n_z))
    assert result.success
    assert np.isclose(np.abs(result.z), problem.upper, rtol=1e-6).any()  # on its bounds
    assert np.all(result.z >= problem.lower) and np.all(result.z <= problem.upper)
    assert result.cost == pytest.approx(solver.evaluate(params, result.z), rel=1e-12)
