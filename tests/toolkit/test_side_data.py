"""Side data and geometry files: a bad field is refused with a one-line message that names
the file and the field, as a pinmpc error (never a pydantic traceback)."""

from __future__ import annotations

import shutil
import tomllib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from toolkit.exceptions import ParameterError, PinmpcError, RobotLoadError
from toolkit.pgk6 import PGK6, Geometry, load_geometry
from toolkit.robot import bundled_urdf_dir, load_robot


def _edited(stem: str, folder: Path, edit: Callable[[dict], None]) -> Path:
    """Copy of the bundled ``<stem>.urdf`` whose side data went through ``edit``; the URDF path."""
    shutil.copy(bundled_urdf_dir() / f"{stem}.urdf", folder / f"{stem}.urdf")
    data = tomllib.loads((bundled_urdf_dir() / f"{stem}.toml").read_text())
    edit(data)
    (folder / f"{stem}.toml").write_text(tomli_w.dumps(data))
    return folder / f"{stem}.urdf"


def _one_line(exc: pytest.ExceptionInfo, file_name: str) -> str:
    message = str(exc.value)
    assert "\n" not in message and "pydantic" not in message
    assert message.split(": ")[0].endswith(file_name)
    return message


# -- robot side data (planar_2dof.toml) ------------------------------------------------------------
def test_robot_side_data_is_applied():
    robot = load_robot("planar_2dof")
    np.testing.assert_allclose(robot.model.armature, [99.0, 99.0])
    np.testing.assert_allclose(robot.model.gravity.linear, [0.0, -9.81, 0.0])
    assert robot.end_effector == "ee"


@pytest.mark.parametrize("edit, field", [
    (lambda s: s["armature"].update(joint1=-1.0), r"armature\.joint1: must be >= 0 \(got -1\.0\)"),
    (lambda s: s["armature"].update(joint9=1.0), r"armature\.joint9: unknown joint 'joint9'"),
    (lambda s: s.update(gravity=[0.0, -9.81]), r"gravity: must have at least 3 items, not 2"),
    (lambda s: s.update(gravity="down"), r"gravity: must be an array \(got 'down'\)"),
    (lambda s: s.update(end_effector=3), r"end_effector: must be a string \(got 3\)"),
    (lambda s: s.update(armatur={"joint1": 1.0}), r"armatur: unknown key \(known: armature, description"),
    (lambda s: s["armature"].update(joint2="99"), r"armature\.joint2: must be a number \(got '99'\)"),
])
def test_bad_robot_side_data_names_file_and_field(tmp_path, edit, field):
    urdf = _edited("planar_2dof", tmp_path, edit)
    with pytest.raises(RobotLoadError, match=field) as exc:
        load_robot(urdf)
    _one_line(exc, "planar_2dof.toml")


# -- 6-PGK side data (pgk6.toml) ----------------------------------------------------------------
@pytest.mark.parametrize("edit, field", [
    (lambda s: s["loop"][2].pop("socket_joint"), r"loop\[2\]\.socket_joint: required, missing"),
    (lambda s: s["loop"].pop(), r"loop: must have at least 6 items, not 5"),
    (lambda s: s["loop"][0]["rod_tip_placement"].update(xyz=[0.0, 0.0]),
     r"loop\[0\]\.rod_tip_placement\.xyz: must have at least 3 items"),
    (lambda s: s["loop"][1].update(rod_tip_joint=2), r"loop\[1\]\.rod_tip_joint: must be a string \(got 2\)"),
    (lambda s: s["loop"][1].update(socket="x"), r"loop\[1\]\.socket: unknown key \(known: name, rod_tip_frame"),
    (lambda s: s["parallel"]["platform_joints"].__setitem__(3, "yaw"),
     r"parallel\.platform_joints\[3\]: unknown joint 'yaw'"),
    (lambda s: s["parallel"].update(home=[0.0, 0.0, "1", 0.0, 0.0, 0.0]), r"parallel\.home\[2\]: must be a number"),
    (lambda s: s["geometry"]["rod"].update(length=-0.6), r"geometry\.rod\.length: must be > 0 \(got -0\.6\)"),
    (lambda s: s["loop"][0].update(socket_joint="leg9_rail"),
     r"loop\[0\]\.socket_joint: unknown joint 'leg9_rail' in pgk6\.urdf"),
])
def test_bad_pgk6_side_data_names_file_and_field(tmp_path, edit, field):
    urdf = _edited("pgk6", tmp_path, edit)
    with pytest.raises(RobotLoadError, match=field) as exc:
        PGK6.load(urdf)
    _one_line(exc, "pgk6.toml")


# -- 6-PGK geometry (pgk6_geometry.toml) -------------------------------------------------------------
@pytest.mark.parametrize("edit, field", [
    (lambda g: g["rod"].update(length=-0.6), r"rod\.length: must be > 0 \(got -0\.6\)"),
    (lambda g: g["rod"].update(length="long"), r"rod\.length: must be a number \(got 'long'\)"),
    (lambda g: g["rod"].update(length=True), r"rod\.length: must be a number \(got True\)"),
    (lambda g: g.update(colour="red"), r"colour: unknown key \(known: base, description"),
    (lambda g: g["home"].update(position=[0.0, 1.0]), r"home\.position: must have at least 3 items, not 2"),
    (lambda g: g["base"].update(pair_half_angle_deg=70.0), r"base\.pair_half_angle_deg: must be < 60 \(got 70\.0\)"),
    (lambda g: g.update(slider=3), r"slider: must be a table \(got 3\)"),
    (lambda g: g["slider"].update(size=[0.06, -0.06, 0.08]), r"slider\.size\[1\]: must be > 0"),
])
def test_bad_geometry_file_names_file_and_field(tmp_path, edit, field):
    data = tomllib.loads((bundled_urdf_dir() / "pgk6_geometry.toml").read_text())
    edit(data)
    path = tmp_path / "pgk6_geometry.toml"
    path.write_text(tomli_w.dumps(data))
    with pytest.raises(ParameterError, match=field) as exc:
        load_geometry(path)
    _one_line(exc, "pgk6_geometry.toml")


def test_missing_geometry_keys_keep_the_defaults(tmp_path):
    path = tmp_path / "partial.toml"
    path.write_text("[rod]\nlength = 0.65\n")
    assert load_geometry(path) == Geometry(rod_length=0.65)


def test_malformed_toml_is_a_pinmpc_error(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[rod\nlength = 0.6\n")
    with pytest.raises(PinmpcError, match="broken.toml"):
        load_geometry(path)
