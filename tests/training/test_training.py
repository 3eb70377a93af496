import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from toolbox.config_loader import ConfigError
from toolbox.training.cli import add_subcommands
from toolbox.training.config import DataConfig, TrainConfig
from toolbox.training.data import Dataset, coverage, generate, generate_test

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "configs" / "train_fcc.yaml"
SMALL_DATA = {"n_train": 3, "n_val": 2, "n_test": 2, "duration": 4.0}


def small_config(**training):
    opts = {"max_epochs": 6, "lbfgs_iters": 10, "rollout_steps": 5, "rollout_epochs": 2}
    opts.update(training)
    return TrainConfig.from_dict(
        {"data": SMALL_DATA, "training": opts, "validation": {"figure_duration": 2.0}}
    )


def cli(argv):
    parser = argparse.ArgumentParser()
    add_subcommands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


def test_data_generation_is_deterministic_for_a_seed():
    config = DataConfig(**SMALL_DATA)
    a, b = generate(config), generate(config)
    for split in ("train", "val", "test"):
        np.testing.assert_array_equal(getattr(a, split).states, getattr(b, split).states)
        np.testing.assert_array_equal(getattr(a, split).inputs, getattr(b, split).inputs)
    np.testing.assert_array_equal(generate_test(config).states, a.test.states)
    c = generate(DataConfig(**{**SMALL_DATA, "seed": 1}))
    assert not np.allclose(c.train.states, a.train.states)
    # splits are different trajectories
    assert not np.allclose(a.train.states[:2], a.val.states[:2])


def test_data_saves_without_pickle(tmp_path):
    data = generate(DataConfig(**SMALL_DATA))
    path = data.save(tmp_path / "data.npz")
    with np.load(path, allow_pickle=False) as f:
        meta = json.loads(str(f["settings"]))
    assert meta["config"]["seed"] == 0 and meta["dt"] == 0.015
    back = Dataset.load(path)
    assert back.config == data.config
    np.testing.assert_array_equal(back.test.inputs, data.test.inputs)
    (tmp_path / "bad.npz").write_bytes(b"junk")
    with pytest.raises(ValueError, match="bad.npz"):
        Dataset.load(tmp_path / "bad.npz")


def test_data_covers_the_working_range():
    data = generate(DataConfig(n_train=10, n_val=1, n_test=1))
    cov = coverage(data.train)  # [min, p1, p99, max] in deg, deg/s, N m
    for angle in ("th1", "th2"):
        assert cov[angle][1] < -40 and cov[angle][2] > 40
        assert -100 <= cov[angle][0] and cov[angle][3] <= 100
    assert cov["dth1"][1] < -100 and cov["dth1"][2] > 100
    assert max(abs(cov["tau1"][0]), cov["tau1"][3]) <= 80.0 + 1e-9
    x, u, xn = data.train.one_step()
    assert x.shape == xn.shape == (data.train.n_samples, 4) and u.shape[1] == 2


def test_fast_closed_loop_like_moves():
    plain = generate(DataConfig(**SMALL_DATA))
    config = DataConfig(**SMALL_DATA, fast_fraction=1.0, torque_rate_limit=(20.0, 20.0))
    fast = generate(config)
    u = fast.train.inputs
    assert np.abs(np.diff(u, axis=1)).max() <= 20.0 + 1e-9  # the NMPC's move bound
    assert np.abs(u[..., 0]).max() <= 120.0 + 1e-9 and np.abs(u[..., 1]).max() <= 60.0 + 1e-9
    assert np.abs(u[..., 1]).max() > 30.0  # beyond the slow moves' torque_limit
    rate = lambda d: np.abs(d.train.states[..., 2:]).max()  # noqa: E731
    assert rate(fast) > rate(plain)
    # zero fast_fraction and rate limit reproduce the original design exactly
    same = generate(DataConfig(**SMALL_DATA, fast_fraction=0.0, torque_rate_limit=(0.0, 0.0)))
    np.testing.assert_array_equal(same.train.inputs, plain.train.inputs)
    with pytest.raises(ConfigError, match=r"^data.fast_fraction: must be in \[0, 1\]"):
        TrainConfig.from_dict({"data": {"fast_fraction": 1.5}})


def test_closed_loop_trajectories_feed_the_accuracy_measures():
    from toolbox.predictors import FCCPredictor
    from toolbox.training.validate import closed_loop_trajectories, evaluate

    traj = closed_loop_trajectories(duration=1.0)
    assert traj.states.shape == (2, 68, 4) and traj.inputs.shape == (2, 67, 2)
    report = evaluate(FCCPredictor.pretrained(), traj)
    assert all(np.isfinite(v["long_free_run_max_deg"]) for v in report["angles"].values())


def test_example_config_loads_and_round_trips():
    config = TrainConfig.load(EXAMPLE)
    assert config.network.n_hidden == 12
    assert TrainConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ConfigError, match=r"^training.max_epochs: expected an integer"):
        TrainConfig.from_dict({"training": {"max_epochs": "many"}})
    with pytest.raises(ConfigError, match=r"^data.nope: unknown key"):
        TrainConfig.from_dict({"data": {"nope": 1}})
    with pytest.raises(ConfigError, match=r"^data.hold_time: expected \[low, high\]"):
        TrainConfig.from_dict({"data": {"hold_time": [2.0, 1.0]}})


def test_rollout_curriculum_config():
    config = small_config(rollout_steps=[5, 12], rollout_epochs=[2, 3], rollout_stride=4)
    assert config.training.rollout_stages() == [(5, 2, 4), (12, 3, 4)]
    assert small_config().training.rollout_stages() == [(5, 2, 6)]
    assert small_config(rollout_steps=0).training.rollout_stages() == []
    assert TrainConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ConfigError, match=r"^training.rollout_epochs: needs 1 or 2 entries"):
        small_config(rollout_steps=[5, 12], rollout_epochs=[1, 2, 3])
    with pytest.raises(ConfigError, match=r"^training.rollout_stride: must be >= 1"):
        small_config(rollout_stride=[2, 0])


def test_small_training_run_reduces_the_loss_and_is_deterministic():
    pytest.importorskip("torch")
    from toolbox.training.train import train

    config = small_config(rollout_steps=[3, 8], rollout_epochs=[2, 1])
    result = train(config, progress=False)
    one = result.history["one_step"]
    assert one["best_val_loss"] < 0.9 * one["val_loss"][0]
    assert one["train_loss"][-1] < one["train_loss"][0]
    for stage in result.history["rollout"]:
        assert stage["best_val_loss"] <= stage["val_loss_before"]
    again = train(config, dataset=result.dataset, progress=False)
    assert again.predictor.to_dict()["weights"] == result.predictor.to_dict()["weights"]


def test_cli_train_and_validate(tmp_path):
    pytest.importorskip("torch")
    cfg = tmp_path / "small.yaml"
    import yaml

    cfg.write_text(yaml.safe_dump(small_config(max_epochs=2, rollout_epochs=1).to_dict()))
    out = tmp_path / "run"
    assert cli(["train", str(cfg), "--out", str(out), "--quiet"]) == 0
    report = json.loads((out / "validation.json").read_text())
    assert set(report["angles"]) == {"th1", "th2"}
    assert "one_step_model" in report
    for name in ("fcc_model.json", "validation_response.png", "validation_error.png"):
        assert (out / name).is_file()
    assert cli(["validate", str(out / "fcc_model.json"), "--out", str(tmp_path / "v")]) == 0
    assert (tmp_path / "v" / "validation.json").is_file()


def test_cli_validate_pretrained(tmp_path):
    cfg = tmp_path / "small.yaml"
    cfg.write_text("data: {n_test: 1, duration: 3.0}\nvalidation: {figure_duration: 2.0}\n")
    out = tmp_path / "v"
    assert cli(["validate", "pretrained", "--out", str(out), "--config", str(cfg)]) == 0
    report = json.loads((out / "validation.json").read_text())
    assert report["n_trajectories"] == 1


def test_cli_validate_closed_loop(tmp_path, monkeypatch):
    import toolbox.training.validate as val

    short = val.closed_loop_trajectories
    monkeypatch.setattr(val, "closed_loop_trajectories", lambda: short(duration=1.5))
    cfg = tmp_path / "small.yaml"
    cfg.write_text("data: {n_test: 1, duration: 3.0}\nvalidation: {figure_duration: 2.0}\n")
    out = tmp_path / "v"
    args = ["validate", "pretrained", "--out", str(out), "--config", str(cfg), "--closed-loop"]
    assert cli(args) == 0
    report = json.loads((out / "validation.json").read_text())
    assert set(report["closed_loop"]["angles"]) == {"th1", "th2"}


def test_cli_bad_input_returns_2(tmp_path, capsys):
    assert cli(["validate", str(tmp_path / "missing.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("toolbox: ") and "missing.json" in err and err.count("\n") == 1
    assert cli(["train", str(tmp_path / "missing.yaml"), "--out", str(tmp_path)]) == 2
    assert "config file not found" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("training: {max_epochs: 0}\n")
    assert cli(["train", str(bad), "--out", str(tmp_path)]) == 2
    assert "training.max_epochs: must be >= 1" in capsys.readouterr().err
    assert cli(["validate", "pretrained", "--config", str(bad)]) == 2


@pytest.mark.parametrize("path", sorted(EXAMPLE.parent.glob("train_*.yaml")), ids=lambda p: p.name)
def test_every_example_training_config_loads(path):
    config = TrainConfig.load(path)
    assert config.data.n_train >= 1 and config.network.n_hidden >= 1
