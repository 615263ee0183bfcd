"""coal's exact distances: between the primitives' lower bound and the vertices' upper
bound, a half-space's from the lowest vertex, along a trajectory (its minimum, pair and
time, with moving obstacles), convex hulls, and the self pairs."""

import json

import numpy as np
import pinocchio as pin
import pytest

from mpc.exceptions import ProblemError
from mpc.world.collision_model import geometry_points, robot_collision_model
from mpc.world.distances import CollisionDistances
from mpc.world.exact import ExactDistances
from mpc.world.scene import HalfSpace, Scene, Sphere, Waypoints
from toolkit.robot import load_robot


@pytest.fixture(scope="module")
def panda_model():
    return robot_collision_model(load_robot("panda"))


def _world_points(model, q):
    """Each collision object's name and its points in the world at q."""
    robot = model.robot
    data, gdata = robot.model.createData(), pin.GeometryData(model.geometry)
    pin.updateGeometryPlacements(robot.model, data, model.geometry, gdata, q)
    return {obj.name: geometry_points(obj) @ np.asarray(gdata.oMg[k].rotation).T + np.asarray(gdata.oMg[k].translation)
            for k, obj in enumerate(model.geometry.geometryObjects)}


def test_a_ball_is_between_the_primitives_and_the_nearest_vertex(panda_model, rng):
    ball = Sphere("ball", radius=0.05, position=(0.4, 0.1, 0.4))
    exact = ExactDistances(panda_model, Scene((ball,)), self_collision=False)
    primitives = CollisionDistances(panda_model, Scene((ball,)), self_collision=False)
    for _ in range(10):
        q = panda_model.robot.random_configuration(rng)
        points = _world_points(panda_model, q)
        by_link = {p.first_link: v for p, v in zip(primitives.pairs, primitives(q))}
        for pair, value in zip(exact.pairs, exact.distances(q)):
            nearest_vertex = np.min(np.linalg.norm(points[pair.first] - ball.position, axis=1)) - ball.radius
            assert by_link[pair.first_link] - 2e-6 <= value <= nearest_vertex + 1e-9


def test_a_half_space_distance_is_the_lowest_vertex_height(panda_model, rng):
    table = HalfSpace("table", position=(0, 0, 0.1), normal=(0, 0.6, 0.8))
    exact = ExactDistances(panda_model, Scene((table,)), self_collision=False)
    q = panda_model.robot.random_configuration(rng)
    points = _world_points(panda_model, q)
    for pair, value in zip(exact.pairs, exact.distances(q)):
        assert value == pytest.approx(np.min((points[pair.first] - [0, 0, 0.1]) @ table.normal), abs=1e-9)


def test_the_closest_approach_along_a_trajectory(panda_model):
    robot = panda_model.robot
    ball = Sphere("ball", radius=0.05, position=(0.5, 0.0, 0.5))
    exact = ExactDistances(panda_model, Scene((ball,)), self_collision=False)
    Q = np.linspace(robot.neutral(), robot.neutral() + np.array([0, 1.2, 0, -1.0, 0, 1.0, 0]), 25)
    times = np.linspace(0.0, 2.4, 25)
    approach = exact.along(Q, times)
    per_step = np.array([exact.distances(q).min() for q in Q])
    k = int(np.argmin(per_step))
    assert np.allclose(approach.distances, per_step)
    assert approach.min_distance == per_step[k] and approach.index == k and approach.time == pytest.approx(times[k])
    assert approach.pair.second == "ball" and approach.collision_free == (per_step[k] > 0)
    record = json.loads(json.dumps(approach.to_dict()))
    assert record["pair"][1] == "ball" and record["index"] == k


def test_moving_obstacles_are_placed_at_the_times_of_the_configurations(panda_model):
    robot = panda_model.robot
    q = robot.neutral()
    top = _world_points(panda_model, q)["panda_link0_0"].mean(axis=0) + [0.5, 0, 0]
    ball = Sphere("ball", radius=0.02, motion=Waypoints([0.0, 1.0], [top + [0, 0, 1.0], top + [0, 0, 0.3]]))
    exact = ExactDistances(panda_model, Scene((ball,)), self_collision=False)
    Q = np.tile(q, (11, 1))
    with pytest.raises(ProblemError, match="moving obstacles: give the times"):
        exact.along(Q)
    approach = exact.along(Q, np.linspace(0.0, 1.0, 11))
    assert np.all(np.diff(approach.distances) != 0) and approach.time == pytest.approx(1.0 * (approach.index / 10))
    assert np.ptp(approach.distances) > 0.1
    given = exact.along(Q, parameters=Scene((ball,)).parameter_trajectory(np.linspace(0.0, 1.0, 11)))
    assert np.allclose(given.distances, approach.distances)


def test_an_obstacle_inside_a_mesh_is_seen_by_the_convex_hulls_only(panda_model):
    """coal's mesh distance is that of the surfaces: a ball wholly inside the hand's mesh is
    at a positive distance; the hull's signed distance is negative."""
    q = panda_model.robot.neutral()
    inside = _world_points(panda_model, q)["panda_hand_0"].mean(axis=0)
    scene = Scene((Sphere("ball", radius=0.005, position=inside),))
    pair = [str(p) for p in ExactDistances(panda_model, scene, self_collision=False).pairs].index("panda_hand_0-ball")
    mesh = ExactDistances(panda_model, scene, self_collision=False).distances(q)[pair]
    hull = ExactDistances(panda_model, scene, self_collision=False, convex_hulls=True).distances(q)[pair]
    assert mesh > 0 > hull


def test_convex_hulls_are_never_farther_than_the_meshes(ur5, rng):
    model = robot_collision_model(ur5)
    scene = Scene((Sphere("ball", radius=0.05, position=(0.3, 0.2, 0.3)),))
    meshes, hulls = ExactDistances(model, scene), ExactDistances(model, scene, convex_hulls=True)
    assert [str(p) for p in meshes.pairs] == [str(p) for p in hulls.pairs]
    for _ in range(5):
        q = ur5.random_configuration(rng)
        assert np.all(hulls.distances(q) <= meshes.distances(q) + 1e-6)  # GJK's tolerance


def test_the_self_pairs_include_those_the_primitives_could_not_keep(panda_model):
    exact = ExactDistances(panda_model)
    links = {frozenset((p.first_link, p.second_link)) for p in exact.pairs} | \
        {frozenset((p.first_link, p.second_link)) for p in exact.touching}
    expected = {frozenset(p) for p in panda_model.self_pairs} | \
        {frozenset(p) for p in panda_model.excluded_pairs["neutral overlap"]}
    assert links == expected and all(p.kind == "self" for p in exact.pairs)
    q0 = panda_model.robot.neutral()
    assert np.all(exact.distances(q0) > 0)


def test_bad_trajectories_are_refused(panda_model):
    exact = ExactDistances(panda_model)
    with pytest.raises(ProblemError, match=r"q \(trajectory\) must have shape"):
        exact.along(np.zeros((3, 5)))
    with pytest.raises(ProblemError, match="times"):
        exact.along(np.zeros((3, 7)), times=[0.0, 1.0])
