"""Regenerate the figures and the table of docs/faults.md.

Runs nominal, robust and adaptive NMPC on each example of
examples/configs/faults/ (analytic predictor, SQP, 40 s) and writes, next to
this file, ``<type>.png`` (the three overlaid) and ``table.md`` /
``metrics.json`` (chi and the FTC metrics). About 15 runs; a few minutes on
two cores::

    python docs/figures/faults/make_figures.py [--jobs 2] [--duration 40]
"""

from __future__ import annotations

import argparse
import math
import tempfile
from dataclasses import replace
from pathlib import Path

from toolbox.campaign import run_configs
from toolbox.config import ExperimentConfig
from toolbox.controllers.adaptive import AdaptiveSettings
from toolbox.controllers.robust import RobustSettings
from toolbox.io import write_json, write_text
from toolbox.models.faults import delivered_torques
from toolbox.plotting import plot_overlay

HERE = Path(__file__).resolve().parent
EXAMPLES = HERE.parents[2] / "examples" / "configs" / "faults"
TYPES = ("loss", "drift", "stuck", "float", "bias")
WRAPPERS = {"nominal": (), "robust": (RobustSettings(),), "adaptive": (AdaptiveSettings(),)}


def configs(duration: float) -> dict[str, ExperimentConfig]:
    out = {}
    for kind in TYPES:
        base = ExperimentConfig.from_yaml(EXAMPLES / f"{kind}.yaml").replace(duration=duration)
        for variant, wrappers in WRAPPERS.items():
            controller = replace(base.controller, wrappers=wrappers)
            out[f"{kind}_{variant}"] = replace(
                base, name=f"{kind}_{variant}", controller=controller
            )
    return out


def add_delivered(fig, results) -> None:
    """Dashed: the torque the faulty actuator delivered, on its input panel."""
    n_y = len(next(iter(results.values())).facts.labels["outputs"])
    for j, res in enumerate(results.values()):
        faults = res.facts.faults
        delivered = delivered_torques(faults, res.time[:-1], res.inputs)
        color = fig.axes[0].lines[j].get_color()
        for a in sorted({f.actuator for f in faults}):
            ax = fig.axes[n_y + a]
            ax.step(res.time[:-1], delivered[:, a], where="post", color=color, lw=0.8, ls="--")


def _fmt(x, digits=2) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}"


def table(metrics: dict[str, dict]) -> str:
    head = (
        "| fault | controller | chi th1 | chi th2 | detection s | false alarms "
        "| identified (true) | ident. error | recovery s | max dev. deg | step ms (p99) |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    rows = []
    for name, m in metrics.items():
        kind, variant = name.split("_", 1)
        f = m["ftc"]
        chi = {k: math.fsum(v for v in vals if math.isfinite(v)) for k, vals in m["chi"].items()}
        ident = ", ".join(
            f"{f['identified_gain'][a]:.2f} ({f['true_gain'][a]:.2f})" for a in f["identified_gain"]
        )
        errors = ", ".join(f"{e:.3f}" for e in f["identification_error"].values())
        st = m["step_time_ms"]
        rows.append(
            f"| {kind} | {variant} | {chi['th1']:.1f} | {chi['th2']:.1f} "
            f"| {_fmt(f['detection_delay_s'])} | {f['false_alarms']} | {ident or '-'} "
            f"| {errors or '-'} | {_fmt(f['recovery_time_s'][0])} "
            f"| {_fmt(f['max_deviation_deg'][0], 1)} "
            f"| {st['median']:.1f} ({st['p99']:.1f}) |"
        )
    return head + "\n".join(rows) + "\n"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--duration", type=float, default=40.0)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as scratch:  # the runs' folders; results kept here
        runs = run_configs(configs(args.duration), scratch, workers=args.jobs)
    if runs.failures:
        raise SystemExit(f"failed runs: {runs.failures}")
    for kind in TYPES:
        results = {v: runs.results[f"{kind}_{v}"] for v in WRAPPERS}
        fig = plot_overlay(
            results,
            title=f"{kind} fault: nominal, robust and adaptive NMPC "
            "(torques: commanded solid, delivered dashed)",
            panels=("angles", "inputs", "gain"),
        )
        add_delivered(fig, results)
        fig.savefig(HERE / f"{kind}.png", dpi=110)
    metrics = {name: runs.results[name].metrics() for name in configs(args.duration)}
    write_json(HERE / "metrics.json", metrics)
    write_text(HERE / "table.md", table(metrics))


if __name__ == "__main__":
    main()
