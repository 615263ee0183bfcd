r"""Inverse kinematics of one frame: a configuration that puts it at a position (and orientation).

Damped least squares (Levenberg-Marquardt) on Pinocchio's forward kinematics, as in
Pinocchio's CLIK example: with the frame error e(q) (position p(q) − p*, and for an
orientation target the rotation error log₃(R*ᵀ R(q)) in the frame) and its Jacobian J,

.. math::  \Delta q = -J^\top (J J^\top + \lambda I)^{-1} e,\qquad
           q \leftarrow \mathrm{clip}(q \oplus \Delta q,\ q_\min,\ q_\max),

restarted from random configurations inside the limits when it stalls. A target that no
configuration inside the limits reaches is reported as such (:class:`IKResult`), not
returned as a solution.

:func:`frame_reach` bounds where and how fast a frame can go from the kinematic chain
alone: no configuration puts it farther than R = Σ_j ‖ᵖ⁽ʲ⁾t_j‖ (+ the prismatic strokes)
from the origin o₁ of the chain's first joint, ᵖ⁽ʲ⁾t_j the fixed offsets along the chain
(triangle inequality), and no joint velocity inside the limits moves it faster than
Σ_j v_max,j ρ_j, ρ_j the reach beyond joint j (a revolute joint moves the frame at |q̇_j|
times its distance to the axis; a prismatic one at |q̇_j|).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .exceptions import ParameterError
from .robot import Robot
from .validation import as_vector

__all__ = ["FrameReach", "IKResult", "frame_inverse_kinematics", "frame_reach"]


@dataclass
class IKResult:
    """q (nq,), the final error norm (m and rad, stacked), iterations, restarts, success."""

    q: np.ndarray
    error: float
    iterations: int
    restarts: int
    success: bool


def frame_inverse_kinematics(robot: Robot, position: np.ndarray, rotation: np.ndarray | None = None, *,
                             frame: str | int | None = None, q_init: np.ndarray | None = None,
                             q_min: np.ndarray | None = None, q_max: np.ndarray | None = None,
                             tol: float = 1e-10, max_iter: int = 300, restarts: int = 20, damping: float = 1e-8,
                             seed: int = 0) -> IKResult:
    """A configuration inside [q_min, q_max] (default: the URDF's limits) that puts ``frame``
    (default: the end effector) at ``position`` (m, world frame) [with ``rotation``]."""
    model, data = robot.model, robot.create_data()
    fid = robot.frame_id(frame)
    target_p = as_vector(position, 3, "target position (m)")
    target_R = None if rotation is None else np.asarray(rotation, dtype=np.float64)
    if target_R is not None and target_R.shape != (3, 3):
        raise ParameterError(f"target rotation must be a 3x3 matrix, got shape {target_R.shape}")
    lo = np.asarray(model.lowerPositionLimit if q_min is None else q_min, dtype=np.float64)
    hi = np.asarray(model.upperPositionLimit if q_max is None else q_max, dtype=np.float64)
    rng = np.random.default_rng(seed)
    q = robot.neutral() if q_init is None else as_vector(q_init, model.nq, "q_init")
    best: IKResult | None = None
    total = 0
    for attempt in range(restarts + 1):
        if attempt:
            q = robot.random_configuration(rng)
        q = np.clip(q, lo, hi)
        err = np.inf
        for it in range(max_iter):
            pin.framesForwardKinematics(model, data, q)
            oMf = data.oMf[fid]
            if target_R is None:
                e = oMf.translation - target_p
                J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            else:
                e = pin.log6(pin.SE3(target_R, target_p).actInv(oMf)).vector
                J = pin.Jlog6(pin.SE3(target_R, target_p).actInv(oMf)) @ pin.computeFrameJacobian(
                    model, data, q, fid, pin.LOCAL)
            err = float(np.linalg.norm(e))
            if err < tol:
                break
            dq = -J.T @ np.linalg.solve(J @ J.T + damping * np.eye(J.shape[0]), e)
            q = np.clip(pin.integrate(model, q, dq), lo, hi)
        total += it + 1
        result = IKResult(q.copy(), err, total, attempt, err < max(tol, 1e-7))
        if best is None or result.error < best.error:
            best = result
        if result.success:
            return result
    assert best is not None
    best.iterations, best.restarts = total, restarts
    return best


@dataclass(frozen=True)
class FrameReach:
    """Bounds on where and how fast a frame can go, from the kinematic chain alone.

    Attributes:
        origin: o₁, the origin of the first joint that moves the frame (m, world frame).
        radius: R, the largest distance from o₁ the frame reaches (m).
        first_joint: that joint's name.
        joints: the velocity indices of the joints that move the frame.
        lever: ρ_j per joint of ``joints`` (m; 1 for a prismatic joint: its velocity is the
            frame's).
    """

    origin: np.ndarray
    radius: float
    first_joint: str
    joints: np.ndarray
    lever: np.ndarray

    def max_speed(self, v_max: np.ndarray | None) -> float:
        """The largest frame speed Σ_j v_max,j ρ_j (m/s) the velocity limits allow (inf if unbounded)."""
        if v_max is None:
            return float("inf")
        return float(np.sum(np.asarray(v_max, dtype=np.float64)[self.joints] * self.lever))


def frame_reach(robot: Robot, frame: str | int | None = None) -> FrameReach:
    """The :class:`FrameReach` of a robot's frame (default: its end effector)."""
    model = robot.model
    fid = robot.frame_id(frame)
    jid = int(model.frames[fid].parentJoint)
    chain = [int(j) for j in model.supports[jid]][1:]  # the universe excluded
    if not chain:
        raise ParameterError(f"frame '{model.frames[fid].name}' of {robot.name} is fixed to the world: nothing moves it")
    # Offsets after joint j: the next joint's placement in j's frame, ..., the frame's in its joint's.
    offsets = [float(np.linalg.norm(model.jointPlacements[j].translation)) for j in chain[1:]]
    offsets.append(float(np.linalg.norm(model.frames[fid].placement.translation)))
    lo, hi = np.asarray(model.lowerPositionLimit), np.asarray(model.upperPositionLimit)
    prismatic = [bool(robot.prismatic[model.idx_vs[j]]) for j in chain]
    stroke = [float(max(abs(lo[model.idx_qs[j]]), abs(hi[model.idx_qs[j]]))) if p else 0.0
              for j, p in zip(chain, prismatic)]
    # ρ_j: everything beyond joint j (its own stroke too, for a prismatic joint).
    beyond = np.cumsum((np.array(offsets) + np.array(stroke))[::-1])[::-1]
    lever = np.array([1.0 if p else beyond[i] - stroke[i] for i, p in enumerate(prismatic)])
    return FrameReach(origin=np.array(model.jointPlacements[chain[0]].translation, dtype=np.float64),
                      radius=float(beyond[0]), first_joint=str(model.names[chain[0]]),
                      joints=np.array([model.idx_vs[j] for j in chain], dtype=np.int64), lever=lever)
