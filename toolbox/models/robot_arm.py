"""Torque-driven 2-DOF robot arm in a vertical plane (point masses at the link tips)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from toolbox.models.base import Plant
from toolbox.models.faults import ActuatorFault


@dataclass(frozen=True)
class ArmParams:
    """Physical parameters of the arm (the paper's section 1).

    Attributes
    ----------
    m1, m2 : float
        Tip masses in kg.
    l1, l2 : float
        Link lengths in m.
    beta : float
        Viscous friction plus back-EMF per joint, N m s/rad.
    g : float
        Gravity, m/s^2.
    """

    m1: float = 5.0
    m2: float = 5.0
    l1: float = 0.3
    l2: float = 0.3
    beta: float = 5.0
    g: float = 9.81

    def __post_init__(self):
        for name in ("m1", "m2", "l1", "l2"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ArmParams.{name} must be > 0, got {getattr(self, name)!r}")
        if not self.beta >= 0:
            raise ValueError(f"ArmParams.beta must be >= 0, got {self.beta!r}")

    def build(self, ctx) -> RobotArm2DOF:
        """The arm with ``ctx.dt``, ``ctx.faults`` and ``ctx.n_substeps`` (plant ``robot_arm``)."""
        return RobotArm2DOF(self, dt=ctx.dt, faults=ctx.faults, n_substeps=ctx.n_substeps)


class RobotArm2DOF(Plant):
    """2-DOF arm ``M(th) ddth + V(th, dth) + G(th) + F(dth) = g_act * tau``.

    State ``[th1, th2, dth1, dth2]`` (rad, rad/s): th1 from the downward vertical,
    th2 relative to link 1. Input ``[tau1, tau2]`` in N m. Outputs: the two angles.

    Frames (:meth:`frame_position`): ``elbow`` and ``tip``, the two point masses. The arm
    moves in the world's x/z plane, z up against gravity and the shoulder at the origin:
    ``elbow = l1 (sin th1, 0, -cos th1)``, ``tip = elbow + l2 (sin(th1 + th2), 0,
    -cos(th1 + th2))`` (positive angles swing the arm from hanging down towards +x).

    The Coriolis/centrifugal term of joint 2 is ``m2 l1 l2 sin(th2) dth1^2``, as the
    Lagrangian gives; the paper prints ``dth2^2`` there, which does not conserve
    energy (docs/decisions.md, A1).

    Parameters
    ----------
    params : ArmParams, optional
        Physical parameters; the paper's by default.
    dt : float
        Sampling period in s.
    faults : sequence of ActuatorFault
        Actuator faults the plant applies.
    n_substeps : int
        RK4 sub-steps per sample (20 keeps the angle error below 4e-9 rad per sample;
        10 gives 6e-8).
    """

    state_labels = ("th1", "th2", "dth1", "dth2")
    state_units = ("rad", "rad", "rad/s", "rad/s")
    input_labels = ("tau1", "tau2")
    input_units = ("N m", "N m")
    output_labels = ("th1", "th2")
    output_index = (0, 1)
    frames = ("elbow", "tip")

    def __init__(
        self,
        params: ArmParams | None = None,
        dt: float = 0.015,
        faults: Sequence[ActuatorFault] = (),
        n_substeps: int = 20,
    ):
        self.params = ArmParams() if params is None else params
        super().__init__(dt=dt, faults=faults, n_substeps=n_substeps)

    @property
    def input_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Actuator limits, N m: +-120 on tau1, +-60 on tau2 (the paper's bounds)."""
        return np.array([-120.0, -60.0]), np.array([120.0, 60.0])

    def mass_matrix(self, th2):
        """Inertia matrix M(th2), 2x2 CasADi expression."""
        p = self.params
        c2 = ca.cos(th2)
        m12 = p.m2 * p.l2**2 + p.m2 * p.l1 * p.l2 * c2
        m11 = p.m2 * p.l2**2 + 2 * p.m2 * p.l1 * p.l2 * c2 + p.l1**2 * (p.m1 + p.m2)
        return ca.vertcat(ca.horzcat(m11, m12), ca.horzcat(m12, p.m2 * p.l2**2))

    def bias_torques(self, x):
        """V + G + F: Coriolis/centrifugal, gravity and friction torques, (2,) expression."""
        p = self.params
        th1, th2, dth1, dth2 = x[0], x[1], x[2], x[3]
        h = p.m2 * p.l1 * p.l2 * ca.sin(th2)
        coriolis = ca.vertcat(-h * dth2**2 - 2 * h * dth1 * dth2, h * dth1**2)
        s12 = ca.sin(th1 + th2)
        gravity = ca.vertcat(
            p.m2 * p.l2 * p.g * s12 + (p.m1 + p.m2) * p.l1 * p.g * ca.sin(th1),
            p.m2 * p.l2 * p.g * s12,
        )
        return coriolis + gravity + p.beta * ca.vertcat(dth1, dth2)

    def rigid_body_terms(self) -> tuple[ca.Function, ca.Function]:
        """``mass(q)`` (2, 2) and ``bias(x)`` (2,): :meth:`mass_matrix` and :meth:`bias_torques`."""
        q, x = ca.SX.sym("q", 2), ca.SX.sym("x", 4)
        return (
            ca.Function("mass", [q], [self.mass_matrix(q[1])], ["q"], ["M"]),
            ca.Function("bias", [x], [self.bias_torques(x)], ["x"], ["n"]),
        )

    def _frame_pose(self, frame: str, q):
        """A frame's axes: x along its link, y the world's y (into the plane the
        angles turn in, so that th > 0 turns x from -z toward +x), z = x cross y."""
        p = self.params
        angle = q[0] if frame == "elbow" else q[0] + q[1]
        elbow = p.l1 * ca.vertcat(ca.sin(q[0]), 0, -ca.cos(q[0]))
        position = elbow
        if frame == "tip":
            position = elbow + p.l2 * ca.vertcat(ca.sin(angle), 0, -ca.cos(angle))
        c, s = ca.cos(angle), ca.sin(angle)
        rotation = ca.vertcat(ca.horzcat(s, 0, c), ca.horzcat(0, 1, 0), ca.horzcat(-c, 0, s))
        return position, rotation

    def rhs_symbolic(self, x, u):
        m = self.mass_matrix(x[1])
        rhs = u - self.bias_torques(x)
        det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
        ddth1 = (m[1, 1] * rhs[0] - m[0, 1] * rhs[1]) / det
        ddth2 = (m[0, 0] * rhs[1] - m[1, 0] * rhs[0]) / det
        return ca.vertcat(x[2], x[3], ddth1, ddth2)

    def holding_torque(self, th1: float, th2: float):
        """Torques (N m), shape (2,), that hold the arm still at the given angles (rad)."""

        x = ca.DM([th1, th2, 0.0, 0.0])
        return np.asarray(ca.evalf(self.bias_torques(x))).ravel()

    def energy(self, x) -> float:
        """Kinetic plus potential energy in J of a numeric state (4,)."""

        p = self.params
        th1, th2, dth1, dth2 = np.asarray(x, dtype=float)
        v1 = p.l1 * dth1
        # tip 2 velocity: p2 = l1 (sin th1, -cos th1) + l2 (sin th12, -cos th12)
        vx = p.l1 * np.cos(th1) * dth1 + p.l2 * np.cos(th1 + th2) * (dth1 + dth2)
        vy = p.l1 * np.sin(th1) * dth1 + p.l2 * np.sin(th1 + th2) * (dth1 + dth2)
        kinetic = 0.5 * p.m1 * v1**2 + 0.5 * p.m2 * (vx**2 + vy**2)
        potential = -p.g * ((p.m1 + p.m2) * p.l1 * np.cos(th1) + p.m2 * p.l2 * np.cos(th1 + th2))
        return float(kinetic + potential)

    def __repr__(self) -> str:
        return f"RobotArm2DOF(dt={self.dt}, faults={list(self.faults)})"
