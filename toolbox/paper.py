"""The paper's experiment (its section 7): four controllers, Table 3, figures 5 to 8.

``toolbox paper`` runs nominal NMPC without and with the 50 % tau1 fault at
8 s, robust and adaptive NMPC with the fault, first with the chosen optimizer
and then with the other one, and writes the tables, the figures and each run.
"""

from __future__ import annotations

import logging
import os
import sys
import time
from pathlib import Path

import numpy as np

from toolbox.io import write_json, write_text
from toolbox.presets import PAPER_FAULT, PAPER_TABLE3, PRESETS, baseline_config, paper_configs
from toolbox.report import chi_table, format_failures, interval_letters, side_by_side_table
from toolbox.runs import add_jobs_option, prepare_folder

log = logging.getLogger(__name__)

CONTROLLERS = ("nominal_nofault", "nominal", "robust", "adaptive")
OPTIMIZERS = ("bobyqa", "ipopt")
#: ``--optimizer`` choices: also ``sqp``, the fast Gauss-Newton path (compared with OPTIMIZERS)
OPTIMIZER_CHOICES = (*OPTIMIZERS, "sqp")


def summarize(result, metrics: dict | None = None) -> dict:
    """The table entry of one run: chi, step times, failures, and the adaptive extras.

    ``metrics``: ``result.metrics()`` if already computed.
    """
    metrics = result.metrics() if metrics is None else metrics
    before = result.time < PAPER_FAULT.start_time
    errors = result.references[before] - result.outputs[before]
    n = len(result.time)
    shift = result.facts.chi_shift  # the NMPC starts moving this early
    ends = [b - shift - 1 for b in result.facts.step_samples[1:] if b <= n] + [n - 1]
    end_errors = np.rad2deg(np.abs(result.references[ends] - result.outputs[ends]))
    entry = {
        "controller": result.facts.controller,
        "chi": metrics["chi"],
        "step_info": metrics["step_info"],
        "end_error_deg_max": float(np.max(end_errors)),
        "chi_before_fault": {
            label: float(np.sum(errors[:, i] ** 2))
            for i, label in enumerate(result.facts.labels["outputs"])
        },
        "step_time_ms": metrics["step_time_ms"],
        "evals_per_step": metrics["evals_per_step"],
        "solver_failures": metrics["solver_failures"],
    }
    gains = result.identified_gains().get(PAPER_FAULT.actuator)
    if gains is not None:
        late = result.time[:-1] >= PAPER_FAULT.start_time + 4.0
        alarms = [e["time"] for e in result.events if e["type"] == "fault_alarm"]
        entry["gain_final"] = float(gains[-1])
        entry["gain_median_after_12s"] = float(np.median(gains[late])) if late.any() else None
        entry["alarm_time"] = alarms[0] if alarms else None
    return entry


def _beats(c: dict, name: str) -> tuple[bool, dict]:
    outputs = list(c["nominal"]["chi"])
    later = slice(1, None)
    holds = all(
        np.all(np.array(c[name]["chi"][k][later]) < np.array(c["nominal"]["chi"][k][later]))
        for k in outputs
    )
    numbers = {n: {k: c[n]["chi"][k][later] for k in outputs} for n in (name, "nominal")}
    return bool(holds), numbers


def _best_overall(c: dict) -> tuple[bool, dict]:
    totals = {
        n: float(sum(sum(v) for v in c[n]["chi"].values()))
        for n in ("nominal", "robust", "adaptive")
    }
    return min(totals, key=totals.get) == "adaptive", totals


def _cheaper(c: dict) -> tuple[bool, dict]:
    times = {n: c[n]["step_time_ms"]["median"] for n in ("robust", "adaptive")}
    return times["adaptive"] < times["robust"], times


def _worse_before_fault(c: dict) -> tuple[bool, dict]:
    before = {n: sum(c[n]["chi_before_fault"].values()) for n in ("nominal", "robust")}
    return before["robust"] > before["nominal"], before


def _fast_without_fault(c: dict) -> tuple[bool, dict]:
    info = c["nominal_nofault"]["step_info"]
    overshoot = float(np.nanmax([v["overshoot_pct"] for s in info.values() for v in s]))
    settling = [v["settling_time"] for series in info.values() for v in series[1:]]
    end_error = c["nominal_nofault"]["end_error_deg_max"]
    holds = overshoot <= 2.0 and np.all(np.array(settling) <= 1.0) and end_error < 0.05
    numbers = {
        "max_overshoot_pct": overshoot,
        "settling_s_b_c_d": settling,
        "end_error_deg_max": end_error,
    }
    return bool(holds), numbers


def _gain_settles(c: dict) -> tuple[bool, dict]:
    gain = c["adaptive"].get("gain_median_after_12s")
    final = c["adaptive"].get("gain_final")
    holds = gain is not None and abs(gain - 0.5) <= 0.05 and abs(final - 0.5) <= 0.05
    return holds, {"median_after_12s": gain, "final": final}


def check_claims(table: dict) -> list[dict]:
    """The paper's claims (its section 7) evaluated on our runs: text, holds, numbers.

    ``table``: controller name -> :func:`summarize` entry. A claim whose runs
    are missing (a failed run) or do not have the paper's shape has
    ``holds: None`` and the reason under ``numbers``.
    """
    n_intervals = max((len(v) for e in table.values() for v in e["chi"].values()), default=0)
    later = ", ".join(interval_letters(n_intervals)[1:])
    n_outputs = len(next(iter(table.values()))["chi"]) if table else 0
    outputs = "both angles" if n_outputs == 2 else "every output"
    claims = [
        (f"robust beats nominal in intervals {later} for {outputs}", lambda c: _beats(c, "robust")),
        (
            f"adaptive beats nominal in intervals {later} for {outputs}",
            lambda c: _beats(c, "adaptive"),
        ),
        ("adaptive is best overall (sum of chi over intervals and angles)", _best_overall),
        ("adaptive costs less computation than robust (median step time)", _cheaper),
        (
            "robust is a little worse than nominal before the fault (chi over 0-8 s)",
            _worse_before_fault,
        ),
    ]
    if "nominal_nofault" in table:
        claims.append(
            (
                "without the fault, nominal tracks every step fast (2 % settling <= 1 s) "
                "and without overshoot (<= 2 %), with zero steady-state error (< 0.05 deg)",
                _fast_without_fault,
            )
        )
    claims.append(
        ("identified gain settles within 0.5 +- 0.05 (median after 12 s, and final)", _gain_settles)
    )
    evaluated = []
    for text, check in claims:
        try:
            holds, numbers = check(table)
        except (KeyError, IndexError, ValueError, TypeError) as err:
            holds, numbers = None, f"not evaluated: missing {err}"
        evaluated.append({"claim": text, "holds": holds, "numbers": numbers})
    return evaluated


def markdown_table(table: dict, title: str) -> str:
    """Table 3 analogue: ours beside the paper's, then step times."""
    intro = f"## {title}\n\nchi (rad^2) per interval; paper's Table 3 in brackets.\n\n"
    return intro + chi_table(table, reference=PAPER_TABLE3)


def markdown_optimizers(tables: dict[str, dict]) -> str:
    """The same controllers under several optimizers: chi summed over intervals, step times."""
    intro = (
        "## Optimizers compared on the same experiments\n\n"
        "chi summed over the intervals (rad^2), median / p90 step time (ms), "
        "solver failures (non-converged solves, a fallback applied).\n\n"
    )
    return intro + side_by_side_table(tables, row_label="controller")


def draw_figures(results: dict, out: Path) -> list[Path]:
    """Figures 5 to 8 analogues as PNG files; a figure whose runs are missing is skipped."""
    from toolbox.plotting import plot_overlay

    adaptive = results.get("adaptive")
    gains = adaptive.identified_gains() if adaptive is not None else {}
    gain_labels = ", ".join(adaptive.facts.labels["inputs"][a] for a in gains) if gains else ""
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
        ("fig8_gain.png", {"adaptive": "adaptive"}, ("gain",), f"Identified {gain_labels} gain"),
    ]
    paths = []
    for filename, members, panels, title in specs:
        if any(key not in results for key in members.values()) or (
            panels == ("gain",) and not gains
        ):
            log.warning("%s skipped: its runs are missing", filename)
            continue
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
    jobs: int | None = 1,
    preset: str = "tuned",
    quiet: bool = False,
) -> dict:
    """Run the paper's experiment and write tables, figures and runs into ``out``.

    The runs go on the campaign engine (:func:`toolbox.campaign.run_configs`),
    in ``jobs`` worker processes (None: one per core; 1: in this process),
    each into ``out/runs/<optimizer>_<controller>/`` (``baseline_lqr`` for the
    LQR baseline). Returns the content of ``table.json``; failed runs are
    listed under ``failures`` (name -> one-line error) and left out of the tables.
    """
    from toolbox.campaign import run_configs

    out = prepare_folder(out)
    optimizers = [optimizer] + ([o for o in OPTIMIZERS if o != optimizer] if compare else [])
    configs = {
        f"{o}/{name}": c
        for o in optimizers
        for name, c in paper_configs(predictor, o, duration, preset).items()
    }
    configs["baseline/lqr"] = baseline_config(duration)
    folders = {key.replace("/", "_"): key for key in configs}  # the runs' folder names

    start = time.perf_counter()
    runs = run_configs(
        {folder: configs[key] for folder, key in folders.items()}, out, jobs, progress=not quiet
    )
    wall = time.perf_counter() - start
    results = {folders[folder]: result for folder, result in runs.results.items()}
    failures = {folders[folder]: error for folder, error in runs.failures.items()}
    tables: dict[str, dict] = {o: {} for o in [*optimizers, "baseline"]}
    for folder, result in runs.results.items():
        o, name = folders[folder].split("/")
        tables[o][name] = summarize(result, runs.metrics[folder])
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
    if failures:
        summary["failures"] = failures
    write_json(out / "table.json", summary)
    text = markdown_table(
        {**primary, **baseline},
        f"Table 3 analogue: {predictor} predictor, {optimizer}, preset {preset}",
    )
    text += "\n`lqr` is the python-control baseline (LQR with integral action and gravity\n"
    text += "feed-forward, not predictive), with the fault.\n"
    text += "\n## The paper's claims on our runs\n\n"
    verdicts = {True: "holds", False: "DOES NOT HOLD", None: "NOT EVALUATED"}
    for claim in summary["claims"]:
        why = " (why: see docs/results.md)" if claim["holds"] is False else ""
        text += f"- {verdicts[claim['holds']]}: {claim['claim']}{why}\n"
    if failures:
        text += "\n## Failed runs\n\n"
        text += "".join(f"- {name}: {error}\n" for name, error in failures.items())
    processes = jobs or os.cpu_count() or 1
    text += f"\nWall time of all runs: {wall:.1f} s ({processes} process(es)).\n"
    write_text(out / "table.md", text)
    if len(tables) > 1:
        write_text(out / "optimizers.md", markdown_optimizers(tables))
    prefix = f"{optimizer}/"
    primary_results = {k[len(prefix) :]: r for k, r in results.items() if k.startswith(prefix)}
    draw_figures(primary_results, out)
    return summary


#: Why each preset, printed before the runs
PRESET_WHY = {
    "tuned": "the default: Table 2 with lambda_d = 9000, fast and without overshoot as the "
    "paper describes its nominal loop (--preset table2 for the weights as printed, the "
    "README's API example; docs/results.md compares both)",
    "table2": "Table 2's weights as printed (the default, tuned, raises lambda_d to 9000 "
    "against overshoot: see docs/results.md)",
}


def _command(args) -> int:
    from toolbox.cli import progress_shown

    why = PRESET_WHY.get(args.preset, "")
    print(f"preset {args.preset}" + (f": {why}" if why else ""))
    summary = run_paper(
        Path(args.out),
        predictor=args.predictor,
        optimizer=args.optimizer,
        compare=not args.no_compare,
        duration=args.duration,
        jobs=args.jobs,
        preset=args.preset,
        quiet=not progress_shown(args.quiet),
    )
    print((Path(args.out) / "table.md").read_text())
    if not args.no_compare:
        print((Path(args.out) / "optimizers.md").read_text())
    print(f"wrote {args.out}/ in {summary['wall_time_s']:.1f} s")
    failures = summary.get("failures", {})
    if failures:
        print(format_failures(failures), file=sys.stderr)
    return 1 if failures else 0


def add_subcommands(subparsers) -> None:
    """Register ``toolbox paper``."""
    from toolbox.cli import add_quiet_option

    p = subparsers.add_parser("paper", help="reproduce the paper's experiment (Table 3, figs 5-8)")
    p.add_argument("--out", default="runs/paper", help="output folder (default runs/paper)")
    from toolbox import registry

    predictors = [n for n in registry.names("predictors") if n in ("fcc", "analytic")]
    optimizers = [n for n in registry.names("optimizers") if n in OPTIMIZER_CHOICES]
    p.add_argument(
        "--predictor",
        choices=predictors,
        default="fcc",
        help="prediction model: fcc (the trained network, as the paper) or analytic "
        "(the arm's equations); default fcc",
    )
    p.add_argument(
        "--optimizer",
        choices=optimizers,
        default="bobyqa",
        help=f"NMPC optimizer, one of {', '.join(optimizers)} (default bobyqa, as the "
        "paper; the table also shows the other of bobyqa/ipopt unless --no-compare)",
    )
    p.add_argument(
        "--preset",
        choices=tuple(PRESETS),
        default="tuned",
        help="NMPC weights: Table 2 as printed, or tuned (no overshoot)",
    )
    p.add_argument("--duration", type=float, default=40.0, help="simulated time, s")
    add_jobs_option(p)
    p.add_argument("--no-compare", action="store_true", help="skip the other optimizer")
    add_quiet_option(p)
    p.set_defaults(func=_command)
