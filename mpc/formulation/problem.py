"""Optimal-control problem descriptions (data only; see transcription.py for the NLP).

An :class:`OptimalControlProblem` says what to solve and owns its facts: the dynamic
model (:class:`~mpc.formulation.model.DynamicModel`: ẋ = f(x, u), dimensions, limits), start and
target states, objective, horizon (fixed or free), discretisation, terminal condition
(parsed once into :attr:`OptimalControlProblem.terminal_matrix`), path constraint, a
configuration constraint such as obstacles and self-collision
(:class:`ConfigurationConstraint`, e.g. :class:`mpc.world.constraint.CollisionConstraint`), and
nothing else: the decision vector's layout, bounds and initial guesses are the
transcription's (:mod:`mpc.transcription.guesses`). Transcriptions, NLP solvers and the
RTI only read it. Presets (the seeds' problems, any robot's joint-space
problem) live in :mod:`mpc.presets.problems`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Protocol, runtime_checkable

import casadi as ca
import numpy as np

from mpc.exceptions import ProblemError
from mpc.formulation.model import (
    LIMITS,
    DynamicModel,
    check_state_magnitude,
    robot_model,
)
from mpc.formulation.objectives import (
    Objective,
    StageReference,
    psd_sqrt,
    stage_reference,
)
from mpc.formulation.references import (
    HorizonReference,
    ReferenceLayout,
    input_reference,
)
from toolkit.integrators import INTEGRATORS, MAX_SUBSTEPS
from toolkit.robot import Robot
from toolkit.validation import as_int, as_positive, as_rows, as_vector, check_count

__all__ = ["MAX_HORIZON", "MAX_STEPS", "TERMINALS", "ConfigurationConstraint", "OptimalControlProblem", "PathConstraint"]

#: Most shooting intervals of a problem: each holds a state and an input in the references
#: and the guesses, and a hundred thousand are already beyond the NLPs the solvers build
#: (:data:`mpc.nlp.solver.MAX_VARIABLES`).
MAX_STEPS = 100_000

#: Longest horizon (s): hours of motion; a robot's plan spans seconds to minutes, and beyond
#: this the solvers' scaling of time (T, its squares in the costs) loses every digit.
MAX_HORIZON = 1e4

#: x_N = x_ref; a terminal cost; the objective's task met exactly at rest (a Cartesian target).
TERMINALS = ("equality", "cost", "task")

@dataclass(frozen=True)
class PathConstraint:
    """Nonlinear bounds ``lower <= h(x) <= upper`` on every shooting node x_0 … x_N.

    Attributes:
        function: CasADi Function x (nx,) → h (nh,), e.g. a parallel robot's actuator
            positions as functions of its platform state.
        lower, upper: bounds (nh,), ±inf allowed, in h's units.
        name: what h is (for messages).
    """

    function: ca.Function
    lower: Any
    upper: Any
    name: str = "path constraint"

    def __post_init__(self) -> None:
        f = self.function
        if not isinstance(f, ca.Function) or f.n_in() != 1 or f.n_out() != 1 or f.size2_out(0) != 1:
            raise ProblemError(f"{self.name}: function must be a CasADi Function x -> h (one vector in, one out)")
        nh = f.size1_out(0)
        lo = np.broadcast_to(np.asarray(self.lower, dtype=np.float64), (nh,)).copy()
        hi = np.broadcast_to(np.asarray(self.upper, dtype=np.float64), (nh,)).copy()
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
            raise ProblemError(f"{self.name}: need lower <= upper without NaN, got {lo} and {hi}")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)

    def violation(self, x: np.ndarray) -> float:
        """max(lower − h(x), h(x) − upper, 0) at a state x (NaN outside h's domain)."""
        h = np.array(self.function(x), dtype=np.float64).reshape(-1)
        return float(np.max(np.maximum(np.maximum(self.lower - h, h - self.upper), 0.0)))


@runtime_checkable
class ConfigurationConstraint(Protocol):
    r"""h(q_k, s_k) ≥ lower on the shooting nodes k = 1 … N: q_k the node's configuration,
    s_k run-time parameters at the node's time t_k (e.g. the obstacles' poses, so a moved or
    moving obstacle never recompiles; :mod:`mpc.formulation.references`). Node 0 is the given
    start: a bound there could only make the NLP infeasible.
    :class:`mpc.world.constraint.CollisionConstraint` is one: signed distances ≥ a margin.

    Attributes:
        name: what h is (for messages).
        nq: the configuration's size.  size: h's size.  parameter_size: s_k's size.
        moving: whether s depends on time.
        function: CasADi Function (q (nq,), s (parameter_size,)) → h (size,).
        lower: the bounds (size,), in h's units.
    """

    name: str
    nq: int
    size: int
    parameter_size: int
    moving: bool
    function: ca.Function
    lower: np.ndarray

    def parameter_trajectory(self, times: Any) -> np.ndarray:
        """s at each of ``times`` (K,), s: (K, parameter_size)."""

    def check(self, q: np.ndarray, t: float, label: str) -> None:
        """Raise ProblemError when the configuration q (``label``: 'x0', 'xf') at time t (s)
        cannot start or end a motion, naming what violates h."""

    def describe(self) -> dict[str, Any]:
        """What the constraint is, as JSON-ready data."""


@dataclass(frozen=True)
class OptimalControlProblem:
    """Steer x = (q, v) of a dynamic model from ``x0`` to ``xf``.

    Attributes:
        model: the :class:`~mpc.formulation.model.DynamicModel` (ẋ = f(x, u) and its limits); a
            :class:`~toolkit.robot.Robot` is accepted and becomes :func:`~mpc.formulation.model.robot_model`.
        x0, xf: start and target states (nx,), rad (or m) and rad/s.
        objective: an :mod:`mpc.formulation.objectives` instance.
        horizon: final time T (s); None for a free horizon (required by min-time objectives).
        steps: number of shooting intervals N.
        integrator: 'euler' or 'rk4'; ``substeps`` integrator steps per interval.
        terminal: 'equality' (x_N = x_f) or 'cost' (δx_Nᵀ P δx_N, :attr:`terminal_matrix`).
        terminal_weight: β (P = β I) or a (nx, nx) positive semi-definite matrix P, for
            terminal='cost'.
        time_bounds: (T_min, T_max) for a free horizon (s).
        path_constraint: optional :class:`PathConstraint` on every node (e.g. stroke limits).
        x_ref: state references (N+1, nx) for the cost on every node (default: x_f on
            every node, a set point); the terminal condition reads node N's.
        u_ref: the input reference of the cost on u − u_ref: None or 'zero' (the seed's
            objectives: the absolute torque), 'hold' (the inputs that hold x_ref: gravity
            at a rest target, inverse dynamics along a motion; with it a set point is
            reached without the cost pulling the torque to zero), or numbers (nu,) or
            (N+1, nu) in N m.
        collision: optional :class:`ConfigurationConstraint` on nodes 1 … N (obstacles and
            self-collision: :class:`mpc.world.constraint.CollisionConstraint`); the start must
            satisfy its check (and the target too for terminal='equality'); moving
            obstacles need a fixed horizon.

    Targets and references are parameters of every transcription (:meth:`parameters`):
    changing them (:meth:`with_`, or a controller's ``set_target``) never recompiles.
    """

    model: DynamicModel
    x0: np.ndarray
    xf: np.ndarray
    objective: Objective
    horizon: float | None = 3.0
    steps: int = 50
    integrator: str = "rk4"
    substeps: int = 1
    terminal: str = "equality"
    terminal_weight: Any = 1e4
    time_bounds: tuple[float, float] = (0.1, 30.0)
    path_constraint: PathConstraint | None = None
    x_ref: Any = None
    u_ref: Any = None
    collision: ConfigurationConstraint | None = None

    def __post_init__(self) -> None:
        if isinstance(self.model, Robot):
            object.__setattr__(self, "model", robot_model(self.model))
        if not isinstance(self.model, DynamicModel):
            raise ProblemError(f"model must be an mpc.formulation.model.DynamicModel or a toolkit.robot.Robot, "
                               f"got {type(self.model).__name__}")
        m = self.model
        nx, n = m.nx, m.nq
        object.__setattr__(self, "x0", check_state_magnitude(as_vector(self.x0, nx, "x0"), "x0"))
        object.__setattr__(self, "xf", check_state_magnitude(as_vector(self.xf, nx, "xf"), "xf"))
        if not isinstance(self.objective, Objective):
            raise ProblemError(f"objective must be an mpc.formulation.objectives.Objective, got {type(self.objective).__name__}")
        object.__setattr__(self, "steps", as_int(self.steps, "steps", minimum=1, error=ProblemError))
        # The references and guesses hold a state and an input per node.
        check_count(self.steps, MAX_STEPS, "steps N (shooting intervals)", bytes_each=3 * 8.0 * (nx + m.nu),
                    advice="fewer steps (a longer sampling period)", error=ProblemError)
        object.__setattr__(self, "substeps", as_int(self.substeps, "substeps", minimum=1, error=ProblemError))
        check_count(self.substeps, MAX_SUBSTEPS, "substeps (integrator steps per interval)",
                    advice="more steps instead", error=ProblemError)
        if self.integrator not in INTEGRATORS:
            raise ProblemError(f"unknown integrator '{self.integrator}': choose one of {', '.join(INTEGRATORS)}")
        if self.objective.needs_free_time and self.horizon is not None:
            raise ProblemError(f"objective '{self.objective.name}' optimises the horizon: give horizon=None")
        if self.horizon is not None:
            object.__setattr__(self, "horizon", as_positive(self.horizon, "horizon", error=ProblemError))
            if self.horizon > MAX_HORIZON:
                raise ProblemError(f"horizon = {self.horizon:g} s is beyond any motion's (at most {MAX_HORIZON:g} s): "
                                   "give a shorter one (pinmpc: --horizon)")
        try:
            lo, hi = (float(t) for t in self.time_bounds)
        except (TypeError, ValueError):
            raise ProblemError(f"time_bounds must be (T_min, T_max) in seconds, got {self.time_bounds!r}") from None
        if not (np.isfinite(hi) and 0 < lo < hi):
            raise ProblemError(f"time_bounds must satisfy 0 < T_min < T_max < inf, got {self.time_bounds}")
        if hi > MAX_HORIZON:
            raise ProblemError(f"time_bounds: T_max = {hi:g} s is beyond any motion's (at most {MAX_HORIZON:g} s)")
        object.__setattr__(self, "time_bounds", (lo, hi))
        if self.terminal not in TERMINALS:
            raise ProblemError(f"terminal must be one of {TERMINALS}, got '{self.terminal}'")
        if self.terminal == "task" and self.objective.task_size == 0:
            raise ProblemError(f"terminal='task' needs an objective with a task (e.g. mpc.formulation.tasks.FrameTask), "
                               f"'{self.objective.name}' has none")
        object.__setattr__(self, "_terminal_matrix", self._parse_terminal_weight())
        # Infeasible bounds: the start and target must satisfy them.
        for label, x in (("x0", self.x0), ("xf", self.xf)):
            if m.v_max is not None and np.any(np.abs(x[n:]) > m.v_max + 1e-12):
                raise ProblemError(f"{label} violates the velocity bound v_max = {m.v_max}: {x[n:]}")
            if m.q_min is not None and np.any(x[:n] < m.q_min - 1e-12):
                raise ProblemError(f"{label} is below q_min = {m.q_min}: {x[:n]}")
            if m.q_max is not None and np.any(x[:n] > m.q_max + 1e-12):
                raise ProblemError(f"{label} is above q_max = {m.q_max}: {x[:n]}")
        pc = self.path_constraint
        if pc is not None:
            if not isinstance(pc, PathConstraint):
                raise ProblemError(f"path_constraint must be an mpc.formulation.problem.PathConstraint, got {type(pc).__name__}")
            if pc.function.size1_in(0) != nx:
                raise ProblemError(f"{pc.name}: function takes {pc.function.size1_in(0)} states, the problem has {nx}")
            for label, x in (("x0", self.x0), ("xf", self.xf)):
                if not pc.violation(x) <= 1e-12:
                    raise ProblemError(f"{label} violates the {pc.name} (by {pc.violation(x):.3g})")
        self._check_collision()
        if self.x_ref is not None:
            object.__setattr__(self, "x_ref", check_state_magnitude(as_rows(self.x_ref, nx, "x_ref", error=ProblemError),
                                                                    "x_ref"))
            if self.x_ref.shape[0] != self.steps + 1:
                raise ProblemError(f"x_ref must have N + 1 = {self.steps + 1} rows, got {self.x_ref.shape[0]}")
        self.reference()  # refuses a malformed u_ref now
        xs, rs = ca.SX.sym("x", nx), StageReference(ca.SX.sym("xr", nx), ca.SX.sym("ur", m.nu),
                                                    ca.SX.sym("yr", self.objective.task_size))
        rN = self.terminal_residual(xs, rs)
        object.__setattr__(self, "_weight_sizes", (self.objective.residual_size(nx, m.nu, n),
                                                   0 if rN is None else int(rN.shape[0])))

    def _check_collision(self) -> None:
        c = self.collision
        if c is None:
            return
        if not isinstance(c, ConfigurationConstraint):
            raise ProblemError(f"collision must be a configuration constraint (e.g. mpc.world.CollisionConstraint), "
                               f"got {type(c).__name__}")
        if c.nq != self.nq:
            raise ProblemError(f"{c.name}: its configurations have {c.nq} entries, the problem's {self.nq}")
        if c.moving and self.free_time:
            raise ProblemError(f"{c.name}: moving obstacles need a fixed horizon (their poses are given at the "
                               "nodes' times), got horizon=None")
        c.check(self.x0[:self.nq], 0.0, "x0")
        if self.terminal == "equality":
            c.check(self.xf[:self.nq], self.nominal_horizon(), "xf")

    def _parse_terminal_weight(self) -> np.ndarray | None:
        if self.terminal in ("equality", "task"):
            return None
        nx = self.nx
        try:
            P = np.atleast_2d(np.asarray(self.terminal_weight, dtype=np.float64))
        except (TypeError, ValueError):
            raise ProblemError(f"terminal_weight must be a number or a ({nx}, {nx}) matrix, "
                               f"got {self.terminal_weight!r}") from None
        if P.size == 1:
            beta = float(P.item())
            if not (np.isfinite(beta) and beta >= 0):
                raise ProblemError(f"terminal_weight must be finite and >= 0, got {beta}")
            return beta * np.eye(nx)
        if P.shape != (nx, nx):
            raise ProblemError(f"terminal_weight must be a scalar or a ({nx}, {nx}) matrix, got shape {P.shape}")
        if not np.all(np.isfinite(P)):
            raise ProblemError("terminal_weight must be finite")
        psd_sqrt(P, "terminal_weight")  # refuses an indefinite P
        return 0.5 * (P + P.T)

    # -- dimensions and limits ----------------------------------------------------
    @property
    def nx(self) -> int:
        return self.model.nx

    @property
    def nu(self) -> int:
        return self.model.nu

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def u_max(self) -> np.ndarray:
        return self.model.u_max

    @property
    def v_max(self) -> np.ndarray | None:
        return self.model.v_max

    @property
    def q_min(self) -> np.ndarray | None:
        return self.model.q_min

    @property
    def q_max(self) -> np.ndarray | None:
        return self.model.q_max

    @property
    def robot(self) -> Robot | None:
        """The robot the model was built from (None for other systems)."""
        return self.model.robot

    @property
    def free_time(self) -> bool:
        return self.horizon is None

    @property
    def dt(self) -> float:
        """Shooting interval of a fixed horizon, T / N (s)."""
        if self.horizon is None:
            raise ProblemError("a free-horizon problem has no fixed interval length")
        return float(self.horizon) / self.steps

    # -- terminal condition -------------------------------------------------------
    @property
    def terminal_matrix(self) -> np.ndarray | None:
        """P (nx, nx) of the terminal cost δx_Nᵀ P δx_N, or None for x_N = x_f."""
        return self._terminal_matrix  # type: ignore[attr-defined]

    def terminal_cost(self, xN: Any, ref: Any, weights: Any = None) -> Any:
        """V_f = δxᵀ P δx (+ the objective's terminal task cost) with δx = x_N − x_ref,N
        (CasADi; ``ref``: node N's StageReference or its state reference; ``weights``: the
        run-time multipliers of the residual's rows); 0 for an equality or task terminal."""
        r = self.terminal_residual(xN, ref, weights)
        return ca.DM(0.0) if r is None else ca.sumsqr(r)

    def terminal_residual(self, xN: Any, ref: Any, weights: Any = None) -> Any | None:
        """r_N with V_f = ‖r_N‖² (S_P δx with SᵀS = P, and the objective's task part; rows
        scaled by √w_N when ``weights`` are given), or None for an equality or task terminal."""
        P = self.terminal_matrix
        if P is None:
            return None
        ref = stage_reference(ref, self.nu)
        r = ca.mtimes(ca.DM(psd_sqrt(P, "terminal_weight")), xN - ref.x)
        task = self.objective.terminal_residual(xN, ref, self.nq)
        r = r if task is None else ca.vertcat(r, task)
        return r if weights is None or weights.shape[0] == 0 else ca.sqrt(weights) * r

    @property
    def terminal_rows(self) -> int:
        """Equality rows of the terminal condition on x_N (0 for a terminal cost)."""
        return {"equality": self.nx, "task": self.nx - self.nq + self.objective.task_size}.get(self.terminal, 0)

    def terminal_error(self, x: np.ndarray, x_target: np.ndarray | None = None) -> float:
        """How far a final state is from the terminal target, in the task's units:
        ‖x − x_target‖₂ (default x_target: node N's state reference; rad, rad/s), or for
        terminal='task' the norm of (v, the task's error), e.g. metres for a frame target."""
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        ref = self.reference()
        if self.terminal == "task":
            e = np.array(self.terminal_constraints(ca.DM(x), StageReference(ca.DM(ref.x[-1]), ca.DM(ref.u[-1]),
                                                                             ca.DM(ref.task[-1])))).reshape(-1)
            return float(np.linalg.norm(e))
        target = ref.x[-1] if x_target is None else np.asarray(x_target, dtype=np.float64)
        return float(np.linalg.norm(x - target))

    def terminal_constraints(self, xN: Any, ref: Any) -> Any | None:
        """h_N(x_N) = 0 of the terminal condition: x_N − x_ref (equality), (v_N, task error)
        (task), None (cost)."""
        ref = stage_reference(ref, self.nu)
        if self.terminal == "equality":
            return xN - ref.x
        if self.terminal == "task":
            return ca.vertcat(xN[self.nq:] - ref.x[self.nq:], self.objective.task_error(xN, ref.task, self.nq))
        return None

    def describe(self) -> dict[str, Any]:
        """The problem's numbers as JSON-ready data (robot, start, target, limits, discretisation, task)."""
        def listed(a: Any) -> Any:
            return None if a is None else np.asarray(a, dtype=np.float64).tolist()

        out = {"model": self.model.name, "objective": self.objective.name, "x0": listed(self.x0),
               "xf": listed(self.xf), "u_max": listed(self.u_max), "v_max": listed(self.v_max),
               "q_min": listed(self.q_min), "q_max": listed(self.q_max), "horizon": self.horizon, "steps": self.steps,
               "integrator": self.integrator, "substeps": self.substeps, "terminal": self.terminal,
               "u_ref": self.u_ref if isinstance(self.u_ref, str) or self.u_ref is None else listed(self.u_ref)}
        if self.objective.task_size:
            out["task"] = {"frame": getattr(self.objective, "frame", None),
                           "reference": listed(self.objective.task_reference())}
        if self.collision is not None:
            out["collision"] = self.collision.describe()
        return out

    # -- references: the run-time parameters ----------------------------------------
    @property
    def reference_layout(self) -> ReferenceLayout:
        """Layout of the parameter vector of every transcription (:mod:`mpc.formulation.references`)."""
        return ReferenceLayout(self.nx, self.nu, self.objective.task_size, self.steps,
                               *self._weight_sizes,  # type: ignore[attr-defined]
                               0 if self.collision is None else self.collision.parameter_size)

    def reference(self, xf: np.ndarray | None = None) -> HorizonReference:
        """The references over the horizon: ``x_ref`` (or x_f, or the given ``xf``, on every
        node), the input reference ``u_ref`` (the inputs holding them for 'hold') and the
        objective's task reference."""
        N = self.steps
        if xf is not None:
            X = np.tile(check_state_magnitude(as_vector(xf, self.nx, "x_target", error=ProblemError), "x_target"),
                        (N + 1, 1))
        else:
            X = np.tile(self.xf, (N + 1, 1)) if self.x_ref is None else self.x_ref
        U = input_reference(self.model, self.u_ref, X, self.nominal_horizon() / N)
        task = np.tile(self.objective.task_reference(), (N + 1, 1))
        return HorizonReference(X, U, task)

    def parameters(self, reference: HorizonReference | None = None, disturbance: np.ndarray | None = None) -> np.ndarray:
        """The parameter vector p = [r_0, …, r_N, d, w, w_N, s_0, …, s_N]
        (:class:`~mpc.formulation.references.ReferenceLayout`) of the problem's own references (or the
        given ones), an input disturbance d (N m), unit weights and the configuration
        constraint's parameters from t = 0 (:meth:`scene_parameters`)."""
        ref = self.reference() if reference is None else reference
        d = None if disturbance is None else as_vector(disturbance, self.nu, "disturbance (N m)", error=ProblemError)
        layout = self.reference_layout
        p = ref.pack(layout, d)
        if self.collision is not None:
            layout.scene(p)[:] = self.scene_parameters()
        return p

    def scene_parameters(self, t0: float = 0.0) -> np.ndarray:
        """The configuration constraint's parameters s_k (N+1, parameter_size) at the nodes'
        times t0 + k T/N (s; T: :meth:`nominal_horizon`), e.g. the obstacles' poses."""
        if self.collision is None:
            return np.zeros((self.steps + 1, 0))
        times = float(t0) + np.linspace(0.0, self.nominal_horizon(), self.steps + 1)
        return self.collision.parameter_trajectory(times)

    # -- costs on numbers ---------------------------------------------------------
    def stage_costs(self, X: np.ndarray, U: np.ndarray, xf: np.ndarray | None = None,
                    u_ref: np.ndarray | None = None) -> np.ndarray:
        """l(x_k, u_k) (K,) of the objective on states X (K, nx) and inputs U (K, nu) (N m),
        against the problem's set point (node 0 of :meth:`reference`) unless ``xf``/``u_ref``
        ((nx,) / (nu,), or one row per state) are given."""
        ref = self.reference()
        return self.objective.stage_cost_values(X, U, ref.x[0] if xf is None else xf, self.nq,
                                                ref.u[0] if u_ref is None else u_ref, ref.task[0])

    # -- horizon ---------------------------------------------------------------------
    def nominal_horizon(self, x_init: np.ndarray | None = None, x_target: np.ndarray | None = None) -> float:
        """The fixed horizon T, or for a free horizon a velocity-limited estimate (s): the
        duration the references and initial guesses are laid out over."""
        if not self.free_time:
            return float(self.horizon)
        n = self.nq
        x0 = self.x0 if x_init is None else x_init
        xf = self.xf if x_target is None else x_target
        dq = np.abs(xf[:n] - x0[:n])
        vref = self.v_max if self.v_max is not None else np.full(n, np.pi)
        T = float(np.max(2.0 * dq / vref)) if np.any(dq > 0) else 1.0
        return float(np.clip(T, *self.time_bounds))

    def with_(self, **changes: Any) -> "OptimalControlProblem":
        """A copy with some fields changed (validated again); the model's limits
        (u_max, v_max, q_min, q_max) may be changed here too."""
        limits = {k: changes.pop(k) for k in list(changes) if k in LIMITS}
        if limits:
            changes["model"] = changes.get("model", self.model).with_limits(**limits)
        return replace(self, **changes)
