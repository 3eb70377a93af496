"""The command line on bad input (exit 2, one line) and ``compare`` on any interval count."""

import json
import sys

import pytest
import yaml

from tests.conftest import interrupt_after_first_outcome
from toolbox.cli import main
from toolbox.config import ExperimentConfig

#: Three reference steps (0, 0.5, 1 s), fast components: three scoring intervals.
THREE_STEPS = {
    "duration": 1.2,
    "reference": {"times": [0.0, 0.5, 1.0], "angles_deg": [[10.0, -10.0], [-5.0, 5.0], [5.0, 0.0]]},
    "controller": {
        "predictor": "analytic",
        "optimizer": "sqp",
        "nmpc": {"horizon": 8, "control_horizon": 3},
    },
}


def write_config(folder, name, **changes):
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump({**THREE_STEPS, "name": name, **changes}))
    return str(path)


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("toolbox: "), err
    return err


def test_compare_on_a_three_interval_reference(tmp_path, capsys):
    robust = {**THREE_STEPS["controller"], "wrappers": [{"type": "robust"}]}
    paths = [
        write_config(tmp_path, "nominal"),
        write_config(tmp_path, "robust", controller=robust),
    ]
    out = tmp_path / "cmp"
    assert main(["compare", *paths, "--out", str(out), "--jobs", "1", "-q"]) == 0
    runs = json.loads((out / "compare.json").read_text())["runs"]
    assert set(runs) == {"nominal", "robust"}
    for e in runs.values():
        assert set(e["chi"]) == {"th1", "th2"} and all(len(v) == 3 for v in e["chi"].values())
    table = (out / "compare.md").read_text()
    assert "th1 (c)" in table and "th2 (c)" in table and "(d)" not in table
    assert (out / "compare.png").is_file()


def test_a_directory_as_config_is_named_so(tmp_path, capsys):
    assert main(["run", str(tmp_path)]) == 2
    assert one_error_line(capsys).strip().endswith(f"{tmp_path} is a directory, not a config file")


def test_predictor_and_optimizer_have_help(capsys):
    with pytest.raises(SystemExit):
        main(["paper", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "prediction model: fcc" in text and "NMPC optimizer, one of bobyqa" in text


def test_missing_config_file_exits_2(tmp_path, capsys):
    assert main(["run", str(tmp_path / "missing.yaml")]) == 2
    assert "missing.yaml" in one_error_line(capsys)
    assert main(["compare", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert "missing.yaml" in one_error_line(capsys)
    assert not (tmp_path / "o").exists()


def test_an_empty_config_exits_2_naming_the_file(tmp_path, capsys):
    path = tmp_path / "empty.yaml"
    path.write_text("# only a comment\n\n")
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 2
    assert "empty.yaml: the file is empty" in one_error_line(capsys)
    assert not (tmp_path / "o").exists()


def test_bad_key_exits_2_naming_it(tmp_path, capsys):
    path = write_config(tmp_path, "bad", controller={"nmpc": {"horizn": 8}})
    assert main(["run", path, "--out", str(tmp_path / "o")]) == 2
    assert "horizn" in one_error_line(capsys)
    assert not (tmp_path / "o").exists()


def test_bad_paper_preset_value_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:  # argparse rejects it before anything runs
        main(["paper", "--preset", "nope"])
    assert exc.value.code == 2


@pytest.mark.parametrize("command", ["run", "compare", "paper"])
@pytest.mark.parametrize("where", ["under_a_file", "proc"])
def test_unwritable_output_folder_exits_2_naming_it(tmp_path, capsys, command, where):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    out = blocker / "out" if where == "under_a_file" else "/proc/ftnmpc_out"
    config = write_config(tmp_path, "ok")
    args = {
        "run": ["run", config, "--out", str(out), "-q"],
        "compare": ["compare", config, "--out", str(out), "-q"],
        "paper": ["paper", "--predictor", "analytic", "--duration", "0.1", "--out", str(out)],
    }[command]
    assert main(args) == 2
    err = one_error_line(capsys)
    assert f"cannot write to output folder {out}" in err
    assert blocker.read_text() == "not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "ok.yaml"]


@pytest.mark.parametrize(
    "changes, key",
    [
        ({"faults": [{"actuator": 0, "gain": float("inf"), "start_time": 0.5}]}, "faults[0].gain"),
        (
            {"reference": {"times": [0.0], "angles_deg": [[float("nan"), 0.0]]}},
            "reference.angles_deg[0][0]",
        ),
        ({"duration": 1.0e12}, "duration"),
        ({"controller": {"nmpc": {"horizon": 100000, "control_horizon": 3}}}, "horizon"),
    ],
)
def test_non_finite_and_absurd_values_exit_2_before_anything_is_built(
    tmp_path, capsys, monkeypatch, changes, key
):
    import toolbox.experiment

    def never(*args, **kwargs):
        raise AssertionError("assembled a config that should have been refused")

    monkeypatch.setattr(toolbox.experiment, "assemble", never)
    path = write_config(tmp_path, "absurd", **changes)
    assert main(["run", path, "--out", str(tmp_path / "o")]) == 2
    assert key in one_error_line(capsys)
    assert not (tmp_path / "o").exists()


def broken_config(folder, name):
    """Valid as a config; fails when run (the FCC model file does not exist)."""
    controller = {**THREE_STEPS["controller"], "predictor": "fcc", "fcc": {"model": "none.json"}}
    return write_config(folder, name, controller=controller, duration=0.2)


def test_compare_on_workers_reports_a_failing_run_by_name_quietly(tmp_path, capfd):
    paths = [write_config(tmp_path, "ok", duration=0.2), broken_config(tmp_path, "broken")]
    out = tmp_path / "cmp"
    assert main(["compare", *paths, "--out", str(out), "--jobs", "2", "-q"]) == 1
    captured = capfd.readouterr()  # the worker processes' output too
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("toolbox: run broken failed: ConfigError: ")
    assert "none.json" in lines[0]
    assert "distributed" not in captured.out + captured.err and "INFO" not in captured.err
    report = json.loads((out / "compare.json").read_text())
    assert list(report["runs"]) == ["ok"] and list(report["failures"]) == ["broken"]
    assert "- broken: ConfigError: controller.fcc.model" in (out / "compare.md").read_text()
    assert (out / "runs" / "ok" / "trajectories.png").is_file()


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_an_interrupted_compare_prints_one_line(tmp_path, monkeypatch, capfd, jobs):
    """Ctrl-C after the first run (in this process, or in the client loop on Dask)."""
    import toolbox.campaign.engine as engine

    if jobs == "1":
        execute, calls = engine.execute, []

        def first_then_interrupt(task):
            calls.append(task)
            if len(calls) > 1:
                raise KeyboardInterrupt
            return execute(task)

        monkeypatch.setattr(engine, "execute", first_then_interrupt)
    else:
        interrupt_after_first_outcome(monkeypatch)
    paths = [write_config(tmp_path, name, duration=0.2) for name in ("a", "b", "c")]
    out = tmp_path / "cmp"
    assert main(["compare", *paths, "--out", str(out), "--jobs", jobs, "-q"]) == 130
    err = capfd.readouterr().err
    assert [line for line in err.splitlines() if line.strip()] == ["toolbox: interrupted"]
    done = [p.parent.name for p in (out / "runs").glob("*/metrics.json")]
    assert 1 <= len(done) and (len(done) == 1 or jobs == "2")  # the workers may have gone on
    assert not (out / "compare.md").exists()


@pytest.mark.parametrize(
    ("quiet", "terminal", "shown"),
    [(False, True, True), (True, True, False), (False, False, False)],
)
def test_progress_bars_are_drawn_for_a_terminal_only_and_never_with_quiet(
    monkeypatch, quiet, terminal, shown
):
    from toolbox.cli import progress_shown

    monkeypatch.setattr(sys.stderr, "isatty", lambda: terminal)
    assert progress_shown(quiet) is shown


def test_a_run_into_a_log_draws_no_progress_bar(tmp_path, capfd):
    """``toolbox run`` without -q, its stderr not a terminal (as under pytest)."""
    data = ExperimentConfig.from_yaml("examples/configs/nominal_fault_sqp.yaml").to_dict()
    data["duration"] = 0.3
    data["controller"]["sqp"]["compile"] = False
    path = tmp_path / "short.yaml"
    path.write_text(ExperimentConfig.from_dict(data).to_yaml())
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 0
    err = capfd.readouterr().err
    assert "step/s" not in err and "%|" not in err
