"""PILQR against LQR-FLM and PI² on MJX tasks (dissertation ch. 6, spec §4–§5, E1/E2/E5).

Protocol: for every seed and algorithm, one TVLG policy per condition starts from
``N(0, σ₀² I)``; each iteration rolls out ``samples`` episodes per condition (PI² may get
``pi2_sample_multiplier`` times as many, as in A.1.4), fits the dynamics with a GMM prior
over the condition's last ``prior_buffer`` trajectories (pooled over conditions with
``pool_prior``), and applies the algorithm's update (:mod:`perceptjax.control.pilqr`).
All conditions are vmapped into one jitted iteration.

Metrics per iteration and condition: the task's episode distance (pusher: block–goal and
reacher: fingertip–target at t = T; door: ``max(min_t θ_t + 1, 0)``), the fraction of
samples within the goal radius, the median first-contact step (the first step the
manipulated object moved), the mean episode cost, and for PILQR the residual share ρ_t
and the step multiplier μ_t over t (E5). With ``mdgps`` also the network's mean distance
and success fraction on ``test_episodes`` random starts.
Checks: E1's "PILQR below the goal radius on every condition" and "LQR-FLM and PI² at
least 2× the radius on a hard condition"; E5's ρ_t and μ_t at first contact against free
space (:func:`step_rule_at_contact`); the network's success fraction.

Usage::

    python experiments/pilqr.py                           # default: pusher, small budget
    python experiments/pilqr.py --config-name pilqr_paper  # 20 × 20 episodes, 3 seeds
    python experiments/pilqr.py task=reacher samples=3 pool_prior=true
    python experiments/pilqr.py --config-name pilqr_door   # door opening, 4 corners

Writes ``results.json``, ``table.txt``, PNG plots and ``checkpoints/`` (orbax, after every
iteration; re-running in the same folder resumes mid-run) into the Hydra run folder.
"""

import os
import sys
import time
import warnings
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
from perceptjax.control import mdgps, pilqr, rollout, tvlg  # noqa: E402
from perceptjax.envs.pusher import GOAL_RAMPS  # noqa: E402
from perceptjax.io import (  # noqa: E402
    CheckpointManager,
    Progress,
    ResultStore,
    format_table,
    save_figure,
    settings_hash,
    write_outputs,
)
from perceptjax.io.runtime import configure_jax  # noqa: E402
from perceptjax.learning import baselines as bl  # noqa: E402

TASKS = ("gripper_pusher", "reacher", "door_opening", "point_mass")


@dataclass(frozen=True)
class PILQRExperimentConfig:
    task: str = "gripper_pusher"
    algorithms: tuple = ("pilqr", "lqr_flm", "pi2")
    conditions: tuple | None = None  # None: all of the task's conditions
    iterations: int = 5
    samples: int = 10
    pi2_sample_multiplier: int = 1
    sigma0: float = 0.5
    pi2_epsilon: float = 1.0
    pi2_residual_kl_cap: bool = True  # PILQR: keep the PI² step on S̃ within ε (see pilqr)
    replay_margin: float | None = None  # PILQR: clip the model replay near the samples
    replay: str = "single"  # PILQR: Ŝ from one replay per sample, or "restart" at every x_t
    prior_buffer: int = 20
    prior_max_clusters: int = 20
    prior_em_iters: int = 100
    pool_prior: bool = False
    seeds: int = 1
    seed: int = 0
    horizon: int | None = None
    goal_ramp: str = "none"  # gripper pusher: block–goal weight constant, or 4 (t/T)^2
    step_base: tuple = (0.4, 0.2)  # PILQR / LQR-FLM KL step ε^base at t = 1 and t = T
    covariance_damping: float = 2.0  # PI² covariance damping exponent d
    mdgps: bool = False  # train a global network policy (MDGPS) with the local optimiser
    network_hidden: tuple = (32, 32)
    sgd_steps: int = 2000
    network_whitening: bool = False
    test_episodes: int = 300
    baselines: tuple = ()  # ppo, sac (brax.training; substitutes for TRPO, DDPG)
    ppo_episodes: int = 72_000
    sac_episodes: int = 12_000
    baseline_learning_rates: tuple = (3e-4,)
    baseline_batch_sizes: tuple = (64,)
    baseline_seeds: int = 1
    baseline_evals: int = 8
    sac_grad_updates: int | None = None  # per env step of the 64-env batch; None = 64 (UTD 1)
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
    for key in (
        "iterations",
        "samples",
        "seeds",
        "prior_buffer",
        "pi2_sample_multiplier",
        "prior_max_clusters",
        "prior_em_iters",
        "baseline_evals",
    ):
        if int(getattr(cfg, key)) < 1:
            raise ValueError(f"config key `{key}` must be >= 1; got {getattr(cfg, key)}")
    if cfg.samples < 2:
        raise ValueError(f"config key `samples` must be >= 2; got {cfg.samples}")
    for b in cfg.baselines:
        if b not in bl.ALGORITHMS:
            raise ValueError(
                f"config key `baselines` holds {b!r}; expected values in {bl.ALGORITHMS}"
            )
    if cfg.baselines and not cfg.mdgps:
        raise ValueError("config key `baselines` needs `mdgps: true` (network-policy comparison)")
    if not 0 < cfg.pi2_epsilon < np.log(cfg.samples):
        raise ValueError(
            f"config key `pi2_epsilon` must lie in (0, log samples) = (0, "
            f"{np.log(cfg.samples):.3g}); got {cfg.pi2_epsilon}"
        )
    if cfg.goal_ramp not in GOAL_RAMPS:
        raise ValueError(
            f"config key `goal_ramp` must be one of {GOAL_RAMPS}; got {cfg.goal_ramp!r}"
        )
    if cfg.goal_ramp != "none" and cfg.task != "gripper_pusher":
        warnings.warn(
            f"config key `goal_ramp` ({cfg.goal_ramp!r}) applies to the gripper pusher only; "
            f"ignored for task {cfg.task!r}",
            stacklevel=2,
        )
    if cfg.sigma0 <= 0:
        raise ValueError(f"config key `sigma0` must be > 0; got {cfg.sigma0}")
    learner_config(cfg, "pilqr")  # the learner's own checks (replay, step_base, damping)
    if cfg.sac_grad_updates is not None and int(cfg.sac_grad_updates) < 1:
        raise ValueError(
            f"config key `sac_grad_updates` must be null or >= 1; got {cfg.sac_grad_updates}"
        )
    return cfg


def learner_config(cfg: PILQRExperimentConfig, algorithm: str) -> pilqr.PILQRConfig:
    """The validated ``PILQRConfig`` of one algorithm's learner under ``cfg``."""
    return pilqr.PILQRConfig(
        algorithm=algorithm,
        pi2_epsilon=cfg.pi2_epsilon,
        residual_kl_cap=bool(cfg.pi2_residual_kl_cap),
        replay_margin=None if cfg.replay_margin is None else float(cfg.replay_margin),
        replay=cfg.replay,
        step_base=tuple(float(e) for e in cfg.step_base),
        covariance_damping=float(cfg.covariance_damping),
    ).validate()


def make_env(cfg: PILQRExperimentConfig):
    kw = {} if cfg.horizon is None else {"horizon": int(cfg.horizon)}
    if cfg.goal_ramp != "none" and cfg.task == "gripper_pusher":
        kw["goal_ramp"] = cfg.goal_ramp
    return envs.make(cfg.task, **kw)


def build_iteration(env, cfg, algorithm, conditions):
    """Jitted ``(carry, key) -> (carry, metrics)`` over all conditions.

    ``carry = (states, buffer, global_policy)``; the global policy is only updated (and the
    local KL reference replaced by its linearisation) when ``cfg.mdgps``.
    """
    M = len(conditions)
    N = cfg.samples * (cfg.pi2_sample_multiplier if algorithm == "pi2" else 1)
    T, n, m = env.horizon, env.state_size, env.action_size
    B = max(cfg.prior_buffer, N)
    K = dy.gmm_num_clusters(
        B * (T - 1) * (M if cfg.pool_prior else 1), max_clusters=cfg.prior_max_clusters
    )
    conf = learner_config(cfg, algorithm)
    cond_idx = jnp.asarray(conditions)
    obs_fn = env.policy_observation
    gcfg = mdgps.MDGPSConfig(
        hidden=tuple(cfg.network_hidden),
        sgd_steps=cfg.sgd_steps,
        normalize_observations=bool(cfg.network_whitening),
    )
    net, gp0 = mdgps.make_global_policy(
        jax.random.PRNGKey(cfg.seed), int(obs_fn(jnp.zeros(n)).shape[0]), m, gcfg
    )
    # The initial local policies are N(0, σ₀² I): fitting θ to them gives a zero mean (the
    # zero-initialised output layer) and Σ^π = σ₀² I.
    gp0 = gp0._replace(cov=cfg.sigma0**2 * gp0.cov, chol=cfg.sigma0 * gp0.chol)
    test_keys = jax.random.split(jax.random.PRNGKey(10_000 + cfg.seed), cfg.test_episodes)

    def evaluate_global(gp):
        """Mean final distance and success fraction (distance <= goal radius) of the
        deterministic network policy on the ``test_episodes`` random starts."""
        act = lambda o, x, t: mdgps.mean_action(net, gp, obs_fn(x))

        def one(k):
            x, _, _ = rollout.rollout_policy_fn(env, act, env.reset(k), T)
            return env.episode_distance(x)

        d = jax.vmap(one)(test_keys)
        return jnp.mean(d), jnp.mean(d <= env.goal_radius)

    def iterate(carry, key):
        states, buffer, gp = carry
        k_roll, k_gmm, k_sgd = jax.random.split(key, 3)
        keys = jax.random.split(k_roll, M)
        samples, _ = jax.vmap(lambda p, c, k: rollout.rollout(env, p, c, k, N))(
            states.policy, cond_idx, keys
        )
        # Ring buffer of the last B trajectories per condition (mask marks filled slots).
        bx, bu, count = buffer
        slots = (count + jnp.arange(min(N, B))) % B
        bx = bx.at[:, slots].set(samples.x[:, -B:])
        bu = bu.at[:, slots].set(samples.u[:, -B:])
        count = count + N
        filled = (jnp.arange(B) < count).astype(bx.dtype)
        mask_t = jnp.repeat(filled, T - 1)

        def gmm_for(xb, ub, k, mask):
            return dy.fit_gmm(k, dy.tuples(xb, ub), K, mask=mask, max_iters=cfg.prior_em_iters)

        if cfg.pool_prior:
            data_x = bx.reshape(M * B, T, n)
            data_u = bu.reshape(M * B, T, m)
            gmm = gmm_for(data_x, data_u, k_gmm, jnp.tile(mask_t, M))
            gmms = jax.tree.map(lambda a: jnp.broadcast_to(a, (M, *a.shape)), gmm)
        else:
            gmms = jax.vmap(gmm_for, in_axes=(0, 0, 0, None))(
                bx, bu, jax.random.split(k_gmm, M), mask_t
            )
        if cfg.mdgps:
            refs = jax.vmap(lambda xs: mdgps.linearize(net, gp, obs_fn, xs))(samples.x)
        else:
            refs = states.policy
        new, met = jax.vmap(lambda s, smp, g, r: pilqr.update(s, smp, env.cost, conf, g, r))(
            states, samples, gmms, refs
        )
        d_final = env.episode_distance(samples.x)
        met = {
            **met,
            "final_distance": jnp.mean(d_final, axis=1),
            "final_distance_std": jnp.std(d_final, axis=1),
            "success": jnp.mean(d_final <= env.goal_radius, axis=1),
            "first_contact": jnp.nanmedian(env.first_contact_step(samples.x), axis=1),
            "secondary": jnp.mean(env.secondary_metric(samples.x), axis=1),
        }
        if cfg.mdgps:
            gp, loss = mdgps.s_step(net, gp, obs_fn, samples.x, new.policy, k_sgd, gcfg)
            met["global_final_distance"], met["global_success"] = evaluate_global(gp)
            met["s_step_loss"] = loss
        return (new, (bx, bu, count), gp), met

    def init_carry():
        p = tvlg.init_policy(T, n, m, cfg.sigma0)
        st = pilqr.init_state(p)
        states = jax.tree.map(lambda a: jnp.broadcast_to(a, (M, *a.shape)), st)
        buffer = (jnp.zeros((M, B, T, n)), jnp.zeros((M, B, T, m)), jnp.zeros((), jnp.int32))
        return states, buffer, gp0

    return jax.jit(iterate), init_carry, N


HISTORY_KEYS = (
    "final_distance",
    "final_distance_std",
    "cost",
    "lqr_converged",
    "rho",
    "step_mult",
    "global_final_distance",
    "global_success",
    "success",
    "first_contact",
    "seconds",
    "secondary",
)


def _empty_history(iterations, M, T):
    return {
        "final_distance": np.full((iterations, M), np.nan),
        "final_distance_std": np.full((iterations, M), np.nan),
        "cost": np.full((iterations, M), np.nan),
        "lqr_converged": np.zeros((iterations, M)),
        "rho": np.full((iterations, M, T), np.nan),
        "step_mult": np.full((iterations, M, T), np.nan),
        "global_final_distance": np.full(iterations, np.nan),
        "global_success": np.full(iterations, np.nan),  # fraction of test episodes <= radius
        "success": np.full((iterations, M), np.nan),  # fraction of samples <= goal radius
        "first_contact": np.full((iterations, M), np.nan),  # median first-contact step
        "seconds": np.zeros(iterations),
        "secondary": np.full((iterations, M), np.nan),  # the env's secondary metric
    }


def run_unit(env, cfg, algorithm, seed, conditions, ckpt_dir, prog):
    """One (algorithm, seed) learning run. The learner state is checkpointed with orbax
    after every iteration and the per-iteration history written next to it, so a re-run in
    the same folder (also with more ``iterations``) resumes where it stopped."""
    iterate, init_carry, N = build_iteration(env, cfg, algorithm, conditions)
    carry = init_carry()
    M, T = len(conditions), env.horizon
    history = _empty_history(cfg.iterations, M, T)
    mgr = CheckpointManager(ckpt_dir, max_to_keep=1)
    hist_path = os.path.join(ckpt_dir, "history.npz")
    step, saved = mgr.restore_latest(carry)
    start = 0
    if step is not None and os.path.exists(hist_path):
        carry = jax.tree.map(jnp.asarray, saved)
        with np.load(hist_path) as old:
            start = min(int(step), cfg.iterations)
            for k in HISTORY_KEYS:
                if k in old:
                    history[k][:start] = old[k][:start]
        print(f"[pilqr] {algorithm} seed {seed}: resuming after iteration {start}")
        prog.update(start)
    key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), seed)
    for it in range(start, cfg.iterations):
        t0 = time.perf_counter()
        carry, met = iterate(carry, jax.random.fold_in(key, it))
        met = jax.tree.map(np.asarray, met)
        for c in range(M):
            pilqr.check_finite(
                {k: met[k][c] for k in met if k.startswith("finite")}, it + 1, conditions[c]
            )
        for k in (
            "final_distance",
            "final_distance_std",
            "cost",
            "rho",
            "step_mult",
            "lqr_converged",
            "success",
            "first_contact",
            "secondary",
        ):
            history[k][it] = met[k]
        if cfg.mdgps:
            history["global_final_distance"][it] = met["global_final_distance"]
            history["global_success"][it] = met["global_success"]
        history["seconds"][it] = time.perf_counter() - t0
        mgr.save(it + 1, carry)
        tmp = hist_path + ".tmp.npz"
        np.savez(tmp, **history)
        os.replace(tmp, hist_path)
        d = ", ".join(f"{v:.3f}" for v in met["final_distance"][:6])
        msg = f"{algorithm} seed {seed} it {it + 1}: final distance [{d}{', …' if M > 6 else ''}]"
        if cfg.mdgps:
            msg += (
                f" global {float(met['global_final_distance']):.4f}"
                f" (success {float(met['global_success']):.0%})"
            )
        prog.update(message=msg)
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
            c_last = h["first_contact"][-1, j] if "first_contact" in h else np.nan
            if np.isfinite(c_last):
                for ax in axes[:, j]:
                    ax.axvline(c_last + 1, color="r", ls="--", lw=1)  # first contact
            axes[0, j].set_title(f"condition {conditions[j]}: ρ_t")
            axes[1, j].set_title("step multiplier μ_t")
            axes[1, j].set_yscale("log")
            axes[1, j].set_xlabel("t")
        fig.tight_layout()
        paths.append(save_figure(fig, os.path.join(outdir, "step_rule.png")))
    return paths


SUBSTITUTES = {"ppo": "TRPO", "sac": "DDPG"}


def step_rule_at_contact(rho, mult, contact, window=3, gap=5):
    """Spec E5: does ρ_t peak, and the step multiplier μ_t dip, around first contact?

    ``rho``, ``mult`` [S, I, M, T] (seeds, iterations, conditions, time) and ``contact``
    [S, I, M] (median first-contact step of each iteration's samples, NaN where the object
    never moved). For every (seed, iteration, condition) whose contact step c satisfies
    ``gap + 1 <= c <= T - window - 1``, the contact window is t in [c − window, c + window],
    the free-space segment t < c − gap and the later segment t > c + gap. Returns the number
    of such cases, the fraction in which the window's mean ρ exceeds the free segment's (and
    μ is below it), the fraction in which it is a peak (above both the free and the later
    segment; a ρ_t that merely grows with t passes the first test, not this one), the means,
    and the median offset of argmax_t ρ_t from c.
    """
    rho, mult, contact = np.asarray(rho), np.asarray(mult), np.asarray(contact)
    if rho.ndim != 4 or mult.shape != rho.shape or contact.shape != rho.shape[:3]:
        raise ValueError(
            f"rho and mult must be [S, I, M, T] and contact [S, I, M]; got rho {rho.shape}, "
            f"mult {mult.shape}, contact {contact.shape}"
        )
    T = rho.shape[-1]
    r_win, r_free, m_win, m_free, offsets, peak = [], [], [], [], [], []
    for idx in np.ndindex(contact.shape):
        c = contact[idx]
        if not np.isfinite(c) or c < gap + 1 or c > T - window - 1:
            continue
        c = int(round(c))
        win = slice(c - window, c + window + 1)
        free = slice(0, c - gap)
        r, m = rho[idx], mult[idx]
        if not (np.all(np.isfinite(r)) and np.all(np.isfinite(m))):
            continue
        r_win.append(r[win].mean())
        r_free.append(r[free].mean())
        m_win.append(m[win].mean())
        m_free.append(m[free].mean())
        offsets.append(int(np.argmax(r)) - c)
        later = r[c + gap + 1 :]
        peak.append(r_win[-1] > r_free[-1] and (later.size == 0 or r_win[-1] > later.mean()))
    n = len(r_win)
    if n == 0:
        return {"cases": 0}
    r_win, r_free, m_win, m_free = map(np.asarray, (r_win, r_free, m_win, m_free))
    return {
        "cases": n,
        "rho_higher_at_contact": float(np.mean(r_win > r_free)),
        "rho_peak_at_contact": float(np.mean(peak)),
        "mult_lower_at_contact": float(np.mean(m_win < m_free)),
        "rho_contact_mean": float(r_win.mean()),
        "rho_free_mean": float(r_free.mean()),
        "mult_contact_mean": float(m_win.mean()),
        "mult_free_mean": float(m_free.mean()),
        "rho_argmax_offset_median": float(np.median(offsets)),
        "median_contact_step": float(np.nanmedian(contact)),
    }


def run_baseline(env, cfg, name, outdir, prog_log=print):
    """PPO or SAC over the learning-rate × batch-size grid and seeds; keeps every curve and
    the best configuration (lowest final distance at the end, averaged over seeds). Each
    finished grid point is checkpointed (orbax) so an interrupted sweep resumes."""
    store = ResultStore(os.path.join(outdir, "checkpoints", f"baseline_{name}"), "pilqr")
    episodes = cfg.ppo_episodes if name == "ppo" else cfg.sac_episodes
    curves = {}
    for lr in cfg.baseline_learning_rates:
        for bs in cfg.baseline_batch_sizes:
            runs = []
            for s in range(cfg.baseline_seeds):
                bcfg = bl.BaselineConfig(
                    algorithm=name,
                    episodes=int(episodes),
                    horizon=env.horizon,
                    learning_rate=float(lr),
                    batch_size=int(bs),
                    hidden=tuple(cfg.network_hidden),
                    grad_updates_per_step=cfg.sac_grad_updates,
                    num_evals=int(cfg.baseline_evals),
                    seed=cfg.seed + s,
                )
                # Every setting of the run (budget, network, update ratio, ...) is in the
                # hash, so a re-run with other settings never restores a stale curve.
                key = f"{name}_lr{lr}_bs{bs}_s{cfg.seed + s}_{cfg.task}_{settings_hash(bcfg)}"
                runs.append(
                    store.get_or_run(
                        key,
                        lambda bcfg=bcfg: bl.train_baseline(
                            env, bcfg, log=lambda m: prog_log(f"[pilqr] {m}")
                        ),
                    )
                )
            curves[f"lr={lr},batch={bs}"] = {
                "episodes": np.asarray(runs[0]["episodes"]),
                "final_distance": np.mean([r["final_distance"] for r in runs], axis=0),
                "seconds": float(np.sum([r["seconds"] for r in runs])),
            }
    store.close()
    best = min(curves, key=lambda k: curves[k]["final_distance"][-1])
    return {"grid": curves, "best_setting": best, "best": curves[best]}


def run_fingerprint(cfg: PILQRExperimentConfig) -> str:
    """Hash of the settings a learning run depends on (not ``iterations``, so a finished
    run can be extended); checkpoints of other settings in the same folder are not reused."""
    return settings_hash(
        cfg, ("iterations", "progress", "compilation_cache", "algorithms", "seeds")
    )


def _global_plot(outdir, cfg, results, baselines, num_conditions):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for alg, runs in results.items():
        g = np.stack([r["global_final_distance"] for r in runs])
        ep = runs[0]["episodes_per_condition"] * num_conditions
        ax.plot(ep, g.mean(0), marker="o", label=f"MDGPS-{alg}")
    for name, b in baselines.items():
        ax.plot(
            b["best"]["episodes"],
            b["best"]["final_distance"],
            marker="s",
            label=f"{name} ({SUBSTITUTES[name]} substitute)",
        )
    ax.set_xscale("log")
    ax.set_xlabel("training episodes (all conditions)")
    ax.set_ylabel(f"final distance, {cfg.test_episodes} test episodes [m]")
    ax.set_title(f"{cfg.task}: network policies")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, os.path.join(outdir, "network_policies.png"))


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
    fingerprint = run_fingerprint(cfg)
    for alg in cfg.algorithms:
        results[alg] = [
            run_unit(
                env,
                cfg,
                alg,
                s,
                conditions,
                os.path.join(outdir, "checkpoints", f"{alg}_seed{s}_{fingerprint}"),
                prog,
            )
            for s in range(cfg.seeds)
        ]
    radius = float(env.goal_radius)
    summary, rows = {}, []
    for alg, runs in results.items():
        final = np.stack([r["final_distance"][-1] for r in runs])  # [S, M]
        succ = np.stack([r["success"][-1] for r in runs])  # [S, M]
        summary[alg] = {
            "final_distance_mean": final.mean(0),
            "final_distance_std": final.std(0),
            "success_mean": succ.mean(0),  # fraction of the last iteration's samples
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
        if env.secondary_name:
            sec = np.stack([r["secondary"][-1] for r in runs])  # [S, M]
            summary[alg][f"{env.secondary_name}_mean"] = sec.mean(0)
            summary[alg][f"{env.secondary_name}_std"] = sec.std(0)
        if cfg.mdgps:
            g = np.stack([r["global_final_distance"] for r in runs])  # [S, I]
            summary[alg]["global_final_distance_mean"] = float(g[:, -1].mean())
            summary[alg]["global_final_distance_std"] = float(g[:, -1].std())
            gs = np.stack([r["global_success"] for r in runs])  # [S, I]
            summary[alg]["global_success_mean"] = float(gs[:, -1].mean())
            rows.append(
                {
                    "algorithm": f"mdgps-{alg} (network, {cfg.test_episodes} test episodes)",
                    "condition": "random",
                    "episodes": summary[alg]["total_episodes"],
                    "final distance": f"{g[:, -1].mean():.4f} ± {g[:, -1].std():.4f}",
                    "success": f"{gs[:, -1].mean():.0%}",
                }
            )
        for j, c in enumerate(conditions):
            rows.append(
                {
                    "algorithm": alg,
                    "condition": c,
                    "episodes": summary[alg]["episodes_per_condition"],
                    "final distance": f"{final[:, j].mean():.4f} ± {final[:, j].std():.4f}",
                    "success": f"{succ[:, j].mean():.0%}",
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
    if cfg.mdgps:
        for alg in summary:
            checks[f"mdgps_{alg}_network_success"] = summary[alg]["global_success_mean"]
    if "pilqr" in results:
        rho = np.stack([r["rho"] for r in results["pilqr"]])
        checks["pilqr_mean_rho_by_iteration"] = rho.mean(axis=(0, 2, 3))
        if env.contact_slice is not None:
            checks["pilqr_step_rule_at_contact"] = step_rule_at_contact(
                rho,
                np.stack([r["step_mult"] for r in results["pilqr"]]),
                np.stack([r["first_contact"] for r in results["pilqr"]]),
            )
    baselines = {}
    for name in cfg.baselines:
        baselines[name] = run_baseline(env, cfg, name, outdir, prog_log=print)
        b = baselines[name]
        rows.append(
            {
                "algorithm": f"{name} (substitute for {SUBSTITUTES[name]}), best of grid",
                "condition": "random",
                "episodes": int(b["best"]["episodes"][-1]),
                "final distance": f"{b['best']['final_distance'][-1]:.4f}",
            }
        )
    if cfg.mdgps and baselines:
        best_level = min(float(np.min(b["best"]["final_distance"])) for b in baselines.values())
        for alg in summary:
            level = summary[alg]["global_final_distance_mean"]
            entry = {"within_20pct_of_best_baseline": bool(level <= 1.2 * best_level)}
            for name, b in baselines.items():
                need = bl.episodes_to_reach(b["best"], level)
                entry[f"{name}_episodes_to_reach"] = need
                entry[f"{name}_sample_ratio"] = need / summary[alg]["total_episodes"]
            checks[f"mdgps_{alg}_vs_baselines"] = entry
        checks["best_baseline_final_distance"] = best_level
    plots = _plots(outdir, cfg.task, conditions, results, env.horizon, radius)
    if cfg.mdgps:
        plots.append(_global_plot(outdir, cfg, results, baselines, len(conditions)))
    out = {
        "config": cfg.__dict__,
        "task": cfg.task,
        "conditions": conditions,
        "goal_radius": radius,
        "summary": summary,
        "history": {alg: runs for alg, runs in results.items()},
        "baselines": baselines,
        "checks": checks,
        "plots": plots,
        "seconds": time.perf_counter() - t_start,
    }
    table = format_table(rows, ["algorithm", "condition", "episodes", "final distance", "success"])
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
