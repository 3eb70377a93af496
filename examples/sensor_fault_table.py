"""Sensor-fault table of the sensor campaigns (docs/diagnosis.md), from their metrics.

    python examples/sensor_fault_table.py runs/sweeps/sensor_bias runs/sweeps/sensor_drift \
        runs/sweeps/sensor_loss

Reads each campaign folder's finished runs (``runs/*/metrics.json``) and prints, per
campaign and variant: the runs, the faults detected (a sensor alarm on the faulty
sensor, or a fault alarm on the faulty actuator) with a 95 % bootstrap interval, the
median detection delay, the isolated runs, and the runs with a false fault alarm (on
a healthy actuator, or before the onset) and with a false sensor alarm.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from toolbox.campaign.summary import bootstrap_rate_ci
from toolbox.campaign.table import run_folders


def load(folder: Path) -> list[dict]:
    """(variant, ftc metrics) of each finished run of a campaign folder."""
    runs = []
    for run in run_folders(folder):
        if (run / "metrics.json").is_file():
            info = json.loads((run / "run.json").read_text())
            ftc = json.loads((run / "metrics.json").read_text())["ftc"]
            runs.append({"variant": info["variant"], "ftc": ftc})
    return runs


def rate(flags) -> str:
    r = bootstrap_rate_ci(flags, n_boot=2000, seed=0)
    if r["rate"] is None:
        return "-"
    low, high = r["ci95"]
    return f"{r['n'] * r['rate']:.0f}/{r['n']} [{100 * low:.0f}%, {100 * high:.0f}%]"


def table(folders: list[Path]) -> str:
    lines = [
        "| campaign | variant | runs | detected | median delay s (range) | isolated | "
        "false fault alarm | false sensor alarm |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for folder in folders:
        runs = load(folder)
        for variant in sorted({r["variant"] for r in runs}):
            ftc = [r["ftc"] for r in runs if r["variant"] == variant]
            faults = [p for f in ftc for p in f["per_fault"]]
            delays = [p["detection_delay_s"] for p in faults if p["detected"]]
            delay = "-"
            if delays:
                delay = f"{np.median(delays):.3f} ({min(delays):.3f} to {max(delays):.3f})"
            fault_alarms = [f["false_alarms"] - f["false_sensor_alarms"] > 0 for f in ftc]
            lines.append(
                f"| {folder.name} | {variant} | {len(ftc)} | "
                f"{rate([p['detected'] for p in faults])} | {delay} | "
                f"{rate([f['isolated'] for f in ftc])} | {rate(fault_alarms)} | "
                f"{rate([f['false_sensor_alarms'] > 0 for f in ftc])} |"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folders", nargs="+", type=Path)
    print(table(parser.parse_args().folders))


if __name__ == "__main__":
    main()
