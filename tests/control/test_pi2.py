"""PI²: weights, the dual's optimality condition, monotone improvement (spec A3)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.control import pi2, tvlg


@pytest.fixture(scope="module")
def costs():
    rng = np.random.default_rng(0)
    return jnp.asarray(rng.gamma(2.0, 3.0, size=(30, 6)))


def test_cost_to_go_is_reverse_cumsum():
    c = jnp.array([[1.0, 2.0, 3.0]])
    np.testing.assert_allclose(pi2.cost_to_go(c), [[6.0, 5.0, 3.0]])


def test_temperature_meets_kl_and_weights_normalise(costs, variant):
    eta = variant(lambda S: pi2.pi2_temperature(S, 1.0, 1e-3))(costs)
    P = pi2.pi2_weights(costs, eta)
    chex.assert_shape(P, costs.shape)
    np.testing.assert_allclose(P.sum(0), 1.0, atol=1e-12)
    assert np.all(np.asarray(eta) > 1e-3)  # interior optimum for these costs
    np.testing.assert_allclose(pi2.weight_kl(P), 1.0, atol=1e-3)


def test_temperature_minimises_the_dual(costs):
    eta = np.asarray(pi2.pi2_temperature(costs, 1.0))
    S = np.asarray(costs)

    def dual(e, s):
        z = -(s - s.min()) / e
        return e * 1.0 + e * (np.log(np.mean(np.exp(z)))) - s.min()

    for t in range(S.shape[1]):
        g0 = dual(eta[t], S[:, t])
        for f in (0.9, 1.1):
            assert dual(f * eta[t], S[:, t]) >= g0 - 1e-9


def test_large_temperature_gives_uniform_weights(costs):
    P = pi2.pi2_weights(costs, jnp.full(costs.shape[1], 1e12))
    np.testing.assert_allclose(P, 1.0 / costs.shape[0], rtol=1e-9)


def test_infeasible_epsilon_is_rejected(costs):
    with pytest.raises(ValueError, match="`epsilon`"):
        pi2.pi2_temperature(costs, epsilon=np.log(30) + 0.1)


def test_pi2_improves_a_quadratic_bandit_monotonically():
    """Minimise E‖u − u*‖² over a 1-step Gaussian policy; the expected cost falls each update."""
    m, N = 3, 40
    target = jnp.array([1.0, -2.0, 0.5])
    policy = tvlg.init_policy(1, 1, m, sigma0=1.0)

    def expected_cost(p):
        return float(jnp.sum((p.k[0] - target) ** 2) + jnp.trace(p.cov[0]))

    @jax.jit
    def step(p, key):
        eps = jax.random.normal(key, (N, 1, m))
        u = p.k[None] + jnp.einsum("tij,ntj->nti", p.chol, eps)
        S = jnp.sum((u - target[None, None]) ** 2, -1)
        eta = pi2.pi2_temperature(S, 1.0)
        return pi2.pi2_update(p, eps, pi2.pi2_weights(S, eta))

    # Average over seeds: "monotone in expectation".
    curves = []
    for seed in range(8):
        p, key, curve = policy, jax.random.PRNGKey(seed), []
        for _ in range(12):
            key, sub = jax.random.split(key)
            p = step(p, sub)
            curve.append(expected_cost(p))
        curves.append(curve)
    mean = np.mean(curves, 0)
    start = expected_cost(policy)
    assert mean[0] < start
    assert np.all(np.diff(mean) < 0)
    assert mean[-1] < 0.05 * start


def test_update_keeps_gain_and_pd_covariance():
    rng = np.random.default_rng(2)
    p = tvlg.make_policy(
        jnp.asarray(rng.standard_normal((5, 2, 3))),
        jnp.zeros((5, 2)),
        jnp.broadcast_to(0.3 * jnp.eye(2), (5, 2, 2)),
    )
    eps = jnp.asarray(rng.standard_normal((10, 5, 2)))
    P = jax.nn.one_hot(jnp.zeros(5, jnp.int32), 10).T  # all weight on one sample
    new = pi2.pi2_update(p, eps, P)
    np.testing.assert_array_equal(new.K, p.K)
    assert np.all(np.linalg.eigvalsh(np.asarray(new.cov)) > 0)
    np.testing.assert_allclose(new.k, p.k + jnp.einsum("tij,tj->ti", p.chol, eps[0]), atol=1e-12)
