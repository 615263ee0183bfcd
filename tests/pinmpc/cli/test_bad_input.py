"""Bad input raises pinmpc's own exceptions with messages that name the problem."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from toolkit import dynamics
from toolkit.exceptions import (
    DimensionError,
    InvalidURDFError,
    PinmpcError,
    RobotLoadError,
    UnknownRobotError,
)
from toolkit.robot import load_robot

GOOD_LINK = '<link name="l1"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'


def urdf(tmp_path, body, name="robot.urdf"):
    p = tmp_path / name
    p.write_text(f'<?xml version="1.0"?>\n<robot name="t">{body}</robot>')
    return p


def test_missing_urdf(tmp_path):
    with pytest.raises(RobotLoadError, match="not found.*nope.urdf"):
        load_robot(tmp_path / "nope.urdf")


def test_malformed_xml(tmp_path):
    p = tmp_path / "bad.urdf"
    p.write_text('<robot name="x"><link name="a"></robot>')
    with pytest.raises(InvalidURDFError, match="bad.urdf.*malformed XML"):
        load_robot(p)


def test_link_without_inertia(tmp_path):
    body = (
        '<link name="base"/>'
        '<joint name="j1" type="revolute"><parent link="base"/><child link="arm"/>'
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
        '<link name="arm"/>'
    )
    with pytest.raises(InvalidURDFError, match="link 'arm'.*no inertia"):
        load_robot(urdf(tmp_path, body))


def test_massless_intermediate_link_is_fine(tmp_path):
    body = (
        '<link name="base"/>'
        '<joint name="j1" type="revolute"><parent link="base"/><child link="mid"/>'
        '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
        '<link name="mid"/>'
        '<joint name="j2" type="revolute"><parent link="mid"/><child link="l1"/>'
        '<axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>' + GOOD_LINK
    )
    assert load_robot(urdf(tmp_path, body)).nv == 2


def test_unknown_robot_name():
    with pytest.raises(UnknownRobotError, match="unknown robot 'robby'.*planar_2dof.*ur5"):
        load_robot("robby")


@pytest.mark.parametrize("q", [[0.1], [0.1, 0.2, 0.3], [[0.1, 0.2], [0.3, 0.4]], [np.nan, 0.0], "ab"])
def test_wrong_q(planar, q):
    with pytest.raises(DimensionError, match=r"q (must|contains)"):
        dynamics.mass_matrix(planar, q)


def test_wrong_tau(planar):
    with pytest.raises(DimensionError, match=r"tau must have shape \(2,\)"):
        dynamics.forward_dynamics(planar, [0, 0], [0, 0], [1, 2, 3])


def test_unknown_frame(planar):
    with pytest.raises(PinmpcError, match="no frame 'hand'"):
        dynamics.frame_jacobian(planar, [0, 0], "hand")


PINMPC = str(Path(sys.executable).with_name("pinmpc"))


def run_cli(*args):
    return subprocess.run([PINMPC, *args], capture_output=True, text=True)


@pytest.mark.parametrize(
    "args, needle",
    [
        (["dynamics", "robby"], "unknown robot 'robby'"),
        (["dynamics", "planar_2dof", "--q", "1 2 3"], "q must have shape (2,)"),
        (["dynamics", "planar_2dof", "--q", "one two"], "expected numbers"),
        (["dynamics", "/nonexistent/arm.urdf"], "URDF file not found"),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_cli_bad_input_exit_2_one_line(args, needle):
    r = run_cli(*args)
    assert r.returncode == 2, r.stderr
    assert needle in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "Traceback" not in r.stderr
