"""Training on plants other than the paper's arm: the 3-DOF URDF arm (upright, unstable)."""

import argparse
from pathlib import Path

import numpy as np
import pytest
import yaml

from toolbox.config_loader import ConfigError
from toolbox.models import RobotArm2DOF
from toolbox.plant_config import PlantBlock, build_plant
from toolbox.training.cli import add_subcommands
from toolbox.training.config import DataConfig, TrainConfig
from toolbox.training.data import generate, generate_test
from toolbox.training.plant import ArmStatics

ROOT = Path(__file__).resolve().parents[2]
ROBOTS = ROOT / "examples" / "robots"
EXAMPLE = ROOT / "examples" / "configs" / "train_fcc_arm3dof.yaml"
FEEDBACK = {
    "excitation": "feedback",
    "n_train": 3,
    "n_val": 2,
    "n_test": 2,
    "duration": 2.0,
    "angle_limit_deg": [90.0, 60.0, 70.0],
    "link2_limit_deg": None,
    "noise_torque": [2.0, 4.0, 1.5],
    "dither_torque": [1.0, 2.0, 0.7],
    "torque_limit": [40.0, 80.0, 30.0],
    "torque_rate_limit": [20.0, 20.0, 20.0],
    "reject_beyond_deg": 120.0,
}


def urdf_spec(name="arm3dof.urdf"):
    return {"type": "urdf", "params": {"urdf": str(ROBOTS / name)}}


@pytest.fixture(scope="module")
def arm3():
    return build_plant(PlantBlock.__config_load__(urdf_spec(), "plant"))


@pytest.fixture(scope="module")
def data3(arm3):
    return generate(DataConfig(**FEEDBACK), arm3)


def test_feedback_data_of_the_unstable_arm_are_sized_and_bounded(arm3, data3):
    # with zero torque the upright arm falls over within a second (docs/urdf.md)
    x = np.array([0.0, 0.01, 0.0, 0.0, 0.0, 0.0])
    for _ in range(100):
        x = np.asarray(arm3.step_function(x, np.zeros(3), np.ones(3))).ravel()
    assert abs(np.rad2deg(x[1])) > 60
    n_steps = round(FEEDBACK["duration"] / arm3.dt)
    assert data3.train.states.shape == (3, n_steps + 1, 6)
    assert data3.train.inputs.shape == (3, n_steps, 3)
    assert data3.val.states.shape[0] == 2 and data3.test.states.shape[0] == 2
    for split in ("train", "val", "test"):
        traj = getattr(data3, split)
        assert np.all(np.isfinite(traj.states))
        assert np.abs(np.rad2deg(traj.states[..., :3])).max() <= 120.0
        u = traj.inputs
        assert np.all(np.abs(u) <= np.array(FEEDBACK["torque_limit"]) + 1e-9)
        assert np.abs(np.diff(u, axis=1)).max() <= 20.0 + 1e-9
    # the feedback moves the arm: each joint covers tens of degrees
    spread = np.ptp(np.rad2deg(data3.train.states[..., :3]), axis=(0, 1))
    assert np.all(spread > 20), spread
    again = generate_test(DataConfig(**FEEDBACK), arm3)
    np.testing.assert_array_equal(again.states, data3.test.states)


def test_statics_from_the_rhs_equal_the_closed_forms():
    plant = RobotArm2DOF()
    statics = ArmStatics(plant)
    q = np.random.default_rng(0).uniform(-2, 2, (6, 2))
    mass, hold = statics(q)
    for qi, m, h in zip(q, mass, hold):
        np.testing.assert_allclose(m, np.asarray(plant.mass_matrix(qi[1])), atol=1e-12)
        np.testing.assert_allclose(h, plant.holding_torque(*qi), atol=1e-10)


def test_open_loop_design_on_the_urdf_copy_of_the_paper_arm():
    # the generic path (ArmStatics) on arm2dof.urdf gives the paper arm's data to 1e-9
    config = DataConfig(n_train=2, n_val=1, n_test=1, duration=2.0)
    urdf = build_plant(PlantBlock.__config_load__(urdf_spec("arm2dof.urdf"), "plant"))
    a, b = generate(config), generate(config, urdf)
    np.testing.assert_allclose(b.train.inputs, a.train.inputs, atol=1e-9)
    np.testing.assert_allclose(b.train.states, a.train.states, atol=1e-9)


def test_per_joint_lists_of_the_wrong_length_name_the_key(arm3):
    bad = {**FEEDBACK, "torque_limit": [40.0, 80.0]}
    with pytest.raises(ConfigError, match=r"^data.torque_limit: needs 3 entries, one per joint "):
        generate(DataConfig(**bad), arm3)
    with pytest.raises(ConfigError, match=r"^data.dither_torque: needs 3 entries"):
        generate(DataConfig(**{**FEEDBACK, "dither_torque": [1.0]}), arm3)
    with pytest.raises(ConfigError, match=r"^data.angle_center_deg: needs 3 entries"):
        generate(DataConfig(**{**FEEDBACK, "angle_center_deg": [0, 0, 0, 0]}), arm3)
    # the 2-DOF defaults do not fit a 3-joint plant: every list is named
    with pytest.raises(ConfigError, match=r"^data.angle_limit_deg: needs 3 entries"):
        generate(DataConfig(), arm3)


def test_plant_block_of_the_training_config(tmp_path):
    config = TrainConfig.load(EXAMPLE)
    assert config.plant.type == "urdf" and config.base_dir == str(EXAMPLE.parent)
    assert TrainConfig.from_dict(config.to_dict()) == config
    assert TrainConfig().plant == PlantBlock()  # the paper's arm by default
    with pytest.raises(ConfigError, match=r"^plant.type: unknown plant 'nope'"):
        TrainConfig.from_dict({"plant": {"type": "nope"}})
    with pytest.raises(ConfigError, match=r"^plant.params.mass: unknown key"):
        TrainConfig.from_dict({"plant": {"type": "robot_arm", "params": {"mass": 1}}})
    # a relative URDF is taken from the config file's folder
    cfg = tmp_path / "train.yaml"
    cfg.write_text(yaml.safe_dump({"plant": {"type": "urdf", "params": {"urdf": "none.urdf"}}}))
    with pytest.raises(ConfigError, match=r"^plant: URDF file not found: .*none.urdf"):
        c = TrainConfig.load(cfg)
        build_plant(c.plant, base_dir=c.base_dir)


def test_tiny_training_run_on_the_3dof_arm(tmp_path, arm3, data3):
    pytest.importorskip("torch")
    from toolbox.training.train import train

    config = TrainConfig.from_dict(
        {
            "plant": urdf_spec(),
            "data": FEEDBACK,
            "network": {"n_hidden": 3},
            "training": {
                "max_epochs": 3,
                "lbfgs_iters": 8,
                "rollout_steps": 4,
                "rollout_epochs": 1,
            },
        }
    )
    result = train(config, dataset=data3, progress=False)
    net = result.predictor
    assert (net.n_inputs, net.n_outputs) == (9, 6)
    assert net.state_labels == arm3.state_labels and net.input_labels == arm3.input_labels
    one = result.history["one_step"]
    assert one["best_val_loss"] < one["val_loss"][0] if one["best_epoch"] else True
    assert one["train_loss"][-1] < one["train_loss"][0]
    assert net.metadata["config"]["plant"]["type"] == "urdf"
    x, u, xn = data3.test.one_step()
    err = net.step_many(x, u) - xn
    assert np.all(np.isfinite(err))


def test_cli_train_reports_a_wrong_length_list(tmp_path, capsys):
    pytest.importorskip("torch")
    cfg = tmp_path / "bad.yaml"
    data = {**FEEDBACK, "noise_torque": [1.0, 2.0]}
    cfg.write_text(yaml.safe_dump({"plant": urdf_spec(), "data": data}))
    parser = argparse.ArgumentParser()
    add_subcommands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["train", str(cfg), "--out", str(tmp_path / "o"), "--quiet"])
    assert args.func(args) == 2
    assert "data.noise_torque: needs 3 entries" in capsys.readouterr().err
