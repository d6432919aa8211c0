"""Transferable skill embeddings on the point mass (dissertation ch. 8, spec §7, §11).

Runs, per seed (``perceptjax.learning.embedding_study.RUNS``): PM-2 with and without the
inference term (E1), PM-4 with the Bernoulli and the Gaussian embedding (E2), PM-dup (E3);
every run logs the off-policy health signals (E8).

Usage::

    python experiments/embedding.py                                # default (minutes on CPU)
    python experiments/embedding.py --config-name embedding_paper  # 3 seeds, 1000 episodes
    python experiments/embedding.py 'runs=[e3_dup]' learner.alpha1=0.1

Writes ``results.json`` (with the E1–E3 / E8 checks), ``table.txt``, PNG plots and
``checkpoints/`` (orbax: the learner state every ``checkpoint_every`` iterations, each
finished run as a unit; re-running in the same folder resumes) into the Hydra run folder.
"""

from perceptjax.io import Experiment, configure_jax, experiment_main, to_dict
from perceptjax.io.experiment import unit_key
from perceptjax.learning import embedding_plots as plots
from perceptjax.learning import embedding_study as study


def run(cfg: study.PointMassStudyConfig, outdir: str) -> dict:
    configure_jax(cfg.compilation_cache)
    cfg.validate()
    units = [(s, r) for s in cfg.seeds for r in cfg.runs]
    exp = Experiment(
        outdir, "embedding", total=len(units) * (1 + cfg.iterations()), progress=cfg.progress
    )
    results = {
        (s, r): exp.unit(
            unit_key(
                f"run_{r}_s{s}",
                cfg.horizon,
                cfg.episodes,
                cfg.run_config(r),
                cfg.eval,
                *study._radius(cfg),
            ),
            lambda s=s, r=r: study.run_unit(cfg, s, r, exp),
            name=f"{r} seed {s}",
        )
        for s, r in units
    }
    summary = study.summarize(cfg, results)
    out = {
        "config": to_dict(cfg),
        "choices": study.choices(cfg),
        "runs": summary,
        "checks": study.checks(cfg, summary),
        "plots": plots.plot_all(outdir, cfg, results),
    }
    exp.finish(out, study.table(summary))
    return out


main = experiment_main(run, "../configs/embedding", "embedding", study.PointMassStudyConfig)


if __name__ == "__main__":
    main()
