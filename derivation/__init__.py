"""Symbolic derivation: symbols -> nonlinear model (1)-(6) -> linear model (24)-(38) -> checks."""
