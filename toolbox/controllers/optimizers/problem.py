"""What a controller hands to an optimizer: a box-bounded cost ``J(z, P)`` and its structure.

The NMPC builds a :class:`Problem` once; :meth:`Optimizer.setup` turns it into
a bound :class:`~toolbox.controllers.optimizers.base.Solver`. The helpers here
build the Gauss-Newton function ``(z, P) -> (J, g, H, d)`` that gradient-based
optimizers use. A problem may carry soft inequalities (:class:`SoftInequalities`,
``g(z, P) <= 0`` with a slack per row and an exact penalty); each optimizer
treats them its own way, all minimizing the same :attr:`Problem.objective`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

#: Optional parts of a :class:`Problem` an optimizer may use (see ``Optimizer.uses``).
OPTIONAL_PARTS = frozenset({"residuals", "gauss_newton", "shooting"})


@dataclass(frozen=True)
class Shooting:
    """The multiple-shooting form of a least-squares :class:`Problem` over N stages.

    Stage k maps a state ``s_k`` (n_s,) and a control ``v_k`` (n_v,) to the next
    state and to residual rows; the cost is the sum of squares of all stages' rows.
    The first ``n_controlled`` stages take the decision variables,
    ``z = [v_0, ..., v_{M-1}]`` (M = ``n_controlled``); the later stages' controls
    are zero. ``J(z, P)`` of the problem is this cost along the forward simulation
    from ``s_0 = initial(P)``.

    With ``limits``, the problem's soft inequalities (:attr:`Problem.inequalities`)
    stage by stage: stage k's rows are ``limits(s_{k+1}, q_k) <= 0``, of the state
    it reaches, each with a slack and the penalty weights of the problem's
    inequalities; along the forward simulation the stages' rows, stacked, are
    ``g(z, P)``.

    Attributes
    ----------
    initial : casadi.Function
        ``P -> s_0`` (n_s,).
    stage : casadi.Function
        ``(s[n_s], v[n_v], q[n_q]) -> (s_next[n_s], r[n_r])``.
    stage_params : casadi.Function
        ``P -> Q`` (n_q, N): column k is stage k's ``q``.
    n_controlled : int
        Stages whose control is a decision variable, 1 <= M <= N.
    limits : casadi.Function or None
        ``(s[n_s], q[n_q]) -> g[n_g]``: the soft inequality rows of a stage's next
        state ``s`` with the stage's parameters ``q``.
    """

    initial: ca.Function
    stage: ca.Function
    stage_params: ca.Function
    n_controlled: int
    limits: ca.Function | None = None

    @property
    def n_stages(self) -> int:
        """Number of stages N."""
        return self.stage_params.size2_out(0)

    @property
    def n_s(self) -> int:
        """Size of a stage's state."""
        return self.stage.nnz_in(0)

    @property
    def n_v(self) -> int:
        """Size of a controlled stage's control."""
        return self.stage.nnz_in(1)

    @property
    def n_g(self) -> int:
        """Soft inequality rows (and slacks) per stage, 0 without ``limits``."""
        return 0 if self.limits is None else self.limits.nnz_out(0)


@dataclass(frozen=True)
class SoftInequalities:
    """Soft constraints ``g(z, P) <= 0``: a slack ``s >= 0`` per row with ``g - s <= 0``.

    The slacks cost ``l1 * sum(s) + l2 * sum(s**2)``: an exact L1 penalty (the
    constraint holds at the optimum when it can and ``l1`` exceeds its
    multiplier) plus a small quadratic one (a unique, smooth slack). Eliminating
    the slacks, ``s = max(g, 0)``, gives the same penalty on the cost
    (:meth:`penalty`), which derivative-free optimizers minimize directly.

    Optimizers that take constraints (IPOPT) add the slacks as variables;
    QP-based ones (the SQP with limits, an RTI scheme) linearize ``g`` with
    :meth:`linearization` and solve each QP in ``(d, s)``.

    Attributes
    ----------
    function : casadi.Function
        ``(z[n_z], P[n_P]) -> g[n_g]``.
    l1, l2 : float
        Weights of the linear and of the quadratic slack penalty, > 0 and >= 0.
    linearization_function : casadi.Function or None
        ``(z, P) -> (g, G)`` as :meth:`linearization` returns, when the problem
        has a faster one than the Jacobian of ``function`` (the NMPC's, from
        forward sensitivities).
    """

    function: ca.Function
    l1: float
    l2: float = 0.0
    linearization_function: ca.Function | None = None

    def __post_init__(self):
        if self.function.n_in() != 2 or self.function.n_out() < 1:
            raise ValueError("function must be a Function (z, P) -> g")
        if not (self.l1 > 0 and self.l2 >= 0):
            raise ValueError(f"needs l1 > 0 and l2 >= 0, got {self.l1} and {self.l2}")

    @property
    def n_g(self) -> int:
        """Number of inequality rows (and slacks)."""
        return self.function.nnz_out(0)

    def penalty(self, g):
        """``l1 sum(max(g, 0)) + l2 sum(max(g, 0)**2)`` of a value or expression ``g``."""
        violation = ca.fmax(g, 0)
        return self.l1 * ca.sum1(violation) + self.l2 * ca.sumsqr(violation)

    def slack_cost(self, slacks):
        """``l1 sum(s) + l2 sum(s**2)`` of slacks ``s >= 0``."""
        return self.l1 * ca.sum1(slacks) + self.l2 * ca.sumsqr(slacks)

    def linearization(self) -> ca.Function:
        """``(z, P) -> (g, G)`` with ``G = dg/dz`` (n_g, n_z), dense."""
        if self.linearization_function is not None:
            return self.linearization_function
        z = ca.SX.sym("z", self.function.nnz_in(0))
        p = ca.SX.sym("P", self.function.nnz_in(1))
        g = self.function(z, p)
        return ca.Function(
            "soft_linearization", [z, p], [g, ca.densify(ca.jacobian(g, z))],
            ["z", "P"], ["g", "G"],
        )  # fmt: skip


@dataclass(frozen=True)
class Problem:
    """Minimize ``cost(z, P)`` subject to ``lower <= z <= upper`` for a given ``P``.

    Attributes
    ----------
    cost : casadi.Function
        ``(z[n_z], P[n_P]) -> J``, a scalar.
    lower, upper : ndarray (n_z,)
        Bounds of the decision variables.
    residuals : casadi.Function or None
        ``(z, P) -> r`` with ``J = sum(r**2)``: the cost is a least-squares sum.
    gauss_newton : casadi.Function or None
        ``(z, P) -> (J, g, H, d)`` with ``g = D'r``, ``H = D'D`` (``D = dr/dz``) and the
        unconstrained Gauss-Newton step ``d = -H^-1 g`` (see :func:`with_newton_step`).
    inequalities : SoftInequalities or None
        Soft constraints ``g(z, P) <= 0``; ``cost``, ``residuals`` and
        ``gauss_newton`` stay those of ``J`` alone, the optimizers minimize
        :attr:`objective`.
    shooting : Shooting or None
        The same cost in multiple-shooting form (stage by stage), for the
        structure-exploiting optimizers.
    """

    cost: ca.Function
    lower: np.ndarray
    upper: np.ndarray
    residuals: ca.Function | None = None
    gauss_newton: ca.Function | None = None
    inequalities: SoftInequalities | None = None
    shooting: Shooting | None = None

    def __post_init__(self):
        if self.cost.n_in() != 2 or self.cost.nnz_out(0) != 1:
            raise ValueError(
                f"cost must be a Function (z, P) -> scalar J, got {self.cost.n_in()} inputs "
                f"and an output of {self.cost.nnz_out(0)} values"
            )
        for key in ("lower", "upper"):
            bound = np.asarray(getattr(self, key), float)
            if bound.shape != (self.n_z,):
                raise ValueError(f"{key} must have shape ({self.n_z},), got {bound.shape}")
            object.__setattr__(self, key, bound)
        if np.any(self.lower > self.upper):
            raise ValueError("lower must be <= upper entry by entry")
        for key in ("residuals", "gauss_newton"):
            function = getattr(self, key)
            if function is not None and (
                function.nnz_in(0) != self.n_z or function.nnz_in(1) != self.n_p
            ):
                raise ValueError(
                    f"{key} must take (z[{self.n_z}], P[{self.n_p}]), got "
                    f"({function.nnz_in(0)}, {function.nnz_in(1)})"
                )
        shooting = self.shooting
        if shooting is not None and (
            shooting.n_controlled * shooting.n_v != self.n_z
            or not 1 <= shooting.n_controlled <= shooting.n_stages
            or shooting.initial.nnz_in(0) != self.n_p
        ):
            raise ValueError(
                f"shooting must have n_controlled (M, 1 <= M <= {shooting.n_stages} stages) "
                f"times {shooting.n_v} controls = n_z ({self.n_z}) and take P[{self.n_p}]; "
                f"got M = {shooting.n_controlled} and P[{shooting.initial.nnz_in(0)}]"
            )

        soft = self.inequalities
        if soft is not None and (
            soft.function.nnz_in(0) != self.n_z or soft.function.nnz_in(1) != self.n_p
        ):
            raise ValueError(
                f"inequalities must take (z[{self.n_z}], P[{self.n_p}]), got "
                f"({soft.function.nnz_in(0)}, {soft.function.nnz_in(1)})"
            )
        if shooting is not None:
            n_g = 0 if soft is None else soft.n_g
            if shooting.n_stages * shooting.n_g != n_g:
                raise ValueError(
                    f"shooting must carry the {n_g} inequality rows stage by stage "
                    f"(Shooting.limits); got {shooting.n_g} per stage over "
                    f"{shooting.n_stages} stages"
                )

    @cached_property
    def objective(self) -> ca.Function:
        """``(z, P) -> J + penalty(max(g, 0))``, what every optimizer minimizes and reports.

        The cost itself without inequalities (the same Function object).
        """
        soft = self.inequalities
        if soft is None:
            return self.cost
        z, p = ca.SX.sym("z", self.n_z), ca.SX.sym("P", self.n_p)
        value = self.cost(z, p) + soft.penalty(soft.function(z, p))
        return ca.Function("objective", [z, p], [value], ["z", "P"], ["J"])

    @cached_property
    def staged_objective(self) -> ca.Function:
        """:attr:`objective` evaluated stage by stage along :attr:`shooting`'s simulation.

        An MX function that calls the stage (and its limits) N times: its generated C
        holds one stage, where :attr:`objective` inlines N copies of the prediction
        step (110,380 instructions on a 7-joint arm against 7,533 for one step), so it
        compiles in seconds and its code stays small enough to run from the caches.
        The same values as :attr:`objective` up to the order of the sums.
        :attr:`objective` itself when there is no :attr:`shooting`.
        """
        shooting, soft = self.shooting, self.inequalities
        if shooting is None:
            return self.objective
        z, p = ca.MX.sym("z", self.n_z), ca.MX.sym("P", self.n_p)
        moves = ca.reshape(z, shooting.n_v, shooting.n_controlled)
        stage_q, state = shooting.stage_params(p), shooting.initial(p)
        rows, limits = [], []
        for k in range(shooting.n_stages):
            move = moves[:, k] if k < shooting.n_controlled else ca.DM.zeros(shooting.n_v)
            state, rows_k = shooting.stage(state, move, stage_q[:, k])
            rows.append(rows_k)
            if shooting.limits is not None:
                limits.append(shooting.limits(state, stage_q[:, k]))
        value = ca.sumsqr(ca.vertcat(*rows))
        if soft is not None:
            value += soft.penalty(ca.vertcat(*limits))
        return ca.Function("staged_objective", [z, p], [value], ["z", "P"], ["J"])

    @property
    def n_z(self) -> int:
        """Number of decision variables."""
        return self.cost.nnz_in(0)

    @property
    def n_p(self) -> int:
        """Length of the parameter vector P."""
        return self.cost.nnz_in(1)


def with_newton_step(name, z, p, cost, half_grad, half_hess) -> ca.Function:
    """``(z, P) -> (J, g, H, d)`` with the Gauss-Newton step ``d = -(H + eps I)^-1 g``.

    ``z``, ``p`` are the symbols (SX or MX) the expressions ``cost``, ``half_grad``
    (n_z,) and ``half_hess`` (n_z, n_z) depend on; ``eps`` is the ridge of :func:`box_qp`.
    """
    n = z.numel()
    half_grad, half_hess = ca.densify(half_grad), ca.densify(half_hess)
    ridge = 1e-12 * ca.fmax(1.0, ca.trace(half_hess) / n)  # as in sqp.box_qp
    matrix = half_hess + ridge * ca.DM.eye(n)
    if isinstance(z, ca.MX):
        step = -ca.solve(matrix, half_grad, "qr", {})  # a linear-solver node, generated as C
    else:
        step = -ca.solve(matrix, half_grad)  # symbolic QR
    return ca.Function(
        name, [z, p], [cost, half_grad, half_hess, step], ["z", "P"], ["J", "g", "H", "d"]
    )


def moving_states(x_next, x) -> list[int]:
    """Indices i of the state ``x`` (SX, (n_x,)) whose next value ``x_next[i]`` is not
    ``x[i]`` itself: a held state (an offset-free model's constant disturbance) is
    left out, as its sensitivity to the moves stays zero when it starts at zero."""
    return [i for i in range(x.numel()) if not ca.is_equal(x_next[i], x[i])]


def gauss_newton_from_residuals(residuals: ca.Function) -> ca.Function:
    """``(z, P) -> (r'r, D'r, D'D, d)`` from residuals ``r(z, P)`` (generic, slow to compile)."""
    z = ca.SX.sym("z", residuals.nnz_in(0))
    p = ca.SX.sym("P", residuals.nnz_in(1))
    r = residuals(z, p)
    d = ca.jacobian(r, z)
    return with_newton_step("gauss_newton", z, p, ca.sumsqr(r), d.T @ r, d.T @ d)
