"""Where each quantity sits in a multiple-shooting decision vector (stage-wise, FATROP's order).

``w = [x_0, ũ_0, x_1, ũ_1, …, x_N, T]``: x_k the shooting nodes, ũ_k = u_k / u_max the
scaled piecewise-constant inputs, T the horizon when it is free.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["NLPLayout", "StagewiseTimeLayout"]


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


class StagewiseTimeLayout:
    r"""A free horizon as a state: ``w̃ = [x_0, T_0, ũ_0, x_1, T_1, ũ_1, …, x_N, T_N]``.

    With T_{k+1} = T_k among the dynamics, each stage's constraints and cost involve only
    its own variables and the next stage's state (x_k, T_k): a Riccati-structured solver
    (FATROP) takes the minimum-time NLP, which a single T coupling every stage would
    forbid. Converts vectors to and from :class:`NLPLayout`'s (the plans' layout): T is
    copied to every T_k, and read back as T_N (a multiplier: the sum over k).
    """

    def __init__(self, layout: NLPLayout):
        if not layout.free_time:
            raise ValueError("the stage-wise time layout is for a free horizon")
        self.base = layout
        nx, nu, N = layout.nx, layout.nu, layout.N
        self.nx, self.nu, self.N = nx, nu, N
        block = nx + 1 + nu
        self.n_w = (nx + 1) * (N + 1) + nu * N
        stage = np.concatenate([np.arange(nx), nx + 1 + np.arange(nu)])
        # Where each entry of the standard vector but T sits in w̃, and where the T_k sit.
        self._std = np.concatenate([k * block + stage for k in range(N)] + [N * block + np.arange(nx)])
        self._time = np.append(np.arange(N) * block + nx, N * block + nx)

    def from_standard(self, w: np.ndarray) -> np.ndarray:
        """w̃ from a standard vector (bounds, guesses, primal warm starts): T on every node."""
        w = np.asarray(w, dtype=np.float64).reshape(-1)
        out = np.empty(self.n_w)
        out[self._std] = w[:-1]
        out[self._time] = w[-1]
        return out

    def multipliers_from_standard(self, lam: np.ndarray) -> np.ndarray:
        """Bound multipliers of w̃ from standard ones: T's on T_N, zero on the other T_k."""
        lam = np.asarray(lam, dtype=np.float64).reshape(-1)
        out = np.zeros(self.n_w)
        out[self._std] = lam[:-1]
        out[self._time[-1]] = lam[-1]
        return out

    def to_standard(self, w: np.ndarray, *, multipliers: bool = False) -> np.ndarray:
        """The standard vector of w̃ (T = T_N; for bound multipliers, T's is Σ_k λ_{T_k})."""
        w = np.asarray(w, dtype=np.float64).reshape(-1)
        T = float(np.sum(w[self._time])) if multipliers else float(w[self._time[-1]])
        return np.append(w[self._std], T)

    def symbolic(self, w: ca.MX) -> tuple[ca.MX, ca.MX, ca.MX, ca.MX]:
        """(X (nx, N), x_N, Ũ (nu, N), T_k (1, N+1)) views of the symbolic w̃."""
        nx, N = self.nx, self.N
        n = (nx + 1 + self.nu) * N
        Z = ca.reshape(w[:n], nx + 1 + self.nu, N)
        tail = w[n:]
        return Z[:nx, :], tail[:nx], Z[nx + 1:, :], ca.horzcat(Z[nx, :], tail[nx])
