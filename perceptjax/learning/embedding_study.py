"""The point-mass experiments of chapter 8 (spec §7, §11 E1–E3, E8), as resumable units.

Runs (each per seed; ``RUNS`` maps a name to its variant and learner overrides):

- ``e1_reg`` / ``e1_noreg``: PM-2, Gaussian embedding, with and without the inference term
  in the reward (α₂ = 0; q_ψ still trained on the same replay): the inference error along
  the trajectory (Fig. 8.2) and the spread of trajectories over embedding samples;
- ``e2_bernoulli`` / ``e2_gaussian``: PM-4, one task with four rewarding goals: how many
  goals 100 embedding samples reach;
- ``e3_dup``: PM-dup (task 2 ≡ task 0): ``KL(p(z|t₀) ‖ p(z|t_j))`` over training.

Every run records the off-policy health signals (E8): TD error, mean c_k, log q_ψ on the
newest (held-out) replay chunk.
"""

import math
from dataclasses import dataclass, field, replace

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.core.checks import Count, Fraction, NonNegInt, Positive
from perceptjax.core.learner import iteration
from perceptjax.envs.goal_point_mass import GoalPointMass
from perceptjax.io.experiment import Experiment, unit_key
from perceptjax.learning import embedding_eval as ev
from perceptjax.learning.skill_embedding import (
    EmbeddingConfig,
    embedding_distribution,
    embedding_kl,
    embedding_model,
    skill_embedding_learner,
)

__all__ = [
    "RUNS",
    "EvalConfig",
    "PointMassStudyConfig",
    "checks",
    "choices",
    "evaluate",
    "run_unit",
    "summarize",
    "table",
]

RUNS = {
    "e1_reg": ("pm2", {"family": "gaussian"}),
    "e1_noreg": ("pm2", {"family": "gaussian", "alpha2": 0.0}),
    "e2_bernoulli": ("pm4", {"family": "bernoulli"}),
    "e2_gaussian": ("pm4", {"family": "gaussian"}),
    "e3_dup": ("pmdup", {"family": "gaussian"}),
}


@dataclass(frozen=True)
class EvalConfig:
    """Evaluation sizes.

    Attributes:
      samples_per_task: embedding samples per task for the E1 spread and error (spec: 10).
      coverage_samples: embedding samples for the PM-4 goal count (spec: 100).
      error_from: first step of the E1 error window (spec: steps 100–500).
      goal_share: a goal counts as reached by the embedding if this share of the samples
        ends in it (spec: 10 %).
      reach_share: "reaches the goal of its task": this share of the episodes ends in it.
    """

    samples_per_task: Count = 10
    coverage_samples: Count = 100
    error_from: NonNegInt = 100
    goal_share: Fraction = 0.10
    reach_share: Fraction = 0.8


@dataclass(frozen=True)
class PointMassStudyConfig:
    """The point-mass study.

    Attributes:
      seeds: one run of every entry of ``runs`` per seed.
      runs: names of :data:`RUNS`.
      horizon: episode length in steps (10 ms each; spec: 500).
      goal_radius: radius of the goal regions (spec: 0.2 m; the reward is graded inside).
      episodes: training episodes per run (all actors together; spec PM-dup: 1000).
      learner: the embedding learner's settings (``family`` / ``alpha2`` are set per run).
      eval: :class:`EvalConfig`.
      checkpoint_every: iterations between saves of the learner state (replay included).
    """

    seeds: tuple[NonNegInt, ...] = (0,)
    runs: tuple[str, ...] = tuple(RUNS)
    horizon: Count = 500
    goal_radius: Positive = 0.2
    episodes: Count = 400
    learner: EmbeddingConfig = field(
        default_factory=lambda: EmbeddingConfig(hidden=(64, 64), capacity=200_000)
    )
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint_every: Count = 10
    compilation_cache: bool = True
    progress: bool = True

    def validate(self) -> None:
        unknown = [r for r in self.runs if r not in RUNS]
        if unknown:
            raise ValueError(f"`runs`: unknown {unknown}, expected a subset of {list(RUNS)}.")
        if not self.seeds:
            raise ValueError("`seeds` must name at least one seed.")
        if self.eval.error_from >= self.horizon:
            raise ValueError(
                f"`eval.error_from` must be < horizon ({self.horizon}); got {self.eval.error_from}."
            )
        self.learner.validate()

    def iterations(self) -> int:
        per = int(self.learner.num_envs) * int(self.learner.collect_steps)
        return max(1, math.ceil(int(self.episodes) * int(self.horizon) / per))

    def run_config(self, run: str) -> EmbeddingConfig:
        return replace(self.learner, **RUNS[run][1])


def _radius(cfg: PointMassStudyConfig) -> tuple:
    """The goal radius as a unit-key setting only when it is not the spec's (so the keys
    of runs made before the option existed still match)."""
    return () if cfg.goal_radius == 0.2 else (cfg.goal_radius,)


def _kl_row(params, num_tasks: int) -> dict:
    return {f"kl_0_{j}": embedding_kl(params, 0, j) for j in range(1, num_tasks)}


def run_unit(cfg: PointMassStudyConfig, seed: int, run: str, exp: Experiment) -> dict:
    """Trains one run (checkpointed through ``exp.train``) and evaluates it."""
    variant = RUNS[run][0]
    env = GoalPointMass(variant, horizon=cfg.horizon, goal_radius=cfg.goal_radius)
    lcfg = cfg.run_config(run)
    learner = skill_embedding_learner(env, lcfg)
    inner = iteration(learner)

    def step(state, key):
        state, metrics = inner(state, key)
        if lcfg.latent:
            metrics = {**metrics, **_kl_row(state.embedding, env.num_tasks)}
        return state, metrics

    key = jax.random.key(seed)
    name = unit_key(f"train_{run}_s{seed}", cfg.horizon, cfg.episodes, lcfg, *_radius(cfg))
    state, history = exp.train(
        name,
        jax.jit(step),
        learner.init(jax.random.fold_in(key, 0)),
        jax.random.fold_in(key, 1),
        cfg.iterations(),
        checkpoint_every=cfg.checkpoint_every,
        check=_check_finite,
        describe=lambda it, r: (
            f"return {float(r['episode_return']):.2f}, log q {float(r['log_q']):.2f}, "
            f"c {float(r['mean_c']):.2f}"
        ),
    )
    if state is None:
        raise RuntimeError(f"{name}: the folder holds a longer run; use a fresh output folder")
    result = evaluate(cfg, env, lcfg, state, jax.random.fold_in(key, 2))
    result["history"] = {k: np.asarray(v) for k, v in history.items()}
    return result


def _check_finite(it: int, metrics) -> None:
    bad = [k for k, v in metrics.items() if not np.all(np.isfinite(np.asarray(v)))]
    if bad:
        raise FloatingPointError(f"iteration {it}: non-finite {bad}")


def evaluate(cfg: PointMassStudyConfig, env, lcfg: EmbeddingConfig, state, key) -> dict:
    """E1–E3 quantities of one trained run (dict of arrays).

    Keys: ``positions`` [T·K, ⌈T/5⌉+1, 2] (every 5th step), ``tasks`` [K], ``error_curve``
    [T] (mean over episodes), ``error`` (mean over steps ≥ ``error_from``),
    ``prior_error`` (E|z − μ_t| of the Gaussian embedding, NaN otherwise), ``spread`` [T]
    (per task), ``reach`` [T] (share of episodes ending in their task's goal), ``kl``
    [T, T], ``coverage`` [G] (PM-4: shares of ``coverage_samples`` ending in each goal).
    """
    model = embedding_model(lcfg, env.observation_size, env.action_size, env.num_tasks)
    k = int(cfg.eval.samples_per_task)
    tasks = jnp.repeat(jnp.arange(env.num_tasks), k)
    kz, kr, kc, kc2 = jax.random.split(key, 4)
    z = ev.embedding_samples(lcfg, state.embedding, tasks, kz)
    eps = ev.rollout(env, model, state.policy, tasks, z, kr, cfg.horizon)
    pos = np.asarray(eps["obs"][..., :2])
    err = np.asarray(ev.inference_error(model, state.inference, eps, z, lcfg.window))
    final = jnp.asarray(pos[:, -1])
    reach_d = np.asarray(jax.vmap(env.task_distance)(final, tasks))
    tasks_np = np.asarray(tasks)
    reach = np.array(
        [np.mean(reach_d[tasks_np == t] <= env.goal_radius) for t in range(env.num_tasks)]
    )
    spread = np.array([ev.trajectory_spread(pos[tasks_np == t]) for t in range(env.num_tasks)])
    if lcfg.family == "gaussian":
        _, log_std = embedding_distribution(state.embedding, jnp.arange(env.num_tasks))
        prior_error = float(np.mean(np.exp(np.asarray(log_std))) * math.sqrt(2 / math.pi))
    else:
        prior_error = float("nan")
    n = int(cfg.eval.coverage_samples)
    zc = ev.embedding_samples(lcfg, state.embedding, jnp.zeros(n, jnp.int32), kc)
    cov_eps = ev.rollout(env, model, state.policy, jnp.zeros(n, jnp.int32), zc, kc2, cfg.horizon)
    coverage = ev.goal_coverage(env, np.asarray(cov_eps["obs"][:, -1, :2]))
    return {
        "positions": pos[:, ::5],
        "coverage_positions": np.asarray(cov_eps["obs"][:, ::5, :2]),
        "tasks": tasks_np,
        "error_curve": err.mean(0),
        "error": float(err[:, cfg.eval.error_from :].mean()),
        "prior_error": prior_error,
        "spread": spread,
        "reach": reach,
        "kl": ev.kl_matrix(state.embedding, env.num_tasks),
        "coverage": coverage["fractions"],
        "coverage_none": coverage["none"],
        "return": np.asarray(eps["reward"].sum(-1)).mean(),
    }


# -- summary and checks ------------------------------------------------------------------


def _health(hist: dict, alpha2: float) -> dict:
    td = np.asarray(hist["td_error"])
    half = max(1, len(td) // 2)
    tenth = max(1, len(td) // 10)
    lq = np.asarray(hist["held_out_log_q"])
    return {
        "td_error_first_half_max": float(td[:half].max()),
        "td_error_second_half_max": float(td[half:].max()) if len(td) > half else float("nan"),
        "td_bounded": bool(
            np.all(np.isfinite(td)) and td[half:].max(initial=0) <= 2 * td[:half].max()
        ),
        "mean_c": float(np.mean(hist["mean_c"])),
        "held_out_log_q_first": float(lq[:tenth].mean()),
        "held_out_log_q_last": float(lq[-tenth:].mean()),
        "log_q_rises": bool(alpha2 <= 0 or lq[-tenth:].mean() > lq[:tenth].mean()),
    }


def summarize(cfg: PointMassStudyConfig, results: dict) -> dict:
    """Per run: per-seed values of the E1–E3 / E8 quantities. ``results[(seed, run)]``."""
    out: dict = {}
    for run in cfg.runs:
        rows = [results[(s, run)] for s in cfg.seeds]
        alpha2 = cfg.run_config(run).alpha2
        out[run] = {
            "error": [r["error"] for r in rows],
            "prior_error": [r["prior_error"] for r in rows],
            "spread": [float(np.mean(r["spread"])) for r in rows],
            "reach": [r["reach"].tolist() for r in rows],
            "coverage": [r["coverage"].tolist() for r in rows],
            "goals_reached": [int(np.sum(r["coverage"] >= cfg.eval.goal_share)) for r in rows],
            "kl": [r["kl"].tolist() for r in rows],
            "final_return": [float(r["return"]) for r in rows],
            "health": [_health(r["history"], alpha2) for r in rows],
        }
    return out


def checks(cfg: PointMassStudyConfig, summary: dict) -> dict:
    """The gates of spec §11 that the runs present allow (E1, E2, E3, E8), with numbers."""
    c: dict = {}
    share = cfg.eval.reach_share
    if "e1_reg" in summary and "e1_noreg" in summary:
        reg, no = summary["e1_reg"], summary["e1_noreg"]
        ratio = [
            a / b if b > 0 else float("inf") for a, b in zip(reg["error"], no["error"], strict=True)
        ]
        spread = [
            a / b if b > 0 else float("inf")
            for a, b in zip(reg["spread"], no["spread"], strict=True)
        ]
        reach_ok = [
            min(a) >= share and min(b) >= share
            for a, b in zip(reg["reach"], no["reach"], strict=True)
        ]
        c["E1"] = {
            "error_ratio_reg_over_noreg": ratio,
            "noreg_error_over_prior_error": [
                a / b if b > 0 else float("nan")
                for a, b in zip(no["error"], no["prior_error"], strict=True)
            ],
            "spread_ratio_reg_over_noreg": spread,
            "both_reach_goals": reach_ok,
            "pass": bool(
                all(r <= 0.5 for r in ratio) and all(s >= 1.5 for s in spread) and all(reach_ok)
            ),
        }
    if "e2_bernoulli" in summary:
        bern = summary["e2_bernoulli"]["goals_reached"]
        entry = {"bernoulli_goals": bern, "pass_bernoulli": bool(all(g >= 3 for g in bern))}
        if "e2_gaussian" in summary:
            gauss = summary["e2_gaussian"]["goals_reached"]
            fewer = [g < b for g, b in zip(gauss, bern, strict=True)]
            entry.update(
                gaussian_goals=gauss,
                gaussian_fewer=fewer,
                pass_gaussian_fewer=bool(sum(fewer) > len(fewer) / 2),
            )
        entry["pass"] = bool(entry["pass_bernoulli"] and entry.get("pass_gaussian_fewer", True))
        c["E2"] = entry
    if "e3_dup" in summary:
        kls = [np.asarray(k) for k in summary["e3_dup"]["kl"]]
        dup = [float(k[0, 2]) for k in kls]
        other = [float(min(k[0, 1], k[0, 3])) for k in kls]
        c["E3"] = {
            "kl_dup": dup,
            "kl_distinct_min": other,
            "episodes": int(cfg.episodes),
            "pass": bool(all(d <= 0.05 and d <= 0.1 * o for d, o in zip(dup, other, strict=True))),
        }
    health = [h for run in summary.values() for h in run["health"]]
    c["E8"] = {
        "td_bounded": all(h["td_bounded"] for h in health),
        "mean_c_min": min(h["mean_c"] for h in health),
        "log_q_rises": all(h["log_q_rises"] for h in health),
        "pass": bool(
            all(h["td_bounded"] for h in health)
            and min(h["mean_c"] for h in health) > 0.3
            and all(h["log_q_rises"] for h in health)
        ),
    }
    return c


def table(summary: dict) -> str:
    """One line per run: mean ± std over seeds of the headline quantities."""
    from perceptjax.io.results import format_table

    def ms(v):
        v = np.asarray(v, float)
        return f"{np.nanmean(v):.3f} ± {np.nanstd(v):.3f}"

    rows = []
    for run, s in summary.items():
        rows.append(
            {
                "run": run,
                "return": ms(s["final_return"]),
                "inference error": ms(s["error"]),
                "spread [m]": ms(s["spread"]),
                "reach": ms([np.mean(r) for r in s["reach"]]),
                "goals ≥ 10 %": ms(s["goals_reached"]),
                "mean c": ms([h["mean_c"] for h in s["health"]]),
            }
        )
    cols = ["run", "return", "inference error", "spread [m]", "reach", "goals ≥ 10 %", "mean c"]
    return format_table(rows, cols)


def choices(cfg: PointMassStudyConfig) -> dict:
    """The choices this study makes where the spec leaves them open, for results.json."""
    return {
        "execution": "evaluation episodes run the policy's mean action; z fixed per episode",
        "reach": f"an episode reaches its goal if it ends within the goal radius; a variant "
        f"'reaches the goal of its task' if ≥ {cfg.eval.reach_share:.0%} of its episodes do",
        "td_bounded": "finite, and the max TD error of the second half of training is at most "
        "2x that of the first half",
        "held_out_log_q": "log q_ψ on snippets of the newest collect, before any gradient step "
        "on them; 'rises': mean of the last 10 % of iterations > the first 10 %",
        "log_std": "log σ of every Gaussian (policy, inference, embedding) is kept in "
        "[-5, 1] by a smooth tanh map instead of a hard clip (gradients at the edge)",
        "target_period": int(cfg.learner.target_period),
    }
