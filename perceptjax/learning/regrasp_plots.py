"""Plots of the regrasping study (dissertation ch. 5): REPS learning curves (Fig. 5.4),
success per regrasp (Table 5.1), confusion matrices, a tactile image and dictionary atoms,
and a frame strip of one grasp–shake trial (skipped with a message without OpenGL)."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from perceptjax.io.plots import save_figure  # noqa: E402
from perceptjax.learning import sthmp  # noqa: E402


def plot_all(outdir: str, cfg, runs: dict, summary: dict, transfer: dict | None) -> dict:
    """Writes the PNGs into ``outdir``; returns ``{name: path or message}``."""
    out = {}
    objs = list(summary)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for obj in objs:
        r = np.asarray(summary[obj]["reps_mean_reward"]["mean"])
        sd = np.asarray(summary[obj]["reps_mean_reward"]["std"])
        x = np.arange(1, len(r) + 1)
        ax.plot(x, r, marker="o", label=obj)
        ax.fill_between(x, r - sd, r + sd, alpha=0.2)
    ax.set(xlabel="policy update", ylabel="mean reward", title="REPS (Fig. 5.4)")
    ax.legend()
    out["reps_learning_curves"] = save_figure(fig, os.path.join(outdir, "reps_learning.png"))

    fig, ax = plt.subplots(figsize=(6, 3.5))
    width = 0.8 / max(1, len(objs))
    for j, obj in enumerate(objs):
        s = np.asarray(summary[obj]["success_after_regrasps"]["mean"])
        ax.bar(np.arange(len(s)) + j * width, 100 * s, width, label=obj)
    ax.set(xlabel="regrasps", ylabel="success %", title="Success after k regrasps (Table 5.1)")
    ax.legend()
    out["success"] = save_figure(fig, os.path.join(outdir, "success.png"))

    fig, axes = plt.subplots(1, len(objs), figsize=(3 * len(objs), 3), squeeze=False)
    for ax, obj in zip(axes[0], objs, strict=True):
        cm = np.asarray(summary[obj]["confusion"])
        ax.imshow(cm, cmap="Blues")
        for (i, k), v in np.ndenumerate(cm):
            ax.text(k, i, f"{v:.0f}", ha="center", va="center")
        ax.set(
            title=obj,
            xlabel="predicted (0 fail, 1 stable)",
            ylabel="true",
            xticks=[0, 1],
            yticks=[0, 1],
        )
    out["confusion"] = save_figure(fig, os.path.join(outdir, "confusion.png"))

    first = runs[(cfg.seeds[0], objs[0])]["s1"]
    frames = np.asarray(first["frames"])
    energy = frames.reshape(len(frames), -1).sum(-1)
    img = np.asarray(sthmp.tactile_image(frames[int(np.argmax(energy)), frames.shape[1] // 2]))
    D = np.asarray(first["D"])
    fig, axes = plt.subplots(2, 9, figsize=(11, 3))
    axes[0, 0].imshow(img, cmap="viridis")
    axes[0, 0].set_title("tactile image (7×9)", fontsize=8)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    p = int(round(np.sqrt(D.shape[0])))
    for k, ax in enumerate(axes.ravel()[1:]):
        if k < D.shape[1]:
            ax.imshow(D[:, k].reshape(p, p), cmap="coolwarm")
    fig.suptitle(f"{objs[0]}: a tactile frame and the first dictionary atoms (3×3)")
    out["tactile_and_atoms"] = save_figure(fig, os.path.join(outdir, "tactile_atoms.png"))

    if transfer is not None:
        names = [*objs, "novel"]
        fig, ax = plt.subplots(figsize=(5, 3.5))
        base = [100 * transfer[o]["success"]["mean"][0] for o in names]
        comb = [100 * transfer[o]["success"]["mean"][1] for o in names]
        x = np.arange(len(names))
        ax.bar(x - 0.2, base, 0.4, label="no regrasp")
        ax.bar(x + 0.2, comb, 0.4, label="combined policy, 1 regrasp")
        ax.set(xticks=x, xticklabels=names, ylabel="success %", title="S5 combined policy")
        ax.legend()
        out["combined"] = save_figure(fig, os.path.join(outdir, "combined.png"))
    out["frame_strip"] = frame_strip(outdir, objs[0], cfg)
    return out


def frame_strip(outdir: str, obj: str, cfg) -> str:
    """Renders 6 frames of one nominal grasp–lift–shake trial with MuJoCo's offscreen
    renderer; returns the path, or a message when no OpenGL context can be made."""
    import mujoco

    from perceptjax.envs import tactile as env

    try:
        sim = env.GraspSimulator(obj, cfg.scene.hand(obj), threads=1)
        renderer = mujoco.Renderer(sim.model, 240, 320)
    except Exception as e:  # no GL (headless without EGL / OSMesa)
        return f"skipped: no OpenGL context ({type(e).__name__}: {e})"
    m, d = sim.model, mujoco.MjData(sim.model)
    p, r = env.nominal_grasp(obj)
    state = sim.initial_states(np.zeros((1, 3)), p[None], r[None])[0]
    ctrl = np.concatenate(
        [sim.grasp_controls(p[None], r[None]), sim.shake_controls(p[None], r[None])], axis=1
    )[0]
    mujoco.mj_setState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    picks = np.linspace(0, len(ctrl) - 1, 6).astype(int)
    images = []
    cam = mujoco.MjvCamera()
    cam.lookat[:] = [0, 0, 0.15]
    cam.distance, cam.elevation, cam.azimuth = 0.6, -20, 60
    for k in range(len(ctrl)):
        d.ctrl[:] = ctrl[k, :3]
        d.mocap_pos[0], d.mocap_quat[0] = ctrl[k, 3:6], ctrl[k, 6:]
        mujoco.mj_step(m, d)
        if k in picks:
            renderer.update_scene(d, cam)
            images.append(renderer.render().copy())
    renderer.close()
    fig, axes = plt.subplots(1, len(images), figsize=(2.2 * len(images), 2))
    for ax, im, k in zip(axes, images, picks, strict=True):
        ax.imshow(im)
        ax.set_title(f"t = {k * sim.dt:.1f} s", fontsize=8)
        ax.axis("off")
    return save_figure(fig, os.path.join(outdir, "trial_frames.png"))
