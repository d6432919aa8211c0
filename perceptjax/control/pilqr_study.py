"""The ch. 6 study: PILQR against LQR-FLM and PI² (E1, E2, E5) and MDGPS networks against
PPO / SAC (E3) on the MJX control tasks — the experiment's config schema, the GPS iteration
it runs, its per-iteration record, and the summary, table and claim checks.

The entry point ``experiments/pilqr.py`` wires these through the shared harness
(:class:`perceptjax.io.experiment.Experiment`); the Hydra groups of ``configs/pilqr/``
(``task``, ``local``, ``prior``, ``mdgps``, ``baselines``) map one-to-one onto the nested
config objects of :class:`PILQRExperiment`.
"""

from dataclasses import dataclass, field
from typing import Annotated, Literal

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.control.diagnostics import check_finite, step_rule_at_contact
from perceptjax.control.gps import PriorConfig, global_episode_metrics
from perceptjax.control.mdgps import MDGPSConfig
from perceptjax.control.pilqr import ALGORITHMS, PILQRConfig
from perceptjax.control.tvlg import TVLGPolicy, pd_policy
from perceptjax.core.checks import (
    Count,
    NonNegative,
    NonNegInt,
    Positive,
    Range,
    check_at_least,
)
from perceptjax.core.learner import Learner, iteration
from perceptjax.envs.tasks import TaskConfig
from perceptjax.learning.baselines import SUBSTITUTES, BaselineSweep, episodes_to_reach

__all__ = ["InitialPolicy", "PILQRExperiment", "checks", "gps_step", "record", "summarize"]

RECORDED = (
    "final_distance",
    "final_distance_std",
    "cost",
    "rho",
    "step_mult",
    "lqr_converged",
    "success",
    "first_contact",
    "secondary",
    "global_final_distance",
    "global_success",
    "global_test_distance",
    "global_train_distance",
)


INITS = ("zero", "pd")


@dataclass(frozen=True)
class InitialPolicy:
    """The local policies' start.

    Attributes:
      kind: ``"zero"``: ``N(0, σ₀² I)`` (spec §3.9); ``"pd"``: the public GPS code's PD
        controller holding each condition's start configuration, with exploration std
        σ₀ (:func:`perceptjax.control.tvlg.pd_policy`).
      pos_gain, vel_gain: the PD gains k_p, k_v (normalised actions per rad, per rad/s).
    """

    kind: Literal["zero", "pd"] = "zero"
    pos_gain: Positive = 10.0
    vel_gain: NonNegative = 0.1

    def validate(self) -> "InitialPolicy":
        if self.kind not in INITS:
            raise ValueError(f"`init.kind` must be one of {INITS}; got {self.kind!r}.")
        return self

    def policies(self, env, conditions, sigma0: float) -> TVLGPolicy | None:
        """The stacked initial policies [M, ...] for ``gps(init_policies=...)`` (None for
        ``"zero"``)."""
        if self.kind == "zero":
            return None

        # under jit: eagerly, MJX's reset runs op by op
        @jax.jit
        def stacked(cs):
            x0 = jax.vmap(lambda c: env.tvlg_state(env.reset_to(c)))(cs)
            return jax.vmap(
                lambda x: pd_policy(
                    env.horizon, x, env.action_size, self.pos_gain, self.vel_gain, sigma0
                )
            )(x0)

        return stacked(jnp.asarray(conditions))


@dataclass(frozen=True)
class PILQRExperiment:
    """Settings of the ch. 6 experiment.

    Attributes:
      task: the control task and its conditions.
      algorithms: local optimisers to compare (``pilqr``, ``lqr_flm``, ``pi2``).
      iterations: GPS iterations per run; samples: N episodes per condition per iteration
        (PI² gets ``pi2_sample_multiplier`` × N, as in A.1.4); sigma0: initial policy std.
      init: the initial local policies (zero mean, or GPS's PD controller).
      seeds: runs per algorithm (iteration keys fold in the run index); seed: base seed.
      test_episodes: random starts the MDGPS network is evaluated on.
      local, prior, mdgps, baselines: library config objects (``mdgps`` None: local
        policies only; ``baselines`` needs ``mdgps``).
    """

    task: TaskConfig = TaskConfig()
    algorithms: tuple[Literal["pilqr", "lqr_flm", "pi2"], ...] = ALGORITHMS
    iterations: Count = 5
    samples: Annotated[int, Range(ge=2)] = 10  # PI²'s KL bound must be < log N
    pi2_sample_multiplier: Count = 1
    sigma0: Positive = 0.5
    init: InitialPolicy = InitialPolicy()
    seeds: Count = 1
    seed: NonNegInt = 0
    test_episodes: Count = 300
    local: PILQRConfig = PILQRConfig()
    prior: PriorConfig = PriorConfig()
    mdgps: MDGPSConfig | None = None
    baselines: BaselineSweep = field(default_factory=BaselineSweep)
    # devices the network's test episodes are split over (0: every visible one)
    devices: NonNegInt = 0
    compilation_cache: bool = True
    progress: bool = True

    def validate(self) -> "PILQRExperiment":
        check_at_least(self, ("iterations", "seeds", "pi2_sample_multiplier", "test_episodes"), 1)
        self.init.validate()
        if self.samples < 2:
            raise ValueError(f"`samples` must be >= 2; got {self.samples}")
        if self.sigma0 <= 0:
            raise ValueError(f"`sigma0` must be > 0; got {self.sigma0}")
        if not self.algorithms and not self.baselines.algorithms:
            raise ValueError("`algorithms` must name a local optimiser (or run baselines)")
        if not 0 < self.local.pi2_epsilon < np.log(self.samples):
            raise ValueError(
                f"`local.pi2_epsilon` must lie in (0, log samples) = (0, "
                f"{np.log(self.samples):.3g}); got {self.local.pi2_epsilon}"
            )
        if self.baselines.algorithms and self.mdgps is None:
            raise ValueError("`baselines.algorithms` needs an `mdgps` network (e.g. mdgps=default)")
        return self

    def samples_for(self, algorithm: str) -> int:
        """N of ``algorithm``: PI² gets ``pi2_sample_multiplier`` times as many."""
        return self.samples * (self.pi2_sample_multiplier if algorithm == "pi2" else 1)


def gps_step(
    learner: Learner,
    env,
    mdgps: MDGPSConfig | None,
    test_keys: jax.Array,
    mesh=None,
    conditions=None,
):
    """One GPS iteration ``(state, key) -> (state, metrics)``, jitted. With MDGPS it adds
    the network's per-episode final metric on ``test_keys`` (``global_test_distance`` [E],
    episodes split over ``mesh``'s devices, :func:`perceptjax.core.sharding.batch_mesh`;
    None: one device), its mean ``global_final_distance`` and ``global_success``, and, given
    the training ``conditions``, the network's final metric from each of them
    (``global_train_distance`` [M])."""
    step = iteration(learner)

    def run(state, key):
        state, met = step(state, key)
        if mdgps is not None:
            gp = state.global_policy
            d = global_episode_metrics(env, mdgps, gp, keys=test_keys, mesh=mesh)
            met["global_test_distance"] = d
            met["global_final_distance"] = jnp.mean(d)
            met["global_success"] = jnp.mean(d <= env.goal_radius)
            if conditions is not None:
                met["global_train_distance"] = global_episode_metrics(
                    env, mdgps, gp, conditions=conditions
                )
        return state, met

    return jax.jit(run)


def record(metrics: dict) -> dict:
    """The per-iteration history kept from one iteration's metrics (without MDGPS the
    network's mean and success are NaN and its per-episode entries absent)."""
    out = {k: metrics[k] for k in RECORDED if k in metrics}
    for k in ("global_final_distance", "global_success"):
        out.setdefault(k, np.asarray(np.nan))
    return out


def finite_check(conditions):
    """``(iteration, metrics) -> None`` raising ``FloatingPointError`` at the first condition
    whose update produced non-finite values."""

    def check(it, met):
        for c in range(len(conditions)):
            check_finite(
                {k: met[k][c] for k in met if k.startswith("finite")}, it + 1, conditions[c]
            )

    return check


def describe(mdgps: bool):
    """``(iteration, record) -> str`` for the progress line."""

    def text(it, rec):
        d = rec["final_distance"]
        msg = f"final distance [{', '.join(f'{v:.3f}' for v in d[:6])}"
        msg += ", …]" if len(d) > 6 else "]"
        if mdgps:
            g, s = float(rec["global_final_distance"]), float(rec["global_success"])
            msg += f" global {g:.4f} (success {s:.0%})"
            if "global_train_distance" in rec:
                train = float(np.mean(rec["global_train_distance"]))
                msg += f", on the training conditions {train:.4f}"
        return msg

    return text


def summarize(cfg: PILQRExperiment, env, conditions, results: dict):
    """Per-algorithm summary of the last iteration (means / stds over seeds; the network's
    test-distance median and 90th percentile pool seeds and test episodes) and the table
    rows. ``results[alg]`` is a list (seeds) of histories."""
    summary, rows = {}, []
    for alg, runs in results.items():
        final = np.stack([r["final_distance"][-1] for r in runs])  # [S, M]
        succ = np.stack([r["success"][-1] for r in runs])  # [S, M]
        ep = int(runs[0]["episodes_per_condition"][-1])
        secs = [r["seconds"][1:].mean() if len(r["seconds"]) > 1 else r["seconds"][0] for r in runs]
        s = {
            "final_distance_mean": final.mean(0),
            "final_distance_std": final.std(0),
            "success_mean": succ.mean(0),  # fraction of the last iteration's samples
            "episodes_per_condition": ep,
            "total_episodes": ep * len(conditions),
            "seconds_per_iteration": float(np.mean(secs)),
        }
        if env.secondary_name:
            sec = np.stack([r["secondary"][-1] for r in runs])  # [S, M]
            s[f"{env.secondary_name}_mean"], s[f"{env.secondary_name}_std"] = (
                sec.mean(0),
                sec.std(0),
            )
        if cfg.mdgps is not None:
            g = np.stack([r["global_final_distance"] for r in runs])[:, -1]  # [S]
            gs = np.stack([r["global_success"] for r in runs])[:, -1]
            s["global_final_distance_mean"], s["global_final_distance_std"] = g.mean(), g.std()
            s["global_success_mean"] = float(gs.mean())
            if all("global_test_distance" in r for r in runs):  # (older units lack them)
                d = np.stack([r["global_test_distance"][-1] for r in runs])  # [S, E]
                s["global_test_distance_median"] = float(np.median(d))
                s["global_test_distance_p90"] = float(np.quantile(d, 0.9))
            rows.append(
                {
                    "algorithm": f"mdgps-{alg} (network, {cfg.test_episodes} test episodes)",
                    "condition": "random",
                    "episodes": s["total_episodes"],
                    "final distance": f"{g.mean():.4f} ± {g.std():.4f}",
                    "success": f"{gs.mean():.0%}",
                }
            )
            if all("global_train_distance" in r for r in runs):
                tr = np.stack([r["global_train_distance"][-1] for r in runs])  # [S, M]
                s["global_train_distance_mean"] = tr.mean(0)  # per condition, over seeds
                s["global_train_distance_std"] = tr.std(0)
                rows.append(
                    {
                        "algorithm": f"mdgps-{alg} (network, training conditions)",
                        "condition": "all",
                        "episodes": s["total_episodes"],
                        "final distance": f"{tr.mean():.4f} ± {tr.mean(1).std():.4f}",
                        "success": f"{np.mean(tr <= env.goal_radius):.0%}",
                    }
                )
        for j, c in enumerate(conditions):
            rows.append(
                {
                    "algorithm": alg,
                    "condition": c,
                    "episodes": ep,
                    "final distance": f"{final[:, j].mean():.4f} ± {final[:, j].std():.4f}",
                    "success": f"{succ[:, j].mean():.0%}",
                }
            )
        summary[alg] = s
    return summary, rows


def baseline_rows(baselines: dict) -> list:
    return [
        {
            "algorithm": f"{name} (substitute for {SUBSTITUTES[name]}), best of grid",
            "condition": "random",
            "episodes": int(b["best"]["episodes"][-1]),
            "final distance": f"{b['best']['final_distance'][-1]:.4f}",
        }
        for name, b in baselines.items()
    ]


def checks(cfg: PILQRExperiment, env, conditions, summary, results, baselines) -> dict:
    """E1: PILQR below the goal radius on every condition, LQR-FLM and PI² at least twice
    the radius on a hard condition; E3: the networks' success and their sample ratios
    against the baselines; E5: ρ_t and μ_t around first contact."""
    radius = float(env.goal_radius)
    out = {}
    hard = [j for j, c in enumerate(conditions) if c in env.hard_conditions]
    if "pilqr" in summary:
        out["pilqr_below_radius_all_conditions"] = bool(
            np.all(summary["pilqr"]["final_distance_mean"] < radius)
        )
    for alg in ("lqr_flm", "pi2"):
        if alg in summary and hard:
            out[f"{alg}_fails_a_hard_condition"] = bool(
                np.any(summary[alg]["final_distance_mean"][hard] >= 2 * radius)
            )
    if cfg.mdgps is not None:
        for alg in summary:
            out[f"mdgps_{alg}_network_success"] = summary[alg]["global_success_mean"]
    if "pilqr" in results:
        runs = results["pilqr"]
        rho = np.stack([r["rho"] for r in runs])
        out["pilqr_mean_rho_by_iteration"] = rho.mean(axis=(0, 2, 3))
        if env.contact_slice is not None:
            e5 = step_rule_at_contact(
                rho,
                np.stack([r["step_mult"] for r in runs]),
                np.stack([r["first_contact"] for r in runs]),
            )
            if cfg.local.step_rule == "constant":  # μ never moves: only ρ is informative
                e5 = {k: v for k, v in e5.items() if not k.startswith("mult_")}
            out["pilqr_step_rule_at_contact"] = e5
    if cfg.mdgps is not None and baselines:
        best_level = min(float(np.min(b["best"]["final_distance"])) for b in baselines.values())
        for alg in summary:
            level = summary[alg]["global_final_distance_mean"]
            entry = {"within_20pct_of_best_baseline": bool(level <= 1.2 * best_level)}
            for name, b in baselines.items():
                need = episodes_to_reach(b["best"], level)
                entry[f"{name}_episodes_to_reach"] = need
                entry[f"{name}_sample_ratio"] = need / summary[alg]["total_episodes"]
            out[f"mdgps_{alg}_vs_baselines"] = entry
        out["best_baseline_final_distance"] = best_level
    return out
