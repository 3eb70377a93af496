"""Both offset-free formulations on a config's arm, with and without its faults.

    python examples/offset_free_study.py examples/configs/arm3dof_nominal.yaml \
        examples/configs/nominal_fault_sqp.yaml --jobs 2

For each config it runs ``controller.nmpc.offset`` = ``parallel_model`` and
``disturbance_observer``, each with the config's faults and without them, and prints
a Markdown table (docs/offset_free.md, "Measured"): chi (rad^2, summed over the
joints) per reference interval, the steady-state offset and the step time. The
offset is the largest |error| over all joints in the 0.5 s before the NMPC starts
anticipating each next reference step (``horizon`` samples before it) and in the
last 0.5 s of the run, deg. ``--figures DIR`` draws the angles of both formulations
per config and fault case (``DIR/<name>_fault.png``, ``DIR/<name>_no_fault.png``).
"""

from __future__ import annotations

import argparse
import copy
import tempfile
from pathlib import Path

import numpy as np

from toolbox.campaign import run_configs
from toolbox.config import ExperimentConfig
from toolbox.config_loader import load_yaml
from toolbox.plotting import plot_overlay
from toolbox.result import Result

OFFSETS = ("parallel_model", "disturbance_observer")
WINDOW_S = 0.5


def variants(path: Path, duration: float | None = None) -> dict[str, tuple]:
    """name -> (config, figure, offset) for each offset formulation, with and without the
    faults; ``figure`` names the overlay the run is drawn in (one per config and case)."""
    base = load_yaml(path)
    if duration is not None:
        base["duration"] = duration
    stem = base.get("name", path.stem)
    found = {}
    for offset in OFFSETS:
        for case in ("fault", "no fault"):
            data = copy.deepcopy(base)
            data.setdefault("controller", {}).setdefault("nmpc", {})["offset"] = offset
            if case == "no fault":
                data["faults"] = []
            data["name"] = name = f"{stem} {offset} {case}"
            config = ExperimentConfig.load(data, str(path), base_dir=str(path.parent))
            found[name] = (config, f"{stem}_{case.replace(' ', '_')}", offset)
    return found


def steady_offset_deg(result: Result, horizon: int) -> float:
    """Largest |error|, deg, in the windows before each anticipation and at the end."""
    width = int(round(WINDOW_S / result.facts.dt))
    n = len(result.time)
    ends = [int(k) - horizon for k in result.facts.step_samples[1:] if width < int(k) - horizon < n]
    ends.append(n)
    errors = np.abs(np.rad2deg(result.references - result.outputs))
    return float(max(errors[max(end - width, 0) : end].max() for end in ends))


def row(name: str, result: Result, horizon: int) -> str:
    metrics = result.metrics()
    chi = np.sum([values for values in metrics["chi"].values()], axis=0)
    step = metrics["step_time_ms"]
    cells = [f"{c:.3g}" for c in chi] + [
        f"{steady_offset_deg(result, horizon):.3g}",
        f"{step['median']:.1f} / {step['max']:.0f}",
    ]
    return f"| {name} | " + " | ".join(cells) + " |"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("configs", nargs="+", type=Path)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--duration", type=float, help="s (default: each config's)")
    parser.add_argument("--figures", type=Path, help="folder for the overlay figures")
    args = parser.parse_args(argv)
    studied = {}
    for path in args.configs:
        studied.update(variants(path, args.duration))
    configs = {name: config for name, (config, _, _) in studied.items()}
    with tempfile.TemporaryDirectory() as scratch:  # the runs' folders; results kept here
        runs = run_configs(configs, scratch, workers=args.jobs, progress=False)
    if args.figures is not None:
        figures: dict[str, dict] = {}
        for name, (_, figure, offset) in studied.items():
            if name in runs.results:
                figures.setdefault(figure, {})[offset] = runs.results[name]
        for figure, results in figures.items():
            title = figure.replace("_", " ")
            plot_overlay(results, args.figures / f"{figure}.png", title, panels=("angles",))
    for name, error in runs.failures.items():
        print(f"{name}: failed: {error}")
    header_done = set()
    for name, result in runs.results.items():
        n_intervals = len(result.facts.step_samples)
        if n_intervals not in header_done:
            labels = " | ".join(f"chi {chr(ord('a') + i)}" for i in range(n_intervals))
            print(f"\n| run | {labels} | offset, deg | step ms (median / max) |")
            print("|---" * (n_intervals + 3) + "|")
            header_done.add(n_intervals)
        print(row(name, result, configs[name].controller.nmpc.horizon))


if __name__ == "__main__":
    main()
