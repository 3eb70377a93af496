"""Loss signatures in a filter's innovations, and the momentum observer's innovation test."""

import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.diagnosers import Momentum, MomentumSettings, chi2_threshold
from toolbox.diagnosers.momentum import HOUR
from toolbox.diagnosers.signature import SignatureBank
from toolbox.experiment import run_experiment
from toolbox.models.robot_arm import RobotArm2DOF

DT = 0.015
# two decoupled double integrators (angle, rate per joint), angles measured
F = np.array([[1, 0, DT, 0], [0, 1, 0, DT], [0, 0, 1, 0], [0, 0, 0, 1]], float)
B = np.array([[DT**2 / 2, 0], [0, DT**2 / 2], [DT, 0], [0, DT]]) * np.array([1.0, 0.5])
H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
Q, R = np.diag([1e-10, 1e-10, 1e-4, 1e-4]), np.diag([1e-6, 1e-6])


def kalman_loop(n, gain, onset, actuator, noise=True, seed=0):
    """A linear Kalman filter on the double integrators while the plant delivers ``gain``
    times actuator's torque from sample ``onset`` on; yields each step's record and u."""
    rng = np.random.default_rng(seed)
    x, z, P = np.zeros(4), np.zeros(4), np.eye(4) * 1e-6
    for k in range(n):
        u = 10 * np.array([2.0 + np.sin(0.1 * k), -1.0 + 0.5 * np.cos(0.07 * k)])
        applied = u.copy()
        if k >= onset:
            applied[actuator] *= gain
        w = rng.multivariate_normal(np.zeros(4), Q) if noise else 0.0
        x = F @ x + B @ applied + w
        y = H @ x + (rng.multivariate_normal(np.zeros(2), R) if noise else 0.0)
        z_prior, P_prior = F @ z + B @ u, F @ P @ F.T + Q
        S = H @ P_prior @ H.T + R
        K = P_prior @ H.T @ np.linalg.inv(S)
        innovation = y - H @ z_prior
        z = z_prior + K @ innovation
        P = (np.eye(4) - K @ H) @ P_prior
        yield {"F": F, "F_u": B, "K": K, "S": S, "innovation": innovation}, u


def test_at_the_true_onset_the_signature_gives_the_loss_exactly_and_the_other_joint_less():
    bank = SignatureBank(4, [0, 1], ages=30)
    onset, n = 40, 65
    for step, u in kalman_loop(n, gain=0.6, onset=onset, actuator=1, noise=False):
        bank.update(step, H, u)
    age = n - 1 - onset  # the hypothesis started on the transition out of sample `onset`
    np.testing.assert_allclose(bank.loss()[age, 1], -0.4, rtol=1e-9)
    statistic = bank.statistic()
    # noise-free, the true onset explains the innovations exactly: the largest statistic
    # (Cauchy-Schwarz), older onsets misfit the samples before the fault
    assert statistic[age, 1] > 3 and statistic[age, 1] == statistic[:, 1].max()
    assert abs(statistic[age, 0]) < 1e-6  # decoupled joints: no signature on joint 0


def test_without_a_fault_the_statistic_is_standard_normal():
    bank = SignatureBank(4, [0, 1], ages=8)
    values = []
    for k, (step, u) in enumerate(kalman_loop(4000, 1.0, 0, 0, seed=3)):
        bank.update(step, H, u)
        if k >= 200 and k % 8 == 0:  # one value per window length: nearly independent
            values.append(bank.statistic()[7])
    values = np.array(values)
    assert abs(values.mean()) < 0.1
    assert 0.9 < values.std() < 1.1


def test_clear_drops_hypotheses_and_only_the_samples_since_count():
    bank = SignatureBank(4, [0, 1], ages=10)
    steps = list(kalman_loop(30, gain=0.5, onset=10, actuator=0, noise=False))
    for step, u in steps[:20]:
        bank.update(step, H, u)
    assert np.all(bank.information()[:, 0] > 0)
    bank.clear([0])
    assert np.all(bank.statistic()[:, 0] == 0) and np.all(bank.information()[:, 0] == 0)
    assert np.all(bank.information()[:, 1] > 0)  # the other joint keeps its hypotheses
    for step, u in steps[20:23]:
        bank.update(step, H, u)
    live = bank.information()[:, 0] > 0
    np.testing.assert_array_equal(live, np.arange(10) < 3)  # three onsets since the clear
    with pytest.raises(ValueError, match="ages"):
        SignatureBank(4, [0], ages=0)


def test_the_innovation_test_needs_an_ekf_and_splits_the_false_alarm_rate():
    plant = RobotArm2DOF()
    on = Momentum(plant, MomentumSettings(compile=False, innovation_test=True))
    off = Momentum(plant, MomentumSettings(compile=False))
    with pytest.raises(ConfigError, match="^innovation_test: .*controller.estimator"):
        on.bind(None)
    ages = round(1.0 / plant.dt)
    assert on.ages == ages
    tail = 0.01 / 2 * plant.dt / HOUR / (ages * 2)
    assert on.innovation_threshold == pytest.approx(np.sqrt(chi2_threshold(2 * tail)))
    glr_tail = 0.01 / 2 * plant.dt / HOUR / (len(on.windows) * 2)  # half the rate each
    assert on.threshold == pytest.approx(np.sqrt(chi2_threshold(glr_tail)))
    assert on.threshold > off.threshold
    with pytest.raises(ConfigError, match="^innovation_window"):
        MomentumSettings(innovation_window=0.0)
    with pytest.raises(ConfigError, match="^innovation_confirm"):
        MomentumSettings(innovation_confirm=-1)


def noisy_loop(faults, diagnoser, duration=3.0):
    data = ExperimentConfig.from_yaml("examples/configs/noise_ekf_sqp.yaml").to_dict()
    data.update(duration=duration, faults=faults)
    data["controller"]["sqp"]["compile"] = False
    data["controller"]["estimator"].update(compile=False, gains=[0, 1], plan_with_gains=False)
    adaptive = {"type": "adaptive", "actuators": [0, 1], "diagnoser": diagnoser}
    data["controller"]["wrappers"] = [adaptive]
    return run_experiment(ExperimentConfig.from_dict(data))


@pytest.mark.parametrize("joint", [0, 1])
def test_in_the_loop_a_loss_is_named_within_a_tenth_of_a_second_with_its_gain(joint):
    fault = {"type": "loss", "actuator": joint, "gain": 0.5, "start_time": 2.0}
    diagnoser = {"type": "momentum", "compile": False, "innovation_test": True}
    result = noisy_loop([fault], diagnoser)
    alarms = [e for e in result.events if e["type"] == "fault_alarm"]
    assert [e["actuator"] for e in alarms] == [joint]
    assert 2.0 < alarms[0]["time"] <= 2.1
    assert alarms[0]["gain"] == pytest.approx(0.5, abs=0.15)  # the signature's first estimate
    assert result.stats["gain_hat"][-1, joint] == pytest.approx(0.5, abs=0.05)  # refined
    assert result.stats["gain_hat"][-1, 1 - joint] == 1.0
    statistic = result.stats["innovation_glr"]
    assert statistic.shape == (len(result.time) - 1, 2)


def test_the_alarm_waits_innovation_confirm_samples_and_then_holds_the_other_joint():
    fault = {"type": "loss", "actuator": 0, "gain": 0.5, "start_time": 2.0}
    times, results = {}, {}
    for confirm in (0, 2):
        diagnoser = {
            "type": "momentum",
            "compile": False,
            "innovation_test": True,
            "innovation_confirm": confirm,
        }
        results[confirm] = result = noisy_loop([fault], diagnoser, duration=2.8)
        alarms = [e for e in result.events if e["type"] == "fault_alarm"]
        assert [e["actuator"] for e in alarms] == [0]
        times[confirm] = alarms[0]["time"]
    # the loop is the same until the first alarm: the crossing comes on the same sample
    assert times[2] - times[0] == pytest.approx(2 * DT, abs=1e-9)
    result = results[0]
    k = int(round(times[0] / DT))
    statistic = result.stats["innovation_glr"]
    threshold = Momentum(RobotArm2DOF(), MomentumSettings(compile=False, innovation_test=True))
    assert statistic[k, 0] > threshold.innovation_threshold >= statistic[k - 1].max()
    held = round(0.5 / DT)  # settle: after the alarm's sample the other joint's tests wait
    np.testing.assert_array_equal(statistic[k + 1 : k + held, 1], 0.0)
    assert np.all(statistic[k + 1 :, 0] == 0.0)  # an alarmed joint is not tested again
    assert np.any(statistic[k + held + 1 :, 1] != 0.0)


def test_a_loss_beyond_the_actuators_torque_is_held_to_g_zero():
    """The yaw joint of an upright arm at rest needs no torque: its signature is tiny, and
    an unbounded fit explains another joint's loss with a gain far below 0."""
    bank = SignatureBank(4, [0, 1], ages=4)
    bank._live[:] = True
    bank._d[:] = [[-2.0, -0.5]] * 4  # fits: g - 1 = -2 (impossible) and -0.5
    bank._c[:] = [[1.0, 1.0]] * 4
    statistic = bank.statistic()
    np.testing.assert_allclose(statistic[0], [np.sqrt(2 * 2.0 - 1.0), 0.5])  # 2 log LR at g = 0
    np.testing.assert_allclose(bank.loss()[0], [-1.0, -0.5])
    bank._d[:] = -1.0  # exactly g = 0: both forms agree
    np.testing.assert_allclose(bank.statistic()[0], [1.0, 1.0])
    bank._d[:] = 0.5  # a gain above 1 is no loss
    assert np.all(bank.statistic() < 0) and np.all(bank.loss() == 0)


def test_an_innovation_alarm_takes_the_better_of_the_signatures_gain_and_the_momentum_fit():
    from tests.diagnosers.test_momentum import loss_on_joint_1

    def alarmed(information):
        settings = MomentumSettings(compile=False, warmup=5.0)  # no alarm of its own yet
        diagnoser = loss_on_joint_1(Momentum(RobotArm2DOF(), settings), onset=150, n=160)
        assert not diagnoser.alarmed.any() and np.isfinite(diagnoser._var[1])
        diagnoser._raise(1, 2.4, onset=10, gain=(0.3, information))
        return diagnoser

    sure = alarmed(1e12)  # a signature far more certain than ten samples of momentum
    assert sure._theta[1, 0] == 0.3
    assert sure._var[1] * sure._cov[1, 0, 0] == pytest.approx(1e-12)
    vague = alarmed(1e-6)  # a signature that says next to nothing: the momentum's fit
    assert vague._theta[1, 0] == pytest.approx(0.6, abs=0.02)
