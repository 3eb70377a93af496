"""The registries: lookups, entry-point discovery, plugins from a config, and a generic
checker that builds every registered component with its default settings."""

import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from toolbox import registry
from toolbox.config import ControllerConfig, ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.controllers.base import Controller
from toolbox.controllers.nmpc import NMPC, NMPCSettings
from toolbox.experiment import assemble, build_plant, build_stack, run_experiment
from toolbox.measurement import Measurement
from toolbox.models.base import Plant
from toolbox.models.faults import SensorFault
from toolbox.models.robot_arm import ArmParams, RobotArm2DOF
from toolbox.predictors.base import Predictor

PENDULUM = textwrap.dedent(
    '''
    """A damped pendulum, one joint: the plugin of the registry tests."""
    from dataclasses import dataclass

    import casadi as ca

    from toolbox import registry
    from toolbox.models.base import Plant


    @dataclass(frozen=True)
    class PendulumParams:
        length: float = 0.5
        damping: float = 0.3


    class Pendulum(Plant):
        state_labels = ("th", "dth")
        state_units = ("rad", "rad/s")
        input_labels = ("tau",)
        input_units = ("N m",)
        output_labels = ("th",)
        output_index = (0,)

        def __init__(self, params=None, dt=0.02, faults=(), n_substeps=4):
            self.params = params or PendulumParams()
            super().__init__(dt=dt, faults=faults, n_substeps=n_substeps)

        def rhs_symbolic(self, x, u):
            p = self.params
            return ca.vertcat(x[1], -9.81 / p.length * ca.sin(x[0]) - p.damping * x[1] + u[0])


    registry.register("plants", "pendulum", Pendulum, PendulumParams)
    '''
)

PENDULUM_NMPC = {
    "horizon": 6,
    "control_horizon": 2,
    "move_weights": [0.01],
    "tracking_weights": [1.0],
    "change_weights": [1.0],
    "torque_min": [-20.0],
    "torque_max": [20.0],
    "move_max": [5.0],
}


@pytest.fixture(scope="module")
def plugin_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plugins")
    (folder / "pendulum_plugin.py").write_text(PENDULUM)
    return folder


def pendulum_config(plugin_dir, **controller):
    return {
        "name": "pendulum",
        "duration": 0.6,
        "plugins": [str(plugin_dir / "pendulum_plugin.py")],
        "plant": {"type": "pendulum", "dt": 0.02, "n_substeps": 4, "params": {"length": 0.4}},
        "reference": {"times": [0.0, 0.3, 0.45], "angles_deg": [[10.0], [5.0], [0.0]]},
        "faults": [{"actuator": 0, "gain": 0.5, "start_time": 0.1}],
        "controller": {"nmpc": PENDULUM_NMPC, **controller},
    }


# -- lookups -----------------------------------------------------------------------------
def test_entry_points_discover_the_built_ins():
    assert set(registry.names("optimizers")) >= {"bobyqa", "ipopt", "sqp"}
    assert set(registry.names("predictors")) >= {"analytic", "fcc"}
    assert set(registry.names("wrappers")) >= {"robust", "adaptive"}
    assert set(registry.names("controllers")) >= {"nmpc", "lqr"}
    assert set(registry.names("plants")) >= {"robot_arm"}
    assert registry.names("faults") == sorted(registry.names("faults"))
    assert registry.get("plants", "robot_arm") is ArmParams
    assert registry.get("controllers", "nmpc") is NMPCSettings


def test_unknown_name_lists_the_registered_ones_sorted():
    with pytest.raises(ConfigError) as info:
        registry.get("optimizers", "bobyqaa")
    assert (
        str(info.value)
        == "unknown optimizer 'bobyqaa'; registered: bobyqa, fatrop, ipopt, rti, sqp"
    )
    with pytest.raises(ValueError, match="unknown role 'solvers'"):
        registry.names("solvers")


def test_registering_a_taken_name_fails_and_the_same_entry_again_is_a_no_op():
    settings = registry.get("optimizers", "sqp")
    assert registry.register("optimizers", "sqp", settings) is settings
    with pytest.raises(ValueError, match="'sqp' is already registered"):
        registry.register("optimizers", "sqp", lambda s: None, settings)
    with pytest.raises(ValueError, match="'sqp' is already registered"):
        registry.register("optimizers", "sqp", registry.get("optimizers", "ipopt"))


def test_a_settings_class_without_build_is_refused_for_a_role_that_builds():
    @dataclass(frozen=True)
    class NoBuild:
        step: float = 1.0

    with pytest.raises(TypeError, match="needs a build"):
        registry.register("optimizers", "no_build", NoBuild)


def test_name_of_inverts_the_settings_class():
    for role in ("wrappers", "faults", "references", "optimizers"):
        for name in registry.names(role):
            assert registry.name_of(role, registry.get(role, name)) == name


# -- plugins -----------------------------------------------------------------------------
def test_plugin_plant_from_a_config_runs_nominal_robust_and_adaptive(plugin_dir):
    wrappers = {
        "nominal": [],
        "robust": [{"type": "robust", "scenarios": [[1.0], [0.5]]}],
        "adaptive": [{"type": "adaptive", "actuators": [0], "n_samples": 5}],
    }
    for kind, stack in wrappers.items():
        config = ExperimentConfig.from_dict(pendulum_config(plugin_dir, wrappers=stack))
        result = run_experiment(config)
        assert result.states.shape == (31, 2) and result.inputs.shape == (30, 1), kind
        assert result.facts.labels["outputs"] == ["th"]
        assert result.facts.step_samples == (0, 15, 23)
        assert result.actuator_gains[-1, 0] == 0.5
        # 0.2 s after the first step (10 deg) the pendulum is within 3 deg of it
        assert abs(np.rad2deg(result.outputs[10, 0]) - 10.0) < 3.0, kind


def test_plugin_config_round_trips_with_its_plugins(plugin_dir, tmp_path):
    config = ExperimentConfig.from_dict(pendulum_config(plugin_dir))
    data = config.to_dict()
    assert data["plugins"] == [str(plugin_dir / "pendulum_plugin.py")]
    assert data["plant"]["params"] == {"length": 0.4, "damping": 0.3}
    assert ExperimentConfig.from_dict(data) == config
    path = tmp_path / "config.yaml"
    path.write_text(config.to_yaml())
    assert ExperimentConfig.from_yaml(path) == config


def test_plugin_file_relative_to_the_config_file(plugin_dir):
    path = plugin_dir / "run.yaml"
    data = pendulum_config(plugin_dir)
    data["plugins"] = ["pendulum_plugin.py"]
    import yaml

    path.write_text(yaml.safe_dump(data))
    assert ExperimentConfig.from_yaml(path).plant.type == "pendulum"


def test_plugin_plant_errors_name_the_key(plugin_dir):
    bad_state = pendulum_config(plugin_dir)
    bad_state["plant"]["initial_state"] = [0.0, 0.0, 0.0]
    config = ExperimentConfig.from_dict(bad_state)
    with pytest.raises(ConfigError, match=r"plant.initial_state: expected 2 values \(th, dth\)"):
        assemble(config)
    two_angles = pendulum_config(plugin_dir)
    two_angles["reference"] = {"times": [0.0], "angles_deg": [[1.0, 2.0]]}
    with pytest.raises(ConfigError, match=r"reference.angles_deg: the plant has 1 outputs \(th\)"):
        assemble(ExperimentConfig.from_dict(two_angles))
    with pytest.raises(
        ConfigError, match=r"controller.fcc.model: no shipped FCC network for a plant "
    ):
        fcc = ExperimentConfig.from_dict(pendulum_config(plugin_dir, predictor="fcc"))
        build_stack(fcc, build_plant(fcc.plant, fcc.faults, fcc.base_dir))


def test_a_module_plugin_is_imported_by_name(tmp_path, monkeypatch):
    (tmp_path / "my_optimizers.py").write_text(
        "from toolbox import registry\n"
        "from toolbox.controllers.optimizers import Bobyqa, BobyqaSettings\n"
        "registry.register('optimizers', 'my_bobyqa', Bobyqa, BobyqaSettings)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    config = ExperimentConfig.from_dict(
        {
            "plugins": ["my_optimizers"],
            "controller": {"optimizer": "my_bobyqa", "my_bobyqa": {"max_evals": 50}},
        }
    )
    assert config.controller.block("my_bobyqa").max_evals == 50
    assert "my_bobyqa" in registry.names("optimizers")


# -- the generic checker -----------------------------------------------------------------
def check_plant(plant: Plant) -> None:
    """What the toolbox needs of every plant."""
    assert plant.n_x >= 1 and plant.n_u >= 1 and len(plant.state_units) == plant.n_x
    assert len(plant.input_units) == plant.n_u
    assert len(plant.output_labels) == len(plant.output_index) >= 1
    assert all(0 <= i < plant.n_x for i in plant.output_index)
    lo, hi = plant.input_limits
    assert lo.shape == hi.shape == (plant.n_u,) and np.all(lo < hi)
    x = plant.reset()
    assert x.shape == (plant.n_x,) and plant.step(np.zeros(plant.n_u)).shape == (plant.n_x,)
    assert plant.actuator_gains().shape == (plant.n_u,)


def check_predictor(predictor: Predictor, plant: Plant) -> None:
    assert predictor.state_labels == plant.state_labels
    assert predictor.input_labels == plant.input_labels
    x = predictor.step(np.zeros(plant.n_x), np.zeros(plant.n_u))
    assert x.shape == (plant.n_x,) and np.all(np.isfinite(x))


def check_controller(controller: Controller, plant: Plant) -> None:
    x = plant.reset()
    controller.reset(x)
    ref = np.zeros((controller.preview + 1, len(plant.output_index)))
    u, solution = controller.step(x, ref)
    assert np.shape(u) == (plant.n_u,) and np.all(np.isfinite(u))


def arm():
    return RobotArm2DOF(dt=0.015, n_substeps=4)


def short_nmpc(plant, optimizer=None):
    settings = NMPCSettings(horizon=4, control_horizon=2)
    ctx = registry.BuildContext(plant=plant)
    optimizer = optimizer or registry.get("optimizers", "sqp")(compile=False).build(ctx)
    predictor = registry.get("predictors", "analytic")().build(ctx)
    return NMPC(
        predictor,
        optimizer,
        settings,
        output_index=plant.output_index,
        input_limits=plant.input_limits,
    )


BUILT_IN = {role: registry.names(role) for role in registry.ROLES}
#: settings with required fields (a file to read), for the plants that have them
ARM2DOF_URDF = str(Path(__file__).parents[1] / "examples/robots/arm2dof.urdf")
REQUIRED = {"urdf": {"urdf": ARM2DOF_URDF}, "mujoco": {"model": ARM2DOF_URDF}}


@pytest.mark.parametrize("name", BUILT_IN["plants"])
def test_every_plant_builds_with_its_defaults(name):
    if name == "mujoco":
        pytest.importorskip("mujoco")  # an optional extra
    settings = registry.get("plants", name)(**REQUIRED.get(name, {}))
    check_plant(settings.build(registry.BuildContext(dt=0.015, n_substeps=4)))


@pytest.mark.parametrize("name", BUILT_IN["predictors"])
def test_every_predictor_builds_with_its_defaults(name):
    settings, plant = registry.get("predictors", name)(), arm()
    check_predictor(settings.build(registry.BuildContext(plant=plant)), plant)


@pytest.mark.parametrize("name", BUILT_IN["optimizers"])
def test_every_optimizer_builds_with_its_defaults_and_solves(name):
    settings, plant = registry.get("optimizers", name)(), arm()
    optimizer = settings.build(registry.BuildContext())
    check_controller(short_nmpc(plant, optimizer), plant)


@pytest.mark.parametrize("name", BUILT_IN["wrappers"])
def test_every_wrapper_builds_with_its_defaults_and_steps(name):
    settings, plant = registry.get("wrappers", name)(), arm()
    wrapper = settings.build(registry.BuildContext(inner=short_nmpc(plant)))
    check_controller(wrapper, plant)


@pytest.mark.parametrize("name", BUILT_IN["controllers"])
def test_every_controller_builds_from_a_default_config(name):
    nmpc = NMPCSettings(horizon=4, control_horizon=2)
    config = ExperimentConfig(controller=ControllerConfig(type=name, optimizer="sqp", nmpc=nmpc))
    plant = build_plant(config.plant, config.faults, config.base_dir)
    check_controller(build_stack(config, plant), plant)


@pytest.mark.parametrize("role", ["faults", "references"])
def test_every_fault_and_reference_fits_the_arm_with_its_defaults(role, tmp_path):
    plant = arm()
    (tmp_path / "path.csv").write_text("t,q1,q2\n0,0,0\n1,10,-10\n")
    # a file has no default; an end-effector reference's rest posture is the initial one,
    # a circle's centre where the frame starts
    needs = {
        "csv": {"file": str(tmp_path / "path.csv")},
        "cartesian": {"rest_deg": (0.0, 0.0)},
        "circle": {"rest_deg": (0.0, 0.0), "center_m": (0.3, 0.0, -0.4)},
    }
    for name in BUILT_IN[role]:
        component = registry.get(role, name)(**needs.get(name, {}))
        if role == "faults":
            component.check(Measurement(plant) if isinstance(component, SensorFault) else plant)
        else:
            component.check(plant)
            assert component.sample([0.0, 1.0]).shape == (2, component.n_y)
            assert component.velocity([0.0, 1.0]).shape == (2, component.n_y)
            assert component.segment_times(10.0).ndim == 1


def test_the_same_code_registered_again_replaces_the_entry(tmp_path):
    """A plugin file imported twice (a notebook cell run again) is not a name clash."""
    source = textwrap.dedent(
        """
        from dataclasses import dataclass
        from toolbox import registry

        @dataclass(frozen=True)
        class TwiceSettings:
            step: float = 1.0

        def twice(settings):
            return settings

        registry.register("optimizers", "twice", twice, TwiceSettings)
        """
    )
    for _ in range(2):
        namespace = {"__name__": "twice_plugin"}
        exec(compile(source, str(tmp_path / "twice.py"), "exec"), namespace)
    assert registry.get("optimizers", "twice") is namespace["TwiceSettings"]
    with pytest.raises(ValueError, match="already registered"):
        registry.register("optimizers", "twice", lambda s: None, namespace["TwiceSettings"])
