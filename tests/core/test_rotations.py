import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.core.rotations import (
    quat_exp,
    quat_from_rotation_matrix,
    quat_multiply,
    quat_to_rotation_matrix,
    so3_exp,
    so3_log,
)


@pytest.mark.parametrize("angle", [0.0, 1e-6, 1e-3, 0.7, 3.0])
def test_log_exp_round_trip_and_finite_jacobian(angle):
    v = jnp.asarray([0.48, -0.6, 0.64]) * angle
    np.testing.assert_allclose(so3_log(so3_exp(v)), v, atol=1e-12)
    jac = jax.jacfwd(lambda w: so3_log(so3_exp(w)))(v)
    np.testing.assert_allclose(jac, np.eye(3), atol=1e-7)


def test_quaternion_matches_rotation_matrix(rng):
    for _ in range(5):
        v = jnp.asarray(rng.normal(size=3))
        r = quat_to_rotation_matrix(quat_exp(v))
        np.testing.assert_allclose(r, so3_exp(v), atol=1e-12)
        q = quat_from_rotation_matrix(r)
        np.testing.assert_allclose(quat_to_rotation_matrix(q), r, atol=1e-12)
    a, b = jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=3))
    np.testing.assert_allclose(
        quat_to_rotation_matrix(quat_multiply(quat_exp(a), quat_exp(b))),
        so3_exp(a) @ so3_exp(b),
        atol=1e-12,
    )
