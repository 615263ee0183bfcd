r"""The signed distances of a robot's collision primitives, to each other and to a scene's
obstacles, as one CasADi Function d(q, p) with its Jacobian, and the same on numbers.

For a :class:`~mpc.world.collision_model.CollisionModel` and a
:class:`~mpc.world.scene.Scene`, :class:`CollisionDistances` lists the pairs

- ``self``: every primitive of the first link with every primitive of the second, for each
  of the model's self-collision link pairs;
- ``obstacle``: every primitive of a link that some joint moves with every obstacle (a
  link fixed to the world keeps its distance whatever q: such pairs are left out and named
  in :attr:`CollisionDistances.fixed_links`),

and builds d(q, p) (m, one entry per pair; negative: the primitives overlap by that much)
from the bridge's symbolic frame placements (:meth:`toolkit.symbolic.SymbolicDynamics.frame_placement`)
and the formulas of :mod:`mpc.world.geometry`. p holds the obstacles' poses
(:meth:`~mpc.world.scene.Scene.parameters`: 12 numbers each), a run-time parameter, so a
moved obstacle or a moving one never needs a new function. Each distance is at most the
distance between the geometry the primitives cover (exact for spheres and capsules,
conservative lower bounds for a capsule against a box, a cylinder or a half-space; see
:mod:`mpc.world.geometry` for the smoothness of each).

:meth:`CollisionDistances.numeric` evaluates the same formulas on Pinocchio's numeric frame
placements, independently of the bridge.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from mpc.exceptions import ProblemError
from mpc.world import geometry as geo
from mpc.world.collision_model import CollisionModel, Primitive, primitive_distance
from mpc.world.scene import POSE_SIZE, Box, Capsule, Cylinder, HalfSpace, Obstacle, Scene, Sphere
from toolkit.validation import as_nonnegative, as_vector

__all__ = ["DEFAULT_SMOOTHING", "CollisionDistances", "DistancePair", "obstacle_distance", "obstacle_lower_bound",
           "primitive_reach"]

#: ε (m) of the smooth min and max: how far below the exact value a smoothed distance may be.
DEFAULT_SMOOTHING = 1e-3


@dataclass(frozen=True)
class DistancePair:
    """One entry of d(q, p): ``kind`` is ``self`` (two primitives, by name) or ``obstacle``
    (a primitive and an obstacle); ``first_link`` and ``second_link`` are the links (the
    obstacle's name for an obstacle pair)."""

    kind: str
    first: str
    second: str
    first_link: str
    second_link: str

    def __str__(self) -> str:
        return f"{self.first}-{self.second}"


def _pose(ops: Any, p: Any, index: int) -> tuple[Any, Any]:
    """The position (3,) and rotation (3, 3) of obstacle ``index`` in the parameters."""
    k = POSE_SIZE * index
    if ops is geo.SYMBOLIC:
        return p[k:k + 3], ca.reshape(p[k + 3:k + 12], 3, 3)
    return p[k:k + 3], p[k + 3:k + 12].reshape(3, 3, order="F")


def obstacle_distance(ops: Any, primitive: Primitive, world: tuple, obstacle: Obstacle, position: Any, rotation: Any,
                      smoothing: float) -> Any:
    """Signed distance (m) from a robot primitive (its world points, :meth:`LinkSphere.world`)
    to an obstacle at (position, rotation); exact or a conservative lower bound
    (:mod:`mpc.world.geometry`)."""
    r = primitive.radius
    if isinstance(obstacle, Sphere):
        return geo.round_distance(ops, world, r, (position,), obstacle.radius)
    if isinstance(obstacle, Capsule):
        axis = rotation[:, 2] * (0.5 * obstacle.length)
        return geo.round_distance(ops, world, r, (position - axis, position + axis), obstacle.radius)
    sphere = primitive.kind == "sphere"
    if isinstance(obstacle, Box):
        half = obstacle.half_size
        return (geo.point_box(ops, world[0], position, rotation, half) if sphere
                else geo.segment_box(ops, *world, position, rotation, half, smoothing)) - r
    if isinstance(obstacle, Cylinder):
        h = 0.5 * obstacle.length
        return (geo.point_cylinder(ops, world[0], position, rotation, obstacle.radius, h) if sphere
                else geo.segment_cylinder(ops, *world, position, rotation, obstacle.radius, h)) - r
    if isinstance(obstacle, HalfSpace):
        normal = rotation[:, 2]
        return (geo.point_halfspace(ops, world[0], position, normal) if sphere
                else geo.segment_halfspace(ops, *world, position, normal, smoothing)) - r
    raise ProblemError(f"obstacle '{obstacle.name}': no distance to a {type(obstacle).__name__}")


_REVOLUTE = ("JointModelR",)  # RX, RY, RZ, RevoluteUnaligned, RUBX…: rotations about the joint's origin


def primitive_reach(model: CollisionModel) -> list[tuple[np.ndarray, float] | None]:
    """Per primitive, a ball (centre (3,), radius, m) holding its centre or segment ends at
    every q, or None (fixed to the world, or a joint on its chain that is not revolute).

    The centre is the origin of the first moving joint of the primitive's chain, fixed in the
    world since only rotations about it follow; each further revolute joint keeps its origin
    at a fixed distance from the previous one's, so the triangle inequality bounds the
    distance of any point on the link by the sum of those lengths and the point's own
    distance from its joint (joint limits ignored: larger, never smaller)."""
    robot = model.robot.model
    data = robot.createData()
    pin.forwardKinematics(robot, data, pin.neutral(robot))
    out: list[tuple[np.ndarray, float] | None] = []
    for prim in model.primitives:
        frame = robot.frames[robot.getFrameId(prim.link)]
        chain, j = [], int(frame.parentJoint)
        while j != 0:
            chain.append(j)
            j = int(robot.parents[j])
        if not chain or not all(robot.joints[j].shortname().startswith(_REVOLUTE) for j in chain):
            out.append(None)
            continue
        points = [prim.center] if prim.kind == "sphere" else [prim.a, prim.b]
        local = max(float(np.linalg.norm(frame.placement.act(np.asarray(x)))) for x in points)
        lengths = sum(float(np.linalg.norm(robot.jointPlacements[j].translation)) for j in chain[:-1])
        out.append((np.array(data.oMi[chain[-1]].translation), local + lengths))
    return out


def obstacle_lower_bound(obstacle: Obstacle, center: np.ndarray, reach: float, radius: float,
                         smoothing: float) -> float:
    """A lower bound (m) of :func:`obstacle_distance` for a primitive of ``radius`` whose
    points stay within ``reach`` of ``center`` (m), the obstacle at its pose at t = 0: the
    formulas' own shortfalls (smoothing, the norm's regularisation) are taken off, and a box's
    separating-axis bound is bounded by its largest axis separation."""
    position, rotation = obstacle.position, obstacle.rotation
    slack = 2.0 * smoothing + 2.0 * geo.NORM_REGULARISATION
    if isinstance(obstacle, Sphere):
        gap = np.linalg.norm(center - position) - obstacle.radius
    elif isinstance(obstacle, (Capsule, Cylinder)):
        axis = rotation[:, 2] * (0.5 * obstacle.length)
        gap = geo.point_segment(geo.NUMERIC, center, position - axis, position + axis) - obstacle.radius
    elif isinstance(obstacle, Box):
        local = np.abs(rotation.T @ (center - position)) - obstacle.half_size
        gap = float(np.max(local))  # every separation along ±e_i is at least this, less the reach
    elif isinstance(obstacle, HalfSpace):
        gap = float(rotation[:, 2] @ (center - position))
    else:
        return -np.inf
    return float(gap) - reach - radius - slack


class CollisionDistances:
    """d(q, p): the signed distances of a collision model's pairs, to each other and to a scene.

    Args:
        model: the robot's collision model.
        scene: the obstacles (None: self-collision only).
        self_collision: include the model's self-collision pairs.
        smoothing: ε (m) of the smooth min and max (:mod:`mpc.world.geometry`).
        prune_beyond: leave out the obstacle pairs that can never come closer than this (m)
            by the primitive's reach (:func:`primitive_reach`, :func:`obstacle_lower_bound`),
            for a static obstacle at its scene's pose (None: keep every pair). Such a pair's
            row would only cost time: its bound can never be active. A pose given at run time
            instead of the scene's is then not covered.

    Attributes:
        pairs: one :class:`DistancePair` per entry of d.
        function: ``collision_distances(q[nq], p[parameter_size]) -> d[size]`` (CasADi SX).
        jacobian: ``collision_distances_jacobian(q, p) -> (d, dd_dq[size x nq])``.
        fixed_links: links left out of the obstacle pairs (no joint moves them).
        pruned: the obstacle pairs left out by ``prune_beyond``.
    """

    def __init__(self, model: CollisionModel, scene: Scene | None = None, *, self_collision: bool = True,
                 smoothing: float = DEFAULT_SMOOTHING, prune_beyond: float | None = None):
        if not isinstance(model, CollisionModel):
            raise ProblemError(f"model must be a CollisionModel, got {type(model).__name__}")
        scene = Scene() if scene is None else scene
        if not isinstance(scene, Scene):
            raise ProblemError(f"scene must be a Scene, got {type(scene).__name__}")
        self.model, self.scene = model, scene
        self.smoothing = as_nonnegative(smoothing, "smoothing (m)", error=ProblemError)
        robot = model.robot
        self.nq = robot.nq
        prims = model.primitives
        self._frames = [robot.frame_id(p.link) for p in prims]
        pairs: list[DistancePair] = []
        self._self: list[tuple[int, int]] = []
        if self_collision:
            for first, second in model.self_pairs:
                for i in (k for k, p in enumerate(prims) if p.link == first):
                    for j in (k for k, p in enumerate(prims) if p.link == second):
                        self._self.append((i, j))
                        pairs.append(DistancePair("self", model.primitive_name(i), model.primitive_name(j), first,
                                                  second))
        moving = set(model.moving_links())
        self.fixed_links = tuple(link for link in model.links if link not in moving)
        self._obstacle: list[tuple[int, int]] = []
        reach = primitive_reach(model) if prune_beyond is not None else [None] * len(prims)
        pruned: list[DistancePair] = []
        for k, obstacle in enumerate(scene.obstacles):
            for i, p in enumerate(prims):
                if p.link in moving:
                    pair = DistancePair("obstacle", model.primitive_name(i), obstacle.name, p.link, obstacle.name)
                    if reach[i] is not None and not obstacle.moving and obstacle_lower_bound(
                            obstacle, *reach[i], p.radius, self.smoothing) > prune_beyond:
                        pruned.append(pair)
                        continue
                    self._obstacle.append((i, k))
                    pairs.append(pair)
        self.pruned = tuple(pruned)
        self.pairs = tuple(pairs)
        q = ca.SX.sym("q", self.nq)
        p = ca.SX.sym("p", self.parameter_size)
        d = self._distances(geo.SYMBOLIC, self._symbolic_world(q), p)
        self.function = ca.Function("collision_distances", [q, p], [d], ["q", "p"], ["d"])
        self.jacobian = ca.Function("collision_distances_jacobian", [q, p], [d, ca.jacobian(d, q)], ["q", "p"],
                                    ["d", "dd_dq"])
        self._data = robot.model.createData()

    # -- sizes ---------------------------------------------------------------------------
    @property
    def size(self) -> int:
        """Number of pairs (entries of d)."""
        return len(self.pairs)

    @property
    def parameter_size(self) -> int:
        """Size of p: the scene's pose parameters."""
        return self.scene.parameter_size

    def parameters(self, t: float = 0.0) -> np.ndarray:
        """The scene's pose parameters at time ``t`` (s)."""
        return self.scene.parameters(t)

    # -- the distances ---------------------------------------------------------------------
    def _symbolic_world(self, q: ca.SX) -> list[tuple]:
        sym = self.model.robot.symbolic
        placements: dict[int, Any] = {}
        for fid in dict.fromkeys(self._frames):
            placements[fid] = sym.frame_placement(fid)(q)
        return [prim.world(*placements[fid]) for prim, fid in zip(self.model.primitives, self._frames)]

    def _numeric_world(self, q: np.ndarray) -> list[tuple]:
        model = self.model.robot.model
        pin.framesForwardKinematics(model, self._data, q)
        out = []
        for prim, fid in zip(self.model.primitives, self._frames):
            M = self._data.oMf[fid]
            out.append(prim.world(np.asarray(M.translation), np.asarray(M.rotation)))
        return out

    def _distances(self, ops: Any, world: list[tuple], p: Any) -> Any:
        prims = self.model.primitives
        values = [primitive_distance(ops, prims[i], world[i], prims[j], world[j]) for i, j in self._self]
        for i, k in self._obstacle:
            position, rotation = _pose(ops, p, k)
            values.append(obstacle_distance(ops, prims[i], world[i], self.scene.obstacles[k], position, rotation,
                                            self.smoothing))
        if ops is geo.SYMBOLIC:
            return ca.vertcat(*values) if values else ca.SX(0, 1)
        return np.array([float(v) for v in values])

    def _arguments(self, q: Any, p: Any) -> tuple[np.ndarray, np.ndarray]:
        q = as_vector(q, self.nq, "q", error=ProblemError)
        p = self.parameters() if p is None else as_vector(p, self.parameter_size, "p (obstacle poses)",
                                                           error=ProblemError)
        return q, p

    def __call__(self, q: Any, p: Any = None) -> np.ndarray:
        """d(q, p) (size,), m, through the CasADi function (p default: the scene at t = 0)."""
        q, p = self._arguments(q, p)
        return np.asarray(self.function(q, p), dtype=np.float64).reshape(-1)

    def jacobian_at(self, q: Any, p: Any = None) -> tuple[np.ndarray, np.ndarray]:
        """(d (size,), ∂d/∂q (size, nq)) at (q, p), through the CasADi Jacobian."""
        q, p = self._arguments(q, p)
        d, J = self.jacobian(q, p)
        return np.asarray(d, dtype=np.float64).reshape(-1), np.asarray(J, dtype=np.float64).reshape(self.size, self.nq)

    def numeric(self, q: Any, p: Any = None) -> np.ndarray:
        """d(q, p) (size,), m, from Pinocchio's numeric frame placements and the same formulas
        in floating point: independent of the bridge."""
        q, p = self._arguments(q, p)
        return self._distances(geo.NUMERIC, self._numeric_world(q), p)

    def closest(self, q: Any, p: Any = None) -> tuple[float, DistancePair | None]:
        """The smallest distance at (q, p) (m) and its pair (inf and None without pairs)."""
        d = self(q, p)
        if d.size == 0:
            return float("inf"), None
        k = int(np.argmin(d))
        return float(d[k]), self.pairs[k]
