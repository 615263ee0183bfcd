r"""A posture that reaches a frame target clear of the obstacles: inverse kinematics under the
collision constraint.

An inverse-kinematics solution ignores the world: panda's posture for a point low over a
table can put a link into a box beside it. A plan starts from a guess that interpolates
to that posture and its cost pulls towards it, so :func:`clear_posture` moves it to the
nearest posture (in joint space) that still reaches the target and keeps every
primitive pair at least the margin apart:

.. math::
    \min_q \|q - q_\text{ik}\|^2 \;\text{s.t.}\; p(q) = p^\text{ref},\;
    [\operatorname{vee}(R_\text{ref}^\top R(q) - R(q)^\top R_\text{ref}) = 0,]\;
    d(q, s) \ge \text{margin},\; q_\text{min} \le q \le q_\text{max}

(IPOPT from q_ik, the frame's placement through the bridge). The orientation rows vanish
at R = R_ref (and at half turns, far from an inverse-kinematics start).
"""

from __future__ import annotations

import itertools
import logging
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from mpc.exceptions import ProblemError
from mpc.world.constraint import CollisionConstraint, contact_phrase
from mpc.world.distances import DistancePair
from toolkit.validation import as_matrix, as_vector

__all__ = ["RANDOM_STARTS", "ClearPosture", "clear_posture"]

logger = logging.getLogger(__name__)

#: Random starts of the search after the given ones, when those find no clear posture.
RANDOM_STARTS = 12


@dataclass(frozen=True)
class ClearPosture:
    """The result of :func:`clear_posture`.

    Attributes:
        q: the posture (nq,): the cleared one, or the given one when it was clear already
            or no clear posture was found.
        moved: whether q differs from the given posture.
        success: whether q keeps every pair at least the margin apart (or its distance at
            ``relative_to``) and reaches the target.
        min_distance: the primitives' smallest distance at q (m), and ``pair`` its pair;
            without success, the distance of the pair furthest below its bound instead.
        frame_error: ‖p(q) − p_ref‖ (m).
    """

    q: np.ndarray
    moved: bool
    success: bool
    min_distance: float
    pair: DistancePair | None
    frame_error: float


def clear_posture(collision: CollisionConstraint, q: Any, frame: str, position: Any, rotation: Any = None, *,
                  q_min: Any = None, q_max: Any = None, t: float = 0.0, starts: Any = (),
                  relative_to: Any = None, tol: float = 1e-6) -> ClearPosture:
    """The posture nearest to ``q`` (nq,) whose ``frame`` is at ``position`` (3,), m [with
    ``rotation`` (3, 3)] and whose primitives are ``collision.margin`` apart (obstacles at
    time t, s), inside [q_min, q_max]; q itself when it is clear already. The search starts
    from q and from each of ``starts`` (postures (nq,), e.g. the motion's start, clear of
    the obstacles), then, if none of those gives one, from up to :data:`RANDOM_STARTS` random
    postures inside the limits, and keeps the nearest clear posture found. When none is found the
    given q is returned (``success`` False, logged at INFO: the caller decides).

    ``relative_to``: the motion's start (nq,); a pair closer than the margin there keeps at
    least its distance there instead (as the transcription bounds it,
    :meth:`~mpc.transcription.multiple_shooting.MultipleShooting.constraint_bounds`): a
    primitive that always overlaps the margin, such as a shoulder's capsule over the table
    the robot stands on, does not make every posture unclear."""
    robot = collision.model.robot
    nq = collision.nq
    q = as_vector(q, nq, "q (posture)", error=ProblemError)
    position = as_vector(position, 3, "position (m)", error=ProblemError)
    R_ref = None if rotation is None else as_matrix(rotation, (3, 3), "rotation", error=ProblemError)
    s = collision.parameter_trajectory([t])[0]
    lower = np.full(collision.size, collision.margin)
    if relative_to is not None:
        start = as_vector(relative_to, nq, "relative_to (posture)", error=ProblemError)
        lower = np.minimum(lower, collision.distances(start, s))
    clear = lambda q_: bool(np.all(collision.distances(q_, s) >= lower - 1e-6))  # noqa: E731
    d0, pair0 = collision.distances.closest(q, s)
    fid = robot.frame_id(frame)
    placement = robot.symbolic.frame_placement(fid)
    p_now = np.asarray(placement(q)[0], dtype=np.float64).reshape(-1)
    if clear(q):
        return ClearPosture(q, False, True, d0, pair0, float(np.linalg.norm(p_now - position)))
    x = ca.SX.sym("q", nq)
    p_x, R_x = placement(x)
    task = [p_x - position]
    if R_ref is not None:
        E = ca.mtimes(R_ref.T, R_x) - ca.mtimes(R_x.T, R_ref)
        task.append(ca.vertcat(E[2, 1], E[0, 2], E[1, 0]))
    d = collision.function(x, s)
    g = ca.vertcat(*task, d)
    n_task = g.shape[0] - collision.size
    lo = np.full(nq, -np.inf) if q_min is None else as_vector(q_min, nq, "q_min", error=ProblemError)
    hi = np.full(nq, np.inf) if q_max is None else as_vector(q_max, nq, "q_max", error=ProblemError)
    solver = ca.nlpsol("clear_posture", "ipopt", {"x": x, "f": ca.sumsqr(x - q), "g": g},
                       {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": tol,
                        "ipopt.max_iter": 500})
    bounds = dict(lbx=lo, ubx=hi, lbg=np.concatenate([np.zeros(n_task), lower]),
                  ubg=np.concatenate([np.zeros(n_task), np.full(collision.size, np.inf)]))
    best: ClearPosture | None = None
    given = [q, *(np.asarray(s0, dtype=np.float64) for s0 in starts)]
    # Then random postures inside the limits (a fixed seed: the same answer every time), tried
    # only while nothing is found: a local solver can miss the way round an obstacle.
    rng = np.random.default_rng(0)
    finite = np.isfinite(lo) & np.isfinite(hi)
    random_starts = (np.where(finite, rng.uniform(np.where(finite, lo, -np.pi), np.where(finite, hi, np.pi)),
                              rng.uniform(-np.pi, np.pi, nq)) for _ in range(RANDOM_STARTS))
    for n, start in enumerate(itertools.chain(given, random_starts)):
        if best is not None and n >= len(given):
            break
        sol = solver(x0=np.clip(start, lo, hi), **bounds)
        q_new = np.asarray(sol["x"], dtype=np.float64).reshape(-1)
        d1, pair1 = collision.distances.closest(q_new, s)
        error = float(np.linalg.norm(np.asarray(placement(q_new)[0], dtype=np.float64).reshape(-1) - position))
        if solver.stats()["success"] and clear(q_new) and error <= 1e-5:
            found = ClearPosture(q_new, True, True, d1, pair1, error)
            if best is None or np.linalg.norm(q_new - q) < np.linalg.norm(best.q - q):
                best = found
    if best is not None:
        logger.info("the posture for the target is in collision (%s): moved by %.3g rad to one clear of it",
                    contact_phrase(pair0, d0), float(np.linalg.norm(best.q - q)))
        return best
    logger.info("no posture found that reaches the target clear of the obstacles (%s; last try: %s, %.3g m from "
                "the target)", solver.stats()["return_status"], contact_phrase(pair1, d1), error)
    d = collision.distances(q, s)
    worst = int(np.argmin(d - lower))
    return ClearPosture(q, False, False, float(d[worst]), collision.pairs[worst], float(np.linalg.norm(p_now - position)))
