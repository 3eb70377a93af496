from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from toolbox.models import ActuatorFault, ArmParams, Plant, RobotArm2DOF, actuator_gains
from toolbox.models.base import rk4
from toolbox.models.urdf_arm import UrdfArm

URDF_2DOF = Path(__file__).parents[2] / "examples/robots/arm2dof.urdf"


def test_holding_torques_match_spec_and_give_zero_acceleration():
    arm = RobotArm2DOF()
    cases = [((60, 0), (38.2307, 12.7436)), ((45, -45), (20.8102, 0.0))]
    for angles_deg, tau in cases:
        th = np.deg2rad(angles_deg)
        np.testing.assert_allclose(arm.holding_torque(*th), tau, atol=1e-4)
        dx = arm.rhs(np.array([*th, 0.0, 0.0]), np.array(tau))
        np.testing.assert_allclose(dx, 0.0, atol=1e-3)
        dx = arm.rhs(np.array([*th, 0.0, 0.0]), arm.holding_torque(*th))
        np.testing.assert_allclose(dx, 0.0, atol=1e-12)


def test_rhs_shape_and_bad_shapes():
    arm = RobotArm2DOF()
    assert arm.rhs(np.zeros(4), np.zeros(2)).shape == (4,)
    with pytest.raises(ValueError, match=r"state must have shape \(4,\)"):
        arm.rhs(np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match=r"input must have shape \(2,\)"):
        arm.rhs(np.zeros(4), np.zeros(3))


def test_energy_is_conserved_without_friction_and_torque():
    arm = RobotArm2DOF(ArmParams(beta=0.0), n_substeps=20)
    x = arm.reset(np.array([0.8, -0.5, 1.0, 2.0]))
    e0 = arm.energy(x)
    for _ in range(200):  # 3 s
        x = arm.step(np.zeros(2))
    assert abs(arm.energy(x) - e0) < 1e-6 * max(1.0, abs(e0))


def test_paper_coriolis_typo_would_not_conserve_energy():
    # the corrected term (dth1^2 on joint 2) is what makes the test above pass
    arm = RobotArm2DOF(ArmParams(beta=0.0))
    x = np.array([0.3, 0.9, 2.0, -1.0])
    dx = arm.rhs(x, np.zeros(2))
    m = np.asarray(ca.evalf(arm.mass_matrix(x[1])))
    # power balance: d/dt(T + U) = dth' M ddth + 1/2 dth' Mdot dth + dU/dt = 0
    h = arm.params.m2 * arm.params.l1 * arm.params.l2 * np.sin(x[1])
    mdot = -h * x[3] * np.array([[2, 1], [1, 0]])
    p = arm.params
    du = p.g * (
        (p.m1 + p.m2) * p.l1 * np.sin(x[0]) * x[2]
        + p.m2 * p.l2 * np.sin(x[0] + x[1]) * (x[2] + x[3])
    )
    power = x[2:] @ m @ dx[2:] + 0.5 * x[2:] @ mdot @ x[2:] + du
    assert abs(power) < 1e-9


def test_integrator_matches_tight_cvodes_reference():
    arm = RobotArm2DOF()
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u", 2)
    ref = ca.integrator(
        "ref",
        "cvodes",
        {"x": x, "p": u, "ode": arm.rhs_symbolic(x, u)},
        0.0,
        arm.dt,
        {"abstol": 1e-13, "reltol": 1e-13},
    )
    rng = np.random.default_rng(0)
    for _ in range(20):
        x0 = np.concatenate([rng.uniform(-1, 1, 2), rng.uniform(-3, 3, 2)])
        tau = rng.uniform(-60, 60, 2)
        arm.reset(x0)
        x1 = arm.step(tau)
        x_ref = np.asarray(ref(x0=x0, p=tau)["xf"]).ravel()
        assert np.max(np.abs(x1[:2] - x_ref[:2])) < 1e-8


def test_faults_scale_the_torque_from_their_start_time():
    faults = [ActuatorFault(0, 0.5, 0.03), ActuatorFault(1, 0.8, 0.06)]
    np.testing.assert_allclose(actuator_gains(faults, 0.0, 2), [1, 1])
    np.testing.assert_allclose(actuator_gains(faults, 0.03, 2), [0.5, 1])
    np.testing.assert_allclose(actuator_gains(faults, 0.1, 2), [0.5, 0.8])
    healthy = RobotArm2DOF()
    faulty = RobotArm2DOF(faults=[ActuatorFault(0, 0.5, 0.0)])
    healthy.reset()
    faulty.reset()
    np.testing.assert_allclose(
        faulty.step(np.array([10.0, 2.0])), healthy.step(np.array([5.0, 2.0])), atol=1e-14
    )


def test_fault_validation():
    with pytest.raises(ValueError, match="gain must be >= 0"):
        ActuatorFault(0, -0.1, 1.0)
    with pytest.raises(
        ValueError, match=r"faults\[1\].actuator: the plant has 2 inputs \(tau1, tau2\), got 2"
    ):
        RobotArm2DOF(faults=[ActuatorFault(0, 0.5, 1.0), ActuatorFault(2, 0.5, 1.0)])
    with pytest.raises(ValueError, match="ArmParams.m1 must be > 0"):
        ArmParams(m1=0)


def test_input_limits_are_the_actuators_and_unbounded_by_default():
    lo, hi = RobotArm2DOF().input_limits
    np.testing.assert_array_equal(lo, [-120.0, -60.0])
    np.testing.assert_array_equal(hi, [120.0, 60.0])

    class Free(RobotArm2DOF):
        input_limits = Plant.input_limits

    lo, hi = Free().input_limits
    assert np.all(np.isneginf(lo)) and np.all(np.isposinf(hi)) and lo.shape == (2,)


@pytest.mark.parametrize("make", [RobotArm2DOF, lambda: UrdfArm(URDF_2DOF, dt=0.015)])
def test_the_step_is_rk4_of_the_plant_equations_bit_for_bit(make):
    plant = make()
    x, u = ca.SX.sym("x", plant.n_x), ca.SX.sym("u", plant.n_u)
    direct = ca.Function(
        "direct", [x, u], [rk4(plant.rhs_symbolic, x, u, plant.dt, plant.n_substeps)]
    )
    rng = np.random.default_rng(3)
    for _ in range(200):
        xv, uv = rng.normal(size=plant.n_x) * 2, rng.normal(size=plant.n_u) * 10
        fast = np.asarray(plant.step_function(xv, uv, np.ones(plant.n_u))).ravel()
        assert np.array_equal(fast, np.asarray(direct(xv, uv)).ravel())
