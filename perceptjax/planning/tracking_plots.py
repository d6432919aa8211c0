"""Plots of the tracking study (dissertation ch. 3): error and covariance over time per
method, horizon and team size (Figs. 3.4–3.8) and a 3-D snapshot of the team (Fig. 3.1)."""

import os

import numpy as np
from scipy import stats

from perceptjax.io.plots import plt, save_figure
from perceptjax.planning.tracking_study import LABELS, TrackingStudyConfig
from perceptjax.systems.multirobot import TrackingScene

__all__ = ["band", "plot_series", "plot_snapshot", "study_plots"]


def band(ax, series, label):
    """Per-step mean of ``series`` [runs, T] with a Student-t 95 % interval over runs."""
    series = np.asarray(series)
    m = series.mean(0)
    t = np.arange(len(m))
    ax.plot(t, m, label=label)
    if series.shape[0] > 1:
        half = stats.t.ppf(0.975, series.shape[0] - 1) * series.std(0, ddof=1)
        half /= np.sqrt(series.shape[0])
        ax.fill_between(t, m - half, m + half, alpha=0.25)


def plot_series(outdir: str, name: str, batches: dict, title: str) -> str:
    """Tracking error and target covariance trace over time, one band per entry of
    ``batches`` (label → episode batch), log scale; saved as ``outdir/name``."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for label, b in batches.items():
        band(axes[0], b["error_sq"], label)
        band(axes[1], b["trace"], label)
    axes[0].set_ylabel("tracking error [m²]")
    axes[1].set_ylabel("trace(target cov.) [m²]")
    axes[1].set_xlabel("time step")
    axes[0].set_title(title)
    axes[0].legend(fontsize=8)
    for ax in axes:
        ax.set_yscale("log")
    return save_figure(fig, os.path.join(outdir, name))


def plot_snapshot(outdir: str, batch: dict, scene: TrackingScene, step: int) -> str:
    """3-D view of the quadrotors, their view pyramids and the target (cf. Fig. 3.1)."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    robots = np.asarray(batch["robots0"])[step]
    tgt, est = np.asarray(batch["target0"]), np.asarray(batch["estimate0"])
    tx, ty = np.tan(scene.half_angle_x), np.tan(scene.half_angle_y)
    cams = [np.asarray(scene.global_camera)] + list(robots)
    for i, c in enumerate(cams):
        for s in (scene.s_min, scene.s_max):
            corners = np.array(
                [
                    [c[0] + a * s * tx, c[1] + b * s * ty, c[2] - s]
                    for a, b in ((1, 1), (1, -1), (-1, -1), (-1, 1), (1, 1))
                ]
            )
            ax.plot(*corners.T, color="gray" if i == 0 else f"C{i}", lw=0.6)
        ax.scatter(*c, color="k" if i == 0 else f"C{i}", marker="s" if i == 0 else "o", s=30)
    ax.plot(tgt[:, 0], tgt[:, 1], 0 * tgt[:, 0], "k--", lw=0.7, label="target path")
    ax.plot(est[:, 0], est[:, 1], 0 * est[:, 0], "r-", lw=0.7, label="estimate")
    ax.scatter(tgt[step, 0], tgt[step, 1], 0, color="r", marker="*", s=80, label="target")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_zlim(0, 4.2)
    ax.legend(fontsize=8)
    ax.set_title(f"ours, figure eight, step {step}")
    return save_figure(fig, os.path.join(outdir, "snapshot.png"))


def study_plots(outdir: str, cfg: TrackingStudyConfig, batches: dict) -> list[str]:
    """Every plot of the study from its episode batches (keyed by ``EpisodeUnit.name``):
    ``methods_<target>.png``, ``horizons.png``, ``team_sizes.png``, ``snapshot.png``."""
    fig8, n, h = cfg.figure_eight, cfg.num_robots, cfg.horizon
    base = f"n{n}/h{h}"
    plots = [
        plot_series(
            outdir,
            f"methods_{t}.png",
            {LABELS[m]: batches[f"{t}/{m}/{base}"] for m in cfg.methods},
            f"{t}, {n} quadrotors, h={h} (Figs. 3.5, 3.7, 3.8)",
        )
        for t in cfg.targets
    ]
    plots.append(
        plot_series(
            outdir,
            "horizons.png",
            {f"h={k}": batches[f"{fig8}/ours/n{n}/h{k}"] for k in cfg.horizons},
            "horizons (Fig. 3.4)",
        )
    )
    plots.append(
        plot_series(
            outdir,
            "team_sizes.png",
            {f"{k} quadrotors": batches[f"{fig8}/ours/n{k}/h{h}"] for k in cfg.team_sizes},
            "team sizes (Fig. 3.6)",
        )
    )
    ours_fig8 = batches.get(f"{fig8}/ours/{base}")
    if ours_fig8 is not None:
        step = len(ours_fig8["target0"]) // 3
        plots.append(plot_snapshot(outdir, ours_fig8, cfg.scene, step))
    return plots
