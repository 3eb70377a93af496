"""The UR5 and Panda fault examples (examples/configs/{ur5,panda}_fault_*.yaml) run.

A few samples of each as shipped, on CasADi's virtual machine (the suite's
``FTNMPC_COMPILE=0``): the config builds the stack it describes and tracks its first
samples. Needs the robots extra (example-robot-data).
"""

from importlib import metadata
from pathlib import Path

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.controllers.adaptive import Adaptive
from toolbox.controllers.base import layers
from toolbox.controllers.robust import Robust
from toolbox.diagnosers.momentum import Momentum
from toolbox.experiment import assemble, run_closed_loop

CONFIGS = Path(__file__).parents[1] / "examples" / "configs"
FAULTED = {"ur5": 2, "panda": 3}


@pytest.fixture(scope="module", autouse=True)
def _robots():
    try:
        metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed (the robots extra)")


@pytest.mark.parametrize("robot", sorted(FAULTED))
@pytest.mark.parametrize("kind", ["nominal", "robust", "adaptive"])
def test_fault_example_builds_its_stack_and_tracks(robot, kind):
    config = ExperimentConfig.from_yaml(CONFIGS / f"{robot}_fault_{kind}.yaml")
    n = len(config.reference.offset_deg)
    assert config.controller.optimizer == "rti"
    assert [f.actuator for f in config.faults] == [FAULTED[robot]]
    rig = assemble(config)
    stack = layers(rig.controller)
    robust = [layer for layer in stack if isinstance(layer, Robust)]
    adaptive = [layer for layer in stack if isinstance(layer, Adaptive)]
    if kind == "robust":  # healthy, and the faulted joint at half its gain
        assert len(robust) == 1 and not adaptive
        faulty = np.ones(n)
        faulty[FAULTED[robot]] = 0.5
        np.testing.assert_array_equal(config.controller.wrappers[0].scenarios, [np.ones(n), faulty])
        assert len(robust[0].scenarios) == 2
    elif kind == "adaptive":  # every joint watched by the momentum observer
        assert len(adaptive) == 1 and not robust
        assert list(adaptive[0].settings.actuators) == list(range(n))
        assert isinstance(adaptive[0].diagnoser, Momentum)
    else:
        assert not robust and not adaptive
    result = run_closed_loop(rig, 3 * rig.plant.dt)
    assert np.asarray(result.stats["success"], bool).all()
    assert np.isfinite(result.states).all()
    error_deg = np.rad2deg(np.abs(result.references[1:] - result.outputs[1:]))
    # from rest on the sine's start: within 0.4 deg nominal and adaptive; the robust plan is
    # the worst scenario's, made for a joint at half its gain (1.7 deg on the Panda)
    assert error_deg.max() < (2.5 if kind == "robust" else 0.5)
