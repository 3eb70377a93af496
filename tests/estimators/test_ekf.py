"""The EKF: velocity tracking on a noisy run, covariance consistency (NEES), gain estimation."""

import numpy as np
import pytest
from scipy import stats

from toolbox.config_loader import ConfigError
from toolbox.estimators.ekf import EKF, EKFSettings
from toolbox.measurement import Measurement, MeasurementSettings
from toolbox.models.faults import ActuatorFault
from toolbox.models.robot_arm import RobotArm2DOF
from toolbox.predictors.analytic import AnalyticPredictor

ANGLE_STD = np.deg2rad(0.05)  # the angle noise
X0 = np.array([0.2, -0.1, 0.0, 0.0])


def excitation(k: int, x_hat: np.ndarray, dt: float) -> np.ndarray:
    """PD torques (N m) on the estimate towards slow sinusoids: the arm keeps moving."""
    t = k * dt
    target = np.array([0.8 * np.sin(1.3 * t), 0.6 * np.sin(2.1 * t + 0.5)])
    return np.clip(60 * (target - x_hat[:2]) - 4 * x_hat[2:], -120, 120)


def run(plant, ekf, measurement, n, process_std=None, seed=0, x0=X0):
    """Closed loop on the estimate (prior mean X0, true start x0); truth, estimates, P (n, ...)."""
    rng = np.random.default_rng(seed)
    x = plant.reset(x0)
    measurement.reset(seed)
    ekf.reset(X0)
    truth, est, cov, u = [], [], [], None
    for k in range(n):
        x_hat = ekf.update(measurement.measure(x, k * plant.dt), u, np.ones(2))
        truth.append(x)
        est.append(x_hat)
        cov.append(ekf.P.copy())
        u = excitation(k, x_hat, plant.dt)
        x = plant.step(u)
        if process_std is not None:  # the filter's own model: the plant does get its noise
            x = plant.x = x + process_std * rng.standard_normal(4)
    return np.array(truth), np.array(est), np.array(cov)


@pytest.fixture(scope="module")
def arm():
    return RobotArm2DOF()


@pytest.fixture(scope="module")
def predictor(arm):
    return AnalyticPredictor(arm)


def angles(seed=0):
    return MeasurementSettings(outputs="angles", noise_std=(ANGLE_STD, ANGLE_STD), seed=seed)


def make_ekf(predictor, measurement, **settings):
    return EKF(
        predictor,
        measurement.index,
        measurement.angle_index,
        measurement.variance,
        EKFSettings(compile=False, **settings),
    )


def test_velocity_estimates_track_the_true_ones(arm, predictor):
    m = Measurement(arm, angles())
    ekf = make_ekf(predictor, m)
    truth, est, _ = run(arm, ekf, m, 600)
    speed = np.sqrt(np.mean(truth[100:, 2:] ** 2))
    error = np.sqrt(np.mean((est[100:, 2:] - truth[100:, 2:]) ** 2))
    # finite differences of the noisy angles would err by sqrt(2) * std / dt = 0.08 rad/s
    assert speed > 0.3, "the run does not move the arm"
    assert error < 0.01, f"velocity RMS error {error:.4f} rad/s for speeds of {speed:.2f} rad/s"
    angle_error = np.sqrt(np.mean((est[100:, :2] - truth[100:, :2]) ** 2))
    assert angle_error < ANGLE_STD  # filtered angles beat the raw readings


def test_nees_is_consistent_with_the_covariance(arm, predictor):
    """Truth with the filter's process noise: mean NEES per time in a chi-square band."""
    settings = {"angle_noise_std": 1e-5, "velocity_noise_std": 5e-3}
    process_std = np.array([1e-5, 1e-5, 5e-3, 5e-3])
    runs, n = 30, 120
    nees = np.zeros((runs, n))
    for r in range(runs):
        m = Measurement(arm, angles(seed=r))
        ekf = make_ekf(predictor, m, initial_std=(1e-3, 1e-3, 1e-2, 1e-2), **settings)
        x0 = X0 + np.array([1e-3, 1e-3, 1e-2, 1e-2]) * np.random.default_rng(100 + r).normal(size=4)
        truth, est, cov = run(arm, ekf, m, n, process_std=process_std, seed=r, x0=x0)
        errors = truth - est
        nees[r] = np.einsum("ki,kij,kj->k", errors, np.linalg.inv(cov), errors)
    mean_per_time = nees[:, 1:].mean(axis=0)
    lo, hi = stats.chi2.ppf([0.005, 0.995], 4 * runs) / runs
    inside = np.mean((mean_per_time > lo) & (mean_per_time < hi))
    assert inside > 0.9, f"{inside:.0%} of the times in [{lo:.2f}, {hi:.2f}]"
    assert 3.6 < mean_per_time.mean() < 4.4, mean_per_time.mean()


def test_augmented_gain_converges_to_the_fault(arm, predictor):
    faulty = RobotArm2DOF(faults=[ActuatorFault(actuator=0, gain=0.5, start_time=1.0)])
    m = Measurement(faulty, angles())
    ekf = make_ekf(predictor, m, gains=(0,))
    gains = []
    x, u = faulty.reset(X0), None
    ekf.reset(X0)
    for k in range(400):
        x_hat = ekf.update(m.measure(x, k * faulty.dt), u, np.ones(2))
        gains.append(ekf.diagnostics()["gain_ekf"][0])
        u = excitation(k, x_hat, faulty.dt)
        x = faulty.step(u)
    gains = np.array(gains)
    assert np.all(np.abs(gains[40:66] - 1) < 0.05)  # healthy before 1 s
    assert np.all(np.abs(gains[200:] - 0.5) < 0.05), gains[200:].round(3)
    assert ekf.plan_params(np.ones(2))[0] == pytest.approx(gains[-1])
    assert np.isnan(ekf.diagnostics()["gain_ekf"][1])


def test_noiseless_full_state_reading_is_followed_exactly(arm, predictor):
    m = Measurement(arm)  # exact full state: the filter has nothing to smooth
    ekf = make_ekf(predictor, m)
    truth, est, _ = run(arm, ekf, m, 50)
    np.testing.assert_allclose(est, truth, atol=1e-6)


@pytest.mark.parametrize(
    "settings, key",
    [
        ({"process_noise_std": (1e-5, 1e-5, 1e-3)}, "process_noise_std"),
        ({"initial_std": (1.0,)}, "initial_std"),
        ({"measurement_noise_std": (1e-3, 1e-3, 1e-3)}, "measurement_noise_std"),
        ({"gains": (2,)}, "gains"),
    ],
)
def test_sizes_and_indices_are_checked(arm, predictor, settings, key):
    m = Measurement(arm, angles())
    with pytest.raises(ConfigError) as err:
        make_ekf(predictor, m, **settings)
    assert err.value.path == key


def test_disturbance_states_converge_to_an_unmodelled_torque_bias(arm, predictor):
    from toolbox.controllers.offset_free import InputDisturbanceModel
    from toolbox.models.faults import BiasFault

    bias = np.array([12.0, -4.0])  # N m from 1 s, unknown to the filter's model
    plant = RobotArm2DOF(faults=[BiasFault(a, float(b), 1.0) for a, b in enumerate(bias)])
    m = Measurement(plant, angles())
    ekf = make_ekf(InputDisturbanceModel(predictor), m, disturbance_noise_std=0.05)
    assert ekf.n_x == 6 and ekf.disturbance_index == (4, 5)
    x = plant.reset(X0)
    m.reset(0)
    ekf.reset(X0)  # a plant state: d starts at 0
    u, d_hat, x_err = None, [], []
    for k in range(400):
        z = ekf.update(m.measure(x, k * plant.dt), u, np.ones(2))
        d_hat.append(z[4:])
        x_err.append(z[:4] - x)
        u = excitation(k, z[:4], plant.dt)
        x = plant.step(u)
    d_hat = np.array(d_hat)
    assert np.all(np.abs(d_hat[40:60]) < 1.0)  # before the bias: no disturbance
    late = d_hat[-100:]  # the last 1.5 s
    assert np.all(np.abs(late.mean(axis=0) - bias) < 0.3), f"mean {late.mean(axis=0)} N m"
    assert np.all(late.std(axis=0) < 0.5)
    assert np.sqrt(np.mean(np.array(x_err)[-100:, 2:] ** 2)) < 0.02  # velocities still good
    diag = ekf.diagnostics()
    assert diag["estimate"].shape == (4,) and diag["disturbance"].shape == (2,)
    assert np.all(diag["disturbance_std"] > 0)


def test_the_default_noise_levels_and_priors_are_the_documented_ones(arm, predictor):
    """Process noise 1e-5 rad on the angles, 2e-3 rad/s on the velocities; prior 1e-3 rad
    and 1e-2 rad/s; a gain: random walk 2e-3, prior 0.1 around 1; the readings' variance
    from the measurement model."""
    m = Measurement(arm, angles())
    ekf = make_ekf(predictor, m, gains=(1,))
    np.testing.assert_array_equal(np.diag(ekf.Q), np.square([1e-5, 1e-5, 2e-3, 2e-3, 2e-3]))
    np.testing.assert_array_equal(np.diag(ekf.P0), np.square([1e-3, 1e-3, 1e-2, 1e-2, 0.1]))
    np.testing.assert_array_equal(ekf.R, np.diag([ANGLE_STD**2, ANGLE_STD**2]))
    np.testing.assert_array_equal(ekf.H, [[1, 0, 0, 0, 0], [0, 1, 0, 0, 0]])
    ekf.reset(X0)
    np.testing.assert_array_equal(ekf.z, [*X0, 1.0])
    np.testing.assert_array_equal(ekf.P, ekf.P0)


def test_given_noise_levels_replace_the_defaults(arm, predictor):
    m = Measurement(arm)  # noiseless full state
    ekf = make_ekf(
        predictor, m, process_noise_std=(1, 2, 3, 4), initial_std=(5, 6, 7, 8),
        gains=(0,), gain_noise_std=0.3, initial_gain_std=0.4,
    )  # fmt: skip
    np.testing.assert_array_equal(np.diag(ekf.Q), np.square([1, 2, 3, 4, 0.3]))
    np.testing.assert_array_equal(np.diag(ekf.P0), np.square([5, 6, 7, 8, 0.4]))
    np.testing.assert_array_equal(np.diag(ekf.R), [1e-14] * 4)  # a noiseless sensor's floor
    given = make_ekf(predictor, m, measurement_noise_std=(0.1, 0.2, 0.3, 0.4))
    np.testing.assert_allclose(np.diag(given.R), [0.01, 0.04, 0.09, 0.16])


def test_the_disturbance_states_get_their_own_noise_and_prior(arm, predictor):
    from toolbox.controllers.offset_free import InputDisturbanceModel

    m = Measurement(arm, angles())
    ekf = make_ekf(InputDisturbanceModel(predictor), m, initial_std=(1, 2, 3, 4))
    np.testing.assert_array_equal(np.diag(ekf.Q)[4:], [0.05**2] * 2)
    np.testing.assert_array_equal(np.diag(ekf.P0), [1, 4, 9, 16, 1, 1])
    other = make_ekf(
        InputDisturbanceModel(predictor), m, disturbance_noise_std=0.5, initial_disturbance_std=3
    )
    np.testing.assert_array_equal(np.diag(other.Q)[4:], [0.25, 0.25])
    np.testing.assert_array_equal(np.diag(other.P0)[4:], [9, 9])
    with pytest.raises(ConfigError, match=r"expected 4 values \(th1, th2, dth1, dth2\), got 6"):
        make_ekf(InputDisturbanceModel(predictor), m, initial_std=(1,) * 6)


def test_the_first_update_only_corrects_the_prior(arm, predictor):
    """Without an input yet there is no prediction: one Kalman correction of the prior."""
    m = Measurement(arm, angles())
    ekf = make_ekf(predictor, m, gains=(0,))
    ekf.reset(X0)
    y = X0[:2] + [2e-3, -1e-3]
    x_hat = ekf.update(y, None, np.ones(2))
    P, H, R = ekf.P0, ekf.H, ekf.R
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
    z = np.array([*X0, 1.0]) + K @ (y - X0[:2])
    A = np.eye(5) - K @ H
    np.testing.assert_allclose(x_hat, z[:4], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(ekf.P, A @ P @ A.T + K @ R @ K.T, rtol=1e-10, atol=1e-20)
    np.testing.assert_allclose(ekf.gain_estimates(), [1.0])  # no coupling yet


@pytest.mark.parametrize(
    "settings, message",
    [
        ({"velocity_noise_std": -1.0}, "velocity_noise_std: must be >= 0, got -1.0"),
        ({"initial_std": (1.0, -1.0)}, r"initial_std: must be >= 0, got \(1.0, -1.0\)"),
        ({"gains": (0, 0)}, r"gains: must be distinct actuator indices >= 0, got \[0, 0\]"),
        ({"gains": (-1,)}, r"gains: must be distinct actuator indices >= 0, got \[-1\]"),
    ],
)
def test_bad_settings_name_the_key_and_the_value(settings, message):
    with pytest.raises(ConfigError, match=f"^{message}$"):
        EKFSettings(**settings)


def test_shapes_of_the_prior_and_the_readings_are_checked(arm, predictor):
    m = Measurement(arm, angles())
    ekf = make_ekf(predictor, m)
    with pytest.raises(ValueError, match=r"x0 must have shape \(4,\), got \(2,\)"):
        ekf.reset(X0[:2])
    with pytest.raises(ValueError, match=r"readings must have shape \(2,\), got \(4,\)"):
        ekf.update(X0, None, np.ones(2))
    with pytest.raises(ConfigError, match=r"^gains: the model has 2 actuators, got \[0, 2\]$"):
        make_ekf(predictor, m, gains=(0, 2))


def test_without_gains_the_controller_plans_with_its_own_parameters(arm, predictor):
    m = Measurement(arm, angles())
    plain = make_ekf(predictor, m)
    assert plain.plan_params(np.ones(2)) is None
    assert set(plain.diagnostics()) == {"estimate", "estimate_cov"}
    assert plain.diagnostics()["estimate_cov"].shape == (4, 4)
    watching = make_ekf(predictor, m, gains=(1,), plan_with_gains=False)
    assert watching.plan_params(np.ones(2)) is None
    planning = make_ekf(predictor, m, gains=(1,))
    planning.z[-1] = 0.6
    np.testing.assert_array_equal(planning.plan_params([0.9, 0.8]), [0.9, 0.6])
    np.testing.assert_array_equal(planning.plan_params([1, 1]), [1.0, 0.6])  # integer params
    assert repr(planning) == f"EKF({predictor!r}, measured=[0, 1], gains=[1])"


def test_each_estimated_gain_drives_its_own_actuator_in_the_prediction(arm, predictor):
    """Two estimated gains: the prediction is the model's with params [g0, g1]. The
    readings equal the predicted angles, so the correction leaves the prediction as is."""
    m = Measurement(arm, angles())
    ekf = make_ekf(predictor, m, gains=(0, 1))
    x0, u = np.array([0.2, -0.1, 0.3, 0.0]), np.array([5.0, -3.0])
    x_next = np.array(predictor.function(x0, u, np.array([0.7, 0.4]))).ravel()
    ekf.reset(x0)
    ekf.z[4:] = [0.7, 0.4]
    np.testing.assert_allclose(ekf.update(x_next[:2], u, np.ones(2)), x_next, rtol=1e-12)
    np.testing.assert_allclose(ekf.gain_estimates(), [0.7, 0.4], rtol=1e-12)


def test_zero_noise_levels_are_allowed_and_settings_default(arm, predictor):
    zero = EKFSettings(
        process_noise_std=(0.0,) * 4, angle_noise_std=0.0, velocity_noise_std=0.0,
        gain_noise_std=0.0, initial_gain_std=0.0, disturbance_noise_std=0.0,
        initial_disturbance_std=0.0, compile=False,
    )  # fmt: skip
    m = Measurement(arm, angles())
    assert EKF(predictor, m.index, m.angle_index, m.variance, zero).Q.sum() == 0.0
    default = EKF(predictor, m.index, m.angle_index, m.variance)  # tests do not compile
    assert default.settings == EKFSettings()


def test_the_step_function_is_the_filters_step(arm, predictor):
    """``step_function`` (z, P, u, p, y, predict) -> (z, P, ...) is what update evaluates."""
    m = Measurement(arm, angles())
    ekf = make_ekf(predictor, m)
    ekf.reset(X0)
    y = X0[:2] + [1e-3, 0.0]
    z, P, *_ = ekf.step_function(X0, ekf.P0, np.zeros(2), np.ones(2), y, 0)
    ekf.update(y, None, np.ones(2))
    np.testing.assert_allclose(np.array(z).ravel(), ekf.z, rtol=1e-14)
    np.testing.assert_allclose(np.array(P), ekf.P, rtol=1e-14)


def test_last_step_holds_the_innovation_its_covariance_gain_and_jacobians(arm, predictor):
    """After a predicting update: innovation = y - H z-, z = z- + K nu, S = H P- H' + R,
    K = P- H' S^-1, and F, F_u are the prediction's Jacobians (finite differences)."""
    m = Measurement(arm, angles())
    ekf = make_ekf(predictor, m)
    ekf.reset(X0)
    P0, u, params = ekf.P.copy(), np.array([3.0, -1.0]), predictor.default_params()
    y = X0[:2] + [1e-3, -2e-3]
    ekf.update(y, u, params)
    step = ekf.last_step
    z_pred = predictor.step(X0, u, params)
    np.testing.assert_allclose(step["innovation"], y - z_pred[:2], atol=1e-12)
    np.testing.assert_allclose(ekf.z, z_pred + step["K"] @ step["innovation"], atol=1e-12)
    P_pred = step["F"] @ P0 @ step["F"].T + ekf.Q
    np.testing.assert_allclose(step["S"], ekf.H @ P_pred @ ekf.H.T + ekf.R, rtol=1e-9)
    np.testing.assert_allclose(step["K"], P_pred @ ekf.H.T @ np.linalg.inv(step["S"]), rtol=1e-7)
    h = 1e-6
    du = (predictor.step(X0, u + [h, 0.0], params) - z_pred) / h
    dx = (predictor.step(X0 + [0.0, 0.0, h, 0.0], u, params) - z_pred) / h
    np.testing.assert_allclose(step["F_u"][:, 0], du, rtol=1e-4, atol=1e-9)
    np.testing.assert_allclose(step["F"][:, 2], dx, rtol=1e-4, atol=1e-9)
    assert step["predicted"]


def test_an_outside_gain_estimate_is_fused_as_a_measurement_of_the_gain_state(arm, predictor):
    m = Measurement(arm, angles())
    ekf = make_ekf(predictor, m, gains=(1,))
    ekf.reset(X0)
    ekf.P[3, 4] = ekf.P[4, 3] = 0.5 * np.sqrt(ekf.P[3, 3] * ekf.P[4, 4])  # dq2 with g2
    prior_z, prior_p = ekf.z.copy(), ekf.P.copy()
    ekf.observe_gains([0, 1], [0.3, 0.6], [1e-4, 0.01])  # actuator 0 has no state: skipped
    k = prior_p[:, 4] / (prior_p[4, 4] + 0.01)  # the scalar Kalman gain
    np.testing.assert_allclose(ekf.z, prior_z + k * (0.6 - 1.0), rtol=1e-12)
    np.testing.assert_allclose(ekf.P, prior_p - np.outer(k, prior_p[4]), rtol=1e-12, atol=1e-15)
    assert 0.6 < ekf.gain_estimates()[0] < 1.0  # between the prior 1 and the reading
    assert ekf.z[3] != prior_z[3]  # the correlated velocity moved too
    assert ekf.P[4, 4] < prior_p[4, 4]


def test_last_step_is_none_until_an_update_and_then_holds_the_filters_matrices(arm, predictor):
    """What a residual test on the filter reads (EKF.last_step): nothing before the first
    update after a reset, then the innovation, S, K, F and F_u of the last one."""
    m = Measurement(arm, angles())
    ekf = make_ekf(predictor, m)
    x0 = np.array([0.3, -0.2, 0.0, 0.0])
    ekf.reset(x0)
    assert ekf.last_step is None
    ekf.update(m.measure(x0, 0.0), u=np.array([1.0, 0.5]), params=np.ones(2))
    step = ekf.last_step
    assert step["predicted"] is True and set(step) == {
        "innovation", "predicted", "S", "K", "F", "F_u"
    }  # fmt: skip
    n_z = ekf.n_z
    assert step["F"].shape == (n_z, n_z) and step["K"].shape == (n_z, 2)
    ekf.reset(x0)
    assert ekf.last_step is None
