"""Closed-form nonlinear predictive control by Taylor approximation."""
