import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from perceptjax.core.rotations import quat_from_rotation_matrix, so3_exp
from perceptjax.observability import (
    empirical_observability_gramian,
    local_observability_gramian,
    observability_measure,
    taylor_observability_gramian,
)
from perceptjax.observability.gramians import min_eigenvalue
from perceptjax.systems import quadrotor_imu_gps as quad

A = np.array([[0.0, 1.0, 0.0], [-2.0, -0.5, 0.3], [0.0, 0.0, -0.2]])
C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
DT, T = 0.01, 301


def f(x, u):
    return jnp.asarray(A) @ x + u


def h(x, u):
    return jnp.asarray(C) @ x


def closed_form_gramian():
    ts = DT * np.arange(T)
    k = np.stack([C @ scipy.linalg.expm(A * t) for t in ts])
    return np.trapezoid(np.einsum("tpi,tpj->tij", k, k), ts, axis=0)


def test_local_gramian_lti_closed_form():
    w = local_observability_gramian(f, h, jnp.ones(3), jnp.zeros((T, 3)), DT)
    chex.assert_shape(w, (3, 3))
    np.testing.assert_allclose(w, closed_form_gramian(), rtol=1e-6, atol=1e-9)


def test_empirical_gramian():
    us = jnp.zeros((T, 3))
    emp = empirical_observability_gramian(f, h, jnp.ones(3), us, DT, eps=1e-3)
    loc = local_observability_gramian(f, h, jnp.ones(3), us, DT)
    np.testing.assert_allclose(emp, loc, rtol=1e-8, atol=1e-10)  # linear: exact for any ε
    inst = empirical_observability_gramian(f, h, jnp.ones(3), us, DT, eps=1e-3, propagate=False)
    # without propagation the state absent from h (index 1) has a zero column
    np.testing.assert_allclose(inst[1], 0.0, atol=1e-12)
    assert loc[1, 1] > 1e-3


def test_taylor_gramian_lti_reduces_to_expm():
    xs, us = jnp.ones((T, 3)), jnp.zeros((T, 3))
    w = taylor_observability_gramian(f, h, xs, us, DT, horizon=0.1, order=6)
    k = C @ scipy.linalg.expm(A * 0.1)
    np.testing.assert_allclose(w, (T - 1) * DT * k.T @ k, rtol=1e-7, atol=1e-9)
    sub = taylor_observability_gramian(f, h, xs, us, DT, 0.1, 6, indices=(0, 2))
    np.testing.assert_allclose(sub, np.asarray(w)[np.ix_([0, 2], [0, 2])], rtol=1e-12)
    with pytest.raises(ValueError, match="same number"):
        taylor_observability_gramian(f, h, xs, us[:-1], DT)


def test_measure_matches_numpy_and_gradient(rng):
    m = rng.normal(size=(5, 5))
    w = jnp.asarray(m @ m.T)
    # eigenvalues are accurate to ~eps·‖W‖ in absolute terms, whatever the conditioning of
    # the random W (the session rng's draw depends on the test order)
    np.testing.assert_allclose(
        observability_measure(w),
        np.linalg.svd(np.asarray(w), compute_uv=False).min(),
        rtol=1e-10,
        atol=1e-13 * float(np.linalg.norm(np.asarray(w), 2)),
    )
    np.testing.assert_allclose(
        observability_measure(w, indices=[0, 2]), np.linalg.eigvalsh(np.asarray(w)[:3:2, :3:2])[0]
    )
    d = jnp.asarray(rng.normal(size=(5, 5)))
    d = d + d.T
    g = jax.grad(min_eigenvalue)(w)
    eps = 1e-6
    fd = (min_eigenvalue(w + eps * d) - min_eigenvalue(w - eps * d)) / (2 * eps)
    np.testing.assert_allclose(jnp.sum(g * d), fd, rtol=1e-6)
    with pytest.raises(ValueError, match="kind"):
        observability_measure(w, kind="bogus")
    with pytest.raises(ValueError, match="indices"):
        observability_measure(w, indices=[0, 7])


def quad_trajectory(rot_fn, n=201, dt=0.05):
    """States and IMU inputs of a vehicle at the origin with attitude R(t) (kinematics from
    finite differences are not needed: the measure depends on R(t) and ω(t) only)."""
    ts = dt * np.arange(n)
    rs, ws = zip(*[rot_fn(t) for t in ts], strict=True)
    qs = jnp.stack([quat_from_rotation_matrix(jnp.asarray(r)) for r in rs])
    z3 = jnp.zeros((n, 3))
    p_ip = jnp.full((n, 3), 0.1)
    xs = jnp.concatenate([z3, z3, qs, z3, z3, p_ip], axis=1)
    us = jnp.concatenate([jnp.tile(jnp.asarray([0.0, 0.0, 9.81]), (n, 1)), jnp.stack(ws)], 1)
    return xs, us, dt


@jax.jit
def _quad_gramian(xs, us):
    return taylor_observability_gramian(
        quad.dynamics, quad.gps_measurement, xs, us, 0.05, 0.1, 3, quad.retract, quad.ERROR_DIM
    )


def measures(xs, us, dt):
    assert dt == 0.05
    w = _quad_gramian(xs, us)
    lam_max = float(jnp.linalg.eigvalsh(w)[-1])
    s1 = float(observability_measure(w, quad.error_indices(("p", "p_ip"))))
    s2 = float(observability_measure(w, quad.error_indices(("p", "b_a"))))
    return s1 / lam_max, s2 / lam_max


def test_hover_and_yaw_unobservable_tilt_observable():
    hover = quad_trajectory(lambda t: (np.eye(3), jnp.zeros(3)))
    s1, s2 = measures(*hover)
    assert s1 < 1e-9 and s2 < 1e-9
    yaw = quad_trajectory(
        lambda t: (np.asarray(so3_exp(jnp.asarray([0, 0, 0.5 * t]))), jnp.asarray([0.0, 0.0, 0.5]))
    )
    assert measures(*yaw)[0] < 1e-9

    def tilt_yaw(t):
        w = jnp.asarray([0.4 * np.cos(t), 0.4 * np.sin(0.7 * t), 0.5])
        return np.asarray(
            so3_exp(jnp.asarray([0.3 * np.sin(t), 0.3 * np.cos(0.7 * t), 0.5 * t]))
        ), w

    s1, s2 = measures(*quad_trajectory(tilt_yaw))
    assert s1 > 1e-6 and s2 > 1e-9


def test_gramians_jit_and_vmap_over_initial_states():
    x0s = jnp.asarray(np.random.default_rng(2).normal(size=(4, 3)))
    us = jnp.zeros((T, 3))
    batched = jax.jit(jax.vmap(lambda x0: local_observability_gramian(f, h, x0, us, DT)))
    w = batched(x0s)
    chex.assert_shape(w, (4, 3, 3))
    np.testing.assert_allclose(w, np.broadcast_to(closed_form_gramian(), (4, 3, 3)), rtol=1e-6)
    meas = jax.vmap(lambda m: observability_measure(m, kind="min_eigenvalue"))(w)
    chex.assert_shape(meas, (4,))
    np.testing.assert_allclose(meas, np.linalg.eigvalsh(closed_form_gramian())[0], rtol=1e-6)
