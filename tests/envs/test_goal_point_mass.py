"""Chapter-8 goal point mass: dynamics against MuJoCo and MJX, rewards, resets, shapes."""

import chex
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from perceptjax import envs
from perceptjax.envs.goal_point_mass import VARIANTS, GoalPointMass, point_mass_xml


def _at_rest(env, p, task):
    """A state of ``task`` at position ``p`` with zero velocity (jax backend)."""
    s = env.reset_task(jax.random.PRNGKey(0), task)
    x = jnp.concatenate([jnp.asarray(p, jnp.float64), jnp.zeros(2)])
    return s.replace(pipeline_state=x, obs=x)


def test_model_is_the_spec_point_mass():
    m = mujoco.MjModel.from_xml_string(point_mass_xml(0.02))
    assert m.opt.timestep == 0.02 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert (m.nq, m.nv, m.nu) == (2, 2, 2)
    np.testing.assert_array_equal(m.body_mass, [0.0, 1.0])
    np.testing.assert_array_equal(m.dof_damping, [1.0, 1.0])
    np.testing.assert_array_equal(m.dof_armature, [0.0, 0.0])
    np.testing.assert_array_equal(m.actuator_gear[:, 0], [1.0, 1.0])
    np.testing.assert_array_equal(m.actuator_ctrlrange, [[-1.0, 1.0], [-1.0, 1.0]])
    sphere = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "mass")
    assert m.geom_size[sphere, 0] == 0.05
    assert m.geom_contype[sphere] == 0 and m.geom_conaffinity[sphere] == 0
    assert m.nsite == 4  # the default draws all four goals
    assert GoalPointMass("pmdup").mj_model.nsite == 3


def test_dynamics_match_mujoco_c_engine_and_mjx():
    """jax backend == MuJoCo C (mj_step) == MJX to 1e-9 over 100 random (partly out of
    range) actions pushing towards the goal, for a vmapped batch of 3 episodes under jit
    (h = 0.05 s); the step is Euler with implicit damping, not explicit Euler."""
    env_jax = GoalPointMass("pmdup", timestep=0.05)
    env_mjx = GoalPointMass("pmdup", timestep=0.05, backend="mjx")
    assert (env_jax.backend, env_mjx.backend) == ("jax", "mjx")
    B, n = 3, 100
    rng = np.random.default_rng(3)
    tasks = jnp.array([0, 1, 3], jnp.int32)  # goals (1, 0), (-1, 0), (0, 1)
    us = rng.uniform(-1.5, 1.5, (B, n, 2)) + 0.5 * np.asarray(env_jax.goals[tasks])
    us, keys = jnp.asarray(us), jax.random.split(jax.random.PRNGKey(1), B)

    def rollout(env):
        def one(key, task, us):
            def body(s, u):
                s = env.step(s, u)
                return s, (s.obs, s.reward, s.metrics["distance"], s.info["t"])

            s0 = env.reset_task(key, task)
            return s0.obs, jax.lax.scan(body, s0, us)[1]

        return jax.jit(jax.vmap(one))(keys, tasks, us)

    x0_jax, (xs_jax, r_jax, d_jax, t_jax) = rollout(env_jax)
    x0_mjx, (xs_mjx, r_mjx, d_mjx, _) = rollout(env_mjx)
    chex.assert_shape([xs_jax, xs_mjx], (B, n, 4))
    assert xs_jax.dtype == xs_mjx.dtype == jnp.float64
    np.testing.assert_array_equal(x0_jax, x0_mjx)

    m = env_jax.mj_model
    xs_c = np.zeros((B, n, 4))
    for b in range(B):
        data = mujoco.MjData(m)
        data.qpos[:] = np.asarray(x0_jax[b, :2])
        for i, u in enumerate(np.asarray(us[b])):
            data.ctrl[:] = u
            mujoco.mj_step(m, data)
            xs_c[b, i] = np.concatenate([data.qpos, data.qvel])

    assert float(r_jax.max()) > 0.5  # the rewards compared are not all 0
    np.testing.assert_allclose(xs_jax, xs_c, rtol=0, atol=1e-9)
    np.testing.assert_allclose(xs_mjx, xs_c, rtol=0, atol=1e-9)
    np.testing.assert_allclose(r_mjx, r_jax, rtol=0, atol=1e-9)
    np.testing.assert_allclose(d_mjx, d_jax, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(t_jax, np.broadcast_to(np.arange(1, n + 1), (B, n)))

    # Explicit Euler (v' = v + h (u − d v)) drifts well beyond the tolerance.
    h, x, xs_explicit = env_jax.timestep, np.asarray(x0_jax[0]), []
    for u in np.clip(np.asarray(us[0]), -1, 1):
        v = x[2:] + h * (u - x[2:])
        x = np.concatenate([x[:2] + h * v, v])
        xs_explicit.append(x)
    assert np.abs(np.array(xs_explicit) - xs_c[0]).max() > 1e-6


def test_reward_values_on_the_new_position():
    env = GoalPointMass("pm2")
    zero = jnp.zeros(2)
    cases = [  # (task, position, reward): a resting mass stays put under a zero action
        (0, (-1.0, 0.0), 1.0),
        (0, (-1.1, 0.0), 0.5),
        (0, (-1.0, 0.1), 0.5),
        (0, (-1.25, 0.0), 0.0),
        (0, (1.0, 0.0), 0.0),  # the other task's goal
        (1, (1.0, 0.0), 1.0),
        (1, (0.95, 0.0), 0.75),
    ]
    for task, p, r in cases:
        nxt = env.step(_at_rest(env, p, task), zero)
        np.testing.assert_allclose(nxt.reward, r, atol=1e-12)
        np.testing.assert_allclose(
            nxt.metrics["distance"], np.linalg.norm(np.subtract(p, env.goals[task, 0]))
        )
        assert float(nxt.done) == 0.0 and int(nxt.info["t"]) == 1
    # The reward is that of the new position: from just outside, a push moves it inside.
    s = _at_rest(env, (1.0 - 0.2 - 1e-3, 0.0), 1)
    s = s.replace(obs=s.obs.at[2].set(1.0), pipeline_state=s.pipeline_state.at[2].set(1.0))
    assert float(env.reward_at(s.obs[:2], 1)) == 0.0
    assert float(env.step(s, jnp.array([1.0, 0.0])).reward) > 0.0


def test_pm4_any_goal_rewards_and_pmdup_duplicate_tasks():
    pm4 = GoalPointMass("pm4")
    assert pm4.num_tasks == 1 and pm4.goals.shape == (1, 4, 2)
    for g in [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)]:
        np.testing.assert_allclose(pm4.step(_at_rest(pm4, g, 0), jnp.zeros(2)).reward, 1.0)
    np.testing.assert_allclose(pm4.reward_at(jnp.array([0.0, -1.1]), 0), 0.5)
    np.testing.assert_allclose(pm4.reward_at(jnp.array([0.7, 0.7]), 0), 0.0)

    dup = GoalPointMass("pmdup")
    assert dup.num_tasks == 4 and dup.goals.shape == (4, 1, 2)
    ps = jnp.asarray(np.random.default_rng(0).uniform(-1.3, 1.3, (2000, 2)))
    r = jnp.stack([dup.reward_at(ps, t) for t in range(4)])  # [4, 2000]
    np.testing.assert_array_equal(r[0], r[2])
    assert jnp.any(r[0] > 0) and not jnp.array_equal(r[0], r[1])
    # Padded goal sets: pm2 / pmdup have one goal per task, pm4 four; masks are all True.
    for v, shape in [("pm2", (2, 1)), ("pm4", (1, 4)), ("pmdup", (4, 1))]:
        e = GoalPointMass(v)
        assert e.goal_mask.shape == shape and e.goal_mask.dtype == jnp.bool_
        assert bool(e.goal_mask.all())


def test_reset_noise_and_task_statistics():
    n = 4000
    keys = jax.random.split(jax.random.PRNGKey(7), n)
    env = GoalPointMass("pmdup", start_noise=0.01)
    s = jax.jit(jax.vmap(env.reset))(keys)
    p, v = np.asarray(s.obs[:, :2]), np.asarray(s.obs[:, 2:])
    np.testing.assert_array_equal(v, 0.0)
    assert np.abs(p.mean(0)).max() < 4 * 0.01 / np.sqrt(n)
    np.testing.assert_allclose(p.std(0), 0.01, rtol=0.05)
    assert abs(np.corrcoef(p.T)[0, 1]) < 0.1
    counts = np.bincount(np.asarray(s.info["task"]), minlength=4)
    assert counts.shape == (4,) and np.all(np.abs(counts - n / 4) < 5 * np.sqrt(n * 3 / 16))
    assert s.info["task"].dtype == jnp.int32 and s.info["t"].dtype == jnp.int32
    np.testing.assert_array_equal(s.info["t"], 0)
    np.testing.assert_array_equal(s.reward, 0.0)
    np.testing.assert_array_equal(s.done, 0.0)
    # Noise-free starts sit at the origin; reset_task keeps the task it is given (traced too).
    quiet = GoalPointMass("pm2", start_noise=0.0)
    s0 = quiet.reset_task(keys[0], 1)
    np.testing.assert_array_equal(s0.obs, 0.0)
    np.testing.assert_allclose(s0.metrics["distance"], 1.0)
    assert int(jax.jit(quiet.reset_task)(keys[0], jnp.int32(1)).info["task"]) == 1


def test_nearest_goal():
    env = GoalPointMass("pmdup")
    np.testing.assert_array_equal(env.goal_points, [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0]])
    assert GoalPointMass("pm2").goal_points.shape == (2, 2)
    assert GoalPointMass("pm4").goal_points.shape == (4, 2)
    p = jnp.array([[[0.9, 0.1], [-2.0, 0.0]], [[0.1, 0.8], [0.0, -1.0]]])  # [2, 2, 2]
    idx, dist = env.nearest_goal(p)
    chex.assert_shape([idx, dist], (2, 2))
    assert idx.dtype == jnp.int32
    np.testing.assert_array_equal(idx, [[0, 1], [2, 0]])
    np.testing.assert_allclose(
        dist, [[np.sqrt(0.02), 1.0], [np.sqrt(0.05), np.sqrt(2.0)]], rtol=1e-12
    )
    i, d = env.nearest_goal(jnp.array([-1.0, 0.05]))
    assert i.shape == () and int(i) == 1
    np.testing.assert_allclose(d, 0.05)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"variant": "pm3"}, "variant"),
        ({"horizon": 0}, "horizon"),
        ({"horizon": 10.0}, "horizon"),
        ({"horizon": True}, "horizon"),
        ({"backend": "generalized"}, "backend"),
        ({"goal_radius": 0.0}, "goal_radius"),
        ({"goal_radius": float("nan")}, "goal_radius"),
        ({"start_noise": -0.1}, "start_noise"),
        ({"start_noise": "0.1"}, "start_noise"),
        ({"timestep": -0.01}, "timestep"),
        ({"timestep": float("inf")}, "timestep"),
    ],
)
def test_bad_arguments_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        GoalPointMass(**kwargs)


def test_bad_task_names_the_argument():
    with pytest.raises(ValueError, match="`task`"):
        GoalPointMass("pm2").reset_task(jax.random.PRNGKey(0), 2)


def test_registry_forwards_kwargs():
    for v in VARIANTS:
        assert v in envs.registered()
    env = envs.make("pm4", horizon=7, goal_radius=0.3)
    assert isinstance(env, GoalPointMass)
    assert (env.variant, env.horizon, env.goal_radius, env.num_tasks) == ("pm4", 7, 0.3, 1)
    assert (env.observation_size, env.action_size) == (4, 2)


def test_jit_vmap_batch_shapes():
    # (MJX under jit + vmap: test_dynamics_match_mujoco_c_engine_and_mjx.)
    env = GoalPointMass("pmdup")
    B, n = 8, 20

    @jax.jit
    def run(key):
        k_reset, k_act = jax.random.split(key)
        s = jax.vmap(env.reset)(jax.random.split(k_reset, B))
        us = jax.random.uniform(k_act, (n, B, 2), minval=-1.0, maxval=1.0)

        def body(s, u):
            s = jax.vmap(env.step)(s, u)
            return s, (s.obs, s.reward)

        return jax.lax.scan(body, s, us)

    s, (obs, rew) = run(jax.random.PRNGKey(0))
    chex.assert_shape(obs, (n, B, env.observation_size))
    chex.assert_shape(rew, (n, B))
    chex.assert_shape([s.reward, s.done, s.metrics["distance"], s.info["task"], s.info["t"]], (B,))
    chex.assert_shape(s.obs, (B, 4))
    chex.assert_tree_all_finite((obs, rew))
    np.testing.assert_array_equal(s.info["t"], n)
    assert s.info["task"].dtype == jnp.int32
