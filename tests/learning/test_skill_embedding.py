"""The skill-embedding learner end to end on a short point-mass task: shapes, the replay
ring and its snippet windows, resume from a checkpoint, and the flat variants."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perceptjax.core.learner import iteration
from perceptjax.envs.goal_point_mass import GoalPointMass
from perceptjax.io.experiment import Experiment
from perceptjax.learning import skill_embedding as se

HORIZON = 20
TINY = dict(hidden=(16, 16), num_envs=4, collect_steps=15, updates=3, batch=8, capacity=240)


@pytest.fixture(scope="module")
def env():
    return GoalPointMass("pm2", horizon=HORIZON)


@pytest.fixture(scope="module")
def gaussian(env):
    cfg = se.EmbeddingConfig(family="gaussian", **TINY)
    learner = se.skill_embedding_learner(env, cfg)
    return cfg, learner, jax.jit(iteration(learner))


def test_collect_update_shapes_and_counts(env, gaussian):
    cfg, learner, step = gaussian
    state = learner.init(jax.random.key(0))
    chunk, actors = jax.jit(learner.collect)(state, jax.random.key(1))
    e, length = cfg.num_envs, cfg.collect_steps
    chex.assert_shape(chunk.obs, (e, length, env.observation_size))
    chex.assert_shape(chunk.action, (e, length, env.action_size))
    chex.assert_shape(chunk.z, (e, length, cfg.dim))
    chex.assert_shape((chunk.reward, chunk.log_b_action, chunk.step), (e, length))
    # z and the task are fixed within an episode and redrawn at its start
    step_idx = np.asarray(chunk.step)
    assert np.array_equal(step_idx[:, :HORIZON][0], np.arange(min(length, HORIZON)))
    z = np.asarray(chunk.z)
    same = step_idx[:, 1:] > 0
    assert np.allclose(z[:, 1:][same], z[:, :-1][same])
    # the next observation of a step is the observation of the following one within episodes
    nxt, obs = np.asarray(chunk.next_obs), np.asarray(chunk.obs)
    assert np.allclose(nxt[:, :-1][same], obs[:, 1:][same])
    states = [state]
    for i in range(3):
        state, metrics = step(state, jax.random.key(10 + i))
        states.append(state)
    assert int(state.replay.count) == 3 * length
    assert int(state.env_steps) == 3 * e * length
    assert int(state.episodes) == e * ((3 * length) // HORIZON)
    assert int(state.steps) == 3 * cfg.updates
    for k, v in metrics.items():
        assert np.ndim(v) == 0 and np.isfinite(float(v)), k
    assert 0.0 <= float(metrics["mean_c"]) <= 1.0
    # parameters moved; the target copy is the critic only every target_period steps
    moved = jax.tree.map(
        lambda a, b: float(jnp.max(jnp.abs(a - b))), states[0].policy, state.policy
    )
    assert max(jax.tree.leaves(moved)) > 0


def test_replay_ring_and_snippet_windows():
    """Synthetic replay: obs = the logical index, episodes of 7 steps; snippets are
    consecutive, inside the written window, and their history never crosses the episode
    start (padded by repeating s_0)."""
    e, cap, n, h, ep = 2, 30, 4, 3, 7
    replay = se.Replay(
        obs=jnp.zeros((e, cap, 1)),
        action=jnp.zeros((e, cap, 1)),
        reward=jnp.zeros((e, cap)),
        next_obs=jnp.zeros((e, cap, 1)),
        terminal=jnp.zeros((e, cap), bool),
        last=jnp.zeros((e, cap), bool),
        task=jnp.zeros((e, cap), jnp.int32),
        z=jnp.zeros((e, cap, 1)),
        log_b_action=jnp.zeros((e, cap)),
        log_b_z=jnp.zeros((e, cap)),
        step=jnp.zeros((e, cap), jnp.int32),
        count=jnp.zeros((), jnp.int32),
    )
    total = 0
    for length in (20, 20, 20):  # 60 steps written into a ring of 30: wraps twice
        idx = total + np.arange(length)
        chunk = se.Chunk(
            obs=jnp.broadcast_to(jnp.asarray(idx, float)[None, :, None], (e, length, 1)),
            action=jnp.zeros((e, length, 1)),
            reward=jnp.broadcast_to(jnp.asarray(idx, float)[None], (e, length)),
            next_obs=jnp.zeros((e, length, 1)),
            terminal=jnp.zeros((e, length), bool),
            last=jnp.broadcast_to(jnp.asarray(idx % ep == ep - 1)[None], (e, length)),
            task=jnp.zeros((e, length), jnp.int32),
            z=jnp.zeros((e, length, 1)),
            log_b_action=jnp.zeros((e, length)),
            log_b_z=jnp.zeros((e, length)),
            step=jnp.broadcast_to(jnp.asarray(idx % ep, jnp.int32)[None], (e, length)),
            episode_return=jnp.zeros((e, length)),
        )
        replay = se._insert(replay, chunk)
        total += length
    assert int(replay.count) == total
    snip, hist = se._sample_snippets(replay, jax.random.key(0), 256, n, h)
    chex.assert_shape(hist, (256, n, h, 1))
    r = np.asarray(snip["reward"])
    assert np.all(np.diff(r, axis=1) == 1)  # consecutive
    assert r.min() >= total - cap + h - 1 and r.max() <= total - 1  # inside the window
    hv = np.asarray(hist[..., 0])
    start = r - r % ep
    expect = np.maximum(r[..., None] - np.arange(h - 1, -1, -1), start[..., None])
    assert np.array_equal(hv, expect)
    newest, _ = se._sample_snippets(replay, jax.random.key(1), 64, 1, h, newest=20)
    assert np.asarray(newest["reward"]).min() >= total - 20


def test_resume_equals_uninterrupted(tmp_path, gaussian):
    """Four iterations straight, and two + a restart from the checkpoint + two, give the
    same learner state (replay and actors included)."""
    cfg, learner, step = gaussian
    init = learner.init(jax.random.key(3))
    key = jax.random.key(4)
    full, _ = Experiment(str(tmp_path / "a"), "t", progress=False).train(
        "run", step, init, key, 4, checkpoint_every=2
    )
    Experiment(str(tmp_path / "b"), "t", progress=False).train(
        "run", step, init, key, 2, checkpoint_every=2
    )
    resumed, hist = Experiment(str(tmp_path / "b"), "t", progress=False).train(
        "run", step, init, key, 4, checkpoint_every=2
    )
    assert hist["critic_loss"].shape == (4,)
    for a, b in zip(jax.tree.leaves(full), jax.tree.leaves(resumed), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_flat_and_bernoulli_variants(env):
    """``family='none'`` (with the one-hot task, the task-selection pre-training) has no
    embedding or inference network; the Bernoulli embedding draws z in (0, 1)."""
    for family, extra in (("none", {"task_input": True}), ("bernoulli", {})):
        cfg = se.EmbeddingConfig(family=family, **TINY, **extra)
        learner = se.skill_embedding_learner(env, cfg)
        state = learner.init(jax.random.key(0))
        state, metrics = jax.jit(iteration(learner))(state, jax.random.key(1))
        assert all(np.isfinite(float(v)) for v in metrics.values())
        if family == "none":
            assert state.embedding == {} and state.inference == {}
            assert state.replay.z.shape[-1] == 0
            assert float(metrics["log_q"]) == 0.0
        else:
            z = np.asarray(state.replay.z[:, : int(state.replay.count)])
            assert z.min() > 0 and z.max() < 1


def test_learner_bad_arguments(env):
    with pytest.raises(ValueError, match="horizon"):
        se.skill_embedding_learner(env, se.EmbeddingConfig(**TINY), horizon=0)
    with pytest.raises(ValueError, match="num_tasks"):
        se.skill_embedding_learner(env, se.EmbeddingConfig(**TINY), num_tasks=0)
    with pytest.raises(ValueError, match="collect_steps"):
        se.skill_embedding_learner(env, se.EmbeddingConfig(**{**TINY, "collect_steps": 3}))
    with pytest.raises(ValueError, match="capacity"):
        se.skill_embedding_learner(env, se.EmbeddingConfig(**{**TINY, "capacity": 10}))


@pytest.mark.slow  # CI-path time; the full suite runs it
def test_transfer_env_executes_the_frozen_skill(env, gaussian):
    """HighLevelEnv maps u ∈ [-1, 1]^d to z = center + scale·u and steps the base env with
    the frozen policy's action at z; the flat learner trains a high level on it."""
    cfg, learner, _ = gaussian
    state = learner.init(jax.random.key(5))
    model = se.embedding_model(cfg, env.observation_size, env.action_size, env.num_tasks)
    center, sd = se.marginal_moments(cfg, state.embedding)
    # the marginal's moments against samples of the task mixture
    mean, log_std = se.embedding_distribution(state.embedding, jnp.arange(env.num_tasks))
    k1, k2 = jax.random.split(jax.random.key(6))
    t = jax.random.randint(k1, (200_000,), 0, env.num_tasks)
    z = mean[t] + jnp.exp(log_std[t]) * jax.random.normal(k2, (200_000, cfg.dim), mean.dtype)
    np.testing.assert_allclose(center, z.mean(0), atol=0.02)
    np.testing.assert_allclose(sd, z.std(0), rtol=0.02)
    hl = se.HighLevelEnv(env, model, state.policy, center, 2 * sd, deterministic=True)
    assert hl.action_size == cfg.dim and hl.observation_size == env.observation_size
    s0 = hl.reset(jax.random.key(7))
    u = jnp.array([0.5, -1.0, 0.25], jnp.float32)
    s1 = hl.step(s0, u)
    zc = center + 2 * sd * u
    a, _ = model.policy(state.policy, s0.obs, zc, jnp.zeros((), jnp.int32))
    direct = env.step(s0, jnp.clip(a, -1.0, 1.0))
    np.testing.assert_allclose(s1.obs, direct.obs, rtol=1e-6, atol=1e-7)
    flat = se.skill_embedding_learner(hl, se.EmbeddingConfig(family="none", **TINY), num_tasks=1)
    st = flat.init(jax.random.key(8))
    st, metrics = jax.jit(iteration(flat))(st, jax.random.key(9))
    assert st.replay.action.shape[-1] == cfg.dim
    assert all(np.isfinite(float(v)) for v in metrics.values())
    with pytest.raises(ValueError, match="center"):
        se.HighLevelEnv(env, model, state.policy, center[:2], sd[:2])


def test_sequential_actors_equal_batched(env):
    """``actor_batching="map"`` (actors one after the other) collects the same chunk as the
    vmapped actors, from the same initial state."""
    chunks = []
    for batching in ("vmap", "map"):
        cfg = se.EmbeddingConfig(family="gaussian", actor_batching=batching, **TINY)
        learner = se.skill_embedding_learner(env, cfg)
        state = learner.init(jax.random.key(0))
        chunks.append(jax.jit(learner.collect)(state, jax.random.key(1))[0])
    for a, b in zip(jax.tree.leaves(chunks[0]), jax.tree.leaves(chunks[1]), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="actor_batching"):
        se.EmbeddingConfig(actor_batching="pmap").validate()
