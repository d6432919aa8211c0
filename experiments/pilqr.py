"""PILQR against LQR-FLM and PI² on MJX tasks (dissertation ch. 6, spec §4–§5, E1/E2/E3/E5).

Protocol: for every algorithm and seed, one GPS learner (:func:`perceptjax.control.gps.gps`)
trains one TVLG policy per condition from ``N(0, σ₀² I)``; each iteration rolls out
``samples`` episodes per condition (PI² may get ``pi2_sample_multiplier`` times as many, as
in A.1.4), fits the dynamics with the GMM prior (``prior``) and applies the local optimiser
(``local``); with ``mdgps`` a network policy is trained alongside and evaluated on
``test_episodes`` random starts, and ``baselines`` (PPO / SAC, substitutes for TRPO / DDPG)
are trained on the same task. Claim checks and summaries: :mod:`perceptjax.control.pilqr_study`.

Usage::

    python experiments/pilqr.py                                 # pusher, small budget
    python experiments/pilqr.py --config-name pilqr_paper       # 20 × 20 episodes, 3 seeds
    python experiments/pilqr.py task=reacher samples=3 prior.pool=true
    python experiments/pilqr.py local.step_base=[0.1,0.05] 'algorithms=[lqr_flm]'
    python experiments/pilqr.py --config-name pilqr_reacher     # MDGPS networks vs PPO / SAC
    python experiments/pilqr.py --config-name pilqr_door        # door opening, 4 corners

Writes ``results.json``, ``table.txt``, PNG plots and ``checkpoints/`` (orbax, after every
iteration; re-running in the same folder resumes mid-run) into the Hydra run folder.
"""

import jax
import numpy as np

from perceptjax.control import pilqr_study as study
from perceptjax.control import plots
from perceptjax.control.gps import gps
from perceptjax.control.pilqr import local_optimizer
from perceptjax.core.sharding import batch_mesh
from perceptjax.io import Experiment, experiment_main, format_table, to_dict, unit_key
from perceptjax.io.runtime import configure_jax
from perceptjax.learning import baselines as bl


def run(cfg: study.PILQRExperiment, outdir: str) -> dict:
    configure_jax(cfg.compilation_cache)
    env = cfg.task.make()
    conditions = cfg.task.condition_indices(env)
    total = len(cfg.algorithms) * cfg.seeds * cfg.iterations + cfg.baselines.num_runs
    exp = Experiment(outdir, "pilqr", total=total, progress=cfg.progress)
    test_keys = jax.random.split(jax.random.PRNGKey(10_000 + cfg.seed), cfg.test_episodes)
    # What a learning run depends on (not `iterations`, so a finished run can be extended).
    settings = (cfg.task, cfg.local, cfg.prior, cfg.mdgps, cfg.sigma0, cfg.seed, cfg.test_episodes)
    if cfg.init.kind != "zero":  # (keeps the keys of earlier zero-init runs)
        settings += (cfg.init,)
    init_policies = cfg.init.policies(env, conditions, cfg.sigma0)
    results = {}
    for alg in cfg.algorithms:
        N = cfg.samples_for(alg)
        learner = gps(
            env,
            local_optimizer(alg, cfg.local),
            conditions,
            N,
            cfg.sigma0,
            cfg.prior,
            cfg.mdgps,
            init_policies=init_policies,
        )
        step = study.gps_step(
            learner, env, cfg.mdgps, test_keys, batch_mesh(cfg.devices), conditions
        )
        results[alg] = []
        for s in range(cfg.seeds):
            _, history = exp.train(
                unit_key(f"{alg}_seed{s}", N, *settings),
                step,
                learner.init(jax.random.PRNGKey(cfg.seed)),
                jax.random.fold_in(jax.random.PRNGKey(cfg.seed), s),
                cfg.iterations,
                record=study.record,
                check=study.finite_check(conditions),
                describe=study.describe(cfg.mdgps is not None),
            )
            history["episodes_per_condition"] = N * np.arange(1, cfg.iterations + 1)
            results[alg].append(history)

    def run_baseline(label, bcfg, fn):
        return exp.unit(unit_key(f"baseline_{label}", bcfg, cfg.task), fn, name=label)

    baselines = {
        name: bl.sweep(
            env,
            name,
            cfg.baselines,
            cfg.mdgps.hidden,
            cfg.seed,
            run_baseline,
            log=lambda m: print(f"[pilqr] {m}", flush=True),
        )
        for name in cfg.baselines.algorithms
    }
    summary, rows = study.summarize(cfg, env, conditions, results)
    rows += study.baseline_rows(baselines)
    radius = float(env.goal_radius)
    label = getattr(env, "metric_label", "final distance [m]")
    files = [plots.learning_curves(outdir, cfg.task.name, conditions, results, radius, label)]
    if "pilqr" in results:
        files.append(plots.step_rule(outdir, conditions, results["pilqr"][0]))
    if cfg.mdgps is not None:
        files.append(
            plots.network_policies(
                outdir,
                cfg.task.name,
                results,
                baselines,
                len(conditions),
                cfg.test_episodes,
                label,
            )
        )
    out = {
        "config": to_dict(cfg),
        "task": cfg.task.name,
        "conditions": list(conditions),
        "goal_radius": radius,
        "summary": summary,
        "history": results,
        "baselines": baselines,
        "checks": study.checks(cfg, env, conditions, summary, results, baselines),
        "plots": files,
    }
    table = format_table(rows, ["algorithm", "condition", "episodes", "final distance", "success"])
    exp.finish(out, table)
    return out


main = experiment_main(run, "../configs/pilqr", "pilqr", study.PILQRExperiment)


if __name__ == "__main__":
    main()
