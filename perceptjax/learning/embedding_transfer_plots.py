"""Plots of the manipulation transfer study (Fig. 8.4 right, Fig. 8.5)."""

import os

import numpy as np

from perceptjax.io.plots import save_figure

__all__ = ["plot_all"]

_COLORS = {
    "ours": "tab:red",
    "no_inference": "k",
    "task_selection": "tab:blue",
    "from_scratch": "tab:green",
}


def plot_all(outdir: str, cfg, pre: dict, trans: dict) -> list[str]:
    """Writes the transfer learning curves and the E7 coverage plot into ``outdir``;
    returns their file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from perceptjax.envs.manipulation import CENTER, CONTAINER

    files = []
    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    per = int(cfg.transfer.num_envs) * int(cfg.transfer.collect_steps) / int(cfg.horizon)
    for m in cfg.methods:
        curves = np.array(
            [np.asarray(trans[(s, m)]["history"]["episode_return"]) for s in cfg.seeds]
        )
        x = (np.arange(curves.shape[1]) + 1) * per
        mean = curves.mean(0)
        ax.plot(x, mean, color=_COLORS[m], label=m)
        if len(cfg.seeds) > 1:
            ax.fill_between(x, curves.min(0), curves.max(0), color=_COLORS[m], alpha=0.15)
    ax.set_xlabel("transfer episodes")
    ax.set_ylabel("episode return")
    ax.set_title(f"{cfg.scene}: transfer (Fig. 8.5)", fontsize=9)
    ax.legend(fontsize=8)
    files.append(f"transfer_{cfg.scene}.png")
    save_figure(fig, os.path.join(outdir, files[-1]))

    latent = [m for m in ("ours", "no_inference") if m in cfg.methods]
    if latent:
        fig, axes = plt.subplots(1, len(latent), figsize=(4 * len(latent), 4), squeeze=False)
        cx, cy = CENTER
        h = CONTAINER / 2
        for ax, m in zip(axes[0], latent, strict=True):
            for s in cfg.seeds:
                for b in np.asarray(pre[(s, m)]["coverage_block"]):
                    ax.plot(b[:, 0], b[:, 1], color=_COLORS[m], lw=0.8, alpha=0.7)
                    lifted = b[:, 2] >= 0.125
                    ax.plot(b[lifted, 0], b[lifted, 1], ".", color="tab:orange", ms=3)
            ax.plot(
                [cx - h, cx + h, cx + h, cx - h, cx - h],
                [cy - h, cy - h, cy + h, cy + h, cy - h],
                color="0.6",
                lw=1,
            )
            ax.set_aspect("equal")
            ax.set_title(f"{m}: block paths, z from the marginal", fontsize=9)
        files.append(f"coverage_{cfg.scene}.png")
        save_figure(fig, os.path.join(outdir, files[-1]))
    return files
