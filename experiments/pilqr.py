"""PILQR against LQR-FLM and PI² on MJX tasks (dissertation ch. 6, spec §4–§5, E1/E2/E5).

Protocol: for every seed and algorithm, one TVLG policy per condition starts from
``N(0, σ₀² I)``; each iteration rolls out ``samples`` episodes per condition (PI² may get
``pi2_sample_multiplier`` times as many, as in A.1.4), fits the dynamics with a GMM prior
over the condition's last ``prior_buffer`` trajectories (pooled over conditions with
``pool_prior``), and applies the algorithm's update (:mod:`perceptjax.control.pilqr`).
All conditions are vmapped into one jitted iteration.

Metrics per iteration and condition: the task's final distance at t = T (pusher:
block–goal; reacher: fingertip–target), the mean episode cost, and for PILQR the
residual share ρ_t and the step multiplier μ_t over t (E5). Checks: E1's "PILQR below the
goal radius on every condition" and "LQR-FLM and PI² at least 2× the radius on a hard
condition".

Usage::

    python experiments/pilqr.py                           # default: pusher, small budget
    python experiments/pilqr.py --config-name pilqr_paper  # 20 × 20 episodes, 3 seeds
    python experiments/pilqr.py task=reacher samples=3 pool_prior=true

Writes ``results.json``, ``table.txt``, PNG plots and ``checkpoints/`` (orbax, after every
iteration; re-running in the same folder resumes mid-run) into the Hydra run folder.
"""

import os
import sys
import time
from dataclasses import dataclass

import hydra
import jax
import jax.numpy as jnp
import numpy as np
from omegaconf import DictConfig, OmegaConf

sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..")))

from experiments.selfcal import parse_config  # noqa: E402
from perceptjax import envs  # noqa: E402
from perceptjax.control import dynamics as dy  # noqa: E402
from perceptjax.control import pilqr, rollout, tvlg  # noqa: E402
from perceptjax.io import (  # noqa: E402
    CheckpointManager,
    Progress,
    format_table,
    save_figure,
    write_outputs,
)
from perceptjax.io.runtime import configure_jax  # noqa: E402

TASKS = ("gripper_pusher", "reacher", "point_mass")


@dataclass(frozen=True)
class PILQRExperimentConfig:
    task: str = "gripper_pusher"
    algorithms: tuple = ("pilqr", "lqr_flm", "pi2")
    conditions: tuple | None = None  # None: all of the task's conditions
    iterations: int = 5
    samples: int = 10
    pi2_sample_multiplier: int = 1
    sigma0: float = 0.5
    prior_buffer: int = 20
    pool_prior: bool = False
    seeds: int = 1
    seed: int = 0
    horizon: int | None = None
    compilation_cache: bool = True
    progress: bool = True


def check_config(cfg: PILQRExperimentConfig) -> PILQRExperimentConfig:
    if cfg.task not in TASKS:
        raise ValueError(f"config key `task` must be one of {TASKS}; got {cfg.task!r}")
    for a in cfg.algorithms:
        if a not in pilqr.ALGORITHMS:
            raise ValueError(
                f"config key `algorithms` holds {a!r}; expected values in {pilqr.ALGORITHMS}"
            )
    for key in ("iterations", "samples", "seeds", "prior_buffer", "pi2_sample_multiplier"):
        if int(getattr(cfg, key)) < 1:
            raise ValueError(f"config key `{key}` must be >= 1; got {getattr(cfg, key)}")
    if cfg.samples < 2:
        raise ValueError(f"config key `samples` must be >= 2; got {cfg.samples}")
    if cfg.sigma0 <= 0:
        raise ValueError(f"config key `sigma0` must be > 0; got {cfg.sigma0}")
    return cfg


def make_env(cfg: PILQRExperimentConfig):
    kw = {} if cfg.horizon is None else {"horizon": int(cfg.horizon)}
    return envs.make(cfg.task, **kw)


def build_iteration(env, cfg, algorithm, conditions):
    """Jitted ``(states, buffer, key) -> (states, buffer, metrics)`` over all conditions."""
    M = len(conditions)
    N = cfg.samples * (cfg.pi2_sample_multiplier if algorithm == "pi2" else 1)
    T, n, m = env.horizon, env.state_size, env.action_size
    B = max(cfg.prior_buffer, N)
    K = dy.gmm_num_clusters(B * (T - 1) * (M if cfg.pool_prior else 1))
    conf = pilqr.PILQRConfig(algorithm=algorithm)
    cond_idx = jnp.asarray(conditions)

    def iterate(states, buffer, key):
        k_roll, k_gmm = jax.random.split(key)
        keys = jax.random.split(k_roll, M)
        samples, _ = jax.vmap(lambda p, c, k: rollout.rollout(env, p, c, k, N))(
            states.policy, cond_idx, keys
        )
        # Ring buffer of the last B trajectories per condition (mask marks filled slots).
        bx, bu, count = buffer
        slots = (count + jnp.arange(N)) % B
        bx = bx.at[:, slots].set(samples.x[:, -B:] if N > B else samples.x)
        bu = bu.at[:, slots].set(samples.u[:, -B:] if N > B else samples.u)
        count = count + N
        filled = (jnp.arange(B) < count).astype(bx.dtype)
        mask_t = jnp.repeat(filled, T - 1)

        def gmm_for(xb, ub, k, mask):
            return dy.fit_gmm(k, dy.tuples(xb, ub), K, mask=mask)

        if cfg.pool_prior:
            data_x = bx.reshape(M * B, T, n)
            data_u = bu.reshape(M * B, T, m)
            gmm = gmm_for(data_x, data_u, k_gmm, jnp.tile(mask_t, M))
            gmms = jax.tree.map(lambda a: jnp.broadcast_to(a, (M, *a.shape)), gmm)
        else:
            gmms = jax.vmap(gmm_for, in_axes=(0, 0, 0, None))(
                bx, bu, jax.random.split(k_gmm, M), mask_t
            )
        new, met = jax.vmap(lambda s, smp, g: pilqr.update(s, smp, env.cost, conf, g))(
            states, samples, gmms
        )
        met = {
            **met,
            "final_distance": jnp.mean(env.distance(samples.x[:, :, -1]), axis=1),
            "final_distance_std": jnp.std(env.distance(samples.x[:, :, -1]), axis=1),
        }
        return new, (bx, bu, count), met

    def init_state():
        p = tvlg.init_policy(T, n, m, cfg.sigma0)
        st = pilqr.init_state(p, n)
        states = jax.tree.map(lambda a: jnp.broadcast_to(a, (M, *a.shape)), st)
        buffer = (jnp.zeros((M, B, T, n)), jnp.zeros((M, B, T, m)), jnp.zeros((), jnp.int32))
        return states, buffer

    return jax.jit(iterate), init_state, N


def run_unit(env, cfg, algorithm, seed, conditions, ckpt_dir, prog):
    """One (algorithm, seed) learning run, checkpointed after every iteration."""
    iterate, init_state, N = build_iteration(env, cfg, algorithm, conditions)
    states, buffer = init_state()
    M = len(conditions)
    history = {
        "final_distance": np.zeros((cfg.iterations, M)),
        "final_distance_std": np.zeros((cfg.iterations, M)),
        "cost": np.zeros((cfg.iterations, M)),
        "rho": np.zeros((cfg.iterations, M, env.horizon)),
        "step_mult": np.zeros((cfg.iterations, M, env.horizon)),
        "lqr_converged": np.zeros((cfg.iterations, M)),
        "seconds": np.zeros(cfg.iterations),
    }
    abstract = {"states": states, "buffer": buffer, "history": history, "done": np.zeros((), int)}
    mgr = CheckpointManager(ckpt_dir, max_to_keep=1)
    step, saved = mgr.restore_latest(abstract)
    start = 0
    if step is not None:
        states, buffer, history = saved["states"], saved["buffer"], saved["history"]
        states = jax.tree.map(jnp.asarray, states)
        buffer = jax.tree.map(jnp.asarray, buffer)
        start = int(saved["done"])
        print(f"[pilqr] {algorithm} seed {seed}: resuming after iteration {start}")
        prog.update(start)
    key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), seed)
    for it in range(start, cfg.iterations):
        t0 = time.perf_counter()
        states, buffer, met = iterate(states, buffer, jax.random.fold_in(key, it))
        met = jax.tree.map(np.asarray, met)
        for c in range(M):
            pilqr.check_finite({k: v[c] for k, v in met.items()}, it + 1, conditions[c])
        for k in ("final_distance", "final_distance_std", "cost", "rho", "step_mult"):
            history[k][it] = met[k]
        history["lqr_converged"][it] = met["lqr_converged"]
        history["seconds"][it] = time.perf_counter() - t0
        mgr.save(
            it + 1,
            {"states": states, "buffer": buffer, "history": history, "done": np.asarray(it + 1)},
        )
        d = ", ".join(f"{v:.3f}" for v in met["final_distance"])
        prog.update(message=f"{algorithm} seed {seed} it {it + 1}: final distance [{d}]")
    mgr.close()
    history["episodes_per_condition"] = N * np.arange(1, cfg.iterations + 1)
    return history


def _plots(outdir, task, conditions, results, horizon, radius):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    M = len(conditions)
    fig, axes = plt.subplots(1, M, figsize=(3.6 * M, 3.2), squeeze=False)
    for alg, runs in results.items():
        d = np.stack([r["final_distance"] for r in runs])  # [S, I, M]
        ep = runs[0]["episodes_per_condition"]
        for j in range(M):
            ax = axes[0, j]
            mean, std = d[:, :, j].mean(0), d[:, :, j].std(0)
            ax.plot(ep, mean, marker="o", label=alg)
            ax.fill_between(ep, mean - std, mean + std, alpha=0.2)
    for j, c in enumerate(conditions):
        ax = axes[0, j]
        ax.axhline(radius, color="k", ls=":", lw=1)
        ax.set_title(f"{task} condition {c}")
        ax.set_xlabel("episodes per condition")
        ax.set_ylabel("final distance [m]")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    paths.append(save_figure(fig, os.path.join(outdir, "learning_curves.png")))
    if "pilqr" in results:
        h = results["pilqr"][0]
        fig, axes = plt.subplots(2, M, figsize=(3.6 * M, 5.0), squeeze=False)
        t = np.arange(1, horizon + 1)
        for j in range(M):
            for it in range(h["rho"].shape[0]):
                col = plt.cm.viridis(it / max(1, h["rho"].shape[0] - 1))
                axes[0, j].plot(t, h["rho"][it, j], color=col, lw=1)
                axes[1, j].plot(t, h["step_mult"][it, j], color=col, lw=1)
            axes[0, j].set_title(f"condition {conditions[j]}: ρ_t")
            axes[1, j].set_title("step multiplier μ_t")
            axes[1, j].set_yscale("log")
            axes[1, j].set_xlabel("t")
        fig.tight_layout()
        paths.append(save_figure(fig, os.path.join(outdir, "step_rule.png")))
    return paths


def run(cfg: PILQRExperimentConfig, outdir: str) -> dict:
    configure_jax(cfg.compilation_cache)
    t_start = time.perf_counter()
    env = make_env(cfg)
    conditions = list(range(env.num_conditions)) if cfg.conditions is None else list(cfg.conditions)
    for c in conditions:
        if not 0 <= int(c) < env.num_conditions:
            raise ValueError(
                f"config key `conditions` holds {c}; {cfg.task} has {env.num_conditions}"
            )
    prog = Progress("pilqr", len(cfg.algorithms) * cfg.seeds * cfg.iterations, enabled=cfg.progress)
    results = {}
    for alg in cfg.algorithms:
        results[alg] = [
            run_unit(
                env,
                cfg,
                alg,
                s,
                conditions,
                os.path.join(outdir, "checkpoints", f"{alg}_seed{s}"),
                prog,
            )
            for s in range(cfg.seeds)
        ]
    radius = float(env.goal_radius)
    summary, rows = {}, []
    for alg, runs in results.items():
        final = np.stack([r["final_distance"][-1] for r in runs])  # [S, M]
        summary[alg] = {
            "final_distance_mean": final.mean(0),
            "final_distance_std": final.std(0),
            "episodes_per_condition": int(runs[0]["episodes_per_condition"][-1]),
            "total_episodes": int(runs[0]["episodes_per_condition"][-1]) * len(conditions),
            "seconds_per_iteration": float(
                np.mean(
                    [
                        r["seconds"][1:].mean() if len(r["seconds"]) > 1 else r["seconds"][0]
                        for r in runs
                    ]
                )
            ),
        }
        for j, c in enumerate(conditions):
            rows.append(
                {
                    "algorithm": alg,
                    "condition": c,
                    "episodes": summary[alg]["episodes_per_condition"],
                    "final distance": f"{final[:, j].mean():.4f} ± {final[:, j].std():.4f}",
                }
            )
    hard = [j for j, c in enumerate(conditions) if c in getattr(envs.pusher, "HARD", ())]
    checks = {}
    if "pilqr" in summary:
        checks["pilqr_below_radius_all_conditions"] = bool(
            np.all(summary["pilqr"]["final_distance_mean"] < radius)
        )
    for alg in ("lqr_flm", "pi2"):
        if alg in summary and hard and cfg.task == "gripper_pusher":
            checks[f"{alg}_fails_a_hard_condition"] = bool(
                np.any(summary[alg]["final_distance_mean"][hard] >= 2 * radius)
            )
    if "pilqr" in results:
        rho = np.stack([r["rho"] for r in results["pilqr"]])
        checks["pilqr_mean_rho_by_iteration"] = rho.mean(axis=(0, 2, 3))
    plots = _plots(outdir, cfg.task, conditions, results, env.horizon, radius)
    out = {
        "config": cfg.__dict__,
        "task": cfg.task,
        "conditions": conditions,
        "goal_radius": radius,
        "summary": summary,
        "history": {alg: runs for alg, runs in results.items()},
        "checks": checks,
        "plots": plots,
        "seconds": time.perf_counter() - t_start,
    }
    table = format_table(rows, ["algorithm", "condition", "episodes", "final distance"])
    write_outputs(outdir, "pilqr", out, table)
    return out


@hydra.main(config_path="../configs", config_name="pilqr", version_base="1.3")
def main(raw: DictConfig) -> None:
    cfg = check_config(
        parse_config(OmegaConf.to_container(raw, resolve=True), PILQRExperimentConfig)
    )
    outdir = hydra.core.hydra_config.HydraConfig.get().runtime.output_dir
    run(cfg, outdir)


if __name__ == "__main__":
    main()
