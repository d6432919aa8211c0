"""Distributions of the skill-embedding learner (dissertation ch. 8, spec §4, §5.3).

Diagonal Gaussians (policies, Gaussian embeddings, the Gaussian inference network) and the
binary Concrete relaxation of a multivariate Bernoulli embedding (Maddison et al. 2017):
reparameterised samples, log-densities, closed-form entropies and the Gaussian KL. Every
function maps over leading axes; the last axis is the event (d) axis and is summed.

Log standard deviations are kept in a range ``[lo, hi]`` by :func:`squash_log_std`, a
smooth (tanh) map, so a parameter at the edge still gets a gradient where a hard clip
would give none.
"""

import math

import jax
import jax.numpy as jnp

__all__ = [
    "bernoulli_entropy",
    "concrete_log_prob",
    "concrete_sample",
    "gaussian_entropy",
    "gaussian_kl",
    "gaussian_log_prob",
    "gaussian_sample",
    "soft_bernoulli_log_prob",
    "squash_log_std",
]

_LOG_2PI = math.log(2.0 * math.pi)
CONCRETE_EPS = 1e-6  # relaxed samples are kept in [eps, 1 − eps] (float32-safe densities)


def squash_log_std(raw: jax.Array, lo: float = -5.0, hi: float = 1.0) -> jax.Array:
    """Maps an unconstrained ``raw`` into ``(lo, hi)`` smoothly (identity-like near the
    middle): ``lo + (hi − lo)·(tanh(raw) + 1)/2``."""
    return lo + 0.5 * (hi - lo) * (jnp.tanh(raw) + 1.0)


def gaussian_sample(key: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """``mean + exp(log_std) ⊙ ε``, ε ~ N(0, I) [..., d] (differentiable in both)."""
    eps = jax.random.normal(key, jnp.shape(mean), jnp.result_type(mean))
    return mean + jnp.exp(log_std) * eps


def gaussian_log_prob(x: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """``log N(x; mean, diag exp(2 log_std))`` [...], summed over the last axis."""
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z * z - log_std - 0.5 * _LOG_2PI, axis=-1)


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """``Σ_d ½ log(2πe σ_d²)`` [...]."""
    return jnp.sum(log_std + 0.5 * (_LOG_2PI + 1.0), axis=-1)


def gaussian_kl(mean0, log_std0, mean1, log_std1) -> jax.Array:
    """``KL(N₀ ‖ N₁)`` of diagonal Gaussians [...]:
    ``Σ_d log σ₁/σ₀ + (σ₀² + (μ₀ − μ₁)²)/(2σ₁²) − ½``."""
    var0, var1 = jnp.exp(2.0 * log_std0), jnp.exp(2.0 * log_std1)
    return jnp.sum(
        log_std1 - log_std0 + (var0 + (mean0 - mean1) ** 2) / (2.0 * var1) - 0.5, axis=-1
    )


def concrete_sample(key: jax.Array, logits: jax.Array, temperature: float) -> jax.Array:
    """Binary Concrete sample ``σ((ℓ + log u − log(1 − u))/λ)``, u ~ U(0, 1) [..., d],
    kept in ``[eps, 1 − eps]``; differentiable in ``logits``."""
    u = jax.random.uniform(
        key, jnp.shape(logits), jnp.result_type(logits), minval=CONCRETE_EPS, maxval=1.0
    )
    noise = jnp.log(u) - jnp.log1p(-u)
    y = jax.nn.sigmoid((logits + noise) / temperature)
    return jnp.clip(y, CONCRETE_EPS, 1.0 - CONCRETE_EPS)


def concrete_log_prob(y: jax.Array, logits: jax.Array, temperature: float) -> jax.Array:
    """Log-density of the binary Concrete distribution at ``y ∈ (0, 1)`` [...], summed
    over the last axis:

    ``log λ + ℓ − (λ + 1)(log y + log(1 − y)) − 2 log(e^ℓ y^{−λ} + (1 − y)^{−λ})``.
    """
    y = jnp.clip(y, CONCRETE_EPS, 1.0 - CONCRETE_EPS)
    lam = temperature
    ly, l1y = jnp.log(y), jnp.log1p(-y)
    log_norm = jnp.logaddexp(logits - lam * ly, -lam * l1y)
    return jnp.sum(math.log(lam) + logits - (lam + 1.0) * (ly + l1y) - 2.0 * log_norm, axis=-1)


def bernoulli_entropy(logits: jax.Array) -> jax.Array:
    """``−Σ_d [p log p + (1 − p) log(1 − p)]``, p = σ(ℓ) [...] (the relaxed embedding's
    entropy surrogate, spec §5.3)."""
    p = jax.nn.sigmoid(logits)
    return jnp.sum(
        -(p * jax.nn.log_sigmoid(logits) + (1.0 - p) * jax.nn.log_sigmoid(-logits)), axis=-1
    )


def soft_bernoulli_log_prob(z: jax.Array, logits: jax.Array) -> jax.Array:
    """Soft-label Bernoulli log-likelihood ``Σ_d z log σ(ℓ) + (1 − z) log σ(−ℓ)`` [...] of a
    relaxed embedding ``z ∈ [0, 1]^d`` (the Bernoulli inference network's log q)."""
    return jnp.sum(z * jax.nn.log_sigmoid(logits) + (1.0 - z) * jax.nn.log_sigmoid(-logits), -1)
