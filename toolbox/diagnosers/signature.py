"""Actuator-loss signatures in an EKF's innovations: a bank of one-sided GLR tests.

An actuator that delivers ``g_i u_i`` instead of ``u_i`` from sample ``theta`` on
adds ``(g_i - 1) B_k[:, i] u_i(k)`` to each transition of the filter's model
(``B_k``: the Jacobian of the predicted state in the input, the EKF's ``F_u``).
Through the filter, the prior estimation error then follows, linearized,

    Gamma_{k+1} = F_k (I - K_k H) Gamma_k + B_k[:, i] u_i(k),   Gamma_theta = 0,

and the innovations gain the mean ``(g_i - 1) H Gamma_k``: the signature of a
loss on actuator i with onset theta (Willsky and Jones' generalized likelihood
ratio for a jump in a Kalman filter). With the innovation covariance S_k of the
filter, the accumulations ``d = sum rho^T S^-1 nu`` and ``c = sum rho^T S^-1
rho`` (rho = H Gamma) give the maximum-likelihood loss ``g_i - 1 = d / c``, held
to a possible one (``g`` in [0, 1]), and the generalized likelihood ratio of that
loss against none, ``2 log LR = 2 (g - 1) d - (g - 1)^2 c``. Its square root is
``-d / sqrt(c)`` while the loss is possible: standard normal without a fault, if the
innovations are the white noise of covariance S the filter assumes, and large and
positive for a loss. Held to g >= 0, a hypothesis whose signature is too small to
explain the innovations with a possible loss (an actuator with almost no torque)
scores lower than its unbounded fit would, so it does not take the alarm from the
actuator that lost. One hypothesis starts each sample; the bank holds the onsets of
the last ``ages`` samples, for every actuator.

The test is matched to the filter's own response: where a residual built from
the state estimate sees a loss only once the estimate has followed it (several
samples with a slow filter), the innovations show it from the first sample on.
"""

from __future__ import annotations

import numpy as np


class SignatureBank:
    """Loss hypotheses of the last ``ages`` onsets for each of ``actuators``.

    Parameters
    ----------
    n_z : int
        States of the filter (its augmented state).
    actuators : sequence of int
        Inputs tested (columns of the filter's ``F_u``).
    ages : int
        Onsets kept: from the last transition back to ``ages`` - 1 samples before it.
    """

    def __init__(self, n_z: int, actuators, ages: int):
        if ages < 1:
            raise ValueError(f"ages must be >= 1, got {ages}")
        self.actuators = np.asarray(actuators, int)
        self.ages = int(ages)
        n_a = len(self.actuators)
        self._gamma = np.zeros((ages, n_z, n_a))  # posterior error signature per onset
        self._d = np.zeros((ages, n_a))
        self._c = np.zeros((ages, n_a))
        self._live = np.zeros((ages, n_a), bool)  # hypotheses started since the last clear

    def clear(self, columns=None) -> None:
        """Drop the hypotheses of ``columns`` (indices into ``actuators``; all if None)."""
        columns = slice(None) if columns is None else np.asarray(columns, int)
        self._gamma[:, :, columns] = 0.0
        self._d[:, columns] = 0.0
        self._c[:, columns] = 0.0
        self._live[:, columns] = False

    def update(self, step: dict, H: np.ndarray, u: np.ndarray) -> None:
        """Add one filter update: ``step`` is the EKF's ``last_step`` (``F``, ``F_u``, ``K``,
        ``S``, ``innovation`` of the transition just predicted and corrected), H (n_y, n_z)
        its output matrix, u (n_u,) the input held over that transition."""
        shift = slice(1, None), slice(None, -1)
        for array in (self._gamma, self._d, self._c, self._live):
            array[shift[0]] = array[shift[1]].copy()
        self._gamma[0], self._d[0], self._c[0], self._live[0] = 0.0, 0.0, 0.0, True
        loss = step["F_u"][:, self.actuators] * np.asarray(u, float)[self.actuators]
        live = self._live[:, None, :]  # a dropped hypothesis stays empty until it ages out
        prior = np.einsum("ij,ajk->aik", step["F"], self._gamma) + live * loss[None]
        rho = np.einsum("yi,aik->ayk", H, prior)
        weighted = np.linalg.solve(step["S"], step["innovation"])  # S^-1 nu
        self._d += np.einsum("ayk,y->ak", rho, weighted)
        self._c += np.einsum("ayk,yz,azk->ak", rho, np.linalg.inv(step["S"]), rho)
        correction = np.eye(len(step["F"])) - step["K"] @ H
        self._gamma = np.einsum("ij,ajk->aik", correction, prior)

    def statistic(self) -> np.ndarray:
        """(ages, n_a): sqrt(2 log LR) of each onset and actuator's possible loss, signed:
        ``-d / sqrt(c)`` while ``g`` stays in [0, 1], ``sqrt(-2 d - c)`` where the fit
        would go below 0 (continuous at g = 0), 0 for hypotheses without data; negative
        where the fit is a gain above 1."""
        informed = self._informed()
        c = np.where(informed, self._c, 1.0)
        unbounded = -self._d / np.sqrt(c)
        held = np.sqrt(np.maximum(-2 * self._d - c, 0.0))  # at g = 0: 2 d (-1) - c
        beyond = -self._d / c > 1.0
        return np.where(informed, np.where(beyond, held, unbounded), 0.0)

    def loss(self) -> np.ndarray:
        """(ages, n_a): the maximum-likelihood g - 1 of each hypothesis, held to [-1, 0]
        (0 without data)."""
        informed = self._informed()
        fit = self._d / np.where(informed, self._c, 1.0)
        return np.where(informed, np.clip(fit, -1.0, 0.0), 0.0)

    def _informed(self) -> np.ndarray:
        """(ages, n_a): the hypotheses started since the last clear that have data."""
        return self._live & (self._c > 0)

    def information(self) -> np.ndarray:
        """(ages, n_a): c, the Fisher information on g - 1 of each hypothesis."""
        return self._c.copy()
