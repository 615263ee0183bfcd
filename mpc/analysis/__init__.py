"""What a plan is worth, computed when asked: its time-varying feedback gains (Riccati on the
problem's own linearised discrete dynamics), the plan replayed on the plant under them, and
the discretisation check (the substeps the transcription needs)."""

from mpc.analysis.feedback import (
    DiscretisationCheck,
    PlanCheck,
    check_plan,
    discretisation_check,
    feedback_gains,
    replay_with_feedback,
    riccati_gains,
    stiffness_substeps,
)

__all__ = ["DiscretisationCheck", "PlanCheck", "check_plan", "discretisation_check", "feedback_gains",
           "replay_with_feedback", "riccati_gains", "stiffness_substeps"]
