import dataclasses

import numpy as np
import pytest

from toolbox.config_loader import ConfigError
from toolbox.controllers import (
    NMPC,
    Bobyqa,
    BobyqaSettings,
    Ipopt,
    IpoptSettings,
    NMPCSettings,
    Optimizer,
    OptimizerResult,
    Problem,
    Solver,
)
from toolbox.models import RobotArm2DOF
from toolbox.predictors import AnalyticPredictor
from toolbox.presets import PRESETS

#: The paper's Table 2 for the two-joint arm (no longer the generic defaults).
TABLE2 = PRESETS["table2"]


def small_settings(**kw):
    base = dict(
        horizon=2,
        control_horizon=1,
        move_weights=(0.5, 0.25),
        tracking_weights=(2.0, 3.0),
        change_weights=(5.0, 7.0),
        tracking_unit="rad",
        change_unit="rad",
        torque_min=(-100.0, -100.0),
        torque_max=(100.0, 100.0),
        move_max=(50.0, 50.0),
    )
    base.update(kw)
    return NMPCSettings(**base)


def test_cost_matches_hand_computation(toy_predictor):
    nmpc = NMPC(toy_predictor, Bobyqa(), small_settings())
    x = np.array([0.1, -0.2, 1.0, 0.5])
    u_prev, z = np.array([1.0, 2.0]), np.array([3.0, -4.0])
    offset = np.array([0.01, 0.02])
    ref = np.array([[0.3, 0.1], [0.4, 0.0]])
    p = np.array([1.0, 0.5])
    # by hand: u = u_prev + z held; toy: th' = th + dt*w, w' = w + dt*p*u
    u, dt = u_prev + z, 0.1
    th, w, expected = x[:2], x[2:], 0.5 * 9 + 0.25 * 16
    for i in range(2):
        th_new, w = th + dt * w, w + dt * p * u
        expected += np.dot([2, 3], (th_new + offset - ref[i]) ** 2)
        expected += np.dot([5, 7], (th_new - th) ** 2)
        th = th_new
    assert nmpc.cost(z, x, u_prev, offset, ref, p) == pytest.approx(expected, rel=1e-12)


def test_degree_units_scale_the_terms(toy_predictor):
    x, u_prev, z = np.array([0.1, -0.2, 1.0, 0.5]), np.zeros(2), np.zeros(2)
    ref = np.array([[0.3, 0.1], [0.4, 0.0]])
    args = (z, x, u_prev, np.zeros(2), ref, np.ones(2))
    no_change = dict(change_weights=(0.0, 0.0), move_weights=(0.0, 0.0))
    rad = NMPC(toy_predictor, Bobyqa(), small_settings(**no_change)).cost(*args)
    deg = NMPC(toy_predictor, Bobyqa(), small_settings(tracking_unit="deg", **no_change)).cost(
        *args
    )
    assert deg == pytest.approx(rad * (180 / np.pi) ** 2, rel=1e-12)


def test_torque_saturation_in_prediction(toy_predictor):
    s = small_settings(torque_min=(-1.0, -1.0), torque_max=(1.0, 1.0))
    nmpc = NMPC(toy_predictor, Bobyqa(), s)
    x, ref = np.zeros(4), np.zeros((2, 2))
    big = nmpc.cost(np.array([40.0, 0.0]), x, np.zeros(2), np.zeros(2), ref, np.ones(2))
    at_bound = nmpc.cost(np.array([1.0, 0.0]), x, np.zeros(2), np.zeros(2), ref, np.ones(2))
    # same predicted motion; only the move penalty differs
    assert big - at_bound == pytest.approx(0.5 * (40**2 - 1), rel=1e-12)


def test_both_optimizers_reach_nearly_the_same_optimum():
    arm = RobotArm2DOF()
    predictor = AnalyticPredictor(arm)
    s = TABLE2
    bobyqa = NMPC(
        predictor, Bobyqa(BobyqaSettings(max_evals=3000, ftol_rel=1e-12, xtol_abs=1e-7)), s
    )
    ipopt = NMPC(predictor, Ipopt(), s)
    assert_same_optimum(bobyqa, ipopt, arm, np.array([0.3, -0.2, 0.5, -0.4]), [30.0, -10.0])


def assert_same_optimum(bobyqa, other, arm, x, ref_deg):
    """One solve of each from state x (at rest torque), same cost and first torque."""
    ref = np.tile(np.deg2rad(ref_deg), (bobyqa.settings.horizon + 1, 1))
    solutions = []
    for nmpc in (bobyqa, other):
        nmpc.reset(x, u0=arm.holding_torque(x[0], x[1]))
        nmpc.observe(x)
        solutions.append(nmpc.solve(x, ref, np.ones(2)))
    b, i = solutions
    assert i.success
    assert abs(b.cost - i.cost) <= 1e-4 * abs(i.cost)
    np.testing.assert_allclose(b.u, i.u, atol=0.05)


class FailingOptimizer(Optimizer):
    """Returns NaN moves with a failure status, as a crashed solver would."""

    name = "failing"

    def setup(self, problem):
        return FailingSolver(problem)


class FailingSolver(Solver):
    def __init__(self, problem):
        self.problem = problem

    def solve(self, params, z0, deadline=None, carry=None):
        n = self.problem.n_z
        return OptimizerResult(np.full(n, np.nan), float("nan"), False, "error", 0, 0.0)


def test_failed_solve_holds_a_feasible_input(toy_predictor):
    nmpc = NMPC(toy_predictor, FailingOptimizer(), small_settings())
    nmpc.reset(np.zeros(4), u0=np.array([3.0, -1.0]))
    u, solution = nmpc.step(np.zeros(4), np.zeros((3, 2)))
    assert not solution.success
    assert np.all(np.isfinite(u)) and np.isfinite(solution.cost)
    np.testing.assert_allclose(u, [3.0, -1.0])  # zero moves: torque held


def test_offset_correction_uses_reference_model(toy_predictor):
    nmpc = NMPC(toy_predictor, Bobyqa(), small_settings())
    nmpc.reset(np.zeros(4))
    nmpc.observe(np.zeros(4))
    nmpc.commit(nmpc.solve(np.zeros(4), np.zeros((3, 2)), np.ones(2)))
    measured = np.array([0.05, -0.02, 0.0, 0.0])
    nmpc.observe(measured)
    model = toy_predictor.step(np.zeros(4), nmpc._u_prev)
    np.testing.assert_allclose(nmpc.diagnostics()["offset"], measured[:2] - model[:2], atol=1e-14)


def test_settings_validation():
    with pytest.raises(ConfigError, match="horizon: must be >= control_horizon"):
        NMPCSettings(horizon=3, control_horizon=6)
    with pytest.raises(ConfigError, match="torque_min: must be below torque_max"):
        NMPCSettings(torque_min=(10.0, -1.0), torque_max=(5.0, 1.0))
    with pytest.raises(ConfigError, match="weights must be >= 0"):
        NMPCSettings(change_weights=(-1.0, 900.0))
    with pytest.raises(ConfigError, match=r"move_weights: expected 2 values"):
        NMPC(
            AnalyticPredictor(RobotArm2DOF()),
            Bobyqa(),
            dataclasses.replace(TABLE2, move_weights=(0.1,)),
        )


def test_ref_shape_is_checked(toy_predictor):
    nmpc = NMPC(toy_predictor, Bobyqa(), small_settings())
    nmpc.reset(np.zeros(4))
    with pytest.raises(ValueError, match=r"ref must have shape \(3, 2\)"):
        nmpc.step(np.zeros(4), np.zeros((2, 2)))


def test_residuals_square_to_the_cost(rng):
    arm = RobotArm2DOF()
    nmpc = NMPC(AnalyticPredictor(arm), Bobyqa(), TABLE2)
    residuals = nmpc.residual_function()
    for _ in range(5):
        z = rng.uniform(-20, 20, nmpc.n_z)
        ref = rng.uniform(-1, 1, (nmpc.settings.horizon, 2))
        packed = nmpc.pack(rng.normal(size=4), rng.normal(size=2) * 10, [0.01, -0.02], ref, [1, 1])
        cost = float(nmpc.cost_function(z, packed))
        r = np.asarray(residuals(z, packed)).ravel()
        assert np.sum(r**2) == pytest.approx(cost, rel=1e-12)


@pytest.mark.parametrize("hessian", ["gauss-newton", "exact"])
def test_ipopt_hessians_reach_the_bobyqa_optimum(hessian):
    arm = RobotArm2DOF()
    predictor = AnalyticPredictor(arm)
    s = TABLE2
    bobyqa = NMPC(
        predictor, Bobyqa(BobyqaSettings(max_evals=3000, ftol_rel=1e-12, xtol_abs=1e-7)), s
    )
    ipopt = NMPC(predictor, Ipopt(IpoptSettings(hessian=hessian)), s)
    assert_same_optimum(bobyqa, ipopt, arm, np.array([-0.2, 0.4, -0.3, 0.2]), [-30.0, 20.0])


def test_gauss_newton_needs_residuals(toy_predictor):
    ipopt = Ipopt(IpoptSettings(hessian="gauss-newton"))
    assert ipopt.uses == {"residuals", "gauss_newton"}
    assert Ipopt(IpoptSettings(hessian="gauss-newton", compile=False)).uses == {"residuals"}
    cost = NMPC(toy_predictor, Bobyqa(), small_settings()).cost_function
    with pytest.raises(ValueError, match="needs the cost's residuals"):
        ipopt.setup(Problem(cost, -np.ones(2), np.ones(2)))
    assert not Ipopt(IpoptSettings(hessian="exact")).uses


def test_each_scenario_keeps_its_own_reference_model(toy_predictor):
    nmpc = NMPC(toy_predictor, Bobyqa(), small_settings())
    nmpc.reset(np.zeros(4))
    x, ref, applied = np.zeros(4), np.full((3, 2), 0.1), []
    half = np.array([0.5, 1.0])
    for _ in range(4):
        nmpc.observe(x)
        healthy = nmpc.solve(x, ref, np.ones(2))
        nmpc.solve(x, ref, half)
        # the plan asks to keep the model of the other scenario (as Robust does)
        applied.append(nmpc.commit(dataclasses.replace(healthy, tracked_params=(half,))))
        x = x + 0.01  # a measured state the models do not explain
    nmpc.observe(x)
    np.testing.assert_allclose(
        nmpc.reference_state(half),
        toy_predictor.simulate(np.zeros(4), applied, half)[-1],
        atol=1e-14,
    )
    np.testing.assert_allclose(
        nmpc.reference_state(np.ones(2)),
        toy_predictor.simulate(np.zeros(4), applied, np.ones(2))[-1],
        atol=1e-14,
    )
    # a parameter vector not kept at the last commit starts from the committed model
    np.testing.assert_allclose(nmpc.reference_state([0.7, 1.0]), nmpc.reference_state([1.0, 1.0]))
    nmpc.commit(nmpc.solve(x, ref, np.ones(2)))  # tracks nothing else: half's model is dropped
    nmpc.observe(x)
    np.testing.assert_array_equal(nmpc.reference_state(half), nmpc.reference_state(np.ones(2)))


def test_the_built_nmpc_tracks_the_plants_outputs_and_keeps_the_configs_budget():
    """The NMPC a config builds takes its outputs (and limits) from the plant, not from
    the predictor's first states, and its time budget and delay from the config."""
    from types import SimpleNamespace

    from toolbox.config import ExperimentConfig
    from toolbox.controllers.optimizers.sqp import Sqp, SqpSettings
    from toolbox.registry import BuildContext

    arm = RobotArm2DOF()
    plant = SimpleNamespace(
        output_index=(1, 0),  # the angles, listed the other way round
        input_limits=arm.input_limits,
        position_limits=arm.position_limits,
        velocity_limits=arm.velocity_limits,
    )
    config = ExperimentConfig()
    ctx = BuildContext(
        plant=plant,
        predictor=AnalyticPredictor(arm),
        optimizer=Sqp(SqpSettings(compile=False)),
        config=config,
    )
    nmpc = config.controller.nmpc.build(ctx)
    assert nmpc.output_index == (1, 0)
    assert (nmpc.time_budget, nmpc.input_delay) == (None, 0)
    timed = dataclasses.replace(
        config,
        controller=dataclasses.replace(config.controller, time_budget=0.012, delay="one_sample"),
    )
    nmpc = timed.controller.nmpc.build(dataclasses.replace(ctx, config=timed))
    assert (nmpc.time_budget, nmpc.input_delay) == (0.012, 1)


class _NaNCostSolver(Solver):
    """A solver that reports success with zero moves and a NaN cost."""

    def __init__(self, problem):
        self.problem = problem

    def solve(self, params, z0, deadline=None, carry=None):
        return OptimizerResult(np.zeros(self.problem.n_z), float("nan"), True, "stub", 1, 0.0)


class _NaNCostOptimizer(Optimizer):
    name = "nan_cost"
    settings = None

    def setup(self, problem):
        return _NaNCostSolver(problem)


def test_a_successful_solve_with_a_non_finite_cost_falls_back_to_a_finite_candidate():
    arm = RobotArm2DOF()
    s = dataclasses.replace(PRESETS["table2"], horizon=4, control_horizon=2)
    nmpc = NMPC(AnalyticPredictor(arm), _NaNCostOptimizer(), s)
    x = np.array([0.3, -0.2, 0.0, 0.0])
    nmpc.reset(x, u0=arm.holding_torque(0.3, -0.2))
    solution = nmpc.solve(x, np.tile(np.deg2rad([20.0, -10.0]), (s.horizon + 1, 1)), np.ones(2))
    assert np.isfinite(solution.cost) and np.all(np.isfinite(solution.u))


def test_integer_params_key_the_carry_as_float_ones_do():
    """The carry (BOBYQA's last move) is kept under the params' float bytes, which is
    what commit looks it up by: integer params may not lose it."""
    from toolbox.controllers import Bobyqa
    from toolbox.controllers.optimizers.bobyqa import BobyqaSettings

    arm = RobotArm2DOF()
    s = dataclasses.replace(PRESETS["table2"], horizon=4, control_horizon=2)
    bobyqa = Bobyqa(BobyqaSettings(step_floor=0.01, compile=False))
    nmpc = NMPC(AnalyticPredictor(arm), bobyqa, s)
    x = np.array([0.3, -0.2, 0.0, 0.0])
    nmpc.reset(x, u0=arm.holding_torque(0.3, -0.2))
    ref = np.tile(np.deg2rad([20.0, -10.0]), (s.horizon + 1, 1))
    solution = nmpc.solve(x, ref, params=np.array([1, 1]))
    assert list(solution.carried) == [np.array([1.0, 1.0]).tobytes()]
