from dataclasses import FrozenInstanceError
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from toolbox.controllers import NMPC, NMPCSettings, Sqp, SqpSettings
from toolbox.experiment import Rig, run_closed_loop
from toolbox.models import ActuatorFault, RobotArm2DOF
from toolbox.models.urdf_arm import UrdfArm, UrdfArmSettings, urdf_arm
from toolbox.predictors import AnalyticPredictor
from toolbox.references import StepReference

ROBOTS = Path(__file__).resolve().parents[2] / "examples" / "robots"
ARM2 = ROBOTS / "arm2dof.urdf"
ARM3 = ROBOTS / "arm3dof.urdf"


@pytest.fixture(scope="module")
def arm2():
    return UrdfArm(ARM2)


@pytest.fixture(scope="module")
def arm3():
    return UrdfArm(ARM3)


def random_states(arm, rng, n_samples):
    n = arm.n_joints
    for _ in range(n_samples):
        q = rng.uniform(-np.pi, np.pi, n)
        dq = rng.uniform(-5.0, 5.0, n)
        tau = rng.uniform(-1.0, 1.0, n) * arm.effort_limits
        yield q, dq, tau


def test_arm2dof_urdf_equals_the_hand_written_paper_arm(arm2):
    reference = RobotArm2DOF()
    rng = np.random.default_rng(0)
    for q, dq, tau in random_states(arm2, rng, 200):
        x = np.concatenate([q, dq])
        np.testing.assert_allclose(arm2.rhs(x, tau), reference.rhs(x, tau), rtol=0, atol=1e-9)
    q = rng.uniform(-np.pi, np.pi, 2)
    np.testing.assert_allclose(
        np.asarray(ca.evalf(arm2.mass_matrix(ca.DM(q)))),
        np.asarray(ca.evalf(reference.mass_matrix(q[1]))),
        atol=1e-12,
    )
    # SPEC section 1's holding torques
    np.testing.assert_allclose(
        arm2.holding_torque(np.deg2rad([60, 0])), (38.2307, 12.7436), atol=1e-4
    )
    np.testing.assert_allclose(
        arm2.holding_torque(np.deg2rad([45, -45])), (20.8102, 0.0), atol=1e-4
    )


def test_gravity_is_the_configured_one(arm2):
    other = UrdfArm(ARM2, gravity=9.80665)
    q = np.deg2rad([60.0, 0.0])
    np.testing.assert_allclose(other.holding_torque(q), arm2.holding_torque(q) * 9.80665 / 9.81)


@pytest.mark.parametrize("name", ["arm2", "arm3"])
def test_accelerations_match_pinocchio(name, request):
    import pinocchio

    arm = request.getfixturevalue(name)
    urdf = arm.urdf
    model = pinocchio.buildModelFromUrdf(str(urdf))
    assert tuple(model.names)[1:] == arm.joint_names
    model.gravity.linear = np.array([0.0, 0.0, -arm.gravity])
    data = model.createData()
    rng = np.random.default_rng(1)
    n = arm.n_joints
    for q, dq, tau in random_states(arm, rng, 100):
        expected = pinocchio.aba(model, data, q, dq, tau - arm.damping * dq)
        ddq = arm.rhs(np.concatenate([q, dq]), tau)[n:]
        assert np.max(np.abs(ddq - expected)) <= 1e-9 * np.max(np.abs(expected))


def test_limits_damping_and_labels_come_from_the_urdf(arm3):
    assert arm3.joint_names == ("base_yaw", "shoulder", "elbow")
    assert arm3.state_labels == (
        "base_yaw",
        "shoulder",
        "elbow",
        "dbase_yaw",
        "dshoulder",
        "delbow",
    )
    assert arm3.input_labels == ("tau_base_yaw", "tau_shoulder", "tau_elbow")
    assert arm3.output_index == (0, 1, 2) and arm3.n_x == 6 and arm3.n_u == 3
    lo, hi = arm3.input_limits
    np.testing.assert_array_equal(hi, [40.0, 80.0, 30.0])
    np.testing.assert_array_equal(lo, [-40.0, -80.0, -30.0])
    np.testing.assert_array_equal(arm3.damping, [2.0, 3.0, 2.0])
    np.testing.assert_array_equal(arm3.position_limits[0], [-3.1416, -3.5, -2.6])
    np.testing.assert_array_equal(arm3.position_limits[1], [3.1416, 3.5, 2.6])
    np.testing.assert_array_equal(arm3.velocity_limits, [3.0, 3.0, 3.0])
    # the efforts hold the arm 60 deg from upright with margin
    hold = arm3.holding_torque(np.deg2rad([0.0, 60.0, 0.0]))
    assert np.all(np.abs(hold) < 0.5 * hi)
    assert abs(hold[1]) > 20.0  # and gravity does act on the shoulder


def test_viscous_friction_argument_overrides_the_urdf_damping(arm2):
    frictionless = UrdfArm(ARM2, viscous_friction=(0.0, 0.0))
    x = np.array([0.3, -0.2, 1.0, -2.0])
    dx = frictionless.rhs(x, np.zeros(2)) - arm2.rhs(x, np.zeros(2))
    m = np.asarray(ca.evalf(arm2.mass_matrix(ca.DM(x[:2]))))
    np.testing.assert_allclose(m @ dx[2:], 5.0 * x[2:], atol=1e-12)
    with pytest.raises(ValueError, match="viscous_friction needs 2 values"):
        UrdfArm(ARM2, viscous_friction=(1.0,))


def test_subset_of_joints_locks_the_others_at_zero(arm3):
    two = UrdfArm(ARM3, joints=["shoulder", "elbow"])
    three = arm3
    assert two.joint_names == ("shoulder", "elbow") and two.n_x == 4
    q, dq = np.array([0.0, 0.4, -0.3]), np.array([0.0, 1.0, 0.5])
    m3, h3 = np.asarray(three.mass_matrix_function(q)), np.asarray(three.bias_function(q, dq))
    m2 = np.asarray(two.mass_matrix_function(q[1:]))
    h2 = np.asarray(two.bias_function(q[1:], dq[1:]))
    # the yaw locked at 0 and at rest: the pitch block of the 3-joint dynamics
    np.testing.assert_allclose(m2, m3[1:, 1:], atol=1e-12)
    np.testing.assert_allclose(h2, h3[1:], atol=1e-12)
    assert abs(m3[0, 2]) > 1e-3  # the yaw does couple with the pitch joints when free


URDF_HEAD = '<?xml version="1.0"?>\n<robot name="bad">\n'
LINK = '<link name="{0}"><inertial><mass value="1"/>' + (
    '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>\n'
)
JOINT = (
    '<joint name="{0}" type="{1}"><parent link="{2}"/><child link="{3}"/>'
    '<axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="10" velocity="1"/></joint>\n'
)


def write_urdf(tmp_path, links, joints):
    body = "".join(LINK.format(name) for name in links)
    body += "".join(JOINT.format(*joint) for joint in joints)
    path = tmp_path / "bad.urdf"
    path.write_text(URDF_HEAD + body + "</robot>\n")
    return path


def test_clear_errors_for_bad_files_and_joints(tmp_path):
    with pytest.raises(ValueError, match="URDF file not found: .*missing.urdf"):
        UrdfArm(tmp_path / "missing.urdf")
    (tmp_path / "broken.urdf").write_text("<robot><link></robot>")
    with pytest.raises(ValueError, match="broken.urdf: not valid XML"):
        UrdfArm(tmp_path / "broken.urdf")
    with pytest.raises(
        ValueError, match=r"no joint named 'wrist'; its movable joints: \['base_yaw'"
    ):
        UrdfArm(ARM3, joints=["shoulder", "wrist"])
    with pytest.raises(ValueError, match="not one serial chain listed from base to tip"):
        UrdfArm(ARM3, joints=["elbow", "shoulder"])
    with pytest.raises(ValueError, match="joint 'tool_mount' is fixed"):
        UrdfArm(ARM3, joints=["shoulder", "tool_mount"])
    slider = write_urdf(tmp_path, ["a", "b"], [("slide", "prismatic", "a", "b")])
    with pytest.raises(ValueError, match="bad.urdf: joint 'slide' is prismatic"):
        UrdfArm(slider, joints=["slide"])
    with pytest.raises(ValueError, match="bad.urdf: no revolute joint to actuate"):
        UrdfArm(slider)
    floating = write_urdf(tmp_path, ["a", "b"], [("free", "floating", "a", "b")])
    with pytest.raises(ValueError, match="joint 'free' is floating: UrdfArm needs a fixed-base"):
        UrdfArm(floating)
    detached = write_urdf(tmp_path, ["a", "b", "c"], [("hinge", "revolute", "a", "b")])
    with pytest.raises(ValueError, match=r"links \['a', 'c'\] have no parent joint"):
        UrdfArm(detached)
    branches = write_urdf(
        tmp_path,
        ["a", "b", "c"],
        [("left", "revolute", "a", "b"), ("right", "revolute", "a", "c")],
    )
    with pytest.raises(ValueError, match=r"joints \['left', 'right'\] are not one serial chain"):
        UrdfArm(branches)


def test_faults_scale_the_torque_as_on_the_paper_arm(arm3):
    healthy = arm3
    faulty = UrdfArm(ARM3, faults=[ActuatorFault(2, 0.5, 0.015)])
    x0 = np.array([0.1, 2.8, 0.2, 0.0, 0.0, 0.0])
    healthy.reset(x0)
    faulty.reset(x0)
    tau = np.array([5.0, 10.0, 8.0])
    np.testing.assert_array_equal(faulty.step(tau), healthy.step(tau))  # before the fault
    np.testing.assert_array_equal(faulty.actuator_gains(), [1.0, 1.0, 0.5])
    np.testing.assert_allclose(faulty.step(tau), healthy.step(tau * [1.0, 1.0, 0.5]), atol=1e-14)
    with pytest.raises(ValueError, match=r"faults\[0\].actuator: the plant has 3 inputs"):
        UrdfArm(ARM3, faults=[ActuatorFault(3, 0.5, 0.0)])


def free_motion(arm, x0, seconds):
    arm.reset(np.asarray(x0, dtype=float))
    states = [arm.step(np.zeros(arm.n_u)) for _ in range(int(round(seconds / arm.dt)))]
    return np.array(states)


def test_upright_arm_is_open_loop_unstable_and_hanging_arm_is_stable(arm3):
    upright = free_motion(arm3, [0.0, 0.01, -0.01, 0.0, 0.0, 0.0], 1.5)
    assert np.max(np.abs(upright[:, 1])) > 0.5  # 0.01 rad grew to tens of degrees
    hanging = free_motion(arm3, [0.0, np.pi + 0.1, -0.1, 0.0, 0.0, 0.0], 6.0)
    assert np.max(np.abs(hanging[:, :3] - [0.0, np.pi, 0.0])) < 0.15
    # its swing dies out (to < 3 % in 5 s) where gravity holds it (the tool's offset
    # tilts the elbow by 1.5 deg)
    speed = np.abs(hanging[:, 3:])
    assert np.max(speed[-50:]) < 0.03 * np.max(speed[:50])
    assert np.max(np.abs(arm3.holding_torque(hanging[-1, :3]))) < 0.02


def test_nmpc_moves_the_hanging_3dof_arm_toward_a_step(arm3):
    lo, hi = arm3.input_limits
    settings = NMPCSettings(
        horizon=10,
        control_horizon=3,
        move_weights=(0.01, 0.01, 0.01),
        tracking_weights=(1.0, 1.0, 1.0),
        change_weights=(900.0, 900.0, 900.0),
        torque_min=tuple(lo),
        torque_max=tuple(hi),
        move_max=(20.0, 20.0, 20.0),
    )
    nmpc = NMPC(
        AnalyticPredictor(arm3),
        Sqp(SqpSettings(compile=False)),
        settings,
        output_index=arm3.output_index,
    )
    reference = StepReference(
        times=(0.0,), angles_deg=((10.0, 160.0, -20.0),), initial_deg=(0.0, 180.0, 0.0)
    )
    x0 = np.array([0.0, np.pi, 0.0, 0.0, 0.0, 0.0])
    result = run_closed_loop(Rig(arm3, nmpc, reference, x0=x0), 0.5)
    error = np.abs(np.rad2deg(result.states[:, :3]) - [10.0, 160.0, -20.0])
    assert np.all(error[-1] < 0.2 * error[0])
    assert np.all(np.abs(result.inputs) <= hi + 1e-9)


def test_settings_and_factory_resolve_a_relative_path():
    settings = UrdfArmSettings(urdf="arm2dof.urdf", joints=("shoulder", "elbow"))
    with pytest.raises(FrozenInstanceError):
        settings.gravity = 1.0
    arm = urdf_arm(
        settings, dt=0.01, faults=(ActuatorFault(0, 0.5, 8.0),), n_substeps=5, base_dir=ROBOTS
    )
    assert arm.urdf == ARM2 and arm.dt == 0.01 and arm.n_substeps == 5
    assert arm.faults == (ActuatorFault(0, 0.5, 8.0),)
    with pytest.raises(ValueError, match="URDF file not found"):
        urdf_arm(settings, dt=0.01, base_dir=ROBOTS.parent)
