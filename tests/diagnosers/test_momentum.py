"""The generalized-momentum observer on the 2-DOF arm's sampled model, short runs."""

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.diagnosers import Momentum, MomentumSettings, chi2_threshold, cusum_threshold
from toolbox.diagnosers.momentum import broken_line_slope
from toolbox.models.faults import ActuatorFault
from toolbox.models.robot_arm import RobotArm2DOF

SETTINGS = MomentumSettings(compile=False, warmup=0.3)


def transient(plant, n=80, noise=0.0, seed=0):
    """States (n + 1, 4) and torques (n, 2) of a PD move from rest to (40, -30) deg."""
    rng = np.random.default_rng(seed)
    target = np.deg2rad([40.0, -30.0])
    x = plant.reset()
    states, inputs = [x], []
    for k in range(n):
        u = plant.holding_torque(*target) + [300, 60] * (target - x[:2]) - [30, 6] * x[2:]
        u = u + 5 * np.sin(0.3 * k)  # keep the torque varying
        inputs.append(u)
        x = plant.step(u)
        states.append(x + np.concatenate([np.zeros(2), noise * rng.standard_normal(2)]))
    return np.array(states), np.array(inputs)


def run(diagnoser, states, inputs, dt):
    diagnoser.reset(states[0])
    losses = []
    for k in range(len(states)):
        diagnoser.update(k * dt, states[k, :2], states[k], None if k == 0 else inputs[k - 1])
        losses.append(diagnoser.loss.copy())
    return np.array(losses[1:])


def test_the_residual_is_zero_without_a_fault_on_a_transient():
    plant = RobotArm2DOF()
    states, inputs = transient(plant)
    assert np.ptp(np.rad2deg(states[:, 0])) > 35  # a 40 deg transient
    losses = run(Momentum(plant, SETTINGS), states, inputs, plant.dt)
    assert np.max(np.abs(inputs)) > 50
    assert np.max(np.abs(losses)) < 1e-6  # N m, against torques of 50 N m and more


@pytest.mark.parametrize("joint", [0, 1])
def test_after_a_loss_the_residual_is_the_lost_torque_on_that_joint_only(joint):
    plant = RobotArm2DOF(faults=[ActuatorFault(actuator=joint, gain=0.6, start_time=0.3)])
    states, inputs = transient(plant)
    losses = run(Momentum(plant, SETTINGS), states, inputs, plant.dt)
    after = np.arange(len(inputs)) * plant.dt >= 0.3 - 1e-9
    before = ~after
    assert np.max(np.abs(losses[before])) < 1e-6
    np.testing.assert_allclose(
        losses[after, joint], 0.4 * inputs[after, joint], rtol=1e-3, atol=1e-3
    )
    # isolates by joint: second-order leaks only, below 0.1 % of the lost torque
    assert np.max(np.abs(losses[after, 1 - joint])) < 1e-3 * np.max(
        np.abs(0.4 * inputs[after, joint])
    )


@pytest.mark.parametrize("test", ["glr", "cusum"])
@pytest.mark.parametrize("joint", [0, 1])
def test_alarm_isolates_and_least_squares_identifies_under_noise(joint, test):
    plant = RobotArm2DOF(faults=[ActuatorFault(actuator=joint, gain=0.5, start_time=0.6)])
    states, inputs = transient(plant, n=120, noise=2e-3)
    diagnoser = Momentum(plant, MomentumSettings(compile=False, warmup=0.3, test=test))
    run(diagnoser, states, inputs, plant.dt)
    events = diagnoser.events()
    assert [e["actuator"] for e in events] == [joint]
    assert 0.6 <= events[0]["time"] < 0.75
    diagnosis = diagnoser._diagnosis()
    assert diagnosis.alarm.tolist() == [joint == 0, joint == 1]
    assert diagnosis.effectiveness[joint] == pytest.approx(0.5, abs=0.03)
    assert diagnosis.effectiveness[1 - joint] == 1.0


def test_rls_converges_with_forgetting():
    plant = RobotArm2DOF()
    diagnoser = Momentum(plant, MomentumSettings(compile=False, forgetting=0.95))
    rng = np.random.default_rng(1)
    for _ in range(200):
        u = rng.uniform(-30, 30)
        diagnoser._rls(0, np.array([u]), 0.7 * u + rng.normal(0, 0.5))
    assert diagnoser._theta[0, 0] == pytest.approx(0.7, abs=0.02)


def test_the_broken_line_slope_is_the_ramp_after_the_break_whatever_the_level():
    weights = broken_line_slope(4)
    assert weights.shape == (9,)
    ramp = 3.0 + np.concatenate([np.zeros(5), 0.25 * np.arange(1, 5)])
    assert weights @ ramp == pytest.approx(0.25, abs=1e-12)
    assert weights @ np.full(9, 7.0) == pytest.approx(0.0, abs=1e-12)
    early = 3.0 + 0.25 * np.maximum(0, np.arange(9) - 2)  # a ramp from before the break
    assert weights @ early > 0.25


def test_glr_windows_and_threshold_follow_the_settings():
    plant = RobotArm2DOF()  # dt 15 ms, two joints
    diagnoser = Momentum(plant, MomentumSettings(compile=False))
    assert diagnoser.windows == (1, 2, 4, 8, 16, 32, 64, 128)  # to 2 s
    tail = 0.01 * plant.dt / 3600 / (8 * 2)  # 0.01 per hour over 8 windows, 2 joints
    assert diagnoser.threshold == pytest.approx(np.sqrt(chi2_threshold(tail)), rel=1e-12)
    short = Momentum(plant, MomentumSettings(compile=False, max_window=0.1, actuators=(1,)))
    assert short.windows == (1, 2, 4)  # 6 samples fit in 0.1 s
    assert short.threshold < diagnoser.threshold  # fewer tests, a lower Bonferroni bound
    with pytest.raises(ConfigError, match="max_window"):
        Momentum(plant, MomentumSettings(compile=False, max_window=0.01))


def feed(diagnoser, losses, dt):
    """Run ``update`` on a loss sequence (n, n_u) given as the unexplained torque."""
    stream = iter(losses)
    diagnoser.unexplained = lambda *args: -next(stream)  # g 1, b 0: w = -tau_d
    n = diagnoser.n_u
    diagnoser.reset(np.zeros(2 * n))
    diagnoser.update(0.0, np.zeros(n), np.zeros(2 * n), None)
    alarms = []
    for k in range(len(losses)):
        diagnoser.update((k + 1) * dt, np.zeros(n), np.zeros(2 * n), np.ones(n))
        alarms.extend(e for e in diagnoser.events() if e not in alarms)
    return alarms


def test_glr_sees_a_step_in_differenced_noise_long_before_the_cusum_and_no_false_alarm():
    """w as a difference of noisy momentum estimates (its sums stay bounded, as on the
    arm with the EKF): the broken-line test finds a step of one noise standard
    deviation of w within 8 samples; the CUSUM, which takes w's samples for
    independent, takes over 40. Neither alarms on 2 simulated minutes without it."""
    plant = RobotArm2DOF()
    rng = np.random.default_rng(3)
    noise = rng.standard_normal((8_003, 2))
    w = (noise[1:] - noise[:-1]) / np.sqrt(2)  # std 1 N m, sums bounded
    for test in ("glr", "cusum"):
        settings = MomentumSettings(compile=False, test=test, settle=0.0)
        assert feed(Momentum(plant, settings), w, plant.dt) == []
    onset = 2000
    stepped = w[: onset + 200].copy()
    stepped[onset:, 1] += 1.0
    delays = {}
    for test in ("glr", "cusum"):
        alarms = feed(
            Momentum(plant, MomentumSettings(compile=False, test=test)), stepped, plant.dt
        )
        assert [a["actuator"] for a in alarms] == [1]
        delays[test] = round(alarms[0]["time"] / plant.dt) - (onset + 1)
    assert 0 <= delays["glr"] <= 8
    assert delays["cusum"] > 40


def test_cusum_threshold_gives_the_run_length_on_noise():
    run_length, shift = 400.0, 1.0
    h = cusum_threshold(shift, run_length)
    rng = np.random.default_rng(0)
    lengths = []
    for _ in range(300):
        s, k = 0.0, 0
        while s <= h:
            s = max(0.0, s + rng.standard_normal() - shift / 2)
            k += 1
        lengths.append(k)
    assert np.mean(lengths) == pytest.approx(run_length, rel=0.2)
    assert cusum_threshold(shift, 10 * run_length) > h


def test_settings_and_config_errors():
    with pytest.raises(ConfigError, match="forgetting"):
        MomentumSettings(forgetting=1.5)
    with pytest.raises(ConfigError, match="healthy_gain_std"):
        MomentumSettings(healthy_gain_std=0.0)
    with pytest.raises(ConfigError, match="observer_gain"):
        Momentum(RobotArm2DOF(), MomentumSettings(observer_gain=1000.0, compile=False))
    with pytest.raises(ConfigError, match="actuators"):
        Momentum(RobotArm2DOF(), MomentumSettings(actuators=(2,), compile=False))
    data = ExperimentConfig.from_yaml("examples/configs/nominal_fault_sqp.yaml").to_dict()
    data["controller"]["wrappers"] = [{"type": "adaptive", "diagnoser": "nonesuch"}]
    with pytest.raises(ConfigError, match=r"controller\.wrappers\[0\]\.diagnoser\.type"):
        ExperimentConfig.from_dict(data)
    data["controller"]["wrappers"] = [
        {"type": "adaptive", "diagnoser": {"type": "momentum", "shift": -1.0}}
    ]
    with pytest.raises(ConfigError, match=r"controller\.wrappers\[0\]\.diagnoser\.shift"):
        ExperimentConfig.from_dict(data)
    data["controller"]["wrappers"] = [
        {"type": "adaptive", "diagnoser": {"type": "momentum", "test": "sprt"}}
    ]
    with pytest.raises(ConfigError, match=r"diagnoser\.test: expected one of glr, cusum"):
        ExperimentConfig.from_dict(data)
    data["controller"]["wrappers"] = [{"type": "adaptive", "diagnoser": "momentum"}]
    config = ExperimentConfig.from_dict(data)
    assert config.to_dict()["controller"]["wrappers"][0]["diagnoser"] == "momentum"


def test_on_the_urdf_arm_a_loss_shows_on_its_joint_only():
    pytest.importorskip("adam")
    from toolbox.models.urdf_arm import UrdfArm

    fault = ActuatorFault(actuator=2, gain=0.5, start_time=0.15)
    plant = UrdfArm("examples/robots/arm3dof.urdf", faults=[fault])
    x = plant.reset(np.array([0.0, 0.3, -0.5, 0.0, 0.0, 0.0]))
    states, inputs = [x], []
    for k in range(20):
        u = plant.holding_torque(x[:3]) + 3 * np.sin(0.5 * k + np.arange(3))
        inputs.append(u)
        x = plant.step(u)
        states.append(x)
    losses = run(Momentum(plant, SETTINGS), np.array(states), np.array(inputs), plant.dt)
    after = np.arange(20) * plant.dt >= 0.15 - 1e-9
    assert np.max(np.abs(losses[~after])) < 1e-6
    lost = 0.5 * np.array(inputs)[after, 2]
    np.testing.assert_allclose(losses[after, 2], lost, rtol=5e-3, atol=1e-3)  # second order
    assert np.max(np.abs(losses[after, :2])) < 1e-2 * np.max(np.abs(lost))


class RecordingFilter:
    """An EKF stand-in with gain states: records what the diagnoser fuses into it."""

    gains = (0, 1)

    def __init__(self):
        self.z = np.arange(6.0)
        self.fused = []

    def observe_gains(self, actuators, values, variances):
        self.fused.append((list(actuators), np.array(values), np.array(variances)))


def test_from_an_alarm_on_every_joints_gain_is_fused_into_an_ekf_with_gain_states():
    """The alarmed joint's at its identified gain, the other at 1: the filter must not
    explain one joint's loss by the other's gain."""
    plant = RobotArm2DOF()
    diagnoser = Momentum(plant, MomentumSettings(compile=False, noise_floor=0.01))
    ekf = RecordingFilter()
    assert diagnoser.bind(ekf) is diagnoser and diagnoser.ekf is ekf
    rng = np.random.default_rng(0)
    samples = iter(range(10_000))

    def unexplained(x, u, x_next, g, b):  # joint 1 keeps 60 % of its torque from sample 200
        true = np.array([1.0, 0.6 if next(samples) >= 200 else 1.0])
        return (true - g) * u - b + 0.01 * rng.standard_normal(2)

    diagnoser.unexplained = unexplained
    diagnoser.reset(np.zeros(4))
    diagnoser.update(0.0, np.zeros(2), np.zeros(4), None)
    for k in range(400):
        diagnoser.update((k + 1) * 0.015, np.zeros(2), np.zeros(4), np.array([5.0, 3.0]))
    alarms = diagnoser.events()
    assert [a["actuator"] for a in alarms] == [1]
    first = round(alarms[0]["time"] / 0.015) - 1  # the update that raised it
    assert len(ekf.fused) == 400 - first  # every sample from the alarm on
    actuators, values, variances = ekf.fused[-1]
    assert actuators == [0, 1] and values[0] == 1.0
    assert values[1] == pytest.approx(0.6, abs=0.01)
    assert variances[0] == pytest.approx(0.1**2)  # healthy_gain_std, above the fit's own
    assert 0 < variances[1] < 0.01
    assert np.all(variances > 0)
    np.testing.assert_array_equal(diagnoser._x, ekf.z[:4])  # the filter's corrected state
    for other in (object(), type("NoGains", (), {"gains": ()})()):
        assert Momentum(plant, MomentumSettings(compile=False)).bind(other).ekf is None
    quiet = Momentum(plant, MomentumSettings(compile=False, inform_estimator=False))
    assert quiet.bind(RecordingFilter()).ekf is None


def test_the_alarms_fit_is_refreshed_settle_seconds_later_over_the_samples_since_the_alarm():
    """The loss shows gradually over the first samples after the onset (a lagging
    estimate): the fit at the alarm holds them, the refreshed one fewer."""
    plant = RobotArm2DOF()
    settings = MomentumSettings(compile=False, noise_floor=0.01, settle=0.3, forgetting=1.0)
    diagnoser = Momentum(plant, settings)
    samples = iter(range(10_000))
    rng = np.random.default_rng(1)

    def kept(k):  # joint 0 keeps 50 % from sample 200, shown over 10 samples (the lag)
        return 1.0 if k < 200 else 0.5 + 0.05 * max(0, 210 - k)

    def unexplained(x, u, x_next, g, b):
        true = np.array([kept(next(samples)), 1.0])
        return (true - g) * u - b + 1e-3 * rng.standard_normal(2)

    diagnoser.unexplained = unexplained
    diagnoser.reset(np.zeros(4))
    diagnoser.update(0.0, np.zeros(2), np.zeros(4), None)
    gains = []
    for k in range(300):
        diagnoser.update((k + 1) * 0.015, np.zeros(2), np.zeros(4), np.array([8.0, 2.0]))
        gains.append(diagnoser.planned()[0][0])
    alarm = round(diagnoser.events()[0]["time"] / 0.015) - 1  # the update that raised it
    refresh = alarm + 20  # 0.3 s
    since_alarm = np.mean([kept(k) for k in range(refresh - 19, refresh + 1)])
    assert gains[refresh] == pytest.approx(since_alarm, abs=2e-3)
    assert abs(gains[refresh] - 0.5) < abs(gains[refresh - 1] - 0.5) - 0.005
    assert gains[-1] == pytest.approx(0.5, abs=0.02)  # the least squares then follow
