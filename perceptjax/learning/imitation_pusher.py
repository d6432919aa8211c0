"""The gripper-pusher experiment of chapter 7 (spec §7 E7, with the E6 / E8 diagnostics),
as resumable units.

Task: :class:`perceptjax.envs.grasp_pusher.GraspPusher`. Demonstrations are separate for the
two skills (spec §7): grasps from random initial states and pushes that start with the
block already in the closed gripper, each by the scripted expert
(:func:`~perceptjax.envs.grasp_pusher.expert_action`), successful episodes only. The
learner (:func:`perceptjax.learning.gail.gail_learner`, K = 2 categorical) trains on the
``train_mode`` resets (default ``mixed``: half of the episodes start with the block in the
hand, so both skills' start states occur).

Runs (per seed): ``e7_info`` (intention cost, λ_I = ``learner.lambda_i``) and ``e7_gail``
(λ_I = 0).

Evaluation, per intention value with the policy's mean action, on the same ``episodes``
random starts of each kind:

- ``grasp_rate`` [K]: share of grasp-start episodes that end holding the block;
- ``push_rate`` [K]: share of push-start episodes that end with the block within
  ``goal_radius`` of the goal;
- the grasp intention ĝ is the one with the highest grasp rate; ``switch_rate``: from grasp
  starts, ĝ for ``switch_step`` steps then the other intention (the manual switch of Fig.
  7.6): the share of the grasped episodes (held at the switch) whose block ends in the goal
  region.
"""

import math
import os
from dataclasses import dataclass, field, replace

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import Count, NonNegInt, Positive
from perceptjax.envs.grasp_pusher import MODES, GraspPusher, expert_action
from perceptjax.envs.intention import IntentionWrapper
from perceptjax.io.experiment import Experiment, unit_key
from perceptjax.learning.gail import Demonstrations, GailConfig, gail_learner
from perceptjax.learning.imitation_plots import plot_diagnostics
from perceptjax.learning.imitation_study import (
    e8_signals,
    finite_check,
    segmentation_purity,
    shared_unit,
)

__all__ = [
    "RUNS",
    "PusherEvalConfig",
    "PusherImitationConfig",
    "checks",
    "demonstrations",
    "evaluate",
    "run_unit",
    "summarize",
    "table",
]

RUNS = {"e7_info": True, "e7_gail": False}  # name -> with the intention cost
# Version of the env and scripted experts, part of the demonstrations' cache key: bump it
# when ``grasp_pusher``'s model or ``expert_action`` change.
DEMOS_VERSION = 1


@dataclass(frozen=True)
class PusherEvalConfig:
    """Attributes:
    episodes: test starts of each kind per intention (spec: 100).
    goal_radius: "block in the goal region" (m).
    switch_step: step of the manual intention switch in the grasp-then-push test.
    plot_episodes: starts drawn in the trajectory figure.
    """

    episodes: Count = 100
    goal_radius: Positive = 0.05
    switch_step: Count = 50
    plot_episodes: Count = 6


@dataclass(frozen=True)
class PusherImitationConfig:
    """The gripper-pusher study.

    Attributes:
      seeds: one run of every entry of ``runs`` per seed.
      runs: names of :data:`RUNS`.
      horizon: episode length (0.05-s steps; spec: 100).
      iterations: training iterations per run.
      train_mode: the learner's resets (:data:`perceptjax.envs.grasp_pusher.MODES`).
      learner: :class:`GailConfig` (``intention``, ``num_intentions``, ``iterations`` and,
        in the GAIL run, ``lambda_i`` are set per run).
      episodes_per_skill: scripted demonstrations per skill (spec: 100).
      eval: :class:`PusherEvalConfig`.
      checkpoint_every: iterations between saves of the learner state.
      demo_cache: folder where the demonstrations are also stored and reused ("": none).
    """

    seeds: tuple[NonNegInt, ...] = (0,)
    runs: tuple[str, ...] = ("e7_info", "e7_gail")
    horizon: Count = 100
    iterations: Count = 100
    train_mode: str = "mixed"
    learner: GailConfig = field(default_factory=GailConfig)
    episodes_per_skill: Count = 100
    eval: PusherEvalConfig = field(default_factory=PusherEvalConfig)
    checkpoint_every: Count = 25
    demo_cache: str = ""
    compilation_cache: bool = True
    progress: bool = True

    def validate(self) -> None:
        unknown = [r for r in self.runs if r not in RUNS]
        if unknown:
            raise ValueError(f"`runs`: unknown {unknown}, expected a subset of {list(RUNS)}.")
        if not self.seeds:
            raise ValueError("`seeds` must name at least one seed.")
        if not self.runs:
            raise ValueError(f"`runs` must name at least one of {list(RUNS)}.")
        if int(self.eval.plot_episodes) > int(self.eval.episodes):
            raise ValueError(
                f"`eval.plot_episodes` ({self.eval.plot_episodes}) must be at most "
                f"`eval.episodes` ({self.eval.episodes})."
            )
        if self.train_mode not in MODES:
            raise ValueError(f"`train_mode` must be one of {MODES}; got {self.train_mode!r}.")
        if not 0 < int(self.eval.switch_step) < int(self.horizon):
            raise ValueError(
                f"`eval.switch_step` must lie in (0, horizon = {self.horizon}); "
                f"got {self.eval.switch_step}."
            )
        for r in self.runs:
            self.run_config(r).validate()

    def demos_key(self) -> str:
        """Settings key of the demonstrations (unit and cache name)."""
        return unit_key(
            "pusher_demos",
            DEMOS_VERSION,
            self.episodes_per_skill,
            self.horizon,
            self.eval.goal_radius,
        )

    def run_config(self, run: str) -> GailConfig:
        return replace(
            self.learner,
            intention="categorical",
            num_intentions=2,
            lambda_i=float(self.learner.lambda_i) if RUNS[run] else 0.0,
            iterations=int(self.iterations),
        )


# -- demonstrations ----------------------------------------------------------------------


def demonstrations(episodes: int, horizon: int, key: jax.Array, radius: float = 0.05):
    """Scripted grasp demonstrations (label 0, from grasp starts, kept where the block is
    held at the end) and push demonstrations (label 1, from block-in-hand starts, kept where
    the block ends within ``radius`` of the goal), ``episodes`` of each, shuffled.

    Returns a dict of NumPy arrays: ``obs`` [N, 19], ``action`` [N, 5], ``label`` [N] and
    ``success`` [2, episodes] (every episode's outcome, kept or not).
    """
    obs, actions, labels, success = [], [], [], []
    for skill, mode in enumerate(("grasp", "push")):
        env = GraspPusher(mode, horizon)

        @jax.jit
        def run(k, env=env, skill=skill):
            s0 = jax.vmap(env.reset)(jax.random.split(k, episodes))

            def step(s, _):
                a = jax.vmap(lambda o: expert_action(o, skill))(s.obs)
                return jax.vmap(env.step)(s, a), (s.obs, a)

            last, (o, a) = jax.lax.scan(step, s0, None, length=horizon)
            ok = last.metrics["grasped"] > 0 if skill == 0 else last.metrics["block_goal"] < radius
            return o, a, ok

        o, a, ok = (np.asarray(v) for v in run(jax.random.fold_in(key, skill)))
        if not ok.any():
            raise RuntimeError(f"the scripted {mode} expert succeeded in no episode.")
        o, a = np.swapaxes(o, 0, 1)[ok], np.swapaxes(a, 0, 1)[ok]  # [E', T, ...]
        obs.append(o.reshape(-1, o.shape[-1]))
        actions.append(a.reshape(-1, a.shape[-1]))
        labels.append(np.full(len(obs[-1]), skill, np.int32))
        success.append(ok.astype(np.float32))
    obs, actions, labels = np.concatenate(obs), np.concatenate(actions), np.concatenate(labels)
    perm = np.random.default_rng(int(jax.random.randint(key, (), 0, 2**31 - 1))).permutation(
        len(obs)
    )
    return {
        "obs": obs[perm],
        "action": actions[perm],
        "label": labels[perm],
        "success": np.stack(success),
    }


def demos_unit(cfg: PusherImitationConfig, exp: Experiment) -> dict:
    """The demonstrations, made once (and kept in ``cfg.demo_cache`` when set)."""
    key = cfg.demos_key()
    make = lambda: demonstrations(
        int(cfg.episodes_per_skill),
        int(cfg.horizon),
        jax.random.PRNGKey(4321),
        float(cfg.eval.goal_radius),
    )
    describe = lambda r: (
        f"{len(r['obs'])} pairs; expert grasp {np.mean(r['success'][0]):.0%}, "
        f"push {np.mean(r['success'][1]):.0%}"
    )
    name = "demonstrations (scripted grasp and push)"
    return shared_unit(cfg, exp, key, make, name=name, describe=describe)


# -- training and evaluation ---------------------------------------------------------------


def run_unit(cfg: PusherImitationConfig, seed: int, run: str, exp: Experiment, demos) -> dict:
    """Trains one (seed, run) and evaluates it (arrays only, so it checkpoints)."""
    lcfg = cfg.run_config(run)
    env = IntentionWrapper(GraspPusher(cfg.train_mode, int(cfg.horizon)), "categorical", 2)
    demos = Demonstrations(
        jnp.asarray(demos["obs"]), jnp.asarray(demos["action"]), jnp.asarray(demos["label"])
    )
    learner, model = gail_learner(env, lcfg, demos, int(cfg.horizon), holdout_seed=seed)

    @jax.jit
    def step(state, key):
        batch = learner.collect(state, key)
        state, metrics = learner.update(state, batch, key)
        # per intention: share of the episodes that start with the block out of the hand
        # (grasp starts) and end holding it
        grasped = GraspPusher.grasped(batch.next_obs[:, -1, :19])
        free = GraspPusher.grasped(batch.obs[:, 0, :19]) == 0
        first = jnp.argmax(batch.code[:, 0], -1)
        per = jnp.stack(
            [
                jnp.sum(grasped * free * (first == k))
                / jnp.maximum(jnp.sum(free * (first == k)), 1)
                for k in range(2)
            ]
        )
        return state, {**metrics, "grasp_share": per}

    def describe(it, rec):
        return (
            f"D acc {float(rec['d_acc']):.2f}, pred loss {float(rec['pred_loss']):.3f}, "
            f"grasped {np.round(np.asarray(rec['grasp_share']), 2).tolist()}"
        )

    state, hist = exp.train(
        unit_key(f"train_{run}_s{seed}", lcfg, cfg.horizon, cfg.train_mode, cfg.demos_key()),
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
    ev = evaluate(env, model, state, cfg, jax.random.PRNGKey(20_000 + seed))
    ev["purity"] = np.asarray(segmentation_purity(model, state, demos))
    return {"history": hist, **ev}


def evaluate(env: IntentionWrapper, model, state, cfg: PusherImitationConfig, key) -> dict:
    """Test episodes per intention (see the module docstring). Returns NumPy arrays:
    ``grasp_rate`` [K], ``push_rate`` [K], ``grasp_intention`` (int), ``switch_rate``
    (float), ``switch_grasped`` (share held at the switch), ``paths`` [K, P, T + 1, 4]
    (grasp point xy and block xy from P grasp starts) and ``goals`` [P, 2]."""
    ev, T = cfg.eval, int(cfg.horizon)
    E, P, S = int(ev.episodes), int(ev.plot_episodes), int(ev.switch_step)
    grasp_env, push_env = GraspPusher("grasp", T), GraspPusher("push", T)
    k_g, k_p = jax.random.split(key)
    g_keys, p_keys = jax.random.split(k_g, E), jax.random.split(k_p, E)
    eye = jnp.eye(2)

    def episode(k, reset, codes):
        """``codes`` [T, 2]: the intention code at every step (a switch changes it)."""
        s0 = env.reset_code(k, codes[0], reset)

        def step(s, code):
            s = s.replace(
                obs=s.obs.at[-2:].set(code.astype(s.obs.dtype)),
                info={**s.info, "intention": code.astype(s.obs.dtype)},
            )
            a, _ = model.policy(state, s.obs, k, deterministic=True)
            nxt = env.step(s, a)
            return nxt, nxt.obs[:19]

        last, obs = jax.lax.scan(step, s0, codes)
        path = jnp.concatenate([s0.obs[None, 10:14], obs[:, 10:14]])
        return obs, path, last.obs[:19]

    @jax.jit
    def fixed(code):
        codes = jnp.broadcast_to(code, (T, 2))
        _, paths, g_last = jax.vmap(lambda k: episode(k, grasp_env.reset, codes))(g_keys)
        _, _, p_last = jax.vmap(lambda k: episode(k, push_env.reset, codes))(p_keys)
        grasped = GraspPusher.grasped(g_last)
        pushed = jnp.linalg.norm(p_last[:, 12:14] - p_last[:, 17:19], axis=-1) < ev.goal_radius
        return jnp.mean(grasped), jnp.mean(pushed), paths[:P]

    out = [fixed(eye[k]) for k in range(2)]
    grasp_rate = np.array([float(o[0]) for o in out])
    push_rate = np.array([float(o[1]) for o in out])
    g = int(np.argmax(grasp_rate))

    @jax.jit
    def switched():
        codes = jnp.where((jnp.arange(T) < S)[:, None], eye[g], eye[1 - g])
        obs, _, last = jax.vmap(lambda k: episode(k, grasp_env.reset, codes))(g_keys)
        held = GraspPusher.grasped(obs[:, S - 1])
        home = jnp.linalg.norm(last[:, 12:14] - last[:, 17:19], axis=-1) < ev.goal_radius
        return jnp.mean(held), jnp.sum(home * held) / jnp.maximum(jnp.sum(held), 1)

    held, switch_rate = (float(v) for v in switched())
    goals = jax.vmap(lambda k: grasp_env.reset(k).info["goal"])(g_keys[:P])
    return {
        "grasp_rate": grasp_rate,
        "push_rate": push_rate,
        "grasp_intention": np.asarray(g),
        "switch_grasped": np.asarray(held),
        "switch_rate": np.asarray(switch_rate),
        "paths": np.stack([np.asarray(o[2]) for o in out]),
        "goals": np.asarray(goals),
    }


# -- summary -------------------------------------------------------------------------------


def summarize(cfg: PusherImitationConfig, results: dict) -> dict:
    """Per run and seed: the intention × skill rates, the switch test, E6 purity, E8 signals."""
    out = {}
    for (seed, run), res in results.items():
        hist = res["history"]
        out[f"{run}/s{seed}"] = {
            "grasp_rate": np.asarray(res["grasp_rate"]).tolist(),
            "push_rate": np.asarray(res["push_rate"]).tolist(),
            "grasp_intention": int(np.asarray(res["grasp_intention"])),
            "switch_grasped": float(np.asarray(res["switch_grasped"])),
            "switch_rate": float(np.asarray(res["switch_rate"])),
            "purity": float(np.asarray(res["purity"])),
            **e8_signals(hist, math.log(2.0)),
        }
    return out


def checks(cfg: PusherImitationConfig, summary: dict) -> dict:
    """E7's gates (spec §11) and the E8 diagnostics on the runs present."""
    rows = lambda run: [summary[f"{run}/s{s}"] for s in cfg.seeds if f"{run}/s{s}" in summary]
    out = {}
    if "e7_info" in cfg.runs:
        per = [max(r["grasp_rate"]) >= 0.7 for r in rows("e7_info")]
        out["E7_grasp_intention_grasps_70"] = {"per_seed": per, "pass": bool(per and all(per))}
        per = [r["switch_rate"] >= 0.6 for r in rows("e7_info")]
        out["E7_switch_then_push_60"] = {"per_seed": per, "pass": bool(per and all(per))}
        per = [r["pred_loss_end"] < 0.5 * r["log_k"] for r in rows("e7_info")]
        out["E8_pred_loss_below_half_logK"] = {"per_seed": per, "pass": bool(per and all(per))}
    if "e7_gail" in cfg.runs:
        per = [r["pred_loss_end"] > 0.8 * r["log_k"] for r in rows("e7_gail")]
        out["E8_gail_pred_loss_near_logK"] = {"per_seed": per, "pass": bool(per and all(per))}
    every = [r for run in cfg.runs for r in rows(run)]
    if every:
        per = [r["d_acc_below_095"] >= 0.5 for r in every]
        out["E8_d_acc_below_095_most_of_training"] = {"per_run": per, "pass": bool(all(per))}
    return out


def table(summary: dict) -> str:
    head = (
        f"{'run/seed':<14} {'grasp (i0 i1)':<15} {'push (i0 i1)':<15} {'switch':>7} "
        f"{'purity':>7} {'pred loss':>9} {'D acc':>6}"
    )
    lines = [head]
    for name, r in summary.items():
        g = " ".join(f"{v:.2f}" for v in r["grasp_rate"])
        p = " ".join(f"{v:.2f}" for v in r["push_rate"])
        lines.append(
            f"{name:<14} {g:<15} {p:<15} {r['switch_rate']:>7.2f} {r['purity']:>7.2f} "
            f"{r['pred_loss_end']:>9.3f} {r['d_acc_end']:>6.2f}"
        )
    return "\n".join(lines)


def plot_all(outdir: str, cfg: PusherImitationConfig, results: dict) -> list[str]:
    """``pusher_intentions.png`` (grasp-point and block paths per intention from the same
    starts, one row per run and seed) and ``pusher_diagnostics.png`` (predictor loss and
    held-out D accuracy over training). Returns the file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    items = sorted(results.items())
    fig, axes = plt.subplots(len(items), 2, figsize=(8, 4 * len(items)), squeeze=False)
    for row, ((seed, run), res) in enumerate(items):
        paths, goals = np.asarray(res["paths"]), np.asarray(res["goals"])
        for k in range(2):
            ax = axes[row, k]
            for p in range(paths.shape[1]):
                (line,) = ax.plot(paths[k, p, :, 0], paths[k, p, :, 1], lw=1)
                ax.plot(paths[k, p, :, 2], paths[k, p, :, 3], "--", color=line.get_color(), lw=1)
                ax.plot(*goals[p], "x", color=line.get_color())
            ax.set_title(
                f"{run} s{seed}, intention {k}: grasp {float(res['grasp_rate'][k]):.2f}, "
                f"push {float(res['push_rate'][k]):.2f}",
                fontsize=8,
            )
            ax.set_aspect("equal")
            ax.set_xlabel("x (m); solid: grasp point, dashed: block, x: goal", fontsize=7)
    fig.tight_layout()
    names = ["pusher_intentions.png", "pusher_diagnostics.png"]
    fig.savefig(os.path.join(outdir, names[0]), dpi=110)
    plt.close(fig)
    plot_diagnostics(os.path.join(outdir, names[1]), items, math.log(2.0))
    return names
