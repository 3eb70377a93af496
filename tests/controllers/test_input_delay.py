"""Delay-aware planning: ``NMPC(input_delay=1)`` under the loop's ``delay: one_sample``."""

import dataclasses

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.controllers import NMPC, Sqp, SqpSettings
from toolbox.controllers.adaptive import Adaptive
from toolbox.controllers.delayed import InputDelay
from toolbox.experiment import assemble, layers, run_closed_loop
from toolbox.presets import PRESETS

SMALL = dataclasses.replace(PRESETS["table2"], horizon=4, control_horizon=2)


def loop_config(delay="none", wrappers=(), faults=()):
    """No reference change before 0.3 s (anticipated from rest) and a predictor as
    exact as the plant (same RK4 sub-steps), so that a delay-aware NMPC can make up
    for the delay exactly."""
    return ExperimentConfig.from_dict(
        {
            "name": "delay",
            "duration": 0.75,
            "reference": {"times": [0.0, 0.3], "angles_deg": [[0.0, 0.0], [10.0, -5.0]]},
            "faults": list(faults),
            "controller": {
                "predictor": "analytic",
                "analytic": {"n_substeps": 20},
                "optimizer": "sqp",
                "sqp": {"compile": False},
                "nmpc": {"horizon": 5, "control_horizon": 2},
                "wrappers": list(wrappers),
                "delay": delay,
            },
        }
    )


def run(config, loop_delay=None):
    rig = assemble(config)
    if loop_delay == "one_sample" and config.controller.delay == "none":  # not told
        rig = dataclasses.replace(rig, controller=InputDelay(rig.controller))
    if loop_delay == "none" and config.controller.delay == "one_sample":  # told, not delayed
        rig = dataclasses.replace(rig, controller=rig.controller.inner)
    return rig.controller, run_closed_loop(rig, config.duration)


def test_input_delay_is_checked_and_widens_the_preview(toy_predictor):
    with pytest.raises(ValueError, match="input_delay"):
        NMPC(toy_predictor, Sqp(), SMALL, input_delay=2)
    nmpc = NMPC(toy_predictor, Sqp(), SMALL, input_delay=1)
    assert nmpc.preview == SMALL.horizon + 1
    nmpc.reset(np.zeros(4))
    nmpc.observe(np.zeros(4))
    with pytest.raises(ValueError, match="ref must have shape"):
        nmpc.solve(np.zeros(4), np.zeros((SMALL.horizon + 1, 2)), np.ones(2))


def test_delayed_nmpc_plans_from_the_state_one_sample_ahead(toy_predictor):
    nmpc = NMPC(toy_predictor, Sqp(SqpSettings(compile=False)), SMALL, input_delay=1)
    x = np.array([0.1, -0.1, 0.0, 0.0])
    nmpc.reset(x, u0=np.array([2.0, -1.0]))
    nmpc.observe(x)
    ref = np.tile([0.3, 0.2], (nmpc.preview + 1, 1))
    solution = nmpc.solve(x, ref, np.ones(2))
    z = np.diff(np.vstack([[2.0, -1.0], solution.plan.reshape(-1, 2)]), axis=0).ravel()
    ahead = toy_predictor.step(x, [2.0, -1.0], np.ones(2))  # under the decided input u0
    expected = nmpc.cost(z, ahead, [2.0, -1.0], np.zeros(2), ref[2:], np.ones(2))
    assert solution.cost == pytest.approx(expected, rel=1e-12)
    # not what the undelayed problem would give
    assert solution.cost != pytest.approx(
        nmpc.cost(z, x, [2.0, -1.0], np.zeros(2), ref[1:-1], np.ones(2)), rel=1e-3
    )


def test_delayed_reference_model_steps_with_the_applied_inputs(toy_predictor):
    nmpc = NMPC(toy_predictor, Sqp(SqpSettings(compile=False)), SMALL, input_delay=1)
    x0 = np.zeros(4)
    nmpc.reset(x0)
    ref = np.tile([0.3, 0.2], (nmpc.preview + 1, 1))
    committed = []
    for _ in range(3):
        nmpc.observe(x0)
        committed.append(nmpc.commit(nmpc.solve(x0, ref, np.ones(2))))
    nmpc.observe(x0)
    # the plant held 0, then u_c(0), then u_c(1): the last commit is not applied yet
    applied = [np.zeros(2), committed[0], committed[1]]
    np.testing.assert_allclose(
        nmpc.reference_state(np.ones(2)),
        toy_predictor.simulate(x0, applied, np.ones(2))[-1],
        atol=1e-14,
    )


def test_delay_aware_nmpc_makes_up_for_the_delay_the_naive_one_does_not():
    _, undelayed = run(loop_config())
    _, aware = run(loop_config("one_sample"))
    _, naive = run(loop_config(), loop_delay="one_sample")  # the controller is not told
    assert aware.facts.chi_shift == undelayed.facts.chi_shift == 5
    assert np.abs(undelayed.inputs).max() > 1.0  # the controller did act
    # the same applied torques and trajectory as without the delay (up to round-off)
    np.testing.assert_allclose(aware.inputs, undelayed.inputs, atol=1e-6)
    np.testing.assert_allclose(aware.states, undelayed.states, atol=1e-8)
    np.testing.assert_array_equal(aware.inputs[1:], aware.stats["computed_input"][:-1])
    assert np.abs(naive.inputs - undelayed.inputs).max() > 0.1


def test_a_delay_aware_controller_needs_the_delayed_loop():
    with pytest.raises(ValueError, match="1-sample input delay"):
        run(loop_config("one_sample"), loop_delay="none")


@pytest.mark.parametrize("delay", ["none", "one_sample"])
def test_adaptive_history_holds_the_applied_inputs(delay):
    fault = {"actuator": 0, "gain": 0.5, "start_time": 0.2}
    stack, result = run(loop_config(delay, [{"type": "adaptive"}], [fault]))
    adaptive = next(c for c in layers(stack) if isinstance(c, Adaptive))
    n = adaptive.settings.n_samples
    # the search takes u(k - 1) with x(k): after the last step it holds all inputs but the last
    np.testing.assert_array_equal(adaptive.diagnoser._u_hist, result.inputs[-n - 1 : -1])
