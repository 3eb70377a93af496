"""The QP of one Gauss-Newton iteration with soft inequalities, on CasADi's conic plugins.

Given the Gauss-Newton model of a least-squares cost at z (``J``, ``g = D'r``,
``H = D'D``) and the linearized soft constraints ``c + C d <= s``, ``s >= 0``
(:class:`~toolbox.controllers.optimizers.problem.SoftInequalities`), it solves

    min_{d, s}  2 g'd + d'Hd + l1 sum(s) + l2 sum(s^2)
    s.t.        c + C d - s <= 0,  s >= 0,  lo <= d <= hi

with a QP solver that takes general inequalities (DAQP, qpOASES or
proxQP through ``casadi.conic``). An exact L1 penalty is not a least-squares
residual, so the box QP of the plain SQP cannot do this. The SQP with limits
uses it at every iteration; a real-time iteration scheme can use it once per
step.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from toolbox.controllers.optimizers.problem import SoftInequalities

#: QP plugins of CasADi that take general inequalities, in order of preference.
#: (HPIPM's conic interface wants a stage structure this dense QP does not have.)
QP_SOLVERS = ("daqp", "qpoases", "proxqp")

_OPTIONS = {
    "qpoases": {"printLevel": "none", "error_on_fail": False},
    "daqp": {"error_on_fail": False},
    "proxqp": {"error_on_fail": False},
}


def qp_solver_name(name: str) -> str:
    """``name``, or the first of :data:`QP_SOLVERS` this CasADi has for ``auto``.

    Raises
    ------
    ValueError
        An unknown name, or a plugin this CasADi build does not have.
    """
    if name == "auto":
        found = next((n for n in QP_SOLVERS if ca.has_conic(n)), None)
        if found is None:
            raise ValueError(f"none of the QP plugins {', '.join(QP_SOLVERS)} is in this CasADi")
        return found
    if name not in QP_SOLVERS:
        raise ValueError(f"expected auto or one of {', '.join(QP_SOLVERS)}, got {name!r}")
    if not ca.has_conic(name):
        raise ValueError(f"this CasADi has no {name} QP plugin")
    return name


class SlackQP:
    """The QP in ``(d, s)`` above for ``n_z`` moves and the rows of ``soft``.

    Parameters
    ----------
    n_z : int
        Number of decision variables.
    soft : SoftInequalities
        The rows (their count) and the penalty weights.
    solver : str
        One of :data:`QP_SOLVERS` or ``auto``.

    Attributes
    ----------
    solver : str
        The plugin used.
    """

    def __init__(self, n_z: int, soft: SoftInequalities, solver: str = "auto"):
        self.solver = qp_solver_name(solver)
        self.n_z, self.n_g, self.soft = n_z, soft.n_g, soft
        n_w = n_z + self.n_g
        structure = {"h": ca.Sparsity.dense(n_w, n_w), "a": ca.Sparsity.dense(self.n_g, n_w)}
        self._conic = ca.conic("slack_qp", self.solver, structure, _OPTIONS[self.solver])
        self._h = np.zeros((n_w, n_w))
        self._h[n_z:, n_z:] = 2 * soft.l2 * np.eye(self.n_g)
        self._q = np.concatenate([np.zeros(n_z), np.full(self.n_g, soft.l1)])
        self._a = np.hstack([np.zeros((self.n_g, n_z)), -np.eye(self.n_g)])
        self._lbs, self._ubs = np.zeros(self.n_g), np.full(self.n_g, np.inf)

    def solve(self, g, h, c, jac, lo, hi) -> tuple[np.ndarray, np.ndarray, float, bool]:
        """Moves ``d`` (n_z,), slacks ``s`` (n_g,), the model's value minus ``J`` and success.

        Parameters
        ----------
        g, h : ndarray (n_z,), (n_z, n_z)
            Half gradient and half Gauss-Newton Hessian of the cost.
        c, jac : ndarray (n_g,), (n_g, n_z)
            Constraint values and their Jacobian at the linearization point.
        lo, hi : ndarray (n_z,)
            Bounds of ``d``.
        """
        n_z = self.n_z
        self._h[:n_z, :n_z] = 2 * h
        self._h[:n_z, :n_z] += 1e-10 * max(1.0, float(np.trace(h)) / n_z) * np.eye(n_z)
        self._q[:n_z] = 2 * g
        self._a[:, :n_z] = jac
        sol = self._conic(
            h=self._h,
            g=self._q,
            a=self._a,
            lba=-np.inf,
            uba=-np.asarray(c, float),
            lbx=np.concatenate([lo, self._lbs]),
            ubx=np.concatenate([hi, self._ubs]),
        )
        w = np.asarray(sol["x"]).ravel()
        d = np.clip(w[:n_z], lo, hi)
        slack = np.maximum(np.asarray(c, float) + jac @ d, 0.0)  # the slacks of the clipped d
        model = 2 * float(g @ d) + float(d @ h @ d) + float(self.soft.slack_cost(slack))
        return d, slack, model, bool(self._conic.stats()["success"])
