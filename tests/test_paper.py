import json

import numpy as np
import pytest
import yaml

from toolbox.cli import main
from toolbox.paper import check_claims
from toolbox.presets import PAPER_TABLE3, paper_configs


def test_paper_configs_are_the_four_controllers():
    configs = paper_configs("analytic", "ipopt")
    assert list(configs) == ["nominal_nofault", "nominal", "robust", "adaptive"]
    assert configs["nominal_nofault"].faults == ()
    for name in ("nominal", "robust", "adaptive"):
        (fault,) = configs[name].faults
        assert (fault.actuator, fault.gain, fault.start_time) == (0, 0.5, 8.0)
    assert [w.type for w in configs["robust"].controller.wrappers] == ["robust"]
    assert [w.type for w in configs["adaptive"].controller.wrappers] == ["adaptive"]
    assert all(c.controller.optimizer == "ipopt" for c in configs.values())
    assert configs["nominal"].controller.nmpc.horizon == 15


def entry(th1, th2, ms, before=1.0, gain=None):
    e = {
        "chi": {"th1": th1, "th2": th2},
        "step_time_ms": {"median": ms},
        "chi_before_fault": {"th1": before, "th2": 0.0},
    }
    if gain is not None:
        e.update(gain_final=gain, gain_median_after_12s=gain)
    return e


def test_claims_are_checked_on_the_numbers():
    table = {
        "nominal": entry(*PAPER_TABLE3["nominal"].values(), ms=1.0, before=1.0),
        "robust": entry(*PAPER_TABLE3["robust"].values(), ms=2.0, before=1.2),
        "adaptive": entry(*PAPER_TABLE3["adaptive"].values(), ms=1.1, before=1.0, gain=0.51),
    }
    holds = [c["holds"] for c in check_claims(table)]
    assert holds == [True, True, True, True, True, True]
    table["adaptive"]["gain_final"] = 0.6
    table["adaptive"]["chi"]["th1"] = [100.0] * 4
    holds = [c["holds"] for c in check_claims(table)]
    assert holds == [True, False, False, True, True, False]


@pytest.fixture
def engine_tasks(monkeypatch):
    """The tasks the campaign engine executes (in this process: ``--jobs 1``)."""
    import toolbox.campaign.engine as engine

    tasks, execute = [], engine.execute

    def recording(task):
        tasks.append(task)
        return execute(task)

    monkeypatch.setattr(engine, "execute", recording)
    return tasks


@pytest.mark.parametrize("optimizer", ["bobyqa"])
def test_paper_command_writes_tables_and_figures(tmp_path, optimizer, capsys, engine_tasks):
    out = tmp_path / "paper"
    code = main(
        [
            "paper",
            "--out",
            str(out),
            "--predictor",
            "analytic",
            "--optimizer",
            optimizer,
            "--duration",
            "0.3",
            "--jobs",
            "1",
            "--preset",
            "tuned",
        ]
    )
    assert code == 0
    for name in (
        "table.md",
        "table.json",
        "optimizers.md",
        "fig5_nominal.png",
        "fig6_robust.png",
        "fig7_adaptive.png",
        "fig8_gain.png",
    ):
        assert (out / name).is_file(), name
    table = json.loads((out / "table.json").read_text())
    assert set(table["controllers"]) == {"nominal_nofault", "nominal", "robust", "adaptive"}
    for e in table["controllers"].values():
        assert len(e["chi"]["th1"]) == 4 and "median" in e["step_time_ms"]
    assert "gain_final" in table["controllers"]["adaptive"]
    assert "alarm_time" in table["controllers"]["adaptive"]
    assert set(table["optimizers"]) == {"bobyqa", "ipopt"}
    assert "lqr" in table["baseline"]
    assert np.isfinite(table["controllers"]["nominal"]["chi"]["th1"][0])
    text = (out / "table.md").read_text()
    assert "[24.8]" in text
    for line in text.splitlines():  # a claim that does not hold points to its explanation
        if line.startswith("- DOES NOT HOLD"):
            assert line.endswith("(why: see docs/results.md)")
    assert capsys.readouterr().out.startswith("preset tuned: the default")
    assert table["preset"] == "tuned"
    config = yaml.safe_load((out / "runs" / f"{optimizer}_nominal" / "config.yaml").read_text())
    assert config["controller"]["nmpc"]["change_weights"] == [9000.0, 9000.0]
    runs = sorted((out / "runs").iterdir())
    assert runs and all((run / "trajectories.png").stat().st_size > 10_000 for run in runs)
    # every run went through the campaign engine, into the folder it is listed under
    assert sorted(t["run_id"] for t in engine_tasks) == [run.name for run in runs]
    assert len(runs) == 9 and all(t["out"] == str(out) for t in engine_tasks)
    assert all(json.loads((run / "run.json").read_text())["run_id"] == run.name for run in runs)


def test_compare_command_runs_configs_and_rejects_duplicates(tmp_path, capsys, engine_tasks):
    import yaml

    paths = []
    for name, optimizer in (("a_bobyqa", "bobyqa"), ("b_ipopt", "ipopt")):
        path = tmp_path / f"{name}.yaml"
        path.write_text(
            yaml.safe_dump({"name": name, "duration": 0.2, "controller": {"optimizer": optimizer}})
        )
        paths.append(str(path))
    out = tmp_path / "cmp"
    assert main(["compare", *paths, "--out", str(out), "--jobs", "1"]) == 0
    entries = json.loads((out / "compare.json").read_text())["runs"]
    assert set(entries) == {"a_bobyqa", "b_ipopt"}
    assert (out / "compare.png").is_file() and (out / "runs" / "a_bobyqa" / "result.npz").is_file()
    assert "a_bobyqa" in (out / "compare.md").read_text()
    assert sorted(t["run_id"] for t in engine_tasks) == ["a_bobyqa", "b_ipopt"]  # the engine's
    assert main(["compare", paths[0], paths[0], "--out", str(out)]) == 2
    assert "names must be unique" in capsys.readouterr().err


def test_claims_on_missing_runs_or_other_shapes_are_not_evaluated():
    table = {"nominal": entry([1.0, 2.0, 3.0], [1.0, 1.0, 1.0], ms=1.0)}  # robust, adaptive failed
    claims = check_claims(table)
    assert claims[0]["claim"] == "robust beats nominal in intervals b, c for both angles"
    assert all(c["holds"] is None and "not evaluated" in c["numbers"] for c in claims)
    one_output = {n: {**e, "chi": {"q": [1.0, 2.0, 3.0]}} for n, e in table.items()}
    assert "every output" in check_claims(one_output)[0]["claim"]
