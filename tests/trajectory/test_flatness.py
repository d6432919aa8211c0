import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.core.rotations import quat_from_rotation_matrix
from perceptjax.systems import quadrotor_imu_gps as quad
from perceptjax.trajectory import flat_state, imu_readings, roll_pitch


def pos(t):
    return jnp.stack([2.0 * jnp.sin(0.5 * t), 1.5 * jnp.sin(0.7 * t), 0.5 * jnp.sin(0.3 * t)])


def yaw(t):
    return 0.3 * jnp.sin(0.4 * t) + 0.2 * t


def derivs(fn, t, n):
    out, g = [], fn
    for _ in range(n):
        out.append(g(t))
        g = jax.jacfwd(g)
    return jnp.stack(out)


@jax.jit
def state_at(t):
    return flat_state(derivs(pos, t, 5), derivs(yaw, t, 3))


def test_attitude_and_thrust():
    fs = state_at(1.3)
    chex.assert_shape(fs.rotation, (3, 3))
    r = np.asarray(fs.rotation)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) > 0
    t_vec = np.asarray(fs.acceleration) + np.array([0, 0, quad.GRAVITY])
    np.testing.assert_allclose(float(fs.thrust), np.linalg.norm(t_vec), rtol=1e-12)
    np.testing.assert_allclose(r[:, 2], t_vec / np.linalg.norm(t_vec), atol=1e-12)
    # the heading x_C = [cos ψ, sin ψ, 0] lies in the x_B-z_B plane (y_B ⊥ x_C)
    psi = float(yaw(1.3))
    assert abs(r[:, 1] @ np.array([np.cos(psi), np.sin(psi), 0.0])) < 1e-12


def test_body_rates_and_acceleration_match_finite_differences():
    t, h = 2.1, 1e-5
    fs, fp, fm = state_at(t), state_at(t + h), state_at(t - h)
    r_dot = (np.asarray(fp.rotation) - np.asarray(fm.rotation)) / (2 * h)
    w_skew = np.asarray(fs.rotation).T @ r_dot  # Ṙ = R [ω]x
    w_fd = np.array([w_skew[2, 1], w_skew[0, 2], w_skew[1, 0]])
    np.testing.assert_allclose(fs.omega, w_fd, atol=1e-6)
    wd_fd = (np.asarray(fp.omega) - np.asarray(fm.omega)) / (2 * h)
    np.testing.assert_allclose(fs.omega_dot, wd_fd, atol=1e-6)


def test_yaw_only_rotation_has_closed_form_rates():
    # hovering and yawing at rate 0.7 rad/s with yaw acceleration 0.2: ω = [0, 0, ψ̇]
    p = jnp.zeros((5, 3))
    fs = flat_state(p, jnp.array([0.4, 0.7, 0.2]))
    np.testing.assert_allclose(fs.omega, [0.0, 0.0, 0.7], atol=1e-12)
    np.testing.assert_allclose(fs.omega_dot, [0.0, 0.0, 0.2], atol=1e-12)
    np.testing.assert_allclose(fs.thrust, quad.GRAVITY, rtol=1e-12)


def test_roll_pitch_round_trip():
    phi, theta, psi = 0.3, -0.2, 1.1

    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    def rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    r = rz(psi) @ rx(phi) @ ry(theta)
    out = roll_pitch(jnp.asarray(r))
    np.testing.assert_allclose(out, (phi, theta), atol=1e-12)


def test_strapdown_of_flat_imu_readings_tracks_the_flat_trajectory():
    """Integrating the IMU readings a flat trajectory implies (1 kHz, 30 s) stays within
    1 mm of the flat position: flatness and the dynamics (Eq. 2.8) agree."""
    dt, n = 1e-3, 30_000
    ts = jnp.arange(n + 1) * dt
    states = jax.jit(jax.vmap(state_at))(ts)
    b_a, b_w = jnp.array([0.1, -0.05, 0.02]), jnp.array([0.01, 0.0, -0.02])
    us = jax.vmap(lambda s: imu_readings(s, b_a, b_w))(states)
    chex.assert_shape(us, (n + 1, 6))
    q0 = quat_from_rotation_matrix(states.rotation[0])
    x0 = quad.pack(states.position[0], states.velocity[0], q0, b_w, b_a, jnp.zeros(3))

    @jax.jit
    def integrate(x0, us):
        def step(x, u01):
            x = quad.strapdown_step(x, u01[0], u01[1], dt)
            return x, x[:3]

        return jax.lax.scan(step, x0, jnp.stack([us[:-1], us[1:]], 1))[1]

    p = integrate(x0, us)
    err = np.max(np.linalg.norm(np.asarray(p) - np.asarray(states.position[1:]), axis=1))
    assert err < 1e-3, err


def test_bad_shapes():
    with pytest.raises(ValueError, match="pos_derivs"):
        flat_state(jnp.zeros((4, 3)), jnp.zeros(3))
    with pytest.raises(ValueError, match="yaw_derivs"):
        flat_state(jnp.zeros((5, 3)), jnp.zeros(2))
