"""The chapter-7 gripper-pusher with an actuated gripper: model, resets, the coupled
fingers, forward kinematics and the scripted grasp and push experts."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from perceptjax import envs
from perceptjax.envs.grasp_pusher import OBS, GraspPusher, arm_ik, expert_action, grasp_point


@pytest.fixture(scope="module")
def env():
    return GraspPusher("mixed")


def test_model_has_five_actuators_and_coupled_fingers(env):
    m = env.mj_model
    assert m.nu == 5 and env.action_size == 5 and env.observation_size == 19
    assert m.neq == 1 and m.eq_type[0] == mujoco.mjtEq.mjEQ_JOINT
    d = mujoco.MjData(m)
    for command, target in ((-1.0, -0.03), (1.0, 0.015)):  # closed / open (joint limit)
        d.ctrl[4] = command
        for _ in range(400):
            mujoco.mj_step(m, d)
        np.testing.assert_allclose(d.qpos[4:6], target, atol=2e-3)
        assert abs(d.qpos[4] - d.qpos[5]) < 1e-3  # the equality keeps the fingers together
    assert "grasp_pusher" in envs.registered()
    with pytest.raises(ValueError, match="`mode`"):
        GraspPusher("lift")


def test_forward_and_inverse_kinematics_match_mujoco(env):
    m = env.mj_model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = np.concatenate([rng.uniform([-0.9, 0.6, -1.0], [0.9, 2.0, 1.0]), [0.0]])
        d.qpos[:4] = q
        mujoco.mj_forward(m, d)
        site = d.site_xpos[env._grasp][:2]
        np.testing.assert_allclose(np.asarray(grasp_point(jnp.asarray(q))), site, atol=1e-6)
        psi = q[:3].sum()
        q_ik = arm_ik(jnp.asarray(site), jnp.asarray(psi), jnp.asarray(q))
        np.testing.assert_allclose(np.asarray(q_ik), q, atol=1e-5)


@pytest.fixture(scope="module")
@jax.numpy_rank_promotion("allow")  # mjx's own kinematics broadcast implicitly
def expert_episodes(env):
    """32 mixed-mode resets and the scripted expert of each start's skill run from them
    (one compiled function): ``(first observations, push-start flags, grasped at the end,
    block–goal distance at the end)``."""

    def episode(key):
        s = env.reset(key)
        skill = s.info["push_start"].astype(jnp.int32)

        def step(st, _):
            return env.step(st, expert_action(st.obs, skill)), None

        last, _ = jax.lax.scan(step, s, None, length=env.horizon)
        return s.obs, s.info["push_start"], last.metrics["grasped"], last.metrics["block_goal"]

    with jax.numpy_rank_promotion("allow"):
        out = jax.jit(jax.vmap(episode))(jax.random.split(jax.random.PRNGKey(3), 32))
    return tuple(np.asarray(v) for v in out)


def test_resets_follow_their_mode(expert_episodes):
    obs, push, _, _ = expert_episodes
    assert 0.2 < push.mean() < 0.8  # mixed: both kinds
    grasped = np.asarray(GraspPusher.grasped(jnp.asarray(obs)))
    np.testing.assert_array_equal(grasped, push.astype(grasped.dtype))  # in hand ⇔ push start
    block, goal = obs[:, 12:14], obs[:, 17:19]
    r = np.linalg.norm(block, axis=-1)
    assert np.all((r > 0.29) & (r < 0.56))
    assert np.all(np.linalg.norm(goal - block, axis=-1) > 0.15)
    hand = obs[:, slice(*OBS["grasp"])]
    assert np.all(np.linalg.norm(block - hand, axis=-1)[~push] > 0.12)


def test_scripted_experts_grasp_and_push(expert_episodes):
    """From the random starts: the grasp expert ends holding the block, the push expert
    (block in the hand) ends with the block within 5 cm of the goal, in ≥ 80 %."""
    _, push, grasped, block_goal = expert_episodes
    assert grasped[~push].mean() >= 0.8
    assert (block_goal[push] < 0.05).mean() >= 0.8
    assert grasped[push].mean() >= 0.8  # the push keeps the block in the hand


def test_expert_rejects_a_batch_and_an_unknown_skill():
    with pytest.raises(ValueError, match="`obs`"):
        expert_action(jnp.zeros((4, 19)), 0)
    with pytest.raises(ValueError, match="`skill`"):
        expert_action(jnp.zeros(19), 2)
