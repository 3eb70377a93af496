"""Horizons, weights and bounds of the NMPC, with per-signal defaults sized from the plant."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Literal

import numpy as np

from toolbox.config_loader import ConfigError, require
from toolbox.controllers.sizing import input_bounds, per_signal

#: ``move_max`` when not given: an input's range divided by this.
RANGE_PER_MOVE = 12.0


#: Longest prediction horizon, samples: building the NLP of a longer one takes minutes.
MAX_HORIZON = 1000


@dataclass(frozen=True)
class NMPCSettings:
    """Horizons, weights and bounds of the NMPC.

    Per-signal fields left at None are sized from the plant by :meth:`sized`
    (the defaults in brackets); the paper's Table 2 values are the presets
    ``toolbox.paper.PRESETS["table2"]`` and the example configs.

    Attributes
    ----------
    horizon : int
        Prediction horizon N, samples.
    control_horizon : int
        Control horizon M <= N, samples.
    move_weights : tuple of float or None
        rho per input, on dtau^2 in (N m)^2 [0.01 per input].
    tracking_weights : tuple of float or None
        lambda per output, on the squared tracking error [1.0 per output].
    change_weights : tuple of float or None
        lambda_d per output, on the squared per-step change of the prediction
        [900.0 per output].
    tracking_unit, change_unit : {"rad", "deg"}
        Unit in which the angles enter the tracking and the change terms (SPEC A3).
    torque_min, torque_max : tuple of float or None
        Actuator bounds per input, N m [the plant's input limits, else -inf/+inf].
    move_max : tuple of float or None
        Bound on |dtau| per input and sample, N m [1/12 of the plant's input
        range; required when the plant declares no input limits].
    offset_correction : bool
        Add e(k) from the parallel reference model to the predictions
        (``offset: parallel_model`` only).
    offset : {"parallel_model", "disturbance_observer"}
        Offset-free formulation. ``parallel_model``: the paper's parallel
        reference model and its offset e(k) (suits open-loop stable plants);
        ``disturbance_observer``: the prediction model augmented with one constant
        input-disturbance torque per actuator
        (:class:`~toolbox.controllers.offset_free.InputDisturbanceModel`),
        predicted from an estimator's joint estimate of the state and the
        disturbances (docs/offset_free.md); no parallel model, no e(k), and
        ``prediction_start`` does not apply.
    prediction_start : {"model", "measured"}
        Start the predictions from the reference model's state (the consistent
        internal-model form, default) or from the measured state (SPEC section 4
        read literally; unstable under the paper's 50 % fault, see docs/decisions.md).
    warm_start : bool
        Start each solve from the previous plan shifted by one move (else zeros).
    """

    horizon: int = 15
    control_horizon: int = 6
    move_weights: tuple[float, ...] | None = None
    tracking_weights: tuple[float, ...] | None = None
    change_weights: tuple[float, ...] | None = None
    tracking_unit: Literal["rad", "deg"] = "deg"
    change_unit: Literal["rad", "deg"] = "rad"
    torque_min: tuple[float, ...] | None = None
    torque_max: tuple[float, ...] | None = None
    move_max: tuple[float, ...] | None = None
    offset_correction: bool = True
    prediction_start: Literal["model", "measured"] = "model"
    warm_start: bool = True
    offset: Literal["parallel_model", "disturbance_observer"] = "parallel_model"

    def __post_init__(self):
        require(
            self.control_horizon >= 1,
            "control_horizon",
            f"must be >= 1, got {self.control_horizon}",
        )
        require(
            self.horizon >= self.control_horizon,
            "horizon",
            f"must be >= control_horizon ({self.control_horizon}), got {self.horizon}",
        )
        require(
            self.horizon <= MAX_HORIZON,
            "horizon",
            f"must be <= {MAX_HORIZON} samples (the NLP grows with it), got {self.horizon}",
        )
        for key in ("move_weights", "tracking_weights", "change_weights"):
            values = getattr(self, key)
            if values is not None:
                require(
                    all(v >= 0 for v in values), key, f"weights must be >= 0, got {list(values)}"
                )
        if self.torque_min is not None and self.torque_max is not None:
            require(
                all(lo < hi for lo, hi in zip(self.torque_min, self.torque_max))
                and len(self.torque_min) == len(self.torque_max),
                "torque_min",
                f"must be below torque_max entry by entry, got {list(self.torque_min)} "
                f"and {list(self.torque_max)}",
            )
        require(
            self.offset in ("parallel_model", "disturbance_observer"),
            "offset",
            f"expected parallel_model or disturbance_observer, got {self.offset!r}",
        )
        if self.offset == "disturbance_observer":  # the parallel model's keys do not apply
            for key, default in (("prediction_start", "model"), ("offset_correction", True)):
                require(
                    getattr(self, key) == default,
                    key,
                    f"applies to offset: parallel_model only (offset: disturbance_observer "
                    f"predicts from the estimate of the state and the disturbances), "
                    f"got {getattr(self, key)!r}",
                )
        if self.move_max is not None:
            require(
                all(v > 0 for v in self.move_max),
                "move_max",
                f"must be > 0, got {list(self.move_max)}",
            )

    def sized(self, n_u: int, n_y: int, input_limits=None) -> NMPCSettings:
        """A copy with every per-signal None filled for n_u inputs and n_y outputs.

        Parameters
        ----------
        n_u, n_y : int
            Numbers of inputs and of controlled outputs.
        input_limits : pair of array_like (n_u,), optional
            The plant's actuator limits ``(lo, hi)``, N m.

        Raises
        ------
        ConfigError
            Naming the key of a tuple with the wrong length, or ``move_max`` when
            it is not given and the plant declares no finite input limits.
        """
        weights = {
            "move_weights": per_signal("move_weights", self.move_weights, n_u, 0.01),
            "tracking_weights": per_signal("tracking_weights", self.tracking_weights, n_y, 1.0),
            "change_weights": per_signal("change_weights", self.change_weights, n_y, 900.0),
        }
        lo, hi = input_bounds(input_limits, n_u)
        torque_min = per_signal("torque_min", self.torque_min, n_u, lo)
        torque_max = per_signal("torque_max", self.torque_max, n_u, hi)
        if self.move_max is not None:
            move_max = per_signal("move_max", self.move_max, n_u, 0.0)
        else:
            span = np.asarray(torque_max) - np.asarray(torque_min)
            if not np.all(np.isfinite(span)):
                raise ConfigError(
                    "move_max",
                    "the plant declares no input limits (and torque_min/torque_max are "
                    "not all given), so move_max must be given",
                )
            move_max = tuple(float(v) for v in span / RANGE_PER_MOVE)
        return dataclasses.replace(
            self, torque_min=torque_min, torque_max=torque_max, move_max=move_max, **weights
        )
