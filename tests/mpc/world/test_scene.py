"""Scenes: obstacles from Python and from TOML, their pose parameters, static and moving,
the file's errors naming the file, the obstacle and the field, and the shipped scenes."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mpc.exceptions import ProblemError
from mpc.world.scene import (
    POSE_SIZE,
    SHAPES,
    Box,
    Capsule,
    ConstantVelocity,
    Cylinder,
    HalfSpace,
    Scene,
    Sphere,
    Waypoints,
    bundled_scene_dir,
    load_scene,
    parse_scene,
    rotation_about_normal,
)

SCENES = Path(__file__).resolve().parents[3] / "scenes"


def test_the_pose_parameters_are_position_then_rotation_by_columns():
    R = pin.rpy.rpyToMatrix(0.1, -0.2, 0.3)
    scene = Scene((Sphere("ball", radius=0.1, position=(1, 2, 3)), Box("box", size=(0.1, 0.2, 0.3), rotation=R)))
    p = scene.parameters()
    assert scene.parameter_size == 2 * POSE_SIZE == p.size
    assert np.allclose(p[:3], [1, 2, 3]) and np.allclose(p[3:12], np.eye(3).reshape(-1))
    assert np.allclose(p[12:15], 0) and np.allclose(p[15:24].reshape(3, 3, order="F"), R)


def test_moving_obstacles_give_a_row_of_parameters_per_time():
    ball = Sphere("ball", radius=0.05, position=(0, 0, 1), motion=ConstantVelocity((0.1, 0, 0)))
    cyl = Cylinder("cyl", radius=0.05, length=0.2, motion=Waypoints([1.0, 3.0], [[0, 0, 0], [2, 0, 0]]))
    scene = Scene((ball, cyl))
    P = scene.parameter_trajectory([0.0, 2.0, 4.0])
    assert scene.moving and P.shape == (3, 2 * POSE_SIZE)
    assert np.allclose(P[:, 0], [0.0, 0.2, 0.4]) and np.allclose(P[:, 2], 1.0)
    assert np.allclose(P[:, 12], [0.0, 1.0, 2.0])  # held before the first time and after the last
    assert np.allclose(cyl.position, 0.0) and not Scene((Box("b", size=(1, 1, 1)),)).moving


def test_a_half_space_is_oriented_by_its_normal():
    table = HalfSpace("table", position=(0, 0, 0.7), normal=(0, 0, 2))
    assert np.allclose(table.normal, [0, 0, 1]) and np.allclose(table.rotation[:, 2], [0, 0, 1])
    R = rotation_about_normal((1.0, -2.0, 0.5))
    assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    with pytest.raises(ProblemError, match="normal"):
        HalfSpace("t", rotation=np.eye(3))


@pytest.mark.parametrize("make, match", [
    (lambda: Sphere("ball", radius=-0.1), r"obstacle 'ball': radius \(m\) must be a positive number"),
    (lambda: Box("b", size=(1, 0, 1)), r"obstacle 'b': size \(m\) must be > 0"),
    (lambda: Capsule("c", radius=0.1, length=0.0), r"obstacle 'c': length"),
    (lambda: Sphere("", radius=0.1), "non-empty"),
    (lambda: Sphere("s", radius=0.1, rotation=np.ones((3, 3))), "rotation matrix"),
    (lambda: Sphere("s", radius=0.1, position=(1, 0, 0), motion=Waypoints([0.0], [[0, 0, 0]])), "waypoints"),
    (lambda: Waypoints([0.0, 0.0], [[0, 0, 0], [1, 1, 1]]), "increase strictly"),
    (lambda: Scene((Sphere("a", radius=1), Box("a", size=(1, 1, 1)))), "unique"),
])
def test_bad_obstacles_are_refused_by_name(make, match):
    with pytest.raises(ProblemError, match=match):
        make()


def test_a_scene_file_builds_the_same_obstacles(tmp_path):
    path = tmp_path / "x.toml"
    path.write_text("""
description = "test"
[obstacles.table]
shape = "halfspace"
position = [0.0, 0.0, 0.1]
[obstacles.box1]
shape = "box"
size = [0.1, 0.2, 0.3]
position = [0.5, 0.0, 0.15]
rpy = [0.0, 0.0, 0.3]
[obstacles.ball]
shape = "sphere"
radius = 0.05
motion = { velocity = [0.0, 0.1, 0.0] }
[obstacles.pole]
shape = "capsule"
radius = 0.02
length = 0.5
motion = { times = [0.0, 1.0], positions = [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]] }
""")
    scene = load_scene(path)
    assert scene.names == ["table", "box1", "ball", "pole"] and scene.description == "test"
    assert isinstance(scene["box1"], Box) and np.allclose(scene["box1"].rotation, pin.rpy.rpyToMatrix(0, 0, 0.3))
    assert np.allclose(scene["pole"].positions([0.5])[0], [0, 0, 0.5]) and scene.source == str(path)


@pytest.mark.parametrize("entry, message", [
    ({"shape": "sphere", "radius": -0.1}, "scenes/x.toml: obstacle 'box1': radius: must be > 0 (got -0.1)"),
    ({"shape": "cone", "radius": 0.1},
     f"scenes/x.toml: obstacle 'box1': shape must be one of {', '.join(SHAPES)} (got 'cone')"),
    ({"radius": 0.1}, "obstacle 'box1': shape must be one of"),
    ({"shape": "box", "size": [1, 2]}, "obstacle 'box1': size: must have at least 3 items"),
    ({"shape": "box", "size": [1, 2, 3], "colour": "red"}, "obstacle 'box1': colour: unknown key"),
    ({"shape": "sphere", "radius": "0.1"}, "obstacle 'box1': radius: must be a number"),
    ({"shape": "halfspace", "rpy": [0, 0, 0]}, "obstacle 'box1': rpy: unknown key"),
    ({"shape": "halfspace", "normal": [0, 0, 0]}, "obstacle 'box1': normal must be a non-zero vector"),
    ({"shape": "sphere", "radius": 1, "motion": {"velocity": [1, 0, 0], "times": [0.0]}},
     "obstacle 'box1': motion: give either"),
    ({"shape": "sphere", "radius": 1, "motion": {"times": [1.0, 0.5], "positions": [[0, 0, 0], [1, 1, 1]]}},
     "obstacle 'box1': motion times must increase strictly"),
])
def test_scene_file_errors_name_the_file_the_obstacle_and_the_field(entry, message):
    with pytest.raises(ProblemError) as info:
        parse_scene({"obstacles": {"box1": entry}}, "scenes/x.toml")
    assert message in str(info.value) and "\n" not in str(info.value)


def test_unreadable_scene_files_are_named(tmp_path):
    with pytest.raises(ProblemError, match="no such scene file"):
        load_scene(tmp_path / "missing.toml")
    (tmp_path / "bad.toml").write_text("[obstacles\n")
    with pytest.raises(ProblemError, match="bad.toml: not valid TOML"):
        load_scene(tmp_path / "bad.toml")
    with pytest.raises(ProblemError, match="obstacle: unknown key"):
        parse_scene({"obstacle": {}}, "x.toml")


@pytest.mark.parametrize("path", sorted(SCENES.glob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_scene_loads(path):
    scene = load_scene(path)
    assert len(scene) > 0 and scene.description
    assert np.all(np.isfinite(scene.parameter_trajectory(np.linspace(0.0, 5.0, 11))))


def test_the_scenes_the_examples_name_are_shipped():
    assert {p.stem for p in SCENES.glob("*.toml")} >= {"table_box", "shelf", "moving_ball"}
    assert load_scene(SCENES / "moving_ball.toml").moving
    # the installed package's copy (CMakeLists.txt installs scenes/ as mpc/scenes), else these
    assert {p.name for p in bundled_scene_dir().glob("*.toml")} == {p.name for p in SCENES.glob("*.toml")}
