"""Sampling MPC over the learned block dynamics (DESIGN.md, "MPC"; the paper, "Online Model Predictive
Control"): the cost, the optimizers (the paper's constant-force shooting, CEM, MPPI), the batched block
predictor, and the controller that plugs into the rig."""
