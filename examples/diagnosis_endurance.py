"""False alarms of the diagnosers on a long noisy run without a fault.

    python examples/diagnosis_endurance.py examples/configs/noise_ekf_sqp.yaml \
        --duration 3600 --diagnoser momentum

Runs the config's arm without its faults for ``--duration`` s, the reference
cycling through the config's steps every 10 s (so the arm moves all along),
with the adaptive NMPC using ``--diagnoser`` on every actuator, and prints the
fault alarms (all of them false) and the number per hour (docs/diagnosis.md).
``--gain-ekf``: the EKF also carries a gain state per actuator (not planned with).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from toolbox.config import ExperimentConfig
from toolbox.experiment import run_experiment


def endurance_config(
    path: str, duration: float, diagnoser: str, gain_ekf: bool = False
) -> ExperimentConfig:
    """The config without faults, its reference repeated every 10 s, Adaptive(diagnoser)."""
    data = ExperimentConfig.from_yaml(path).to_dict()
    angles = data["reference"]["angles_deg"]
    n = int(np.ceil(duration / 10.0))
    data["reference"] = {
        "times": [10.0 * i for i in range(n)],
        "angles_deg": [angles[i % len(angles)] for i in range(n)],
    }
    data.update(duration=duration, faults=[])
    n_u = len(angles[0])
    wrapper = {"type": "adaptive", "actuators": list(range(n_u)), "diagnoser": diagnoser}
    data["controller"]["wrappers"] = [wrapper]
    if gain_ekf:
        data["controller"]["estimator"].update(gains=list(range(n_u)), plan_with_gains=False)
    return ExperimentConfig.load(data, base_dir=ExperimentConfig.from_yaml(path).base_dir)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("config")
    parser.add_argument("--duration", type=float, default=3600.0, help="s")
    parser.add_argument("--diagnoser", default="momentum")
    parser.add_argument("--gain-ekf", action="store_true")
    args = parser.parse_args()
    start = time.perf_counter()
    result = run_experiment(
        endurance_config(args.config, args.duration, args.diagnoser, args.gain_ekf)
    )
    alarms = [e for e in result.events if e.get("type") in ("fault_alarm", "sensor_alarm")]
    hours = args.duration / 3600.0
    print(
        json.dumps(
            {
                "diagnoser": args.diagnoser,
                "gain_ekf": args.gain_ekf,
                "simulated_s": args.duration,
                "wall_s": round(time.perf_counter() - start, 1),
                "alarms": alarms,
                "false_alarms_per_hour": len(alarms) / hours,
            },
            default=float,
        )
    )


if __name__ == "__main__":
    main()
