"""A controller fed by a state estimator: the readings go in, the estimate reaches the controller.

``Estimated(inner, estimator)`` is the stage between the sensors and any
controller stack: each :meth:`observe` takes the readings y(k), updates the
estimator with them and the input applied since the last sample, and hands
the estimate to ``inner`` in place of the state. When the estimator identifies
actuator gains itself (the EKF's augmented gain states with ``plan_with_gains``)
the wrapped controller plans with them.
"""

from __future__ import annotations

import time

import numpy as np

from toolbox.controllers.base import ControllerWrapper, Solution
from toolbox.estimators.base import Estimator


class Estimated(ControllerWrapper):
    """The wrapped controller sees the ``estimator``'s estimate instead of the readings.

    Parameters
    ----------
    inner : Controller
        The controller stack (it may include an input delay: the estimator is
        told the input that ``inner.commit`` returns, the one the plant gets).
    estimator : Estimator
        Turns readings (n_y,) into the state estimate (n_x,).

    Notes
    -----
    ``x`` passed to :meth:`solve` is the readings; the plan is made from the
    estimate of the last :meth:`observe`. Diagnostics add the estimator's own
    (``estimate``, ``estimate_cov``, ``gain_ekf``, ...) and ``estimator_time``
    (s); when the plan uses the estimator's gains and the inner controller
    identifies none, ``gain_hat`` is those gains (n_u,), NaN where not estimated.
    """

    def __init__(self, inner, estimator: Estimator):
        super().__init__(inner)
        if not isinstance(estimator, Estimator):
            raise TypeError(f"estimator must be an Estimator, got {type(estimator).__name__}")
        self.estimator = estimator
        self._estimate = None
        self._plan_params = None
        self._applied = None
        self._time = 0.0

    def reset(self, x0, u0=None) -> None:
        """The estimator starts from the known initial state x0 (its prior mean)."""
        self.estimator.reset(x0)
        self.inner.reset(x0, u0)
        self._estimate, self._plan_params, self._applied = None, None, None

    def observe(self, y) -> None:
        start = time.perf_counter()
        own = self.inner.model_params()
        self._estimate = self.estimator.update(y, self._applied, own)
        self._plan_params = self.estimator.plan_params(own)
        self._time = time.perf_counter() - start
        self.inner.observe_readings(y)
        self.inner.observe(self._estimate)

    def solve(self, x, ref, params, warm_plan=None, deadline=None) -> Solution:
        if self._estimate is None:
            raise RuntimeError("observe() must come before solve()")
        return self.inner.solve(self._estimate, ref, params, warm_plan, deadline)

    def commit(self, solution: Solution) -> np.ndarray:
        u = self.inner.commit(solution)
        self._applied = np.asarray(u, float)
        return u

    def model_params(self) -> np.ndarray:
        if self._plan_params is not None:
            return self._plan_params
        return self.inner.model_params()

    def diagnostics(self) -> dict:
        out = dict(self.inner.diagnostics())
        estimated = self.estimator.diagnostics()
        if self._plan_params is not None and "gain_ekf" in estimated and "gain_hat" not in out:
            out["gain_hat"] = estimated["gain_ekf"]  # the gains the controller plans with
        out.update(estimated)
        out["estimator_time"] = self._time
        return out

    def __repr__(self) -> str:
        return f"Estimated<{self.inner!r}>"
