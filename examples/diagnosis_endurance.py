"""False alarms of the diagnosers on a long noisy run without a fault.

    python examples/diagnosis_endurance.py examples/configs/noise_ekf_sqp.yaml \
        --duration 3600 --diagnoser momentum

Runs the config's arm without its faults for ``--duration`` s, the reference
cycling through the config's steps every 10 s (so the arm moves all along),
with the adaptive NMPC using ``--diagnoser`` on every actuator, and prints the
fault alarms (all of them false) and the number per hour (docs/diagnosis.md).
``--gain-ekf``: the EKF also carries a gain state per actuator (not planned with).
``--diagnoser`` is a name or a YAML mapping (``'{type: momentum, compile: false}'``);
``--set KEY=VALUE`` (repeatable) sets a dotted config key to a YAML value first, as a
sweep's ``set:`` does (the 3-DOF arm's noisy encoders, for example);
``--reference-as-is`` keeps the config's reference (a sine set with ``--set``) instead
of its steps::

    python examples/diagnosis_endurance.py examples/configs/arm3dof_nominal.yaml \
        --duration 600 --diagnoser '{type: momentum, compile: false}' \
        --set 'plant.measurement={outputs: angles, noise_std: [8.7e-4, 8.7e-4, 8.7e-4]}' \
        --set 'controller.estimator={type: ekf, compile: false, velocity_noise_std: 0.02}'
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import yaml

from toolbox.campaign.spec import set_path
from toolbox.config import ConfigError, ExperimentConfig
from toolbox.experiment import run_experiment


def endurance_config(
    path: str,
    duration: float,
    diagnoser: str | dict,
    gain_ekf: bool = False,
    overrides: dict | None = None,
    steps: bool = True,
) -> ExperimentConfig:
    """The config with ``overrides`` (dotted key -> value) set, without faults, its
    reference's steps repeated every 10 s (with ``steps``; else its reference as it is,
    a sine for example), Adaptive(diagnoser)."""
    base = ExperimentConfig.from_yaml(path)
    data = base.to_dict()
    for key, value in (overrides or {}).items():
        set_path(data, key, value)
    if steps:
        angles = data["reference"].get("angles_deg")
        if not angles:
            raise ConfigError("reference.angles_deg", "the steps to repeat (or --reference-as-is)")
        n = int(np.ceil(duration / 10.0))
        data["reference"] = {
            "times": [10.0 * i for i in range(n)],
            "angles_deg": [angles[i % len(angles)] for i in range(n)],
        }
    data.update(duration=duration, faults=[])
    n_u = ExperimentConfig.load(data, base_dir=base.base_dir).reference.n_y
    wrapper = {"type": "adaptive", "actuators": list(range(n_u)), "diagnoser": diagnoser}
    data["controller"]["wrappers"] = [wrapper]
    if gain_ekf:
        data["controller"]["estimator"].update(gains=list(range(n_u)), plan_with_gains=False)
    return ExperimentConfig.load(data, base_dir=base.base_dir)


def yaml_value(text: str, where: str):
    """``text`` read as a YAML value; a clear exit naming ``where`` if it is not one."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as err:
        kind = err.__class__.__name__
        raise SystemExit(f"{where}: not a YAML value ({kind}): {text!r}") from None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("config")
    parser.add_argument("--duration", type=float, default=3600.0, help="s")
    parser.add_argument("--diagnoser", default="momentum")
    parser.add_argument("--gain-ekf", action="store_true")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument(
        "--reference-as-is",
        action="store_true",
        help="keep the config's reference (after --set) instead of repeating its steps",
    )
    args = parser.parse_args()
    overrides = {}
    for item in args.set:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--set {item!r}: expected KEY=VALUE")
        overrides[key] = yaml_value(value, f"--set {key}")
    diagnoser = yaml_value(args.diagnoser, "--diagnoser")
    start = time.perf_counter()
    try:
        config = endurance_config(
            args.config, args.duration, diagnoser, args.gain_ekf, overrides,
            steps=not args.reference_as_is,
        )  # fmt: skip
    except ConfigError as err:
        raise SystemExit(f"{args.config}: {err}") from None
    result = run_experiment(config)
    alarms = [e for e in result.events if e.get("type") in ("fault_alarm", "sensor_alarm")]
    hours = args.duration / 3600.0
    print(
        json.dumps(
            {
                "diagnoser": diagnoser,
                "set": overrides,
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
