"""A whole campaign: validate the sweep, run what is pending, keep the summary up to date;
and a set of named runs (``toolbox paper``, ``toolbox compare``) on the same engine."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from toolbox.campaign.engine import controller_shape, pending, run_campaign, run_tasks
from toolbox.campaign.figures import campaign_figures, save_figures
from toolbox.campaign.spec import Sweep, load_sweep
from toolbox.campaign.store import DONE, FAILED, TODO, RunStore, write_json, write_text
from toolbox.campaign.summary import summarize, to_markdown
from toolbox.campaign.table import write_runs_csv

SUMMARY_EVERY_S = 10.0


def records(sweep: Sweep, store: RunStore) -> dict[str, dict]:
    """Run id -> record (variant, scenario, state, metrics) of every run, from the files."""
    out = {}
    for run in sweep.runs:
        state = store.state(run.run_id)
        out[run.run_id] = {
            "run_id": run.run_id,
            "variant": run.variant,
            "scenario": run.scenario,
            "state": state,
            "metrics": store.metrics(run.run_id) if state == DONE else None,
        }
    return out


def write_summary(out: str | Path, sweep: Sweep, recs: dict, figures: bool = False) -> dict:
    """Write ``summary.json``, ``summary.md`` and ``runs.csv`` (and the figures' PNGs)
    into ``out``."""
    out = Path(out)
    listing = list(recs.values())
    write_runs_csv(out, listing)
    summary = summarize(listing, sweep.variants)
    summary["sweep"] = {"source": sweep.source, "save": sweep.save, "axes": sweep.axes}
    write_json(out / "summary.json", summary)
    text = to_markdown(summary)
    if figures:
        figs = campaign_figures(listing, sweep.variants)
        paths = save_figures(figs, out)
        text += "\n## Figures\n\n" + "".join(f"![{p.stem}]({p.name})\n" for p in paths)
    write_text(out / "summary.md", text)
    return summary


def write_index(out: str | Path, sweep: Sweep) -> None:
    """``sweep.json``: the sweep's runs (id, variant, scenario) in order."""
    runs = [{"run_id": r.run_id, "variant": r.variant, "scenario": r.scenario} for r in sweep.runs]
    write_json(
        Path(out) / "sweep.json",
        {
            "source": sweep.source,
            "save": sweep.save,
            "variants": list(sweep.variants),
            "runs": runs,
        },
    )


def run_sweep(
    sweep: Sweep | str | Path,
    out: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    retry_failed: bool = False,
    progress: bool = True,
    client=None,
) -> dict:
    """Run a sweep into ``out``; return the engine's counts and the final summary.

    The sweep file is loaded and every run validated first (a
    :class:`ConfigError` then, and nothing written); done runs are skipped,
    failed ones too unless ``retry_failed``. The summary is rewritten at most
    every ``SUMMARY_EVERY_S`` seconds while runs finish, from the store on an
    interrupt (``KeyboardInterrupt``, raised again), and with the figures at
    the end.
    """
    if not isinstance(sweep, Sweep):
        sweep = load_sweep(sweep)
    out = Path(out)
    store = RunStore(out)
    write_index(out, sweep)
    recs = records(sweep, store)
    last = [time.monotonic()]

    def on_result(outcome: dict) -> None:
        rec = recs[outcome["run_id"]]
        rec["state"] = outcome["state"]
        rec["metrics"] = outcome.get("metrics") if outcome["state"] == DONE else None
        if time.monotonic() - last[0] >= SUMMARY_EVERY_S:
            write_summary(out, sweep, recs)
            last[0] = time.monotonic()

    try:
        counts = run_campaign(
            sweep,
            out,
            workers=workers,
            scheduler=scheduler,
            retry_failed=retry_failed,
            progress=progress,
            on_result=on_result,
            client=client,
        )
    except KeyboardInterrupt:  # the summary of what the store holds, then stop
        write_summary(out, sweep, records(sweep, store))
        raise
    summary = write_summary(out, sweep, recs, figures=True)
    return {"counts": counts, "summary": summary}


@dataclass
class Runs:
    """Outcome of :func:`run_configs`.

    Attributes
    ----------
    results : dict of str to Result
        The runs that finished, in the order of the configs (read back from their folders).
    metrics : dict of str to dict
        Their metrics (:meth:`Result.metrics`, as in their ``metrics.json``).
    failures : dict of str to str
        The runs that raised, in the order of the configs: name -> one-line error
        (``TypeName: message``); the traceback is in the run's ``error.json``.
    """

    results: dict = field(default_factory=dict)
    metrics: dict[str, dict] = field(default_factory=dict)
    failures: dict[str, str] = field(default_factory=dict)


def run_configs(
    configs: dict, out: str | Path, workers: int | None = None, progress: bool = True, client=None
) -> Runs:
    """Run named configs on the campaign engine, each into ``out/runs/<name>/``.

    Each run's folder gets what a sweep's run with ``save: full`` gets
    (``config.yaml``, ``run.json``, ``result.npz``/``.json``, ``metrics.json``;
    ``error.json`` if it raised) and ``trajectories.png``. A run that raises
    stops no other. What an earlier run of the same name left is replaced: the
    runs always run.

    Parameters
    ----------
    configs : dict of str to ExperimentConfig
        Name (a plain folder name) -> config.
    out : path
        Output folder.
    workers : int, optional
        Worker processes of a local Dask cluster (default: one per core); 1: the
        runs go one after the other in this process.
    progress, client :
        As for :func:`toolbox.campaign.engine.run_tasks`.

    Raises
    ------
    ValueError
        For a name that is not a plain folder name (``a/b``, ``..``).
    """
    from toolbox.result import Result

    for name in configs:
        if not name or Path(name).name != name or name in (".", ".."):
            raise ValueError(f"run name {name!r}: must be a plain folder name")
    store = RunStore(out)
    store.clean()
    tasks = []
    for name, config in configs.items():
        store.reset(name)
        tasks.append(
            {
                "run_id": name,
                "config": config.to_dict(),
                "base_dir": config.base_dir,
                "out": str(out),
                "save": "full",
                "figure": True,
                "variant": None,
                "scenario": None,
            }
        )
    outcomes = {}

    def keep(outcome: dict) -> None:
        outcomes[outcome["run_id"]] = outcome

    in_process = workers == 1 and client is None
    run_tasks(tasks, workers, None, progress, keep, client, in_process=in_process)
    runs = Runs()
    for name in configs:
        outcome = outcomes[name]
        if outcome["state"] == DONE:
            runs.results[name] = Result.load(store.path(name) / "result.npz")
            runs.metrics[name] = outcome["metrics"]
        else:
            runs.failures[name] = outcome["error"]
    return runs


def dry_run(sweep: Sweep, out: str | Path, workers: int | None = None, probe_s: float = 5.0):
    """Counts of done, failed and pending runs and a time estimate; writes nothing.

    The estimate is the sum of what the command does, each part measured here:

    - its start: a fresh process importing what the client imports, then the
      local cluster's start, the same import in the worker processes (they start
      together);
    - per variant with pending runs, one short timed run (``probe_s`` simulated
      seconds) in this process: the controller's build and its first step (which
      compiles and warms up) count once per distinct controller shape; the time
      per simulated second of the steps after the first is scaled to the pending
      runs' durations; a worker's work around each run (assembling its rig with
      the cached controller, scoring and storing it) is added per run;
    - the runs divided over the workers, at most one per core, each worker's
      share of a core lowered by what else the machine ran during the probes
      (the cores' busy time less this process's own, and less that of niced
      processes when this one runs at the default priority);
    - the final summary with its figures, drawn from the probes' metrics for
      every run into a scratch folder.

    Returns
    -------
    dict
        ``runs``, ``done``, ``failed``, ``todo``, ``workers``, ``probe`` (per
        variant ``build_s``, ``s_per_sim_s``, ``per_run_s``), ``startup_s``,
        ``other_load`` (busy cores besides this sweep), ``parallel`` (cores'
        worth of work the workers get), ``summary_s`` and ``estimate_s``.
    """
    from toolbox.config import ExperimentConfig
    from toolbox.experiment import assemble, run_closed_loop

    store = RunStore(out)
    states = store.states(r.run_id for r in sweep.runs)
    todo = pending(sweep, store)
    counts = {s: list(states.values()).count(s) for s in (DONE, FAILED, TODO)}
    workers = workers or os.cpu_count() or 1
    per_variant, metrics = {}, {}
    machine = BusyCores()
    for run in todo:
        if run.variant in per_variant:
            continue
        config = ExperimentConfig.load(run.config, base_dir=sweep.base_dir)
        duration = min(probe_s, config.duration)
        start = time.perf_counter()
        rig = assemble(config)
        built = time.perf_counter()
        result = run_closed_loop(rig, duration)
        wall = time.perf_counter() - built
        steps = result.stats["step_time"]
        # the first step compiles and warms up (a worker pays it once): left out
        warm = (wall - steps[0]) / (len(steps) - 1) if len(steps) > 1 else wall
        around = time.perf_counter()  # a worker's own work around each run
        assemble(config, controller=rig.controller)
        metrics[run.variant] = result.metrics()
        with tempfile.TemporaryDirectory() as scratch:  # storing it, as a worker does
            probe_store = RunStore(scratch)
            probe_store.begin(run.run_id, run.config, {"variant": run.variant}, sweep.base_dir)
            probe_store.finish(run.run_id, metrics[run.variant], None)
        per_variant[run.variant] = {
            "build_s": built - start + float(steps[0]),
            "s_per_sim_s": warm / config.plant.dt,
            "per_run_s": time.perf_counter() - around,
        }
    shapes = {controller_shape(r.config): r.variant for r in todo}
    build = sum(per_variant[v]["build_s"] for v in shapes.values())
    compute = sum(
        per_variant[r.variant]["s_per_sim_s"] * r.config["duration"]
        + per_variant[r.variant]["per_run_s"]
        for r in todo
    )
    cores = os.cpu_count() or 1
    other = machine.others()
    parallel = parallel_cores(workers, cores, other)
    startup = 2 * worker_start_s() if todo else 0.0
    summary_s = summary_time(sweep, store, todo, metrics) if todo else 0.0
    estimate = startup + build + compute / parallel + summary_s
    return {
        "runs": len(sweep.runs),
        **counts,
        "workers": workers,
        "probe": per_variant,
        "startup_s": startup,
        "other_load": other,
        "parallel": parallel,
        "summary_s": summary_s,
        "estimate_s": estimate,
    }


class BusyCores:
    """The machine's busy cores besides this process, from its creation to a call of
    :meth:`others`: the CPU time of all cores (:func:`psutil.cpu_times`) less this
    process's own. When this process runs at the default priority, the time of niced
    processes is left out too: they yield the cores to the sweep's workers."""

    def __init__(self):
        import psutil

        self._psutil = psutil
        self._skip_nice = os.nice(0) == 0 if hasattr(os, "nice") else False
        self._start = self._sample()

    def _sample(self) -> tuple[float, float, float]:
        times = self._psutil.cpu_times()
        # not busy: idle and waiting; guest time is counted in user (and nice) already
        idle = sum(getattr(times, k, 0.0) for k in ("idle", "iowait", "guest", "guest_nice"))
        if self._skip_nice:
            idle += getattr(times, "nice", 0.0)
        return time.perf_counter(), sum(times) - idle, time.process_time()

    def others(self) -> float:
        """Mean busy cores of other processes since creation (>= 0)."""
        (t0, busy0, own0), (t1, busy1, own1) = self._start, self._sample()
        if t1 - t0 <= 0:
            return 0.0
        return max(0.0, ((busy1 - busy0) - (own1 - own0)) / (t1 - t0))


def parallel_cores(workers: int, cores: int, other: float) -> float:
    """Cores' worth of work ``workers`` single-threaded processes get beside ``other``
    busy cores: each at most one core, the cores shared evenly among all that run."""
    share = min(1.0, cores / (other + workers))
    return max(workers * share, 1e-3)


def summary_time(sweep: Sweep, store: RunStore, todo: list, metrics: dict) -> float:
    """Wall time, s, of the final summary and its figures for the whole sweep, drawn
    in a scratch folder with each pending run given its variant's probe metrics."""
    recs = records(sweep, store)
    for run in todo:
        recs[run.run_id].update(state=DONE, metrics=metrics[run.variant])
    with tempfile.TemporaryDirectory() as scratch:
        start = time.perf_counter()
        write_summary(scratch, sweep, recs, figures=True)
        return time.perf_counter() - start


def worker_start_s() -> float:
    """Wall time, s, of a fresh Python process that imports what a campaign worker imports."""
    code = "import distributed, casadi, nlopt, toolbox.experiment, toolbox.campaign.engine"
    start = time.perf_counter()
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)
    return time.perf_counter() - start
