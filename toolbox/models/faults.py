"""Actuator faults: what reaches a joint when its actuator is faulty.

Every actuator fault acts on one input, ``actuator``, while it is active
(``start_time <= t < end_time``, ``end_time`` None: for good), in the affine form

    delivered = factor(t) * command + offset(t, held)

with ``held`` the torque this fault let through during the previous sample
(N m; 0 before the first sample), which is how a stuck actuator remembers its
torque at onset. The plant chains its faults in config order, each acting on
what the previous ones delivered, and keeps ``held`` per fault
(:func:`deliver`). ``factor(t)`` is also the *true effectiveness* the plant
reports (:func:`actuator_gains`, recorded in ``Result.actuator_gains`` and
compared with the adaptive wrapper's identification):

========  ===========================================  =================  ===============
type      settings                                     factor (effect.)   offset, N m
========  ===========================================  =================  ===============
loss      actuator, gain, start_time, end_time         ``gain``           0
drift     actuator, gain, start_time, duration, end    1 -> ``gain``      0
stuck     actuator, start_time, end_time               0                  torque at onset
float     actuator, start_time, end_time               0                  0
bias      actuator, torque, start_time, end_time       1                  ``torque``
========  ===========================================  =================  ===============

Each is a frozen dataclass registered under its type name (entry points in
setup.cfg), and has ``check(plant)``, which raises ConfigError (key relative to
the fault, e.g. ``actuator``) if it does not fit the plant. A fault that is
not an :class:`ActuatorFaultBase` (a sensor fault) is checked but not applied
here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from toolbox.config_loader import ConfigError

#: A fault at 8 s is active at the sample computed as 7.999999... s.
_EPS = 1e-9


class ActuatorFaultBase:
    """Shared behaviour of the actuator faults (subclasses are frozen dataclasses).

    Subclasses have the fields ``actuator`` (int), ``start_time`` and
    ``end_time`` (s, None: permanent) and override :meth:`_factor` and
    :meth:`_offset`, their values while active.
    """

    actuator: int
    start_time: float
    end_time: float | None

    def active(self, t: float) -> bool:
        """Whether the fault acts at time t (s)."""
        end = np.inf if self.end_time is None else self.end_time
        return self.start_time - _EPS <= t < end - _EPS

    def factor(self, t: float) -> float:
        """Factor on the command at time t (1 when inactive); the true effectiveness."""
        return self._factor(t) if self.active(t) else 1.0

    def offset(self, t: float, held: float) -> float:
        """Torque added at time t (0 when inactive), N m; ``held``: see the module docstring."""
        return self._offset(t, held) if self.active(t) else 0.0

    def check(self, plant) -> None:
        """ConfigError (key ``actuator``) unless the plant has that input."""
        if self.actuator >= plant.n_u:
            labels = ", ".join(plant.input_labels)
            raise ConfigError(
                "actuator", f"the plant has {plant.n_u} inputs ({labels}), got {self.actuator}"
            )

    def _factor(self, t: float) -> float:
        return 1.0

    def _offset(self, t: float, held: float) -> float:
        return 0.0

    def _validate(self) -> None:
        if not isinstance(self.actuator, int) or isinstance(self.actuator, bool):
            raise ValueError(f"actuator must be an integer >= 0, got {self.actuator!r}")
        if self.actuator < 0:
            raise ValueError(f"actuator must be an integer >= 0, got {self.actuator!r}")
        if not self.start_time >= 0:
            raise ValueError(f"start_time must be >= 0 s, got {self.start_time!r}")
        if self.end_time is not None and not self.end_time > self.start_time:
            raise ValueError(
                f"end_time must be > start_time ({self.start_time} s) or null, "
                f"got {self.end_time!r}"
            )

    def __config_dump__(self) -> dict:
        # a permanent fault is written without end_time (the configs before it existed)
        data = {name: getattr(self, name) for name in self.__dataclass_fields__}
        if data.get("end_time") is None:
            data.pop("end_time", None)
        return data


@dataclass(frozen=True)
class ActuatorFault(ActuatorFaultBase):
    """Loss of effectiveness: the torque reaching joint ``actuator`` is multiplied by ``gain``.

    Attributes
    ----------
    actuator : int
        Index of the input (0 is tau1).
    gain : float
        Remaining effectiveness, >= 0 (0.5 is a 50 % loss).
    start_time : float
        Time in s at which the fault appears.
    end_time : float or None
        Time in s at which it disappears (an intermittent fault); None: it stays.
    """

    actuator: int = 0
    gain: float = 0.5
    start_time: float = 8.0
    end_time: float | None = None

    def __post_init__(self):
        self._validate()
        if not self.gain >= 0:
            raise ValueError(f"gain must be >= 0, got {self.gain!r}")

    def _factor(self, t: float) -> float:
        return self.gain


@dataclass(frozen=True)
class DriftFault(ActuatorFaultBase):
    """Incipient loss: effectiveness ramps linearly from 1 to ``gain`` over ``duration``.

    Attributes
    ----------
    actuator : int
        Index of the input.
    gain : float
        Effectiveness at the end of the ramp, >= 0.
    start_time : float
        Start of the ramp, s.
    duration : float
        Length of the ramp, s (> 0); the effectiveness then stays at ``gain``.
    end_time : float or None
        Time at which the fault disappears, s; None: it stays.
    """

    actuator: int = 0
    gain: float = 0.5
    start_time: float = 8.0
    duration: float = 4.0
    end_time: float | None = None

    def __post_init__(self):
        self._validate()
        if not self.gain >= 0:
            raise ValueError(f"gain must be >= 0, got {self.gain!r}")
        if not self.duration > 0:
            raise ValueError(f"duration must be > 0 s, got {self.duration!r}")

    def _factor(self, t: float) -> float:
        ramp = min(1.0, max(0.0, (t - self.start_time) / self.duration))
        return 1.0 + (self.gain - 1.0) * ramp


@dataclass(frozen=True)
class StuckFault(ActuatorFaultBase):
    """Lock-in-place: the actuator holds the torque it delivered just before onset.

    The held torque is what it delivered during the last sample before
    ``start_time`` (0 if that is the first sample); commands are ignored.
    Effectiveness 0 while stuck.

    Attributes
    ----------
    actuator : int
        Index of the input.
    start_time : float
        Time at which the actuator locks, s.
    end_time : float or None
        Time at which it is released, s; None: it stays locked.
    """

    actuator: int = 0
    start_time: float = 8.0
    end_time: float | None = None

    def __post_init__(self):
        self._validate()

    def _factor(self, t: float) -> float:
        return 0.0

    def _offset(self, t: float, held: float) -> float:
        return held


@dataclass(frozen=True)
class FloatFault(ActuatorFaultBase):
    """Floating actuator: no torque at all reaches the joint (effectiveness 0).

    Attributes
    ----------
    actuator : int
        Index of the input.
    start_time : float
        Time at which the actuator stops delivering torque, s.
    end_time : float or None
        Time at which it works again, s; None: never.
    """

    actuator: int = 0
    start_time: float = 8.0
    end_time: float | None = None

    def __post_init__(self):
        self._validate()

    def _factor(self, t: float) -> float:
        return 0.0


@dataclass(frozen=True)
class BiasFault(ActuatorFaultBase):
    """An added torque on top of the command (effectiveness stays 1).

    Attributes
    ----------
    actuator : int
        Index of the input.
    torque : float
        Added torque, N m (any sign).
    start_time : float
        Time at which it appears, s.
    end_time : float or None
        Time at which it disappears, s; None: it stays.
    """

    actuator: int = 0
    torque: float = 10.0
    start_time: float = 8.0
    end_time: float | None = None

    def __post_init__(self):
        self._validate()
        if not np.isfinite(self.torque):
            raise ValueError(f"torque must be finite (N m), got {self.torque!r}")

    def _offset(self, t: float, held: float) -> float:
        return self.torque


class SensorFault:
    """Base of the sensor faults: an additive error ``value(t)`` on measured output ``sensor``.

    A fault that subclasses it acts on the readings (:mod:`toolbox.measurement`);
    every other fault acts on the plant.
    """

    sensor: int
    start_time: float

    def value(self, t: float) -> float:
        """Error added to the reading at time t, in the output's unit."""
        raise NotImplementedError

    def check(self, sensors) -> None:
        """ConfigError (key ``sensor``) unless ``sensors`` (n_y, labels) has that output."""
        n, labels = sensors.n_y, sensors.labels
        if not isinstance(self.sensor, int) or not 0 <= self.sensor < n:
            raise ConfigError(
                "sensor",
                f"the measurement has {n} outputs ({', '.join(labels)}), got {self.sensor!r}",
            )


def checked_faults(faults, owner, sensor: bool = False) -> tuple:
    """The faults among ``faults`` that act on ``owner``, each checked against it.

    ``sensor``: the owner is the sensors (keep the :class:`SensorFault` ones),
    else a plant (keep the others). A ConfigError is named after the fault's
    place in ``faults`` (``faults[i].actuator``), so that the whole list of a
    config can be given to both owners.
    """
    kept = []
    for i, fault in enumerate(faults):
        if isinstance(fault, SensorFault) != sensor:
            continue
        try:
            fault.check(owner)
        except ConfigError as err:
            raise err.within(f"faults[{i}]") from None
        kept.append(fault)
    return tuple(kept)


def actuator_faults(faults: Sequence) -> tuple[ActuatorFaultBase, ...]:
    """The actuator faults among ``faults`` (sensor faults are left out), in order."""
    return tuple(f for f in faults if isinstance(f, ActuatorFaultBase))


def actuator_gains(faults: Sequence, t: float, n_u: int) -> np.ndarray:
    """True effectiveness per actuator at time t: the product of every fault's factor, (n_u,)."""
    gains = np.ones(n_u)
    for fault in actuator_faults(faults):
        gains[fault.actuator] *= fault.factor(t)
    return gains


def deliver(faults: Sequence, t: float, u, held) -> tuple[np.ndarray, np.ndarray]:
    """Torque reaching the joints during the sample that starts at t.

    Parameters
    ----------
    faults : sequence of ActuatorFaultBase
        Applied in order, each to what the previous ones delivered.
    t : float
        Start of the sample, s.
    u : array (n_u,)
        Commanded torque, N m.
    held : array (len(faults),)
        What each fault let through during the previous sample, N m (zeros
        at the first sample).

    Returns
    -------
    delivered : ndarray (n_u,)
        Torque at the joints, N m.
    passed : ndarray (len(faults),)
        What each fault lets through now: the ``held`` of the next sample.
    """
    delivered = np.array(u, dtype=float)
    passed = np.empty(len(faults))
    for i, fault in enumerate(faults):
        a = fault.actuator
        delivered[a] = fault.factor(t) * delivered[a] + fault.offset(t, held[i])
        passed[i] = delivered[a]
    return delivered, passed


def delivered_torques(faults: Sequence, time, inputs) -> np.ndarray:
    """Replay a run's commands through its faults: the torque at the joints per sample.

    Parameters
    ----------
    faults : sequence of faults
        The run's faults (sensor faults are skipped), as given to the plant.
    time : array (n,)
        Start of each sample, s.
    inputs : array (n, n_u)
        Commanded torques, N m (``Result.inputs``).

    Returns
    -------
    ndarray (n, n_u)
        Delivered torques, N m, as the plant applied them.
    """
    chain = actuator_faults(faults)
    held = np.zeros(len(chain))
    out = np.empty_like(np.asarray(inputs, float))
    for k, (t, u) in enumerate(zip(time, inputs)):
        out[k], held = deliver(chain, float(t), u, held)
    return out
