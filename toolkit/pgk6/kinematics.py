r"""Closed-form kinematics of the 6-PGK in platform coordinates: IK, φ(q_p), S(q_p) and J_a.

Lower branch: each slider below its rod's universal joint. With the platform pose
q_p = (x, y, z, ψ, θ, φ), R = R_z(ψ) R_y(θ) R_x(φ), the platform joint P_i = t + R p_i,
the rail origin b_i, the socket offset c_i and the rod length L:

.. math::
    s_i = (P_i - b_i - c_i)_z - \sqrt{L^2 - h_i^2}, \qquad
    h_i^2 = (P_i - b_i - c_i)_x^2 + (P_i - b_i - c_i)_y^2

(rod i cannot reach its rail when h_i ≥ L). The universal-joint angles follow from the
rod direction d = R_uᵀ Rᵀ (S_i − P_i) / L = R_x(α) R_y(β) (0, 0, −1):
β = asin(−d_x), α = atan2(d_y, −d_z). Together they form the tree configuration
q = φ(q_p) (24,). Its Jacobian S = ∂φ/∂q_p (24 × 6) and Ṡ (by CasADi's algorithmic
differentiation of the same expressions) give v = S q̇_p and a = S q̈_p + Ṡ q̇_p; the
actuator Jacobian J_a = ∂q_a/∂q_p is S's rail rows. See docs/design.md, section
'6-PGK parallel robot'.

Methods return arrays for numbers, CasADi expressions for CasADi symbols, and the CasADi
Function itself when called without a pose. Units: SI (m, rad, m/s, rad/s).
"""

from __future__ import annotations

import logging
import warnings
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from ..exceptions import DimensionError, ParameterError
from ..validation import as_vector
from .legs import Leg

__all__ = ["CasadiType", "PlatformKinematics", "SingularityWarning", "WorkspaceError", "is_symbolic"]

CasadiType = (ca.SX, ca.MX, ca.DM)


class WorkspaceError(ParameterError):
    """A platform pose or actuator position outside the robot's workspace."""


class SingularityWarning(UserWarning):
    """The actuator Jacobian J_a is ill-conditioned (near a singular configuration)."""


def is_symbolic(*values: Any) -> bool:
    """Whether any value is a CasADi SX, MX or DM."""
    return any(isinstance(x, CasadiType) for x in values)


def _rotation_sx(yaw: Any, pitch: Any, roll: Any) -> ca.SX:
    """R = R_z(yaw) R_y(pitch) R_x(roll) as a CasADi expression (rad)."""
    cy, sy, cp, sp, cr, sr = ca.cos(yaw), ca.sin(yaw), ca.cos(pitch), ca.sin(pitch), ca.cos(roll), ca.sin(roll)
    Rz = ca.vertcat(ca.horzcat(cy, -sy, 0), ca.horzcat(sy, cy, 0), ca.horzcat(0, 0, 1))
    Ry = ca.vertcat(ca.horzcat(cp, 0, sp), ca.horzcat(0, 1, 0), ca.horzcat(-sp, 0, cp))
    Rx = ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, cr, -sr), ca.horzcat(0, sr, cr))
    return Rz @ Ry @ Rx


class PlatformKinematics:
    """The closed-form kinematics of :class:`~.model.PGK6` (a mixin: the attributes below
    are set by the model's constructor).

    Attributes:
        legs: the six legs; platform_q, rail_q: indices of q_p and q_a in the tree's q;
        nq: tree configuration size (24); singularity_threshold: cond(J_a) that warns.
    """

    legs: list[Leg]
    platform_q: np.ndarray
    rail_q: np.ndarray
    nq: int
    singularity_threshold: float

    @cached_property
    def _kinematics_expr(self) -> dict[str, ca.SX]:
        qp = ca.SX.sym("q_p", 6)
        dqp = ca.SX.sym("dq_p", 6)
        t = qp[0:3]
        R = _rotation_sx(qp[3], qp[4], qp[5])
        q = [ca.SX(0.0)] * self.nq
        for k, j in enumerate(self.platform_q):
            q[j] = qp[k]
        s_list, margin_list, rz_list = [], [], []
        ez = ca.DM([0.0, 0.0, 1.0])
        for leg in self.legs:
            P = t + R @ ca.DM(leg.platform_point)
            D = P - ca.DM(leg.base_point + leg.socket)
            margin = leg.length**2 - D[0] ** 2 - D[1] ** 2
            rz = ca.sqrt(margin)
            s = D[2] - rz
            socket = ca.DM(leg.base_point + leg.socket) + s * ez
            d = ca.DM(leg.universal_rotation).T @ (R.T @ (socket - P)) / leg.length
            q[leg.rail_q] = s
            q[leg.u2_q] = ca.asin(-d[0])
            q[leg.u1_q] = ca.atan2(d[1], -d[2])
            s_list.append(s)
            margin_list.append(margin)
            rz_list.append(rz)
        q_sx = ca.vertcat(*q)
        S = ca.jacobian(q_sx, qp)
        # Forward-mode directional derivatives (much smaller expressions than reverse/jacobian):
        # Ṡ = Σ_k ∂S/∂q_p,k q̇_p,k and Ṡ q̇_p = d²φ/dt² at q̈_p = 0.
        Sdot = ca.reshape(ca.jtimes(ca.vec(S), qp, dqp), self.nq, 6)
        Sdot_dq = ca.jtimes(ca.jtimes(q_sx, qp, dqp), qp, dqp)
        return {"q_p": qp, "dq_p": dqp, "q": q_sx, "S": S, "Sdot": Sdot, "Sdot_dq": Sdot_dq,
                "q_a": ca.vertcat(*s_list),
                "margin": ca.vertcat(*margin_list), "rod_z": ca.vertcat(*rz_list)}

    @cached_property
    def _ik_fn(self) -> ca.Function:
        e = self._kinematics_expr
        return ca.Function("pgk6_ik", [e["q_p"]], [e["q_a"], e["margin"], e["rod_z"]], ["q_p"],
                           ["q_a", "reach_margin", "rod_z"])

    @cached_property
    def _phi_fn(self) -> ca.Function:
        e = self._kinematics_expr
        return ca.Function("pgk6_phi", [e["q_p"]], [e["q"]], ["q_p"], ["q"])

    @cached_property
    def _jacobian_fn(self) -> ca.Function:
        e = self._kinematics_expr
        return ca.Function("pgk6_S", [e["q_p"]], [e["q"], e["S"]], ["q_p"], ["q", "S"])

    @cached_property
    def _kin_fn(self) -> ca.Function:
        e = self._kinematics_expr
        return ca.Function("pgk6_kinematics", [e["q_p"], e["dq_p"]], [e["q"], e["S"], e["Sdot_dq"]],
                           ["q_p", "dq_p"], ["q", "S", "Sdot_dq"])

    @cached_property
    def _kin_full_fn(self) -> ca.Function:
        e = self._kinematics_expr
        return ca.Function("pgk6_kinematics_full", [e["q_p"], e["dq_p"]], [e["q"], e["S"], e["Sdot"]],
                           ["q_p", "dq_p"], ["q", "S", "Sdot"])

    # -- input checks -----------------------------------------------------------------------------
    def _pose(self, q_p: Any, name: str = "q_p") -> np.ndarray:
        return as_vector(q_p, 6, name)

    def _check_reach(self, margin: np.ndarray, q_p: np.ndarray) -> None:
        bad = np.flatnonzero(margin <= 0.0)
        if bad.size:
            i = int(bad[0])
            leg = self.legs[i]
            raise WorkspaceError(
                f"q_p = {np.round(q_p, 6).tolist()} is outside the workspace: rod {i + 1} ({leg.name}) cannot reach "
                f"its rail (horizontal distance {np.sqrt(leg.length**2 - margin[i]):.4g} m >= L = {leg.length} m)")

    def _numeric_kinematics(self, q_p: Any, dq_p: Any = None, full: bool = False
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, S, Ṡ q̇_p), or (q, S, Ṡ) with ``full``; raises WorkspaceError outside the workspace."""
        q_p = self._pose(q_p)
        if dq_p is None and not full:  # configuration only: skip the second derivatives
            q, S = self._jacobian_fn(q_p)
            Sdot = np.zeros(self.nq)
        else:
            dq_p = np.zeros(6) if dq_p is None else as_vector(dq_p, 6, "dq_p")
            q, S, Sdot = (self._kin_full_fn if full else self._kin_fn)(q_p, dq_p)
        q = np.array(q).reshape(-1)
        if not np.all(np.isfinite(q)):
            self._check_reach(np.array(self._ik_fn(q_p)[1]).reshape(-1), q_p)
            raise WorkspaceError(f"q_p = {q_p.tolist()}: the tree configuration is not finite")
        return q, np.array(S), np.array(Sdot).reshape(-1) if not full else np.array(Sdot)

    def _kinematics(self, q_p: Any, dq_p: Any = None, full: bool = False) -> tuple[Any, Any, Any]:
        """(q, S, Ṡ q̇_p), or (q, S, Ṡ) with ``full``, numeric or CasADi."""
        if is_symbolic(q_p, dq_p):
            fn = self._kin_full_fn if full else self._kin_fn
            return fn(q_p, ca.DM.zeros(6) if dq_p is None else dq_p)
        return self._numeric_kinematics(q_p, dq_p, full)

    # -- kinematics -----------------------------------------------------------------------------
    def ik(self, q_p: Any = None, *, check_stroke: bool = True) -> Any:
        """Slider positions q_a = IK(q_p) (m), closed form.

        Raises WorkspaceError naming the leg when a rod cannot reach its rail, or (with
        ``check_stroke``) when a slider would leave its stroke. CasADi input gives the
        expression (no checks); no input gives the Function.
        """
        if q_p is None:
            return self._ik_fn
        if is_symbolic(q_p):
            return self._ik_fn(q_p)[0]
        q_p = self._pose(q_p)
        q_a, margin, _ = (np.array(x).reshape(-1) for x in self._ik_fn(q_p))
        self._check_reach(margin, q_p)
        if check_stroke:
            for i, leg in enumerate(self.legs):
                lo, hi = leg.stroke
                if not lo - 1e-12 <= q_a[i] <= hi + 1e-12:
                    raise WorkspaceError(
                        f"q_p = {np.round(q_p, 6).tolist()}: slider {i + 1} ({leg.name}) would be at {q_a[i]:.4g} m, "
                        f"stroke exceeded (limits [{lo:g}, {hi:g}] m)")
        return q_a

    def ik_batch(self, q_p: Any) -> np.ndarray:
        """Slider positions for many poses at once, (N, 6) → (N, 6) (m), no checks (NaN where
        a rod cannot reach)."""
        return self._map_poses(self._ik_fn, q_p)

    def tree_configurations(self, q_p: Any) -> np.ndarray:
        """Tree configurations φ(q_p) for many poses at once, (N, 6) → (N, 24), no checks (NaN
        where a rod cannot reach): e.g. to animate a platform trajectory on the tree."""
        return self._map_poses(self._phi_fn, q_p)

    @staticmethod
    def _map_poses(fn: ca.Function, q_p: Any) -> np.ndarray:
        """The first output of ``fn`` for each row of q_p (N, 6), as rows."""
        Q = np.atleast_2d(np.asarray(q_p, dtype=np.float64))
        if Q.ndim != 2 or Q.shape[1] != 6:
            raise DimensionError(f"q_p must have shape (N, 6), got {np.shape(q_p)}")
        out = fn.map(Q.shape[0])(Q.T)
        return np.array(out[0] if isinstance(out, (list, tuple)) else out).T

    def reach_margin(self, q_p: Any) -> np.ndarray:
        """L² − h_i² per rod (m²): positive inside the workspace; and rod_z = √ of it, the
        rod's vertical extent, which tends to 0 at the serial singularity."""
        return np.array(self._ik_fn(self._pose(q_p))[1]).reshape(-1)

    def tree_configuration(self, q_p: Any) -> Any:
        """q = φ(q_p): platform joints, slider heights and universal-joint angles, (24,)."""
        if is_symbolic(q_p):
            return self._phi_fn(q_p)
        q_p = self._pose(q_p)
        q = np.array(self._phi_fn(q_p)).reshape(-1)
        if not np.all(np.isfinite(q)):
            self._check_reach(self.reach_margin(q_p), q_p)
        return q

    def tree_velocity(self, q_p: Any, dq_p: Any) -> Any:
        """v = S(q_p) q̇_p, (24,)."""
        q, S, _ = self._kinematics(q_p, dq_p)
        return S @ dq_p if is_symbolic(q_p, dq_p) else S @ as_vector(dq_p, 6, "dq_p")

    def tree_state(self, q_p: Any, dq_p: Any) -> tuple[np.ndarray, np.ndarray]:
        """(q, v) of the tree for a platform state."""
        q, S, _ = self._numeric_kinematics(q_p, dq_p)
        return q, S @ as_vector(dq_p, 6, "dq_p")

    def platform_state(self, q: Any, v: Any) -> tuple[np.ndarray, np.ndarray]:
        """(q_p, q̇_p) read from a tree state (the platform joints' coordinates)."""
        q = as_vector(q, self.nq, "q")
        v = as_vector(v, self.nq, "v")
        return q[self.platform_q].copy(), v[self.platform_q].copy()

    def constraint_jacobian_S(self, q_p: Any) -> Any:
        """S = ∂φ/∂q_p, (24, 6)."""
        if is_symbolic(q_p):
            return self._jacobian_fn(q_p)[1]
        return self._numeric_kinematics(q_p)[1]

    def actuator_jacobian(self, q_p: Any, *, warn: bool = True) -> Any:
        """J_a = ∂q_a/∂q_p (6 × 6: m per m and m per rad), the rail rows of S.

        Numeric input issues a :class:`SingularityWarning` (and a log line) when
        cond(J_a) exceeds ``singularity_threshold``.
        """
        if is_symbolic(q_p):
            return self._jacobian_fn(q_p)[1][self.rail_q.tolist(), :]
        J = self._numeric_kinematics(q_p)[1][self.rail_q]
        if warn:
            self._warn_if_singular(J, q_p)
        return J

    def condition_number(self, q_p: Any) -> float:
        """cond₂(J_a(q_p)); ∞ at a singular configuration."""
        return float(np.linalg.cond(self.actuator_jacobian(q_p, warn=False)))

    def _warn_if_singular(self, J: np.ndarray, q_p: Any) -> float:
        c = float(np.linalg.cond(J))
        if not c < self.singularity_threshold:
            message = (f"actuator Jacobian near singular at q_p = {np.round(np.asarray(q_p, float), 5).tolist()}: "
                       f"cond(J_a) = {c:.3g} > {self.singularity_threshold:g}")
            # Logged under the assembled model's module, where users look for it.
            logging.getLogger(type(self).__module__).warning(message)
            warnings.warn(message, SingularityWarning, stacklevel=3)
        return c

    def tree_kinematics(self, q_p: Any, dq_p: Any) -> tuple[Any, Any, Any]:
        """(q, S, Ṡ q̇_p): tree configuration, S = ∂φ/∂q_p and the velocity-product
        acceleration, so that v = S q̇_p and a = S q̈_p + Ṡ q̇_p (numeric or CasADi)."""
        return self._kinematics(q_p, dq_p)
