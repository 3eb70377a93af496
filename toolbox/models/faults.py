"""Actuator faults: loss of effectiveness of one actuator from a given time on.

A fault (any registered ``faults`` entry) is a frozen dataclass with
``effectiveness(t, n_u) -> ndarray (n_u,)``, the factor it applies to each
actuator at time t, and ``check(plant)``, which raises ConfigError (key relative
to the fault, e.g. ``actuator``) if it does not fit the plant.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from toolbox.config_loader import ConfigError
from toolbox.registry import Entry


@dataclass(frozen=True)
class ActuatorFault:
    """The torque reaching joint ``actuator`` is multiplied by ``gain`` from ``start_time`` on.

    Attributes
    ----------
    actuator : int
        Index of the input (0 is tau1).
    gain : float
        Remaining effectiveness, >= 0 (0.5 is a 50 % loss).
    start_time : float
        Time in s at which the fault appears; it then stays.
    """

    actuator: int = 0
    gain: float = 0.5
    start_time: float = 8.0

    def __post_init__(self):
        if not isinstance(self.actuator, int) or self.actuator < 0:
            raise ValueError(f"actuator must be an integer >= 0, got {self.actuator!r}")
        if not self.gain >= 0:
            raise ValueError(f"gain must be >= 0, got {self.gain!r}")
        if not self.start_time >= 0:
            raise ValueError(f"start_time must be >= 0 s, got {self.start_time!r}")

    def effectiveness(self, t: float, n_u: int) -> np.ndarray:
        """Factor on each actuator at time t, shape (n_u,).

        A small tolerance makes a fault at 8 s active at the sample computed as 7.999999... s.
        """
        gains = np.ones(n_u)
        if t >= self.start_time - 1e-9:
            gains[self.actuator] = self.gain
        return gains

    def check(self, plant) -> None:
        """ConfigError (key ``actuator``) unless the plant has that input."""
        if self.actuator >= plant.n_u:
            labels = ", ".join(plant.input_labels)
            raise ConfigError(
                "actuator", f"the plant has {plant.n_u} inputs ({labels}), got {self.actuator}"
            )


ENTRY = Entry(ActuatorFault, ActuatorFault)
"""Registered as fault ``loss`` (entry point in setup.cfg)."""


def actuator_gains(faults: Sequence, t: float, n_u: int) -> np.ndarray:
    """Product of the effectiveness of every fault at time t, per actuator, shape (n_u,)."""
    gains = np.ones(n_u)
    for fault in faults:
        gains *= fault.effectiveness(t, n_u)
    return gains
