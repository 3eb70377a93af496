"""The SQP on problems with soft inequalities (SoftSqpSolver), on small crafted problems."""

import time

import casadi as ca
import numpy as np
import pytest

from toolbox.controllers.optimizers import Problem, SoftInequalities, SqpSettings
from toolbox.controllers.optimizers.sqp import SoftSqpSolver, Sqp


def soft_problem(residual, inequality, lower, upper) -> Problem:
    """min |r(z, P)|^2 + 10 sum(max(g, 0)) + sum(max(g, 0)^2) within the bounds, g(z, P)
    soft; r, g: SX expressions of z and P (the QP plugin needs the slacks' l2 > 0)."""
    n = len(lower)
    z, p = ca.SX.sym("z", n), ca.SX.sym("P", n)
    r, g = residual(z, p), inequality(z, p)
    return Problem(
        cost=ca.Function("J", [z, p], [ca.sumsqr(r)]),
        lower=np.asarray(lower, float),
        upper=np.asarray(upper, float),
        residuals=ca.Function("r", [z, p], [r]),
        inequalities=SoftInequalities(ca.Function("g", [z, p], [g]), 10.0, 1.0),
    )


def solver(problem, **settings) -> SoftSqpSolver:
    made = Sqp(SqpSettings(compile=False, **settings)).setup(problem)
    assert isinstance(made, SoftSqpSolver)
    return made


#: z (2,) to the target P, z0 <= 1 (soft), within [-5, 5]
LINEAR = dict(
    residual=lambda z, p: z - p, inequality=lambda z, p: z[0] - 1, lower=[-5, -5], upper=[5, 5]
)
#: J = atan(z)^2 with a far, inactive limit z <= 100: Newton overshoots from |z| > 1.39
ATAN = dict(
    residual=lambda z, p: ca.atan(z) * p, inequality=lambda z, p: z - 100, lower=[-10], upper=[10]
)


def test_it_reaches_the_constrained_optimum_from_a_start_outside_the_bounds():
    result = solver(soft_problem(**LINEAR)).solve(np.array([3.0, -6.0]), np.array([-9.0, 9.0]))
    # the soft limit holds z0 at 1, the lower bound z1 at -5
    np.testing.assert_allclose(result.z, [1.0, -5.0], atol=1e-8)
    assert result.success and result.cost == pytest.approx(4.0 + 1.0)
    assert result.n_evals >= 1 and result.solve_time > 0
    assert not result.timed_out


def test_the_line_search_backtracks_an_overshooting_step():
    params, z0 = np.array([1.0]), np.array([3.0])
    made = solver(soft_problem(**ATAN), xtol=1e-10)
    full = made.evaluate(params, z0 - np.arctan(z0) * (1 + z0**2))
    assert full > made.evaluate(params, z0)  # the full Gauss-Newton step goes uphill
    result = made.solve(params, z0)
    assert result.success and abs(result.z[0]) < 1e-6 and result.cost < 1e-12


def test_a_line_search_that_finds_only_non_finite_merits_fails_at_the_start():
    """The merit is NaN past z = 0.5 and the target is 2: every trial step is NaN."""
    problem = soft_problem(
        residual=lambda z, p: ca.if_else(z > 0.5, ca.DM.nan(1), z - p),
        inequality=lambda z, p: z - 100,
        lower=[-10],
        upper=[10],
    )
    result = solver(problem).solve(np.array([2.0]), np.array([0.5]))
    assert not result.success and result.status == "line search failed"
    np.testing.assert_array_equal(result.z, [0.5])
    assert result.cost == pytest.approx(2.25)


def test_a_passed_deadline_returns_the_start_within_the_bounds_after_no_iteration():
    result = solver(soft_problem(**LINEAR)).solve(
        np.array([3.0, 0.0]), np.array([-9.0, 0.0]), deadline=time.perf_counter() - 1.0
    )
    assert (result.status, result.timed_out, result.n_evals) == ("deadline_reached", True, 0)
    assert not result.success
    np.testing.assert_array_equal(result.z, [-5.0, 0.0])  # z0 clipped to the bounds


def test_the_iteration_cap_is_reported_with_its_count():
    result = solver(soft_problem(**ATAN), max_iter=1).solve(np.array([1.0]), np.array([3.0]))
    assert (result.success, result.status, result.n_evals) == (False, "max_iter_reached", 1)
    assert 0 < abs(result.z[0]) < 3.0  # one step, downhill


def test_a_start_at_a_zero_merit_optimum_is_stationary():
    result = solver(soft_problem(**LINEAR)).solve(np.array([0.5, 0.5]), np.array([0.5, 0.5]))
    assert (result.success, result.status, result.n_evals) == (True, "stationary", 1)
    np.testing.assert_array_equal(result.z, [0.5, 0.5])


def test_a_merit_decrease_below_ftol_rel_of_the_merit_ends_the_solve():
    """r = (z^2, 31.13): from z = 1 the Gauss-Newton step to 0.5 predicts a decrease of 1
    and gives 0.9375; with ftol_rel = 1e-3 of the merit 970 (0.97) between the two, the
    step is not stationary but its decrease ends the solve (``ftol_reached``)."""
    problem = soft_problem(
        residual=lambda z, p: ca.vertcat(z**2 - p, np.sqrt(969.0)),
        inequality=lambda z, p: z - 100,
        lower=[-10],
        upper=[10],
    )
    result = solver(problem, ftol_rel=1e-3).solve(np.array([0.0]), np.array([1.0]))
    assert (result.success, result.status, result.n_evals) == (True, "ftol_reached", 1)
    assert result.z[0] == pytest.approx(0.5, abs=1e-9)
    assert result.cost == pytest.approx(969.0625)
