"""Benchmark of the structure-exploiting optimizers against the dense SQP, in one process.

The paper arm (2 joints) on the whole paper profile (reference steps at 0, 10,
20, 30 s, 50 % tau1 loss at 8 s), nominal and adaptive NMPC, compiled where the
optimizer compiles: ``sqp`` (dense Gauss-Newton SQP, box QP in numpy), ``rti``
condensed (one iteration per sample, daqp), ``rti`` multiple shooting (HPIPM)
and ``fatrop``. Per variant: the wall time of a control step (median, p99,
max), the ratios to the SQP's, solver failures and chi (sum over intervals and
angles, rad^2).

``--urdf PATH`` adds an arm loaded from a URDF (``plant: {type: urdf}``), run
for ``--urdf-duration`` s with compile off (``FTNMPC_COMPILE=0``'s speed): the
SX instruction counts of its dynamics and of one iteration, and the step times.

Usage::

    PYTHONPATH=. python benchmarks/bench_rti.py [--duration 40] [--out bench_rti.json]
        [--urdf .../ur5_robot.urdf]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_nmpc import run_variant, stats_ms  # noqa: E402

from toolbox import registry  # noqa: E402
from toolbox.config import ExperimentConfig  # noqa: E402
from toolbox.experiment import assemble, run_closed_loop, versions  # noqa: E402
from toolbox.io import write_json  # noqa: E402

VARIANTS = {
    "sqp": ("sqp", None),
    "rti": ("rti", None),
    "rti-ms": ("rti", {"rti": {"formulation": "multiple_shooting"}}),
    "fatrop": ("fatrop", None),
}


def paper_table(duration: float, kinds: list[str]) -> dict:
    rows = {}
    for kind in kinds:
        for label, (optimizer, extra) in VARIANTS.items():
            row = run_variant("analytic", optimizer, kind, duration, extra)
            rows[f"{label}/{kind}"] = row
            p = row["profile"]
            print(
                f"{label + '/' + kind:20s} build {row['build_s']:6.1f} s  step median "
                f"{p['step_ms']['median']:7.3f}  p99 {p['step_ms']['p99']:7.3f}  max "
                f"{p['step_ms']['max']:7.2f} ms  fails {p['failures']:4d}  chi {row['chi']:.5f}",
                flush=True,
            )
    for kind in kinds:
        base = rows[f"sqp/{kind}"]["profile"]["step_ms"]
        for label in VARIANTS:
            row = rows[f"{label}/{kind}"]
            step = row["profile"]["step_ms"]
            row["ratio_to_sqp"] = {k: step[k] / base[k] for k in ("median", "p99", "max")}
            print(
                f"{label + '/' + kind:20s} / sqp: median {row['ratio_to_sqp']['median']:5.2f}x "
                f" p99 {row['ratio_to_sqp']['p99']:5.2f}x  max {row['ratio_to_sqp']['max']:5.2f}x",
                flush=True,
            )
    return rows


def solve_times(repeats: int = 15, calls: int = 100) -> dict:
    """Per-solve time of each optimizer's ``Solver.solve``, us, at rest and in a transient.

    CPU time of this thread (:func:`time.thread_time`, which does not count the
    time other processes hold the core); the solvers are timed in turn,
    ``repeats`` times ``calls`` solves each, and the fastest repeat is kept.
    """
    from toolbox.controllers import NMPC
    from toolbox.models import RobotArm2DOF
    from toolbox.predictors import AnalyticPredictor
    from toolbox.presets import PRESETS

    arm, settings = RobotArm2DOF(), PRESETS["table2"]
    predictor = AnalyticPredictor(arm)
    x = np.array([0.3, -0.2, 0.0, 0.0])
    u0 = arm.holding_torque(x[0], x[1])
    cases = {"rest": np.rad2deg(x[:2]), "transient": np.array([20.0, -10.0])}
    solvers = {}
    for label, (optimizer, extra) in VARIANTS.items():
        if label == "fatrop":
            continue
        data = {"controller": {"optimizer": optimizer, **(extra or {})}}
        c = ExperimentConfig.from_dict(data).controller
        optimizer = registry.build("optimizers", c.block(c.optimizer), registry.BuildContext())
        nmpc = NMPC(predictor, optimizer, settings)
        nmpc.reset(x, u0=u0)
        solvers[label] = nmpc
    out = {}
    for case, ref_deg in cases.items():
        refs = np.tile(np.deg2rad(ref_deg), (settings.horizon, 1))
        best = dict.fromkeys(solvers, np.inf)
        for _ in range(repeats):
            for label, nmpc in solvers.items():
                packed = nmpc.pack(x, u0, np.zeros(2), refs, np.ones(2))
                z0 = np.zeros(nmpc.n_z)
                start = time.thread_time()
                for _ in range(calls):
                    nmpc.solver_.solve(packed, z0)
                best[label] = min(best[label], (time.thread_time() - start) / calls * 1e6)
        out[case] = {
            label: {"us": us, "ratio_to_sqp": us / best["sqp"]} for label, us in best.items()
        }
        print(
            f"Solver.solve, {case:9s}: "
            + "  ".join(
                f"{k} {v['us']:7.1f} us ({v['ratio_to_sqp']:.2f}x)" for k, v in out[case].items()
            ),
            flush=True,
        )
    return out


def sx_counts(controller) -> dict:
    """SX instructions of the predictor's step and of the stage function (one prediction step)."""
    nmpc = controller.unwrapped
    problem = nmpc.problem(frozenset({"shooting"}))
    return {
        "predictor_step": int(nmpc.predictor.function.n_instructions()),
        "stage": int(problem.shooting.stage.n_instructions()),
    }


def urdf_table(urdf: str, duration: float) -> dict:
    rows = {}
    for label, (optimizer, extra) in VARIANTS.items():
        if label == "fatrop":
            continue  # seconds per step on the VM for six joints
        block = {optimizer: {"compile": False, **(extra or {}).get(optimizer, {})}}
        config = ExperimentConfig.from_dict(
            {
                "name": f"urdf_{label}",
                "duration": duration,
                "plant": {"type": "urdf", "params": {"urdf": urdf}},
                "reference": {"times": [0.0], "angles_deg": [[20.0, -30.0, 30.0, 0.0, 10.0, 0.0]]},
                "controller": {"predictor": "analytic", "optimizer": optimizer, **block},
            }
        )
        rig = assemble(config)  # compiles here, timed as build_s
        build_s, controller = rig.build["build_s"], rig.controller
        result = run_closed_loop(rig, config.duration)
        steps = np.asarray(result.stats["step_time"], float)
        rows[label] = {
            "build_s": build_s,
            "step_ms": stats_ms(steps),
            "failures": int(np.sum(~np.asarray(result.stats["success"], bool))),
            "sx": sx_counts(controller),
            "final_error_deg": float(
                np.rad2deg(np.abs(result.references[-1] - result.outputs[-1])).max()
            ),
        }
        s = rows[label]["step_ms"]
        print(
            f"urdf {label:8s} build {build_s:6.1f} s  step median {s['median']:8.2f}  p99 "
            f"{s['p99']:8.2f}  max {s['max']:8.2f} ms  fails {rows[label]['failures']}  "
            f"SX {rows[label]['sx']}",
            flush=True,
        )
    base = rows["sqp"]["step_ms"]["median"]
    for label, row in rows.items():
        row["median_ratio_to_sqp"] = row["step_ms"]["median"] / base
        print(f"urdf {label:8s} / sqp: median {row['median_ratio_to_sqp']:5.2f}x", flush=True)
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=40.0)
    parser.add_argument("--kinds", nargs="*", default=["nominal", "adaptive"])
    parser.add_argument("--urdf", default=None)
    parser.add_argument("--urdf-duration", type=float, default=1.5)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    out = {"versions": versions(), "solve_us": solve_times()}
    out["paper_arm"] = paper_table(args.duration, args.kinds)
    if args.urdf:
        out["urdf"] = urdf_table(args.urdf, args.urdf_duration)
    if args.out:
        write_json(args.out, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
