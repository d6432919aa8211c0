import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.estimation import kalman_filter, run_filter
from perceptjax.estimation.particle import (
    SCHEMES,
    _inverse_cdf,
    effective_sample_size,
    particle_filter,
    resample,
    run_particle_filter,
)

A, Q, C, R = 0.9, 0.2, 1.0, 0.5


@pytest.fixture(scope="module")
def linear_gaussian():
    r = np.random.default_rng(0)
    t, x, zs = 25, 0.0, []
    for _ in range(t):
        x = A * x + r.normal(0, np.sqrt(Q))
        zs.append(C * x + r.normal(0, np.sqrt(R)))
    return jnp.zeros((t, 1)), jnp.asarray(zs)[:, None]


def test_posterior_mean_matches_kalman_filter(linear_gaussian):
    us, zs = linear_gaussian
    n = 4000

    def propagate(key, x, u):
        return A * x + jnp.sqrt(Q) * jax.random.normal(key, x.shape)

    def log_lik(x, z):
        return -0.5 * jnp.sum((z - C * x) ** 2) / R

    pf = particle_filter(propagate, log_lik, resample_threshold=0.5, scheme="systematic")
    x0 = jax.random.normal(jax.random.PRNGKey(1), (n, 1))  # prior N(0, 1)
    final, means = jax.jit(lambda b, k: run_particle_filter(pf, b, us, zs, k))(
        pf.init(x0), jax.random.PRNGKey(2)
    )
    chex.assert_shape(means, (25, 1))
    kf = kalman_filter(jnp.eye(1) * A, jnp.zeros((1, 1)), jnp.eye(1) * C, jnp.eye(1) * Q,
                       jnp.eye(1) * R)  # fmt: skip
    hist = run_filter(kf, kf.init(jnp.zeros(1), jnp.eye(1)), us, zs)
    # Monte-Carlo error of a weighted mean ~ posterior std / sqrt(ESS); allow 5 of them
    mc = 5.0 * np.sqrt(np.asarray(hist.covs[:, 0, 0]) / (0.3 * n))
    assert np.all(np.abs(np.asarray(means[:, 0]) - np.asarray(hist.means[:, 0])) < mc)
    assert float(effective_sample_size(final.log_weights)) > 1.0


@pytest.fixture(scope="module")
def resample_counts():
    w = jnp.asarray([0.05, 0.4, 0.15, 0.3, 0.1])
    keys = jax.random.split(jax.random.PRNGKey(0), 4000)
    out = {}
    for scheme in SCHEMES:
        idx = jax.jit(jax.vmap(lambda k, s=scheme: resample(k, jnp.log(w), s)))(keys)
        chex.assert_shape(idx, (4000, 5))
        out[scheme] = np.stack([np.bincount(i, minlength=5) for i in np.asarray(idx)])
    return np.asarray(w), out


@pytest.mark.parametrize("scheme", SCHEMES)
def test_resampling_is_unbiased(resample_counts, scheme):
    w, counts = resample_counts
    c = counts[scheme]
    assert np.all(c.sum(1) == 5)
    se = c.std(0) / np.sqrt(c.shape[0]) + 1e-3
    np.testing.assert_array_less(np.abs(c.mean(0) - 5 * w), 5 * se)


def test_low_variance_schemes_beat_multinomial(resample_counts):
    _, counts = resample_counts
    var = {s: counts[s].var(0).sum() for s in SCHEMES}
    assert var["stratified"] < var["multinomial"]
    assert var["systematic"] < var["multinomial"]
    assert var["residual"] < var["multinomial"]


def test_pytree_particles_and_no_resampling_below_threshold():
    parts = {"a": jnp.arange(6.0), "b": jnp.ones((6, 2))}
    pf = particle_filter(lambda k, p, u: p, lambda p, z: -((p["a"] - z) ** 2),
                         resample_threshold=0.0)  # fmt: skip
    b = jax.jit(pf.update)(pf.init(parts), None, 2.0, jax.random.PRNGKey(0))
    np.testing.assert_allclose(b.particles["a"], np.arange(6.0))  # never resampled
    w = np.exp(np.asarray(b.log_weights))
    np.testing.assert_allclose(w, np.exp(-((np.arange(6.0) - 2) ** 2)) / np.exp(
        -((np.arange(6.0) - 2) ** 2)).sum(), rtol=1e-10)  # fmt: skip


def test_ess_bounds():
    assert float(effective_sample_size(jnp.zeros(10))) == pytest.approx(10.0)
    assert float(effective_sample_size(jnp.asarray([0.0, -1e9, -1e9]))) == pytest.approx(1.0)


def test_bad_inputs_name_the_argument():
    pf = particle_filter(lambda k, p, u: p, lambda p, z: 0.0)
    with pytest.raises(ValueError, match="log_weights"):
        pf.init(jnp.zeros((4, 2)), jnp.zeros(3))
    with pytest.raises(ValueError, match="particles"):
        pf.init({"a": jnp.zeros(4), "b": jnp.zeros(5)})
    with pytest.raises(ValueError, match="scheme"):
        particle_filter(lambda k, p, u: p, lambda p, z: 0.0, scheme="sorted")
    with pytest.raises(ValueError, match="scheme"):
        resample(jax.random.PRNGKey(0), jnp.zeros(3), "best")
    with pytest.raises(ValueError, match="resample_threshold"):
        particle_filter(lambda k, p, u: p, lambda p, z: 0.0, resample_threshold=2.0)


def _reference_indices(scheme, key, w):
    """The textbook inverse-CDF search over N sorted uniforms (Douc & Cappé 2005)."""
    n = w.shape[0]
    if scheme == "systematic":
        u = (jnp.arange(n, dtype=w.dtype) + jax.random.uniform(key, (), w.dtype)) / n
    else:
        u = (jnp.arange(n, dtype=w.dtype) + jax.random.uniform(key, (n,), w.dtype)) / n
    return _inverse_cdf(u, w)


@pytest.mark.parametrize("scheme", ["systematic", "stratified"])
@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
def test_linear_time_resampling_equals_the_cdf_search(scheme, dtype):
    # weights spanning many magnitudes, exact zeros (incl. the first and last) and ties
    r = np.random.default_rng(3)
    lw = r.normal(0, 3, 2000)
    lw[[0, 7, 8, 500, 1999]] = -np.inf
    lw[100:110] = 2.0
    lw = jnp.asarray(lw, dtype)
    w = jnp.exp(lw - jax.nn.logsumexp(lw))
    keys = jax.random.split(jax.random.PRNGKey(5), 20)
    ours = jax.jit(jax.vmap(lambda k: resample(k, lw, scheme)))(keys)
    ref = jax.jit(jax.vmap(lambda k: _reference_indices(scheme, k, w)))(keys)
    assert ours.dtype == jnp.int32
    agree = np.mean(np.asarray(ours) == np.asarray(ref))
    # equal slot for slot, up to round-off where a uniform sits on a CDF step
    assert agree > 0.999, agree
    assert not np.any(np.isin(np.asarray(ours), [0, 7, 8, 500, 1999]))  # zero weight
    assert np.all(np.diff(np.asarray(ours), axis=1) >= 0)  # ancestors come sorted


def test_vectorized_model_matches_kalman_filter(linear_gaussian):
    us, zs = linear_gaussian
    n = 4000

    def propagate(key, x, u):  # all particles at once: x [N, 1]
        return A * x + jnp.sqrt(Q) * jax.random.normal(key, x.shape, x.dtype)

    def log_lik(x, z):  # [N]
        return -0.5 * jnp.sum((z[None] - C * x) ** 2, axis=-1) / R

    pf = particle_filter(propagate, log_lik, scheme="systematic", vectorized=True)
    x0 = jax.random.normal(jax.random.PRNGKey(1), (n, 1))
    _, means = jax.jit(lambda b, k: run_particle_filter(pf, b, us, zs, k))(
        pf.init(x0), jax.random.PRNGKey(2)
    )
    kf = kalman_filter(jnp.eye(1) * A, jnp.zeros((1, 1)), jnp.eye(1) * C, jnp.eye(1) * Q,
                       jnp.eye(1) * R)  # fmt: skip
    hist = run_filter(kf, kf.init(jnp.zeros(1), jnp.eye(1)), us, zs)
    mc = 5.0 * np.sqrt(np.asarray(hist.covs[:, 0, 0]) / (0.3 * n))
    assert np.all(np.abs(np.asarray(means[:, 0]) - np.asarray(hist.means[:, 0])) < mc)


def test_float32_particles_stay_float32():
    pf = particle_filter(
        lambda k, x, u: x + jax.random.normal(k, x.shape, x.dtype),
        lambda x, z: -0.5 * (x - z) ** 2,
        resample_threshold=1.0,
        vectorized=True,
    )
    b0 = pf.init(jnp.zeros(1000, jnp.float32))
    assert b0.log_weights.dtype == jnp.float32
    b = jax.jit(pf.update)(b0, None, jnp.float32(0.5), jax.random.PRNGKey(0))
    assert b.particles.dtype == jnp.float32 and b.log_weights.dtype == jnp.float32


def test_vectorized_likelihood_shape_is_checked():
    pf = particle_filter(lambda k, x, u: x, lambda x, z: jnp.sum(x), vectorized=True)
    with pytest.raises(ValueError, match="log_likelihood.*\\[5\\]"):
        pf.update(pf.init(jnp.zeros(5)), None, 0.0, jax.random.PRNGKey(0))
