"""The learned block-dynamics model: network, staged training, model package (docs/mpc.md)."""
