"""Files of a campaign: ``DIR/runs/<run id>/`` per run, written atomically, with done/failed state.

A run's folder holds ``config.yaml`` and ``run.json`` (variant, scenario)
from its start, ``result.npz``/``result.json`` when the sweep saves full
results (and ``trajectories.png`` for the named runs of ``toolbox paper`` and
``toolbox compare``), then ``metrics.json``, written last: a run is *done* exactly when
``metrics.json`` exists. Every file goes through a temporary file and a
rename, so a process killed at any moment leaves either the whole file or
none (at most a hidden ``.*.tmp`` file, removed by :meth:`RunStore.clean`).
A run that raised has ``error.json`` (one-line error and traceback) and no
``metrics.json``: it is *failed*.
"""

from __future__ import annotations

import json
from pathlib import Path

from toolbox.config_loader import config_yaml
from toolbox.io import atomic_write, write_json

DONE, FAILED, TODO = "done", "failed", "todo"
#: The files of a run's outcome (:meth:`RunStore.reset` removes them)
OUTCOME_FILES = ("metrics.json", "error.json", "result.npz", "result.json", "trajectories.png")
__all__ = ["DONE", "FAILED", "TODO", "RunStore", "write_bytes", "write_json", "write_text"]


def write_bytes(path: str | Path, write) -> None:
    """Write a file atomically: ``write(f)`` fills a binary file object."""
    atomic_write(Path(path), write)


def write_text(path: str | Path, text: str) -> None:
    """Write a text file atomically."""
    atomic_write(Path(path), lambda f: f.write(text.encode()))


class RunStore:
    """The run folders under ``root/runs``.

    Parameters
    ----------
    root : path
        The campaign's output folder (``--out``).
    """

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.runs_dir = self.root / "runs"

    def path(self, run_id: str) -> Path:
        return self.runs_dir / run_id

    def state(self, run_id: str) -> str:
        """``done`` (metrics.json exists), ``failed`` (error.json only) or ``todo``."""
        folder = self.path(run_id)
        if (folder / "metrics.json").is_file():
            return DONE
        if (folder / "error.json").is_file():
            return FAILED
        return TODO

    def states(self, run_ids) -> dict[str, str]:
        return {run_id: self.state(run_id) for run_id in run_ids}

    def begin(self, run_id: str, config: dict, info: dict, base_dir: str | None = None) -> None:
        """Write ``config.yaml`` and ``run.json`` (variant, scenario) of a run about to start.

        With ``base_dir``, ``config.yaml`` names it (``relative_to``), so that the
        file loads with its relative paths from the run's folder.
        """
        folder = self.path(run_id)
        text = config_yaml(config, base_dir)
        atomic_write(folder / "config.yaml", lambda f: f.write(text.encode()))
        write_json(folder / "run.json", {"run_id": run_id, **info})

    def finish(self, run_id: str, metrics: dict, result=None, figure: str | None = None) -> None:
        """Record a finished run: the result files (if given) and, with a ``figure`` title,
        its figures (``trajectories.png``, :meth:`Result.draw`), then ``metrics.json`` last."""
        folder = self.path(run_id)
        if result is not None:
            result.save(folder / "result.npz")
        if figure is not None:
            result.draw(folder, title=figure)
        write_json(folder / "metrics.json", metrics)
        (folder / "error.json").unlink(missing_ok=True)

    def fail(self, run_id: str, error: str, traceback: str = "") -> None:
        """Record a run that raised: ``error.json`` with the one-line error and the traceback."""
        write_json(self.path(run_id) / "error.json", {"error": error, "traceback": traceback})

    def reset(self, run_id: str) -> None:
        """Remove what a run's earlier outcome left (its state becomes *todo*), so that it
        runs again; other files in its folder are left alone."""
        for name in OUTCOME_FILES:
            (self.path(run_id) / name).unlink(missing_ok=True)

    def metrics(self, run_id: str) -> dict | None:
        """The metrics of a done run, None otherwise."""
        path = self.path(run_id) / "metrics.json"
        return json.loads(path.read_text()) if path.is_file() else None

    def error(self, run_id: str) -> dict | None:
        path = self.path(run_id) / "error.json"
        return json.loads(path.read_text()) if path.is_file() else None

    def clean(self) -> int:
        """Remove temporary files a killed writer left behind; return how many."""
        if not self.runs_dir.is_dir():
            return 0
        count = 0
        for tmp in self.runs_dir.glob("*/.*.tmp"):
            tmp.unlink(missing_ok=True)
            count += 1
        return count
