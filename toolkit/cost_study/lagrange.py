r"""Inverse dynamics from the Lagrangian, written here in CasADi (not taken from the bridge).

Two formulations of the Euler-Lagrange equations d/dt ∂L/∂q̇ − ∂L/∂q = τ, L = T − U:

:func:`lagrange_function`
    T and U from the link positions and velocities of forward kinematics built from the
    model's joint placements and inertias; the time derivative either with explicit n×n
    second-derivative matrices (``ca.jacobian``) or by directional derivatives
    (``ca.jtimes``, no n×n matrix is formed).
:func:`uicker_kahn_function`
    the closed-form equations of Uicker and Kahn with 4×4 homogeneous matrices, the
    formulation behind the seed's O(n⁴) count (Fu, Gonzalez & Lee 1987, §3.2).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin

from ..exceptions import ParameterError
from .joints import (
    check_vector_space,
    homogeneous,
    joint_axis,
    joint_motion,
    skew,
    state_symbols,
)

__all__ = ["lagrange_function", "uicker_kahn_function"]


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
    check_vector_space(model)
    n = model.nv
    q, v, a = state_symbols(n)
    g = ca.DM(np.asarray(model.gravity.linear, dtype=np.float64))
    rotation: dict[int, ca.SX] = {0: ca.SX.eye(3)}
    position: dict[int, ca.SX] = {0: ca.SX.zeros(3)}
    omega: dict[int, ca.SX] = {0: ca.SX.zeros(3)}
    T: ca.SX = ca.SX(0)
    U: ca.SX = ca.SX(0)
    for j in range(1, model.njoints):
        parent = model.parents[j]
        iq = model.idx_qs[j]
        kind, axis = joint_axis(model, j)
        placement = model.jointPlacements[j]
        R_parent, p_parent = rotation[parent], position[parent]
        R_before = R_parent @ ca.DM(np.asarray(placement.rotation))
        p_joint = p_parent + R_parent @ ca.DM(np.asarray(placement.translation))
        R_joint, p_motion = joint_motion(kind, axis, q[iq])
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
    check_vector_space(model)
    n = model.nv
    for j in range(1, model.njoints):
        if model.parents[j] != j - 1:
            raise ParameterError("uicker_kahn_function needs a serial chain (joint j's parent is j − 1)")
    q, v, a = state_symbols(n)
    A: list[ca.SX] = []
    Q: list[ca.DM] = []
    J: list[ca.DM] = []
    for j in range(1, n + 1):
        kind, axis = joint_axis(model, j)
        pl = model.jointPlacements[j]
        R_joint, p_motion = joint_motion(kind, axis, q[j - 1])
        R_pl = ca.DM(np.asarray(pl.rotation))
        A.append(homogeneous(R_pl @ R_joint, ca.DM(np.asarray(pl.translation)) + R_pl @ p_motion))
        gen = np.zeros((4, 4))
        if kind == "revolute":
            gen[:3, :3] = skew(axis)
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
