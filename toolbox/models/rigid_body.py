"""Fixed-base rigid-body dynamics in CasADi SX on a serial chain (Featherstone).

:func:`rnea` (inverse dynamics, hence ``h(q, dq) = C dq + g``), :func:`crba` (the mass
matrix) and :func:`aba` (articulated bodies) over a
:class:`~toolbox.models.serial_chain.SerialChain`. :func:`forward_dynamics` solves
``M ddq = tau - h`` (CRBA, RNEA and :func:`ldl_solve` by default, the shorter expression,
or the ABA) and takes a mask of free joints, so that an actuated joint can be locked in
the same expression (a joint that locks during a run).

Conventions: spatial vectors ``[angular (3); linear (3)]``, the root link fixed at the
world origin, gravity along its -z axis; each joint turns about its body's +z.
"""

from __future__ import annotations

import casadi as ca

from toolbox.models.serial_chain import SerialChain

# ---- recursive algorithms (SX); spatial vectors as pairs of 3-vectors -----------------

_EZ = ca.DM([0.0, 0.0, 1.0])


def _transforms(chain: SerialChain, q):
    """Per joint (E, r): E rotates body i-1's coordinates into body i's, r (m) is joint
    i's origin in body i-1."""
    out = []
    for i in range(chain.n):
        c, s = ca.cos(q[i]), ca.sin(q[i])
        rz_t = ca.vertcat(ca.horzcat(c, s, 0), ca.horzcat(-s, c, 0), ca.horzcat(0, 0, 1))
        out.append((ca.mtimes(rz_t, ca.DM(chain.rotations[i].T)), ca.DM(chain.positions[i])))
    return out


def _motion(e, r, w, v):
    """X v: a motion vector (w, v) of the parent frame in the child frame."""
    return ca.mtimes(e, w), ca.mtimes(e, v - ca.cross(r, w))


def _force_back(e, r, n, f):
    """X^T f: a force (n, f) of the child frame in the parent frame."""
    f_parent = ca.mtimes(e.T, f)
    return ca.mtimes(e.T, n) + ca.cross(r, f_parent), f_parent


def _spin(w, rate):
    """w x (e_z rate), the cross product with the joint's motion."""
    return ca.vertcat(w[1] * rate, -w[0] * rate, 0)


def _inertia_times(chain: SerialChain, i: int, w, v):
    """I_i (w, v): the body's momentum (n, f) for the motion (w, v)."""
    h = ca.DM(chain.first_moment[i])
    return ca.mtimes(ca.DM(chain.inertia[i]), w) + ca.cross(h, v), chain.mass[i] * v - ca.cross(
        h, w
    )


def _gravity_acceleration(gravity: float):
    """The root's fictitious acceleration that stands for gravity along -z, (w, v)."""
    return ca.DM.zeros(3), ca.DM([0.0, 0.0, gravity])


def rnea(chain: SerialChain, q, dq, ddq, gravity: float):
    """Inverse dynamics tau = M(q) ddq + C(q, dq) dq + g(q), (n,) N m, as an SX column.

    ``gravity`` in m/s^2 along the root's -z (0 leaves g out). Zero ``dq`` or ``ddq``
    (``ca.DM.zeros``) drop their terms from the expression.
    """
    n = chain.n
    transforms = _transforms(chain, q)
    w, v = ca.DM.zeros(3), ca.DM.zeros(3)
    aw, av = _gravity_acceleration(gravity)
    forces = []
    for i, (e, r) in enumerate(transforms):
        w, v = _motion(e, r, w, v)
        aw, av = _motion(e, r, aw, av)
        rate = dq[i]
        aw = aw + _spin(w, rate) + _EZ * ddq[i]
        av = av + _spin(v, rate)
        w = w + _EZ * rate
        n_i, f_i = _inertia_times(chain, i, aw, av)
        p_n, p_f = _inertia_times(chain, i, w, v)
        forces.append([n_i + ca.cross(w, p_n) + ca.cross(v, p_f), f_i + ca.cross(w, p_f)])
    tau = [None] * n
    for i in reversed(range(n)):
        n_i, f_i = forces[i]
        tau[i] = n_i[2]
        if i > 0:
            e, r = transforms[i]
            back_n, back_f = _force_back(e, r, n_i, f_i)
            forces[i - 1][0] = forces[i - 1][0] + back_n
            forces[i - 1][1] = forces[i - 1][1] + back_f
    return ca.vertcat(*tau)


def _skew(x):
    return ca.vertcat(
        ca.horzcat(0, -x[2], x[1]), ca.horzcat(x[2], 0, -x[0]), ca.horzcat(-x[1], x[0], 0)
    )


def crba(chain: SerialChain, q):
    """Joint-space inertia matrix M(q), (n, n) kg m^2, by composite rigid bodies."""
    n = chain.n
    transforms = _transforms(chain, q)
    mass = list(chain.mass)
    first = [ca.DM(h) for h in chain.first_moment]
    inertia = [ca.DM(i) for i in chain.inertia]
    for i in reversed(range(1, n)):  # composite inertia of body i into body i-1
        e, r = transforms[i]
        rot = e.T
        h = ca.mtimes(rot, first[i])
        rx, hx = _skew(r), _skew(h)
        inertia[i - 1] = (
            inertia[i - 1]
            + ca.mtimes([rot, inertia[i], e])
            - ca.mtimes(rx, hx)
            - ca.mtimes(hx, rx)
            - mass[i] * ca.mtimes(rx, rx)
        )
        first[i - 1] = first[i - 1] + mass[i] * r + h
        mass[i - 1] = mass[i - 1] + mass[i]
    m = ca.SX.zeros(n, n)
    for i in range(n):
        # force of body i's composite inertia under a unit rate of joint i
        f_n, f_f = inertia[i][:, 2], -ca.cross(first[i], _EZ)
        m[i, i] = f_n[2]
        for j in reversed(range(i)):
            e, r = transforms[j + 1]
            f_n, f_f = _force_back(e, r, f_n, f_f)
            m[i, j] = f_n[2]
            m[j, i] = f_n[2]
    return m


def _spatial_inertia(chain: SerialChain, i: int) -> ca.DM:
    h = _skew(ca.DM(chain.first_moment[i]))
    return ca.blockcat([[ca.DM(chain.inertia[i]), h], [-h, chain.mass[i] * ca.DM.eye(3)]])


def _plucker(e, r):
    """The 6x6 motion transform of (E, r)."""
    return ca.blockcat([[e, ca.DM.zeros(3, 3)], [-ca.mtimes(e, _skew(r)), e]])


def aba(chain: SerialChain, q, dq, tau, gravity: float, free=None):
    """Forward dynamics ddq (n,) rad/s^2 by the articulated-body algorithm.

    ``free`` (n,), 1 for a joint that moves and 0 for one that is locked (its rate must
    be 0): a locked joint's acceleration is 0 and it passes its load on as a rigid
    connection, which is the chain with that joint made fixed. None: every joint moves.
    """
    n = chain.n
    transforms = _transforms(chain, q)
    xs = [_plucker(e, r) for e, r in transforms]
    w, v = ca.DM.zeros(3), ca.DM.zeros(3)
    bias, art, p = [], [], []
    for i, (e, r) in enumerate(transforms):
        w, v = _motion(e, r, w, v)
        rate = dq[i]
        bias.append(ca.vertcat(_spin(w, rate), _spin(v, rate)))
        w = w + _EZ * rate
        p_n, p_f = _inertia_times(chain, i, w, v)
        p.append(ca.vertcat(ca.cross(w, p_n) + ca.cross(v, p_f), ca.cross(w, p_f)))
        art.append(_spatial_inertia(chain, i))
    u_col, d_inv, u_force = [None] * n, [None] * n, [None] * n
    for i in reversed(range(n)):
        u_col[i] = art[i][:, 2]
        d = u_col[i][2]
        force = tau[i] - p[i][2]
        if free is not None:
            u_col[i] = free[i] * u_col[i]
            d = free[i] * d + (1 - free[i])
            force = free[i] * force
        d_inv[i], u_force[i] = 1 / d, force
        if i > 0:
            art_a = art[i] - ca.mtimes(u_col[i], u_col[i].T) * d_inv[i]
            p_a = p[i] + ca.mtimes(art_a, bias[i]) + u_col[i] * (force * d_inv[i])
            art[i - 1] = art[i - 1] + ca.mtimes([xs[i].T, art_a, xs[i]])
            p[i - 1] = p[i - 1] + ca.mtimes(xs[i].T, p_a)
    aw, av = _gravity_acceleration(gravity)
    a = ca.vertcat(aw, av)
    ddq = [None] * n
    for i in range(n):
        a = ca.mtimes(xs[i], a) + bias[i]
        ddq[i] = (u_force[i] - ca.mtimes(u_col[i].T, a)) * d_inv[i]
        a = a + ca.vertcat(0, 0, ddq[i], 0, 0, 0)
    return ca.vertcat(*ddq)


def ldl_solve(m, b):
    """x = M^-1 b for a symmetric positive definite M (n, n) by M = L D L^T (SX)."""
    n = m.shape[0]
    low = [[None] * n for _ in range(n)]
    diag = [None] * n
    for j in range(n):
        scaled = [low[j][k] * diag[k] for k in range(j)]
        diag[j] = m[j, j] - sum((scaled[k] * low[j][k] for k in range(j)), ca.SX(0))
        inverse = 1 / diag[j]
        for i in range(j + 1, n):
            low[i][j] = (
                m[i, j] - sum((low[i][k] * scaled[k] for k in range(j)), ca.SX(0))
            ) * inverse
    y = [None] * n
    for i in range(n):
        y[i] = b[i] - sum((low[i][k] * y[k] for k in range(i)), ca.SX(0))
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = y[i] / diag[i] - sum((low[k][i] * x[k] for k in range(i + 1, n)), ca.SX(0))
    return ca.vertcat(*x)


def forward_dynamics(chain: SerialChain, q, dq, tau, gravity: float, free=None, method="crba"):
    """ddq (n,) rad/s^2 of the torques ``tau`` (n,) N m.

    ``method``: ``"crba"`` (mass matrix, RNEA bias, L D L^T solve; the default, the
    smaller expression up to seven joints) or ``"aba"`` (articulated bodies). ``free``
    (n,) masks locked joints (1 moves, 0 locked at its position, its rate 0), see
    :func:`aba`.
    """
    if method == "aba":
        return aba(chain, q, dq, tau, gravity, free)
    if method != "crba":
        raise ValueError(f"method must be 'crba' or 'aba', got {method!r}")
    n = chain.n
    m = crba(chain, q)
    rhs = tau - rnea(chain, q, dq, ca.DM.zeros(n), gravity)
    if free is not None:  # locked rows and columns become the identity, their torque 0
        mask = ca.diag(free)
        m = ca.mtimes([mask, m, mask]) + ca.diag(1 - free)
        rhs = free * rhs
    return ldl_solve(m, rhs)
