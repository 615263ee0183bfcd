r"""What each formulation of the inverse dynamics costs per trajectory point (seed 000, §2).

For generated serial chains of n revolute joints the joint torques

.. math::  \tau = M(q)\,\ddot q + C(q, \dot q)\,\dot q + G(q)

are built as CasADi SX graphs in several ways, and the operations of each graph are
counted by walking its instructions:

``lagrange``
    T and U from the link positions and velocities (forward kinematics written in
    CasADi from the model's joint placements and inertias, not taken from the bridge),
    L = T − U, then the Euler-Lagrange equations d/dt ∂L/∂q̇ − ∂L/∂q = τ with the second
    derivatives formed as explicit n×n matrices (``ca.jacobian``):
    τ = (∂²L/∂q̇²) q̈ + (∂²L/∂q̇∂q) q̇ − ∂L/∂q.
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
graphs as built are kept too (``raw``).

Modules, one concept each:

:mod:`.counting`      the operation counter and the seed's cost table (:data:`SEED_FORMULAS`)
:mod:`.chains`        the random serial chains
:mod:`.joints`        1-DoF joint kinematics in CasADi, for the hand-written forms
:mod:`.lagrange`      the Lagrange formulations (explicit Lagrangian, Uicker-Kahn)
:mod:`.formulations`  d'Alembert, Newton-Euler and the registry :data:`FORMULATIONS`
:mod:`.timing`        timing (SX VM, JIT-compiled C, numeric Pinocchio) and the RNEA check
:mod:`.result`        :class:`CostRow`, :class:`CostStudyResult`
:mod:`.study`         :func:`run_cost_study`, :func:`fit_exponent`
:mod:`.plots`         :func:`plot_cost_study`
"""

from __future__ import annotations

from .chains import chain_robot, random_chain
from .counting import (
    SEED_FORMULA_TEXT,
    SEED_FORMULAS,
    OperationCount,
    count_operations,
    seed_counts,
)
from .formulations import FORMULATIONS, dalembert_function, newton_euler_function
from .lagrange import lagrange_function, uicker_kahn_function
from .plots import plot_cost_study
from .result import CostRow, CostStudyResult
from .study import fit_exponent, run_cost_study
from .timing import JIT_FLAGS, MAX_JIT_INSTRUCTIONS

__all__ = [
    "FORMULATIONS",
    "JIT_FLAGS",
    "MAX_JIT_INSTRUCTIONS",
    "SEED_FORMULAS",
    "SEED_FORMULA_TEXT",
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
