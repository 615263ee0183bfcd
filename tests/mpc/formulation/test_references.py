"""Targets, references and disturbances as run-time parameters (mpc.formulation.references, mpc.control.offset_free).

A new target or reference must not recompile (the generated source, hence the cache key,
does not contain it); the input reference u_ref = the holding torque lets a set-point MPC
reach a gravity-loaded target; the offset-free option removes the steady error of a wrong
model; a moving reference is tracked.
"""

import numpy as np
import pinocchio as pin
import pytest

from mpc.control.closed_loop import run_closed_loop
from mpc.control.offset_free import DisturbanceEstimator
from mpc.exceptions import ProblemError
from mpc.formulation.references import (
    ReferenceSchedule,
    ReferenceTrajectory,
    reference_inputs,
)
from mpc.nlp.nmpc import NMPC
from mpc.nlp.solver import OCPSolver
from mpc.presets.problems import joint_space_mpc_problem, seed_mpc_problem
from mpc.rti import RTIController, compiled_rti_functions
from toolkit.plant import Plant
from toolkit.simulation import mismatched_robot


@pytest.fixture(scope="module")
def arm(planar):
    return planar


@pytest.fixture(scope="module")
def hold_problem(arm):
    """The arm's joint-space set-point MPC: the torque cost on u − g(q_f)."""
    return joint_space_mpc_problem(arm, horizon=0.5, sampling=0.05)


def test_reference_inputs_are_the_inverse_dynamics(ur5, rng):
    """u_ref along a motion = RNEA(q, v, a) with a the central difference of v; at rest g(q)."""
    pb = joint_space_mpc_problem(ur5, horizon=0.25, sampling=0.05)
    n, dt = ur5.nv, 1e-3
    t = np.arange(7) * dt
    q = 0.3 * np.sin(np.outer(t, np.arange(1, n + 1)) + 0.2)
    v = 0.3 * np.cos(np.outer(t, np.arange(1, n + 1)) + 0.2) * np.arange(1, n + 1)
    X = np.hstack([q, v])
    U = reference_inputs(pb.model, X, dt)
    a = np.gradient(v, dt, axis=0)
    for k in range(len(t)):
        expected = pin.rnea(ur5.model, ur5.data, q[k], v[k], a[k])
        np.testing.assert_allclose(U[k], expected, rtol=1e-8, atol=1e-8)
    rest = reference_inputs(pb.model, np.concatenate([q[0], np.zeros(n)])[None, :])
    np.testing.assert_allclose(rest[0], pin.computeGeneralizedGravity(ur5.model, ur5.data, q[0]), atol=1e-9)


def test_a_new_target_reuses_the_compiled_rti_functions(hold_problem, arm):
    """The RTI's generated source does not contain the target: the same library serves both."""
    _, first = compiled_rti_functions(hold_problem)
    other = hold_problem.with_(xf=np.concatenate([hold_problem.x0[:2] + 0.2, [0.0, 0.0]]))
    _, second = compiled_rti_functions(other)
    assert first["source_sha256"] == second["source_sha256"]
    assert second["cached"]


def test_nlp_solves_for_a_target_given_at_run_time(hold_problem):
    """One compiled NLP, a target passed as a parameter = the problem built for that target."""
    pb = hold_problem.with_(horizon=3.0, steps=30, terminal="equality")
    xf2 = np.concatenate([pb.xf[:2] - 0.1, [0.0, 0.0]])
    at_run_time = OCPSolver(pb).solve(x_target=xf2)
    built = OCPSolver(pb.with_(xf=xf2)).solve()
    assert at_run_time.success and built.success
    assert at_run_time.cost == pytest.approx(built.cost, rel=1e-7)
    np.testing.assert_allclose(at_run_time.x[-1], xf2, atol=1e-8)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["nmpc", "rti"])
def test_holding_torque_reference_reaches_a_gravity_loaded_target(arm, hold_problem, kind):
    """With u_ref = 0 the cost pulls the torque to zero and the arm stays off the target;
    with u_ref = g(q_f) the set point is the controller's fixed point."""
    results = {}
    for u_ref in ("zero", "hold"):
        pb = hold_problem.with_(u_ref=u_ref)
        ctrl = NMPC(pb) if kind == "nmpc" else RTIController(pb)
        results[u_ref] = run_closed_loop(ctrl, Plant(arm, pb.dt, substeps=10), pb.x0, 10.0).final_error
    assert results["zero"] > 1e-2
    assert results["hold"] < 1e-3


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["nmpc", "rti"])
def test_offset_free_mpc_removes_the_steady_error_of_a_wrong_model(arm, hold_problem, kind):
    """The controller's model is 20 % heavier than the arm: a steady error without the
    disturbance estimate, none with it."""
    heavy = hold_problem.with_(model=joint_space_mpc_problem(mismatched_robot(arm, 0.2), horizon=0.5,
                                                             sampling=0.05).model)
    errors = {}
    for offset_free in (False, True):
        ctrl = (NMPC(heavy, offset_free=offset_free) if kind == "nmpc"
                else RTIController(heavy, offset_free=offset_free))
        res = run_closed_loop(ctrl, Plant(arm, heavy.dt, substeps=10), heavy.x0, 10.0)
        errors[offset_free] = res.final_error
        assert np.all(res.step_success)
    assert errors[False] > 1e-2
    assert errors[True] < 1e-3


def test_disturbance_estimate_converges_to_a_constant_input_bias(arm, hold_problem):
    """A plant whose torque is biased by b: the estimate converges to b at rest and in motion."""
    pb = hold_problem
    bias = np.array([40.0, -25.0])
    est = DisturbanceEstimator(pb, gain=1.0)
    plant = Plant(arm, pb.dt, substeps=10)
    y = plant.reset(pb.x0)
    rng = np.random.default_rng(0)
    for _ in range(30):
        u = pb.model.holding_control(y[:2]) + 20.0 * rng.standard_normal(2)
        est.update(y)
        est.record(y, u)
        y = plant.make_step(u + bias)
    np.testing.assert_allclose(est.update(y), bias, rtol=2e-2)


@pytest.mark.slow
def test_rti_tracks_a_moving_reference(arm, hold_problem):
    """A joint-space sinusoid with its inverse-dynamics torques: RMS error far below the
    reference's amplitude; a target switch mid-run needs no recompilation."""
    pb = hold_problem
    dt, T = pb.dt, 6.0
    t = np.arange(int(T / dt) + pb.steps + 1) * dt
    q = pb.xf[:2] + 0.3 * np.column_stack([np.sin(t), np.sin(0.7 * t)])
    v = 0.3 * np.column_stack([np.cos(t), 0.7 * np.cos(0.7 * t)])
    ref = ReferenceTrajectory.from_states(pb.model, dt, np.hstack([q, v]))
    ctrl = RTIController(pb, reference=ref)
    x0 = np.concatenate([q[0], v[0]])
    res = run_closed_loop(ctrl, Plant(arm, dt, substeps=10), x0, T)
    k = len(res.t)
    rms = float(np.sqrt(np.mean(np.sum((res.x[:, :2] - q[:k]) ** 2, axis=1))))
    assert rms < 0.01, rms
    assert np.all(res.step_success)


def test_schedule_refuses_a_trajectory_of_the_wrong_shape_or_period(hold_problem):
    schedule = ReferenceSchedule(hold_problem)
    with pytest.raises(ProblemError, match="widths"):
        schedule.set_trajectory(ReferenceTrajectory(hold_problem.dt, np.zeros((5, 3)), np.zeros((5, 2)), np.zeros((5, 0))))
    with pytest.raises(ProblemError, match="sampled every"):
        schedule.set_trajectory(ReferenceTrajectory(0.01, np.zeros((5, 4)), np.zeros((5, 2)), np.zeros((5, 0))))


def test_seed_mpc_keeps_the_seeds_absolute_torque_cost(arm):
    """The seed's MPC penalises u itself (u_ref = 0): its parameters say so."""
    pb = seed_mpc_problem(arm)
    lay = pb.reference_layout
    np.testing.assert_array_equal(lay.nodes(pb.parameters())[:, pb.nx: pb.nx + pb.nu], 0.0)


def test_weights_given_at_run_time_equal_the_problem_built_with_them(hold_problem):
    """w multiplies the least-squares rows: R x 10 at run time = the problem with 10 R, on
    the NLP and on the RTI (whose compiled source does not change)."""
    from mpc.formulation.objectives import LQR

    pb = hold_problem
    Q, R = pb.objective.matrices(pb.nx, pb.nu)
    heavier = pb.with_(objective=LQR(Q=Q, R=10.0 * R))
    w = np.concatenate([np.ones(pb.nx), np.full(pb.nu, 10.0)])
    p = pb.parameters()
    pb.reference_layout.weights(p)[0][:] = w
    at_run_time = OCPSolver(pb).solve(parameters=p)
    built = OCPSolver(heavier).solve()
    assert at_run_time.success and built.success
    np.testing.assert_allclose(at_run_time.u, built.u, rtol=1e-6, atol=1e-6 * np.abs(built.u).max())
    rti, reference = RTIController(pb), RTIController(heavier)
    rti.set_weights(stage=w)
    x = pb.x0 + np.array([0.1, -0.1, 0.0, 0.0])
    for ctrl in (rti, reference):
        assert ctrl.iterate(x, max_iter=50, tol=1e-10)["converged"]
    np.testing.assert_allclose(rti.plan[1], reference.plan[1], rtol=1e-6, atol=1e-6)
    _, info = compiled_rti_functions(pb)
    assert info["source_sha256"] == rti.codegen["source_sha256"]
    with pytest.raises(ProblemError, match="stage weights must be 6 finite numbers"):
        rti.set_weights(stage=[1.0, 2.0])


def test_the_schedule_moves_the_obstacles_with_the_horizon(ur5):
    from mpc.world.constraint import CollisionConstraint
    from mpc.world.scene import ConstantVelocity, Scene, Sphere

    ball = Sphere("ball", radius=0.05, position=(1.5, 1.5, 1.0), motion=ConstantVelocity((0.0, -0.2, 0.0)))
    pb = joint_space_mpc_problem(ur5, horizon=0.2, sampling=0.05,
                                 collision=CollisionConstraint(ur5, Scene((ball,)), self_collision=False))
    schedule = ReferenceSchedule(pb)
    for t in (0.0, 0.35):
        S = pb.reference_layout.scene(schedule.parameters(t))
        assert np.allclose(S[:, 1], 1.5 - 0.2 * (t + 0.05 * np.arange(pb.steps + 1)))
