"""Encoder faults told from actuator faults: a GLR bank on the EKF's innovations.

The momentum observer (:mod:`toolbox.diagnosers.momentum`) detects a change in
the torque balance of the arm, and with encoders only an encoder fault changes
it too: the state estimate follows the wrong reading. This diagnoser runs the
momentum observer and, beside it, the generalized likelihood ratio test of Willsky
and Jones (IEEE TAC 1976) on the innovations of the loop's EKF, which tells the
two causes apart by their *signatures*: the innovations a fault of each kind,
starting at a given sample, leaves in this filter.

For a fault of size theta starting at sample tau, the filter's error
e = z - z_hat and its innovation nu = y - H z- move by theta times the signatures
a (n_z,) and s (n_y,), run through the filter's own linearization:

    a-(k) = F(k) a(k - 1) + Gamma(k),   s(k) = H a-(k) + sigma(k),
    a(k)  = a-(k) - K(k) s(k),          a(tau - 1) = 0,

with F, K, S, H and the innovation from :attr:`toolbox.estimators.ekf.EKF.last_step`,
and per hypothesis:

* actuator i loses 1 - g = theta of its torque: Gamma = -(df/du)_i u_i, sigma = 0;
* encoder j reads theta (rad) too much (``sensor_bias``): Gamma = 0, sigma = e_j;
* encoder j drifts by theta (rad/s) (``sensor_drift``): Gamma = 0,
  sigma = e_j (t_k - t_tau).

With D = sum s' S^-1 nu and C = sum s' S^-1 s over k >= tau, the log-likelihood
ratio against no fault is l = D^2 / C at the best theta = D / C (chi^2 with one
degree of freedom when there is no fault); for a loss theta is held in [0, 1]
(an actuator can lose all its torque, not gain any), l = 2 theta D - theta^2 C.
Onsets are tried at every sample over the last ``window`` s and every
``spacing`` s back to ``long_window`` s.

Decisions, each sample:

* **sensor alarm** on encoder j when its best hypothesis (bias or drift, any
  onset) has l above the threshold h and beats every actuator hypothesis by
  2 ln(``isolation_odds``): the sensor fault is that many times likelier. h bounds
  the false-alarm rate: a chi^2(1) tail per test, summed over every sensor test of
  every sample (Bonferroni, an upper bound: the tests overlap), gives
  ``false_alarm_rate`` per hour;
* **actuator alarm**: the momentum observer's, passed on unless a sensor
  hypothesis is preferred (by the same odds) when it fires, or a sensor alarm was
  raised before: then it is withdrawn (:meth:`Momentum.withdraw`), not an event,
  and the gain stays 1.

One fault at a time: after a sensor alarm the actuator channel stays held for the
rest of the run (the state estimate is off by the encoder's error, and every
residual built on it too), and after an actuator alarm the sensor tests stop (the
innovations stay biased until the identified gain has converged, and the model
that the signatures assume is changing under them).

What the encoders cannot separate is in ``docs/diagnosis.md`` (Sensor faults).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolbox.config_loader import ConfigError, require
from toolbox.diagnosers.base import Diagnoser, Diagnosis
from toolbox.diagnosers.cusum import chi2_threshold
from toolbox.diagnosers.momentum import HOUR, Momentum, MomentumSettings

#: hypothesis kinds, in the order of :attr:`Sensor.families`
KINDS = ("actuator", "bias", "drift")


@dataclass(frozen=True)
class SensorMomentumSettings(MomentumSettings):
    """The sensor diagnoser's momentum observer: :class:`MomentumSettings` with the
    CUSUM test by default. The broken-line test alarms within samples of an encoder's
    drift or step too, before the innovations hold the evidence that tells it from a
    loss, and after an actuator alarm the sensor tests stop."""

    test: str = "cusum"


@dataclass(frozen=True)
class SensorSettings:
    """``diagnoser: {type: sensor, ...}``.

    Attributes
    ----------
    momentum : SensorMomentumSettings
        The momentum observer that detects, isolates and identifies actuator faults
        (its ``test`` is ``cusum`` unless given).
    false_alarm_rate : float
        Upper bound of the sensor false alarms per hour of fault-free running, over
        all sensors; sets the GLR threshold.
    isolation_odds : float
        How many times likelier a sensor fault must be than any actuator loss to be
        taken for one (> 1).
    window : float
        s: onsets tried at every sample over the last ``window`` ...
    long_window : float
        ... and every ``spacing`` s back to ``long_window`` s (slow drifts).
    spacing : float
        s, see ``long_window``.
    warmup : float
        s after the start before the tests start (the EKF settles from its prior).
    sensors : tuple of int or None
        Measured outputs tested; None: all.
    """

    momentum: SensorMomentumSettings = SensorMomentumSettings()
    false_alarm_rate: float = 0.01
    isolation_odds: float = 100.0
    window: float = 1.0
    long_window: float = 20.0
    spacing: float = 0.25
    warmup: float = 1.0
    sensors: tuple[int, ...] | None = None

    def __post_init__(self):
        require(self.false_alarm_rate > 0, "false_alarm_rate", "must be > 0 per hour")
        require(
            self.isolation_odds > 1, "isolation_odds", f"must be > 1, got {self.isolation_odds}"
        )
        require(self.window > 0, "window", f"must be > 0 s, got {self.window}")
        require(
            self.long_window >= self.window,
            "long_window",
            f"must be >= window ({self.window} s), got {self.long_window}",
        )
        require(self.spacing > 0, "spacing", f"must be > 0 s, got {self.spacing}")
        require(self.warmup >= 0, "warmup", f"must be >= 0 s, got {self.warmup}")
        if self.sensors is not None:
            require(
                len(self.sensors) >= 1
                and len(set(self.sensors)) == len(self.sensors)
                and all(j >= 0 for j in self.sensors),
                "sensors",
                f"must be distinct indices >= 0, got {list(self.sensors)}",
            )

    def build(self, ctx) -> Sensor:
        """Diagnoser ``sensor`` on ``ctx.plant``'s model, bound later to the loop's EKF."""
        if ctx.plant is None:
            raise ConfigError("type", "the sensor diagnoser needs the plant's model")
        return Sensor(ctx.plant, self)


class Sensor(Diagnoser):
    """Momentum observer for actuator faults, GLR on the EKF's innovations for encoder faults.

    Parameters
    ----------
    plant : Plant
        An arm with a rigid-body model (see :class:`~toolbox.diagnosers.momentum.Momentum`).
    settings : SensorSettings, optional

    Attributes
    ----------
    momentum : Momentum
        The actuator channel.
    threshold : float
        h of the GLR statistic (set by :meth:`bind`, which knows the sensors).
    families : list of (str, int)
        The hypotheses: (kind, actuator or sensor index), kind in :data:`KINDS`.
    """

    def __init__(self, plant, settings: SensorSettings | None = None):
        self.settings = s = SensorSettings() if settings is None else settings
        try:
            self.momentum = Momentum(plant, s.momentum)
        except ConfigError as err:
            raise err.within("momentum") from None
        self.n_u, self.n_y = self.momentum.n_u, self.momentum.n_y
        self.dt = self.momentum.dt
        self.ekf = None
        self.threshold = math.nan
        self.families: list[tuple[str, int]] = []
        self.reset(None)

    def bind(self, ekf) -> Sensor:
        """Test the innovations of ``ekf`` (an :class:`~toolbox.estimators.ekf.EKF`).

        Raises
        ------
        ConfigError
            ``ekf`` is not an EKF, or ``sensors`` names an output it does not measure.
        """
        from toolbox.estimators.ekf import EKF

        if not isinstance(ekf, EKF):
            raise ConfigError(
                "",
                "the sensor diagnoser tests the EKF's innovations: set controller.estimator: ekf",
            )
        s = self.settings
        n_y = len(ekf.index)
        sensors = tuple(range(n_y)) if s.sensors is None else s.sensors
        if max(sensors) >= n_y:
            raise ConfigError("sensors", f"the EKF reads {n_y} outputs, got {list(sensors)}")
        self.ekf, self.n_y = ekf, n_y
        self.momentum.bind(ekf)
        self.families = [("actuator", i) for i in self.momentum.actuators]
        self.families += [(kind, j) for j in sensors for kind in ("bias", "drift")]
        onsets = s.window / self.dt + (s.long_window - s.window) / s.spacing
        tests_per_sample = 2 * len(sensors) * onsets
        self.threshold = chi2_threshold(s.false_alarm_rate * self.dt / HOUR / tests_per_sample)
        self.reset(None)
        return self

    # -- run state ---------------------------------------------------------------
    def reset(self, x0) -> None:
        if x0 is not None:
            self.momentum.reset(x0)
        n_z = 0 if self.ekf is None else self.ekf.n_z
        self._k = 0
        self._family = np.zeros(0, int)  # per candidate: index into families
        self._onset = np.zeros(0, int)  # its onset sample
        self._a = np.zeros((0, n_z))  # its state-error signature
        self._d = np.zeros(0)  # sum s' S^-1 nu
        self._c = np.zeros(0)  # sum s' S^-1 s
        self.sensor_alarmed = np.zeros(self.n_y, bool)
        self._actuator_found = False  # an actuator alarm was passed on
        self._events: list[dict] = []
        self._seen = 0  # momentum events already looked at
        self._best = {"sensor": (0.0, -1, -1), "actuator": (0.0, -1, -1)}  # (l, family, cand.)
        self._z = np.full(self.n_y, np.nan)
        self._lik, self._theta, self._keep = np.zeros(0), np.zeros(0), np.zeros(0, bool)
        self.vetoed = 0  # actuator alarms withdrawn (a sensor explained them)

    def update(self, t, y, x_hat, u_applied) -> Diagnosis:
        if self.ekf is None:
            raise RuntimeError("Sensor.update before bind(ekf): no filter to test")
        step = self.ekf.last_step
        if u_applied is not None and step is not None and step["predicted"]:
            self._glr(t, np.asarray(u_applied, float), step)
        diagnosis = self.momentum.update(t, y, x_hat, u_applied)
        prefer_sensor = not self._actuator_found and self._prefers_sensor()
        if t >= self.settings.warmup - 1e-9 and prefer_sensor:
            lik, family, cand = self._best["sensor"]
            j = self.families[family][1]
            if lik >= self.threshold and not self.sensor_alarmed[j]:
                self._raise_sensor(t, family, cand)
        held = self.sensor_alarmed.any() or prefer_sensor
        events = self.momentum.events()
        for event in events[self._seen :]:
            if held:
                self.momentum.withdraw(event["actuator"])
                self.vetoed += 1
            else:
                self._events.append(event)
                self._actuator_found = True
        self._seen = len(self.momentum.events())
        if self.sensor_alarmed.any():  # no adaptation on a sensor's fault
            for i in np.flatnonzero(self.momentum.alarmed):
                self.momentum.withdraw(int(i))
            self._seen = len(self.momentum.events())
        return self._diagnosis(diagnosis)

    # -- the GLR bank ------------------------------------------------------------
    def _glr(self, t: float, u: np.ndarray, step: dict) -> None:
        s, k, dt = self.settings, self._k, self.dt
        self._k += 1
        nu, S, K, F, F_u = (step[key] for key in ("innovation", "S", "K", "F", "F_u"))
        self._z = nu / np.sqrt(np.diag(S))
        if t < s.warmup - 1e-9 or self._actuator_found:
            return
        n_new = len(self.families)
        self._family = np.concatenate([self._family, np.arange(n_new)])
        self._onset = np.concatenate([self._onset, np.full(n_new, k)])
        self._a = np.vstack([self._a, np.zeros((n_new, self._a.shape[1]))])
        self._d = np.concatenate([self._d, np.zeros(n_new)])
        self._c = np.concatenate([self._c, np.zeros(n_new)])
        kinds = np.array([KINDS.index(kind) for kind, _ in self.families])[self._family]
        channel = np.array([index for _, index in self.families])[self._family]
        gamma = np.zeros_like(self._a)
        act = kinds == 0
        gamma[act] = -(F_u[:, channel[act]] * u[channel[act]]).T
        a_pred = self._a @ F.T + gamma
        sigma = np.zeros((len(kinds), self.n_y))
        rows = np.flatnonzero(~act)
        sigma[rows, channel[rows]] = np.where(kinds[rows] == 1, 1.0, (k - self._onset[rows]) * dt)
        sig = a_pred @ self.ekf.H.T + sigma
        self._a = a_pred - sig @ K.T
        weighted = np.linalg.solve(S, sig.T).T  # S^-1 s per candidate
        self._d += weighted @ nu
        self._c += np.einsum("ni,ni->n", weighted, sig)
        self._prune(k)
        self._rank(act[self._keep])

    def _prune(self, k: int) -> None:
        """Keep the onsets of the last ``window`` s, and every ``spacing`` s before."""
        s = self.settings
        age = (k - self._onset) * self.dt
        step = max(1, int(round(s.spacing / self.dt)))
        keep = (age < s.window - 1e-9) | ((age < s.long_window - 1e-9) & (self._onset % step == 0))
        self._keep = keep
        self._family, self._onset = self._family[keep], self._onset[keep]
        self._a, self._d, self._c = self._a[keep], self._d[keep], self._c[keep]

    def _rank(self, act: np.ndarray) -> None:
        """Each candidate's statistic and size; the best sensor and actuator candidates."""
        c = np.maximum(self._c, 1e-300)
        theta = self._d / c
        lik = theta * self._d
        bounded = np.clip(theta, 0.0, 1.0)
        lik[act] = 2 * bounded[act] * self._d[act] - bounded[act] ** 2 * c[act]
        lik[self._c <= 0] = 0.0
        self._lik, self._theta = lik, np.where(act, bounded, theta)
        for key, mask in (("actuator", act), ("sensor", ~act)):
            if not mask.any():
                self._best[key] = (0.0, -1, -1)
                continue
            cand = int(np.flatnonzero(mask)[np.argmax(lik[mask])])
            self._best[key] = (float(lik[cand]), int(self._family[cand]), cand)

    def _prefers_sensor(self) -> bool:
        sensor, actuator = self._best["sensor"][0], self._best["actuator"][0]
        return sensor - actuator >= 2 * math.log(self.settings.isolation_odds)

    def _raise_sensor(self, t: float, family: int, cand: int) -> None:
        kind, j = self.families[family]
        self.sensor_alarmed[j] = True
        self._events.append(
            {
                "type": "sensor_alarm",
                "sensor": int(j),
                "time": round(t, 9),
                "fault": "sensor_bias" if kind == "bias" else "sensor_drift",
                "size": float(self._theta[cand]),
                "onset": round(float(self._onset[cand] * self.dt), 9),
            }
        )

    # -- report ------------------------------------------------------------------
    def _diagnosis(self, inner: Diagnosis) -> Diagnosis:
        healthy = ~self.momentum.alarmed  # withdrawn alarms included
        inner.alarm = self.momentum.alarmed.copy()
        inner.effectiveness = np.where(healthy, 1.0, inner.effectiveness)
        inner.bias = np.where(healthy, 0.0, inner.bias)
        inner.sensor_alarm = self.sensor_alarmed.copy()
        return inner

    def events(self) -> list[dict]:
        return sorted(self._events, key=lambda e: e["time"])

    def diagnostics(self) -> dict[str, np.ndarray]:
        """The momentum observer's, and ``glr_sensor`` (n_y,), ``glr_actuator`` (n_u,):
        the largest GLR statistic of each sensor's and actuator's hypotheses, and
        ``innovation_z`` (n_y,): the EKF's innovation over its standard deviation."""
        sensor, actuator = np.zeros(self.n_y), np.zeros(self.n_u)
        for family, lik in zip(self._family, self._lik):
            kind, index = self.families[family]
            target = actuator if kind == "actuator" else sensor
            target[index] = max(target[index], lik)
        return {
            **self.momentum.diagnostics(),
            "glr_sensor": sensor,
            "glr_actuator": actuator,
            "innovation_z": self._z.copy(),
        }

    def __repr__(self) -> str:
        return f"Sensor({self.momentum!r}, threshold={self.threshold:.2f})"
