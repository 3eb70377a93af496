"""Offset-free NMPC with a disturbance observer (`offset: disturbance_observer`)."""

import logging

import numpy as np
import pytest
import yaml

from toolbox.campaign import run_id
from toolbox.cli import main
from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.controllers import NMPC, NMPCSettings, Sqp, SqpSettings
from toolbox.controllers.offset_free import InputDisturbanceModel
from toolbox.estimators.ekf import EKFSettings
from toolbox.experiment import assemble, run_experiment
from toolbox.models import RobotArm2DOF
from toolbox.predictors import AnalyticPredictor
from toolbox.result import Result

STD = float(np.deg2rad(0.05))
BIAS = (15.0, -5.0)  # N m on tau1 and tau2 from 0.5 s: unmodelled by the controller


def config(offset="disturbance_observer", measurement=None, duration=3.0, **controller):
    """2-DOF arm holding one pose under a constant torque bias on both joints."""
    data = {
        "duration": duration,
        "reference": {"times": [0.0], "angles_deg": [[30.0, -20.0]]},
        "plant": {"initial_state": [float(np.deg2rad(30.0)), float(np.deg2rad(-20.0)), 0.0, 0.0]},
        "faults": [
            {"type": "bias", "actuator": a, "torque": b, "start_time": 0.5}
            for a, b in enumerate(BIAS)
        ],
        "controller": {
            "predictor": "analytic",
            "optimizer": "sqp",
            "sqp": {"compile": False},
            "nmpc": {"horizon": 8, "control_horizon": 3, "offset": offset},
            **controller,
        },
    }
    if measurement is not None:
        data["plant"]["measurement"] = measurement
    return ExperimentConfig.from_dict(data)


def final_error_deg(result, seconds=0.3):
    """Largest |reference - angle| over the last ``seconds`` of the run, deg, per joint."""
    n = int(round(seconds / result.facts.dt))
    return np.rad2deg(np.abs(result.references[-n:] - result.outputs[-n:])).max(axis=0)


def test_disturbance_model_adds_d_to_the_torques_and_holds_it():
    base = AnalyticPredictor(RobotArm2DOF())
    model = InputDisturbanceModel(base)
    assert model.n_x == 6 and model.n_p == 2 and model.disturbance_index == (4, 5)
    assert model.state_labels[4:] == ("d_tau1", "d_tau2")
    x, u, d, p = (
        np.array([0.3, -0.2, 0.1, 0.4]),
        np.array([5.0, -2.0]),
        np.array([3.0, 1.0]),
        [1.0, 0.5],
    )
    np.testing.assert_allclose(
        model.step(np.concatenate([x, d]), u, p),
        np.concatenate([base.step(x, u + d, p), d]),
        rtol=1e-12,
    )
    np.testing.assert_array_equal(model.augment(x), np.concatenate([x, [0.0, 0.0]]))
    with pytest.raises(ValueError, match=r"shape \(4,\) or \(6,\)"):
        model.augment(np.zeros(5))


def test_disturbance_model_states_are_float_arrays_and_its_base_is_checked():
    """An integer state given as a list comes back as floats (estimators write into it)."""
    model = InputDisturbanceModel(AnalyticPredictor(RobotArm2DOF()))
    for x in ([1, 0, 0, 0], [1, 0, 0, 0, 2, 3]):
        assert model.augment(x).dtype == float
    assert model.check_estimate([1, 0, 0, 0, 2, 3]).dtype == float
    with pytest.raises(TypeError, match="base must be a Predictor, got str"):
        InputDisturbanceModel("analytic")


def test_disturbance_observer_removes_the_offset_of_a_constant_torque_bias():
    result = run_experiment(config())
    error = final_error_deg(result)
    assert np.all(error < 1e-3), f"steady-state error {error} deg"
    np.testing.assert_allclose(result.stats["disturbance"][-1], BIAS, atol=0.01)
    # the same bias with the paper's parallel model on this short horizon leaves an offset
    paper = final_error_deg(run_experiment(config("parallel_model")))
    assert np.all(paper > 100 * error)


def test_offset_free_with_noisy_angle_sensors():
    measurement = {"outputs": "angles", "noise_std": [STD, STD], "seed": 0}
    result = run_experiment(config(measurement=measurement, duration=4.0))
    n = int(round(1.0 / result.facts.dt))
    mean_error = np.rad2deg(np.mean(result.references[-n:] - result.outputs[-n:], axis=0))
    assert np.all(np.abs(mean_error) < 0.02), f"mean error over the last second {mean_error} deg"
    np.testing.assert_allclose(np.mean(result.stats["disturbance"][-n:], axis=0), BIAS, atol=0.3)


def test_offset_free_on_the_fcc_predictor():
    # the network's own model error is a disturbance too: no offset with or without the bias
    result = run_experiment(config(predictor="fcc"))
    assert np.all(final_error_deg(result) < 0.01)


def test_default_estimator_is_the_ekf_and_the_paper_form_stays_the_default():
    assert NMPCSettings().offset == "parallel_model"
    assert config("parallel_model").controller.estimator is None
    c = config()
    assert isinstance(c.controller.estimator, EKFSettings)
    assert ExperimentConfig.from_dict(c.to_dict()) == c  # the default EKF is dumped


def test_the_default_ekf_is_a_build_fact_and_one_info_line_of_toolbox_run(tmp_path, caplog):
    short = config(duration=0.06)
    assert short.controller.default_estimator
    written_out = config(duration=0.06, estimator={"type": "ekf"})  # the same config
    assert written_out == short and run_id(written_out.to_dict()) == run_id(short.to_dict())
    tuned = config(estimator={"type": "ekf", "disturbance_noise_std": 0.1})
    assert not tuned.controller.default_estimator
    assert not config("parallel_model").controller.default_estimator
    result = run_experiment(short)
    assert result.facts.build["default_estimator"] == "ekf"
    assert Result.load(result.save(tmp_path / "r.npz")).facts.build["default_estimator"] == "ekf"
    plain = run_experiment(config("parallel_model", duration=0.06))
    assert "default_estimator" not in plain.facts.build
    # toolbox run on a file without controller.estimator: one INFO line says so
    data = short.to_dict()
    del data["controller"]["estimator"]
    path = tmp_path / "observer.yaml"
    path.write_text(yaml.safe_dump(data))
    with caplog.at_level(logging.INFO, logger="toolbox"):
        assert main(["run", str(path), "--out", str(tmp_path / "run"), "-q"]) == 0
    said = [r for r in caplog.records if "disturbance_observer" in r.getMessage()]
    assert len(said) == 1 and said[0].levelno == logging.INFO
    assert "the EKF with its defaults" in said[0].getMessage()
    saved = Result.load(tmp_path / "run" / "result.npz")
    assert saved.facts.build["default_estimator"] == "ekf"


def test_bad_offset_settings_name_the_key():
    with pytest.raises(ConfigError, match=r"controller\.nmpc\.offset"):
        config("integral")
    for key, value in (("prediction_start", "measured"), ("offset_correction", False)):
        data = config().to_dict()
        data["controller"]["nmpc"][key] = value
        with pytest.raises(ConfigError, match=rf"controller\.nmpc\.{key}.*parallel_model only"):
            ExperimentConfig.from_dict(data)
    data = config().to_dict()
    data["controller"]["estimator"]["process_noise_std"] = [1e-5] * 6  # one per plant state
    with pytest.raises(ConfigError, match=r"controller\.estimator\.process_noise_std.*4 values"):
        c = ExperimentConfig.from_dict(data)
        assemble(c)


def test_nmpc_refuses_a_plant_state_without_the_disturbances():
    nmpc = NMPC(
        AnalyticPredictor(RobotArm2DOF()),
        Sqp(SqpSettings(compile=False)),
        NMPCSettings(horizon=4, control_horizon=2, offset="disturbance_observer"),
        input_limits=RobotArm2DOF().input_limits,
    )
    nmpc.reset(np.zeros(4))  # a plant state starts with d = 0
    with pytest.raises(
        ValueError, match=r"estimate \[x, d\] of shape \(6,\).*controller\.estimator"
    ):
        nmpc.observe(np.zeros(4))
    nmpc.observe(np.zeros(6))
    solution = nmpc.solve(np.zeros(6), np.zeros((5, 2)), nmpc.model_params())
    assert solution.extra["offset"].tolist() == [0.0, 0.0]


def test_the_gain_search_sees_a_fault_the_disturbance_observer_would_explain_away():
    """The adaptive replay runs with d = 0: the estimate d, which takes up the lost torque
    within samples, would otherwise make the healthy gain fit the data after the fault."""
    data = config(duration=3.0).to_dict()
    data["faults"] = [{"actuator": 0, "gain": 0.5, "start_time": 0.5}]
    data["controller"]["wrappers"] = [{"type": "adaptive", "compile": False}]
    data["controller"]["estimator"] = {"type": "ekf", "compile": False}
    result = run_experiment(ExperimentConfig.from_dict(data))
    gain = result.stats["gain_hat"][:, 0]
    assert abs(gain[-1] - 0.5) < 0.05, gain[-1]
    assert final_error_deg(result).max() < 0.1  # still settling as the gain converges
