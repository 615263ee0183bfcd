r"""Real-time iteration (RTI) NMPC: one SQP step per sampling instant on proxqp.

The RTI scheme (Diehl, Bock, Schlöder 2005) replaces the full NLP solve of
:class:`~mpc.nlp.nmpc.NMPC` by a single Gauss-Newton SQP step per sampling instant,
split in two phases:

* **preparation** (before the new state is known): fold the last QP step into the
  iterate, shift it by one interval, linearise the dynamics and the cost around it, build
  the QP matrices, load them into proxqp and (``predictor=True``, the default) solve the
  QP once at the predicted state Δx₀ = 0;
* **feedback** (once the measurement ``y`` arrives): embed ``Δx₀ = y − x̄₀``, which only
  moves the QP's gradient and constraint bounds, and return ``u₀`` of the new QP's
  solution. By default (condensed QP) the preparation also differentiated the predicted
  solution with respect to Δx₀ on its active set, so the feedback evaluates that affine
  map and checks the active set: the QP's exact solution in a few vector operations.
  Otherwise, or when the active set changes, proxqp re-solves from the predicted
  solution with its factorisation reused.

When the QP fails (after a state jump its linearisation along the stale plan is
infeasible although the NLP at the measured state is not), the controller re-linearises
at the measured state and solves the QP with exact-penalty soft state bounds
(:meth:`RTIController._recover`, :meth:`RTIQP.solve_soft`), so it recovers instead of
holding the previous plan's torque.

The transcription is :class:`~mpc.transcription.multiple_shooting.MultipleShooting`'s: stage-wise
``w = [x₀, ũ₀, …, x_N]`` with scaled torques ``ũ = u / u_max``, the same discrete
dynamics F(x, u, Δt) and the same bounds, so iterated to convergence on a fixed state
the RTI converges to the full NLP's solution (a fixed point of SQP is a KKT point).

QP (variables Δw = w − w̄)::

    min ½ Δwᵀ H Δw + ∇J(w̄)ᵀ Δw   s.t.  Δx₀ = y − x̄₀,
        Δx_{k+1} = A_k Δx_k + B_k Δũ_k + (F(x̄_k, ū_k) − x̄_{k+1}),   w_lo ≤ w̄ + Δw ≤ w_hi

and, for a problem with a path constraint lower ≤ h(x) ≤ upper, its linearisation on the
nodes k = 1..N, ``lower ≤ h(x̄_k) + ∂h/∂x(x̄_k) Δx_k ≤ upper`` (finite bounds only; node 0
is the measurement). H is the Gauss-Newton Hessian 2 J_rᵀ J_r of the least-squares cost,
or the exact Hessian of the Lagrangian with eigenvalue clipping per stage
(``hessian='exact'``); which one, and how the dynamics enter the generated code, is
:mod:`mpc.transcription.hessian`'s decision.

The package, along the scheme's seams:

* :mod:`~mpc.rti.linearisation`: least-squares residuals, the stage
  and terminal functions and the horizon-wide stage function (CasADi);
* :mod:`~mpc.rti.condensing`: the two condensers (generated CasADi function, NumPy);
* :mod:`~mpc.rti.functions`: the hot-loop functions, compiled once (cached on disk) and
  called into NumPy buffers; :mod:`~mpc.rti.stages`: their outputs as stage views;
* :mod:`~mpc.rti.qp`: the QP protocol the controller drives, implemented by
  :mod:`~mpc.rti.condensed` (dense proxqp on the torque steps, with the affine feedback
  of :mod:`~mpc.rti.affine`), :mod:`~mpc.rti.sparse` (sparse proxqp, stage-wise) and
  :mod:`~mpc.rti.riccati` (HPIPM's Riccati interior point, stage-wise, on
  :mod:`~mpc.rti.hpipm`, the compiled wrapper of the HPIPM the casadi wheel ships);
* :mod:`~mpc.rti.controller`: :class:`RTIController` (``make_step(y) -> u``).

Example::

    from mpc.presets import seed_mpc_problem
    from mpc.rti import RTIController
    ctrl = RTIController(seed_mpc_problem(load_robot("planar_2dof")))
    u = ctrl.make_step(y)          # same shape as NMPC.make_step
"""

from mpc.rti.affine import AffineMap
from mpc.rti.condensed import CondensedQP
from mpc.rti.condensing import (
                         CONDENSED_OUTPUTS,
                         NUMPY_CONDENSING_OPS,
                         NumpyCondenser,
                         condensed_rows,
                         condensing_function,
                         condensing_ops,
                         numpy_condensing,
)
from mpc.rti.controller import (
                         QP_FORMS,
                         RECOVERIES,
                         RTIController,
                         RTIStepRecord,
                         resolve_qp_form,
)
from mpc.rti.functions import (
                         BufferedFunction,
                         compiled_rti_functions,
                         path_function,
                         path_rows,
                         rollout_function,
                         rti_functions,
)
from mpc.rti.hpipm import OcpQpResult, OcpQpSolver
from mpc.rti.linearisation import (
                         STAGE_OUTPUTS,
                         least_squares_residuals,
                         stage_function,
)
from mpc.rti.qp import RTIQP
from mpc.rti.riccati import RiccatiQP
from mpc.rti.sparse import SparseQP
from mpc.rti.stages import LinearisedStages

__all__ = [
    "CONDENSED_OUTPUTS", "NUMPY_CONDENSING_OPS", "QP_FORMS", "RECOVERIES", "STAGE_OUTPUTS",
    "AffineMap", "BufferedFunction", "CondensedQP", "LinearisedStages", "NumpyCondenser", "OcpQpResult",
    "OcpQpSolver", "RTIController", "RTIQP", "RTIStepRecord", "RiccatiQP", "SparseQP",
    "compiled_rti_functions", "condensed_rows", "condensing_function", "condensing_ops", "least_squares_residuals",
    "numpy_condensing", "path_function", "path_rows", "resolve_qp_form", "rollout_function", "rti_functions",
    "stage_function",
]
