"""One run into its folder (``toolbox run``), and what the commands that run many share.

Sets of runs (``toolbox paper``, ``toolbox compare``, ``toolbox sweep``) go
through the campaign engine (:mod:`toolbox.campaign`); the commands that
start them take its worker count as ``--jobs`` (:func:`add_jobs_option`).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from toolbox.config import ExperimentConfig
from toolbox.experiment import run_experiment
from toolbox.io import write_json, write_text
from toolbox.result import Result


def add_jobs_option(parser) -> None:
    """Add ``--jobs N`` to a command's parser: the campaign engine's worker processes.

    ``args.jobs`` is then None (``--jobs 0``, the default: one per core) or N >= 1
    (1: the runs go one after the other in this process); a negative N is a usage error.
    """
    parser.add_argument(
        "--jobs",
        type=_jobs,
        default=None,
        metavar="N",
        help="worker processes (default 0: one per core; 1: in this process)",
    )


def _jobs(text: str) -> int | None:
    import argparse

    try:
        jobs = int(text)
    except ValueError:
        jobs = -1
    if jobs < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {text!r}")
    return jobs or None


def prepare_folder(folder: str | Path) -> Path:
    """Create ``folder`` (and parents) and check that files can be written in it.

    Raises
    ------
    ValueError
        If it cannot be created or written, naming the folder.
    """
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as err:
        reason = err.strerror or str(err)
        raise ValueError(f"cannot write to output folder {folder}: {reason}") from None
    return folder


def write_run(
    out: str | Path, config: ExperimentConfig, result: Result, figure: bool = True
) -> dict:
    """Write ``result.npz``/``.json``, ``config.yaml``, ``metrics.json`` and the figures
    (:meth:`Result.draw`) into ``out``.

    The files are written into a staging folder inside ``out`` and moved into
    place only when all of them are complete, so a failure leaves no partial
    set. Returns the run's metrics.
    """
    out = prepare_folder(out)
    staging = Path(tempfile.mkdtemp(dir=out, prefix=".staging-"))
    try:
        result.save(staging / "result.npz")
        write_text(staging / "config.yaml", config.to_yaml(keep_paths=True))
        metrics = result.metrics()
        write_json(staging / "metrics.json", metrics)
        if figure:
            result.draw(staging, title=f"{config.name}: {result.facts.controller}")
        for path in sorted(staging.iterdir()):
            os.replace(path, out / path.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return metrics


def run_into(out: str | Path, config: ExperimentConfig, progress: bool = True) -> Path:
    """Run ``config``, write its files into ``out`` (:func:`write_run`) and print its
    metrics table and the folder; returns the folder."""
    from toolbox.report import format_metrics

    out = prepare_folder(out)
    result = run_experiment(config, progress=progress)
    metrics = write_run(out, config, result)
    steps = len(result.stats["success"])
    print(format_metrics(f"{config.name} ({result.facts.controller})", metrics, steps))
    print(f"wrote {out}/")
    return out
