"""Observability-aware trajectory optimisation for self-calibration (dissertation ch. 2).

Reproduces Figs. 2.2-2.4 and Table 2.1 of the dissertation:

1. Fig. 2.2: random initial trajectories optimised for S1 = {p, p_ip} and S2 = {p, b_a};
   final RMSE of p_ip and b_a against cost.
2. Fig. 2.3: PL-random initialisations optimised for S1, with figure-eight and star.
3. Covariance-trace baseline: same solver and initialisations; wall-clock ratio.
4. Fig. 2.4: representative trajectories, ``mc_runs`` EKF runs each.
5. Table 2.1: waypoint navigation, ours vs minimum snap.

Usage::

    python experiments/selfcal.py                       # small default
    python experiments/selfcal.py --config-name selfcal_paper
    python experiments/selfcal.py -m horizon=0.05,0.1,0.2   # sweep

Writes ``results.json``, ``table.txt``, PNG plots and ``checkpoints/`` into the Hydra run
folder; re-running in the same folder (``hydra.run.dir=<folder>``) resumes from the
completed optimisations.
"""

import dataclasses
import os
import sys
import time
from dataclasses import dataclass, field

import hydra
import jax
import jax.numpy as jnp
import numpy as np
from omegaconf import DictConfig, OmegaConf

sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..")))

from perceptjax.io import (  # noqa: E402
    Progress,
    ResultStore,
    bar_comparison,
    configure_jax,
    format_table,
    save_figure,
    time_series_band,
    write_json,
)
from perceptjax.planning import selfcal as sc  # noqa: E402
from perceptjax.systems import quadrotor_imu_gps as quad  # noqa: E402
from perceptjax.trajectory import minimum_snap  # noqa: E402


@dataclass(frozen=True)
class WaypointConfig:
    enabled: bool = True
    times: tuple = (0.0, 12.5, 25.0, 37.5, 50.0)
    points: tuple = ((0, 0, 10), (15, 0, 12), (15, 15, 10), (0, 15, 12), (5, 5, 10))
    pieces_per_segment: int = 4
    restarts: int = 2
    perturbation: float = 0.3
    runs: int = 20


@dataclass(frozen=True)
class SelfCalConfig:
    seed: int = 0
    duration: float = 30.0
    pieces: int = 15
    degree: int = 6
    continuity: int = 4
    horizon: float = 0.1
    order: int = 3
    grid_dt: float = 0.05
    constraint_rate: float = 20.0
    max_body_rate: float = float(np.pi)
    max_angular_acceleration: float = 5.0
    max_thrust_to_weight: float = 1.5
    min_thrust_to_weight: float = 0.1
    maxiter: int = 80
    tol: float = 1e-6
    random_feasible_fraction: float = 0.9
    pl_feasible_fraction: float = 0.2
    pl_min_utilisation: float = 0.8
    num_random_inits: int = 3
    num_pl_inits: int = 3
    fig22_runs: int = 5
    mc_runs: int = 20
    num_trace_inits: int = 1
    trace_imu_dt: float = 0.01
    waypoint: WaypointConfig = field(default_factory=WaypointConfig)
    compilation_cache: bool = True
    progress: bool = True


def parse_config(raw: dict, schema=SelfCalConfig, prefix: str = ""):
    """Builds a frozen config from a plain dict, rejecting unknown keys and bad values.

    Raises:
      ValueError: naming the unknown key (with the allowed ones) or the bad value.
    """
    fields = {f.name: f for f in dataclasses.fields(schema)}
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise ValueError(
            f"unknown config key(s) {[prefix + k for k in unknown]}; expected keys: "
            f"{sorted(prefix + k for k in fields)}"
        )
    kwargs = {}
    for name, value in raw.items():
        f = fields[name]
        if dataclasses.is_dataclass(
            f.default_factory if f.default_factory is not dataclasses.MISSING else None
        ):
            if not isinstance(value, dict):
                raise ValueError(f"config key `{prefix}{name}` must be a mapping; got {value!r}")
            kwargs[name] = parse_config(value, f.default_factory, prefix + name + ".")
            continue
        if isinstance(value, list):
            value = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        kwargs[name] = value
    cfg = schema(**kwargs)
    if schema is SelfCalConfig:
        for key in ("num_random_inits", "num_pl_inits", "fig22_runs", "mc_runs", "maxiter"):
            if int(getattr(cfg, key)) < 1:
                raise ValueError(f"config key `{key}` must be >= 1; got {getattr(cfg, key)}")
        if cfg.num_trace_inits < 0:
            raise ValueError(
                f"config key `num_trace_inits` must be >= 0; got {cfg.num_trace_inits}"
            )
        if cfg.order < 0:
            raise ValueError(f"config key `order` must be >= 0; got {cfg.order}")
        if cfg.horizon <= 0:
            raise ValueError(f"config key `horizon` must be > 0; got {cfg.horizon}")
    return cfg


def make_problem(cfg: SelfCalConfig, space, states) -> sc.SelfCalProblem:
    limits = sc.PhysicalLimits(
        cfg.max_thrust_to_weight,
        cfg.max_body_rate,
        cfg.max_angular_acceleration,
        cfg.min_thrust_to_weight,
    )
    return sc.SelfCalProblem(
        space,
        quad.error_indices(states),
        cfg.horizon,
        cfg.order,
        cfg.grid_dt,
        cfg.constraint_rate,
        limits,
        imu_dt=cfg.trace_imu_dt,
    )


class Store(ResultStore):
    """Completed optimisation results, checkpointed with orbax after each one."""

    def __init__(self, directory: str):
        super().__init__(directory, "selfcal")

    def get(self, key):
        return self.data.get(key)

    def put(self, key, res: sc.OptimizationResult):
        self.data[key] = {
            "lam": np.asarray(res.lam),
            "cost": np.asarray(res.cost),
            "initial_cost": np.asarray(res.initial_cost),
            "wall_time": np.asarray(res.wall_time),
            "iterations": np.asarray(res.iterations),
            "max_violation": np.asarray(res.max_violation),
        }
        self.step += 1
        self.mgr.save(self.step, self.data)
        return self.data[key]


def optimise(store, key, problem, lam0, objective, cfg, compiled, prog):
    hit = store.get(key)
    if hit is None:
        res = sc.optimize_trajectory(problem, lam0, objective, cfg.maxiter, cfg.tol, compiled)
        hit = store.put(key, res)
    prog.update(
        message=f"{key}: cost {float(hit['initial_cost']):.4g} -> "
        f"{float(hit['cost']):.4g} ({float(hit['wall_time']):.1f}s)"
    )
    return hit


def summarize(ev: sc.EkfEvaluation) -> dict:
    out = {}
    for name in ("p", "p_ip", "b_a", "b_omega"):
        out[name] = {
            "final_mean": float(ev.final[name].mean()),
            "final_std": float(ev.final[name].std()),
            "integrated_mean": float(ev.integrated[name].mean()),
            "integrated_std": float(ev.integrated[name].std()),
        }
    return out


def run(cfg: SelfCalConfig, outdir: str) -> dict:
    """Runs the whole protocol; returns the results dict (also written to results.json)."""
    configure_jax(cfg.compilation_cache)
    t_start = time.perf_counter()
    os.makedirs(outdir, exist_ok=True)
    store = Store(os.path.join(outdir, "checkpoints"))
    key = jax.random.PRNGKey(cfg.seed)
    k_scale, k_rand, k_pl, k_eval, k_wp = jax.random.split(key, 5)

    space = sc.selfcal_space(cfg.duration, cfg.pieces, cfg.degree, cfg.continuity)
    p1 = make_problem(cfg, space, ("p", "p_ip"))
    p2 = make_problem(cfg, space, ("p", "b_a"))
    print(
        f"[selfcal] space: {space.num_pieces} pieces, {space.num_params} null-space weights, "
        f"alpha={space.alpha}"
    )

    # -- initialisations --------------------------------------------------------------
    s_rand = sc.calibrate_scale(p1, k_scale, cfg.random_feasible_fraction)
    s_pl = sc.calibrate_scale(p1, k_scale, cfg.pl_feasible_fraction)
    rand_inits = sc.sample_feasible(p1, k_rand, s_rand, cfg.num_random_inits)
    pl_inits = sc.sample_feasible(p1, k_pl, s_pl, cfg.num_pl_inits, cfg.pl_min_utilisation)
    print(f"[selfcal] sampling scales: random {s_rand:.3g}, PL-random {s_pl:.3g}")

    comp1 = sc.compile_problem(p1, "observability")
    comp2 = sc.compile_problem(p2, "observability")
    n_opt = 2 * cfg.num_random_inits + cfg.num_pl_inits + cfg.num_trace_inits
    prog = Progress("optimise", n_opt, enabled=cfg.progress)

    # costs reuse the compiled objectives (a separate jit would compile them again)
    def cost1(lam):
        return comp1.value_and_grad(jnp.asarray(lam))[0]

    def cost2(lam):
        return comp2.value_and_grad(jnp.asarray(lam))[0]

    # -- Fig. 2.2 ---------------------------------------------------------------------
    fig22 = {"S1": [], "S2": []}
    for i, lam0 in enumerate(rand_inits):
        for tag, prob, comp in (("S1", p1, comp1), ("S2", p2, comp2)):
            fig22[tag].append(
                optimise(store, f"rand{i}_{tag}", prob, lam0, "observability", cfg, comp, prog)
            )
    # -- Fig. 2.3 ---------------------------------------------------------------------
    pl_opt = [
        optimise(store, f"pl{i}_S1", p1, lam0, "observability", cfg, comp1, prog)
        for i, lam0 in enumerate(pl_inits)
    ]
    # -- covariance-trace baseline (same solver; initialisations of the best of ours) --
    all_ours = [("pl", i, r) for i, r in enumerate(pl_opt)] + [
        ("rand", i, r) for i, r in enumerate(fig22["S1"])
    ]
    # representatives and trace initialisations come from feasible solutions only
    feasible = [e for e in all_ours if sc.is_feasible(p1, e[2]["lam"])]
    if not feasible:
        raise RuntimeError("no optimised trajectory satisfies the physical limits")
    all_ours = sorted(feasible, key=lambda e: float(e[2]["cost"]))
    trace_runs = []
    if cfg.num_trace_inits > 0:
        comp_tr = sc.compile_problem(p1, "covariance_trace")
        for kind, i, _ in all_ours[: cfg.num_trace_inits]:
            lam0 = (pl_inits if kind == "pl" else rand_inits)[i]
            tr = optimise(
                store, f"{kind}{i}_trace", p1, lam0, "covariance_trace", cfg, comp_tr, prog
            )
            trace_runs.append((kind, i, tr))

    # -- evaluation helpers -----------------------------------------------------------
    evaluator = sc.make_ekf_evaluator(p1)
    eval_key = iter(jax.random.split(k_eval, 10_000))

    def ekf(lam, runs):
        return sc.evaluate_trajectory(p1, lam, next(eval_key), runs, evaluator)

    heur = {"figure-eight": sc.figure_eight(space), "star": sc.star(space)}
    ev_prog = Progress(
        "evaluate", 2 * cfg.num_random_inits * 2 + 2 * cfg.num_pl_inits + 8, enabled=cfg.progress
    )

    def point(lam, runs):
        ev = ekf(lam, runs)
        ev_prog.update()
        return {
            "cost_S1": float(cost1(lam)),
            "cost_S2": float(cost2(lam)),
            "final_p_ip": float(ev.final["p_ip"].mean()),
            "final_b_a": float(ev.final["b_a"].mean()),
            "feasible": bool(sc.is_feasible(p1, lam)),
        }

    fig22_points = {
        "random": [point(l, cfg.fig22_runs) for l in rand_inits],
        "optimised_S1": [point(r["lam"], cfg.fig22_runs) for r in fig22["S1"]],
        "optimised_S2": [point(r["lam"], cfg.fig22_runs) for r in fig22["S2"]],
    }
    fig23_points = {
        "pl_random": [point(l, cfg.fig22_runs) for l in pl_inits],
        "optimised_S1": [point(r["lam"], cfg.fig22_runs) for r in pl_opt],
        "figure-eight": [point(heur["figure-eight"], cfg.fig22_runs)],
        "star": [point(heur["star"], cfg.fig22_runs)],
    }

    # -- Fig. 2.4: representatives ----------------------------------------------------
    def median_cost(lams):
        c = np.array([float(cost1(l)) for l in lams])
        return lams[int(np.argsort(c)[len(c) // 2])]

    reps = {"ours": all_ours[0][2]["lam"]}
    if trace_runs:
        reps["trace"] = min(trace_runs, key=lambda e: float(cost1(e[2]["lam"])))[2]["lam"]
    reps["PL-random"] = median_cost(pl_inits)
    reps["star"] = heur["star"]
    reps["figure-eight"] = heur["figure-eight"]
    reps["random"] = median_cost(rand_inits)
    evals = {}
    for name, lam in reps.items():
        evals[name] = ekf(lam, cfg.mc_runs)
        ev_prog.update(message=name)
    fig24 = {name: summarize(ev) for name, ev in evals.items()}
    for name, lam in reps.items():
        fig24[name]["cost_S1"] = float(cost1(lam))
        fig24[name]["utilisation"] = sc.constraint_utilisation(p1, lam)
    nees_ours = evals["ours"].nees
    t_imu = evals["ours"].times
    nees_after5 = float(nees_ours[t_imu >= 5.0].mean())

    # -- timing of ours vs trace on the same initialisations --------------------------
    timing = []
    ours_by_key = {f"{k}{i}": r for k, i, r in all_ours}
    for kind, i, tr in trace_runs:
        o = ours_by_key[f"{kind}{i}"]
        timing.append(
            {
                "init": f"{kind}{i}",
                "ours_wall_s": float(o["wall_time"]),
                "trace_wall_s": float(tr["wall_time"]),
                "ratio": float(tr["wall_time"]) / float(o["wall_time"]),
                "ours_iterations": int(o["iterations"]),
                "trace_iterations": int(tr["iterations"]),
            }
        )

    # -- waypoint task ----------------------------------------------------------------
    waypoint, waypoint_plot = None, None
    if cfg.waypoint.enabled:
        waypoint = run_waypoint(cfg, k_wp, next(eval_key))
        waypoint_plot = waypoint.pop("_plot", None)

    results = {
        "checks": acceptance_checks(fig24, waypoint, p1.calibration),
        "config": dataclasses.asdict(cfg),
        "choices": CHOICES,
        "sampling_scale": {"random": s_rand, "pl_random": s_pl},
        "fig22": fig22_points,
        "fig23": fig23_points,
        "fig24": fig24,
        "optimisation_timing": timing,
        "nees_mean_after_5s": nees_after5,
        "error_state_dim": quad.ERROR_DIM,
        "waypoint": waypoint,
        "num_feasible_optimised": len(all_ours),
        "num_optimised_S1": len(pl_opt) + len(fig22["S1"]),
        "wall_clock_s": time.perf_counter() - t_start,
    }
    write_json(os.path.join(outdir, "results.json"), results)
    table = report(results)
    with open(os.path.join(outdir, "table.txt"), "w") as fh:
        fh.write(table + "\n")
    print(table)
    plot_all(outdir, p1, reps, evals, fig22_points, fig23_points, fig24, waypoint_plot)
    print(f"[selfcal] results and plots written to {outdir}")
    return results


def acceptance_checks(fig24: dict, waypoint: dict | None, calibration) -> dict:
    """The chapter's headline claims, evaluated on this run's numbers."""
    ours = fig24["ours"]
    heur = [k for k in ("figure-eight", "star", "random", "PL-random") if k in fig24]
    b_a0 = float(np.sqrt(np.mean(np.square(calibration.b_a))))  # initial estimate is 0
    checks = {
        "ours_lowest_final_p_ip_vs_heuristics": all(
            ours["p_ip"]["final_mean"] < fig24[k]["p_ip"]["final_mean"] for k in heur
        ),
        "ours_final_b_a_over_initial": ours["b_a"]["final_mean"] / b_a0,
        "ours_final_b_a_below_10pct": ours["b_a"]["final_mean"] < 0.1 * b_a0,
    }
    if waypoint and "ours" in waypoint:
        checks["waypoint_p_ip_ratio_at_least_2"] = waypoint["ratio_integrated_p_ip"] >= 2.0
        checks["waypoint_p_improved"] = (
            waypoint["ratio_integrated_p"] > 1.0 and waypoint["welch_p_p"] < 0.01
        )
    return checks


def run_waypoint(cfg: SelfCalConfig, key, eval_key):
    wc = cfg.waypoint
    space = sc.waypoint_space(
        np.asarray(wc.points, float),
        np.asarray(wc.times, float),
        wc.pieces_per_segment,
        cfg.degree,
        cfg.continuity,
    )
    prob = make_problem(cfg, space, ("p", "p_ip"))
    lam_ms = minimum_snap(space)
    comp = sc.compile_problem(prob, "observability")
    prog = Progress("waypoint", wc.restarts, enabled=cfg.progress)
    best = None
    for i, k in enumerate(jax.random.split(key, wc.restarts)):
        lam0 = lam_ms + wc.perturbation * np.asarray(jax.random.normal(k, lam_ms.shape))
        res = sc.optimize_trajectory(prob, lam0, "observability", cfg.maxiter, cfg.tol, comp)
        feasible = sc.is_feasible(prob, res.lam)
        prog.update(message=f"restart {i}: cost {res.cost:.4g} feasible={feasible}")
        if feasible and (best is None or res.cost < best.cost):
            best = res
    evaluator = sc.make_ekf_evaluator(prob)
    ev_ms = sc.evaluate_trajectory(prob, lam_ms, eval_key, wc.runs, evaluator)
    out = {
        "min-snap": summarize(ev_ms),
        "min_snap_cost": float(comp.value_and_grad(lam_ms)[0]),
        "min_snap_feasible": bool(sc.is_feasible(prob, lam_ms)),
    }
    if best is None:
        out["error"] = "no feasible optimised waypoint trajectory"
        return out
    ev_ours = sc.evaluate_trajectory(prob, best.lam, eval_key, wc.runs, evaluator)
    from scipy.stats import ttest_ind

    out["ours"] = summarize(ev_ours)
    out["ours_cost"] = float(best.cost)
    for name in ("p", "p_ip"):
        a, b = ev_ms.integrated[name], ev_ours.integrated[name]
        out[f"ratio_integrated_{name}"] = float(a.mean() / b.mean())
        out[f"welch_p_{name}"] = float(
            ttest_ind(a, b, equal_var=False, alternative="greater").pvalue
        )
    out["_plot"] = {
        "lam_ms": lam_ms,
        "lam_ours": best.lam,
        "space": space,
        "prob": prob,
        "ev_ms": ev_ms,
        "ev_ours": ev_ours,
    }
    return out


CHOICES = {
    "quaternion": "Hamilton, scalar first; R = R(q) maps IMU to world; R = R_hat Exp(dtheta)",
    "gravity": "[0, 0, 9.81] m/s^2, world z up",
    "taylor": "order n = 3, horizon 0.1 s, u frozen at each expansion point",
    "gramian_grid": "trapezoid rule, 0.05 s grid, dt-weighted",
    "constraints": "20 Hz grid; c/g <= 1.5, |w| <= pi rad/s, |w_dot| <= 5 rad/s^2, c >= 0.1 g",
    "trajectory": "T = 30 s, 15 pieces, degree 6, C^4; rest at both ends; start yaw 0, end free",
    "time_scaling": "alpha = max(1, longest piece); local scaled time per piece",
    "null_space": "orthonormal SVD basis, pseudo-inverse particular solution",
    "optimiser": (
        "SciPy SLSQP with exact JAX gradients and constraint Jacobians; objective divided "
        "by |o(lambda0)|; constraints aggregated per piece by log-sum-exp (beta = 100) and "
        "tightened by 1 % of each limit; the best feasible iterate is kept if the last "
        "one is infeasible"
    ),
    "random": "N(0, s^2) null-space weights, s bisected for ~90 % feasible; redraw infeasible",
    "pl_random": "s bisected for ~20 % feasible; keep feasible with peak utilisation >= 0.8",
    "heuristics": "figure-eight and pentagram (20 m) on a rest-to-rest minimum-jerk phase, "
    "yaw (pi/2) sin(2 pi t/10), least-squares projected onto the space",
    "ekf": "error-state iterated EKF, 3 iterations, IMU 100 Hz (RK4 strapdown, inputs "
    "linearly interpolated), GPS 10 Hz, Joseph update, F_d to 2nd order",
    "noise": "accel 0.05 m/s^2, gyro 0.005 rad/s per sample; bias walks 1e-4, 1e-5; GPS 0.2 m",
    "initial_std": "p 0.2, v 0.1, theta 0.05, b_w 0.02, b_a 0.1, p_ip 0.2; truth for p,v,q",
    "trace_baseline": "tr of b_w, b_a, p_ip blocks, covariance along noise-free nominal",
    "representatives": "lowest cost for optimised methods, median cost for random ones",
    "waypoints": "spec 4.3 waypoints, 4 pieces/segment, rest at both ends, yaw(0) = 0",
    "rmse": "sqrt(mean over 3 axes of squared error); mean +- std over runs",
}


def report(r: dict) -> str:
    def pm(d, stat, fmt):
        return f"{d[stat + '_mean']:{fmt}}±{d[stat + '_std']:{fmt}}"

    rows = []
    for name, s in r["fig24"].items():
        rows.append(
            {
                "trajectory": name,
                "cost_S1": s["cost_S1"],
                "final p_ip [m]": pm(s["p_ip"], "final", ".4f"),
                "int p_ip [m s]": pm(s["p_ip"], "integrated", ".3f"),
                "final b_a [m/s2]": pm(s["b_a"], "final", ".4f"),
                "int b_a": pm(s["b_a"], "integrated", ".3f"),
            }
        )
    cols = [
        "trajectory",
        "cost_S1",
        "final p_ip [m]",
        "int p_ip [m s]",
        "final b_a [m/s2]",
        "int b_a",
    ]
    out = [
        f"Fig. 2.4: representative trajectories ({r['config']['mc_runs']} EKF runs each)",
        format_table(rows, cols),
    ]
    ours = r["fig24"]["ours"]["p_ip"]["final_mean"]
    base = min(v["p_ip"]["final_mean"] for k, v in r["fig24"].items() if k != "ours")
    out.append(f"best baseline / ours, final p_ip RMSE: {base / ours:.2f}x")
    out.append(
        f"mean NEES of ours after 5 s: {r['nees_mean_after_5s']:.2f} "
        f"(error-state dim {r['error_state_dim']})"
    )
    for t in r["optimisation_timing"]:
        out.append(
            f"optimisation wall-clock, init {t['init']}: ours {t['ours_wall_s']:.1f}s "
            f"({t['ours_iterations']} it), covariance trace {t['trace_wall_s']:.1f}s "
            f"({t['trace_iterations']} it), ratio {t['ratio']:.1f}x"
        )
    w = r.get("waypoint")
    if w and "ours" in w:
        rows = [
            {
                "quantity": f"{n} integrated RMSE",
                "min-snap": pm(w["min-snap"][n], "integrated", ".3f"),
                "ours": pm(w["ours"][n], "integrated", ".3f"),
                "ratio": w[f"ratio_integrated_{n}"],
                "Welch p": w[f"welch_p_{n}"],
            }
            for n in ("p", "p_ip")
        ]
        out += [
            "",
            "Table 2.1: waypoint task",
            format_table(rows, ["quantity", "min-snap", "ours", "ratio", "Welch p"]),
        ]
    elif w:
        out.append(f"waypoint task: {w.get('error')}")
    if "checks" in r:
        out += ["", "checks:"] + [f"  {k}: {v}" for k, v in r["checks"].items()]
    return "\n".join(out)


def plot_all(outdir, prob, reps, evals, fig22, fig23, fig24, waypoint):
    import matplotlib.pyplot as plt

    # RMSE over time (Fig. 2.1 style)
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
    save_figure(fig, os.path.join(outdir, "rmse_over_time.png"))

    # 3-D trajectories
    fig = plt.figure(figsize=(12, 4))
    t = prob.grid(0.05)
    for k, name in enumerate(("ours", "star", "figure-eight")):
        ax = fig.add_subplot(1, 3, k + 1, projection="3d")
        fs = sc.flat_states(prob.space, np.asarray(reps[name]), t)
        p = np.asarray(fs.position)
        ax.plot(p[:, 0], p[:, 1], p[:, 2])
        ax.set_title(name)
    save_figure(fig, os.path.join(outdir, "trajectories_3d.png"))

    # Fig. 2.4 bars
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
    save_figure(fig, os.path.join(outdir, "comparison_bars.png"))

    # Fig. 2.2 / 2.3 scatter
    for fname, pts, cost in (
        ("fig22_scatter.png", fig22, None),
        ("fig23_scatter.png", fig23, "S1"),
    ):
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        for ax, state in zip(axes, ("b_a", "p_ip"), strict=True):
            for label, ps in pts.items():
                c = "cost_S2" if (cost is None and label.endswith("S2")) else "cost_S1"
                ax.scatter([p[c] for p in ps], [p[f"final_{state}"] for p in ps], label=label)
            ax.set_xlabel("cost (own objective)")
            ax.set_ylabel(f"final RMSE {state}")
            ax.legend()
        save_figure(fig, os.path.join(outdir, fname))

    if waypoint is not None:
        d = waypoint
        fig = plt.figure(figsize=(12, 4))
        ax = fig.add_subplot(1, 2, 1, projection="3d")
        tw = d["prob"].grid(0.05)
        for label, lam in (("min-snap", d["lam_ms"]), ("ours", d["lam_ours"])):
            p = np.asarray(sc.flat_states(d["space"], np.asarray(lam), tw).position)
            ax.plot(p[:, 0], p[:, 1], p[:, 2], label=label)
        ax.legend()
        ax2 = fig.add_subplot(1, 2, 2)
        for label, ev in (("min-snap", d["ev_ms"]), ("ours", d["ev_ours"])):
            time_series_band(ax2, ev.times, ev.rmse["p_ip"], label=f"{label} p_ip")
        ax2.set_yscale("log")
        ax2.set_xlabel("t [s]")
        ax2.legend()
        save_figure(fig, os.path.join(outdir, "waypoint.png"))


@hydra.main(config_path="../configs", config_name="selfcal", version_base="1.3")
def main(raw: DictConfig) -> None:
    cfg = parse_config(OmegaConf.to_container(raw, resolve=True))
    outdir = hydra.core.hydra_config.HydraConfig.get().runtime.output_dir
    run(cfg, outdir)


if __name__ == "__main__":
    main()
