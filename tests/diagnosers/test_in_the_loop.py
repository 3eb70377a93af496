"""Diagnosers in the closed loop: the adaptive wrapper, a reporting-only monitor, the metrics."""

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.controllers import NMPC
from toolbox.controllers.adaptive import Adaptive, AdaptiveSettings
from toolbox.controllers.optimizers import Sqp, SqpSettings
from toolbox.diagnosers import MomentumSettings
from toolbox.experiment import Rig, build_plant, build_stack, run_closed_loop, run_experiment
from toolbox.models import ActuatorFault, RobotArm2DOF
from toolbox.predictors import AnalyticPredictor
from toolbox.presets import PRESETS
from toolbox.references import StepReference

SQP = SqpSettings(max_iter=30, xtol=1e-4, ftol_rel=1e-10, model_tol=0.01, compile=False)


def short_config(**controller) -> ExperimentConfig:
    data = ExperimentConfig.from_yaml("examples/configs/nominal_fault_sqp.yaml").to_dict()
    data["duration"] = 1.5
    data["faults"] = [{"type": "loss", "actuator": 1, "gain": 0.4, "start_time": 0.5}]
    data["controller"]["sqp"]["compile"] = False
    data["controller"].update(controller)
    return ExperimentConfig.from_dict(data)


def test_the_readme_snippet_with_adaptive_scores_the_faults_it_is_given():
    plant = RobotArm2DOF(faults=[ActuatorFault(actuator=0, gain=0.5, start_time=3.0)])
    nmpc = NMPC(AnalyticPredictor(plant), Sqp(SQP), PRESETS["table2"])
    adaptive = Adaptive(nmpc, AdaptiveSettings(diagnoser=MomentumSettings(compile=False)), plant)
    result = run_closed_loop(Rig(plant, adaptive, StepReference()), 8.0)
    ftc = result.metrics(faults=plant.faults)["ftc"]
    assert ftc["fault_time_s"] == 3.0
    assert ftc["false_alarms"] == 0 and ftc["isolated"]
    assert 0 < ftc["detection_delay_s"] < 0.3
    identified, true = ftc["identified_gain"]["0"], ftc["true_gain"]["0"]
    assert true == 0.5 and identified == pytest.approx(0.5, abs=0.05)
    assert ftc["identification_error"]["0"] == pytest.approx(abs(identified - true), abs=0.01)


def test_a_diagnoser_alone_reports_and_leaves_the_plans_alone():
    plain = run_experiment(short_config())
    watched = run_experiment(
        short_config(diagnoser={"type": "momentum", "compile": False, "warmup": 0.3})
    )
    np.testing.assert_array_equal(plain.inputs, watched.inputs)
    alarms = [e for e in watched.events if e["type"] == "fault_alarm"]
    assert [e["actuator"] for e in alarms] == [1] and 0.5 <= alarms[0]["time"] < 0.8
    assert "residual" in watched.stats and "gain_hat" not in watched.stats
    config = short_config()
    plant = build_plant(config.plant, config.faults, config.base_dir)
    assert "Monitor<NMPC" in repr(build_stack(short_config(diagnoser="momentum"), plant))


def test_a_diagnoser_beside_an_adaptive_wrapper_is_an_error():
    config = short_config(diagnoser="momentum", wrappers=[{"type": "adaptive"}])
    with pytest.raises(ConfigError, match=r"^controller\.diagnoser: controller\.wrappers\[0\] has"):
        build_stack(config, build_plant(config.plant, config.faults, config.base_dir))


def test_momentum_on_a_plant_without_a_rigid_body_model_is_an_error():
    data = ExperimentConfig.from_yaml("examples/configs/pendulum_nominal.yaml").to_dict()
    data["controller"]["diagnoser"] = "momentum"
    config = ExperimentConfig.from_dict(data)
    with pytest.raises(ConfigError, match=r"^controller\.diagnoser: the momentum observer needs"):
        build_stack(config, build_plant(config.plant, config.faults, config.base_dir))


def test_behind_an_estimator_a_diagnoser_gets_the_readings_and_the_estimate():
    """The readings reach the diagnoser as y, the estimate made from them as x_hat;
    without an estimator, y is the outputs of the state given."""
    from toolbox.controllers.adaptive import Monitor
    from toolbox.controllers.base import Controller
    from toolbox.controllers.estimated import Estimated
    from toolbox.diagnosers.base import Diagnoser, Diagnosis
    from toolbox.estimators.base import Estimator

    class Still(Controller):
        dt, output_index = 0.015, (0, 1)

        def reset(self, x0, u0=None):
            pass

        def solve(self, x, ref, params, warm_plan=None, deadline=None):
            raise NotImplementedError

        def model_params(self):
            return np.zeros(0)

    class Recorder(Diagnoser):
        def __init__(self):
            self.seen = []

        def reset(self, x0):
            self.seen.clear()

        def update(self, t, y, x_hat, u_applied):
            self.seen.append((np.array(y), np.array(x_hat)))
            return Diagnosis.healthy(2, 2)

        def events(self):
            return []

    class Offset(Estimator):  # angles 1 rad off the readings, velocities 0
        def reset(self, x0):
            pass

        def update(self, y, u, params):
            return np.concatenate([np.asarray(y) + 1.0, np.zeros(2)])

    recorder = Recorder()
    monitor = Monitor(Still(), recorder)
    stack = Estimated(monitor, Offset())
    stack.reset(np.zeros(4))
    stack.observe(np.array([0.1, 0.2]))
    y, x_hat = recorder.seen[-1]
    np.testing.assert_array_equal(y, [0.1, 0.2])
    np.testing.assert_array_equal(x_hat, [1.1, 1.2, 0.0, 0.0])
    monitor.observe(np.array([0.3, 0.4, 0.5, 0.6]))  # no estimator in front
    np.testing.assert_array_equal(recorder.seen[-1][0], [0.3, 0.4])
