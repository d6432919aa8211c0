"""Particle filter over arbitrary pytrees, with log-weights and in-jit resampling.

A belief is a :class:`ParticleBelief`: ``particles`` is any pytree whose leaves share a
leading particle axis of length N, ``log_weights`` is [N] and normalised
(``logsumexp = 0``). The particle axis is the only batch axis the filter owns; vmap the
filter for several independent systems.

Resampling schemes (Douc & Cappé 2005): ``multinomial``, ``stratified``, ``systematic``
and ``residual``; all return N ancestor indices whose expected counts are ``N·w``.

Cost: ``systematic`` and ``stratified`` are O(N) (one cumulative sum, one scatter-add
histogram of where each CDF step lands among the N uniforms, one cumulative sum back);
``multinomial`` and ``residual`` sort or binary-search, O(N log N). Every function follows
its inputs' dtype. In float32 the CDF scaled by N has an absolute error of roughly
``N · 6e-8``: at N = 10⁷ a particle's copy count can be off by one (the counts still sum
to N); use float64 weights where that matters.
"""

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import as_array, is_concrete, leading_size

SCHEMES = ("multinomial", "stratified", "systematic", "residual")


class ParticleBelief(NamedTuple):
    """Weighted particles.

    Attributes:
      particles: pytree, every leaf [N, ...].
      log_weights: [N] normalised log-weights.
    """

    particles: object
    log_weights: jax.Array


class ParticleFilter(NamedTuple):
    """A particle filter as a pair of pure functions.

    Attributes:
      init: ``(particles, log_weights=None) -> ParticleBelief``.
      update: ``(belief, u_t, z_t, key) -> ParticleBelief`` (propagate, reweight, and
        resample when the effective sample size falls below the threshold).
    """

    init: Callable[..., ParticleBelief]
    update: Callable[..., ParticleBelief]


def num_particles(particles) -> int:
    """N, checking that every leaf of the pytree has the same leading axis."""
    return leading_size("particles", particles, "particle")


def _check_log_weights(log_weights, n: int) -> jax.Array:
    log_weights = as_array("log_weights", log_weights)
    if log_weights.shape != (n,):
        raise ValueError(
            f"`log_weights` must have shape ({n},) to match the {n} particles; got "
            f"{log_weights.shape}."
        )
    check_log_weights_values(log_weights)
    return log_weights


def check_log_weights_values(log_weights) -> None:
    """Raises ``ValueError`` if concrete log-weights hold NaN or +inf, or are all −inf (no
    particle has any weight); −inf entries (zero-weight particles) are allowed."""
    if not is_concrete(log_weights):
        return
    lw = np.asarray(log_weights)
    if np.any(np.isnan(lw)) or np.any(lw == np.inf):
        raise ValueError("`log_weights` must not hold NaN or +inf.")
    if lw.size and np.all(lw == -np.inf):
        raise ValueError("`log_weights` are all -inf: no particle has any weight.")


def normalize_log_weights(log_weights: jax.Array) -> jax.Array:
    """``log w − logsumexp(log w)`` [N]."""
    return log_weights - jax.nn.logsumexp(log_weights)


def effective_sample_size(log_weights: jax.Array) -> jax.Array:
    """``1 / Σ w_i²`` of the normalised weights, in [1, N]."""
    return _ess_of_normalized(normalize_log_weights(log_weights))


def _ess_of_normalized(lw: jax.Array) -> jax.Array:
    return jnp.exp(-jax.nn.logsumexp(2.0 * lw))


def _inverse_cdf(sorted_uniforms: jax.Array, weights: jax.Array) -> jax.Array:
    cdf = jnp.cumsum(weights)
    cdf = cdf.at[-1].set(jnp.inf)  # guard round-off: every uniform < 1 finds an index
    return jnp.searchsorted(cdf, sorted_uniforms, side="right").astype(jnp.int32)


def _indices_from_positions(pos: jax.Array, n: int) -> jax.Array:
    """Ancestor ``a_j = #{i : pos_i <= j}`` for j < n, from ``pos_i`` = the first uniform
    slot at or above CDF step i (``n`` = none): a scatter-add histogram and a cumsum, O(N).
    Equals ``searchsorted(cdf, u, side="right")`` for sorted ``u``."""
    hist = jnp.zeros((n,), jnp.int32).at[pos].add(1, mode="drop")
    return jnp.minimum(jnp.cumsum(hist), n - 1).astype(jnp.int32)


def _systematic(key: jax.Array, w: jax.Array) -> jax.Array:
    # u_j = (j + U)/N and cdf_i <= u_j  <=>  ceil(N cdf_i − U) <= j
    n = w.shape[0]
    shift = jax.random.uniform(key, (), w.dtype)
    pos = jnp.ceil(n * jnp.cumsum(w) - shift)
    pos = jnp.clip(pos, 0, n).astype(jnp.int32).at[-1].set(n)  # the last step holds all
    return _indices_from_positions(pos, n)


def _stratified(key: jax.Array, w: jax.Array) -> jax.Array:
    # u_j = (j + U_j)/N: the first slot at or above cdf_i is j0 = floor(N cdf_i), or j0 + 1
    # when its own uniform falls short (U_j0 < frac(N cdf_i))
    n = w.shape[0]
    shifts = jax.random.uniform(key, (n,), w.dtype)
    scaled = n * jnp.cumsum(w)
    j0 = jnp.clip(jnp.floor(scaled), 0, n)
    frac = scaled - j0
    j0 = j0.astype(jnp.int32)
    short = shifts[jnp.minimum(j0, n - 1)] < frac
    pos = jnp.where((j0 < n) & short, j0 + 1, j0).at[-1].set(n)
    return _indices_from_positions(pos, n)


#: the ancestor index :func:`resample` returns for every slot when the weights are not
#: finite (a NaN or +inf log-weight, or all −inf) inside ``jit``
INVALID_INDEX = -1


def resample(key: jax.Array, log_weights: jax.Array, scheme: str = "systematic") -> jax.Array:
    """Ancestor indices [N] (int32) drawn from the normalised weights.

    Arguments:
      key: PRNG key.
      log_weights: [N] (need not be normalised); −inf marks zero-weight particles.
      scheme: one of :data:`SCHEMES`.

    Non-finite weights (a NaN or +inf log-weight, or all −inf) raise ``ValueError`` when
    ``log_weights`` is concrete; inside ``jit`` every index is :data:`INVALID_INDEX`
    (−1), never a silent draw of particle 0.
    """
    if scheme not in SCHEMES:
        raise ValueError(f"`scheme` must be one of {list(SCHEMES)}; got {scheme!r}.")
    log_weights = as_array("log_weights", log_weights)
    if jnp.ndim(log_weights) != 1:
        raise ValueError(f"`log_weights` must be 1-D [N]; got shape {jnp.shape(log_weights)}.")
    check_log_weights_values(log_weights)
    idx = _resample(key, jnp.asarray(log_weights), scheme)
    ok = ~jnp.any(jnp.isnan(log_weights) | (log_weights == jnp.inf))
    ok = ok & jnp.any(log_weights > -jnp.inf)
    return jnp.where(ok, idx, jnp.int32(INVALID_INDEX))


def _resample(key: jax.Array, log_weights: jax.Array, scheme: str) -> jax.Array:
    n = log_weights.shape[0]
    w = jnp.exp(normalize_log_weights(log_weights))
    dtype = w.dtype
    if scheme == "multinomial":
        u = jnp.sort(jax.random.uniform(key, (n,), dtype))
        return _inverse_cdf(u, w)
    if scheme == "stratified":
        return _stratified(key, w)
    if scheme == "systematic":
        return _systematic(key, w)
    # residual: floor(N w_i) deterministic copies, the rest multinomial on the residuals
    counts = jnp.floor(n * w).astype(jnp.int32)
    fixed = jnp.repeat(jnp.arange(n, dtype=jnp.int32), counts, total_repeat_length=n)
    num_fixed = jnp.sum(counts)
    resid = n * w - counts
    resid = resid / jnp.maximum(jnp.sum(resid), jnp.finfo(dtype).tiny)
    # unsorted draws: the slots after the deterministic copies must be i.i.d.
    drawn = _inverse_cdf(jax.random.uniform(key, (n,), dtype), resid)
    return jnp.where(jnp.arange(n) < num_fixed, fixed, drawn)


def particle_filter(
    propagate: Callable,
    log_likelihood: Callable,
    resample_threshold: float = 0.5,
    scheme: str = "systematic",
    vectorized: bool = False,
) -> ParticleFilter:
    """Bootstrap particle filter ``(init, update)``.

    Arguments:
      propagate: ``(key, particle, u) -> particle`` for one particle (vmapped here, with
        one key per particle); with ``vectorized=True``, ``(key, particles, u) ->
        particles`` on all N particles at once with one key.
      log_likelihood: ``(particle, z) -> []`` log p(z | particle) for one particle; with
        ``vectorized=True``, ``(particles, z) -> [N]``.
      resample_threshold: resample when ``ESS < resample_threshold · N`` (0 never,
        1 always), decided inside jit with ``lax.cond``.
      scheme: resampling scheme, one of :data:`SCHEMES`.
      vectorized: the model functions act on the whole particle set. This skips the N
        per-particle key splits (one random-bits hash per particle saved) and lets a model
        draw its noise as one ``[N, ...]`` array; the filter is otherwise the same.
    """
    if scheme not in SCHEMES:
        raise ValueError(f"`scheme` must be one of {list(SCHEMES)}; got {scheme!r}.")
    if not 0.0 <= resample_threshold <= 1.0:
        raise ValueError(f"`resample_threshold` must be in [0, 1]; got {resample_threshold}.")

    def init(particles, log_weights=None) -> ParticleBelief:
        n = num_particles(particles)
        if log_weights is None:
            dtype = jnp.result_type(*jax.tree_util.tree_leaves(particles), float)
            dtype = dtype if jnp.issubdtype(dtype, jnp.floating) else None
            log_weights = jnp.full((n,), -np.log(n), dtype)
        log_weights = _check_log_weights(log_weights, n)
        return ParticleBelief(particles, normalize_log_weights(log_weights))

    def move(key, particles, u_t, z_t, n):
        if vectorized:
            particles = propagate(key, particles, u_t)
            num_particles(particles)  # every leaf keeps the particle axis
            ll = jnp.asarray(log_likelihood(particles, z_t))
            if ll.shape != (n,):
                raise ValueError(
                    f"`log_likelihood` must return [{n}] log-likelihoods with "
                    f"vectorized=True; got shape {ll.shape}."
                )
            return particles, ll
        keys = jax.random.split(key, n)
        particles = jax.vmap(propagate, in_axes=(0, 0, None))(keys, particles, u_t)
        return particles, jax.vmap(log_likelihood, in_axes=(0, None))(particles, z_t)

    def update(belief: ParticleBelief, u_t, z_t, key: jax.Array) -> ParticleBelief:
        n = num_particles(belief.particles)
        _check_log_weights(belief.log_weights, n)
        k_prop, k_res = jax.random.split(key)
        particles, ll = move(k_prop, belief.particles, u_t, z_t, n)
        lw = normalize_log_weights(belief.log_weights + ll)

        def do_resample(operand):
            parts, lw_ = operand
            idx = resample(k_res, lw_, scheme)
            parts = jax.tree_util.tree_map(lambda x: x[idx], parts)
            return parts, jnp.full_like(lw_, -np.log(n))

        particles, lw = jax.lax.cond(
            _ess_of_normalized(lw) < resample_threshold * n,
            do_resample,
            lambda operand: operand,
            (particles, lw),
        )
        return ParticleBelief(particles, lw)

    return ParticleFilter(init, update)


def weighted_mean(belief: ParticleBelief):
    """Weighted mean of every leaf over the particle axis (a pytree of [...] arrays)."""
    w = jnp.exp(belief.log_weights)
    return jax.tree_util.tree_map(lambda x: jnp.tensordot(w, x, axes=1), belief.particles)


def run_particle_filter(
    filt: ParticleFilter,
    belief0: ParticleBelief,
    us,
    zs,
    key: jax.Array,
    checked: bool = False,
) -> tuple[ParticleBelief, object]:
    """Runs ``filt.update`` over time with ``lax.scan``.

    Arguments:
      us: [T, ...] inputs; zs: [T, ...] measurements; key: PRNG key.
      checked: report the first step whose weights or particles are not finite (every
        likelihood −inf, a NaN likelihood, a diverging propagation) as ``non-finite
        particle belief after step t`` (``jax.experimental.checkify``; see
        :func:`perceptjax.estimation.run_filter`).

    Returns:
      ``(final belief, weighted means [T, ...] per leaf)``.
    """
    t = jax.tree_util.tree_leaves(zs)[0].shape[0]
    if jax.tree_util.tree_leaves(us)[0].shape[0] != t:
        raise ValueError("`us` and `zs` must have the same number of time steps.")

    def step(belief, inp):
        u, z, k = inp
        belief = filt.update(belief, u, z, k)
        return belief, weighted_mean(belief)

    xs = (us, zs, jax.random.split(key, t))
    if not checked:
        return jax.lax.scan(step, belief0, xs)
    from perceptjax.estimation.ekf import checked_scan

    def finite(belief):  # −inf log-weights are zero-weight particles, not an error
        lw = belief.log_weights
        ok = ~jnp.any(jnp.isnan(lw) | (lw == jnp.inf)) & jnp.any(lw > -jnp.inf)
        for leaf in jax.tree_util.tree_leaves(belief.particles):
            if jnp.issubdtype(leaf.dtype, jnp.inexact):
                ok = ok & jnp.all(jnp.isfinite(leaf))
        return ok

    return checked_scan(step, belief0, xs, "particle belief", finite)
