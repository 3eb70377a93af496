"""The NMPC's optimization problem as CasADi Functions: residuals, cost, Gauss-Newton function.

All three take ``(z, P)``: the moves ``z`` (M * n_u,) and the parameter vector
``P = [x (n_x), u_prev (n_u), e (n_y), r (N * n_y), p (n_p)]`` (see
:meth:`toolbox.controllers.nmpc.NMPC.pack`). The settings must be sized
(:meth:`NMPCSettings.sized`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from toolbox.controllers.optimizers.problem import (
    Shooting,
    SoftInequalities,
    moving_states,
    with_newton_step,
)
from toolbox.predictors.base import Predictor

_DEG2 = (180.0 / np.pi) ** 2
#: Weight of the quadratic slack penalty (per deg^2) as a fraction of ``limit_weight``.
QUADRATIC_FRACTION = 0.1


#: Tool positions enter the cost in mm.
_MM = 1000.0


def n_reference(s, n_y: int, tool: ca.Function | None = None) -> int:
    """Reference values per prediction step: the angles, then their velocities with
    ``velocity_weights`` or, with a ``tool`` frame, its position (3, m) and, when it tracks
    an orientation, the reference orientation (9: the rotation matrix, column by column)."""
    if tool is not None:
        return n_y + tool.nnz_out(0)
    return 2 * n_y if s.velocity_weights is not None else n_y


def _checked_reference(s, n_y: int, velocity_index, tool=None) -> int:
    """:func:`n_reference`; ValueError for velocity weights without velocity states or
    with a tool frame."""
    if s.velocity_weights is not None and velocity_index is None:
        raise ValueError("velocity_weights need a state [q, dq] (velocity_index)")
    if s.velocity_weights is not None and tool is not None:
        raise ValueError("velocity_weights track joint velocities; a tool reference has none")
    return n_reference(s, n_y, tool)


def _split(big_p, predictor: Predictor, n_y: int, horizon: int, n_ref: int | None = None) -> list:
    """``P`` split into x0, u_prev, offset, ref (n_ref, N), params."""
    f, n_ref = predictor, n_y if n_ref is None else n_ref
    x0, u_prev, offset, ref, params = ca.vertsplit(
        big_p, np.cumsum([0, f.n_x, f.n_u, n_y, horizon * n_ref, f.n_p]).tolist()
    )
    return [x0, u_prev, offset, ca.reshape(ref, n_ref, horizon), params]


def n_parameters(predictor: Predictor, n_y: int, horizon: int, n_ref: int | None = None) -> int:
    """Length of ``P`` (``n_ref``: reference values per step, n_y by default)."""
    f, n_ref = predictor, n_y if n_ref is None else n_ref
    return f.n_x + f.n_u + n_y + horizon * n_ref + f.n_p


def saturate(u, lo, hi):
    """``u`` clipped entry by entry to the finite ones of the bounds ``lo``, ``hi`` (n_u,)."""
    if np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)):
        return ca.fmin(ca.fmax(u, ca.DM(lo)), ca.DM(hi))
    entries = []
    for i in range(u.numel()):
        v = u[i]
        if np.isfinite(lo[i]):
            v = ca.fmax(v, lo[i])
        if np.isfinite(hi[i]):
            v = ca.fmin(v, hi[i])
        entries.append(v)
    return ca.vertcat(*entries)


def _row_weights(s, tool=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Square roots of the move, tracking (with a tool: posture) and change weights
    (units folded in)."""
    s_t = _DEG2 if s.tracking_unit == "deg" else 1.0
    s_c = _DEG2 if s.change_unit == "deg" else 1.0
    joint = s.posture_weights if tool is not None else s.tracking_weights
    w_t = np.sqrt(s_t * np.asarray(joint, float))
    w_c = np.sqrt(s_c * np.asarray(s.change_weights, float))
    w_r = np.sqrt(np.asarray(s.move_weights, float))
    return w_r, w_t, w_c


def _velocity_weights(s) -> np.ndarray:
    """Square roots of the velocity weights (tracking unit folded in)."""
    s_t = _DEG2 if s.tracking_unit == "deg" else 1.0
    return np.sqrt(s_t * np.asarray(s.velocity_weights, float))


def _tool_weights(s) -> np.ndarray:
    """Square roots of the tool weights, per m (the weights are per mm^2)."""
    return _MM * np.sqrt(np.asarray(s.tool_weights, float))


def _tool_rows(s, y, r):
    """The tracked frame's rows: sqrt(tool_weights) (p - r_p), p in mm, and with an
    orientation (``y`` = [p, vec R], ``r`` = [r_p, vec R_r], 12 each) sqrt(orientation
    weights) times the orientation error vee(R_r' R - R' R_r) / 2 in deg (the rotation
    vector from R_r to R for small errors)."""
    rows = ca.DM(_tool_weights(s)) * (y[:3] - r[:3])
    if y.shape[0] == 3:
        return rows
    rotation, target = ca.reshape(y[3:], 3, 3), ca.reshape(r[3:], 3, 3)
    skew = ca.mtimes(target.T, rotation) - ca.mtimes(rotation.T, target)
    error = 0.5 * ca.vertcat(skew[2, 1], skew[0, 2], skew[1, 0])
    weights = (180.0 / np.pi) * np.sqrt(np.asarray(s.orientation_weights, float))
    return ca.vertcat(rows, ca.DM(weights) * error)


def build_residuals(
    predictor: Predictor,
    s,
    output_index: tuple[int, ...],
    velocity_index: tuple[int, ...] | None = None,
    tool: ca.Function | None = None,
) -> ca.Function:
    """Residuals ``r(z, P)`` with ``J(z, P) = sum(r**2)``, the cost as least squares.

    Rows: sqrt(rho) dtau per move, then per prediction step sqrt(lambda s_t)
    times the tracking errors and sqrt(lambda_d s_c) times the changes (and,
    with ``velocity_weights``, the weighted velocity errors of the states
    ``velocity_index``). With ``tool`` (``q -> p``, the tracked frame's position,
    m; or ``q -> [p, vec R]`` with its orientation) the angles are drawn to the
    reference's posture with ``posture_weights`` instead, the frame's position
    ``tool(th + e)`` to its reference with ``tool_weights`` (per mm^2), and its
    orientation to the reference's with ``orientation_weights`` (per deg^2).
    """
    f, idx = predictor, list(output_index)
    n_u, n_y, n, m = f.n_u, len(idx), s.horizon, s.control_horizon
    n_ref = _checked_reference(s, n_y, velocity_index, tool)
    z = ca.SX.sym("z", m * n_u)
    big_p = ca.SX.sym("P", n_parameters(f, n_y, n, n_ref))
    x0, u_prev, offset, ref, params = _split(big_p, f, n_y, n, n_ref)
    moves = ca.reshape(z, n_u, m)
    lo, hi = np.asarray(s.torque_min, float), np.asarray(s.torque_max, float)
    w_r, w_t, w_c = (ca.DM(w) for w in _row_weights(s, tool))
    rows = [ca.vec(w_r * moves)]
    x, u = x0, u_prev
    angles = x0[idx]
    for i in range(n):
        if i < m:
            u = u + moves[:, i]
        x = f.function(x, saturate(u, lo, hi), params)
        new_angles = x[idx]
        rows += [w_t * (new_angles + offset - ref[:n_y, i]), w_c * (new_angles - angles)]
        if tool is not None:
            rows.append(_tool_rows(s, tool(new_angles + offset), ref[n_y:, i]))
        elif n_ref > n_y:
            rows.append(ca.DM(_velocity_weights(s)) * (x[list(velocity_index)] - ref[n_y:, i]))
        angles = new_angles
    return ca.Function("nmpc_residuals", [z, big_p], [ca.vertcat(*rows)], ["z", "P"], ["r"])


def build_cost(residuals: ca.Function) -> ca.Function:
    """The cost ``J(z, P)`` as the sum of squares of ``residuals``."""
    z = ca.SX.sym("z", residuals.nnz_in(0))
    big_p = ca.SX.sym("P", residuals.nnz_in(1))
    cost = ca.sumsqr(residuals(z, big_p))
    return ca.Function("nmpc_cost", [z, big_p], [cost], ["z", "P"], ["J"])


def build_gauss_newton(
    predictor: Predictor,
    s,
    output_index: tuple[int, ...],
    velocity_index: tuple[int, ...] | None = None,
    tool: ca.Function | None = None,
) -> ca.Function:
    """Cost, gradient, Gauss-Newton Hessian and step ``(z, P) -> (J, g, H, d)``.

    With ``r`` the residuals (:func:`build_residuals`) and ``D = dr/dz``:
    ``J = r'r``, ``g = D'r`` (half the gradient), ``H = D'D`` (half the
    Gauss-Newton Hessian) and ``d = -H^-1 g``, the unconstrained Gauss-Newton
    step (a small QR solve in the same C call). ``D`` comes from forward sensitivities
    ``S(k+1) = A S(k) + B dtau/dz`` chained over the horizon by one small SX
    function per prediction step (the predictor, its Jacobians ``A``, ``B``
    and the step's residual rows), called N times from an MX function: the
    generated C code holds that step function once, so it compiles in
    seconds (the fully expanded Jacobian of the rollout takes minutes of gcc,
    docs/performance.md). The rows are those of :func:`build_residuals`, ``tool``
    included.
    """
    f, idx = predictor, list(output_index)
    n_x, n_u, n_y, n, m = f.n_x, f.n_u, len(idx), s.horizon, s.control_horizon
    n_z, n_ref = m * n_u, _checked_reference(s, n_y, velocity_index, tool)
    lo, hi = np.asarray(s.torque_min, float), np.asarray(s.torque_max, float)
    w_r, w_t, w_c = _row_weights(s, tool)

    # one prediction step with sensitivities: (x, S, u, Su, move, dmove/dz, p, e, r)
    x, sens = ca.SX.sym("x", n_x), ca.SX.sym("S", n_x, n_z)
    u, sens_u = ca.SX.sym("u", n_u), ca.SX.sym("Su", n_u, n_z)
    move, dmove = ca.SX.sym("move", n_u), ca.SX.sym("dmove", n_u, n_z)
    p, e, r = ca.SX.sym("p", f.n_p), ca.SX.sym("e", n_y), ca.SX.sym("r", n_ref)
    u_new = ca.SX.sym("u_new", n_u)
    x_next = f.function(x, saturate(u_new, lo, hi), p)
    moving = moving_states(x_next, x)  # held states (constant disturbances) keep S = 0
    jac_x, jac_u = ca.jacobian(x_next, x[moving]), ca.jacobian(x_next, u_new)
    x_next, jac_x, jac_u = ca.substitute([x_next, jac_x, jac_u], [u_new], [u + move])
    sens_u_next = sens_u + dmove
    sens_next = ca.mtimes(jac_x, sens[moving, :]) + ca.mtimes(jac_u, sens_u_next)
    angles, d_angles = x_next[idx], sens_next[idx, :]
    rows = ca.vertcat(w_t * (angles + e - r[:n_y]), w_c * (angles - x[idx]))
    d_rows = ca.vertcat(
        ca.mtimes(ca.diag(w_t), d_angles), ca.mtimes(ca.diag(w_c), d_angles - sens[idx, :])
    )
    if tool is not None:
        q, r_tool = ca.SX.sym("q", n_y), ca.SX.sym("r_tool", n_ref - n_y)
        tool_rows = _tool_rows(s, tool(q), r_tool)
        with_jacobian = ca.Function(
            "tool_rows", [q, r_tool], [tool_rows, ca.jacobian(tool_rows, q)]
        )
        rows_tool, jacobian = with_jacobian(angles + e, r[n_y:])
        rows = ca.vertcat(rows, rows_tool)
        d_rows = ca.vertcat(d_rows, ca.mtimes(jacobian, d_angles))
    elif n_ref > n_y:
        w_v, vdx = _velocity_weights(s), list(velocity_index)
        rows = ca.vertcat(rows, w_v * (x_next[vdx] - r[n_y:]))
        d_rows = ca.vertcat(d_rows, ca.mtimes(ca.diag(w_v), sens_next[vdx, :]))
    step = ca.Function(
        "nmpc_sens_step",
        [x, sens, u, sens_u, move, dmove, p, e, r],
        [x_next, sens_next, u + move, sens_u_next, rows, d_rows],
    )

    z = ca.MX.sym("z", n_z)
    big_p = ca.MX.sym("P", n_parameters(f, n_y, n, n_ref))
    x0, u_prev, offset, ref, params = _split(big_p, f, n_y, n, n_ref)
    moves = ca.reshape(z, n_u, m)
    xs, ss, us, sus = x0, ca.MX.zeros(n_x, n_z), u_prev, ca.MX.zeros(n_u, n_z)
    res, d_res = [ca.vec(ca.DM(w_r) * moves)], [ca.DM(np.kron(np.eye(m), np.diag(w_r)))]
    zero_move, zero_dmove = ca.DM.zeros(n_u), ca.DM.zeros(n_u, n_z)
    for i in range(n):
        if i < m:
            select = np.zeros((n_u, n_z))
            select[:, i * n_u : (i + 1) * n_u] = np.eye(n_u)
            mv, dmv = moves[:, i], ca.DM(select)
        else:
            mv, dmv = zero_move, zero_dmove
        xs, ss, us, sus, rows_i, d_rows_i = step(
            xs, ss, us, sus, mv, dmv, params, offset, ref[:, i]
        )
        res.append(rows_i)
        d_res.append(d_rows_i)
    res, d_res = ca.vertcat(*res), ca.vertcat(*d_res)
    return with_newton_step(
        "nmpc_gauss_newton", z, big_p, ca.sumsqr(res), ca.mtimes(d_res.T, res),
        ca.mtimes(d_res.T, d_res),
    )  # fmt: skip


def velocity_states(n_x: int, output_index: tuple[int, ...]) -> tuple[int, ...] | None:
    """Indices of the outputs' velocities in a mechanical state ``[q, dq]`` of n_x entries
    (``n_x / 2 + i`` for output i), None if the state is not one (n_x odd)."""
    n_q = n_x // 2
    if n_x % 2 or not all(i < n_q for i in output_index):
        return None
    return tuple(n_q + i for i in output_index)


def soft_limits(
    predictor: Predictor,
    s,
    output_index: tuple[int, ...],
    velocity_index: tuple[int, ...] | None,
    bounds: tuple[np.ndarray, np.ndarray, np.ndarray],
    tool: ca.Function | None = None,
) -> SoftInequalities | None:
    """The limits of :func:`build_limits` with their penalty (``limit_weight`` per deg and
    ``QUADRATIC_FRACTION`` of it per deg^2); None without finite bounds. ``tool``: the
    tracked frame, for the size of ``P``."""
    function = build_limits(predictor, s, output_index, velocity_index, bounds, tool)
    if function is None:
        return None
    jacobian = build_limits_linearization(predictor, s, output_index, velocity_index, bounds, tool)
    weights = (s.limit_weight, QUADRATIC_FRACTION * s.limit_weight)
    return SoftInequalities(function, *weights, linearization_function=jacobian)


def _limit_rows(x, offset, idx, velocity_index, bounds):
    """Rows of :func:`build_limits` for one predicted state ``x`` (any CasADi type)."""
    lower, upper, speed = (np.asarray(b, float) for b in bounds)
    deg, angles, rows = 180.0 / np.pi, x[idx] + offset, []
    rows += [deg * (lower[k] - angles[k]) for k in np.flatnonzero(np.isfinite(lower))]
    rows += [deg * (angles[k] - upper[k]) for k in np.flatnonzero(np.isfinite(upper))]
    for k in np.flatnonzero(np.isfinite(speed)):
        v = x[velocity_index[k]]
        rows += [deg * (v - speed[k]), deg * (-v - speed[k])]
    return ca.vertcat(*rows)


def build_limits_linearization(
    predictor: Predictor,
    s,
    output_index: tuple[int, ...],
    velocity_index: tuple[int, ...] | None,
    bounds: tuple[np.ndarray, np.ndarray, np.ndarray],
    tool: ca.Function | None = None,
) -> ca.Function:
    """``(z, P) -> (g, G)``: the rows of :func:`build_limits` and their Jacobian ``dg/dz``.

    As :func:`build_gauss_newton`, from forward sensitivities chained over the
    horizon by one SX function per prediction step (fast on the VM and to compile),
    not from the Jacobian of the expanded rollout.
    """
    f, idx = predictor, list(output_index)
    n_x, n_u, n_y, n, m = f.n_x, f.n_u, len(idx), s.horizon, s.control_horizon
    n_z, n_ref = m * n_u, n_reference(s, n_y, tool)
    lo, hi = np.asarray(s.torque_min, float), np.asarray(s.torque_max, float)
    x, sens = ca.SX.sym("x", n_x), ca.SX.sym("S", n_x, n_z)
    u, sens_u = ca.SX.sym("u", n_u), ca.SX.sym("Su", n_u, n_z)
    move, dmove = ca.SX.sym("move", n_u), ca.SX.sym("dmove", n_u, n_z)
    p, e, u_new = ca.SX.sym("p", f.n_p), ca.SX.sym("e", n_y), ca.SX.sym("u_new", n_u)
    x_next = f.function(x, saturate(u_new, lo, hi), p)
    jac_x, jac_u = ca.jacobian(x_next, x), ca.jacobian(x_next, u_new)
    x_next, jac_x, jac_u = ca.substitute([x_next, jac_x, jac_u], [u_new], [u + move])
    sens_next = ca.mtimes(jac_x, sens) + ca.mtimes(jac_u, sens_u + dmove)
    state = ca.SX.sym("state", n_x)
    rows = _limit_rows(state, e, idx, velocity_index, bounds)
    d_rows = ca.jacobian(rows, state) @ sens_next  # the rows are linear in the state
    rows = ca.substitute(rows, state, x_next)
    step = ca.Function(
        "nmpc_limit_step",
        [x, sens, u, sens_u, move, dmove, p, e],
        [x_next, sens_next, u + move, sens_u + dmove, rows, d_rows],
    )
    z = ca.MX.sym("z", n_z)
    big_p = ca.MX.sym("P", n_parameters(f, n_y, n, n_ref))
    x0, u_prev, offset, _, params = _split(big_p, f, n_y, n, n_ref)
    moves = ca.reshape(z, n_u, m)
    xs, ss, us, sus = x0, ca.MX.zeros(n_x, n_z), u_prev, ca.MX.zeros(n_u, n_z)
    g, d_g = [], []
    for i in range(n):
        select = np.zeros((n_u, n_z))
        if i < m:
            select[:, i * n_u : (i + 1) * n_u] = np.eye(n_u)
        mv = moves[:, i] if i < m else ca.DM.zeros(n_u)
        xs, ss, us, sus, rows_i, d_rows_i = step(xs, ss, us, sus, mv, ca.DM(select), params, offset)
        g.append(rows_i)
        d_g.append(d_rows_i)
    return ca.Function(
        "nmpc_limits_linearization", [z, big_p], [ca.vertcat(*g), ca.densify(ca.vertcat(*d_g))],
        ["z", "P"], ["g", "G"],
    )  # fmt: skip


def build_limits(
    predictor: Predictor,
    s,
    output_index: tuple[int, ...],
    velocity_index: tuple[int, ...] | None,
    bounds: tuple[np.ndarray, np.ndarray, np.ndarray],
    tool: ca.Function | None = None,
) -> ca.Function | None:
    """Limit violations ``g(z, P)`` (deg, deg/s), the soft constraints ``g <= 0``; None if none.

    Rows per prediction step i = 1..N: ``lower - (th + e)`` and ``(th + e) -
    upper`` for each finite position bound (the angle as the tracking term
    sees it, with the offset e(k)), then ``dth - max`` and ``-dth - max`` for
    each finite speed bound (states ``velocity_index``).

    Parameters
    ----------
    bounds : tuple of ndarray (n_y,)
        Lower and upper angles (rad) and speeds (rad/s), from
        :meth:`NMPCSettings.limit_bounds`; -inf/inf where there is none.
    """
    lower, upper, speed = (np.asarray(b, float) for b in bounds)
    if not (np.isfinite(lower).any() or np.isfinite(upper).any() or np.isfinite(speed).any()):
        return None
    if np.isfinite(speed).any() and velocity_index is None:
        raise ValueError("velocity limits need a state [q, dq] (velocity_index)")
    f, idx = predictor, list(output_index)
    n_u, n_y, n, m = f.n_u, len(idx), s.horizon, s.control_horizon
    n_ref = n_reference(s, n_y, tool)
    z = ca.SX.sym("z", m * n_u)
    big_p = ca.SX.sym("P", n_parameters(f, n_y, n, n_ref))
    x0, u_prev, offset, _, params = _split(big_p, f, n_y, n, n_ref)
    moves = ca.reshape(z, n_u, m)
    lo, hi = np.asarray(s.torque_min, float), np.asarray(s.torque_max, float)
    rows, x, u = [], x0, u_prev
    for i in range(n):
        if i < m:
            u = u + moves[:, i]
        x = f.function(x, saturate(u, lo, hi), params)
        rows.append(_limit_rows(x, offset, idx, velocity_index, bounds))
    return ca.Function("nmpc_limits", [z, big_p], [ca.vertcat(*rows)], ["z", "P"], ["g"])


def build_shooting(
    predictor: Predictor,
    s,
    output_index: tuple[int, ...],
    velocity_index: tuple[int, ...] | None = None,
    bounds: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    tool: ca.Function | None = None,
) -> Shooting:
    """The cost of :func:`build_residuals` in multiple-shooting form, one stage per sample.

    A stage's state is ``[x, u]`` (n_x + n_u): the model's state and the torque
    held, N m (the torque is a state so that a move is a stage's control and the
    change weights need no state from two stages). Stage k's control is the move
    ``dtau(k)``, zero from stage M on; its rows are those of prediction step k+1
    (with the move's row, and the velocity or tool rows of :func:`build_residuals`),
    so the stages' sum of squares is ``J(z, P)``. Stage parameters ``q_k = [e (n_y),
    r(k+1) (n_ref, :func:`n_reference`), p (n_p)]``.

    With finite ``bounds`` (as :func:`build_limits` takes them) the stages carry
    the limits: the rows of :func:`build_limits` at prediction step k+1 are those
    of the state ``s_{k+1}`` that stage k reaches, with stage k's parameters (linear
    in the state), so that they stack to ``g(z, P)`` along the forward simulation.
    """
    f, idx = predictor, list(output_index)
    n_x, n_u, n_y, n = f.n_x, f.n_u, len(idx), s.horizon
    n_ref = _checked_reference(s, n_y, velocity_index, tool)
    lo, hi = np.asarray(s.torque_min, float), np.asarray(s.torque_max, float)
    w_r, w_t, w_c = (ca.DM(w) for w in _row_weights(s, tool))
    state, move = ca.SX.sym("s", n_x + n_u), ca.SX.sym("v", n_u)
    q = ca.SX.sym("q", n_y + n_ref + f.n_p)
    x, u = state[:n_x], state[n_x:]
    e, r, p = q[:n_y], q[n_y : n_y + n_ref], q[n_y + n_ref :]
    u_new = u + move
    x_next = f.function(x, saturate(u_new, lo, hi), p)
    angles = x_next[idx]
    rows = [w_r * move, w_t * (angles + e - r[:n_y]), w_c * (angles - x[idx])]
    if tool is not None:
        rows.append(_tool_rows(s, tool(angles + e), r[n_y:]))
    elif n_ref > n_y:
        rows.append(ca.DM(_velocity_weights(s)) * (x_next[list(velocity_index)] - r[n_y:]))
    stage = ca.Function(
        "nmpc_stage", [state, move, q], [ca.vertcat(x_next, u_new), ca.vertcat(*rows)],
        ["s", "v", "q"], ["s_next", "r"],
    )  # fmt: skip
    limits = None
    if bounds is not None and any(np.isfinite(b).any() for b in bounds):
        if np.isfinite(bounds[2]).any() and velocity_index is None:
            raise ValueError("velocity limits need a state [q, dq] (velocity_index)")
        g = _limit_rows(x, e, idx, velocity_index, bounds)
        limits = ca.Function("nmpc_stage_limits", [state, q], [g], ["s", "q"], ["g"])
    big_p = ca.SX.sym("P", n_parameters(f, n_y, n, n_ref))
    x0, u_prev, offset, ref, params = _split(big_p, f, n_y, n, n_ref)
    initial = ca.Function("nmpc_initial", [big_p], [ca.vertcat(x0, u_prev)], ["P"], ["s0"])
    stage_q = ca.vertcat(ca.repmat(offset, 1, n), ref, ca.repmat(params, 1, n))
    stage_params = ca.Function("nmpc_stage_params", [big_p], [stage_q], ["P"], ["Q"])
    return Shooting(initial, stage, stage_params, s.control_horizon, limits)


def shifted_moves(plan, u_prev) -> np.ndarray:
    """Moves (n_z,) that follow a plan's torques (M x n_u, flattened) one step on from
    ``u_prev`` (n_u,), N m; the last planned torque is held."""
    u_prev = np.asarray(u_prev, float)
    torques = np.asarray(plan, float).reshape(-1, len(u_prev))
    shifted = np.vstack([torques[1:], torques[-1:]])
    return np.diff(np.vstack([u_prev, shifted]), axis=0).ravel()


def best_candidate(candidates, problem, cost) -> tuple[np.ndarray, float]:
    """The lowest-cost finite candidate, each clipped into the problem's bounds.

    ``cost(z) -> float``; zeros (inf cost) when none is finite.
    """
    best, best_cost = np.zeros(problem.n_z), float("inf")
    for z in candidates:
        z = np.clip(np.nan_to_num(np.asarray(z, float)), problem.lower, problem.upper)
        value = cost(z)
        if np.isfinite(value) and value < best_cost:
            best, best_cost = z, value
    return best, best_cost
