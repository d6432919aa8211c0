import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from perceptjax.estimation.information import (
    discrete_entropy,
    gaussian_entropy,
    gaussian_kl,
    kde_entropy,
    kl_divergence,
    scott_bandwidth,
)


def test_discrete_entropy_and_kl(rng):
    p = jnp.asarray(rng.random(6))
    q = jnp.asarray(rng.random(6))
    np.testing.assert_allclose(discrete_entropy(p), scipy.stats.entropy(np.asarray(p)))
    np.testing.assert_allclose(discrete_entropy(jnp.ones(8)), np.log(8.0))
    np.testing.assert_allclose(discrete_entropy(jnp.asarray([0.0, 1.0, 0.0])), 0.0)
    kl = jax.jit(kl_divergence)(p, q)
    np.testing.assert_allclose(kl, scipy.stats.entropy(np.asarray(p), np.asarray(q)))
    assert float(kl) > 0
    np.testing.assert_allclose(kl_divergence(p, 3.0 * p), 0.0, atol=1e-15)
    assert np.isinf(float(kl_divergence(jnp.asarray([0.5, 0.5]), jnp.asarray([1.0, 0.0]))))


def test_gaussian_entropy_and_kl_closed_forms():
    cov = jnp.asarray([[2.0, 0.3], [0.3, 0.5]])
    np.testing.assert_allclose(
        gaussian_entropy(cov), scipy.stats.multivariate_normal(np.zeros(2), cov).entropy()
    )
    m0, m1 = jnp.asarray([0.0, 1.0]), jnp.asarray([0.5, -0.2])
    c1 = jnp.asarray([[1.0, -0.2], [-0.2, 0.8]])
    kl = gaussian_kl(m0, cov, m1, c1)
    # Monte-Carlo reference
    x = scipy.stats.multivariate_normal(m0, cov).rvs(200_000, random_state=0)
    ref = np.mean(scipy.stats.multivariate_normal(m0, cov).logpdf(x)
                  - scipy.stats.multivariate_normal(m1, c1).logpdf(x))  # fmt: skip
    np.testing.assert_allclose(kl, ref, atol=0.01)
    np.testing.assert_allclose(gaussian_kl(m0, cov, m0, cov), 0.0, atol=1e-12)


def test_scott_bandwidth_matches_scipy(rng):
    x = rng.normal(size=(300, 2)) @ np.array([[1.0, 0.4], [0.0, 0.5]])
    ref = scipy.stats.gaussian_kde(x.T, bw_method="scott").covariance
    np.testing.assert_allclose(scott_bandwidth(jnp.asarray(x)), ref, rtol=1e-10)


@pytest.mark.parametrize("d", [1, 2])
def test_kde_entropy_of_gaussian_samples(rng, d):
    cov = np.diag([1.5, 0.4][:d])
    x = rng.multivariate_normal(np.zeros(d), cov, size=2000)
    est = float(jax.jit(kde_entropy)(jnp.asarray(x)))
    exact = float(gaussian_entropy(jnp.asarray(cov)))
    assert abs(est - exact) < 0.05 * d, (est, exact)


def test_weighted_kde_equals_repeated_samples(rng):
    x = jnp.asarray(rng.normal(size=(5, 1)))
    w = jnp.asarray([1.0, 2.0, 1.0, 3.0, 1.0])
    rep = jnp.repeat(x, np.asarray(w, int), axis=0)
    np.testing.assert_allclose(kde_entropy(x, w, 0.3), kde_entropy(rep, None, 0.3), rtol=1e-12)


def test_bad_inputs_name_the_argument():
    with pytest.raises(ValueError, match="bandwidth"):
        kde_entropy(jnp.zeros((4, 1)), bandwidth=-0.1)
    with pytest.raises(ValueError, match="cov"):
        gaussian_entropy(jnp.asarray([[1.0, 0.0], [0.0, -1.0]]))
    with pytest.raises(ValueError, match="cov1"):
        gaussian_kl(jnp.zeros(2), jnp.eye(2), jnp.zeros(2), jnp.ones((2, 2)))
    with pytest.raises(ValueError, match="weights"):
        kde_entropy(jnp.zeros((4, 1)), weights=jnp.ones(3))
    with pytest.raises(ValueError, match="q"):
        kl_divergence(jnp.ones(3), jnp.ones(4))
    with pytest.raises(ValueError, match="weights"):
        discrete_entropy(jnp.asarray([0.5, -0.1]))
