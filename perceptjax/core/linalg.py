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


def small_spd_solve(s: jax.Array, b: jax.Array) -> jax.Array:
    """Solves ``s x = b`` for a small symmetric positive-definite [n, n] ``s`` with plain
    XLA operations: Gauss–Jordan elimination without pivoting, unrolled over the ``n``
    columns (stable for positive-definite matrices, whose elimination needs no pivots).

    Same result as :func:`psd_solve` to round-off, but no LAPACK custom call: vmapped on
    the CPU, batched LAPACK calls are dispatched onto XLA's intra-op thread pool from
    inside it, and with the loops of the tracking closed loop both pool threads of a
    two-core machine ended up waiting on work only they could run (a deadlock). Here a
    batch of problems is one set of vectorised row operations, which is also the faster
    form for the 10–40 dimensional systems of the planners. Differentiable (n rank-1
    updates). Use :func:`psd_solve` for large ``n``: the unrolled program grows with n.

    Arguments:
      s: [n, n] symmetric positive-definite matrix.
      b: [n] or [n, k] right-hand side.
    Returns: [n] or [n, k], like ``b``.
    """
    n = s.shape[-1]
    vec = b.ndim == 1
    m = jnp.concatenate([symmetrize(s), b[:, None] if vec else b], axis=1)
    for k in range(n):
        row = m[k] / m[k, k]
        m = m - m[:, k : k + 1] * row[None, :]
        m = m.at[k].set(row)
    x = m[:, n:]
    return x[:, 0] if vec else x


def small_spd_inverse(s: jax.Array) -> jax.Array:
    """Inverse of a small symmetric positive-definite [n, n] matrix with plain XLA
    operations (:func:`small_spd_solve` against the identity), symmetrised. [n, n]."""
    return symmetrize(small_spd_solve(s, jnp.eye(s.shape[-1], dtype=s.dtype)))


@jax.custom_batching.custom_vmap
def serial_eigh(a: jax.Array):
    """``jnp.linalg.eigh`` of a symmetric [n, n] matrix -> (eigenvalues [n], eigenvectors
    [n, n]) whose vmap runs the batch one matrix after another (``lax.map``) instead of
    as one batched LAPACK call: see :func:`small_spd_solve` for why batched LAPACK calls
    are avoided on the CPU. For values that are not differentiated (no autodiff rule)."""
    return _eigh(a)


def _eigh(a):
    w, v = jnp.linalg.eigh(a)
    return w, v


@serial_eigh.def_vmap
def _serial_eigh_vmap(axis_size, in_batched, a):
    del axis_size
    if not in_batched[0]:
        return _eigh(a), (False, False)
    return jax.lax.map(_eigh, a), (True, True)


def _lapack_inverse(s):
    return psd_solve(s, jnp.eye(s.shape[-1], dtype=s.dtype))


@jax.custom_batching.custom_vmap
def _inverse_vmap_safe(s):
    return _lapack_inverse(s)


@_inverse_vmap_safe.def_vmap
def _inverse_vmap_rule(axis_size, in_batched, s):
    del axis_size
    if not in_batched[0]:
        return _lapack_inverse(s), False
    return jax.vmap(small_spd_inverse)(s), True


@jax.custom_jvp
def spd_inverse(s: jax.Array) -> jax.Array:
    """Inverse of a symmetric positive-definite [n, n] matrix, safe and fast under vmap.

    Unbatched: Cholesky (LAPACK). Vmapped over ``s``: :func:`small_spd_inverse`'s plain
    XLA elimination, vectorised over the batch, so no batched LAPACK call is made (see
    :func:`small_spd_solve`). Derivatives of any order through the rule
    ``d(S⁻¹) = −S⁻¹ dS S⁻¹`` (matrix products only, so reverse mode and Hessians work,
    and a batch of tangents against one ``s`` keeps the unbatched factorisation). Not
    inside ``lax.scan`` for second derivatives: a linearised scan keeps only the primal
    function of a custom derivative, whose own derivative under ``vmap`` is a batched
    factorisation again (the planners unroll their short rollouts instead).
    Returns the symmetrised [n, n] inverse.
    """
    return symmetrize(_inverse_vmap_safe(symmetrize(s)))


@spd_inverse.defjvp
def _spd_inverse_jvp(primals, tangents):
    (s,), (ds,) = primals, tangents
    inv = spd_inverse(s)
    return inv, -inv @ symmetrize(ds) @ inv


@jax.custom_batching.custom_vmap
def vmap_safe_psd_solve(s: jax.Array, b: jax.Array) -> jax.Array:
    """:func:`psd_solve` (Cholesky) when unbatched; vmapped over ``s``, the plain-XLA
    :func:`small_spd_solve` vectorised over the batch (no batched LAPACK call, see
    there). For values that are not differentiated. s: [n, n]; b: [n] or [n, k]."""
    return psd_solve(s, b)


@vmap_safe_psd_solve.def_vmap
def _psd_solve_vmap_rule(axis_size, in_batched, s, b):
    s_b, b_b = in_batched
    if not s_b:
        if b_b:  # one factorisation, the batch of right-hand sides as columns
            bt = jnp.moveaxis(b, 0, -1)
            x = psd_solve(s, bt.reshape(bt.shape[0], -1)).reshape(bt.shape)
            return jnp.moveaxis(x, -1, 0), True
        return psd_solve(s, b), False
    if not b_b:
        b = jnp.broadcast_to(b, (axis_size, *b.shape))
    return jax.vmap(small_spd_solve)(s, b), True
