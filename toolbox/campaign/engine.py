"""Run a set of runs on Dask: workers build, run and store; the client tracks and summarizes.

The runs of a sweep and the named runs of ``toolbox paper`` and ``toolbox
compare`` go through :func:`run_tasks`: on a local cluster of worker
processes, on an existing scheduler, or one after the other here in this
process (``toolbox paper --jobs 1``). Tasks carry plain data only (the
resolved config dict, the run id, the output folder), so nothing from CasADi
or NLopt is pickled. A worker keeps the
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
from toolbox.report import one_line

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
        ``run_id`` (also the run's folder name), ``config`` (resolved config dict),
        ``base_dir`` (the folder its relative paths resolve against, or None),
        ``out`` (campaign folder), ``save`` (``metrics`` or ``full``), ``variant``
        and ``scenario`` (None for a run that is not part of a sweep); optionally
        ``figure``: also draw ``trajectories.png`` (:meth:`Result.plot`) before
        ``metrics.json``.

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
        figure = f"{config.name}: {result.facts.controller}" if task.get("figure") else None
        store.finish(run_id, metrics, result if task["save"] == "full" else None, figure)
    except Exception as err:
        _forget(shape)  # a controller that raised mid-run is not reused
        line = one_line(err)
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
    retry_failed : bool
        Rerun failed runs too (done runs are never rerun).
    workers, scheduler, progress, on_result, client :
        As for :func:`run_tasks`.

    Returns
    -------
    dict
        The counts of :func:`run_tasks`.
    """
    store = RunStore(out)
    store.clean()
    runs = sorted(pending(sweep, store, retry_failed), key=lambda r: controller_shape(r.config))
    tasks = [task_of(run, out, sweep.save, sweep.base_dir) for run in runs]
    return run_tasks(tasks, workers, scheduler, progress, on_result, client, desc="sweep")


def run_tasks(
    tasks: list[dict],
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    on_result: Callable[[dict], None] | None = None,
    client=None,
    desc: str = "runs",
    in_process: bool = False,
) -> dict:
    """Run tasks (see :func:`execute`) and return the counts; a failing run stops no other.

    The tasks are submitted in their order (a sweep's are ordered by controller
    shape, so that a worker's cached controller serves the runs that follow).

    Parameters
    ----------
    tasks : list of dict
        The runs, as plain data (:func:`task_of`); each stores itself under
        ``task["out"]``.
    workers : int, optional
        Local worker processes (default: one per core).
    scheduler : str, optional
        Address of an existing Dask scheduler instead of a local cluster.
    progress : bool
        Show a progress bar with the ETA (labelled ``desc``).
    on_result : callable, optional
        Called here with each task's outcome (see :func:`execute`), as runs end.
    client : dask.distributed.Client, optional
        Use this client (and leave it open) instead of opening one.
    desc : str
        Label of the progress bar.
    in_process : bool
        Run the tasks one after the other in this process, without Dask
        (``workers``, ``scheduler`` and ``client`` are then not used); an
        interrupt stops them at once.

    Returns
    -------
    dict
        ``submitted``, ``done``, ``failed`` (of the submitted runs), ``wall_s``
        ``run_s`` (sum of the runs' times on the workers, storage included) and
        ``loop_s`` (sum of their closed-loop simulation times).
    """
    counts = {"submitted": len(tasks), "done": 0, "failed": 0, "wall_s": 0.0}
    counts.update(run_s=0.0, loop_s=0.0)
    if not tasks:
        return counts
    own = client is None and not in_process
    cluster = None
    if own:
        client, cluster = open_client(workers, scheduler)
    start = time.perf_counter()
    bar = None
    try:
        if in_process:
            outcomes = (execute(task) for task in tasks)
        else:
            if progress and importlib.util.find_spec("bokeh") is not None:
                link = getattr(client, "dashboard_link", None)
                n_workers = len(client.scheduler_info()["workers"])
                print(f"dask dashboard: {link}  ({n_workers} workers)")
            outcomes = _on_dask(client, tasks)
        bar = _bar(len(tasks), progress, desc)
        for outcome in outcomes:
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
        if in_process:
            _local.controllers = None  # as a closed worker: no controller outlives the runs
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
    return counts


def _on_dask(client, tasks: list[dict]):
    """The tasks' outcomes on Dask, as they end; a lost task is stored as failed."""
    from dask.distributed import as_completed

    futures = [client.submit(execute, task, key=f"run-{task['run_id']}") for task in tasks]
    outs = {task["run_id"]: task["out"] for task in tasks}
    for future in as_completed(futures):
        try:
            outcome = future.result()
        except Exception as err:  # the worker died (KilledWorker) or the task was lost
            line = one_line(err)
            run_id = future.key.removeprefix("run-")
            store = RunStore(outs[run_id])
            if store.state(run_id) != DONE:
                store.fail(run_id, line, traceback.format_exc())
            outcome = {"run_id": run_id, "state": store.state(run_id), "error": line}
        future.release()
        yield outcome


def _bar(total: int, enabled: bool, desc: str):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="run", desc=desc, smoothing=0.1)
