"""EKF update with measurement availability δ (Eq. 3.5c) and sequential fusion."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.core.belief import GaussianBelief
from perceptjax.estimation import availability_update, ekf_update, sequential_update

H = np.array([[1.0, 0.0, 0.5, 0.0], [0.0, 1.0, 0.0, 0.0], [0.2, 0.0, 0.0, 1.0]])
R = np.diag([0.1, 0.2, 0.3])


def h(x):
    return jnp.asarray(H) @ x + 0.05 * jnp.sin(x[:3])


@pytest.fixture(scope="module")
def prior():
    a = np.random.default_rng(0).normal(size=(4, 4))
    return GaussianBelief(jnp.asarray([0.3, -0.2, 1.0, 0.5]), jnp.asarray(a @ a.T + np.eye(4)))


Z = jnp.asarray([0.9, -0.1, 0.7])


def test_all_available_equals_the_ekf(prior):
    out = jax.jit(lambda b: availability_update(b, h, R, Z, jnp.ones(3)))(prior)
    ref = ekf_update(prior, h, jnp.asarray(R), Z)
    np.testing.assert_allclose(out.mean, ref.mean, atol=1e-12)
    np.testing.assert_allclose(out.cov, ref.cov, atol=1e-12)


def test_unavailable_rows_are_ignored(prior):
    none = availability_update(prior, h, R, Z, jnp.zeros(3))
    np.testing.assert_allclose(none.mean, prior.mean, atol=1e-14)
    np.testing.assert_allclose(none.cov, prior.cov, atol=1e-14)
    part = availability_update(prior, h, R, Z, jnp.asarray([1.0, 0.0, 1.0]))
    ref = ekf_update(prior, lambda x: h(x)[jnp.asarray([0, 2])], jnp.asarray(R[[0, 2]][:, [0, 2]]),
                     Z[jnp.asarray([0, 2])])  # fmt: skip
    np.testing.assert_allclose(part.mean, ref.mean, atol=1e-12)
    np.testing.assert_allclose(part.cov, ref.cov, atol=1e-12)


def test_fractional_availability_inflates_the_noise(prior):
    d = jnp.asarray([0.3, 0.9, 0.6])
    out = availability_update(prior, h, R, Z, d)
    inflated = np.diag(1.0 / np.asarray(d)) @ R @ np.diag(1.0 / np.asarray(d))
    ref = ekf_update(prior, h, jnp.asarray(inflated), Z)
    np.testing.assert_allclose(out.mean, ref.mean, atol=1e-10)
    np.testing.assert_allclose(out.cov, ref.cov, atol=1e-10)
    assert np.all(np.linalg.eigvalsh(np.asarray(out.cov)) > 0)
    # less available -> less information: the covariance shrinks less
    full = availability_update(prior, h, R, Z, jnp.ones(3))
    assert np.trace(np.asarray(out.cov)) > np.trace(np.asarray(full.cov))


def test_state_dependent_noise_and_sequential_fusion(prior):
    def r_of(x):  # variance quartic in a distance, as for depth sensors
        d2 = 1.0 + jnp.sum(x[:2] ** 2)
        return jnp.diag(jnp.full(3, (0.02 * d2) ** 2))

    lin = lambda x: jnp.asarray(H) @ x  # noqa: E731
    joint = availability_update(prior, lin, r_of, Z, jnp.asarray([1.0, 0.0, 1.0]))
    rows = [jnp.asarray([0]), jnp.asarray([1]), jnp.asarray([2])]
    r0 = r_of(prior.mean)
    seq = sequential_update(
        prior,
        [(lambda x, i=i: lin(x)[i], r0[i][:, i], Z[i], d)
         for i, d in zip(rows, ([1.0], [0.0], [1.0]), strict=True)],
    )  # fmt: skip
    np.testing.assert_allclose(seq.mean, joint.mean, atol=1e-10)
    np.testing.assert_allclose(seq.cov, joint.cov, atol=1e-10)


def test_bad_shapes_name_the_argument(prior):
    with pytest.raises(ValueError, match="delta"):
        availability_update(prior, h, R, Z, jnp.ones(2))
    with pytest.raises(ValueError, match="`r`"):
        availability_update(prior, h, np.eye(2), Z, jnp.ones(3))
    with pytest.raises(ValueError, match="`z`"):
        availability_update(prior, h, R, jnp.ones(4), jnp.ones(3))
