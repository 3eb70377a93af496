"""Benchmark of the campaign engine: the same 20 runs on 1 and on 2 Dask workers.

Each pass runs a fresh copy of a 20-run sweep (20 fault magnitudes on tau1,
nominal NMPC, analytic predictor, SQP, ``--duration`` s runs) into its own
empty folder, on a LocalCluster started *before* the clock starts (cluster
start-up and worker imports are not counted; the controllers' builds are).
It reports per pass the wall time, the throughput (runs per minute), and the
overhead fraction ``1 - sum(closed-loop time) / (wall time x workers)``:
everything that is not simulating, that is scheduling, storage, building the
controller once per worker and the summary. The 2-worker pass also gives the
throughput ratio to one worker.

Usage::

    PYTHONPATH=. python benchmarks/bench_sweep.py [--runs 20] [--duration 5] [--out bench.json]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from toolbox.campaign import load_sweep, run_sweep  # noqa: E402
from toolbox.campaign.engine import open_client  # noqa: E402
from toolbox.campaign.store import write_json  # noqa: E402


def sweep_file(folder: Path, runs: int, duration: float) -> Path:
    gains = [round(0.2 + 0.75 * i / max(runs - 1, 1), 4) for i in range(runs)]
    spec = {
        "base": str(ROOT / "examples" / "configs" / "nominal_fault_sqp.yaml"),
        "set": {
            "duration": duration,
            "reference": {
                "times": [0.0, duration / 2],
                "angles_deg": [[40.0, -30.0], [-20.0, 30.0]],
            },
            "faults.0.start_time": duration / 4,
        },
        "grid": {"faults.0.gain": gains},
    }
    path = folder / "bench.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def one_pass(path: Path, workers: int, out: Path) -> dict:
    client, cluster = open_client(workers=workers)
    try:
        client.run(lambda: __import__("toolbox.experiment"))  # imports before the clock
        start = time.perf_counter()
        outcome = run_sweep(path, out, client=client, progress=False)
        wall = time.perf_counter() - start
    finally:
        client.close()
        cluster.close()
    counts = outcome["counts"]
    return {
        "workers": workers,
        "runs": counts["done"],
        "failed": counts["failed"],
        "wall_s": wall,
        "runs_per_min": 60 * counts["done"] / wall,
        "loop_s": counts["loop_s"],
        "worker_s": counts["run_s"],
        "overhead_fraction": 1 - counts["loop_s"] / (wall * workers),
        "engine_wall_s": counts["wall_s"],  # without loading the sweep and the final summary
        "engine_overhead_fraction": 1 - counts["loop_s"] / (counts["wall_s"] * workers),
        "mean_run_s": counts["loop_s"] / max(counts["done"], 1),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--duration", type=float, default=5.0, help="simulated s per run")
    parser.add_argument("--out", help="write the numbers to this JSON file")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        path = sweep_file(tmp, args.runs, args.duration)
        assert len(load_sweep(path).runs) == args.runs
        passes = [one_pass(path, n, tmp / f"out{n}") for n in (1, 2)]
    ratio = passes[1]["runs_per_min"] / passes[0]["runs_per_min"]
    report = {"cpu_count": os.cpu_count(), "passes": passes, "throughput_ratio_2_to_1": ratio}
    for p in passes:
        print(
            f"{p['workers']} worker(s): {p['runs']} runs in {p['wall_s']:.1f} s "
            f"({p['runs_per_min']:.1f} runs/min, mean closed loop {p['mean_run_s']:.2f} s), "
            f"overhead {100 * p['overhead_fraction']:.1f} %"
        )
    print(f"throughput 2 workers / 1 worker: {ratio:.2f}x")
    if args.out:
        write_json(args.out, report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
