r"""The 6-PGK parallel robot: kinematics and closed-chain dynamics in platform coordinates.

:class:`PGK6` wraps the 24-DoF open tree (a :class:`~toolkit.robot.Robot` loaded from
``pgk6.urdf``) and its six loop closures (side data). Everything geometric is read from
the loaded model (joint placements, stroke limits) and the side data (loop placements),
so a regenerated robot is consistent by construction.

Kinematics (closed form, lower branch: each slider below its rod's universal joint). With
the platform pose q_p = (x, y, z, ψ, θ, φ), R = R_z(ψ) R_y(θ) R_x(φ), the platform joint
P_i = t + R p_i, the rail origin b_i, the socket offset c_i and the rod length L:

.. math::
    s_i = (P_i - b_i - c_i)_z - \sqrt{L^2 - h_i^2}, \qquad
    h_i^2 = (P_i - b_i - c_i)_x^2 + (P_i - b_i - c_i)_y^2

(rod i cannot reach its rail when h_i ≥ L). The universal-joint angles follow from the
rod direction d = R_uᵀ Rᵀ (S_i − P_i) / L = R_x(α) R_y(β) (0, 0, −1):
β = asin(−d_x), α = atan2(d_y, −d_z). Together they form the tree configuration
q = φ(q_p) (24,). Its Jacobian S = ∂φ/∂q_p (24 × 6) and Ṡ (by CasADi's algorithmic
differentiation of the same expressions) give v = S q̇_p and a = S q̈_p + Ṡ q̇_p; the
actuator Jacobian J_a = ∂q_a/∂q_p is S's rail rows.

Dynamics (DESIGN.md §5), from Pinocchio's CRBA and non-linear effects on the tree:

.. math::
    M_p = S^T M(q) S, \quad h_p = S^T\big(M(q)\,\dot S \dot q_p + \mathrm{nle}(q, S\dot q_p)\big),
    \quad M_p \ddot q_p + h_p = J_a^T \tau_a

with G_p = Sᵀ G(q) and C_p = Sᵀ M Ṡ + Sᵀ C(q, v) S (Ṁ_p − 2 C_p skew). In actuator
coordinates q̇_a = J_a q̇_p:
M_a = J_a⁻ᵀ M_p J_a⁻¹, C_a = J_a⁻ᵀ (C_p − M_p J_a⁻¹ J̇_a) J_a⁻¹, G_a = J_a⁻ᵀ G_p,
so that M_a q̈_a + C_a q̇_a + G_a = τ_a.

Like :mod:`toolkit.dynamics`, each dynamics method returns arrays for numbers, CasADi
expressions for CasADi symbols (through the bridge's SX functions), and the CasADi
Function itself when called without a state.

Units: SI (m, rad, s, kg, N, N m).
"""

from __future__ import annotations

import dataclasses
import logging
import warnings
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from .. import dynamics
from ..exceptions import DimensionError, ParameterError, PinmpcError, RobotLoadError
from ..robot import Robot, load_robot
from ..symbolic import PointConstraint
from ..validation import as_positive, as_vector
from .geometry import PLATFORM_JOINTS, PLATFORM_LINK

logger = logging.getLogger(__name__)

__all__ = [
    "ActuatorDynamics",
    "FKResult",
    "Leg",
    "PGK6",
    "PlatformRobot",
    "SingularityWarning",
    "WorkspaceError",
    "load_pgk6",
]

_PLATFORM_TYPES = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelRZ", "JointModelRY", "JointModelRX")
CasadiType = (ca.SX, ca.MX, ca.DM)


class WorkspaceError(ParameterError):
    """A platform pose or actuator position outside the robot's workspace."""


class SingularityWarning(UserWarning):
    """The actuator Jacobian J_a is ill-conditioned (near a singular configuration)."""


def _symbolic(*values: Any) -> bool:
    return any(isinstance(x, CasadiType) for x in values)


def _se3(entry: Any, where: str) -> pin.SE3:
    if not isinstance(entry, dict) or "xyz" not in entry:
        raise RobotLoadError(f"{where} must be a table {{ xyz = [x, y, z], rpy = [r, p, y] }}")
    try:
        xyz = as_vector(entry["xyz"], 3, f"{where}.xyz")
        rpy = as_vector(entry.get("rpy", [0.0, 0.0, 0.0]), 3, f"{where}.rpy")
    except DimensionError as exc:
        raise RobotLoadError(str(exc)) from None
    return pin.SE3(pin.rpy.rpyToMatrix(rpy), xyz)


@dataclass(frozen=True)
class Leg:
    """One P-S-U leg as found in the tree.

    Attributes:
        name: leg name (``leg1`` …).
        rail_joint, u1_joint, u2_joint: Pinocchio joint ids of the actuated rail and the
            two revolute joints of the universal joint.
        rail_q, u1_q, u2_q: their indices in q (= in v: every joint has one DoF).
        base_point: rail origin b_i in the world (m).
        socket: socket offset c_i in the rail joint's frame (m).
        platform_point: universal-joint centre p_i in the platform frame (m).
        universal_rotation: R_u,i, the universal joint's frame in the platform frame.
        length: rod length L (m).
        stroke: (lower, upper) slider position limits (m).
        force_limit: actuator force bound (N), from the URDF effort limit.
        tip_placement, socket_placement: the loop-closure frames (pin.SE3) in the
            ``u2_joint`` and ``rail_joint`` frames.
    """

    name: str
    rail_joint: int
    u1_joint: int
    u2_joint: int
    rail_q: int
    u1_q: int
    u2_q: int
    base_point: np.ndarray
    socket: np.ndarray
    platform_point: np.ndarray
    universal_rotation: np.ndarray
    length: float
    stroke: tuple[float, float]
    force_limit: float
    tip_placement: pin.SE3
    socket_placement: pin.SE3


@dataclass
class FKResult:
    """Forward kinematics by Newton's method.

    Attributes:
        q_p: platform pose (m, rad), (6,).
        converged: ‖IK(q_p) − q_a‖_∞ ≤ tol reached.
        iterations: Newton iterations taken.
        residual: ‖IK(q_p) − q_a‖_∞ at the end (m).
        condition_number: cond(J_a) at q_p.
        message: why it stopped.
    """

    q_p: np.ndarray
    converged: bool
    iterations: int
    residual: float
    condition_number: float
    message: str

    def to_dict(self) -> dict[str, Any]:
        return {"q_p": self.q_p.tolist(), "converged": self.converged, "iterations": self.iterations,
                "residual_m": self.residual, "condition_number": self.condition_number, "message": self.message}


@dataclass
class ActuatorDynamics:
    """Dynamics in actuator coordinates q_a (slider positions, m): M_a q̈_a + C_a q̇_a + G_a = τ_a.

    Attributes:
        M_a: inertia (kg), (6, 6).  C_a: Coriolis/centrifugal matrix (kg/s), (6, 6).
        G_a: gravity force (N), (6,).  J_a: ∂q_a/∂q_p, (6, 6).  J_a_dot: its time derivative.
        dq_a: actuator velocities J_a q̇_p (m/s), (6,).
    """

    M_a: Any
    C_a: Any
    G_a: Any
    J_a: Any
    J_a_dot: Any
    dq_a: Any


def _rotation_sx(yaw: Any, pitch: Any, roll: Any) -> ca.SX:
    cy, sy, cp, sp, cr, sr = ca.cos(yaw), ca.sin(yaw), ca.cos(pitch), ca.sin(pitch), ca.cos(roll), ca.sin(roll)
    Rz = ca.vertcat(ca.horzcat(cy, -sy, 0), ca.horzcat(sy, cy, 0), ca.horzcat(0, 0, 1))
    Ry = ca.vertcat(ca.horzcat(cp, 0, sp), ca.horzcat(0, 1, 0), ca.horzcat(-sp, 0, cp))
    Rx = ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, cr, -sr), ca.horzcat(0, sr, cr))
    return Rz @ Ry @ Rx


def _solve_spd(A: Any, b: Any) -> Any:
    """A⁻¹ b for a symmetric positive-definite A (Cholesky: the smallest CasADi graph)."""
    if _symbolic(A, b):
        R = ca.chol(A)  # Rᵀ R = A, R upper triangular
        return ca.solve(R, ca.solve(R.T, b))
    return np.linalg.solve(A, b)


def _solve(A: Any, b: Any) -> Any:
    return ca.solve(A, b) if _symbolic(A, b) else np.linalg.solve(A, b)


class PGK6:
    """The 6-PSU parallel robot on its open tree.

    Args:
        robot: the tree (``load_robot("pgk6")``), with side data ``loop`` and ``parallel``.
        singularity_threshold: cond(J_a) above which a :class:`SingularityWarning` is issued.

    Attributes:
        tree: the 24-DoF :class:`~toolkit.robot.Robot`.
        legs: the six :class:`Leg`.
        platform_q: indices of q_p's six joints in the tree's q.
        home: the home pose q_p (m, rad).
    """

    nq_p = 6

    def __init__(self, robot: Robot, *, singularity_threshold: float = 1e3) -> None:
        if not isinstance(robot, Robot):
            raise ParameterError(f"robot must be a toolkit Robot, got {type(robot).__name__}")
        if not (np.isfinite(singularity_threshold) and singularity_threshold > 1):
            raise ParameterError(f"singularity_threshold must be > 1, got {singularity_threshold}")
        self.tree = robot
        self.singularity_threshold = float(singularity_threshold)
        model = robot.model
        source = robot.urdf_path.with_suffix(".toml")
        if model.nq != model.nv:
            raise RobotLoadError(f"{robot.urdf_path}: the tree must have one-DoF joints only (nq == nv)")
        side = robot.side_data
        par = side.get("parallel", {})
        names = par.get("platform_joints", list(PLATFORM_JOINTS))
        if len(names) != 6:
            raise RobotLoadError(f"{source}: parallel.platform_joints must name 6 joints, got {names}")
        self.platform_joints = [self._joint(n, source) for n in names]
        parent = 0
        for k, jid in enumerate(self.platform_joints):
            j = model.joints[jid]
            if j.shortname() != _PLATFORM_TYPES[k] or model.parents[jid] != parent:
                raise RobotLoadError(
                    f"{robot.urdf_path}: platform joint '{names[k]}' must be {_PLATFORM_TYPES[k][10:]} and the child "
                    f"of joint {parent} (got {j.shortname()[10:]}, parent {model.parents[jid]})")
            if not model.jointPlacements[jid].isIdentity(1e-12):
                raise RobotLoadError(f"{robot.urdf_path}: platform joint '{names[k]}' must have an identity origin")
            parent = jid
        self.platform_q = np.array([model.idx_qs[j] for j in self.platform_joints])
        loops = side.get("loop")
        if not isinstance(loops, list) or len(loops) != 6:
            raise RobotLoadError(f"{source}: side data must list 6 [[loop]] closures, got "
                                 f"{0 if not isinstance(loops, list) else len(loops)}")
        self.legs = [self._leg(k, entry, source) for k, entry in enumerate(loops)]
        self.rail_q = np.array([leg.rail_q for leg in self.legs])
        home = par.get("home")
        self.home = as_vector(home, 6, f"{source}: parallel.home") if home is not None else self._default_home()
        residual = float(np.max(np.abs(self.loop_residuals(self.tree_configuration(self.home)))))
        if residual > 1e-9:
            raise RobotLoadError(f"{robot.urdf_path}: the loops do not close at the home pose (residual "
                                 f"{residual:.2e} m): URDF and side data disagree; regenerate both")

    # -- construction helpers ---------------------------------------------------------------
    def _joint(self, name: str, source: Path) -> int:
        if not isinstance(name, str) or not self.tree.model.existJointName(name):
            raise RobotLoadError(f"{source}: unknown joint '{name}' in {self.tree.urdf_path.name}")
        return int(self.tree.model.getJointId(name))

    def _leg(self, k: int, entry: Any, source: Path) -> Leg:
        model = self.tree.model
        where = f"{source}: loop {k + 1}"
        if not isinstance(entry, dict):
            raise RobotLoadError(f"{where} must be a table")
        for key in ("rod_tip_joint", "rod_tip_placement", "socket_joint", "socket_placement"):
            if key not in entry:
                raise RobotLoadError(f"{where} lacks '{key}'")
        u2 = self._joint(entry["rod_tip_joint"], source)
        rail = self._joint(entry["socket_joint"], source)
        u1 = int(model.parents[u2])
        tip = _se3(entry["rod_tip_placement"], f"{where} rod_tip_placement")
        sock = _se3(entry["socket_placement"], f"{where} socket_placement")
        checks = [
            (model.joints[rail].shortname() == "JointModelPZ" and model.parents[rail] == 0,
             f"socket joint '{entry['socket_joint']}' must be a prismatic joint along z on the base"),
            (np.allclose(model.jointPlacements[rail].rotation, np.eye(3), atol=1e-12),
             f"socket joint '{entry['socket_joint']}' must not rotate its frame (vertical rail)"),
            (model.joints[u2].shortname() == "JointModelRY" and model.jointPlacements[u2].isIdentity(1e-12),
             f"rod-tip joint '{entry['rod_tip_joint']}' must be a revolute joint about y at its parent's origin"),
            (model.joints[u1].shortname() == "JointModelRX" and model.parents[u1] == self.platform_joints[-1],
             f"the parent of '{entry['rod_tip_joint']}' must be a revolute joint about x on the platform"),
            (np.allclose(tip.translation[:2], 0.0, atol=1e-12) and tip.translation[2] < 0,
             "rod_tip_placement must be (0, 0, -L) with L > 0"),
        ]
        for ok, message in checks:
            if not ok:
                raise RobotLoadError(f"{where}: {message}")
        # The named frames of the URDF (rod tip, socket) must sit where the loop says.
        for key, jid, placement in (("rod_tip_frame", u2, tip), ("socket_frame", rail, sock)):
            frame = entry.get(key)
            if frame is None:
                continue
            if not model.existFrame(frame):
                raise RobotLoadError(f"{where}: {key} '{frame}' is not a frame of {self.tree.urdf_path.name}")
            f = model.frames[model.getFrameId(frame)]
            if f.parentJoint != jid or not f.placement.isApprox(placement, 1e-9):
                raise RobotLoadError(
                    f"{where}: {key} '{frame}' is at {np.round(f.placement.translation, 6).tolist()} on joint "
                    f"{model.names[f.parentJoint]}, the loop says {np.round(placement.translation, 6).tolist()} on "
                    f"{model.names[jid]}: URDF and side data disagree; regenerate both")
        lo = float(model.lowerPositionLimit[model.idx_qs[rail]])
        hi = float(model.upperPositionLimit[model.idx_qs[rail]])
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise RobotLoadError(f"{where}: joint '{entry['socket_joint']}' needs finite stroke limits, got [{lo}, {hi}]")
        return Leg(
            name=str(entry.get("name", f"leg{k + 1}")),
            rail_joint=rail, u1_joint=u1, u2_joint=u2,
            rail_q=int(model.idx_qs[rail]), u1_q=int(model.idx_qs[u1]), u2_q=int(model.idx_qs[u2]),
            base_point=np.array(model.jointPlacements[rail].translation),
            socket=np.array(sock.translation),
            platform_point=np.array(model.jointPlacements[u1].translation),
            universal_rotation=np.array(model.jointPlacements[u1].rotation),
            length=float(-tip.translation[2]),
            stroke=(lo, hi),
            force_limit=float(model.effortLimit[model.idx_vs[rail]]),
            tip_placement=tip, socket_placement=sock,
        )

    def _default_home(self) -> np.ndarray:
        # Platform level above the rails' mid-stroke when the side data gives no home.
        mid = np.mean([0.5 * sum(leg.stroke) for leg in self.legs])
        z = mid + np.mean([leg.base_point[2] for leg in self.legs]) + 0.5 * np.mean([leg.length for leg in self.legs])
        return np.array([0.0, 0.0, z, 0.0, 0.0, 0.0])

    @classmethod
    def load(cls, name_or_path: str | Path = "pgk6", **kwargs: Any) -> "PGK6":
        """Load the bundled ``pgk6`` (or a generated URDF by path) as a :class:`PGK6`."""
        return cls(load_robot(name_or_path), **kwargs)  # load_robot tells names from paths

    # -- basic properties ------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.tree.name

    @property
    def nq(self) -> int:
        """Tree configuration size (24)."""
        return self.tree.nq

    @property
    def stroke(self) -> np.ndarray:
        """(6, 2) slider limits (m)."""
        return np.array([leg.stroke for leg in self.legs])

    @property
    def force_limit(self) -> np.ndarray:
        """(6,) actuator force bounds (N) from the URDF."""
        return np.array([leg.force_limit for leg in self.legs])

    @property
    def platform_mass(self) -> float:
        """Mass of the platform body (kg)."""
        return float(self.tree.model.inertias[self.platform_joints[-1]].mass)

    def __repr__(self) -> str:
        return f"PGK6(name={self.name!r}, nq_tree={self.nq}, platform_mass={self.platform_mass:g} kg)"

    # -- symbolic kinematics -------------------------------------------------------------------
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
        if _symbolic(q_p, dq_p):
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
        if _symbolic(q_p):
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
        if _symbolic(q_p):
            return self._phi_fn(q_p)
        q_p = self._pose(q_p)
        q = np.array(self._phi_fn(q_p)).reshape(-1)
        if not np.all(np.isfinite(q)):
            self._check_reach(self.reach_margin(q_p), q_p)
        return q

    def tree_velocity(self, q_p: Any, dq_p: Any) -> Any:
        """v = S(q_p) q̇_p, (24,)."""
        q, S, _ = self._kinematics(q_p, dq_p)
        return S @ dq_p if _symbolic(q_p, dq_p) else S @ as_vector(dq_p, 6, "dq_p")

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
        if _symbolic(q_p):
            return self._jacobian_fn(q_p)[1]
        return self._numeric_kinematics(q_p)[1]

    def actuator_jacobian(self, q_p: Any, *, warn: bool = True) -> Any:
        """J_a = ∂q_a/∂q_p (6 × 6: m per m and m per rad), the rail rows of S.

        Numeric input issues a :class:`SingularityWarning` (and a log line) when
        cond(J_a) exceeds ``singularity_threshold``.
        """
        if _symbolic(q_p):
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
            logger.warning(message)
            warnings.warn(message, SingularityWarning, stacklevel=3)
        return c

    def fk(self, q_a: Any, q_p0: Any = None, *, tol: float = 1e-12, max_iter: int = 50,
           raise_on_failure: bool = False) -> FKResult:
        r"""Platform pose from slider positions: Newton on IK(q_p) = q_a.

        q_p ← q_p − λ J_a⁻¹ (IK(q_p) − q_a), λ halved until the residual decreases and
        every rod reaches its rail. Starts from ``q_p0`` (default: home). The result says
        whether it converged; ``raise_on_failure`` turns a failure into a PinmpcError.
        """
        q_a = as_vector(q_a, 6, "q_a")
        for i, leg in enumerate(self.legs):
            lo, hi = leg.stroke
            if not lo - 1e-12 <= q_a[i] <= hi + 1e-12:
                raise WorkspaceError(f"q_a[{i}] = {q_a[i]:.4g} m is outside the stroke [{lo:g}, {hi:g}] m of {leg.name}")
        if not (np.isfinite(tol) and tol > 0):
            raise ParameterError(f"tol must be positive, got {tol}")
        if not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
            raise ParameterError(f"max_iter must be a positive integer, got {max_iter!r}")
        x = self.home.copy() if q_p0 is None else self._pose(q_p0, "q_p0").copy()

        def residual(pose: np.ndarray) -> tuple[np.ndarray | None, float]:
            s, margin, _ = (np.array(v).reshape(-1) for v in self._ik_fn(pose))
            if np.any(margin <= 0):
                return None, np.inf
            r = s - q_a
            return r, float(np.max(np.abs(r)))

        r, err = residual(x)
        if r is None:
            raise WorkspaceError(f"q_p0 = {x.tolist()} is outside the workspace (a rod cannot reach its rail)")
        message, k = "converged", 0
        while err > tol:
            if k >= max_iter:
                message = f"no convergence in {max_iter} iterations"
                break
            J = self.actuator_jacobian(x, warn=False)
            try:
                dx = np.linalg.solve(J, r)
            except np.linalg.LinAlgError:
                message = "singular actuator Jacobian"
                break
            lam, accepted = 1.0, False
            while lam > 1e-6:
                x_new = x - lam * dx
                r_new, err_new = residual(x_new)
                if r_new is not None and err_new < err:
                    x, r, err, accepted = x_new, r_new, err_new, True
                    break
                lam *= 0.5
            k += 1
            if not accepted:
                message = "line search failed (no decrease of the residual)"
                break
        cond = self.condition_number(x)
        result = FKResult(q_p=x, converged=err <= tol, iterations=k, residual=err, condition_number=cond,
                          message=message if err > tol else "converged")
        if not result.converged:
            logger.warning("pgk6 forward kinematics: %s (residual %.2e m)", result.message, err)
            if raise_on_failure:
                raise PinmpcError(f"forward kinematics from q_a = {q_a.tolist()} failed: {result.message} "
                                  f"(residual {err:.2e} m after {k} iterations)")
        return result

    # -- loop closures --------------------------------------------------------------------------
    def point_constraints(self) -> list[PointConstraint]:
        """The 6 loop closures as the bridge's 3-D point constraints (rod tip ↔ socket)."""
        return [PointConstraint(leg.u2_joint, leg.tip_placement, leg.rail_joint, leg.socket_placement)
                for leg in self.legs]

    def constraint_models(self, baumgarte_kp: float = 0.0, baumgarte_kd: float = 0.0) -> list[pin.RigidConstraintModel]:
        """Pinocchio ``RigidConstraintModel`` (CONTACT_3D, LOCAL) per loop, with Baumgarte gains
        (1/s², 1/s) set through ``setBaumgarteCorrectorParameters`` (Pinocchio 4 API)."""
        models = []
        for leg in self.legs:
            cm = pin.RigidConstraintModel(pin.ContactType.CONTACT_3D, self.tree.model, leg.u2_joint, leg.tip_placement,
                                          leg.rail_joint, leg.socket_placement, pin.ReferenceFrame.LOCAL)
            cm.name = leg.name
            cm.setBaumgarteCorrectorParameters(pin.BaumgarteCorrectorParameters(float(baumgarte_kp),
                                                                                float(baumgarte_kd)))
            models.append(cm)
        return models

    def loop_residuals(self, q: Any) -> np.ndarray:
        """Rod tip minus socket position in the world, per loop (m), (6, 3)."""
        q = as_vector(q, self.nq, "q")
        model, data = self.tree.model, self.tree.data
        pin.forwardKinematics(model, data, q)
        return np.array([(data.oMi[leg.u2_joint] * leg.tip_placement).translation
                         - (data.oMi[leg.rail_joint] * leg.socket_placement).translation for leg in self.legs])

    def loop_velocity_residuals(self, q: Any, v: Any) -> np.ndarray:
        """Rod tip minus socket velocity in the world, per loop (m/s), (6, 3)."""
        q, v = as_vector(q, self.nq, "q"), as_vector(v, self.nq, "v")
        model, data = self.tree.model, self.tree.data
        pin.forwardKinematics(model, data, q, v)

        def point_velocity(jid: int, placement: pin.SE3) -> np.ndarray:
            nu = data.v[jid]
            local = np.array(nu.linear) + np.cross(np.array(nu.angular), np.array(placement.translation))
            return np.array(data.oMi[jid].rotation) @ local

        return np.array([point_velocity(leg.u2_joint, leg.tip_placement)
                         - point_velocity(leg.rail_joint, leg.socket_placement) for leg in self.legs])

    def tree_forward_dynamics(self, q: Any, v: Any, tau: Any, *, baumgarte_kp: float = 0.0,
                              baumgarte_kd: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Pinocchio's constraint dynamics on the tree: (a (24,), λ (18,) loop forces, N).

        ``tau`` (24,) are the tree's joint forces (actuators on the rails: :meth:`tree_force`).
        """
        q, v, tau = as_vector(q, self.nq, "q"), as_vector(v, self.nq, "v"), as_vector(tau, self.nq, "tau")
        key = (float(baumgarte_kp), float(baumgarte_kd))
        cache = self.__dict__.setdefault("_constraint_cache", {})
        if key not in cache:
            cms = self.constraint_models(*key)
            cds = [cm.createData() for cm in cms]
            data = self.tree.model.createData()
            pin.initConstraintDynamics(self.tree.model, data, cms, cds)
            cache[key] = (cms, cds, data, pin.ProximalSettings(1e-12, 0.0, 1))
        cms, cds, data, prox = cache[key]
        a = pin.constraintDynamics(self.tree.model, data, q, v, tau, cms, cds, prox)
        return np.array(a), np.array(data.lambda_c)

    def tree_state_derivative(self, x: Any, tau_a: Any, *, baumgarte_kp: float = 0.0,
                              baumgarte_kd: float = 0.0) -> np.ndarray:
        """Ẋ = (v, a) of the tree state X = (q, v) (48,) under Pinocchio's constraint dynamics
        with actuator forces τ_a (N) on the rails: the reference simulator of the closed chain."""
        x = as_vector(x, 2 * self.nq, "x")
        n = self.nq
        a, _ = self.tree_forward_dynamics(x[:n], x[n:], self.tree_force(tau_a), baumgarte_kp=baumgarte_kp,
                                          baumgarte_kd=baumgarte_kd)
        return np.concatenate([x[n:], a])

    def tree_force(self, tau_a: Any) -> Any:
        """Tree joint forces B τ_a: the actuator forces on the rail joints, zero elsewhere (24,)."""
        if _symbolic(tau_a):
            out = [ca.SX(0.0)] * self.nq if isinstance(tau_a, ca.SX) else [0.0] * self.nq
            for i, j in enumerate(self.rail_q):
                out[j] = tau_a[i]
            return ca.vertcat(*out)
        tau_a = as_vector(tau_a, 6, "tau_a")
        out = np.zeros(self.nq)
        out[self.rail_q] = tau_a
        return out

    # -- dynamics in platform coordinates ----------------------------------------------------------
    def mass_matrix(self, q_p: Any = None) -> Any:
        """M_p(q_p) = Sᵀ M(φ(q_p)) S, (6, 6) (kg, kg m, kg m²)."""
        if q_p is None:
            return self._function("mass_matrix")
        q, S, _ = self._kinematics(q_p)
        return S.T @ dynamics.mass_matrix(self.tree, q) @ S

    def nonlinear_effects(self, q_p: Any = None, dq_p: Any = None) -> Any:
        """h_p = C_p q̇_p + G_p = Sᵀ (M Ṡ q̇_p + nle(q, S q̇_p)), (6,) (N, N m)."""
        if q_p is None:
            return self._function("nonlinear_effects")
        return self.dynamics_terms(q_p, dq_p)[1]

    def gravity(self, q_p: Any = None) -> Any:
        """G_p(q_p) = Sᵀ G(φ(q_p)), (6,) (N, N m)."""
        if q_p is None:
            return self._function("gravity")
        q, S, _ = self._kinematics(q_p)
        return S.T @ dynamics.gravity(self.tree, q)

    def coriolis_matrix(self, q_p: Any = None, dq_p: Any = None) -> Any:
        """C_p = Sᵀ M Ṡ + Sᵀ C(q, v) S with C Pinocchio's Coriolis matrix of the tree, (6, 6)."""
        if q_p is None:
            return self._function("coriolis_matrix")
        q, S, Sdot = self._kinematics(q_p, dq_p, full=True)
        v = S @ dq_p if _symbolic(q_p, dq_p) else S @ as_vector(dq_p, 6, "dq_p")
        M = dynamics.mass_matrix(self.tree, q)
        return S.T @ M @ Sdot + S.T @ dynamics.coriolis_matrix(self.tree, q, v) @ S

    def dynamics_terms(self, q_p: Any, dq_p: Any, *, with_gravity: bool = True) -> tuple[Any, Any, Any, Any]:
        """(M_p, h_p, G_p, J_a) from one kinematics evaluation (the controllers' hot path);
        G_p is None without ``with_gravity``."""
        q, S, Sdot_dq = self._kinematics(q_p, dq_p)
        sym = _symbolic(q_p, dq_p)
        dq_p = dq_p if sym else as_vector(dq_p, 6, "dq_p")
        v = S @ dq_p
        M = dynamics.mass_matrix(self.tree, q)
        # h_p = Sᵀ (M Ṡ q̇_p + nle(q, v)) as one RNEA pass: Sᵀ RNEA(q, v, Ṡ q̇_p).
        h = S.T @ dynamics.inverse_dynamics(self.tree, q, v, Sdot_dq)
        G = S.T @ dynamics.gravity(self.tree, q) if with_gravity else None
        J = S[self.rail_q.tolist(), :] if sym else S[self.rail_q]
        return S.T @ M @ S, h, G, J

    def forward_dynamics(self, q_p: Any = None, dq_p: Any = None, tau_a: Any = None) -> Any:
        """q̈_p = M_p⁻¹ (J_aᵀ τ_a − h_p) (m/s², rad/s²) for actuator forces τ_a (N)."""
        if q_p is None:
            return self._function("forward_dynamics")
        M, h, _, J = self.dynamics_terms(q_p, dq_p, with_gravity=False)
        tau_a = tau_a if _symbolic(tau_a, q_p) else as_vector(tau_a, 6, "tau_a")
        return _solve_spd(M, J.T @ tau_a - h)

    def inverse_dynamics(self, q_p: Any = None, dq_p: Any = None, ddq_p: Any = None) -> Any:
        """τ_a = J_a⁻ᵀ (M_p q̈_p + h_p) (N): the actuator forces that produce q̈_p."""
        if q_p is None:
            return self._function("inverse_dynamics")
        M, h, _, J = self.dynamics_terms(q_p, dq_p, with_gravity=False)
        ddq_p = ddq_p if _symbolic(ddq_p, q_p) else as_vector(ddq_p, 6, "ddq_p")
        return _solve(J.T, M @ ddq_p + h)

    def tree_kinematics(self, q_p: Any, dq_p: Any) -> tuple[Any, Any, Any]:
        """(q, S, Ṡ q̇_p): tree configuration, S = ∂φ/∂q_p and the velocity-product
        acceleration, so that v = S q̇_p and a = S q̈_p + Ṡ q̇_p (numeric or CasADi)."""
        return self._kinematics(q_p, dq_p)

    def inverse_dynamics_rnea(self, q_p: Any, dq_p: Any, ddq_p: Any) -> Any:
        """τ_a = J_a⁻ᵀ Sᵀ RNEA(φ(q_p), S q̇_p, S q̈_p + Ṡ q̇_p) (N): the recursive Newton-Euler
        form of :meth:`inverse_dynamics` (one O(n) pass on the tree instead of M and h)."""
        q, S, Sdot_dq = self._kinematics(q_p, dq_p)
        sym = _symbolic(q_p, dq_p, ddq_p)
        if not sym:
            dq_p, ddq_p = as_vector(dq_p, 6, "dq_p"), as_vector(ddq_p, 6, "ddq_p")
        tau_p = S.T @ dynamics.inverse_dynamics(self.tree, q, S @ dq_p, S @ ddq_p + Sdot_dq)
        J = S[self.rail_q.tolist(), :] if sym else S[self.rail_q]
        return _solve(J.T, tau_p)

    def actuator_forces(self, q_p: Any, tau_p: Any) -> Any:
        """τ_a = J_a⁻ᵀ τ_p: actuator forces (N) that exert the generalized platform force τ_p."""
        if _symbolic(q_p, tau_p):
            return ca.solve(self.actuator_jacobian(q_p).T, tau_p)
        return np.linalg.solve(self.actuator_jacobian(q_p).T, as_vector(tau_p, 6, "tau_p"))

    def actuator_dynamics(self, q_p: Any, dq_p: Any) -> ActuatorDynamics:
        """M_a, C_a, G_a (and J_a, J̇_a, q̇_a) at a platform state; numeric or CasADi."""
        q, S, Sdot = self._kinematics(q_p, dq_p, full=True)
        sym = _symbolic(q_p, dq_p)
        dq = dq_p if sym else as_vector(dq_p, 6, "dq_p")
        rows = self.rail_q.tolist() if sym else self.rail_q
        J, Jdot = S[rows, :], Sdot[rows, :]
        M = dynamics.mass_matrix(self.tree, q)
        v = S @ dq
        Mp = S.T @ M @ S
        Cp = S.T @ M @ Sdot + S.T @ dynamics.coriolis_matrix(self.tree, q, v) @ S
        Gp = S.T @ dynamics.gravity(self.tree, q)
        if sym:
            Jinv = ca.inv(J)
        else:
            Jinv = np.linalg.inv(J)
            self._warn_if_singular(J, q_p)
        Ma = Jinv.T @ Mp @ Jinv
        Ca = Jinv.T @ (Cp - Mp @ Jinv @ Jdot) @ Jinv
        return ActuatorDynamics(M_a=Ma, C_a=Ca, G_a=Jinv.T @ Gp, J_a=J, J_a_dot=Jdot, dq_a=J @ dq)

    def state_derivative(self, x: Any, tau_a: Any) -> Any:
        """ẋ = (q̇_p, q̈_p) for x = (q_p, q̇_p) (12,)."""
        if _symbolic(x, tau_a):
            return ca.vertcat(x[6:], self.forward_dynamics(x[:6], x[6:], tau_a))
        x = as_vector(x, 12, "x")
        return np.concatenate([x[6:], self.forward_dynamics(x[:6], x[6:], tau_a)])

    def energy(self, q_p: Any, dq_p: Any) -> tuple[float, float]:
        """(kinetic T = ½ q̇_pᵀ M_p q̇_p, potential U) of the whole mechanism (J)."""
        q, v = self.tree_state(q_p, dq_p)
        return dynamics.kinetic_energy(self.tree, q, v), dynamics.potential_energy(self.tree, q)

    # -- CasADi Functions ------------------------------------------------------------------------------
    def _function(self, which: str) -> ca.Function:
        cache = self.__dict__.setdefault("_functions", {})
        if which in cache:
            return cache[which]
        qp, dqp, u = ca.SX.sym("q_p", 6), ca.SX.sym("dq_p", 6), ca.SX.sym("tau_a", 6)
        if which == "mass_matrix":
            f = ca.Function("pgk6_M_p", [qp], [self.mass_matrix(qp)], ["q_p"], ["M_p"])
        elif which == "gravity":
            f = ca.Function("pgk6_G_p", [qp], [self.gravity(qp)], ["q_p"], ["G_p"])
        elif which == "nonlinear_effects":
            f = ca.Function("pgk6_h_p", [qp, dqp], [self.nonlinear_effects(qp, dqp)], ["q_p", "dq_p"], ["h_p"])
        elif which == "coriolis_matrix":
            f = ca.Function("pgk6_C_p", [qp, dqp], [self.coriolis_matrix(qp, dqp)], ["q_p", "dq_p"], ["C_p"])
        elif which == "forward_dynamics":
            f = ca.Function("pgk6_fd", [qp, dqp, u], [self.forward_dynamics(qp, dqp, u)], ["q_p", "dq_p", "tau_a"],
                            ["ddq_p"])
        elif which == "inverse_dynamics":
            a = ca.SX.sym("ddq_p", 6)
            f = ca.Function("pgk6_id", [qp, dqp, a], [self.inverse_dynamics(qp, dqp, a)], ["q_p", "dq_p", "ddq_p"],
                            ["tau_a"])
        elif which == "state_derivative":
            x = ca.SX.sym("x", 12)
            f = ca.Function("pgk6_f", [x, u], [self.state_derivative(x, u)], ["x", "u"], ["xdot"])
        elif which == "terms":
            M, h, G, J = self.dynamics_terms(qp, dqp)
            f = ca.Function("pgk6_terms", [qp, dqp], [M, h, G, J], ["q_p", "dq_p"], ["M_p", "h_p", "G_p", "J_a"])
        else:  # pragma: no cover - internal
            raise ParameterError(f"unknown function '{which}'")
        cache[which] = f
        return f

    def state_derivative_function(self) -> ca.Function:
        """ẋ = f(x, u), x = (q_p, q̇_p) (12,), u = τ_a (6,): an SX Function for transcription."""
        return self._function("state_derivative")

    def terms_function(self) -> ca.Function:
        """(q_p, q̇_p) → (M_p, h_p, G_p, J_a) as one SX Function."""
        return self._function("terms")

    # -- variants ------------------------------------------------------------------------------
    def with_platform_mass(self, factor: float) -> "PGK6":
        """A copy whose platform mass and rotational inertia are multiplied by ``factor`` (> 0),
        centre of mass unchanged (e.g. 1.2 for a model 20 % heavier)."""
        factor = as_positive(factor, "platform mass factor")
        model = self.tree.model.copy()
        j = self.platform_joints[-1]
        body = model.inertias[j]
        model.inertias[j] = pin.Inertia(body.mass * factor, np.array(body.lever), np.array(body.inertia) * factor)
        robot = dataclasses.replace(self.tree, name=f"{self.tree.name} (platform x{factor:g})", model=model)
        robot.__dict__.pop("data", None)
        return PGK6(robot, singularity_threshold=self.singularity_threshold)

    def as_robot(self) -> "PlatformRobot":
        """The reduced-coordinate view (nq = nv = 6) used by controllers and the transcription."""
        return PlatformRobot(name=f"{self.name}-platform", model=self.tree.model, urdf_path=self.tree.urdf_path,
                             package_dirs=self.tree.package_dirs, end_effector=PLATFORM_LINK,
                             description="platform coordinates of a closed-chain robot",
                             side_data=self.tree.side_data, parallel=self)


@dataclass
class PlatformRobot(Robot):
    """A :class:`~toolkit.robot.Robot`-like view of a parallel robot in platform coordinates.

    ``nq = nv = 6`` (q_p, q̇_p); ``model`` is the tree's (24 DoF) and only serves geometry
    and visualisation: the dynamics are the reduced ones of ``parallel`` (a :class:`PGK6`).
    Controllers (:mod:`toolkit.pgk6.control`) and the transcription (``mpc.pgk6``) accept it.
    """

    parallel: PGK6 | None = None

    @property
    def nq(self) -> int:
        return 6

    @property
    def nv(self) -> int:
        return 6

    @property
    def joint_names(self) -> list[str]:
        return list(PLATFORM_JOINTS)

    def neutral(self) -> np.ndarray:
        """The home pose q_p."""
        return self.parallel.home.copy()

    def random_configuration(self, rng: np.random.Generator | None = None) -> np.ndarray:
        """A random pose within ±0.1 m and ±10° of home that satisfies the stroke limits."""
        rng = np.random.default_rng() if rng is None else rng
        for _ in range(1000):
            q = self.parallel.home + np.concatenate([rng.uniform(-0.1, 0.1, 3), np.deg2rad(rng.uniform(-10, 10, 3))])
            try:
                self.parallel.ik(q)
                return q
            except WorkspaceError:
                continue
        raise WorkspaceError("no feasible random pose found near home")


def load_pgk6(name_or_path: str | Path = "pgk6", **kwargs: Any) -> PGK6:
    """Load the bundled 6-PGK robot (or a generated one by URDF path)."""
    return PGK6.load(name_or_path, **kwargs)
