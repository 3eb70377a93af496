"""Actuator faults: loss of effectiveness of one actuator from a given time on."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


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


def actuator_gains(faults: Sequence[ActuatorFault], t: float, n_u: int) -> np.ndarray:
    """Product of the gains of every fault active at time t, per actuator, shape (n_u,).

    A small tolerance makes a fault at 8 s active at the sample computed as 7.999999... s.
    """
    gains = np.ones(n_u)
    for fault in faults:
        if t >= fault.start_time - 1e-9:
            gains[fault.actuator] *= fault.gain
    return gains
