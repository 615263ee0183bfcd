r"""The robot's collision model: its links covered by spheres and capsules, and the pairs of
links that can collide with each other.

The URDF's collision geometry (meshes, boxes, cylinders, spheres, capsules; loaded by
``pin.buildGeomFromUrdf``) is re-attached to the robot's own model by link name
(:func:`collision_geometry`), so it follows the robot's q even when joints are locked or
held in the angle chart. Each link with collision geometry gets one primitive that
contains all of it (:func:`enclosing_capsule`, :func:`enclosing_sphere`): every vertex of
its meshes, the corners of its boxes, a circumscribed polytope of its round shapes. A
convex primitive that contains the vertices contains their convex hull, hence the whole
geometry, so every primitive distance is at most the distance of the geometry it covers.
Of a sphere and a capsule the one of smaller volume is kept (``shape="auto"``); user
primitives (:class:`LinkSphere`, :class:`LinkCapsule`, in a link frame) replace the fitted
one of their link.

Self-collision pairs are all pairs of links with primitives, minus

- ``adjacent``: links on the same rigid body (the same joint) or on a joint and its parent
  joint (they touch at the joint by design);
- ``srdf``: the ``disable_collisions`` pairs of the robot's SRDF, when it has one
  (beside the URDF, or ``../srdf/<name>.srdf`` as example-robot-data ships them);
- ``neutral overlap``: pairs whose primitives overlap at the neutral configuration (or
  another reference posture): a constraint d ≥ 0 on them would be violated before any
  motion; reported in :attr:`CollisionModel.excluded_pairs`.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import coal
import numpy as np
import pinocchio as pin
from scipy.optimize import minimize
from scipy.spatial import ConvexHull

from mpc.exceptions import ProblemError
from mpc.world import geometry as geo
from toolkit.robot import Robot
from toolkit.validation import as_positive, as_vector

__all__ = ["SHAPE_CHOICES", "CollisionModel", "LinkCapsule", "LinkSphere", "collision_geometry", "enclosing_capsule",
           "enclosing_sphere", "find_srdf", "geometry_points", "primitive_distance", "robot_collision_model",
           "srdf_disabled_pairs"]

logger = logging.getLogger(__name__)

#: How each link is covered: the smaller of a sphere and a capsule, or always one of them.
SHAPE_CHOICES = ("auto", "capsule", "sphere")
#: A capsule whose axis is shorter than this (m) is a sphere.
_SHORTEST_AXIS = 1e-6


# -- primitives in a link frame ---------------------------------------------------------
def _check(primitive: Any, points: tuple[str, ...]) -> None:
    """Check a primitive's link name, points (3,) each, m, and radius (m) in place."""
    link = primitive.link
    if not isinstance(link, str) or not link:
        raise ProblemError(f"a primitive's link must be a frame name, got {link!r}")
    for name in points:
        value = as_vector(getattr(primitive, name), 3, f"{link}: {primitive.kind} {name} (m)", error=ProblemError)
        object.__setattr__(primitive, name, value)
    radius = as_positive(primitive.radius, f"{link}: {primitive.kind} radius (m)", error=ProblemError)
    object.__setattr__(primitive, "radius", radius)


@dataclass(frozen=True, eq=False)
class LinkSphere:
    """A ball of ``radius`` (m) about ``center`` (3,), m, in the frame of ``link``."""

    link: str
    center: Any
    radius: float
    kind = "sphere"

    def __post_init__(self) -> None:
        _check(self, ("center",))

    def world(self, translation: Any, rotation: Any) -> tuple:
        """The centre in the world, given the link frame's placement (numbers or CasADi)."""
        return (translation + rotation @ self.center,)


@dataclass(frozen=True, eq=False)
class LinkCapsule:
    """All points within ``radius`` (m) of the segment [a, b] (3,) each, m, in the frame of ``link``."""

    link: str
    a: Any
    b: Any
    radius: float
    kind = "capsule"

    def __post_init__(self) -> None:
        _check(self, ("a", "b"))
        if np.linalg.norm(self.b - self.a) < _SHORTEST_AXIS:
            raise ProblemError(f"{self.link}: a capsule's ends a and b must differ (else it is a LinkSphere)")

    def world(self, translation: Any, rotation: Any) -> tuple:
        """The ends in the world, given the link frame's placement (numbers or CasADi)."""
        return (translation + rotation @ self.a, translation + rotation @ self.b)


Primitive = LinkSphere | LinkCapsule


def primitive_distance(ops: Any, first: Primitive, first_world: tuple, second: Primitive, second_world: tuple) -> Any:
    """Signed distance (m) between two robot primitives given their world points
    (:meth:`LinkSphere.world`); exact (:func:`mpc.world.geometry.round_distance`)."""
    return geo.round_distance(ops, first_world, first.radius, second_world, second.radius)


def _segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = b - a
    t = np.clip((points - a) @ d / max(float(d @ d), 1e-300), 0.0, 1.0)
    return np.linalg.norm(points - a - t[:, None] * d, axis=1)


# -- enclosing primitives ------------------------------------------------------------------
def enclosing_sphere(points: Any) -> tuple[np.ndarray, float]:
    """A small ball (centre (3,), radius, m) containing every point (K, 3): the centre
    minimises the largest distance (Nelder-Mead from the box centre), the radius is that
    largest distance, so every point is inside whatever the minimiser's accuracy."""
    P = np.asarray(points, dtype=np.float64)
    start = 0.5 * (P.min(axis=0) + P.max(axis=0))
    scale = float(np.ptp(P, axis=0).max()) or 1.0
    res = minimize(lambda c: np.max(np.sum((P - c) ** 2, axis=1)), start, method="Nelder-Mead",
                   options={"xatol": 1e-7 * scale, "fatol": 1e-14 * scale**2, "maxiter": 4000})
    center = res.x if res.fun <= np.max(np.sum((P - start) ** 2, axis=1)) else start
    return center, float(np.sqrt(np.max(np.sum((P - center) ** 2, axis=1))))


def _capsule_volume(radius: float, length: float) -> float:
    return np.pi * radius**2 * length + 4.0 / 3.0 * np.pi * radius**3


def _capsule_on_axis(P: np.ndarray, axis: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, float]:
    """The capsule of least volume with its axis along ``axis`` (unit) through the centre of
    the points' smallest enclosing circle in the plane normal to it: (volume, a, b, radius)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    plane = P @ np.column_stack([e1, e2])
    start = 0.5 * (plane.min(axis=0) + plane.max(axis=0))
    res = minimize(lambda c: np.max(np.sum((plane - c) ** 2, axis=1)), start, method="Nelder-Mead",
                   options={"xatol": 1e-9, "fatol": 1e-16, "maxiter": 2000})
    offset = res.x[0] * e1 + res.x[1] * e2
    t = P @ axis
    r = np.linalg.norm(plane - res.x, axis=1)
    r_min = float(r.max())
    best = (np.inf, offset, offset, r_min)
    for R in r_min + np.linspace(0.0, 0.5 * float(np.ptp(t)) + 1e-9, 100):
        # A point at axial t_i, radial r_i is inside when the segment [ta, tb] comes within
        # s_i = √(R² − r_i²) of it: ta ≤ t_i + s_i and tb ≥ t_i − s_i; if the least such
        # ta exceeds the greatest tb, one point between them serves (a sphere).
        s = np.sqrt(np.maximum(R * R - r * r, 0.0))
        ta, tb = float(np.min(t + s)), float(np.max(t - s))
        volume = _capsule_volume(R, max(tb - ta, 0.0))
        if volume < best[0]:
            if ta > tb:
                ta = tb = 0.5 * (ta + tb)
            best = (volume, offset + ta * axis, offset + tb * axis, float(R))
    return best


def enclosing_capsule(points: Any) -> tuple[np.ndarray, np.ndarray, float]:
    """A small capsule (ends a, b (3,), radius, m) containing every point (K, 3).

    The three principal axes of the points are tried (each with the best radius and segment
    for it, :func:`_capsule_on_axis`), the best is polished by Nelder-Mead on its ends
    (volume π r² L + 4/3 π r³ with r the largest point-segment distance), and the radius
    is finally that largest distance: every point is inside.
    """
    P = np.asarray(points, dtype=np.float64)
    centre = P.mean(axis=0)
    _, vectors = np.linalg.eigh(np.cov((P - centre).T) + 1e-18 * np.eye(3))
    volume, a, b, _ = min((_capsule_on_axis(P - centre, vectors[:, k]) for k in range(3)), key=lambda c: c[0])

    def objective(x: np.ndarray) -> float:
        r = float(np.max(_segment_distances(P - centre, x[:3], x[3:])))
        return _capsule_volume(r, float(np.linalg.norm(x[3:] - x[:3])))

    scale = float(np.ptp(P, axis=0).max()) or 1.0
    res = minimize(objective, np.concatenate([a, b]), method="Nelder-Mead",
                   options={"xatol": 1e-7 * scale, "fatol": 1e-12 * scale**3, "maxiter": 3000})
    x = res.x if res.fun < volume else np.concatenate([a, b])
    a, b = x[:3] + centre, x[3:] + centre
    return a, b, float(np.max(_segment_distances(P, a, b)))


def _unit_sphere_cover() -> np.ndarray:
    """Vertices of a polytope containing the unit ball: a once-subdivided icosahedron scaled
    by the inverse of its inradius."""
    g = (1 + 5**0.5) / 2
    V = np.array([[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g], [0, -1, -g], [0, 1, -g],
                  [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]], dtype=np.float64)
    V /= np.linalg.norm(V, axis=1)[:, None]
    hull = ConvexHull(V)
    mids = [(V[i] + V[j]) for s in hull.simplices for i, j in ((s[0], s[1]), (s[1], s[2]), (s[0], s[2]))]
    W = np.unique(np.round(np.vstack([V, np.array(mids) / np.linalg.norm(mids, axis=1)[:, None]]), 12), axis=0)
    inradius = float(np.min(-ConvexHull(W).equations[:, 3]))
    return W / inradius


_SPHERE_COVER = _unit_sphere_cover()
_CIRCLE_SIDES = 24


def geometry_points(obj: pin.GeometryObject) -> np.ndarray:
    """Points (K, 3) in the object's own frame whose convex hull contains its geometry:
    a mesh's vertices, a box's corners, a circumscribed polytope of a sphere, capsule or
    cylinder. Raises ProblemError for another kind of geometry."""
    g = obj.geometry
    if isinstance(g, coal.BVHModelBase):
        return np.asarray(g.vertices(), dtype=np.float64).reshape(-1, 3)
    if isinstance(g, coal.ConvexBase):
        return np.asarray(g.points(), dtype=np.float64).reshape(-1, 3)
    if isinstance(g, coal.Box):
        h = np.asarray(g.halfSide, dtype=np.float64)
        return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h
    if isinstance(g, coal.Sphere):
        return g.radius * _SPHERE_COVER
    if isinstance(g, coal.Capsule):
        ball = g.radius * _SPHERE_COVER
        return np.vstack([ball + [0, 0, -g.halfLength], ball + [0, 0, g.halfLength]])
    if isinstance(g, coal.Cylinder):
        k = np.arange(_CIRCLE_SIDES) * 2 * np.pi / _CIRCLE_SIDES
        rim = g.radius / np.cos(np.pi / _CIRCLE_SIDES) * np.column_stack([np.cos(k), np.sin(k)])
        return np.vstack([np.column_stack([rim, np.full(len(k), z)]) for z in (-g.halfLength, g.halfLength)])
    raise ProblemError(f"collision object '{obj.name}': no enclosing primitive for a {type(g).__name__}; give the "
                       "link's primitives (LinkSphere, LinkCapsule)")


# -- the URDF's collision geometry on the robot's model --------------------------------------
def collision_geometry(robot: Robot) -> pin.GeometryModel:
    """The URDF's collision objects attached to ``robot.model`` (joint and frame indices of
    that model, placements relative to its joints), found by their link's frame name."""
    try:
        full = (pin.buildModelFromUrdf(str(robot.urdf_path), pin.JointModelFreeFlyer()) if robot.free_flyer
                else pin.buildModelFromUrdf(str(robot.urdf_path)))
        urdf_geometry = pin.buildGeomFromUrdf(full, str(robot.urdf_path), pin.GeometryType.COLLISION,
                                              package_dirs=[str(p) for p in robot.package_dirs])
    except (RuntimeError, ValueError) as exc:
        raise ProblemError(f"{robot.urdf_path}: its collision geometry cannot be loaded ({exc})") from None
    model = robot.model
    out = pin.GeometryModel()
    for obj in urdf_geometry.geometryObjects:
        frame = full.frames[obj.parentFrame]
        if not model.existFrame(frame.name):
            raise ProblemError(f"{robot.urdf_path}: collision object '{obj.name}' is on link '{frame.name}', which "
                               f"robot '{robot.name}' has no frame for")
        fid = robot.frame_id(frame.name)  # of a joint and a link that share the name, the link's
        in_link = frame.placement.inverse() * obj.placement
        placed = pin.GeometryObject(obj.name, model.frames[fid].parentJoint, fid, model.frames[fid].placement * in_link,
                                    obj.geometry, obj.meshPath, obj.meshScale)
        out.addGeometryObject(placed)
    return out


def _object_link(robot: Robot, obj: pin.GeometryObject) -> tuple[str, pin.SE3]:
    """The link frame name of a collision object and the object's placement in that frame."""
    frame = robot.model.frames[obj.parentFrame]
    return frame.name, frame.placement.inverse() * obj.placement


# -- SRDF ------------------------------------------------------------------------------------
def find_srdf(urdf_path: Path) -> Path | None:
    """The SRDF of a URDF: ``<stem>.srdf`` beside it or in ``../srdf/`` (also without a
    ``_robot`` suffix, as ``ur5_robot.urdf`` has ``ur5.srdf``), or None."""
    urdf_path = Path(urdf_path)
    stems = [urdf_path.stem] + ([urdf_path.stem.removesuffix("_robot")] if urdf_path.stem.endswith("_robot") else [])
    for stem in stems:
        for folder in (urdf_path.parent, urdf_path.parent.parent / "srdf"):
            if (folder / f"{stem}.srdf").is_file():
                return folder / f"{stem}.srdf"
    return None


def srdf_disabled_pairs(path: Path) -> set[frozenset[str]]:
    """The ``disable_collisions`` link pairs of an SRDF file."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ProblemError(f"{path}: cannot read the SRDF ({exc})") from None
    pairs = set()
    for element in root.iter("disable_collisions"):
        first, second = element.get("link1"), element.get("link2")
        if not first or not second:
            raise ProblemError(f"{path}: a <disable_collisions> element needs link1 and link2")
        pairs.add(frozenset((first, second)))
    return pairs


# -- the model -------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CollisionModel:
    """A robot's links as primitives, and the link pairs checked for self-collision.

    Attributes:
        robot: the robot.
        primitives: one or more per link with collision geometry (:class:`LinkSphere`,
            :class:`LinkCapsule`), in the order of the robot's frames.
        self_pairs: the link pairs (first, second) whose primitives are kept apart.
        excluded_pairs: the link pairs left out, by reason (``adjacent``, ``srdf``,
            ``neutral overlap``).
        geometry: the URDF's collision objects on the robot's model (:func:`collision_geometry`).
        srdf: the SRDF whose ``disable_collisions`` were applied, if any.
    """

    robot: Robot = field(repr=False)
    primitives: tuple[Primitive, ...]
    self_pairs: tuple[tuple[str, str], ...]
    excluded_pairs: dict[str, tuple[tuple[str, str], ...]]
    geometry: pin.GeometryModel = field(repr=False)
    srdf: Path | None = None

    @property
    def links(self) -> list[str]:
        """The links with primitives, in order."""
        return list(dict.fromkeys(p.link for p in self.primitives))

    def primitives_of(self, link: str) -> list[Primitive]:
        return [p for p in self.primitives if p.link == link]

    def primitive_name(self, index: int) -> str:
        """``link`` for a link's only primitive, ``link[k]`` for the k-th of several."""
        p = self.primitives[index]
        same = [i for i, q in enumerate(self.primitives) if q.link == p.link]
        return p.link if len(same) == 1 else f"{p.link}[{same.index(index)}]"

    def joint_of(self, link: str) -> int:
        """The joint whose body carries ``link`` (0: fixed to the world)."""
        return int(self.robot.model.frames[self.robot.frame_id(link)].parentJoint)

    def moving_links(self) -> list[str]:
        """The links some joint moves (the others' distances to the world do not depend on q)."""
        return [link for link in self.links if self.joint_of(link) != 0]

    def geometry_points(self, link: str) -> np.ndarray:
        """The points (K, 3) of a link's URDF collision geometry in its frame (:func:`geometry_points`)."""
        pts = []
        for obj in self.geometry.geometryObjects:
            name, placement = _object_link(self.robot, obj)
            if name == link:
                P = geometry_points(obj)
                pts.append(P @ np.asarray(placement.rotation).T + np.asarray(placement.translation))
        return np.vstack(pts) if pts else np.zeros((0, 3))


#: Fitted primitives by (points, shape): a robot's model is often built more than once in a process.
_FITTED: dict[tuple[bytes, str], tuple] = {}


def _hull_vertices(points: np.ndarray) -> np.ndarray:
    """The points that are vertices of their convex hull (all of them if the hull is flat)."""
    try:
        return points[ConvexHull(points).vertices]
    except (ValueError, RuntimeError):  # scipy's QhullError: coplanar or too few points
        return points


def _fit(points: np.ndarray, shape: str, link: str) -> Primitive:
    key = (points.tobytes(), shape)
    if key not in _FITTED:
        P = _hull_vertices(points)
        center, radius = enclosing_sphere(P)
        fit: tuple = ("sphere", center, radius)
        if shape != "sphere":
            a, b, r = enclosing_capsule(P)
            length = float(np.linalg.norm(b - a))
            smaller = _capsule_volume(r, length) < _capsule_volume(radius, 0.0)
            if length >= _SHORTEST_AXIS and (shape == "capsule" or smaller):
                fit = ("capsule", a, b, r)
        _FITTED[key] = fit
    kind, *values = _FITTED[key]
    return LinkSphere(link, *values) if kind == "sphere" else LinkCapsule(link, *values)


def _link_pairs(robot: Robot, links: list[str], joint_of: Any) -> tuple[list, list]:
    parents = robot.model.parents
    candidates, adjacent = [], []
    for i, first in enumerate(links):
        for second in links[i + 1:]:
            j1, j2 = joint_of(first), joint_of(second)
            (adjacent if j1 == j2 or parents[j1] == j2 or parents[j2] == j1 else candidates).append((first, second))
    return candidates, adjacent


def robot_collision_model(robot: Robot, *, primitives: Any = (), shape: str = "auto",
                          srdf: str | Path | bool | None = None, reference: Any = None) -> CollisionModel:
    """The collision model of ``robot`` from its URDF's collision geometry.

    Args:
        robot: the robot (its URDF must have <collision> elements, or give ``primitives``).
        primitives: user primitives (:class:`LinkSphere`, :class:`LinkCapsule`); they replace
            the fitted one of each link they name.
        shape: how a link is covered: ``auto`` (the sphere or capsule of smaller volume),
            ``capsule`` or ``sphere``.
        srdf: the SRDF whose ``disable_collisions`` are left out: a path, None to look
            for it (:func:`find_srdf`), False for none.
        reference: the configuration (nq,) at which overlapping pairs are left out
            (default: the robot's neutral configuration).
    """
    if shape not in SHAPE_CHOICES:
        raise ProblemError(f"shape must be one of {', '.join(SHAPE_CHOICES)}, got {shape!r}")
    user = tuple(primitives)
    for p in user:
        if not isinstance(p, (LinkSphere, LinkCapsule)):
            raise ProblemError(f"primitives must be LinkSphere or LinkCapsule, got {type(p).__name__}")
        if not robot.model.existFrame(p.link):
            raise ProblemError(f"primitive on link '{p.link}': robot '{robot.name}' has no such frame")
    geometry = collision_geometry(robot)
    by_link: dict[str, list[np.ndarray]] = {}
    for obj in geometry.geometryObjects:
        link, placement = _object_link(robot, obj)
        P = geometry_points(obj)
        by_link.setdefault(link, []).append(P @ np.asarray(placement.rotation).T + np.asarray(placement.translation))
    given = {p.link for p in user}
    fitted = [_fit(np.vstack(pts), shape, link) for link, pts in by_link.items() if link not in given]
    order = {f.name: i for i, f in enumerate(robot.model.frames)}
    prims = tuple(sorted([*fitted, *user], key=lambda p: order[p.link]))
    if not prims:
        raise ProblemError(f"robot '{robot.name}' has no collision geometry in {robot.urdf_path.name}: give its "
                           "primitives (LinkSphere, LinkCapsule)")
    links = list(dict.fromkeys(p.link for p in prims))

    def joint_of(link: str) -> int:
        return int(robot.model.frames[robot.frame_id(link)].parentJoint)

    candidates, adjacent = _link_pairs(robot, links, joint_of)
    srdf_path = None if srdf is False else (find_srdf(robot.urdf_path) if srdf is None or srdf is True else Path(srdf))
    disabled = srdf_disabled_pairs(srdf_path) if srdf_path is not None else set()
    from_srdf = [p for p in candidates if frozenset(p) in disabled]
    candidates = [p for p in candidates if frozenset(p) not in disabled]
    q0 = robot.neutral() if reference is None else as_vector(reference, robot.nq, "reference", error=ProblemError)
    overlap = _overlapping_at(robot, prims, candidates, q0)
    if overlap:
        logger.info("self-collision pairs left out (their primitives overlap at the neutral configuration): %s",
                    ", ".join(f"{a}-{b}" for a, b in overlap))
    kept = tuple(p for p in candidates if p not in overlap)
    excluded = {"adjacent": tuple(adjacent), "srdf": tuple(from_srdf), "neutral overlap": tuple(overlap)}
    return CollisionModel(robot, prims, kept, excluded, geometry, srdf_path)


def _overlapping_at(robot: Robot, prims: tuple, pairs: list, q: np.ndarray) -> list[tuple[str, str]]:
    """The link pairs of ``pairs`` whose primitives overlap (signed distance < 0) at ``q``."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    world = []
    for p in prims:
        M = data.oMf[robot.frame_id(p.link)]
        world.append(p.world(np.asarray(M.translation), np.asarray(M.rotation)))
    out = []
    for first, second in pairs:
        d = min(primitive_distance(geo.NUMERIC, prims[i], world[i], prims[j], world[j])
                for i in range(len(prims)) if prims[i].link == first
                for j in range(len(prims)) if prims[j].link == second)
        if d < 0:
            out.append((first, second))
    return out
