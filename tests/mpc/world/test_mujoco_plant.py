"""The MuJoCo plant: the same rigid bodies as Pinocchio's model (M(q), G(q), C q̇ + G,
armature, locked joints by name), the same free motion as toolkit's plant within
integration error, the scene's obstacles as geoms, contacts counted (a box, a moving ball,
self-contacts as coal's convex hulls see them), the plant protocol and its bad input."""

import sys

import numpy as np
import pinocchio as pin
import pytest

from mpc.exceptions import ProblemError
from mpc.world.collision_model import robot_collision_model
from mpc.world.exact import ExactDistances
from mpc.world.mujoco_plant import MujocoPlant, import_mujoco, mujoco_urdf
from mpc.world.scene import (Box, Capsule, ConstantVelocity, Cylinder, HalfSpace, Scene, Sphere, Waypoints,
                             bundled_scene_dir, load_scene)
from toolkit import dynamics
from toolkit.dynamics import JointFriction
from toolkit.plant import Plant
from toolkit.protocols import PlantProtocol
from toolkit.robot import load_robot

pytest.importorskip("mujoco")

SCENES = bundled_scene_dir()
#: Panda's posture with the hand 0.28 m above the table, pointing down.
PANDA_Q = np.array([0.0, 0.3, 0.0, -1.8, 0.0, 2.1, 0.8])


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


def _pinocchio(robot, q, v):
    M = np.asarray(pin.crba(robot.model, robot.data, q))
    return (np.triu(M) + np.triu(M, 1).T, np.asarray(pin.computeGeneralizedGravity(robot.model, robot.data, q)),
            np.asarray(pin.nonLinearEffects(robot.model, robot.data, q, v)))


@pytest.mark.parametrize("name", ["panda", "ur5", "planar_2dof"])
def test_mass_matrix_gravity_and_bias_are_pinocchios(name, rng):
    robot = load_robot(name)
    plant = MujocoPlant(robot, 0.05)
    for _ in range(10):
        q, v = robot.random_configuration(rng), rng.normal(size=robot.nv)
        M, G, h = _pinocchio(robot, q, v)
        np.testing.assert_allclose(plant.mass_matrix(q), M, rtol=0, atol=1e-10 * max(1.0, np.abs(M).max()))
        np.testing.assert_allclose(plant.gravity(q), G, rtol=0, atol=1e-10 * max(1.0, np.abs(G).max()))
        np.testing.assert_allclose(plant.bias(q, v), h, rtol=0, atol=1e-10 * max(1.0, np.abs(h).max()))


def test_the_side_datas_armature_and_gravity_are_carried_over(planar, rng):
    plant = MujocoPlant(planar, 0.1)
    np.testing.assert_array_equal(plant.model.dof_armature, planar.model.armature)  # 99 kg m² per joint
    np.testing.assert_array_equal(plant.model.opt.gravity, planar.model.gravity.linear)  # -y: the arm's plane
    bare_model = planar.model.copy()
    bare_model.armature = np.zeros(planar.nv)
    bare = MujocoPlant(planar.with_model(bare_model), 0.1)
    q = planar.random_configuration(rng)
    np.testing.assert_allclose(plant.mass_matrix(q) - bare.mass_matrix(q), np.diag(planar.model.armature),
                               atol=1e-9)


def test_damping_is_the_plants_friction_not_the_urdfs(panda):
    assert "damping=" in panda.urdf_path.read_text()  # panda's URDF has joint damping...
    assert np.all(MujocoPlant(panda, 0.05).model.dof_damping == 0)  # ...which Pinocchio's ABA ignores
    plant = MujocoPlant(panda, 0.05, friction=JointFriction(viscous=np.arange(7.0), coulomb=0.5))
    np.testing.assert_array_equal(plant.model.dof_damping, np.arange(7.0))
    np.testing.assert_array_equal(plant.model.dof_frictionloss, np.full(7, 0.5))


def test_viscous_friction_moves_as_toolkits_plant(planar, rng):
    friction = JointFriction(viscous=[30.0, 10.0])
    x0 = np.concatenate([planar.random_configuration(rng), [1.0, -2.0]])
    ours, theirs = (MujocoPlant(planar, 0.1, friction=friction), Plant(planar, 0.1, integrator="adaptive",
                                                                       friction=friction))
    ours.reset(x0), theirs.reset(x0)
    for _ in range(5):
        np.testing.assert_allclose(ours.make_step([5.0, -3.0]), theirs.make_step([5.0, -3.0]), atol=1e-9)


def test_locked_joints_are_left_out_by_name(panda):
    plant = MujocoPlant(panda, 0.05)
    mj = import_mujoco()
    names = [mj.mj_id2name(plant.model, mj.mjtObj.mjOBJ_JOINT, j) for j in range(plant.model.njnt)]
    assert names == panda.joint_names and plant.model.nq == 7
    assert 'name="panda_finger_joint1" type="fixed"' in mujoco_urdf(panda)
    assert ".dae" not in mujoco_urdf(panda) and "package://" not in mujoco_urdf(panda)
    fingers = load_robot("panda", locked_joints=())
    free_fingers = MujocoPlant(fingers, 0.05)
    assert free_fingers.model.nq == 9
    q = fingers.random_configuration(np.random.default_rng(0))
    np.testing.assert_allclose(free_fingers.mass_matrix(q), _pinocchio(fingers, q, np.zeros(9))[0], atol=1e-10)


@pytest.mark.parametrize("name", ["panda", "ur5", "planar_2dof"])
def test_free_motion_is_toolkits_within_integration_error(name):
    """Zero torque from a random state for 1 s: MuJoCo's RK4 at 1 ms against toolkit's plant
    with DOP853 at 1e-10 tolerances. RK4's global error scales as h⁴ (times the growth of
    errors along the motion, large for a 7-DoF arm falling freely), so the tolerance is
    1e-5 rad (rad/s), and a 4x smaller step must shrink the error by at least 4³ or down to
    the reference's own accuracy (1e-9)."""
    robot = load_robot(name)
    rng = np.random.default_rng(3)
    x0 = np.concatenate([robot.random_configuration(rng), rng.normal(scale=0.5, size=robot.nv)])
    zero = np.zeros(robot.nv)
    reference = Plant(robot, 0.05, integrator="adaptive")
    reference.reset(x0)
    X = np.array([reference.make_step(zero) for _ in range(20)])
    errors = []
    for timestep in (1e-3, 2.5e-4):
        plant = MujocoPlant(robot, 0.05, timestep=timestep, self_collision=False)
        plant.reset(x0)
        errors.append(np.abs(np.array([plant.make_step(zero) for _ in range(20)]) - X).max())
    assert errors[0] < 1e-5
    assert errors[1] < errors[0] / 4**3 or errors[1] < 1e-9


def test_the_hold_and_the_substeps(planar):
    plant = MujocoPlant(planar, 0.1, timestep=0.03)
    assert plant.substeps == 4 and plant.model.opt.timestep == pytest.approx(0.025)
    assert isinstance(plant, PlantProtocol)
    x0 = np.array([0.1, 0.2, 0.0, 0.0])
    np.testing.assert_array_equal(plant.reset(x0), x0)
    plant.make_step([100.0, 0.0])
    assert plant.t == pytest.approx(0.1) and plant.data.time == pytest.approx(0.1)
    np.testing.assert_array_equal(plant.data.qfrc_applied, [100.0, 0.0])


def test_obstacles_become_geoms(panda):
    scene = Scene((HalfSpace("table"), Box("box", size=[0.1, 0.2, 0.3], position=[0.5, 0, 0.15]),
                   Capsule("pole", radius=0.02, length=0.4, position=[0.3, 0.3, 0.5]),
                   Cylinder("can", radius=0.03, length=0.1, position=[0.3, -0.3, 0.5],
                            rotation=pin.rpy.rpyToMatrix(0.3, 0.2, 0.1)),
                   Sphere("ball", radius=0.05, motion=ConstantVelocity([0.0, 0.1, 0.0]), position=[0.4, 0, 0.6])))
    plant = MujocoPlant(panda, 0.05, scene=scene)
    model = plant.model
    sizes = {name: model.geom(f"obstacle:{name}").size for name in scene.names}
    np.testing.assert_allclose(sizes["box"], [0.05, 0.1, 0.15])
    np.testing.assert_allclose(sizes["pole"][:2], [0.02, 0.2])
    np.testing.assert_allclose(sizes["can"][:2], [0.03, 0.05])
    np.testing.assert_allclose(sizes["ball"][0], 0.05)
    np.testing.assert_allclose(plant.data.geom_xmat[model.geom("obstacle:can").id].reshape(3, 3),
                               scene["can"].rotation, atol=1e-12)
    assert model.nmocap == 1
    plant.make_step(dynamics.gravity(panda, plant.x[:7]))
    np.testing.assert_allclose(plant.data.mocap_pos[0], [0.4, 0.005, 0.6])
    shelf = MujocoPlant(panda, 0.05, scene=load_scene(SCENES / "shelf.toml"))
    assert shelf.model.ngeom == plant.model.ngeom - len(scene) + len(shelf.scene)
    with pytest.raises(ProblemError, match="planes cannot move"):
        MujocoPlant(panda, 0.05, scene=Scene((HalfSpace("floor", motion=ConstantVelocity([0, 0, 1])),)))


def _fall(plant, robot, steps, torque=None):
    plant.reset(np.concatenate([PANDA_Q, np.zeros(robot.nv)]))
    for _ in range(steps):
        plant.make_step(np.zeros(robot.nv) if torque is None else torque(plant.x[:robot.nv]))
    return plant


def test_a_contact_is_counted_when_the_arm_falls_into_a_box(panda):
    tcp = np.asarray(dynamics.frame_placement(panda, PANDA_Q, "panda_hand_tcp")[0]).ravel()
    box = Box("box", size=[0.3, 0.3, 0.1], position=tcp - [0.0, 0.0, 0.15])  # its top 0.1 m below the fingertips
    assert _fall(MujocoPlant(panda, 0.05), panda, 10).contacts == []  # no box: a fall, no contact
    plant = _fall(MujocoPlant(panda, 0.05, scene=Scene((box,))), panda, 10)
    assert plant.contacts and {c.kind for c in plant.contacts} == {"obstacle"}
    first = plant.contacts[0]
    assert first.second == "box" and first.first in ("panda_leftfinger", "panda_rightfinger", "panda_hand")
    assert 0 < first.step == int(np.ceil(first.time / 0.05 - 1e-9)) and first.depth >= 0
    summary = plant.contact_summary()
    assert summary["contacts"] == plant.contact_count == summary["obstacle"] and summary["self"] == 0
    # The box holds the hand up: the fingertips stay within a few mm of its top.
    tip = np.asarray(dynamics.frame_placement(panda, plant.x[:7], "panda_hand_tcp")[0]).ravel()
    assert tip[2] > box.position[2] + 0.05 - 0.03


def test_a_moving_ball_hits_the_held_arm_when_it_arrives(panda):
    tcp = np.asarray(dynamics.frame_placement(panda, PANDA_Q, "panda_hand_tcp")[0]).ravel()
    ball = Sphere("ball", radius=0.05, motion=Waypoints([0.0, 1.0], [tcp + [0.0, 0.6, 0.0], tcp]))
    plant = _fall(MujocoPlant(panda, 0.05, scene=Scene((ball,))), panda, 20,
                  torque=lambda q: dynamics.gravity(panda, q))
    assert plant.contacts and all(c.second == "ball" for c in plant.contacts)
    assert 0.5 < plant.contacts[0].time <= 1.0  # the ball is 0.6 m away at 0.6 m/s
    # A ball through the fixed base: MuJoCo's mocap and world bodies need an explicit pair.
    through = Sphere("ball", radius=0.05, motion=Waypoints([0.0, 1.0], [[0.0, 0.6, 0.05], [0.0, 0.0, 0.05]]))
    plant = _fall(MujocoPlant(panda, 0.05, scene=Scene((through,))), panda, 20,
                  torque=lambda q: dynamics.gravity(panda, q))
    assert {c.first for c in plant.contacts} == {"panda_link0"}


@pytest.mark.slow
def test_self_contacts_are_those_of_coals_convex_hulls(ur5):
    """At random configurations, the link pairs MuJoCo finds in contact are the pairs whose
    convex hulls coal finds at distance <= 0 (both collide meshes as their hulls)."""
    exact = ExactDistances(robot_collision_model(ur5), convex_hulls=True)
    plant = MujocoPlant(ur5, 0.05)
    rng = np.random.default_rng(0)
    touching = 0
    for _ in range(60):
        q = ur5.random_configuration(rng)
        plant.reset(np.concatenate([q, np.zeros(ur5.nv)]))
        assert all(c.step == 0 and c.kind == "self" for c in plant.contacts)
        ours = {frozenset((c.first, c.second)) for c in plant.contacts}
        coal = {frozenset((p.first_link, p.second_link)) for p, d in zip(exact.pairs, exact.distances(q)) if d <= 0}
        assert ours == coal
        touching += bool(ours)
    assert touching > 5
    assert MujocoPlant(ur5, 0.05, self_collision=False).model.npair == 0


def test_the_srdfs_disabled_pairs_never_touch(panda):
    """Panda's link5 and link7 overlap at q = 0 (the SRDF disables the pair): no contact."""
    plant = MujocoPlant(panda, 0.05)
    assert plant.contacts == []
    mj = import_mujoco()
    pairs = {frozenset(plant.model.geom(int(g)).name for g in (plant.model.pair_geom1[k], plant.model.pair_geom2[k]))
             for k in range(plant.model.npair)}
    assert frozenset(("panda_link5", "panda_link7")) not in pairs
    assert frozenset(("panda_link1", "panda_link2")) not in pairs  # adjacent
    assert frozenset(("panda_link2", "panda_link7")) in pairs
    assert mj.mj_name2id(plant.model, mj.mjtObj.mjOBJ_GEOM, "panda_link0") >= 0


def test_noise_is_seeded(planar):
    x0 = np.array([0.1, 0.2, 0.0, 0.0])
    runs = [MujocoPlant(planar, 0.1, noise_std=[0.1, 0.1, 0, 0], seed=4).reset(x0) for _ in range(2)]
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.allclose(runs[0], x0) and np.all(runs[0][2:] == 0)


@pytest.mark.parametrize("kwargs, match", [
    (dict(dt=-0.1), "MujocoPlant.dt"),
    (dict(timestep=0.0), "MujocoPlant.timestep"),
    (dict(integrator="rk45"), "MujocoPlant.integrator"),
    (dict(noise_std=-1.0), "MujocoPlant.noise_std"),
    (dict(seed=-1), "MujocoPlant.seed"),
    (dict(scene="table"), "MujocoPlant.scene"),
    (dict(friction=0.1), "MujocoPlant.friction"),
])
def test_bad_input_names_the_parameter(planar, kwargs, match):
    with pytest.raises(ProblemError, match=match):
        MujocoPlant(planar, **{"dt": 0.1, **kwargs})


def test_a_floating_base_and_a_missing_mujoco_are_refused(ur5_free_flyer, planar, monkeypatch):
    with pytest.raises(ProblemError, match="fixed base"):
        MujocoPlant(ur5_free_flyer, 0.05)
    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(ProblemError, match="pip install mujoco"):
        MujocoPlant(planar, 0.1)
