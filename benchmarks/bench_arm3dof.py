"""Benchmark: the NMPC step on the 3-DOF URDF arm against the 2-DOF paper arm.

For each optimizer (bobyqa, ipopt, sqp) both arms run in closed loop, one after
the other in the same process, with the same NMPC horizons (N = 15, M = 6), the
same optimizer options, the same predictor (``--predictor``: the analytic model, or
the shipped FCC network of each arm) and the same offset-free form (the
disturbance observer with its EKF, which the upright arm needs; the EKF's update is
not in the NMPC step time), on CasADi's VM unless ``--compile``:

* 2-DOF: ``examples/configs/nominal_fault_sqp.yaml`` (paper profile, 50 % tau1 fault);
* 3-DOF: ``examples/configs/arm3dof_nominal.yaml`` (upright arm, 50 % elbow fault).

Reported per variant: wall time per control step (median, p99 over the steps
after the warm-up) and the ratio 3-DOF / 2-DOF of the medians and of the p99s
(target: <= 2.5x). Timing is noisy on a shared machine; compare ratios within
one run only.

Usage::

    PYTHONPATH=. python benchmarks/bench_arm3dof.py [--steps 300] [--out bench.json]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from toolbox.config import ExperimentConfig  # noqa: E402
from toolbox.experiment import assemble, run_closed_loop, versions  # noqa: E402
from toolbox.io import write_json  # noqa: E402

OPTIMIZERS = ("bobyqa", "ipopt", "sqp")
CONFIGS = {
    "2dof": ROOT / "examples" / "configs" / "nominal_fault_sqp.yaml",
    "3dof": ROOT / "examples" / "configs" / "arm3dof_nominal.yaml",
}


def make_config(
    arm: str, optimizer: str, n_samples: int, compile_: bool, predictor: str = "analytic"
) -> ExperimentConfig:
    """The arm's example config with ``optimizer`` (its options as in the sqp example),
    the same on both arms: the disturbance observer (the upright arm needs it) with its
    EKF, and compiled functions or CasADi's VM for all of them (``compile_``)."""
    base = ExperimentConfig.from_yaml(CONFIGS[arm])
    data = base.to_dict()
    controller = data["controller"]
    keep = {"type", "predictor", "nmpc", "wrappers", "sqp"} if optimizer == "sqp" else None
    controller = {k: v for k, v in controller.items() if keep is None or k in keep}
    for name in OPTIMIZERS:
        if name != optimizer:
            controller.pop(name, None)
    controller["optimizer"] = optimizer
    controller["predictor"] = predictor  # fcc: the shipped network of the arm
    controller[optimizer] = {**(controller.get(optimizer) or {}), "compile": compile_}
    controller["nmpc"]["offset"] = "disturbance_observer"
    controller["estimator"] = {"type": "ekf", "compile": compile_}
    data.update(controller=controller, duration=n_samples * base.plant.dt)
    return ExperimentConfig.load(data, base_dir=base.base_dir)


def run_variant(
    arm: str, optimizer: str, steps: int, warmup: int, compile_: bool, predictor: str
) -> dict:
    config = make_config(arm, optimizer, warmup + steps, compile_, predictor)
    rig = assemble(config)  # compiles here, timed as build_s
    build_s = rig.build["build_s"]
    result = run_closed_loop(rig, config.duration)
    step_ms = np.asarray(result.stats["step_time"][warmup:], float) * 1e3
    nmpc = config.controller.nmpc
    return {
        "arm": arm,
        "optimizer": optimizer,
        "predictor": predictor,
        "n_joints": rig.plant.n_u,
        "horizon": nmpc.horizon,
        "control_horizon": nmpc.control_horizon,
        "steps": int(step_ms.size),
        "build_s": build_s,
        "step_ms": {
            "median": float(np.median(step_ms)),
            "p99": float(np.percentile(step_ms, 99)),
        },
        "evals_median": float(np.median(result.stats["n_evals"][warmup:])),
        "failures": int(np.sum(~np.asarray(result.stats["success"][warmup:], bool))),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=300, help="timed steps per variant")
    parser.add_argument("--warmup", type=int, default=20, help="untimed steps first")
    parser.add_argument("--optimizers", default=",".join(OPTIMIZERS))
    parser.add_argument("--predictor", default="analytic", choices=("analytic", "fcc"))
    parser.add_argument(
        "--compile", action="store_true", help="compiled functions (default: CasADi's VM)"
    )
    parser.add_argument("--out", default="benchmarks/bench_arm3dof.json", help="JSON file")
    args = parser.parse_args(argv)
    out: dict = {
        "steps": args.steps,
        "warmup": args.warmup,
        "compile": args.compile,
        "predictor": args.predictor,
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "versions": versions(),
        "results": [],
        "ratios": {},
    }
    print(
        f"{'optimizer':10s} {'arm':5s} {'med ms':>8s} {'p99 ms':>8s} {'ev med':>7s} {'fails':>5s}"
    )
    for optimizer in args.optimizers.split(","):
        rows = {}
        for arm in CONFIGS:
            r = run_variant(arm, optimizer, args.steps, args.warmup, args.compile, args.predictor)
            rows[arm] = r
            out["results"].append(r)
            s = r["step_ms"]
            print(
                f"{optimizer:10s} {arm:5s} {s['median']:8.3f} {s['p99']:8.3f} "
                f"{r['evals_median']:7.0f} {r['failures']:5d}",
                flush=True,
            )
        ratio = {
            k: rows["3dof"]["step_ms"][k] / rows["2dof"]["step_ms"][k] for k in ("median", "p99")
        }
        out["ratios"][optimizer] = ratio
        print(f"{optimizer:10s} ratio 3-DOF / 2-DOF: median {ratio['median']:.2f}x, "
              f"p99 {ratio['p99']:.2f}x (target <= 2.5x)", flush=True)  # fmt: skip
    write_json(Path(args.out), out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
