"""Running a set of named configs on the campaign engine (a failing run loses no other),
``--jobs``, and writing one run's files."""

import argparse
import json
import os
import stat

import numpy as np
import pytest

from toolbox.campaign import Runs, RunStore, run_configs
from toolbox.config import ExperimentConfig
from toolbox.experiment import run_experiment
from toolbox.runs import add_jobs_option, prepare_folder, write_run

FAST = {
    "duration": 0.15,
    "controller": {
        "predictor": "analytic",
        "optimizer": "sqp",
        "nmpc": {"horizon": 8, "control_horizon": 3},
    },
}


def config(name, **controller):
    return ExperimentConfig.from_dict(
        {**FAST, "name": name, "controller": {**FAST["controller"], **controller}}
    )


def failing(name):
    """Valid as a config; fails when run (the model file does not exist)."""
    return config(name, predictor="fcc", fcc={"model": "/nonexistent/fcc_model.json"})


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_run_is_reported_by_name_and_the_others_are_stored(tmp_path, workers):
    configs = {"first": config("first"), "broken": failing("broken"), "last": config("last")}
    runs = run_configs(configs, tmp_path, workers=workers, progress=False)
    assert isinstance(runs, Runs)
    assert list(runs.results) == list(runs.metrics) == ["first", "last"]
    (error,) = runs.failures.values()
    assert list(runs.failures) == ["broken"]
    assert error.startswith("ConfigError: controller.fcc.model") and "\n" not in error
    store = RunStore(tmp_path)
    for name in ("first", "last"):
        folder = store.path(name)
        names = sorted(p.name for p in folder.iterdir())
        assert names == [
            "config.yaml",
            "metrics.json",
            "result.json",
            "result.npz",
            "run.json",
            "trajectories.png",
        ]
        metrics = json.loads((folder / "metrics.json").read_text())
        assert len(metrics["chi"]["th1"]) == 4  # the intervals after 0.15 s are NaN
        np.testing.assert_equal(metrics["chi"], runs.metrics[name]["chi"])
        np.testing.assert_equal(runs.results[name].metrics()["chi"], metrics["chi"])  # read back
        assert ExperimentConfig.from_yaml(folder / "config.yaml") == configs[name]
    assert store.state("broken") == "failed"
    assert "Traceback" in store.error("broken")["traceback"]


def test_a_run_of_an_existing_name_runs_again(tmp_path):
    first = run_configs({"one": config("one")}, tmp_path, workers=1, progress=False)
    again = run_configs({"one": failing("one")}, tmp_path, workers=1, progress=False)
    assert list(first.results) == ["one"] and list(again.failures) == ["one"]
    folder = RunStore(tmp_path).path("one")
    assert sorted(p.name for p in folder.iterdir()) == ["config.yaml", "error.json", "run.json"]


@pytest.mark.parametrize("name", ["a/b", "..", ""])
def test_a_run_name_must_be_a_folder_name(tmp_path, name):
    with pytest.raises(ValueError, match="must be a plain folder name"):
        run_configs({name: config("x")}, tmp_path, workers=1, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_jobs_option_maps_to_workers(capsys):
    parser = argparse.ArgumentParser()
    add_jobs_option(parser)
    assert parser.parse_args([]).jobs is None
    assert parser.parse_args(["--jobs", "0"]).jobs is None
    assert parser.parse_args(["--jobs", "3"]).jobs == 3
    for bad in ("-1", "two"):
        with pytest.raises(SystemExit):
            parser.parse_args(["--jobs", bad])
        assert "expected an integer >= 0" in capsys.readouterr().err


def test_write_run_writes_all_files_or_none(tmp_path):
    cfg = config("one")
    result = run_experiment(cfg)
    out = tmp_path / "run"
    write_run(out, cfg, result)
    names = sorted(p.name for p in out.iterdir())
    assert names == ["config.yaml", "metrics.json", "result.json", "result.npz", "trajectories.png"]
    umask = os.umask(0o022)
    os.umask(umask)
    for path in out.iterdir():  # as a plain open() would create them, not mkstemp's 0600
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask, path.name

    def broken_plot(*args, **kwargs):
        raise RuntimeError("no figure")

    result.plot = broken_plot
    fresh = tmp_path / "fresh"
    with pytest.raises(RuntimeError, match="no figure"):
        write_run(fresh, cfg, result)
    assert list(fresh.iterdir()) == []  # no partial set, no staging folder left


def test_prepare_folder_names_an_unwritable_folder(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ValueError, match=f"cannot write to output folder {blocker / 'x'}"):
        prepare_folder(blocker / "x")
    assert prepare_folder(tmp_path / "a" / "b").is_dir()
