"""Fixtures of the command-line tests: a scene with a moving obstacle for UR5, and the
check that an animation page draws it with the robot's collision primitives."""

import base64
import json
import re
from pathlib import Path

import numpy as np
import pytest
import umsgpack

#: A floor below UR5's reach and a ball crossing in front of it at 0.3 m/s along -y.
MOVING_SCENE = """
[obstacles.floor]
shape = "halfspace"
position = [0.0, 0.0, -1.2]

[obstacles.ball]
shape = "sphere"
radius = 0.05
motion = { times = [0.0, 4.0], positions = [[0.6, 0.6, 0.3], [0.6, -0.6, 0.3]] }
"""
UR5_LINKS = {"base_link", "shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
             "wrist_3_link", "ee_link"}


@pytest.fixture
def moving_scene(tmp_path) -> str:
    path = tmp_path / "moving.toml"
    path.write_text(MOVING_SCENE)
    return str(path)


@pytest.fixture(scope="session")
def animation_commands():
    """The MeshCat commands embedded in an animation page, unpacked."""
    def commands(html_path):
        text = Path(html_path).read_text(encoding="utf-8")
        packed = re.search(r"var pinmpcCommands = (\[.*?\]);", text, re.S).group(1)
        return [umsgpack.unpackb(base64.b64decode(b)) for b in json.loads(packed)]
    return commands


@pytest.fixture(scope="session")
def check_world_drawing(animation_commands):
    """The page of UR5 in :data:`MOVING_SCENE` draws the obstacles (the ball where its motion
    puts it at the animation's times) and the collision primitives of UR5's links, hidden
    until MeshCat's controls show them."""
    def check(html_path):
        cmds = animation_commands(html_path)
        drawn = {c["path"].removeprefix("/meshcat/") for c in cmds if c["type"] == "set_object"}
        assert {"pinmpc/obstacles/floor/solid", "pinmpc/obstacles/ball/solid"} <= drawn
        assert {p.split("/")[2] for p in drawn if p.startswith("pinmpc/collision/")} == UR5_LINKS
        hidden = [(c["path"], c["value"]) for c in cmds
                  if c["type"] == "set_property" and c["property"] == "visible" and "/pinmpc" in c["path"]]
        assert hidden == [("/meshcat/pinmpc/collision", False)]
        (anim,) = [c for c in cmds if c["type"] == "set_animation"]
        (ball,) = [a["clip"] for a in anim["animations"] if a["path"] == "/meshcat/pinmpc/obstacles/ball"]
        keys = next(tr for tr in ball["tracks"] if tr["name"] == ".position")["keys"]
        t = np.array([k["time"] for k in keys]) / ball["fps"]
        assert t[-1] > 0
        np.testing.assert_allclose([k["value"] for k in keys], np.column_stack([0.6 + 0 * t, 0.6 - 0.3 * t, 0.3 + 0 * t]),
                                   atol=1e-9)
    return check
