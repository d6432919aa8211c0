"""Quadrotor with an IMU and a GPS antenna on a lever arm (dissertation ch. 2, §3).

State (Eq. 2.7), n = 19::

    x = [p (3), v (3), q (4), b_ω (3), b_a (3), p_ip (3)]

``p, v``: IMU position/velocity in the world (z up); ``q``: Hamilton unit quaternion,
scalar first, with ``R = R(q)`` mapping IMU to world (``C(q) = Rᵀ``); ``b_ω, b_a``: gyro
and accelerometer biases; ``p_ip``: GPS antenna position in the IMU frame.

Input ``u = [a_m (3), ω_m (3)]`` (IMU readings). Dynamics (Eq. 2.8), noise-free::

    ṗ = v,  v̇ = R (a_m − b_a) − g,  q̇ = ½ q ⊗ [0, ω_m − b_ω],  ḃ_ω = ḃ_a = ṗ_ip = 0

GPS (spec §3.4): ``z = p + R p_ip`` [3].

Error state (spec §3.3), N = 18: ``δx = [δp, δv, δθ, δb_ω, δb_a, δp_ip]`` with
``R = R̂ Exp(δθ)`` and additive vector parts.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from perceptjax.core.checks import check_shape
from perceptjax.core.rotations import (
    quat_exp,
    quat_multiply,
    quat_normalize,
    quat_to_rotation_matrix,
    skew,
    so3_log,
)

STATE_DIM = 19
ERROR_DIM = 18
INPUT_DIM = 6
MEAS_DIM = 3
GRAVITY = 9.81

# Error-state index blocks.
P = slice(0, 3)
V = slice(3, 6)
THETA = slice(6, 9)
B_OMEGA = slice(9, 12)
B_ACC = slice(12, 15)
P_IP = slice(15, 18)

#: Error-state index sets by name, for observability sub-blocks and covariance blocks.
ERROR_INDICES = {
    "p": (0, 1, 2),
    "v": (3, 4, 5),
    "theta": (6, 7, 8),
    "b_omega": (9, 10, 11),
    "b_a": (12, 13, 14),
    "p_ip": (15, 16, 17),
}


def error_indices(names) -> tuple[int, ...]:
    """Error-state indices of the named blocks, e.g. ``("p", "p_ip")`` -> 6 indices."""
    if isinstance(names, str):
        names = (names,)
    out = []
    for name in names:
        if name not in ERROR_INDICES:
            raise ValueError(
                f"`names` entries must be among {sorted(ERROR_INDICES)}; got {name!r}."
            )
        out.extend(ERROR_INDICES[name])
    return tuple(out)


class QuadState(NamedTuple):
    """Named view of a [19] state."""

    p: jax.Array
    v: jax.Array
    q: jax.Array
    b_omega: jax.Array
    b_a: jax.Array
    p_ip: jax.Array


def unpack(x: jax.Array) -> QuadState:
    """[19] -> :class:`QuadState`."""
    return QuadState(x[0:3], x[3:6], x[6:10], x[10:13], x[13:16], x[16:19])


def pack(p, v, q, b_omega, b_a, p_ip) -> jax.Array:
    """Components -> [19] state."""
    return jnp.concatenate([p, v, q, b_omega, b_a, p_ip])


def gravity(dtype=jnp.float32) -> jax.Array:
    """[3] gravity vector g = [0, 0, 9.81] (world z up); v̇ contains −g."""
    return jnp.asarray([0.0, 0.0, GRAVITY], dtype=dtype)


def dynamics(x: jax.Array, u: jax.Array) -> jax.Array:
    """Continuous-time noise-free dynamics (Eq. 2.8): ``(x [19], u [6]) -> ẋ [19]``."""
    check_shape("x", x, (STATE_DIM,))
    check_shape("u", u, (INPUT_DIM,))
    s = unpack(x)
    a_m, w_m = u[:3], u[3:]
    r = quat_to_rotation_matrix(s.q)
    v_dot = r @ (a_m - s.b_a) - gravity(x.dtype)
    omega = w_m - s.b_omega
    q_dot = 0.5 * quat_multiply(s.q, jnp.concatenate([jnp.zeros((1,), x.dtype), omega]))
    z3 = jnp.zeros((3,), x.dtype)
    return jnp.concatenate([s.v, v_dot, q_dot, z3, z3, z3])


def gps_measurement(x: jax.Array, u: jax.Array | None = None) -> jax.Array:
    """GPS model ``z = p + R p_ip`` [3] (the input is unused)."""
    del u
    check_shape("x", x, (STATE_DIM,))
    s = unpack(x)
    return s.p + quat_to_rotation_matrix(s.q) @ s.p_ip


def retract(x: jax.Array, dx: jax.Array) -> jax.Array:
    """``x ⊞ δx``: additive vector parts, ``q ⊗ Exp(δθ)`` for the attitude."""
    check_shape("x", x, (STATE_DIM,))
    check_shape("dx", dx, (ERROR_DIM,))
    s = unpack(x)
    q = quat_normalize(quat_multiply(s.q, quat_exp(dx[THETA])))
    return pack(
        s.p + dx[P],
        s.v + dx[V],
        q,
        s.b_omega + dx[B_OMEGA],
        s.b_a + dx[B_ACC],
        s.p_ip + dx[P_IP],
    )


def error_between(x: jax.Array, x_hat: jax.Array) -> jax.Array:
    """``x ⊟ x̂`` [18]: the error state with ``R = R̂ Exp(δθ)``."""
    s, e = unpack(x), unpack(x_hat)
    r, r_hat = quat_to_rotation_matrix(s.q), quat_to_rotation_matrix(e.q)
    return jnp.concatenate(
        [
            s.p - e.p,
            s.v - e.v,
            so3_log(r_hat.T @ r),
            s.b_omega - e.b_omega,
            s.b_a - e.b_a,
            s.p_ip - e.p_ip,
        ]
    )


def normalize_state(x: jax.Array) -> jax.Array:
    """Re-normalises the quaternion part of a [19] state."""
    return x.at[6:10].set(quat_normalize(x[6:10]))


def error_state_jacobians(x_hat: jax.Array, u: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Continuous error-state model ``δẋ = F δx + G n`` (spec §3.3).

    Noise ``n = [n_a, n_ω, n_bω, n_ba]`` [12].

    Returns:
      F: [18, 18], G: [18, 12].
    """
    s = unpack(x_hat)
    r = quat_to_rotation_matrix(s.q)
    a_hat = u[:3] - s.b_a
    w_hat = u[3:] - s.b_omega
    eye = jnp.eye(3, dtype=x_hat.dtype)
    f = jnp.zeros((ERROR_DIM, ERROR_DIM), x_hat.dtype)
    f = f.at[P, V].set(eye)
    f = f.at[V, THETA].set(-r @ skew(a_hat))
    f = f.at[V, B_ACC].set(-r)
    f = f.at[THETA, THETA].set(-skew(w_hat))
    f = f.at[THETA, B_OMEGA].set(-eye)
    g = jnp.zeros((ERROR_DIM, 12), x_hat.dtype)
    g = g.at[V, 0:3].set(-r)
    g = g.at[THETA, 3:6].set(-eye)
    g = g.at[B_OMEGA, 6:9].set(eye)
    g = g.at[B_ACC, 9:12].set(eye)
    return f, g


def gps_jacobian(x_hat: jax.Array) -> jax.Array:
    """Error-state GPS Jacobian ``H = [I, 0, −R̂[p_ip]ₓ, 0, 0, R̂]`` [3, 18]."""
    s = unpack(x_hat)
    r = quat_to_rotation_matrix(s.q)
    h = jnp.zeros((MEAS_DIM, ERROR_DIM), x_hat.dtype)
    h = h.at[:, P].set(jnp.eye(3, dtype=x_hat.dtype))
    h = h.at[:, THETA].set(-r @ skew(s.p_ip))
    return h.at[:, P_IP].set(r)


def strapdown_step(x: jax.Array, u0: jax.Array, u1: jax.Array, dt: float) -> jax.Array:
    """One RK4 step of Eq. 2.8 over ``dt`` with inputs linearly interpolated u0 -> u1."""
    um = 0.5 * (u0 + u1)
    k1 = dynamics(x, u0)
    k2 = dynamics(x + 0.5 * dt * k1, um)
    k3 = dynamics(x + 0.5 * dt * k2, um)
    k4 = dynamics(x + dt * k3, u1)
    return normalize_state(x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))


class ImuGpsNoise(NamedTuple):
    """Noise parameters (spec §4.1 defaults).

    Attributes:
      accel_std, gyro_std: per-sample IMU white-noise std at the IMU rate.
      accel_bias_walk, gyro_bias_walk: bias random-walk densities used by the filter.
      gps_std: per-axis GPS noise std.
    """

    accel_std: float = 0.05
    gyro_std: float = 0.005
    accel_bias_walk: float = 1e-4
    gyro_bias_walk: float = 1e-5
    gps_std: float = 0.2


class SensorData(NamedTuple):
    """Simulated IMU-GPS measurements on the IMU grid.

    Attributes:
      imu: [T, 6] noisy IMU readings (with biases).
      gps: [T, 3] noisy GPS readings (valid where ``gps_mask``).
      gps_mask: [T] bool, True at GPS sample times.
    """

    imu: jax.Array
    gps: jax.Array
    gps_mask: jax.Array


def synthesize_measurements(
    key: jax.Array,
    xs_true: jax.Array,
    us_true: jax.Array,
    noise: ImuGpsNoise = ImuGpsNoise(),
    gps_every: int = 10,
) -> SensorData:
    """Adds white noise to exact IMU readings and generates GPS at every ``gps_every``-th
    IMU sample (the first sample excluded).

    Arguments:
      key: PRNG key.
      xs_true: [T, 19] true states; us_true: [T, 6] noise-free IMU readings (biases in).
    """
    check_shape("xs_true", xs_true, (None, STATE_DIM))
    check_shape("us_true", us_true, (xs_true.shape[0], INPUT_DIM))
    k_imu, k_gps = jax.random.split(key)
    n = xs_true.shape[0]
    std = jnp.asarray([noise.accel_std] * 3 + [noise.gyro_std] * 3, xs_true.dtype)
    imu = us_true + std[None, :] * jax.random.normal(k_imu, us_true.shape, xs_true.dtype)
    gps = jax.vmap(gps_measurement)(xs_true) + noise.gps_std * jax.random.normal(
        k_gps, (n, 3), xs_true.dtype
    )
    idx = jnp.arange(n)
    mask = (idx % gps_every == 0) & (idx > 0)
    return SensorData(imu, gps, mask)
