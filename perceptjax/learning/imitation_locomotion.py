"""The locomotion experiments of chapter 7 (spec §7, §8 R5/R6, §11 E4–E6, E8), as resumable
units: Walker-2D (forward, backward, jump) and Humanoid (forward, backward, balance).

Units, per robot:

- one expert per skill, trained with brax's PPO unchanged on
  :class:`perceptjax.envs.locomotion.Locomotion` with that skill's reward (brax's early
  termination, **[choice]**); the parameters of the best evaluation are kept;
- the demonstrations: ``episodes_per_skill`` fixed-horizon episodes of each expert (mean
  action, no termination), pooled and shuffled; every episode's return under every skill's
  reward is kept, so the experts' own return matrix is known;
- per (seed, run): the imitation learner (:func:`perceptjax.learning.gail.gail_learner`,
  categorical K = number of skills; ``info`` with the intention cost, ``gail`` without),
  then ``eval.episodes`` test episodes per intention value with the mean action.

The normalised return matrix (spec E4) has a row per intention value and a column per
skill: the mean return under the skill's reward divided by that skill's expert's mean
return on the demonstrations. The intention → skill assignment is the one-to-one map with
the largest sum of entries (Hungarian, :func:`scipy.optimize.linear_sum_assignment`).
"""

import functools
import math
import os
from dataclasses import dataclass, field, replace

import flax.serialization
import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import Count, Fraction, NonNegative, NonNegInt, Positive
from perceptjax.envs.intention import IntentionWrapper
from perceptjax.envs.locomotion import Locomotion, skill_names
from perceptjax.io.experiment import Experiment, unit_key
from perceptjax.learning.baselines import ensure_brax_compat
from perceptjax.learning.gail import (
    Demonstrations,
    GailConfig,
    gail_learner,
    generator_update_choice,
    learner_choice,
    policy_choice,
)
from perceptjax.learning.imitation_experts import BestEvaluation
from perceptjax.learning.imitation_plots import plot_diagnostics
from perceptjax.learning.imitation_study import (
    e8_signals,
    finite_check,
    segmentation_purity,
    shared_unit,
)

__all__ = [
    "RUNS",
    "LocomotionEvalConfig",
    "LocomotionExpertConfig",
    "LocomotionImitationConfig",
    "assignment",
    "checks",
    "choices",
    "demonstrations",
    "demos_unit",
    "evaluate",
    "expert_policy",
    "expert_summary",
    "experts_unit",
    "normalized_matrix",
    "plot_all",
    "run_unit",
    "summarize",
    "table",
    "train_expert",
]

RUNS = {"info": True, "gail": False}  # name -> with the intention cost
# Version of the env wrapper and the demonstration protocol, part of the cache keys.
DEMOS_VERSION = 1
# observation index of the root's forward (x) and vertical (z) velocity, per robot
_VEL_INDEX = {"walker2d": (8, 9), "humanoid": (22, 24)}
# E6 purity threshold per robot (spec §11)
_PURITY = {"walker2d": 0.9, "humanoid": 0.8}


@dataclass(frozen=True)
class LocomotionExpertConfig:
    """brax PPO's settings for the experts, and the demonstrations.

    Attributes:
      timesteps: PPO's budget per skill (env steps).
      episode_length: PPO's training episode length (brax: 1000).
      terminate: train with brax's early termination when unhealthy **[choice]**; the
        demonstrations and every evaluation use a fixed horizon.
      num_envs, batch_size, minibatches, unroll, updates_per_batch: PPO's batch settings.
      learning_rate, entropy_cost, discounting, reward_scaling: PPO's update settings.
      policy_hidden, value_hidden: the expert's widths (brax's defaults).
      evals: evaluations along training; the best one's parameters are the expert.
      eval_envs: episodes per evaluation (brax's default 128).
      episodes_per_skill: demonstration episodes per skill (spec choice: 50).
      seed: PPO's seed (skill k trains with ``seed + k``).
    """

    timesteps: Count = 5_000_000
    episode_length: Count = 1000
    terminate: bool = True
    num_envs: Count = 2048
    batch_size: Count = 1024
    minibatches: Count = 32
    unroll: Count = 20
    updates_per_batch: Count = 8
    learning_rate: Positive = 3e-4
    entropy_cost: NonNegative = 1e-2
    discounting: Fraction = 0.97
    reward_scaling: Positive = 1.0
    policy_hidden: tuple[Count, ...] = (32, 32, 32, 32)
    value_hidden: tuple[Count, ...] = (256, 256, 256, 256, 256)
    evals: Count = 10
    eval_envs: Count = 128
    episodes_per_skill: Count = 50
    seed: NonNegInt = 0


@dataclass(frozen=True)
class LocomotionEvalConfig:
    """Attributes:
    episodes: test episodes per intention value (spec: 100).
    plot_episodes: episodes per intention drawn in the trajectory figure.
    """

    episodes: Count = 100
    plot_episodes: Count = 4


@dataclass(frozen=True)
class LocomotionImitationConfig:
    """The locomotion study.

    Attributes:
      robot: ``walker2d`` (E4) or ``humanoid`` (E5).
      seeds: one run of every entry of ``runs`` per seed.
      runs: names of :data:`RUNS` (``info``, ``gail``).
      horizon: episode length of the demonstrations, the learner and the tests (steps of
        brax's dt: 0.008 s walker, 0.015 s humanoid; spec choice: 1000).
      iterations: learner iterations per run (spec: 2000).
      learner: :class:`GailConfig` (``intention``, ``num_intentions``, ``iterations`` and,
        in the GAIL run, ``lambda_i`` are set per run).
      expert: :class:`LocomotionExpertConfig`.
      eval: :class:`LocomotionEvalConfig`.
      checkpoint_every: iterations between saves of the learner state.
      demo_cache: folder where the experts and demonstrations are also kept ("": none).
    """

    robot: str = "walker2d"
    seeds: tuple[NonNegInt, ...] = (0,)
    runs: tuple[str, ...] = ("info", "gail")
    horizon: Count = 100
    iterations: Count = 20
    learner: GailConfig = field(default_factory=GailConfig)
    expert: LocomotionExpertConfig = field(default_factory=LocomotionExpertConfig)
    eval: LocomotionEvalConfig = field(default_factory=LocomotionEvalConfig)
    checkpoint_every: Count = 10
    demo_cache: str = ""
    compilation_cache: bool = True
    progress: bool = True

    def validate(self) -> None:
        skill_names(self.robot)
        unknown = [r for r in self.runs if r not in RUNS]
        if unknown:
            raise ValueError(f"`runs`: unknown {unknown}, expected a subset of {list(RUNS)}.")
        if not self.runs:
            raise ValueError(f"`runs` must name at least one of {list(RUNS)}.")
        if not self.seeds:
            raise ValueError("`seeds` must name at least one seed.")
        if int(self.eval.plot_episodes) > int(self.eval.episodes):
            raise ValueError(
                f"`eval.plot_episodes` ({self.eval.plot_episodes}) must be at most "
                f"`eval.episodes` ({self.eval.episodes})."
            )
        for r in self.runs:
            self.run_config(r).validate()

    @property
    def skills(self) -> tuple[str, ...]:
        return skill_names(self.robot)

    def run_config(self, run: str) -> GailConfig:
        return replace(
            self.learner,
            intention="categorical",
            num_intentions=len(self.skills),
            lambda_i=float(self.learner.lambda_i) if RUNS[run] else 0.0,
            iterations=int(self.iterations),
        )

    def expert_key(self, skill: str) -> str:
        e = replace(self.expert, episodes_per_skill=1)  # training settings only
        return unit_key(f"{self.robot}_expert_{skill}", DEMOS_VERSION, e)

    def demos_key(self) -> str:
        return unit_key(f"{self.robot}_demos", DEMOS_VERSION, self.expert, self.horizon)


# -- experts and demonstrations ------------------------------------------------------------


def _networks(cfg: LocomotionExpertConfig, env):
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import networks as ppo_networks

    return ppo_networks.make_ppo_networks(
        env.observation_size,
        env.action_size,
        preprocess_observations_fn=running_statistics.normalize,
        policy_hidden_layer_sizes=tuple(int(w) for w in cfg.policy_hidden),
        value_hidden_layer_sizes=tuple(int(w) for w in cfg.value_hidden),
    )


def train_expert(cfg: LocomotionExpertConfig, robot: str, skill: str, log=None) -> dict:
    """Trains the expert of ``skill`` with brax's PPO (unchanged).

    Returns (arrays only, so it checkpoints as a unit): ``params`` (state dict of the best
    evaluation's (normalizer, policy, value)), ``steps`` [E] and ``eval_return`` [E] along
    training, ``best_step``, ``best_return``.
    """
    ensure_brax_compat()
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as ppo

    env = Locomotion(robot, skill, terminate=bool(cfg.terminate))
    k = skill_names(robot).index(skill)
    best = BestEvaluation(
        "eval/episode_reward",
        maximize=True,
        log=log
        and (lambda step, r: log(f"expert {robot} {skill}: {step} steps, eval return {r:.1f}")),
    )

    with jax.numpy_rank_promotion("allow"):
        _, params, _ = ppo.train(
            environment=env,
            num_timesteps=int(cfg.timesteps),
            episode_length=int(cfg.episode_length),
            num_envs=int(cfg.num_envs),
            batch_size=int(cfg.batch_size),
            num_minibatches=int(cfg.minibatches),
            unroll_length=int(cfg.unroll),
            num_updates_per_batch=int(cfg.updates_per_batch),
            learning_rate=float(cfg.learning_rate),
            entropy_cost=float(cfg.entropy_cost),
            discounting=float(cfg.discounting),
            reward_scaling=float(cfg.reward_scaling),
            num_evals=int(cfg.evals),
            num_eval_envs=int(cfg.eval_envs),
            normalize_observations=True,
            deterministic_eval=True,
            seed=int(cfg.seed) + k,
            progress_fn=best.progress,
            policy_params_fn=best.keep_params,
            network_factory=functools.partial(
                ppo_networks.make_ppo_networks,
                policy_hidden_layer_sizes=tuple(int(w) for w in cfg.policy_hidden),
                value_hidden_layer_sizes=tuple(int(w) for w in cfg.value_hidden),
            ),
        )
    if best.params is not None:
        params = best.params
    return {
        "params": flax.serialization.to_state_dict(tuple(params)),
        "steps": np.asarray(best.steps, np.int64),
        "eval_return": np.asarray(best.values, np.float64),
        "best_step": np.asarray(best.step),
        "best_return": np.asarray(best.value),
    }


def expert_policy(cfg: LocomotionExpertConfig, robot: str, params_dict: dict):
    """``act(obs [d_s]) -> action [d_a]``: the expert's mean action."""
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import networks as ppo_networks

    env = Locomotion(robot, skill_names(robot)[0])
    nets = _networks(cfg, env)
    key = jax.random.PRNGKey(0)
    template = (
        running_statistics.init_state(jax.ShapeDtypeStruct((env.observation_size,), jnp.float32)),
        nets.policy_network.init(key),
        nets.value_network.init(key),
    )
    params = jax.tree.map(jnp.asarray, flax.serialization.from_state_dict(template, params_dict))
    act = ppo_networks.make_inference_fn(nets)((params[0], params[1]), deterministic=True)

    def policy(obs):
        with jax.numpy_rank_promotion("allow"):
            return act(obs, key)[0]

    return policy


def demonstrations(robot: str, acts, episodes: int, horizon: int, key: jax.Array) -> dict:
    """Fixed-horizon episodes of each skill's expert, pooled and shuffled.

    Args:
      acts: one ``act(obs) -> action`` per skill (label order).

    Returns (NumPy): ``obs`` [N, d_s], ``action`` [N, d_a], ``label`` [N] (the expert's
    skill), ``returns`` [S, E, S] (episode e of expert k under skill j's reward).
    """
    env = Locomotion(robot, skill_names(robot)[0], terminate=False)
    obs, actions, labels, returns = [], [], [], []
    for k, act in enumerate(acts):

        @jax.jit
        def run(key, act=act):
            s0 = jax.vmap(env.reset)(jax.random.split(key, episodes))

            def step(s, _):
                a = jax.vmap(act)(s.obs)
                nxt = jax.vmap(env.step)(s, a)
                return nxt, (s.obs, a, jax.vmap(env.skill_reward_vector)(nxt))

            _, (o, a, r) = jax.lax.scan(step, s0, None, length=horizon)
            return o, a, r.sum(0)  # [T, E, d_s], [T, E, d_a], [E, S]

        o, a, r = (np.asarray(v) for v in run(jax.random.fold_in(key, k)))
        obs.append(o.reshape(-1, o.shape[-1]))
        actions.append(a.reshape(-1, a.shape[-1]))
        labels.append(np.full(len(obs[-1]), k, np.int32))
        returns.append(r)
    obs, actions, labels = np.concatenate(obs), np.concatenate(actions), np.concatenate(labels)
    perm = np.random.default_rng(int(jax.random.randint(key, (), 0, 2**31 - 1))).permutation(
        len(obs)
    )
    return {
        "obs": obs[perm].astype(np.float32),
        "action": actions[perm].astype(np.float32),
        "label": labels[perm],
        "returns": np.stack(returns),
    }


def experts_unit(cfg: LocomotionImitationConfig, exp: Experiment) -> dict:
    """The experts, one unit per skill (kept in ``cfg.demo_cache`` when set)."""
    log = lambda m: print(f"[{exp.label}] {m}", flush=True)
    return {
        s: shared_unit(
            cfg,
            exp,
            cfg.expert_key(s),
            lambda s=s: train_expert(cfg.expert, cfg.robot, s, log),
            name=f"expert {cfg.robot} {s} (brax PPO)",
            describe=lambda r: (
                f"best evaluation return {float(np.asarray(r['best_return'])):.1f} at "
                f"{int(np.asarray(r['best_step']))} steps"
            ),
        )
        for s in cfg.skills
    }


def demos_unit(cfg: LocomotionImitationConfig, exp: Experiment, experts: dict) -> dict:
    """The demonstrations, made once (and kept in ``cfg.demo_cache`` when set)."""

    def make():
        acts = [expert_policy(cfg.expert, cfg.robot, experts[s]["params"]) for s in cfg.skills]
        out = demonstrations(
            cfg.robot,
            acts,
            int(cfg.expert.episodes_per_skill),
            int(cfg.horizon),
            jax.random.PRNGKey(777),
        )
        own = np.diagonal(np.asarray(out["returns"]).mean(1))
        if np.any(own <= 0):  # the return matrix divides by them: stop before the learners
            raise ValueError(
                f"the experts' mean returns on their own skills are {own.round(2).tolist()} "
                f"({', '.join(cfg.skills)}); each must be > 0 to normalise the return "
                "matrix: train the experts longer (`expert.timesteps`)."
            )
        return out

    def describe(r):
        ret = np.asarray(r["returns"]).mean(1)
        diag = ", ".join(f"{s} {ret[k, k]:.1f}" for k, s in enumerate(cfg.skills))
        return f"{len(r['obs'])} pairs; expert returns on their own skill: {diag}"

    return shared_unit(
        cfg, exp, cfg.demos_key(), make, name=f"demonstrations ({cfg.robot})", describe=describe
    )


# -- training and evaluation ---------------------------------------------------------------


def _intention_env(cfg: LocomotionImitationConfig) -> IntentionWrapper:
    base = Locomotion(cfg.robot, cfg.skills[0], terminate=False)
    return IntentionWrapper(base, "categorical", len(cfg.skills))


def run_unit(
    cfg: LocomotionImitationConfig, seed: int, run: str, exp: Experiment, demos: dict
) -> dict:
    """Trains one (seed, run) and evaluates it (arrays only, so it checkpoints)."""
    lcfg = cfg.run_config(run)
    env = _intention_env(cfg)
    K = len(cfg.skills)
    ix, iz = _VEL_INDEX[cfg.robot]
    demos = Demonstrations(
        jnp.asarray(demos["obs"]), jnp.asarray(demos["action"]), jnp.asarray(demos["label"])
    )
    learner, model = gail_learner(env, lcfg, demos, int(cfg.horizon), holdout_seed=seed)

    @jax.jit
    def step(state, key):
        batch = learner.collect(state, key)
        state, metrics = learner.update(state, batch, key)
        # per intention: the episodes' mean forward and vertical speed of the root
        onehot = batch.code[:, 0]  # [B, K]
        count = jnp.maximum(onehot.sum(0), 1.0)
        vx = batch.next_obs[..., ix].mean(1) @ onehot / count
        vz = jnp.abs(batch.next_obs[..., iz]).mean(1) @ onehot / count
        return state, {**metrics, "speed_x": vx, "speed_z_abs": vz}

    def describe(it, rec):
        vx = np.round(np.asarray(rec["speed_x"]), 2).tolist()
        return (
            f"D acc {float(rec['d_acc']):.2f}, pred loss {float(rec['pred_loss']):.3f}, "
            f"v_x per intention {vx}"
        )

    state, hist = exp.train(
        unit_key(f"train_{cfg.robot}_{run}_s{seed}", lcfg, cfg.horizon, cfg.demos_key()),
        step,
        learner.init(jax.random.PRNGKey(seed)),
        jax.random.PRNGKey(10_000 + seed),
        int(cfg.iterations),
        check=finite_check(run, seed),
        describe=describe,
        checkpoint_every=int(cfg.checkpoint_every),
    )
    if state is None:
        raise RuntimeError(f"{run} seed {seed}: the folder holds a longer run; use a new folder.")
    ev = evaluate(env, model, state, cfg, K, jax.random.PRNGKey(20_000 + seed))
    ev["purity"] = np.asarray(segmentation_purity(model, state, demos))
    return {"history": hist, **ev}


def evaluate(env: IntentionWrapper, model, state, cfg, K: int, key: jax.Array) -> dict:
    """Test episodes of every intention value with the mean action, the same resets for
    each.

    Returns (NumPy): ``returns`` [K, E, S] (episode e of intention k under skill j's
    reward), ``x_path`` and ``z_path`` [K, P, T + 1] (torso x and height of the first
    P episodes).
    """
    E, P, T = int(cfg.eval.episodes), int(cfg.eval.plot_episodes), int(cfg.horizon)
    keys = jax.random.split(key, E)
    base = env.env

    @jax.jit
    def run_code(k):
        def episode(rng):
            s0 = env.reset_code(rng, env.encode(k))

            def step(s, _):
                a, _ = model.policy(state, s.obs, rng, deterministic=True)
                nxt = env.step(s, a)
                m = nxt.metrics
                return nxt, (base.skill_reward_vector(nxt), m["torso_x"], m["torso_height"])

            _, (r, x, z) = jax.lax.scan(step, s0, None, length=T)
            x = jnp.concatenate([s0.metrics["torso_x"][None], x])
            z = jnp.concatenate([s0.metrics["torso_height"][None], z])
            return r.sum(0), x, z

        return jax.vmap(episode)(keys)

    out = [run_code(k) for k in range(K)]
    return {
        "returns": np.stack([np.asarray(o[0]) for o in out]),
        "x_path": np.stack([np.asarray(o[1])[:P] for o in out]),
        "z_path": np.stack([np.asarray(o[2])[:P] for o in out]),
    }


# -- scoring -------------------------------------------------------------------------------


def normalized_matrix(returns: np.ndarray, expert_returns: np.ndarray) -> np.ndarray:
    """Spec E4's matrix: ``returns`` [K, E, S] (or [K, S] means) divided column-wise by
    the experts' mean returns on their own skill, from ``expert_returns`` [S, E', S]
    -> [K, S]."""
    r = np.asarray(returns, np.float64)
    if r.ndim == 3:
        r = r.mean(1)
    ref = np.diagonal(np.asarray(expert_returns, np.float64).mean(1))  # [S]
    if np.any(ref <= 0):
        raise ValueError(
            f"`expert_returns`: every expert's return on its own skill must be > 0 to "
            f"normalise; got {ref.tolist()}."
        )
    return r / ref[None, :]


def assignment(matrix: np.ndarray) -> np.ndarray:
    """The one-to-one intention → skill map with the largest sum of ``matrix`` [K, S]
    entries -> [K] skill index per intention (K ≤ S)."""
    from scipy.optimize import linear_sum_assignment

    rows, cols = linear_sum_assignment(np.asarray(matrix), maximize=True)
    out = np.empty(matrix.shape[0], np.int64)
    out[rows] = cols
    return out


def summarize(cfg: LocomotionImitationConfig, results: dict, demos: dict) -> dict:
    """Per run and seed: the normalised matrix, its assignment, each row's best skill,
    E6 purity and the E8 signals."""
    out = {}
    for (seed, run), res in results.items():
        m = normalized_matrix(res["returns"], demos["returns"])
        assign = assignment(m)
        hist = res["history"]
        out[f"{run}/s{seed}"] = {
            "matrix": m.tolist(),
            "returns": np.asarray(res["returns"]).mean(1).tolist(),
            "assignment": [cfg.skills[j] for j in assign],
            "assigned_entries": [float(m[k, j]) for k, j in enumerate(assign)],
            "best_skill": [cfg.skills[j] for j in m.argmax(1)],
            "purity": float(np.asarray(res["purity"])),
            **e8_signals(hist, math.log(len(cfg.skills))),
        }
    return out


def expert_summary(cfg: LocomotionImitationConfig, experts: dict, demos: dict) -> dict:
    """Each expert's PPO curve, and the experts' own normalised matrix (row k: expert k;
    the diagonal is 1; the off-diagonal shows how distinct the skills' rewards are)."""
    ret = np.asarray(demos["returns"])
    return {
        "matrix": normalized_matrix(ret, ret).tolist(),
        "returns": ret.mean(1).tolist(),
        "pairs": int(len(demos["obs"])),
        "ppo": {
            s: {
                "steps": np.asarray(experts[s]["steps"]).tolist(),
                "eval_return": np.asarray(experts[s]["eval_return"]).tolist(),
                "best_step": int(np.asarray(experts[s]["best_step"])),
            }
            for s in cfg.skills
        },
    }


def checks(cfg: LocomotionImitationConfig, summary: dict) -> dict:
    """The spec's gates (§11: E4 walker or E5 humanoid, E6, E8) on the runs present."""
    rows = lambda run: [summary[f"{run}/s{s}"] for s in cfg.seeds if f"{run}/s{s}" in summary]
    out = {}
    tag = "E4" if cfg.robot == "walker2d" else "E5"
    if "info" in cfg.runs:
        info = rows("info")
        if cfg.robot == "walker2d":
            per = [min(r["assigned_entries"]) >= 0.8 for r in info]
            out["E4_one_to_one_entries_08"] = {"per_seed": per, "pass": bool(per and all(per))}
        else:

            def e5(r):
                entry = dict(zip(r["assignment"], r["assigned_entries"], strict=True))
                back = r["assignment"].index("backward")
                return bool(
                    entry["forward"] >= 0.7
                    and entry["balance"] >= 0.7
                    and entry["backward"] < min(entry["forward"], entry["balance"])
                    and r["best_skill"][back] == "backward"
                )

            per = [e5(r) for r in info]
            out["E5_forward_balance_07_backward_best"] = {
                "per_seed": per,
                "pass": bool(per and all(per)),
            }
        per = [r["purity"] >= _PURITY[cfg.robot] for r in info]
        out[f"E6_purity_{_PURITY[cfg.robot]}"] = {"per_seed": per, "pass": bool(per and all(per))}
        per = [r["pred_loss_end"] < 0.5 * r["log_k"] for r in info]
        out["E8_pred_loss_below_half_logK"] = {"per_seed": per, "pass": bool(per and all(per))}
    if "gail" in cfg.runs:
        gail = rows("gail")
        per = [len(set(r["best_skill"])) == 1 for r in gail]
        out[f"{tag}_gail_one_skill"] = {"per_seed": per, "pass": bool(sum(per) > len(per) / 2)}
        per = [r["pred_loss_end"] > 0.8 * r["log_k"] for r in gail]
        out["E8_gail_pred_loss_near_logK"] = {"per_seed": per, "pass": bool(per and all(per))}
    every = [r for run in cfg.runs for r in rows(run)]
    if every:
        per = [r["d_acc_below_095"] >= 0.5 for r in every]
        out["E8_d_acc_below_095_most_of_training"] = {"per_run": per, "pass": bool(all(per))}
    return out


def table(cfg: LocomotionImitationConfig, summary: dict, experts: dict | None = None) -> str:
    cols = "normalised return, rows = intentions (" + " ".join(cfg.skills) + ")"
    head = (
        f"{'run/seed':<12} {cols:<58} {'assignment':<28} {'purity':>6} {'pred loss':>9} "
        f"{'D acc':>6}"
    )
    lines = [head]
    if experts is not None:
        m = np.asarray(experts["matrix"])
        lines.append(
            f"{'experts':<12} " + " | ".join(" ".join(f"{v:5.2f}" for v in row) for row in m)
        )
    for name, r in summary.items():
        m = " | ".join(" ".join(f"{v:5.2f}" for v in row) for row in r["matrix"])
        lines.append(
            f"{name:<12} {m:<58} {' '.join(r['assignment']):<28} {r['purity']:>6.2f} "
            f"{r['pred_loss_end']:>9.3f} {r['d_acc_end']:>6.2f}"
        )
    return "\n".join(lines)


def choices(cfg: LocomotionImitationConfig) -> dict:
    """The spec's open choices as this run makes them (written into results.json)."""
    return {
        "generator_update": generator_update_choice(cfg.learner),
        "policy": policy_choice(cfg.learner),
        "learner": learner_choice(cfg.learner),
        "experts": (
            "brax PPO per skill on brax's env"
            + (" with its early termination" if cfg.expert.terminate else " at a fixed horizon")
            + f", {int(cfg.expert.timesteps)} steps; the best evaluation's parameters"
        ),
        "demonstrations": (
            f"{int(cfg.expert.episodes_per_skill)} fixed-horizon episodes per skill, mean "
            "actions, all kept"
        ),
        "horizon": int(cfg.horizon),
        "intention": "categorical, drawn per episode and held fixed",
        "normalisation": "return under the skill's reward / that expert's mean return",
        "assignment": "Hungarian (maximum sum of normalised entries)",
        "reward_form": cfg.learner.reward_form,
        "lambda_i": float(cfg.learner.lambda_i),
    }


def plot_all(outdir: str, cfg: LocomotionImitationConfig, results: dict, summary, experts):
    """``<robot>_returns.png`` (the normalised matrices: experts and each run, Fig. 7.5's
    content as numbers), ``<robot>_paths.png`` (root x and torso height over time per
    intention) and ``<robot>_diagnostics.png`` (predictor loss and held-out D accuracy).
    Returns the file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    items = sorted(results.items())
    S = len(cfg.skills)
    mats = [("experts (rows: expert)", np.asarray(experts["matrix"]))] + [
        (f"{run} s{seed}", np.asarray(summary[f"{run}/s{seed}"]["matrix"]))
        for (seed, run), _ in items
    ]
    fig, axes = plt.subplots(1, len(mats), figsize=(3.2 * len(mats), 3.2), squeeze=False)
    for ax, (title, m) in zip(axes[0], mats, strict=True):
        ax.imshow(m, vmin=0, vmax=1.2, cmap="viridis")
        for (i, j), v in np.ndenumerate(m):
            ax.text(j, i, f"{v:.2f}", ha="center", va="center", color="w", fontsize=8)
        ax.set_xticks(range(S), cfg.skills, fontsize=7)
        ax.set_yticks(range(m.shape[0]), [str(i) for i in range(m.shape[0])], fontsize=7)
        ax.set_title(title, fontsize=8)
        ax.set_xlabel("skill reward", fontsize=7)
    axes[0, 0].set_ylabel("intention", fontsize=7)
    fig.tight_layout()
    names = [f"{cfg.robot}_returns.png", f"{cfg.robot}_paths.png", f"{cfg.robot}_diagnostics.png"]
    fig.savefig(os.path.join(outdir, names[0]), dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(len(items), 2, figsize=(9, 2.8 * len(items)), squeeze=False)
    for row, ((seed, run), res) in enumerate(items):
        x, z = np.asarray(res["x_path"]), np.asarray(res["z_path"])
        for k in range(x.shape[0]):
            c = f"C{k}"
            for p in range(x.shape[1]):
                axes[row, 0].plot(
                    x[k, p] - x[k, p, 0], color=c, lw=1, label=f"i={k}" if p == 0 else None
                )
                axes[row, 1].plot(z[k, p], color=c, lw=1)
        axes[row, 0].set_title(f"{run} s{seed}: root x − x₀ (m)", fontsize=8)
        axes[row, 1].set_title(f"{run} s{seed}: torso height (m)", fontsize=8)
        axes[row, 0].legend(fontsize=7)
        for ax in axes[row]:
            ax.set_xlabel("step", fontsize=7)
    fig.tight_layout()
    fig.savefig(os.path.join(outdir, names[1]), dpi=110)
    plt.close(fig)

    plot_diagnostics(os.path.join(outdir, names[2]), items, math.log(S))
    return names
