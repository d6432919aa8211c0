"""PSD-safe linear algebra used by the filters and Gramians."""

import jax
import jax.numpy as jnp


def symmetrize(a: jax.Array) -> jax.Array:
    """Returns ``(a + aᵀ) / 2`` for a [..., n, n] array."""
    return 0.5 * (a + jnp.swapaxes(a, -1, -2))


def psd_solve(s: jax.Array, b: jax.Array) -> jax.Array:
    """Solves ``s x = b`` for a symmetric positive-definite [n, n] ``s`` via Cholesky.

    Arguments:
      s: [n, n] symmetric positive-definite matrix.
      b: [n] or [n, k] right-hand side.
    """
    factor = jax.scipy.linalg.cho_factor(symmetrize(s), lower=True)
    return jax.scipy.linalg.cho_solve(factor, b)


def joseph_update(cov: jax.Array, gain: jax.Array, h: jax.Array, r: jax.Array) -> jax.Array:
    """Joseph-form covariance update ``(I-KH) P (I-KH)ᵀ + K R Kᵀ`` (stays PSD).

    Arguments:
      cov: [n, n] prior covariance P.
      gain: [n, p] Kalman gain K.
      h: [p, n] measurement Jacobian H.
      r: [p, p] measurement noise covariance R, or the diagonal [p] of a diagonal one
        (then ``K R Kᵀ = (K ⊙ r) Kᵀ``).
    """
    a = jnp.eye(cov.shape[-1], dtype=cov.dtype) - gain @ h
    krk = (gain * r[None, :]) @ gain.T if r.ndim == 1 else gain @ r @ gain.T
    return symmetrize(a @ cov @ a.T + krk)
