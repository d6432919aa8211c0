"""Dynamics fitting: recovery of a linear-Gaussian system and the GMM prior (spec A5)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.control import dynamics as dy


def _rollouts(lq, N, seed, noise=0.01):
    rng = np.random.default_rng(seed)
    x = np.zeros((N, lq.T, lq.n))
    u = rng.standard_normal((N, lq.T, lq.m))
    x[:, 0] = lq.x0 + 0.3 * rng.standard_normal((N, lq.n))
    for t in range(lq.T - 1):
        x[:, t + 1] = x[:, t] @ lq.A.T + u[:, t] @ lq.B.T + noise * rng.standard_normal((N, lq.n))
    return jnp.asarray(x), jnp.asarray(u)


def test_fit_recovers_linear_system(lq, variant):
    x, u = _rollouts(lq, 20, 0)
    dyn = variant(dy.fit_dynamics)(x, u)
    chex.assert_shape(dyn.fxu, (lq.T - 1, lq.n, lq.n + lq.m))
    true = np.hstack([lq.A, lq.B])
    err = np.linalg.norm(np.asarray(dyn.fxu) - true, axis=(1, 2)) / np.linalg.norm(true)
    assert err.max() < 0.05
    np.testing.assert_allclose(dyn.fc, 0.0, atol=0.05)
    assert np.all(np.linalg.eigvalsh(np.asarray(dyn.cov)) > 0)


def test_gmm_prior_rescues_a_three_sample_fit(lq):
    past_x, past_u = _rollouts(lq, 20, 1)
    data = dy.tuples(past_x, past_u)
    k = dy.gmm_num_clusters(data.shape[0])
    gmm = jax.jit(dy.fit_gmm, static_argnums=2)(jax.random.PRNGKey(0), data, k)
    np.testing.assert_allclose(jnp.exp(gmm.log_weights).sum(), 1.0, atol=1e-9)
    x, u = _rollouts(lq, 3, 2)
    true = np.hstack([lq.A, lq.B])
    err = lambda d: np.median(
        np.linalg.norm(np.asarray(d.fxu) - true, axis=(1, 2)) / np.linalg.norm(true)
    )
    with_prior, without = err(dy.fit_dynamics(x, u, gmm)), err(dy.fit_dynamics(x, u))
    assert with_prior < 0.1
    assert with_prior < 0.5 * without


def test_gmm_separates_two_clusters():
    rng = np.random.default_rng(0)
    a = rng.normal([-3.0, 0.0], 0.3, size=(100, 2))
    b = rng.normal([3.0, 1.0], 0.5, size=(60, 2))
    gmm = dy.fit_gmm(jax.random.PRNGKey(1), jnp.asarray(np.vstack([a, b])), 2)
    order = np.argsort(np.asarray(gmm.means[:, 0]))
    np.testing.assert_allclose(np.asarray(gmm.means)[order], [[-3, 0], [3, 1]], atol=0.15)
    np.testing.assert_allclose(
        np.exp(np.asarray(gmm.log_weights))[order], [0.625, 0.375], atol=0.01
    )


def test_gmm_warm_start_is_a_fixed_point_and_switchable():
    """EM started from a converged fit stays there (one iteration, no drift), while the
    random start needs its iterations; ``warm=False`` falls back to the random start even
    with an ``init`` (the first GPS iteration), and a wrong ``init`` is named."""
    rng = np.random.default_rng(0)
    data = jnp.asarray(
        np.vstack([rng.normal([-3.0, 0.0], 0.3, (100, 2)), rng.normal([3.0, 1.0], 0.5, (60, 2))])
    )
    key = jax.random.PRNGKey(1)
    fit = dy.fit_gmm(key, data, 2, max_iters=200, tol=1e-12)
    warm = dy.fit_gmm(jax.random.PRNGKey(7), data, 2, max_iters=1, init=fit)
    for a, b in zip(jax.tree.leaves(warm), jax.tree.leaves(fit), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-8)
    cold = dy.fit_gmm(jax.random.PRNGKey(7), data, 2, max_iters=1)
    assert float(jnp.max(jnp.abs(cold.means - fit.means))) > 0.1
    off = dy.fit_gmm(jax.random.PRNGKey(7), data, 2, max_iters=1, init=fit, warm=False)
    np.testing.assert_allclose(off.means, cold.means)
    with pytest.raises(ValueError, match="`init`"):
        dy.fit_gmm(key, data, 3, init=fit)


def test_num_clusters_rule():
    assert dy.gmm_num_clusters(30) == 2
    assert dy.gmm_num_clusters(400) == 10
    assert dy.gmm_num_clusters(10**5) == 20


def test_bad_shapes():
    with pytest.raises(ValueError, match="`x` and `u`"):
        dy.fit_dynamics(jnp.zeros((3, 5, 2)), jnp.zeros((3, 4, 1)))
    with pytest.raises(ValueError, match="at least 2 samples"):
        dy.fit_dynamics(jnp.zeros((1, 5, 2)), jnp.zeros((1, 5, 1)))
