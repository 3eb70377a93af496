"""A campaign's runs as one table: ``runs.csv`` beside ``sweep.json``, and ``toolbox sweep show``.

One row per run: its id, variant and state, every swept key, chi summed over
the intervals and outputs (rad^2) and the main fault-tolerance metrics of a
done run (empty cells otherwise). A list metric gets one column per fault
(``ftc.recovery_time_s.0``: faults.0).
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

from toolbox.campaign.store import DONE, RunStore, write_text
from toolbox.campaign.summary import chi_sum, flatten

#: Metric columns of ``runs.csv`` after ``chi_sum``: dotted keys, or prefixes of per-fault lists
METRIC_COLUMNS = (
    "ftc.detection_delay_s",
    "ftc.false_alarms",
    "ftc.recovery_time_s",
    "ftc.max_deviation_deg",
    "solver_failures",
)
#: Metric columns added only when some run has them (a campaign on a tool path)
OPTIONAL_COLUMNS = ("tool.rms_mm", "tool.after.rms_mm", "tool.after.max_mm")
RUNS_CSV = "runs.csv"


def run_folders(out: str | Path) -> list[Path]:
    """The folders of a campaign's own runs, in its order: those its ``sweep.json``
    lists (a run folder left from an earlier version of the sweep, whose run id
    changed, is not one of them), or every folder under ``runs/`` without one."""
    out = Path(out)
    index = out / "sweep.json"
    if not index.is_file():
        return sorted(p for p in (out / "runs").iterdir() if p.is_dir())
    store = RunStore(out)
    return [store.path(run["run_id"]) for run in json.loads(index.read_text())["runs"]]


def index_records(out: str | Path) -> tuple[list[str], list[dict]]:
    """The variants and run records (as :func:`toolbox.campaign.driver.records`) of a
    campaign folder, from its ``sweep.json`` and the run folders.

    Raises
    ------
    FileNotFoundError
        If ``out`` holds no ``sweep.json`` (not a campaign folder).
    """
    out = Path(out)
    index = out / "sweep.json"
    if not index.is_file():
        raise FileNotFoundError(f"{out}: no sweep.json (not a campaign folder)")
    data = json.loads(index.read_text())
    store = RunStore(out)
    recs = []
    for run in data["runs"]:
        state = store.state(run["run_id"])
        metrics = store.metrics(run["run_id"]) if state == DONE else None
        recs.append({**run, "state": state, "metrics": metrics})
    return list(data.get("variants", [])), recs


def rows(records: list[dict]) -> tuple[list[str], list[dict]]:
    """Column names and one row (column -> value, None when empty) per run record."""
    swept = list(dict.fromkeys(k for r in records for k in r["scenario"]))
    flats = [flatten(r["metrics"]) if r["metrics"] else {} for r in records]
    metric_cols = []
    for col in METRIC_COLUMNS:
        keys = sorted(
            {k for f in flats for k in f if k == col or k.startswith(col + ".")},
            key=lambda k: (len(k), k),
        )
        metric_cols += keys or [col]
    metric_cols += [c for c in OPTIONAL_COLUMNS if any(c in f for f in flats)]
    columns = ["run_id", "variant", "state", *swept, "chi_sum", *metric_cols]
    table = []
    for rec, flat in zip(records, flats):
        row = {"run_id": rec["run_id"], "variant": rec["variant"], "state": rec["state"]}
        row.update({k: rec["scenario"].get(k) for k in swept})
        row["chi_sum"] = chi_sum(rec["metrics"]) if rec["metrics"] else None
        row.update({k: flat.get(k) for k in metric_cols})
        table.append(row)
    return columns, table


def write_runs_csv(out: str | Path, records: list[dict]) -> Path:
    """Write ``out/runs.csv`` (atomically) and return its path."""
    columns, table = rows(records)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows({k: "" if v is None else v for k, v in r.items()} for r in table)
    path = Path(out) / RUNS_CSV
    write_text(path, buffer.getvalue())
    return path


def worst_first(table: list[dict]) -> list[dict]:
    """Rows by chi sum, largest first; runs without one (failed, to do) last."""

    def key(row):
        value = row["chi_sum"]
        return (value is None or not math.isfinite(value), -(value or 0.0))

    return sorted(table, key=key)


def _cell(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def format_runs(records: list[dict], worst: int | None = None, variant: str | None = None) -> str:
    """The runs as a text table, worst by chi sum first.

    Parameters
    ----------
    records : list of dict
        Run records (:func:`index_records`).
    worst : int, optional
        Show only the first ``worst`` rows.
    variant : str, optional
        Show only this variant's runs.
    """
    columns, table = rows(records)
    if variant is not None:
        table = [r for r in table if r["variant"] == variant]
    table = worst_first(table)[:worst]
    cells = [[_cell(r[c]) for c in columns] for r in table]
    widths = [max([len(c)] + [len(row[i]) for row in cells]) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths)).rstrip()]
    lines += ["  ".join(v.ljust(w) for v, w in zip(row, widths)).rstrip() for row in cells]
    return "\n".join(lines)
