"""The collision model: every vertex of the URDF's collision geometry inside its link's
primitive, the self-collision pairs (adjacent, SRDF, neutral overlap left out and
reported), user primitives, and the errors."""

import coal
import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial import ConvexHull

from mpc.exceptions import ProblemError
from mpc.world import geometry as geo
from mpc.world.collision_model import (
    LinkCapsule,
    LinkSphere,
    collision_geometry,
    enclosing_capsule,
    enclosing_sphere,
    find_srdf,
    geometry_points,
    primitive_distance,
    robot_collision_model,
    srdf_disabled_pairs,
)
from toolkit.robot import load_robot


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


@pytest.fixture(scope="module")
def panda_model(panda):
    return robot_collision_model(panda)


@pytest.fixture(scope="module")
def ur5_model(ur5):
    return robot_collision_model(ur5)


def _inside(primitive, points):
    """Signed distances of link-frame points to a primitive (≤ 0: inside)."""
    zero, eye = np.zeros(3), np.eye(3)
    if primitive.kind == "sphere":
        return np.array([geo.norm(geo.NUMERIC, p - primitive.center) for p in points]) - primitive.radius
    a, b = primitive.world(zero, eye)
    return np.array([geo.point_segment(geo.NUMERIC, p, a, b) for p in points]) - primitive.radius


@pytest.mark.parametrize("name", ["panda_model", "ur5_model"])
def test_every_vertex_of_the_collision_geometry_is_inside_its_primitive(name, request):
    model = request.getfixturevalue(name)
    assert model.links and len(model.primitives) == len(model.links)
    for link in model.links:
        (primitive,) = model.primitives_of(link)
        points = model.geometry_points(link)
        assert len(points) >= 8
        assert np.max(_inside(primitive, points)) <= 1e-12, link


def test_panda_has_its_links_hand_and_fingers(panda_model, panda):
    assert len(panda_model.geometry.geometryObjects) == 17
    assert {f"panda_link{i}" for i in range(8)} | {"panda_hand", "panda_leftfinger", "panda_rightfinger"} \
        == set(panda_model.links)
    assert panda_model.moving_links() == panda_model.links[1:] and panda_model.joint_of("panda_link0") == 0
    assert all(o.parentJoint < panda.model.njoints for o in panda_model.geometry.geometryObjects)


def test_the_geometry_follows_the_robot_model(panda):
    """Collision objects sit where the URDF puts them for the robot's own q (fingers locked)."""
    geometry = collision_geometry(panda)
    q = panda.random_configuration(np.random.default_rng(3))
    data, gdata = panda.model.createData(), pin.GeometryData(geometry)
    pin.updateGeometryPlacements(panda.model, data, geometry, gdata, q)
    full = pin.buildModelFromUrdf(str(panda.urdf_path))
    full_geometry = pin.buildGeomFromUrdf(full, str(panda.urdf_path), pin.GeometryType.COLLISION,
                                          package_dirs=[str(p) for p in panda.package_dirs])
    q_full = pin.neutral(full)
    q_full[:7] = q
    full_gdata = pin.GeometryData(full_geometry)
    pin.updateGeometryPlacements(full, full.createData(), full_geometry, full_gdata, q_full)
    for k in range(geometry.ngeoms):
        assert np.allclose(gdata.oMg[k].homogeneous, full_gdata.oMg[k].homogeneous, atol=1e-12)


def test_self_pairs_leave_out_adjacent_srdf_and_neutral_overlaps(panda_model):
    excluded = panda_model.excluded_pairs
    assert ("panda_link0", "panda_link1") in excluded["adjacent"]
    assert ("panda_hand", "panda_leftfinger") in excluded["adjacent"]  # the same body (fingers locked)
    disabled = srdf_disabled_pairs(panda_model.srdf)
    assert len(disabled) == 35 and all(frozenset(p) in disabled for p in excluded["srdf"])
    kept = set(panda_model.self_pairs)
    assert not kept & {p for pairs in excluded.values() for p in pairs}
    assert all(frozenset(p) not in disabled for p in kept)
    n = len(panda_model.links)
    assert len(kept) + sum(len(v) for v in excluded.values()) == n * (n - 1) // 2
    assert ("panda_link0", "panda_hand") in kept


def test_pairs_overlapping_at_the_reference_posture_are_reported(panda, panda_model):
    data = panda.model.createData()
    pin.framesForwardKinematics(panda.model, data, panda.neutral())

    def world(p):
        M = data.oMf[panda.model.getFrameId(p.link)]
        return p.world(np.asarray(M.translation), np.asarray(M.rotation))

    for first, second in panda_model.excluded_pairs["neutral overlap"]:
        (p1,), (p2,) = panda_model.primitives_of(first), panda_model.primitives_of(second)
        assert primitive_distance(geo.NUMERIC, p1, world(p1), p2, world(p2)) < 0
    for first, second in panda_model.self_pairs:
        (p1,), (p2,) = panda_model.primitives_of(first), panda_model.primitives_of(second)
        assert primitive_distance(geo.NUMERIC, p1, world(p1), p2, world(p2)) >= 0
    middle = 0.5 * (panda.model.lowerPositionLimit + panda.model.upperPositionLimit)
    elsewhere = robot_collision_model(panda, reference=middle)
    assert set(elsewhere.self_pairs) | set(elsewhere.excluded_pairs["neutral overlap"]) \
        == set(panda_model.self_pairs) | set(panda_model.excluded_pairs["neutral overlap"])


def test_the_srdf_is_found_beside_or_in_the_srdf_folder(panda, ur5, tmp_path):
    assert find_srdf(panda.urdf_path).name == "panda.srdf"
    assert find_srdf(ur5.urdf_path).name == "ur5.srdf"  # ur5_robot.urdf
    assert find_srdf(tmp_path / "robot.urdf") is None
    (tmp_path / "robot.srdf").write_text('<robot name="r"><disable_collisions link1="a" link2="b"/></robot>')
    assert srdf_disabled_pairs(find_srdf(tmp_path / "robot.urdf")) == {frozenset(("a", "b"))}
    (tmp_path / "bad.srdf").write_text("<robot><disable_collisions link1='a'/></robot>")
    with pytest.raises(ProblemError, match="link1 and link2"):
        srdf_disabled_pairs(tmp_path / "bad.srdf")


def test_without_the_srdf_more_pairs_are_kept(ur5, ur5_model):
    bare = robot_collision_model(ur5, srdf=False)
    assert bare.srdf is None and not bare.excluded_pairs["srdf"]
    assert set(bare.self_pairs) > set(ur5_model.self_pairs)


def test_user_primitives_replace_the_fitted_ones(panda):
    mine = [LinkSphere("panda_hand", (0, 0, 0.05), 0.1), LinkSphere("panda_hand", (0, 0, 0.15), 0.06)]
    model = robot_collision_model(panda, primitives=mine)
    assert model.primitives_of("panda_hand") == mine
    assert model.primitive_name(model.primitives.index(mine[1])) == "panda_hand[1]"
    spheres = robot_collision_model(panda, shape="sphere")
    assert all(p.kind == "sphere" for p in spheres.primitives)


@pytest.mark.parametrize("make, match", [
    (lambda robot: robot_collision_model(robot, shape="ellipsoid"), "shape must be one of"),
    (lambda robot: robot_collision_model(robot, primitives=[LinkSphere("nowhere", (0, 0, 0), 0.1)]), "no such frame"),
    (lambda robot: robot_collision_model(robot, primitives=["sphere"]), "LinkSphere or LinkCapsule"),
    (lambda robot: LinkCapsule("panda_hand", (0, 0, 0), (0, 0, 0), 0.1), "must differ"),
    (lambda robot: LinkSphere("panda_hand", (0, 0, 0), -0.1), "radius"),
])
def test_bad_collision_model_input_is_refused(make, match, panda):
    with pytest.raises(ProblemError, match=match):
        make(panda)


def test_a_robot_without_collision_geometry_needs_primitives(planar):
    with pytest.raises(ProblemError, match="no collision geometry"):
        robot_collision_model(planar)
    link = planar.model.frames[-1].name
    model = robot_collision_model(planar, primitives=[LinkSphere(link, (0, 0, 0), 0.05)])
    assert model.links == [link] and not model.self_pairs


def test_enclosing_primitives_contain_every_point(rng):
    for _ in range(5):
        P = rng.normal(size=(60, 3)) * [0.3, 0.05, 0.05] @ pin.exp3(rng.normal(size=3)) + rng.normal(size=3)
        c, r = enclosing_sphere(P)
        a, b, rc = enclosing_capsule(P)
        assert np.max(np.linalg.norm(P - c, axis=1)) <= r + 1e-12
        assert np.max(_inside(LinkCapsule("x", a, b, rc), P)) <= 1e-12
        assert np.pi * rc**2 * np.linalg.norm(b - a) + 4 / 3 * np.pi * rc**3 < 4 / 3 * np.pi * r**3  # elongated


def test_round_shapes_are_covered_by_circumscribed_polytopes(rng):
    """Points on the surface of a sphere, a cylinder and a capsule are inside the hull of
    :func:`geometry_points` (so every primitive that contains those points contains the shape)."""
    u = rng.normal(size=(500, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    angle, z = rng.uniform(0, 2 * np.pi, 500), rng.uniform(-0.2, 0.2, 500)
    side = np.column_stack([0.1 * np.cos(angle), 0.1 * np.sin(angle), z])
    caps = np.column_stack([side[:, :2] * rng.uniform(0, 1, (500, 1)), np.sign(z) * 0.2])
    ends = 0.1 * u + np.column_stack([np.zeros((500, 2)), np.sign(z) * 0.2])
    for shape, surface in [(coal.Sphere(0.1), 0.1 * u), (coal.Cylinder(0.1, 0.4), np.vstack([side, caps])),
                           (coal.Capsule(0.1, 0.4), np.vstack([side, ends]))]:
        hull = ConvexHull(geometry_points(pin.GeometryObject("x", 0, 0, pin.SE3.Identity(), shape)))
        assert np.max(surface @ hull.equations[:, :3].T + hull.equations[:, 3]) <= 1e-12
    box = geometry_points(pin.GeometryObject("b", 0, 0, pin.SE3.Identity(), coal.Box(0.1, 0.2, 0.3)))
    assert np.allclose(np.abs(box), [0.05, 0.1, 0.15])


def test_a_link_that_shares_its_name_with_a_joint_gets_its_primitive():
    """z1's fixed joint 'gripperStator' and its link of that name: the link's body frame."""
    z1 = load_robot("z1")
    model = robot_collision_model(z1)
    assert "gripperStator" in model.links
    frame = z1.model.frames[z1.frame_id("gripperStator")]
    assert frame.type == pin.FrameType.BODY and model.joint_of("gripperStator") == frame.parentJoint
