"""The kinematic structure of a URDF, checked on its XML before any parser builds a tree.

urdfdom (Pinocchio's reader) prints its own multi-line complaints on stderr and then fails
without naming the element, or names another one ("Model does not have any body named b"
for a loop); yourdfpy's validation names no element at all. A URDF describes one tree:

- every link and every joint has a name, and no two links (or two joints) share one;
- every <visual> and <collision> has one shape (box, cylinder, sphere or mesh);
- every joint has a known type, a parent and a child that are links of the file, a
  moving joint an axis that is not zero, a revolute or prismatic joint a <limit> with
  lower and upper, and every <limit> an effort and a velocity;
- every link but one (the root) is the child of exactly one joint, and following the
  parents from any link reaches the root: no link has two parents, no chain closes on
  itself (a kinematic loop), and no link stands apart from the tree (a second root).

:func:`check_structure` raises :class:`~toolkit.exceptions.InvalidURDFError` naming the
file, the element and the fault.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .exceptions import InvalidURDFError

__all__ = ["JOINT_TYPES", "check_structure"]

#: The joint types of the URDF specification.
JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
#: The types whose motion is set by their <axis> (default 1 0 0).
_AXIS_TYPES = ("revolute", "continuous", "prismatic", "planar")
_SHAPES = ("box", "cylinder", "sphere", "mesh")


def _names(path: Path, root: ET.Element, tag: str) -> list[str]:
    """The ``name`` of every ``<tag>`` child of the robot, each present and unique."""
    names: list[str] = []
    for i, element in enumerate(root.findall(tag), start=1):
        name = element.get("name")
        if not name:
            raise InvalidURDFError(f"{path}: <{tag}> number {i} has no name attribute")
        if name in names:
            raise InvalidURDFError(f"{path}: {tag} '{name}' is defined twice ({tag} names must be unique)")
        names.append(name)
    return names


def _check_shapes(path: Path, link: ET.Element) -> None:
    for tag in ("visual", "collision"):
        for element in link.findall(tag):
            geometry = element.find("geometry")
            shapes = [] if geometry is None else [s.tag for s in geometry if s.tag in _SHAPES]
            if len(shapes) != 1:
                got = "no <geometry>" if geometry is None else f"{len(shapes)} shapes ({', '.join(shapes) or 'none'})"
                raise InvalidURDFError(f"{path}: link '{link.get('name')}' <{tag}> has {got}: expected one of "
                                       f"{', '.join(_SHAPES)} in its <geometry>")


def _end(path: Path, joint: ET.Element, end: str, links: set[str]) -> str:
    element = joint.find(end)
    link = None if element is None else element.get("link")
    if not link:
        raise InvalidURDFError(f"{path}: joint '{joint.get('name')}' has no <{end} link=\"...\"/>")
    if link not in links:
        raise InvalidURDFError(f"{path}: joint '{joint.get('name')}': its {end} link '{link}' is not defined "
                               "(no <link> of that name)")
    return link


def _check_axis(path: Path, joint: ET.Element) -> None:
    axis = joint.find("axis")
    text = "1 0 0" if axis is None or axis.get("xyz") is None else axis.get("xyz")
    try:
        xyz = np.array([float(t) for t in text.split()])
    except ValueError:
        return  # not numbers: the joint-numbers check names it
    if xyz.size == 3 and np.all(np.isfinite(xyz)) and not np.linalg.norm(xyz) > 1e-12:
        raise InvalidURDFError(f"{path}: joint '{joint.get('name')}' <axis xyz> = '{text}' is zero: a "
                               f"{joint.get('type')} joint needs the direction of its motion")


def _check_limit(path: Path, joint: ET.Element) -> None:
    limit = joint.find("limit")
    kind = joint.get("type")
    needed = ("lower", "upper", "effort", "velocity") if kind in ("revolute", "prismatic") else ("effort", "velocity")
    if limit is None:
        if kind in ("revolute", "prismatic"):
            raise InvalidURDFError(f"{path}: joint '{joint.get('name')}' ({kind}) has no <limit> (lower, upper, "
                                   "effort, velocity)")
        return
    missing = [a for a in needed if limit.get(a) is None]
    if missing:
        raise InvalidURDFError(f"{path}: joint '{joint.get('name')}' <limit> has no {' or '.join(missing)} "
                               "attribute")


def _loop(parent_joint: dict[str, str], parent: dict[str, str], start: str) -> tuple[list[str], str]:
    """(the joints of the cycle reached by following the parents up from link ``start``,
    from the top down; a link of the cycle)."""
    seen: list[str] = []
    link = start
    while link not in seen:
        seen.append(link)
        link = parent[link]
    cycle = seen[seen.index(link):]
    return [parent_joint[c] for c in reversed(cycle)], link


def check_structure(path: Path, root: ET.Element) -> None:
    """Refuse a URDF (its parsed ``<robot>`` element ``root``) that is not one kinematic
    tree of named links and joints (see the module docstring); ``path`` names the file."""
    link_names = _names(path, root, "link")
    if not link_names:
        raise InvalidURDFError(f"{path}: the robot has no <link>")
    links = set(link_names)
    for link in root.findall("link"):
        _check_shapes(path, link)
    _names(path, root, "joint")
    parent: dict[str, str] = {}  # child link -> parent link
    parent_joint: dict[str, str] = {}  # child link -> its joint
    for joint in root.findall("joint"):
        name, kind = joint.get("name"), joint.get("type")
        if kind not in JOINT_TYPES:
            got = "no type" if not kind else f"type '{kind}'"
            raise InvalidURDFError(f"{path}: joint '{name}' has {got}: expected one of {', '.join(JOINT_TYPES)}")
        up, down = _end(path, joint, "parent", links), _end(path, joint, "child", links)
        if up == down:
            raise InvalidURDFError(f"{path}: joint '{name}' has link '{up}' as both parent and child (a kinematic "
                                   "loop)")
        if down in parent:
            raise InvalidURDFError(f"{path}: link '{down}' is the child of two joints, '{parent_joint[down]}' and "
                                   f"'{name}': a URDF is a tree (one parent joint per link); model a closed chain "
                                   "as a tree and its loop closure as a constraint")
        parent[down], parent_joint[down] = up, name
        if kind in _AXIS_TYPES:
            _check_axis(path, joint)
        _check_limit(path, joint)
    roots = [link for link in link_names if link not in parent]
    reached = set(roots)
    children: dict[str, list[str]] = {}
    for child, up in parent.items():
        children.setdefault(up, []).append(child)
    stack = list(roots)
    while stack:
        for child in children.get(stack.pop(), []):
            reached.add(child)
            stack.append(child)
    unreached = [link for link in link_names if link not in reached]
    if unreached:
        joints, link = _loop(parent_joint, parent, unreached[0])
        raise InvalidURDFError(f"{path}: joints {', '.join(repr(j) for j in joints)} form a kinematic loop "
                               f"(link '{link}' is its own ancestor): a URDF is a tree; model the loop closure as a "
                               "constraint")
    if len(roots) > 1:
        raise InvalidURDFError(f"{path}: links {', '.join(repr(r) for r in roots[:4])}"
                               f"{' ...' if len(roots) > 4 else ''} are each the root of a separate tree (no joint "
                               "has them as child): a URDF is one tree; connect them with joints (e.g. fixed)")
