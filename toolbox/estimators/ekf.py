"""Extended Kalman filter on a predictor's CasADi model, optionally identifying actuator gains.

The filter's state is ``z = [x (n_x), g (n_g)]``: the plant's state and, for
each actuator listed in ``gains``, its effectiveness as a random walk (an
identification alternative to the adaptive wrapper's gain search). One sample:

    predict:  z- = [f(x, u, p'), g],  P- = F P F' + Q,  F = df/dz
    correct:  K = P- H' (H P- H' + R)^-1,  z = z- + K (y - H z-),
              P = (I - K H) P- (I - K H)' + K R K'   (Joseph form)

``f`` is the predictor's ``function(x, u, p)`` (analytic or FCC alike), ``F``
its exact CasADi Jacobian, ``p'`` the controller's model parameters with the
entries of ``gains`` replaced by g, and ``H`` selects the measured outputs.
Predict and correct form one CasADi function, compiled through
:func:`toolbox.controllers.codegen.compile_function` when ``compile`` is set.
After each update the filter keeps what a residual test on it needs (:attr:`EKF.last_step`):
the innovation ``y - H z-`` and its covariance ``S = H P- H' + R``, the gain K,
and the Jacobians ``F = df/dz`` and ``df/du`` of the prediction it made.

A predictor with disturbance states, ``disturbance_index`` (the NMPC's offset-free model,
:class:`toolbox.controllers.offset_free.InputDisturbanceModel`, state
``[x, d]``) has its disturbance states estimated with the rest as random walks
(``disturbance_noise_std``, prior mean 0, ``initial_disturbance_std``);
``process_noise_std`` and ``initial_std`` then size over the other states only.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from toolbox.config_loader import ConfigError, require
from toolbox.controllers.codegen import FAST_FLAGS, compile_function
from toolbox.estimators.base import Estimator


@dataclass(frozen=True)
class EKFSettings:
    """``controller.estimator: {type: ekf, ...}``.

    Attributes
    ----------
    process_noise_std : tuple of float or None
        Standard deviation of the model error per state and sample (rad, rad/s);
        None: ``angle_noise_std`` on the angles, ``velocity_noise_std`` elsewhere.
    angle_noise_std, velocity_noise_std : float
        The defaults of ``process_noise_std`` (rad, rad/s per sample).
    measurement_noise_std : tuple of float or None
        Standard deviation per measured output; None: from the measurement model
        (its noise and the quantization's q / sqrt(12)).
    initial_std : tuple of float or None
        Prior standard deviation per state; None: 1e-3 rad on the angles,
        1e-2 rad/s elsewhere.
    gains : tuple of int
        Actuators whose effectiveness the filter estimates (augmented states).
    gain_noise_std : float
        Random-walk standard deviation of each estimated gain per sample.
    initial_gain_std : float
        Prior standard deviation of each estimated gain (prior mean 1).
    plan_with_gains : bool
        The controller plans with the estimated gains (only with ``gains``).
    disturbance_noise_std : float
        Random-walk standard deviation of each disturbance state per sample
        (N m; only for a model with disturbance states).
    initial_disturbance_std : float
        Prior standard deviation of each disturbance state (N m; prior mean 0).
    compile : bool
        Compile the filter step to C (see :mod:`toolbox.controllers.codegen`).
    """

    process_noise_std: tuple[float, ...] | None = None
    angle_noise_std: float = 1e-5
    velocity_noise_std: float = 2e-3
    measurement_noise_std: tuple[float, ...] | None = None
    initial_std: tuple[float, ...] | None = None
    gains: tuple[int, ...] = ()
    gain_noise_std: float = 2e-3
    initial_gain_std: float = 0.1
    plan_with_gains: bool = True
    disturbance_noise_std: float = 0.05
    initial_disturbance_std: float = 1.0
    compile: bool = True

    def build(self, ctx) -> EKF:
        """Estimator ``ekf`` on ``ctx.predictor`` reading ``ctx.sensors``."""
        s = ctx.sensors
        return EKF(ctx.predictor, s.index, s.angle_index, s.variance, self)

    def __post_init__(self):
        for key in ("process_noise_std", "measurement_noise_std", "initial_std"):
            values = getattr(self, key)
            require(
                values is None or all(v >= 0 for v in values), key, f"must be >= 0, got {values}"
            )
        for key in (
            "angle_noise_std",
            "velocity_noise_std",
            "gain_noise_std",
            "initial_gain_std",
            "disturbance_noise_std",
            "initial_disturbance_std",
        ):
            require(getattr(self, key) >= 0, key, f"must be >= 0, got {getattr(self, key)}")
        require(
            len(set(self.gains)) == len(self.gains) and all(a >= 0 for a in self.gains),
            "gains",
            f"must be distinct actuator indices >= 0, got {list(self.gains)}",
        )


class EKF(Estimator):
    """Extended Kalman filter of a predictor's state from a measurement model's readings.

    Parameters
    ----------
    predictor : Predictor
        Model ``function(x, u, p) -> x_next`` and its labels.
    index : sequence of int
        State indices of the measured outputs (``Measurement.index``).
    angle_index : sequence of int
        State indices of the angles (for the default noise levels).
    measurement_variance : array_like (n_y,)
        Variance of each reading's error (``Measurement.variance``), unless the
        settings give ``measurement_noise_std``.
    settings : EKFSettings, optional

    Raises
    ------
    ConfigError
        Key ``process_noise_std``, ``initial_std``, ``measurement_noise_std``
        or ``gains`` when a size or an index does not fit the model.

    Attributes
    ----------
    last_step : dict or None
        Of the last :meth:`update` (None after :meth:`reset`): ``innovation`` (n_y,),
        y - H z-; ``S`` (n_y, n_y), its covariance; ``K`` (n_z, n_y), the gain;
        ``F`` (n_z, n_z) and ``F_u`` (n_z, n_u), the prediction's Jacobians in z and u;
        ``predicted``: whether it predicted (False at the first sample: no input yet).
    """

    def __init__(self, predictor, index, angle_index, measurement_variance, settings=None):
        self.settings = s = EKFSettings() if settings is None else settings
        self.predictor = predictor
        self.n_x, n_u = predictor.n_x, predictor.n_u
        self.index = tuple(int(i) for i in index)
        self.gains = tuple(int(a) for a in s.gains)
        if any(a >= n_u for a in self.gains):
            raise ConfigError("gains", f"the model has {n_u} actuators, got {list(self.gains)}")
        self.n_z = self.n_x + len(self.gains)
        self.disturbance_index = tuple(predictor.disturbance_index)
        n_d = len(self.disturbance_index)
        n_plant, plant_labels = self.n_x - n_d, predictor.state_labels[: self.n_x - n_d]
        is_angle = np.isin(np.arange(n_plant), list(angle_index))
        q = _sized(s.process_noise_std, n_plant, "process_noise_std", plant_labels)
        if q is None:
            q = np.where(is_angle, s.angle_noise_std, s.velocity_noise_std)
        p0 = _sized(s.initial_std, n_plant, "initial_std", plant_labels)
        if p0 is None:
            p0 = np.where(is_angle, 1e-3, 1e-2)
        q = np.concatenate([q, np.full(n_d, s.disturbance_noise_std)])
        p0 = np.concatenate([p0, np.full(n_d, s.initial_disturbance_std)])
        labels = [predictor.state_labels[i] for i in self.index]
        r = _sized(s.measurement_noise_std, len(self.index), "measurement_noise_std", labels)
        variance = np.asarray(measurement_variance, float) if r is None else r**2
        self.Q = np.diag(np.concatenate([q**2, np.full(len(self.gains), s.gain_noise_std**2)]))
        self.R = np.diag(np.maximum(variance, 1e-14))  # a noiseless sensor still gets a floor
        self.P0 = np.diag(np.concatenate([p0**2, np.full(len(self.gains), s.initial_gain_std**2)]))
        self.H = np.zeros((len(self.index), self.n_z))
        self.H[np.arange(len(self.index)), list(self.index)] = 1.0
        step = self._build_step()
        if s.compile:
            step = compile_function(step, flags=FAST_FLAGS, hot=True)  # once per sample
        self.step_function = step
        # one buffered call per sample on preallocated arrays (P is symmetric: its
        # row-major layout is CasADi's column-major one)
        self._args = [np.zeros(n) for n in (self.n_z, self.n_z**2, n_u, predictor.n_p)]
        self._args += [np.zeros(len(self.index)), np.zeros(1)]
        n_y = len(self.index)
        self._out = [np.zeros(self.n_z), np.zeros(self.n_z**2), np.zeros(n_y)]
        self._out += [np.zeros(n) for n in (n_y * n_y, self.n_z * n_y, self.n_z**2, self.n_z * n_u)]
        self._buffer, self._evaluate = step.buffer()
        for i, arg in enumerate(self._args):
            self._buffer.set_arg(i, memoryview(arg))
        for i, res in enumerate(self._out):
            self._buffer.set_res(i, memoryview(res))
        self.reset(np.zeros(self.n_x))

    def _build_step(self) -> ca.Function:
        """(z, P, u, p, y, predict) -> (z, P): one predict (if predict = 1) and correct."""
        f, n_z = self.predictor, self.n_z
        z = ca.SX.sym("z", n_z)
        P = ca.SX.sym("P", n_z, n_z)
        u = ca.SX.sym("u", f.n_u)
        p = ca.SX.sym("p", f.n_p)
        y = ca.SX.sym("y", len(self.index))
        predict = ca.SX.sym("predict")
        entries = [p[i] for i in range(f.n_p)]
        for j, a in enumerate(self.gains):
            entries[a] = z[self.n_x + j]
        x_next = f.function(z[: self.n_x], u, ca.vertcat(*entries))
        z_pred = ca.vertcat(x_next, z[self.n_x :])
        F = ca.jacobian(z_pred, z)
        z_pred = ca.if_else(predict, z_pred, z)
        P_pred = ca.if_else(predict, F @ P @ F.T + self.Q, P)
        H, R = ca.DM(self.H), ca.DM(self.R)
        S = H @ P_pred @ H.T + R
        K = ca.solve(S, H @ P_pred).T
        innovation = y - H @ z_pred
        z_new = z_pred + K @ innovation
        A = ca.DM.eye(n_z) - K @ H
        P_new = A @ P_pred @ A.T + K @ R @ K.T
        P_new = (P_new + P_new.T) / 2
        F_u = ca.jacobian(z_pred, u)
        # the residual terms row-major (transposed), as the buffers read them back
        outputs = [z_new, P_new, innovation, S.T, K.T, F.T, F_u.T]
        return ca.Function(
            "ekf_step", [z, P, u, p, y, predict], outputs,
            ["z", "P", "u", "p", "y", "predict"],
            ["z_next", "P_next", "innovation", "S", "K", "F", "F_u"],
        )  # fmt: skip

    def reset(self, x0) -> None:
        """Prior mean x0 (n_x,); with disturbance states a plant state (n_x - n_d,) gets d = 0."""
        x0 = np.asarray(x0, float)
        n_d = len(self.disturbance_index)
        if n_d and x0.shape == (self.n_x - n_d,):
            x0 = np.concatenate([x0, np.zeros(n_d)])
        if x0.shape != (self.n_x,):
            raise ValueError(f"x0 must have shape ({self.n_x},), got {x0.shape}")
        self.z = np.concatenate([x0, np.ones(len(self.gains))])
        self.P = self.P0.copy()
        self.last_step = None

    def update(self, y, u, params) -> np.ndarray:
        y = np.asarray(y, float)
        if y.shape != (len(self.index),):
            raise ValueError(f"readings must have shape ({len(self.index)},), got {y.shape}")
        z, P, u_arg, p_arg, y_arg, predict = self._args
        z[:] = self.z
        P[:] = self.P.ravel()
        u_arg[:] = 0.0 if u is None else u
        p_arg[:] = params
        y_arg[:] = y
        predict[0] = u is not None
        self._evaluate()
        self.z = self._out[0].copy()
        self.P = self._out[1].reshape(self.n_z, self.n_z).copy()
        n_y, n_z = len(self.index), self.n_z
        shapes = {"S": (n_y, n_y), "K": (n_z, n_y), "F": (n_z, n_z), "F_u": (n_z, -1)}
        self.last_step = {"innovation": self._out[2].copy(), "predicted": u is not None}
        for (key, shape), out in zip(shapes.items(), self._out[3:]):
            self.last_step[key] = out.reshape(shape).copy()
        return self.z[: self.n_x].copy()

    def gain_estimates(self) -> np.ndarray:
        """Estimated effectiveness of the actuators in ``gains``, shape (n_g,)."""
        return self.z[self.n_x :].copy()

    def observe_gains(self, actuators, values, variances) -> None:
        """Fuse an outside estimate of some gains (a diagnoser's) as measurements of them.

        One scalar Kalman correction per actuator that the filter has a gain state
        for (others are skipped): the state's value ``values[i]`` with variance
        ``variances[i]``, which also corrects the states correlated with it.

        Parameters
        ----------
        actuators : sequence of int
            Actuator indices.
        values, variances : array_like (len(actuators),)
            Effectiveness estimates and their variances (> 0).
        """
        for a, value, variance in zip(actuators, values, variances):
            if a not in self.gains:
                continue
            j = self.n_x + self.gains.index(a)
            gain = self.P[:, j] / (self.P[j, j] + variance)
            self.z = self.z + gain * (value - self.z[j])
            self.P = self.P - np.outer(gain, self.P[j])
            self.P = (self.P + self.P.T) / 2

    def plan_params(self, params) -> np.ndarray | None:
        if not (self.gains and self.settings.plan_with_gains):
            return None
        params = np.asarray(params, float).copy()
        params[list(self.gains)] = self.z[self.n_x :]
        return params

    def diagnostics(self) -> dict[str, np.ndarray]:
        """``estimate`` (n_x,), ``estimate_cov`` (n_x, n_x), with gains ``gain_ekf`` (n_u,).

        With disturbance states ``estimate`` and ``estimate_cov`` cover the plant's
        states and ``disturbance`` (n_d,) and ``disturbance_std`` (n_d,) the rest.
        """
        n = self.n_x - len(self.disturbance_index)
        out = {"estimate": self.z[:n].copy(), "estimate_cov": self.P[:n, :n]}
        if self.disturbance_index:
            index = list(self.disturbance_index)
            out["disturbance"] = self.z[index].copy()
            out["disturbance_std"] = np.sqrt(np.diag(self.P)[index])
        if self.gains:
            gain = np.full(self.predictor.n_u, np.nan)
            gain[list(self.gains)] = self.z[self.n_x :]
            out["gain_ekf"] = gain
        return out

    def __repr__(self) -> str:
        return f"EKF({self.predictor!r}, measured={list(self.index)}, gains={list(self.gains)})"


def _sized(values, n: int, key: str, labels) -> np.ndarray | None:
    if values is None:
        return None
    if len(values) != n:
        raise ConfigError(key, f"expected {n} values ({', '.join(labels)}), got {len(values)}")
    return np.asarray(values, float)
