"""Adaptive decorator: online search of actuator gains on the model's input (SPEC section 6)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import casadi as ca
import numpy as np

from toolbox.config_loader import require
from toolbox.controllers.base import Controller, ControllerWrapper, Solution
from toolbox.controllers.codegen import FAST_FLAGS, compile_function


@dataclass(frozen=True)
class AdaptiveSettings:
    """Gain search and fault alarm (paper defaults).

    Attributes
    ----------
    type : {"adaptive"}
        Wrapper kind (for the ``wrappers`` list of the controller config).
    actuators : tuple of int
        Actuators whose gain is identified (0 is tau1).
    n_samples : int
        n_s: past samples replayed through the candidate models.
    n_consecutive : int
        n_c: samples a candidate must stay best before the search acts.
    step_init : float
        dg_init: initial (and reset) search step of the gain.
    gain_min, gain_max : float
        Bounds of the identified gain.
    alarm_threshold : float
        A fault alarm is raised when |gain - 1| exceeds this ...
    alarm_samples : int
        ... for this many consecutive samples.
    compile : bool
        Evaluate the replay of the candidate models through C code compiled with
        the system's compiler (cached on disk, see :mod:`toolbox.controllers.codegen`);
        CasADi's virtual machine, with a warning, when no compiler works.
    """

    type: Literal["adaptive"] = "adaptive"
    actuators: tuple[int, ...] = (0,)
    n_samples: int = 20
    n_consecutive: int = 5
    step_init: float = 0.02
    gain_min: float = 0.05
    gain_max: float = 2.0
    alarm_threshold: float = 0.2
    alarm_samples: int = 20
    compile: bool = True

    def build(self, ctx) -> Adaptive:
        """Wrapper ``adaptive`` around ``ctx.inner``."""
        return Adaptive(ctx.inner, self)

    def __post_init__(self):
        require(len(self.actuators) >= 1, "actuators", "needs at least one actuator")
        require(
            all(a >= 0 for a in self.actuators) and len(set(self.actuators)) == len(self.actuators),
            "actuators",
            f"must be distinct indices >= 0, got {list(self.actuators)}",
        )
        require(self.n_samples >= 1, "n_samples", f"must be >= 1, got {self.n_samples}")
        require(self.n_consecutive >= 1, "n_consecutive", f"must be >= 1, got {self.n_consecutive}")
        require(self.step_init > 0, "step_init", f"must be > 0, got {self.step_init}")
        require(
            0 < self.gain_min < 1 < self.gain_max,
            "gain_min",
            f"need 0 < gain_min < 1 < gain_max, got {self.gain_min} and {self.gain_max}",
        )
        require(self.alarm_threshold > 0, "alarm_threshold", "must be > 0")
        require(self.alarm_samples >= 1, "alarm_samples", "must be >= 1")


class Adaptive(ControllerWrapper):
    """Identify actuator gains by comparing candidate models with the measured past.

    Each sample, the last ``n_samples`` applied inputs are replayed from the
    state measured ``n_samples`` ago through 1 + 2 n_a models: the current
    gains g0, and for each identified actuator g0 -/+ dg on that actuator
    alone. The sum of squared angle errors picks a candidate; when one stays
    best for ``n_consecutive`` samples, the search halves dg (g0 best) or
    moves g0 there and resets dg. The inner controller plans with its own
    parameters times g0 (hook: :meth:`model_params`).

    Uses the documented members ``inner.predictor``, ``inner.output_index``,
    ``inner.dt`` and ``inner.model_params()`` (see :class:`Controller`), and the
    innermost controller's ``applied_input`` where it has one (:class:`NMPC`: the
    input the plant holds, which a one-sample input delay makes the previous one). The
    replay of the candidate models is compiled by :meth:`build` (called by
    :meth:`reset`, or on first use).
    """

    def __init__(self, inner: Controller, settings: AdaptiveSettings | None = None):
        super().__init__(inner)
        self.settings = AdaptiveSettings() if settings is None else settings
        if inner.predictor is None or inner.output_index is None:
            raise ValueError(
                f"Adaptive needs an inner controller with a prediction model (predictor and "
                f"output_index), got {inner!r}"
            )
        n_p = len(inner.model_params())
        if max(self.settings.actuators) >= n_p:
            raise ValueError(
                f"actuators {list(self.settings.actuators)} out of range for {n_p} model gains"
            )
        self._n_p = n_p
        self._dt = inner.predictor.dt if inner.dt is None else inner.dt  # s per sample
        n, n_a = self.settings.n_samples, len(self.settings.actuators)
        f = inner.predictor
        self._x_hist = np.zeros((n + 1, f.n_x))  # rows: x(k - n) ... x(k)
        self._u_hist = np.zeros((n, f.n_u))  # rows: u(k - n) ... u(k - 1)
        self._search_args = [
            self._x_hist,
            self._u_hist,
            np.zeros(n_p),
            np.zeros(n_a),
            np.zeros(n_a),
        ]
        self._sse_out = np.zeros(1 + 2 * n_a)
        self.replay_function_: ca.Function | None = None
        self.reset_search()

    def build(self) -> Adaptive:
        """Build the inner controller and the (compiled) replay of the candidate models."""
        self.inner.build()
        if self.replay_function_ is None:
            replay = self._build_replay()
            if self.settings.compile:
                replay = compile_function(replay, flags=FAST_FLAGS)
            # one buffered call per sample on preallocated arrays (docs/performance.md)
            self._replay_buffer, self._replay_eval = replay.buffer()
            for i, arg in enumerate(self._search_args):  # row-major (n, m) is CasADi's (m, n)
                self._replay_buffer.set_arg(i, memoryview(arg.reshape(-1)))
            self._replay_buffer.set_res(0, memoryview(self._sse_out))
            self.replay_function_ = replay
        return self

    # -- replay model --------------------------------------------------------
    def _build_replay(self) -> ca.Function:
        """SSE of angle predictions per candidate: (X, U, base, gains, dg) -> (1, 1 + 2 n_a).

        X (n_x, n + 1) holds the states x(k - n) ... x(k), U (n_u, n) the inputs
        applied in between; the candidates are those of :meth:`candidates`, built
        inside the function, and replayed from x(k - n) by a mapped predictor.
        """
        f, s = self.inner.predictor, self.settings
        n, actuators = s.n_samples, list(s.actuators)
        n_models = 1 + 2 * len(actuators)
        idx = list(self.inner.output_index)
        x0 = ca.SX.sym("x0", f.n_x)
        inputs = ca.SX.sym("U", f.n_u, n)
        measured = ca.SX.sym("Y", len(idx), n)
        p = ca.SX.sym("p", f.n_p)
        x, sse = x0, 0
        if hasattr(f, "disturbance_index"):  # offset: disturbance_observer
            # replay with d = 0, as the paper's search on the plant's model: a d estimated
            # after the fault would explain the fault away and hide it from the search
            x = ca.vertcat(*[0 if i in f.disturbance_index else x0[i] for i in range(f.n_x)])
        for k in range(n):
            x = f.function(x, inputs[:, k], p)
            sse += ca.sumsqr(x[idx] - measured[:, k])
        one = ca.Function("replay_sse", [x0, inputs, measured, p], [sse])

        states = ca.MX.sym("X", f.n_x, n + 1)
        applied = ca.MX.sym("U", f.n_u, n)
        base = ca.MX.sym("base", f.n_p)
        gains = ca.MX.sym("gains", len(actuators))
        steps = ca.MX.sym("dg", len(actuators))
        scale = ca.MX.ones(f.n_p)
        for i, a in enumerate(actuators):
            scale[a] = gains[i]
        current = base * scale
        columns = [current]
        for i, a in enumerate(actuators):
            for sign in (-1, 1):
                gain = ca.fmin(ca.fmax(gains[i] + sign * steps[i], s.gain_min), s.gain_max)
                column = ca.MX(current)
                column[a] = base[a] * gain
                columns.append(column)
        sse_all = one.map(n_models)(
            ca.repmat(states[:, 0], 1, n_models),
            ca.repmat(applied, 1, n_models),
            ca.repmat(states[idx, 1:], 1, n_models),
            ca.horzcat(*columns),
        )
        return ca.Function(
            "adaptive_replay", [states, applied, base, gains, steps], [sse_all],
            ["X", "U", "base", "gains", "dg"], ["sse"],
        )  # fmt: skip

    # -- search state ----------------------------------------------------------
    def reset_search(self) -> None:
        """Gains back to 1, search steps to step_init, history and alarms cleared."""
        s = self.settings
        self.gains = np.ones(len(s.actuators))
        self._dg = np.full(len(s.actuators), s.step_init)
        self._best = np.zeros(len(s.actuators), int)
        self._count = np.zeros(len(s.actuators), int)
        self._n_inputs = 0  # inputs held in _u_hist (up to n); _x_hist then holds n + 1 states
        self._x_hist[:] = 0.0
        self._u_hist[:] = 0.0
        self._beyond = np.zeros(len(s.actuators), int)
        self._alarmed = np.zeros(len(s.actuators), bool)
        self._events: list[dict] = []
        self._k = 0
        self._non_finite = 0  # non-finite replays in the current step
        self._last_non_finite = -2  # step of the last one

    def candidates(self, base) -> np.ndarray:
        """Parameter vectors to compare, shape (n_p, 1 + 2 n_a): g0, then g0 -/+ dg per actuator."""
        s = self.settings
        base = np.asarray(base, float)
        actuators = list(s.actuators)
        current = base.copy()
        current[actuators] *= self.gains
        columns = np.repeat(current[:, None], 1 + 2 * len(actuators), axis=1)
        steps = np.clip(
            np.stack([self.gains - self._dg, self.gains + self._dg], axis=1), s.gain_min, s.gain_max
        )  # (n_a, 2)
        for i, a in enumerate(actuators):
            columns[a, 1 + 2 * i : 3 + 2 * i] = base[a] * steps[i]
        return columns

    def _gain_clip(self, g):
        return float(np.clip(g, self.settings.gain_min, self.settings.gain_max))

    # -- hooks -----------------------------------------------------------------
    def reset(self, x0, u0=None) -> None:
        self.build()
        self.reset_search()
        self.inner.reset(x0, u0)

    def observe(self, x) -> None:
        self._non_finite = 0
        self._x_hist[:-1] = self._x_hist[1:]
        self._x_hist[-1] = x
        if self._n_inputs == self.settings.n_samples:
            self._update_search()
        self._check_alarm()
        self._k += 1
        self.inner.observe(x)

    def model_params(self) -> np.ndarray:
        params = np.asarray(self.inner.model_params(), float).copy()
        params[list(self.settings.actuators)] *= self.gains
        return params

    def commit(self, solution: Solution) -> np.ndarray:
        u = self.inner.commit(solution)
        self._u_hist[:-1] = self._u_hist[1:]
        # what the plant holds in this sample: u, or with the NMPC's input delay the one before
        self._u_hist[-1] = getattr(self.unwrapped, "applied_input", u)
        self._n_inputs = min(self._n_inputs + 1, self.settings.n_samples)
        return u

    def diagnostics(self) -> dict:
        """The inner diagnostics, ``gain_hat`` (n_p,): identified gains, NaN elsewhere, and
        ``non_finite``: the inner count plus this step's non-finite replays (0 or 1)."""
        gain_hat = np.full(self._n_p, np.nan)
        gain_hat[list(self.settings.actuators)] = self.gains
        inner = self.inner.diagnostics()
        non_finite = inner.get("non_finite", 0) + self._non_finite
        return {**inner, "gain_hat": gain_hat, "non_finite": non_finite}

    def events(self) -> list[dict]:
        return self.inner.events() + list(self._events)

    # -- search ------------------------------------------------------------------
    def _update_search(self) -> None:
        s = self.settings
        sse = self._replay(self.inner.model_params())
        finite = np.isfinite(sse)
        if not finite.all():
            self._flag_non_finite(sse)
        for i in range(len(s.actuators)):
            # compare g0 (column 0) with this actuator's two neighbours; a non-finite
            # error is never best, and with none finite the search waits
            columns = [0, 1 + 2 * i, 2 + 2 * i]
            if not finite[columns].any():
                self._count[i] = 0
                continue
            local = np.where(finite[columns], sse[columns], np.inf)
            best = int(np.argmin(local))
            self._count[i] = self._count[i] + 1 if best == self._best[i] else 1
            self._best[i] = best
            if self._count[i] < s.n_consecutive:
                continue
            if best == 0:
                self._dg[i] /= 2
            else:
                self.gains[i] = self._gain_clip(
                    self.gains[i] + (-1 if best == 1 else 1) * self._dg[i]
                )
                self._dg[i] = s.step_init
            self._count[i] = 0

    def _flag_non_finite(self, sse: np.ndarray) -> None:
        """Count a replay with non-finite errors; record the first of a run of them."""
        self._non_finite += 1
        if self._last_non_finite < self._k - 1:
            self._events.append(
                {
                    "type": "non_finite",
                    "what": "gain_search",
                    "time": round(self._k * self._dt, 9),
                    "candidates": [int(j) for j in np.flatnonzero(~np.isfinite(sse))],
                }
            )
        self._last_non_finite = self._k

    def _replay(self, base) -> np.ndarray:
        """SSE per candidate (columns of :meth:`candidates`) over the held history."""
        if self.replay_function_ is None:
            self.build()
        _, _, base_arg, gains_arg, dg_arg = self._search_args
        base_arg[:] = base
        gains_arg[:] = self.gains
        dg_arg[:] = self._dg
        self._replay_eval()
        return self._sse_out.copy()

    def _check_alarm(self) -> None:
        s = self.settings
        beyond = np.abs(self.gains - 1) > s.alarm_threshold
        self._beyond = np.where(beyond, self._beyond + 1, 0)
        for i, a in enumerate(s.actuators):
            if self._beyond[i] >= s.alarm_samples and not self._alarmed[i]:
                self._alarmed[i] = True
                self._events.append(
                    {
                        "type": "fault_alarm",
                        "actuator": int(a),
                        "time": round(self._k * self._dt, 9),
                        "gain": float(self.gains[i]),
                    }
                )
            if not beyond[i]:
                self._alarmed[i] = False
