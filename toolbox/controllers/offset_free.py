"""Offset-free prediction model: a predictor augmented with constant input disturbances.

The standard offset-free formulation (Pannocchia and Rawlings 2003; Maeder,
Borrelli and Morari 2009): the model's state is augmented with one constant
disturbance torque per actuator, ``d`` in N m, added to the torque it is
given,

    [x, d](k + 1) = [f(x, u + d, p), d],

so that a constant unmodelled torque (a bias, a model error, part of a gain
loss at steady state) has a steady state in the model. With n_d = n_u = n_y
(one per joint of an arm) the offset-free conditions hold. An estimator
(the EKF, :mod:`toolbox.estimators.ekf`, which recognises the augmented
states by :attr:`InputDisturbanceModel.disturbance_index`) estimates ``[x, d]``
jointly; the NMPC (``offset: disturbance_observer``) predicts from that
estimate with ``d`` held over the horizon.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from toolbox.predictors.base import Predictor


class InputDisturbanceModel(Predictor):
    """``base`` with n_u constant input-disturbance states appended to its state.

    Parameters
    ----------
    base : Predictor
        The prediction model ``x_next = f(x, u, p)`` (analytic, FCC, ...).

    Attributes
    ----------
    base : Predictor
    n_plant : int
        States of ``base`` (the plant's), the first ``n_plant`` of this model.
    disturbance_index : tuple of int
        Indices of the disturbance states, ``n_plant ... n_plant + n_u - 1``.
    """

    def __init__(self, base: Predictor):
        if not isinstance(base, Predictor):
            raise TypeError(f"base must be a Predictor, got {type(base).__name__}")
        self.base = base
        self.n_plant = base.n_x
        self.state_labels = tuple(base.state_labels) + tuple(f"d_{u}" for u in base.input_labels)
        self.input_labels = tuple(base.input_labels)
        self.disturbance_index = tuple(range(base.n_x, base.n_x + base.n_u))
        super().__init__(base.dt)

    @property
    def parameters(self) -> dict[str, slice]:
        return self.base.parameters

    def default_params(self) -> np.ndarray:
        return self.base.default_params()

    def expression(self, x, u, p):
        plant, d = x[: self.n_plant], x[self.n_plant :]
        return ca.vertcat(self.base.function(plant, u + d, p), d)

    def augment(self, x) -> np.ndarray:
        """A plant state (n_plant,) with zero disturbances, or an augmented one as given."""
        x = np.asarray(x, float)
        if x.shape == (self.n_plant,):
            return np.concatenate([x, np.zeros(len(self.disturbance_index))])
        if x.shape != (self.n_x,):
            raise ValueError(
                f"expected a state of shape ({self.n_plant},) or ({self.n_x},) with the "
                f"disturbances, got {x.shape}"
            )
        return x

    def check_estimate(self, x) -> np.ndarray:
        """``x`` as an array, which must be an estimate [x, d] (n_x,): a ValueError otherwise."""
        x = np.asarray(x, float)
        if x.shape != (self.n_x,):
            raise ValueError(
                f"offset: disturbance_observer: the NMPC needs the estimate [x, d] of shape "
                f"({self.n_x},) (the state and one input disturbance per actuator) "
                f"from an estimator on its model (controller.estimator: {{type: ekf}}), "
                f"got shape {x.shape}"
            )
        return x

    def __repr__(self) -> str:
        return f"InputDisturbanceModel({self.base!r})"
