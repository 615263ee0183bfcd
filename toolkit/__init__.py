"""pinmpc toolkit: robot models, Pinocchio dynamics (numeric and symbolic), controllers."""
