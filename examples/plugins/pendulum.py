"""A third-party plant plugin: a damped pendulum with one joint, registered as ``damped_pendulum``.

A config names this file under ``plugins:`` (a path relative to the config
file) and the plant under ``plant.type``; see
``examples/configs/pendulum_nominal.yaml`` and docs/architecture.md. Nothing
here is part of the toolbox: it uses only the public :class:`Plant` interface
and :func:`toolbox.registry.register`, as code in another package would.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from toolbox import registry
from toolbox.config_loader import require
from toolbox.models.base import Plant


@dataclass(frozen=True)
class PendulumParams:
    """Physical parameters of the pendulum (the ``plant.params`` block).

    Attributes
    ----------
    mass : float
        Point mass at the tip, kg.
    length : float
        Rod length, m (massless rod).
    damping : float
        Viscous friction at the joint, N m s/rad.
    gravity : float
        Gravitational acceleration, m/s^2.
    torque_max : float
        Actuator limit, N m: the torque lies in [-torque_max, torque_max].
    """

    mass: float = 1.0
    length: float = 0.5
    damping: float = 0.5
    gravity: float = 9.81
    torque_max: float = 10.0

    def __post_init__(self):
        for key in ("mass", "length", "torque_max"):
            require(getattr(self, key) > 0, key, f"must be > 0, got {getattr(self, key)}")
        require(self.damping >= 0, "damping", f"must be >= 0, got {self.damping}")

    def build(self, ctx):
        """The pendulum with the run's sampling period, faults and sub-steps."""
        return DampedPendulum(self, dt=ctx.dt, faults=ctx.faults, n_substeps=ctx.n_substeps)


class DampedPendulum(Plant):
    """``m l^2 th'' = tau - b th' - m g l sin(th)``, th = 0 hanging down; state [th, dth].

    Parameters
    ----------
    params : PendulumParams, optional
        Physical parameters (defaults if None).
    dt, faults, n_substeps :
        As for every :class:`~toolbox.models.base.Plant`.
    """

    state_labels = ("th", "dth")
    state_units = ("rad", "rad/s")
    input_labels = ("tau",)
    input_units = ("N m",)
    output_labels = ("th",)
    output_index = (0,)

    def __init__(self, params: PendulumParams | None = None, dt=0.02, faults=(), n_substeps=4):
        self.params = PendulumParams() if params is None else params
        super().__init__(dt=dt, faults=faults, n_substeps=n_substeps)

    @property
    def input_limits(self) -> tuple[np.ndarray, np.ndarray]:
        limit = self.params.torque_max
        return np.array([-limit]), np.array([limit])

    def rhs_symbolic(self, x, u):
        p = self.params
        inertia = p.mass * p.length**2
        gravity = p.mass * p.gravity * p.length * ca.sin(x[0])
        return ca.vertcat(x[1], (u[0] - p.damping * x[1] - gravity) / inertia)


registry.register("plants", "damped_pendulum", PendulumParams)
