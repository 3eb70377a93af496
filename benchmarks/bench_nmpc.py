"""Benchmark of the NMPC step time on the full paper profile: every variant, every step.

Runs the paper profile (reference steps at 0, 10, 20, 30 s, 50 % tau1 fault
at 8 s) in closed loop for ``--duration`` s (default the whole 40 s) per
variant: {analytic, fcc} x {bobyqa, ipopt, sqp} x {nominal, robust, adaptive},
then BOBYQA nominal and robust with a smaller initial trust region
(``initial_step``, ``--steps``), with the adaptive initial radius
(``step_floor``, ``--floors``) and with a 5 ms time budget (``--only REGEX``
runs the matching variants). It reports, per
variant, the wall time per control step (median, p90, p99, max) over two views
of the same run:

- ``profile``: every step of the run (transients, the fault and the rest);
- ``rest``: steps 20 to 620 (0.3 to 9.3 s, the old benchmark's window: the
  arm mostly at rest, the fault at 8 s included);
- ``settled``: steps 100 to 500 (1.5 to 7.5 s: at rest, before the fault);

and the optimizer's evaluations (BOBYQA) or iterations (IPOPT, SQP) per step,
solver failures, deadline misses (budgeted variants) and chi (sum over
intervals and angles, rad^2). All variants run in the same process, one after
the other, so that their ratios compare even on a loaded machine;
``--repeat`` runs the whole table again (each repeat's ratios are kept).
``--sweeps`` adds the settings before the speed work ("slow path") and a
horizon sweep N = 15, 30, 60, on the rest window only.

Usage::

    PYTHONPATH=. python benchmarks/bench_nmpc.py [--repeat 2] [--out bench.json]
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from toolbox.config import ExperimentConfig  # noqa: E402
from toolbox.experiment import assemble, run_closed_loop, versions  # noqa: E402
from toolbox.io import write_json  # noqa: E402

PREDICTORS = ("analytic", "fcc")
OPTIMIZERS = ("bobyqa", "ipopt", "sqp")
CONTROLLERS = ("nominal", "robust", "adaptive")
ROBUST_SCENARIOS = [[1.0, 1.0], [0.5, 1.0]]
REST = (20, 620)  # the old window: steps 20 to 620
SETTLED = (100, 500)  # 1.5 to 7.5 s: at rest before the fault, the first transient over
VIEWS = ("profile", "rest", "settled")
BUDGET = 0.005  # s, the paper's Ts / 3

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


def make_config(predictor, optimizer, kind, duration, extra=None, nmpc=None):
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
            "name": f"bench_{predictor}_{optimizer}_{kind}",
            "duration": duration,
            "faults": [{"actuator": 0, "gain": 0.5, "start_time": 8.0}],
            "controller": controller,
        }
    )


def stats_ms(seconds: np.ndarray) -> dict:
    ms = np.asarray(seconds, float) * 1e3
    return {
        "median": float(np.median(ms)),
        "mean": float(np.mean(ms)),
        "p90": float(np.percentile(ms, 90)),
        "p99": float(np.percentile(ms, 99)),
        "max": float(np.max(ms)),
    }


def run_variant(predictor, optimizer, kind, duration, extra=None, nmpc=None):
    config = make_config(predictor, optimizer, kind, duration, extra, nmpc)
    rig = assemble(config)  # compiles here, timed as build_s
    build_s = rig.build["build_s"]
    result = run_closed_loop(rig, config.duration)
    steps = np.asarray(result.stats["step_time"], float)
    evals = np.asarray(result.stats["n_evals"], float)
    fails = ~np.asarray(result.stats["success"], bool)
    missed = np.asarray(result.stats.get("deadline_missed", np.zeros(steps.size)), bool)
    chi = float(np.nansum([np.nansum(v) for v in result.metrics()["chi"].values()]))
    rest = slice(*REST) if steps.size >= REST[1] else slice(None)  # short runs: all steps
    views = {}
    settled = slice(*SETTLED) if steps.size >= SETTLED[1] else slice(None)
    for name, window in (("profile", slice(None)), ("rest", rest), ("settled", settled)):
        views[name] = {
            "steps": int(steps[window].size),
            "step_ms": stats_ms(steps[window]),
            "evals_median": float(np.median(evals[window])),
            "evals_mean": float(np.mean(evals[window])),
            "failures": int(np.sum(fails[window])),
            "deadline_misses": int(np.sum(missed[window])),
        }
    row = {
        "predictor": predictor,
        "optimizer": optimizer,
        "controller": kind,
        "repr": repr(rig.controller),
        "horizon": config.controller.nmpc.horizon,
        "build_s": build_s,
        "chi": chi,
        **views,
    }
    if "scenario" in result.stats:
        chosen = np.asarray(result.stats["scenario"])
        row["switches"] = {
            "profile": float(np.mean(chosen[1:] != chosen[:-1])),
            "rest": float(np.mean(chosen[rest][1:] != chosen[rest][:-1])),
        }
    return row


HEADER = (
    f"{'variant':42s} {'med':>7s} {'p90':>7s} {'p99':>7s} {'max':>7s} {'mean':>7s} | "
    f"{'rest med':>8s} {'p99':>7s} {'mean':>7s} | {'ev':>5s} {'ev st':>5s} {'fails':>5s} "
    f"{'miss':>5s} "
    f"{'chi':>9s}"
)


def fmt_row(label: str, r: dict) -> str:
    p, s = r["profile"]["step_ms"], r["rest"]["step_ms"]
    return (
        f"{label:42s} {p['median']:7.3f} {p['p90']:7.3f} {p['p99']:7.2f} {p['max']:7.2f} "
        f"{p['mean']:7.3f} | {s['median']:8.3f} {s['p99']:7.2f} {s['mean']:7.3f} | "
        f"{r['profile']['evals_mean']:5.1f} {r['settled']['evals_mean']:5.1f} "
        f"{r['profile']['failures']:5d} "
        f"{r['profile']['deadline_misses']:5d} {r['chi']:9.5f}"
    )


def ratios(rows: dict, label: str, base: str) -> dict:
    """Robust (or another variant) over its base, per view: step time (median, mean) and
    BOBYQA evaluations or IPOPT/SQP iterations per step (mean; machine-independent)."""
    r, b = rows[label], rows[base]
    found = {}
    for view in VIEWS:
        for stat in ("median", "mean"):
            found[f"{view} {stat}"] = r[view]["step_ms"][stat] / b[view]["step_ms"][stat]
        found[f"{view} evals"] = r[view]["evals_mean"] / b[view]["evals_mean"]
    return found


def variants(initial_steps: list[float], floors: list[float]) -> list[tuple[str, tuple]]:
    """(label, run_variant arguments) of the main table, in the order they run."""
    table = []
    for predictor in PREDICTORS:
        for optimizer in OPTIMIZERS:
            for kind in CONTROLLERS:
                table.append((f"{predictor}/{optimizer}/{kind}", (predictor, optimizer, kind)))
        options = [(f"initial_step={m:g}", {"bobyqa": {"initial_step": m}}) for m in initial_steps]
        options += [(f"step_floor={m:g}", {"bobyqa": {"step_floor": m}}) for m in floors]
        options.append((f"budget={BUDGET * 1e3:g}ms", {"time_budget": BUDGET}))
        for name, extra in options:
            for kind in ("nominal", "robust"):
                label = f"{predictor}/bobyqa/{kind} {name}"
                table.append((label, (predictor, "bobyqa", kind, extra)))
    return table


def main_table(duration: float, table: list[tuple[str, tuple]]) -> dict:
    rows: dict[str, dict] = {}
    print(HEADER)
    for label, (predictor, optimizer, kind, *extra) in table:
        rows[label] = run_variant(predictor, optimizer, kind, duration, *extra)
        print(fmt_row(label, rows[label]), flush=True)
    found = {}
    for label in rows:
        predictor, optimizer, kind = label.split("/", 2)
        base = f"{predictor}/{optimizer}/nominal"
        if kind != "nominal" and " " not in kind and base in rows:
            found[f"{label} / nominal"] = ratios(rows, label, base)
        elif kind.startswith("robust ") and "budget" not in kind:
            same = f"{base}{kind[len('robust') :]}"  # the nominal with the same setting
            if same in rows:
                found[f"{label} / nominal same setting"] = ratios(rows, label, same)
            if base in rows:
                found[f"{label} / nominal default"] = ratios(rows, label, base)
    for predictor in PREDICTORS:
        for kind in ("nominal", "robust"):
            label = f"{predictor}/bobyqa/{kind} budget={BUDGET * 1e3:g}ms"
            free = rows.get(f"{predictor}/bobyqa/{kind}")
            if label not in rows or free is None:
                continue
            found[f"{label}: p99 / budget"] = rows[label]["profile"]["step_ms"]["p99"] / (
                BUDGET * 1e3
            )
            found[f"{label}: chi / unbudgeted chi"] = rows[label]["chi"] / free["chi"]
    print("\nratios (over nominal: median and mean step, mean evaluations, per view):")
    for key, value in found.items():
        text = (
            "  ".join(f"{k} {v:5.2f}" for k, v in value.items())
            if isinstance(value, dict)
            else f"{value:6.3f}"
        )
        print(f"  {key:52s} {text}")
    return {"variants": rows, "ratios": found}


def sweeps(out: dict) -> None:
    steps = REST[1] * 0.015  # s: runs as long as the rest window's end
    print("\nslow path (settings before the speed-ups), rest window:")
    for key, (optimizer, settings) in SLOW_PATH.items():
        r = run_variant("analytic", optimizer, "nominal", steps, settings)
        r["settings"], r["label"] = settings, key
        out["slow_path"].append(r)
        print(fmt_row(f"analytic/{key}/nominal slow", r), flush=True)
    print("\nhorizon sweep (M = 6, nominal), rest window:")
    for predictor in PREDICTORS:
        for optimizer in OPTIMIZERS:
            for n in (15, 30, 60):
                nmpc = {"horizon": n, "control_horizon": 6}
                r = run_variant(predictor, optimizer, "nominal", steps, nmpc=nmpc)
                out["horizon_sweep"].append(r)
                print(fmt_row(f"{predictor}/{optimizer}/N={n}", r), flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=40.0, help="simulated s per variant")
    parser.add_argument("--repeat", type=int, default=1, help="runs of the whole table")
    parser.add_argument("--steps", default="0.03", help="BOBYQA initial_step values, N m")
    parser.add_argument("--floors", default="0.01", help="BOBYQA step_floor values, N m")
    parser.add_argument("--only", default="", help="run only the variants matching this regex")
    parser.add_argument("--sweeps", action="store_true", help="slow path and horizon sweep")
    parser.add_argument("--out", default="benchmarks/bench_nmpc.json", help="JSON file")
    args = parser.parse_args(argv)
    initial_steps = [float(m) for m in args.steps.split(",") if m]
    floors = [float(m) for m in args.floors.split(",") if m]
    table = [v for v in variants(initial_steps, floors) if re.search(args.only, v[0])]

    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    out: dict = {
        "duration": args.duration,
        "rest_window": list(REST),
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "loadavg_start": list(load) if load else None,
        },
        "versions": versions(),
        "repeats": [],
        "slow_path": [],
        "horizon_sweep": [],
    }
    for i in range(args.repeat):
        print(f"\nrepeat {i + 1} of {args.repeat}, {args.duration:g} s per variant:")
        out["repeats"].append(main_table(args.duration, table))
    if args.sweeps:
        sweeps(out)
    out["machine"]["loadavg_end"] = list(os.getloadavg()) if load else None
    write_json(args.out, out)
    print(f"\nwritten {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
