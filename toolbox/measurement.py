"""What the controller's sensors report: measured outputs, noise, quantization, sensor faults.

A :class:`Measurement` turns the plant's true state into the sensor readings of
one sample::

    y(k) = Q(x(k)[index] + f(t_k) + v(k)),   v(k) ~ N(0, diag(noise_std^2))

``index`` picks the measured outputs (``outputs: state``, every state; or
``outputs: angles``, the plant's ``output_index``), ``f`` is the sum of the
sensor faults on each output and ``Q`` rounds the angle outputs to the encoder
resolution ``quantization`` (rad; 0 = none), so a reading is always a multiple
of it. The noise comes from a numpy Generator seeded at each :meth:`Measurement.reset`:
the same seed gives the same readings.

Sensor faults are registered in the ``faults`` role like the actuator faults
(``faults[i].type: sensor_bias``); they subclass :class:`SensorFault`, which
is how the assembly tells them from the plant's faults, and their ``sensor``
indexes the measured outputs (not the state).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from toolbox.config_loader import ConfigError, require
from toolbox.models.faults import SensorFault, checked_faults

_EPS_T = 1e-9  # a fault at 8 s is active at the sample computed as 7.999999... s


@dataclass(frozen=True)
class MeasurementSettings:
    """``plant.measurement``: the sensors.

    Attributes
    ----------
    outputs : {"state", "angles"}
        Measure every state (rad, rad/s) or only the angles (``output_index``);
        ``angles`` needs ``controller.estimator``.
    noise_std : tuple of float or None
        Standard deviation of the additive white noise per measured output, in
        its unit (rad, rad/s); None is noiseless. Its length is checked
        against the plant when the loop is built.
    seed : int
        Seed of the noise generator (reset at the start of each run).
    quantization : float
        Encoder resolution of the angle outputs, rad (0: none).
    """

    outputs: Literal["state", "angles"] = "state"
    noise_std: tuple[float, ...] | None = None
    seed: int = 0
    quantization: float = 0.0

    def __post_init__(self):
        if self.noise_std is not None:
            require(
                all(s >= 0 for s in self.noise_std),
                "noise_std",
                f"must be >= 0, got {list(self.noise_std)}",
            )
        require(
            self.quantization >= 0, "quantization", f"must be >= 0 rad, got {self.quantization}"
        )


def _check_common(fault) -> None:
    require(
        isinstance(fault.sensor, int) and fault.sensor >= 0,
        "sensor",
        f"must be an integer >= 0, got {fault.sensor!r}",
    )
    require(fault.start_time >= 0, "start_time", f"must be >= 0 s, got {fault.start_time!r}")


@dataclass(frozen=True)
class SensorBias(SensorFault):
    """Output ``sensor`` reads ``offset`` too much from ``start_time`` on (rad or rad/s)."""

    sensor: int = 0
    offset: float = 0.0
    start_time: float = 0.0

    def __post_init__(self):
        _check_common(self)

    def value(self, t: float) -> float:
        return self.offset if t >= self.start_time - _EPS_T else 0.0


@dataclass(frozen=True)
class SensorDrift(SensorFault):
    """Output ``sensor``'s error grows by ``rate`` per s from ``start_time`` on (rad/s, rad/s^2)."""

    sensor: int = 0
    rate: float = 0.0
    start_time: float = 0.0

    def __post_init__(self):
        _check_common(self)

    def value(self, t: float) -> float:
        return self.rate * max(t - self.start_time, 0.0)


class Measurement:
    """The sensors of a plant: :meth:`measure` maps a true state to the readings.

    Parameters
    ----------
    plant : Plant
        Gives the state labels, ``n_x`` and ``output_index`` (the angles).
    settings : MeasurementSettings, optional
        Outputs, noise, seed, quantization; noiseless full state by default.
    faults : sequence of SensorFault
        Errors added to the readings; a fault that does not fit raises
        ConfigError with key ``faults[i].sensor`` (``i`` its position here).

    Raises
    ------
    ConfigError
        Key ``noise_std`` if it does not hold one value per measured output.

    Attributes
    ----------
    index : tuple of int
        State indices of the measured outputs, shape (n_y,).
    labels : tuple of str
        Their labels.
    angle_index : tuple of int
        State indices of the angles (the plant's ``output_index``).
    angle_mask : ndarray of bool (n_y,)
        Which outputs are angles (quantized).
    """

    def __init__(self, plant, settings: MeasurementSettings | None = None, faults: Sequence = ()):
        self.settings = MeasurementSettings() if settings is None else settings
        s = self.settings
        angles = tuple(int(i) for i in plant.output_index)
        self.angle_index = angles
        self.index = tuple(range(plant.n_x)) if s.outputs == "state" else angles
        self.labels = tuple(plant.state_labels[i] for i in self.index)
        self.angle_mask = np.array([i in angles for i in self.index])
        if s.noise_std is not None and len(s.noise_std) != self.n_y:
            raise ConfigError(
                "noise_std",
                f"expected {self.n_y} values, one per measured output "
                f"({', '.join(self.labels)}), got {len(s.noise_std)}",
            )
        self.noise_std = np.zeros(self.n_y) if s.noise_std is None else np.array(s.noise_std)
        self.faults = checked_faults(faults, self, sensor=True)
        self.reset()

    @property
    def n_y(self) -> int:
        return len(self.index)

    @property
    def variance(self) -> np.ndarray:
        """Variance of each reading's error (n_y,): noise_std^2, plus q^2 / 12 on the angles."""
        q = self.settings.quantization
        return self.noise_std**2 + np.where(self.angle_mask, q**2 / 12.0, 0.0)

    def reset(self, seed: int | None = None) -> None:
        """Restart the noise generator from ``seed`` (default: the settings' seed)."""
        self.rng = np.random.default_rng(self.settings.seed if seed is None else seed)

    def fault_errors(self, t: float) -> np.ndarray:
        """Sum of the sensor faults' errors at time t, shape (n_y,)."""
        errors = np.zeros(self.n_y)
        for fault in self.faults:
            errors[fault.sensor] += fault.value(t)
        return errors

    def measure(self, x, t: float) -> np.ndarray:
        """Readings (n_y,) of the true state x (n_x,) at time t, s (draws noise)."""
        y = np.asarray(x, float)[list(self.index)] + self.fault_errors(t)
        if np.any(self.noise_std > 0):
            y = y + self.noise_std * self.rng.standard_normal(self.n_y)
        q = self.settings.quantization
        if q > 0:
            y = np.where(self.angle_mask, np.round(y / q) * q, y)
        return y

    def __repr__(self) -> str:
        s = self.settings
        return (
            f"Measurement({s.outputs}, noise_std={self.noise_std.tolist()}, "
            f"quantization={s.quantization}, faults={len(self.faults)})"
        )
