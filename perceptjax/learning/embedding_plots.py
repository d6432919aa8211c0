"""Plots of the point-mass skill-embedding study (Fig. 8.2, 8.3 and the E8 diagnostics)."""

import os

import numpy as np

from perceptjax.io.plots import save_figure

__all__ = ["plot_all"]

_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")


def _goals(ax, variant: str, radius: float = 0.2):
    from matplotlib.patches import Circle

    from perceptjax.envs.goal_point_mass import GoalPointMass

    env = GoalPointMass(variant, horizon=1, goal_radius=radius)
    for g in np.asarray(env.goal_points):
        ax.add_patch(Circle(g, env.goal_radius, color="0.85", zorder=0))
    ax.set_aspect("equal")
    ax.set_xlim(-2.5, 2.5)
    ax.set_ylim(-2.5, 2.5)


def _trajectories(ax, result, title):
    pos, tasks = np.asarray(result["positions"]), np.asarray(result["tasks"])
    for p, t in zip(pos, tasks, strict=True):
        ax.plot(p[:, 0], p[:, 1], color=_COLORS[int(t) % len(_COLORS)], lw=0.8, alpha=0.8)
    ax.set_title(title, fontsize=9)


def plot_all(outdir: str, cfg, results: dict) -> list[str]:
    """Writes the figures of the runs present into ``outdir``; returns their file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seed = cfg.seeds[0]
    files = []
    # Fig. 8.2: PM-2 trajectories and inference error, with / without the inference term
    pm2 = [r for r in ("e1_reg", "e1_noreg") if r in cfg.runs]
    if pm2:
        fig, axes = plt.subplots(1, len(pm2) + 1, figsize=(4 * (len(pm2) + 1), 3.6))
        for ax, run in zip(axes, pm2, strict=False):
            _goals(ax, "pm2", cfg.goal_radius)
            _trajectories(ax, results[(seed, run)], f"{run}: 10 z per task (seed {seed})")
        ax = axes[-1]
        for i, run in enumerate(pm2):
            curves = np.stack([np.asarray(results[(s, run)]["error_curve"]) for s in cfg.seeds])
            ax.plot(curves.mean(0), color=_COLORS[i], label=run)
            prior = np.nanmean([results[(s, run)]["prior_error"] for s in cfg.seeds])
            if np.isfinite(prior):
                ax.axhline(prior, color=_COLORS[i], ls=":", lw=0.8)
        ax.set_xlabel("step")
        ax.set_ylabel("|E q(z | a, s^H) − z|")
        ax.set_title("inference error (dotted: E|z − μ_t|)", fontsize=9)
        ax.legend(fontsize=8)
        files.append(save_figure(fig, os.path.join(outdir, "pm2_embedding.png")))
        plt.close(fig)
    # Fig. 8.3: PM-4 (Bernoulli vs Gaussian) and the PM-dup KL curves
    panels = [r for r in ("e2_bernoulli", "e2_gaussian") if r in cfg.runs]
    dup = "e3_dup" in cfg.runs
    if panels or dup:
        n = len(panels) + int(dup)
        fig, axes = plt.subplots(1, n, figsize=(4 * n, 3.6), squeeze=False)
        axes = axes[0]
        for ax, run in zip(axes, panels, strict=False):
            _goals(ax, "pm4", cfg.goal_radius)
            r = results[(seed, run)]
            for p in np.asarray(r["coverage_positions"]):
                ax.plot(p[:, 0], p[:, 1], color="tab:blue", lw=0.5, alpha=0.5)
            share = ", ".join(f"{v:.0%}" for v in np.asarray(r["coverage"]))
            ax.set_title(f"{run}: goal shares {share}", fontsize=9)
        if dup:
            ax = axes[-1]
            for j, label in ((1, "KL(p1‖p2)"), (2, "KL(p1‖p3), t3 ≡ t1"), (3, "KL(p1‖p4)")):
                for s in cfg.seeds:
                    h = results[(s, "e3_dup")]["history"]
                    ep = np.asarray(h["episodes"])
                    ax.plot(
                        ep,
                        np.asarray(h[f"kl_0_{j}"]),
                        color=_COLORS[j],
                        lw=0.9,
                        label=label if s == seed else None,
                    )
            ax.set_xlabel("training episodes")
            ax.set_ylabel("KL")
            ax.set_title("PM-dup embedding KL", fontsize=9)
            ax.legend(fontsize=8)
        files.append(save_figure(fig, os.path.join(outdir, "pm4_pmdup.png")))
        plt.close(fig)
    # E8 off-policy health and learning curves
    keys = (
        ("episode_return", "episode return"),
        ("td_error", "TD error"),
        ("mean_c", "mean c_k"),
        ("held_out_log_q", "held-out log q"),
    )
    fig, axes = plt.subplots(1, len(keys), figsize=(4 * len(keys), 3.2))
    for ax, (k, label) in zip(axes, keys, strict=True):
        for i, run in enumerate(cfg.runs):
            for s in cfg.seeds:
                h = results[(s, run)]["history"]
                ax.plot(
                    np.asarray(h["episodes"]),
                    np.asarray(h[k]),
                    color=_COLORS[i % 5],
                    lw=0.8,
                    label=run if s == seed else None,
                )
        ax.set_xlabel("training episodes")
        ax.set_title(label, fontsize=9)
    axes[0].legend(fontsize=7)
    files.append(save_figure(fig, os.path.join(outdir, "training.png")))
    plt.close(fig)
    return [os.path.basename(f) for f in files]
