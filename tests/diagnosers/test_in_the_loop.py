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
