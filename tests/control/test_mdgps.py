"""MDGPS S-step: supervised fit to local policies, closed-form Σ^π, observation whitening."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.control import mdgps
from perceptjax.control.tvlg import TVLGPolicy

M, N, T, n, m = 2, 4, 6, 2, 1


def _problem(seed=0):
    """Local policies u = K x + k whose gain acts on a feature of scale 0.01 riding on an
    offset of 10 (like a fingertip-target offset next to joint velocities)."""
    rng = np.random.default_rng(seed)
    x = np.stack([0.01 * rng.standard_normal((M, N, T)), 10.0 + rng.standard_normal((M, N, T))], -1)
    K = np.zeros((M, T, m, n))
    K[..., 0, 0] = 100.0  # u = 100 x_0: an O(1) action from the small feature
    cov = np.broadcast_to(np.array([[[0.04]]]), (M, T, m, m))
    local = TVLGPolicy(
        K=jnp.asarray(K),
        k=jnp.zeros((M, T, m)),
        cov=jnp.asarray(cov),
        chol=jnp.sqrt(jnp.asarray(cov)),
    )
    return jnp.asarray(x), local


def _fit(normalize, sgd_steps=600):
    x, local = _problem()
    cfg = mdgps.MDGPSConfig(
        hidden=(16,), sgd_steps=sgd_steps, batch_size=32, normalize_observations=normalize
    )
    net, gp = mdgps.make_global_policy(jax.random.PRNGKey(0), n, m, cfg)
    gp2, loss = jax.jit(lambda gp, k: mdgps.s_step(net, gp, lambda xx: xx, x, local, k, cfg))(
        gp, jax.random.PRNGKey(1)
    )
    pred = mdgps.mean_action(net, gp2, x.reshape(-1, n))
    target = 100.0 * x.reshape(-1, n)[:, :1]
    rel = float(jnp.sqrt(jnp.mean((pred - target) ** 2)) / jnp.std(target))
    return net, gp2, rel, x, local, cfg


@pytest.fixture(scope="module")
def fitted():
    return _fit(True)


def test_s_step_shapes_and_closed_form_covariance(fitted):
    _, gp, _, _, local, _ = fitted
    chex.assert_shape([gp.cov, gp.chol], (m, m))
    chex.assert_shape([gp.obs_shift, gp.obs_scale], (n,))
    # Σ^π = [mean_{m,t} Σ_{m,t}^{-1}]^{-1}; all local covariances are 0.04 here
    np.testing.assert_allclose(np.asarray(gp.cov), [[0.04]], rtol=1e-10)


def test_whitening_is_fitted_on_the_first_s_step_and_then_frozen(fitted):
    net, gp, _, x, local, cfg = fitted
    flat = np.asarray(x).reshape(-1, n)
    np.testing.assert_allclose(np.asarray(gp.obs_shift), flat.mean(0), rtol=1e-10)
    np.testing.assert_allclose(np.asarray(gp.obs_scale), flat.std(0), rtol=1e-10)
    assert bool(gp.normalized)
    # a second S-step on shifted data keeps the whitening (the network's input map stays)
    gp3, _ = mdgps.s_step(net, gp, lambda xx: xx, x + 5.0, local, jax.random.PRNGKey(2), cfg)
    np.testing.assert_array_equal(np.asarray(gp3.obs_shift), np.asarray(gp.obs_shift))
    np.testing.assert_array_equal(np.asarray(gp3.obs_scale), np.asarray(gp.obs_scale))


def test_whitened_network_fits_a_gain_on_a_small_feature(fitted):
    """With whitening the network reproduces u = 100 x_0 (x_0 ~ 0.01, x_1 ~ 10) to a few
    per cent of its spread; on raw inputs the same budget leaves most of it unexplained."""
    rel_whitened = fitted[2]
    rel_raw = _fit(False)[2]
    assert rel_whitened < 0.1, rel_whitened
    assert rel_raw > 3 * rel_whitened, (rel_raw, rel_whitened)


def test_linearisation_of_the_whitened_network(fitted):
    """K̄_t is the sample mean of the Jacobians of μ_θ(o(x)) (whitening included) and
    k̄_t = mean μ − K̄_t mean x."""
    net, gp, _, x, _, _ = fitted
    lin = mdgps.linearize(net, gp, lambda xx: xx, x[0])
    chex.assert_shape(lin.K, (T, m, n))
    chex.assert_shape(lin.k, (T, m))
    mu = lambda xx: mdgps.mean_action(net, gp, xx)
    J = jax.vmap(jax.vmap(jax.jacfwd(mu)))(x[0])  # [N, T, m, n]
    np.testing.assert_allclose(np.asarray(lin.K), np.asarray(J.mean(0)), rtol=1e-12)
    k = jax.vmap(jax.vmap(mu))(x[0]).mean(0) - jnp.einsum("tmn,tn->tm", lin.K, x[0].mean(0))
    np.testing.assert_allclose(np.asarray(lin.k), np.asarray(k), rtol=1e-10, atol=1e-12)
