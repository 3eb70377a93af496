"""``toolbox compare CONFIG...``: run several experiments, one table and overlay figures."""

from __future__ import annotations

from pathlib import Path

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError


def chi_table(entries: dict[str, dict], reference: dict | None = None) -> str:
    """Markdown chi table (rad^2) per interval and angle, with step-time medians.

    ``entries``: name -> metrics-like dict with ``chi`` and ``step_time_ms``;
    ``reference``: name -> chi dict shown in brackets beside ours (the paper's).
    """
    reference = reference or {}
    header = "| run | " + " | ".join(f"{k} ({i})" for i in "abcd" for k in ("th1", "th2"))
    lines = [header + " | step ms (median) | failures |", "|---" * 11 + "|"]
    for name, entry in entries.items():
        paper = reference.get(name)
        cells = []
        for i in range(4):
            for k in ("th1", "th2"):
                ours = f"{entry['chi'][k][i]:.2f}"
                cells.append(f"{ours} [{paper[k][i]}]" if paper else ours)
        st = entry["step_time_ms"]["median"]
        lines.append(
            f"| {name} | "
            + " | ".join(cells)
            + f" | {st:.3f} | {entry.get('solver_failures', 0)} |"
        )
    return "\n".join(lines) + "\n"


def run_compare(paths: list[str], out: Path, duration: float | None = None, jobs: int = 1) -> dict:
    """Run each config file; write ``compare.md``, ``compare.json``, overlay figures and runs."""
    from toolbox.cli import write_run
    from toolbox.paper import run_all
    from toolbox.plotting import plot_overlay
    from toolbox.result import atomic_write, write_json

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
    results = run_all(configs, jobs=jobs)
    entries = {}
    for name, result in results.items():
        metrics = write_run(out / "runs" / name, configs[name], result)
        entries[name] = {
            "controller": result.meta["controller"],
            "chi": metrics["chi"],
            "step_time_ms": metrics["step_time_ms"],
            "solver_failures": metrics["solver_failures"],
            "step_info": metrics.get("step_info"),
        }
    write_json(out / "compare.json", {"runs": entries})
    text = "## Comparison\n\nchi (rad^2) per interval.\n\n" + chi_table(entries)
    atomic_write(out / "compare.md", lambda f: f.write(text.encode()))
    plot_overlay(
        results,
        path=out / "compare.png",
        title="comparison",
        panels=("angles", "inputs", "step_time"),
    )
    return entries


def _command(args) -> int:
    from toolbox.paper import default_jobs

    run_compare(args.configs, Path(args.out), duration=args.duration, jobs=default_jobs(args.jobs))
    print((Path(args.out) / "compare.md").read_text())
    print(f"wrote {args.out}/")
    return 0


def add_subcommands(subparsers) -> None:
    """Register ``toolbox compare``."""
    p = subparsers.add_parser("compare", help="run several configs; one table and overlay figures")
    p.add_argument("configs", nargs="+", help="experiment YAML files")
    p.add_argument("--out", default="runs/compare", help="output folder (default runs/compare)")
    p.add_argument("--duration", type=float, help="override every config's simulated time, s")
    p.add_argument("--jobs", type=int, default=0, help="processes (default: up to 2)")
    p.set_defaults(func=_command)
