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

The config (``configs/tracking/``) has one group per library object: ``scene``
(:class:`perceptjax.systems.multirobot.TrackingScene`), ``cost``
(:class:`perceptjax.planning.tracking.TrackingCost`), ``planner`` and ``evaluation``
(:mod:`perceptjax.planning.tracking_study`); the protocol keys stay at the top.

Usage::

    python experiments/tracking.py                          # small default (minutes)
    python experiments/tracking.py --config-name tracking_paper
    python experiments/tracking.py -m planner.kappa=5,20    # sweep
    python experiments/tracking.py scene.num_robots=5 planner.samples=1024

Writes ``results.json``, ``table.txt``, PNG plots and ``checkpoints/`` into the Hydra run
folder; re-running in the same folder (``hydra.run.dir=<folder>``) resumes from the
completed episode batches.
"""

import jax
import numpy as np

from perceptjax.io import Experiment, configure_jax, experiment_main, to_dict
from perceptjax.planning import tracking_study as ts
from perceptjax.planning.tracking_plots import study_plots


def run(cfg: ts.TrackingStudyConfig, outdir: str) -> dict:
    if cfg.cpu_devices:
        jax.config.update("jax_num_cpu_devices", cfg.cpu_devices)  # before any computation
    configure_jax(cfg.compilation_cache)
    samples, t_ours_plan = cfg.planner.samples, None
    if samples == 0 and (set(ts.SAMPLERS) & set(cfg.methods)):
        samples, t_ours_plan = ts.calibrate_samples(cfg)
    print(f"[tracking] sampling budget N_s = {samples}")

    oracle = None
    if cfg.evaluation.oracle_points:
        k = cfg.evaluation.oracle_points
        path = ts.mr.figure_eight(200, cfg.scene.dt)[:: max(200 // k, 1)][:k]
        print(f"[tracking] static-oracle pre-check on {len(path)} figure-eight points")
        oracle = ts.static_oracle(
            cfg.scene, cfg.cost, cfg.planner.kappa, path, margin=cfg.planner.margin
        )
        print(
            f"[tracking] oracle: covariance gap (frustum-only / occlusion-aware) >= 2 on "
            f"{100 * oracle['fraction_gap_ge_2']:.0f} % of the points, median "
            f"{oracle['median_gap']:.2f}"
        )

    units = ts.episode_units(cfg, samples)
    exp = Experiment(outdir, "tracking", total=len(units), progress=cfg.progress)
    exp.expect(ts.episode_key(cfg, u) for u in units)
    batches = {
        u.name: exp.unit(
            ts.episode_key(cfg, u),
            lambda u=u: ts.episode_batch(cfg, u),
            name=u.name,
            describe=lambda b: f"avg err {np.asarray(b['error_sq']).mean():.3g} m²",
        )
        for u in units
    }
    summary = {k: ts.summarize(b, cfg.evaluation.low_altitude) for k, b in batches.items()}
    table, checks = ts.method_comparison(cfg, summary)
    team, study = ts.study_checks(cfg, summary)
    timing = ts.mpc_step_timing(cfg)
    for n in cfg.team_sizes:
        mean, std = (1e3 * timing[f"ours_n{n}"][k] for k in ("mean_s", "std_s"))
        print(f"[tracking] MPC step, {n} robots: {mean:.1f} ± {std:.1f} ms")
    checks |= study | ts.timing_check(cfg, timing)
    if cfg.scene.columns:
        checks["columns"] = ts.columns_comparison(cfg, summary)

    calibration = {
        f"{m}_n{n}": ts.availability_calibration(cfg, n, m)
        for n in cfg.evaluation.calibration_teams
        for m in ("no_occ", "ours")
    }
    for k, c in calibration.items():
        kinds = ", ".join(
            f"{kind} {v['mean_predicted']:.2f} -> {v['delivered']:.2f}"
            for kind, v in c["per_link_kind"].items()
        )
        print(f"[tracking] calibration {k} (predicted -> delivered): {kinds}")

    results = {
        "config": to_dict(cfg),
        "sampling_budget_Ns": samples,
        "ours_plan_time_at_calibration_s": t_ours_plan,
        "choices": ts.choices(cfg),
        "summary": summary,
        "static_oracle": oracle,
        "availability_calibration": calibration,
        "team_size_avg_error_m2": team,
        "timing": timing,
        "checks": checks,
        "plots": study_plots(exp.outdir, cfg, batches),
    }
    exp.finish(results, table)
    return results


main = experiment_main(run, "../configs/tracking", "tracking", ts.TrackingStudyConfig)


if __name__ == "__main__":
    main()
