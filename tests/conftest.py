import os

import numpy as np
import pytest

from toolbox.predictors.base import Predictor


def pytest_configure(config):
    """Tests run on CasADi's VM (fast, no compiler needed); compile tests opt in."""
    os.environ["FTNMPC_COMPILE"] = "0"


class LinearToy(Predictor):
    """x_next = x + dt * [x[2:], p * u]: a double integrator per joint, for hand-checked costs."""

    state_labels = ("th1", "th2", "dth1", "dth2")
    input_labels = ("tau1", "tau2")

    def expression(self, x, u, p):
        import casadi as ca

        return ca.vertcat(x[:2] + self.dt * x[2:], x[2:] + self.dt * p * u)


@pytest.fixture
def toy_predictor():
    return LinearToy(dt=0.1)


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
