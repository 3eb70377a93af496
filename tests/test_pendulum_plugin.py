"""The plugin end to end: a plant from examples/plugins, named in YAML, through ``toolbox``.

``examples/configs/pendulum_{nominal,robust,adaptive}.yaml`` list the plugin file
under ``plugins:`` (relative to the config file); ``toolbox run`` and ``toolbox
compare`` must work on them as on the built-in arm: one output, three intervals.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from toolbox import registry
from toolbox.cli import main
from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.result import Result

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = {
    kind: ROOT / f"examples/configs/pendulum_{kind}.yaml"
    for kind in ("nominal", "robust", "adaptive")
}
RUN_FILES = {"result.npz", "result.json", "config.yaml", "metrics.json", "trajectories.png"}


@pytest.fixture(scope="module", autouse=True)
def registry_restored():
    """Undo this module's registrations afterwards: other tests list the registered names."""
    with registry.scoped():
        yield


@pytest.fixture(scope="module")
def pendulum():
    """The plugin's plant class, loaded as a config loads it."""
    ExperimentConfig.from_yaml(CONFIGS["nominal"])
    return registry.get("plants", "damped_pendulum")


# -- the plugin's plant ------------------------------------------------------------------
def test_plugin_registers_a_one_joint_plant_with_limits_and_labels(pendulum):
    plant = pendulum(torque_max=7.0).build(registry.BuildContext(dt=0.02, n_substeps=4))
    assert (plant.state_labels, plant.input_labels, plant.output_labels) == (
        ("th", "dth"),
        ("tau",),
        ("th",),
    )
    lo, hi = plant.input_limits
    assert lo.tolist() == [-7.0] and hi.tolist() == [7.0]


def test_plugin_dynamics_are_the_damped_pendulum(pendulum):
    params = pendulum(mass=2.0, length=0.4, damping=0.3, gravity=9.8)
    plant = params.build(registry.BuildContext(dt=0.02, n_substeps=4))
    x, tau = np.array([0.7, -1.5]), np.array([1.2])
    inertia = 2.0 * 0.4**2
    expected = (1.2 - 0.3 * -1.5 - 2.0 * 9.8 * 0.4 * np.sin(0.7)) / inertia
    assert plant.rhs(x, tau) == pytest.approx([-1.5, expected], rel=1e-12)
    # hanging at rest and unforced it stays; held at 90 deg it needs m g l to stay
    plant.reset()
    assert plant.step(np.zeros(1)) == pytest.approx([0.0, 0.0], abs=1e-15)
    assert plant.rhs(np.array([np.pi / 2, 0.0]), np.array([2.0 * 9.8 * 0.4]))[1] == pytest.approx(
        0.0, abs=1e-12
    )


def test_plugin_params_errors_name_the_key(tmp_path):
    data = yaml.safe_load(CONFIGS["nominal"].read_text())
    data["plugins"] = [str(ROOT / "examples/plugins/pendulum.py")]  # absolute: from anywhere
    data["plant"]["params"]["length"] = -1.0
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"plant\.params\.length: must be > 0, got -1\.0"):
        ExperimentConfig.from_yaml(path)


# -- the command line --------------------------------------------------------------------
@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """``toolbox run`` on each config: kind -> (exit code, run folder)."""
    out = tmp_path_factory.mktemp("pendulum_runs")
    return {
        kind: (main(["run", str(path), "--out", str(out / kind), "-q"]), out / kind)
        for kind, path in CONFIGS.items()
    }


@pytest.mark.parametrize("kind", list(CONFIGS))
def test_toolbox_run_writes_the_run_folder(runs, kind):
    code, folder = runs[kind]
    assert code == 0
    assert RUN_FILES <= {p.name for p in folder.iterdir()}
    # the saved config names the plugin by an absolute path: it loads from the run folder
    assert ExperimentConfig.from_yaml(folder / "config.yaml") == ExperimentConfig.from_yaml(
        CONFIGS[kind]
    )
    metrics = json.loads((folder / "metrics.json").read_text())
    assert set(metrics["chi"]) == {"th"} and len(metrics["chi"]["th"]) == 3
    result = Result.load(folder / "result.npz")
    assert result.states.shape == (301, 2) and result.inputs.shape == (300, 1)
    assert result.facts.step_samples == (0, 100, 200)
    assert np.all(np.abs(result.inputs) <= 10.0 + 1e-9)  # the plant's own limits bound the NMPC
    # before the fault (1 s) each controller has settled near the first step (30 deg)
    assert abs(np.rad2deg(result.outputs[49, 0]) - 30.0) < 3.0, kind


def test_the_wrappers_are_the_configured_ones(runs):
    controllers = {
        kind: json.loads((folder / "result.json").read_text())["facts"]["controller"]
        for kind, (_, folder) in runs.items()
    }
    assert controllers == {
        "nominal": "NMPC(AnalyticPredictor, sqp)",
        "robust": "Robust<NMPC(AnalyticPredictor, sqp)>",
        "adaptive": "Adaptive<NMPC(AnalyticPredictor, sqp)>",
    }


def test_adaptive_identifies_the_lost_gain_and_settles_every_step(runs):
    result = Result.load(runs["adaptive"][1] / "result.npz")
    gain_hat = result.stats["gain_hat"][:, 0]
    assert gain_hat[40] == 1.0 and gain_hat[-1] == pytest.approx(0.5, abs=0.1)  # fault at 1 s
    # identified by 4 s, it holds steps b and c within 2 deg (189: before it previews step c)
    assert abs(gain_hat[199] - 0.5) < 0.1
    for sample, target in ((189, -20.0), (299, 45.0)):
        assert abs(np.rad2deg(result.outputs[sample, 0]) - target) < 2.0, sample
    # so its chi in the last interval is below the nominal NMPC's, which loses the 45 deg step
    chi = {
        k: json.loads((f / "metrics.json").read_text())["chi"]["th"] for k, (_, f) in runs.items()
    }
    assert chi["adaptive"][2] < chi["nominal"][2]


def test_toolbox_compare_on_the_three_configs(tmp_path, capsys):
    out = tmp_path / "compare"
    paths = [str(p) for p in CONFIGS.values()]
    # 4.6 s: the third interval (from 4 s) is short, which is enough for the table
    command = ["compare", *paths, "--out", str(out), "--duration", "4.6", "--jobs", "1", "-q"]
    assert main(command) == 0
    runs = json.loads((out / "compare.json").read_text())
    assert runs["failures"] == {}
    assert set(runs["runs"]) == {f"pendulum_{kind}" for kind in CONFIGS}
    for entry in runs["runs"].values():
        assert set(entry["chi"]) == {"th"} and len(entry["chi"]["th"]) == 3
    table = (out / "compare.md").read_text()
    for interval in "abc":
        assert f"th ({interval})" in table
    assert "(d)" not in table and "th2" not in table
    assert (out / "compare.png").is_file()

    assert {p.name for p in (out / "runs").iterdir()} == {f"pendulum_{k}" for k in CONFIGS}
