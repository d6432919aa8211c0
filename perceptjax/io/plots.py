"""Matplotlib plot helpers (Agg backend, PNG files)."""

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def save_figure(fig, path: str, dpi: int = 120) -> str:
    """Saves ``fig`` as PNG at ``path`` and closes it."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def time_series_band(ax, t, runs, label=None, color=None, q=(2.5, 97.5)):
    """Plots the mean of ``runs`` [R, T] over ``t`` [T] with a percentile band."""
    runs = np.asarray(runs)
    mean = runs.mean(0)
    (line,) = ax.plot(t, mean, label=label, color=color)
    if runs.shape[0] > 1:
        lo, hi = np.percentile(runs, q, axis=0)
        ax.fill_between(t, lo, hi, color=line.get_color(), alpha=0.2, linewidth=0)
    return line


def bar_comparison(ax, labels, means, stds=None, ylabel=None, title=None):
    """Bar chart of ``means`` with optional ``stds`` error bars."""
    x = np.arange(len(labels))
    ax.bar(x, means, yerr=stds, capsize=3, color="C0")
    ax.set_xticks(x, labels, rotation=30, ha="right")
    if ylabel:
        ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)


def scatter_xy(ax, x, y, label=None, marker="o", **kw):
    """Scatter helper returning the artist."""
    return ax.scatter(np.asarray(x), np.asarray(y), label=label, marker=marker, **kw)
