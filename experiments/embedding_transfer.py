"""Transfer of skill embeddings on the 7-DoF manipulation scenes (dissertation ch. 8,
spec §6–§8 R4–R8, §11 E4–E7).

Per seed: pre-training on the scene's two tasks (ours, no inference network, task
selection), the E7 coverage of each embedding, and transfer to the scene's new task
(ours, no inference network, task selection, from scratch); see
``perceptjax.learning.embedding_transfer``.

Usage::

    python experiments/embedding_transfer.py                            # L-wall, CPU scale
    python experiments/embedding_transfer.py scene=spring_wall
    python experiments/embedding_transfer.py --config-name embedding_transfer_paper scene=rail_push

Writes ``results.json`` (with the checks), ``table.txt``, PNG plots and ``checkpoints/``
(orbax: learner states every ``checkpoint_every`` iterations, each finished unit; re-running
in the same folder resumes) into the Hydra run folder.
"""

from perceptjax.io import Experiment, configure_jax, experiment_main, to_dict
from perceptjax.io.experiment import unit_key
from perceptjax.learning import embedding_transfer as study
from perceptjax.learning import embedding_transfer_plots as plots


def run(cfg: study.TransferStudyConfig, outdir: str) -> dict:
    configure_jax(cfg.compilation_cache)
    cfg.validate()
    pre_units = [(s, m) for s in cfg.seeds for m in cfg.pretrained()]
    trans_units = [(s, m) for s in cfg.seeds for m in cfg.methods]
    total = sum(1 + cfg.iterations(cfg.pretrain_episodes, cfg.learner) for _ in pre_units)
    total += sum(1 + cfg.iterations(cfg.transfer_episodes, cfg.transfer) for _ in trans_units)
    exp = Experiment(outdir, "embedding_transfer", total=total, progress=cfg.progress)
    pre = {
        (s, m): exp.unit(
            unit_key(
                f"pre_{cfg.scene}_{m}_s{s}",
                cfg.horizon,
                cfg.pretrain_episodes,
                cfg.pretrain_config(m),
                cfg.eval_episodes,
                cfg.coverage_episodes,
                cfg.resample_every,
                *cfg.env_key(),
            ),
            lambda s=s, m=m: study.pretrain_unit(cfg, s, m, exp),
            name=f"pre-train {m} seed {s}",
        )
        for s, m in pre_units
    }
    trans = {
        (s, m): exp.unit(
            unit_key(
                f"transfer_{cfg.scene}_{m}_s{s}",
                cfg.horizon,
                cfg.transfer_episodes,
                cfg.transfer,
                cfg.embedding_scale,
                cfg.eval_episodes,
                *(() if m == "from_scratch" else (cfg.pretrain_episodes, cfg.pretrain_config(m))),
                *cfg.env_key(),
            ),
            lambda s=s, m=m: study.transfer_unit(cfg, s, m, pre.get((s, m)), exp),
            name=f"transfer {m} seed {s}",
        )
        for s, m in trans_units
    }
    summary = study.summarize(cfg, pre, trans)
    out = {
        "config": to_dict(cfg),
        "choices": study.choices(cfg),
        "methods": summary,
        "checks": study.checks(cfg, summary),
        "plots": plots.plot_all(outdir, cfg, pre, trans),
    }
    exp.finish(out, study.table(summary))
    return out


main = experiment_main(
    run, "../configs/embedding_transfer", "embedding_transfer", study.TransferStudyConfig
)


if __name__ == "__main__":
    main()
