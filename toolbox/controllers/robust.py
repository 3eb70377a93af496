"""Robust decorator: min-max over scenario models (the paper's section 5)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from toolbox.config_loader import require
from toolbox.controllers.base import Controller, ControllerWrapper, Solution

#: The paper's scenarios for the two-joint arm: healthy, and 50 % loss on tau1.
PAPER_SCENARIOS = ((1.0, 1.0), (0.5, 1.0))


@dataclass(frozen=True)
class RobustSettings:
    """Scenario models of the robust decorator.

    Attributes
    ----------
    type : {"robust"}
        Wrapper kind (for the ``wrappers`` list of the controller config).
    scenarios : tuple of tuple of float
        One actuator-gain vector per scenario; each multiplies the model
        parameters the wrapper is asked to plan with. Default: the paper's two
        for the two-joint arm, healthy and 50 % loss on tau1 (other plants
        must give their own).
    locks : tuple of int
        More scenarios, one per joint index: healthy actuators with that joint
        locked (a prediction model with a lock mask, ``predictor: {type: analytic,
        lock_mask: true}``).
    """

    type: Literal["robust"] = "robust"
    scenarios: tuple[tuple[float, ...], ...] = PAPER_SCENARIOS
    locks: tuple[int, ...] = ()

    def build(self, ctx) -> Robust:
        """Wrapper ``robust`` around ``ctx.inner``."""
        return Robust(ctx.inner, self.scenarios, locks=self.locks)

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
        require(
            all(j >= 0 for j in self.locks) and len(set(self.locks)) == len(self.locks),
            "locks",
            f"must be distinct joint indices >= 0, got {list(self.locks)}",
        )


class Robust(ControllerWrapper):
    """Solve once per scenario and apply the plan whose optimal cost is the largest.

    With ``params`` p asked of it, scenario i plans with p times its multiplier
    (:attr:`scenarios`: the scenario's gains on p's ``gain`` part, so around an
    identified gain when an adaptive wrapper sits outside or inside; 0 on the
    ``free`` entry of a locked joint). No fault identification; n_scenarios times the computation.
    The chosen solution carries every scenario's params in
    :attr:`Solution.tracked_params`, so that the inner controller keeps one
    reference model per scenario.

    Parameters
    ----------
    inner : Controller
        Controller to decorate (an NMPC or another wrapper).
    scenarios : sequence of array_like (n_u,), optional
        Actuator-gain vectors. Default: the paper's :data:`PAPER_SCENARIOS`,
        which need n_u = 2; for other plants they must be given.
    locks : sequence of int
        Joints, one more scenario each: that joint locked, the actuators healthy.

    Attributes
    ----------
    scenarios : ndarray (n_scenarios, n_p)
        Each scenario's multiplier of the parameters.
    """

    def __init__(self, inner: Controller, scenarios: Sequence | None = None, locks=()):
        super().__init__(inner)
        n_p = len(inner.model_params())
        predictor = inner.predictor
        gain = slice(0, n_p) if predictor is None else predictor.part("gain")
        n_gains = gain.stop - gain.start
        if scenarios is None:
            if n_gains != len(PAPER_SCENARIOS[0]):
                raise ValueError(
                    f"scenarios: the default scenarios {[list(s) for s in PAPER_SCENARIOS]} "
                    f"are the paper's for 2 actuators; give scenarios of {n_gains} gains"
                )
            scenarios = PAPER_SCENARIOS
        gains = np.atleast_2d(np.asarray(scenarios, float))
        if gains.shape[1] != n_gains:
            raise ValueError(
                f"scenarios: each scenario needs {n_gains} gains (one per actuator), got shape "
                f"{gains.shape}"
            )
        multipliers = np.ones((len(gains) + len(locks), n_p))
        multipliers[: len(gains), gain] = gains
        if len(locks):
            if predictor is None:
                raise ValueError("locks: the inner controller has no prediction model")
            free = predictor.part("free", key="locks")
            for row, joint in enumerate(locks, start=len(gains)):
                if not 0 <= joint < free.stop - free.start:
                    raise ValueError(f"locks: joint {joint} out of range")
                multipliers[row, free.start + joint] = 0.0
        self.scenarios = multipliers
        self._key = f"robust@{id(self):x}"  # this wrapper's entry in Solution.extra
        self._chosen = -1
        self._costs = np.full(len(self.scenarios), np.nan)
        self._plans = [None] * len(self.scenarios)

    def reset(self, x0, u0=None) -> None:
        self._plans = [None] * len(self.scenarios)
        self._chosen = -1
        self._costs = np.full(len(self.scenarios), np.nan)
        self.inner.reset(x0, u0)

    def solve(self, x, ref, params, warm_plan=None, deadline=None) -> Solution:
        """Plan every scenario and choose the one with the largest optimal cost.

        With a deadline (given, or ``time_budget`` from now), each scenario gets
        an equal share of the time left when it starts.
        """
        params = np.asarray(params, float)
        if deadline is None:
            deadline = self.deadline()
        solutions = []
        # each scenario starts from its own previous plan: their optima differ
        for i, (s, plan) in enumerate(zip(self.scenarios, self._plans)):
            share = None
            if deadline is not None:
                now = time.perf_counter()
                share = now + max(deadline - now, 0.0) / (len(self.scenarios) - i)
            solutions.append(self.inner.solve(x, ref, params * s, plan, share))
        costs = np.array([s.cost for s in solutions])
        # a non-finite cost means that scenario's solve failed; never pick it as the worst
        ranked = np.where(np.isfinite(costs), costs, -np.inf)
        chosen = int(np.argmax(ranked))
        tracked = [p for s in solutions for p in (s.params, *s.tracked_params)]
        failed = [i for i, s in enumerate(solutions) if not s.success]
        status = solutions[chosen].status
        if failed and chosen not in failed:  # name the scenario that failed
            status = "; ".join(f"scenario {i}: {solutions[i].status}" for i in failed)
        return dataclasses.replace(
            solutions[chosen],
            n_evals=sum(s.n_evals for s in solutions),
            n_solves=sum(s.n_solves for s in solutions),
            solve_time=sum(s.solve_time for s in solutions),
            success=not failed,
            status=status,
            timed_out=any(s.timed_out for s in solutions),
            n_non_finite=sum(s.n_non_finite for s in solutions),
            tracked_params=tuple(tracked),
            carried={k: v for s in solutions for k, v in s.carried.items()},
            extra={
                **solutions[chosen].extra,
                self._key: {
                    "scenario": chosen,
                    "costs": costs,
                    "plans": [s.plan for s in solutions],
                },
            },
        )

    def commit(self, solution: Solution) -> np.ndarray:
        """Adopt the scenarios' plans (warm starts) and the choice, then commit inside."""
        robust = solution.extra.get(self._key)
        if robust is not None:
            self._chosen = robust["scenario"]
            self._costs = np.asarray(robust["costs"], float)
            self._plans = list(robust["plans"])
        return self.inner.commit(solution)

    def diagnostics(self) -> dict:
        return {
            **self.inner.diagnostics(),
            "scenario": self._chosen,
            "scenario_costs": self._costs.copy(),
        }
