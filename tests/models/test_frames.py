"""Forward kinematics of the plants' frames: the 2-DOF arm by hand, URDF arms against Pinocchio."""

from importlib import metadata

import casadi as ca
import numpy as np
import pytest

from toolbox.config_loader import ConfigError
from toolbox.models import Plant, RobotArm2DOF
from toolbox.models.urdf_arm import UrdfArm


class Frameless(Plant):
    state_labels = ("x", "dx")
    input_labels = ("u",)
    output_labels = ("x",)
    output_index = (0,)

    def rhs_symbolic(self, x, u):
        return ca.vertcat(x[1], u[0])


def test_the_2dof_arm_frames_are_its_point_masses_in_the_x_z_plane():
    arm = RobotArm2DOF(n_substeps=1)
    assert arm.frames == ("elbow", "tip")
    q = np.array([0.3, -1.1])
    l1, l2 = arm.params.l1, arm.params.l2
    elbow = l1 * np.array([np.sin(0.3), 0.0, -np.cos(0.3)])
    tip = elbow + l2 * np.array([np.sin(-0.8), 0.0, -np.cos(-0.8)])
    np.testing.assert_allclose(
        np.asarray(arm.frame_position("elbow")(q)).ravel(), elbow, atol=1e-15
    )
    np.testing.assert_allclose(np.asarray(arm.frame_position("tip")(q)).ravel(), tip, atol=1e-15)
    # z is up against gravity: the potential energy is m g z of the two masses
    p = arm.params
    potential = p.g * (p.m1 * elbow[2] + p.m2 * tip[2])
    assert arm.energy([*q, 0.0, 0.0]) == pytest.approx(potential, abs=1e-12)


def test_the_2dof_arm_frames_point_along_their_links():
    arm = RobotArm2DOF()
    q = np.array([0.4, -0.9])
    position, rotation = (np.asarray(v) for v in arm.frame_pose("tip")(q))
    elbow = np.asarray(arm.frame_position("elbow")(q)).ravel()
    along = (position.ravel() - elbow) / arm.params.l2
    np.testing.assert_allclose(rotation[:, 0], along, atol=1e-15)  # x: the link
    np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-15)
    assert np.linalg.det(rotation) == pytest.approx(1.0)


def test_frame_position_is_an_sx_function_of_the_joint_angles():
    fk = RobotArm2DOF(n_substeps=1).frame_position("tip")
    assert fk.name() == "frame_position" and fk.is_a("SXFunction")
    assert (fk.name_in(), fk.name_out()) == (["q"], ["p"])
    assert fk.size_in(0) == (2, 1) and fk.size_out(0) == (3, 1)


def test_an_unknown_frame_names_the_key_and_the_frames():
    with pytest.raises(ConfigError, match=r"frame: unknown frame 'hand'.*elbow, tip"):
        RobotArm2DOF(n_substeps=1).frame_position("hand")


def test_a_plant_without_frames_says_so():
    plant = Frameless(dt=0.01, n_substeps=1)
    assert plant.frames == ()
    with pytest.raises(ConfigError, match="frame: the plant Frameless has no frames"):
        plant.frame_position("tip")


@pytest.fixture(scope="module")
def robots():
    try:
        metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed (the robots extra)")
    fingers = {"panda_finger_joint1": 0.03, "panda_finger_joint2": 0.01}
    return {
        "panda": UrdfArm.from_robot("panda", locked=fingers, n_substeps=1),
        "ur5": UrdfArm.from_robot("ur5", n_substeps=1),
    }


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_every_link_matches_pinocchio_at_random_postures(robots, name):
    pinocchio = pytest.importorskip("pinocchio")
    arm = robots[name]
    model = pinocchio.buildModelFromUrdf(str(arm.urdf))
    data = model.createData()
    assert set(arm.frames) == {f.name for f in model.frames if f.type == pinocchio.BODY}
    fk = {frame: arm.frame_position(frame) for frame in arm.frames}
    pose = {frame: arm.frame_pose(frame) for frame in arm.frames}
    rng = np.random.default_rng(3)
    worst = worst_rotation = 0.0
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, arm.n_joints)
        full = pinocchio.neutral(model)
        for joint, value in [*zip(arm.joint_names, q), *arm.chain.locked.items()]:
            full[model.joints[model.getJointId(joint)].idx_q] = value
        pinocchio.framesForwardKinematics(model, data, full)
        for frame in arm.frames:
            placement = data.oMf[model.getFrameId(frame, pinocchio.BODY)]
            worst = max(
                worst, np.abs(np.asarray(fk[frame](q)).ravel() - placement.translation).max()
            )
            position, rotation = (np.asarray(v) for v in pose[frame](q))
            assert np.array_equal(position.ravel(), np.asarray(fk[frame](q)).ravel())
            worst_rotation = max(worst_rotation, np.abs(rotation - placement.rotation).max())
    assert worst < 1e-10 and worst_rotation < 1e-10


def test_the_panda_tool_centre_point_is_beyond_the_last_joint(robots):
    """panda_hand_tcp hangs from the flange by fixed joints: 0.107 m + 0.1034 m along
    link 7's z axis, whatever the last joint's angle."""
    arm = robots["panda"]
    assert "panda_hand_tcp" in arm.frames
    q = arm.home.copy()
    tcp, flange = arm.frame_position("panda_hand_tcp"), arm.frame_position("panda_link7")
    for angle in (0.0, 1.0):
        q[6] = angle
        distance = np.linalg.norm(np.asarray(tcp(q)).ravel() - np.asarray(flange(q)).ravel())
        assert distance == pytest.approx(0.107 + 0.1034, abs=1e-12)
