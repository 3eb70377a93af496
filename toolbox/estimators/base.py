"""Estimator interface: what the closed loop asks of a state estimator.

Each sample k the loop reads the sensors, y(k), and calls
``update(y, u, params)`` with the input applied to the plant during the last
sample, u(k - 1) (None at k = 0), and the controller's current model
parameters; the estimate it returns is what the controller gets in place of
the state. Factories of the ``estimators`` role have the signature
``factory(settings, predictor, measurement) -> Estimator`` (key
``controller.estimator``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class Estimator(ABC):
    """A recursive estimator of the plant's state x (n_x,).

    Attributes
    ----------
    n_x : int
        Size of the state it estimates.
    """

    n_x: int = 0

    @abstractmethod
    def reset(self, x0) -> None:
        """Start a run from the prior mean x0 (n_x,)."""

    @abstractmethod
    def update(self, y, u, params) -> np.ndarray:
        """Estimate x(k) (n_x,) from the readings y(k) (n_y,).

        Parameters
        ----------
        y : ndarray (n_y,)
            Sensor readings of this sample.
        u : ndarray (n_u,) or None
            Input applied to the plant since the last update (None at the first).
        params : ndarray (n_p,)
            Model parameters the controller plans with (input gains).
        """

    def plan_params(self, params) -> np.ndarray | None:
        """Parameters the controller should plan with instead of ``params``; None: its own."""
        return None

    def diagnostics(self) -> dict[str, np.ndarray]:
        """Values to record after each update (for example the estimate's covariance)."""
        return {}
