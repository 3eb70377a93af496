"""URDF files read into a kinematic tree (links, inertials, joints), without a library.

``<origin>`` is optional on joints and inertials (the identity by default) and ``<axis>``
on joints (+x), as the URDF format says. Attributes the format does not define on the
elements read are ignored, with one logged warning naming them.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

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

    def joints_to(self, link: str) -> list[UrdfJoint]:
        """The joints from the root to ``link``, root first (none for the root)."""
        parent_joint = {j.child: j for j in self.joints.values()}
        path = []
        while link in parent_joint:
            path.append(parent_joint[link])
            link = path[-1].parent
        return path[::-1]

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
