r"""Continuous (unbounded revolute) joints in their angle chart.

Pinocchio loads a URDF ``continuous`` joint as an unbounded revolute joint
(``JointModelRUBX/RUBY/RUBZ``, or ``JointModelRevoluteUnboundedUnaligned`` for another
axis) whose configuration is a point of the circle, q = (cos θ, sin θ): nq = 2, nv = 1.
pinmpc works in the joint-angle chart θ ∈ R instead: :func:`angle_chart_model` rebuilds
the model with each such joint replaced by the bounded revolute joint about the same axis
(``JointModelRX/RY/RZ`` or ``JointModelRevoluteUnaligned``) with infinite position limits,
keeping the joint order, names, placements, inertias, frames and every per-DoF vector
(effort, velocity and friction limits, damping, armature, rotor data). The map
θ ↦ (cos θ, sin θ) is the exponential of SO(2) from the neutral configuration (1, 0), so
the joint transform, motion subspace and hence M(q), RNEA, ABA and every frame placement
are those of the original model at q = integrate(q_neutral, θ); θ lives on the circle's
universal cover (θ and θ + 2π are the same posture). See docs/design.md, section
'Continuous joints'.

Units: rad for θ; the configuration on the circle is dimensionless.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import pinocchio as pin

from .exceptions import DimensionError, RobotLoadError

logger = logging.getLogger(__name__)

__all__ = ["CONTINUOUS_JOINT_TYPES", "angle_chart_model", "chart_configuration", "manifold_configuration",
           "manifold_nq", "non_vector_joints", "short_way"]

#: Unbounded revolute joints about a coordinate axis, and their bounded counterparts.
_AXIS_JOINTS = {"JointModelRUBX": pin.JointModelRX, "JointModelRUBY": pin.JointModelRY,
                "JointModelRUBZ": pin.JointModelRZ}
_UNALIGNED = "JointModelRevoluteUnboundedUnaligned"
#: Pinocchio joint types that :func:`angle_chart_model` replaces by their angle.
CONTINUOUS_JOINT_TYPES = frozenset({*_AXIS_JOINTS, _UNALIGNED})
#: Largest |‖(cos θ, sin θ)‖ − 1| accepted for a point of the circle.
CIRCLE_TOLERANCE = 1e-6


def _unaligned_axis(model: pin.Model, joint: int) -> np.ndarray:
    """Unit rotation axis of joint ``joint`` in its own frame: the angular part of its
    motion subspace, read from the LOCAL joint Jacobian (Python exposes no accessor)."""
    data = model.createData()
    pin.computeJointJacobians(model, data, pin.neutral(model))
    column = np.asarray(pin.getJointJacobian(model, data, joint, pin.ReferenceFrame.LOCAL))[:, model.idx_vs[joint]]
    axis = column[3:]
    return axis / np.linalg.norm(axis)


def _bounded(model: pin.Model, joint: int) -> Any:
    """The bounded revolute joint about the same axis as continuous joint ``joint``."""
    kind = model.joints[joint].shortname()
    if kind in _AXIS_JOINTS:
        return _AXIS_JOINTS[kind]()
    return pin.JointModelRevoluteUnaligned(_unaligned_axis(model, joint))


def angle_chart_model(model: pin.Model) -> tuple[pin.Model, tuple[str, ...]]:
    """``model`` with every continuous joint replaced by its angle (see the module doc).

    Returns:
        (chart model, names of the replaced joints); ``model`` itself and ``()`` when it
        has no continuous joint. The chart model has nq reduced by one per replaced joint
        and the same nv, joint indices, frames and per-DoF vectors; the replaced joints'
        position limits are ±inf; reference configurations are mapped to their angles.

    Raises:
        RobotLoadError: the model has mimic joints (their coupling is not rebuilt here).
    """
    replaced = [j for j in range(1, model.njoints) if model.joints[j].shortname() in CONTINUOUS_JOINT_TYPES]
    if not replaced:
        return model, ()
    names = tuple(model.names[j] for j in replaced)
    if len(model.mimicking_joints):
        raise RobotLoadError(f"model '{model.name}' has continuous joints ({', '.join(names)}) and mimic joints: "
                             "pinmpc cannot rebuild it in the angle chart")
    chart = pin.Model()
    chart.name = model.name
    for j in range(1, model.njoints):
        iq, nq, dof = model.idx_qs[j], model.nqs[j], slice(model.idx_vs[j], model.idx_vs[j] + model.nvs[j])
        if j in replaced:
            joint, q_lo, q_hi, margin = _bounded(model, j), np.array([-np.inf]), np.array([np.inf]), np.zeros(1)
        else:
            joint = model.joints[j]
            q_lo = np.asarray(model.lowerPositionLimit)[iq : iq + nq]
            q_hi = np.asarray(model.upperPositionLimit)[iq : iq + nq]
            margin = np.asarray(model.positionLimitMargin)[iq : iq + nq]
        added = chart.addJoint(
            model.parents[j], joint, model.jointPlacements[j], model.names[j],
            np.asarray(model.lowerEffortLimit)[dof], np.asarray(model.upperEffortLimit)[dof],
            np.asarray(model.lowerVelocityLimit)[dof], np.asarray(model.upperVelocityLimit)[dof],
            q_lo, q_hi, margin,
            np.asarray(model.lowerDryFrictionLimit)[dof], np.asarray(model.upperDryFrictionLimit)[dof],
            np.asarray(model.damping)[dof],
        )
        if added != j:  # the parents' indices below would point at the wrong joints
            raise RobotLoadError(f"model '{model.name}': joint '{model.names[j]}' came back at index {added}, not {j}")
        chart.appendBodyToJoint(j, model.inertias[j], pin.SE3.Identity())
    for frame in list(model.frames)[1:]:  # frame 0 is the universe, which pin.Model() has
        chart.addFrame(pin.Frame(frame), False)  # the joints' inertias already hold the links'
    # Per-DoF vectors share the v layout, so they copy whole (addJoint sets only some).
    for attr in ("armature", "rotorInertia", "rotorGearRatio", "lowerEffortLimit", "upperEffortLimit",
                 "lowerVelocityLimit", "upperVelocityLimit", "lowerDryFrictionLimit", "upperDryFrictionLimit",
                 "damping"):
        setattr(chart, attr, np.array(getattr(model, attr), dtype=np.float64))
    chart.gravity = pin.Motion(model.gravity)
    for key, q in dict(model.referenceConfigurations).items():
        chart.referenceConfigurations[key] = chart_configuration(chart, names, np.asarray(q))
    logger.info("model '%s': continuous joints %s loaded in their angle chart (revolute, no position limit)",
                model.name, ", ".join(names))
    return chart, names


def _continuous_ids(chart: pin.Model, continuous: tuple[str, ...]) -> set[int]:
    ids = set()
    for name in continuous:
        if not chart.existJointName(name):
            raise RobotLoadError(f"model '{chart.name}' has no joint '{name}' (listed as continuous)")
        ids.add(int(chart.getJointId(name)))
    return ids


def _layout(chart: pin.Model, continuous: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int, str]]]:
    """Index maps chart q → manifold q: (copied chart indices, their manifold indices,
    [(chart index θ, manifold index of cos θ, joint name)])."""
    ids = _continuous_ids(chart, continuous)
    src: list[int] = []
    dst: list[int] = []
    circles: list[tuple[int, int, str]] = []
    at = 0
    for j in range(1, chart.njoints):
        iq, nq = chart.idx_qs[j], chart.nqs[j]
        if j in ids:
            circles.append((iq, at, chart.names[j]))
            at += 2
        else:
            src += range(iq, iq + nq)
            dst += range(at, at + nq)
            at += nq
    return np.array(src, dtype=int), np.array(dst, dtype=int), circles


def manifold_nq(chart: pin.Model, continuous: tuple[str, ...]) -> int:
    """Size of the configuration on the manifold: the chart's nq plus one per continuous joint."""
    return chart.nq + len(_continuous_ids(chart, continuous))


def _rows(value: Any, ncols: int, name: str) -> tuple[np.ndarray, bool]:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim not in (1, 2) or arr.shape[-1] != ncols:
        raise DimensionError(f"{name} must have shape ({ncols},) or (N, {ncols}), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise DimensionError(f"{name} contains NaN or infinite values")
    return np.atleast_2d(arr), arr.ndim == 1


def manifold_configuration(chart: pin.Model, continuous: tuple[str, ...], theta: Any) -> np.ndarray:
    """The configuration of the original (circle) model: q = integrate(q_neutral, θ) for
    each continuous joint, i.e. (cos θ, sin θ); every other coordinate copied.

    Args:
        theta: chart configuration(s), (nq,) or (N, nq) of the chart model; rad.

    Returns:
        (nq_manifold,) or (N, nq_manifold).
    """
    rows, single = _rows(theta, chart.nq, "theta")
    src, dst, circles = _layout(chart, continuous)
    out = np.empty((rows.shape[0], chart.nq + len(circles)))
    out[:, dst] = rows[:, src]
    for iq, at, _ in circles:
        out[:, at], out[:, at + 1] = np.cos(rows[:, iq]), np.sin(rows[:, iq])
    return out[0] if single else out


def chart_configuration(chart: pin.Model, continuous: tuple[str, ...], q: Any,
                        reference: Any = None) -> np.ndarray:
    """The chart configuration θ of a configuration q on the manifold (inverse of
    :func:`manifold_configuration`): θ = difference(q_neutral, q) = atan2(sin θ, cos θ).

    The angle of a continuous joint is defined up to 2π. Without ``reference`` it is the
    principal value in (−π, π]; with ``reference`` (chart configuration, (nq,)) it is the
    lift nearest to the reference's angle, θ_ref + wrap(atan2(s, c) − θ_ref). For a
    trajectory (N rows) each row is unwrapped against the previous one (the first against
    ``reference`` if given), so the angles are continuous.

    Raises:
        DimensionError: wrong shape, NaN/inf, or a (cos, sin) pair off the unit circle.
    """
    src, dst, circles = _layout(chart, continuous)
    rows, single = _rows(q, chart.nq + len(circles), "q")
    ref = None if reference is None else _rows(reference, chart.nq, "reference")[0][0]
    out = np.empty((rows.shape[0], chart.nq))
    out[:, src] = rows[:, dst]
    for iq, at, name in circles:
        c, s = rows[:, at], rows[:, at + 1]
        radius = np.hypot(c, s)
        if np.any(np.abs(radius - 1.0) > CIRCLE_TOLERANCE):
            k = int(np.argmax(np.abs(radius - 1.0)))
            raise DimensionError(f"q[{at}:{at + 2}] of continuous joint '{name}' is (cos θ, sin θ) = ({c[k]:.6g}, "
                                 f"{s[k]:.6g}), off the unit circle (norm {radius[k]:.9g})")
        angle = np.arctan2(s, c)
        previous = None if ref is None else ref[iq]
        for k in range(angle.size):
            if previous is not None:  # nearest lift: previous + wrap(angle - previous) into [-π, π)
                angle[k] = previous + (angle[k] - previous + np.pi) % (2.0 * np.pi) - np.pi
            previous = angle[k]
        out[:, iq] = angle
    return out[0] if single else out


def short_way(chart: pin.Model, continuous: tuple[str, ...], target: Any, start: Any
              ) -> tuple[np.ndarray, list[tuple[str, float, float]]]:
    """``target`` with each continuous joint's angle moved by whole turns to the lift nearest
    ``start``'s: θ_f ← θ_0 + wrap(θ_f − θ_0), wrap into [−π, π), the same posture reached
    the short way (a continuous joint turns either way; its position limits are ±inf).

    Args:
        target, start: chart configurations (nq,), rad.

    Returns:
        (the target, [(joint name, angle given, angle taken)] for each joint it moved).
    """
    q = np.array(_rows(target, chart.nq, "target")[0][0])
    q0 = _rows(start, chart.nq, "start")[0][0]
    moved = []
    for j in sorted(_continuous_ids(chart, continuous)):
        i = chart.idx_qs[j]
        taken = q0[i] + (q[i] - q0[i] + np.pi) % (2.0 * np.pi) - np.pi
        if abs(taken - q[i]) > np.pi:  # at least one whole turn shorter
            moved.append((chart.names[j], float(q[i]), float(taken)))
            q[i] = taken
    return q, moved


def non_vector_joints(model: pin.Model) -> list[str]:
    """Each joint whose configuration is not a vector (nq_j != nv_j), described for an error
    message: ``"'root_joint' (JointModelFreeFlyer, nq 7, nv 6)"``."""
    return [f"'{model.names[j]}' ({model.joints[j].shortname()}, nq {model.nqs[j]}, nv {model.nvs[j]})"
            for j in range(1, model.njoints) if model.nqs[j] != model.nvs[j]]
