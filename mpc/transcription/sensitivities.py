r"""Sensitivities of the discretised dynamics: one shooting interval's map x⁺ = F(x, ũ, d)
and its Jacobian [∂x⁺/∂x, ∂x⁺/∂ũ], used by the RTI's linearisation and by the analysis of
a plan (its feedback gains and discretisation check) alike."""

from __future__ import annotations

import casadi as ca

from mpc.formulation.problem import OptimalControlProblem
from toolkit.integrators import discrete_dynamics

__all__ = ["sensitivity_dynamics"]


def sensitivity_dynamics(problem: OptimalControlProblem, dynamics: ca.Function | None = None) -> ca.Function:
    """x⁺, [∂x⁺/∂x, ∂x⁺/∂ũ] = G(x, ũ, d) for one shooting interval, u = u_max ũ + d with d
    the input disturbance (a parameter).

    The problem's integrator (``substeps`` steps, via :func:`~toolkit.integrators.discrete_dynamics`)
    applied to the state augmented with its sensitivity S = ∂x/∂(x₀, u), Ṡ = ∂f/∂x S + ∂f/∂u:
    for an explicit Runge-Kutta method with a fixed step this is exactly the Jacobian of F.
    The acceleration's derivatives are the model's (:meth:`~mpc.formulation.model.DynamicModel.derivatives`).
    ``dynamics``: an implementation of the problem's f to call instead (e.g. the compiled C of
    :func:`~mpc.codegen.build.compiled_function`): G is then an MX Function whose Jacobian comes
    from f's own (``jac_<name>``), so f's graph is not copied into every RK4 stage.
    """
    pb = problem
    n, nx, nu = pb.nq, pb.nx, pb.nu
    nz = nx + nu
    dt = pb.dt
    umax = ca.DM(pb.u_max)
    if dynamics is not None:
        return _called_sensitivity(problem, dynamics)
    jac = pb.model.derivatives()
    z, u = ca.SX.sym("z", nx + nx * nz), ca.SX.sym("u", nu)
    x, S = z[:nx], ca.reshape(z[nx:], nx, nz)
    a, Jqv, Minv = jac(x[:n], x[n:], u)
    dS = ca.vertcat(S[n:, :], ca.mtimes(Jqv, S) + ca.horzcat(ca.SX.zeros(n, nx), Minv))
    f_aug = ca.Function("f_aug", [z, u], [ca.vertcat(x[n:], a, ca.vec(dS))])
    F_aug = discrete_dynamics(f_aug, pb.integrator, pb.substeps)
    xs, us, ds = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("d", nu)
    z0 = ca.vertcat(xs, ca.vec(ca.horzcat(ca.DM.eye(nx), ca.DM.zeros(nx, nu))))
    z1 = F_aug(z0, umax * us + ds, dt)
    J = ca.reshape(z1[nx:], nx, nz)
    J = ca.horzcat(J[:, :nx], ca.mtimes(J[:, nx:], ca.diag(umax)))
    # Kept as a call: the stage function and the RTI's prediction share one copy of its C.
    return ca.Function("G", [xs, us, ds], [z1[:nx], J], ["x", "u", "d"], ["x_next", "jac"], {"never_inline": True})


def _called_sensitivity(problem: OptimalControlProblem, dynamics: ca.Function) -> ca.Function:
    """:func:`sensitivity_dynamics` around a given implementation of f (MX): the same
    augmented integration, Ṡ = ∂f/∂x S + [0, ∂f/∂u], with ∂f/∂(x, u) from one call of f's
    own Jacobian (``jac_<name>``, e.g. compiled from Pinocchio's analytic derivatives) per
    stage and the products as matrix loops: f's graph is not copied into the C."""
    pb = problem
    nx, nu = pb.nx, pb.nu
    nz = nx + nu
    umax = ca.DM(pb.u_max)
    jac = dynamics.jacobian()
    z, u = ca.MX.sym("z", nx + nx * nz), ca.MX.sym("u", nu)
    x, S = z[:nx], ca.reshape(z[nx:], nx, nz)
    xdot = dynamics(x, u)
    Jx, Ju = jac(x, u, xdot)
    dS = ca.mtimes(Jx, S) + ca.horzcat(ca.MX(nx, nx), Ju)
    f_aug = ca.Function("f_aug", [z, u], [ca.vertcat(xdot, ca.vec(dS))])
    F_aug = discrete_dynamics(f_aug, pb.integrator, pb.substeps)
    xs, us, ds = ca.MX.sym("x", nx), ca.MX.sym("u", nu), ca.MX.sym("d", nu)
    z0 = ca.vertcat(xs, ca.vec(ca.horzcat(ca.DM.eye(nx), ca.DM.zeros(nx, nu))))
    z1 = F_aug(z0, umax * us + ds, pb.dt)
    J = ca.reshape(z1[nx:], nx, nz)
    J = ca.horzcat(J[:, :nx], ca.mtimes(J[:, nx:], ca.diag(umax)))
    return ca.Function("G", [xs, us, ds], [z1[:nx], J], ["x", "u", "d"], ["x_next", "jac"])
