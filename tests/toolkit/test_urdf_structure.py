"""toolkit.urdf_structure: a URDF that is not one tree of named links and joints is refused
before any parser reads it, in one line naming the file and the element."""

import pytest

from toolkit.exceptions import InvalidURDFError
from toolkit.robot import load_robot

# Each defect is refused in one line naming the file and the element (before: urdfdom's multi-line
# complaints on stderr, then a message naming no element, or another one).

LINK = ('<link name="{name}"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>'
        '</inertial></link>')


def joint(name, parent, child, kind="revolute", axis="0 0 1",
          limit='<limit lower="-1" upper="1" effort="1" velocity="1"/>'):
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<axis xyz="{axis}"/>{limit}</joint>')


def links(*names):
    return '<link name="base"/>' + "".join(LINK.format(name=n) for n in names)


@pytest.mark.parametrize("body, needle", [
    # Before: urdfdom's "joint 'j1' is not unique" on stderr, then "does not contain a valid URDF model".
    (links("a", "b") + joint("j1", "base", "a") + joint("j1", "a", "b"), r"joint 'j1' is defined twice"),
    (links("a") + LINK.format(name="a") + joint("j1", "base", "a"), r"link 'a' is defined twice"),
    # Before: "M(q) ... is singular along joint 'j3'" (the wrong fault).
    (links("a", "b") + joint("j1", "base", "a") + joint("j2", "base", "b") + joint("j3", "a", "b"),
     r"link 'b' is the child of two joints, 'j2' and 'j3'"),
    # Before: urdfdom's "No root link found", no joint named.
    (links("a", "b").replace('<link name="base"/>', "") + joint("j1", "a", "b") + joint("j2", "b", "a"),
     r"joints 'j1', 'j2' form a kinematic loop"),
    (links("a") + joint("j1", "a", "a"), r"joint 'j1' has link 'a' as both parent and child"),
    # Before: "M(q) ... is singular along joint 'j1'".
    (links("a") + joint("j1", "base", "a", axis="0 0 0"), r"joint 'j1' <axis xyz> = '0 0 0' is zero"),
    # Before: "yourdfpy validation failed (see the log for the element)".
    (links("a") + joint("j1", "base", "a", kind="hinge"), r"joint 'j1' has type 'hinge': expected one of revolute"),
    (links("a") + joint("j1", "base", "a", limit=""), r"joint 'j1' \(revolute\) has no <limit>"),
    (links("a") + joint("j1", "base", "a", limit='<limit effort="1" velocity="1"/>'),
     r"joint 'j1' <limit> has no lower or upper attribute"),
    # Before: "link 'zz' (child of moving joint 'j1') has no inertia" (the wrong fault).
    (links("a") + joint("j1", "base", "zz"), r"joint 'j1': its child link 'zz' is not defined"),
    # Before: urdfdom's "Two root links found".
    (links("a", "d") + '<link name="c"/>' + joint("j1", "base", "a") + joint("j2", "c", "d"),
     r"links 'base', 'c' are each the root of a separate tree"),
    ('<link name="base"><visual><geometry/></visual></link>' + LINK.format(name="a") + joint("j1", "base", "a"),
     r"link 'base' <visual> has 0 shapes \(none\)"),
    ("", r"the robot has no <link>"),
])
def test_a_urdf_defect_is_refused_in_one_line_naming_its_element_and_the_file(tmp_path, body, needle):
    path = tmp_path / "arm.urdf"
    path.write_text(f'<?xml version="1.0"?>\n<robot name="t">{body}</robot>')
    with pytest.raises(InvalidURDFError, match=rf"arm\.urdf: {needle}") as info:
        load_robot(path)
    assert "\n" not in str(info.value)


def test_the_structure_check_accepts_every_robot_it_loads(tmp_path):
    """The robots of the catalogue and a chain with every joint type still load."""
    body = (links("a", "b", "c", "d", "e") + joint("j1", "base", "a") + joint("j2", "a", "b", kind="continuous", limit="")
            + joint("j3", "b", "c", kind="prismatic") + joint("j4", "c", "d", kind="fixed", limit="")
            + joint("j5", "d", "e", axis="1 1 0"))
    path = tmp_path / "chain.urdf"
    path.write_text(f'<?xml version="1.0"?>\n<robot name="t">{body}</robot>')
    assert load_robot(path).nv == 4
    for name in ("planar_2dof", "panda", "talos"):
        assert load_robot(name).nv > 0
