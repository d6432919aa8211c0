"""Active articulation model estimation (dissertation ch. 4).

Protocol (spec §2.8, §5, §7):

1. Strategy comparison (Fig. 4.7, E1): cabinet door, ``comparison.mode`` outcomes
   (default: the dissertation's 30° threshold rule), KL vs expected entropy vs random,
   ``comparison.actions`` actions, ``comparison.runs`` runs each.
2. Scenarios (Figs. 4.8–4.10, E2–E5): KL selection on the door, eraser, locked drawer and
   stapler, ``scenarios.mode`` outcomes (default: MuJoCo physics).
3. Passive baseline (R4): BIC over the best MLESAC fit of each type on the demonstration.
4. γ calibration (E6): physics outcomes of actions at a grid of angles to the true
   tangent (``calibration.scenarios``) and the maximum-likelihood γ of (4.6) for them.

Per action: model-type fractions, entropy over types (bits), probability of the true
type, weighted std of the true type's canonical parameters, the chosen direction and its
outcome. Checks E1–E6 are evaluated and written with the results. The config groups and
the pieces are in :mod:`perceptjax.planning.articulation_study`.

Usage::

    python experiments/articulation.py                      # default (minutes on CPU)
    python experiments/articulation.py --config-name articulation_paper
    python experiments/articulation.py -m sensor.gamma=1,2,3,5   # sensitivity sweep

Writes ``results.json``, ``table.txt``, PNG plots and ``checkpoints/`` (orbax, one unit
per run; re-running in the same folder resumes) into the Hydra run folder.
"""

from perceptjax.io import Experiment, configure_jax, experiment_main, to_dict
from perceptjax.planning import articulation_plots as plots
from perceptjax.planning import articulation_study as study


def run(cfg: study.ArticulationStudyConfig, outdir: str) -> dict:
    configure_jax(cfg.compilation_cache)
    units = study.plan_units(cfg)
    exp = Experiment(outdir, "articulation", total=len(units), progress=cfg.progress)
    keys = [study.episode_key(cfg, u) for u in units]
    exp.expect(keys)
    episode = study.episode_runner(cfg)
    runs = [
        exp.unit(
            key,
            lambda u=u: episode(u),
            name=u.label,
            describe=study.describe_episode,
        )
        for u, key in zip(units, keys, strict=True)
    ]
    comparison, scenarios = study.stack_runs(units, runs)
    passive = study.passive_baseline(cfg)
    calibration = study.calibrate_gamma(cfg.calibration, cfg.seed)
    results = {
        "config": to_dict(cfg),
        "choices": study.choices(cfg),
        "comparison": comparison,
        "scenarios": scenarios,
        "passive_bic": passive,
        "gamma_calibration": calibration,
        "checks": study.checks(cfg, comparison, scenarios, passive, calibration),
        "plots": plots.plot_all(outdir, comparison, scenarios),
    }
    exp.finish(results, study.table(cfg, comparison, scenarios))
    return results


main = experiment_main(
    run, "../configs/articulation", "articulation", study.ArticulationStudyConfig
)


if __name__ == "__main__":
    main()
