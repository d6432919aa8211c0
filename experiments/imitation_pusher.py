"""Multi-modal imitation on the gripper-pusher with an actuated gripper (dissertation ch. 7,
E7): separate grasp and push demonstrations, one policy with a latent intention.

Runs, per seed (``perceptjax.learning.imitation_pusher.RUNS``): the intention cost
(``e7_info``) and plain GAIL (``e7_gail``). The scripted demonstrations are made once.

Usage::

    python experiments/imitation_pusher.py                                        # CPU scale
    python experiments/imitation_pusher.py --config-name imitation_pusher_paper   # spec scale

Writes ``results.json`` (with the E7 / E6 / E8 checks), ``table.txt``, PNG plots and
``checkpoints/`` (orbax; re-running in the same folder resumes) into the Hydra run folder.
"""

import jax

from perceptjax.io import Experiment, configure_jax, experiment_main, to_dict
from perceptjax.io.experiment import unit_key
from perceptjax.learning import imitation_pusher as study


def run(cfg: study.PusherImitationConfig, outdir: str) -> dict:
    configure_jax(cfg.compilation_cache)
    jax.config.update("jax_enable_x64", False)  # the learner, its networks and the env: float32
    cfg.validate()
    units = [(s, r) for s in cfg.seeds for r in cfg.runs]
    exp = Experiment(
        outdir,
        "imitation_pusher",
        total=1 + len(units) * (1 + int(cfg.iterations)),
        progress=cfg.progress,
    )
    demos = study.demos_unit(cfg, exp)
    results = {
        (s, r): exp.unit(
            unit_key(
                f"run_{r}_s{s}",
                cfg.run_config(r),
                cfg.horizon,
                cfg.train_mode,
                cfg.eval,
                cfg.demos_key(),
            ),
            lambda s=s, r=r: study.run_unit(cfg, s, r, exp, demos),
            name=f"{r} seed {s}",
        )
        for s, r in units
    }
    summary = study.summarize(cfg, results)
    out = {
        "config": to_dict(cfg),
        "demonstrations": {
            "pairs": int(len(demos["obs"])),
            "expert_grasp_success": float(demos["success"][0].mean()),
            "expert_push_success": float(demos["success"][1].mean()),
        },
        "runs": summary,
        "checks": study.checks(cfg, summary),
        "plots": study.plot_all(outdir, cfg, results),
    }
    exp.finish(out, study.table(summary))
    return out


main = experiment_main(run, "../configs/imitation", "imitation_pusher", study.PusherImitationConfig)


if __name__ == "__main__":
    main()
