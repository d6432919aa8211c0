"""Multi-modal imitation with a latent intention on the reacher (dissertation ch. 7).

Runs, per seed (``perceptjax.learning.imitation_study.RUNS``): 2 targets with the
intention cost and plain GAIL (E1), 4 targets categorical / continuous / GAIL (E2), one
target with two intentions (E3). The expert is trained once with brax's PPO and its
demonstrations are made once per task; every run logs the E8 diagnostics.

Usage::

    python experiments/imitation.py                                 # default (minutes on CPU)
    python experiments/imitation.py --config-name imitation_paper   # 3 seeds, 3000 iterations
    python experiments/imitation.py 'runs=[e3_one]' learner.lambda_i=3
    python experiments/imitation.py --config-name imitation_e1_labelstart   # fixed-point test

Writes ``results.json`` (with the E1–E3 / E6 / E8 checks), ``table.txt``, PNG plots and
``checkpoints/`` (orbax: the expert, the demonstrations, the learner state every
``checkpoint_every`` iterations and each finished run; re-running in the same folder
resumes) into the Hydra run folder.
"""

import jax

from perceptjax.io import Experiment, configure_jax, experiment_main, to_dict
from perceptjax.learning import imitation_plots as plots
from perceptjax.learning import imitation_study as study


def run(cfg: study.ImitationStudyConfig, outdir: str) -> dict:
    configure_jax(cfg.compilation_cache)
    jax.config.update("jax_enable_x64", False)  # the learner, its networks and the env: float32
    cfg.validate()
    units = [(s, r) for s in cfg.seeds for r in cfg.runs]
    tasks = sorted({cfg.task(r) for r in cfg.runs})
    # a *_labelstart run first trains (or restores) the labelled run it starts from
    starts = sum(r in study.LABEL_START for _, r in units)
    total = (
        1
        + len(tasks)
        + len(units) * (1 + int(cfg.iterations))
        + starts * int(cfg.label_start_iterations)
    )
    exp = Experiment(outdir, "imitation", total=total, progress=cfg.progress)
    expert = study.expert_unit(cfg, exp)
    demos = {t: study.demos_unit(cfg, exp, expert, *t) for t in tasks}
    results = {
        (s, r): exp.unit(
            study.run_key(cfg, r, s),
            lambda s=s, r=r: study.run_unit(cfg, s, r, exp, demos[cfg.task(r)]),
            name=f"{r} seed {s}",
        )
        for s, r in units
    }
    summary = study.summarize(cfg, results)
    out = {
        "config": to_dict(cfg),
        "choices": study.choices(cfg),
        "expert": study.expert_summary(cfg, expert, demos),
        "runs": summary,
        "checks": study.checks(cfg, summary),
        "plots": plots.plot_all(outdir, cfg, results),
    }
    exp.finish(out, study.table(summary))
    return out


main = experiment_main(run, "../configs/imitation", "imitation", study.ImitationStudyConfig)


if __name__ == "__main__":
    main()
