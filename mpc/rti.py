r"""Real-time iteration (RTI) NMPC: one SQP step per sampling instant on proxqp.

The RTI scheme (Diehl, Bock, Schlöder 2005) replaces the full NLP solve of
:class:`~mpc.controller.NMPC` by a single Gauss-Newton SQP step per sampling instant,
split in two phases:

* **preparation** (before the new state is known): fold the last QP step into the
  iterate, shift it by one interval, linearise the dynamics and the cost around it, build
  the QP matrices, load them into proxqp and (``predictor=True``, the default) solve the
  QP once at the predicted state Δx₀ = 0;
* **feedback** (once the measurement ``y`` arrives): embed ``Δx₀ = y − x̄₀``, which only
  moves the QP's gradient and constraint bounds, and return ``u₀`` of the new QP's
  solution. Nothing else waits for the state. By default (condensed QP) the
  preparation also differentiated the predicted solution with respect to Δx₀ on its
  active set, so the feedback evaluates that affine map and checks the active set
  (feasibility, multiplier signs): the QP's exact solution in a few vector operations.
  Otherwise, or when the active set changes, proxqp re-solves from the predicted
  solution with its factorisation reused (without the prediction: from the shifted
  previous multipliers).

The transcription is :class:`~mpc.transcription.MultipleShooting`'s: stage-wise
``w = [x₀, ũ₀, …, x_N]`` with scaled torques ``ũ = u / u_max``, the same discrete
dynamics F(x, u, Δt) and the same bounds, so iterated to convergence on a fixed state
the RTI converges to the full NLP's solution (a fixed point of SQP is a KKT point).

QP (variables Δw = w − w̄)::

    min ½ Δwᵀ H Δw + ∇J(w̄)ᵀ Δw   s.t.  Δx₀ = y − x̄₀,
        Δx_{k+1} = A_k Δx_k + B_k Δũ_k + (F(x̄_k, ū_k) − x̄_{k+1}),   w_lo ≤ w̄ + Δw ≤ w_hi

and, for a problem with a path constraint lower ≤ h(x) ≤ upper
(``problem.path_constraint``, e.g. a parallel robot's actuator strokes), its
linearisation on the nodes k = 1..N of the (shifted) iterate,
``lower ≤ h(x̄_k) + ∂h/∂x(x̄_k) Δx_k ≤ upper`` (components with a finite bound only;
node 0 is the measurement, which no control changes), as general inequality rows
(:func:`path_function`). No path constraint, no rows.

H is the Gauss-Newton Hessian 2 J_rᵀ J_r of the least-squares cost (LQR, tracking and
a quadratic terminal cost are all ‖r(x, ũ)‖²), or the exact Hessian of the Lagrangian
with eigenvalue clipping per stage (``hessian='exact'``). Two QP forms:

* ``'condensed'`` (default, fastest here, see ``benchmarks/realtime_mpc.py``): the states
  are eliminated, proxqp's dense solver sees the N·n_u torque steps, the torque and the
  state bounds and the path rows (Δx_k affine in the torque steps: D_k Γ_k) as general rows (generated C for small problems, NumPy for large ones:
  :class:`NumpyCondenser`);
* ``'sparse'``: the stage-wise QP in proxqp's sparse solver (all of Δw, the dynamics as
  equality rows).

The hot-loop functions (F and its Jacobians through the variational equations of the
integrator, using ∂a/∂(q, v) = −M⁻¹ ∂RNEA/∂(q, v) and ∂a/∂u = M⁻¹; the residuals, the
cost gradient and Hessian; all mapped over the horizon in one function) are generated
by CasADi, compiled once with :func:`mpc.codegen.compile_shared_object` (the cache key
is the hash of the C source, which embeds the model's inertial parameters and the
problem's Δt, weights and target), loaded with ``casadi.external`` and evaluated through
a ``casadi.FunctionBuffer`` into preallocated NumPy arrays. Large custom dynamics (a closed
chain's reduced dynamics) are not inlined into the sensitivities: they are compiled once
with their Jacobian (:func:`mpc.codegen.compiled_function`) and the RTI code links to them.

Example::

    from mpc.controller import seed_mpc_problem
    from mpc.rti import RTIController
    ctrl = RTIController(seed_mpc_problem(load_robot("planar_2dof")))
    u = ctrl.make_step(y)          # same shape as NMPC.make_step
"""

from __future__ import annotations

import hashlib
import logging
import math
import time
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import casadi as ca
import numpy as np
import proxsuite
import scipy.sparse as sp
from scipy.linalg.lapack import dposv as _dposv

from toolkit import dynamics
from toolkit.robot import Robot

from .codegen import compile_shared_object, compiled_function, compiler_available
from .controller import StepRecord, shift
from .exceptions import ProblemError, SolverError
from .objectives import LQR, Objective, Tracking
from .problem import RestToRestProblem
from .transcription import MultipleShooting, discrete_dynamics

logger = logging.getLogger(__name__)

QP_FORMS = ("condensed", "sparse")
HESSIANS = ("gauss-newton", "exact")
# Version of the generated functions' layout: part of the source, hence of the cache key.
_LAYOUT_VERSION = "rti-v2"
# Above this condensing_ops count the condensing is NumPy's (BLAS), below it unrolled C (SX).
# The 6-PGK's N = 10 (199 k): unrolled, 7.4 MB of C (2 min of gcc) and 2.32 ms per RTI step;
# NumPy 0.17 MB and 2.09 ms (the arm's N = 10: 7 k, unrolled).
NUMPY_CONDENSING_OPS = 100_000
_SOLVED = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
_FROM_PREVIOUS = proxsuite.proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
_WARM = proxsuite.proxqp.InitialGuess.WARM_START
_COLD = proxsuite.proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS


@dataclass
class RTIStepRecord(StepRecord):
    """A :class:`~mpc.controller.StepRecord` plus the RTI's phase times.

    ``iterations`` counts proxqp iterations of this step's QP (its prediction solve in the
    previous preparation plus the feedback solve; 0 when the previous active set gave the
    solution and the affine feedback held); ``solve_time_s`` is the whole step (feedback
    + preparation). ``feedback_time_s`` runs from the measurement's arrival to u₀;
    ``preparation_time_s`` is the preparation run in this call after the feedback, i.e.
    for the next sampling instant. Step 0 is the initial SQP to convergence (all in
    ``feedback_time_s``). ``qp_status``: proxqp's status of the feedback solve, or
    'AFFINE_FEEDBACK'.
    """

    preparation_time_s: float = 0.0
    feedback_time_s: float = 0.0
    sqp_iterations: int = 1
    qp_status: str = ""


# ---------------------------------------------------------------------------------
# Least squares form of the objectives
# ---------------------------------------------------------------------------------
def _psd_sqrt(M: np.ndarray, name: str) -> np.ndarray:
    """S with SᵀS = M for a symmetric positive semi-definite M."""
    M = 0.5 * (M + M.T)
    lam, V = np.linalg.eigh(M)
    if lam.min() < -1e-10 * max(1.0, abs(lam.max())):
        raise ProblemError(f"{name} must be positive semi-definite for a least-squares (Gauss-Newton) cost")
    return (V * np.sqrt(np.clip(lam, 0.0, None))) @ V.T


def least_squares_residuals(problem: RestToRestProblem) -> tuple[ca.Function, ca.Function | None]:
    r"""Residuals with Δt·l(x, u) = ‖r(x, ũ)‖² and V_f(x_N) = ‖r_N(x_N)‖².

    Supports :class:`~mpc.objectives.LQR` (r = [S_Q δx; S_R̃ ũ] √Δt with
    R̃ = diag(u_max) R diag(u_max)) and :class:`~mpc.objectives.Tracking`
    (r = √(w Δt) (q − q_f)); the terminal residual is √β δx or S_P δx. Returns
    (r(x, ũ), r_N(x) or None for an equality terminal).
    """
    pb = problem
    nx, nu, n = pb.nx, pb.nu, pb.robot.nv
    dt = float(pb.horizon) / pb.steps
    x, us = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    dx = x - ca.DM(pb.xf)
    obj: Objective = pb.objective
    if isinstance(obj, LQR):
        Q, R = obj.matrices(nx, nu)
        Rt = np.diag(pb.u_max) @ R @ np.diag(pb.u_max)
        r = ca.vertcat(ca.mtimes(ca.DM(np.sqrt(dt) * _psd_sqrt(Q, "Q")), dx),
                       ca.mtimes(ca.DM(np.sqrt(dt) * _psd_sqrt(Rt, "R")), us))
    elif isinstance(obj, Tracking):
        if obj.weight < 0:
            raise ProblemError(f"tracking weight must be >= 0, got {obj.weight}")
        r = float(np.sqrt(obj.weight * dt)) * dx[:n]
    else:
        raise ProblemError(f"the Gauss-Newton RTI needs a least-squares objective (lqr or tracking), got "
                           f"'{obj.name}'; use hessian='exact'")
    r_stage = ca.Function("r", [x, us], [r], ["x", "u"], ["r"])
    if pb.terminal == "equality":
        return r_stage, None
    P = np.atleast_2d(np.asarray(pb.terminal_weight, dtype=np.float64))
    if P.size == 1:
        if P.item() < 0:
            raise ProblemError(f"terminal_weight must be >= 0, got {P.item()}")
        rN = float(np.sqrt(P.item())) * dx
    elif P.shape == (nx, nx):
        rN = ca.mtimes(ca.DM(_psd_sqrt(P, "terminal_weight")), dx)
    else:
        raise ProblemError(f"terminal_weight must be a scalar or a ({nx}, {nx}) matrix, got {P.shape}")
    return r_stage, ca.Function("rN", [x], [rN], ["x"], ["r"])


# ---------------------------------------------------------------------------------
# Generated functions
# ---------------------------------------------------------------------------------
def acceleration_jacobians(robot: Robot) -> ca.Function:
    """(q, v, τ) -> (a, ∂a/∂(q, v), ∂a/∂τ) from Pinocchio's ABA and RNEA (SX, kept as a call).

    ∂a/∂τ = M⁻¹ (ABA is linear in τ) and ∂a/∂(q, v) = −M⁻¹ ∂RNEA/∂(q, v) at a = ABA(q, v, τ)
    (differentiating RNEA(q, v, ABA(q, v, τ)) = τ): about half the operations of
    differentiating ABA itself.
    """
    n = robot.nv
    q, v, tau, a = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("tau", n), ca.SX.sym("a", n)
    acc = dynamics.forward_dynamics(robot)(q, v, tau)
    Minv = ca.jacobian(acc, tau)
    rnea = dynamics.inverse_dynamics(robot)(q, v, a)
    drnea = ca.Function("drnea", [q, v, a], [ca.jacobian(rnea, ca.vertcat(q, v))])
    Jqv = -ca.mtimes(Minv, drnea(q, v, acc))
    return ca.Function("aba_derivatives", [q, v, tau], [acc, Jqv, Minv], ["q", "v", "tau"],
                       ["a", "da_dqv", "da_dtau"], {"never_inline": True})


def custom_acceleration_jacobians(f: ca.Function, n: int) -> ca.Function:
    """(q, v, τ) -> (a, ∂a/∂(q, v), ∂a/∂τ) of a problem's own ẋ = f(x, u) = (v, a) (SX, by AD)."""
    q, v, tau = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("tau", n)
    acc = f(ca.vertcat(q, v), tau)[n:]
    return ca.Function("f_derivatives", [q, v, tau], [acc, ca.jacobian(acc, ca.vertcat(q, v)), ca.jacobian(acc, tau)],
                       ["q", "v", "tau"], ["a", "da_dqv", "da_dtau"])


def sensitivity_dynamics(problem: RestToRestProblem, dynamics: ca.Function | None = None) -> ca.Function:
    """x⁺, [∂x⁺/∂x, ∂x⁺/∂ũ] = G(x, ũ) for one shooting interval.

    The problem's integrator (``substeps`` steps, via :func:`~toolkit.integrators.discrete_dynamics`)
    applied to the state augmented with its sensitivity S = ∂x/∂(x₀, u), Ṡ = ∂f/∂x S + ∂f/∂u:
    for an explicit Runge-Kutta method with a fixed step this is exactly the Jacobian of F.
    A problem with its own dynamics (``problem.dynamics``) is differentiated by AD.
    ``dynamics``: an implementation of the problem's f to call instead (e.g. the compiled C of
    :func:`~mpc.codegen.compiled_function`): G is then an MX Function whose Jacobian comes
    from f's own (``jac_<name>``), so f's graph is not copied into every RK4 stage.
    """
    pb = problem
    n, nx, nu = pb.robot.nv, pb.nx, pb.nu
    nz = nx + nu
    dt = float(pb.horizon) / pb.steps
    umax = ca.DM(pb.u_max)
    if dynamics is not None:
        xm, um = ca.MX.sym("x", nx), ca.MX.sym("u", nu)
        xn = discrete_dynamics(dynamics, pb.integrator, pb.substeps)(xm, umax * um, dt)
        return ca.Function("G", [xm, um], [xn, ca.jacobian(xn, ca.vertcat(xm, um))], ["x", "u"], ["x_next", "jac"])
    custom = getattr(pb, "dynamics", None)
    jac = acceleration_jacobians(pb.robot) if custom is None else custom_acceleration_jacobians(custom, n)
    z, u = ca.SX.sym("z", nx + nx * nz), ca.SX.sym("u", nu)
    x, S = z[:nx], ca.reshape(z[nx:], nx, nz)
    a, Jqv, Minv = jac(x[:n], x[n:], u)
    dS = ca.vertcat(S[n:, :], ca.mtimes(Jqv, S) + ca.horzcat(ca.SX.zeros(n, nx), Minv))
    f_aug = ca.Function("f_aug", [z, u], [ca.vertcat(x[n:], a, ca.vec(dS))])
    F_aug = discrete_dynamics(f_aug, pb.integrator, pb.substeps)
    xs, us = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    z0 = ca.vertcat(xs, ca.vec(ca.horzcat(ca.DM.eye(nx), ca.DM.zeros(nx, nu))))
    z1 = F_aug(z0, umax * us, dt)
    J = ca.reshape(z1[nx:], nx, nz)
    J = ca.horzcat(J[:, :nx], ca.mtimes(J[:, nx:], ca.diag(umax)))
    return ca.Function("G", [xs, us], [z1[:nx], J], ["x", "u"], ["x_next", "jac"])


def _stage_functions(problem: RestToRestProblem, ms: MultipleShooting, hessian: str,
                     dynamics: ca.Function | None = None) -> tuple[ca.Function, ca.Function]:
    """Per-interval (x, ũ[, y]) -> (x⁺, J, ∇ℓ, ∇²) and terminal x_N -> (∇V_f, ∇²V_f) (SX;
    MX around a given ``dynamics`` implementation, Gauss-Newton only)."""
    pb = problem
    nx, nu, n = pb.nx, pb.nu, pb.robot.nv
    nz = nx + nu
    dt = float(pb.horizon) / pb.steps
    sym = ca.MX.sym if dynamics is not None else ca.SX.sym
    x, us, xN = sym("x", nx), sym("u", nu), ca.SX.sym("xN", nx)
    z = ca.vertcat(x, us)
    if hessian == "gauss-newton":
        r_stage, r_term = least_squares_residuals(pb)
        G = sensitivity_dynamics(pb, dynamics)
        xn, J = G(x, us)
        r = r_stage(x, us)
        Jr = ca.jacobian(r, z)
        grad, hess = 2.0 * ca.mtimes(Jr.T, r), 2.0 * ca.mtimes(Jr.T, Jr)
        stage = ca.Function("stage", [x, us], [xn, J, grad, ca.densify(hess)])
        if r_term is None:
            gN, HN = ca.DM.zeros(nx), ca.DM.zeros(nx, nx)
        else:
            rN = r_term(xN)
            JN = ca.jacobian(rN, xN)
            gN, HN = 2.0 * ca.mtimes(JN.T, rN), 2.0 * ca.mtimes(JN.T, JN)
    else:
        if dynamics is not None:
            raise ProblemError("hessian='exact' needs the dynamics' second derivatives: not with compiled dynamics")
        # Exact Hessian of the Lagrangian ℓ + yᵀ(x_{k+1} − F(x, u)) on the inlined SX dynamics.
        y = ca.SX.sym("y", nx)
        umax = ca.DM(pb.u_max)
        ell = dt * pb.objective.stage_cost(x, umax * us, ca.DM(pb.xf), n)
        xn = ms.F(x, umax * us, dt)
        J = ca.jacobian(xn, z)
        grad = ca.gradient(ell, z)
        hess = ca.hessian(ell - ca.dot(y, xn), z)[0]
        stage = ca.Function("stage", [x, us, y], [xn, J, grad, ca.densify(hess)])
        if pb.terminal == "equality":
            gN, HN = ca.DM.zeros(nx), ca.DM.zeros(nx, nx)
        else:
            P = np.atleast_2d(np.asarray(pb.terminal_weight, dtype=np.float64))
            P = P.item() * np.eye(nx) if P.size == 1 else P
            dxN = xN - ca.DM(pb.xf)
            gN, HN = 2.0 * ca.mtimes(ca.DM(P), dxN), ca.DM(2.0 * P)
    terminal = ca.Function("terminal", [xN], [ca.densify(ca.SX(gN)), ca.densify(ca.SX(HN))])
    return stage, terminal


def stage_function(problem: RestToRestProblem, hessian: str = "gauss-newton",
                   dynamics: ca.Function | None = None) -> ca.Function:
    """The linearisation over the horizon in one call: w̄ (and the dynamics multipliers Y
    (nx, N) for the exact Hessian) -> defects c (nx, N), Jacobians [A_k B_k] (nx, nz N),
    stage gradients (nz, N), stage Hessians (nz, nz N), terminal gradient (nx) and
    Hessian (nx, nx). The stage function is mapped over the horizon (a loop in C).
    ``dynamics``: as for :func:`sensitivity_dynamics`.
    """
    pb = problem
    ms = MultipleShooting(pb)
    nx, N = pb.nx, pb.steps
    stage, terminal = _stage_functions(pb, ms, hessian, dynamics)
    w = ca.MX.sym("w", ms.layout.n_w)
    X, xN, U, _ = ms.layout.symbolic(w)
    inputs, names = [w], ["w"]
    if hessian == "gauss-newton":
        xn, J, grad, hess = stage.map(N, "serial")(X, U)
    else:
        Y = ca.MX.sym("Y", nx, N)
        inputs.append(Y)
        names.append("Y")
        xn, J, grad, hess = stage.map(N, "serial")(X, U, Y)
    c = xn - ca.horzcat(X[:, 1:], xN)
    gN, HN = terminal(xN)
    outs = [ca.densify(e) for e in (c, J, grad, hess, gN, HN)]
    return ca.Function("rti_stages", inputs, outs, names, list(STAGE_OUTPUTS))


STAGE_OUTPUTS = ("c", "jac", "grad", "hess", "gN", "HN")
CONDENSED_OUTPUTS = ("H", "g0", "G", "C", "l0", "u0", "Phi", "T", "Aeq", "b0", "PhiN", "E", "e0")


def condensed_rows(problem: RestToRestProblem) -> np.ndarray:
    """Indices (into the stage-major state vector [x_0; …; x_N]) of the state entries of
    x_1..x_N with a finite bound: the condensed QP's state-bound rows."""
    ms = MultipleShooting(problem)
    nx, nz, N = problem.nx, problem.nx + problem.nu, problem.steps
    rows = []
    for k in range(1, N + 1):
        for i in range(nx):
            j = k * nz + i
            if np.isfinite(ms.lbw[j]) or np.isfinite(ms.ubw[j]):
                rows.append(k * nx + i)
    return np.array(rows, dtype=np.int64)


def condensing_ops(problem: RestToRestProblem) -> int:
    """Rough operation count of condensing (decides SX, unrolled, or MX, with loops)."""
    nx, nu, N = problem.nx, problem.nu, problem.steps
    return N * N * nx * nu * (nx + nu) + 4 * N * nx**3


def condensing_function(problem: RestToRestProblem, sym: Any = None) -> ca.Function:
    r"""Eliminate the states: the stage outputs and w̄ -> the dense QP in ΔU = Δũ_{0..N-1}.

    With X = x̄ + d + Φ δ0 + Γ ΔU (forward recursion ``T_{k+1} = A_k T_k + [c_k | 0 | B_k]``
    on T_k = [d_k | Φ_k | Γ_k]) and the backward recursion W_k = Q_k + A_kᵀ W_{k+1} A_k,
    v_k = Q_k d_k + q_k + A_kᵀ v_{k+1}, the condensed Hessian blocks are
    H_kk = R_k + B_kᵀ W_{k+1} B_k and H_kj = K_k Γ_kj (j < k) with
    K_k = S_k + B_kᵀ W_{k+1} A_k, the gradient g = g0 + G δ0 with
    g0_k = r_k + S_k d_k + B_kᵀ v_{k+1} and G_k = K_k Φ_k: O(N² n_x n_u (n_x + n_u)).

    Outputs: H (nU, nU), g0 (nU), G (nU, nx), C = [Γ_rows; I] (n_in, nU), l0, u0 (n_in),
    Phi (n_in, nx) (l = l0 − Phi δ0), T ((N+1) nx, 1 + nx + nU) (the affine state map),
    Aeq = Γ_N, b0 = x_f − x̄_N − d_N, PhiN = Φ_N (terminal equality), and the feedback's
    affine map of δ0 in one: [g; l; u; b] = e0 + E δ0. ``sym``: ca.SX
    (unrolled scalar code, small problems) or ca.MX (matrix operations); default by size.
    """
    pb = problem
    ms = MultipleShooting(pb)
    nx, nu, N = pb.nx, pb.nu, pb.steps
    nz, nU = nx + nu, N * nu
    if sym is None:
        sym = ca.SX if condensing_ops(pb) <= NUMPY_CONDENSING_OPS else ca.MX
    c, J = sym.sym("c", nx, N), sym.sym("jac", nx, nz * N)
    grad, hess = sym.sym("grad", nz, N), sym.sym("hess", nz, nz * N)
    gN, HN = sym.sym("gN", nx), sym.sym("HN", nx, nx)
    w = sym.sym("w", ms.layout.n_w)
    X, xN, U, _ = ms.layout.symbolic(w)
    A = [J[:, k * nz: k * nz + nx] for k in range(N)]
    B = [J[:, k * nz + nx: (k + 1) * nz] for k in range(N)]
    Q = [hess[:nx, k * nz: k * nz + nx] for k in range(N)]
    S = [hess[nx:, k * nz: k * nz + nx] for k in range(N)]
    R = [hess[nx:, k * nz + nx: (k + 1) * nz] for k in range(N)]
    # Forward: T_k = [d_k | Φ_k | Γ_k] (nx, 1 + nx + k nu).
    T = [ca.horzcat(sym.zeros(nx, 1), sym.eye(nx))]
    for k in range(N):
        AT = ca.mtimes(A[k], T[k])
        T.append(ca.horzcat(AT[:, 0] + c[:, k], AT[:, 1:], B[k]))
    d = [Tk[:, 0] for Tk in T]
    # Backward.
    W, v = HN, ca.mtimes(HN, d[N]) + gN
    g_blocks, G_blocks, H_rows, H_diag = [None] * N, [None] * N, [None] * N, [None] * N
    for k in range(N - 1, -1, -1):
        WA, WB = ca.mtimes(W, A[k]), ca.mtimes(W, B[k])
        K = S[k] + ca.mtimes(B[k].T, WA)
        H_diag[k] = R[k] + ca.mtimes(B[k].T, WB)
        g_blocks[k] = grad[nx:, k] + ca.mtimes(S[k], d[k]) + ca.mtimes(B[k].T, v)
        KT = ca.mtimes(K, T[k])
        G_blocks[k] = KT[:, 1: 1 + nx]
        H_rows[k] = KT[:, 1 + nx:]
        if k > 0:
            v = ca.mtimes(Q[k], d[k]) + grad[:nx, k] + ca.mtimes(A[k].T, v)
            W = Q[k] + ca.mtimes(A[k].T, WA)
    H_low = ca.vertcat(*[ca.horzcat(H_rows[k], sym.zeros(nu, nU - k * nu)) for k in range(N)])
    H = H_low + H_low.T + ca.diagcat(*H_diag)
    Tfull = ca.vertcat(*[ca.horzcat(T[k], sym.zeros(nx, nU - k * nu)) for k in range(N + 1)])
    rows = condensed_rows(pb)
    xsel = [int((r // nx) * nz + r % nx) for r in rows]
    n_rows = len(rows)
    if n_rows:
        Tr = Tfull[[int(r) for r in rows], :]
        lo, hi = ms.lbw[xsel], ms.ubw[xsel]
        off = w[xsel] + Tr[:, 0]
        C = ca.vertcat(Tr[:, 1 + nx:], sym.eye(nU))
        Phi = ca.vertcat(Tr[:, 1: 1 + nx], sym.zeros(nU, nx))
        l0 = ca.vertcat(ca.DM(lo) - off, -1.0 - ca.vec(U))
        u0 = ca.vertcat(ca.DM(hi) - off, 1.0 - ca.vec(U))
    else:
        C, Phi = sym.eye(nU), sym.zeros(nU, nx)
        l0, u0 = -1.0 - ca.vec(U), 1.0 - ca.vec(U)
    Aeq, PhiN = T[N][:, 1 + nx:], T[N][:, 1: 1 + nx]
    b0 = ca.DM(pb.xf) - xN - d[N]
    g0, G = ca.vertcat(*g_blocks), ca.vertcat(*G_blocks)
    E, e0 = [G, -Phi, -Phi], [g0, l0, u0]
    if pb.terminal == "equality":
        E.append(-PhiN)
        e0.append(b0)
    outs = [ca.densify(e) for e in (H, g0, G, C, l0, u0, Phi, Tfull, Aeq, b0, PhiN, ca.vertcat(*E), ca.vertcat(*e0))]
    return ca.Function("rti_condense", [c, J, grad, hess, gN, HN, w], outs,
                       list(STAGE_OUTPUTS) + ["w"], list(CONDENSED_OUTPUTS))


def numpy_condensing(problem: RestToRestProblem) -> bool:
    """Whether the condensing runs in NumPy (:class:`NumpyCondenser`) rather than generated C."""
    return condensing_ops(problem) > NUMPY_CONDENSING_OPS


class NumpyCondenser:
    r""":func:`condensing_function`'s outputs computed with NumPy (BLAS) from the stage outputs.

    For large problems (``condensing_ops`` above :data:`NUMPY_CONDENSING_OPS`, e.g. UR5 with
    N = 20) CasADi's generated matrix code is slower than NumPy: the same recursions, with
    only the inherently sequential ones looped over the stages,

    - forward ``T_{k+1} = A_k T_k + [c_k | 0 | B_k]`` (T_k = [d_k | Φ_k | Γ_k]),
    - backward ``W_k = Q_k + A_kᵀ W_{k+1} A_k``, ``v_k = Q_k d_k + q_k + A_kᵀ v_{k+1}``,

    and the rest batched over k: ``K_k = S_k + B_kᵀ W_{k+1} A_k``,
    ``H_kk = R_k + B_kᵀ W_{k+1} B_k``, ``g0_k = r_k + S_k d_k + B_kᵀ v_{k+1}``,
    ``[G_k | H_k,<k] = K_k [Φ_k | Γ_k]``. ``outputs`` are flat arrays in CasADi's
    (column-major) layout, in the order of :data:`CONDENSED_OUTPUTS`.
    """

    def __init__(self, problem: RestToRestProblem, stage_outputs: list[np.ndarray], w: np.ndarray):
        pb = problem
        ms = MultipleShooting(pb)
        nx, nu, N = pb.nx, pb.nu, pb.steps
        nz, nU = nx + nu, N * nu
        self.nx, self.nu, self.N, self.nU = nx, nu, N, nU
        self.w = w
        c, J, grad, hess, gN, HN = stage_outputs
        self.c = c.reshape(N, nx)
        JT = J.reshape(N, nz, nx)
        self.A, self.B = JT[:, :nx, :].transpose(0, 2, 1), JT[:, nx:, :].transpose(0, 2, 1)
        self.grad = grad.reshape(N, nz)
        hs = hess.reshape(N, nz, nz)
        self.Q, self.S, self.R = hs[:, :nx, :nx], hs[:, nx:, :nx], hs[:, nx:, nx:]
        self.gN, self.HN = gN, HN.reshape(nx, nx)
        rows = condensed_rows(pb)
        self.rows = rows
        xsel = (rows // nx) * nz + rows % nx
        self.xsel = xsel
        self.lo, self.hi = ms.lbw[xsel], ms.ubw[xsel]
        self.u_idx = np.concatenate([k * nz + nx + np.arange(nu) for k in range(N)])
        self.xN = slice(N * nz, N * nz + nx)
        self.xf = pb.xf.copy()
        self.eq = pb.terminal == "equality"
        n_rows = rows.size
        n_in = n_rows + nU
        n_e = nU + 2 * n_in + (nx if self.eq else 0)
        ncol = 1 + nx + nU
        sizes = dict(H=nU * nU, g0=nU, G=nU * nx, C=n_in * nU, l0=n_in, u0=n_in, Phi=n_in * nx,
                     T=(N + 1) * nx * ncol, Aeq=nx * nU, b0=nx, PhiN=nx * nx, E=n_e * nx, e0=n_e)
        self.outputs = [np.zeros(sizes[name]) for name in CONDENSED_OUTPUTS]
        out = dict(zip(CONDENSED_OUTPUTS, self.outputs))
        F = lambda name, shape: out[name].reshape(shape, order="F")  # noqa: E731
        self.H, self.G, self.C = F("H", (nU, nU)), F("G", (nU, nx)), F("C", (n_in, nU))
        self.Phi, self.Tout = F("Phi", (n_in, nx)), F("T", ((N + 1) * nx, ncol))
        self.Aeq, self.PhiN, self.E = F("Aeq", (nx, nU)), F("PhiN", (nx, nx)), F("E", (n_e, nx))
        self.g0, self.l0, self.u0, self.b0, self.e0 = out["g0"], out["l0"], out["u0"], out["b0"], out["e0"]
        self.C[n_rows:, :] = np.eye(nU)  # the torque rows (constant)
        self.n_rows, self.n_in = n_rows, n_in
        self.T = np.zeros((N + 1, nx, ncol))
        self.T[0, :, 1: 1 + nx] = np.eye(nx)
        # Forward increments [c_k | 0 | B_k in column block k]; backward M_k = [W_k | v_k].
        self.inc = np.zeros((N, nx, ncol))
        self.inc_B = self.inc[:, :, 1 + nx:].reshape(N, nx, N, nu)
        self.stage = np.arange(N)
        self.M, self.Qa = np.zeros((N + 1, nx, nx + 1)), np.zeros((N, nx, nx + 1))
        self.X = np.zeros((nx, nx + 1))

    def __call__(self) -> None:
        nx, nu, N, nU = self.nx, self.nu, self.N, self.nU
        A, B, T, inc, M, X = self.A, self.B, self.T, self.inc, self.M, self.X
        inc[:, :, 0] = self.c
        self.inc_B[self.stage, :, self.stage, :] = B
        for k in range(N):  # forward: the affine state map
            np.matmul(A[k], T[k], out=T[k + 1])
            T[k + 1] += inc[k]
        d = T[:, :, 0]
        q, r = self.grad[:, :nx], self.grad[:, nx:]
        M[N, :, :nx] = self.HN
        M[N, :, nx] = self.HN @ d[N] + self.gN
        self.Qa[:, :, :nx] = self.Q
        self.Qa[:, :, nx] = (self.Q @ d[:N, :, None])[..., 0] + q
        for k in range(N - 1, 0, -1):  # backward: M_k = A_kᵀ M_{k+1} [A_k 0; 0 1] + [Q_k | Q_k d_k + q_k]
            np.matmul(A[k].T, M[k + 1], out=X)
            np.matmul(X[:, :nx], A[k], out=M[k, :, :nx])
            M[k, :, nx] = X[:, nx]
            M[k] += self.Qa[k]
        Wn, vn = M[1:, :, :nx], M[1:, :, nx:]  # W_{k+1}, v_{k+1} for stage k
        Bt = B.transpose(0, 2, 1)
        K = self.S + Bt @ (Wn @ A)
        Hkk = self.R + Bt @ (Wn @ B)
        g = r + (self.S @ d[:N, :, None])[..., 0] + (Bt @ vn)[..., 0]
        KT = K @ T[:N]  # (N, nu, 1 + nx + nU): [K d | G_k | H_k,<k (zero from column k nu on)]
        L = KT[:, :, 1 + nx:].reshape(nU, nU)
        np.add(L, L.T, out=self.H)
        for k in range(N):
            self.H[k * nu: (k + 1) * nu, k * nu: (k + 1) * nu] += Hkk[k]
        self.g0[:] = g.reshape(-1)
        self.G[:] = KT[:, :, 1: 1 + nx].reshape(nU, nx)
        Tf = T.reshape(-1, T.shape[2])
        self.Tout[:] = Tf
        Tr = Tf[self.rows]
        nr = self.n_rows
        self.C[:nr] = Tr[:, 1 + nx:]
        self.Phi[:nr] = Tr[:, 1: 1 + nx]
        off = self.w[self.xsel] + Tr[:, 0]
        U = self.w[self.u_idx]
        np.subtract(self.lo, off, out=self.l0[:nr])
        np.subtract(self.hi, off, out=self.u0[:nr])
        np.subtract(-1.0, U, out=self.l0[nr:])
        np.subtract(1.0, U, out=self.u0[nr:])
        self.Aeq[:] = T[N, :, 1 + nx:]
        self.PhiN[:] = T[N, :, 1: 1 + nx]
        np.subtract(self.xf - self.w[self.xN], d[N], out=self.b0)
        n_in = self.n_in
        self.E[:nU] = self.G
        np.negative(self.Phi, out=self.E[nU: nU + n_in])
        self.E[nU + n_in: nU + 2 * n_in] = self.E[nU: nU + n_in]
        parts = [self.g0, self.l0, self.u0]
        if self.eq:
            np.negative(self.PhiN, out=self.E[nU + 2 * n_in:])
            parts.append(self.b0)
        np.concatenate(parts, out=self.e0)


def path_rows(problem: RestToRestProblem) -> np.ndarray:
    """Indices of the path constraint's components with a finite bound (the QP's rows per
    node); empty without a path constraint."""
    pc = problem.path_constraint
    if pc is None:
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(np.isfinite(pc.lower) | np.isfinite(pc.upper)).astype(np.int64)


def path_function(problem: RestToRestProblem) -> ca.Function:
    r"""The path constraint linearised on the iterate's nodes 1..N: w̄ -> h(x̄_k) (n_h, N) and
    D = [∂h/∂x(x̄_1) … ∂h/∂x(x̄_N)] (n_h, n_x N), for the components of :func:`path_rows`.

    The QP rows are h(x̄_k) + D_k Δx_k ∈ [lower, upper] (h's units). Node 0 is the measured
    state, which the controller cannot change: it has no row (the NLP's row there is fixed).
    """
    pb = problem
    sel = [int(i) for i in path_rows(pb)]
    if not sel:
        raise ProblemError("path_function needs a problem with a path_constraint with a finite bound")
    ms = MultipleShooting(pb)
    x = ca.SX.sym("x", pb.nx)
    h = pb.path_constraint.function(x)[sel]
    node = ca.Function("path_node", [x], [h, ca.densify(ca.jacobian(h, x))])
    w = ca.MX.sym("w", ms.layout.n_w)
    X, xN, _, _ = ms.layout.symbolic(w)
    hk, Dk = node.map(pb.steps, "serial")(ca.horzcat(X[:, 1:], xN))
    return ca.Function("rti_path", [w], [ca.densify(hk), ca.densify(Dk)], ["w"], ["h", "D"])


def rti_functions(problem: RestToRestProblem, hessian: str = "gauss-newton",
                  dynamics: ca.Function | None = None) -> list[ca.Function]:
    """The functions compiled for a problem: ``rti_stages``, ``rti_condense`` and, for the
    Gauss-Newton Hessian, ``rti_prep`` = condensing ∘ stages (the whole preparation in one
    call); only ``rti_stages`` when the condensing runs in NumPy (large problems); plus
    ``rti_path`` (:func:`path_function`) for a problem with a path constraint.
    ``dynamics``: as for :func:`sensitivity_dynamics`."""
    stages = stage_function(problem, hessian, dynamics)
    extra = [path_function(problem)] if path_rows(problem).size else []
    if numpy_condensing(problem):
        return [stages] + extra
    condense = condensing_function(problem)
    funs = [stages, condense]
    if hessian == "gauss-newton":
        w = ca.MX.sym("w", stages.size1_in(0))
        outs = condense(*stages(w), w)
        funs.append(ca.Function("rti_prep", [w], list(outs), ["w"], list(CONDENSED_OUTPUTS)))
    return funs + extra


def compiled_rti_functions(problem: RestToRestProblem, hessian: str = "gauss-newton", *,
                           compile: bool = True) -> tuple[dict[str, ca.Function], dict[str, Any]]:
    """:func:`rti_functions` compiled to C in one shared object (cached on disk), loaded
    with ``casadi.external``.

    Returns ({name: function}, info) with info = {generate_s, compile_s, cached, path,
    compiled, source_bytes, source_sha256[, dynamics]}. The cache key is the hash of the
    generated source, which holds every number of the model and the problem the functions use.

    Large custom dynamics (more than :data:`~mpc.solvers.LARGE_DYNAMICS_INSTRUCTIONS`, e.g.
    the 6-PGK's reduced dynamics) with the Gauss-Newton Hessian are compiled on their own
    with their Jacobian (:func:`~mpc.codegen.compiled_function`, shared with the NLP
    solver's) and the RTI functions call them: info["dynamics"] describes that object.
    Inlining them into every RK4 stage's sensitivity made 15 MB of C (7 min of gcc).
    """
    from .solvers import large_dynamics, resolve_hessian

    start = time.perf_counter()
    requested, compile = compile, compile and compiler_available()
    custom = problem.dynamics
    dyn_info: dict[str, Any] | None = None
    dynamics = None
    if custom is not None and custom.is_a("External"):
        # Someone else's compiled f: called as it is; the RTI code cannot link to it, so it stays on the VM.
        if hessian == "exact":
            resolve_hessian("exact", custom)  # refuses it: an External has no second derivatives
        dynamics, compile = custom, False
        logger.info("dynamics '%s' are an External: the RTI functions run on CasADi's virtual machine", custom.name())
    elif compile and custom is not None and hessian == "gauss-newton" and large_dynamics(custom):
        dynamics, dyn_info = compiled_function(custom)
    funs = rti_functions(problem, hessian, dynamics)
    if not compile:
        if requested and not compiler_available():
            logger.warning("no C compiler found: the RTI functions run on CasADi's virtual machine")
        return {f.name(): f for f in funs}, {"generate_s": time.perf_counter() - start, "compile_s": 0.0,
                                             "cached": False, "path": None, "compiled": False, "source_bytes": 0}
    gen = ca.CodeGenerator("rti.c", {"with_header": False})
    for f in funs:
        gen.add(f)
    source = f"/* pinmpc {_LAYOUT_VERSION} */\n" + gen.dump()
    generated = time.perf_counter()
    link = (dyn_info["path"],) if dyn_info else ()
    so_path, cached = compile_shared_object(source, "rti", link=link)
    compiled = time.perf_counter()
    try:
        ext = {f.name(): ca.external(f.name(), str(so_path)) for f in funs}
    except RuntimeError as exc:
        raise SolverError(f"cannot load the compiled RTI functions {so_path}: {exc}") from None
    info = {"generate_s": generated - start, "compile_s": compiled - generated, "cached": cached,
            "path": str(so_path), "compiled": True, "source_bytes": len(source),
            "source_sha256": hashlib.sha256(source.encode()).hexdigest()[:20]}
    if dyn_info:
        info["dynamics"] = dyn_info
    logger.info("RTI functions: generated in %.2f s, %s in %.2f s (%s)", info["generate_s"],
                "loaded from cache" if cached else "compiled", info["compile_s"], so_path.name)
    return ext, info


class _Buffered:
    """A casadi Function evaluated through a FunctionBuffer into preallocated float64 arrays.

    ``outputs[i]`` is a flat array holding output i column-major (CasADi's layout).
    """

    def __init__(self, fun: ca.Function, inputs: list[np.ndarray]):
        self.fun = fun
        self.inputs = inputs
        self.outputs = [np.zeros(fun.nnz_out(i)) for i in range(fun.n_out())]
        for i in range(fun.n_out()):
            if fun.sparsity_out(i).nnz() != fun.sparsity_out(i).numel():
                raise SolverError(f"output {fun.name_out(i)} of {fun.name()} is not dense")
        self._buf, self._trigger = fun.buffer()
        for i, a in enumerate(inputs):
            if a.size != fun.nnz_in(i) or not a.flags.c_contiguous:
                raise SolverError(f"input {i} of {fun.name()}: need a contiguous array of {fun.nnz_in(i)}")
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate(self.outputs):
            self._buf.set_res(i, memoryview(a))

    def __call__(self) -> None:
        self._trigger()
        if self._buf.ret() != 0:
            raise SolverError(f"{self.fun.name()} failed (return code {self._buf.ret()})")


# ---------------------------------------------------------------------------------
# The controller
# ---------------------------------------------------------------------------------
class RTIController:
    """Real-time iteration NMPC with ``make_step(y) -> u`` (drop-in for :class:`~mpc.controller.NMPC`).

    Args:
        problem: fixed-horizon :class:`RestToRestProblem` (its x0 is ignored: each step
            starts at the measurement); sampling period Δt = horizon / steps. Its own
            ``dynamics`` and ``path_constraint`` (linearised rows on nodes 1..N; with the
            Gauss-Newton Hessian only: the constraint's curvature is not modelled) are
            supported.
        hessian: 'gauss-newton' (least-squares objectives) or 'exact' (Hessian of the
            Lagrangian, each stage block's eigenvalues clipped at ``regularization``).
        qp: 'condensed' (dense proxqp on the torque steps) or 'sparse' (sparse proxqp on
            the stage-wise QP).
        warm_start: start each QP from the shifted previous multipliers (and a zero
            primal step, i.e. the shifted previous primal solution); False starts proxqp
            cold (its equality-constrained initial guess).
        predictor: in the preparation phase, also solve the QP at the predicted state
            (Δx₀ = 0, i.e. x₀ = the shifted plan's x₁); the feedback then only updates the
            vectors that depend on y and restarts proxqp from that solution with its
            factorisation reused (about 3x shorter feedback, a longer preparation).
        affine_feedback: (condensed QP with ``predictor``) in the preparation, also
            differentiate the predicted QP solution with respect to Δx₀ on its active set
            (one KKT solve); the feedback then evaluates that affine map and checks that
            the active set still holds (primal feasibility, multiplier signs), which
            makes the result the QP's exact solution; if it does not hold, proxqp solves.
        regularization: added to the Gauss-Newton Hessian's diagonal / eigenvalue floor
            of the exact Hessian's stage blocks.
        qp_eps_abs, qp_max_iter: proxqp's absolute tolerance and iteration limit.
        init_max_iter, init_tol: SQP iterations on the first state (from the
            interpolation guess) until ‖Δw‖∞ ≤ init_tol.
        compile: run the generated functions as compiled C (cached on disk).

    Attributes:
        problem, dt, build_time_s, records (list of :class:`RTIStepRecord`),
        transcription (:class:`~mpc.transcription.MultipleShooting`), codegen (build info),
        w (current iterate, stage-wise), t (time of the next step).
    """

    def __init__(
        self,
        problem: RestToRestProblem,
        *,
        hessian: str = "gauss-newton",
        qp: str = "condensed",
        warm_start: bool = True,
        predictor: bool = True,
        affine_feedback: bool = True,
        regularization: float | None = None,
        qp_eps_abs: float = 1e-8,
        qp_max_iter: int = 1000,
        init_max_iter: int = 100,
        init_tol: float = 1e-9,
        compile: bool = True,
    ):
        start = time.perf_counter()
        if problem.free_time:
            raise ProblemError("the RTI controller needs a fixed prediction horizon (horizon=None given)")
        if hessian not in HESSIANS:
            raise ProblemError(f"unknown hessian '{hessian}': choose one of {', '.join(HESSIANS)}")
        if qp not in QP_FORMS:
            raise ProblemError(f"unknown QP form '{qp}': choose one of {', '.join(QP_FORMS)}")
        if getattr(problem, "path_constraint", None) is not None and hessian == "exact":
            raise ProblemError("hessian='exact' does not include the path_constraint's curvature: "
                               "use hessian='gauss-newton' for a problem with a path constraint")
        if not (qp_eps_abs > 0 and qp_max_iter >= 1 and init_max_iter >= 1):
            raise ProblemError("qp_eps_abs must be > 0, qp_max_iter and init_max_iter >= 1")
        self.problem = pb = problem
        self.hessian, self.qp_form, self.warm_start = hessian, qp, bool(warm_start)
        self.predictor = bool(predictor)
        self.affine_feedback = bool(affine_feedback) and self.predictor and qp == "condensed"
        self.regularization = float(regularization if regularization is not None
                                    else (0.0 if hessian == "gauss-newton" else 1e-6))
        self.init_max_iter, self.init_tol = int(init_max_iter), float(init_tol)
        self.dt = float(pb.horizon) / pb.steps
        self.transcription = ms = MultipleShooting(pb)
        nx, nu, N = pb.nx, pb.nu, pb.steps
        self.nx, self.nu, self.N, self.nz = nx, nu, N, nx + nu
        self._n_w = ms.layout.n_w

        funs, self.codegen = compiled_rti_functions(pb, hessian, compile=compile)
        self.w = np.zeros(self._n_w)
        self.Y = np.zeros(nx * N)  # dynamics multipliers (column k: constraint x_{k+1} = F(x_k, u_k))
        nz = self.nz
        # The stage outputs (sparse QP, exact Hessian) or the whole preparation (condensed, GN).
        self._stages: _Buffered | None = None
        self.numpy_condensing = qp == "condensed" and numpy_condensing(pb)
        if qp == "sparse" or hessian == "exact" or numpy_condensing(pb):
            self._stages = _Buffered(funs["rti_stages"], [self.w] + ([self.Y] if hessian == "exact" else []))
            c, J, grad, hess, gN, HN = self._stages.outputs
        else:
            c, J, grad, hess, gN, HN = (np.zeros(0),) * 6
        # Views in stage-major order (CasADi is column-major).
        self._c = c.reshape(N, nx) if c.size else c
        self._JT = J.reshape(N, nz, nx) if J.size else J              # JT[k] = [A_k B_k]ᵀ
        self._A = self._JT[:, :nx, :].transpose(0, 2, 1) if J.size else J
        self._grad = grad.reshape(N, nz) if grad.size else grad
        self._hess = hess.reshape(N, nz, nz) if hess.size else hess  # symmetric blocks
        self._gN, self._HN = gN, (HN.reshape(nx, nx) if HN.size else HN)
        # Path constraint rows h(x̄_k) + D_k Δx_k ∈ [lo, hi] on nodes 1..N (none without one).
        self._pc_sel = path_rows(pb)
        self._n_h = nh = self._pc_sel.size
        self._n_pc = N * nh
        self._path: _Buffered | None = None
        if nh:
            pc = pb.path_constraint
            self._path = _Buffered(funs["rti_path"], [self.w])
            h_out, D_out = self._path.outputs
            self._pc_h = h_out.reshape(N, nh)                          # h(x̄_k), k = 1..N
            self._pc_D = D_out.reshape(N, nx, nh).transpose(0, 2, 1)   # D_k (nh, nx)
            self._pc_lo, self._pc_hi = pc.lower[self._pc_sel], pc.upper[self._pc_sel]
        if qp == "condensed":
            if self.numpy_condensing:
                self._condense = NumpyCondenser(pb, list(self._stages.outputs), self.w)
            elif hessian == "exact":
                self._condense = _Buffered(funs["rti_condense"], list(self._stages.outputs) + [self.w])
            else:
                self._condense = _Buffered(funs["rti_prep"], [self.w])

        # Bounds of w (MultipleShooting's), with x_0 free in the QP (it is the measurement).
        self._lbw, self._ubw = ms.lbw.copy(), ms.ubw.copy()
        self._u_idx = np.concatenate([k * nz + nx + np.arange(nu) for k in range(N)])
        self._x_idx = np.concatenate([k * nz + np.arange(nx) for k in range(N + 1)])  # (N+1)·nx, stage-major
        self._terminal_eq = pb.terminal == "equality"
        self._w_shift = shift(ms, np.arange(self._n_w, dtype=np.float64)).astype(np.int64)
        self._w_tmp = np.zeros(self._n_w)
        self._d0, self._u_new = np.zeros(nx), np.zeros(nu)
        # Where u₀'s step sits in the QP's primal vector (ΔU or Δw), views of x̄₀ and ū₀.
        self._u0_in_qp = slice(0, nu) if qp == "condensed" else slice(nx, nx + nu)
        self._w_x0, self._w_u0 = self.w[:nx], self.w[nx: nx + nu]
        self._u_max, self._neg_u_max = pb.u_max.copy(), -pb.u_max
        self._diag = np.arange(N * nu)
        self._qp_settings = {"eps_abs": float(qp_eps_abs), "max_iter": int(qp_max_iter)}
        self._aff: SimpleNamespace | None = None  # the affine feedback's solution (condensed)
        if qp == "condensed":
            self._setup_condensed()
            self._feedback_qp = self._feedback_condensed
        else:
            self._setup_sparse()
            self._feedback_qp = self._feedback_sparse
        self.reset()
        self.build_time_s = time.perf_counter() - start

    # -- public API --------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the iterate, the multipliers and the records (next step starts cold)."""
        self.records: list[RTIStepRecord] = []
        self.t = 0.0
        self._initialised = False
        self._prepared = False   # the QP of the current iterate is loaded in proxqp
        self._predicted = False  # ... and solved at the predicted state (proxqp holds its factorisation)
        self._pending = False    # a feedback solution not yet folded into the iterate
        self._prep_iterations = 0
        self._affine_ready = False
        self._loaded = False
        self.w[:] = 0.0
        self.Y[:] = 0.0
        self._qp_x[:] = 0.0
        self._qp_y[:] = 0.0
        self._qp_z[:] = 0.0
        self.last_qp_iterations = 0
        self._last_status: Any = None

    @property
    def last_qp_status(self) -> str:
        """proxqp's status of the last QP solve, e.g. 'PROXQP_SOLVED' ('' before any)."""
        return "" if self._last_status is None else str(self._last_status).rsplit(".", 1)[-1]

    @property
    def plan(self) -> tuple[np.ndarray, np.ndarray]:
        """The current iterate as (X (N+1, nx), U (N, nu) in N m)."""
        self.commit()
        X, Ut, _ = self.transcription.layout.unpack(self.w)
        return X, Ut * self.problem.u_max

    def make_step(self, y: np.ndarray) -> np.ndarray:
        """The torque to apply now (N m), given the measured state y.

        First call: SQP iterations to convergence from the interpolation guess. Then per
        call: feedback (embed y, solve the prepared QP, u₀ is ready), then the
        preparation of the next sampling instant (fold the QP step into the iterate,
        shift, linearise, load and predict the next QP).
        """
        t0 = time.perf_counter()
        y = self._check_state(y)
        if not self._initialised:
            info = self.iterate(y, self.init_max_iter, self.init_tol)
            u = np.clip(self.w[self.nx: self.nx + self.nu], -1.0, 1.0) * self.problem.u_max
            t1 = time.perf_counter()
            status = (f"initialised by {info['iterations']} SQP iterations" if info["converged"]
                      else f"initial SQP not converged after {info['iterations']} iterations "
                           f"(|dw| = {info['step_norm']:.1e})")
            success, fallback, qp_iters, sqp_iters = info["converged"], False, info["qp_iterations"], info["iterations"]
            self._initialised = True
        else:
            qp_iters = self._prep_iterations
            u, ok = self.feedback(y)
            t1 = time.perf_counter()
            qp_iters += self.last_qp_iterations
            success, fallback, sqp_iters = ok, not ok, 1
            status = "solved" if ok else f"QP failed ({self.last_qp_status}): applied the shifted previous plan"
        qp_status = self.last_qp_status  # the feedback's (the preparation below solves the next QP)
        self.commit()
        self._shift()
        self.preparation()
        t2 = time.perf_counter()
        self.records.append(RTIStepRecord(self.t, bool(success), status, int(qp_iters), t2 - t0, bool(fallback),
                                          preparation_time_s=t2 - t1, feedback_time_s=t1 - t0,
                                          sqp_iterations=int(sqp_iters), qp_status=qp_status))
        self.t += self.dt
        return u

    def preparation(self) -> None:
        """Everything that does not need the new state: fold the last QP step into the
        iterate, linearise around it, load the QP into proxqp and (``predictor``) solve
        it at the predicted state Δx₀ = 0, so that the feedback starts from that solution
        and reuses proxqp's factorisation.

        With ``affine_feedback`` the previous QP's active set is tried first: if the KKT
        point on it is feasible with multipliers of the right sign, it is the predicted
        QP's solution and proxqp is loaded only if the feedback needs it."""
        self.commit()
        if self._stages is not None:
            self._stages()
            if self.hessian == "exact":
                self._regularise()
            elif self.regularization > 0:
                idx = np.arange(self.nz)
                self._hess[:, idx, idx] += self.regularization
                self._HN[np.arange(self.nx), np.arange(self.nx)] += self.regularization
        if self._path is not None:
            self._path()
        if self.qp_form == "condensed":
            self._condense()
            if self._stages is None and self.regularization > 0:
                self._H[self._diag, self._diag] += self.regularization
            if self._path is not None:
                self._condense_path()
        self._prepared = True
        self._predicted = False
        self._prep_iterations = 0
        self._loaded = False
        if self.affine_feedback:
            z = self._qp_z  # the shifted multipliers of the previous QP (warm start) or zeros
            act = np.flatnonzero(np.abs(z) > self._qp_settings["eps_abs"])
            self._affine_ready = self._prepare_affine(act, z[act] > 0.0)
            if self._affine_ready:
                return
        self._load_qp()
        if self.predictor:
            self._solve(False)
            self._predicted = self._qp_ok()
            self._prep_iterations = self.last_qp_iterations
            if self._predicted and self.affine_feedback:
                z = self._qp.results.z
                act = np.flatnonzero(np.abs(z) > self._qp_settings["eps_abs"])
                self._affine_ready = self._prepare_affine(act, z[act] > 0.0)

    def _load_qp(self) -> None:
        """Load the prepared QP into proxqp."""
        if self.qp_form == "condensed":
            self._load_condensed()
        else:
            self._prepare_sparse()
        self._loaded = True

    def feedback(self, y: np.ndarray) -> tuple[np.ndarray, bool]:
        """Embed the measured state, solve the prepared QP: u₀ (N m) and whether the QP was solved.

        Only what the control waits for: the QP solution is folded into the iterate by
        :meth:`commit` (called by the next preparation). On a QP failure the iterate is
        kept, its first control (the shifted previous plan's) is returned and the warm
        start is dropped.
        """
        if not self._prepared:
            self.preparation()
        self._prepared = False
        d0 = np.subtract(y, self._w_x0, out=self._d0)
        u = self._affine_feedback(d0) if self._affine_ready else None
        if u is not None:
            self.last_qp_iterations, self._last_status = 0, "AFFINE_FEEDBACK"
            self._sol, self._pending = self._aff, True
            u = u * self._u_max  # a new array: the caller keeps it
            np.minimum(u, self._u_max, out=u)
            return np.maximum(u, self._neg_u_max, out=u), True
        if not self._loaded:
            self._load_qp()
        ok = self._feedback_qp(d0)
        if ok:
            u = np.add(self._w_u0, self._sol.x[self._u0_in_qp], out=self._u_new)
            ok = math.isfinite(u.sum())
        if ok:
            self._pending = True
        else:
            logger.warning("t = %.2f s: proxqp failed (%s); applying the shifted previous plan",
                           self.t, self.last_qp_status)
            u = self._w_u0
            self._qp_x[:] = 0.0
            self._qp_y[:] = 0.0
            self._qp_z[:] = 0.0
        u = u * self._u_max  # a new array: the caller keeps it
        np.minimum(u, self._u_max, out=u)
        return np.maximum(u, self._neg_u_max, out=u), ok

    def commit(self) -> None:
        """Fold the last feedback QP solution into the iterate w (and the multipliers)."""
        if not self._pending:
            return
        self._pending = False
        res = self._sol
        if res is self._aff:  # the affine feedback's solution and multipliers
            np.matmul(self._Kx, self._d0, out=res.x)
            res.x += self._x_star
            res.z[:] = 0.0
            res.z[self._act] = self._z_act + self._Kz @ self._d0
            if self._n_eq:
                np.add(self._y_star, self._Ky @ self._d0, out=res.y)
        if self.qp_form == "condensed":
            self._commit_condensed(res)
        else:
            self._commit_sparse(res)

    def iterate(self, y: np.ndarray, max_iter: int = 100, tol: float = 1e-9,
                initial_guess: str | np.ndarray | None = "interpolation") -> dict[str, Any]:
        """Full SQP on a fixed state: preparation + feedback until ‖Δw‖∞ ≤ tol.

        ``initial_guess``: a MultipleShooting strategy name, a decision vector, or None
        (continue from the current iterate). Returns {converged, iterations,
        qp_iterations, step_norm}.
        """
        y = self._check_state(y)
        self._pending = False
        if isinstance(initial_guess, str):
            self.w[:] = self.transcription.initial_guess(initial_guess, y)
        elif initial_guess is not None:
            self.w[:] = np.asarray(initial_guess, dtype=np.float64).reshape(-1)
        self.w[: self.nx] = y
        if initial_guess is not None:
            self.Y[:] = 0.0
            self._qp_x[:] = 0.0
            self._qp_y[:] = 0.0
            self._qp_z[:] = 0.0
        qp_iters, step = 0, np.inf
        for it in range(1, int(max_iter) + 1):
            w_old = self.w.copy()
            self.preparation()
            qp_iters += self._prep_iterations
            _, ok = self.feedback(y)
            qp_iters += self.last_qp_iterations
            self.commit()
            if not ok:
                return {"converged": False, "iterations": it, "qp_iterations": qp_iters, "step_norm": step}
            step = float(np.max(np.abs(self.w - w_old)))
            if step <= tol:
                return {"converged": True, "iterations": it, "qp_iterations": qp_iters, "step_norm": step}
        return {"converged": False, "iterations": int(max_iter), "qp_iterations": qp_iters, "step_norm": step}

    def set_qp_options(self, **settings: Any) -> None:
        """Change proxqp settings (e.g. ``max_iter=1``, ``eps_abs=1e-6``) of the live solver."""
        for key, value in settings.items():
            if not hasattr(self._qp.settings, key):
                raise ProblemError(f"proxqp has no setting '{key}'")
            setattr(self._qp.settings, key, value)

    # -- helpers -----------------------------------------------------------------------
    def _check_state(self, y: np.ndarray) -> np.ndarray:
        if type(y) is not np.ndarray or y.dtype != np.float64 or y.shape != (self.nx,):
            y = np.asarray(y, dtype=np.float64).reshape(-1)
        if y.shape != (self.nx,) or not math.isfinite(y.sum()):
            raise ProblemError(f"the measured state must be a finite vector of length {self.nx}, got {y}")
        return y

    def _shift(self) -> None:
        """Move the iterate and the multipliers one interval forward (last stage repeated)."""
        np.take(self.w, self._w_shift, out=self._w_tmp)
        self.w[:] = self._w_tmp
        Y = self.Y.reshape(self.N, self.nx)
        Y[:-1] = Y[1:].copy()
        if self.warm_start:
            self._qp_x[:] = 0.0
            np.take(self._qp_y, self._y_shift, out=self._qp_y_tmp)
            self._qp_y[:] = self._qp_y_tmp
            np.take(self._qp_z, self._z_shift, out=self._qp_z_tmp)
            self._qp_z[:] = self._qp_z_tmp

    def _regularise(self) -> None:
        """Clip each stage block's eigenvalues at ``regularization`` (exact Hessian)."""
        lam, V = np.linalg.eigh(self._hess)
        np.maximum(lam, self.regularization, out=lam)
        self._hess[:] = np.einsum("kij,kj,klj->kil", V, lam, V)
        lam, V = np.linalg.eigh(self._HN)
        if self._terminal_eq:
            self._HN[:] = (V * np.maximum(lam, 0.0)) @ V.T
        else:
            self._HN[:] = (V * np.maximum(lam, self.regularization)) @ V.T

    def _new_qp_settings(self, qp: Any) -> None:
        s = qp.settings
        s.eps_abs = self._qp_settings["eps_abs"]
        s.eps_rel = 0.0
        s.max_iter = self._qp_settings["max_iter"]
        s.verbose = False
        s.compute_timings = False

    def _qp_ok(self) -> bool:
        """Whether the last proxqp solve succeeded (records its iterations and status)."""
        info = self._qp.results.info
        self.last_qp_iterations = info.iter
        self._last_status = status = info.status
        return status == _SOLVED

    def _solve(self, predicted: bool) -> None:
        """proxqp solve: from the prediction's solution and factorisation (``predicted``),
        else from the shifted multipliers (warm start) when some inequality was active in
        the previous QP (a multiplier above eps_abs), or from proxqp's equality-constrained
        initial guess (exact when none is active, one iteration instead of two)."""
        settings = self._qp.settings
        if predicted:
            settings.initial_guess = _FROM_PREVIOUS
            self._qp.solve()
        elif self.warm_start and self._qp_z.size and np.abs(self._qp_z).max() > self._qp_settings["eps_abs"]:
            settings.initial_guess = _WARM
            self._qp.solve(self._qp_x, self._qp_y, self._qp_z)
        else:
            settings.initial_guess = _COLD
            self._qp.solve()

    # -- condensed QP --------------------------------------------------------------------
    def _setup_condensed(self) -> None:
        nx, nu, N = self.nx, self.nu, self.N
        nU = N * nu
        self._rows = condensed_rows(self.problem)  # into the stage-major state vector [x_0; …; x_N]
        n_rows, n_eq = len(self._rows), (nx if self._terminal_eq else 0)
        # proxqp's native box mode cannot be warm-started here (proxsuite 0.8 drops the box
        # multipliers), so the torque bounds are general rows too: C = [Γ_rows; I].
        n_pc = self._n_pc
        n_in0 = n_rows + nU
        n_in = n_rows + n_pc + nU  # rows [state bounds; path constraint; torque bounds]
        self._n_rows, self._n_in, self._n_eq = n_rows, n_in, n_eq
        H, g0, G, C, l0, u0, Phi, T, Aeq, b0, PhiN, E, e0 = self._condense.outputs
        # Column-major buffers seen as Fortran-ordered arrays: proxqp (Eigen) reads them in place.
        self._H = H.reshape((nU, nU), order="F")
        self._g0 = g0
        self._C = C.reshape((n_in0, nU), order="F")
        self._l0, self._u0 = l0, u0
        self._T_flat = T.reshape(((N + 1) * nx, 1 + nx + nU), order="F")
        self._Aeq = Aeq.reshape((nx, nU), order="F")
        self._b0 = b0
        # Feedback: [g; l; u; b] = e0 + E δ0 in one product, g, l, u, b are views of it.
        self._E, self._e0 = E.reshape((e0.size, nx), order="F"), e0
        if n_pc:  # the condensing's outputs with the path rows inserted (:meth:`_condense_path`)
            self._raw = SimpleNamespace(C=self._C, l0=l0, u0=u0, E=self._E, e0=e0, n_in=n_in0)
            n_e = e0.size + 2 * n_pc
            self._C = np.zeros((n_in, nU), order="F")
            self._l0, self._u0 = np.zeros(n_in), np.zeros(n_in)
            self._E, self._e0 = np.zeros((n_e, nx), order="F"), np.zeros(n_e)
        self._emb = np.zeros(self._e0.size)
        cuts = np.cumsum([nU, n_in, n_in])
        self._g, self._l, self._u, self._b = np.split(self._emb, cuts)
        self._dX = np.zeros((N + 1) * nx)
        self._rhs = np.zeros(1 + nx + nU)
        self._rhs[0] = 1.0
        self._qp = proxsuite.proxqp.dense.QP(nU, n_eq, n_in, False)
        self._new_qp_settings(self._qp)
        self._qp_x, self._qp_y, self._qp_z = np.zeros(nU), np.zeros(n_eq), np.zeros(n_in)
        self._qp_y_tmp, self._qp_z_tmp = np.zeros(n_eq), np.zeros(n_in)
        # Affine feedback: ΔU(δ0) = x* + Kx δ0 on the predicted active set.
        self._aff = SimpleNamespace(x=np.zeros(nU), y=np.zeros(n_eq), z=np.zeros(n_in))
        self._x_star, self._y_star, self._Kx = np.zeros(nU), np.zeros(n_eq), np.zeros((nU, nx))
        self._Ky = np.zeros((n_eq, nx))
        self._act, self._z_act, self._Kz = np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros((0, nx))
        self._side = np.zeros(0)  # +1 / −1: the active rows' upper / lower bound
        self._rhs_free = np.zeros((nU, 1 + nx), order="F")
        self._Ms, self._s0, self._s = np.zeros((2 * n_in, nx)), np.zeros(2 * n_in), np.zeros(2 * n_in)
        self._u_pred = np.zeros(nu)
        self._feas_tol = 10.0 * self._qp_settings["eps_abs"]
        # Shift maps of the multipliers: row of stage k takes the row of stage k + 1 (last kept).
        per_stage = n_rows // N
        zs = np.arange(n_rows) + per_stage
        zs[zs >= n_rows] -= per_stage
        us = np.arange(nU) + nu
        us[us >= nU] -= nu
        self._z_shift = np.concatenate([zs, n_rows + _stage_shift(N, self._n_h),
                                        n_rows + n_pc + us]).astype(np.int64)
        self._y_shift = np.arange(n_eq, dtype=np.int64)
        self._qp_initialised = False

    def _condense_path(self) -> None:
        r"""Insert the path constraint's rows into the condensed QP.

        With Δx_k = d_k + Φ_k δ0 + Γ_k ΔU (the condensing's state map T_k = [d_k | Φ_k | Γ_k]),
        h(x̄_k) + D_k Δx_k ∈ [lo, hi] is the general row block D_k Γ_k ΔU ∈
        [lo − h(x̄_k) − D_k d_k, hi − h(x̄_k) − D_k d_k] − D_k Φ_k δ0 (k = 1..N), i.e. rows
        of C, l0, u0 and Φ (in E: the bounds move by −Φ δ0), between the state-bound rows
        and the torque rows.
        """
        raw, nx, nU, nr, N, nh = self._raw, self.nx, self.N * self.nu, self._n_rows, self.N, self._n_h
        n_pc, n_in, n0 = self._n_pc, self._n_in, self._raw.n_in
        P = np.matmul(self._pc_D, self._T_flat[nx:].reshape(N, nx, -1))  # D_k T_k (N, nh, 1 + nx + nU)
        C, E, e0 = self._C, self._E, self._e0
        C[:nr] = raw.C[:nr]
        C[nr: nr + n_pc] = P[:, :, 1 + nx:].reshape(n_pc, nU)
        C[nr + n_pc:] = raw.C[nr:]
        off = (self._pc_h + P[:, :, 0]).reshape(-1)
        for bound, lim, part in ((self._l0, self._pc_lo, raw.l0), (self._u0, self._pc_hi, raw.u0)):
            bound[:nr] = part[:nr]
            np.subtract(np.tile(lim, N), off, out=bound[nr: nr + n_pc])
            bound[nr + n_pc:] = part[nr:]
        E[:nU] = raw.E[:nU]
        lo_E = E[nU: nU + n_in]  # −Φ of the augmented rows
        lo_E[:nr] = raw.E[nU: nU + nr]
        np.negative(P[:, :, 1: 1 + nx].reshape(n_pc, nx), out=lo_E[nr: nr + n_pc])
        lo_E[nr + n_pc:] = raw.E[nU + nr: nU + n0]
        E[nU + n_in: nU + 2 * n_in] = lo_E
        E[nU + 2 * n_in:] = raw.E[nU + 2 * n0:]
        parts = [self._g0, self._l0, self._u0] + ([self._b0] if self._n_eq else [])
        np.concatenate(parts, out=e0)

    def _load_condensed(self) -> None:
        Aeq = self._Aeq if self._n_eq else None
        beq = self._b0 if self._n_eq else None
        if not self._qp_initialised:
            self._qp.init(self._H, self._g0, Aeq, beq, self._C, self._l0, self._u0)
            self._qp_initialised = True
        else:
            self._qp.update(self._H, self._g0, Aeq, beq, self._C, self._l0, self._u0)

    def _feedback_condensed(self, d0: np.ndarray) -> bool:
        np.matmul(self._E, d0, out=self._emb)
        self._emb += self._e0
        self._sol = self._qp.results
        if self._n_eq:
            self._qp.update(g=self._g, b=self._b, l=self._l, u=self._u)
        else:
            self._qp.update(g=self._g, l=self._l, u=self._u)
        self._solve(self._predicted)
        return self._qp_ok()

    def _prepare_affine(self, act: np.ndarray, upper: np.ndarray) -> bool:
        r"""The predicted QP solution as an affine function of δ0 on an active set 𝒜.

        ``act``: the rows of 𝒜, ``upper``: which of them sit at their upper bound (proxqp's
        convention: z > 0 at the upper bound, z < 0 at the lower). One KKT solve,
        ``[H Bᵀ; B 0] [x y; ∂x ∂y] = [−g0 −G; β0 −Φ_B]`` with B = [A; C_𝒜] and β0 = [b0;
        the active bounds], gives the solution at δ0 = 0 polished to machine precision on
        𝒜 and its derivative (H x + g + Bᵀy = 0 with g = g0 + G δ0, b = b0 − Φ_N δ0,
        bound = bound0 − Φ_𝒜 δ0); with 𝒜 empty it is a Cholesky solve with H. The point is
        the QP's solution iff it is feasible (all slacks s0 ≥ −tol) and every active
        multiplier has its bound's sign (KKT conditions). The feedback's test is the
        same at δ0: s(δ0) = s0 + M δ0 ≥ −tol and the signs kept. False (proxqp solves)
        if the system is singular or inaccurate or the point is not the solution.
        """
        nU, n_eq, n_in, nx, nu = self.N * self.nu, self._n_eq, self._n_in, self.nx, self.nu
        E = self._E
        if act.size == 0 and n_eq == 0:
            rhs = self._rhs_free
            np.negative(self._g0, out=rhs[:, 0])
            np.negative(E[:nU], out=rhs[:, 1:])
            _, sol, info = _dposv(self._H, rhs, overwrite_b=1)
            if info != 0:
                return False
            z_act = sol[:0, 0]
        else:
            blocks, beta, dbeta = [self._C[act]], [np.where(upper, self._u0[act], self._l0[act])], [E[nU + act]]
            if n_eq:
                blocks.insert(0, self._Aeq)
                beta.insert(0, self._b0)
                dbeta.insert(0, E[nU + 2 * n_in:])  # −Φ_N
            B = np.vstack(blocks)
            m = nU + B.shape[0]
            kkt = np.zeros((m, m))
            kkt[:nU, :nU] = self._H
            kkt[nU:, :nU] = B
            kkt[:nU, nU:] = B.T
            rhs = np.empty((m, 1 + nx))
            np.negative(self._g0, out=rhs[:nU, 0])
            np.negative(E[:nU], out=rhs[:nU, 1:])
            rhs[nU:, 0] = np.concatenate(beta)
            rhs[nU:, 1:] = np.vstack(dbeta)
            try:
                sol = np.linalg.solve(kkt, rhs)
            except np.linalg.LinAlgError:
                return False
            if not np.abs(kkt @ sol - rhs).max() <= 1e-9 * max(1.0, np.abs(rhs).max()):
                return False
            z_act = sol[nU + n_eq:, 0]
            side = np.where(upper, 1.0, -1.0)
            if not (z_act * side > 0.0).all():  # each multiplier on its bound's side
                return False
            self._side = side
            if n_eq:
                self._y_star[:] = sol[nU: nU + n_eq, 0]
                self._Ky[:] = sol[nU: nU + n_eq, 1:]
        self._x_star[:] = sol[:nU, 0]
        self._Kx[:] = sol[:nU, 1:]
        self._act, self._z_act, self._Kz = act, z_act.copy(), sol[nU + n_eq:, 1:]
        # Slacks: s_lo = (C x* − l0) + (C Kx + Φ) δ0, s_up = (u0 − C x*) − (C Kx + Φ) δ0.
        Ms, s0 = self._Ms, self._s0
        np.matmul(self._C, self._Kx, out=Ms[:n_in])
        Ms[:n_in] -= E[nU: nU + n_in]  # E holds −Φ
        np.negative(Ms[:n_in], out=Ms[n_in:])
        r = self._C @ self._x_star
        np.subtract(r, self._l0, out=s0[:n_in])
        np.subtract(self._u0, r, out=s0[n_in:])
        if s0.min() < -self._feas_tol:  # not the solution: some bound outside 𝒜 is violated
            return False
        np.add(self._w_u0, self._x_star[:nu], out=self._u_pred)
        return True

    def _affine_feedback(self, d0: np.ndarray) -> np.ndarray | None:
        """ũ₀ (scaled) of the QP at δ0 by the affine map if the predicted active set still
        holds (all slacks ≥ −tol, active multipliers keep their sign), else None."""
        s = np.matmul(self._Ms, d0, out=self._s)
        s += self._s0
        if s.min() < -self._feas_tol:
            return None
        if self._act.size and not ((self._z_act + self._Kz @ d0) * self._side > 0.0).all():
            return None
        u = np.matmul(self._Kx[: self.nu], d0, out=self._u_new)
        u += self._u_pred
        return u

    def _commit_condensed(self, res: Any) -> None:
        """New iterate X = x̄ + d + Φ δ0 + Γ ΔU, Ũ = ū + ΔU (and the multipliers)."""
        nx = self.nx
        dU = res.x
        rhs = self._rhs
        rhs[1: 1 + nx] = self._d0
        rhs[1 + nx:] = dU
        np.matmul(self._T_flat, rhs, out=self._dX)
        self.w[self._x_idx] += self._dX
        self.w[self._u_idx] += dU
        if self.warm_start:
            self._qp_y[:] = res.y
            self._qp_z[:] = res.z
        if self.hessian == "exact":
            self._recover_multipliers(self._dX, dU, res)

    def _recover_multipliers(self, dX: np.ndarray, dU: np.ndarray, res: Any) -> None:
        """Dynamics multipliers y_k from stationarity in x_{k+1} (condensed QP)."""
        nx, nu, N = self.nx, self.nu, self.N
        dXs = dX.reshape(N + 1, nx)
        dUs = dU.reshape(N, nu)
        mu = np.zeros((N + 1) * nx)
        if self._n_rows:
            mu[self._rows] = res.z[: self._n_rows]
        mu = mu.reshape(N + 1, nx)
        hess, grad = self._hess, self._grad
        Y = self.Y.reshape(N, nx)
        lamN = self._HN @ dXs[N] + self._gN + mu[N]
        if self._n_eq:
            lamN = lamN + res.y
        Y[N - 1] = -lamN
        for k in range(N - 2, -1, -1):
            j = k + 1
            Y[k] = self._A[j].T @ Y[j] - (hess[j, :nx, :nx] @ dXs[j] + hess[j, nx:, :nx].T @ dUs[j]
                                          + grad[j, :nx] + mu[j])

    # -- sparse QP ----------------------------------------------------------------------
    def _setup_sparse(self) -> None:
        nx, nu, N, nz, n_w = self.nx, self.nu, self.N, self.nz, self._n_w
        # H: stage blocks and the terminal block (full symmetric, fixed pattern).
        rows, cols, src = [], [], []
        for k in range(N):
            ii, jj = np.meshgrid(np.arange(nz), np.arange(nz), indexing="ij")
            rows.append(k * nz + ii.ravel())
            cols.append(k * nz + jj.ravel())
            src.append(k * nz * nz + ii.ravel() * nz + jj.ravel())
        ii, jj = np.meshgrid(np.arange(nx), np.arange(nx), indexing="ij")
        rows.append(N * nz + ii.ravel())
        cols.append(N * nz + jj.ravel())
        src.append(N * nz * nz + ii.ravel() * nx + jj.ravel())
        self._Hs, self._H_perm = _csc_with_source(np.concatenate(rows), np.concatenate(cols), np.concatenate(src),
                                                  (n_w, n_w))
        self._H_src = np.zeros(N * nz * nz + nx * nx)
        # A: x_0 = δ0; x_{k+1} − A_k x_k − B_k u_k = c_k; [x_N = x_f].
        n_eq = nx * (N + 1) + (nx if self._terminal_eq else 0)
        rows, cols, src = [np.arange(nx)], [np.arange(nx)], [np.zeros(nx, dtype=np.int64)]
        nJ = N * nz * nx
        for k in range(N):
            r0 = nx + k * nx
            ii, jj = np.meshgrid(np.arange(nx), np.arange(nz), indexing="ij")  # -[A_k B_k]
            rows.append(r0 + ii.ravel())
            cols.append(k * nz + jj.ravel())
            src.append(1 + k * nz * nx + jj.ravel() * nx + ii.ravel())          # JT[k, j, i]
            rows.append(r0 + np.arange(nx))
            cols.append((k + 1) * nz + np.arange(nx))
            src.append(np.zeros(nx, dtype=np.int64))
        if self._terminal_eq:
            rows.append(nx * (N + 1) + np.arange(nx))
            cols.append(N * nz + np.arange(nx))
            src.append(np.zeros(nx, dtype=np.int64))
        self._As, self._A_perm = _csc_with_source(np.concatenate(rows), np.concatenate(cols), np.concatenate(src),
                                                  (n_eq, n_w))
        self._A_src = np.zeros(1 + nJ)
        self._A_src[0] = 1.0
        # C: the bounded entries of w except x_0.
        bounded = np.flatnonzero(np.isfinite(self._lbw) | np.isfinite(self._ubw))
        bounded = bounded[bounded >= nx]
        self._bounded = bounded
        n_b, nh = bounded.size, self._n_h
        n_in = n_b + self._n_pc
        if nh:  # rows [bounded entries (constant 1); D_k on x_k, k = 1..N (source: D's entries)]
            rows, cols, src = [np.arange(n_b)], [bounded], [np.zeros(n_b, dtype=np.int64)]
            ii, jj = np.meshgrid(np.arange(nh), np.arange(nx), indexing="ij")
            for k in range(1, N + 1):
                rows.append(n_b + (k - 1) * nh + ii.ravel())
                cols.append(k * nz + jj.ravel())
                src.append(1 + ((k - 1) * nx + jj.ravel()) * nh + ii.ravel())  # column-major D
            self._Cs, self._C_perm = _csc_with_source(np.concatenate(rows), np.concatenate(cols),
                                                      np.concatenate(src), (n_in, n_w))
            self._C_src = np.ones(1 + N * nx * nh)
        else:
            self._Cs = sp.csc_matrix((np.ones(n_in), (np.arange(n_in), bounded)), shape=(n_in, n_w))
        self._n_b, self._n_in, self._n_eq = n_b, n_in, n_eq
        self._gs = np.zeros(n_w)
        self._bs = np.zeros(n_eq)
        self._ls, self._us = np.zeros(n_in), np.zeros(n_in)
        self._qp = proxsuite.proxqp.sparse.QP(n_w, n_eq, n_in)
        self._new_qp_settings(self._qp)
        self._qp_x, self._qp_y, self._qp_z = np.zeros(n_w), np.zeros(n_eq), np.zeros(n_in)
        self._qp_y_tmp, self._qp_z_tmp = np.zeros(n_eq), np.zeros(n_in)
        # Shift maps: dynamics rows by one stage, the x_0 rows and the terminal rows kept.
        ys = np.arange(n_eq)
        ys[nx: nx * N] += nx
        self._y_shift = ys.astype(np.int64)
        pos = {int(b): i for i, b in enumerate(bounded)}
        zs = np.arange(n_in)
        for i, b in enumerate(bounded):
            nb = int(b) + nz
            if nb in pos and nb < N * nz + nx:
                zs[i] = pos[nb]
        self._z_shift = np.concatenate([zs[:n_b], n_b + _stage_shift(N, nh)]).astype(np.int64)
        self._qp_initialised = False

    def _prepare_sparse(self) -> None:
        nx, nz, N = self.nx, self.nz, self.N
        self._H_src[: N * nz * nz] = self._hess.reshape(-1)
        self._H_src[N * nz * nz:] = self._HN.reshape(-1)
        np.take(self._H_src, self._H_perm, out=self._Hs.data)
        np.negative(self._JT.reshape(-1), out=self._A_src[1:])
        np.take(self._A_src, self._A_perm, out=self._As.data)
        # The +I blocks of A carry source 0 (= 1.0); the -J entries the negated Jacobians.
        gs = self._gs
        gs[: N * nz] = self._grad.reshape(-1)
        gs[N * nz:] = self._gN
        self._bs[:nx] = 0.0  # the predicted state; the feedback writes Δx₀ = y − x̄₀
        self._bs[nx: nx * (N + 1)] = self._c.reshape(-1)
        if self._terminal_eq:
            self._bs[nx * (N + 1):] = self.problem.xf - self.w[N * nz:]
        wb = self.w[self._bounded]
        n_b = self._n_b
        np.subtract(self._lbw[self._bounded], wb, out=self._ls[:n_b])
        np.subtract(self._ubw[self._bounded], wb, out=self._us[:n_b])
        if self._n_h:  # h(x̄_k) + D_k Δx_k ∈ [lo, hi]
            self._C_src[1:] = self._path.outputs[1]
            np.take(self._C_src, self._C_perm, out=self._Cs.data)
            h = self._pc_h.reshape(-1)
            np.subtract(np.tile(self._pc_lo, self.N), h, out=self._ls[n_b:])
            np.subtract(np.tile(self._pc_hi, self.N), h, out=self._us[n_b:])
        if not self._qp_initialised:
            self._qp.init(self._Hs, gs, self._As, self._bs, self._Cs, self._ls, self._us)
            self._qp_initialised = True
        elif self._n_h:
            self._qp.update(H=self._Hs, g=gs, A=self._As, b=self._bs, C=self._Cs, l=self._ls, u=self._us)
        else:
            self._qp.update(H=self._Hs, g=gs, A=self._As, b=self._bs, l=self._ls, u=self._us)

    def _feedback_sparse(self, d0: np.ndarray) -> bool:
        self._sol = self._qp.results
        self._bs[: self.nx] = d0
        self._qp.update(b=self._bs)
        self._solve(self._predicted)
        return self._qp_ok()

    def _commit_sparse(self, res: Any) -> None:
        self.w += res.x
        if self.warm_start:
            self._qp_y[:] = res.y
            self._qp_z[:] = res.z
        if self.hessian == "exact":
            self.Y[:] = res.y[self.nx: self.nx * (self.N + 1)]


def _stage_shift(N: int, per_stage: int) -> np.ndarray:
    """Shift map of N stage blocks of ``per_stage`` rows: block k takes block k + 1, the last is kept."""
    idx = np.arange(N * per_stage) + per_stage
    idx[idx >= N * per_stage] -= per_stage
    return idx


def _csc_with_source(rows: np.ndarray, cols: np.ndarray, src: np.ndarray,
                     shape: tuple[int, int]) -> tuple[sp.csc_matrix, np.ndarray]:
    """A CSC matrix of the pattern (rows, cols) and, per stored entry, its source index."""
    tag = sp.coo_matrix((np.arange(1, rows.size + 1, dtype=np.float64), (rows, cols)), shape=shape).tocsc()
    tag.sort_indices()
    order = tag.data.astype(np.int64) - 1
    mat = sp.csc_matrix((np.zeros(rows.size), tag.indices.copy(), tag.indptr.copy()), shape=shape)
    return mat, src[order].astype(np.int64)


# ---------------------------------------------------------------------------------
# Problems
# ---------------------------------------------------------------------------------
