"""Multi-modal imitation on Walker-2D and Humanoid (dissertation ch. 7, E4–E6, E8).

Runs, per seed (``perceptjax.learning.imitation_locomotion.RUNS``): the intention cost
(``info``) and plain GAIL (``gail``), categorical with one value per skill. The experts
(one per skill, brax's PPO) and their demonstrations are made once per robot.

Usage::

    python experiments/imitation_locomotion.py                                    # CPU scale
    python experiments/imitation_locomotion.py --config-name imitation_walker_gpu     # one GPU
    python experiments/imitation_locomotion.py --config-name imitation_walker_paper   # spec
    python experiments/imitation_locomotion.py --config-name imitation_humanoid_paper

Writes ``results.json`` (with the E4 or E5, E6 and E8 checks), ``table.txt``, PNG plots
and ``checkpoints/`` (orbax; re-running in the same folder resumes) into the Hydra run
folder.
"""

import jax

from perceptjax.io import Experiment, configure_jax, experiment_main, to_dict
from perceptjax.io.experiment import unit_key
from perceptjax.learning import imitation_locomotion as study


def run(cfg: study.LocomotionImitationConfig, outdir: str) -> dict:
    configure_jax(cfg.compilation_cache)
    jax.config.update("jax_enable_x64", False)  # the learners, their networks and the env: float32
    cfg.validate()
    units = [(s, r) for s in cfg.seeds for r in cfg.runs]
    total = len(cfg.skills) + 1 + len(units) * (1 + int(cfg.iterations))
    exp = Experiment(outdir, f"imitation_{cfg.robot}", total=total, progress=cfg.progress)
    experts = study.experts_unit(cfg, exp)
    demos = study.demos_unit(cfg, exp, experts)
    results = {
        (s, r): exp.unit(
            unit_key(
                f"run_{cfg.robot}_{r}_s{s}",
                cfg.run_config(r),
                cfg.horizon,
                cfg.eval,
                cfg.demos_key(),
            ),
            lambda s=s, r=r: study.run_unit(cfg, s, r, exp, demos),
            name=f"{cfg.robot} {r} seed {s}",
        )
        for s, r in units
    }
    summary = study.summarize(cfg, results, demos)
    expert = study.expert_summary(cfg, experts, demos)
    out = {
        "config": to_dict(cfg),
        "choices": study.choices(cfg),
        "experts": expert,
        "runs": summary,
        "checks": study.checks(cfg, summary),
        "plots": study.plot_all(outdir, cfg, results, summary, expert),
    }
    exp.finish(out, study.table(cfg, summary, expert))
    return out


main = experiment_main(
    run, "../configs/imitation", "imitation_walker", study.LocomotionImitationConfig
)


if __name__ == "__main__":
    main()
