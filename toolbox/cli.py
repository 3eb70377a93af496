"""Command line: ``toolbox run CONFIG``, and the subcommands other modules register.

Exit codes: 0 success; 1 some runs failed (the others are written); 2 bad
input (config, file, output folder), after one ``toolbox: ...`` line on stderr;
130 interrupted.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from toolbox.campaign.engine import quiet_dask
from toolbox.config_loader import ConfigError
from toolbox.report import one_line

log = logging.getLogger("toolbox")

#: Modules whose ``add_subcommands(subparsers)`` registers more subcommands.
SUBCOMMANDS = (
    "toolbox.training.cli",
    "toolbox.paper",
    "toolbox.compare",
    "toolbox.sweep",
    "toolbox.precompile",
)


def add_quiet_option(parser, *flags: str) -> None:
    """Add ``-q``/``--quiet`` (or ``flags``) to a command's parser; ``args.quiet`` then
    goes through :func:`progress_shown`."""
    parser.add_argument(
        *(flags or ("-q", "--quiet")),
        action="store_true",
        help="no progress bar (none is drawn when stderr is not a terminal)",
    )


def progress_shown(quiet: bool) -> bool:
    """Whether a command draws progress bars: not with ``-q``, and only for a terminal
    (into a log file or a pipe, a bar's redraws would be noise)."""
    return not quiet and sys.stderr.isatty()


def _run(args) -> int:
    from toolbox.config import ExperimentConfig
    from toolbox.runs import run_into

    config = ExperimentConfig.from_yaml(args.config)
    if args.duration is not None:
        config = config.replace(duration=args.duration)
    if config.controller.default_estimator:
        log.info(
            "controller.estimator: the EKF with its defaults ({type: ekf}), the estimator "
            "that nmpc.offset: disturbance_observer gets when none is given"
        )
    out = Path(args.out) if args.out else Path("runs") / config.name
    run_into(out, config, progress_shown(args.quiet))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="toolbox", description=__doc__)
    parser.add_argument(
        "-v", "--verbose", action="store_true", help="debug logging (Dask and distributed at INFO)"
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one experiment from a YAML config")
    run.add_argument("config", help="experiment YAML file")
    run.add_argument("--out", help="output folder (default runs/NAME)")
    run.add_argument("--duration", type=float, help="override the simulated time, s")
    add_quiet_option(run)
    run.set_defaults(func=_run)
    for module in SUBCOMMANDS:
        __import__(module, fromlist=["add_subcommands"]).add_subcommands(sub)
    for command in sub.choices.values():  # -v also after the command (toolbox sweep X -v)
        command.add_argument(
            "-v",
            "--verbose",
            action="store_true",
            default=argparse.SUPPRESS,
            help="debug logging (Dask and distributed at INFO)",
        )
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING)
    quiet_dask(args.verbose)  # here and in the campaign engine's worker processes
    try:
        return args.func(args)
    except ConfigError as err:
        print(f"toolbox: invalid config: {one_line(err, with_type=False)}", file=sys.stderr)
    except (FileNotFoundError, ValueError) as err:
        print(f"toolbox: {one_line(err, with_type=False)}", file=sys.stderr)
    except OSError as err:  # an output that cannot be written after all (disk full, ...)
        where = f" {err.filename}" if err.filename else ""
        reason = one_line(err.strerror or err, with_type=False)
        print(f"toolbox: cannot write{where}: {reason}", file=sys.stderr)
    except KeyboardInterrupt:
        print("toolbox: interrupted", file=sys.stderr)
        return 130
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
