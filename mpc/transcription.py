r"""Direct multiple shooting of a :class:`~mpc.problem.RestToRestProblem`.

Decision vector ``w = [x_0, ũ_0, x_1, ũ_1, …, x_N, T]`` (stage-wise, as
structure-exploiting solvers such as FATROP need): x_k the shooting nodes,
ũ_k = u_k / u_max piecewise-constant scaled torques in [-1, 1], and T the horizon when
it is free (time scaling t = τ T, dt = T / N). Parameters
``p = [x_init, x_target, cost_scale]`` let one compiled NLP serve any start and target.

.. math::
    \min_w\; s\,\Big(\sum_{k<N} \Delta t\, \ell(x_k, u_k) + V_f(x_N)\Big)
    \;\text{s.t.}\; x_0 = x_\text{init},\; x_{k+1} = F(x_k, u_k, \Delta t),\;
    [x_N = x_\text{target}],\; |u| \le u_\text{max},\; |v| \le v_\text{max}

F is ``substeps`` Euler or RK4 steps of ẋ = (v, ABA(q, v, u)), with ABA generated from
Pinocchio through the bridge, so any robot toolkit loads can be transcribed; a problem
may bring its own ẋ = f(x, u) instead (``RestToRestProblem.dynamics``, e.g. the reduced
dynamics of a closed chain) and nonlinear bounds on every node (``path_constraint``).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from toolkit import dynamics
from toolkit.integrators import discrete_dynamics

from .exceptions import ProblemError
from .problem import RestToRestProblem

GUESSES = ("interpolation", "constant", "gravity")


def continuous_dynamics(robot) -> ca.Function:
    """ẋ = f(x, u) = (v, ABA(q, v, u)) as a CasADi SX Function."""
    n = robot.nv
    x = ca.SX.sym("x", 2 * n)
    u = ca.SX.sym("u", n)
    a = dynamics.forward_dynamics(robot)(x[:n], x[n:], u)
    return ca.Function("f", [x, u], [ca.vertcat(x[n:], a)], ["x", "u"], ["xdot"])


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


class MultipleShooting:
    """The NLP of a problem: symbolic functions, bounds and initial guesses.

    Attributes:
        nlp: dict with x, p, f, g (MX) for ``casadi.nlpsol``.
        lbw, ubw, lbg, ubg: bounds.
        layout: :class:`NLPLayout`.
        f, F: continuous and discrete dynamics (SX Functions).
        cost_fn: unscaled cost J(w, p) (MX Function).
    """

    def __init__(self, problem: RestToRestProblem, *, dynamics: ca.Function | None = None):
        """``dynamics``: an implementation of the problem's ẋ = f(x, u) to call instead of
        its symbolic graph, e.g. :func:`~mpc.codegen.compiled_function`'s compiled C."""
        self.problem = pb = problem
        n, nx, nu, N = pb.robot.nv, pb.nx, pb.nu, pb.steps
        self.layout = NLPLayout(nx, nu, N, pb.free_time)
        if dynamics is not None:
            self.f = dynamics
        else:
            self.f = pb.dynamics if pb.dynamics is not None else continuous_dynamics(pb.robot)
        self.F = discrete_dynamics(self.f, pb.integrator, pb.substeps)

        # Stage cost dt * l(x, u) on scaled controls.
        xs, us, xfs, dts = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("xf", nx), ca.SX.sym("dt")
        umax = ca.DM(pb.u_max)
        L = ca.Function("L", [xs, us, xfs, dts], [dts * pb.objective.stage_cost(xs, umax * us, xfs, n)])

        # Scaled torques enter the dynamics as u = u_max * ũ.
        sym = ca.SX.sym if self.F.is_a("SXFunction") else ca.MX.sym
        xd, ud, dtd = sym("x", nx), sym("u", nu), sym("dt")
        Fs = ca.Function("Fs", [xd, ud, dtd], [self.F(xd, umax * ud, dtd)])

        w = ca.MX.sym("w", self.layout.n_w)
        p = ca.MX.sym("p", 2 * nx + 1)
        Xk, xN, U, T = self.layout.symbolic(w)
        dt = (T if pb.free_time else ca.MX(pb.horizon)) / N
        x_init, x_target, scale = p[:nx], p[nx : 2 * nx], p[2 * nx]

        x_next = Fs.map(N, "serial")(Xk, U, dt)
        cost = ca.sum2(L.map(N, "serial")(Xk, U, x_target, dt))
        # Stage order: x_0 = x_init, then x_{k+1} = F(x_k, u_k), then the terminal condition.
        g = [Xk[:, 0] - x_init, ca.vec(ca.horzcat(Xk[:, 1:], xN) - x_next)]
        if pb.terminal == "equality":
            g.append(xN - x_target)
        else:
            P = np.atleast_2d(np.asarray(pb.terminal_weight, dtype=np.float64))
            dxN = xN - x_target
            if P.size == 1:
                cost = cost + float(P.item()) * ca.sumsqr(dxN)
            elif P.shape == (nx, nx):
                cost = cost + ca.bilin(ca.DM(P), dxN, dxN)
            else:
                raise ProblemError(f"terminal_weight must be a scalar or a ({nx}, {nx}) matrix, got {P.shape}")
        n_eq = sum(gi.shape[0] for gi in g)  # equalities first, then the path constraint's bounds
        pc = pb.path_constraint
        if pc is not None:
            g.append(ca.vec(pc.function.map(N + 1, "serial")(ca.horzcat(Xk, xN))))
        g = ca.vertcat(*g)
        self.nlp = {"x": w, "p": p, "f": scale * cost, "g": g}
        self.cost_fn = ca.Function("J", [w, p], [cost])
        self.defects_fn = ca.Function("g", [w, p], [g])

        # Bounds.
        inf = np.inf
        x_lo = np.full(nx, -inf)
        x_hi = np.full(nx, inf)
        if pb.v_max is not None:
            x_lo[n:], x_hi[n:] = -pb.v_max, pb.v_max
        if pb.q_min is not None:
            x_lo[:n] = pb.q_min
        if pb.q_max is not None:
            x_hi[:n] = pb.q_max
        lo = [np.tile(np.concatenate([x_lo, -np.ones(nu)]), N), x_lo]
        hi = [np.tile(np.concatenate([x_hi, np.ones(nu)]), N), x_hi]
        if pb.free_time:
            lo.append([pb.time_bounds[0]])
            hi.append([pb.time_bounds[1]])
        self.lbw, self.ubw = np.concatenate(lo), np.concatenate(hi)
        self.lbg = np.zeros(g.shape[0])
        self.ubg = np.zeros(g.shape[0])
        if pc is not None:
            self.lbg[n_eq:] = np.tile(pc.lower, N + 1)
            self.ubg[n_eq:] = np.tile(pc.upper, N + 1)

    def gauss_newton_hessian(self) -> ca.Function:
        r"""The Lagrangian Hessian with the constraints' curvature dropped, σ ∇²f(w) (upper
        triangle, IPOPT's ``hess_lag`` signature (x, p, lam_f, lam_g)): for a least-squares
        cost (tracking, LQR) the Gauss-Newton Hessian; it needs no second derivative of the
        dynamics."""
        w, p = self.nlp["x"], self.nlp["p"]
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", self.nlp["g"].shape[0])
        H = ca.triu(ca.hessian(self.nlp["f"], w)[0])
        return ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [lam_f * H], ["x", "p", "lam_f", "lam_g"],
                           ["triu_hess_gamma_x_x"])

    # -- parameters and guesses ---------------------------------------------------
    def parameters(self, x_init: np.ndarray, x_target: np.ndarray, cost_scale: float) -> np.ndarray:
        return np.concatenate([x_init, x_target, [cost_scale]])

    def horizon_guess(self) -> float:
        """T for the initial guess: the fixed horizon, or a velocity-limited estimate."""
        pb = self.problem
        if not pb.free_time:
            return float(pb.horizon)
        n = pb.robot.nv
        dq = np.abs(pb.xf[:n] - pb.x0[:n])
        vref = pb.v_max if pb.v_max is not None else np.full(n, np.pi)
        T = float(np.max(2.0 * dq / vref)) if np.any(dq > 0) else 1.0
        return float(np.clip(T, *pb.time_bounds))

    def initial_guess(self, strategy: str = "interpolation", x_init: np.ndarray | None = None) -> np.ndarray:
        """A decision vector: 'interpolation' (linear in q, matching constant v, u = 0),
        'constant' (x = x0, u = 0) or 'gravity' (interpolation with u = G(q))."""
        if strategy not in GUESSES:
            raise ProblemError(f"unknown initial guess '{strategy}': choose one of {', '.join(GUESSES)}")
        pb, lay = self.problem, self.layout
        n, N = pb.robot.nv, pb.steps
        x0 = pb.x0 if x_init is None else x_init
        T = self.horizon_guess()
        if strategy == "constant":
            X = np.tile(x0, (N + 1, 1))
        else:
            s = np.linspace(0.0, 1.0, N + 1)[:, None]
            q = (1 - s) * x0[:n] + s * pb.xf[:n]
            v = np.tile((pb.xf[:n] - x0[:n]) / T, (N + 1, 1))
            if pb.v_max is not None:
                v = np.clip(v, -pb.v_max, pb.v_max)
            X = np.hstack([q, v])
        U = np.zeros((N, n))
        if strategy == "gravity":
            U = np.array([self._holding_control(X[k, :n]) for k in range(N)]) / pb.u_max
            U = np.clip(U, -1.0, 1.0)
        return lay.pack(X, U, T if pb.free_time else None)

    def _holding_control(self, q: np.ndarray) -> np.ndarray:
        """The control that holds the robot at rest at q: G(q), or for custom dynamics the
        u with f((q, 0), u) = 0 (the acceleration is affine in u: one linear solve)."""
        pb = self.problem
        if pb.dynamics is None:
            return dynamics.gravity(pb.robot, q)
        n = pb.robot.nv
        x = np.concatenate([q, np.zeros(n)])
        a0 = np.array(self.f(x, np.zeros(n))).reshape(-1)[n:]
        B = np.column_stack([np.array(self.f(x, e)).reshape(-1)[n:] - a0 for e in np.eye(n)])
        return np.linalg.solve(B, -a0)
