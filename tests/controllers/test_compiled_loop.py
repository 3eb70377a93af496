"""Closed loops on the default, compiled path (the rest of the suite runs on CasADi's VM)."""

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.controllers import codegen
from toolbox.experiment import assemble, run_closed_loop

needs_compiler = pytest.mark.skipif(codegen.find_compiler() is None, reason="no C compiler")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """One fresh cache for the module: the optimizers share the cost's library."""
    return tmp_path_factory.mktemp("cache")


def run(optimizer: str, wrappers=()):
    config = ExperimentConfig.from_dict(
        {
            "duration": 0.3,
            "reference": {"times": [0.0], "angles_deg": [[15.0, -10.0]]},
            "faults": [{"actuator": 0, "gain": 0.5, "start_time": 0.15}],
            "controller": {
                "predictor": "analytic",
                "optimizer": optimizer,
                "nmpc": {"horizon": 5, "control_horizon": 2},
                "wrappers": list(wrappers),
            },
        }
    )
    rig = assemble(config)
    return rig.controller, run_closed_loop(rig, config.duration)


@needs_compiler
@pytest.mark.parametrize(
    "optimizer, wrappers",
    [
        ("bobyqa", [{"type": "robust"}]),
        ("ipopt", []),
        ("sqp", [{"type": "adaptive", "n_samples": 5}]),
    ],
)
def test_closed_loop_on_the_compiled_path(monkeypatch, cache, optimizer, wrappers):
    monkeypatch.setenv("FTNMPC_COMPILE", "1")
    monkeypatch.setenv("FTNMPC_CACHE", str(cache))
    controller, compiled = run(optimizer, wrappers)
    solver = controller.unwrapped.solver_
    functions = {
        "bobyqa": lambda: [solver.function_],
        "ipopt": lambda: list(solver.functions_),
        "sqp": lambda: [solver.cost_function_, solver.gauss_newton_function_],
    }[optimizer]()
    assert all(f.is_a("External") for f in functions)  # compiled, not the VM fallback
    if wrappers and wrappers[0]["type"] == "adaptive":
        assert controller.diagnoser.replay_function_.is_a("External")
    assert np.all(np.isfinite(compiled.inputs)) and compiled.stats["success"].mean() > 0.5
    monkeypatch.setenv("FTNMPC_COMPILE", "0")
    _, vm = run(optimizer, wrappers)
    # the same loop on the VM: equal to round-off (the compiled C rounds differently)
    np.testing.assert_allclose(compiled.states, vm.states, atol=1e-6)
    np.testing.assert_allclose(compiled.inputs, vm.inputs, atol=1e-3)
