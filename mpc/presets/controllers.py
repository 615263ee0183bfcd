"""The MPC controller factory: an MPC problem -> the controller that runs it in closed loop.

Two kinds, both ``make_step(y) -> u`` every ``problem.dt`` s on the prediction problem of an
MPC preset (:mod:`mpc.presets.problems`, :mod:`mpc.presets.pgk6`):

* ``"nmpc"``: :class:`~mpc.nlp.nmpc.NMPC`, the full NLP re-solved (warm-started) at every
  sampling instant by ``solver`` (:data:`~mpc.nlp.solver.SOLVERS`);
* ``"rti"``: :class:`~mpc.rti.controller.RTIController`, one SQP real-time iteration per
  sampling instant on the QP form ``qp`` (:data:`~mpc.rti.controller.QP_FORMS`).

The ``pinmpc mpc`` command and the campaigns' workers build their MPC controllers here.
"""

from __future__ import annotations

from typing import Any

from mpc.exceptions import ProblemError
from mpc.formulation.problem import OptimalControlProblem
from mpc.formulation.references import ReferenceTrajectory
from mpc.nlp.nmpc import NMPC
from mpc.rti.controller import RTIController

__all__ = ["MPC_KINDS", "make_mpc_controller"]

#: The controller kinds of :func:`make_mpc_controller`.
MPC_KINDS = ("nmpc", "rti")


def make_mpc_controller(kind: str, problem: OptimalControlProblem, *, solver: str = "auto", qp: str = "auto",
                        offset_free: bool = False, reference: ReferenceTrajectory | None = None,
                        **options: Any) -> tuple[NMPC | RTIController, str]:
    """(the controller, a short label naming its solver) of ``kind`` on ``problem``.

    Args:
        kind: 'nmpc' (:class:`~mpc.nlp.nmpc.NMPC`) or 'rti' (:class:`~mpc.rti.controller.RTIController`).
        problem: the prediction problem (fixed horizon; sampling period ``problem.dt``, s).
        solver: the NLP solver of 'nmpc' ('auto', 'ipopt', 'fatrop', 'sqp'); 'rti' takes
            only the default.
        qp: the QP form of 'rti' ('auto', 'condensed', 'sparse', 'riccati'); 'nmpc' takes
            only the default.
        offset_free: estimate an input disturbance d (N m or N) and predict with u + d.
        reference: a reference trajectory to track (default: the problem's set point).
        options: further keyword arguments of the controller's constructor (compile,
            hessian, replay_substeps, predictor, ...).

    Raises ProblemError for an unknown kind, or a solver (qp) given to the other kind.
    """
    if kind not in MPC_KINDS:
        raise ProblemError(f"unknown MPC controller kind '{kind}': choose one of {', '.join(MPC_KINDS)}")
    if kind == "rti":
        if solver != "auto":
            raise ProblemError(f"solver='{solver}' is for kind 'nmpc': the RTI takes a QP form (qp=...)")
        rti = RTIController(problem, qp=qp, offset_free=offset_free, reference=reference, **options)
        return rti, f"rti ({rti.qp_form})"
    if qp != "auto":
        raise ProblemError(f"qp='{qp}' is for kind 'rti': the NMPC takes an NLP solver (solver=...)")
    nmpc = NMPC(problem, solver, offset_free=offset_free, reference=reference, **options)
    return nmpc, f"{nmpc.ocp.solver_name} ({nmpc.ocp.hessian} Hessian)"
