"""Fixed-base serial arm read from a URDF file, with recursive rigid-body dynamics."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import casadi as ca
import numpy as np

from toolbox.config_loader import ConfigError, resolve_path
from toolbox.models import rigid_body
from toolbox.models.base import Plant
from toolbox.models.faults import ActuatorFault
from toolbox.models.serial_chain import serial_chain
from toolbox.models.urdf_tree import REVOLUTE, read_urdf

#: robot name -> (URDF file inside example-robot-data's ``robots`` folder, a posture
#: inside the joint limits in rad, or None for zeros)
ROBOTS = {
    "ur3": ("ur_description/urdf/ur3_robot.urdf", None),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", None),
    "ur10": ("ur_description/urdf/ur10_robot.urdf", None),
    "panda": (
        "panda_description/urdf/panda.urdf",
        (0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4),
    ),
    "kinova": ("kinova_description/robots/kinova.urdf", None),
    "xarm7": ("xarm_description/urdf/xarm7.urdf", None),
    "z1": ("z1_description/urdf/z1.urdf", None),
    "so100": ("so_arm_description/urdf/so100.urdf", None),
    "so101": ("so_arm_description/urdf/so101.urdf", None),
    "double_pendulum": ("double_pendulum_description/urdf/double_pendulum.urdf", None),
    "twodofs": ("asr_twodof_description/urdf/TwoDofs.urdf", None),
}


def robot_urdf(name: str) -> Path:
    """The URDF file of a robot of ``example-robot-data`` (the ``robots`` extra).

    Raises
    ------
    ValueError
        For an unknown name (listing the known ones) or a missing package (with the
        command that installs it).
    """
    if name not in ROBOTS:
        raise ValueError(f"unknown robot {name!r}; known robots: {', '.join(ROBOTS)}")
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise ValueError(
            f"robot {name!r} comes from the package example-robot-data, which is not "
            'installed: pip install -e ".[robots]" (or pip install example-robot-data)'
        ) from None
    base = Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))
    path = base / ROBOTS[name][0]
    if not path.is_file():
        raise ValueError(f"robot {name!r}: {path} not found in example-robot-data {dist.version}")
    return path


class UrdfArm(Plant):
    """Fixed-base serial arm ``M(q) ddq + h(q, dq) + D dq = g_act * tau`` from a URDF.

    State ``[q (n), dq (n)]`` (rad, rad/s) in the order of ``joints``; input: the joint
    torques (n,) in N m; outputs: the joint angles. The dynamics are Featherstone's
    recursive algorithms over the URDF's tree (:mod:`toolbox.models.rigid_body`
    on the chain of :mod:`toolbox.models.serial_chain`), the
    root link fixed at the world origin and gravity along its -z axis. Every joint that
    is not actuated (gripper fingers, prismatic joints, other branches) is locked at
    ``locked[name]`` (0 by default), its links' masses kept.

    Every link of the URDF is a frame (:attr:`frames`, :meth:`frame_position`), those
    beyond the last actuated joint too (a tool centre point hanging from the hand by a
    fixed joint), in the root link's frame; locked joints stay at their positions.

    Parameters
    ----------
    urdf : str or Path
        The URDF file.
    joints : sequence of str, optional
        Actuated joints from base to tip; by default every revolute (or continuous)
        joint, in the tree's order, which must form one serial chain.
    locked : mapping of str to float, optional
        Positions (rad, or m for a prismatic joint) of joints that are not actuated.
    gravity : float
        Gravity in m/s^2 along -z.
    viscous_friction : sequence of float, optional
        D per joint in N m s/rad; the URDF's ``<dynamics damping>`` by default.
    dt : float
        Sampling period in s.
    faults : sequence of ActuatorFault
        Actuator faults the plant applies.
    n_substeps : int
        RK4 sub-steps per sample.

    Attributes
    ----------
    urdf : Path
        The resolved file.
    tree : toolbox.models.urdf_tree.UrdfTree
        The file's kinematic tree.
    frames : tuple of str
        Every link of the tree, in file order.
    joint_names : tuple of str
        The actuated joints.
    chain : toolbox.models.serial_chain.SerialChain
        The locked model the dynamics are built on (``chain.locked``: every joint that
        is not actuated and its position).
    damping : ndarray (n,)
        Viscous friction per joint, N m s/rad.
    effort_limits, velocity_limits : ndarray (n,)
        From ``<limit effort>`` (N m) and ``<limit velocity>`` (rad/s); inf if absent.
    position_limits : tuple of ndarray (n,)
        (lower, upper) joint limits in rad from ``<limit>``; an initial state from a
        config must lie inside them; not enforced by the plant (the NMPC's
        ``joint_limits: urdf`` keeps them).
    home : ndarray (n,)
        A posture inside the limits, rad: zeros, or the robot's own for
        :meth:`from_robot` (the Panda's zero posture is outside joint 4's range).
    mass_matrix_function : casadi.Function
        ``(q) -> M (n, n)``, kg m^2.
    bias_function : casadi.Function
        ``(q, dq) -> h (n,)``, N m: Coriolis, centrifugal and gravity torques, ``C dq + g``
        (friction not included).
    gravity_function : casadi.Function
        ``(q) -> g (n,)``, N m.
    coriolis_transpose_function : casadi.Function
        ``(q, dq) -> C(q, dq)^T dq (n,)``, N m, with the C for which ``dM/dt - 2 C`` is
        skew (the generalized-momentum observer's term).
    friction_function : casadi.Function
        ``(dq) -> D dq (n,)``, N m.
    forward_dynamics_function : casadi.Function
        ``(q, dq, tau) -> ddq (n,)``, rad/s^2, friction included.
    """

    def __init__(
        self,
        urdf: str | Path,
        joints: Sequence[str] | None = None,
        locked: Mapping[str, float] | None = None,
        gravity: float = 9.81,
        viscous_friction: Sequence[float] | None = None,
        dt: float = 0.015,
        faults: Sequence[ActuatorFault] = (),
        n_substeps: int = 20,
    ):
        self.urdf = Path(urdf).expanduser().resolve()
        self.tree = tree = read_urdf(self.urdf)
        self.frames = tuple(tree.links)
        self.chain = serial_chain(tree, joints, locked)
        self.joint_names = self.chain.joint_names
        chain = [tree.joints[name] for name in self.joint_names]
        n = len(chain)
        if not np.isfinite(gravity):
            raise ValueError(f"gravity must be a finite number in m/s^2, got {gravity!r}")
        self.gravity = float(gravity)
        if viscous_friction is None:
            self.damping = np.array([j.damping for j in chain])
        else:
            self.damping = np.asarray(viscous_friction, dtype=float).ravel()
            if self.damping.shape != (n,) or not np.all(self.damping >= 0):
                raise ValueError(
                    f"viscous_friction needs {n} values >= 0 (one per joint of "
                    f"{list(self.joint_names)}), got {list(viscous_friction)}"
                )
        self.effort_limits = np.array([j.effort for j in chain])
        self.velocity_limits = np.array([j.velocity for j in chain])
        self.position_limits = (
            np.array([j.lower for j in chain]),
            np.array([j.upper for j in chain]),
        )
        self.home = np.zeros(n)
        self.state_labels = self.joint_names + tuple(f"d{name}" for name in self.joint_names)
        self.state_units = ("rad",) * n + ("rad/s",) * n
        self.input_labels = tuple(f"tau_{name}" for name in self.joint_names)
        self.input_units = ("N m",) * n
        self.output_labels = self.joint_names
        self.output_index = tuple(range(n))
        self._build_functions()
        super().__init__(dt=dt, faults=faults, n_substeps=n_substeps)

    @classmethod
    def from_robot(cls, name: str, **options) -> UrdfArm:
        """The arm of a robot of example-robot-data (:data:`ROBOTS`, the ``robots`` extra).

        ``options`` are the constructor's; ``home`` is the robot's posture inside its
        limits.
        """
        arm = cls(robot_urdf(name), **options)
        posture = ROBOTS[name][1]
        if posture is not None and options.get("joints") is None:
            arm.home = np.array(posture, dtype=float)
        return arm

    def _build_functions(self) -> None:
        n, chain, gravity = self.n_joints, self.chain, self.gravity
        q, dq, tau = ca.SX.sym("q", n), ca.SX.sym("dq", n), ca.SX.sym("tau", n)
        zeros = ca.DM.zeros(n)
        friction = ca.DM(self.damping) * dq
        mass = rigid_body.crba(chain, q)
        bias = rigid_body.rnea(chain, q, dq, zeros, gravity)
        gravity_torque = rigid_body.rnea(chain, q, zeros, zeros, gravity)
        # C^T dq = dM/dt dq - C dq, with dM/dt dq the directional derivative of M dq
        momentum_rate = ca.jtimes(ca.mtimes(mass, dq), q, dq)
        self.mass_matrix_function = ca.Function("M", [q], [mass], ["q"], ["M"])
        self.bias_function = ca.Function("h", [q, dq], [bias], ["q", "dq"], ["h"])
        self.gravity_function = ca.Function("g", [q], [gravity_torque], ["q"], ["g"])
        self.coriolis_transpose_function = ca.Function(
            "coriolis_transpose",
            [q, dq],
            [momentum_rate - (bias - gravity_torque)],
            ["q", "dq"],
            ["CT_dq"],
        )
        self.friction_function = ca.Function("friction", [dq], [friction], ["dq"], ["tau_f"])
        self.forward_dynamics_function = ca.Function(
            "forward_dynamics",
            [q, dq, tau],
            [rigid_body.forward_dynamics(chain, q, dq, tau - friction, gravity)],
            ["q", "dq", "tau"],
            ["ddq"],
        )

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def input_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Torque bounds (lo (n_u,), hi (n_u,)) in N m, from the URDF's ``<limit effort>``."""
        return -self.effort_limits, self.effort_limits.copy()

    @property
    def state_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) of the state (n_x,): the joint limits, rates unbounded."""
        unbounded = np.full(self.n_joints, np.inf)
        lower, upper = self.position_limits
        return np.concatenate([lower, -unbounded]), np.concatenate([upper, unbounded])

    def mass_matrix(self, q):
        """Joint-space inertia matrix M(q), (n, n) CasADi expression, kg m^2."""
        return self.mass_matrix_function(q)

    def bias_torques(self, x):
        """h(q, dq) + D dq: Coriolis, centrifugal, gravity and friction torques, (n,) N m."""
        n = self.n_joints
        q, dq = x[:n], x[n:]
        return self.bias_function(q, dq) + self.friction_function(dq)

    def rigid_body_terms(self) -> tuple[ca.Function, ca.Function]:
        """``mass(q)`` (n, n) and ``bias(x)`` (n,): adam's M and bias forces plus D dq."""
        n = self.n_joints
        q, x = ca.SX.sym("q", n), ca.SX.sym("x", 2 * n)
        return (
            ca.Function("mass", [q], [self.mass_matrix(q)], ["q"], ["M"]),
            ca.Function("bias", [x], [self.bias_torques(x)], ["x"], ["n"]),
        )

    def rhs_symbolic(self, x, u):
        n = self.n_joints
        q, dq = x[:n], x[n:]
        return ca.vertcat(dq, self.forward_dynamics_function(q, dq, u))

    def _frame_pose(self, frame: str, q):
        angles = dict(zip(self.joint_names, ca.vertsplit(q)))
        pose = ca.SX.eye(4)
        for joint in self.tree.joints_to(frame):
            value = angles.get(joint.name, self.chain.locked.get(joint.name, 0.0))
            pose = ca.mtimes([pose, ca.DM(joint.origin), _joint_motion(joint, value)])
        return pose[:3, 3], pose[:3, :3]

    def holding_torque(self, q) -> np.ndarray:
        """Torques (N m), shape (n,), that hold the arm still at the joint angles q (rad)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n_joints,):
            raise ValueError(f"q must have shape ({self.n_joints},), got {q.shape}")
        return np.asarray(self.gravity_function(q)).ravel()

    def __repr__(self) -> str:
        return (
            f"UrdfArm({str(self.urdf)!r}, joints={list(self.joint_names)}, "
            f"gravity={self.gravity}, dt={self.dt}, faults={list(self.faults)})"
        )


def _joint_motion(joint, value):
    """Pose (4, 4) of a joint's child frame in its joint frame at position ``value`` (rad or
    m; a number or a CasADi expression), as a CasADi matrix."""
    pose = ca.SX.eye(4)
    axis = ca.DM(joint.axis)
    if joint.type in REVOLUTE:
        k = ca.skew(axis)
        pose[:3, :3] = ca.DM.eye(3) + ca.sin(value) * k + (1 - ca.cos(value)) * ca.mtimes(k, k)
    elif joint.type == "prismatic":
        pose[:3, 3] = axis * value
    return pose


@dataclass(frozen=True)
class UrdfArmSettings:
    """Config of a URDF plant (``plant: {type: urdf, urdf: PATH, ...}`` or ``robot: NAME``).

    Attributes
    ----------
    urdf : str, optional
        URDF file, relative to the config file's folder unless absolute.
    robot : str, optional
        Instead of ``urdf``: a robot of example-robot-data (``ur5``, ``panda``, ...;
        :data:`ROBOTS`), installed by the ``robots`` extra.
    joints : tuple of str, optional
        Actuated joints from base to tip; every revolute joint by default.
    locked : dict of str to float, optional
        Positions (rad or m) of the joints that are not actuated; 0 by default.
    gravity : float
        m/s^2 along -z.
    viscous_friction : tuple of float, optional
        N m s/rad per joint; the URDF's damping by default.
    """

    urdf: str | None = None
    robot: str | None = None
    joints: tuple[str, ...] | None = None
    locked: dict[str, float] | None = None
    gravity: float = 9.81
    viscous_friction: tuple[float, ...] | None = None

    def __post_init__(self):
        if (self.urdf is None) == (self.robot is None):
            given = "both" if self.urdf is not None else "neither"
            raise ConfigError("urdf", f"give one of urdf (a file) and robot (a name), got {given}")

    def build(self, ctx) -> UrdfArm:
        """Plant ``urdf``: :func:`urdf_arm` with the context's dt, faults, sub-steps, folder."""
        return urdf_arm(self, ctx.dt, ctx.faults, ctx.n_substeps, ctx.base_dir)


def urdf_arm(
    settings: UrdfArmSettings,
    dt: float,
    faults: Sequence[ActuatorFault] = (),
    n_substeps: int = 20,
    base_dir: str | Path | None = None,
) -> UrdfArm:
    """Registry factory: the :class:`UrdfArm` of ``settings``.

    A relative ``settings.urdf`` is taken from ``base_dir`` (the config file's folder).
    """
    options = {
        "joints": settings.joints,
        "locked": settings.locked,
        "gravity": settings.gravity,
        "viscous_friction": settings.viscous_friction,
        "dt": dt,
        "faults": faults,
        "n_substeps": n_substeps,
    }
    if settings.robot is not None:
        try:
            return UrdfArm.from_robot(settings.robot, **options)
        except ValueError as error:
            if settings.robot not in ROBOTS or "not installed" in str(error):
                raise ConfigError("robot", str(error)) from None
            raise
    return UrdfArm(resolve_path(settings.urdf, base_dir), **options)
