"""NaN safety of the NMPC and the gain search, and the time budget of every optimizer."""

import time
import types

import casadi as ca
import numpy as np
import pytest

from toolbox.controllers import (
    NMPC,
    Adaptive,
    AdaptiveSettings,
    Bobyqa,
    BobyqaSettings,
    Ipopt,
    IpoptSettings,
    NMPCSettings,
    Robust,
    Sqp,
    SqpSettings,
)
from toolbox.models import RobotArm2DOF
from toolbox.predictors import AnalyticPredictor
from toolbox.predictors.base import Predictor

SETTINGS = NMPCSettings(
    horizon=5,
    control_horizon=2,
    tracking_unit="rad",
    tracking_weights=(100.0, 100.0),
    change_weights=(1.0, 1.0),
    move_weights=(0.01, 0.01),
    torque_min=(-50.0, -50.0),
    torque_max=(50.0, 50.0),
    move_max=(5.0, 5.0),
)
OPTIMIZERS = {
    "bobyqa": lambda: Bobyqa(BobyqaSettings(max_evals=2000)),
    "ipopt": lambda: Ipopt(),
    "sqp": lambda: Sqp(),
}


class Toy(Predictor):
    """x_next = x + dt * [x[2:], p * u], a double integrator per joint."""

    state_labels = ("th1", "th2", "dth1", "dth2")
    input_labels = ("tau1", "tau2")

    def expression(self, x, u, p):
        return ca.vertcat(x[:2] + self.dt * x[2:], x[2:] + self.dt * p * u)


class GlitchOnce(Toy):
    """The toy whose numeric step (the reference models') returns NaN on one call."""

    def __init__(self, dt, bad_call):
        super().__init__(dt)
        self.calls, self.bad_call = 0, bad_call

    def step(self, x, u, p=None):
        self.calls += 1
        out = super().step(x, u, p)
        return np.full_like(out, np.nan) if self.calls == self.bad_call else out


class NanAbove(Toy):
    """The toy, NaN wherever th1 exceeds ``limit`` (a region the predictions may enter)."""

    limit = 0.32

    def expression(self, x, u, p):
        nxt = super().expression(x, u, p)
        return ca.if_else(x[0] > self.limit, ca.DM.nan(4), nxt)


class NanTorque(Toy):
    """The toy, NaN wherever |tau1| > 2 N m (inputs outside a network's training data)."""

    def expression(self, x, u, p):
        nxt = super().expression(x, u, p)
        return ca.if_else(ca.fabs(u[0]) > 2.0, ca.DM.nan(4), nxt)


class NanGainAbove(Toy):
    """The toy, NaN for an input gain p[0] above 1.01 (candidates of the gain search)."""

    def expression(self, x, u, p):
        nxt = super().expression(x, u, p)
        return ca.if_else(p[0] > 1.01, ca.DM.nan(4), nxt)


def run_loop(controller, steps, target=(0.3, -0.2), dt=0.05):
    """Closed loop on the healthy toy plant; returns states, inputs, solutions, diagnostics."""
    plant = Toy(dt)
    x = np.zeros(4)
    controller.reset(x)
    ref = np.tile(np.asarray(target, float), (controller.preview + 1, 1))
    states, inputs, solutions, diagnostics = [x], [], [], []
    for _ in range(steps):
        u, solution = controller.step(x, ref)
        x = plant.step(x, u)
        states.append(x)
        inputs.append(u)
        solutions.append(solution)
        diagnostics.append(controller.diagnostics())
    return np.array(states), np.array(inputs), solutions, diagnostics


@pytest.mark.parametrize("optimizer", ["bobyqa", "sqp"])
def test_a_reference_model_gone_nan_restarts_from_the_measurement(optimizer):
    """Before: the model stayed NaN and every later solve failed, holding the torque."""
    nmpc = NMPC(GlitchOnce(0.05, bad_call=6), OPTIMIZERS[optimizer](), SETTINGS)
    states, inputs, solutions, diagnostics = run_loop(nmpc, 40)
    assert np.all(np.isfinite(inputs)) and np.all(np.isfinite(states))
    counts = [d["non_finite"] for d in diagnostics]
    assert counts[6] == 1 and sum(counts) == 1  # the 6th model step belongs to step 6
    assert nmpc.events() == [
        {"type": "non_finite", "what": "reference_model", "time": 0.3, "params": [[1.0, 1.0]]}
    ]
    assert all(s.success and np.isfinite(s.cost) for s in solutions[7:])
    np.testing.assert_allclose(states[-1, :2], [0.3, -0.2], atol=5e-3)  # still tracks


@pytest.mark.parametrize("optimizer", sorted(OPTIMIZERS))
def test_a_nan_region_of_the_predictor_never_reaches_the_input(optimizer):
    """The step to 0.3 rad wants more than 2 N m on tau1, where the predictor is NaN."""
    nmpc = NMPC(NanTorque(0.05), OPTIMIZERS[optimizer](), SETTINGS)
    states, inputs, solutions, diagnostics = run_loop(nmpc, 60)
    assert np.all(np.isfinite(inputs)) and np.all(np.isfinite(states))
    assert np.abs(inputs[:, 0]).max() <= 2.0 + 1e-9
    assert all(np.isfinite(s.plan).all() and np.isfinite(s.cost) for s in solutions)
    counted = sum(d["non_finite"] for d in diagnostics)
    assert counted >= 1 and counted == sum(s.n_non_finite for s in solutions)
    assert nmpc.events()[0]["type"] == "non_finite" and nmpc.events()[0]["what"] == "cost"
    if optimizer != "sqp":  # SQP's line search fails along steps into the region (th2 drifts)
        np.testing.assert_allclose(states[-1, :2], [0.3, -0.2], atol=0.01)


def test_a_solve_whose_every_candidate_is_nan_holds_the_torque_and_is_counted():
    nmpc = NMPC(NanAbove(0.05), Sqp(), SETTINGS)
    nmpc.reset(np.array([0.4, 0.0, 0.0, 0.0]), u0=np.array([1.0, 2.0]))  # inside the region
    u, solution = nmpc.step(np.array([0.4, 0.0, 0.0, 0.0]), np.full((6, 2), 0.3))
    np.testing.assert_array_equal(u, [1.0, 2.0])
    assert not solution.success and solution.n_non_finite == 1
    assert nmpc.diagnostics()["non_finite"] == 1
    assert nmpc.events()[0]["type"] == "non_finite" and nmpc.events()[0]["what"] == "cost"


def test_the_gain_search_never_moves_toward_a_nan_candidate():
    """Before: argmin over [sse0, sse-, nan] picked the NaN and walked the gain there."""
    inner = NMPC(NanGainAbove(0.05), Sqp(), SETTINGS)
    adaptive = Adaptive(inner, AdaptiveSettings(n_samples=5, n_consecutive=2, compile=False))
    states, inputs, solutions, diagnostics = run_loop(adaptive, 40)
    gains = np.array([d["gain_hat"][0] for d in diagnostics])
    assert gains.max() <= 1.0 and np.all(np.isfinite(inputs))
    flagged = [e for e in adaptive.events() if e["type"] == "non_finite"]
    assert flagged and flagged[0]["what"] == "gain_search" and flagged[0]["candidates"] == [2]
    # counted while the step is 0.02 (1.02 is NaN); halved to 0.01, the candidates are finite
    assert sum(d["non_finite"] for d in diagnostics) >= 1


# -- time budget ---------------------------------------------------------------------------


def arm_problem(optimizer):
    """The NMPC of the two-joint arm, from rest to a far reference (many iterations)."""
    arm = RobotArm2DOF()
    nmpc = NMPC(AnalyticPredictor(arm), optimizer, input_limits=arm.input_limits).build()
    nmpc.solver_.prepare_deadlines()
    args = (np.zeros(4), np.zeros(2), np.zeros(2), np.full((15, 2), 1.0), [1, 1])
    return nmpc, args


class SlowBobyqa(Bobyqa):
    """BOBYQA whose every cost evaluation takes at least ``seconds``, so that a budget of a
    few milliseconds stops it on any machine, however fast (it needs 2 n_z + 1 evaluations
    before its first step)."""

    def __init__(self, settings=None, seconds=0.0005, on_solve=None):
        super().__init__(settings)
        self.seconds, self.on_solve = seconds, on_solve

    def setup(self, problem):
        solver = super().setup(problem)
        fast_objective, real_solve = solver._objective, solver.solve

        def objective(z, grad):
            time.sleep(self.seconds)
            return fast_objective(z, grad)

        def solve(params, z0, deadline=None, carry=None):
            if self.on_solve is not None:
                self.on_solve(deadline)
            return real_solve(params, z0, deadline, carry)

        solver._opt.set_min_objective(objective)
        solver.solve = solve
        return solver


@pytest.mark.parametrize(
    "optimizer",
    [
        SlowBobyqa(BobyqaSettings(max_evals=100000, ftol_rel=0.0, xtol_abs=0.0)),
        Ipopt(IpoptSettings(tol=1e-14, max_iter=10000)),
        Sqp(SqpSettings(max_iter=100000, xtol=1e-300, ftol_rel=0.0, model_tol=0.0)),
    ],
    ids=["bobyqa", "ipopt", "sqp"],
)
def test_every_optimizer_stops_at_the_deadline_with_its_best_plan(optimizer):
    nmpc, args = arm_problem(optimizer)
    z0 = np.zeros(nmpc.n_z)
    budget = 0.003
    start = time.perf_counter()
    result = nmpc.solver_.solve(nmpc.pack(*args), z0, deadline=start + budget)
    elapsed = time.perf_counter() - start
    assert elapsed < budget + 0.25  # stops at the deadline, give or take one iteration
    if not result.timed_out:  # converged before the deadline (a fast machine)
        assert result.success
        return
    assert not result.success and result.status == "deadline_reached"
    problem = nmpc.solver_.problem
    assert np.all(result.z >= problem.lower - 1e-9) and np.all(result.z <= problem.upper + 1e-9)
    assert nmpc.cost(result.z, *args) == pytest.approx(result.cost, rel=1e-9)
    if optimizer.name != "ipopt":  # an interior point's iterate may cost more than the start
        assert result.cost <= nmpc.cost(z0, *args)


@pytest.mark.parametrize("name", sorted(OPTIMIZERS))
def test_a_past_deadline_returns_at_once(name):
    nmpc, args = arm_problem(OPTIMIZERS[name]())
    start = time.perf_counter()
    result = nmpc.solver_.solve(nmpc.pack(*args), np.zeros(nmpc.n_z), deadline=start)
    assert result.timed_out and not result.success
    assert np.all(np.isfinite(result.z))
    assert time.perf_counter() - start < 0.05


def test_the_budget_stops_the_step_and_is_counted():
    arm = RobotArm2DOF()
    slow = SlowBobyqa(BobyqaSettings(max_evals=100000, ftol_rel=0.0, xtol_abs=0.0))
    nmpc = NMPC(AnalyticPredictor(arm), slow, input_limits=arm.input_limits, time_budget=0.004)
    nmpc.reset(np.zeros(4))
    for _ in range(3):
        start = time.perf_counter()
        u, solution = nmpc.step(np.zeros(4), np.full((16, 2), 1.0))
        assert time.perf_counter() - start < 0.004 + 0.25  # unbounded: minutes
        assert solution.timed_out and solution.status == "deadline_reached"
        assert nmpc.diagnostics()["deadline_missed"] and np.all(np.isfinite(u))
    free = NMPC(AnalyticPredictor(arm), Bobyqa(), input_limits=arm.input_limits)
    free.reset(np.zeros(4))
    assert "deadline_missed" not in free.diagnostics()  # without a budget: no column


def test_robust_shares_the_deadline_among_its_scenarios(monkeypatch):
    import toolbox.controllers.robust as robust_module

    clock = []  # every time the wrapper reads the clock

    def perf_counter():
        clock.append(time.perf_counter())
        return clock[-1]

    monkeypatch.setattr(robust_module, "time", types.SimpleNamespace(perf_counter=perf_counter))
    shares = []
    recorder = SlowBobyqa(seconds=0.0, on_solve=shares.append)
    robust = Robust(NMPC(Toy(0.05), recorder, SETTINGS), [[1, 1], [0.5, 1], [2, 1]])
    robust.reset(np.zeros(4))
    deadline = time.perf_counter() + 30.0  # far: every scenario converges before its share
    robust.solve(np.zeros(4), np.full((6, 2), 0.3), np.ones(2), deadline=deadline)
    assert len(shares) == len(clock) == 3
    for i, (now, share) in enumerate(zip(clock, shares)):  # an equal share of what is left
        assert share == pytest.approx(now + (deadline - now) / (3 - i), abs=1e-9)


def test_robust_stops_at_its_time_budget():
    slow = SlowBobyqa(BobyqaSettings(max_evals=100000, ftol_rel=0.0, xtol_abs=0.0))
    robust = Robust(NMPC(Toy(0.05), slow, SETTINGS, time_budget=0.01), [[1, 1], [0.5, 1], [2, 1]])
    assert robust.time_budget == 0.01
    robust.reset(np.zeros(4))
    start = time.perf_counter()
    _, solution = robust.step(np.zeros(4), np.full((6, 2), 0.3))
    elapsed = time.perf_counter() - start
    assert solution.timed_out and solution.n_solves == 3
    assert elapsed < 0.01 + 0.25  # unbounded: 100000 evaluations of 0.5 ms each


def test_a_flag_counts_every_model_it_names():
    """Two reference models gone NaN in one step count two, in one event."""
    nmpc = NMPC(Toy(0.05), Sqp(), SETTINGS)
    nmpc.reset(np.zeros(4), u0=np.zeros(2))
    nmpc.step(np.zeros(4), np.zeros((6, 2)))
    nmpc._flag("reference_model", 2, params=[[1.0, 1.0], [0.8, 1.0]])
    assert nmpc.diagnostics()["non_finite"] == 2
    assert nmpc.events() == [
        {"type": "non_finite", "what": "reference_model", "time": 0.0,
         "params": [[1.0, 1.0], [0.8, 1.0]]}
    ]  # fmt: skip
