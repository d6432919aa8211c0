"""Quadrotor differential flatness (Mellinger & Kumar 2011; spec §3.7).

Flat outputs ``y = [x, y, z, ψ]``. From position derivatives (acceleration ``a``, jerk
``j``, snap ``s``) and yaw derivatives (ψ, ψ̇, ψ̈)::

    𝐭 = a + g e₃,  c = ‖𝐭‖,  z_B = 𝐭/c,  x_C = [cψ, sψ, 0],
    y_B = z_B × x_C / ‖z_B × x_C‖,  x_B = y_B × z_B,  R = [x_B y_B z_B]
    h_ω = (j − (z_B·j) z_B)/c,  ω_x = −h_ω·y_B,  ω_y = h_ω·x_B,
    ω_z = (ψ̇ (y_B·y_C) + ω_x (z_B·x_C)) / (x_B·x_C)

``ω̇`` is the exact time derivative of ``ω(a, j, ψ, ψ̇)``, obtained with one forward-mode
``jax.jvp`` along the tangent ``(j, s, ψ̇, ψ̈)``.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from perceptjax.core.checks import as_array, check_shape

GRAVITY = 9.81


class FlatState(NamedTuple):
    """Full state and inputs implied by the flat outputs at one time.

    Attributes:
      position, velocity, acceleration: [3] world-frame kinematics.
      rotation: [3, 3] body-to-world rotation R.
      thrust: [] mass-normalised collective thrust c (m/s²).
      omega: [3] body rates.
      omega_dot: [3] body angular acceleration.
    """

    position: jax.Array
    velocity: jax.Array
    acceleration: jax.Array
    rotation: jax.Array
    thrust: jax.Array
    omega: jax.Array
    omega_dot: jax.Array


def _attitude_and_rates(acc, jerk, psi, psi_dot):
    t = acc + jnp.asarray([0.0, 0.0, GRAVITY], acc.dtype)
    c = jnp.linalg.norm(t)
    z_b = t / c
    x_c = jnp.stack([jnp.cos(psi), jnp.sin(psi), jnp.zeros_like(psi)])
    y_c = jnp.stack([-jnp.sin(psi), jnp.cos(psi), jnp.zeros_like(psi)])
    y_b = jnp.cross(z_b, x_c)
    y_b = y_b / jnp.linalg.norm(y_b)
    x_b = jnp.cross(y_b, z_b)
    r = jnp.stack([x_b, y_b, z_b], axis=1)
    h_w = (jerk - jnp.dot(z_b, jerk) * z_b) / c
    w_x = -jnp.dot(h_w, y_b)
    w_y = jnp.dot(h_w, x_b)
    w_z = (psi_dot * jnp.dot(y_b, y_c) + w_x * jnp.dot(z_b, x_c)) / jnp.dot(x_b, x_c)
    return r, c, jnp.stack([w_x, w_y, w_z])


def flat_state(pos_derivs: jax.Array, yaw_derivs: jax.Array) -> FlatState:
    """Maps flat-output derivatives at one time to the quadrotor state and inputs.

    Arguments:
      pos_derivs: [5, 3] position and its derivatives 1..4 (v, a, jerk, snap).
      yaw_derivs: [3] ψ, ψ̇, ψ̈.

    Returns:
      :class:`FlatState` (vmap over time for a trajectory). Singular (non-finite) where
      the thrust ``a + g e₃`` vanishes (free fall) or is parallel to the heading ``x_C``.
    """
    pos_derivs = as_array("pos_derivs", pos_derivs)
    yaw_derivs = as_array("yaw_derivs", yaw_derivs)
    check_shape("pos_derivs", pos_derivs, (5, 3))
    check_shape("yaw_derivs", yaw_derivs, (3,))
    p, v, a, j, s = pos_derivs
    psi, psi_d, psi_dd = yaw_derivs
    (r, c, w), (_, _, w_dot) = jax.jvp(
        _attitude_and_rates, (a, j, psi, psi_d), (j, s, psi_d, psi_dd)
    )
    return FlatState(p, v, a, r, c, w, w_dot)


def roll_pitch(rotation: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Z-X-Y Euler roll and pitch of ``R = R_z(ψ) R_x(φ) R_y(θ)``; ``rotation`` is
    [..., 3, 3] and both angles are [...]."""
    rotation = as_array("rotation", rotation)
    if rotation.ndim < 2 or rotation.shape[-2:] != (3, 3):
        raise ValueError(f"`rotation` must have shape [..., 3, 3]; got shape {rotation.shape}.")
    phi = jnp.arcsin(jnp.clip(rotation[..., 2, 1], -1.0, 1.0))
    theta = jnp.arctan2(-rotation[..., 2, 0], rotation[..., 2, 2])
    return phi, theta


def imu_readings(state: FlatState, b_a: jax.Array, b_omega: jax.Array) -> jax.Array:
    """Noise-free IMU readings ``u = [a_m, ω_m]`` [6] implied by a flat state.

    ``a_m = Rᵀ(a + g e₃) + b_a = [0, 0, c] + b_a``, ``ω_m = ω + b_ω``.

    Arguments:
      state: one :class:`FlatState` (vmap over time for a trajectory).
      b_a, b_omega: [3] accelerometer and gyroscope biases.
    """
    if not isinstance(state, FlatState):
        raise TypeError(
            f"`state` must be a FlatState (from flat_state); got {type(state).__name__}."
        )
    if jnp.shape(state.thrust) != () or jnp.shape(state.omega) != (3,):
        raise ValueError(
            "`state` must be a single FlatState (vmap over time); got thrust of shape "
            f"{jnp.shape(state.thrust)} and omega of shape {jnp.shape(state.omega)}."
        )
    b_a = as_array("b_a", b_a)
    b_omega = as_array("b_omega", b_omega)
    check_shape("b_a", b_a, (3,))
    check_shape("b_omega", b_omega, (3,))
    zero = jnp.zeros_like(state.thrust)
    a_m = jnp.stack([zero, zero, state.thrust]) + b_a
    return jnp.concatenate([a_m, state.omega + b_omega])
