"""What a plan is worth, computed when asked: its time-varying feedback gains (Riccati on the
problem's own linearised discrete dynamics) and the plan replayed on the plant under them
(:mod:`~mpc.analysis.feedback`), and the discretisation check, the substeps the transcription
needs (:mod:`~mpc.analysis.discretisation`). A :class:`~mpc.nlp.plan.Plan` computes them from
its :class:`PlanContext` the first time one of them is read."""

from mpc.analysis.discretisation import DiscretisationCheck, discretisation_check, stiffness_substeps
from mpc.analysis.feedback import (
    PlanCheck,
    PlanContext,
    check_plan,
    feedback_gains,
    replay_with_feedback,
    riccati_gains,
)

__all__ = ["DiscretisationCheck", "PlanCheck", "PlanContext", "check_plan", "discretisation_check", "feedback_gains",
           "replay_with_feedback", "riccati_gains", "stiffness_substeps"]
