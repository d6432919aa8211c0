"""Transferable skill embeddings: the off-policy embedding learner with an inference network
(dissertation ch. 8 and App. A.2; Hausman et al., ICLR 2018).

A latent-conditioned policy ``π_θ(a | s, z)`` is pre-trained over tasks ``t`` with a
task-conditional embedding ``p_φ(z | t)``; an inference network ``q_ψ(z | a_i, s^H_i)``
recovers ``z`` from a window of behaviour without seeing ``t``. The variational bound of
spec §3 becomes

- the augmented reward (8.3) ``r̂ = r_t + α₂ log q_ψ(z | a, s^H) + α₃ H[π_θ(· | s, z)]``;
- a Retrace-trained lower-bound critic ``Q_ω(s, a, z, t)`` (8.4, 8.5), targets from a
  target copy ``Q_ω'`` and the current policy, truncated importance weights
  ``c_k = min(1, π_θ(a_k|z,s_k) p_φ(z|t) / (b(a_k|z,s_k,t) b(z|t)))``;
- SVG updates of the policy and the embedding through reparameterised samples (A.8, A.9)
  plus ``α₁ H[p_φ(z | t)]`` and the direct ``α₃ ∇_θ H[π_θ]`` of spec §5.3;
- a supervised inference objective (8.7) on replay snippets with their stored ``z``.

The same learner with ``family="none"`` is the flat off-policy learner: with
``task_input=True`` the policy sees the one-hot task (the task-selection baseline's
pre-training), without it a single-task learner on raw actions (from scratch). The
no-inference ablation is ``alpha2=0`` (``q_ψ`` is still trained on the same replay, but does
not feed the reward). The transfer phase (§8.6) is the flat learner on
:class:`HighLevelEnv`, whose action is the embedding (or the continuous task vector) and
whose frozen low-level policy executes it.

:func:`skill_embedding_learner` returns a :class:`~perceptjax.core.learner.Learner`:
``collect`` runs ``num_envs`` synchronous actors for ``collect_steps`` steps (a task and an
embedding drawn per episode, ``z`` fixed within it); ``update`` writes the chunk into the
device replay ring and takes ``updates`` jitted gradient steps on snippets of ``N``
consecutive steps with ``H − 1`` steps of history. ``iteration(learner)`` is one
collect-then-learn round.

Shapes: S observation, A action, d embedding dimension, T tasks, E actors, L steps per
collect, C replay steps per actor, B snippets of N steps, H history window, M action samples.
"""

import math
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.envs.base import Env

from perceptjax.core.checks import Count, Fraction, NonNegative, Positive, Real, is_concrete
from perceptjax.core.learner import Learner
from perceptjax.learning import embedding_dists as dist
from perceptjax.learning.networks import MLP

__all__ = [
    "FAMILIES",
    "EmbeddingConfig",
    "EmbeddingState",
    "HighLevelEnv",
    "GaussianMLP",
    "Replay",
    "EmbeddingModel",
    "embedding_distribution",
    "embedding_model",
    "marginal_moments",
    "embedding_kl",
    "retrace_targets",
    "skill_embedding_learner",
]

FAMILIES = ("gaussian", "bernoulli", "none")


@dataclass(frozen=True)
class EmbeddingConfig:
    """Settings of the embedding learner (spec §4, §5; defaults are the spec's choices).

    Attributes:
      family: embedding distribution: ``gaussian``, ``bernoulli`` (binary Concrete
        relaxation) or ``none`` (the flat learner, no embedding and no inference network).
      dim: embedding dimension d (ignored for ``none``).
      temperature: Concrete temperature λ.
      task_input: the policy also sees the one-hot task (task-selection pre-training).
      hidden: widths of every network (policy, inference, critic), ELU.
      window: H, the inference network's state window.
      snippet: N, steps per replay snippet (the Retrace truncation).
      gamma: discount.
      alpha1, alpha2, alpha3: weights of H[p_φ], log q_ψ and H[π_θ].
      action_samples: M, samples of the current policy in E_π Q_ω'.
      batch: B, snippets per gradient step.
      lr_policy, lr_critic, lr_inference: Adam step sizes (policy and embedding share one).
      grad_clip: global-norm gradient clip of every optimiser.
      target_period: learner steps between copies ω' ← ω.
      num_envs: E synchronous actors.
      collect_steps: L steps per actor per collect.
      updates: gradient steps per collect.
      capacity: replay capacity in transitions (FIFO, split evenly over the actors).
      embedding_init: scale of the random initial embedding means / logits.
      embedding_ratio: include ``p_φ(z|t) / b(z|t)`` in every c_k (spec §5.2, as printed);
        False uses the action ratio alone (z is fixed within the episode).
      policy_init_log_std: initial log σ of the policy (the output bias).
      actor_batching: how the E actors are stepped: ``"vmap"`` (one batched env step, the
        default, and what a GPU wants) or ``"map"`` (``lax.map``, one actor after the
        other). On CPU, XLA runs the vmapped MJX step of deep kinematic trees (the 7-DoF
        arm of :mod:`perceptjax.envs.manipulation`, brax's ``pusher``) hundreds of times
        slower than E unbatched steps; ``"map"`` avoids that there.
    """

    family: Literal["gaussian", "bernoulli", "none"] = "gaussian"
    dim: Count = 3
    temperature: Positive = 0.5
    task_input: bool = False
    hidden: tuple[Count, ...] = (256, 256)
    window: Count = 5
    snippet: Count = 5
    gamma: Fraction = 0.99
    alpha1: NonNegative = 1e-2
    alpha2: NonNegative = 1e-2
    alpha3: NonNegative = 1e-3
    action_samples: Count = 4
    batch: Count = 64
    lr_policy: Positive = 1e-4
    lr_critic: Positive = 3e-4
    lr_inference: Positive = 3e-4
    grad_clip: Positive = 40.0
    target_period: Count = 500
    num_envs: Count = 16
    collect_steps: Count = 50
    updates: Count = 100
    capacity: Count = 1_000_000
    embedding_init: NonNegative = 0.1
    embedding_ratio: bool = True
    policy_init_log_std: Real = -0.5
    actor_batching: Literal["vmap", "map"] = "vmap"

    def validate(self) -> "EmbeddingConfig":
        if self.family not in FAMILIES:
            raise ValueError(f"`family` must be one of {FAMILIES}; got {self.family!r}.")
        if self.actor_batching not in ("vmap", "map"):
            raise ValueError(
                f"`actor_batching` must be 'vmap' or 'map'; got {self.actor_batching!r}."
            )
        if int(self.dim) < 1:
            raise ValueError(f"`dim` (the embedding dimension) must be >= 1; got {self.dim}.")
        if int(self.window) < 1:
            raise ValueError(f"`window` (the history H) must be >= 1; got {self.window}.")
        if int(self.snippet) < 1:
            raise ValueError(f"`snippet` (N) must be >= 1; got {self.snippet}.")
        if not self.hidden or any(int(w) < 1 for w in self.hidden):
            raise ValueError(
                f"`hidden` must be a non-empty tuple of widths >= 1; got {self.hidden}."
            )
        if int(self.collect_steps) < int(self.snippet) + int(self.window) - 1:
            raise ValueError(
                "`collect_steps` must be >= snippet + window - 1 so the first update has a "
                f"whole snippet; got {self.collect_steps} < {self.snippet + self.window - 1}."
            )
        if int(self.capacity) < int(self.num_envs) * int(self.collect_steps):
            raise ValueError(
                "`capacity` must hold at least one collect (num_envs × collect_steps = "
                f"{self.num_envs * self.collect_steps}); got {self.capacity}."
            )
        return self

    @property
    def latent(self) -> bool:
        return self.family != "none"

    @property
    def steps_per_actor(self) -> int:
        return int(self.capacity) // int(self.num_envs)


# -- networks ----------------------------------------------------------------------------


class GaussianMLP(nn.Module):
    """ELU MLP ``[..., i] -> (mean [..., out], log_std [..., out])``, log σ squashed into
    ``log_std_range``; ``out_bias`` initialises the mean's bias, ``init_log_std`` the log σ."""

    hidden: tuple[int, ...]
    out: int
    log_std_range: tuple[float, float] = (-5.0, 1.0)
    init_log_std: float = 0.0
    out_bias: Any = None

    @nn.compact
    def __call__(self, x):
        h = x
        for width in self.hidden:
            h = nn.elu(nn.Dense(width)(h))
        lo, hi = self.log_std_range
        frac = min(max((self.init_log_std - lo) / (hi - lo), 1e-3), 1 - 1e-3)
        raw0 = math.atanh(2.0 * frac - 1.0)
        bias = self.out_bias
        mean_bias = nn.initializers.zeros if bias is None else (lambda *_: jnp.asarray(bias))
        mean = nn.Dense(self.out, bias_init=mean_bias)(h)
        raw = nn.Dense(
            self.out, kernel_init=nn.initializers.zeros, bias_init=nn.initializers.constant(raw0)
        )(h)
        return mean, dist.squash_log_std(raw, lo, hi)


def _critic_net(hidden):
    """ELU MLP ``[..., i] -> [..., 1]`` (the critic; squeeze the last axis)."""
    return MLP(hidden, 1, zero_output=False, activation=nn.elu)


# -- the embedding p_φ(z | t) --------------------------------------------------------------


def embedding_distribution(params: dict, task: jax.Array):
    """The per-task parameters of ``p_φ(z | t)``: Gaussian ``(mean [..., d], log_std
    [..., d])`` or Bernoulli ``(logits [..., d],)`` for integer ``task`` [...]; a concrete
    ``task`` outside ``[0, T)`` raises ``ValueError``."""
    _check_task("task", params, task)
    if "logits" in params:
        return (params["logits"][task],)
    return params["mean"][task], dist.squash_log_std(params["raw_log_std"][task])


def _check_task(name: str, params: dict, task) -> None:
    if not params:
        raise ValueError(f"`{name}`: the flat learner (family 'none') has no embedding")
    num_tasks = next(iter(params.values())).shape[0]
    if is_concrete(task):
        t = np.asarray(task)
        if not np.issubdtype(t.dtype, np.integer):
            raise ValueError(f"`{name}` must be an integer task index; got dtype {t.dtype}.")
        if t.size and (t.min() < 0 or t.max() >= num_tasks):
            raise ValueError(
                f"`{name}` must be a task index in [0, {num_tasks}); got {t.tolist()}."
            )


def embedding_kl(params: dict, t1: int, t2: int) -> jax.Array:
    """``KL(p_φ(z | t1) ‖ p_φ(z | t2))`` in closed form (Gaussian; for the Bernoulli
    embedding, the KL of the underlying Bernoulli distributions)."""
    _check_task("t1", params, t1)
    _check_task("t2", params, t2)
    if "logits" in params:
        l1, l2 = params["logits"][t1], params["logits"][t2]
        p1 = jax.nn.sigmoid(l1)
        return jnp.sum(
            p1 * (jax.nn.log_sigmoid(l1) - jax.nn.log_sigmoid(l2))
            + (1 - p1) * (jax.nn.log_sigmoid(-l1) - jax.nn.log_sigmoid(-l2))
        )
    m1, s1 = embedding_distribution(params, t1)
    m2, s2 = embedding_distribution(params, t2)
    return dist.gaussian_kl(m1, s1, m2, s2)


def _embed_sample(cfg: EmbeddingConfig, params, task, key):
    """Reparameterised ``z = g_φ(t, ε)`` [..., d] and ``log p_φ(z | t)`` [...]."""
    if cfg.family == "bernoulli":
        (logits,) = embedding_distribution(params, task)
        z = dist.concrete_sample(key, logits, cfg.temperature)
        return z, dist.concrete_log_prob(z, logits, cfg.temperature)
    mean, log_std = embedding_distribution(params, task)
    z = dist.gaussian_sample(key, mean, log_std)
    return z, dist.gaussian_log_prob(z, mean, log_std)


def _embed_log_prob(cfg: EmbeddingConfig, params, task, z):
    if cfg.family == "bernoulli":
        (logits,) = embedding_distribution(params, task)
        return dist.concrete_log_prob(z, logits, cfg.temperature)
    mean, log_std = embedding_distribution(params, task)
    return dist.gaussian_log_prob(z, mean, log_std)


def _embed_entropy(cfg: EmbeddingConfig, params, num_tasks: int):
    """``mean_t H[p_φ(z | t)]`` (closed form; the Bernoulli surrogate for Concrete)."""
    tasks = jnp.arange(num_tasks)
    if cfg.family == "bernoulli":
        return jnp.mean(dist.bernoulli_entropy(embedding_distribution(params, tasks)[0]))
    return jnp.mean(dist.gaussian_entropy(embedding_distribution(params, tasks)[1]))


# -- Retrace (8.5) -----------------------------------------------------------------------


def retrace_targets(rewards, q_taken, v_next, c, discounts, cut=None):
    """Retrace targets of every step of a snippet, each truncated at the snippet's end.

    The backward recursion ``G_{N−1} = r̂_{N−1} + γ_{N−1} V_{N−1}``,
    ``G_j = r̂_j + γ_j [V_j + c_{j+1} (G_{j+1} − Q'_{j+1})]``, i.e. the closed form
    ``G_i = Q'_i + Σ_{j≥i} (Π_k γ_k) (Π_{k=i+1}^{j} c_k) δ_j`` with
    ``δ_j = r̂_j + γ_j V_j − Q'_j`` (spec §5.2, Munos et al. 2016).

    Arguments:
      rewards: r̂_j [..., N] (the augmented reward).
      q_taken: Q'_j = Q_ω'(s_j, a_j) [..., N].
      v_next: V_j = E_{a∼π} Q_ω'(s_{j+1}, a) [..., N], evaluated at the state after step j.
      c: truncated importance weights c_j [..., N] (c_0 is not used).
      discounts: γ_j = γ (1 − terminal_j) [..., N].
      cut: [..., N] bool, the trace stops after step j (episode boundary inside the
        snippet: the next step belongs to another episode); default none.

    Returns:
      targets G_j [..., N].
    """
    n = rewards.shape[-1]
    cut = jnp.zeros(rewards.shape, bool) if cut is None else cut
    c_next = jnp.concatenate([c[..., 1:], jnp.zeros_like(c[..., :1])], axis=-1)
    c_next = jnp.where(cut, 0.0, c_next)
    q_next = jnp.concatenate([q_taken[..., 1:], jnp.zeros_like(q_taken[..., :1])], axis=-1)
    move = lambda x: jnp.moveaxis(x, -1, 0)  # noqa: E731

    def back(g_next, inputs):
        r, v, d, cn, qn = inputs
        g = r + d * (v + cn * (g_next - qn))
        return g, g

    init = jnp.zeros(rewards.shape[:-1], rewards.dtype)
    xs = tuple(move(x) for x in (rewards, v_next, discounts, c_next, q_next))
    _, g = jax.lax.scan(back, init, xs, reverse=True, length=n)
    return jnp.moveaxis(g, 0, -1)


# -- replay ------------------------------------------------------------------------------


class Replay(NamedTuple):
    """A FIFO ring of transitions per actor, on the device: leaves [E, C, ...]; ``count``
    transitions written per actor (the same for all)."""

    obs: jax.Array  # [E, C, S]
    action: jax.Array  # [E, C, A] (unclipped sample)
    reward: jax.Array  # [E, C]
    next_obs: jax.Array  # [E, C, S]
    terminal: jax.Array  # [E, C] bool
    last: jax.Array  # [E, C] bool, the episode ended after this step
    task: jax.Array  # [E, C] int32
    z: jax.Array  # [E, C, d]
    log_b_action: jax.Array  # [E, C]
    log_b_z: jax.Array  # [E, C]
    step: jax.Array  # [E, C] int32, step of obs within its episode
    count: jax.Array  # [] int32


class Chunk(NamedTuple):
    """One collect: leaves [E, L, ...] (fields as :class:`Replay`), plus episode stats."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminal: jax.Array
    last: jax.Array
    task: jax.Array
    z: jax.Array
    log_b_action: jax.Array
    log_b_z: jax.Array
    step: jax.Array
    episode_return: jax.Array  # [E, L], the return of the episode ending at the step (else 0)


def _insert(replay: Replay, chunk: Chunk) -> Replay:
    cap = replay.obs.shape[1]
    length = chunk.obs.shape[1]
    pos = (replay.count + jnp.arange(length)) % cap
    new = {
        k: getattr(replay, k).at[:, pos].set(getattr(chunk, k).astype(getattr(replay, k).dtype))
        for k in Replay._fields
        if k != "count"
    }
    return Replay(**new, count=replay.count + length)


def _sample_snippets(replay: Replay, key, batch: int, n: int, h: int, newest: int = 0):
    """B snippets of N steps from random actors and offsets inside the written region (the
    last ``newest`` steps per actor only, if > 0), and each step's state window
    ``s_{j−H+1..j}`` (clamped to the episode start).

    Returns (fields [B, N, ...], history [B, N, H, S])."""
    num_envs, cap = replay.obs.shape[:2]
    k_env, k_off = jax.random.split(key)
    env = jax.random.randint(k_env, (batch,), 0, num_envs)
    lo = jnp.maximum(0, replay.count - cap) + (h - 1)
    if newest:
        lo = jnp.maximum(lo, replay.count - newest)
    hi = replay.count - n  # inclusive
    start = lo + jax.random.randint(k_off, (batch,), 0, jnp.maximum(hi - lo + 1, 1))
    logical = start[:, None] + jnp.arange(n)[None, :]  # [B, N]
    pos = logical % cap
    rows = env[:, None]
    snip = {k: getattr(replay, k)[rows, pos] for k in Replay._fields if k != "count"}
    back = jnp.arange(h - 1, -1, -1)  # H−1 … 0
    ep_start = logical - snip["step"]  # [B, N]
    hist_logical = jnp.maximum(logical[..., None] - back[None, None, :], ep_start[..., None])
    hist = replay.obs[rows[..., None], hist_logical % cap]  # [B, N, H, S]
    return snip, hist


# -- learner state -----------------------------------------------------------------------


class EmbeddingState(NamedTuple):
    """Learner state: network parameters, optimiser states, the replay, the actors.

    ``actors`` holds the E environment states and each actor's task, embedding sample,
    ``log b(z | t)`` and running return."""

    policy: Any
    embedding: Any
    inference: Any
    critic: Any
    target: Any
    opt_policy: Any
    opt_critic: Any
    opt_inference: Any
    replay: Replay
    actors: Any
    steps: jax.Array  # learner gradient steps
    env_steps: jax.Array
    episodes: jax.Array


class EmbeddingModel(NamedTuple):
    """The learner's networks as pure functions of their parameters (shapes in the module
    docstring; ``obs`` [..., S], ``z`` [..., d], ``task`` [...] int, ``a`` [..., A],
    ``hist`` [..., H, S]).

    Attributes:
      policy: ``(params, obs, z, task) -> (mean, log_std)`` [..., A] of π_θ(a | s, z).
      policy_cond: ``(params, obs, cond) -> (mean, log_std)`` with the conditioning vector
        given directly (``[z; onehot(t)]`` as configured; a continuous task vector in
        place of the one-hot for the task-selection transfer).
      log_q: ``(params, z, a, hist) -> (log q_ψ(z | a, s^H) [...], prediction [..., d])``;
        the prediction is q's mean (Gaussian) or its Bernoulli probabilities.
      q_value: ``(params, obs, a, z, task) -> Q_ω(s, clip(a), z, t)`` [...] (the executed
        action, clipped to [-1, 1]).
      policy_net, inference_net, critic_net: the flax modules (for ``init``).
      policy_in, inference_in, critic_in: their input sizes.
    """

    policy: Any
    policy_cond: Any
    log_q: Any
    q_value: Any
    policy_net: Any
    inference_net: Any
    critic_net: Any
    policy_in: int
    inference_in: int
    critic_in: int


def embedding_model(cfg: EmbeddingConfig, obs_size: int, act_size: int, num_tasks: int):
    """The :class:`EmbeddingModel` of ``cfg`` for S = ``obs_size``, A = ``act_size``."""
    ftype = jnp.float32
    d = int(cfg.dim) if cfg.latent else 0
    h = int(cfg.window)
    hidden = tuple(int(w) for w in cfg.hidden)
    policy_net = GaussianMLP(hidden, act_size, init_log_std=cfg.policy_init_log_std)
    critic_net = _critic_net(hidden)
    if cfg.family == "gaussian":
        inference_net = GaussianMLP(hidden, d)
    elif cfg.family == "bernoulli":
        inference_net = MLP(hidden, d, zero_output=False, activation=nn.elu)
    else:
        inference_net = None

    def onehot(task):
        return jax.nn.one_hot(task, num_tasks, dtype=ftype)

    def policy_input(obs, z, task):
        parts = [obs.astype(ftype)]
        if cfg.latent:
            parts.append(z.astype(ftype))
        if cfg.task_input:
            parts.append(onehot(task))
        return jnp.concatenate(parts, axis=-1)

    def policy(params, obs, z, task):
        return policy_net.apply(params, policy_input(obs, z, task))

    def policy_cond(params, obs, cond):
        x = jnp.concatenate([obs.astype(ftype), cond.astype(ftype)], axis=-1)
        return policy_net.apply(params, x)

    def q_value(params, obs, a, z, task):
        # the critic values the executed (clipped) action: an unsquashed sample beyond the
        # actuator range would let the SVG step exploit the critic's extrapolation in a
        a = jnp.clip(a.astype(ftype), -1.0, 1.0)
        x = jnp.concatenate([policy_input(obs, z, task), a, onehot(task)], -1)
        return critic_net.apply(params, x)[..., 0]

    def log_q(params, z, a, hist):
        x = jnp.concatenate([a.astype(ftype), hist.reshape(hist.shape[:-2] + (-1,))], -1)
        if cfg.family == "gaussian":
            mean, log_std = inference_net.apply(params, x)
            return dist.gaussian_log_prob(z, mean, log_std), mean
        logits = inference_net.apply(params, x)
        return dist.soft_bernoulli_log_prob(z, logits), jax.nn.sigmoid(logits)

    p_in = obs_size + d + (num_tasks if cfg.task_input else 0)
    return EmbeddingModel(
        policy=policy,
        policy_cond=policy_cond,
        log_q=log_q,
        q_value=q_value,
        policy_net=policy_net,
        inference_net=inference_net,
        critic_net=critic_net,
        policy_in=p_in,
        inference_in=act_size + h * obs_size,
        critic_in=p_in + act_size + num_tasks,
    )


def skill_embedding_learner(
    env, cfg: EmbeddingConfig, num_tasks: int | None = None, horizon: int | None = None
) -> Learner:
    """The embedding learner on a brax ``Env`` as a :class:`Learner`.

    Arguments:
      env: a brax ``Env``; multi-task envs provide ``reset_task(rng, task)`` and
        ``num_tasks`` (else ``reset(rng)`` with a single task).
      cfg: :class:`EmbeddingConfig`.
      num_tasks: T (default ``env.num_tasks`` or 1).
      horizon: episode length in steps (default ``env.horizon``); episodes end by this
        time limit (bootstrapped) or by ``state.done`` (terminal).

    Returns:
      ``Learner(init, update, collect)``; metrics of ``update`` are scalars (critic loss, TD
      error, mean c_k, log q_ψ, entropies, episode return of the episodes that ended).
    """
    cfg = cfg.validate()
    num_tasks = int(num_tasks if num_tasks is not None else getattr(env, "num_tasks", 1))
    if num_tasks < 1:
        raise ValueError(f"`num_tasks` must be >= 1; got {num_tasks}.")
    horizon = horizon if horizon is not None else getattr(env, "horizon", None)
    if horizon is None or int(horizon) < 1:
        raise ValueError(f"`horizon` must be an int >= 1 (or env.horizon); got {horizon}.")
    horizon = int(horizon)
    obs_size, act_size = int(env.observation_size), int(env.action_size)
    d = int(cfg.dim) if cfg.latent else 0
    n, h, m, b = int(cfg.snippet), int(cfg.window), int(cfg.action_samples), int(cfg.batch)
    ftype = jnp.float32
    model = embedding_model(cfg, obs_size, act_size, num_tasks)
    policy_net, critic_net, inference_net = model.policy_net, model.critic_net, model.inference_net
    q_log_prob, critic_q = model.log_q, model.q_value
    opt = lambda lr: optax.chain(optax.clip_by_global_norm(cfg.grad_clip), optax.adam(lr))  # noqa: E731
    opt_policy, opt_critic, opt_inf = opt(cfg.lr_policy), opt(cfg.lr_critic), opt(cfg.lr_inference)
    reset_task = getattr(env, "reset_task", None)

    def reset_one(key, task):
        if reset_task is not None:
            return reset_task(key, task)
        return env.reset(key)

    def draw_episode(state_embedding, key):
        """(task, z, log b(z|t)) for one new episode."""
        k_t, k_z = jax.random.split(key)
        task = jax.random.randint(k_t, (), 0, num_tasks)
        if not cfg.latent:
            return task, jnp.zeros((d,), ftype), jnp.zeros((), ftype)
        z, logp = _embed_sample(cfg, state_embedding, task, k_z)
        return task, z, logp

    # -- init ----------------------------------------------------------------------------
    def init(key: jax.Array) -> EmbeddingState:
        ks = jax.random.split(key, 8)
        policy = policy_net.init(ks[0], jnp.zeros((model.policy_in,), ftype))
        critic = critic_net.init(ks[1], jnp.zeros((model.critic_in,), ftype))
        if cfg.family == "gaussian":
            embedding = {
                "mean": cfg.embedding_init * jax.random.normal(ks[2], (num_tasks, d), ftype),
                "raw_log_std": jnp.full((num_tasks, d), math.atanh(2 * 5 / 6 - 1), ftype),
            }  # σ = 1 at the start: log σ = 0 is 5/6 of the way from −5 to 1
        elif cfg.family == "bernoulli":
            embedding = {
                "logits": cfg.embedding_init * jax.random.normal(ks[2], (num_tasks, d), ftype)
            }
        else:
            embedding = {}
        if inference_net is not None:
            inference = inference_net.init(ks[3], jnp.zeros((model.inference_in,), ftype))
        else:
            inference = {}
        cap = cfg.steps_per_actor
        e = int(cfg.num_envs)
        replay = Replay(
            obs=jnp.zeros((e, cap, obs_size), ftype),
            action=jnp.zeros((e, cap, act_size), ftype),
            reward=jnp.zeros((e, cap), ftype),
            next_obs=jnp.zeros((e, cap, obs_size), ftype),
            terminal=jnp.zeros((e, cap), bool),
            last=jnp.zeros((e, cap), bool),
            task=jnp.zeros((e, cap), jnp.int32),
            z=jnp.zeros((e, cap, d), ftype),
            log_b_action=jnp.zeros((e, cap), ftype),
            log_b_z=jnp.zeros((e, cap), ftype),
            step=jnp.zeros((e, cap), jnp.int32),
            count=jnp.zeros((), jnp.int32),
        )
        keys = jax.random.split(ks[4], e)
        task, z, logbz = jax.vmap(lambda k: draw_episode(embedding, k))(keys)
        if cfg.actor_batching == "map":
            env_states = jax.lax.map(lambda kt: reset_one(*kt), (jax.random.split(ks[5], e), task))
        else:
            env_states = jax.vmap(reset_one)(jax.random.split(ks[5], e), task)
        actors = {
            "env": env_states,
            "task": task.astype(jnp.int32),
            "z": z,
            "log_b_z": logbz,
            "step": jnp.zeros((e,), jnp.int32),
            "ret": jnp.zeros((e,), ftype),
        }
        zero = jnp.zeros((), jnp.int32)
        return EmbeddingState(
            policy=policy,
            embedding=embedding,
            inference=inference,
            critic=critic,
            target=critic,
            opt_policy=opt_policy.init((policy, embedding)),
            opt_critic=opt_critic.init(critic),
            opt_inference=opt_inf.init(inference),
            replay=replay,
            actors=actors,
            steps=zero,
            env_steps=zero,
            episodes=zero,
        )

    # -- collect -------------------------------------------------------------------------
    def act(policy, obs, z, task, key):
        mean, log_std = model.policy(policy, obs, z, task)
        a = dist.gaussian_sample(key, mean, log_std)
        return a, dist.gaussian_log_prob(a, mean, log_std)

    def actor_step(state: EmbeddingState, actors, key):
        k_a, k_new, k_reset = jax.random.split(key, 3)
        s = actors["env"]
        obs = s.obs.astype(ftype)
        a, logb = act(state.policy, obs, actors["z"], actors["task"], k_a)
        s2 = env.step(s, jnp.clip(a, -1.0, 1.0))
        step = actors["step"] + 1
        terminal = s2.done > 0.5
        last = terminal | (step >= horizon)
        ret = actors["ret"] + s2.reward.astype(ftype)
        out = {
            "obs": obs,
            "action": a,
            "reward": s2.reward.astype(ftype),
            "next_obs": s2.obs.astype(ftype),
            "terminal": terminal,
            "last": last,
            "task": actors["task"],
            "z": actors["z"],
            "log_b_action": logb,
            "log_b_z": actors["log_b_z"],
            "step": actors["step"],
            "episode_return": jnp.where(last, ret, 0.0),
        }
        task2, z2, logbz2 = draw_episode(state.embedding, k_new)
        fresh = reset_one(k_reset, task2)

        def pick(new, old):  # `last` is a scalar here (one actor under vmap)
            return jnp.where(jnp.reshape(last, (1,) * jnp.ndim(old)), new, old)

        actors2 = {
            "env": jax.tree.map(pick, fresh, s2),
            "task": jnp.where(last, task2, actors["task"]).astype(jnp.int32),
            "z": jnp.where(last, z2, actors["z"]),
            "log_b_z": jnp.where(last, logbz2, actors["log_b_z"]),
            "step": jnp.where(last, 0, step),
            "ret": jnp.where(last, 0.0, ret),
        }
        return actors2, out

    def collect(state: EmbeddingState, key: jax.Array):
        """Runs the E actors for L steps; returns ``(Chunk [E, L, ...], actors')``."""
        key = jax.random.fold_in(key, 1)
        e = int(cfg.num_envs)

        def one(carry, k):
            actors = carry
            ks = jax.random.split(k, e)
            one_actor = lambda a, kk: actor_step(state, a, kk)  # noqa: E731
            if cfg.actor_batching == "map":
                actors, out = jax.lax.map(lambda ak: one_actor(*ak), (actors, ks))
            else:
                actors, out = jax.vmap(one_actor)(actors, ks)
            return actors, out

        actors, outs = jax.lax.scan(one, state.actors, jax.random.split(key, cfg.collect_steps))
        chunk = Chunk(**{k: jnp.swapaxes(v, 0, 1) for k, v in outs.items()})
        return chunk, actors

    # -- one gradient step ---------------------------------------------------------------
    def grad_step(state: EmbeddingState, key):
        k_snip, k_v, k_pz, k_pa = jax.random.split(key, 4)
        snip, hist = _sample_snippets(state.replay, k_snip, b, n, h)
        obs, a, z, task = snip["obs"], snip["action"], snip["z"], snip["task"]
        # augmented reward and importance weights (stop-gradient)
        mean, log_std = model.policy(state.policy, obs, z, task)
        log_pi = dist.gaussian_log_prob(a, mean, log_std)
        ent_pi = dist.gaussian_entropy(log_std)
        if cfg.latent:
            log_q, _ = q_log_prob(state.inference, z, a, hist)
            log_pz = _embed_log_prob(cfg, state.embedding, task, z)
        else:
            log_q = log_pz = jnp.zeros_like(log_pi)
        r_hat = snip["reward"] + cfg.alpha2 * log_q + cfg.alpha3 * ent_pi
        log_ratio = log_pi - snip["log_b_action"]
        if cfg.embedding_ratio:
            log_ratio = log_ratio + log_pz - snip["log_b_z"]
        c = jnp.minimum(1.0, jnp.exp(jnp.minimum(log_ratio, 0.0)))
        # E_π Q_ω'(s_{j+1}, ·) with M samples of the current policy
        nmean, nlog_std = model.policy(state.policy, snip["next_obs"], z, task)
        eps = jax.random.normal(k_v, (m,) + nmean.shape, ftype)
        a_next = nmean[None] + jnp.exp(nlog_std)[None] * eps
        rep = lambda x: jnp.broadcast_to(x[None], (m,) + x.shape)  # noqa: E731
        v_next = jnp.mean(
            critic_q(state.target, rep(snip["next_obs"]), a_next, rep(z), rep(task)), axis=0
        )
        q_taken = critic_q(state.target, obs, a, z, task)
        discounts = cfg.gamma * (1.0 - snip["terminal"].astype(ftype))
        targets = retrace_targets(r_hat, q_taken, v_next, c, discounts, cut=snip["last"])
        targets = jax.lax.stop_gradient(targets)

        def critic_loss(params):
            q = critic_q(params, obs, a, z, task)
            return jnp.mean((q - targets) ** 2), jnp.mean(jnp.abs(q - targets))

        (c_loss, td), g_c = jax.value_and_grad(critic_loss, has_aux=True)(state.critic)
        up, opt_c = opt_critic.update(g_c, state.opt_critic, state.critic)
        critic = optax.apply_updates(state.critic, up)

        def actor_loss(pe):
            policy, embedding = pe
            if cfg.latent:
                z_new, _ = _embed_sample(cfg, embedding, task, k_pz)
                h_emb = _embed_entropy(cfg, embedding, num_tasks)
            else:
                z_new, h_emb = z, jnp.zeros((), ftype)
            mu, ls = model.policy(policy, obs, z_new, task)
            a_new = dist.gaussian_sample(k_pa, mu, ls)
            q = critic_q(jax.lax.stop_gradient(state.critic), obs, a_new, z_new, task)
            h_pi = jnp.mean(dist.gaussian_entropy(ls))
            loss = -jnp.mean(q) - cfg.alpha1 * h_emb - cfg.alpha3 * h_pi
            return loss, (jnp.mean(q), h_emb, h_pi)

        (_, (q_mean, h_emb, h_pi)), g_p = jax.value_and_grad(actor_loss, has_aux=True)(
            (state.policy, state.embedding)
        )
        up, opt_p = opt_policy.update(g_p, state.opt_policy, (state.policy, state.embedding))
        policy, embedding = optax.apply_updates((state.policy, state.embedding), up)

        if cfg.latent:

            def inference_loss(params):
                lq, _ = q_log_prob(params, z, a, hist)
                return -jnp.mean(lq)

            i_loss, g_i = jax.value_and_grad(inference_loss)(state.inference)
            up, opt_i = opt_inf.update(g_i, state.opt_inference, state.inference)
            inference = optax.apply_updates(state.inference, up)
        else:
            i_loss, opt_i, inference = jnp.zeros((), ftype), state.opt_inference, state.inference
        steps = state.steps + 1
        target = jax.tree.map(
            lambda t, p: jnp.where(steps % cfg.target_period == 0, p, t), state.target, critic
        )
        metrics = {
            "critic_loss": c_loss,
            "td_error": td,
            "mean_c": jnp.mean(c),
            "log_q": -i_loss,
            "embedding_entropy": h_emb,
            "policy_entropy": h_pi,
            "q": q_mean,
        }
        new = state._replace(
            policy=policy,
            embedding=embedding,
            inference=inference,
            critic=critic,
            target=target,
            opt_policy=opt_p,
            opt_critic=opt_c,
            opt_inference=opt_i,
            steps=steps,
        )
        return new, metrics

    # -- update --------------------------------------------------------------------------
    def update(state: EmbeddingState, batch, key: jax.Array):
        """Writes ``batch`` (``(Chunk, actors')`` from ``collect``, or a bare Chunk from
        elsewhere) into the replay, then takes ``updates`` gradient steps."""
        chunk, actors = (
            batch
            if isinstance(batch, tuple) and not isinstance(batch, Chunk)
            else (batch, state.actors)
        )
        replay = _insert(state.replay, chunk)
        ended = jnp.sum(chunk.last)
        state = state._replace(
            replay=replay,
            actors=actors,
            env_steps=state.env_steps + chunk.obs.shape[0] * chunk.obs.shape[1],
            episodes=state.episodes + ended.astype(jnp.int32),
        )
        key = jax.random.fold_in(key, 2)
        if cfg.latent:  # log q_ψ on the new chunk, before any gradient step has seen it
            snip, hist = _sample_snippets(
                replay, jax.random.fold_in(key, 3), b, 1, h, newest=chunk.obs.shape[1]
            )
            held_out = jnp.mean(q_log_prob(state.inference, snip["z"], snip["action"], hist)[0])
        else:
            held_out = jnp.zeros((), ftype)
        state, metrics = jax.lax.scan(grad_step, state, jax.random.split(key, cfg.updates))
        td_max = jnp.max(metrics["td_error"])
        metrics = {k: jnp.mean(v) for k, v in metrics.items()}
        metrics["td_error_max"] = td_max
        metrics["held_out_log_q"] = held_out
        metrics["episode_return"] = jnp.sum(chunk.episode_return) / jnp.maximum(ended, 1)
        metrics["episodes_ended"] = ended
        metrics["env_steps"] = state.env_steps
        metrics["episodes"] = state.episodes
        return state, metrics

    learner = Learner(init=init, update=update, collect=collect)
    return learner


class HighLevelEnv(Env):
    """The transfer phase (spec §6): an env whose action is the skill's conditioning vector
    and whose frozen low-level policy executes it.

    An action ``u ∈ [-1, 1]^k`` becomes ``cond = center + scale ⊙ u`` (for an embedding:
    the pre-training marginal's mean and a few of its standard deviations, so a high-level
    policy starting at ``u = 0`` starts at the marginal mean; for task selection, ``center
    = scale = ½`` maps onto the continuous task vector in [0, 1]^T). The low-level action
    ``a ~ π_θ(· | s, cond)`` (or its mean with ``deterministic``) is sampled with a key kept
    in ``state.info["low_level_rng"]`` and stepped in ``env``. Observation, reward and done
    are ``env``'s; the flat learner (``family="none"``) trains the high level on it.

    Arguments:
      env: the base brax ``Env`` (the new task).
      model: the pre-trained :class:`EmbeddingModel`; ``policy_params`` its frozen policy.
      center, scale: [k] the affine map from actions to the conditioning vector.
      deterministic: execute the low-level policy's mean.
    """

    def __init__(self, env, model, policy_params, center, scale, deterministic: bool = False):
        center, scale = jnp.asarray(center, jnp.float32), jnp.asarray(scale, jnp.float32)
        if center.ndim != 1 or center.shape != scale.shape:
            raise ValueError(
                f"`center` and `scale` must be vectors of one size; got {center.shape}, "
                f"{scale.shape}."
            )
        if center.shape[0] != model.policy_in - int(env.observation_size):
            raise ValueError(
                f"`center` has size {center.shape[0]}, the policy's conditioning vector "
                f"{model.policy_in - int(env.observation_size)}."
            )
        self.env, self.model, self.params = env, model, policy_params
        self.center, self.scale, self.deterministic = center, scale, bool(deterministic)
        self.horizon = getattr(env, "horizon", None)

    @property
    def observation_size(self) -> int:
        return int(self.env.observation_size)

    @property
    def action_size(self) -> int:
        return int(self.center.shape[0])

    @property
    def backend(self) -> str:
        return self.env.backend

    def reset(self, rng: jax.Array):
        rng, k = jax.random.split(rng)
        s = self.env.reset(k)
        if jax.dtypes.issubdtype(rng.dtype, jax.dtypes.prng_key):
            rng = jax.random.key_data(rng)  # raw uint32 data: checkpointable state
        return s.replace(info={**s.info, "low_level_rng": rng})

    def low_level_action(self, state, action):
        """The executed low-level action [A] and the key to carry on."""
        cond = self.center + self.scale * jnp.clip(action, -1.0, 1.0)
        mean, log_std = self.model.policy_cond(self.params, state.obs, cond)
        rng, k = jax.random.split(state.info["low_level_rng"])
        a = mean if self.deterministic else dist.gaussian_sample(k, mean, log_std)
        return jnp.clip(a, -1.0, 1.0), rng

    def step(self, state, action):
        a, rng = self.low_level_action(state, action)
        s = self.env.step(state, a)
        return s.replace(info={**s.info, "low_level_rng": rng})


def marginal_moments(cfg: EmbeddingConfig, params: dict) -> tuple[jax.Array, jax.Array]:
    """Mean and standard deviation [d] of the pre-training marginal
    ``p̄(z) = (1/T) Σ_t p_φ(z | t)`` (Gaussian: mixture moments; Bernoulli: of the
    Bernoulli probabilities)."""
    if cfg.family == "bernoulli":
        p = jax.nn.sigmoid(params["logits"])
        m = jnp.mean(p, 0)
        return m, jnp.sqrt(jnp.mean(p * (1 - p) + p**2, 0) - m**2)
    mean, log_std = embedding_distribution(params, jnp.arange(params["mean"].shape[0]))
    m = jnp.mean(mean, 0)
    second = jnp.mean(jnp.exp(2 * log_std) + mean**2, 0)
    return m, jnp.sqrt(jnp.maximum(second - m**2, 0.0))
