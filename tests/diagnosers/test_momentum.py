"""The generalized-momentum observer on the 2-DOF arm's sampled model, short runs."""

import casadi as ca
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
    with pytest.raises(ConfigError) as err:
        Momentum(plant, MomentumSettings(compile=False, max_window=0.01))
    assert str(err.value) == "max_window: must be >= one sample (0.015 s)"
    eight = Momentum(plant, MomentumSettings(compile=False, max_window=0.12))  # 8 samples
    assert eight.windows == (1, 2, 4, 8)
    one = Momentum(plant, MomentumSettings(compile=False, max_window=0.015))  # one sample
    assert one.windows == (1,)


def samples(diagnoser, losses, dt):
    """Run ``update`` on a loss sequence (n, n_u) given as the unexplained torque, from
    a reset at rest; yields after each of its n samples."""
    stream = iter(losses)
    diagnoser.unexplained = lambda *args: -next(stream)  # g 1, b 0: w = -tau_d
    n = diagnoser.n_u
    diagnoser.reset(np.zeros(2 * n))
    diagnoser.update(0.0, np.zeros(n), np.zeros(2 * n), None)
    for k in range(len(losses)):
        diagnoser.update((k + 1) * dt, np.zeros(n), np.zeros(2 * n), np.ones(n))
        yield k


def feed(diagnoser, losses, dt):
    """The alarms of :func:`samples` over ``losses``."""
    alarms = []
    for _ in samples(diagnoser, losses, dt):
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


def test_the_broken_line_tests_spread_follows_the_inertia_of_the_posture():
    """w is about M(q) times a velocity error's change: at a posture where joint 1's
    inertia row is four times larger its noise is four times larger at once. The test's
    spread, scaled by ||M_1(q)||, follows it: no alarm, where a spread in N m that
    lags the posture change alarms; a step of two noise deviations still alarms."""
    plant = RobotArm2DOF()
    rng = np.random.default_rng(5)
    noise = rng.standard_normal((6_003, 2))
    w = (noise[1:] - noise[:-1]) / np.sqrt(2)
    switch = 3000
    inertia = np.where(np.arange(len(w))[:, None] < switch, 1.0, [1.0, 4.0])
    scaled = w * inertia

    def run(losses, follows):
        diagnoser = Momentum(plant, MomentumSettings(compile=False, settle=0.0))
        rows = iter(inertia)  # one per sample, as the state estimates come
        p = np.zeros(2)
        diagnoser._momentum = lambda x: (p, next(rows) if follows else np.ones(2))
        return diagnoser, feed(diagnoser, losses, plant.dt)

    follows, alarms = run(scaled, follows=True)
    assert alarms == []
    sigma = np.sqrt(follows._window_var[0]) * follows._inertia
    np.testing.assert_allclose(follows._inertia, [1.0, 4.0])
    assert 3.0 < sigma[1] / sigma[0] < 5.0  # the spread in N m, four times joint 0's
    assert run(scaled, follows=False)[1] != []  # in N m it alarms after the switch
    stepped = scaled[: switch + 400].copy()
    stepped[switch + 200 :, 1] += 2 * 4.0  # two noise deviations of joint 1 at that posture
    alarms = run(stepped, follows=True)[1]
    assert [a["actuator"] for a in alarms] == [1] and alarms[0]["time"] > (switch + 200) * plant.dt


def test_the_spread_is_held_per_unit_of_inertia_from_the_warm_up_on():
    """Twice the inertia and twice the noise: the same spread per unit of inertia, from
    the warm-up's first estimate to the tracked one."""
    plant = RobotArm2DOF()
    noise = np.random.default_rng(6).standard_normal((1_003, 2))
    w = (noise[1:] - noise[:-1]) / np.sqrt(2)
    spreads = []
    for scale in (1.0, 2.0):
        diagnoser = Momentum(plant, MomentumSettings(compile=False))
        diagnoser._momentum = lambda x, scale=scale: (np.zeros(2), np.full(2, scale))
        warm = None
        for _ in samples(diagnoser, w * scale, plant.dt):
            if warm is None and diagnoser._window_var is not None:
                warm = diagnoser._window_var.copy()
        spreads.append((warm, diagnoser._window_var.copy()))
    for one, two in zip(*spreads):
        np.testing.assert_allclose(two, one, rtol=1e-9)


def test_the_momentum_function_gives_the_norms_of_the_inertia_rows():
    plant = RobotArm2DOF()
    diagnoser = Momentum(plant, MomentumSettings(compile=False))
    x = np.array([0.3, -0.7, 0.5, 1.5])
    mass = np.asarray(plant.rigid_body_terms()[0](x[:2]))
    p, rows = (np.asarray(v).ravel() for v in diagnoser.momentum_function(x))
    np.testing.assert_allclose(p, mass @ x[2:], rtol=1e-12)
    np.testing.assert_allclose(rows, np.linalg.norm(mass, axis=1), rtol=1e-12)
    np.testing.assert_allclose(diagnoser.momentum(x), p, rtol=1e-12)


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
    # the fit's own: the noise variance of w times the least squares' covariance
    assert variances[1] == pytest.approx(diagnoser._var[1] * diagnoser._cov[1, 0, 0], rel=1e-12)
    assert np.all(variances > 0)
    np.testing.assert_array_equal(diagnoser._x, ekf.z[:4])  # the filter's corrected state
    for other in (object(), type("NoGains", (), {"gains": ()})()):
        assert Momentum(plant, MomentumSettings(compile=False)).bind(other).ekf is None
    quiet = Momentum(plant, MomentumSettings(compile=False, inform_estimator=False))
    assert quiet.bind(RecordingFilter()).ekf is None


def test_the_alarms_fit_is_refreshed_settle_seconds_later_over_the_samples_since_the_alarm():
    """The loss shows gradually over the first samples after the onset (a lagging
    estimate): the fit at the alarm holds them, the refreshed one fewer (the fit of
    the lost torque, ``identification: momentum``)."""
    plant = RobotArm2DOF()
    settings = MomentumSettings(
        compile=False, noise_floor=0.01, settle=0.3, forgetting=1.0, identification="momentum"
    )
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


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("observer_gain", 0.0, "must be > 0 1/s, got 0.0"),
        ("forgetting", 0.0, "must be in (0, 1], got 0.0"),
        ("forgetting", 1.5, "must be in (0, 1], got 1.5"),
        ("false_alarm_rate", 0.0, "must be > 0 per hour"),
        ("test", "sprt", "expected one of glr, cusum, got 'sprt'"),
        ("max_window", 0.0, "must be > 0 s, got 0.0"),
        ("shift", 0.0, "must be > 0, got 0.0"),
        ("warmup", -0.1, "must be >= 0 s, got -0.1"),
        ("noise_floor", 0.0, "must be > 0 N m, got 0.0"),
        ("settle", -0.1, "must be >= 0 s, got -0.1"),
        ("identification", "ekf", "expected one of momentum, readings, got 'ekf'"),
        ("identification_window", 0.0, "must be > 0 s, got 0.0"),
        ("fit_steps_per_sample", 0, "must be >= 1 (or null: the whole fit at once), got 0"),
        ("healthy_gain_std", 0.0, "must be > 0, got 0.0"),
        ("noise_window", 0.0, "must be > 0 s, got 0.0"),
        ("min_excitation", -0.1, "must be >= 0 N m"),
        ("actuators", (), "must be distinct indices >= 0, got []"),
        ("actuators", (0, 0), "must be distinct indices >= 0, got [0, 0]"),
        ("actuators", (-1,), "must be distinct indices >= 0, got [-1]"),
    ],
)
def test_a_setting_out_of_its_range_is_refused_naming_its_key(key, value, message):
    with pytest.raises(ConfigError) as err:
        MomentumSettings(**{key: value})
    assert err.value.path == key and str(err.value) == f"{key}: {message}"


def test_settings_on_the_edges_of_their_ranges_are_accepted():
    edges = dict(observer_gain=0.5, forgetting=1.0, false_alarm_rate=0.5, max_window=0.5)
    edges |= dict(shift=0.5, warmup=0.0, noise_floor=0.5, settle=0.0, healthy_gain_std=0.5)
    edges |= dict(noise_window=0.5, min_excitation=0.0, actuators=(0,))
    assert MomentumSettings(**edges).actuators == (0,)
    assert MomentumSettings(forgetting=0.5).forgetting == 0.5
    assert MomentumSettings(actuators=(1, 0)).actuators == (1, 0)


def test_the_observer_gain_may_reach_one_over_the_sample_time_and_no_further():
    plant = RobotArm2DOF()  # dt 15 ms
    assert Momentum(plant, MomentumSettings(compile=False, observer_gain=1 / plant.dt))
    with pytest.raises(ConfigError) as err:
        Momentum(plant, MomentumSettings(compile=False, observer_gain=1.5 / plant.dt))
    assert str(err.value) == "observer_gain: must be <= 1/dt = 66.6667 1/s"
    with pytest.raises(ConfigError) as err:
        Momentum(plant, MomentumSettings(compile=False, actuators=(0, 2)))
    assert str(err.value) == "actuators: the plant has 2 actuators, got [0, 2]"


def test_the_cusum_threshold_spreads_the_false_alarm_rate_over_both_sides_of_each_joint():
    plant = RobotArm2DOF()  # dt 15 ms, two joints
    diagnoser = Momentum(plant, MomentumSettings(compile=False, test="cusum", shift=0.5))
    run_length = 3600 / plant.dt * 4 / 0.01  # samples per false alarm of one of 4 tests
    assert diagnoser.threshold == pytest.approx(cusum_threshold(0.5, run_length), rel=1e-12)
    assert repr(diagnoser) == f"Momentum(actuators=[0, 1], threshold={diagnoser.threshold:.2f})"


def test_one_least_squares_step_with_forgetting_is_the_textbook_update():
    diagnoser = Momentum(RobotArm2DOF(), MomentumSettings(compile=False, forgetting=0.9))
    diagnoser._rls(1, np.array([2.0]), 1.5)  # from g 1, covariance 100
    gain = 100 * 2 / (0.9 + 2 * 100 * 2)
    assert diagnoser._theta[1, 0] == pytest.approx(1 + gain * (1.5 - 2.0), rel=1e-12)
    assert diagnoser._cov[1, 0, 0] == pytest.approx((100 - gain * 2 * 100) / 0.9, rel=1e-12)
    assert diagnoser._theta[0, 0] == 1.0 and diagnoser._cov[0, 0, 0] == 100.0


def test_a_refit_is_the_weighted_least_squares_of_the_last_samples_with_bias():
    excitation = float(np.std([4.0, 2.0, 5.0]))  # joint 1's torque std: on the bound
    settings = MomentumSettings(compile=False, forgetting=0.5, bias=True, min_excitation=excitation)
    diagnoser = Momentum(RobotArm2DOF(), settings)
    u = np.array([1.0, 4.0, 2.0, 5.0])
    y = np.array([9.0, 3.0, 2.0, 3.5])  # joint 1's targets
    for uk, yk in zip(u, y):
        phi = np.array([[0.0, 1.0], [uk, 1.0]])
        diagnoser._history.append((phi, np.array([0.0, yk])))
    diagnoser._refit(1, 3)  # the last three: g 0.5, b 1 fits them exactly
    np.testing.assert_allclose(diagnoser._theta[1], [0.5, 1.0], atol=1e-5)
    phi = np.stack([u[1:], np.ones(3)], axis=1)
    info = phi.T @ np.diag([0.25, 0.5, 1.0]) @ phi + 1e-6 * np.eye(2)  # newest weighs 1
    np.testing.assert_allclose(diagnoser._cov[1], np.linalg.inv(info), rtol=1e-9)
    assert diagnoser._torque_std[1] == pytest.approx(np.std(u[1:]), rel=1e-12)
    assert diagnoser.identifiable().tolist() == [False, True]  # torque std 0 and 1.25 N m
    without_bias = Momentum(RobotArm2DOF(), MomentumSettings(compile=False)).identifiable()
    assert without_bias.dtype == bool and without_bias.tolist() == [True, True]


@pytest.mark.parametrize(("warmup", "warm"), [(0.3, 20), (0.0, 2)])  # at least 2 samples
def test_the_noise_of_the_lost_torque_is_learnt_from_its_differences_then_tracked_clipped(
    warmup, warm
):
    """Warm-up: the median of (dw)^2 / 2 over min(warmup, noise_window), scaled to a
    variance (the chi^2(1) median 0.455); then an average over noise_window that
    clips each new (dw)^2 / 2 at 16 variances (4 sigma)."""
    plant = RobotArm2DOF()  # dt 15 ms
    settings = MomentumSettings(
        compile=False, warmup=warmup, noise_window=1.5, actuators=(0,), false_alarm_rate=1e-6
    )
    rng = np.random.default_rng(5)
    w = 0.2 * rng.standard_normal((60, 2))
    w[40, 1] += 50.0  # a spike on the joint not diagnosed: clipped, and no alarm
    diagnoser = Momentum(plant, settings)
    assert feed(diagnoser, w, plant.dt) == []
    half_squares = np.diff(np.vstack([np.zeros(2), w]), axis=0) ** 2 / 2
    variance = np.median(half_squares[:warm], axis=0) / 0.455
    a = plant.dt / 1.5
    for square in half_squares[warm:]:
        variance = (1 - a) * variance + a * np.minimum(square, 16 * variance)
    np.testing.assert_allclose(diagnoser.diagnostics()["residual_std"], np.sqrt(variance))


def loss_on_joint_1(diagnoser, kept=0.6, bias=0.0, onset=100, n=200, seed=0):
    """Run ``n`` samples whose joint 1 keeps ``kept`` of its torque and gains ``bias`` N m
    from sample ``onset`` (the model's sample replaced by the truth); the torque varies."""
    rng = np.random.default_rng(seed)
    samples = iter(range(10_000))

    def unexplained(x, u, x_next, g, b):
        k = next(samples)
        true_g = np.array([1.0, kept if k >= onset else 1.0])
        true_b = np.array([0.0, bias if k >= onset else 0.0])
        return (true_g - g) * u + true_b - b + 0.01 * rng.standard_normal(2)

    diagnoser.unexplained = unexplained
    diagnoser.reset(np.zeros(4))
    diagnoser.update(0.0, np.zeros(2), np.zeros(4), None)
    for k in range(n):
        u = np.array([5.0, 6.0 + 3.0 * np.sin(0.2 * k)])
        diagnoser.update((k + 1) * 0.015, np.zeros(2), np.zeros(4), u)
    return diagnoser


def test_the_diagnosis_reports_the_diagnosed_joints_gain_and_bias_and_a_withdrawal_resets_them():
    settings = MomentumSettings(compile=False, warmup=0.3, bias=True, actuators=(1,))
    diagnoser = loss_on_joint_1(Momentum(RobotArm2DOF(), settings), kept=0.6, bias=2.0)
    [alarm] = diagnoser.events()
    assert alarm["actuator"] == 1
    diagnosis = diagnoser._diagnosis()
    assert np.isnan(diagnosis.residual[0]) and diagnosis.residual[1] == diagnoser.residual[1]
    assert diagnosis.alarm.tolist() == [False, True]
    assert diagnosis.effectiveness[0] == 1.0
    assert diagnosis.effectiveness[1] == pytest.approx(0.6, abs=0.02)
    assert diagnosis.bias[1] == pytest.approx(2.0, abs=0.2)
    u = 6.0 + 3.0 * np.sin(0.2 * 199)  # the last torque on joint 1
    assert diagnoser.loss[1] == pytest.approx(0.4 * u - 2.0, abs=0.05)  # (1 - g) u - b
    g, b = diagnoser.planned()
    assert (
        g.tolist() == diagnosis.effectiveness.tolist() and b[0] == 0.0 and b[1] == diagnosis.bias[1]
    )
    np.testing.assert_array_equal(diagnosis.effectiveness_var, diagnoser._cov[:, 0, 0])
    np.testing.assert_array_equal(diagnosis.bias_var, diagnoser._cov[:, 1, 1])
    assert diagnosis.sensor_alarm.dtype == bool and not diagnosis.sensor_alarm.any()
    diagnoser.withdraw(1)
    diagnosis = diagnoser._diagnosis()
    assert diagnoser.events() == [] and not diagnosis.alarm.any()
    assert diagnosis.effectiveness.tolist() == [1.0, 1.0] and diagnosis.bias[1] == 0.0
    assert diagnosis.effectiveness_var[1] == 100.0 and diagnosis.bias_var[1] == 100.0
    assert diagnoser.planned()[1].tolist() == [0.0, 0.0]
    without_bias = Momentum(RobotArm2DOF(), MomentumSettings(compile=False))._diagnosis()
    assert without_bias.bias.tolist() == [0.0, 0.0] and np.isnan(without_bias.bias_var).all()
    fresh = Momentum(RobotArm2DOF(), settings)._diagnosis()  # g 1 and b 0, both uncertain
    assert fresh.bias.tolist() == [0.0, 0.0] and fresh.bias_var.tolist() == [100.0, 100.0]
    assert fresh.effectiveness_var.tolist() == [100.0, 100.0]


def glr_reference(w, dt, windows, warm_samples, floor, rates):
    """The broken-line statistic per sample (n, n_u) of the module docstring, without alarms:
    P_k = sum of w dt; from sample ``warm_samples`` on, T_W = the fitted slope over the last
    2 W + 1 values of P; sigma_W from the warm-up, then tracked on the calm samples."""
    lost = np.vstack([np.zeros(w.shape[1]), np.cumsum(w * dt, axis=0)])  # P_0 .. P_n
    slopes = [broken_line_slope(window) / dt for window in windows]
    variance = []
    for a, weights in enumerate(slopes):
        if a == 0 or warm_samples + 1 >= 3 * len(weights):
            fits = np.lib.stride_tricks.sliding_window_view(
                lost[: warm_samples + 1], len(weights), axis=0
            )
            variance.append(np.median((fits @ weights) ** 2, axis=0) / 0.455)
        else:
            variance.append(variance[-1] / 2)
    variance = np.array(variance)
    statistics = np.zeros((len(w), w.shape[1]))
    longest = np.zeros((len(w), w.shape[1]), int)  # the window of the largest
    for k in range(warm_samples, len(w) + 1):
        z = np.zeros((len(windows), w.shape[1]))
        for a, weights in enumerate(slopes):
            if k + 1 < len(weights):  # the window reaches back before P_0
                continue
            estimate = weights @ lost[k + 1 - len(weights) : k + 1]
            z[a] = np.abs(estimate) / np.maximum(np.sqrt(variance[a]), floor)
            calm = z[a] < 3.0
            tracked = (1 - rates[a]) * variance[a] + rates[a] * estimate**2 / 0.9733
            variance[a] = np.where(calm, tracked, variance[a])
        statistics[k - 1] = z.max(axis=0)
        longest[k - 1] = np.array(windows)[np.argmax(z, axis=0)]
    return statistics, longest


@pytest.mark.parametrize(
    ("warmup", "warm_samples"),
    [
        (0.3, 20),
        (0.39, 26),
        (0.0, 12),
    ],  # 27 samples hold window 4 thrice; 12 fit window 1 ten times
)
def test_the_broken_line_statistic_is_the_largest_normalized_slope_over_the_windows(
    warmup, warm_samples
):
    """Against the statistic written out from the docstring, on noise, sample by sample,
    with windows longer than the warm-up (started at half the variance of the one before)."""
    plant = RobotArm2DOF()  # dt 15 ms
    settings = MomentumSettings(
        compile=False, warmup=warmup, max_window=0.5, noise_window=0.6, noise_floor=0.02
    )
    diagnoser = Momentum(plant, settings)
    assert diagnoser.windows == (1, 2, 4, 8, 16, 32)
    rng = np.random.default_rng(3)
    w = 0.1 * rng.standard_normal((150, 2))
    w[:, 1] *= 0.1  # joint 1 below the noise floor
    statistics = [diagnoser.diagnostics()["glr"] for _ in samples(diagnoser, w, plant.dt)]
    assert diagnoser.events() == []
    spans = 2 * np.array(diagnoser.windows) + 1
    rates = plant.dt / np.maximum(0.6, 4 * spans * plant.dt)
    expected, _ = glr_reference(w, plant.dt, diagnoser.windows, warm_samples, 0.02, rates)
    np.testing.assert_allclose(statistics, expected, rtol=1e-9, atol=1e-12)
    first = warm_samples - 1  # the update at the end of the warm-up
    assert expected[first - 1].max() == 0.0 and expected[first].min() > 0


def test_the_alarm_fires_on_the_first_sample_above_the_threshold_and_holds_the_other_joint():
    """Fitted from the onset of the window that crossed; the other joint's windows restart
    once the hold (settle) is over."""
    plant = RobotArm2DOF()  # dt 15 ms
    settings = MomentumSettings(
        compile=False,
        warmup=0.3,
        max_window=0.5,
        noise_window=0.6,
        settle=0.15,
        identification="momentum",  # the lost torque is given, there are no readings
    )
    diagnoser = Momentum(plant, settings)
    rng = np.random.default_rng(8)
    w = 0.1 * rng.standard_normal((120, 2))
    w[60:, 0] += 0.3  # the loss of joint 0 from sample 61
    statistics, gains = [], []
    for _ in samples(diagnoser, w, plant.dt):
        statistics.append(diagnoser.diagnostics()["glr"])
        gains.append(diagnoser.planned()[0][0])
    statistics = np.array(statistics)
    spans = 2 * np.array(diagnoser.windows) + 1
    rates = plant.dt / np.maximum(0.6, 4 * spans * plant.dt)
    expected, window = glr_reference(w, plant.dt, diagnoser.windows, 20, 0.05, rates)
    first = int(np.argmax(expected[:, 0] > diagnoser.threshold))  # update first + 1
    assert 60 < first < 75 and np.all(expected[:first, 1] <= diagnoser.threshold)
    [alarm] = diagnoser.events()
    assert alarm["actuator"] == 0 and alarm["time"] == round((first + 1) * plant.dt, 9)
    np.testing.assert_allclose(statistics[: first + 1], expected[: first + 1], rtol=1e-9)
    onset = window[first, 0]
    y = 1 - w[first + 1 - onset : first + 1, 0]  # g u with u = 1: the fit's targets
    weights = 0.99 ** np.arange(onset)[::-1]
    assert alarm["gain"] == pytest.approx(weights @ y / (weights.sum() + 1e-6), rel=1e-9)
    # refitted 10 samples (at least 10, 0.15 s) later over those samples, whose targets
    # g u = tau_d + g_hat u are taken with the gain planned then
    y = np.array(gains[first : first + 10]) - w[first + 1 : first + 11, 0]
    weights = 0.99 ** np.arange(10)[::-1]
    assert gains[first + 10] == pytest.approx(weights @ y / (weights.sum() + 1e-6), rel=1e-9)
    assert gains[first + 9] != pytest.approx(gains[first + 10], rel=1e-9)
    # held through the update 9 samples (0.135 s) after the alarm's; window 1 spans 3
    assert np.all(statistics[first + 1 : first + 11, 1] == 0.0)
    assert np.all(statistics[first + 1 : first + 11, 0] > 0.0)  # the alarmed joint's go on
    assert statistics[first + 11, 1] > 0.0


def test_of_a_longer_state_estimate_only_the_arms_state_is_read():
    """An estimate with disturbance states after [q, dq] leaves nothing unexplained."""
    plant = RobotArm2DOF()
    states, inputs = transient(plant, n=30)
    longer = np.hstack([states, np.tile([7.0, -3.0], (len(states), 1))])
    losses = run(Momentum(plant, SETTINGS), longer, inputs, plant.dt)
    assert np.max(np.abs(losses)) < 1e-6


def test_the_model_with_a_gain_and_a_bias_explains_a_sample_under_them():
    """x_next from the torque g u + b: nothing unexplained with (g, b), and without them
    about the torque (g - 1) u + b that the healthy model misses."""
    plant = RobotArm2DOF()
    diagnoser = Momentum(plant, SETTINGS)
    x = plant.reset(np.array([0.3, -0.4, 0.5, -0.2]))
    u = plant.holding_torque(0.3, -0.4) + np.array([4.0, -3.0])
    g, b = np.array([1.0, 0.6]), np.array([0.0, 2.0])
    x_next = plant.step(g * u + b)
    np.testing.assert_allclose(diagnoser.unexplained(x, u, x_next, g, b), 0.0, atol=1e-8)
    missed = diagnoser.unexplained(x, u, x_next)  # g 1, b 0
    np.testing.assert_allclose(missed, (g - 1) * u + b, rtol=1e-3, atol=1e-3)
    mass = np.array(ca.DM(plant.mass_matrix(x[1])))
    np.testing.assert_allclose(diagnoser.momentum(x), mass @ x[2:], rtol=1e-12)


@pytest.mark.parametrize("sign", [1.0, -1.0])  # a loss, or a joint stronger than modelled
def test_the_cusum_on_the_normalized_lost_torque_alarms_and_fits_from_its_change_point(sign):
    """Against the two-sided CUSUM written out: w / sigma (sigma from the noise tracker)
    less the drift shift / 2, from the warm-up on; at the alarm the gain is fitted over
    the samples since that side was last 0, and the other joint is held at 0 for settle."""
    plant = RobotArm2DOF()  # dt 15 ms
    settings = MomentumSettings(
        compile=False, test="cusum", warmup=0.3, noise_window=1.5, shift=1.2, settle=0.15
    )
    diagnoser = Momentum(plant, settings)
    rng = np.random.default_rng(4)
    w = rng.standard_normal((150, 2))
    w[:, 0] *= 0.04  # below the noise floor
    w[60:, 1] += sign * 1.5  # the fault of joint 1 from sample 61
    statistics = [diagnoser.diagnostics()["cusum"] for _ in samples(diagnoser, w, plant.dt)]
    half_squares = np.diff(np.vstack([np.zeros(2), w]), axis=0) ** 2 / 2
    variance = np.median(half_squares[:20], axis=0) / 0.455
    a, drift = plant.dt / 1.5, 0.6
    sums, since, expected, alarm = np.zeros((2, 2)), np.zeros((2, 2), int), [], None
    for k in range(19, len(w)):  # the variance is known from the 20th sample (0.3 s)
        if k > 19:
            variance = (1 - a) * variance + a * np.minimum(half_squares[k], 16 * variance)
        z = w[k] / np.maximum(np.sqrt(variance), 0.05)
        for i in (0, 1):
            sums[i] = max(0.0, sums[i, 0] + z[i] - drift), max(0.0, sums[i, 1] - z[i] - drift)
            since[i] = np.where(sums[i] > 0, since[i] + 1, 0)
        expected.append(sums.max(axis=1))
        if sums.max() > diagnoser.threshold:
            alarm = k
            break
    np.testing.assert_allclose(statistics[19 : alarm + 1], expected, rtol=1e-9)
    assert 60 < alarm < 80 and np.all(np.array(statistics)[:19] == 0.0)
    [event] = diagnoser.events()
    assert event["actuator"] == 1 and event["time"] == round((alarm + 1) * plant.dt, 9)
    onset = since[1, 0 if sign > 0 else 1]  # the upper side if w rose, else the lower
    y = 1 - w[alarm + 1 - onset : alarm + 1, 1]
    weights = 0.99 ** np.arange(onset)[::-1]
    assert event["gain"] == pytest.approx(weights @ y / (weights.sum() + 1e-6), rel=1e-9)
    statistics = np.array(statistics)
    assert np.any(statistics[19:alarm, 0] > 0)
    assert np.all(statistics[alarm + 1 : alarm + 10, 0] == 0.0)  # 0.15 s from the alarm
    assert np.any(statistics[alarm + 10 :, 0] > 0)


def test_the_registry_builds_the_observer_on_the_plant_and_refuses_no_plant():
    from toolbox.diagnosers.momentum import ENTRY

    settings = MomentumSettings(compile=False, actuators=(1,))
    assert ENTRY.settings is MomentumSettings
    diagnoser = ENTRY.factory(settings, RobotArm2DOF(), None)
    assert isinstance(diagnoser, Momentum) and diagnoser.settings is settings
    assert diagnoser.actuators == (1,)
    with pytest.raises(ConfigError) as err:
        ENTRY.factory(settings, None, None)
    assert str(err.value) == "type: the momentum observer needs the plant's model"


def stepper(diagnoser):
    """Start ``diagnoser`` at rest; the function it returns feeds one sample of lost torque
    w (n_u,) (the model's sample replaced: tau_d from w and the planned gain, u = 1)."""
    n = diagnoser.n_u
    state = {"k": 0, "w": np.zeros(n)}
    diagnoser.unexplained = lambda x, u, x_next, g, b: -state["w"] - (g - 1) * u - b
    diagnoser.reset(np.zeros(2 * n))
    diagnoser.update(0.0, np.zeros(n), np.zeros(2 * n), None)

    def step(w):
        state["k"] += 1
        state["w"] = np.asarray(w, float)
        diagnoser.update(state["k"] * diagnoser.dt, np.zeros(n), np.zeros(2 * n), np.ones(n))
        return diagnoser.diagnostics()

    return step


@pytest.mark.parametrize("test", ["glr", "cusum"])
def test_a_withdrawn_alarm_restarts_the_joints_test_and_releases_the_others(test):
    settings = MomentumSettings(compile=False, test=test, warmup=0.3, settle=1.0)
    diagnoser = Momentum(RobotArm2DOF(), settings)
    step = stepper(diagnoser)
    rng = np.random.default_rng(2)
    for _ in range(40):
        step(0.1 * rng.standard_normal(2))
    while not diagnoser.alarmed[1]:
        step([0.1 * rng.standard_normal(), 3.0])
    statistic = diagnoser.diagnostics()[test]
    assert statistic[1] > diagnoser.threshold
    diagnoser.withdraw(1)
    after = diagnoser.diagnostics()
    assert after["gain_rls"][1] == 1.0 and diagnoser.planned()[0][1] == 1.0
    if test == "cusum":
        assert after["cusum"][1] == 0.0  # restarted
    first = step([2.0, 0.0])
    if test == "glr":
        assert first["glr"][1] == 0.0  # its windows start after the withdrawal
    step([2.0, 0.0])
    assert step([2.0, 0.0])[test][0] > 0.0  # joint 0 is tested again: the hold is over


@pytest.mark.parametrize("test", ["glr", "cusum"])
def test_of_two_joints_crossing_on_one_sample_the_first_alarms_and_the_other_is_held(test):
    settings = MomentumSettings(compile=False, test=test, warmup=0.3)
    diagnoser = Momentum(RobotArm2DOF(), settings)
    step = stepper(diagnoser)
    rng = np.random.default_rng(6)
    for _ in range(40):
        step(0.1 * rng.standard_normal(2))
    statistic = step([50.0, 50.0])[test]
    assert [e["actuator"] for e in diagnoser.events()] == [0]
    assert statistic[0] > diagnoser.threshold
    if test == "cusum":
        assert statistic[1] == 0.0  # held from the alarm on


def test_a_cusum_restarted_by_a_hold_or_a_withdrawal_counts_its_change_point_from_zero():
    """The fit at an alarm covers the samples since the statistic last left 0: after a
    hold or a withdrawal, the two samples of the new fault only."""
    settings = MomentumSettings(compile=False, test="cusum", warmup=0.3, settle=0.15)
    diagnoser = Momentum(RobotArm2DOF(), settings)
    step = stepper(diagnoser)
    rng = np.random.default_rng(9)
    for _ in range(40):
        step(0.1 * rng.standard_normal(2))
    alarmed = step([0.0, 50.0])["cusum"][1]  # joint 1 alarms, joint 0 is held for 0.15 s
    for _ in range(9):
        statistic = step([0.5, 0.1 * rng.standard_normal()])["cusum"]
        assert statistic[0] == 0.0 and statistic[1] != alarmed  # the alarmed joint's goes on
        alarmed = statistic[1]
    fit = (0.99 * (1 - 0.5) + (1 - 50.0)) / (1.99 + 1e-6)  # targets g u = 1 - w, u = 1
    # 0.15 s after the alarm: tested again; above the drift, below the threshold
    assert step([0.5, 0.0])["cusum"][0] > 0.0
    assert not diagnoser.alarmed[0]
    step([50.0, 0.0])
    assert diagnoser.events()[-1]["actuator"] == 0
    assert diagnoser.events()[-1]["gain"] == pytest.approx(fit, rel=1e-9)
    diagnoser.withdraw(1)
    step([0.0, 0.5])
    step([0.0, 50.0])
    assert diagnoser.events()[-1]["actuator"] == 1
    assert diagnoser.events()[-1]["gain"] == pytest.approx(fit, rel=1e-9)


def test_an_alarm_reports_its_time_to_the_nanosecond():
    diagnoser = Momentum(RobotArm2DOF(), MomentumSettings(compile=False, warmup=0.3))
    losses = iter([np.zeros(2)] * 40 + [np.array([0.0, 50.0])])
    diagnoser.unexplained = lambda *args: -next(losses)
    diagnoser.reset(np.zeros(4))
    diagnoser.update(0.0, np.zeros(2), np.zeros(4), None)
    for k in range(41):
        diagnoser.update((k + 1) * 0.015 + 4e-10, np.zeros(2), np.zeros(4), np.ones(2))
    assert diagnoser.events()[0]["time"] == 0.615  # 41 samples of 15 ms, plus 0.4 ns


def test_the_residual_follows_the_lost_torque_with_the_observer_gain():
    """r <- r + K dt (w - r): a first-order filter of w; K dt = 1 gives w itself."""
    rng = np.random.default_rng(10)
    w = rng.standard_normal((30, 2))
    for gain, factor in ((20.0, 0.3), (1 / 0.015, 1.0)):
        diagnoser = Momentum(RobotArm2DOF(), MomentumSettings(compile=False, observer_gain=gain))
        step, r = stepper(diagnoser), np.zeros(2)
        for sample in w:
            r = r + factor * (sample - r)
            np.testing.assert_allclose(step(sample)["residual"], r, rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(diagnoser._diagnosis().residual, diagnoser.residual)


@pytest.mark.parametrize("test", ["glr", "cusum"])
def test_no_alarm_before_the_warmup_ends_even_with_the_noise_known_sooner(test):
    settings = MomentumSettings(compile=False, test=test, warmup=0.3, noise_window=0.15)
    diagnoser = Momentum(RobotArm2DOF(), settings)  # the noise is known after 10 samples
    step = stepper(diagnoser)
    rng = np.random.default_rng(11)
    for _ in range(12):
        step(0.1 * rng.standard_normal(2))
    while not diagnoser.events():
        step([50.0, 0.1 * rng.standard_normal()])
    assert diagnoser.events()[0]["time"] == 0.3  # the 20th sample


def test_the_first_sample_after_a_reset_starts_from_the_reset_state():
    plant = RobotArm2DOF()
    states, inputs = transient(plant, n=5)
    diagnoser = Momentum(plant, SETTINGS)
    diagnoser.reset(states[0])  # no update without an input first
    for k in range(1, len(states)):
        diagnoser.update(k * plant.dt, states[k, :2], states[k], inputs[k - 1])
        assert np.max(np.abs(diagnoser.loss)) < 1e-6
    fresh = Momentum(plant, SETTINGS)  # a new observer starts at rest, as the plant here
    fresh.update(plant.dt, states[1, :2], states[1], inputs[0])
    assert np.max(np.abs(fresh.loss)) < 1e-6


def test_the_first_sample_updates_the_least_squares_of_every_joint_by_one_step():
    diagnoser = Momentum(RobotArm2DOF(), MomentumSettings(compile=False))
    stepper(diagnoser)([0.3, -0.2])
    diagnosis = diagnoser._diagnosis()
    gain = 100 / (0.99 + 100)  # from g 1, covariance 100, with u = 1 and target g u = 1 - w
    np.testing.assert_allclose(
        diagnoser.diagnostics()["gain_rls"], 1 - gain * np.array([0.3, -0.2])
    )
    np.testing.assert_allclose(diagnosis.effectiveness_var, (100 - gain * 100) / 0.99)


def test_without_settings_the_observer_takes_the_defaults_and_needs_a_rigid_body_model():
    plant = RobotArm2DOF()
    diagnoser = Momentum(plant)  # FTNMPC_COMPILE=0 in the tests: nothing compiles
    assert diagnoser.settings == MomentumSettings() and diagnoser.windows[-1] == 128
    x = plant.reset(np.array([0.3, -0.4, 0.5, -0.2]))
    u = np.array([4.0, -3.0])
    np.testing.assert_allclose(diagnoser.unexplained(x, u, plant.step(u)), 0.0, atol=1e-8)
    assert np.all(diagnoser.momentum(x) != 0.0)
    assert diagnoser.output_index == (0, 1) and diagnoser.n_y == 2

    class NoModel:
        n_x, n_u = 4, 2

        def rigid_body_terms(self):
            return None

        def __repr__(self):
            return "NoModel()"

    with pytest.raises(ConfigError) as err:
        Momentum(NoModel(), SETTINGS)
    assert err.value.path == ""
    assert str(err.value) == (
        "the momentum observer needs an arm with M(q) and n(q, dq); NoModel() has none"
    )


def test_fewer_model_sub_steps_make_a_smaller_sample_with_a_small_model_error():
    plant = RobotArm2DOF()  # 20 RK4 sub-steps per sample
    states, inputs = transient(plant)
    exact = Momentum(plant, SETTINGS)
    coarse = Momentum(plant, MomentumSettings(compile=False, warmup=0.3, n_substeps=2))
    assert coarse.sample_function.n_instructions() < exact.sample_function.n_instructions() / 5
    losses = run(coarse, states, inputs, plant.dt)
    assert 1e-6 < np.max(np.abs(losses)) < 0.05  # N m: the model's error, not a fault's size
    with pytest.raises(ConfigError, match="^n_substeps"):
        MomentumSettings(n_substeps=0)


def fit_now(diagnoser, i, samples):
    """The whole fit to the readings of joint i over ``samples`` samples, now; taken?"""
    diagnoser._fit = diagnoser._fit_to_readings(i, samples)
    return diagnoser._advance_fit(None)


def lagging_estimate_of_a_loss(kept=0.5, onset=0.6, n=140, seed=2, faults=None):
    """The 2-DOF arm tracking a sine by PD, its joint 0 keeping ``kept`` from ``onset``
    s (or ``faults``): readings (angles with 0.05 deg noise), an estimate whose
    velocities follow the true ones through a first-order lag of 3 samples, and the
    torques."""
    faults = faults or [ActuatorFault(actuator=0, gain=kept, start_time=onset)]
    plant = RobotArm2DOF(faults=faults)
    rng = np.random.default_rng(seed)
    posture = np.array([0.8, 0.4])  # rad: the sine's centre, where gravity loads both joints
    x = plant.reset(np.concatenate([posture, np.zeros(2)]))
    readings, estimates, inputs = [], [], []
    estimate = x.copy()
    for k in range(n + 1):
        readings.append(x[:2] + np.deg2rad(0.05) * rng.standard_normal(2))
        estimate = np.concatenate([x[:2], estimate[2:] + (x[2:] - estimate[2:]) / 3])
        estimates.append(estimate)
        target = posture + np.array([0.3, -0.2]) * np.sin(np.pi * k * plant.dt)  # 0.5 Hz
        u = plant.holding_torque(*target) + [100, 20] * (target - x[:2]) - [10, 2] * x[2:]
        inputs.append(u)
        x = plant.step(u)
    return plant, np.array(readings), np.array(estimates), np.array(inputs)


def identify(identification, readings, estimates, inputs, dt, joint=0):
    """The planned gain of ``joint`` per sample, and the diagnoser."""
    settings = MomentumSettings(compile=False, warmup=0.3, identification=identification)
    diagnoser = Momentum(RobotArm2DOF(), settings)
    diagnoser.reset(estimates[0])
    gains = []
    for k in range(len(readings)):
        u = None if k == 0 else inputs[k - 1]
        diagnoser.update(k * dt, readings[k], estimates[k], u)
        gains.append(diagnoser.planned()[0][joint])
    return np.array(gains), diagnoser


def test_the_fit_to_the_readings_identifies_a_loss_that_a_lagging_estimate_biases():
    """The momentum of a lagging velocity estimate misses part of the loss; the
    output-error fit to the readings, from a fitted initial state, does not."""
    plant, readings, estimates, inputs = lagging_estimate_of_a_loss()
    lagging, by_momentum = identify("momentum", readings, estimates, inputs, plant.dt)
    fitted, by_readings = identify("readings", readings, estimates, inputs, plant.dt)
    first = by_readings.events()[0]
    assert first["actuator"] == 0 and 0.6 < first["time"] < 0.7
    alarm = round(first["time"] / plant.dt)
    refit = alarm + by_readings._refresh_samples
    assert np.all(np.abs(fitted[refit:] - 0.5) < 0.003)  # and the least squares go on
    assert np.max(np.abs(lagging[refit:] - 0.5)) > 0.01  # the estimate's lag biases this one
    assert by_readings.diagnostics()["gain_rls"][0] == fitted[-1]


def test_a_fit_to_the_readings_over_too_few_samples_is_not_taken():
    plant, readings, estimates, inputs = lagging_estimate_of_a_loss(n=10)
    _, diagnoser = identify("readings", readings, estimates, inputs, plant.dt)
    before = diagnoser._theta.copy()
    assert not fit_now(diagnoser, 0, 1)  # 2 readings for 5 parameters
    assert np.array_equal(diagnoser._theta, before)
    assert fit_now(diagnoser, 0, 10)


def test_a_second_fault_in_the_first_ones_window_is_fitted_together_with_it():
    """Joint 1 fails 0.1 s after joint 0, within joint 0's first fit's window, before
    its own alarm: that fit is far off; the fit at joint 1's alarm fits both joints
    together and puts both right, whatever joint 0's estimate was."""
    faults = [
        ActuatorFault(actuator=0, gain=0.5, start_time=0.6),
        ActuatorFault(actuator=1, gain=0.3, start_time=0.7),
    ]
    plant, readings, estimates, inputs = lagging_estimate_of_a_loss(n=200, faults=faults)
    first, diagnoser = identify("readings", readings, estimates, inputs, plant.dt, joint=0)
    second, _ = identify("readings", readings, estimates, inputs, plant.dt, joint=1)
    events = diagnoser.events()
    assert [e["actuator"] for e in events] == [0, 1]
    refits = [round(e["time"] / plant.dt) + diagnoser._refresh_samples for e in events]
    assert abs(first[refits[0]] - 0.5) > 0.1  # joint 1's loss is in its window
    assert np.all(np.abs(first[refits[1] :] - 0.5) < 0.01)
    assert np.all(np.abs(second[refits[1] :] - 0.3) < 0.01)
    # the same fit from a joint 0 estimate far off
    diagnoser = Momentum(RobotArm2DOF(), MomentumSettings(compile=False, warmup=0.3))
    diagnoser.reset(estimates[0])
    for k in range(refits[1]):
        diagnoser.update(k * plant.dt, readings[k], estimates[k], None if k == 0 else inputs[k - 1])
    diagnoser._theta[0, 0] = 0.9
    assert fit_now(diagnoser, 1, refits[1] - diagnoser._onset[1])
    np.testing.assert_allclose(diagnoser._theta[:, 0], [0.5, 0.3], atol=0.01)


def test_the_fit_to_the_readings_with_bias_reports_whether_the_torque_varied_enough():
    """identifiable() compares the spread of the torque over the fit's window with
    ``min_excitation``: the window is the one of the fit, since the alarm's onset."""
    plant, readings, estimates, inputs = lagging_estimate_of_a_loss()
    spreads = []
    for excitation in (0.0, 1e3):
        settings = MomentumSettings(compile=False, warmup=0.3, bias=True, min_excitation=excitation)
        diagnoser = Momentum(RobotArm2DOF(), settings)
        diagnoser.reset(estimates[0])
        refit = len(readings)
        for k in range(len(readings)):
            u = None if k == 0 else inputs[k - 1]
            diagnoser.update(k * plant.dt, readings[k], estimates[k], u)
            if diagnoser.alarmed[0] and refit == len(readings):
                refit = k + diagnoser._refresh_samples  # the update that fits joint 0
            if k == refit:
                break
        window = min(refit - diagnoser._onset[0], diagnoser._fit_samples)
        spreads.append(np.std(inputs[refit - window : refit, 0]))
        assert diagnoser._torque_std[0] == pytest.approx(spreads[-1])
        assert diagnoser.identifiable()[0] == (excitation == 0.0)
    assert spreads[0] > 0.1


def test_a_gauss_newton_step_that_raises_the_error_is_halved():
    """With the gain's sensitivity taken 2.5 times too small, every full step overshoots
    the gain by 2.5 times its error: taken, they diverge; halved, they converge."""
    plant, readings, estimates, inputs = lagging_estimate_of_a_loss()
    diagnoser = Momentum(RobotArm2DOF(), MomentumSettings(compile=False, warmup=0.3))
    diagnoser.reset(estimates[0])
    for k in range(70):
        diagnoser.update(k * plant.dt, readings[k], estimates[k], None if k == 0 else inputs[k - 1])
    assert diagnoser.alarmed[0] and not diagnoser.alarmed[1]
    exact = diagnoser.sensitivity_function

    def too_flat(x, tau):
        x_next, jac = exact(x, tau)
        jac = np.array(jac)
        jac[:, 4:] *= 0.4  # d x_next / d tau, and so d x_next / d g
        return x_next, jac

    diagnoser.sensitivity_function = too_flat
    diagnoser._theta[0, 0] = 0.8
    assert fit_now(diagnoser, 0, 70 - diagnoser._onset[0])
    assert diagnoser._theta[0, 0] == pytest.approx(0.5, abs=0.01)


def test_a_fit_spread_over_samples_ends_with_the_fit_made_at_once():
    """Ten model steps per sample: the fit takes the samples of its steps and gives the
    gain that the whole fit in one sample gives, from the same window."""
    plant, readings, estimates, inputs = lagging_estimate_of_a_loss()
    runs = {}
    for steps in (None, 10):
        settings = MomentumSettings(compile=False, warmup=0.3, fit_steps_per_sample=steps)
        diagnoser = Momentum(RobotArm2DOF(), settings)
        diagnoser.reset(estimates[0])
        gains, busy = [], []
        for k in range(len(readings)):
            u = None if k == 0 else inputs[k - 1]
            diagnoser.update(k * plant.dt, readings[k], estimates[k], u)
            gains.append(diagnoser.planned()[0][0])
            busy.append(diagnoser._fit is not None)
        runs[steps] = np.array(gains), np.array(busy), diagnoser
    at_once, never_busy, diagnoser = runs[None]
    spread, busy, _ = runs[10]
    refit = round(diagnoser.events()[0]["time"] / plant.dt) + diagnoser._refresh_samples
    assert not never_busy.any()
    assert busy[refit] and not busy[:refit].any()
    done = refit + int(np.argmin(busy[refit:]))  # the sample its last replay ran in
    window = min(refit - diagnoser._onset[0], diagnoser._fit_samples)
    assert (done - refit) * 10 >= 2 * window  # two replays of the window at least
    assert spread[done] == at_once[refit]  # the same fit, from the same window
    assert np.array_equal(spread[:refit], at_once[:refit])
    assert abs(spread[done - 1] - 0.5) > abs(spread[done] - 0.5)


def test_a_fit_under_way_goes_on_through_another_alarm_and_ends_at_a_withdrawal():
    plant, readings, estimates, inputs = lagging_estimate_of_a_loss()
    settings = MomentumSettings(compile=False, warmup=0.3, fit_steps_per_sample=2)
    diagnoser = Momentum(RobotArm2DOF(), settings)
    diagnoser.reset(estimates[0])
    k = 0
    while diagnoser._fit is None:
        diagnoser.update(k * plant.dt, readings[k], estimates[k], None if k == 0 else inputs[k - 1])
        k += 1
    diagnoser._raise(1, k * plant.dt, 3)
    assert diagnoser._fit is not None
    diagnoser.withdraw(0)
    assert diagnoser._fit is None
    assert diagnoser.planned()[0][0] == 1.0
