r"""The sparse QP: the stage-wise RTI QP on proxqp's sparse solver.

Variables Δw (all states and torque steps), the Hessian's stage blocks and terminal block,
the dynamics as equality rows (Δx₀ = δ0; Δx_{k+1} − A_k Δx_k − B_k Δũ_k = c_k; [x_N = x_f]),
the bounded entries of w except x₀ and the path rows D_k Δx_k as inequality rows. The
matrices have a fixed pattern: each preparation writes the new values into their CSC
data through a precomputed permutation of the stage outputs (no sparse assembly per step).
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np
import proxsuite
import scipy.sparse as sp

from mpc.formulation.problem import OptimalControlProblem
from mpc.rti.qp import RTIQP, stage_shift
from mpc.rti.stages import LinearisedStages
from mpc.transcription.guesses import decision_bounds, nlp_layout

__all__ = ["SparseQP"]


class SparseQP(RTIQP):
    """The stage-wise RTI QP on proxqp's sparse solver (arguments as :class:`~mpc.rti.condensed.CondensedQP`)."""

    form = "sparse"

    def __init__(self, problem: OptimalControlProblem, funs: dict[str, ca.Function], w: np.ndarray,
                 Y: np.ndarray, p: np.ndarray, *, hessian: str, regularization: float, warm_start: bool,
                 eps_abs: float, max_iter: int):
        super().__init__(problem, w, Y, p, hessian=hessian, warm_start=warm_start, eps_abs=eps_abs,
                         max_iter=max_iter)
        nx, nu, N, nz = self.nx, self.nu, self.N, self.nz
        n_w = nlp_layout(problem).n_w
        self.u0_step = slice(nx, nx + nu)
        self.stages = st = LinearisedStages(problem, funs, w, Y, p, hessian=hessian, regularization=regularization,
                                            evaluate_stages=True)
        self._lbw, self._ubw = decision_bounds(problem)
        self._x_ref_N = problem.reference_layout.nodes(p)[N, :nx]  # a view: the parameters change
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
        n_eq = nx * (N + 1) + (nx if self.terminal_eq else 0)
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
        if self.terminal_eq:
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
        n_b, nh = bounded.size, st.n_h
        n_in = n_b + st.n_pc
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
        self._qp = self._configure(proxsuite.proxqp.sparse.QP(n_w, n_eq, n_in))
        self._warm_start_buffers(n_w, n_eq, n_in)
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
        self._z_shift = np.concatenate([zs[:n_b], n_b + stage_shift(N, nh)]).astype(np.int64)
        # Soft rows: the bounded states (not the torques) and the path rows.
        is_state = (bounded % nz) < nx
        self.soft_rows = np.concatenate([np.flatnonzero(is_state), n_b + np.arange(st.n_pc)]).astype(np.int64)

    def linearise(self) -> None:
        """The stage functions and the path rows at w̄ (the matrices are filled by :meth:`load`)."""
        self.stages()

    def load(self) -> None:
        """Write the stage outputs into the fixed-pattern matrices and the vectors, load proxqp."""
        st, nx, nz, N = self.stages, self.nx, self.nz, self.N
        self._H_src[: N * nz * nz] = st.hess.reshape(-1)
        self._H_src[N * nz * nz:] = st.HN.reshape(-1)
        np.take(self._H_src, self._H_perm, out=self._Hs.data)
        # The +I blocks of A carry source 0 (= 1.0); the -J entries the negated Jacobians.
        np.negative(st.JT.reshape(-1), out=self._A_src[1:])
        np.take(self._A_src, self._A_perm, out=self._As.data)
        gs = self._gs
        gs[: N * nz] = st.grad.reshape(-1)
        gs[N * nz:] = st.gN
        self._bs[:nx] = 0.0  # the predicted state; the feedback writes Δx₀ = y − x̄₀
        self._bs[nx: nx * (N + 1)] = st.c.reshape(-1)
        if self.terminal_eq:
            self._bs[nx * (N + 1):] = self._x_ref_N - self.w[N * nz:]
        wb = self.w[self._bounded]
        n_b = self._n_b
        np.subtract(self._lbw[self._bounded], wb, out=self._ls[:n_b])
        np.subtract(self._ubw[self._bounded], wb, out=self._us[:n_b])
        if st.n_h:  # h(x̄_k) + D_k Δx_k ∈ [lo, hi]
            self._C_src[1:] = st.path.outputs[1]
            np.take(self._C_src, self._C_perm, out=self._Cs.data)
            h = st.h.reshape(-1)
            np.subtract(st.lo_nodes.reshape(-1), h, out=self._ls[n_b:])
            np.subtract(st.hi_nodes.reshape(-1), h, out=self._us[n_b:])
        if not self._qp_initialised:
            self._qp.init(self._Hs, gs, self._As, self._bs, self._Cs, self._ls, self._us)
            self._qp_initialised = True
        elif st.n_h:
            self._qp.update(H=self._Hs, g=gs, A=self._As, b=self._bs, C=self._Cs, l=self._ls, u=self._us)
        else:
            self._qp.update(H=self._Hs, g=gs, A=self._As, b=self._bs, l=self._ls, u=self._us)

    def _data_finite(self) -> bool:
        # The matrices, the gradient and the defects (the bounds may be infinite: not summed).
        total = self._Hs.data.sum() + self._As.data.sum() + self._Cs.data.sum()
        return math.isfinite(total + self._gs.sum() + self._bs.sum())

    def _data(self) -> tuple[Any, np.ndarray, Any, np.ndarray, Any, np.ndarray, np.ndarray]:
        return self._Hs, self._gs, self._As, self._bs, self._Cs, self._ls, self._us

    def embed(self, d0: np.ndarray) -> None:
        self._bs[: self.nx] = d0
        self._qp.update(b=self._bs)

    def commit(self, d0: np.ndarray, affine: bool) -> None:
        """New iterate w̄ + Δw (and the multipliers; no affine map in this form)."""
        res = self.results
        self.w += res.x
        self._keep_multipliers(res)
        if self.hessian == "exact":
            self.Y[:] = res.y[self.nx: self.nx * (self.N + 1)]


def _csc_with_source(rows: np.ndarray, cols: np.ndarray, src: np.ndarray,
                     shape: tuple[int, int]) -> tuple[sp.csc_matrix, np.ndarray]:
    """A CSC matrix of the pattern (rows, cols) and, per stored entry, its source index."""
    tag = sp.coo_matrix((np.arange(1, rows.size + 1, dtype=np.float64), (rows, cols)), shape=shape).tocsc()
    tag.sort_indices()
    order = tag.data.astype(np.int64) - 1
    mat = sp.csc_matrix((np.zeros(rows.size), tag.indices.copy(), tag.indptr.copy()), shape=shape)
    return mat, src[order].astype(np.int64)
