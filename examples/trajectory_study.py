"""Trajectories: the 2-DOF waypoint path under the paper's fault, nominal vs adaptive NMPC.

    python examples/trajectory_study.py --out runs/trajectories

Runs ``examples/configs/waypoints_fault_nominal.yaml`` and ``..._adaptive.yaml``,
prints the RMS and largest tracking error per joint after the fault's onset and
per segment, writes ``trajectories.png`` (reference and response per joint, the
torques and the identified gain) and ``summary.json``. docs/trajectories.md
reports these numbers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from toolbox.experiment import load_and_run
from toolbox.plotting import plot_overlay

HERE = Path(__file__).resolve().parent
CONFIGS = {
    "nominal": HERE / "configs" / "waypoints_fault_nominal.yaml",
    "adaptive": HERE / "configs" / "waypoints_fault_adaptive.yaml",
}


def after_onset(result, onset: float) -> dict[str, dict[str, float]]:
    """RMS and largest error (deg) per output from ``onset`` (s) to the end (nan if none)."""
    keep = result.time >= onset - 1e-9
    errors = np.rad2deg(np.abs(result.references[keep] - result.outputs[keep]))
    if not keep.any():  # a run shorter than the onset
        errors = np.full((1, result.references.shape[1]), np.nan)
    labels = result.meta["labels"]["outputs"]
    table = {
        name: {
            "rms_deg": float(np.sqrt(np.mean(errors[:, i] ** 2))),
            "max_deg": float(errors[:, i].max()),
        }
        for i, name in enumerate(labels)
    }
    table["all"] = {"rms_deg": float(np.sqrt(np.mean(errors**2))), "max_deg": float(errors.max())}
    return table


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/trajectories", help="output folder")
    parser.add_argument("--duration", type=float, default=None, help="simulated time, s")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results, summary = {}, {}
    for name, path in CONFIGS.items():
        config, result = load_and_run(path, duration=args.duration)
        onset = min(f.start_time for f in config.faults)
        results[name] = result
        metrics = result.metrics()
        summary[name] = {
            "after_onset": after_onset(result, onset),
            "segments": metrics["tracking"],
            "chi": metrics["chi"],
            "step_time_ms": metrics["step_time_ms"],
            "solver_failures": metrics["solver_failures"],
        }
        overall = summary[name]["after_onset"]["all"]
        rms, largest = overall["rms_deg"], overall["max_deg"]
        print(f"{name:9s} after {onset:g} s: RMS {rms:.3f} deg, max {largest:.3f} deg")
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    plot_overlay(
        results,
        path=out / "trajectories.png",
        title="Waypoint trajectory, 50 % loss on tau1 from 8 s",
        panels=("angles", "inputs", "gain"),
    )
    return summary


if __name__ == "__main__":
    main()
