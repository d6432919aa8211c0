"""Rotations: skew matrices, the SO(3) exponential/logarithm and unit quaternions.

Convention: Hamilton quaternions, scalar first, ``q = [w, x, y, z]``.
``quat_to_rotation_matrix(q)`` is the rotation ``R`` mapping body (IMU) vectors into the
world frame, so ``C(q) = Rᵀ`` maps world into body (dissertation Eq. 2.7/2.8 notation) and
the kinematics ``q̇ = ½ q ⊗ [0, ω]`` give ``Ṙ = R [ω]ₓ``. Attitude errors are right
perturbations: ``R = R̂ Exp(δθ)``.
"""

import jax
import jax.numpy as jnp


def skew(v: jax.Array) -> jax.Array:
    """[3] -> [3, 3] cross-product matrix ``[v]ₓ`` with ``[v]ₓ w = v × w``."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack(
        [jnp.stack([o, -z, y], -1), jnp.stack([z, o, -x], -1), jnp.stack([-y, x, o], -1)], -2
    )


def _safe_norm(v: jax.Array, eps: float) -> tuple[jax.Array, jax.Array]:
    sq = jnp.sum(v * v, axis=-1)
    small = sq < eps * eps
    return jnp.sqrt(jnp.where(small, 1.0, sq)), small


def so3_exp(phi: jax.Array) -> jax.Array:
    """Rodrigues' formula: [3] rotation vector -> [3, 3] rotation matrix ``Exp(φ)``.

    Uses a Taylor expansion near zero so that values and gradients stay finite.
    """
    theta, small = _safe_norm(phi, 1e-4)
    t2 = jnp.sum(phi * phi, axis=-1)
    a = jnp.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, jnp.sin(theta) / theta)
    b = jnp.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - jnp.cos(theta)) / theta**2)
    k = skew(phi)
    eye = jnp.eye(3, dtype=phi.dtype)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def _vee_antisymmetric(r: jax.Array) -> jax.Array:
    """[3, 3] -> [3]: ``vee(R − Rᵀ)`` = ``2 sin θ · axis`` for a rotation matrix."""
    return jnp.stack(
        [r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]],
        -1,
    )


def so3_angle(r: jax.Array) -> jax.Array:
    """[3, 3] rotation matrix -> ``θ = ‖Log(R)‖`` in [0, π], as ``atan2(sin θ, cos θ)``:
    accurate near 0 and differentiable there (gradient 0 at θ = 0, where ``arccos`` of
    the trace would give NaN)."""
    cos = (jnp.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0
    norm, tiny = _safe_norm(_vee_antisymmetric(r), 1e-100)
    return jnp.arctan2(jnp.where(tiny, 0.0, 0.5 * norm), cos)


def so3_log(r: jax.Array) -> jax.Array:
    """[3, 3] rotation matrix -> [3] rotation vector (angles below π)."""
    cos = jnp.clip((jnp.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    vee = _vee_antisymmetric(r)
    # below θ ≈ 1e-4 (float64; 1.5e-3 in float32) use θ/(2 sin θ) ≈ 1/2 + θ²/12 with
    # θ² ≈ 2(1 − cos θ); the arccos branch is fed a safe value there so that its
    # (infinite) derivative at cos = 1 never reaches the gradient as 0·∞ = NaN
    small = cos > 1.0 - max(5e-9, 10.0 * float(jnp.finfo(cos.dtype).eps))
    theta = jnp.arccos(jnp.where(small, 0.0, cos))
    s = jnp.where(small, 1.0, jnp.sin(theta))
    scale = jnp.where(small, 0.5 + (1.0 - cos) / 6.0, theta / (2.0 * s))
    return scale[..., None] * vee


def quat_normalize(q: jax.Array) -> jax.Array:
    """Returns the unit quaternion ``q / ‖q‖`` for a [4] quaternion."""
    return q / jnp.linalg.norm(q, axis=-1, keepdims=True)


def quat_multiply(p: jax.Array, q: jax.Array) -> jax.Array:
    """Hamilton product ``p ⊗ q`` of [4] quaternions (scalar first)."""
    pw, pv = p[..., :1], p[..., 1:]
    qw, qv = q[..., :1], q[..., 1:]
    w = pw * qw - jnp.sum(pv * qv, axis=-1, keepdims=True)
    v = pw * qv + qw * pv + jnp.cross(pv, qv)
    return jnp.concatenate([w, v], axis=-1)


def quat_exp(phi: jax.Array) -> jax.Array:
    """[3] rotation vector -> [4] unit quaternion of ``Exp(φ)``."""
    half = 0.5 * phi
    theta, small = _safe_norm(half, 1e-4)
    t2 = jnp.sum(half * half, axis=-1)
    sinc = jnp.where(small, 1.0 - t2 / 6.0, jnp.sin(theta) / theta)
    w = jnp.where(small, 1.0 - t2 / 2.0, jnp.cos(theta))
    return jnp.concatenate([w[..., None], sinc[..., None] * half], axis=-1)


def quat_to_rotation_matrix(q: jax.Array) -> jax.Array:
    """[4] unit quaternion -> [3, 3] rotation matrix R (body to world)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quat_from_rotation_matrix(r: jax.Array) -> jax.Array:
    """[3, 3] rotation matrix -> [4] unit quaternion with ``w >= 0`` (Shepperd's method).

    All four branches are evaluated with guarded square roots and the best-conditioned
    one is selected, so the map is differentiable almost everywhere without NaNs.
    """
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    tr = m00 + m11 + m22
    cands = jnp.stack([tr, m00, m11, m22], -1)
    k = jnp.argmax(cands, axis=-1)

    def guarded(s):
        return jnp.sqrt(jnp.maximum(s, 1e-12))

    s0 = guarded(1.0 + tr) * 2.0
    q0 = jnp.stack(
        [
            0.25 * s0,
            (r[..., 2, 1] - r[..., 1, 2]) / s0,
            (r[..., 0, 2] - r[..., 2, 0]) / s0,
            (r[..., 1, 0] - r[..., 0, 1]) / s0,
        ],
        -1,
    )
    s1 = guarded(1.0 + m00 - m11 - m22) * 2.0
    q1 = jnp.stack(
        [
            (r[..., 2, 1] - r[..., 1, 2]) / s1,
            0.25 * s1,
            (r[..., 0, 1] + r[..., 1, 0]) / s1,
            (r[..., 0, 2] + r[..., 2, 0]) / s1,
        ],
        -1,
    )
    s2 = guarded(1.0 + m11 - m00 - m22) * 2.0
    q2 = jnp.stack(
        [
            (r[..., 0, 2] - r[..., 2, 0]) / s2,
            (r[..., 0, 1] + r[..., 1, 0]) / s2,
            0.25 * s2,
            (r[..., 1, 2] + r[..., 2, 1]) / s2,
        ],
        -1,
    )
    s3 = guarded(1.0 + m22 - m00 - m11) * 2.0
    q3 = jnp.stack(
        [
            (r[..., 1, 0] - r[..., 0, 1]) / s3,
            (r[..., 0, 2] + r[..., 2, 0]) / s3,
            (r[..., 1, 2] + r[..., 2, 1]) / s3,
            0.25 * s3,
        ],
        -1,
    )
    q = jnp.stack([q0, q1, q2, q3], -2)
    q = jnp.take_along_axis(q, k[..., None, None], axis=-2)[..., 0, :]
    q = jnp.where(q[..., :1] < 0, -q, q)
    return quat_normalize(q)
