"""``toolbox sweep SWEEP.yaml``: a fault campaign on Dask, resumable, with its summary.

``toolbox sweep show DIR`` prints a finished (or interrupted) campaign's runs,
worst by chi sum first; ``toolbox sweep rerun DIR RUN_ID`` replays one of its
runs with full results and figures. ``show`` and ``rerun`` are read as
subcommands only when no file of that name exists, so a sweep file called
``show`` still runs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

SUBCOMMANDS = ("show", "rerun")


def _command(args) -> int:
    from toolbox.campaign import dry_run, load_sweep, run_sweep
    from toolbox.campaign.engine import check_scheduler
    from toolbox.cli import progress_shown

    if args.scheduler:
        check_scheduler(args.scheduler, insecure=args.insecure)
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
                f"{probe['s_per_sim_s']:.3f} s per simulated s, {probe['per_run_s']:.2f} s per run"
            )
        print(f"  start (the command, then the cluster): {info['startup_s']:.1f} s")
        print(
            f"  {info['parallel']:.1f} cores' worth of work for the runs "
            f"({info['other_load']:.1f} cores busy besides)"
        )
        print(f"  the summary and its figures: {info['summary_s']:.1f} s")
        estimate = info["estimate_s"]
        when = f"{estimate / 60:.1f} min" if estimate >= 60 else f"{estimate:.0f} s"
        print(f"estimate: {when} on {info['workers']} workers")
        return 0
    outcome = run_sweep(
        sweep,
        out,
        workers=args.workers,
        scheduler=args.scheduler,
        retry_failed=args.retry_failed,
        progress=progress_shown(args.quiet),
    )
    runs = outcome["summary"]["runs"]
    print(f"{runs['total']} runs: {runs['done']} done, {runs['failed']} failed")
    print(f"wrote {out}/summary.md, {out}/runs.csv")
    return 0 if runs["failed"] == 0 else 1


def _show(args) -> int:
    from toolbox.campaign.table import format_runs, index_records

    variants, recs = index_records(args.dir)
    if args.variant is not None and args.variant not in variants:
        raise ValueError(f"--variant {args.variant!r}: the sweep's variants are {variants}")
    print(format_runs(recs, worst=args.worst, variant=args.variant))
    return 0


def _rerun(args) -> int:
    from toolbox.campaign.table import index_records
    from toolbox.cli import progress_shown
    from toolbox.config import ExperimentConfig
    from toolbox.runs import run_into

    _, recs = index_records(args.dir)
    ids = {r["run_id"] for r in recs}
    if args.run_id not in ids:
        raise ValueError(f"{args.dir}: no run {args.run_id!r} in sweep.json")
    source = Path(args.dir) / "runs" / args.run_id / "config.yaml"
    if not source.is_file():
        raise FileNotFoundError(f"{source}: the run never started (no config stored)")
    config = ExperimentConfig.from_yaml(source)
    out = Path(args.out) if args.out else Path(args.dir) / "rerun" / args.run_id
    run_into(out, config, progress_shown(args.quiet))
    return 0


def _dispatch(args) -> int:
    """A sweep file, or ``show DIR`` / ``rerun DIR RUN_ID`` when no file ``show``/``rerun``
    exists."""
    if args.sweep in SUBCOMMANDS and not Path(args.sweep).exists():
        want = {"show": 1, "rerun": 2}[args.sweep]
        if len(args.extra) != want:
            usage = "show DIR" if args.sweep == "show" else "rerun DIR RUN_ID"
            raise ValueError(f"usage: toolbox sweep {usage}")
        args.dir, *ids = args.extra
        args.run_id = ids[0] if ids else None
        return _show(args) if args.sweep == "show" else _rerun(args)
    if args.extra:
        raise ValueError(f"sweep {args.sweep}: unexpected arguments {args.extra}")
    return _command(args)


def add_subcommands(subparsers) -> None:
    """Register ``toolbox sweep`` (a sweep file, or ``show`` / ``rerun`` a campaign folder)."""
    from toolbox.cli import add_quiet_option

    p = subparsers.add_parser(
        "sweep",
        help="run a fault campaign (a sweep file) on Dask; sweep show DIR; sweep rerun DIR ID",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("sweep", help="sweep YAML file, or show / rerun")
    p.add_argument("extra", nargs="*", help="show: DIR; rerun: DIR RUN_ID")
    p.add_argument("--out", help="output folder (default runs/sweeps/NAME; rerun: DIR/rerun/ID)")
    p.add_argument("--workers", type=int, help="local worker processes (default: one per core)")
    p.add_argument(
        "--scheduler",
        help="address of an existing Dask scheduler (tls://host:port; tcp:// on loopback only)",
    )
    p.add_argument(
        "--insecure",
        action="store_true",
        help="allow a plain tcp:// scheduler beyond this machine (see docs/security.md)",
    )
    p.add_argument("--retry-failed", action="store_true", help="rerun the failed runs too")
    p.add_argument("--dry-run", action="store_true", help="count the runs and estimate the time")
    p.add_argument("--worst", type=int, metavar="K", help="show: only the K worst runs")
    p.add_argument("--variant", metavar="V", help="show: only the runs of variant V")
    add_quiet_option(p)
    p.set_defaults(func=_dispatch)
