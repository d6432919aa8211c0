"""Experts and demonstrations for the chapter-7 reacher tasks (spec §7, §9).

The expert of skill k reaches target slot k. The reaching skill is the same for every slot,
so one policy is trained, with brax's PPO unchanged, on the single-target reacher (reward
``−‖tip − target‖ − 0.1‖u‖²``), and the expert of slot k runs it on the slot-k view of the
multi-target observation (:func:`slot_observation`) **[choice]**. A scripted expert
(task-space PD through the arm's Jacobian) is the alternative for checks and for when PPO's
budget is not available.

Demonstrations are shuffled ``(s, a)`` pairs of the multi-target env's own observation
(no intention code) with the hidden skill label kept only for scoring (spec E6).
"""

import functools
from dataclasses import dataclass

import flax.serialization
import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import Count, Fraction, NonNegative, NonNegInt, Positive
from perceptjax.envs.multi_reacher import MultiReacher, obs_layout
from perceptjax.learning.baselines import ensure_brax_compat
from perceptjax.learning.gail import Demonstrations

__all__ = [
    "EXPERT_KINDS",
    "BestEvaluation",
    "ExpertConfig",
    "demonstrations",
    "expert_policy",
    "scripted_action",
    "slot_observation",
    "train_expert",
]

EXPERT_KINDS = ("ppo", "scripted")


@dataclass(frozen=True)
class ExpertConfig:
    """How the experts are made and how many demonstrations they give.

    Attributes:
      kind: ``"ppo"`` (brax PPO on the single-target reacher) or ``"scripted"``.
      timesteps: PPO's training budget in env steps.
      num_envs, batch_size, minibatches, unroll: brax PPO's batch settings.
      updates_per_batch, learning_rate, entropy_cost, discounting: brax PPO's update
        settings.
      hidden: the expert policy's widths.
      evals: PPO evaluations along training; the parameters of the best one (lowest mean
        final distance) are the expert **[choice]**: PPO's last iterate can be worse than
        an earlier one.
      episodes_per_skill: demonstration trajectories per skill (spec: 100).
      successful_only: keep only the episodes whose expert ends within
        ``success_radius`` of its target **[choice]**.
      subsample: share of the pairs kept (spec: 25 % for the 1-target task).
      kp, kd: the scripted expert's task-space stiffness (N/m) and joint damping (N·m·s).
      seed: PPO's seed.
    """

    kind: str = "ppo"
    timesteps: Count = 2_000_000
    num_envs: Count = 256
    batch_size: Count = 256
    minibatches: Count = 8
    unroll: Count = 10
    updates_per_batch: Count = 4
    learning_rate: Positive = 1e-3
    entropy_cost: NonNegative = 1e-3
    discounting: Fraction = 0.97
    hidden: tuple[Count, ...] = (64, 64)
    evals: Count = 11
    episodes_per_skill: Count = 100
    successful_only: bool = True
    subsample: Fraction = 1.0
    kp: Positive = 100000.0
    kd: Positive = 80.0
    seed: NonNegInt = 0

    def validate(self) -> "ExpertConfig":
        if self.kind not in EXPERT_KINDS:
            raise ValueError(f"`expert.kind` must be one of {EXPERT_KINDS}; got {self.kind!r}.")
        if not 0.0 < float(self.subsample) <= 1.0:
            raise ValueError(f"`expert.subsample` must be in (0, 1]; got {self.subsample}.")
        return self


def slot_observation(obs: jax.Array, slot, num_targets: int) -> jax.Array:
    """The single-target observation of target ``slot`` from a multi-target one.

    ``obs`` [..., 8 + 4K] = ``[cos q, sin q, q̇, tip, targets (2K), tip − targets (2K)]``
    -> [..., 12] = ``[cos q, sin q, q̇, tip, target_slot, tip − target_slot]``.
    """
    lay = obs_layout(num_targets)
    tgt = jax.lax.dynamic_slice_in_dim(obs, lay["targets"][0] + 2 * slot, 2, axis=-1)
    rel = jax.lax.dynamic_slice_in_dim(obs, lay["tip_minus_targets"][0] + 2 * slot, 2, axis=-1)
    return jnp.concatenate([obs[..., : lay["targets"][0]], tgt, rel], axis=-1)


class BestEvaluation:
    """brax PPO callbacks (``progress_fn``, ``policy_params_fn``) that record the metric
    ``metric`` of every evaluation (``steps``, ``values``) and keep the parameters of the
    best one (``params``, ``step``, ``value``; largest with ``maximize``, else smallest).
    brax hands over an evaluation's parameters just before its metrics, so an evaluation
    whose parameters never came (brax's step-0 evaluation) is recorded but never kept.
    ``log(step, value)`` is called at every evaluation."""

    def __init__(self, metric: str, maximize: bool, log=None):
        self.metric, self.maximize, self.log = metric, maximize, log
        self.steps, self.values = [], []
        self.params, self.step = None, -1
        self.value = -float("inf") if maximize else float("inf")
        self._pending = {}

    def keep_params(self, step, make_policy, params):
        self._pending = {int(step): jax.tree.map(np.asarray, params)}

    def progress(self, step, metrics):
        if self.metric not in metrics:
            return
        v = float(metrics[self.metric])
        self.steps.append(int(step))
        self.values.append(v)
        better = v > self.value if self.maximize else v < self.value
        if better and int(step) in self._pending:
            self.params, self.step, self.value = self._pending[int(step)], int(step), v
        if self.log:
            self.log(step, v)


def train_expert(cfg: ExpertConfig, horizon: int, log=None) -> dict:
    """Trains the single-target reaching expert with brax's PPO (unchanged).

    Returns:
      ``{"params": state dict of the best evaluation's (normalizer, policy, value)
      parameters, "final_distance": [E] along training, "steps": [E], "best_step",
      "best_final_distance"}``; arrays only, so it checkpoints as a unit.
    """
    cfg = cfg.validate()
    ensure_brax_compat()
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo

    env = MultiReacher(num_targets=1, horizon=horizon)
    best = BestEvaluation(
        "eval/episode_final_distance",
        maximize=False,
        log=log and (lambda step, d: log(f"expert PPO: {step} steps, final distance {d:.4f} m")),
    )

    _, params, _ = ppo.train(
        environment=env,
        num_timesteps=int(cfg.timesteps),
        episode_length=int(horizon),
        num_envs=int(cfg.num_envs),
        batch_size=int(cfg.batch_size),
        num_minibatches=int(cfg.minibatches),
        unroll_length=int(cfg.unroll),
        num_updates_per_batch=int(cfg.updates_per_batch),
        learning_rate=float(cfg.learning_rate),
        entropy_cost=float(cfg.entropy_cost),
        discounting=float(cfg.discounting),
        num_evals=int(cfg.evals),
        normalize_observations=True,
        deterministic_eval=True,
        seed=int(cfg.seed),
        progress_fn=best.progress,
        policy_params_fn=best.keep_params,
        network_factory=functools.partial(
            ppo_networks.make_ppo_networks, policy_hidden_layer_sizes=tuple(cfg.hidden)
        ),
    )
    if best.params is not None:
        params = best.params
    return {
        "params": flax.serialization.to_state_dict(tuple(params)),
        "final_distance": np.asarray(best.values),
        "steps": np.asarray(best.steps),
        "best_step": np.asarray(best.step),
        "best_final_distance": np.asarray(best.value),
    }


def _ppo_policy(cfg: ExpertConfig, params_dict: dict, horizon: int):
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import networks as ppo_networks

    env = MultiReacher(num_targets=1, horizon=horizon)
    nets = ppo_networks.make_ppo_networks(
        env.observation_size,
        env.action_size,
        preprocess_observations_fn=running_statistics.normalize,
        policy_hidden_layer_sizes=tuple(cfg.hidden),
    )
    key = jax.random.PRNGKey(0)
    template = (
        running_statistics.init_state(jax.ShapeDtypeStruct((env.observation_size,), jnp.float32)),
        nets.policy_network.init(key),
        nets.value_network.init(key),
    )
    params = flax.serialization.from_state_dict(template, params_dict)
    params = jax.tree.map(jnp.asarray, params)
    act = ppo_networks.make_inference_fn(nets)((params[0], params[1]), deterministic=True)
    return lambda obs12: act(obs12, key)[0]


def scripted_action(env: MultiReacher, state, obs12: jax.Array, kp: float, kd: float):
    """Task-space PD toward the slot's target: ``u = (Jᵀ kp (target − tip) − kd q̇) / gear``,
    clipped to [-1, 1]; ``obs12`` the single-target view [12]."""
    q = jnp.arctan2(obs12[2:4], obs12[0:2])
    qd = obs12[4:6]
    err = -obs12[10:12]  # target − tip
    J = jax.jacfwd(env.fingertip_at)(q)  # [2, 2]
    tau = J.T @ (kp * err) - kd * qd
    gear = jnp.asarray(env.mj_model.actuator_gear[:, 0], tau.dtype)
    return jnp.clip(tau / gear, -1.0, 1.0)


def expert_policy(cfg: ExpertConfig, env: MultiReacher, expert: dict | None, horizon: int):
    """``act(state, obs [d_s], slot) -> action [2]``: the expert of target ``slot``
    (deterministic: PPO's mean action, or the scripted controller)."""
    K = env.num_targets
    if cfg.kind == "scripted":
        return lambda state, obs, slot: scripted_action(
            env, state, slot_observation(obs, slot, K), float(cfg.kp), float(cfg.kd)
        )
    if expert is None:
        raise ValueError("`expert` must hold the trained PPO expert for kind='ppo'.")
    act = _ppo_policy(cfg, expert["params"], horizon)
    return lambda state, obs, slot: act(slot_observation(obs, slot, K))


def demonstrations(
    env: MultiReacher, act, cfg: ExpertConfig, key: jax.Array, skills=None
) -> tuple[Demonstrations, dict]:
    """Rolls out the expert of each skill (target slot) for ``episodes_per_skill`` episodes
    of ``env.horizon`` steps and pools the pairs.

    Args:
      env: the multi-target reacher; act: :func:`expert_policy`'s function.
      skills: the slots to demonstrate (default all ``env.num_targets``).

    Returns:
      ``(demos, stats)``: shuffled :class:`Demonstrations` (the successful episodes' pairs
      where ``successful_only``, then a ``subsample`` share of them) and ``stats`` with
      ``final_distance`` [S, E] (the expert's distance to its own target at the end of
      every episode, kept or not).
    """
    skills = list(range(env.num_targets)) if skills is None else list(skills)
    E, T = int(cfg.episodes_per_skill), int(env.horizon)

    @jax.jit
    def episodes(key, slot):
        states = jax.vmap(env.reset)(jax.random.split(key, E))

        def step(st, _):
            a = jax.vmap(act, in_axes=(0, 0, None))(st, st.obs, slot)
            nxt = jax.vmap(env.step)(st, a)
            return nxt, (st.obs, a)

        last, (obs, actions) = jax.lax.scan(step, states, None, length=T)
        dist = jax.vmap(env.target_distances)(last)[:, slot]
        return obs, actions, dist

    obs, actions, labels, dists = [], [], [], []
    radius = float(env.success_radius)
    for s in skills:
        o, a, d = episodes(jax.random.fold_in(key, s), s)  # [T, E, ...], [E]
        d = np.asarray(d)
        keep = d < radius if cfg.successful_only else np.ones(E, bool)
        if not keep.any():
            raise RuntimeError(f"the expert of skill {s} reached its target in no episode.")
        o = np.swapaxes(np.asarray(o), 0, 1)[keep]  # [E', T, d_s]
        a = np.swapaxes(np.asarray(a), 0, 1)[keep]
        obs.append(o.reshape(-1, o.shape[-1]))
        actions.append(a.reshape(-1, a.shape[-1]))
        labels.append(np.full(o.shape[0] * T, s, np.int32))
        dists.append(d)
    obs, actions, labels = np.concatenate(obs), np.concatenate(actions), np.concatenate(labels)
    rng = np.random.default_rng(int(jax.random.randint(key, (), 0, 2**31 - 1)))
    perm = rng.permutation(len(obs))
    keep = perm[: max(2, int(round(float(cfg.subsample) * len(obs))))]
    demos = Demonstrations(obs[keep], actions[keep], labels[keep])
    return demos, {"final_distance": np.stack(dists)}
