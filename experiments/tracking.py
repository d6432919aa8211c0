"""Occlusion-aware multi-robot target tracking (dissertation ch. 3).

Protocol (spec §5, §8):

1. Table 3.1: 3 quadrotors, horizon 2, every method on the figure-eight, spiral and
   random-walk targets: ours (occlusion-aware 3-D optimisation), the same optimiser
   without occlusion reasoning, random sampling, lattice sampling and the level-based 2-D
   method. Average max and average tracking error (squared, m², and Euclidean, m), the
   mean trace of the target covariance, the fraction of steps where an occlusion blocked a
   target measurement, Welch tests of ours against each baseline.
2. Fig. 3.4: horizons on the figure eight (ours).
3. Fig. 3.6: team sizes on the figure eight (ours).
4. Timing: wall-clock per MPC step (filter + optimisation) after compilation for each
   team size, and the sampling budget N_s matched to ours' optimisation time.

Usage::

    python experiments/tracking.py                          # small default (minutes)
    python experiments/tracking.py --config-name tracking_paper
    python experiments/tracking.py -m kappa=5,20            # sweep

Writes ``results.json``, ``table.txt``, PNG plots and ``checkpoints/`` into the Hydra run
folder; re-running in the same folder (``hydra.run.dir=<folder>``) resumes from the
completed episode batches.
"""

import os
import sys
import time
from dataclasses import dataclass

import hydra
import jax
import jax.numpy as jnp
import numpy as np
from omegaconf import DictConfig, OmegaConf

sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..")))

from experiments.selfcal import parse_config  # noqa: E402
from perceptjax.io import (  # noqa: E402
    Progress,
    ResultStore,
    configure_jax,
    format_table,
    save_figure,
    settings_hash,
    write_outputs,
)
from perceptjax.planning import tracking as tr  # noqa: E402
from perceptjax.systems import multirobot as mr  # noqa: E402

METHODS = ("level", "lattice", "random", "no_occ", "ours")
LABELS = {
    "level": "level-based 2D opt.",
    "lattice": "lattice",
    "random": "sampling",
    "no_occ": "3D opt. no occ.",
    "ours": "ours (3D opt.)",
}


@dataclass(frozen=True)
class TrackingConfig:
    seed: int = 0
    runs: int = 2
    targets: tuple = mr.TARGETS
    steps: tuple = (150, 150, 150)  # per target, in the order of `targets`
    methods: tuple = METHODS
    num_robots: int = 3
    horizon: int = 2
    horizons: tuple = (2,)
    team_sizes: tuple = (1, 3, 5)
    kappa: float = 20.0
    clamp_noise_at_near_plane: bool = False  # ablation (multirobot.block_noise_std)
    alpha: float = 1e3
    beta: float = 10.0
    gamma: float = 1e-2
    d_max: float = 0.5
    ground_clearance: float = 0.0
    margin: float = 0.0
    near_plane_margin: float = 0.0
    altitude_floor: float = 0.5  # m; 0 = none
    continuation: bool = True  # ours: also start from the frustum-only solution
    information: str = "gain"  # planner's use of the availability: gain (Eq. 3.5) | expected
    max_iter: int = 20
    ftol: float = 1e-5
    samples: int = 0  # N_s for random/lattice; 0 = match ours' time per optimisation
    timing_steps: int = 30
    low_altitude: float = 0.3
    compilation_cache: bool = True
    progress: bool = True


def check_config(cfg: TrackingConfig) -> TrackingConfig:
    if len(cfg.steps) != len(cfg.targets):
        raise ValueError(
            f"config key `steps` must give one episode length per target {cfg.targets}; "
            f"got {cfg.steps}"
        )
    for t in cfg.targets:
        if t not in mr.TARGETS:
            raise ValueError(f"config key `targets` entries must be in {mr.TARGETS}; got {t!r}")
    for m in cfg.methods:
        if m not in METHODS:
            raise ValueError(f"config key `methods` entries must be in {METHODS}; got {m!r}")
    for key in ("runs", "num_robots", "horizon", "max_iter", "timing_steps"):
        if int(getattr(cfg, key)) < 1:
            raise ValueError(f"config key `{key}` must be >= 1; got {getattr(cfg, key)}")
    for key in ("margin", "near_plane_margin", "altitude_floor"):
        value = getattr(cfg, key)
        if not np.isfinite(value) or value < 0:
            raise ValueError(f"config key `{key}` must be a finite number >= 0; got {value}")
    if cfg.information not in tr.INFORMATION_FORMS:
        raise ValueError(
            f"config key `information` must be one of {tr.INFORMATION_FORMS}; "
            f"got {cfg.information!r}"
        )
    if cfg.kappa <= 0:
        raise ValueError(f"config key `kappa` must be > 0; got {cfg.kappa}")
    return cfg


UNIT_FIELDS = (
    "targets",
    "steps",
    "methods",
    "horizons",
    "team_sizes",
    "num_robots",
    "horizon",
    "samples",
    "timing_steps",
    "compilation_cache",
    "progress",
)


def unit_key(cfg: TrackingConfig, target, method, n, h, steps, samples) -> str:
    """Checkpoint key of one batch of episodes: the unit's own settings plus a hash of every
    other setting an episode depends on, so a re-run in the same folder with other planner
    or scene settings recomputes instead of restoring stale units (and a run that adds a
    target or method resumes the others)."""
    fp = settings_hash(cfg, UNIT_FIELDS)
    ns = f"/Ns{samples}" if method in ("random", "lattice") else ""
    return f"{target}/{method}/n{n}/h{h}/T{steps}{ns}/{fp}"


def make_planner(cfg, method, scene, horizon, samples):
    # the planners' model of the sensor: the near plane raised by `near_plane_margin`
    # (the simulated world and the filter keep `scene`)
    scene = scene._replace(s_min=scene.s_min + cfg.near_plane_margin)
    cost = tr.TrackingCost(
        cfg.alpha, cfg.beta, cfg.gamma, cfg.d_max, cfg.ground_clearance, cfg.information
    )
    common = dict(horizon=horizon, cost=cost, kappa=cfg.kappa)
    z_min = cfg.altitude_floor if cfg.altitude_floor > 0 else None
    opt = dict(max_iter=cfg.max_iter, ftol=cfg.ftol, margin=cfg.margin, z_min=z_min)
    if method == "ours":
        return tr.mpc_planner(scene, continuation=cfg.continuation, **opt, **common)
    if method == "no_occ":
        return tr.mpc_planner(scene, occlusions=False, **opt, **common)
    if method in ("random", "lattice"):
        return tr.sampling_planner(
            scene, samples, kind=method, margin=cfg.margin, z_min=z_min, **common
        )
    if method == "level":
        return tr.level_planner(scene, max_iter=cfg.max_iter, margin=cfg.margin, **common)
    raise ValueError(f"unknown method {method!r}")


def episode_batch(cfg, method, target, steps, num_robots, horizon, samples, seed):
    scene = mr.TrackingScene(
        num_robots=num_robots, clamp_noise_at_near_plane=cfg.clamp_noise_at_near_plane
    )
    planner = make_planner(cfg, method, scene, horizon, samples)
    traj = jnp.asarray(mr.target_trajectory(target, steps, scene.dt, seed=seed))
    r0 = jnp.asarray(mr.initial_robot_positions(num_robots))
    keys = jax.random.split(jax.random.PRNGKey(seed), cfg.runs)
    # runs one after another (lax.map), not vmap: with 5 robots the vmapped closed loop
    # deadlocks XLA's CPU runtime (jax 0.10.2; all threads idle), 1 and 3 robots do not
    sim = jax.jit(lambda ks: jax.lax.map(lambda k: tr.simulate(k, planner, scene, traj, r0), ks))
    h = jax.block_until_ready(sim(keys))
    return {
        "error_sq": np.asarray(h.error_sq),
        "trace": np.asarray(h.trace),
        "target_occluded": np.asarray(h.target_occluded),
        "target_seen": np.asarray(h.target_seen),
        "min_altitude": np.asarray(h.min_altitude),
        "iterations": np.asarray(h.iterations),
        "robots0": np.asarray(h.robots[0]),
        "target0": np.asarray(h.target[0]),
        "estimate0": np.asarray(h.estimate[0]),
    }


def step_time(cfg, method, num_robots, horizon, samples):
    """Wall-clock seconds per closed-loop MPC step (after compilation), one scenario."""
    scene = mr.TrackingScene(
        num_robots=num_robots, clamp_noise_at_near_plane=cfg.clamp_noise_at_near_plane
    )
    planner = make_planner(cfg, method, scene, horizon, samples)
    traj = jnp.asarray(mr.target_trajectory("figure_eight", cfg.timing_steps, scene.dt))
    r0 = jnp.asarray(mr.initial_robot_positions(num_robots))
    sim = jax.jit(lambda k: tr.simulate(k, planner, scene, traj, r0).error_sq)
    jax.block_until_ready(sim(jax.random.PRNGKey(0)))
    times = []
    for i in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(sim(jax.random.PRNGKey(i + 1)))
        times.append((time.perf_counter() - t0) / cfg.timing_steps)
    return float(np.mean(times)), float(np.std(times))


def plan_time(planner, belief, repeats=20):
    plan = jax.jit(planner.plan)
    state = planner.init()
    key = jax.random.PRNGKey(0)
    jax.block_until_ready(plan(state, belief, key))
    t0 = time.perf_counter()
    for _ in range(repeats):
        jax.block_until_ready(plan(state, belief, key))
    return (time.perf_counter() - t0) / repeats


def calibrate_samples(cfg, scene):
    """Largest power-of-two N_s whose sampling step is no slower than ours' optimisation."""
    r0 = jnp.asarray(mr.initial_robot_positions(scene.num_robots))
    belief = tr.initial_belief(r0, jnp.asarray(mr.target_trajectory("figure_eight", 1)[0]))
    t_ours = plan_time(make_planner(cfg, "ours", scene, cfg.horizon, 0), belief)
    best, n = 16, 16
    while n <= 65536:
        t = plan_time(make_planner(cfg, "random", scene, cfg.horizon, n), belief)
        if t > t_ours:
            break
        best, n = n, 2 * n
    return best, t_ours


def summarize(batch, low_altitude):
    e = np.asarray(batch["error_sq"])
    run_mean, run_max = e.mean(1), e.max(1)
    eu = np.sqrt(e)
    return {
        "avg_error_m2": float(run_mean.mean()),
        "avg_error_m2_std": float(e.std()),
        "avg_max_error_m2": float(run_max.mean()),
        "avg_max_error_m2_std": float(run_max.std()),
        "avg_error_m": float(eu.mean()),
        "avg_max_error_m": float(eu.max(1).mean()),
        "mean_trace_m2": float(np.mean(batch["trace"])),
        "occluded_fraction": float(np.mean(batch["target_occluded"])),
        "low_altitude_steps": int(np.sum(np.asarray(batch["min_altitude"]) < low_altitude)),
        "mean_iterations": float(np.mean(batch["iterations"])),
        "per_run_avg_error_m2": run_mean.tolist(),
        "per_run_max_error_m2": run_max.tolist(),
    }


def welch(a, b):
    from scipy import stats

    a, b = np.asarray(a), np.asarray(b)
    if len(a) < 2 or len(b) < 2:
        return None
    return float(stats.ttest_ind(a, b, equal_var=False).pvalue)


def band(ax, series, label):
    """Per-step mean with a Student-t 95 % interval over runs."""
    from scipy import stats

    series = np.asarray(series)
    m = series.mean(0)
    t = np.arange(len(m))
    ax.plot(t, m, label=label)
    if series.shape[0] > 1:
        half = stats.t.ppf(0.975, series.shape[0] - 1) * series.std(0, ddof=1)
        half /= np.sqrt(series.shape[0])
        ax.fill_between(t, m - half, m + half, alpha=0.25)


def plot_series(outdir, name, batches, title):
    import matplotlib.pyplot as plt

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


def plot_snapshot(outdir, batch, scene, step):
    """3-D view of the quadrotors, their view pyramids and the target (cf. Fig. 3.1)."""
    import matplotlib.pyplot as plt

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


def run(cfg: TrackingConfig, outdir: str) -> dict:
    configure_jax(cfg.compilation_cache)
    t_start = time.perf_counter()
    os.makedirs(outdir, exist_ok=True)
    store = ResultStore(os.path.join(outdir, "checkpoints"), "tracking")
    scene = mr.TrackingScene(
        num_robots=cfg.num_robots, clamp_noise_at_near_plane=cfg.clamp_noise_at_near_plane
    )
    steps = dict(zip(cfg.targets, cfg.steps, strict=True))

    samples, t_ours_plan = cfg.samples, None
    if samples == 0 and ({"random", "lattice"} & set(cfg.methods)):
        samples, t_ours_plan = calibrate_samples(cfg, scene)
    print(f"[tracking] sampling budget N_s = {samples}")

    units = [(m, t) for t in cfg.targets for m in cfg.methods]
    fig8 = "figure_eight" if "figure_eight" in cfg.targets else cfg.targets[0]
    extra = [("h", h) for h in cfg.horizons if h != cfg.horizon]
    extra += [("n", n) for n in cfg.team_sizes if n != cfg.num_robots]
    prog = Progress("tracking", len(units) + len(extra), enabled=cfg.progress)
    batches = {}
    for m, t in units:
        key = f"{t}/{m}/n{cfg.num_robots}/h{cfg.horizon}"
        t0 = time.perf_counter()
        batches[key] = store.get_or_run(
            unit_key(cfg, t, m, cfg.num_robots, cfg.horizon, steps[t], samples),
            lambda m=m, t=t: episode_batch(
                cfg, m, t, steps[t], cfg.num_robots, cfg.horizon, samples, cfg.seed
            ),
        )
        e = np.asarray(batches[key]["error_sq"])
        prog.update(message=f"{key}: avg err {e.mean():.3g} m² ({time.perf_counter() - t0:.0f}s)")
    for kind, v in extra:
        n = v if kind == "n" else cfg.num_robots
        h = v if kind == "h" else cfg.horizon
        key = f"{fig8}/ours/n{n}/h{h}"
        batches[key] = store.get_or_run(
            unit_key(cfg, fig8, "ours", n, h, steps[fig8], 0),
            lambda n=n, h=h: episode_batch(cfg, "ours", fig8, steps[fig8], n, h, 0, cfg.seed),
        )
        prog.update(message=f"{key}: avg err {np.asarray(batches[key]['error_sq']).mean():.3g}")

    summary = {k: summarize(b, cfg.low_altitude) for k, b in batches.items()}

    # Table 3.1 ----------------------------------------------------------------------
    base = f"n{cfg.num_robots}/h{cfg.horizon}"
    rows, checks = [], {}
    for t in cfg.targets:
        s = {m: summary[f"{t}/{m}/{base}"] for m in cfg.methods}
        for metric, name in (("avg_max_error_m2", "avg. max"), ("avg_error_m2", "avg.")):
            worst = max(v[metric] for v in s.values())
            rows.append(
                {"metric": f"{name} tracking error ({t}) [m²]"}
                | {LABELS[m]: f"{s[m][metric]:.3g} ± {s[m][metric + '_std']:.2g}" for m in s}
            )
            rows.append(
                {"metric": f"{name} rel. ({t})"}
                | {LABELS[m]: f"{worst / s[m][metric]:.1f}x" for m in s}
            )
        if "ours" in s:
            others = {m: v for m, v in s.items() if m != "ours"}
            checks[t] = {
                "ours_lowest_avg_error": all(
                    s["ours"]["avg_error_m2"] < v["avg_error_m2"] for v in others.values()
                ),
                "ours_lowest_avg_max_error": all(
                    s["ours"]["avg_max_error_m2"] < v["avg_max_error_m2"] for v in others.values()
                ),
                "welch_p_avg_error_vs": {
                    m: welch(s["ours"]["per_run_avg_error_m2"], v["per_run_avg_error_m2"])
                    for m, v in others.items()
                },
                "next_best_ratio_avg_error": min(v["avg_error_m2"] for v in others.values())
                / s["ours"]["avg_error_m2"]
                if others
                else None,
            }
    cols = ["metric"] + [LABELS[m] for m in cfg.methods]
    table = format_table(rows, cols)

    team = {n: summary[f"{fig8}/ours/n{n}/h{cfg.horizon}"]["avg_error_m2"] for n in cfg.team_sizes}
    hor = {h: summary[f"{fig8}/ours/n{cfg.num_robots}/h{h}"] for h in cfg.horizons}
    if len(cfg.team_sizes) == 3:
        a, b, c = (team[n] for n in sorted(cfg.team_sizes))
        checks["team_size_monotone"] = bool(a > b >= c)
        checks["team_size_diminishing"] = bool(a - b > b - c)
    checks["horizon_welch_p"] = {
        f"{h1}-{h2}": welch(hor[h1]["per_run_avg_error_m2"], hor[h2]["per_run_avg_error_m2"])
        for i, h1 in enumerate(cfg.horizons)
        for h2 in cfg.horizons[i + 1 :]
    }

    # timing ---------------------------------------------------------------------------
    timing = {}
    for n in cfg.team_sizes:
        mean, std = step_time(cfg, "ours", n, cfg.horizon, 0)
        timing[f"ours_n{n}"] = {"mean_s": mean, "std_s": std}
        print(f"[tracking] MPC step, {n} robots: {mean * 1e3:.1f} ± {std * 1e3:.1f} ms")
    checks["mpc_step_faster_than_0.156s"] = (
        timing.get(f"ours_n{cfg.num_robots}", {}).get("mean_s", np.inf) < 0.156
    )

    # plots ----------------------------------------------------------------------------
    plots = [
        plot_series(
            outdir,
            f"methods_{t}.png",
            {LABELS[m]: batches[f"{t}/{m}/{base}"] for m in cfg.methods},
            f"{t}, {cfg.num_robots} quadrotors, h={cfg.horizon} (Figs. 3.5, 3.7, 3.8)",
        )
        for t in cfg.targets
    ]
    plots.append(
        plot_series(
            outdir,
            "horizons.png",
            {f"h={h}": batches[f"{fig8}/ours/n{cfg.num_robots}/h{h}"] for h in cfg.horizons},
            "horizons (Fig. 3.4)",
        )
    )
    plots.append(
        plot_series(
            outdir,
            "team_sizes.png",
            {
                f"{n} quadrotors": batches[f"{fig8}/ours/n{n}/h{cfg.horizon}"]
                for n in cfg.team_sizes
            },
            "team sizes (Fig. 3.6)",
        )
    )
    ours_fig8 = batches.get(f"{fig8}/ours/{base}")
    if ours_fig8 is not None:
        plots.append(plot_snapshot(outdir, ours_fig8, scene, len(ours_fig8["target0"]) // 3))

    results = {
        "config": cfg.__dict__,
        "sampling_budget_Ns": samples,
        "ours_plan_time_at_calibration_s": t_ours_plan,
        "choices": {
            "fov_deg": [57.0, 43.0],
            "s_min_m": scene.s_min,
            "s_max_m": scene.s_max,
            "occluder_radius_m": scene.occluder_radius,
            "kappa": cfg.kappa,
            "weights": {"alpha": cfg.alpha, "beta": cfg.beta, "gamma": cfg.gamma},
            "d_max_m": cfg.d_max,
            "ground_clearance_m": cfg.ground_clearance,
            "visibility_margin_m": cfg.margin,
            "planning_near_plane_margin_m": cfg.near_plane_margin,
            "altitude_floor_m": cfg.altitude_floor,
            "continuation_from_frustum_only_solution": cfg.continuation,
            "noise": "std 0.02 (d/1 m)^2 m; filter at the estimate, simulator at the truth",
            "motion_noise": "velocity noise 0.1 m/s over 0.1 s",
            "target_process_noise": "white acceleration 1 m/s^2",
            "solver": f"projected Newton, exact Hessian, <= {cfg.max_iter} it, ftol {cfg.ftol}",
            "lattice": "26 normalised 3x3x3 directions at 1 m/s",
            "level_based": "levels 2.8/1.95/1.1 m, 3-step switches, no shadows",
            "error": "squared planar error (m^2) primary, Euclidean (m) also",
            "initial_belief": "mean = truth; std 0.05 m, 0.05 m, 0.1 m/s",
        },
        "summary": summary,
        "team_size_avg_error_m2": team,
        "timing": timing,
        "checks": checks,
        "plots": plots,
        "wall_time_s": time.perf_counter() - t_start,
    }
    write_outputs(outdir, "tracking", results, table)
    store.close()
    return results


@hydra.main(config_path="../configs", config_name="tracking", version_base="1.3")
def main(raw: DictConfig) -> None:
    cfg = check_config(parse_config(OmegaConf.to_container(raw, resolve=True), TrackingConfig))
    outdir = hydra.core.hydra_config.HydraConfig.get().runtime.output_dir
    run(cfg, outdir)


if __name__ == "__main__":
    main()
