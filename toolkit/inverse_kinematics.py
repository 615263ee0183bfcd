r"""Inverse kinematics of one frame: a configuration that puts it at a position (and orientation).

Damped least squares (Levenberg-Marquardt) on Pinocchio's forward kinematics, as in
Pinocchio's CLIK example: with the frame error e(q) (position p(q) − p*, and for an
orientation target the rotation error log₃(R*ᵀ R(q)) in the frame) and its Jacobian J,

.. math::  \Delta q = -J^\top (J J^\top + \lambda I)^{-1} e,\qquad
           q \leftarrow \mathrm{clip}(q \oplus \Delta q,\ q_\min,\ q_\max),

restarted from random configurations inside the limits when it stalls. A target that no
configuration inside the limits reaches is reported as such (:class:`IKResult`), not
returned as a solution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .exceptions import ParameterError
from .robot import Robot
from .validation import as_vector

__all__ = ["IKResult", "frame_inverse_kinematics"]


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
