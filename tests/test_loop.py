"""The closed loop with sensors, an estimator and a one-sample delay."""

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.controllers.estimated import Estimated
from toolbox.experiment import Rig, assemble, run_closed_loop, run_experiment
from toolbox.result import Result

STD = float(np.deg2rad(0.05))
TINY = {
    "name": "tiny_loop",
    "duration": 0.6,
    "reference": {"times": [0.0, 0.3], "angles_deg": [[10.0, -5.0], [0.0, 5.0]]},
    "faults": [{"actuator": 0, "gain": 0.5, "start_time": 0.2}],
    "controller": {
        "predictor": "analytic",
        "optimizer": "sqp",
        "sqp": {"compile": False},
        "nmpc": {"horizon": 5, "control_horizon": 2},
    },
}


def tiny(**changes):
    data = {**TINY, "controller": dict(TINY["controller"]), "plant": {}}
    for key, value in changes.items():
        section, _, name = key.partition("__")
        data[section][name] = value
    return ExperimentConfig.from_dict(data)


def noisy(seed=0, **changes):
    measurement = {"outputs": "angles", "noise_std": [STD, STD], "seed": seed}
    changes = {"controller__estimator": {"type": "ekf"}, **changes}
    return tiny(plant__measurement=measurement, **changes)


def test_exact_full_state_sensors_change_nothing():
    plain = run_experiment(tiny())
    exact = run_experiment(tiny(plant__measurement={"outputs": "state"}))
    np.testing.assert_array_equal(exact.states, plain.states)
    np.testing.assert_array_equal(exact.inputs, plain.inputs)
    np.testing.assert_array_equal(exact.stats["measurement"], plain.states[:-1])


@pytest.fixture(scope="module")
def noisy_run():
    return run_experiment(noisy(seed=0))


def test_noisy_run_records_truth_readings_and_estimates(noisy_run):
    r, n = noisy_run, 40
    assert r.states.shape == (n + 1, 4) and r.stats["measurement"].shape == (n, 2)
    assert r.stats["estimate"].shape == (n, 4) and r.stats["estimate_cov"].shape == (n, 4, 4)
    reading_error = r.stats["measurement"] - r.states[:-1, :2]
    assert 0.5 * STD < reading_error.std() < 1.5 * STD
    healthy = slice(0, 13)  # before the fault at 0.2 s (the EKF's model knows no fault)
    errors = np.abs(r.stats["estimate"][healthy] - r.states[:-1][healthy])
    assert np.all(errors < [3 * STD] * 2 + [0.05] * 2), errors.max(axis=0)
    assert np.all(r.stats["estimator_time"] > 0)


def test_same_seed_is_bit_identical_other_seed_is_not(noisy_run, tmp_path):
    again = run_experiment(noisy(seed=0))
    for name in ("states", "inputs"):
        np.testing.assert_array_equal(getattr(again, name), getattr(noisy_run, name))
    np.testing.assert_array_equal(again.stats["estimate"], noisy_run.stats["estimate"])
    other = run_experiment(noisy(seed=1))
    assert not np.array_equal(other.stats["measurement"], noisy_run.stats["measurement"])
    loaded = Result.load(noisy_run.save(tmp_path / "noisy"))  # no pickle needed
    np.testing.assert_array_equal(loaded.stats["estimate_cov"], noisy_run.stats["estimate_cov"])


def test_one_sample_delay_applies_the_computed_inputs_one_sample_late():
    r = run_experiment(tiny(controller__delay="one_sample"))
    computed = r.stats["computed_input"]
    np.testing.assert_array_equal(r.inputs[0], [0.0, 0.0])
    np.testing.assert_array_equal(r.inputs[1:], computed[:-1])
    assert np.abs(computed).max() > 1.0  # the controller did act


def test_ekf_gains_feed_the_plan_and_are_recorded_as_identified():
    config = noisy(controller__estimator={"type": "ekf", "gains": [0]})
    r = run_experiment(config)
    assert r.stats["gain_ekf"].shape == (40, 2) and np.isnan(r.stats["gain_ekf"][:, 1]).all()
    np.testing.assert_array_equal(r.stats["gain_hat"], r.stats["gain_ekf"])
    assert set(r.identified_gains()) == {0}


def test_an_assembled_rig_runs_as_run_experiment(noisy_run):
    config = noisy(seed=0)
    rig = assemble(config)
    assert isinstance(rig.controller, Estimated) and rig.sensors.n_y == 2
    r = run_closed_loop(rig, config.duration)
    np.testing.assert_array_equal(r.states, noisy_run.states)


def test_angle_sensors_without_estimator_are_refused_by_the_rig():
    rig = assemble(noisy())
    with pytest.raises(ValueError, match="estimator"):
        Rig(rig.plant, rig.controller.inner, rig.reference, sensors=rig.sensors)


def gain_search(fault: bool) -> ExperimentConfig:
    """A 5 s cut of the paper's adaptive run, fault at 1 s, on 0.05 deg angle noise and the EKF."""
    return ExperimentConfig.from_dict(
        {
            "duration": 5.0,
            "reference": {"times": [0.0, 2.5], "angles_deg": [[40.0, -30.0], [-20.0, 30.0]]},
            "faults": [{"actuator": 0, "gain": 0.5, "start_time": 1.0}] if fault else [],
            "plant": {"measurement": {"outputs": "angles", "noise_std": [STD, STD], "seed": 0}},
            "controller": {
                "predictor": "analytic",
                "optimizer": "sqp",
                "sqp": {"compile": False},
                "estimator": {"type": "ekf", "compile": False},
                "nmpc": {"horizon": 10, "control_horizon": 3},
                "wrappers": [{"type": "adaptive", "compile": False}],
            },
        }
    )


def test_gain_search_under_noise_finds_the_fault_without_false_alarms():
    healthy = run_experiment(gain_search(fault=False))
    assert healthy.events == []
    assert np.all(np.abs(healthy.identified_gains()[0] - 1) < 0.05)
    faulty = run_experiment(gain_search(fault=True))
    assert [e["type"] for e in faulty.events] == ["fault_alarm"]
    gain, t = faulty.identified_gains()[0], faulty.time[:-1]
    assert abs(np.median(gain[t >= 4.0]) - 0.5) <= 0.05
