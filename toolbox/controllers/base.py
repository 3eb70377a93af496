"""Controller interface and the wrapper base that fault-tolerant decorators build on.

A control step is three hooks, so that wrappers can change one of them:

1. ``observe(x)``: take the measured state (update internal models, offsets);
2. ``solve(x, ref, params, deadline=None) -> Solution``: plan the input with the
   model parameters ``params`` (one input gain per actuator), without changing
   state, by the absolute :func:`time.perf_counter` time ``deadline``;
3. ``commit(solution) -> u``: adopt a plan and return the input to apply.

``step(x, ref)`` runs the three with ``params = model_params()`` and, when the
controller has a ``time_budget``, the deadline ``time_budget`` s after the
step began. ``solve`` changes no state: what a plan changes (reference models
to keep, a wrapper's bookkeeping) travels in the :class:`Solution` to ``commit``.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from toolbox.predictors.base import Predictor


@dataclass
class Solution:
    """One planned control step.

    Attributes
    ----------
    u : ndarray (n_u,)
        Input to apply now, N m.
    params : ndarray (n_p,)
        Model parameters (input gains) the plan was made with.
    cost : float
        Optimal cost (nan for controllers without one).
    success : bool
        Whether the optimizer converged (False: a fallback was applied).
    status : str
        Optimizer's status text.
    n_evals : int
        Cost evaluations (BOBYQA) or iterations (IPOPT) of this solve.
    solve_time : float
        Wall time of the solve in s.
    plan : ndarray or None
        The planned torques over the control horizon, (M * n_u,) in N m, for
        warm starts.
    n_solves : int
        Optimizations behind this plan (a robust wrapper runs several).
    timed_out : bool
        Whether an optimization behind this plan was stopped at its deadline
        (the plan is then the best found so far).
    n_non_finite : int
        Optimizations behind this plan whose cost was not finite (the plan is
        then a finite fallback, or the held torque).
    tracked_params : tuple of ndarray (n_p,)
        Further parameter vectors whose parallel reference models the controller
        keeps after :meth:`Controller.commit`, besides ``params`` (a robust
        wrapper's other scenarios). A vector not kept restarts, when planned
        with again, from the committed plan's model.
    carried : dict of bytes to object
        What the optimizer hands on to the next sample, per parameter vector
        planned with (``params.tobytes()``): :meth:`Controller.commit` keeps the
        entries of the vectors it keeps (``params`` and ``tracked_params``).
    extra : dict
        Controller-specific values that :meth:`Controller.commit` adopts (for
        example the next integral of the LQR) or that describe the plan.
    """

    u: np.ndarray
    params: np.ndarray
    cost: float = float("nan")
    success: bool = True
    status: str = "ok"
    n_evals: int = 0
    solve_time: float = 0.0
    plan: np.ndarray | None = None
    n_solves: int = 1
    timed_out: bool = False
    n_non_finite: int = 0
    tracked_params: tuple[np.ndarray, ...] = ()
    carried: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def stats(self) -> dict:
        """What a run records of each solve: ``solve_time``, ``cost``, ``success``,
        ``status``, ``n_evals``, ``n_solves``."""
        return {
            "solve_time": self.solve_time,
            "cost": self.cost,
            "success": self.success,
            "status": self.status,
            "n_evals": self.n_evals,
            "n_solves": self.n_solves,
        }


class Controller(ABC):
    """Discrete-time controller for a plant with ``n_u`` inputs and ``n_y`` outputs.

    What a wrapper (:class:`ControllerWrapper`) may ask of the controller it
    wraps is this interface and nothing else: the attributes below, the hooks
    (:meth:`reset`, :meth:`observe`, :meth:`solve`, :meth:`commit`),
    :meth:`model_params`, :meth:`diagnostics`, :meth:`events` and :meth:`build`.

    Contract: :meth:`solve` changes no state (calling it twice with the same
    arguments gives the same answer); whatever a plan changes travels in the
    :class:`Solution` and is adopted by :meth:`commit`. :meth:`solve` and
    :meth:`observe` before :meth:`reset` raise RuntimeError. Constructors only
    store and check their arguments; compiling happens in :meth:`build`, which
    :meth:`reset` calls when needed.

    Attributes
    ----------
    preview : int
        Future reference samples the controller uses: ``ref`` passed to
        :meth:`step` has shape ``(preview + 1, n_y)``, row i being r(k + i).
    reference_velocities : bool
        Whether the controller tracks reference velocities too: ``ref`` then
        has shape ``(preview + 1, 2 n_y)``, the angles (rad) and then their
        time derivatives (rad/s).
    tool_frame : str or None
        The frame whose position the controller tracks (an end-effector
        reference): ``ref`` then has 3 more columns, the frame's reference
        position (m), after the angles' (the rest posture). None: joint angles.
    dt : float or None
        Sampling period in s (None if the controller does not know it).
    predictor : Predictor or None
        The prediction model ``x_next = f(x, u, p)`` the controller plans with,
        None for controllers without one.
    output_index : tuple of int or None
        Indices of the controlled outputs in the state, None if unknown.
    time_budget : float or None
        Wall time per control step, s: :meth:`step` gives :meth:`solve` the
        deadline ``time_budget`` s after the step began; None: no limit.
    input_delay : int
        Samples by which the plant gets the input late, which the controller
        plans for (0: none; the loop must then apply it late: :class:`InputDelay`).
    limits_ : tuple of ndarray (n_y,) or None
        Soft bounds the controller keeps on its outputs (lower, upper in rad,
        speed in rad/s; inf where none), None: none.
    """

    preview: int = 0
    input_delay: int = 0
    limits_: tuple | None = None
    reference_velocities: bool = False
    tool_frame: str | None = None
    dt: float | None = None
    predictor: Predictor | None = None
    output_index: tuple[int, ...] | None = None
    time_budget: float | None = None

    def build(self) -> Controller:  # noqa: B027 - optional hook
        """Compile what the controller needs (idempotent); return ``self``."""
        return self

    @abstractmethod
    def reset(self, x0, u0=None) -> None:
        """Start a new run from state x0 (n_x,) with previous input u0 (n_u,), default zeros."""

    def observe(self, x) -> None:  # noqa: B027 - optional hook
        """Take the measured state x (n_x,) at the start of a step."""

    def observe_readings(self, y) -> None:  # noqa: B027 - optional hook
        """Take the sensors' readings y (n_y,) behind the state that :meth:`observe`
        gets next, when a state estimator stands between them
        (:class:`~toolbox.controllers.estimated.Estimated` calls it)."""

    @abstractmethod
    def solve(self, x, ref, params, warm_plan=None, deadline=None) -> Solution:
        """Plan the input for state x, references ref (preview + 1, n_y), model params (n_p,).

        ``warm_plan``: a previous :attr:`Solution.plan` to start from (shifted by one
        step) instead of the committed one; controllers without plans ignore it.
        ``deadline``: absolute :func:`time.perf_counter` time, s, by which to
        answer (None: ``time_budget`` from now, if any); controllers that do not
        optimize ignore it. Changes no state.
        """

    def commit(self, solution: Solution) -> np.ndarray:
        """Adopt ``solution`` and return the input (n_u,) to apply."""
        return solution.u

    @abstractmethod
    def model_params(self) -> np.ndarray:
        """Model parameters (n_p,) the controller plans with by default."""

    def diagnostics(self) -> dict[str, float | np.ndarray]:
        """Values to record after each step (for example identified gains)."""
        return {}

    def events(self) -> list[dict]:
        """Events raised so far in this run (for example fault alarms with their time)."""
        return []

    def deadline(self, start: float | None = None) -> float | None:
        """``start`` (default: now, :func:`time.perf_counter`) plus :attr:`time_budget`, or None."""
        if self.time_budget is None:
            return None
        return (time.perf_counter() if start is None else start) + self.time_budget

    def step(self, x, ref) -> tuple[np.ndarray, Solution]:
        """One control step: observe, solve with :meth:`model_params` by the deadline, commit."""
        deadline = self.deadline()
        self.observe(x)
        solution = self.solve(x, ref, self.model_params(), deadline=deadline)
        return self.commit(solution), solution

    @property
    def unwrapped(self) -> Controller:
        """The innermost controller."""
        return self


class ControllerWrapper(Controller):
    """Holds an inner controller and forwards every hook it does not override.

    Subclasses override one or two hooks and call ``self.inner`` for the rest;
    they use only the documented :class:`Controller` interface of the inner
    controller (its attributes ``preview``, ``reference_velocities``, ``tool_frame``, ``dt``,
    ``predictor``, ``output_index`` and ``time_budget`` are forwarded here). The wrapper prints
    as ``Name<Inner>``.
    """

    def __init__(self, inner: Controller):
        if not isinstance(inner, Controller):
            raise TypeError(f"inner must be a Controller, got {type(inner).__name__}")
        self.inner = inner

    @property
    def preview(self) -> int:
        return self.inner.preview

    @property
    def reference_velocities(self) -> bool:
        return self.inner.reference_velocities

    @property
    def tool_frame(self) -> str | None:
        return self.inner.tool_frame

    @property
    def dt(self) -> float | None:
        return self.inner.dt

    @property
    def predictor(self) -> Predictor | None:
        return self.inner.predictor

    @property
    def output_index(self) -> tuple[int, ...] | None:
        return self.inner.output_index

    @property
    def time_budget(self) -> float | None:
        return self.inner.time_budget

    def build(self) -> ControllerWrapper:
        self.inner.build()
        return self

    def reset(self, x0, u0=None) -> None:
        self.inner.reset(x0, u0)

    def observe(self, x) -> None:
        self.inner.observe(x)

    def observe_readings(self, y) -> None:
        self.inner.observe_readings(y)

    def solve(self, x, ref, params, warm_plan=None, deadline=None) -> Solution:
        return self.inner.solve(x, ref, params, warm_plan, deadline)

    def commit(self, solution: Solution) -> np.ndarray:
        return self.inner.commit(solution)

    def model_params(self) -> np.ndarray:
        return self.inner.model_params()

    def diagnostics(self) -> dict[str, float | np.ndarray]:
        return self.inner.diagnostics()

    def events(self) -> list[dict]:
        return self.inner.events()

    @property
    def unwrapped(self) -> Controller:
        return self.inner.unwrapped

    def __repr__(self) -> str:
        return f"{type(self).__name__}<{self.inner!r}>"


def layers(controller: Controller) -> list[Controller]:
    """The stack from the outermost wrapper to the innermost controller."""
    stack = [controller]
    while isinstance(stack[-1], ControllerWrapper):
        stack.append(stack[-1].inner)
    return stack


class NonFiniteLog:
    """Non-finite numbers a component meets: counted per step, one event per run of steps.

    :meth:`flag` adds to the current step's :attr:`count` and, unless the same kind was
    flagged at the step before, appends ``{"type": "non_finite", "what": what, "time": s,
    **info}`` to ``events`` (the owner's list, so that its events stay in time order).

    Parameters
    ----------
    events : list of dict
        Where the events go.
    """

    def __init__(self, events: list[dict]):
        self.events = events
        self.count = 0
        self._last: dict[str, int] = {}  # kind -> last step it was flagged at

    def new_step(self) -> None:
        """Start a step: its count is 0."""
        self.count = 0

    def flag(self, what: str, step: int, time_s: float, count: int = 1, **info) -> None:
        """Count ``count`` non-finite events of kind ``what`` at ``step`` (time ``time_s``,
        s); record the first step of a run of them."""
        self.count += count
        if self._last.get(what, -2) < step - 1:
            event = {"type": "non_finite", "what": what, "time": round(time_s, 9), **info}
            self.events.append(event)
        self._last[what] = step
