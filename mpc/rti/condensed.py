r"""The condensed QP: the states eliminated, proxqp's dense solver on the torque steps.

With X = x̄ + d + Φ δ0 + Γ ΔU (:mod:`mpc.rti.condensing`) the QP in ΔU = Δũ_{0..N-1} is

    min ½ ΔUᵀ H ΔU + (g0 + G δ0)ᵀ ΔU   s.t.  l0 − Φ δ0 ≤ C ΔU ≤ u0 − Φ δ0
        [Γ_N ΔU = b0 − Φ_N δ0 for a terminal equality],

C = [Γ_rows; D Γ; I]: the state bounds of x_1..x_N, the path rows (D_k Γ_k) and the torque
bounds as general rows (proxqp's box mode cannot be warm-started: proxsuite 0.8 drops the
box multipliers). The feedback moves only g, l, u, b, all of them e0 + E δ0 in one
product; the affine feedback (:mod:`mpc.rti.affine`) skips proxqp while the predicted
active set holds.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import casadi as ca
import numpy as np
import proxsuite

from mpc.formulation.problem import OptimalControlProblem
from mpc.rti.affine import AffineMap
from mpc.rti.condensing import NumpyCondenser, condensed_rows, numpy_condensing
from mpc.rti.functions import BufferedFunction
from mpc.rti.qp import RTIQP, stage_shift
from mpc.rti.stages import LinearisedStages

__all__ = ["CondensedQP"]


class CondensedQP(RTIQP):
    """The RTI's QP condensed onto the torque steps, on proxqp's dense solver.

    ``funs``: the compiled RTI functions; with the Gauss-Newton Hessian and the generated
    condensing the whole linearisation is one call (``rti_prep``), otherwise the stage
    outputs are condensed by ``rti_condense`` or :class:`~mpc.rti.condensing.NumpyCondenser`.
    Other arguments as :class:`~mpc.rti.qp.RTIQP` and
    :class:`~mpc.rti.stages.LinearisedStages`.
    """

    form = "condensed"
    supports_affine = True

    def __init__(self, problem: OptimalControlProblem, funs: dict[str, ca.Function], w: np.ndarray,
                 Y: np.ndarray, p: np.ndarray, *, hessian: str, regularization: float, warm_start: bool,
                 eps_abs: float, max_iter: int):
        super().__init__(problem, w, Y, p, hessian=hessian, warm_start=warm_start, eps_abs=eps_abs,
                         max_iter=max_iter)
        pb = problem
        nx, nu, N, nz = self.nx, self.nu, self.N, self.nz
        nU = N * nu
        self.numpy_condensing = numpy_condensing(pb)
        self.stages = st = LinearisedStages(pb, funs, w, Y, p, hessian=hessian, regularization=regularization,
                                            evaluate_stages=hessian == "exact" or self.numpy_condensing)
        if self.numpy_condensing:
            self._condense: NumpyCondenser | BufferedFunction = NumpyCondenser(pb, list(st.fun.outputs), w, p)
        elif st.fun is not None:
            self._condense = BufferedFunction(funs["rti_condense"], list(st.fun.outputs) + [w, p])
        else:
            self._condense = BufferedFunction(funs["rti_prep"], [w, p])
        # rti_prep's Hessian is regularised after the condensing (H's diagonal).
        self._H_regularization = float(regularization) if st.fun is None else 0.0
        self._diag = np.arange(nU)
        self._u_idx = np.concatenate([k * nz + nx + np.arange(nu) for k in range(N)])
        self._x_idx = np.concatenate([k * nz + np.arange(nx) for k in range(N + 1)])  # (N+1)·nx, stage-major
        self._rows = condensed_rows(pb)  # into the stage-major state vector [x_0; …; x_N]
        n_rows, n_eq, n_pc = len(self._rows), (nx if self.terminal_eq else 0), st.n_pc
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
        self._qp = self._configure(proxsuite.proxqp.dense.QP(nU, n_eq, n_in, False))
        self._warm_start_buffers(nU, n_eq, n_in)
        self._affine = AffineMap(self._H, self._g0, self._C, self._l0, self._u0, self._Aeq, self._b0, self._E,
                                 n_eq=n_eq, nx=nx, nu=nu, w_u0=w[nx: nx + nu], feas_tol=10.0 * self.eps_abs)
        # Shift maps of the multipliers: row of stage k takes the row of stage k + 1 (last kept).
        per_stage = n_rows // N
        zs = np.arange(n_rows) + per_stage
        zs[zs >= n_rows] -= per_stage
        us = np.arange(nU) + nu
        us[us >= nU] -= nu
        self._z_shift = np.concatenate([zs, n_rows + stage_shift(N, st.n_h), n_rows + n_pc + us]).astype(np.int64)
        self._y_shift = np.arange(n_eq, dtype=np.int64)
        self.soft_rows = np.arange(n_rows + n_pc, dtype=np.int64)  # state bounds and path rows

    # -- preparation ---------------------------------------------------------------------
    def linearise(self) -> None:
        """Stage functions (if separate), condensing, the H regularisation and the path rows."""
        self.stages()
        self._condense()
        if self._H_regularization > 0:
            self._H[self._diag, self._diag] += self._H_regularization
        if self.stages.n_pc:
            self._condense_path()

    def _condense_path(self) -> None:
        r"""Insert the path constraint's rows into the condensed QP.

        With Δx_k = d_k + Φ_k δ0 + Γ_k ΔU (the condensing's state map T_k = [d_k | Φ_k | Γ_k]),
        h(x̄_k) + D_k Δx_k ∈ [lo, hi] is the general row block D_k Γ_k ΔU ∈
        [lo − h(x̄_k) − D_k d_k, hi − h(x̄_k) − D_k d_k] − D_k Φ_k δ0 (k = 1..N), i.e. rows
        of C, l0, u0 and Φ (in E: the bounds move by −Φ δ0), between the state-bound rows
        and the torque rows.
        """
        st, raw = self.stages, self._raw
        nx, nU, nr, N = self.nx, self.N * self.nu, self._n_rows, self.N
        n_pc, n_in, n0 = st.n_pc, self._n_in, raw.n_in
        P = np.matmul(st.D, self._T_flat[nx:].reshape(N, nx, -1))  # D_k T_k (N, nh, 1 + nx + nU)
        C, E, e0 = self._C, self._E, self._e0
        C[:nr] = raw.C[:nr]
        C[nr: nr + n_pc] = P[:, :, 1 + nx:].reshape(n_pc, nU)
        C[nr + n_pc:] = raw.C[nr:]
        off = (st.h + P[:, :, 0]).reshape(-1)
        for bound, lim, part in ((self._l0, st.lo_nodes, raw.l0), (self._u0, st.hi_nodes, raw.u0)):
            bound[:nr] = part[:nr]
            np.subtract(lim.reshape(-1), off, out=bound[nr: nr + n_pc])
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

    def load(self) -> None:
        Aeq = self._Aeq if self._n_eq else None
        beq = self._b0 if self._n_eq else None
        if not self._qp_initialised:
            self._qp.init(self._H, self._g0, Aeq, beq, self._C, self._l0, self._u0)
            self._qp_initialised = True
        else:
            self._qp.update(self._H, self._g0, Aeq, beq, self._C, self._l0, self._u0)

    def _data_finite(self) -> bool:
        # H and C carry every Jacobian and Hessian block, the gradient g0 the defects (through
        # d_k) and the cost's gradients, the embedded g = g0 + G δ0 the sensitivities Φ: a
        # NaN anywhere in the linearisation shows. (The bounds may be infinite: not summed.)
        return math.isfinite(self._H.sum() + self._C.sum() + self._g0.sum() + self._g.sum())

    def _data(self) -> tuple[Any, np.ndarray, Any, np.ndarray, Any, np.ndarray, np.ndarray]:
        eq = self._n_eq > 0
        return (self._H, self._g, self._Aeq if eq else None, self._b, self._C, self._l, self._u)

    def prepare_affine(self, z: np.ndarray) -> bool:
        act = np.flatnonzero(np.abs(z) > self.eps_abs)
        return self._affine.prepare(act, z[act] > 0.0)

    # -- feedback ------------------------------------------------------------------------
    def affine_feedback(self, d0: np.ndarray) -> np.ndarray | None:
        return self._affine.feedback(d0)

    def embed(self, d0: np.ndarray) -> None:
        np.matmul(self._E, d0, out=self._emb)
        self._emb += self._e0
        if self._n_eq:
            self._qp.update(g=self._g, b=self._b, l=self._l, u=self._u)
        else:
            self._qp.update(g=self._g, l=self._l, u=self._u)

    # -- after the feedback --------------------------------------------------------------
    def commit(self, d0: np.ndarray, affine: bool) -> None:
        """New iterate X = x̄ + d + Φ δ0 + Γ ΔU, Ũ = ū + ΔU (and the multipliers)."""
        res = self._affine.solve(d0) if affine else self.results
        nx = self.nx
        dU = res.x
        rhs = self._rhs
        rhs[1: 1 + nx] = d0
        rhs[1 + nx:] = dU
        np.matmul(self._T_flat, rhs, out=self._dX)
        self.w[self._x_idx] += self._dX
        self.w[self._u_idx] += dU
        self._keep_multipliers(res)
        if self.hessian == "exact":
            self._recover_multipliers(self._dX, dU, res)

    def _recover_multipliers(self, dX: np.ndarray, dU: np.ndarray, res: Any) -> None:
        """Dynamics multipliers y_k from stationarity in x_{k+1} (condensed QP)."""
        st, nx, nu, N = self.stages, self.nx, self.nu, self.N
        dXs = dX.reshape(N + 1, nx)
        dUs = dU.reshape(N, nu)
        mu = np.zeros((N + 1) * nx)
        if self._n_rows:
            mu[self._rows] = res.z[: self._n_rows]
        mu = mu.reshape(N + 1, nx)
        hess, grad = st.hess, st.grad
        Y = self.Y.reshape(N, nx)
        lamN = st.HN @ dXs[N] + st.gN + mu[N]
        if self._n_eq:
            lamN = lamN + res.y
        Y[N - 1] = -lamN
        for k in range(N - 2, -1, -1):
            j = k + 1
            Y[k] = st.A[j].T @ Y[j] - (hess[j, :nx, :nx] @ dXs[j] + hess[j, nx:, :nx].T @ dUs[j]
                                       + grad[j, :nx] + mu[j])
