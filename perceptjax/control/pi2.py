"""PI² with a per-step KL constraint (spec §3.6, Eq. 6.2–6.4, Theorem 1).

With costs-to-go ``S_{i,t}`` of N samples, the update reweights each sample by

    P_{i,t} = exp(−S_{i,t}/η_t) / Σ_j exp(−S_{j,t}/η_t)                                   (6.2)

where the temperature η_t minimises the convex dual (6.4)
``g(η) = η ε + η log (1/N) Σ_i exp(−S_{i,t}/η)`` over η ≥ η_min. Its derivative is
``ε − Σ_i P_i log(N P_i)``, which rises monotonically in η, so the minimiser is the root of
``Σ_i P_i log(N P_i) = ε`` (or η_min when that KL is already below ε there); it is found by
bisection in log η, for every t at once.

The policy update is weighted maximum likelihood on the feed-forward term and the
covariance; the feedback gain is kept (spec §3.6 choice), and the covariance is damped
(exponent d = 2) so exploration shrinks gradually.
"""

import math

import jax
import jax.numpy as jnp

from perceptjax.control.tvlg import TVLGPolicy
from perceptjax.core.linalg import symmetrize


def cost_to_go(c: jax.Array) -> jax.Array:
    """``S_{i,t} = Σ_{j≥t} c_{i,j}`` for per-step costs ``c`` [..., T]."""
    return jnp.flip(jnp.cumsum(jnp.flip(c, -1), -1), -1)


def pi2_weights(S: jax.Array, eta: jax.Array) -> jax.Array:
    """Sample weights P [N, T] (6.2) for costs-to-go ``S`` [N, T] and temperatures ``eta`` [T]."""
    z = -(S - jnp.min(S, axis=0)[None]) / eta[None]
    return jax.nn.softmax(z, axis=0)


def weight_kl(P: jax.Array) -> jax.Array:
    """``Σ_i P_i log(N P_i)`` per step [T], the KL of the weights from uniform."""
    N = P.shape[0]
    return jnp.sum(jax.scipy.special.xlogy(P, N * P), axis=0)


def pi2_temperature(
    S: jax.Array, epsilon: float = 1.0, eta_min: float = 1e-3, iters: int = 80
) -> jax.Array:
    """Temperatures η [T] minimising the dual (6.4) separately for each step.

    Arguments:
      S: [N, T] costs-to-go.
      epsilon: KL bound (nats); must be < log N to be attainable.
      eta_min: lower bound on η.
      iters: bisection steps in log η.
    """
    if S.ndim != 2:
        raise ValueError(f"`S` must have shape (N, T); got shape {S.shape}.")
    N = S.shape[0]
    if not 0.0 < float(epsilon) < math.log(N):
        raise ValueError(
            f"`epsilon` must lie in (0, log N) = (0, {math.log(N):.3g}) for N={N} "
            f"samples; got {epsilon}."
        )
    spread = jnp.max(S, 0) - jnp.min(S, 0)
    lo = jnp.full(S.shape[1], jnp.log(eta_min), S.dtype)
    # At η = 1e3·spread the weights are uniform to within 1e-3 nats, below any useful ε.
    hi = jnp.maximum(jnp.log(1e3 * spread + eta_min), lo + 1.0)

    def kl_at(log_eta):
        return weight_kl(pi2_weights(S, jnp.exp(log_eta)))

    def body(_, bounds):
        lo, hi = bounds
        mid = 0.5 * (lo + hi)
        too_sharp = kl_at(mid) > epsilon  # KL falls as η grows
        return jnp.where(too_sharp, mid, lo), jnp.where(too_sharp, hi, mid)

    lo_f, hi_f = jax.lax.fori_loop(0, iters, body, (lo, hi))
    eta = jnp.exp(0.5 * (lo_f + hi_f))
    feasible_at_min = kl_at(lo) <= epsilon
    return jnp.where(feasible_at_min, eta_min, eta)


def pi2_update(
    policy: TVLGPolicy, eps: jax.Array, P: jax.Array, damping: float = 2.0
) -> TVLGPolicy:
    """Weighted maximum-likelihood update of ``k`` and ``Σ`` (spec §3.6); ``K`` is kept.

    The samples are re-parameterised through the start policy: ``ũ_{i,t} = k_t + L_t ε_{i,t}``.

    Arguments:
      policy: the start policy (K, k, Σ, L).
      eps: [N, T, m] stored standard-normal noise of the samples.
      P: [N, T] weights (columns sum to one).
      damping: covariance damping exponent d (0: plain ML covariance).
    """
    m = policy.k.shape[-1]
    u_tilde = policy.k[None] + jnp.einsum("tij,ntj->nti", policy.chol, eps)
    k_new = jnp.einsum("nt,nti->ti", P, u_tilde)
    diff = u_tilde - k_new[None]
    cov_ml = symmetrize(jnp.einsum("nt,nti,ntj->tij", P, diff, diff))
    eye = jnp.eye(m, dtype=policy.k.dtype)
    if damping > 0:
        inv = jax.vmap(lambda L: jax.scipy.linalg.cho_solve((L, True), eye))(policy.chol)
        ratio = jnp.einsum("tij,tji->t", inv, cov_ml) / m
        # A floor keeps Σ positive definite if all weight sits on one sample.
        s = jnp.maximum(ratio, 1e-12) ** (1.0 / damping)
        cov = s[:, None, None] * policy.cov
    else:
        cov = cov_ml + 1e-8 * eye
    cov = symmetrize(cov)
    return TVLGPolicy(K=policy.K, k=k_new, cov=cov, chol=jnp.linalg.cholesky(cov))
