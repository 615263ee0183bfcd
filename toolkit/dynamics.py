r"""Rigid-body dynamics of a :class:`~toolkit.robot.Robot`, numeric or symbolic, one API.

Each function takes the robot and its state. Given numbers it returns float64 arrays
computed by Pinocchio's recursive algorithms; given CasADi symbols (SX/MX/DM) it returns
CasADi expressions of the same algorithms (generated through the bridge); given no state
it returns the CasADi Function itself::

    M = mass_matrix(robot, q)          # ndarray (nv, nv)
    f = mass_matrix(robot)             # casadi.Function q -> M
    M_sym = mass_matrix(robot, q_sx)   # casadi.SX

Equations of motion, with optional joint friction and an external wrench on a frame:

.. math::  M(q)\,\dot v + C(q, v)\,v + G(q) = \tau - F_v v - F_s\,\mathrm{sgn}(v) + J(q)^T h

Units: SI throughout (rad, m, s, kg, N m, N).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from .exceptions import ParameterError
from .robot import Robot
from .symbolic import REFERENCE_FRAMES
from .validation import as_nonnegative, as_per_component, as_vector, check_symbolic_size

__all__ = ["ExternalWrench", "JointFriction", "coriolis_matrix", "difference", "external_torque", "forward_dynamics",
           "forward_dynamics_derivatives", "frame_jacobian", "frame_placement", "gravity", "integrate",
           "inverse_dynamics", "inverse_dynamics_derivatives", "kinetic_energy", "mass_matrix", "nonlinear_effects",
           "potential_energy", "state_derivative"]

CasadiType = (ca.SX, ca.MX, ca.DM)
_PIN_REFERENCE = {
    "world": pin.ReferenceFrame.WORLD,
    "local": pin.ReferenceFrame.LOCAL,
    "local_world_aligned": pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
}


def _symbolic(*values: Any) -> bool:
    return any(isinstance(x, CasadiType) for x in values)


@dataclass(frozen=True)
class JointFriction:
    """Joint friction τ_f = F_v v + F_s sgn(v) (Siciliano's model, seed 001 §4.1).

    Attributes:
        viscous: F_v per joint (N m s/rad), scalar or (nv,).
        coulomb: F_s per joint (N m), scalar or (nv,).
        smoothing: velocity scale ε (rad/s) of the smooth sign tanh(v/ε) used for
            optimisation; 0 keeps the sharp sign (for the plant).
    """

    viscous: float | Sequence[float] | np.ndarray = 0.0
    coulomb: float | Sequence[float] | np.ndarray = 0.0
    smoothing: float = 0.0

    def __post_init__(self) -> None:
        for name in ("viscous", "coulomb"):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ParameterError(f"JointFriction.{name} must be finite and non-negative, got {arr}")
        object.__setattr__(self, "smoothing", as_nonnegative(self.smoothing, "JointFriction.smoothing (rad/s)"))

    def torque(self, v: Any, nv: int) -> Any:
        """Friction torque opposing the motion, for numeric or CasADi ``v``."""
        fv = as_per_component(self.viscous, nv, "JointFriction.viscous (N m s/rad)")
        fs = as_per_component(self.coulomb, nv, "JointFriction.coulomb (N m)")
        if _symbolic(v):
            sgn = ca.tanh(v / self.smoothing) if self.smoothing > 0 else ca.sign(v)
            return ca.DM(fv) * v + ca.DM(fs) * sgn
        sgn = np.tanh(v / self.smoothing) if self.smoothing > 0 else np.sign(v)
        return fv * v + fs * sgn


@dataclass(frozen=True)
class ExternalWrench:
    """A wrench h = (force N, torque N m) that the environment applies to the robot at a frame.

    Its joint torque is τ_ext = J(q)ᵀ h with J the frame Jacobian in ``reference``
    (default: at the frame origin, axes aligned with the world). Siciliano's h_e is the
    wrench the end effector exerts on the environment, i.e. −h.
    """

    frame: str | int
    wrench: Sequence[float] | np.ndarray
    reference: str = "local_world_aligned"

    def __post_init__(self) -> None:
        as_vector(self.wrench, 6, "ExternalWrench.wrench")
        if self.reference not in REFERENCE_FRAMES:
            raise ParameterError(f"ExternalWrench.reference must be one of {sorted(REFERENCE_FRAMES)}")

    def joint_torque(self, robot: Robot, q: Any) -> Any:
        h = as_vector(self.wrench, 6, "ExternalWrench.wrench")
        return frame_jacobian(robot, q, self.frame, self.reference).T @ (ca.DM(h) if _symbolic(q) else h)


def _q(robot: Robot, q: Any, name: str = "q") -> Any:
    """q checked: a finite (nq,) vector, or a CasADi argument of nq rows."""
    return check_symbolic_size(q, robot.nq, name) if _symbolic(q) else as_vector(q, robot.nq, name)


def _v(robot: Robot, v: Any, name: str = "v") -> Any:
    """A velocity-sized argument (v, a, tau) checked like :func:`_q`, with nv rows."""
    return check_symbolic_size(v, robot.nv, name) if _symbolic(v) else as_vector(v, robot.nv, name)


def _sym_args(robot: Robot, q: Any, *vs: tuple[Any, str]) -> None:
    """Check the sizes of the arguments of a symbolic call (numbers among them too): CasADi's
    own error names neither the argument nor the expected size."""
    check_symbolic_size(q, robot.nq, "q")
    for value, name in vs:
        check_symbolic_size(value, robot.nv, name)


def _symmetric(M: np.ndarray) -> np.ndarray:
    upper = np.triu(M)
    return upper + np.triu(M, 1).T


def mass_matrix(robot: Robot, q: Any = None) -> Any:
    """Joint-space inertia matrix M(q) (CRBA, armature included), (nv, nv)."""
    if q is None:
        return robot.symbolic.crba()
    if _symbolic(q):
        return robot.symbolic.crba()(_q(robot, q))
    M = pin.crba(robot.model, robot.data, _q(robot, q))
    return _symmetric(np.array(M, dtype=np.float64))


def coriolis_matrix(robot: Robot, q: Any = None, v: Any = None) -> Any:
    """Coriolis/centrifugal matrix C(q, v), with Ṁ − 2C skew-symmetric, (nv, nv)."""
    if q is None:
        return robot.symbolic.coriolis()
    if _symbolic(q, v):
        _sym_args(robot, q, (v, "v"))
        return robot.symbolic.coriolis()(q, v)
    return np.array(pin.computeCoriolisMatrix(robot.model, robot.data, _q(robot, q), _v(robot, v)))


def gravity(robot: Robot, q: Any = None) -> Any:
    """Generalized gravity G(q) = ∂U/∂q, (nv,)."""
    if q is None:
        return robot.symbolic.gravity()
    if _symbolic(q):
        return robot.symbolic.gravity()(_q(robot, q))
    return np.array(pin.computeGeneralizedGravity(robot.model, robot.data, _q(robot, q)))


def nonlinear_effects(robot: Robot, q: Any = None, v: Any = None) -> Any:
    """Nonlinear effects h(q, v) = C(q, v) v + G(q), (nv,)."""
    if q is None:
        return robot.symbolic.nle()
    if _symbolic(q, v):
        _sym_args(robot, q, (v, "v"))
        return robot.symbolic.nle()(q, v)
    return np.array(pin.nonLinearEffects(robot.model, robot.data, _q(robot, q), _v(robot, v)))


def external_torque(
    robot: Robot, q: Any, v: Any, friction: JointFriction | None, wrench: ExternalWrench | Sequence[ExternalWrench] | None
) -> Any:
    """τ_ext = −τ_f + Σ Jᵀ h (N m), or None when there is nothing to add."""
    total = None
    if friction is not None:
        if not isinstance(friction, JointFriction):
            raise ParameterError(f"friction must be a toolkit.dynamics.JointFriction, got {type(friction).__name__}")
        total = -friction.torque(v, robot.nv)
    wrenches = [] if wrench is None else ([wrench] if isinstance(wrench, ExternalWrench) else list(wrench))
    for w in wrenches:
        if not isinstance(w, ExternalWrench):
            raise ParameterError(f"wrench must be a toolkit.dynamics.ExternalWrench or a sequence of them, "
                                 f"got {type(w).__name__}")
        tw = w.joint_torque(robot, q)
        total = tw if total is None else total + tw
    return total


def inverse_dynamics(
    robot: Robot,
    q: Any = None,
    v: Any = None,
    a: Any = None,
    *,
    friction: JointFriction | None = None,
    wrench: ExternalWrench | Sequence[ExternalWrench] | None = None,
) -> Any:
    """Joint torques τ = RNEA(q, v, a) + τ_f(v) − Σ Jᵀ h that produce acceleration ``a``."""
    if q is None:
        if friction is not None or wrench is not None:
            raise ParameterError("give q, v, a (numbers or CasADi symbols) to include friction or a wrench")
        return robot.symbolic.rnea()
    if _symbolic(q, v, a):
        _sym_args(robot, q, (v, "v"), (a, "a"))
        tau = robot.symbolic.rnea()(q, v, a)
    else:
        q, v, a = _q(robot, q), _v(robot, v), _v(robot, a, "a")
        tau = np.array(pin.rnea(robot.model, robot.data, q, v, a))
    ext = external_torque(robot, q, v, friction, wrench)
    return tau if ext is None else tau - ext


def forward_dynamics(
    robot: Robot,
    q: Any = None,
    v: Any = None,
    tau: Any = None,
    *,
    friction: JointFriction | None = None,
    wrench: ExternalWrench | Sequence[ExternalWrench] | None = None,
) -> Any:
    """Joint accelerations a = ABA(q, v, τ − τ_f(v) + Σ Jᵀ h) = M⁻¹(τ_total − C v − G)."""
    if q is None:
        if friction is not None or wrench is not None:
            raise ParameterError("give q, v, tau (numbers or CasADi symbols) to include friction or a wrench")
        return robot.symbolic.aba()
    if _symbolic(q, v, tau):
        _sym_args(robot, q, (v, "v"), (tau, "tau"))
        ext = external_torque(robot, q, v, friction, wrench)
        total = tau if ext is None else tau + ext
        return robot.symbolic.aba()(q, v, total)
    q, v, tau = _q(robot, q), _v(robot, v), _v(robot, tau, "tau")
    ext = external_torque(robot, q, v, friction, wrench)
    total = tau if ext is None else tau + ext
    return np.array(pin.aba(robot.model, robot.data, q, v, total))


def forward_dynamics_derivatives(robot: Robot, q: Any = None, v: Any = None, tau: Any = None) -> Any:
    r"""(a, ∂a/∂q, ∂a/∂v, ∂a/∂τ) of a = ABA(q, v, τ), each derivative (nv, nv), ∂a/∂τ = M(q)⁻¹:
    Pinocchio's analytic derivatives (``computeABADerivatives``; Carpentier and Mansard, 2018).

    Numbers give arrays, CasADi arguments expressions, no state the CasADi Function. The
    symbolic graph is several times smaller than CasADi's AD through :func:`forward_dynamics`
    (panda: see ``benchmarks/first_solve.py``). ∂a/∂q is taken in the tangent space (nq == nv
    robots: the ordinary Jacobian).
    """
    return _derivatives(robot, robot.symbolic.aba_derivatives, pin.computeABADerivatives, "ddq", q, v, tau, "tau")


def inverse_dynamics_derivatives(robot: Robot, q: Any = None, v: Any = None, a: Any = None) -> Any:
    r"""(τ, ∂τ/∂q, ∂τ/∂v, ∂τ/∂a) of τ = RNEA(q, v, a), ∂τ/∂a = M(q): Pinocchio's analytic
    derivatives (``computeRNEADerivatives``), numeric, symbolic or the Function as in
    :func:`forward_dynamics_derivatives`."""
    return _derivatives(robot, robot.symbolic.rnea_derivatives, pin.computeRNEADerivatives, "tau", q, v, a, "a")


def _derivatives(robot: Robot, function: Any, numeric: Any, value: str, q: Any, v: Any, w: Any, w_name: str) -> Any:
    """One of Pinocchio's derivative algorithms: the bridge's Function (no state), its
    expressions (CasADi arguments) or ``numeric``'s arrays, with data.<value> first and the
    last derivative (M or M⁻¹) symmetric."""
    if q is None:
        return function()
    if _symbolic(q, v, w):
        _sym_args(robot, q, (v, "v"), (w, w_name))
        return function()(q, v, w)
    q, v, w = _q(robot, q), _v(robot, v), _v(robot, w, w_name)
    d_dq, d_dv, d_dw = numeric(robot.model, robot.data, q, v, w)
    return (np.array(getattr(robot.data, value)), np.array(d_dq), np.array(d_dv), _symmetric(np.array(d_dw)))


def kinetic_energy(robot: Robot, q: Any, v: Any) -> Any:
    """Kinetic energy T = ½ vᵀ M(q) v (J), rotor inertia included."""
    M = mass_matrix(robot, q)
    if _symbolic(q, v):
        _sym_args(robot, q, (v, "v"))
        return 0.5 * ca.dot(v, ca.mtimes(M, v))
    v = _v(robot, v)
    return float(0.5 * v @ M @ v)


def potential_energy(robot: Robot, q: Any) -> Any:
    """Gravitational potential energy U = −m gᵀ c(q) (J), zero at the world origin."""
    g = np.asarray(robot.model.gravity.linear, dtype=np.float64)
    if _symbolic(q):
        mass = float(sum(inertia.mass for inertia in robot.model.inertias))
        return -mass * ca.dot(ca.DM(g), robot.symbolic.center_of_mass()(_q(robot, q)))
    return float(pin.computePotentialEnergy(robot.model, robot.data, _q(robot, q)))


def frame_placement(robot: Robot, q: Any, frame: str | int | None = None) -> tuple[Any, Any]:
    """World position (3,) and rotation (3, 3) of a frame (default: the end effector)."""
    fid = robot.frame_id(frame)
    if _symbolic(q):
        return robot.symbolic.frame_placement(fid)(_q(robot, q))
    pin.framesForwardKinematics(robot.model, robot.data, _q(robot, q))
    oMf = robot.data.oMf[fid]
    return np.array(oMf.translation), np.array(oMf.rotation)


def frame_jacobian(
    robot: Robot, q: Any, frame: str | int | None = None, reference: str = "local_world_aligned"
) -> Any:
    """Frame Jacobian (6, nv), linear rows first, expressed in ``reference``."""
    fid = robot.frame_id(frame)
    if reference not in _PIN_REFERENCE:
        raise ParameterError(f"reference must be one of {sorted(_PIN_REFERENCE)}, got '{reference}'")
    if _symbolic(q):
        return robot.symbolic.frame_jacobian(fid, reference)(_q(robot, q))
    return np.array(
        pin.computeFrameJacobian(robot.model, robot.data, _q(robot, q), fid, _PIN_REFERENCE[reference])
    )


def integrate(robot: Robot, q: Any, v: Any) -> Any:
    """Configuration q ⊕ v (exact on Lie groups such as the free flyer)."""
    if _symbolic(q, v):
        _sym_args(robot, q, (v, "v"))
        return robot.symbolic.integrate()(q, v)
    return np.array(pin.integrate(robot.model, _q(robot, q), _v(robot, v)))


def difference(robot: Robot, q0: Any, q1: Any) -> Any:
    """Tangent vector q1 ⊖ q0 that integrates q0 to q1."""
    if _symbolic(q0, q1):
        return robot.symbolic.difference()(_q(robot, q0, "q0"), _q(robot, q1, "q1"))
    return np.array(pin.difference(robot.model, _q(robot, q0, "q0"), _q(robot, q1, "q1")))


def state_derivative(
    robot: Robot,
    x: Any,
    tau: Any,
    *,
    friction: JointFriction | None = None,
    wrench: ExternalWrench | Sequence[ExternalWrench] | None = None,
) -> Any:
    """ẋ = (v, a) of the state x = (q, v) for robots whose configuration space is a vector
    space (nq == nv, which continuous joints in their angle chart satisfy); a = forward_dynamics(q, v, τ)."""
    if robot.nq != robot.nv:
        raise ParameterError(
            f"robot '{robot.name}' has nq={robot.nq} != nv={robot.nv}, joints {', '.join(robot.non_vector_joints)}: "
            "the state x = (q, v) is not a vector; integrate q with toolkit.dynamics.integrate"
        )
    n = robot.nv
    if _symbolic(x, tau):
        check_symbolic_size(x, 2 * n, "x")
        q, v = x[:n], x[n:]
        return ca.vertcat(v, forward_dynamics(robot, q, v, tau, friction=friction, wrench=wrench))
    x = as_vector(x, 2 * n, "x")
    q, v = x[:n], x[n:]
    return np.concatenate([v, forward_dynamics(robot, q, v, tau, friction=friction, wrench=wrench)])
