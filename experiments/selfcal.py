"""Observability-aware trajectory optimisation for self-calibration (dissertation ch. 2).

Reproduces Figs. 2.2-2.4 and Table 2.1 of the dissertation:

1. Fig. 2.2: random initial trajectories optimised for S1 = {p, p_ip} and S2 = {p, b_a};
   final RMSE of p_ip and b_a against cost.
2. Fig. 2.3: PL-random initialisations optimised for S1, with figure-eight and star.
3. Covariance-trace baseline: same solver and initialisations; wall-clock ratio.
4. Fig. 2.4: representative trajectories, ``evaluation.mc_runs`` EKF runs each.
5. Table 2.1: waypoint navigation, ours vs minimum snap.

Usage::

    python experiments/selfcal.py                       # small default
    python experiments/selfcal.py --config-name selfcal_paper
    python experiments/selfcal.py -m problem.horizon=0.05,0.1,0.2   # sweep

Config groups (``configs/selfcal/<group>/default.yaml``): ``trajectory``
(:class:`~perceptjax.planning.selfcal.SpaceConfig`), ``problem`` (``ProblemConfig``),
``limits`` (``PhysicalLimits``), ``solver`` (``SolverConfig``), ``init``, ``evaluation``
and ``waypoint`` (:mod:`perceptjax.planning.selfcal_study`).

Writes ``results.json``, ``table.txt``, PNG plots and ``checkpoints/`` into the Hydra run
folder; re-running in the same folder (``hydra.run.dir=<folder>``) restores every
completed optimisation whose initialisation and settings are unchanged.
"""

import jax
import jax.numpy as jnp
import numpy as np

from perceptjax.io import Experiment, configure_jax, experiment_main, to_dict
from perceptjax.planning import selfcal as sc
from perceptjax.planning import selfcal_study as study
from perceptjax.planning.selfcal_plots import plot_study, plot_waypoint
from perceptjax.planning.selfcal_study import SelfCalStudyConfig
from perceptjax.systems import quadrotor_imu_gps as quad
from perceptjax.trajectory import minimum_snap


def run(cfg: SelfCalStudyConfig, outdir: str) -> dict:
    """Runs the whole protocol; returns the results dict (also written to results.json)."""
    configure_jax(cfg.compilation_cache)
    exp = Experiment(outdir, "selfcal", total=study.num_steps(cfg), progress=cfg.progress)
    k_scale, k_rand, k_pl, k_eval, k_wp = jax.random.split(jax.random.PRNGKey(cfg.seed), 5)
    ini, runs = cfg.init, cfg.evaluation

    space = cfg.trajectory.space()
    p1 = cfg.problem.problem(space, ("p", "p_ip"), cfg.limits)
    p2 = cfg.problem.problem(space, ("p", "b_a"), cfg.limits)
    print(
        f"[selfcal] space: {space.num_pieces} pieces, {space.num_params} null-space weights, "
        f"alpha={space.alpha}"
    )

    # -- initialisations --------------------------------------------------------------
    s_rand = sc.calibrate_scale(p1, k_scale, ini.random_feasible_fraction)
    s_pl = sc.calibrate_scale(p1, k_scale, ini.pl_feasible_fraction)
    rand_inits = sc.sample_feasible(p1, k_rand, s_rand, ini.num_random_inits)
    pl_inits = sc.sample_feasible(p1, k_pl, s_pl, ini.num_pl_inits, ini.pl_min_utilisation)
    print(f"[selfcal] sampling scales: random {s_rand:.3g}, PL-random {s_pl:.3g}")

    comp1 = sc.compile_problem(p1, "observability")
    comp2 = sc.compile_problem(p2, "observability")
    # costs reuse the compiled objectives (a separate jit would compile them again)
    cost1 = lambda lam: comp1.value_and_grad(jnp.asarray(lam))[0]  # noqa: E731
    cost2 = lambda lam: comp2.value_and_grad(jnp.asarray(lam))[0]  # noqa: E731

    def optimise(name, prob, lam0, objective, comp, *settings):
        settings = settings or (cfg.trajectory, cfg.problem, cfg.limits, cfg.solver)
        return exp.unit(
            study.optimisation_key(name, lam0, objective, *settings),
            lambda: study.optimise(prob, lam0, objective, cfg.solver, comp),
            name=name,
            describe=study.describe_optimisation,
        )

    # -- Fig. 2.2 / 2.3 optimisations ---------------------------------------------------
    fig22 = {"S1": [], "S2": []}
    for i, lam0 in enumerate(rand_inits):
        for tag, prob, comp in (("S1", p1, comp1), ("S2", p2, comp2)):
            fig22[tag].append(optimise(f"rand{i}_{tag}", prob, lam0, "observability", comp))
    pl_opt = [
        optimise(f"pl{i}_S1", p1, lam0, "observability", comp1) for i, lam0 in enumerate(pl_inits)
    ]
    # -- covariance-trace baseline (same solver; initialisations of the best of ours) --
    ours = study.feasible_by_cost(p1, {"pl": pl_opt, "rand": fig22["S1"]})
    trace_runs = []
    if ini.num_trace_inits > 0:
        comp_tr = sc.compile_problem(p1, "covariance_trace")
        for kind, i, _ in ours[: ini.num_trace_inits]:
            lam0 = (pl_inits if kind == "pl" else rand_inits)[i]
            tr = optimise(f"{kind}{i}_trace", p1, lam0, "covariance_trace", comp_tr)
            trace_runs.append((kind, i, tr))

    # -- EKF evaluations (one key per evaluation, in this order) ------------------------
    evaluator = sc.make_ekf_evaluator(p1)
    eval_key = iter(jax.random.split(k_eval, 10_000))

    def ekf(lam, n, name=None):
        ev = sc.evaluate_trajectory(p1, lam, next(eval_key), n, evaluator)
        exp.progress.update(message=name)
        return ev

    def point(lam):
        return study.scatter_point(p1, lam, ekf(lam, runs.fig22_runs), cost1, cost2)

    heur = {"figure-eight": sc.figure_eight(space), "star": sc.star(space)}
    fig22_points = {
        "random": [point(lam) for lam in rand_inits],
        "optimised_S1": [point(r["lam"]) for r in fig22["S1"]],
        "optimised_S2": [point(r["lam"]) for r in fig22["S2"]],
    }
    fig23_points = {
        "pl_random": [point(lam) for lam in pl_inits],
        "optimised_S1": [point(r["lam"]) for r in pl_opt],
        "figure-eight": [point(heur["figure-eight"])],
        "star": [point(heur["star"])],
    }

    # -- Fig. 2.4: representatives ----------------------------------------------------
    inits = {"PL-random": pl_inits, "random": rand_inits}
    reps = study.representatives(ours, trace_runs, inits, heur, cost1)
    evals = {name: ekf(lam, runs.mc_runs, name) for name, lam in reps.items()}
    fig24 = study.fig24_summary(p1, reps, evals, cost1)
    nees_after5 = float(evals["ours"].nees[evals["ours"].times >= 5.0].mean())
    plots = plot_study(outdir, p1, reps, evals, fig22_points, fig23_points, fig24)

    # -- Table 2.1: waypoint task -----------------------------------------------------
    waypoint = None
    if cfg.waypoint.enabled:
        waypoint, wp_plots = run_waypoint(cfg, exp, optimise, k_wp, next(eval_key))
        plots += wp_plots

    results = {
        "checks": study.acceptance_checks(fig24, waypoint, p1.calibration),
        "config": to_dict(cfg),
        "choices": study.CHOICES,
        "sampling_scale": {"random": s_rand, "pl_random": s_pl},
        "fig22": fig22_points,
        "fig23": fig23_points,
        "fig24": fig24,
        "optimisation_timing": study.timing_rows(ours, trace_runs),
        "nees_mean_after_5s": nees_after5,
        "error_state_dim": quad.ERROR_DIM,
        "waypoint": waypoint,
        "num_feasible_optimised": len(ours),
        "num_optimised_S1": len(pl_opt) + len(fig22["S1"]),
        "plots": plots,
    }
    exp.finish(results, study.report(results))
    return results


def run_waypoint(cfg: SelfCalStudyConfig, exp: Experiment, optimise, key, eval_key):
    """Table 2.1: the best feasible of ``waypoint.restarts`` optimisations from perturbed
    minimum-snap weights against minimum snap itself. Returns ``(summary, plot files)``."""
    wc = cfg.waypoint
    space = wc.space(cfg.trajectory)
    prob = cfg.problem.problem(space, ("p", "p_ip"), cfg.limits)
    lam_ms = minimum_snap(space)
    comp = sc.compile_problem(prob, "observability")
    task = {"times": wc.times, "points": wc.points, "pieces": wc.pieces_per_segment}
    settings = (task, cfg.trajectory, cfg.problem, cfg.limits, cfg.solver)
    best = None
    for i, k in enumerate(jax.random.split(key, wc.restarts)):
        lam0 = lam_ms + wc.perturbation * np.asarray(jax.random.normal(k, lam_ms.shape))
        res = optimise(f"waypoint{i}", prob, lam0, "observability", comp, *settings)
        if sc.is_feasible(prob, res["lam"]) and (
            best is None or float(res["cost"]) < float(best["cost"])
        ):
            best = res
    evaluator = sc.make_ekf_evaluator(prob)
    ev_ms = sc.evaluate_trajectory(prob, lam_ms, eval_key, wc.runs, evaluator)
    exp.progress.update(message="waypoint min-snap")
    out = {
        "min-snap": study.summarize(ev_ms),
        "min_snap_cost": float(comp.value_and_grad(lam_ms)[0]),
        "min_snap_feasible": bool(sc.is_feasible(prob, lam_ms)),
    }
    if best is None:
        out["error"] = "no feasible optimised waypoint trajectory"
        return out, []
    ev_ours = sc.evaluate_trajectory(prob, best["lam"], eval_key, wc.runs, evaluator)
    exp.progress.update(message="waypoint ours")
    out["ours"] = study.summarize(ev_ours)
    out["ours_cost"] = float(best["cost"])
    out.update(study.waypoint_comparison(ev_ms, ev_ours))
    lams = {"min-snap": lam_ms, "ours": best["lam"]}
    plots = plot_waypoint(exp.outdir, prob, lams, {"min-snap": ev_ms, "ours": ev_ours})
    return out, plots


main = experiment_main(run, "../configs/selfcal", "selfcal", SelfCalStudyConfig)


if __name__ == "__main__":
    main()
