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
"""

from __future__ import annotations

import casadi as ca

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
