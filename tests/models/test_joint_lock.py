"""The ``lock`` fault: a joint that brakes to rest and stays there, on every plant kind."""

import importlib.util
from importlib import metadata
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from toolbox.campaign import run_id
from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.experiment import build_plant, run_experiment
from toolbox.models import LockFault, Plant, RobotArm2DOF, StuckFault, constrained_rhs
from toolbox.models.urdf_arm import UrdfArm

ROBOTS = Path(__file__).resolve().parents[2] / "examples" / "robots"
ARM2 = ROBOTS / "arm2dof.urdf"
ARM3 = ROBOTS / "arm3dof.urdf"
needs_mujoco = pytest.mark.skipif(
    importlib.util.find_spec("mujoco") is None, reason="the mujoco extra is not installed"
)


def paper_arm(faults=()):
    return RobotArm2DOF(faults=faults)


def urdf_arm3(faults=()):
    return UrdfArm(ARM3, faults=faults)


def panda(faults=()):
    """The Panda (7 joints, its fingers locked at 0), if example-robot-data is installed."""
    try:
        metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed (the robots extra)")
    return UrdfArm.from_robot("panda", faults=faults)


#: plant factory, its URDF (for Pinocchio; None: the plant's own), the joint that locks
ARMS = {
    "robot_arm": (paper_arm, ARM2, 1),
    "arm3dof": (urdf_arm3, ARM3, 1),
    "panda": (panda, None, 3),
}


def moving_start(plant):
    """Joints 0.3 rad from home (zeros by default), turning at 2 rad/s: the locking
    joint moves at onset."""
    n = plant.n_u
    return np.concatenate([getattr(plant, "home", np.zeros(n)) + 0.3, np.full(n, 2.0)])


def torques(plant, n_samples, seed=0):
    return np.random.default_rng(seed).uniform(-5.0, 5.0, (n_samples, plant.n_u))


def run(plant, x0, inputs):
    """States (n + 1, n_x) and the lock mask before each sample (n, n_u)."""
    plant.reset(x0)
    states, masks = [plant.x.copy()], []
    for u in inputs:
        states.append(plant.step(u))
        masks.append(plant.locked_joints())
    return np.array(states), np.array(masks)


def pinocchio_reduced(arm, joint, q_rest):
    """Pinocchio's model of the UrdfArm's file with joint ``joint`` made fixed at
    ``q_rest`` (rad), and the joints the arm does not actuate at their positions."""
    pinocchio = pytest.importorskip("pinocchio")
    full = pinocchio.buildModelFromUrdf(str(arm.urdf))
    fixed = {**arm.chain.locked, arm.joint_names[joint]: q_rest}
    reference = pinocchio.neutral(full)
    for name, value in fixed.items():
        reference[full.joints[full.getJointId(name)].idx_q] = value
    model = pinocchio.buildReducedModel(full, [full.getJointId(name) for name in fixed], reference)
    model.gravity.linear = np.array([0.0, 0.0, -9.81])
    return pinocchio, model


def urdf_twin(name):
    """The UrdfArm of an arm in ARMS (the 2-DOF arm's is arm2dof.urdf)."""
    make, urdf, _ = ARMS[name]
    return make() if urdf is None else UrdfArm(urdf, n_substeps=1)


@pytest.mark.parametrize("name", ARMS)
def test_the_joint_brakes_at_a_constant_rate_to_rest_within_brake_time_and_stays(name):
    make, _, j = ARMS[name]
    fault = LockFault(joint=j, start_time=0.1, brake_time=0.05)
    plant = make([fault])
    n, dt = plant.n_u, plant.dt
    states, masks = run(plant, moving_start(plant), torques(plant, 40))
    time = dt * np.arange(len(states))
    onset = int(np.argmax(time >= fault.start_time - 1e-9))  # first sample at/after 0.1 s
    assert not masks[:onset].any() and masks[onset:, j].all()
    assert not masks[:, [i for i in range(n) if i != j]].any()
    v0 = states[onset, n + j]
    assert abs(v0) > 0.2  # it was moving when it locked
    rest = int(np.argmax((time > time[onset]) & (states[:, n + j] == 0.0)))
    assert time[rest] <= fault.start_time + fault.brake_time + 1e-9
    # a constant deceleration from v0 to 0 over the brake's samples
    braking = np.arange(onset, rest + 1)
    expected = v0 * (1 - (braking - onset) / (rest - onset))
    np.testing.assert_allclose(states[braking, n + j], expected, rtol=0, atol=1e-12)
    # then still: rate exactly 0, angle within 1e-9 rad (it is exactly constant)
    assert np.all(states[rest:, n + j] == 0.0)
    assert np.abs(states[rest:, j] - states[rest, j]).max() <= 1e-9
    others = [i for i in range(n) if i != j]
    assert np.ptp(states[rest:, others], axis=0).min() > 1e-2  # the others still move


def test_the_rest_comes_before_start_plus_brake_time_off_the_sample_grid():
    """Onset 0.104 s is the sample at 0.105 s; brake 0.05 s leaves 3 samples (rest at
    0.15 s, not 0.155 s). A brake shorter than a sample (and 0) stops in one sample."""
    for brake, samples in ((0.05, 3), (0.004, 1), (0.0, 1)):
        plant = paper_arm([LockFault(joint=0, start_time=0.104, brake_time=brake)])
        states, masks = run(plant, moving_start(plant), torques(plant, 12))
        onset = int(np.argmax(masks[:, 0]))
        assert onset == 7  # the sample that starts at 0.105 s
        assert states[onset + samples, 2] == 0.0 and states[onset + samples - 1, 2] != 0.0


@pytest.mark.parametrize("name", ARMS)
def test_after_rest_the_free_joints_accelerate_as_pinocchios_reduced_model(name):
    """constrained_rhs on the plant's rigid-body terms, at random states and torques with
    the locked joint at rest, against pinocchio.buildReducedModel: to 1e-8 rad/s^2
    (measured 1e-14 on the 2- and 3-joint arms, 1.4e-12 on the Panda, up to 3.6e3 rad/s^2)."""
    make, _, j = ARMS[name]
    plant, twin = make(), urdf_twin(name)
    damping = twin.damping
    mass, bias = plant.rigid_body_terms()
    n = plant.n_u
    x, u = ca.SX.sym("x", 2 * n), ca.SX.sym("u", n)
    free = np.ones(n)
    free[j] = 0.0
    locked = ca.Function("locked", [x, u], [constrained_rhs(mass, bias, x, u, ca.DM(free))])
    keep = [i for i in range(n) if i != j]
    rng = np.random.default_rng(1)
    for _ in range(20):
        q, dq, tau = rng.uniform(-2, 2, n), rng.uniform(-3, 3, n), rng.uniform(-20, 20, n)
        dq[j] = 0.0
        pinocchio, model = pinocchio_reduced(twin, j, q[j])
        expected = pinocchio.aba(
            model, model.createData(), q[keep], dq[keep], tau[keep] - damping[keep] * dq[keep]
        )
        dx = np.asarray(locked(np.concatenate([q, dq]), tau)).ravel()
        assert dx[n + j] == 0.0 and dx[j] == 0.0
        np.testing.assert_allclose(dx[n:][keep], expected, rtol=0, atol=1e-8)


@pytest.mark.parametrize("name", ARMS)
def test_after_rest_the_plant_follows_the_reduced_model_over_half_a_second(name):
    """The locked plant against RK4 (the plant's sub-steps) on Pinocchio's reduced model,
    33 samples of random torques from the rest: to 1e-9 rad and rad/s (measured 4e-16 on
    the 2- and 3-joint arms, 2e-13 on the Panda)."""
    make, _, j = ARMS[name]
    plant = make([LockFault(joint=j, start_time=0.0, brake_time=0.03)])
    twin = urdf_twin(name)
    inputs = torques(plant, 36, seed=4)
    states, _ = run(plant, moving_start(plant), inputs)
    n, h = plant.n_u, plant.dt / plant.n_substeps
    assert states[2, n + j] == 0.0  # at rest after two samples
    pinocchio, model = pinocchio_reduced(twin, j, states[2, j])
    data, damping = model.createData(), twin.damping
    keep = [i for i in range(n) if i != j]

    def f(z, tau):
        q, dq = z[: n - 1], z[n - 1 :]
        ddq = pinocchio.aba(model, data, q, dq, tau - damping[keep] * dq)
        return np.concatenate([dq, ddq])

    z = np.concatenate([states[2, :n][keep], states[2, n:][keep]])
    for k in range(2, len(inputs)):
        tau = inputs[k][keep]
        for _ in range(plant.n_substeps):
            k1 = f(z, tau)
            k2 = f(z + h / 2 * k1, tau)
            k3 = f(z + h / 2 * k2, tau)
            k4 = f(z + h * k3, tau)
            z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        expected = np.concatenate([z[: n - 1], z[n - 1 :]])
        got = np.concatenate([states[k + 1, :n][keep], states[k + 1, n:][keep]])
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    assert np.ptp(states[2:, keep], axis=0).min() > 0.05  # they moved


def test_the_lock_is_the_urdf_arm_with_that_joint_locked_in_the_loader():
    """After rest, the lock fault's arm3dof equals UrdfArm(joints=the others,
    locked={shoulder: rest angle}): accelerations to 1e-9, 30 samples to 1e-10
    (measured 1e-13 for both)."""
    arm = urdf_arm3([LockFault(joint=1, start_time=0.0, brake_time=0.0)])
    inputs = torques(arm, 31, seed=5)
    states, _ = run(arm, moving_start(arm), inputs)
    rest = states[1, 1]
    reduced = UrdfArm(ARM3, joints=["base_yaw", "elbow"], locked={"shoulder": float(rest)})
    keep = [0, 2]
    x_of = lambda x: np.concatenate([x[:3][keep], x[3:][keep]])  # noqa: E731
    mass, bias = arm.rigid_body_terms()
    x, u = ca.SX.sym("x", 6), ca.SX.sym("u", 3)
    locked = ca.Function("locked", [x, u], [constrained_rhs(mass, bias, x, u, ca.DM([1, 0, 1]))])
    rng = np.random.default_rng(6)
    for _ in range(20):
        xs = np.concatenate([rng.uniform(-2, 2, 3), rng.uniform(-3, 3, 3)])
        xs[1], xs[4] = rest, 0.0
        tau = rng.uniform(-20, 20, 3)
        got = x_of(np.asarray(locked(xs, tau)).ravel())
        np.testing.assert_allclose(got, reduced.rhs(x_of(xs), tau[keep]), rtol=0, atol=1e-9)
    reduced.reset(x_of(states[1]))
    for k in range(1, len(inputs)):
        expected = reduced.step(inputs[k][keep])
        np.testing.assert_allclose(x_of(states[k + 1]), expected, rtol=0, atol=1e-10)


def test_several_locks_compose_and_reset_frees_every_joint():
    """Joint 0 at 0.05 s, joint 2 at 0.2 s (arm3dof); a second lock of joint 0 changes
    nothing; after reset the same inputs give the same run."""
    faults = [
        LockFault(joint=0, start_time=0.05),
        LockFault(joint=2, start_time=0.2, brake_time=0.1),
        LockFault(joint=0, start_time=0.3),
    ]
    arm = urdf_arm3(faults)
    inputs = torques(arm, 30, seed=7)
    states, masks = run(arm, moving_start(arm), inputs)
    assert masks[-1].tolist() == [True, False, True]
    assert masks[5].tolist() == [True, False, False]
    for j, start, brake in ((0, 0.05, 0.05), (2, 0.2, 0.1)):
        rest = int(np.floor((start + brake) / arm.dt + 1e-9))  # the last sample by then
        assert states[rest - 1, 3 + j] != 0.0
        assert np.all(states[rest:, 3 + j] == 0.0)
        assert np.all(states[rest:, j] == states[rest, j])
    assert np.ptp(states[-10:, 1]) > 1e-2  # the shoulder, free, still moves
    again, masks_again = run(arm, moving_start(arm), inputs)
    assert np.array_equal(again, states) and np.array_equal(masks_again, masks)
    arm.reset()
    assert not arm.locked_joints().any()


def test_the_lock_is_not_an_actuator_fault():
    """Gains stay 1 and torques pass unchanged; a stuck actuator beside it still acts."""
    plant = paper_arm([LockFault(joint=1, start_time=0.0), StuckFault(actuator=0, start_time=0.1)])
    plant.reset(moving_start(plant))
    for _ in range(7):  # up to 0.105 s, the stuck fault's onset
        assert plant.actuator_gains().tolist() == [1.0, 1.0]
        np.testing.assert_array_equal(plant.delivered_torque(np.array([1.0, 2.0])), [1.0, 2.0])
        plant.step(np.array([3.0, 4.0]))
        assert plant.locked_joints().tolist() == [False, True]
    plant.step(np.array([7.0, 4.0]))
    assert plant.actuator_gains().tolist() == [0.0, 1.0]
    assert plant.held_torques().tolist() == [3.0]
    with pytest.raises(ValueError, match="lock fault has no continuous-time system"):
        plant.to_iosys()


class _Pendulum(Plant):
    """A plant with no rigid-body model (rigid_body_terms() is None)."""

    state_labels = ("th", "dth")
    input_labels = ("tau",)
    output_labels = ("th",)
    output_index = (0,)

    def rhs_symbolic(self, x, u):
        return ca.vertcat(x[1], -ca.sin(x[0]) + u[0])


def test_bad_locks_are_named():
    with pytest.raises(
        ConfigError, match=r"faults\[0\]\.joint: the plant has 2 joints \(th1, th2\)"
    ):
        paper_arm([LockFault(joint=2)])
    with pytest.raises(ConfigError, match=r"^joint: must be an integer >= 0"):
        LockFault(joint=-1)
    with pytest.raises(ConfigError, match=r"^joint: must be an integer"):
        LockFault(joint=True)
    with pytest.raises(ConfigError, match=r"^brake_time: must be >= 0 s, got -0.1"):
        LockFault(joint=0, brake_time=-0.1)
    with pytest.raises(ConfigError, match=r"^start_time: must be >= 0 s"):
        LockFault(joint=0, start_time=float("nan"))
    with pytest.raises(ConfigError, match=r"faults\[1\]\.joint: _Pendulum cannot lock a joint"):
        _Pendulum(dt=0.01, faults=[StuckFault(actuator=0), LockFault(joint=0)])
    for fault, key in (({"joint": 3}, "joint"), ({"joint": 0, "brake_time": -1}, "brake_time")):
        with pytest.raises(ConfigError, match=rf"^faults\[0\]\.{key}: "):
            config = ExperimentConfig.from_dict({"faults": [{"type": "lock", **fault}]})
            build_plant(config.plant, config.faults)


def test_a_config_with_a_lock_loads_dumps_and_runs_through_the_lock(tmp_path):
    """YAML -> config -> dump -> config is the same config and the same run id; 0.3 s of
    LQR on the 2-DOF arm with joint 1 locking at 0.1 s."""
    path = tmp_path / "lock.yaml"
    path.write_text(
        "duration: 0.3\n"
        "plant: {initial_state: [0.5, 0.3, 1.0, 2.0]}\n"
        "reference: {times: [0.0], angles_deg: [[30.0, -20.0]]}\n"
        "controller: {type: lqr}\n"
        "faults: [{type: lock, joint: 1, start_time: 0.1}]\n"
    )
    config = ExperimentConfig.from_yaml(path)
    assert config.faults == (LockFault(joint=1, start_time=0.1, brake_time=0.05),)
    dumped = config.to_dict()
    assert dumped["faults"] == [{"type": "lock", "joint": 1, "start_time": 0.1, "brake_time": 0.05}]
    again = ExperimentConfig.from_dict(dumped)
    assert again == config and run_id(again.to_dict()) == run_id(dumped)
    assert run_id(dumped) != run_id({**dumped, "faults": []})
    result = run_experiment(config)
    states, time = result.states, result.time
    rest = time >= 0.15 - 1e-9
    assert np.all(states[rest, 3] == 0.0)
    assert np.ptp(states[rest, 1]) == 0.0
    assert np.ptp(states[time < 0.1, 1]) > 0.02  # it moved before the lock
    assert np.ptp(states[rest, 0]) > 1e-3 and np.all(np.isfinite(states))


@needs_mujoco
@pytest.mark.parametrize("urdf", [ARM2, ARM3], ids=lambda p: p.stem)
def test_mujoco_locks_as_the_analytic_arm(urdf):
    """MujocoArm and UrdfArm of the same URDF, two locks while moving, 1 s of random
    torques: the same states to 1e-9 (measured 4e-12 on arm2dof, 4e-15 on arm3dof)."""
    import mujoco

    from toolbox.models.mujoco_arm import MujocoArm

    faults = [
        LockFault(joint=1, start_time=0.1),
        LockFault(joint=0, start_time=0.4, brake_time=0.1),
    ]
    sim, model = MujocoArm(urdf, faults=faults), UrdfArm(urdf, faults=faults)
    inputs = torques(model, 70, seed=8)
    a, masks_a = run(sim, moving_start(model), inputs)
    b, masks_b = run(model, moving_start(model), inputs)
    assert np.array_equal(masks_a, masks_b) and masks_a[-1, :2].all()
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    n = model.n_u
    assert np.all(a[-30:, n : n + 2] == 0.0)
    assert mujoco.get_mjcb_control() is None  # the callback was put back
    healthy = UrdfArm(urdf)
    c, _ = run(healthy, moving_start(model), inputs)
    assert np.abs(c - b).max() > 0.1  # the lock changed the motion


def test_a_campaign_sweeps_the_locked_joint_and_its_onset(tmp_path):
    """A grid over faults.0.joint and faults.0.start_time: four runs, four ids, each a
    config that loads with its lock."""
    from toolbox.campaign import load_sweep

    (tmp_path / "base.yaml").write_text(
        "duration: 0.3\nfaults: [{type: lock, joint: 1, start_time: 0.1}]\n"
    )
    (tmp_path / "sweep.yaml").write_text(
        "base: base.yaml\ngrid: {faults.0.joint: [0, 1], faults.0.start_time: [0.05, 0.15]}\n"
    )
    runs = load_sweep(tmp_path / "sweep.yaml").runs
    assert len({run.run_id for run in runs}) == 4
    faults = {ExperimentConfig.from_dict(run.config).faults for run in runs}
    assert faults == {(LockFault(joint=j, start_time=t),) for j in (0, 1) for t in (0.05, 0.15)}
