r"""The linearisation evaluated at the iterate, as NumPy views of the compiled outputs.

:class:`LinearisedStages` calls ``rti_stages`` (:func:`~mpc.rti.linearisation.stage_function`)
and ``rti_path`` (:func:`~mpc.rti.functions.path_function`) on the iterate w̄ into
preallocated buffers and sees them stage-major: the defects c_k, the transposed Jacobians
[A_k B_k]ᵀ, the stage gradients and Hessians, the terminal gradient and Hessian, the node
constraints' h(x̄_k, s_k) (path constraint, obstacle and self-collision distances) and
D_k = ∂h/∂x(x̄_k, s_k). Both QP forms read these views; the
Hessian is regularised here, once, for both.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from mpc.formulation.problem import OptimalControlProblem
from mpc.rti.functions import BufferedFunction, node_row_bounds, path_rows

__all__ = ["LinearisedStages"]


class LinearisedStages:
    """The stage and path functions' outputs at the iterate w̄ (views, updated in place).

    Args:
        problem: the controlled problem.
        funs: the compiled RTI functions by name (:func:`~mpc.rti.functions.compiled_rti_functions`).
        w: the iterate (read at every call). Y: the dynamics multipliers (nx N), the
            exact Hessian's second input. p: the parameters (references, disturbance).
        hessian: 'gauss-newton' or 'exact'.
        regularization: added to the Gauss-Newton Hessian's diagonal, or the floor of the
            exact Hessian's stage-block eigenvalues.
        evaluate_stages: whether ``rti_stages`` runs here (False when the condensed QP
            evaluates the linearisation and the condensing in one function, ``rti_prep``:
            the stage views are then empty).

    Attributes:
        c (N, nx), JT (N, nz, nx) = [A_k B_k]ᵀ, A (N, nx, nx), grad (N, nz), hess (N, nz, nz),
        gN (nx), HN (nx, nx); node constraint rows: sel (the path constraint's bounded
        components), n_c (the configuration constraint's pairs), n_h = |sel| + n_c per node,
        n_pc = N n_h in all, h (N, n_h) = h(x̄_k, s_k), D (N, n_h, nx), lo, hi (n_h) the
        nominal bounds, lo_nodes, hi_nodes (N, n_h) this linearisation's (h's units: a pair
        closer than its margin at node 0 is bounded by its distance there, not the margin,
        so that a start inside the margin does not make the QP infeasible).
    """

    def __init__(self, problem: OptimalControlProblem, funs: dict[str, ca.Function], w: np.ndarray,
                 Y: np.ndarray, p: np.ndarray, *, hessian: str, regularization: float, evaluate_stages: bool):
        pb = problem
        nx, nu, N = pb.nx, pb.nu, pb.steps
        nz = nx + nu
        self.nx, self.nz, self.N = nx, nz, N
        self.hessian, self.regularization = hessian, float(regularization)
        self.terminal_eq = pb.terminal == "equality"
        self.fun: BufferedFunction | None = None
        if evaluate_stages:
            self.fun = BufferedFunction(funs["rti_stages"], [w] + ([Y] if hessian == "exact" else []) + [p])
            c, J, grad, hess, gN, HN = self.fun.outputs
            # Stage-major views of CasADi's column-major outputs.
            self.c = c.reshape(N, nx)
            self.JT = J.reshape(N, nz, nx)  # JT[k] = [A_k B_k]ᵀ
            self.A = self.JT[:, :nx, :].transpose(0, 2, 1)
            self.grad = grad.reshape(N, nz)
            self.hess = hess.reshape(N, nz, nz)  # symmetric blocks
            self.gN, self.HN = gN, HN.reshape(nx, nx)
        else:
            self.c = self.JT = self.A = self.grad = self.hess = self.gN = self.HN = np.zeros(0)
        # Node constraint rows h(x̄_k, s_k) + D_k Δx_k ∈ [lo_k, hi_k] on nodes 1..N: the path
        # constraint's bounded components, then the configuration constraint's pairs.
        self.sel = path_rows(pb)
        self.n_c = 0 if pb.collision is None else pb.collision.size
        self.n_h = nh = self.sel.size + self.n_c
        self.n_pc = N * nh
        self.path: BufferedFunction | None = None
        self.lo, self.hi = node_row_bounds(pb)
        # Per node (updated in place: a pair that starts inside its margin keeps its distance there).
        self.lo_nodes, self.hi_nodes = np.tile(self.lo, (N, 1)), np.tile(self.hi, (N, 1))
        if nh:
            self.path = BufferedFunction(funs["rti_path"], [w, p])
            h_out, D_out, self.h0 = self.path.outputs
            self.h = h_out.reshape(N, nh)                          # h(x̄_k, s_k), k = 1..N
            self.D = D_out.reshape(N, nx, nh).transpose(0, 2, 1)   # D_k (nh, nx)

    def __call__(self) -> None:
        """Evaluate at the current iterate (and regularise the Hessian blocks)."""
        if self.fun is not None:
            self.fun()
            if self.hessian == "exact":
                self._clip_eigenvalues()
            elif self.regularization > 0:
                idx = np.arange(self.nz)
                self.hess[:, idx, idx] += self.regularization
                self.HN[np.arange(self.nx), np.arange(self.nx)] += self.regularization
        if self.path is not None:
            self.path()
            if self.n_c:
                c = self.sel.size
                np.minimum(self.lo[c:], self.h0, out=self.lo_nodes[0, c:])
                self.lo_nodes[1:, c:] = self.lo_nodes[0, c:]

    def _clip_eigenvalues(self) -> None:
        """Clip each stage block's eigenvalues at ``regularization`` (exact Hessian): a
        convex QP. The terminal block of an equality terminal is only made semidefinite."""
        lam, V = np.linalg.eigh(self.hess)
        np.maximum(lam, self.regularization, out=lam)
        self.hess[:] = np.einsum("kij,kj,klj->kil", V, lam, V)
        lam, V = np.linalg.eigh(self.HN)
        if self.terminal_eq:
            self.HN[:] = (V * np.maximum(lam, 0.0)) @ V.T
        else:
            self.HN[:] = (V * np.maximum(lam, self.regularization)) @ V.T
