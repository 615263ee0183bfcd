"""What every receding-horizon controller shares, and the loop they run in: the per-step
records, the offset-free disturbance estimate, the closed loop with the MPC's metrics, and
the time plots of plans and closed loops."""

from mpc.control.closed_loop import ClosedLoopResult, run_closed_loop
from mpc.control.offset_free import DisturbanceEstimator
from mpc.control.plotting import plot_closed_loop, plot_plan, plot_trajectory
from mpc.control.records import StepRecord

__all__ = ["ClosedLoopResult", "DisturbanceEstimator", "StepRecord", "plot_closed_loop", "plot_plan",
           "plot_trajectory", "run_closed_loop"]
