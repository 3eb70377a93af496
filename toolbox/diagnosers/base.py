"""Diagnoser interface: fault detection, isolation and identification from the loop's signals.

Each sample k a diagnoser gets the readings y(k), the state estimate x_hat(k)
(the readings themselves when the loop has no estimator and reads the full
state) and the input the plant held during the last sample, u(k - 1) (None at
k = 0), and returns a :class:`Diagnosis`. The alarms it decides are events,
as controllers raise them: ``{"type": "fault_alarm", "actuator": i, "time": s}``,
``{"type": "sensor_alarm", "sensor": i, "time": s}`` and
``{"type": "joint_lock", "joint": i, "time": s}``.

Factories of the ``diagnosers`` role have the signature
``factory(settings, plant, controller) -> Diagnoser``: ``plant`` the plant
(its dynamics model, for a model-based observer; None when the caller has none)
and ``controller`` the controller whose model the diagnoser may replay (its
``predictor``, ``output_index``, ``dt`` and ``model_params()``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from toolbox import registry
from toolbox.config_loader import ConfigError, Tagged, to_dict


@dataclass
class Diagnosis:
    """What a diagnoser concludes after one sample.

    Attributes
    ----------
    residual : ndarray (n_u,)
        Per actuator, the fault residual in the diagnoser's unit (the torque lost,
        N m, for the momentum observer; |g - 1| for the search); NaN where not computed.
    alarm : ndarray (n_u,) of bool
        Per actuator, whether a fault alarm is raised now.
    effectiveness : ndarray (n_u,)
        Per actuator, the effectiveness g the diagnoser stands by (1: healthy); a
        controller plans with it.
    effectiveness_var : ndarray (n_u,)
        Its variance (NaN where the diagnoser gives none).
    bias : ndarray (n_u,)
        Per actuator, the estimated additive torque b, N m (0 where not estimated).
    bias_var : ndarray (n_u,)
        Its variance, N^2 m^2 (NaN where not estimated).
    sensor_alarm : ndarray (n_y,) of bool
        Per measured output, whether a sensor alarm is raised now.
    locked : ndarray (n_u,) of bool or None
        Per joint of an arm (one actuator each), whether the diagnoser finds it
        locked; None from a diagnoser that does not look for locks.
    """

    residual: np.ndarray
    alarm: np.ndarray
    effectiveness: np.ndarray
    effectiveness_var: np.ndarray
    bias: np.ndarray
    bias_var: np.ndarray
    sensor_alarm: np.ndarray
    locked: np.ndarray | None = None

    @classmethod
    def healthy(cls, n_u: int, n_y: int) -> Diagnosis:
        """No residual, no alarm, every gain 1 with unknown variance."""
        nan = np.full(n_u, np.nan)
        return cls(
            residual=nan.copy(),
            alarm=np.zeros(n_u, bool),
            effectiveness=np.ones(n_u),
            effectiveness_var=nan.copy(),
            bias=np.zeros(n_u),
            bias_var=nan.copy(),
            sensor_alarm=np.zeros(n_y, bool),
        )


class Diagnoser(ABC):
    """Detects, isolates and identifies faults from the loop's signals, one sample at a time.

    Attributes
    ----------
    n_u : int
        Actuators it diagnoses.
    n_y : int
        Measured outputs it diagnoses.
    finds_locks : bool
        Whether its diagnoses carry the ``locked`` mask (a controller that plans with
        them then needs a model with a lock mask).
    """

    n_u: int = 0
    n_y: int = 0
    finds_locks: bool = False

    @abstractmethod
    def reset(self, x0) -> None:
        """Start a run from the known initial state x0 (n_x,): no fault, no alarm, no event."""

    @abstractmethod
    def update(self, t: float, y, x_hat, u_applied) -> Diagnosis:
        """Diagnose sample k at time t (s).

        Parameters
        ----------
        t : float
            Time of the sample, s.
        y : ndarray (n_y,)
            Readings of this sample.
        x_hat : ndarray (n_x,)
            State estimate of this sample.
        u_applied : ndarray (n_u,) or None
            Torque commanded during the last sample (None at the first), N m.
        """

    @abstractmethod
    def events(self) -> list[dict]:
        """The alarms raised since :meth:`reset`, in time order."""

    def bind(self, estimator) -> Diagnoser:
        """Meet the loop's state estimator (None without one) before the run.

        A diagnoser that reads the filter or informs it keeps it; the default
        needs none. ConfigError when it needs one that the loop does not have.
        """
        return self

    def diagnostics(self) -> dict[str, np.ndarray]:
        """Values to record after each update (per-step arrays of the result)."""
        return {}


class DiagnoserField(Tagged):
    """Config hint of a diagnoser: a registered name (``momentum``) or ``{type: name, ...}``.

    Dumps as the bare name when the settings are the defaults.
    """

    def load(self, value: Any, path: str) -> Any:
        if isinstance(value, str):
            value = {"type": value}
        return super().load(value, path)

    def dump(self, obj: Any) -> Any:
        data = to_dict(obj)
        name = self.name_of(type(obj))
        if obj == type(obj)():
            return name
        return {"type": name, **data}


DIAGNOSER = DiagnoserField(
    resolve=lambda name: registry.get("diagnosers", name),
    name_of=lambda cls: registry.name_of("diagnosers", cls),
)
"""The config hint of a diagnoser field (``Annotated[Any, DIAGNOSER]``)."""


def build_diagnoser(settings, plant, controller, key: str = "diagnoser") -> Diagnoser:
    """The registered diagnoser of ``settings`` (ConfigError at ``key`` when it does not fit)."""
    ctx = registry.BuildContext(plant=plant, inner=controller)
    try:
        return registry.build("diagnosers", settings, ctx)
    except ConfigError as err:
        raise err.within(key) from None
    except ValueError as err:
        raise ConfigError(key, str(err)) from None
