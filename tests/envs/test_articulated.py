"""MuJoCo articulated scenes (ch. 4): demonstrations, tracker noise, action outcomes."""

import jax
import numpy as np
import pytest

from perceptjax.envs import articulated as env
from perceptjax.systems import articulation as ar


def _angle(u, v):
    return np.degrees(np.arccos(np.clip(abs(u @ v), 0, 1)))


def test_demonstration_lengths_and_shapes():
    rng = np.random.default_rng(0)
    expected = {"door": 20, "eraser": 50, "locked_drawer": 30, "stapler": 100, "drawer": 40}
    for name, n in expected.items():
        demo = env.ArticulatedObject(name, "threshold").demonstration(rng)
        assert demo.positions.shape == (n, 3) and demo.rotations.shape == (n, 3, 3)
        # rotations stay orthonormal through the tracker noise
        rtr = np.einsum("nji,njk->nik", demo.rotations, demo.rotations)
        np.testing.assert_allclose(rtr, np.broadcast_to(np.eye(3), rtr.shape), atol=1e-9)


def test_door_demonstration_is_a_short_opening_about_the_hinge():
    obj = env.ArticulatedObject(
        "door", "threshold", position_noise=0.0, rotation_noise_deg=0.0, door_opening_deg=25.0
    )
    demo = obj.demonstration(np.random.default_rng(0))
    # noise-free: the marker moves on a circle of radius 0.40 m (handle to hinge)
    # compiled: eagerly the fit runs op by op (about 10 s here against 2 s)
    fit = jax.jit(ar.mlesac_fit, static_argnums=(1,), static_argnames=("iterations",))(
        jax.random.PRNGKey(1),
        ar.ROTATIONAL,
        ar.Track(demo.positions, demo.rotations),
        iterations=5,
    )
    assert float(fit.radius) == pytest.approx(0.40, abs=1e-3)
    angle = np.degrees(np.arccos((np.trace(demo.rotations[0].T @ demo.rotations[-1]) - 1) / 2))
    assert angle == pytest.approx(25.0, abs=1e-6)
    # the door is left open at the end of the demonstration
    np.testing.assert_allclose(obj.true_pose()[0], demo.positions[-1], atol=1e-12)
    with pytest.raises(ValueError, match="door_poses"):
        env.ArticulatedObject("door", door_poses=2)
    with pytest.raises(ValueError, match="door_opening_deg"):
        env.ArticulatedObject("door", door_opening_deg=120.0)


def test_threshold_still_reports_the_outcome_and_leaves_the_door():
    """``still=True`` (the authors' runs): the 30° rule decides, the door does not move."""
    rng = np.random.default_rng(0)
    obj = env.ArticulatedObject("door", "threshold", still=True)
    before = obj.true_pose()[0]
    z, track = obj.execute(np.array([0.0, 0.0, 1.0]), rng)  # outward: opens
    assert z == 1 and track.positions.shape == (10, 3)
    np.testing.assert_allclose(obj.true_pose()[0], before, atol=1e-12)
    assert np.max(np.linalg.norm(track.positions - before, axis=1)) < 0.03  # static jitter
    assert obj.execute(np.array([1.0, 0.0, 0.0]), rng)[0] == 0  # in the door plane
    moving = env.ArticulatedObject("door", "threshold")
    assert moving.execute(np.array([0.0, 0.0, 1.0]), rng)[0] == 1
    assert np.linalg.norm(moving.true_pose()[0] - before) > 0.05


def test_tracker_noise_statistics():
    obj = env.ArticulatedObject("locked_drawer", "threshold")
    rng = np.random.default_rng(3)
    truth = obj.true_pose()
    obs = [obj.observe(rng) for _ in range(4000)]
    dp = np.array([p - truth[0] for p, _ in obs])
    np.testing.assert_allclose(dp.std(0), 0.005, rtol=0.05)
    np.testing.assert_allclose(dp.mean(0), 0.0, atol=5e-4)
    ang = np.array([ar.rotation_angle(truth[1], r) for _, r in obs])
    # |δω| of an isotropic 3-D Gaussian (σ = 3°) has mean σ √(8/π)
    assert np.degrees(ang.mean()) == pytest.approx(3.0 * np.sqrt(8 / np.pi), rel=0.05)


def test_depth_noise_moves_the_markers_along_their_lines_of_sight():
    """Depth-only noise: the relative-position error lies in the plane spanned by the two
    markers' lines of sight (expressed in the reference frame) and is non-zero."""
    obj = env.ArticulatedObject(
        "locked_drawer", "threshold", position_noise=0.0, rotation_noise_deg=0.0, depth_noise=0.02
    )
    p_true, _ = obj.true_pose()
    pr, rr = obj._world_pose("ref")
    pm, _ = obj._world_pose("marker")
    cam = obj._camera()
    normal = rr.T @ np.cross(pr - cam, pm - cam)
    normal /= np.linalg.norm(normal)
    rng = np.random.default_rng(0)
    errs = np.array([obj.observe(rng)[0] - p_true for _ in range(200)])
    np.testing.assert_allclose(errs @ normal, 0.0, atol=1e-12)
    assert 0.015 < np.sqrt(np.mean(np.sum(errs**2, 1)) / 2) < 0.025
    with pytest.raises(ValueError, match="depth_noise"):
        env.ArticulatedObject("door", depth_noise=-1.0)


@pytest.mark.parametrize("mode", ["physics", "threshold"])
def test_door_outcomes(mode):
    """Closed door: in-plane pulls are resisted, a pull along the door normal opens it."""
    obj = env.ArticulatedObject("door", mode)
    rng = np.random.default_rng(0)
    z_plane, track = obj.execute(np.array([1.0, 0.0, 0.0]), rng)
    assert z_plane == 0 and track.positions.shape[1] == 3
    z_normal, track = obj.execute(np.array([0.0, 0.0, 1.0]), rng)
    assert z_normal == 1
    # the door stays open where the action left it; the marker moved about 10 cm
    assert np.linalg.norm(track.positions[-1] - track.positions[0]) > 0.05


@pytest.mark.parametrize("mode", ["physics", "threshold"])
def test_locked_drawer_never_moves_and_eraser_always_does(mode):
    rng = np.random.default_rng(1)
    locked = env.ArticulatedObject("locked_drawer", mode)
    eraser = env.ArticulatedObject("eraser", mode)
    for d in np.eye(3):
        assert locked.execute(d, rng)[0] == 0
        assert eraser.execute(d, rng)[0] == 1


def test_drawer_physics_follows_the_30_degree_rule():
    """Prismatic control: the 0.75 × 10 cm displacement rule ≈ the 30° threshold."""
    rng = np.random.default_rng(2)
    for deg, expected in ((0, 1), (20, 1), (45, 0), (90, 0)):
        obj = env.ArticulatedObject("drawer", "physics")
        a = np.radians(deg)
        z, _ = obj.execute(np.array([np.sin(a), 0.0, np.cos(a)]), rng)
        assert z == expected, (deg, obj.last_displacement)


def test_outcome_curve_is_a_step_and_calibrates_gamma():
    """Physics outcomes fall from 1 to 0 once, between 20° and 35° from the tangent,
    and the ML γ of (4.6) for that curve lies near the 30° rule's value (≈ 3)."""
    angles = np.arange(0.0, 91.0, 5.0)
    w = ar.angle_density_weights(np.radians(angles))
    for scenario in ("drawer", "door"):
        z, disp = env.outcome_curve(scenario, angles, (1.0, 0.0, 0.0))
        assert z[0] == 1 and z[-1] == 0
        assert np.all(np.diff(z) <= 0)  # one switch
        switch = angles[np.argmin(z)]
        assert 20.0 <= switch <= 35.0
        assert np.all(np.diff(disp) < 1e-3)  # less progress the further off the tangent
        assert 2.0 < ar.fit_gamma(np.radians(angles), z, w) < 6.0
    with pytest.raises(ValueError, match="scenario"):
        env.outcome_curve("eraser", angles)
    with pytest.raises(ValueError, match="angles_deg"):
        env.outcome_curve("door", [100.0])
    with pytest.raises(ValueError, match="perpendicular"):
        env.outcome_curve("drawer", [0.0], (0.0, 0.0, 1.0))


def test_executed_sign_and_bad_input():
    obj = env.ArticulatedObject("door", "threshold")
    np.testing.assert_allclose(obj.executed_direction(np.array([0, 0, -2.0])), [0, 0, 1.0])
    with pytest.raises(ValueError, match="scenario"):
        env.ArticulatedObject("fridge")
    with pytest.raises(ValueError, match="mode"):
        env.ArticulatedObject("door", mode="teleport")
