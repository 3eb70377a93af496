import dataclasses
import importlib.util
import sys
import textwrap
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from toolbox import cli
from toolbox.config import ExperimentConfig
from toolbox.experiment import build_sensors
from toolbox.models import ActuatorFault, StuckFault
from toolbox.models.mujoco_arm import MujocoArm, MujocoArmSettings, mujoco_arm
from toolbox.models.urdf_arm import UrdfArm
from toolbox.plant_config import PlantBlock, build_plant
from toolbox.training.config import TrainConfig
from toolbox.training.data import generate, simulate

#: every test but the last needs the extra (pip install -e ".[mujoco]"; CI installs it)
needs_mujoco = pytest.mark.skipif(
    importlib.util.find_spec("mujoco") is None, reason="the mujoco extra is not installed"
)
ROBOTS = Path(__file__).resolve().parents[2] / "examples" / "robots"
CONFIGS = ROBOTS.parent / "configs"
URDFS = [ROBOTS / "arm2dof.urdf", ROBOTS / "arm3dof.urdf"]


@pytest.fixture(scope="module", params=URDFS, ids=lambda p: p.stem)
def pair(request):
    """The MuJoCo plant and the UrdfArm of one shipped URDF, both with faults."""
    faults = [ActuatorFault(actuator=1, gain=0.4, start_time=0.3), StuckFault(0, start_time=0.6)]
    return MujocoArm(request.param, faults=faults), UrdfArm(request.param, faults=faults)


def random_state(arm, rng):
    n = arm.n_joints
    return np.concatenate([rng.uniform(-np.pi, np.pi, n), rng.uniform(-3.0, 3.0, n)])


@needs_mujoco
def test_mujoco_accelerations_equal_urdf_arms(pair):
    """The same rigid-body model: inertias, offsets, gravity 9.81 and damping carried over.

    (arm2dof's point masses get MuJoCo's minimum inertia, 1e-12 kg m^2: 1e-11 relative.)
    """
    sim, model = pair
    rng = np.random.default_rng(0)
    for _ in range(50):
        x = random_state(model, rng)
        tau = rng.uniform(-1.0, 1.0, model.n_u) * model.effort_limits
        dx, expected = sim.rhs(x, tau), model.rhs(x, tau)
        np.testing.assert_allclose(dx, expected, rtol=0, atol=1e-9 * np.abs(expected).max())
    np.testing.assert_array_equal(sim.damping, model.damping)
    assert np.all(sim.model.dof_armature == 0)
    np.testing.assert_array_equal(sim.model.opt.gravity, [0.0, 0.0, -9.81])


@needs_mujoco
def test_free_motion_agrees_with_urdf_arm_over_three_seconds(pair):
    """Unforced, 200 samples of 20 RK4 steps each: the arms swing
    (arm3dof falls from upright) across the joint limits, which MuJoCo must not enforce."""
    sim, model = pair
    # every joint 0.2 rad inside its upper limit, turning towards it at 3 rad/s
    x0 = np.concatenate([model.position_limits[1] - 0.2, np.full(model.n_joints, 3.0)])
    sim.reset(x0)
    model.reset(x0)
    a = np.array([sim.step(np.zeros(sim.n_u)) for _ in range(200)])
    b = np.array([model.step(np.zeros(model.n_u)) for _ in range(200)])
    assert np.ptp(b[:, : model.n_joints], axis=0).max() > 1.0  # it moved
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-8)
    reached = np.abs(b[:, : model.n_joints]).max(axis=0)
    assert np.any(reached > model.position_limits[1])  # beyond a URDF limit, still equal


@needs_mujoco
def test_actuator_faults_reach_mujoco_as_any_plant(pair):
    """A loss from 0.3 s and a stuck actuator from 0.6 s: the same delivered torques."""
    sim, model = pair
    rng = np.random.default_rng(2)
    x0 = np.concatenate([rng.uniform(-0.5, 0.5, model.n_joints), np.zeros(model.n_joints)])
    sim.reset(x0)
    model.reset(x0)
    healthy = MujocoArm(sim.model_file)
    healthy.reset(x0)
    torques = rng.uniform(-5.0, 5.0, (60, model.n_u))
    for u in torques:
        np.testing.assert_allclose(sim.step(u), model.step(u), rtol=0, atol=1e-8)
        assert np.array_equal(sim.actuator_gains(), model.actuator_gains())
        healthy.step(u)
    np.testing.assert_allclose(sim.held_torques(), model.held_torques())
    assert sim.actuator_gains()[0] == 0 and sim.actuator_gains()[1] == 0.4
    assert np.abs(sim.x - healthy.x).max() > 1e-2


@needs_mujoco
def test_the_plant_steps_mujoco_the_controller_gets_the_nominal_urdf(tmp_path):
    """With a nominal URDF that differs (doubled damping), rhs_symbolic is the nominal's,
    while step, rhs and the batch step_function (the training data) are MuJoCo's."""
    text = (ROBOTS / "arm2dof.urdf").read_text().replace('damping="5.0"', 'damping="10.0"')
    (tmp_path / "nominal.urdf").write_text(text)
    sim = MujocoArm(ROBOTS / "arm2dof.urdf", nominal=tmp_path / "nominal.urdf")
    truth, nominal = UrdfArm(ROBOTS / "arm2dof.urdf"), UrdfArm(tmp_path / "nominal.urdf")
    np.testing.assert_array_equal(sim.damping, [5.0, 5.0])
    x, tau = np.array([0.3, -0.2, 1.0, -2.0]), np.array([10.0, 3.0])
    np.testing.assert_allclose(sim.rhs(x, tau), truth.rhs(x, tau), atol=1e-9)
    np.testing.assert_allclose(
        np.asarray(sim.rhs_function(x, tau, np.ones(2))).ravel(), truth.rhs(x, tau), atol=1e-9
    )
    np.testing.assert_allclose(
        np.asarray(nominal.rhs_function(x, tau, np.ones(2))).ravel(), nominal.rhs(x, tau)
    )
    xs, us = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    symbolic = ca.Function("f", [xs, us], [sim.rhs_symbolic(xs, us)])
    np.testing.assert_allclose(np.asarray(symbolic(x, tau)).ravel(), nominal.rhs(x, tau))
    assert np.abs(nominal.rhs(x, tau) - truth.rhs(x, tau)).max() > 1.0
    x0 = np.array([[0.3, -0.2, 0.0, 0.0], [-0.5, 0.4, 1.0, 0.0]])
    inputs = np.random.default_rng(3).uniform(-10, 10, (2, 30, 2))
    np.testing.assert_allclose(simulate(sim, x0, inputs), simulate(truth, x0, inputs), atol=1e-9)
    np.testing.assert_allclose(sim.holding_torque([0.5, 0.2]), nominal.holding_torque([0.5, 0.2]))


@needs_mujoco
def test_an_mjcf_model_loads_with_its_nominal_urdf(tmp_path):
    """The compiled URDF saved as MJCF: the same motion (to the precision MuJoCo prints its
    numbers with, 1e-9 here); without `nominal` a clear error."""
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(ROBOTS / "arm3dof.urdf"))
    mujoco.mj_saveLastXML(str(tmp_path / "arm3dof.xml"), model)
    with pytest.raises(ValueError, match="MJCF model needs `nominal`"):
        MujocoArm(tmp_path / "arm3dof.xml")
    sim = MujocoArm(tmp_path / "arm3dof.xml", nominal=ROBOTS / "arm3dof.urdf")
    reference = MujocoArm(ROBOTS / "arm3dof.urdf")
    x0 = np.array([0.2, 0.4, -0.3, 0.0, 0.5, 0.0])
    sim.reset(x0)
    reference.reset(x0)
    for _ in range(50):
        u = [1.0, 2.0, -1.0]
        np.testing.assert_allclose(sim.step(u), reference.step(u), rtol=0, atol=1e-7)


@needs_mujoco
def test_the_geared_mjcf_arm_is_the_urdf_arm_plus_motor_armature():
    """examples/robots/arm2dof_geared.xml: its nominal URDF's dynamics once the armature
    (what the controller's model lacks) is taken out; with it, slower accelerations."""
    sim = MujocoArm(ROBOTS / "arm2dof_geared.xml", nominal=ROBOTS / "arm2dof.urdf")
    np.testing.assert_array_equal(sim.model.dof_armature, [0.05, 0.05])
    rng = np.random.default_rng(4)
    x, tau = random_state(sim.nominal, rng), np.array([30.0, 10.0])
    geared = sim.rhs(x, tau)
    sim.model.dof_armature[:] = 0.0
    nominal = sim.nominal.rhs(x, tau)
    scale = np.abs(nominal).max()
    np.testing.assert_allclose(sim.rhs(x, tau), nominal, rtol=0, atol=1e-9 * scale)
    assert np.abs(geared - nominal).max() > 0.05 * scale


@needs_mujoco
def test_bad_models_and_joints_are_named(tmp_path):
    with pytest.raises(ValueError, match="MuJoCo model file not found"):
        MujocoArm(tmp_path / "none.urdf")
    (tmp_path / "bad.xml").write_text("<mujoco><worldbody><body/></worldbody></mujoco")
    with pytest.raises(ValueError, match="bad.xml: MuJoCo cannot load it"):
        MujocoArm(tmp_path / "bad.xml", nominal=URDFS[0])
    with pytest.raises(ValueError, match=r"must list each of the model's joints \['shoulder'"):
        MujocoArm(URDFS[0], joints=["shoulder"])
    free = "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>"
    (tmp_path / "free.xml").write_text(free)
    with pytest.raises(ValueError, match="are not hinges"):
        MujocoArm(tmp_path / "free.xml", nominal=URDFS[0])
    with pytest.raises(ValueError, match="not one serial chain listed from base to tip"):
        MujocoArm(URDFS[0], joints=["elbow", "shoulder"])
    sim = MujocoArm(URDFS[0], joints=["shoulder", "elbow"], viscous_friction=[1.0, 2.0])
    np.testing.assert_array_equal(sim.damping, [1.0, 2.0])
    np.testing.assert_array_equal(sim.nominal.damping, [1.0, 2.0])


def write_config(folder: Path, faults: str = "[]") -> Path:
    (folder / "robots").mkdir()
    (folder / "robots" / "arm.urdf").write_text((ROBOTS / "arm2dof.urdf").read_text())
    (folder / "configs").mkdir()
    path = folder / "configs" / "run.yaml"
    path.write_text(
        textwrap.dedent(
            f"""\
            duration: 0.3
            plant:
              type: mujoco
              params: {{model: ../robots/arm.urdf}}
            faults: {faults}
            """
        )
    )
    return path


@needs_mujoco
def test_config_takes_the_model_relative_to_the_config_file(tmp_path, monkeypatch):
    path = write_config(
        tmp_path,
        "[{actuator: 0, gain: 0.5, start_time: 0.0}, "
        "{type: sensor_bias, sensor: 1, offset: 0.1, start_time: 0.0}]",
    )
    monkeypatch.chdir(tmp_path)  # not the config's folder
    config = ExperimentConfig.from_yaml(path)
    assert config.plant.params == MujocoArmSettings(model="../robots/arm.urdf")
    plant = build_plant(config.plant, config.faults, config.base_dir)
    assert isinstance(plant, MujocoArm)
    assert plant.model_file == (tmp_path / "robots" / "arm.urdf").resolve()
    assert plant.actuator_gains().tolist() == [0.5, 1.0] and len(plant.faults) == 1
    x = plant.reset([0.1, 0.2, 0.0, 0.0])
    y = build_sensors(config, plant).measure(x, 0.0)
    np.testing.assert_allclose(y, x + [0.0, 0.1, 0.0, 0.0])


@needs_mujoco
def test_training_builds_the_mujoco_plant_of_its_plant_block(tmp_path):
    block = PlantBlock(type="mujoco", params=MujocoArmSettings(model="robots/arm.urdf"))
    write_config(tmp_path)
    plant = build_plant(block, base_dir=str(tmp_path), n_substeps=5)
    assert isinstance(plant, MujocoArm) and plant.n_substeps == 5


@needs_mujoco
def test_fcc_training_data_come_from_mujoco():
    """train_fcc_arm3dof_mujoco.yaml, shortened: its feedback-excited data are MuJoCo's
    trajectories, equal to those of the UrdfArm config (the same arm) to 1e-9."""
    sets = []
    for name in ("train_fcc_arm3dof_mujoco.yaml", "train_fcc_arm3dof.yaml"):
        config = TrainConfig.load(CONFIGS / name)
        data = dataclasses.replace(config.data, n_train=2, n_val=1, n_test=1, duration=1.0)
        plant = build_plant(config.plant, base_dir=config.base_dir, n_substeps=data.n_substeps)
        sets.append((plant, generate(data, plant)))
    (sim, mujoco_data), (model, urdf_data) = sets
    assert isinstance(sim, MujocoArm) and isinstance(model, UrdfArm)
    assert sim.step_function.name() == "mujoco_step"  # what the data generation maps
    assert np.ptp(urdf_data.train.states[..., :3]) > 0.1
    for split in ("train", "val", "test"):
        a, b = getattr(mujoco_data, split), getattr(urdf_data, split)
        np.testing.assert_allclose(a.inputs, b.inputs, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a.states, b.states, rtol=0, atol=1e-9)


def test_without_mujoco_a_mujoco_config_is_a_one_line_error(tmp_path, monkeypatch, capsys):
    path = write_config(tmp_path)
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco raises ImportError
    with pytest.raises(ValueError, match=r"pip install 'ftnmpc\[mujoco\]'"):
        mujoco_arm(MujocoArmSettings(model=str(URDFS[0])), dt=0.015)
    assert cli.main(["run", str(path), "--out", str(tmp_path / "out"), "-q"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "plant: the mujoco plant needs the mujoco extra" in err


@needs_mujoco
def test_the_frames_are_the_nominal_links_where_mujoco_puts_its_bodies(pair):
    import mujoco

    sim, model = pair
    assert sim.frames == model.frames
    bodies = [
        f for f in sim.frames if mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, f) > 0
    ]
    assert len(bodies) >= sim.n_joints  # every moving link is a MuJoCo body
    rng = np.random.default_rng(1)
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, sim.n_joints)
        for joint, angle in zip(sim.joint_names, q):
            sim.data.joint(joint).qpos = angle
        mujoco.mj_kinematics(sim.model, sim.data)
        for frame in bodies:
            expected = sim.data.body(frame).xpos
            got = np.asarray(sim.frame_position(frame)(q)).ravel()
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
