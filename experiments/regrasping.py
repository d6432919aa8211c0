"""Self-supervised tactile regrasping (dissertation ch. 5).

Protocol (spec §5 S1–S5, §7 E1–E6), per seed:

1. per training object (cylinder, box, ball): S1 stability prediction (ST-HMP + linear
   SVM, 5-fold CV), S2 REPS on the linear regrasp policy (checkpointed every update), S3
   success after 0–3 regrasps with the E4 controls, and the S4 transfer examples;
2. S4 the 546-parameter network on the pooled transfer set, S5 one regrasp with it on the
   three objects and the novel one.

The pieces are in :mod:`perceptjax.learning.regrasp_study`.

Usage::

    python experiments/regrasping.py                           # default (minutes on CPU)
    python experiments/regrasping.py --config-name regrasping_paper
    python experiments/regrasping.py s2.epsilon=1.0            # REPS bound sweep point

Writes ``results.json``, ``table.txt``, PNG plots and ``checkpoints/`` (orbax: one unit
per seed and object, REPS updates mid-unit; re-running in the same folder resumes) into
the Hydra run folder.
"""

import os

if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"  # headless rendering of the frame strip (before MuJoCo)

from perceptjax.io import Experiment, configure_jax, experiment_main, to_dict  # noqa: E402
from perceptjax.io.experiment import unit_key  # noqa: E402
from perceptjax.learning import regrasp_plots as plots  # noqa: E402
from perceptjax.learning import regrasp_study as study  # noqa: E402


def run(cfg: study.RegraspStudyConfig, outdir: str) -> dict:
    configure_jax(cfg.compilation_cache)
    cfg.validate()
    units = [(s, o) for s in cfg.seeds for o in cfg.objects]
    exp = Experiment(
        outdir,
        "regrasping",
        total=len(units) * (2 + cfg.s2.updates) + len(cfg.seeds),
        progress=cfg.progress,
    )
    settings = (cfg.scene, cfg.features, cfg.s1, cfg.s2, cfg.s3, cfg.transfer, cfg.sensor_noise)
    runs = {
        (s, o): exp.unit(
            unit_key(f"object_s{s}_{o}", *settings),
            lambda s=s, o=o: study.object_unit(cfg, s, o, exp),
            name=f"{o} seed {s}",
        )
        for s, o in units
    }
    ceiling = {
        f"{o} seed {s}": exp.unit(
            unit_key(f"ceiling_s{s}_{o}", *settings),
            lambda s=s, o=o: study.linear_ceiling(cfg, s, o, runs[(s, o)]["s1"]),
            name=f"{o} seed {s} linear ceiling",
        )
        for s, o in units
    }
    transfer = None
    if set(cfg.objects) == set(study.TRAINING_OBJECTS):
        per_seed = {
            s: exp.unit(
                unit_key(f"transfer_s{s}", *settings),
                lambda s=s: study.transfer_unit(cfg, s, {o: runs[(s, o)] for o in cfg.objects}),
                name=f"transfer seed {s}",
            )
            for s in cfg.seeds
        }
        transfer = study.summarize_transfer(cfg, per_seed)
    summary = study.summarize(cfg, runs)
    results = {
        "config": to_dict(cfg),
        "choices": study.choices(cfg),
        "objects": summary,
        "transfer": transfer,
        "linear_ceiling": ceiling,
        "checks": study.checks(cfg, summary, transfer),
        "plots": plots.plot_all(outdir, cfg, runs, summary, transfer),
    }
    exp.finish(results, study.table(summary, transfer))
    return results


main = experiment_main(run, "../configs/regrasping", "regrasping", study.RegraspStudyConfig)


if __name__ == "__main__":
    main()
