"""The RTI's node constraint rows: the obstacle and self-collision distances linearised at
the iterate (values and Jacobians against the distances and finite differences), the
obstacles' poses at each node's time, and the bound of a pair that starts inside its margin."""

from __future__ import annotations

import numpy as np
import pytest

from mpc.presets.problems import joint_space_mpc_problem
from mpc.rti import RTIController
from mpc.rti.functions import node_row_bounds
from mpc.world import ConstantVelocity, Scene, Sphere, robot_collision_model
from mpc.world.constraint import CollisionConstraint

Q0 = np.array([0.0, -1.2, 1.2, -1.57, -1.57, 0.0])


@pytest.fixture(scope="module")
def model(ur5):
    return robot_collision_model(ur5)


def _problem(ur5, collision, steps=6):
    qf = Q0.copy()
    qf[0] = 1.5
    return joint_space_mpc_problem(ur5, horizon=0.05 * steps, sampling=0.05, x0=np.r_[Q0, np.zeros(6)],
                                   xf=np.r_[qf, np.zeros(6)], collision=collision)


@pytest.mark.parametrize("qp", ["condensed", "sparse", "riccati"])
def test_the_rows_are_the_distances_and_their_jacobians_at_every_node(ur5, model, qp, rng):
    """h(x̄_k, s_k) = d(q̄_k, s(t + k Δt)) on nodes 1..N for a ball moving across, D_k its
    Jacobian in q (central differences) and zero in v; the bounds are the margin below,
    none above."""
    ball = Sphere("ball", radius=0.05, position=[0.4, 0.6, 0.4], motion=ConstantVelocity([0.0, -0.5, 0.0]))
    cc = CollisionConstraint(model, Scene((ball,)), margin=0.02)
    pb = _problem(ur5, cc)
    ctrl = RTIController(pb, qp=qp, compile=False)
    ctrl.make_step(pb.x0)
    ctrl.make_step(pb.x0)  # t = Δt: the ball has moved
    st = ctrl.qp.stages
    lo, hi = node_row_bounds(pb)
    assert st.n_h == cc.size and st.n_pc == pb.steps * cc.size
    assert np.all(lo == 0.02) and np.all(np.isinf(hi))
    st()  # at the current iterate
    X, _ = ctrl.plan
    t0 = ctrl.t
    for k in range(1, pb.steps + 1):
        s = cc.parameter_trajectory([t0 + k * pb.dt])[0]
        np.testing.assert_allclose(st.h[k - 1], cc.distances(X[k, :6], s), atol=1e-12)
        eps = 1e-6
        fd = np.column_stack([(cc.distances(X[k, :6] + eps * e, s) - cc.distances(X[k, :6] - eps * e, s)) / (2 * eps)
                              for e in np.eye(6)])
        np.testing.assert_allclose(st.D[k - 1][:, :6], fd, atol=1e-6)
        assert np.all(st.D[k - 1][:, 6:] == 0.0)


def test_a_pair_that_starts_inside_its_margin_is_bounded_by_where_it_starts(ur5, model):
    """The QP stays feasible from a start closer than the margin: that pair's rows ask for no
    less than its distance at node 0; the other pairs keep the margin."""
    data = ur5.model.createData()
    import pinocchio as pin

    pin.framesForwardKinematics(ur5.model, data, Q0)
    tool = data.oMf[ur5.model.getFrameId("tool0")].translation
    cc = CollisionConstraint(model, Scene((Sphere("ball", radius=0.05, position=tool + [0.0, 0.0, 0.25]),)),
                             self_collision=False, margin=0.2)
    pb = _problem(ur5, cc)
    ctrl = RTIController(pb, qp="condensed", compile=False)
    ctrl.make_step(pb.x0)
    st = ctrl.qp.stages
    d0 = cc.distances(ctrl.plan[0][0, :6], cc.parameter_trajectory([ctrl.t])[0])
    inside = d0 < 0.2
    assert inside.any() and (~inside).any()
    assert np.allclose(st.lo_nodes[:, inside], d0[inside]) and np.all(st.lo_nodes[:, ~inside] == 0.2)
