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


# ---------------------------------------------------------------- mixed KDE entropy (ch. 4)
def _mixed(x, labels, w, dims=(6, 8, 9, 0)):
    from perceptjax.estimation.information import mixed_kde_entropy

    # compiled (dims static): eagerly each call runs op by op, about 7x slower
    return float(jax.jit(mixed_kde_entropy, static_argnums=(3,))(x, labels, w, dims))


def test_mixed_kde_entropy_scale_equivariance():
    rng = np.random.default_rng(11)
    x = rng.normal(size=(60, 9))
    labels = np.full(60, 2)
    w = rng.uniform(0.5, 1.5, 60)
    w = w / w.sum()
    h1 = _mixed(jnp.asarray(x), jnp.asarray(labels), jnp.asarray(w))
    h2 = _mixed(jnp.asarray(3.0 * x), jnp.asarray(labels), jnp.asarray(w))
    assert h2 - h1 == pytest.approx(9 * np.log(3.0), abs=1e-9)


@pytest.mark.parametrize("d,expected_bias", [(6, 0.18), (8, 0.27), (9, 0.30)])
def test_mixed_kde_entropy_gaussian_bias(d, expected_bias):
    """n = 500 standard-Gaussian samples: 0.1–0.4 nats per dimension below the closed form
    (the resubstitution estimator's known downward bias; reference ≈ 0.18, 0.27, 0.30)."""
    rng = np.random.default_rng(d)
    x = np.zeros((500, 9))
    x[:, :d] = rng.normal(size=(500, d))
    label = {6: 0, 8: 1, 9: 2}[d]
    h = _mixed(jnp.asarray(x), jnp.full(500, label), jnp.full(500, 1 / 500))
    per_dim = (0.5 * d * np.log(2 * np.pi * np.e) - h) / d
    assert 0.1 < per_dim < 0.4
    assert per_dim == pytest.approx(expected_bias, abs=0.05)


def test_mixed_kde_entropy_decomposes_over_labels():
    """Weights 0.3 / 0.7 over two labels: Ĥ = h(0.3) + 0.3 Ĥ₁ + 0.7 Ĥ₂."""
    rng = np.random.default_rng(2)
    x = rng.normal(size=(80, 9))
    labels = np.r_[np.zeros(30, int), np.full(50, 2)]
    w = np.r_[np.full(30, 0.3 / 30), np.full(50, 0.7 / 50)]
    h = _mixed(jnp.asarray(x), jnp.asarray(labels), jnp.asarray(w))
    h1 = _mixed(jnp.asarray(x[:30]), jnp.zeros(30, int), jnp.full(30, 1 / 30))
    h2 = _mixed(jnp.asarray(x[30:]), jnp.full(50, 2), jnp.full(50, 1 / 50))
    hb = -(0.3 * np.log(0.3) + 0.7 * np.log(0.7))
    assert h == pytest.approx(hb + 0.3 * h1 + 0.7 * h2, abs=1e-9)
    # a point-mass label (dimension 0) contributes only its discrete term
    labels3 = np.r_[np.full(30, 3), np.full(50, 2)]
    h3 = _mixed(jnp.asarray(x), jnp.asarray(labels3), jnp.asarray(w))
    assert h3 == pytest.approx(hb + 0.7 * h2, abs=1e-9)


def test_mixed_kde_entropy_bad_input():
    from perceptjax.estimation.information import mixed_kde_entropy

    with pytest.raises(ValueError, match="samples"):
        mixed_kde_entropy(jnp.zeros((5, 3)), jnp.zeros(5, int), jnp.ones(5), (6, 8, 9, 0))
    with pytest.raises(ValueError, match="labels"):
        mixed_kde_entropy(jnp.zeros((5, 9)), jnp.zeros(4, int), jnp.ones(5), (6, 8, 9, 0))


def test_binary_entropy():
    from perceptjax.estimation.information import binary_entropy

    np.testing.assert_allclose(binary_entropy(jnp.array([0.0, 0.5, 1.0])), [0, np.log(2), 0])
