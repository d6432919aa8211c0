"""Evaluations of a trained skill embedding (dissertation ch. 8, spec §8, §11 E1–E3, E8).

Episodes are run with the embedding ``z`` fixed per episode and the policy's mean action
(deterministic execution, so the spread between trajectories comes from ``z`` alone); the
inference network reads the executed behaviour.

Shapes: K episodes, T horizon, S observation, A action, d embedding dimension, H window.
"""

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.learning import embedding_dists as dist
from perceptjax.learning.skill_embedding import (
    EmbeddingConfig,
    EmbeddingModel,
    embedding_distribution,
    embedding_kl,
)

__all__ = [
    "embedding_samples",
    "goal_coverage",
    "inference_error",
    "kl_matrix",
    "rollout",
    "state_windows",
    "trajectory_spread",
]


def embedding_samples(cfg: EmbeddingConfig, params: dict, tasks, key) -> jax.Array:
    """``z ~ p_φ(z | t)`` for each task of ``tasks`` [K] → [K, d] (Concrete samples for the
    Bernoulli embedding, as during pre-training)."""
    tasks = jnp.asarray(tasks)
    keys = jax.random.split(key, tasks.shape[0])
    if cfg.family == "bernoulli":
        (logits,) = embedding_distribution(params, tasks)
        return jax.vmap(lambda k, lg: dist.concrete_sample(k, lg, cfg.temperature))(keys, logits)
    mean, log_std = embedding_distribution(params, tasks)
    return jax.vmap(dist.gaussian_sample)(keys, mean, log_std)


def rollout(
    env, model: EmbeddingModel, policy_params, tasks, z, key, horizon: int, batching: str = "vmap"
):
    """Runs K episodes of ``horizon`` steps, task ``tasks[k]`` with embedding ``z[k]``,
    executing the clipped mean action; ``batching`` ``"vmap"`` runs them batched, ``"map"``
    one after the other (``EmbeddingConfig.actor_batching``).

    Returns:
      dict with ``obs`` [K, T+1, S], ``action`` [K, T, A] (unclipped mean), ``reward``
      [K, T].
    """
    tasks = jnp.asarray(tasks, jnp.int32)
    keys = jax.random.split(key, tasks.shape[0])
    cache = (id(env), id(model), int(horizon), batching)
    fn = _ROLLOUTS.get(cache)
    if fn is None:
        fn = _ROLLOUTS[cache] = _rollout_fn(env, model, horizon, batching)
    obs, act, rew = fn(policy_params, keys, tasks, jnp.asarray(z))
    return {"obs": obs, "action": act, "reward": rew}


_ROLLOUTS: dict = {}  # (env, model, horizon, batching) -> jitted rollout


def _rollout_fn(env, model: EmbeddingModel, horizon: int, batching: str = "vmap"):
    def one(policy_params, k, task, zk):
        s0 = env.reset_task(k, task) if hasattr(env, "reset_task") else env.reset(k)

        def step(s, _):
            mean, _ = model.policy(policy_params, s.obs, zk, task)
            s2 = env.step(s, jnp.clip(mean, -1.0, 1.0))
            return s2, (s.obs, mean, s2.reward, s2.obs)

        _, (obs, act, rew, nxt) = jax.lax.scan(step, s0, None, length=horizon)
        return jnp.concatenate([obs, nxt[-1:]], 0), act, rew

    if batching == "map":
        return jax.jit(lambda p, k, t, z: jax.lax.map(lambda a: one(p, *a), (k, t, z)))
    if batching != "vmap":
        raise ValueError(f"`batching` must be 'vmap' or 'map'; got {batching!r}.")
    return jax.jit(jax.vmap(one, in_axes=(None, 0, 0, 0)))


def state_windows(obs: jax.Array, window: int) -> jax.Array:
    """``s^H_i = [s_{i−H+1}, …, s_i]`` for every step i < T of ``obs`` [..., T+1, S],
    padded at the start by repeating ``s_0`` → [..., T, H, S]."""
    t = obs.shape[-2] - 1
    idx = jnp.maximum(jnp.arange(t)[:, None] - jnp.arange(window - 1, -1, -1)[None, :], 0)
    return obs[..., idx, :]


def inference_error(model: EmbeddingModel, inference_params, episodes: dict, z, window: int):
    """Fig. 8.2's metric (spec §10.12): ``|mean q_ψ(z | a_i, s^H_i) − z|`` averaged over
    the embedding dimensions, per episode and step → [K, T]."""
    hist = state_windows(episodes["obs"], window)
    zk = jnp.broadcast_to(jnp.asarray(z)[:, None, :], hist.shape[:2] + (z.shape[-1],))
    _, pred = model.log_q(inference_params, zk, episodes["action"], hist)
    return jnp.mean(jnp.abs(pred - zk), axis=-1)


def trajectory_spread(positions: np.ndarray) -> float:
    """Mean pairwise distance between K trajectories ``positions`` [K, T, 2]: the mean over
    pairs i < j of the time-averaged ``‖p_i(t) − p_j(t)‖``."""
    p = np.asarray(positions)
    k = p.shape[0]
    if k < 2:
        return 0.0
    dist_ij = np.linalg.norm(p[:, None] - p[None, :], axis=-1).mean(-1)  # [K, K]
    return float(dist_ij[np.triu_indices(k, 1)].mean())


def goal_coverage(env, final_positions: np.ndarray) -> dict:
    """Which of the variant's distinct goals (``env.goal_points`` [G, 2]) each final
    position [K, 2] lies in (within ``env.goal_radius``).

    Returns:
      dict with ``fractions`` [G] (share of the K episodes ending in each goal), ``none``
      (share ending in no goal region).
    """
    idx, d = env.nearest_goal(jnp.asarray(final_positions))
    idx, inside = np.asarray(idx), np.asarray(d) <= env.goal_radius
    g = int(np.asarray(env.goal_points).shape[0])
    fractions = np.array([np.mean(inside & (idx == i)) for i in range(g)])
    return {"fractions": fractions, "none": float(1.0 - inside.mean())}


def kl_matrix(params: dict, num_tasks: int) -> np.ndarray:
    """``KL(p_φ(z | t_i) ‖ p_φ(z | t_j))`` [T, T] (closed form)."""
    return np.array(
        [[float(embedding_kl(params, i, j)) for j in range(num_tasks)] for i in range(num_tasks)]
    )
