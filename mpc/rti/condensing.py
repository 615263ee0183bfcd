r"""Condensing: the states eliminated from the RTI's QP, by generated C or by NumPy.

With the dynamics' linearisation Δx_{k+1} = A_k Δx_k + B_k Δũ_k + c_k the states are an
affine function of the measurement's offset δ0 = Δx₀ and the torque steps ΔU:
X = x̄ + d + Φ δ0 + Γ ΔU. Substituted into the QP this leaves the dense QP in ΔU that
proxqp's dense solver takes. Two implementations of the same recursions, with the same
outputs (:data:`CONDENSED_OUTPUTS`, flat, column-major):

* :func:`condensing_function`: a CasADi function, unrolled scalar code (SX) for small
  problems, compiled with the other hot-loop functions;
* :class:`NumpyCondenser`: NumPy (BLAS) on the stage outputs, for large problems, where
  the unrolled C grows as N² and NumPy's matrix products are faster.

:func:`numpy_condensing` decides between them by :func:`condensing_ops`: above
:data:`NUMPY_CONDENSING_OPS` NumPy's BLAS condensing is faster than the unrolled C, whose
source then takes gcc minutes (``benchmarks/realtime_mpc.py`` times the RTI steps).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from mpc.formulation.problem import OptimalControlProblem
from mpc.rti.linearisation import STAGE_OUTPUTS
from mpc.transcription.guesses import decision_bounds, nlp_layout

__all__ = ["CONDENSED_OUTPUTS", "NUMPY_CONDENSING_OPS", "NumpyCondenser", "condensed_rows", "condensing_function",
           "condensing_ops", "numpy_condensing"]

#: Outputs of the condensing, in order (see :func:`condensing_function`).
CONDENSED_OUTPUTS = ("H", "g0", "G", "C", "l0", "u0", "Phi", "T", "Aeq", "b0", "PhiN", "E", "e0")
#: Above this :func:`condensing_ops` count the condensing is NumPy's (BLAS), below it
#: unrolled C (SX): there the generated source would take gcc minutes and run slower.
NUMPY_CONDENSING_OPS = 100_000


def condensed_rows(problem: OptimalControlProblem) -> np.ndarray:
    """Indices (into the stage-major state vector [x_0; …; x_N]) of the state entries of
    x_1..x_N with a finite bound: the condensed QP's state-bound rows."""
    lbw, ubw = decision_bounds(problem)
    nx, nz, N = problem.nx, problem.nx + problem.nu, problem.steps
    rows = []
    for k in range(1, N + 1):
        for i in range(nx):
            j = k * nz + i
            if np.isfinite(lbw[j]) or np.isfinite(ubw[j]):
                rows.append(k * nx + i)
    return np.array(rows, dtype=np.int64)


def condensing_ops(problem: OptimalControlProblem) -> int:
    """Rough operation count of condensing (decides SX, unrolled, or MX, with loops)."""
    nx, nu, N = problem.nx, problem.nu, problem.steps
    return N * N * nx * nu * (nx + nu) + 4 * N * nx**3


def condensing_function(problem: OptimalControlProblem,
                        sym: type[ca.SX] | type[ca.MX] | None = None) -> ca.Function:
    r"""Eliminate the states: the stage outputs and w̄ -> the dense QP in ΔU = Δũ_{0..N-1}.

    With X = x̄ + d + Φ δ0 + Γ ΔU (forward recursion ``T_{k+1} = A_k T_k + [c_k | 0 | B_k]``
    on T_k = [d_k | Φ_k | Γ_k]) and the backward recursion W_k = Q_k + A_kᵀ W_{k+1} A_k,
    v_k = Q_k d_k + q_k + A_kᵀ v_{k+1}, the condensed Hessian blocks are
    H_kk = R_k + B_kᵀ W_{k+1} B_k and H_kj = K_k Γ_kj (j < k) with
    K_k = S_k + B_kᵀ W_{k+1} A_k, the gradient g = g0 + G δ0 with
    g0_k = r_k + S_k d_k + B_kᵀ v_{k+1} and G_k = K_k Φ_k: O(N² n_x n_u (n_x + n_u)).

    Outputs: H (nU, nU), g0 (nU), G (nU, nx), C = [Γ_rows; I] (n_in, nU), l0, u0 (n_in),
    Phi (n_in, nx) (l = l0 − Phi δ0), T ((N+1) nx, 1 + nx + nU) (the affine state map),
    Aeq = Γ_N, b0 = x_N^ref − x̄_N − d_N (x_N^ref from the parameters p), PhiN = Φ_N
    (terminal equality), and the feedback's
    affine map of δ0 in one: [g; l; u; b] = e0 + E δ0. ``sym``: ca.SX
    (unrolled scalar code, small problems) or ca.MX (matrix operations); default by size.
    """
    pb = problem
    lbw, ubw = decision_bounds(pb)
    nx, nu, N = pb.nx, pb.nu, pb.steps
    nz, nU = nx + nu, N * nu
    if sym is None:
        sym = ca.SX if condensing_ops(pb) <= NUMPY_CONDENSING_OPS else ca.MX
    c, J = sym.sym("c", nx, N), sym.sym("jac", nx, nz * N)
    grad, hess = sym.sym("grad", nz, N), sym.sym("hess", nz, nz * N)
    gN, HN = sym.sym("gN", nx), sym.sym("HN", nx, nx)
    w = sym.sym("w", nlp_layout(pb).n_w)
    p = sym.sym("p", pb.reference_layout.size)
    x_ref_N = pb.reference_layout.symbolic(p)[0][:, N]
    X, xN, U, _ = nlp_layout(pb).symbolic(w)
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
        lo, hi = lbw[xsel], ubw[xsel]
        off = w[xsel] + Tr[:, 0]
        C = ca.vertcat(Tr[:, 1 + nx:], sym.eye(nU))
        Phi = ca.vertcat(Tr[:, 1: 1 + nx], sym.zeros(nU, nx))
        l0 = ca.vertcat(ca.DM(lo) - off, -1.0 - ca.vec(U))
        u0 = ca.vertcat(ca.DM(hi) - off, 1.0 - ca.vec(U))
    else:
        C, Phi = sym.eye(nU), sym.zeros(nU, nx)
        l0, u0 = -1.0 - ca.vec(U), 1.0 - ca.vec(U)
    Aeq, PhiN = T[N][:, 1 + nx:], T[N][:, 1: 1 + nx]
    b0 = x_ref_N - xN - d[N]
    g0, G = ca.vertcat(*g_blocks), ca.vertcat(*G_blocks)
    E, e0 = [G, -Phi, -Phi], [g0, l0, u0]
    if pb.terminal == "equality":
        E.append(-PhiN)
        e0.append(b0)
    outs = [ca.densify(e) for e in (H, g0, G, C, l0, u0, Phi, Tfull, Aeq, b0, PhiN, ca.vertcat(*E), ca.vertcat(*e0))]
    return ca.Function("rti_condense", [c, J, grad, hess, gN, HN, w, p], outs,
                       list(STAGE_OUTPUTS) + ["w", "p"], list(CONDENSED_OUTPUTS))


def numpy_condensing(problem: OptimalControlProblem) -> bool:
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

    def __init__(self, problem: OptimalControlProblem, stage_outputs: list[np.ndarray], w: np.ndarray,
                 p: np.ndarray):
        pb = problem
        lbw, ubw = decision_bounds(pb)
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
        self.lo, self.hi = lbw[xsel], ubw[xsel]
        self.u_idx = np.concatenate([k * nz + nx + np.arange(nu) for k in range(N)])
        self.xN = slice(N * nz, N * nz + nx)
        self.x_ref_N = pb.reference_layout.nodes(p)[N, :nx]  # a view: the parameters change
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
        np.subtract(self.x_ref_N - self.w[self.xN], d[N], out=self.b0)
        n_in = self.n_in
        self.E[:nU] = self.G
        np.negative(self.Phi, out=self.E[nU: nU + n_in])
        self.E[nU + n_in: nU + 2 * n_in] = self.E[nU: nU + n_in]
        parts = [self.g0, self.l0, self.u0]
        if self.eq:
            np.negative(self.PhiN, out=self.E[nU + 2 * n_in:])
            parts.append(self.b0)
        np.concatenate(parts, out=self.e0)
