"""One plant block for experiments and training, and the one build_plant."""

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.plant_config import PlantBlock, PlantConfig, build_plant
from toolbox.training.config import TrainConfig
from toolbox.training.plant import check_arm

ROBOTS = Path(__file__).resolve().parent.parent / "examples" / "robots"


def test_the_same_plant_block_loads_and_builds_on_both_paths(tmp_path):
    # a relative URDF, flat beside type: resolved against each config file's folder
    shutil.copy(ROBOTS / "arm2dof.urdf", tmp_path)
    block = {"type": "urdf", "urdf": "arm2dof.urdf", "dt": 0.01}
    fault = {"actuator": 0, "gain": 0.5, "start_time": 0.0}
    (tmp_path / "run.yaml").write_text(yaml.safe_dump({"plant": block, "faults": [fault]}))
    (tmp_path / "train.yaml").write_text(yaml.safe_dump({"plant": block}))
    experiment = ExperimentConfig.from_yaml(tmp_path / "run.yaml")
    training = TrainConfig.load(tmp_path / "train.yaml")
    assert type(experiment.plant) is PlantConfig and type(training.plant) is PlantBlock
    assert isinstance(experiment.plant, PlantBlock)
    shared = ("type", "dt", "params")
    assert [getattr(experiment.plant, k) for k in shared] == [
        getattr(training.plant, k) for k in shared
    ]
    run = build_plant(experiment.plant, experiment.faults, experiment.base_dir)
    data = build_plant(training.plant, base_dir=training.base_dir, n_substeps=5)
    check_arm(data)
    assert run.dt == data.dt == 0.01 and run.state_labels == data.state_labels
    assert (run.n_substeps, data.n_substeps) == (20, 5)
    assert run.actuator_gains(0.0).tolist() == [0.5, 1.0]  # the experiment's fault
    assert data.actuator_gains(0.0).tolist() == [1.0, 1.0]  # training: no faults
    x, u = np.array([0.3, -0.2, 0.1, 0.0]), np.array([5.0, -2.0])
    np.testing.assert_allclose(run.rhs(x, u), data.rhs(x, u))  # the same model


def test_a_training_plant_block_refuses_the_run_keys_by_name():
    for key, value in (
        ("n_substeps", 5),
        ("initial_state", [0.0, 0.0, 0.0, 0.0]),
        ("measurement", {"outputs": "angles"}),
    ):
        with pytest.raises(ConfigError, match=rf"^plant\.{key}: a key of an experiment's plant"):
            TrainConfig.from_dict({"plant": {"type": "robot_arm", key: value}})
    with pytest.raises(ConfigError, match=r"its sub-steps are data\.n_substeps"):
        TrainConfig.from_dict({"plant": {"n_substeps": 5}})
    # the experiment takes them
    config = ExperimentConfig.from_dict({"plant": {"n_substeps": 5, "initial_state": [0.1] * 4}})
    assert config.plant.n_substeps == 5


def test_the_experiment_plant_dumps_its_keys_in_their_order():
    # config.yaml files keep their layout: type, dt, n_substeps, params, initial_state
    assert list(ExperimentConfig().to_dict()["plant"]) == [
        "type",
        "dt",
        "n_substeps",
        "params",
        "initial_state",
    ]
    assert list(TrainConfig().to_dict()["plant"]) == ["type", "dt", "params"]


def test_build_errors_name_the_plant_or_the_fault():
    missing = ExperimentConfig.from_dict({"plant": {"type": "urdf", "urdf": "none.urdf"}})
    with pytest.raises(ConfigError, match=r"^plant: URDF file not found: .*none.urdf"):
        build_plant(missing.plant, missing.faults)
    bad = ExperimentConfig.from_dict({"faults": [{"actuator": 2, "gain": 0.5}]})
    with pytest.raises(ConfigError, match=r"^faults\[0\]\.actuator: the plant has 2 inputs"):
        build_plant(bad.plant, bad.faults)


def test_check_arm_refuses_a_plant_whose_states_are_not_angles_and_rates():
    class ThreeStates:
        n_x, n_u = 3, 1

    with pytest.raises(ConfigError, match=r"^plant: training needs states \[q, dq\]"):
        check_arm(ThreeStates())
