"""Diagnosis table of a campaign folder (docs/diagnosis.md), from its saved runs.

    python examples/diagnosis_table.py runs/sweeps/diagnosis

Reads every finished run (``save: full``), scores it with the typed faults of its
config (:func:`toolbox.ftc.ftc_metrics`) and prints, per variant: isolation,
detection and identification rates with 95 % bootstrap intervals, the median
detection delay (all faults, and losses to gain 0.7 or less), runs with an alarm
before the onset, and the chi (rad^2, summed) against the nominal NMPC in the same
scenario and against the adaptive NMPC with the gain search.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from toolbox.campaign.summary import bootstrap_median_ci, bootstrap_rate_ci, chi_sum
from toolbox.campaign.table import run_folders
from toolbox.result import Result


def load_runs(folder: Path) -> list[dict]:
    """(variant, scenario key, gain, metrics) of each run with a saved result."""
    runs = []
    for run in run_folders(folder):
        if not (run / "result.npz").is_file():
            continue
        info = json.loads((run / "run.json").read_text())
        result = Result.load(run / "result")
        scenario = info["scenario"]
        runs.append(
            {
                "variant": info["variant"],
                "key": json.dumps(scenario, sort_keys=True),
                "gain": scenario.get("faults.0.gain"),
                "metrics": result.metrics(),
            }
        )
    return runs


def table(runs: list[dict]) -> str:
    nominal = {r["key"]: chi_sum(r["metrics"]) for r in runs if r["variant"] == "nominal"}
    search = {r["key"]: chi_sum(r["metrics"]) for r in runs if r["variant"] == "search"}
    lines = [
        "| variant | runs | isolated | detected | identified within 0.05 by 1 s | "
        "median delay s (gain <= 0.7) | alarm before onset | beats nominal (chi) | "
        "beats search (chi) | median chi rad^2 |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for variant in sorted({r["variant"] for r in runs}):
        mine = [r for r in runs if r["variant"] == variant]
        ftc = [r["metrics"]["ftc"] for r in mine]
        faults = [p for f in ftc for p in f["per_fault"]]
        settled = [p["gain_settling_s"] is not None and p["gain_settling_s"] <= 1.0 for p in faults]
        delays = [
            f["per_fault"][0]["detection_delay_s"]
            for f, r in zip(ftc, mine)
            if r["gain"] is not None and r["gain"] <= 0.7 and f["per_fault"][0]["detected"]
        ]
        n_big = sum(r["gain"] is not None and r["gain"] <= 0.7 for r in mine)
        wins = [chi_sum(r["metrics"]) < nominal[r["key"]] for r in mine if r["key"] in nominal]
        beats = [chi_sum(r["metrics"]) < search[r["key"]] for r in mine if r["key"] in search]
        chis = [chi_sum(r["metrics"]) for r in mine]

        def rate(flags):
            out = bootstrap_rate_ci(flags)
            if out["rate"] is None:
                return "-"
            return f"{out['rate']:.0%} [{out['ci95'][0]:.0%}, {out['ci95'][1]:.0%}]"

        delay = "-"
        if delays:
            lo, hi = bootstrap_median_ci(delays)
            delay = (
                f"{np.median(delays):.3f} [{lo:.3f}, {hi:.3f}] ({n_big - len(delays)} undetected)"
            )
        lines.append(
            f"| {variant} | {len(mine)} | {rate([f['isolated'] for f in ftc])} | "
            f"{rate([p['detected'] for p in faults])} | {rate(settled)} | {delay} | "
            f"{sum(f['false_alarms_before_onset'] > 0 for f in ftc)} | "
            f"{rate(wins) if variant != 'nominal' else '-'} | "
            f"{rate(beats) if variant != 'search' else '-'} | {np.median(chis):.4f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folder", type=Path)
    args = parser.parse_args()
    print(table(load_runs(args.folder)))


if __name__ == "__main__":
    main()
