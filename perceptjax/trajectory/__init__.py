"""Piecewise polynomials with a constraint null space, and quadrotor differential flatness."""

from perceptjax.trajectory.flatness import (
    FlatState,
    flat_state,
    imu_readings,
    roll_pitch,
)
from perceptjax.trajectory.polynomial import (
    PolynomialSpace,
    coefficients,
    constrained_space,
    constraint_residual,
    evaluate,
    fit_to_samples,
    minimum_snap,
    monomial_derivative_basis,
    snap_cost_matrix,
)

__all__ = [
    "FlatState",
    "PolynomialSpace",
    "coefficients",
    "constrained_space",
    "constraint_residual",
    "evaluate",
    "fit_to_samples",
    "flat_state",
    "imu_readings",
    "minimum_snap",
    "monomial_derivative_basis",
    "roll_pitch",
    "snap_cost_matrix",
]
