"""Chapter-8 manipulation scenes: the model, tasks, observation, spring and rail forces,
rewards, bad input; the rail's release and the block at rest under stepping (slow)."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax import envs
from perceptjax.envs import manipulation as mp

CX, CY = mp.CENTER


def _data(env, block_p, block_w=(0.0, 0.0, 0.0)):
    """MJX data with the block at ``block_p`` spinning at ``block_w`` (body frame), its
    orientation the identity (no forward pass: the force laws read qpos, qvel and xmat)."""
    from mujoco import mjx

    d = mjx.make_data(env.sys)
    q = d.qpos.at[7:10].set(jnp.asarray(block_p, d.qpos.dtype)).at[10].set(1.0)
    v = d.qvel.at[10:13].set(jnp.asarray(block_w, d.qvel.dtype))
    return d.replace(qpos=q, qvel=v, xmat=d.xmat.at[:].set(jnp.eye(3, dtype=d.xmat.dtype)))


def test_model_arm_block_and_tasks():
    env = mp.Manipulation("lwall", "pretrain")
    m = env.mj_model
    assert (m.nu, m.nq, m.nv, m.nmocap) == (7, 14, 13, 1)  # 7 hinges + the block's free joint
    np.testing.assert_array_equal(m.actuator_gear[:, 0], 2.0)  # brax pusher's 2 N·m
    np.testing.assert_array_equal(m.actuator_ctrlrange, [[-1.0, 1.0]] * 7)
    assert np.isclose(m.body_mass[m.body("block").id], mp.BLOCK_MASS)
    arm = slice(m.body("r_shoulder_pan_link").id, m.body("block").id)
    assert np.all(m.body_gravcomp[arm] == 1.0) and m.body_gravcomp[m.body("block").id] == 0
    assert env.observation_size == 27 and env.action_size == 7
    for scene in mp.SCENES:
        assert mp.Manipulation(scene, "pretrain").num_tasks == 2
        assert mp.Manipulation(scene, "transfer").num_tasks == 1
        assert {f"{scene}_pretrain", scene} <= set(envs.registered())
    assert env.task_names == ("push", "lift")


def test_bad_input_names_the_argument():
    with pytest.raises(ValueError, match="scene"):
        mp.Manipulation("maze")
    with pytest.raises(ValueError, match="phase"):
        mp.Manipulation("lwall", "test")
    with pytest.raises(ValueError, match="horizon"):
        mp.Manipulation("lwall", horizon=0)
    with pytest.raises(ValueError, match="task"):
        mp.Manipulation("lwall", "transfer").reset_task(jax.random.PRNGKey(0), 1)
    with pytest.raises(ValueError, match="arm_start"):
        mp.Manipulation("lwall", arm_start="above")


def _near_block_checks(scene, phase):
    """Every task's near-block start: the tip within tolerance of its target, the joints in
    range, and no tip contact with the block, the walls or the fixture at reset (MuJoCo)."""
    import mujoco

    env = mp.Manipulation(scene, phase, arm_start="near_block")
    m = env.mj_model
    d = mujoco.MjData(m)
    wrist = m.body("r_wrist_roll_link").id
    for k, t in enumerate(env.tasks):
        q = np.asarray(env._arm_q[k], np.float64)
        assert np.all(q >= m.jnt_range[:7, 0] - 1e-6) and np.all(q <= m.jnt_range[:7, 1] + 1e-6)
        assert env.near_block_error[k] <= mp.NEAR_BLOCK_TOLERANCE
        for angle in (0.0, np.pi / 2, np.pi, 3 * np.pi / 2) if t.ring > 0 else (0.0,):
            d.qpos[:] = 0.0
            d.qpos[:7] = q
            d.qpos[7:10] = np.asarray(t.start) + t.ring * np.array(
                [np.cos(angle), np.sin(angle), 0]
            )
            d.qpos[10] = 1.0
            d.mocap_pos[0] = np.asarray(env._fixture[k])
            mujoco.mj_forward(m, d)
            site = d.site_xpos[m.site("tip").id]
            target = np.asarray(t.start) + np.asarray(mp.NEAR_BLOCK_TIP[t.name])
            np.testing.assert_allclose(site, target, atol=mp.NEAR_BLOCK_TOLERANCE)
            touching = [
                (m.geom(c.geom1).name, m.geom(c.geom2).name)
                for c in d.contact[: d.ncon]
                if wrist in (m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2])
            ]
            assert not touching, (scene, t.name, angle, touching)


@pytest.mark.slow
@pytest.mark.parametrize("scene", mp.SCENES)
def test_near_block_start_is_clear(scene):
    for phase in mp.PHASES:
        _near_block_checks(scene, phase)
    if scene == "lwall":
        with pytest.raises(ValueError, match="target"):
            mp.near_block_pose(mp.Manipulation("lwall").mj_model, (3.0, 0.0, 0.05))


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_reset_observation_fixture_and_ring():
    """The observation is [q (7), q̇ (7), block p (3), quat (4), v (3), goal (3)]; the block
    starts on the 0.2 m ring; the L-wall is parked in pre-training and sits at C only in
    the transfer task."""
    env = mp.Manipulation("lwall", "pretrain")
    reset = jax.jit(env.reset_task)
    for key, task in ((0, 0), (1, 1), (2, 0)):
        s = reset(jax.random.PRNGKey(key), task)
        chex.assert_shape(s.obs, (27,))
        d = s.pipeline_state
        np.testing.assert_allclose(s.obs[:7], d.qpos[:7])
        np.testing.assert_allclose(s.obs[7:14], d.qvel[:7])
        np.testing.assert_allclose(s.obs[14:21], d.qpos[7:14])
        np.testing.assert_allclose(s.obs[21:24], d.qvel[7:10])
        np.testing.assert_allclose(s.obs[24:], env.tasks[task].goal, rtol=1e-6)
        r = np.linalg.norm(np.asarray(s.obs[14:16]) - [CX, CY])
        assert abs(r - 0.2) < 0.015, r
        np.testing.assert_allclose(d.mocap_pos[0], mp.PARKED)
        assert float(s.reward) == 0.0 and int(s.info["task"]) == task
    tr = mp.Manipulation("lwall", "transfer")
    np.testing.assert_allclose(tr._fixture, [[CX, CY, 0.0]])
    assert tr.tasks[0].reward == "sparse_goal" and not tr.tasks[0].spring


def test_spring_force_on_the_block():
    env = mp.Manipulation("spring_wall", "pretrain")
    external = jax.jit(env._external)
    anchor = jnp.asarray(env.tasks[0].start)
    d = _data(env, anchor + jnp.asarray([0.1, -0.05, 0.0]))
    f = external(d, 0, False, anchor)[env._block_body]  # the spring task
    np.testing.assert_allclose(f[:3], [-2.0, 1.0, 0.0], atol=1e-5)  # −k (p − p₀), k = 20
    np.testing.assert_allclose(f[3:], 0.0)
    np.testing.assert_allclose(external(d, 1, False, anchor), 0.0)  # the wall task: none


def test_rail_force_pulls_onto_the_axis_and_damps_rotation():
    env = mp.Manipulation("rail_push", "transfer", horizon=5)
    external = jax.jit(env._external)
    axis = np.array([CX, CY - mp.RAIL_OFFSET])
    anchor = jnp.asarray(env.tasks[0].start)
    d = _data(env, [*(axis + [0.01, 0.0]), mp.BLOCK_HALF], (0.0, 0.0, 2.0))  # spinning about z
    f = external(d, 0, True, anchor)[env._block_body]
    np.testing.assert_allclose(f[:3], [-mp.RAIL_K * 0.01, 0.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(f[3:], [0.0, 0.0, -mp.RAIL_ANGULAR_C * 2.0], atol=1e-7)
    np.testing.assert_allclose(external(d, 0, False, anchor), 0.0)  # released: no force


def test_rewards_sparse_lift_and_shaped():
    lw = mp.Manipulation("lwall", "pretrain")
    goal = jnp.asarray(lw.tasks[0].goal)
    r, d, ok = lw.reward_parts(goal + jnp.asarray([0.04, 0.0, 0.0]), 0)
    assert float(r) == 1.0 and bool(ok) and np.isclose(float(d), 0.04)
    r, _, ok = lw.reward_parts(goal + jnp.asarray([0.06, 0.0, 0.0]), 0)
    assert float(r) == 0.0 and not bool(ok)
    low = jnp.asarray([CX + 0.2, CY, mp.BLOCK_HALF + 0.09])
    assert float(lw.reward_parts(low, 1)[0]) == 0.0
    assert float(lw.reward_parts(low.at[2].add(0.02), 1)[0]) == 1.0  # bottom 0.11 m up
    rp = mp.Manipulation("rail_push", "transfer")
    top = jnp.asarray([CX, CY, mp.TABLE[2] + mp.BLOCK_HALF])
    for off, extra in ((0.3, 0.0), (0.03, 1.0)):
        r, d, _ = rp.reward_parts(top + jnp.asarray([off, 0.0, 0.0]), 0)
        np.testing.assert_allclose(float(r), 1.0 - np.tanh(2 * off) + extra, rtol=1e-6)


@pytest.mark.slow
def test_rail_holds_then_releases_and_the_block_rests():
    """Stepping: a block 1 cm off the rail is pulled onto it and stays on the floor; lifted
    to table height, the rail lets go for good; with zero torques a block on the floor of
    the L-wall scene stays put (no drift, no jitter)."""
    env = mp.Manipulation("rail_push", "transfer", horizon=5)
    reset, step = jax.jit(env.reset_task), jax.jit(env.step)
    s = reset(jax.random.PRNGKey(0), 0)
    axis = np.array([CX, CY - mp.RAIL_OFFSET])
    d = s.pipeline_state
    s = s.replace(pipeline_state=d.replace(qpos=d.qpos.at[7:9].set(jnp.asarray(axis + [0.01, 0]))))
    for _ in range(20):
        s = step(s, jnp.zeros(7))
    p = np.asarray(s.obs[14:17])
    assert np.linalg.norm(p[:2] - axis) < 2e-3 and abs(p[2] - mp.BLOCK_HALF) < 2e-3
    assert bool(s.info["held"])
    d = s.pipeline_state
    up = d.qpos.at[9].set(mp.TABLE[2] + mp.BLOCK_HALF + 0.01)
    s = step(s.replace(pipeline_state=d.replace(qpos=up)), jnp.zeros(7))
    assert not bool(s.info["held"])
    for _ in range(5):
        s = step(s, jnp.zeros(7))
    assert not bool(s.info["held"])  # it stays released after the block falls back
    lw = mp.Manipulation("lwall", "pretrain", start_noise=0.0)
    s = lw.reset_task(jax.random.PRNGKey(1), 0)
    p0 = np.asarray(s.obs[14:17])
    lstep = jax.jit(lw.step)
    for _ in range(20):
        s = lstep(s, jnp.zeros(7))
    assert np.linalg.norm(np.asarray(s.obs[14:17]) - p0) < 2e-3
    assert np.all(np.isfinite(np.asarray(s.obs)))
