import numpy as np
import pytest

from toolbox.models import RobotArm2DOF
from toolbox.predictors import AnalyticPredictor


def test_casadi_and_numeric_calls_agree():
    predictor = AnalyticPredictor(RobotArm2DOF())
    rng = np.random.default_rng(1)
    for _ in range(10):
        x, u, p = rng.normal(size=4), rng.normal(size=2) * 20, rng.uniform(0.5, 1, 2)
        np.testing.assert_allclose(
            predictor.step(x, u, p), np.asarray(predictor.function(x, u, p)).ravel(), atol=1e-14
        )


def test_close_to_plant_and_input_gain_scales_torque():
    plant = RobotArm2DOF()
    predictor = AnalyticPredictor(plant)
    x, u = np.array([0.2, -0.3, 0.5, 1.0]), np.array([20.0, -5.0])
    plant.reset(x)
    assert np.max(np.abs(predictor.step(x, u) - plant.step(u))) < 1e-4
    np.testing.assert_allclose(
        predictor.step(x, u, np.array([0.5, 1.0])),
        predictor.step(x, u * np.array([0.5, 1.0])),
        atol=1e-14,
    )


def test_bad_shapes_are_named():
    predictor = AnalyticPredictor(RobotArm2DOF())
    with pytest.raises(ValueError, match=r"expected x \(4,\), u \(2,\), p \(2,\)"):
        predictor.step(np.zeros(4), np.zeros(3))


def test_simulate_shape():
    predictor = AnalyticPredictor(RobotArm2DOF())
    assert predictor.simulate(np.zeros(4), np.zeros((5, 2))).shape == (6, 4)


def test_lock_mask_holds_the_locked_joint_and_keeps_the_free_ones_exact():
    """free = 1: the arm's own model (to rounding: an LDL solve, not its 2x2 inverse);
    free = 0 on a joint: its rate stays and the other joint moves as the arm with that
    joint made rigid."""
    import casadi as ca

    from toolbox.models.robot_arm import RobotArm2DOF
    from toolbox.predictors.analytic import AnalyticPredictor

    arm = RobotArm2DOF()
    plain, lockable = AnalyticPredictor(arm), AnalyticPredictor(arm, lock_mask=True)
    assert plain.parameters == {"gain": slice(0, 2)}
    assert lockable.parameters == {"gain": slice(0, 2), "free": slice(2, 4)}
    np.testing.assert_array_equal(lockable.default_params(), np.ones(4))
    x, u = np.array([0.3, -0.5, 0.4, 0.0]), np.array([10.0, -3.0])
    np.testing.assert_allclose(
        plain.step(x, u, [0.8, 1.0]), lockable.step(x, u, [0.8, 1, 1, 1]), rtol=1e-13, atol=1e-15
    )
    held = lockable.step(x, u, [1, 1, 1, 0])
    assert held[1] == x[1] and held[3] == 0.0
    # joint 1 alone: m11(th2) ddth1 = tau1 - n1(x) with th2 fixed and dth2 = 0
    mass, bias = arm.rigid_body_terms()
    th = ca.SX.sym("th", 2)
    rhs = ca.Function(
        "rhs",
        [th],
        [
            ca.vertcat(
                th[1],
                (u[0] - bias(ca.vertcat(th[0], x[1], th[1], 0))[0])
                / mass(ca.vertcat(th[0], x[1]))[0, 0],
            )
        ],
    )
    state = x[[0, 2]]
    h = arm.dt / 3
    for _ in range(3):  # the predictor's RK4 sub-steps on the one-joint model
        k1 = np.asarray(rhs(state)).ravel()
        k2 = np.asarray(rhs(state + h / 2 * k1)).ravel()
        k3 = np.asarray(rhs(state + h / 2 * k2)).ravel()
        k4 = np.asarray(rhs(state + h * k3)).ravel()
        state = state + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(held[[0, 2]], state, rtol=1e-12, atol=1e-14)


def test_lock_mask_needs_a_rigid_body_model():
    from toolbox.config_loader import ConfigError
    from toolbox.predictors.analytic import AnalyticSettings
    from toolbox.registry import BuildContext

    class NoModel:
        def rigid_body_terms(self):
            return None

    with pytest.raises(ConfigError, match="lock_mask"):
        AnalyticSettings(lock_mask=True).build(BuildContext(plant=NoModel()))


def test_input_bias_adds_a_torque_and_defaults_to_zero():
    from toolbox.models.robot_arm import RobotArm2DOF
    from toolbox.predictors.analytic import AnalyticPredictor

    arm = RobotArm2DOF()
    both = AnalyticPredictor(arm, input_bias=True, lock_mask=True)
    assert both.parameters == {"gain": slice(0, 2), "bias": slice(2, 4), "free": slice(4, 6)}
    np.testing.assert_array_equal(both.default_params(), [1, 1, 0, 0, 1, 1])
    x, u = np.array([0.3, -0.5, 0.4, 0.1]), np.array([10.0, -3.0])
    plain = AnalyticPredictor(arm)
    np.testing.assert_array_equal(
        AnalyticPredictor(arm, input_bias=True).step(x, u), plain.step(x, u)
    )
    # gain 0.5 and bias 2 N m on tau1: the torque 0.5 * 10 + 2 = 7 N m
    np.testing.assert_allclose(
        both.step(x, u, [0.5, 1, 2.0, 0, 1, 1]), plain.step(x, [7.0, -3.0]), rtol=1e-13
    )
