"""Optimal-control problem descriptions (data only; see transcription.py for the NLP).

A :class:`RestToRestProblem` says what to solve: robot, start and target states,
objective, horizon (fixed or free), discretisation and bounds.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np

from toolkit.integrators import INTEGRATORS
from toolkit.robot import Robot, load_robot
from toolkit.validation import as_vector

from .exceptions import ProblemError
from .objectives import Objective, objective_from_name

TERMINALS = ("equality", "cost")


def _per_joint(value: Any, n: int, name: str) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)).copy() if np.ndim(value) == 0 else as_vector(value, n, name)
    return arr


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


@dataclass(frozen=True)
class RestToRestProblem:
    """Steer x = (q, v) from ``x0`` to ``xf``.

    Attributes:
        robot: the model whose Pinocchio dynamics are transcribed (nq == nv).
        x0, xf: start and target states (2 nv,), rad and rad/s.
        objective: an :mod:`mpc.objectives` instance.
        horizon: final time T (s); None for a free horizon (required by min-time objectives).
        steps: number of shooting intervals N.
        integrator: 'euler' or 'rk4'; ``substeps`` integrator steps per interval.
        u_max: torque bound |u_i| ≤ u_max (N m), scalar or per joint; None = the URDF's effort limits.
        v_max: velocity bound |v_i| ≤ v_max (rad/s); None = unbounded.
        q_min, q_max: optional position bounds (rad).
        terminal: 'equality' (x_N = x_f) or 'cost' (β ‖x_N − x_f‖²).
        terminal_weight: β for terminal='cost'; a (2nv, 2nv) matrix P gives δxᵀ P δx.
        time_bounds: (T_min, T_max) for a free horizon (s).
        dynamics: ẋ = f(x, u) as a CasADi Function (x (2 nv,), u (nv,)) to transcribe and
            replay instead of the robot's ABA, e.g. a closed-chain robot's reduced dynamics
            (``robot`` then only names the model and gives nv); None = ABA.
        path_constraint: optional :class:`PathConstraint` on every node (e.g. stroke limits).
    """

    robot: Robot
    x0: np.ndarray
    xf: np.ndarray
    objective: Objective
    horizon: float | None = 3.0
    steps: int = 50
    integrator: str = "rk4"
    substeps: int = 1
    u_max: Any = None
    v_max: Any = None
    q_min: Any = None
    q_max: Any = None
    terminal: str = "equality"
    terminal_weight: Any = 1e4
    time_bounds: tuple[float, float] = (0.1, 30.0)
    dynamics: ca.Function | None = None
    path_constraint: PathConstraint | None = None

    def __post_init__(self) -> None:
        r = self.robot
        if r.nq != r.nv:
            raise ProblemError(f"robot '{r.name}' has nq != nv; rest-to-rest transcription needs x = (q, v) in a vector space")
        n = r.nv
        object.__setattr__(self, "x0", as_vector(self.x0, 2 * n, "x0"))
        object.__setattr__(self, "xf", as_vector(self.xf, 2 * n, "xf"))
        if not isinstance(self.objective, Objective):
            raise ProblemError(f"objective must be an mpc.objectives.Objective, got {type(self.objective).__name__}")
        if not isinstance(self.steps, (int, np.integer)) or self.steps < 1:
            raise ProblemError(f"steps must be an integer >= 1, got {self.steps!r}")
        if not isinstance(self.substeps, (int, np.integer)) or self.substeps < 1:
            raise ProblemError(f"substeps must be an integer >= 1, got {self.substeps!r}")
        if self.integrator not in INTEGRATORS:
            raise ProblemError(f"unknown integrator '{self.integrator}': choose one of {', '.join(INTEGRATORS)}")
        if self.objective.needs_free_time and self.horizon is not None:
            raise ProblemError(f"objective '{self.objective.name}' optimises the horizon: give horizon=None")
        if self.horizon is not None and not (np.isfinite(self.horizon) and self.horizon > 0):
            raise ProblemError(f"horizon must be a positive number of seconds, got {self.horizon}")
        lo, hi = self.time_bounds
        if not 0 < lo < hi:
            raise ProblemError(f"time_bounds must satisfy 0 < T_min < T_max, got {self.time_bounds}")
        if self.terminal not in TERMINALS:
            raise ProblemError(f"terminal must be one of {TERMINALS}, got '{self.terminal}'")
        u_max = self.u_max if self.u_max is not None else np.asarray(r.model.effortLimit, dtype=np.float64)
        u_max = _per_joint(u_max, n, "u_max")
        if not np.all(np.isfinite(u_max)) or np.any(u_max <= 0):
            raise ProblemError(f"u_max must be positive and finite for every joint, got {u_max}")
        object.__setattr__(self, "u_max", u_max)
        v_max = _per_joint(self.v_max, n, "v_max")
        if v_max is not None and np.any(v_max <= 0):
            raise ProblemError(f"v_max must be positive, got {v_max}")
        object.__setattr__(self, "v_max", v_max)
        q_min, q_max = _per_joint(self.q_min, n, "q_min"), _per_joint(self.q_max, n, "q_max")
        object.__setattr__(self, "q_min", q_min)
        object.__setattr__(self, "q_max", q_max)
        # Infeasible bounds: the start and target must satisfy them.
        for label, x in (("x0", self.x0), ("xf", self.xf)):
            if v_max is not None and np.any(np.abs(x[n:]) > v_max + 1e-12):
                raise ProblemError(f"{label} violates the velocity bound v_max = {v_max}: {x[n:]}")
            if q_min is not None and np.any(x[:n] < q_min - 1e-12):
                raise ProblemError(f"{label} is below q_min = {q_min}: {x[:n]}")
            if q_max is not None and np.any(x[:n] > q_max + 1e-12):
                raise ProblemError(f"{label} is above q_max = {q_max}: {x[:n]}")
        if q_min is not None and q_max is not None and np.any(q_min >= q_max):
            raise ProblemError(f"q_min must be below q_max, got {q_min} and {q_max}")
        f = self.dynamics
        if f is not None and not (isinstance(f, ca.Function) and f.n_in() == 2 and f.n_out() == 1
                                  and (f.size1_in(0), f.size1_in(1), f.size1_out(0)) == (2 * n, n, 2 * n)):
            raise ProblemError(f"dynamics must be a CasADi Function (x ({2 * n},), u ({n},)) -> xdot ({2 * n},)")
        pc = self.path_constraint
        if pc is not None:
            if not isinstance(pc, PathConstraint):
                raise ProblemError(f"path_constraint must be an mpc.problem.PathConstraint, got {type(pc).__name__}")
            if pc.function.size1_in(0) != 2 * n:
                raise ProblemError(f"{pc.name}: function takes {pc.function.size1_in(0)} states, the problem has {2 * n}")
            for label, x in (("x0", self.x0), ("xf", self.xf)):
                if not pc.violation(x) <= 1e-12:
                    raise ProblemError(f"{label} violates the {pc.name} (by {pc.violation(x):.3g})")

    @property
    def nx(self) -> int:
        return 2 * self.robot.nv

    @property
    def nu(self) -> int:
        return self.robot.nv

    @property
    def free_time(self) -> bool:
        return self.horizon is None

    def with_(self, **changes: Any) -> "RestToRestProblem":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


# Seed 001 (DESIGN.md section 3): x0 = (-5, -4, 0, 0) to xf = (π/2, 0, 0, 0),
# |u| ≤ 1000 N m, |q̇| ≤ 3π/2 rad/s.
SEED_X0 = np.array([-5.0, -4.0, 0.0, 0.0])
SEED_XF = np.array([np.pi / 2, 0.0, 0.0, 0.0])
SEED_U_MAX = 1000.0
SEED_V_MAX = 1.5 * np.pi

# The seed's horizon per objective (None: free) and our default discretisation.
SEED_SETTINGS = {
    "tracking": dict(horizon=3.0, steps=100, integrator="rk4"),
    "lqr": dict(horizon=3.0, steps=100, integrator="euler"),
    "min-time": dict(horizon=None, steps=100, integrator="euler"),
    "min-time-energy": dict(horizon=None, steps=50, integrator="rk4"),
}


def seed_problem(
    objective: str | Objective = "tracking",
    *,
    robot: Robot | None = None,
    **overrides: Any,
) -> RestToRestProblem:
    """Seed 001's rest-to-rest problem for an objective, with the seed's settings.

    ``overrides`` replace any field (e.g. ``integrator='rk4', steps=50``).
    """
    obj = objective_from_name(objective) if isinstance(objective, str) else objective
    settings = dict(x0=SEED_X0, xf=SEED_XF, u_max=SEED_U_MAX, v_max=SEED_V_MAX, **SEED_SETTINGS.get(obj.name, {}))
    settings.update(overrides)
    return RestToRestProblem(robot=robot if robot is not None else load_robot("planar_2dof"), objective=obj, **settings)


def joint_space_problem(robot: Robot, objective: str | Objective = "tracking", *, x0: np.ndarray | None = None,
                        xf: np.ndarray | None = None, **overrides: Any) -> RestToRestProblem:
    """Rest-to-rest in joint space for any fixed-base robot with its own URDF limits.

    Default motion: from 0.3 of the way between the neutral pose and the lower joint
    limits to 0.3 of the way toward the upper limits (both clipped to ±π), at rest.
    Torque and velocity bounds: the URDF's effort and velocity limits.
    """
    n = robot.nv
    lo = np.clip(np.asarray(robot.model.lowerPositionLimit, dtype=np.float64), -np.pi, np.pi)
    hi = np.clip(np.asarray(robot.model.upperPositionLimit, dtype=np.float64), -np.pi, np.pi)
    mid = robot.neutral()
    q0 = mid + 0.3 * (lo - mid)
    qf = mid + 0.3 * (hi - mid)
    x0 = np.concatenate([q0, np.zeros(n)]) if x0 is None else x0
    xf = np.concatenate([qf, np.zeros(n)]) if xf is None else xf
    obj = objective_from_name(objective) if isinstance(objective, str) else objective
    v = np.asarray(robot.model.velocityLimit, dtype=np.float64)
    settings = dict(horizon=None if obj.needs_free_time else 2.0, steps=40, integrator="rk4",
                    v_max=v if np.all(np.isfinite(v)) and np.all(v > 0) else None,
                    q_min=np.asarray(robot.model.lowerPositionLimit), q_max=np.asarray(robot.model.upperPositionLimit))
    settings.update(overrides)
    return RestToRestProblem(robot=robot, x0=x0, xf=xf, objective=obj, **settings)
