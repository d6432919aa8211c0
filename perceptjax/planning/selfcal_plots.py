"""Plots of the self-calibration study (dissertation ch. 2): RMSE over time (Fig. 2.1
style), 3-D trajectories, the Fig. 2.4 bars, the Fig. 2.2 / 2.3 scatters and the waypoint
task. Each function writes PNG files into ``outdir`` and returns their names."""

import os

import numpy as np

from perceptjax.io.plots import bar_comparison, save_figure, time_series_band
from perceptjax.planning import selfcal as sc

__all__ = ["plot_study", "plot_waypoint"]


def plot_study(outdir: str, problem, reps: dict, evals: dict, fig22, fig23, fig24) -> list:
    """The main study's figures. ``reps``: name → weights; ``evals``: name →
    :class:`~perceptjax.planning.selfcal.EkfEvaluation`; ``fig22`` / ``fig23``: label →
    scatter points; ``fig24``: name → summary."""
    import matplotlib.pyplot as plt  # after perceptjax.io.plots chose the Agg backend

    files = []
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for ax, (name, unit) in zip(
        axes, [("b_omega", "rad/s"), ("b_a", "m/s²"), ("p_ip", "m")], strict=True
    ):
        for traj in ("figure-eight", "star", "ours"):
            time_series_band(ax, evals[traj].times, evals[traj].rmse[name], label=traj)
        ax.set_title(f"RMSE {name}")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(unit)
        ax.set_yscale("log")
        ax.legend()
    files.append(_save(fig, outdir, "rmse_over_time.png"))

    fig = plt.figure(figsize=(12, 4))
    t = problem.grid(0.05)
    for k, name in enumerate(("ours", "star", "figure-eight")):
        ax = fig.add_subplot(1, 3, k + 1, projection="3d")
        p = np.asarray(sc.flat_states(problem.space, np.asarray(reps[name]), t).position)
        ax.plot(p[:, 0], p[:, 1], p[:, 2])
        ax.set_title(name)
    files.append(_save(fig, outdir, "trajectories_3d.png"))

    names = list(fig24)
    fig, axes = plt.subplots(1, 4, figsize=(16, 4))
    for ax, (state, stat) in zip(
        axes,
        [("p_ip", "integrated"), ("p_ip", "final"), ("b_a", "integrated"), ("b_a", "final")],
        strict=True,
    ):
        bar_comparison(
            ax,
            names,
            [fig24[n][state][f"{stat}_mean"] for n in names],
            [fig24[n][state][f"{stat}_std"] for n in names],
            title=f"{stat} RMSE {state}",
        )
    files.append(_save(fig, outdir, "comparison_bars.png"))

    for fname, pts, own_cost in (
        ("fig22_scatter.png", fig22, True),
        ("fig23_scatter.png", fig23, False),
    ):
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        for ax, state in zip(axes, ("b_a", "p_ip"), strict=True):
            for label, ps in pts.items():
                c = "cost_S2" if (own_cost and label.endswith("S2")) else "cost_S1"
                ax.scatter([p[c] for p in ps], [p[f"final_{state}"] for p in ps], label=label)
            ax.set_xlabel("cost (own objective)")
            ax.set_ylabel(f"final RMSE {state}")
            ax.legend()
        files.append(_save(fig, outdir, fname))
    return files


def plot_waypoint(outdir: str, problem, lams: dict, evals: dict) -> list:
    """Table 2.1's trajectories (``lams``: label → weights) and their p_ip RMSE."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(12, 4))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    t = problem.grid(0.05)
    for label, lam in lams.items():
        p = np.asarray(sc.flat_states(problem.space, np.asarray(lam), t).position)
        ax.plot(p[:, 0], p[:, 1], p[:, 2], label=label)
    ax.legend()
    ax2 = fig.add_subplot(1, 2, 2)
    for label, ev in evals.items():
        time_series_band(ax2, ev.times, ev.rmse["p_ip"], label=f"{label} p_ip")
    ax2.set_yscale("log")
    ax2.set_xlabel("t [s]")
    ax2.legend()
    return [_save(fig, outdir, "waypoint.png")]


def _save(fig, outdir: str, name: str) -> str:
    save_figure(fig, os.path.join(outdir, name))
    return name
