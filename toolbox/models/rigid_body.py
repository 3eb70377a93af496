"""Fixed-base rigid-body dynamics in CasADi: a URDF's tree reduced to a serial chain.

:func:`read_urdf` parses a URDF file (links, inertials, joints; ``<origin>`` optional, the
identity by default). :func:`serial_chain` takes the actuated joints (one serial chain,
base to tip) and locks every other joint at a position (fixed joints at their origin):
the links each actuated joint carries, branches included, become one rigid body with
their masses kept. On that chain, Featherstone's recursive algorithms build CasADi SX
expressions: :func:`rnea` (inverse dynamics, hence ``h(q, dq) = C dq + g``), :func:`crba`
(the mass matrix) and :func:`aba` (forward dynamics). ``aba`` also takes a mask of free
joints, so that an actuated joint can be locked in the same expression.

Conventions: spatial vectors ``[angular (3); linear (3)]`` (Featherstone), the root link
fixed at the world origin, gravity along its -z axis. Every joint frame is turned so that
its axis is its local +z; body i's frame is joint i's frame after its motion.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

logger = logging.getLogger(__name__)

REVOLUTE = ("revolute", "continuous")
MOVABLE = (*REVOLUTE, "prismatic")

# attributes the URDF format defines on the elements read here; others are ignored
_ATTRIBUTES = {
    "link": {"name", "type"},
    "joint": {"name", "type"},
    "parent": {"link"},
    "child": {"link"},
    "origin": {"xyz", "rpy"},
    "axis": {"xyz"},
    "mass": {"value"},
    "inertia": {"ixx", "ixy", "ixz", "iyy", "iyz", "izz"},
    "limit": {"lower", "upper", "effort", "velocity"},
    "dynamics": {"damping", "friction"},
}


@dataclass(frozen=True)
class UrdfJoint:
    """What the URDF says about one joint.

    Attributes
    ----------
    name, type, parent, child : str
        Joint name, URDF joint type and the parent and child link names.
    origin : ndarray (4, 4)
        Pose of the joint frame in the parent link's frame (identity if absent).
    axis : ndarray (3,)
        Unit joint axis in the joint frame (``<axis>``, +x if absent).
    lower, upper : float
        Position limits in rad or m (-inf/+inf when the URDF gives none).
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
    origin: np.ndarray = field(default_factory=lambda: np.eye(4), compare=False)
    axis: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]), compare=False)
    lower: float = -np.inf
    upper: float = np.inf
    effort: float = np.inf
    velocity: float = np.inf
    damping: float = 0.0


@dataclass(frozen=True)
class UrdfLink:
    """A link's inertial data: mass (kg), centre of mass (3,) m and inertia about it
    (3, 3) kg m^2, both in the link frame (zero mass without ``<inertial>``)."""

    name: str
    mass: float = 0.0
    com: np.ndarray = field(default_factory=lambda: np.zeros(3), compare=False)
    inertia: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)), compare=False)


@dataclass(frozen=True)
class UrdfTree:
    """A URDF's kinematic tree: links, joints (file order) and the one root link."""

    path: Path
    links: dict[str, UrdfLink]
    joints: dict[str, UrdfJoint]
    root: str

    def children(self, link: str) -> list[UrdfJoint]:
        """Joints whose parent is ``link``, in file order."""
        return [j for j in self.joints.values() if j.parent == link]

    def tree_order(self) -> list[str]:
        """Joint names depth first from the root, each branch in file order."""
        order = []

        def visit(link):
            for joint in self.children(link):
                order.append(joint.name)
                visit(joint.child)

        visit(self.root)
        return order


def read_urdf(path: Path) -> UrdfTree:
    """Parse a URDF file into a fixed-base tree.

    Attributes that the URDF format does not define on the elements read are ignored,
    with one logged warning naming them.

    Raises
    ------
    ValueError
        Naming the file, for a missing or malformed file, a file without links, a
        floating or planar joint, a malformed number, joints that form a cycle, or
        links that are not connected to one root.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"URDF file not found: {path}")
    try:
        robot = ET.parse(path).getroot()
    except ET.ParseError as error:
        raise ValueError(f"{path}: not valid XML ({error})") from None
    if robot.tag != "robot":
        raise ValueError(f"{path}: the root element is <{robot.tag}>, a URDF needs <robot>")
    ignored: dict[str, int] = {}
    links = {}
    for element in robot.findall("link"):
        link = _parse_link(path, element, ignored)
        links[link.name] = link
    if not links:
        raise ValueError(f"{path}: the URDF has no <link> (an empty robot description)")
    joints = {}
    for element in robot.findall("joint"):
        joint = _parse_joint(path, element, ignored)
        if joint.type in ("floating", "planar"):
            raise ValueError(
                f"{path}: joint {joint.name!r} is {joint.type}: UrdfArm needs a fixed-base "
                "chain (revolute joints from a fixed root link)"
            )
        for end in (joint.parent, joint.child):
            if end not in links:
                raise ValueError(f"{path}: joint {joint.name!r} names an unknown link {end!r}")
        joints[joint.name] = joint
    if ignored:
        names = ", ".join(f"{key} ({count}x)" for key, count in sorted(ignored.items()))
        logger.warning("%s: ignored attributes the URDF format does not define: %s", path, names)
    _check_tree(path, links, joints)
    children = {j.child for j in joints.values()}
    root = next(name for name in links if name not in children)
    return UrdfTree(path, links, joints, root)


def _check_tree(path: Path, links: dict, joints: dict) -> None:
    by_child: dict[str, list[str]] = {}
    for joint in joints.values():
        by_child.setdefault(joint.child, []).append(joint.name)
    twice = {link: names for link, names in by_child.items() if len(names) > 1}
    if twice:
        link, names = next(iter(twice.items()))
        raise ValueError(f"{path}: link {link!r} is the child of several joints {names}")
    parent_of = {j.child: j.parent for j in joints.values()}
    for start in links:
        seen, link = [start], start
        while link in parent_of:
            link = parent_of[link]
            if link == start:
                cycle = [by_child[name][0] for name in seen]
                raise ValueError(f"{path}: joints {cycle} form a cycle; a URDF is a tree")
            if link in seen:
                break
            seen.append(link)
    roots = [link for link in links if link not in parent_of]
    if len(roots) != 1:
        raise ValueError(
            f"{path}: links {roots} have no parent joint; UrdfArm needs one fixed root link "
            "(a link not attached to the base would float)"
        )


def _attributes(element, ignored: dict[str, int]) -> dict[str, str]:
    known = _ATTRIBUTES.get(element.tag, set())
    for key in element.attrib:
        if key not in known:
            name = f"{element.tag}@{key}"
            ignored[name] = ignored.get(name, 0) + 1
    return element.attrib


def _numbers(path: Path, owner: str, key: str, text: str | None, size: int) -> np.ndarray:
    if text is None:
        return np.zeros(size)
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        values = np.zeros(0)
    if values.shape != (size,):
        raise ValueError(f"{path}: {owner}: {key} needs {size} numbers, got {text!r}")
    return values


def _origin(path: Path, owner: str, element, ignored) -> np.ndarray:
    """The 4x4 pose of ``<origin xyz rpy>`` (identity if the element is absent)."""
    pose = np.eye(4)
    if element is None:
        return pose
    attrib = _attributes(element, ignored)
    xyz = _numbers(path, owner, "origin xyz", attrib.get("xyz"), 3)
    roll, pitch, yaw = _numbers(path, owner, "origin rpy", attrib.get("rpy"), 3)
    pose[:3, :3] = _rot("z", yaw) @ _rot("y", pitch) @ _rot("x", roll)
    pose[:3, 3] = xyz
    return pose


def _rot(axis: str, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    if angle == 0.0:
        return np.eye(3)
    if axis == "x":
        return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _parse_link(path: Path, element, ignored) -> UrdfLink:
    name = _attributes(element, ignored).get("name")
    if name is None:
        raise ValueError(f"{path}: a <link> needs a name")
    inertial = element.find("inertial")
    if inertial is None:
        return UrdfLink(name)
    owner = f"link {name!r}"
    pose = _origin(path, owner, inertial.find("origin"), ignored)
    mass_element, inertia_element = inertial.find("mass"), inertial.find("inertia")
    mass = 0.0
    if mass_element is not None:
        text = _attributes(mass_element, ignored).get("value")
        mass = float(_numbers(path, owner, "mass value", text, 1)[0])
    inertia = np.zeros((3, 3))
    if inertia_element is not None:
        a = _attributes(inertia_element, ignored)
        v = {
            k: float(_numbers(path, owner, f"inertia {k}", a.get(k), 1)[0])
            for k in _ATTRIBUTES["inertia"]
        }
        inertia = np.array(
            [
                [v["ixx"], v["ixy"], v["ixz"]],
                [v["ixy"], v["iyy"], v["iyz"]],
                [v["ixz"], v["iyz"], v["izz"]],
            ]
        )
    rotation = pose[:3, :3]
    return UrdfLink(name, mass, pose[:3, 3].copy(), rotation @ inertia @ rotation.T)


def _parse_joint(path: Path, element, ignored) -> UrdfJoint:
    attrib = _attributes(element, ignored)
    name = attrib.get("name")
    parent, child = element.find("parent"), element.find("child")
    if name is None or parent is None or child is None:
        raise ValueError(f"{path}: a <joint> needs a name, a <parent> and a <child>")
    owner = f"joint {name!r}"
    fields = {"origin": _origin(path, owner, element.find("origin"), ignored)}
    axis = element.find("axis")
    if axis is not None:
        xyz = _numbers(path, owner, "axis xyz", _attributes(axis, ignored).get("xyz"), 3)
        if np.linalg.norm(xyz) > 0:
            fields["axis"] = xyz / np.linalg.norm(xyz)
        elif attrib.get("type") in MOVABLE:
            raise ValueError(f"{path}: {owner}: axis xyz must not be zero")
    limit = element.find("limit")
    if limit is not None:
        a = _attributes(limit, ignored)
        for key in ("lower", "upper", "effort", "velocity"):
            if a.get(key) is not None:
                fields[key] = float(_numbers(path, owner, f"limit {key}", a[key], 1)[0])
    dynamics = element.find("dynamics")
    if dynamics is not None:
        a = _attributes(dynamics, ignored)
        if a.get("damping") is not None:
            fields["damping"] = float(_numbers(path, owner, "dynamics damping", a["damping"], 1)[0])
    for tag in ("parent", "child"):
        _attributes(element.find(tag), ignored)
    return UrdfJoint(name, attrib.get("type"), parent.get("link"), child.get("link"), **fields)


def _snap(matrix: np.ndarray) -> np.ndarray:
    """Rounding noise of cos(pi/2) and the like (< 1e-14) set to exact 0 and +-1, so
    that CasADi drops the products with them."""
    matrix = np.where(np.abs(matrix) < 1e-14, 0.0, matrix)
    return np.where(np.abs(np.abs(matrix) - 1.0) < 1e-14, np.sign(matrix), matrix)


def _axis_to_z(axis: np.ndarray) -> np.ndarray:
    """A rotation R (3, 3) with R @ e_z = axis, exact for the coordinate axes."""
    x, y, z = np.eye(3)
    for column, other in ((z, x), (-z, x), (x, y), (-x, y), (y, z), (-y, z)):
        if np.allclose(axis, column, rtol=0, atol=1e-14):
            second = np.cross(column, other)
            return np.column_stack([np.cross(second, column), second, column])
    helper = x if abs(axis[0]) < 0.9 else y
    first = np.cross(helper, axis)
    first /= np.linalg.norm(first)
    return np.column_stack([first, np.cross(axis, first), axis])


def _joint_motion(joint: UrdfJoint, value: float) -> np.ndarray:
    """Pose (4, 4) of a joint's child frame in its joint frame at position ``value``."""
    pose = np.eye(4)
    if joint.type in REVOLUTE and value != 0.0:
        k = np.array(
            [
                [0, -joint.axis[2], joint.axis[1]],
                [joint.axis[2], 0, -joint.axis[0]],
                [-joint.axis[1], joint.axis[0], 0],
            ]
        )
        pose[:3, :3] = np.eye(3) + np.sin(value) * k + (1 - np.cos(value)) * k @ k
    elif joint.type == "prismatic":
        pose[:3, 3] = joint.axis * value
    return pose


@dataclass(frozen=True)
class SerialChain:
    """A fixed-base serial chain of revolute joints, each carrying one rigid body.

    Body i (1..n) is everything joint i moves before the next actuated joint: its child
    link and every link hanging from it through locked or fixed joints (branches
    included), with their masses. Its frame is joint i's frame turned so that the joint
    axis is +z, after the joint's motion.

    Attributes
    ----------
    joint_names : tuple of str
        The actuated joints, base to tip.
    locked : dict of str to float
        Every other movable joint of the tree and the position it is locked at (rad, m).
    rotations, positions : ndarray (n, 3, 3), (n, 3)
        Pose of joint i's frame (before its motion) in body i-1's frame (the root
        link's for i = 1), m.
    mass : ndarray (n,)
        Body masses, kg.
    first_moment : ndarray (n, 3)
        mass times centre of mass in the body frame, kg m.
    inertia : ndarray (n, 3, 3)
        Rotational inertia about the body frame's origin, kg m^2.
    """

    joint_names: tuple[str, ...]
    locked: dict[str, float]
    rotations: np.ndarray
    positions: np.ndarray
    mass: np.ndarray
    first_moment: np.ndarray
    inertia: np.ndarray

    @property
    def n(self) -> int:
        return len(self.joint_names)


def actuated_joints(tree: UrdfTree, names: Sequence[str] | None) -> list[str]:
    """The actuated joints, base to tip, checked to be revolute and on one serial chain.

    ``names=None`` takes every revolute (or continuous) joint, in tree order (base to
    tip); they must lie on one chain from the root.
    """
    path = tree.path
    movable = [j for j in tree.tree_order() if tree.joints[j].type != "fixed"]
    if names is None:
        names = [j for j in movable if tree.joints[j].type in REVOLUTE]
        default = True
    else:
        names, default = list(names), False
    if not names:
        raise ValueError(f"{path}: no revolute joint to actuate")
    for name in names:
        if name not in tree.joints:
            raise ValueError(f"{path}: no joint named {name!r}; its movable joints: {movable}")
        if tree.joints[name].type not in REVOLUTE:
            raise ValueError(
                f"{path}: joint {name!r} is {tree.joints[name].type}; UrdfArm actuates revolute "
                "(or continuous) joints only (others are locked, see `locked`)"
            )
    if len(set(names)) != len(names):
        raise ValueError(f"{path}: joints {names} name a joint twice")
    by_child = {j.child: j for j in tree.joints.values()}
    path_to_root = []  # joint names from the deepest named joint up to the root
    deepest = max(names, key=_depth(tree))
    link = tree.joints[deepest if default else names[-1]].child
    while link in by_child:
        path_to_root.append(by_child[link].name)
        link = by_child[link].parent
    along = [name for name in reversed(path_to_root) if name in names]
    if along != names:
        hint = " (give `joints`: one chain; the others are locked)" if default else ""
        raise ValueError(
            f"{path}: joints {names} are not one serial chain listed from base to tip "
            f"(the chain to {deepest if default else names[-1]!r} holds "
            f"{list(reversed(path_to_root))}){hint}"
        )
    return names


def _depth(tree: UrdfTree):
    parent_joint = {j.child: j for j in tree.joints.values()}

    def depth(name):
        count, link = 0, tree.joints[name].parent
        while link in parent_joint:
            count, link = count + 1, parent_joint[link].parent
        return count

    return depth


def serial_chain(
    tree: UrdfTree, joints: Sequence[str] | None = None, locked: Mapping[str, float] | None = None
) -> SerialChain:
    """Reduce a URDF tree to the serial chain of ``joints``, every other joint locked.

    Parameters
    ----------
    tree : UrdfTree
        From :func:`read_urdf`.
    joints : sequence of str, optional
        Actuated joints, base to tip (see :func:`actuated_joints`).
    locked : mapping of str to float, optional
        Positions (rad or m) of movable joints that are not actuated; those not named
        are locked at 0. Fixed joints stay at their origin.

    Raises
    ------
    ValueError
        Naming the joint: an unknown, fixed or actuated joint in ``locked``, or a
        position outside its limits.
    """
    path = tree.path
    names = actuated_joints(tree, joints)
    locked = dict(locked or {})
    for name, value in locked.items():
        joint = tree.joints.get(name)
        if joint is None or joint.type == "fixed" or name in names:
            what = "an actuated" if name in names else "no movable"
            raise ValueError(
                f"locked: {name!r} is {what} joint of {path}; "
                "lock movable joints that are not actuated"
            )
        if not joint.lower <= value <= joint.upper:
            raise ValueError(
                f"locked.{name}: {value} is outside the joint's limits "
                f"[{joint.lower}, {joint.upper}]"
            )
    positions = {
        j.name: float(locked.get(j.name, 0.0))
        for j in tree.joints.values()
        if j.type != "fixed" and j.name not in names
    }
    index = {name: i for i, name in enumerate(names)}
    n = len(names)
    rotations, origins = np.zeros((n, 3, 3)), np.zeros((n, 3))
    mass, first, inertia = np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3, 3))

    def visit(link: str, body: int, pose: np.ndarray):
        data = tree.links[link]
        if body > 0 and (data.mass > 0 or np.any(data.inertia)):
            rotation, com = pose[:3, :3], pose[:3, :3] @ data.com + pose[:3, 3]
            k = body - 1
            mass[k] += data.mass
            first[k] += data.mass * com
            inertia[k] += rotation @ data.inertia @ rotation.T + data.mass * (
                com @ com * np.eye(3) - np.outer(com, com)
            )
        for joint in tree.children(link):
            if joint.name in index:
                i = index[joint.name]
                turn = np.eye(4)
                turn[:3, :3] = _axis_to_z(joint.axis)
                frame = pose @ joint.origin @ turn
                rotations[i], origins[i] = _snap(frame[:3, :3]), frame[:3, 3]
                back = np.eye(4)
                back[:3, :3] = turn[:3, :3].T
                visit(joint.child, i + 1, back)
            else:
                visit(
                    joint.child,
                    body,
                    pose @ joint.origin @ _joint_motion(joint, positions.get(joint.name, 0.0)),
                )

    visit(tree.root, 0, np.eye(4))
    return SerialChain(tuple(names), positions, rotations, origins, mass, first, inertia)


# ---- recursive algorithms (SX); spatial vectors as pairs of 3-vectors -----------------

_EZ = ca.DM([0.0, 0.0, 1.0])


def _transforms(chain: SerialChain, q):
    """Per joint (E, r): E rotates body i-1's coordinates into body i's, r (m) is joint
    i's origin in body i-1."""
    out = []
    for i in range(chain.n):
        c, s = ca.cos(q[i]), ca.sin(q[i])
        rz_t = ca.vertcat(ca.horzcat(c, s, 0), ca.horzcat(-s, c, 0), ca.horzcat(0, 0, 1))
        out.append((ca.mtimes(rz_t, ca.DM(chain.rotations[i].T)), ca.DM(chain.positions[i])))
    return out


def _motion(e, r, w, v):
    """X v: a motion vector (w, v) of the parent frame in the child frame."""
    return ca.mtimes(e, w), ca.mtimes(e, v - ca.cross(r, w))


def _force_back(e, r, n, f):
    """X^T f: a force (n, f) of the child frame in the parent frame."""
    f_parent = ca.mtimes(e.T, f)
    return ca.mtimes(e.T, n) + ca.cross(r, f_parent), f_parent


def _spin(w, rate):
    """w x (e_z rate), the cross product with the joint's motion."""
    return ca.vertcat(w[1] * rate, -w[0] * rate, 0)


def _inertia_times(chain: SerialChain, i: int, w, v):
    """I_i (w, v): the body's momentum (n, f) for the motion (w, v)."""
    h = ca.DM(chain.first_moment[i])
    return ca.mtimes(ca.DM(chain.inertia[i]), w) + ca.cross(h, v), chain.mass[i] * v - ca.cross(
        h, w
    )


def _gravity_acceleration(gravity: float):
    """The root's fictitious acceleration that stands for gravity along -z, (w, v)."""
    return ca.DM.zeros(3), ca.DM([0.0, 0.0, gravity])


def rnea(chain: SerialChain, q, dq, ddq, gravity: float):
    """Inverse dynamics tau = M(q) ddq + C(q, dq) dq + g(q), (n,) N m, as an SX column.

    ``gravity`` in m/s^2 along the root's -z (0 leaves g out). Zero ``dq`` or ``ddq``
    (``ca.DM.zeros``) drop their terms from the expression.
    """
    n = chain.n
    transforms = _transforms(chain, q)
    w, v = ca.DM.zeros(3), ca.DM.zeros(3)
    aw, av = _gravity_acceleration(gravity)
    forces = []
    for i, (e, r) in enumerate(transforms):
        w, v = _motion(e, r, w, v)
        aw, av = _motion(e, r, aw, av)
        rate = dq[i]
        aw = aw + _spin(w, rate) + _EZ * ddq[i]
        av = av + _spin(v, rate)
        w = w + _EZ * rate
        n_i, f_i = _inertia_times(chain, i, aw, av)
        p_n, p_f = _inertia_times(chain, i, w, v)
        forces.append([n_i + ca.cross(w, p_n) + ca.cross(v, p_f), f_i + ca.cross(w, p_f)])
    tau = [None] * n
    for i in reversed(range(n)):
        n_i, f_i = forces[i]
        tau[i] = n_i[2]
        if i > 0:
            e, r = transforms[i]
            back_n, back_f = _force_back(e, r, n_i, f_i)
            forces[i - 1][0] = forces[i - 1][0] + back_n
            forces[i - 1][1] = forces[i - 1][1] + back_f
    return ca.vertcat(*tau)


def _skew(x):
    return ca.vertcat(
        ca.horzcat(0, -x[2], x[1]), ca.horzcat(x[2], 0, -x[0]), ca.horzcat(-x[1], x[0], 0)
    )


def crba(chain: SerialChain, q):
    """Joint-space inertia matrix M(q), (n, n) kg m^2, by composite rigid bodies."""
    n = chain.n
    transforms = _transforms(chain, q)
    mass = list(chain.mass)
    first = [ca.DM(h) for h in chain.first_moment]
    inertia = [ca.DM(i) for i in chain.inertia]
    for i in reversed(range(1, n)):  # composite inertia of body i into body i-1
        e, r = transforms[i]
        rot = e.T
        h = ca.mtimes(rot, first[i])
        rx, hx = _skew(r), _skew(h)
        inertia[i - 1] = (
            inertia[i - 1]
            + ca.mtimes([rot, inertia[i], e])
            - ca.mtimes(rx, hx)
            - ca.mtimes(hx, rx)
            - mass[i] * ca.mtimes(rx, rx)
        )
        first[i - 1] = first[i - 1] + mass[i] * r + h
        mass[i - 1] = mass[i - 1] + mass[i]
    m = ca.SX.zeros(n, n)
    for i in range(n):
        # force of body i's composite inertia under a unit rate of joint i
        f_n, f_f = inertia[i][:, 2], -ca.cross(first[i], _EZ)
        m[i, i] = f_n[2]
        for j in reversed(range(i)):
            e, r = transforms[j + 1]
            f_n, f_f = _force_back(e, r, f_n, f_f)
            m[i, j] = f_n[2]
            m[j, i] = f_n[2]
    return m


def _spatial_inertia(chain: SerialChain, i: int) -> ca.DM:
    h = _skew(ca.DM(chain.first_moment[i]))
    return ca.blockcat([[ca.DM(chain.inertia[i]), h], [-h, chain.mass[i] * ca.DM.eye(3)]])


def _plucker(e, r):
    """The 6x6 motion transform of (E, r)."""
    return ca.blockcat([[e, ca.DM.zeros(3, 3)], [-ca.mtimes(e, _skew(r)), e]])


def aba(chain: SerialChain, q, dq, tau, gravity: float, free=None):
    """Forward dynamics ddq (n,) rad/s^2 by the articulated-body algorithm.

    ``free`` (n,), 1 for a joint that moves and 0 for one that is locked (its rate must
    be 0): a locked joint's acceleration is 0 and it passes its load on as a rigid
    connection, which is the chain with that joint made fixed. None: every joint moves.
    """
    n = chain.n
    transforms = _transforms(chain, q)
    xs = [_plucker(e, r) for e, r in transforms]
    w, v = ca.DM.zeros(3), ca.DM.zeros(3)
    bias, art, p = [], [], []
    for i, (e, r) in enumerate(transforms):
        w, v = _motion(e, r, w, v)
        rate = dq[i]
        bias.append(ca.vertcat(_spin(w, rate), _spin(v, rate)))
        w = w + _EZ * rate
        p_n, p_f = _inertia_times(chain, i, w, v)
        p.append(ca.vertcat(ca.cross(w, p_n) + ca.cross(v, p_f), ca.cross(w, p_f)))
        art.append(_spatial_inertia(chain, i))
    u_col, d_inv, u_force = [None] * n, [None] * n, [None] * n
    for i in reversed(range(n)):
        u_col[i] = art[i][:, 2]
        d = u_col[i][2]
        force = tau[i] - p[i][2]
        if free is not None:
            u_col[i] = free[i] * u_col[i]
            d = free[i] * d + (1 - free[i])
            force = free[i] * force
        d_inv[i], u_force[i] = 1 / d, force
        if i > 0:
            art_a = art[i] - ca.mtimes(u_col[i], u_col[i].T) * d_inv[i]
            p_a = p[i] + ca.mtimes(art_a, bias[i]) + u_col[i] * (force * d_inv[i])
            art[i - 1] = art[i - 1] + ca.mtimes([xs[i].T, art_a, xs[i]])
            p[i - 1] = p[i - 1] + ca.mtimes(xs[i].T, p_a)
    aw, av = _gravity_acceleration(gravity)
    a = ca.vertcat(aw, av)
    ddq = [None] * n
    for i in range(n):
        a = ca.mtimes(xs[i], a) + bias[i]
        ddq[i] = (u_force[i] - ca.mtimes(u_col[i].T, a)) * d_inv[i]
        a = a + ca.vertcat(0, 0, ddq[i], 0, 0, 0)
    return ca.vertcat(*ddq)


def ldl_solve(m, b):
    """x = M^-1 b for a symmetric positive definite M (n, n) by M = L D L^T (SX)."""
    n = m.shape[0]
    low = [[None] * n for _ in range(n)]
    diag = [None] * n
    for j in range(n):
        scaled = [low[j][k] * diag[k] for k in range(j)]
        diag[j] = m[j, j] - sum((scaled[k] * low[j][k] for k in range(j)), ca.SX(0))
        inverse = 1 / diag[j]
        for i in range(j + 1, n):
            low[i][j] = (
                m[i, j] - sum((low[i][k] * scaled[k] for k in range(j)), ca.SX(0))
            ) * inverse
    y = [None] * n
    for i in range(n):
        y[i] = b[i] - sum((low[i][k] * y[k] for k in range(i)), ca.SX(0))
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = y[i] / diag[i] - sum((low[k][i] * x[k] for k in range(i + 1, n)), ca.SX(0))
    return ca.vertcat(*x)


def forward_dynamics(chain: SerialChain, q, dq, tau, gravity: float, free=None, method="crba"):
    """ddq (n,) rad/s^2 of the torques ``tau`` (n,) N m.

    ``method``: ``"crba"`` (mass matrix, RNEA bias, L D L^T solve; the default, the
    smaller expression up to seven joints) or ``"aba"`` (articulated bodies). ``free``
    (n,) masks locked joints (1 moves, 0 locked at its position, its rate 0), see
    :func:`aba`.
    """
    if method == "aba":
        return aba(chain, q, dq, tau, gravity, free)
    if method != "crba":
        raise ValueError(f"method must be 'crba' or 'aba', got {method!r}")
    n = chain.n
    m = crba(chain, q)
    rhs = tau - rnea(chain, q, dq, ca.DM.zeros(n), gravity)
    if free is not None:  # locked rows and columns become the identity, their torque 0
        mask = ca.diag(free)
        m = ca.mtimes([mask, m, mask]) + ca.diag(1 - free)
        rhs = free * rhs
    return ldl_solve(m, rhs)
