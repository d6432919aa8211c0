"""Information measures: discrete and Gaussian entropy, KL divergences, KDE entropy.

All entropies are in nats. Weight vectors need not be normalised; zero weights follow
the convention ``0 log 0 = 0``.
"""

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import as_array, check_rank


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _check_weights(name: str, w, n: int | None = None) -> jax.Array:
    w = as_array(name, w)
    if w.ndim != 1 or (n is not None and w.shape[0] != n):
        want = f"({n},)" if n is not None else "1-D [N]"
        raise ValueError(f"`{name}` must have shape {want}; got {w.shape}.")
    if w.shape[0] == 0:
        raise ValueError(f"`{name}` must have at least one entry.")
    if _is_concrete(w):
        if not bool(jnp.all(jnp.isfinite(w))):
            raise ValueError(f"`{name}` must be finite.")
        if bool(jnp.any(w < 0)):
            raise ValueError(f"`{name}` must be non-negative.")
        if not bool(jnp.sum(w) > 0):
            raise ValueError(f"`{name}` must not be all zero.")
    return w


def _xlogy(x, y):
    return jnp.where(x > 0, x * jnp.log(jnp.where(x > 0, y, 1.0)), 0.0)


def discrete_entropy(weights: jax.Array) -> jax.Array:
    """``H(p) = −Σ p_i log p_i`` of the normalised weights [N] -> []."""
    w = _check_weights("weights", weights)
    p = w / jnp.sum(w)
    return -jnp.sum(_xlogy(p, p))


def kl_divergence(p: jax.Array, q: jax.Array) -> jax.Array:
    """``KL(p ‖ q) = Σ p_i log(p_i / q_i)`` of two normalised weight vectors [N] -> [] (≥ 0;
    infinite where q_i = 0 < p_i)."""
    p = _check_weights("p", p)
    q = _check_weights("q", q, p.shape[0])
    p = p / jnp.sum(p)
    q = q / jnp.sum(q)
    ratio = jnp.where(p > 0, p / jnp.where(q > 0, q, 0.0), 1.0)
    return jnp.sum(_xlogy(p, ratio))


def _check_covariance(name: str, cov) -> jax.Array:
    cov = as_array(name, cov)
    if cov.ndim != 2 or cov.shape[0] != cov.shape[1]:
        raise ValueError(f"`{name}` must be a square [d, d] matrix; got shape {cov.shape}.")
    if _is_concrete(cov):
        c = np.asarray(cov, dtype=np.float64)
        if (
            not np.allclose(c, c.T, rtol=1e-6, atol=1e-12)
            or np.linalg.eigvalsh(0.5 * (c + c.T))[0] <= 0
        ):
            raise ValueError(f"`{name}` must be symmetric positive definite.")
    return cov


def gaussian_entropy(cov: jax.Array) -> jax.Array:
    """``½ log det(2πe Σ)`` of a Gaussian with covariance [d, d] -> []."""
    cov = _check_covariance("cov", cov)
    d = cov.shape[0]
    _, logdet = jnp.linalg.slogdet(cov)
    return 0.5 * (d * jnp.log(2.0 * jnp.pi * jnp.e) + logdet)


def gaussian_kl(mean0, cov0, mean1, cov1) -> jax.Array:
    """``KL(N(m0, S0) ‖ N(m1, S1))`` for means [d] and covariances [d, d] -> []."""
    cov0 = _check_covariance("cov0", cov0)
    cov1 = _check_covariance("cov1", cov1)
    d = cov0.shape[0]
    mean0, mean1 = as_array("mean0", mean0), as_array("mean1", mean1)
    for name, m in (("mean0", mean0), ("mean1", mean1)):
        if m.shape != (d,):
            raise ValueError(f"`{name}` must have shape ({d},); got {m.shape}.")
    chol = jnp.linalg.cholesky(cov1)
    solve = lambda b: jax.scipy.linalg.cho_solve((chol, True), b)  # noqa: E731
    diff = mean1 - mean0
    _, logdet0 = jnp.linalg.slogdet(cov0)
    logdet1 = 2.0 * jnp.sum(jnp.log(jnp.diag(chol)))
    return 0.5 * (jnp.trace(solve(cov0)) + diff @ solve(diff) - d + logdet1 - logdet0)


def scott_bandwidth(samples: jax.Array, weights: jax.Array | None = None) -> jax.Array:
    """Scott's-rule kernel covariance [d, d]: ``n_eff^(−2/(d+4)) · Cov_w(samples)``,
    with ``n_eff = (Σw)²/Σw²`` (as ``scipy.stats.gaussian_kde``)."""
    x = as_array("samples", samples)
    check_rank("samples", x, 2)
    n, d = x.shape
    if weights is not None:
        weights = _check_weights("weights", weights, n)
    w = jnp.full((n,), 1.0 / n, x.dtype) if weights is None else weights / jnp.sum(weights)
    n_eff = 1.0 / jnp.sum(w**2)
    mean = w @ x
    xc = x - mean[None, :]
    cov = (w[:, None] * xc).T @ xc / (1.0 - jnp.sum(w**2))
    return cov * n_eff ** (-2.0 / (d + 4))


def kde_entropy(samples: jax.Array, weights: jax.Array | None = None, bandwidth=None) -> jax.Array:
    """Resubstitution differential entropy of a Gaussian kernel density estimate.

    ``Ĥ = −Σ_i w_i log p̂(x_i)`` with ``p̂(x) = Σ_j w_j N(x; x_j, H)``.

    Arguments:
      samples: [N, d] (or [N] for d = 1) sample points.
      weights: optional [N] non-negative weights (normalised here).
      bandwidth: kernel covariance: None (Scott's rule), a positive scalar (the kernel
        standard deviation, isotropic) or a [d, d] covariance.

    Returns:
      [] entropy in nats.
    """
    x = as_array("samples", samples)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise ValueError(f"`samples` must have shape [N, d] or [N]; got {jnp.shape(samples)}.")
    n, d = x.shape
    if weights is not None:
        weights = _check_weights("weights", weights, n)
    if bandwidth is None:
        h = scott_bandwidth(x, weights)
    elif jnp.ndim(as_array("bandwidth", bandwidth)) == 0:
        if _is_concrete(bandwidth) and not float(bandwidth) > 0:
            raise ValueError(f"`bandwidth` must be > 0; got {bandwidth}.")
        h = jnp.eye(d, dtype=x.dtype) * jnp.asarray(bandwidth, x.dtype) ** 2
    else:
        h = _check_covariance("bandwidth", bandwidth)
        if h.shape != (d, d):
            raise ValueError(f"`bandwidth` must have shape ({d}, {d}); got {h.shape}.")
    w = jnp.full((n,), 1.0 / n, x.dtype) if weights is None else weights / jnp.sum(weights)
    chol = jnp.linalg.cholesky(h)
    # Mahalanobis distances between all pairs via the whitened samples
    z = jax.scipy.linalg.solve_triangular(chol, x.T, lower=True).T  # [N, d]
    sq = jnp.sum((z[:, None, :] - z[None, :, :]) ** 2, axis=-1)  # [N, N]
    log_norm = -0.5 * d * jnp.log(2.0 * jnp.pi) - jnp.sum(jnp.log(jnp.diag(chol)))
    log_p = jax.nn.logsumexp(-0.5 * sq + jnp.log(jnp.maximum(w, 1e-300))[None, :], axis=1)
    log_p = log_p + log_norm
    return -jnp.sum(jnp.where(w > 0, w * log_p, 0.0))


def binary_entropy(p: jax.Array) -> jax.Array:
    """``h(p) = −p ln p − (1 − p) ln(1 − p)`` [nats], elementwise."""
    p = as_array("p", p)
    return -_xlogy(p, p) - _xlogy(1.0 - p, 1.0 - p)


def mixed_kde_entropy(
    samples: jax.Array,
    labels: jax.Array,
    weights: jax.Array,
    dims: tuple[int, ...],
    std_floor: float = 1e-3,
) -> jax.Array:
    """Joint entropy [] of a weighted mixed discrete–continuous particle set (nats).

    Particle ``i`` has a discrete label ``labels[i]`` in ``0..len(dims)−1`` and continuous
    coordinates ``samples[i, :dims[label]]`` (``samples`` [N, D], zero-padded, D ≥ max
    dims). With global normalised weights ``w`` and, per label ``M``, the weighted Gaussian
    KDE ``f̂_M(ϑ) = Σ_{j∈M} w_j K_{H_M}(ϑ − ϑ_j)`` (diagonal Scott bandwidth
    ``√H_kk = n_M^(−1/(d_M+4)) σ_k``, ``σ_k`` the within-label weighted std floored at
    ``std_floor``, ``n_M`` the label's particle count), the resubstitution estimate is

        Ĥ = Σ_{M: d_M>0, n_M≥2} [−Σ_{i∈M} w_i ln f̂_M(ϑ_i)] + Σ_{other M} (−W_M ln W_M)
          = Σ_M (−W_M ln W_M) + Σ_{M: d_M>0, n_M≥2} W_M Ĥ_M,

    the mixed joint entropy (dissertation Eqs. 4.16–4.21 with particle weights; the second
    form follows because ``f̂_M`` carries the label's mass ``W_M = Σ_{i∈M} w_i``).
    Labels with ``d_M = 0`` (point masses) or fewer than two particles contribute only
    ``−W_M ln W_M``.
    """
    x = as_array("samples", samples)
    if x.ndim != 2 or x.shape[1] < max(dims):
        raise ValueError(
            f"`samples` must have shape [N, D] with D ≥ {max(dims)}; got {jnp.shape(samples)}."
        )
    n = x.shape[0]
    w = _check_weights("weights", weights, n)
    w = w / jnp.sum(w)
    if jnp.shape(labels) != (n,):
        raise ValueError(f"`labels` must have shape [{n}]; got {jnp.shape(labels)}.")
    total = jnp.zeros((), x.dtype)
    for m, d in enumerate(dims):
        member = labels == m
        wm = jnp.where(member, w, 0.0)
        mass = jnp.sum(wm)
        point = -_xlogy(mass, mass)
        if d == 0:
            total = total + point
            continue
        count = jnp.sum(member)
        xm = x[:, :d]
        wt = wm / jnp.maximum(mass, 1e-300)
        mean = wt @ xm
        std = jnp.sqrt(jnp.maximum(wt @ (xm - mean[None]) ** 2, 0.0))
        h = jnp.maximum(count, 1).astype(x.dtype) ** (-1.0 / (d + 4)) * jnp.maximum(std, std_floor)
        z = xm / h[None]
        sq = jnp.sum((z[:, None, :] - z[None, :, :]) ** 2, axis=-1)  # [N, N]
        log_norm = -0.5 * d * jnp.log(2.0 * jnp.pi) - jnp.sum(jnp.log(h))
        log_w = jnp.where(wm > 0, jnp.log(jnp.where(wm > 0, wm, 1.0)), -jnp.inf)
        log_f = jax.nn.logsumexp(-0.5 * sq + log_w[None, :], axis=1) + log_norm
        cont = -jnp.sum(jnp.where(wm > 0, wm * jnp.where(wm > 0, log_f, 0.0), 0.0))
        total = total + jnp.where((count >= 2) & (mass > 0), cont, point)
    return total
