"""Where each quantity sits in a multiple-shooting decision vector (stage-wise, FATROP's order).

``w = [x_0, ũ_0, x_1, ũ_1, …, x_N, T]``: x_k the shooting nodes, ũ_k = u_k / u_max the
scaled piecewise-constant inputs, T the horizon when it is free.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass
class NLPLayout:
    """Where each quantity sits in w and g."""

    nx: int
    nu: int
    N: int
    free_time: bool

    @property
    def n_w(self) -> int:
        return self.nx * (self.N + 1) + self.nu * self.N + int(self.free_time)

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, float | None]:
        """(X (N+1, nx), Ũ (N, nu), T or None) from a decision vector."""
        w = np.asarray(w, dtype=np.float64).reshape(-1)
        nz = (self.nx + self.nu) * self.N
        Z = w[:nz].reshape(self.N, self.nx + self.nu)
        X = np.vstack([Z[:, : self.nx], w[nz : nz + self.nx]])
        U = Z[:, self.nx :].copy()
        T = float(w[-1]) if self.free_time else None
        return X, U, T

    def pack(self, X: np.ndarray, U: np.ndarray, T: float | None) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64).reshape(self.N + 1, self.nx)
        U = np.asarray(U, dtype=np.float64).reshape(self.N, self.nu)
        parts = [np.hstack([X[:-1], U]).reshape(-1), X[-1]]
        if self.free_time:
            parts.append(np.array([float(T)]))
        return np.concatenate(parts)

    def symbolic(self, w: ca.MX) -> tuple[ca.MX, ca.MX, ca.MX, ca.MX | None]:
        """(X (nx, N), x_N, Ũ (nu, N), T) views of the symbolic decision vector."""
        nz = (self.nx + self.nu) * self.N
        Z = ca.reshape(w[:nz], self.nx + self.nu, self.N)
        return Z[: self.nx, :], w[nz : nz + self.nx], Z[self.nx :, :], (w[-1] if self.free_time else None)

    def shift(self, w: np.ndarray) -> np.ndarray:
        """A decision vector moved one interval forward, the last stage repeated (MPC warm starts)."""
        X, U, T = self.unpack(w)
        return self.pack(np.vstack([X[1:], X[-1:]]), np.vstack([U[1:], U[-1:]]), T)
