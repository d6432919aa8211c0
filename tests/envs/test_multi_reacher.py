"""Chapter-7 multi-target reacher: dynamics against MuJoCo and MJX, kinematics, targets,
observation layout, rewards and metrics, arguments, shapes, and a brax PPO smoke run.

Every JAX computation here is jitted once (CPU compiles dominate the run time)."""

import math

import chex
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from perceptjax import envs
from perceptjax.envs.multi_reacher import (
    MultiReacher,
    multi_reacher_xml,
    obs_layout,
    separation_bound,
)


@pytest.fixture(scope="module")
def env():
    return MultiReacher(num_targets=2)


def _controls(n, seed):
    """``n`` controls [n, 2]: a saturated spin-up (|u| > 1; the arm reaches ~50 rad/s),
    then random ones, partly out of range."""
    rng = np.random.default_rng(seed)
    us = rng.uniform(-1.5, 1.5, (n, 2))
    us[: n // 2] = [1.5, -1.3]
    return us


TARGETS = np.array([[0.15, -0.05], [-0.1, 0.12]])
US = _controls(60, seed=1)


def _c_rollout(m, x0, us, n_frames=2, armature=None):
    """MuJoCo C engine: ``[q, q̇]`` after each control of ``us`` [n, 2] -> [n, 4]."""
    if armature is not None:
        m = mujoco.MjModel.from_xml_string(multi_reacher_xml(2))
        m.dof_armature[:] = armature
    data = mujoco.MjData(m)
    data.qpos[:], data.qvel[:] = x0[:2], x0[2:]
    out = []
    for u in us:
        data.ctrl[:] = u
        for _ in range(n_frames):
            mujoco.mj_step(m, data)
        out.append(np.concatenate([data.qpos, data.qvel]))
    return np.array(out)


def _no_bias_rollout(m, x0, us, n_frames=2):
    """The implicit-damping Euler step with MuJoCo's M but WITHOUT the bias c(q, q̇)."""
    data, h, damp = mujoco.MjData(m), m.opt.timestep, m.dof_damping
    data.qpos[:], data.qvel[:] = x0[:2], x0[2:]
    out = []
    for u in us:
        for _ in range(n_frames):
            mujoco.mj_forward(m, data)
            M = np.zeros((2, 2))
            mujoco.mj_fullM(m, data, M)
            tau = 200.0 * np.clip(u, -1, 1) - damp * data.qvel
            data.qvel[:] = data.qvel + h * np.linalg.solve(M + h * np.diag(damp), tau)
            data.qpos[:] = data.qpos + h * data.qvel
        out.append(np.concatenate([data.qpos, data.qvel]))
    return np.array(out)


def _episode(e):
    """Jitted ``(key, targets [K, 2], reward slot j, us [n, 2]) -> (start state, per-step
    outputs)`` of env ``e`` from ``reset_with``."""

    def run(key, targets, j, us):
        def body(s, u):
            s = e.step(s, u)
            tip, dist = e.fingertip(s.pipeline_state), e.target_distances(s)
            out = {"x": e.joint_state(s.pipeline_state), "obs": s.obs, "reward": s.reward}
            out.update(tip=tip, dists=dist, reached=e.reached(s), t=s.info["t"], done=s.done)
            return s, {**out, **s.metrics}

        s0 = e.reset_with(key, targets, j)
        return s0, jax.lax.scan(body, s0, us)[1]

    return jax.jit(run)


def _run(run, j=0):
    return run(jax.random.PRNGKey(3), jnp.asarray(TARGETS), jnp.int32(j), jnp.asarray(US))


@pytest.fixture(scope="module")
def episode(env):
    """The 60-control episode of the jax backend (horizon 50), reward slots 0 and 1."""
    run = _episode(env)
    return {j: _run(run, j) for j in (0, 1)}


def test_model_is_brax_reacher_arm_with_target_sites():
    m = mujoco.MjModel.from_xml_string(multi_reacher_xml(3, timestep=0.02, success_radius=0.03))
    assert m.opt.timestep == 0.02 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    np.testing.assert_array_equal(m.opt.gravity, [0.0, 0.0, -9.81])
    assert (m.nq, m.nv, m.nu, m.nsite) == (2, 2, 2, 3)
    assert MultiReacher(num_targets=1).mj_model.nsite == 1
    np.testing.assert_array_equal(m.jnt_limited, [False, False])  # elbow unlimited [choice]
    np.testing.assert_array_equal(m.dof_armature, [1.0, 1.0])
    np.testing.assert_array_equal(m.dof_damping, [1.0, 1.0])
    np.testing.assert_array_equal(m.actuator_gear[:, 0], [200.0, 200.0])
    np.testing.assert_array_equal(m.actuator_ctrlrange, [[-1.0, 1.0], [-1.0, 1.0]])
    np.testing.assert_array_equal(m.geom_contype, 0)
    np.testing.assert_array_equal(m.geom_conaffinity, 0)
    for k in range(3):
        site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"target{k}")
        assert site >= 0 and m.site_size[site, 0] == 0.03
    tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "fingertip")
    np.testing.assert_array_equal(m.body_pos[tip], [0.11, 0.0, 0.0])
    assert m.nbody == 4  # world, two links, fingertip: no target body
    # The masses and inertias are those brax's reacher.xml compiles to (inertiafromgeom).
    import brax.envs

    ref = mujoco.MjModel.from_xml_path(brax.envs.__path__[0] + "/assets/reacher.xml")
    for name in ["body_mass", "body_inertia", "body_ipos", "body_iquat", "body_pos"]:
        np.testing.assert_array_equal(getattr(m, name), getattr(ref, name)[:4], err_msg=name)


def test_mass_matrix_bias_and_fingertip_match_mujoco(env):
    """M(q) == MuJoCo's dense inertia (armature included), c(q, q̇) == qfrc_bias, and the
    fingertip == data.xpos of the fingertip body, at random states incl. fast spinning."""
    m, data = env.mj_model, mujoco.MjData(env.mj_model)
    tip = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "fingertip")
    rng = np.random.default_rng(0)
    x = rng.uniform(-1.0, 1.0, (20, 4)) * np.array([7.0, 7.0, 150.0, 150.0])
    M, c, p = jax.jit(
        jax.vmap(lambda x: (env.mass_matrix(x[:2]), env.bias(x[:2], x[2:]), env.fingertip(x)))
    )(jnp.asarray(x))
    for i in range(len(x)):
        data.qpos[:], data.qvel[:] = x[i, :2], x[i, 2:]
        mujoco.mj_forward(m, data)
        M_ref = np.zeros((2, 2))
        mujoco.mj_fullM(m, data, M_ref)
        np.testing.assert_allclose(M[i], M_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(c[i], data.qfrc_bias, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(p[i], data.xpos[tip, :2], rtol=0, atol=1e-12)
    assert np.abs(c).max() > 1.0  # the bias checked is not negligible


def test_dynamics_match_mujoco_c_engine(env, episode):
    """jax backend == mj_step (n_frames = 2 per control) to 1e-9 over 60 controls with a
    saturated spin-up. The comparison can fail: without the bias, or without the armature,
    the trajectory is off by far more than the tolerance."""
    s0, out = episode[0]
    x0, xs = np.asarray(s0.pipeline_state), out["x"]
    assert xs.dtype == jnp.float64
    xs_c = _c_rollout(env.mj_model, x0, US)
    assert np.abs(xs_c[:, 2:]).max() > 40.0  # fast spinning
    np.testing.assert_allclose(xs, xs_c, rtol=0, atol=1e-9)
    assert np.abs(_no_bias_rollout(env.mj_model, x0, US) - xs_c).max() > 1e-3
    assert np.abs(_c_rollout(None, x0, US, armature=0.0) - xs_c).max() > 1e-3


def test_mjx_backend_matches_jax_backend(env, episode):
    env_mjx = MultiReacher(num_targets=2, backend="mjx")
    assert (env.backend, env_mjx.backend) == ("jax", "mjx")
    with jax.numpy_rank_promotion("allow"):
        s0_m, out_m = _run(_episode(env_mjx))
    s0, out = episode[0]
    np.testing.assert_array_equal(env_mjx.joint_state(s0_m.pipeline_state), s0.pipeline_state)
    np.testing.assert_array_equal(s0_m.obs, s0.obs)
    for k in ["x", "obs", "reward", "distance", "final_distance"]:
        np.testing.assert_allclose(out_m[k], out[k], rtol=0, atol=1e-9, err_msg=k)


B, N_STEPS = 8, 10


@pytest.fixture(scope="module")
def batch_run(env):
    """Jitted ``key -> (reset states, final states, obs, rewards)`` of B = 8 vmapped
    episodes of 10 random controls."""

    @jax.jit
    def run(key):
        k_reset, k_act = jax.random.split(key)
        s0 = jax.vmap(env.reset)(jax.random.split(k_reset, B))
        us = jax.random.uniform(k_act, (N_STEPS, B, 2), minval=-1.0, maxval=1.0)

        def body(s, u):
            s = jax.vmap(env.step)(s, u)
            return s, (s.obs, s.reward)

        s, (obs, rew) = jax.lax.scan(body, s0, us)
        return s0, s, obs, rew

    return run


@pytest.fixture(scope="module")
def resets(batch_run):
    """504 reset states (63 batches of 8 from one compiled function), stacked."""
    keys = jax.random.split(jax.random.PRNGKey(0), 63)
    states = [batch_run(k)[0] for k in keys]
    return jax.tree.map(lambda *x: np.concatenate(x), *states)


def _pair_distances(t):
    K = t.shape[-2]
    return np.linalg.norm(t[:, :, None] - t[:, None], axis=-1)[:, *np.triu_indices(K, 1)]


def test_reset_targets_in_annulus_and_separated(env, resets):
    t = resets.info["targets"]  # [504, 2, 2]
    assert t.shape == (504, 2, 2)
    r = np.linalg.norm(t, axis=-1)
    assert r.min() >= env.target_min_radius and r.max() <= env.target_radius
    assert _pair_distances(t).min() >= env.min_separation
    assert len(np.unique(t[:, 0, 0])) == 504  # fresh targets per key
    # area-uniform in the annulus: E[r²] = (r0² + R²) / 2; angles uniform
    r2 = r.ravel() ** 2
    assert abs(r2.mean() - (0.05**2 + 0.2**2) / 2) < 4 * r2.std() / np.sqrt(r2.size)
    assert abs(np.arctan2(t[..., 1], t[..., 0]).mean()) < 4 * np.pi / np.sqrt(3 * r2.size)
    # Near the packing bound the sampler falls back on a rotated regular K-gon on the rim:
    # it still terminates and meets the constraint.
    sep = 0.999 * separation_bound(3, 0.2)
    tight = MultiReacher(num_targets=3, min_separation=sep)
    sample = jax.jit(tight.sample_targets)
    t = np.stack([sample(k) for k in jax.random.split(jax.random.PRNGKey(1), 20)])
    assert _pair_distances(t).min() >= sep
    assert np.linalg.norm(t, axis=-1).max() <= 0.2 + 1e-12
    assert np.ptp(t[:, 0, 0]) > 0.1  # randomly rotated


def test_reset_state(resets):
    x = resets.pipeline_state
    assert np.abs(x[:, :2]).max() <= 0.1 and np.abs(x[:, 2:]).max() <= 0.005
    assert np.abs(x[:, :2]).max() > 0.09 and np.abs(x[:, 2:]).max() > 0.0045
    np.testing.assert_array_equal(resets.info["t"], 0)
    np.testing.assert_array_equal(resets.info["reward_target"], 0)
    assert resets.info["t"].dtype == np.int32 and resets.info["reward_target"].dtype == np.int32
    np.testing.assert_array_equal(resets.reward, 0.0)
    np.testing.assert_array_equal(resets.done, 0.0)
    np.testing.assert_array_equal(resets.metrics["final_distance"], 0.0)


def test_reset_with_and_observation_layout(env, episode):
    s, out = episode[0]
    np.testing.assert_array_equal(s.info["targets"], TARGETS)
    lay = obs_layout(2)
    assert lay == env.layout and lay["tip_minus_targets"] == (12, 16)
    assert s.obs.shape == (env.observation_size,) == (16,)
    sl = {k: np.asarray(s.obs[a:b]) for k, (a, b) in lay.items()}
    q, qd = np.asarray(s.pipeline_state[:2]), np.asarray(s.pipeline_state[2:])
    np.testing.assert_array_equal(sl["cos_q"], np.cos(q))
    np.testing.assert_array_equal(sl["sin_q"], np.sin(q))
    np.testing.assert_array_equal(sl["qd"], qd)
    tip = sl["tip"]
    a1, a12 = q[0], q[0] + q[1]  # link 0.1 m, elbow to fingertip 0.11 m
    ref = [0.1 * np.cos(a1) + 0.11 * np.cos(a12), 0.1 * np.sin(a1) + 0.11 * np.sin(a12)]
    np.testing.assert_allclose(tip, ref, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(sl["targets"], TARGETS.reshape(-1))
    np.testing.assert_allclose(sl["tip_minus_targets"], (tip - TARGETS).reshape(-1), atol=1e-15)
    # after each step too: tip slots == fingertip(), tip − target slots == tip − targets,
    # target_distances their norms, reached those below success_radius
    obs, tips = np.asarray(out["obs"]), np.asarray(out["tip"])  # [60, 16], [60, 2]
    np.testing.assert_array_equal(obs[:, 6:8], tips)
    np.testing.assert_array_equal(obs[:, 8:12], np.broadcast_to(TARGETS.reshape(-1), (60, 4)))
    rel = tips[:, None, :] - TARGETS[None]
    np.testing.assert_allclose(obs[:, 12:], rel.reshape(60, 4), rtol=0, atol=1e-15)
    np.testing.assert_allclose(out["dists"], np.linalg.norm(rel, axis=-1), atol=1e-15)
    np.testing.assert_array_equal(out["reached"], np.asarray(out["dists"]) < env.success_radius)


def test_reward_and_metrics(env, episode):
    u = np.clip(US, -1.0, 1.0)
    for j in (0, 1):
        s0, out = episode[j]
        assert int(s0.info["reward_target"]) == j
        d = np.linalg.norm(np.asarray(out["tip"]) - TARGETS[j], axis=-1)  # [60]
        np.testing.assert_allclose(out["reward"], -d - 0.1 * (u**2).sum(-1), rtol=1e-12)
        np.testing.assert_allclose(out["distance"], d, rtol=1e-12)
        np.testing.assert_allclose(np.asarray(out["dists"])[:, j], d, rtol=1e-12)
        np.testing.assert_array_equal(out["t"], np.arange(1, 61))
        np.testing.assert_array_equal(out["done"], 0.0)
        # final_distance: the distance on the last step of the episode only (t + 1 == 50)
        final = np.zeros(60)
        final[49] = out["distance"][49]
        np.testing.assert_array_equal(out["final_distance"], final)
        assert d[49] > 0.0
    # the constructor's reward_target is the episodes' default slot
    e1 = MultiReacher(num_targets=2, reward_target=1)
    s = jax.jit(e1.reset_with)(jax.random.PRNGKey(0), jnp.asarray(TARGETS))
    assert int(s.info["reward_target"]) == 1


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"num_targets": 0}, "num_targets"),
        ({"num_targets": 2.0}, "num_targets"),
        ({"horizon": 0}, "horizon"),
        ({"horizon": True}, "horizon"),
        ({"backend": "x"}, "backend"),
        ({"n_frames": 0}, "n_frames"),
        ({"min_separation": -0.1}, "min_separation"),
        ({"num_targets": 3, "min_separation": 0.35}, "min_separation"),  # bound 0.346
        ({"num_targets": 12, "min_separation": 0.11}, "min_separation"),  # bound 0.1035
        ({"target_radius": 0.0}, "target_radius"),
        ({"target_min_radius": 0.2}, "target_min_radius"),
        ({"target_min_radius": float("nan")}, "target_min_radius"),
        ({"success_radius": 0.0}, "success_radius"),
        ({"reward_target": 2}, "reward_target"),
        ({"reward_target": -1}, "reward_target"),
        ({"timestep": float("inf")}, "timestep"),
    ],
)
def test_bad_arguments_name_the_argument(kwargs, name):
    with pytest.raises(ValueError, match=f"`{name}`"):
        MultiReacher(**kwargs)


def test_separation_bound_and_bad_reset_arguments(env):
    assert separation_bound(1, 0.2) == math.inf
    np.testing.assert_allclose(separation_bound(3, 0.2), 0.2 * math.sqrt(3))
    MultiReacher(num_targets=1, min_separation=10.0)  # K = 1: no pairs to separate
    key = jax.random.PRNGKey(0)
    with pytest.raises(ValueError, match="`targets`"):
        env.reset_with(key, jnp.zeros((3, 2)))
    with pytest.raises(ValueError, match="`targets`"):
        env.reset_with(key, jnp.zeros(4))
    with pytest.raises(ValueError, match="`reward_target`"):
        env.reset_with(key, jnp.zeros((2, 2)), 2)


def test_registry_and_properties():
    assert "multi_reacher" in envs.registered()
    e = envs.make("multi_reacher", num_targets=3, horizon=7, n_frames=4)
    assert isinstance(e, MultiReacher)
    assert (e.num_targets, e.horizon, e.observation_size, e.action_size) == (3, 7, 20, 2)
    assert e.backend == "jax" and e.dt == pytest.approx(0.04)


def test_jit_vmap_batch_shapes(env, batch_run):
    s0, s, obs, rew = batch_run(jax.random.PRNGKey(0))
    K = env.num_targets
    chex.assert_shape(obs, (N_STEPS, B, env.observation_size))
    chex.assert_shape(rew, (N_STEPS, B))
    chex.assert_shape(
        [s.reward, s.done, s.metrics["distance"], s.metrics["final_distance"], s.info["t"]],
        (B,),
    )
    chex.assert_shape([s.obs, s.pipeline_state], [(B, 8 + 4 * K), (B, 4)])
    chex.assert_shape([s0.info["targets"], s.info["targets"]], (B, K, 2))
    chex.assert_tree_all_finite((obs, rew))
    np.testing.assert_array_equal(s.info["t"], N_STEPS)
    np.testing.assert_array_equal(s.info["targets"], s0.info["targets"])


@pytest.mark.slow  # about 20 s on a 2-core CPU: brax compiles its training and eval loops
def test_brax_ppo_smoke():
    """brax's PPO trainer (its Episode / AutoReset / Vmap wrappers) runs on the env."""
    from brax.training.agents.ppo import train as ppo

    from perceptjax.learning.baselines import ensure_brax_compat

    ensure_brax_compat()
    metrics = []
    with jax.numpy_rank_promotion("allow"):  # brax.training broadcasts implicitly
        ppo.train(
            environment=MultiReacher(num_targets=1),
            num_timesteps=2000,
            episode_length=50,
            num_envs=8,
            batch_size=8,
            num_minibatches=2,
            unroll_length=10,
            num_updates_per_batch=1,
            num_evals=2,
            normalize_observations=True,
            seed=0,
            progress_fn=lambda step, m: metrics.append(m),
        )
    assert metrics and "eval/episode_final_distance" in metrics[-1]
    assert 0.0 < float(metrics[-1]["eval/episode_final_distance"]) < 0.5
