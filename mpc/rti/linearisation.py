r"""The RTI's linearisation: least-squares residuals and the stage functions.

Per shooting interval k the QP needs the defect c_k = F(x̄_k, ū_k) − x̄_{k+1}, the
Jacobian [A_k B_k] = ∂F/∂(x, ũ), the stage cost's gradient and Hessian (Gauss-Newton
2 J_rᵀ r, 2 J_rᵀ J_r of the least-squares residual r, or the exact Hessian of the
Lagrangian), and at the end the terminal cost's gradient and Hessian. :func:`stage_function`
maps them over the horizon in one CasADi function, whose outputs the condensers
(:mod:`mpc.rti.condensing`) and the sparse QP (:mod:`mpc.rti.sparse`) read.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from mpc.exceptions import ProblemError
from mpc.formulation.objectives import StageReference
from mpc.formulation.problem import OptimalControlProblem
from mpc.transcription.guesses import nlp_layout
from mpc.transcription.sensitivities import sensitivity_dynamics
from toolkit.integrators import discrete_dynamics

__all__ = ["STAGE_OUTPUTS", "least_squares_residuals", "node_reference", "stage_function"]

#: Outputs of :func:`stage_function`, in order.
STAGE_OUTPUTS = ("c", "jac", "grad", "hess", "gN", "HN")


def least_squares_residuals(problem: OptimalControlProblem) -> tuple[ca.Function, ca.Function | None]:
    r"""Residuals with Δt·l(x, u; r_k) = ‖r(x, ũ, r_k)‖² and V_f(x_N; r_N) = ‖r_N(x_N, r_N)‖²,
    on scaled inputs, r_k the node's references (:mod:`mpc.formulation.references`).

    r(x, ũ, r_k) = √Δt · r_l(x, u_max ũ; r_k) with r_l the objective's own residual
    (:meth:`~mpc.formulation.objectives.Objective.residual`), r_N the problem's terminal residual.
    Returns (r(x, ũ, r_k), r_N(x, r_N) or None for an equality terminal).
    """
    pb = problem
    rl = pb.reference_layout
    x, us, rk = ca.SX.sym("x", pb.nx), ca.SX.sym("u", pb.nu), ca.SX.sym("r", rl.n_node)
    w, wN = ca.SX.sym("w", rl.n_weights), ca.SX.sym("wN", rl.n_terminal_weights)
    ref = node_reference(pb, rk)
    r = pb.objective.residual(x, ca.DM(pb.u_max) * us, ref, pb.nq)
    if r is None:
        raise ProblemError(f"the Gauss-Newton RTI needs a least-squares objective (lqr or tracking), got "
                           f"'{pb.objective.name}'; use hessian='exact'")
    r_stage = ca.Function("r", [x, us, rk, w], [float(np.sqrt(pb.dt)) * ca.sqrt(w) * r], ["x", "u", "ref", "w"],
                          ["r"])
    rN = pb.terminal_residual(x, ref, wN)
    return r_stage, (None if rN is None else ca.Function("rN", [x, rk, wN], [rN], ["x", "ref", "w"], ["r"]))


def node_reference(problem: OptimalControlProblem, rk: ca.SX) -> StageReference:
    """The :class:`~mpc.formulation.objectives.StageReference` views of one node's parameter r_k."""
    nx, nu = problem.nx, problem.nu
    return StageReference(rk[:nx], rk[nx: nx + nu], rk[nx + nu:])


def _gauss_newton_terms(residual: ca.Function, n_vars: int, name: str) -> ca.Function:
    """(2 J_rᵀ r, 2 J_rᵀ J_r) of a residual r(v_1, …, v_k, params…) with J_r = ∂r/∂(v_1 … v_k),
    the first ``n_vars`` inputs (SX, called from the MX stage)."""
    ins = residual.sx_in()
    r = residual.call(ins)[0]
    Jr = ca.jacobian(r, ca.vertcat(*ins[:n_vars]))
    return ca.Function(name, ins, [2.0 * ca.mtimes(Jr.T, r), ca.densify(2.0 * ca.mtimes(Jr.T, Jr))])


def _with_jacobian(residual: ca.Function, name: str) -> ca.Function:
    """(r, ∂r/∂v) of a residual r(v, params…) as one SX Function: the MX caller forms the
    products (the terminal's dense 2 J_Nᵀ J_N, unrolled in SX, was most of the RTI's C)."""
    ins = residual.sx_in()
    r = residual.call(ins)[0]
    return ca.Function(name, ins, [r, ca.densify(ca.jacobian(r, ins[0]))])


def _stage_functions(problem: OptimalControlProblem, hessian: str, dynamics: ca.Function | None = None,
                     sensitivity: ca.Function | None = None) -> tuple[ca.Function, ca.Function]:
    """Per-interval (x, ũ, r_k, d[, y]) -> (x⁺, J, ∇ℓ, ∇²) and terminal (x_N, r_N) -> (∇V_f,
    ∇²V_f): SX for the exact Hessian; MX calls for the Gauss-Newton one (a given ``dynamics``
    implementation is Gauss-Newton only).
    ``sensitivity``: the :func:`sensitivity_dynamics` to call (Gauss-Newton), default a new one."""
    pb = problem
    nx, nu, n = pb.nx, pb.nu, pb.nq
    rl = pb.reference_layout
    n_node = rl.n_node
    dt = pb.dt
    if hessian == "gauss-newton":
        # MX around calls: the sensitivity (its C shared with the prediction), the cost's
        # Gauss-Newton terms (SX), and the terminal's dense products as loops, not unrolled.
        r_stage, r_term = least_squares_residuals(pb)
        G = sensitivity_dynamics(pb, dynamics) if sensitivity is None else sensitivity
        x, us, rk, d, w = (ca.MX.sym(k, m) for k, m in (("x", nx), ("u", nu), ("r", n_node), ("d", nu),
                                                        ("w", rl.n_weights)))
        xn, J = G(x, us, d)
        grad, hess = _gauss_newton_terms(r_stage, 2, "stage_cost")(x, us, rk, w)
        stage = ca.Function("stage", [x, us, rk, d, w], [xn, J, grad, hess])
        xN, rN_sym, wN = ca.MX.sym("xN", nx), ca.MX.sym("rN", n_node), ca.MX.sym("wN", rl.n_terminal_weights)
        if r_term is None:
            gN, HN = ca.MX(ca.DM.zeros(nx)), ca.MX(ca.DM.zeros(nx, nx))
        else:
            rN, JN = _with_jacobian(r_term, "rN_jac")(xN, rN_sym, wN)
            gN, HN = 2.0 * ca.mtimes(JN.T, rN), 2.0 * ca.mtimes(JN.T, JN)
        terminal = ca.Function("terminal", [xN, rN_sym, wN], [ca.densify(gN), ca.densify(HN)])
        return stage, terminal
    if dynamics is not None:
        raise ProblemError("hessian='exact' needs the dynamics' second derivatives: not with compiled dynamics")
    # Exact Hessian of the Lagrangian ℓ + yᵀ(x_{k+1} − F(x, u)) on the inlined SX dynamics.
    x, us, rk, d, w = (ca.SX.sym(k, m) for k, m in (("x", nx), ("u", nu), ("r", n_node), ("d", nu),
                                                    ("w", rl.n_weights)))
    xN, rN_sym, wN = ca.SX.sym("xN", nx), ca.SX.sym("rN", n_node), ca.SX.sym("wN", rl.n_terminal_weights)
    z = ca.vertcat(x, us)
    y = ca.SX.sym("y", nx)
    umax = ca.DM(pb.u_max)
    ell = dt * pb.objective.weighted_stage_cost(x, umax * us, node_reference(pb, rk), n, w)
    xn = discrete_dynamics(pb.model.f, pb.integrator, pb.substeps)(x, umax * us + d, dt)
    J = ca.jacobian(xn, z)
    grad = ca.gradient(ell, z)
    hess = ca.hessian(ell - ca.dot(y, xn), z)[0]
    stage = ca.Function("stage", [x, us, rk, d, w, y], [xn, J, grad, ca.densify(hess)])
    VN = pb.terminal_cost(xN, node_reference(pb, rN_sym), wN)
    gN, HN = ca.gradient(VN, xN), ca.hessian(VN, xN)[0]
    terminal = ca.Function("terminal", [xN, rN_sym, wN], [ca.densify(ca.SX(gN)), ca.densify(ca.SX(HN))])
    return stage, terminal


def stage_function(problem: OptimalControlProblem, hessian: str = "gauss-newton",
                   dynamics: ca.Function | None = None, sensitivity: ca.Function | None = None) -> ca.Function:
    """The linearisation over the horizon in one call: w̄ (and the dynamics multipliers Y
    (nx, N) for the exact Hessian) and the parameters p (references and disturbance,
    :class:`~mpc.formulation.references.ReferenceLayout`) -> defects c (nx, N), Jacobians [A_k B_k]
    (nx, nz N), stage gradients (nz, N), stage Hessians (nz, nz N), terminal gradient (nx)
    and Hessian (nx, nx). The stage function is mapped over the horizon (a loop in C).
    ``dynamics``: as for :func:`sensitivity_dynamics`; ``sensitivity``: the one to call
    (e.g. shared with the RTI's prediction), default a new one.
    """
    pb = problem
    nx, N = pb.nx, pb.steps
    stage, terminal = _stage_functions(pb, hessian, dynamics, sensitivity)
    w = ca.MX.sym("w", nlp_layout(pb).n_w)
    rl = pb.reference_layout
    p = ca.MX.sym("p", rl.size)
    R = ca.reshape(p[: rl.n_node * (N + 1)], rl.n_node, N + 1)
    d = ca.repmat(rl.symbolic(p)[3], 1, N)
    w_stage, w_terminal = rl.weights_symbolic(p)
    W = ca.repmat(w_stage, 1, N)
    X, xN, U, _ = nlp_layout(pb).symbolic(w)
    inputs, names = [w], ["w"]
    if hessian == "gauss-newton":
        xn, J, grad, hess = stage.map(N, "serial")(X, U, R[:, :N], d, W)
    else:
        Y = ca.MX.sym("Y", nx, N)
        inputs.append(Y)
        names.append("Y")
        xn, J, grad, hess = stage.map(N, "serial")(X, U, R[:, :N], d, W, Y)
    c = xn - ca.horzcat(X[:, 1:], xN)
    gN, HN = terminal(xN, R[:, N], w_terminal)
    outs = [ca.densify(e) for e in (c, J, grad, hess, gN, HN)]
    return ca.Function("rti_stages", inputs + [p], outs, names + ["p"], list(STAGE_OUTPUTS))
