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
