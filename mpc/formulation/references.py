r"""References and disturbances: the numbers a compiled problem takes at run time.

Every transcription of an :class:`~mpc.formulation.problem.OptimalControlProblem` (the NLP of
:class:`~mpc.transcription.multiple_shooting.MultipleShooting`, the RTI's functions) takes its targets as
parameters, not as constants in the generated code, so a new target, a moving reference
or a disturbance estimate never recompiles. Per node k = 0..N the parameter holds

.. math::  r_k = (x^\text{ref}_k,\; u^\text{ref}_k,\; y^\text{ref}_k) \in
           \mathbb{R}^{n_x} \times \mathbb{R}^{n_u} \times \mathbb{R}^{n_y},

the state and input references and the objective's task reference (e.g. a frame
position, n_y = :attr:`~mpc.formulation.objectives.Objective.task_size`), followed once by the input
disturbance d (n_u) of the prediction model ẋ = f(x, u + d) (offset-free MPC) and by the
weights of a least-squares objective: w (one per residual row, l = Σ_i w_i r_i², default
1) and w_N (one per terminal residual row). The stage cost of interval k reads r_k, the
terminal cost and constraint r_N. A problem with a configuration constraint (obstacles:
:attr:`~mpc.formulation.problem.OptimalControlProblem.collision`) ends the vector with its
parameters at every node's time, s_0 … s_N (the obstacles' poses, n_s numbers per node),
so a moved or moving obstacle never recompiles either.

:class:`ReferenceLayout` is that vector's layout, :class:`HorizonReference` its numbers for one
horizon, :class:`ReferenceTrajectory` a reference over time that a controller samples a window of
at every step, :func:`reference_inputs` the inputs that hold a state reference
(gravity compensation at rest, inverse dynamics along a motion).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from mpc.exceptions import ProblemError
from mpc.formulation.model import DynamicModel
from toolkit.validation import as_positive, as_vector

__all__ = ["INPUT_REFERENCES", "HorizonReference", "ReferenceLayout", "ReferenceSchedule", "ReferenceTrajectory",
           "ScheduledReferences", "input_reference", "reference_inputs"]

#: How an input reference may be given: no torque reference (u_ref = 0, the seed's
#: objectives), the inputs that hold the state reference, or numbers.
INPUT_REFERENCES = ("zero", "hold")


@dataclass(frozen=True)
class ReferenceLayout:
    """Layout of the parameter vector p = [r_0, …, r_N, d, w, w_N, s_0, …, s_N] (see the
    module docstring; n_scene: the size of each s_k, 0 without a configuration constraint)."""

    nx: int
    nu: int
    ny: int
    steps: int
    n_weights: int = 0
    n_terminal_weights: int = 0
    n_scene: int = 0

    @property
    def n_node(self) -> int:
        """Entries per node: n_x + n_u + n_y."""
        return self.nx + self.nu + self.ny

    @property
    def size(self) -> int:
        return self._scene_start + self.n_scene * (self.steps + 1)

    @property
    def _d_start(self) -> int:
        return self.n_node * (self.steps + 1)

    @property
    def _scene_start(self) -> int:
        return self._d_start + self.nu + self.n_weights + self.n_terminal_weights

    def weights_symbolic(self, p: Any) -> tuple[Any, Any]:
        """(w (n_weights), w_N (n_terminal_weights)) of a symbolic p."""
        a = self._d_start + self.nu
        return p[a: a + self.n_weights], p[a + self.n_weights: self._scene_start]

    def weights(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(w, w_N) views of a numeric p."""
        a = self._d_start + self.nu
        return p[a: a + self.n_weights], p[a + self.n_weights: self._scene_start]

    def scene_symbolic(self, p: Any) -> Any:
        """The configuration constraint's parameters (n_scene, N+1) of a symbolic p (column k: s_k)."""
        return ca.reshape(p[self._scene_start: self.size], self.n_scene, self.steps + 1)

    def scene(self, p: np.ndarray) -> np.ndarray:
        """The configuration constraint's parameters of a numeric p as an (N+1, n_scene) view (row k: s_k)."""
        return p[self._scene_start: self.size].reshape(self.steps + 1, self.n_scene)

    def symbolic(self, p: Any) -> tuple[Any, Any, Any, Any]:
        """(X_ref (nx, N+1), U_ref (nu, N+1), Y_ref (ny, N+1), d (nu)) views of a symbolic p."""
        nx, nu, N = self.nx, self.nu, self.steps
        R = ca.reshape(p[: self.n_node * (N + 1)], self.n_node, N + 1)
        return R[:nx, :], R[nx: nx + nu, :], R[nx + nu:, :], p[self._d_start: self._d_start + nu]

    def nodes(self, p: np.ndarray) -> np.ndarray:
        """The node block of a numeric p as an (N+1, n_node) view (row k = r_k)."""
        return p[: self.n_node * (self.steps + 1)].reshape(self.steps + 1, self.n_node)

    def disturbance(self, p: np.ndarray) -> np.ndarray:
        """The disturbance d (nu,) of a numeric p, as a view."""
        return p[self._d_start: self._d_start + self.nu]

    def unpack(self, p: np.ndarray) -> "HorizonReference":
        """The references of a numeric p (copies)."""
        R = self.nodes(p)
        nx, nu = self.nx, self.nu
        return HorizonReference(R[:, :nx].copy(), R[:, nx: nx + nu].copy(), R[:, nx + nu:].copy())


@dataclass(frozen=True)
class HorizonReference:
    """The references over one horizon: x (N+1, nx), u (N+1, nu), task (N+1, ny)
    (node N's input reference is not used)."""

    x: np.ndarray
    u: np.ndarray
    task: np.ndarray

    def pack(self, layout: ReferenceLayout, disturbance: np.ndarray | None = None,
             out: np.ndarray | None = None) -> np.ndarray:
        """The parameter vector p (layout.size,) with the given disturbance (default 0); a new
        p gets unit weights, ``out`` keeps its own."""
        if out is None:
            p = np.zeros(layout.size)
            for w in layout.weights(p):
                w[:] = 1.0
        else:
            p = out
        R = layout.nodes(p)
        nx, nu = layout.nx, layout.nu
        R[:, :nx], R[:, nx: nx + nu], R[:, nx + nu:] = self.x, self.u, self.task
        layout.disturbance(p)[:] = 0.0 if disturbance is None else disturbance
        return p


def reference_inputs(model: DynamicModel, X: np.ndarray, dt: float | None = None) -> np.ndarray:
    r"""The inputs that realise a state trajectory X (K, nx) on the model: u_k with
    f(x_k, u_k)'s acceleration = the trajectory's (central differences of its velocities
    over dt (s); zero for a single state, i.e. the holding input at rest).

    The acceleration of ẋ = f(x, u) is affine in u (a = a₀(x) + B(x) u, as ABA's
    M(q)⁻¹(u − C v − g)), so each u_k is one least-squares solve; for a robot at rest it
    is the gravity torque g(q).
    """
    X = np.atleast_2d(np.asarray(X, dtype=np.float64))
    K, n, nu = X.shape[0], model.nq, model.nu
    if X.shape[1] != model.nx or not np.all(np.isfinite(X)):
        raise ProblemError(f"reference states must be finite rows of {model.nx} numbers, got shape {X.shape}")
    if K > 1 and np.all(X == X[0]) and not np.any(X[0, n:]):  # a rest set point: one solve
        return np.tile(reference_inputs(model, X[:1]), (K, 1))
    if K > 1:
        dt = as_positive(dt, "dt (s)", error=ProblemError)
        A = np.gradient(X[:, n:], dt, axis=0)
    else:
        A = np.zeros((K, n))
    f = model.f.map(K)
    a0 = np.array(f(X.T, np.zeros((nu, K))))[n:, :]
    B = np.stack([np.array(f(X.T, np.tile(e[:, None], (1, K))))[n:, :] - a0 for e in np.eye(nu)], axis=-1)
    rhs = A.T - a0  # (n, K)
    return np.stack([np.linalg.lstsq(B[:, k, :], rhs[:, k], rcond=None)[0] for k in range(K)])


def input_reference(model: DynamicModel, spec: Any, X: np.ndarray, dt: float | None) -> np.ndarray:
    """u_ref (K, nu) for state references X (K, nx) from a spec: None or 'zero' (0),
    'hold' (:func:`reference_inputs`), or numbers (nu,) or (K, nu) in N m."""
    K, nu = X.shape[0], model.nu
    if spec is None or (isinstance(spec, str) and spec == "zero"):
        return np.zeros((K, nu))
    if isinstance(spec, str):
        if spec != "hold":
            raise ProblemError(f"u_ref must be one of {', '.join(INPUT_REFERENCES)} or numbers, got '{spec}'")
        return reference_inputs(model, X, dt)
    try:
        U = np.asarray(spec, dtype=np.float64)
    except (TypeError, ValueError):
        raise ProblemError(f"u_ref must be 'zero', 'hold' or numbers (N m), got {spec!r}") from None
    if U.shape == (nu,):
        U = np.tile(U, (K, 1))
    if U.shape != (K, nu) or not np.all(np.isfinite(U)):
        raise ProblemError(f"u_ref must be finite with shape ({nu},) or ({K}, {nu}), got shape {U.shape}")
    return U


@dataclass
class ReferenceTrajectory:
    """A reference over time for a controller: rows sampled every ``dt`` seconds from t = 0.

    Attributes:
        dt: sampling period of the rows (s), the controller's.
        x: state references (K, nx); u: input references (K, nu); task: task references
            (K, ny). Past the last row the last one holds (a set point at the end).
    """

    dt: float
    x: np.ndarray
    u: np.ndarray
    task: np.ndarray

    def __post_init__(self) -> None:
        self.dt = as_positive(self.dt, "dt (s)", error=ProblemError)
        self.x = np.atleast_2d(np.asarray(self.x, dtype=np.float64))
        K = self.x.shape[0]
        self.u = np.asarray(self.u, dtype=np.float64).reshape(K, -1)
        self.task = np.asarray(self.task, dtype=np.float64).reshape(K, -1)
        for name, a in (("x", self.x), ("u", self.u), ("task", self.task)):
            if not np.all(np.isfinite(a)):
                raise ProblemError(f"trajectory {name} must be finite")

    @classmethod
    def from_states(cls, model: DynamicModel, dt: float, X: np.ndarray, u_ref: Any = "hold",
                    task: np.ndarray | None = None) -> "ReferenceTrajectory":
        """A state trajectory X (K, nx) sampled every dt, with its inputs (``u_ref`` as for
        :func:`input_reference`: 'hold' gives the inverse dynamics along the motion)."""
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        U = input_reference(model, u_ref, X, dt)
        return cls(dt, X, U, np.zeros((X.shape[0], 0)) if task is None else task)

    @property
    def duration(self) -> float:
        return (self.x.shape[0] - 1) * self.dt

    def window(self, t: float, steps: int) -> HorizonReference:
        """The references at t, t + dt, …, t + N dt (N = ``steps``)."""
        j = int(round(t / self.dt))
        idx = np.clip(np.arange(j, j + steps + 1), 0, self.x.shape[0] - 1)
        return HorizonReference(self.x[idx], self.u[idx], self.task[idx])

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x_ref, u_ref, task_ref) at time t (the nearest row, held past the end)."""
        j = min(max(int(round(t / self.dt)), 0), self.x.shape[0] - 1)
        return self.x[j], self.u[j], self.task[j]


class ReferenceSchedule:
    """What a receding-horizon controller tracks: its parameter vector at each instant.

    Holds a set point (:meth:`set_target`) or a :class:`ReferenceTrajectory` (:meth:`set_trajectory`)
    and writes, for the horizon starting at time t, the references and the input
    disturbance estimate d into one preallocated vector (:meth:`parameters`). The input
    references are shifted by −d: the cost is on the torque the model sees, u + d, so a
    disturbance estimate moves the torque that holds a target instead of opposing it.
    """

    def __init__(self, problem: Any):
        self.problem = problem
        self.layout: ReferenceLayout = problem.reference_layout
        self.p = np.zeros(self.layout.size)
        self._nodes = self.layout.nodes(self.p)
        self._trajectory: ReferenceTrajectory | None = None
        self._fixed = problem.parameters()
        np.copyto(self.p, self._fixed)
        self._fixed_u = self.layout.nodes(self._fixed)[:, self.layout.nx: self.layout.nx + self.layout.nu].copy()

    def set_target(self, xf: np.ndarray) -> None:
        """A new set point x_f (the problem's input reference for it, e.g. its holding torque)."""
        w, wN = (a.copy() for a in self.layout.weights(self._fixed))
        self._fixed = self.problem.parameters(self.problem.reference(xf))
        self.layout.weights(self._fixed)[0][:], self.layout.weights(self._fixed)[1][:] = w, wN
        self._fixed_u = self.layout.nodes(self._fixed)[:, self.layout.nx: self.layout.nx + self.layout.nu].copy()
        self._trajectory = None

    def set_weights(self, stage: Any = None, terminal: Any = None) -> None:
        """Multipliers of the least-squares weights (one per residual row, > 0 finite; None
        keeps the current ones): l = Σ_i w_i r_i² (for an LQR with diagonal Q, R the rows are
        x's then u's, so w scales Q_ii then R_ii), V_f likewise with w_N."""
        lay = self.layout
        for value, (n, index, name) in ((stage, (lay.n_weights, 0, "stage weights")),
                                        (terminal, (lay.n_terminal_weights, 1, "terminal weights"))):
            if value is None:
                continue
            w = np.broadcast_to(np.asarray(value, dtype=np.float64), (n,)) if np.ndim(value) == 0 else \
                np.asarray(value, dtype=np.float64)
            if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w < 0):
                raise ProblemError(f"{name} must be {n} finite numbers >= 0 (one per residual row), got {value!r}")
            lay.weights(self._fixed)[index][:] = w
            lay.weights(self.p)[index][:] = w

    def set_trajectory(self, trajectory: ReferenceTrajectory) -> None:
        """Track a :class:`ReferenceTrajectory` sampled at the controller's period."""
        lay = self.layout
        if not isinstance(trajectory, ReferenceTrajectory):
            raise ProblemError(f"the reference must be an mpc.formulation.references.ReferenceTrajectory, got {type(trajectory).__name__}")
        shapes = (trajectory.x.shape[1], trajectory.u.shape[1], trajectory.task.shape[1])
        if shapes != (lay.nx, lay.nu, lay.ny):
            raise ProblemError(f"the trajectory has (x, u, task) widths {shapes}, the problem needs "
                               f"{(lay.nx, lay.nu, lay.ny)}")
        if not np.isclose(trajectory.dt, self.problem.dt, rtol=1e-9, atol=0.0):
            raise ProblemError(f"the trajectory is sampled every {trajectory.dt} s, the controller every "
                               f"{self.problem.dt} s")
        self._trajectory = trajectory

    def parameters(self, t: float, disturbance: np.ndarray | None = None) -> np.ndarray:
        """p for the horizon starting at t (s) with the disturbance d (N m; default 0), and
        moving obstacles where they are at t + k Δt, written into :attr:`p` (the same array
        at every call)."""
        lay, nx, nu = self.layout, self.layout.nx, self.layout.nu
        if self._trajectory is None:
            np.copyto(self.p, self._fixed)
            u = self._nodes[:, nx: nx + nu]
            if disturbance is not None:
                np.subtract(self._fixed_u, disturbance, out=u)
                lay.disturbance(self.p)[:] = disturbance
        else:
            ref = self._trajectory.window(t, lay.steps)
            ref.pack(lay, disturbance, out=self.p)
            if disturbance is not None:
                self._nodes[:, nx: nx + nu] -= disturbance
        collision = getattr(self.problem, "collision", None)
        if collision is not None and collision.moving:
            lay.scene(self.p)[:] = self.problem.scene_parameters(t)
        return self.p

    def target_at(self, t: float) -> np.ndarray:
        """The state reference at time t (the set point, or the trajectory's state)."""
        if self._trajectory is None:
            return self.layout.nodes(self._fixed)[0, : self.layout.nx].copy()
        return self._trajectory.at(t)[0].copy()

    def references_at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x_ref, u_ref, task_ref) at time t, without the disturbance shift (for costs and errors)."""
        if self._trajectory is None:
            node = self.layout.nodes(self._fixed)[0]
            return node[: self.layout.nx].copy(), self._fixed_u[0].copy(), node[self.layout.nx + self.layout.nu:].copy()
        x, u, task = self._trajectory.at(t)
        return x.copy(), u.copy(), task.copy()


class ScheduledReferences:
    """What a receding-horizon controller says about its references, once for the NMPC and
    the RTI: set them (no recompilation) and read them back. The controller has
    ``problem``, ``schedule`` (a :class:`ReferenceSchedule`) and ``estimator`` (a
    :class:`~mpc.control.offset_free.DisturbanceEstimator` or None); :meth:`_parameters_changed`
    is its hook for work the new parameters need (the RTI re-prepares its QP)."""

    problem: Any
    schedule: ReferenceSchedule
    estimator: Any

    def set_target(self, xf: np.ndarray) -> None:
        """Steer to a new set point x_f from the next step on."""
        self.schedule.set_target(as_vector(xf, self.problem.nx, "xf", error=ProblemError))
        self._parameters_changed()

    def set_reference(self, reference: ReferenceTrajectory) -> None:
        """Track a reference :class:`ReferenceTrajectory` (time 0 = the controller's t = 0)."""
        self.schedule.set_trajectory(reference)
        self._parameters_changed()

    def set_weights(self, stage: Any = None, terminal: Any = None) -> None:
        """Multipliers of the least-squares weights from the next step on
        (:meth:`ReferenceSchedule.set_weights`)."""
        self.schedule.set_weights(stage, terminal)
        self._parameters_changed()

    def target_at(self, t: float) -> np.ndarray:
        """The state reference at time t (s)."""
        return self.schedule.target_at(t)

    def references_at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x_ref, u_ref, task_ref) at time t (s)."""
        return self.schedule.references_at(t)

    @property
    def disturbance(self) -> np.ndarray:
        """The current input-disturbance estimate (N m; zeros without offset-free MPC)."""
        return np.zeros(self.problem.nu) if self.estimator is None else self.estimator.d.copy()

    def _parameters_changed(self) -> None:
        """Called after a setter: nothing to do unless the controller prepares ahead."""
