"""Benchmark: the URDF arms' forward dynamics, recursive algorithms against adam's.

For each arm: the time to build a ``UrdfArm`` (parse, dynamics, the plant's RK4 step
with 20 sub-steps), the SX instruction counts (``Function.n_instructions()``) of the
forward dynamics ``ddq(q, dq, tau)`` and of its Jacobian in (q, dq, tau), for the
toolbox's default (CRBA, RNEA and an L D L^T solve), its ABA and adam-robotics' mass
matrix and bias force with a symbolic solve (the dynamics before; optional, needs
adam), the largest difference between them on random states, and the largest
relative error of M(q) and h(q, dq) against Pinocchio.

Usage::

    PYTHONPATH=. python benchmarks/bench_urdf_dynamics.py [--states 50] [--out bench.json]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import casadi as ca
import numpy as np

from toolbox.models import rigid_body
from toolbox.models.urdf_arm import ROBOTS, UrdfArm, robot_urdf
from toolbox.report import one_line

ROOT = Path(__file__).resolve().parents[1]
ARMS = {
    "arm2dof": ROOT / "examples/robots/arm2dof.urdf",
    "arm3dof": ROOT / "examples/robots/arm3dof.urdf",
    **{name: name for name in ROBOTS},
}


def adam_forward_dynamics(arm: UrdfArm):
    """The dynamics before: adam's floating-base M and h (joint blocks), a symbolic solve.

    None where adam fails (a URDF with branches: the Panda's fingers).
    """
    from adam.casadi import KinDynComputations

    n = arm.n_joints
    try:
        kin_dyn = KinDynComputations(
            str(arm.urdf),
            list(arm.joint_names),
            gravity=np.array([0.0, 0.0, -arm.gravity, 0.0, 0.0, 0.0]),
        )
        q, dq, tau = (ca.SX.sym(name, n) for name in ("q", "dq", "tau"))
        mass = kin_dyn.mass_matrix(ca.SX.eye(4), q)[6:, 6:]
        bias = kin_dyn.bias_force(ca.SX.eye(4), q, ca.SX.zeros(6), dq)[6:]
    except Exception as error:  # noqa: BLE001 - reported, not hidden
        return None, one_line(error)[:100]
    ddq = ca.solve(mass, tau - bias - ca.DM(arm.damping) * dq)
    return ca.Function("adam_fd", [q, dq, tau], [ddq]), ""


def counts(function: ca.Function) -> tuple[int, int]:
    """SX instructions of a function (q, dq, tau) -> ddq and of its Jacobian."""
    args = [ca.SX.sym(f"x{i}", function.size1_in(i)) for i in range(3)]
    out = function(*args)
    jac = ca.Function("jacobian", args, [ca.jacobian(out, ca.vertcat(*args))])
    return function.n_instructions(), jac.n_instructions()


def pinocchio_error(arm: UrdfArm, rng, n_states: int) -> float:
    import pinocchio

    model = pinocchio.buildModelFromUrdf(str(arm.urdf))
    if arm.chain.locked:
        ids = [model.getJointId(name) for name in arm.chain.locked]
        model = pinocchio.buildReducedModel(model, ids, pinocchio.neutral(model))
    model.gravity.linear = np.array([0.0, 0.0, -arm.gravity])
    data = model.createData()
    worst = 0.0
    for _ in range(n_states):
        q, dq = rng.uniform(-np.pi, np.pi, arm.n_joints), rng.uniform(-3, 3, arm.n_joints)
        pq = np.concatenate(
            [
                [np.cos(a), np.sin(a)] if j.nq == 2 else [a]
                for j, a in zip(list(model.joints)[1:], q)
            ]
        )
        mass = pinocchio.crba(model, data, pq)
        mass = np.triu(mass) + np.triu(mass, 1).T
        bias = pinocchio.rnea(model, data, pq, dq, np.zeros(arm.n_joints))
        scale = max(1.0, np.abs(mass).max(), np.abs(bias).max())
        error = max(
            np.abs(np.asarray(arm.mass_matrix_function(q)) - mass).max(),
            np.abs(np.asarray(arm.bias_function(q, dq)).ravel() - bias).max(),
        )
        worst = max(worst, error / scale)
    return worst


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--states", type=int, default=50, help="random states per check")
    parser.add_argument("--out", type=Path, help="write the rows as JSON")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    rows = []
    for name, source in ARMS.items():
        urdf = robot_urdf(source) if isinstance(source, str) else source
        start = time.perf_counter()
        arm = UrdfArm(urdf)
        load = time.perf_counter() - start
        n = arm.n_joints
        q, dq, tau = (ca.SX.sym(s, n) for s in ("q", "dq", "tau"))
        friction = ca.DM(arm.damping) * dq
        aba = ca.Function(
            "aba", [q, dq, tau], [rigid_body.aba(arm.chain, q, dq, tau - friction, arm.gravity)]
        )
        adam, adam_error = adam_forward_dynamics(arm)
        row = {"arm": name, "n": n, "load_s": round(load, 3)}
        row["default"], row["default_jacobian"] = counts(arm.forward_dynamics_function)
        row["aba"], row["aba_jacobian"] = counts(aba)
        difference = {"aba": 0.0, "adam": 0.0}
        for _ in range(args.states):
            x = [rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n), rng.uniform(-20, 20, n)]
            ddq = np.asarray(arm.forward_dynamics_function(*x)).ravel()
            scale = max(1.0, np.abs(ddq).max())
            difference["aba"] = max(
                difference["aba"], np.abs(np.asarray(aba(*x)).ravel() - ddq).max() / scale
            )
            if adam is not None:
                difference["adam"] = max(
                    difference["adam"], np.abs(np.asarray(adam(*x)).ravel() - ddq).max() / scale
                )
        if adam is not None:
            row["adam"], row["adam_jacobian"] = counts(adam)
            row["adam_difference"] = difference["adam"]
        else:
            row["adam"] = row["adam_jacobian"] = None
            row["adam_failure"] = adam_error
        row["aba_difference"] = difference["aba"]
        row["pinocchio_error"] = pinocchio_error(arm, rng, args.states)
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
