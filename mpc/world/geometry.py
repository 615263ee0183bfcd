r"""Signed distances between points or segments and spheres, capsules, cylinders, boxes and
half-spaces, written once for CasADi (symbolic) and for NumPy (numbers).

Every formula takes its arithmetic from an ``ops`` object, :data:`SYMBOLIC` (CasADi SX
expressions) or :data:`NUMERIC` (floats and (3,) arrays), so the distances the NLP sees and
the ones the numeric check computes are the same expressions. A robot primitive is a
sphere (a centre c and a radius) or a capsule (a segment [a, b] and a radius): its signed
distance to a shape is the distance of its centre point or segment minus its radius.

Smoothness, and where the formulas are exact or conservative (below the true distance):

- Norms are ‖v‖_η = √(v·v + η²) − η (η = :data:`NORM_REGULARISATION`): differentiable at
  v = 0 and at most η below ‖v‖.
- Point-segment and segment-segment distances use the exact closest points (clamped
  projections; for two segments Ericson's algorithm, *Real-Time Collision Detection*
  §5.1.9). The closest points are only piecewise smooth, but the distance itself is
  C¹ wherever they are unique (the squared distance is a strictly convex function of the
  two segment parameters for non-parallel segments, and Danskin's theorem gives the
  gradient at the minimiser, which is what differentiating the branches gives: in each
  branch the derivative along a free parameter vanishes, and a clamped one is constant).
  The Hessian jumps where a closest point changes between an end and the interior of a
  segment, which IPOPT tolerates; a smoothed clamp would instead move the points off the
  minimiser and over-estimate the distance (not conservative). Near-parallel segments
  (sin² of their angle below 1e-12) take the end of the first segment: exact for
  parallel segments, off by at most a ~1e-12 relative term near them.
- min and max of two numbers are replaced by conservative C¹ forms that equal them
  outside a band |x − y| < 2ε (ε: the caller's ``smoothing``, m):
  smin(x, y) = (x + y)/2 − g(u) with g(u) ≥ |u| (Huber: u²/(2ε) + ε/2 in the band), and
  smax(x, y) = (x + y)/2 + h(u) with h(u) ≤ |u| (3u²/(2ε) − u⁴/(2ε³) in the band),
  u = (x − y)/2: within ε/2 below min, 0.174 ε below max, and exact away from ties (a
  smooth form such as √(u² + ε²) would move every value, not just the ties).
- Point-box and point-cylinder signed distances are exact (C¹ outside the solid).
- A segment against a half-space is the smooth min of its two ends' heights (≤ ε/2 low).
- A segment against a box is the largest separation along the box's six face normals
  (the separating-axis bound): exact when the closest box feature is a face, below the
  distance near an edge or a corner (by up to a factor √2 or √3), and never above the
  signed distance, in contact or not, because the signed distance between convex sets
  is the largest separation over all directions.
- A segment against a cylinder is its distance to the cylinder's enclosing capsule (same
  axis and radius): exact along the side, below the distance near the flat ends.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["NORM_REGULARISATION", "NUMERIC", "SYMBOLIC", "norm", "point_box", "point_cylinder", "point_halfspace",
           "point_segment", "round_distance", "segment_box", "segment_cylinder", "segment_halfspace", "segment_segment",
           "smooth_max", "smooth_min"]

#: η of the regularised norm (m): its value at 0 is differentiable, and at most η low.
NORM_REGULARISATION = 1e-6
#: sin² of the angle between two segments below which they are treated as parallel.
_PARALLEL = 1e-12


class _CasADiOps:
    """Arithmetic on CasADi SX expressions."""

    sqrt = staticmethod(ca.sqrt)
    fabs = staticmethod(ca.fabs)
    fmin = staticmethod(ca.fmin)
    fmax = staticmethod(ca.fmax)
    dot = staticmethod(ca.dot)

    @staticmethod
    def select(condition: Any, if_true: Any, if_false: Any) -> Any:
        return ca.if_else(condition, if_true, if_false)

    @staticmethod
    def vector(*entries: Any) -> Any:
        return ca.vertcat(*entries)


class _NumPyOps:
    """Arithmetic on floats and (3,) float64 arrays."""

    sqrt = staticmethod(math.sqrt)
    fabs = staticmethod(np.abs)
    fmin = staticmethod(min)
    fmax = staticmethod(max)

    @staticmethod
    def dot(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.dot(a, b))

    @staticmethod
    def select(condition: Any, if_true: Any, if_false: Any) -> Any:
        return if_true if condition else if_false

    @staticmethod
    def vector(*entries: Any) -> np.ndarray:
        return np.array([float(e) for e in entries])


#: CasADi SX arithmetic (the NLP's expressions).
SYMBOLIC = _CasADiOps()
#: Floating-point arithmetic (the numeric check).
NUMERIC = _NumPyOps()


def norm(ops: Any, v: Any) -> Any:
    """‖v‖_η = √(v·v + η²) − η (m): smooth at 0, in [‖v‖ − η, ‖v‖]."""
    return ops.sqrt(ops.dot(v, v) + NORM_REGULARISATION**2) - NORM_REGULARISATION


def _above_abs(ops: Any, u: Any, eps: float) -> Any:
    """A C¹ function ≥ |u|, equal to it for |u| ≥ ε: u²/(2ε) + ε/2 inside the band (Huber)."""
    a = ops.fabs(u)
    return ops.select(a >= eps, a, u * u / (2 * eps) + 0.5 * eps)


def _below_abs(ops: Any, u: Any, eps: float) -> Any:
    """A C¹ function ≤ |u|, equal to it for |u| ≥ ε: 3u²/(2ε) − u⁴/(2ε³) inside the band
    (at most 0.174 ε below |u|, at |u| ≈ 0.37 ε)."""
    a = ops.fabs(u)
    u2 = u * u
    return ops.select(a >= eps, a, 1.5 * u2 / eps - 0.5 * u2 * u2 / eps**3)


def smooth_min(ops: Any, x: Any, y: Any, eps: float) -> Any:
    """A C¹ lower bound of min(x, y): equal to it when |x − y| ≥ 2ε, at most ε/2 below."""
    return 0.5 * (x + y) - _above_abs(ops, 0.5 * (x - y), eps)


def smooth_max(ops: Any, x: Any, y: Any, eps: float) -> Any:
    """A C¹ lower bound of max(x, y): equal to it when |x − y| ≥ 2ε, at most 0.174 ε below."""
    return 0.5 * (x + y) + _below_abs(ops, 0.5 * (x - y), eps)


def _clamp01(ops: Any, x: Any) -> Any:
    return ops.fmin(ops.fmax(x, 0.0), 1.0)


def point_segment(ops: Any, p: Any, a: Any, b: Any) -> Any:
    """Distance (m) from point ``p`` to the segment [a, b] (a ≠ b)."""
    d = b - a
    t = _clamp01(ops, ops.dot(p - a, d) / ops.dot(d, d))
    return norm(ops, p - a - t * d)


def segment_segment(ops: Any, p1: Any, q1: Any, p2: Any, q2: Any) -> Any:
    """Distance (m) between the segments [p1, q1] and [p2, q2] (neither of length 0), from
    their closest points p1 + s d1 and p2 + t d2 (Ericson's algorithm)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e = ops.dot(d1, d1), ops.dot(d2, d2)
    b, c, f = ops.dot(d1, d2), ops.dot(d1, r), ops.dot(d2, r)
    denom = ops.fmax(a * e - b * b, _PARALLEL * a * e)
    s = _clamp01(ops, (b * f - c * e) / denom)
    t_num = b * s + f  # t = t_num / e is the closest point of segment 2 to p1 + s d1
    below, above = t_num < 0, t_num > e
    s = ops.select(below, _clamp01(ops, -c / a), ops.select(above, _clamp01(ops, (b - c) / a), s))
    t = ops.select(below, 0.0, ops.select(above, 1.0, t_num / e))
    return norm(ops, r + s * d1 - t * d2)


def round_distance(ops: Any, first: tuple, first_radius: float, second: tuple, second_radius: float) -> Any:
    """Signed distance (m) between two round shapes, each a point (a 1-tuple: a ball) or a
    segment (a 2-tuple of ends: a capsule) with a radius (m); exact."""
    radii = first_radius + second_radius
    if len(first) == 1 and len(second) == 1:
        return norm(ops, first[0] - second[0]) - radii
    if len(first) == 1 or len(second) == 1:
        point, segment = (first, second) if len(first) == 1 else (second, first)
        return point_segment(ops, point[0], *segment) - radii
    return segment_segment(ops, *first, *second) - radii


def _in_frame(rotation: Any, center: Any, p: Any) -> Any:
    """p in the shape's frame: Rᵀ (p − c)."""
    return rotation.T @ (p - center)


def _box_like(ops: Any, excess: list) -> Any:
    """Signed distance from the excesses q_i = |p_i| − h_i over a box's (or a cylinder's
    radial and axial) half sizes: ‖max(q, 0)‖ + min(max_i q_i, 0)."""
    outside = norm(ops, ops.vector(*[ops.fmax(q, 0.0) for q in excess]))
    largest = excess[0]
    for q in excess[1:]:
        largest = ops.fmax(largest, q)
    return outside + ops.fmin(largest, 0.0)


def point_box(ops: Any, p: Any, center: Any, rotation: Any, half: np.ndarray) -> Any:
    """Signed distance (m) from ``p`` to a box of half sizes ``half`` (3,) at (center, rotation)."""
    local = _in_frame(rotation, center, p)
    return _box_like(ops, [ops.fabs(local[i]) - float(half[i]) for i in range(3)])


def point_cylinder(ops: Any, p: Any, center: Any, rotation: Any, radius: float, half_length: float) -> Any:
    """Signed distance (m) from ``p`` to a solid cylinder about its frame's z axis
    (``radius``, length 2 ``half_length``)."""
    local = _in_frame(rotation, center, p)
    rho = norm(ops, ops.vector(local[0], local[1]))
    return _box_like(ops, [rho - radius, ops.fabs(local[2]) - half_length])


def point_halfspace(ops: Any, p: Any, point: Any, normal: Any) -> Any:
    """Signed distance (m) from ``p`` to the half-space {x : n·(x − o) ≤ 0}, n a unit normal."""
    return ops.dot(normal, p - point)


def segment_halfspace(ops: Any, a: Any, b: Any, point: Any, normal: Any, eps: float) -> Any:
    """Lower bound (m, at most ``eps``/2 low) of the signed distance from [a, b] to a half-space."""
    return smooth_min(ops, ops.dot(normal, a - point), ops.dot(normal, b - point), eps)


def segment_box(ops: Any, a: Any, b: Any, center: Any, rotation: Any, half: np.ndarray, eps: float) -> Any:
    """Lower bound (m) of the signed distance from [a, b] to a box: the largest separation
    along the face normals ±e_i, min_s(±p_i(s)) − h_i, with smooth (lower) min and max."""
    la, lb = _in_frame(rotation, center, a), _in_frame(rotation, center, b)
    separations = []
    for i in range(3):
        h = float(half[i])
        separations.append(smooth_min(ops, la[i], lb[i], eps) - h)  # along +e_i
        separations.append(smooth_min(ops, -la[i], -lb[i], eps) - h)  # along -e_i
    while len(separations) > 1:  # a balanced tree: 3 levels of smooth max
        pairs = [smooth_max(ops, x, y, eps) for x, y in zip(separations[::2], separations[1::2])]
        separations = pairs + separations[len(pairs) * 2:]
    return separations[0]


def segment_cylinder(ops: Any, a: Any, b: Any, center: Any, rotation: Any, radius: float,
                     half_length: float) -> Any:
    """Lower bound (m) of the signed distance from [a, b] to a cylinder: the distance to its
    enclosing capsule (the same axis segment and radius)."""
    axis = rotation[:, 2] * half_length
    return segment_segment(ops, a, b, center - axis, center + axis) - radius
