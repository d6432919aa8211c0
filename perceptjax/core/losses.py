"""The robust loss of the dissertation's Appendix A.1.3, Eq. (A.1).

    ℓ_{α,β}(z) = ½ α ‖z‖² + β √(ρ + ‖z‖²),   ρ = 1e-5.

The quadratic part pulls hard from far away; the square-root part (a smoothed ‖z‖) keeps a
sharp minimum at z = 0, so the task is driven to precision.
"""

import jax
import jax.numpy as jnp

RHO = 1e-5


def robust_loss(z: jax.Array, alpha, beta, rho: float = RHO) -> jax.Array:
    """ℓ_{α,β}(z) for one vector ``z`` [d]; returns a scalar."""
    sq = jnp.sum(z * z)
    return 0.5 * alpha * sq + beta * jnp.sqrt(rho + sq)


def robust_loss_derivatives(z: jax.Array, alpha, beta, rho: float = RHO):
    """Value, gradient [d] and Hessian [d, d] of ℓ with respect to ``z``.

    The Hessian ``α I + β (I/s − z zᵀ/s³)``, ``s = √(ρ + ‖z‖²)``, is positive definite for
    α, β ≥ 0 (its smallest eigenvalue is α + βρ/s³), which makes the Gauss–Newton Hessian
    ``Jᵀ ∇²ℓ J`` positive semi-definite.
    """
    sq = jnp.sum(z * z)
    s = jnp.sqrt(rho + sq)
    eye = jnp.eye(z.shape[-1], dtype=z.dtype)
    value = 0.5 * alpha * sq + beta * s
    grad = alpha * z + beta * z / s
    hess = alpha * eye + beta * (eye / s - jnp.outer(z, z) / s**3)
    return value, grad, hess
