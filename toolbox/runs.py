"""Run a set of experiments in processes, and write one run's files.

A failing run does not stop the others: :func:`run_all` hands each result
over as it finishes and reports the failures by name.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from toolbox.config import ExperimentConfig
from toolbox.experiment import run_experiment
from toolbox.io import write_json, write_text
from toolbox.result import Result

log = logging.getLogger(__name__)


@dataclass
class Runs:
    """Outcome of :func:`run_all`.

    Attributes
    ----------
    results : dict of str to Result
        The runs that finished, in the order of the configs.
    failures : dict of str to str
        The runs that raised: name -> one-line error (``TypeName: message``).
    """

    results: dict[str, Result] = field(default_factory=dict)
    failures: dict[str, str] = field(default_factory=dict)


def default_jobs(requested: int = 0) -> int:
    """Processes to use: ``requested`` if > 0, else up to 2 (the machines have 2 cores)."""
    return requested if requested > 0 else min(2, os.cpu_count() or 1)


def one_line(err: BaseException) -> str:
    """``TypeName: first line of the message``."""
    lines = str(err).strip().splitlines()
    return f"{type(err).__name__}: {lines[0]}" if lines else type(err).__name__


def run_all(
    configs: dict[str, ExperimentConfig],
    jobs: int = 1,
    on_result: Callable[[str, Result], None] | None = None,
    quiet: bool = False,
) -> Runs:
    """Run configs (name -> config) in ``jobs`` processes (1: in this process).

    ``on_result(name, result)`` is called in this process as each run
    finishes (for example to write its files). A run that raises is logged and
    recorded in :attr:`Runs.failures`; the others go on. A progress bar over
    the finished runs goes to stderr unless ``quiet`` or stderr is not a terminal.
    """
    from tqdm import tqdm

    done: dict[str, Result] = {}
    failures: dict[str, str] = {}
    bar = tqdm(total=len(configs), desc="runs", unit="run", disable=True if quiet else None)

    def finish(name: str, outcome: tuple[Result | None, str | None]) -> None:
        result, error = outcome
        if error is not None:
            failures[name] = error
            log.error("run %s failed: %s", name, error)
        else:
            done[name] = result
            if on_result is not None:
                on_result(name, result)
        bar.update()

    try:
        if jobs <= 1:
            for name, config in configs.items():
                finish(name, _run_safely(config))
        else:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                futures = {pool.submit(_run_safely, c): name for name, c in configs.items()}
                for future in as_completed(futures):
                    try:
                        outcome = future.result()
                    except Exception as err:  # a worker died
                        outcome = (None, one_line(err))
                    finish(futures[future], outcome)
    finally:
        bar.close()
    return Runs(
        results={n: done[n] for n in configs if n in done},
        failures={n: failures[n] for n in configs if n in failures},
    )


def _run_safely(config: ExperimentConfig) -> tuple[Result | None, str | None]:
    """``(result, None)``, or ``(None, one-line error)`` if the run raised (picklable)."""
    try:
        return run_experiment(config), None
    except Exception as err:  # reported by run_all, the other runs go on
        log.debug("run %s failed", config.name, exc_info=True)
        return None, one_line(err)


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
    """Write ``result.npz``/``.json``, ``config.yaml``, ``metrics.json`` and a PNG into ``out``.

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
            title = f"{config.name}: {result.facts.controller}"
            result.plot(staging / "trajectories.png", title=title)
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
