"""The ekf diagnoser reads the EKF's augmented gain states; the search as a diagnoser."""

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.diagnosers import EkfGains, EkfGainsSettings
from toolbox.estimators.ekf import EKF, EKFSettings
from toolbox.experiment import assemble, run_experiment
from toolbox.models import RobotArm2DOF
from toolbox.predictors import AnalyticPredictor


def test_it_reports_the_filters_gains_and_alarms_after_the_duration():
    plant = RobotArm2DOF()
    ekf = EKF(AnalyticPredictor(plant), (0, 1), (0, 1), [1e-8, 1e-8],
              EKFSettings(gains=(1,), compile=False))  # fmt: skip
    diagnoser = EkfGains(2, 2, plant.dt, EkfGainsSettings(alarm_samples=3)).bind(ekf)
    diagnoser.reset(np.zeros(4))
    ekf.z[-1] = 0.6  # as if the filter had identified a 40 % loss on tau2
    for k in range(3):
        d = diagnoser.update(k * plant.dt, np.zeros(2), np.zeros(4), None)
    assert d.effectiveness.tolist() == [1.0, 0.6] and d.alarm.tolist() == [False, True]
    assert d.effectiveness_var[1] == pytest.approx(ekf.P[-1, -1]) and np.isnan(
        d.effectiveness_var[0]
    )
    assert diagnoser.events() == [
        {"type": "fault_alarm", "actuator": 1, "time": pytest.approx(2 * plant.dt), "gain": 0.6}
    ]


def test_without_gain_states_the_config_says_so():
    data = ExperimentConfig.from_yaml("examples/configs/noise_ekf_sqp.yaml").to_dict()
    data["controller"]["wrappers"] = [{"type": "adaptive", "diagnoser": "ekf"}]
    data["controller"]["sqp"]["compile"] = False
    data["controller"]["estimator"]["compile"] = False
    config = ExperimentConfig.from_dict(data)
    with pytest.raises(ConfigError, match=r"^controller\.estimator: the ekf diagnoser"):
        assemble(config)


def test_the_search_alone_reports_its_alarms():
    data = ExperimentConfig.from_yaml("examples/configs/nominal_fault_sqp.yaml").to_dict()
    data.update(
        duration=2.0, faults=[{"type": "loss", "actuator": 0, "gain": 0.3, "start_time": 0.3}]
    )
    data["controller"]["sqp"]["compile"] = False
    data["controller"]["diagnoser"] = {"type": "search", "compile": False}
    result = run_experiment(ExperimentConfig.from_dict(data))
    assert [e["actuator"] for e in result.events if e["type"] == "fault_alarm"][:1] == [0]
    data["controller"]["diagnoser"] = None
    data["controller"]["wrappers"] = [
        {"type": "adaptive", "diagnoser": {"type": "search", "n_samples": 5}}
    ]
    # the wrapper's search takes its keys from the wrapper: refused at load, naming the key
    with pytest.raises(ConfigError, match=r"wrappers\[0\]\.diagnoser\.n_samples: the adaptive"):
        ExperimentConfig.from_dict(data)
