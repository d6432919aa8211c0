"""Fitting time-varying linear-Gaussian dynamics from samples (spec §3.1).

For every step t the joint ``y = [x_t; u_t; x_{t+1}]`` of the N samples is summarised by
its empirical mean and covariance and combined with a normal-inverse-Wishart prior
``(μ₀, Φ, m, n₀)``; the MAP joint covariance

    Σ = [N S̄ + Φ + N m/(N+m) (μ̄ − μ₀)(μ̄ − μ₀)ᵀ] / (N + n₀)

is conditioned on ``(x, u)`` to give ``f_{xu,t}``, ``f_{c,t}`` and ``F_t``. The prior comes
from a Gaussian mixture fitted by EM to the ``(x_t, u_t, x_{t+1})`` tuples of recent
trajectories (Levine et al. 2016, App. A.3): at step t the mixture's responsibilities for the
N query points are averaged into cluster weights, and μ₀, Φ are that mixture's moments.
This lets a handful of samples per iteration (reacher: N = 3) fit a 10-dimensional model.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from perceptjax.control.tvlg import TVLGDynamics
from perceptjax.core.linalg import symmetrize


class GMM(NamedTuple):
    """Gaussian mixture. Attributes: log_weights [K], means [K, d], covs [K, d, d]."""

    log_weights: jax.Array
    means: jax.Array
    covs: jax.Array


def gmm_num_clusters(num_points: int, max_clusters: int = 20, points_per_cluster: int = 40):
    """``max(2, min(max_clusters, ⌊num_points / points_per_cluster⌋))`` (spec §3.1)."""
    return max(2, min(int(max_clusters), int(num_points) // int(points_per_cluster)))


def _log_gauss(y, means, covs):
    """log N(y | means_k, covs_k) for y [P, d] → [P, K]."""
    L = jnp.linalg.cholesky(covs)  # [K, d, d]
    d = y.shape[-1]

    def one(mu, Lk):
        diff = (y - mu[None]).T  # [d, P]
        sol = jax.scipy.linalg.solve_triangular(Lk, diff, lower=True)
        maha = jnp.sum(sol * sol, axis=0)
        logdet = 2.0 * jnp.sum(jnp.log(jnp.diag(Lk)))
        return -0.5 * (maha + logdet + d * jnp.log(2.0 * jnp.pi))

    return jax.vmap(one, out_axes=1)(means, L)


def responsibilities(gmm: GMM, y: jax.Array) -> jax.Array:
    """Posterior cluster probabilities [P, K] for points ``y`` [P, d]."""
    logp = _log_gauss(y, gmm.means, gmm.covs) + gmm.log_weights[None]
    return jax.nn.softmax(logp, axis=-1)


def fit_gmm(
    key: jax.Array,
    data: jax.Array,
    num_clusters: int,
    mask: jax.Array | None = None,
    max_iters: int = 100,
    tol: float = 1e-5,
    reg: float = 1e-6,
    init: GMM | None = None,
    warm: jax.Array | bool = True,
) -> GMM:
    """EM for a full-covariance GMM (spec §3.1), from a fresh random start or warm-started
    from a previous fit (the public GPS code's ``warmstart``).

    Arguments:
      key: PRNG key for the initial assignment.
      data: [P, d] points.
      num_clusters: K (static).
      mask: optional [P] 0/1 weights, so a fixed-size buffer can be partly filled.
      max_iters: EM iterations at most; stops earlier when the mean log-likelihood
        improves by less than ``tol``.
      reg: added to every cluster covariance's diagonal.
      init: a GMM with K clusters to start EM from (None: the random start).
      warm: bool scalar (may be traced): use ``init`` (True) or the random start (False),
        e.g. ``iteration > 0`` inside a jitted learner.
    """
    if data.ndim != 2:
        raise ValueError(f"`data` must have shape (P, d); got shape {data.shape}.")
    P, d = data.shape
    K = int(num_clusters)
    if K < 1:
        raise ValueError(f"`num_clusters` must be >= 1; got {num_clusters}.")
    w = jnp.ones(P, data.dtype) if mask is None else mask.astype(data.dtype)
    # Scale-aware regulariser: the data are in mixed units.
    wmean = jnp.sum(w[:, None] * data, 0) / jnp.sum(w)
    scale = jnp.sum(w[:, None] * (data - wmean[None]) ** 2, 0)
    reg_diag = reg + 1e-6 * scale / jnp.sum(w)

    def m_step(resp):
        rw = resp * w[:, None]  # [P, K]
        nk = jnp.sum(rw, 0) + 1e-10
        means = (rw.T @ data) / nk[:, None]
        diff = data[None] - means[:, None, :]  # [K, P, d]
        covs = jnp.einsum("kp,kpi,kpj->kij", rw.T, diff, diff) / nk[:, None, None]
        covs = symmetrize(covs) + jnp.diag(reg_diag)[None]
        return GMM(jnp.log(nk / jnp.sum(nk)), means, covs)

    def loglik(g):
        logp = _log_gauss(data, g.means, g.covs) + g.log_weights[None]
        return jnp.sum(w * jax.nn.logsumexp(logp, axis=-1)) / jnp.sum(w)

    resp0 = jax.nn.one_hot(jax.random.randint(key, (P,), 0, K), K, dtype=data.dtype)
    g0 = m_step(resp0)
    if init is not None:
        if init.means.shape != (K, d):
            raise ValueError(
                f"`init` must have {K} clusters of dimension {d}; got means of shape "
                f"{init.means.shape}."
            )
        # one M-step from the previous fit's responsibilities on the new data
        g_warm = m_step(responsibilities(init, data))
        g0 = jax.tree.map(lambda a, b: jnp.where(warm, a, b), g_warm, g0)

    def cond(s):
        i, _, ll, ll_prev = s
        return (i < max_iters) & (jnp.abs(ll - ll_prev) > tol)

    def body(s):
        i, g, ll, _ = s
        g = m_step(responsibilities(g, data))
        return i + 1, g, loglik(g), ll

    _, g, _, _ = jax.lax.while_loop(cond, body, (0, g0, loglik(g0), jnp.inf))
    return g


class NIWPrior(NamedTuple):
    """Normal-inverse-Wishart prior on one step's joint. Attributes: mu0 [d], Phi [d, d], m, n0."""

    mu0: jax.Array
    Phi: jax.Array
    m: jax.Array
    n0: jax.Array


def gmm_prior(gmm: GMM, y: jax.Array, strength: float = 1.0) -> NIWPrior:
    """NIW prior for query points ``y`` [N, d] from the mixture's weighted moments."""
    wts = jnp.mean(responsibilities(gmm, y), axis=0)  # [K]
    mu0 = wts @ gmm.means
    diff = gmm.means - mu0[None]
    Phi = jnp.einsum("k,kij->ij", wts, gmm.covs) + jnp.einsum("k,ki,kj->ij", wts, diff, diff)
    s = jnp.asarray(strength, y.dtype)
    return NIWPrior(mu0=mu0, Phi=symmetrize(Phi), m=s, n0=s)


def tuples(x: jax.Array, u: jax.Array) -> jax.Array:
    """All ``[x_t; u_t; x_{t+1}]`` tuples [N·(T−1), 2n+m] of ``x`` [N,T,n], ``u`` [N,T,m]."""
    y = jnp.concatenate([x[:, :-1], u[:, :-1], x[:, 1:]], axis=-1)
    return y.reshape(-1, y.shape[-1])


def fit_dynamics(
    x: jax.Array, u: jax.Array, gmm: GMM | None = None, reg: float = 1e-6, strength: float = 1.0
) -> TVLGDynamics:
    """Fits TVLG dynamics to samples of one condition (spec §3.1).

    Arguments:
      x: [N, T, n] states; u: [N, T, m] controls (N ≥ 2).
      gmm: mixture prior over ``(x_t, u_t, x_{t+1})`` tuples, or None for plain
        regression (needs N > n + m for a well-posed fit).
      reg: added to the (x, u) block of the joint covariance.
      strength: NIW pseudo-counts m = n₀.
    """
    if x.ndim != 3 or u.ndim != 3 or x.shape[:2] != u.shape[:2]:
        raise ValueError(
            f"`x` and `u` must have shapes (N, T, n) and (N, T, m); got {x.shape} and {u.shape}."
        )
    N, T, n = x.shape
    m = u.shape[-1]
    if N < 2 or T < 2:
        raise ValueError(f"`x` needs at least 2 samples and 2 steps; got N={N}, T={T}.")
    dxu = n + m
    y = jnp.concatenate([x[:, :-1], u[:, :-1], x[:, 1:]], axis=-1)  # [N, T-1, d]
    y = jnp.swapaxes(y, 0, 1)  # [T-1, N, d]

    def one(yt):
        mean = jnp.mean(yt, 0)
        diff = yt - mean[None]
        emp = diff.T @ diff / N
        if gmm is None:
            sigma = emp
        else:
            pr = gmm_prior(gmm, yt, strength)
            dm = mean - pr.mu0
            sigma = (N * emp + pr.Phi + (N * pr.m) / (N + pr.m) * jnp.outer(dm, dm)) / (N + pr.n0)
        sigma = symmetrize(sigma)
        sigma = sigma.at[:dxu, :dxu].add(reg * jnp.eye(dxu, dtype=x.dtype))
        fxu = jnp.linalg.solve(sigma[:dxu, :dxu], sigma[:dxu, dxu:]).T
        fc = mean[dxu:] - fxu @ mean[:dxu]
        F = symmetrize(sigma[dxu:, dxu:] - fxu @ sigma[:dxu, :dxu] @ fxu.T)
        return fxu, fc, F

    fxu, fc, F = jax.vmap(one)(y)
    x0 = x[:, 0]
    x0_mean = jnp.mean(x0, 0)
    d0 = x0 - x0_mean[None]
    x0_cov = d0.T @ d0 / N + 1e-6 * jnp.eye(n, dtype=x.dtype)
    return TVLGDynamics(fxu=fxu, fc=fc, cov=F, x0_mean=x0_mean, x0_cov=symmetrize(x0_cov))
