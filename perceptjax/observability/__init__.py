"""Nonlinear observability by automatic differentiation (dissertation ch. 2, Eqs. 2.1-2.4).

Notation: state ``x`` [n], input ``u`` [m], measurement ``z = h(x, u)`` [p]. ``f(x, u)`` is
the continuous-time vector field ``ẋ``. Where the state lives on a manifold (a quaternion
attitude) pass ``retract(x, δx)``: every Jacobian is then taken with respect to the error
state ``δx`` [N] at ``δx = 0``.
"""

from perceptjax.observability.gramians import (
    empirical_observability_gramian,
    local_observability_gramian,
    observability_measure,
    simulate,
    taylor_observability_gramian,
)
from perceptjax.observability.lie import (
    lie_derivatives,
    observability_matrix,
    observability_rank,
    taylor_sensitivity,
)

__all__ = [
    "empirical_observability_gramian",
    "lie_derivatives",
    "local_observability_gramian",
    "observability_matrix",
    "observability_measure",
    "observability_rank",
    "simulate",
    "taylor_observability_gramian",
    "taylor_sensitivity",
]
