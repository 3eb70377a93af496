"""The table of the gain search's parameters (docs/diagnosis.md) from a campaign's summary.

    toolbox sweep examples/sweeps/adaptive_params.yaml --out runs/sweeps/adaptive_params
    python examples/adaptive_params_table.py runs/sweeps/adaptive_params

Reads ``summary.json`` and prints, per variant (a setting of n_s, n_c, dg_init): the
isolation, detection and identification rates and the runs with a false alarm (on a
healthy actuator or before the onset), each with its 95 % bootstrap interval; the median
detection delay; the median chi (rad^2, summed over the intervals and joints) and its
paired difference from the first variant (the paper's setting) on the same faults.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def rate(entry: dict) -> str:
    """``56% [31, 81]``: a rate and its 95 % interval, in percent."""
    low, high = entry["ci95"]
    return f"{entry['rate']:.0%} [{low * 100:.0f}, {high * 100:.0f}]"


def table(summary: dict) -> str:
    """The markdown table of ``summary`` (a campaign's ``summary.json``)."""
    variants = summary["variants"]
    reference = next(iter(variants))
    paired = {(c["a"], c["b"]): c for c in summary["comparisons"]}
    lines = [
        f"| setting | isolated | detected | identified within 0.05 by 1 s | runs with a false "
        f"alarm | median delay s | median chi | chi - {reference}: median [95 % CI] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, entry in variants.items():
        diagnosis = entry["diagnosis"]
        delay = diagnosis["detection_delay_s"]
        median = f"{delay['median']:.2f}" if delay.get("median") is not None else "-"
        pair = paired.get((name, reference))
        if pair is None:
            diff = "-"
        else:
            low, high = pair["ci95"]
            diff = f"{pair['median_difference']:+.4f} [{low:+.4f}, {high:+.4f}]"
        lines.append(
            f"| {name} | {rate(diagnosis['isolated'])} | {rate(diagnosis['detected'])} | "
            f"{rate(diagnosis['identified_1s'])} | {rate(diagnosis['false_alarm_runs'])} | "
            f"{median} ({delay['n_none']} undetected) | {entry['chi_sum']['median']:.3f} | {diff} |"
        )
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="the campaign's output folder")
    args = parser.parse_args(argv)
    print(table(json.loads((args.folder / "summary.json").read_text())))


if __name__ == "__main__":
    main()
