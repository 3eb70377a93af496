"""Adaptive decorator: plan with the actuator gains a diagnoser identifies (paper, section 6)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, Literal

import numpy as np

from toolbox import registry
from toolbox.config_loader import ConfigError, require
from toolbox.controllers.base import Controller, ControllerWrapper, Solution, layers
from toolbox.diagnosers.base import DIAGNOSER, Diagnoser, build_diagnoser
from toolbox.diagnosers.search import SEARCH_KEYS, GainSearch, SearchParameters, SearchSettings


@dataclass(frozen=True)
class AdaptiveSettings(SearchParameters):
    """The diagnoser whose gains the controller plans with; the gain search's parameters.

    Attributes
    ----------
    type : {"adaptive"}
        Wrapper kind (for the ``wrappers`` list of the controller config).
    actuators : tuple of int
        Actuators whose gain is identified (0 is tau1).
    n_samples, n_consecutive, step_init, gain_min, gain_max, alarm_threshold, alarm_samples, compile
        The gain search's parameters (:class:`~toolbox.diagnosers.search.SearchParameters`),
        given beside ``type: adaptive``; they apply to the ``search`` diagnoser only.
    diagnoser : diagnoser settings
        ``search`` (the paper's gain search with the parameters above, the
        default), ``momentum`` or ``{type: momentum, ...}`` (the generalized-momentum
        observer, :mod:`toolbox.diagnosers.momentum`), or another registered
        diagnoser. A ``search`` here takes no keys of its own: its parameters and
        actuators are the wrapper's.
    """

    type: Literal["adaptive"] = "adaptive"
    actuators: tuple[int, ...] = (0,)
    diagnoser: Annotated[Any, DIAGNOSER] = SearchSettings()

    def build(self, ctx) -> Adaptive:
        """Wrapper ``adaptive`` around ``ctx.inner``, its diagnoser on ``ctx.plant``'s model."""
        return Adaptive(ctx.inner, self, plant=ctx.plant)

    def __post_init__(self):
        super().__post_init__()
        require(len(self.actuators) >= 1, "actuators", "needs at least one actuator")
        require(
            all(a >= 0 for a in self.actuators) and len(set(self.actuators)) == len(self.actuators),
            "actuators",
            f"must be distinct indices >= 0, got {list(self.actuators)}",
        )
        if isinstance(self.diagnoser, SearchSettings):
            _check_own_search(self)
        else:
            _check_no_search_keys(self)


def _check_no_search_keys(s: AdaptiveSettings) -> None:
    """ConfigError ``<key>`` if ``s`` sets a gain-search key beside another diagnoser: the
    keys apply to ``diagnoser: search`` only, and would be silently unused."""
    default = SearchParameters()
    for key in SEARCH_KEYS:
        if getattr(s, key) != getattr(default, key):
            name = registry.name_of("diagnosers", type(s.diagnoser))
            raise ConfigError(
                key,
                f"a key of the gain search (diagnoser: search); this wrapper's diagnoser is "
                f"{name!r}: give its own settings under diagnoser",
            )


def _check_own_search(s: AdaptiveSettings) -> None:
    """ConfigError ``diagnoser.<key>`` if the search of ``s`` sets a key of its own: its
    parameters and actuators are the wrapper's (given once, beside ``type: adaptive``)."""
    default = SearchSettings()
    for key in ("actuators", *SEARCH_KEYS):
        if getattr(s.diagnoser, key) == getattr(default, key):
            continue
        if key != "actuators" and getattr(s, key) != getattr(default, key):
            message = f"given both as {key} and as diagnoser.{key}; give it once, as {key}"
        else:
            message = (
                f"the adaptive wrapper's search takes its {key} from the wrapper: give {key} "
                "beside type: adaptive, not under diagnoser"
            )
        raise ConfigError(f"diagnoser.{key}", message)


class Monitor(ControllerWrapper):
    """Run a diagnoser beside a controller and report it; the plans stay the inner's.

    Each sample :meth:`observe` gives the diagnoser the state estimate, the
    readings it was made from (from :meth:`observe_readings`; without an
    estimator, the state's outputs) and the input the plant held during the last
    sample (the innermost
    controller's ``applied_input`` where it has one, :class:`NMPC`: with a
    one-sample input delay the previous one). Its events and diagnostics join
    the inner controller's. Built for ``controller.diagnoser`` in a config.

    Parameters
    ----------
    inner : Controller
    diagnoser : Diagnoser
    """

    def __init__(self, inner: Controller, diagnoser: Diagnoser):
        super().__init__(inner)
        self.diagnoser = diagnoser
        dt = inner.dt if inner.dt is not None else getattr(inner.predictor, "dt", None)
        if dt is None:
            raise ValueError(f"a diagnoser needs the sampling period of {inner!r}")
        self._dt = dt  # s per sample
        self._k = 0
        self._applied = None
        self._readings = None  # this sample's, from observe_readings

    def reset(self, x0, u0=None) -> None:
        self.build()
        self.diagnoser.reset(np.asarray(x0, float))
        self._k = 0
        self._applied = None
        self._readings = None
        self.inner.reset(x0, u0)

    def observe_readings(self, y) -> None:
        self._readings = np.asarray(y, float).copy()
        self.inner.observe_readings(y)

    def observe(self, x) -> None:
        x = np.asarray(x, float)
        y, self._readings = self._readings, None
        if y is None:  # no estimator in front: the readings are the state's outputs
            index = self.inner.output_index
            y = x if index is None else x[list(index)]
        self.diagnosed(self.diagnoser.update(self._k * self._dt, y, x, self._applied))
        self._k += 1
        self.inner.observe(x)

    def diagnosed(self, diagnosis) -> None:  # noqa: B027 - optional hook
        """Take this sample's :class:`~toolbox.diagnosers.base.Diagnosis` (a monitor: nothing)."""

    def commit(self, solution: Solution) -> np.ndarray:
        u = self.inner.commit(solution)
        # what the plant holds in this sample: u, or with the NMPC's input delay the one before
        self._applied = np.array(getattr(self.unwrapped, "applied_input", u), float)
        return u

    def diagnostics(self) -> dict:
        """The inner diagnostics and the diagnoser's; ``non_finite`` sums both."""
        inner = self.inner.diagnostics()
        own = self.diagnoser.diagnostics()
        non_finite = inner.get("non_finite", 0) + own.get("non_finite", 0)
        return {**inner, **own, "non_finite": non_finite}

    def events(self) -> list[dict]:
        return self.inner.events() + self.diagnoser.events()


class Adaptive(Monitor):
    """Plan with the effectiveness a diagnoser identifies, and raise its alarms.

    The diagnoser is fed as by :class:`Monitor`; the inner controller plans with
    its own parameters times the diagnosed effectiveness of ``actuators``, plus their
    diagnosed biases in a model with input biases, and with the joints it finds locked
    held in a model with a lock mask (hook: :meth:`model_params`). The default
    diagnoser is the paper's gain search (:class:`~toolbox.diagnosers.search.GainSearch`)
    on the inner controller's prediction model.

    Parameters
    ----------
    inner : Controller
        Needs ``predictor`` and ``output_index`` (see :class:`Controller`).
    settings : AdaptiveSettings, optional
    plant : Plant, optional
        The plant, for a model-based diagnoser (``momentum``).
    diagnoser : Diagnoser, optional
        A diagnoser built already (then ``settings.diagnoser`` is not used).
    """

    def __init__(
        self,
        inner: Controller,
        settings: AdaptiveSettings | None = None,
        plant=None,
        diagnoser: Diagnoser | None = None,
    ):
        s = AdaptiveSettings() if settings is None else settings
        if inner.predictor is None or inner.output_index is None:
            raise ValueError(
                f"Adaptive needs an inner controller with a prediction model (predictor and "
                f"output_index), got {inner!r}"
            )
        n_gains = inner.predictor.n_u
        if max(s.actuators) >= n_gains:
            raise ValueError(
                f"actuators {list(s.actuators)} out of range for {n_gains} model gains"
            )
        if diagnoser is None:
            if isinstance(s.diagnoser, SearchSettings):  # its parameters are the wrapper's
                diagnoser = GainSearch(inner, s)
            else:
                diagnoser = build_diagnoser(s.diagnoser, plant, inner)
        if diagnoser.n_u != n_gains:
            raise ConfigError(
                "diagnoser", f"diagnoses {diagnoser.n_u} actuators, the model has {n_gains}"
            )
        if diagnoser.finds_locks:
            inner.predictor.part("free", key="diagnoser")  # a model that can lock joints
        super().__init__(inner, diagnoser)
        self.settings = s
        self._n_gains = n_gains
        self.gains = np.ones(len(s.actuators))
        self.biases = np.zeros(len(s.actuators))
        self.locked = np.zeros(n_gains, bool)

    def build(self) -> Adaptive:
        """Build the inner controller and the diagnoser (the search compiles its replay)."""
        self.inner.build()
        if isinstance(self.diagnoser, GainSearch):
            self.diagnoser.build()
        return self

    def reset(self, x0, u0=None) -> None:
        self.gains = np.ones(len(self.settings.actuators))
        self.biases = np.zeros(len(self.settings.actuators))
        self.locked = np.zeros(self._n_gains, bool)
        super().reset(x0, u0)

    def diagnosed(self, diagnosis) -> None:
        actuators = list(self.settings.actuators)
        self.gains = diagnosis.effectiveness[actuators].copy()
        self.biases = np.where(diagnosis.alarm[actuators], diagnosis.bias[actuators], 0.0)
        if diagnosis.locked is not None:
            self.locked = np.asarray(diagnosis.locked, bool).copy()

    def model_params(self) -> np.ndarray:
        """The inner parameters with the diagnosed gains of ``actuators``, in a model with
        input biases their estimated biases where an alarm is raised (added, N m), and,
        from a diagnoser that finds locks, the locked joints held (``free`` 0)."""
        params = np.asarray(self.inner.model_params(), float).copy()
        parts = self.inner.predictor.parameters
        gains = params[parts["gain"]]
        gains[list(self.settings.actuators)] *= self.gains
        if "bias" in parts:
            params[parts["bias"]][list(self.settings.actuators)] += self.biases
        if self.locked.any():
            params[parts["free"]][self.locked] = 0.0
        return params

    def diagnostics(self) -> dict:
        """:meth:`Monitor.diagnostics`, ``gain_hat`` (n_u,): the gains planned with, NaN
        off ``actuators``, and with a diagnoser that finds locks ``lock_hat`` (n_u,): 1
        where a joint is planned locked."""
        gain_hat = np.full(self._n_gains, np.nan)
        gain_hat[list(self.settings.actuators)] = self.gains
        out = {**super().diagnostics(), "gain_hat": gain_hat}
        if self.diagnoser.finds_locks:
            out["lock_hat"] = self.locked.astype(float)
        return out


def bind_diagnosers(controller: Controller, estimator) -> None:
    """Give the loop's estimator to every diagnoser of the stack (:meth:`Diagnoser.bind`):
    ``ekf`` and ``sensor`` read the EKF, ``momentum`` informs one with gain states.

    ConfigError when such a diagnoser finds no EKF (with gain states, for ``ekf``).
    """
    for layer in layers(controller):
        if isinstance(layer, Monitor):
            layer.diagnoser.bind(estimator)
