import dataclasses
import pickle
from pathlib import Path

import pytest
import yaml

from toolbox.config import (
    ESTIMATOR,
    FAULT,
    REFERENCE,
    ControllerConfig,
    ExperimentConfig,
    PlantConfig,
)
from toolbox.config_loader import ConfigError, to_dict
from toolbox.controllers import AdaptiveSettings, IpoptSettings, NMPCSettings, RobustSettings
from toolbox.models import ActuatorFault, ArmParams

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
            "controller.optimizer: unknown optimizer 'lbfgs'; "
            "registered: bobyqa, fatrop, ipopt, rti, sqp",
        ),
        (
            {"controller": {"predictor": "mlp"}},
            "controller.predictor: unknown predictor 'mlp'; registered: analytic, fcc",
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
        (
            {"plant": {"type": "crane"}},
            "plant.type: unknown plant 'crane'; registered: mujoco, robot_arm",
        ),
        ({"controller": {"type": "pid"}}, "controller.type: unknown controller 'pid'; registered:"),
        (
            {"controller": {"wrappers": [{"type": "kalman"}]}},
            "controller.wrappers[0].type: unknown wrapper 'kalman'; registered: adaptive, robust",
        ),
        ({"controller": {"wrappers": [{}]}}, "controller.wrappers[0].type: required key"),
        ({"faults": [{"type": "jammed"}]}, "faults[0].type: unknown fault 'jammed'; registered:"),
        ({"reference": {"type": "sinus"}}, "reference.type: unknown reference 'sinus'"),
        ({"controller": {"mpc": {}}}, "controller.mpc: unknown key; expected one of optimizer"),
        ({"controller": {"options": []}}, "controller.options: unknown key"),
        ({"base_dir": "/tmp"}, "base_dir: unknown key"),
        ({"plugins": "mymodule"}, "plugins: expected a list"),
        ({"plugins": ["no_such_module_xyz"]}, "plugins[0]: cannot load plugin"),
        ({"reference": {"times": [0], "angles_deg": [[1, 2]], "initial_deg": [0]}}, "initial_deg"),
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


@pytest.mark.parametrize("path", sorted(EXAMPLES[0].parent.glob("*.yaml")), ids=lambda p: p.name)
def test_every_example_experiment_keeps_its_meaning(path):
    if path.name.startswith("train"):
        pytest.skip("a training config")
    config = ExperimentConfig.from_yaml(path)
    data = yaml.safe_load(path.read_text())
    c = config.controller
    assert c.type == data["controller"].get("type", "nmpc")
    assert c.optimizer == data["controller"].get("optimizer", "bobyqa")
    for key, block in data["controller"].items():
        if isinstance(block, dict) and key != "estimator":
            for name, value in block.items():
                got = getattr(c.block(key), name)
                assert to_dict(got) == value, (key, name)
    if "estimator" in data["controller"]:
        dumped = ESTIMATOR.dump(c.estimator)
        assert {k: dumped[k] for k in data["controller"]["estimator"]} == data["controller"][
            "estimator"
        ]
    faults = [{"type": "loss", **f} for f in data.get("faults", [])]
    dumped = [FAULT.dump(f) for f in config.faults]  # with the keys left at their defaults
    assert [{k: d[k] for k in f} for d, f in zip(dumped, faults)] == faults
    assert len(dumped) == len(faults)
    reference, dumped = {"type": "steps", **data["reference"]}, REFERENCE.dump(config.reference)
    assert {k: dumped[k] for k in reference} == reference
    assert ExperimentConfig.from_yaml(path) == ExperimentConfig.from_dict(config.to_dict())


def test_round_trip_keeps_every_non_default_block_and_drops_nothing():
    config = ExperimentConfig(
        controller=ControllerConfig(
            predictor="fcc",
            optimizer="sqp",
            nmpc=NMPCSettings(horizon=9),
            ipopt=IpoptSettings(max_iter=7),
            wrappers=(RobustSettings(), AdaptiveSettings(n_samples=5)),
        ),
        faults=(ActuatorFault(actuator=1, gain=0.2, start_time=1.0),),
    )
    data = config.to_dict()
    assert set(data["controller"]) >= {"nmpc", "fcc", "sqp", "ipopt"}
    assert data["faults"][0]["type"] == "loss" and data["reference"]["type"] == "steps"
    assert [w["type"] for w in data["controller"]["wrappers"]] == ["robust", "adaptive"]
    again = ExperimentConfig.from_dict(yaml.safe_load(config.to_yaml()))
    assert again == config
    assert again.controller.ipopt.max_iter == 7 and again.controller.nmpc.horizon == 9
    assert pickle.loads(pickle.dumps(config)) == config


def test_replace_and_dataclass_replace_agree():
    config = ExperimentConfig()
    changed = dataclasses.replace(
        config, controller=dataclasses.replace(config.controller, optimizer="ipopt")
    )
    assert changed == config.replace(controller={"optimizer": "ipopt"})
    assert changed.controller == ControllerConfig(optimizer="ipopt")
    assert changed.controller.bobyqa == ControllerConfig().bobyqa  # defaults still readable
    with pytest.raises(AttributeError, match="no options block"):
        changed.controller.mpc  # noqa: B018
    with pytest.raises(ConfigError, match="nonsense: unknown key"):
        config.replace(nonsense=1)


def test_plant_params_follow_the_plant_type():
    assert ExperimentConfig().plant.params == ArmParams()
    assert ExperimentConfig.from_dict({"plant": {"params": {"m1": 2.0}}}).plant.params.m1 == 2.0
    with pytest.raises(ConfigError, match="plant.params.mass: unknown key"):
        ExperimentConfig.from_dict({"plant": {"params": {"mass": 2.0}}})
    with pytest.raises(ConfigError, match="params: plant 'robot_arm' takes ArmParams"):
        PlantConfig(params=NMPCSettings())


def test_plant_settings_may_be_given_flat_beside_the_type(tmp_path):
    flat = ExperimentConfig.from_dict({"plant": {"m1": 2.0, "dt": 0.01}})
    assert flat.plant.params == ArmParams(m1=2.0) and flat.plant.dt == 0.01
    assert flat == ExperimentConfig.from_dict({"plant": {"params": {"m1": 2.0}, "dt": 0.01}})
    urdf = {"type": "urdf", "urdf": "arm.urdf", "joints": ["a", "b"], "n_substeps": 4}
    config = ExperimentConfig.from_dict({"plant": urdf})
    assert config.plant.params.urdf == "arm.urdf" and config.plant.params.joints == ("a", "b")
    assert config.plant.n_substeps == 4
    assert config.to_dict()["plant"]["params"]["urdf"] == "arm.urdf"  # dumped in one form
    with pytest.raises(ConfigError, match="plant.m1: .*both flat and under params"):
        ExperimentConfig.from_dict({"plant": {"m1": 2.0, "params": {"m2": 1.0}}})
    with pytest.raises(ConfigError, match="plant: ArmParams.m1 must be > 0"):
        ExperimentConfig.from_dict({"plant": {"m1": -1.0}})
    with pytest.raises(ConfigError, match="plant.urdf: unknown key"):  # not robot_arm's
        ExperimentConfig.from_dict({"plant": {"urdf": "arm.urdf"}})


def test_base_dir_is_recorded_but_neither_written_nor_compared(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("name: here\n")
    config = ExperimentConfig.from_yaml(path)
    assert config.base_dir == str(tmp_path.resolve())
    assert "base_dir" not in config.to_dict() and config == ExperimentConfig(name="here")
    assert config.replace(duration=1.0).base_dir == config.base_dir


def test_a_saved_config_keeps_its_relative_paths(tmp_path):
    source = Path(__file__).parents[1] / "examples/configs/arm3dof_nominal.yaml"
    config = ExperimentConfig.from_yaml(source)
    assert config.plant.params.urdf.startswith("../")  # relative to examples/configs
    saved = tmp_path / "run" / "config.yaml"
    saved.parent.mkdir()
    saved.write_text(config.to_yaml(keep_paths=True))
    again = ExperimentConfig.from_yaml(saved)
    assert again == config and again.base_dir == config.base_dir
    assert (Path(again.base_dir) / again.plant.params.urdf).is_file()
    assert "relative_to" not in config.to_yaml() and config.to_yaml() in saved.read_text()
    saved.write_text("relative_to: nowhere\n" + config.to_yaml())
    with pytest.raises(ConfigError, match="relative_to: no such folder: .*nowhere"):
        ExperimentConfig.from_yaml(saved)
