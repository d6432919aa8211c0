"""Articulation models, their sensor models and MLESAC initialisation (dissertation ch. 4).

Implements the rigid, prismatic, rotational and free-body models in the parameterisation of
Sturm, Stachniss and Burgard (2011), forward and inverse kinematics and the projection of a
pose onto a model (4.2)–(4.3), the pose distance (4.4), the visual likelihood (4.5), the
model tangent (4.7) and the manipulation likelihood (4.6)–(4.12) with a maximum-likelihood
calibration of its γ from executed actions (:func:`fit_gamma`), the canonical parameter
vectors used by the entropy estimator, and the MLESAC initialisation of a particle set from
a demonstration track.

Notation (one articulation hypothesis, one pose):
  pose ``z = (p, R)``: ``p`` [3] position, ``R`` [3, 3] rotation of the moving part's
    marker in the reference part's frame.
  :class:`Articulation` fields: ``model`` [] int32 (``RIGID``, ``PRISMATIC``,
    ``ROTATIONAL``, ``FREE``), ``position`` [3] (``p₀`` for rigid/prismatic, the centre
    ``c`` for rotational), ``rotation`` [3, 3] (``R₀``, or the orientation offset
    ``R_o``), ``axis`` [3] unit (prismatic ``e``, rotational ``a``), ``radius`` [] (``r``).
  ``q``: prismatic displacement [m] or rotational angle [rad].

Rotational kinematics: ``f(q) = (c + R_a R_z(q) r eₓ, R_a R_z(q) R_o)`` with the canonical
axis frame ``R_a = [b₁ b₂ a]``, ``b₁ = normalise(u − (uᵀa) a)``, ``b₂ = a × b₁``. Here ``u``
is the world axis least aligned with ``a`` (by ``|a_k|``, so ``a`` and ``−a`` share it).
Only the zero of ``q`` depends on ``u``: ``R_a R_z(q)`` — hence ``R_o``, the projected
poses and every likelihood — is the same for any ``u``, so the choice cannot bias the
filter; the spec's run-wide fixed ``u`` is therefore unnecessary.

Functions take one hypothesis; batch over particles with ``jax.vmap`` (``model`` dispatch
is a ``lax.switch``, which becomes a select under ``vmap``, so one jitted update serves a
mixed particle set).
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.rotations import so3_angle, so3_exp, so3_log

RIGID, PRISMATIC, ROTATIONAL, FREE = 0, 1, 2, 3
MODEL_NAMES = ("rigid", "prismatic", "rotational", "free")
#: dimension of each type's canonical parameter vector (§2.2); free has none
CANONICAL_DIMS = (6, 8, 9, 0)
#: radius below which the rotational inverse uses the orientation (Sturm et al.)
SMALL_RADIUS = 0.02


class Articulation(NamedTuple):
    """One articulation hypothesis (or, batched, a particle set: leading axis ``[N]``)."""

    model: jax.Array  # [] int32 in {RIGID, PRISMATIC, ROTATIONAL, FREE}
    position: jax.Array  # [3] p₀ (rigid, prismatic) or centre c (rotational)
    rotation: jax.Array  # [3, 3] R₀ (rigid, prismatic) or offset R_o (rotational)
    axis: jax.Array  # [3] unit axis e (prismatic) or a (rotational)
    radius: jax.Array  # [] radius r (rotational)


class Track(NamedTuple):
    """A sequence of relative poses: ``positions`` [T, 3], ``rotations`` [T, 3, 3]."""

    positions: jax.Array
    rotations: jax.Array


class SensorParams(NamedTuple):
    """Visual (4.5) and manipulation (4.6) sensor-model constants (spec §2.4–2.5)."""

    sigma_t: float = 0.04  # translational std [m]
    sigma_r: float = float(np.deg2rad(30.0))  # rotational std [rad]
    log_c_free: float = 2.0  # free-body log density per pose [nats]
    gamma: float = 3.0  # manipulation weighting factor [1/rad]
    likelihood: str = "exp"  # "exp": e^{-γφ̄}; "quad40": (4/π²)(φ̄−π/2)² for φ̄ ≤ 40°
    floor: float = 1e-12  # manipulation likelihoods are clipped to [floor, 1]


LIKELIHOODS = ("exp", "quad40")
DEFAULT_SENSOR = SensorParams()


# --------------------------------------------------------------------------- input checks
def check_track(name: str, track, min_length: int = 1) -> Track:
    """Validates a :class:`Track` (or a ``(positions, rotations)`` pair) at trace time."""
    try:
        positions, rotations = track
    except (TypeError, ValueError):
        raise ValueError(
            f"`{name}` must be a (positions [T, 3], rotations [T, 3, 3]) pair."
        ) from None
    ps, rs = jnp.shape(positions), jnp.shape(rotations)
    if len(ps) != 2 or ps[1] != 3:
        raise ValueError(f"`{name}.positions` must have shape [T, 3]; got {ps}.")
    if len(rs) != 3 or rs[1:] != (3, 3) or rs[0] != ps[0]:
        raise ValueError(
            f"`{name}.rotations` must have shape [T, 3, 3] with T = {ps[0]}; got {rs}."
        )
    if ps[0] < min_length:
        raise ValueError(
            f"`{name}` must hold at least {min_length} pose(s); got an empty track (T = 0)."
            if ps[0] == 0
            else f"`{name}` must hold at least {min_length} poses; got T = {ps[0]}."
        )
    return Track(jnp.asarray(positions), jnp.asarray(rotations))


def check_model(name: str, model) -> None:
    """Model indices must lie in 0..3 (checked when concrete)."""
    try:
        m = np.asarray(model)
    except Exception:  # traced: nothing to check now
        return
    if m.dtype.kind not in "iu":
        raise ValueError(f"`{name}` must be integer model indices; got dtype {m.dtype}.")
    if m.size and (m.min() < 0 or m.max() > 3):
        raise ValueError(
            f"`{name}` must hold model types in 0..3 {MODEL_NAMES}; got values in "
            f"[{m.min()}, {m.max()}]."
        )


def model_index(name: str) -> int:
    """``"rotational"`` -> 2; raises for an unknown model name."""
    if name not in MODEL_NAMES:
        raise ValueError(f"unknown articulation model {name!r}; expected one of {MODEL_NAMES}.")
    return MODEL_NAMES.index(name)


# --------------------------------------------------------------------------- geometry
def _normalize(v, eps=1e-12):
    n = jnp.linalg.norm(v, axis=-1, keepdims=True)
    return v / jnp.maximum(n, eps)


def rot_z(q: jax.Array) -> jax.Array:
    """[] -> [3, 3] rotation about the local z axis."""
    c, s = jnp.cos(q), jnp.sin(q)
    o, one = jnp.zeros_like(q), jnp.ones_like(q)
    return jnp.stack([jnp.stack([c, -s, o]), jnp.stack([s, c, o]), jnp.stack([o, o, one])])


ROT_X_PI = np.diag([1.0, -1.0, -1.0])


def least_aligned_axis(a: jax.Array) -> jax.Array:
    """[3] -> [3] the world unit axis with the smallest ``|a_k|``."""
    return jax.nn.one_hot(jnp.argmin(jnp.abs(a)), 3, dtype=a.dtype)


def axis_frame(a: jax.Array) -> jax.Array:
    """Canonical frame ``R_a = [b₁ b₂ a]`` [3, 3] of a unit axis ``a`` [3]."""
    u = least_aligned_axis(a)
    b1 = _normalize(u - (u @ a) * a)
    b2 = jnp.cross(a, b1)
    return jnp.stack([b1, b2, a], axis=1)


def rotation_angle(r_a: jax.Array, r_b: jax.Array) -> jax.Array:
    """``‖Log(R_aᵀ R_b)‖`` in [0, π] for [3, 3] rotations (:func:`so3_angle`: finite
    gradient at 0, so likelihoods built on it can be refined by Newton steps)."""
    return so3_angle(r_a.T @ r_b)


def chordal_mean(rotations: jax.Array, weights: jax.Array) -> jax.Array:
    """Weighted chordal L2 mean of rotations [N, 3, 3] (weights [N] ≥ 0): the SO(3)
    projection of ``Σ w_i R_i``."""
    m = jnp.einsum("n,nij->ij", weights, rotations)
    u, _, vt = jnp.linalg.svd(m)
    d = jnp.sign(jnp.linalg.det(u @ vt))
    return u @ jnp.diag(jnp.array([1.0, 1.0, 1.0], m.dtype).at[2].set(d)) @ vt


def principal_axis(axes: jax.Array, weights: jax.Array) -> jax.Array:
    """Principal eigenvector [3] of ``Σ w_i e_i e_iᵀ`` (sign-free mean of unit axes)."""
    s = jnp.einsum("n,ni,nj->ij", weights, axes, axes)
    _, vec = jnp.linalg.eigh(s + 1e-15 * jnp.eye(3, dtype=s.dtype))
    return vec[:, -1]


def sphere_log(b: jax.Array, x: jax.Array) -> jax.Array:
    """``Log_b(x)`` [2]: the S² log map at ``b`` written in the basis ``(b₁, b₂)`` of
    ``axis_frame(b)``. Smooth at ``x = b`` (``atan2`` form, finite derivatives there)."""
    frame = axis_frame(b)
    v = frame[:, :2].T @ x  # x's projection on b's tangent plane, in its basis
    cos = b @ x
    n2 = v @ v
    small = n2 < 1e-24
    n = jnp.sqrt(jnp.where(small, 1.0, n2))
    scale = jnp.where(small, 1.0 / jnp.maximum(cos, 1e-12), jnp.arctan2(n, cos) / n)
    return scale * v


# --------------------------------------------------------------------------- kinematics
def forward(art: Articulation, q: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Forward kinematics ``f_{M,θ}(q)`` -> (p [3], R [3, 3]). Free: ``(position,
    rotation)`` unchanged (it has no kinematics)."""

    def rigid(_):
        return art.position, art.rotation

    def prismatic(q):
        return art.position + q * art.axis, art.rotation

    def rotational(q):
        frame = axis_frame(art.axis) @ rot_z(q)
        return art.position + art.radius * frame[:, 0], frame @ art.rotation

    return jax.lax.switch(art.model, (rigid, prismatic, rotational, rigid), q)


def inverse(art: Articulation, p: jax.Array, r: jax.Array) -> jax.Array:
    """Inverse kinematics ``q̂ = f⁻¹_{M,θ}(z)`` [] (0 for rigid and free). Rotational:
    ``atan2(s₂, s₁)`` with ``s = R_aᵀ (p − c)``; below ``SMALL_RADIUS`` the orientation
    form ``atan2(Γ₂₁ − Γ₁₂, Γ₁₁ + Γ₂₂)``, ``Γ = R_aᵀ R R_oᵀ``."""

    def zero(p, r):
        return jnp.zeros((), p.dtype)

    def prismatic(p, r):
        return art.axis @ (p - art.position)

    def rotational(p, r):
        frame = axis_frame(art.axis)
        s = frame.T @ (p - art.position)
        g = frame.T @ r @ art.rotation.T
        q_pos = jnp.arctan2(s[1], s[0])
        q_rot = jnp.arctan2(g[1, 0] - g[0, 1], g[0, 0] + g[1, 1])
        return jnp.where(art.radius < SMALL_RADIUS, q_rot, q_pos)

    return jax.lax.switch(art.model, (zero, prismatic, rotational, zero), p, r)


def project(art: Articulation, p: jax.Array, r: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Projection of a pose onto the model, ``ẑ = f(f⁻¹(z))`` (4.2)–(4.3). Free: ``z``."""
    q = inverse(art, p, r)
    ph, rh = forward(art, q)
    free = art.model == FREE
    return jnp.where(free, p, ph), jnp.where(free, r, rh)


def tangent(art: Articulation, p: jax.Array, r: jax.Array) -> jax.Array:
    """Motion direction ``f(M, z)`` [3] at the projected pose (4.7): prismatic ``e``,
    rotational ``a × (p̂ − c)``; zero for rigid and free."""
    ph, _ = project(art, p, r)
    rot = jnp.cross(art.axis, ph - art.position)
    out = jnp.where(art.model == PRISMATIC, art.axis, rot)
    return jnp.where((art.model == PRISMATIC) | (art.model == ROTATIONAL), out, 0.0 * out)


def pose_distance(p, r, p_hat, r_hat) -> jax.Array:
    """(4.4): ``[d_trans, d_rot]`` [2] = ``[‖p − p̂‖, ‖Log(Rᵀ R̂)‖]``."""
    d_t = jnp.sqrt(jnp.sum((p - p_hat) ** 2) + 1e-300)
    return jnp.stack([jnp.where(d_t < 1e-150, 0.0, d_t), rotation_angle(r, r_hat)])


def residual_log_density(d: jax.Array, sigma_t: float, sigma_r: float) -> jax.Array:
    """(4.5) ``log N(d; 0, diag(σ_t², σ_r²))`` of distances ``d`` [..., 2]."""
    return -jnp.log(2.0 * jnp.pi * sigma_t * sigma_r) - 0.5 * (
        (d[..., 0] / sigma_t) ** 2 + (d[..., 1] / sigma_r) ** 2
    )


def pose_log_likelihoods(
    art: Articulation, track: Track, sensor: SensorParams = DEFAULT_SENSOR
) -> jax.Array:
    """Per-pose visual log-likelihoods [T] of one hypothesis (4.5); the free body gives
    ``log c_free`` for every pose."""
    ps, rs = track

    def one(p, r):
        ph, rh = project(art, p, r)
        return residual_log_density(pose_distance(p, r, ph, rh), sensor.sigma_t, sensor.sigma_r)

    ll = jax.vmap(one)(ps, rs)
    return jnp.where(art.model == FREE, jnp.full_like(ll, sensor.log_c_free), ll)


def visual_log_likelihood(
    art: Articulation, track: Track, sensor: SensorParams = DEFAULT_SENSOR, mask=None
) -> jax.Array:
    """``log p(z^m | M, θ)`` [] = Σ over the track's poses (optionally ``mask`` [T] of
    poses to count) of (4.5)."""
    ll = pose_log_likelihoods(art, track, sensor)
    if mask is not None:
        ll = jnp.where(mask, ll, 0.0)
    return jnp.sum(ll)


def folded_angle(v_model: jax.Array, v_action: jax.Array) -> jax.Array:
    """(4.8) folded: ``φ̄ = min(φ, π − φ)`` in [0, π/2] between a model tangent and an
    action direction (π/2 when the tangent vanishes)."""
    nm, na = jnp.linalg.norm(v_model), jnp.linalg.norm(v_action)
    ok = nm > 1e-12
    cos = jnp.where(ok, (v_model @ v_action) / (jnp.where(ok, nm, 1.0) * na), 0.0)
    phi = jnp.arccos(jnp.clip(cos, -1.0, 1.0))
    return jnp.minimum(phi, jnp.pi - phi)


def success_probability(
    art: Articulation, p: jax.Array, r: jax.Array, direction: jax.Array, sensor=DEFAULT_SENSOR
) -> jax.Array:
    """``π = p(z^a = 1 | M, θ, A)`` [] (4.6), with the special cases (4.9)–(4.12): rigid
    never moves, a free body always does. ``(p, r)``: the latest observed grasp pose;
    ``direction`` [3]: the action's direction."""
    if sensor.likelihood not in LIKELIHOODS:
        raise ValueError(
            f"`sensor.likelihood` must be one of {LIKELIHOODS}; got {sensor.likelihood!r}."
        )
    phi = folded_angle(tangent(art, p, r), direction)
    if sensor.likelihood == "exp":
        pi = jnp.exp(-sensor.gamma * phi)
    else:  # the authors' implementation: quadratic up to 40°, 0 beyond
        pi = jnp.where(phi <= np.deg2rad(40.0), 4.0 / jnp.pi**2 * (phi - jnp.pi / 2) ** 2, 0.0)
    pi = jnp.where(art.model == RIGID, 0.0, pi)
    return jnp.where(art.model == FREE, 1.0, pi)


def manipulation_log_likelihood(pi: jax.Array, outcome, floor: float = 1e-12) -> jax.Array:
    """``log p(z^a | ·)`` for success probabilities ``pi`` [...] and a binary outcome,
    each likelihood clipped to [floor, 1] first (spec §2.5)."""
    lik = jnp.where(jnp.asarray(outcome) > 0, pi, 1.0 - pi)
    return jnp.log(jnp.clip(lik, floor, 1.0))


def angle_density_weights(phi) -> np.ndarray:
    """Weights [K] of folded angles ``phi`` [K] (sorted, in [0, π/2]) under the density
    ``sin φ̄`` of the angle between a fixed line and a uniformly random one: the exact
    integral of ``sin`` over each point's cell (bounded by the midpoints to its
    neighbours and by the grid's ends), normalised to sum to 1."""
    phi = np.asarray(phi, float)
    if phi.ndim != 1 or phi.size < 2 or np.any(np.diff(phi) <= 0):
        raise ValueError(f"`phi` must be a strictly increasing 1-D grid; got {phi!r}.")
    if phi[0] < 0 or phi[-1] > np.pi / 2 + 1e-12:
        raise ValueError("`phi` must lie in [0, π/2] (folded angles, radians).")
    edges = np.concatenate([[phi[0]], 0.5 * (phi[1:] + phi[:-1]), [phi[-1]]])
    w = np.cos(edges[:-1]) - np.cos(edges[1:])  # ∫ sin over each grid point's cell
    return w / w.sum()


def fit_gamma(phi, outcome, weights=None, bounds=(1e-3, 50.0), floor: float = 1e-12) -> float:
    """Maximum-likelihood ``γ`` of the manipulation model ``p(z^a = 1) = e^{−γφ̄}`` (4.6).

    Calibrates the weighting factor the dissertation ties to the arm controller's
    stiffness from executed actions: ``phi`` [K] folded angles (rad) between the action
    and the true tangent, ``outcome`` [K] their 0/1 outcomes, ``weights`` [K] optional
    non-negative weights (e.g. :func:`angle_density_weights` for a grid of angles). The
    weighted log-likelihood ``Σ w [z (−γφ̄) + (1 − z) log(1 − e^{−γφ̄})]`` is concave in
    ``γ``; it is maximised on ``bounds`` (likelihoods clipped at ``floor`` as in the
    filter). Returns ``γ`` [1/rad].
    """
    from scipy.optimize import minimize_scalar

    phi = np.asarray(phi, float)
    z = np.asarray(outcome)
    if phi.ndim != 1 or phi.size == 0:
        raise ValueError(f"`phi` must be a non-empty 1-D array of angles; got shape {phi.shape}.")
    if z.shape != phi.shape or not np.all(np.isin(z, (0, 1))):
        raise ValueError(f"`outcome` must be 0/1 values shaped like `phi` {phi.shape}.")
    w = np.ones_like(phi) if weights is None else np.asarray(weights, float)
    if w.shape != phi.shape or np.any(w < 0) or w.sum() <= 0:
        raise ValueError("`weights` must be non-negative, shaped like `phi`, not all zero.")
    if not 0 < bounds[0] < bounds[1]:
        raise ValueError(f"`bounds` must satisfy 0 < low < high; got {bounds}.")

    def nll(g):
        p = np.exp(-g * phi)
        lik = np.where(z > 0, p, 1.0 - p)
        return -np.sum(w * np.log(np.clip(lik, floor, 1.0)))

    res = minimize_scalar(nll, bounds=bounds, method="bounded", options={"xatol": 1e-6})
    return float(res.x)


# --------------------------------------------------------------------------- canonical form
class CanonicalFrame(NamedTuple):
    """The per-type weighted means that anchor the canonical vectors (spec §2.2):
    chordal mean rotations of the rigid, prismatic and (sign-fixed) rotational particles,
    and the principal prismatic and rotational axes."""

    rigid_rotation: jax.Array  # [3, 3] R̄ (rigid)
    prismatic_rotation: jax.Array  # [3, 3] R̄ (prismatic)
    prismatic_axis: jax.Array  # [3] ē
    rotational_axis: jax.Array  # [3] ā
    offset_rotation: jax.Array  # [3, 3] R̄_o


def canonical_frame(particles: Articulation, weights: jax.Array) -> CanonicalFrame:
    """The :class:`CanonicalFrame` of a weighted particle set [N] (weights [N] ≥ 0; means
    are taken within each type)."""
    model, w = particles.model, weights
    eps = 1e-300

    def wt(m):
        x = jnp.where(model == m, w, 0.0)
        return x / jnp.maximum(jnp.sum(x), eps)

    wr, wp, wo = wt(RIGID), wt(PRISMATIC), wt(ROTATIONAL)
    rot = particles.rotation
    a_bar = principal_axis(particles.axis, wo)
    flip = (particles.axis @ a_bar) < 0
    r_o = jnp.where(flip[:, None, None], jnp.asarray(ROT_X_PI, rot.dtype) @ rot, rot)
    return CanonicalFrame(
        chordal_mean(rot, wr),
        chordal_mean(rot, wp),
        principal_axis(particles.axis, wp),
        a_bar,
        chordal_mean(r_o, wo),
    )


def canonical_vector(art: Articulation, frame: CanonicalFrame, p_ref: jax.Array) -> jax.Array:
    """Canonical parameter vector ϑ [9] of one hypothesis relative to ``frame`` (spec
    §2.2), zero-padded past its type's dimension; zero for a free body. Smooth in the
    hypothesis' parameters away from the sign flips (so it can be differentiated)."""
    pos, rot, axis = art.position, art.rotation, art.axis
    log_rel = lambda rb, r: so3_log(rb.T @ r)  # noqa: E731
    v_rigid = jnp.concatenate([pos, log_rel(frame.rigid_rotation, rot), jnp.zeros(3, pos.dtype)])
    # prismatic gauge: flip e toward the mean axis, slide p₀ to the foot of p_ref
    e = jnp.where(axis @ frame.prismatic_axis < 0, -axis, axis)
    p0 = pos + (e @ (p_ref - pos)) * e
    v_prism = jnp.concatenate(
        [
            p0,
            log_rel(frame.prismatic_rotation, rot),
            sphere_log(frame.prismatic_axis, e),
            jnp.zeros(1, pos.dtype),
        ]
    )
    # rotational gauge: a and −a (with R_o ← R_x(π) R_o) are the same joint
    flip = axis @ frame.rotational_axis < 0
    a = jnp.where(flip, -axis, axis)
    r_o = jnp.where(flip, jnp.asarray(ROT_X_PI, rot.dtype) @ rot, rot)
    v_rot = jnp.concatenate(
        [
            pos,
            sphere_log(frame.rotational_axis, a),
            art.radius[None],
            log_rel(frame.offset_rotation, r_o),
        ]
    )
    out = jnp.where(art.model == RIGID, v_rigid, 0.0 * v_rigid)
    out = jnp.where(art.model == PRISMATIC, v_prism, out)
    return jnp.where(art.model == ROTATIONAL, v_rot, out)


def canonical_vectors(particles: Articulation, weights: jax.Array, p_ref: jax.Array) -> jax.Array:
    """Canonical parameter vectors ϑ [N, 9] (spec §2.2), zero-padded past each type's
    dimension (:data:`CANONICAL_DIMS`); free-body rows are zero.

    The gauge freedoms are fixed first: the prismatic origin slides to the foot of
    ``p_ref`` [3] on its line and ``e`` is flipped toward the mean axis; a rotational axis
    pointing away from the mean is flipped together with ``R_o ← R_x(π) R_o`` (the same
    joint with ``q → −q``). Means are weighted over the particles of each type
    (:func:`canonical_frame`): chordal means for rotations, principal eigenvectors for
    axes."""
    frame = canonical_frame(particles, weights)
    return jax.vmap(lambda a: canonical_vector(a, frame, p_ref))(particles)


def apply_canonical_jitter(
    particles: Articulation, key: jax.Array, std: float = 1e-3
) -> Articulation:
    """Roughening (spec §2.8): Gaussian jitter of std ``std`` on every canonical
    coordinate — positions, rotation vectors (right-multiplied), axis tangents (axes
    re-normalised) and radii."""
    k1, k2, k3, k4 = jax.random.split(key, 4)
    n = particles.model.shape[0]
    dt = particles.position.dtype
    dp = std * jax.random.normal(k1, (n, 3), dt)
    dw = std * jax.random.normal(k2, (n, 3), dt)
    da = std * jax.random.normal(k3, (n, 3), dt)
    dr = std * jax.random.normal(k4, (n,), dt)
    rot = particles.rotation @ jax.vmap(so3_exp)(dw)
    axis = _normalize(
        particles.axis + da - jnp.sum(da * particles.axis, -1, keepdims=True) * particles.axis
    )
    radius = jnp.maximum(particles.radius + jnp.where(particles.model == ROTATIONAL, dr, 0.0), 0.0)
    return particles._replace(
        position=particles.position + dp, rotation=rot, axis=axis, radius=radius
    )


# --------------------------------------------------------------------------- MLESAC
OUTLIER_PENALTY = float(np.log(0.01) / -0.05)  # λ ≈ 92.1


def mlesac_score(ll_inlier: jax.Array, sensor: SensorParams, em_iters: int = 10):
    """MLESAC mixture score (spec §2.8) of per-pose inlier log-densities [T]:
    ``Σ_k log[(1 − ν) N(d_k) + ν N(d_out)] − λ ν T`` with ν from EM (start 0.5, stop at
    ``|Δν| < 0.01`` or ``em_iters``)."""
    d_out = jnp.array([1.96 * sensor.sigma_t, 1.96 * sensor.sigma_r])
    ll_out = residual_log_density(d_out, sensor.sigma_t, sensor.sigma_r)

    def em(carry):
        nu, _, i = carry
        a = jnp.log1p(-nu) + ll_inlier
        b = jnp.log(nu) + ll_out
        resp = jnp.exp(b - jnp.logaddexp(a, b))
        new = jnp.clip(jnp.mean(resp), 1e-6, 1 - 1e-6)
        return new, jnp.abs(new - nu), i + 1

    nu, _, _ = jax.lax.while_loop(
        lambda c: (c[1] >= 0.01) & (c[2] < em_iters), em, (jnp.asarray(0.5), jnp.asarray(1.0), 0)
    )
    mix = jnp.logaddexp(jnp.log1p(-nu) + ll_inlier, jnp.log(nu) + ll_out)
    return jnp.sum(mix) - OUTLIER_PENALTY * nu * ll_inlier.shape[0]


def _distinct_indices(key, n, k):
    """k distinct indices from range(n) (n ≥ k), uniformly."""
    return jax.random.choice(key, n, (k,), replace=False)


def fit_minimal(key: jax.Array, model: int, track: Track) -> Articulation:
    """One minimal-sample fit of ``model`` (a Python int) to a track (spec §2.8): rigid
    one pose; prismatic two poses; rotational, with probability ½ each, the circle through
    three positions or the relative rotation of two poses. Degenerate samples give
    finite (if poor) hypotheses, which the MLESAC score then rejects. The track must hold
    at least 3 poses."""
    ps, rs = jnp.asarray(track[0]), jnp.asarray(track[1])
    t = ps.shape[0]
    dt = ps.dtype
    k_idx, k_mode = jax.random.split(key)
    eye = jnp.eye(3, dtype=dt)
    if model in (RIGID, FREE):
        i = jax.random.randint(k_idx, (), 0, t)
        return Articulation(jnp.int32(model), ps[i], rs[i], eye[2], jnp.zeros((), dt))
    if model == PRISMATIC:
        i, j = _distinct_indices(k_idx, t, 2)
        e = _normalize(ps[j] - ps[i])
        return Articulation(jnp.int32(PRISMATIC), ps[i], rs[i], e, jnp.zeros((), dt))
    # rotational
    i, j, k = _distinct_indices(k_idx, t, 3)
    pi_, pj, pk = ps[i], ps[j], ps[k]
    # circle mode: circumcentre of three points
    u, v = pj - pi_, pk - pi_
    w = jnp.cross(u, v)
    ww = jnp.maximum(w @ w, 1e-300)
    a_c = _normalize(w)
    c_c = pi_ + (jnp.cross(w, u) * (v @ v) + jnp.cross(v, w) * (u @ u)) / (2.0 * ww)
    r_c = jnp.linalg.norm(pi_ - c_c)
    # rotation mode: R_iᵀ R_j = Exp(β k), a = R_i k
    phi = so3_log(rs[i].T @ rs[j])
    beta = jnp.linalg.norm(phi)
    a_r = rs[i] @ _normalize(phi)
    chord = pj - pi_
    v_hat = _normalize(chord - (chord @ a_r) * a_r)
    r_r = 0.5 * jnp.linalg.norm(chord) / jnp.maximum(jnp.sin(beta / 2.0), 1e-9)
    c_r = 0.5 * (pi_ + pj) + r_r * jnp.cos(beta / 2.0) * jnp.cross(a_r, v_hat)
    circle = jax.random.bernoulli(k_mode)
    a = jnp.where(circle, a_c, a_r)
    c = jnp.where(circle, c_c, c_r)
    r = jnp.minimum(jnp.where(circle, r_c, r_r), 1e3)
    frame = axis_frame(a)
    s = frame.T @ (pi_ - c)
    q_i = jnp.arctan2(s[1], s[0])
    r_o = (frame @ rot_z(q_i)).T @ rs[i]
    return Articulation(jnp.int32(ROTATIONAL), c, r_o, a, r)


def mlesac_fit(
    key: jax.Array, model: int, track: Track, sensor=DEFAULT_SENSOR, iterations: int = 3
) -> Articulation:
    """The best of ``iterations`` minimal-sample fits of ``model`` by MLESAC score."""
    keys = jax.random.split(key, iterations)
    cands = jax.vmap(lambda k: fit_minimal(k, model, track))(keys)
    scores = jax.vmap(lambda c: mlesac_score(pose_log_likelihoods(c, track, sensor), sensor))(cands)
    best = jnp.argmax(jnp.where(jnp.isfinite(scores), scores, -jnp.inf))
    return jax.tree.map(lambda x: x[best], cands)


def _retract(art: Articulation, delta: jax.Array) -> Articulation:
    """Local update of a hypothesis by ``delta`` [10] = (δp [3], δω [3], δa [3], δr)."""
    axis = art.axis + delta[6:9] - (delta[6:9] @ art.axis) * art.axis
    return art._replace(
        position=art.position + delta[:3],
        rotation=art.rotation @ so3_exp(delta[3:6]),
        axis=_normalize(axis),
        radius=jnp.maximum(art.radius + delta[9], 0.0),
    )


def refine_fit(
    art: Articulation,
    track: Track,
    sensor: SensorParams = DEFAULT_SENSOR,
    iterations: int = 30,
    damping: float = 1e-3,
    mask=None,
) -> Articulation:
    """Nonlinear refinement of one hypothesis: damped-Newton (Levenberg) ascent of the
    visual log-likelihood (4.5) over the track, in local coordinates (position, rotation
    vector, axis tangent, radius; unused coordinates have zero gradient and are held by the
    damping). A step is kept only if it raises the likelihood; otherwise the damping grows
    tenfold. A free body (constant likelihood) is returned unchanged.

    ``art``: one hypothesis (scalar ``model``); ``mask`` [T]: the poses to fit (default
    all); returns the refined hypothesis."""
    track = check_track("track", track)
    dt = art.position.dtype
    f = lambda a, d: visual_log_likelihood(_retract(a, d), track, sensor, mask)  # noqa: E731
    zero = jnp.zeros((10,), dt)

    def step(_, carry):
        a, lam, ll = carry

        def grad_and_aux(d):
            g = jax.grad(lambda e: f(a, e))(d)
            return g, g

        # Hessian forward-over-reverse, the gradient as its by-product (one pass)
        h, g = jax.jacfwd(grad_and_aux, has_aux=True)(zero)
        h = 0.5 * (h + h.T)
        # ascent step of the Levenberg-damped negative Hessian
        m = -h + lam * (1.0 + jnp.abs(jnp.diag(h))).mean() * jnp.eye(10, dtype=dt)
        delta = jnp.linalg.solve(m, g)
        cand = _retract(a, delta)
        ll_new = visual_log_likelihood(cand, track, sensor, mask)
        ok = jnp.isfinite(ll_new) & (ll_new > ll) & jnp.all(jnp.isfinite(delta))
        a = jax.tree.map(lambda x, y: jnp.where(ok, x, y), cand, a)
        return a, jnp.where(ok, lam * 0.3, lam * 10.0), jnp.where(ok, ll_new, ll)

    ll0 = visual_log_likelihood(art, track, sensor, mask)
    a, _, _ = jax.lax.fori_loop(0, iterations, step, (art, jnp.asarray(damping, dt), ll0))
    return a


#: local coordinates of each type's chart around a hypothesis (:func:`local_chart`)
LOCAL_DIMS = (6, 7, 9, 0)


def local_chart(art: Articulation, delta: jax.Array) -> Articulation:
    """The hypothesis moved by local coordinates ``delta`` [9] (entries past the type's
    :data:`LOCAL_DIMS` unused): rigid ``(δp₀ [3], δω [3])``; prismatic ``(δp₀ ⟂ e [2],
    δω [3], δe [2])``; rotational ``(δc [3], δa [2], δr, δω [3])``. Rotations are
    right-perturbed ``R Exp(δω)``, axes ``normalise(e + B δe)`` with ``B`` the first two
    columns of :func:`axis_frame`; the prismatic origin moves only across the axis (the
    gauge along it is not a coordinate). Smooth at ``delta = 0``."""
    b = axis_frame(art.axis)[:, :2]
    pos_rigid = art.position + delta[:3]
    rot_rigid = art.rotation @ so3_exp(delta[3:6])
    pos_prism = art.position + b @ delta[:2]
    rot_prism = art.rotation @ so3_exp(delta[2:5])
    axis_prism = _normalize(art.axis + b @ delta[5:7])
    axis_rot = _normalize(art.axis + b @ delta[3:5])
    rot_rot = art.rotation @ so3_exp(delta[6:9])
    m = art.model
    pick = lambda r, p, o, f: jnp.where(  # noqa: E731
        m == RIGID, r, jnp.where(m == PRISMATIC, p, jnp.where(m == ROTATIONAL, o, f))
    )
    return art._replace(
        position=pick(pos_rigid, pos_prism, pos_rigid, art.position),
        rotation=pick(rot_rigid, rot_prism, rot_rot, art.rotation),
        axis=pick(art.axis, axis_prism, axis_rot, art.axis),
        radius=jnp.where(m == ROTATIONAL, art.radius + delta[5], art.radius),
    )


def laplace_std(
    art: Articulation,
    track: Track,
    frame: CanonicalFrame,
    p_ref: jax.Array,
    sensor: SensorParams = DEFAULT_SENSOR,
    mask=None,
) -> jax.Array:
    """Laplace approximation of the posterior std [9] of the canonical parameters
    (:func:`canonical_vector` relative to ``frame`` and ``p_ref``) under the visual
    likelihood (4.5) of ``track`` (``mask`` [T]: the poses to count) and a flat prior,
    expanded at ``art`` — which should be the maximum-likelihood fit
    (:func:`refine_fit`). The covariance is the inverse negative Hessian in the
    :func:`local_chart` coordinates, mapped to canonical coordinates by the chart's
    Jacobian. Entries past the type's dimension are 0 (all of them for a free body, which
    has no parameters); NaN when the negative Hessian is not positive definite (``art``
    not at a maximum)."""
    dt = art.position.dtype
    zero = jnp.zeros((9,), dt)
    used = jnp.arange(9) < jnp.asarray(LOCAL_DIMS)[art.model]
    h = jax.hessian(lambda d: visual_log_likelihood(local_chart(art, d), track, sensor, mask))(zero)
    h = 0.5 * (h + h.T)
    both = used[:, None] & used[None, :]
    prec = jnp.where(both, -h, jnp.eye(9, dtype=dt))
    pd = jnp.linalg.eigvalsh(prec)[0] > 0
    cov_local = jnp.linalg.inv(prec)
    cov_local = jnp.where(both, cov_local, 0.0)
    jac = jax.jacfwd(lambda d: canonical_vector(local_chart(art, d), frame, p_ref))(zero)
    var = jnp.diag(jac @ cov_local @ jac.T)
    return jnp.where(pd, jnp.sqrt(jnp.maximum(var, 0.0)), jnp.nan)


def initialize_particles(
    key: jax.Array,
    track: Track,
    num_particles: int = 500,
    sensor: SensorParams = DEFAULT_SENSOR,
    iterations: int = 3,
) -> Articulation:
    """Initial particle set [N] (spec §2.8): ``N/4`` particles per type, rigid, prismatic
    and rotational ones each fitted independently by MLESAC (``iterations`` minimal
    samples, no refinement) to the demonstration ``track``; the free-body particles are
    identical.

    Raises ``ValueError`` for a mis-shaped, empty or shorter-than-3-poses track, or
    ``num_particles`` not a positive multiple of 4."""
    track = check_track("track", track, min_length=3)
    if num_particles <= 0 or num_particles % 4:
        raise ValueError(f"`num_particles` must be a positive multiple of 4; got {num_particles}.")
    per = num_particles // 4
    keys = jax.random.split(key, 3)
    sets = []
    for m, k in zip((RIGID, PRISMATIC, ROTATIONAL), keys, strict=True):
        sets.append(
            jax.vmap(lambda kk, m=m: mlesac_fit(kk, m, track, sensor, iterations))(
                jax.random.split(k, per)
            )
        )
    ps, rs = track
    dt = ps.dtype
    free = Articulation(
        jnp.full((per,), FREE, jnp.int32),
        jnp.broadcast_to(ps[0], (per, 3)),
        jnp.broadcast_to(rs[0], (per, 3, 3)),
        jnp.broadcast_to(jnp.eye(3, dtype=dt)[2], (per, 3)),
        jnp.zeros((per,), dt),
    )
    sets.append(free)
    return jax.tree.map(lambda *xs: jnp.concatenate(xs, 0), *sets)


# --------------------------------------------------------------------------- actions
def candidate_directions(grasp_rotation: jax.Array, lattice: bool = False) -> jax.Array:
    """Candidate action lines [A, 3] (unit) from a grasp pose's rotation [3, 3].

    Default (spec §5): in the grasped marker's frame, ``u cos h + v sin h`` with
    ``u = ŷ``, ``v ∈ {−x̂, ẑ, +x̂}``, ``h ∈ {0, 45, 90, 135, 180}°`` — 15 directions, 7
    distinct lines (``x, y, z, x ± y, y ± z``), returned once each. ``lattice=True``: the
    13 lines of the ``{−1, 0, 1}³`` lattice in the marker frame."""
    if lattice:
        pts = np.array(np.meshgrid(*[[-1, 0, 1]] * 3, indexing="ij")).reshape(3, -1).T
        lines = [p for p in pts if any(p) and tuple(p) > tuple(-p)]
        local = np.array(lines, float)
    else:
        local = np.array(
            [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [-1, 1, 0], [0, 1, 1], [0, 1, -1]],
            float,
        )
    local = local / np.linalg.norm(local, axis=1, keepdims=True)
    return jnp.asarray(local, grasp_rotation.dtype) @ grasp_rotation.T


def executed_direction(direction: jax.Array, outward: jax.Array) -> jax.Array:
    """Executed sign of a candidate line (spec §5): the sign with a positive dot product
    with the reference part's outward normal; the candidate's own sign when orthogonal."""
    d = direction @ outward
    return jnp.where(d < 0, -direction, direction)
