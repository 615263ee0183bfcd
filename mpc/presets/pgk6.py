r"""Rest-to-rest NMPC of the 6-PGK parallel robot's platform (seed 000; docs/design.md,
section 'The 6-PGK parallel robot').

The transcription is the arm's (:class:`~mpc.transcription.multiple_shooting.MultipleShooting`, RK4 multiple
shooting) with the robot's *reduced* dynamics as the problem's own ẋ = f(x, u):
x = (q_p, q̇_p) (12,), u = τ_a the six actuator forces (N), f the symbolic
M_p⁻¹ (J_aᵀ τ_a − h_p) of :class:`~toolkit.pgk6.PGK6` (Pinocchio's CRBA and RNEA on the
24-DoF tree through the bridge). The actuator limits are bounds and a path constraint on
every node:

.. math::
    |\tau_{a,i}| \le F_\max, \quad s_\min \le q_{a,i}(q_p) \le s_\max, \quad
    |\dot q_{a,i}| = |(J_a(q_p)\,\dot q_p)_i| \le \dot s_\max, \quad
    \sqrt{L^2 - h_i^2} \ge \rho L

(the last keeps every rod away from the horizontal, where IK and J_a degenerate).
:func:`replay_on_tree` applies a plan's forces to the 24-DoF tree under Pinocchio's own
constraint dynamics (the reference simulator, :class:`~toolkit.pgk6.plant.TreePlant`), and
:func:`closed_loop_on_tree` runs the receding-horizon NMPC (``mpc.nlp.nmpc.NMPC``) on it.

Units: SI (m, rad, s, N).
"""

from __future__ import annotations

import logging
from typing import Any

import casadi as ca
import numpy as np

from mpc.control.closed_loop import run_closed_loop
from mpc.exceptions import ProblemError
from mpc.formulation.model import DynamicModel
from mpc.formulation.objectives import LQR, Objective, objective_from_name
from mpc.formulation.problem import OptimalControlProblem, PathConstraint
from mpc.presets.controllers import make_mpc_controller
from mpc.presets.problems import mpc_steps
from toolkit.loop import replay
from toolkit.pgk6 import PGK6, WorkspaceError, load_pgk6
from toolkit.pgk6.plant import TreePlant
from toolkit.validation import as_vector

logger = logging.getLogger(__name__)

__all__ = ["DEFAULT_OFFSET", "FORCE_LIMIT", "actuator_constraint", "closed_loop_on_tree", "pgk6_mpc_problem",
           "pgk6_problem", "platform_model", "replay_on_tree"]

#: Default target relative to home: 0.15 m away ((0.1, 0.1, 0.05) m) and rolled by 10°.
DEFAULT_OFFSET = np.array([0.1, 0.1, 0.05, 0.0, 0.0, np.deg2rad(10.0)])

#: Default actuator force bound of the NMPC (N): about twice the static load of a leg (33 N at
#: home), so that the bound is active; the URDF's 300 N would let the platform reach the
#: target in a few hundredths of a second, faster than a coarse RK4 grid can represent.
FORCE_LIMIT = 60.0

#: Per objective: fixed horizon (s; None = free) and shooting intervals (RK4 intervals of
#: 1/30 s, fine enough for the controls' replay on the exact dynamics).
SETTINGS = {
    "tracking": dict(horizon=0.5, steps=15),
    "lqr": dict(horizon=0.5, steps=15),
    "min-time": dict(horizon=None, steps=12),
    "min-time-energy": dict(horizon=None, steps=12),
}


def actuator_constraint(model: PGK6, *, velocity_limit: float | None = None, rod_margin: float = 0.2) -> PathConstraint:
    """Stroke, slider-speed and rod-angle limits as one :class:`~mpc.formulation.problem.PathConstraint`.

    h(x) = (q_a (6,), q̇_a = J_a q̇_p (6,), rod vertical extents √(L² − h_i²) (6,)).

    Args:
        model: the robot (strokes from its URDF joint limits).
        velocity_limit: |q̇_a| bound (m/s); default: the URDF's velocity limits of the rails.
        rod_margin: ρ, minimum rod vertical extent as a fraction of L (0 ≤ ρ < 1).
    """
    if not (np.isfinite(rod_margin) and 0.0 <= rod_margin < 1.0):
        raise ProblemError(f"rod_margin must be in [0, 1), got {rod_margin}")
    tree = model.tree.model
    vmax = np.array([tree.velocityLimit[tree.idx_vs[leg.rail_joint]] for leg in model.legs])
    if velocity_limit is not None:
        if not (np.isfinite(velocity_limit) and velocity_limit > 0):
            raise ProblemError(f"velocity_limit must be positive (m/s), got {velocity_limit}")
        vmax = np.full(6, float(velocity_limit))
    x = ca.SX.sym("x", 12)
    q_a, _, rod_z = model.ik()(x[:6])
    dq_a = model.actuator_jacobian(x[:6]) @ x[6:]
    h = ca.Function("pgk6_actuator_limits", [x], [ca.vertcat(q_a, dq_a, rod_z)], ["x"], ["h"])
    stroke = model.stroke
    lengths = np.array([leg.length for leg in model.legs])
    lower = np.concatenate([stroke[:, 0], -vmax, rod_margin * lengths])
    upper = np.concatenate([stroke[:, 1], vmax, np.full(6, np.inf)])
    return PathConstraint(h, lower, upper, name="actuator stroke / speed / rod-angle limits")


def platform_model(model: PGK6, *, force_limit: float | None = None) -> DynamicModel:
    """The platform's reduced dynamics as a :class:`~mpc.formulation.model.DynamicModel`: x = (q_p, q̇_p)
    (12,), u = τ_a (6,) (N), |τ_a| ≤ ``force_limit`` (default :data:`FORCE_LIMIT`); its
    ``source`` is the PGK6 (for the tree plant and the animation)."""
    if not isinstance(model, PGK6):
        raise ProblemError(f"model must be a toolkit.pgk6.PGK6, got {type(model).__name__}")
    u_max = FORCE_LIMIT if force_limit is None else force_limit
    return DynamicModel(name=f"{model.name}-platform", f=model.state_derivative_function(), u_max=u_max,
                        source=model)


def pgk6_problem(objective: str | Objective = "tracking", *, model: PGK6 | None = None,
                 start: Any = None, target: Any = None, force_limit: float | None = None,
                 velocity_limit: float | None = None, **overrides: Any) -> OptimalControlProblem:
    """The platform's rest-to-rest problem: from ``start`` (default home) to ``target``
    (default home + :data:`DEFAULT_OFFSET`), at rest, under the actuator limits.

    Args:
        objective: 'tracking' (∫ ‖q_p − q_p,f‖² dt, fixed T), 'min-time' (free T), or any
            :mod:`mpc.formulation.objectives` name / instance.
        model: the robot (default: the bundled ``pgk6``).
        start, target: platform poses q_p (m, rad), (6,).
        force_limit: |τ_a| bound (N); default :data:`FORCE_LIMIT` (the URDF's effort limit is
            ``model.force_limit``).
        velocity_limit: slider speed bound (m/s); default: the URDF's.
        overrides: any :class:`~mpc.formulation.problem.OptimalControlProblem` field (steps, horizon,
            integrator, substeps, time_bounds, ...).
    """
    model = load_pgk6() if model is None else model
    if not isinstance(model, PGK6):
        raise ProblemError(f"model must be a toolkit.pgk6.PGK6, got {type(model).__name__}")
    obj = objective_from_name(objective) if isinstance(objective, str) else objective
    q0 = model.home.copy() if start is None else as_vector(start, 6, "start")
    qf = model.home + DEFAULT_OFFSET if target is None else as_vector(target, 6, "target")
    for label, pose in (("start", q0), ("target", qf)):
        try:
            model.ik(pose)
        except WorkspaceError as exc:  # names the leg: out of reach or stroke exceeded
            raise WorkspaceError(f"{label}: {exc}") from None
    settings = dict(integrator="rk4", time_bounds=(0.05, 10.0), **SETTINGS.get(obj.name, {}))
    settings.update(overrides)
    return OptimalControlProblem(
        model=platform_model(model, force_limit=force_limit), x0=np.concatenate([q0, np.zeros(6)]),
        xf=np.concatenate([qf, np.zeros(6)]), objective=obj,
        path_constraint=actuator_constraint(model, velocity_limit=velocity_limit), **settings)


def replay_on_tree(model: PGK6, x0: Any, u: np.ndarray, dt: float | np.ndarray, *, substeps: int = 20,
                   baumgarte: tuple[float, float] = (100.0, 20.0)) -> dict[str, np.ndarray | float]:
    """Apply piecewise-constant actuator forces u (N, 6) (N), held dt (s, scalar or (N,)) each,
    to the 24-DoF tree under Pinocchio's constraint dynamics
    (:class:`~toolkit.pgk6.plant.TreePlant`) from the platform state ``x0``.

    Returns {"x": platform states (N+1, 12), "loop_residual_m": max closure residual (m)}.
    """
    u = np.atleast_2d(np.asarray(u, dtype=np.float64))
    if u.ndim != 2 or u.shape[1] != 6:
        raise ProblemError(f"u must have shape (N, 6), got {u.shape}")
    dts = np.broadcast_to(np.asarray(dt, dtype=np.float64), (u.shape[0],))
    plant = TreePlant(model, float(dts[0]) if len(dts) else 1.0, substeps, baumgarte)
    return {"x": replay(plant, x0, u, dts), "loop_residual_m": plant.loop_residual}


def pgk6_mpc_problem(model: PGK6 | None = None, *, horizon: float = 0.5, sampling: float = 0.05,
                     position_weight: float = 1e3, velocity_weight: float = 1.0, force_weight: float = 1e-3,
                     **overrides: Any) -> OptimalControlProblem:
    """The prediction problem of a receding-horizon NMPC of the platform: the LQR stage cost
    δxᵀQδx + δuᵀRδu with Q = diag(position_weight (1/m², 1/rad²) ×6, velocity_weight ×6),
    R = force_weight I (1/N²) on δu = u − u_ref (default u_ref = 'hold': the forces that
    hold the target pose), x_N = x_f, under the actuator limits of :func:`pgk6_problem`;
    prediction ``horizon`` s sampled every ``sampling`` s (N = horizon / sampling, a whole
    number)."""
    horizon, _, steps = mpc_steps(horizon, sampling, overrides)
    weights = {"position_weight": position_weight, "velocity_weight": velocity_weight, "force_weight": force_weight}
    for name, value in weights.items():
        if not (np.isfinite(value) and value > 0):
            raise ProblemError(f"{name} must be positive, got {value}")
    Q = np.diag([position_weight] * 6 + [velocity_weight] * 6)
    overrides.setdefault("u_ref", "hold")  # the cost on τ − τ_hold: holding the target costs nothing
    return pgk6_problem(LQR(Q=Q, R=force_weight * np.eye(6)), model=model, horizon=horizon, steps=steps, **overrides)


def closed_loop_on_tree(problem: OptimalControlProblem, duration: float, *, controller: Any = None,
                        plant_model: PGK6 | None = None, solver: str = "ipopt", hessian: str = "auto",
                        compile: bool = True, max_step: float = 2e-3, progress: bool = False,
                        settings: dict[str, Any] | None = None):
    """Receding-horizon control of the platform in closed loop with the 24-DoF tree under
    Pinocchio's constraint dynamics (:class:`~toolkit.pgk6.plant.TreePlant`, RK4 steps of at
    most ``max_step`` seconds).

    Args:
        controller: any ``make_step`` controller on ``problem`` (e.g. an RTI); default the
            warm-started NMPC (:class:`~mpc.nlp.nmpc.NMPC`) on the reduced dynamics, with
            ``solver``, ``hessian`` and ``compile`` as for :class:`~mpc.nlp.solver.OCPSolver`.
        plant_model: the simulated robot; default the problem's own (give the nominal robot
            when the controller's model is a mismatched one).
        settings: extra entries for the result's ``settings``.

    Returns the :class:`~mpc.control.closed_loop.ClosedLoopResult` (platform states and forces);
    its ``settings`` hold the plant's largest loop residual (m).
    """
    model = problem.model.source
    if not isinstance(model, PGK6):
        raise ProblemError("closed_loop_on_tree needs a problem of mpc.presets.pgk6 (a PGK6 platform model)")
    if controller is None:
        controller, _ = make_mpc_controller("nmpc", problem, solver=solver, compile=compile, hessian=hessian,
                                            replay_substeps=1)
    plant_model = model if plant_model is None else plant_model
    plant = TreePlant(plant_model, controller.dt, max(1, int(np.ceil(controller.dt / max_step - 1e-9))))
    info: dict[str, Any] = {"robot": model.name, "horizon": problem.horizon, "steps": problem.steps}
    ocp = getattr(controller, "ocp", None)
    if ocp is not None:
        info.update(solver=ocp.solver_name, hessian=ocp.hessian)
    info.update(settings or {})
    result = run_closed_loop(controller, plant, problem.x0, duration, progress=progress, settings=info)
    result.settings["loop_residual_m"] = plant.loop_residual
    return result
