"""``toolbox compare CONFIG...``: run several experiments, one table and overlay figures."""

from __future__ import annotations

import sys
from pathlib import Path

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.io import write_json, write_text
from toolbox.report import chi_table, entry, format_failures
from toolbox.runs import add_jobs_option, prepare_folder


def load_configs(paths: list[str], duration: float | None = None) -> dict[str, ExperimentConfig]:
    """Load config files (name -> config), optionally overriding the duration (s).

    Raises
    ------
    ConfigError
        On a bad file, or two configs with the same name.
    """
    configs = {}
    for path in paths:
        config = ExperimentConfig.from_yaml(path)
        if duration is not None:
            config = config.replace(duration=duration)
        if config.name in configs:
            raise ConfigError(
                "name", f"two configs are named {config.name!r} ({path}); names must be unique"
            )
        configs[config.name] = config
    return configs


def run_compare(
    paths: list[str],
    out: Path,
    duration: float | None = None,
    jobs: int | None = 1,
    quiet: bool = False,
) -> tuple[dict, dict[str, str]]:
    """Run each config file; write ``compare.md``, ``compare.json``, overlay figures and runs.

    The runs go on the campaign engine (:func:`toolbox.campaign.run_configs`), in
    ``jobs`` worker processes (None: one per core; 1: in this process), each into
    ``out/runs/<name>/``.

    Returns
    -------
    entries : dict of str to dict
        Run name -> table entry (:func:`toolbox.report.entry`) of the runs that finished.
    failures : dict of str to str
        Run name -> one-line error of the runs that failed (also in ``compare.json``).
    """
    from toolbox.campaign import run_configs
    from toolbox.plotting import plot_overlay

    configs = load_configs(paths, duration)
    out = prepare_folder(out)
    runs = run_configs(configs, out, jobs, progress=not quiet)
    entries = {
        name: entry(runs.metrics[name], result.facts.controller)
        for name, result in runs.results.items()
    }
    write_json(out / "compare.json", {"runs": entries, "failures": runs.failures})
    text = "## Comparison\n\nchi (rad^2) per interval.\n\n" + chi_table(entries)
    if runs.failures:
        text += "\n## Failed runs\n\n"
        text += "".join(f"- {name}: {error}\n" for name, error in runs.failures.items())
    write_text(out / "compare.md", text)
    if runs.results:
        plot_overlay(
            runs.results,
            path=out / "compare.png",
            title="comparison",
            panels=("angles", "inputs", "step_time"),
        )
    return entries, runs.failures


def _command(args) -> int:
    from toolbox.cli import progress_shown

    _, failures = run_compare(
        args.configs,
        Path(args.out),
        duration=args.duration,
        jobs=args.jobs,
        quiet=not progress_shown(args.quiet),
    )
    print((Path(args.out) / "compare.md").read_text())
    print(f"wrote {args.out}/")
    if failures:
        print(format_failures(failures), file=sys.stderr)
    return 1 if failures else 0


def add_subcommands(subparsers) -> None:
    """Register ``toolbox compare``."""
    from toolbox.cli import add_quiet_option

    p = subparsers.add_parser("compare", help="run several configs; one table and overlay figures")
    p.add_argument("configs", nargs="+", help="experiment YAML files")
    p.add_argument("--out", default="runs/compare", help="output folder (default runs/compare)")
    p.add_argument("--duration", type=float, help="override every config's simulated time, s")
    add_jobs_option(p)
    add_quiet_option(p)
    p.set_defaults(func=_command)
