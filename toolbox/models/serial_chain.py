"""A URDF tree reduced to a fixed-base serial chain of actuated joints, the others locked.

The links each actuated joint carries (its child link and every link hanging from it
through locked or fixed joints, branches included) become one rigid body with their
masses kept. Every joint frame is turned so that its axis is its local +z; body i's frame
is joint i's frame after its motion. :mod:`toolbox.models.rigid_body` runs the dynamics
on the chain.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from toolbox.models.urdf_tree import REVOLUTE, UrdfJoint, UrdfTree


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
