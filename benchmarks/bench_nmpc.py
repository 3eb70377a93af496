"""Benchmark of the NMPC step time: predictors x optimizers x controllers, and the horizon.

Runs the paper profile (reference steps at 0, 10, 20, 30 s, 50 % tau1 fault
at 8 s) in closed loop for ``--warmup + --steps`` samples and reports, per
variant, the wall time per control step (median, p90, max over the steps after
the warm-up), the optimizer's evaluations (BOBYQA) or iterations (IPOPT) per
step, and the run's chi (sum over intervals and angles, rad^2). All variants
run in the same process, one after the other, so that their ratios are
comparable even on a loaded machine. Robust and adaptive variants are built
from the controller config's ``wrappers``, as any run is.

Usage::

    PYTHONPATH=. python benchmarks/bench_nmpc.py [--steps 600] [--out bench.json]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from toolbox.config import ExperimentConfig  # noqa: E402
from toolbox.experiment import (  # noqa: E402
    build_controller,
    build_plant,
    initial_state,
    run_closed_loop,
    versions,
)
from toolbox.io import write_json  # noqa: E402

PREDICTORS = ("analytic", "fcc")
OPTIMIZERS = ("bobyqa", "ipopt", "sqp")
CONTROLLERS = ("nominal", "robust", "adaptive")
ROBUST_SCENARIOS = [[1.0, 1.0], [0.5, 1.0]]

# The settings before the speed work (issue 5): VM evaluation, NLopt's default
# initial radius, exact IPOPT Hessian; and IPOPT's defaults before speed2 (Gauss-
# Newton Hessian on the VM, cold interior point). Run on the same problem.
SLOW_PATH = {
    "bobyqa": ("bobyqa", {"bobyqa": {"compile": False, "initial_step": 0.0, "xtol_abs": 1e-3}}),
    "ipopt": (
        "ipopt",
        {"ipopt": {"hessian": "exact", "compile": False, "warm_start": False}},
    ),
    "ipopt-gn-vm": ("ipopt", {"ipopt": {"compile": False, "warm_start": False}}),
}


WRAPPERS = {
    "nominal": [],
    "robust": [{"type": "robust", "scenarios": ROBUST_SCENARIOS}],
    "adaptive": [{"type": "adaptive"}],
}


def make_config(
    predictor: str, optimizer: str, n_samples: int, dt: float, extra=None, nmpc=None,
    kind: str = "nominal",
):  # fmt: skip
    controller = {
        "predictor": predictor,
        "optimizer": optimizer,
        "wrappers": WRAPPERS[kind],
        **(extra or {}),
    }
    if nmpc:
        controller["nmpc"] = nmpc
    return ExperimentConfig.from_dict(
        {
            "name": f"bench_{predictor}_{optimizer}",
            "duration": n_samples * dt,
            "faults": [{"actuator": 0, "gain": 0.5, "start_time": 8.0}],
            "controller": controller,
        }
    )


def run_variant(predictor, optimizer, kind, steps, warmup, extra=None, nmpc=None) -> dict:
    dt = 0.015
    config = make_config(predictor, optimizer, warmup + steps, dt, extra, nmpc, kind)
    plant = build_plant(config)
    start = time.perf_counter()
    controller = build_controller(config, plant).build()  # compile here, timed as build_s
    build_s = time.perf_counter() - start
    result = run_closed_loop(
        plant,
        controller,
        config.reference,
        config.duration,
        x0=initial_state(config, plant),
    )
    step_ms = np.asarray(result.stats["step_time"][warmup:], float) * 1e3
    evals = np.asarray(result.stats["n_evals"][warmup:], float)
    metrics = result.metrics()
    chi = float(np.nansum([np.nansum(v) for v in metrics["chi"].values()]))
    return {
        "predictor": predictor,
        "optimizer": optimizer,
        "controller": kind,
        "repr": repr(controller),
        "horizon": config.controller.nmpc.horizon,
        "control_horizon": config.controller.nmpc.control_horizon,
        "steps": int(step_ms.size),
        "build_s": build_s,
        "step_ms": {
            "median": float(np.median(step_ms)),
            "p90": float(np.percentile(step_ms, 90)),
            "max": float(np.max(step_ms)),
        },
        "evals_median": float(np.median(evals)),
        "evals_mean": float(np.mean(evals)),
        "failures": int(np.sum(~np.asarray(result.stats["success"][warmup:], bool))),
        "chi": chi,
    }


def fmt_row(label: str, r: dict) -> str:
    s = r["step_ms"]
    return (
        f"{label:34s} {s['median']:8.3f} {s['p90']:8.3f} {s['max']:8.2f} "
        f"{r['evals_median']:6.0f} {r['evals_mean']:7.1f} {r['failures']:5d} {r['chi']:10.5f}"
    )


HEADER = (
    f"{'variant':34s} {'med ms':>8s} {'p90 ms':>8s} {'max ms':>8s} "
    f"{'ev med':>6s} {'ev mean':>7s} {'fails':>5s} {'chi':>10s}"
)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=600, help="timed steps per variant")
    parser.add_argument("--warmup", type=int, default=20, help="untimed steps first")
    parser.add_argument("--out", default="benchmarks/bench_nmpc.json", help="JSON file")
    parser.add_argument("--horizons", default="15,30,60", help="N values of the horizon sweep")
    parser.add_argument("--no-slow", action="store_true", help="skip the pre-speed-up variants")
    args = parser.parse_args(argv)

    out: dict = {
        "steps": args.steps,
        "warmup": args.warmup,
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "loadavg_start": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        },
        "versions": versions(),
        "variants": [],
        "slow_path": [],
        "horizon_sweep": [],
        "ratios": {},
    }
    print(HEADER)
    nominal = {}
    for predictor in PREDICTORS:
        for optimizer in OPTIMIZERS:
            for kind in CONTROLLERS:
                label = f"{predictor}/{optimizer}/{kind}"
                r = run_variant(predictor, optimizer, kind, args.steps, args.warmup)
                out["variants"].append(r)
                print(fmt_row(label, r), flush=True)
                if kind == "nominal":
                    nominal[(predictor, optimizer)] = r
                else:
                    base = nominal[(predictor, optimizer)]
                    ratio = r["step_ms"]["median"] / base["step_ms"]["median"]
                    out["ratios"][f"{label} / nominal"] = ratio

    if not args.no_slow:
        print("\nslow path (settings before the speed-ups), same problem:")
        for key, (optimizer, settings) in SLOW_PATH.items():
            label = f"analytic/{key}/nominal slow"
            r = run_variant("analytic", optimizer, "nominal", args.steps, args.warmup, settings)
            r["settings"] = settings
            r["label"] = key
            out["slow_path"].append(r)
            print(fmt_row(label, r), flush=True)
            fast = nominal[("analytic", optimizer)]
            out["ratios"][f"analytic/{key} slow / fast"] = (
                r["step_ms"]["median"] / fast["step_ms"]["median"]
            )
            out["ratios"][f"analytic/{key} chi fast / slow"] = fast["chi"] / r["chi"]
            if optimizer != "sqp" and ("analytic", "sqp") in nominal:
                sqp = nominal[("analytic", "sqp")]
                out["ratios"][f"analytic/{key} slow / sqp"] = (
                    r["step_ms"]["median"] / sqp["step_ms"]["median"]
                )

    print("\nhorizon sweep (M = 6, nominal):")
    horizons = [int(n) for n in args.horizons.split(",")]
    for predictor in PREDICTORS:
        for optimizer in OPTIMIZERS:
            base = None
            for n in horizons:
                label = f"{predictor}/{optimizer}/N={n}"
                r = run_variant(
                    predictor,
                    optimizer,
                    "nominal",
                    args.steps,
                    args.warmup,
                    nmpc={"horizon": n, "control_horizon": 6},
                )
                out["horizon_sweep"].append(r)
                print(fmt_row(label, r), flush=True)
                base = base or r
                out["ratios"][f"{label} / N={horizons[0]}"] = (
                    r["step_ms"]["median"] / base["step_ms"]["median"]
                )

    ipopt, sqp = nominal.get(("analytic", "ipopt")), nominal.get(("analytic", "sqp"))
    if ipopt and sqp:
        out["ratios"]["analytic/ipopt / sqp"] = (
            ipopt["step_ms"]["median"] / sqp["step_ms"]["median"]
        )
        out["ratios"]["analytic/sqp chi / ipopt chi"] = sqp["chi"] / ipopt["chi"]
    print("\nratios of medians:")
    for key, value in out["ratios"].items():
        print(f"  {key:45s} {value:6.2f}")
    out["machine"]["loadavg_end"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    write_json(args.out, out)
    print(f"\nwritten {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
