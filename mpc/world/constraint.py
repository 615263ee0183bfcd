r"""The collision constraint of an optimal-control problem: d(q_k, s_k) ≥ margin on its nodes,
and coal's check of the real meshes.

:class:`CollisionConstraint` is the :class:`~mpc.formulation.problem.ConfigurationConstraint`
of a robot among obstacles (and itself): h = d, the signed distances of the collision
model's primitives (:class:`~mpc.world.distances.CollisionDistances`), bounded below by a
``margin`` (m) on the shooting nodes 1 … N, with s_k the obstacles' poses at the node's
time (:meth:`~mpc.world.scene.Scene.parameters`), a run-time parameter of the compiled NLP.
Each primitive contains its link's collision geometry, so d ≥ margin at a node keeps the
meshes at least ``margin`` apart there; between the nodes a motion can cut a corner, which
the exact check along a plan's fine replay measures (:attr:`CollisionConstraint.exact`:
coal's distances between the URDF's meshes and the obstacles, :mod:`mpc.world.exact`).

Example::

    from mpc.world import CollisionConstraint, load_scene
    from mpc.presets.problems import reach_problem
    collision = CollisionConstraint(robot, load_scene("scenes/table_box.toml"))
    problem = reach_problem(robot, [0.5, 0.0, 0.2], collision=collision)
"""

from __future__ import annotations

from functools import cached_property
from typing import Any

import numpy as np

from mpc.exceptions import ProblemError
from mpc.world.collision_model import CollisionModel, robot_collision_model
from mpc.world.distances import DEFAULT_SMOOTHING, CollisionDistances, DistancePair
from mpc.world.exact import ClosestApproach, ExactDistances
from mpc.world.scene import Scene
from toolkit.robot import Robot
from toolkit.validation import as_nonnegative, as_vector

__all__ = ["DEFAULT_MARGIN", "CollisionConstraint", "contact_phrase"]

#: The primitives' distance kept on the nodes by default (m): room for the motion between
#: two nodes, which the constraint does not see.
DEFAULT_MARGIN = 0.01


def contact_phrase(pair: DistancePair, distance: float) -> str:
    """How a pair at a distance (m) reads in a message: which link, which obstacle or link,
    how far apart or how deep inside."""
    how = f"{-distance:.3g} m inside" if distance < 0 else ("in contact with" if distance == 0
                                                            else f"{distance:.3g} m from")
    if pair.kind == "obstacle":
        return f"link '{pair.first_link}' ({pair.first}) is {how} obstacle '{pair.second}'"
    return f"link '{pair.first_link}' ({pair.first}) is {how} link '{pair.second_link}' ({pair.second})"


class CollisionConstraint:
    """d(q, s) ≥ margin for a robot among a scene's obstacles (and its own links).

    Args:
        model: the robot's collision model, or the robot (then :func:`~mpc.world.collision_model.robot_collision_model`).
        scene: the obstacles (None: self-collision only).
        self_collision: keep the model's self-collision pairs apart too.
        margin: the smallest primitive distance on the nodes (m, ≥ 0; default
            :data:`DEFAULT_MARGIN`). A pair closer than that at the start (or at the fixed
            target of terminal='equality') keeps at least its distance there instead
            (:meth:`~mpc.transcription.multiple_shooting.MultipleShooting.constraint_bounds`):
            a primitive that already overlaps its obstacle's margin at the start, as a
            conservative capsule may near a table the robot stands on, does not make the
            problem infeasible.
        smoothing: ε (m) of the distances' smooth min and max (:mod:`mpc.world.geometry`).
        prune: leave out the obstacle pairs whose primitive can never come within the margin of
            its (static) obstacle, by the primitive's reach
            (:func:`~mpc.world.distances.primitive_reach`; listed in ``distances.pruned``):
            rows that can never be active. The obstacles' poses are then the scene's. Default
            False, every pair: rows that are never active still change an interior-point
            solver's path, and a plan that converges with every pair (panda around
            scenes/moving_ball.toml) can end locally infeasible without them.

    Attributes (:class:`~mpc.formulation.problem.ConfigurationConstraint`): ``name``, ``nq``,
    ``size`` (pairs), ``parameter_size`` (12 per obstacle), ``moving``, ``function``
    (``collision_distances(q, p) -> d``), ``lower`` (the margin per pair); ``distances``
    (the :class:`~mpc.world.distances.CollisionDistances`), ``pairs``.
    """

    name = "collision constraint"

    def __init__(self, model: CollisionModel | Robot, scene: Scene | None = None, *, self_collision: bool = True,
                 margin: float = DEFAULT_MARGIN, smoothing: float = DEFAULT_SMOOTHING, prune: bool = False):
        if isinstance(model, Robot):
            model = robot_collision_model(model)
        self.margin = as_nonnegative(margin, "margin (m)", error=ProblemError)
        self.distances = CollisionDistances(model, scene, self_collision=bool(self_collision), smoothing=smoothing,
                                            prune_beyond=self.margin if prune else None)
        if self.distances.size == 0 and self.distances.pruned:  # every pair out of reach: keep them, well posed
            self.distances = CollisionDistances(model, scene, self_collision=bool(self_collision), smoothing=smoothing)
        if self.distances.size == 0:
            raise ProblemError("the collision constraint has no pair: give a scene with obstacles, or self_collision="
                               f"True for a robot with self-collision pairs ('{model.robot.name}' has "
                               f"{len(model.self_pairs)})")
        self.model, self.scene = model, self.distances.scene
        self.self_collision = bool(self_collision)
        self.nq = model.robot.nq
        self.size = self.distances.size
        self.parameter_size = self.distances.parameter_size
        self.moving = self.scene.moving
        self.function = self.distances.function
        self.lower = np.full(self.size, self.margin)

    @property
    def pairs(self) -> tuple[DistancePair, ...]:
        return self.distances.pairs

    def parameter_trajectory(self, times: Any) -> np.ndarray:
        """The obstacles' poses at ``times`` (K,), s: (K, parameter_size)."""
        return self.scene.parameter_trajectory(np.atleast_1d(np.asarray(times, dtype=np.float64)))

    @cached_property
    def exact(self) -> ExactDistances:
        """coal's distances between the URDF's meshes, the obstacles and (with
        self-collision) the robot's own links, the primitives bounding them (:mod:`mpc.world.exact`)."""
        return ExactDistances(self.model, self.scene, self_collision=self.self_collision, bounds=self.distances)

    def closest_approach(self, q: Any, times: Any) -> ClosestApproach:
        """coal's smallest distance along configurations q (K, nq) at ``times`` (K,), s."""
        times = np.atleast_1d(np.asarray(times, dtype=np.float64))
        return self.exact.along(q, times, parameters=self.parameter_trajectory(times))

    def check(self, q: Any, t: float, label: str) -> None:
        """ProblemError when the meshes at configuration q (nq,) and time t (s) are in
        contact: the start (``label`` 'x0') or a fixed target ('xf') of a motion."""
        q = as_vector(q, self.nq, label, error=ProblemError)
        approach = self.closest_approach(q[None, :], [t])
        if approach.pair is not None and not approach.collision_free:
            raise ProblemError(f"{label} is in collision: {contact_phrase(approach.pair, approach.min_distance)} "
                               f"(coal's distance between the meshes{'' if t == 0 else f' at t = {t:g} s'}); "
                               "move it or the obstacle")

    def describe(self) -> dict[str, Any]:
        """The constraint as JSON-ready data: the scene, its obstacles, the margin, the pairs."""
        kinds = [p.kind for p in self.pairs]
        return {"scene": self.scene.source, "obstacles": self.scene.names, "self_collision": self.self_collision,
                "margin": self.margin, "obstacle_pairs": kinds.count("obstacle"), "self_pairs": kinds.count("self"),
                "pruned_pairs": len(self.distances.pruned),
                "smoothing": self.distances.smoothing}
