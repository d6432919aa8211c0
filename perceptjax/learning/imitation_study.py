"""The reacher experiments of chapter 7 (spec §7, §8, §11 E1–E3, E6, E8), as resumable units.

Runs (each per seed; :data:`RUNS` maps a name to its task and learner settings):

- ``e1_info`` / ``e1_gail``: 2 targets, categorical intention (K = 2), with the intention
  cost (λ_I = 1) and plain GAIL (λ_I = 0);
- ``e2_cat`` / ``e2_cont`` / ``e2_gail``: 4 targets; categorical (K = 4) and continuous
  intentions with the cost, categorical GAIL;
- ``e3_one``: 1 target, categorical K = 2, a quarter of the expert pairs kept: two
  distinguishable paths to the same target.
- ``e1_single`` / ``e1_single_1``: E1's 2-target task with skill 0's (skill 1's)
  demonstrations only (plain GAIL), a reference: the precision one skill reaches on the
  same env with the same learner (both intentions should end at target 0 (1)).
- ``e1_info_labelstart`` / ``e1_gail_labelstart``: a fixed-point test of E1. Each starts
  from the labelled diagnostic (conditional GAIL: D_w(s, a, i) sees the hidden skill
  labels, λ_I = 0; config ``imitation_e1_oracle``) after ``label_start_iterations``
  iterations, where intention i goes to target i, and goes on for ``iterations`` with the
  method (D_w(s, a) without labels; with and without the intention cost). π, V, the
  observation normaliser and p_ψ carry over; D_w starts afresh, and with it the
  iteration counter, so the instance noise starts again at σ₀ and anneals over the
  method's ``iterations``. The starting point is evaluated on the same test episodes
  (``start``). The labelled run is trained in the run folder unless
  ``label_start_from`` names a folder that holds it. Whether the map i → target i survives
  tells a solution the method's objective keeps from one its optimisation does not find.

The units: the expert (trained once, shared by every run and seed), the demonstrations of
each task (once per task), and each (seed, run)'s training (checkpointed every
``checkpoint_every`` iterations) plus its evaluation: 100 test episodes per intention
value with the policy's mean action (spec §10 item 12), random arm starts and targets, the
same episodes for every intention value.
"""

import math
import os
from dataclasses import dataclass, field, replace

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import Count, NonNegInt, Positive
from perceptjax.envs.intention import IntentionWrapper
from perceptjax.envs.multi_reacher import MultiReacher
from perceptjax.io.experiment import Experiment, unit_key
from perceptjax.learning.gail import (
    Demonstrations,
    GailConfig,
    gail_learner,
    generator_update_choice,
    learner_choice,
    policy_choice,
)
from perceptjax.learning.imitation_experts import (
    ExpertConfig,
    demonstrations,
    expert_policy,
    train_expert,
)

__all__ = [
    "LABEL_START",
    "RUNS",
    "SINGLE_SKILL",
    "UNGATED",
    "EvalConfig",
    "ImitationStudyConfig",
    "carry_over",
    "checks",
    "choices",
    "copy_training_unit",
    "e8_signals",
    "evaluate",
    "expert_summary",
    "finite_check",
    "label_start_key",
    "path_classifier_accuracy",
    "run_key",
    "run_unit",
    "segmentation_purity",
    "shared_unit",
    "summarize",
    "table",
    "target_aligned",
    "train_key",
]

# name -> (targets, intention, K, λ_I > 0 (learner.lambda_i) or 0 (GAIL), demo subsample)
RUNS = {
    "e1_info": (2, "categorical", 2, 1.0, 1.0),
    "e1_gail": (2, "categorical", 2, 0.0, 1.0),
    "e2_cat": (4, "categorical", 4, 1.0, 1.0),
    "e2_cont": (4, "continuous", 1, 1.0, 1.0),
    "e2_gail": (4, "categorical", 4, 0.0, 1.0),
    "e3_one": (1, "categorical", 2, 1.0, 0.25),
    "e1_single": (2, "categorical", 2, 0.0, 1.0),
    "e1_single_1": (2, "categorical", 2, 0.0, 1.0),
    "e1_info_labelstart": (2, "categorical", 2, 1.0, 1.0),
    "e1_gail_labelstart": (2, "categorical", 2, 0.0, 1.0),
}
# runs that learn from one skill's demonstrations only (the pairs of that label)
SINGLE_SKILL = {"e1_single": 0, "e1_single_1": 1}
# runs that start from the labelled diagnostic's state (see the module docstring)
LABEL_START = ("e1_info_labelstart", "e1_gail_labelstart")
# out of the spec's gates: the one-skill reference and the fixed-point tests
UNGATED = (*SINGLE_SKILL, *LABEL_START)


@dataclass(frozen=True)
class EvalConfig:
    """Evaluation sizes and the spec's thresholds.

    Attributes:
      episodes: test episodes per intention value (spec: 100).
      success_radius: "ends at a target" (spec: 2 cm).
      continuous_values: intention values −1 … 1 for a continuous latent (spec: 11).
      plot_episodes: arm starts per intention in the trajectory figure (fixed targets).
    """

    episodes: Count = 100
    success_radius: Positive = 0.02
    continuous_values: Count = 11
    plot_episodes: Count = 6


@dataclass(frozen=True)
class ImitationStudyConfig:
    """The reacher study.

    Attributes:
      seeds: one run of every entry of ``runs`` per seed.
      runs: names of :data:`RUNS`.
      horizon: episode length (0.02-s steps; spec choice: 50).
      iterations: training iterations per run (spec: 3000).
      learner: :class:`GailConfig` (``intention``, ``num_intentions`` and ``iterations``
        are set per run; ``lambda_i`` is the intention runs' λ_I, 0 in the GAIL runs).
      expert: :class:`ExpertConfig` (``subsample`` is set per run).
      eval: :class:`EvalConfig`.
      checkpoint_every: iterations between saves of the learner state.
      label_start_iterations: iterations of the labelled diagnostic that the
        ``*_labelstart`` runs start from (its training unit is the one
        ``imitation_e1_oracle`` trains at that many iterations, shared in one folder).
      label_start_from: a run folder (``~`` expanded) whose checkpoints hold that
        labelled unit, e.g. an ``imitation_e1_oracle`` run with the same settings; it is
        copied into this run's checkpoints instead of being trained again (empty: train
        it here, or restore it from this folder).
      demo_cache: folder (``~`` expanded) where the expert and the demonstrations are also
        stored, keyed by their settings, and reused by later runs in other folders; empty:
        only the run folder.
    """

    seeds: tuple[NonNegInt, ...] = (0,)
    runs: tuple[str, ...] = ("e1_info", "e1_gail")
    horizon: Count = 50
    iterations: Count = 300
    learner: GailConfig = field(default_factory=GailConfig)
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint_every: Count = 25
    label_start_iterations: Count = 1000
    label_start_from: str = ""
    demo_cache: str = ""
    compilation_cache: bool = True
    progress: bool = True

    def validate(self) -> None:
        unknown = [r for r in self.runs if r not in RUNS]
        if unknown:
            raise ValueError(f"`runs`: unknown {unknown}, expected a subset of {list(RUNS)}.")
        if not self.seeds:
            raise ValueError("`seeds` must name at least one seed.")
        self.expert.validate()
        for r in self.runs:
            self.run_config(r).validate()
        if any(r in LABEL_START for r in self.runs):
            if self.learner.disc_conditioning != "none":
                raise ValueError(
                    "`learner.disc_conditioning` must be 'none' with the *_labelstart runs "
                    "(they start from the labelled run and go on with the method); "
                    f"got {self.learner.disc_conditioning!r}."
                )
            self.label_start_config().validate()

    def run_config(self, run: str) -> GailConfig:
        _, kind, k, lam, _ = RUNS[run]
        return replace(
            self.learner,
            intention=kind,
            num_intentions=k if kind == "categorical" else 1,
            lambda_i=float(self.learner.lambda_i) if lam > 0 else 0.0,  # GAIL runs: 0
            iterations=int(self.iterations),
        )

    def label_start_config(self) -> GailConfig:
        """The labelled diagnostic that the ``*_labelstart`` runs start from: E1's plain
        GAIL run with D_w(s, a, i) given the skill labels, ``label_start_iterations`` long
        (the same learner as ``e1_gail`` under ``imitation_e1_oracle``)."""
        return replace(
            self.run_config("e1_gail"),
            disc_conditioning="label",
            iterations=int(self.label_start_iterations),
        )

    def start_settings(self, run: str) -> tuple:
        """What a run's start adds to its checkpoint keys: nothing for a fresh start."""
        if run in LABEL_START:
            return ("label_start", self.label_start_config())
        return ()

    def task(self, run: str) -> tuple[int, float]:
        """(targets, demonstration subsample) of ``run``."""
        targets, *_, sub = RUNS[run]
        return targets, sub


# -- units -------------------------------------------------------------------------------


def shared_unit(cfg, exp: Experiment, key: str, fn, **kw):
    """``exp.unit(key, fn)``, also kept in ``cfg.demo_cache`` (an orbax store per key) so
    that a run in another folder restores it instead of recomputing it."""
    if not cfg.demo_cache:
        return exp.unit(key, fn, **kw)
    from perceptjax.io.checkpoint import ResultStore

    store = ResultStore(os.path.join(os.path.expanduser(cfg.demo_cache), key), exp.label)
    try:
        if key in store.data:
            print(f"[{exp.label}] {key}: restored from {cfg.demo_cache}", flush=True)
            cached = jax.tree.map(np.asarray, store.data[key])
            return exp.unit(key, lambda: cached, **kw)
        return store.get_or_run(key, lambda: exp.unit(key, fn, **kw))
    finally:
        store.close()


def expert_unit(cfg: ImitationStudyConfig, exp: Experiment) -> dict | None:
    """The trained PPO expert (None for the scripted one), trained once per folder."""
    if cfg.expert.kind != "ppo":
        return None
    e = replace(cfg.expert, subsample=1.0, episodes_per_skill=1)  # key: training settings
    return shared_unit(
        cfg,
        exp,
        unit_key("expert", e, cfg.horizon),
        lambda: train_expert(
            cfg.expert, int(cfg.horizon), log=lambda m: print(f"[{exp.label}] {m}", flush=True)
        ),
        name="expert (PPO, single target)",
        describe=lambda r: (
            f"best evaluation's final distance {float(np.asarray(r['best_final_distance'])):.4f}"
            f" m at {int(np.asarray(r['best_step']))} steps"
        ),
    )


def demos_unit(cfg: ImitationStudyConfig, exp: Experiment, expert, targets: int, sub: float):
    """Demonstrations of the ``targets``-target task (subsample ``sub``), made once."""
    ecfg = replace(cfg.expert, subsample=sub)

    def make():
        env = MultiReacher(num_targets=targets, horizon=int(cfg.horizon))
        act = expert_policy(ecfg, env, expert, int(cfg.horizon))
        demos, stats = demonstrations(env, act, ecfg, jax.random.PRNGKey(1234 + targets))
        return {
            "obs": demos.obs,
            "action": demos.action,
            "label": demos.label,
            "final_distance": stats["final_distance"],
        }

    return shared_unit(
        cfg,
        exp,
        unit_key(f"demos_{targets}", ecfg, cfg.horizon),
        make,
        name=f"demonstrations, {targets} target(s)",
        describe=lambda r: (
            f"{len(r['obs'])} pairs, expert within {cfg.eval.success_radius:g} m in "
            f"{np.mean(np.asarray(r['final_distance']) < cfg.eval.success_radius):.0%}"
        ),
    )


def expert_summary(cfg: ImitationStudyConfig, expert, demos: dict) -> dict:
    """The expert's training curve and, per task, its success on its own target."""
    out = {"kind": cfg.expert.kind}
    if expert is not None:
        out["ppo_steps"] = np.asarray(expert["steps"]).tolist()
        out["ppo_final_distance"] = np.asarray(expert["final_distance"]).tolist()
        out["ppo_best_step"] = int(np.asarray(expert["best_step"]))
    r = float(cfg.eval.success_radius)
    for (targets, sub), d in demos.items():
        fd = np.asarray(d["final_distance"])
        out[f"targets_{targets}"] = {
            "pairs": int(len(d["obs"])),
            "subsample": float(sub),
            "expert_success": float(np.mean(fd < r)),
            "expert_mean_final_distance": float(np.mean(fd)),
        }
    return out


def _codes(env: IntentionWrapper, cfg: EvalConfig) -> jax.Array:
    if env.kind == "categorical":
        return jnp.eye(env.num_intentions)
    return jnp.linspace(-1.0, 1.0, int(cfg.continuous_values))[:, None]


def _intention_bins(code: jax.Array, kind: str, n: int) -> jax.Array:
    if kind == "categorical":
        return jnp.argmax(code, -1)
    return jnp.clip(((code[..., 0] + 1.0) / 2.0 * n).astype(jnp.int32), 0, n - 1)


def _final_distances(batch, env: IntentionWrapper) -> jax.Array:
    """Each episode's final fingertip distance to every target [B, K]."""
    K = env.env.num_targets
    lo, hi = env.env.layout["tip_minus_targets"]
    return jnp.linalg.norm(batch.next_obs[:, -1, lo:hi].reshape(-1, K, 2), axis=-1)


def _bin_means(values: jax.Array, batch, env: IntentionWrapper, n_bins: int) -> jax.Array:
    """Mean of per-episode ``values`` [B, ...] over each intention bin's episodes
    [n_bins, ...] (NaN for an empty bin)."""
    onehot = jax.nn.one_hot(_intention_bins(batch.code[:, 0], env.kind, n_bins), n_bins)
    count = onehot.sum(0).reshape((n_bins,) + (1,) * (values.ndim - 1))
    return jnp.where(count > 0, jnp.tensordot(onehot.T, values, 1) / jnp.maximum(count, 1), jnp.nan)


def _batch_distances(batch, env: IntentionWrapper, n_bins: int) -> jax.Array:
    """Mean final distance [n_bins, K] from each intention bin's episodes to each target."""
    return _bin_means(_final_distances(batch, env), batch, env, n_bins)


def _batch_nearest(batch, env: IntentionWrapper, n_bins: int) -> jax.Array:
    """Mean over each intention bin's episodes of the final distance to the target nearest
    that episode's fingertip [n_bins] (NaN for an empty bin). Unlike the minimum over
    targets of :func:`_batch_distances`, an intention that ends on a different target in
    each episode scores 0 here, not half the targets' separation."""
    return _bin_means(_final_distances(batch, env).min(-1), batch, env, n_bins)


# the history's per-bin distance arrays (NaN where an iteration's batch left a bin empty)
_DISTANCES = ("distance_matrix", "nearest_distance")


def _settings(cfg: ImitationStudyConfig, run: str, lcfg: GailConfig | None = None) -> tuple:
    """What a run's units depend on: its learner (default ``cfg.run_config(run)``), the
    horizon, the expert, its task and its start."""
    lcfg = cfg.run_config(run) if lcfg is None else lcfg
    return (lcfg, cfg.horizon, cfg.expert, *cfg.task(run), *cfg.start_settings(run))


def train_key(cfg: ImitationStudyConfig, run: str, seed: int) -> str:
    """The checkpoint key of (``run``, ``seed``)'s training unit (``checkpoints/<key>``)."""
    return unit_key(f"train_{run}_s{seed}", *_settings(cfg, run))


def run_key(cfg: ImitationStudyConfig, run: str, seed: int) -> str:
    """The key of (``run``, ``seed``)'s finished unit (training and evaluation)."""
    lcfg, horizon, expert, *rest = _settings(cfg, run)
    return unit_key(f"run_{run}_s{seed}", lcfg, horizon, expert, cfg.eval, *rest)


def label_start_key(cfg: ImitationStudyConfig, seed: int) -> str:
    """The key of the labelled training unit that seed ``seed``'s ``*_labelstart`` runs
    start from: the key ``imitation_e1_oracle``'s ``e1_gail`` run trains under."""
    return unit_key(f"train_e1_gail_s{seed}", *_settings(cfg, "e1_gail", cfg.label_start_config()))


def copy_training_unit(run_dir: str, ckpt_dir: str, key: str) -> None:
    """Copies the training unit ``key`` (its orbax checkpoints and history) from the run
    folder ``run_dir`` into the checkpoint folder ``ckpt_dir``, unless it is there
    already; raises ``ValueError`` naming ``label_start_from`` if ``run_dir`` lacks it."""
    import shutil

    src = os.path.join(run_dir, "checkpoints", key)
    if not os.path.isdir(src):
        raise ValueError(
            f"`label_start_from`: {run_dir!r} holds no training unit {key!r} (a labelled "
            "run with these settings, e.g. imitation_e1_oracle's e1_gail at "
            "`label_start_iterations` iterations)."
        )
    dst = os.path.join(ckpt_dir, key)
    if not os.path.exists(dst):
        shutil.copytree(src, dst)


def _train(cfg, exp, name: str, seed: int, lcfg: GailConfig, env, demos, key, start=None):
    """Trains ``lcfg`` on ``demos`` under unit ``name``; ``start(fresh_state)`` replaces
    the learner's initial state. Returns ``(model, initial state, state, history)``."""
    learner, model = gail_learner(env, lcfg, demos, int(cfg.horizon), holdout_seed=seed)
    n_bins = lcfg.num_intentions if lcfg.intention == "categorical" else 4

    @jax.jit
    def step(state, key):
        batch = learner.collect(state, key)
        state, metrics = learner.update(state, batch, key)
        dist = _final_distances(batch, env)  # [B, K], once for both records
        return state, {
            **metrics,
            "distance_matrix": _bin_means(dist, batch, env, n_bins),
            "nearest_distance": _bin_means(dist.min(-1), batch, env, n_bins),
        }

    def describe(it, rec):
        line = (
            f"D acc {float(rec['d_acc']):.2f}, pred loss {float(rec['pred_loss']):.3f}, "
            f"log D {float(rec['mean_log_d']):.2f}"
        )
        if "pred_label_acc" in rec:  # semi-supervised p_ψ: the held-out expert labels
            line += f", label acc {float(rec['pred_label_acc']):.2f}"
        return line

    init = learner.init(jax.random.PRNGKey(seed))
    if start is not None:
        init = start(init)
    state, hist = exp.train(
        name,
        step,
        init,
        key,
        int(lcfg.iterations),
        check=finite_check(name, seed, skip=_DISTANCES),
        describe=describe,
        checkpoint_every=int(cfg.checkpoint_every),
    )
    if state is None:
        raise RuntimeError(f"{name}: the folder holds a longer run; use a new folder.")
    return model, init, state, hist


def carry_over(fresh, trained):
    """The state a ``*_labelstart`` run starts from: ``trained``'s π, V (and their
    optimiser), observation normaliser and p_ψ (and its optimiser), with ``fresh``'s
    D_w(s, a), instance noise and iteration counter (the labelled D_w(s, a, i) has another
    input)."""
    return fresh._replace(
        policy=trained.policy,
        policy_opt=trained.policy_opt,
        normalizer=trained.normalizer,
        predictor=trained.predictor,
        predictor_opt=trained.predictor_opt,
    )


def run_unit(cfg: ImitationStudyConfig, seed: int, run: str, exp: Experiment, demos) -> dict:
    """Trains one (seed, run) and evaluates it (arrays only, so it checkpoints)."""
    targets, _ = cfg.task(run)
    lcfg = cfg.run_config(run)
    base = MultiReacher(num_targets=targets, horizon=int(cfg.horizon))
    env = IntentionWrapper(base, lcfg.intention, lcfg.num_intentions)
    keep = slice(None)
    if run in SINGLE_SKILL:
        keep = np.asarray(demos["label"]) == SINGLE_SKILL[run]
    demos = Demonstrations(
        *(jnp.asarray(np.asarray(demos[k])[keep]) for k in ("obs", "action", "label"))
    )
    start = None
    if run in LABEL_START:  # the labelled diagnostic's unit (shared with imitation_e1_oracle)
        scfg = cfg.label_start_config()
        key = label_start_key(cfg, seed)
        if cfg.label_start_from:
            copy_training_unit(os.path.expanduser(cfg.label_start_from), exp.ckpt_dir, key)
        _, _, labelled, _ = _train(
            cfg,
            exp,
            key,
            seed,
            scfg,
            env,
            demos,
            jax.random.PRNGKey(10_000 + seed),
        )
        start = lambda fresh: carry_over(fresh, labelled)  # noqa: E731
    model, init, state, hist = _train(
        cfg,
        exp,
        train_key(cfg, run, seed),
        seed,
        lcfg,
        env,
        demos,
        jax.random.PRNGKey((30_000 if start else 10_000) + seed),
        start,
    )
    eval_key = jax.random.PRNGKey(20_000 + seed)
    ev = evaluate(env, model, state, cfg.eval, eval_key)
    if lcfg.intention == "categorical" and run not in SINGLE_SKILL:  # (one label: trivial)
        ev["purity"] = np.asarray(segmentation_purity(model, state, demos))
    if start is not None:  # the starting point, on the same test episodes
        ev0 = evaluate(env, model, init, cfg.eval, eval_key)
        ev["start"] = {k: ev0[k] for k in ("final_distance", "tips", "targets")}
    return {"history": hist, **ev}


# -- evaluation --------------------------------------------------------------------------


def evaluate(env: IntentionWrapper, model, state, cfg: EvalConfig, key: jax.Array) -> dict:
    """Test episodes of every intention value with the mean action.

    Returns (NumPy): ``codes`` [M, d_c]; ``final_distance`` [M, E, K] (each episode's
    final fingertip distance to every target); ``tips`` [M, E, T + 1, 2] and ``targets``
    [E, K, 2] (the same episodes for every value); ``plot_tips`` [M, P, T + 1, 2] and
    ``plot_targets`` [K, 2] (P arm starts, one fixed target layout).
    """
    base: MultiReacher = env.env
    codes = _codes(env, cfg)
    E, T, P = int(cfg.episodes), int(base.horizon), int(cfg.plot_episodes)
    k_ep, k_plot, k_tgt = jax.random.split(key, 3)
    ep_keys = jax.random.split(k_ep, E)
    plot_keys = jax.random.split(k_plot, P)
    layout = base.reset(k_tgt).info["targets"]
    tip = slice(*base.layout["tip"])

    def episode(code, k, targets=None):
        reset = None if targets is None else (lambda r: base.reset_with(r, targets))
        s0 = env.reset_code(k, code.astype(jnp.float32), reset)

        def step(s, _):
            a, _ = model.policy(state, s.obs, k, deterministic=True)
            nxt = env.step(s, a)
            return nxt, nxt.obs[tip]

        last, tips = jax.lax.scan(step, s0, None, length=T)
        tips = jnp.concatenate([s0.obs[None, tip], tips])
        return tips, base.target_distances(last), s0.info["targets"]

    @jax.jit
    def run_code(code):
        tips, dist, tg = jax.vmap(lambda k: episode(code, k))(ep_keys)
        ptips, _, _ = jax.vmap(lambda k: episode(code, k, layout))(plot_keys)
        return tips, dist, tg, ptips

    out = [run_code(c) for c in codes]
    return {
        "codes": np.asarray(codes),
        "tips": np.stack([np.asarray(o[0]) for o in out]),
        "final_distance": np.stack([np.asarray(o[1]) for o in out]),
        "targets": np.asarray(out[0][2]),
        "plot_tips": np.stack([np.asarray(o[3]) for o in out]),
        "plot_targets": np.asarray(layout),
    }


def finite_check(run: str, seed: int, skip: tuple[str, ...] = ()):
    """``check(iteration, metrics)`` for ``Experiment.train``: raises ``FloatingPointError``
    naming the run, the seed and every non-finite metric but those in ``skip`` (records
    that may hold NaN by design)."""

    def check(it, metrics):
        bad = [k for k, v in metrics.items() if k not in skip and not np.all(np.isfinite(v))]
        if bad:
            raise FloatingPointError(f"{run} seed {seed}: non-finite {bad} at iteration {it}.")

    return check


def e8_signals(hist: dict, log_k: float) -> dict:
    """The E8 diagnostics of one run's history: the predictor loss and held-out D accuracy
    over the last 10 % of iterations, the share of iterations with D accuracy below 0.95,
    ``log_k``, the iteration count and the training seconds."""
    n = len(np.asarray(hist["pred_loss"]))
    tail = slice(int(0.9 * n), n)
    return {
        "pred_loss_end": float(np.mean(np.asarray(hist["pred_loss"])[tail])),
        "log_k": float(log_k),
        "d_acc_below_095": float(np.mean(np.asarray(hist["d_acc"]) < 0.95)),
        "d_acc_end": float(np.mean(np.asarray(hist["d_acc"])[tail])),
        "iterations": n,
        "train_seconds": float(np.sum(np.asarray(hist["seconds"]))),
    }


def segmentation_purity(model, state, demos: Demonstrations) -> float:
    """Cluster purity of ``argmax p_ψ(i | s, a)`` on the expert pairs against their hidden
    skill labels (spec E6): Σ over predicted clusters of the largest label count / N."""
    logits = model.predict(state.predictor, demos.obs, demos.action)
    pred = np.asarray(jnp.argmax(logits, -1))
    labels = np.asarray(demos.label)
    total = sum(np.bincount(labels[pred == c]).max() for c in np.unique(pred))
    return float(total / len(labels))


def target_aligned(tips: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Paths ``tips`` [M, E, T + 1, 2] rotated about the base so that each episode's
    (first) target ``targets`` [E, K, 2] lies on +x -> [M, E, T + 1, 2]."""
    ang = np.arctan2(targets[:, 0, 1], targets[:, 0, 0])  # [E]
    c, s = np.cos(-ang), np.sin(-ang)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # [E, 2, 2]
    return np.einsum("eij,metj->meti", rot, tips)


def path_classifier_accuracy(tips: np.ndarray, targets: np.ndarray, seed: int = 0) -> float:
    """5-fold cross-validated accuracy of a logistic regression telling intention values
    apart from fingertip paths (spec E3).

    Args:
      tips: [M, E, T + 1, 2] paths per intention value; targets: [E, 1, 2] (one target).
    Each path is rotated so its episode's target lies on +x (the target is random per
    episode, the path's shape is what is compared) **[choice]**.
    """
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import cross_val_score
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    M, E = tips.shape[:2]
    X = target_aligned(tips, targets).reshape(M * E, -1)
    y = np.repeat(np.arange(M), E)
    clf = make_pipeline(StandardScaler(), LogisticRegression(max_iter=2000))
    folds = min(5, E)
    return float(np.mean(cross_val_score(clf, X, y, cv=folds)))


def _intention_stats(ev: dict, radius: float) -> dict:
    d = np.asarray(ev["final_distance"])  # [M, E, K]
    M, E, K = d.shape
    nearest, closest = d.argmin(-1), d.min(-1)  # [M, E]
    ok = closest < radius  # [M, E]
    hist = np.stack([[np.mean(ok[m] & (nearest[m] == k)) for k in range(K)] for m in range(M)])
    modal = hist.argmax(-1)
    same = np.mean(np.all(nearest == nearest[:1], axis=0)) if M > 1 else 1.0
    extra = {}
    if K > 1 and "tips" in ev:  # mode averaging: ending nearer the targets' centroid
        tips, tg = np.asarray(ev["tips"]), np.asarray(ev["targets"])  # [M, E, T+1, 2], [E, K, 2]
        to_centroid = np.linalg.norm(tips[:, :, -1] - tg.mean(1)[None], axis=-1)  # [M, E]
        start = tips[:, :, 0]  # [M, E, 2]
        start_target = np.linalg.norm(start[:, :, None] - tg[None], axis=-1).argmin(-1)
        near = closest < 0.05  # [M, E]: ended within 5 cm of a target
        at_start = (nearest == start_target) & near
        extra = {
            "centroid_distance": to_centroid.mean(-1),  # [M]
            "nearer_centroid": np.mean(to_centroid < closest, axis=-1),  # [M]
            # of the episodes ending within 5 cm of a target: the share at the target that
            # was nearest the fingertip's start (about 1/K when the start does not choose)
            "start_nearest_share": at_start.sum(-1) / np.maximum(near.sum(-1), 1),  # [M]
        }
        if K == 2:  # where a tip halfway between the targets would be from the nearer one
            extra["half_separation"] = float(
                0.5 * np.linalg.norm(tg[:, 0] - tg[:, 1], axis=-1).mean()
            )
    return {
        **extra,
        "success": ok.mean(-1),  # [M]
        "slot_share": hist,  # [M, K]
        "modal_target": modal,  # [M]
        "consistency": hist[np.arange(M), modal],  # [M]
        "same_target_share": float(same),
        "mean_final_distance": closest.mean(-1),  # [M]
    }


def summarize(cfg: ImitationStudyConfig, results: dict) -> dict:
    """Per run and seed: the intention statistics, E3's classifier, E6 purity, E8 signals."""
    out = {}
    r = float(cfg.eval.success_radius)
    for (seed, run), res in results.items():
        lcfg = cfg.run_config(run)
        st = _intention_stats(res, r)
        hist = res["history"]
        n = len(np.asarray(hist["pred_loss"]))
        tail = slice(int(0.9 * n), n)
        log_k = math.log(lcfg.num_intentions) if lcfg.intention == "categorical" else float("nan")
        row = {
            **{k: np.asarray(v).tolist() for k, v in st.items()},
            "distinct_targets": int(
                len(
                    {
                        int(m)
                        for m, c in zip(st["modal_target"], st["consistency"], strict=True)
                        if c >= 0.5
                    }
                )
            ),
            "pred_loss_end": float(np.mean(np.asarray(hist["pred_loss"])[tail])),
            "log_k": log_k,
            "d_acc_below_095": float(np.mean(np.asarray(hist["d_acc"]) < 0.95)),
            "d_acc_end": float(np.mean(np.asarray(hist["d_acc"])[tail])),
            "iterations": n,
            "train_seconds": float(np.sum(np.asarray(hist["seconds"]))),
        }
        if "purity" in res:
            row["purity"] = float(np.asarray(res["purity"]))
        if "start" in res:  # a *_labelstart run's starting point
            s0 = _intention_stats(res["start"], r)
            row["start"] = {
                k: np.asarray(s0[k]).tolist()
                for k in (
                    "success",
                    "slot_share",
                    "modal_target",
                    "consistency",
                    "same_target_share",
                    "mean_final_distance",
                    "nearer_centroid",
                )
            }
        if run == "e3_one":
            row["path_classifier"] = path_classifier_accuracy(
                np.asarray(res["tips"]), np.asarray(res["targets"]), seed
            )
        out[f"{run}/s{seed}"] = row
    return out


def _rows(cfg, summary, run):
    return [summary[f"{run}/s{s}"] for s in cfg.seeds if f"{run}/s{s}" in summary]


def checks(cfg: ImitationStudyConfig, summary: dict) -> dict:
    """The spec's gates (§11) on the runs present, per seed and over seeds."""
    out = {}

    def e1_ok(row, k):
        return bool(
            min(row["success"]) >= 0.9
            and len(set(row["modal_target"])) == k
            and min(row["consistency"]) >= 0.9
        )

    if "e1_info" in cfg.runs:
        per = [e1_ok(row, 2) for row in _rows(cfg, summary, "e1_info")]
        out["E1_intention_bijection"] = {"per_seed": per, "pass": bool(per and all(per))}
    if "e1_gail" in cfg.runs:
        per = [row["same_target_share"] >= 0.8 for row in _rows(cfg, summary, "e1_gail")]
        out["E1_gail_collapses"] = {"per_seed": per, "pass": bool(sum(per) > len(per) / 2)}
    if "e2_cat" in cfg.runs:
        per = [
            bool(len(set(row["modal_target"])) == 4 and min(row["consistency"]) >= 0.8)
            for row in _rows(cfg, summary, "e2_cat")
        ]
        out["E2_categorical_4_targets"] = {"per_seed": per, "pass": bool(per and all(per))}
    if "e2_cont" in cfg.runs:
        per = [row["distinct_targets"] >= 2 for row in _rows(cfg, summary, "e2_cont")]
        out["E2_continuous_2_or_more"] = {"per_seed": per, "pass": bool(per and all(per))}
    if "e2_gail" in cfg.runs:
        per = [row["distinct_targets"] <= 2 for row in _rows(cfg, summary, "e2_gail")]
        out["E2_gail_at_most_2"] = {"per_seed": per, "pass": bool(sum(per) > len(per) / 2)}
    if "e3_one" in cfg.runs:
        per = [
            bool(min(row["success"]) >= 0.9 and row["path_classifier"] > 0.8)
            for row in _rows(cfg, summary, "e3_one")
        ]
        out["E3_two_paths"] = {"per_seed": per, "pass": bool(per and all(per))}
    gated = [r for r in cfg.runs if r not in UNGATED]  # the reference runs have no gate
    info = [r for r in gated if RUNS[r][3] > 0 and RUNS[r][1] == "categorical"]
    gail = [r for r in gated if RUNS[r][3] == 0]
    if info:
        per = [
            row["pred_loss_end"] < 0.5 * row["log_k"]
            for r in info
            for row in _rows(cfg, summary, r)
        ]
        out["E8_pred_loss_below_half_logK"] = {"per_run": per, "pass": bool(all(per))}
    if gail:
        per = [
            row["pred_loss_end"] > 0.8 * row["log_k"]
            for r in gail
            for row in _rows(cfg, summary, r)
        ]
        out["E8_gail_pred_loss_near_logK"] = {"per_run": per, "pass": bool(all(per))}
    rows = [row for r in gated for row in _rows(cfg, summary, r)]
    if rows:
        per = [row["d_acc_below_095"] >= 0.5 for row in rows]
        out["E8_d_acc_below_095_most_of_training"] = {"per_run": per, "pass": bool(all(per))}
    return out


def table(summary: dict) -> str:
    lines = [
        f"{'run/seed':<22} {'success':<22} {'target':<12} {'consistency':<22} "
        f"{'same':>5} {'pred loss':>9} {'log K':>6} {'D acc':>6} {'purity':>6} {'paths':>6}"
    ]
    nan = float("nan")
    for name, row in summary.items():

        def fmt(v):
            return " ".join(f"{x:.2f}" for x in v)

        lines.append(
            f"{name:<22} {fmt(row['success']):<22} {' '.join(map(str, row['modal_target'])):<12} "
            f"{fmt(row['consistency']):<22} {row['same_target_share']:>5.2f} "
            f"{row['pred_loss_end']:>9.3f} {row['log_k']:>6.3f} {row['d_acc_end']:>6.2f} "
            f"{row.get('purity', nan):>6.2f} {row.get('path_classifier', nan):>6.2f}"
        )
    return "\n".join(lines)


def choices(cfg: ImitationStudyConfig) -> dict:
    """The spec's open choices as this run makes them (written into results.json)."""
    out = {
        "generator_update": generator_update_choice(cfg.learner),
        "policy": policy_choice(cfg.learner),
        "learner": learner_choice(cfg.learner),
        "experts": (
            f"{cfg.expert.kind}: one single-target reaching policy run on each target slot"
        ),
        "expert_actions": "deterministic (mean) actions",
        "intention": "drawn per episode and held fixed",
        "reward_form": cfg.learner.reward_form,
        "reward_normalization": (
            "each batch's rewards standardised before PPO"
            if cfg.learner.reward_normalization
            else "off"
        ),
        "lambda_h": float(cfg.learner.lambda_h),
        "instance_noise": (
            "adaptive"
            if cfg.learner.noise_adaptive
            else f"σ₀={cfg.learner.noise_std} annealed to 0 at {cfg.learner.noise_anneal:.0%}"
        ),
        "elbow": "unlimited (brax reacher: ±3 rad) [departure]",
        "success_radius_m": float(cfg.eval.success_radius),
        "e3_paths": "logistic regression, 5-fold CV, on target-aligned fingertip paths",
    }
    if any(r in LABEL_START for r in cfg.runs):
        out["label_start"] = (
            "the *_labelstart runs: the labelled run's π, V, normaliser and p_ψ after "
            f"{int(cfg.label_start_iterations)} iterations; a fresh D_w(s, a) and iteration "
            "counter, the instance noise annealed again from σ₀"
        )
    return out
