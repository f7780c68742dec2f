"""Sampling MPC over the learned block dynamics (docs/mpc.md; the paper, "Online Model Predictive
Control"): the cost, the optimizers (the paper's constant-force shooting, CEM, MPPI), the batched block
predictor, and the controller that plugs into the rig."""

from cutlab.mpc.controller import MpcConfig, MpcController, load_mpc

__all__ = ["MpcConfig", "MpcController", "load_mpc"]
