"""Bridge functions (Pinocchio instantiated with casadi::SX) equal numeric Pinocchio."""

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from toolkit import dynamics
from toolkit.symbolic import PointConstraint

TOL = 1e-10


@pytest.fixture(params=["planar", "ur5", "ur5_free_flyer"])
def robot(request):
    return request.getfixturevalue(request.param)


def states(robot, rng, n=4):
    for _ in range(n):
        yield (robot.random_configuration(rng), rng.uniform(-2, 2, robot.nv), rng.uniform(-3, 3, robot.nv))


def close(sym, num):
    np.testing.assert_allclose(np.array(sym, dtype=float).reshape(np.shape(num)), num, atol=TOL, rtol=TOL)


def test_dynamics_functions(robot, rng):
    s = robot.symbolic
    m, d = robot.model, robot.create_data()
    for q, v, a in states(robot, rng):
        close(s.rnea()(q, v, a), pin.rnea(m, d, q, v, a))
        M = pin.crba(m, d, q)
        M = np.triu(M) + np.triu(M, 1).T
        close(s.crba()(q), M)
        close(s.aba()(q, v, a), pin.aba(m, d, q, v, a))
        close(s.gravity()(q), pin.computeGeneralizedGravity(m, d, q))
        close(s.nle()(q, v), pin.nonLinearEffects(m, d, q, v))
        close(s.coriolis()(q, v), pin.computeCoriolisMatrix(m, d, q, v))
        close(s.center_of_mass()(q), pin.centerOfMass(m, d, q))


def test_configuration_functions(robot, rng):
    s = robot.symbolic
    for q, v, _ in states(robot, rng):
        q1 = robot.random_configuration(rng)
        close(s.integrate()(q, v), pin.integrate(robot.model, q, v))
        close(s.difference()(q, q1), pin.difference(robot.model, q, q1))


def test_frame_functions(robot, rng):
    s = robot.symbolic
    m, d = robot.model, robot.create_data()
    frames = [f for f in range(m.nframes)][:: max(1, m.nframes // 5)] + [m.nframes - 1]
    for q, _, _ in states(robot, rng, n=2):
        pin.framesForwardKinematics(m, d, q)
        for fid in frames:
            p, R = s.frame_placement(fid)(q)
            close(p, d.oMf[fid].translation)
            close(R, d.oMf[fid].rotation)
            for ref, pref in [("world", pin.WORLD), ("local", pin.LOCAL), ("local_world_aligned", pin.LOCAL_WORLD_ALIGNED)]:
                close(s.frame_jacobian(fid, ref)(q), pin.computeFrameJacobian(m, d, q, fid, pref))


def test_named_inputs_and_outputs(planar):
    f = planar.symbolic.aba()
    assert f.name_in() == ["q", "v", "tau"] and f.name_out() == ["a"]
    assert planar.symbolic.crba().name_out() == ["M"]
    assert planar.symbolic.frame_placement("ee").name_out() == ["translation", "rotation"]


def test_unified_api_returns_expressions(planar, rng):
    q = ca.SX.sym("q", 2)
    v = ca.SX.sym("v", 2)
    expr = dynamics.kinetic_energy(planar, q, v) + dynamics.potential_energy(planar, q)
    f = ca.Function("E", [q, v], [expr])
    for _ in range(5):
        qn, vn = rng.uniform(-3, 3, 2), rng.uniform(-3, 3, 2)
        E = dynamics.kinetic_energy(planar, qn, vn) + dynamics.potential_energy(planar, qn)
        assert float(f(qn, vn)) == pytest.approx(E, abs=1e-9)
    # Friction and wrench also build symbolically.
    tau = ca.SX.sym("tau", 2)
    fr = dynamics.JointFriction(viscous=3.0, coulomb=2.0, smoothing=1e-3)
    w = dynamics.ExternalWrench("ee", [1, 2, 0, 0, 0, 0])
    a_sym = ca.Function("a", [q, v, tau], [dynamics.forward_dynamics(planar, q, v, tau, friction=fr, wrench=w)])
    sharp = dynamics.JointFriction(viscous=3.0, coulomb=2.0)
    qn, vn, tn = np.array([0.1, 0.2]), np.array([1.0, -1.0]), np.array([5.0, 6.0])
    close(a_sym(qn, vn, tn), dynamics.forward_dynamics(planar, qn, vn, tn, friction=sharp, wrench=w))


def test_functions_are_cached_per_model(planar):
    f1 = planar.symbolic.rnea()
    assert planar.symbolic.rnea() is f1
    # A changed model gets new functions.
    from toolkit.robot import load_robot

    other = load_robot("planar_2dof")
    other.model.inertias[2].mass = 40.0
    assert other.symbolic.rnea() is not f1


def test_constraint_dynamics_matches_pinocchio(ur5, rng):
    m = ur5.model
    d = m.createData()
    q = ur5.random_configuration(rng)
    v = rng.uniform(-1, 1, 6)
    tau = rng.uniform(-10, 10, 6)
    # Pin the wrist-3 joint's origin + an offset to a world point (3-D point constraint).
    jid = m.getJointId("wrist_3_joint") if m.existJointName("wrist_3_joint") else m.njoints - 1
    local = pin.SE3(np.eye(3), np.array([0.0, 0.05, 0.1]))
    pin.forwardKinematics(m, d, q)
    world = d.oMi[jid] * local
    c = PointConstraint(jid, local, 0, world)
    f = ur5.symbolic.constraint_dynamics([c])
    a_sym, lam_sym = f(q, v, tau)

    cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, m, jid, local, 0, world, pin.ReferenceFrame.LOCAL)
    cd = cm.createData()
    pin.initConstraintDynamics(m, d, [cm], [cd])
    a_num = pin.constraintDynamics(m, d, q, v, tau, [cm], [cd])
    close(a_sym, np.array(a_num))
    close(lam_sym, np.array(d.lambda_c))


def _chain(path, n):
    """A URDF chain of ``n`` revolute links (alternating axes)."""
    link = ('<link name="l{i}"><inertial><origin xyz="0 0 0.05"/><mass value="0.1"/><inertia ixx="1e-3" ixy="0" '
            'ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial></link>')
    body, parent = '<link name="base"/>', "base"
    for i in range(n):
        body += (link.format(i=i) + f'<joint name="j{i}" type="revolute"><parent link="{parent}"/><child '
                 f'link="l{i}"/><origin xyz="0 0 0.1"/><axis xyz="{"0 1 0" if i % 2 else "1 0 0"}"/><limit lower="-3" '
                 'upper="3" effort="10" velocity="5"/></joint>')
        parent = f"l{i}"
    path.write_text(f'<?xml version="1.0"?><robot name="chain">{body}</robot>')
    return path


def test_the_derivatives_of_a_long_chain_are_refused_before_they_are_generated(tmp_path, ur5):
    """Before: a 50-link chain generated 17 MB of C, compiled for minutes and never returned."""
    from toolkit.exceptions import ParameterError
    from toolkit.robot import load_robot
    from toolkit.symbolic import coupled_pairs

    assert coupled_pairs(ur5.model) == 6 * 7 // 2  # a chain of n joints: n (n + 1) / 2
    chain = load_robot(_chain(tmp_path / "chain.urdf", 50))
    assert coupled_pairs(chain.model) == 50 * 51 // 2
    with pytest.raises(ParameterError, match=r"aba_derivatives of this 50-joint model \(1275 coupled joint pairs in "
                                             r"M\(q\)\) in instructions of C would be 6.38e\+05 \(about 15.3 MB\), above "
                                             r"the limit of 3e\+05: fewer moving joints "
                                             r"\(lock some: pinmpc --lock-joints"):
        chain.symbolic.aba_derivatives()
    # The functions themselves are not derivatives: generated whatever the size.
    assert chain.symbolic.aba().n_instructions() > 0
