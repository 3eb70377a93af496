"""The paper's experiment (SPEC section 7): four controllers, Table 3, figures 5 to 8.

``toolbox paper`` runs nominal NMPC without and with the 50 % tau1 fault at
8 s, robust and adaptive NMPC with the fault, first with the chosen optimizer
and then with the other one, and writes the tables, the figures and each run.
"""

from __future__ import annotations

import logging
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from toolbox.config import ControllerConfig, ExperimentConfig
from toolbox.controllers.adaptive import AdaptiveSettings
from toolbox.controllers.nmpc import NMPCSettings
from toolbox.controllers.robust import RobustSettings
from toolbox.models.faults import ActuatorFault

log = logging.getLogger(__name__)

PAPER_FAULT = ActuatorFault(actuator=0, gain=0.5, start_time=8.0)
CONTROLLERS = ("nominal_nofault", "nominal", "robust", "adaptive")
OPTIMIZERS = ("bobyqa", "ipopt")
#: ``--optimizer`` choices: also ``sqp``, the fast Gauss-Newton path (compared with OPTIMIZERS)
OPTIMIZER_CHOICES = (*OPTIMIZERS, "sqp")

#: NMPC settings presets. ``table2``: the paper's Table 2 as printed, with the
#: tracking error in degrees and the per-step change in radians (SPEC A3).
#: ``tuned``: the same with lambda_d ten times larger, which removes the
#: 11-12 % overshoot of the large th1 steps (docs/decisions.md).
_TABLE2 = dict(
    move_weights=(0.01, 0.01), tracking_weights=(0.07, 1.4), change_weights=(900.0, 900.0),
    torque_min=(-120.0, -60.0), torque_max=(120.0, 60.0), move_max=(20.0, 20.0),
)  # fmt: skip
PRESETS = {
    "table2": NMPCSettings(**_TABLE2),
    "tuned": NMPCSettings(**{**_TABLE2, "change_weights": (9000.0, 9000.0)}),
}

#: The paper's Table 3, chi per interval (a, b, c, d), fault at 8 s.
PAPER_TABLE3 = {
    "nominal": {"th1": [24.8, 99.3, 65.1, 64.7], "th2": [7.3, 11.3, 36.8, 21.0]},
    "robust": {"th1": [20.2, 74.0, 45.8, 47.5], "th2": [9.1, 1.1, 29.0, 2.3]},
    "adaptive": {"th1": [18.8, 52.8, 36.5, 30.3], "th2": [4.9, 2.3, 27.8, 0.4]},
}


def paper_configs(
    predictor: str = "fcc",
    optimizer: str = "bobyqa",
    duration: float = 40.0,
    preset: str = "table2",
) -> dict[str, ExperimentConfig]:
    """The four experiments of the paper on the shipped defaults (SPEC A2/A3)."""
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {', '.join(PRESETS)}, got {preset!r}")
    base = ExperimentConfig(
        duration=duration,
        controller=ControllerConfig(predictor=predictor, optimizer=optimizer, nmpc=PRESETS[preset]),
    )
    fault = (PAPER_FAULT,)
    with_wrappers = {
        "nominal_nofault": ((), ()),
        "nominal": (fault, ()),
        "robust": (fault, (RobustSettings(),)),
        "adaptive": (fault, (AdaptiveSettings(),)),
    }
    return {
        name: replace(
            base,
            name=f"{name}_{predictor}_{optimizer}",
            faults=faults,
            controller=replace(base.controller, wrappers=wrappers),
        )
        for name, (faults, wrappers) in with_wrappers.items()
    }


def baseline_config(duration: float = 40.0) -> ExperimentConfig:
    """The python-control LQR baseline on the same profile and fault (a non-predictive row)."""
    base = ExperimentConfig(duration=duration)
    return replace(
        base,
        name="lqr_baseline",
        faults=(PAPER_FAULT,),
        controller=replace(base.controller, type="lqr"),
        chi_shift=base.controller.nmpc.horizon,
    )


def _run(config: ExperimentConfig):
    from toolbox.experiment import run_experiment

    return run_experiment(config)


def default_jobs(requested: int = 0) -> int:
    """Processes to use: ``requested`` if > 0, else up to 2 (the machines have 2 cores)."""
    return requested if requested > 0 else min(2, os.cpu_count() or 1)


def run_all(configs: dict[str, ExperimentConfig], jobs: int = 1) -> dict:
    """Run configs (name -> config), in ``jobs`` processes; returns name -> Result."""
    if jobs <= 1:
        return {name: _run(c) for name, c in configs.items()}
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {name: pool.submit(_run, c) for name, c in configs.items()}
        return {name: f.result() for name, f in futures.items()}


def summarize(name: str, result) -> dict:
    """The table entry of one run: chi, step times, failures, and the adaptive extras."""
    metrics = result.metrics()
    before = result.time < PAPER_FAULT.start_time
    errors = result.references[before] - result.outputs[before]
    n = len(result.time)
    shift = result.meta["chi_shift"]  # the NMPC starts moving this early
    ends = [b - shift - 1 for b in result.meta["step_samples"][1:] if b <= n] + [n - 1]
    end_errors = np.rad2deg(np.abs(result.references[ends] - result.outputs[ends]))
    entry = {
        "controller": result.meta["controller"],
        "chi": metrics["chi"],
        "step_info": metrics["step_info"],
        "end_error_deg_max": float(np.max(end_errors)),
        "chi_before_fault": {
            label: float(np.sum(errors[:, i] ** 2))
            for i, label in enumerate(result.meta["labels"]["outputs"])
        },
        "step_time_ms": metrics["step_time_ms"],
        "evals_per_step": metrics["evals_per_step"],
        "solver_failures": metrics["solver_failures"],
    }
    if "gain_hat" in result.stats:
        gains = result.stats["gain_hat"][:, 0]
        late = result.time[:-1] >= PAPER_FAULT.start_time + 4.0
        alarms = [e["time"] for e in result.events if e["type"] == "fault_alarm"]
        entry["gain_final"] = float(gains[-1])
        entry["gain_median_after_12s"] = float(np.median(gains[late])) if late.any() else None
        entry["alarm_time"] = alarms[0] if alarms else None
    return entry


def check_claims(table: dict) -> list[dict]:
    """The paper's claims (SPEC section 7) evaluated on our runs: text, holds, numbers."""
    c = table
    later = slice(1, 4)
    claims = []

    def beats(a, b):
        return all(
            np.all(np.array(c[a]["chi"][k][later]) < np.array(c[b]["chi"][k][later]))
            for k in ("th1", "th2")
        )

    def total(name):
        return float(sum(sum(v) for v in c[name]["chi"].values()))

    for name in ("robust", "adaptive"):
        claims.append(
            {
                "claim": f"{name} beats nominal in intervals b, c, d for both angles",
                "holds": bool(beats(name, "nominal")),
                "numbers": {
                    n: {k: c[n]["chi"][k][later] for k in ("th1", "th2")} for n in (name, "nominal")
                },
            }
        )
    totals = {n: total(n) for n in ("nominal", "robust", "adaptive")}
    claims.append(
        {
            "claim": "adaptive is best overall (sum of chi over intervals and angles)",
            "holds": min(totals, key=totals.get) == "adaptive",
            "numbers": totals,
        }
    )
    times = {n: c[n]["step_time_ms"]["median"] for n in ("robust", "adaptive")}
    claims.append(
        {
            "claim": "adaptive costs less computation than robust (median step time)",
            "holds": times["adaptive"] < times["robust"],
            "numbers": times,
        }
    )
    before = {n: sum(c[n]["chi_before_fault"].values()) for n in ("nominal", "robust")}
    claims.append(
        {
            "claim": "robust is a little worse than nominal before the fault (chi over 0-8 s)",
            "holds": before["robust"] > before["nominal"],
            "numbers": before,
        }
    )
    if "nominal_nofault" in c:
        info = c["nominal_nofault"]["step_info"]
        overshoot = float(np.nanmax([v["overshoot_pct"] for s in info.values() for v in s]))
        settling = [v["settling_time"] for series in info.values() for v in series[1:]]
        claims.append(
            {
                "claim": "without the fault, nominal tracks every step fast (2 % settling <= 1 s) "
                "and without overshoot (<= 2 %), with zero steady-state error (< 0.05 deg)",
                "holds": bool(
                    overshoot <= 2.0
                    and np.all(np.array(settling) <= 1.0)
                    and c["nominal_nofault"]["end_error_deg_max"] < 0.05
                ),
                "numbers": {
                    "max_overshoot_pct": overshoot,
                    "settling_s_b_c_d": settling,
                    "end_error_deg_max": c["nominal_nofault"]["end_error_deg_max"],
                },
            }
        )
    gain = c["adaptive"].get("gain_median_after_12s")
    claims.append(
        {
            "claim": "identified gain settles within 0.5 +- 0.05 (median after 12 s, and final)",
            "holds": gain is not None
            and abs(gain - 0.5) <= 0.05
            and abs(c["adaptive"]["gain_final"] - 0.5) <= 0.05,
            "numbers": {"median_after_12s": gain, "final": c["adaptive"]["gain_final"]},
        }
    )
    return claims


def markdown_table(table: dict, title: str) -> str:
    """Table 3 analogue: ours beside the paper's, then step times."""
    from toolbox.compare import chi_table

    intro = f"## {title}\n\nchi (rad^2) per interval; paper's Table 3 in brackets.\n\n"
    return intro + chi_table(table, reference=PAPER_TABLE3)


def markdown_optimizers(tables: dict[str, dict]) -> str:
    """The same controllers under both optimizers, chi (sum over intervals) and step times."""
    names = list(next(iter(tables.values())))
    opts = list(tables)
    lines = [
        "## Optimizers compared on the same experiments",
        "",
        "chi summed over the four intervals (rad^2), median / p90 step time (ms), "
        "solver failures (non-converged solves, a fallback applied).",
        "",
        "| controller | "
        + " | ".join(f"{o} chi th1 | {o} chi th2 | {o} step ms | {o} failures" for o in opts)
        + " |",
        "|---" * (1 + 4 * len(opts)) + "|",
    ]
    for name in names:
        cells = []
        for o in opts:
            e = tables[o][name]
            st = e["step_time_ms"]
            cells += [
                f"{sum(e['chi']['th1']):.3f}",
                f"{sum(e['chi']['th2']):.3f}",
                f"{st['median']:.3f} / {st['p90']:.3f}",
                str(e["solver_failures"]),
            ]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def draw_figures(results: dict, out: Path) -> list[Path]:
    """Figures 5 to 8 analogues as PNG files."""
    from toolbox.plotting import plot_overlay

    specs = [
        (
            "fig5_nominal.png",
            {"nominal, no fault": "nominal_nofault", "nominal, fault": "nominal"},
            ("angles", "inputs"),
            "Nominal NMPC without and with the 50 % tau1 fault",
        ),
        (
            "fig6_robust.png",
            {"nominal": "nominal", "robust": "robust"},
            ("angles", "inputs"),
            "Robust vs nominal NMPC, fault at 8 s",
        ),
        (
            "fig7_adaptive.png",
            {"nominal": "nominal", "adaptive": "adaptive"},
            ("angles", "inputs"),
            "Adaptive vs nominal NMPC, fault at 8 s",
        ),
        ("fig8_gain.png", {"adaptive": "adaptive"}, ("gain",), "Identified tau1 gain"),
    ]
    paths = []
    for filename, members, panels, title in specs:
        selected = {label: results[key] for label, key in members.items()}
        plot_overlay(selected, path=out / filename, title=title, panels=panels)
        paths.append(out / filename)
    return paths


def run_paper(
    out: Path,
    predictor: str = "fcc",
    optimizer: str = "bobyqa",
    compare: bool = True,
    duration: float = 40.0,
    jobs: int = 1,
    preset: str = "tuned",
) -> dict:
    """Run the paper's experiment and write tables, figures and runs into ``out``."""
    from toolbox.cli import write_run
    from toolbox.result import atomic_write, write_json

    optimizers = [optimizer] + ([o for o in OPTIMIZERS if o != optimizer] if compare else [])
    configs = {
        (o, name): c
        for o in optimizers
        for name, c in paper_configs(predictor, o, duration, preset).items()
    }
    configs[("baseline", "lqr")] = baseline_config(duration)
    start = time.perf_counter()
    flat = run_all({f"{o}/{n}": c for (o, n), c in configs.items()}, jobs=jobs)
    wall = time.perf_counter() - start
    tables: dict[str, dict] = {}
    for (o, name), config in configs.items():
        result = flat[f"{o}/{name}"]
        # figures 5 to 8 overlay these runs; no figure per run
        write_run(out / "runs" / f"{o}_{name}", config, result, figure=False)
        tables.setdefault(o, {})[name] = summarize(name, result)
    baseline = tables.pop("baseline")
    primary = tables[optimizer]
    summary = {
        "predictor": predictor,
        "optimizer": optimizer,
        "preset": preset,
        "duration_s": duration,
        "wall_time_s": wall,
        "controllers": primary,
        "paper": PAPER_TABLE3,
        "claims": check_claims(primary),
        "optimizers": tables,
        "baseline": baseline,
    }
    write_json(out / "table.json", summary)
    text = markdown_table(
        {**primary, **baseline},
        f"Table 3 analogue: {predictor} predictor, {optimizer}, preset {preset}",
    )
    text += "\n`lqr` is the python-control baseline (LQR with integral action and gravity\n"
    text += "feed-forward, not predictive), with the fault.\n"
    text += "\n## The paper's claims on our runs\n\n"
    for claim in summary["claims"]:
        text += f"- {'holds' if claim['holds'] else 'DOES NOT HOLD'}: {claim['claim']}\n"
    text += f"\nWall time of all runs: {wall:.1f} s ({jobs} process(es)).\n"
    atomic_write(out / "table.md", lambda f: f.write(text.encode()))
    if len(tables) > 1:
        atomic_write(out / "optimizers.md", lambda f: f.write(markdown_optimizers(tables).encode()))
    draw_figures({name: flat[f"{optimizer}/{name}"] for name in CONTROLLERS}, out)
    return summary


def _command(args) -> int:
    jobs = default_jobs(args.jobs)
    summary = run_paper(
        Path(args.out),
        predictor=args.predictor,
        optimizer=args.optimizer,
        compare=not args.no_compare,
        duration=args.duration,
        jobs=jobs,
        preset=args.preset,
    )
    print((Path(args.out) / "table.md").read_text())
    if not args.no_compare:
        print((Path(args.out) / "optimizers.md").read_text())
    print(f"wrote {args.out}/ in {summary['wall_time_s']:.1f} s")
    return 0


def add_subcommands(subparsers) -> None:
    """Register ``toolbox paper``."""
    p = subparsers.add_parser("paper", help="reproduce the paper's experiment (Table 3, figs 5-8)")
    p.add_argument("--out", default="runs/paper", help="output folder (default runs/paper)")
    p.add_argument("--predictor", choices=("fcc", "analytic"), default="fcc")
    p.add_argument("--optimizer", choices=OPTIMIZER_CHOICES, default="bobyqa")
    p.add_argument(
        "--preset",
        choices=tuple(PRESETS),
        default="tuned",
        help="NMPC weights: Table 2 as printed, or tuned (no overshoot)",
    )
    p.add_argument("--duration", type=float, default=40.0, help="simulated time, s")
    p.add_argument("--jobs", type=int, default=0, help="processes (default: up to 2)")
    p.add_argument("--no-compare", action="store_true", help="skip the other optimizer")
    p.set_defaults(func=_command)
