import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.core.rotations import quat_normalize
from perceptjax.systems import quadrotor_imu_gps as quad


@pytest.fixture(scope="module")
def state():
    r = np.random.default_rng(3)
    q = quat_normalize(jnp.asarray(r.normal(size=4)))
    return quad.pack(
        jnp.asarray(r.normal(size=3)),
        jnp.asarray(r.normal(size=3)),
        q,
        jnp.asarray(0.01 * r.normal(size=3)),
        jnp.asarray(0.1 * r.normal(size=3)),
        jnp.asarray([0.1, -0.05, 0.2]),
    )


U = jnp.asarray([0.3, -0.2, 9.9, 0.4, -0.3, 0.2])


def test_retract_error_round_trip(state, rng):
    dx = jnp.asarray(0.1 * rng.normal(size=18))
    x2 = jax.jit(quad.retract)(state, dx)
    chex.assert_shape(x2, (19,))
    np.testing.assert_allclose(quad.error_between(x2, state), dx, atol=1e-10)
    np.testing.assert_allclose(quad.error_between(state, state), np.zeros(18), atol=1e-12)


def test_gps_jacobian_matches_autodiff(state):
    h_auto = jax.jacfwd(lambda dx: quad.gps_measurement(quad.retract(state, dx)))(jnp.zeros(18))
    np.testing.assert_allclose(quad.gps_jacobian(state), h_auto, atol=1e-10)


def test_error_state_jacobian_matches_linearised_dynamics(state):
    """F of the error-state model equals d/dδx of (x̂ ⊞ δx)' expressed in the error state."""
    f, g = quad.error_state_jacobians(state, U)
    chex.assert_shape((f, g), ((18, 18), (18, 12)))
    dt = 1e-4

    def err_next(dx):
        x = quad.retract(state, dx)
        x_next = quad.strapdown_step(x, U, U, dt)
        x_hat_next = quad.strapdown_step(state, U, U, dt)
        return quad.error_between(x_next, x_hat_next)

    phi = jax.jacfwd(err_next)(jnp.zeros(18))
    np.testing.assert_allclose((phi - np.eye(18)) / dt, f, atol=2e-3)


def test_dynamics_keep_unit_quaternion_and_constant_calibration(state):
    xd = quad.dynamics(state, U)
    np.testing.assert_allclose(jnp.dot(xd[6:10], state[6:10]), 0.0, atol=1e-12)
    np.testing.assert_allclose(xd[10:], np.zeros(9))


def test_synthesize_measurements_shapes_and_mask():
    xs = jnp.tile(
        quad.pack(
            jnp.zeros(3),
            jnp.zeros(3),
            jnp.array([1.0, 0, 0, 0]),
            jnp.zeros(3),
            jnp.zeros(3),
            jnp.zeros(3),
        ),
        (25, 1),
    )
    us = jnp.zeros((25, 6))
    data = jax.jit(quad.synthesize_measurements)(jax.random.PRNGKey(0), xs, us)
    chex.assert_shape((data.imu, data.gps, data.gps_mask), ((25, 6), (25, 3), (25,)))
    np.testing.assert_array_equal(np.flatnonzero(data.gps_mask), [10, 20])


def test_error_indices():
    assert quad.error_indices(("p", "p_ip")) == (0, 1, 2, 15, 16, 17)
    with pytest.raises(ValueError, match="names"):
        quad.error_indices("lever_arm")


def test_bad_shapes_name_the_argument():
    with pytest.raises(ValueError, match="`x`"):
        quad.dynamics(jnp.zeros(18), U)
    with pytest.raises(ValueError, match="`u`"):
        quad.dynamics(jnp.zeros(19), jnp.zeros(5))
    with pytest.raises(ValueError, match="dx"):
        quad.retract(jnp.zeros(19), jnp.zeros(19))
