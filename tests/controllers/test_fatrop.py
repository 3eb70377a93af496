"""FATROP (``fatrop``) on the paper arm's NMPC problem: what a solve reports, warm starts,
the deadline, a failing solve, the soft joint limits."""

import dataclasses
import logging
import time

import numpy as np
import pytest

from toolbox.controllers import NMPC, Fatrop, FatropSettings, Sqp
from toolbox.controllers.nmpc import PositionLimits
from toolbox.models import RobotArm2DOF
from toolbox.predictors import AnalyticPredictor
from toolbox.presets import PRESETS

SHORT = dataclasses.replace(PRESETS["table2"], horizon=8, control_horizon=3)
X = np.array([0.3, -0.2, 0.5, -0.4])
REF = np.deg2rad([40.0, -30.0])


@pytest.fixture(scope="module")
def arm():
    return RobotArm2DOF()


def bound(arm, settings=None, nmpc_settings=SHORT):
    """An NMPC on FATROP after reset, and the packed P of one step from X to REF."""
    nmpc = NMPC(AnalyticPredictor(arm), Fatrop(settings or FatropSettings()), nmpc_settings)
    u0 = arm.holding_torque(X[0], X[1])
    nmpc.reset(X, u0=u0)
    return nmpc, nmpc.pack(X, u0, np.zeros(2), np.tile(REF, (SHORT.horizon, 1)), np.ones(2))


@pytest.fixture(scope="module")
def optimum(arm):
    nmpc, packed = bound(arm)
    return nmpc.solver_.solve(packed, np.zeros(nmpc.n_z))


def test_a_solve_reports_fatrops_status_its_iterations_and_its_time(arm, optimum):
    nmpc, packed = bound(arm)
    start = time.perf_counter()
    result = nmpc.solver_.solve(packed, np.zeros(nmpc.n_z))
    wall = time.perf_counter() - start
    assert result.success and result.status == "SOLVER_RET_SUCCESS"
    assert result.n_evals == nmpc.solver_._solver.stats()["iter_count"] > 1
    assert 0 < result.solve_time <= wall and not result.timed_out
    assert result.cost == pytest.approx(nmpc.solver_.evaluate(packed, result.z), rel=1e-12)


def test_a_warm_start_from_the_optimum_takes_fewer_iterations(arm, optimum):
    """From the optimum the warm start's small barrier (mu_init 1e-4) and bound push
    save iterations against FATROP's defaults from the same guess, and the guess itself
    against a start from zero moves."""
    warm, packed = bound(arm)
    cold, _ = bound(arm, FatropSettings(warm_start=False))
    from_optimum = warm.solver_.solve(packed, optimum.z)
    defaults = cold.solver_.solve(packed, optimum.z)
    assert from_optimum.success and defaults.success
    assert from_optimum.n_evals < defaults.n_evals
    assert from_optimum.n_evals < optimum.n_evals
    np.testing.assert_allclose(from_optimum.z, optimum.z, atol=1e-4)


def test_a_passed_deadline_returns_the_clipped_guess_with_its_cost(arm):
    nmpc, packed = bound(arm)
    z0 = np.full(nmpc.n_z, 1e6)  # beyond the move bounds
    result = nmpc.solver_.solve(packed, z0, deadline=time.perf_counter() - 1.0)
    clipped = np.clip(z0, nmpc.problem().lower, nmpc.problem().upper)
    np.testing.assert_array_equal(result.z, clipped)
    assert result.success is False and result.timed_out
    assert (result.status, result.n_evals, result.solve_time) == ("deadline_reached", 0, 0.0)
    assert result.cost == pytest.approx(nmpc.solver_.evaluate(packed, clipped))


def test_a_solve_that_raises_is_a_failure_that_names_the_error(arm, caplog):
    nmpc, packed = bound(arm)

    def broken(**kwargs):
        raise RuntimeError("boom")

    nmpc.solver_._solver = broken
    with caplog.at_level(logging.DEBUG, logger="toolbox.controllers.optimizers.fatrop"):
        result = nmpc.solver_.solve(packed, np.zeros(nmpc.n_z))
    assert (result.success, result.status, result.n_evals) == (False, "error: boom", 0)
    assert np.isnan(result.cost) and result.solve_time > 0
    assert "FATROP failed: boom" in caplog.messages


def test_with_soft_joint_limits_the_slacks_are_stage_controls_and_the_solve_succeeds(arm):
    """Joint 1 starts at 17.2 deg moving up at 29 deg/s towards a reference of 40 deg and
    a limit of 18 deg: the limit binds, and costs the tracking."""
    limits = PositionLimits(lower_deg=(-90.0, -90.0), upper_deg=(18.0, 90.0))
    nmpc, packed = bound(arm, nmpc_settings=dataclasses.replace(SHORT, joint_limits=limits))
    result = nmpc.solver_.solve(packed, np.zeros(nmpc.n_z))
    assert result.success and result.status == "SOLVER_RET_SUCCESS"
    free, free_packed = bound(arm)
    unlimited = free.solver_.solve(free_packed, np.zeros(free.n_z))
    assert result.cost > unlimited.cost + 1.0
    assert not np.allclose(result.z, unlimited.z, atol=1e-3)


def test_fatrop_needs_the_shooting_form(arm):
    problem = NMPC(AnalyticPredictor(arm), Sqp(), SHORT).problem()
    with pytest.raises(ValueError) as error:
        Fatrop().setup(problem)
    assert str(error.value) == (
        "fatrop needs the problem's multiple-shooting form (Problem.shooting, given by the "
        "NMPC); got none"
    )
