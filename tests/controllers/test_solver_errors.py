"""Only an expected numerical failure becomes a solver status; a bug raises, naming the solver."""

import casadi as ca
import numpy as np
import pytest

from toolbox.controllers.optimizers import Bobyqa, BobyqaSettings, Ipopt, IpoptSettings, Problem


def quadratic() -> Problem:
    z, p = ca.MX.sym("z", 2), ca.MX.sym("p", 1)
    return Problem(ca.Function("cost", [z, p], [ca.sumsqr(z - p)]), -np.ones(2), np.ones(2))


def test_bobyqa_raises_when_its_cost_raises():
    solver = Bobyqa(BobyqaSettings(compile=False)).setup(quadratic())
    assert solver.solve(np.array([0.3]), np.zeros(2)).success

    def broken():
        raise ValueError("a bug in the cost")

    solver._eval = broken
    with pytest.raises(RuntimeError, match="bobyqa: the cost raised ValueError"):
        solver.solve(np.array([0.3]), np.zeros(2))


def test_bobyqa_reports_a_non_finite_cost_as_a_status():
    z, p = ca.MX.sym("z", 2), ca.MX.sym("p", 1)
    nan = Problem(ca.Function("cost", [z, p], [ca.sumsqr(z) * np.nan]), -np.ones(2), np.ones(2))
    result = Bobyqa(BobyqaSettings(compile=False)).setup(nan).solve(np.array([0.3]), np.zeros(2))
    assert not result.success and result.status == "non-finite cost"


def test_ipopt_raises_on_a_wrong_shape_and_names_itself():
    solver = Ipopt(IpoptSettings(compile=False, hessian="exact")).setup(quadratic())
    assert solver.solve(np.array([0.3]), np.zeros(2)).success
    with pytest.raises(RuntimeError, match="^ipopt: "):
        solver.solve(np.array([0.3, 0.1, 0.2]), np.zeros(2))  # three parameters for one
