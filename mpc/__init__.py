"""pinmpc mpc: optimal control and model predictive control on toolkit's dynamics."""
