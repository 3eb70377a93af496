import dataclasses

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.controllers import (
    NMPC,
    Adaptive,
    AdaptiveSettings,
    Bobyqa,
    Controller,
    Robust,
    Solution,
)
from toolbox.experiment import Rig, build_plant, build_stack, run_closed_loop
from toolbox.models import ActuatorFault, RobotArm2DOF
from toolbox.predictors import AnalyticPredictor
from toolbox.presets import PRESETS
from toolbox.references import StepReference


class CostIsGain(Controller):
    """Plans u = params with cost = 10 * params[0] - params[1]: the worst case is known."""

    preview = 0

    def __init__(self):
        self.committed = []

    def reset(self, x0, u0=None):
        self.committed = []

    def solve(self, x, ref, params, warm_plan=None, deadline=None):
        return Solution(
            u=np.array(params), params=np.array(params), cost=10 * params[0] - params[1], n_evals=3
        )

    def commit(self, solution):
        self.committed.append(solution.u)
        return solution.u

    def model_params(self):
        return np.ones(2)


def test_robust_applies_the_worst_cost_scenario():
    robust = Robust(CostIsGain(), scenarios=[[1.0, 1.0], [0.5, 1.0], [0.8, 0.1]])
    u, solution = robust.step(np.zeros(4), np.zeros((1, 2)))
    # costs: 9, 4, 7.9 -> scenario 0
    np.testing.assert_allclose(u, [1.0, 1.0])
    assert robust.diagnostics()["scenario"] == 0
    np.testing.assert_allclose(robust.diagnostics()["scenario_costs"], [9.0, 4.0, 7.9])
    assert solution.n_solves == 3 and solution.n_evals == 9
    robust = Robust(CostIsGain(), scenarios=[[0.5, 1.0], [1.0, 3.0]])  # costs 4 and 7
    u, _ = robust.step(np.zeros(4), np.zeros((1, 2)))
    np.testing.assert_allclose(u, [1.0, 3.0])


def test_robust_never_picks_a_failed_scenario():
    class NanFirst(CostIsGain):
        def solve(self, x, ref, params, warm_plan=None, deadline=None):
            s = super().solve(x, ref, params)
            s.cost = float("nan") if params[0] == 1.0 else s.cost
            return s

    u, solution = Robust(NanFirst()).step(np.zeros(4), np.zeros((1, 2)))
    np.testing.assert_allclose(u, [0.5, 1.0])
    assert np.isfinite(solution.cost)


def test_robust_rejects_wrong_scenario_size():
    with pytest.raises(ValueError, match="each scenario needs 2 gains"):
        Robust(CostIsGain(), scenarios=[[1.0, 1.0, 1.0]])


#: The paper's Table 2 for the two-joint arm (no longer the generic defaults).
TABLE2 = PRESETS["table2"]


def small_nmpc(plant):
    settings = dataclasses.replace(TABLE2, horizon=8, control_horizon=3)
    return NMPC(AnalyticPredictor(plant), Bobyqa(), settings)


def excite():
    """References that keep the arm moving, so the gain is observable."""
    times = tuple(np.arange(0.0, 6.0, 0.6))
    angles = tuple((20.0 * (-1) ** i, 10.0 * (-1) ** (i // 2)) for i in range(len(times)))
    return StepReference(times=times, angles_deg=angles)


def test_adaptive_identifies_a_constant_fault():
    plant = RobotArm2DOF(faults=[ActuatorFault(0, 0.7, 0.0)])
    adaptive = Adaptive(small_nmpc(plant))
    result = run_closed_loop(Rig(plant, adaptive, excite()), 4.0)
    gains = result.stats["gain_hat"][:, 0]
    assert gains[0] == 1.0
    assert abs(np.median(gains[-60:]) - 0.7) < 0.03, gains[-60:]


def test_alarm_fires_after_the_fault_and_not_before():
    plant = RobotArm2DOF(faults=[ActuatorFault(0, 0.5, 1.5)])
    adaptive = Adaptive(small_nmpc(plant), AdaptiveSettings(alarm_threshold=0.2, alarm_samples=10))
    result = run_closed_loop(Rig(plant, adaptive, excite()), 4.0)
    alarms = [e for e in result.events if e["type"] == "fault_alarm"]
    assert len(alarms) == 1
    assert 1.5 < alarms[0]["time"] < 4.0 and alarms[0]["actuator"] == 0
    assert alarms[0]["gain"] < 0.8


def test_adaptive_plans_with_identified_gain():
    adaptive = Adaptive(CostIsGainWithPredictor())
    adaptive.gains[:] = 0.6
    np.testing.assert_allclose(adaptive.model_params(), [0.6, 1.0])
    adaptive.diagnoser.gains[:] = 0.6  # the gain search's own state
    candidates = adaptive.diagnoser.candidates(np.ones(2))
    np.testing.assert_allclose(candidates[0], [0.6, 0.58, 0.62])


class CostIsGainWithPredictor(CostIsGain):
    def __init__(self):
        super().__init__()
        self.predictor = AnalyticPredictor(RobotArm2DOF())
        self.output_index = (0, 1)


#: TABLE2's per-signal values as config entries.
TABLE2_CONFIG = {
    key: list(getattr(TABLE2, key))
    for key in ("move_weights", "tracking_weights", "change_weights")
    + ("torque_min", "torque_max", "move_max")
}


@pytest.mark.parametrize(
    "wrappers, expected",
    [
        ([{"type": "robust"}], "Robust<NMPC(AnalyticPredictor, bobyqa)>"),
        ([{"type": "adaptive"}], "Adaptive<NMPC(AnalyticPredictor, bobyqa)>"),
        (
            [{"type": "robust"}, {"type": "adaptive"}],
            "Adaptive<Robust<NMPC(AnalyticPredictor, bobyqa)>>",
        ),
        (
            [{"type": "adaptive"}, {"type": "robust"}],
            "Robust<Adaptive<NMPC(AnalyticPredictor, bobyqa)>>",
        ),
    ],
)
def test_stacks_from_config_run_and_print(wrappers, expected):
    config = ExperimentConfig.from_dict(
        {
            "duration": 0.45,
            "faults": [{"actuator": 0, "gain": 0.5, "start_time": 0.1}],
            "controller": {
                "nmpc": {**TABLE2_CONFIG, "horizon": 6, "control_horizon": 2},
                "wrappers": wrappers,
            },
        }
    )
    plant = build_plant(config)
    controller = build_stack(config, plant)
    assert repr(controller) == expected
    assert isinstance(controller.unwrapped, NMPC)
    assert controller.predictor is controller.unwrapped.predictor  # documented members pass
    assert controller.output_index == (0, 1) and controller.dt == plant.dt
    result = run_closed_loop(Rig(plant, controller, config.reference), config.duration)
    assert np.all(np.isfinite(result.states))
    if "Adaptive" in expected:
        gain_hat = result.stats["gain_hat"]  # one column per actuator, NaN: not identified
        assert gain_hat.shape == (30, 2)
        assert np.all(np.isfinite(gain_hat[:, 0])) and np.all(np.isnan(gain_hat[:, 1]))
    if "Robust" in expected:
        assert set(np.unique(result.stats["n_solves"])) == {2}


def test_both_orders_plan_with_scenarios_around_the_identified_gain():
    inner = CostIsGainWithPredictor()
    outer_adaptive = Adaptive(Robust(inner, [[1.0, 1.0], [0.5, 1.0]]))
    outer_robust = Robust(Adaptive(CostIsGainWithPredictor()), [[1.0, 1.0], [0.5, 1.0]])
    outer_adaptive.diagnoser.gains[:] = 0.8  # as if the search had found it
    outer_robust.inner.diagnoser.gains[:] = 0.8
    for stack in (outer_adaptive, outer_robust):
        _, solution = stack.step(np.zeros(4), np.zeros((1, 2)))
        np.testing.assert_allclose(solution.params, [0.8, 1.0])  # worst: 10*0.8 - 1 > 10*0.4 - 1


def test_wrapper_config_errors_name_the_entry():
    with pytest.raises(
        ConfigError,
        match=r"controller.wrappers\[0\].type: unknown wrapper .kalman.; registered: adap",
    ):
        ExperimentConfig.from_dict({"controller": {"wrappers": [{"type": "kalman"}]}})
    with pytest.raises(ConfigError, match=r"controller.wrappers\[1\].n_samples: must be >= 1"):
        ExperimentConfig.from_dict(
            {"controller": {"wrappers": [{"type": "robust"}, {"type": "adaptive", "n_samples": 0}]}}
        )
    config = ExperimentConfig.from_dict(
        {
            "controller": {
                "nmpc": TABLE2_CONFIG,
                "wrappers": [{"type": "adaptive", "actuators": [3]}],
            }
        }
    )
    with pytest.raises(
        ConfigError, match=r"controller.wrappers\[0\]: actuators \[3\] out of range"
    ):
        build_stack(config, build_plant(config))


def test_robust_warm_starts_each_scenario_from_its_own_plan():
    class RecordsWarmStart(CostIsGain):
        def __init__(self):
            super().__init__()
            self.warm = []

        def solve(self, x, ref, params, warm_plan=None, deadline=None):
            self.warm.append(warm_plan)
            s = super().solve(x, ref, params)
            s.plan = np.array(params) * 100
            return s

    inner = RecordsWarmStart()
    robust = Robust(inner, scenarios=[[1.0, 1.0], [0.5, 1.0]])
    robust.reset(np.zeros(4))
    robust.step(np.zeros(4), np.zeros((1, 2)))
    robust.step(np.zeros(4), np.zeros((1, 2)))
    assert inner.warm[:2] == [None, None]
    np.testing.assert_allclose(inner.warm[2], [100.0, 100.0])
    np.testing.assert_allclose(inner.warm[3], [50.0, 100.0])
