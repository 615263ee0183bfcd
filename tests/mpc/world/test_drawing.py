"""The world as the viewer draws it: obstacles and collision primitives as shapes."""

from __future__ import annotations

import base64
import json
import re

import numpy as np
import pinocchio as pin
import pytest
import umsgpack

from mpc.world import Box, Capsule, HalfSpace, LinkCapsule, LinkSphere, Scene, Sphere, Waypoints, robot_collision_model
from mpc.world.drawing import collision_shapes, scene_shapes, world_shapes
from toolkit.visualization import animate


def test_obstacles_become_shapes_at_their_poses_and_moving_ones_follow_their_motion():
    yaw = pin.rpy.rpyToMatrix(0.0, 0.0, 0.3)
    scene = Scene((HalfSpace("table", position=[0, 0, 0.1]), Box("box", size=[0.1, 0.2, 0.3], position=[0.5, 0, 0.25],
                                                                rotation=yaw),
                   Capsule("pole", radius=0.03, length=0.5, position=[0.3, 0.3, 0.5]),
                   Sphere("ball", radius=0.05, motion=Waypoints(times=[0.0, 2.0], positions=[[0.4, -0.4, 0.3],
                                                                                          [0.4, 0.4, 0.3]]))))
    table, box, pole, ball = scene_shapes(scene)
    assert [s.kind for s in (table, box, pole, ball)] == ["plane", "box", "capsule", "sphere"]
    assert {s.group for s in (table, box, pole, ball)} == {"obstacles"}
    np.testing.assert_allclose(table.placement[:3, 3], [0, 0, 0.1])
    np.testing.assert_allclose(box.placement[:3, :3], yaw)
    np.testing.assert_allclose(box.size, [0.1, 0.2, 0.3])
    np.testing.assert_allclose(pole.size, [0.03, 0.5])
    assert not box.moving and ball.moving
    np.testing.assert_allclose(ball.path(np.array([0.0, 1.0, 2.0])), [[0.4, -0.4, 0.3], [0.4, 0.0, 0.3],
                                                                       [0.4, 0.4, 0.3]])


def test_collision_primitives_are_carried_by_their_links_and_cover_the_same_solid(ur5):
    """A capsule's shape has the primitive's ends at ±l/2 on its z axis and its radius; a
    sphere's its centre; several primitives on one link are numbered."""
    model = robot_collision_model(ur5, primitives=[LinkSphere("wrist_3_link", [0, 0, 0.05], 0.06),
                                                   LinkCapsule("forearm_link", [0, 0, 0], [0.39, 0, 0], 0.06)])
    shapes = collision_shapes(model)
    assert len(shapes) == len(model.primitives) and {s.group for s in shapes} == {"collision"}
    assert len({s.name for s in shapes}) == len(shapes)
    for p, s in zip(model.primitives, shapes):
        assert s.frame == p.link and s.opacity < 1.0
        if isinstance(p, LinkCapsule):
            r, length = s.size
            ends = [s.placement[:3, :3] @ [0, 0, z] + s.placement[:3, 3] for z in (-length / 2, length / 2)]
            np.testing.assert_allclose(ends, [p.a, p.b], atol=1e-12)
            assert r == pytest.approx(p.radius)
        else:
            np.testing.assert_allclose(s.placement[:3, 3], p.center)
            assert s.size[0] == pytest.approx(p.radius)


def test_the_animation_draws_the_world(ur5, tmp_path):
    model = robot_collision_model(ur5)
    scene = Scene((Sphere("ball", radius=0.1, position=[0.4, 0.0, 0.3]),))
    q = np.array([ur5.neutral(), ur5.neutral() + 0.3])
    shapes = world_shapes(scene, model)
    assert len(shapes) == 1 + len(model.primitives) and world_shapes() == []
    out = animate(ur5, [0.0, 1.0], q, tmp_path / "world.html", shapes=shapes, hidden=["collision"])
    text = out.read_text(encoding="utf-8")
    packed = json.loads(re.search(r"var pinmpcCommands = (\[.*?\]);", text, re.S).group(1))
    cmds = [umsgpack.unpackb(base64.b64decode(b)) for b in packed]
    paths = {c["path"] for c in cmds if c["type"] == "set_object"}
    assert "/meshcat/pinmpc/obstacles/ball/solid" in paths
    assert sum(p.startswith("/meshcat/pinmpc/collision/") for p in paths) >= len(model.primitives)
