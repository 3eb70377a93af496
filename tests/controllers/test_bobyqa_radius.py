"""BOBYQA's adaptive initial radius (``step_floor``) and how the NMPC feeds it."""

import dataclasses

import casadi as ca
import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.controllers import NMPC, Bobyqa, BobyqaSettings, OptimizerResult, Problem
from toolbox.controllers.optimizers.base import Optimizer, Solver
from toolbox.presets import PRESETS

SMALL = PRESETS["table2"].__class__(
    **{**vars(PRESETS["table2"]), "horizon": 3, "control_horizon": 1}
)


def quadratic(n=4):
    z, p = ca.SX.sym("z", n), ca.SX.sym("p", n)
    cost = ca.Function("cost", [z, p], [ca.sumsqr(z - p) + 1e-3 * ca.sumsqr(z)])
    return Problem(cost=cost, lower=-np.ones(n), upper=np.ones(n))


def test_step_floor_is_validated_with_its_key():
    for bad in ({"step_floor": -0.1}, {"step_floor": 0.5}, {"step_floor": 0.01, "initial_step": 0}):
        with pytest.raises(ConfigError) as err:
            ExperimentConfig.from_dict({"controller": {"bobyqa": bad}})
        assert err.value.path == "controller.bobyqa.step_floor"
    assert BobyqaSettings(step_floor=0.3).step_floor == 0.3  # up to initial_step


def test_initial_radius_clips_the_previous_move():
    solver = Bobyqa(BobyqaSettings(step_floor=0.01, compile=False)).setup(quadratic())
    assert solver.initial_radius(None) == 0.3  # no previous solve: the configured radius
    assert solver.initial_radius(0.05) == 0.05
    assert solver.initial_radius(1e-6) == 0.01
    assert solver.initial_radius(4.0) == 0.3
    assert solver.initial_radius(float("nan")) == 0.3
    fixed = Bobyqa(BobyqaSettings(compile=False)).setup(quadratic())
    assert fixed.initial_radius(0.05) == 0.3


def test_a_small_previous_move_saves_evaluations_near_the_optimum():
    solver = Bobyqa(BobyqaSettings(step_floor=0.01, compile=False)).setup(quadratic())
    target, z0 = np.full(4, 0.2), np.full(4, 0.21)  # the optimum moved 0.01 from the warm start
    wide = solver.solve(target, z0, carry=None)
    narrow = solver.solve(target, z0, carry=0.01)
    assert wide.success and narrow.success
    assert narrow.carry == pytest.approx(np.max(np.abs(narrow.z - z0)))  # its own move
    assert narrow.n_evals < wide.n_evals
    np.testing.assert_allclose(narrow.z, target / 1.001, atol=0.01)
    # the fixed radius ignores moved: the same solve as before
    fixed = Bobyqa(BobyqaSettings(compile=False)).setup(quadratic())
    assert fixed.solve(target, z0, carry=0.01).n_evals == wide.n_evals


class Recording(Optimizer):
    """Records the ``carry`` each solve is given; answers with the guess plus 0.05 and
    carries its move."""

    name = "recording"

    def __init__(self):
        self.calls = []

    def setup(self, problem):
        return RecordingSolver(problem, self.calls)


class RecordingSolver(Solver):
    def __init__(self, problem, calls):
        self.problem, self.calls = problem, calls

    def solve(self, params, z0, deadline=None, carry=None):
        self.calls.append(carry)
        z = np.clip(z0 + 0.05, self.problem.lower, self.problem.upper)
        return OptimizerResult(z, 1.0, True, "ok", 1, 0.0, carry=float(np.max(np.abs(z - z0))))


def test_nmpc_hands_each_params_solve_the_carry_of_its_last_committed_solve(toy_predictor):
    optimizer = Recording()
    nmpc = NMPC(toy_predictor, optimizer, SMALL)
    x, ref, half = np.zeros(4), np.zeros((4, 2)), np.array([0.5, 1.0])
    nmpc.reset(x)
    nmpc.observe(x)
    healthy = nmpc.solve(x, ref, np.ones(2))
    nmpc.solve(x, ref, half)
    halved = nmpc.solve(x, ref, half)  # solve is pure: the same (nothing committed yet)
    assert optimizer.calls == [None, None, None]
    carried = {**healthy.carried, **halved.carried}  # as a robust wrapper hands them on
    nmpc.commit(dataclasses.replace(healthy, tracked_params=(half,), carried=carried))
    nmpc.observe(x)
    nmpc.solve(x, ref, np.ones(2))
    nmpc.solve(x, ref, half)
    nmpc.solve(x, ref, [0.7, 1.0])  # not kept at the commit: no previous move
    assert optimizer.calls[3:] == [pytest.approx(0.05), pytest.approx(0.05), None]
    nmpc.commit(nmpc.solve(x, ref, np.ones(2)))  # keeps only the healthy params
    nmpc.observe(x)
    nmpc.solve(x, ref, half)
    assert optimizer.calls[-1] is None
