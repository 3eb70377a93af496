"""One assembly step: each part built once, plugins from a file, the API and config paths agree."""

import numpy as np
import pytest
import yaml

import toolbox.controllers.estimated
import toolbox.experiment
import toolbox.registry
from toolbox.cli import main
from toolbox.config import ExperimentConfig
from toolbox.controllers import NMPC, Adaptive, AdaptiveSettings, Sqp, SqpSettings
from toolbox.controllers.nmpc import NMPCSettings
from toolbox.experiment import Rig, run_closed_loop, run_experiment
from toolbox.models import ActuatorFault, RobotArm2DOF
from toolbox.predictors import AnalyticPredictor
from toolbox.references import StepReference

NMPC_BLOCK = {"horizon": 6, "control_horizon": 2}
REFERENCE = {"times": [0.0, 1.0], "angles_deg": [[20.0, -10.0], [-10.0, 10.0]]}

OPTIMIZER_PLUGIN = '''
"""An optimizer registered from a plugin file: plain projected gradient descent."""
from dataclasses import dataclass

import casadi as ca
import numpy as np

from toolbox import registry
from toolbox.controllers.optimizers.base import Optimizer, OptimizerResult, Solver


@dataclass(frozen=True)
class DescentSettings:
    iterations: int = 30
    step: float = 1e-3


class DescentSolver(Solver):
    def __init__(self, problem, settings):
        self.problem, self.settings = problem, settings
        self.lo, self.hi = problem.lower, problem.upper
        z, p = ca.MX.sym("z", problem.n_z), ca.MX.sym("p", problem.n_p)
        self.gradient = ca.Function("g", [z, p], [ca.gradient(problem.cost(z, p), z)])

    def solve(self, params, z0, deadline=None, carry=None):
        z = np.clip(np.asarray(z0, float), self.lo, self.hi)
        for _ in range(self.settings.iterations):
            grad = np.asarray(self.gradient(z, params), float).ravel()
            z = np.clip(z - self.settings.step * grad, self.lo, self.hi)
        cost = float(self.problem.cost(z, params))
        return OptimizerResult(z, cost, True, "done", self.settings.iterations, 0.0)


class Descent(Optimizer):
    name = "descent"

    def __init__(self, settings=None):
        self.settings = settings or DescentSettings()

    def setup(self, problem):
        return DescentSolver(problem, self.settings)


registry.register("optimizers", "descent", Descent, DescentSettings)
'''


def config_data(**changes) -> dict:
    data = {
        "name": "assembled",
        "duration": 1.5,
        "reference": REFERENCE,
        "faults": [{"actuator": 0, "gain": 0.5, "start_time": 0.6}],
        "controller": {
            "predictor": "analytic",
            "optimizer": "sqp",
            "sqp": {"compile": False},
            "nmpc": NMPC_BLOCK,
        },
    }
    data.update(changes)
    return data


def test_one_toolbox_run_loads_plugins_and_builds_sensors_and_estimator_once(tmp_path, monkeypatch):
    plugin = tmp_path / "noop_plugin.py"
    plugin.write_text("X = 1\n")
    counts = {"plugin": 0, "sensors": 0, "estimator": 0}
    import_file = toolbox.registry._import_file

    def counted_import(path):
        counts["plugin"] += 1
        return import_file(path)

    build_sensors = toolbox.experiment.build_sensors

    def counted_sensors(*args):
        counts["sensors"] += 1
        return build_sensors(*args)

    estimated_init = toolbox.controllers.estimated.Estimated.__init__

    def counted_estimated(self, *args):
        counts["estimator"] += 1
        estimated_init(self, *args)

    monkeypatch.setattr(toolbox.registry, "_import_file", counted_import)
    monkeypatch.setattr(toolbox.experiment, "build_sensors", counted_sensors)
    monkeypatch.setattr(toolbox.controllers.estimated.Estimated, "__init__", counted_estimated)
    data = config_data(plugins=[str(plugin)])
    data["plant"] = {"measurement": {"outputs": "angles", "noise_std": [1e-4, 1e-4]}}
    data["controller"] = {**data["controller"], "estimator": {"type": "ekf", "compile": False}}
    path = tmp_path / "run.yaml"
    path.write_text(yaml.safe_dump(data))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "-q"]) == 0
    assert counts == {"plugin": 1, "sensors": 1, "estimator": 1}


def test_an_optimizer_from_a_plugin_file_runs_from_yaml(tmp_path):
    (tmp_path / "descent.py").write_text(OPTIMIZER_PLUGIN)
    data = config_data(plugins=["descent.py"], duration=0.3)
    data["controller"] = {**data["controller"], "optimizer": "descent", "descent": {"step": 1e-3}}
    del data["controller"]["sqp"]
    path = tmp_path / "descent.yaml"
    path.write_text(yaml.safe_dump(data))
    with toolbox.registry.scoped():
        config = ExperimentConfig.from_yaml(path)
        result = run_experiment(config)
    assert "descent" in result.facts.controller
    assert np.all(np.isfinite(result.states)) and result.stats["n_evals"][0] == 30


def test_the_api_path_and_the_config_path_give_the_same_metrics():
    """The README's snippet with Adaptive, and the equivalent config, score alike."""
    fault = ActuatorFault(actuator=0, gain=0.5, start_time=0.6)
    plant = RobotArm2DOF(faults=[fault])
    settings = NMPCSettings(**NMPC_BLOCK)
    optimizer = Sqp(SqpSettings(compile=False))
    nmpc = NMPC(AnalyticPredictor(plant), optimizer, settings, input_limits=plant.input_limits)
    controller = Adaptive(nmpc, AdaptiveSettings(compile=False))
    reference = StepReference(**{k: tuple(map(tuple, v)) if k == "angles_deg" else tuple(v)
                                 for k, v in REFERENCE.items()})  # fmt: skip
    api = run_closed_loop(Rig(plant, controller, reference), 1.5).metrics()
    data = config_data()
    data["controller"]["wrappers"] = [{"type": "adaptive", "compile": False}]
    from_config = run_experiment(ExperimentConfig.from_dict(data)).metrics()
    assert api["chi"] == from_config["chi"]
    for key in ("step_time_ms", "solve_time_ms"):
        api.pop(key), from_config.pop(key)
    assert api["ftc"]["fault_time_s"] == pytest.approx(0.6)
    assert api == from_config
    identified = api["ftc"]["identified_gain"]
    for a, error in api["ftc"]["identification_error"].items():
        assert error == pytest.approx(abs(identified[a] - api["ftc"]["true_gain"][a]), abs=0.02)


def test_the_closed_loop_is_short_enough_to_read_at_once():
    import inspect

    lines = inspect.getsource(toolbox.experiment.run_closed_loop).splitlines()
    assert len(lines) <= 40, len(lines)
