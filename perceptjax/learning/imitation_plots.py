"""Plots of the chapter-7 reacher study (Fig. 7.3, 7.4 and the E8 diagnostics)."""

import argparse
import glob
import itertools
import math
import os

import numpy as np

from perceptjax.io.plots import save_figure

__all__ = ["compare_training_distances", "plot_all", "plot_label_start", "training_distances"]

_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def _arena(ax, targets, radius):
    from matplotlib.patches import Circle

    for k, t in enumerate(np.asarray(targets)):
        ax.add_patch(Circle(t, radius, color="0.8", zorder=0))
        ax.annotate(str(k), t, fontsize=7, ha="center", va="center")
    ax.plot([0], [0], "k+")
    ax.set_aspect("equal")
    ax.set_xlim(-0.23, 0.23)
    ax.set_ylim(-0.23, 0.23)
    ax.tick_params(labelsize=7)


def _cmap(m, M):
    import matplotlib

    if M <= len(_COLORS):
        return _COLORS[m]
    return matplotlib.colormaps["viridis"](m / max(M - 1, 1))


def plot_all(outdir: str, cfg, results: dict) -> list[str]:
    """Writes the figures of the runs present into ``outdir``; returns their file names."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from perceptjax.learning import imitation_study as study_runs

    seed = cfg.seeds[0]
    runs = [r for r in cfg.runs if (seed, r) in results]
    radius = float(cfg.eval.success_radius)
    files = []
    if not runs:
        return files

    # Fig. 7.3: fingertip paths per intention value, one target layout, several starts
    fig, axes = plt.subplots(1, len(runs), figsize=(3.2 * len(runs), 3.4), squeeze=False)
    for ax, run in zip(axes[0], runs, strict=True):
        res = results[(seed, run)]
        tips = np.asarray(res["plot_tips"])  # [M, P, T+1, 2]
        codes = np.asarray(res["codes"])
        _arena(ax, res["plot_targets"], radius)
        for m in range(tips.shape[0]):
            label = f"i={np.argmax(codes[m])}" if codes.shape[1] > 1 else f"i={codes[m, 0]:+.1f}"
            for p, path in enumerate(tips[m]):
                ax.plot(
                    path[:, 0],
                    path[:, 1],
                    color=_cmap(m, tips.shape[0]),
                    lw=0.8,
                    label=label if p == 0 else None,
                )
        ax.set_title(f"{run} (seed {seed})", fontsize=9)
        if tips.shape[0] <= 6:
            ax.legend(fontsize=6, loc="lower left")
    files.append(save_figure(fig, os.path.join(outdir, "trajectories.png")))
    plt.close(fig)

    # Fig. 7.4 left: distance of each intention's final fingertip to each target
    fig, axes = plt.subplots(1, len(runs), figsize=(3.4 * len(runs), 3.0), squeeze=False)
    for ax, run in zip(axes[0], runs, strict=True):
        dm = np.asarray(results[(seed, run)]["history"]["distance_matrix"])  # [I, n, K]
        n, K = dm.shape[1], dm.shape[2]
        styles = ("-", "--", ":", "-.")
        for m in range(n):
            for k in range(K):
                ax.plot(
                    dm[:, m, k],
                    color=_cmap(m, n),
                    ls=styles[k % 4],
                    lw=0.9,
                    label=f"i{m}→t{k}" if n * K <= 8 else None,
                )
        ax.set_yscale("log")
        ax.set_xlabel("iteration", fontsize=8)
        ax.set_ylabel("final distance to target (m)", fontsize=8)
        ax.set_title(run, fontsize=9)
        if n * K <= 8:
            ax.legend(fontsize=6)
    files.append(save_figure(fig, os.path.join(outdir, "separation.png")))
    plt.close(fig)

    # Fig. 7.4 right: heat maps of the 1-target task's paths per intention (target on +x)
    if "e3_one" in runs:
        res = results[(seed, "e3_one")]
        from perceptjax.learning.imitation_study import target_aligned

        tips = np.asarray(res["tips"])
        aligned = target_aligned(tips, np.asarray(res["targets"]))
        fig, axes = plt.subplots(1, tips.shape[0], figsize=(3.2 * tips.shape[0], 3.0))
        for m, ax in enumerate(np.atleast_1d(axes)):
            pts = aligned[m].reshape(-1, 2)
            ax.hist2d(
                pts[:, 0], pts[:, 1], bins=40, range=[[-0.22, 0.22], [-0.22, 0.22]], cmap="magma"
            )
            ax.set_aspect("equal")
            ax.set_title(f"e3_one, intention {m} (target on +x)", fontsize=8)
        files.append(save_figure(fig, os.path.join(outdir, "e3_heatmaps.png")))
        plt.close(fig)

    if any(r in study_runs.LABEL_START for r in runs):
        files.append(plot_label_start(os.path.join(outdir, "label_start.png"), outdir, cfg))

    # E8: predictor loss against log K, held-out D accuracy, instance noise (and, for a
    # semi-supervised predictor, its accuracy on the held-out expert labels)
    labels = any("pred_label_acc" in results[(seed, r)]["history"] for r in runs)
    fig, axes = plt.subplots(1, 4 if labels else 3, figsize=(16 if labels else 12, 3.2))
    for i, run in enumerate(runs):
        h = results[(seed, run)]["history"]
        col = _COLORS[i % len(_COLORS)]
        if "pred_label_acc" in h:
            axes[3].plot(np.asarray(h["pred_label_acc"]), color=col, label=run, lw=0.9)
        axes[0].plot(np.asarray(h["pred_loss"]), color=col, label=run, lw=0.9)
        lcfg = cfg.run_config(run)
        if lcfg.intention == "categorical":
            axes[0].axhline(math.log(lcfg.num_intentions), color=col, ls=":", lw=0.8)
        axes[1].plot(np.asarray(h["d_acc"]), color=col, label=run, lw=0.9)
        axes[2].plot(np.asarray(h["noise"]), color=col, label=run, lw=0.9)
    axes[0].set_title("predictor loss (dotted: log K)", fontsize=9)
    axes[1].axhline(0.95, color="k", ls=":", lw=0.8)
    axes[1].set_title("held-out D accuracy", fontsize=9)
    axes[2].set_title("instance noise σ_n", fontsize=9)
    if labels:
        axes[3].set_title("p_ψ on held-out expert labels", fontsize=9)
    for ax in axes:
        ax.set_xlabel("iteration", fontsize=8)
        ax.legend(fontsize=6)
    files.append(save_figure(fig, os.path.join(outdir, "diagnostics.png")))
    plt.close(fig)
    return [os.path.basename(f) for f in files]


def _history(run_dir: str, key: str) -> dict[str, np.ndarray]:
    f = os.path.join(run_dir, "checkpoints", key, "history.npz")
    if not os.path.exists(f):
        raise ValueError(f"`run_dir`: no training history {key!r} under {run_dir!r}.")
    with np.load(f) as h:
        return {k: np.asarray(h[k]) for k in h.files}


def plot_label_start(path: str, run_dir: str, cfg) -> str:
    """The map of the ``*_labelstart`` runs over training, per seed of ``cfg``: the
    training batches' mean final distance of intention i to target i (the labelled run's
    assignment; solid) and to the other target (dashed), averaged over i, through the
    labelled run (grey, iterations before ``label_start_iterations``) and on with the
    method (one colour per run). Histories are read from ``run_dir``'s checkpoints."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from perceptjax.learning import imitation_study as study_runs

    def own_other(dm):  # [I, 2, 2] -> ([I], [I])
        own = 0.5 * (dm[:, 0, 0] + dm[:, 1, 1])
        return own, 0.5 * (dm[:, 0, 1] + dm[:, 1, 0])

    runs = [r for r in cfg.runs if r in study_runs.LABEL_START]
    n0 = int(cfg.label_start_iterations)
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for j, seed in enumerate(cfg.seeds):
        own, other = own_other(
            _history(run_dir, study_runs.label_start_key(cfg, seed))["distance_matrix"]
        )
        it = np.arange(len(own))
        ax.plot(it, own, color="0.5", lw=0.8, label="labelled run" if j == 0 else None)
        ax.plot(it, other, color="0.5", lw=0.8, ls="--")
        for c, run in enumerate(runs):
            dm = _history(run_dir, study_runs.train_key(cfg, run, seed))["distance_matrix"]
            own, other = own_other(dm)
            it = n0 + np.arange(len(own))
            col = _cmap(c, len(runs))
            ax.plot(it, own, color=col, lw=0.8, label=run if j == 0 else None)
            ax.plot(it, other, color=col, lw=0.8, ls="--")
    ax.axvline(n0, color="k", lw=0.8)
    ax.axhline(float(cfg.eval.success_radius), color="k", ls=":", lw=0.8)
    ax.set_yscale("log")
    ax.set_xlabel("iteration (labelled run, then the method)", fontsize=8)
    ax.set_ylabel("final distance, i → target i (solid) / other (dashed) [m]", fontsize=7)
    ax.legend(fontsize=7)
    out = save_figure(fig, path, dpi=110)
    plt.close(fig)
    return out


def plot_diagnostics(path: str, items, log_k: float) -> None:
    """Predictor loss (against ``log_k``) and held-out D accuracy (against 0.95) over
    training, one line per ``((seed, run), result)`` of ``items``, saved to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.2))
    for (seed, run), res in items:
        h = res["history"]
        a1.plot(np.asarray(h["pred_loss"]), label=f"{run} s{seed}")
        a2.plot(np.asarray(h["d_acc"]), label=f"{run} s{seed}")
    a1.axhline(log_k, color="k", ls=":", lw=1, label="log K")
    a1.set_title("predictor loss")
    a2.axhline(0.95, color="k", ls=":", lw=1)
    a2.set_title("held-out D accuracy")
    for ax in (a1, a2):
        ax.set_xlabel("iteration")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _unit_histories(run_dir: str, unit: str = "") -> list[tuple[str, str]]:
    """``(unit name, history.npz path)`` of the training units of a run folder whose name
    contains ``unit``, sorted."""
    pattern = os.path.join(run_dir, "checkpoints", "train_*", "history.npz")
    named = [(os.path.basename(os.path.dirname(f)), f) for f in sorted(glob.glob(pattern))]
    return [(name, f) for name, f in named if unit in name]


def _running_mean(y: np.ndarray, smooth: int) -> tuple[np.ndarray, np.ndarray]:
    """``(iterations, values)`` of the running mean of ``y`` over ``smooth`` iterations
    (at most ``len(y)``), each value at the last iteration of its window."""
    k = max(1, min(int(smooth), len(y)))
    return np.arange(len(y) - k + 1) + k - 1, np.convolve(y, np.ones(k) / k, mode="valid")


def training_distances(run_dir: str) -> dict[str, np.ndarray]:
    """Per training unit of a reacher run folder (``checkpoints/train_*/history.npz``),
    the training batches' final distance to the target nearest each episode's fingertip,
    averaged per intention bin, per iteration: ``{unit name: [iterations, M]}``.

    Histories written before ``nearest_distance`` was logged hold only the per-target
    means (``distance_matrix``); for those the minimum over targets of the means is
    returned, which reads half the targets' separation for an intention that ends on a
    different target in each episode."""
    out = {}
    for name, f in _unit_histories(run_dir):
        with np.load(f) as h:
            if "nearest_distance" in h:
                out[name] = np.asarray(h["nearest_distance"])
            elif "distance_matrix" in h:
                out[name] = np.asarray(h["distance_matrix"]).min(-1)
    return out


def compare_training_distances(path: str, runs: dict[str, str], smooth: int = 20) -> None:
    """One line per training unit of each run folder in ``runs`` ({label: folder}), the
    nearest-target distance of the training batches (mean over intentions, running mean
    over ``smooth`` iterations), one colour per label, log scale, saved to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for c, (label, folder) in enumerate(runs.items()):
        units = training_distances(folder)
        if not units:
            raise ValueError(f"`runs[{label!r}]`: no training history under {folder!r}.")
        for j, d in enumerate(units.values()):
            ax.plot(
                *_running_mean(d.mean(-1), smooth),
                color=_cmap(c, len(runs)),
                lw=1,
                label=label if j == 0 else None,
            )
    ax.set_yscale("log")
    ax.axhline(0.02, color="k", ls=":", lw=1, label="2 cm")
    ax.set_xlabel("iteration")
    ax.set_ylabel("training final distance to nearest target [m]")
    ax.legend(fontsize=7)
    save_figure(fig, path, dpi=110)


def target_map(dm: np.ndarray, tail: int = 50) -> tuple[np.ndarray, np.ndarray, tuple]:
    """The intention → target assignment of a training history and the distances under it.

    Args:
      dm: ``distance_matrix`` [iterations, K, K], the training batches' mean final
        distance of intention bin i to target j.
      tail: the assignment is the permutation with the smallest mean distance of each
        intention to its target over the last ``tail`` iterations (the labelled runs' and
        a working method's map is the identity; a latent run may take either).

    Returns:
      ``(own, other, perm)``: per iteration the mean over intentions of the distance to
      the assigned target [iterations] and to the other targets [iterations], and the
      assignment (target of each intention).
    """
    dm = np.asarray(dm)
    if dm.ndim != 3 or dm.shape[1] != dm.shape[2]:
        raise ValueError(f"`dm` must be [iterations, K, K]; got shape {dm.shape}.")
    k, rows = dm.shape[1], np.arange(dm.shape[1])
    end = dm[-max(1, int(tail)) :].mean(0)
    perm = min(itertools.permutations(range(k)), key=lambda p: end[rows, list(p)].sum())
    assigned = dm[:, rows, list(perm)]  # [iterations, K]
    other = (dm.sum((1, 2)) - assigned.sum(-1)) / (k * (k - 1))
    return assigned.mean(-1), other, perm


def compare_target_map(
    path: str, runs: dict[str, str], unit: str = "", smooth: int = 20
) -> dict[str, list]:
    """Per training unit of each reacher run folder in ``runs`` ({label: folder}) whose
    name contains ``unit``, the training batches' distance to the assigned target (solid)
    and to the other (dashed) under :func:`target_map`, running mean over ``smooth``
    iterations, one colour per label, log scale, saved to ``path``. Returns {label: [the
    last ``smooth`` iterations' (own, other) per unit]}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ends = {}
    for c, (label, folder) in enumerate(runs.items()):
        files = _unit_histories(folder, unit)
        if not files:
            raise ValueError(f"`runs[{label!r}]`: no training history matching {unit!r}.")
        ends[label] = []
        for j, (_, f) in enumerate(files):
            with np.load(f) as h:
                own, other, _ = target_map(h["distance_matrix"])
            (it, own_s), (_, other_s) = _running_mean(own, smooth), _running_mean(other, smooth)
            col = _cmap(c, len(runs))
            ax.plot(it, own_s, color=col, lw=1, label=label if j == 0 else None)
            ax.plot(it, other_s, color=col, lw=0.8, ls="--")
            ends[label].append((float(own_s[-1]), float(other_s[-1])))
    ax.set_yscale("log")
    ax.axhline(0.02, color="k", ls=":", lw=1, label="2 cm")
    ax.set_xlabel("iteration")
    ax.set_ylabel("final distance: assigned (solid) / other target (dashed) [m]", fontsize=7)
    ax.legend(fontsize=7)
    save_figure(fig, path, dpi=110)
    return ends


def main(argv=None) -> None:
    """``python -m perceptjax.learning.imitation_plots OUT.png LABEL=RUN_DIR ...``"""
    parser = argparse.ArgumentParser(description=compare_training_distances.__doc__)
    parser.add_argument("out", help="PNG to write")
    parser.add_argument("runs", nargs="+", help="LABEL=RUN_DIR (reacher run folders)")
    parser.add_argument("--smooth", type=int, default=20)
    parser.add_argument(
        "--target-map",
        action="store_true",
        help="plot the distance to the assigned and to the other target (compare_target_map)",
    )
    parser.add_argument("--unit", default="", help="with --target-map: units whose name has it")
    args = parser.parse_args(argv)
    runs = {}
    for item in args.runs:
        label, sep, folder = item.partition("=")
        if not sep or not label or not folder:
            parser.error(f"`runs`: expected LABEL=RUN_DIR; got {item!r}")
        runs[label] = folder
    if args.target_map:
        for label, end in compare_target_map(args.out, runs, args.unit, args.smooth).items():
            print(label, " ".join(f"{o:.3f}/{d:.3f}" for o, d in end))
    else:
        compare_training_distances(args.out, runs, args.smooth)


if __name__ == "__main__":
    main()
