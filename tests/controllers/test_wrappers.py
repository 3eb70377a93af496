import dataclasses
import time

import numpy as np
import pytest

from toolbox import registry
from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.controllers import (
    NMPC,
    Adaptive,
    AdaptiveSettings,
    Bobyqa,
    Controller,
    Robust,
    RobustSettings,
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
    plant = build_plant(config.plant, config.faults, config.base_dir)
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
        build_stack(config, build_plant(config.plant, config.faults, config.base_dir))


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


class ToyInner(CostIsGain):
    """CostIsGain with the double-integrator toy predictor (its model gains multiply u)."""

    def __init__(self, predictor):
        super().__init__()
        self.predictor = predictor
        self.output_index = (0, 1)


def drive_search(predictor, true_gain, settings, n_steps, seed=3):
    """Run the gain search on exact toy data: the plant is the predictor with gain
    ``true_gain`` on actuator 0, excited by seeded random torques.

    Returns the wrapper and the identified gain after each observe (n_steps,).
    """
    adaptive = Adaptive(ToyInner(predictor), settings)
    rng = np.random.default_rng(seed)
    x, truth, gains = np.zeros(4), np.array([true_gain, 1.0]), []
    for _ in range(n_steps):
        adaptive.observe(x)
        gains.append(adaptive.gains[0])
        u = rng.normal(size=2)
        adaptive.commit(Solution(u=u, params=np.ones(2)))
        x = np.asarray(predictor.function(x, u, truth)).ravel()
    return adaptive, np.array(gains)


def test_adaptive_search_halves_its_step_off_the_grid(toy_predictor):
    """A true gain of 0.71 lies between the 0.02 grid points 0.70 and 0.72 that the search
    reaches from 1 with its initial step; only halving the step gets closer.

    Bug this catches: ``self._dg[i] /= 2`` changed to ``self._dg[i] /= 1`` in the gain
    search (:class:`toolbox.diagnosers.search.GainSearch`; it then ends at 0.72 or 0.70,
    error 0.01).
    """
    settings = AdaptiveSettings(n_samples=10, n_consecutive=3, compile=False)
    adaptive, gains = drive_search(toy_predictor, 0.71, settings, 200)
    assert gains[0] == 1.0
    assert abs(gains[-1] - 0.71) < 1e-3, gains[-20:]
    assert adaptive.diagnoser._dg[0] < settings.step_init / 8  # halved at least four times


def test_alarm_fires_on_the_sample_the_gain_has_been_beyond_the_threshold_long_enough(
    toy_predictor,
):
    """``alarm_samples`` consecutive samples with |gain - 1| > ``alarm_threshold``: the alarm
    is stamped with the last of them, k_first + alarm_samples - 1 (k: observe count).

    Bug this catches: ``self._beyond[i] >= s.alarm_samples`` changed to ``>`` in
    ``Adaptive._check_alarm`` (the alarm one sample late).
    """
    settings = AdaptiveSettings(
        n_samples=10, n_consecutive=3, alarm_threshold=0.2, alarm_samples=7, compile=False
    )
    adaptive, gains = drive_search(toy_predictor, 0.6, settings, 120)
    first = int(np.flatnonzero(np.abs(gains - 1) > 0.2)[0])  # gains[k]: seen by check k
    alarms = [e for e in adaptive.events() if e["type"] == "fault_alarm"]
    assert len(alarms) == 1 and alarms[0]["actuator"] == 0
    assert alarms[0]["time"] == round((first + 7 - 1) * toy_predictor.dt, 9)
    assert abs(alarms[0]["gain"] - 1) > 0.2


class Scripted(CostIsGain):
    """CostIsGain whose solutions report given per-scenario stats (by the first gain);
    records the states and deadlines it is asked to solve with, and its resets."""

    def __init__(self, stats):
        super().__init__()
        self.stats, self.deadlines, self.states, self.resets = stats, [], [], []

    def reset(self, x0, u0=None):
        self.resets.append((x0, u0))

    def solve(self, x, ref, params, warm_plan=None, deadline=None):
        self.deadlines.append(deadline)
        self.states.append(x)
        s = super().solve(x, ref, params)
        return dataclasses.replace(s, **self.stats.get(float(params[0]), {}))


def test_robust_adds_up_the_scenarios_work_and_names_the_ones_that_failed():
    stats = {  # costs 9, 7, 4: scenario 0 is chosen
        1.0: dict(n_evals=4, solve_time=0.25, status="ok"),
        0.8: dict(n_evals=1, solve_time=0.5, success=False, n_non_finite=2, status="nan cost"),
        0.5: dict(n_evals=6, solve_time=0.5, success=False, timed_out=True, status="max_iter"),
    }
    inner = Scripted(stats)
    robust = Robust(inner, scenarios=[[1.0, 1.0], [0.8, 1.0], [0.5, 1.0]])
    x = np.array([0.1, 0.2, 0.0, 0.0])
    solution = robust.solve(x, np.zeros((1, 2)), np.ones(2))
    assert inner.deadlines == [None] * 3  # no budget: no deadline
    assert all(state is x for state in inner.states)
    assert (solution.n_evals, solution.n_solves, solution.solve_time) == (11, 3, 1.25)
    assert solution.n_non_finite == 2 and solution.timed_out
    assert solution.success is False
    assert solution.status == "scenario 1: nan cost; scenario 2: max_iter"
    np.testing.assert_allclose(solution.tracked_params, [[1.0, 1.0], [0.8, 1.0], [0.5, 1.0]])
    # the chosen scenario failing: its own status
    robust = Robust(Scripted({1.0: dict(success=False, status="diverged")}), [[1.0, 1.0]])
    solution = robust.solve(np.zeros(4), np.zeros((1, 2)), np.ones(2))
    assert solution.success is False and solution.status == "diverged"
    solution = Robust(Scripted({}), [[1.0, 1.0]]).solve(np.zeros(4), np.zeros((1, 2)), [1, 1])
    assert solution.success is True and solution.status == "ok"


def test_robust_gives_each_scenario_an_equal_share_of_the_time_left():
    inner = Scripted({})
    robust = Robust(inner, scenarios=[[1.0, 1.0], [0.8, 1.0], [0.5, 1.0]])
    start = time.perf_counter()
    robust.solve(np.zeros(4), np.zeros((1, 2)), np.ones(2), deadline=start + 3.0)
    first, second, third = inner.deadlines
    assert start + 1.0 - 0.05 < first <= start + 1.0 + 0.05  # a third of 3 s
    assert first < second < third == start + 3.0  # the last one gets what is left
    inner.deadlines.clear()
    robust.solve(np.zeros(4), np.zeros((1, 2)), np.ones(2), deadline=start - 1.0)  # past
    assert all(d <= time.perf_counter() for d in inner.deadlines)
    robust.inner.time_budget = 0.3  # no deadline given: the budget from now
    inner.deadlines.clear()
    now = time.perf_counter()
    robust.solve(np.zeros(4), np.zeros((1, 2)), np.ones(2))
    assert now + 0.3 <= inner.deadlines[-1] <= now + 0.3 + 0.05


def test_robust_reset_forgets_the_choice_and_the_plans():
    inner = Scripted({})
    robust = Robust(inner, scenarios=[[1.0, 1.0], [0.5, 1.0]])
    for _ in range(2):  # new, then reset after a step
        assert robust.diagnostics()["scenario"] == -1 and robust._plans == [None, None]
        costs = robust.diagnostics()["scenario_costs"]
        assert costs.shape == (2,) and np.isnan(costs).all()
        robust.step(np.zeros(4), np.zeros((1, 2)))
        assert robust.diagnostics()["scenario"] == 0
        robust.reset(np.zeros(4), np.array([1.0, 2.0]))
    np.testing.assert_allclose(inner.resets[-1][1], [1.0, 2.0])  # u0 passed on
    # a solution made elsewhere (no entry of this wrapper) is committed as it is
    u = robust.commit(Solution(u=np.array([3.0, 4.0]), params=np.ones(2)))
    np.testing.assert_allclose(u, [3.0, 4.0])
    assert robust.diagnostics()["scenario"] == -1


def test_nested_robust_wrappers_keep_their_own_choice():
    inner = Robust(CostIsGain(), scenarios=[[1.0, 1.0], [0.5, 1.0], [0.8, 0.1]])
    outer = Robust(inner, scenarios=[[1.0, 1.0], [0.5, 1.0]])
    outer.step(np.zeros(4), np.zeros((1, 2)))
    assert outer.diagnostics()["scenario_costs"].shape == (2,)
    # the inner wrapper's choice is the one of the outer scenario applied (gains 1, 1)
    assert inner.diagnostics()["scenario"] == 0
    np.testing.assert_allclose(inner.diagnostics()["scenario_costs"], [9.0, 4.0, 7.9])


def test_robust_settings_and_default_scenarios_errors():
    with pytest.raises(ConfigError, match="scenarios: needs at least one scenario"):
        RobustSettings(scenarios=())
    with pytest.raises(
        ConfigError,
        match=r"scenarios: all scenarios need the same number of gains, got \[\[1.0\], \[1",
    ):
        RobustSettings(scenarios=((1.0,), (1.0, 0.5)))
    with pytest.raises(ConfigError, match="scenarios: gains must be > 0"):
        RobustSettings(scenarios=((1.0, 0.0),))
    assert RobustSettings().scenarios == ((1.0, 1.0), (0.5, 1.0))

    class OneGain(CostIsGain):
        def model_params(self):
            return np.ones(1)

    with pytest.raises(ValueError, match=r"are the paper's for 2 actuators; give scenarios of 1"):
        Robust(OneGain())
    with pytest.raises(ValueError, match=r"got shape \(1, 3\)"):
        Robust(CostIsGain(), scenarios=[[1.0, 1.0, 1.0]])
    np.testing.assert_allclose(Robust(CostIsGain()).scenarios, [[1.0, 1.0], [0.5, 1.0]])
    settings = RobustSettings(scenarios=((1.0, 1.0), (0.3, 1.0)))
    np.testing.assert_allclose(
        settings.build(registry.BuildContext(inner=CostIsGain())).scenarios, [[1, 1], [0.3, 1]]
    )


class PartedPredictor:
    """A prediction model whose parameters are [bias (1), gain (2), free (2)]."""

    parameters = {"bias": slice(0, 1), "gain": slice(1, 3), "free": slice(3, 5)}

    def part(self, name, key="predictor"):
        return self.parameters[name]


class CostIsGainParted(CostIsGain):
    """CostIsGain on the parameters [bias, gain, gain, free, free]; its plans carry state."""

    predictor = PartedPredictor()

    def solve(self, x, ref, params, warm_plan=None, deadline=None):
        solution = super().solve(x, ref, params[1:3], warm_plan, deadline)
        return dataclasses.replace(solution, carried={bytes(np.asarray(params)): "warm"})

    def model_params(self):
        return np.ones(5)


def test_robust_multiplies_the_gain_part_wherever_the_model_puts_it_and_locks_a_joint():
    robust = Robust(CostIsGainParted(), scenarios=[[1.0, 1.0], [0.5, 1.0]], locks=[0])
    np.testing.assert_array_equal(
        robust.scenarios, [[1, 1, 1, 1, 1], [1, 0.5, 1, 1, 1], [1, 1, 1, 0, 1]]
    )
    robust.reset(np.zeros(4))
    solution = robust.solve(np.zeros(4), np.zeros((1, 2)), np.ones(5))
    assert len(solution.carried) == 3  # every scenario's carried state, for the next solve
    with pytest.raises(ValueError, match="locks: joint 2 out of range"):
        Robust(CostIsGainParted(), scenarios=[[1.0, 1.0]], locks=[2])


def test_robust_locks_need_a_prediction_model_and_distinct_joints():
    with pytest.raises(ValueError, match="^locks: the inner controller has no prediction model$"):
        Robust(CostIsGain(), scenarios=[[1.0, 1.0]], locks=[0])
    distinct = r"^locks: must be distinct joint indices >= 0, got \[-1\]"
    with pytest.raises(ConfigError, match=distinct):
        RobustSettings(locks=(-1,))
    with pytest.raises(ConfigError, match=r"^locks: .*got \[1, 1\]"):
        RobustSettings(locks=(1, 1))
    assert RobustSettings(locks=(0,)).locks == (0,)
