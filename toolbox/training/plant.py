"""The plant of a training config: its ``plant`` block, the plant, and its statics.

Training works on any registered plant with mechanical states ``x = [q (n), dq (n)]``,
torque inputs ``u (n,)`` and dynamics affine in ``u`` (every arm: ``M ddq + h = u``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from toolbox import registry
from toolbox.config_blocks import load_plant_block, plant_params
from toolbox.config_loader import ConfigError, require
from toolbox.models.base import Plant


@dataclass(frozen=True)
class PlantSpec:
    """The plant that makes the data, as in the experiment config's ``plant`` block.

    Attributes
    ----------
    type : str
        Registered plant name (``robot_arm``, ``urdf``, ...).
    dt : float
        Sampling period, s (the network's).
    params : settings dataclass of the plant type
        The type's defaults if not given; for ``urdf`` a relative ``urdf`` file
        is taken from the training config file's folder.
    """

    type: str = "robot_arm"
    dt: float = 0.015
    params: Any = None

    def __post_init__(self):
        require(self.dt > 0, "dt", f"must be > 0 s, got {self.dt}")
        object.__setattr__(self, "params", plant_params(self.type, self.params))

    @classmethod
    def __config_load__(cls, data: Any, path: str) -> PlantSpec:
        return load_plant_block(cls, data, path)


def build_plant(spec: PlantSpec, n_substeps: int = 20, base_dir: str | None = None) -> Plant:
    """The healthy plant of ``spec``; ConfigError ``plant...`` if it cannot be built or
    its states are not ``[q, dq]`` with one torque per joint."""
    folder = Path(base_dir) if base_dir else None
    ctx = registry.BuildContext(base_dir=folder, dt=spec.dt, n_substeps=n_substeps)
    try:
        plant = registry.build("plants", spec.params, ctx)
    except ConfigError as err:
        raise err.within("plant") from None
    except ValueError as err:
        raise ConfigError("plant", str(err)) from None
    require(
        plant.n_x == 2 * plant.n_u,
        "plant",
        f"training needs states [q, dq] and one torque per joint; {spec.type!r} has "
        f"{plant.n_x} states and {plant.n_u} inputs",
    )
    return plant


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
