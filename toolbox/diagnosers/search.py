"""The paper's gain search as a diagnoser: candidate models replayed over the measured past.

Each sample, the last ``n_samples`` applied inputs are replayed from the
state measured ``n_samples`` ago through 1 + 2 n_a models: the current
gains g0, and for each identified actuator g0 -/+ dg on that actuator
alone. The sum of squared angle errors picks a candidate; when one stays
best for ``n_consecutive`` samples, the search halves dg (g0 best) or
moves g0 there and resets dg. A fault alarm is raised when |g0 - 1| exceeds
``alarm_threshold`` for ``alarm_samples`` consecutive samples. These parameters
are declared once (:class:`SearchParameters`): the search's own settings and the
adaptive wrapper's (:class:`~toolbox.controllers.adaptive.AdaptiveSettings`) extend them.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

import casadi as ca
import numpy as np

from toolbox.config_loader import ConfigError, dump_fields, require
from toolbox.controllers.base import NonFiniteLog
from toolbox.controllers.codegen import FAST_FLAGS, compile_function
from toolbox.diagnosers.base import Diagnoser, Diagnosis
from toolbox.registry import Entry


@dataclass(frozen=True)
class SearchParameters:
    """The gain search's parameters, declared once: the search's own settings
    (:class:`SearchSettings`) and the adaptive wrapper's
    (:class:`~toolbox.controllers.adaptive.AdaptiveSettings`) extend this class.

    Attributes
    ----------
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

    n_samples: int = 20
    n_consecutive: int = 5
    step_init: float = 0.02
    gain_min: float = 0.05
    gain_max: float = 2.0
    alarm_threshold: float = 0.2
    alarm_samples: int = 20
    compile: bool = True

    def __post_init__(self):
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

    def __config_dump__(self) -> dict:
        # a subclass's keys first (type, actuators), then the search's, then the rest
        # (the adaptive wrapper's diagnoser), as the settings are written in a config
        data = dump_fields(self)
        first = [k for k in ("type", "actuators") if k in data]
        rest = [k for k in data if k not in first and k not in SEARCH_KEYS]
        return {k: data[k] for k in (*first, *SEARCH_KEYS, *rest)}


#: The names of the search's parameters (the keys of :class:`SearchParameters`).
SEARCH_KEYS = tuple(f.name for f in fields(SearchParameters))


@dataclass(frozen=True)
class SearchSettings(SearchParameters):
    """``controller.diagnoser: {type: search, ...}``: the gain search, reporting only.

    Inside an ``adaptive`` wrapper (``diagnoser: search``, its default) the
    search's parameters are the wrapper's own keys (the wrapper's settings extend
    :class:`SearchParameters` too); there the search's settings stay at their
    defaults.

    Attributes
    ----------
    actuators : tuple of int or None
        Actuators whose gain is searched; None: all of the model's.
    n_samples, n_consecutive, step_init, gain_min, gain_max, alarm_threshold, alarm_samples, compile
        The search's parameters (:class:`SearchParameters`).
    """

    actuators: tuple[int, ...] | None = None


class GainSearch(Diagnoser):
    """The paper's gain search on a controller's prediction model.

    Parameters
    ----------
    controller : Controller
        Gives ``predictor``, ``output_index``, ``dt`` and ``model_params()`` (the
        base parameters the gains multiply).
    settings : SearchParameters with ``actuators``
        The search's parameters and the actuators searched (given): a
        :class:`SearchSettings` or the adaptive wrapper's settings.
    """

    def __init__(self, controller, settings):
        if controller.predictor is None or controller.output_index is None:
            raise ValueError(
                f"the gain search needs a controller with a prediction model (predictor and "
                f"output_index), got {controller!r}"
            )
        self.controller = controller
        self.settings = settings
        n_p, self.n_u = len(controller.model_params()), controller.predictor.n_u
        if max(settings.actuators) >= self.n_u:
            raise ValueError(
                f"actuators {list(settings.actuators)} out of range for {self.n_u} model gains"
            )
        self.n_y = len(controller.output_index)
        f = controller.predictor
        self._dt = f.dt if controller.dt is None else controller.dt  # s per sample
        n, n_a = settings.n_samples, len(settings.actuators)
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

    def build(self) -> GainSearch:
        """Build the (compiled) replay of the candidate models (idempotent)."""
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
        f, s = self.controller.predictor, self.settings
        n, actuators = s.n_samples, list(s.actuators)
        n_models = 1 + 2 * len(actuators)
        idx = list(self.controller.output_index)
        x0 = ca.SX.sym("x0", f.n_x)
        inputs = ca.SX.sym("U", f.n_u, n)
        measured = ca.SX.sym("Y", len(idx), n)
        p = ca.SX.sym("p", f.n_p)
        x, sse = x0, 0
        if f.disturbance_index:  # offset: disturbance_observer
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
        self._non_finite = NonFiniteLog(self._events)  # non-finite replays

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

    # -- diagnoser interface ------------------------------------------------------
    def reset(self, x0) -> None:
        self.build()
        self.reset_search()

    def update(self, t, y, x_hat, u_applied) -> Diagnosis:
        """Append u(k - 1) and x_hat(k) to the history, search once it is full, check the alarm."""
        if u_applied is not None:
            self._u_hist[:-1] = self._u_hist[1:]
            self._u_hist[-1] = u_applied
            self._n_inputs = min(self._n_inputs + 1, self.settings.n_samples)
        self._non_finite.new_step()
        self._x_hist[:-1] = self._x_hist[1:]
        self._x_hist[-1] = x_hat
        if self._n_inputs == self.settings.n_samples:
            self._update_search()
        self._check_alarm()
        self._k += 1
        return self.diagnosis()

    def diagnosis(self) -> Diagnosis:
        """Gains of the identified actuators (1 elsewhere), |g - 1| as residual, the alarms."""
        out = Diagnosis.healthy(self.n_u, self.n_y)
        actuators = list(self.settings.actuators)
        out.effectiveness[actuators] = self.gains
        out.residual[actuators] = np.abs(self.gains - 1)
        out.alarm[actuators] = self._alarmed
        return out

    def events(self) -> list[dict]:
        return list(self._events)

    def diagnostics(self) -> dict:
        """``non_finite``: this step's non-finite replays (0 or 1)."""
        return {"non_finite": self._non_finite.count}

    # -- search ------------------------------------------------------------------
    def _update_search(self) -> None:
        s = self.settings
        sse = self._replay(self.controller.model_params())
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
        candidates = [int(j) for j in np.flatnonzero(~np.isfinite(sse))]
        self._non_finite.flag("gain_search", self._k, self._k * self._dt, candidates=candidates)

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


def build(settings: SearchSettings, plant, controller) -> GainSearch:
    """Diagnoser factory of the registry (``controller.diagnoser: search``)."""
    if controller is None:
        raise ConfigError("type", "the gain search needs the controller's prediction model")
    if settings.actuators is None:
        settings = replace(settings, actuators=tuple(range(controller.predictor.n_u)))
    return GainSearch(controller, settings)


ENTRY = Entry(build, SearchSettings)
"""Registered as diagnoser ``search`` (entry point in setup.cfg)."""
