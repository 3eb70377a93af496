"""Robust decorator: min-max over scenario models (SPEC section 5)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from toolbox.config_loader import require
from toolbox.controllers.base import Controller, ControllerWrapper, Solution


@dataclass(frozen=True)
class RobustSettings:
    """Scenario models of the robust decorator.

    Attributes
    ----------
    type : {"robust"}
        Wrapper kind (for the ``wrappers`` list of the controller config).
    scenarios : tuple of tuple of float
        One actuator-gain vector per scenario; each multiplies the model
        parameters the wrapper is asked to plan with. The paper's two: healthy
        and 50 % loss on tau1.
    """

    type: Literal["robust"] = "robust"
    scenarios: tuple[tuple[float, ...], ...] = ((1.0, 1.0), (0.5, 1.0))

    def __post_init__(self):
        require(len(self.scenarios) >= 1, "scenarios", "needs at least one scenario")
        require(
            len({len(s) for s in self.scenarios}) == 1,
            "scenarios",
            f"all scenarios need the same number of gains, got {[list(s) for s in self.scenarios]}",
        )
        require(
            all(g > 0 for s in self.scenarios for g in s),
            "scenarios",
            "gains must be > 0",
        )


class Robust(ControllerWrapper):
    """Solve once per scenario and apply the plan whose optimal cost is the largest.

    With ``params`` p asked of it, scenario i plans with ``p * scenarios[i]``
    (so around an identified gain when an adaptive wrapper sits outside or
    inside). No fault identification; n_scenarios times the computation.

    Parameters
    ----------
    inner : Controller
        Controller to decorate (an NMPC or another wrapper).
    scenarios : sequence of array_like (n_p,)
        Actuator-gain vectors.
    """

    def __init__(self, inner: Controller, scenarios: Sequence = RobustSettings().scenarios):
        super().__init__(inner)
        self.scenarios = np.atleast_2d(np.asarray(scenarios, float))
        n_p = len(inner.model_params())
        if self.scenarios.shape[1] != n_p:
            raise ValueError(
                f"each scenario needs {n_p} gains (one per actuator), got shape "
                f"{self.scenarios.shape}"
            )
        self._chosen = -1
        self._costs = np.full(len(self.scenarios), np.nan)
        self._plans = self._pending = [None] * len(self.scenarios)

    @classmethod
    def from_settings(cls, inner: Controller, settings: RobustSettings) -> Robust:
        return cls(inner, settings.scenarios)

    def reset(self, x0, u0=None) -> None:
        self._plans = [None] * len(self.scenarios)
        self._pending = self._plans
        self.inner.reset(x0, u0)

    def solve(self, x, ref, params, warm_plan=None) -> Solution:
        # each scenario starts from its own previous plan: their optima differ
        params = np.asarray(params, float)
        solutions = [
            self.inner.solve(x, ref, params * s, plan)
            for s, plan in zip(self.scenarios, self._plans)
        ]
        self._pending = [s.plan for s in solutions]
        costs = np.array([s.cost for s in solutions])
        # a non-finite cost means that scenario's solve failed; never pick it as the worst
        ranked = np.where(np.isfinite(costs), costs, -np.inf)
        self._chosen = int(np.argmax(ranked))
        self._costs = costs
        chosen = solutions[self._chosen]
        chosen.n_evals = sum(s.n_evals for s in solutions)
        chosen.n_solves = sum(s.n_solves for s in solutions)
        chosen.solve_time = sum(s.solve_time for s in solutions)
        chosen.success = all(s.success for s in solutions)
        return chosen

    def commit(self, solution: Solution) -> np.ndarray:
        self._plans = self._pending
        return self.inner.commit(solution)

    def diagnostics(self) -> dict:
        return {
            **self.inner.diagnostics(),
            "scenario": self._chosen,
            "scenario_costs": self._costs.copy(),
        }
