r"""A plan's clearance: coal's smallest distance between the robot's meshes and the obstacles
(and its own links) along the plan's fine replay, between the nodes too.

The collision constraint holds the primitives apart on the shooting nodes only; between
two nodes the arm moves along the dynamics and can cut a corner. The check therefore
samples the plan as the plant runs it: the feedback replay of :mod:`mpc.analysis.feedback`
(the plan's gains K on the fine plant), recorded at every one of its RK4 steps
(``substeps`` per interval), and asks coal for the exact distance of every mesh pair at
each sample (:meth:`mpc.world.constraint.CollisionConstraint.closest_approach`). A plan
without gains (not finite, or its linearisation failed) is checked at its nodes only, and
says so. coal's distance of two crossing meshes is 0 and of a mesh inside an obstacle
negative: a plan is clear when the smallest distance is positive.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc.analysis.feedback import replay_with_feedback
from mpc.exceptions import ProblemError
from mpc.formulation.model import DynamicModel
from mpc.formulation.problem import OptimalControlProblem
from mpc.world.constraint import CollisionConstraint, contact_phrase
from mpc.world.exact import ClosestApproach

__all__ = ["Clearance", "plan_clearance", "trajectory_clearance"]


@dataclass(frozen=True)
class Clearance:
    """coal's closest approach along a plan.

    Attributes:
        approach: the smallest distance (m), its pair, sample and time (:class:`~mpc.world.exact.ClosestApproach`).
        samples: how many configurations were checked.
        along: what they are ('feedback replay, S RK4 steps per interval' or 'nodes').
    """

    approach: ClosestApproach
    samples: int
    along: str

    @property
    def min_distance(self) -> float:
        return self.approach.min_distance

    @property
    def collision_free(self) -> bool:
        return self.approach.collision_free

    def record(self) -> dict[str, Any]:
        """The plan's ``closest_approach``: the pair, its links, when, and how it was sampled."""
        out = self.approach.to_dict()
        out.update(samples=self.samples, along=self.along)
        return out

    def phrase(self) -> str:
        """One line: the smallest distance, its pair and when."""
        a = self.approach
        if a.pair is None:
            return "no pair to check"
        return f"{contact_phrase(a.pair, a.min_distance)} at t = {a.time:.3f} s"


def plan_clearance(problem: OptimalControlProblem, x: np.ndarray, u: np.ndarray, T: float, K: np.ndarray | None, *,
                   x_init: np.ndarray, plant: DynamicModel, substeps: int) -> Clearance | None:
    """coal's smallest distance along the plan (x (N+1, nx), u (N, nu), horizon T s) with its
    gains K (N, nu, nx) replayed on ``plant`` from x_init, at every one of its ``substeps``
    RK4 steps per interval (K None: at the nodes). None when the problem has no
    :class:`~mpc.world.constraint.CollisionConstraint` or the plan is not finite."""
    collision = problem.collision
    x, u = np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64)
    if not isinstance(collision, CollisionConstraint) or not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))
                                                              and np.isfinite(T)):
        return None
    N, nq = problem.steps, problem.nq
    X = None
    if K is not None:
        X = replay_with_feedback(plant, x, u, K, float(T) / N, substeps, x0=x_init, every_substep=True)
        along = f"feedback replay, {substeps} RK4 steps per interval"
    if X is None or not np.all(np.isfinite(X)):
        X, along = x, "nodes (no feedback replay)"
    times = np.linspace(0.0, float(T), X.shape[0])
    return Clearance(collision.closest_approach(X[:, :nq], times), X.shape[0], along)


def trajectory_clearance(collision: CollisionConstraint, t: Any, x: Any, along: str = "closed loop's samples") -> Clearance:
    """coal's smallest distance along states x (K, nx) (or configurations, the first nq
    entries of each row are used) at times t (K,), s: a closed loop's, say."""
    X = np.atleast_2d(np.asarray(x, dtype=np.float64))
    times = np.asarray(t, dtype=np.float64).reshape(-1)
    if times.shape[0] != X.shape[0]:
        raise ProblemError(f"t and x must have one row per sample, got {times.shape[0]} times and {X.shape[0]} states")
    return Clearance(collision.closest_approach(X[:, :collision.nq], times), X.shape[0], along)
