"""Nonlinear MPC on torque moves with a parallel reference model for offset correction.

The paper's NMPC (its section 4), internal-model form. Decision variables ``z = [dtau(k|k),
..., dtau(k+M-1|k)]`` (M moves of n_u torques, N m), the torque held after step M. The cost
of z, predicted from the reference model's state (or the measured x(k), ``prediction_start``):

    J = sum_j rho . dtau(k+j)^2 + sum_{i=1..N} lambda . s_t (th(k+i|k) + e(k) - r(k+i))^2
                                             + lambda_d . s_c (th(k+i|k) - th(k+i-1|k))^2

``s_t``, ``s_c``: 1 for angles in rad, (180/pi)^2 in deg (``tracking_unit``,
``change_unit``); e(k) = measured angles minus the reference model's. Predicted torques
are clipped to their bounds (the actuators saturate); the moves are box-bounded.
Optional: a velocity tracking term (``velocity_weights``) and soft joint position and
speed limits with an exact penalty (``joint_limits``, ``velocity_limits``). The CasADi
functions are built in :mod:`toolbox.controllers.nmpc_problem`.

With ``offset: disturbance_observer`` the model is augmented with constant input
disturbances (:mod:`toolbox.controllers.offset_free`), predicted from the estimate [x, d]
the controller is given (an EKF's), with no parallel model and no e(k).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Annotated, Literal

import casadi as ca
import numpy as np

from toolbox.config_loader import UNBOUNDED, ConfigError, require
from toolbox.controllers.base import Controller, NonFiniteLog, Solution
from toolbox.controllers.nmpc_problem import (
    best_candidate,
    build_cost,
    build_gauss_newton,
    build_residuals,
    build_shooting,
    n_reference,
    shifted_moves,
    soft_limits,
    velocity_states,
)
from toolbox.controllers.offset_free import InputDisturbanceModel
from toolbox.controllers.optimizers import Optimizer, Problem, Solver
from toolbox.controllers.sizing import input_bounds, per_signal
from toolbox.predictors.base import Predictor

__all__ = ["NMPC", "NMPCSettings"]

#: ``move_max`` when not given: an input's range divided by this.
RANGE_PER_MOVE = 12.0


#: Longest prediction horizon, samples: building the NLP of a longer one takes minutes.
MAX_HORIZON = 1000


@dataclass(frozen=True)
class PositionLimits:
    """``controller.nmpc.joint_limits: {lower_deg: [...], upper_deg: [...]}``, one per output.

    Attributes
    ----------
    lower_deg, upper_deg : tuple of float
        Joint limits, deg (-inf/inf, YAML ``.inf``, for none).
    """

    lower_deg: tuple[Annotated[float, UNBOUNDED], ...]
    upper_deg: tuple[Annotated[float, UNBOUNDED], ...]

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

    max_deg_s: tuple[Annotated[float, UNBOUNDED], ...]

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
        Unit in which the angles enter the tracking and the change terms (docs/decisions.md, A3).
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
        internal-model form, default) or from the measured state (the paper's
        section 4 read literally; unstable under the paper's 50 % fault, see docs/decisions.md).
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
        prediction step, plus a tenth of it per deg^2; large
        enough that the optimum keeps the limits when it can.
    tool_weights : tuple of float or None
        With an end-effector reference (``reference: {type: cartesian, frame: ...}``):
        weight per axis (x, y, z) on the squared error of the frame's position, per
        mm^2 [1.0 per axis]. The angles are then drawn to the reference's rest posture
        with ``posture_weights``, not ``tracking_weights``.
    posture_weights : tuple of float or None
        With an end-effector reference: weight per joint on the squared distance of
        the predicted angles from the rest posture, in the ``tracking_unit`` [0.01 per
        output], small: it resolves a redundant arm's free motions.
    orientation_weights : tuple of float or None
        With an end-effector reference that gives an orientation: weight per axis of the
        orientation error (the rotation vector from the reference's orientation to the
        frame's, in the world frame), per deg^2 [1.0 per axis].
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
    velocity_weights: tuple[float, ...] | None = None
    joint_limits: Literal["none", "urdf"] | PositionLimits = "none"
    velocity_limits: Literal["none", "urdf"] | VelocityLimits = "none"
    limit_weight: float = 1000.0
    tool_weights: tuple[float, ...] | None = None
    posture_weights: tuple[float, ...] | None = None
    orientation_weights: tuple[float, ...] | None = None

    def build(self, ctx) -> NMPC:
        """Controller ``nmpc`` on ``ctx.plant`` with ``ctx.predictor`` and ``ctx.optimizer``;
        the time budget and the delay from ``ctx.config.controller``; with an end-effector
        reference, the tracked frame's position from ``ctx.plant``."""
        c, reference = ctx.config.controller, ctx.config.reference
        frame, tool = reference.frame, None
        if frame is not None:
            tool = ctx.plant.frame_position(frame)
            if reference.orientation_rpy_deg is not None:  # track [p, vec R]
                q = ca.SX.sym("q", tool.nnz_in(0))
                position, rotation = ctx.plant.frame_pose(frame)(q)
                tool = ca.Function("frame_pose", [q], [ca.vertcat(position, ca.vec(rotation))])
        return NMPC(
            ctx.predictor,
            ctx.optimizer,
            self,
            output_index=ctx.plant.output_index,
            input_limits=ctx.plant.input_limits,
            time_budget=c.time_budget,
            input_delay=1 if c.delay == "one_sample" else 0,
            joint_limits=ctx.plant.position_limits,
            velocity_limits=ctx.plant.velocity_limits,
            tool=tool,
            tool_frame=frame,
        )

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
        require(self.limit_weight > 0, "limit_weight", f"must be > 0, got {self.limit_weight}")
        for key in (
            "move_weights",
            "tracking_weights",
            "change_weights",
            "velocity_weights",
            "tool_weights",
            "posture_weights",
            "orientation_weights",
        ):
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
        weights["tool_weights"] = per_signal("tool_weights", self.tool_weights, 3, 1.0)
        weights["posture_weights"] = per_signal("posture_weights", self.posture_weights, n_y, 0.01)
        weights["orientation_weights"] = per_signal(
            "orientation_weights", self.orientation_weights, 3, 1.0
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


class NMPC(Controller):
    """The paper's NMPC on any predictor and any optimizer.

    The constructor stores and checks its arguments; :meth:`build` (called by
    :meth:`reset` when needed) builds the problem and binds the optimizer to it.

    Parameters
    ----------
    predictor : Predictor
        Prediction (and reference) model ``x_next = f(x, u, p)``; with ``offset:
        disturbance_observer`` :attr:`predictor` is it augmented with the input
        disturbances, and the states given to the hooks are [x, d].
    optimizer : Optimizer
        Minimizes the cost; not changed (``optimizer.setup`` returns this NMPC's own
        solver), so one optimizer can serve several NMPCs.
    settings : NMPCSettings, optional
        Horizons, weights, bounds; per-signal None fields are sized from the predictor
        and ``input_limits`` (the sized copy is :attr:`settings_`).
    output_index : tuple of int, optional
        Indices of the controlled outputs in the state. Default: the predictor's
        ``output_index`` if it has one, else the first n_x // 2 states (``[q, dq]``).
    input_limits : pair of array_like (n_u,), optional
        The plant's actuator limits ``(lo, hi)`` in N m, the default torque bounds (and,
        through them, move bounds).
    time_budget : float, optional
        Wall time per control step, s (see :class:`Controller`): the solve stops at the
        deadline and applies the best plan found so far.
    joint_limits, velocity_limits : optional
        The plant's ``(lower, upper)`` (n_y,) in rad and speeds (n_y,) in rad/s (``urdf``).
    input_delay : {0, 1}
        Samples between computing an input and its application (1: the loop's ``delay:
        one_sample``). With 1 the NMPC plans for it: the input of the coming sample is the
        one committed last step, so the prediction starts from the state one sample ahead
        under it, the moves act from the sample after (``preview`` is N + 1), and the
        reference models step with the input the plant actually had.
    tool : ca.Function, optional
        ``q (n_y,) -> p (3,)``: the position, m, of the frame the NMPC tracks (an
        end-effector reference); ``ref`` then has the tool's reference position as 3
        more columns, and the angles' columns are the rest posture. ``q -> [p, vec R]``
        (12,) tracks the frame's orientation too: ``ref`` then also has the reference
        rotation matrix, column by column (9 more).
    tool_frame : str, optional
        The name of that frame (for the loop and the result).

    Notes
    -----
    A non-finite prediction never propagates: a reference model whose state goes
    non-finite restarts from the measured state, a solve whose cost is not finite falls
    back to the best finite candidate (else holds the torque); each is counted
    (``diagnostics()["non_finite"]``) and recorded as a ``{"type": "non_finite", ...}``
    event when a run of such steps begins.

    Attributes
    ----------
    settings_ : NMPCSettings
        The settings with every per-signal value filled in.
    solver_ : Solver or None
        The optimizer bound to this NMPC's problem, None until :meth:`build`.
    limits_, velocity_index : tuple of ndarray (n_y,), tuple of int or None
        Soft bounds on the outputs (lower, upper in rad, speed in rad/s; inf where none);
        the states of the outputs' velocities in a state ``[q, dq]`` (else None).
    """

    def __init__(
        self,
        predictor: Predictor,
        optimizer: Optimizer,
        settings: NMPCSettings | None = None,
        output_index: tuple[int, ...] | None = None,
        input_limits=None,
        time_budget: float | None = None,
        input_delay: int = 0,
        joint_limits=None,
        velocity_limits=None,
        tool: ca.Function | None = None,
        tool_frame: str | None = None,
    ):
        if not isinstance(optimizer, Optimizer):
            raise TypeError(f"optimizer must be an Optimizer, got {type(optimizer).__name__}")
        self.optimizer = optimizer
        self.settings = NMPCSettings() if settings is None else settings
        self.input_limits = input_limits
        if time_budget is not None and not time_budget > 0:
            raise ValueError(f"time_budget must be > 0 s or None, got {time_budget}")
        self.time_budget = None if time_budget is None else float(time_budget)
        if output_index is None:
            output_index = getattr(predictor, "output_index", None)
        if output_index is None:
            output_index = tuple(range(predictor.n_x // 2))
        self.output_index = tuple(int(i) for i in output_index)
        self.velocity_index = velocity_states(predictor.n_x, self.output_index)
        self.disturbance_observer = self.settings.offset == "disturbance_observer"
        if self.disturbance_observer:  # predicts [x, d] with d held (docs/offset_free.md)
            predictor = InputDisturbanceModel(predictor)
        self.predictor = predictor
        if not self.output_index or not all(0 <= i < predictor.n_x for i in self.output_index):
            raise ValueError(
                f"output_index must be indices into the {predictor.n_x} states, "
                f"got {list(self.output_index)}"
            )
        self.n_u, self.n_y = predictor.n_u, len(self.output_index)
        self.dt = predictor.dt
        self.settings_ = self.settings.sized(self.n_u, self.n_y, input_limits)
        self.limits_ = self.settings_.limit_bounds(self.n_y, joint_limits, velocity_limits)
        self.reference_velocities = self.settings_.velocity_weights is not None
        if tool is not None and (tool.nnz_in(0) != self.n_y or tool.nnz_out(0) not in (3, 12)):
            raise ValueError(
                f"tool must map the {self.n_y} controlled angles to a position (3,) or a "
                f"position and a rotation matrix (12,), takes {tool.nnz_in(0)} and gives "
                f"{tool.nnz_out(0)}"
            )
        if tool is not None and self.reference_velocities:
            raise ConfigError(
                "velocity_weights", "track joint velocities; an end-effector reference has none"
            )
        self.tool = tool
        self.tool_frame = tool_frame if tool is not None else None
        self._layout = (self.predictor, self.settings_, self.output_index, self.velocity_index)
        if input_delay not in (0, 1):
            raise ValueError(f"input_delay must be 0 or 1 samples, got {input_delay!r}")
        self.input_delay = int(input_delay)
        self.preview = self.settings_.horizon + self.input_delay
        self.solver_: Solver | None = None
        self._residuals: ca.Function | None = None  # built on first use, as the cost
        self._cost: ca.Function | None = None
        self._models: list[tuple[np.ndarray, np.ndarray]] | None = None  # None until reset

    # -- problem -------------------------------------------------------------
    @property
    def n_z(self) -> int:
        """Number of decision variables, M * n_u."""
        return self.settings_.control_horizon * self.n_u

    def pack(self, x, u_prev, offset, ref_future, params) -> np.ndarray:
        """P: [x (n_x), u_prev (n_u), e (n_y), r (N * n_ref: n_y, 2 n_y with velocities,
        n_y + 3 with a tool), p (n_p)]."""
        parts = (x, u_prev, offset, ref_future, params)
        return np.concatenate([np.asarray(part, float).ravel() for part in parts])

    def residual_function(self) -> ca.Function:
        """Residuals ``r(z, P)`` with ``J(z, P) = sum(r**2)`` (built on first use; rows:
        :func:`toolbox.controllers.nmpc_problem.build_residuals`)."""
        if self._residuals is None:
            self._residuals = build_residuals(*self._layout, self.tool)
        return self._residuals

    @property
    def cost_function(self) -> ca.Function:
        """The cost ``J(z, P)``, the sum of squares of the residuals (built on first use)."""
        if self._cost is None:
            self._cost = build_cost(self.residual_function())
        return self._cost

    def gauss_newton_function(self) -> ca.Function:
        """``(z, P) -> (J, g, H, d)``, built anew on each call (:func:`~toolbox.controllers.
        nmpc_problem.build_gauss_newton`: cost, gradient, Gauss-Newton Hessian and step)."""
        return build_gauss_newton(*self._layout, self.tool)

    def problem(self, parts=frozenset({"residuals", "gauss_newton"})) -> Problem:
        """The optimization problem, with the optional ``parts`` of it (see ``Optimizer.uses``)."""
        s, ms = self.settings_, "shooting" in parts
        move_max = np.tile(np.asarray(s.move_max, float), s.control_horizon)
        return Problem(
            cost=self.cost_function,
            lower=-move_max,
            upper=move_max,
            residuals=self.residual_function() if "residuals" in parts else None,
            gauss_newton=self.gauss_newton_function() if "gauss_newton" in parts else None,
            inequalities=soft_limits(*self._layout, self.limits_, self.tool),
            shooting=build_shooting(*self._layout, self.limits_, self.tool) if ms else None,
        )

    def build(self) -> NMPC:
        """Build the problem with the parts the optimizer uses and bind the optimizer to it."""
        if self.solver_ is None:
            self.solver_ = self.optimizer.setup(self.problem(self.optimizer.uses))
            if self.time_budget is not None:
                self.solver_.prepare_deadlines()
        return self

    def cost(self, z, x, u_prev, offset, ref_future, params) -> float:
        """Numeric cost of moves z (n_z,) for the given state, offset and future references."""
        return float(self.cost_function(z, self.pack(x, u_prev, offset, ref_future, params)))

    # -- controller hooks ----------------------------------------------------
    def reset(self, x0, u0=None) -> None:
        self.build()
        self._u_prev = np.zeros(self.n_u) if u0 is None else np.asarray(u0, float).copy()
        self._applied = self._u_prev.copy()  # the input the plant holds in the current sample
        params = np.asarray(self.predictor.default_params(), float)
        if self.disturbance_observer:
            x0 = self.predictor.augment(x0)  # a plant state starts with d = 0
        # reference models (params, state), one per params kept at the last commit, the plan's first
        self._models = [(params, np.asarray(x0, float).copy())]
        self._offset = np.zeros(self.n_y)
        self._x = np.asarray(x0, float).copy()
        self._plan = np.tile(self._u_prev, self.settings_.control_horizon)
        self._started = False
        self._k = -1  # index of the current step (observe advances it)
        self._events: list[dict] = []
        self._non_finite = NonFiniteLog(self._events)
        self._timed_out = False
        # params -> what the optimizer handed on from its last committed solve with them
        self._carried: dict[bytes, object] = {}

    def _check_reset(self) -> None:
        if self._models is None:
            raise RuntimeError(f"{self!r}: call reset(x0) first")

    def observe(self, x) -> None:
        """Step the reference models with the last applied torque and form e(k)."""
        self._check_reset()
        self._x = self._checked_state(x)
        self._k += 1
        self._non_finite.new_step()
        if self._started and not self.disturbance_observer:
            self._models = [(p, self.predictor.step(s, self._applied, p)) for p, s in self._models]
            bad = [p for p, state in self._models if not np.all(np.isfinite(state))]
            if bad and np.all(np.isfinite(self._x)):
                # restart them from the measurement rather than fail every later solve
                self._models = [
                    (p, self._x.copy() if not np.all(np.isfinite(state)) else state)
                    for p, state in self._models
                ]
                self._flag("reference_model", len(bad), params=[p.tolist() for p in bad])
        self._started = True
        self._offset = self._offset_of(self._models[0][1])

    def reference_state(self, params) -> np.ndarray:
        """State (n_x,) of the reference model for ``params``: each params kept at the last
        commit (the committed plan's and its :attr:`Solution.tracked_params`, a robust
        wrapper's scenarios) has its own parallel model; any other starts from the model of
        the committed plan (an adaptive wrapper's updated gain)."""
        self._check_reset()
        params = np.asarray(params, float)
        for p, state in self._models:
            if np.array_equal(p, params):
                return state
        return self._models[0][1]

    def _checked_state(self, x) -> np.ndarray:
        """``x`` as an array; with the disturbance observer it must hold [x, d] (n_x + n_u,)."""
        if self.disturbance_observer:
            return self.predictor.check_estimate(x)
        return np.asarray(x, float)

    def _offset_of(self, model_state) -> np.ndarray:
        if not self.settings_.offset_correction or self.disturbance_observer:
            return np.zeros(self.n_y)
        index = list(self.output_index)
        return self._x[index] - model_state[index]

    def solve(self, x, ref, params, warm_plan=None, deadline=None) -> Solution:
        """Optimize the moves; ``ref`` has shape (preview + 1, n_y), row i = r(k + i), in rad
        (with ``reference_velocities``: (preview + 1, 2 n_y), then the velocities in rad/s;
        with a tool: (preview + 1, n_y + 3), the rest posture then the tool's position, m,
        and with its orientation 9 more, the reference rotation matrix column by column).
        ``deadline`` (absolute :func:`time.perf_counter` time; None: ``time_budget`` from
        now, or no limit) stops the optimizer with the best plan found so far. Changes no
        state (see :class:`~toolbox.controllers.base.Controller`)."""
        self._check_reset()
        start = time.perf_counter()
        if deadline is None:
            deadline = self.deadline(start)
        ref = np.asarray(ref, float)
        s = self.settings_
        shape = (self.preview + 1, n_reference(s, self.n_y, self.tool))
        if ref.shape != shape:
            raise ValueError(f"ref must have shape {shape}, got {ref.shape}")
        params = np.asarray(params, float)
        model_state = self.reference_state(params)
        start_state = model_state if s.prediction_start == "model" else x
        if self.disturbance_observer:  # from the estimate, d held over the horizon
            start_state = self._checked_state(x)
        if self.input_delay:  # the coming sample's input is decided: start one sample ahead
            start_state = self.predictor.step(start_state, self._u_prev, params)
        offset = self._offset_of(model_state)
        packed = self.pack(start_state, self._u_prev, offset, ref[1 + self.input_delay :], params)
        z0 = self._initial_guess(self._plan if warm_plan is None else warm_plan)
        key = params.tobytes()
        result = self.solver_.solve(packed, z0, deadline, carry=self._carried.get(key))
        z, cost = result.z, result.cost
        finite = np.isfinite(cost) and np.all(np.isfinite(z))
        if not (finite and (result.success or result.timed_out)):
            # a plan stopped at the deadline is the best found so far; a failed one is
            # compared with the warm start and with holding the torque
            fast = deadline is not None  # under a budget: the solver's (compiled) cost
            z, cost = self._best_fallback(packed, [z, z0, np.zeros(self.n_z)], fast)
        u = np.clip(self._u_prev + z[: self.n_u], s.torque_min, s.torque_max)
        return Solution(
            u=u,
            params=params,
            cost=cost,
            success=bool(result.success),
            status=result.status,
            n_evals=result.n_evals,
            solve_time=time.perf_counter() - start,
            timed_out=result.timed_out,
            n_non_finite=int(result.n_non_finite > 0 or not np.isfinite(result.cost)),
            plan=(self._u_prev + np.cumsum(z.reshape(-1, self.n_u), axis=0)).ravel(),
            carried={} if result.carry is None else {key: result.carry},
            extra={"offset": offset},
        )

    def commit(self, solution: Solution) -> np.ndarray:
        """Apply the plan; keep the reference models of its params and its tracked params."""
        self._check_reset()
        self._applied = self._u_prev if self.input_delay else np.asarray(solution.u, float).copy()
        self._u_prev = np.asarray(solution.u, float).copy()
        kept: list[tuple[np.ndarray, np.ndarray]] = []
        for p in (solution.params, *solution.tracked_params):
            p = np.asarray(p, float)
            if not any(np.array_equal(p, q) for q, _ in kept):
                kept.append((p.copy(), self.reference_state(p)))
        self._models = kept
        self._offset = solution.extra.get("offset", self._offset)
        if solution.plan is not None:
            self._plan = np.asarray(solution.plan, float).copy()
        self._timed_out = bool(solution.timed_out)
        kept_keys = {p.tobytes() for p, _ in kept}
        self._carried = {k: v for k, v in solution.carried.items() if k in kept_keys}
        if solution.n_non_finite:
            self._flag("cost", solution.n_non_finite, cost=float(solution.cost))
        return self._u_prev.copy()

    @property
    def applied_input(self) -> np.ndarray:
        """Torque (n_u,), N m, held this sample: the last committed (input_delay: the previous)."""
        self._check_reset()
        return self._applied.copy()

    def model_params(self) -> np.ndarray:
        return self.predictor.default_params()

    def diagnostics(self) -> dict:
        """``offset`` (n_y,), ``non_finite`` (events this step) and, with a time
        budget, ``deadline_missed`` (the applied plan's solve was stopped at it)."""
        if self._models is None:
            return {}
        values = {"offset": self._offset.copy(), "non_finite": self._non_finite.count}
        if self.time_budget is not None:
            values["deadline_missed"] = self._timed_out
        return values

    def events(self) -> list[dict]:
        return list(self._events) if self._models is not None else []

    def _flag(self, what: str, count: int, **info) -> None:
        """Count ``count`` non-finite events of kind ``what``; record the first of a run."""
        self._non_finite.flag(what, self._k, self._k * self.dt, count, **info)

    def _initial_guess(self, plan: np.ndarray) -> np.ndarray:
        """Moves following an earlier plan's torques one step on (zeros without warm start); in
        torque, so that it stays right when another plan was applied (robust scenarios)."""
        warm = self.settings_.warm_start
        return shifted_moves(plan, self._u_prev) if warm else np.zeros(self.n_z)

    def _best_fallback(self, packed, candidates, fast=False) -> tuple[np.ndarray, float]:
        """Lowest-objective finite candidate within the move bounds (zeros hold the torque), on
        the VM (as the paper's runs were made) or with ``fast`` through :meth:`Solver.evaluate`
        (compiled: an FCC cost on the VM takes about 1 ms); the objective is the cost plus any
        limits' penalty."""
        vm = self.solver_.problem.objective
        cost = self.solver_.evaluate if fast else (lambda p, z: float(vm(z, p)))
        return best_candidate(candidates, self.solver_.problem, lambda z: cost(packed, z))

    def __repr__(self) -> str:
        return f"NMPC({type(self.predictor).__name__}, {self.optimizer.name})"
