r"""The independent check: coal's exact distances between the URDF's collision geometry and
the obstacles (and between the robot's own links), at a configuration or along a trajectory.

:class:`ExactDistances` places the URDF's collision objects (meshes as coal BVH models, or
their convex hulls with ``convex_hulls=True``) by Pinocchio's numeric kinematics and the
scene's obstacles as coal shapes, and asks coal for the distance of every pair
(``pin.computeDistances``). A mesh against a half-space is the lowest vertex's height
above the plane, exact for a polyhedron (coal's BVH-half-space distance is not reliable
in contact). :meth:`ExactDistances.along` gives the smallest distance along an array of
configurations (a plan's fine replay, a closed loop), which pair it is and when
(:class:`ClosestApproach`). Given the primitives' distances (``bounds``, a
:class:`~mpc.world.distances.CollisionDistances` of the same model and scene), it asks coal
only for the pairs that can hold a sample's minimum: a primitive contains its link's
geometry, so its distance bounds every distance of that link's objects from below, and a
pair whose bound is above the smallest exact distance found at that sample cannot be the
minimum. The result is the same as asking for every pair (links whose primitives were
given by the user and do not contain their geometry get no bound).

Which pairs:

- obstacle pairs: each collision object of a link that some joint moves with each
  obstacle (as :class:`~mpc.world.distances.CollisionDistances`);
- self pairs: the objects of the collision model's self-collision link pairs and of the
  pairs it left out because their primitives overlap at the neutral configuration (their
  meshes may still be apart: a collision between them is a real one), minus object pairs
  already in contact at the model's reference configuration (``touching``: designed so).

coal's distance between two triangle meshes is that of their surfaces: 0 when they cross,
and positive when one lies wholly inside the other. Convex hulls (``convex_hulls=True``)
give signed penetration depths and see containment, at the price of filling a non-convex
mesh's hollows; they are conservative (the hull's distance is at most the mesh's).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import coal
import numpy as np
import pinocchio as pin

from mpc.exceptions import ProblemError
from mpc.world.collision_model import CollisionModel, LinkSphere
from mpc.world.distances import CollisionDistances, DistancePair
from mpc.world.scene import Box, Capsule, Cylinder, HalfSpace, Obstacle, Scene, Sphere
from toolkit.validation import as_rows, as_vector

__all__ = ["BOUND_TOLERANCE", "ClosestApproach", "ExactDistances", "obstacle_shape"]

#: How far (m) a primitive's distance may exceed coal's for the same geometry (GJK's
#: tolerance, the regularised norms): a pair is skipped only when its bound is above the
#: smallest distance found by more than this.
BOUND_TOLERANCE = 1e-5


def obstacle_shape(obstacle: Obstacle) -> coal.CollisionGeometry:
    """The coal shape of an obstacle in its own frame (a half-space through the origin with
    normal +z)."""
    if isinstance(obstacle, Sphere):
        return coal.Sphere(obstacle.radius)
    if isinstance(obstacle, Box):
        return coal.Box(*obstacle.size)
    if isinstance(obstacle, Capsule):
        return coal.Capsule(obstacle.radius, obstacle.length)
    if isinstance(obstacle, Cylinder):
        return coal.Cylinder(obstacle.radius, obstacle.length)
    if isinstance(obstacle, HalfSpace):
        return coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)
    raise ProblemError(f"obstacle '{obstacle.name}': no coal shape for a {type(obstacle).__name__}")


@dataclass(frozen=True)
class ClosestApproach:
    """The smallest exact distance along a trajectory.

    Attributes:
        min_distance: the smallest distance (m; ≤ 0: in contact), inf without pairs.
        pair: the pair that has it.
        index: the sample (row of the trajectory) where it is.
        time: that sample's time (s), if the times were given.
        distances: the smallest distance at each sample (N,), m.
    """

    min_distance: float
    pair: DistancePair | None
    index: int
    time: float | None
    distances: np.ndarray

    @property
    def collision_free(self) -> bool:
        """Whether every sample keeps every pair apart (min_distance > 0)."""
        return self.min_distance > 0

    def to_dict(self) -> dict[str, Any]:
        """The record of a plan or a loop: min_distance (m), the pair, the sample and time."""
        return {"min_distance": self.min_distance,
                "pair": None if self.pair is None else [self.pair.first, self.pair.second],
                "links": None if self.pair is None else [self.pair.first_link, self.pair.second_link],
                "index": self.index, "time": self.time}


def _link_of(model: CollisionModel, obj: pin.GeometryObject) -> str:
    return model.robot.model.frames[obj.parentFrame].name


def _encloses(model: CollisionModel, link: str, tolerance: float = 1e-9) -> bool:
    """Whether a link's primitives contain every point of its collision geometry."""
    points = model.geometry_points(link)
    if points.size == 0:
        return True
    outside = np.full(points.shape[0], np.inf)
    for prim in model.primitives_of(link):
        if isinstance(prim, LinkSphere):
            gap = np.linalg.norm(points - prim.center, axis=1)
        else:
            d = prim.b - prim.a
            t = np.clip((points - prim.a) @ d / float(d @ d), 0.0, 1.0)
            gap = np.linalg.norm(points - prim.a - t[:, None] * d, axis=1)
        outside = np.minimum(outside, gap - prim.radius)
    return bool(np.all(outside <= tolerance))


class ExactDistances:
    """coal's distances between the URDF's collision geometry and a scene (and the robot itself).

    Args:
        model: the collision model (its URDF geometry, its self-collision pairs).
        scene: the obstacles (None: none).
        self_collision: include the self pairs.
        convex_hulls: use each mesh's convex hull instead of its triangles.
        reference: the configuration at which object pairs in contact are left out of the
            self pairs (default: the robot's neutral configuration).
        bounds: the primitives' distances of the same model and scene, which let
            :meth:`along` skip the pairs that cannot hold a sample's minimum.

    Attributes:
        pairs: one :class:`~mpc.world.distances.DistancePair` per distance (objects by name).
        touching: self pairs of objects left out because they touch at ``reference``.
    """

    def __init__(self, model: CollisionModel, scene: Scene | None = None, *, self_collision: bool = True,
                 convex_hulls: bool = False, reference: Any = None, bounds: CollisionDistances | None = None):
        if not isinstance(model, CollisionModel):
            raise ProblemError(f"model must be a CollisionModel, got {type(model).__name__}")
        self.model, self.scene = model, Scene() if scene is None else scene
        robot = model.robot
        self._robot_model, self._data = robot.model, robot.model.createData()
        geometry = pin.GeometryModel()
        for obj in model.geometry.geometryObjects:
            copy = pin.GeometryObject(obj)
            if convex_hulls and isinstance(obj.geometry, coal.BVHModelBase):
                obj.geometry.buildConvexHull(True, "Qt")
                copy.geometry = obj.geometry.convex
            geometry.addGeometryObject(copy)
        n_robot = geometry.ngeoms
        self._obstacle_ids = []
        for obstacle in self.scene.obstacles:
            shape = pin.GeometryObject(f"obstacle:{obstacle.name}", 0, 0, pin.SE3.Identity(), obstacle_shape(obstacle))
            self._obstacle_ids.append(geometry.addGeometryObject(shape))
        objects = list(geometry.geometryObjects)[:n_robot]
        links = [_link_of(model, o) for o in objects]
        moving = set(model.moving_links())
        # coal's pairs (their results in this order), then the mesh-half-space pairs.
        self._coal_pairs: list[tuple[int, int]] = []
        self._plane_pairs: list[tuple[int, int, np.ndarray]] = []  # (object, obstacle index, vertices)
        coal_names: list[DistancePair] = []
        plane_names: list[DistancePair] = []
        for k, obstacle in enumerate(self.scene.obstacles):
            for i, obj in enumerate(objects):
                if links[i] not in moving:
                    continue
                pair = DistancePair("obstacle", obj.name, obstacle.name, links[i], obstacle.name)
                if isinstance(obstacle, HalfSpace) and isinstance(obj.geometry, (coal.BVHModelBase, coal.ConvexBase)):
                    vertices = (obj.geometry.vertices() if isinstance(obj.geometry, coal.BVHModelBase)
                                else obj.geometry.points())
                    self._plane_pairs.append((i, k, np.asarray(vertices, dtype=np.float64).reshape(-1, 3)))
                    plane_names.append(pair)
                else:
                    self._coal_pairs.append((i, self._obstacle_ids[k]))
                    coal_names.append(pair)
        touching: list[DistancePair] = []
        if self_collision:
            link_pairs = set(model.self_pairs) | set(model.excluded_pairs.get("neutral overlap", ()))
            candidates = [(i, j) for i in range(n_robot) for j in range(i + 1, n_robot)
                          if (links[i], links[j]) in link_pairs or (links[j], links[i]) in link_pairs]
            q0 = (robot.neutral() if reference is None
                  else as_vector(reference, robot.nq, "reference", error=ProblemError))
            at_rest = self._coal_distances(geometry, candidates, q0, self.scene.parameters())
            for (i, j), d in zip(candidates, at_rest):
                pair = DistancePair("self", objects[i].name, objects[j].name, links[i], links[j])
                if d <= 0:
                    touching.append(pair)
                else:
                    self._coal_pairs.append((i, j))
                    coal_names.append(pair)
        self.touching = tuple(touching)
        self.pairs = tuple(coal_names + plane_names)
        for i, j in self._coal_pairs:
            geometry.addCollisionPair(pin.CollisionPair(i, j))
        self._geometry, self._geometry_data = geometry, pin.GeometryData(geometry)
        self._bounds = None if bounds is None else self._bound_groups(bounds)

    def _bound_groups(self, bounds: CollisionDistances) -> tuple[ca.Function, list[np.ndarray]]:
        """The primitives' distance function and, per pair, the entries of d that bound it
        from below (empty: no bound, always asked)."""
        if not isinstance(bounds, CollisionDistances) or bounds.model is not self.model or \
                bounds.scene.names != self.scene.names:
            raise ProblemError("bounds must be the CollisionDistances of the same collision model and scene")
        enclosed = {link for link in self.model.links if _encloses(self.model, link)}
        entries: dict[frozenset, list[int]] = {}
        for k, pair in enumerate(bounds.pairs):
            entries.setdefault(frozenset((pair.first_link, pair.second_link)), []).append(k)
        groups = []
        for pair in self.pairs:
            links = (pair.first_link, pair.second_link) if pair.kind == "self" else (pair.first_link,)
            bounded = all(link in enclosed for link in links)
            key = frozenset((pair.first_link, pair.second_link))
            groups.append(np.array(entries.get(key, []) if bounded else [], dtype=int))
        return bounds.function, groups

    def _coal_distances(self, geometry: pin.GeometryModel, pairs: list, q: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Distances of object pairs at (q, p), asked of coal one by one (the pair search,
        before the model's own pair list exists)."""
        data = pin.GeometryData(geometry)
        self._place(geometry, data, q, p)
        objects = geometry.geometryObjects

        def transform(i: int) -> coal.Transform3s:
            return coal.Transform3s(np.asarray(data.oMg[i].rotation), np.asarray(data.oMg[i].translation))

        return np.array([coal.distance(objects[i].geometry, transform(i), objects[j].geometry, transform(j),
                                       coal.DistanceRequest(), coal.DistanceResult()) for i, j in pairs])

    def _place(self, geometry: pin.GeometryModel, data: pin.GeometryData, q: np.ndarray, p: np.ndarray) -> None:
        pin.updateGeometryPlacements(self._robot_model, self._data, geometry, data, q)
        for k, gid in enumerate(self._obstacle_ids):
            pose = p[12 * k:12 * k + 12]
            data.oMg[gid] = pin.SE3(pose[3:].reshape(3, 3, order="F"), pose[:3])

    @property
    def size(self) -> int:
        return len(self.pairs)

    def distances(self, q: Any, p: Any = None) -> np.ndarray:
        """The exact distance of every pair (size,), m, at q (nq,) and obstacle poses p
        (default: the scene at t = 0)."""
        q = as_vector(q, self._robot_model.nq, "q", error=ProblemError)
        p = self.scene.parameters() if p is None else as_vector(p, self.scene.parameter_size, "p (obstacle poses)",
                                                                 error=ProblemError)
        geometry, data = self._geometry, self._geometry_data
        self._place(geometry, data, q, p)
        pin.computeDistances(geometry, data)
        out = np.empty(self.size)
        n = len(self._coal_pairs)
        for k in range(n):
            out[k] = data.distanceResults[k].min_distance
        for k in range(len(self._plane_pairs)):
            out[n + k] = self._plane_distance(k)
        return out

    def _plane_distance(self, k: int) -> float:
        """The k-th mesh-half-space pair's distance at the current placements: the lowest vertex's height."""
        i, obstacle, vertices = self._plane_pairs[k]
        data = self._geometry_data
        M = data.oMg[i]
        world = vertices @ np.asarray(M.rotation).T + np.asarray(M.translation)
        plane = data.oMg[self._obstacle_ids[obstacle]]
        return float(np.min((world - plane.translation) @ np.asarray(plane.rotation)[:, 2]))

    def _smallest(self, q: np.ndarray, p: np.ndarray, lower: np.ndarray) -> tuple[float, int]:
        """The smallest distance at (q, p) and its pair, asking coal only for the pairs whose
        lower bound (``lower``, per pair; -inf: none) is below the smallest found."""
        self._place(self._geometry, self._geometry_data, q, p)
        n = len(self._coal_pairs)
        best, where = np.inf, -1
        for k in np.argsort(lower, kind="stable"):
            if lower[k] - BOUND_TOLERANCE >= best:
                break
            d = (pin.computeDistance(self._geometry, self._geometry_data, int(k)).min_distance if k < n
                 else self._plane_distance(int(k) - n))
            if d < best:
                best, where = float(d), int(k)
        return best, where

    def _lower_bounds(self, Q: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Per sample and pair, the primitives' lower bound on the pair's distance (N, size)."""
        function, groups = self._bounds
        B = np.asarray(function.map(Q.shape[0])(Q.T, P.T), dtype=np.float64).reshape(-1, Q.shape[0]).T
        out = np.full((Q.shape[0], self.size), -np.inf)
        for k, entries in enumerate(groups):
            if entries.size:
                out[:, k] = B[:, entries].min(axis=1)
        return out

    def along(self, q: Any, times: Any = None, parameters: Any = None) -> ClosestApproach:
        """The smallest distance along configurations ``q`` (N, nq), with the obstacles'
        poses at ``times`` (N,), s, or given as ``parameters`` (N, parameter_size); a static
        scene needs neither."""
        Q = as_rows(q, self._robot_model.nq, "q (trajectory)", error=ProblemError)
        t = None if times is None else as_vector(times, Q.shape[0], "times (s)", error=ProblemError)
        if parameters is not None:
            P = as_rows(parameters, self.scene.parameter_size, "parameters (obstacle poses)", error=ProblemError)
            if P.shape[0] != Q.shape[0]:
                raise ProblemError(f"parameters must have one row per configuration ({Q.shape[0]}), got {P.shape[0]}")
        elif t is not None:
            P = self.scene.parameter_trajectory(t)
        elif self.scene.moving:
            raise ProblemError("the scene has moving obstacles: give the times of the configurations")
        else:
            P = np.tile(self.scene.parameters(), (Q.shape[0], 1))
        per_step = np.full(Q.shape[0], np.inf)
        best = (np.inf, None, 0)
        if self.size == 0:
            return ClosestApproach(np.inf, None, 0, None if t is None else float(t[0]), per_step)
        lower = (self._lower_bounds(Q, P) if self._bounds is not None
                 else np.full((Q.shape[0], self.size), -np.inf))
        for n in range(Q.shape[0]):
            d, k = self._smallest(Q[n], P[n], lower[n])
            per_step[n] = d
            if d < best[0]:
                best = (d, self.pairs[k], n)
        value, pair, index = best
        return ClosestApproach(value, pair, index, None if t is None else float(t[index]), per_step)
