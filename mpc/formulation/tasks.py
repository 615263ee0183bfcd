r"""Cartesian tasks: a frame's position and orientation as costs and terminal constraints.

A :class:`FrameTask` is a least-squares objective on the placement of one frame of a robot,
computed by Pinocchio's forward kinematics through the CasADi bridge
(:meth:`toolkit.symbolic.SymbolicDynamics.frame_placement`), plus a joint-space
regulariser:

.. math::
    \ell = w_p \|p(q) - p^\text{ref}\|^2 + w_R \|R(q) - R^\text{ref}\|_F^2
         + \delta x^\top Q\, \delta x + \delta u^\top R_u\, \delta u

with δx = x − x_ref (a posture and zero velocity), δu = u − u_ref. Its task reference
y_ref = (p_ref, vec R_ref) (3 or 12 numbers per node) is a run-time parameter like every
reference (:mod:`mpc.formulation.references`): a moving Cartesian target (a circle) is a
:class:`~mpc.formulation.references.ReferenceTrajectory` of task references. ‖R − R_ref‖²_F = 4 (1 − cos θ) for
the rotation angle θ between them: smooth, and zero only at the target orientation.
With ``terminal='task'`` the problem ends exactly on the task (p(q_N) = p_ref,
[R(q_N) = R_ref,] v_N = 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from mpc.exceptions import ProblemError
from mpc.formulation.model import MAX_STATE_MAGNITUDE
from mpc.formulation.objectives import Objective, stage_reference
from mpc.formulation.references import ReferenceTrajectory
from toolkit.robot import Robot
from toolkit.validation import as_positive

__all__ = ["FrameTask", "circle_trajectory"]


def _weights(value: Any, n: int, name: str) -> np.ndarray:
    w = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)).copy()
    if not (np.all(np.isfinite(w)) and np.all(w >= 0)):
        raise ProblemError(f"{name} must be finite and >= 0, got {value}")
    return w


@dataclass(frozen=True, eq=False)
class FrameTask(Objective):
    """Steer a frame to a position (m) and optionally an orientation (rotation matrix).

    Attributes:
        robot: the robot whose frame it is.
        frame: frame name (default: the robot's end effector).
        position: target position (3,), m, in the world frame.
        rotation: target rotation (3, 3), or None for a position-only task.
        position_weight: w_p (1/m² per second of the integral).
        orientation_weight: w_R.
        posture_weight, velocity_weight: the diagonal of Q on q − q_ref and v − v_ref.
        torque_weight: R_u = torque_weight · I on u − u_ref (N⁻² m⁻²); None: 1 / u_max²
            per joint is applied by the presets (Bryson scaling).
        terminal_weight: weight of the task residual in the terminal cost (terminal='cost').
    """

    robot: Robot = field(repr=False, default=None)
    frame: str | None = None
    position: Any = None
    rotation: Any = None
    position_weight: float = 1e3
    orientation_weight: float = 1e2
    posture_weight: float = 1e-3
    velocity_weight: float = 1e-2
    torque_weight: Any = 1e-6
    terminal_weight: float = 1e4
    name = "frame"
    least_squares = True

    def __post_init__(self) -> None:
        if not isinstance(self.robot, Robot):
            raise ProblemError(f"FrameTask needs a toolkit.robot.Robot, got {type(self.robot).__name__}")
        try:
            fid = self.robot.frame_id(self.frame)
        except Exception as exc:  # RobotLoadError names the frame and lists the robot's frames
            raise ProblemError(str(exc)) from None
        object.__setattr__(self, "frame", self.robot.model.frames[fid].name)
        object.__setattr__(self, "_placement", self.robot.symbolic.frame_placement(fid))
        p = np.asarray(self.position, dtype=np.float64) if self.position is not None else None
        if p is None or p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ProblemError(f"the target position must be 3 finite numbers (m), got {self.position!r}")
        if np.max(np.abs(p)) > MAX_STATE_MAGNITUDE:  # its squares would overflow in the task's error
            raise ProblemError(f"the target position {p.tolist()} m is beyond any workspace (|p| <= "
                               f"{MAX_STATE_MAGNITUDE:g} m per axis)")
        object.__setattr__(self, "position", p)
        if self.rotation is not None:
            R = np.asarray(self.rotation, dtype=np.float64)
            if R.shape != (3, 3) or not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
                raise ProblemError(f"the target rotation must be a 3x3 rotation matrix, got {self.rotation!r}")
            object.__setattr__(self, "rotation", R)
        for name in ("position_weight", "orientation_weight", "posture_weight", "velocity_weight",
                     "terminal_weight"):
            _weights(getattr(self, name), 1, name)

    # -- the task -------------------------------------------------------------------
    @property
    def task_size(self) -> int:  # type: ignore[override]
        return 3 if self.rotation is None else 12

    def task_reference(self) -> np.ndarray:
        if self.rotation is None:
            return self.position.copy()
        return np.concatenate([self.position, self.rotation.reshape(-1, order="F")])

    def task_error(self, x: Any, task_ref: Any, nq: int) -> Any:
        """The unweighted task residual (p − p_ref [, vec(R − R_ref)]) at a state (CasADi)."""
        p, R = self._placement(x[:nq])
        e = p - task_ref[:3]
        if self.rotation is None:
            return e
        return ca.vertcat(e, ca.vec(R) - task_ref[3:12])

    def frame_position(self, q: np.ndarray) -> np.ndarray:
        """Numeric position (3,) of the frame at a configuration (m)."""
        return np.array(self._placement(np.asarray(q, dtype=np.float64))[0]).reshape(-1)

    # -- the objective ----------------------------------------------------------------
    def _scales(self, nx: int, nu: int, nq: int) -> tuple[np.ndarray, np.ndarray]:
        sq = np.concatenate([np.full(nq, np.sqrt(self.posture_weight)), np.full(nx - nq, np.sqrt(self.velocity_weight))])
        su = np.sqrt(_weights(self.torque_weight, nu, "torque_weight"))
        return sq, su

    def residual(self, x, u, ref, nq):
        ref = stage_reference(ref, u.shape[0])
        task = self.task_error(x, ref.task, nq)
        w = np.sqrt(self.position_weight) * np.ones(3)
        if self.rotation is not None:
            w = np.concatenate([w, np.sqrt(self.orientation_weight) * np.ones(9)])
        sq, su = self._scales(x.shape[0], u.shape[0], nq)
        return ca.vertcat(ca.DM(w) * task, ca.DM(sq) * (x - ref.x), ca.DM(su) * (u - ref.u))

    def stage_cost(self, x, u, ref, nq):
        return ca.sumsqr(self.residual(x, u, ref, nq))

    def terminal_residual(self, x: Any, ref: Any, nq: int) -> Any:
        """√w_N × the task residual: the task part of the terminal cost."""
        return float(np.sqrt(self.terminal_weight)) * self.task_error(x, ref.task, nq)

    def with_torque_scale(self, u_max: np.ndarray) -> "FrameTask":
        """A copy with R_u = diag(1/u_max²) (the torques relative to their bounds)."""
        from dataclasses import replace

        return replace(self, torque_weight=1.0 / np.asarray(u_max, dtype=np.float64) ** 2)


def circle_trajectory(problem: Any, start: Any, radius: float, period: float, duration: float,
                      normal: Any = (0.0, 0.0, 1.0)) -> Any:
    r"""Task references on a circle through ``start`` (m), sampled at the problem's Δt for
    ``duration`` s (plus one horizon): p(t) = c + ρ (cos ωt e₁ + sin ωt e₂), ω = 2π / period,
    c = start − ρ e₁, in the plane normal to ``normal``; the state and input references are
    the problem's (its posture, the torque holding it), the orientation (if the task has
    one) its target's."""
    obj = problem.objective
    if not isinstance(obj, FrameTask):
        raise ProblemError(f"a circle needs a FrameTask objective, got '{obj.name}'")
    radius = as_positive(radius, "radius (m)", error=ProblemError)
    period = as_positive(period, "period (s)", error=ProblemError)
    duration = as_positive(duration, "duration (s)", error=ProblemError)
    nrm = np.asarray(normal, dtype=np.float64).reshape(3)
    nrm = nrm / np.linalg.norm(nrm)
    e1 = np.cross(nrm, [1.0, 0.0, 0.0] if abs(nrm[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(nrm, e1)
    c = np.asarray(start, dtype=np.float64).reshape(3) - radius * e1
    dt = problem.dt
    t = np.arange(int(round(duration / dt)) + problem.steps + 1) * dt
    a = 2.0 * np.pi * t / period
    P = c + radius * (np.cos(a)[:, None] * e1 + np.sin(a)[:, None] * e2)
    task = P if obj.rotation is None else np.hstack([P, np.tile(obj.rotation.reshape(-1, order="F"), (len(t), 1))])
    ref = problem.reference()
    return ReferenceTrajectory(dt, np.tile(ref.x[0], (len(t), 1)), np.tile(ref.u[0], (len(t), 1)), task)
