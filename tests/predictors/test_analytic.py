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
