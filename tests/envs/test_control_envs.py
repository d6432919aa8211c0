"""Control environments: registry, TVLG-state consistency, observations, costs."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax import envs
from perceptjax.control.cost import robust_loss


def test_registry_names_and_unknown_name():
    assert {"point_mass", "reacher", "gripper_pusher", "door_opening"} <= set(envs.registered())
    with pytest.raises(ValueError, match="`name`"):
        envs.make("hockey")


def _abstractly(fn):
    """``fn()`` evaluated under an abstract trace. brax's ``observation_size`` property
    (which the runtime ``ControlEnv`` protocol check reads too) runs ``reset`` eagerly: op
    by op, hundreds of small MJX compiles (about 30 s for the reacher). Traced, it returns
    the same value without running anything."""
    out = []
    jax.eval_shape(lambda: out.append(fn()))
    return out[0]


def test_point_mass_reward_is_negative_cost():
    env = envs.make("point_mass")
    s = env.reset_to(0)
    u = jnp.array([0.3, -0.2])
    nxt = env.step(s, u)
    np.testing.assert_allclose(nxt.reward, -env.cost.value(env.tvlg_state(s), u, 0))
    assert int(nxt.info["t"]) == 1


@pytest.fixture(scope="module")
def reacher():
    with warnings.catch_warnings(), jax.numpy_rank_promotion("allow"):
        warnings.simplefilter("ignore", UserWarning)  # brax's "not maintained" notice
        return envs.make("reacher")


@jax.numpy_rank_promotion("allow")  # brax's Transform algebra broadcasts implicitly
def test_reacher_observation_is_a_function_of_the_tvlg_state(reacher):
    @jax.jit
    def run():
        def body(s, _):
            s = reacher.step(s, jnp.array([0.3, -0.2]))
            x = reacher.tvlg_state(s)
            return s, (x, reacher.policy_observation(x), s.obs)

        return jax.lax.scan(body, reacher.reset_to(3), None, length=4)[1]

    xs, from_state, env_obs = run()  # [4, n], [4, o], [4, o]
    x, x2 = xs[2], xs[3]
    assert x.shape == (reacher.state_size,)
    np.testing.assert_allclose(from_state, env_obs, atol=1e-6)
    assert env_obs.shape == (4, _abstractly(lambda: reacher.observation_size))
    # Fingertip velocity in the state matches a finite difference of fingertip positions.
    fd = (x2[4:6] - x[4:6]) / reacher.dt
    np.testing.assert_allclose(0.5 * (x[6:8] + x2[6:8]), fd, rtol=0.2, atol=0.02)


@jax.numpy_rank_promotion("allow")
def test_reacher_fingertip_velocity_is_the_time_derivative_of_the_fingertip(reacher):
    """At a bent, moving configuration the state's fingertip velocity equals d tip/dt =
    (∂tip/∂q) q̇, by central differences of the fingertip position along q̇. The offset of
    the fingertip has to be rotated into the world frame (v + ω × R·r): with the unrotated
    offset this read (-0.70, 1.38) against (-1.82, 0.32) at q = (1.27, 0.35)."""

    @jax.jit
    def state(q, qd):
        return reacher.tvlg_state(reacher._wrap(reacher.pipeline_init(q, qd)))

    eps = 1e-6
    for q, qd in [([1.27, 0.35], [-4.0, 9.0]), ([-2.1, 1.9], [1.3, -0.8])]:
        q = jnp.array([*q, 0.1, -0.1])
        qd = jnp.array([*qd, 0.0, 0.0])
        x = state(q, qd)
        fd = (state(q + eps * qd, qd)[4:6] - state(q - eps * qd, qd)[4:6]) / (2 * eps)
        np.testing.assert_allclose(x[6:8], fd, rtol=1e-5, atol=1e-7)


@jax.numpy_rank_promotion("allow")  # mjx's own kinematics broadcast implicitly
def test_pusher_state_and_grasp_velocity():
    env = envs.make("gripper_pusher")
    u = jnp.array([0.5, 0.0, 0.0, 0.0])

    # One compile for the reset, two steps (one scan body) and the TVLG states; eagerly,
    # MJX's kinematics and site Jacobian would run op by op (about 100 small compiles).
    @jax.jit
    def run():
        def body(s, _):
            s = env.step(s, u)
            return s, env.tvlg_state(s)

        s = env.reset_to(0)
        xs = jax.lax.scan(body, s, None, length=2)[1]
        return jnp.concatenate([env.tvlg_state(s)[None], xs])

    x, x1, x2 = run()
    assert x.shape == (env.state_size,)
    block, goal = np.asarray(x[14:16]), np.asarray(x[18:20])
    np.testing.assert_allclose(block, [0.32, 0.34])
    np.testing.assert_allclose(goal, [0.25, 0.55])
    np.testing.assert_allclose(env.distance(x), np.linalg.norm(block - goal))
    # First contact: the first step the block has moved more than 2 mm from its start.
    xs = jnp.broadcast_to(x, (3, 20, env.state_size))
    xs = xs.at[0, 5:, 14].add(0.001).at[0, 9:, 15].add(0.003)  # 1 mm at t=5, 3.2 mm at t=9
    xs = xs.at[1, 12:, 14:16].add(-0.01)
    fc = np.asarray(env.first_contact_step(xs))
    assert fc.shape == (3,)
    np.testing.assert_array_equal(fc[:2], [9.0, 12.0])
    assert np.isnan(fc[2])  # the block never moves
    # Grasp-point velocity (site Jacobian) matches a finite difference.
    dt = env.n_frames * env.mj_model.opt.timestep
    np.testing.assert_allclose(
        0.5 * (x1[11:14] + x2[11:14]), (x2[8:11] - x1[8:11]) / dt, rtol=0.2, atol=0.02
    )


@pytest.mark.parametrize("condition", [0, 1, 2, 3])
def test_scripted_push_solves_every_pusher_condition(condition):
    """Each condition is solvable with this arm, gripper and block: a scripted pusher
    (waypoints, inverse kinematics, computed torque within the action bounds) ends with the
    block inside the goal radius after pushing it the whole block–goal distance."""
    from perceptjax.envs.pusher import CONDITIONS, scripted_push

    env = envs.make("gripper_pusher")
    out = scripted_push(env, condition)
    block, goal = CONDITIONS[condition]
    assert out["final_distance"] < 0.5 * env.goal_radius
    assert np.linalg.norm(out["block_path"][-1] - block) > 0.8 * np.linalg.norm(goal - block)
    assert np.all(np.abs(out["actions"]) <= 1.0)
    # The hard conditions start on the wrong side of the push: the block does not move for
    # the first 2 s while the gripper goes around it / turns.
    if condition in env.hard_conditions:
        np.testing.assert_allclose(out["block_path"][:20], np.broadcast_to(block, (20, 2)))


@pytest.mark.slow
@jax.numpy_rank_promotion("allow")
def test_scripted_push_replays_on_mjx():
    """The scripted pusher's actions, replayed open loop through the MJX env, push the
    block along the same path as on the C engine (measured: within 0.2 mm)."""
    from perceptjax.envs.pusher import scripted_push

    env = envs.make("gripper_pusher")
    out = scripted_push(env, 2)

    @jax.jit
    def replay(actions):
        def body(s, a):
            s = env.step(s, a)
            return s, env.tvlg_state(s)[14:16]

        return jax.lax.scan(body, env.reset_to(2), actions)[1]

    path = np.asarray(replay(jnp.asarray(out["actions"])))
    np.testing.assert_allclose(path, out["block_path"], atol=2e-3)


def test_scripted_push_rejects_an_unknown_condition():
    from perceptjax.envs.pusher import scripted_push

    with pytest.raises(ValueError, match="`condition`"):
        scripted_push(envs.make("gripper_pusher"), 4)


def test_pusher_goal_ramp_scales_only_the_block_goal_term():
    flat, ramp = envs.make("gripper_pusher"), envs.make("gripper_pusher", goal_ramp="quadratic")
    x = jnp.asarray(np.random.default_rng(0).normal(size=flat.state_size))
    u = jnp.full((4,), 0.3)
    T = flat.horizon
    (goal_term,) = [t for t in flat.cost.terms if t.name == "block_goal"]
    goal_cost = float(goal_term.w(0) * robust_loss(goal_term.z_fn(x, u, 0), 10.0, 0.1))
    for t, share in ((0, 0.0), (T // 2, 0.25), (T - 1, ((T - 1) / T) ** 2)):
        diff = float(flat.cost.value(x, u, t) - ramp.cost.value(x, u, t))
        np.testing.assert_allclose(diff, (1.0 - share) * goal_cost, rtol=1e-6)
    with pytest.raises(ValueError, match="goal_ramp"):
        envs.make("gripper_pusher", goal_ramp="cubic")


@pytest.fixture(scope="module")
def door_env():
    return envs.make("door_opening")


@pytest.fixture(scope="module")
def door_forward(door_env):
    """The door's forward kinematics at (q [7], base [2]), compiled once per module."""
    return jax.jit(lambda q, base: door_env.pipeline_init(q, jnp.zeros_like(q), base))


@pytest.mark.slow  # CI-path time; the full suite runs it
@jax.numpy_rank_promotion("allow")  # mjx's own kinematics broadcast implicitly
def test_door_handle_points_cost_switch_and_metrics(door_env, door_forward):
    """The cost's closed-form handle points ride on the door (MuJoCo's site positions at
    any hinge angle); the approach term switches targets after t = 25; the metrics."""
    from perceptjax.envs import door

    env = door_env
    sites = jnp.array([env.mj_model.site(n).id for n in ("in_handle", "above_handle")])
    base = jnp.array([0.05, -0.08])

    def forward(q):
        return door_forward(q, base)

    for theta in (0.0, -0.4, -1.1):
        q = jnp.concatenate([jnp.asarray(door.ARM_Q0), jnp.array([theta])])
        ps = forward(q)
        np.testing.assert_allclose(
            door.handle_points(jnp.asarray(theta)), ps.site_xpos[sites], atol=1e-9
        )
    x0 = env._tvlg(forward(jnp.concatenate([jnp.asarray(door.ARM_Q0), jnp.zeros(1)])), base)
    assert x0.shape == (env.state_size,)
    np.testing.assert_allclose(x0[26:28], base)
    inside, above = door.handle_points(x0[12])
    c_early = env.cost.value(x0, jnp.zeros(6), 10)
    c_late = env.cost.value(x0.at[14:17].set(inside), jnp.zeros(6), 30)
    c_above = env.cost.value(x0.at[14:17].set(above), jnp.zeros(6), 10)
    assert 0 < float(c_above) < float(c_early)
    assert float(c_late) < float(env.cost.value(x0, jnp.zeros(6), 30))
    # Secondary metric: closest approach to the handle after the switch step only.
    xs = jnp.broadcast_to(x0, (env.horizon, env.state_size))
    assert float(env.secondary_metric(xs.at[10, 14:17].set(inside))) > 0.05
    assert float(env.secondary_metric(xs.at[30, 14:17].set(inside))) < 1e-9
    np.testing.assert_allclose(env.episode_distance(xs.at[40, 12].set(-0.9)), 0.1, atol=1e-12)
    # First contact: the door has turned by more than 0.01 rad.
    assert float(env.first_contact_step(xs.at[40:, 12].set(-0.05).at[30:, 12].add(-0.005))) == 40
    assert np.isnan(float(env.first_contact_step(xs)))
    pm = envs.make("point_mass")
    assert np.isnan(float(pm.first_contact_step(jnp.zeros((5, pm.state_size)))))


@pytest.mark.slow
@jax.numpy_rank_promotion("allow")
def test_door_hook_velocities_match_finite_differences(door_env):
    from perceptjax.envs import door

    env = door_env

    @jax.jit
    def run():
        s = env.reset_to(1)
        xs = [env.tvlg_state(s)]
        for a in (0.6, -0.4):
            s = env.step(s, a * jnp.array([1.0, -1.0, 0.5, 0.3, -0.5, 0.2]))
            xs.append(env.tvlg_state(s))
        return jnp.stack(xs)

    xs = run()
    assert xs.shape == (3, env.state_size)
    np.testing.assert_allclose(xs[:, 26:28], np.broadcast_to(door.CORNERS[1], (3, 2)))
    fd = (xs[2, 14:20] - xs[1, 14:20]) / (env.n_frames * env.sys.opt.timestep)
    mid = 0.5 * (xs[2, 20:26] + xs[1, 20:26])
    np.testing.assert_allclose(fd, mid, atol=0.05 * np.abs(mid).max() + 1e-3)


def test_door_success_angle_is_within_the_arms_reach_from_every_corner():
    """At the success angle (−0.8 rad) the hook's bottom can sit at the point inside the
    handle with the prong vertical, within the joint limits, from each of the four corners
    (numeric inverse kinematics on MuJoCo's model): E2 / E4 ask for a reachable pose."""
    import mujoco
    from scipy.optimize import least_squares

    from perceptjax.envs.door import ARM_Q0, CORNERS, SUCCESS_ANGLE, DoorOpening, handle_points

    env = DoorOpening()
    m, d = env.mj_model, mujoco.MjData(env.mj_model)
    bottom, tip = env._sites
    lo, hi = m.jnt_range[:6, 0], m.jnt_range[:6, 1]
    target = np.asarray(handle_points(jnp.asarray(SUCCESS_ANGLE))[0])
    for base in CORNERS:

        def residual(q, base=base):
            d.qpos[:6], d.qpos[6], d.mocap_pos[0, :2] = q, SUCCESS_ANGLE, base
            mujoco.mj_forward(m, d)
            b, t = d.site_xpos[bottom], d.site_xpos[tip]
            return np.concatenate([b - target, 0.3 * (t[:2] - b[:2])])

        starts = [ARM_Q0, *np.random.default_rng(0).uniform(lo, hi, (7, 6))]
        err = min(np.linalg.norm(least_squares(residual, q0, bounds=(lo, hi)).fun) for q0 in starts)
        assert err < 1e-3, (base, err)


@jax.numpy_rank_promotion("allow")
def test_mjx_moves_a_mocap_bodys_children_with_it_as_the_c_engine_does(door_env, door_forward):
    """The door's arm hangs off a mocap base: MJX alone leaves the arm at the model's base
    position (its kinematics places mocap bodies after the tree pass), MuJoCo's C engine
    moves it with the base. ``placed_model`` makes them agree; models without a mocap body
    that has children keep their model."""
    import mujoco
    from mujoco import mjx

    from perceptjax.envs import door

    env = door_env
    base = np.array([0.1, -0.07])
    q = np.r_[door.ARM_Q0, -0.3]
    d = mujoco.MjData(env.mj_model)
    d.qpos[:], d.mocap_pos[0, :2] = q, base
    mujoco.mj_forward(env.mj_model, d)
    ps = door_forward(jnp.asarray(q), jnp.asarray(base))
    np.testing.assert_allclose(ps.site_xpos, d.site_xpos, atol=1e-5)
    np.testing.assert_allclose(ps.xpos, d.xpos, atol=1e-5)

    @jax.jit
    def sites(p):  # MJX's own model and the placed one
        own = mjx.kinematics(env.sys, p).site_xpos
        return own, mjx.kinematics(env.placed_model(p), p).site_xpos

    own, _ = sites(ps)  # MJX's own model: the arm stays put
    assert np.abs(np.asarray(own) - d.site_xpos).max() > 0.05, (
        "MJX now moves a mocap body's children itself: placed_model may be unnecessary"
    )
    # a rotated, unnormalised mocap quaternion: the arm turns with the base as in MuJoCo
    quat = np.array([2.0, 0.0, 0.0, 0.6])
    d.mocap_quat[0] = quat / np.linalg.norm(quat)
    mujoco.mj_forward(env.mj_model, d)
    _, placed = sites(ps.replace(mocap_quat=jnp.asarray(quat, ps.mocap_quat.dtype)[None]))
    np.testing.assert_allclose(placed, d.site_xpos, atol=1e-5)
    # models whose mocap bodies have no child bodies (the ch. 8 fixture) keep their model
    pusher = envs.make("gripper_pusher")
    assert pusher.placed_model(None) is pusher.sys
    from perceptjax.envs.manipulation import Manipulation

    scene = Manipulation("lwall")
    assert scene.mj_model.nmocap >= 1 and scene.placed_model(None) is scene.sys


def test_scripted_open_opens_the_door_from_every_corner_and_test_position(door_env):
    """The door can be opened past the success angle (−0.8 rad) within T = 100 under the
    action bounds, by the hook's contact, from each training corner and from random test
    positions: a scripted opener (handle path by inverse kinematics from the start
    configuration, computed torque) on MuJoCo's C engine. The start configuration holds
    the handle to at least −0.9 rad from each, and the door stays shut until the hook is
    in the handle."""
    from perceptjax.envs import door

    env = door_env
    bases = np.r_[door.CORNERS, np.random.default_rng(0).uniform(-door.SQUARE, door.SQUARE, (6, 2))]
    for base in bases:
        out = door.scripted_open(env, base)
        assert out["min_angle"] <= door.SUCCESS_ANGLE - 0.1, (base, out["min_angle"])
        assert out["reach"] <= -0.9
        assert np.all(np.abs(out["actions"]) <= 1.0) and out["actions"].shape == (env.horizon, 6)
        np.testing.assert_allclose(out["angles"][:30], 0.0, atol=0.01)
    with pytest.raises(ValueError, match="base"):
        door.scripted_open(env, [0.3, 0.0])
    with pytest.raises(ValueError, match="base"):
        door.handle_path(env, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="theta_end"):
        door.handle_path(env, [0.0, 0.0], theta_end=0.2)
    with pytest.raises(ValueError, match="num"):
        door.handle_path(env, [0.0, 0.0], num=1)
    with pytest.raises(ValueError, match="lead"):
        door.scripted_open(env, [0.0, 0.0], lead=-0.1)
    with pytest.raises(ValueError, match="natural_frequency"):
        door.scripted_open(env, [0.0, 0.0], natural_frequency=0.0)


@pytest.mark.slow
@jax.numpy_rank_promotion("allow")
def test_scripted_open_replays_on_mjx(door_env):
    """The scripted opener's actions, replayed open loop through the MJX env from a near
    corner, open the door along the same angles as on the C engine (measured: 0.004 rad)."""
    from perceptjax.envs import door

    env = door_env
    out = door.scripted_open(env, door.CORNERS[3])

    @jax.jit
    def replay(actions):
        def body(s, a):
            s = env.step(s, a)
            return s, s.pipeline_state.qpos[6]

        return jax.lax.scan(body, env.reset_to(3), actions)[1]

    angles = np.asarray(replay(jnp.asarray(out["actions"])))
    np.testing.assert_allclose(angles, out["angles"], atol=0.02)


@pytest.mark.parametrize("name", ["point_mass", "reacher", "gripper_pusher", "door_opening"])
@jax.numpy_rank_promotion("allow")  # brax / mjx broadcast implicitly
def test_every_control_env_conforms_to_the_protocol_and_the_brax_interface(name):
    """The ControlEnv contract (checked by shapes, traced with eval_shape, not compiled)."""
    from brax.envs.base import Env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        env = envs.make(name)
    assert _abstractly(lambda: isinstance(env, envs.ControlEnv)) and isinstance(env, Env)
    T, n, m = env.horizon, env.state_size, env.action_size
    assert T >= 2 and env.num_conditions >= 1 and env.goal_radius > 0
    assert all(0 <= c < env.num_conditions for c in env.hard_conditions)
    s0 = jax.eval_shape(env.reset_to, 0)
    assert jax.eval_shape(env.tvlg_state, s0).shape == (n,)
    assert s0.obs.shape == (_abstractly(lambda: env.observation_size),)
    s1 = jax.eval_shape(env.step, s0, jax.ShapeDtypeStruct((m,), s0.obs.dtype))
    assert s1.obs.shape == s0.obs.shape and s1.reward.shape == ()
    assert jax.eval_shape(env.reset, jax.random.PRNGKey(0)).obs.shape == s0.obs.shape
    x = jnp.zeros((n,))
    assert jax.eval_shape(env.cost.value, x, jnp.zeros((m,)), 0).shape == ()
    assert jax.eval_shape(env.policy_observation, x).ndim == 1
    xs = jax.ShapeDtypeStruct((3, T, n), x.dtype)
    for metric in (env.episode_distance, env.first_contact_step, env.secondary_metric):
        assert jax.eval_shape(metric, xs).shape == (3,)


def test_an_env_without_the_contract_is_rejected_by_name():
    from perceptjax.control import gps, pilqr

    class NoResetTo:
        horizon, state_size, num_conditions = 10, 2, 1

    assert not isinstance(NoResetTo(), envs.ControlEnv)
    with pytest.raises(TypeError, match="`env`"):
        gps.gps(NoResetTo(), pilqr.pilqr_optimizer(), [0], samples=4)
