"""Real-time iteration (``rti``) and FATROP (``fatrop``): same QP, same optimum, closed loops;
what a FATROP solve reports, its warm start, the deadline, a failing solve, soft limits."""

import dataclasses
import logging
import time

import casadi as ca
import numpy as np
import pytest
import yaml

from toolbox import registry
from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.controllers import (
    NMPC,
    Fatrop,
    FatropSettings,
    Ipopt,
    IpoptSettings,
    Rti,
    RtiSettings,
    Sqp,
    SqpSettings,
)
from toolbox.controllers.nmpc import PositionLimits
from toolbox.controllers.optimizers import box_qp
from toolbox.controllers.optimizers.problem import moving_states
from toolbox.experiment import run_experiment
from toolbox.models import RobotArm2DOF
from toolbox.predictors import AnalyticPredictor
from toolbox.presets import PRESETS

SHORT = dataclasses.replace(PRESETS["table2"], horizon=8, control_horizon=3)
X = np.array([0.3, -0.2, 0.5, -0.4])
REF = np.deg2rad([40.0, -30.0])
FORMULATIONS = ("condensed", "multiple_shooting")


@pytest.fixture(scope="module")
def arm_predictor():
    return AnalyticPredictor(RobotArm2DOF())


def optimizer_of(config):
    """The optimizer ``config.controller`` names, built as the assembly builds it."""
    c = config.controller
    return registry.build("optimizers", c.block(c.optimizer), registry.BuildContext())


def bound(predictor, optimizer, params=(1.0, 1.0), settings=SHORT):
    """An NMPC on ``optimizer`` after reset, and the packed P of one step from X to REF."""
    nmpc = NMPC(predictor, optimizer, settings)
    u0 = RobotArm2DOF().holding_torque(X[0], X[1])
    nmpc.reset(X, u0=u0)
    refs = np.tile(REF, (SHORT.horizon, 1))
    return nmpc, nmpc.pack(X, u0, np.zeros(2), refs, np.asarray(params))


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_one_iteration_takes_the_gauss_newton_qp_step(arm_predictor, rng, formulation):
    nmpc, packed = bound(arm_predictor, Rti(RtiSettings(formulation, compile=False)))
    problem = nmpc.solver_.problem
    gauss_newton = nmpc.gauss_newton_function()
    sqp, _ = bound(arm_predictor, Sqp(SqpSettings(max_iter=1, compile=False)))
    for z0 in (np.zeros(nmpc.n_z), rng.uniform(-5, 5, nmpc.n_z)):
        cost, g, h, _ = (np.asarray(v) for v in gauss_newton(z0, packed))
        step = box_qp(h, g.ravel(), problem.lower - z0, problem.upper - z0)
        result = nmpc.solver_.solve(packed, z0)
        assert result.success and result.status == "improved" and result.n_evals == 1
        np.testing.assert_allclose(result.z, z0 + step, atol=1e-6)
        assert result.cost < cost.item()
        assert result.cost == pytest.approx(nmpc.solver_.evaluate(packed, result.z), rel=1e-12)
        reference = sqp.solver_.solve(packed, z0)  # one SQP iteration, its full step accepted
        np.testing.assert_allclose(result.z, reference.z, atol=1e-6)
        again = nmpc.solver_.solve(packed, z0)  # solve changes no state
        np.testing.assert_array_equal(again.z, result.z)


def test_the_stages_sum_to_the_condensed_cost(arm_predictor, rng):
    nmpc, packed = bound(arm_predictor, Rti(RtiSettings("multiple_shooting", compile=False)))
    shooting = nmpc.solver_.problem.shooting
    assert (shooting.n_stages, shooting.n_controlled, shooting.n_v) == (8, 3, 2)
    for _ in range(3):
        z = rng.uniform(-20, 20, nmpc.n_z)
        state, q, total = shooting.initial(packed), shooting.stage_params(packed), 0.0
        for k in range(shooting.n_stages):
            move = z[2 * k : 2 * k + 2] if k < shooting.n_controlled else np.zeros(2)
            state, rows = shooting.stage(state, move, q[:, k])
            total += float(np.sum(np.asarray(rows) ** 2))
        assert total == pytest.approx(float(nmpc.cost_function(z, packed)), rel=1e-12)


@pytest.mark.parametrize("limited", [False, True], ids=["cost", "cost and limits"])
def test_the_staged_objective_is_the_objective(arm_predictor, rng, limited):
    """Stage by stage (one stage in the generated C) the objective keeps its value, the
    soft limits' penalty included; the condensed RTI evaluates it that way."""
    limits = PositionLimits(lower_deg=(-90.0, -90.0), upper_deg=(18.0, 90.0)) if limited else None
    settings = dataclasses.replace(SHORT, joint_limits=limits)
    nmpc, packed = bound(arm_predictor, Rti(RtiSettings(compile=False)), settings=settings)
    problem = nmpc.solver_.problem
    staged = problem.staged_objective
    assert staged.is_a("MXFunction")
    assert any(f.name() == "nmpc_stage" for f in staged.find_functions())
    penalties = []
    for _ in range(5):
        z = rng.uniform(-20, 20, nmpc.n_z)
        objective = float(problem.objective(z, packed))
        assert float(staged(z, packed)) == pytest.approx(objective, rel=1e-12)
        penalties.append(objective - float(problem.cost(z, packed)))
    assert (max(penalties) > 1.0) == limited  # the limits' penalty is in both
    if not limited:  # with limits the condensed RTI iterates as the soft SQP
        assert nmpc.solver_.cost_function_ is staged


def test_without_the_shooting_form_the_staged_objective_is_the_objective(arm_predictor):
    problem = NMPC(arm_predictor, Sqp(SqpSettings(compile=False)), SHORT).problem()
    assert problem.shooting is None and problem.staged_objective is problem.objective


@pytest.fixture(scope="module")
def ipopt_optimum(arm_predictor):
    nmpc, packed = bound(arm_predictor, Ipopt(IpoptSettings(tol=1e-12, compile=False)))
    result = nmpc.solver_.solve(packed, np.zeros(nmpc.n_z))
    assert result.success
    return result


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_iterated_rti_reaches_the_ipopt_optimum(arm_predictor, ipopt_optimum, formulation):
    settings = RtiSettings(formulation, max_iter=30, xtol=1e-8, compile=False)
    nmpc, packed = bound(arm_predictor, Rti(settings))
    result = nmpc.solver_.solve(packed, np.zeros(nmpc.n_z))
    assert result.success and result.status in ("converged", "stationary")
    assert 1 < result.n_evals < 30
    assert result.cost == pytest.approx(ipopt_optimum.cost, rel=1e-8)
    np.testing.assert_allclose(result.z, ipopt_optimum.z, atol=1e-4)
    # one iteration per solve, each from the last one's answer: the same optimum
    rti, _ = bound(arm_predictor, Rti(RtiSettings(formulation, compile=False)))
    z = np.zeros(nmpc.n_z)
    for _ in range(10):
        z = rti.solver_.solve(packed, z).z
    assert rti.solver_.evaluate(packed, z) == pytest.approx(ipopt_optimum.cost, rel=1e-8)


@pytest.mark.parametrize("detection", ["manual", "auto"])
def test_fatrop_reaches_the_ipopt_optimum(arm_predictor, ipopt_optimum, detection):
    nmpc, packed = bound(arm_predictor, Fatrop(FatropSettings(structure_detection=detection)))
    for z0 in (np.zeros(nmpc.n_z), ipopt_optimum.z + 0.5):  # cold, and warm started
        result = nmpc.solver_.solve(packed, z0)
        assert result.success, result.status
        assert result.cost == pytest.approx(ipopt_optimum.cost, rel=1e-8)
        np.testing.assert_allclose(result.z, ipopt_optimum.z, atol=1e-4)


def test_a_passed_deadline_returns_the_guess(arm_predictor):
    nmpc, packed = bound(arm_predictor, Rti(RtiSettings(compile=False)))
    z0 = np.ones(nmpc.n_z)
    result = nmpc.solver_.solve(packed, z0, deadline=0.0)
    assert result.timed_out and not result.success and result.n_evals == 0
    np.testing.assert_array_equal(result.z, z0)
    assert result.cost == pytest.approx(nmpc.solver_.evaluate(packed, z0))


def step_config(optimizer, settings=None, duration=0.6, **controller):
    """The 2-DOF arm from rest to a step at 0.1 s, short horizons, compile off."""
    block = {"compile": False} if optimizer == "rti" else {}
    return ExperimentConfig.from_dict(
        {
            "duration": duration,
            "reference": {"times": [0.0, 0.1], "angles_deg": [[0.0, 0.0], [20.0, -10.0]]},
            "faults": [{"actuator": 0, "gain": 0.5, "start_time": 0.3}],
            "controller": {
                "predictor": "analytic",
                "optimizer": optimizer,
                optimizer: {**block, **(settings or {})},
                "nmpc": {"horizon": 8, "control_horizon": 3},
                **controller,
            },
        }
    )


def squared_error(result) -> float:
    """Sum over the run of the squared tracking errors, rad^2."""
    return float(np.sum((result.references - result.outputs) ** 2))


def tracking_error_deg(result, seconds=0.15):
    n = int(round(seconds / result.facts.dt))
    return np.rad2deg(np.abs(result.references[-n:] - result.outputs[-n:])).max()


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_rti_tracks_a_step_like_the_sqp(formulation):
    rti = run_experiment(step_config("rti", {"formulation": formulation}))
    sqp = run_experiment(step_config("sqp", {"compile": False}))
    assert np.all(rti.stats["success"]), set(rti.stats["status"])
    assert set(rti.stats["status"]) <= {"improved", "converged", "stationary"}
    assert np.all(rti.stats["n_evals"] <= 1)
    np.testing.assert_allclose(rti.outputs, sqp.outputs, atol=np.deg2rad(0.5))
    assert tracking_error_deg(rti) < 5.0  # of the 20 deg step


@pytest.mark.parametrize(
    "wrappers",
    [
        [{"type": "robust", "scenarios": [[1.0, 1.0], [0.5, 1.0]]}],
        [{"type": "adaptive", "actuators": [0]}],
    ],
)
def test_rti_under_the_fault_tolerant_wrappers(wrappers):
    result = run_experiment(step_config("rti", wrappers=wrappers))
    sqp = run_experiment(step_config("sqp", {"compile": False}, wrappers=wrappers))
    assert np.all(result.stats["success"]) and np.all(np.isfinite(result.states))
    # one iteration per scenario is not the converged worst case: in this transient the
    # robust stack's squared error is 1.21x the SQP's (the adaptive one's the same)
    assert squared_error(result) <= 1.3 * squared_error(sqp)
    if wrappers[0]["type"] == "robust":
        assert set(np.unique(result.stats["n_solves"])) == {2}
    else:
        assert np.isfinite(result.stats["gain_hat"][-1, 0])


def test_rti_with_the_one_sample_delay():
    plain = run_experiment(step_config("rti"))
    delayed = run_experiment(step_config("rti", delay="one_sample"))
    assert np.all(delayed.stats["success"])
    assert tracking_error_deg(delayed) < 5.0
    # the input is applied one sample later than it is computed
    assert not np.allclose(plain.inputs, delayed.inputs)


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_rti_with_the_disturbance_observer_removes_a_torque_bias(formulation):
    config = ExperimentConfig.from_dict(
        {
            "duration": 2.0,
            "reference": {"times": [0.0], "angles_deg": [[30.0, -20.0]]},
            "plant": {"initial_state": [float(np.deg2rad(30)), float(np.deg2rad(-20)), 0, 0]},
            "faults": [
                {"type": "bias", "actuator": a, "torque": b, "start_time": 0.3}
                for a, b in enumerate((15.0, -5.0))
            ],
            "controller": {
                "predictor": "analytic",
                "optimizer": "rti",
                "rti": {"formulation": formulation, "compile": False},
                "nmpc": {"horizon": 8, "control_horizon": 3, "offset": "disturbance_observer"},
            },
        }
    )
    result = run_experiment(config)
    assert np.all(result.stats["success"])
    assert tracking_error_deg(result, 0.3) < 1e-2
    np.testing.assert_allclose(result.stats["disturbance"][-1], (15.0, -5.0), atol=0.05)


def test_yaml_selects_rti_and_fatrop():
    text = """
    controller:
      optimizer: rti
      rti: {formulation: multiple_shooting, max_iter: 2, compile: false}
      fatrop: {structure_detection: auto, max_iter: 20}
    """
    config = ExperimentConfig.from_dict(yaml.safe_load(text))
    optimizer = optimizer_of(config)
    assert isinstance(optimizer, Rti) and optimizer.name == "rti"
    assert optimizer.settings == RtiSettings("multiple_shooting", max_iter=2, compile=False)
    assert optimizer.uses == {"shooting"}
    other = dataclasses.replace(config.controller, optimizer="fatrop")
    fatrop = optimizer_of(dataclasses.replace(config, controller=other))
    assert isinstance(fatrop, Fatrop)
    assert fatrop.settings == FatropSettings(structure_detection="auto", max_iter=20)
    assert ExperimentConfig().controller.rti == RtiSettings()


@pytest.mark.parametrize(
    "block, message",
    [
        ({"rti": {"formulation": "sparse"}}, "controller.rti.formulation: expected one of"),
        ({"rti": {"qp_solver": "gurobi"}}, "controller.rti.qp_solver: expected one of daqp"),
        ({"rti": {"max_iter": 0}}, "controller.rti.max_iter: must be >= 1"),
        ({"fatrop": {"structure_detection": "x"}}, "controller.fatrop.structure_detection"),
    ],
)
def test_config_errors_name_the_key(block, message):
    with pytest.raises(ConfigError, match=message):
        ExperimentConfig.from_dict({"controller": block})


def test_the_structured_optimizers_need_the_shooting_form(arm_predictor):
    nmpc = NMPC(arm_predictor, Sqp(), SHORT)
    problem = nmpc.problem()  # without the multiple-shooting form
    with pytest.raises(ValueError) as error:
        Fatrop().setup(problem)
    assert str(error.value) == (
        "fatrop needs the problem's multiple-shooting form (Problem.shooting, given by the "
        "NMPC); got none"
    )
    with pytest.raises(ValueError) as error:
        Rti(RtiSettings("multiple_shooting")).setup(problem)
    assert str(error.value) == (
        "rti with formulation: multiple_shooting needs the problem's multiple-shooting form "
        "(Problem.shooting, given by the NMPC); got none"
    )


def test_condensed_rti_needs_the_costs_residuals(arm_predictor):
    problem = dataclasses.replace(
        NMPC(arm_predictor, Sqp(), SHORT).problem(), residuals=None, gauss_newton=None
    )
    with pytest.raises(ValueError) as error:
        Rti(RtiSettings(compile=False)).setup(problem)
    assert str(error.value) == (
        "rti needs the cost's residuals (Problem.residuals or Problem.gauss_newton, given by "
        "the NMPC); got none"
    )


def test_the_gauss_newton_function_skips_the_held_disturbances_and_keeps_its_values(
    arm_predictor, rng
):
    """With the disturbance observer the model holds d: its states' sensitivities stay
    zero, left out of the stage's Jacobian; D'r and D'D still match the residuals'."""
    s = dataclasses.replace(SHORT, offset="disturbance_observer")
    nmpc = NMPC(arm_predictor, Rti(RtiSettings(compile=False)), s)
    model = nmpc.predictor  # [x, d]
    x, u, p = ca.SX.sym("x", 6), ca.SX.sym("u", 2), ca.SX.sym("p", 2)
    assert moving_states(model.function(x, u, p), x) == [0, 1, 2, 3]
    gn, residuals = nmpc.gauss_newton_function(), nmpc.residual_function()
    stage = gn.find_functions()[0]
    assert stage.name() == "nmpc_sens_step"
    z_sym, p_sym = ca.SX.sym("z", nmpc.n_z), ca.SX.sym("P", residuals.nnz_in(1))
    jac = ca.Function("residual_jac", [z_sym, p_sym], [ca.jacobian(residuals(z_sym, p_sym), z_sym)])
    for _ in range(3):
        z = rng.uniform(-5, 5, nmpc.n_z)
        state = np.concatenate([X, rng.normal(size=2) * 3])  # [x, d]
        packed = nmpc.pack(
            state, rng.normal(size=2) * 10, np.zeros(2), rng.normal(size=(s.horizon, 2)),
            rng.uniform(0.5, 1.0, 2),
        )  # fmt: skip
        r, d = np.asarray(residuals(z, packed)).ravel(), np.asarray(jac(z, packed))
        cost, g, h, _ = (np.asarray(v) for v in gn(z, packed))
        assert cost.item() == pytest.approx(r @ r, rel=1e-12)
        np.testing.assert_allclose(g.ravel(), d.T @ r, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(h, d.T @ d, rtol=1e-9, atol=1e-9)


def fatrop(predictor, settings=None, nmpc_settings=SHORT):
    """An NMPC on FATROP (default settings) after reset, and its P of one step to REF."""
    return bound(predictor, Fatrop(settings or FatropSettings()), settings=nmpc_settings)


@pytest.fixture(scope="module")
def fatrop_optimum(arm_predictor):
    nmpc, packed = fatrop(arm_predictor)
    return nmpc.solver_.solve(packed, np.zeros(nmpc.n_z))


def test_a_solve_reports_fatrops_status_its_iterations_and_its_time(arm_predictor, fatrop_optimum):
    nmpc, packed = fatrop(arm_predictor)
    start = time.perf_counter()
    result = nmpc.solver_.solve(packed, np.zeros(nmpc.n_z))
    wall = time.perf_counter() - start
    assert result.success and result.status == "SOLVER_RET_SUCCESS"
    assert result.n_evals == nmpc.solver_._solver.stats()["iter_count"] > 1
    assert 0 < result.solve_time <= wall and not result.timed_out
    assert result.cost == pytest.approx(nmpc.solver_.evaluate(packed, result.z), rel=1e-12)


def test_a_warm_start_from_the_optimum_takes_fewer_iterations(arm_predictor, fatrop_optimum):
    """From the optimum the warm start's small barrier (mu_init 1e-4) and bound push
    save iterations against FATROP's defaults from the same guess, and the guess itself
    against a start from zero moves."""
    warm, packed = fatrop(arm_predictor)
    cold, _ = fatrop(arm_predictor, FatropSettings(warm_start=False))
    from_optimum = warm.solver_.solve(packed, fatrop_optimum.z)
    defaults = cold.solver_.solve(packed, fatrop_optimum.z)
    assert from_optimum.success and defaults.success
    assert from_optimum.n_evals < defaults.n_evals
    assert from_optimum.n_evals < fatrop_optimum.n_evals
    np.testing.assert_allclose(from_optimum.z, fatrop_optimum.z, atol=1e-4)


def test_a_passed_deadline_returns_the_clipped_guess_with_its_cost(arm_predictor):
    nmpc, packed = fatrop(arm_predictor)
    z0 = np.full(nmpc.n_z, 1e6)  # beyond the move bounds
    result = nmpc.solver_.solve(packed, z0, deadline=time.perf_counter() - 1.0)
    clipped = np.clip(z0, nmpc.problem().lower, nmpc.problem().upper)
    np.testing.assert_array_equal(result.z, clipped)
    assert result.success is False and result.timed_out
    assert (result.status, result.n_evals, result.solve_time) == ("deadline_reached", 0, 0.0)
    assert result.cost == pytest.approx(nmpc.solver_.evaluate(packed, clipped))


def test_a_solve_that_raises_is_a_failure_that_names_the_error(arm_predictor, caplog):
    nmpc, packed = fatrop(arm_predictor)

    def broken(**kwargs):
        raise RuntimeError("boom")

    nmpc.solver_._solver = broken
    with caplog.at_level(logging.DEBUG, logger="toolbox.controllers.optimizers.fatrop"):
        result = nmpc.solver_.solve(packed, np.zeros(nmpc.n_z))
    assert (result.success, result.status, result.n_evals) == (False, "error: boom", 0)
    assert np.isnan(result.cost) and result.solve_time > 0
    assert "FATROP failed: boom" in caplog.messages


def test_with_soft_joint_limits_the_slacks_are_stage_controls_and_the_solve_succeeds(arm_predictor):
    """Joint 1 starts at 17.2 deg moving up at 29 deg/s towards a reference of 40 deg and
    a limit of 18 deg: the limit binds, and costs the tracking."""
    limits = PositionLimits(lower_deg=(-90.0, -90.0), upper_deg=(18.0, 90.0))
    nmpc, packed = fatrop(
        arm_predictor, nmpc_settings=dataclasses.replace(SHORT, joint_limits=limits)
    )
    result = nmpc.solver_.solve(packed, np.zeros(nmpc.n_z))
    assert result.success and result.status == "SOLVER_RET_SUCCESS"
    free, free_packed = fatrop(arm_predictor)
    unlimited = free.solver_.solve(free_packed, np.zeros(free.n_z))
    assert result.cost > unlimited.cost + 1.0
    assert not np.allclose(result.z, unlimited.z, atol=1e-3)
