"""The manipulation transfer experiments of chapter 8 (spec §6, §7, §8 R4–R8, §11 E4–E7).

For one scene of :mod:`perceptjax.envs.manipulation` (spring-wall, L-wall, rail-push), per
seed, as resumable units:

1. **Pre-training** on the scene's two pre-training tasks:
   - ``ours``: the Gaussian embedding with the inference term in the reward;
   - ``no_inference``: the same with α₂ = 0 (q_ψ trained on the same replay, not fed back);
   - ``task_selection``: the flat learner with the one-hot task as input (α₁ = α₂ = 0).
   Evaluated by the success rate of each task (the policy's mean action, z ~ p_φ(z | t)),
   and for the embeddings by E7's coverage: block trajectories with a z drawn from the
   marginal ``p̄(z)`` and redrawn every ``resample_every`` steps (Fig. 8.4 right), scored
   by the mean pairwise distance between the block's paths relative to its start.
2. **Transfer** on the scene's transfer task, the skills frozen: a Gaussian high-level
   policy over z (``ours``, ``no_inference``) or over the continuous task vector
   (``task_selection``) through :class:`~perceptjax.learning.skill_embedding.HighLevelEnv`,
   trained by the same off-policy learner (flat, entropy weight 0.001, no inference term);
   ``from_scratch`` trains that learner on raw torques. The learning curve is the mean
   return of the training episodes that end in each iteration; the final score is the mean
   return (and success rate) of ``eval_episodes`` deterministic episodes.

The dissertation reports these results as curves without numbers (spec §8). The checks:

- each pre-training task reaches the spec's 80 % success (its pre-training stop rule);
- ``ours`` ends transfer ahead of every baseline, with a positive return (R4–R6);
- ``ours`` solves the transfer task (R8: ≥ 80 % of the evaluation episodes succeed at the
  end);
- the E7 coverage spread with the inference term exceeds the spread without it (R7).
"""

import math
from dataclasses import dataclass, field, replace

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import Count, Fraction, NonNegInt, Positive
from perceptjax.core.learner import iteration
from perceptjax.envs.manipulation import (
    ARM_STARTS,
    NEAR_BLOCK_TIP,
    NEAR_BLOCK_VERSION,
    PHASES,
    SCENES,
    Manipulation,
    scene_tasks,
)
from perceptjax.io.experiment import Experiment, unit_key
from perceptjax.learning import embedding_eval as ev
from perceptjax.learning.embedding_study import _check_finite
from perceptjax.learning.skill_embedding import (
    EmbeddingConfig,
    HighLevelEnv,
    embedding_model,
    marginal_moments,
    skill_embedding_learner,
)

__all__ = [
    "METHODS",
    "PRETRAIN",
    "TransferStudyConfig",
    "checks",
    "choices",
    "pretrain_unit",
    "summarize",
    "table",
    "transfer_unit",
]

METHODS = ("ours", "no_inference", "task_selection", "from_scratch")
# pre-training overrides of the learner settings, per method that pre-trains
PRETRAIN = {
    "ours": {"family": "gaussian"},
    "no_inference": {"family": "gaussian", "alpha2": 0.0},
    "task_selection": {"family": "none", "task_input": True, "alpha1": 0.0, "alpha2": 0.0},
}


def _cpu_learner(**kw) -> EmbeddingConfig:
    base = dict(hidden=(64, 64), capacity=100_000, target_period=100, actor_batching="map")
    return EmbeddingConfig(**{**base, **kw})


@dataclass(frozen=True)
class TransferStudyConfig:
    """The transfer study of one scene.

    Attributes:
      scene: one of :data:`~perceptjax.envs.manipulation.SCENES`.
      seeds: one run of every method per seed.
      methods: a subset of :data:`METHODS`.
      horizon: episode length in 20 Hz steps (spec: 150).
      arm_start: the arm's start pose, ``"rest"`` (brax's zero pose) or ``"near_block"``
        (the tip beside each task's block start, **[departure]**; see
        :class:`~perceptjax.envs.manipulation.Manipulation`).
      pretrain_episodes: pre-training episodes (all actors; spec: until each task succeeds in
        80 % of its episodes, at most 50 000).
      transfer_episodes: transfer episodes (spec: spring-wall 900 × 16, L-wall and rail-push
        3000 × 16).
      learner: the pre-training learner (``family`` / α set per method by :data:`PRETRAIN`).
      transfer: the high-level (and from-scratch) learner (``family`` must be ``"none"``).
      embedding_scale: a high-level action ``u ∈ [-1, 1]^d`` is the embedding
        ``z = m + embedding_scale · s ⊙ u`` with m, s the marginal's mean and standard
        deviation.
      eval_episodes: deterministic evaluation episodes per task (spec: 10).
      coverage_episodes: E7 episodes with z from the marginal.
      resample_every: E7: steps between redraws of z (spec: 50).
      success_share: the share of evaluation episodes that counts as solving a task
        (spec: 80 %).
      checkpoint_every: iterations between saves of a learner state.
      compilation_cache: use JAX's persistent compilation cache.
      progress: print progress lines.
    """

    scene: str = "lwall"
    seeds: tuple[NonNegInt, ...] = (0,)
    methods: tuple[str, ...] = METHODS
    horizon: Count = 150
    arm_start: str = "rest"
    pretrain_episodes: Count = 160
    transfer_episodes: Count = 160
    learner: EmbeddingConfig = field(default_factory=_cpu_learner)
    transfer: EmbeddingConfig = field(
        default_factory=lambda: _cpu_learner(
            family="none", alpha1=0.0, alpha2=0.0, alpha3=1e-3, policy_init_log_std=-1.1
        )
    )
    embedding_scale: Positive = 3.0
    eval_episodes: Count = 10
    coverage_episodes: Count = 10
    resample_every: Count = 50
    success_share: Fraction = 0.8
    checkpoint_every: Count = 10
    compilation_cache: bool = True
    progress: bool = True

    def env(self, phase: str) -> Manipulation:
        """The scene's ``phase`` tasks with this study's horizon and arm start."""
        return Manipulation(self.scene, phase, horizon=self.horizon, arm_start=self.arm_start)

    def env_key(self) -> tuple:
        """Settings of the env that enter the units' keys (none for the default start)."""
        if self.arm_start == "rest":
            return ()
        offsets = tuple(NEAR_BLOCK_TIP[t.name] for p in PHASES for t in scene_tasks(self.scene)[p])
        return (self.arm_start, NEAR_BLOCK_VERSION, offsets)

    def validate(self) -> "TransferStudyConfig":
        if self.scene not in SCENES:
            raise ValueError(f"`scene` must be one of {SCENES}; got {self.scene!r}.")
        if self.arm_start not in ARM_STARTS:
            raise ValueError(f"`arm_start` must be one of {ARM_STARTS}; got {self.arm_start!r}.")
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown or not self.methods:
            raise ValueError(f"`methods`: unknown {unknown}, expected a subset of {METHODS}.")
        if not self.seeds:
            raise ValueError("`seeds` must name at least one seed.")
        if self.transfer.family != "none":
            raise ValueError(
                f"`transfer.family` must be 'none' (a flat high-level learner); got "
                f"{self.transfer.family!r}."
            )
        self.learner.validate()
        self.transfer.validate()
        return self

    def iterations(self, episodes: int, lcfg: EmbeddingConfig) -> int:
        per = int(lcfg.num_envs) * int(lcfg.collect_steps)
        return max(1, math.ceil(int(episodes) * int(self.horizon) / per))

    def pretrain_config(self, method: str) -> EmbeddingConfig:
        return replace(self.learner, **PRETRAIN[method])

    def pretrained(self) -> tuple[str, ...]:
        """The pre-training runs the methods need."""
        return tuple(m for m in self.methods if m in PRETRAIN)


def _describe(it, r) -> str:
    return f"return {float(r['episode_return']):.2f}, c {float(r['mean_c']):.2f}"


def _train(cfg, exp, name, env, lcfg, episodes, key):
    learner = skill_embedding_learner(env, lcfg, horizon=cfg.horizon)
    state, history = exp.train(
        name,
        jax.jit(iteration(learner)),
        learner.init(jax.random.fold_in(key, 0)),
        jax.random.fold_in(key, 1),
        cfg.iterations(episodes, lcfg),
        checkpoint_every=cfg.checkpoint_every,
        check=_check_finite,
        describe=_describe,
    )
    if state is None:
        raise RuntimeError(f"{name}: the folder holds a longer run; use a fresh output folder")
    return state, {k: np.asarray(v) for k, v in history.items()}


def _episodes(env, horizon: int, batching: str, act):
    """A jitted ``(params, keys [K], tasks [K], cond [K, ...]) -> (block [K, T+1, 3],
    reward [K, T], success [K, T])`` running ``act(params, state, cond, t, key) -> (a,
    cond)`` for ``horizon`` steps from ``env.reset_task``."""

    def one(params, k, task, cond):
        k0, k1 = jax.random.split(k)
        s0 = env.reset_task(k0, task) if hasattr(env, "reset_task") else env.reset(k0)

        def step(carry, kt):
            s, c, t = carry
            a, c = act(params, s, c, t, kt)
            s2 = env.step(s, a)
            return (s2, c, t + 1), (s2.obs[14:17], s2.reward, s2.metrics["success"])

        keys = jax.random.split(k1, horizon)
        _, (block, rew, succ) = jax.lax.scan(step, (s0, cond, 0), keys)
        return jnp.concatenate([s0.obs[None, 14:17], block], 0), rew, succ

    if batching == "map":
        return jax.jit(lambda p, k, t, c: jax.lax.map(lambda a: one(p, *a), (k, t, c)))
    if batching != "vmap":
        raise ValueError(f"`actor_batching` must be 'vmap' or 'map'; got {batching!r}.")
    return jax.jit(jax.vmap(one, in_axes=(None, 0, 0, 0)))


def _task_scores(success, reward) -> tuple[float, float]:
    """(share of episodes that succeed at the end, mean return)."""
    return float(np.mean(np.asarray(success)[:, -1] > 0.5)), float(
        np.mean(np.asarray(reward).sum(-1))
    )


def pretrain_unit(cfg: TransferStudyConfig, seed: int, method: str, exp: Experiment) -> dict:
    """Pre-trains ``method`` on the scene's pre-training tasks (checkpointed) and evaluates
    it: per-task success and return; for the embeddings, the E7 coverage episodes."""
    env = cfg.env("pretrain")
    lcfg = cfg.pretrain_config(method)
    key = jax.random.key(seed)
    name = unit_key(
        f"pretrain_{cfg.scene}_{method}_s{seed}",
        cfg.horizon,
        cfg.pretrain_episodes,
        lcfg,
        *cfg.env_key(),
    )
    state, history = _train(cfg, exp, name, env, lcfg, cfg.pretrain_episodes, key)
    model = embedding_model(lcfg, env.observation_size, env.action_size, env.num_tasks)
    n, batching = int(cfg.eval_episodes), lcfg.actor_batching

    def act_fixed(params, s, z, t, k):
        mean, _ = model.policy(params, s.obs, z, s.info["task"])
        return jnp.clip(mean, -1.0, 1.0), z

    tasks = jnp.repeat(jnp.arange(env.num_tasks), n)
    k_ev, k_z, k_cov = jax.random.split(jax.random.fold_in(key, 2), 3)
    if lcfg.latent:
        z = ev.embedding_samples(lcfg, state.embedding, tasks, k_z)
    else:
        z = jnp.zeros((tasks.shape[0], 0))
    run = _episodes(env, cfg.horizon, batching, act_fixed)
    block, rew, succ = run(state.policy, jax.random.split(k_ev, tasks.shape[0]), tasks, z)
    scores = [_task_scores(succ[tasks == t], rew[tasks == t]) for t in range(env.num_tasks)]
    out = {
        "success": np.array([s for s, _ in scores]),
        "return": np.array([r for _, r in scores]),
        "block": np.asarray(block[:, ::5]),
        "policy": state.policy,
        "embedding": state.embedding,
        "history": history,
    }
    if lcfg.latent:
        every = int(cfg.resample_every)

        def act_marginal(params, s, z, t, k):
            # z ~ p̄(z) = (1/T) Σ_t p_φ(z | t): a task drawn uniformly, then its embedding
            kt, kz = jax.random.split(k)
            task = jax.random.randint(kt, (1,), 0, env.num_tasks)
            fresh = ev.embedding_samples(lcfg, state.embedding, task, kz)[0]
            z = jnp.where(t % every == 0, fresh, z)
            a, _ = model.policy(params, s.obs, z, 0)
            return jnp.clip(a, -1.0, 1.0), z

        m = int(cfg.coverage_episodes)
        cov = _episodes(env, cfg.horizon, batching, act_marginal)
        cblock, _, _ = cov(
            state.policy,
            jax.random.split(k_cov, m),
            jnp.zeros(m, jnp.int32),
            jnp.zeros((m, int(lcfg.dim))),
        )
        cblock = np.asarray(cblock)
        out["coverage_block"] = cblock[:, ::5]
        # spread of the block's paths relative to its start (the ring start is not the skill's)
        out["coverage_spread"] = ev.trajectory_spread(cblock[..., :2] - cblock[:, :1, :2])
        out["coverage_lifts"] = float(np.mean(np.any(cblock[..., 2] >= 0.125, axis=1)))
        out["coverage_displacement"] = float(
            np.mean(np.linalg.norm(cblock[:, -1, :2] - cblock[:, 0, :2], axis=-1))
        )
    return out


def transfer_unit(
    cfg: TransferStudyConfig, seed: int, method: str, pre: dict | None, exp: Experiment
) -> dict:
    """Trains the high level of ``method`` (or from scratch) on the transfer task and
    evaluates it; ``pre`` is the method's pre-training result (None for from scratch)."""
    base = cfg.env("transfer")
    tcfg = cfg.transfer
    if method == "from_scratch":
        env = eval_env = base
    else:
        pcfg = cfg.pretrain_config(method)
        num_tasks = len(scene_tasks(cfg.scene)["pretrain"])
        model = embedding_model(pcfg, base.observation_size, base.action_size, num_tasks)
        if pcfg.latent:
            mean, std = marginal_moments(pcfg, pre["embedding"])
            center, scale = mean, cfg.embedding_scale * std
        else:  # the continuous task vector in [0, 1]^T
            center = scale = jnp.full((num_tasks,), 0.5)
        env = HighLevelEnv(base, model, pre["policy"], center, scale)
        eval_env = HighLevelEnv(base, model, pre["policy"], center, scale, deterministic=True)
    key = jax.random.fold_in(jax.random.key(seed), 10)
    name = unit_key(
        f"transfer_{cfg.scene}_{method}_s{seed}",
        cfg.horizon,
        cfg.transfer_episodes,
        tcfg,
        cfg.embedding_scale,
        *(() if method == "from_scratch" else (cfg.pretrain_episodes, cfg.pretrain_config(method))),
        *cfg.env_key(),
    )
    state, history = _train(cfg, exp, name, env, tcfg, cfg.transfer_episodes, key)
    hl = embedding_model(tcfg, env.observation_size, env.action_size, 1)

    def act(params, s, c, t, k):
        mean, _ = hl.policy(params, s.obs, jnp.zeros((0,)), 0)
        return jnp.clip(mean, -1.0, 1.0), c

    n = int(cfg.eval_episodes)
    run = _episodes(eval_env, cfg.horizon, tcfg.actor_batching, act)
    k_ev = jax.random.fold_in(key, 2)
    block, rew, succ = run(
        state.policy, jax.random.split(k_ev, n), jnp.zeros(n, jnp.int32), jnp.zeros((n, 0))
    )
    success, ret = _task_scores(succ, rew)
    return {
        "success": success,
        "return": ret,
        "block": np.asarray(block[:, ::5]),
        "history": history,
    }


# -- summary and checks ------------------------------------------------------------------


def summarize(cfg: TransferStudyConfig, pre: dict, trans: dict) -> dict:
    """Per method: per-seed pre-training scores (where it pre-trains), E7 coverage, and
    transfer scores and curves. ``pre[(seed, method)]``, ``trans[(seed, method)]``."""
    env = cfg.env("pretrain")
    out: dict = {}
    for m in cfg.methods:
        row: dict = {}
        if m in PRETRAIN:
            rows = [pre[(s, m)] for s in cfg.seeds]
            row["pretrain_success"] = {
                name: [float(r["success"][t]) for r in rows]
                for t, name in enumerate(env.task_names)
            }
            row["pretrain_return"] = {
                name: [float(r["return"][t]) for r in rows] for t, name in enumerate(env.task_names)
            }
            if "coverage_spread" in rows[0]:
                row["coverage_spread"] = [float(r["coverage_spread"]) for r in rows]
                row["coverage_lifts"] = [float(r["coverage_lifts"]) for r in rows]
                row["coverage_displacement"] = [float(r["coverage_displacement"]) for r in rows]
        rows = [trans[(s, m)] for s in cfg.seeds]
        row["transfer_success"] = [float(r["success"]) for r in rows]
        row["transfer_return"] = [float(r["return"]) for r in rows]
        row["transfer_curve"] = [np.asarray(r["history"]["episode_return"]).tolist() for r in rows]
        row["mean_c"] = [float(np.mean(r["history"]["mean_c"])) for r in rows]
        out[m] = row
    return out


def checks(cfg: TransferStudyConfig, summary: dict) -> dict:
    """The qualitative results of spec §8 (R4–R8) as checks, with the numbers."""
    c: dict = {}
    share = cfg.success_share
    pre = {
        m: {t: v for t, v in s["pretrain_success"].items()}
        for m, s in summary.items()
        if "pretrain_success" in s
    }
    if pre:
        c["pretraining"] = {
            "success": pre,
            "pass": bool(all(min(v) >= share for p in pre.values() for v in p.values())),
        }
    if "ours" in summary:
        ours = float(np.mean(summary["ours"]["transfer_return"]))
        others = {
            m: float(np.mean(s["transfer_return"])) for m, s in summary.items() if m != "ours"
        }
        c["transfer_ours_ahead"] = {
            "ours": ours,
            "baselines": others,
            "pass": bool(others) and ours > 0 and all(ours >= v for v in others.values()),
        }
        succ = summary["ours"]["transfer_success"]
        c["transfer_solved"] = {"ours_success": succ, "pass": bool(min(succ) >= share)}
    if "ours" in summary and "no_inference" in summary and "coverage_spread" in summary["ours"]:
        a, b = summary["ours"]["coverage_spread"], summary["no_inference"]["coverage_spread"]
        ratio = [x / y if y > 0 else float("inf") for x, y in zip(a, b, strict=True)]
        c["E7_coverage"] = {
            "spread_ratio_ours_over_no_inference": ratio,
            "pass": bool(all(r > 1.0 for r in ratio)),
        }
    return c


def table(summary: dict) -> str:
    """One line per method: mean ± std over seeds."""
    from perceptjax.io.results import format_table

    def ms(v):
        v = np.asarray(v, float)
        return f"{np.nanmean(v):.3f} ± {np.nanstd(v):.3f}" if v.size else "—"

    rows = []
    for m, s in summary.items():
        pre = s.get("pretrain_success", {})
        rows.append(
            {
                "method": m,
                "pre-training success": " / ".join(f"{k} {ms(v)}" for k, v in pre.items()) or "—",
                "E7 spread [m]": ms(s.get("coverage_spread", [])),
                "transfer return": ms(s["transfer_return"]),
                "transfer success": ms(s["transfer_success"]),
            }
        )
    cols = [
        "method",
        "pre-training success",
        "E7 spread [m]",
        "transfer return",
        "transfer success",
    ]
    return format_table(rows, cols)


def choices(cfg: TransferStudyConfig) -> dict:
    """The choices this study makes where the spec leaves them open, for results.json."""
    return {
        "execution": "evaluation episodes run the policy's mean action (pre-training: z ~ "
        "p_φ(z|t) fixed per episode; transfer: the high level's mean, the skills' mean)",
        "high_level": f"z = m + {cfg.embedding_scale} s ⊙ u, u ∈ [-1, 1]^d the flat learner's "
        "action, m, s the pre-training marginal's moments; its initial σ_u = e^-1.1 ≈ 1/3, so "
        "z starts at the marginal's spread (spec §6)",
        "task_selection_high_level": "u ∈ [-1, 1]^T → the continuous task vector ½ + ½ u",
        "learning_curve": "mean return of the training (exploring) episodes ending in each "
        "iteration",
        "success": "an episode succeeds if its last step is a success (sparse: within 5 cm; "
        "lift: the block's bottom 0.1 m up; shaped: within 5 cm of the target)",
        "actors": f"actor_batching={cfg.learner.actor_batching!r}",
        "arm_start": cfg.arm_start
        + (" (the tip beside the block's start) [departure]" if cfg.arm_start != "rest" else ""),
        "coverage": "E7 episodes run pre-training task 0 (L-wall: the push; spring-wall: the "
        "spring; rail-push: the rail, whose forces hold the block back), z drawn from the "
        "task mixture p̄(z) and redrawn every resample_every steps; the spec defines R7 on "
        "L-wall",
    }
