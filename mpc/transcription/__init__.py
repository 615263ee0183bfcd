"""How a problem becomes an NLP: direct multiple shooting (:class:`MultipleShooting`), the
decision vector's layout, bounds and initial guesses (:mod:`.layout`, :mod:`.guesses`), the
sensitivities of one shooting interval (:mod:`.sensitivities`, shared with the RTI and the
analysis of a plan) and the choice of Hessian and of how the dynamics enter the generated
code (:mod:`.hessian`)."""

from mpc.transcription.guesses import (
           GUESSES,
           decision_bounds,
           initial_guess,
           nlp_layout,
)
from mpc.transcription.hessian import HESSIANS, resolve_hessian
from mpc.transcription.layout import NLPLayout, StagewiseTimeLayout
from mpc.transcription.multiple_shooting import MultipleShooting
from mpc.transcription.sensitivities import sensitivity_dynamics

__all__ = ["GUESSES", "HESSIANS", "MultipleShooting", "NLPLayout", "StagewiseTimeLayout", "decision_bounds",
           "initial_guess", "nlp_layout", "resolve_hessian", "sensitivity_dynamics"]
