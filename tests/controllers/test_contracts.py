"""Written contracts: optimizer binding, pure solve, reset first, lazy build, sizing, n_u = 1."""

import casadi as ca
import numpy as np
import pytest

from toolbox.config_loader import ConfigError
from toolbox.controllers import (
    LQR,
    NMPC,
    Adaptive,
    AdaptiveSettings,
    Bobyqa,
    BobyqaSettings,
    Ipopt,
    IpoptSettings,
    LQRSettings,
    NMPCSettings,
    Optimizer,
    Problem,
    Robust,
    Sqp,
)
from toolbox.experiment import Rig, run_closed_loop
from toolbox.models import ActuatorFault
from toolbox.models.base import Plant
from toolbox.predictors import AnalyticPredictor
from toolbox.references import StepReference

TOY = NMPCSettings(
    horizon=4,
    control_horizon=2,
    tracking_unit="rad",
    torque_min=(-50.0, -50.0),
    torque_max=(50.0, 50.0),
)  # moves sized from the torque range: 100 / 12 N m


class Pendulum(Plant):
    """One damped joint, ``m l^2 ddq = u - m g l sin(q) - b dq``; no holding_torque method."""

    state_labels = ("q", "dq")
    input_labels = ("tau",)
    output_labels = ("q",)
    output_index = (0,)
    mass, length, damping = 1.0, 0.5, 0.1

    def rhs_symbolic(self, x, u):
        m, l, b = self.mass, self.length, self.damping
        return ca.vertcat(x[1], (u[0] - m * 9.81 * l * ca.sin(x[0]) - b * x[1]) / (m * l**2))


PENDULUM_LIMITS = ((-10.0,), (10.0,))


def solve_once(nmpc, x, ref, params):
    nmpc.observe(x)
    return nmpc.solve(x, ref, params)


# -- optimizers and problems --------------------------------------------------------
def test_one_bobyqa_serves_two_nmpcs_with_different_costs(toy_predictor):
    shared = Bobyqa(BobyqaSettings(compile=False))
    settings = NMPCSettings(**{**vars(TOY), "tracking_weights": (5.0, 0.1)})
    nmpcs = [NMPC(toy_predictor, shared, TOY), NMPC(toy_predictor, shared, settings)]
    own = [NMPC(toy_predictor, Bobyqa(BobyqaSettings(compile=False)), s) for s in (TOY, settings)]
    x, ref = np.array([0.1, -0.2, 0.0, 0.3]), np.full((5, 2), 0.4)
    for nmpc in nmpcs + own:
        nmpc.reset(x)
    plans = [solve_once(n, x, ref, np.ones(2)).plan for n in nmpcs]
    expected = [solve_once(n, x, ref, np.ones(2)).plan for n in own]
    np.testing.assert_array_equal(plans[0], expected[0])
    np.testing.assert_array_equal(plans[1], expected[1])
    assert not np.allclose(plans[0], plans[1], atol=1e-3)  # two costs, two optima
    assert nmpcs[0].solver_ is not nmpcs[1].solver_
    assert nmpcs[0].solver_.problem.cost is nmpcs[0].cost_function


@pytest.mark.parametrize(
    "optimizer", [Sqp(), Ipopt(IpoptSettings(compile=False)), Ipopt(IpoptSettings(compile=True))]
)
def test_optimizers_that_need_residuals_say_so(toy_predictor, optimizer):
    nmpc = NMPC(toy_predictor, Bobyqa(), TOY)
    bare = Problem(nmpc.cost_function, -np.ones(nmpc.n_z), np.ones(nmpc.n_z))
    assert "residuals" in optimizer.uses
    with pytest.raises(ValueError, match="needs the cost's residuals"):
        optimizer.setup(bare)
    optimizer.setup(nmpc.problem(optimizer.uses))  # with what it uses, it binds


def test_nmpc_builds_only_the_parts_the_optimizer_uses(toy_predictor):
    bobyqa = NMPC(toy_predictor, Bobyqa(), TOY).build()
    assert bobyqa.solver_.problem.gauss_newton is None
    sqp = NMPC(toy_predictor, Sqp(), TOY).build()
    assert sqp.solver_.problem.gauss_newton is not None
    assert sqp.solver_.problem.residuals is not None


def test_problem_checks_its_shapes(toy_predictor):
    nmpc = NMPC(toy_predictor, Bobyqa(), TOY)
    with pytest.raises(ValueError, match=r"lower must have shape \(4,\)"):
        Problem(nmpc.cost_function, -np.ones(3), np.ones(4))
    z, p = ca.SX.sym("z", 2), ca.SX.sym("P", 3)
    wrong = ca.Function("r", [z, p], [z * p[0]])
    with pytest.raises(ValueError, match=r"residuals must take \(z\[4\], P\[18\]\)"):
        Problem(nmpc.cost_function, -np.ones(4), np.ones(4), residuals=wrong)
    with pytest.raises(TypeError, match="optimizer must be an Optimizer"):
        NMPC(toy_predictor, object(), TOY)


# -- lazy build, reset first, pure solve ---------------------------------------------
class CountingBobyqa(Bobyqa):
    def __init__(self):
        super().__init__(BobyqaSettings(compile=False))
        self.n_setups = 0

    def setup(self, problem):
        self.n_setups += 1
        return super().setup(problem)


def test_constructing_compiles_nothing_and_reset_builds_once(toy_predictor):
    optimizer = CountingBobyqa()
    adaptive = Adaptive(Robust(NMPC(toy_predictor, optimizer, TOY), [[1.0, 1.0], [0.5, 1.0]]))
    assert optimizer.n_setups == 0 and adaptive.unwrapped.solver_ is None
    assert adaptive.diagnoser.replay_function_ is None
    adaptive.reset(np.zeros(4))
    adaptive.reset(np.zeros(4))
    assert optimizer.n_setups == 1 and adaptive.diagnoser.replay_function_ is not None


def test_solve_or_observe_before_reset_is_a_clear_error(toy_predictor):
    nmpc = NMPC(toy_predictor, Bobyqa(), TOY)
    with pytest.raises(RuntimeError, match=r"call reset\(x0\) first"):
        nmpc.solve(np.zeros(4), np.zeros((5, 2)), np.ones(2))
    with pytest.raises(RuntimeError, match=r"call reset\(x0\) first"):
        nmpc.observe(np.zeros(4))
    lqr = LQR(Pendulum(dt=0.015), input_limits=PENDULUM_LIMITS)
    with pytest.raises(RuntimeError, match=r"call reset\(x0\) first"):
        lqr.solve(np.zeros(2), np.zeros((1, 1)), np.ones(1))


def observable(nmpc):
    return (
        nmpc.reference_state(np.ones(2)).copy(),
        nmpc.reference_state([0.5, 1.0]).copy(),
        nmpc.diagnostics()["offset"].copy(),
    )


def test_solve_changes_no_state_and_commit_advances(toy_predictor):
    nmpc = NMPC(toy_predictor, Bobyqa(BobyqaSettings(compile=False)), TOY)
    robust = Robust(nmpc, [[1.0, 1.0], [0.5, 1.0]])
    x, ref = np.array([0.1, 0.0, 0.0, 0.0]), np.full((5, 2), 0.3)
    robust.reset(np.zeros(4))
    robust.observe(x)  # the models lag the measurement: a nonzero offset
    before, diagnostics = observable(nmpc), robust.diagnostics()
    first = robust.solve(x, ref, np.ones(2))
    nmpc.solve(x, ref, np.array([0.7, 1.0]))  # a solve never committed
    again = robust.solve(x, ref, np.ones(2))
    np.testing.assert_array_equal(first.u, again.u)
    np.testing.assert_array_equal(first.plan, again.plan)
    assert first.cost == again.cost
    for a, b in zip(before, observable(nmpc)):
        np.testing.assert_array_equal(a, b)
    assert robust.diagnostics()["scenario"] == diagnostics["scenario"] == -1
    robust.commit(first)
    robust.observe(x)
    assert robust.diagnostics()["scenario"] in (0, 1)
    after = observable(nmpc)
    assert not np.array_equal(after[0], before[0])  # the models moved with the input
    assert not np.array_equal(after[0], after[1])  # one model per scenario
    assert not np.array_equal(robust.solve(x, ref, np.ones(2)).plan, first.plan)


# -- settings sized from the plant ---------------------------------------------------
def test_nmpc_settings_are_sized_from_the_plant():
    s = NMPCSettings().sized(1, 1, ((-6.0,), (6.0,)))
    assert s.move_weights == (0.01,) and s.tracking_weights == (1.0,)
    assert s.change_weights == (900.0,)
    assert s.torque_min == (-6.0,) and s.torque_max == (6.0,) and s.move_max == (1.0,)
    own = NMPCSettings(torque_min=(-1.0, -2.0), torque_max=(1.0, 2.0)).sized(2, 3)
    assert own.move_max == (2 / 12, 4 / 12) and own.tracking_weights == (1.0,) * 3
    free = NMPCSettings(move_max=(3.0,)).sized(1, 1)
    assert free.torque_min == (-np.inf,) and free.torque_max == (np.inf,)


@pytest.mark.parametrize(
    "settings, message",
    [
        (NMPCSettings(move_weights=(0.01, 0.01)), r"move_weights: expected 1 values, got \[0.01"),
        (NMPCSettings(tracking_weights=(1.0, 1.0)), "tracking_weights: expected 1 values"),
        (NMPCSettings(torque_max=(1.0, 1.0)), "torque_max: expected 1 values"),
        (NMPCSettings(move_max=(1.0, 1.0)), "move_max: expected 1 values"),
        (NMPCSettings(), "move_max: the plant declares no input limits"),
    ],
)
def test_nmpc_settings_of_the_wrong_size_name_the_key(settings, message):
    with pytest.raises(ConfigError, match=message):
        settings.sized(1, 1)


def test_nmpc_keeps_its_settings_and_sizes_a_copy(toy_predictor):
    s = NMPCSettings(move_max=(1.0, 2.0))
    nmpc = NMPC(toy_predictor, Bobyqa(), s)
    assert nmpc.settings is s and nmpc.settings_ == s.sized(2, 2)
    assert nmpc.output_index == (0, 1)  # first n_x // 2 states: the toy has no output_index


def test_lqr_settings_are_sized_from_the_plant():
    s = LQRSettings().sized(4, 2, (0, 1), ((-1.0, -2.0), (1.0, 2.0)))
    assert s.state_weights == (2000.0, 2000.0, 10.0, 10.0)
    assert s.input_weights == (0.01, 0.01) and s.integral_weights == (1000.0, 1000.0)
    assert s.torque_min == (-1.0, -2.0) and s.torque_max == (1.0, 2.0)


# -- repr -----------------------------------------------------------------------------
def test_reprs_name_predictor_optimizer_and_wrappers(toy_predictor):
    nmpc = NMPC(toy_predictor, Sqp(), TOY)
    assert repr(nmpc) == "NMPC(LinearToy, sqp)"
    stack = Adaptive(Robust(nmpc, [[1.0, 1.0], [0.5, 1.0]]))
    assert repr(stack) == "Adaptive<Robust<NMPC(LinearToy, sqp)>>"


# -- one input, one output -------------------------------------------------------------
def test_one_joint_plant_runs_nmpc_robust_and_adaptive_with_sized_defaults():
    plant = Pendulum(dt=0.015, faults=[ActuatorFault(actuator=0, gain=0.6, start_time=0.0)])
    nmpc = NMPC(
        AnalyticPredictor(plant),
        Bobyqa(BobyqaSettings(compile=False)),
        NMPCSettings(horizon=8, control_horizon=2),
        input_limits=PENDULUM_LIMITS,
    )
    assert nmpc.output_index == (0,) and nmpc.settings_.move_max == (20 / 12,)
    with pytest.raises(ValueError, match="scenarios: the default scenarios"):
        Robust(nmpc)
    controller = Adaptive(Robust(nmpc, [[1.0], [0.5]]), AdaptiveSettings(n_samples=5))
    reference = StepReference(times=(0.0, 0.3), angles_deg=((20.0,), (-10.0,)), initial_deg=(0.0,))
    result = run_closed_loop(Rig(plant, controller, reference), 0.6)
    assert np.all(np.isfinite(result.states)) and np.all(np.abs(result.inputs) <= 10.0)
    assert set(np.unique(result.stats["n_solves"])) == {2}
    assert result.stats["gain_hat"].shape == (40, 1)
    assert result.stats["gain_hat"][-1, 0] < 1.0  # the 40 % loss is seen
    assert abs(np.rad2deg(result.outputs[20, 0]) - 20.0) < 10.0  # on its way to the first step


def test_lqr_holds_a_plant_without_holding_torque_at_rest():
    plant = Pendulum(dt=0.015)
    lqr = LQR(plant, input_limits=PENDULUM_LIMITS)
    ref = np.deg2rad([30.0])
    np.testing.assert_allclose(lqr.holding_torque(ref), 9.81 * 0.5 * np.sin(ref), rtol=1e-12)
    lqr.reset(np.zeros(2))
    u = lqr.solve(np.array([ref[0], 0.0]), ref[None], np.ones(1)).u
    np.testing.assert_allclose(u, 9.81 * 0.5 * np.sin(ref), rtol=1e-12)


def test_optimizer_is_an_abstract_interface():
    with pytest.raises(TypeError):
        Optimizer()


def test_the_non_finite_log_records_the_first_step_of_each_run_per_kind():
    from toolbox.controllers.base import NonFiniteLog

    events = [{"type": "fault_alarm", "time": 0.0}]
    log = NonFiniteLog(events)
    for step, kinds in enumerate([["cost"], ["cost", "model"], ["cost"], [], ["cost"]]):
        log.new_step()
        for kind in kinds:
            log.flag(kind, step, step * 0.1, count=2, where=step)
        assert log.count == 2 * len(kinds)
    assert events[1:] == [
        {"type": "non_finite", "what": "cost", "time": 0.0, "where": 0},
        {"type": "non_finite", "what": "model", "time": 0.1, "where": 1},
        {"type": "non_finite", "what": "cost", "time": 0.4, "where": 4},  # after a clean step
    ]
