"""Quadrotor team + ground target: motion, sensors, fields of view, occlusion shadows (ch. 3).

Joint state (Eq. 3.1) ``x = [x⁽¹⁾; …; x⁽ⁿ⁾; x_targ]`` of dimension ``3n + 4``: each
quadrotor's 3-D position, then the target's planar ``[x, y, v_x, v_y]``; the target
lies on the ground plane (``p_targ = [x, y, 0]``). Controls (Eq. 3.2) are the stacked 3-D
velocity commands ``u = [u⁽¹⁾; …; u⁽ⁿ⁾]`` of dimension ``3n``.

Discrete-time model (Eq. 3.3, ``x_next = f(x, u)``): quadrotors integrate their velocity
command over ``dt``; the target moves with constant velocity. The potential measurements
(Eq. 3.4) come in 3-D position *blocks*, each from an observer camera to an observed
object:

* the global camera (observer index ``-1``) to every quadrotor and to the target
  (absolute measurements ``z = p_j``),
* every quadrotor to every other quadrotor and to the target (relative measurements
  ``z = p_j − x_i``),

``n² + n + 1`` blocks in all (13 for n = 3). Block ``b``'s noise is
``(σ₀ (d/d_ref)²)² I₃`` with ``d`` the camera-to-object distance (quartic covariance).

A block is available when the observed point lies inside the observer's truncated view
pyramid and outside the shadow of every occluder: a horizontal disc at each quadrotor
that is neither observer nor observed, and the scene's static *columns*
(``TrackingScene.columns``: vertical cylinders ``(x, y, radius, height)`` standing on the
ground, none by default), each modelled as a fixed stack of horizontal discs
(:func:`column_discs`) so that the same disc-shadow signed distance covers them.
:func:`visibility_signed_distance` gives the differentiable signed distance (negative =
visible) that the planner turns into the sigmoid availability of Eq. 3.7;
:func:`ray_cast_visible` is an independent exact visibility test (frustum membership and
ray-disc intersection), :func:`column_ray_hits` the exact segment-cylinder test and
:func:`ray_cast_visible_scene` both for every block. :func:`column_collision_cost` keeps
the quadrotors out of the columns.
"""

from __future__ import annotations

import functools
import math
from typing import Annotated, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import Count, NonNegative, Positive, Range, Real, check_shape

GLOBAL = -1  # observer index of the global camera
_FAR = 1e6  # "no shadow" signed distance (m)


#: a camera half-angle in (0, π/2) rad
HalfAngle = Annotated[float, Range(gt=0, lt=math.pi / 2)]


class TrackingScene(NamedTuple):
    """Static scene parameters (hashable, so it can be a static argument).

    Defaults are the chapter's settings and the spec's [C] choices: ``dt`` 0.1 s, global
    camera 4 m above the origin, truncated pyramid with depth range
    ``[s_min, s_max] = [0.5, 3]`` m and half-angles 28.5° × 21.5° (57° × 43° field of
    view), occluder discs of radius 0.25 m, relative-sensor std 0.02 m at 1 m growing
    quadratically with distance, quadrotor velocity noise 0.1 m/s, target white
    acceleration 1 m/s².

    ``columns`` are static occluders, none by default: each ``(x, y, radius, height)`` (m)
    a vertical cylinder on the ground plane ``z = 0`` up to ``height``. The signed distance
    models a column as a stack of fixed horizontal discs of its radius every
    ``column_spacing`` metres (:func:`column_discs`); the ray cast and the collision cost
    use the cylinder itself. With ``columns = ()`` every function computes exactly what it
    did before columns existed.
    """

    num_robots: Count = 3
    dt: Positive = 0.1
    global_camera: tuple[Real, Real, Real] = (0.0, 0.0, 4.0)
    s_min: NonNegative = 0.5
    s_max: Positive = 3.0
    half_angle_x: HalfAngle = math.radians(28.5)
    half_angle_y: HalfAngle = math.radians(21.5)
    occluder_radius: NonNegative = 0.25
    sigma0: Positive = 0.02
    d_ref: Positive = 1.0
    velocity_std: NonNegative = 0.1
    target_accel_std: NonNegative = 1.0
    clamp_noise_at_near_plane: bool = False  # ablation, see block_noise_std
    columns: tuple[tuple[Real, Real, Positive, Positive], ...] = ()  # (x, y, radius, height)
    column_spacing: Positive = 0.1  # vertical spacing of a column's discs (m)

    def validate(self) -> TrackingScene:
        """Checks the team size, the sensor's depth range and the columns (run where a
        config builds it). Returns the scene, its ``columns`` as tuples of floats."""
        if isinstance(self.num_robots, bool) or not isinstance(self.num_robots, int):
            raise ValueError(f"`num_robots` must be an integer >= 1; got {self.num_robots!r}")
        if self.num_robots < 1:
            raise ValueError(f"`num_robots` must be >= 1; got {self.num_robots}")
        if not 0 <= self.s_min < self.s_max:
            raise ValueError(
                f"`s_min` and `s_max` must satisfy 0 <= s_min < s_max; got {self.s_min}, "
                f"{self.s_max}"
            )
        spacing = self.column_spacing
        if not _is_number(spacing) or not (math.isfinite(spacing) and spacing > 0):
            raise ValueError(f"`column_spacing` must be a finite number > 0; got {spacing!r}")
        columns = _check_columns(self.columns)
        return self if columns == self.columns else self._replace(columns=columns)


def _is_number(v) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(
        v, bool | np.bool_
    )


def _check_columns(columns) -> tuple[tuple[float, float, float, float], ...]:
    """``columns`` as a tuple of ``(x, y, radius, height)`` float tuples, or ValueError."""
    if not isinstance(columns, list | tuple):
        raise ValueError(
            f"`columns` must be a sequence of (x, y, radius, height) tuples; got {columns!r}"
        )
    out = []
    for i, col in enumerate(columns):
        if (
            not isinstance(col, list | tuple)
            or len(col) != 4
            or not all(_is_number(v) and math.isfinite(v) for v in col)
        ):
            raise ValueError(
                f"`columns` entry {i} must be 4 finite numbers (x, y, radius, height); got {col!r}"
            )
        x, y, r, h = (float(v) for v in col)
        if not (r > 0 and h > 0):
            raise ValueError(
                f"`columns` entry {i} must have radius > 0 and height > 0; got {col!r}"
            )
        out.append((x, y, r, h))
    return tuple(out)


class MeasurementBlocks(NamedTuple):
    """Static description of the potential measurement blocks.

    observer: [B] int, ``-1`` for the global camera else the quadrotor index.
    observed: [B] int, the quadrotor index or ``n`` for the target.
    occluders: [B, n] bool, which quadrotors may occlude the block (all but observer and
      observed; the target never occludes).
    """

    observer: np.ndarray
    observed: np.ndarray
    occluders: np.ndarray

    @property
    def num_blocks(self) -> int:
        return int(self.observer.shape[0])

    @property
    def target_blocks(self) -> np.ndarray:
        """Indices of the blocks that observe the target."""
        n = self.occluders.shape[1]
        return np.nonzero(self.observed == n)[0]


def state_dim(num_robots: int) -> int:
    """Joint state dimension ``3n + 4``."""
    return 3 * num_robots + 4


@functools.cache
def measurement_blocks(num_robots: int) -> MeasurementBlocks:
    """Blocks in the order: global→robots, global→target, robot i→robot j (i≠j, row-major),
    robot i→target."""
    n = int(num_robots)
    if n < 1:
        raise ValueError(f"`num_robots` must be >= 1; got {num_robots!r}.")
    observer, observed = [], []
    for j in range(n + 1):
        observer.append(GLOBAL)
        observed.append(j)
    for i in range(n):
        for j in range(n):
            if i != j:
                observer.append(i)
                observed.append(j)
    for i in range(n):
        observer.append(i)
        observed.append(n)
    observer = np.asarray(observer, dtype=np.int32)
    observed = np.asarray(observed, dtype=np.int32)
    k = np.arange(n)
    occluders = (k[None, :] != observer[:, None]) & (k[None, :] != observed[:, None])
    return MeasurementBlocks(observer, observed, occluders)


def _check_state(x, num_robots: int) -> None:
    check_shape("x", x, (state_dim(num_robots),))


def robot_positions(x: jax.Array, num_robots: int) -> jax.Array:
    """[3n + 4] joint state -> [n, 3] quadrotor positions."""
    return x[: 3 * num_robots].reshape(num_robots, 3)


def target_position(x: jax.Array, num_robots: int) -> jax.Array:
    """[3n + 4] joint state -> [3] target position on the ground plane ``[x, y, 0]``."""
    t = x[3 * num_robots : 3 * num_robots + 2]
    return jnp.concatenate([t, jnp.zeros((1,), t.dtype)])


def target_slice(num_robots: int) -> slice:
    """Indices of the target's planar position in the joint state."""
    return slice(3 * num_robots, 3 * num_robots + 2)


def motion(x: jax.Array, u: jax.Array, scene: TrackingScene) -> jax.Array:
    """Noise-free discrete dynamics (Eq. 3.3): [3n + 4], [3n] -> [3n + 4]."""
    n = scene.num_robots
    _check_state(x, n)
    check_shape("u", u, (3 * n,))
    dt = scene.dt
    robots = x[: 3 * n] + dt * u
    t = x[3 * n :]
    target = jnp.concatenate([t[:2] + dt * t[2:], t[2:]])
    return jnp.concatenate([robots, target])


def process_noise(scene: TrackingScene, dtype=jnp.float64) -> jax.Array:
    """[3n + 4, 3n + 4] process noise: ``(σ_v dt)² I`` per quadrotor (velocity noise
    integrated over one step), white-acceleration block for the target."""
    n, dt = scene.num_robots, scene.dt
    qr = (scene.velocity_std * dt) ** 2 * jnp.eye(3 * n, dtype=dtype)
    e2 = jnp.eye(2, dtype=dtype)
    qt = scene.target_accel_std**2 * jnp.block(
        [[dt**4 / 4 * e2, dt**3 / 2 * e2], [dt**3 / 2 * e2, dt**2 * e2]]
    )
    z = jnp.zeros((3 * n, 4), dtype)
    return jnp.block([[qr, z], [z.T, qt]])


def transition_matrix(scene: TrackingScene) -> np.ndarray:
    """[3n + 4, 3n + 4] constant Jacobian ``A = ∂f/∂x`` (identity for the quadrotors,
    the constant-velocity matrix for the target)."""
    n, dt = scene.num_robots, scene.dt
    a = np.eye(state_dim(n))
    a[3 * n, 3 * n + 2] = a[3 * n + 1, 3 * n + 3] = dt
    return a


def measurement_matrix(scene: TrackingScene) -> np.ndarray:
    """[3B, 3n + 4] constant Jacobian ``H = ∂h/∂x`` of the (linear) stacked measurement."""
    n = scene.num_robots
    blocks = measurement_blocks(n)
    h = np.zeros((3 * blocks.num_blocks, state_dim(n)))
    e3 = np.eye(3)
    for b, (i, j) in enumerate(zip(blocks.observer, blocks.observed, strict=True)):
        rows = slice(3 * b, 3 * b + 3)
        if j < n:
            h[rows, 3 * j : 3 * j + 3] = e3
        else:
            h[rows, 3 * n : 3 * n + 2] = e3[:, :2]
        if i != GLOBAL:
            h[rows, 3 * i : 3 * i + 3] -= e3
    return h


def points(x: jax.Array, num_robots: int) -> jax.Array:
    """[n + 1, 3]: quadrotor positions then the target's ground position."""
    return jnp.concatenate([robot_positions(x, num_robots), target_position(x, num_robots)[None]])


@functools.cache
def _selection(num_robots: int):
    """Constant 0/1 matrices picking each block's observed point and observer camera out of
    :func:`points` (matrix products instead of gathers: their reverse mode is a dense
    product, not a scatter)."""
    blocks = measurement_blocks(num_robots)
    b = blocks.num_blocks
    s_obs = np.zeros((b, num_robots + 1))
    s_obs[np.arange(b), blocks.observed] = 1.0
    is_global = blocks.observer == GLOBAL
    s_cam = np.zeros((b, num_robots + 1))
    s_cam[np.nonzero(~is_global)[0], blocks.observer[~is_global]] = 1.0
    return s_obs, s_cam, is_global.astype(np.float64)


def block_geometry(x: jax.Array, scene: TrackingScene):
    """Camera centres [B, 3] and observed points [B, 3] of every measurement block."""
    n = scene.num_robots
    s_obs, s_cam, is_global = _selection(n)
    pts = points(x, n)
    cg = jnp.asarray(scene.global_camera, dtype=x.dtype)
    cams = jnp.asarray(s_cam, x.dtype) @ pts + jnp.asarray(is_global, x.dtype)[:, None] * cg[None]
    return cams, jnp.asarray(s_obs, x.dtype) @ pts


def measure(x: jax.Array, scene: TrackingScene) -> jax.Array:
    """Noise-free stacked measurement ``h(x)`` [3B] (Eq. 3.4): absolute blocks give the
    observed world position, relative blocks the offset from the observing quadrotor."""
    n = scene.num_robots
    _check_state(x, n)
    blocks = measurement_blocks(n)
    cams, obs = block_geometry(x, scene)
    anchor = jnp.where((blocks.observer == GLOBAL)[:, None], 0.0, cams)
    return (obs - anchor).reshape(-1)


def _max_of(terms) -> jax.Array:
    """Elementwise maximum of a short list of equally shaped arrays.

    A chain of ``jnp.maximum`` rather than ``jnp.max`` over a stacked axis: with jax
    0.10.2 on CPU, the reverse-mode derivative of the stacked reduction came out NaN
    inside ``lax.scan`` under jit (it is finite eagerly); the pairwise form is exact.
    """
    return functools.reduce(jnp.maximum, terms)


def _max_last(x: jax.Array) -> jax.Array:
    """Maximum over the last axis [..., k] -> [...], for long axes (the column discs).

    The value is the entry at ``argmax`` picked by a constant one-hot mask, so every
    derivative is that of a linear selection (the subgradient of the first maximal entry).
    ``jnp.max``'s own derivative divides by the number of entries equal to the maximum;
    inside ``lax.scan`` that count came out 0 in the compiled forward pass (checked on the
    frustum's faces with jax 0.10.2 on CPU), hence the NaN noted at :func:`_max_of`. Here
    there is no division, and unlike a chain of ``k − 1`` maxima the program size does not
    grow with ``k``.
    """
    pick = jax.nn.one_hot(jnp.argmax(x, axis=-1), x.shape[-1], dtype=x.dtype)
    return jnp.sum(x * jax.lax.stop_gradient(pick), axis=-1)


def _safe_norm(v: jax.Array, axis=-1) -> jax.Array:
    sq = jnp.sum(v * v, axis=axis)
    safe = jnp.where(sq > 0, sq, 1.0)
    return jnp.where(sq > 0, jnp.sqrt(safe), 0.0)


def block_noise_std(x: jax.Array, scene: TrackingScene) -> jax.Array:
    """[B] per-block noise std ``σ₀ (d / d_ref)²`` with ``d`` the camera-to-object distance.

    With ``scene.clamp_noise_at_near_plane`` the law uses ``max(d, s_min)``. Visible
    points have ``d ≥ s_min``, so real measurements are unaffected; only the planner's
    sigmoid-weighted gain ``δ²/σ² ∝ δ²/d⁴`` stops growing below the near plane, where a
    quadrotor can otherwise park, predicted "partly visible" while truly blind. Off by
    default: on the default figure-eight runs it raised the average error (3 robots
    0.00112 → 0.00193 m², 5 robots 0.00202 → 0.00576 m², 2 runs each)."""
    cams, obs = block_geometry(x, scene)
    d = _safe_norm(obs - cams)
    if scene.clamp_noise_at_near_plane:
        d = jnp.maximum(d, scene.s_min)
    return scene.sigma0 * (d / scene.d_ref) ** 2


def measurement_noise(x: jax.Array, scene: TrackingScene) -> jax.Array:
    """[3B, 3B] diagonal measurement covariance at state ``x`` (quartic in distance)."""
    std = jnp.repeat(block_noise_std(x, scene), 3)
    return jnp.diag(std**2)


def frustum_signed_distance(p: jax.Array, c: jax.Array, scene: TrackingScene) -> jax.Array:
    """Signed distance of point ``p`` [..., 3] to the truncated view pyramid of a
    down-looking camera at ``c`` [..., 3] (broadcasting): the max of the six signed
    face-plane distances (negative inside, exact inside; outside a lower bound near edges
    and corners). Returns [...]."""
    s = c[..., 2] - p[..., 2]
    tx, ty = math.tan(scene.half_angle_x), math.tan(scene.half_angle_y)
    near = scene.s_min - s
    far = s - scene.s_max
    dx = p[..., 0] - c[..., 0]
    dy = p[..., 1] - c[..., 1]
    faces = [
        near,
        far,
        (dx - s * tx) / math.sqrt(1 + tx * tx),
        (-dx - s * tx) / math.sqrt(1 + tx * tx),
        (dy - s * ty) / math.sqrt(1 + ty * ty),
        (-dy - s * ty) / math.sqrt(1 + ty * ty),
    ]
    return _max_of(faces)


def shadow_signed_distances(
    p: jax.Array, c: jax.Array, occluders: jax.Array, radius
) -> tuple[jax.Array, jax.Array]:
    """Signed distances of ``p`` [..., 3] to the shadows of disc occluders [..., k, 3]
    cast from the camera ``c`` [..., 3] onto the plane ``z = p_z``.

    ``radius`` is one disc radius ρ for all (a Python number) or per-occluder radii
    ``ρ_k`` (an array broadcastable to [..., k], e.g. [k]).

    Returns ``(sd [..., k], active [..., k] bool)``: ``sd = ‖p_xy − o_k‖ − λ_k ρ_k``
    (negative inside the shadow) with magnification ``λ_k = (c_z − p_z)/(c_z − o_z)`` and
    centre ``o_k = c_xy + λ_k (occ_xy − c_xy)``; a disc is active only strictly between
    the observed altitude and the camera.
    """
    p, c = p[..., None, :], c[..., None, :]
    oz = occluders[..., 2]
    active = (p[..., 2] < oz) & (oz < c[..., 2])
    denom = jnp.where(active, c[..., 2] - oz, 1.0)
    lam = (c[..., 2] - p[..., 2]) / denom
    centre = c[..., :2] + lam[..., None] * (occluders[..., :2] - c[..., :2])
    if not isinstance(radius, int | float):  # per-occluder radii: explicit broadcast
        radius = jnp.broadcast_to(jnp.asarray(radius, lam.dtype), lam.shape)
    sd = _safe_norm(p[..., :2] - centre) - lam * radius
    return sd, active


@functools.cache
def _column_stack(columns: tuple, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    centres, radii = [], []
    for x, y, r, h in columns:
        z = spacing * (np.arange(int(math.ceil(h / spacing)) + 1) + 0.5)
        z = np.append(z[z < h - 1e-6 * spacing], h)
        centres.append(np.stack([np.full_like(z, x), np.full_like(z, y), z], axis=1))
        radii.append(np.full_like(z, r))
    if not columns:
        centres, radii = [np.zeros((0, 3))], [np.zeros((0,))]
    out = np.concatenate(centres), np.concatenate(radii)
    for a in out:
        a.setflags(write=False)
    return out


def _columns_of(scene: TrackingScene) -> tuple[tuple[float, float, float, float], ...]:
    return _check_columns(scene.columns)


def column_discs(scene: TrackingScene) -> np.ndarray:
    """[K, 3] centres of the fixed discs that model the scene's columns (static, cached,
    read-only): for each column ``(x, y, ρ, h)`` discs at ``(x, y, z)`` with
    ``z = s/2, 3s/2, …`` below ``h`` (``s = scene.column_spacing``) and one at ``z = h``
    (the top). ``K = 0`` without columns.

    The stack's shadow is the cylinder's up to scallops between neighbouring discs and the
    uncovered slice ``0 ≤ z < s/2`` at the foot (a disc at ``z = 0`` would never be
    active for a ground point). Against :func:`column_ray_hits`, the signs agree on over
    99.8 % of in-frustum target blocks around a 0.15 m column with ``s = 0.1`` (the
    disagreements within 1 cm of the shadow boundary); ground points inside the column's
    footprint, near its camera-side edge, may read visible."""
    return _column_stack(_columns_of(scene), float(scene.column_spacing))[0]


def column_disc_radii(scene: TrackingScene) -> np.ndarray:
    """[K] radii of the discs of :func:`column_discs` (each its column's radius)."""
    return _column_stack(_columns_of(scene), float(scene.column_spacing))[1]


def column_shadow_signed_distance(p: jax.Array, c: jax.Array, scene: TrackingScene) -> jax.Array:
    """Shadow term of the scene's columns: ``max_k active_k (−sd_k(p))`` over the column
    discs (:func:`column_discs`, :func:`shadow_signed_distances`) for points ``p`` [..., 3]
    seen from cameras ``c`` [..., 3]. Returns [...]: positive inside some disc's shadow,
    ``−1e6`` where no disc lies between the point and the camera (or no columns)."""
    discs, radii = column_discs(scene), column_disc_radii(scene)
    batch = p.shape[:-1]
    if discs.shape[0] == 0:
        return jnp.full(batch, -_FAR, p.dtype)
    occ = jnp.broadcast_to(jnp.asarray(discs, p.dtype), (*batch, *discs.shape))
    sd_k, active = shadow_signed_distances(p, c, occ, jnp.asarray(radii, p.dtype))
    # a finite "no shadow" floor (as in point_signed_distance) and a division-free max
    return _max_last(jnp.where(active, -sd_k, -_FAR))


def point_signed_distance(
    p: jax.Array,
    c: jax.Array,
    occluders: jax.Array,
    mask: jax.Array,
    scene: TrackingScene,
) -> jax.Array:
    """Signed distance of ``p`` [..., 3] to the visible region of camera ``c`` [..., 3]
    with disc occluders [..., k, 3] (``mask`` [..., k] selects which may occlude):
    ``max(sd_F(p), max_k active (−sd_k(p)))``. Returns [...]; negative = visible."""
    sd_f = frustum_signed_distance(p, c, scene)
    if occluders.shape[-2] == 0:
        return sd_f
    sd_k, active = shadow_signed_distances(p, c, occluders, scene.occluder_radius)
    live = active & mask
    # a finite "no shadow" floor and a chain of maxima (see _max_of) keep gradients finite
    shadow = _max_of([s for s in jnp.moveaxis(jnp.where(live, -sd_k, -_FAR), -1, 0)])
    return jnp.maximum(sd_f, shadow)


def visibility_signed_distance(
    x: jax.Array, scene: TrackingScene, occlusions: bool = True
) -> jax.Array:
    """[B] signed distance of every block's observed point to the observer's visible region
    (:func:`point_signed_distance`): negative when visible, positive when outside the
    frustum or inside an occlusion shadow, of a quadrotor's disc or of a column's
    (:func:`column_shadow_signed_distance`; the same ``max(sd_F, max_k active (−sd_k))``
    form over both sets of discs). ``occlusions=False`` drops every shadow term, the
    quadrotors' and the columns' alike (the "no occlusion reasoning" ablation: the
    frustum-only model).
    """
    n = scene.num_robots
    _check_state(x, n)
    blocks = measurement_blocks(n)
    cams, obs = block_geometry(x, scene)
    if not occlusions or n == 1:
        sd = frustum_signed_distance(obs, cams, scene)
    else:
        robots = jnp.broadcast_to(robot_positions(x, n)[None], (blocks.num_blocks, n, 3))
        sd = point_signed_distance(obs, cams, robots, jnp.asarray(blocks.occluders), scene)
    if occlusions and scene.columns:
        sd = jnp.maximum(sd, column_shadow_signed_distance(obs, cams, scene))
    return sd


def availability(
    x: jax.Array,
    scene: TrackingScene,
    kappa: float = 10.0,
    occlusions: bool = True,
    margin: float = 0.0,
) -> jax.Array:
    """[B] sigmoid availability (Eq. 3.7) ``1 / (1 + exp(κ (sd + margin)))``: ≈1 visible,
    0.5 on the boundary (``margin`` metres inside it), ≈0 hidden."""
    return jax.nn.sigmoid(-kappa * (visibility_signed_distance(x, scene, occlusions) + margin))


def ray_cast_visible(
    p: jax.Array,
    c: jax.Array,
    occluders: jax.Array,
    mask: jax.Array,
    scene: TrackingScene,
    radii=None,
) -> jax.Array:
    """Exact visibility by ray casting: ``p`` [3] inside the frustum of ``c`` [3] and the
    segment ``c → p`` misses every masked occluder disc [k, 3] (``mask`` [k] bool) of
    radius ``scene.occluder_radius`` (or ``radii`` [k]). Returns a bool scalar.

    Independent of :func:`visibility_signed_distance` (it intersects the ray with each
    disc's own plane instead of projecting shadows), so the two can check each other.
    The scene's columns are not tested here (:func:`column_ray_hits`,
    :func:`ray_cast_visible_scene`).
    """
    radius = scene.occluder_radius if radii is None else radii
    s = c[2] - p[2]
    inside = (
        (s >= scene.s_min)
        & (s <= scene.s_max)
        & (jnp.abs(p[0] - c[0]) <= s * math.tan(scene.half_angle_x))
        & (jnp.abs(p[1] - c[1]) <= s * math.tan(scene.half_angle_y))
    )
    oz = occluders[:, 2]
    crosses = (p[2] < oz) & (oz < c[2])
    t = (c[2] - oz) / jnp.where(s != 0, s, 1.0)
    hit_xy = c[None, :2] + t[:, None] * (p[None, :2] - c[None, :2])
    hit = crosses & (jnp.linalg.norm(hit_xy - occluders[:, :2], axis=1) < radius)
    return inside & ~jnp.any(hit & mask)


def column_ray_hits(p: jax.Array, c: jax.Array, scene: TrackingScene) -> jax.Array:
    """Whether the segment ``c → p`` (``p``, ``c`` [..., 3]) meets a column cylinder
    (closed solid ``‖q_xy − a‖ ≤ ρ``, ``0 ≤ q_z ≤ h``) in an interval of positive length.
    Returns [...] bool; all False without columns.

    Exact and independent of the disc stack of :func:`column_discs`: with
    ``q(t) = c + t (p − c)`` it solves the horizontal quadratic ``‖q_xy(t) − a‖² = ρ²``
    for the interval where the line is inside the infinite cylinder, clips it to
    ``t ∈ [0, 1]`` and to the ``t`` where ``0 ≤ q_z(t) ≤ h``, and reports a non-empty
    intersection (a tangent ray, touching at one point, is no hit).
    """
    cols = np.asarray(_columns_of(scene), dtype=np.float64).reshape(-1, 4)
    batch = p.shape[:-1]
    if cols.shape[0] == 0:
        return jnp.zeros(batch, bool)
    shape = (*batch, cols.shape[0])
    ax, ay, rho, h = (jnp.broadcast_to(jnp.asarray(v, p.dtype), shape) for v in cols.T)
    dx, dy, dz = (p[..., i : i + 1] - c[..., i : i + 1] for i in range(3))  # [..., 1]
    cz = c[..., 2:3]
    ex, ey = c[..., 0:1] - ax, c[..., 1:2] - ay  # [..., C]
    qa = dx * dx + dy * dy
    qb = dx * ex + dy * ey
    qc = ex * ex + ey * ey - rho * rho
    disc = qb * qb - qa * qc
    moving = qa > 0
    safe_a = jnp.where(moving, qa, 1.0)
    root = jnp.sqrt(jnp.maximum(disc, 0.0))
    inf = jnp.inf
    crossing = moving & (disc > 0)
    t0 = jnp.where(crossing, (-qb - root) / safe_a, jnp.where(~moving & (qc <= 0), -inf, inf))
    t1 = jnp.where(crossing, (-qb + root) / safe_a, jnp.where(~moving & (qc <= 0), inf, -inf))
    sloped = dz != 0
    safe_dz = jnp.where(sloped, dz, 1.0)
    ta, tb = -cz / safe_dz, (h - cz) / safe_dz
    level_in = (cz >= 0) & (cz <= h)
    z0 = jnp.where(sloped, jnp.minimum(ta, tb), jnp.where(level_in, -inf, inf))
    z1 = jnp.where(sloped, jnp.maximum(ta, tb), jnp.where(level_in, inf, -inf))
    lo = jnp.maximum(jnp.maximum(t0, z0), 0.0)
    hi = jnp.minimum(jnp.minimum(t1, z1), 1.0)
    return jnp.any(lo < hi, axis=-1)


def ray_cast_visible_scene(x: jax.Array, scene: TrackingScene) -> jax.Array:
    """[B] bool exact visibility of every block at state ``x`` [3n + 4] by ray casting:
    frustum membership, the quadrotor discs that may occlude the block
    (:func:`ray_cast_visible`) and the column cylinders (:func:`column_ray_hits`). The
    exact counterpart of ``visibility_signed_distance(x, scene) < 0``."""
    n = scene.num_robots
    _check_state(x, n)
    blocks = measurement_blocks(n)
    cams, obs = block_geometry(x, scene)
    robots = jnp.broadcast_to(robot_positions(x, n)[None], (blocks.num_blocks, n, 3))
    vis = jax.vmap(lambda p, c, o, m: ray_cast_visible(p, c, o, m, scene))(
        obs, cams, robots, jnp.asarray(blocks.occluders)
    )
    return vis & ~column_ray_hits(obs, cams, scene)


def column_collision_cost(x: jax.Array, scene: TrackingScene, clearance: float) -> jax.Array:
    """Scalar penalty for quadrotors inside the columns' safety cylinders:
    ``Σ_i Σ_c g_c(z_i) max((ρ_c + clearance)² − ‖p_i,xy − a_c‖², 0)`` for the quadrotor
    positions ``p_i`` of ``x`` [3n + 4] and columns ``(a_c, ρ_c, h_c)``.

    The height gate ``g_c(z) = clip((h_c + clearance − z) / clearance, 0, 1)`` is 1 up to
    the column's top, falls linearly to 0 at ``clearance`` above it and is 0 higher up:
    continuous, so a planner flying over a column sees no jump and is pushed up as well
    as out (with ``clearance = 0`` it is the step ``z < h_c``). ``clearance`` (m, ≥ 0) is
    a static Python number. Zero (a constant) without columns.
    """
    n = scene.num_robots
    _check_state(x, n)
    clearance = float(clearance)
    if not (math.isfinite(clearance) and clearance >= 0):
        raise ValueError(f"`clearance` must be a finite number >= 0; got {clearance!r}")
    cols = np.asarray(_columns_of(scene), dtype=np.float64).reshape(-1, 4)
    if cols.shape[0] == 0:
        return jnp.zeros((), x.dtype)
    pos = robot_positions(x, n)
    axis = jnp.asarray(cols[None, :, :2], x.dtype)  # [1, C, 2]
    reach = jnp.asarray((cols[None, :, 2] + clearance) ** 2, x.dtype)  # [1, C]
    top = jnp.asarray(cols[None, :, 3], x.dtype)  # [1, C]
    d2 = jnp.sum((pos[:, None, :2] - axis) ** 2, axis=-1)  # [n, C]
    z = pos[:, 2:3]  # [n, 1]
    if clearance > 0:
        gate = jnp.clip((top + clearance - z) / clearance, 0.0, 1.0)
    else:
        gate = (z < top).astype(x.dtype)
    return jnp.sum(gate * jnp.maximum(reach - d2, 0.0))


def true_visibility(x: jax.Array, scene: TrackingScene) -> jax.Array:
    """[B] bool: which blocks the simulator delivers at the true state (``sd < 0``, with
    every occluder: quadrotors and columns)."""
    return visibility_signed_distance(x, scene, occlusions=True) < 0


# ---------------------------------------------------------------------------------------
# Scenario helpers: initial team configuration, scripted target trajectories.


def initial_robot_positions(num_robots: int, radius: float = 0.4) -> np.ndarray:
    """[n, 3] spec §5.1: altitudes evenly spaced in [1.1, 2.8] m (top first), horizontally
    on a 0.4 m circle at equal angles; one robot sits at (0, 0, 1.95)."""
    n = int(num_robots)
    if n == 1:
        return np.array([[0.0, 0.0, 1.95]])
    z = np.linspace(2.8, 1.1, n)
    a = 2 * np.pi * np.arange(n) / n
    return np.stack([radius * np.cos(a), radius * np.sin(a), z], axis=1)


def figure_eight(num_steps: int = 200, dt: float = 0.1, period: float = 20.0) -> np.ndarray:
    """[T + 1, 2] target positions ``x = 2 sin(2πt/P)``, ``y = sin(4πt/P)``."""
    t = dt * np.arange(num_steps + 1)
    return np.stack([2 * np.sin(2 * np.pi * t / period), np.sin(4 * np.pi * t / period)], 1)


def spiral(num_steps: int = 400, dt: float = 0.1, duration: float = 40.0) -> np.ndarray:
    """[T + 1, 2] Archimedean spiral from the origin: ``r = 0.8 t/D``, angle ``6π t/D``."""
    t = dt * np.arange(num_steps + 1)
    r, a = 0.8 * t / duration, 6 * np.pi * t / duration
    return np.stack([r * np.cos(a), r * np.sin(a)], 1)


def random_walk(seed: int, num_steps: int = 400, step: float = 0.03) -> np.ndarray:
    """[T + 1, 2] random walk from the origin with fixed step length and uniform heading."""
    a = np.random.default_rng(seed).uniform(0, 2 * np.pi, num_steps)
    steps = step * np.stack([np.cos(a), np.sin(a)], 1)
    return np.concatenate([np.zeros((1, 2)), np.cumsum(steps, 0)])


def target_states(positions: np.ndarray, dt: float = 0.1) -> np.ndarray:
    """[T + 1, 2] positions -> [T + 1, 4] ``[x, y, v_x, v_y]`` (forward differences; the
    last velocity repeats)."""
    positions = np.asarray(positions, dtype=np.float64)
    if positions.ndim != 2 or positions.shape[1] != 2 or positions.shape[0] < 2:
        raise ValueError(f"`positions` must have shape (T + 1 >= 2, 2); got {positions.shape}.")
    v = np.diff(positions, axis=0) / dt
    v = np.concatenate([v, v[-1:]])
    return np.concatenate([positions, v], axis=1)


TARGETS = ("figure_eight", "spiral", "random_walk")


def target_trajectory(name: str, num_steps: int, dt: float = 0.1, seed: int = 0) -> np.ndarray:
    """[T + 1, 4] scripted target states by name (``figure_eight``, ``spiral``,
    ``random_walk``)."""
    if name == "figure_eight":
        pos = figure_eight(num_steps, dt)
    elif name == "spiral":
        pos = spiral(num_steps, dt)
    elif name == "random_walk":
        pos = random_walk(seed, num_steps)
    else:
        raise ValueError(f"`target` must be one of {TARGETS}; got {name!r}.")
    return target_states(pos, dt)
