"""Locked joints: an arm's dynamics with some joints held, or braked along a given motion.

A joint that locks is a constraint on the motion, not a torque: its coordinate
follows a prescribed acceleration (a brake's deceleration, then 0 at rest) and the
other joints carry its reaction. With the free joints F and the locked joints L of
``M(q) ddq + n(q, dq) = u``,

    ddq_L = a_L,    M_FF ddq_F = u_F - n_F - M_FL a_L,

the reduced model of the arm with the locked joints made fixed (at rest, a_L = 0).
:func:`constrained_rhs` writes it with a mask ``free`` (1: moves, 0: locked) in one
CasADi expression, so that the same function serves every lock pattern: the plant's
simulation of a ``lock`` fault, and a prediction model with a lock mask among its
parameters.

:class:`LockFault` is the fault (``{type: lock, joint, start_time, brake_time}``) and
:class:`JointLocks` what a plant keeps of its locks from sample to sample (which joints
are locked, their brakes, their rest angles); the plant's step with the mask is
:attr:`toolbox.models.base.Plant.lock_step_function`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from toolbox.config_loader import ConfigError, require
from toolbox.models.rigid_body import ldl_solve


def constrained_rhs(mass: ca.Function, bias: ca.Function, x, u, free, accel=None):
    """dx/dt of an arm ``M(q) ddq + n(q, dq) = u`` whose joints with ``free == 0`` are locked.

    Parameters
    ----------
    mass, bias : ca.Function
        ``mass(q) -> M`` (n, n), kg m^2, and ``bias(x) -> n`` (n,), N m, as
        :meth:`toolbox.models.base.Plant.rigid_body_terms` gives them.
    x : CasADi column (2 n,)
        State [q (rad), dq (rad/s)].
    u : CasADi column (n,)
        Torque at the joints, N m (a locked joint's is taken by the lock).
    free : CasADi column (n,)
        1 for a joint that moves, 0 for a locked one (values in between are not a model).
    accel : CasADi column (n,), optional
        Prescribed acceleration of the locked joints, rad/s^2 (a brake's); entries of
        free joints are ignored. None: 0, a joint held at rest.

    Returns
    -------
    CasADi column (2 n,)
        [dq, ddq], with ddq of a locked joint equal to its ``accel``. With every
        joint free, the arm's own dynamics.
    """
    n = u.shape[0]
    q, dq = x[:n], x[n:]
    m = mass(q)
    rhs = u - bias(x)
    if accel is not None:
        prescribed = (1 - free) * accel
        rhs = rhs - ca.mtimes(m, prescribed)
    mask = ca.diag(free)
    reduced = ca.mtimes([mask, m, mask]) + ca.diag(1 - free)
    ddq = ldl_solve(reduced, free * rhs)
    if accel is not None:
        ddq = ddq + prescribed
    return ca.vertcat(dq, ddq)


#: A lock at 2 s begins at the sample computed as 1.999999... s (as the actuator faults).
_EPS = 1e-9


@dataclass(frozen=True)
class LockFault:
    """A joint that brakes to a standstill and stays there (fault type ``lock``).

    From the first sample that starts at or after ``start_time`` the joint decelerates
    at a constant rate, from its velocity at that sample's start to rest, over a whole
    number of samples: as many as fit before ``start_time + brake_time``, at least one.
    It is then held at the angle where it came to rest, its rate exactly 0, for the
    rest of the run. Meanwhile the other joints move under the constraint
    (:func:`constrained_rhs`): the locked joint's torque is taken by the lock and its
    reaction carried by the others. It is not an actuator fault: the actuators'
    effectiveness stays 1 (:func:`toolbox.models.faults.actuator_gains`) and no torque
    is changed (:func:`toolbox.models.faults.deliver`).

    Attributes
    ----------
    joint : int
        Index of the joint that locks (0 is the first, as ``actuator`` of the actuator
        faults).
    start_time : float
        Onset, s (>= 0).
    brake_time : float
        Time from onset to rest, s (>= 0); one sample if shorter than one.
    """

    joint: int = 0
    start_time: float = 8.0
    brake_time: float = 0.05

    def __post_init__(self):
        joint = self.joint
        require(
            isinstance(joint, int) and not isinstance(joint, bool) and joint >= 0,
            "joint",
            f"must be an integer >= 0 (a joint's index), got {joint!r}",
        )
        for key in ("start_time", "brake_time"):
            value = getattr(self, key)
            require(np.isfinite(value) and value >= 0, key, f"must be >= 0 s, got {value!r}")

    def active(self, t: float) -> bool:
        """Whether the lock has begun at time t (s)."""
        return t >= self.start_time - _EPS

    def check(self, plant) -> None:
        """ConfigError (key ``joint``) unless the plant has that joint and can lock it.

        A plant can lock joints when it has a rigid-body model
        (:meth:`~toolbox.models.base.Plant.rigid_body_terms`) or its own lock step
        (:attr:`~toolbox.models.base.Plant.lock_step_function` not None).
        """
        if plant.lock_step_function is None:
            raise ConfigError(
                "joint",
                f"{type(plant).__name__} cannot lock a joint: it has no rigid-body model "
                "(rigid_body_terms() is None) and no lock step of its own",
            )
        if self.joint >= plant.n_u:
            labels = ", ".join(plant.output_labels)
            raise ConfigError(
                "joint", f"the plant has {plant.n_u} joints ({labels}), got {self.joint}"
            )


class JointLocks:
    """What a plant's lock faults do, sample by sample: the mask and the brakes.

    Parameters
    ----------
    faults : sequence of LockFault
        The plant's locks; a joint locks at the first onset among those that name it.
    n : int
        Number of joints.
    dt : float
        Sampling period, s.
    """

    def __init__(self, faults: Sequence[LockFault], n: int, dt: float):
        self.faults = tuple(faults)
        self.n, self.dt = n, dt
        self.reset()

    def reset(self) -> None:
        """Every joint free again (the start of a run)."""
        self.free = np.ones(self.n)
        self.accel = np.zeros(self.n)
        self._left = np.zeros(self.n, dtype=int)  # brake samples to go
        self._rest = np.full(self.n, np.nan)  # angle a joint came to rest at, rad

    @property
    def locked(self) -> np.ndarray:
        """Bool mask (n,) of the joints whose lock has begun (braking or at rest)."""
        return self.free == 0

    def begin(self, t: float, x: np.ndarray) -> bool:
        """Start the locks due at the sample that starts at t (s) in state x (2 n,).

        Returns whether any joint is locked during this sample. A lock begins with the
        joint's rate at t and a constant deceleration to rest over the samples that
        end no later than ``start_time + brake_time`` (at least one).
        """
        for fault in self.faults:
            j = fault.joint
            if self.free[j] and fault.active(t):
                end = fault.start_time + fault.brake_time - t
                samples = max(1, int(np.floor(end / self.dt + _EPS)))
                self.free[j] = 0.0
                self.accel[j] = -x[self.n + j] / (samples * self.dt)
                self._left[j] = samples
        return bool(np.any(self.free == 0))

    def end(self, x_next: np.ndarray) -> np.ndarray:
        """The state after the sample: a joint whose brake ends comes to rest, exactly.

        Its rate is set to 0 (the integration leaves ~1e-16) and its angle is held at
        the rest angle from then on.
        """
        n = self.n
        x_next = np.array(x_next, dtype=float)
        braking = self._left > 0
        self._left[braking] -= 1
        stopped = braking & (self._left == 0)
        self._rest[stopped] = x_next[:n][stopped]
        self.accel[stopped] = 0.0
        resting = (self.free == 0) & (self._left == 0)
        x_next[:n][resting] = self._rest[resting]
        x_next[n:][resting] = 0.0
        return x_next
