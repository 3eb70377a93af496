"""Running a set of configs (a failing run loses no other) and writing one run's files."""

import json
import os
import stat

import pytest

from toolbox.config import ExperimentConfig
from toolbox.runs import Runs, default_jobs, one_line, prepare_folder, run_all, write_run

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


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_failing_run_is_reported_and_the_others_are_handed_over(tmp_path, jobs):
    configs = {"first": config("first"), "broken": failing("broken"), "last": config("last")}
    written = []

    def write(name, result):
        write_run(tmp_path / name, configs[name], result, figure=False)
        written.append(name)

    runs = run_all(configs, jobs=jobs, on_result=write, quiet=True)
    assert isinstance(runs, Runs)
    assert list(runs.results) == ["first", "last"] and sorted(written) == ["first", "last"]
    (error,) = runs.failures.values()
    assert list(runs.failures) == ["broken"]
    assert error.startswith("ConfigError: controller.fcc.model") and "\n" not in error
    for name in ("first", "last"):
        metrics = json.loads((tmp_path / name / "metrics.json").read_text())
        assert len(metrics["chi"]["th1"]) == 4
    assert not (tmp_path / "broken").exists()


def test_one_line_keeps_the_type_and_first_line():
    assert one_line(ValueError("bad\nmore detail")) == "ValueError: bad"
    assert one_line(KeyError()) == "KeyError"


def test_default_jobs():
    assert default_jobs(3) == 3 and 1 <= default_jobs() <= 2


def test_write_run_writes_all_files_or_none(tmp_path):
    cfg = config("one")
    result = run_all({"one": cfg}, quiet=True).results["one"]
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
