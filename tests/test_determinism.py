"""The same config run twice gives bit-identical states and inputs, for every optimizer."""

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.experiment import run_experiment


def short_config(optimizer: str, wrappers=()) -> ExperimentConfig:
    """0.45 s with a reference step and the fault inside it, horizon 5."""
    return ExperimentConfig.from_dict(
        {
            "name": f"determinism_{optimizer}",
            "duration": 0.45,
            "reference": {"times": [0.0, 0.15], "angles_deg": [[20.0, -10.0], [-5.0, 10.0]]},
            "faults": [{"actuator": 0, "gain": 0.5, "start_time": 0.2}],
            "controller": {
                "predictor": "analytic",
                "optimizer": optimizer,
                "nmpc": {"horizon": 5, "control_horizon": 2},
                "wrappers": list(wrappers),
            },
        }
    )


def assert_identical(first, second):
    np.testing.assert_array_equal(first.states, second.states)
    np.testing.assert_array_equal(first.inputs, second.inputs)
    for key in ("cost", "n_evals", "success", "status"):
        np.testing.assert_array_equal(first.stats[key], second.stats[key])


@pytest.mark.parametrize("optimizer", ["bobyqa", "ipopt", "sqp"])
def test_the_same_config_twice_is_bit_identical(optimizer):
    config = short_config(optimizer)
    first, second = run_experiment(config), run_experiment(config)
    assert np.abs(first.inputs).max() > 1.0  # it did something
    assert_identical(first, second)


def test_robust_and_adaptive_twice_are_bit_identical():
    config = short_config(
        "bobyqa", [{"type": "robust"}, {"type": "adaptive", "n_samples": 5, "n_consecutive": 2}]
    )
    first, second = run_experiment(config), run_experiment(config)
    assert_identical(first, second)
    np.testing.assert_array_equal(first.stats["gain_hat"], second.stats["gain_hat"])
    np.testing.assert_array_equal(first.stats["scenario"], second.stats["scenario"])
    assert first.events == second.events
