"""d(q, p): its Jacobian against finite differences, the CasADi function against the same
formulas on Pinocchio's numbers, the primitives' distances against coal's exact mesh
distances (never above them), and the obstacle poses as run-time parameters."""

import numpy as np
import pytest

from mpc.exceptions import ProblemError
from mpc.world.collision_model import robot_collision_model
from mpc.world.distances import CollisionDistances
from mpc.world.exact import ExactDistances
from mpc.world.scene import Box, Capsule, Cylinder, HalfSpace, Scene, Sphere
from toolkit.robot import load_robot

#: One obstacle of each shape around the arms' workspaces.
SCENE = Scene((
    HalfSpace("table", position=(0, 0, -0.2)),
    Box("box", size=(0.2, 0.3, 0.4), position=(0.45, 0.1, 0.2),
        rotation=np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])),
    Sphere("ball", radius=0.08, position=(0.3, -0.3, 0.5)),
    Capsule("pole", radius=0.04, length=0.6, position=(-0.3, 0.3, 0.3)),
    Cylinder("can", radius=0.06, length=0.3, position=(-0.2, -0.4, 0.2)),
))


@pytest.fixture(scope="module")
def models(ur5):
    return {"panda": robot_collision_model(load_robot("panda")), "ur5": robot_collision_model(ur5)}


@pytest.fixture(scope="module")
def distances(models):
    return {name: CollisionDistances(model, SCENE) for name, model in models.items()}


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_the_pairs_are_self_pairs_then_moving_links_against_obstacles(name, models, distances):
    model, d = models[name], distances[name]
    n_self = sum(len(model.primitives_of(a)) * len(model.primitives_of(b)) for a, b in model.self_pairs)
    moving = [p for p in model.primitives if p.link in model.moving_links()]
    assert d.size == n_self + len(moving) * len(SCENE) == d.function.numel_out(0)
    assert [p.kind for p in d.pairs] == ["self"] * n_self + ["obstacle"] * (d.size - n_self)
    assert d.fixed_links == tuple(set(model.links) - set(model.moving_links()))
    assert d.function.size1_in(1) == d.parameter_size == 12 * len(SCENE)


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_the_jacobian_matches_finite_differences(name, distances, rng):
    d = distances[name]
    robot = d.model.robot
    h = 1e-6
    for _ in range(8):
        q, p = robot.random_configuration(rng), d.parameters()
        value, J = d.jacobian_at(q, p)
        assert np.allclose(value, d(q, p))
        fd = np.column_stack([(d(q + h * e, p) - d(q - h * e, p)) / (2 * h) for e in np.eye(robot.nq)])
        assert np.max(np.abs(J - fd)) < 1e-6, d.pairs[int(np.argmax(np.max(np.abs(J - fd), axis=1)))]


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_the_symbolic_distances_equal_the_numeric_ones(name, distances, rng):
    d = distances[name]
    for _ in range(10):
        q = d.model.robot.random_configuration(rng)
        assert np.allclose(d(q), d.numeric(q), rtol=0, atol=1e-12)


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_primitive_distances_are_at_most_the_exact_mesh_distances(name, models, distances, rng):
    """Per pair of links (or link and obstacle): the smallest primitive distance is at most
    coal's smallest distance between the meshes (1e-6 m: coal's and the norm's tolerances)."""
    d, exact = distances[name], ExactDistances(models[name], SCENE)
    compared = set()
    for _ in range(12):
        q = d.model.robot.random_configuration(rng)
        mesh: dict = {}
        for pair, value in zip(exact.pairs, exact.distances(q)):
            key = frozenset((pair.first_link, pair.second_link))
            mesh[key] = min(mesh.get(key, np.inf), value)
        for pair, value in zip(d.pairs, d(q)):
            key = frozenset((pair.first_link, pair.second_link))
            assert value <= mesh[key] + 2e-6, (str(pair), value, mesh[key])
            compared.add(key)
    assert len(compared) == len({frozenset((p.first_link, p.second_link)) for p in d.pairs})


def test_obstacle_poses_are_run_time_parameters(models):
    """A moved obstacle through p gives the distances of a scene built with it there."""
    model = models["panda"]
    d = CollisionDistances(model, SCENE, self_collision=False)
    moved = Scene(tuple(o if o.name != "ball" else Sphere("ball", radius=0.08, position=(0.1, 0.2, 0.6))
                        for o in SCENE))
    q = model.robot.neutral()
    assert np.allclose(d(q, moved.parameters()), CollisionDistances(model, moved, self_collision=False)(q))
    assert not np.allclose(d(q, moved.parameters()), d(q))


def test_self_collision_only_and_obstacles_only(models):
    model = models["ur5"]
    alone = CollisionDistances(model)
    assert alone.parameter_size == 0 and alone.size == len(model.self_pairs)
    assert alone.closest(model.robot.neutral())[1].kind == "self"
    nothing = CollisionDistances(model, self_collision=False)
    assert nothing.size == 0 and nothing.closest(model.robot.neutral()) == (float("inf"), None)


def test_bad_arguments_are_refused(distances):
    d = distances["ur5"]
    with pytest.raises(ProblemError, match="q must have shape"):
        d(np.zeros(3))
    with pytest.raises(ProblemError, match=r"p \(obstacle poses\) must have shape"):
        d(np.zeros(6), np.zeros(5))
    with pytest.raises(ProblemError, match="CollisionModel"):
        CollisionDistances("ur5")


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_pruned_pairs_never_come_within_the_bound(name, models, rng):
    # The bound is what a pair needs to matter: the margin of the constraint (here a generous 5 cm).
    beyond = 0.05
    full, pruned = CollisionDistances(models[name], SCENE), CollisionDistances(models[name], SCENE, prune_beyond=beyond)
    names = [str(p) for p in full.pairs]
    assert pruned.pruned and sorted(names) == sorted([str(p) for p in pruned.pairs + pruned.pruned])
    out = [names.index(str(p)) for p in pruned.pruned]
    kept = [names.index(str(p)) for p in pruned.pairs]
    robot = full.model.robot
    for _ in range(200):
        q = robot.random_configuration(rng)
        d = full(q)
        assert d[out].min() > beyond
        np.testing.assert_allclose(pruned(q), d[kept], atol=1e-12)


def test_a_moving_obstacle_is_never_pruned(models):
    from mpc.world.scene import ConstantVelocity

    far = Sphere("far", radius=0.05, position=(5.0, 0.0, 0.0))
    moving = Sphere("moving", radius=0.05, position=(5.0, 0.0, 0.0), motion=ConstantVelocity((-1.0, 0.0, 0.0)))
    d = CollisionDistances(models["ur5"], Scene((far, moving)), self_collision=False, prune_beyond=0.01)
    assert {p.second for p in d.pairs} == {"moving"} and {p.second for p in d.pruned} == {"far"}
