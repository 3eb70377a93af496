"""Command line: ``toolbox run CONFIG``, and the subcommands other modules register."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from toolbox.config_loader import ConfigError

log = logging.getLogger("toolbox")


def format_metrics(name: str, metrics: dict) -> str:
    """A short text table: chi per interval and angle, step times."""
    lines = [f"{name}", f"  {'chi (rad^2)':<12}" + "".join(f"{c:>9}" for c in "abcd")]
    for angle, values in metrics["chi"].items():
        lines.append(f"  {angle:<12}" + "".join(f"{v:9.3f}" for v in values))
    st = metrics["step_time_ms"]
    lines.append(
        f"  step time ms: median {st['median']:.3f}  p90 {st['p90']:.3f}  max {st['max']:.3f}"
        f"   solver failures: {metrics['solver_failures']}"
    )
    return "\n".join(lines)


def write_run(out: Path, config, result, figure: bool = True) -> dict:
    """Write result.npz/.json, config.yaml, metrics.json and (if ``figure``) a PNG into ``out``."""
    from toolbox.result import atomic_write, write_json

    out.mkdir(parents=True, exist_ok=True)
    result.save(out / "result.npz")
    atomic_write(out / "config.yaml", lambda f: f.write(config.to_yaml().encode()))
    metrics = result.metrics()
    write_json(out / "metrics.json", metrics)
    if figure:
        title = f"{config.name}: {result.meta['controller']}"
        result.plot(out / "trajectories.png", title=title)
    return metrics


def _run(args) -> int:
    from toolbox.experiment import load_and_run

    config, result = load_and_run(args.config, duration=args.duration, progress=not args.quiet)
    out = Path(args.out) if args.out else Path("runs") / config.name
    metrics = write_run(out, config, result)
    print(format_metrics(f"{config.name} ({result.meta['controller']})", metrics))
    print(f"wrote {out}/")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="toolbox", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one experiment from a YAML config")
    run.add_argument("config", help="experiment YAML file")
    run.add_argument("--out", help="output folder (default runs/NAME)")
    run.add_argument("--duration", type=float, help="override the simulated time, s")
    run.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_run)
    for module in ("toolbox.training.cli", "toolbox.paper", "toolbox.compare"):
        try:
            register = __import__(module, fromlist=["add_subcommands"]).add_subcommands
        except ImportError:
            continue
        register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING)
    try:
        return args.func(args)
    except ConfigError as err:
        print(f"toolbox: invalid config: {err}", file=sys.stderr)
        return 2
    except FileNotFoundError as err:
        print(f"toolbox: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("toolbox: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
