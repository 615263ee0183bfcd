r"""What each formulation of the inverse dynamics costs per trajectory point (seed 000, §2).

For generated serial chains of n revolute joints the joint torques

.. math::  \tau = M(q)\,\ddot q + C(q, \dot q)\,\dot q + G(q)

are built as CasADi SX graphs in several ways, and the operations of each graph are
counted by walking its instructions (:func:`count_operations`):

``lagrange``
    T and U from the link positions and velocities (forward kinematics written here in
    CasADi from the model's joint placements and inertias, not taken from the bridge),
    L = T − U, then the Euler-Lagrange equations
    d/dt ∂L/∂q̇ − ∂L/∂q = τ with the second derivatives formed as explicit n×n matrices
    (``ca.jacobian``): τ = (∂²L/∂q̇²) q̈ + (∂²L/∂q̇∂q) q̇ − ∂L/∂q.
``lagrange_jtimes``
    the same Lagrangian, d/dt ∂L/∂q̇ by directional derivatives (``ca.jtimes``), no
    n×n matrix is ever formed.
``lagrange_uk``
    the closed-form Lagrange equations of Uicker and Kahn with 4×4 homogeneous matrices
    (the formulation behind the seed's O(n⁴) count, Fu, Gonzalez & Lee 1987, §3.2):
    τ_i = Σ_k D_ik q̈_k + Σ_k Σ_m h_ikm q̇_k q̇_m + c_i with
    D_ik = Σ_{j≥max(i,k)} Tr(U_jk J_j U_jiᵀ), h_ikm = Σ_{j≥max(i,k,m)} Tr(U_jkm J_j U_jiᵀ),
    c_i = −Σ_{j≥i} m_j gᵀ U_ji r̄_j, U_ij = ∂(⁰T_i)/∂q_j, J_j the pseudo-inertia.
``dalembert``
    the matrix form: M by the bridge's CRBA, C by the bridge's Coriolis matrix, G by its
    gravity, then τ = M q̈ + C q̇ + G.
``newton_euler``
    Pinocchio's recursive Newton-Euler algorithm through the bridge.

Counts are taken after common-subexpression elimination (``ca.cse``), i.e. each
distinct operation once, which is what a code generator evaluates; the counts of the
graphs as built are kept too (``raw``). Operation classes: multiplications are
``OP_MUL``, ``OP_SQ`` (x²) and ``OP_TWICE`` (2x); additions are ``OP_ADD`` and
``OP_SUB``; every other operation (sin, cos, negation, division, ...) is listed by name
under ``others``. Inputs, outputs and constants are not operations.

The seed's formulas (its cost table, DESIGN.md §5) are in :data:`SEED_FORMULAS`.
"""

from __future__ import annotations

import logging
import math
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin

from .exceptions import ParameterError
from .robot import Robot
from .symbolic import jit_compiled, symbolic_dynamics

logger = logging.getLogger(__name__)

__all__ = [
    "FORMULATIONS",
    "SEED_FORMULAS",
    "CostRow",
    "CostStudyResult",
    "OperationCount",
    "chain_robot",
    "count_operations",
    "dalembert_function",
    "fit_exponent",
    "lagrange_function",
    "newton_euler_function",
    "plot_cost_study",
    "random_chain",
    "run_cost_study",
    "seed_counts",
    "uicker_kahn_function",
]

_OP_NAMES: dict[int, str] = {
    getattr(ca, name): name[3:].lower() for name in dir(ca) if name.startswith("OP_")
}
_NOT_OPERATIONS = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_PARAMETER}
_MULTIPLICATIONS = {ca.OP_MUL, ca.OP_SQ, ca.OP_TWICE}
_ADDITIONS = {ca.OP_ADD, ca.OP_SUB}


# --------------------------------------------------------------------------- counting


@dataclass(frozen=True)
class OperationCount:
    """Operations of one CasADi SX graph.

    Attributes:
        multiplications: OP_MUL + OP_SQ + OP_TWICE instructions.
        additions: OP_ADD + OP_SUB instructions.
        others: every other operation by CasADi name (``sin``, ``cos``, ``neg``, ...).
    """

    multiplications: int
    additions: int
    others: dict[str, int] = field(default_factory=dict)

    @property
    def total(self) -> int:
        """All operations (inputs, outputs and constants excluded)."""
        return self.multiplications + self.additions + sum(self.others.values())

    def to_dict(self) -> dict[str, Any]:
        return {
            "multiplications": self.multiplications,
            "additions": self.additions,
            "others": dict(self.others),
            "total": self.total,
        }


def count_operations(f: ca.Function) -> OperationCount:
    """Count the operations of a CasADi Function by walking its instructions.

    ``f`` must be an SXFunction (an MXFunction is expanded to SX first). Every
    instruction k is classified by ``f.instruction_id(k)`` (``casadi.OP_*``).

    Raises:
        ParameterError: ``f`` is not a CasADi Function or cannot be expanded to SX.
    """
    if not isinstance(f, ca.Function):
        raise ParameterError(f"count_operations needs a casadi.Function, got {type(f).__name__}")
    if not f.is_a("SXFunction"):
        try:
            f = f.expand()
        except RuntimeError as exc:
            raise ParameterError(f"cannot expand '{f.name()}' to an SX graph: {exc}") from None
    counts = Counter(f.instruction_id(k) for k in range(f.n_instructions()))
    others = {
        _OP_NAMES.get(op, str(op)): c
        for op, c in sorted(counts.items())
        if op not in _NOT_OPERATIONS | _MULTIPLICATIONS | _ADDITIONS
    }
    return OperationCount(
        multiplications=sum(counts[op] for op in _MULTIPLICATIONS),
        additions=sum(counts[op] for op in _ADDITIONS),
        others=others,
    )


def _with_cse(f: ca.Function) -> ca.Function:
    """The same Function with common subexpressions merged (``ca.cse``)."""
    args = f.sx_in()
    outs = f.call(args)
    return ca.Function(f.name(), args, [ca.cse(o) for o in outs], f.name_in(), f.name_out())


# --------------------------------------------------------------------------- the seed


def _poly(*coefficients: float) -> Callable[[float], float]:
    """Polynomial c0 n^k + c1 n^(k-1) + ... + ck."""

    def p(n: float) -> float:
        value = 0.0
        for c in coefficients:
            value = value * n + c
        return value

    return p


#: The seed's cost per trajectory point: family -> (multiplications(n), additions(n)).
SEED_FORMULAS: dict[str, tuple[Callable[[float], float], Callable[[float], float]]] = {
    "lagrange": (
        _poly(128 / 3, 512 / 3, 739 / 3, 160 / 3, 0.0),
        _poly(98 / 3, 781 / 6, 559 / 3, 245 / 6, 0.0),
    ),
    "dalembert": (_poly(13 / 6, 105 / 2, 268 / 3, 69.0), _poly(4 / 3, 44.0, 146 / 3, 45.0)),
    "newton_euler": (_poly(132.0, 0.0), _poly(111.0, -4.0)),
}

#: Printable form of :data:`SEED_FORMULAS`.
SEED_FORMULA_TEXT: dict[str, tuple[str, str]] = {
    "lagrange": ("128/3 n⁴ + 512/3 n³ + 739/3 n² + 160/3 n", "98/3 n⁴ + 781/6 n³ + 559/3 n² + 245/6 n"),
    "dalembert": ("13/6 n³ + 105/2 n² + 268/3 n + 69", "4/3 n³ + 44 n² + 146/3 n + 45"),
    "newton_euler": ("132 n", "111 n − 4"),
}


def seed_counts(family: str, n: int) -> tuple[float, float]:
    """The seed's (multiplications, additions) for ``family`` and n joints."""
    try:
        mul, add = SEED_FORMULAS[family]
    except KeyError:
        raise ParameterError(f"unknown family '{family}': choose one of {sorted(SEED_FORMULAS)}") from None
    return mul(n), add(n)


# --------------------------------------------------------------------------- models


def _random_rotational_inertia(rng: np.random.Generator, mass: float) -> np.ndarray:
    """Inertia (kg m²) about the centre of mass of a randomly sized, randomly turned box."""
    a, b, c = rng.uniform(0.05, 0.4, 3)
    principal = mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return Q @ principal @ Q.T


def random_chain(n: int, seed: int = 0) -> pin.Model:
    """A serial chain of ``n`` revolute joints with random geometry and inertias.

    Modified Denavit-Hartenberg geometry (Craig): joint i turns about its own z axis and
    sits at Trans_x(a) Rot_x(α) Trans_z(d) from joint i−1, with α ~ U(−π, π),
    a ~ U(0.1, 0.5) m, d ~ U(0, 0.3) m (the first joint at the origin, α = a = 0).
    Each link: mass ~ U(1, 10) kg, centre of mass ~ U(−0.2, 0.2)³ m in the joint frame,
    rotational inertia of a box with sides ~ U(0.05, 0.4) m turned at random (so it is
    physically consistent). Gravity 9.81 m/s² along −z; no armature.

    Args:
        n: number of joints, 1 ≤ n ≤ 64.
        seed: seed of the numpy Generator that draws the parameters.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= 64:
        raise ParameterError(f"the number of joints n must be an integer in [1, 64], got {n!r}")
    rng = np.random.default_rng(seed)
    model = pin.Model()
    model.name = f"chain_{n}"
    parent = 0
    for i in range(n):
        alpha = rng.uniform(-np.pi, np.pi) if i else 0.0
        a = rng.uniform(0.1, 0.5) if i else 0.0
        d = rng.uniform(0.0, 0.3)
        R = pin.utils.rotate("x", alpha)
        placement = pin.SE3(R, np.array([a, 0.0, 0.0]) + R @ np.array([0.0, 0.0, d]))
        joint = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        mass = rng.uniform(1.0, 10.0)
        com = rng.uniform(-0.2, 0.2, 3)
        inertia = pin.Inertia(mass, com, _random_rotational_inertia(rng, mass))
        model.appendBodyToJoint(joint, inertia, pin.SE3.Identity())
        joint_frame = model.addJointFrame(joint, -1)
        model.addBodyFrame(f"link{i + 1}", joint, pin.SE3.Identity(), joint_frame)
        parent = joint
    model.gravity = pin.Motion(np.array([0.0, 0.0, -9.81]), np.zeros(3))
    return model


def chain_robot(model: pin.Model, name: str | None = None) -> Robot:
    """Wrap a Python-built model (e.g. :func:`random_chain`) as a :class:`Robot`."""
    label = name or model.name or "generated"
    return Robot(name=label, model=model, urdf_path=Path(f"<generated:{label}>"),
                 description="model built in Python (no URDF)")


# --------------------------------------------------------------------------- formulations


def _joint_axis(model: pin.Model, j: int) -> tuple[str, np.ndarray]:
    """('revolute' | 'prismatic', unit axis in the joint frame) of a 1-DoF joint."""
    joint = model.joints[j]
    short = joint.shortname()
    axes = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}
    if short in {"JointModelRX", "JointModelRY", "JointModelRZ"}:
        return "revolute", axes[short[-1]]
    if short in {"JointModelPX", "JointModelPY", "JointModelPZ"}:
        return "prismatic", axes[short[-1]]
    if short in {"JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"}:
        kind = "revolute" if "Revolute" in short else "prismatic"
        return kind, np.asarray(joint.axis, dtype=np.float64)
    raise ParameterError(
        f"joint '{model.names[j]}' is a {short}: the hand-written Lagrange formulations "
        "support 1-DoF revolute and prismatic joints only"
    )


def _skew(e: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])


def _joint_motion(kind: str, axis: np.ndarray, qj: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Rotation (3×3) and translation (3) of a 1-DoF joint at coordinate ``qj``.

    Revolute: Rodrigues R = I + sin q [e]× + (1 − cos q) [e]×², no translation.
    Prismatic: R = I, p = e q.
    """
    if kind == "prismatic":
        return ca.SX.eye(3), ca.DM(axis) * qj
    K = ca.DM(_skew(axis))
    K2 = ca.DM(_skew(axis) @ _skew(axis))
    return ca.SX.eye(3) + ca.sin(qj) * K + (1 - ca.cos(qj)) * K2, ca.SX.zeros(3)


def _check_vector_space(model: pin.Model) -> None:
    if model.nq != model.nv or model.nv != model.njoints - 1:
        raise ParameterError(
            "the hand-written Lagrange formulations need a model of 1-DoF joints "
            f"(nq = nv = njoints − 1), got nq={model.nq}, nv={model.nv}, njoints={model.njoints}"
        )


def _symbols(n: int) -> tuple[ca.SX, ca.SX, ca.SX]:
    return ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("a", n)


def lagrange_function(model: pin.Model, method: str = "jacobian") -> ca.Function:
    r"""Inverse dynamics τ(q, q̇, q̈) from the Lagrangian, built with CasADi (no bridge).

    Forward kinematics from the model's joint placements: ⁰T_i = ⁰T_λ(i) · placement_i ·
    joint_i(q_i). Link velocities: v_ci = ∂p_ci/∂q · q̇ (``ca.jtimes``) for the centre of
    mass p_ci, ω_i = ω_λ(i) + ⁰R_i e_i q̇_i for a revolute joint. Energies (J)

    .. math::  T = \sum_i \tfrac12 m_i v_{ci}^T v_{ci} + \tfrac12 \omega_i^T R_i I_i R_i^T \omega_i
               + \tfrac12 \sum_j I_{a,j} \dot q_j^2, \qquad U = -\sum_i m_i g^T p_{ci}

    and τ = d/dt ∂L/∂q̇ − ∂L/∂q with L = T − U.

    Args:
        model: a tree of 1-DoF revolute/prismatic joints (X/Y/Z or unaligned).
        method: ``"jacobian"`` forms ∂²L/∂q̇² and ∂²L/∂q̇∂q as explicit n×n matrices,
            τ = (∂²L/∂q̇²) q̈ + (∂²L/∂q̇∂q) q̇ − ∂L/∂q; ``"jtimes"`` takes directional
            derivatives, d/dt ∂L/∂q̇ = jtimes(∂L/∂q̇, q, q̇) + jtimes(∂L/∂q̇, q̇, q̈).
    """
    if method not in {"jacobian", "jtimes"}:
        raise ParameterError(f"method must be 'jacobian' or 'jtimes', got '{method}'")
    _check_vector_space(model)
    n = model.nv
    q, v, a = _symbols(n)
    g = ca.DM(np.asarray(model.gravity.linear, dtype=np.float64))
    rotation: dict[int, ca.SX] = {0: ca.SX.eye(3)}
    position: dict[int, ca.SX] = {0: ca.SX.zeros(3)}
    omega: dict[int, ca.SX] = {0: ca.SX.zeros(3)}
    T: ca.SX = ca.SX(0)
    U: ca.SX = ca.SX(0)
    for j in range(1, model.njoints):
        parent = model.parents[j]
        iq = model.idx_qs[j]
        kind, axis = _joint_axis(model, j)
        placement = model.jointPlacements[j]
        R_parent, p_parent = rotation[parent], position[parent]
        R_before = R_parent @ ca.DM(np.asarray(placement.rotation))
        p_joint = p_parent + R_parent @ ca.DM(np.asarray(placement.translation))
        R_joint, p_motion = _joint_motion(kind, axis, q[iq])
        rotation[j] = R_before @ R_joint
        position[j] = p_joint + R_before @ p_motion
        omega[j] = omega[parent] + (R_before @ ca.DM(axis)) * v[iq] if kind == "revolute" else omega[parent]
        body = model.inertias[j]
        if body.mass > 0:
            p_com = position[j] + rotation[j] @ ca.DM(np.asarray(body.lever))
            v_com = ca.jtimes(p_com, q, v)
            w_body = rotation[j].T @ omega[j]
            T = T + 0.5 * body.mass * ca.dot(v_com, v_com)
            T = T + 0.5 * ca.dot(w_body, ca.DM(np.asarray(body.inertia)) @ w_body)
            U = U - body.mass * ca.dot(g, p_com)
    armature = np.asarray(model.armature, dtype=np.float64)
    if np.any(armature != 0):
        T = T + 0.5 * ca.dot(v, ca.DM(armature) * v)
    L = T - U
    dL_dv = ca.jacobian(L, v).T
    dL_dq = ca.jacobian(L, q).T
    if method == "jacobian":
        tau = ca.jacobian(dL_dv, v) @ a + ca.jacobian(dL_dv, q) @ v - dL_dq
        name = "lagrange"
    else:
        tau = ca.jtimes(dL_dv, v, a) + ca.jtimes(dL_dv, q, v) - dL_dq
        name = "lagrange_jtimes"
    return ca.Function(name, [q, v, a], [tau], ["q", "v", "a"], ["tau"])


def _homogeneous(R: Any, p: Any) -> ca.SX:
    T = ca.SX.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def uicker_kahn_function(model: pin.Model) -> ca.Function:
    r"""Inverse dynamics by the closed-form Lagrange equations with 4×4 matrices (Uicker-Kahn).

    With A_j = placement_j · joint_j(q_j), ⁰T_i = A_1 ⋯ A_i and the joint generator Q_j
    (∂A_j/∂q_j = A_j Q_j):

    .. math::  U_{ij} = {}^0T_j Q_j\, {}^jT_i, \quad
               U_{ijk} = {}^0T_j Q_j\, {}^jT_k Q_k\, {}^kT_i \ (j \le k), \\
               \tau_i = \sum_k D_{ik}\ddot q_k + \sum_{k,m} h_{ikm}\dot q_k \dot q_m + c_i,\quad
               D_{ik} = \sum_{j \ge \max(i,k)} \mathrm{Tr}(U_{jk} J_j U_{ji}^T), \\
               h_{ikm} = \sum_{j \ge \max(i,k,m)} \mathrm{Tr}(U_{jkm} J_j U_{ji}^T), \quad
               c_i = -\sum_{j \ge i} m_j\, (g^T, 0)\, U_{ji}\, \bar r_j

    J_j is the link's pseudo-inertia about its joint frame, r̄_j its homogeneous centre of
    mass. Armature adds I_a q̈. The sums run over all k and m as written (h_ikm = h_imk is
    formed once and used twice); each U J product is formed once. Serial chains only (each
    joint's parent is the previous).
    """
    _check_vector_space(model)
    n = model.nv
    for j in range(1, model.njoints):
        if model.parents[j] != j - 1:
            raise ParameterError("uicker_kahn_function needs a serial chain (joint j's parent is j − 1)")
    q, v, a = _symbols(n)
    A: list[ca.SX] = []
    Q: list[ca.DM] = []
    J: list[ca.DM] = []
    for j in range(1, n + 1):
        kind, axis = _joint_axis(model, j)
        pl = model.jointPlacements[j]
        R_joint, p_motion = _joint_motion(kind, axis, q[j - 1])
        R_pl = ca.DM(np.asarray(pl.rotation))
        A.append(_homogeneous(R_pl @ R_joint, ca.DM(np.asarray(pl.translation)) + R_pl @ p_motion))
        gen = np.zeros((4, 4))
        if kind == "revolute":
            gen[:3, :3] = _skew(axis)
        else:
            gen[:3, 3] = axis
        Q.append(ca.DM(gen))
        body = model.inertias[j]
        m, c = float(body.mass), np.asarray(body.lever, dtype=np.float64)
        I_o = np.asarray(body.inertia) + m * (c @ c * np.eye(3) - np.outer(c, c))
        pseudo = np.zeros((4, 4))
        pseudo[:3, :3] = 0.5 * np.trace(I_o) * np.eye(3) - I_o
        pseudo[:3, 3] = pseudo[3, :3] = m * c
        pseudo[3, 3] = m
        J.append(ca.DM(pseudo))
    # chain[(i, k)] = A_{i+1} ... A_k (1-based joint indices, i ≤ k), chain[(0, k)] = ⁰T_k
    chain: dict[tuple[int, int], ca.SX] = {}
    for i in range(n + 1):
        M = ca.SX.eye(4)
        chain[(i, i)] = M
        for k in range(i + 1, n + 1):
            M = M @ A[k - 1]
            chain[(i, k)] = M
    U = {(i, j): chain[(0, j)] @ Q[j - 1] @ chain[(j, i)] for i in range(1, n + 1) for j in range(1, i + 1)}
    # Each product with a pseudo-inertia is formed once: UJ[j, k] = U_jk J_j and
    # U3J[j, k, m] = U_jkm J_j (k ≤ m; U_jkm = U_jmk).
    UJ = {(j, k): U[(j, k)] @ J[j - 1] for (j, k) in U}
    U3J: dict[tuple[int, int, int], ca.SX] = {}
    for j in range(1, n + 1):
        for k in range(1, j + 1):
            for m in range(k, j + 1):
                U_jkm = chain[(0, k)] @ Q[k - 1] @ chain[(k, m)] @ Q[m - 1] @ chain[(m, j)]
                U3J[(j, k, m)] = U_jkm @ J[j - 1]

    def trace(XJ: ca.SX, Y: ca.SX) -> ca.SX:  # Tr(X J Yᵀ) = Σ (X J) ∘ Y
        return ca.sum1(ca.sum2(XJ * Y))

    g = ca.DM(np.r_[np.asarray(model.gravity.linear, dtype=np.float64), 0.0]).T
    armature = np.asarray(model.armature, dtype=np.float64)
    tau = []
    for i in range(1, n + 1):
        t = ca.SX(0)
        for k in range(1, n + 1):
            D = ca.SX(0)
            for j in range(max(i, k), n + 1):
                D = D + trace(UJ[(j, k)], U[(j, i)])
            t = t + D * a[k - 1]
        h: dict[tuple[int, int], ca.SX] = {}
        for k in range(1, n + 1):
            for m in range(k, n + 1):
                hkm = ca.SX(0)
                for j in range(max(i, m), n + 1):
                    hkm = hkm + trace(U3J[(j, k, m)], U[(j, i)])
                h[(k, m)] = hkm
        for k in range(1, n + 1):
            for m in range(1, n + 1):
                t = t + h[(min(k, m), max(k, m))] * v[k - 1] * v[m - 1]
        for j in range(i, n + 1):
            body = model.inertias[j]
            r_bar = ca.DM(np.r_[np.asarray(body.lever, dtype=np.float64), 1.0])
            t = t - body.mass * (g @ U[(j, i)] @ r_bar)
        if armature[i - 1] != 0:
            t = t + armature[i - 1] * a[i - 1]
        tau.append(t)
    return ca.Function("lagrange_uk", [q, v, a], [ca.vertcat(*tau)], ["q", "v", "a"], ["tau"])


def dalembert_function(model: pin.Model) -> ca.Function:
    """τ = M(q) q̈ + C(q, q̇) q̇ + G(q) with M, C, G from the bridge (CRBA, Coriolis, gravity)."""
    sym = symbolic_dynamics(model)
    q, v, a = _symbols(model.nv)
    if model.nq != model.nv:
        q = ca.SX.sym("q", model.nq)
    tau = ca.mtimes(sym.crba()(q), a) + ca.mtimes(sym.coriolis()(q, v), v) + sym.gravity()(q)
    return ca.Function("dalembert", [q, v, a], [tau], ["q", "v", "a"], ["tau"])


def newton_euler_function(model: pin.Model) -> ca.Function:
    """τ = RNEA(q, q̇, q̈): Pinocchio's recursive Newton-Euler through the bridge."""
    return symbolic_dynamics(model).rnea()


#: name -> (builder(model) -> casadi.Function tau(q, v, a), the seed's family).
FORMULATIONS: dict[str, tuple[Callable[[pin.Model], ca.Function], str]] = {
    "lagrange": (lambda m: lagrange_function(m, "jacobian"), "lagrange"),
    "lagrange_jtimes": (lambda m: lagrange_function(m, "jtimes"), "lagrange"),
    "lagrange_uk": (uicker_kahn_function, "lagrange"),
    "dalembert": (dalembert_function, "dalembert"),
    "newton_euler": (newton_euler_function, "newton_euler"),
}


# --------------------------------------------------------------------------- the study


@dataclass
class CostRow:
    """One formulation at one n.

    Attributes:
        n: number of joints.
        formulation: key of :data:`FORMULATIONS`.
        family: the seed's family it is compared with.
        counts: operations after ``ca.cse`` (the figures compared with the seed).
        raw: operations of the graph as built.
        seed_multiplications, seed_additions: the seed's formulas at n.
        build_time_s: time to build the graph and merge subexpressions (s).
        casadi_time_s: CasADi SX virtual machine time per trajectory point (s), from a
            ``map`` over many points, or None when not timed.
        compiled_time_s: the same ``map`` JIT-compiled to C (gcc -O1) per point (s), or None
            when not asked for or the graph is too large (``MAX_JIT_INSTRUCTIONS``).
        compile_time_s: the one-off JIT compilation of that map (s).
        numeric_time_s: numeric Pinocchio time per point (s), None where Pinocchio has no
            such algorithm (the Lagrange forms) or when not timed.
        max_abs_error: largest |τ − τ_RNEA| (N m) on random states (numeric Pinocchio).
    """

    n: int
    formulation: str
    family: str
    counts: OperationCount
    raw: OperationCount
    seed_multiplications: float
    seed_additions: float
    build_time_s: float
    casadi_time_s: float | None = None
    compiled_time_s: float | None = None
    compile_time_s: float | None = None
    numeric_time_s: float | None = None
    max_abs_error: float = float("nan")

    @property
    def ratio_multiplications(self) -> float:
        """Our multiplications / the seed's."""
        return self.counts.multiplications / self.seed_multiplications

    @property
    def ratio_additions(self) -> float:
        """Our additions / the seed's."""
        return self.counts.additions / self.seed_additions

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["counts"] = self.counts.to_dict()
        d["raw"] = self.raw.to_dict()
        d["ratio_multiplications"] = self.ratio_multiplications
        d["ratio_additions"] = self.ratio_additions
        return d


@dataclass
class CostStudyResult:
    """Operation counts, timings and fitted growth exponents of every formulation.

    Attributes:
        rows: one :class:`CostRow` per (n, formulation).
        exponents: formulation -> {"multiplications": p, "additions": p}, the slope of the
            log-log least-squares line through the largest n (``fit_ns``).
        seed_exponents: family -> the same fit of the seed's polynomials on ``fit_ns``.
        marginal: formulation -> {"multiplications": Δ, "additions": Δ}, the cost of the
            last joint added, count(max_n) − count(max_n − 1) (compare 132 and 111 for
            Newton-Euler: a linear count a n + b has a log-log slope above 1 when b < 0).
        fit_ns: the n used for the fits.
        max_n, seed: the study's parameters.
    """

    rows: list[CostRow]
    exponents: dict[str, dict[str, float]]
    seed_exponents: dict[str, dict[str, float]]
    marginal: dict[str, dict[str, int]]
    fit_ns: list[int]
    max_n: int
    seed: int

    @property
    def formulations(self) -> list[str]:
        return list(dict.fromkeys(r.formulation for r in self.rows))

    def row(self, formulation: str, n: int) -> CostRow:
        for r in self.rows:
            if r.formulation == formulation and r.n == n:
                return r
        raise ParameterError(f"no row for formulation '{formulation}' at n = {n}")

    def table(self) -> list[dict[str, Any]]:
        """Flat rows (one per n and formulation) for printing or a DataFrame."""
        return [
            {
                "n": r.n,
                "formulation": r.formulation,
                "mul": r.counts.multiplications,
                "add": r.counts.additions,
                "other": sum(r.counts.others.values()),
                "seed_mul": round(r.seed_multiplications, 1),
                "seed_add": round(r.seed_additions, 1),
                "mul/seed": r.ratio_multiplications,
                "add/seed": r.ratio_additions,
                "casadi_us": None if r.casadi_time_s is None else 1e6 * r.casadi_time_s,
                "compiled_us": None if r.compiled_time_s is None else 1e6 * r.compiled_time_s,
                "pinocchio_us": None if r.numeric_time_s is None else 1e6 * r.numeric_time_s,
                "max_err": r.max_abs_error,
            }
            for r in self.rows
        ]

    def to_dict(self) -> dict[str, Any]:
        return {
            "max_n": self.max_n,
            "seed": self.seed,
            "fit_ns": list(self.fit_ns),
            "exponents": self.exponents,
            "seed_exponents": self.seed_exponents,
            "marginal": self.marginal,
            "seed_formulas": {k: {"multiplications": m, "additions": a} for k, (m, a) in SEED_FORMULA_TEXT.items()},
            "rows": [r.to_dict() for r in self.rows],
        }


def fit_exponent(ns: Sequence[float], values: Sequence[float]) -> float:
    """Slope p of the least-squares line log(value) = p log(n) + c."""
    ns_arr = np.asarray(ns, dtype=np.float64)
    vals = np.asarray(values, dtype=np.float64)
    if ns_arr.size < 2 or ns_arr.shape != vals.shape:
        raise ParameterError("fit_exponent needs at least two (n, value) pairs of equal length")
    if np.any(ns_arr <= 0) or np.any(vals <= 0):
        raise ParameterError("fit_exponent needs positive n and values")
    slope, _ = np.polyfit(np.log(ns_arr), np.log(vals), 1)
    return float(slope)


def _best_time(fn: Callable[[], Any], repeat: int, number: int) -> float:
    best = math.inf
    for _ in range(repeat):
        start = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - start) / number)
    return best


# The mapped function JIT-compiled by gcc (toolkit.symbolic.jit_compiled) with these flags.
JIT_FLAGS = ("-O1",)
# Larger graphs take gcc minutes (Lagrange at n = 12 is 170k instructions): not compiled.
MAX_JIT_INSTRUCTIONS = 20_000


def _time_casadi(f: ca.Function, n: int, rng: np.random.Generator, points: int | None,
                 compiled: bool = False) -> tuple[float, float | None, float | None]:
    """Seconds per point of ``f`` through ``map``: on the SX virtual machine, and JIT-compiled.

    Returns (vm_time, compiled_time or None, compile_time or None).
    """
    if points is None:
        points = int(np.clip(2e6 / max(f.n_instructions(), 1), 20, 2000))
    fm = f.map(points)
    args = [rng.uniform(-1.0, 1.0, (n, points)) for _ in range(3)]
    reference = np.asarray(fm(*args))  # also the warm-up
    vm = _best_time(lambda: fm(*args), repeat=3, number=1) / points
    if not compiled or f.n_instructions() > MAX_JIT_INSTRUCTIONS:
        return vm, None, None
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="pinmpc_jit_") as tmp:
        fj = jit_compiled(fm, tmp, JIT_FLAGS)
        out = np.asarray(fj(*args))
    compile_s = time.perf_counter() - start
    if not np.allclose(out, reference, rtol=1e-9, atol=1e-9):
        raise RuntimeError(f"JIT-compiled {f.name()} disagrees with the virtual machine")
    return vm, _best_time(lambda: fj(*args), repeat=3, number=1) / points, compile_s


def _time_numeric(model: pin.Model, formulation: str, rng: np.random.Generator) -> float | None:
    """Seconds per point of numeric Pinocchio (Python call overhead included)."""
    data = model.createData()
    q, v, a = (rng.uniform(-1.0, 1.0, model.nv) for _ in range(3))
    if formulation == "newton_euler":
        return _best_time(lambda: pin.rnea(model, data, q, v, a), repeat=3, number=500)
    if formulation == "dalembert":

        def matrix_form() -> np.ndarray:
            M = pin.crba(model, data, q)  # the Python binding returns the full symmetric M
            C = pin.computeCoriolisMatrix(model, data, q, v)
            return M @ a + C @ v + pin.computeGeneralizedGravity(model, data, q)

        return _best_time(matrix_form, repeat=3, number=200)
    return None


def _max_error(f: ca.Function, model: pin.Model, rng: np.random.Generator, samples: int = 3) -> float:
    data = model.createData()
    worst = 0.0
    for _ in range(samples):
        q, v, a = (rng.uniform(-np.pi, np.pi, model.nv) for _ in range(3))
        tau = np.asarray(f(q, v, a), dtype=np.float64).reshape(-1)
        worst = max(worst, float(np.max(np.abs(tau - pin.rnea(model, data, q, v, a)))))
    return worst


def run_cost_study(
    max_n: int = 12,
    seed: int = 0,
    *,
    formulations: Sequence[str] | None = None,
    min_n: int = 1,
    timing: bool = True,
    timing_points: int | None = None,
    fit_min_n: int | None = None,
    compiled: bool = False,
) -> CostStudyResult:
    """Count, check and time every formulation for chains of n = min_n … max_n joints.

    Args:
        max_n: largest chain (1 ≤ max_n ≤ 16; the Uicker-Kahn build grows as n⁴).
        seed: seed of the chains' random parameters (the chains are nested: chain n is
            the first n links of chain n + 1) and of the random test states.
        formulations: keys of :data:`FORMULATIONS` (default all).
        min_n: smallest chain.
        timing: also time the CasADi functions and numeric Pinocchio.
        timing_points: points per ``map`` evaluation (default: about 2·10⁶ instructions).
        fit_min_n: smallest n in the exponent fits (default: the upper half, ⌈max_n/2⌉).
        compiled: also time the functions JIT-compiled to C (needs gcc; graphs above
            ``MAX_JIT_INSTRUCTIONS`` are not compiled and get None).
    """
    if isinstance(max_n, bool) or not isinstance(max_n, (int, np.integer)) or not 1 <= max_n <= 16:
        raise ParameterError(f"max_n must be an integer in [1, 16], got {max_n!r}")
    if not isinstance(min_n, (int, np.integer)) or not 1 <= min_n <= max_n:
        raise ParameterError(f"min_n must be an integer in [1, max_n={max_n}], got {min_n!r}")
    names = list(FORMULATIONS) if formulations is None else list(formulations)
    unknown = [f for f in names if f not in FORMULATIONS]
    if unknown or not names:
        raise ParameterError(f"unknown formulation(s) {unknown}: choose from {sorted(FORMULATIONS)}")
    rng = np.random.default_rng(seed)
    rows: list[CostRow] = []
    for n in range(min_n, max_n + 1):
        model = random_chain(n, seed)
        for name in names:
            builder, family = FORMULATIONS[name]
            start = time.perf_counter()
            f_raw = builder(model)
            f = _with_cse(f_raw)
            build = time.perf_counter() - start
            seed_mul, seed_add = seed_counts(family, n)
            row = CostRow(
                n=n,
                formulation=name,
                family=family,
                counts=count_operations(f),
                raw=count_operations(f_raw),
                seed_multiplications=seed_mul,
                seed_additions=seed_add,
                build_time_s=build,
                max_abs_error=_max_error(f, model, rng),
            )
            if timing:
                row.casadi_time_s, row.compiled_time_s, row.compile_time_s = _time_casadi(
                    f, n, rng, timing_points, compiled)
                row.numeric_time_s = _time_numeric(model, name, rng)
            logger.info("n=%d %s: %d mul, %d add (built in %.2f s)", n, name,
                        row.counts.multiplications, row.counts.additions, build)
            rows.append(row)
    lo = fit_min_n if fit_min_n is not None else max(min_n, math.ceil(max_n / 2))
    fit_ns = [n for n in range(min_n, max_n + 1) if n >= lo]
    if len(fit_ns) < 2:
        fit_ns = list(range(max(min_n, max_n - 1), max_n + 1))
    exponents: dict[str, dict[str, float]] = {}
    if len(fit_ns) >= 2:
        for name in names:
            sel = [r for r in rows if r.formulation == name and r.n in fit_ns]
            exponents[name] = {
                "multiplications": fit_exponent([r.n for r in sel], [r.counts.multiplications for r in sel]),
                "additions": fit_exponent([r.n for r in sel], [r.counts.additions for r in sel]),
            }
    seed_exponents = {}
    if len(fit_ns) >= 2:
        seed_exponents = {
            fam: {
                "multiplications": fit_exponent(fit_ns, [mul(n) for n in fit_ns]),
                "additions": fit_exponent(fit_ns, [add(n) for n in fit_ns]),
            }
            for fam, (mul, add) in SEED_FORMULAS.items()
        }
    marginal: dict[str, dict[str, int]] = {}
    if max_n > min_n:
        for name in names:
            last = next(r for r in rows if r.formulation == name and r.n == max_n)
            prev = next(r for r in rows if r.formulation == name and r.n == max_n - 1)
            marginal[name] = {
                "multiplications": last.counts.multiplications - prev.counts.multiplications,
                "additions": last.counts.additions - prev.counts.additions,
            }
    return CostStudyResult(rows=rows, exponents=exponents, seed_exponents=seed_exponents, marginal=marginal,
                           fit_ns=fit_ns if len(fit_ns) >= 2 else [], max_n=int(max_n), seed=int(seed))


_STYLE = {
    "lagrange": ("tab:red", "o"),
    "lagrange_jtimes": ("tab:orange", "v"),
    "lagrange_uk": ("tab:purple", "D"),
    "dalembert": ("tab:blue", "s"),
    "newton_euler": ("tab:green", "^"),
}
_FAMILY_COLOR = {"lagrange": "tab:purple", "dalembert": "tab:blue", "newton_euler": "tab:green"}


def plot_cost_study(result: CostStudyResult, path: str | Path) -> Path:
    """Write a PNG: multiplications and additions per point vs n (log-log), our counts as
    markers, the seed's formulas as dashed lines. Returns the path written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    ns_all = sorted({r.n for r in result.rows})
    grid = np.linspace(min(ns_all), max(ns_all), 200)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), sharey=True)
    for ax, kind, idx in ((axes[0], "multiplications", 0), (axes[1], "additions", 1)):
        for name in result.formulations:
            sel = sorted((r for r in result.rows if r.formulation == name), key=lambda r: r.n)
            color, marker = _STYLE.get(name, ("black", "x"))
            p = result.exponents.get(name, {}).get(kind)
            label = name if p is None else f"{name} (∝ n$^{{{p:.2f}}}$)"
            pts = [(r.n, getattr(r.counts, kind)) for r in sel if getattr(r.counts, kind) > 0]  # log axes
            ax.loglog([n for n, _ in pts], [c for _, c in pts], marker=marker, color=color, linestyle="-",
                      label=label)
        for fam, formulas in SEED_FORMULAS.items():
            ax.loglog(grid, [formulas[idx](n) for n in grid], linestyle="--", color=_FAMILY_COLOR[fam],
                      alpha=0.7, label=f"seed {fam}: {SEED_FORMULA_TEXT[fam][idx]}")
        ax.set_xlabel("number of joints n")
        ax.set_title(f"{kind} per trajectory point")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("operations")
    for ax in axes:
        ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(f"Cost of the inverse dynamics τ(q, q̇, q̈), random serial chains (seed {result.seed})")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
