import json

import numpy as np
import pytest

from toolbox.cli import main
from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.experiment import assemble, build_plant, build_stack, run_experiment
from toolbox.result import Result

SHORT = {
    "name": "short",
    "duration": 1.2,
    "reference": {"times": [0.0, 0.9], "angles_deg": [[20.0, -10.0], [0.0, 10.0]]},
    "controller": {"nmpc": {"horizon": 8, "control_horizon": 3}},
}


@pytest.fixture(scope="module")
def short_result():
    return run_experiment(ExperimentConfig.from_dict(SHORT))


def test_runner_shapes_and_stats(short_result):
    r = short_result
    n = 80
    assert r.time.shape == (n + 1,) and r.states.shape == (n + 1, 4)
    assert r.inputs.shape == (n, 2) and r.references.shape == (n + 1, 2)
    assert r.actuator_gains.shape == (n, 2)
    for key in ("step_time", "solve_time", "cost", "success", "status", "n_evals", "offset"):
        assert len(r.stats[key]) == n
    assert r.facts.controller == "NMPC(AnalyticPredictor, bobyqa)"
    assert r.facts.versions["casadi"]


def test_short_closed_loop_tracks_the_first_step(short_result):
    k = int(0.9 / 0.015) - 8  # just before the NMPC anticipates the second step
    error_deg = np.rad2deg(np.abs(short_result.outputs[k] - short_result.references[k]))
    assert np.all(error_deg < 0.4), error_deg  # 2 % of the 20 deg step


def test_save_load_round_trip(short_result, tmp_path):
    path = short_result.save(tmp_path / "result.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json", "result.npz"]
    loaded = Result.load(path)
    np.testing.assert_array_equal(loaded.states, short_result.states)
    np.testing.assert_array_equal(loaded.stats["status"], short_result.stats["status"])
    assert loaded.facts.config == short_result.facts.config
    for angle, values in short_result.metrics()["chi"].items():
        np.testing.assert_allclose(loaded.metrics()["chi"][angle], values)


def test_failed_save_leaves_no_partial_file(short_result, tmp_path):
    broken = Result(**{**short_result.__dict__, "stats": {"bad": np.array([object()])}})
    with pytest.raises(TypeError):
        broken.save(tmp_path / "result.npz")
    assert list(tmp_path.iterdir()) == []


def test_faults_are_recorded():
    config = ExperimentConfig.from_dict(
        {**SHORT, "duration": 0.3, "faults": [{"actuator": 0, "gain": 0.5, "start_time": 0.15}]}
    )
    gains = run_experiment(config).actuator_gains
    assert gains[0, 0] == 1.0 and gains[-1, 0] == 0.5 and np.all(gains[:, 1] == 1.0)


def test_cli_run_writes_outputs(tmp_path, capsys):
    import yaml

    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(SHORT))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--duration", "0.3", "-q"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["config.yaml", "metrics.json", "result.json", "result.npz", "trajectories.png"]
    metrics = json.loads((out / "metrics.json").read_text())
    assert len(metrics["chi"]["th1"]) == 2 and set(metrics["step_time_ms"]) == {
        "median",
        "p90",
        "p99",
        "max",
    }
    assert "solver_failures" in metrics
    assert ExperimentConfig.from_yaml(out / "config.yaml").duration == 0.3
    assert "short" in capsys.readouterr().out


def test_cli_bad_config_exits_nonzero_with_one_line(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text("controller:\n  optimizer: lbfgs\n")
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "controller.optimizer" in err
    assert main(["run", str(tmp_path / "missing.yaml")]) == 2


def test_api_demo_example_runs(tmp_path):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parent.parent / "examples" / "api_demo.py"
    spec = importlib.util.spec_from_file_location("api_demo", path)
    demo = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(demo)
    demo.main(out=tmp_path, duration=0.15)
    assert (tmp_path / "result.npz").is_file() and (tmp_path / "trajectories.png").is_file()


@pytest.mark.parametrize(
    "changes, message",
    [
        (
            {"plant": {"initial_state": [0.0, 0.0, 0.0]}},
            r"plant.initial_state: expected 4 values \(th1, th2, dth1, dth2\), got 3",
        ),
        (
            {"faults": [{"actuator": 5, "gain": 0.5, "start_time": 1.0}]},
            r"faults\[0\].actuator: the plant has 2 inputs \(tau1, tau2\), got 5",
        ),
        (
            {"reference": {"times": [0.0], "angles_deg": [[10.0]]}},
            r"reference.angles_deg: the plant has 2 outputs \(th1, th2\), got 1",
        ),
    ],
)
def test_sizes_are_checked_against_the_plant_at_build_time(changes, message):
    config = ExperimentConfig.from_dict({**SHORT, **changes})  # loads: sizes are the plant's
    with pytest.raises(ConfigError, match=message):
        assemble(config)


def test_initial_state_defaults_to_zeros_of_the_plant():
    config = ExperimentConfig.from_dict({**SHORT, "duration": 0.03})
    assert config.plant.initial_state is None
    np.testing.assert_array_equal(run_experiment(config).states[0], np.zeros(4))


def test_fcc_model_path_is_relative_to_the_config_file(tmp_path, monkeypatch):
    from toolbox.predictors.fcc import FCCPredictor

    folder = tmp_path / "configs"
    (folder / "models").mkdir(parents=True)
    FCCPredictor.pretrained().save(folder / "models" / "net.json")
    path = folder / "c.yaml"
    path.write_text(
        "controller:\n  predictor: fcc\n  fcc: {model: models/net.json}\n"
        "  nmpc: {horizon: 3, control_horizon: 1}\n"
    )
    monkeypatch.chdir(tmp_path)  # not the config's folder
    config = ExperimentConfig.from_yaml(path)
    controller = build_stack(config, build_plant(config.plant, config.faults, config.base_dir))
    assert isinstance(controller.predictor, FCCPredictor)
    path.write_text("controller:\n  predictor: fcc\n  fcc: {model: models/missing.json}\n")
    config = ExperimentConfig.from_yaml(path)
    missing = folder / "models" / "missing.json"
    with pytest.raises(ConfigError, match=f"controller.fcc.model: .*not found: {missing}"):
        build_stack(config, build_plant(config.plant, config.faults, config.base_dir))
