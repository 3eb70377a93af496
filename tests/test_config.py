from pathlib import Path

import pytest

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError

EXAMPLES = sorted((Path(__file__).parent.parent / "examples" / "configs").glob("nominal*.yaml"))


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_example_configs_load_and_round_trip(path):
    config = ExperimentConfig.from_yaml(path)
    assert ExperimentConfig.from_dict(config.to_dict()) == config


def test_switching_optimizer_is_one_key(tmp_path):
    text = (Path(__file__).parent.parent / "examples/configs/nominal_bobyqa.yaml").read_text()
    path = tmp_path / "c.yaml"
    path.write_text(text.replace("optimizer: bobyqa", "optimizer: ipopt"))
    assert ExperimentConfig.from_yaml(path).controller.optimizer == "ipopt"


@pytest.mark.parametrize(
    "data, message",
    [
        ({"controler": {}}, "controler: unknown key"),
        (
            {"controller": {"nmpc": {"horizon": 3}}},
            "controller.nmpc.horizon: must be >= control_horizon",
        ),
        (
            {"controller": {"nmpc": {"horizon": "15"}}},
            "controller.nmpc.horizon: expected an integer",
        ),
        ({"plant": {"dt": 0.0}}, "plant.dt: must be > 0"),
        ({"plant": {"dt": -0.01}}, "plant.dt: must be > 0"),
        (
            {"controller": {"nmpc": {"tracking_weights": [0.07, -1.0]}}},
            "controller.nmpc.tracking_weights: weights must be >= 0",
        ),
        (
            {"controller": {"nmpc": {"torque_min": [5, -1], "torque_max": [1, 1]}}},
            "controller.nmpc.torque_min: must be below torque_max",
        ),
        (
            {"controller": {"optimizer": "lbfgs"}},
            "controller.optimizer: expected one of 'bobyqa', 'ipopt'",
        ),
        (
            {"controller": {"predictor": "mlp"}},
            "controller.predictor: expected one of 'analytic', 'fcc'",
        ),
        (
            {"faults": [{"actuator": 0, "gain": -1, "start_time": 8}]},
            "faults[0]: gain must be >= 0",
        ),
        (
            {"reference": {"times": [0, 10], "angles_deg": [[1, 2]]}},
            "reference.angles_deg: needs one row",
        ),
        ({"plant": {"params": {"m1": -5}}}, "plant.params: ArmParams.m1 must be > 0"),
        ({"controller": {"bobyqa": {"max_evals": 0}}}, "controller.bobyqa.max_evals: must be >= 1"),
        (
            {"controller": {"ipopt": {"hessian": "bfgs"}}},
            "controller.ipopt.hessian: expected one of",
        ),
        ({"duration": "long"}, "duration: expected a number"),
        ([1, 2], "expected a mapping"),
    ],
)
def test_bad_input_names_the_key(data, message):
    with pytest.raises(ConfigError) as info:
        ExperimentConfig.from_dict(data)
    assert message in str(info.value)


def test_yaml_errors_name_the_file(tmp_path):
    missing = tmp_path / "missing.yaml"
    with pytest.raises(ConfigError, match="config file not found"):
        ExperimentConfig.from_yaml(missing)
    broken = tmp_path / "broken.yaml"
    broken.write_text("controller: [unclosed\n")
    with pytest.raises(ConfigError, match="broken.yaml: not valid YAML"):
        ExperimentConfig.from_yaml(broken)
    typo = tmp_path / "typo.yaml"
    typo.write_text("controller:\n  nmpc:\n    horizn: 15\n")
    with pytest.raises(ConfigError, match=r"controller.nmpc.horizn: unknown key.*typo.yaml"):
        ExperimentConfig.from_yaml(typo)
