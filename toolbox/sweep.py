"""``toolbox sweep SWEEP.yaml``: a fault campaign on Dask, resumable, with its summary."""

from __future__ import annotations

from pathlib import Path


def _command(args) -> int:
    from toolbox.campaign import dry_run, load_sweep, run_sweep

    sweep = load_sweep(args.sweep)  # every run validated before anything runs or is written
    out = Path(args.out) if args.out else Path("runs") / "sweeps" / Path(args.sweep).stem
    if args.dry_run:
        info = dry_run(sweep, out, workers=args.workers)
        print(
            f"{info['runs']} runs: {info['done']} done, {info['failed']} failed, "
            f"{info['todo']} to do"
        )
        for variant, probe in info["probe"].items():
            print(
                f"  {variant}: build {probe['build_s']:.1f} s, "
                f"{probe['s_per_sim_s']:.3f} s per simulated s"
            )
        print(f"estimate: {info['estimate_s'] / 60:.1f} min on {info['workers']} workers")
        return 0
    outcome = run_sweep(
        sweep,
        out,
        workers=args.workers,
        scheduler=args.scheduler,
        retry_failed=args.retry_failed,
    )
    runs = outcome["summary"]["runs"]
    print(f"{runs['total']} runs: {runs['done']} done, {runs['failed']} failed")
    print(f"wrote {out}/summary.md")
    return 0 if runs["failed"] == 0 else 1


def add_subcommands(subparsers) -> None:
    """Register ``toolbox sweep``."""
    p = subparsers.add_parser("sweep", help="run a fault campaign (a sweep file) on Dask")
    p.add_argument("sweep", help="sweep YAML file")
    p.add_argument("--out", help="output folder (default runs/sweeps/NAME)")
    p.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    p.add_argument("--scheduler", help="address of an existing Dask scheduler (tcp://host:port)")
    p.add_argument("--retry-failed", action="store_true", help="rerun the failed runs too")
    p.add_argument("--dry-run", action="store_true", help="count the runs and estimate the time")
    p.set_defaults(func=_command)
