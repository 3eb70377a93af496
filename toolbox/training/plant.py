"""What training needs of its plant: states ``[q, dq]``, joint names, and the statics.

Training works on any registered plant with mechanical states ``x = [q (n), dq (n)]``,
torque inputs ``u (n,)`` and dynamics affine in ``u`` (every arm: ``M ddq + h = u``).
The training config's ``plant`` block is a :class:`toolbox.plant_config.PlantBlock`
and :func:`toolbox.plant_config.build_plant` builds it, as for an experiment.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from toolbox.config_loader import require
from toolbox.models.base import Plant


def check_arm(plant: Plant) -> None:
    """ConfigError ``plant`` unless the states of ``plant`` are ``[q, dq]`` with one
    torque per joint (n_x = 2 n_u), as training needs."""
    require(
        plant.n_x == 2 * plant.n_u,
        "plant",
        f"training needs states [q, dq] and one torque per joint; {type(plant).__name__} has "
        f"{plant.n_x} states and {plant.n_u} inputs",
    )


def joint_names(plant: Plant) -> tuple[str, ...]:
    """The joint (angle) labels of a plant with states [q, dq]."""
    return tuple(plant.state_labels[: plant.n_u])


class ArmStatics:
    """Inertia ``M(q)`` and holding torque ``g(q)`` of a plant, from its right-hand side.

    With ``ddq = A(q, dq) u + b(q, dq)`` (affine in u), ``M = A^-1`` and, at rest,
    the torque that holds the arm still is ``-A^-1 b``. Works for any arm plant
    without knowing its parameters.

    Parameters
    ----------
    plant : Plant
        States [q (n), dq (n)], inputs (n,).
    """

    def __init__(self, plant: Plant):
        n = plant.n_u
        q, u = ca.SX.sym("q", n), ca.SX.sym("u", n)
        ddq = plant.rhs_symbolic(ca.vertcat(q, ca.SX.zeros(n)), u)[n:]
        a = ca.jacobian(ddq, u)
        b = ca.substitute(ddq, u, ca.SX.zeros(n))
        self.n = n
        self.function = ca.Function("arm_statics", [q], [ca.inv(a), -ca.solve(a, b)])
        self._maps: dict[int, ca.Function] = {}

    def __call__(self, q) -> tuple[np.ndarray, np.ndarray]:
        """``M (m, n, n)`` and holding torques ``(m, n)`` (N m) at angles q (m, n) (rad)."""
        q = np.atleast_2d(np.asarray(q, float))
        m = len(q)
        if m not in self._maps:
            self._maps[m] = self.function.map(m)
        mass, hold = self._maps[m](q.T)
        mass = np.asarray(mass).reshape(self.n, m, self.n).transpose(1, 0, 2)
        return mass, np.asarray(hold).T
