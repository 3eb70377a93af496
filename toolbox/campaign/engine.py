"""Run a sweep's runs on Dask: workers build, run and store; the client tracks and summarizes.

Tasks carry plain data only (the resolved config dict, the run id, the output
folder), so nothing from CasADi or NLopt is pickled. A worker keeps the
controllers it built in a small per-thread LRU cache keyed by the controller
*shape* (the config's ``controller`` and ``plant`` sections: everything the
controller is built from; faults, reference, duration and name are not
part of it) and builds a fresh plant per run; :func:`run_closed_loop` resets
the controller at the start of each run, and compiled functions come from
the disk cache.

The worker writes the run's files itself, so a finished run is on disk the
moment it ends, whatever happens to the client; the client only receives the
small metrics dict, for the summary. With ``--scheduler`` the workers must
therefore see the output folder at the same path (a shared file system).
"""

from __future__ import annotations

import importlib.util
import ipaddress
import logging
import os
import signal
import threading
import time
import traceback
from collections import OrderedDict
from collections.abc import Callable

from toolbox.campaign.spec import Run, Sweep, canonical_json
from toolbox.campaign.store import DONE, FAILED, TODO, RunStore

log = logging.getLogger(__name__)

CACHE_SIZE = 4
#: BLAS and OpenMP threads per worker process: one, the worker is the unit of parallelism
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
_local = threading.local()


def controller_shape(config: dict, base_dir: str | None = None) -> str:
    """Cache key of the controller a config builds: its ``controller`` and ``plant`` sections
    and the folder their relative files (URDF, FCC model) resolve against."""
    sections = {"controller": config["controller"], "plant": config["plant"]}
    return canonical_json({**sections, "base_dir": base_dir})


def _assembled(config, shape: str):
    """The rig of ``config`` with the controller for ``shape`` from this thread's LRU
    cache (assembled on a miss), and whether it came from the cache."""
    from toolbox.experiment import assemble

    cache = getattr(_local, "controllers", None)
    if cache is None:
        cache = _local.controllers = OrderedDict()
    cached = cache.get(shape)
    rig = assemble(config, controller=cached)
    cache[shape] = rig.controller
    cache.move_to_end(shape)
    while len(cache) > CACHE_SIZE:
        cache.popitem(last=False)
    return rig, cached is not None


def _forget(shape: str) -> None:
    cache = getattr(_local, "controllers", None)
    if cache is not None:
        cache.pop(shape, None)


def execute(task: dict) -> dict:
    """Run one task on a worker and store it; never raises for a failing run.

    Parameters
    ----------
    task : dict
        ``run_id``, ``config`` (resolved config dict), ``base_dir`` (the folder its
        relative paths resolve against, or None), ``out`` (campaign folder),
        ``save`` (``metrics`` or ``full``), ``variant`` and ``scenario``.

    Returns
    -------
    dict
        ``run_id``, ``state`` (done or failed), ``metrics`` or ``error``,
        ``elapsed_s`` (build, run and storage), ``loop_s`` (the closed loop alone)
        and ``cached`` (controller reused).
    """

    from toolbox.config import ExperimentConfig
    from toolbox.experiment import run_closed_loop

    start = time.perf_counter()
    store = RunStore(task["out"])
    run_id, data = task["run_id"], task["config"]
    if store.state(run_id) == DONE:  # finished before (a rescheduled task): never recompute
        return {"run_id": run_id, "state": DONE, "metrics": store.metrics(run_id), "cached": True}
    base_dir = task.get("base_dir")
    store.begin(run_id, data, {k: task[k] for k in ("variant", "scenario")}, base_dir)
    shape = controller_shape(data, base_dir)
    try:
        config = ExperimentConfig.load(data, base_dir=base_dir)
        rig, cached = _assembled(config, shape)
        rig.scenario = task["scenario"]
        loop_start = time.perf_counter()
        result = run_closed_loop(rig, config.duration)
        loop_s = time.perf_counter() - loop_start
        metrics = result.metrics()
        store.finish(run_id, metrics, result if task["save"] == "full" else None)
    except Exception as err:
        _forget(shape)  # a controller that raised mid-run is not reused
        line = f"{type(err).__name__}: {err}".splitlines()[0]
        store.fail(run_id, line, traceback.format_exc())
        return {"run_id": run_id, "state": FAILED, "error": line}
    elapsed = time.perf_counter() - start
    return {
        "run_id": run_id,
        "state": DONE,
        "metrics": metrics,
        "elapsed_s": elapsed,
        "loop_s": loop_s,
        "cached": cached,
    }


def task_of(run: Run, out, save: str, base_dir: str | None = None) -> dict:
    """The plain-data task of a run (``base_dir``: :attr:`Sweep.base_dir`)."""
    return {
        "run_id": run.run_id,
        "config": run.config,
        "base_dir": base_dir,
        "out": str(out),
        "save": save,
        "variant": run.variant,
        "scenario": run.scenario,
    }


def pending(sweep: Sweep, store: RunStore, retry_failed: bool = False) -> list[Run]:
    """Runs still to do: not done, and not failed unless ``retry_failed``."""
    wanted = (TODO, FAILED) if retry_failed else (TODO,)
    return [run for run in sweep.runs if store.state(run.run_id) in wanted]


#: Loggers of Dask and distributed, quiet (WARNING) unless ``verbose``
DASK_LOGGERS = ("distributed", "dask", "bokeh", "tornado")


def quiet_dask(verbose: bool = False) -> None:
    """Dask and distributed log at WARNING (INFO with ``verbose``), here and in the
    worker processes started from here (through the ``DASK_LOGGING__*`` variables)."""
    level = "info" if verbose else "warning"
    os.environ["DASK_LOGGING__DISTRIBUTED"] = level
    for name in DASK_LOGGERS:
        logging.getLogger(name).setLevel(level.upper())
    # "worker process still alive after 4 s, killing" when closing on a busy machine
    logging.getLogger("distributed.nanny").setLevel("INFO" if verbose else "ERROR")


def check_scheduler(address: str, insecure: bool = False) -> None:
    """Refuse a plain ``tcp://`` scheduler that is not on this machine, unless ``insecure``.

    A Dask scheduler runs the pickled tasks of any client that reaches it; on a
    shared network use ``tls://`` (see docs/security.md).

    Raises
    ------
    ValueError
        For a ``tcp://`` (or scheme-less) address whose host is not loopback.
    """
    scheme, _, rest = address.rpartition("://")
    if (scheme or "tcp") != "tcp" or insecure:
        return
    host = rest.rsplit(":", 1)[0].strip("[]") if ":" in rest else rest
    if host == "localhost":
        return
    try:
        loopback = ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name: not known to be this machine
        loopback = False
    if not loopback:
        raise ValueError(
            f"--scheduler {address}: a plain tcp:// scheduler beyond this machine runs "
            "pickled tasks from any client that reaches it; use tls:// (see "
            "docs/security.md), or pass --insecure on a network you trust"
        )


def open_client(workers: int | None = None, scheduler: str | None = None):
    """A Dask client: on an existing scheduler, or on a new local cluster of processes.

    A ``tls://`` scheduler takes its certificates from Dask's configuration
    (``distributed.comm.tls``, see docs/security.md). The local workers ignore
    SIGINT (Ctrl-C), so that an interrupt reaches the client alone, which then
    closes them.

    Returns
    -------
    client, cluster
        ``cluster`` is None for an existing scheduler (it is not ours to close).
    """
    from dask.distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler), None
    os.environ.update(WORKER_ENV)  # inherited by the worker processes
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None  # inherited
    try:
        cluster = LocalCluster(
            n_workers=workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            env=dict(WORKER_ENV),
            dashboard_address=":0",
            silence_logs=logging.ERROR,
        )
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)
    return Client(cluster), cluster


def run_campaign(
    sweep: Sweep,
    out,
    workers: int | None = None,
    scheduler: str | None = None,
    retry_failed: bool = False,
    progress: bool = True,
    on_result: Callable[[dict], None] | None = None,
    client=None,
) -> dict:
    """Run every pending run of ``sweep`` into ``out`` and return the counts.

    Parameters
    ----------
    sweep : Sweep
        The loaded sweep.
    out : path
        Campaign folder; runs go to ``out/runs/<run id>/``.
    workers, scheduler :
        Local worker processes (default: one per core), or the address of an
        existing Dask scheduler instead.
    retry_failed : bool
        Rerun failed runs too (done runs are never rerun).
    progress : bool
        Show a progress bar with the ETA.
    on_result : callable, optional
        Called on the client with each task's outcome (see :func:`execute`), as runs end.
    client : dask.distributed.Client, optional
        Use this client (and leave it open) instead of opening one.

    Returns
    -------
    dict
        ``submitted``, ``done``, ``failed`` (of the submitted runs), ``wall_s``
        ``run_s`` (sum of the runs' times on the workers, storage included) and
        ``loop_s`` (sum of their closed-loop simulation times).
    """
    from dask.distributed import as_completed

    store = RunStore(out)
    store.clean()
    runs = sorted(pending(sweep, store, retry_failed), key=lambda r: controller_shape(r.config))
    counts = {"submitted": len(runs), "done": 0, "failed": 0, "wall_s": 0.0}
    counts.update(run_s=0.0, loop_s=0.0)
    if not runs:
        return counts
    own = client is None
    cluster = None
    if own:
        client, cluster = open_client(workers, scheduler)
    start = time.perf_counter()
    bar = None
    try:
        if progress and importlib.util.find_spec("bokeh") is not None:
            link = getattr(client, "dashboard_link", None)
            print(f"dask dashboard: {link}  ({len(client.scheduler_info()['workers'])} workers)")
        futures = [
            client.submit(
                execute, task_of(run, out, sweep.save, sweep.base_dir), key=f"run-{run.run_id}"
            )
            for run in runs
        ]
        bar = _bar(len(runs), progress)
        for future in as_completed(futures):
            try:
                outcome = future.result()
            except Exception as err:  # the worker died (KilledWorker) or the task was lost
                line = f"{type(err).__name__}: {err}".splitlines()[0]
                run_id = future.key.removeprefix("run-")
                if store.state(run_id) != DONE:
                    store.fail(run_id, line, traceback.format_exc())
                outcome = {"run_id": run_id, "state": store.state(run_id), "error": line}
            future.release()
            counts[outcome["state"]] = counts.get(outcome["state"], 0) + 1
            counts["run_s"] += outcome.get("elapsed_s", 0.0)
            counts["loop_s"] += outcome.get("loop_s", 0.0)
            if on_result is not None:
                on_result(outcome)
            if bar is not None:
                bar.set_postfix(done=counts["done"], failed=counts["failed"], refresh=False)
                bar.update()
    finally:
        if bar is not None:  # also on an interrupt: the next line starts on its own
            bar.close()
        counts["wall_s"] = time.perf_counter() - start
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
    return counts


def _bar(total: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="run", desc="sweep", smoothing=0.1)
