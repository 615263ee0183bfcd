r"""Direct multiple shooting of an :class:`~mpc.formulation.problem.OptimalControlProblem`.

Decision vector ``w = [x_0, ũ_0, x_1, ũ_1, …, x_N, T]`` (stage-wise, as
structure-exploiting solvers such as FATROP need): x_k the shooting nodes,
ũ_k = u_k / u_max piecewise-constant scaled torques in [-1, 1], and T the horizon when
it is free (time scaling t = τ T, dt = T / N). Parameters
``p = [x_init, r_0 … r_N, d, cost_scale]`` (the references per node and the input
disturbance, :mod:`mpc.formulation.references`) let one compiled NLP serve any start, target,
reference trajectory and disturbance estimate.

.. math::
    \min_w\; s\,\Big(\sum_{k<N} \Delta t\, \ell(x_k, u_k; r_k) + V_f(x_N; r_N)\Big)
    \;\text{s.t.}\; x_0 = x_\text{init},\; x_{k+1} = F(x_k, u_k + d, \Delta t),\;
    [x_N = x^\text{ref}_N],\; |u| \le u_\text{max},\; |v| \le v_\text{max}

F is ``substeps`` Euler or RK4 steps of the model's ẋ = f(x, u) (a robot's
(v, ABA(q, v, u)) generated from Pinocchio through the bridge, or e.g. the reduced dynamics
of a closed chain), with nonlinear bounds on every node (``path_constraint``) and a
configuration constraint h(q_k, s_k) ≥ lower on nodes 1 … N (``collision``: obstacles and
self-collision, their poses s_k among the parameters), whose rows sit stage by stage so
that FATROP takes them. The layout, the bounds and the initial guesses of w are in
:mod:`mpc.transcription.guesses`.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from mpc.formulation.objectives import StageReference
from mpc.formulation.problem import OptimalControlProblem
from mpc.formulation.references import HorizonReference
from mpc.transcription.guesses import decision_bounds, initial_guess, nlp_layout
from mpc.transcription.layout import StagewiseTimeLayout
from toolkit.integrators import discrete_dynamics

__all__ = ["MultipleShooting"]


class MultipleShooting:
    """The NLP of a problem: symbolic functions, bounds and initial guesses.

    Attributes:
        nlp: dict with x, p, f, g (MX) for ``casadi.nlpsol``.
        lbw, ubw, lbg, ubg: bounds.
        layout: :class:`NLPLayout`.
        f, F: continuous and discrete dynamics (SX Functions).
        cost_fn: unscaled cost J(w, p) (MX Function).
    """

    def __init__(self, problem: OptimalControlProblem, *, dynamics: ca.Function | None = None,
                 stagewise_time: bool = False):
        """``dynamics``: an implementation of the model's ẋ = f(x, u) to call instead of
        its symbolic graph, e.g. :func:`~mpc.codegen.build.compiled_function`'s compiled C.
        ``stagewise_time``: a free horizon as a state T_k with T_{k+1} = T_k
        (:class:`~mpc.transcription.layout.StagewiseTimeLayout`), so that FATROP can take it; the NLP's
        vectors are then converted by :meth:`to_nlp` / :meth:`from_nlp`."""
        self.problem = pb = problem
        nx, nu, N = pb.nx, pb.nu, pb.steps
        self.layout = nlp_layout(pb)
        if stagewise_time and not pb.free_time:
            raise ValueError("stagewise_time is for a problem with a free horizon")
        self.stagewise = StagewiseTimeLayout(nlp_layout(pb)) if stagewise_time else None
        self.f = dynamics if dynamics is not None else pb.model.f
        self.F = discrete_dynamics(self.f, pb.integrator, pb.substeps)

        # Stage cost dt * l(x, u; r_k) on scaled controls, r_k the node's references.
        rl = pb.reference_layout
        xs, us, dts = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("dt")
        xr, ur, yr = ca.SX.sym("x_ref", nx), ca.SX.sym("u_ref", nu), ca.SX.sym("y_ref", rl.ny)
        ws = ca.SX.sym("w", rl.n_weights)
        umax = ca.DM(pb.u_max)
        ell = pb.objective.weighted_stage_cost(xs, umax * us, StageReference(xr, ur, yr), pb.nq, ws)
        L = ca.Function("L", [xs, us, xr, ur, yr, ws, dts], [dts * ell])

        # Scaled torques enter the dynamics as u = u_max * ũ, plus the input disturbance d.
        sym = ca.SX.sym if self.F.is_a("SXFunction") else ca.MX.sym
        xd, ud, dd, dtd = sym("x", nx), sym("u", nu), sym("d", nu), sym("dt")
        Fs = ca.Function("Fs", [xd, ud, dd, dtd], [self.F(xd, umax * ud + dd, dtd)])

        st = self.stagewise
        w = ca.MX.sym("w", self.layout.n_w if st is None else st.n_w)
        p = ca.MX.sym("p", nx + rl.size + 1)
        if st is None:
            Xk, xN, U, T = self.layout.symbolic(w)
            dt = (T if pb.free_time else ca.MX(pb.horizon)) / N
        else:
            Xk, xN, U, Tk = st.symbolic(w)
            dt = Tk[:, :N] / N  # stage k integrates over T_k / N
        x_init, scale = p[:nx], p[nx + rl.size]
        Xr, Ur, Yr, d = rl.symbolic(p[nx: nx + rl.size])
        w_stage, w_terminal = rl.weights_symbolic(p[nx: nx + rl.size])
        ref_N = StageReference(Xr[:, N], Ur[:, N], Yr[:, N])

        x_next = Fs.map(N, "serial")(Xk, U, ca.repmat(d, 1, N), dt)
        cost = (ca.sum2(L.map(N, "serial")(Xk, U, Xr[:, :N], Ur[:, :N], Yr[:, :N], ca.repmat(w_stage, 1, N), dt))
                + pb.terminal_cost(xN, ref_N, w_terminal))
        # Stage order (FATROP's): x_0 = x_init, then per interval k the rows x_{k+1} = F(x_k, u_k)
        # followed by the configuration constraint on node k (k >= 1), then the terminal
        # condition and the constraint on node N; the path constraint's rows come last.
        defects = ca.horzcat(Xk[:, 1:], xN) - x_next
        if st is not None:  # stage k's rows: x_{k+1} - F(x_k, u_k, T_k / N), T_{k+1} - T_k
            defects = ca.vertcat(defects, Tk[:, 1:] - Tk[:, :N])
        n_def = defects.shape[0]
        cc = pb.collision
        n_c = 0 if cc is None else cc.size
        if cc is not None:
            S = rl.scene_symbolic(p[nx: nx + rl.size])
            Q, S = ca.horzcat(Xk[:pb.nq, 1:], xN[:pb.nq]), S[:, 1:]  # nodes 1..N
            C = cc.function.map(N, "serial")(Q, S)
            stages = ca.vec(ca.vertcat(defects[:, 1:], C[:, :N - 1]))
        else:
            stages = ca.vec(defects[:, 1:])
        g = [Xk[:, 0] - x_init, defects[:, 0], stages]
        h_N = pb.terminal_constraints(xN, ref_N)
        n_terminal = 0 if h_N is None else h_N.shape[0]
        if h_N is not None:
            g.append(h_N)
        # Where the stage rows sit: x_{k+1}'s defects (and T's) at stage[k], node k's constraint rows after them.
        block = n_def + n_c
        first = nx + n_def  # the rows of interval 1 start here
        self.collision_rows = np.array(
            [first + (k - 1) * block + n_def + np.arange(n_c) for k in range(1, N)]
            + [first + (N - 1) * block + n_terminal + np.arange(n_c)], dtype=int).reshape(N, n_c)
        if cc is not None:
            g.append(C[:, N - 1])
        self._collision = C if cc is not None else ca.MX(0, N)  # column k - 1: node k's rows
        self._nodes = (Q, S, w) if cc is not None else None  # node k's configuration and obstacle poses
        pc = pb.path_constraint
        n_path_start = sum(gi.shape[0] for gi in g)
        if pc is not None:
            g.append(ca.vec(pc.function.map(N + 1, "serial")(ca.horzcat(Xk, xN))))
        g = ca.vertcat(*g)
        self.nlp = {"x": w, "p": p, "f": scale * cost, "g": g}
        self.cost_fn = ca.Function("J", [w, p], [cost])
        self.defects_fn = ca.Function("g", [w, p], [g])

        self.lbw, self.ubw = (self.to_nlp(b) for b in decision_bounds(pb))
        # The rows of g that a plan keeps (all but the T_{k+1} = T_k rows).
        rows = np.arange(g.shape[0])
        if st is not None:
            time_rows = np.concatenate([[nx + nx], first + np.arange(N - 1) * block + nx])
            rows = np.delete(rows, time_rows)
        self._plan_rows = rows
        self.lbg = np.zeros(g.shape[0])
        self.ubg = np.zeros(g.shape[0])
        if cc is not None:
            self.lbg[self.collision_rows] = cc.lower
            self.ubg[self.collision_rows] = np.inf
        if pc is not None:
            self.lbg[n_path_start:] = np.tile(pc.lower, N + 1)
            self.ubg[n_path_start:] = np.tile(pc.upper, N + 1)

    def constraint_bounds(self, x_init: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lbg, ubg) of a solve from ``x_init`` with parameters ``p`` (:meth:`parameters`).

        A configuration constraint's bound on each of its rows i is min(lower_i, h_i(q_init,
        s_0)) (and h_i at the target of terminal='equality', whose node N is fixed): a pair
        that starts closer than its margin must not come closer, and the NLP stays feasible
        from such a start (a measured state in MPC, a primitive that overlaps the table the
        robot stands on)."""
        cc = self.problem.collision
        if cc is None:
            return self.lbg, self.ubg
        pb, rl, nq = self.problem, self.problem.reference_layout, self.problem.nq
        params = np.asarray(p, dtype=np.float64)[pb.nx: pb.nx + rl.size]
        S = rl.scene(params)
        lower = np.minimum(cc.lower, np.asarray(cc.function(np.asarray(x_init)[:nq], S[0])).reshape(-1))
        if pb.terminal == "equality":
            x_end = rl.nodes(params)[-1, :pb.nx]
            lower = np.minimum(lower, np.asarray(cc.function(x_end[:nq], S[-1])).reshape(-1))
        lbg = self.lbg.copy()
        lbg[self.collision_rows] = lower
        return lbg, self.ubg

    def _node_selection(self) -> ca.DM:
        """∂vec(Q)/∂w (nq N × n_w, a 0/1 matrix): where node k's configuration sits in w."""
        Q, _, w = self._nodes
        return ca.Function("node_selection", [w], [ca.jacobian(ca.vec(Q), w)])(np.zeros(w.shape[0]))

    def _row_placement(self, rows: np.ndarray) -> ca.DM:
        """(n_g × len(rows), a 0/1 matrix): entry i of a vector to row rows[i] of g."""
        n_g = self.nlp["g"].shape[0]
        return ca.DM(ca.Sparsity.triplet(n_g, rows.size, rows.tolist(), list(range(rows.size))), 1.0)

    def _node_function(self, kind: str) -> ca.Function:
        """One node's ∂h/∂q (q, s) -> (n_c × nq) or the Hessian of λ·h, (q, s, λ) -> (nq × nq),
        of the configuration constraint h(q, s)."""
        f, nq = self.problem.collision.function, self.problem.nq
        sym = ca.SX.sym if f.is_a("SXFunction") else ca.MX.sym
        q, s, lam = sym("q", nq), sym("s", f.size1_in(1)), sym("lam", f.size1_out(0))
        h = f(q, s)
        if kind == "jacobian":
            ins, out = [q, s], ca.jacobian(h, q)
        else:
            ins, out = [q, s, lam], ca.hessian(ca.dot(lam, h), q)[0]
        return ca.Function(f"configuration_{kind}", ins, [out])

    def constraint_jacobian(self) -> ca.Function | None:
        r"""IPOPT's ``jac_g`` (x, p) -> (g, ∂g/∂w) with the configuration constraint's rows
        from its own Jacobian, one evaluation per node (``∂h/∂q`` mapped over the nodes, placed
        by constant selections). CasADi's AD of the whole g would push each of
        its colour directions (dozens: the dynamics' columns) through every node's distances.
        None without a configuration constraint."""
        if self._nodes is None:
            return None
        Q, S, w = self._nodes
        p, g = self.nlp["p"], self.nlp["g"]
        cc, N, nq = self.problem.collision, self.problem.steps, self.problem.nq
        # The other rows by CasADi's AD of g with the constraint's rows made constants (taking
        # the other rows of g instead would still push its directions through the distances).
        rest = ca.graph_substitute(g, [self._collision], [ca.MX.zeros(cc.size, N)])
        blocks = self._node_function("jacobian").map(N, "serial")(Q, S)  # n_c × nq N
        J_nodes = ca.mtimes(ca.diagcat(*ca.horzsplit(blocks, nq)), self._node_selection())
        J = ca.jacobian(rest, w) + ca.mtimes(self._row_placement(self.collision_rows.reshape(-1)), J_nodes)
        return ca.Function("nlp_jac_g", [w, p], [g, J], ["x", "p"], ["g", "jac_g_x"])

    def _constraint_curvature(self, lam_g: ca.MX) -> ca.MX:
        """Σ_i λ_i ∇²c_i(w) over the configuration constraint's rows: one nq × nq Hessian of
        λ_k·h(q_k, s_k) per node (mapped), placed by the node selection."""
        Q, S, w = self._nodes
        cc, N, nq = self.problem.collision, self.problem.steps, self.problem.nq
        rows = self.collision_rows.reshape(-1).tolist()
        blocks = self._node_function("hessian").map(N, "serial")(Q, S, ca.reshape(lam_g[rows], cc.size, N))  # nq × nq N
        P = self._node_selection()
        return ca.mtimes(P.T, ca.mtimes(ca.diagcat(*ca.horzsplit(blocks, nq)), P))

    def gauss_newton_hessian(self) -> ca.Function:
        r"""The Lagrangian Hessian with the dynamics' curvature dropped, σ ∇²f(w) + Σ_i λ_i ∇²c_i(w)
        over the configuration constraint's rows c_i only (upper triangle, IPOPT's ``hess_lag``
        signature (x, p, lam_f, lam_g)): for a least-squares cost (tracking, LQR) the
        Gauss-Newton Hessian; it needs no second derivative of the dynamics, and keeps the
        curvature of the distances (one Hessian per node, :meth:`_constraint_curvature`),
        without which the iterates creep along an obstacle's surface."""
        w, p = self.nlp["x"], self.nlp["p"]
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", self.nlp["g"].shape[0])
        H = lam_f * ca.hessian(self.nlp["f"], w)[0]
        if self._nodes is not None:
            H = H + self._constraint_curvature(lam_g)
        return ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [ca.triu(H)], ["x", "p", "lam_f", "lam_g"],
                           ["triu_hess_gamma_x_x"])

    # -- the NLP's vectors and the plans' (they differ with stagewise_time) ----------
    def to_nlp(self, w: np.ndarray, *, multipliers: bool = False) -> np.ndarray:
        """The NLP's decision vector (or bound multipliers) from the problem's layout."""
        if self.stagewise is None:
            return np.asarray(w, dtype=np.float64).reshape(-1)
        return self.stagewise.multipliers_from_standard(w) if multipliers else self.stagewise.from_standard(w)

    def from_nlp(self, w: np.ndarray, *, multipliers: bool = False) -> np.ndarray:
        """The problem's layout of an NLP decision vector (or of its bound multipliers)."""
        if self.stagewise is None:
            return np.asarray(w, dtype=np.float64).reshape(-1)
        return self.stagewise.to_standard(w, multipliers=multipliers)

    def constraint_multipliers_to_nlp(self, lam_g: np.ndarray) -> np.ndarray:
        """Multipliers of g from a plan's (zero on the T_{k+1} = T_k rows)."""
        out = np.zeros(self.lbg.size)
        out[self._plan_rows] = np.asarray(lam_g, dtype=np.float64).reshape(-1)
        return out

    def constraint_multipliers_from_nlp(self, lam_g: np.ndarray) -> np.ndarray:
        """A plan's multipliers of g (the problem's rows) from the NLP's."""
        return np.asarray(lam_g, dtype=np.float64).reshape(-1)[self._plan_rows]

    @property
    def n_plan_g(self) -> int:
        """Rows of g in a plan's layout."""
        return int(self._plan_rows.size)

    # -- parameters and guesses ---------------------------------------------------
    def parameters(self, x_init: np.ndarray, x_target: np.ndarray | None = None, cost_scale: float = 1.0, *,
                   reference: HorizonReference | None = None, disturbance: np.ndarray | None = None,
                   problem_parameters: np.ndarray | None = None) -> np.ndarray:
        """p = [x_init, the problem's parameters (:meth:`~mpc.formulation.problem.OptimalControlProblem.parameters`:
        references for ``x_target`` or ``reference``, the disturbance d, unit weights; or
        ``problem_parameters`` as given), cost scale]."""
        pb = self.problem
        if problem_parameters is None:
            if reference is None and x_target is not None:
                reference = pb.reference(x_target)
            problem_parameters = pb.parameters(reference, disturbance)
        return np.concatenate([x_init, problem_parameters, [cost_scale]])

    def initial_guess(self, strategy: str = "interpolation", x_init: np.ndarray | None = None,
                      x_target: np.ndarray | None = None) -> np.ndarray:
        """:func:`~mpc.transcription.guesses.initial_guess` of the problem."""
        return initial_guess(self.problem, strategy, x_init, x_target)
