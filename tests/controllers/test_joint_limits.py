"""Soft joint limits and velocity tracking in the NMPC, with every optimizer and the wrappers."""

import dataclasses
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.controllers import NMPC, Adaptive, Bobyqa, Ipopt, Robust, Sqp
from toolbox.controllers.adaptive import AdaptiveSettings
from toolbox.controllers.nmpc import NMPCSettings, PositionLimits, VelocityLimits
from toolbox.controllers.optimizers import (
    BobyqaSettings,
    Fatrop,
    FatropSettings,
    IpoptSettings,
    SoftInequalities,
    SqpSettings,
)
from toolbox.controllers.optimizers.rti import Rti, RtiSettings
from toolbox.experiment import Rig, build_plant, build_stack, run_closed_loop
from toolbox.models import RobotArm2DOF
from toolbox.predictors import AnalyticPredictor
from toolbox.references import StepReference, WaypointReference

ROOT = Path(__file__).resolve().parents[2]
#: joint 1 may not pass 20 deg; the reference asks for 40 (20 past it), joint 2 is free
LIMITS = PositionLimits(lower_deg=(-90.0, -90.0), upper_deg=(20.0, 90.0))
PAST_THE_LIMIT = StepReference(times=(0.0,), angles_deg=((40.0, -20.0),))
OPTIMIZERS = {
    "ipopt": Ipopt(IpoptSettings(compile=False)),
    "sqp": Sqp(SqpSettings(compile=False)),
    "bobyqa": Bobyqa(BobyqaSettings(compile=False)),
    "rti": Rti(RtiSettings(compile=False)),
    "fatrop": Fatrop(FatropSettings()),
    "rti_multiple_shooting": Rti(RtiSettings("multiple_shooting", compile=False)),
}


def settings(**changes):
    base = {
        "horizon": 10,
        "control_horizon": 3,
        "tracking_weights": (0.07, 1.4),
        "change_weights": (900.0, 900.0),
    }
    return NMPCSettings(**{**base, **changes})


def nmpc(plant, optimizer, s, **options):
    predictor = AnalyticPredictor(plant)
    limits = {"output_index": plant.output_index, "input_limits": plant.input_limits}
    return NMPC(predictor, optimizer, s, **limits, **options)


@pytest.mark.parametrize("name", sorted(OPTIMIZERS))
def test_the_arm_stays_within_a_limit_the_reference_passes(name):
    plant = RobotArm2DOF()
    result = run_closed_loop(
        Rig(plant, nmpc(plant, OPTIMIZERS[name], settings(joint_limits=LIMITS)), PAST_THE_LIMIT),
        2.5,
    )
    angles = np.rad2deg(result.outputs)
    assert angles[:, 0].max() <= 20.0 + 0.5
    assert angles[-1, 0] == pytest.approx(20.0, abs=0.5)  # as close as it may get
    assert angles[-1, 1] == pytest.approx(-20.0, abs=0.5)  # the free joint tracks
    unlimited = run_closed_loop(
        Rig(plant, nmpc(plant, OPTIMIZERS[name], settings()), PAST_THE_LIMIT), 1.0
    )
    assert np.rad2deg(unlimited.outputs[:, 0]).max() > 30.0  # without the limit it goes past


@pytest.mark.parametrize("name", ["sqp", "rti_multiple_shooting"])
def test_velocity_limits_hold(name):
    plant = RobotArm2DOF()
    s = settings(velocity_limits=VelocityLimits(max_deg_s=(30.0, 30.0)))
    controller = nmpc(plant, OPTIMIZERS[name], s)
    result = run_closed_loop(Rig(plant, controller, PAST_THE_LIMIT), 2.0)
    speeds = np.rad2deg(result.states[:, 2:])
    assert np.abs(speeds).max() <= 30.0 + 1.0
    assert np.rad2deg(result.outputs[-1, 1]) < -10.0  # it still moves toward the reference


@pytest.mark.parametrize("name", ["sqp", "rti_multiple_shooting"])
def test_robust_and_adaptive_wrappers_keep_the_limits(name):
    plant = RobotArm2DOF()
    inner = nmpc(plant, OPTIMIZERS[name], settings(joint_limits=LIMITS))
    stack = Adaptive(Robust(inner, [(1.0, 1.0), (0.8, 1.0)]), AdaptiveSettings(actuators=(0,)))
    result = run_closed_loop(Rig(plant, stack, PAST_THE_LIMIT), 1.5)
    assert np.rad2deg(result.outputs[:, 0]).max() <= 20.5


def test_the_soft_problem_reports_the_exact_penalty_objective(rng):
    plant = RobotArm2DOF()
    controller = nmpc(plant, Ipopt(IpoptSettings(compile=False)), settings(joint_limits=LIMITS))
    problem = controller.problem()
    soft = problem.inequalities
    assert soft.n_g == 2 * 2 * 10  # two finite bounds per joint and stage
    z = rng.uniform(-5, 5, controller.n_z)
    packed = controller.pack(
        [0.5, 0.0, 1.0, 0.0], [0.0, 0.0], [0.0, 0.0], np.full((10, 2), 0.7), [1.0, 1.0]
    )
    g = np.asarray(soft.function(z, packed)).ravel()
    penalty = soft.l1 * np.maximum(g, 0).sum() + soft.l2 * (np.maximum(g, 0) ** 2).sum()
    assert penalty > 0  # the first state is past the 20 deg limit (0.5 rad = 29 deg)
    cost = float(problem.cost(z, packed))
    assert float(problem.objective(z, packed)) == pytest.approx(cost + penalty, rel=1e-12)
    # the linearization's Jacobian is the one of g
    value, jac = (np.asarray(v) for v in soft.linearization()(z, packed))
    h = 1e-6
    step = np.zeros(controller.n_z)
    step[0] = h
    fd = (soft.function(z + step, packed) - soft.function(z - step, packed)) / (2 * h)
    np.testing.assert_allclose(jac[:, 0], np.asarray(fd).ravel(), atol=1e-6)
    np.testing.assert_allclose(value.ravel(), g)
    # the sensitivity-based linearization is the Jacobian of the expanded rollout
    generic = SoftInequalities(soft.function, 1.0).linearization()
    for zz in (z, 0.1 * z):
        want = [np.asarray(v) for v in generic(zz, packed)]
        got = [np.asarray(v) for v in soft.linearization()(zz, packed)]
        np.testing.assert_allclose(got[0], want[0], atol=1e-10)
        np.testing.assert_allclose(got[1], want[1], rtol=1e-8, atol=1e-8)


def test_no_limits_leave_the_problem_as_it_was():
    plant = RobotArm2DOF()
    controller = nmpc(plant, Bobyqa(), settings())
    problem = controller.problem()
    assert problem.inequalities is None and problem.objective is problem.cost


def test_gauss_newton_with_velocity_weights_matches_the_residual_jacobian(rng):
    plant = RobotArm2DOF()
    controller = nmpc(plant, Bobyqa(), settings(velocity_weights=(0.01, 0.02)))
    assert controller.reference_velocities and controller.velocity_index == (2, 3)
    gn, residuals = controller.gauss_newton_function(), controller.residual_function()
    z_sym, p_sym = ca.SX.sym("z", controller.n_z), ca.SX.sym("p", residuals.nnz_in(1))
    jac = ca.Function("residual_jac", [z_sym, p_sym], [ca.jacobian(residuals(z_sym, p_sym), z_sym)])
    z = rng.uniform(-15, 15, controller.n_z)
    packed = controller.pack(
        rng.normal(size=4), rng.normal(size=2) * 20, [0.01, -0.02], rng.normal(size=(10, 4)),
        [1.0, 0.7],
    )  # fmt: skip
    r, d = np.asarray(residuals(z, packed)).ravel(), np.asarray(jac(z, packed))
    cost, g, h, _ = (np.asarray(v) for v in gn(z, packed))
    assert r.size == controller.n_z + 10 * 6  # moves, then tracking, change, velocity rows
    assert cost.item() == pytest.approx(r @ r, rel=1e-12)
    np.testing.assert_allclose(g.ravel(), d.T @ r, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(h, d.T @ d, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name", ["sqp", "rti_multiple_shooting"])
def test_velocity_tracking_follows_a_ramp_more_closely(name):
    plant = RobotArm2DOF()
    ramp = WaypointReference(
        times=(0.0, 1.5), angles_deg=((0.0, 0.0), (30.0, -30.0)), profile="linear"
    )
    errors = {}
    for weights in (None, (0.05, 0.05)):
        controller = nmpc(plant, OPTIMIZERS[name], settings(velocity_weights=weights))
        result = run_closed_loop(Rig(plant, controller, ramp), 1.5)
        middle = slice(30, 90)  # 0.45 s to 1.35 s, on the ramp
        speed_error = result.states[middle, 2:] - ramp.velocity(result.time[middle])
        errors[weights] = float(np.sqrt(np.mean(speed_error**2)))
    assert errors[(0.05, 0.05)] < 0.8 * errors[None]


def config_with(nmpc_block):
    return ExperimentConfig.from_dict(
        {"controller": {"optimizer": "sqp", "sqp": {"compile": False}, "nmpc": nmpc_block}}
    )


@pytest.mark.parametrize(
    ("block", "message"),
    [
        ({"joint_limits": "urdf"}, "controller.nmpc.joint_limits: the plant declares no joint"),
        ({"velocity_limits": "urdf"}, "controller.nmpc.velocity_limits: the plant declares no"),
        ({"joint_limits": {"lower_deg": [0], "upper_deg": [1]}}, "lower_deg: expected 2"),
        ({"velocity_limits": {"max_deg_s": [10, 10, 10]}}, "velocity_limits.max_deg_s: expected 2"),
        ({"velocity_weights": [1.0]}, "controller.nmpc.velocity_weights: expected 2"),
    ],
)  # fmt: skip
def test_bad_limits_name_the_key(block, message):
    config = config_with(block)
    with pytest.raises(ConfigError, match=message):
        build_stack(config, build_plant(config.plant, config.faults, config.base_dir))


@pytest.mark.parametrize(
    ("block", "message"),
    [
        ({"joint_limits": "pandas"}, "controller.nmpc.joint_limits"),
        ({"joint_limits": {"lower_deg": [5, 0], "upper_deg": [1, 2]}}, "lower_deg"),
        ({"velocity_limits": {"max_deg_s": [0, 1]}}, "velocity_limits: .*must be > 0 deg/s"),
        ({"limit_weight": 0}, "controller.nmpc.limit_weight: must be > 0"),
        ({"velocity_weights": [-1, 0]}, "velocity_weights"),
    ],
)
def test_bad_limit_values_are_rejected_when_read(block, message):
    with pytest.raises(ConfigError, match=message):
        config_with(block)


def test_limits_round_trip_through_the_dump():
    dumped = config_with({}).to_dict()["controller"]["nmpc"]
    assert dumped["joint_limits"] == dumped["velocity_limits"] == "none"
    block = {"joint_limits": {"lower_deg": [-10, -10], "upper_deg": [10, 10]}, "limit_weight": 50.0}
    config = config_with(block)
    assert config.to_dict()["controller"]["nmpc"]["joint_limits"] == block["joint_limits"]
    assert ExperimentConfig.from_dict(config.to_dict()) == config


def test_urdf_limits_come_from_the_plant():
    config = ExperimentConfig.from_dict(
        {
            "plant": {"type": "urdf", "urdf": str(ROOT / "examples/robots/arm3dof.urdf")},
            "reference": {"times": [0.0], "angles_deg": [[0.0, 0.0, 0.0]]},
            "controller": {
                "optimizer": "bobyqa",
                "bobyqa": {"compile": False},
                "nmpc": {"horizon": 3, "control_horizon": 1, "joint_limits": "urdf",
                         "velocity_limits": "urdf", "move_max": [5.0, 5.0, 5.0]},
            },
        }
    )  # fmt: skip
    plant = build_plant(config.plant, config.faults, config.base_dir)
    lower, upper, speed = build_stack(config, plant).unwrapped.limits_
    np.testing.assert_allclose(lower, plant.position_limits[0])
    np.testing.assert_allclose(upper, plant.position_limits[1])
    np.testing.assert_allclose(speed, plant.velocity_limits)


@pytest.mark.parametrize("name", ["ipopt", "sqp"])
def test_limits_under_a_time_budget(name):
    """The deadline paths (IPOPT's callback sized for the slacks and constraints, the SQP's
    check per iteration) run with the limits, and a generous budget changes nothing."""
    plant = RobotArm2DOF()
    s = settings(joint_limits=LIMITS)
    timed = run_closed_loop(
        Rig(plant, nmpc(plant, OPTIMIZERS[name], s, time_budget=10.0), PAST_THE_LIMIT), 0.3
    )
    free = run_closed_loop(Rig(plant, nmpc(plant, OPTIMIZERS[name], s), PAST_THE_LIMIT), 0.3)
    np.testing.assert_allclose(timed.states, free.states, atol=1e-9)
    assert not timed.stats["deadline_missed"].any()


def test_rti_with_limits_needs_a_general_qp_in_its_condensed_form():
    plant = RobotArm2DOF()
    limited = settings(joint_limits=LIMITS)
    with pytest.raises(ValueError, match="general inequalities"):
        nmpc(plant, Rti(RtiSettings(qp_solver="osqp", compile=False)), limited).build()
    nmpc(plant, Rti(RtiSettings("multiple_shooting", compile=False)), limited).build()


def stage_sums(shooting, z, packed):
    """Sum of squares of the stages' rows and their limit rows, stacked, along the
    forward simulation of the moves z."""
    state, q, total, rows_g = shooting.initial(packed), shooting.stage_params(packed), 0.0, []
    n_v = shooting.n_v
    for k in range(shooting.n_stages):
        move = z[k * n_v : (k + 1) * n_v] if k < shooting.n_controlled else np.zeros(n_v)
        state, rows = shooting.stage(state, move, q[:, k])
        total += float(np.sum(np.asarray(rows) ** 2))
        if shooting.limits is not None:
            rows_g.append(np.asarray(shooting.limits(state, q[:, k])).ravel())
    return total, np.concatenate(rows_g) if rows_g else np.zeros(0)


def test_the_stages_sum_to_the_objective_with_velocity_weights_and_limits(rng):
    """The multiple-shooting form is J(z, P) and g(z, P) stage by stage, so its
    objective (with the slacks at max(g, 0)) is the single-shooting one."""
    plant = RobotArm2DOF()
    s = settings(
        velocity_weights=(0.01, 0.02),
        joint_limits=LIMITS,
        velocity_limits=VelocityLimits(max_deg_s=(30.0, 60.0)),
    )
    controller = nmpc(plant, Bobyqa(), s)
    problem = controller.problem(frozenset({"shooting"}))
    shooting, soft = problem.shooting, problem.inequalities
    assert shooting.n_g == 2 * 2 + 2 * 2  # two position bounds and two speed rows per joint
    assert shooting.stage.nnz_in(2) == 2 + 4 + 2  # e, [r(k+1), dr(k+1)], p
    for _ in range(3):
        z = rng.uniform(-15, 15, controller.n_z)
        packed = controller.pack(
            [0.5, 0.0, 1.0, -0.5], rng.normal(size=2) * 10, [0.01, -0.02],
            rng.normal(size=(10, 4)), [1.0, 0.7],
        )  # fmt: skip
        total, g = stage_sums(shooting, z, packed)
        assert total == pytest.approx(float(problem.cost(z, packed)), rel=1e-12)
        np.testing.assert_allclose(g, np.asarray(soft.function(z, packed)).ravel(), atol=1e-9)
        assert np.max(g) > 0  # past the 20 deg limit at first (0.5 rad), and too fast
        penalty = float(soft.penalty(g))
        objective = float(problem.objective(z, packed))
        assert total + penalty == pytest.approx(objective, rel=1e-12)


def test_without_limits_the_shooting_form_has_none(rng):
    plant = RobotArm2DOF()
    problem = nmpc(plant, Bobyqa(), settings()).problem(frozenset({"shooting"}))
    assert problem.shooting.limits is None and problem.shooting.n_g == 0


@pytest.fixture(scope="module")
def limited_optimum():
    """An NMPC step from rest with the limit binding, and IPOPT's optimum of it."""
    plant = RobotArm2DOF()
    controller = nmpc(plant, Ipopt(IpoptSettings(tol=1e-12, compile=False)),
                      settings(joint_limits=LIMITS))  # fmt: skip
    x = np.array([0.3, -0.2, 0.0, 0.0])
    u0 = plant.holding_torque(0.3, -0.2)
    controller.reset(x, u0=u0)
    packed = controller.pack(x, u0, np.zeros(2), np.tile(np.deg2rad([40.0, -20.0]), (10, 1)),
                             [1.0, 1.0])  # fmt: skip
    result = controller.solver_.solve(packed, np.zeros(controller.n_z))
    assert result.success
    return x, u0, packed, result


@pytest.mark.parametrize(
    "optimizer",
    [
        Fatrop(FatropSettings()),
        Rti(RtiSettings("multiple_shooting", max_iter=30, xtol=1e-8, compile=False)),
    ],
    ids=["fatrop", "rti_multiple_shooting"],
)
def test_the_multiple_shooting_optimizers_reach_the_ipopt_optimum_with_limits(
    limited_optimum, optimizer
):
    x, u0, packed, optimum = limited_optimum
    plant = RobotArm2DOF()
    controller = nmpc(plant, optimizer, settings(joint_limits=LIMITS))
    controller.reset(x, u0=u0)
    result = controller.solver_.solve(packed, np.zeros(controller.n_z))
    assert result.success, result.status
    assert result.cost == pytest.approx(optimum.cost, rel=1e-6)
    np.testing.assert_allclose(result.z, optimum.z, atol=1e-3)


def test_a_shooting_form_without_the_problems_limits_is_refused():
    """A structured optimizer must not drop the limits: a Problem whose shooting form
    does not carry its inequalities stage by stage is refused."""
    plant = RobotArm2DOF()
    with_limits = nmpc(plant, Bobyqa(), settings(joint_limits=LIMITS)).problem(
        frozenset({"shooting"})
    )
    without = nmpc(plant, Bobyqa(), settings()).problem(frozenset({"shooting"}))
    with pytest.raises(ValueError, match="inequality rows stage by stage"):
        dataclasses.replace(with_limits, shooting=without.shooting)


@pytest.mark.parametrize(
    "optimizer",
    [{"optimizer": "fatrop"},
     {"optimizer": "rti", "rti": {"formulation": "multiple_shooting", "compile": False}}],
    ids=["fatrop", "rti_multiple_shooting"],
)  # fmt: skip
def test_the_multiple_shooting_optimizers_take_velocity_weights_and_limits_from_yaml(optimizer):
    block = {"horizon": 5, "control_horizon": 2, "velocity_weights": [0.01, 0.01],
             "joint_limits": {"lower_deg": [-90, -90], "upper_deg": [20, 90]},
             "velocity_limits": {"max_deg_s": [90, 90]}}  # fmt: skip
    config = ExperimentConfig.from_dict({"controller": {**optimizer, "nmpc": block}})
    controller = build_stack(config, build_plant(config.plant, config.faults)).unwrapped.build()
    shooting = controller.solver_.problem.shooting
    assert shooting.n_g == 2 * 2 + 2 * 2 and shooting.stage.nnz_in(2) == 2 + 4 + 2


def test_velocity_limits_must_be_positive_and_name_their_key():
    assert VelocityLimits(max_deg_s=(0.5, 1e-9)).max_deg_s == (0.5, 1e-9)
    with pytest.raises(ConfigError) as error:
        VelocityLimits(max_deg_s=(30.0, 0.0))
    assert (error.value.path, error.value.message) == (
        "max_deg_s",
        "must be > 0 deg/s, got [30.0, 0.0]",
    )


def test_velocity_limits_without_a_velocity_state_are_refused():
    from toolbox.controllers.nmpc_problem import build_limits, build_shooting

    arm = RobotArm2DOF()
    s = settings(velocity_limits=VelocityLimits(max_deg_s=(30.0, 30.0)))
    s = s.sized(2, 2, arm.input_limits)
    predictor = AnalyticPredictor(arm)
    bounds = (np.full(2, -np.inf), np.full(2, np.inf), np.full(2, 0.5))
    for build in (build_limits, build_shooting):
        with pytest.raises(ValueError) as error:
            build(predictor, s, (0, 1), velocity_index=None, bounds=bounds)
        assert str(error.value) == "velocity limits need a state [q, dq] (velocity_index)"
