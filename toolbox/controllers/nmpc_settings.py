"""Horizons, weights and bounds of the NMPC, with per-signal defaults sized from the plant."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from toolbox.config_loader import OMIT_DEFAULT, ConfigError, require
from toolbox.controllers.sizing import input_bounds, per_signal

#: ``move_max`` when not given: an input's range divided by this.
RANGE_PER_MOVE = 12.0
#: Weight of the quadratic slack penalty (per deg^2) as a fraction of ``limit_weight``.
QUADRATIC_FRACTION = 0.1
_OMIT = {OMIT_DEFAULT: True}  # new keys at their defaults leave the dumped config unchanged


@dataclass(frozen=True)
class PositionLimits:
    """``controller.nmpc.joint_limits: {lower_deg: [...], upper_deg: [...]}``, one per output.

    Attributes
    ----------
    lower_deg, upper_deg : tuple of float
        Joint limits, deg (-inf/inf, YAML ``.inf``, for none).
    """

    lower_deg: tuple[float, ...]
    upper_deg: tuple[float, ...]

    def __post_init__(self):
        require(
            len(self.lower_deg) == len(self.upper_deg)
            and all(lo < hi for lo, hi in zip(self.lower_deg, self.upper_deg)),
            "lower_deg",
            f"needs as many values as upper_deg, each below it, got {list(self.lower_deg)} "
            f"and {list(self.upper_deg)}",
        )


@dataclass(frozen=True)
class VelocityLimits:
    """``controller.nmpc.velocity_limits: {max_deg_s: [...]}``: |dq| <= max, one per output.

    Attributes
    ----------
    max_deg_s : tuple of float
        Speed limits, deg/s, > 0 (inf for none).
    """

    max_deg_s: tuple[float, ...]

    def __post_init__(self):
        require(
            all(v > 0 for v in self.max_deg_s),
            "max_deg_s",
            f"must be > 0 deg/s, got {list(self.max_deg_s)}",
        )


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
    velocity_weights : tuple of float or None
        Weight per output on the squared velocity tracking error, in the
        ``tracking_unit`` per s; the reference's velocities are previewed
        with its angles. None: no velocity term (the paper's cost).
    joint_limits : {"none", "urdf"} or PositionLimits
        Soft position limits on the predicted angles (with the offset e(k)):
        none, the plant's (a URDF's ``<limit lower upper>``), or given in deg.
    velocity_limits : {"none", "urdf"} or VelocityLimits
        Soft limits on the predicted joint speeds: none, the plant's (a
        URDF's ``<limit velocity>``), or given in deg/s.
    limit_weight : float
        Exact (L1) penalty per deg (deg/s) of violation of a limit at one
        prediction step, plus ``QUADRATIC_FRACTION`` of it per deg^2; large
        enough that the optimum keeps the limits when it can.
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
    velocity_weights: tuple[float, ...] | None = field(default=None, metadata=_OMIT)
    joint_limits: Literal["none", "urdf"] | PositionLimits = field(default="none", metadata=_OMIT)
    velocity_limits: Literal["none", "urdf"] | VelocityLimits = field(
        default="none", metadata=_OMIT
    )
    limit_weight: float = field(default=1000.0, metadata=_OMIT)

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
        require(self.limit_weight > 0, "limit_weight", f"must be > 0, got {self.limit_weight}")
        for key in ("move_weights", "tracking_weights", "change_weights", "velocity_weights"):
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
        if self.velocity_weights is not None:
            weights["velocity_weights"] = per_signal(
                "velocity_weights", self.velocity_weights, n_y, 0.0
            )
        return dataclasses.replace(
            self, torque_min=torque_min, torque_max=torque_max, move_max=move_max, **weights
        )

    def limit_bounds(
        self, n_y: int, joint_limits=None, velocity_limits=None
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position bounds (lower, upper, rad) and speed bounds (rad/s), each (n_y,).

        ``joint_limits`` (a pair of arrays (n_y,), rad) and ``velocity_limits``
        ((n_y,), rad/s) are the plant's, for ``urdf``; -inf/inf where none.

        Raises
        ------
        ConfigError
            At ``joint_limits`` / ``velocity_limits``: ``urdf`` for a plant
            that declares none, or a wrong number of values.
        """
        lower, upper, speed = np.full(n_y, -np.inf), np.full(n_y, np.inf), np.full(n_y, np.inf)
        if self.joint_limits == "urdf":
            if joint_limits is None:
                raise ConfigError("joint_limits", "the plant declares no joint limits")
            lower, upper = (np.asarray(b, float).copy() for b in joint_limits)
        elif isinstance(self.joint_limits, PositionLimits):
            lower = np.deg2rad(
                per_signal("joint_limits.lower_deg", self.joint_limits.lower_deg, n_y, 0)
            )
            upper = np.deg2rad(
                per_signal("joint_limits.upper_deg", self.joint_limits.upper_deg, n_y, 0)
            )
        if self.velocity_limits == "urdf":
            if velocity_limits is None:
                raise ConfigError("velocity_limits", "the plant declares no velocity limits")
            speed = np.asarray(velocity_limits, float).copy()
        elif isinstance(self.velocity_limits, VelocityLimits):
            values = per_signal("velocity_limits.max_deg_s", self.velocity_limits.max_deg_s, n_y, 0)
            speed = np.deg2rad(values)
        for key, value in (("joint_limits", lower), ("velocity_limits", speed)):
            if value.shape != (n_y,):
                raise ConfigError(key, f"expected {n_y} values (one per output), got {value.size}")
        return lower, upper, speed
