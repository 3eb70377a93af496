"""Predictor from a plant's own equations, discretized with RK4 sub-steps."""

from __future__ import annotations

from dataclasses import dataclass

from toolbox.config_loader import ConfigError, require
from toolbox.models.base import Plant, rk4
from toolbox.models.joint_lock import constrained_rhs
from toolbox.predictors.base import Predictor


@dataclass(frozen=True)
class AnalyticSettings:
    """Analytic predictor: the plant's equations with RK4.

    Attributes
    ----------
    n_substeps : int
        RK4 sub-steps per sample.
    lock_mask : bool
        Take a mask of locked joints among the model's parameters (``free``, 1 per
        joint: 1 moves, 0 locked), so that a lock-aware controller plans with a
        locked joint in the same function (an arm with a rigid-body model only).
    input_bias : bool
        Take one additive torque per actuator among the parameters (``bias``, N m: the
        model sees ``gain * u + bias``), so that a wrapper plans with the biases a
        diagnoser estimates (``diagnoser: {type: momentum, bias: true}``).
    """

    n_substeps: int = 3
    lock_mask: bool = False
    input_bias: bool = False

    def __post_init__(self):
        require(self.n_substeps >= 1, "n_substeps", f"must be >= 1, got {self.n_substeps}")

    def build(self, ctx) -> AnalyticPredictor:
        """Predictor ``analytic``: ``ctx.plant``'s equations."""
        if self.lock_mask and ctx.plant.rigid_body_terms() is None:
            raise ConfigError(
                "lock_mask",
                f"needs an arm with a rigid-body model (M(q), n(q, dq)); "
                f"{type(ctx.plant).__name__} has none",
            )
        return AnalyticPredictor(
            ctx.plant,
            n_substeps=self.n_substeps,
            lock_mask=self.lock_mask,
            input_bias=self.input_bias,
        )


class AnalyticPredictor(Predictor):
    """The plant's CasADi right-hand side integrated over one sample.

    Parameters
    ----------
    plant : Plant
        Source of the equations and labels (its faults are ignored).
    dt : float, optional
        Sampling period in s; the plant's by default.
    n_substeps : int
        RK4 sub-steps per sample (3 is accurate to about 1e-6 rad per sample).
    lock_mask : bool
        Add the ``free`` parameters (n_q,): joints with ``free == 0`` are held
        (:func:`~toolbox.models.joint_lock.constrained_rhs`; a joint's rate in the
        state it starts from is kept, its acceleration is 0). The plant needs
        :meth:`~toolbox.models.base.Plant.rigid_body_terms`.
    input_bias : bool
        Add the ``bias`` parameters (n_u,), N m: the model sees ``gain * u + bias``.
    """

    def __init__(
        self,
        plant: Plant,
        dt: float | None = None,
        n_substeps: int = 3,
        lock_mask: bool = False,
        input_bias: bool = False,
    ):
        if int(n_substeps) < 1:
            raise ValueError(f"n_substeps must be >= 1, got {n_substeps!r}")
        self.plant = plant
        self.n_substeps = int(n_substeps)
        self.state_labels = plant.state_labels
        self.input_labels = plant.input_labels
        self.input_bias = bool(input_bias)
        self._rigid_body = plant.rigid_body_terms() if lock_mask else None
        if lock_mask and self._rigid_body is None:
            raise ValueError(f"lock_mask needs a plant with a rigid-body model, got {plant!r}")
        super().__init__(plant.dt if dt is None else dt)

    @property
    def lock_mask(self) -> bool:
        return self._rigid_body is not None

    @property
    def parameters(self) -> dict[str, slice]:
        parts, end = {"gain": slice(0, self.n_u)}, self.n_u
        if self.input_bias:
            parts["bias"], end = slice(end, end + self.n_u), end + self.n_u
        if self.lock_mask:
            n_q = self._rigid_body[0].size1_out(0)
            parts["free"] = slice(end, end + n_q)
        return parts

    def expression(self, x, u, p):
        parts = self.parameters
        torque = p[parts["gain"]] * u
        if self.input_bias:
            torque = torque + p[parts["bias"]]
        if not self.lock_mask:
            return rk4(self.plant.rhs_symbolic, x, torque, self.dt, self.n_substeps)
        mass, bias = self._rigid_body
        free = p[parts["free"]]
        return rk4(
            lambda xs, us: constrained_rhs(mass, bias, xs, us, free),
            x,
            torque,
            self.dt,
            self.n_substeps,
        )

    def __repr__(self) -> str:
        plant = type(self.plant).__name__
        extra = (", input_bias=True" if self.input_bias else "") + (
            ", lock_mask=True" if self.lock_mask else ""
        )
        return f"AnalyticPredictor({plant}, dt={self.dt}, n_substeps={self.n_substeps}{extra})"
