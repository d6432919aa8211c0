"""Quadrotor team + target models: Jacobians, view pyramid, occlusion shadows, signed
distance against an exact ray-casting visibility test."""

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.systems import multirobot as mr

SCENE = mr.TrackingScene()


def _state(robots, target=(0.0, 0.0, 0.0, 0.0)):
    return jnp.concatenate([jnp.asarray(robots, jnp.float64).reshape(-1), jnp.asarray(target)])


def test_blocks_count_and_occluders():
    for n in (1, 3, 5):
        b = mr.measurement_blocks(n)
        assert b.num_blocks == n * n + n + 1
        # observer and observed never occlude their own block
        for k in range(b.num_blocks):
            if b.observer[k] >= 0:
                assert not b.occluders[k, b.observer[k]]
            if b.observed[k] < n:
                assert not b.occluders[k, b.observed[k]]
        assert len(b.target_blocks) == n + 1


def test_constant_jacobians_match_autodiff():
    x = _state(mr.initial_robot_positions(3), (0.3, -0.2, 0.5, 0.1))
    u = jnp.linspace(-1, 1, 9)
    h = jax.jacfwd(lambda x: mr.measure(x, SCENE))(x)
    a = jax.jacfwd(lambda x: mr.motion(x, u, SCENE))(x)
    np.testing.assert_allclose(h, mr.measurement_matrix(SCENE), atol=0)
    np.testing.assert_allclose(a, mr.transition_matrix(SCENE), atol=0)
    # relative measurement = observed minus observer; absolute = world position
    z = mr.measure(x, SCENE).reshape(-1, 3)
    np.testing.assert_allclose(z[0], x[:3])
    np.testing.assert_allclose(z[3], jnp.array([0.3, -0.2, 0.0]))
    np.testing.assert_allclose(z[4], x[3:6] - x[:3])


def test_noise_is_quartic_in_distance():
    # robot 0 at 2 m above the target: std 0.02 * 2^2 = 0.08 m on the robot0->target block
    x = _state([[0, 0, 2.0], [1, 0, 1.0], [-1, 0, 1.0]])
    std = mr.block_noise_std(x, SCENE)
    b = mr.measurement_blocks(3)
    k = int(np.nonzero((b.observer == 0) & (b.observed == 3))[0][0])
    np.testing.assert_allclose(std[k], 0.08, rtol=1e-12)
    r = mr.measurement_noise(x, SCENE)
    np.testing.assert_allclose(np.diag(r)[3 * k : 3 * k + 3], 0.08**2)
    # below the near plane: quartic by default, clamped at s_min in the ablation
    x_low = _state([[0, 0, 0.3], [1, 0, 1.0], [-1, 0, 1.0]])
    np.testing.assert_allclose(mr.block_noise_std(x_low, SCENE)[k], 0.02 * 0.3**2)
    clamped = SCENE._replace(clamp_noise_at_near_plane=True)
    np.testing.assert_allclose(mr.block_noise_std(x_low, clamped)[k], 0.02 * SCENE.s_min**2)


def test_process_noise_blocks():
    q = np.asarray(mr.process_noise(SCENE))
    np.testing.assert_allclose(q[:9, :9], 1e-4 * np.eye(9))
    np.testing.assert_allclose(q[9, 11], 0.1**3 / 2)
    assert np.all(np.linalg.eigvalsh(q) > -1e-15)  # white acceleration: PSD, rank 2


def _frustum_member(p, c):
    s = c[2] - p[2]
    return (
        SCENE.s_min <= s <= SCENE.s_max
        and abs(p[0] - c[0]) <= s * math.tan(SCENE.half_angle_x)
        and abs(p[1] - c[1]) <= s * math.tan(SCENE.half_angle_y)
    )


def test_frustum_distance_is_exact_inside(rng):
    """Inside, |sd| is the distance to the boundary: the ball of radius |sd| fits, and a
    point just beyond |sd| along some direction leaves the pyramid."""
    c = np.array([0.3, -0.2, 3.0])
    dirs = rng.normal(size=(400, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    checked = 0
    for _ in range(40):
        p = c + np.array([rng.uniform(-1, 1), rng.uniform(-0.8, 0.8), -rng.uniform(0.6, 2.9)])
        if not _frustum_member(p, c):
            continue
        sd = float(mr.frustum_signed_distance(jnp.asarray(p), jnp.asarray(c), SCENE))
        assert sd < 0
        r = -sd
        assert all(_frustum_member(p + 0.999 * r * d, c) for d in dirs)
        # the nearest face's outward normal: probe the six candidate normals
        tx, ty = math.tan(SCENE.half_angle_x), math.tan(SCENE.half_angle_y)
        normals = [
            (0, 0, 1),
            (0, 0, -1),
            (1, 0, tx),
            (-1, 0, tx),
            (0, 1, ty),
            (0, -1, ty),
        ]
        normals = [np.asarray(v, float) / np.linalg.norm(v) for v in normals]
        assert any(not _frustum_member(p + 1.001 * r * nv, c) for nv in normals)
        checked += 1
    assert checked > 10


def _random_configs(rng, num):
    c = np.stack([rng.uniform(-1, 1, num), rng.uniform(-1, 1, num), rng.uniform(1.0, 4.0, num)], 1)
    p = np.stack(
        [
            c[:, 0] + rng.uniform(-2, 2, num),
            c[:, 1] + rng.uniform(-2, 2, num),
            c[:, 2] - rng.uniform(-0.5, 3.5, num),
        ],
        1,
    )
    # occluders mostly between camera and point, near the line of sight
    t = rng.uniform(-0.1, 1.1, (num, 4))
    occ = c[:, None] + t[..., None] * (p - c)[:, None] + rng.normal(0, 0.3, (num, 4, 3))
    mask = np.arange(4)[None] < rng.integers(0, 5, num)[:, None]
    return p, c, occ, mask


def test_signed_distance_sign_agrees_with_ray_casting(rng):
    p, c, occ, mask = _random_configs(rng, 100_000)
    sd = jax.jit(jax.vmap(lambda *a: mr.point_signed_distance(*a, SCENE)))(p, c, occ, mask)
    vis = jax.jit(jax.vmap(lambda *a: mr.ray_cast_visible(*a, SCENE)))(p, c, occ, mask)
    sd, vis = np.asarray(sd), np.asarray(vis)
    clear = np.abs(sd) > 1e-6
    assert clear.mean() > 0.99
    np.testing.assert_array_equal(sd[clear] < 0, vis[clear])
    # the sample holds all three cases: visible, outside, in a shadow
    assert vis.mean() > 0.05
    in_fov = np.asarray(jax.vmap(lambda a, b: mr.frustum_signed_distance(a, b, SCENE))(p, c)) < 0
    assert np.sum(in_fov & ~vis) > 1000


def test_signed_distance_signs_in_a_shadow():
    # global camera at 4 m, occluder robot 0 at 2 m right above robot 1 at 1.5 m
    x = _state([[0.0, 0.0, 2.0], [0.05, 0.0, 1.5]], (1.2, 0.0, 0, 0))
    scene = SCENE._replace(num_robots=2)
    b = mr.measurement_blocks(2)
    sd = np.asarray(mr.visibility_signed_distance(x, scene))
    sd_free = np.asarray(mr.visibility_signed_distance(x, scene, occlusions=False))
    g1 = int(np.nonzero((b.observer == -1) & (b.observed == 1))[0][0])
    g0 = int(np.nonzero((b.observer == -1) & (b.observed == 0))[0][0])
    assert sd_free[g1] < 0 < sd[g1]  # inside the frustum but in robot 0's shadow
    # shadow radius on z = 1.5 is λρ = 1.25 * 0.25; centre at (0, 0): sd = λρ − 0.05
    np.testing.assert_allclose(sd[g1], 1.25 * 0.25 - 0.05, rtol=1e-12)
    assert sd[g0] < 0  # robot 0 itself is visible
    gt = int(np.nonzero((b.observer == -1) & (b.observed == 2))[0][0])
    assert sd[gt] > 0  # the target at depth 4 m is beyond the 3 m pyramid
    # moving robot 1 out of the shadow makes it visible again
    x2 = x.at[3].set(0.6)
    assert float(mr.visibility_signed_distance(x2, scene)[g1]) < 0


def test_signed_distance_continuous_along_lines():
    """sd is continuous along straight-line motions except at gating events (an occluder
    crossing the altitude of the observer or of a camera).

    Continuity is tested by refinement: every step larger than twice the motion is split
    into 50 sub-steps; a jump keeps a sub-step about as large as the step, a continuous
    (even steep, near a shadow's pole) function shrinks it."""
    scene = SCENE
    rng = np.random.default_rng(7)  # own stream: independent of the other tests' draws
    x0 = _state(mr.initial_robot_positions(3), (0.1, 0.1, 0, 0))
    f = jax.jit(jax.vmap(lambda x: mr.visibility_signed_distance(x, scene)))
    pts_fn = jax.jit(jax.vmap(lambda x: mr.points(x, 3)))
    ts = np.linspace(0.0, 1.0, 2001)
    refined = 0
    for _ in range(8):
        d = rng.normal(size=13) * 0.5
        d[11:] = 0.0
        xs = x0[None] + ts[:, None] * d[None]
        sd = np.asarray(f(xs))
        step = np.abs(np.diff(sd, axis=0))
        move = np.linalg.norm(d) / 2000
        z = np.asarray(pts_fn(xs))[:, :, 2]
        zz = np.concatenate([z, np.full((len(z), 1), 4.0)], 1)
        order_change = np.any(
            np.diff(np.sign(zz[:, :, None] - zz[:, None, :]), axis=0) != 0, axis=(1, 2)
        )
        big = (step > 2.0 * move) & ~order_change[:, None]
        rows = np.unique(np.nonzero(big)[0])
        if len(rows) == 0:
            continue
        sub_t = ts[rows, None] + np.linspace(0.0, 1.0, 51)[None] * (ts[1] - ts[0])
        sub_sd = np.asarray(f(x0[None] + sub_t.reshape(-1, 1) * d[None]))
        sub_step = np.abs(np.diff(sub_sd.reshape(len(rows), 51, -1), axis=1)).max(axis=1)
        ratio = np.where(big[rows], sub_step / np.where(big[rows], step[rows], 1.0), 0.0)
        refined += int(big.sum())
        assert ratio.max() < 0.5, ratio.max()
    assert refined > 0  # the lines do pass steep regions, so the refinement is exercised


def test_availability_sigmoid_values():
    x = _state(mr.initial_robot_positions(3))
    sd = mr.visibility_signed_distance(x, SCENE)
    a = mr.availability(x, SCENE, kappa=10.0)
    np.testing.assert_allclose(a, 1 / (1 + np.exp(10 * np.asarray(sd))), rtol=1e-12)
    assert np.all((a > 0.5) == (np.asarray(sd) < 0))


def test_gradients_finite_on_random_states(rng):
    g = jax.jit(jax.vmap(jax.jacrev(lambda x: mr.availability(x, SCENE))))
    xs = []
    for _ in range(200):
        r = mr.initial_robot_positions(3) + rng.normal(0, 0.5, (3, 3))
        xs.append(_state(r, (*rng.uniform(-2, 2, 2), 0, 0)))
    # include exact ties: robots vertically aligned over the target
    xs.append(_state([[0, 0, 2.8], [0, 0, 1.95], [0, 0, 1.1]]))
    jac = np.asarray(g(jnp.stack(xs)))
    assert np.all(np.isfinite(jac))


@pytest.mark.parametrize("name", mr.TARGETS)
def test_target_trajectories(name):
    traj = mr.target_trajectory(name, 400, seed=3)
    chex.assert_shape(traj, (401, 4))
    np.testing.assert_allclose(traj[0, :2], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.diff(traj[:, :2], axis=0) / 0.1, traj[:-1, 2:])
    if name == "random_walk":
        np.testing.assert_allclose(np.linalg.norm(np.diff(traj[:, :2], axis=0), axis=1), 0.03)
    if name == "spiral":
        assert 0.75 < np.max(np.abs(traj[:, :2])) <= 0.8 + 1e-12


def test_bad_input():
    with pytest.raises(ValueError, match="`x`"):
        mr.measure(jnp.zeros(12), SCENE)
    with pytest.raises(ValueError, match="`u`"):
        mr.motion(jnp.zeros(13), jnp.zeros(6), SCENE)
    with pytest.raises(ValueError, match="`target`"):
        mr.target_trajectory("circle", 10)
    with pytest.raises(ValueError, match="`num_robots`"):
        mr.measurement_blocks(0)
    with pytest.raises(ValueError, match="`positions`"):
        mr.target_states(np.zeros((5, 3)))


# ---------------------------------------------------------------------------------------
# Static columns: disc-stack shadows against the exact cylinder ray cast.

COLUMN = (1.0, 0.0, 0.15, 3.5)
COL_SCENE = mr.TrackingScene(columns=(COLUMN,)).validate()


@pytest.fixture(scope="module")
def column_fns():
    """One compiled function per quantity, evaluated on whole batches of states."""
    return {
        "sd": jax.jit(jax.vmap(lambda x: mr.visibility_signed_distance(x, COL_SCENE))),
        "fov": jax.jit(
            jax.vmap(lambda x: mr.visibility_signed_distance(x, COL_SCENE, occlusions=False))
        ),
        "ray": jax.jit(jax.vmap(lambda x: mr.ray_cast_visible_scene(x, COL_SCENE))),
        "ray_free": jax.jit(jax.vmap(lambda x: mr.ray_cast_visible_scene(x, SCENE))),
    }


def test_per_occluder_radii_agree_with_ray_casting(rng):
    """``shadow_signed_distances`` with one radius per disc against ``ray_cast_visible``
    with the same ``radii``."""
    p, c, occ, mask = _random_configs(rng, 20_000)
    radii = rng.uniform(0.05, 0.5, (len(p), 4))

    def sd_fn(p, c, occ, mask, radii):
        sd_k, active = mr.shadow_signed_distances(p, c, occ, radii)
        shadow = jnp.max(jnp.where(active & mask, -sd_k, -1e6))
        return jnp.maximum(mr.frustum_signed_distance(p, c, SCENE), shadow)

    sd = np.asarray(jax.jit(jax.vmap(sd_fn))(p, c, occ, mask, radii))
    vis = jax.jit(jax.vmap(lambda *a: mr.ray_cast_visible(*a[:4], SCENE, radii=a[4])))
    vis = np.asarray(vis(p, c, occ, mask, radii))
    clear = np.abs(sd) > 1e-6
    assert clear.mean() > 0.99
    np.testing.assert_array_equal(sd[clear] < 0, vis[clear])
    in_fov = np.asarray(jax.vmap(lambda a, b: mr.frustum_signed_distance(a, b, SCENE))(p, c)) < 0
    assert np.sum(in_fov & ~vis) > 200
    # a scalar radius and the same radius per disc give the same numbers
    sd_scalar = mr.shadow_signed_distances(p[:50], c[:50], occ[:50], 0.25)[0]
    sd_array = mr.shadow_signed_distances(p[:50], c[:50], occ[:50], np.full(4, 0.25))[0]
    np.testing.assert_array_equal(sd_scalar, sd_array)


def test_column_discs_stack():
    discs, radii = mr.column_discs(COL_SCENE), mr.column_disc_radii(COL_SCENE)
    chex.assert_shape(discs, (36, 3))  # 0.05, 0.15, …, 3.45 and the top at 3.5
    np.testing.assert_allclose(discs[:, 2], np.append(0.05 + 0.1 * np.arange(35), 3.5))
    np.testing.assert_array_equal(discs[:, :2], np.broadcast_to([1.0, 0.0], (36, 2)))
    np.testing.assert_array_equal(radii, 0.15)
    two = COL_SCENE._replace(columns=(COLUMN, (-1.0, 2.0, 0.3, 0.12)), column_spacing=0.2)
    z = mr.column_discs(two)[:, 2]
    assert len(z) == 18 + 2 and z[-2] == pytest.approx(0.1) and z[-1] == 0.12
    np.testing.assert_array_equal(mr.column_disc_radii(two)[-2:], 0.3)
    chex.assert_shape(mr.column_discs(SCENE), (0, 3))
    chex.assert_shape(mr.column_disc_radii(SCENE), (0,))


def test_column_ray_hits_cases():
    """Segment against the cylinder (1, 0), radius 0.15, 0 <= z <= 3.5."""
    cases = [  # camera, point, hit
        ([0.0, 0.0, 4.0], [1.3, 0.0, 0.0], True),  # through the side, behind the column
        ([0.0, 0.0, 4.0], [1.05, 0.0, 3.6], False),  # ends above the top (z > 3.6 at x ≥ 0.85)
        ([1.0, 0.0, 5.0], [1.0, 0.0, 3.6], False),  # vertical, down the axis, stops above
        ([1.0, 0.0, 5.0], [1.0, 0.0, 3.4], True),  # vertical, enters through the top
        ([1.0, 0.3, 2.0], [1.0, 0.3, 0.0], False),  # vertical, beside the column
        ([0.0, 0.15, 1.0], [2.0, 0.15, 1.0], False),  # horizontal, tangent to the side
        ([0.0, 0.1, 1.0], [2.0, 0.1, 1.0], True),  # horizontal, a chord
        ([0.0, 0.0, 4.0], [0.8, 0.0, 0.0], False),  # stops short of the column
        ([0.0, 0.0, 4.0], [-1.3, 0.0, 0.0], False),  # away from it
    ]
    c, p = (jnp.asarray([case[k] for case in cases]) for k in (0, 1))
    hits = np.asarray(mr.column_ray_hits(p, c, COL_SCENE))
    np.testing.assert_array_equal(hits, [case[2] for case in cases])
    assert not np.any(np.asarray(mr.column_ray_hits(p, c, SCENE)))  # no columns


def test_column_shadow_agrees_with_cylinder_ray_cast(column_fns):
    """Over random team and target placements around the column, the disc-stack sign of
    every target block agrees with the exact segment-cylinder test in >= 99 % of the
    in-frustum cases; the disagreements sit on the shadow boundary (|sd| < 3 cm)."""
    rng = np.random.default_rng(11)
    n, num = 3, 1500
    axis = np.array(COLUMN[:2])
    ang = rng.uniform(0, 2 * np.pi, (num, n))
    dist = rng.uniform(0.45, 1.4, (num, n))  # quadrotors away from the column
    robots = np.stack(
        [axis[0] + dist * np.cos(ang), axis[1] + dist * np.sin(ang), rng.uniform(1, 2.9, (num, n))],
        -1,
    )
    # targets spread around the column's shadow as seen from robot 0, outside the column
    away = (robots[:, 0, :2] - axis) / dist[:, :1]
    t = axis - away * rng.uniform(0.0, 1.0, (num, 1)) + rng.normal(0, 0.25, (num, 2))
    keep = np.linalg.norm(t - axis, axis=1) > COLUMN[2]
    xs = np.concatenate([robots.reshape(num, -1), t, np.zeros((num, 2))], 1)[keep]
    tb = mr.measurement_blocks(n).target_blocks
    sd = np.asarray(column_fns["sd"](xs))[:, tb]
    in_fov = np.asarray(column_fns["fov"](xs))[:, tb] < 0
    vis = np.asarray(column_fns["ray"](xs))[:, tb]
    vis_free = np.asarray(column_fns["ray_free"](xs))[:, tb]
    assert in_fov.sum() >= 500
    assert (vis_free & ~vis)[in_fov].mean() > 0.1  # the column does hide many of them
    agree = (sd < 0) == vis
    assert agree[in_fov].mean() >= 0.99, agree[in_fov].mean()
    assert agree.mean() >= 0.99
    assert np.all(np.abs(sd[~agree]) < 0.03), np.abs(sd[~agree]).max()


_vis = jax.jit(mr.visibility_signed_distance, static_argnums=(1, 2))
_ray = jax.jit(mr.ray_cast_visible_scene, static_argnums=1)


def test_point_behind_column_is_hidden_from_global_camera():
    # far plane beyond the 4 m camera height, so the global camera sees the ground
    scene = COL_SCENE._replace(s_max=4.5)
    free = scene._replace(columns=())
    robots = [[-1.5, 1.0, 2.0], [-1.5, -1.0, 2.0], [-2.0, 0.0, 1.5]]
    b = mr.measurement_blocks(3)
    gt = int(np.nonzero((b.observer == -1) & (b.observed == 3))[0][0])
    behind = _state(robots, (1.3, 0.0, 0.0, 0.0))
    sd = np.asarray(_vis(behind, scene, True))
    sd_free = np.asarray(_vis(behind, free, True))
    sd_fov = np.asarray(_vis(behind, scene, False))
    assert sd_free[gt] < 0 < sd[gt]
    np.testing.assert_array_equal(sd_fov, sd_free)  # no occlusion reasoning: no columns
    assert not bool(_ray(behind, scene)[gt])
    assert bool(_ray(behind, free)[gt])
    assert not bool(jax.jit(mr.true_visibility, static_argnums=1)(behind, scene)[gt])
    # the shadow term: disc at height z casts centre λ·(1, 0), radius λρ, λ = 4/(4 − z)
    lam = 4.0 / (4.0 - mr.column_discs(scene)[:, 2])
    np.testing.assert_allclose(sd[gt], np.max(0.15 * lam - np.abs(1.3 - lam)), rtol=1e-12)
    # on the camera's side of the column the target is seen
    front = _state(robots, (-1.3, 0.0, 0.0, 0.0))
    assert float(_vis(front, scene, True)[gt]) < 0
    # a lone quadrotor (no quadrotor occluders at all) is blocked by the column too
    solo = COL_SCENE._replace(num_robots=1)
    x1 = jnp.array([0.4, 0.0, 2.0, 1.3, 0.0, 0.0, 0.0])
    sd1 = np.asarray(_vis(x1, solo, True))
    sd1_free = np.asarray(_vis(x1, solo._replace(columns=()), True))
    assert sd1_free[2] < 0 < sd1[2]  # block 2: robot 0 -> target
    np.testing.assert_array_equal(np.asarray(_ray(x1, solo)), sd1 < 0)


def _old_visibility(x, scene):
    """The signed distance as computed before columns existed."""
    blocks = mr.measurement_blocks(scene.num_robots)
    cams, obs = mr.block_geometry(x, scene)
    robots = jnp.broadcast_to(mr.robot_positions(x, 3)[None], (blocks.num_blocks, 3, 3))
    return mr.point_signed_distance(obs, cams, robots, jnp.asarray(blocks.occluders), scene)


def test_no_columns_is_unchanged(rng):
    xs = [
        _state(
            mr.initial_robot_positions(3) + rng.normal(0, 0.4, (3, 3)), (*rng.normal(size=2), 0, 0)
        )
        for _ in range(5)
    ]
    far = SCENE._replace(columns=((50.0, 0.0, 0.2, 3.5),))
    new = jax.jit(lambda x: mr.visibility_signed_distance(x, SCENE))
    far_fn = jax.jit(lambda x: mr.visibility_signed_distance(x, far))
    old = jax.jit(lambda x: _old_visibility(x, SCENE))
    for x in xs:
        np.testing.assert_array_equal(new(x), old(x))
        np.testing.assert_array_equal(far_fn(x), old(x))
    # the same program, not just the same numbers
    assert str(jax.make_jaxpr(new)(xs[0])) == str(jax.make_jaxpr(old)(xs[0]))
    assert float(mr.column_collision_cost(xs[0], SCENE, 0.3)) == 0.0


def test_availability_gradient_finite_with_columns_in_scan():
    discs = mr.column_discs(COL_SCENE)

    def total(x0, us):
        def step(x, u):
            x = mr.motion(x, u, COL_SCENE)
            return x, jnp.sum(mr.availability(x, COL_SCENE))

        return jnp.sum(jax.lax.scan(step, x0, us)[1])

    grad = jax.jit(jax.grad(total, argnums=(0, 1)))
    rng = np.random.default_rng(5)
    us = jnp.asarray(rng.normal(0, 0.3, (6, 9)))
    still = jnp.zeros((6, 9))
    z_tie = float(discs[19, 2])  # a robot exactly at a disc's altitude
    states = [
        _state(mr.initial_robot_positions(3), (1.3, 0.0, 0.0, 0.0)),
        _state([[0.3, 0.0, z_tie], [1.6, 0.4, 2.0], [0.5, -0.6, 1.2]], (1.5, 0.0, 0.0, 0.0)),
        _state([[1.0, 0.0, 2.5], [1.0, 0.0, 1.5], [0.2, 0.0, 2.0]], (1.0, 0.0, 0.0, 0.0)),
        _state([[1.6, 0.0, 2.0], [0.4, 0.0, 2.0], [1.0, 0.6, 1.0]], (0.4, 0.0, 0.0, 0.0)),
    ]
    states += [
        _state(
            np.array(COLUMN[:2] + (0.0,)) + rng.uniform([-1.2, -1.2, 1.0], [1.2, 1.2, 2.9], (3, 3)),
            (*rng.uniform(0.0, 2.0, 1), *rng.uniform(-0.5, 0.5, 1), 0.0, 0.0),
        )
        for _ in range(8)
    ]
    nonzero = 0.0
    for x0 in states:
        for u in (us, still):
            gx, gu = grad(x0, u)
            assert np.all(np.isfinite(gx)) and np.all(np.isfinite(gu))
            nonzero += float(np.abs(gx).sum())
    assert nonzero > 0
    # the planner's Newton step differentiates twice
    hess = jax.jit(jax.hessian(total, argnums=1))
    for x0 in states[:4]:
        assert np.all(np.isfinite(hess(x0, us)))


def test_column_collision_cost():
    clear = 0.3
    cost = jax.jit(lambda x: mr.column_collision_cost(x, COL_SCENE, clear))
    others = [[-2.0, 2.0, 2.0], [-2.0, -2.0, 1.5]]

    def at(p):
        return cost(_state([p, *others]))

    assert float(at([3.0, 0.0, 2.0])) == 0.0  # far away
    assert float(at([1.0 + 0.45 + 1e-6, 0.0, 2.0])) == 0.0  # just outside radius + clearance
    # below the top, approaching the axis: positive and growing
    vals = [float(at([1.0 + r, 0.0, 2.0])) for r in (0.4, 0.3, 0.2, 0.1, 0.0)]
    assert vals[0] > 0 and np.all(np.diff(vals) > 0)
    np.testing.assert_allclose(vals[-1], 0.45**2, rtol=1e-12)
    # above height + clearance nothing; partway in the clearance band, part of it
    assert float(at([1.0, 0.0, 3.5 + clear + 1e-6])) == 0.0
    np.testing.assert_allclose(float(at([1.0, 0.0, 3.5 + clear / 2])), 0.45**2 / 2, rtol=1e-9)
    # per robot and per column: two robots in two columns add up
    two = COL_SCENE._replace(columns=(COLUMN, (-2.0, 2.0, 0.2, 1.0)))
    x = _state([[1.0, 0.0, 2.0], [-2.0, 2.0, 0.5], [3.0, 3.0, 1.0]])
    np.testing.assert_allclose(
        float(mr.column_collision_cost(x, two, clear)), 0.45**2 + 0.5**2, rtol=1e-12
    )
    g = jax.grad(lambda x: mr.column_collision_cost(x, COL_SCENE, clear))(
        _state([[1.2, 0.1, 3.6], *others])
    )
    assert np.all(np.isfinite(g)) and g[0] < 0 and g[2] < 0  # pushed out and up


@pytest.mark.parametrize(
    "columns",
    [
        ((1.0, 0.0, 0.15),),  # three numbers
        ((1.0, 0.0, -0.15, 3.5),),  # negative radius
        ((1.0, 0.0, 0.15, 0.0),),  # zero height
        ((1.0, float("nan"), 0.15, 3.5),),
        ((1.0, 0.0, True, 3.5),),
        (1.0, 0.0, 0.15, 3.5),  # not nested
    ],
)
def test_bad_columns(columns):
    with pytest.raises(ValueError, match="`columns`"):
        mr.TrackingScene(columns=columns).validate()


def test_columns_from_config():
    from perceptjax.io.config import parse_config

    scene = parse_config({"columns": [[1, 0, 0.15, 3.5]]}, mr.TrackingScene)
    assert scene.columns == ((1.0, 0.0, 0.15, 3.5),)
    hash(scene)
    with pytest.raises(ValueError, match="columns"):
        parse_config({"columns": [[1, 0, -0.15, 3.5]]}, mr.TrackingScene)
    with pytest.raises(ValueError, match="`column_spacing`"):
        mr.TrackingScene(column_spacing=0.0).validate()
