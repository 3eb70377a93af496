"""The measurement model: seeded noise, quantization, sensor faults, and its config errors."""

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.experiment import assemble, build_plant, build_sensors
from toolbox.measurement import Measurement, MeasurementSettings, SensorBias, SensorDrift
from toolbox.models.robot_arm import RobotArm2DOF

X = np.array([0.3, -0.2, 1.5, -0.7])


@pytest.fixture(scope="module")
def arm():
    return RobotArm2DOF()


def test_noiseless_full_state_is_the_state(arm):
    m = Measurement(arm)
    assert m.index == (0, 1, 2, 3) and m.labels == arm.state_labels
    np.testing.assert_array_equal(m.measure(X, 0.0), X)


def test_angles_read_the_plants_outputs(arm):
    m = Measurement(arm, MeasurementSettings(outputs="angles"))
    assert m.index == tuple(arm.output_index) == (0, 1)
    np.testing.assert_array_equal(m.measure(X, 0.0), X[:2])


def test_noise_statistics_match_the_settings(arm):
    std = np.array([1e-3, 2e-3, 0.05, 0.0])
    m = Measurement(arm, MeasurementSettings(noise_std=tuple(std), seed=3))
    samples = np.array([m.measure(X, 0.0) for _ in range(20000)]) - X
    # sample mean within 4 standard errors, sample std within 3 % (4 sigma of its spread)
    assert np.all(np.abs(samples.mean(axis=0)) <= 4 * std / np.sqrt(20000) + 1e-15)
    np.testing.assert_allclose(samples.std(axis=0)[:3], std[:3], rtol=0.03)
    assert np.all(samples[:, 3] == 0.0)
    assert abs(np.corrcoef(samples[:, 0], samples[:, 1])[0, 1]) < 0.03  # independent


def test_same_seed_same_readings_other_seed_other_readings(arm):
    settings = MeasurementSettings(outputs="angles", noise_std=(1e-3, 1e-3), seed=7)
    a, b = Measurement(arm, settings), Measurement(arm, settings)
    first = [a.measure(X, 0.0) for _ in range(5)]
    np.testing.assert_array_equal(first, [b.measure(X, 0.0) for _ in range(5)])
    a.reset()  # a new run starts the generator over
    np.testing.assert_array_equal(first, [a.measure(X, 0.0) for _ in range(5)])
    a.reset(seed=8)
    assert not np.array_equal(first[0], a.measure(X, 0.0))


def test_quantization_rounds_the_angles_only(arm):
    q = np.deg2rad(0.1)
    m = Measurement(arm, MeasurementSettings(quantization=q))
    for x in np.random.default_rng(0).normal(size=(200, 4)):
        y = m.measure(x, 0.0)
        np.testing.assert_allclose(y[:2] / q, np.round(y[:2] / q), atol=1e-9)  # on the grid
        assert np.all(np.abs(y[:2] - x[:2]) <= q / 2 + 1e-12)
        np.testing.assert_array_equal(y[2:], x[2:])  # velocities are not encoder readings
    np.testing.assert_allclose(m.variance, [q**2 / 12, q**2 / 12, 0, 0])


def test_sensor_bias_and_drift_start_at_onset(arm):
    bias = SensorBias(sensor=1, offset=0.01, start_time=2.0)
    drift = SensorDrift(sensor=0, rate=0.003, start_time=1.0)
    m = Measurement(arm, MeasurementSettings(outputs="angles"), [bias, drift])
    np.testing.assert_array_equal(m.measure(X, 0.99), X[:2])
    np.testing.assert_allclose(m.measure(X, 1.5), X[:2] + [0.0015, 0.0])
    np.testing.assert_allclose(m.measure(X, 2.0 - 1e-12), X[:2] + [0.003, 0.01])  # at onset
    np.testing.assert_allclose(m.measure(X, 4.0), X[:2] + [0.009, 0.01])


def config(**plant):
    return {"plant": plant, "controller": {"estimator": {"type": "ekf"}}}


def test_noise_std_of_the_wrong_length_names_the_key():
    data = config(measurement={"outputs": "angles", "noise_std": [1e-3, 1e-3, 1e-3]})
    with pytest.raises(ConfigError, match="expected 2 values") as err:
        assemble(ExperimentConfig.from_dict(data))
    assert err.value.path == "plant.measurement.noise_std"


def test_negative_noise_std_and_unknown_outputs_name_the_key():
    with pytest.raises(ConfigError) as err:
        ExperimentConfig.from_dict(config(measurement={"noise_std": [1e-3, -1, 0, 0]}))
    assert err.value.path == "plant.measurement.noise_std"
    with pytest.raises(ConfigError) as err:
        ExperimentConfig.from_dict(config(measurement={"outputs": "torques"}))
    assert err.value.path == "plant.measurement.outputs"


def test_outputs_angles_without_an_estimator_is_an_error():
    data = {"plant": {"measurement": {"outputs": "angles"}}}
    with pytest.raises(ConfigError, match="required when") as err:
        ExperimentConfig.from_dict(data)
    assert err.value.path == "controller.estimator"


def test_sensor_fault_index_is_checked_against_the_measured_outputs():
    data = {
        "plant": {"measurement": {"outputs": "angles"}},
        "controller": {"estimator": {"type": "ekf"}},
        "faults": [
            {"actuator": 0, "gain": 0.5, "start_time": 1.0},
            {"type": "sensor_bias", "sensor": 2, "offset": 0.01},
        ],
    }
    with pytest.raises(ConfigError, match="2 outputs") as err:
        assemble(ExperimentConfig.from_dict(data))
    assert err.value.path == "faults[1].sensor"
    data["plant"] = {}  # full state: 4 outputs, sensor 2 is dth1
    config_ = ExperimentConfig.from_dict(data)
    m = build_sensors(config_, build_plant(config_.plant, config_.faults, config_.base_dir))
    assert m.labels[2] == "dth1" and len(m.faults) == 1


def test_plant_fault_errors_keep_their_place_in_the_list():
    data = {
        "faults": [
            {"type": "sensor_drift", "sensor": 0, "rate": 0.001},
            {"actuator": 5, "gain": 0.5},
        ]
    }
    with pytest.raises(ConfigError) as err:
        assemble(ExperimentConfig.from_dict(data))
    assert err.value.path == "faults[1].actuator"


def test_config_without_sensors_dumps_as_before():
    dumped = ExperimentConfig().to_dict()
    assert "measurement" not in dumped["plant"]
    assert "estimator" not in dumped["controller"] and "delay" not in dumped["controller"]
    data = config(measurement={"outputs": "angles", "noise_std": [1e-3, 1e-3], "seed": 4})
    data["controller"]["delay"] = "one_sample"
    loaded = ExperimentConfig.from_dict(data)
    assert ExperimentConfig.from_dict(loaded.to_dict()) == loaded
    assert loaded.to_dict()["controller"]["estimator"]["type"] == "ekf"


def test_negative_quantization_and_noise_name_the_key_and_the_value():
    with pytest.raises(ConfigError, match=r"^quantization: must be >= 0 rad, got -0.1$"):
        MeasurementSettings(quantization=-0.1)
    with pytest.raises(ConfigError, match=r"^noise_std: must be >= 0, got \[0.1, -1.0\]$"):
        MeasurementSettings(noise_std=(0.1, -1.0))


@pytest.mark.parametrize("fault", [SensorBias, SensorDrift])
def test_a_sensor_fault_needs_an_index_and_an_onset_not_below_0(fault):
    with pytest.raises(ConfigError, match=r"^sensor: must be an integer >= 0, got -1$"):
        fault(sensor=-1)
    with pytest.raises(ConfigError, match=r"^sensor: must be an integer >= 0, got 1.0$"):
        fault(sensor=1.0)
    with pytest.raises(ConfigError, match=r"^start_time: must be >= 0 s, got -2.0$"):
        fault(sensor=0, start_time=-2.0)


def test_the_noise_length_error_lists_the_measured_outputs(arm):
    settings = MeasurementSettings(outputs="angles", noise_std=(1e-3,))
    with pytest.raises(
        ConfigError, match=r"expected 2 values, one per measured output \(th1, th2\)"
    ):
        Measurement(arm, settings)


def test_faults_on_one_sensor_add_up(arm):
    faults = [SensorBias(sensor=0, offset=0.01), SensorBias(sensor=0, offset=0.02)]
    faults.append(SensorDrift(sensor=0, rate=0.1, start_time=1.0))
    m = Measurement(arm, MeasurementSettings(outputs="angles"), faults)
    np.testing.assert_allclose(m.fault_errors(3.0), [0.01 + 0.02 + 0.2, 0.0])


def test_repr_names_the_outputs_noise_quantization_and_faults(arm):
    settings = MeasurementSettings(outputs="angles", noise_std=(1e-3, 2e-3), quantization=0.01)
    m = Measurement(arm, settings, [SensorBias(sensor=1, offset=0.1)])
    assert repr(m) == "Measurement(angles, noise_std=[0.001, 0.002], quantization=0.01, faults=1)"
