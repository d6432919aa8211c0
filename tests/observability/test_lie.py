import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.core.rotations import quat_normalize, quat_to_rotation_matrix, skew
from perceptjax.observability import (
    lie_derivatives,
    observability_matrix,
    observability_rank,
    simulate,
    taylor_sensitivity,
)
from perceptjax.systems import quadrotor_imu_gps as quad

A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -2.0, -3.0]])
B = np.array([[0.0], [0.0], [1.0]])
C = np.array([[1.0, 0.0, 0.0]])


def lti(a, b, c):
    return (lambda x, u: jnp.asarray(a) @ x + jnp.asarray(b) @ u), (lambda x, u: jnp.asarray(c) @ x)


class TestLTI:
    def test_matrix_is_c_ca_ca2(self, variant):
        f, h = lti(A, B, C)
        fn = variant(lambda x, u: observability_matrix(f, h, x, u, 3))
        o = fn(jnp.ones(3), jnp.ones(1))
        chex.assert_shape(o, (4, 3))
        expected = np.vstack([C @ np.linalg.matrix_power(A, i) for i in range(4)])
        np.testing.assert_allclose(o, expected, atol=1e-12)
        assert int(observability_rank(f, h, jnp.ones(3), jnp.ones(1), 2)) == 3

    def test_unobservable_is_rank_deficient(self):
        # the third state is decoupled from the output
        a = np.diag([-1.0, -2.0, -3.0])
        a[0, 1] = 1.0
        c = np.array([[1.0, 0.0, 0.0]])
        f, h = lti(a, np.zeros((3, 1)), c)
        assert int(observability_rank(f, h, jnp.ones(3), jnp.zeros(1), 4)) == 2

    def test_vmap_over_states(self):
        f, h = lti(A, B, C)
        xs = jnp.asarray(np.random.default_rng(1).normal(size=(5, 3)))
        o = jax.vmap(lambda x: observability_matrix(f, h, x, jnp.zeros(1), 2))(xs)
        chex.assert_shape(o, (5, 3, 3))

    def test_bad_input(self):
        f, h = lti(A, B, C)
        with pytest.raises(ValueError, match="order"):
            lie_derivatives(f, h, -1)
        with pytest.raises(ValueError, match="`x`"):
            observability_matrix(f, h, jnp.ones((3, 1)), jnp.ones(1), 2)
        with pytest.raises(ValueError, match="error_dim"):
            observability_matrix(f, h, jnp.ones(3), jnp.ones(1), 2, retract=lambda x, d: x + d)


def random_quad_state(rng):
    q = quat_normalize(jnp.asarray(rng.normal(size=4)))
    return quad.pack(
        jnp.asarray(rng.normal(size=3)),
        jnp.asarray(rng.normal(size=3)),
        q,
        jnp.asarray(0.1 * rng.normal(size=3)),
        jnp.asarray(0.1 * rng.normal(size=3)),
        jnp.asarray(0.3 * rng.normal(size=3)),
    )


def closed_form_lie(x, u):
    s = quad.unpack(x)
    r = quat_to_rotation_matrix(s.q)
    a = u[:3] - s.b_a
    w = skew(u[3:] - s.b_omega)
    g = jnp.asarray([0.0, 0.0, 9.81])
    return jnp.stack(
        [
            s.p + r @ s.p_ip,
            s.v + r @ w @ s.p_ip,
            r @ a - g + r @ w @ w @ s.p_ip,
            r @ w @ a + r @ w @ w @ w @ s.p_ip,
        ]
    )


def test_quadrotor_lie_derivatives_match_closed_form(rng):
    derivs = lie_derivatives(quad.dynamics, quad.gps_measurement, 3)
    stacked = jax.jit(jax.vmap(lambda x, u: jnp.stack([d(x, u) for d in derivs])))
    xs = jnp.stack([random_quad_state(rng) for _ in range(100)])
    us = jnp.asarray(rng.normal(size=(100, 6)))
    got, ref = stacked(xs, us), jax.vmap(closed_form_lie)(xs, us)
    rel = np.abs(got - ref) / (np.abs(ref) + 1e-12 * np.abs(ref).max())
    assert rel.max() < 1e-9


def test_quadrotor_jacobian_blocks(rng):
    x, u = random_quad_state(rng), jnp.asarray(rng.normal(size=6))
    o = jax.jit(
        lambda x, u: observability_matrix(
            quad.dynamics, quad.gps_measurement, x, u, 3, quad.retract, quad.ERROR_DIM
        )
    )(x, u).reshape(4, 3, 18)
    s = quad.unpack(x)
    r = quat_to_rotation_matrix(s.q)
    w = skew(u[3:] - s.b_omega)
    np.testing.assert_allclose(o[0][:, 0:3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(o[1:, :, 0:3], 0.0, atol=1e-12)
    for i in range(4):
        np.testing.assert_allclose(o[i][:, 15:18], r @ np.linalg.matrix_power(w, i), atol=1e-10)
    np.testing.assert_allclose(o[2][:, 12:15], -r, atol=1e-10)
    np.testing.assert_allclose(o[3][:, 12:15], -r @ w, atol=1e-10)


def test_taylor_sensitivity_error_slope(rng):
    """Eq. 2.1 error vs exact sensitivity (frozen u) falls with slope n+1 (acceptance 2)."""
    x, u = random_quad_state(rng), jnp.asarray(rng.normal(size=6))
    order = 3

    @jax.jit
    def error(dt):
        def out(dx):
            xs = simulate(
                quad.dynamics,
                quad.retract(x, dx),
                jnp.tile(u, (2, 1)),
                dt,
                200,
                quad.normalize_state,
            )
            return quad.gps_measurement(xs[-1])

        exact = jax.jacfwd(out)(jnp.zeros(18))
        k = taylor_sensitivity(
            quad.dynamics, quad.gps_measurement, x, u, dt, order, quad.retract, quad.ERROR_DIM
        )
        return jnp.max(jnp.abs(k - exact))

    dts = np.array([0.05, 0.1, 0.2, 0.3])
    errs = [float(error(jnp.asarray(dt))) for dt in dts]
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert abs(slope - (order + 1)) < 0.3, (slope, errs)


def test_taylor_sensitivity_indices_are_columns(rng):
    x, u = random_quad_state(rng), jnp.asarray(rng.normal(size=6))
    idx = (0, 1, 2, 15, 16, 17)

    @jax.jit
    def both(x, u):
        args = (quad.dynamics, quad.gps_measurement, x, u, 0.1, 3, quad.retract, 18)
        return taylor_sensitivity(*args), taylor_sensitivity(*args, indices=idx)

    full, sub = both(x, u)
    np.testing.assert_allclose(sub, full[:, list(idx)], atol=1e-12)
    with pytest.raises(ValueError, match="indices"):
        taylor_sensitivity(
            quad.dynamics, quad.gps_measurement, x, u, 0.1, 3, quad.retract, 18, indices=(0, 18)
        )
