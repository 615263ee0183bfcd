"""Problem presets: the seeds' problems and any fixed-base robot's joint-space problems.

Seed 001 (docs/design.md, section 'The 2-DoF planar arm'): rest to rest from
x0 = (-5, -4, 0, 0) to xf = (π/2, 0, 0, 0), |u| ≤ 1000 N m, |q̇| ≤ 3π/2 rad/s, with the
seed's horizon and discretisation per objective, and its MPC (chapter 4). The joint-space
presets give any robot of :func:`toolkit.robot.load_robot` a motion inside its URDF limits.

Every MPC preset (:func:`seed_mpc_problem`, :func:`joint_space_mpc_problem`,
:func:`reach_mpc_problem`, :func:`circle_problem`, and the 6-PGK's
:func:`mpc.presets.pgk6.pgk6_mpc_problem`) takes the keyword arguments ``horizon`` T (s) and
``sampling`` Δt (s), with N = T / Δt a whole number of shooting intervals: the problem's
``steps`` is N and its ``dt`` is Δt.

Every preset, plan or MPC, takes its RK4 substeps per interval from the stiffness of the
robot at its start and target (:func:`mpc.analysis.discretisation.stiffness_substeps`: h ρ ≤ 1
for the step h = Δt / s), unless ``substeps`` is given; seed 001's own settings keep the seed's.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from mpc.analysis.discretisation import stiffness_substeps
from mpc.exceptions import ProblemError
from mpc.formulation.feasibility import check_problem
from mpc.formulation.model import robot_model
from mpc.formulation.objectives import LQR, Objective, Tracking, objective_from_name
from mpc.formulation.problem import OptimalControlProblem
from mpc.formulation.tasks import FrameTask, circle_trajectory
from mpc.formulation.terminal import riccati_terminal_weight
from mpc.world.constraint import contact_phrase
from mpc.world.postures import clear_posture
from toolkit.continuous_joints import short_way
from toolkit.dynamics import frame_placement
from toolkit.inverse_kinematics import frame_inverse_kinematics
from toolkit.robot import Robot, load_robot
from toolkit.validation import as_per_component, as_periods, as_positive

__all__ = ["SEED_SETTINGS", "SEED_U_MAX", "SEED_V_MAX", "SEED_X0", "SEED_XF", "TRACKING_TORQUE_WEIGHT",
           "circle_problem", "joint_space_mpc_problem", "joint_space_problem", "mpc_steps", "reach_mpc_problem",
           "reach_problem", "seed_mpc_problem", "seed_problem"]

logger = logging.getLogger(__name__)

SEED_X0 = np.array([-5.0, -4.0, 0.0, 0.0])
SEED_XF = np.array([np.pi / 2, 0.0, 0.0, 0.0])
SEED_U_MAX = 1000.0
SEED_V_MAX = 1.5 * np.pi

#: The torque regularisation of the any-robot tracking problem, relative to (u / u_max)²:
#: small against the tracking cost (rad²), enough to make the torques unique.
TRACKING_TORQUE_WEIGHT = 1e-4

#: The seed's horizon per objective (None: free) and discretisation.
SEED_SETTINGS = {
    "tracking": dict(horizon=3.0, steps=100, integrator="rk4"),
    "lqr": dict(horizon=3.0, steps=100, integrator="euler"),
    "min-time": dict(horizon=None, steps=100, integrator="euler"),
    "min-time-energy": dict(horizon=None, steps=50, integrator="rk4"),
}


def _objective(objective: str | Objective) -> Objective:
    return objective_from_name(objective) if isinstance(objective, str) else objective


def _robot(robot: Any) -> Robot:
    """``robot`` if it is a Robot (the presets read its URDF limits), else ProblemError."""
    if not isinstance(robot, Robot):
        raise ProblemError(f"robot must be a toolkit.robot.Robot (see toolkit.robot.load_robot), "
                           f"got {type(robot).__name__}")
    return robot


def _split_limits(robot: Robot, defaults: dict[str, Any], overrides: dict[str, Any]):
    """The robot's model with the limits among ``overrides`` (else ``defaults``) and the
    remaining overrides."""
    limits = {k: overrides.pop(k, defaults.get(k)) for k in ("u_max", "v_max", "q_min", "q_max")}
    return robot_model(robot, **limits), overrides


def seed_problem(objective: str | Objective = "tracking", *, robot: Robot | None = None,
                 **overrides: Any) -> OptimalControlProblem:
    """Seed 001's rest-to-rest problem for an objective, with the seed's settings.

    ``overrides`` replace any field (e.g. ``integrator='rk4', steps=50``) or limit
    (``u_max``, ``v_max``, ``q_min``, ``q_max``).
    """
    obj = _objective(objective)
    robot = _robot(robot) if robot is not None else load_robot("planar_2dof")
    model, rest = _split_limits(robot, dict(u_max=SEED_U_MAX, v_max=SEED_V_MAX), dict(overrides))
    settings = dict(x0=SEED_X0, xf=SEED_XF, **SEED_SETTINGS.get(obj.name, {}))
    settings.update(rest)
    return OptimalControlProblem(model=model, objective=obj, **settings)


def joint_space_problem(robot: Robot, objective: str | Objective = "tracking", *, x0: np.ndarray | None = None,
                        xf: np.ndarray | None = None, **overrides: Any) -> OptimalControlProblem:
    """Rest-to-rest in joint space for any fixed-base robot with its own URDF limits.

    Default motion: from 0.3 of the way between the neutral pose and the lower joint
    limits to 0.3 of the way toward the upper limits (both clipped to ±π), at rest; a joint
    whose neutral position lies outside its limits or within 10 % of their range from one
    (panda's fourth and sixth) starts from the middle of its range instead. Torque,
    velocity and position bounds: the URDF's; horizon: 2.5 times the travel at full speed
    (at least 2 s); RK4 substeps: :func:`mpc.analysis.discretisation.stiffness_substeps`. A
    continuous joint's target is reached the short way (within π of its start: the same
    posture, :func:`toolkit.continuous_joints.short_way`), with a warning when that moves it.
    """
    n = _robot(robot).nv
    lo = np.clip(np.asarray(robot.model.lowerPositionLimit, dtype=np.float64), -np.pi, np.pi)
    hi = np.clip(np.asarray(robot.model.upperPositionLimit, dtype=np.float64), -np.pi, np.pi)
    mid = robot.neutral()
    # Keep clear of the limits (a start on a bound keeps an RTI's state row active).
    outside = (mid < lo + 0.1 * (hi - lo)) | (mid > hi - 0.1 * (hi - lo))
    mid[outside] = 0.5 * (lo + hi)[outside]
    x0 = np.concatenate([mid + 0.3 * (lo - mid), np.zeros(n)]) if x0 is None else x0
    xf = np.concatenate([mid + 0.3 * (hi - mid), np.zeros(n)]) if xf is None else xf
    xf = _short_way(robot, x0, xf)
    obj = _objective(objective)
    model, rest = _split_limits(robot, _urdf_limits(robot), dict(overrides))
    if obj == Tracking():  # the default tracking objective: its torques regularised
        obj = Tracking(torque_weight=TRACKING_TORQUE_WEIGHT / model.u_max**2)
    horizon = None if obj.needs_free_time else _rest_to_rest_horizon(model, x0, xf)
    settings = dict(horizon=horizon, steps=40, integrator="rk4")
    settings.update(rest)
    return _with_stiffness_substeps(OptimalControlProblem(model=model, x0=x0, xf=xf, objective=obj, **settings),
                                    rest)


def _short_way(robot: Robot, x0: np.ndarray, xf: np.ndarray) -> np.ndarray:
    """xf with each continuous joint's target turned by whole turns to within π of x0's
    (:func:`toolkit.continuous_joints.short_way`), said in a warning when it moves one."""
    n, given = robot.nv, xf
    try:
        x0, xf = np.asarray(x0, dtype=np.float64), np.asarray(xf, dtype=np.float64)
    except (TypeError, ValueError):
        return given  # the problem refuses it with its own message
    if not robot.continuous_joints or x0.shape != (2 * n,) or xf.shape != (2 * n,) or not (
            np.all(np.isfinite(x0)) and np.all(np.isfinite(xf))):
        return given
    q, moved = short_way(robot.model, robot.continuous_joints, xf[:n], x0[:n])
    for name, target, taken in moved:
        start = x0[robot.model.idx_qs[robot.model.getJointId(name)]]
        logger.warning("%s: continuous joint '%s': target %.4g rad taken as %.4g rad, the same posture %.3g rad from "
                       "the start the short way (it turns either way)", robot.name, name, target, taken,
                       abs(taken - start))
    return np.concatenate([q, xf[n:]])


def _with_stiffness_substeps(problem: OptimalControlProblem, overrides: dict[str, Any]) -> OptimalControlProblem:
    """The problem with :func:`mpc.analysis.discretisation.stiffness_substeps` unless substeps were given."""
    if "substeps" in overrides:
        return problem
    return problem.with_(substeps=max(problem.substeps, stiffness_substeps(problem)))


def _urdf_limits(robot: Robot) -> dict[str, Any]:
    """The URDF's velocity and position limits, per joint: a joint whose velocity limit is 0,
    missing or not finite is unbounded in velocity (and said so), the others keep theirs."""
    v = np.asarray(robot.model.velocityLimit, dtype=np.float64).copy()
    unbounded = ~(np.isfinite(v) & (v > 0))
    if unbounded.any():
        m = robot.model
        names = [next((m.names[j] for j in range(1, m.njoints) if m.idx_vs[j] <= i < m.idx_vs[j] + m.nvs[j]), str(i))
                 for i in np.flatnonzero(unbounded)]
        logger.warning("%s: no usable velocity limit in the URDF for %s: unbounded in velocity there "
                       "(give v_max to bound them)", robot.name, ", ".join(names))
        v[unbounded] = np.inf
    return dict(v_max=None if unbounded.all() else v,
                q_min=np.asarray(robot.model.lowerPositionLimit), q_max=np.asarray(robot.model.upperPositionLimit))


def _rest_to_rest_horizon(model: Any, x0: np.ndarray, xf: np.ndarray, minimum: float = 2.0) -> float:
    """A horizon the velocity bounds allow: 2.5 times the time at full speed (at least ``minimum`` s)."""
    n = model.nq
    if model.v_max is None:
        return minimum
    travel = float(np.max(np.abs(np.asarray(xf)[:n] - np.asarray(x0)[:n]) / model.v_max))
    return float(max(minimum, round(2.5 * travel, 1)))


def reach_problem(robot: Robot, position: Any, rotation: Any = None, *, frame: str | None = None,
                  x0: np.ndarray | None = None, **overrides: Any) -> OptimalControlProblem:
    """Move a frame (default: the end effector) to a position (m) [and orientation] and stop.

    The objective is a :class:`~mpc.formulation.tasks.FrameTask` (torques Bryson-scaled, relative to the
    holding torque of the final posture) and the problem ends on the task exactly
    (terminal='task': frame on target, at rest). The final posture, which the task's
    small posture weight and the initial guess use, is an inverse-kinematics solution
    inside the joint limits (:func:`toolkit.inverse_kinematics.frame_inverse_kinematics`);
    a target that no configuration inside the limits reaches is refused; with a
    ``collision`` constraint (an override) it is moved clear of the obstacles
    (:func:`mpc.world.postures.clear_posture`), and the target is refused when no such posture
    is found. Default start: :func:`joint_space_problem`'s.
    """
    n = _robot(robot).nv
    if x0 is None:
        limits = {k: overrides[k] for k in ("u_max", "v_max", "q_min", "q_max") if k in overrides}
        x0 = joint_space_problem(robot, "tracking", **limits).x0
    x0 = np.asarray(x0, dtype=np.float64)
    model, rest = _split_limits(robot, _urdf_limits(robot), dict(overrides))
    objective = FrameTask(robot, frame, position, rotation).with_torque_scale(model.u_max)
    ik = frame_inverse_kinematics(robot, objective.position, objective.rotation, frame=objective.frame,
                                  q_init=x0[:n], q_min=model.q_min, q_max=model.q_max)
    if not ik.success:
        raise ProblemError(f"the target {objective.position.tolist()} m is out of reach of {robot.name}'s frame "
                           f"'{objective.frame}' inside its joint limits (closest configuration: {ik.error:.3g} away)")
    q_f = ik.q
    if rest.get("collision") is not None:
        rest["collision"].check(x0[:n], 0.0, "x0")  # a start in collision is the error, before its posture
        clear = clear_posture(rest["collision"], ik.q, objective.frame, objective.position, objective.rotation,
                              q_min=model.q_min, q_max=model.q_max, starts=[x0[:n]], relative_to=x0[:n])
        if not clear.success:
            raise ProblemError(f"no posture of {robot.name} found that reaches the target {objective.position.tolist()} "
                               f"m clear of the obstacles: at the nearest, {contact_phrase(clear.pair, clear.min_distance)}"
                               f" (the primitives, margin {rest['collision'].margin:g} m); move the target or the "
                               "obstacle")
        q_f = clear.q
    xf = _short_way(robot, x0, np.concatenate([q_f, np.zeros(n)]))
    settings = dict(horizon=_rest_to_rest_horizon(model, x0, xf), steps=40, integrator="rk4", terminal="task",
                    u_ref="hold")
    settings.update(rest)
    return _with_stiffness_substeps(OptimalControlProblem(model=model, x0=x0, xf=xf, objective=objective, **settings),
                                    rest)


def mpc_steps(horizon: Any, sampling: Any, overrides: dict[str, Any] | None = None) -> tuple[float, float, int]:
    """(horizon T (s), sampling Δt (s), steps N = T / Δt) of an MPC preset, checked: T and Δt
    positive, T a whole number of Δt (otherwise the controller would run every T / N s, not
    every Δt), and no ``steps`` among the preset's ``overrides`` (N follows from T and Δt)."""
    if overrides and "steps" in overrides:
        raise ProblemError(f"an MPC preset takes horizon (s) and sampling (s), not steps={overrides['steps']!r}: "
                           "steps = horizon / sampling")
    horizon = as_positive(horizon, "horizon (s)", error=ProblemError)
    sampling = as_positive(sampling, "sampling (s)", error=ProblemError)
    steps = as_periods(horizon, sampling, "horizon", error=ProblemError)
    return horizon, sampling, steps


def seed_mpc_problem(robot: Robot, *, horizon: float = 1.0, sampling: float = 0.1, seed_settings: bool = False,
                     **overrides: Any) -> OptimalControlProblem:
    """The MPC of seed 001 §4: LQR stage cost, prediction ``horizon`` s sampled every ``sampling`` s
    (N = horizon / sampling, a whole number).

    ``seed_settings=True``: Q = I, R = I (u in N m) and β ‖x_N − x_f‖² with β = 1e4, as the
    seed states it. Default: Bryson-scaled R = I / u_max² (torques relative to their
    bound) and the Riccati terminal cost of the linearisation at x_f.
    """
    _robot(robot)
    horizon, sampling, steps = mpc_steps(horizon, sampling, overrides)
    model, rest = _split_limits(robot, dict(u_max=SEED_U_MAX, v_max=SEED_V_MAX), dict(overrides))
    common = dict(x0=SEED_X0, xf=SEED_XF, horizon=horizon, steps=steps, integrator="rk4", terminal="cost")
    common.update(rest)
    if seed_settings:
        return OptimalControlProblem(model=model, objective=LQR(), terminal_weight=1e4, **common)
    n = robot.nv
    pb = _with_stiffness_substeps(OptimalControlProblem(model=model, objective=LQR(Q=np.eye(2 * n),
                                                                                  R=np.eye(n) / SEED_U_MAX**2),
                                                        terminal_weight=1.0, **common), rest)
    return pb.with_(terminal_weight=riccati_terminal_weight(pb))


def joint_space_mpc_problem(robot: Robot, *, horizon: float = 1.0, sampling: float = 0.05,
                            **overrides: Any) -> OptimalControlProblem:
    """Joint-space rest-to-rest MPC for any fixed-base robot with its URDF limits, prediction
    ``horizon`` s sampled every ``sampling`` s (N = horizon / sampling, a whole number).

    :func:`joint_space_problem` (motion and bounds) with the default MPC cost of
    :func:`seed_mpc_problem`: Q = I, Bryson-scaled R = diag(1/u_max²) on u − u_ref with
    u_ref the torque holding the target (gravity), so that a set point is reached
    exactly, and the Riccati terminal cost of the linearisation at x_f.
    """
    _robot(robot)
    horizon, sampling, steps = mpc_steps(horizon, sampling, overrides)
    n = robot.nv
    u_max = as_per_component(overrides.get("u_max", robot.model.effortLimit), n, "u_max", error=ProblemError)
    if not np.all(np.isfinite(u_max)) or np.any(u_max <= 0):
        raise ProblemError(f"u_max must be positive and finite for every input, got {u_max}")
    obj = LQR(Q=np.eye(2 * n), R=np.diag(1.0 / np.broadcast_to(u_max, (n,)) ** 2))
    # The torque cost is on u − g(q_f): holding the target against gravity costs nothing.
    # Substeps from the stiffness (joint_space_problem): a prediction whose RK4 step leaves
    # its stability region diverges, however the closed loop corrects it.
    settings = dict(horizon=horizon, steps=steps, integrator="rk4", terminal="cost",
                    terminal_weight=1.0, u_ref="hold")
    settings.update(overrides)
    pb = joint_space_problem(robot, obj, **settings)
    return pb.with_(terminal_weight=riccati_terminal_weight(pb))


def reach_mpc_problem(robot: Robot, position: Any, rotation: Any = None, *, frame: str | None = None,
                      horizon: float = 0.5, sampling: float = 0.05, **overrides: Any) -> OptimalControlProblem:
    """The receding-horizon MPC of :func:`reach_problem`: move a frame (default: the end
    effector) to ``position`` (m) [and ``rotation``], prediction ``horizon`` s sampled every
    ``sampling`` s (N = horizon / sampling, a whole number).

    A receding horizon cannot end on the task: the task residual is in the terminal cost
    (terminal='cost', weight 1) instead of the constraint terminal='task'.
    """
    if position is None:
        raise ProblemError("the reach problem needs a target position (pinmpc: --position \"X Y Z\", in m)")
    horizon, sampling, steps = mpc_steps(horizon, sampling, overrides)
    settings = dict(horizon=horizon, steps=steps, terminal="cost", terminal_weight=1.0)
    settings.update(overrides)
    return reach_problem(robot, position, rotation, frame=frame, **settings)


def circle_problem(robot: Robot, *, radius: float = 0.1, period: float = 4.0, duration: float | None = None,
                   horizon: float = 0.5, sampling: float = 0.05, frame: str | None = None,
                   x0: np.ndarray | None = None, check: bool = True,
                   **overrides: Any) -> tuple[OptimalControlProblem, Any]:
    """An MPC that makes a frame (default: the end effector) follow a horizontal circle of
    ``radius`` (m) in ``period`` (s), starting where the frame is at x0 (default:
    :func:`joint_space_problem`'s start, at rest): (the prediction problem, the reference
    :class:`~mpc.formulation.references.ReferenceTrajectory` for ``duration`` s, default one period).

    The prediction problem (``horizon`` s sampled every ``sampling`` s, N = horizon /
    sampling, a whole number) is a :class:`~mpc.formulation.tasks.FrameTask` with its task
    residual in the terminal cost, posture x0 (small weight, it keeps a redundant arm's null
    space put), torques relative to the posture's holding torque.
    """
    n = _robot(robot).nv
    horizon, sampling, steps = mpc_steps(horizon, sampling, overrides)
    if x0 is None:
        limits = {k: overrides[k] for k in ("u_max", "v_max", "q_min", "q_max") if k in overrides}
        x0 = joint_space_problem(robot, "tracking", **limits).x0
    x0 = np.asarray(x0, dtype=np.float64)
    start, _ = frame_placement(robot, x0[:n], frame)
    model, rest = _split_limits(robot, _urdf_limits(robot), dict(overrides))
    objective = FrameTask(robot, frame, start).with_torque_scale(model.u_max)
    settings = dict(horizon=horizon, steps=steps, integrator="rk4", terminal="cost", terminal_weight=1.0,
                    u_ref="hold")
    settings.update(rest)
    at_rest = np.concatenate([x0[:n], np.zeros(n)])
    problem = _with_stiffness_substeps(OptimalControlProblem(model=model, x0=x0, xf=at_rest, objective=objective,
                                                             **settings), rest)
    reference = circle_trajectory(problem, start, radius, period, period if duration is None else duration)
    if check:
        check_problem(problem, reference, "the circle")
    return problem, reference
