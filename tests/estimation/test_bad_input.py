"""Bad covariances and weights: a ValueError naming the argument where arrays are
concrete, and a checked mode (checkify) that names the first non-finite step in a scan."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.experimental import checkify

from perceptjax.estimation import (
    INVALID_INDEX,
    extended_kalman_filter,
    kalman_filter,
    particle_filter,
    resample,
    run_filter,
    run_particle_filter,
)
from perceptjax.estimation.ekf import availability_update, ekf_update

BAD = {
    "indefinite": np.array([[1.0, 0.0], [0.0, -1.0]]),
    "negative": -2.0 * np.eye(2),
    "eigenvalue -4": np.array([[1.0, 5.0], [5.0, 1.0]]),
    "asymmetric": np.array([[1.0, 0.5], [0.1, 1.0]]),
    "nan": np.array([[1.0, np.nan], [np.nan, 1.0]]),
    "not square": np.ones((2, 3)),
}


def _f(x, u):
    return x + u


def _h(x):
    return x


@pytest.mark.parametrize("what", sorted(BAD))
def test_ekf_rejects_bad_covariances_naming_the_argument(what):
    bad, good = BAD[what], np.eye(2)
    with pytest.raises(ValueError, match="`q`"):
        extended_kalman_filter(_f, _h, bad, good)
    with pytest.raises(ValueError, match="`r`"):
        extended_kalman_filter(_f, _h, good, bad)
    with pytest.raises(ValueError, match="`cov`"):
        extended_kalman_filter(_f, _h, good, good).init(np.zeros(2), bad)
    eye, zero = np.eye(2), np.zeros((2, 1))
    with pytest.raises(ValueError, match="`q`"):
        kalman_filter(eye, zero, eye, bad, good)
    with pytest.raises(ValueError, match="`r`"):
        kalman_filter(eye, zero, eye, good, bad)


def test_measurement_noise_must_be_positive_definite_but_process_noise_may_be_singular():
    eye, zero = np.eye(2), np.zeros((2, 2))
    extended_kalman_filter(_f, _h, zero, eye)  # a noise-free process is legitimate
    with pytest.raises(ValueError, match="`r` must be positive definite"):
        extended_kalman_filter(_f, _h, eye, zero)
    belief = extended_kalman_filter(_f, _h, eye, eye).init(np.zeros(2), eye)
    with pytest.raises(ValueError, match="`r`"):
        ekf_update(belief, _h, BAD["eigenvalue -4"], np.zeros(2))
    with pytest.raises(ValueError, match="`r`"):
        availability_update(belief, _h, BAD["negative"], np.zeros(2), np.ones(2))


def test_checked_run_filter_names_the_first_non_finite_step():
    filt = extended_kalman_filter(_f, _h, 0.1 * np.eye(2), np.eye(2))
    b0 = filt.init(np.zeros(2), np.eye(2))
    us = np.zeros((6, 2))
    us[3, 0] = np.nan  # the input of step 3 is corrupt
    zs = np.zeros((6, 2))
    hist = run_filter(filt, b0, us, zs)  # unchecked: NaN from step 3 on, no error
    assert np.isfinite(hist.means[:3]).all() and np.isnan(hist.means[3:, 0]).all()
    with pytest.raises(checkify.JaxRuntimeError, match="non-finite belief after step 3"):
        run_filter(filt, b0, us, zs, checked=True)
    clean = run_filter(filt, b0, np.zeros((6, 2)), zs, checked=True)
    np.testing.assert_array_equal(clean.means, run_filter(filt, b0, np.zeros((6, 2)), zs).means)
    # under an outer jit: checkify that function and throw its error
    fn = checkify.checkify(jax.jit(lambda u: run_filter(filt, b0, u, zs, checked=True).means))
    err, _ = fn(us)
    with pytest.raises(checkify.JaxRuntimeError, match="after step 3"):
        err.throw()


def test_resample_never_silently_picks_particle_zero():
    key = jax.random.PRNGKey(0)
    for lw in ([0.0, np.nan, 0.0], [-np.inf, -np.inf, -np.inf], [0.0, np.inf, 0.0]):
        with pytest.raises(ValueError, match="`log_weights`"):
            resample(key, jnp.asarray(lw))
        idx = jax.jit(resample)(key, jnp.asarray(lw))  # inside jit: the sentinel
        assert (np.asarray(idx) == INVALID_INDEX).all()
    # zero-weight particles (-inf) are fine and never drawn
    idx = resample(key, jnp.asarray([-np.inf, 0.0, -np.inf, 0.0]))
    assert set(np.asarray(idx).tolist()) <= {1, 3}


def test_particle_filter_rejects_bad_weights_and_checked_mode_names_the_step():
    def propagate(key, x, u):
        return x + u + 0.1 * jax.random.normal(key, x.shape)

    def log_likelihood(x, z):  # z = nan marks a corrupt measurement
        return -0.5 * jnp.sum((x - z) ** 2)

    pf = particle_filter(propagate, log_likelihood)
    with pytest.raises(ValueError, match="`log_weights`"):
        pf.init(jnp.zeros((4, 1)), jnp.asarray([0.0, np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="`log_weights`"):
        pf.init(jnp.zeros((4, 1)), jnp.full((4,), -jnp.inf))
    b0 = pf.init(jnp.zeros((64, 1)))
    us, zs = jnp.zeros((5, 1)), jnp.zeros((5, 1)).at[2].set(jnp.nan)
    key = jax.random.PRNGKey(1)
    with pytest.raises(checkify.JaxRuntimeError, match="particle belief after step 2"):
        run_particle_filter(pf, b0, us, zs, key, checked=True)
    ok = run_particle_filter(pf, b0, us, jnp.zeros((5, 1)), key, checked=True)
    ref = run_particle_filter(pf, b0, us, jnp.zeros((5, 1)), key)
    np.testing.assert_array_equal(ok[1], ref[1])
