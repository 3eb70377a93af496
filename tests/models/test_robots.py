"""The serial arms of example-robot-data and small hand-written URDFs against Pinocchio."""

import logging
from importlib import metadata

import casadi as ca
import numpy as np
import pytest

from toolbox.config import ExperimentConfig
from toolbox.config_loader import ConfigError
from toolbox.experiment import initial_state
from toolbox.models import rigid_body
from toolbox.models.urdf_arm import ROBOTS, UrdfArm, UrdfArmSettings, robot_urdf, urdf_arm

pinocchio = pytest.importorskip("pinocchio")

#: robot name or (robot, file in the same folder): every serial arm the package ships
ARMS = [*ROBOTS, "double_pendulum_simple.urdf", "double_pendulum_continuous.urdf"]


def urdf_of(name):
    if name.endswith(".urdf"):
        return robot_urdf("double_pendulum").parent / name
    return robot_urdf(name)


@pytest.fixture(scope="module")
def arms():
    """The arms, built once for the module (one RK4 sub-step: the plant's own step is
    not what these tests check)."""
    try:
        metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed (the robots extra)")
    return {name: UrdfArm(urdf_of(name), n_substeps=1) for name in ARMS}


def pinocchio_model(arm):
    """Pinocchio's model of the arm's file, its locked joints reduced away."""
    model = pinocchio.buildModelFromUrdf(str(arm.urdf))
    if arm.chain.locked:
        reference = pinocchio.neutral(model)
        for name, value in arm.chain.locked.items():
            reference[model.joints[model.getJointId(name)].idx_q] = value
        ids = [model.getJointId(name) for name in arm.chain.locked]
        model = pinocchio.buildReducedModel(model, ids, reference)
    model.gravity.linear = np.array([0.0, 0.0, -arm.gravity])
    return model


def pinocchio_q(model, q):
    """Pinocchio's configuration of joint angles (continuous joints as cos, sin)."""
    out = []
    for joint, angle in zip(list(model.joints)[1:], q):
        out.extend([np.cos(angle), np.sin(angle)] if joint.nq == 2 else [angle])
    return np.array(out)


def assert_matches_pinocchio(arm, n_states=20, seed=0):
    model = pinocchio_model(arm)
    assert tuple(model.names)[1:] == arm.joint_names  # base to tip, as Pinocchio's tree
    data = model.createData()
    rng = np.random.default_rng(seed)
    n = arm.n_joints
    worst = 0.0
    for _ in range(n_states):
        q, dq = rng.uniform(-np.pi, np.pi, n), rng.uniform(-3.0, 3.0, n)
        pq = pinocchio_q(model, q)
        mass = pinocchio.crba(model, data, pq)
        mass = np.triu(mass) + np.triu(mass, 1).T
        bias = pinocchio.rnea(model, data, pq, dq, np.zeros(n))
        coriolis = pinocchio.computeCoriolisMatrix(model, data, pq, dq)
        scale = max(1.0, np.abs(mass).max(), np.abs(bias).max())
        errors = [
            np.abs(np.asarray(arm.mass_matrix_function(q)) - mass).max(),
            np.abs(np.asarray(arm.bias_function(q, dq)).ravel() - bias).max(),
            np.abs(
                np.asarray(arm.coriolis_transpose_function(q, dq)).ravel() - coriolis.T @ dq
            ).max(),
            np.abs(
                np.asarray(arm.gravity_function(q)).ravel()
                - pinocchio.computeGeneralizedGravity(model, data, pq)
            ).max(),
        ]
        worst = max(worst, max(errors) / scale)
    assert worst <= 1e-9, f"{arm.urdf.name}: largest relative error {worst:.2e}"


@pytest.mark.parametrize("name", ARMS)
def test_every_serial_arm_of_example_robot_data_matches_pinocchio(arms, name):
    assert_matches_pinocchio(arms[name])


def test_the_robot_table(arms):
    panda = arms["panda"]
    assert panda.n_joints == 7 and set(panda.chain.locked) == {
        "panda_finger_joint1",
        "panda_finger_joint2",
    }
    # the tree's order, not the file's
    assert arms["so101"].joint_names[:3] == ("shoulder_pan", "shoulder_lift", "elbow_flex")
    assert [arms[n].n_joints for n in ("ur5", "kinova", "xarm7", "twodofs")] == [6, 6, 7, 2]
    home = UrdfArm.from_robot("panda", n_substeps=1).home
    lower, upper = panda.position_limits
    assert np.all((lower < home) & (home < upper)) and not lower[3] <= 0 <= upper[3]


def test_forward_dynamics_by_aba_equals_the_default_and_pinocchio(arms):
    panda = arms["panda"]
    chain, n = panda.chain, panda.n_joints
    q, dq, tau = (ca.SX.sym(name, n) for name in ("q", "dq", "tau"))
    aba = ca.Function("aba", [q, dq, tau], [rigid_body.aba(chain, q, dq, tau, panda.gravity)])
    model = pinocchio_model(panda)
    data = model.createData()
    rng = np.random.default_rng(2)
    for _ in range(10):
        x = rng.uniform(-2.0, 2.0, 3 * n)
        expected = pinocchio.aba(
            model, data, x[:n], x[n : 2 * n], x[2 * n :] - panda.damping * x[n : 2 * n]
        )
        default = np.asarray(
            panda.forward_dynamics_function(x[:n], x[n : 2 * n], x[2 * n :])
        ).ravel()
        by_aba = np.asarray(
            aba(x[:n], x[n : 2 * n], x[2 * n :] - panda.damping * x[n : 2 * n])
        ).ravel()
        np.testing.assert_allclose(default, expected, rtol=0, atol=1e-9 * np.abs(expected).max())
        np.testing.assert_allclose(by_aba, expected, rtol=0, atol=1e-9 * np.abs(expected).max())


@pytest.mark.parametrize("method", ["aba", "crba"])
def test_a_masked_joint_is_the_chain_with_that_joint_locked(arms, method):
    """The free-joint mask (a joint locked mid-run) equals Pinocchio's reduced model."""
    ur5 = arms["ur5"]
    chain, n, locked = ur5.chain, ur5.n_joints, 2
    q, dq, tau, free = (ca.SX.sym(name, n) for name in ("q", "dq", "tau", "free"))
    fd = ca.Function(
        "fd",
        [q, dq, tau, free],
        [rigid_body.forward_dynamics(chain, q, dq, tau, 9.81, free, method)],
    )
    full = pinocchio.buildModelFromUrdf(str(ur5.urdf))
    rng = np.random.default_rng(3)
    mask = np.ones(n)
    mask[locked] = 0.0
    for _ in range(5):
        qv, dqv, tauv = rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), rng.uniform(-20, 20, n)
        dqv[locked] = 0.0
        model = pinocchio.buildReducedModel(full, [locked + 1], qv)
        model.gravity.linear = np.array([0.0, 0.0, -9.81])
        keep = [i for i in range(n) if i != locked]
        expected = pinocchio.aba(model, model.createData(), qv[keep], dqv[keep], tauv[keep])
        ddq = np.asarray(fd(qv, dqv, tauv, mask)).ravel()
        assert ddq[locked] == 0.0
        np.testing.assert_allclose(ddq[keep], expected, rtol=0, atol=1e-9 * np.abs(expected).max())


HEAD = '<?xml version="1.0"?>\n<robot name="hand">\n'
BODY = (
    '<link name="{0}"><inertial><mass value="{1}"/><origin xyz="0.1 0.02 0.3" rpy="0.1 0.2 0.3"/>'
    '<inertia ixx="0.02" ixy="0.001" ixz="0" iyy="0.03" iyz="0.002" izz="0.01"/>'
    "</inertial></link>\n"
)
BARE = (  # no <origin> on the inertial: the link frame
    '<link name="{0}"><inertial><mass value="{1}"/>'
    '<inertia ixx="0.02" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.01"/></inertial></link>\n'
)


def joint(name, kind, parent, child, origin="", axis="0 1 0", limit=True):
    text = f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
    text += origin + (f'<axis xyz="{axis}"/>' if axis else "")
    if limit:
        text += '<limit lower="-3" upper="3" effort="50" velocity="2"/>'
    return text + "</joint>\n"


def write(tmp_path, body, name="hand.urdf"):
    path = tmp_path / name
    path.write_text(HEAD + body + "</robot>\n")
    return path


def test_hand_written_urdfs_without_origins_match_pinocchio(tmp_path):
    # no <origin> anywhere: joints at their parent's frame, inertials at their link's
    bare = "".join(BARE.format(link, 1.0 + i) for i, link in enumerate("abcd"))
    bare += joint("j1", "revolute", "a", "b", axis="0 0 1")
    bare += joint("j2", "continuous", "b", "c", axis=None, limit=False)  # axis +x by default
    bare += joint("j3", "revolute", "c", "d", axis="0 -1 0")
    assert_matches_pinocchio(UrdfArm(write(tmp_path, bare), n_substeps=1))
    # a tree: a branch with a prismatic finger and a revolute finger, locked, masses kept
    shifted = '<origin xyz="0 0.1 0.4" rpy="0.3 -0.2 0.1"/>'
    tree = "".join(BODY.format(link, 1.0 + i) for i, link in enumerate("abcdef"))
    tree += joint("j1", "revolute", "a", "b", shifted, axis="0.3 0.4 0.866")
    tree += joint("j2", "revolute", "b", "c", shifted)
    tree += joint("slide", "prismatic", "c", "d", shifted, axis="1 0 0")
    tree += joint("finger", "revolute", "c", "e", shifted)
    tree += joint("j3", "revolute", "c", "f", shifted, axis="0 0 -1")
    path = write(tmp_path, tree, "tree.urdf")
    locked = {"slide": 0.05, "finger": -0.4}
    arm = UrdfArm(path, joints=["j1", "j2", "j3"], locked=locked, n_substeps=1)
    assert arm.chain.locked == locked
    assert_matches_pinocchio(arm)
    with pytest.raises(ValueError, match=r"joints \['j1', 'j2', 'finger', 'j3'\] are not one"):
        UrdfArm(path)  # two revolute branches: name the chain
    with pytest.raises(ValueError, match=r"locked.slide: 5.0 is outside the joint's limits"):
        UrdfArm(path, joints=["j1", "j2", "j3"], locked={"slide": 5.0})
    with pytest.raises(ValueError, match="locked: 'j2' is an actuated joint"):
        UrdfArm(path, joints=["j1", "j2", "j3"], locked={"j2": 0.0})


def test_clear_errors_for_empty_and_cyclic_urdfs(tmp_path, arms):
    with pytest.raises(ValueError, match="ur3.urdf: the URDF has no <link>"):
        UrdfArm(robot_urdf("ur3").parent / "ur3.urdf")  # the package's empty file
    links = "".join(BARE.format(link, 1.0) for link in "abc")
    cycle = joint("ab", "revolute", "a", "b") + joint("bc", "revolute", "b", "c")
    cycle += joint("ca", "revolute", "c", "a")
    with pytest.raises(ValueError, match=r"joints \[.*\] form a cycle; a URDF is a tree"):
        UrdfArm(write(tmp_path, links + cycle))


def test_ignored_attributes_make_one_warning(arms, caplog):
    with caplog.at_level(logging.WARNING, logger="toolbox.models.urdf_tree"):
        UrdfArm.from_robot("panda", n_substeps=1)
    assert len(caplog.records) == 1
    message = caplog.records[0].getMessage()
    assert "dynamics@mu_coulomb (7x)" in message and "dynamics@K (7x)" in message


def test_robot_names_and_their_errors(arms, monkeypatch):
    with pytest.raises(ValueError, match="unknown robot 'pandas'; known robots: ur3, ur5"):
        UrdfArm.from_robot("pandas")
    with pytest.raises(ConfigError, match="give one of urdf .* and robot .*, got both"):
        UrdfArmSettings(urdf="arm.urdf", robot="ur5")
    with pytest.raises(ConfigError, match="plant.*urdf: give one of urdf"):
        ExperimentConfig.from_dict({"plant": {"type": "urdf"}})
    arm = urdf_arm(UrdfArmSettings(robot="twodofs"), dt=0.01, n_substeps=1)
    assert arm.urdf == arms["twodofs"].urdf

    def missing(name):
        raise metadata.PackageNotFoundError(name)

    monkeypatch.setattr(metadata, "distribution", missing)
    with pytest.raises(ValueError, match=r'not installed: pip install -e "\.\[robots\]"'):
        robot_urdf("ur5")


def test_an_initial_state_outside_the_joint_limits_is_a_config_error(arms):
    panda = arms["panda"]
    config = ExperimentConfig.from_dict({"plant": {"type": "urdf", "robot": "panda"}})
    with pytest.raises(
        ConfigError, match=r"plant.initial_state\[3\]: panda_joint4 = 0.0 is outside its limits"
    ):
        initial_state(config, panda)  # zeros by default
    home = [*UrdfArm.from_robot("panda", n_substeps=1).home, *[0.0] * 7]
    config = ExperimentConfig.from_dict(
        {"plant": {"type": "urdf", "robot": "panda", "initial_state": home}}
    )
    np.testing.assert_array_equal(initial_state(config, panda), home)
