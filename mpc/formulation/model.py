r"""Dynamic models: ẋ = f(x, u) with its dimensions and limits, for the problem descriptions.

A :class:`DynamicModel` is what a transcription, an NLP solver and the RTI need to know
of a system: the state x = (q, v) ∈ ℝ^{2n} (rad or m, rad/s or m/s), the input u ∈ ℝ^{n_u}
(N m or N), the CasADi function f, the bounds |u| ≤ u_max, |v| ≤ v_max, q_min ≤ q ≤ q_max,
and the acceleration's derivatives (for the RTI's sensitivities). It is built from a
:class:`~toolkit.robot.Robot` (f = (v, ABA(q, v, u)), Pinocchio's through the bridge) by
:func:`robot_model`, or from any other system by giving f (e.g. the 6-PGK platform's
reduced dynamics, :func:`mpc.presets.pgk6.platform_model`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np

from mpc.exceptions import ProblemError
from toolkit import dynamics
from toolkit.integrators import discrete_dynamics
from toolkit.robot import Robot
from toolkit.validation import as_int, as_per_component, as_rows, as_vector

__all__ = ["LIMITS", "MAX_INPUT_MAGNITUDE", "MAX_STATE_MAGNITUDE", "DynamicModel", "check_state_magnitude",
           "continuous_dynamics", "robot_acceleration_derivatives", "robot_model"]

LIMITS = ("u_max", "v_max", "q_min", "q_max")
#: The largest magnitude of a state component (rad, m, rad/s or m/s): orders of magnitude
#: beyond any robot's, and far below where the solvers' squares and sums overflow.
MAX_STATE_MAGNITUDE = 1e6
#: The largest input bound (N m or N): orders of magnitude beyond any robot's actuators; a
#: bound that large scales the torque cost to nothing and the solvers spin.
MAX_INPUT_MAGNITUDE = 1e6


def check_state_magnitude(x: np.ndarray, name: str) -> np.ndarray:
    """``x`` (a state, or states as rows) if every component is within ±:data:`MAX_STATE_MAGNITUDE`;
    else :class:`ProblemError` naming the first component beyond it. A state like that is
    a typo or a sensor fault: handed to a solver it overflows (and the solver spins)."""
    magnitude = np.abs(x)
    if magnitude.size == 0 or magnitude.max() <= MAX_STATE_MAGNITUDE:  # the common case, once per controller step
        return x
    big = np.argwhere(magnitude > MAX_STATE_MAGNITUDE)
    if big.size:
        index = tuple(int(i) for i in big[0])
        where = ", ".join(str(i) for i in index)
        raise ProblemError(f"{name}[{where}] = {x[index]:.3g} is beyond any physical state "
                           f"(|x| <= {MAX_STATE_MAGNITUDE:g} in rad, m, rad/s or m/s)")
    return x


def _per_component(value: Any, n: int, name: str) -> np.ndarray | None:
    """None, or a float64 (n,) vector from a scalar or a sequence (NaN refused, ±inf kept:
    a bound may be infinite)."""
    return None if value is None else as_per_component(value, n, name, allow_inf=True, error=ProblemError)


def continuous_dynamics(robot: Robot) -> ca.Function:
    """ẋ = f(x, u) = (v, ABA(q, v, u)) of a robot with nq == nv, as a CasADi SX Function."""
    n = robot.nv
    x = ca.SX.sym("x", 2 * n)
    u = ca.SX.sym("u", n)
    a = dynamics.forward_dynamics(robot)(x[:n], x[n:], u)
    return ca.Function("f", [x, u], [ca.vertcat(x[n:], a)], ["x", "u"], ["xdot"])


def robot_acceleration_derivatives(robot: Robot) -> ca.Function:
    """(q, v, τ) -> (a, ∂a/∂(q, v), ∂a/∂τ) from Pinocchio's analytic ABA derivatives (SX,
    kept as a call; ``toolkit.dynamics.forward_dynamics_derivatives``): about a third of the
    operations of CasADi's AD through ABA, ∂a/∂τ = M⁻¹.
    """
    n = robot.nv
    q, v, tau = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("tau", n)
    acc, da_dq, da_dv, Minv = dynamics.forward_dynamics_derivatives(robot)(q, v, tau)
    return ca.Function("aba_derivatives", [q, v, tau], [acc, ca.horzcat(da_dq, da_dv), Minv], ["q", "v", "tau"],
                       ["a", "da_dqv", "da_dtau"], {"never_inline": True})


@dataclass(frozen=True)
class DynamicModel:
    """ẋ = f(x, u) on x = (q, v) with n positions and n velocities, and its limits.

    Attributes:
        name: what the model is (for messages and results).
        f: CasADi Function (x (2n,), u (n_u,)) -> ẋ (2n,) with ẋ[:n] = v.
        u_max: input bound |u_i| ≤ u_max_i (n_u,), positive and finite (N m or N).
        v_max: velocity bound (n,), or None (unbounded).
        q_min, q_max: position bounds (n,), ±inf allowed, or None.
        acceleration_derivatives: (q, v, u) -> (a, ∂a/∂(q, v), ∂a/∂u) as a CasADi Function,
            or None: then :meth:`derivatives` differentiates f.
        source: the object the model describes (a Robot, a parallel robot, ...), for plants
            and animations; the model itself never looks into it.
    """

    name: str
    f: ca.Function
    u_max: Any
    v_max: Any = None
    q_min: Any = None
    q_max: Any = None
    acceleration_derivatives: ca.Function | None = field(default=None, repr=False)
    source: Any = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        f = self.f
        if not isinstance(f, ca.Function) or f.n_in() != 2 or f.n_out() != 1:
            raise ProblemError(f"model '{self.name}': f must be a CasADi Function (x, u) -> xdot")
        nx, nu = f.size1_in(0), f.size1_in(1)
        if nx % 2 or f.size1_out(0) != nx or f.size2_in(0) != 1 or f.size2_in(1) != 1:
            raise ProblemError(f"model '{self.name}': f must map x (2n,) and u (nu,) to xdot (2n,), "
                               f"got inputs {f.size_in(0)}, {f.size_in(1)} and output {f.size_out(0)}")
        n = nx // 2
        u_max = _per_component(self.u_max, nu, "u_max")
        if u_max is None or not np.all(np.isfinite(u_max)) or np.any(u_max <= 0):
            raise ProblemError(f"model '{self.name}': u_max must be positive and finite for every input, got {u_max}")
        if np.any(u_max > MAX_INPUT_MAGNITUDE):
            i = int(np.argmax(u_max))
            raise ProblemError(f"model '{self.name}': u_max[{i}] = {u_max[i]:.3g} is beyond any actuator (at most "
                               f"{MAX_INPUT_MAGNITUDE:g} N m or N): give smaller bounds (pinmpc: --u-max)")
        v_max = _per_component(self.v_max, n, "v_max")
        if v_max is not None and np.any(v_max <= 0):
            raise ProblemError(f"model '{self.name}': v_max must be positive, got {v_max}")
        q_min, q_max = _per_component(self.q_min, n, "q_min"), _per_component(self.q_max, n, "q_max")
        if q_min is not None and q_max is not None and np.any(q_min >= q_max):
            raise ProblemError(f"model '{self.name}': q_min must be below q_max, got {q_min} and {q_max}")
        for key, value in zip(LIMITS, (u_max, v_max, q_min, q_max)):
            object.__setattr__(self, key, value)

    # -- dimensions ---------------------------------------------------------------
    @property
    def nx(self) -> int:
        return self.f.size1_in(0)

    @property
    def nu(self) -> int:
        return self.f.size1_in(1)

    @property
    def nq(self) -> int:
        """Number of positions (= velocities): x = (q, v)."""
        return self.nx // 2

    @property
    def robot(self) -> Robot | None:
        """The robot the model was built from, if it was built from one."""
        return self.source if isinstance(self.source, Robot) else None

    # -- limits -------------------------------------------------------------------
    def with_limits(self, **limits: Any) -> "DynamicModel":
        """A copy with some of u_max, v_max, q_min, q_max replaced (None removes a bound,
        except u_max)."""
        unknown = set(limits) - set(LIMITS)
        if unknown:
            raise ProblemError(f"unknown limit(s) {sorted(unknown)}: choose among {', '.join(LIMITS)}")
        return replace(self, **limits)

    def state_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(x_lo, x_hi) (2n,) from the position and velocity bounds (±inf where none)."""
        n = self.nq
        lo, hi = np.full(self.nx, -np.inf), np.full(self.nx, np.inf)
        if self.v_max is not None:
            lo[n:], hi[n:] = -self.v_max, self.v_max
        if self.q_min is not None:
            lo[:n] = self.q_min
        if self.q_max is not None:
            hi[:n] = self.q_max
        return lo, hi

    def state_violation(self, x: np.ndarray) -> float:
        """How far a state lies outside the state bounds (0 inside)."""
        lo, hi = self.state_bounds()
        return float(np.max(np.maximum(np.maximum(lo - x, x - hi), 0.0)))

    # -- numbers from f -----------------------------------------------------------
    def derivatives(self) -> ca.Function:
        """(q, v, u) -> (a, ∂a/∂(q, v), ∂a/∂u): the given function, else f's by AD (SX)."""
        if self.acceleration_derivatives is not None:
            return self.acceleration_derivatives
        n, nu = self.nq, self.nu
        q, v, u = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("u", nu)
        acc = self.f(ca.vertcat(q, v), u)[n:]
        return ca.Function("f_derivatives", [q, v, u], [acc, ca.jacobian(acc, ca.vertcat(q, v)), ca.jacobian(acc, u)],
                           ["q", "v", "u"], ["a", "da_dqv", "da_du"])

    def holding_control(self, q: np.ndarray) -> np.ndarray:
        """The input that holds the system at rest at q: u with f((q, 0), u) = 0 (gravity
        compensation for a robot), :meth:`input_for_acceleration` at rest."""
        n = self.nq
        x = np.concatenate([as_vector(q, n, "q", error=ProblemError), np.zeros(n)])
        return self.input_for_acceleration(x, np.zeros(n))

    def input_for_acceleration(self, x: np.ndarray, a: np.ndarray) -> np.ndarray:
        """The input u that gives the acceleration ``a`` (n,) at the state x: f(x, u)[n:] = a
        (the inverse dynamics through f, M(q) a + h(q, q̇) for a robot). The acceleration is
        affine in u: one linear solve (least squares when n_u != n)."""
        n = self.nq
        x = as_vector(x, self.nx, "x", error=ProblemError)
        a = as_vector(a, n, "a", error=ProblemError)
        a0 = np.array(self.f(x, np.zeros(self.nu))).reshape(-1)[n:]
        B = np.column_stack([np.array(self.f(x, e)).reshape(-1)[n:] - a0 for e in np.eye(self.nu)])
        return np.linalg.lstsq(B, a - a0, rcond=None)[0]

    def replay(self, x0: np.ndarray, u: np.ndarray, dt: float | np.ndarray, substeps: int = 50) -> np.ndarray:
        """States (N+1, nx) reached by piecewise-constant inputs u (N, nu), each held dt
        (s, scalar or (N,)), from x0: ``substeps`` RK4 steps of f per interval."""
        u = as_rows(u, self.nu, "u (N m)", error=ProblemError)
        N = u.shape[0]
        x0 = as_vector(x0, self.nx, "x0", error=ProblemError)
        substeps = as_int(substeps, "substeps", minimum=1, error=ProblemError)
        dts = as_per_component(dt, N, "dt (s)", error=ProblemError)
        if np.any(dts <= 0):
            raise ProblemError(f"dt must be positive hold times (s), got {dt!r}")
        if N == 0:
            return x0[None, :].copy()
        F = discrete_dynamics(self.f, "rk4", substeps).mapaccum(N)
        dts = dts.reshape(1, N)
        return np.vstack([x0, np.array(F(x0, u.T, dts)).T])


def robot_model(robot: Robot, *, u_max: Any = None, v_max: Any = None, q_min: Any = None,
                q_max: Any = None) -> DynamicModel:
    """The model ẋ = (v, ABA(q, v, u)) of a fixed-base robot (nq == nv).

    ``u_max`` defaults to the URDF's effort limits; ``v_max``, ``q_min``, ``q_max`` default
    to no bound (pass ``robot.model.velocityLimit`` etc. for the URDF's).
    """
    if not isinstance(robot, Robot):
        raise ProblemError(f"robot must be a toolkit.robot.Robot, got {type(robot).__name__}")
    if robot.nq != robot.nv:  # continuous joints are already in their angle chart (toolkit.continuous_joints)
        raise ProblemError(f"robot '{robot.name}' has nq = {robot.nq} != nv = {robot.nv}, joints "
                           f"{', '.join(robot.non_vector_joints)}: the state x = (q, v) must live in a vector space "
                           "(fixed-base robots only; free flyers and spherical joints are not supported)")
    if u_max is None:
        u_max = np.asarray(robot.model.effortLimit, dtype=np.float64)
        missing = [name for name, u in zip(robot.joint_names, u_max) if not (np.isfinite(u) and u > 0)]
        if missing:
            raise ProblemError(f"robot '{robot.name}' has no effort limit for joint(s) {', '.join(missing)} in its "
                               "URDF: give the torque bounds (u_max=..., pinmpc: --u-max)")
    return DynamicModel(name=robot.name, f=continuous_dynamics(robot), u_max=u_max, v_max=v_max, q_min=q_min,
                        q_max=q_max, acceleration_derivatives=robot_acceleration_derivatives(robot), source=robot)
