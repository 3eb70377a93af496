"""The sensor diagnoser: encoder faults told from actuator losses on the EKF's innovations."""

import math

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.diagnosers import (
    Momentum,
    Sensor,
    SensorMomentumSettings,
    SensorSettings,
)
from toolbox.diagnosers.cusum import chi2_threshold
from toolbox.estimators.ekf import EKF, EKFSettings
from toolbox.experiment import build_stack, run_experiment
from toolbox.measurement import Measurement, MeasurementSettings, SensorBias, SensorDrift
from toolbox.models.faults import ActuatorFault
from toolbox.models.robot_arm import RobotArm2DOF
from toolbox.plant_config import build_plant
from toolbox.predictors import AnalyticPredictor

STD = np.deg2rad(0.05)  # rad, encoder noise
TARGET = np.deg2rad([40.0, -30.0])
SETTINGS = SensorSettings(momentum=SensorMomentumSettings(compile=False, warmup=0.3), warmup=0.3)


def loop(faults=(), sensor_faults=(), n=300, seed=0, settings=SETTINGS):
    """A PD on the EKF's estimate holds the arm at TARGET for n samples; the diagnoser
    watches. Returns (diagnoser, diagnoses, true states (n + 1, 4))."""
    plant = RobotArm2DOF(faults=list(faults))
    sensors = Measurement(
        plant,
        MeasurementSettings(outputs="angles", noise_std=(STD, STD), seed=seed),
        list(sensor_faults),
    )
    predictor = AnalyticPredictor(plant)
    ekf = EKF(
        predictor,
        sensors.index,
        sensors.angle_index,
        sensors.variance,
        EKFSettings(velocity_noise_std=0.02, compile=False),
    )
    diagnoser = Sensor(plant, settings).bind(ekf)
    x = plant.reset(np.concatenate([TARGET, [0.0, 0.0]]))
    ekf.reset(x)
    diagnoser.reset(x)
    u, params, states, out = None, predictor.default_params(), [x], []
    for k in range(n):
        t = k * plant.dt
        y = sensors.measure(x, t)
        x_hat = ekf.update(y, u, params)
        out.append(diagnoser.update(t, y, x_hat, u))
        u = plant.holding_torque(*TARGET) + [300, 60] * (TARGET - x_hat[:2]) - [30, 6] * x_hat[2:]
        x = plant.step(u)
        states.append(x)
    return diagnoser, out, np.array(states)


def kinds(diagnoser):
    return [(e["type"], e.get("sensor", e.get("actuator"))) for e in diagnoser.events()]


def test_chi2_threshold_is_the_tail_of_one_degree_of_freedom():
    assert chi2_threshold(0.05) == pytest.approx(3.8415, abs=1e-4)
    assert chi2_threshold(0.01) == pytest.approx(6.6349, abs=1e-4)
    h = chi2_threshold(1e-10)
    assert math.erfc(math.sqrt(h / 2)) == pytest.approx(1e-10, rel=1e-6)
    with pytest.raises(ValueError, match="tail"):
        chi2_threshold(0.0)


def test_the_threshold_bounds_the_stated_false_alarm_rate_over_every_test():
    diagnoser, _, _ = loop(n=1)
    s, dt = SETTINGS, diagnoser.dt
    tests = 2 * 2 * (s.window / dt + (s.long_window - s.window) / s.spacing)
    tail = math.erfc(math.sqrt(diagnoser.threshold / 2))
    assert tail * tests * 3600 / dt == pytest.approx(s.false_alarm_rate, rel=1e-6)
    loose = loop(n=1, settings=SensorSettings(momentum=SETTINGS.momentum, false_alarm_rate=10))[0]
    assert loose.threshold < diagnoser.threshold


def test_no_fault_no_alarm_and_the_statistics_stay_below_the_threshold():
    diagnoser, out, _ = loop(n=400, seed=3)
    assert diagnoser.events() == []
    stats = diagnoser.diagnostics()
    assert np.all(stats["glr_sensor"] < diagnoser.threshold)
    assert not any(d.sensor_alarm.any() or d.alarm.any() for d in out)


@pytest.mark.parametrize("sensor", [0, 1])
def test_a_step_bias_raises_a_sensor_alarm_on_its_encoder_and_no_actuator_alarm(sensor):
    bias = SensorBias(sensor=sensor, offset=np.deg2rad(0.6), start_time=2.0)
    diagnoser, out, _ = loop(sensor_faults=[bias], n=200)
    assert kinds(diagnoser) == [("sensor_alarm", sensor)]
    event = diagnoser.events()[0]
    assert 2.0 <= event["time"] <= 2.1
    assert out[-1].sensor_alarm[sensor] and not out[-1].sensor_alarm[1 - sensor]
    assert np.all([d.effectiveness for d in out] == np.float64(1.0))  # nothing to adapt


def test_a_drift_is_found_on_its_encoder_as_a_drift_of_about_its_rate():
    rate = np.deg2rad(0.5)  # rad/s
    drift = SensorDrift(sensor=1, rate=rate, start_time=1.0)
    diagnoser, out, _ = loop(sensor_faults=[drift], n=300)
    assert kinds(diagnoser) == [("sensor_alarm", 1)]
    event = diagnoser.events()[0]
    assert event["fault"] == "sensor_drift" and 1.0 < event["time"] < 4.5
    assert event["size"] == pytest.approx(rate, rel=0.5)
    assert not any(d.alarm.any() for d in out)


def test_an_actuator_loss_passes_the_momentum_alarm_and_raises_no_sensor_alarm():
    """(The PD here does not plan with the identified gain, so the EKF never learns of
    the loss; the momentum observer, on the EKF's biased estimate, may alarm on tau2
    after its settle time.)"""
    loss = ActuatorFault(actuator=0, gain=0.5, start_time=2.0)
    diagnoser, out, _ = loop(faults=[loss], n=200)
    assert kinds(diagnoser)[0] == ("fault_alarm", 0)
    assert all(kind == "fault_alarm" for kind, _ in kinds(diagnoser))
    assert 2.0 <= diagnoser.events()[0]["time"] < 2.3
    assert diagnoser.vetoed == 0
    assert out[-1].alarm[0] and out[-1].effectiveness[0] < 0.8
    assert not any(d.sensor_alarm.any() for d in out)


def test_a_momentum_alarm_a_sensor_explains_is_withdrawn():
    """The momentum observer alone takes a large step bias for an actuator fault; beside
    the GLR its alarm is withdrawn and the gain stays 1."""
    bias = SensorBias(sensor=0, offset=np.deg2rad(3.0), start_time=2.0)
    diagnoser, out, _ = loop(sensor_faults=[bias], n=160)
    assert kinds(diagnoser) == [("sensor_alarm", 0)]
    assert diagnoser.vetoed >= 1 and diagnoser.momentum.events() == []
    assert not any(d.alarm.any() for d in out)
    plant = RobotArm2DOF()
    momentum = Momentum(plant, SETTINGS.momentum)
    x = plant.reset(np.concatenate([TARGET, [0.0, 0.0]]))
    momentum.reset(x)
    u = plant.holding_torque(*TARGET)
    momentum.update(0.0, x[:2], x, None)
    for k in range(1, 40):
        jump = np.array([0.0, 0.0, 0.0, 0.0]) if k < 30 else np.array([0.0, 0.0, 0.5, 0.0])
        momentum.update(k * plant.dt, x[:2], x + jump, u)
    assert momentum.alarmed[0] and momentum.events()[-1]["actuator"] == 0
    momentum.withdraw(0)
    assert not momentum.alarmed.any() and momentum.events() == []
    g, b = momentum.planned()
    np.testing.assert_array_equal(g, [1.0, 1.0])
    np.testing.assert_array_equal(b, [0.0, 0.0])


def test_its_momentum_observer_tests_by_cusum_unless_told_otherwise():
    assert SensorSettings().momentum.test == "cusum"
    data = ExperimentConfig.from_yaml("examples/configs/noise_ekf_sqp.yaml").to_dict()
    for momentum, test in (({"observer_gain": 40.0}, "cusum"), ({"test": "glr"}, "glr")):
        diagnoser = {"type": "sensor", "momentum": momentum}
        data["controller"]["wrappers"] = [{"type": "adaptive", "diagnoser": diagnoser}]
        settings = ExperimentConfig.from_dict(data).controller.wrappers[0].diagnoser
        assert settings.momentum.test == test


def test_settings_errors_name_their_key():
    with pytest.raises(ConfigError, match="^isolation_odds"):
        SensorSettings(isolation_odds=1.0)
    with pytest.raises(ConfigError, match="^long_window"):
        SensorSettings(window=2.0, long_window=1.0)
    with pytest.raises(ConfigError, match="^sensors"):
        SensorSettings(sensors=(0, 0))
    diagnoser = Sensor(RobotArm2DOF(), SETTINGS)
    with pytest.raises(ConfigError, match="EKF"):
        diagnoser.bind(None)
    with pytest.raises(RuntimeError, match="bind"):
        diagnoser.update(0.0, np.zeros(2), np.zeros(4), None)


def short_config(faults, **controller):
    data = ExperimentConfig.from_yaml("examples/configs/noise_ekf_sqp.yaml").to_dict()
    data["duration"] = 3.0
    data["faults"] = faults
    data["controller"]["sqp"]["compile"] = False
    data["controller"]["estimator"]["compile"] = False
    data["controller"].update(controller)
    return ExperimentConfig.from_dict(data)


SENSOR = {
    "type": "sensor",
    "warmup": 0.3,
    "momentum": {"compile": False, "warmup": 0.3},
}


def test_in_the_loop_the_adaptive_nmpc_does_not_adapt_on_an_isolated_sensor_fault():
    bias = {"type": "sensor_bias", "sensor": 1, "offset": 0.0105, "start_time": 1.5}  # 0.6 deg
    wrappers = [{"type": "adaptive", "actuators": [0, 1], "diagnoser": SENSOR}]
    result = run_experiment(short_config([bias], wrappers=wrappers))
    assert [(e["type"], e.get("sensor")) for e in result.events] == [("sensor_alarm", 1)]
    np.testing.assert_array_equal(result.stats["gain_hat"], 1.0)
    ftc = result.metrics()["ftc"]
    assert ftc["isolated"] and ftc["false_alarms"] == 0 and ftc["false_sensor_alarms"] == 0
    assert ftc["per_fault"][0]["sensor"] == 1
    assert 0 <= ftc["detection_delay_s"] < 0.1
    assert result.stats["glr_sensor"].shape == (200, 2)


def test_as_a_monitor_it_needs_the_ekf():
    config = short_config([], diagnoser=SENSOR)
    assert "Monitor<NMPC" in repr(
        build_stack(config, build_plant(config.plant, config.faults, config.base_dir))
    )
    data = config.to_dict()
    del data["controller"]["estimator"]
    data["plant"]["measurement"]["outputs"] = "state"
    data["plant"]["measurement"]["noise_std"] = [STD, STD, 0.01, 0.01]
    config = ExperimentConfig.from_dict(data)
    with pytest.raises(ConfigError, match=r"^controller\.estimator: the sensor diagnoser"):
        build_stack(config, build_plant(config.plant, config.faults, config.base_dir))


def test_in_the_loop_a_loss_on_tau2_raises_its_alarm_and_no_sensor_alarm():
    """The EKF's innovations stay biased while the identified gain converges (tau2 at
    rest, a third of its torque left): after the actuator alarm the sensor tests stop."""
    loss = {"type": "loss", "actuator": 1, "gain": 0.33, "start_time": 1.0}
    wrappers = [{"type": "adaptive", "actuators": [0, 1], "diagnoser": SENSOR}]
    result = run_experiment(short_config([loss], wrappers=wrappers))
    assert [(e["type"], e.get("actuator")) for e in result.events] == [("fault_alarm", 1)]
    ftc = result.metrics()["ftc"]
    assert ftc["isolated"] and ftc["false_sensor_alarms"] == 0
