"""Fixed-base serial arm read from a URDF file, rigid-body dynamics from adam-robotics."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from toolbox.config_loader import resolve_path
from toolbox.models.base import Plant
from toolbox.models.faults import ActuatorFault
from toolbox.registry import Entry

_REVOLUTE = ("revolute", "continuous")


@dataclass(frozen=True)
class UrdfJoint:
    """What the URDF says about one joint.

    Attributes
    ----------
    name, type, parent, child : str
        Joint name, URDF joint type and the parent and child link names.
    lower, upper : float
        Position limits in rad (-inf/+inf when the URDF gives none).
    effort : float
        Torque limit in N m (inf when the URDF gives none).
    velocity : float
        Velocity limit in rad/s (inf when the URDF gives none).
    damping : float
        Viscous friction in N m s/rad (0 when the URDF gives none).
    """

    name: str
    type: str
    parent: str
    child: str
    lower: float = -np.inf
    upper: float = np.inf
    effort: float = np.inf
    velocity: float = np.inf
    damping: float = 0.0


def read_urdf_joints(path: Path) -> dict[str, UrdfJoint]:
    """Parse the joints of a URDF file and check that its links form one fixed-base tree.

    Raises
    ------
    ValueError
        Naming the file, for a missing or malformed file, a floating or planar joint,
        or links that are not connected to one root.
    """
    if not path.is_file():
        raise ValueError(f"URDF file not found: {path}")
    try:
        robot = ET.parse(path).getroot()
    except ET.ParseError as error:
        raise ValueError(f"{path}: not valid XML ({error})") from None
    if robot.tag != "robot":
        raise ValueError(f"{path}: the root element is <{robot.tag}>, a URDF needs <robot>")
    joints = {}
    for element in robot.findall("joint"):
        joint = _parse_joint(path, element)
        if joint.type in ("floating", "planar"):
            raise ValueError(
                f"{path}: joint {joint.name!r} is {joint.type}: UrdfArm needs a fixed-base "
                "serial chain (revolute joints from a fixed root link)"
            )
        joints[joint.name] = joint
    links = [link.get("name") for link in robot.findall("link")]
    children = [joint.child for joint in joints.values()]
    roots = [link for link in links if link not in children]
    if len(roots) != 1:
        raise ValueError(
            f"{path}: links {roots} have no parent joint; UrdfArm needs one fixed root link "
            "(a link not attached to the base would float)"
        )
    return joints


def _parse_joint(path: Path, element) -> UrdfJoint:
    name = element.get("name")
    parent, child = element.find("parent"), element.find("child")
    if name is None or parent is None or child is None:
        raise ValueError(f"{path}: a <joint> needs a name, a <parent> and a <child>")
    fields = {}
    limit = element.find("limit")
    if limit is not None:
        for key in ("lower", "upper", "effort", "velocity"):
            if limit.get(key) is not None:
                fields[key] = _number(path, name, f"limit {key}", limit.get(key))
    dynamics = element.find("dynamics")
    if dynamics is not None and dynamics.get("damping") is not None:
        fields["damping"] = _number(path, name, "dynamics damping", dynamics.get("damping"))
    return UrdfJoint(name, element.get("type"), parent.get("link"), child.get("link"), **fields)


def _number(path: Path, joint: str, key: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"{path}: joint {joint!r}: {key} is not a number: {text!r}") from None


def serial_chain(path: Path, joints: dict[str, UrdfJoint], names: Sequence[str] | None):
    """The actuated joints, base to tip, checked to be revolute and on one serial chain.

    ``names=None`` takes every non-fixed joint of the file, in file order.
    """
    movable = [j.name for j in joints.values() if j.type != "fixed"]
    names = list(movable if names is None else names)
    if not names:
        raise ValueError(f"{path}: no movable joint to actuate")
    for name in names:
        if name not in joints:
            raise ValueError(f"{path}: no joint named {name!r}; its movable joints: {movable}")
        if joints[name].type not in _REVOLUTE:
            raise ValueError(
                f"{path}: joint {name!r} is {joints[name].type}; UrdfArm actuates revolute "
                "(or continuous) joints only"
            )
    if len(set(names)) != len(names):
        raise ValueError(f"{path}: joints {names} name a joint twice")
    by_child = {j.child: j for j in joints.values()}
    path_to_root = []  # joint names from the last joint's child up to the root
    link = joints[names[-1]].child
    while link in by_child:
        path_to_root.append(by_child[link].name)
        link = by_child[link].parent
    along = [name for name in reversed(path_to_root) if name in names]
    if along != names:
        raise ValueError(
            f"{path}: joints {names} are not one serial chain listed from base to tip "
            f"(the chain to {names[-1]!r} holds {list(reversed(path_to_root))})"
        )
    return names


class UrdfArm(Plant):
    """Fixed-base serial arm ``M(q) ddq + h(q, dq) + D dq = g_act * tau`` from a URDF.

    State ``[q (n), dq (n)]`` (rad, rad/s) in the order of ``joints``; input: the joint
    torques (n,) in N m; outputs: the joint angles. ``M`` and ``h`` (Coriolis,
    centrifugal and gravity torques) come from adam-robotics' CasADi backend with the
    root link fixed at the world origin and gravity along its -z axis. Movable joints
    that are not in ``joints`` are locked at 0.

    Parameters
    ----------
    urdf : str or Path
        The URDF file.
    joints : sequence of str, optional
        Actuated joints from base to tip; every non-fixed joint of the file by default.
    gravity : float
        Gravity in m/s^2 along -z (adam's default is 9.80665; the paper's arm uses 9.81).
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
    joint_names : tuple of str
        The actuated joints.
    damping : ndarray (n,)
        Viscous friction per joint, N m s/rad.
    effort_limits, velocity_limits : ndarray (n,)
        From ``<limit effort>`` (N m) and ``<limit velocity>`` (rad/s); inf if absent.
    position_limits : tuple of ndarray (n,)
        (lower, upper) joint limits in rad from ``<limit>``; recorded, not enforced.
    """

    def __init__(
        self,
        urdf: str | Path,
        joints: Sequence[str] | None = None,
        gravity: float = 9.81,
        viscous_friction: Sequence[float] | None = None,
        dt: float = 0.015,
        faults: Sequence[ActuatorFault] = (),
        n_substeps: int = 20,
    ):
        self.urdf = Path(urdf).expanduser().resolve()
        table = read_urdf_joints(self.urdf)
        self.joint_names = tuple(serial_chain(self.urdf, table, joints))
        chain = [table[name] for name in self.joint_names]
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
        self.state_labels = self.joint_names + tuple(f"d{name}" for name in self.joint_names)
        self.state_units = ("rad",) * n + ("rad/s",) * n
        self.input_labels = tuple(f"tau_{name}" for name in self.joint_names)
        self.input_units = ("N m",) * n
        self.output_labels = self.joint_names
        self.output_index = tuple(range(n))
        self.dynamics_function = _rigid_body_dynamics(self.urdf, self.joint_names, self.gravity)
        super().__init__(dt=dt, faults=faults, n_substeps=n_substeps)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def input_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Torque bounds (lo (n_u,), hi (n_u,)) in N m, from the URDF's ``<limit effort>``."""
        return -self.effort_limits, self.effort_limits.copy()

    def mass_matrix(self, q):
        """Joint-space inertia matrix M(q), (n, n) CasADi expression, kg m^2."""
        return self.dynamics_function(q, ca.DM.zeros(self.n_joints))[0]

    def bias_torques(self, x):
        """h(q, dq) + D dq: Coriolis, centrifugal, gravity and friction torques, (n,) N m."""
        n = self.n_joints
        q, dq = x[:n], x[n:]
        return self.dynamics_function(q, dq)[1] + ca.DM(self.damping) * dq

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
        m, h = self.dynamics_function(q, dq)
        ddq = ca.solve(m, u - h - ca.DM(self.damping) * dq)
        return ca.vertcat(dq, ddq)

    def holding_torque(self, q) -> np.ndarray:
        """Torques (N m), shape (n,), that hold the arm still at the joint angles q (rad)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n_joints,):
            raise ValueError(f"q must have shape ({self.n_joints},), got {q.shape}")
        x = ca.DM(np.concatenate([q, np.zeros(self.n_joints)]))
        return np.asarray(ca.evalf(self.bias_torques(x))).ravel()

    def __repr__(self) -> str:
        return (
            f"UrdfArm({str(self.urdf)!r}, joints={list(self.joint_names)}, "
            f"gravity={self.gravity}, dt={self.dt}, faults={list(self.faults)})"
        )


def _rigid_body_dynamics(urdf: Path, joint_names: Sequence[str], gravity: float) -> ca.Function:
    """(q, dq) -> (M (n, n), h (n,)) of the fixed-base arm, from adam's floating-base model.

    adam models a floating base: its mass matrix is (6 + n) square and its bias force
    (6 + n,), base first. With the base at the identity transform and at rest, the joint
    block of each is the fixed-base M(q) and h(q, dq) (the base acceleration drops out).
    """
    try:
        from adam.casadi import KinDynComputations
    except ImportError as error:
        raise ImportError(
            f"UrdfArm needs adam-robotics with its CasADi extra "
            f"(pip install 'adam-robotics[casadi]'): {error}"
        ) from error

    n = len(joint_names)
    kin_dyn = KinDynComputations(
        str(urdf), list(joint_names), gravity=np.array([0.0, 0.0, -gravity, 0.0, 0.0, 0.0])
    )
    q, dq = ca.SX.sym("q", n), ca.SX.sym("dq", n)
    base, base_velocity = ca.SX.eye(4), ca.SX.zeros(6)
    mass = kin_dyn.mass_matrix(base, q)[6:, 6:]
    bias = kin_dyn.bias_force(base, q, base_velocity, dq)[6:]
    return ca.Function("urdf_dynamics", [q, dq], [mass, bias], ["q", "dq"], ["M", "h"])


@dataclass(frozen=True)
class UrdfArmSettings:
    """Config of a URDF plant (``plant: {type: urdf, urdf: PATH, ...}``).

    Attributes
    ----------
    urdf : str
        URDF file, relative to the config file's folder unless absolute.
    joints : tuple of str, optional
        Actuated joints from base to tip; every non-fixed joint by default.
    gravity : float
        m/s^2 along -z.
    viscous_friction : tuple of float, optional
        N m s/rad per joint; the URDF's damping by default.
    """

    urdf: str
    joints: tuple[str, ...] | None = None
    gravity: float = 9.81
    viscous_friction: tuple[float, ...] | None = None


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
    return UrdfArm(
        resolve_path(settings.urdf, base_dir),
        joints=settings.joints,
        gravity=settings.gravity,
        viscous_friction=settings.viscous_friction,
        dt=dt,
        faults=faults,
        n_substeps=n_substeps,
    )


ENTRY = Entry(urdf_arm, UrdfArmSettings)
