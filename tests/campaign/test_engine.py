"""The campaign on a real two-worker LocalCluster, and the worker's controller cache."""

import collections
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from toolbox.campaign import RunStore, load_sweep, run_sweep
from toolbox.campaign.engine import _local, execute, open_client, task_of
from toolbox.config import ExperimentConfig
from toolbox.experiment import run_experiment

VARIANTS = {"nominal": {}, "adaptive": {"controller.wrappers": [{"type": "adaptive"}]}}
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def client():
    client, cluster = open_client(workers=2)
    yield client
    client.close()
    cluster.close()


def done_mtimes(store, sweep):
    return {
        r.run_id: (store.path(r.run_id) / "metrics.json").stat().st_mtime_ns
        for r in sweep.runs
        if (store.path(r.run_id) / "metrics.json").is_file()
    }


def test_cached_controller_gives_the_same_run_as_a_fresh_one(tiny_sweep, tmp_path):
    sweep = load_sweep(tiny_sweep({"grid": {"faults.0.gain": [0.3, 0.7]}, "variants": VARIANTS}))
    _local.controllers = None
    adaptive = [r for r in sweep.runs if r.variant == "adaptive"]
    outcomes = [execute(task_of(r, tmp_path, "metrics")) for r in adaptive]
    assert [o["cached"] for o in outcomes] == [False, True]
    for run, outcome in zip(adaptive, outcomes):
        fresh = run_experiment(ExperimentConfig.from_dict(run.config)).metrics()
        assert outcome["metrics"]["chi"] == fresh["chi"]
        assert outcome["metrics"]["events"] == fresh["events"]


def test_sweep_stores_runs_records_failures_and_skips_done_runs(tiny_sweep, tmp_path, client):
    broken = {"controller.predictor": "fcc", "controller.fcc.model": "no_such_model.json"}
    variants = {**VARIANTS, "broken": broken}
    path = tiny_sweep({"grid": {"faults.0.gain": [0.3, 0.7]}, "variants": variants, "save": "full"})
    out = tmp_path / "out"
    first = run_sweep(path, out, client=client, progress=False)
    assert first["counts"] == {**first["counts"], "submitted": 6, "done": 4, "failed": 2}
    sweep = load_sweep(path)
    store = RunStore(out)
    for run in sweep.runs:
        folder = store.path(run.run_id)
        info = json.loads((folder / "run.json").read_text())
        assert (info["variant"], info["scenario"]) == (run.variant, run.scenario)
        assert ExperimentConfig.from_yaml(folder / "config.yaml").to_dict() == run.config
        files = {p.name for p in folder.iterdir()}
        if run.variant == "broken":
            error = store.error(run.run_id)
            assert "no_such_model.json" in error["error"] and "\n" not in error["error"]
            assert "Traceback" in error["traceback"]
            assert "metrics.json" not in files
        else:
            assert {"metrics.json", "result.npz", "result.json"} <= files
            assert "error.json" not in files
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == {"total": 6, "done": 4, "failed": 2}
    assert summary["variants"]["adaptive"]["runs"] == 2
    assert summary["variants"]["broken"]["runs"] == 0
    assert (out / "summary.md").is_file() and (out / "chi_box.png").is_file()

    before = done_mtimes(store, sweep)
    again = run_sweep(path, out, client=client, progress=False)
    assert again["counts"]["submitted"] == 0
    retry = run_sweep(path, out, client=client, progress=False, retry_failed=True)
    assert retry["counts"]["submitted"] == 2 and retry["counts"]["failed"] == 2
    assert done_mtimes(store, sweep) == before  # done runs are never recomputed


def test_sigkill_mid_sweep_then_rerun_recomputes_no_finished_run(tiny_sweep, tmp_path, client):
    grid = {"faults.0.gain": [0.2, 0.4, 0.6]}
    path = tiny_sweep({"grid": grid, "variants": VARIANTS})
    out = tmp_path / "out"
    sweep = load_sweep(path)
    store = RunStore(out)
    code = (
        "import sys; from toolbox.campaign import run_sweep; "
        "run_sweep(sys.argv[1], sys.argv[2], workers=2, progress=False)"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-c", code, str(path), str(out)], env=env, start_new_session=True
    )
    try:
        deadline = time.monotonic() + 120
        while not done_mtimes(store, sweep) and time.monotonic() < deadline:
            assert proc.poll() is None, "the sweep ended before it could be killed"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the client and its worker processes
        proc.wait()
    before = done_mtimes(store, sweep)
    assert 1 <= len(before) < len(sweep.runs)
    address = client.scheduler.address  # the rerun goes through --scheduler ADDRESS
    outcome = run_sweep(path, out, scheduler=address, progress=False)
    assert outcome["counts"]["submitted"] == len(sweep.runs) - len(before)
    after = done_mtimes(store, sweep)
    assert set(after) == {r.run_id for r in sweep.runs}
    assert {k: after[k] for k in before} == before  # no finished run was written again
    assert sorted(p.name for p in store.runs_dir.iterdir()) == sorted(after)
    assert not list(store.runs_dir.glob("*/.*.tmp"))


def test_a_worker_killed_mid_sweep_loses_no_run(tiny_sweep, tmp_path, client):
    """SIGKILL of one worker process while runs are in flight: its nanny restarts it, the
    scheduler reruns its task, every run ends done once and no finished run is rewritten."""
    import threading

    grid = {"faults.0.gain": [0.2, 0.35, 0.5, 0.65, 0.8, 0.95]}
    path = tiny_sweep({"grid": grid, "set": {"duration": 0.6}})
    out = tmp_path / "out"
    sweep, store = load_sweep(path), RunStore(out)
    outcome = {}
    thread = threading.Thread(
        target=lambda: outcome.update(run_sweep(path, out, client=client, progress=False))
    )
    thread.start()
    deadline = time.monotonic() + 120
    while not done_mtimes(store, sweep) and time.monotonic() < deadline:
        time.sleep(0.02)
    before = done_mtimes(store, sweep)
    assert 1 <= len(before) < len(sweep.runs), "no run in flight to kill"
    victim = next(iter(client.run(os.getpid).values()))
    os.kill(victim, signal.SIGKILL)
    thread.join(timeout=240)
    assert not thread.is_alive()
    after = done_mtimes(store, sweep)
    assert set(after) == {r.run_id for r in sweep.runs}
    assert {k: after[k] for k in before} == before
    assert outcome["counts"]["failed"] == 0
    assert sorted(p.name for p in store.runs_dir.iterdir()) == sorted(after)


def test_relative_paths_resolve_against_the_base_configs_folder(tmp_path, monkeypatch):
    """A URDF named relative to the base config loads in the sweep's validation, in the
    worker and from a run's saved config.yaml, whatever the working directory."""
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "arm.urdf").write_text(
        (ROOT / "examples/robots/arm2dof.urdf").read_text()
    )
    (tmp_path / "configs").mkdir()
    base = {
        "name": "urdf_base",
        "duration": 0.09,
        "plant": {"type": "urdf", "urdf": "../robots/arm.urdf"},
        "controller": {"optimizer": "sqp", "sqp": {"compile": False}},
    }
    (tmp_path / "configs" / "base.yaml").write_text(yaml.safe_dump(base))
    (tmp_path / "configs" / "sweep.yaml").write_text(
        yaml.safe_dump({"base": "base.yaml", "grid": {"faults": [[]]}})
    )
    elsewhere = tmp_path / "a" / "b"  # where ../robots/arm.urdf is not
    elsewhere.mkdir(parents=True)
    monkeypatch.chdir(elsewhere)
    sweep = load_sweep(tmp_path / "configs" / "sweep.yaml")
    assert sweep.base_dir == str((tmp_path / "configs").resolve())
    (run,) = sweep.runs
    assert run.config["plant"]["params"]["urdf"] == "../robots/arm.urdf"  # the id keeps it relative
    _local.controllers = None
    outcome = execute(task_of(run, tmp_path / "out", "metrics", sweep.base_dir))
    assert outcome["state"] == "done", outcome
    saved = RunStore(tmp_path / "out").path(run.run_id) / "config.yaml"
    assert ExperimentConfig.from_yaml(saved).to_dict() == run.config
    without = execute(task_of(run, tmp_path / "out2", "metrics"))  # no base_dir: against cwd
    assert without["state"] == "failed" and "arm.urdf" in without["error"]


def test_dry_run_probes_each_variant_in_its_own_loop_and_writes_nothing(tiny_sweep, tmp_path):
    """The probe runs the loop a run would (estimator, initial state): a disturbance
    observer needs its EKF's estimate [x, d]."""
    from toolbox.campaign.driver import dry_run

    observer = {"controller.nmpc.offset": "disturbance_observer"}
    sweep = load_sweep(tiny_sweep({"grid": {"faults.0.gain": [0.3, 0.7]},
                                   "variants": {"nominal": {}, "observer": observer}}))  # fmt: skip
    out = tmp_path / "never"
    found = dry_run(sweep, out, workers=2, probe_s=0.06)
    assert found["runs"] == found["todo"] == 4 and found["done"] == found["failed"] == 0
    assert set(found["probe"]) == {"nominal", "observer"}
    assert found["estimate_s"] > 0
    assert not out.exists()


def test_the_dry_run_counts_the_start_the_other_load_and_the_summary(tiny_sweep, tmp_path):
    """The estimate is start + builds + the runs' compute over the cores the workers
    get + the final summary, each part reported."""
    from toolbox.campaign.driver import dry_run

    sweep = load_sweep(tiny_sweep({"grid": {"faults.0.gain": [0.3, 0.7]}}))
    found = dry_run(sweep, tmp_path / "never", workers=2, probe_s=0.06)
    (probe,) = found["probe"].values()  # one variant
    compute = 2 * (probe["s_per_sim_s"] * sweep.runs[0].config["duration"] + probe["per_run_s"])
    parts = found["startup_s"] + probe["build_s"] + compute / found["parallel"]
    assert found["estimate_s"] == pytest.approx(parts + found["summary_s"])
    assert found["summary_s"] > 0 and found["startup_s"] > 0 and found["other_load"] >= 0
    assert not (tmp_path / "never").exists()


def test_workers_share_the_cores_with_the_other_load():
    """Each worker gets at most a core; the cores are shared evenly among all that run."""
    from toolbox.campaign.driver import parallel_cores

    assert parallel_cores(2, 2, 0.0) == 2.0
    assert parallel_cores(4, 2, 0.0) == 2.0  # more workers than cores: still two cores
    assert parallel_cores(2, 2, 2.0) == 1.0  # two busy cores besides: half a core each
    assert parallel_cores(1, 4, 1.0) == 1.0  # room to spare: the one worker's core
    assert parallel_cores(2, 2, 1.0) == pytest.approx(4 / 3)


@pytest.mark.parametrize("own_nice, others", [(0, 1.5), (10, 2.0)])
def test_busy_cores_leave_out_this_process_and_niced_ones(monkeypatch, own_nice, others):
    """Busy time of all cores less this process's own CPU time, per second of wall time;
    at the default priority the niced processes' time is left out too (they yield)."""
    import psutil

    from toolbox.campaign import driver

    times = collections.namedtuple("times", "user nice system idle iowait guest guest_nice")
    samples = iter(  # guest time (a VM's) is inside user and nice: not counted twice
        [
            (times(8.0, 5.0, 2.0, 50.0, 1.0, 0.5, 0.5), 0.0, 1.0),
            (times(11.0, 6.0, 3.0, 50.0, 1.0, 1.5, 1.0), 2.0, 2.0),
        ]
    )
    state = {}

    def next_sample():
        state["s"] = next(samples)
        return state["s"][0]

    monkeypatch.setattr(psutil, "cpu_times", next_sample)
    monkeypatch.setattr(driver.time, "perf_counter", lambda: state["s"][1])
    monkeypatch.setattr(driver.time, "process_time", lambda: state["s"][2])
    monkeypatch.setattr(driver.os, "nice", lambda increment: own_nice)
    # 5 s of busy cores (1 of them niced) in 2 s of wall time, 1 s of it this process's:
    # 1.5 cores besides at the default priority (the niced second left out), 2.0 when niced
    assert driver.BusyCores().others() == pytest.approx(others)


def test_a_cached_controller_is_not_reused_for_another_base_folder(tmp_path):
    """The same config with a relative URDF in two folders names two arms: the worker's
    controller cache keys on the folder too."""
    config = {
        "name": "urdf_base",
        "duration": 0.03,
        "plant": {"type": "urdf", "urdf": "arm.urdf"},
        "controller": {"optimizer": "sqp", "sqp": {"compile": False}},
    }
    data = ExperimentConfig.from_dict(config).to_dict()
    _local.controllers = None
    outcomes = []
    for name in ("one", "two"):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "arm.urdf").write_text((ROOT / "examples/robots/arm2dof.urdf").read_text())
        task = {"run_id": name, "config": data, "base_dir": str(folder), "out": str(tmp_path),
                "save": "metrics", "variant": "v", "scenario": {}}  # fmt: skip
        outcomes.append(execute(task))
    assert [o["state"] for o in outcomes] == ["done", "done"]
    assert [o["cached"] for o in outcomes] == [False, False]


def test_a_rescheduled_task_of_a_done_run_neither_recomputes_nor_rewrites(
    tiny_sweep, tmp_path, monkeypatch
):
    """Dask may run a task twice (a worker lost after the run ended): the second time the
    stored metrics come back and ``metrics.json`` is left as it is.

    Bug this catches: the ``if store.state(run_id) == DONE`` early return of ``execute``
    removed (or tested against FAILED): the run is recomputed and its files rewritten.
    """
    import toolbox.experiment

    calls = []
    real = toolbox.experiment.run_closed_loop
    monkeypatch.setattr(
        toolbox.experiment, "run_closed_loop", lambda *a, **k: calls.append(1) or real(*a, **k)
    )
    (run,) = load_sweep(tiny_sweep({"variants": {"nominal": {}}})).runs
    task = task_of(run, tmp_path / "out", "metrics")
    first = execute(task)
    assert first["state"] == "done" and calls == [1]
    store = RunStore(tmp_path / "out")
    folder = store.path(run.run_id)
    files = {p.name: p.stat().st_mtime_ns for p in folder.iterdir()}
    again = execute(task)
    assert calls == [1]  # not recomputed
    assert again["state"] == "done" and again["metrics"] == store.metrics(run.run_id)
    assert {p.name: p.stat().st_mtime_ns for p in folder.iterdir()} == files


def test_execute_reports_its_times_stores_the_scenario_and_answers_a_rerun_from_the_store(
    tiny_sweep, tmp_path
):
    sweep = load_sweep(tiny_sweep({"grid": {"faults.0.gain": [0.3]}, "variants": VARIANTS}))
    run = next(r for r in sweep.runs if r.variant == "nominal")
    task = task_of(run, tmp_path / "out", "full", sweep.base_dir)
    first = execute(task)
    assert set(first) == {"run_id", "state", "metrics", "elapsed_s", "loop_s", "cached"}
    assert first["run_id"] == run.run_id and first["state"] == "done"
    assert 0 < first["loop_s"] <= first["elapsed_s"] < 600
    folder = RunStore(tmp_path / "out").path(run.run_id)
    facts = json.loads((folder / "result.json").read_text())["facts"]
    assert facts["scenario"] == run.scenario == {"faults.0.gain": 0.3}
    stored = yaml.safe_load((folder / "config.yaml").read_text())
    assert stored["relative_to"] == str(sweep.base_dir)  # loads from the run's folder
    again = execute(task)
    metrics = RunStore(tmp_path / "out").metrics(run.run_id)
    assert again == {"run_id": run.run_id, "state": "done", "metrics": metrics, "cached": True}


def test_the_worker_cache_reuses_a_controller_keeps_the_last_four_and_forgets_a_failed_one(
    tiny_sweep, tmp_path
):
    from toolbox.campaign.engine import CACHE_SIZE, _assembled, _forget

    sweep = load_sweep(tiny_sweep({"grid": {"faults.0.gain": [0.3, 0.7]}, "variants": VARIANTS}))
    first, second = (ExperimentConfig.from_dict(r.config) for r in sweep.runs[:2])
    _local.controllers = None
    _forget("nothing cached yet")  # no cache: nothing to forget, no error
    rig, cached = _assembled(first, "shape a")
    again, cached_again = _assembled(second, "shape a")
    assert (cached, cached_again) == (False, True)
    assert again.controller is rig.controller  # the same object, reset for the new run
    for name in "bcde":
        _assembled(first, f"shape {name}")
    assert CACHE_SIZE == 4
    assert list(_local.controllers) == ["shape b", "shape c", "shape d", "shape e"]
    _assembled(first, "shape c")  # a hit moves it to the end: "shape b" goes next
    _assembled(first, "shape f")
    assert list(_local.controllers) == ["shape d", "shape e", "shape c", "shape f"]
    _forget("shape e")
    assert list(_local.controllers) == ["shape d", "shape c", "shape f"]
    _local.controllers = None


def test_execute_stores_what_the_task_asks_and_forgets_a_controller_that_failed(
    tiny_sweep, tmp_path
):
    from toolbox.campaign import engine

    sweep = load_sweep(tiny_sweep({"variants": VARIANTS}))
    run = next(r for r in sweep.runs if r.variant == "nominal")
    lean = execute(task_of(run, tmp_path / "lean", "metrics"))
    folder = RunStore(tmp_path / "lean").path(run.run_id)
    assert RunStore(tmp_path / "lean").metrics(run.run_id)["chi"] == lean["metrics"]["chi"]
    assert not (folder / "result.npz").exists() and not (folder / "trajectories.png").exists()
    drawn = {**task_of(run, tmp_path / "drawn", "full"), "figure": True}
    execute(drawn)
    folder = RunStore(tmp_path / "drawn").path(run.run_id)
    assert (folder / "result.npz").is_file() and (folder / "trajectories.png").is_file()

    _local.controllers = None
    broken = {**task_of(run, tmp_path / "broken", "metrics"), "run_id": "broken"}
    broken["config"] = {**run.config, "duration": -1.0}  # fails once the rig is built
    forgotten = []
    real = engine._forget
    engine._forget = lambda shape: forgotten.append(shape) or real(shape)
    try:
        outcome = execute(broken)
    finally:
        engine._forget = real
    assert outcome["state"] == "failed" and outcome["run_id"] == "broken"
    assert forgotten == [engine.controller_shape(broken["config"], None)]
    assert forgotten[0] not in (_local.controllers or {})
    stored = RunStore(tmp_path / "broken").error("broken")
    assert stored["error"] == outcome["error"] and "duration" in stored["error"]
    assert stored["traceback"].startswith("Traceback") and "\n" in stored["traceback"]
    _local.controllers = None


def test_a_worker_thread_starts_without_a_cache_and_builds_one(tiny_sweep):
    import threading

    from toolbox.campaign.engine import _assembled, _forget

    sweep = load_sweep(tiny_sweep({"variants": VARIANTS}))
    config = ExperimentConfig.from_dict(sweep.runs[0].config)
    seen = []

    def fresh_thread():  # a new thread has no _local.controllers attribute at all
        _forget("shape a")
        seen.append(_assembled(config, "shape a")[1])
        seen.append(_assembled(config, "shape a")[1])
        seen.append(list(_local.controllers))

    worker = threading.Thread(target=fresh_thread)
    worker.start()
    worker.join()
    assert seen == [False, True, ["shape a"]]


def test_pending_leaves_out_done_runs_and_failed_ones_unless_retried(tiny_sweep, tmp_path):
    from toolbox.campaign.engine import pending

    sweep = load_sweep(tiny_sweep({"grid": {"faults.0.gain": [0.3, 0.7]}, "variants": VARIANTS}))
    store = RunStore(tmp_path)
    done, failed, *todo = sweep.runs
    store.begin(done.run_id, done.config, {"variant": done.variant, "scenario": None})
    store.finish(done.run_id, {"chi": 1.0})
    store.begin(failed.run_id, failed.config, {"variant": failed.variant, "scenario": None})
    store.fail(failed.run_id, "ValueError: boom")
    assert pending(sweep, store) == todo
    assert pending(sweep, store, retry_failed=True) == [failed, *todo]


def test_quiet_dask_sets_the_log_levels_here_and_for_the_workers(monkeypatch):
    import logging

    from toolbox.campaign.engine import DASK_LOGGERS, quiet_dask

    monkeypatch.delenv("DASK_LOGGING__DISTRIBUTED", raising=False)
    names = [*DASK_LOGGERS, "distributed.nanny"]
    before = {name: logging.getLogger(name).level for name in names}
    try:
        quiet_dask()
        assert os.environ["DASK_LOGGING__DISTRIBUTED"] == "warning"
        assert {logging.getLogger(n).level for n in DASK_LOGGERS} == {logging.WARNING}
        assert logging.getLogger("distributed.nanny").level == logging.ERROR
        quiet_dask(verbose=True)
        assert os.environ["DASK_LOGGING__DISTRIBUTED"] == "info"
        assert {logging.getLogger(n).level for n in names} == {logging.INFO}
    finally:
        for name, level in before.items():
            logging.getLogger(name).setLevel(level)


@pytest.fixture
def threads_client():
    """A Dask client whose one worker is a thread of this process: the Dask paths run
    here, where mutation testing sees them (a worker process imports the package anew)."""
    from dask.distributed import Client

    client = Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=":0")
    yield client
    client.close()


def test_a_campaign_on_dask_submits_pending_runs_counts_them_and_reports_each(
    tiny_sweep, tmp_path, threads_client, capsys
):
    from toolbox.campaign.engine import run_campaign

    broken = {"controller.predictor": "fcc", "controller.fcc.model": "no_such_model.json"}
    path = tiny_sweep(
        {"grid": {"faults.0.gain": [0.3, 0.7]}, "variants": {**VARIANTS, "broken": broken}}
    )
    sweep, out = load_sweep(path), tmp_path / "out"
    seen = []
    counts = run_campaign(sweep, out, on_result=seen.append, client=threads_client)
    assert {k: counts[k] for k in ("submitted", "done", "failed")} == {
        "submitted": 6,
        "done": 4,
        "failed": 2,
    }
    assert sorted(o["run_id"] for o in seen) == sorted(r.run_id for r in sweep.runs)
    assert all(o["state"] == ("failed" if "error" in o else "done") for o in seen)
    done = [o for o in seen if o["state"] == "done"]
    assert counts["run_s"] == pytest.approx(sum(o["elapsed_s"] for o in done))
    assert counts["loop_s"] == pytest.approx(sum(o["loop_s"] for o in done))
    assert 0 < counts["loop_s"] <= counts["run_s"] and counts["wall_s"] > 0
    bar = capsys.readouterr().err
    assert "sweep: 100%" in bar and "6/6" in bar and "done=4, failed=2" in bar
    assert threads_client.status == "running"  # a client it was given stays open

    again = run_campaign(sweep, out, client=threads_client, progress=False)
    assert again == {"submitted": 0, "done": 0, "failed": 0, "wall_s": 0.0, "run_s": 0.0,
                     "loop_s": 0.0}  # fmt: skip
    retried = run_campaign(sweep, out, retry_failed=True, client=threads_client, progress=False)
    assert (retried["submitted"], retried["failed"], retried["done"]) == (2, 2, 0)
    assert capsys.readouterr().err == ""  # no bar without progress


def test_a_campaign_submits_its_runs_grouped_by_controller_shape(tiny_sweep, tmp_path, monkeypatch):
    from toolbox.campaign import engine

    path = tiny_sweep({"grid": {"faults.0.gain": [0.3, 0.5, 0.7]}, "variants": VARIANTS})
    sweep = load_sweep(path)
    calls = []
    monkeypatch.setattr(engine, "run_tasks", lambda *a, **k: calls.append((a, k)) or {})
    engine.run_campaign(sweep, tmp_path)
    ((args, kwargs),) = calls
    submitted = args[0]
    assert args[1:] == (None, None, True, None, None) and kwargs == {"desc": "sweep"}
    shapes = [engine.controller_shape(t["config"]) for t in submitted]
    assert len(submitted) == 6 and shapes == sorted(shapes)
    assert len(set(shapes)) == 2  # nominal and adaptive: each shape's runs in one block
    assert all(t["out"] == str(tmp_path) and t["save"] == sweep.save for t in submitted)
    assert all(t["base_dir"] == sweep.base_dir for t in submitted)

    store = RunStore(tmp_path)  # a failed run is resubmitted only with retry_failed
    failed = sweep.runs[0]
    store.begin(failed.run_id, failed.config, {"variant": failed.variant, "scenario": None})
    store.fail(failed.run_id, "ValueError: boom")
    calls.clear()
    engine.run_campaign(sweep, tmp_path)  # by default, not resubmitted
    assert failed.run_id not in {t["run_id"] for t in calls[0][0][0]}
    hook = object()
    calls.clear()
    engine.run_campaign(sweep, tmp_path, 3, "tcp://127.0.0.1:1", False, False, print, hook)
    ((args, kwargs),) = calls
    assert failed.run_id not in {t["run_id"] for t in args[0]} and len(args[0]) == 5
    assert args[1:] == (3, "tcp://127.0.0.1:1", False, print, hook)
    calls.clear()
    engine.run_campaign(sweep, tmp_path, retry_failed=True)
    assert failed.run_id in {t["run_id"] for t in calls[0][0][0]}


def test_open_client_joins_a_given_scheduler_and_leaves_it_open(threads_client):
    client, cluster = open_client(scheduler=threads_client.scheduler.address)
    try:
        assert cluster is None
        assert client.scheduler_info()["id"] == threads_client.scheduler_info()["id"]
    finally:
        client.close()


def test_open_client_starts_single_threaded_worker_processes_that_ignore_ctrl_c(monkeypatch):
    import signal as signals

    import dask.distributed

    from toolbox.campaign.engine import WORKER_ENV

    made = {}

    class Cluster:  # records what the local cluster is started with
        def __init__(self, **kwargs):
            made.update(kwargs, sigint=signals.getsignal(signals.SIGINT))

    monkeypatch.setattr(dask.distributed, "LocalCluster", Cluster)
    monkeypatch.setattr(dask.distributed, "Client", lambda cluster: ("client of", cluster))
    before = signals.getsignal(signals.SIGINT)
    client, cluster = open_client(workers=3)
    assert client == ("client of", cluster) and isinstance(cluster, Cluster)
    assert made["n_workers"] == 3 and made["threads_per_worker"] == 1
    assert made["processes"] is True and made["env"] == WORKER_ENV
    assert made["dashboard_address"] == ":0" and made["silence_logs"] == 40  # logging.ERROR
    assert made["sigint"] == signals.SIG_IGN  # inherited by the workers while they start
    assert signals.getsignal(signals.SIGINT) == before  # and restored here
    assert all(os.environ[k] == v for k, v in WORKER_ENV.items())
    open_client()
    assert made["n_workers"] == (os.cpu_count() or 1)
    monkeypatch.setattr(os, "cpu_count", lambda: None)  # unknown: one worker
    open_client()
    assert made["n_workers"] == 1
    assert open_client(scheduler="tcp://127.0.0.1:1") == (("client of", "tcp://127.0.0.1:1"), None)

    import threading

    made.clear()
    errors = []

    def off_main():  # signal handlers can be set from the main thread only
        try:
            open_client(workers=2)
        except Exception as err:
            errors.append(err)

    worker = threading.Thread(target=off_main)
    worker.start()
    worker.join()
    assert errors == [] and made["n_workers"] == 2
    assert made["sigint"] == before  # left as it was
