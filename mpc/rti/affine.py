r"""Affine feedback: the condensed QP's solution as an affine function of δ0 on an active set.

In the condensed QP only the gradient and the bounds depend on the measurement's offset δ0
(g = g0 + G δ0, bounds − Φ δ0, b = b0 − Φ_N δ0). On a fixed active set 𝒜 the KKT system
is linear, so its solution is affine in δ0: ΔU(δ0) = x* + K_x δ0, multipliers
z_𝒜(δ0) = z* + K_z δ0. That is the QP's exact solution as long as 𝒜 stays its active set:
every slack s(δ0) = s0 + M δ0 ≥ −tol and every active multiplier on its bound's side. The
preparation builds the map (one KKT solve); the feedback evaluates and checks it in a few
vector operations, and proxqp solves only when the check fails.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from scipy.linalg.lapack import dposv as _dposv

__all__ = ["AffineMap"]


class AffineMap:
    r"""The predicted solution's affine map of δ0 for a condensed QP held in these arrays.

    The arrays are the condensed QP's (updated in place every preparation): H (nU, nU),
    g0 (nU), C (n_in, nU), l0, u0 (n_in), Aeq (nx, nU), b0 (nx) (terminal equality when
    n_eq = nx), E = ∂[g; l; u; b]/∂δ0. ``w_u0``: the iterate's ũ₀ (view), ``feas_tol``: the
    slack tolerance of the active-set check.
    """

    def __init__(self, H: np.ndarray, g0: np.ndarray, C: np.ndarray, l0: np.ndarray, u0: np.ndarray,
                 Aeq: np.ndarray, b0: np.ndarray, E: np.ndarray, *, n_eq: int, nx: int, nu: int,
                 w_u0: np.ndarray, feas_tol: float):
        nU, n_in = H.shape[0], C.shape[0]
        self.H, self.g0, self.C, self.l0, self.u0, self.Aeq, self.b0, self.E = H, g0, C, l0, u0, Aeq, b0, E
        self.nU, self.n_in, self.n_eq, self.nx, self.nu = nU, n_in, n_eq, nx, nu
        self.w_u0, self.feas_tol = w_u0, float(feas_tol)
        # The solution at the committed δ0 (x, y, z as proxqp's results).
        self.solution = SimpleNamespace(x=np.zeros(nU), y=np.zeros(n_eq), z=np.zeros(n_in))
        self._x_star, self._y_star, self._Kx = np.zeros(nU), np.zeros(n_eq), np.zeros((nU, nx))
        self._Ky = np.zeros((n_eq, nx))
        self._act, self._z_act, self._Kz = np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros((0, nx))
        self._side = np.zeros(0)  # +1 / −1: the active rows' upper / lower bound
        self._rhs_free = np.zeros((nU, 1 + nx), order="F")
        self._Ms, self._s0, self._s = np.zeros((2 * n_in, nx)), np.zeros(2 * n_in), np.zeros(2 * n_in)
        self._u_pred, self._u_new = np.zeros(nu), np.zeros(nu)

    def prepare(self, act: np.ndarray, upper: np.ndarray) -> bool:
        r"""Build the map on the active set 𝒜: whether its point is the QP's solution at δ0 = 0.

        ``act``: the rows of 𝒜, ``upper``: which of them sit at their upper bound (proxqp's
        convention: z > 0 at the upper bound, z < 0 at the lower). One KKT solve,
        ``[H Bᵀ; B 0] [x y; ∂x ∂y] = [−g0 −G; β0 −Φ_B]`` with B = [A; C_𝒜] and β0 = [b0;
        the active bounds], gives the solution at δ0 = 0 polished to machine precision on
        𝒜 and its derivative (H x + g + Bᵀy = 0 with g = g0 + G δ0, b = b0 − Φ_N δ0,
        bound = bound0 − Φ_𝒜 δ0); with 𝒜 empty it is a Cholesky solve with H. The point is
        the QP's solution iff it is feasible (all slacks s0 ≥ −tol) and every active
        multiplier has its bound's sign (KKT conditions). False (proxqp solves) if the
        system is singular or inaccurate or the point is not the solution.
        """
        nU, n_eq, n_in, nx, nu = self.nU, self.n_eq, self.n_in, self.nx, self.nu
        E = self.E
        if act.size == 0 and n_eq == 0:
            rhs = self._rhs_free
            np.negative(self.g0, out=rhs[:, 0])
            np.negative(E[:nU], out=rhs[:, 1:])
            _, sol, info = _dposv(self.H, rhs, overwrite_b=1)
            if info != 0:
                return False
            z_act = sol[:0, 0]
        else:
            blocks, beta, dbeta = [self.C[act]], [np.where(upper, self.u0[act], self.l0[act])], [E[nU + act]]
            if n_eq:
                blocks.insert(0, self.Aeq)
                beta.insert(0, self.b0)
                dbeta.insert(0, E[nU + 2 * n_in:])  # −Φ_N
            B = np.vstack(blocks)
            m = nU + B.shape[0]
            kkt = np.zeros((m, m))
            kkt[:nU, :nU] = self.H
            kkt[nU:, :nU] = B
            kkt[:nU, nU:] = B.T
            rhs = np.empty((m, 1 + nx))
            np.negative(self.g0, out=rhs[:nU, 0])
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
        np.matmul(self.C, self._Kx, out=Ms[:n_in])
        Ms[:n_in] -= E[nU: nU + n_in]  # E holds −Φ
        np.negative(Ms[:n_in], out=Ms[n_in:])
        r = self.C @ self._x_star
        np.subtract(r, self.l0, out=s0[:n_in])
        np.subtract(self.u0, r, out=s0[n_in:])
        if not s0.min() >= -self.feas_tol:  # not the solution: some bound outside 𝒜 is violated (or NaN)
            return False
        np.add(self.w_u0, self._x_star[:nu], out=self._u_pred)
        return True

    def feedback(self, d0: np.ndarray) -> np.ndarray | None:
        """ũ₀ (scaled) of the QP at δ0 by the affine map if the prepared active set still
        holds (all slacks ≥ −tol, active multipliers keep their sign), else None."""
        s = np.matmul(self._Ms, d0, out=self._s)
        s += self._s0
        if not s.min() >= -self.feas_tol:  # (NaN-safe: a non-finite map never holds)
            return None
        if self._act.size and not ((self._z_act + self._Kz @ d0) * self._side > 0.0).all():
            return None
        u = np.matmul(self._Kx[: self.nu], d0, out=self._u_new)
        u += self._u_pred
        return u

    def solve(self, d0: np.ndarray) -> SimpleNamespace:
        """The whole solution (ΔU, y, z as proxqp's results) at δ0, in :attr:`solution`."""
        res = self.solution
        np.matmul(self._Kx, d0, out=res.x)
        res.x += self._x_star
        res.z[:] = 0.0
        res.z[self._act] = self._z_act + self._Kz @ d0
        if self.n_eq:
            np.add(self._y_star, self._Ky @ d0, out=res.y)
        return res
