"""BOBYQA (``bobyqa``) on small crafted problems: what a solve reports, its initial step,
the deadline, non-finite costs and NLopt's own failures."""

import logging
import math
import time

import nlopt
import numpy as np
import pytest

from tests.conftest import box_least_squares
from toolbox.controllers.optimizers.bobyqa import NON_FINITE_PENALTY, Bobyqa, BobyqaSettings


def solver(nan_above: float = math.inf, **settings):
    options = {"compile": False, "ftol_rel": 1e-12, "xtol_abs": 1e-8, **settings}
    return Bobyqa(BobyqaSettings(**options)).setup(box_least_squares(nan_above))


TARGET = np.array([1.0, -2.0])


def test_a_solve_reaches_the_minimum_and_reports_nlopts_reason():
    result = solver().solve(TARGET, np.zeros(2))
    assert result.success and result.status in ("ftol_reached", "xtol_reached")
    assert not result.timed_out and result.n_evals > 2 and result.n_non_finite == 0
    np.testing.assert_allclose(result.z, TARGET, atol=1e-4)
    assert result.cost == pytest.approx(0.0, abs=1e-8) and result.solve_time > 0


def test_the_initial_step_is_the_settings_and_zero_leaves_nlopts_own():
    assert list(solver()._opt.get_initial_step(np.zeros(2))) == [0.3, 0.3]
    assert list(solver(initial_step=2.0)._opt.get_initial_step(np.zeros(2))) == [2.0, 2.0]
    result = solver(initial_step=0.0).solve(TARGET, np.zeros(2))
    assert result.success, result.status


def test_a_passed_deadline_evaluates_the_clipped_guess_only():
    result = solver().solve(TARGET, np.array([9.0, 0.0]), deadline=time.perf_counter() - 1.0)
    assert (result.status, result.success, result.timed_out) == ("deadline_reached", False, True)
    assert result.n_evals == 1
    np.testing.assert_array_equal(result.z, [5.0, 0.0])
    assert result.cost == pytest.approx(16.0 + 4.0)


def test_a_deadline_still_ahead_lets_the_solve_run():
    result = solver().solve(TARGET, np.zeros(2), deadline=time.perf_counter() + 0.5)
    assert result.success and result.status != "deadline_reached" and not result.timed_out


def test_non_finite_costs_are_counted_and_never_the_answer():
    result = solver(nan_above=0.5).solve(TARGET, np.zeros(2))  # the minimum is in the NaN region
    assert result.n_non_finite >= 2
    assert result.z[0] <= 0.5 and math.isfinite(result.cost)


def test_a_non_finite_cost_is_given_to_nlopt_as_a_penalty_above_the_best_cost():
    made = solver(nan_above=0.5)
    made._p[:] = TARGET
    made._best_cost = 0.0
    assert made._objective(np.array([1.0, 0.0]), None) == NON_FINITE_PENALTY
    made._best_cost = -1e8  # a penalty at least 1000 times the best cost's size
    assert made._objective(np.array([1.0, 0.0]), None) == 1e3 * (1 + 1e8)
    assert made._non_finite == 2


def test_an_nlopt_failure_keeps_the_best_point_and_names_the_error(monkeypatch, caplog):
    made = solver()

    def round_off(z0):
        made._objective(np.array([0.5, -1.0]), None)  # one point evaluated, then NLopt gives up
        raise nlopt.RoundoffLimited("round-off limited")

    monkeypatch.setattr(made._opt, "optimize", round_off)
    with caplog.at_level(logging.DEBUG, logger="toolbox.controllers.optimizers.bobyqa"):
        result = made.solve(TARGET, np.zeros(2))
    assert (result.success, result.status) == (False, "error: RoundoffLimited round-off limited")
    np.testing.assert_array_equal(result.z, [0.5, -1.0])
    assert result.cost == pytest.approx(0.25 + 1.0)
    assert "BOBYQA failed: round-off limited" in caplog.messages


def test_nothing_finite_evaluated_is_a_non_finite_failure():
    result = solver(nan_above=-10.0).solve(TARGET, np.zeros(2))
    assert (result.success, result.status) == (False, "non-finite cost")
    assert math.isnan(result.cost) and result.n_non_finite == result.n_evals > 0
