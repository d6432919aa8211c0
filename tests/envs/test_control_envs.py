"""Control environments: registry, TVLG-state consistency, observations, costs."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax import envs


def test_registry_names_and_unknown_name():
    assert {"point_mass", "reacher", "gripper_pusher"} <= set(envs.registered())
    with pytest.raises(ValueError, match="`name`"):
        envs.make("hockey")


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
        s = reacher.reset_to(3)
        xs, obs = [], []
        for _ in range(4):
            s = reacher.step(s, jnp.array([0.3, -0.2]))
            x = reacher.tvlg_state(s)
            xs.append(x)
            obs.append((reacher.policy_observation(x), s.obs))
        return xs, obs

    xs, obs = run()
    x, x2 = xs[2], xs[3]
    assert x.shape == (reacher.state_size,)
    for from_state, env_obs in obs:
        np.testing.assert_allclose(from_state, env_obs, atol=1e-6)
    assert obs[0][1].shape == (reacher.observation_size,)
    # Fingertip velocity in the state matches a finite difference of fingertip positions.
    fd = (x2[4:6] - x[4:6]) / reacher.dt
    np.testing.assert_allclose(0.5 * (x[6:8] + x2[6:8]), fd, rtol=0.2, atol=0.02)


@jax.numpy_rank_promotion("allow")  # mjx's own kinematics broadcast implicitly
def test_pusher_state_and_grasp_velocity():
    env = envs.make("gripper_pusher")
    s = jax.jit(env.reset_to)(0)
    x = env.tvlg_state(s)
    assert x.shape == (env.state_size,)
    block, goal = np.asarray(x[14:16]), np.asarray(x[20:22])
    np.testing.assert_allclose(block, [0.32, 0.34])
    np.testing.assert_allclose(goal, [0.25, 0.55])
    np.testing.assert_allclose(env.distance(x), np.linalg.norm(block - goal))
    # Grasp-point velocity (site Jacobian) matches a finite difference.
    step = jax.jit(env.step)
    s1 = step(s, jnp.array([0.5, 0.0, 0.0, 0.0]))
    s2 = step(s1, jnp.array([0.5, 0.0, 0.0, 0.0]))
    x1, x2 = env.tvlg_state(s1), env.tvlg_state(s2)
    dt = env.n_frames * env.mj_model.opt.timestep
    np.testing.assert_allclose(
        0.5 * (x1[11:14] + x2[11:14]), (x2[8:11] - x1[8:11]) / dt, rtol=0.2, atol=0.02
    )
