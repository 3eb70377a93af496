import os

import casadi as ca
import numpy as np
import pytest
import yaml

from toolbox.predictors.base import Predictor


@pytest.fixture(autouse=True)
def _registry_scoped():
    """Registrations a test makes (plugins) do not leak into the next test."""
    from toolbox import registry

    with registry.scoped():
        yield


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


# -- tiny sweeps for the campaign tests: analytic predictor, SQP, 0.3 s runs, horizon 5 --
TINY_BASE = {
    "name": "tiny",
    "duration": 0.3,
    "reference": {"times": [0.0, 0.15], "angles_deg": [[10.0, -5.0], [0.0, 5.0]]},
    "faults": [{"actuator": 0, "gain": 0.5, "start_time": 0.1}],
    "controller": {
        "predictor": "analytic",
        "optimizer": "sqp",
        "sqp": {"compile": False},
        "nmpc": {"horizon": 5, "control_horizon": 2},
    },
}


def interrupt_after_first_outcome(monkeypatch) -> None:
    """Ctrl-C in the client loop: Dask's ``as_completed`` yields one finished run, then
    raises KeyboardInterrupt."""
    import dask.distributed

    real = dask.distributed.as_completed

    def first_then_interrupt(futures):
        for future in real(futures):
            yield future
            raise KeyboardInterrupt

    monkeypatch.setattr(dask.distributed, "as_completed", first_then_interrupt)


def write_sweep(folder, sweep: dict, base: dict | None = None):
    """Write ``configs/base.yaml`` and ``sweeps/sweep.yaml`` (naming the base relatively)."""
    (folder / "configs").mkdir(parents=True, exist_ok=True)
    (folder / "sweeps").mkdir(parents=True, exist_ok=True)
    (folder / "configs" / "base.yaml").write_text(yaml.safe_dump(base or TINY_BASE))
    path = folder / "sweeps" / "sweep.yaml"
    path.write_text(yaml.safe_dump({"base": "../configs/base.yaml", **sweep}, sort_keys=False))
    return path


@pytest.fixture
def tiny_sweep(tmp_path):
    def make(sweep: dict, base: dict | None = None):
        return write_sweep(tmp_path, sweep, base)

    return make


def box_least_squares(nan_above: float = np.inf):
    """A small optimizer test problem: r = z - P (2,) on [-5, 5]^2, J = |z - P|^2, and
    NaN wherever z_0 > ``nan_above``."""
    from toolbox.controllers.optimizers import Problem

    z, p = ca.SX.sym("z", 2), ca.SX.sym("P", 2)
    r = ca.if_else(z[0] > nan_above, ca.DM.nan(2), z - p)
    return Problem(
        cost=ca.Function("J", [z, p], [ca.sumsqr(r)]),
        lower=np.full(2, -5.0),
        upper=np.full(2, 5.0),
        residuals=ca.Function("r", [z, p], [r]),
    )
