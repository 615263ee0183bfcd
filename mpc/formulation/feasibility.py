r"""Whether a problem's motion is possible for its robot: checked before a closed loop starts.

Each check either passes or raises :class:`~mpc.exceptions.InfeasibleError` (a
:class:`~mpc.exceptions.ProblemError`) in one line naming the joint, the point or the
instant, the limit and by how much it is missed:

* **a rest state** (the start, a set point): inside the position and velocity bounds, and
  the torque that holds it at rest, u_h(q) with f((q, 0), u_h) = 0 (gravity compensation
  g(q) for a robot), within |u_i| ≤ u_max,i;
* **a Cartesian reference** (a frame task's positions p(t_k) over time, e.g. a circle):

  - every point within the frame's reach, ‖p − o₁‖ ≤ R = Σ_j ‖ᵖ⁽ʲ⁾t_j‖ (+ the prismatic
    strokes), o₁ the origin of the chain's first joint and ᵖ⁽ʲ⁾t_j the fixed offsets along
    the chain: no configuration reaches farther (triangle inequality);
  - the frame's speed within ‖ṗ‖ ≤ Σ_j v_max,j ρ_j, ρ_j the reach beyond joint j (a
    revolute joint moves the frame at |q̇_j| times its distance to the axis): no joint
    velocity inside the limits moves it faster, anywhere;
  - every point reached inside the joint limits by inverse kinematics continued from the
    start (:func:`toolkit.inverse_kinematics.frame_inverse_kinematics`, warm-started at the
    previous point's solution), and at each configuration q_k of that path:
    some joint velocity inside the limits gives the frame's velocity,
    s_v = min s s.t. J(q_k) q̇ = ṗ_k, |q̇_i| ≤ s v_max,i (a linear programme; s_v > 1 is
    refused), and some acceleration gives its acceleration within the torque limits,
    s_τ = min s s.t. J q̈ = p̈_k − J̇ q̇, |M(q_k) q̈ + h(q_k, q̇_k)|_i ≤ s u_max,i (RNEA's
    terms; q̇_k the path's velocity). A redundant arm has other paths than this one, which
    stays near the start's posture as the MPC's posture cost does; the refusal says so.
    A point reached only within the tolerance (at the edge of the workspace the joint limits
    leave, where J loses rank) is followed at that distance and its rates are not asked;
* **a joint-space reference** q(t) (q̇, q̈ given or by finite differences): positions and
  velocities inside their bounds and the inverse-dynamics torques (RNEA)
  τ = M(q) q̈ + h(q, q̇) within the torque limits, at every sample.

Units: SI (m, rad, s, N m).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from mpc.exceptions import InfeasibleError, ProblemError
from mpc.formulation.model import DynamicModel
from mpc.formulation.references import ReferenceTrajectory
from mpc.formulation.tasks import FrameTask
from toolkit.dynamics import inverse_dynamics, mass_matrix, nonlinear_effects
from toolkit.inverse_kinematics import frame_inverse_kinematics, frame_reach

__all__ = ["EXACT_TOLERANCE", "RATE_TOLERANCE", "REACH_TOLERANCE", "TOLERANCE", "check_joint_reference",
           "check_problem", "check_rest_state", "check_task_reference"]

#: Relative tolerance of every limit (a sample at 1 + TOLERANCE times a bound passes).
TOLERANCE = 1e-6
#: A point is reached when inverse kinematics puts the frame within this fraction of the
#: frame's reach radius R of it (1 cm for a 1 m arm): a circle that grazes the edge of the
#: workspace the joint limits leave is followed with an error of that size, not refused.
REACH_TOLERANCE = 1e-2
#: The frame's velocity and acceleration along a Cartesian reference need only be met up to
#: this fraction of their magnitudes: a path that grazes a singularity or the edge of the
#: workspace is followed with a small error (as an MPC does), not refused.
RATE_TOLERANCE = 0.1
#: A point inverse kinematics reaches within this fraction of the reach tolerance is reached
#: exactly; one farther (but within the tolerance) is on the edge of the workspace, where the
#: Jacobian loses rank and no finite joint velocity moves the frame outwards: its velocity
#: and torque programmes are not asked.
EXACT_TOLERANCE = 1e-3


def _names(model: DynamicModel) -> list[str]:
    robot = model.robot
    return robot.joint_names if robot is not None and len(robot.joint_names) == model.nq else [
        f"{i}" for i in range(model.nq)]


def _units(model: DynamicModel, kind: str) -> list[str]:
    """Per joint, the unit of a 'position', 'velocity' or 'input' (' rad', ' N m', ...; '' for
    a model that is not a robot's)."""
    robot = model.robot
    if robot is None or robot.nv != model.nq:
        return [""] * model.nq
    column = {"position": 0, "velocity": 1, "input": 2}[kind]
    return [(" m", " m/s", " N")[column] if p else (" rad", " rad/s", " N m")[column] for p in robot.prismatic]


def _worst(ratio: np.ndarray) -> int:
    return int(np.argmax(ratio))


def check_rest_state(model: DynamicModel, x: Any, what: str = "the start") -> None:
    """Refuse a rest state outside the position and velocity bounds, or one whose holding
    torque u_h(q) (gravity g(q) for a robot) exceeds the torque limits: InfeasibleError
    naming the joint, the torque and the limit."""
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    n, names = model.nq, _names(model)
    lo, hi = model.state_bounds()
    width = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    over = np.maximum(lo - x, x - hi) / np.maximum(width, 1e-12)
    if over.size and over.max() > TOLERANCE:
        i = _worst(over)
        kind, j = ("position", i) if i < n else ("velocity", i - n)
        bound = lo[i] if x[i] < lo[i] else hi[i]
        unit = _units(model, kind)[j]
        raise InfeasibleError(f"{what} has joint '{names[j]}' at {kind} {x[i]:.4g}{unit}, outside its bound "
                              f"{bound:.4g}{unit} (by {abs(x[i] - bound):.3g}{unit})")
    u = model.holding_control(x[:n])
    ratio = np.abs(u) / model.u_max
    if ratio.max() > 1.0 + TOLERANCE:
        i = _worst(ratio)
        unit = _units(model, "input")[i]
        raise InfeasibleError(f"holding {what} at rest takes {abs(u[i]):.4g}{unit} at joint '{names[i]}' against "
                              f"gravity, beyond its torque limit {model.u_max[i]:.4g}{unit} "
                              f"(by {abs(u[i]) - model.u_max[i]:.3g}{unit}; {ratio[i]:.2f}x)")


def check_joint_reference(model: DynamicModel, dt: float, q: Any, v: Any = None, a: Any = None,
                          what: str = "the reference") -> None:
    """Refuse a joint-space reference q(t_k) (K, n) sampled every ``dt`` s whose positions,
    velocities (``v``, else finite differences) or inverse-dynamics torques (RNEA with
    ``a``, else finite differences; a robot's model only) leave the model's bounds."""
    q = np.asarray(q, dtype=np.float64)
    n, names = model.nq, _names(model)
    if q.ndim != 2 or q.shape[1] != n:
        raise ProblemError(f"{what}: expected positions of shape (K, {n}), got {q.shape}")
    v = np.gradient(q, dt, axis=0) if v is None else np.asarray(v, dtype=np.float64)
    a = np.gradient(v, dt, axis=0) if a is None else np.asarray(a, dtype=np.float64)
    t = dt * np.arange(q.shape[0])
    for X, kind in ((q, "position"), (v, "velocity")):
        lo, hi = model.state_bounds()
        sl = slice(0, n) if kind == "position" else slice(n, 2 * n)
        lo, hi = lo[sl], hi[sl]
        over = np.maximum(lo - X, X - hi)
        if np.any(over > TOLERANCE * np.maximum(1.0, np.abs(np.where(np.isfinite(hi), hi, 1.0)))):
            k, i = np.unravel_index(int(np.argmax(over)), over.shape)
            bound = lo[i] if X[k, i] < lo[i] else hi[i]
            unit = _units(model, kind)[i]
            raise InfeasibleError(f"{what} takes joint '{names[i]}' to {kind} {X[k, i]:.4g}{unit} at t = {t[k]:.3g} s, "
                                  f"beyond its bound {bound:.4g}{unit} (by {over[k, i]:.3g}{unit})")
    robot = model.robot
    if robot is None:
        return
    tau = np.array([inverse_dynamics(robot, qk, vk, ak) for qk, vk, ak in zip(q, v, a)])
    ratio = np.abs(tau) / model.u_max
    if ratio.max() > 1.0 + TOLERANCE:
        k, i = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        unit = _units(model, "input")[i]
        raise InfeasibleError(f"{what} needs {abs(tau[k, i]):.4g}{unit} at joint '{names[i]}' at t = {t[k]:.3g} s "
                              f"(inverse dynamics), beyond its torque limit {model.u_max[i]:.4g}{unit} "
                              f"({ratio[k, i]:.2f}x)")


def _point(p: np.ndarray) -> str:
    return "(" + ", ".join(f"{c:.3g}" for c in p) + ") m"


def _scale_lp(J: np.ndarray, rhs: np.ndarray, slack: float, G: np.ndarray, g0: np.ndarray,
              limit: np.ndarray) -> tuple[float, np.ndarray]:
    """min s over (z, s) s.t. |J z − rhs| ≤ slack (per row), |G z + g0| ≤ s limit (the rows
    with a finite limit): (s*, z*); s* = inf if no z meets the first rows."""
    from scipy.optimize import linprog  # only here: SciPy's optimisers are slow to import

    rows = np.isfinite(limit)
    n = J.shape[1]
    c = np.zeros(n + 1)
    c[-1] = 1.0
    Gr, g0r, lr = G[rows], g0[rows], limit[rows]
    zero = np.zeros((J.shape[0], 1))
    A_ub = np.block([[Gr, -lr[:, None]], [-Gr, -lr[:, None]], [J, zero], [-J, zero]])
    b_ub = np.concatenate([-g0r, g0r, rhs + slack, slack - rhs])
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=[(None, None)] * n + [(0, None)], method="highs")
    if res.status != 0:
        return float("inf"), np.zeros(n)
    return float(res.x[-1]), res.x[:n]


def check_task_reference(model: DynamicModel, objective: FrameTask, reference: ReferenceTrajectory,
                         q_start: Any, what: str = "the reference") -> np.ndarray:
    """Refuse a Cartesian reference (the task positions of ``reference``, every
    ``reference.dt`` s) that the frame of ``objective`` cannot follow from ``q_start`` (see the
    module's docstring: reach, speed bound, inverse kinematics inside the joint limits, the
    velocity and torque programmes along it). Returns the inverse-kinematics path (K, n)."""
    robot = model.robot
    if robot is None:
        raise ProblemError(f"{what}: a frame task needs a robot's model, got '{model.name}'")
    P = np.asarray(reference.task, dtype=np.float64)[:, :3]
    dt = float(reference.dt)
    t = dt * np.arange(P.shape[0])
    frame = objective.frame
    reach = frame_reach(robot, frame)
    dist = np.linalg.norm(P - reach.origin, axis=1)
    k = int(np.argmax(dist))
    if dist[k] > reach.radius * (1.0 + REACH_TOLERANCE):
        raise InfeasibleError(f"{what} leaves the reach of {robot.name}'s frame '{frame}': its point {_point(P[k])} "
                              f"at t = {t[k]:.3g} s is {dist[k]:.3g} m from joint '{reach.first_joint}', which reaches "
                              f"{reach.radius:.3g} m at most ({dist[k] - reach.radius:.3g} m too far)")
    Pd = np.gradient(P, dt, axis=0) if len(P) > 1 else np.zeros_like(P)
    Pdd = np.gradient(Pd, dt, axis=0) if len(P) > 1 else np.zeros_like(P)
    speed = np.linalg.norm(Pd, axis=1)
    top = reach.max_speed(model.v_max)
    k = int(np.argmax(speed))
    if speed[k] > top * (1.0 + TOLERANCE):
        raise InfeasibleError(f"{what} moves {robot.name}'s frame '{frame}' at {speed[k]:.3g} m/s (t = {t[k]:.3g} s); "
                              f"its joint velocity limits allow {top:.3g} m/s at most anywhere "
                              f"({speed[k] / top:.2f}x too fast)")
    path = _TaskPath(model, objective, REACH_TOLERANCE * reach.radius, what)
    q = np.asarray(q_start, dtype=np.float64).reshape(-1)[: model.nq]
    out = []
    for k in range(len(P)):
        q, exact = path.reach(P[k], q, t[k])
        if exact:  # a point only grazed lies on the workspace's edge, where J loses rank: followed, not checked
            path.rates(q, Pd[k], Pdd[k], t[k])
        out.append(q)
    return np.array(out)


class _TaskPath:
    """The per-point checks of :func:`check_task_reference`: inverse kinematics, then the
    velocity and torque programmes at the configuration found."""

    def __init__(self, model: DynamicModel, objective: FrameTask, tolerance: float, what: str):
        self.model, self.objective, self.tolerance, self.what = model, objective, tolerance, what
        self.robot = robot = model.robot
        self.names = _names(model)
        self.data = robot.create_data()
        self.fid = robot.frame_id(objective.frame)
        self.rows = 3 if objective.rotation is None else 6
        n = model.nq
        self.v_max = np.full(n, np.inf) if model.v_max is None else np.asarray(model.v_max, dtype=np.float64)
        self.u_max = np.asarray(model.u_max, dtype=np.float64)

    def reach(self, p: np.ndarray, q: np.ndarray, t: float) -> tuple[np.ndarray, bool]:
        """The configuration inside the limits that puts the frame at p, from q (restarts
        only where that fails), and whether it puts it there exactly (within
        :data:`EXACT_TOLERANCE` of the tolerance) rather than at the edge of the workspace;
        refused if none comes within the tolerance."""
        model, obj = self.model, self.objective
        ik = frame_inverse_kinematics(self.robot, p, obj.rotation, frame=obj.frame, q_init=q, q_min=model.q_min,
                                      q_max=model.q_max, restarts=0)
        if ik.error > self.tolerance:
            ik = frame_inverse_kinematics(self.robot, p, obj.rotation, frame=obj.frame, q_init=q, q_min=model.q_min,
                                          q_max=model.q_max)
        if ik.error > self.tolerance:
            raise InfeasibleError(f"{self.what}'s point {_point(p)} at t = {t:.3g} s is out of reach of "
                                  f"{self.robot.name}'s frame '{obj.frame}' inside its joint limits (closest "
                                  f"configuration {ik.error:.3g} away)")
        return ik.q, ik.error <= EXACT_TOLERANCE * self.tolerance

    def rates(self, q: np.ndarray, pd: np.ndarray, pdd: np.ndarray, t: float) -> None:
        """Refuse q if no joint velocity inside the limits gives the frame's velocity pd, or
        no acceleration within the torque limits its acceleration pdd (each up to
        :data:`RATE_TOLERANCE` of its magnitude)."""
        robot, pm, data, n = self.robot, self.robot.model, self.data, self.model.nq
        J = pin.computeFrameJacobian(pm, data, q, self.fid, pin.LOCAL_WORLD_ALIGNED)[: self.rows]
        target_v = np.zeros(self.rows)
        target_v[:3] = pd
        qd = np.linalg.lstsq(J, target_v, rcond=None)[0]  # the least-norm joint velocity
        if np.any(np.abs(qd) > self.v_max * (1.0 + TOLERANCE)):
            s, qd = _scale_lp(J, target_v, RATE_TOLERANCE * float(np.linalg.norm(pd)), np.eye(n), np.zeros(n),
                              self.v_max)
            if s > 1.0 + TOLERANCE:
                i = _worst(np.where(np.isfinite(self.v_max), np.abs(qd) / self.v_max, 0.0))
                unit = _units(self.model, "velocity")[i]
                raise InfeasibleError(f"{self.what} needs {s:.2f}x {robot.name}'s joint velocity limits at "
                                      f"t = {t:.3g} s "
                                      f"(joint '{self.names[i]}': {abs(qd[i]):.3g}{unit} for a limit of "
                                      f"{self.v_max[i]:.3g}{unit}), at the configurations inverse kinematics finds "
                                      "from the start")
        pin.forwardKinematics(pm, data, q, qd, np.zeros(n))
        drift = pin.getFrameClassicalAcceleration(pm, data, self.fid, pin.LOCAL_WORLD_ALIGNED)  # J̇ q̇ (+ ω × v)
        target_a = np.zeros(self.rows)
        target_a[:3] = pdd - drift.linear
        if self.rows == 6:
            target_a[3:] = -drift.angular
        M, h = mass_matrix(robot, q), nonlinear_effects(robot, q, qd)
        s, acc = _scale_lp(J, target_a, RATE_TOLERANCE * float(np.linalg.norm(pdd)), M, h, self.u_max)
        if s > 1.0 + TOLERANCE:
            tau = M @ acc + h
            i = _worst(np.abs(tau) / self.u_max)
            unit = _units(self.model, "input")[i]
            raise InfeasibleError(f"{self.what} needs {s:.2f}x {robot.name}'s torque limits at t = {t:.3g} s (joint "
                                  f"'{self.names[i]}': {abs(tau[i]):.4g}{unit} for a limit of "
                                  f"{self.u_max[i]:.4g}{unit}, "
                                  "inverse dynamics), at the configurations inverse kinematics finds from the start")


def check_problem(problem: Any, reference: ReferenceTrajectory | None = None, what: str | None = None) -> None:
    """Refuse a problem (and the reference it is to track) its robot cannot carry out:
    its start (:func:`check_rest_state`; a start in motion only against the bounds), its set
    point unless a Cartesian reference replaces it, and a frame task's reference
    (:func:`check_task_reference`) or a joint-space one (:func:`check_joint_reference`)."""
    model = problem.model
    check_rest_state(model, problem.x0 if not np.any(problem.x0[model.nq:]) else
                     np.concatenate([problem.x0[: model.nq], np.zeros(model.nq)]), "the start")
    objective = problem.objective
    cartesian = isinstance(objective, FrameTask)
    if reference is None:
        if problem.xf is not None and not cartesian:
            check_rest_state(model, problem.xf, "the target")
        elif problem.xf is not None and problem.terminal == "task":
            check_rest_state(model, problem.xf, "the target posture")
        return
    name = what or "the reference"
    if cartesian and reference.task.shape[1] >= 3:
        check_task_reference(model, objective, reference, problem.x0[: model.nq], name)
    else:
        check_joint_reference(model, float(reference.dt), reference.x[:, : model.nq], reference.x[:, model.nq:],
                              what=name)
