"""Plots of the ch. 6 GPS experiments (matplotlib, PNG into the run folder)."""

import os

import numpy as np

from perceptjax.io.plots import plt, save_figure
from perceptjax.learning.baselines import SUBSTITUTES

__all__ = ["learning_curves", "network_policies", "step_rule"]


def learning_curves(
    outdir, task, conditions, results, radius, label: str = "final distance [m]"
) -> str:
    """The task metric (``label``: its axis label) over episodes per condition, mean ± std
    over seeds, one line per algorithm; ``results[alg]`` is a list (seeds) of histories."""
    M = len(conditions)
    fig, axes = plt.subplots(1, M, figsize=(3.6 * M, 3.2), squeeze=False)
    for alg, runs in results.items():
        d = np.stack([r["final_distance"] for r in runs])  # [S, I, M]
        ep = runs[0]["episodes_per_condition"]
        for j in range(M):
            mean, std = d[:, :, j].mean(0), d[:, :, j].std(0)
            axes[0, j].plot(ep, mean, marker="o", label=alg)
            axes[0, j].fill_between(ep, mean - std, mean + std, alpha=0.2)
    for j, c in enumerate(conditions):
        ax = axes[0, j]
        ax.axhline(radius, color="k", ls=":", lw=1)
        ax.set_title(f"{task} condition {c}")
        ax.set_xlabel("episodes per condition")
        ax.set_ylabel(label)
    axes[0, 0].legend(fontsize=8)
    return save_figure(fig, os.path.join(outdir, "learning_curves.png"))


def step_rule(outdir, conditions, history) -> str:
    """PILQR's residual share ρ_t and step multiplier μ_t over t, one line per iteration
    (colour: iteration), the last iteration's first-contact step marked (E5)."""
    M = len(conditions)
    fig, axes = plt.subplots(2, M, figsize=(3.6 * M, 5.0), squeeze=False)
    rho, mult = history["rho"], history["step_mult"]  # [I, M, T]
    t = np.arange(1, rho.shape[-1] + 1)
    for j in range(M):
        for it in range(rho.shape[0]):
            col = plt.cm.viridis(it / max(1, rho.shape[0] - 1))
            axes[0, j].plot(t, rho[it, j], color=col, lw=1)
            axes[1, j].plot(t, mult[it, j], color=col, lw=1)
        c_last = history["first_contact"][-1, j]
        if np.isfinite(c_last):
            for ax in axes[:, j]:
                ax.axvline(c_last + 1, color="r", ls="--", lw=1)  # first contact
        axes[0, j].set_title(f"condition {conditions[j]}: ρ_t")
        axes[1, j].set_title("step multiplier μ_t")
        axes[1, j].set_yscale("log")
        axes[1, j].set_xlabel("t")
    return save_figure(fig, os.path.join(outdir, "step_rule.png"))


def network_policies(
    outdir,
    task,
    results,
    baselines,
    num_conditions,
    test_episodes,
    label: str = "final distance [m]",
) -> str:
    """MDGPS networks' test metric (``label``: the task metric's axis label) over training
    episodes against the baselines' best learning curves; dashed, where recorded, the
    networks' metric from the training conditions."""
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for alg, runs in results.items():
        g = np.stack([r["global_final_distance"] for r in runs])
        ep = runs[0]["episodes_per_condition"] * num_conditions
        (line,) = ax.plot(ep, g.mean(0), marker="o", label=f"MDGPS-{alg}")
        if all("global_train_distance" in r for r in runs):
            tr = np.stack([np.mean(r["global_train_distance"], axis=-1) for r in runs])
            ax.plot(
                ep,
                tr.mean(0),
                ls="--",
                color=line.get_color(),
                label=f"MDGPS-{alg}, training conditions",
            )
    for name, b in baselines.items():
        ax.plot(
            b["best"]["episodes"],
            b["best"]["final_distance"],
            marker="s",
            label=f"{name} ({SUBSTITUTES[name]} substitute)",
        )
    ax.set_xscale("log")
    ax.set_xlabel("training episodes (all conditions)")
    ax.set_ylabel(label)
    ax.set_title(f"{task}: network policies, mean of {test_episodes} test episodes", fontsize=10)
    ax.legend(fontsize=8)
    return save_figure(fig, os.path.join(outdir, "network_policies.png"))
