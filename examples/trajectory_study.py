"""Trajectories: the 2-DOF waypoint path under the paper's fault, nominal vs adaptive NMPC,
and (``--sine``) the 3-DOF arm's sines against tightened soft joint limits.

    python examples/trajectory_study.py --out runs/trajectories
    python examples/trajectory_study.py --sine --out runs/trajectories   # about 7 min

Runs ``examples/configs/waypoints_fault_nominal.yaml`` and ``..._adaptive.yaml``,
prints the RMS and largest tracking error per joint after the fault's onset and
per segment, writes ``trajectories.png`` (reference and response per joint, the
torques and the identified gain) and ``summary.json``. With ``--sine`` it runs
``examples/configs/arm3dof_sine_limits.yaml`` instead and writes ``sine_limits.png``
(angles and speeds with the limits as bands) and ``sine_summary.json``: how far
each joint went past its limits, and its tracking error. docs/trajectories.md
reports these numbers.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from toolbox.config import ExperimentConfig
from toolbox.experiment import run_experiment
from toolbox.plotting import plot_overlay

HERE = Path(__file__).resolve().parent


def load(path: Path, duration: float | None) -> ExperimentConfig:
    """The config of ``path``, cut to ``duration`` s if given."""
    config = ExperimentConfig.from_yaml(path)
    return config if duration is None else config.replace(duration=duration)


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
    labels = result.facts.labels["outputs"]
    table = {
        name: {
            "rms_deg": float(np.sqrt(np.mean(errors[:, i] ** 2))),
            "max_deg": float(errors[:, i].max()),
        }
        for i, name in enumerate(labels)
    }
    table["all"] = {"rms_deg": float(np.sqrt(np.mean(errors**2))), "max_deg": float(errors.max())}
    return table


def limits_kept(result) -> dict[str, dict[str, float]]:
    """Per output: the largest excursion past its position and speed limits (deg, deg/s;
    0 when kept, nan without a limit) and the RMS tracking error (deg)."""
    limits = result.facts.output_limits
    angles = np.rad2deg(result.outputs)
    speeds = np.rad2deg(result.states[:, result.states.shape[1] // 2 :])
    errors = np.rad2deg(result.references - result.outputs)
    table = {}
    for i, name in enumerate(result.facts.labels["outputs"]):
        lower, upper, speed = (limits[k][i] for k in ("lower_deg", "upper_deg", "speed_deg_s"))
        past = [angles[:, i].max() - upper if upper is not None else np.nan]
        past.append(lower - angles[:, i].min() if lower is not None else np.nan)
        table[name] = {
            "past_position_limit_deg": float(max(np.nanmax(past), 0.0))
            if not np.all(np.isnan(past))
            else float("nan"),
            "past_speed_limit_deg_s": float(max(np.abs(speeds[:, i]).max() - speed, 0.0))
            if speed is not None
            else float("nan"),
            "range_deg": [float(angles[:, i].min()), float(angles[:, i].max())],
            "max_speed_deg_s": float(np.abs(speeds[:, i]).max()),
            "rms_error_deg": float(np.sqrt(np.mean(errors[:, i] ** 2))),
        }
    return table


def sine(out: Path, duration: float | None) -> dict:
    """The 3-DOF sine against its tightened limits: figure and summary."""
    result = run_experiment(load(HERE / "configs" / "arm3dof_sine_limits.yaml", duration))
    summary = {"limits": limits_kept(result), "step_time_ms": result.metrics()["step_time_ms"]}
    for name, row in summary["limits"].items():
        print(
            f"{name:9s} past position limit {row['past_position_limit_deg']:.3f} deg, "
            f"past speed limit {row['past_speed_limit_deg_s']:.3f} deg/s, "
            f"RMS error {row['rms_error_deg']:.2f} deg"
        )
    (out / "sine_summary.json").write_text(json.dumps(summary, indent=1))
    plot_overlay(
        {"NMPC with soft limits": result},
        path=out / "sine_limits.png",
        title="3-DOF arm, sines; shoulder within +-20 deg, base yaw below 45 deg/s",
        panels=("angles", "velocities"),
    )
    return summary


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/trajectories", help="output folder")
    parser.add_argument("--duration", type=float, default=None, help="simulated time, s")
    parser.add_argument("--sine", action="store_true", help="the 3-DOF sine with limits")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.sine:
        return sine(out, args.duration)
    results, summary = {}, {}
    for name, path in CONFIGS.items():
        config = load(path, args.duration)
        result = run_experiment(config)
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
