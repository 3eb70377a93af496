"""The EKF's augmented gain states as a diagnoser (no second filter).

The state estimator ``controller.estimator: {type: ekf, gains: [...]}`` carries the
effectiveness of the listed actuators as random-walk states
(:mod:`toolbox.estimators.ekf`). This diagnoser reads them after each update, with
their variance from the filter's covariance, and raises a fault alarm when
|g - 1| exceeds ``alarm_threshold`` for ``alarm_samples`` samples (the gain
search's rule). It is bound to the loop's EKF by :meth:`EkfGains.bind` (the
config path does so when it builds the estimator).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from toolbox.config_loader import ConfigError, require
from toolbox.diagnosers.base import Diagnoser, Diagnosis
from toolbox.registry import Entry


@dataclass(frozen=True)
class EkfGainsSettings:
    """``diagnoser: ekf``.

    Attributes
    ----------
    alarm_threshold : float
        A fault alarm is raised when |g - 1| exceeds this ...
    alarm_samples : int
        ... for this many consecutive samples.
    """

    alarm_threshold: float = 0.2
    alarm_samples: int = 20

    def __post_init__(self):
        require(self.alarm_threshold > 0, "alarm_threshold", "must be > 0")
        require(self.alarm_samples >= 1, "alarm_samples", "must be >= 1")


class EkfGains(Diagnoser):
    """Effectiveness from an EKF's gain states, alarms by threshold and duration.

    Parameters
    ----------
    n_u : int
        Actuators of the plant.
    n_y : int
        Measured outputs.
    dt : float
        Sampling period, s (only to time the events).
    settings : EkfGainsSettings, optional
    """

    def __init__(self, n_u: int, n_y: int, dt: float, settings: EkfGainsSettings | None = None):
        self.settings = EkfGainsSettings() if settings is None else settings
        self.n_u, self.n_y, self.dt = int(n_u), int(n_y), float(dt)
        self.ekf = None
        self.reset(None)

    def bind(self, ekf) -> EkfGains:
        """Read the gain states of ``ekf`` (an :class:`~toolbox.estimators.ekf.EKF` with ``gains``).

        Raises
        ------
        ConfigError
            If the filter estimates no gain.
        """
        if not getattr(ekf, "gains", ()):
            raise ConfigError(
                "", "the ekf diagnoser reads the EKF's gain states: set controller.estimator.gains"
            )
        self.ekf = ekf
        return self

    def reset(self, x0) -> None:
        self._beyond = np.zeros(self.n_u, int)
        self._alarmed = np.zeros(self.n_u, bool)
        self._events: list[dict] = []
        self._last = Diagnosis.healthy(self.n_u, self.n_y)

    def update(self, t, y, x_hat, u_applied) -> Diagnosis:
        if self.ekf is None:
            raise RuntimeError("EkfGains.update before bind(ekf): no filter to read")
        s, out = self.settings, Diagnosis.healthy(self.n_u, self.n_y)
        index = list(self.ekf.gains)
        out.effectiveness[index] = self.ekf.gain_estimates()
        out.effectiveness_var[index] = np.diag(self.ekf.P)[self.ekf.n_x :]
        out.residual = np.abs(out.effectiveness - 1)
        beyond = out.residual > s.alarm_threshold
        self._beyond = np.where(beyond, self._beyond + 1, 0)
        for i in index:
            if self._beyond[i] >= s.alarm_samples and not self._alarmed[i]:
                self._alarmed[i] = True
                self._events.append(
                    {
                        "type": "fault_alarm",
                        "actuator": int(i),
                        "time": round(t, 9),
                        "gain": float(out.effectiveness[i]),
                    }
                )
            if not beyond[i]:
                self._alarmed[i] = False
        out.alarm = self._alarmed.copy()
        self._last = out
        return out

    def events(self) -> list[dict]:
        return list(self._events)


def build(settings: EkfGainsSettings, plant, controller) -> EkfGains:
    """Diagnoser factory of the registry (``diagnoser: ekf``), bound later to the loop's EKF."""
    if plant is None:
        raise ConfigError("type", "the ekf diagnoser needs the plant's sizes")
    return EkfGains(plant.n_u, len(plant.output_index), plant.dt, settings)


ENTRY = Entry(build, EkfGainsSettings)
"""Registered as diagnoser ``ekf`` (entry point in setup.cfg)."""
