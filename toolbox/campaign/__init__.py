"""Fault campaigns: a sweep file expands into runs that Dask workers run, store and summarize.

``load_sweep`` validates every run first; ``run_sweep`` runs what is pending
into ``DIR/runs/<run id>/`` and writes ``DIR/summary.json``/``summary.md`` and
the figures; ``dry_run`` counts and estimates. See docs/campaigns.md.
``run_configs`` runs named configs (``toolbox paper``, ``toolbox compare``) on
the same engine.
"""

from toolbox.campaign.driver import Runs, dry_run, records, run_configs, run_sweep, write_summary
from toolbox.campaign.spec import Run, Sweep, load_sweep, run_id
from toolbox.campaign.store import RunStore

__all__ = [
    "Run",
    "RunStore",
    "Runs",
    "Sweep",
    "dry_run",
    "load_sweep",
    "records",
    "run_configs",
    "run_id",
    "run_sweep",
    "write_summary",
]
