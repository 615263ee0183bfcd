"""Continuous joints in the angle chart: the rebuilt model has nq = nv and exactly the
physics of Pinocchio's own URDF model at q = integrate(q_neutral, θ) = (cos θ, sin θ):
M(q), RNEA, ABA, frame and geometry placements, on random states, for kinova and for a
hand-written URDF with continuous joints about x, y and an unaligned axis."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from mpc.exceptions import ProblemError
from mpc.formulation.model import robot_model
from toolkit import dynamics
from toolkit.continuous_joints import angle_chart_model
from toolkit.control_laws import RobotDynamics
from toolkit.exceptions import DimensionError, ParameterError
from toolkit.robot import load_robot, load_urdf
from toolkit.simulation import TrackingExperiment
from toolkit.visualization import animate

LINK = """
  <link name="{name}">
    <inertial><origin xyz="{com}" rpy="0.1 -0.2 0.3"/><mass value="{mass}"/>
      <inertia ixx="{i}" ixy="0.001" ixz="0" iyy="{i}" iyz="0.002" izz="{iz}"/></inertial>
    <visual><origin xyz="0 0 0.1"/><geometry><box size="0.05 0.05 0.2"/></geometry></visual>
  </link>"""
JOINT = """
  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>
    <origin xyz="{xyz}" rpy="0.2 0.1 -0.3"/><axis xyz="{axis}"/>
    <limit effort="{effort}" velocity="{velocity}"{bounds}/><dynamics damping="0.3" friction="0.1"/></joint>"""
#: (name, type, axis, effort N m or N, velocity rad/s or m/s); Pinocchio builds them as
#: JointModelRUBX, RUBY, RX, RevoluteUnboundedUnaligned and PZ.
JOINTS = [("j_x", "continuous", "1 0 0", 30, 2.0), ("j_y", "continuous", "0 1 0", 20, 3.0),
          ("j_rev", "revolute", "1 0 0", 15, 4.0), ("j_skew", "continuous", "0 0.6 0.8", 10, 5.0),
          ("j_slide", "prismatic", "0 0 1", 50, 0.5)]


@pytest.fixture(scope="module")
def hand_written(tmp_path_factory) -> tuple:
    folder = tmp_path_factory.mktemp("continuous")
    parts = ['<?xml version="1.0"?>\n<robot name="wheels">', LINK.format(name="base", com="0 0 0", mass=2.0, i=0.02,
                                                                            iz=0.03)]
    for k, (name, kind, axis, effort, velocity) in enumerate(JOINTS):
        parts.append(LINK.format(name=f"link{k}", com=f"0.01 {0.02 * k} 0.1", mass=1.0 + 0.3 * k, i=0.01 + 0.002 * k,
                                 iz=0.012))
        bounds = ' lower="-1.2" upper="0.9"' if kind in ("revolute", "prismatic") else ""
        parts.append(JOINT.format(name=name, kind=kind, parent="base" if k == 0 else f"link{k - 1}", child=f"link{k}",
                                  xyz=f"0.05 0 {0.2 + 0.01 * k}", axis=axis, effort=effort, velocity=velocity,
                                  bounds=bounds))
    parts.append('  <joint name="tip" type="fixed"><parent link="link4"/><child link="tool"/>'
                 '<origin xyz="0 0 0.15"/></joint>\n  <link name="tool"/>\n</robot>\n')
    urdf = folder / "wheels.urdf"
    urdf.write_text("\n".join(parts))
    # Side data addresses the chart model's DoF: armature on a continuous joint.
    (folder / "wheels.toml").write_text('[armature]\nj_skew = 0.05\nj_x = 0.02\n')
    robot = load_urdf(urdf, end_effector="tool")
    original = pin.buildModelFromUrdf(str(urdf))
    for name, value in (("j_skew", 0.05), ("j_x", 0.02)):
        arm = np.array(original.armature)
        arm[original.idx_vs[original.getJointId(name)]] = value
        original.armature = arm
    return robot, original


@pytest.fixture(scope="module")
def kinova() -> tuple:
    robot = load_robot("kinova")
    return robot, pin.buildModelFromUrdf(str(robot.urdf_path))


@pytest.fixture(params=["kinova", "hand_written"])
def pair(request) -> tuple:
    return request.getfixturevalue(request.param)


def _states(robot, rng, count=5):
    for _ in range(count):
        theta = rng.uniform(-7.0, 7.0, robot.nv)  # beyond ±π: the chart is the universal cover
        yield theta, rng.standard_normal(robot.nv), rng.standard_normal(robot.nv), 5.0 * rng.standard_normal(robot.nv)


def test_continuous_joints_are_loaded_in_the_angle_chart(pair):
    robot, original = pair
    kinds = {original.names[j]: original.joints[j].shortname() for j in range(1, original.njoints)}
    continuous = {n for n, k in kinds.items() if k.startswith("JointModelRUB") or "Unbounded" in k}
    assert continuous and set(robot.continuous_joints) == continuous
    assert robot.nq == robot.nv == original.nv and robot.manifold_nq == original.nq > robot.nq
    assert robot.non_vector_joints == [] and robot.joint_names == list(original.names)[1:]
    assert [f.name for f in robot.model.frames] == [f.name for f in original.frames]
    assert [f.parentJoint for f in robot.model.frames] == [f.parentJoint for f in original.frames]
    for name in continuous:
        j = robot.model.getJointId(name)
        assert robot.model.nqs[j] == 1 and robot.model.lowerPositionLimit[robot.model.idx_qs[j]] == -np.inf
    for attr in ("effortLimit", "velocityLimit", "lowerEffortLimit", "upperVelocityLimit", "armature", "rotorInertia",
                 "rotorGearRatio", "damping", "lowerDryFrictionLimit", "upperDryFrictionLimit"):
        np.testing.assert_array_equal(getattr(robot.model, attr), getattr(original, attr), err_msg=attr)
    np.testing.assert_array_equal(robot.model.gravity.vector, original.gravity.vector)


def test_the_physics_equals_pinocchios_model_on_the_circle(pair):
    robot, original = pair
    chart, data, odata = robot.model, robot.model.createData(), original.createData()
    rng = np.random.default_rng(7)
    for theta, v, a, tau in _states(robot, rng):
        q = pin.integrate(original, pin.neutral(original), theta)
        np.testing.assert_allclose(q, robot.configuration_on_manifold(theta), rtol=0, atol=1e-15)
        np.testing.assert_allclose(pin.crba(chart, data, theta), pin.crba(original, odata, q), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(pin.rnea(chart, data, theta, v, a), pin.rnea(original, odata, q, v, a),
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(pin.aba(chart, data, theta, v, tau), pin.aba(original, odata, q, v, tau),
                                   rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(dynamics.forward_dynamics(robot, theta, v, tau), pin.aba(original, odata, q, v, tau),
                                   rtol=1e-10, atol=1e-10)
        pin.framesForwardKinematics(chart, data, theta)
        pin.framesForwardKinematics(original, odata, q)
        for f in range(chart.nframes):
            np.testing.assert_allclose(data.oMf[f].homogeneous, odata.oMf[f].homogeneous, rtol=0, atol=1e-12)
        J = pin.computeFrameJacobian(chart, data, theta, chart.nframes - 1, pin.LOCAL_WORLD_ALIGNED)
        Jo = pin.computeFrameJacobian(original, odata, q, original.nframes - 1, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(J, Jo, rtol=0, atol=1e-12)


def test_the_symbolic_dynamics_through_the_bridge_equal_the_numeric(pair):
    robot, original = pair
    sym, odata = robot.symbolic, original.createData()
    for theta, v, a, tau in _states(robot, np.random.default_rng(3), 3):
        q = pin.integrate(original, pin.neutral(original), theta)
        M = pin.crba(original, odata, q)
        np.testing.assert_allclose(np.array(sym.crba()(theta)), np.triu(M) + np.triu(M, 1).T, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(np.array(sym.rnea()(theta, v, a)).ravel(), pin.rnea(original, odata, q, v, a),
                                   rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(np.array(sym.aba()(theta, v, tau)).ravel(), pin.aba(original, odata, q, v, tau),
                                   rtol=1e-9, atol=1e-9)


def test_the_visual_geometry_follows_the_parent_joints(pair):
    from toolkit.visualization import visual_model

    robot, original = pair
    geometry = visual_model(robot)
    ogeometry = pin.buildGeomFromUrdf(original, str(robot.urdf_path), pin.GeometryType.VISUAL,
                                      package_dirs=[str(d) for d in robot.package_dirs])
    assert geometry.ngeoms == ogeometry.ngeoms > 0
    assert [g.parentJoint for g in geometry.geometryObjects] == [g.parentJoint for g in ogeometry.geometryObjects]
    gdata, ogdata = geometry.createData(), ogeometry.createData()
    for theta, *_ in _states(robot, np.random.default_rng(5), 3):
        q = robot.configuration_on_manifold(theta)
        pin.updateGeometryPlacements(robot.model, robot.model.createData(), geometry, gdata, theta)
        pin.updateGeometryPlacements(original, original.createData(), ogeometry, ogdata, q)
        for g in range(geometry.ngeoms):
            np.testing.assert_allclose(gdata.oMg[g].homogeneous, ogdata.oMg[g].homogeneous, rtol=0, atol=1e-12)


def test_the_chart_maps_invert_each_other_and_unwrap(pair):
    robot, original = pair
    rng = np.random.default_rng(11)
    theta = rng.uniform(-3.0, 3.0, robot.nv)
    q = robot.configuration_on_manifold(theta)
    np.testing.assert_allclose(robot.configuration_in_chart(q), pin.difference(original, pin.neutral(original), q),
                               atol=1e-12)
    np.testing.assert_allclose(robot.configuration_in_chart(q), theta, atol=1e-12)
    lifted = theta + 2 * np.pi * np.isin(robot.joint_names, robot.continuous_joints)
    np.testing.assert_allclose(robot.configuration_in_chart(q, reference=lifted + 0.5), lifted, atol=1e-12)
    # A trajectory through ±π comes back continuous (θ(t) = t for every joint).
    t = np.linspace(0.0, 10.0, 200)[:, None] * np.ones(robot.nv)
    back = robot.configuration_in_chart(robot.configuration_on_manifold(t), reference=t[0])
    np.testing.assert_allclose(back, t, atol=1e-10)
    with pytest.raises(DimensionError, match="off the unit circle"):
        robot.configuration_in_chart(1.1 * q)
    with pytest.raises(DimensionError, match=rf"\({robot.manifold_nq},\)"):
        robot.configuration_in_chart(theta)


def test_every_feature_accepts_the_robot_and_free_flyers_are_refused_by_joint(kinova, ur5_free_flyer):
    robot, _ = kinova
    model = robot_model(robot)
    assert model.nx == 2 * robot.nv and model.nu == robot.nv
    x = np.r_[robot.random_configuration(np.random.default_rng(0)), np.zeros(robot.nv)]
    np.testing.assert_allclose(np.array(model.f(x, np.zeros(robot.nv))).ravel(),
                               dynamics.state_derivative(robot, x, np.zeros(robot.nv)), atol=1e-9)
    assert RobotDynamics(robot).nv == robot.nv
    TrackingExperiment(plant=robot, duration=0.1, dt=0.01)
    with pytest.raises(ProblemError, match=r"nq = 13 != nv = 12, joints 'root_joint' \(JointModelFreeFlyer"):
        robot_model(ur5_free_flyer)
    for refuse in (RobotDynamics, lambda r: TrackingExperiment(plant=r, duration=0.1, dt=0.01),
                   lambda r: dynamics.state_derivative(r, np.zeros(25), np.zeros(12))):
        with pytest.raises(ParameterError, match="'root_joint' \\(JointModelFreeFlyer, nq 7, nv 6\\)"):
            refuse(ur5_free_flyer)


def test_with_model_keeps_the_chart_and_rebuilds_a_circle_model(hand_written):
    robot, original = hand_written
    heavier = robot.model.copy()
    heavier.inertias[2] = pin.Inertia(2.0 * heavier.inertias[2].mass, heavier.inertias[2].lever,
                                      heavier.inertias[2].inertia)
    assert robot.with_model(heavier).continuous_joints == robot.continuous_joints
    again = robot.with_model(original)
    assert again.nq == again.nv and set(again.continuous_joints) == set(robot.continuous_joints)
    theta = np.linspace(-2.0, 2.0, robot.nv)
    np.testing.assert_allclose(dynamics.mass_matrix(again, theta), dynamics.mass_matrix(robot, theta), atol=1e-14)
    model, replaced = angle_chart_model(robot.model)
    assert model is robot.model and replaced == ()


@pytest.mark.slow
def test_the_animation_of_a_chart_motion_writes(kinova, tmp_path):
    robot, _ = kinova
    t = np.linspace(0.0, 1.0, 6)
    q = np.outer(t, np.full(robot.nv, 4.0))  # the continuous joints pass ±π
    out = animate(robot, t, q, tmp_path / "kinova.html", fps=10)
    assert out.stat().st_size > 1000


def test_the_animation_accepts_pinocchios_circle_configurations(kinova):
    from toolkit.visualization import _trajectory

    robot, _ = kinova
    t = np.linspace(0.0, 1.0, 30)
    theta = np.outer(t, np.linspace(1.0, 9.0, robot.nv))  # up to 9 rad: several turns of joint 6
    times, configs = _trajectory(robot, t, robot.configuration_on_manifold(theta))
    np.testing.assert_allclose(configs, theta, atol=1e-10)
    with pytest.raises(DimensionError):
        _trajectory(robot, t, np.zeros((30, robot.manifold_nq + 1)))


def test_short_way_turns_continuous_targets_by_whole_turns_to_within_pi_of_the_start(pair):
    from toolkit.continuous_joints import short_way

    robot, _ = pair
    continuous = np.isin(robot.joint_names, robot.continuous_joints)
    start = np.linspace(-0.5, 0.5, robot.nv)
    turns = np.where(continuous, np.arange(robot.nv) % 3 - 1.0, 0.0)  # -1, 0 or +1 turn on each continuous joint
    near = start + 0.4
    target, moved = short_way(robot.model, robot.continuous_joints, near + 2 * np.pi * turns, start)
    np.testing.assert_allclose(target, near, atol=1e-12)
    assert [name for name, _, _ in moved] == [n for n, t in zip(robot.joint_names, turns) if t != 0]
    # 6 rad ahead is 2π - 6 = 0.283 rad behind; a bounded joint keeps any target
    far = start + 6.0
    target, moved = short_way(robot.model, robot.continuous_joints, far, start)
    np.testing.assert_allclose(target[continuous], (start + 6.0 - 2 * np.pi)[continuous], atol=1e-12)
    np.testing.assert_array_equal(target[~continuous], far[~continuous])
    assert {name for name, _, _ in moved} == set(robot.continuous_joints)
    assert all(given - taken == pytest.approx(2 * np.pi) for _, given, taken in moved)
    with pytest.raises(DimensionError, match="target"):
        short_way(robot.model, robot.continuous_joints, far[:-1], start)
