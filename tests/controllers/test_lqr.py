import json
from pathlib import Path

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.controllers import LQR, ControllerWrapper, LQRSettings
from toolbox.experiment import Rig, build_plant, build_stack, run_closed_loop
from toolbox.models import ActuatorFault, RobotArm2DOF
from toolbox.references import StepReference
from toolbox.result import Result

EXAMPLE = Path(__file__).parent.parent.parent / "examples" / "configs" / "lqr_fault.yaml"
ARM_LIMITS = ((-120.0, -60.0), (120.0, 60.0))  # the arm's actuator limits, N m


@pytest.fixture(scope="module")
def lqr():
    return LQR(RobotArm2DOF(), input_limits=ARM_LIMITS)


def test_linearization_matches_finite_differences(lqr, rng):
    plant = lqr.plant
    x = np.array([0.4, -0.7, 0.3, -0.2])
    u = np.array([12.0, -3.0])
    a, b = lqr.linearize(x, u)
    h = 1e-6
    a_fd = np.column_stack(
        [(plant.rhs(x + h * e, u) - plant.rhs(x - h * e, u)) / (2 * h) for e in np.eye(4)]
    )
    b_fd = np.column_stack(
        [(plant.rhs(x, u + h * e) - plant.rhs(x, u - h * e)) / (2 * h) for e in np.eye(2)]
    )
    np.testing.assert_allclose(a, a_fd, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(b, b_fd, rtol=1e-6, atol=1e-6)
    assert np.abs(a[2:, :2]).max() > 1.0  # gravity couples the angles: not a trivial check


def test_design_is_stabilizing_and_params_scale_b(lqr):
    ref = np.deg2rad([40.0, -30.0])
    nominal = lqr.design(ref, np.ones(2))
    half = lqr.design(ref, np.array([0.5, 1.0]))
    np.testing.assert_allclose(half.B, nominal.B * [0.5, 1.0])
    np.testing.assert_allclose(half.u_ff, nominal.u_ff / [0.5, 1.0])
    np.testing.assert_allclose(nominal.u_ff, lqr.plant.holding_torque(*ref))
    for d in (nominal, half):
        n_x, n_y = 4, 2
        aa = np.block([[d.Ad, np.zeros((n_x, n_y))], [lqr.dt * np.eye(n_y, n_x), np.eye(n_y)]])
        ba = np.vstack([d.Bd, np.zeros((n_y, 2))])
        assert np.abs(np.linalg.eigvals(aa - ba @ d.K)).max() < 1.0
    assert not np.allclose(half.K, nominal.K)


def test_solve_uses_the_params_and_does_not_change_state(lqr):
    lqr.reset(np.zeros(4))
    x = np.deg2rad([41.0, -30.5, 0.0, 0.0])
    ref = np.deg2rad([[40.0, -30.0]])
    first = lqr.solve(x, ref, np.ones(2))
    assert not first.extra["saturated"]
    again = lqr.solve(x, ref, np.ones(2))
    np.testing.assert_array_equal(first.u, again.u)
    weak = lqr.solve(x, ref, np.array([0.5, 1.0]))
    assert not np.allclose(weak.u, first.u)
    np.testing.assert_array_equal(weak.params, [0.5, 1.0])
    assert np.isnan(first.cost) and first.success and first.n_evals == 0
    np.testing.assert_array_equal(lqr.diagnostics()["integral"], [0.0, 0.0])
    lqr.commit(first)
    np.testing.assert_allclose(lqr.diagnostics()["integral"], lqr.dt * (x[:2] - ref[0]))
    far = lqr.solve(np.zeros(4), ref, np.ones(2))  # a 40 deg error saturates tau1
    assert far.extra["saturated"] and far.u[0] == 120.0
    np.testing.assert_array_equal(far.extra["integral"], lqr.diagnostics()["integral"])
    with pytest.raises(ValueError, match="ref must have shape"):
        lqr.solve(x, np.zeros((2, 2)), np.ones(2))
    with pytest.raises(ValueError, match="params must be"):
        lqr.solve(x, ref, np.array([0.0, 1.0]))


def test_at_rest_on_the_reference_it_applies_the_holding_torque(lqr):
    lqr.reset(np.zeros(4))
    ref = np.deg2rad([60.0, 0.0])
    x = np.concatenate([ref, [0.0, 0.0]])
    u = lqr.solve(x, ref[None], np.ones(2)).u
    np.testing.assert_allclose(u, [38.2307, 12.7436], atol=1e-3)  # SPEC section 1


def run(settings=None, fault_gain=0.7, duration=3.0, wrap=False):
    faults = [ActuatorFault(actuator=0, gain=fault_gain, start_time=0.0)] if fault_gain else []
    plant = RobotArm2DOF(faults=faults)
    controller = LQR(plant, settings, input_limits=ARM_LIMITS)
    if wrap:
        controller = ControllerWrapper(controller)
    reference = StepReference(times=(0.0,), angles_deg=((40.0, -30.0),))
    return run_closed_loop(Rig(plant, controller, reference), duration), controller


def test_integral_action_removes_the_offset_of_an_unmodelled_fault():
    result, controller = run()
    error_deg = np.rad2deg(np.abs(result.outputs - result.references))
    assert error_deg[-1].max() < 0.5, error_deg[-1]
    assert np.all(np.abs(result.inputs) <= [120.0, 60.0])
    assert controller.n_designs == 1  # one reference: designed once, not every step
    assert list(result.stats["status"]).count("designed") == 1
    # without the integral the 30 % torque loss leaves a visible offset
    no_integral = LQRSettings(integral_weights=(0.0, 0.0))
    offset_deg = np.rad2deg(np.abs(run(no_integral)[0].outputs[-1, :2] - result.references[-1]))
    assert offset_deg.max() > 1.0, offset_deg


def test_wrapped_lqr_runs_the_same():
    plain, _ = run(duration=0.3)
    wrapped, controller = run(duration=0.3, wrap=True)
    np.testing.assert_array_equal(plain.states, wrapped.states)
    assert repr(controller) == "ControllerWrapper<LQR>" and controller.preview == 0


def test_torques_are_clipped():
    tight = LQRSettings(torque_min=(-30.0, -10.0), torque_max=(30.0, 10.0))
    result, _ = run(tight, duration=0.3)
    assert np.all(result.inputs <= [30.0, 10.0]) and np.all(result.inputs >= [-30.0, -10.0])
    assert np.any(np.isclose(result.inputs[:, 0], 30.0))


def test_example_config_builds_an_lqr_and_round_trips():
    config = ExperimentConfig.from_yaml(EXAMPLE)
    assert ExperimentConfig.from_dict(config.to_dict()) == config
    assert config.chi_shift == 15 and config.faults[0].gain == 0.5
    controller = build_stack(config, build_plant(config.plant, config.faults, config.base_dir))
    assert isinstance(controller, LQR) and controller.preview == 0
    assert controller.settings == config.controller.lqr


def test_result_metrics_with_step_info_save_and_load(tmp_path):
    result, _ = run(duration=1.5)
    metrics = result.metrics()
    info = metrics["step_info"]
    assert set(info) == {"th1", "th2"} and len(info["th1"]) == 1
    assert 0 < info["th1"][0]["rise_time"] < 1.0
    json.dumps(metrics)  # NaN is fine for json's default
    loaded = Result.load(result.save(tmp_path / "r.npz")).metrics()["step_info"]
    assert loaded["th1"][0] == pytest.approx(info["th1"][0], nan_ok=True)


@pytest.mark.parametrize(
    "lqr_config, message",
    [
        ({"input_weights": [0.01, 0.0]}, "controller.lqr.input_weights: weights must be > 0"),
        ({"state_weights": [1, 1, -1, 1]}, "controller.lqr.state_weights: weights must be >= 0"),
        ({"integral_weights": [1, "a"]}, "controller.lqr.integral_weights[1]: expected a number"),
        ({"torque_min": [10, 0], "torque_max": [5, 5]}, "controller.lqr.torque_min: must be below"),
        ({"cache_size": 0}, "controller.lqr.cache_size: must be >= 1"),
        ({"gains": [1, 2]}, "controller.lqr.gains: unknown key"),
    ],
)
def test_bad_settings_name_the_key(lqr_config, message):
    with pytest.raises(ConfigError) as info:
        ExperimentConfig.from_dict({"controller": {"type": "lqr", "lqr": lqr_config}})
    assert message in str(info.value)


def test_wrong_sizes_name_the_key_at_build_time():
    config = ExperimentConfig.from_dict(
        {"controller": {"type": "lqr", "lqr": {"state_weights": [1.0, 1.0]}}}
    )
    with pytest.raises(ConfigError, match=r"controller.lqr.state_weights: expected 4 values"):
        build_stack(config, build_plant(config.plant, config.faults, config.base_dir))


def test_unknown_controller_type_is_rejected():
    with pytest.raises(
        ConfigError, match="controller.type: unknown controller 'pid'; registered: lqr, nmpc"
    ):
        ExperimentConfig.from_dict({"controller": {"type": "pid"}})
