"""A posture clear of the obstacles: it still reaches the target, keeps the margin, and is
the given one when that is clear already."""

from pathlib import Path

import numpy as np
import pytest

from mpc.presets.problems import joint_space_problem
from mpc.world.constraint import CollisionConstraint
from mpc.world.postures import clear_posture
from mpc.world.scene import Scene, Sphere, load_scene
from toolkit.dynamics import frame_placement
from toolkit.inverse_kinematics import frame_inverse_kinematics
from toolkit.robot import load_robot

SCENES = Path(__file__).resolve().parents[3] / "scenes"
TARGET = np.array([0.5, 0.0, 0.2])


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="module")
def ik_posture(panda):
    m = panda.model
    q0 = joint_space_problem(panda).x0[:panda.nq]  # reach_problem's start
    ik = frame_inverse_kinematics(panda, TARGET, frame=panda.end_effector, q_init=q0, q_min=m.lowerPositionLimit,
                                  q_max=m.upperPositionLimit)
    assert ik.success
    return ik.q, q0


def test_a_posture_in_the_box_is_moved_clear_from_the_motion_start_and_still_reaches(panda, ik_posture):
    ik_posture, start = ik_posture
    c = CollisionConstraint(panda, load_scene(SCENES / "table_box.toml"), margin=0.01)
    s = c.scene.parameters()
    assert c.distances.closest(ik_posture, s)[0] < c.margin  # the inverse kinematics ignores the world
    m = panda.model
    cleared = clear_posture(c, ik_posture, panda.end_effector, TARGET, q_min=m.lowerPositionLimit,
                            q_max=m.upperPositionLimit, starts=[start])
    assert cleared.success and cleared.moved
    assert cleared.min_distance >= c.margin - 1e-6
    assert np.min(c.distances(cleared.q, s)) >= c.margin - 1e-6
    position = np.asarray(frame_placement(panda, cleared.q, panda.end_effector)[0]).reshape(-1)
    assert np.linalg.norm(position - TARGET) < 1e-5 and cleared.frame_error < 1e-5
    assert np.all(cleared.q >= m.lowerPositionLimit - 1e-9) and np.all(cleared.q <= m.upperPositionLimit + 1e-9)


def test_a_clear_posture_is_kept(panda, ik_posture):
    ik_posture = ik_posture[0]
    c = CollisionConstraint(panda, Scene((Sphere("far", radius=0.05, position=(-1.0, 1.0, 1.5)),)),
                            self_collision=False)
    kept = clear_posture(c, ik_posture, panda.end_effector, TARGET)
    assert kept.success and not kept.moved and np.array_equal(kept.q, ik_posture)


def test_a_pair_that_always_overlaps_the_margin_keeps_its_distance_at_the_start(ur5):
    """UR5's shoulder capsule reaches below the table it stands on at every posture: no
    posture keeps the margin, but one keeps the start's distance for that pair."""
    c = CollisionConstraint(ur5, load_scene(SCENES / "table_box.toml"), margin=0.01)
    s = c.scene.parameters()
    start = joint_space_problem(ur5).x0[:ur5.nq]
    shoulder = [k for k, p in enumerate(c.pairs) if p.first_link == "shoulder_link" and p.second == "table"]
    assert np.all(c.distances(start, s)[shoulder] < c.margin)
    m = ur5.model
    target = np.array([0.5, 0.0, 0.4])
    ik = frame_inverse_kinematics(ur5, target, frame="tool0", q_init=start, q_min=m.lowerPositionLimit,
                                  q_max=m.upperPositionLimit)
    cleared = clear_posture(c, ik.q, "tool0", target, q_min=m.lowerPositionLimit, q_max=m.upperPositionLimit,
                            starts=[start], relative_to=start)
    assert cleared.success and cleared.frame_error < 1e-5
    lower = np.minimum(c.margin, c.distances(start, s))
    assert np.all(c.distances(cleared.q, s) >= lower - 1e-6)
