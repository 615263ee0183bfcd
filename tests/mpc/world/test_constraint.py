"""The collision constraint: the configuration-constraint protocol, its bounds and
parameters, the start check naming the pair, and coal's closest approach (the same with
the primitives' pruning as without)."""

import numpy as np
import pytest

from mpc.exceptions import ProblemError
from mpc.formulation.problem import ConfigurationConstraint
from mpc.world.collision_model import robot_collision_model
from mpc.world.constraint import DEFAULT_MARGIN, CollisionConstraint, contact_phrase
from mpc.world.exact import ExactDistances
from mpc.world.scene import Box, ConstantVelocity, HalfSpace, Scene, Sphere
from toolkit.robot import load_robot

SCENE = Scene((HalfSpace("table", position=(0, 0, -0.05)), Box("box", size=(0.12, 0.12, 0.26),
                                                                position=(0.28, -0.3, 0.13))))


@pytest.fixture(scope="module")
def model():
    return robot_collision_model(load_robot("panda"))


@pytest.fixture(scope="module")
def constraint(model):
    return CollisionConstraint(model, SCENE, margin=0.02)


def test_it_is_a_configuration_constraint_with_the_distances_as_h(constraint, model):
    assert isinstance(constraint, ConfigurationConstraint)
    assert constraint.nq == model.robot.nq
    assert constraint.size == constraint.distances.size == constraint.function.numel_out(0)
    assert constraint.parameter_size == 12 * len(SCENE) == constraint.function.numel_in(1)
    assert np.array_equal(constraint.lower, np.full(constraint.size, 0.02))
    assert not constraint.moving
    q = model.robot.neutral()
    assert np.allclose(np.asarray(constraint.function(q, SCENE.parameters())).reshape(-1),
                       constraint.distances(q, SCENE.parameters()))
    info = constraint.describe()
    assert info["obstacles"] == ["table", "box"] and info["margin"] == 0.02
    assert info["obstacle_pairs"] + info["self_pairs"] == constraint.size


def test_without_pairs_or_with_a_negative_margin_it_is_refused(model):
    with pytest.raises(ProblemError, match="no pair"):
        CollisionConstraint(model, None, self_collision=False)
    with pytest.raises(ProblemError, match="margin"):
        CollisionConstraint(model, SCENE, margin=-0.01)
    assert CollisionConstraint(model.robot, SCENE).margin == DEFAULT_MARGIN


def test_moving_obstacles_give_their_poses_at_the_times(model):
    ball = Sphere("ball", radius=0.05, position=(0.4, 0.5, 0.4), motion=ConstantVelocity((0.0, -0.5, 0.0)))
    c = CollisionConstraint(model, Scene((ball,)), self_collision=False)
    assert c.moving
    S = c.parameter_trajectory([0.0, 1.0, 2.0])
    assert S.shape == (3, 12)
    assert np.allclose(S[:, :3], [[0.4, 0.5, 0.4], [0.4, 0.0, 0.4], [0.4, -0.5, 0.4]])


def test_a_start_inside_an_obstacle_is_refused_naming_the_pair(model):
    hand = np.array([0.3, 0.0, 0.6])
    c = CollisionConstraint(model, Scene((Sphere("blob", radius=0.25, position=hand),)), self_collision=False)
    q = model.robot.neutral()
    with pytest.raises(ProblemError, match=r"x0 is in collision: link '\w+' .* obstacle 'blob'"):
        c.check(q, 0.0, "x0")
    CollisionConstraint(model, SCENE).check(q, 0.0, "x0")  # clear: no error


def test_the_closest_approach_with_pruning_equals_every_pair_asked(constraint, model, rng):
    robot = model.robot
    Q = np.array([robot.random_configuration(rng) for _ in range(12)])
    t = np.linspace(0.0, 1.1, 12)
    pruned = constraint.closest_approach(Q, t)
    full = ExactDistances(model, SCENE).along(Q, t)
    assert pruned.min_distance == pytest.approx(full.min_distance, abs=1e-9)
    assert np.allclose(pruned.distances, full.distances, atol=1e-9)
    assert pruned.pair == full.pair and pruned.time == full.time


def test_a_contact_reads_as_link_obstacle_and_depth(constraint):
    pair = next(p for p in constraint.pairs if p.kind == "obstacle")
    assert "0.01 m inside obstacle" in contact_phrase(pair, -0.01)
    assert "0.02 m from obstacle" in contact_phrase(pair, 0.02)
    self_pair = next(p for p in constraint.pairs if p.kind == "self")
    assert contact_phrase(self_pair, 0.1).endswith(f"link '{self_pair.second_link}' ({self_pair.second})")


def test_pairs_out_of_reach_are_left_out_unless_every_pair_is(model):
    pruned, full = CollisionConstraint(model, SCENE, margin=0.02, prune=True), CollisionConstraint(model, SCENE,
                                                                                                   margin=0.02)
    assert full.distances.pruned == () and pruned.distances.pruned
    assert pruned.size + len(pruned.distances.pruned) == full.size
    assert pruned.describe()["pruned_pairs"] == len(pruned.distances.pruned)
    far = CollisionConstraint(model, Scene((Sphere("far", radius=0.05, position=(5.0, 0.0, 0.0)),)),
                              self_collision=False, prune=True)
    assert far.size > 0 and far.distances.pruned == ()  # all out of reach: kept, the constraint stays posed
