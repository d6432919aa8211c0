"""Plots of the articulation study (ch. 4): the strategy comparison on the door (Fig. 4.7)
and the model-type histograms before / after each action (Figs. 4.8–4.10)."""

import os

import matplotlib.pyplot as plt
import numpy as np

from perceptjax.io.plots import save_figure
from perceptjax.systems.articulation import MODEL_NAMES

__all__ = ["plot_all", "plot_comparison", "plot_histograms"]


def plot_comparison(outdir: str, comparison: dict) -> str:
    """Type entropy and P(rotational) per action, mean ± std over runs, per strategy."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for s, v in comparison.items():
        t = np.arange(v["h_type"].shape[1])
        for ax, key in zip(axes, ("h_type", "m_true"), strict=True):
            mu, sd = v[key].mean(0), v[key].std(0)
            ax.plot(t, mu, marker="o", label=s)
            ax.fill_between(t, mu - sd, mu + sd, alpha=0.2)
    axes[0].set_ylabel("entropy over model types [bits]")
    axes[1].set_ylabel("P(rotational)")
    for ax in axes:
        ax.set_xlabel("action")
        ax.legend()
    fig.suptitle("cabinet door: action-selection strategies (mean ± std)")
    return save_figure(fig, os.path.join(outdir, "strategies_door.png"))


def plot_histograms(outdir: str, name: str, runs: dict) -> str:
    """Stacked model-type fractions (mean over runs) before and after each action."""
    f = runs["fractions"].mean(0)  # [T+1, 4]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    bottom = np.zeros(f.shape[0])
    for m in range(4):
        ax.bar(np.arange(f.shape[0]), f[:, m], bottom=bottom, label=MODEL_NAMES[m])
        bottom += f[:, m]
    ax.set_xticks(np.arange(f.shape[0]), ["demo"] + [f"a{t}" for t in range(1, f.shape[0])])
    ax.set_ylabel("model-type fraction")
    ax.set_title(f"{name}: belief before/after each action (KL, mean over runs)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1, 1))
    fig.tight_layout()
    return save_figure(fig, os.path.join(outdir, f"types_{name}.png"))


def plot_all(outdir: str, comparison: dict, scenarios: dict) -> list[str]:
    """The comparison plot (if any comparison ran) and one histogram per scene."""
    plots = [plot_comparison(outdir, comparison)] if comparison else []
    return plots + [plot_histograms(outdir, s, v) for s, v in scenarios.items()]
