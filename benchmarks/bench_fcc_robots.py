"""Benchmark: the NMPC step with the analytic and the FCC predictor on the UR5 and the Panda.

Each arm runs its example config (``examples/configs/ur5_nominal.yaml``,
``panda_nominal.yaml``: every joint stepped at t = 0, the disturbance observer
with its EKF) for a short run, once per predictor (``analytic``: the URDF's
rigid-body dynamics; ``fcc``: the arm's network, ``MODELS``: the shipped
``toolbox/data/fcc_ur5.json``, and for the Panda ``benchmarks/data/fcc_panda.json``,
trained by ``examples/configs/train_fcc_panda.yaml`` but not shipped, since it does
not track in closed loop), and otherwise the same
config: the same optimizer and options, horizons, offset-free form, compiled or
on CasADi's virtual machine. All variants run one after the other in this
process.

Before the closed loops, per arm, the cause of the network's 1 s free-run error
(``amplification``): on its test split (the held-out trajectories of its training
config), free runs of 1 s start every ``--stride`` samples; one sample is predicted
by the network, the other 66 by the exact plant under the recorded torques. The
largest angle error after 1 s of that run is what one one-step error of the network
becomes under the arm's own dynamics, beside the network's full free run.

Reported per variant: build time (s, compiling included), wall time of a
control step after the warm-up (median, p99, max, ms), solver failures, and chi
of the run (sum over the angles, rad^2 s), and the ratio analytic / fcc of the
step medians. Timing is noisy on a shared machine; compare within one run.

Usage::

    PYTHONPATH=. python benchmarks/bench_fcc_robots.py [--duration 2.0]
        [--arms ur5,panda] [--optimizers sqp,rti] [--compile off,on]
        [--out benchmarks/bench_fcc_robots.json]

The JSON files beside this script are ``--arms ur5 --optimizers sqp,rti`` (compile
off) -> ``bench_fcc_robots_ur5.json``, ``--arms ur5 --optimizers rti --compile on``
-> ``bench_fcc_robots_ur5_compiled.json``, and the same for the Panda;
``--arms ur5 --optimizers rti --compile on --duration 10`` (the whole example, with its
fault) -> ``bench_fcc_robots_ur5_fault.json``.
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
from toolbox.plant_config import build_plant  # noqa: E402
from toolbox.predictors import FCCPredictor  # noqa: E402
from toolbox.training.config import TrainConfig  # noqa: E402
from toolbox.training.data import generate_test  # noqa: E402
from toolbox.training.validate import free_run  # noqa: E402

CONFIGS = {
    "ur5": ROOT / "examples" / "configs" / "ur5_nominal.yaml",
    "panda": ROOT / "examples" / "configs" / "panda_nominal.yaml",
}
PREDICTORS = ("analytic", "fcc")
#: The FCC network of each arm: ``pretrained`` (the shipped one) or a model file.
MODELS = {"ur5": "pretrained", "panda": str(ROOT / "benchmarks" / "data" / "fcc_panda.json")}
#: Optimizer blocks: the example's Gauss-Newton SQP, and the real-time iteration in
#: multiple-shooting form (HPIPM), which is the one meant for many joints.
OPTIMIZERS = {
    "sqp": {"max_iter": 30, "xtol": 1.0e-4, "ftol_rel": 1.0e-10, "model_tol": 0.01},
    "rti": {"formulation": "multiple_shooting"},
}


def amplification(arm: str, stride: int) -> dict:
    """Largest angle error (deg, per joint) of 1 s runs: the network's free run, and the
    exact plant started from the network's one-step prediction (module docstring)."""
    model = MODELS[arm]
    net = FCCPredictor.pretrained(arm) if model == "pretrained" else FCCPredictor.load(model)
    config = TrainConfig.from_dict(net.metadata["config"])
    plant = build_plant(config.plant, n_substeps=config.data.n_substeps)
    test = generate_test(config.data, plant)
    steps = round(config.validation.long_horizon / plant.dt)
    starts = np.arange(0, test.inputs.shape[1] - steps + 1, stride)
    n, n_x = plant.n_u, plant.n_x
    x = test.states[:, starts].reshape(-1, n_x)
    step = plant.step_function.map(len(x))
    gains = np.ones((n, len(x)))
    worst = np.zeros(n)
    for j in range(steps):
        u = test.inputs[:, starts + j].reshape(-1, n)
        x = net.step_many(x, u, np.ones(n)) if j == 0 else np.asarray(step(x.T, u.T, gains)).T
        truth = test.states[:, starts + j + 1, :n].reshape(-1, n)
        worst = np.maximum(worst, np.abs(np.rad2deg(x[:, :n] - truth)).max(axis=0))
    network = np.abs(np.rad2deg(free_run(net, test, steps, stride))).max(axis=(0, 1))
    joints = net.state_labels[:n]
    return {
        "runs": int(len(x)),
        "steps": steps,
        "one_error_then_plant_max_deg": dict(zip(joints, worst.tolist())),
        "network_free_run_max_deg": dict(zip(joints, network.tolist())),
    }


def make_config(
    arm: str, predictor: str, optimizer: str, compile_: bool, duration: float
) -> ExperimentConfig:
    """The arm's example config with ``predictor`` and ``optimizer``, nothing else changed
    but the compile flag (of the optimizer and the EKF) and the duration."""
    base = ExperimentConfig.from_yaml(CONFIGS[arm])
    data = base.to_dict()
    controller = data["controller"]
    controller.pop("sqp", None)
    controller.update(
        predictor=predictor,
        optimizer=optimizer,
        estimator={"type": "ekf", "compile": compile_},
    )
    controller[optimizer] = {**OPTIMIZERS[optimizer], "compile": compile_}
    if predictor == "fcc":
        controller["fcc"] = {"model": MODELS[arm]}
    data.update(controller=controller, duration=duration, name=f"{arm}_{predictor}_{optimizer}")
    return ExperimentConfig.load(data, base_dir=base.base_dir)


def run_variant(
    arm: str, predictor: str, optimizer: str, compile_: bool, duration: float, warmup: int
) -> dict:
    config = make_config(arm, predictor, optimizer, compile_, duration)
    rig = assemble(config)  # compiles here, timed as build_s
    result = run_closed_loop(rig, config.duration)
    step_ms = np.asarray(result.stats["step_time"][warmup:], float) * 1e3
    chi = result.metrics()["chi"]
    return {
        "arm": arm,
        "predictor": predictor,
        "optimizer": optimizer,
        "compile": compile_,
        "n_joints": rig.plant.n_u,
        "horizon": config.controller.nmpc.horizon,
        "control_horizon": config.controller.nmpc.control_horizon,
        "duration_s": duration,
        "steps": int(step_ms.size),
        "build_s": float(rig.build["build_s"]),
        "step_ms": {
            "median": float(np.median(step_ms)),
            "p99": float(np.percentile(step_ms, 99)),
            "max": float(np.max(step_ms)),
        },
        "failures": int(np.sum(~np.asarray(result.stats["success"][warmup:], bool))),
        "chi": float(np.nansum([np.nansum(v) for v in chi.values()])),
        "chi_per_angle": {k: float(np.nansum(v)) for k, v in chi.items()},
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=2.0, help="s per run")
    parser.add_argument("--warmup", type=int, default=5, help="untimed steps first")
    parser.add_argument("--arms", default=",".join(CONFIGS))
    parser.add_argument("--optimizers", default=",".join(OPTIMIZERS))
    parser.add_argument("--compile", default="off", help="off, on, or off,on")
    parser.add_argument("--stride", type=int, default=25, help="samples between 1 s runs")
    parser.add_argument("--out", default="benchmarks/bench_fcc_robots.json", help="JSON file")
    args = parser.parse_args(argv)
    out: dict = {
        "duration_s": args.duration,
        "warmup": args.warmup,
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "versions": versions(),
        "amplification": {},
        "results": [],
        "ratios": [],
    }
    for arm in args.arms.split(","):
        a = out["amplification"][arm] = amplification(arm, args.stride)
        print(f"{arm}: 1 s max error, deg, one network step then the plant / network free run:")
        for joint, value in a["one_error_then_plant_max_deg"].items():
            print(f"  {joint:20s} {value:8.3f} / {a['network_free_run_max_deg'][joint]:8.3f}")
    print(
        f"{'arm':6s} {'optimizer':9s} {'compile':7s} {'predictor':9s} {'build s':>8s} "
        f"{'med ms':>8s} {'p99 ms':>8s} {'max ms':>8s} {'fails':>5s} {'chi':>9s}"
    )
    for compile_ in [c == "on" for c in args.compile.split(",")]:
        for arm in args.arms.split(","):
            for optimizer in args.optimizers.split(","):
                rows = {}
                for predictor in PREDICTORS:
                    r = run_variant(arm, predictor, optimizer, compile_, args.duration, args.warmup)
                    rows[predictor] = r
                    out["results"].append(r)
                    s = r["step_ms"]
                    print(
                        f"{arm:6s} {optimizer:9s} {'on' if compile_ else 'off':7s} "
                        f"{predictor:9s} {r['build_s']:8.1f} {s['median']:8.2f} "
                        f"{s['p99']:8.2f} {s['max']:8.2f} {r['failures']:5d} {r['chi']:9.5f}",
                        flush=True,
                    )
                ratio = {
                    k: rows["analytic"]["step_ms"][k] / rows["fcc"]["step_ms"][k]
                    for k in ("median", "p99", "max")
                }
                out["ratios"].append(
                    {"arm": arm, "optimizer": optimizer, "compile": compile_, **ratio}
                )
                print(f"{arm:6s} {optimizer:9s} analytic / fcc: median {ratio['median']:.1f}x, "
                      f"p99 {ratio['p99']:.1f}x", flush=True)  # fmt: skip
                write_json(Path(args.out), out)  # after every pair: partial runs keep their rows
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
